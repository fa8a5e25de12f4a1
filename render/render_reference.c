/* The brute-force CPU reference renderer: the whole level 0 of every volume in memory,
 * every sample taken, the same segments, sampling, classification, shading and compositing
 * as raycast.comp.glsl. The tests compare the GPU images against it. */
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
    const uint32_t *la, *lb; /* label channels as u32 (lb may be NULL) */
    int64_t B, A;            /* brick payload and apron, for the GPU's clamping */
    const vv_label_lut *lut; /* label table */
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

/* Shading of a volume sample; with the ray tracer (tr) every light and its shadow at world
 * point x (hard: x lies on a surface). */
static void shade(const vv__shade *sh, const float rgb[3], const float g[3], const float view[3],
                  const vv__trace *tr, const float x[3], int hard, float out[3])
{
    float gw[3], gl = 0;
    vv__grad_world(sh, g, gw);
    for (int a = 0; a < 3; a++)
        gl += gw[a] * gw[a];
    gl = sqrtf(gl);
    if (tr && sh->shading) {
        float n[3] = {0, 0, 0}, k[4] = {sh->ka, sh->kd, sh->ks, sh->shininess};
        if (gl >= 1e-6f * sh->type_max)
            for (int a = 0; a < 3; a++)
                n[a] = gw[a] / gl;
        vv__trace_lit(tr, rgb, n, view, k, x, hard, out);
        return;
    }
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

/* The label key of no sample (a cut one, or before the first): past every 32-bit key. */
#define KEY_NONE ((uint64_t)1 << 32)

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
    vv_label_lut_color(r->lut, k, c);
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

/* Central differences, one voxel either side, of the indicator (as the shader's, which sums
 * the same 32 voxels in another order). */
static void key_normal(const refvol *r, const vv__shade *sh, const float p[3], uint32_t k,
                       const kbox *b, float g[3])
{
    for (int a = 0; a < 3; a++) {
        float q[3] = {p[0], p[1], p[2]};
        q[a] = p[a] + 1;
        float hi = indicator(r, sh, q, k, b);
        q[a] = p[a] - 1;
        g[a] = (hi - indicator(r, sh, q, k, b)) * 0.5f * sh->type_max;
    }
}

/* ---- the caster ---------------------------------------------------------------------------
 * A world of any number of volumes, step for step as raycast.comp.glsl: the ray's entry and
 * exit of each volume box, sorted by entry, cut it into segments; where one volume alone is,
 * it is sampled on its own grid of sh.step voxels (the DVR opacity from the step row); where
 * several volumes or a surface overlap, on one grid as fine as the finest of them, the
 * highest priority's visible samples blending. The whole level 0 of every volume is in
 * memory; every sample is taken. */

enum { MAXA = 16, MAXS = VV_MAX_SURFACES };

/* One volume of the world. */
typedef struct rvol {
    refvol r;
    void *data;
    uint32_t *gdata;
    uint32_t *labs[2];
    vv__shade sh;      /* sh.labels: the frame's label mode where it draws it, else none */
    vv__place pl;
    const vv_tf *tf;
    float step_tf[2 * VV_TF_SIZE * 4]; /* the table and the opacities of one step */
    int priority, bound;
    float dims[3];
    uint32_t lut_k; /* outline ids: the index of its label table among the frame's */
} rvol;

/* The world's surfaces, as the shader sees them. */
typedef struct wsurf {
    const vv_world *w;
    float step;            /* sample distance where only surfaces are */
    const vv__shade *light;
    const vv__mesh_bvh *bvh; /* the meshes (ntris 0: none) */
    const vv__trace *tr;     /* the ray tracer, or NULL */
    float lip[MAXS];         /* vv__surf_lipschitz of each surface */
} wsurf;

/* The hit a surface or mesh leaves for the ray tracer: its unit normal, reflectance and
 * world point. */
typedef struct rhit {
    float n[3], refl, x[3];
} rhit;

/* mesh_next() of the shader: the next mesh hit after tmin, shaded; 1e30 when none. */
static float mesh_next(const wsurf *S, const float o[3], const float d[3], float tmin,
                       const float view[3], float c[4], rhit *hi)
{
    vv__mesh_hit h;
    if (S->bvh->ntris == 0 || !vv__mesh_trace(S->bvh, S->w, o, d, tmin, 1e30f, &h))
        return 1e30f;
    const vv_world_mesh *m = &S->w->meshes[h.mesh];
    float l = sqrtf(h.n[0] * h.n[0] + h.n[1] * h.n[1] + h.n[2] * h.n[2]);
    hi->refl = (float)m->reflectance;
    for (int a = 0; a < 3; a++) {
        hi->n[a] = l > 0 ? h.n[a] / l : 0;
        hi->x[a] = o[a] + d[a] * h.t;
    }
    if (S->tr) {
        float rgb[3] = {(float)m->color[0], (float)m->color[1], (float)m->color[2]};
        float k[4] = {(float)m->ka, (float)m->kd, (float)m->ks, (float)m->shininess};
        vv__trace_lit(S->tr, rgb, hi->n, view, k, hi->x, 1, c);
        c[3] = (float)m->opacity;
    } else {
        vv__mesh_shade(m, h.n, view, S->light, c);
    }
    return h.t;
}

/* What a ray has gathered. */
typedef struct rray {
    float acc[4];
    int hit;          /* iso: a surface was hit */
    uint32_t first[2]; /* outline: the first visible label (VV_OUTLINE_* and its id) */
    float best_mip, best_val;
    int best_vol;
    int labels;       /* the frame's label mode */
    float ert;
    int mode;
    const float *wo, *wd; /* the ray in world coordinates */
    /* Ray tracer: the weight of this ray in the pixel; whether it may leave a reflection;
     * the reflected ray it left (pend) and that ray's weight. */
    float wcur, pw;
    int allow, pend;
    float po[3], pd[3];
} rray;


static void ray_at(const float o[3], const float d[3], float t, float p[3])
{
    for (int a = 0; a < 3; a++)
        p[a] = o[a] + d[a] * t;
}

static void over(float acc[4], const float c[4])
{
    float w = (1.0f - acc[3]) * c[3];
    for (int k = 0; k < 3; k++)
        acc[k] += w * c[k];
    acc[3] += w;
}

static int ray_done(const rray *R)
{
    return (R->hit || R->acc[3] >= R->ert) &&
           (R->labels != VV_LABELS_OUTLINE || R->first[0] != VV_OUTLINE_NONE);
}

/* A surface or mesh hit composited: a reflective one gives (1 - reflectance) of its colour
 * and, the first on a ray that may still bounce, leaves its reflected ray. */
static void over_hit(rray *R, const wsurf *S, const float c[4], const rhit *h)
{
    float cc[4] = {c[0], c[1], c[2], c[3]};
    if (S->tr && h->refl > 0) {
        if (R->allow && !R->pend) {
            float dn = 0;
            for (int a = 0; a < 3; a++)
                dn += R->wd[a] * h->n[a];
            float side = dn < 0 ? 1.0f : -1.0f;
            for (int a = 0; a < 3; a++) {
                R->pd[a] = R->wd[a] - 2 * dn * h->n[a];
                R->po[a] = h->x[a] + side * h->n[a] * S->tr->eps;
            }
            R->pw = R->wcur * (1 - R->acc[3]) * c[3] * h->refl;
            R->pend = 1;
        }
        for (int a = 0; a < 3; a++)
            cc[a] *= 1 - h->refl;
    }
    over(R->acc, cc);
}

/* The world point of W's level-0 voxel position p. */
static void world_of(const rvol *W, const float p[3], float x[3])
{
    const double *m = W->pl.v2w;
    for (int a = 0; a < 3; a++)
        x[a] = (float)(m[4 * a] * p[0] + m[4 * a + 1] * p[1] + m[4 * a + 2] * p[2] + m[4 * a + 3]);
}

/* One sample of volume W (world index vi) at p = o + u t, the ray in the volume's level-0
 * voxel coordinates; dt is the distance back to the last sample in t, dtv the same in voxels.
 * Returns 1 with the colour and opacity to composite in c; updates the ray's MIP, iso hit and
 * outline id, and *prev, the label key of the last sample (label surfaces). single: the
 * segment is this volume's alone (DVR opacities from the step row). pw: the world point,
 * for a volume bounded by a surface (NULL: not checked). */
static int vsample(const rvol *W, int vi, rray *R, const wsurf *S, const float o[3],
                   const float u[3], float t, float dt, float dtv, int single,
                   const float view[3], const float *pw, uint64_t *prev, float c[4])
{
    const refvol *r = &W->r;
    const vv__shade *sh = &W->sh;
    const vv__trace *tr = S->tr;
    float p[3], x[3];
    ray_at(o, u, t, p);
    if (sh->cuts.n > 0 && vv__cut_away(&sh->cuts, p)) {
        *prev = KEY_NONE;
        return 0;
    }
    if (pw && W->bound > 0 && vv_surface_eval(S->w, W->bound - 1, pw) < 0)
        return 0;
    const int lm = sh->labels;
    if (lm == VV_LABELS_SURFACE || lm == VV_LABELS_COMPARE) {
        uint32_t k = key_at(r, sh, p);
        if (k == *prev)
            return 0;
        *prev = k;
        key_color(r, sh, k, c);
        if (c[3] <= 0)
            return 0;
        float g[3] = {0, 0, 0}, rgb[3];
        if (sh->shading) {
            /* The normal where the smoothed indicator crosses 1/2 (as the shader does: the
             * linear estimate between the two samples). */
            float ps[3] = {p[0], p[1], p[2]}, a = t - dt, pa[3];
            ray_at(o, u, a, pa);
            kbox kb;
            kbox_brick(r, p, &kb);
            float ib = indicator(r, sh, p, k, &kb), ia = indicator(r, sh, pa, k, &kb);
            if (ib >= 0.5f && ia < 0.5f)
                ray_at(o, u, a + dt * (0.5f - ia) / (ib - ia), ps);
            key_normal(r, sh, ps, k, &kb, g);
        }
        world_of(W, p, x);
        shade(sh, c, g, view, tr, x, 1, rgb);
        memcpy(c, rgb, sizeof rgb);
        return 1;
    }
    if (lm == VV_LABELS_OUTLINE) {
        if (R->first[0] == VV_OUTLINE_NONE) {
            uint32_t id = key_at(r, sh, p);
            if (vv_label_lut_opacity(r->lut, id) > 0) {
                R->first[0] = VV_OUTLINE_TABLE + W->lut_k;
                R->first[1] = id;
            }
        }
        if (R->hit || R->acc[3] >= R->ert)
            return 0;
    }
    int keep = 1;
    const float *lc = NULL;
    float lrgba[4];
    if (lm == VV_LABELS_TINT || lm == VV_LABELS_MASK) {
        vv_label_lut_color(r->lut, key_at(r, sh, p), lrgba);
        lc = lrgba;
        keep = lm == VV_LABELS_TINT || lc[3] > 0;
    }
    float v = sample(r, p);
    if (R->mode == VV_MODE_MIP) {
        if (keep && v / sh->type_max > R->best_mip) {
            R->best_mip = v / sh->type_max;
            R->best_val = v;
            R->best_vol = vi;
        }
        return 0;
    }
    if (R->mode == VV_MODE_ISO) {
        if (v < sh->iso || !keep)
            return 0;
        float a = t - dt, b = t, q[3];
        for (int k = 0; k < 8; k++) {
            float mid = 0.5f * (a + b);
            ray_at(o, u, mid, q);
            if (sample(r, q) >= sh->iso)
                b = mid;
            else
                a = mid;
        }
        float ph[3], g[3], rgb[3];
        ray_at(o, u, b, ph);
        vv_tf_lookup(W->tf, sh->iso, c);
        tint(sh, lc, c);
        grad(r, ph, sample(r, ph), 0.5f, g);
        world_of(W, ph, x);
        shade(sh, c, g, view, tr, x, 1, rgb);
        memcpy(c, rgb, sizeof rgb);
        c[3] = 1;
        R->hit = 1;
        return 1;
    }
    /* DVR and boundary: boundary enhancement scales the opacity before the step
     * correction. DVR takes the step row where the grid is the volume's own step. */
    int own = R->mode == VV_MODE_DVR && (single || fabsf(dtv - sh->step) <= 1e-5f * sh->step);
    if (own)
        vv__tf_lookup_in(W->step_tf + VV_TF_SIZE * 4, sh->type_max, v, c);
    else
        vv_tf_lookup(W->tf, v, c);
    tint(sh, lc, c);
    if (!keep || c[3] <= 0)
        return 0;
    if (R->mode == VV_MODE_DVR && !own)
        c[3] = 1.0f - powf(1.0f - c[3], dtv);
    float g[3] = {0, 0, 0}, rgb[3];
    if (sh->shading || R->mode == VV_MODE_BOUNDARY)
        grad(r, p, v, 0.5f, g);
    if (R->mode == VV_MODE_BOUNDARY) {
        float gw[3], gl = 0, gn = 0, dv;
        vv__grad_world(sh, g, gw);
        for (int a = 0; a < 3; a++) {
            gl += gw[a] * gw[a];
            gn += g[a] * g[a];
        }
        gl = sqrtf(gl);
        float gm = fminf(sqrtf(gn) / (0.25f * sh->type_max), 1.0f);
        if (gl > 1e-6f * sh->type_max)
            dv = 1.0f - fabsf((gw[0] * view[0] + gw[1] * view[1] + gw[2] * view[2]) / gl);
        else
            dv = 1.0f;
        c[3] = fminf(c[3] * (sh->bnd[0] + sh->bnd[1] * powf(gm, sh->bnd[2])) *
                         powf(dv, sh->view_dep),
                     1.0f);
        c[3] = 1.0f - powf(1.0f - c[3], dtv);
    }
    world_of(W, p, x);
    shade(sh, c, g, view, tr, x, 0, rgb);
    memcpy(c, rgb, sizeof rgb);
    return 1;
}

/* surf_hit() of the shader. */
static float surf_hit(const wsurf *S, int s, const float o[3], const float d[3], float t,
                      float dt, const float view[3], float c[4], rhit *hi)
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
    for (int k = 0; k < 3; k++) {
        c[k] = (float)sf->color[k];
        hi->n[k] = gl > 0 ? -g[k] / gl : 0;
        hi->x[k] = p[k];
    }
    hi->refl = (float)sf->reflectance;
    float rgb[3] = {c[0], c[1], c[2]};
    if (S->tr) {
        float k4[4] = {(float)sf->ka, (float)sf->kd, (float)sf->ks, (float)sf->shininess};
        vv__trace_lit(S->tr, rgb, hi->n, view, k4, p, 1, c);
    } else if (gl > 0) {
        vv__surface_lit(rgb, hi->n, view, S->light, (float)sf->ka, (float)sf->kd, (float)sf->ks,
                        (float)sf->shininess, c);
    }
    c[3] = (float)sf->opacity;
    return b;
}

/* The ray's volumes, sorted by entry (the nearest MAXA): world index, entry, exit, the ray
 * in voxel coordinates (p = vo + vl t, t the world distance) and |vl|. */
typedef struct rlist {
    int n;
    int act[MAXA];
    float ta[MAXA], tb[MAXA], vo[MAXA][3], vl[MAXA][3], len[MAXA];
    uint64_t prev[MAXA];
} rlist;

static void ray_volumes(const rvol *V, int nv, const float o[3], const float d[3], rlist *L)
{
    L->n = 0;
    for (int v = 0; v < nv; v++) {
        const double *w = V[v].pl.w2v;
        float a[3], u[3], lo[3] = {0, 0, 0}, t0, t1;
        for (int i = 0; i < 3; i++) {
            a[i] = (float)w[4 * i] * o[0] + (float)w[4 * i + 1] * o[1] +
                   (float)w[4 * i + 2] * o[2] + (float)w[4 * i + 3];
            u[i] = (float)w[4 * i] * d[0] + (float)w[4 * i + 1] * d[1] + (float)w[4 * i + 2] * d[2];
        }
        if (!vv__ray_box(a, u, lo, V[v].dims, &t0, &t1) || t1 <= fmaxf(t0, 0))
            continue;
        t0 = fmaxf(t0, 0);
        int j = L->n;
        if (L->n == MAXA) {
            if (t0 >= L->ta[MAXA - 1])
                continue;
            j = MAXA - 1;
        } else {
            L->n++;
        }
        for (; j > 0 && L->ta[j - 1] > t0; j--) {
            L->act[j] = L->act[j - 1];
            L->ta[j] = L->ta[j - 1];
            L->tb[j] = L->tb[j - 1];
            L->len[j] = L->len[j - 1];
            memcpy(L->vo[j], L->vo[j - 1], sizeof L->vo[j]);
            memcpy(L->vl[j], L->vl[j - 1], sizeof L->vl[j]);
        }
        L->act[j] = v;
        L->ta[j] = t0;
        L->tb[j] = t1;
        memcpy(L->vo[j], a, sizeof a);
        memcpy(L->vl[j], u, sizeof u);
        L->len[j] = sqrtf(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    }
    for (int i = 0; i < L->n; i++)
        L->prev[i] = KEY_NONE;
}

/* One ray of the pixel: the camera's, or a reflected one (B: its weight and whether it may
 * reflect again; receives the reflection it leaves). */
typedef struct rbounce {
    float wcur;
    int allow, pend;
    float po[3], pd[3], pw;
} rbounce;

static void cast_once(const rvol *V, int nv, const wsurf *S, const vv_render_settings *s,
                      int labels, const float o[3], const float d[3], int px, int py,
                      float out[4], uint32_t first[2], rbounce *B)
{
    const float step = (float)(s->step_vox > 0 ? s->step_vox : 0.5);
    rray R = {.first = {VV_OUTLINE_NONE, 0}, .best_mip = -1, .best_vol = -1, .labels = labels,
              .ert = (float)(s->ert > 0 ? s->ert : 0.99), .mode = (int)s->mode, .wo = o,
              .wd = d, .wcur = B->wcur, .allow = B->allow};
    B->pend = 0;
    rlist L;
    ray_volumes(V, nv, o, d, &L);
    float tmin = 1e30f, tmax = -1e30f, dtj = 1e30f;
    for (int i = 0; i < L.n; i++) {
        tmin = fminf(tmin, L.ta[i]);
        tmax = fmaxf(tmax, L.tb[i]);
        dtj = fminf(dtj, step / L.len[i]);
    }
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
    if (dtj > 1e29f)
        dtj = S->step;
    memset(out, 0, 4 * sizeof(float));
    first[0] = VV_OUTLINE_NONE;
    first[1] = 0;
    float view[3] = {-d[0], -d[1], -d[2]};
    float mc[4];
    rhit mh, hh[MAXS];
    float mt = mesh_next(S, o, d, 0.0f, view, mc, &mh);
    if (mt < 1e29f) {
        tmin = fminf(tmin, mt);
        tmax = fmaxf(tmax, mt);
    }
    if (tmax < tmin)
        return;
    /* One volume: samples from its entry. Several or surfaces: on a grid from the eye of the
     * step of the finest voxel, which each segment takes up where it starts. */
    const float jit = s->jitter ? vv__jitter((uint32_t)px, (uint32_t)py) : 0.0f;
    const int of_one = nv == 1 && w->surface_count == 0 && S->bvh->ntris == 0;
    float t = of_one ? tmin + dtj * jit : -1e30f;
    if (!of_one)
        dtj = S->step;
    float sg = tmin;
    for (int seg = 0; seg < 2 * (MAXA + MAXS) + 132 && sg < tmax && !ray_done(&R); seg++) {
        float te = tmax;
        int nact = 0, one = 0, surf = 0;
        for (int i = 0; i < L.n; i++) {
            if (L.ta[i] > sg) {
                te = fminf(te, L.ta[i]);
            } else if (sg < L.tb[i]) {
                nact++;
                one = i;
                te = fminf(te, L.tb[i]);
            }
        }
        for (int k = 0; k < w->surface_count; k++) {
            if (sa[k] > sg) {
                te = fminf(te, sa[k]);
            } else if (sg < sb[k]) {
                surf = 1;
                te = fminf(te, sb[k]);
            }
        }
        if (mt < te)
            te = fmaxf(mt, sg); /* the segment ends at the next mesh hit */
        if ((nact > 0 || surf) && t < sg)
            t = (ceilf(sg / dtj - jit) + jit) * dtj;
        if (nact == 0 && !surf) {
            /* a gap: no samples */
        } else if (nact == 1 && !surf && V[L.act[one]].bound == 0) {
            /* One volume: its own grid, in its voxels. */
            const rvol *W = &V[L.act[one]];
            float len = L.len[one], u[3], dt = W->sh.step;
            for (int a = 0; a < 3; a++)
                u[a] = L.vl[one][a] / len;
            float tv = t * len, t1 = te * len;
            for (; tv < t1; tv += dt) {
                if ((R.hit || R.acc[3] >= R.ert) &&
                    (W->sh.labels != VV_LABELS_OUTLINE || R.first[0] != VV_OUTLINE_NONE))
                    break;
                float c[4];
                if (vsample(W, L.act[one], &R, S, L.vo[one], u, tv, dt, dt, 1, view, NULL,
                            &L.prev[one], c))
                    over(R.acc, c);
            }
            t = tv / len;
        } else {
            /* Several: one grid as fine as the finest of them. */
            float dt = 1e30f;
            for (int i = 0; i < L.n; i++)
                if (L.ta[i] <= sg && sg < L.tb[i])
                    dt = fminf(dt, step / L.len[i]);
            if (dt > 1e29f)
                dt = S->step;
            for (float n = 1; t < te && !ray_done(&R); t += n * dt) {
                float ht[MAXS], hc[MAXS][4], pw[3], skip = 1e30f;
                int nh = 0;
                ray_at(o, d, t, pw);
                for (int k = 0; k < w->surface_count; k++) {
                    if (t < sa[k] || t >= sb[k])
                        continue;
                    float f = vv_surface_eval(w, k, pw);
                    skip = fminf(skip, vv__surf_skip(f, S->lip[k], dt));
                    if (sprev[k] < 0 && f >= 0 && t - dt >= sa[k]) {
                        float c[4];
                        rhit h;
                        float th = surf_hit(S, k, o, d, t, dt, view, c, &h);
                        int j = nh++;
                        for (; j > 0 && ht[j - 1] > th; j--) {
                            ht[j] = ht[j - 1];
                            memcpy(hc[j], hc[j - 1], sizeof hc[j]);
                            hh[j] = hh[j - 1];
                        }
                        ht[j] = th;
                        memcpy(hc[j], c, sizeof c);
                        hh[j] = h;
                    }
                    sprev[k] = f;
                }
                for (int j = 0; j < nh; j++)
                    over_hit(&R, S, hc[j], &hh[j]);
                int top = INT32_MIN;
                float csum[3] = {0, 0, 0}, asum = 0, keep = 1;
                for (int i = 0; i < L.n; i++) {
                    if (t < L.ta[i] || t >= L.tb[i])
                        continue;
                    const rvol *W = &V[L.act[i]];
                    float c[4];
                    if (!vsample(W, L.act[i], &R, S, L.vo[i], L.vl[i], t, dt, dt * L.len[i], 0,
                                 view, pw, &L.prev[i], c))
                        continue;
                    if (W->priority < top)
                        continue;
                    if (W->priority > top) {
                        top = W->priority;
                        csum[0] = csum[1] = csum[2] = 0;
                        asum = 0;
                        keep = 1;
                    }
                    for (int k = 0; k < 3; k++)
                        csum[k] += c[3] * c[k];
                    asum += c[3];
                    keep *= 1.0f - c[3];
                }
                if (asum > 0) {
                    float c[4] = {csum[0] / asum, csum[1] / asum, csum[2] / asum, 1.0f - keep};
                    over(R.acc, c);
                }
                /* Where no volume's box holds t, the samples no surface can cross are
                 * skipped (as the shader does). */
                int inside = 0;
                for (int i = 0; i < L.n; i++)
                    inside |= L.ta[i] <= t && t < L.tb[i];
                n = 1;
                if (!inside && skip < 1e29f)
                    n = fmaxf(1.0f, fminf(skip, floorf((te - t) / dt)));
            }
        }
        sg = te;
        /* The mesh hits reached, in depth order after the samples before them. */
        for (int k = 0; k < 64 && mt <= sg && !ray_done(&R); k++) {
            over_hit(&R, S, mc, &mh);
            mt = mesh_next(S, o, d, mt, view, mc, &mh);
        }
    }
    for (int k = 0; k < 64 && mt < 1e29f && !ray_done(&R); k++) {
        over_hit(&R, S, mc, &mh);
        mt = mesh_next(S, o, d, mt, view, mc, &mh);
    }
    if (R.mode == VV_MODE_MIP) {
        if (R.best_vol >= 0 && R.best_val > 0) {
            vv_tf_lookup(V[R.best_vol].tf, R.best_val, out);
            out[3] = 1;
        }
    } else {
        memcpy(out, R.acc, sizeof R.acc);
    }
    memcpy(first, R.first, sizeof R.first);
    B->pend = R.pend;
    B->pw = R.pw;
    memcpy(B->po, R.po, sizeof B->po);
    memcpy(B->pd, R.pd, sizeof B->pd);
}

/* The pixel: its camera ray and, with the ray tracer, the reflections it leaves, each
 * adding its colour over the background at its weight. */
static void cast_ray(const rvol *V, int nv, const wsurf *S, const vv_render_settings *s,
                     int labels, const float o[3], const float d[3], int px, int py,
                     float out[4], uint32_t first[2])
{
    const int nb = S->tr ? S->tr->bounces : 0;
    rbounce B = {.wcur = 1, .allow = nb > 0};
    cast_once(V, nv, S, s, labels, o, d, px, py, out, first, &B);
    for (int b = 1; b <= nb && B.pend && B.pw > 0; b++) {
        float ro[3], rd[3], c[4];
        uint32_t f2[2];
        memcpy(ro, B.po, sizeof ro);
        memcpy(rd, B.pd, sizeof rd);
        float wgt = B.pw;
        B.wcur = wgt;
        B.allow = b < nb;
        cast_once(V, nv, S, s, labels, ro, rd, px, py, c, f2, &B);
        for (int a = 0; a < 3; a++)
            out[a] += wgt * (c[a] + (1 - c[3]) * S->tr->bg[a]);
    }
}

/* The volumes' transmittance of the segment p -> q for the shadow grid (the shader's
 * seg_volumes()): vv__trace_samples() samples, every volume's opacity at each. */
typedef struct segctx {
    const rvol *V;
    int nv;
    const vv_world *w;
    const vv__trace *tr;
    int iso;
} segctx;

static float seg_volumes(void *ctx, const float p[3], const float q[3])
{
    const segctx *c = ctx;
    float d[3], len = 0;
    for (int a = 0; a < 3; a++) {
        d[a] = q[a] - p[a];
        len += d[a] * d[a];
    }
    len = sqrtf(len);
    if (len <= 0)
        return 1;
    int m = vv__trace_samples(c->tr, len);
    float ds = len / (float)m, T = 1;
    for (int v = 0; v < c->nv; v++) {
        const rvol *W = &c->V[v];
        const double *w2v = W->pl.w2v;
        float vl = 0;
        for (int a = 0; a < 3; a++) {
            float e = (float)(w2v[4 * a] * d[0] + w2v[4 * a + 1] * d[1] + w2v[4 * a + 2] * d[2]);
            vl += e * e;
        }
        vl = sqrtf(vl) / len; /* voxels per world unit along the segment */
        for (int j = 0; j < m && T > 0; j++) {
            float x[3], pv[3];
            for (int a = 0; a < 3; a++)
                x[a] = p[a] + d[a] * ((float)j + 0.5f) / (float)m;
            int in = 1;
            for (int a = 0; a < 3; a++) {
                pv[a] = (float)(w2v[4 * a] * x[0] + w2v[4 * a + 1] * x[1] +
                                w2v[4 * a + 2] * x[2] + w2v[4 * a + 3]);
                in &= pv[a] >= 0 && pv[a] < W->dims[a];
            }
            if (!in || (W->sh.cuts.n > 0 && vv__cut_away(&W->sh.cuts, pv)) ||
                (W->bound > 0 && vv_surface_eval(c->w, W->bound - 1, x) < 0))
                continue;
            float val = sample(&W->r, pv), a;
            if (c->iso) {
                a = val >= W->sh.iso ? 1.0f : 0.0f;
            } else {
                float rgba[4];
                vv_tf_lookup(W->tf, val, rgba);
                a = rgba[3] > 0 ? 1.0f - powf(1.0f - rgba[3], ds * vl) : 0.0f;
            }
            T *= 1.0f - a;
        }
    }
    return T;
}

/* Reads level 0 of a channel into memory (labels widened to u32). */
static int read_channel(const vv_volume_desc *vd, int ch, int widen, void **out, vv_error *err)
{
    const vv_store_meta *m = vv_store_meta_get(vd->store);
    size_t n = m->dims[0] * m->dims[1] * m->dims[2];
    size_t es = vv_type_size(m->ch[ch].type);
    *out = malloc(n * (widen ? 4 : es));
    if (*out == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "reference renderer: no memory for %zu voxels", n);
    uint64_t lo[3] = {0, 0, 0};
    int rc = vv_store_region_read(vd->store, ch, 0, lo, m->dims, *out, err);
    if (rc != VV_OK) {
        free(*out);
        *out = NULL;
        return rc;
    }
    if (widen && es == 1)
        for (size_t i = n; i-- > 0;)
            ((uint32_t *)*out)[i] = ((const uint8_t *)*out)[i];
    else if (widen && es == 2)
        for (size_t i = n; i-- > 0;)
            ((uint32_t *)*out)[i] = ((const uint16_t *)*out)[i];
    return VV_OK;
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
    /* Stored gradients when every volume has them (one gradient atlas for all, as the GPU
     * renderer has). */
    int grads = 1, drawn = 0;
    for (int k = 0; k < nv; k++) {
        const vv_volume_desc *vd = &w->volumes[vis[k]];
        const vv_store_meta *m = vv_store_meta_get(vd->store);
        grads &= m->ch[VV_CH_GRADIENT].present;
        drawn |= vv__label_mode(vd, s) != VV_LABELS_NONE;
    }
    if (s->labels != VV_LABELS_NONE && !drawn)
        return vv_error_set(err, VV_EINVAL, 0, "%s: the store lacks the label channel drawn",
                            vv_store_path(w->volumes[vis[0]].store));
    rvol *V = calloc((size_t)nv, sizeof *V);
    const vv_label_lut **luts = calloc((size_t)nv, sizeof *luts);
    if (V == NULL || luts == NULL) {
        free(V);
        free(luts);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    int rc = VV_OK, nluts = 0;
    for (int k = 0; k < nv && rc == VV_OK; k++) {
        const vv_volume_desc *vd = &w->volumes[vis[k]];
        const vv_store_meta *m = vv_store_meta_get(vd->store);
        rvol *W = &V[k];
        rc = read_channel(vd, VV_CH_SCALAR, 0, &W->data, err);
        W->r = (refvol){W->data, m->ch[VV_CH_SCALAR].type == VV_TYPE_U8,
                        {(int64_t)m->dims[0], (int64_t)m->dims[1], (int64_t)m->dims[2]},
                        NULL, 0, NULL, NULL, m->brick, m->apron, NULL};
        if (rc == VV_OK && grads) {
            rc = read_channel(vd, VV_CH_GRADIENT, 0, (void **)&W->gdata, err);
            W->r.grad = W->gdata;
            W->r.grad_scale = (float)(m->ch[VV_CH_GRADIENT].gradient_max / 2048.0);
        }
        vv__shade_setup(&W->sh, w, vis[k], s);
        int draws = W->sh.labels != VV_LABELS_NONE;
        for (int c = 0; c < 2 && rc == VV_OK && draws; c++) {
            int ch = c ? VV_CH_LABEL2 : VV_CH_LABEL;
            if (m->ch[ch].present)
                rc = read_channel(vd, ch, 1, (void **)&W->labs[c], err);
        }
        if (draws) {
            W->r.la = W->labs[0];
            W->r.lb = W->labs[1];
            W->r.lut = vd->lut;
            int j = 0;
            while (j < nluts && luts[j] != vd->lut)
                j++;
            if (j == nluts)
                luts[nluts++] = vd->lut;
            W->lut_k = (uint32_t)j;
        }
        vv__place_make(&W->pl, vd, m);
        W->tf = vd->tf;
        vv__tf_step_rows(vv_tf_table(vd->tf), W->sh.step, 1, W->step_tf);
        W->priority = vd->priority;
        W->bound = vd->bound;
        for (int a = 0; a < 3; a++)
            W->dims[a] = (float)m->dims[a];
    }
    int labels = nluts > 0 ? s->labels : VV_LABELS_NONE;
    vv__cam cam;
    vv__cam_setup(&cam, v);
    vv__mesh_bvh bvh = {0};
    if (rc == VV_OK)
        rc = vv__mesh_bvh_build(&bvh, w, err);
    wsurf S = {.w = w, .step = vv__surf_step(w, s->step_vox), .light = &V[0].sh, .bvh = &bvh};
    for (int k = 0; k < w->surface_count && k < MAXS; k++)
        S.lip[k] = vv__surf_lipschitz(w, k);
    vv__trace tr = {0};
    if (rc == VV_OK && s->trace && (rc = vv__trace_setup(&tr, w, &bvh, s, err)) == VV_OK) {
        segctx sc = {V, nv, w, &tr, s->mode == VV_MODE_ISO};
        rc = vv__trace_sweep(&tr, w, &bvh, seg_volumes, &sc, err);
        S.tr = &tr;
    }
    uint32_t *ids = NULL;
    out->width = v->width;
    out->height = v->height;
    if (rc == VV_OK) {
        out->rgba = calloc((size_t)v->width * v->height * 4, sizeof(float));
        ids = malloc((size_t)v->width * v->height * 2 * sizeof *ids);
        if (out->rgba == NULL || ids == NULL)
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    for (int py = 0; rc == VV_OK && py < v->height; py++)
        for (int px = 0; px < v->width; px++) {
            float o[3], d[3];
            vv__cam_ray(&cam, px, py, o, d);
            size_t i = (size_t)py * v->width + px;
            cast_ray(V, nv, &S, s, labels, o, d, px, py, out->rgba + 4 * i, ids + 2 * i);
        }
    if (rc == VV_OK && labels == VV_LABELS_OUTLINE)
        vv__outline_apply(out, ids, luts, nluts);
    for (int k = 0; k < nv; k++) {
        free(V[k].data);
        free(V[k].gdata);
        free(V[k].labs[0]);
        free(V[k].labs[1]);
    }
    free(V);
    free(luts);
    free(ids);
    vv__mesh_bvh_free(&bvh);
    vv__trace_free(&tr);
    if (rc != VV_OK)
        vv_image_free(out);
    return rc;
}
