/* Slices: a plane through the volume at one level, resampled at a square pixel in physical
 * units (anisotropic voxels keep their shape), the scan through a transfer function's
 * colours and the labels as a filled overlay and/or outlines. Only the bricks the plane
 * crosses are read, one at a time: each fills the pixels whose nearest voxel it owns. */
#include "render_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_SLICE_PIXELS (64u << 20)

static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross3(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static int normalise(double v[3])
{
    double l = sqrt(dot3(v, v));
    if (!(l > 0))
        return 0;
    for (int k = 0; k < 3; k++)
        v[k] /= l;
    return 1;
}

/* The image frame: pixel (c, r) is at O + (c + 0.5) px U + (r + 0.5) px V. */
typedef struct frame {
    double O[3], U[3], V[3], n[3], p[3];
    double px;
    int w, h;
} frame;

static int make_frame(const vv_store_meta *m, const vv_slice_desc *d, frame *f, vv_error *err)
{
    const double *sp = m->spacing;
    double ext[3];
    for (int k = 0; k < 3; k++)
        ext[k] = (double)m->dims[k] * sp[k];
    memset(f, 0, sizeof *f);
    if (d->axis >= 0) {
        int a = d->axis;
        if (a > 2)
            return vv_error_set(err, VV_EINVAL, 0, "slice axis must be x, y or z");
        if (d->index >= m->dims[a])
            return vv_error_set(err, VV_ERANGE, 0, "slice index %llu outside 0..%llu on %c",
                                (unsigned long long)d->index,
                                (unsigned long long)(m->dims[a] - 1), "xyz"[a]);
        f->n[a] = 1;
        f->p[a] = ((double)d->index + 0.5) * sp[a];
    } else {
        memcpy(f->n, d->normal, sizeof f->n);
        memcpy(f->p, d->point, sizeof f->p);
        if (!normalise(f->n))
            return vv_error_set(err, VV_EINVAL, 0, "the plane's normal is zero");
    }
    /* Up is the projection of +z, or of +y for planes facing z; right = up x normal. */
    double ref[3] = {0, 0, 1}, up[3];
    if (fabs(f->n[2]) > 0.9) {
        ref[1] = 1;
        ref[2] = 0;
    }
    double rn = dot3(ref, f->n);
    for (int k = 0; k < 3; k++)
        up[k] = ref[k] - rn * f->n[k];
    normalise(up);
    cross3(f->n, up, f->U);
    if (d->axis >= 0) {
        /* The volume's own axes: x | y, x | z, y | z, right | up. */
        static const double U[3][3] = {{0, 1, 0}, {1, 0, 0}, {1, 0, 0}};
        static const double Up[3][3] = {{0, 0, 1}, {0, 0, 1}, {0, 1, 0}};
        memcpy(f->U, U[d->axis], sizeof f->U);
        memcpy(up, Up[d->axis], sizeof up);
    }
    /* The volume box's corners in plane coordinates give the image extent. */
    double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
    for (int c = 0; c < 8; c++) {
        double q[3];
        for (int k = 0; k < 3; k++)
            q[k] = ((c >> k) & 1 ? ext[k] : 0) - f->p[k];
        double u = dot3(q, f->U), v = dot3(q, up);
        umin = fmin(umin, u);
        umax = fmax(umax, u);
        vmin = fmin(vmin, v);
        vmax = fmax(vmax, v);
    }
    double scale = ldexp(1.0, d->level);
    double px = d->pixel > 0 ? d->pixel : 1e300;
    if (d->pixel <= 0)
        for (int k = 0; k < 3; k++)
            if (fabs(f->n[k]) < 0.999) /* an in-plane axis */
                px = fmin(px, sp[k] * scale);
    f->px = px;
    double w = ceil((umax - umin) / px - 1e-9), h = ceil((vmax - vmin) / px - 1e-9);
    if (w < 1 || h < 1 || w * h > MAX_SLICE_PIXELS)
        return vv_error_set(err, VV_ERANGE, 0,
                            "a slice of %.0f x %.0f pixels; choose a coarser level or pixel", w,
                            h);
    f->w = (int)w;
    f->h = (int)h;
    for (int k = 0; k < 3; k++) {
        f->V[k] = -up[k];
        f->O[k] = f->p[k] + umin * f->U[k] + vmax * up[k];
    }
    return VV_OK;
}

typedef struct fill_ctx {
    const frame *f;
    const vv_store_meta *m;
    int level, S, A;
    const uint32_t *grid;
    double spl[3]; /* voxel size at the level */
    float *val;    /* NAN outside the volume */
    uint32_t *lab;
} fill_ctx;

static double voxel_at(const void *b, int vsize, int S, int x, int y, int z)
{
    size_t i = ((size_t)z * S + y) * S + x;
    return vsize == 1   ? ((const uint8_t *)b)[i]
           : vsize == 2 ? ((const uint16_t *)b)[i]
                        : ((const uint32_t *)b)[i];
}

/* Fills the pixels whose nearest voxel lies in brick bc's payload. */
static void fill_brick(fill_ctx *c, const uint32_t bc[3], const void *sv, int svsize,
                       const void *lv, int lvsize)
{
    const frame *f = c->f;
    const vv_level_info *li = &c->m->ch[VV_CH_SCALAR].level[c->level];
    const uint32_t B = c->m->brick;
    int64_t b0[3], b1[3];
    double lo[3], hi[3];
    for (int k = 0; k < 3; k++) {
        b0[k] = (int64_t)bc[k] * B;
        b1[k] = b0[k] + B < (int64_t)li->dims[k] ? b0[k] + B : (int64_t)li->dims[k];
        lo[k] = (double)b0[k] * c->spl[k];
        hi[k] = (double)b1[k] * c->spl[k];
    }
    /* Pixel rectangle of the brick box's projection. */
    double cmin = 1e300, cmax = -1e300, rmin = 1e300, rmax = -1e300;
    for (int i = 0; i < 8; i++) {
        double q[3];
        for (int k = 0; k < 3; k++)
            q[k] = ((i >> k) & 1 ? hi[k] : lo[k]) - f->O[k];
        double u = dot3(q, f->U) / f->px - 0.5, v = dot3(q, f->V) / f->px - 0.5;
        cmin = fmin(cmin, u);
        cmax = fmax(cmax, u);
        rmin = fmin(rmin, v);
        rmax = fmax(rmax, v);
    }
    int c0 = (int)fmax(floor(cmin), 0), c1 = (int)fmin(ceil(cmax), f->w - 1);
    int r0 = (int)fmax(floor(rmin), 0), r1 = (int)fmin(ceil(rmax), f->h - 1);
    const int S = c->S, A = c->A;
    for (int r = r0; r <= r1; r++)
        for (int col = c0; col <= c1; col++) {
            double q[3], t[3];
            int64_t nv[3], i0[3];
            int own = 1;
            for (int k = 0; k < 3; k++) {
                double pos = f->O[k] + (col + 0.5) * f->px * f->U[k] + (r + 0.5) * f->px * f->V[k];
                q[k] = pos / c->spl[k] - 0.5;
                nv[k] = (int64_t)floor(q[k] + 0.5);
                /* Positions within half a voxel outside the grid belong to its border. */
                if (pos < 0 || pos > (double)li->dims[k] * c->spl[k])
                    own = 0;
                int64_t cl = nv[k] < 0 ? 0 : nv[k] >= (int64_t)li->dims[k] ? (int64_t)li->dims[k] - 1 : nv[k];
                if (cl < b0[k] || cl >= b1[k])
                    own = 0;
                i0[k] = (int64_t)floor(q[k]);
                t[k] = q[k] - (double)i0[k];
                nv[k] = cl;
            }
            if (!own)
                continue;
            size_t pi = (size_t)r * f->w + col;
            /* Trilinear within the brick and its apron (the apron is the clamped border). */
            int x0[3], x1[3];
            for (int k = 0; k < 3; k++) {
                int64_t a = i0[k] - b0[k] + A, b = a + 1;
                x0[k] = (int)(a < 0 ? 0 : a > S - 1 ? S - 1 : a);
                x1[k] = (int)(b < 0 ? 0 : b > S - 1 ? S - 1 : b);
            }
            double v = 0;
            for (int i = 0; i < 8; i++) {
                double wgt = 1;
                int x[3];
                for (int k = 0; k < 3; k++) {
                    int hi1 = (i >> k) & 1;
                    wgt *= hi1 ? t[k] : 1 - t[k];
                    x[k] = hi1 ? x1[k] : x0[k];
                }
                if (wgt > 0)
                    v += wgt * voxel_at(sv, svsize, S, x[0], x[1], x[2]);
            }
            c->val[pi] = (float)v;
            if (lv)
                c->lab[pi] = (uint32_t)voxel_at(lv, lvsize, S, (int)(nv[0] - b0[0] + A),
                                                (int)(nv[1] - b0[1] + A),
                                                (int)(nv[2] - b0[2] + A));
        }
}

/* Does the plane cross the box [lo, hi]? A pixel's nearest voxel contains its position, so
 * only such bricks own pixels. */
static int plane_crosses(const frame *f, const double lo[3], const double hi[3])
{
    double c = 0, r = 0;
    for (int k = 0; k < 3; k++) {
        c += (0.5 * (lo[k] + hi[k]) - f->p[k]) * f->n[k];
        r += 0.5 * (hi[k] - lo[k]) * fabs(f->n[k]);
    }
    return fabs(c) <= r;
}

int vv_slice_render(vv_store *s, const vv_slice_desc *d, vv_image *out, uint32_t **labels_out,
                    vv_slice_stats *st, vv_error *err)
{
    memset(out, 0, sizeof *out);
    if (labels_out)
        *labels_out = NULL;
    if (st)
        memset(st, 0, sizeof *st);
    const vv_store_meta *m = vv_store_meta_get(s);
    const int lc = d->label_channel;
    if (d->level < 0 || d->level >= m->ch[VV_CH_SCALAR].levels)
        return vv_error_set(err, VV_ERANGE, 0, "level %d outside 0..%d", d->level,
                            m->ch[VV_CH_SCALAR].levels - 1);
    if (lc >= 0 && !m->ch[lc].present)
        return vv_error_set(err, VV_EINVAL, 0, "the store has no %s channel",
                            vv_channel_name(lc));
    frame f;
    int rc = make_frame(m, d, &f, err);
    if (rc != VV_OK)
        return rc;
    size_t np = (size_t)f.w * f.h;
    fill_ctx c = {.f = &f, .m = m, .level = d->level, .S = (int)(m->brick + 2 * m->apron),
                  .A = (int)m->apron};
    c.val = malloc(np * sizeof *c.val);
    c.lab = calloc(np, sizeof *c.lab);
    size_t bv = vv_store_brick_voxels(s);
    void *sb = malloc(bv * 2), *lb = malloc(bv * 4);
    uint32_t *oid = NULL;
    out->rgba = malloc(np * 4 * sizeof(float));
    if (!c.val || !c.lab || !sb || !lb || !out->rgba) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory for a %d x %d slice", f.w, f.h);
        goto done;
    }
    for (size_t i = 0; i < np; i++)
        c.val[i] = NAN;
    const vv_level_info *li = &m->ch[VV_CH_SCALAR].level[d->level];
    for (int k = 0; k < 3; k++)
        c.spl[k] = m->spacing[k] * ldexp(1.0, d->level);
    int svs = (int)vv_type_size(m->ch[VV_CH_SCALAR].type);
    int lvs = lc >= 0 ? (int)vv_type_size(m->ch[lc].type) : 0;
    for (uint32_t z = 0; z < li->grid[2]; z++)
        for (uint32_t y = 0; y < li->grid[1]; y++)
            for (uint32_t x = 0; x < li->grid[0]; x++) {
                uint32_t bc[3] = {x, y, z};
                double lo[3], hi[3];
                for (int k = 0; k < 3; k++) {
                    lo[k] = (double)bc[k] * m->brick * c.spl[k];
                    hi[k] = fmin((double)(bc[k] + 1) * m->brick, (double)li->dims[k]) * c.spl[k];
                }
                if (!plane_crosses(&f, lo, hi))
                    continue;
                vv_brick_key k = {VV_CH_SCALAR, (uint32_t)d->level, x, y, z};
                rc = vv_store_brick_get(s, &k, sb, bv * 2, NULL, err);
                if (rc == VV_OK && lc >= 0) {
                    k.channel = (uint32_t)lc;
                    rc = vv_store_brick_get(s, &k, lb, bv * 4, NULL, err);
                }
                if (rc != VV_OK)
                    goto done;
                if (st)
                    st->bricks_read++;
                fill_brick(&c, bc, sb, svs, lc >= 0 ? lb : NULL, lvs);
            }
    /* Compose: the TF's colour of the scan, the label fill, then outlines on the label side
     * of every boundary between different ids. */
    const vv_label_lut *lut = d->lut;
    int fill = d->overlay == VV_OVERLAY_FILL || d->overlay == VV_OVERLAY_BOTH;
    int outline = d->overlay == VV_OVERLAY_OUTLINE || d->overlay == VV_OVERLAY_BOTH;
    for (int r = 0; r < f.h; r++)
        for (int col = 0; col < f.w; col++) {
            size_t i = (size_t)r * f.w + col;
            float *o = out->rgba + 4 * i;
            if (isnan(c.val[i])) {
                o[0] = o[1] = o[2] = o[3] = 0;
                continue;
            }
            float rgba[4];
            vv_tf_lookup(d->tf, c.val[i], rgba);
            o[0] = rgba[0];
            o[1] = rgba[1];
            o[2] = rgba[2];
            o[3] = 1;
            if (lc < 0 || lut == NULL)
                continue;
            float lr[4];
            vv_label_lut_color(lut, c.lab[i], lr);
            if (fill && lr[3] > 0) {
                float a = (float)d->opacity * lr[3];
                for (int k = 0; k < 3; k++)
                    o[k] = o[k] * (1 - a) + lr[k] * a;
            }
        }
    out->width = f.w;
    out->height = f.h;
    if (outline && lc >= 0 && lut) {
        /* The renderer's outline pass: each pixel's visible label, none, or outside the
         * volume (not a neighbour). */
        oid = malloc(np * 2 * sizeof *oid);
        if (oid == NULL) {
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory for a %d x %d slice", f.w, f.h);
            goto done;
        }
        for (size_t i = 0; i < np; i++) {
            oid[2 * i] = isnan(c.val[i])                          ? VV_OUTLINE_OUTSIDE
                         : vv_label_lut_opacity(lut, c.lab[i]) > 0 ? VV_OUTLINE_TABLE
                                                                   : VV_OUTLINE_NONE;
            oid[2 * i + 1] = c.lab[i];
        }
        vv__outline_apply(out, oid, &d->lut, 1);
    }
    if (st) {
        st->pixel = f.px;
        memcpy(st->origin, f.O, sizeof f.O);
        memcpy(st->right, f.U, sizeof f.U);
        memcpy(st->down, f.V, sizeof f.V);
    }
    if (labels_out) {
        *labels_out = c.lab;
        c.lab = NULL;
    }
done:
    if (rc != VV_OK)
        vv_image_free(out);
    free(c.val);
    free(c.lab);
    free(oid);
    free(sb);
    free(lb);
    return rc;
}
