/* Triangle meshes as world objects: OBJ, PLY and STL readers (every index and coordinate
 * checked), smooth vertex normals, one bounding-volume hierarchy over every mesh of a world
 * in world coordinates, and its traversal, which the shader repeats (docs/ALGORITHMS.md,
 * "Meshes in the ray caster"). */
#define _GNU_SOURCE
#include "render_private.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stdarg.h>
#include <strings.h>
#include <sys/stat.h>

#define MESH_MAX_TRIS (8u << 20)

typedef struct growf {
    float *p;
    size_t n, cap;
} growf;

typedef struct growu {
    uint32_t *p;
    size_t n, cap;
} growu;

static int pushf(growf *g, float v)
{
    float *p = vv_reserve(g->p, &g->cap, g->n + 1, sizeof *p);
    if (p == NULL)
        return 0;
    g->p = p;
    g->p[g->n++] = v;
    return 1;
}

static int pushu(growu *g, uint32_t v)
{
    uint32_t *p = vv_reserve(g->p, &g->cap, g->n + 1, sizeof *p);
    if (p == NULL)
        return 0;
    g->p = p;
    g->p[g->n++] = v;
    return 1;
}

static int oom(vv_error *err, const char *path)
{
    return vv_error_set(err, VV_ENOMEM, 0, "%s: out of memory", path);
}

static int bad(vv_error *err, const char *path, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static int bad(vv_error *err, const char *path, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return vv_error_set(err, VV_EFORMAT, 0, "%s: %s", path, msg);
}

/* ---- OBJ: v lines and f lines (polygons as fans; v, v/t, v//n, v/t/n; negative indices
 * count back from the last vertex); other lines are skipped. ---- */
static int read_obj(const char *path, const char *text, size_t len, growf *v, growu *t,
                    vv_error *err)
{
    size_t line = 0;
    const char *p = text, *end = text + len;
    while (p < end) {
        const char *e = memchr(p, '\n', (size_t)(end - p));
        if (e == NULL)
            e = end;
        line++;
        char buf[4096];
        size_t n = (size_t)(e - p) < sizeof buf - 1 ? (size_t)(e - p) : sizeof buf - 1;
        memcpy(buf, p, n);
        buf[n] = '\0';
        p = e + 1;
        char *s = buf;
        while (isspace((unsigned char)*s))
            s++;
        if (s[0] == 'v' && isspace((unsigned char)s[1])) {
            char *q = s + 1;
            for (int k = 0; k < 3; k++) {
                char *r;
                errno = 0;
                double c = strtod(q, &r);
                if (r == q)
                    return bad(err, path, "line %zu: a vertex wants three coordinates", line);
                if (!isfinite(c) || fabs(c) > 1e30)
                    return bad(err, path, "line %zu: vertex %zu: coordinate %.*s is not finite",
                               line, v->n / 3 + 1, (int)(r - q), q);
                if (!pushf(v, (float)c))
                    return oom(err, path);
                q = r;
            }
        } else if (s[0] == 'f' && isspace((unsigned char)s[1])) {
            long idx[64];
            int m = 0;
            char *q = s + 1;
            for (;;) {
                while (isspace((unsigned char)*q))
                    q++;
                if (*q == '\0')
                    break;
                char *r;
                errno = 0;
                long k = strtol(q, &r, 10);
                if (r == q || errno)
                    return bad(err, path, "line %zu: a face wants vertex numbers", line);
                while (*r && !isspace((unsigned char)*r))
                    r++; /* /t/n */
                long nv = (long)(v->n / 3);
                long at = k < 0 ? nv + k : k - 1;
                if (k == 0 || at < 0 || at >= nv)
                    return bad(err, path, "line %zu: face %zu: vertex %ld is not one of 1..%ld "
                               "(or -1..-%ld) defined before it",
                               line, t->n / 3 + 1, k, nv, nv);
                if (m == 64)
                    return bad(err, path, "line %zu: a face of more than 64 vertices", line);
                idx[m++] = at;
                q = r;
            }
            if (m < 3)
                return bad(err, path, "line %zu: a face wants at least three vertices", line);
            for (int k = 1; k + 1 < m; k++)
                if (!pushu(t, (uint32_t)idx[0]) || !pushu(t, (uint32_t)idx[k]) ||
                    !pushu(t, (uint32_t)idx[k + 1]))
                    return oom(err, path);
        }
        if (t->n / 3 > MESH_MAX_TRIS)
            return bad(err, path, "more than %u triangles", MESH_MAX_TRIS);
    }
    return VV_OK;
}

/* ---- PLY: ascii and binary (either endianness); the vertex element's x, y, z (any scalar
 * type) and the face element's vertex_indices (or vertex_index) list; other properties and
 * elements are skipped. ---- */
typedef struct plyprop {
    char name[64];
    int list;        /* a list: count type in ctype, items in type */
    int type, ctype; /* sizes coded: 1..8 with a signed/float flag, see ply_type */
} plyprop;

typedef struct plyelem {
    char name[64];
    uint64_t count;
    plyprop prop[32];
    int nprop;
} plyelem;

/* Type codes: 1 int8, 2 uint8, 3 int16, 4 uint16, 5 int32, 6 uint32, 7 float32, 8 float64. */
static int ply_type(const char *s)
{
    static const char *const names[][2] = {
        {"char", "int8"},    {"uchar", "uint8"},   {"short", "int16"},  {"ushort", "uint16"},
        {"int", "int32"},    {"uint", "uint32"},   {"float", "float32"}, {"double", "float64"}};
    for (int i = 0; i < 8; i++)
        if (strcmp(s, names[i][0]) == 0 || strcmp(s, names[i][1]) == 0)
            return i + 1;
    return 0;
}

static size_t ply_size(int t)
{
    static const size_t s[9] = {0, 1, 1, 2, 2, 4, 4, 4, 8};
    return s[t];
}

static double ply_value(const uint8_t *p, int t, int swap)
{
    uint8_t b[8];
    size_t n = ply_size(t);
    for (size_t i = 0; i < n; i++)
        b[i] = swap ? p[n - 1 - i] : p[i];
    switch (t) {
    case 1: return (int8_t)b[0];
    case 2: return b[0];
    case 3: { int16_t v; memcpy(&v, b, 2); return v; }
    case 4: { uint16_t v; memcpy(&v, b, 2); return v; }
    case 5: { int32_t v; memcpy(&v, b, 4); return v; }
    case 6: { uint32_t v; memcpy(&v, b, 4); return v; }
    case 7: { float v; memcpy(&v, b, 4); return v; }
    default: { double v; memcpy(&v, b, 8); return v; }
    }
}

/* The next number of a PLY body: text (format 0) or binary of type t; 0 when none is left. */
static int ply_number(const char **p, const char *end, int format, int t, int swap,
                      double *out)
{
    if (format == 0) {
        char *q;
        *out = strtod(*p, &q);
        if (q == *p)
            return 0;
        *p = q;
        return 1;
    }
    if ((size_t)(end - *p) < ply_size(t))
        return 0;
    *out = ply_value((const uint8_t *)*p, t, swap);
    *p += ply_size(t);
    return 1;
}

static int read_ply(const char *path, const char *text, size_t len, growf *v, growu *t,
                    vv_error *err)
{
    if (len < 4 || memcmp(text, "ply", 3) != 0)
        return bad(err, path, "not a PLY file (no 'ply' line)");
    const char *he = NULL;
    for (size_t i = 0; i + 10 <= len; i++)
        if (memcmp(text + i, "end_header", 10) == 0 && (i == 0 || text[i - 1] == '\n')) {
            he = text + i;
            break;
        }
    if (he == NULL)
        return bad(err, path, "PLY header without end_header");
    const char *body = memchr(he, '\n', (size_t)(text + len - he));
    body = body ? body + 1 : text + len;
    int format = -1; /* 0 ascii, 1 binary little, 2 binary big */
    plyelem el[16];
    int nel = 0;
    char *hdr = strndup(text, (size_t)(he - text));
    if (hdr == NULL)
        return oom(err, path);
    int rc = VV_OK;
    char *save = NULL;
    for (char *ln = strtok_r(hdr, "\n", &save); ln && rc == VV_OK; ln = strtok_r(NULL, "\n", &save)) {
        char w[4][64] = {{0}};
        int nw = sscanf(ln, "%63s %63s %63s %63s", w[0], w[1], w[2], w[3]);
        if (nw <= 0 || strcmp(w[0], "ply") == 0 || strcmp(w[0], "comment") == 0 ||
            strcmp(w[0], "obj_info") == 0)
            continue;
        if (strcmp(w[0], "format") == 0) {
            format = strcmp(w[1], "ascii") == 0                  ? 0
                     : strcmp(w[1], "binary_little_endian") == 0 ? 1
                     : strcmp(w[1], "binary_big_endian") == 0    ? 2
                                                                  : -1;
            if (format < 0)
                rc = bad(err, path, "unknown PLY format '%s'", w[1]);
        } else if (strcmp(w[0], "element") == 0 && nw >= 3) {
            if (nel == 16) {
                rc = bad(err, path, "more than 16 PLY elements");
                break;
            }
            plyelem *e = &el[nel++];
            memset(e, 0, sizeof *e);
            snprintf(e->name, sizeof e->name, "%s", w[1]);
            char *r;
            e->count = strtoull(w[2], &r, 10);
            if (*r || w[2][0] == '-')
                rc = bad(err, path, "element %s: count '%s' is not a number", w[1], w[2]);
        } else if (strcmp(w[0], "property") == 0 && nel > 0) {
            plyelem *e = &el[nel - 1];
            if (e->nprop == 32) {
                rc = bad(err, path, "element %s: more than 32 properties", e->name);
                break;
            }
            plyprop *pp = &e->prop[e->nprop++];
            memset(pp, 0, sizeof *pp);
            if (strcmp(w[1], "list") == 0 && nw == 4) {
                /* property list COUNT ITEM NAME: four words after "property" */
                char w5[64] = "";
                sscanf(ln, "%*s %*s %*s %*s %63s", w5);
                pp->list = 1;
                pp->ctype = ply_type(w[2]);
                pp->type = ply_type(w[3]);
                snprintf(pp->name, sizeof pp->name, "%s", w5);
                if (!pp->ctype || !pp->type || pp->ctype >= 7 || !w5[0])
                    rc = bad(err, path, "element %s: bad list property '%s'", e->name, ln);
            } else {
                pp->type = ply_type(w[1]);
                snprintf(pp->name, sizeof pp->name, "%s", w[2]);
                if (!pp->type)
                    rc = bad(err, path, "element %s: unknown property type '%s'", e->name, w[1]);
            }
        } else {
            rc = bad(err, path, "PLY header line '%.60s' is not understood", ln);
        }
    }
    free(hdr);
    if (rc != VV_OK)
        return rc;
    if (format < 0)
        return bad(err, path, "PLY header without a format line");
    const int swap = format == 2;
    const char *p = body, *end = text + len;
    uint64_t nverts = 0;
    for (int ei = 0; ei < nel && rc == VV_OK; ei++) {
        plyelem *e = &el[ei];
        int isv = strcmp(e->name, "vertex") == 0, isf = strcmp(e->name, "face") == 0;
        int px = -1, py = -1, pz = -1, pf = -1;
        for (int k = 0; k < e->nprop; k++) {
            const char *n = e->prop[k].name;
            if (isv && !e->prop[k].list) {
                px = strcmp(n, "x") == 0 ? k : px;
                py = strcmp(n, "y") == 0 ? k : py;
                pz = strcmp(n, "z") == 0 ? k : pz;
            }
            if (isf && e->prop[k].list &&
                (strcmp(n, "vertex_indices") == 0 || strcmp(n, "vertex_index") == 0))
                pf = k;
        }
        if (isv && (px < 0 || py < 0 || pz < 0))
            return bad(err, path, "the vertex element has no x, y and z");
        if (isf && pf < 0)
            return bad(err, path, "the face element has no vertex_indices list");
        if (isv)
            nverts = e->count;
        if (isf && nverts == 0 && e->count > 0)
            return bad(err, path, "faces before (or without) vertices");
        for (uint64_t r = 0; r < e->count && rc == VV_OK; r++) {
            double xyz[3] = {0, 0, 0};
            long ids[64];
            int nids = 0;
            for (int k = 0; k < e->nprop && rc == VV_OK; k++) {
                const plyprop *pp = &e->prop[k];
                uint64_t cnt = 1;
                if (pp->list) {
                    double c;
                    if (!ply_number(&p, end, format, pp->ctype, swap, &c))
                        return bad(err, path, "element %s %llu: %s", e->name,
                                   (unsigned long long)r,
                                   format ? "truncated" : "a list count is missing");
                    if (c < 0 || c > 65535 || c != floor(c))
                        return bad(err, path, "element %s %llu: list count %g", e->name,
                                   (unsigned long long)r, c);
                    cnt = (uint64_t)c;
                }
                for (uint64_t j = 0; j < cnt; j++) {
                    double val;
                    if (!ply_number(&p, end, format, pp->type, swap, &val))
                        return bad(err, path, "element %s %llu: %s", e->name,
                                   (unsigned long long)r,
                                   format ? "truncated" : "a value is missing");
                    if (isv && k == px)
                        xyz[0] = val;
                    if (isv && k == py)
                        xyz[1] = val;
                    if (isv && k == pz)
                        xyz[2] = val;
                    if (isf && k == pf) {
                        if (nids == 64)
                            return bad(err, path, "face %llu: more than 64 vertices",
                                       (unsigned long long)r);
                        if (!(val >= 0 && val < (double)nverts) || val != floor(val))
                            return bad(err, path, "face %llu: vertex index %g is not in 0..%llu",
                                       (unsigned long long)r, val,
                                       (unsigned long long)(nverts - 1));
                        ids[nids++] = (long)val;
                    }
                }
            }
            if (isv) {
                for (int k = 0; k < 3; k++) {
                    if (!isfinite(xyz[k]) || fabs(xyz[k]) > 1e30)
                        return bad(err, path, "vertex %llu: coordinate %g is not finite",
                                   (unsigned long long)r, xyz[k]);
                    if (!pushf(v, (float)xyz[k]))
                        return oom(err, path);
                }
            }
            if (isf) {
                if (nids < 3)
                    return bad(err, path, "face %llu has fewer than three vertices",
                               (unsigned long long)r);
                for (int k = 1; k + 1 < nids; k++)
                    if (!pushu(t, (uint32_t)ids[0]) || !pushu(t, (uint32_t)ids[k]) ||
                        !pushu(t, (uint32_t)ids[k + 1]))
                        return oom(err, path);
                if (t->n / 3 > MESH_MAX_TRIS)
                    return bad(err, path, "more than %u triangles", MESH_MAX_TRIS);
            }
        }
    }
    return rc;
}

/* ---- STL: binary (80-byte header, count, 50 bytes a triangle) or ASCII (solid ...
 * facet ... vertex x y z); vertices are not shared. ---- */
static int read_stl(const char *path, const char *text, size_t len, growf *v, growu *t,
                    vv_error *err)
{
    int ascii = len >= 5 && strncasecmp(text, "solid", 5) == 0;
    if (len >= 84) {
        uint32_t n;
        memcpy(&n, text + 80, 4);
        if (84 + (uint64_t)n * 50 == len)
            ascii = 0; /* binary files may start with "solid" too */
    }
    if (!ascii) {
        if (len < 84)
            return bad(err, path, "a binary STL shorter than its 84-byte header");
        uint32_t n;
        memcpy(&n, text + 80, 4);
        if (84 + (uint64_t)n * 50 != len)
            return bad(err, path, "binary STL of %zu bytes does not hold the %u triangles its "
                       "header counts",
                       len, n);
        if (n > MESH_MAX_TRIS)
            return bad(err, path, "more than %u triangles", MESH_MAX_TRIS);
        for (uint32_t i = 0; i < n; i++) {
            const char *r = text + 84 + (size_t)i * 50 + 12;
            for (int k = 0; k < 9; k++) {
                float c;
                memcpy(&c, r + 4 * k, 4);
                if (!isfinite(c))
                    return bad(err, path, "triangle %u: coordinate is not finite", i);
                if (!pushf(v, c))
                    return oom(err, path);
            }
            for (int k = 0; k < 3; k++)
                if (!pushu(t, 3 * i + (uint32_t)k))
                    return oom(err, path);
        }
        return VV_OK;
    }
    const char *p = text, *end = text + len;
    size_t nv = 0;
    while (p < end) {
        const char *q = strstr(p, "vertex");
        if (q == NULL || q >= end)
            break;
        q += 6;
        for (int k = 0; k < 3; k++) {
            char *r;
            double c = strtod(q, &r);
            if (r == q)
                return bad(err, path, "vertex %zu wants three coordinates", nv + 1);
            if (!isfinite(c) || fabs(c) > 1e30)
                return bad(err, path, "vertex %zu: coordinate is not finite", nv + 1);
            if (!pushf(v, (float)c))
                return oom(err, path);
            q = r;
        }
        nv++;
        p = q;
    }
    if (nv % 3)
        return bad(err, path, "%zu vertices: not whole triangles", nv);
    for (size_t i = 0; i < nv; i++)
        if (!pushu(t, (uint32_t)i))
            return oom(err, path);
    if (nv / 3 > MESH_MAX_TRIS)
        return bad(err, path, "more than %u triangles", MESH_MAX_TRIS);
    return VV_OK;
}

int vv_mesh_geom_read(vv_mesh_geom *g, const char *path, vv_error *err)
{
    memset(g, 0, sizeof *g);
    char *text;
    size_t len;
    /* Read whole, with a buffer of the file's size (at most 4 GiB). */
    struct stat sb;
    if (stat(path, &sb) != 0)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
    if (!S_ISREG(sb.st_mode) || (uint64_t)sb.st_size > ((uint64_t)4 << 30))
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a regular file of at most 4 GiB", path);
    int rc = vv_read_file(path, (size_t)sb.st_size, &text, &len, err);
    if (rc != VV_OK)
        return rc;
    size_t n = strlen(path);
    const char *ext = n >= 4 ? path + n - 4 : "";
    growf v = {0};
    growu t = {0};
    if (strcasecmp(ext, ".obj") == 0)
        rc = read_obj(path, text, len, &v, &t, err);
    else if (strcasecmp(ext, ".ply") == 0)
        rc = read_ply(path, text, len, &v, &t, err);
    else if (strcasecmp(ext, ".stl") == 0)
        rc = read_stl(path, text, len, &v, &t, err);
    else
        rc = bad(err, path, "a mesh file ends in .obj, .ply or .stl");
    free(text);
    if (rc == VV_OK && t.n == 0)
        rc = bad(err, path, "no triangles");
    if (rc != VV_OK) {
        free(v.p);
        free(t.p);
        return rc;
    }
    g->pos = v.p;
    g->nv = v.n / 3;
    g->tri = t.p;
    g->nt = t.n / 3;
    return VV_OK;
}

void vv_mesh_geom_free(vv_mesh_geom *g)
{
    free(g->pos);
    free(g->tri);
    memset(g, 0, sizeof *g);
}

/* ---- the hierarchy ---- */

/* Per triangle, world positions and unit vertex normals (area-weighted means of the faces
 * around each vertex of its mesh), its mesh, and its centroid for the build. */
typedef struct btri {
    float p[3][3], n[3][3];
    float c[3];
    int mesh;
} btri;

static void box_of(const btri *t, size_t n, float lo[3], float hi[3])
{
    for (int a = 0; a < 3; a++) {
        lo[a] = INFINITY;
        hi[a] = -INFINITY;
    }
    for (size_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++)
            for (int a = 0; a < 3; a++) {
                lo[a] = fminf(lo[a], t[i].p[k][a]);
                hi[a] = fmaxf(hi[a], t[i].p[k][a]);
            }
}

static int cmp_axis;
static int btri_cmp(const void *pa, const void *pb)
{
    const btri *a = pa, *b = pb;
    float x = a->c[cmp_axis], y = b->c[cmp_axis];
    return x < y ? -1 : x > y;
}

#define LEAF_TRIS 4

/* Nodes in depth-first order: a node's left child follows it, skip names the node after its
 * subtree (the traversal's next step when the ray misses the box). */
static int build(vv__mesh_bvh *b, btri *t, size_t first, size_t n)
{
    int at = b->nnodes++;
    float lo[3], hi[3];
    box_of(t + first, n, lo, hi);
    vv__mesh_node *nd = &b->nodes[at];
    memcpy(nd->lo, lo, sizeof lo);
    memcpy(nd->hi, hi, sizeof hi);
    if (n <= LEAF_TRIS) {
        nd->first = (int32_t)first;
        nd->count = (int32_t)n;
        nd->skip = b->nnodes;
        return at;
    }
    /* Split at the median centroid along the box's longest axis. */
    int axis = 0;
    for (int a = 1; a < 3; a++)
        if (hi[a] - lo[a] > hi[axis] - lo[axis])
            axis = a;
    cmp_axis = axis;
    qsort(t + first, n, sizeof *t, btri_cmp);
    size_t half = n / 2;
    nd->first = 0;
    nd->count = 0;
    build(b, t, first, half);
    build(b, t, first + half, n - half);
    b->nodes[at].skip = b->nnodes;
    return at;
}

/* A mesh's cuts: the world's (in world coordinates) and its own (in the file's). */
static void mesh_cuts(vv__cuts *c, const vv_world *w, const vv_world_mesh *m)
{
    static const double id[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
    double inv[12];
    memcpy(inv, id, sizeof inv);
    vv_affine_inverse(m->matrix, inv);
    vv__cuts_make(c, w, id, m->cuts, m->cut_count, inv);
}

int vv__mesh_bvh_build(vv__mesh_bvh *b, const vv_world *w, vv_error *err)
{
    memset(b, 0, sizeof *b);
    for (int m = 0; m < w->mesh_count; m++)
        mesh_cuts(&b->cuts[m], w, &w->meshes[m]);
    size_t nt = 0;
    for (int m = 0; m < w->mesh_count; m++)
        if (!w->meshes[m].hidden)
            nt += w->meshes[m].geom->nt;
    if (nt == 0)
        return VV_OK;
    if (nt > MESH_MAX_TRIS)
        return vv_error_set(err, VV_ERANGE, 0, "the world's meshes have %zu triangles; at most "
                            "%u",
                            nt, MESH_MAX_TRIS);
    btri *t = malloc(nt * sizeof *t);
    b->nodes = malloc(2 * nt * sizeof *b->nodes);
    if (t == NULL || b->nodes == NULL) {
        free(t);
        free(b->nodes);
        b->nodes = NULL;
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the meshes");
    }
    size_t at = 0;
    for (int m = 0; m < w->mesh_count; m++) {
        const vv_world_mesh *wm = &w->meshes[m];
        if (wm->hidden)
            continue;
        const vv_mesh_geom *g = wm->geom;
        const double *M = wm->matrix;
        /* World positions, then area-weighted vertex normals (in world coordinates). */
        float *wp = malloc(g->nv * 3 * sizeof *wp);
        double *vn = calloc(g->nv * 3, sizeof *vn);
        if (wp == NULL || vn == NULL) {
            free(wp);
            free(vn);
            free(t);
            vv__mesh_bvh_free(b);
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the meshes");
        }
        for (size_t i = 0; i < g->nv; i++)
            for (int a = 0; a < 3; a++)
                wp[3 * i + a] = (float)(M[4 * a] * g->pos[3 * i] + M[4 * a + 1] * g->pos[3 * i + 1] +
                                        M[4 * a + 2] * g->pos[3 * i + 2] + M[4 * a + 3]);
        for (size_t i = 0; i < g->nt; i++) {
            const uint32_t *q = g->tri + 3 * i;
            double u[3], v[3];
            for (int a = 0; a < 3; a++) {
                u[a] = (double)wp[3 * q[1] + a] - wp[3 * q[0] + a];
                v[a] = (double)wp[3 * q[2] + a] - wp[3 * q[0] + a];
            }
            double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                           u[0] * v[1] - u[1] * v[0]};
            for (int k = 0; k < 3; k++)
                for (int a = 0; a < 3; a++)
                    vn[3 * q[k] + a] += n[a];
        }
        for (size_t i = 0; i < g->nt; i++, at++) {
            btri *o = &t[at];
            o->mesh = m;
            for (int k = 0; k < 3; k++) {
                uint32_t vi = g->tri[3 * i + k];
                double l = sqrt(vn[3 * vi] * vn[3 * vi] + vn[3 * vi + 1] * vn[3 * vi + 1] +
                                vn[3 * vi + 2] * vn[3 * vi + 2]);
                for (int a = 0; a < 3; a++) {
                    o->p[k][a] = wp[3 * vi + a];
                    o->n[k][a] = l > 0 ? (float)(vn[3 * vi + a] / l) : 0.0f;
                }
            }
            for (int a = 0; a < 3; a++)
                o->c[a] = (o->p[0][a] + o->p[1][a] + o->p[2][a]) / 3.0f;
        }
        free(wp);
        free(vn);
    }
    build(b, t, 0, nt);
    b->tris = malloc(nt * sizeof *b->tris);
    if (b->tris == NULL) {
        free(t);
        vv__mesh_bvh_free(b);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the meshes");
    }
    for (size_t i = 0; i < nt; i++) {
        memcpy(b->tris[i].p, t[i].p, sizeof t[i].p);
        memcpy(b->tris[i].n, t[i].n, sizeof t[i].n);
        b->tris[i].mesh = t[i].mesh;
    }
    b->ntris = nt;
    static _Atomic uint64_t builds;
    b->gen = ++builds;
    free(t);
    return VV_OK;
}

void vv__mesh_bvh_free(vv__mesh_bvh *b)
{
    free(b->nodes);
    free(b->tris);
    memset(b, 0, sizeof *b);
}

/* The slab test of the shader's mesh_box(): does the ray enter the box before tmax? */
static int hits_box(const vv__mesh_node *nd, const float o[3], const float inv[3], float tmin,
                    float tmax)
{
    float t0 = tmin, t1 = tmax;
    for (int a = 0; a < 3; a++) {
        float ta = (nd->lo[a] - o[a]) * inv[a], tb = (nd->hi[a] - o[a]) * inv[a];
        t0 = fmaxf(t0, fminf(ta, tb));
        t1 = fminf(t1, fmaxf(ta, tb));
    }
    return t0 <= t1;
}

/* Moller-Trumbore, as the shader's mesh_tri(): t in (tmin, *best], barycentrics u, v. */
static int hits_tri(const vv__mesh_tri *tr, const float o[3], const float d[3], float tmin,
                    float best, float *t, float *bu, float *bv)
{
    float e1[3], e2[3], pv[3], tv[3], qv[3];
    for (int a = 0; a < 3; a++) {
        e1[a] = tr->p[1][a] - tr->p[0][a];
        e2[a] = tr->p[2][a] - tr->p[0][a];
    }
    pv[0] = d[1] * e2[2] - d[2] * e2[1];
    pv[1] = d[2] * e2[0] - d[0] * e2[2];
    pv[2] = d[0] * e2[1] - d[1] * e2[0];
    float det = e1[0] * pv[0] + e1[1] * pv[1] + e1[2] * pv[2];
    if (fabsf(det) < 1e-20f)
        return 0;
    float id = 1.0f / det;
    for (int a = 0; a < 3; a++)
        tv[a] = o[a] - tr->p[0][a];
    float u = (tv[0] * pv[0] + tv[1] * pv[1] + tv[2] * pv[2]) * id;
    if (u < 0.0f || u > 1.0f)
        return 0;
    qv[0] = tv[1] * e1[2] - tv[2] * e1[1];
    qv[1] = tv[2] * e1[0] - tv[0] * e1[2];
    qv[2] = tv[0] * e1[1] - tv[1] * e1[0];
    float v = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) * id;
    if (v < 0.0f || u + v > 1.0f)
        return 0;
    float tt = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) * id;
    if (!(tt > tmin && tt <= best))
        return 0;
    *t = tt;
    *bu = u;
    *bv = v;
    return 1;
}

int vv__mesh_trace(const vv__mesh_bvh *b, const vv_world *w, const float o[3],
                   const float d[3], float tmin, float tmax, vv__mesh_hit *h)
{
    if (b->ntris == 0)
        return 0;
    float inv[3];
    for (int a = 0; a < 3; a++)
        inv[a] = 1.0f / d[a];
    /* Up to 8 hits cut away are stepped over. */
    for (int pass = 0; pass < 8; pass++) {
        float best = tmax;
        int found = -1, prio = 0;
        float bu = 0, bv = 0;
        for (int i = 0; i < b->nnodes;) {
            const vv__mesh_node *nd = &b->nodes[i];
            if (!hits_box(nd, o, inv, tmin, best)) {
                i = nd->skip;
                continue;
            }
            for (int k = 0; k < nd->count; k++) {
                const vv__mesh_tri *tr = &b->tris[nd->first + k];
                float t, u, v;
                if (!hits_tri(tr, o, d, tmin, best, &t, &u, &v))
                    continue;
                int pr = w->meshes[tr->mesh].priority;
                /* A tie (the shared faces of two labels' meshes): the higher priority. */
                if (found >= 0 && t == best && pr <= prio)
                    continue;
                best = t;
                found = nd->first + k;
                prio = pr;
                bu = u;
                bv = v;
            }
            i++;
        }
        if (found < 0)
            return 0;
        const vv__mesh_tri *tr = &b->tris[found];
        float p[3];
        for (int a = 0; a < 3; a++)
            p[a] = o[a] + d[a] * best;
        if (b->cuts[tr->mesh].n > 0 && vv__cut_away(&b->cuts[tr->mesh], p)) {
            tmin = best;
            continue;
        }
        h->t = best;
        h->mesh = tr->mesh;
        for (int a = 0; a < 3; a++)
            h->n[a] = (1 - bu - bv) * tr->n[0][a] + bu * tr->n[1][a] + bv * tr->n[2][a];
        return 1;
    }
    return 0;
}

/* The shader's surface_lit(): Blinn-Phong with the surfaces' light (the first volume's),
 * both sides lit; n is a unit normal. */
void vv__surface_lit(const float rgb[3], const float n[3], const float view[3],
                     const vv__shade *light, float ka, float kd, float ks, float shininess,
                     float out[3])
{
    float L[3], H[3], hn = 0, dd = 0, dh = 0;
    for (int a = 0; a < 3; a++) {
        L[a] = light->headlight ? view[a] : light->light_dir[a];
        H[a] = L[a] + view[a];
        hn += H[a] * H[a];
    }
    hn = sqrtf(hn);
    for (int a = 0; a < 3; a++) {
        dd += n[a] * L[a];
        dh += n[a] * H[a];
    }
    dd = fabsf(dd);
    dh = hn > 0 ? fabsf(dh / hn) : 0;
    float sp = ks * powf(dh, shininess);
    for (int a = 0; a < 3; a++)
        out[a] = (rgb[a] * (ka + kd * dd) + sp) * light->light_color[a];
}

void vv__mesh_shade(const vv_world_mesh *m, const float n_in[3], const float view[3],
                    const vv__shade *light, float out[4])
{
    float l = sqrtf(n_in[0] * n_in[0] + n_in[1] * n_in[1] + n_in[2] * n_in[2]);
    float rgb[3] = {(float)m->color[0], (float)m->color[1], (float)m->color[2]};
    memcpy(out, rgb, sizeof rgb);
    if (l > 0) {
        float n[3] = {n_in[0] / l, n_in[1] / l, n_in[2] / l};
        vv__surface_lit(rgb, n, view, light, (float)m->ka, (float)m->kd, (float)m->ks,
                        (float)m->shininess, out);
    }
    out[3] = (float)m->opacity;
}

/* The shader's copy: per node 8 floats (lo, skip as int bits, hi, first * 8 + count as int
 * bits, -1 for an inner node), per triangle 20 (positions, normals, the mesh as int bits). */
size_t vv__mesh_floats(const vv__mesh_bvh *b, const vv_world *w, float *out, int *tri0,
                       int *mat0)
{
    size_t n = (size_t)b->nnodes * 8;
    *tri0 = (int)n;
    n += b->ntris * 20;
    *mat0 = (int)n;
    /* Per mesh: rgb, opacity, ka, kd, ks, shininess, priority, first cut, cuts, reflectance,
     * 4 spare;
     * then its cuts, 20 floats each (m 12, type, keep outside, a 3, b 3). */
    size_t cut0 = n + (size_t)w->mesh_count * 16;
    size_t ncut = 0;
    for (int m = 0; m < w->mesh_count; m++)
        ncut += (size_t)b->cuts[m].n;
    size_t total = cut0 + ncut * 20;
    if (out == NULL)
        return total;
    for (int i = 0; i < b->nnodes; i++) {
        const vv__mesh_node *nd = &b->nodes[i];
        float *o = out + 8 * (size_t)i;
        memcpy(o, nd->lo, 12);
        memcpy(o + 3, &nd->skip, 4);
        memcpy(o + 4, nd->hi, 12);
        int32_t fc = nd->count > 0 ? nd->first * 8 + nd->count : -1;
        memcpy(o + 7, &fc, 4);
    }
    for (size_t i = 0; i < b->ntris; i++) {
        float *o = out + *tri0 + 20 * i;
        const vv__mesh_tri *t = &b->tris[i];
        memcpy(o, t->p, 36);
        memcpy(o + 9, t->n, 36);
        int32_t m = t->mesh;
        memcpy(o + 18, &m, 4);
        o[19] = 0;
    }
    size_t c = cut0;
    for (int m = 0; m < w->mesh_count; m++) {
        const vv_world_mesh *wm = &w->meshes[m];
        float *o = out + *mat0 + 16 * m;
        memset(o, 0, 16 * sizeof *o);
        for (int a = 0; a < 3; a++)
            o[a] = (float)wm->color[a];
        o[3] = (float)wm->opacity;
        o[4] = (float)wm->ka;
        o[5] = (float)wm->kd;
        o[6] = (float)wm->ks;
        o[7] = (float)wm->shininess;
        o[8] = (float)wm->priority;
        o[9] = (float)c;
        const vv__cuts *cs = &b->cuts[m];
        o[10] = (float)cs->n;
        o[11] = (float)wm->reflectance;
        for (int k = 0; k < cs->n; k++, c += 20) {
            float *q = out + c;
            memcpy(q, cs->m[k], 12 * sizeof *q);
            q[12] = (float)cs->type[k];
            q[13] = (float)cs->keep_outside[k];
            memcpy(q + 14, cs->a[k], 12);
            memcpy(q + 17, cs->b[k], 12);
        }
    }
    return total;
}
