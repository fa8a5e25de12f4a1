/* volvault parc-calibrate: PARC's time model T = T_poly + T_ray + T_over measured per level
 * on this machine, the best level recorded in the store for the GL renderer. */
#define _DEFAULT_SOURCE
#include <ctype.h>
#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "render_cli.h"

const char vv_usage_parc[] =
    "usage: volvault parc-calibrate STORE [options] [render options]\n"
    "\n"
    "Measures polygon assisted ray casting (PARC) on this machine: for every level L (2^L\n"
    "cells per axis of the octree's root cube) the time to rasterise the non-empty cells'\n"
    "faces (T_poly), to cast the rays they bound (T_ray) and the rest of the frame (T_over:\n"
    "cell classification, working set, uploads), averaged over views turning 30 degrees\n"
    "about the world's y axis from the render options' camera, with the working set loaded.\n"
    "It prints the table, picks the level with the least total time and records it in the\n"
    "store with the GL_RENDERER, for `volvault render --parc auto`.\n"
    "  --levels LO-HI        levels measured (default 0 to the finest, at most 7)\n"
    "  --views N             views (default 12)\n"
    "  --csv FILE            the table as CSV (level -1 is the frame without PARC)\n"
    "  --no-record           measure only; the store is not written\n"
    "  --brute               calibrate PARC over brute-force sampling (the classic setting)\n"
    "                        instead of the rope-octree caster; recorded separately\n"
    "Render options (see 'volvault help render'): --size, --tf, --window-level, --mode, --iso,\n"
    "--orbit, --view, --camera, --fov, --ortho, --pixel-error, --step, --no-shading, caches.\n";

typedef struct calib_opts {
    int lo, hi, views, no_record;
    const char *csv;
} calib_opts;

static int calib_opt(void *ctx, vv_args *a, const char *arg)
{
    calib_opts *c = ctx;
    uint64_t v;
    if (vv_args_opt(a, arg, "--levels")) {
        if (a->value == NULL)
            return -1;
        /* LO-HI or one level. */
        char *end;
        unsigned long lo = strtoul(a->value, &end, 10), hi = lo;
        int ok = end != a->value && isdigit((unsigned char)a->value[0]);
        if (ok && *end == '-') {
            char *e2;
            hi = strtoul(end + 1, &e2, 10);
            ok = e2 != end + 1 && isdigit((unsigned char)end[1]);
            end = e2;
        }
        if (!ok || *end != '\0' || lo > hi || hi > 12)
            return vv_args_fail(a, "--levels wants LO-HI within 0..12, got '%s'", a->value), -1;
        c->lo = (int)lo;
        c->hi = (int)hi;
        return 1;
    }
    if (vv_args_opt(a, arg, "--views")) {
        if (vv_args_u64(a, "--views", 1, 360, &v) == 0)
            c->views = (int)v;
        return 1;
    }
    if (vv_args_opt(a, arg, "--csv")) {
        c->csv = a->value;
        return 1;
    }
    if (vv_args_flag(a, arg, "--no-record")) {
        c->no_record = 1;
        return 1;
    }
    return 0;
}

/* Turns p about the y axis through c by deg degrees. */
static void rot_y(double p[3], const double c[3], double deg, int is_dir)
{
    double a = deg * M_PI / 180.0, s = sin(a), co = cos(a);
    double x = p[0] - (is_dir ? 0 : c[0]), z = p[2] - (is_dir ? 0 : c[2]);
    p[0] = (is_dir ? 0 : c[0]) + co * x + s * z;
    p[2] = (is_dir ? 0 : c[2]) - s * x + co * z;
}

typedef struct level_time {
    int level, boxes;
    double poly, ray, over, total;
} level_time;

/* Average times of one setting over the views; every view converges first, then one frame
 * is timed. */
static int measure(render_scene *sc, const vv_render_settings *s, int views, level_time *t,
                   vv_error *err)
{
    double c[3];
    for (int a = 0; a < 3; a++)
        c[a] = 0.5 * (sc->lo[a] + sc->hi[a]);
    memset(t, 0, sizeof *t);
    t->level = s->parc;
    for (int i = 0; i < views; i++) {
        vv_view v = sc->v;
        rot_y(v.eye, c, 30.0 * i, 0);
        rot_y(v.center, c, 30.0 * i, 0);
        rot_y(v.up, c, 30.0 * i, 1);
        vv_image img = {0};
        vv_frame_stats st;
        int rc = vv_renderer_converge(sc->r, &v, s, 120, &img, &st, err);
        vv_print_failures(sc->r);
        vv_image_free(&img);
        if (rc == VV_OK)
            rc = vv_renderer_frame(sc->r, &v, s, NULL, &st, err);
        if (rc != VV_OK)
            return rc;
        t->poly += st.ms_poly;
        t->ray += st.ms_gpu;
        t->over += st.ms_total - st.ms_poly - st.ms_gpu;
        t->boxes += st.parc_boxes;
    }
    t->poly /= views;
    t->ray /= views;
    t->over /= views;
    t->boxes /= views;
    t->total = t->poly + t->ray + t->over;
    return VV_OK;
}

int vv_parc_recorded_level(vv_store *s, const char *gl_renderer, int brute)
{
    void *data;
    size_t len;
    vv_error err = {0};
    if (vv_store_aux_get(s, "parc", &data, &len, &err) != VV_OK)
        return -1;
    json_t *root = json_loadb(data, len, 0, NULL);
    free(data);
    int level = -1;
    json_t *e;
    size_t i;
    json_array_foreach(json_object_get(root, "calibrations"), i, e)
    {
        const char *gl = json_string_value(json_object_get(e, "gl_renderer"));
        if (gl && strcmp(gl, gl_renderer) == 0 &&
            json_integer_value(json_object_get(e, "brute")) == brute)
            level = (int)json_integer_value(json_object_get(e, "level"));
    }
    json_decref(root);
    return level;
}

/* Replaces this renderer's calibration in the store's "parc" record (kept for others). */
static int record(const char *path, const char *gl, int brute, int best, const render_opts *o,
                  const level_time *t, int n, vv_error *err)
{
    vv_store *s;
    int rc = vv_store_open(&s, path, VV_STORE_RDWR, 0, err);
    if (rc != VV_OK)
        return rc;
    void *data;
    size_t len;
    json_t *root = NULL;
    if (vv_store_aux_get(s, "parc", &data, &len, err) == VV_OK) {
        root = json_loadb(data, len, 0, NULL);
        free(data);
    }
    vv_error_clear(err);
    if (!json_is_object(root)) {
        json_decref(root);
        root = json_object();
    }
    json_t *list = json_object_get(root, "calibrations");
    if (!json_is_array(list)) {
        list = json_array();
        json_object_set_new(root, "calibrations", list);
    }
    for (size_t i = json_array_size(list); i-- > 0;) {
        json_t *e = json_array_get(list, i);
        const char *g = json_string_value(json_object_get(e, "gl_renderer"));
        if (g && strcmp(g, gl) == 0 && json_integer_value(json_object_get(e, "brute")) == brute)
            json_array_remove(list, i);
    }
    json_t *levels = json_array();
    for (int i = 0; i < n; i++)
        json_array_append_new(levels, json_pack("{s:i, s:i, s:f, s:f, s:f, s:f}", "level",
                                                t[i].level, "boxes", t[i].boxes, "poly_ms",
                                                t[i].poly, "ray_ms", t[i].ray, "over_ms",
                                                t[i].over, "total_ms", t[i].total));
    char when[32];
    time_t now = time(NULL);
    strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", gmtime(&now));
    json_array_append_new(list, json_pack("{s:s, s:i, s:i, s:i, s:i, s:s, s:o}", "gl_renderer",
                                          gl, "brute", brute, "level", best, "width", o->width,
                                          "height", o->height, "date", when, "levels", levels));
    char *text = json_dumps(root, JSON_COMPACT);
    json_decref(root);
    rc = text ? vv_store_aux_put(s, "parc", text, strlen(text), err)
              : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    free(text);
    vv_store_close(s);
    return rc;
}

int vv_cmd_parc_calibrate(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "parc-calibrate");
    render_opts o;
    vv_render_opts_init(&o);
    calib_opts c = {.lo = 0, .hi = -1, .views = 12};
    if (vv_render_opts_parse(&o, &a, calib_opt, &c))
        return 2;
    if (o.store == NULL)
        return vv_args_fail(&a, "needs STORE (see 'volvault help parc-calibrate')");
    if (vv_is_world_path(o.store))
        return vv_args_fail(&a, "%s: calibrates a store, not a world file (its level is kept "
                            "in the store)", o.store);
    if (o.s.labels != VV_LABELS_NONE || o.reference || o.compare_view)
        return vv_args_fail(&a, "PARC is calibrated on the scan modes with the GPU renderer");
    render_scene sc;
    if (vv_render_scene_open(&sc, &o, "parc-calibrate"))
        return 1;
    vv_error err = {0};
    int rc = 1;
    FILE *csv = NULL;
    int finest = 0;
    {
        /* The finest level: cells of one voxel. */
        const vv_store_meta *m = vv_store_meta_get(sc.s);
        uint64_t root = (uint64_t)m->brick << (m->ch[VV_CH_SCALAR].levels - 1);
        while (finest < 12 && (root >> (finest + 1)) >= 1 &&
               ((root >> (finest + 1)) << (finest + 1)) == root)
            finest++;
    }
    int hi = c.hi < 0 ? (finest < 7 ? finest : 7) : (c.hi < finest ? c.hi : finest);
    int n = hi >= c.lo ? hi - c.lo + 1 : 0;
    level_time *t = calloc((size_t)n + 1, sizeof *t);
    if (t == NULL)
        goto done;
    if (c.csv && (csv = fopen(c.csv, "w")) == NULL) {
        vv_log_error("parc-calibrate: %s: cannot write (%s)", c.csv, strerror(errno));
        goto done;
    }
    const char *gl = vv_renderer_gl_name(sc.r);
    printf("PARC calibration of %s on %s, %dx%d, %d views, %s sampling\n", o.store, gl, o.width,
           o.height, c.views, o.s.brute ? "brute-force" : "rope-octree");
    printf("%6s %8s %10s %10s %10s %11s\n", "level", "boxes", "T_poly ms", "T_ray ms",
           "T_over ms", "T_total ms");
    if (csv)
        fprintf(csv, "level,boxes,poly_ms,ray_ms,over_ms,total_ms\n");
    vv_render_settings s = o.s;
    level_time off;
    s.parc = -1;
    if (measure(&sc, &s, c.views, &off, &err) != VV_OK) {
        vv_log_error("parc-calibrate: %s", err.msg);
        goto done;
    }
    printf("%6s %8s %10.2f %10.2f %10.2f %11.2f\n", "off", "-", off.poly, off.ray, off.over,
           off.total);
    if (csv)
        fprintf(csv, "-1,0,%.3f,%.3f,%.3f,%.3f\n", off.poly, off.ray, off.over, off.total);
    int best = -1;
    /* Finest first: coarser sub-brick levels reuse its cell ranges. */
    for (int l = hi; l >= c.lo; l--) {
        s.parc = l;
        level_time *lt = &t[l - c.lo];
        if (measure(&sc, &s, c.views, lt, &err) != VV_OK) {
            vv_log_error("parc-calibrate: %s", err.msg);
            goto done;
        }
    }
    for (int i = 0; i < n; i++) {
        printf("%6d %8d %10.2f %10.2f %10.2f %11.2f\n", t[i].level, t[i].boxes, t[i].poly,
               t[i].ray, t[i].over, t[i].total);
        if (csv)
            fprintf(csv, "%d,%d,%.3f,%.3f,%.3f,%.3f\n", t[i].level, t[i].boxes, t[i].poly,
                    t[i].ray, t[i].over, t[i].total);
        if (best < 0 || t[i].total < t[best].total)
            best = i;
    }
    if (csv && fclose(csv) != 0) {
        csv = NULL;
        vv_log_error("parc-calibrate: %s: write failed", c.csv);
        goto done;
    }
    csv = NULL;
    if (best < 0) {
        vv_log_error("parc-calibrate: no level to measure (--levels %d-%d, finest %d)", c.lo,
                     c.hi, finest);
        goto done;
    }
    printf("best: level %d, %.2f ms per frame (%.2fx the frame without PARC, %.2f ms)\n",
           t[best].level, t[best].total, off.total / t[best].total, off.total);
    char glname[256];
    snprintf(glname, sizeof glname, "%s", gl);
    /* The store is written through its own read-write handle. */
    vv_render_scene_close(&sc);
    if (!c.no_record) {
        if (record(o.store, glname, o.s.brute, t[best].level, &o, t, n, &err) != VV_OK) {
            vv_log_error("parc-calibrate: %s: %s", o.store, err.msg);
            goto done;
        }
        printf("recorded level %d for %s in %s\n", t[best].level, glname, o.store);
    }
    rc = 0;
done:
    if (csv)
        fclose(csv);
    free(t);
    vv_render_scene_close(&sc);
    return rc;
}
