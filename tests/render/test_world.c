/* render/: worlds of several volumes (VolVis). Two copies side by side render as the single
 * store's image twice; a rotated volume as the unrotated one from the rotated camera;
 * overlaps resolve by priority or blend; cuts halve the silhouette and the bricks loaded;
 * worlds against the CPU reference (every mode and label mode in a world of three volumes); a
 * volume placed by its scan's oblique transform. */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>

#include "label_store.h"
#include "phantom_store.h"
#include "render_private.h"
#include "vv_datasets.h"
#include "vv_preprocess.h"
#include "vv_render.h"

static char store_path[4400];

/* The 64^3 phantom in bricks of 16, once per case. */
static int make_store(vv_error *e)
{
    return phantom_store_make(store_path, sizeof store_path, e);
}

/* The case's store, and a TF preset for it. */
static int open_store(vv_store **s, vv_tf **tf, const char *preset, vv_error *e)
{
    int rc = make_store(e);
    if (rc == VV_OK)
        rc = vv_store_open(s, store_path, VV_STORE_RDONLY, 0, e);
    if (rc == VV_OK)
        rc = vv_tf_load(tf, preset, vv_store_meta_get(*s), NULL, e);
    return rc;
}

static int top_levels; /* levels loaded before the first frame (0: the default) */

static int draw(const vv_world *w, const vv_view *v, const vv_render_settings *s, vv_image *img,
                vv_frame_stats *st, uint64_t *loads)
{
    vv_error e = {0};
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1, .top_levels = top_levels};
    if (vv_renderer_create(&r, w, &rd, &e) != VV_OK) {
        fprintf(stderr, "renderer: %s\n", e.msg);
        return -1;
    }
    vv_frame_stats tmp;
    int rc = vv_renderer_converge(r, v, s, 60, img, st ? st : &tmp, &e);
    if (rc != VV_OK)
        fprintf(stderr, "render: %s\n", e.msg);
    if (loads)
        *loads = vv_renderer_loads(r);
    vv_renderer_destroy(r);
    return rc;
}

static void settings(vv_render_settings *s)
{
    vv_render_settings_default(s);
    s->pixel_error = 0;
    s->jitter = 0;
}

static void front_ortho(vv_view *v, int w, int h, double cx, double cz, double height)
{
    memset(v, 0, sizeof *v);
    v->width = w;
    v->height = h;
    v->ortho = 1;
    v->ortho_height = height;
    v->eye[0] = v->center[0] = cx;
    v->eye[2] = v->center[2] = cz;
    v->eye[1] = -200;
    v->center[1] = 32;
    v->up[2] = 1;
}

/* Columns x0 .. x0 + w - 1 of img as an image. */
static void crop(const vv_image *img, int x0, int w, vv_image *out)
{
    out->width = w;
    out->height = img->height;
    out->rgba = malloc((size_t)w * img->height * 4 * sizeof(float));
    for (int y = 0; y < img->height; y++)
        memcpy(out->rgba + (size_t)y * w * 4, img->rgba + ((size_t)y * img->width + x0) * 4,
               (size_t)w * 4 * sizeof(float));
}

static void side_by_side(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf;
    REQUIRE_OK(open_store(&s, &tf, "ct-soft", &e), &e);
    vv_world one, two;
    vv_world_single(&one, s, tf);
    vv_world_single(&two, s, tf);
    two.volume_count = 2;
    two.volumes[1] = two.volumes[0];
    const double D = 80; /* the second copy 80 units to the right */
    two.volumes[1].translate[0] = D;
    vv_render_settings st;
    settings(&st);
    /* One 160x80 image over both, and 80x80 images of the single store at each half. */
    vv_view both, left, right;
    const double cx = (0 + D + 64) / 2.0;
    front_ortho(&both, 160, 80, cx, 32, D);
    front_ortho(&left, 80, 80, cx - D / 2, 32, D);
    front_ortho(&right, 80, 80, cx + D / 2 - D, 32, D);
    vv_image img2 = {0}, imgl = {0}, imgr = {0}, ref2 = {0};
    vv_frame_stats fs;
    REQUIRE_OK(draw(&two, &both, &st, &img2, &fs, NULL), &e);
    CHECK(fs.converged);
    REQUIRE_OK(draw(&one, &left, &st, &imgl, NULL, NULL), &e);
    REQUIRE_OK(draw(&one, &right, &st, &imgr, NULL, NULL), &e);
    vv_image a = {0}, b = {0};
    crop(&img2, 0, 80, &a);
    crop(&img2, 80, 80, &b);
    CHECK_SHOWN(&a);
    CHECK_SHOWN(&imgl);
    CHECK_SHOWN(&b);
    CHECK_SHOWN(&imgr);
    double pl = vv_image_psnr(&a, &imgl, one.background),
           pr = vv_image_psnr(&b, &imgr, one.background);
    REQUIRE_OK(vv_render_reference(&ref2, &two, &both, &st, &e), &e);
    CHECK_SHOWN(&img2);
    CHECK_SHOWN(&ref2);
    double pref = vv_image_psnr(&img2, &ref2, one.background);
    printf("two copies: left half %.1f dB, right half %.1f dB against the single store; "
           "the world against the CPU reference %.1f dB\n", pl, pr, pref);
    CHECK(pl >= 40 && pr >= 40);
    CHECK(pref >= 40);
    if (getenv("VV_TEST_KEEP")) {
        vv_image_write_png(&img2, one.background, vv_test_path("two.png"), NULL);
        vv_image_write_png(&imgl, one.background, vv_test_path("left.png"), NULL);
    }
    vv_image_free(&a);
    vv_image_free(&b);
    vv_image_free(&img2);
    vv_image_free(&imgl);
    vv_image_free(&imgr);
    vv_image_free(&ref2);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

/* Rotation about z by deg through point c: a row-major 4x4. */
static void rot_z(double m[16], double deg, const double c[3])
{
    double a = deg * M_PI / 180, cs = cos(a), sn = sin(a);
    memset(m, 0, 16 * sizeof *m);
    m[0] = cs;
    m[1] = -sn;
    m[4] = sn;
    m[5] = cs;
    m[10] = 1;
    m[15] = 1;
    m[3] = c[0] - (cs * c[0] - sn * c[1]);
    m[7] = c[1] - (sn * c[0] + cs * c[1]);
}

/* p = m (p, 1) for a row-major 4 x 4 affine m; with dir set, the linear part only. */
static void xform(const double m[16], double p[3], int dir)
{
    double q[3];
    for (int i = 0; i < 3; i++)
        q[i] = m[4 * i] * p[0] + m[4 * i + 1] * p[1] + m[4 * i + 2] * p[2] +
               (dir ? 0 : m[4 * i + 3]);
    memcpy(p, q, sizeof q);
}

static void rotated(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf;
    REQUIRE_OK(open_store(&s, &tf, "ct-bone", &e), &e);
    vv_world w0, w1;
    vv_world_single(&w0, s, tf);
    vv_world_single(&w1, s, tf);
    double c[3] = {32, 32, 32};
    rot_z(w1.volumes[0].matrix, 90, c);
    vv_render_settings st;
    settings(&st);
    double lo[3], hi[3];
    vv_world_volume_box(&w0, 0, lo, hi);
    vv_view v0 = {.width = 96, .height = 96, .fov_deg = 30}, v1;
    vv_view_orbit(&v0, lo, hi, 30, 25, 1.7);
    /* The camera turned with the volume: eye and up rotated about the same axis. */
    v1 = v0;
    double m[16];
    rot_z(m, 90, c);
    xform(m, v1.eye, 0);
    xform(m, v1.center, 0);
    vv_image a = {0}, b = {0}, ref = {0};
    REQUIRE_OK(draw(&w0, &v0, &st, &a, NULL, NULL), &e);
    REQUIRE_OK(draw(&w1, &v1, &st, &b, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref, &w1, &v1, &st, &e), &e);
    CHECK_SHOWN(&a);
    CHECK_SHOWN(&b);
    CHECK_SHOWN(&ref);
    double p = vv_image_psnr(&a, &b, w0.background), pr = vv_image_psnr(&b, &ref, w0.background);
    printf("rotated 90 degrees: %.1f dB against the unrotated one; %.1f dB against the CPU "
           "reference\n", p, pr);
    CHECK(p >= 40);
    CHECK(pr >= 40);
    vv_image_free(&a);
    vv_image_free(&b);
    vv_image_free(&ref);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

/* A store placed by its scan's own transform: the phantom's voxels behind an NRRD header
 * with oblique space directions and an origin, in LPS. The store keeps the transform; a
 * world without "transform" places the volume by it, turned into RAS, and renders as the
 * unplaced store from the camera moved the same way (the placement is rigid), and as the
 * CPU reference. A box written with vv_writer (its transform from vv_transform_level) and
 * ingested again lines up with the voxels it was cut from. */
static void placed_oblique(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf;
    REQUIRE_OK(open_store(&s, &tf, "ct-bone", &e), &e);
    /* A rotation of 35 degrees about (1, 1, 1) / sqrt 3, origin (-20, 10, 5). */
    double ax[3] = {1 / sqrt(3.0), 1 / sqrt(3.0), 1 / sqrt(3.0)}, a = 35 * M_PI / 180;
    double cs = cos(a), sn = sin(a), R[9];
    /* Rodrigues: R = cos I + sin [axis]x + (1 - cos) axis axis^T. */
    const double cross[9] = {0, -ax[2], ax[1], ax[2], 0, -ax[0], -ax[1], ax[0], 0};
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++)
            R[3 * i + k] = (i == k ? cs : 0) + sn * cross[3 * i + k] + (1 - cs) * ax[i] * ax[k];
    const double origin[3] = {-20, 10, 5};
    char hdr[4400], obl[4400];
    snprintf(hdr, sizeof hdr, "%s", vv_test_path("headobl.nhdr"));
    FILE *f = fopen(hdr, "w");
    REQUIRE(f != NULL);
    fprintf(f, "NRRD0004\ntype: ushort\ndimension: 3\nspace: left-posterior-superior\n"
               "sizes: 64 64 64\nspace directions:");
    for (int k = 0; k < 3; k++)
        fprintf(f, " (%.17g,%.17g,%.17g)", R[k], R[3 + k], R[6 + k]);
    fprintf(f, "\nspace origin: (%.17g,%.17g,%.17g)\nencoding: raw\nendian: little\n"
               "data file: head.raw\n",
            origin[0], origin[1], origin[2]);
    fclose(f);
    snprintf(obl, sizeof obl, "%s", vv_test_path("headobl.vv"));
    vv_ingest_desc d = {0};
    d.scalar.path = hdr;
    d.out = obl;
    d.brick = 16;
    d.quiet = 1;
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    vv_store *so;
    REQUIRE_OK(vv_store_open(&so, obl, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *mo = vv_store_meta_get(so);
    CHECK(mo->world.known && strcmp(mo->world.space, "LPS") == 0);
    for (int i = 0; i < 3; i++) {
        for (int k = 0; k < 3; k++)
            CHECK(fabs(mo->world.m[4 * i + k] - R[3 * i + k]) < 1e-12);
        CHECK(fabs(mo->world.m[4 * i + 3] - origin[i]) < 1e-12);
        CHECK(fabs(mo->spacing[i] - 1) < 1e-12);
    }
    /* The world: the oblique store without a transform, in RAS. */
    char wpath[4400], wjs[9000];
    snprintf(wpath, sizeof wpath, "%s", vv_test_path("obl.world.json"));
    snprintf(wjs, sizeof wjs, "{\"space\": \"RAS\", \"volumes\": [{\"store\": \"%s\", \"tf\": "
             "\"ct-bone\"}]}", obl);
    f = fopen(wpath, "w");
    REQUIRE(f != NULL);
    fputs(wjs, f);
    fclose(f);
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE(wf != NULL);
    REQUIRE_OK(vv_world_open_shared(wf, wpath, &so, 1, &e), &e);
    CHECK(wf->placed[0] && !wf->own_transform[0] && strcmp(wf->space, "RAS") == 0);
    /* The model: voxel (i, j, k)'s centre, (i + 1/2, ...) in volume coordinates, lands at
     * the LPS transform's point with x and y negated. */
    const double *M = wf->world.volumes[0].matrix;
    for (int t = 0; t < 4; t++) {
        double ijk[3] = {t & 1 ? 63 : 0, t & 2 ? 17 : 0, t == 3 ? 40 : 5}, v[3], want[3];
        for (int k = 0; k < 3; k++)
            v[k] = ijk[k] + 0.5;
        vv_transform_apply(&mo->world, ijk, want);
        want[0] = -want[0];
        want[1] = -want[1];
        xform(M, v, 0);
        for (int k = 0; k < 3; k++)
            CHECK(fabs(v[k] - want[k]) < 1e-9);
    }
    vv_world w0;
    vv_world_single(&w0, s, tf);
    wf->world.volumes[0].tf = tf; /* the same TF object: the images must agree */
    vv_render_settings st;
    settings(&st);
    double lo[3], hi[3];
    vv_world_volume_box(&w0, 0, lo, hi);
    vv_view v0 = {.width = 96, .height = 96, .fov_deg = 30}, v1;
    vv_view_orbit(&v0, lo, hi, 30, 25, 1.7);
    v1 = v0;
    xform(M, v1.eye, 0);
    xform(M, v1.center, 0);
    xform(M, v1.up, 1);
    vv_image im0 = {0}, im1 = {0}, ref = {0};
    REQUIRE_OK(draw(&w0, &v0, &st, &im0, NULL, NULL), &e);
    REQUIRE_OK(draw(&wf->world, &v1, &st, &im1, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref, &wf->world, &v1, &st, &e), &e);
    CHECK_SHOWN(&im0);
    CHECK_SHOWN(&im1);
    CHECK_SHOWN(&ref);
    double p = vv_image_psnr(&im0, &im1, w0.background),
           pr = vv_image_psnr(&im1, &ref, w0.background);
    printf("placed by an oblique LPS transform: %.1f dB against the unplaced store from the "
           "moved camera; %.1f dB against the CPU reference\n", p, pr);
    CHECK(p >= 40);
    CHECK(pr >= 40);
    vv_image_free(&im0);
    vv_image_free(&im1);
    vv_image_free(&ref);
    /* A box cut out with its transform lines up with the voxels it came from. */
    const uint64_t blo[3] = {10, 20, 30}, bhi[3] = {42, 44, 50};
    size_t nvox = (bhi[0] - blo[0]) * (bhi[1] - blo[1]) * (bhi[2] - blo[2]);
    uint16_t *box = malloc(nvox * sizeof *box);
    REQUIRE(box != NULL);
    REQUIRE_OK(vv_store_region_read(so, VV_CH_SCALAR, 0, blo, bhi, box, &e), &e);
    char sub[4400], subvv[4400];
    snprintf(sub, sizeof sub, "%s", vv_test_path("box.nrrd"));
    snprintf(subvv, sizeof subvv, "%s", vv_test_path("box.vv"));
    vv_writer_desc wd = {.path = sub, .type = VV_TYPE_U16, .scale = 1, .unit = "mm"};
    for (int k = 0; k < 3; k++)
        wd.dims[k] = bhi[k] - blo[k];
    vv_transform_level(&mo->world, 0, blo, &wd.world);
    vv_writer *wr;
    REQUIRE_OK(vv_writer_open(&wr, &wd, &e), &e);
    REQUIRE_OK(vv_writer_write(wr, box, nvox, &e), &e);
    REQUIRE_OK(vv_writer_close(wr, 1, &e), &e);
    d.scalar.path = sub;
    d.out = subvv;
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    vv_store *sb;
    REQUIRE_OK(vv_store_open(&sb, subvv, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *mb = vv_store_meta_get(sb);
    CHECK(mb->world.known && strcmp(mb->world.space, "LPS") == 0);
    for (int t = 0; t < 3; t++) {
        double ib[3] = {t, 2.0 * t, 3.0 * t}, io[3], pb[3], po[3];
        for (int k = 0; k < 3; k++)
            io[k] = ib[k] + (double)blo[k];
        vv_transform_apply(&mb->world, ib, pb);
        vv_transform_apply(&mo->world, io, po);
        for (int k = 0; k < 3; k++)
            CHECK(fabs(pb[k] - po[k]) < 1e-9);
    }
    free(box);
    vv_store_close(sb);
    vv_world_file_free(wf);
    free(wf);
    vv_store_close(so);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

static int make_tf(vv_tf **tf, const vv_store_meta *m, const char *rgb, vv_error *e)
{
    char js[256];
    snprintf(js, sizeof js, "{\"points\": [[1100, %s, 0], [1200, %s, 0.6], [3000, %s, 0.9]]}",
             rgb, rgb, rgb);
    return vv_tf_parse(tf, js, strlen(js), "tf", m, NULL, e);
}

static void overlap_priority(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store(&e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, store_path, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    vv_tf *red, *green;
    REQUIRE_OK(make_tf(&red, m, "1, 0, 0", &e), &e);
    REQUIRE_OK(make_tf(&green, m, "0, 1, 0", &e), &e);
    vv_world w;
    vv_world_single(&w, s, red);
    w.volume_count = 2;
    w.volumes[1] = w.volumes[0];
    w.volumes[1].tf = green;
    /* In the same place: wherever one is non-transparent, so is the other. */
    w.volumes[0].shading = w.volumes[1].shading = 0;
    vv_render_settings st;
    settings(&st);
    vv_view v;
    front_ortho(&v, 64, 64, 32, 32, 70);
    for (int equal = 0; equal < 2; equal++) {
        w.volumes[0].priority = equal ? 0 : 1;
        vv_image img = {0}, ref = {0};
        REQUIRE_OK(draw(&w, &v, &st, &img, NULL, NULL), &e);
        REQUIRE_OK(vv_render_reference(&ref, &w, &v, &st, &e), &e);
        int lit = 0, greenish = 0, both = 0;
        for (int i = 0; i < 64 * 64; i++) {
            const float *p = img.rgba + 4 * i;
            if (p[3] < 0.5f)
                continue;
            lit++;
            greenish += p[1] > 0.02f;
            both += p[0] > 0.2f && p[1] > 0.2f;
        }
        CHECK_SHOWN(&img);
        CHECK_SHOWN(&ref);
        double pr = vv_image_psnr(&img, &ref, w.background);
        printf("%s priorities: %d pixels lit, %d with green, %d with red and green; %.1f dB "
               "against the CPU reference\n", equal ? "equal" : "red above green", lit,
               greenish, both, pr);
        CHECK(lit > 500);
        CHECK(pr >= 40);
        if (!equal)
            CHECK_EQ(greenish, 0); /* the higher priority's material wins where it is */
        else
            CHECK(both > lit / 2); /* equal priorities blend */
        vv_image_free(&img);
        vv_image_free(&ref);
    }
    vv_tf_destroy(red);
    vv_tf_destroy(green);
    vv_store_close(s);
}

static void plane_cut(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf;
    REQUIRE_OK(open_store(&s, &tf, "ct-soft", &e), &e);
    vv_world w;
    vv_world_single(&w, s, tf);
    vv_render_settings st;
    settings(&st);
    vv_view v;
    front_ortho(&v, 64, 64, 32, 32, 70);
    vv_image full = {0}, cut = {0}, ref = {0};
    uint64_t lf, lc;
    top_levels = 1; /* only the root before the first frame: loads are what the view asks */
    REQUIRE_OK(draw(&w, &v, &st, &full, NULL, &lf), &e);
    /* Keep x <= 32: the plane through the middle with its normal along +x. */
    w.cut_count = 1;
    w.cuts[0] = (vv_cut){.type = VV_CUT_PLANE, .a = {32, 0, 0}, .b = {1, 0, 0}};
    REQUIRE_OK(draw(&w, &v, &st, &cut, NULL, &lc), &e);
    REQUIRE_OK(vv_render_reference(&ref, &w, &v, &st, &e), &e);
    int sf = 0, sc = 0, right = 0;
    for (int y = 0; y < 64; y++)
        for (int x = 0; x < 64; x++) {
            size_t i = ((size_t)y * 64 + x) * 4 + 3;
            sf += full.rgba[i] > 0.05f;
            sc += cut.rgba[i] > 0.05f;
            right += x >= 33 && cut.rgba[i] > 0.05f;
        }
    CHECK_SHOWN(&cut);
    CHECK_SHOWN(&ref);
    double pr = vv_image_psnr(&cut, &ref, w.background);
    printf("plane cut: silhouette %d of %d pixels (%.2f), bricks loaded %llu of %llu (%.2f), "
           "%d pixels beyond the plane; %.1f dB against the CPU reference\n", sc, sf,
           (double)sc / sf, (unsigned long long)lc, (unsigned long long)lf, (double)lc / lf,
           right, pr);
    CHECK(fabs((double)sc / sf - 0.5) < 0.05);
    CHECK(fabs((double)lc / lf - 0.5) < 0.1);
    CHECK_EQ(right, 0);
    CHECK(pr >= 40);
    top_levels = 0;
    /* Keeping the outside of a sphere and the inside of a box agree with the reference too. */
    w.cut_count = 2;
    w.cuts[0] = (vv_cut){.type = VV_CUT_SPHERE, .keep_outside = 1, .a = {20, 10, 40}, .b = {18}};
    w.cuts[1] = (vv_cut){.type = VV_CUT_BOX, .a = {4, -10, 4}, .b = {60, 70, 54}};
    vv_image img = {0}, ref2 = {0};
    REQUIRE_OK(draw(&w, &v, &st, &img, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref2, &w, &v, &st, &e), &e);
    CHECK_SHOWN(&img);
    CHECK_SHOWN(&ref2);
    pr = vv_image_psnr(&img, &ref2, w.background);
    printf("sphere (outside) and box (inside) cuts: %.1f dB against the CPU reference\n", pr);
    CHECK(pr >= 40);
    vv_image_free(&img);
    vv_image_free(&ref2);
    vv_image_free(&full);
    vv_image_free(&cut);
    vv_image_free(&ref);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

/* 16 copies, each turned and moved a little, overlapping, with cuts on some: the world ray
 * caster against the CPU reference. */
static void sixteen(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf;
    REQUIRE_OK(open_store(&s, &tf, "ct-bone", &e), &e);
    vv_world w;
    vv_world_single(&w, s, tf);
    w.volume_count = 16;
    double c[3] = {32, 32, 32};
    for (int i = 0; i < 16; i++) {
        w.volumes[i] = w.volumes[0];
        rot_z(w.volumes[i].matrix, 22.5 * i, c);
        w.volumes[i].translate[0] = 12.0 * (i % 4);
        w.volumes[i].translate[2] = 12.0 * (i / 4);
        w.volumes[i].priority = i % 3;
        if (i % 5 == 0) {
            w.volumes[i].cut_count = 1;
            w.volumes[i].cuts[0] = (vv_cut){.type = VV_CUT_PLANE, .a = {32, 32, 32}, .b = {0, -1, 0}};
        }
    }
    vv_render_settings st;
    settings(&st);
    double lo[3], hi[3];
    vv_world_box(&w, lo, hi);
    vv_view v = {.width = 80, .height = 80, .fov_deg = 30};
    vv_view_orbit(&v, lo, hi, 20, 15, 1.6);
    vv_image img = {0}, ref = {0};
    vv_frame_stats fs;
    REQUIRE_OK(draw(&w, &v, &st, &img, &fs, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref, &w, &v, &st, &e), &e);
    CHECK_SHOWN(&img);
    CHECK_SHOWN(&ref);
    double p = vv_image_psnr(&img, &ref, w.background);
    printf("16 overlapping volumes: %d leaves wanted, %d resident, %.1f ms; %.1f dB against "
           "the CPU reference\n", fs.desired, fs.resident, fs.ms_total, p);
    CHECK(fs.converged);
    CHECK(p >= 40);
    vv_image_free(&img);
    vv_image_free(&ref);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

/* A world of the phantom made invisible (a TF of zero opacity) and the given surfaces. */
static int surface_world(vv_world *w, vv_store *s, vv_tf **clear, const char *json,
                         vv_world_file *wf, vv_error *e)
{
    static const char none[] = "{\"points\": [[0, 0, 0, 0, 0], [65535, 0, 0, 0, 0]]}";
    int rc = vv_tf_parse(clear, none, sizeof none - 1, "clear", vv_store_meta_get(s), NULL, e);
    if (rc != VV_OK)
        return rc;
    /* The surfaces come from a world document; its volume is replaced by the open store. */
    char doc[4096];
    snprintf(doc, sizeof doc, "{\"volumes\": [{\"store\": \"unused.vv\"}], %s}", json);
    if ((rc = vv_world_parse(wf, doc, strlen(doc), "test.world.json", e)) != VV_OK)
        return rc;
    vv_world_single(w, s, *clear);
    w->surfaces[0] = wf->world.surfaces[0];
    w->surface_count = wf->world.surface_count;
    for (int k = 0; k < w->surface_count; k++) {
        w->surfaces[k] = wf->world.surfaces[k];
        for (int a = 0; a < 3; a++) {
            w->surfaces[k].lo[a] = 0;
            w->surfaces[k].hi[a] = 64;
        }
    }
    w->csg = wf->world.csg;
    return VV_OK;
}

static int lit(const vv_image *img, int i)
{
    return img->rgba[4 * i + 3] > 0.5f;
}

static void csg(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store(&e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, store_path, VV_STORE_RDONLY, 0, &e), &e);
    vv_tf *clear = NULL;
    vv_world w;
    vv_world_file *wf = calloc(1, sizeof *wf);
    /* A sphere minus a box (the box as six half-spaces, named and referred to). */
    const char *js =
        "\"shapes\": {\"box\": {\"intersection\": ["
        "{\"halfspace\": {\"point\": [40, 0, 0], \"normal\": [1, 0, 0]}},"
        "{\"halfspace\": {\"point\": [20, 0, 0], \"normal\": [-1, 0, 0]}},"
        "{\"halfspace\": {\"point\": [0, 60, 0], \"normal\": [0, 1, 0]}},"
        "{\"halfspace\": {\"point\": [0, 0, 0], \"normal\": [0, -1, 0]}},"
        "{\"halfspace\": {\"point\": [0, 0, 44], \"normal\": [0, 0, 1]}},"
        "{\"halfspace\": {\"point\": [0, 0, 30], \"normal\": [0, 0, -1]}}]}},"
        "\"surfaces\": [{\"name\": \"part\", \"color\": [0.9, 0.7, 0.3],"
        "\"shape\": {\"difference\": [{\"sphere\": {\"center\": [32, 32, 32], \"radius\": 22}},"
        "\"box\"]}}]";
    REQUIRE_OK(surface_world(&w, s, &clear, js, wf, &e), &e);
    vv_render_settings st;
    settings(&st);
    vv_view v = {.width = 96, .height = 96, .fov_deg = 30};
    double lo[3] = {0, 0, 0}, hi[3] = {64, 64, 64};
    vv_view_orbit(&v, lo, hi, 30, 20, 1.5);
    vv_image img = {0}, ref = {0};
    REQUIRE_OK(draw(&w, &v, &st, &img, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref, &w, &v, &st, &e), &e);
    int inter = 0, uni = 0, n = 0;
    for (int i = 0; i < 96 * 96; i++) {
        inter += lit(&img, i) && lit(&ref, i);
        uni += lit(&img, i) || lit(&ref, i);
        n += lit(&ref, i);
    }
    CHECK_SHOWN(&img);
    CHECK_SHOWN(&ref);
    double iou = uni ? (double)inter / uni : 0, p = vv_image_psnr(&img, &ref, w.background);
    /* The box takes a bite: fewer pixels than the whole sphere's disc would light. */
    printf("sphere minus box: %d pixels lit, silhouette IoU %.4f against the CPU reference, "
           "%.1f dB\n", n, iou, p);
    CHECK(n > 1000);
    CHECK(iou >= 0.99);
    CHECK(p >= 35);
    if (getenv("VV_TEST_KEEP"))
        vv_image_write_png(&img, w.background, vv_test_path("csg.png"), NULL);
    vv_image_free(&img);
    vv_image_free(&ref);
    /* A perturbation f R with R = Q^3 where Q = x - 40 >= 0 moves the surface only there. */
    vv_world_file *wf2 = calloc(1, sizeof *wf2), *wf3 = calloc(1, sizeof *wf3);
    vv_tf *c2 = NULL, *c3 = NULL;
    vv_world a, b;
    REQUIRE_OK(surface_world(&a, s, &c2,
                             "\"surfaces\": [{\"shape\": {\"sphere\": {\"center\": [32, 32, 32], "
                             "\"radius\": 20}}}]", wf2, &e), &e);
    REQUIRE_OK(surface_world(&b, s, &c3,
                             "\"surfaces\": [{\"shape\": {\"sphere\": {\"center\": [32, 32, 32], "
                             "\"radius\": 20}, \"perturb\": [{\"f\": 2.0, \"halfspace\": "
                             "{\"point\": [40, 0, 0], \"normal\": [-1, 0, 0]}}]}}]", wf3, &e), &e);
    vv_view fv;
    front_ortho(&fv, 64, 64, 32, 32, 64);
    vv_image ia = {0}, ib = {0};
    REQUIRE_OK(draw(&a, &fv, &st, &ia, NULL, NULL), &e);
    REQUIRE_OK(draw(&b, &fv, &st, &ib, NULL, NULL), &e);
    int changed = 0, changed_left = 0;
    for (int y = 0; y < 64; y++)
        for (int x = 0; x < 64; x++) {
            int i = y * 64 + x;
            int diff = lit(&ia, i) != lit(&ib, i);
            changed += diff;
            /* Column x covers world x in [x, x + 1): Q < 0 left of 40. */
            changed_left += diff && x + 1 <= 40;
        }
    printf("perturbation: %d silhouette pixels changed, %d of them where Q < 0\n", changed,
           changed_left);
    CHECK(changed > 20);
    CHECK_EQ(changed_left, 0);
    vv_image_free(&ia);
    vv_image_free(&ib);
    vv_tf_destroy(clear);
    vv_tf_destroy(c2);
    vv_tf_destroy(c3);
    vv_world_file_free(wf);
    vv_world_file_free(wf2);
    vv_world_file_free(wf3);
    free(wf);
    free(wf2);
    free(wf3);
    vv_store_close(s);
}

/* A volume bounded by a (hidden) sphere surface draws as with a sphere cut keeping its
 * inside: a shell (docs/WORLD.md). */
static void shell(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf;
    REQUIRE_OK(open_store(&s, &tf, "ct-soft", &e), &e);
    vv_tf *clear = NULL;
    vv_world w, cut;
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE_OK(surface_world(&w, s, &clear,
                             "\"surfaces\": [{\"name\": \"shell\", \"visible\": false, \"shape\": "
                             "{\"sphere\": {\"center\": [24, 20, 40], \"radius\": 26}}}]", wf, &e), &e);
    w.volumes[0].tf = tf;
    w.volumes[0].bound = 1;
    vv_world_single(&cut, s, tf);
    cut.cut_count = 1;
    cut.cuts[0] = (vv_cut){.type = VV_CUT_SPHERE, .a = {24, 20, 40}, .b = {26}};
    vv_render_settings st;
    settings(&st);
    vv_view v;
    front_ortho(&v, 64, 64, 32, 32, 70);
    vv_image a = {0}, b = {0}, ref = {0};
    REQUIRE_OK(draw(&w, &v, &st, &a, NULL, NULL), &e);
    REQUIRE_OK(draw(&cut, &v, &st, &b, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref, &w, &v, &st, &e), &e);
    CHECK_SHOWN(&a);
    CHECK_SHOWN(&b);
    CHECK_SHOWN(&ref);
    double p = vv_image_psnr(&a, &b, w.background), pr = vv_image_psnr(&a, &ref, w.background);
    printf("volume bounded by a sphere surface: %.1f dB against a sphere cut, %.1f dB against "
           "the CPU reference\n", p, pr);
    CHECK(p >= 40);
    CHECK(pr >= 40);
    vv_image_free(&a);
    vv_image_free(&b);
    vv_image_free(&ref);
    vv_tf_destroy(clear);
    vv_tf_destroy(tf);
    vv_world_file_free(wf);
    free(wf);
    vv_store_close(s);
}

/* PARC over a world: the closest near and farthest far of every volume's cells (and the
 * surfaces' bounds) bound the rays; the image is the one without PARC. */
/* Occlusion culling: an opaque volume in front of another hides it from every ray, so none
 * of the hidden volume's bricks below its root is ever read; the same world without the
 * occluder reads them. The image matches the CPU reference. */
static void occlusion(void)
{
    vv_error e = {0};
    vv_store *s;
    vv_tf *tf, *solid;
    REQUIRE_OK(open_store(&s, &tf, "ct-bone", &e), &e);
    const char *opaque = "{\"space\": \"normalized\", \"points\": [[0, 0.8, 0.7, 0.6, 1], "
                         "[1, 0.8, 0.7, 0.6, 1]]}";
    REQUIRE_OK(vv_tf_parse(&solid, opaque, strlen(opaque), "solid", vv_store_meta_get(s), NULL,
                           &e), &e);
    vv_world w;
    vv_world_single(&w, s, tf);
    /* Volume 1: the same grid, opaque everywhere, twice as wide and tall, in front. */
    w.volume_count = 2;
    w.volumes[1] = w.volumes[0];
    w.volumes[1].tf = solid;
    w.volumes[1].matrix[0] = w.volumes[1].matrix[10] = 2;
    w.volumes[1].translate[0] = w.volumes[1].translate[2] = -32;
    w.volumes[1].translate[1] = -100;
    vv_render_settings st;
    settings(&st);
    vv_view v;
    front_ortho(&v, 64, 64, 32, 32, 80);
    const vv_store_meta *m = vv_store_meta_get(s);
    int hidden_loads[2] = {0, 0};
    vv_image img[2] = {{0}};
    for (int occluded = 1; occluded >= 0; occluded--) {
        w.volumes[1].hidden = !occluded;
        vv_renderer *r;
        vv_renderer_desc rd = {.gpu_index = -1, .top_levels = 1};
        REQUIRE_OK(vv_renderer_create(&r, &w, &rd, &e), &e);
        vv_frame_stats fs;
        REQUIRE_OK(vv_renderer_converge(r, &v, &st, 60, &img[occluded], &fs, &e), &e);
        CHECK(fs.converged);
        /* Volume 0 is the first visible one: the hidden volume's bricks. */
        for (int l = 0; l + 1 < (int)m->levels; l++) {
            uint32_t g[3];
            for (int a = 0; a < 3; a++)
                g[a] = (uint32_t)((m->dims[a] + (m->brick << l) - 1) / (m->brick << l));
            for (uint32_t z = 0; z < g[2]; z++)
                for (uint32_t y = 0; y < g[1]; y++)
                    for (uint32_t x = 0; x < g[0]; x++)
                        hidden_loads[occluded] += vv_renderer_was_loaded(r, l, x, y, z);
        }
        vv_renderer_destroy(r);
    }
    printf("bricks of the far volume read below its root: %d behind the occluder, %d without\n",
           hidden_loads[1], hidden_loads[0]);
    CHECK_EQ(hidden_loads[1], 0);
    CHECK(hidden_loads[0] > 8);
    vv_image ref = {0};
    w.volumes[1].hidden = 0;
    REQUIRE_OK(vv_render_reference(&ref, &w, &v, &st, &e), &e);
    CHECK_SHOWN(&img[1]);
    CHECK_SHOWN(&ref);
    double p = vv_image_psnr(&img[1], &ref, w.background);
    printf("occluded world: %.1f dB against the CPU reference\n", p);
    CHECK(p >= 40);
    for (int i = 0; i < 2; i++)
        vv_image_free(&img[i]);
    vv_image_free(&ref);
    vv_tf_destroy(solid);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

static void parc_world(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store(&e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, store_path, VV_STORE_RDONLY, 0, &e), &e);
    vv_tf *clear = NULL, *tf;
    REQUIRE_OK(vv_tf_load(&tf, "ct-bone", vv_store_meta_get(s), NULL, &e), &e);
    vv_world w;
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE_OK(surface_world(&w, s, &clear,
                             "\"surfaces\": [{\"shape\": {\"sphere\": {\"center\": [32, 32, 32], "
                             "\"radius\": 8}}, \"color\": [0.3, 0.9, 0.4]}]", wf, &e), &e);
    w.volumes[0].tf = tf;
    w.volume_count = 2;
    w.volumes[1] = w.volumes[0];
    double c[3] = {32, 32, 32};
    rot_z(w.volumes[1].matrix, 40, c);
    w.volumes[1].translate[0] = 50;
    vv_render_settings st;
    settings(&st);
    double lo[3], hi[3];
    vv_world_box(&w, lo, hi);
    vv_view views[2] = {{.width = 96, .height = 64, .fov_deg = 30}, {.width = 96, .height = 64}};
    vv_view_orbit(&views[0], lo, hi, 25, 20, 1.6);
    views[1].ortho = 1;
    vv_view_orbit(&views[1], lo, hi, 200, -10, 2.0);
    for (int k = 0; k < 2; k++) {
        vv_image off = {0};
        vv_frame_stats fo;
        st.parc = -1;
        REQUIRE_OK(draw(&w, &views[k], &st, &off, &fo, NULL), &e);
        for (int l = 2; l <= 5; l += 3) {
            vv_image on = {0};
            vv_frame_stats fs;
            st.parc = l;
            REQUIRE_OK(draw(&w, &views[k], &st, &on, &fs, NULL), &e);
            CHECK_SHOWN(&on);
            CHECK_SHOWN(&off);
            double p = vv_image_psnr(&on, &off, w.background);
            printf("%s, PARC level %d over 2 volumes and a surface: %d boxes, %llu samples "
                   "(%llu without), %.1f dB\n", k ? "orthographic" : "perspective", l,
                   fs.parc_boxes, (unsigned long long)fs.samples,
                   (unsigned long long)fo.samples, p);
            CHECK_EQ(fs.parc_level, l);
            CHECK(p >= 45);
            CHECK(fs.samples <= fo.samples);
            vv_image_free(&on);
        }
        vv_image_free(&off);
    }
    vv_tf_destroy(clear);
    vv_tf_destroy(tf);
    vv_world_file_free(wf);
    free(wf);
    vv_store_close(s);
}

/* Every mode and label mode in a world of three volumes against the CPU reference: two
 * copies of a labelled scan (the second turned 30 degrees and moved into the first, at equal
 * priority) and the phantom without labels overlapping them, which label modes draw as its
 * scan; then the same with a world cut and a bounding sphere around the second copy. */
static void features(void)
{
    char path[4300];
    vv_error e = {0};
    vv_store *ph;
    vv_tf *phtf;
    REQUIRE_OK(open_store(&ph, &phtf, "ct-bone", &e), &e);
    REQUIRE_OK(make_label_store("lw", path, sizeof path, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, path, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    vv_tf *tf;
    vv_label_lut *lut;
    REQUIRE_OK(vv_tf_window(&tf, 2400, 2300, m, &e), &e);
    REQUIRE_OK(vv_label_lut_create(&lut, m, NULL, &e), &e);
    vv_world w;
    vv_world_single(&w, s, tf);
    w.volumes[0].lut = lut;
    w.volumes[1] = w.volumes[0];
    const double c[3] = {20, 18, 16};
    rot_z(w.volumes[1].matrix, 30, c);
    w.volumes[1].translate[0] = 18;
    w.volumes[1].translate[1] = 8;
    w.volumes[1].translate[2] = 4;
    w.volumes[2] = w.volumes[0];
    w.volumes[2].store = ph;
    w.volumes[2].tf = phtf;
    w.volumes[2].lut = NULL;
    w.volumes[2].translate[0] = -50;
    w.volumes[2].translate[1] = -10;
    w.volumes[2].translate[2] = -16;
    w.volume_count = 3;
    double lo[3], hi[3];
    vv_world_box(&w, lo, hi);
    vv_view v = {.width = 72, .height = 72, .fov_deg = 30};
    vv_view_orbit(&v, lo, hi, 35, 25, 1.4);
    static const struct {
        const char *name;
        int mode, labels, channel, shading, surfaces;
        const char *spec;
    } cases[] = {
        {"dvr", VV_MODE_DVR, 0, 0, 1, 0, NULL},
        {"dvr-flat", VV_MODE_DVR, 0, 0, 0, 0, NULL},
        {"mip", VV_MODE_MIP, 0, 0, 0, 0, NULL},
        {"iso", VV_MODE_ISO, 0, 0, 1, 0, NULL},
        {"boundary", VV_MODE_BOUNDARY, 0, 0, 1, 0, NULL},
        {"surface", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL, 1, 0, NULL},
        {"surface-flat", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL, 0, 0, NULL},
        {"surface-label2", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL2, 1, 0,
         "*:off,3:on,8:opacity=0.5"},
        {"tint", VV_MODE_DVR, VV_LABELS_TINT, VV_CH_LABEL, 1, 0, NULL},
        {"outline", VV_MODE_DVR, VV_LABELS_OUTLINE, VV_CH_LABEL, 1, 0, NULL},
        {"mask", VV_MODE_DVR, VV_LABELS_MASK, VV_CH_LABEL, 1, 0, "*:off,7:on"},
        {"compare", VV_MODE_DVR, VV_LABELS_COMPARE, VV_CH_LABEL, 1, 0, NULL},
        {"cut-surf-dvr", VV_MODE_DVR, 0, 0, 1, 1, NULL},
        {"cut-surf-labels", VV_MODE_DVR, VV_LABELS_SURFACE, VV_CH_LABEL, 1, 1, NULL},
        {"cut-surf-iso", VV_MODE_ISO, VV_LABELS_TINT, VV_CH_LABEL, 1, 1, NULL},
    };
    vv_world_file *wf = calloc(1, sizeof *wf);
    REQUIRE(wf != NULL);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        vv_world cw = w;
        vv_label_lut_reset(lut);
        if (cases[i].spec)
            REQUIRE_OK(vv_label_lut_apply(lut, cases[i].spec, &e), &e);
        for (int k = 0; k < 3; k++)
            cw.volumes[k].shading = cases[i].shading;
        if (cases[i].surfaces) {
            /* A plane through the middle of the world, and a sphere bounding the turned copy
             * and drawn half transparent. */
            cw.cut_count = 1;
            cw.cuts[0] = (vv_cut){.type = VV_CUT_PLANE,
                                  .a = {0, 0, 0.5 * (lo[2] + hi[2]) + 6},
                                  .b = {0, 0, 1}};
            if (!wf->world.surface_count) {
                const char doc[] =
                    "{\"volumes\": [{\"store\": \"unused.vv\"}], \"surfaces\": [{\"name\": "
                    "\"ball\", \"color\": [0.9, 0.8, 0.2], \"opacity\": 0.3, \"shape\": "
                    "{\"sphere\": {\"center\": [40, 34, 20], \"radius\": 17}}}]}";
                REQUIRE_OK(vv_world_parse(wf, doc, sizeof doc - 1, "test.world.json", &e), &e);
            }
            cw.surface_count = 1;
            cw.surfaces[0] = wf->world.surfaces[0];
            cw.csg = wf->world.csg;
            for (int a = 0; a < 3; a++) {
                cw.surfaces[0].lo[a] = lo[a];
                cw.surfaces[0].hi[a] = hi[a];
            }
            cw.volumes[1].bound = 1;
        }
        vv_render_settings st;
        settings(&st);
        st.mode = cases[i].mode;
        st.labels = cases[i].labels;
        st.label_channel = cases[i].channel ? cases[i].channel : VV_CH_LABEL;
        st.iso = 2300;
        vv_image g = {0}, r = {0};
        vv_frame_stats fs;
        REQUIRE(draw(&cw, &v, &st, &g, &fs, NULL) == VV_OK);
        CHECK(fs.converged);
        REQUIRE_OK(vv_render_reference(&r, &cw, &v, &st, &e), &e);
        CHECK_SHOWN(&g);
        CHECK_SHOWN(&r);
        double p = vv_image_psnr(&g, &r, cw.background);
        printf("three volumes, %-16s %.1f dB against the CPU reference\n", cases[i].name, p);
        CHECK(p >= 35);
        if (p < 35 || getenv("VV_TEST_KEEP")) {
            char a[128], b[128];
            snprintf(a, sizeof a, "w-%s-gpu.png", cases[i].name);
            snprintf(b, sizeof b, "w-%s-ref.png", cases[i].name);
            vv_image_write_png(&g, cw.background, vv_test_path(a), NULL);
            vv_image_write_png(&r, cw.background, vv_test_path(b), NULL);
        }
        vv_image_free(&g);
        vv_image_free(&r);
    }
    vv_world_file_free(wf);
    free(wf);
    vv_label_lut_destroy(lut);
    vv_tf_destroy(tf);
    vv_tf_destroy(phtf);
    vv_store_close(s);
    vv_store_close(ph);
}

/* Label modes that need label2 (compare, label2 surfaces) in a world of a store with both
 * channels and one with only label: the second draws its scan, in both renderers alike (and
 * its scan shows: hiding it changes the image). */
static void label_channels(void)
{
    char p2[4300], p1[4300];
    vv_error e = {0};
    REQUIRE_OK(make_label_store("two", p2, sizeof p2, &e), &e);
    REQUIRE_OK(make_label_store_with("one", LS_ONE, p1, sizeof p1, &e), &e);
    vv_store *s2, *s1;
    REQUIRE_OK(vv_store_open(&s2, p2, VV_STORE_RDONLY, 0, &e), &e);
    REQUIRE_OK(vv_store_open(&s1, p1, VV_STORE_RDONLY, 0, &e), &e);
    vv_tf *tf;
    vv_label_lut *l2, *l1;
    REQUIRE_OK(vv_tf_window(&tf, 2400, 2300, vv_store_meta_get(s2), &e), &e);
    REQUIRE_OK(vv_label_lut_create(&l2, vv_store_meta_get(s2), NULL, &e), &e);
    REQUIRE_OK(vv_label_lut_create(&l1, vv_store_meta_get(s1), NULL, &e), &e);
    vv_world w;
    vv_world_single(&w, s2, tf);
    w.volumes[0].lut = l2;
    w.volumes[1] = w.volumes[0];
    w.volumes[1].store = s1;
    w.volumes[1].lut = l1;
    w.volumes[1].translate[0] = 44;
    w.volume_count = 2;
    double lo[3], hi[3];
    vv_world_box(&w, lo, hi);
    vv_view v = {.width = 72, .height = 48, .fov_deg = 30};
    vv_view_orbit(&v, lo, hi, 20, 20, 1.5);
    static const int modes[2] = {VV_LABELS_COMPARE, VV_LABELS_SURFACE};
    for (int i = 0; i < 2; i++) {
        vv_render_settings st;
        settings(&st);
        st.labels = modes[i];
        st.label_channel = i == 1 ? VV_CH_LABEL2 : VV_CH_LABEL;
        vv_image g = {0}, r = {0}, h = {0};
        REQUIRE(draw(&w, &v, &st, &g, NULL, NULL) == VV_OK);
        REQUIRE_OK(vv_render_reference(&r, &w, &v, &st, &e), &e);
        vv_world wh = w;
        wh.volumes[1].hidden = 1;
        REQUIRE(draw(&wh, &v, &st, &h, NULL, NULL) == VV_OK);
        CHECK_SHOWN(&g);
        CHECK_SHOWN(&r);
        CHECK_SHOWN(&h);
        double p = vv_image_psnr(&g, &r, w.background), ph = vv_image_psnr(&g, &h, w.background);
        printf("%s with a one-channel store beside: %.1f dB against the CPU reference, %.1f dB "
               "against the image without it\n", i ? "label2 surfaces" : "compare", p, ph);
        CHECK(p >= 35);
        CHECK(ph < 30);
        vv_image_free(&g);
        vv_image_free(&r);
        vv_image_free(&h);
    }
    vv_label_lut_destroy(l1);
    vv_label_lut_destroy(l2);
    vv_tf_destroy(tf);
    vv_store_close(s1);
    vv_store_close(s2);
}


/* ---- meshes ---- */

/* An icosphere of radius r about c, subdivided k times (20 * 4^k triangles), as OBJ. */
static void write_icosphere(const char *path, const double c[3], double r, int k)
{
    const double g = (1 + sqrt(5.0)) / 2;
    double v0[12][3] = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0}, {0, -1, g}, {0, 1, g},
                        {0, -1, -g}, {0, 1, -g}, {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
    static const int f0[20][3] = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                  {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                  {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                  {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
    size_t nt = 20;
    double (*tri)[3][3] = malloc(20 * sizeof *tri * (size_t)pow(4, k));
    for (int i = 0; i < 20; i++)
        for (int j = 0; j < 3; j++)
            memcpy(tri[i][j], v0[f0[i][j]], sizeof v0[0]);
    for (int l = 0; l < k; l++) {
        size_t n2 = 0;
        double (*nx)[3][3] = malloc(nt * 4 * sizeof *nx);
        for (size_t i = 0; i < nt; i++) {
            double m[3][3];
            for (int j = 0; j < 3; j++)
                for (int a = 0; a < 3; a++)
                    m[j][a] = (tri[i][j][a] + tri[i][(j + 1) % 3][a]) / 2;
            const double *q[4][3] = {{tri[i][0], m[0], m[2]}, {m[0], tri[i][1], m[1]},
                                     {m[2], m[1], tri[i][2]}, {m[0], m[1], m[2]}};
            for (int s = 0; s < 4; s++, n2++)
                for (int j = 0; j < 3; j++)
                    memcpy(nx[n2][j], q[s][j], sizeof nx[0][0]);
        }
        free(tri);
        tri = nx;
        nt = n2;
    }
    FILE *f = fopen(path, "w");
    for (size_t i = 0; i < nt; i++)
        for (int j = 0; j < 3; j++) {
            double *p = tri[i][j], l = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
            fprintf(f, "v %.9g %.9g %.9g\n", c[0] + r * p[0] / l, c[1] + r * p[1] / l,
                    c[2] + r * p[2] / l);
        }
    for (size_t i = 0; i < nt; i++)
        fprintf(f, "f %zu %zu %zu\n", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    fclose(f);
    free(tri);
}

static int open_world_text(vv_world_file *wf, const char *name, const char *json, vv_error *e)
{
    const char *path = vv_test_path(name);
    FILE *f = fopen(path, "w");
    fputs(json, f);
    fclose(f);
    return vv_world_open(wf, path, e);
}

/* A mesh of a sphere against the functional sphere of the same radius (silhouette, shading,
 * and ray distances against the analytic ones); meshes with a volume, cut, semi-transparent,
 * of two priorities, against the CPU reference; bad mesh files. */
static void meshes(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store(&e), &e);
    const double c[3] = {32, 32, 32};
    write_icosphere(vv_test_path("ball.obj"), c, 20, 4); /* 5120 triangles */
    char doc[8192];
    const char *clear = "{\"points\": [[0, 0, 0, 0, 0], [65535, 0, 0, 0, 0]]}";
    snprintf(doc, sizeof doc,
             "{\"volumes\": [{\"store\": \"%s\", \"tf\": %s}], \"meshes\": [{\"file\": "
             "\"ball.obj\", \"color\": [0.9, 0.7, 0.3]}]}",
             store_path, clear);
    vv_world_file *wm = calloc(1, sizeof *wm), *ws = calloc(1, sizeof *ws);
    REQUIRE_OK(open_world_text(wm, "mesh.world.json", doc, &e), &e);
    CHECK_EQ(wm->world.mesh_count, 1);
    CHECK_EQ(wm->geoms[0].nt, 5120);
    snprintf(doc, sizeof doc,
             "{\"volumes\": [{\"store\": \"%s\", \"tf\": %s}], \"surfaces\": [{\"shape\": "
             "{\"sphere\": {\"center\": [32, 32, 32], \"radius\": 20}}, \"color\": [0.9, 0.7, "
             "0.3], \"bounds\": {\"min\": [0, 0, 0], \"max\": [64, 64, 64]}}]}",
             store_path, clear);
    REQUIRE_OK(open_world_text(ws, "surf.world.json", doc, &e), &e);
    vv_render_settings st;
    settings(&st);
    vv_view v = {.width = 96, .height = 96, .fov_deg = 30};
    double lo[3] = {0, 0, 0}, hi[3] = {64, 64, 64};
    vv_view_orbit(&v, lo, hi, 30, 20, 1.5);
    vv_image im = {0}, is = {0}, ref = {0};
    REQUIRE_OK(draw(&wm->world, &v, &st, &im, NULL, NULL), &e);
    REQUIRE_OK(draw(&ws->world, &v, &st, &is, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ref, &wm->world, &v, &st, &e), &e);
    CHECK_SHOWN(&im);
    CHECK_SHOWN(&ref);
    int inter = 0, uni = 0, n = 0;
    for (int i = 0; i < 96 * 96; i++) {
        inter += lit(&im, i) && lit(&is, i);
        uni += lit(&im, i) || lit(&is, i);
        n += lit(&im, i);
    }
    double iou = uni ? (double)inter / uni : 0;
    double pf = vv_image_psnr(&im, &is, wm->world.background);
    double pr = vv_image_psnr(&im, &ref, wm->world.background);
    printf("mesh sphere: %d pixels, silhouette IoU %.4f and %.1f dB against the functional "
           "sphere, %.1f dB against the CPU reference\n", n, iou, pf, pr);
    CHECK(n > 1000);
    CHECK(iou >= 0.99);
    CHECK(pf >= 40);
    CHECK(pr >= 40);
    /* Ray distances against the analytic sphere's, within the tessellation's sagitta. */
    vv__mesh_bvh b;
    REQUIRE_OK(vv__mesh_bvh_build(&b, &wm->world, &e), &e);
    vv__cam cam;
    vv__cam_setup(&cam, &v);
    double worst = 0;
    int hits = 0, misses = 0;
    for (int py = 0; py < 96; py += 3)
        for (int px = 0; px < 96; px += 3) {
            float o[3], d[3];
            vv__cam_ray(&cam, px, py, o, d);
            double oc[3] = {o[0] - c[0], o[1] - c[1], o[2] - c[2]};
            double bq = oc[0] * d[0] + oc[1] * d[1] + oc[2] * d[2];
            double cq = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - 400;
            double disc = bq * bq - cq;
            vv__mesh_hit h;
            int got = vv__mesh_trace(&b, &wm->world, o, d, 0, 1e30f, &h);
            if (disc > 0.5 * 20) { /* well inside the silhouette */
                double ta = -bq - sqrt(disc);
                CHECK(got);
                if (got) {
                    worst = fmax(worst, fabs(h.t - ta));
                    hits++;
                }
            } else if (disc < -0.5 * 20) {
                misses += !got;
                CHECK(!got);
            }
        }
    printf("ray distances: %d hits, worst %.4f voxels from the sphere's (radius 20, the "
           "flat triangles' sagitta); %d misses\n", hits, worst, misses);
    CHECK(hits > 100 && worst < 0.15);
    vv__mesh_bvh_free(&b);
    vv_image_free(&im);
    vv_image_free(&is);
    vv_image_free(&ref);
    /* With the phantom drawn: a semi-transparent sphere cut by a plane and an opaque box
     * around its middle, of higher priority, against the CPU reference. */
    FILE *f = fopen(vv_test_path("box.obj"), "w");
    fputs("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
          "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n", f);
    fclose(f);
    snprintf(doc, sizeof doc,
             "{\"volumes\": [{\"store\": \"%s\", \"tf\": {\"points\": [[0, 0, 0, 0, 0], [900, 0, 0, "
             "0, 0], [1100, 0.9, 0.6, 0.5, 0.03], [1900, 0.9, 0.6, 0.5, 0.03], [2100, 1, 1, 0.9, "
             "0.2], [65535, 1, 1, 0.9, 0.2]]}}], \"meshes\": ["
             "{\"file\": \"ball.obj\", \"opacity\": 0.5, \"color\": [0.2, 0.6, 0.9], "
             "\"cuts\": [{\"type\": \"plane\", \"point\": [40, 0, 0], \"normal\": [1, 0, 0]}]},"
             "{\"file\": \"box.obj\", \"priority\": 2, \"transform\": [{\"scale\": [10, 70, 10]}, "
             "{\"translate\": [27, -3, 27]}], \"shading\": {\"ka\": 0.5, \"kd\": 0.5, \"ks\": 0, "
             "\"shininess\": 1}}]}",
             store_path);
    vv_world_file *wv = calloc(1, sizeof *wv);
    REQUIRE_OK(open_world_text(wv, "both.world.json", doc, &e), &e);
    vv_image ia = {0}, ra = {0};
    REQUIRE_OK(draw(&wv->world, &v, &st, &ia, NULL, NULL), &e);
    REQUIRE_OK(vv_render_reference(&ra, &wv->world, &v, &st, &e), &e);
    CHECK_SHOWN(&ia);
    CHECK_SHOWN(&ra);
    double pv = vv_image_psnr(&ia, &ra, wv->world.background);
    printf("phantom with a cut semi-transparent sphere and an opaque bar: %.1f dB against the "
           "CPU reference\n", pv);
    CHECK(pv >= 40);
    if (getenv("VV_TEST_KEEP")) {
        vv_image_write_png(&ia, wv->world.background, vv_test_path("meshes.png"), NULL);
        vv_image_write_png(&ra, wv->world.background, vv_test_path("meshes-ref.png"), NULL);
    }
    vv_image_free(&ia);
    vv_image_free(&ra);
    vv_world_file_free(wv);
    free(wv);
    /* Bad mesh files: one error naming the file and what is wrong. */
    static const struct {
        const char *name, *text, *want;
    } badm[] = {
        {"idx.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "vertex 4 is not one of 1..3"},
        {"nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "vertex 2: coordinate"},
        {"idx.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float "
                    "y\nproperty float z\nelement face 1\nproperty list uchar int "
                    "vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
         "face 0: vertex index 3 is not in 0..2"},
        {"short.stl", "0123456789", "binary STL shorter than its 84-byte header"},
        {"none.obj", "v 0 0 0\n", "no triangles"},
        {"x.off", "OFF\n", "ends in .obj, .ply or .stl"},
    };
    for (size_t k = 0; k < sizeof badm / sizeof badm[0]; k++) {
        f = fopen(vv_test_path(badm[k].name), "w");
        fputs(badm[k].text, f);
        fclose(f);
        snprintf(doc, sizeof doc,
                 "{\"volumes\": [{\"store\": \"%s\"}], \"meshes\": [{\"file\": \"%s\"}]}",
                 store_path, badm[k].name);
        vv_world_file *wb = calloc(1, sizeof *wb);
        vv_error be = {0};
        CHECK_EQ(open_world_text(wb, "bad.world.json", doc, &be), VV_EFORMAT);
        CHECK(strstr(be.msg, badm[k].name) != NULL && strstr(be.msg, badm[k].want) != NULL &&
              strstr(be.msg, "meshes[0].file") != NULL);
        if (!strstr(be.msg, badm[k].want))
            printf("  %s: %s\n", badm[k].name, be.msg);
        free(wb);
    }
    /* A field a mesh does not have is named. */
    snprintf(doc, sizeof doc,
             "{\"volumes\": [{\"store\": \"%s\"}], \"meshes\": [{\"file\": \"ball.obj\", "
             "\"colour\": [1, 0, 0]}]}",
             store_path);
    vv_world_file *wb = calloc(1, sizeof *wb);
    CHECK(open_world_text(wb, "bad.world.json", doc, &e) != VV_OK &&
          strstr(e.msg, "meshes[0]") && strstr(e.msg, "colour"));
    free(wb);
    vv_world_file_free(wm);
    vv_world_file_free(ws);
    free(wm);
    free(ws);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"meshes", meshes},
        {"side_by_side", side_by_side},
        {"rotated", rotated},
        {"overlap_priority", overlap_priority},
        {"plane_cut", plane_cut},
        {"sixteen", sixteen},
        {"csg", csg},
        {"shell", shell},
        {"parc_world", parc_world},
        {"occlusion", occlusion},
        {"features", features},
        {"label_channels", label_channels},
        {"placed_oblique", placed_oblique},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
