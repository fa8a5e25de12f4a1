/* Surfaces of labels and of iso-values by marching cubes, out-of-core: one brick row of a
 * level (plus the slice before it) is in memory at a time, the vertices of the two voxel
 * planes a cell layer spans are found by edge, and every surface is closed (the volume is
 * surrounded by one voxel of background). docs/ALGORITHMS.md, "Surfaces by marching cubes".
 *
 * The case table is built at first use from one rule, not written out: on each cube face
 * the curve runs from an edge where the walk (counter-clockwise seen from outside) enters
 * the inside to the next edge where it leaves, so that two inside corners that touch only
 * by the face's diagonal are cut apart (inside is 6-connected). Two cells sharing a face
 * decide it alike, so meshes have no cracks; the face curves join into loops, and each
 * loop is a fan of triangles. */
#include "vv_analysis.h"

#include "analysis_private.h"

#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

/* Corner n of a cell is at (n & 1, n >> 1 & 1, n >> 2 & 1). Edge e runs along axis e / 4
 * from corner edge_a[e] to edge_a[e] + (1 << axis). */
static uint8_t edge_a[12];
#define MAX_TRI 12
static uint8_t case_tris[256][MAX_TRI * 3]; /* edge triples */
static uint8_t case_ntri[256];
static pthread_once_t table_once = PTHREAD_ONCE_INIT;

static int corner_of(const int c[3])
{
    return c[0] | c[1] << 1 | c[2] << 2;
}

static int edge_between(int a, int b)
{
    int d = a ^ b, axis = d == 1 ? 0 : d == 2 ? 1 : 2;
    int lo = a < b ? a : b;
    int u = (axis + 1) % 3, v = (axis + 2) % 3;
    int ou = lo >> u & 1, ov = lo >> v & 1;
    /* The other two bits, in axis order. */
    int first = u < v ? ou : ov, second = u < v ? ov : ou;
    return axis * 4 + first + 2 * second;
}

static int table_flat; /* loops with no apex that avoids a flat triangle (none) */

/* Do three edges lie in one face of the cube (a coordinate fixed for all six corners)? */
static int same_face(int e0, int e1, int e2)
{
    int es[3] = {e0, e1, e2};
    for (int c = 0; c < 3; c++)
        for (int side = 0; side < 2; side++) {
            int all = 1;
            for (int k = 0; k < 3 && all; k++) {
                int axis = es[k] / 4, a = edge_a[es[k]];
                all = axis != c && (a >> c & 1) == side;
            }
            if (all)
                return 1;
        }
    return 0;
}

static void build_table(void)
{
    for (int e = 0; e < 12; e++) {
        int axis = e / 4, o = e % 4, c[3];
        int others[2] = {axis == 0 ? 1 : 0, axis == 2 ? 1 : 2};
        c[axis] = 0;
        c[others[0]] = o & 1;
        c[others[1]] = o >> 1;
        edge_a[e] = (uint8_t)corner_of(c);
    }
    for (int cs = 0; cs < 256; cs++) {
        int next[12];
        for (int e = 0; e < 12; e++)
            next[e] = -1;
        for (int axis = 0; axis < 3; axis++)
            for (int side = 0; side < 2; side++) {
                /* The face's corners counter-clockwise seen from outside: in the (u, v)
                 * plane of the next two axes, (0,0) (1,0) (1,1) (0,1) around +axis. */
                static const int q[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
                int u = (axis + 1) % 3, v = (axis + 2) % 3, ring[4];
                for (int k = 0; k < 4; k++) {
                    int kk = side ? k : (4 - k) % 4, c[3];
                    c[axis] = side;
                    c[u] = q[kk][0];
                    c[v] = q[kk][1];
                    ring[k] = corner_of(c);
                }
                int in[4], enter[4], nenter = 0;
                for (int k = 0; k < 4; k++)
                    in[k] = cs >> ring[k] & 1;
                for (int k = 0; k < 4; k++)
                    if (!in[k] && in[(k + 1) % 4])
                        enter[nenter++] = k;
                for (int t = 0; t < nenter; t++) {
                    int k = enter[t], l = (k + 1) % 4;
                    while (in[(l + 1) % 4])
                        l = (l + 1) % 4;
                    int from = edge_between(ring[k], ring[(k + 1) % 4]);
                    int to = edge_between(ring[l], ring[(l + 1) % 4]);
                    next[from] = to;
                }
            }
        int used[12] = {0}, nt = 0;
        for (int e = 0; e < 12; e++) {
            if (next[e] < 0 || used[e])
                continue;
            int loop[12], n = 0;
            for (int f = e; !used[f]; f = next[f]) {
                used[f] = 1;
                loop[n++] = f;
            }
            /* A fan from an apex that makes no triangle lying in a cube face: such a
             * triangle would have a twin, wound the other way, in the cell beyond. */
            int apex = 0;
            for (int a = 0; a < n; a++) {
                int flat = 0;
                for (int k = 1; k + 1 < n && !flat; k++)
                    flat = same_face(loop[a], loop[(a + k) % n], loop[(a + k + 1) % n]);
                if (!flat) {
                    apex = a;
                    break;
                }
                if (a == n - 1)
                    table_flat++;
            }
            for (int k = 1; k + 1 < n; k++) {
                case_tris[cs][3 * nt] = (uint8_t)loop[apex];
                case_tris[cs][3 * nt + 1] = (uint8_t)loop[(apex + k) % n];
                case_tris[cs][3 * nt + 2] = (uint8_t)loop[(apex + k + 1) % n];
                nt++;
            }
        }
        case_ntri[cs] = (uint8_t)nt;
    }
    /* Wind every triangle counter-clockwise seen from outside: with corner 0 alone inside
     * the normal must point away from it. */
    const uint8_t *t = case_tris[1];
    double p[3][3];
    for (int k = 0; k < 3; k++) {
        int e = t[k], axis = e / 4, a = edge_a[e];
        for (int c = 0; c < 3; c++)
            p[k][c] = (a >> c & 1) + (c == axis ? 0.5 : 0.0);
    }
    double u[3], v[3];
    for (int c = 0; c < 3; c++) {
        u[c] = p[1][c] - p[0][c];
        v[c] = p[2][c] - p[0][c];
    }
    double nx = u[1] * v[2] - u[2] * v[1], ny = u[2] * v[0] - u[0] * v[2],
           nz = u[0] * v[1] - u[1] * v[0];
    if (nx + ny + nz < 0)
        for (int cs = 0; cs < 256; cs++)
            for (int k = 0; k < case_ntri[cs]; k++) {
                uint8_t s = case_tris[cs][3 * k + 1];
                case_tris[cs][3 * k + 1] = case_tris[cs][3 * k + 2];
                case_tris[cs][3 * k + 2] = s;
            }
}

int vv_mesh_case_triangles(int cs, uint8_t *edges)
{
    pthread_once(&table_once, build_table);
    if (cs == -1)
        return table_flat;
    if (cs < 0 || cs > 255)
        return 0;
    memcpy(edges, case_tris[cs], (size_t)case_ntri[cs] * 3);
    return case_ntri[cs];
}

/* ---- per-region sums, found by id ---- */

typedef struct regions {
    vv_mesh_region *r;
    size_t n, cap;
    uint64_t *keys; /* id + 1, 0 empty */
    uint32_t *slot;
    size_t tcap;
} regions;

static vv_mesh_region *region_get(regions *g, uint32_t id)
{
    if (g->n * 2 >= g->tcap) {
        size_t nc = g->tcap ? g->tcap * 2 : 64;
        uint64_t *k = calloc(nc, sizeof *k);
        uint32_t *s = malloc(nc * sizeof *s);
        if (!k || !s) {
            free(k);
            free(s);
            return NULL;
        }
        for (size_t i = 0; i < g->n; i++) {
            size_t h = vv_hash32(g->r[i].id) & (nc - 1);
            while (k[h])
                h = (h + 1) & (nc - 1);
            k[h] = (uint64_t)g->r[i].id + 1;
            s[h] = (uint32_t)i;
        }
        free(g->keys);
        free(g->slot);
        g->keys = k;
        g->slot = s;
        g->tcap = nc;
    }
    size_t h = vv_hash32(id) & (g->tcap - 1);
    while (g->keys[h]) {
        if (g->keys[h] == (uint64_t)id + 1)
            return &g->r[g->slot[h]];
        h = (h + 1) & (g->tcap - 1);
    }
    if (g->n == g->cap) {
        size_t nc = g->cap ? g->cap * 2 : 16;
        vv_mesh_region *r = realloc(g->r, nc * sizeof *r);
        if (r == NULL)
            return NULL;
        g->r = r;
        g->cap = nc;
    }
    g->keys[h] = (uint64_t)id + 1;
    g->slot[h] = (uint32_t)g->n;
    vv_mesh_region *e = &g->r[g->n++];
    memset(e, 0, sizeof *e);
    e->id = id;
    return e;
}

static int region_cmp(const void *pa, const void *pb)
{
    const vv_mesh_region *a = pa, *b = pb;
    return a->id < b->id ? -1 : a->id > b->id;
}

/* ---- the walk ---- */

typedef struct tri {
    uint32_t id;
    uint32_t v[3];
} tri;

/* Vertex numbers + 1 by edge, and the entries set (to clear only those). */
typedef struct edge_map {
    uint32_t *slot;
    size_t *set, nset, cap;
} edge_map;

typedef struct walker {
    const vv_mesh_desc *d;
    const vv_mesh_sink *sink;
    int scalar;
    uint64_t n[3];      /* the level's voxels */
    size_t nxp, nyp;    /* padded plane */
    vv_transform to;    /* level index to output coordinates */
    int flip;           /* the transform mirrors: wind the other way */
    double ref[3];      /* volumes are summed about this point (level index) */
    double cof[9], det; /* the cofactor matrix and determinant of the map's linear part:
                         * areas and volumes are mapped by them */
    vv_mesh_region *last; /* the region of the last triangle */
    float thr;
    /* Vertex numbers + 1 of the edges of the two planes a layer spans (x and y edges, two
     * sides each) and of the z edges between them (only with a sink). */
    edge_map em[3];
    uint64_t nvert;
    float *vbuf;
    size_t nvbuf, cap_vbuf;
    tri *tbuf;
    size_t ntbuf, cap_tbuf;
    regions reg;
    int oom;
} walker;

/* The vertex on an edge, made at p (level index coordinates) when new. which: 0, 1 the
 * layer's lower and upper plane maps, 2 the z edges. */
static uint32_t vertex(walker *w, int which, size_t at, const double p[3])
{
    edge_map *em = &w->em[which];
    if (em->slot[at])
        return em->slot[at] - 1;
    size_t *set = vv_reserve(em->set, &em->cap, em->nset + 1, sizeof *set);
    float *b = set ? vv_reserve(w->vbuf, &w->cap_vbuf, w->nvbuf + 3, sizeof *b) : NULL;
    if (set)
        em->set = set;
    if (b)
        w->vbuf = b;
    if (w->nvert >= UINT32_MAX - 1 || !set || !b) {
        w->oom = 1;
        return 0;
    }
    em->set[em->nset++] = at;
    double q[3];
    vv_transform_apply(&w->to, p, q);
    for (int c = 0; c < 3; c++)
        w->vbuf[w->nvbuf++] = (float)q[c];
    em->slot[at] = (uint32_t)(w->nvert + 1);
    return (uint32_t)w->nvert++;
}

static void add_triangle(walker *w, uint32_t id, uint32_t a, uint32_t b, uint32_t c,
                         const double pa[3], const double pb[3], const double pc[3])
{
    if (w->flip) {
        uint32_t s = b;
        b = c;
        c = s;
        const double *t = pb;
        pb = pc;
        pc = t;
    }
    if (w->last == NULL || w->last->id != id) {
        w->last = region_get(&w->reg, id);
        if (w->last == NULL) {
            w->oom = 1;
            return;
        }
    }
    vv_mesh_region *r = w->last;
    /* In level index coordinates (about the middle of the grid), then mapped: a linear map
     * M takes the area vector n to cof(M) n and volumes to det(M) times theirs. */
    double q[3][3];
    const double *src[3] = {pa, pb, pc};
    for (int k = 0; k < 3; k++)
        for (int i = 0; i < 3; i++)
            q[k][i] = src[k][i] - w->ref[i];
    double u[3], v[3], n[3], nw[3];
    for (int i = 0; i < 3; i++) {
        u[i] = q[1][i] - q[0][i];
        v[i] = q[2][i] - q[0][i];
    }
    n[0] = u[1] * v[2] - u[2] * v[1];
    n[1] = u[2] * v[0] - u[0] * v[2];
    n[2] = u[0] * v[1] - u[1] * v[0];
    for (int i = 0; i < 3; i++)
        nw[i] = w->cof[3 * i] * n[0] + w->cof[3 * i + 1] * n[1] + w->cof[3 * i + 2] * n[2];
    r->area += 0.5 * sqrt(nw[0] * nw[0] + nw[1] * nw[1] + nw[2] * nw[2]);
    /* Signed volume of the tetrahedron (ref, a, b, c): the sums of a closed surface give
     * the volume it encloses. */
    r->volume += w->det * (q[0][0] * n[0] + q[0][1] * n[1] + q[0][2] * n[2]) / 6.0;
    r->triangles++;
    if (w->sink == NULL)
        return;
    tri *t = vv_reserve(w->tbuf, &w->cap_tbuf, w->ntbuf + 1, sizeof *t);
    if (t == NULL) {
        w->oom = 1;
        return;
    }
    w->tbuf = t;
    w->tbuf[w->ntbuf++] = (tri){id, {a, b, c}};
}

/* One cell's surface of region r (scalar: r = 1, inside where the value >= thr). v: the
 * corner values; cx, cy, cz: the cell's lowest corner in level voxels (may be -1). */
static void cell(walker *w, const uint32_t *v, const float *f, uint32_t r, int cs, size_t xx,
                 size_t yy, int64_t cx, int64_t cy, int64_t cz)
{
    const uint8_t *t = case_tris[cs];
    uint32_t ids[3] = {0, 0, 0};
    double p[3][3];
    for (int k = 0; k < 3 * case_ntri[cs]; k++) {
        int e = t[k], axis = e / 4, a = edge_a[e], b = a + (1 << axis);
        int di = a & 1, dj = a >> 1 & 1, dk = a >> 2 & 1;
        /* Which side is inside: an edge between two labels holds a vertex for each. */
        int side = f ? 0 : v[a] == r ? 0 : 1;
        double tt = 0.5;
        if (f) {
            float fa = f[a], fb = f[b];
            if (isfinite(fa) && isfinite(fb) && fb != fa)
                tt = (w->thr - fa) / (fb - fa);
        }
        double *q = p[k % 3];
        q[0] = (double)(cx + di);
        q[1] = (double)(cy + dj);
        q[2] = (double)(cz + dk);
        q[axis] += tt;
        if (w->sink) { /* areas and volumes alone need no shared vertices */
            size_t at, cell_xy = (yy + (size_t)dj) * w->nxp + xx + (size_t)di;
            int which;
            if (axis == 2) {
                which = 2;
                at = cell_xy * 2 + (size_t)side;
            } else {
                which = dk;
                at = (cell_xy * 2 + (size_t)axis) * 2 + (size_t)side;
            }
            ids[k % 3] = vertex(w, which, at, q);
        }
        if (k % 3 == 2)
            add_triangle(w, r, ids[0], ids[1], ids[2], p[0], p[1], p[2]);
    }
}

/* The cells between two padded planes (voxel slices cz and cz + 1). */
static void layer(walker *w, const void *lo, const void *hi, int64_t cz)
{
    const size_t nxp = w->nxp, nyp = w->nyp;
    for (size_t yy = 0; yy + 1 < nyp; yy++) {
        size_t o = yy * nxp;
        if (w->scalar) {
            const float *a = (const float *)lo + o, *b = a + nxp, *c = (const float *)hi + o,
                        *d = c + nxp;
            for (size_t xx = 0; xx + 1 < nxp; xx++) {
                float f[8] = {a[xx], a[xx + 1], b[xx], b[xx + 1],
                              c[xx], c[xx + 1], d[xx], d[xx + 1]};
                int cs = 0;
                for (int k = 0; k < 8; k++)
                    cs |= (f[k] >= w->thr) << k;
                if (cs != 0 && cs != 255)
                    cell(w, NULL, f, 1, cs, xx, yy, (int64_t)xx - 1, (int64_t)yy - 1, cz);
            }
            continue;
        }
        const uint32_t *a = (const uint32_t *)lo + o, *b = a + nxp,
                       *c = (const uint32_t *)hi + o, *d = c + nxp;
        for (size_t xx = 0; xx + 1 < nxp; xx++) {
            /* Two neighbours of a row at once: a cell with one value has no surface. */
            uint64_t ra, rb, rc, rd;
            memcpy(&ra, a + xx, 8);
            memcpy(&rb, b + xx, 8);
            memcpy(&rc, c + xx, 8);
            memcpy(&rd, d + xx, 8);
            if (ra == rb && ra == rc && ra == rd && (uint32_t)ra == (uint32_t)(ra >> 32))
                continue;
            uint32_t v0 = a[xx];
            uint32_t v[8] = {v0, a[xx + 1], b[xx], b[xx + 1], c[xx], c[xx + 1], d[xx], d[xx + 1]};
            for (int k = 0; k < 8; k++) {
                uint32_t r = v[k];
                int seen = r == 0;
                for (int l = 0; l < k && !seen; l++)
                    seen = v[l] == r;
                if (seen)
                    continue;
                int cs = 0;
                for (int l = 0; l < 8; l++)
                    cs |= (v[l] == r) << l;
                cell(w, v, NULL, r, cs, xx, yy, (int64_t)xx - 1, (int64_t)yy - 1, cz);
            }
        }
    }
}

static int tri_cmp(const void *pa, const void *pb)
{
    const tri *a = pa, *b = pb;
    if (a->id != b->id)
        return a->id < b->id ? -1 : 1;
    for (int k = 0; k < 3; k++)
        if (a->v[k] != b->v[k])
            return a->v[k] < b->v[k] ? -1 : 1;
    return 0;
}

/* Hands the slab's vertices, then its triangles by region, to the sink. */
static int flush(walker *w, vv_error *err)
{
    if (w->oom)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the mesh (or past 2^32 "
                            "vertices)");
    if (w->sink == NULL) {
        w->nvbuf = 0;
        return VV_OK;
    }
    int rc = VV_OK;
    if (w->nvbuf)
        rc = w->sink->vertices(w->sink->ctx, w->vbuf, w->nvbuf / 3, err);
    w->nvbuf = 0;
    /* Triangles of one region together: sorted by region, then by their vertices (the
     * order of the walk, as the vertices are numbered). */
    if (w->ntbuf > 1)
        qsort(w->tbuf, w->ntbuf, sizeof *w->tbuf, tri_cmp);
    uint32_t *idx = NULL;
    size_t cap = 0;
    for (size_t i = 0; rc == VV_OK && i < w->ntbuf;) {
        size_t j = i;
        while (j < w->ntbuf && w->tbuf[j].id == w->tbuf[i].id)
            j++;
        uint32_t *q = vv_reserve(idx, &cap, 3 * (j - i), sizeof *q);
        if (q == NULL) {
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory for the mesh");
            break;
        }
        idx = q;
        for (size_t k = i; k < j; k++)
            memcpy(idx + 3 * (k - i), w->tbuf[k].v, sizeof w->tbuf[k].v);
        rc = w->sink->triangles(w->sink->ctx, w->tbuf[i].id, idx, j - i, err);
        i = j;
    }
    free(idx);
    w->ntbuf = 0;
    return rc;
}

static void clear_map(edge_map *em)
{
    for (size_t i = 0; i < em->nset; i++)
        em->slot[em->set[i]] = 0;
    em->nset = 0;
}

static int id_wanted(const vv_mesh_desc *d, uint32_t id)
{
    return d->ids == NULL || vv__ids_has(d->ids, d->nids, id);
}

/* The region a stored label id belongs to (0: not meshed). */
static uint32_t region_of(const vv_mesh_desc *d, uint32_t merged, uint32_t v)
{
    if (v == 0 || !id_wanted(d, v))
        return 0;
    return merged ? merged : v;
}

void vv_mesh_desc_default(vv_mesh_desc *d)
{
    memset(d, 0, sizeof *d);
    d->channel = VV_CH_LABEL;
}

int vv_mesh_extract(vv_store *s, const vv_mesh_desc *d, const vv_mesh_sink *sink,
                    vv_mesh_result *out, vv_error *err)
{
    double t_start = vv_now();
    memset(out, 0, sizeof *out);
    pthread_once(&table_once, build_table);
    const vv_store_meta *m = vv_store_meta_get(s);
    const char *path = vv_store_path(s);
    if (!m->complete)
        return vv_error_set(err, VV_EINCOMPLETE, 0,
                            "%s: incomplete ingest; run `volvault ingest --resume`", path);
    int ch = d->channel;
    if (ch < 0 || ch >= VV_CH_COUNT || ch == VV_CH_GRADIENT || !m->ch[ch].present)
        return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no %s channel to mesh", path,
                            ch >= 0 && ch < VV_CH_COUNT ? vv_channel_name(ch) : "such");
    const vv_channel_info *ci = &m->ch[ch];
    if (d->level < 0 || d->level >= ci->levels)
        return vv_error_set(err, VV_EINVAL, 0, "%s: level %d is not stored (levels 0..%d)",
                            path, d->level, ci->levels - 1);
    if (ch == VV_CH_SCALAR && !isfinite(d->threshold))
        return vv_error_set(err, VV_EINVAL, 0, "%s: the iso-value must be finite", path);

    walker w = {.d = d, .sink = sink, .scalar = ch == VV_CH_SCALAR, .thr = (float)d->threshold};
    const vv_level_info *li = &ci->level[d->level];
    memcpy(w.n, li->dims, sizeof w.n);
    w.nxp = (size_t)w.n[0] + 2;
    w.nyp = (size_t)w.n[1] + 2;
    const uint64_t zero[3] = {0, 0, 0};
    vv_transform_level(&m->world, d->level, zero, &w.to);
    if (d->voxel_coords) {
        /* Level-0 voxel indices: i0 = (i + 1/2) 2^L - 1/2. */
        vv_transform id;
        double one[3] = {1, 1, 1};
        vv_transform_from_spacing(&id, one);
        vv_transform_level(&id, d->level, zero, &w.to);
    }
    /* cof(M) = det(M) M^-T; with the winding flipped for a mirroring map, the volumes' sign
     * comes out right. */
    double inv[12] = {0};
    double det = vv_affine_inverse(w.to.m, inv);
    w.flip = det < 0;
    w.det = det;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            w.cof[3 * i + j] = det * inv[4 * j + i];
    w.ref[0] = (double)w.n[0] / 2;
    w.ref[1] = (double)w.n[1] / 2;
    w.ref[2] = (double)w.n[2] / 2;

    const size_t plane = w.nxp * w.nyp, es = vv_type_size(ci->type);
    const uint64_t S = m->brick;
    /* Planes 0..S: the slice before the slab, then the slab (padded). */
    uint32_t *planes = malloc((S + 1) * plane * 4);
    void *raw = malloc((size_t)(w.n[0] * w.n[1]) * S * es);
    int maps = 1;
    for (int k = 0; sink && k < 3; k++)
        maps &= (w.em[k].slot = calloc(plane * (k < 2 ? 4 : 2), sizeof(uint32_t))) != NULL;
    uint32_t *lut = NULL;
    int rc = VV_OK;
    if (!planes || !raw || !maps) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "%s: out of memory for a %llux%llu slab", path,
                          (unsigned long long)w.n[0], (unsigned long long)w.n[1]);
        goto done;
    }
    uint32_t pad_u = 0;
    float pad_f = -INFINITY;
    uint32_t pad;
    memcpy(&pad, w.scalar ? (void *)&pad_f : (void *)&pad_u, 4);
    for (size_t i = 0; i < plane; i++)
        planes[i] = pad;
    /* Labels not meshed read as background; merged ones as the first listed. Stored values
     * of 8 and 16 bits go through a table (the scan's as float bits). */
    uint32_t merged = d->merge && d->ids && d->nids ? d->ids[0] : 0;
    if (es <= 2) {
        size_t nl = es == 1 ? 256 : 65536;
        lut = malloc(nl * sizeof *lut);
        if (lut == NULL) {
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            goto done;
        }
        for (size_t v = 0; v < nl; v++) {
            if (w.scalar) {
                float f = (float)((double)v * ci->scale + ci->offset);
                memcpy(&lut[v], &f, 4);
            } else {
                lut[v] = region_of(d, merged, (uint32_t)v);
            }
        }
    }
    vv_progress pr;
    if (d->progress) {
        vv_progress_begin(&pr, "mesh", w.n[2]);
        pr.unit = "slices";
    }
    /* Cell layer cz spans slices cz and cz + 1, for cz = -1 .. n - 1; a slab holds the
     * layers of slices z0 - 1 .. z0 + np - 1 (those past the last slice are padding). */
    for (uint64_t z0 = 0; rc == VV_OK && z0 <= w.n[2]; z0 += S) {
        uint64_t np = w.n[2] + 1 - z0 < S ? w.n[2] + 1 - z0 : S;
        uint64_t zr = z0 < w.n[2] ? (w.n[2] - z0 < np ? w.n[2] - z0 : np) : 0;
        if (zr) {
            uint64_t lo[3] = {0, 0, z0}, hi[3] = {w.n[0], w.n[1], z0 + zr};
            rc = vv_store_region_read(s, ch, d->level, lo, hi, raw, err);
            if (rc != VV_OK) {
                vv_error_prefix(err, "%s: %s level %d slices %llu..%llu", path,
                                vv_channel_name(ch), d->level, (unsigned long long)z0,
                                (unsigned long long)(z0 + zr - 1));
                break;
            }
        }
        for (uint64_t p = 0; p < np; p++) {
            uint32_t *dst = planes + (p + 1) * plane;
            if (p >= zr) {
                for (size_t i = 0; i < plane; i++)
                    dst[i] = pad;
                continue;
            }
            for (size_t i = 0; i < w.nxp; i++)
                dst[i] = dst[plane - w.nxp + i] = pad;
            for (uint64_t y = 0; y < w.n[1]; y++) {
                uint32_t *row = dst + (y + 1) * w.nxp + 1;
                const uint8_t *src = (const uint8_t *)raw + ((p * w.n[1] + y) * w.n[0]) * es;
                row[-1] = row[w.n[0]] = pad;
                if (es == 1)
                    for (uint64_t x = 0; x < w.n[0]; x++)
                        row[x] = lut[src[x]];
                else if (es == 2)
                    for (uint64_t x = 0; x < w.n[0]; x++)
                        row[x] = lut[((const uint16_t *)src)[x]];
                else
                    for (uint64_t x = 0; x < w.n[0]; x++)
                        row[x] = region_of(d, merged, ((const uint32_t *)src)[x]);
            }
        }
        for (uint64_t p = 0; p < np; p++) {
            layer(&w, planes + p * plane, planes + (p + 1) * plane, (int64_t)(z0 + p) - 1);
            /* The upper plane's edges are the next layer's lower ones. */
            if (sink) {
                clear_map(&w.em[0]);
                clear_map(&w.em[2]);
                edge_map lower = w.em[0];
                w.em[0] = w.em[1];
                w.em[1] = lower;
            }
        }
        if (np)
            memcpy(planes, planes + np * plane, plane * 4);
        if (rc == VV_OK)
            rc = flush(&w, err);
        if (d->progress)
            vv_progress_update(&pr, z0 + zr);
    }
    if (d->progress)
        vv_progress_end(&pr);
    if (rc == VV_OK) {
        if (w.reg.n > 1)
            qsort(w.reg.r, w.reg.n, sizeof *w.reg.r, region_cmp);
        out->regions = w.reg.r;
        out->count = w.reg.n;
        w.reg.r = NULL;
        out->vertices = w.nvert;
        for (size_t i = 0; i < out->count; i++)
            out->triangles += out->regions[i].triangles;
    }
done:
    free(lut);
    free(planes);
    free(raw);
    for (int k = 0; k < 3; k++) {
        free(w.em[k].slot);
        free(w.em[k].set);
    }
    free(w.vbuf);
    free(w.tbuf);
    free(w.reg.r);
    free(w.reg.keys);
    free(w.reg.slot);
    out->seconds = vv_now() - t_start;
    return rc;
}

void vv_mesh_result_free(vv_mesh_result *r)
{
    free(r->regions);
    memset(r, 0, sizeof *r);
}
