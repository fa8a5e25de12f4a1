/* Volumes and histograms of regions: the voxels of a box, a ball (in world coordinates) or
 * the whole level 0 that a label list and/or a window of the scan's values select, read a
 * brick row of the shape's box at a time. */
#include "vv_analysis.h"

#include "analysis_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static int wanted(const uint32_t *ids, size_t n, uint32_t id)
{
    return ids == NULL ? id != 0 : vv__ids_has(ids, n, id);
}

void vv_region_desc_default(vv_region_desc *d)
{
    memset(d, 0, sizeof *d);
    d->channel = -1;
}

int vv_region_measure(vv_store *s, const vv_region_desc *d, vv_region_result *out,
                      vv_error *err)
{
    double t_start = vv_now();
    memset(out, 0, sizeof *out);
    const vv_store_meta *m = vv_store_meta_get(s);
    const char *path = vv_store_path(s);
    if (!m->complete)
        return vv_error_set(err, VV_EINCOMPLETE, 0,
                            "%s: incomplete ingest; run `volvault ingest --resume`", path);
    const int lc = d->channel;
    if (lc >= 0 && (lc != VV_CH_LABEL && lc != VV_CH_LABEL2))
        return vv_error_set(err, VV_EINVAL, 0, "%s: channel %s is not a label channel", path,
                            vv_channel_name(lc));
    if (lc >= 0 && !m->ch[lc].present)
        return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no %s channel", path,
                            vv_channel_name(lc));
    const vv_channel_info *sc = &m->ch[VV_CH_SCALAR];
    const int scalar = sc->present;
    if ((d->threshold || d->bins > 0) && !scalar)
        return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no scalar channel", path);
    if (d->threshold && !(d->lo <= d->hi))
        return vv_error_set(err, VV_EINVAL, 0, "%s: the value window %g..%g is empty", path,
                            d->lo, d->hi);
    if (d->bins < 0 || d->bins > 65536)
        return vv_error_set(err, VV_EINVAL, 0, "%s: 1..65536 bins, not %d", path, d->bins);
    const uint64_t *n = m->dims;
    uint64_t lo[3] = {0, 0, 0}, hi[3] = {n[0], n[1], n[2]};
    if (d->shape == VV_REGION_BOX) {
        for (int a = 0; a < 3; a++) {
            if (d->box_lo[a] >= d->box_hi[a] || d->box_hi[a] > n[a])
                return vv_error_set(err, VV_EINVAL, 0,
                                    "%s: the box must lie in the %llux%llux%llu voxels with "
                                    "X0<X1, Y0<Y1, Z0<Z1",
                                    path, (unsigned long long)n[0], (unsigned long long)n[1],
                                    (unsigned long long)n[2]);
            lo[a] = d->box_lo[a];
            hi[a] = d->box_hi[a];
        }
    }
    double inv[12];
    if (d->shape == VV_REGION_SPHERE) {
        if (!(d->radius > 0) || !isfinite(d->radius))
            return vv_error_set(err, VV_EINVAL, 0, "%s: a ball needs a radius > 0", path);
        double c[3];
        if (vv_transform_unapply(&m->world, d->centre, c) != VV_OK)
            return vv_error_set(err, VV_EINVAL, 0, "%s: the index-to-world map is singular",
                                path);
        vv_affine_inverse(m->world.m, inv);
        /* The ball's extent along index axis a: radius times the length of row a of the
         * inverse. */
        for (int a = 0; a < 3; a++) {
            double ext = d->radius * sqrt(inv[4 * a] * inv[4 * a] +
                                          inv[4 * a + 1] * inv[4 * a + 1] +
                                          inv[4 * a + 2] * inv[4 * a + 2]);
            double l = ceil(c[a] - ext), h = floor(c[a] + ext) + 1;
            l = l < 0 ? 0 : l;
            h = h > (double)n[a] ? (double)n[a] : h;
            if (l >= h) {
                out->seconds = vv_now() - t_start;
                return VV_OK; /* outside the volume: nothing */
            }
            lo[a] = (uint64_t)l;
            hi[a] = (uint64_t)h;
        }
    }
    const uint64_t nx = hi[0] - lo[0], ny = hi[1] - lo[1], S = m->brick;
    const size_t les = lc >= 0 ? vv_type_size(m->ch[lc].type) : 0,
                 ses = scalar ? vv_type_size(sc->type) : 0;
    /* The scan is read whenever there is one: mean, deviation and range come with it. */
    const int need_scalar = scalar;
    uint8_t *lb = lc >= 0 ? malloc((size_t)(nx * ny * S) * les) : NULL;
    uint8_t *sb = need_scalar ? malloc((size_t)(nx * ny * S) * ses) : NULL;
    uint64_t *hist = d->bins > 0 ? calloc((size_t)d->bins, sizeof *hist) : NULL;
    if ((lc >= 0 && !lb) || (need_scalar && !sb) || (d->bins > 0 && !hist)) {
        free(lb);
        free(sb);
        free(hist);
        return vv_error_set(err, VV_ENOMEM, 0, "%s: out of memory for a slab", path);
    }
    double r2 = d->radius * d->radius;
    double sum = 0, sumsq = 0, vmin = INFINITY, vmax = -INFINITY, cs[3] = {0, 0, 0};
    uint32_t blo[3] = {UINT32_MAX, UINT32_MAX, UINT32_MAX}, bhi[3] = {0, 0, 0};
    const double span = (double)sc->vmax - sc->vmin + 1;
    vv_progress pr;
    if (d->progress) {
        vv_progress_begin(&pr, "measure", hi[2] - lo[2]);
        pr.unit = "slices";
    }
    int rc = VV_OK;
    for (uint64_t z0 = lo[2]; rc == VV_OK && z0 < hi[2]; z0 = (z0 / S + 1) * S) {
        uint64_t z1 = (z0 / S + 1) * S < hi[2] ? (z0 / S + 1) * S : hi[2];
        uint64_t a[3] = {lo[0], lo[1], z0}, b[3] = {hi[0], hi[1], z1};
        if (lb)
            rc = vv_store_region_read(s, lc, 0, a, b, lb, err);
        if (rc == VV_OK && sb)
            rc = vv_store_region_read(s, VV_CH_SCALAR, 0, a, b, sb, err);
        if (rc != VV_OK) {
            vv_error_prefix(err, "%s: slices %llu..%llu", path, (unsigned long long)z0,
                            (unsigned long long)(z1 - 1));
            break;
        }
        for (uint64_t z = z0; z < z1; z++)
            for (uint64_t y = lo[1]; y < hi[1]; y++) {
                size_t row = (size_t)(((z - z0) * ny + (y - lo[1])) * nx);
                for (uint64_t x = lo[0]; x < hi[0]; x++) {
                    size_t i = row + (size_t)(x - lo[0]);
                    if (d->shape == VV_REGION_SPHERE) {
                        double p[3] = {(double)x, (double)y, (double)z}, w[3];
                        vv_transform_apply(&m->world, p, w);
                        double dd = 0;
                        for (int k = 0; k < 3; k++)
                            dd += (w[k] - d->centre[k]) * (w[k] - d->centre[k]);
                        if (dd > r2)
                            continue;
                    }
                    out->shape_voxels++;
                    if (lb) {
                        uint32_t id = les == 1   ? lb[i]
                                      : les == 2 ? ((const uint16_t *)lb)[i]
                                                 : ((const uint32_t *)lb)[i];
                        if (!wanted(d->ids, d->nids, id))
                            continue;
                    }
                    uint32_t sv = 0;
                    double v = 0;
                    if (sb) {
                        sv = ses == 1 ? sb[i] : ((const uint16_t *)sb)[i];
                        v = sv * sc->scale + sc->offset;
                        if (d->threshold && !(v >= d->lo && v <= d->hi))
                            continue;
                    }
                    out->voxels++;
                    uint32_t q[3] = {(uint32_t)x, (uint32_t)y, (uint32_t)z};
                    for (int k = 0; k < 3; k++) {
                        cs[k] += q[k];
                        blo[k] = q[k] < blo[k] ? q[k] : blo[k];
                        bhi[k] = q[k] > bhi[k] ? q[k] : bhi[k];
                    }
                    if (sb) {
                        sum += v;
                        sumsq += v * v;
                        vmin = v < vmin ? v : vmin;
                        vmax = v > vmax ? v : vmax;
                    }
                    if (hist) {
                        double t = ((double)sv - sc->vmin) / span * d->bins;
                        int k = t < 0 ? 0 : t >= d->bins ? d->bins - 1 : (int)t;
                        hist[k]++;
                    }
                }
            }
        if (d->progress)
            vv_progress_update(&pr, z1 - lo[2]);
    }
    if (d->progress)
        vv_progress_end(&pr);
    free(lb);
    free(sb);
    if (rc != VV_OK) {
        free(hist);
        out->seconds = vv_now() - t_start;
        return rc;
    }
    double scratch[12];
    double det = fabs(vv_affine_inverse(m->world.m, scratch));
    out->voxel_volume = det;
    out->volume = (double)out->voxels * det;
    out->shape_volume = (double)out->shape_voxels * det;
    if (out->voxels) {
        for (int k = 0; k < 3; k++) {
            out->centroid_voxel[k] = cs[k] / (double)out->voxels;
            out->bbox_lo[k] = blo[k];
            out->bbox_hi[k] = bhi[k];
        }
        vv_transform_apply(&m->world, out->centroid_voxel, out->centroid);
        if (need_scalar) {
            out->has_scalar = scalar;
            out->mean = sum / (double)out->voxels;
            double var = sumsq / (double)out->voxels - out->mean * out->mean;
            out->std = var > 0 ? sqrt(var) : 0;
            out->min = vmin;
            out->max = vmax;
        }
    }
    out->box_lo[0] = lo[0];
    out->box_lo[1] = lo[1];
    out->box_lo[2] = lo[2];
    out->box_hi[0] = hi[0];
    out->box_hi[1] = hi[1];
    out->box_hi[2] = hi[2];
    if (hist) {
        out->hist = hist;
        out->bins = d->bins;
        out->hist_lo = sc->vmin * sc->scale + sc->offset;
        out->hist_hi = (sc->vmax + 1.0) * sc->scale + sc->offset;
    }
    out->seconds = vv_now() - t_start;
    return VV_OK;
}

void vv_region_result_free(vv_region_result *r)
{
    free(r->hist);
    memset(r, 0, sizeof *r);
}
