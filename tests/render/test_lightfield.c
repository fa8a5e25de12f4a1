/* render/: light-field display output. A simulated observer in front of the display gathers,
 * for every screen point, the beam of the projector that reaches it, and sees what a direct
 * perspective render from its eye shows; packed frames decode back to the projector images
 * exactly; quilt views share one image window; display descriptions are checked field by
 * field. */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>

#include "render_private.h"
#include "vv_datasets.h"
#include "vv_preprocess.h"
#include "vv_render.h"

#ifndef VV_SOURCE_DIR
#define VV_SOURCE_DIR "."
#endif
#define DISPLAY_FILE VV_SOURCE_DIR "/datasets/displays/hpo96.json"

static double psnr8(const uint8_t *a, const uint8_t *b, size_t n)
{
    double se = 0;
    for (size_t i = 0; i < n; i++)
        se += ((double)a[i] - b[i]) * ((double)a[i] - b[i]);
    if (se == 0)
        return INFINITY;
    return 10.0 * log10(255.0 * 255.0 / (se / (double)n));
}

typedef struct lf_scene {
    vv_store *s;
    vv_tf *tf;
    vv_world w;
    vv_renderer *r;
    vv_view frame;
    double wpm;
} lf_scene;

static int lf_open(lf_scene *L, const vv_display *d, vv_error *e)
{
    memset(L, 0, sizeof *L);
    char prefix[4200], in[4300], out[4300];
    snprintf(prefix, sizeof prefix, "%s", vv_test_path("lf"));
    vv_phantom_desc pd = {.dims = {96, 96, 96}, .seed = 3, .prefix = prefix, .quiet = 1};
    int rc = vv_phantom_write(&pd, e);
    if (rc != VV_OK)
        return rc;
    snprintf(in, sizeof in, "%s.nhdr", prefix);
    snprintf(out, sizeof out, "%s.vv", prefix);
    vv_ingest_desc id = {0};
    id.scalar.path = in;
    id.out = out;
    id.brick = 16;
    id.quiet = 1;
    vv_ingest_report rep;
    if ((rc = vv_ingest_run(&id, &rep, e)) != VV_OK ||
        (rc = vv_store_open(&L->s, out, VV_STORE_RDONLY, 0, e)) != VV_OK ||
        (rc = vv_tf_load(&L->tf, "ct-soft", vv_store_meta_get(L->s), NULL, e)) != VV_OK)
        return rc;
    vv_world_single(&L->w, L->s, L->tf);
    double lo[3], hi[3];
    vv_world_volume_box(&L->w, 0, lo, hi);
    L->frame.width = L->frame.height = 64;
    L->frame.fov_deg = 30;
    vv_view_orbit(&L->frame, lo, hi, 25, 15, 2.0);
    double diag = 0;
    for (int a = 0; a < 3; a++)
        diag += (hi[a] - lo[a]) * (hi[a] - lo[a]);
    /* Larger than the screen, so that parts stand in front of it and behind it. */
    L->wpm = sqrt(diag) / (1.6 * d->screen_h);
    vv_renderer_desc rd = {.gpu_index = -1};
    return vv_renderer_create(&L->r, &L->w, &rd, e);
}

static void lf_close(lf_scene *L)
{
    vv_renderer_destroy(L->r);
    vv_tf_destroy(L->tf);
    vv_store_close(L->s);
}

static int rgb_of(lf_scene *L, const vv_view *v, uint8_t *rgb, vv_frame_stats *st)
{
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.jitter = 0;
    vv_error e = {0};
    vv_image img = {0};
    int rc = vv_renderer_converge(L->r, v, &s, 60, &img, st, &e);
    if (rc != VV_OK)
        fprintf(stderr, "render: %s\n", e.msg);
    else
        vv_image_to_rgb8(&img, L->w.background, rgb);
    vv_image_free(&img);
    return rc;
}

/* The observer at x on the viewer line: for every screen pixel, the two projectors whose
 * beams pass either side of it, blended (nearest = 1: the nearest alone). */
static void gather(const vv_display *d, uint8_t *const *proj, double x, int nearest,
                   uint8_t *out)
{
    for (int py = 0; py < d->height; py++)
        for (int px = 0; px < d->width; px++) {
            double sx = ((px + 0.5) / d->width - 0.5) * d->screen_w;
            double fi = vv_display_projector_at(d, sx, x);
            uint8_t *o = out + ((size_t)py * d->width + px) * 3;
            if (fi < 0 || fi > d->projectors - 1) {
                memset(o, 0, 3);
                continue;
            }
            int i = (int)floor(fi);
            double f = fi - i;
            if (i == d->projectors - 1) {
                i--;
                f = 1;
            }
            if (nearest)
                f = f < 0.5 ? 0 : 1;
            size_t k = ((size_t)py * d->width + px) * 3;
            for (int c = 0; c < 3; c++)
                o[c] = (uint8_t)lround((1 - f) * proj[i][k + c] + f * proj[i + 1][k + c]);
        }
}

static void observer(void)
{
    vv_error e = {0};
    vv_display d;
    REQUIRE_OK(vv_display_load(&d, DISPLAY_FILE, &e), &e);
    CHECK_EQ(d.projectors, 96);
    CHECK_EQ(d.width, 320);
    CHECK_EQ(d.height, 240);
    CHECK(fabs(d.screen_w - 400) < 1e-9 && fabs(d.screen_h - 300) < 1e-9);
    CHECK(fabs(atan((d.emitter_x[1] - d.emitter_x[0]) / d.emitter_dist) * 180 / M_PI - 0.8) <
          1e-9);
    lf_scene L;
    REQUIRE_OK(lf_open(&L, &d, &e), &e);
    const size_t n = (size_t)d.width * d.height * 3;
    uint8_t **proj = calloc((size_t)d.projectors, sizeof *proj);
    uint64_t loads_first = 0;
    for (int i = 0; i < d.projectors; i++) {
        proj[i] = malloc(n);
        vv_view v;
        vv_display_projector_view(&d, i, &L.frame, L.wpm, &v);
        vv_frame_stats st;
        REQUIRE_OK(rgb_of(&L, &v, proj[i], &st), &e);
        CHECK(st.converged);
        if (i == 0)
            loads_first = vv_renderer_loads(L.r);
    }
    /* One working set serves every view: the other 95 views load few bricks more. */
    printf("bricks loaded: %llu for the first projector, %llu for all 96\n",
           (unsigned long long)loads_first, (unsigned long long)vv_renderer_loads(L.r));
    CHECK(vv_renderer_loads(L.r) < 2 * loads_first);
    /* The projector rays agree with the CPU reference's. */
    {
        vv_view v;
        vv_display_projector_view(&d, 20, &L.frame, L.wpm, &v);
        vv_render_settings s;
        vv_render_settings_default(&s);
        s.jitter = 0;
        s.pixel_error = 0;
        vv_image gpu = {0}, ref = {0};
        vv_frame_stats st;
        REQUIRE_OK(vv_renderer_converge(L.r, &v, &s, 60, &gpu, &st, &e), &e);
        REQUIRE_OK(vv_render_reference(&ref, &L.w, &v, &s, &e), &e);
        CHECK_SHOWN(&gpu);
        CHECK_SHOWN(&ref);
        double p = vv_image_psnr(&gpu, &ref, L.w.background);
        printf("projector 20, GPU against the CPU reference: %.1f dB\n", p);
        CHECK(p >= 40);
        vv_image_free(&gpu);
        vv_image_free(&ref);
    }
    uint8_t *seen = malloc(n), *direct = malloc(n), *other = malloc(n);
    static const double xs[] = {0.0, 170.0, -240.0};
    for (int k = 0; k < 3; k++) {
        vv_view ov;
        vv_display_observer_view(&d, xs[k], &L.frame, L.wpm, &ov);
        vv_frame_stats st;
        REQUIRE_OK(rgb_of(&L, &ov, direct, &st), &e);
        size_t lit = 0;
        for (size_t i = 0; i < n; i += 3)
            lit += direct[i] + direct[i + 1] + direct[i + 2] > 30;
        gather(&d, proj, xs[k], 0, seen);
        double pb = psnr8(seen, direct, n);
        gather(&d, proj, xs[k], 1, seen);
        double pn = psnr8(seen, direct, n);
        /* The same gathering for another position sees something else. */
        gather(&d, proj, xs[k] + 120, 0, other);
        double po = psnr8(other, direct, n);
        printf("observer at x = %g mm: %.1f%% lit, PSNR %.1f dB (two nearest beams blended), "
               "%.1f dB (nearest), %.1f dB (gathered for x + 120 mm)\n",
               xs[k], 100.0 * (double)lit / (double)(n / 3), pb, pn, po);
        CHECK(lit > n / 3 / 4);
        CHECK(pb >= 30.0);
        CHECK(po < pb - 3.0);
        if (pb < 30.0 || getenv("VV_TEST_KEEP")) {
            vv_png_write_rgb8(vv_test_path("seen.png"), d.width, d.height, seen, NULL);
            vv_png_write_rgb8(vv_test_path("direct.png"), d.width, d.height, direct, NULL);
        }
    }
    /* Packed frames: every projector image comes back exactly, each once, from PNG files. */
    int frames = vv_display_frame_count(&d), tiles = vv_display_tiles(&d);
    CHECK_EQ(frames, 6);
    CHECK_EQ(tiles, 16);
    uint8_t *frame = malloc((size_t)d.frame_w * d.frame_h * 3), *tile = malloc(n);
    int *count = calloc((size_t)d.projectors, sizeof *count);
    for (int f = 0; f < frames; f++) {
        vv_display_pack(&d, f, (const uint8_t *const *)proj, frame);
        char name[64];
        snprintf(name, sizeof name, "frame_%d.png", f);
        REQUIRE_OK(vv_png_write_rgb8(vv_test_path(name), d.frame_w, d.frame_h, frame, &e), &e);
        uint8_t *back;
        int w, h;
        REQUIRE_OK(vv_png_read_rgb8(vv_test_path(name), &w, &h, &back, &e), &e);
        CHECK(w == d.frame_w && h == d.frame_h);
        int ids[64];
        REQUIRE_OK(vv_display_header(&d, back, ids, &e), &e);
        for (int k = 0; k < tiles; k++) {
            CHECK_EQ(ids[k], f * tiles + k);
            if (ids[k] < 0)
                continue;
            count[ids[k]]++;
            vv_display_tile(&d, back, k, tile);
            CHECK(memcmp(tile, proj[ids[k]], n) == 0);
        }
        /* A damaged header cell is detected. */
        back[(32 * (size_t)d.frame_w + 40) * 3 + 2] ^= 0x10;
        CHECK_EQ(vv_display_header(&d, back, ids, &e), VV_ECORRUPT);
        free(back);
    }
    for (int i = 0; i < d.projectors; i++)
        CHECK_EQ(count[i], 1);
    free(count);
    free(frame);
    free(tile);
    free(seen);
    free(direct);
    free(other);
    for (int i = 0; i < d.projectors; i++)
        free(proj[i]);
    free(proj);
    lf_close(&L);
    vv_display_free(&d);
}

/* 20 projectors in frames of 16 tiles leave 12 tiles of the second frame unused. */
static void packing_partial(void)
{
    static const char js[] = "{\"projectors\": 20, \"projector_size\": [8, 3], "
                             "\"screen_pixel_mm\": 2, \"emitter_spacing_mm\": 5, "
                             "\"emitter_distance_mm\": 100, \"viewer_distance_mm\": 300, "
                             "\"frame_size\": [32, 14], \"header_rows\": 2}";
    vv_error e = {0};
    vv_display d;
    REQUIRE_OK(vv_display_parse(&d, js, sizeof js - 1, "small.json", &e), &e);
    CHECK_EQ(vv_display_tiles(&d), 16);
    CHECK_EQ(vv_display_frame_count(&d), 2);
    uint8_t *proj[20];
    for (int i = 0; i < 20; i++) {
        proj[i] = malloc(72);
        for (int k = 0; k < 72; k++)
            proj[i][k] = (uint8_t)(i * 37 + k * 11);
    }
    uint8_t frame[32 * 14 * 3], tile[72];
    vv_display_pack(&d, 1, (const uint8_t *const *)proj, frame);
    int ids[16];
    REQUIRE_OK(vv_display_header(&d, frame, ids, &e), &e);
    for (int k = 0; k < 16; k++) {
        CHECK_EQ(ids[k], k < 4 ? 16 + k : -1);
        if (k < 4) {
            vv_display_tile(&d, frame, k, tile);
            CHECK(memcmp(tile, proj[16 + k], 72) == 0);
        }
    }
    /* The beam of projector i through screen point s reaches the viewer line where the
     * geometry says, and projector_at inverts it. */
    for (int i = 0; i < 20; i++) {
        double s = -3.0 + 0.5 * i;
        double x = s + (s - d.emitter_x[i]) * d.viewer_dist / d.emitter_dist;
        CHECK(fabs(vv_display_projector_at(&d, s, x) - i) < 1e-9);
    }
    for (int i = 0; i < 20; i++)
        free(proj[i]);
    vv_display_free(&d);
}

static void display_errors(void)
{
    static const struct {
        const char *json, *expect;
    } cases[] = {
        {"[1, 2]", "(top)"},
        {"{\"projector_size\": [320, 240]}", "projectors: missing"},
        {"{\"projectors\": 96.5, \"projector_size\": [3, 2], \"screen_pixel_mm\": 1, "
         "\"emitter_distance_mm\": 1, \"viewer_distance_mm\": 1, \"emitter_spacing_mm\": 1}",
         "projectors: wants an integer"},
        {"{\"projectors\": 4, \"projector_size\": [320, 0]}", "projector_size[1]"},
        {"{\"projectors\": 4, \"projector_size\": [3, 2], \"screen_pixel_mm\": 1, "
         "\"emitter_distance_mm\": 10, \"viewer_distance_mm\": 10, "
         "\"emitter_positions_mm\": [0, 1, 1, 2]}",
         "emitter_positions_mm[2]"},
        {"{\"projectors\": 4, \"projector_size\": [3, 2], \"screen_pixel_mm\": 1, "
         "\"emitter_distance_mm\": 10, \"viewer_distance_mm\": 10}",
         "emitter_spacing_mm: missing"},
        {"{\"projectors\": 4, \"projector_size\": [3, 2], \"screen_pixel_mm\": \"big\"}",
         "screen_pixel_mm: wants a number"},
        {"{\"projectors\": 4, \"projector_size\": [300, 200], \"screen_pixel_mm\": 1, "
         "\"emitter_distance_mm\": 10, \"viewer_distance_mm\": 10, \"emitter_spacing_mm\": 1, "
         "\"frame_size\": [200, 100]}",
         "frame_size"},
        {"{\"projectors\": 4,", "bad.json: line"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        vv_error e = {0};
        vv_display d;
        int rc = vv_display_parse(&d, cases[i].json, strlen(cases[i].json), "bad.json", &e);
        CHECK_EQ(rc, VV_EFORMAT);
        if (strstr(e.msg, cases[i].expect) == NULL || strncmp(e.msg, "bad.json", 8) != 0) {
            fprintf(stderr, "case %zu: '%s' does not name '%s'\n", i, e.msg, cases[i].expect);
            CHECK(0);
        }
    }
    vv_error e = {0};
    vv_display d;
    CHECK_EQ(vv_display_load(&d, vv_test_path("missing.json"), &e), VV_EIO);
    CHECK(strstr(e.msg, "missing.json") != NULL);
}

/* Quilt views: the centre one is the camera's, and all of them look through one window on
 * the plane through the look-at point (asymmetric frusta). */
static void quilt_views(void)
{
    vv_view f = {.width = 33, .height = 21, .fov_deg = 35};
    double lo[3] = {0, 0, 0}, hi[3] = {10, 20, 30};
    vv_view_orbit(&f, lo, hi, 40, 20, 2.0);
    vv__cam c0;
    vv__cam_setup(&c0, &f);
    const int n = 9;
    for (int i = 0; i < n; i++) {
        vv_view v;
        vv_quilt_view(&f, i, n, 40, &v);
        vv__cam c;
        vv__cam_setup(&c, &v);
        /* The four corner pixels' rays meet the window plane where the camera's do. */
        int px[4] = {0, 32, 0, 32}, py[4] = {0, 0, 20, 20};
        double worst = 0;
        for (int k = 0; k < 4; k++) {
            float o0[3], d0[3], o[3], d[3];
            vv__cam_ray(&c0, px[k], py[k], o0, d0);
            vv__cam_ray(&c, px[k], py[k], o, d);
            double t0 = 0, t = 0, n0 = 0, n1 = 0;
            for (int a = 0; a < 3; a++) {
                t0 += (f.center[a] - o0[a]) * c0.fwd[a];
                n0 += d0[a] * c0.fwd[a];
                t += (f.center[a] - o[a]) * c0.fwd[a];
                n1 += d[a] * c0.fwd[a];
            }
            for (int a = 0; a < 3; a++) {
                double p0 = o0[a] + d0[a] * t0 / n0, p1 = o[a] + d[a] * t / n1;
                worst = fmax(worst, fabs(p0 - p1));
            }
        }
        CHECK(worst < 1e-3);
        double off = 0;
        for (int a = 0; a < 3; a++)
            off += (v.eye[a] - f.eye[a]) * c0.right[a];
        double dist = 0;
        for (int a = 0; a < 3; a++)
            dist += (f.center[a] - f.eye[a]) * (f.center[a] - f.eye[a]);
        double want = sqrt(dist) * tan((-0.5 + (double)i / (n - 1)) * 40 * M_PI / 180);
        CHECK(fabs(off - want) < 1e-6 * sqrt(dist));
        if (i == n / 2)
            CHECK(fabs(v.shift[0]) < 1e-12);
    }
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"observer", observer},
        {"packing_partial", packing_partial},
        {"display_errors", display_errors},
        {"quilt_views", quilt_views},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
