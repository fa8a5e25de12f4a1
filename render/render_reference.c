/* The brute-force CPU reference renderer: the whole level 0 in memory, every sample taken,
 * the same sampling, classification, shading and compositing as raycast.comp.glsl. The
 * tests compare the GPU images against it. */
#include "render_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct refvol {
    const void *v;
    int u8;
    int64_t n[3];
    const uint32_t *grad; /* packed level-0 gradients, or NULL */
    float grad_scale;     /* magnitude byte 1.0 -> value units per voxel */
    const uint16_t *la, *lb; /* label channels as u16 (lb may be NULL) */
    int64_t B, A;            /* brick payload and apron, for the GPU's clamping */
    const float *lut;        /* label table, VV_LABEL_IDS RGBA */
} refvol;

/* Label lookups clamp to a box: the volume, or for surfaces the brick (with its apron) the
 * sample lies in, as the GPU clamps to the atlas slot. */
typedef struct kbox {
    int64_t lo[3], hi[3];
} kbox;

static void kbox_volume(const refvol *r, kbox *b)
{
    for (int a = 0; a < 3; a++) {
        b->lo[a] = 0;
        b->hi[a] = r->n[a] - 1;
    }
}

static void kbox_brick(const refvol *r, const float p[3], kbox *b)
{
    for (int a = 0; a < 3; a++) {
        int64_t c = (int64_t)floorf(p[a]) / r->B;
        int64_t lo = c * r->B - r->A, hi = (c + 1) * r->B + r->A - 1;
        b->lo[a] = lo < 0 ? 0 : lo;
        b->hi[a] = hi > r->n[a] - 1 ? r->n[a] - 1 : hi;
    }
}

/* The 8 trilinear corners of voxel-centre position p (voxel i centred at i + 0.5): index of
 * each corner, clamped to box (NULL: the volume), and its weight. */
static void corners(const refvol *r, const float p[3], const kbox *box, size_t idx[8],
                    float w[8])
{
    kbox vol;
    if (box == NULL) {
        kbox_volume(r, &vol);
        box = &vol;
    }
    float f[3];
    int64_t i[3];
    for (int a = 0; a < 3; a++) {
        float c = p[a] - 0.5f, fl = floorf(c);
        i[a] = (int64_t)fl;
        f[a] = c - fl;
    }
    for (int k = 0; k < 8; k++) {
        int d[3] = {k & 1, (k >> 1) & 1, (k >> 2) & 1};
        int64_t q[3];
        w[k] = 1;
        for (int a = 0; a < 3; a++) {
            w[k] *= d[a] ? f[a] : 1 - f[a];
            q[a] = i[a] + d[a];
            q[a] = q[a] < box->lo[a] ? box->lo[a] : q[a] > box->hi[a] ? box->hi[a] : q[a];
        }
        idx[k] = ((size_t)q[2] * (size_t)r->n[1] + (size_t)q[1]) * (size_t)r->n[0] + (size_t)q[0];
    }
}

/* Trilinear sample, clamped to the edge. */
static float sample(const refvol *r, const float p[3])
{
    size_t idx[8];
    float w[8], v = 0;
    corners(r, p, NULL, idx, w);
    for (int k = 0; k < 8; k++)
        v += w[k] * (r->u8 ? (float)((const uint8_t *)r->v)[idx[k]]
                           : (float)((const uint16_t *)r->v)[idx[k]]);
    return v;
}

/* The stored gradient: each packed byte interpolated trilinearly (as the GPU filters the
 * RGBA8 atlas), the direction decoded, the magnitude scaled. */
static void grad_stored(const refvol *r, const float p[3], float g[3])
{
    size_t idx[8];
    float w[8], q[4] = {0, 0, 0, 0};
    corners(r, p, NULL, idx, w);
    for (int k = 0; k < 8; k++)
        for (int b = 0; b < 4; b++)
            q[b] += w[k] * (float)((r->grad[idx[k]] >> (8 * b)) & 0xff) / 255.0f;
    float n[3] = {q[0] * 2 - 1, q[1] * 2 - 1, q[2] * 2 - 1};
    float nl = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int a = 0; a < 3; a++)
        g[a] = nl > 0 ? n[a] / nl * q[3] * r->grad_scale : 0.0f;
}

/* Central differences at h voxels (as the shader does), or the stored gradient when the
 * store has one. */
static void grad(const refvol *r, const float p[3], float v, float h, float g[3])
{
    if (r->grad) {
        grad_stored(r, p, g);
        return;
    }
    (void)v;
    for (int a = 0; a < 3; a++) {
        float q1[3] = {p[0], p[1], p[2]}, q0[3] = {p[0], p[1], p[2]};
        q1[a] += h;
        q0[a] -= h;
        g[a] = (sample(r, q1) - sample(r, q0)) / (2.0f * h);
    }
}

static void shade(const vv__shade *sh, const float rgb[3], const float g[3], const float view[3],
                  float out[3])
{
    float gw[3], gl = 0;
    vv__grad_world(sh, g, gw);
    for (int a = 0; a < 3; a++)
        gl += gw[a] * gw[a];
    gl = sqrtf(gl);
    if (!sh->shading || gl < 1e-6f * sh->type_max) {
        memcpy(out, rgb, 3 * sizeof(float));
        return;
    }
    /* Blinn-Phong, two-sided; with the headlight L = H = V. */
    float L[3], H[3], hn = 0;
    for (int a = 0; a < 3; a++) {
        L[a] = sh->headlight ? view[a] : sh->light_dir[a];
        H[a] = L[a] + view[a];
        hn += H[a] * H[a];
    }
    hn = sqrtf(hn);
    float d = fabsf((gw[0] * L[0] + gw[1] * L[1] + gw[2] * L[2]) / gl);
    float dh = hn > 0 ? fabsf((gw[0] * H[0] + gw[1] * H[1] + gw[2] * H[2]) / (gl * hn)) : 0.0f;
    float spec = sh->ks * powf(dh, sh->shininess);
    for (int a = 0; a < 3; a++)
        out[a] = (rgb[a] * (sh->ka + sh->kd * d) + spec) * sh->light_color[a];
}

/* ---- labels: nearest voxels, exact ids ---- */

/* Tint mode: the colour moves towards a visible label's. */
static void tint(const vv__shade *sh, const float *lc, float c[4])
{
    if (sh->labels != VV_LABELS_TINT || lc == NULL || lc[3] <= 0)
        return;
    float k = sh->tint * lc[3];
    for (int a = 0; a < 3; a++)
        c[a] += k * (lc[a] - c[a]);
}

/* The key a label surface separates (the label drawn, or the comparison class) at voxel i. */
static uint32_t key_index(const refvol *r, const vv__shade *sh, size_t i)
{
    uint32_t la = r->la[i], lb = r->lb ? r->lb[i] : 0;
    if (sh->labels == VV_LABELS_COMPARE)
        return (uint32_t)vv__compare_class(r->lut, la, lb);
    return sh->label_comp ? lb : la;
}

/* The same at voxel q, clamped to b. */
static uint32_t key_voxel(const refvol *r, const vv__shade *sh, const int64_t q[3],
                          const kbox *b)
{
    int64_t c[3];
    for (int a = 0; a < 3; a++)
        c[a] = q[a] < b->lo[a] ? b->lo[a] : q[a] > b->hi[a] ? b->hi[a] : q[a];
    return key_index(r, sh,
                     ((size_t)c[2] * (size_t)r->n[1] + (size_t)c[1]) * (size_t)r->n[0] +
                         (size_t)c[0]);
}

static uint32_t key_at(const refvol *r, const vv__shade *sh, const float p[3])
{
    int64_t q[3] = {(int64_t)floorf(p[0]), (int64_t)floorf(p[1]), (int64_t)floorf(p[2])};
    kbox b;
    kbox_volume(r, &b);
    return key_voxel(r, sh, q, &b);
}

static void key_color(const refvol *r, const vv__shade *sh, uint32_t k, float c[4])
{
    if (sh->labels == VV_LABELS_COMPARE) {
        if (k == 0) {
            c[0] = c[1] = c[2] = c[3] = 0;
            return;
        }
        memcpy(c, vv_compare_colors[k - 1], 3 * sizeof *c);
        c[3] = 1;
        return;
    }
    memcpy(c, r->lut + 4 * k, 4 * sizeof *c);
}

/* The key's indicator, trilinear over voxel centres (as the shader's). */
static float indicator(const refvol *r, const vv__shade *sh, const float p[3], uint32_t k,
                       const kbox *b)
{
    size_t idx[8];
    float w[8], s = 0;
    corners(r, p, b, idx, w);
    for (int c = 0; c < 8; c++)
        if (key_index(r, sh, idx[c]) == k)
            s += w[c];
    return s;
}

/* Sobel gradient of the indicator at the 8 voxel centres around p, blended trilinearly. */
static void key_normal(const refvol *r, const vv__shade *sh, const float p[3], uint32_t k,
                       const kbox *b, float g[3])
{
    float f[3], I[64];
    int64_t i0[3];
    for (int a = 0; a < 3; a++) {
        float u = p[a] - 0.5f, fl = floorf(u);
        i0[a] = (int64_t)fl - 1;
        f[a] = u - fl;
    }
    for (int z = 0; z < 4; z++)
        for (int y = 0; y < 4; y++)
            for (int x = 0; x < 4; x++) {
                int64_t q[3] = {i0[0] + x, i0[1] + y, i0[2] + z};
                I[x + 4 * y + 16 * z] = key_voxel(r, sh, q, b) == k ? 1.0f : 0.0f;
            }
    g[0] = g[1] = g[2] = 0;
    for (int c = 0; c < 8; c++) {
        int d[3] = {c & 1, (c >> 1) & 1, c >> 2};
        int q[3] = {d[0] + 1, d[1] + 1, d[2] + 1};
        float w = (d[0] ? f[0] : 1 - f[0]) * (d[1] ? f[1] : 1 - f[1]) * (d[2] ? f[2] : 1 - f[2]);
        float s[3] = {0, 0, 0};
        for (int bb = -1; bb <= 1; bb++)
            for (int a = -1; a <= 1; a++) {
                float wt = (float)((2 - abs(a)) * (2 - abs(bb)));
#define IX(x, y, z) I[(x) + 4 * (y) + 16 * (z)]
                s[0] += wt * (IX(q[0] + 1, q[1] + a, q[2] + bb) - IX(q[0] - 1, q[1] + a, q[2] + bb));
                s[1] += wt * (IX(q[0] + a, q[1] + 1, q[2] + bb) - IX(q[0] + a, q[1] - 1, q[2] + bb));
                s[2] += wt * (IX(q[0] + a, q[1] + bb, q[2] + 1) - IX(q[0] + a, q[1] + bb, q[2] - 1));
#undef IX
            }
        for (int a = 0; a < 3; a++)
            g[a] += w * s[a];
    }
    for (int a = 0; a < 3; a++)
        g[a] *= sh->type_max / 32.0f;
}

/* Labels alone or compared: each surface entered is composited at its opacity. */
static void cast_surfaces(const refvol *r, const vv__shade *sh, const vv__vray *ray, int px,
                          int py, float out[4])
{
    float t0, t1;
    float lo[3] = {0, 0, 0}, hi[3] = {(float)r->n[0], (float)r->n[1], (float)r->n[2]};
    memset(out, 0, 4 * sizeof(float));
    if (!vv__ray_box(ray->o, ray->u, lo, hi, &t0, &t1) || t1 <= fmaxf(t0, 0))
        return;
    t0 = fmaxf(t0, 0);
    float view[3] = {-ray->world_dir[0], -ray->world_dir[1], -ray->world_dir[2]};
    float dt = sh->step;
    float t = t0 + (sh->jitter ? dt * vv__jitter((uint32_t)px, (uint32_t)py) : 0.0f);
    uint32_t prev = VV_LABEL_IDS;
    for (; t < t1; t += dt) {
        float p[3] = {ray->o[0] + ray->u[0] * t, ray->o[1] + ray->u[1] * t,
                      ray->o[2] + ray->u[2] * t};
        if (sh->cuts.n > 0 && vv__cut_away(&sh->cuts, p)) {
            prev = VV_LABEL_IDS;
            continue;
        }
        uint32_t k = key_at(r, sh, p);
        if (k == prev)
            continue;
        prev = k;
        float c[4], g[3] = {0, 0, 0}, rgb[3];
        key_color(r, sh, k, c);
        if (c[3] <= 0)
            continue;
        if (sh->shading) {
            /* The normal where the smoothed indicator crosses 1/2 (as the shader does). */
            float ps[3] = {p[0], p[1], p[2]}, a = t - dt, b = t;
            float pa[3] = {ray->o[0] + ray->u[0] * a, ray->o[1] + ray->u[1] * a,
                           ray->o[2] + ray->u[2] * a};
            kbox kb;
            kbox_brick(r, p, &kb);
            if (indicator(r, sh, p, k, &kb) >= 0.5f && indicator(r, sh, pa, k, &kb) < 0.5f) {
                for (int it = 0; it < 6; it++) {
                    float mid = 0.5f * (a + b);
                    float q[3] = {ray->o[0] + ray->u[0] * mid, ray->o[1] + ray->u[1] * mid,
                                  ray->o[2] + ray->u[2] * mid};
                    if (indicator(r, sh, q, k, &kb) >= 0.5f)
                        b = mid;
                    else
                        a = mid;
                }
                for (int e = 0; e < 3; e++)
                    ps[e] = ray->o[e] + ray->u[e] * b;
            }
            key_normal(r, sh, ps, k, &kb, g);
        }
        shade(sh, c, g, view, rgb);
        for (int a = 0; a < 3; a++)
            out[a] += (1.0f - out[3]) * c[3] * rgb[a];
        out[3] += (1.0f - out[3]) * c[3];
        if (out[3] >= sh->ert)
            break;
    }
}

/* step_tf: the TF with the opacities of a step of sh->step voxels (vv__tf_step_rows). */
static void cast(const refvol *r, const vv_tf *tf, const float *step_tf, const vv__shade *sh,
                 const vv__vray *ray, int px, int py, float out[4], float *first_id)
{
    float acc[4] = {0, 0, 0, 0}, t0, t1;
    const int outline = sh->labels == VV_LABELS_OUTLINE;
    int hit = 0;
    *first_id = -1;
    float lo[3] = {0, 0, 0}, hi[3] = {(float)r->n[0], (float)r->n[1], (float)r->n[2]};
    memset(out, 0, 4 * sizeof(float));
    if (!vv__ray_box(ray->o, ray->u, lo, hi, &t0, &t1) || t1 <= fmaxf(t0, 0))
        return;
    t0 = fmaxf(t0, 0);
    float view[3] = {-ray->world_dir[0], -ray->world_dir[1], -ray->world_dir[2]};
    float dt = sh->step, vmax = 0;
    float t = t0 + (sh->jitter ? dt * vv__jitter((uint32_t)px, (uint32_t)py) : 0.0f);
    for (; t < t1; t += dt) {
        float p[3] = {ray->o[0] + ray->u[0] * t, ray->o[1] + ray->u[1] * t,
                      ray->o[2] + ray->u[2] * t};
        if (sh->cuts.n > 0 && vv__cut_away(&sh->cuts, p))
            continue;
        if (outline) {
            if (*first_id < 0) {
                uint32_t id = key_at(r, sh, p);
                if (r->lut[4 * id + 3] > 0)
                    *first_id = (float)id;
            }
            if (hit || acc[3] >= sh->ert) {
                if (*first_id >= 0)
                    break;
                continue;
            }
        }
        int keep = 1;
        const float *lc = NULL;
        if (sh->labels == VV_LABELS_TINT || sh->labels == VV_LABELS_MASK) {
            lc = r->lut + 4 * key_at(r, sh, p);
            keep = sh->labels == VV_LABELS_TINT || lc[3] > 0;
        }
        float v = sample(r, p);
        if (sh->mode == VV_MODE_MIP) {
            if (keep)
                vmax = fmaxf(vmax, v);
        } else if (sh->mode == VV_MODE_ISO) {
            if (v >= sh->iso && keep) {
                float a = t - dt, b = t;
                for (int k = 0; k < 8; k++) {
                    float mid = 0.5f * (a + b);
                    float q[3] = {ray->o[0] + ray->u[0] * mid, ray->o[1] + ray->u[1] * mid,
                                  ray->o[2] + ray->u[2] * mid};
                    if (sample(r, q) >= sh->iso)
                        b = mid;
                    else
                        a = mid;
                }
                float ph[3] = {ray->o[0] + ray->u[0] * b, ray->o[1] + ray->u[1] * b,
                               ray->o[2] + ray->u[2] * b};
                float c[4], g[3];
                vv_tf_lookup(tf, sh->iso, c);
                tint(sh, lc, c);
                grad(r, ph, sample(r, ph), 0.5f, g);
                shade(sh, c, g, view, acc);
                acc[3] = 1;
                hit = 1;
                if (!outline || *first_id >= 0)
                    break;
            }
        } else {
            /* Boundary enhancement scales the opacity before the step correction. */
            float c[4];
            if (sh->mode == VV_MODE_BOUNDARY)
                vv_tf_lookup(tf, v, c);
            else
                vv__tf_lookup_in(step_tf, sh->type_max, v, c);
            tint(sh, lc, c);
            if (!keep)
                c[3] = 0;
            if (c[3] > 0) {
                float g[3] = {0, 0, 0}, rgb[3];
                if (sh->shading || sh->mode == VV_MODE_BOUNDARY)
                    grad(r, p, v, 0.5f, g);
                if (sh->mode == VV_MODE_BOUNDARY) {
                    float gw[3], gl = 0, gn = 0, dv = 0;
                    vv__grad_world(sh, g, gw);
                    for (int a = 0; a < 3; a++) {
                        gl += gw[a] * gw[a];
                        gn += g[a] * g[a];
                    }
                    gl = sqrtf(gl);
                    float gm = fminf(sqrtf(gn) / (0.25f * sh->type_max), 1.0f);
                    if (gl > 1e-6f * sh->type_max)
                        dv = 1.0f - fabsf((gw[0] * view[0] + gw[1] * view[1] + gw[2] * view[2]) /
                                          gl);
                    else
                        dv = 1.0f;
                    c[3] = fminf(c[3] * (sh->bnd[0] + sh->bnd[1] * powf(gm, sh->bnd[2])) *
                                     powf(dv, sh->view_dep),
                                 1.0f);
                }
                shade(sh, c, g, view, rgb);
                float a = sh->mode == VV_MODE_BOUNDARY ? 1.0f - powf(1.0f - c[3], dt) : c[3];
                for (int k = 0; k < 3; k++)
                    acc[k] += (1.0f - acc[3]) * a * rgb[k];
                acc[3] += (1.0f - acc[3]) * a;
                if (acc[3] >= sh->ert && (!outline || *first_id >= 0))
                    break;
            }
        }
    }
    if (sh->mode == VV_MODE_MIP) {
        if (vmax > 0) {
            float c[4];
            vv_tf_lookup(tf, vmax, c);
            out[0] = c[0];
            out[1] = c[1];
            out[2] = c[2];
            out[3] = 1;
        }
        return;
    }
    memcpy(out, acc, sizeof acc);
}

/* Reads level 0 of a volume's scalar channel into memory. */
static int read_volume(const vv_volume_desc *vd, void **out, vv_error *err)
{
    const vv_store_meta *m = vv_store_meta_get(vd->store);
    size_t n = m->dims[0] * m->dims[1] * m->dims[2];
    *out = malloc(n * vv_type_size(m->ch[VV_CH_SCALAR].type));
    if (*out == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "reference renderer: no memory for %zu voxels", n);
    uint64_t lo[3] = {0, 0, 0};
    int rc = vv_store_region_read(vd->store, VV_CH_SCALAR, 0, lo, m->dims, *out, err);
    if (rc != VV_OK) {
        free(*out);
        *out = NULL;
    }
    return rc;
}

/* Worlds of several volumes: the world shader's sampling, step for step, every volume
 * sampled at every step of the common grid (raycast_world.comp.glsl). */
typedef struct wref {
    refvol r;
    void *data;
    vv__shade sh;
    vv__place pl;
    const vv_tf *tf;
    int priority;
    int bound;
    float dims[3];
} wref;

/* The world's surfaces, as the world shader sees them. */
typedef struct wsurf {
    const vv_world *w;
    float step;            /* sample distance where only surfaces are */
    const vv__shade *light;
} wsurf;

static void ray_at(const float o[3], const float d[3], float t, float p[3])
{
    for (int a = 0; a < 3; a++)
        p[a] = o[a] + d[a] * t;
}

/* surf_hit() of the world shader. */
static float surf_hit(const wsurf *S, int s, const float o[3], const float d[3], float t,
                      float dt, const float view[3], float c[4])
{
    const vv_surface *sf = &S->w->surfaces[s];
    float a = t - dt, b = t, p[3];
    for (int k = 0; k < 10; k++) {
        float m = 0.5f * (a + b);
        ray_at(o, d, m, p);
        if (vv_surface_eval(S->w, s, p) >= 0)
            b = m;
        else
            a = m;
    }
    ray_at(o, d, b, p);
    float h = 0.25f * S->step, g[3], gl = 0;
    for (int k = 0; k < 3; k++) {
        float p1[3] = {p[0], p[1], p[2]}, p0[3] = {p[0], p[1], p[2]};
        p1[k] += h;
        p0[k] -= h;
        g[k] = vv_surface_eval(S->w, s, p1) - vv_surface_eval(S->w, s, p0);
        gl += g[k] * g[k];
    }
    gl = sqrtf(gl);
    for (int k = 0; k < 3; k++)
        c[k] = (float)sf->color[k];
    if (gl > 0) {
        float n[3], L[3], H[3], hn = 0, dd = 0, dh = 0;
        for (int k = 0; k < 3; k++) {
            n[k] = -g[k] / gl;
            L[k] = S->light->headlight ? view[k] : S->light->light_dir[k];
            H[k] = L[k] + view[k];
            hn += H[k] * H[k];
        }
        hn = sqrtf(hn);
        for (int k = 0; k < 3; k++) {
            dd += n[k] * L[k];
            dh += n[k] * H[k];
        }
        dd = fabsf(dd);
        dh = hn > 0 ? fabsf(dh / hn) : 0;
        for (int k = 0; k < 3; k++)
            c[k] = (c[k] * ((float)sf->ka + (float)sf->kd * dd) +
                    (float)sf->ks * powf(dh, (float)sf->shininess)) *
                   S->light->light_color[k];
    }
    c[3] = (float)sf->opacity;
    return b;
}

static void cast_world(const wref *V, int nv, const wsurf *S, const vv_render_settings *s,
                       const float o[3], const float d[3], int px, int py, float out[4])
{
    enum { MAXA = 16 };
    int act[MAXA], na = 0;
    float vo[MAXA][3], vl[MAXA][3], ta[MAXA], tb[MAXA], len[MAXA];
    float tmin = 1e30f, tmax = -1e30f, dt = 1e30f;
    const float step = (float)(s->step_vox > 0 ? s->step_vox : 0.5);
    const float ert = (float)(s->ert > 0 ? s->ert : 0.99);
    /* Past MAXA volumes, the nearest MAXA by entry are kept (as the shader does). */
    for (int v = 0; v < nv; v++) {
        const double *w = V[v].pl.w2v;
        float a[3], u[3], lo[3] = {0, 0, 0}, t0, t1;
        for (int i = 0; i < 3; i++) {
            a[i] = (float)w[4 * i] * o[0] + (float)w[4 * i + 1] * o[1] + (float)w[4 * i + 2] * o[2] +
                   (float)w[4 * i + 3];
            u[i] = (float)w[4 * i] * d[0] + (float)w[4 * i + 1] * d[1] + (float)w[4 * i + 2] * d[2];
        }
        if (!vv__ray_box(a, u, lo, V[v].dims, &t0, &t1) || t1 <= fmaxf(t0, 0))
            continue;
        int slot = na;
        if (na == MAXA) {
            slot = 0;
            for (int k = 1; k < MAXA; k++)
                if (ta[k] > ta[slot])
                    slot = k;
            if (ta[slot] <= fmaxf(t0, 0))
                continue;
        } else {
            na++;
        }
        act[slot] = v;
        memcpy(vo[slot], a, sizeof a);
        memcpy(vl[slot], u, sizeof u);
        ta[slot] = fmaxf(t0, 0);
        tb[slot] = t1;
        len[slot] = sqrtf(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    }
    for (int i = 0; i < na; i++) {
        tmin = fminf(tmin, ta[i]);
        tmax = fmaxf(tmax, tb[i]);
        dt = fminf(dt, step / len[i]);
    }
    enum { MAXS = VV_MAX_SURFACES };
    const vv_world *w = S->w;
    float sa[MAXS], sb[MAXS], sprev[MAXS];
    for (int k = 0; k < w->surface_count; k++) {
        const vv_surface *sf = &w->surfaces[k];
        float lo[3], hi[3], t0, t1;
        sa[k] = 1e30f;
        sb[k] = -1e30f;
        sprev[k] = 0;
        if (sf->hidden)
            continue;
        for (int a = 0; a < 3; a++) {
            lo[a] = (float)sf->lo[a];
            hi[a] = (float)sf->hi[a];
        }
        if (!vv__ray_box(o, d, lo, hi, &t0, &t1) || t1 <= fmaxf(t0, 0))
            continue;
        sa[k] = fmaxf(t0, 0);
        sb[k] = t1;
        tmin = fminf(tmin, sa[k]);
        tmax = fmaxf(tmax, t1);
    }
    if (dt > 1e29f)
        dt = S->step;
    float acc[4] = {0, 0, 0, 0};
    memset(out, 0, 4 * sizeof(float));
    if (tmax < tmin)
        return;
    float view[3] = {-d[0], -d[1], -d[2]};
    float t = tmin + (s->jitter ? dt * vv__jitter((uint32_t)px, (uint32_t)py) : 0.0f);
    float best_mip = -1, mip_rgb[3] = {0, 0, 0};
    for (; t < tmax && acc[3] < ert; t += dt) {
        int top = INT32_MIN;
        float csum[3] = {0, 0, 0}, asum = 0, keep = 1;
        float ht[MAXS], hc[MAXS][4];
        int nh = 0;
        for (int k = 0; k < w->surface_count; k++) {
            if (t < sa[k] || t >= sb[k])
                continue;
            float p[3];
            ray_at(o, d, t, p);
            float f = vv_surface_eval(w, k, p);
            if (sprev[k] < 0 && f >= 0 && t - dt >= sa[k]) {
                float c[4];
                float th = surf_hit(S, k, o, d, t, dt, view, c);
                int j = nh++;
                while (j > 0 && ht[j - 1] > th) {
                    ht[j] = ht[j - 1];
                    memcpy(hc[j], hc[j - 1], sizeof hc[j]);
                    j--;
                }
                ht[j] = th;
                memcpy(hc[j], c, sizeof c);
            }
            sprev[k] = f;
        }
        for (int j = 0; j < nh; j++) {
            for (int k = 0; k < 3; k++)
                acc[k] += (1.0f - acc[3]) * hc[j][3] * hc[j][k];
            acc[3] += (1.0f - acc[3]) * hc[j][3];
        }
        for (int i = 0; i < na; i++) {
            if (t < ta[i] || t >= tb[i])
                continue;
            const wref *W = &V[act[i]];
            float p[3] = {vo[i][0] + vl[i][0] * t, vo[i][1] + vl[i][1] * t,
                          vo[i][2] + vl[i][2] * t};
            if (W->sh.cuts.n > 0 && vv__cut_away(&W->sh.cuts, p))
                continue;
            if (W->bound > 0) {
                float pw[3];
                ray_at(o, d, t, pw);
                if (vv_surface_eval(w, W->bound - 1, pw) < 0)
                    continue;
            }
            float value = sample(&W->r, p), c[4];
            vv_tf_lookup(W->tf, value, c);
            if (s->mode == VV_MODE_MIP) {
                if (value / W->sh.type_max > best_mip) {
                    best_mip = value / W->sh.type_max;
                    memcpy(mip_rgb, c, sizeof mip_rgb);
                }
                continue;
            }
            if (c[3] <= 0 || W->priority < top)
                continue;
            if (W->priority > top) {
                top = W->priority;
                csum[0] = csum[1] = csum[2] = 0;
                asum = 0;
                keep = 1;
            }
            float g[3] = {0, 0, 0}, rgb[3];
            if (W->sh.shading)
                grad(&W->r, p, value, 0.5f, g);
            shade(&W->sh, c, g, view, rgb);
            float a = 1.0f - powf(1.0f - c[3], dt * len[i]);
            for (int k = 0; k < 3; k++)
                csum[k] += a * rgb[k];
            asum += a;
            keep *= 1.0f - a;
        }
        if (asum > 0) {
            float A = 1.0f - keep;
            for (int k = 0; k < 3; k++)
                acc[k] += (1.0f - acc[3]) * (csum[k] / asum) * A;
            acc[3] += (1.0f - acc[3]) * A;
        }
    }
    if (s->mode == VV_MODE_MIP) {
        if (best_mip > 0) {
            memcpy(out, mip_rgb, 3 * sizeof(float));
            out[3] = 1;
        }
        return;
    }
    memcpy(out, acc, sizeof acc);
}

static int reference_world(vv_image *out, const vv_world *w, const int *vis, int nv,
                           const vv_view *v, const vv_render_settings *s, vv_error *err)
{
    if (s->labels != VV_LABELS_NONE || (s->mode != VV_MODE_DVR && s->mode != VV_MODE_MIP))
        return vv_error_set(err, VV_EINVAL, 0,
                            "a world of %d volumes is drawn in dvr or mip mode, without label "
                            "modes", nv);
    wref *V = calloc((size_t)nv, sizeof *V);
    if (V == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = VV_OK;
    for (int k = 0; k < nv && rc == VV_OK; k++) {
        const vv_volume_desc *vd = &w->volumes[vis[k]];
        const vv_store_meta *m = vv_store_meta_get(vd->store);
        rc = read_volume(vd, &V[k].data, err);
        V[k].r = (refvol){V[k].data, m->ch[VV_CH_SCALAR].type == VV_TYPE_U8,
                          {(int64_t)m->dims[0], (int64_t)m->dims[1], (int64_t)m->dims[2]},
                          NULL, 0, NULL, NULL, m->brick, m->apron, NULL};
        vv__shade_setup(&V[k].sh, w, vis[k], s);
        vv__place_make(&V[k].pl, vd, m);
        V[k].tf = vd->tf;
        V[k].priority = vd->priority;
        V[k].bound = vd->bound;
        for (int a = 0; a < 3; a++)
            V[k].dims[a] = (float)m->dims[a];
    }
    vv__cam cam;
    vv__cam_setup(&cam, v);
    wsurf S = {.w = w, .step = vv__surf_step(w, s->step_vox), .light = &V[0].sh};
    out->width = v->width;
    out->height = v->height;
    out->rgba = rc == VV_OK ? calloc((size_t)v->width * v->height * 4, sizeof(float)) : NULL;
    if (rc == VV_OK && out->rgba == NULL)
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (int py = 0; rc == VV_OK && py < v->height; py++)
        for (int px = 0; px < v->width; px++) {
            float o[3], d[3];
            vv__cam_ray(&cam, px, py, o, d);
            cast_world(V, nv, &S, s, o, d, px, py,
                       out->rgba + ((size_t)py * v->width + px) * 4);
        }
    for (int k = 0; k < nv; k++)
        free(V[k].data);
    free(V);
    if (rc != VV_OK)
        vv_image_free(out);
    return rc;
}

int vv_render_reference(vv_image *out, const vv_world *w, const vv_view *v,
                        const vv_render_settings *s, vv_error *err)
{
    out->rgba = NULL;
    int vis[VV_MAX_VOLUMES], nv = 0;
    for (int i = 0; i < w->volume_count; i++)
        if (!w->volumes[i].hidden)
            vis[nv++] = i;
    if (nv == 0)
        return vv_error_set(err, VV_EINVAL, 0, "the world has no visible volume");
    if (nv > 1 || w->surface_count > 0)
        return reference_world(out, w, vis, nv, v, s, err);
    const int vi = vis[0];
    const vv_volume_desc *vd = &w->volumes[vi];
    const vv_store_meta *m = vv_store_meta_get(vd->store);
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    size_t n = m->dims[0] * m->dims[1] * m->dims[2];
    void *vol = malloc(n * vv_type_size(ci->type));
    if (vol == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "reference renderer: no memory for %zu voxels", n);
    uint64_t lo[3] = {0, 0, 0};
    int rc = vv_store_region_read(vd->store, VV_CH_SCALAR, 0, lo, m->dims, vol, err);
    if (rc != VV_OK) {
        free(vol);
        return rc;
    }
    refvol r = {vol, ci->type == VV_TYPE_U8, {(int64_t)m->dims[0], (int64_t)m->dims[1],
                                             (int64_t)m->dims[2]}, NULL, 0, NULL, NULL, m->brick, m->apron, NULL};
    uint32_t *gvol = NULL;
    if (m->ch[VV_CH_GRADIENT].present) {
        gvol = malloc(n * sizeof *gvol);
        if (gvol == NULL) {
            free(vol);
            return vv_error_set(err, VV_ENOMEM, 0, "reference renderer: no memory for gradients");
        }
        rc = vv_store_region_read(vd->store, VV_CH_GRADIENT, 0, lo, m->dims, gvol, err);
        if (rc != VV_OK) {
            free(vol);
            free(gvol);
            return rc;
        }
        r.grad = gvol;
        r.grad_scale = (float)(m->ch[VV_CH_GRADIENT].gradient_max / 2048.0);
    }
    vv__cam cam;
    vv__cam_setup(&cam, v);
    vv__shade sh;
    vv__shade_setup(&sh, w, vi, s);
    vv__place place;
    vv__place_make(&place, vd, m);
    uint16_t *labs[2] = {NULL, NULL};
    float *ids = NULL;
    if (sh.labels != VV_LABELS_NONE) {
        if (!m->ch[VV_CH_LABEL].present ||
            ((sh.labels == VV_LABELS_COMPARE || sh.label_comp) && !m->ch[VV_CH_LABEL2].present))
            rc = vv_error_set(err, VV_EINVAL, 0, "%s: the store lacks the label channel drawn",
                              vv_store_path(vd->store));
        for (int k = 0; k < 2 && rc == VV_OK; k++) {
            int ch = k ? VV_CH_LABEL2 : VV_CH_LABEL;
            if (!m->ch[ch].present)
                continue;
            int u8 = m->ch[ch].type == VV_TYPE_U8;
            labs[k] = malloc(n * 2);
            if (labs[k] == NULL) {
                rc = vv_error_set(err, VV_ENOMEM, 0, "reference renderer: no memory for labels");
                break;
            }
            rc = vv_store_region_read(vd->store, ch, 0, lo, m->dims, labs[k], err);
            if (rc == VV_OK && u8)
                for (size_t i = n; i-- > 0;)
                    labs[k][i] = ((const uint8_t *)labs[k])[i];
        }
        r.la = labs[0];
        r.lb = labs[1];
        r.lut = vv_label_lut_table(vd->lut);
    }
    out->width = v->width;
    out->height = v->height;
    out->rgba = calloc((size_t)v->width * v->height * 4, sizeof(float));
    if (sh.labels == VV_LABELS_OUTLINE)
        ids = malloc((size_t)v->width * v->height * sizeof *ids);
    float *step_tf = malloc(2 * VV_TF_SIZE * 4 * sizeof *step_tf);
    if (rc == VV_OK && (out->rgba == NULL || step_tf == NULL ||
                        (sh.labels == VV_LABELS_OUTLINE && ids == NULL)))
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    if (step_tf)
        vv__tf_step_rows(vv_tf_table(vd->tf), sh.step, 1, step_tf);
    for (int py = 0; rc == VV_OK && py < v->height; py++)
        for (int px = 0; px < v->width; px++) {
            float o[3], d[3];
            vv__cam_ray(&cam, px, py, o, d);
            vv__vray ray;
            vv__vray_make(&ray, o, d, &place);
            float *dst = out->rgba + ((size_t)py * v->width + px) * 4;
            if (sh.labels == VV_LABELS_SURFACE || sh.labels == VV_LABELS_COMPARE) {
                cast_surfaces(&r, &sh, &ray, px, py, dst);
            } else {
                float unused;
                cast(&r, vd->tf, step_tf + VV_TF_SIZE * 4, &sh, &ray, px, py, dst,
                     ids ? ids + (size_t)py * v->width + px : &unused);
            }
        }
    if (rc == VV_OK && sh.labels == VV_LABELS_OUTLINE)
        vv__outline_apply(out, ids, vd->lut);
    if (rc != VV_OK)
        vv_image_free(out);
    free(vol);
    free(gvol);
    free(labs[0]);
    free(labs[1]);
    free(ids);
    free(step_tf);
    return rc;
}
