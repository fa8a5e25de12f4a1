/* Transfer functions: tables, presets, window/level, JSON files, O(1) emptiness. */
#define _GNU_SOURCE
#include "render_private.h"

#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct vv_tf {
    uint32_t type_max;
    float table[VV_TF_SIZE][4];
    /* Bins 0..i with alpha > 0 (docs/ALGORITHMS.md, "Transfer-function emptiness"). */
    uint32_t prefix[VV_TF_SIZE];
};

typedef struct tf_point {
    double u; /* normalised stored value 0..1 */
    float rgba[4];
} tf_point;

static uint32_t type_max_of(const vv_store_meta *m)
{
    return m->ch[VV_CH_SCALAR].type == VV_TYPE_U8 ? 255u : 65535u;
}

/* Original value -> normalised stored value. */
static double to_u(const vv_store_meta *m, double value)
{
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    double scale = ci->scale != 0 ? ci->scale : 1.0;
    return ((value - ci->offset) / scale) / (double)type_max_of(m);
}

static int cmp_point(const void *a, const void *b)
{
    double x = ((const tf_point *)a)->u, y = ((const tf_point *)b)->u;
    return x < y ? -1 : x > y;
}

static vv_tf *tf_from_points(tf_point *p, size_t n, uint32_t type_max)
{
    vv_tf *tf = calloc(1, sizeof *tf);
    if (tf == NULL)
        return NULL;
    tf->type_max = type_max;
    qsort(p, n, sizeof *p, cmp_point);
    for (int i = 0; i < VV_TF_SIZE; i++) {
        double u = (double)i / (VV_TF_SIZE - 1);
        float *o = tf->table[i];
        if (n == 0 || u <= p[0].u) {
            memcpy(o, n ? p[0].rgba : (float[4]){0, 0, 0, 0}, sizeof(float) * 4);
            /* Below the first point the TF holds the first point's colour only if that
             * point is at 0; otherwise it is transparent. */
            if (n && p[0].u > 0 && u < p[0].u)
                o[3] = 0;
        } else if (u >= p[n - 1].u) {
            memcpy(o, p[n - 1].rgba, sizeof(float) * 4);
        } else {
            size_t k = 1;
            while (p[k].u < u)
                k++;
            double span = p[k].u - p[k - 1].u, f = span > 0 ? (u - p[k - 1].u) / span : 1.0;
            for (int c = 0; c < 4; c++)
                o[c] = (float)(p[k - 1].rgba[c] + f * (p[k].rgba[c] - p[k - 1].rgba[c]));
        }
    }
    uint32_t acc = 0;
    for (int i = 0; i < VV_TF_SIZE; i++) {
        acc += tf->table[i][3] > 0;
        tf->prefix[i] = acc;
    }
    return tf;
}

const float *vv_tf_table(const vv_tf *tf)
{
    return &tf->table[0][0];
}

uint32_t vv_tf_type_max(const vv_tf *tf)
{
    return tf->type_max;
}

int vv_tf_range_empty(const vv_tf *tf, uint32_t lo, uint32_t hi)
{
    double scale = (double)(VV_TF_SIZE - 1) / tf->type_max;
    int i0 = (int)floor(lo * scale), i1 = (int)ceil(hi * scale);
    i0 = i0 < 0 ? 0 : i0 > VV_TF_SIZE - 1 ? VV_TF_SIZE - 1 : i0;
    i1 = i1 < 0 ? 0 : i1 > VV_TF_SIZE - 1 ? VV_TF_SIZE - 1 : i1;
    uint32_t before = i0 > 0 ? tf->prefix[i0 - 1] : 0;
    return tf->prefix[i1] - before == 0;
}

void vv__tf_lookup_in(const float *table, float type_max, float stored, float rgba[4])
{
    float x = stored * ((float)(VV_TF_SIZE - 1) / type_max);
    x = x < 0 ? 0 : x > VV_TF_SIZE - 1 ? VV_TF_SIZE - 1 : x;
    int i = (int)x;
    if (i > VV_TF_SIZE - 2)
        i = VV_TF_SIZE - 2;
    float f = x - (float)i;
    for (int c = 0; c < 4; c++)
        rgba[c] = table[4 * i + c] + f * (table[4 * (i + 1) + c] - table[4 * i + c]);
}

void vv_tf_lookup(const vv_tf *tf, float stored, float rgba[4])
{
    vv__tf_lookup_in(&tf->table[0][0], (float)tf->type_max, stored, rgba);
}

void vv__tf_step_rows(const float *table, double step, int rows, float *out)
{
    memcpy(out, table, VV_TF_SIZE * 4 * sizeof *out);
    for (int r = 0; r < rows; r++) {
        float *row = out + (size_t)(r + 1) * VV_TF_SIZE * 4;
        double dt = step * ldexp(1.0, r);
        for (int i = 0; i < VV_TF_SIZE; i++) {
            memcpy(row + 4 * i, table + 4 * i, 3 * sizeof *row);
            row[4 * i + 3] = (float)(1.0 - pow(1.0 - (double)table[4 * i + 3], dt));
        }
    }
}

void vv_tf_destroy(vv_tf *tf)
{
    free(tf);
}

double vv_hist_percentile(const vv_store_meta *m, const uint64_t *h, double q)
{
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    if (h == NULL)
        return ci->vmin + q * ((double)ci->vmax - ci->vmin);
    uint32_t n = type_max_of(m) + 1;
    uint64_t total = 0;
    for (uint32_t i = 1; i < n; i++)
        total += h[i];
    if (total == 0)
        return ci->vmin + q * ((double)ci->vmax - ci->vmin);
    uint64_t want = (uint64_t)ceil(q * (double)total), acc = 0;
    for (uint32_t i = 1; i < n; i++) {
        acc += h[i];
        if (acc >= want && acc > 0)
            return i;
    }
    return n - 1;
}

static int make(vv_tf **out, tf_point *p, size_t n, const vv_store_meta *m, vv_error *err)
{
    *out = tf_from_points(p, n, type_max_of(m));
    return *out ? VV_OK : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
}

static int ramp(vv_tf **out, double lo_u, double hi_u, float max_alpha, const float c0[3],
                const float c1[3], const vv_store_meta *m, vv_error *err)
{
    if (hi_u <= lo_u)
        hi_u = lo_u + 1.0 / type_max_of(m);
    tf_point p[2] = {{lo_u, {c0[0], c0[1], c0[2], 0}}, {hi_u, {c1[0], c1[1], c1[2], max_alpha}}};
    return make(out, p, 2, m, err);
}

int vv_tf_default(vv_tf **out, const vv_store_meta *m, const uint64_t *hist, vv_error *err)
{
    double tm = type_max_of(m);
    static const float k[3] = {0, 0, 0}, w[3] = {1, 1, 1};
    return ramp(out, vv_hist_percentile(m, hist, 0.01) / tm,
                vv_hist_percentile(m, hist, 0.99) / tm, 0.08f, k, w, m, err);
}

int vv_tf_window(vv_tf **out, double width, double level, const vv_store_meta *m,
                 vv_error *err)
{
    if (!(width > 0))
        return vv_error_set(err, VV_EINVAL, 0, "window width must be positive");
    static const float k[3] = {0, 0, 0}, w[3] = {1, 1, 1};
    return ramp(out, to_u(m, level - width / 2), to_u(m, level + width / 2), 1.0f, k, w, m,
                err);
}

/* A CT store of unsigned values keeps HU + 1024; a signed one keeps HU. */
static double hu_to_value(const vv_store_meta *m, double hu)
{
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    int unsigned_src = ci->offset >= 0 && !vv_type_is_signed(ci->source_type);
    return unsigned_src ? hu + 1024.0 : hu;
}

int vv_tf_preset(vv_tf **out, const char *name, const vv_store_meta *m, const uint64_t *hist,
                 vv_error *err)
{
    double tm = type_max_of(m);
    if (strcmp(name, "ct-bone") == 0 || strcmp(name, "ct-soft") == 0) {
        static const double bone[][5] = {{150, .75, .6, .5, 0},
                                         {300, .9, .8, .7, .08},
                                         {800, 1, .95, .85, .4},
                                         {2000, 1, 1, 1, .8}};
        static const double soft[][5] = {{-300, .5, .25, .2, 0},
                                         {-100, .8, .45, .35, .01},
                                         {60, .9, .6, .5, .05},
                                         {250, 1, .85, .75, .2},
                                         {1200, 1, 1, 1, .5}};
        int bonep = strcmp(name, "ct-bone") == 0;
        const double(*src)[5] = bonep ? bone : soft;
        size_t n = bonep ? 4 : 5;
        tf_point p[5];
        for (size_t i = 0; i < n; i++) {
            p[i].u = to_u(m, hu_to_value(m, src[i][0]));
            for (int c = 0; c < 4; c++)
                p[i].rgba[c] = (float)src[i][c + 1];
        }
        return make(out, p, n, m, err);
    }
    if (strcmp(name, "mri") == 0) {
        double a = vv_hist_percentile(m, hist, 0.30) / tm,
               b = vv_hist_percentile(m, hist, 0.70) / tm,
               c = vv_hist_percentile(m, hist, 0.995) / tm;
        tf_point p[3] = {{a, {.6f, .3f, .2f, 0}}, {b, {.95f, .75f, .6f, .05f}},
                         {c, {1, 1, .95f, .3f}}};
        return make(out, p, 3, m, err);
    }
    if (strcmp(name, "grayscale") == 0) {
        static const float k[3] = {0, 0, 0}, w[3] = {1, 1, 1};
        return ramp(out, vv_hist_percentile(m, hist, 0.01) / tm,
                    vv_hist_percentile(m, hist, 0.99) / tm, 0.5f, k, w, m, err);
    }
    return vv_error_set(err, VV_EINVAL, 0,
                        "unknown transfer function preset '%s' (ct-bone, ct-soft, mri, "
                        "grayscale, or a .json file)",
                        name);
}

int vv_tf_parse(vv_tf **out, const char *json, size_t len, const char *name,
                const vv_store_meta *m, const uint64_t *hist, vv_error *err)
{
    *out = NULL;
    json_error_t je;
    json_t *root = json_loadb(json, len, 0, &je);
    if (root == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s:%d: not JSON: %s", name, je.line, je.text);
    int rc = VV_OK;
    if (!json_is_object(root)) {
        rc = vv_error_set(err, VV_EFORMAT, 0, "%s: the top level must be an object", name);
        goto done;
    }
    /* Every key is one this format knows: a misspelt "space" must not silently read the
     * points in another unit. */
    static const char *const known[] = {"points", "space", "preset", "window", "level"};
    const char *key;
    json_t *val;
    json_object_foreach(root, key, val) {
        size_t k = 0;
        (void)val;
        while (k < sizeof known / sizeof known[0] && strcmp(key, known[k]) != 0)
            k++;
        if (k == sizeof known / sizeof known[0]) {
            rc = vv_error_set(err, VV_EFORMAT, 0,
                              "%s: unknown key \"%s\" (points, space, preset, window, level)",
                              name, key);
            goto done;
        }
    }
    json_t *preset = json_object_get(root, "preset");
    json_t *win = json_object_get(root, "window");
    json_t *points = json_object_get(root, "points");
    if (json_is_string(preset)) {
        rc = vv_tf_preset(out, json_string_value(preset), m, hist, err);
        goto done;
    }
    if (win) {
        json_t *lev = json_object_get(root, "level");
        if (!json_is_number(win) || !json_is_number(lev)) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: window and level must be numbers", name);
            goto done;
        }
        rc = vv_tf_window(out, json_number_value(win), json_number_value(lev), m, err);
        goto done;
    }
    json_t *space = json_object_get(root, "space");
    int normalized = 0;
    if (space) {
        const char *sv = json_string_value(space);
        if (sv && strcmp(sv, "normalized") == 0)
            normalized = 1;
        else if (!sv || strcmp(sv, "value") != 0) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: space must be \"value\" or \"normalized\"",
                              name);
            goto done;
        }
    }
    if (!json_is_array(points) || json_array_size(points) < 1 ||
        json_array_size(points) > 256) {
        rc = vv_error_set(err, VV_EFORMAT, 0,
                          "%s: needs \"points\": [[value, r, g, b, a], ...] (1 to 256 points), "
                          "\"preset\" or \"window\"/\"level\"",
                          name);
        goto done;
    }
    size_t n = json_array_size(points);
    tf_point p[256];
    for (size_t i = 0; i < n; i++) {
        json_t *e = json_array_get(points, i);
        if (!json_is_array(e) || json_array_size(e) != 5) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: points[%zu] must be [value, r, g, b, a]",
                              name, i);
            goto done;
        }
        double v[5];
        for (size_t k = 0; k < 5; k++) {
            json_t *x = json_array_get(e, k);
            if (!json_is_number(x) || !isfinite(json_number_value(x))) {
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: points[%zu][%zu] is not a number",
                                  name, i, k);
                goto done;
            }
            v[k] = json_number_value(x);
            if (k > 0 && (v[k] < 0 || v[k] > 1)) {
                rc = vv_error_set(err, VV_EFORMAT, 0,
                                  "%s: points[%zu][%zu] = %g: colour and opacity are 0..1",
                                  name, i, k, v[k]);
                goto done;
            }
        }
        p[i].u = normalized ? v[0] : to_u(m, v[0]);
        for (int c = 0; c < 4; c++)
            p[i].rgba[c] = (float)v[c + 1];
    }
    rc = make(out, p, n, m, err);
done:
    json_decref(root);
    return rc;
}

int vv_tf_load(vv_tf **out, const char *path_or_preset, const vv_store_meta *m,
               const uint64_t *hist, vv_error *err)
{
    size_t l = strlen(path_or_preset);
    if (l < 5 || strcmp(path_or_preset + l - 5, ".json") != 0)
        return vv_tf_preset(out, path_or_preset, m, hist, err);
    char *buf;
    size_t n;
    int rc = vv_read_file(path_or_preset, 1 << 20, &buf, &n, err);
    if (rc != VV_OK)
        return rc;
    rc = vv_tf_parse(out, buf, n, path_or_preset, m, hist, err);
    free(buf);
    return rc;
}
