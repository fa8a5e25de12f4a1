/* render/: label tables and their overrides, slices (physical aspect, exact nearest labels,
 * outlines on real data) and the label rendering modes of the GPU ray caster against the
 * CPU reference. */
#include "../vv_test.h"

#include <math.h>
#include <nifti1_io.h>

#include "vv_analysis.h"
#include "vv_preprocess.h"
#include "vv_render.h"

static void write_file(const char *path, const void *a, size_t n)
{
    FILE *f = fopen(path, "wb");
    REQUIRE(f != NULL);
    REQUIRE(fwrite(a, 1, n, f) == n);
    fclose(f);
}

/* Ingests a raw u16 scan with u16 labels (and labels2 when lb is given). */
static int ingest_raw(const char *name, const uint64_t d[3], const double sp[3],
                      const uint16_t *v, const uint16_t *la, const uint16_t *lb, uint32_t brick,
                      char *out, size_t cap, vv_error *e)
{
    size_t n = d[0] * d[1] * d[2];
    static char in[3][4300];
    const uint16_t *src[3] = {v, la, lb};
    vv_ingest_desc desc = {0};
    vv_reader_desc *rd[3] = {&desc.scalar, &desc.labels, &desc.labels2};
    for (int k = 0; k < 3; k++) {
        if (src[k] == NULL)
            continue;
        char f[256];
        snprintf(f, sizeof f, "%s-%d.raw", name, k);
        snprintf(in[k], sizeof in[k], "%s", vv_test_path(f));
        write_file(in[k], src[k], n * 2);
        rd[k]->path = in[k];
        rd[k]->raw = 1;
        memcpy(rd[k]->dims, d, 3 * sizeof d[0]);
        rd[k]->type = VV_TYPE_U16;
        if (sp)
            memcpy(rd[k]->spacing, sp, 3 * sizeof sp[0]);
    }
    char o[256];
    snprintf(o, sizeof o, "%s.vv", name);
    snprintf(out, cap, "%s", vv_test_path(o));
    desc.out = out;
    desc.brick = brick;
    desc.quiet = 1;
    desc.threads = 2;
    vv_ingest_report rep;
    return vv_ingest_run(&desc, &rep, e);
}

/* ---- label tables ----------------------------------------------------------------------- */

static void lut_spec(void)
{
    vv_store_meta m = {0};
    vv_label names[3] = {{.id = 37, .name = "Hippocampus_L"},
                         {.id = 38, .name = "Hippocampus_R", .rgb = {10, 20, 30}, .has_rgb = 1},
                         {.id = 70, .name = "Amygdala_L"}};
    m.labels = names;
    m.label_count = 3;
    vv_label_lut *l;
    vv_error e = {0};
    REQUIRE_OK(vv_label_lut_create(&l, &m, NULL, &e), &e);
    const float *t = vv_label_lut_table(l);
    CHECK(t[3] == 0 && t[4 * 1 + 3] == 1 && t[4 * 65535 + 3] == 1);
    CHECK(fabsf(t[4 * 38] - 10 / 255.0f) < 1e-6f && fabsf(t[4 * 38 + 2] - 30 / 255.0f) < 1e-6f);
    /* Neighbouring ids get visibly different colours. */
    int close = 0;
    for (uint32_t id = 1; id < 1000; id++) {
        float a[3], b[3];
        vv_label_palette(id, a);
        vv_label_palette(id + 1, b);
        double d2 = 0;
        for (int k = 0; k < 3; k++)
            d2 += (a[k] - b[k]) * (a[k] - b[k]);
        close += d2 < 0.05;
    }
    CHECK_EQ(close, 0);
    REQUIRE_OK(vv_label_lut_apply(l, "*:off,hippocampus*:on,38:color=ff8000:opacity=0.5", &e),
               &e);
    CHECK(t[4 * 37 + 3] == 1 && t[4 * 38 + 3] == 0.5f && t[4 * 70 + 3] == 0 && t[4 * 5 + 3] == 0);
    CHECK(t[4 * 38] == 1.0f && fabsf(t[4 * 38 + 1] - 128 / 255.0f) < 1e-6f);
    CHECK(vv_label_lut_any_visible(l, 30, 40) && !vv_label_lut_any_visible(l, 39, 65535));
    REQUIRE_OK(vv_label_lut_apply(l, "100-200:on", &e), &e);
    CHECK(vv_label_lut_any_visible(l, 150, 150) && !vv_label_lut_any_visible(l, 201, 65535));
    CHECK(strcmp(vv_label_lut_name(l, 70), "Amygdala_L") == 0);
    /* Refusals, each with one clear message. */
    CHECK_EQ(vv_label_lut_apply(l, "thalamus:on", &e), VV_ENOTFOUND);
    CHECK(strstr(e.msg, "no label named 'thalamus'") != NULL);
    vv_error_clear(&e);
    CHECK_EQ(vv_label_lut_apply(l, "70000:off", &e), VV_ERANGE);
    vv_error_clear(&e);
    CHECK_EQ(vv_label_lut_apply(l, "20-10:off", &e), VV_ERANGE);
    vv_error_clear(&e);
    CHECK_EQ(vv_label_lut_apply(l, "5", &e), VV_EINVAL);
    vv_error_clear(&e);
    CHECK_EQ(vv_label_lut_apply(l, "5:blue", &e), VV_EINVAL);
    vv_error_clear(&e);
    CHECK_EQ(vv_label_lut_apply(l, "5:color=12345", &e), VV_EINVAL);
    vv_label_lut_destroy(l);
}

/* ---- slices ----------------------------------------------------------------------------- */

static void slice_aniso(void)
{
    /* 20 x 16 x 10 voxels of 1 x 1 x 3 mm: a y slice is 20 x 30 pixels of 1 mm, and every
     * pixel shows the label of its nearest voxel. */
    const uint64_t d[3] = {20, 16, 10};
    const double sp[3] = {1, 1, 3};
    size_t n = 20 * 16 * 10;
    uint16_t *v = malloc(n * 2), *la = malloc(n * 2);
    for (size_t i = 0; i < n; i++) {
        uint64_t x = i % 20, y = i / 20 % 16, z = i / 320;
        v[i] = (uint16_t)(100 * z + x);
        la[i] = (uint16_t)(x < 5 ? 0 : x < 12 ? 3 + (z + y) % 3 : 65535);
    }
    char out[4300];
    vv_error e = {0};
    REQUIRE_OK(ingest_raw("an", d, sp, v, la, NULL, 8, out, sizeof out, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, out, VV_STORE_RDONLY, 0, &e), &e);
    vv_tf *tf;
    vv_label_lut *lut;
    REQUIRE_OK(vv_tf_window(&tf, 1000, 500, vv_store_meta_get(s), &e), &e);
    REQUIRE_OK(vv_label_lut_create(&lut, vv_store_meta_get(s), NULL, &e), &e);
    vv_slice_desc sd = {.axis = 1, .index = 9, .tf = tf, .label_channel = VV_CH_LABEL,
                        .lut = lut, .overlay = VV_OVERLAY_FILL, .opacity = 1};
    vv_image img;
    uint16_t *ids;
    vv_slice_stats st;
    REQUIRE_OK(vv_slice_render(s, &sd, &img, &ids, &st, &e), &e);
    CHECK_EQ(img.width, 20);
    CHECK_EQ(img.height, 30);
    CHECK(st.pixel == 1.0);
    /* y = 9 lies in the second brick row: 3 x 2 x 2 bricks of 8, half of them. */
    CHECK_EQ(st.bricks_read, 6);
    size_t bad = 0, badrgb = 0;
    const float *t = vv_label_lut_table(lut);
    for (int r = 0; r < 30; r++)
        for (int c = 0; c < 20; c++) {
            uint64_t z = (uint64_t)(29 - r) / 3; /* row 0 at the top: z up */
            uint16_t want = la[(z * 16 + 9) * 20 + c];
            size_t i = (size_t)r * 20 + c;
            bad += ids[i] != want;
            /* Opaque fill: the label colour exactly where a label is visible. */
            const float *p = img.rgba + 4 * i;
            if (want != 0)
                badrgb += fabsf(p[0] - t[4 * want]) > 1e-6f || fabsf(p[2] - t[4 * want + 2]) > 1e-6f;
        }
    CHECK_EQ(bad, 0);
    CHECK_EQ(badrgb, 0);
    vv_image_free(&img);
    free(ids);
    /* A coarser level halves the pixel count per axis; an oblique plane reads only the
     * bricks it crosses; indices outside the grid are refused. */
    sd.level = 1;
    REQUIRE_OK(vv_slice_render(s, &sd, &img, NULL, &st, &e), &e);
    CHECK_EQ(img.width, 10);
    vv_image_free(&img);
    sd.level = 0;
    sd.axis = -1;
    double pt[3] = {10, 8, 15}, nrm[3] = {0, 0, 1};
    memcpy(sd.point, pt, sizeof pt);
    memcpy(sd.normal, nrm, sizeof nrm);
    REQUIRE_OK(vv_slice_render(s, &sd, &img, &ids, &st, &e), &e);
    CHECK_EQ(st.bricks_read, 6);
    CHECK(img.width == 20 && img.height == 16);
    vv_image_free(&img);
    free(ids);
    sd.axis = 2;
    sd.index = 10;
    CHECK_EQ(vv_slice_render(s, &sd, &img, NULL, &st, &e), VV_ERANGE);
    vv_label_lut_destroy(lut);
    vv_tf_destroy(tf);
    vv_store_close(s);
    free(v);
    free(la);
}

static nifti_image *read_nifti(const char *path)
{
    nifti_set_debug_level(0);
    nifti_image *im = nifti_image_read(path, 1);
    if (im == NULL)
        fprintf(stderr, "%s is missing: install Debian's mricron-data\n", path);
    return im;
}

/* ch2 + AAL: a z slice through the left hippocampus's centroid (from `stats`) shows its
 * outline exactly on the boundary pixels of the atlas labels there, and nowhere else. */
static void slice_hippocampus(void)
{
    const char *tpl = "/usr/share/mricron/templates";
    char ch2[256], aal[256], names[256];
    snprintf(ch2, sizeof ch2, "%s/ch2.nii.gz", tpl);
    snprintf(aal, sizeof aal, "%s/aal.nii.gz", tpl);
    snprintf(names, sizeof names, "%s/aal.nii.txt", tpl);
    nifti_image *atlas = read_nifti(aal);
    REQUIRE(atlas != NULL && atlas->datatype == DT_UINT8);
    vv_ingest_desc desc = {0};
    desc.scalar.path = ch2;
    desc.labels.path = aal;
    desc.label_names = names;
    desc.out = vv_test_path("aal.vv");
    desc.quiet = 1;
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&desc, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, desc.out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    vv_stats_desc sdsc;
    vv_stats_desc_default(&sdsc);
    sdsc.intensity = 0;
    vv_stats_result sr;
    REQUIRE_OK(vv_stats_compute(s, &sdsc, &sr, &e), &e);
    const vv_label_stats *hip = NULL;
    for (size_t i = 0; i < sr.count; i++)
        if (strcmp(vv_store_label_find(m, sr.labels[i].id)->name, "Hippocampus_L") == 0)
            hip = &sr.labels[i];
    REQUIRE(hip != NULL);
    uint32_t hid = hip->id;
    uint64_t z = (uint64_t)(hip->centroid[2] / m->spacing[2]);
    vv_tf *tf;
    vv_label_lut *lut;
    REQUIRE_OK(vv_tf_default(&tf, m, NULL, &e), &e);
    REQUIRE_OK(vv_label_lut_create(&lut, m, NULL, &e), &e);
    REQUIRE_OK(vv_label_lut_apply(lut, "*:off,hippocampus_l:on:color=ff00ff", &e), &e);
    vv_slice_desc sd = {.axis = 2, .index = z, .tf = tf, .label_channel = VV_CH_LABEL,
                        .lut = lut, .overlay = VV_OVERLAY_OUTLINE};
    vv_image img;
    uint16_t *ids;
    vv_slice_stats st;
    REQUIRE_OK(vv_slice_render(s, &sd, &img, &ids, &st, &e), &e);
    REQUIRE(img.width == atlas->nx && img.height == atlas->ny);
    vv_image_write_png(&img, (double[3]){0, 0, 0}, vv_test_path("hippocampus.png"), NULL);
    const uint8_t *av = atlas->data;
    size_t nx = (size_t)atlas->nx, ny = (size_t)atlas->ny, outline = 0, wrong = 0, idbad = 0;
    for (size_t r = 0; r < ny; r++)
        for (size_t c = 0; c < nx; c++) {
            size_t y = ny - 1 - r;
            uint8_t l = av[(z * ny + y) * nx + c];
            idbad += ids[r * nx + c] != l;
            int edge = 0;
            if (l == hid) {
                static const int dx[4] = {1, -1, 0, 0}, dy[4] = {0, 0, 1, -1};
                for (int k = 0; k < 4; k++) {
                    long xx = (long)c + dx[k], yy = (long)y + dy[k];
                    if (xx >= 0 && yy >= 0 && xx < (long)nx && yy < (long)ny)
                        edge |= av[(z * ny + (size_t)yy) * nx + (size_t)xx] != l;
                }
            }
            const float *p = img.rgba + 4 * (r * nx + c);
            int magenta = p[0] == 1.0f && p[1] == 0.0f && p[2] == 1.0f;
            outline += edge;
            wrong += magenta != edge;
        }
    fprintf(stderr, "hippocampus_l (id %u) at z=%llu: %zu outline pixels\n", hid,
            (unsigned long long)z, outline);
    CHECK_EQ(idbad, 0);
    CHECK(outline >= 20);
    CHECK_EQ(wrong, 0);
    vv_image_free(&img);
    free(ids);
    vv_stats_result_free(&sr);
    vv_label_lut_destroy(lut);
    vv_tf_destroy(tf);
    vv_store_close(s);
    nifti_image_free(atlas);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"lut_spec", lut_spec},
        {"slice_aniso", slice_aniso},
        {"slice_hippocampus", slice_hippocampus},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
