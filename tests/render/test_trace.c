/* render/: the ray tracer (render --trace). The shadow of an opaque sphere on a plane of
 * voxels against its analytic ellipse; a mirror's reflection against a render from the
 * mirrored camera; two lights' contributions add; a scene of a volume, a mirror sphere, a
 * mesh, a point and a directional light against the CPU reference; out-of-core against
 * in-core; picking what a pixel shows. */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>

#include "label_store.h"
#include "phantom_store.h"
#include "render_private.h"
#include "vv_datasets.h"
#include "vv_preprocess.h"
#include "vv_render.h"

static char phantom_path[4400];

static int make_phantom(vv_error *e)
{
    return phantom_store_make(phantom_path, sizeof phantom_path, e);
}

static int draw_with(const vv_world *w, const vv_view *v, const vv_render_settings *s,
                     const vv_renderer_desc *rd, vv_image *img, vv_frame_stats *st)
{
    vv_error e = {0};
    vv_renderer *r;
    if (vv_renderer_create(&r, w, rd, &e) != VV_OK) {
        fprintf(stderr, "renderer: %s\n", e.msg);
        return -1;
    }
    vv_frame_stats tmp;
    int rc = vv_renderer_converge(r, v, s, 60, img, st ? st : &tmp, &e);
    if (rc != VV_OK)
        fprintf(stderr, "render: %s\n", e.msg);
    vv_renderer_destroy(r);
    return rc;
}

static int draw(const vv_world *w, const vv_view *v, const vv_render_settings *s, vv_image *img)
{
    vv_renderer_desc rd = {.gpu_index = -1};
    return draw_with(w, v, s, &rd, img, NULL);
}

static void settings(vv_render_settings *s)
{
    vv_render_settings_default(s);
    s->pixel_error = 0;
    s->jitter = 0;
    s->trace = 1;
}

static int open_world_text(vv_world_file *wf, const char *name, const char *json, vv_error *e)
{
    const char *path = vv_test_path(name);
    FILE *f = fopen(path, "w");
    if (f == NULL)
        return vv_error_set(e, VV_EIO, 0, "%s: cannot write", path);
    fputs(json, f);
    fclose(f);
    return vv_world_open(wf, path, e);
}

/* An opaque sphere of radius 10 centred 34 voxels above a slab of voxels (z 2..6 of a
 * 96 x 96 x 16 volume), lit from (1, 0, 1) / sqrt 2: its shadow on the slab's top is the
 * ellipse of semi-axes 10 sqrt 2 (x) and 10 (y) centred 34 voxels towards -x of the
 * sphere's foot. Seen from above (one pixel per voxel), the dark pixels against it. */
static void shadow_shape(void)
{
    vv_error e = {0};
    const uint64_t d[3] = {96, 96, 16};
    size_t n = 96 * 96 * 16;
    uint16_t *v = calloc(n, 2);
    for (size_t i = 0; i < n; i++) {
        size_t z = i / (96 * 96);
        v[i] = z >= 2 && z < 6 ? 1000 : 0;
    }
    char raw[4300], store[4300];
    snprintf(raw, sizeof raw, "%s", vv_test_path("slab.raw"));
    snprintf(store, sizeof store, "%s", vv_test_path("slab.vv"));
    label_store_write(raw, v, n * 2);
    free(v);
    vv_ingest_desc id = {.out = store, .brick = 16, .quiet = 1};
    id.scalar.path = raw;
    id.scalar.raw = 1;
    memcpy(id.scalar.dims, d, sizeof d);
    id.scalar.type = VV_TYPE_U16;
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&id, &rep, &e), &e);
    char doc[4096];
    snprintf(doc, sizeof doc,
             "{\"background\": [0, 0, 0], \"lights\": [{\"type\": \"directional\", "
             "\"direction\": [1, 0, 1]}], \"volumes\": [{\"store\": \"%s\", \"tf\": {\"points\": "
             "[[0, 0, 0, 0, 0], [500, 0, 0, 0, 0], [600, 0.8, 0.8, 0.8, 1], [65535, 0.8, 0.8, "
             "0.8, 1]]}, \"shading\": {\"ka\": 0.35, \"kd\": 0.65, \"ks\": 0, \"shininess\": 8}}], "
             "\"surfaces\": [{\"shape\": {\"sphere\": {\"center\": [66, 48, 40], \"radius\": "
             "10}}, \"color\": [0.9, 0.2, 0.2], \"bounds\": {\"min\": [54, 36, 28], \"max\": [78, "
             "60, 52]}}]}",
             store);
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE_OK(open_world_text(wf, "shadow.world.json", doc, &e), &e);
    vv_render_settings s;
    settings(&s);
    vv_view view = {.width = 96,
                    .height = 96,
                    .ortho = 1,
                    .ortho_height = 96,
                    .eye = {48, 48, 200},
                    .center = {48, 48, 0},
                    .up = {0, 1, 0}};
    vv_image img = {0}, ref = {0}, flat = {0};
    REQUIRE_OK(draw(&wf->world, &view, &s, &img), &e);
    CHECK_SHOWN(&img);
    REQUIRE_OK(vv_render_reference(&ref, &wf->world, &view, &s, &e), &e);
    CHECK_SHOWN(&ref);
    double pr = vv_image_psnr(&img, &ref, wf->world.background);
    /* Lit: 0.8 (0.35 + 0.65 cos 45) = 0.65; in the shadow the ambient 0.28. */
    int inter = 0, uni = 0, dark = 0, want = 0;
    double sx = 0, sy = 0;
    for (int py = 0; py < 96; py++)
        for (int px = 0; px < 52; px++) {
            double x = px + 0.5, y = 96 - (py + 0.5);
            double ex = (x - 32) / (10 * sqrt(2.0)), ey = (y - 48) / 10;
            int in = ex * ex + ey * ey <= 1;
            float g = img.rgba[4 * ((size_t)py * 96 + px) + 1];
            int dk = g < 0.45f;
            inter += in && dk;
            uni += in || dk;
            dark += dk;
            want += in;
            if (dk) {
                sx += x;
                sy += y;
            }
        }
    double iou = uni ? (double)inter / uni : 0;
    sx = dark ? sx / dark : 0;
    sy = dark ? sy / dark : 0;
    printf("shadow: %d dark pixels (ellipse %d), IoU %.3f, centroid (%.2f, %.2f) against (32, "
           "48); %.1f dB against the CPU reference\n",
           dark, want, iou, sx, sy, pr);
    CHECK(iou >= 0.85);
    CHECK(fabs(sx - 32) <= 1.0 && fabs(sy - 48) <= 1.0);
    CHECK(pr >= 40);
    /* Without shadows the slab is lit everywhere. */
    s.shadows = 0;
    REQUIRE_OK(draw(&wf->world, &view, &s, &flat), &e);
    int dark0 = 0;
    for (int py = 0; py < 96; py++)
        for (int px = 0; px < 52; px++)
            dark0 += flat.rgba[4 * ((size_t)py * 96 + px) + 1] < 0.45f;
    printf("shadow: %d dark pixels without shadows\n", dark0);
    CHECK_EQ(dark0, 0);
    vv_image_free(&img);
    vv_image_free(&ref);
    vv_image_free(&flat);
    vv_world_file_free(wf);
    free(wf);
}

/* A square mirror (two triangles, reflectance 1) at x = -20 facing the phantom; the camera
 * between them looks into it. What it shows is the render of the phantom alone from the
 * mirrored camera, flipped left to right. */
static void mirror(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_phantom(&e), &e);
    FILE *f = fopen(vv_test_path("mirror.obj"), "w");
    REQUIRE(f != NULL);
    fputs("v -20 -60 -60\nv -20 124 -60\nv -20 124 124\nv -20 -60 124\nf 1 2 3\nf 1 3 4\n", f);
    fclose(f);
    char doc[4096];
    const char *head = "{\"background\": [0.2, 0.3, 0.4], \"volumes\": [{\"store\": \"%s\", "
                       "\"tf\": \"ct-soft\"}]";
    char h2[4600];
    snprintf(h2, sizeof h2, head, phantom_path);
    snprintf(doc, sizeof doc,
             "%s, \"meshes\": [{\"file\": \"mirror.obj\", \"color\": [1, 0, 1], "
             "\"reflectance\": 1}]}",
             h2);
    vv_world_file *wm = calloc(1, sizeof *wm), *wp = calloc(1, sizeof *wp);
    REQUIRE_OK(open_world_text(wm, "mirror.world.json", doc, &e), &e);
    snprintf(doc, sizeof doc, "%s}", h2);
    REQUIRE_OK(open_world_text(wp, "plain.world.json", doc, &e), &e);
    vv_render_settings s;
    settings(&s);
    vv_view a = {.width = 80,
                 .height = 80,
                 .fov_deg = 60,
                 .eye = {-5, 32, 32},
                 .center = {-50, 32, 32},
                 .up = {0, 0, 1}};
    vv_view b = {.width = 80,
                 .height = 80,
                 .fov_deg = 60,
                 .eye = {-35, 32, 32},
                 .center = {10, 32, 32},
                 .up = {0, 0, 1}};
    vv_image ia = {0}, ib = {0}, ra = {0}, flip = {0}, off = {0};
    REQUIRE_OK(draw(&wm->world, &a, &s, &ia), &e);
    REQUIRE_OK(draw(&wp->world, &b, &s, &ib), &e);
    REQUIRE_OK(vv_render_reference(&ra, &wm->world, &a, &s, &e), &e);
    CHECK_SHOWN(&ib);
    /* B flipped left to right and composited over the background, as the mirror shows it. */
    flip.width = flip.height = 80;
    flip.rgba = malloc(80 * 80 * 4 * sizeof(float));
    const double *bg = wm->world.background;
    double shown = 0;
    for (int y = 0; y < 80; y++)
        for (int x = 0; x < 80; x++) {
            const float *q = ib.rgba + 4 * ((size_t)y * 80 + (79 - x));
            float *o = flip.rgba + 4 * ((size_t)y * 80 + x);
            for (int k = 0; k < 3; k++)
                o[k] = q[k] + (1 - q[3]) * (float)bg[k];
            o[3] = 1;
            shown += q[3] > 0.05f;
        }
    double pm = vv_image_psnr(&ia, &flip, bg), pr = vv_image_psnr(&ia, &ra, bg);
    printf("mirror: %.0f pixels of the phantom seen; %.1f dB against the mirrored camera, "
           "%.1f dB against the CPU reference\n",
           shown, pm, pr);
    CHECK(shown > 400);
    CHECK(pm >= 35);
    CHECK(pr >= 40);
    /* With no bounces the mirror is black: its (1 - reflectance) share only. */
    s.bounces = 0;
    REQUIRE_OK(draw(&wm->world, &a, &s, &off), &e);
    double lum = 0;
    for (int i = 0; i < 80 * 80; i++)
        lum += off.rgba[4 * i] + off.rgba[4 * i + 1] + off.rgba[4 * i + 2];
    printf("mirror: mean brightness %.4f with no bounces\n", lum / (80 * 80 * 3));
    CHECK(lum / (80 * 80 * 3) < 1e-3);
    vv_image_free(&ia);
    vv_image_free(&ib);
    vv_image_free(&ra);
    vv_image_free(&flip);
    vv_image_free(&off);
    vv_world_file_free(wm);
    vv_world_file_free(wp);
    free(wm);
    free(wp);
}

/* The phantom, a mesh ball and a mirror sphere under LIGHTS (JSON list), traced. */
static int scene(vv_world_file *wf, const char *name, const char *lights, vv_error *e)
{
    char doc[8192];
    snprintf(doc, sizeof doc,
             "{\"background\": [0.1, 0.1, 0.15], \"lights\": %s, \"volumes\": [{\"store\": "
             "\"%s\", \"tf\": \"ct-soft\"}], \"surfaces\": [{\"shape\": {\"sphere\": {\"center\": "
             "[100, 32, 32], \"radius\": 24}}, \"color\": [0.8, 0.8, 0.8], \"reflectance\": 0.7, "
             "\"bounds\": {\"min\": [75, 7, 7], \"max\": [125, 57, 57]}}], \"meshes\": "
             "[{\"file\": \"ball.obj\", \"color\": [0.3, 0.8, 0.4]}]}",
             lights, phantom_path);
    return open_world_text(wf, name, doc, e);
}

/* The scene's camera: from the front left, a little above, 96 x 72. */
static vv_view scene_view(const vv_world *w)
{
    vv_view v = {.width = 96, .height = 72, .fov_deg = 30};
    double lo[3], hi[3];
    vv_world_box(w, lo, hi);
    vv_view_orbit(&v, lo, hi, -25, 20, 1.2);
    return v;
}

static void write_octahedron_ball(const char *path)
{
    /* A coarse ball (an octahedron subdivided twice, 128 triangles) at (32, 32, 90). */
    FILE *f = fopen(path, "w");
    REQUIRE(f != NULL);
    const double c[3] = {32, 32, 88}, r = 14;
    static const double P[6][3] = {{1, 0, 0},  {-1, 0, 0}, {0, 1, 0},
                                   {0, -1, 0}, {0, 0, 1},  {0, 0, -1}};
    static const int F[8][3] = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4},
                                {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
    int nv = 0;
    for (int t = 0; t < 8; t++) {
        const int N = 4;
        for (int i = 0; i < N; i++)
            for (int j = 0; j < N - i; j++)
                for (int up = 0; up < 2; up++) {
                    if (up && j == N - i - 1)
                        continue;
                    int u[3][2] = {{i, j}, {i + 1, j}, {i, j + 1}};
                    if (up) {
                        int w[3][2] = {{i + 1, j}, {i + 1, j + 1}, {i, j + 1}};
                        memcpy(u, w, sizeof u);
                    }
                    for (int k = 0; k < 3; k++) {
                        double a = (double)u[k][0] / N, b = (double)u[k][1] / N, q[3], l = 0;
                        for (int x = 0; x < 3; x++) {
                            q[x] =
                                P[F[t][0]][x] * (1 - a - b) + P[F[t][1]][x] * a + P[F[t][2]][x] * b;
                            l += q[x] * q[x];
                        }
                        l = sqrt(l);
                        fprintf(f, "v %.6f %.6f %.6f\n", c[0] + r * q[0] / l, c[1] + r * q[1] / l,
                                c[2] + r * q[2] / l);
                    }
                    fprintf(f, "f %d %d %d\n", nv + 1, nv + 2, nv + 3);
                    nv += 3;
                }
    }
    fclose(f);
}

static double max_diff(const vv_image *a, const vv_image *b, const vv_image *c, const vv_image *z,
                       double *peak)
{
    double m = 0;
    *peak = 0;
    for (size_t i = 0; i < (size_t)a->width * a->height; i++)
        for (int k = 0; k < 3; k++) {
            size_t j = 4 * i + k;
            double d = fabs((double)a->rgba[j] - b->rgba[j] - c->rgba[j] + z->rgba[j]);
            m = d > m ? d : m;
            *peak = fmax(*peak, fabs((double)b->rgba[j] - z->rgba[j]));
        }
    return m;
}

/* Two lights with shadows: the image of both, less the ambient-only image, is the sum of
 * each light's share; against the CPU reference. */
static void lights_add(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_phantom(&e), &e);
    write_octahedron_ball(vv_test_path("ball.obj"));
    const char *L1 = "{\"type\": \"directional\", \"direction\": [0.3, -1, 0.5], \"color\": [1, "
                     "0.9, 0.8]}";
    const char *L2 = "{\"type\": \"point\", \"position\": [40, 10, 140], \"color\": [0.4, 0.6, "
                     "1], \"intensity\": 1.5, \"attenuation\": [1, 0.002, 0]}";
    char l1[512], l2[512], l12[1024];
    snprintf(l1, sizeof l1, "[%s]", L1);
    snprintf(l2, sizeof l2, "[%s]", L2);
    snprintf(l12, sizeof l12, "[%s, %s]", L1, L2);
    const char *l0 = "[{\"type\": \"directional\", \"direction\": [0.3, -1, 0.5], \"color\": [0, "
                     "0, 0]}]";
    vv_world_file *w[4];
    const char *ls[4] = {l12, l1, l2, l0};
    for (int k = 0; k < 4; k++) {
        w[k] = calloc(1, sizeof *w[k]);
        char name[32];
        snprintf(name, sizeof name, "l%d.world.json", k);
        REQUIRE_OK(scene(w[k], name, ls[k], &e), &e);
    }
    vv_render_settings s;
    settings(&s);
    s.bounces = 1;
    vv_view v = scene_view(&w[0]->world);
    vv_image im[4] = {{0}}, ref = {0};
    for (int k = 0; k < 4; k++)
        REQUIRE_OK(draw(&w[k]->world, &v, &s, &im[k]), &e);
    CHECK_SHOWN(&im[0]);
    double peak1, peak2;
    double d = max_diff(&im[0], &im[1], &im[2], &im[3], &peak1);
    (void)max_diff(&im[0], &im[2], &im[1], &im[3], &peak2);
    REQUIRE_OK(vv_render_reference(&ref, &w[0]->world, &v, &s, &e), &e);
    CHECK_SHOWN(&ref);
    double pr = vv_image_psnr(&im[0], &ref, w[0]->world.background);
    printf("two lights: |I12 - I1 - I2 + I0| at most %.2e (each light adds up to %.3f and "
           "%.3f); %.1f dB against the CPU reference\n",
           d, peak1, peak2, pr);
    CHECK(peak1 > 0.1 && peak2 > 0.1);
    CHECK(d < 2e-3);
    CHECK(pr >= 40);
    /* The phantom's shadow and reflection on the sphere: the sphere's pixels change with
     * shadows off and with no bounces. */
    vv_image ns = {0}, nb = {0};
    s.shadows = 0;
    REQUIRE_OK(draw(&w[0]->world, &v, &s, &ns), &e);
    s.shadows = 1;
    s.bounces = 0;
    REQUIRE_OK(draw(&w[0]->world, &v, &s, &nb), &e);
    double ds = 0, db = 0;
    for (size_t i = 0; i < (size_t)96 * 72 * 4; i++) {
        ds = fmax(ds, fabs(im[0].rgba[i] - ns.rgba[i]));
        db = fmax(db, fabs(im[0].rgba[i] - nb.rgba[i]));
    }
    printf("two lights: shadows change pixels by up to %.3f, reflections by up to %.3f\n", ds, db);
    CHECK(ds > 0.1 && db > 0.1);
    for (int k = 0; k < 4; k++) {
        vv_image_free(&im[k]);
        vv_world_file_free(w[k]);
        free(w[k]);
    }
    vv_image_free(&ref);
    vv_image_free(&ns);
    vv_image_free(&nb);
}

/* The traced scene with an atlas too small for level 0 (coarser data for every ray, primary
 * and secondary) against the in-core image, beside the ray caster's own out-of-core error in
 * the same cache. */
static void out_of_core(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_phantom(&e), &e);
    write_octahedron_ball(vv_test_path("ball.obj"));
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE_OK(scene(wf, "ooc.world.json",
                     "[{\"type\": \"directional\", \"direction\": [0.3, -1, 0.5]}]", &e),
               &e);
    vv_render_settings s;
    settings(&s);
    vv_view v = scene_view(&wf->world);
    vv_renderer_desc big = {.gpu_index = -1},
                     small = {.gpu_index = -1, .gpu_cache_bytes = 24 * 18 * 18 * 18 * 2};
    vv_image in = {0}, ooc = {0}, cin = {0}, cooc = {0};
    vv_frame_stats st;
    REQUIRE_OK(draw_with(&wf->world, &v, &s, &big, &in, NULL), &e);
    REQUIRE_OK(draw_with(&wf->world, &v, &s, &small, &ooc, &st), &e);
    int coarse = st.coarsest_level;
    double pe = st.pixel_error;
    s.trace = 0;
    REQUIRE_OK(draw_with(&wf->world, &v, &s, &big, &cin, NULL), &e);
    REQUIRE_OK(draw_with(&wf->world, &v, &s, &small, &cooc, NULL), &e);
    CHECK_SHOWN(&in);
    CHECK_SHOWN(&ooc);
    double pt = vv_image_psnr(&in, &ooc, wf->world.background);
    double pc = vv_image_psnr(&cin, &cooc, wf->world.background);
    printf("out of core: levels up to %d (pixel error %.2f); traced %.1f dB against in-core, "
           "the caster %.1f dB\n",
           coarse, pe, pt, pc);
    CHECK(coarse > 0);
    CHECK(pt >= 25);
    CHECK(pt >= pc - 3);
    vv_image_free(&in);
    vv_image_free(&ooc);
    vv_image_free(&cin);
    vv_image_free(&cooc);
    vv_world_file_free(wf);
    free(wf);
}

/* A world of three volumes (two overlapping) beside a mirror sphere, two lights with
 * shadows: against the CPU reference; the reflected rays reach every volume. */
static void many_volumes(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_phantom(&e), &e);
    char doc[8192];
    snprintf(doc, sizeof doc,
             "{\"background\": [0.1, 0.1, 0.15], \"lights\": [{\"type\": \"directional\", "
             "\"direction\": [0.3, -1, 0.5]}, {\"type\": \"point\", \"position\": [40, -80, "
             "120], \"color\": [0.5, 0.6, 1]}], \"volumes\": [{\"store\": \"%s\", \"tf\": "
             "\"ct-soft\"}, {\"store\": \"%s\", \"tf\": \"ct-bone\", \"transform\": "
             "{\"translate\": [30, 20, 0]}}, {\"store\": \"%s\", \"tf\": \"ct-bone\", "
             "\"transform\": {\"translate\": [0, 0, 80]}}], \"surfaces\": [{\"shape\": "
             "{\"sphere\": {\"center\": [130, 32, 40], \"radius\": 26}}, \"reflectance\": "
             "0.8, \"bounds\": {\"min\": [103, 5, 13], \"max\": [157, 59, 67]}}]}",
             phantom_path, phantom_path, phantom_path);
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE_OK(open_world_text(wf, "many.world.json", doc, &e), &e);
    vv_render_settings s;
    settings(&s);
    vv_view v = scene_view(&wf->world);
    vv_image img = {0}, ref = {0}, flat = {0};
    REQUIRE_OK(draw(&wf->world, &v, &s, &img), &e);
    REQUIRE_OK(vv_render_reference(&ref, &wf->world, &v, &s, &e), &e);
    s.bounces = 0;
    REQUIRE_OK(draw(&wf->world, &v, &s, &flat), &e);
    CHECK_SHOWN(&img);
    CHECK_SHOWN(&ref);
    double pr = vv_image_psnr(&img, &ref, wf->world.background);
    double pb = vv_image_psnr(&img, &flat, wf->world.background);
    printf("three volumes and a mirror: %.1f dB against the CPU reference; %.1f dB against the "
           "image without reflections\n",
           pr, pb);
    CHECK(pr >= 40);
    CHECK(pb < 35);
    vv_image_free(&img);
    vv_image_free(&ref);
    vv_image_free(&flat);
    vv_world_file_free(wf);
    free(wf);
}

/* Picking: along a pixel's ray the nearest of a volume (where its opacity reaches one half),
 * a surface and a mesh; their world points against the analytic ones. */
static void pick(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_phantom(&e), &e);
    write_octahedron_ball(vv_test_path("ball.obj")); /* centre (32, 32, 88), radius 14 */
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE_OK(scene(wf, "pick.world.json", "[]", &e), &e);
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1};
    REQUIRE_OK(vv_renderer_create(&r, &wf->world, &rd, &e), &e);
    /* Looking down -z through the ball's centre, then through the mirror sphere's (centre
     * (100, 32, 32), radius 24), then at the phantom from the side, then past everything. */
    vv_view v = {.width = 64,
                 .height = 64,
                 .ortho = 1,
                 .ortho_height = 64,
                 .eye = {32, 32, 300},
                 .center = {32, 32, 0},
                 .up = {0, 1, 0}};
    vv_pick pk;
    REQUIRE_OK(vv_renderer_pick(r, &v, 32, 32, 0.5, &pk, &e), &e);
    printf("pick: mesh %d at (%.2f, %.2f, %.2f)\n", pk.index, pk.world[0], pk.world[1],
           pk.world[2]);
    CHECK_EQ(pk.kind, VV_PICK_MESH);
    CHECK_EQ(pk.index, 0);
    CHECK(fabs(pk.world[2] - (88 + 14)) < 0.5); /* the ball's top (a coarse mesh: within 0.5) */
    v.eye[0] = v.center[0] = 100;
    REQUIRE_OK(vv_renderer_pick(r, &v, 32, 32, 0.5, &pk, &e), &e);
    printf("pick: surface %d at (%.3f, %.3f, %.3f)\n", pk.index, pk.world[0], pk.world[1],
           pk.world[2]);
    CHECK_EQ(pk.kind, VV_PICK_SURFACE);
    double dx = pk.world[0] - 100, dy = pk.world[1] - 32; /* the pixel's centre */
    CHECK(fabs(pk.world[2] - (32 + sqrt(24 * 24 - dx * dx - dy * dy))) < 0.01);
    vv_view side = {.width = 64,
                    .height = 64,
                    .ortho = 1,
                    .ortho_height = 64,
                    .eye = {32, -300, 32},
                    .center = {32, 32, 32},
                    .up = {0, 0, 1}};
    REQUIRE_OK(vv_renderer_pick(r, &side, 32, 32, 0.5, &pk, &e), &e);
    printf("pick: volume %d at voxel (%lld, %lld, %lld), value %.0f, world y %.2f\n", pk.index,
           (long long)pk.voxel[0], (long long)pk.voxel[1], (long long)pk.voxel[2], pk.value,
           pk.world[1]);
    CHECK_EQ(pk.kind, VV_PICK_VOLUME);
    CHECK(pk.world[1] > 0 && pk.world[1] < 32 && pk.value > 0);
    CHECK(pk.voxel[1] == (int64_t)floor(pk.world[1]));
    REQUIRE_OK(vv_renderer_pick(r, &side, 0, 0, 0.5, &pk, &e), &e);
    CHECK_EQ(pk.kind, VV_PICK_NONE);
    CHECK(vv_renderer_pick(r, &side, 64, 0, 0.5, &pk, &e) == VV_EINVAL);
    vv_renderer_destroy(r);
    vv_world_file_free(wf);
    free(wf);
}

/* Modes the tracer does not draw, refused with a clear message. */
static void refusals(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_phantom(&e), &e);
    vv_world_file *wf = calloc(1, sizeof *wf);
    char doc[4600];
    snprintf(doc, sizeof doc, "{\"volumes\": [{\"store\": \"%s\"}]}", phantom_path);
    REQUIRE_OK(open_world_text(wf, "r.world.json", doc, &e), &e);
    vv_render_settings s;
    settings(&s);
    s.mode = VV_MODE_MIP;
    vv_view v = {.width = 16, .height = 16, .fov_deg = 30};
    double lo[3] = {0, 0, 0}, hi[3] = {64, 64, 64};
    vv_view_orbit(&v, lo, hi, 0, 0, 2);
    vv_image img = {0};
    CHECK_EQ(vv_render_reference(&img, &wf->world, &v, &s, &e), VV_EINVAL);
    CHECK(strstr(e.msg, "dvr or iso") != NULL);
    vv_world_file_free(wf);
    static const char *bad[] = {
        "{\"volumes\": [{\"store\": \"x.vv\"}], \"render\": \"raytrace\"}",
        "{\"volumes\": [{\"store\": \"x.vv\"}], \"trace\": {\"bounces\": 9}}",
        "{\"volumes\": [{\"store\": \"x.vv\"}], \"trace\": {\"bounce\": 1}}",
        ("{\"volumes\": [{\"store\": \"x.vv\"}], \"surfaces\": [{\"shape\": {\"sphere\": "
         "{\"center\": [0, 0, 0], \"radius\": 1}}, \"reflectance\": 2}]}"),
    };
    static const char *field[] = {"render", "trace.bounces", "trace.bounce", "reflectance"};
    for (int i = 0; i < 4; i++) {
        vv_error pe = {0};
        CHECK(vv_world_parse(wf, bad[i], strlen(bad[i]), "bad.world.json", &pe) != VV_OK);
        printf("refused: %s\n", pe.msg);
        CHECK(strstr(pe.msg, field[i]) != NULL);
    }
    free(wf);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"shadow_shape", shadow_shape}, {"mirror", mirror},     {"lights_add", lights_add},
        {"out_of_core", out_of_core},   {"refusals", refusals}, {"pick", pick},
        {"many_volumes", many_volumes},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
