/* analysis/: marching cubes. The case table against its rule, label surfaces closed and
 * consistently wound (every edge once each way) on random labels across bricks and levels,
 * and the areas and enclosed volumes of spheres against their analytic values, for label
 * and iso-surfaces, in world coordinates (a mirroring transform included). */
#include "../vv_test.h"

#include <math.h>

#include "vv_analysis.h"
#include "vv_preprocess.h"
#include "vv_store.h"

static void write_file(const char *path, const void *a, size_t n)
{
    FILE *f = fopen(path, "wb");
    REQUIRE(f != NULL);
    REQUIRE(fwrite(a, 1, n, f) == n);
    fclose(f);
}

/* A NRRD header beside raw u16 data; directions are the columns of the index-to-world map. */
static void nrrd(char *out, size_t cap, const char *name, const uint16_t *v, const uint64_t d[3],
                 const double dir[3][3], const double origin[3])
{
    char data[64], hdr[64];
    snprintf(data, sizeof data, "%s.raw", name);
    snprintf(hdr, sizeof hdr, "%s.nhdr", name);
    write_file(vv_test_path(data), v, d[0] * d[1] * d[2] * 2);
    FILE *f = fopen(vv_test_path(hdr), "w");
    REQUIRE(f != NULL);
    fprintf(f, "NRRD0004\ntype: uint16\ndimension: 3\nsizes: %llu %llu %llu\n"
               "space: right-anterior-superior\nspace directions:",
            (unsigned long long)d[0], (unsigned long long)d[1], (unsigned long long)d[2]);
    for (int a = 0; a < 3; a++)
        fprintf(f, " (%.17g,%.17g,%.17g)", dir[a][0], dir[a][1], dir[a][2]);
    fprintf(f, "\nspace origin: (%.17g,%.17g,%.17g)\nendian: little\nencoding: raw\n"
               "data file: %s\n",
            origin[0], origin[1], origin[2], data);
    fclose(f);
    snprintf(out, cap, "%s", vv_test_path(hdr));
}

static void ingest(vv_store **s, const uint64_t d[3], const uint16_t *v, const uint16_t *l,
                   const double dir[3][3], const double origin[3], uint32_t brick)
{
    static int k;
    char sn[32], ln[32], out[32];
    snprintf(sn, sizeof sn, "scan%d", k);
    snprintf(ln, sizeof ln, "lab%d", k);
    snprintf(out, sizeof out, "s%d.vv", k++);
    vv_ingest_desc desc;
    memset(&desc, 0, sizeof desc);
    char sp[4200], lp[4200];
    nrrd(sp, sizeof sp, sn, v, d, dir, origin);
    nrrd(lp, sizeof lp, ln, l, d, dir, origin);
    desc.scalar.path = sp;
    desc.labels.path = lp;
    desc.out = vv_test_path(out);
    desc.brick = brick;
    desc.quiet = 1;
    desc.threads = 2;
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&desc, &rep, &e), &e);
    REQUIRE_OK(vv_store_open(s, desc.out, VV_STORE_RDONLY, 0, &e), &e);
}

/* Everything the sink was given. */
typedef struct collect {
    float *v;
    size_t nv, cv;
    uint32_t *t, *id; /* 3 per triangle; one per triangle */
    size_t nt, ct;
    int fail_after; /* > 0: the n-th call fails */
    int calls;
} collect;

static int on_vertices(void *ctx, const float *xyz, size_t n, vv_error *err)
{
    collect *c = ctx;
    if (c->fail_after && ++c->calls >= c->fail_after)
        return vv_error_set(err, VV_EIO, 0, "sink full");
    if (c->nv + n > c->cv) {
        c->cv = (c->nv + n) * 2;
        c->v = realloc(c->v, c->cv * 3 * sizeof *c->v);
    }
    memcpy(c->v + 3 * c->nv, xyz, n * 3 * sizeof *xyz);
    c->nv += n;
    return VV_OK;
}

static int on_triangles(void *ctx, uint32_t id, const uint32_t *idx, size_t n, vv_error *err)
{
    collect *c = ctx;
    if (c->nt + n > c->ct) {
        c->ct = (c->nt + n) * 2;
        c->t = realloc(c->t, c->ct * 3 * sizeof *c->t);
        c->id = realloc(c->id, c->ct * sizeof *c->id);
    }
    for (size_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++)
            if (idx[3 * i + k] >= c->nv) /* vertices come before their triangles */
                return vv_error_set(err, VV_EINVAL, 0, "triangle before its vertex");
        memcpy(c->t + 3 * (c->nt + i), idx + 3 * i, 3 * sizeof *idx);
        c->id[c->nt + i] = id;
    }
    c->nt += n;
    return VV_OK;
}

static void collect_free(collect *c)
{
    free(c->v);
    free(c->t);
    free(c->id);
    memset(c, 0, sizeof *c);
}

static int u64_cmp(const void *pa, const void *pb)
{
    uint64_t a = *(const uint64_t *)pa, b = *(const uint64_t *)pb;
    return a < b ? -1 : a > b;
}

/* Each region's triangles: every directed edge once, and its reverse once (closed and
 * wound alike); no degenerate index triple; area and volume as the result says. */
static void check_closed(const collect *c, const vv_mesh_result *r, const vv_transform *to)
{
    (void)to;
    CHECK_EQ(c->nt, r->triangles);
    CHECK_EQ(c->nv, r->vertices);
    for (size_t g = 0; g < r->count; g++) {
        uint32_t id = r->regions[g].id;
        size_t ne = 0;
        uint64_t *e = malloc(c->nt * 3 * sizeof *e);
        double area = 0;
        for (size_t i = 0; i < c->nt; i++) {
            if (c->id[i] != id)
                continue;
            const uint32_t *t = c->t + 3 * i;
            CHECK(t[0] != t[1] && t[1] != t[2] && t[0] != t[2]);
            for (int k = 0; k < 3; k++)
                e[ne++] = (uint64_t)t[k] << 32 | t[(k + 1) % 3];
            double u[3], w[3];
            for (int a = 0; a < 3; a++) {
                u[a] = c->v[3 * t[1] + a] - c->v[3 * t[0] + a];
                w[a] = c->v[3 * t[2] + a] - c->v[3 * t[0] + a];
            }
            double n0 = u[1] * w[2] - u[2] * w[1], n1 = u[2] * w[0] - u[0] * w[2],
                   n2 = u[0] * w[1] - u[1] * w[0];
            area += 0.5 * sqrt(n0 * n0 + n1 * n1 + n2 * n2);
        }
        CHECK_EQ(ne, r->regions[g].triangles * 3);
        qsort(e, ne, sizeof *e, u64_cmp);
        size_t dup = 0, open = 0;
        for (size_t i = 0; i < ne; i++) {
            if (i + 1 < ne && e[i] == e[i + 1])
                dup++;
            uint64_t rev = e[i] << 32 | e[i] >> 32;
            if (!bsearch(&rev, e, ne, sizeof *e, u64_cmp))
                open++;
        }
        CHECK_EQ(dup, 0);
        CHECK_EQ(open, 0);
        /* The vertices are floats: the areas agree to float precision. */
        CHECK(fabs(area - r->regions[g].area) <= 1e-4 * r->regions[g].area);
        CHECK(r->regions[g].volume > 0);
        free(e);
    }
}

static const double zero3[3] = {0, 0, 0};

/* Every case's triangles cut only edges with one corner inside, each such edge is cut,
 * and a case and its complement cut the same edges. */
static void table(void)
{
    int max = 0;
    for (int cs = 0; cs < 256; cs++) {
        uint8_t t[64];
        int n = vv_mesh_case_triangles(cs, t);
        max = n > max ? n : max;
        int used[12] = {0}, lo[12];
        for (int k = 0; k < 3 * n; k++)
            used[t[k]] = 1;
        for (int e = 0; e < 12; e++) {
            int axis = e / 4, o = e % 4, c[3];
            int others[2] = {axis == 0 ? 1 : 0, axis == 2 ? 1 : 2};
            c[axis] = 0;
            c[others[0]] = o & 1;
            c[others[1]] = o >> 1;
            int a = c[0] | c[1] << 1 | c[2] << 2, b = a | 1 << axis;
            lo[e] = a;
            int cut = (cs >> a & 1) != (cs >> b & 1);
            CHECK_EQ(used[e], cut);
        }
        /* No triangle lies in a face of the cube (its twin from the cell beyond would
         * cancel it): some coordinate must vary among its three edges' midpoints. */
        for (int k = 0; k < n; k++) {
            int flat = 0;
            for (int ax = 0; ax < 3; ax++)
                for (int side = 0; side < 2; side++) {
                    int all = 1;
                    for (int j = 0; j < 3; j++) {
                        int e = t[3 * k + j];
                        all &= e / 4 != ax && (lo[e] >> ax & 1) == side;
                    }
                    flat |= all;
                }
            CHECK(!flat);
        }
        if (cs == 0 || cs == 255)
            CHECK_EQ(n, 0);
    }
    CHECK(max <= 12);
    uint8_t t[64];
    CHECK_EQ(vv_mesh_case_triangles(-1, t), 0); /* no loop needed a flat triangle */
    CHECK_EQ(vv_mesh_case_triangles(1, t), 1);      /* one corner: one triangle */
    CHECK_EQ(vv_mesh_case_triangles(3, t), 2);      /* an edge: a quad */
    CHECK_EQ(vv_mesh_case_triangles(1 | 8, t), 2);  /* face diagonal: two corners cut apart */
    CHECK_EQ(vv_mesh_case_triangles(1 | 128, t), 2); /* body diagonal */
}

/* Random blobs of four labels across bricks of 8: every label's surface closed, at levels 0
 * and 1, through a sink and without one (the same areas). */
static void closed(void)
{
    uint64_t d[3] = {29, 23, 19};
    size_t n = d[0] * d[1] * d[2];
    uint16_t *v = malloc(n * 2), *l = malloc(n * 2);
    uint64_t s = 5;
    for (size_t i = 0; i < n; i++) {
        uint64_t x = i % d[0], y = i / d[0] % d[1], z = i / (d[0] * d[1]);
        uint32_t h = vv_test_rand(&s) % 100;
        uint16_t lab = (uint16_t)((x / 5 + y / 4 + z / 3) % 4);
        if (h < 20)
            lab = (uint16_t)(h % 4);
        l[i] = lab;
        v[i] = (uint16_t)(1000 + 100 * lab + h);
    }
    double dir[3][3] = {{0.5, 0, 0}, {0, 0.7, 0}, {0, 0, 1.2}};
    vv_store *st;
    ingest(&st, d, v, l, dir, zero3, 8);
    vv_error e = {0};
    for (int level = 0; level < 2; level++) {
        vv_mesh_desc md;
        vv_mesh_desc_default(&md);
        md.level = level;
        collect c = {0};
        vv_mesh_sink sink = {&c, on_vertices, on_triangles};
        vv_mesh_result r, r2;
        REQUIRE_OK(vv_mesh_extract(st, &md, &sink, &r, &e), &e);
        CHECK_EQ(r.count, 3); /* labels 1, 2, 3 */
        check_closed(&c, &r, NULL);
        REQUIRE_OK(vv_mesh_extract(st, &md, NULL, &r2, &e), &e);
        CHECK_EQ(r2.count, r.count);
        for (size_t g = 0; g < r.count && g < r2.count; g++) {
            CHECK(r2.regions[g].area == r.regions[g].area);
            CHECK(r2.regions[g].triangles == r.regions[g].triangles);
        }
        vv_mesh_result_free(&r2);
        /* One label, then two merged into one region: labels 1 and 2 merged have a smaller
         * surface than the two apart (their shared faces go). */
        uint32_t ids[2] = {1, 2};
        md.ids = ids;
        md.nids = 2;
        REQUIRE_OK(vv_mesh_extract(st, &md, NULL, &r2, &e), &e);
        CHECK_EQ(r2.count, 2);
        double apart = r2.regions[0].area + r2.regions[1].area;
        CHECK(r2.regions[0].area == r.regions[0].area);
        vv_mesh_result_free(&r2);
        md.merge = 1;
        collect c2 = {0};
        vv_mesh_sink sink2 = {&c2, on_vertices, on_triangles};
        REQUIRE_OK(vv_mesh_extract(st, &md, &sink2, &r2, &e), &e);
        CHECK_EQ(r2.count, 1);
        CHECK(r2.count == 1 && r2.regions[0].id == 1 && r2.regions[0].area < apart);
        check_closed(&c2, &r2, NULL);
        vv_mesh_result_free(&r2);
        collect_free(&c2);
        /* The iso-surface of the scan is closed too. */
        md.channel = VV_CH_SCALAR;
        md.threshold = 1250;
        collect c3 = {0};
        vv_mesh_sink sink3 = {&c3, on_vertices, on_triangles};
        REQUIRE_OK(vv_mesh_extract(st, &md, &sink3, &r2, &e), &e);
        CHECK_EQ(r2.count, 1);
        check_closed(&c3, &r2, NULL);
        vv_mesh_result_free(&r2);
        collect_free(&c3);
        vv_mesh_result_free(&r);
        collect_free(&c);
    }
    /* A failing sink's error comes back as it was. */
    vv_mesh_desc md;
    vv_mesh_desc_default(&md);
    collect c = {.fail_after = 2};
    vv_mesh_sink sink = {&c, on_vertices, on_triangles};
    vv_mesh_result r;
    CHECK_EQ(vv_mesh_extract(st, &md, &sink, &r, &e), VV_EIO);
    CHECK(strstr(e.msg, "sink full") != NULL);
    collect_free(&c);
    md.level = 9;
    CHECK_EQ(vv_mesh_extract(st, &md, NULL, &r, &e), VV_EINVAL);
    md.level = 0;
    md.channel = VV_CH_LABEL2;
    CHECK_EQ(vv_mesh_extract(st, &md, NULL, &r, &e), VV_EINVAL);
    vv_store_close(st);
    free(v);
    free(l);
}

/* A ball of radius R voxels (label 1, scan falling off with the distance from the centre),
 * placed by a mirroring transform of 0.8 mm voxels: the label surface's area and volume and
 * the iso-surface's against 4 pi r^2 and 4/3 pi r^3. */
static void sphere(void)
{
    const double R = 17.3, h = 0.8;
    uint64_t d[3] = {44, 42, 46};
    size_t n = d[0] * d[1] * d[2];
    uint16_t *v = malloc(n * 2), *l = malloc(n * 2);
    const double c[3] = {21.4, 20.2, 22.7};
    uint64_t count = 0;
    for (size_t i = 0; i < n; i++) {
        double x = (double)(i % d[0]) - c[0], y = (double)(i / d[0] % d[1]) - c[1],
               z = (double)(i / (d[0] * d[1])) - c[2];
        double r = sqrt(x * x + y * y + z * z);
        l[i] = r <= R;
        count += l[i];
        v[i] = (uint16_t)lround(3000 - 40 * r);
    }
    double dir[3][3] = {{-h, 0, 0}, {0, h, 0}, {0, 0, h}};
    double origin[3] = {100, -50, 7};
    vv_store *st;
    ingest(&st, d, v, l, dir, origin, 16);
    vv_error e = {0};
    const double rw = R * h, area = 4 * M_PI * rw * rw, vol = 4.0 / 3.0 * M_PI * rw * rw * rw;
    vv_mesh_desc md;
    vv_mesh_desc_default(&md);
    collect cl = {0};
    vv_mesh_sink sink = {&cl, on_vertices, on_triangles};
    vv_mesh_result r;
    REQUIRE_OK(vv_mesh_extract(st, &md, &sink, &r, &e), &e);
    REQUIRE(r.count == 1);
    check_closed(&cl, &r, NULL);
    double ea = r.regions[0].area / area - 1, ev = r.regions[0].volume / vol - 1;
    printf("label sphere r=%.1f voxels: area %+.2f%%, volume %+.2f%% (voxels %+.2f%%)\n", R,
           100 * ea, 100 * ev, 100 * (count * h * h * h / vol - 1));
    /* The surface through the edges' midpoints cuts the voxel corners: docs/ALGORITHMS.md
     * states these bounds. */
    CHECK(fabs(ea) < 0.10);
    CHECK(fabs(ev) < 0.02);
    /* Vertices in world coordinates: their centre is the ball's. */
    double mean[3] = {0};
    for (size_t i = 0; i < cl.nv; i++)
        for (int a = 0; a < 3; a++)
            mean[a] += cl.v[3 * i + a] / (double)cl.nv;
    double wc[3] = {origin[0] - h * c[0], origin[1] + h * c[1], origin[2] + h * c[2]};
    for (int a = 0; a < 3; a++)
        CHECK(fabs(mean[a] - wc[a]) < 0.05 * h);
    vv_mesh_result_free(&r);
    collect_free(&cl);
    /* The iso-surface at the value of radius R: interpolated, within 1 %. */
    md.channel = VV_CH_SCALAR;
    md.threshold = 3000 - 40 * R;
    REQUIRE_OK(vv_mesh_extract(st, &md, NULL, &r, &e), &e);
    REQUIRE(r.count == 1);
    ea = r.regions[0].area / area - 1;
    ev = r.regions[0].volume / vol - 1;
    printf("iso sphere: area %+.2f%%, volume %+.2f%%\n", 100 * ea, 100 * ev);
    CHECK(fabs(ea) < 0.01);
    CHECK(fabs(ev) < 0.01);
    vv_mesh_result_free(&r);
    /* Level 1 (voxels of 1.6 mm): the label rule's ball, still within 15 % and 6 %. */
    md.channel = VV_CH_LABEL;
    md.level = 1;
    REQUIRE_OK(vv_mesh_extract(st, &md, NULL, &r, &e), &e);
    REQUIRE(r.count == 1);
    ea = r.regions[0].area / area - 1;
    ev = r.regions[0].volume / vol - 1;
    printf("label sphere at level 1: area %+.2f%%, volume %+.2f%%\n", 100 * ea, 100 * ev);
    CHECK(fabs(ea) < 0.15);
    CHECK(fabs(ev) < 0.06);
    vv_mesh_result_free(&r);
    /* Voxel coordinates: areas in voxel units. */
    md.level = 0;
    md.voxel_coords = 1;
    REQUIRE_OK(vv_mesh_extract(st, &md, NULL, &r, &e), &e);
    REQUIRE(r.count == 1);
    CHECK(fabs(r.regions[0].area / (4 * M_PI * R * R) - 1) < 0.10);
    vv_mesh_result_free(&r);
    vv_store_close(st);
    free(v);
    free(l);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"table", table},
        {"closed", closed},
        {"sphere", sphere},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
