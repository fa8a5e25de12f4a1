/* Polygon assisted ray casting (docs/ALGORITHMS.md, "PARC"; docs/PARC.md): the visible object
 * approximated by the non-empty cells of a subdivision of level l (2^l cells per axis of the
 * octree's root cube), whose boundary faces the GL backend rasterises into a near and a far
 * depth buffer that bound every ray.
 *
 * A cell is empty when its value range, one-voxel neighbourhood included, maps to nothing
 * visible under the mode and TF. Cells of a brick or larger take the octree's subtree
 * ranges (no voxel is read); finer cells take ranges computed once from the level-0 bricks
 * and kept for the store (a cell range table of the finest level asked, from which coarser
 * sub-brick levels are merged). */
#include "render_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

struct vv__parc {
    vv_store *store;
    const vv__octree *o;
    int k;             /* sub-brick cells per brick axis of the table, 0 = none */
    uint16_t **sub;    /* per level-0 brick (linear index): k^3 (lo, hi) pairs, or NULL when
                        * the brick is uniform or absent (its octree range applies) */
    uint32_t nbricks;
    uint8_t *cls;      /* per cell of the current level: 1 non-empty */
    size_t cls_cap;
};

int vv__parc_create(vv__parc **out, vv_store *s, const vv__octree *o, vv_error *err)
{
    *out = calloc(1, sizeof **out);
    if (*out == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    (*out)->store = s;
    (*out)->o = o;
    (*out)->nbricks = o->grid[0][0] * o->grid[0][1] * o->grid[0][2];
    return VV_OK;
}

static void free_sub(vv__parc *p)
{
    if (p->sub)
        for (uint32_t i = 0; i < p->nbricks; i++)
            free(p->sub[i]);
    free(p->sub);
    p->sub = NULL;
    p->k = 0;
}

void vv__parc_destroy(vv__parc *p)
{
    if (p == NULL)
        return;
    free_sub(p);
    free(p->cls);
    free(p);
}

int vv__parc_max_level(const vv__octree *o)
{
    uint64_t root = (uint64_t)o->B << (o->levels - 1);
    int l = 0;
    while (l < 12 && (root >> (l + 1)) >= 1 && ((root >> (l + 1)) << (l + 1)) == root)
        l++;
    return l;
}

/* Ranges of k^3 cells of every stored level-0 brick, each over its cell and the voxel
 * around it (the apron supplies the border ones). */
static int build_sub(vv__parc *p, int k, vv_error *err)
{
    const vv__octree *o = p->o;
    const vv_store_meta *m = vv_store_meta_get(p->store);
    free_sub(p);
    p->sub = calloc(p->nbricks, sizeof *p->sub);
    size_t nvox = vv_store_brick_voxels(p->store);
    int vsize = (int)vv_type_size(m->ch[VV_CH_SCALAR].type);
    void *buf = malloc(nvox * (size_t)vsize);
    if (p->sub == NULL || buf == NULL) {
        free(buf);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for PARC cell ranges");
    }
    const int B = (int)o->B, A = (int)o->A, S = B + 2 * A, c = B / k;
    const int ext = A >= 1 ? 1 : 0;
    const uint32_t *g = o->grid[0];
    for (uint32_t z = 0; z < g[2]; z++)
        for (uint32_t y = 0; y < g[1]; y++)
            for (uint32_t x = 0; x < g[0]; x++) {
                uint32_t id = vv__brick_id(o, 0, x, y, z);
                if (o->state[id] != VV_BRICK_STORED || o->lo[id] == o->hi[id])
                    continue;
                vv_brick_key key = {VV_CH_SCALAR, 0, x, y, z};
                vv_brick_header h;
                int rc = vv_store_brick_get(p->store, &key, buf, nvox * (size_t)vsize, &h, err);
                if (rc != VV_OK) {
                    free(buf);
                    return rc;
                }
                uint16_t *t = malloc((size_t)k * k * k * 2 * sizeof *t);
                if (t == NULL) {
                    free(buf);
                    return vv_error_set(err, VV_ENOMEM, 0, "out of memory for PARC cell ranges");
                }
                for (int cz = 0; cz < k; cz++)
                    for (int cy = 0; cy < k; cy++)
                        for (int cx = 0; cx < k; cx++) {
                            uint32_t lo = UINT32_MAX, hi = 0;
                            for (int vz = A + cz * c - ext; vz < A + (cz + 1) * c + ext; vz++)
                                for (int vy = A + cy * c - ext; vy < A + (cy + 1) * c + ext; vy++)
                                    for (int vx = A + cx * c - ext; vx < A + (cx + 1) * c + ext;
                                         vx++) {
                                        size_t i = ((size_t)vz * S + vy) * S + vx;
                                        uint32_t v = vsize == 1 ? ((const uint8_t *)buf)[i]
                                                                : ((const uint16_t *)buf)[i];
                                        lo = v < lo ? v : lo;
                                        hi = v > hi ? v : hi;
                                    }
                            size_t ci = 2 * (((size_t)cz * k + cy) * k + cx);
                            t[ci] = (uint16_t)lo;
                            t[ci + 1] = (uint16_t)hi;
                        }
                p->sub[(z * g[1] + y) * g[0] + x] = t;
            }
    free(buf);
    p->k = k;
    return VV_OK;
}

/* Range of sub-brick cell (cx, cy, cz) of a level-0 brick at k cells per axis, from the
 * table (k divides the table's). */
static void sub_range(const vv__parc *p, uint32_t bidx, int k, int cx, int cy, int cz,
                      uint32_t *lo, uint32_t *hi)
{
    const uint16_t *t = p->sub[bidx];
    int f = p->k / k;
    *lo = UINT32_MAX;
    *hi = 0;
    for (int z = cz * f; z < (cz + 1) * f; z++)
        for (int y = cy * f; y < (cy + 1) * f; y++)
            for (int x = cx * f; x < (cx + 1) * f; x++) {
                size_t ci = 2 * (((size_t)z * p->k + y) * p->k + x);
                *lo = t[ci] < *lo ? t[ci] : *lo;
                *hi = t[ci + 1] > *hi ? t[ci + 1] : *hi;
            }
}

int vv__parc_boxes(vv__parc *p, const vv__parc_desc *d, float **boxes, int *nboxes, int *cap,
                   vv_error *err)
{
    const vv__octree *o = p->o;
    int maxl = vv__parc_max_level(o);
    int l = d->level < 0 ? 0 : d->level > maxl ? maxl : d->level;
    uint64_t root = (uint64_t)o->B << (o->levels - 1);
    uint64_t cell = root >> l;
    uint32_t n = 1u << l;
    int k = 0, L = 0;
    if (cell >= o->B) {
        while (((uint64_t)o->B << L) < cell)
            L++;
    } else {
        k = (int)(o->B / cell);
        if (p->k == 0 || p->k % k != 0) {
            int rc = build_sub(p, k, err);
            if (rc != VV_OK)
                return rc;
        }
    }
    /* Cells inside the grid only (the rest is outside the volume). */
    uint32_t cn[3];
    for (int a = 0; a < 3; a++) {
        uint64_t c = (o->dims[a] + cell - 1) / cell;
        cn[a] = (uint32_t)(c < n ? c : n);
    }
    size_t ncells = (size_t)cn[0] * cn[1] * cn[2];
    if (p->cls_cap < ncells) {
        free(p->cls);
        p->cls = malloc(ncells);
        p->cls_cap = p->cls ? ncells : 0;
        if (p->cls == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory for %zu PARC cells", ncells);
    }
    for (uint32_t z = 0; z < cn[2]; z++)
        for (uint32_t y = 0; y < cn[1]; y++)
            for (uint32_t x = 0; x < cn[0]; x++) {
                uint32_t lo, hi;
                if (k == 0) {
                    uint32_t id = vv__brick_id(o, L, x, y, z);
                    lo = o->lo[id];
                    hi = o->hi[id];
                } else {
                    uint32_t bx = x / (uint32_t)k, by = y / (uint32_t)k, bz = z / (uint32_t)k;
                    uint32_t bidx = (bz * o->grid[0][1] + by) * o->grid[0][0] + bx;
                    if (p->sub[bidx]) {
                        sub_range(p, bidx, k, (int)(x % (uint32_t)k), (int)(y % (uint32_t)k),
                                  (int)(z % (uint32_t)k), &lo, &hi);
                    } else {
                        uint32_t id = vv__brick_id(o, 0, bx, by, bz);
                        lo = o->lo[id];
                        hi = o->hi[id];
                    }
                }
                p->cls[((size_t)z * cn[1] + y) * cn[0] + x] =
                    (uint8_t)!vv__range_empty(d->mode, d->tf, d->iso, lo, hi);
            }
    /* Boxes (voxel coordinates, widened by half a voxel) with the faces that border empty
     * cells or the outside; a box holding the eye (within a voxel) keeps all six and the
     * flag (its rays start at the eye). */
    int nb = 0;
    const float margin = 0.5f, eye_margin = 1.0f;
    double eye_w[3] = {d->eye[0], d->eye[1], d->eye[2]}, eye[3];
    vv__place_point(d->place->w2v, eye_w, eye);
    for (uint32_t z = 0; z < cn[2]; z++)
        for (uint32_t y = 0; y < cn[1]; y++)
            for (uint32_t x = 0; x < cn[0]; x++) {
                uint32_t c[3] = {x, y, z};
                if (!p->cls[((size_t)z * cn[1] + y) * cn[0] + x])
                    continue;
                uint32_t faces = 0;
                for (int a = 0; a < 3; a++)
                    for (int s = 0; s < 2; s++) {
                        uint32_t q[3] = {c[0], c[1], c[2]};
                        int out = s ? q[a] + 1 >= cn[a] : q[a] == 0;
                        if (!out) {
                            q[a] = s ? q[a] + 1 : q[a] - 1;
                            out = !p->cls[((size_t)q[2] * cn[1] + q[1]) * cn[0] + q[0]];
                        }
                        if (out)
                            faces |= 1u << (2 * a + s);
                    }
                float lo[3], hi[3];
                int inside = 1;
                for (int a = 0; a < 3; a++) {
                    lo[a] = (float)((double)c[a] * (double)cell);
                    hi[a] = (float)fmin((double)(c[a] + 1) * (double)cell, (double)o->dims[a]);
                    if (eye[a] < lo[a] - eye_margin || eye[a] > hi[a] + eye_margin)
                        inside = 0;
                    lo[a] -= margin;
                    hi[a] += margin;
                }
                if (inside)
                    faces = 63u | 64u;
                if (faces == 0)
                    continue;
                if (nb == *cap) {
                    int nc = *cap ? *cap * 2 : 1024;
                    float *nbuf = realloc(*boxes, (size_t)nc * 8 * sizeof(float));
                    if (nbuf == NULL)
                        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for PARC boxes");
                    *boxes = nbuf;
                    *cap = nc;
                }
                float *bx = *boxes + (size_t)nb * 8;
                memcpy(bx, lo, sizeof lo);
                bx[3] = (float)faces;
                memcpy(bx + 4, hi, sizeof hi);
                bx[7] = 0;
                nb++;
            }
    *nboxes = nb;
    return VV_OK;
}
