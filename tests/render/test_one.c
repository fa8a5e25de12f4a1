/* render/: the frame path against fixed images. tests/render/fixtures/one-*.png were drawn by
 * the single-volume ray caster that the one frame path replaced (every mode and label mode,
 * stored and computed gradients, cuts, coarse levels, PARC, brute force); a world of one
 * volume must draw them again (PSNR >= 45 dB, neither image blank). The shaded label-surface
 * images (surface, surface-label2, compare) were drawn again by the one frame path when the
 * label surfaces' normal became central differences of the indicator (against the images of
 * the Sobel normal before it, the new one gave 41.8, 45.0 and 40.4 dB); the flat ones are
 * unchanged.
 * `test_one make_fixtures` writes them anew into VV_FIXTURES (a folder). */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>

#include "label_store.h"
#include "vv_render.h"

#ifndef VV_SOURCE_DIR
#define VV_SOURCE_DIR "."
#endif

/* One fixture: its name and what differs from the defaults (shaded DVR, level 0). */
typedef struct fixture {
    const char *name;
    int mode, labels, channel, shading, no_gradients, cut, parc, brute;
    double pixel_error;
    const char *lut;
} fixture;

static const fixture fixtures[] = {
    {"dvr", VV_MODE_DVR, 0, 0, 1, 1, 0, -1, 0, 0, NULL},
    {"dvr-flat", VV_MODE_DVR, 0, 0, 0, 1, 0, -1, 0, 0, NULL},
    {"dvr-stored", VV_MODE_DVR, 0, 0, 1, 0, 0, -1, 0, 0, NULL},
    {"dvr-coarse", VV_MODE_DVR, 0, 0, 1, 1, 0, -1, 0, 6, NULL},
    {"mip", VV_MODE_MIP, 0, 0, 0, 1, 0, -1, 0, 0, NULL},
    {"iso", VV_MODE_ISO, 0, 0, 1, 1, 0, -1, 0, 0, NULL},
    {"boundary", VV_MODE_BOUNDARY, 0, 0, 1, 1, 0, -1, 0, 0, NULL},
    {"cut", VV_MODE_DVR, 0, 0, 1, 1, 1, -1, 0, 0, NULL},
    {"parc", VV_MODE_DVR, 0, 0, 1, 1, 0, 3, 0, 0, NULL},
    {"brute", VV_MODE_DVR, 0, 0, 1, 1, 0, -1, 1, 0, NULL},
    {"surface", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL, 1, 1, 0, -1, 0, 0, NULL},
    {"surface-flat", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL, 0, 1, 0, -1, 0, 0, NULL},
    {"surface-label2", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL2, 1, 1, 0, -1, 0, 0,
     "*:off,3:on,8:opacity=0.5"},
    {"tint", VV_MODE_DVR, VV_LABELS_TINT, VV_CH_LABEL, 1, 1, 0, -1, 0, 0, NULL},
    {"tint-iso", VV_MODE_ISO, VV_LABELS_TINT, VV_CH_LABEL, 1, 1, 0, -1, 0, 0, NULL},
    {"outline", VV_MODE_DVR, VV_LABELS_OUTLINE, VV_CH_LABEL, 1, 1, 0, -1, 0, 0, NULL},
    {"mask", VV_MODE_DVR, VV_LABELS_MASK, VV_CH_LABEL, 1, 1, 0, -1, 0, 0, "*:off,7:on"},
    {"mask-mip", VV_MODE_MIP, VV_LABELS_MASK, VV_CH_LABEL, 0, 1, 0, -1, 0, 0, "*:off,3:on"},
    {"compare", VV_MODE_DVR, VV_LABELS_COMPARE, VV_CH_LABEL, 1, 1, 0, -1, 0, 0, NULL},
};

#define SIZE 96

/* Draws fixture x of the store (converged) into *img. */
static void draw(const char *path, const fixture *x, vv_image *img)
{
    vv_error e = {0};
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, path, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    vv_tf *tf;
    vv_label_lut *lut;
    REQUIRE_OK(vv_tf_window(&tf, 2400, 2300, m, &e), &e);
    REQUIRE_OK(vv_label_lut_create(&lut, m, NULL, &e), &e);
    if (x->lut)
        REQUIRE_OK(vv_label_lut_apply(lut, x->lut, &e), &e);
    vv_world w;
    vv_world_single(&w, s, tf);
    w.volumes[0].lut = lut;
    w.volumes[0].shading = x->shading;
    if (x->cut) {
        /* Keeps x <= 20 (volume coordinates) and cuts a ball out of the rest. */
        w.volumes[0].cuts[0] = (vv_cut){.type = VV_CUT_PLANE, .a = {20, 0, 0}, .b = {1, 0, 0}};
        w.cut_count = 1;
        w.cuts[0] = (vv_cut){.type = VV_CUT_SPHERE, .keep_outside = 1, .a = {14, 17, 15},
                             .b = {6, 0, 0}};
        w.volumes[0].cut_count = 1;
    }
    double lo[3], hi[3];
    vv_world_volume_box(&w, 0, lo, hi);
    vv_view v = {.width = SIZE, .height = SIZE, .fov_deg = 30};
    vv_view_orbit(&v, lo, hi, 35, 25, 1.6);
    vv_render_settings st;
    vv_render_settings_default(&st);
    st.mode = x->mode;
    st.labels = x->labels;
    st.label_channel = x->channel ? x->channel : VV_CH_LABEL;
    st.pixel_error = x->pixel_error;
    st.parc = x->parc;
    st.brute = x->brute;
    st.iso = 2300;
    vv_renderer_desc rd = {.gpu_index = -1, .no_gradients = x->no_gradients};
    vv_renderer *r;
    vv_frame_stats fs;
    int rc = vv_renderer_create(&r, &w, &rd, &e);
    if (rc == VV_OK)
        rc = vv_renderer_converge(r, &v, &st, 60, img, &fs, &e);
    if (rc == VV_OK)
        CHECK(fs.converged);
    vv_renderer_destroy(r);
    vv_label_lut_destroy(lut);
    vv_tf_destroy(tf);
    vv_store_close(s);
    REQUIRE_OK(rc, &e);
}

static const double black[3] = {0, 0, 0};

static void make_fixtures(void)
{
    const char *dir = getenv("VV_FIXTURES");
    REQUIRE(dir != NULL);
    char path[4300];
    vv_error e = {0};
    REQUIRE_OK(make_label_store("one", path, sizeof path, &e), &e);
    for (size_t i = 0; i < sizeof fixtures / sizeof fixtures[0]; i++) {
        vv_image img = {0};
        draw(path, &fixtures[i], &img);
        CHECK_SHOWN(&img);
        char png[4400];
        snprintf(png, sizeof png, "%s/one-%s.png", dir, fixtures[i].name);
        REQUIRE_OK(vv_image_write_png(&img, black, png, &e), &e);
        vv_image_free(&img);
    }
}

/* PSNR of two 8-bit RGB images. */
static double psnr8(const uint8_t *a, const uint8_t *b, size_t n)
{
    double se = 0;
    for (size_t i = 0; i < n; i++)
        se += ((double)a[i] - b[i]) * ((double)a[i] - b[i]);
    return se == 0 ? INFINITY : 10 * log10(255.0 * 255.0 / (se / (double)n));
}

static void world_of_one(void)
{
    char path[4300];
    vv_error e = {0};
    REQUIRE_OK(make_label_store("one", path, sizeof path, &e), &e);
    for (size_t i = 0; i < sizeof fixtures / sizeof fixtures[0]; i++) {
        const fixture *x = &fixtures[i];
        char png[4400];
        snprintf(png, sizeof png, "%s/tests/render/fixtures/one-%s.png", VV_SOURCE_DIR, x->name);
        int w, h;
        uint8_t *want;
        REQUIRE_OK(vv_png_read_rgb8(png, &w, &h, &want, &e), &e);
        REQUIRE(w == SIZE && h == SIZE);
        vv_image img = {0};
        draw(path, x, &img);
        REQUIRE(img.rgba != NULL);
        CHECK_SHOWN(&img);
        uint8_t *got = malloc((size_t)SIZE * SIZE * 3);
        REQUIRE(got != NULL);
        vv_image_to_rgb8(&img, black, got);
        size_t lit = 0;
        for (size_t k = 0; k < (size_t)SIZE * SIZE * 3; k++)
            lit += want[k] > 4;
        CHECK(lit > (size_t)SIZE * SIZE / 50); /* the fixture is not blank either */
        double p = psnr8(got, want, (size_t)SIZE * SIZE * 3);
        fprintf(stderr, "%-16s PSNR against the fixture %.2f dB\n", x->name, p);
        CHECK(p >= 45.0);
        if (p < 45.0) {
            char mine[128];
            snprintf(mine, sizeof mine, "one-%s.png", x->name);
            vv_image_write_png(&img, black, vv_test_path(mine), NULL);
        }
        free(got);
        free(want);
        vv_image_free(&img);
    }
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"world_of_one", world_of_one},
        {"make_fixtures", make_fixtures},
    };
    /* make_fixtures runs only when named. */
    if (argc < 2)
        return vv_test_main(2, (char *[]){argv[0], "world_of_one", NULL}, cases, 2);
    return vv_test_main(argc, argv, cases, 2);
}
