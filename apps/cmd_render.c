/* volvault render. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "vv_render.h"

const char vv_usage_render[] =
    "usage: volvault render STORE -o OUT.png [options]\n"
    "\n"
    "Ray casts the store on the GPU (OpenGL 4.5 through EGL; Mesa's llvmpipe without a GPU),\n"
    "loading only the bricks the view and transfer function need. By default it renders until\n"
    "the working set has converged (every visible leaf drawn with its own brick).\n"
    "  --size WxH            image size (default 512x512)\n"
    "  --tf FILE|PRESET      transfer function: a .json file or ct-bone, ct-soft, mri,\n"
    "                        grayscale (default: a grayscale ramp over the histogram)\n"
    "  --window-level W,L    grayscale window and level in original units\n"
    "  --mode M              dvr (default), mip, iso, boundary (DVR with boundary\n"
    "                        enhancement and view-dependent transparency)\n"
    "  --iso V               isovalue in original units (iso mode; default: the median)\n"
    "  --orbit AZ,EL,DIST    camera around the volume: degrees, degrees, box diagonals\n"
    "                        (default 30,20,1.8)\n"
    "  --view NAME           front back left right top bottom\n"
    "  --camera EX,EY,EZ,CX,CY,CZ[,UX,UY,UZ]   eye, look-at point (and up), world units\n"
    "  --fov DEG             vertical field of view (default 30)\n"
    "  --ortho               orthographic projection\n"
    "  --frames N --spin DEG N frames turning DEG each about the vertical; OUT holds %d\n"
    "  --pixel-error E       largest projected voxel in pixels (default 1; 0 = full resolution);\n"
    "                        raised when the cut would not fit the GPU cache\n"
    "  --step S              sample distance in voxels of each node's level, 0.05..1\n"
    "                        (default 0.5; iso mode is exact up to 0.5)\n"
    "  --ert A               early ray termination opacity (default 0.99)\n"
    "  --no-jitter, --no-shading\n"
    "  --light DX,DY,DZ      a white directional light from that direction (world axes)\n"
    "                        instead of the headlight\n"
    "  --cpu-cache SIZE      decoded bricks kept in memory (default 1G)\n"
    "  --gpu-cache SIZE      brick atlas size (default 512M)\n"
    "  --max-wait S          stop refining after S seconds (default: until converged)\n"
    "  --gpu N               EGL device index (default: the surfaceless display)\n"
    "  --reference           render with the brute-force CPU reference instead\n"
    "  --verbose             print GL_RENDERER and per-frame stage timings\n";

typedef struct render_opts {
    const char *store, *out, *tf, *view_name;
    int width, height, ortho, frames, have_camera, have_orbit, reference, verbose, have_wl;
    double orbit[3], camera[9], fov, spin, iso, max_wait, wl[2];
    int have_iso, camera_n, no_shading, have_light;
    double light[3];
    uint64_t cpu_cache, gpu_cache;
    int gpu;
    vv_render_settings s;
} render_opts;

static int parse(render_opts *o, vv_args *a)
{
    const char *arg;
    while ((arg = vv_args_next(a)) != NULL && !a->bad) {
        uint64_t v;
        if (vv_args_opt(a, arg, "-o") || vv_args_opt(a, arg, "--output")) {
            o->out = a->value;
        } else if (vv_args_opt(a, arg, "--size")) {
            uint64_t wh[2];
            if (a->value && (vv_parse_u64s(a->value, wh, 2) != VV_OK || wh[0] < 1 ||
                             wh[1] < 1 || wh[0] > 16384 || wh[1] > 16384))
                return vv_args_fail(a, "--size wants WxH (1..16384), got '%s'", a->value);
            if (a->value) {
                o->width = (int)wh[0];
                o->height = (int)wh[1];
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
                             !(o->s.step_vox >= 0.05 && o->s.step_vox <= 1.0)))
                return vv_args_fail(a, "--step wants 0.05..1 voxels, got '%s'", a->value);
        } else if (vv_args_opt(a, arg, "--ert")) {
            if (a->value && (vv_parse_doubles(a->value, &o->s.ert, 1) != VV_OK ||
                             !(o->s.ert > 0 && o->s.ert <= 1)))
                return vv_args_fail(a, "--ert wants an opacity in (0, 1], got '%s'", a->value);
        } else if (vv_args_flag(a, arg, "--no-jitter")) {
            o->s.jitter = 0;
        } else if (vv_args_opt(a, arg, "--light")) {
            if (a->value && (vv_parse_doubles(a->value, o->light, 3) != VV_OK ||
                             o->light[0] * o->light[0] + o->light[1] * o->light[1] +
                                     o->light[2] * o->light[2] == 0))
                return vv_args_fail(a, "--light wants a direction DX,DY,DZ, got '%s'", a->value);
            o->have_light = 1;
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
        } else if (vv_args_flag(a, arg, "--reference")) {
            o->reference = 1;
        } else if (vv_args_flag(a, arg, "--verbose")) {
            o->verbose = 1;
        } else if (arg[0] == '-' && arg[1] != '\0') {
            return vv_args_fail(a, "unknown option %s (see 'volvault help render')", arg);
        } else if (o->store == NULL) {
            o->store = arg;
        } else {
            return vv_args_fail(a, "one store at a time ('%s' and '%s')", o->store, arg);
        }
    }
    return a->bad ? 2 : 0;
}

static int fail(const char *fmt, const char *a, const char *b)
{
    vv_log_error(fmt, a, b);
    return 1;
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

int vv_cmd_render(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "render");
    render_opts o = {0};
    o.width = o.height = 512;
    o.frames = 1;
    o.max_wait = -1;
    o.gpu = -1;
    o.fov = 30;
    o.orbit[0] = 30;
    o.orbit[1] = 20;
    o.orbit[2] = 1.8;
    vv_render_settings_default(&o.s);
    if (parse(&o, &a))
        return 2;
    if (o.store == NULL || o.out == NULL)
        return vv_args_fail(&a, "needs STORE and -o OUT.png (see 'volvault help render')");
    vv_error err = {0};
    vv_store *s = NULL;
    if (vv_store_open(&s, o.store, VV_STORE_RDONLY, 0, &err) != VV_OK) {
        vv_log_error("render: %s", err.msg);
        return 1;
    }
    const vv_store_meta *m = vv_store_meta_get(s);
    int rc = 1;
    vv_tf *tf = NULL;
    vv_renderer *r = NULL;
    uint64_t *hist = calloc(65536, sizeof *hist);
    if (!m->complete) {
        fail("render: incomplete ingest of %s; run the ingest again (%s)", m->ch[0].source,
             o.store);
        goto done;
    }
    if (hist && vv_store_histogram_get(s, VV_CH_SCALAR, hist, 65536, &err) != VV_OK) {
        free(hist);
        hist = NULL;
        vv_error_clear(&err);
    }
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    int tfrc = o.have_wl ? vv_tf_window(&tf, o.wl[0], o.wl[1], m, &err)
               : o.tf    ? vv_tf_load(&tf, o.tf, m, hist, &err)
                         : vv_tf_default(&tf, m, hist, &err);
    if (tfrc != VV_OK) {
        vv_log_error("render: %s", err.msg);
        goto done;
    }
    if (o.s.mode == VV_MODE_ISO) {
        double scale = ci->scale != 0 ? ci->scale : 1.0;
        double stored = o.have_iso ? (o.iso - ci->offset) / scale : 0.5 * (ci->vmin + ci->vmax);
        o.s.iso = stored;
    }
    vv_world w;
    vv_world_single(&w, s, tf);
    if (o.no_shading)
        w.volumes[0].shading = 0;
    if (o.have_light) {
        w.light_count = 1;
        w.lights[0] = (vv_light){.directional = 1,
                                 .vec = {o.light[0], o.light[1], o.light[2]},
                                 .color = {1, 1, 1},
                                 .intensity = 1};
    }
    double lo[3], hi[3];
    vv_world_volume_box(&w, 0, lo, hi);
    vv_view v = {.width = o.width, .height = o.height, .ortho = o.ortho, .fov_deg = o.fov};
    if (o.have_camera) {
        for (int k = 0; k < 3; k++) {
            v.eye[k] = o.camera[k];
            v.center[k] = o.camera[3 + k];
            v.up[k] = o.camera_n == 9 ? o.camera[6 + k] : (k == 2);
        }
        double diag = 0;
        for (int k = 0; k < 3; k++)
            diag += (hi[k] - lo[k]) * (hi[k] - lo[k]);
        v.ortho_height = sqrt(diag);
    } else if (o.view_name) {
        if (vv_view_named(&v, o.view_name, lo, hi, &err) != VV_OK) {
            vv_log_error("render: %s", err.msg);
            goto done;
        }
    } else {
        vv_view_orbit(&v, lo, hi, o.orbit[0], o.orbit[1], o.orbit[2]);
    }
    double t0 = vv_now();
    if (o.reference) {
        vv_image img;
        if (vv_render_reference(&img, &w, &v, &o.s, &err) != VV_OK ||
            vv_image_write_png(&img, w.background, o.out, &err) != VV_OK) {
            vv_log_error("render: %s", err.msg);
            vv_image_free(&img);
            goto done;
        }
        vv_image_free(&img);
        printf("rendered %s -> %s with the CPU reference: %dx%d, %.2f s\n", o.store, o.out,
               o.width, o.height, vv_now() - t0);
        rc = 0;
        goto done;
    }
    vv_renderer_desc rd = {.cpu_cache_bytes = o.cpu_cache,
                           .gpu_cache_bytes = o.gpu_cache,
                           .gpu_index = o.gpu};
    if (vv_renderer_create(&r, &w, &rd, &err) != VV_OK) {
        vv_log_error("render: %s", err.msg);
        goto done;
    }
    if (o.verbose)
        vv_log_info("GL_RENDERER %s", vv_renderer_gl_name(r));
    double total_ms = 0, last_ms = 0, samples = 0, gpu_ms = 0;
    vv_frame_stats st = {0};
    for (int i = 0; i < o.frames; i++) {
        vv_view vi = v;
        if (o.frames > 1 && !o.have_camera)
            vv_view_orbit(&vi, lo, hi, o.orbit[0] + o.spin * i, o.orbit[1], o.orbit[2]);
        vv_image img;
        double f0 = vv_now();
        if (vv_renderer_converge(r, &vi, &o.s, o.max_wait, &img, &st, &err) != VV_OK) {
            vv_log_error("render: %s", err.msg);
            goto done;
        }
        total_ms += (vv_now() - f0) * 1e3;
        last_ms += st.ms_total;
        gpu_ms += st.ms_gpu;
        samples += (double)st.samples;
        char path[4096];
        frame_path(path, sizeof path, o.out, o.frames, i);
        if (vv_image_write_png(&img, w.background, path, &err) != VV_OK) {
            vv_log_error("render: %s", err.msg);
            vv_image_free(&img);
            goto done;
        }
        vv_image_free(&img);
        if (o.verbose)
            vv_log_info("frame %d: %d leaves (%d empty), %d desired, %d resident, levels %d..%d, "
                        "%d uploads, %d pending, select %.1f ms, upload %.1f ms, gpu %.1f ms, "
                        "total %.1f ms%s",
                        st.frame, st.leaves, st.empty_leaves, st.desired, st.resident,
                        st.finest_level, st.coarsest_level, st.uploads, st.pending,
                        st.ms_select, st.ms_upload, st.ms_gpu, st.ms_total,
                        st.converged ? ", converged" : "");
    }
    char b1[32], b2[32];
    printf("rendered %s -> %s: %dx%d, %d image(s), levels %d..%d (pixel error %g), %d holes, "
           "%d bricks drawn of %d wanted, "
           "%llu loaded (%s in CPU cache, %d/%d GPU slots), %s, %.1f ms per image, final frames "
           "%.1f ms (GPU %.1f ms, %.1f Msamples/s), peak RSS %s\n",
           o.store, o.out, o.width, o.height, o.frames, st.finest_level, st.coarsest_level,
           st.pixel_error, st.holes, st.resident, st.desired, (unsigned long long)st.loads,
           vv_format_bytes(b1, sizeof b1, st.cpu_bytes), st.gpu_slots_used, st.gpu_slots,
           st.converged    ? "converged"
           : st.atlas_full ? "not converged (the GPU cache is full: raise --gpu-cache)"
                           : "not converged (--max-wait or cache limits)",
           total_ms / o.frames, last_ms / o.frames, gpu_ms / o.frames,
           gpu_ms > 0 ? samples / (gpu_ms * 1e-3) / 1e6 : 0.0,
           vv_format_bytes(b2, sizeof b2, vv_peak_rss_bytes()));
    rc = 0;
done:
    vv_renderer_destroy(r);
    vv_tf_destroy(tf);
    free(hist);
    vv_store_close(s);
    return rc;
}
