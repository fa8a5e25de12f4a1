/* volvault lightfield: projector images and the packed frame stream of a horizontal-parallax
 * light-field display, and quilts for multi-view displays. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "render_cli.h"
#include "vv_mpi.h"

const char vv_usage_lightfield[] =
    "usage: volvault lightfield STORE|WORLD.json --display FILE -o DIR [options]\n"
    "                  [render options]\n"
    "       volvault lightfield STORE|WORLD.json --quilt CxR [--cone DEG] -o DIR\n"
    "                  [render options]\n"
    "\n"
    "Renders what a light-field display shows (docs/LIGHTFIELD.md). With --display: one image\n"
    "per projector, each pixel's ray following the display's geometry (horizontal direction\n"
    "from the projector through the screen point, vertical from the virtual viewer's eye),\n"
    "written as DIR/projector_NNN.png, and the packed stream DIR/frame_N.png (projector\n"
    "images in a grid under a colour-encoded header naming them). With --quilt: C x R views\n"
    "across a view cone with asymmetric frusta, as one DIR/quilt.png (view 0 at the bottom\n"
    "left, then to the right and up). All views share one working set: bricks are loaded\n"
    "once, not per view.\n"
    "  --display FILE        display description (datasets/displays/hpo96.json is the\n"
    "                        96-projector display of docs/LIGHTFIELD.md)\n"
    "  -o DIR                output folder (created when missing)\n"
    "  --world-per-mm F      world units per display mm (default: the volume's diagonal spans\n"
    "                        90% of the screen height)\n"
    "  --quilt CxR           also (or only) a quilt of C columns and R rows of views\n"
    "  --cone DEG            the quilt's view cone (default 40)\n"
    "  --independent         render every view with its own renderer and caches (the\n"
    "                        baseline the shared working set is measured against)\n"
    "  --quiet               no progress bar\n"
    "The display sits at the camera's look-at point facing the camera (render options --orbit,\n"
    "--view, --camera; quilt views take --size, default 256x256, and --fov). Other render\n"
    "options: --tf, --window-level, --mode, --iso, --pixel-error, --step, --no-shading,\n"
    "--light, caches; see 'volvault help render'.\n";

typedef struct lf_opts {
    const char *display;
    double world_per_mm;
    int quilt[2];
    double cone;
    int independent, quiet;
} lf_opts;

static int lf_opt(void *ctx, vv_args *a, const char *arg)
{
    lf_opts *l = ctx;
    if (vv_args_opt(a, arg, "--display")) {
        l->display = a->value;
        return 1;
    }
    if (vv_args_opt(a, arg, "--world-per-mm")) {
        if (a->value && (vv_parse_doubles(a->value, &l->world_per_mm, 1) != VV_OK ||
                         !(l->world_per_mm > 0)))
            return vv_args_fail(a, "--world-per-mm wants a number > 0, got '%s'", a->value), -1;
        return 1;
    }
    if (vv_args_opt(a, arg, "--quilt")) {
        uint64_t cr[2];
        if (a->value && (vv_parse_u64s(a->value, cr, 2) != VV_OK || cr[0] < 1 || cr[1] < 1 ||
                         cr[0] * cr[1] > 1024))
            return vv_args_fail(a, "--quilt wants CxR with at most 1024 views, got '%s'",
                                a->value),
                   -1;
        if (a->value) {
            l->quilt[0] = (int)cr[0];
            l->quilt[1] = (int)cr[1];
        }
        return 1;
    }
    if (vv_args_opt(a, arg, "--cone")) {
        if (a->value && (vv_parse_doubles(a->value, &l->cone, 1) != VV_OK ||
                         !(l->cone >= 0 && l->cone < 170)))
            return vv_args_fail(a, "--cone wants degrees in 0..170, got '%s'", a->value), -1;
        return 1;
    }
    if (vv_args_flag(a, arg, "--independent")) {
        l->independent = 1;
        return 1;
    }
    if (vv_args_flag(a, arg, "--quiet")) {
        l->quiet = 1;
        return 1;
    }
    return 0;
}

/* Renders one view to 8-bit RGB, converged, with the shared renderer or a fresh one. */
typedef struct lf_render {
    render_scene *sc;
    const render_opts *o;
    int independent;
    uint64_t loads; /* bricks read, over all renderers */
    double ms;
    const vv_mpi_part *part; /* under MPI: this rank's region (sort-last), else NULL */
} lf_render;

static int view_rgb(lf_render *L, const vv_view *v, uint8_t *rgb, vv_error *err)
{
    vv_renderer *r = L->sc->r;
    if (L->independent) {
        vv_renderer_desc rd = {.cpu_cache_bytes = L->o->cpu_cache,
                               .gpu_cache_bytes = L->o->gpu_cache,
                               .gpu_index = L->o->gpu};
        int rc = vv_renderer_create(&r, &L->sc->w, &rd, err);
        if (rc != VV_OK)
            return rc;
    }
    uint64_t before = vv_renderer_loads(r);
    vv_image img = {0};
    vv_frame_stats st;
    double t0 = vv_now();
    int rc = vv_renderer_converge(r, v, &L->o->s, L->o->max_wait, &img, &st, err);
    vv_print_failures(r);
    if (rc == VV_OK && L->part) {
        uint64_t bytes;
        double ms;
        rc = vv_mpi_composite(L->part, v, &img, &bytes, &ms, err);
    }
    L->ms += (vv_now() - t0) * 1e3;
    L->loads += vv_renderer_loads(r) - before;
    if (rc == VV_OK)
        vv_image_to_rgb8(&img, L->sc->w.background, rgb);
    vv_image_free(&img);
    if (L->independent)
        vv_renderer_destroy(r);
    return rc;
}

static int make_dir(const char *dir)
{
    if (mkdir(dir, 0777) == 0 || errno == EEXIST) {
        struct stat st;
        if (stat(dir, &st) == 0 && S_ISDIR(st.st_mode))
            return 0;
        vv_log_error("lightfield: %s: exists and is not a folder", dir);
        return 1;
    }
    vv_log_error("lightfield: %s: cannot create: %s", dir, strerror(errno));
    return 1;
}

int vv_cmd_lightfield(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "lightfield");
    render_opts o;
    vv_render_opts_init(&o);
    o.width = o.height = 256;
    lf_opts l = {.cone = 40};
    if (vv_render_opts_parse(&o, &a, lf_opt, &l))
        return 2;
    if (o.store == NULL || o.out == NULL || (l.display == NULL && l.quilt[0] == 0))
        return vv_args_fail(&a, "needs STORE, --display FILE or --quilt CxR, and -o DIR (see "
                            "'volvault help lightfield')");
    if (o.reference || o.compare_view || o.frames > 1)
        return vv_args_fail(&a, "--reference, --compare-view and --frames do not apply here");
    vv_error err = {0};
    vv_display d = {0};
    if (l.display && vv_display_load(&d, l.display, &err) != VV_OK) {
        vv_log_error("lightfield: %s", err.msg);
        return 1;
    }
    if (make_dir(o.out)) {
        vv_display_free(&d);
        return 1;
    }
    /* Under MPI: each rank its region of every view (quilt views and projector views),
     * composited sort-last; rank 0 writes. */
    const int ranks = vv_mpi_size(), rank = vv_mpi_rank();
    if (rank != 0)
        l.quiet = 1; /* one progress bar, rank 0's */
    if (ranks > 1 && !vv_mpi_draws(&o.s, 0, NULL)) {
        vv_log_error("lightfield: %s: on %d ranks %s (run alone)", o.store, ranks,
                     VV_MPI_UNDRAWN);
        vv_display_free(&d);
        vv_mpi_abort(1);
        return 1;
    }
    render_scene sc;
    if (vv_render_scene_open(&sc, &o, "lightfield")) {
        vv_display_free(&d);
        vv_mpi_abort(1);
        return 1;
    }
    vv_mpi_part part;
    if (ranks > 1) {
        if (vv_mpi_partition(&sc.w, &part, &o.s, &err) != VV_OK) {
            vv_log_error("lightfield: %s: %s", o.store, err.msg);
            vv_render_scene_close(&sc);
            vv_mpi_abort(1);
            return 1;
        }
    }
    int rc = 1;
    uint8_t **proj = NULL, *frame = NULL, *quilt = NULL, *view = NULL;
    lf_render L = {.sc = &sc, .o = &o, .independent = l.independent,
                   .part = ranks > 1 ? &part : NULL};
    vv_progress pg;
    char path[4400];
    double t0 = vv_now();
    int views = (l.display ? d.projectors : 0) + l.quilt[0] * l.quilt[1];
    if (!l.quiet) {
        vv_progress_begin(&pg, "lightfield", (uint64_t)views);
        pg.unit = "views";
    }
    int done_views = 0;
    if (l.display) {
        double diag = 0;
        for (int k = 0; k < 3; k++)
            diag += (sc.hi[k] - sc.lo[k]) * (sc.hi[k] - sc.lo[k]);
        double wpm = l.world_per_mm > 0 ? l.world_per_mm : sqrt(diag) / (0.9 * d.screen_h);
        proj = calloc((size_t)d.projectors, sizeof *proj);
        frame = malloc((size_t)d.frame_w * d.frame_h * 3);
        if (proj == NULL || frame == NULL)
            goto nomem;
        for (int i = 0; i < d.projectors; i++) {
            proj[i] = malloc((size_t)d.width * d.height * 3);
            if (proj[i] == NULL)
                goto nomem;
            vv_view v;
            vv_display_projector_view(&d, i, &sc.v, wpm, &v);
            if (view_rgb(&L, &v, proj[i], &err) != VV_OK)
                goto fail;
            snprintf(path, sizeof path, "%s/projector_%03d.png", o.out, i);
            if (rank == 0 && vv_png_write_rgb8(path, d.width, d.height, proj[i], &err) != VV_OK)
                goto fail;
            if (!l.quiet)
                vv_progress_update(&pg, (uint64_t)++done_views);
        }
        for (int f = 0; f < vv_display_frame_count(&d) && rank == 0; f++) {
            vv_display_pack(&d, f, (const uint8_t *const *)proj, frame);
            snprintf(path, sizeof path, "%s/frame_%d.png", o.out, f);
            if (vv_png_write_rgb8(path, d.frame_w, d.frame_h, frame, &err) != VV_OK)
                goto fail;
        }
    }
    if (l.quilt[0]) {
        const int C = l.quilt[0], R = l.quilt[1], n = C * R, w = o.width, h = o.height;
        quilt = malloc((size_t)C * w * R * h * 3);
        view = malloc((size_t)w * h * 3);
        if (quilt == NULL || view == NULL)
            goto nomem;
        for (int i = 0; i < n; i++) {
            vv_view v;
            vv_quilt_view(&sc.v, i, n, l.cone, &v);
            if (view_rgb(&L, &v, view, &err) != VV_OK)
                goto fail;
            /* View 0 at the bottom left, then to the right and up. */
            int col = i % C, row = R - 1 - i / C;
            for (int y = 0; y < h; y++)
                memcpy(quilt + (((size_t)row * h + y) * C * w + (size_t)col * w) * 3,
                       view + (size_t)y * w * 3, (size_t)w * 3);
            if (!l.quiet)
                vv_progress_update(&pg, (uint64_t)++done_views);
        }
        snprintf(path, sizeof path, "%s/quilt.png", o.out);
        if (rank == 0 && vv_png_write_rgb8(path, C * w, R * h, quilt, &err) != VV_OK)
            goto fail;
    }
    if (!l.quiet)
        vv_progress_end(&pg);
    if (rank != 0) {
        rc = 0;
        goto done;
    }
    double secs = vv_now() - t0;
    char rss[32];
    printf("light field of %s -> %s:", o.store, o.out);
    if (l.display)
        printf(" %d projector images of %dx%d and %d packed frames of %dx%d (%s)", d.projectors,
               d.width, d.height, vv_display_frame_count(&d), d.frame_w, d.frame_h,
               d.name[0] ? d.name : l.display);
    if (l.quilt[0])
        printf("%s a %dx%d quilt of %dx%d views over %g degrees", l.display ? ";" : "",
               l.quilt[0], l.quilt[1], o.width, o.height, l.cone);
    printf("; %d views in %.2f s (%.1f ms per view), %llu bricks loaded (%s), peak RSS %s\n",
           views, secs, L.ms / (views > 0 ? views : 1), (unsigned long long)L.loads,
           l.independent ? "a renderer per view" : "one working set for all views",
           vv_format_bytes(rss, sizeof rss, vv_peak_rss_bytes()));
    rc = 0;
    goto done;
nomem:
    vv_error_set(&err, VV_ENOMEM, 0, "out of memory");
fail:
    if (!l.quiet)
        vv_progress_end(&pg);
    vv_log_error("lightfield: %s", err.msg);
    vv_mpi_abort(1);
done:
    if (proj)
        for (int i = 0; i < d.projectors; i++)
            free(proj[i]);
    free(proj);
    free(frame);
    free(quilt);
    free(view);
    vv_render_scene_close(&sc);
    vv_display_free(&d);
    return rc;
}
