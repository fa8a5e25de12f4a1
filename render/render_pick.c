/*
 * render_pick.c - what a pixel shows, for picking in the viewer (docs/SERVE.md, "/api/pick"):
 * along the pixel's camera ray, the first point where a volume's TF opacity (composited
 * along the ray, level-0 voxels read from the store) reaches a threshold, the first crossing
 * of a functionally defined surface and the first mesh hit; the nearest of them.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "render_private.h"

/* One level-0 brick of a volume's scalar channel, read when a sample leaves the last. */
typedef struct brick_cache {
    vv_store *s;
    uint64_t B, dims[3], lo[3], n[3];
    int have, u8;
    void *buf;
} brick_cache;

static int voxel_at(brick_cache *c, const int64_t q[3], float *v, vv_error *err)
{
    int in = c->have;
    for (int a = 0; a < 3 && in; a++)
        in = (uint64_t)q[a] >= c->lo[a] && (uint64_t)q[a] < c->lo[a] + c->n[a];
    if (!in) {
        for (int a = 0; a < 3; a++) {
            c->lo[a] = (uint64_t)q[a] / c->B * c->B;
            c->n[a] = c->lo[a] + c->B > c->dims[a] ? c->dims[a] - c->lo[a] : c->B;
        }
        c->have = 0;
        uint64_t hi[3] = {c->lo[0] + c->n[0], c->lo[1] + c->n[1], c->lo[2] + c->n[2]};
        int rc = vv_store_region_read(c->s, VV_CH_SCALAR, 0, c->lo, hi, c->buf, err);
        if (rc != VV_OK)
            return rc;
        c->have = 1;
    }
    size_t i = (size_t)(q[0] - (int64_t)c->lo[0]) +
               c->n[0] * ((size_t)(q[1] - (int64_t)c->lo[1]) +
                          c->n[1] * (size_t)(q[2] - (int64_t)c->lo[2]));
    *v = c->u8 ? (float)((const uint8_t *)c->buf)[i] : (float)((const uint16_t *)c->buf)[i];
    return VV_OK;
}

/* The first point of volume vi along o + d t where the composited opacity reaches alpha:
 * 1 with t, the voxel and its stored value; 0 when none. */
static int pick_volume(const vv_world *w, int vi, const float o[3], const float d[3],
                       float alpha, float *t_out, int64_t vox[3], float *value, vv_error *err)
{
    const vv_volume_desc *vd = &w->volumes[vi];
    const vv_store_meta *m = vv_store_meta_get(vd->store);
    vv__place pl;
    vv__place_make(&pl, vd, m);
    vv__cuts cuts;
    vv__cuts_setup(&cuts, w, vi);
    float a[3], u[3], lo[3] = {0, 0, 0}, hi[3], t0, t1;
    for (int i = 0; i < 3; i++) {
        const double *r = pl.w2v + 4 * i;
        a[i] = (float)(r[0] * o[0] + r[1] * o[1] + r[2] * o[2] + r[3]);
        u[i] = (float)(r[0] * d[0] + r[1] * d[1] + r[2] * d[2]);
        hi[i] = (float)m->dims[i];
    }
    if (!vv__ray_box(a, u, lo, hi, &t0, &t1) || t1 <= fmaxf(t0, 0))
        return 0;
    float len = sqrtf(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    if (!(len > 0))
        return 0;
    brick_cache c = {.s = vd->store, .B = m->brick, .u8 = m->ch[VV_CH_SCALAR].type == VV_TYPE_U8};
    memcpy(c.dims, m->dims, sizeof c.dims);
    c.buf = malloc((size_t)(c.B * c.B * c.B) * 2);
    if (c.buf == NULL) {
        vv_error_set(err, VV_ENOMEM, 0, "pick: out of memory");
        return -1;
    }
    /* Half a voxel steps; opacities per voxel, corrected for the step. */
    float dt = 0.5f / len, acc = 0;
    int found = 0;
    for (float t = fmaxf(t0, 0) + 0.5f * dt; t < t1; t += dt) {
        float p[3];
        int64_t q[3];
        for (int k = 0; k < 3; k++) {
            p[k] = a[k] + u[k] * t;
            q[k] = (int64_t)floorf(p[k]);
            q[k] = q[k] < 0 ? 0 : q[k] >= (int64_t)m->dims[k] ? (int64_t)m->dims[k] - 1 : q[k];
        }
        if (cuts.n > 0 && vv__cut_away(&cuts, p))
            continue;
        float v, rgba[4];
        if (voxel_at(&c, q, &v, err) != VV_OK) {
            free(c.buf);
            return -1;
        }
        vv_tf_lookup(vd->tf, v, rgba);
        if (rgba[3] <= 0)
            continue;
        acc += (1 - acc) * (1 - powf(1 - fminf(rgba[3], 1), 0.5f));
        if (acc >= alpha) {
            *t_out = t;
            memcpy(vox, q, sizeof q[0] * 3);
            *value = v;
            found = 1;
            break;
        }
    }
    free(c.buf);
    return found;
}

/* The first crossing of surface k along o + d t (sampled at step, then bisected); a ray that
 * starts inside picks its start. */
static float surf_at(const vv_world *w, int k, const float o[3], const float d[3], float t)
{
    float p[3] = {o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t};
    return vv_surface_eval(w, k, p);
}

static int pick_surface(const vv_world *w, int k, const float o[3], const float d[3], float step,
                        float *t_out)
{
    const vv_surface *sf = &w->surfaces[k];
    float lo[3], hi[3], t0, t1;
    for (int a = 0; a < 3; a++) {
        lo[a] = (float)sf->lo[a];
        hi[a] = (float)sf->hi[a];
    }
    if (sf->hidden || !vv__ray_box(o, d, lo, hi, &t0, &t1) || t1 <= fmaxf(t0, 0))
        return 0;
    float tp = fmaxf(t0, 0);
    if (surf_at(w, k, o, d, tp) >= 0) {
        *t_out = tp;
        return 1;
    }
    for (int i = 1; tp < t1; i++) {
        float t = fminf(fmaxf(t0, 0) + (float)i * step, t1);
        if (surf_at(w, k, o, d, t) >= 0) {
            float x = tp, y = t;
            for (int it = 0; it < 24; it++) {
                float mid = 0.5f * (x + y);
                if (surf_at(w, k, o, d, mid) >= 0)
                    y = mid;
                else
                    x = mid;
            }
            *t_out = y;
            return 1;
        }
        tp = t;
    }
    return 0;
}

int vv__world_pick(const vv_world *w, const vv__mesh_bvh *bvh, const vv_view *v, int px, int py,
                   double alpha, vv_pick *out, vv_error *err)
{
    memset(out, 0, sizeof *out);
    out->kind = VV_PICK_NONE;
    out->index = -1;
    if (px < 0 || py < 0 || px >= v->width || py >= v->height)
        return vv_error_set(err, VV_EINVAL, 0, "pick: pixel (%d, %d) is outside the %dx%d view",
                            px, py, v->width, v->height);
    vv__cam cam;
    vv__cam_setup(&cam, v);
    float o[3], d[3], best = INFINITY;
    vv__cam_ray(&cam, px, py, o, d);
    for (int i = 0; i < w->volume_count; i++) {
        if (w->volumes[i].hidden)
            continue;
        float t, val;
        int64_t q[3];
        int r = pick_volume(w, i, o, d, (float)(alpha > 0 ? alpha : 0.5), &t, q, &val, err);
        if (r < 0)
            return err->code ? err->code : VV_EIO;
        if (r && t < best) {
            best = t;
            out->kind = VV_PICK_VOLUME;
            out->index = i;
            out->value = val;
            for (int a = 0; a < 3; a++)
                out->voxel[a] = q[a];
        }
    }
    float step = vv__surf_step(w, 0.5);
    for (int k = 0; k < w->surface_count; k++) {
        float t;
        if (pick_surface(w, k, o, d, step, &t) && t < best) {
            best = t;
            out->kind = VV_PICK_SURFACE;
            out->index = k;
        }
    }
    vv__mesh_hit h;
    if (bvh && bvh->ntris > 0 && vv__mesh_trace(bvh, w, o, d, 0, best, &h) && h.t < best) {
        best = h.t;
        out->kind = VV_PICK_MESH;
        out->index = h.mesh;
    }
    if (out->kind != VV_PICK_NONE) {
        out->distance = best;
        for (int a = 0; a < 3; a++)
            out->world[a] = o[a] + d[a] * best;
    }
    return VV_OK;
}
