/*
 * render_trace.c - the ray tracer's shared parts (docs/ALGORITHMS.md, "Ray tracing"): the
 * world's lights, the per-light transmittance grid (its geometry, the plane-by-plane sweep
 * that fills it, its trilinear lookup) and shading with every light and its shadow. The
 * shader (raycast.comp.glsl, TRACE and SHADOW_PASS) does the same arithmetic; the CPU
 * reference renderer fills its grids with vv__trace_sweep().
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "render_private.h"

static void box_grow(double lo[3], double hi[3], const double a[3], const double b[3])
{
    for (int k = 0; k < 3; k++) {
        lo[k] = fmin(lo[k], a[k]);
        hi[k] = fmax(hi[k], b[k]);
    }
}

/* The plan of light l: the sweep axis, the plane it starts from and the fronts. */
static void plan(vv__trace *t, int l)
{
    const vv__tlight *L = &t->l[l];
    float d[3];
    for (int k = 0; k < 3; k++)
        d[k] = L->point ? L->v[k] - (t->lo[k] + 0.5f * t->h * (float)(t->n[k] - 1)) : L->v[k];
    int a = 0;
    for (int k = 1; k < 3; k++)
        if (fabsf(d[k]) > fabsf(d[a]))
            a = k;
    int n = t->n[a], i0;
    if (!L->point) {
        i0 = d[a] > 0 ? n - 1 : 0;
    } else {
        float u = roundf((L->v[a] - t->lo[a]) / t->h);
        i0 = u < 0 ? 0 : u > (float)(n - 1) ? n - 1 : (int)u;
    }
    t->axis[l] = a;
    t->i0[l] = i0;
    t->fronts[l] = (i0 > n - 1 - i0 ? i0 : n - 1 - i0) + 1;
}

int vv__trace_setup(vv__trace *t, const vv_world *w, const vv__mesh_bvh *bvh,
                    const vv_render_settings *s, vv_error *err)
{
    memset(t, 0, sizeof *t);
    if (s->mode != VV_MODE_DVR && s->mode != VV_MODE_ISO)
        return vv_error_set(err, VV_EINVAL, 0, "the ray tracer draws dvr or iso, not %s",
                            s->mode == VV_MODE_MIP ? "mip" : "boundary");
    if (s->labels != VV_LABELS_NONE && s->labels != VV_LABELS_TINT &&
        s->labels != VV_LABELS_OUTLINE)
        return vv_error_set(err, VV_EINVAL, 0,
                            "the ray tracer draws the labels as tint or outline (or none)");
    for (int i = 0; i < w->light_count && i < VV_MAX_LIGHTS; i++) {
        const vv_light *L = &w->lights[i];
        vv__tlight *o = &t->l[t->nl];
        double n = 0, k = L->intensity > 0 ? L->intensity : 1;
        for (int a = 0; a < 3; a++) {
            n += L->vec[a] * L->vec[a];
            o->color[a] = (float)(L->color[a] * k);
            o->att[a] = (float)L->attenuation[a];
        }
        o->point = !L->directional;
        n = sqrt(n);
        if (!o->point && n == 0)
            continue;
        for (int a = 0; a < 3; a++)
            o->v[a] = (float)(o->point ? L->vec[a] : L->vec[a] / n);
        if (o->point && o->att[0] == 0 && o->att[1] == 0 && o->att[2] == 0)
            o->att[0] = 1;
        t->nl++;
    }
    t->shadows = s->shadows && t->nl > 0;
    t->bounces = s->bounces < 0                      ? 0
                 : s->bounces > VV_TRACE_MAX_BOUNCES ? VV_TRACE_MAX_BOUNCES
                                                     : s->bounces;
    for (int a = 0; a < 3; a++)
        t->bg[a] = (float)w->background[a];
    /* The grid over everything that can cast a shadow, one cell of margin around it. */
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int i = 0; i < w->volume_count; i++) {
        if (w->volumes[i].hidden)
            continue;
        double a[3], b[3];
        vv_world_volume_box(w, i, a, b);
        box_grow(lo, hi, a, b);
    }
    for (int i = 0; i < w->surface_count; i++)
        if (!w->surfaces[i].hidden && isfinite(w->surfaces[i].lo[0]))
            box_grow(lo, hi, w->surfaces[i].lo, w->surfaces[i].hi);
    if (bvh && bvh->nnodes > 0) {
        double a[3], b[3];
        for (int k = 0; k < 3; k++) {
            a[k] = bvh->nodes[0].lo[k];
            b[k] = bvh->nodes[0].hi[k];
        }
        box_grow(lo, hi, a, b);
    }
    double ext = 0, diag = 0;
    for (int k = 0; k < 3; k++) {
        if (!(hi[k] >= lo[k]))
            lo[k] = hi[k] = 0;
        ext = fmax(ext, hi[k] - lo[k]);
        diag += (hi[k] - lo[k]) * (hi[k] - lo[k]);
    }
    int res = s->shadow_res > 0 ? s->shadow_res : 64;
    t->h = (float)(ext > 0 ? ext / res : 1);
    for (int k = 0; k < 3; k++) {
        t->lo[k] = (float)lo[k] - t->h;
        t->n[k] = (int)ceil((hi[k] - lo[k]) / t->h - 1e-6) + 3;
    }
    t->eps = (float)(1e-4 * sqrt(diag));
    double bytes = 4.0 * t->n[0] * t->n[1] * t->n[2] * (t->nl > 0 ? t->nl : 1);
    if (t->shadows && bytes > 1024.0 * 1024 * 1024)
        return vv_error_set(err, VV_EBUDGET, 0,
                            "shadow grids of %.0f MiB (%d x %d x %d points, %d lights): lower "
                            "--shadow-res",
                            bytes / (1024.0 * 1024), t->n[0], t->n[1], t->n[2], t->nl);
    for (int l = 0; l < t->nl; l++)
        plan(t, l);
    return VV_OK;
}

int vv__trace_back(const vv__trace *t, int l, const float p[3], float q[3])
{
    const vv__tlight *L = &t->l[l];
    int a = t->axis[l], ip = (int)roundf((p[a] - t->lo[a]) / t->h), jp;
    if (L->point) {
        float da = L->v[a] - p[a];
        if (fabsf(da) <= t->h) {
            memcpy(q, L->v, 3 * sizeof *q);
            return -1;
        }
        float f = t->h / fabsf(da);
        for (int k = 0; k < 3; k++)
            q[k] = p[k] + (L->v[k] - p[k]) * f;
        jp = ip + (da > 0 ? 1 : -1);
    } else {
        float f = t->h / fabsf(L->v[a]);
        for (int k = 0; k < 3; k++)
            q[k] = p[k] + L->v[k] * f;
        jp = ip + (L->v[a] > 0 ? 1 : -1);
    }
    if (jp < 0 || jp >= t->n[a])
        return -1;
    for (int k = 0; k < 3; k++) {
        if (k == a)
            continue;
        float u = (q[k] - t->lo[k]) / t->h;
        if (!(u >= 0 && u <= (float)(t->n[k] - 1)))
            return -1;
    }
    return jp;
}

static size_t grid_index(const vv__trace *t, int i, int j, int k)
{
    return (size_t)i + (size_t)t->n[0] * ((size_t)j + (size_t)t->n[1] * (size_t)k);
}

float vv__trace_shadow(const vv__trace *t, int l, const float x[3])
{
    if (t->T == NULL)
        return 1;
    float u[3], f[3];
    int i[3];
    for (int k = 0; k < 3; k++) {
        u[k] = (x[k] - t->lo[k]) / t->h;
        if (!(u[k] >= 0 && u[k] <= (float)(t->n[k] - 1)))
            return 1;
        float fl = floorf(u[k]);
        i[k] = (int)fl;
        if (i[k] > t->n[k] - 2)
            i[k] = t->n[k] - 2;
        f[k] = u[k] - (float)i[k];
    }
    const float *g = t->T + (size_t)l * (size_t)t->n[0] * t->n[1] * t->n[2];
    float s = 0;
    for (int c = 0; c < 8; c++) {
        int d0 = c & 1, d1 = (c >> 1) & 1, d2 = c >> 2;
        float wgt = (d0 ? f[0] : 1 - f[0]) * (d1 ? f[1] : 1 - f[1]) * (d2 ? f[2] : 1 - f[2]);
        s += wgt * g[grid_index(t, i[0] + d0, i[1] + d1, i[2] + d2)];
    }
    return s;
}

float vv__trace_geometry(const vv_world *w, const vv__mesh_bvh *bvh, const float p[3],
                         const float q[3])
{
    float T = 1;
    for (int s = 0; s < w->surface_count; s++) {
        const vv_surface *sf = &w->surfaces[s];
        if (sf->hidden)
            continue;
        int in = 1;
        for (int k = 0; k < 3; k++)
            in &= p[k] >= sf->lo[k] && p[k] <= sf->hi[k] && q[k] >= sf->lo[k] && q[k] <= sf->hi[k];
        if (in && (vv_surface_eval(w, s, p) >= 0) != (vv_surface_eval(w, s, q) >= 0))
            T *= 1.0f - (float)sf->opacity;
    }
    if (bvh == NULL || bvh->ntris == 0)
        return T;
    float d[3], len = 0;
    for (int k = 0; k < 3; k++) {
        d[k] = q[k] - p[k];
        len += d[k] * d[k];
    }
    len = sqrtf(len);
    if (len <= 0)
        return T;
    for (int k = 0; k < 3; k++)
        d[k] /= len;
    float tmin = 0;
    vv__mesh_hit h;
    for (int k = 0; k < 16 && T > 0 && vv__mesh_trace(bvh, w, p, d, tmin, len, &h); k++) {
        T *= 1.0f - (float)w->meshes[h.mesh].opacity;
        tmin = h.t;
    }
    return T;
}

int vv__trace_sweep(vv__trace *t, const vv_world *w, const vv__mesh_bvh *bvh,
                    float (*seg)(void *ctx, const float p[3], const float q[3]), void *ctx,
                    vv_error *err)
{
    free(t->T);
    t->T = NULL;
    if (!t->shadows)
        return VV_OK;
    size_t per = (size_t)t->n[0] * t->n[1] * t->n[2];
    t->T = malloc(per * (size_t)t->nl * sizeof *t->T);
    if (t->T == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the shadow grid (%zu points)",
                            per * (size_t)t->nl);
    for (int l = 0; l < t->nl; l++) {
        float *g = t->T + (size_t)l * per;
        int a = t->axis[l], b = (a + 1) % 3, c = (a + 2) % 3;
        for (int fr = 0; fr < t->fronts[l]; fr++)
            for (int side = 0; side < 2; side++) {
                if (fr == 0 && side == 1)
                    continue;
                int ip = t->i0[l] + (side ? fr : -fr);
                if (ip < 0 || ip >= t->n[a])
                    continue;
                for (int jc = 0; jc < t->n[c]; jc++)
                    for (int jb = 0; jb < t->n[b]; jb++) {
                        int id[3];
                        id[a] = ip;
                        id[b] = jb;
                        id[c] = jc;
                        float p[3], q[3];
                        for (int k = 0; k < 3; k++)
                            p[k] = t->lo[k] + t->h * (float)id[k];
                        int jp = vv__trace_back(t, l, p, q);
                        float prev = 1;
                        if (jp >= 0) {
                            /* Bilinear on plane jp. */
                            float ub = (q[b] - t->lo[b]) / t->h, uc = (q[c] - t->lo[c]) / t->h;
                            int ib = (int)floorf(ub), ic = (int)floorf(uc);
                            ib = ib > t->n[b] - 2 ? t->n[b] - 2 : ib;
                            ic = ic > t->n[c] - 2 ? t->n[c] - 2 : ic;
                            float fb = ub - (float)ib, fc = uc - (float)ic;
                            prev = 0;
                            for (int e = 0; e < 4; e++) {
                                int k[3];
                                k[a] = jp;
                                k[b] = ib + (e & 1);
                                k[c] = ic + (e >> 1);
                                prev += ((e & 1) ? fb : 1 - fb) * ((e >> 1) ? fc : 1 - fc) *
                                        g[grid_index(t, k[0], k[1], k[2])];
                            }
                        }
                        g[grid_index(t, id[0], id[1], id[2])] =
                            prev * seg(ctx, p, q) * vv__trace_geometry(w, bvh, p, q);
                    }
            }
    }
    return VV_OK;
}

void vv__trace_lit(const vv__trace *t, const float rgb[3], const float n[3], const float view[3],
                   const float k[4], const float x[3], int hard, float out[3])
{
    for (int a = 0; a < 3; a++)
        out[a] = rgb[a] * k[0];
    int oriented = n[0] != 0 || n[1] != 0 || n[2] != 0;
    for (int l = 0; l < (t->nl > 0 ? t->nl : 1); l++) {
        float L[3], att = 1, col[3] = {1, 1, 1};
        if (t->nl == 0) {
            memcpy(L, view, sizeof L);
        } else if (t->l[l].point) {
            float dl = 0;
            for (int a = 0; a < 3; a++) {
                L[a] = t->l[l].v[a] - x[a];
                dl += L[a] * L[a];
            }
            dl = sqrtf(dl);
            if (dl <= 0)
                continue;
            for (int a = 0; a < 3; a++)
                L[a] /= dl;
            float q = t->l[l].att[0] + t->l[l].att[1] * dl + t->l[l].att[2] * dl * dl;
            att = q > 0 ? 1.0f / q : 1.0f;
        } else {
            memcpy(L, t->l[l].v, sizeof L);
        }
        if (t->nl > 0)
            memcpy(col, t->l[l].color, sizeof col);
        float d = 1, sp = 0, nl = 0;
        if (oriented) {
            float H[3], hn = 0, nh = 0;
            for (int a = 0; a < 3; a++) {
                nl += n[a] * L[a];
                H[a] = L[a] + view[a];
                hn += H[a] * H[a];
                nh += n[a] * H[a];
            }
            d = fabsf(nl);
            hn = sqrtf(hn);
            sp = hn > 0 ? k[2] * powf(fabsf(nh / hn), k[3]) : 0;
        }
        float S = 1;
        if (t->shadows && t->nl > 0) {
            float y[3], s = hard && oriented ? (nl >= 0 ? 1.75f : -1.75f) * t->h : t->h;
            for (int a = 0; a < 3; a++)
                y[a] = x[a] + (hard && oriented ? n[a] : L[a]) * s;
            S = vv__trace_shadow(t, l, y);
        }
        for (int a = 0; a < 3; a++)
            out[a] += S * att * col[a] * (rgb[a] * k[1] * d + sp);
    }
}

void vv__trace_free(vv__trace *t)
{
    free(t->T);
    t->T = NULL;
}
