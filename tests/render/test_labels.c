/* render/: label tables and their overrides, slices (physical aspect, exact nearest labels,
 * outlines on real data) and the label rendering modes of the GPU ray caster against the
 * CPU reference. */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>
#include <nifti2_io.h>

#include "label_store.h"
#include "vv_analysis.h"
#include "vv_preprocess.h"
#include "vv_render.h"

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
        label_store_write(in[k], src[k], n * 2);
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
    CHECK_EQ(vv_label_lut_apply(l, "4294967296:off", &e), VV_ERANGE);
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
    uint32_t *ids;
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
    uint64_t z = (uint64_t)(hip->centroid_voxel[2] + 0.5);
    vv_tf *tf;
    vv_label_lut *lut;
    REQUIRE_OK(vv_tf_default(&tf, m, NULL, &e), &e);
    REQUIRE_OK(vv_label_lut_create(&lut, m, NULL, &e), &e);
    REQUIRE_OK(vv_label_lut_apply(lut, "*:off,hippocampus_l:on:color=ff00ff", &e), &e);
    vv_slice_desc sd = {.axis = 2, .index = z, .tf = tf, .label_channel = VV_CH_LABEL,
                        .lut = lut, .overlay = VV_OVERLAY_OUTLINE};
    vv_image img;
    uint32_t *ids;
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

/* ---- label rendering -------------------------------------------------------------------- */

/* The label store of label_store.h without the ramp and the gradient channel (label2 equals
 * label when same). */
static void make_labels_store(const char *name, int same, char *out, size_t cap)
{
    vv_error e = {0};
    REQUIRE_OK(make_label_store_with(name, LS_PLAIN | (same ? LS_SAME : 0), out, cap, &e), &e);
}

typedef struct lfix {
    vv_store *s;
    vv_tf *tf;
    vv_label_lut *lut;
    vv_world w;
    vv_view v;
} lfix;

static void lfix_open(lfix *f, const char *path, int size)
{
    vv_error e = {0};
    memset(f, 0, sizeof *f);
    REQUIRE_OK(vv_store_open(&f->s, path, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(f->s);
    REQUIRE_OK(vv_tf_window(&f->tf, 2000, 2000, m, &e), &e);
    REQUIRE_OK(vv_label_lut_create(&f->lut, m, NULL, &e), &e);
    vv_world_single(&f->w, f->s, f->tf);
    f->w.volumes[0].lut = f->lut;
    double lo[3], hi[3];
    vv_world_volume_box(&f->w, 0, lo, hi);
    f->v.width = f->v.height = size;
    f->v.fov_deg = 30;
    vv_view_orbit(&f->v, lo, hi, 35, 25, 1.6);
}

static void lfix_close(lfix *f)
{
    vv_label_lut_destroy(f->lut);
    vv_tf_destroy(f->tf);
    vv_store_close(f->s);
}

/* GPU (converged, level 0) and reference images of one setting. */
static void render_both(lfix *f, const vv_render_settings *s, vv_image *gpu, vv_image *ref,
                        const char *png)
{
    vv_error e = {0};
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1};
    REQUIRE_OK(vv_renderer_create(&r, &f->w, &rd, &e), &e);
    vv_frame_stats st;
    REQUIRE_OK(vv_renderer_converge(r, &f->v, s, 60, gpu, &st, &e), &e);
    CHECK(st.converged && st.finest_level == 0 && st.holes == 0);
    vv_renderer_destroy(r);
    REQUIRE_OK(vv_render_reference(ref, &f->w, &f->v, s, &e), &e);
    if (png) {
        char a[128], b[128];
        snprintf(a, sizeof a, "%s-gpu.png", png);
        snprintf(b, sizeof b, "%s-ref.png", png);
        vv_image_write_png(gpu, f->w.background, vv_test_path(a), NULL);
        vv_image_write_png(ref, f->w.background, vv_test_path(b), NULL);
    }
}

static void psnr_label_modes(void)
{
    char path[4300];
    make_labels_store("lm", 0, path, sizeof path);
    lfix f;
    lfix_open(&f, path, 96);
    static const char *names[] = {"", "surface", "tint", "outline", "mask", "compare"};
    for (int mode = VV_LABELS_SURFACE; mode <= VV_LABELS_COMPARE; mode++)
        for (int shading = 1; shading >= 0; shading--) {
            vv_render_settings s;
            vv_render_settings_default(&s);
            s.pixel_error = 0;
            s.labels = mode;
            f.w.volumes[0].shading = shading;
            vv_image g, r;
            char png[64];
            snprintf(png, sizeof png, "%s%d", names[mode], shading);
            render_both(&f, &s, &g, &r, png);
            CHECK_SHOWN(&g);
            CHECK_SHOWN(&r);
            double p = vv_image_psnr(&g, &r, f.w.background);
            fprintf(stderr, "labels %s, shading %d: PSNR %.2f dB\n", names[mode], shading, p);
            CHECK(p >= 35.0);
            vv_image_free(&g);
            vv_image_free(&r);
        }
    /* label2's surfaces, and the scan masked by one label through a name-less spec. */
    vv_error e = {0};
    REQUIRE_OK(vv_label_lut_apply(f.lut, "*:off,3:on", &e), &e);
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    s.labels = VV_LABELS_SURFACE;
    s.label_channel = VV_CH_LABEL2;
    vv_image g, r;
    render_both(&f, &s, &g, &r, "label2");
    CHECK_SHOWN(&g);
    CHECK_SHOWN(&r);
    double p = vv_image_psnr(&g, &r, f.w.background);
    fprintf(stderr, "label2 surface of id 3: PSNR %.2f dB\n", p);
    CHECK(p >= 35.0);
    vv_image_free(&g);
    vv_image_free(&r);
    lfix_close(&f);
}

static uint32_t rgb8(const float *p)
{
    uint32_t c = 0;
    for (int k = 0; k < 3; k++) {
        float v = p[k] < 0 ? 0 : p[k] > 1 ? 1 : p[k];
        c = c << 8 | (uint32_t)lrintf(v * 255.0f);
    }
    return c;
}

/* Unlit, opaque labels: every pixel is the background or exactly the colour of an id that
 * is in the volume; the id 65535 shows in its own colour. */
static void nearest_exact(void)
{
    char path[4300];
    make_labels_store("ne", 0, path, sizeof path);
    lfix f;
    lfix_open(&f, path, 64);
    f.w.volumes[0].shading = 0;
    const float *t = vv_label_lut_table(f.lut);
    static const uint32_t present[] = {3, 7, 65535};
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    s.labels = VV_LABELS_SURFACE;
    vv_image g, r;
    render_both(&f, &s, &g, &r, "exact");
    const vv_image *im[2] = {&g, &r};
    for (int k = 0; k < 2; k++) {
        size_t bad = 0, top = 0, bg = 0;
        for (size_t i = 0; i < (size_t)64 * 64; i++) {
            const float *p = im[k]->rgba + 4 * i;
            if (p[3] == 0) {
                bg++;
                continue;
            }
            int match = 0;
            for (int j = 0; j < 3; j++)
                if (rgb8(p) == rgb8(t + 4 * present[j])) {
                    match = 1;
                    top += present[j] == 65535;
                }
            bad += !match || p[3] != 1.0f;
        }
        fprintf(stderr, "%s: %zu background, %zu of id 65535, %zu other colours\n",
                k ? "reference" : "gpu", bg, top, bad);
        CHECK_EQ(bad, 0);
        CHECK(top > 20);
        CHECK(bg > 100);
    }
    vv_image_free(&g);
    vv_image_free(&r);
    lfix_close(&f);
}

/* A segmentation compared with itself shows agreement only; a different one shows the
 * only-in-A, only-in-B and different-id colours. */
static void compare_self(void)
{
    for (int same = 1; same >= 0; same--) {
        char path[4300];
        make_labels_store(same ? "cs" : "cd", same, path, sizeof path);
        lfix f;
        lfix_open(&f, path, 64);
        f.w.volumes[0].shading = 0;
        vv_render_settings s;
        vv_render_settings_default(&s);
        s.pixel_error = 0;
        s.labels = VV_LABELS_COMPARE;
        vv_image g, r;
        render_both(&f, &s, &g, &r, same ? "self" : "other");
        size_t count[4] = {0};
        for (size_t i = 0; i < (size_t)64 * 64; i++)
            for (int c = 0; c < 4; c++)
                count[c] += g.rgba[4 * i + 3] > 0 && rgb8(g.rgba + 4 * i) == rgb8(vv_compare_colors[c]);
        fprintf(stderr, "%s: agree %zu, only A %zu, only B %zu, different %zu pixels\n",
                same ? "self" : "other", count[0], count[1], count[2], count[3]);
        CHECK(count[0] > 100);
        if (same)
            CHECK(count[1] == 0 && count[2] == 0 && count[3] == 0);
        else
            CHECK(count[1] > 0 && count[2] > 0 && count[3] > 0);
        vv_image_free(&g);
        vv_image_free(&r);
        lfix_close(&f);
    }
}

/* Comparison views compose two images of one camera. */
static void compose_views(void)
{
    vv_error e = {0};
    float a[4 * 4 * 4], b[4 * 4 * 4];
    for (int i = 0; i < 64; i++) {
        a[i] = 0.25f;
        b[i] = 0.75f;
    }
    vv_image A = {4, 4, a}, B = {4, 4, b}, o;
    REQUIRE_OK(vv_image_compose(&o, &A, &B, VV_COMPOSE_SIDE, 0, &e), &e);
    CHECK(o.width == 8 && o.rgba[0] == 0.25f && o.rgba[4 * 4] == 0.75f);
    vv_image_free(&o);
    REQUIRE_OK(vv_image_compose(&o, &A, &B, VV_COMPOSE_SPLIT, 0.5, &e), &e);
    CHECK(o.width == 4 && o.rgba[4 * 1] == 0.25f && o.rgba[4 * 2] == 0.75f);
    vv_image_free(&o);
    REQUIRE_OK(vv_image_compose(&o, &A, &B, VV_COMPOSE_CHECKER, 2, &e), &e);
    CHECK(o.rgba[0] == 0.25f && o.rgba[4 * 2] == 0.75f && o.rgba[4 * (2 * 4 + 2)] == 0.25f);
    vv_image_free(&o);
    REQUIRE_OK(vv_image_compose(&o, &A, &B, VV_COMPOSE_BLEND, 0.25, &e), &e);
    CHECK(fabsf(o.rgba[5] - 0.375f) < 1e-6f);
    vv_image_free(&o);
    vv_image C = {2, 4, a};
    CHECK_EQ(vv_image_compose(&o, &A, &C, VV_COMPOSE_SIDE, 0, &e), VV_EINVAL);
}

/* The label modes over 32-bit ids (R32UI atlas, spans past 16 bits on the GPU): GPU against
 * the reference, not blank; a span override hides one id. */
static void psnr_wide_labels(void)
{
    char path[4300];
    vv_error e = {0};
    REQUIRE_OK(make_label_store_with("wide", LS_PLAIN | LS_WIDE, path, sizeof path, &e), &e);
    lfix f;
    lfix_open(&f, path, 64);
    const vv_store_meta *m = vv_store_meta_get(f.s);
    CHECK(m->ch[VV_CH_LABEL].type == VV_TYPE_U32 && m->ch[VV_CH_LABEL].vmax == 4000000000u);
    static const char *names[] = {"", "surface", "tint", "outline", "mask", "compare"};
    for (int mode = VV_LABELS_SURFACE; mode <= VV_LABELS_COMPARE; mode++) {
        vv_render_settings s;
        vv_render_settings_default(&s);
        s.pixel_error = 0;
        s.labels = mode;
        vv_image g, r;
        char png[64];
        snprintf(png, sizeof png, "wide-%s", names[mode]);
        render_both(&f, &s, &g, &r, png);
        CHECK_SHOWN(&g);
        CHECK_SHOWN(&r);
        double p = vv_image_psnr(&g, &r, f.w.background);
        fprintf(stderr, "32-bit labels %s: PSNR %.2f dB\n", names[mode], p);
        CHECK(p >= 35.0);
        vv_image_free(&g);
        vv_image_free(&r);
    }
    /* Only the far id shown: its ball in its hash colour, the same on both. */
    REQUIRE_OK(vv_label_lut_apply(f.lut, "*:off,4000000000:on", &e), &e);
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    s.labels = VV_LABELS_SURFACE;
    vv_image g, r;
    render_both(&f, &s, &g, &r, "wide-far");
    CHECK_SHOWN(&g);
    double p = vv_image_psnr(&g, &r, f.w.background);
    fprintf(stderr, "32-bit label 4000000000 alone: PSNR %.2f dB\n", p);
    CHECK(p >= 35.0);
    vv_image_free(&g);
    vv_image_free(&r);
    lfix_close(&f);
}

/* 32-bit ids: table colours past 16 bits, hash colours for the rest, overrides by range,
 * id and name, checked against a brute-force table over a window of ids, with
 * vv_label_lut_any_visible over random ranges. */
static void lut_wide(void)
{
    vv_store_meta m = {0};
    vv_label names[3] = {{.id = 70010, .name = "cell_a", .rgb = {255, 0, 0}, .has_rgb = 1},
                         {.id = 4000000000u, .name = "cell_b", .rgb = {0, 0, 255}, .has_rgb = 1},
                         {.id = 70020, .name = "cell_c"}};
    m.labels = names;
    m.label_count = 3;
    vv_label_lut *l;
    vv_error e = {0};
    REQUIRE_OK(vv_label_lut_create(&l, &m, NULL, &e), &e);
    float c[4], d[4];
    vv_label_lut_color(l, 70010, c);
    CHECK(c[0] == 1 && c[1] == 0 && c[2] == 0 && c[3] == 1);
    vv_label_lut_color(l, 4000000000u, c);
    CHECK(c[2] == 1 && c[0] == 0 && c[3] == 1);
    /* Without a table colour: the palette's (stable), visible, neighbours apart. */
    int close = 0;
    for (uint32_t id = 65536; id < 65536 + 1000; id++) {
        vv_label_lut_color(l, id, c);
        vv_label_lut_color(l, id + 1, d);
        float p[3];
        vv_label_palette(id, p);
        CHECK(c[3] == 1 && c[0] == p[0] && c[1] == p[1] && c[2] == p[2]);
        close += (c[0] - d[0]) * (c[0] - d[0]) + (c[1] - d[1]) * (c[1] - d[1]) +
                     (c[2] - d[2]) * (c[2] - d[2]) <
                 1e-4;
    }
    CHECK(close < 10);
    CHECK(vv_label_lut_any_visible(l, 65536, UINT32_MAX));
    /* Random overrides over a window of ids across the 16-bit edge, against brute force. */
    enum { LO = 65536 - 100, N = 400 };
    float ref[N][4];
    for (int i = 0; i < N; i++)
        vv_label_lut_color(l, LO + (uint32_t)i, ref[i]);
    uint32_t seed = 7;
    for (int round = 0; round < 200; round++) {
        seed = seed * 1664525u + 1013904223u;
        uint32_t a = (seed >> 8) % N, b = a + (seed >> 20) % 40;
        b = b < N ? b : N - 1;
        int kind = (int)(seed % 3);
        char spec[96];
        float col[3] = {(float)(round % 5) / 4.0f, 0.5f, 1.0f};
        if (kind == 0)
            snprintf(spec, sizeof spec, "%u-%u:off", LO + a, LO + b);
        else if (kind == 1)
            snprintf(spec, sizeof spec, "%u-%u:opacity=0.25", LO + a, LO + b);
        else
            snprintf(spec, sizeof spec, "%u:on:color=%02x80ff", LO + a, (round % 5) * 255 / 4);
        REQUIRE_OK(vv_label_lut_apply(l, spec, &e), &e);
        for (uint32_t i = a; i <= (kind == 2 ? a : b); i++) {
            ref[i][3] = kind == 0 ? 0.0f : kind == 1 ? 0.25f : 1.0f;
            if (kind == 2) {
                ref[i][0] = (float)((round % 5) * 255 / 4) / 255.0f;
                ref[i][1] = 128 / 255.0f;
                ref[i][2] = col[2];
            }
        }
        int bad = 0;
        for (int i = 0; i < N; i++) {
            vv_label_lut_color(l, LO + (uint32_t)i, c);
            for (int k = 0; k < 4; k++)
                bad += fabsf(c[k] - ref[i][k]) > 1e-6f;
        }
        CHECK_EQ(bad, 0);
        for (int q = 0; q < 20; q++) {
            seed = seed * 1664525u + 1013904223u;
            uint32_t x = (seed >> 4) % N, y = x + (seed >> 16) % 60;
            y = y < N ? y : N - 1;
            int want = 0;
            for (uint32_t i = x; i <= y; i++)
                want |= ref[i][3] > 0;
            /* Inside the window, or reaching past it (the ids there are visible). */
            CHECK_EQ(vv_label_lut_any_visible(l, LO + x, LO + y), want);
        }
    }
    CHECK(vv_label_lut_any_visible(l, LO + N, LO + N + 5));
    /* Every id off, then one far id and a name on. */
    REQUIRE_OK(vv_label_lut_apply(l, "*:off", &e), &e);
    CHECK(!vv_label_lut_any_visible(l, 1, UINT32_MAX));
    REQUIRE_OK(vv_label_lut_apply(l, "4294967295:on,cell_c:on", &e), &e);
    CHECK(vv_label_lut_any_visible(l, 3000000000u, UINT32_MAX));
    CHECK(!vv_label_lut_any_visible(l, 3000000000u, UINT32_MAX - 1));
    CHECK(vv_label_lut_opacity(l, 70020) == 1 && vv_label_lut_opacity(l, 70021) == 0);
    CHECK(vv_label_lut_any_visible(l, 70000, 70030) && !vv_label_lut_any_visible(l, 70021, 80000));
    vv_label_lut_destroy(l);
    /* A name pattern over 20 000 names past 16 bits (one sweep, not one per name), some of
     * them inside an override span. */
    enum { NN = 20000 };
    vv_label *many = calloc(NN, sizeof *many);
    REQUIRE(many != NULL);
    for (int i = 0; i < NN; i++) {
        many[i].id = 100000u + 3u * (uint32_t)i;
        snprintf(many[i].name, sizeof many[i].name, "cell_%05d", i);
    }
    m.labels = many;
    m.label_count = NN;
    REQUIRE_OK(vv_label_lut_create(&l, &m, NULL, &e), &e);
    REQUIRE_OK(vv_label_lut_apply(l, "100000-100100:opacity=0.5,cell_1*:off,cell_00001:color=ff0000", &e), &e);
    int wrong = 0;
    for (int i = 0; i < NN; i++) {
        uint32_t id = many[i].id;
        float want = many[i].name[5] == '1' ? 0.0f : id <= 100100 ? 0.5f : 1.0f;
        wrong += vv_label_lut_opacity(l, id) != want;
        wrong += vv_label_lut_opacity(l, id + 1) != (id + 1 <= 100100 ? 0.5f : 1.0f);
    }
    CHECK_EQ(wrong, 0);
    vv_label_lut_color(l, 100003, c); /* cell_00001, inside the span: red, half opaque */
    CHECK(c[0] == 1 && c[1] == 0 && c[2] == 0 && c[3] == 0.5f);
    CHECK(!vv_label_lut_any_visible(l, many[10000].id, many[10000].id) &&
          vv_label_lut_any_visible(l, many[10000].id, many[10000].id + 1));
    vv_label_lut_destroy(l);
    free(many);
    m.labels = names;
    m.label_count = 3;
    REQUIRE_OK(vv_label_lut_create(&l, &m, NULL, &e), &e);
    /* A reset brings the table's colours back. */
    vv_label_lut_reset(l);
    vv_label_lut_color(l, 4000000000u, c);
    CHECK(c[2] == 1 && c[3] == 1 && vv_label_lut_opacity(l, 70021) == 1);
    vv_label_lut_destroy(l);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"lut_spec", lut_spec},
        {"lut_wide", lut_wide},
        {"psnr_wide_labels", psnr_wide_labels},
        {"slice_aniso", slice_aniso},
        {"slice_hippocampus", slice_hippocampus},
        {"psnr_label_modes", psnr_label_modes},
        {"nearest_exact", nearest_exact},
        {"compare_self", compare_self},
        {"compose_views", compose_views},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
