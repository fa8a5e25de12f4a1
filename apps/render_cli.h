/* Options and scene set-up shared by the commands that ray cast a store (render,
 * parc-calibrate, lightfield). */
#ifndef VV_APPS_RENDER_CLI_H
#define VV_APPS_RENDER_CLI_H

#include "cli.h"
#include "vv_render.h"

typedef struct render_opts {
    const char *store, *out, *tf, *view_name;
    int width, height, ortho, frames, have_camera, have_orbit, reference, verbose, have_wl;
    double orbit[3], camera[9], fov, spin, iso, max_wait, wl[2];
    int have_iso, camera_n, no_shading, have_light; /* have_light: --light given, times */
    double light[VV_MAX_LIGHTS][3];
    int set_trace, set_bounces, set_shadows, set_shadow_res; /* given on the command line */
    int set_mode, set_labels_mode, set_label_channel;
    uint64_t cpu_cache, gpu_cache;
    int gpu;
    vv_render_settings s;
    const char *labels_spec, *label_names;
    int compare_view, side[2];
    double split, checker, blend;
    int parc_auto;  /* --parc auto: the level parc-calibrate recorded for this GL renderer */
    int have_size;  /* --size given */
} render_opts;

/* Defaults of every option. */
void vv_render_opts_init(render_opts *o);
/* A command's own options: 1 when arg was one of them (a->value holds its value), 0 when
 * not, -1 after vv_args_fail. */
typedef int (*vv_extra_opt_fn)(void *ctx, vv_args *a, const char *arg);
/* Parses the render options (and the command's own through extra, which may be NULL);
 * non-zero after an error line. */
int vv_render_opts_parse(render_opts *o, vv_args *a, vv_extra_opt_fn extra, void *ctx);

/* An open store with its TF, label table, one-volume world, view and GPU renderer. */
typedef struct render_scene {
    vv_world_file *wf; /* a world file (STORE ended in .json), or NULL for a store */
    vv_store *s;       /* the store, or the world's first volume's */
    vv_tf *tf;
    vv_label_lut *lut;
    uint64_t *hist;
    vv_world w;
    vv_view v;
    double lo[3], hi[3];
    vv_renderer *r;
} render_scene;

/* What a side of a comparison view shows: a vv_label_mode (0 = the scan), or label2's
 * surfaces; vv_side_names in that order. */
#define VV_SIDE_LABEL2 6
#define VV_SIDES 7
extern const char *const vv_side_names[VV_SIDES];
/* Draws one image of view v with settings s (a side of a comparison). */
typedef int (*vv_draw_fn)(void *ctx, const vv_view *v, const vv_render_settings *s,
                          vv_image *img, vv_error *err);
/* A comparison view (view: 1 + vv_compose_mode, param as vv_image_compose takes it) of the
 * two sides, each drawn by draw with s changed to show it. */
int vv_draw_compare(vv_draw_fn draw, void *ctx, const vv_view *v, const vv_render_settings *s,
                    int view, const int side[2], double param, vv_image *img, vv_error *err);

/* Prints "warning: ..." for each brick the renderer could not read since the last call. */
void vv_print_failures(vv_renderer *r);

/* Non-zero when the STORE argument names a world file (*.json). */
int vv_is_world_path(const char *path);
/* Opens o->store (a store or a world file) and sets everything up (the renderer unless o->reference); prints one
 * error line naming the command and returns non-zero on failure. */
int vv_render_scene_open(render_scene *sc, render_opts *o, const char *cmd);
void vv_render_scene_close(render_scene *sc);

/* The PARC level parc-calibrate recorded in the store for a GL renderer (and brute force or
 * not), or -1 when there is none. */
int vv_parc_recorded_level(vv_store *s, const char *gl_renderer, int brute);

extern const char vv_render_options_help[];

#endif
