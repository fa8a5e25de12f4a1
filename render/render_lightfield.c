/* Light-field display output (docs/ALGORITHMS.md, "Light-field display geometry"): display
 * descriptions, projector and observer views, the packed frame stream with its colour-encoded
 * header, and quilt views for multi-view displays. */
#define _GNU_SOURCE
#include "render_private.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double deg = M_PI / 180.0;

static int bad(vv_error *err, const char *name, const char *path, const char *what)
{
    return vv_error_set(err, VV_EFORMAT, 0, "%s: %s: %s", name, path, what);
}

/* A number field in [lo, hi]; absent fields keep *out (when have_default). */
static int num(json_t *o, const char *key, double lo, double hi, int have_default, double *out,
               const char *name, vv_error *err)
{
    json_t *v = json_object_get(o, key);
    if (v == NULL) {
        if (have_default)
            return VV_OK;
        return bad(err, name, key, "missing");
    }
    if (!json_is_number(v))
        return bad(err, name, key, "wants a number");
    double x = json_number_value(v);
    if (!(x >= lo && x <= hi)) {
        char what[128];
        snprintf(what, sizeof what, "%g is outside %g..%g", x, lo, hi);
        return bad(err, name, key, what);
    }
    *out = x;
    return VV_OK;
}

static int int_pair(json_t *o, const char *key, int lo, int hi, int have_default, int out[2],
                    const char *name, vv_error *err)
{
    json_t *v = json_object_get(o, key);
    if (v == NULL)
        return have_default ? VV_OK : bad(err, name, key, "missing");
    char path[64];
    if (!json_is_array(v) || json_array_size(v) != 2)
        return bad(err, name, key, "wants [width, height]");
    for (int k = 0; k < 2; k++) {
        json_t *e = json_array_get(v, (size_t)k);
        snprintf(path, sizeof path, "%s[%d]", key, k);
        if (!json_is_integer(e) || json_integer_value(e) < lo || json_integer_value(e) > hi) {
            char what[96];
            snprintf(what, sizeof what, "wants an integer %d..%d", lo, hi);
            return bad(err, name, path, what);
        }
        out[k] = (int)json_integer_value(e);
    }
    return VV_OK;
}

int vv_display_parse(vv_display *d, const char *json, size_t len, const char *name,
                     vv_error *err)
{
    memset(d, 0, sizeof *d);
    json_error_t je;
    json_t *root = json_loadb(json, len, 0, &je);
    if (root == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: line %d: %s", name, je.line, je.text);
    int rc = VV_OK;
    double projectors = 0, spacing = 0;
    int size[2] = {0, 0}, frame[2] = {1280, 1024};
    double header = 64;
    d->viewer_height = 0;
    d->accuracy_deg = 0;
    if (!json_is_object(root)) {
        rc = bad(err, name, "(top)", "wants an object");
        goto done;
    }
    json_t *nm = json_object_get(root, "name");
    if (nm && !json_is_string(nm)) {
        rc = bad(err, name, "name", "wants a string");
        goto done;
    }
    snprintf(d->name, sizeof d->name, "%s", nm ? json_string_value(nm) : "");
    if ((rc = num(root, "projectors", 1, 1024, 0, &projectors, name, err)) != VV_OK ||
        (rc = int_pair(root, "projector_size", 1, 8192, 0, size, name, err)) != VV_OK ||
        (rc = num(root, "screen_pixel_mm", 1e-3, 1e3, 0, &d->pixel_mm, name, err)) != VV_OK ||
        (rc = num(root, "emitter_distance_mm", 1, 1e6, 0, &d->emitter_dist, name, err)) !=
            VV_OK ||
        (rc = num(root, "viewer_distance_mm", 1, 1e6, 0, &d->viewer_dist, name, err)) != VV_OK ||
        (rc = num(root, "viewer_height_mm", -1e6, 1e6, 1, &d->viewer_height, name, err)) !=
            VV_OK ||
        (rc = num(root, "angular_accuracy_deg", 1e-3, 45, 1, &d->accuracy_deg, name, err)) !=
            VV_OK ||
        (rc = num(root, "emitter_spacing_mm", 1e-3, 1e6, 1, &spacing, name, err)) != VV_OK ||
        (rc = int_pair(root, "frame_size", 1, 16384, 1, frame, name, err)) != VV_OK ||
        (rc = num(root, "header_rows", 0, 4096, 1, &header, name, err)) != VV_OK)
        goto done;
    if (projectors != floor(projectors)) {
        rc = bad(err, name, "projectors", "wants an integer");
        goto done;
    }
    d->projectors = (int)projectors;
    d->width = size[0];
    d->height = size[1];
    d->screen_w = d->width * d->pixel_mm;
    d->screen_h = d->height * d->pixel_mm;
    d->frame_w = frame[0];
    d->frame_h = frame[1];
    d->header_rows = (int)header;
    d->emitter_x = malloc((size_t)d->projectors * sizeof *d->emitter_x);
    if (d->emitter_x == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        goto done;
    }
    json_t *pos = json_object_get(root, "emitter_positions_mm");
    if (pos) {
        if (!json_is_array(pos) || (int)json_array_size(pos) != d->projectors) {
            rc = bad(err, name, "emitter_positions_mm", "wants one number per projector");
            goto done;
        }
        for (int i = 0; i < d->projectors; i++) {
            json_t *e = json_array_get(pos, (size_t)i);
            if (!json_is_number(e) || (i > 0 && json_number_value(e) <= d->emitter_x[i - 1])) {
                char path[64];
                snprintf(path, sizeof path, "emitter_positions_mm[%d]", i);
                rc = bad(err, name, path, "wants numbers increasing from left to right");
                goto done;
            }
            d->emitter_x[i] = json_number_value(e);
        }
    } else {
        /* Evenly spaced, centred: the spacing given, or the one at which neighbouring beams
         * through a screen point differ by the angular accuracy. */
        if (spacing <= 0 && d->accuracy_deg <= 0) {
            rc = bad(err, name, "emitter_spacing_mm",
                     "missing (give it, emitter_positions_mm or angular_accuracy_deg)");
            goto done;
        }
        if (spacing <= 0)
            spacing = d->emitter_dist * tan(d->accuracy_deg * deg);
        for (int i = 0; i < d->projectors; i++)
            d->emitter_x[i] = (i - 0.5 * (d->projectors - 1)) * spacing;
    }
    if (d->accuracy_deg <= 0)
        d->accuracy_deg = d->projectors > 1
                              ? atan((d->emitter_x[1] - d->emitter_x[0]) / d->emitter_dist) / deg
                              : 0;
    if (d->frame_w < d->width || d->frame_h - d->header_rows < d->height) {
        rc = bad(err, name, "frame_size", "holds no projector image under the header");
        goto done;
    }
    /* The header has one cell per tile, at least 2 pixels wide. */
    if (d->header_rows < 1 || d->frame_w / vv_display_tiles(d) < 2) {
        rc = bad(err, name, "header_rows", "leaves no room for a cell per tile");
        goto done;
    }
done:
    json_decref(root);
    if (rc != VV_OK)
        vv_display_free(d);
    return rc;
}

int vv_display_load(vv_display *d, const char *path, vv_error *err)
{
    memset(d, 0, sizeof *d);
    char *buf;
    size_t len;
    int rc = vv_read_file(path, 1 << 20, &buf, &len, err);
    if (rc != VV_OK)
        return rc;
    rc = vv_display_parse(d, buf, len, path, err);
    free(buf);
    return rc;
}

void vv_display_free(vv_display *d)
{
    free(d->emitter_x);
    d->emitter_x = NULL;
}

void vv_display_projector_view(const vv_display *d, int i, const vv_view *frame,
                               double world_per_mm, vv_view *out)
{
    *out = *frame;
    out->width = d->width;
    out->height = d->height;
    out->ortho = 0;
    out->shift[0] = out->shift[1] = 0;
    out->hpo = (vv_hpo){.on = 1,
                        .emitter_x = d->emitter_x[i],
                        .emitter_dist = d->emitter_dist,
                        .viewer_dist = d->viewer_dist,
                        .viewer_height = d->viewer_height,
                        .screen_w = d->screen_w,
                        .screen_h = d->screen_h,
                        .world_per_mm = world_per_mm};
}

/* The display frame's axes in the world: right, up and the normal towards the viewers. */
static void frame_axes(const vv_view *v, double r[3], double u[3], double n[3])
{
    double f[3], len = 0;
    for (int a = 0; a < 3; a++) {
        f[a] = v->center[a] - v->eye[a];
        len += f[a] * f[a];
    }
    len = sqrt(len);
    for (int a = 0; a < 3; a++) {
        f[a] /= len;
        n[a] = -f[a];
    }
    r[0] = f[1] * v->up[2] - f[2] * v->up[1];
    r[1] = f[2] * v->up[0] - f[0] * v->up[2];
    r[2] = f[0] * v->up[1] - f[1] * v->up[0];
    len = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    for (int a = 0; a < 3; a++)
        r[a] /= len;
    u[0] = r[1] * f[2] - r[2] * f[1];
    u[1] = r[2] * f[0] - r[0] * f[2];
    u[2] = r[0] * f[1] - r[1] * f[0];
}

void vv_display_observer_view(const vv_display *d, double x_mm, const vv_view *frame,
                              double world_per_mm, vv_view *out)
{
    double r[3], u[3], n[3];
    frame_axes(frame, r, u, n);
    *out = *frame;
    out->hpo.on = 0;
    out->ortho = 0;
    out->width = d->width;
    out->height = d->height;
    /* The eye at (x, h, Dv); it looks straight at the screen plane, whose rectangle is the
     * image window: half height Hs / 2 / Dv in tangent units, moved by -(x, h). */
    for (int a = 0; a < 3; a++) {
        double e = frame->center[a] +
                   world_per_mm * (x_mm * r[a] + d->viewer_height * u[a] + d->viewer_dist * n[a]);
        out->eye[a] = e;
        out->center[a] = e - world_per_mm * d->viewer_dist * n[a];
        out->up[a] = u[a];
    }
    out->fov_deg = 2.0 * atan(0.5 * d->screen_h / d->viewer_dist) / deg;
    out->shift[0] = -x_mm / (0.5 * d->screen_w);
    out->shift[1] = -d->viewer_height / (0.5 * d->screen_h);
}

double vv_display_projector_at(const vv_display *d, double s_x, double x_mm)
{
    /* The beam from emitter e through s_x reaches the viewer line at
     * s_x + (s_x - e) * Dv / Dp = x. */
    double e = s_x - (x_mm - s_x) * d->emitter_dist / d->viewer_dist;
    const double *p = d->emitter_x;
    int n = d->projectors;
    if (n == 1)
        return e == p[0] ? 0.0 : -1.0;
    if (e < p[0])
        return (e - p[0]) / (p[1] - p[0]);
    for (int i = 0; i + 1 < n; i++)
        if (e <= p[i + 1])
            return i + (e - p[i]) / (p[i + 1] - p[i]);
    return (n - 1) + (e - p[n - 1]) / (p[n - 1] - p[n - 2]);
}

int vv_display_tiles(const vv_display *d)
{
    return (d->frame_w / d->width) * ((d->frame_h - d->header_rows) / d->height);
}

int vv_display_frame_count(const vv_display *d)
{
    int t = vv_display_tiles(d);
    return (d->projectors + t - 1) / t;
}

/* Header cell k: (id + 1) in red (low byte) and green (high byte), blue = 0x5a ^ red ^
 * green as a check; black (0, 0, 0x5a) for an unused tile. */
static void cell_box(const vv_display *d, int k, int *x0, int *x1)
{
    int t = vv_display_tiles(d), w = d->frame_w / t;
    *x0 = k * w;
    *x1 = (k + 1) * w;
}

void vv_display_pack(const vv_display *d, int f, const uint8_t *const *projector_rgb,
                     uint8_t *frame_rgb)
{
    const int W = d->frame_w, t = vv_display_tiles(d), cols = d->frame_w / d->width;
    memset(frame_rgb, 0, (size_t)W * d->frame_h * 3);
    for (int k = 0; k < t; k++) {
        int id = f * t + k;
        int v = id < d->projectors ? id + 1 : 0;
        uint8_t c[3] = {(uint8_t)(v & 255), (uint8_t)(v >> 8), 0};
        c[2] = (uint8_t)(0x5a ^ c[0] ^ c[1]);
        int x0, x1;
        cell_box(d, k, &x0, &x1);
        for (int y = 0; y < d->header_rows; y++)
            for (int x = x0; x < x1; x++)
                memcpy(frame_rgb + ((size_t)y * W + x) * 3, c, 3);
        if (id >= d->projectors)
            continue;
        int tx = (k % cols) * d->width, ty = d->header_rows + (k / cols) * d->height;
        for (int y = 0; y < d->height; y++)
            memcpy(frame_rgb + ((size_t)(ty + y) * W + tx) * 3,
                   projector_rgb[id] + (size_t)y * d->width * 3, (size_t)d->width * 3);
    }
}

int vv_display_header(const vv_display *d, const uint8_t *frame_rgb, int *ids, vv_error *err)
{
    const int t = vv_display_tiles(d);
    for (int k = 0; k < t; k++) {
        int x0, x1;
        cell_box(d, k, &x0, &x1);
        const uint8_t *c = frame_rgb + ((size_t)(d->header_rows / 2) * d->frame_w +
                                        (x0 + x1) / 2) * 3;
        if ((uint8_t)(0x5a ^ c[0] ^ c[1]) != c[2])
            return vv_error_set(err, VV_ECORRUPT, 0, "header cell %d does not decode", k);
        int v = c[0] | c[1] << 8;
        if (v > d->projectors)
            return vv_error_set(err, VV_ECORRUPT, 0, "header cell %d names projector %d of %d",
                                k, v - 1, d->projectors);
        ids[k] = v - 1;
    }
    return VV_OK;
}

void vv_display_tile(const vv_display *d, const uint8_t *frame_rgb, int k, uint8_t *rgb)
{
    const int cols = d->frame_w / d->width;
    int tx = (k % cols) * d->width, ty = d->header_rows + (k / cols) * d->height;
    for (int y = 0; y < d->height; y++)
        memcpy(rgb + (size_t)y * d->width * 3,
               frame_rgb + ((size_t)(ty + y) * d->frame_w + tx) * 3, (size_t)d->width * 3);
}

void vv_quilt_view(const vv_view *frame, int i, int n, double cone_deg, vv_view *out)
{
    double r[3], u[3], nn[3], dist = 0;
    frame_axes(frame, r, u, nn);
    for (int a = 0; a < 3; a++)
        dist += (frame->center[a] - frame->eye[a]) * (frame->center[a] - frame->eye[a]);
    dist = sqrt(dist);
    double th = n > 1 ? (-0.5 + (double)i / (n - 1)) * cone_deg * deg : 0.0;
    double off = dist * tan(th);
    double hh = tan(0.5 * (frame->fov_deg > 0 ? frame->fov_deg : 30) * deg) * dist;
    double hw = hh * frame->width / frame->height;
    *out = *frame;
    out->hpo.on = 0;
    for (int a = 0; a < 3; a++) {
        out->eye[a] = frame->eye[a] + off * r[a];
        out->center[a] = frame->center[a] + off * r[a];
    }
    out->shift[0] = frame->shift[0] - off / hw;
}
