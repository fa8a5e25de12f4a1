/* analysis/: per-label statistics, Dice/Jaccard and label histograms from the streamed
 * out-of-core walk against brute-force computations over the whole volume in memory. */
#include "../vv_test.h"

#include <math.h>
#include <nifti2_io.h>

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

typedef struct brute {
    uint64_t count, count_b, both;
    uint32_t lo[3], hi[3];
    double c[3], sum, sumsq, vmin, vmax;
    uint64_t *hist;
} brute;

/* Brute-force statistics of channel a (compared with b, may be NULL) with intensity v. */
static brute *brute_force(const uint64_t d[3], const uint16_t *a, const uint16_t *b,
                          const uint16_t *v)
{
    brute *r = calloc(65536, sizeof *r);
    for (size_t i = 0; i < 65536; i++) {
        r[i].lo[0] = r[i].lo[1] = r[i].lo[2] = UINT32_MAX;
        r[i].vmin = 1e30;
        r[i].vmax = -1e30;
    }
    size_t n = d[0] * d[1] * d[2];
    for (size_t i = 0; i < n; i++) {
        uint32_t p[3] = {(uint32_t)(i % d[0]), (uint32_t)(i / d[0] % d[1]),
                         (uint32_t)(i / (d[0] * d[1]))};
        brute *e = &r[a[i]];
        e->count++;
        for (int k = 0; k < 3; k++) {
            e->lo[k] = p[k] < e->lo[k] ? p[k] : e->lo[k];
            e->hi[k] = p[k] > e->hi[k] ? p[k] : e->hi[k];
            e->c[k] += p[k];
        }
        e->sum += v[i];
        e->sumsq += (double)v[i] * v[i];
        e->vmin = fmin(e->vmin, v[i]);
        e->vmax = fmax(e->vmax, v[i]);
        if (b) {
            r[b[i]].count_b++;
            r[a[i]].both += a[i] == b[i];
        }
    }
    return r;
}

static int close_to(double a, double b)
{
    return fabs(a - b) <= 1e-9 * fmax(1.0, fabs(b));
}

/* 32-bit ids of the wide case: every 16-bit id but 0 moved past 2^31, apart. */
static uint32_t wide_id(uint32_t v)
{
    return v ? 0x80000000u + v * 30000u : 0;
}

static void check_stats_ids(const vv_stats_result *r, const brute *bf, const uint64_t d[3],
                            const double sp[3], int compared, int wide)
{
    size_t want = 0;
    for (uint32_t i = 1; i < 65536; i++)
        want += bf[i].count > 0 || (compared && bf[i].count_b > 0);
    CHECK_EQ(r->count, want);
    uint64_t ta = 0, tb = 0, agree = 0;
    for (size_t k = 0; k < r->count; k++) {
        const vv_label_stats *l = &r->labels[k];
        uint32_t id16 = wide ? (l->id - 0x80000000u) / 30000u : l->id;
        REQUIRE(id16 < 65536 && (!wide || wide_id(id16) == l->id));
        const brute *e = &bf[id16];
        CHECK(l->id != 0);
        CHECK(k == 0 || r->labels[k - 1].id < l->id);
        CHECK_EQ(l->count, e->count);
        CHECK(close_to(l->volume, (double)e->count * sp[0] * sp[1] * sp[2]));
        if (e->count > 0) {
            double cn = (double)e->count;
            for (int a = 0; a < 3; a++) {
                CHECK_EQ(l->bbox_lo[a], e->lo[a]);
                CHECK_EQ(l->bbox_hi[a], e->hi[a]);
                /* Placed by voxel sizes: voxel i's centre at i * spacing. */
                CHECK(close_to(l->centroid_voxel[a], e->c[a] / cn));
                CHECK(close_to(l->centroid[a], e->c[a] / cn * sp[a]));
                CHECK(close_to(l->world_lo[a], (e->lo[a] - 0.5) * sp[a]));
                CHECK(close_to(l->world_hi[a], (e->hi[a] + 0.5) * sp[a]));
            }
            double mean = e->sum / cn;
            double sd = sqrt(fmax(e->sumsq / cn - mean * mean, 0));
            CHECK(close_to(l->mean, mean));
            CHECK(fabs(l->std - sd) <= 1e-7 * fmax(1.0, sd));
            CHECK(l->min == e->vmin && l->max == e->vmax);
        }
        if (compared) {
            CHECK_EQ(l->count_b, e->count_b);
            CHECK_EQ(l->both, e->both);
            double dice = 2.0 * (double)e->both / (double)(e->count + e->count_b);
            double jac = (double)e->both / (double)(e->count + e->count_b - e->both);
            CHECK(fabs(l->dice - dice) < 1e-9 && fabs(l->jaccard - jac) < 1e-9);
        }
        ta += e->count;
        tb += e->count_b;
        agree += e->both;
    }
    CHECK_EQ(r->total_a, ta);
    if (compared) {
        CHECK_EQ(r->total_b, tb);
        CHECK_EQ(r->agree, agree);
        CHECK(fabs(r->dice - 2.0 * (double)agree / (double)(ta + tb)) < 1e-9);
        CHECK(fabs(r->jaccard - (double)agree / (double)(ta + tb - agree)) < 1e-9);
    }
    (void)d;
}

static void check_stats(const vv_stats_result *r, const brute *bf, const uint64_t d[3],
                        const double sp[3], int compared)
{
    check_stats_ids(r, bf, d, sp, compared, 0);
}

/* 45x38x37 in bricks of 8, spacing 0.5 x 0.7 x 1.2: z < 9 is background (absent label
 * bricks, aprons included), 9 <= z < 25 one label (uniform bricks; the scalar is constant
 * for y < 17 so that some bricks are uniform in every channel), the rest blobs of ids up to 65535 over noise.
 * The second segmentation moves some voxels to other ids. */
static void make_case(uint64_t d[3], uint16_t **v, uint16_t **la, uint16_t **lb,
                      vv_ingest_desc *desc)
{
    d[0] = 45;
    d[1] = 38;
    d[2] = 37;
    size_t n = d[0] * d[1] * d[2];
    *v = malloc(n * 2);
    *la = malloc(n * 2);
    *lb = malloc(n * 2);
    static const uint16_t ids[] = {1, 2, 3, 5, 300, 65535};
    uint64_t s = 17;
    for (size_t i = 0; i < n; i++) {
        uint64_t x = i % d[0], y = i / d[0] % d[1], z = i / (d[0] * d[1]);
        uint16_t l;
        if (z < 9)
            l = 0;
        else if (z < 25)
            l = 7;
        else
            l = ids[(x / 7 + y / 5 * 3 + z / 4) % 6];
        if (z >= 25 && (x + 2 * y + 3 * z) % 11 == 0)
            l = 0;
        (*la)[i] = l;
        (*v)[i] = z >= 9 && z < 25 && y < 17 ? 1234 : (uint16_t)(1000 + vv_test_rand(&s) % 3000);
        uint16_t m = l;
        uint32_t h = vv_test_rand(&s) % 100;
        if (h < 6)
            m = ids[h];
        else if (h < 9)
            m = 0;
        (*lb)[i] = m;
    }
    static char in[3][4200];
    snprintf(in[0], sizeof in[0], "%s", vv_test_path("scan.raw"));
    snprintf(in[1], sizeof in[1], "%s", vv_test_path("a.raw"));
    snprintf(in[2], sizeof in[2], "%s", vv_test_path("b.raw"));
    write_file(in[0], *v, n * 2);
    write_file(in[1], *la, n * 2);
    write_file(in[2], *lb, n * 2);
    memset(desc, 0, sizeof *desc);
    vv_reader_desc *rd[3] = {&desc->scalar, &desc->labels, &desc->labels2};
    for (int k = 0; k < 3; k++) {
        rd[k]->path = in[k];
        rd[k]->raw = 1;
        memcpy(rd[k]->dims, d, 3 * sizeof d[0]);
        rd[k]->type = VV_TYPE_U16;
    }
    desc->scalar.spacing[0] = 0.5;
    desc->scalar.spacing[1] = 0.7;
    desc->scalar.spacing[2] = 1.2;
    desc->out = vv_test_path("seg.vv");
    desc->brick = 8;
    desc->quiet = 1;
    desc->threads = 2;
}

/* Bins of a histogram inside label id that differ from brute force over n voxels. */
static size_t hist_errors(const vv_stats_result *r, const uint16_t *v, const uint16_t *la,
                          size_t n, uint16_t id)
{
    size_t bad = 0;
    uint64_t *want = calloc(65536, sizeof *want);
    if (want == NULL)
        return 65536;
    for (size_t i = 0; i < n; i++)
        want[v[i]] += la[i] == id;
    for (size_t i = 0; i < 65536; i++)
        bad += want[i] != r->hist[i];
    free(want);
    return bad;
}

static void brute_compare(void)
{
    uint64_t d[3];
    uint16_t *v, *la, *lb;
    vv_ingest_desc desc;
    make_case(d, &v, &la, &lb, &desc);
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&desc, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, desc.out, VV_STORE_RDONLY, 0, &e), &e);
    const double *sp = vv_store_meta_get(s)->spacing;
    CHECK(sp[0] == 0.5 && sp[2] == 1.2);
    brute *ab = brute_force(d, la, lb, v), *ba = brute_force(d, lb, la, v);
    for (int threads = 1; threads <= 3; threads += 2) {
        vv_stats_desc sd;
        vv_stats_desc_default(&sd);
        sd.threads = threads;
        vv_stats_result r;
        /* Alone, then against the other channel, then the other way round. */
        REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
        check_stats(&r, ab, d, sp, 0);
        CHECK(r.bricks_uniform > 0); /* the z 16..23 bricks are used from headers */
        CHECK(r.bricks <= (uint64_t)6 * 5 * 4); /* the background slab is never visited */
        vv_stats_result_free(&r);
        sd.compare = VV_CH_LABEL2;
        REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
        check_stats(&r, ab, d, sp, 1);
        vv_stats_result_free(&r);
        sd.channel = VV_CH_LABEL2;
        sd.compare = VV_CH_LABEL;
        REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
        check_stats(&r, ba, d, sp, 1);
        vv_stats_result_free(&r);
    }
    /* The 65535 id is measured like any other. */
    CHECK(ab[65535].count > 0);
    /* Histograms inside a label. */
    static const int hl[] = {7, 65535, 300};
    for (int k = 0; k < 3; k++) {
        vv_stats_desc sd;
        vv_stats_desc_default(&sd);
        sd.intensity = 0;
        sd.hist_label = hl[k];
        vv_stats_result r;
        REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
        REQUIRE(r.hist != NULL && r.hist_bins == 65536);
        CHECK_EQ(hist_errors(&r, v, la, d[0] * d[1] * d[2], (uint16_t)hl[k]), 0);
        vv_stats_result_free(&r);
    }
    vv_store_close(s);
    free(ab);
    free(ba);
    free(v);
    free(la);
    free(lb);
}

/* The same case with 32-bit ids past 2^31 (sparse accumulators), against brute force. */
static void brute_wide(void)
{
    uint64_t d[3];
    uint16_t *v, *la, *lb;
    vv_ingest_desc desc;
    make_case(d, &v, &la, &lb, &desc);
    size_t n = d[0] * d[1] * d[2];
    uint32_t *wa = malloc(n * 4), *wb = malloc(n * 4);
    REQUIRE(wa && wb);
    for (size_t i = 0; i < n; i++) {
        wa[i] = wide_id(la[i]);
        wb[i] = wide_id(lb[i]);
    }
    write_file(desc.labels.path, wa, n * 4);
    write_file(desc.labels2.path, wb, n * 4);
    desc.labels.type = desc.labels2.type = VV_TYPE_U32;
    desc.out = vv_test_path("wide.vv");
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&desc, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, desc.out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    CHECK(m->ch[VV_CH_LABEL].type == VV_TYPE_U32 && m->ch[VV_CH_LABEL].vmax == wide_id(65535));
    /* Stored exactly. */
    uint32_t *back = malloc(n * 4);
    uint64_t lo[3] = {0, 0, 0};
    REQUIRE_OK(vv_store_region_read(s, VV_CH_LABEL, 0, lo, m->dims, back, &e), &e);
    CHECK(memcmp(back, wa, n * 4) == 0);
    free(back);
    brute *ab = brute_force(d, la, lb, v);
    for (int threads = 1; threads <= 3; threads += 2) {
        vv_stats_desc sd;
        vv_stats_desc_default(&sd);
        sd.threads = threads;
        sd.compare = VV_CH_LABEL2;
        vv_stats_result r;
        REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
        check_stats_ids(&r, ab, d, m->spacing, 1, 1);
        vv_stats_result_free(&r);
    }
    /* A histogram inside a 32-bit id. */
    vv_stats_desc sd;
    vv_stats_desc_default(&sd);
    sd.intensity = 0;
    sd.hist_label = wide_id(300);
    vv_stats_result r;
    REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
    REQUIRE(r.hist != NULL);
    CHECK_EQ(hist_errors(&r, v, la, n, 300), 0);
    vv_stats_result_free(&r);
    vv_store_close(s);
    free(ab);
    free(wa);
    free(wb);
    free(v);
    free(la);
    free(lb);
}

static void refusals(void)
{
    uint64_t d[3];
    uint16_t *v, *la, *lb;
    vv_ingest_desc desc;
    make_case(d, &v, &la, &lb, &desc);
    desc.labels2.path = NULL;
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&desc, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, desc.out, VV_STORE_RDONLY, 0, &e), &e);
    vv_stats_desc sd;
    vv_stats_desc_default(&sd);
    vv_stats_result r;
    sd.compare = VV_CH_LABEL2;
    CHECK_EQ(vv_stats_compute(s, &sd, &r, &e), VV_EINVAL);
    CHECK(strstr(e.msg, "no label2 channel") != NULL);
    vv_error_clear(&e);
    sd.compare = VV_CH_LABEL;
    CHECK_EQ(vv_stats_compute(s, &sd, &r, &e), VV_EINVAL);
    vv_error_clear(&e);
    sd.compare = -1;
    sd.channel = VV_CH_SCALAR;
    CHECK_EQ(vv_stats_compute(s, &sd, &r, &e), VV_EINVAL);
    CHECK(strstr(e.msg, "not a label channel") != NULL);
    vv_error_clear(&e);
    sd.channel = VV_CH_LABEL;
    sd.hist_label = 4294967296LL;
    CHECK_EQ(vv_stats_compute(s, &sd, &r, &e), VV_ERANGE);
    vv_error_clear(&e);
    sd.hist_label = 0;
    CHECK_EQ(vv_stats_compute(s, &sd, &r, &e), VV_EINVAL);
    vv_store_close(s);
    free(v);
    free(la);
    free(lb);
}

/* ch2 with the AAL atlas from Debian's mricron-data: every label's volume in mm^3 and its
 * mean intensity match a brute-force pass over the decoded NIfTI files. */
static void real_aal(void)
{
    const char *ch2 = "/usr/share/mricron/templates/ch2.nii.gz";
    const char *aal = "/usr/share/mricron/templates/aal.nii.gz";
    struct stat st;
    if (stat(ch2, &st) != 0 || stat(aal, &st) != 0) {
        fprintf(stderr, "%s is missing: install Debian's mricron-data\n", aal);
        CHECK(0);
        return;
    }
    nifti_set_debug_level(0);
    nifti_image *a = nifti_image_read(aal, 1), *c = nifti_image_read(ch2, 1);
    REQUIRE(a && c && a->datatype == DT_UINT8 && c->datatype == DT_UINT8);
    REQUIRE(a->nvox == c->nvox);
    vv_ingest_desc desc = {0};
    desc.scalar.path = ch2;
    desc.labels.path = aal;
    desc.out = vv_test_path("aal.vv");
    desc.quiet = 1;
    desc.threads = 2;
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&desc, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, desc.out, VV_STORE_RDONLY, 0, &e), &e);
    vv_stats_desc sd;
    vv_stats_desc_default(&sd);
    vv_stats_result r;
    REQUIRE_OK(vv_stats_compute(s, &sd, &r, &e), &e);
    uint64_t count[256] = {0};
    double sum[256] = {0};
    const uint8_t *av = a->data, *cv = c->data;
    for (size_t i = 0; i < (size_t)a->nvox; i++) {
        count[av[i]]++;
        sum[av[i]] += cv[i];
    }
    double vox = fabs(a->dx * a->dy * a->dz);
    size_t present = 0;
    for (int i = 1; i < 256; i++)
        present += count[i] > 0;
    CHECK_EQ(r.count, present);
    CHECK(present == 116);
    for (size_t k = 0; k < r.count; k++) {
        const vv_label_stats *l = &r.labels[k];
        CHECK(l->id < 256);
        if (l->id >= 256)
            continue;
        CHECK_EQ(l->count, count[l->id]);
        CHECK(fabs(l->volume - (double)count[l->id] * vox) < 1e-6);
        CHECK(close_to(l->mean, sum[l->id] / (double)count[l->id]));
    }
    vv_stats_result_free(&r);
    vv_store_close(s);
    nifti_image_free(a);
    nifti_image_free(c);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"brute_compare", brute_compare},
        {"brute_wide", brute_wide},
        {"refusals", refusals},
        {"real_aal", real_aal},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
