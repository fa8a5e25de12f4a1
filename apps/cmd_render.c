/* volvault render. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vv_mpi.h"
#include "render_cli.h"

const char vv_usage_render[] =
    "usage: volvault render STORE|WORLD.json -o OUT.png [options]\n"
    "\n"
    "A WORLD.json (docs/WORLD.md) renders all its volumes in one pass, each with its own\n"
    "placement, TF, shading, cuts and priority, with the world's lights, cuts, surfaces and\n"
    "view (the camera options below replace the view). Every mode works there; label modes\n"
    "draw each volume whose store has labels (the others draw their scan), --labels applies\n"
    "to each after the world file's own; --tf, --window-level and --label-names are for\n"
    "stores.\n"
    "Ray casts the store on the GPU (OpenGL 4.5 through EGL; Mesa's llvmpipe without a GPU),\n"
    "loading only the bricks the view and transfer function need. By default it renders until\n"
    "the working set has converged (every visible leaf drawn with its own brick).\n"
    "  --size WxH            image size (default 512x512)\n"
    "  --tf FILE|PRESET      transfer function: a .json file or ct-bone, ct-soft, mri,\n"
    "                        grayscale (default: a grayscale ramp over the histogram)\n"
    "  --window-level W,L    grayscale window and level in original units\n"
    "  --mode M              dvr (default), mip, iso, boundary (DVR with boundary\n"
    "                        enhancement and view-dependent transparency)\n"
    "  --iso V               isovalue in original units (iso mode; default: the median of\n"
    "                        the non-background values)\n"
    "  --orbit AZ,EL,DIST    camera around the volume: degrees, degrees, box diagonals\n"
    "                        (default 30,20,1.8)\n"
    "  --view NAME           front back left right top bottom\n"
    "  --camera EX,EY,EZ,CX,CY,CZ[,UX,UY,UZ]   eye, look-at point (and up), world units\n"
    "  --fov DEG             vertical field of view (default 30)\n"
    "  --ortho               orthographic projection\n"
    "  --frames N --spin DEG N frames turning DEG each about the vertical; OUT holds %d\n"
    "  --pixel-error E       largest projected voxel in pixels (default 1; 0 = full resolution);\n"
    "                        raised when the cut would not fit the GPU cache\n"
    "  --step S              sample distance in voxels of each node's level, 0.05..4\n"
    "                        (default 0.5; iso mode is exact up to 0.5; above 1, features\n"
    "                        thinner than the step can be missed)\n"
    "  --ert A               early ray termination opacity (default 0.99)\n"
    "  --no-jitter, --no-shading\n"
    "  --light DX,DY,DZ      a white directional light from that direction (world axes)\n"
    "                        instead of the headlight (a world's lights); repeat for more\n"
    "                        (up to 8; the ray caster shades with the first, --trace with all)\n"
    "  --cpu-cache SIZE      decoded bricks kept in memory (default 1G)\n"
    "  --gpu-cache SIZE      brick atlas size (default 512M)\n"
    "  --max-wait S          stop refining after S seconds (default: until converged)\n"
    "  --gpu N               EGL device index (default: the surfaceless display)\n"
    "  --reference           render with the brute-force CPU reference instead\n"
    "\n"
    "Segmentations (stores with label / label2 channels; ids are sampled nearest, exactly):\n"
    "  --labels-mode M       surface: labels alone as shaded surfaces (smooth normals from\n"
    "                        the label boundary; each surface at its label's opacity);\n"
    "                        tint: the scan tinted by label colour; outline: the scan with\n"
    "                        the outlines of the first visible labels; mask: the scan only\n"
    "                        inside visible labels; compare: label against label2, agreement\n"
    "                        grey, only in label red, only in label2 blue, different ids yellow\n"
    "  --labels SPEC         per-label overrides, SELECTOR:ACTION[,...]: selectors ID, LO-HI,\n"
    "                        * or a name pattern; actions on, off, opacity=F, color=RRGGBB\n"
    "                        (e.g. '*:off,hippocampus*:on'); compare takes the visible ids\n"
    "  --label-names FILE    names and colours instead of the store's table (default palette\n"
    "                        for ids without a colour)\n"
    "  --label-channel C     label (default) or label2, for surface, tint, outline and mask\n"
    "  --tint F              weight of the label colour in tint mode (default 0.6)\n"
    "  --compare-view V      two renderings of one camera: side (side by side), split (at a\n"
    "                        vertical line), checker (checkerboard) or blend\n"
    "  --left W --right W    what each side shows: scan, surface, label2 (label2's surfaces),\n"
    "                        tint, outline, mask or compare (default scan and surface)\n"
    "  --split X             split position, 0..1 of the width (default 0.5)\n"
    "  --checker N           checkerboard cell in pixels (default 32)\n"
    "  --blend F             weight of the right one in blend (default 0.5)\n"
    "  --verbose             print GL_RENDERER and per-frame stage timings\n"
    "\n"
    "Polygon assisted ray casting (scan modes):\n"
    "  --parc auto|off|L     bound every ray by the faces of the non-empty cells of a\n"
    "                        subdivision with 2^L cells per axis, rasterised into near and far\n"
    "                        depth buffers (rays with no cell are not cast); auto takes the\n"
    "                        level parc-calibrate recorded for this GL renderer (default off)\n"
    "  --brute               brute-force ray casting: sample every step through empty space\n"
    "                        too (the baseline PARC is measured against)\n"
    "\n"
    "Ray tracing (dvr or iso; labels off, tint or outline; docs/WORLD.md):\n"
    "  --trace               every light of the world, shadows through the volumes, surfaces\n"
    "                        and meshes, reflections on surfaces and meshes with reflectance\n"
    "                        (a world file's \"render\": \"trace\" sets it; --no-trace clears)\n"
    "  --bounces N           reflections followed per ray, 0..8 (default 2)\n"
    "  --shadow-res N        shadow grid cells along the world box's longest edge, 8..512\n"
    "                        (default 64)\n"
    "  --no-shadows          lights without shadows\n";



static int parse_side(vv_args *a, const char *opt, int *out)
{
    for (int i = 0; a->value && i < VV_SIDES; i++)
        if (strcmp(a->value, vv_side_names[i]) == 0) {
            *out = i;
            return 0;
        }
    return vv_args_fail(a, "%s wants scan, surface, label2, tint, outline, mask or compare, "
                        "got '%s'", opt, a->value ? a->value : "");
}

int vv_render_opts_parse(render_opts *o, vv_args *a, vv_extra_opt_fn extra, void *ctx)
{
    const char *arg;
    while ((arg = vv_args_next(a)) != NULL && !a->bad) {
        uint64_t v;
        if (extra) {
            int h = extra(ctx, a, arg);
            if (h < 0 || a->bad)
                return 2;
            if (h > 0)
                continue;
        }
        if (vv_args_opt(a, arg, "--parc")) {
            if (a->value && strcmp(a->value, "auto") == 0) {
                o->parc_auto = 1;
            } else if (a->value && strcmp(a->value, "off") == 0) {
                o->parc_auto = 0;
                o->s.parc = -1;
            } else if (vv_args_u64(a, "--parc", 0, 12, &v) == 0) {
                o->parc_auto = 0;
                o->s.parc = (int)v;
            }
        } else if (vv_args_flag(a, arg, "--brute")) {
            o->s.brute = 1;
        } else if (vv_args_opt(a, arg, "-o") || vv_args_opt(a, arg, "--output")) {
            o->out = a->value;
        } else if (vv_args_opt(a, arg, "--size")) {
            uint64_t wh[2];
            if (a->value && (vv_parse_u64s(a->value, wh, 2) != VV_OK || wh[0] < 1 ||
                             wh[1] < 1 || wh[0] > 16384 || wh[1] > 16384))
                return vv_args_fail(a, "--size wants WxH (1..16384), got '%s'", a->value);
            if (a->value) {
                o->width = (int)wh[0];
                o->height = (int)wh[1];
                o->have_size = 1;
            }
        } else if (vv_args_opt(a, arg, "--tf")) {
            o->tf = a->value;
        } else if (vv_args_opt(a, arg, "--window-level")) {
            if (a->value && (vv_parse_doubles(a->value, o->wl, 2) != VV_OK || !(o->wl[0] > 0)))
                return vv_args_fail(a, "--window-level wants W,L with W > 0, got '%s'",
                                    a->value);
            o->have_wl = 1;
        } else if (vv_args_opt(a, arg, "--mode")) {
            static const char *modes[] = {"dvr", "mip", "iso", "boundary"};
            int m = -1;
            for (int i = 0; a->value && i < 4; i++)
                if (strcmp(a->value, modes[i]) == 0)
                    m = i;
            if (m < 0)
                return vv_args_fail(a, "--mode wants dvr, mip, iso or boundary, got '%s'",
                                    a->value ? a->value : "");
            o->s.mode = (vv_render_mode)m;
            o->set_mode = 1;
        } else if (vv_args_opt(a, arg, "--iso")) {
            if (a->value && vv_parse_doubles(a->value, &o->iso, 1) != VV_OK)
                return vv_args_fail(a, "--iso wants a number, got '%s'", a->value);
            o->have_iso = 1;
        } else if (vv_args_opt(a, arg, "--orbit")) {
            if (a->value && (vv_parse_doubles(a->value, o->orbit, 3) != VV_OK ||
                             !(o->orbit[2] > 0)))
                return vv_args_fail(a, "--orbit wants AZ,EL,DIST with DIST > 0, got '%s'",
                                    a->value);
            o->have_orbit = 1;
        } else if (vv_args_opt(a, arg, "--view")) {
            o->view_name = a->value;
        } else if (vv_args_opt(a, arg, "--camera")) {
            if (a->value && vv_parse_doubles(a->value, o->camera, 9) == VV_OK)
                o->camera_n = 9;
            else if (a->value && vv_parse_doubles(a->value, o->camera, 6) == VV_OK)
                o->camera_n = 6;
            else
                return vv_args_fail(a, "--camera wants EX,EY,EZ,CX,CY,CZ[,UX,UY,UZ], got '%s'",
                                    a->value ? a->value : "");
            o->have_camera = 1;
        } else if (vv_args_opt(a, arg, "--fov")) {
            if (a->value && (vv_parse_doubles(a->value, &o->fov, 1) != VV_OK || o->fov <= 1 ||
                             o->fov >= 170))
                return vv_args_fail(a, "--fov wants degrees between 1 and 170, got '%s'",
                                    a->value);
        } else if (vv_args_flag(a, arg, "--ortho")) {
            o->ortho = 1;
        } else if (vv_args_opt(a, arg, "--frames")) {
            if (vv_args_u64(a, "--frames", 1, 100000, &v) == 0)
                o->frames = (int)v;
        } else if (vv_args_opt(a, arg, "--spin")) {
            if (a->value && vv_parse_doubles(a->value, &o->spin, 1) != VV_OK)
                return vv_args_fail(a, "--spin wants degrees, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--pixel-error")) {
            if (a->value &&
                (vv_parse_doubles(a->value, &o->s.pixel_error, 1) != VV_OK || o->s.pixel_error < 0))
                return vv_args_fail(a, "--pixel-error wants a number >= 0, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--step")) {
            if (a->value && (vv_parse_doubles(a->value, &o->s.step_vox, 1) != VV_OK ||
                             !(o->s.step_vox >= 0.05 && o->s.step_vox <= 4.0)))
                return vv_args_fail(a, "--step wants 0.05..4 voxels, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--ert")) {
            if (a->value && (vv_parse_doubles(a->value, &o->s.ert, 1) != VV_OK ||
                             !(o->s.ert > 0 && o->s.ert <= 1)))
                return vv_args_fail(a, "--ert wants an opacity in (0, 1], got '%s'", a->value);
        } else if (vv_args_flag(a, arg, "--no-jitter")) {
            o->s.jitter = 0;
        } else if (vv_args_opt(a, arg, "--light")) {
            double *l = o->light[o->have_light < VV_MAX_LIGHTS ? o->have_light : 0];
            if (a->value && o->have_light == VV_MAX_LIGHTS)
                return vv_args_fail(a, "--light: at most %d lights", VV_MAX_LIGHTS);
            if (a->value && (vv_parse_doubles(a->value, l, 3) != VV_OK ||
                             l[0] * l[0] + l[1] * l[1] + l[2] * l[2] == 0))
                return vv_args_fail(a, "--light wants a direction DX,DY,DZ, got '%s'", a->value);
            if (a->value)
                o->have_light++;
        } else if (vv_args_flag(a, arg, "--trace")) {
            o->s.trace = 1;
            o->set_trace = 1;
        } else if (vv_args_flag(a, arg, "--no-trace")) {
            o->s.trace = 0;
            o->set_trace = 1;
        } else if (vv_args_flag(a, arg, "--no-shadows")) {
            o->s.shadows = 0;
            o->set_shadows = 1;
        } else if (vv_args_opt(a, arg, "--bounces")) {
            if (vv_args_u64(a, "--bounces", 0, VV_TRACE_MAX_BOUNCES, &v) == 0) {
                o->s.bounces = (int)v;
                o->set_bounces = 1;
            }
        } else if (vv_args_opt(a, arg, "--shadow-res")) {
            if (vv_args_u64(a, "--shadow-res", 8, 512, &v) == 0) {
                o->s.shadow_res = (int)v;
                o->set_shadow_res = 1;
            }
        } else if (vv_args_flag(a, arg, "--no-shading")) {
            o->no_shading = 1;
        } else if (vv_args_opt(a, arg, "--cpu-cache")) {
            vv_args_size(a, "--cpu-cache", &o->cpu_cache);
        } else if (vv_args_opt(a, arg, "--gpu-cache")) {
            vv_args_size(a, "--gpu-cache", &o->gpu_cache);
        } else if (vv_args_opt(a, arg, "--max-wait")) {
            if (a->value && (vv_parse_doubles(a->value, &o->max_wait, 1) != VV_OK ||
                             o->max_wait < 0))
                return vv_args_fail(a, "--max-wait wants seconds >= 0, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--gpu")) {
            if (vv_args_u64(a, "--gpu", 0, 63, &v) == 0)
                o->gpu = (int)v;
        } else if (vv_args_opt(a, arg, "--labels-mode")) {
            static const char *modes[] = {"none", "surface", "tint", "outline", "mask",
                                          "compare"};
            int m = -1;
            for (int i = 0; a->value && i < 6; i++)
                if (strcmp(a->value, modes[i]) == 0)
                    m = i;
            if (m < 0)
                return vv_args_fail(a, "--labels-mode wants surface, tint, outline, mask or "
                                    "compare, got '%s'", a->value ? a->value : "");
            o->s.labels = m;
            o->set_labels_mode = 1;
        } else if (vv_args_opt(a, arg, "--labels")) {
            o->labels_spec = a->value;
        } else if (vv_args_opt(a, arg, "--label-names")) {
            o->label_names = a->value;
        } else if (vv_args_opt(a, arg, "--label-channel")) {
            int c = vv_channel_parse(a->value ? a->value : "");
            if (c != VV_CH_LABEL && c != VV_CH_LABEL2)
                return vv_args_fail(a, "--label-channel wants label or label2, got '%s'",
                                    a->value ? a->value : "");
            o->s.label_channel = c;
            o->set_label_channel = 1;
        } else if (vv_args_opt(a, arg, "--tint")) {
            if (a->value && (vv_parse_doubles(a->value, &o->s.tint, 1) != VV_OK ||
                             !(o->s.tint >= 0 && o->s.tint <= 1)))
                return vv_args_fail(a, "--tint wants 0..1, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--compare-view")) {
            static const char *views[] = {"side", "split", "checker", "blend"};
            int m = -1;
            for (int i = 0; a->value && i < 4; i++)
                if (strcmp(a->value, views[i]) == 0)
                    m = i;
            if (m < 0)
                return vv_args_fail(a, "--compare-view wants side, split, checker or blend, "
                                    "got '%s'", a->value ? a->value : "");
            o->compare_view = m + 1;
        } else if (vv_args_opt(a, arg, "--left")) {
            parse_side(a, "--left", &o->side[0]);
        } else if (vv_args_opt(a, arg, "--right")) {
            parse_side(a, "--right", &o->side[1]);
        } else if (vv_args_opt(a, arg, "--split")) {
            if (a->value && (vv_parse_doubles(a->value, &o->split, 1) != VV_OK ||
                             !(o->split >= 0 && o->split <= 1)))
                return vv_args_fail(a, "--split wants 0..1, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--checker")) {
            if (vv_args_u64(a, "--checker", 1, 4096, &v) == 0)
                o->checker = (double)v;
        } else if (vv_args_opt(a, arg, "--blend")) {
            if (a->value && (vv_parse_doubles(a->value, &o->blend, 1) != VV_OK ||
                             !(o->blend >= 0 && o->blend <= 1)))
                return vv_args_fail(a, "--blend wants 0..1, got '%s'", a->value);
        } else if (vv_args_flag(a, arg, "--reference")) {
            o->reference = 1;
        } else if (vv_args_flag(a, arg, "--verbose")) {
            o->verbose = 1;
        } else if (arg[0] == '-' && arg[1] != '\0') {
            return vv_args_fail(a, "unknown option %s (see 'volvault help %s')", arg, a->cmd);
        } else if (o->store == NULL) {
            o->store = arg;
        } else {
            return vv_args_fail(a, "one store at a time ('%s' and '%s')", o->store, arg);
        }
    }
    return a->bad ? 2 : 0;
}

/* OUT with %d (or %04d ...) formats the frame number; otherwise frames are numbered before
 * the extension. */
static void frame_path(char *buf, size_t cap, const char *out, int frames, int i)
{
    if (frames <= 1) {
        snprintf(buf, cap, "%s", out);
        return;
    }
    const char *pct = strchr(out, '%');
    if (pct && strchr(pct, 'd')) {
        char fmt[1024];
        snprintf(fmt, sizeof fmt, "%s", out);
        snprintf(buf, cap, fmt, i);
        return;
    }
    const char *dot = strrchr(out, '.');
    int stem = dot ? (int)(dot - out) : (int)strlen(out);
    snprintf(buf, cap, "%.*s_%04d%s", stem, out, i, dot ? dot : "");
}

/* Draws with the GPU renderer (until converged) or the CPU reference, adding up timings. */
typedef struct drawer {
    vv_renderer *r;
    const vv_world *w;
    int reference;
    double max_wait;
    vv_frame_stats st;
    double total_ms, last_ms, gpu_ms, samples;
    /* Under MPI: this rank's region; each image (each side of a comparison) is composited
     * sort-last into rank 0's. */
    const vv_mpi_part *part;
    uint64_t sent;
    double comp_ms;
} drawer;

static int draw(void *ctx, const vv_view *v, const vv_render_settings *s, vv_image *img,
                vv_error *err)
{
    drawer *d = ctx;
    if (d->reference)
        return vv_render_reference(img, d->w, v, s, err);
    int rc = vv_renderer_converge(d->r, v, s, d->max_wait, img, &d->st, err);
    vv_print_failures(d->r);
    d->last_ms += d->st.ms_total;
    d->gpu_ms += d->st.ms_gpu;
    d->samples += (double)d->st.samples;
    if (d->part) {
        /* A failed rank ends all (the others would wait in the compositing). */
        if (rc != VV_OK) {
            vv_log_error("render: %s", err->msg);
            vv_mpi_abort(1);
            return rc;
        }
        uint64_t b = 0;
        double ms = 0;
        rc = vv_mpi_composite(d->part, v, img, &b, &ms, err);
        d->sent += b;
        d->comp_ms += ms;
    }
    return rc;
}

/* One image: the settings' rendering, or a comparison view of two. */
static int draw_view(drawer *d, const render_opts *o, const vv_view *v, vv_image *img,
                     vv_error *err)
{
    if (!o->compare_view)
        return draw(d, v, &o->s, img, err);
    double param = o->compare_view == 2   ? o->split
                   : o->compare_view == 3 ? o->checker
                                          : o->blend;
    return vv_draw_compare(draw, d, v, &o->s, o->compare_view, o->side, param, img, err);
}

/* Whether any image of these options shades with a gradient channel: label surfaces and
 * comparisons take their normals from the labels, MIP and unshaded DVR none (a command
 * whose images do not is spared reading, decoding and holding the channel). */
static int uses_gradients(const render_opts *o)
{
    if (o->s.mode == VV_MODE_MIP || (o->no_shading && o->s.mode == VV_MODE_DVR))
        return 0;
    int n = o->compare_view ? 2 : 1;
    for (int i = 0; i < n; i++) {
        int lm = o->compare_view ? o->side[i] : o->s.labels;
        if (lm != VV_LABELS_SURFACE && lm != VV_LABELS_COMPARE && lm != VV_SIDE_LABEL2)
            return 1;
    }
    return 0;
}

void vv_print_failures(vv_renderer *r)
{
    vv_error msgs[16];
    int n;
    while ((n = vv_renderer_failures(r, msgs, 16)) > 0)
        for (int i = 0; i < n; i++)
            vv_log_error("warning: %s", msgs[i].msg);
}

void vv_render_opts_init(render_opts *o)
{
    memset(o, 0, sizeof *o);
    o->width = o->height = 512;
    o->frames = 1;
    o->max_wait = -1;
    o->gpu = -1;
    o->fov = 30;
    o->orbit[0] = 30;
    o->orbit[1] = 20;
    o->orbit[2] = 1.8;
    o->side[1] = VV_LABELS_SURFACE;
    o->split = 0.5;
    o->checker = 32;
    o->blend = 0.5;
    vv_render_settings_default(&o->s);
}

void vv_render_scene_close(render_scene *sc)
{
    vv_renderer_destroy(sc->r);
    vv_label_lut_destroy(sc->lut);
    free(sc->hist);
    if (sc->wf) {
        vv_world_file_free(sc->wf);
        free(sc->wf);
    } else {
        vv_tf_destroy(sc->tf);
        vv_store_close(sc->s);
    }
    memset(sc, 0, sizeof *sc);
}

int vv_is_world_path(const char *path)
{
    size_t n = strlen(path);
    return n > 5 && strcmp(path + n - 5, ".json") == 0;
}

/* The camera from the options, around the world's box. */
static int scene_view(render_scene *sc, const render_opts *o, const char *cmd)
{
    vv_error err = {0};
    vv_view *v = &sc->v;
    *v = (vv_view){.width = o->width, .height = o->height, .ortho = o->ortho, .fov_deg = o->fov};
    if (o->have_camera) {
        for (int k = 0; k < 3; k++) {
            v->eye[k] = o->camera[k];
            v->center[k] = o->camera[3 + k];
            v->up[k] = o->camera_n == 9 ? o->camera[6 + k] : (k == 2);
        }
        double diag = 0;
        for (int k = 0; k < 3; k++)
            diag += (sc->hi[k] - sc->lo[k]) * (sc->hi[k] - sc->lo[k]);
        v->ortho_height = sqrt(diag);
    } else if (o->view_name) {
        if (vv_view_named(v, o->view_name, sc->lo, sc->hi, &err) != VV_OK) {
            vv_log_error("%s: %s", cmd, err.msg);
            return 1;
        }
    } else {
        vv_view_orbit(v, sc->lo, sc->hi, o->orbit[0], o->orbit[1], o->orbit[2]);
    }
    return 0;
}

/* A world file: its volumes, lights, cuts and (unless the options give a camera) its view. */
/* The --light options as the world's lights (white, directional; none: a headlight). */
static void set_lights(const render_opts *o, vv_world *w)
{
    w->light_count = o->have_light;
    for (int i = 0; i < o->have_light; i++)
        w->lights[i] = (vv_light){.directional = 1,
                                  .vec = {o->light[i][0], o->light[i][1], o->light[i][2]},
                                  .color = {1, 1, 1},
                                  .intensity = 1};
}

static int world_scene_open(render_scene *sc, render_opts *o, const char *cmd)
{
    vv_error err = {0};
    if (o->tf || o->have_wl || o->label_names) {
        vv_log_error("%s: %s: --tf, --window-level and --label-names apply to a store; a world "
                     "file sets each volume's TF, and its label names come from its store",
                     cmd, o->store);
        return 1;
    }
    sc->wf = calloc(1, sizeof *sc->wf);
    if (sc->wf == NULL) {
        vv_log_error("%s: out of memory", cmd);
        return 1;
    }
    if (vv_world_open(sc->wf, o->store, &err) != VV_OK) {
        vv_log_error("%s: %s", cmd, err.msg);
        free(sc->wf);
        sc->wf = NULL;
        return 1;
    }
    sc->w = sc->wf->world;
    sc->s = sc->wf->stores[0];
    sc->tf = sc->wf->tfs[0];
    /* Label modes draw every volume whose store has labels (the others draw their scan);
     * --labels applies to each of their tables after the world file's own overrides. */
    int wants_labels = o->s.labels != VV_LABELS_NONE ||
                       (o->compare_view && (o->side[0] != 0 || o->side[1] != 0));
    int labelled = 0;
    for (int i = 0; wants_labels && i < sc->w.volume_count; i++) {
        if (sc->wf->lut[i] == NULL)
            continue;
        labelled++;
        sc->w.volumes[i].lut = sc->wf->lut[i];
        if (sc->wf->luts[i] && o->labels_spec &&
            vv_label_lut_apply(sc->wf->luts[i], o->labels_spec, &err) != VV_OK) {
            vv_log_error("%s: %s: volumes[%d]: %s", cmd, o->store, i, err.msg);
            return 1;
        }
    }
    if (wants_labels && labelled == 0) {
        vv_log_error("%s: %s: no volume's store has a label channel (ingest with --labels)", cmd,
                     o->store);
        return 1;
    }
    if (o->no_shading)
        for (int i = 0; i < sc->w.volume_count; i++)
            sc->w.volumes[i].shading = 0;
    /* The world's "render" and "trace" unless the command line says otherwise; --light
     * replaces its lights. */
    if (sc->wf->trace >= 0 && !o->set_trace)
        o->s.trace = sc->wf->trace;
    if (sc->wf->bounces >= 0 && !o->set_bounces)
        o->s.bounces = sc->wf->bounces;
    if (sc->wf->shadows >= 0 && !o->set_shadows)
        o->s.shadows = sc->wf->shadows;
    if (sc->wf->shadow_res >= 0 && !o->set_shadow_res)
        o->s.shadow_res = sc->wf->shadow_res;
    if (o->have_light)
        set_lights(o, &sc->w);
    vv_world_box(&sc->w, sc->lo, sc->hi);
    int own_camera = o->have_camera || o->view_name || o->have_orbit;
    if (sc->wf->have_view && !own_camera) {
        sc->v = sc->wf->view;
        if (o->have_size) {
            sc->v.width = o->width;
            sc->v.height = o->height;
        }
        if (sc->v.ortho && sc->v.ortho_height <= 0) {
            double diag = 0;
            for (int k = 0; k < 3; k++)
                diag += (sc->hi[k] - sc->lo[k]) * (sc->hi[k] - sc->lo[k]);
            sc->v.ortho_height = sqrt(diag);
        }
    } else if (scene_view(sc, o, cmd)) {
        return 1;
    }
    return 0;
}

int vv_render_scene_open(render_scene *sc, render_opts *o, const char *cmd)
{
    memset(sc, 0, sizeof *sc);
    vv_error err = {0};
    if (vv_is_world_path(o->store)) {
        if (world_scene_open(sc, o, cmd))
            goto fail;
        goto renderer;
    }
    if (vv_cli_open_store(o->store, &sc->s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(sc->s);
    sc->hist = calloc(65536, sizeof *sc->hist);
    if (sc->hist && vv_store_histogram_get(sc->s, VV_CH_SCALAR, sc->hist, 65536, &err) != VV_OK) {
        free(sc->hist);
        sc->hist = NULL;
        vv_error_clear(&err);
    }
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    int tfrc = o->have_wl ? vv_tf_window(&sc->tf, o->wl[0], o->wl[1], m, &err)
               : o->tf    ? vv_tf_load(&sc->tf, o->tf, m, sc->hist, &err)
                          : vv_tf_default(&sc->tf, m, sc->hist, &err);
    if (tfrc != VV_OK) {
        vv_log_error("%s: %s", cmd, err.msg);
        goto fail;
    }
    if (o->s.mode == VV_MODE_ISO) {
        double scale = ci->scale != 0 ? ci->scale : 1.0;
        o->s.iso = o->have_iso ? (o->iso - ci->offset) / scale
                                : vv_hist_percentile(m, sc->hist, 0.5); /* the median */
    }
    vv_world_single(&sc->w, sc->s, sc->tf);
    /* Labels are loaded with the scan only when some rendering draws them. */
    int wants_labels = o->s.labels != VV_LABELS_NONE ||
                       (o->compare_view && (o->side[0] != 0 || o->side[1] != 0));
    if (wants_labels && !m->ch[VV_CH_LABEL].present) {
        vv_log_error("%s: %s has no label channel (ingest with --labels)", cmd, o->store);
        goto fail;
    }
    if (wants_labels) {
        if (vv_label_lut_create(&sc->lut, m, o->label_names, &err) != VV_OK ||
            (o->labels_spec && vv_label_lut_apply(sc->lut, o->labels_spec, &err) != VV_OK)) {
            vv_log_error("%s: %s: %s", cmd, o->store, err.msg);
            goto fail;
        }
        sc->w.volumes[0].lut = sc->lut;
    }
    if (o->no_shading)
        sc->w.volumes[0].shading = 0;
    set_lights(o, &sc->w);
    vv_world_volume_box(&sc->w, 0, sc->lo, sc->hi);
    if (scene_view(sc, o, cmd))
        goto fail;
renderer:
    if (!o->reference) {
        vv_renderer_desc rd = {.cpu_cache_bytes = o->cpu_cache,
                               .gpu_cache_bytes = o->gpu_cache,
                               .gpu_index = o->gpu,
                               .no_gradients = !uses_gradients(o)};
        if (vv_renderer_create(&sc->r, &sc->w, &rd, &err) != VV_OK) {
            vv_log_error("%s: %s", cmd, err.msg);
            goto fail;
        }
        if (o->verbose)
            vv_log_info("GL_RENDERER %s", vv_renderer_gl_name(sc->r));
        if (o->parc_auto) {
            const char *gl = vv_renderer_gl_name(sc->r);
            o->s.parc = vv_parc_recorded_level(sc->s, gl, o->s.brute);
            if (o->s.parc < 0)
                vv_log_info("%s: %s has no PARC calibration for %s; rendering without PARC "
                            "(run 'volvault parc-calibrate')", cmd, o->store, gl);
            else if (o->verbose)
                vv_log_info("PARC level %d (recorded for %s)", o->s.parc, gl);
        }
    }
    return 0;
fail:
    vv_render_scene_close(sc);
    return 1;
}

int vv_cmd_render(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "render");
    render_opts o;
    vv_render_opts_init(&o);
    if (vv_render_opts_parse(&o, &a, NULL, NULL))
        return 2;
    if (o.store == NULL || o.out == NULL)
        return vv_args_fail(&a, "needs STORE and -o OUT.png (see 'volvault help render')");
    vv_error err = {0};
    render_scene sc;
    if (vv_render_scene_open(&sc, &o, "render")) {
        vv_mpi_abort(1);
        return 1;
    }
    int rc = 1;
    const vv_world *w = &sc.w;
    double t0 = vv_now();
    /* Under MPI: this rank draws its region of the world (rays clipped to its box), the
     * images are composited sort-last and rank 0 writes them. */
    const int ranks = vv_mpi_size(), rank = vv_mpi_rank();
    vv_mpi_part part;
    if (ranks > 1) {
        if (o.reference || !vv_mpi_draws(&o.s, o.compare_view, o.side)) {
            vv_log_error("render: %s: on %d ranks %s, nor is the CPU reference (run alone)",
                         o.store, ranks, VV_MPI_UNDRAWN);
            goto fail_all;
        }
        if (vv_mpi_partition(&sc.w, &part, &o.s, &err) != VV_OK) {
            vv_log_error("render: %s: %s", o.store, err.msg);
            goto fail_all;
        }
    }
    drawer dr = {.w = w, .r = sc.r, .reference = o.reference, .max_wait = o.max_wait,
                 .part = ranks > 1 ? &part : NULL};
    for (int i = 0; i < o.frames; i++) {
        vv_view vi = sc.v;
        if (o.frames > 1 && !o.have_camera)
            vv_view_orbit(&vi, sc.lo, sc.hi, o.orbit[0] + o.spin * i, o.orbit[1], o.orbit[2]);
        vv_image img = {0};
        double f0 = vv_now();
        if (draw_view(&dr, &o, &vi, &img, &err) != VV_OK) {
            vv_log_error("render: %s", err.msg);
            vv_image_free(&img);
            goto done;
        }
        dr.total_ms += (vv_now() - f0) * 1e3;
        char path[4096];
        frame_path(path, sizeof path, o.out, o.frames, i);
        if (rank == 0 && vv_image_write_png(&img, w->background, path, &err) != VV_OK) {
            vv_log_error("render: %s", err.msg);
            vv_image_free(&img);
            goto done;
        }
        vv_image_free(&img);
        const vv_frame_stats st = dr.st;
        if (o.verbose && !o.reference && rank == 0) {
            vv_log_info("frame %d: %d leaves (%d empty), %d desired, %d resident, levels %d..%d, "
                        "%d uploads, %d pending, select %.1f ms, upload %.1f ms, gpu %.1f ms, "
                        "total %.1f ms%s",
                        st.frame, st.leaves, st.empty_leaves, st.desired, st.resident,
                        st.finest_level, st.coarsest_level, st.uploads, st.pending,
                        st.ms_select, st.ms_upload, st.ms_gpu, st.ms_total,
                        st.converged ? ", converged" : "");
            if (st.parc_level >= 0)
                vv_log_info("PARC level %d: %d boxes, cells %.1f ms, faces %.1f ms", st.parc_level,
                            st.parc_boxes, st.ms_cells, st.ms_poly);
            if (o.s.trace)
                vv_log_info("ray tracer: shadow grids %.1f ms", st.ms_shadows);
        }
    }
    if (o.reference) {
        printf("rendered %s -> %s with the CPU reference: %dx%d, %.2f s\n", o.store, o.out,
               sc.v.width, sc.v.height, vv_now() - t0);
        rc = 0;
        goto done;
    }
    const vv_frame_stats st = dr.st;
    double total_ms = dr.total_ms, last_ms = dr.last_ms, gpu_ms = dr.gpu_ms,
           samples = dr.samples;
    if (ranks > 1) {
        /* Every rank's figures beside each other, rank 0 first. */
        printf("rank %d of %d: region (%g, %g, %g) .. (%g, %g, %g), %d bricks drawn, final "
               "frames %.1f ms (GPU %.1f ms, %.2f Msamples), compositing %.1f ms and %llu bytes "
               "sent per image\n",
               rank, ranks, part.lo[0], part.lo[1], part.lo[2], part.hi[0], part.hi[1],
               part.hi[2], st.resident, last_ms / o.frames, gpu_ms / o.frames,
               (double)st.samples / 1e6, dr.comp_ms / o.frames,
               (unsigned long long)(dr.sent / (uint64_t)o.frames));
        fflush(stdout);
        if (rank != 0) {
            rc = 0;
            goto done;
        }
    }
    char b1[32], b2[32];
    printf("rendered %s -> %s: %dx%d, %d image(s), levels %d..%d (pixel error %g), %d holes, "
           "%d bricks drawn of %d wanted%s, "
           "%llu loaded (%s in CPU cache, %d/%d GPU slots), %s, %.1f ms per image, final frames "
           "%.1f ms (GPU %.1f ms, %.1f Msamples/s), peak RSS %s\n",
           o.store, o.out, sc.v.width, sc.v.height, o.frames, st.finest_level, st.coarsest_level,
           st.pixel_error, st.holes, st.resident, st.desired,
           st.failed ? " (bad bricks drawn from their ancestors)" : "",
           (unsigned long long)st.loads,
           vv_format_bytes(b1, sizeof b1, st.cpu_bytes), st.gpu_slots_used, st.gpu_slots,
           st.converged    ? "converged"
           : st.atlas_full ? "not converged (the GPU cache is full: raise --gpu-cache)"
                           : "not converged (--max-wait or cache limits)",
           total_ms / o.frames, last_ms / o.frames, gpu_ms / o.frames,
           gpu_ms > 0 ? samples / (gpu_ms * 1e-3) / 1e6 : 0.0,
           vv_format_bytes(b2, sizeof b2, vv_peak_rss_bytes()));
    rc = 0;
done:
    vv_render_scene_close(&sc);
    return rc;
fail_all:
    /* One rank's failure ends all of them (the others would wait in the compositing). */
    vv_render_scene_close(&sc);
    vv_mpi_abort(1);
    return 1;
}
