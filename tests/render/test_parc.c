/* render/: PARC (polygon assisted ray casting) against brute-force ray casting, for every
 * level, cameras outside and inside the object, perspective and orthographic; light-field
 * projector rays and the display stream. */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>

#include "render_private.h"
#include "vv_datasets.h"
#include "vv_preprocess.h"
#include "vv_render.h"

#define PARC_MIN_PSNR 45.0

/* The phantom at n^3 in bricks of B, ingested into NAME.vv under the test folder. */
static int make_phantom(const char *name, uint64_t n, uint32_t B, char *store, size_t cap,
                        vv_error *e)
{
    char prefix[4200], in[4300];
    snprintf(prefix, sizeof prefix, "%s", vv_test_path(name));
    vv_phantom_desc pd = {.dims = {n, n, n}, .seed = 7, .prefix = prefix, .quiet = 1};
    int rc = vv_phantom_write(&pd, e);
    if (rc != VV_OK)
        return rc;
    snprintf(in, sizeof in, "%s.nhdr", prefix);
    snprintf(store, cap, "%s.vv", prefix);
    vv_ingest_desc d = {0};
    d.scalar.path = in;
    d.out = store;
    d.brick = B;
    d.quiet = 1;
    vv_ingest_report rep;
    return vv_ingest_run(&d, &rep, e);
}

typedef struct scene {
    vv_store *s;
    vv_tf *tf;
    vv_world w;
    double lo[3], hi[3];
    vv_renderer *r;
} scene;

static int scene_open(scene *sc, const char *store, const char *tf, vv_error *e)
{
    memset(sc, 0, sizeof *sc);
    int rc = vv_store_open(&sc->s, store, VV_STORE_RDONLY, 0, e);
    if (rc == VV_OK)
        rc = vv_tf_load(&sc->tf, tf, vv_store_meta_get(sc->s), NULL, e);
    if (rc != VV_OK)
        return rc;
    vv_world_single(&sc->w, sc->s, sc->tf);
    vv_world_volume_box(&sc->w, 0, sc->lo, sc->hi);
    vv_renderer_desc rd = {.gpu_index = -1};
    return vv_renderer_create(&sc->r, &sc->w, &rd, e);
}

static void scene_close(scene *sc)
{
    vv_renderer_destroy(sc->r);
    vv_tf_destroy(sc->tf);
    vv_store_close(sc->s);
}

static int draw(scene *sc, const vv_view *v, const vv_render_settings *s, vv_image *img,
                vv_frame_stats *st)
{
    vv_error e = {0};
    int rc = vv_renderer_converge(sc->r, v, s, 60, img, st, &e);
    if (rc != VV_OK)
        fprintf(stderr, "render: %s\n", e.msg);
    return rc;
}

static void cameras(const scene *sc, vv_view v[3])
{
    for (int i = 0; i < 3; i++) {
        memset(&v[i], 0, sizeof v[i]);
        v[i].width = v[i].height = 96;
        v[i].fov_deg = 30;
    }
    vv_view_orbit(&v[0], sc->lo, sc->hi, 35, 25, 1.6);
    /* Inside the head, in the brain (a non-empty region under the TF). */
    for (int a = 0; a < 3; a++)
        v[1].eye[a] = v[1].center[a] = 0.5 * (sc->lo[a] + sc->hi[a]);
    v[1].eye[1] = sc->lo[1] + 0.38 * (sc->hi[1] - sc->lo[1]);
    v[1].center[1] = sc->hi[1];
    v[1].up[2] = 1;
    v[1].fov_deg = 70;
    v[2].ortho = 1;
    vv_view_orbit(&v[2], sc->lo, sc->hi, 120, -15, 2.0);
}

static void parc_levels(void)
{
    vv_error e = {0};
    char store[4400];
    /* 128^3 in bricks of 16: levels 0..3 are octree nodes, 4..7 cells inside the bricks. */
    REQUIRE_OK(make_phantom("parc", 128, 16, store, sizeof store, &e), &e);
    scene sc;
    REQUIRE_OK(scene_open(&sc, store, "ct-soft", &e), &e);
    vv_view v[3];
    cameras(&sc, v);
    static const char *cam_names[] = {"outside", "inside", "ortho"};
    for (int c = 0; c < 3; c++) {
        vv_render_settings s;
        vv_render_settings_default(&s);
        s.pixel_error = 0;
        s.brute = 1;
        vv_image brute = {0};
        vv_frame_stats bst;
        CHECK_EQ(draw(&sc, &v[c], &s, &brute, &bst), VV_OK);
        CHECK(bst.converged);
        uint64_t prev = bst.samples;
        for (int l = 0; l <= 7; l++) {
            s.parc = l;
            vv_image img = {0};
            vv_frame_stats st;
            CHECK_EQ(draw(&sc, &v[c], &s, &img, &st), VV_OK);
            CHECK_SHOWN(&img);
            CHECK_SHOWN(&brute);
            double p = vv_image_psnr(&img, &brute, sc.w.background);
            printf("%s level %d: %d boxes, %llu samples (brute %llu), PSNR %.1f dB\n",
                   cam_names[c], l, st.parc_boxes, (unsigned long long)st.samples,
                   (unsigned long long)bst.samples, p);
            CHECK_EQ(st.parc_level, l);
            CHECK(p >= PARC_MIN_PSNR);
            /* Rays outside the cells are never cast, and a finer level's cells lie inside
             * the coarser one's: no level samples more than the one before. */
            CHECK(st.samples <= prev);
            prev = st.samples;
            if (p < PARC_MIN_PSNR) {
                char a[64];
                snprintf(a, sizeof a, "parc-%s-%d.png", cam_names[c], l);
                vv_image_write_png(&img, sc.w.background, vv_test_path(a), NULL);
                snprintf(a, sizeof a, "brute-%s.png", cam_names[c]);
                vv_image_write_png(&brute, sc.w.background, vv_test_path(a), NULL);
            }
            vv_image_free(&img);
        }
        /* Seen from outside, the finest cells save most of the brute-force samples. */
        if (c != 1)
            CHECK(prev < bst.samples / 2);
        /* PARC over the rope-octree caster (which skips empty nodes itself) draws the same. */
        vv_render_settings r;
        vv_render_settings_default(&r);
        r.pixel_error = 0;
        vv_image rope = {0}, rp = {0};
        vv_frame_stats st;
        CHECK_EQ(draw(&sc, &v[c], &r, &rope, &st), VV_OK);
        r.parc = 5;
        CHECK_EQ(draw(&sc, &v[c], &r, &rp, &st), VV_OK);
        CHECK_SHOWN(&rp);
        CHECK_SHOWN(&rope);
        double p = vv_image_psnr(&rp, &rope, sc.w.background);
        printf("%s rope caster with PARC level 5: PSNR %.1f dB\n", cam_names[c], p);
        CHECK(p >= PARC_MIN_PSNR);
        /* The brute-force image is the reference renderer's. */
        vv_image ref = {0};
        REQUIRE_OK(vv_render_reference(&ref, &sc.w, &v[c], &s, &e), &e);
        CHECK_SHOWN(&ref);
        CHECK_SHOWN(&brute);
        p = vv_image_psnr(&ref, &brute, sc.w.background);
        printf("%s brute force against the CPU reference: PSNR %.1f dB\n", cam_names[c], p);
        CHECK(p >= 40.0);
        vv_image_free(&ref);
        vv_image_free(&rope);
        vv_image_free(&rp);
        vv_image_free(&brute);
    }
    scene_close(&sc);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"parc_levels", parc_levels},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
