/* volvault serve: the view state a page sends (docs/SERVE.md) and the server's parts. */
#ifndef VV_APPS_SERVE_H
#define VV_APPS_SERVE_H

#include <stddef.h>
#include <stdint.h>

#include "render_cli.h"

/* Limits of what a request may ask. */
#define VV_SERVE_MAX_BODY (64 * 1024) /* bytes of a request body */
#define VV_SERVE_MAX_SIDE 4096        /* pixels of a screenshot's side */
#define VV_SERVE_MAX_VIEW 2048        /* pixels of an interactive or final frame's side */
#define VV_SERVE_TILE 512             /* screenshots are rendered in tiles of this side */
#define VV_SERVE_MAX_SPEC 4096        /* bytes of a label override list */

enum { VV_Q_INTERACTIVE = 0, VV_Q_FINAL, VV_Q_SCREENSHOT };

/* Everything a frame depends on: one client's view of one store. */
typedef struct vv_serve_state {
    int store;            /* index among the stores named at start */
    vv_view view;         /* size and camera */
    int have_orbit;       /* camera given as orbit angles around the volume instead */
    double orbit[3];      /* azimuth, elevation (degrees), distance (box diagonals) */
    vv_render_settings s; /* mode, pixel error, label mode and channel */
    int have_iso;
    double iso_value; /* iso mode: in original units */
    int shading;
    int trace;     /* the ray tracer for frames that are not interactive */
    unsigned mesh_off; /* a world's meshes hidden by the viewer (bit per mesh) */
    char *tf_json; /* the TF document (docs/TRANSFER_FUNCTIONS.md), NULL: the default */
    char labels_spec[VV_SERVE_MAX_SPEC]; /* vv_label_lut_apply overrides, "" none */
    int compare;                         /* 0 none, else 1 + vv_compose_mode */
    double compare_param;
    int side[2]; /* left, right: vv_label_mode or VV_SIDE_LABEL2 */
    vv_cut cuts[VV_MAX_CUTS];
    int cut_count;
    int quality; /* VV_Q_... */
    int png;     /* lossless frames */
    int jpeg_quality;
} vv_serve_state;

/* Parses a view state; every error names the field. nstores bounds "store". The state owns
 * tf_json (vv_serve_state_free). */
int vv_serve_state_parse(vv_serve_state *st, const char *json, size_t len, int nstores,
                         vv_error *err);
void vv_serve_state_free(vv_serve_state *st);

/* Encoders of 8-bit RGB frames into memory (*out malloc'd). */
int vv_encode_jpeg(const uint8_t *rgb, int w, int h, int quality, uint8_t **out, size_t *len,
                   vv_error *err);
int vv_encode_png(const uint8_t *rgb, int w, int h, uint8_t **out, size_t *len, vv_error *err);

#endif
