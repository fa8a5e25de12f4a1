/* Key-frame animation (docs/ANIMATION.md): an animation file's key frames and the state of
 * any frame between them. A key frame holds the view, and optionally a TF, label overrides,
 * world cuts, lights and volume transforms; frame f lies between key k and k + 1 at
 * u = (f - F_k) / steps_k, eased. Orientations go by quaternion slerp, the look-at point and
 * the distance from it linearly; TF points, cuts, lights and translations and scales
 * linearly when both keys have the same kind and number of them, else the earlier key's
 * state holds until the later key. Label overrides switch at the key that gives them. */
#define _GNU_SOURCE
#include "vv_render.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int fail(vv_error *err, const char *file, const char *path, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int fail(vv_error *err, const char *file, const char *path, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return vv_error_set(err, VV_EFORMAT, 0, "%s: %s: %s", file, path, msg);
}

static int only_keys(vv_error *err, const char *file, json_t *o, const char *path,
                     const char *const *keys)
{
    const char *k;
    json_t *v;
    json_object_foreach(o, k, v) {
        int ok = 0;
        for (int i = 0; keys[i] && !ok; i++)
            ok = strcmp(keys[i], k) == 0;
        if (!ok) {
            char p[512];
            snprintf(p, sizeof p, "%s%s%s", path, path[0] ? "." : "", k);
            return fail(err, file, p, "unknown field");
        }
    }
    return VV_OK;
}

/* n numbers at o[name] into out; required or not. */
static int get_vec(vv_error *err, const char *file, json_t *o, const char *name,
                   const char *path, int n, int required, double *out)
{
    json_t *v = json_object_get(o, name);
    char p[700];
    snprintf(p, sizeof p, "%.600s.%.60s", path, name);
    if (v == NULL)
        return required ? fail(err, file, p, "missing") : VV_OK;
    if (!json_is_array(v) || (int)json_array_size(v) != n)
        return fail(err, file, p, "wants %d numbers", n);
    for (int i = 0; i < n; i++) {
        json_t *x = json_array_get(v, (size_t)i);
        if (!json_is_number(x) || !isfinite(json_number_value(x)))
            return fail(err, file, p, "wants %d finite numbers", n);
        out[i] = json_number_value(x);
    }
    return VV_OK;
}

/* ---- quaternions ---- */

static void quat_from_frame(const double f[3], const double u[3], const double r[3], double q[4])
{
    /* The rotation taking (x, y, z) to (right, up, -forward): columns r, u, -f. */
    double m[3][3] = {{r[0], u[0], -f[0]}, {r[1], u[1], -f[1]}, {r[2], u[2], -f[2]}};
    double tr = m[0][0] + m[1][1] + m[2][2];
    if (tr > 0) {
        double s = sqrt(tr + 1.0) * 2;
        q[0] = 0.25 * s;
        q[1] = (m[2][1] - m[1][2]) / s;
        q[2] = (m[0][2] - m[2][0]) / s;
        q[3] = (m[1][0] - m[0][1]) / s;
    } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
        double s = sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2;
        q[0] = (m[2][1] - m[1][2]) / s;
        q[1] = 0.25 * s;
        q[2] = (m[0][1] + m[1][0]) / s;
        q[3] = (m[0][2] + m[2][0]) / s;
    } else if (m[1][1] > m[2][2]) {
        double s = sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2;
        q[0] = (m[0][2] - m[2][0]) / s;
        q[1] = (m[0][1] + m[1][0]) / s;
        q[2] = 0.25 * s;
        q[3] = (m[1][2] + m[2][1]) / s;
    } else {
        double s = sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2;
        q[0] = (m[1][0] - m[0][1]) / s;
        q[1] = (m[0][2] + m[2][0]) / s;
        q[2] = (m[1][2] + m[2][1]) / s;
        q[3] = 0.25 * s;
    }
}

/* Rotates v by unit quaternion q (w, x, y, z). */
static void quat_rotate(const double q[4], const double v[3], double out[3])
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double m[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                      {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                      {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
    for (int i = 0; i < 3; i++)
        out[i] = m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2];
}

void vv_quat_slerp(const double a[4], const double b_in[4], double u, double out[4])
{
    double b[4] = {b_in[0], b_in[1], b_in[2], b_in[3]};
    double c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    if (c < 0) { /* the shorter way round */
        for (int i = 0; i < 4; i++)
            b[i] = -b[i];
        c = -c;
    }
    double wa, wb;
    if (c > 0.9995) {
        wa = 1 - u;
        wb = u;
    } else {
        double th = acos(c), s = sin(th);
        wa = sin((1 - u) * th) / s;
        wb = sin(u * th) / s;
    }
    double n = 0;
    for (int i = 0; i < 4; i++) {
        out[i] = wa * a[i] + wb * b[i];
        n += out[i] * out[i];
    }
    n = sqrt(n);
    for (int i = 0; i < 4; i++)
        out[i] /= n;
}

static void axis_angle_quat(const double axis[3], double deg, double q[4])
{
    double n = sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
    double h = deg * M_PI / 360.0;
    q[0] = cos(h);
    for (int i = 0; i < 3; i++)
        q[i + 1] = n > 0 ? sin(h) * axis[i] / n : 0;
}

/* ---- parsing ---- */

static void normalize(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (n > 0)
        for (int i = 0; i < 3; i++)
            v[i] /= n;
}

static void cross(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

static int parse_key(vv_anim *an, json_t *o, int i, int last, vv_error *err)
{
    static const char *const keys[] = {"view", "tf", "labels", "cuts", "lights", "volumes",
                                       "steps", "easing", NULL};
    const char *file = an->file;
    char path[64], p[512];
    if (an->log_index)
        snprintf(path, sizeof path, "log[%d].state", an->log_index[i]);
    else
        snprintf(path, sizeof path, "keyframes[%d]", i);
    if (!json_is_object(o))
        return fail(err, file, path, "wants an object");
    int rc = only_keys(err, file, o, path, keys);
    if (rc != VV_OK)
        return rc;
    vv_anim_key *k = &an->keys[i];
    memset(k, 0, sizeof *k);
    /* steps: frames from this key to the next (not on the last key). */
    json_t *st = json_object_get(o, "steps");
    snprintf(p, sizeof p, "%s.steps", path);
    if (last && st)
        return fail(err, file, p, "the last key frame has no steps after it");
    if (!last) {
        if (st == NULL)
            return fail(err, file, p, "missing (frames to the next key frame, >= 1)");
        if (!json_is_integer(st) || json_integer_value(st) < 1 ||
            json_integer_value(st) > 100000)
            return fail(err, file, p, "wants a whole number of frames, 1..100000");
        k->steps = (int)json_integer_value(st);
    }
    json_t *ez = json_object_get(o, "easing");
    snprintf(p, sizeof p, "%s.easing", path);
    if (ez) {
        const char *e = json_string_value(ez);
        if (e && strcmp(e, "linear") == 0)
            k->easing = 0;
        else if (e && strcmp(e, "smooth") == 0)
            k->easing = 1;
        else
            return fail(err, file, p, "wants \"linear\" or \"smooth\"");
    }
    /* The view: eye, center, up, fov (or orbit about the scene box). */
    json_t *v = json_object_get(o, "view");
    snprintf(p, sizeof p, "%s.view", path);
    if (v == NULL)
        return fail(err, file, p, "missing (every key frame has a view)");
    static const char *const vkeys[] = {"eye", "center", "up", "fov", "orbit", NULL};
    if (!json_is_object(v))
        return fail(err, file, p, "wants an object");
    if ((rc = only_keys(err, file, v, p, vkeys)) != VV_OK)
        return rc;
    k->fov = 30;
    k->up[2] = 1;
    json_t *fov = json_object_get(v, "fov");
    if (fov) {
        if (!json_is_number(fov) || !(json_number_value(fov) >= 1 && json_number_value(fov) <= 170))
            return fail(err, file, p, "fov wants degrees, 1..170");
        k->fov = json_number_value(fov);
    }
    if (json_object_get(v, "orbit")) {
        if ((rc = get_vec(err, file, v, "orbit", p, 3, 1, k->orbit)) != VV_OK)
            return rc;
        if (!(k->orbit[2] > 0))
            return fail(err, file, p, "orbit wants [azimuth, elevation, distance > 0]");
        k->have_orbit = 1;
        if (json_object_get(v, "eye") || json_object_get(v, "center"))
            return fail(err, file, p, "orbit or eye and center, not both");
    } else if ((rc = get_vec(err, file, v, "eye", p, 3, 1, k->eye)) != VV_OK ||
               (rc = get_vec(err, file, v, "center", p, 3, 1, k->center)) != VV_OK ||
               (rc = get_vec(err, file, v, "up", p, 3, 0, k->up)) != VV_OK) {
        return rc;
    }
    /* TF: a TF object; its points are interpolated with the next key's. */
    json_t *tf = json_object_get(o, "tf");
    snprintf(p, sizeof p, "%s.tf", path);
    json_t *pts = json_is_object(tf) ? json_object_get(tf, "points") : NULL;
    if (tf && pts == NULL && json_is_object(tf) &&
        (json_object_get(tf, "preset") || json_object_get(tf, "window"))) {
        /* A preset or a window (docs/TRANSFER_FUNCTIONS.md): kept as text, not interpolated;
         * vv_tf_parse checks it when the frame is drawn. */
        if ((k->tf_json = json_dumps(tf, JSON_COMPACT)) == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        k->have_tf = 1;
        tf = NULL;
    }
    if (tf) {
        if (!json_is_array(pts) || json_array_size(pts) < 2 || json_array_size(pts) > 256)
            return fail(err, file, p, "wants a TF object with 2..256 points, a preset or a window");
        static const char *const tkeys[] = {"points", "space", NULL};
        if ((rc = only_keys(err, file, tf, p, tkeys)) != VV_OK)
            return rc;
        json_t *sp = json_object_get(tf, "space");
        if (sp && (!json_is_string(sp) || (strcmp(json_string_value(sp), "normalized") != 0 &&
                                           strcmp(json_string_value(sp), "value") != 0 &&
                                           strcmp(json_string_value(sp), "original") != 0)))
            return fail(err, file, p, "space wants \"value\" (original units) or \"normalized\"");
        k->tf_normalized = sp && strcmp(json_string_value(sp), "normalized") == 0;
        k->tf_n = (int)json_array_size(pts);
        for (int j = 0; j < k->tf_n; j++) {
            json_t *pt = json_array_get(pts, (size_t)j);
            if (!json_is_array(pt) || json_array_size(pt) != 5)
                return fail(err, file, p, "point %d wants [value, r, g, b, alpha]", j);
            for (int c = 0; c < 5; c++) {
                json_t *x = json_array_get(pt, (size_t)c);
                if (!json_is_number(x) || !isfinite(json_number_value(x)))
                    return fail(err, file, p, "point %d wants five numbers", j);
                k->tf[j][c] = json_number_value(x);
            }
        }
        k->have_tf = 1;
    }
    json_t *lab = json_object_get(o, "labels");
    snprintf(p, sizeof p, "%s.labels", path);
    if (lab) {
        if (!json_is_string(lab))
            return fail(err, file, p, "wants label overrides as a string (\"*:off,3:on\")");
        if ((k->labels = strdup(json_string_value(lab))) == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    json_t *cuts = json_object_get(o, "cuts");
    if (cuts) {
        char *text = json_dumps(cuts, JSON_COMPACT);
        snprintf(p, sizeof p, "%.400s: %.60s.cuts", file, path);
        rc = text ? vv_cuts_parse(text, strlen(text), p, k->cuts, &k->cut_count, err)
                  : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        free(text);
        if (rc != VV_OK)
            return rc;
        k->have_cuts = 1;
    }
    json_t *lights = json_object_get(o, "lights");
    snprintf(p, sizeof p, "%s.lights", path);
    if (lights) {
        if (!json_is_array(lights) || json_array_size(lights) > VV_MAX_LIGHTS)
            return fail(err, file, p, "wants a list of at most %d lights", VV_MAX_LIGHTS);
        static const char *const lkeys[] = {"direction", "color", "intensity", NULL};
        for (size_t j = 0; j < json_array_size(lights); j++) {
            json_t *l = json_array_get(lights, j);
            char lp[600];
            snprintf(lp, sizeof lp, "%s[%zu]", p, j);
            if (!json_is_object(l))
                return fail(err, file, lp, "wants {direction, color, intensity}");
            if ((rc = only_keys(err, file, l, lp, lkeys)) != VV_OK)
                return rc;
            vv_light *L = &k->lights[j];
            memset(L, 0, sizeof *L);
            L->directional = 1;
            L->color[0] = L->color[1] = L->color[2] = 1;
            L->intensity = 1;
            L->attenuation[0] = 1;
            if ((rc = get_vec(err, file, l, "direction", lp, 3, 1, L->vec)) != VV_OK ||
                (rc = get_vec(err, file, l, "color", lp, 3, 0, L->color)) != VV_OK)
                return rc;
            json_t *in = json_object_get(l, "intensity");
            if (in && (!json_is_number(in) || json_number_value(in) < 0))
                return fail(err, file, lp, "intensity wants a number >= 0");
            if (in)
                L->intensity = json_number_value(in);
            if (!(L->vec[0] * L->vec[0] + L->vec[1] * L->vec[1] + L->vec[2] * L->vec[2] > 0))
                return fail(err, file, lp, "direction is the zero vector");
        }
        k->light_count = (int)json_array_size(lights);
        k->have_lights = 1;
    }
    /* Volume transforms: per volume translate, rotate {axis, degrees} and scale, applied
     * (scale, then rotate, then translate) after the world's own placement. */
    json_t *vols = json_object_get(o, "volumes");
    snprintf(p, sizeof p, "%s.volumes", path);
    if (vols) {
        if (!json_is_array(vols) || json_array_size(vols) > VV_MAX_VOLUMES)
            return fail(err, file, p, "wants a list, one entry per volume of the scene");
        static const char *const tkeys[] = {"translate", "rotate", "scale", NULL};
        for (size_t j = 0; j < json_array_size(vols); j++) {
            json_t *t = json_array_get(vols, j);
            char tp[600];
            snprintf(tp, sizeof tp, "%s[%zu]", p, j);
            vv_anim_xform *x = &k->xf[j];
            x->q[0] = 1;
            x->s[0] = x->s[1] = x->s[2] = 1;
            if (json_is_null(t))
                continue;
            if (!json_is_object(t))
                return fail(err, file, tp, "wants {translate, rotate, scale} or null");
            if ((rc = only_keys(err, file, t, tp, tkeys)) != VV_OK ||
                (rc = get_vec(err, file, t, "translate", tp, 3, 0, x->t)) != VV_OK)
                return rc;
            json_t *sc = json_object_get(t, "scale");
            if (json_is_number(sc)) {
                x->s[0] = x->s[1] = x->s[2] = json_number_value(sc);
            } else if (sc && (rc = get_vec(err, file, t, "scale", tp, 3, 1, x->s)) != VV_OK) {
                return rc;
            }
            for (int a = 0; a < 3; a++)
                if (!(x->s[a] > 0))
                    return fail(err, file, tp, "scale wants numbers > 0");
            json_t *ro = json_object_get(t, "rotate");
            if (ro) {
                double axis[3], deg = 0;
                char rp[700];
                snprintf(rp, sizeof rp, "%s.rotate", tp);
                json_t *dg = json_is_object(ro) ? json_object_get(ro, "degrees") : NULL;
                if (!json_is_number(dg))
                    return fail(err, file, rp, "wants {\"axis\": [x, y, z], \"degrees\": D}");
                deg = json_number_value(dg);
                if ((rc = get_vec(err, file, ro, "axis", rp, 3, 1, axis)) != VV_OK)
                    return rc;
                if (!(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2] > 0))
                    return fail(err, file, rp, "axis is the zero vector");
                axis_angle_quat(axis, deg, x->q);
            }
            x->set = 1;
        }
        k->nxf = (int)json_array_size(vols);
    }
    return VV_OK;
}

/* The render settings of a log's first view state: mode, iso, shading, label mode and
 * channel, the ray tracer (-1 / NAN: not given). */
static int log_settings(vv_anim *an, json_t *st, const char *path, vv_error *err)
{
    static const char *const modes[] = {"dvr", "mip", "iso", "boundary", NULL};
    static const char *const lmodes[] = {"none", "surface", "tint", "outline", "mask", "compare",
                                         NULL};
    char p[128];
    an->set.mode = an->set.labels = an->set.label2 = an->set.shading = an->set.trace = -1;
    an->set.iso = NAN;
    const char *m = json_string_value(json_object_get(st, "mode"));
    for (int i = 0; m && modes[i]; i++)
        if (strcmp(m, modes[i]) == 0)
            an->set.mode = i;
    snprintf(p, sizeof p, "%s.state.mode", path);
    if (m && an->set.mode < 0)
        return fail(err, an->file, p, "unknown mode '%s' (dvr, mip, iso, boundary)", m);
    json_t *iso = json_object_get(st, "iso");
    if (json_is_number(iso))
        an->set.iso = json_number_value(iso);
    json_t *sh = json_object_get(st, "shading"), *tr = json_object_get(st, "trace");
    if (json_is_boolean(sh))
        an->set.shading = json_is_true(sh);
    if (json_is_boolean(tr))
        an->set.trace = json_is_true(tr);
    json_t *lab = json_object_get(st, "labels");
    const char *lm = json_string_value(json_object_get(lab, "mode"));
    for (int i = 0; lm && lmodes[i]; i++)
        if (strcmp(lm, lmodes[i]) == 0)
            an->set.labels = i;
    snprintf(p, sizeof p, "%s.state.labels.mode", path);
    if (lm && an->set.labels < 0)
        return fail(err, an->file, p, "unknown label mode '%s'", lm);
    const char *ch = json_string_value(json_object_get(lab, "channel"));
    if (ch)
        an->set.label2 = strcmp(ch, "label2") == 0;
    return VV_OK;
}

/* An interaction log (the viewer's record: every view-state change with its time in ms) as
 * key frames: entry i lands on frame round(t_i fps / 1000), the last of the entries that land
 * on one frame wins; its camera (or orbit), TF points, label overrides and cuts make the key
 * (the view state's other fields are the viewer's own and are not replayed). */
static int log_keys(vv_anim *an, json_t *lg, json_t **out, vv_error *err)
{
    const char *file = an->file;
    size_t n = json_is_array(lg) ? json_array_size(lg) : 0;
    if (n < 1 || n > 100000)
        return fail(err, file, "log", "wants a list of 1..100000 entries {\"t\", \"state\"}");
    json_t *ks = json_array();
    an->log_index = calloc(n, sizeof *an->log_index);
    if (ks == NULL || an->log_index == NULL) {
        json_decref(ks);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    long prev_frame = -1;
    double prev_t = -1;
    int rc;
    for (size_t i = 0; i < n; i++) {
        json_t *e = json_array_get(lg, i), *st = json_object_get(e, "state");
        json_t *t = json_object_get(e, "t");
        char path[64];
        snprintf(path, sizeof path, "log[%zu]", i);
        if (!json_is_object(e) || !json_is_number(t) || !json_is_object(st)) {
            json_decref(ks);
            return fail(err, file, path, "wants {\"t\": milliseconds, \"state\": a view state}");
        }
        double tm = json_number_value(t);
        if (!(tm >= 0 && tm >= prev_t && tm <= 1e9)) {
            json_decref(ks);
            return fail(err, file, path, "t: %g ms goes back in time or out of 0..1e9", tm);
        }
        prev_t = tm;
        json_t *k = json_object(), *cam = json_object_get(st, "camera");
        if (json_is_object(cam)) {
            json_t *v = json_object();
            static const char *const vk[] = {"eye", "center", "up", "fov"};
            for (int q = 0; q < 4; q++)
                if (json_object_get(cam, vk[q]))
                    json_object_set(v, vk[q], json_object_get(cam, vk[q]));
            json_object_set_new(k, "view", v);
        } else if (json_object_get(st, "orbit")) {
            json_object_set_new(k, "view", json_pack("{s:O}", "orbit", json_object_get(st, "orbit")));
        }
        json_t *tf = json_object_get(st, "tf");
        if (json_is_object(tf))
            json_object_set(k, "tf", tf);
        if (i == 0 && (rc = log_settings(an, st, path, err)) != VV_OK) {
            json_decref(k);
            json_decref(ks);
            return rc;
        }
        json_t *spec = json_object_get(json_object_get(st, "labels"), "spec");
        if (json_is_string(spec) && json_string_length(spec) > 0)
            json_object_set(k, "labels", spec);
        if (json_is_array(json_object_get(st, "cuts")))
            json_object_set(k, "cuts", json_object_get(st, "cuts"));
        long f = lround(tm * an->fps / 1000.0);
        size_t m = json_array_size(ks);
        if (m > 0 && f == prev_frame) {
            json_array_set_new(ks, m - 1, k); /* the later state of the same frame */
            an->log_index[m - 1] = (int)i;
            continue;
        }
        if (m > 0)
            json_object_set_new(json_array_get(ks, m - 1), "steps",
                                json_integer(f - prev_frame));
        json_array_append_new(ks, k);
        an->log_index[m] = (int)i;
        prev_frame = f;
    }
    *out = ks;
    return VV_OK;
}

int vv_anim_parse(vv_anim *an, const char *json, size_t len, const char *file, vv_error *err)
{
    memset(an, 0, sizeof *an);
    snprintf(an->file, sizeof an->file, "%s", file);
    json_error_t je;
    json_t *root = json_loadb(json, len, 0, &je), *made = NULL;
    if (root == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: line %d: %s", file, je.line, je.text);
    static const char *const keys[] = {"scene", "fps", "size", "keyframes", "log", NULL};
    int rc = VV_OK;
    if (!json_is_object(root)) {
        rc = fail(err, file, "(top)", "wants an object");
        goto done;
    }
    if ((rc = only_keys(err, file, root, "", keys)) != VV_OK)
        goto done;
    const char *scene = json_string_value(json_object_get(root, "scene"));
    if (scene == NULL) {
        rc = fail(err, file, "scene", "wants the path of a store or a world file");
        goto done;
    }
    const char *slash = strrchr(file, '/');
    if (scene[0] == '/' || slash == NULL)
        snprintf(an->scene, sizeof an->scene, "%s", scene);
    else
        snprintf(an->scene, sizeof an->scene, "%.*s/%s", (int)(slash - file), file, scene);
    an->fps = 25;
    json_t *fps = json_object_get(root, "fps");
    if (fps && (!json_is_integer(fps) || json_integer_value(fps) < 1 ||
                json_integer_value(fps) > 240)) {
        rc = fail(err, file, "fps", "wants a whole number of frames per second, 1..240");
        goto done;
    }
    if (fps)
        an->fps = (int)json_integer_value(fps);
    double size[2] = {512, 512};
    if ((rc = get_vec(err, file, root, "size", "", 2, 0, size)) != VV_OK)
        goto done;
    if (!(size[0] >= 16 && size[0] <= 8192 && size[1] >= 16 && size[1] <= 8192) ||
        size[0] != floor(size[0]) || size[1] != floor(size[1])) {
        rc = fail(err, file, "size", "wants [width, height] in 16..8192");
        goto done;
    }
    an->width = (int)size[0];
    an->height = (int)size[1];
    json_t *ks = json_object_get(root, "keyframes"), *lg = json_object_get(root, "log");
    if (ks && lg) {
        rc = fail(err, file, "log", "give keyframes or an interaction log, not both");
        goto done;
    }
    if (lg) {
        /* An interaction log becomes key frames at its times; ks is then owned here. */
        an->from_log = 1;
        if ((rc = log_keys(an, lg, &ks, err)) != VV_OK)
            goto done;
        made = ks;
    }
    if (!json_is_array(ks) || json_array_size(ks) < 1 ||
        json_array_size(ks) > (lg ? 100000 : 1000)) {
        rc = fail(err, file, "keyframes", "wants a list of 1..1000 key frames");
        goto done;
    }
    an->nkeys = (int)json_array_size(ks);
    if ((an->keys = calloc((size_t)an->nkeys, sizeof *an->keys)) == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        goto done;
    }
    an->frames = 1;
    for (int i = 0; i < an->nkeys && rc == VV_OK; i++) {
        rc = parse_key(an, json_array_get(ks, (size_t)i), i, i == an->nkeys - 1, err);
        an->frames += an->keys[i].steps;
    }
    if (rc == VV_OK && an->frames > 1000000)
        rc = fail(err, file, "keyframes", "%d frames; at most 1000000", an->frames);
done:
    json_decref(made);
    free(an->log_index);
    an->log_index = NULL;
    json_decref(root);
    if (rc != VV_OK)
        vv_anim_free(an);
    return rc;
}

void vv_anim_free(vv_anim *an)
{
    for (int i = 0; i < an->nkeys && an->keys; i++) {
        free(an->keys[i].labels);
        free(an->keys[i].tf_json);
    }
    free(an->keys);
    memset(an, 0, sizeof *an);
}

void vv_anim_resolve(vv_anim *an, const double lo[3], const double hi[3])
{
    for (int i = 0; i < an->nkeys; i++) {
        vv_anim_key *k = &an->keys[i];
        if (!k->have_orbit)
            continue;
        vv_view v = {.width = an->width, .height = an->height, .fov_deg = k->fov};
        vv_view_orbit(&v, lo, hi, k->orbit[0], k->orbit[1], k->orbit[2]);
        memcpy(k->eye, v.eye, sizeof k->eye);
        memcpy(k->center, v.center, sizeof k->center);
        memcpy(k->up, v.up, sizeof k->up);
        k->have_orbit = 0;
    }
}

int vv_anim_key_at(const vv_anim *an, int frame, double *u)
{
    int f = frame < 0 ? 0 : frame;
    for (int k = 0; k + 1 < an->nkeys; k++) {
        if (f < an->keys[k].steps) {
            double x = (double)f / an->keys[k].steps;
            if (an->keys[k].easing == 1)
                x = x * x * (3 - 2 * x);
            *u = x;
            return k;
        }
        f -= an->keys[k].steps;
    }
    *u = 0;
    return an->nkeys - 1;
}

/* A key's camera as a look-at point, a distance and an orientation. */
static void key_frame(const vv_anim_key *k, double q[4], double *dist)
{
    double f[3] = {k->center[0] - k->eye[0], k->center[1] - k->eye[1], k->center[2] - k->eye[2]};
    *dist = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    normalize(f);
    double r[3], u[3];
    cross(f, k->up, r);
    normalize(r);
    cross(r, f, u);
    quat_from_frame(f, u, r, q);
}

void vv_anim_view(const vv_anim *an, int frame, vv_view *v)
{
    double u;
    int k = vv_anim_key_at(an, frame, &u);
    const vv_anim_key *a = &an->keys[k], *b = k + 1 < an->nkeys ? &an->keys[k + 1] : a;
    memset(v, 0, sizeof *v);
    v->width = an->width;
    v->height = an->height;
    if (u == 0 || a == b) {
        memcpy(v->eye, a->eye, sizeof v->eye);
        memcpy(v->center, a->center, sizeof v->center);
        memcpy(v->up, a->up, sizeof v->up);
        v->fov_deg = a->fov;
        return;
    }
    double qa[4], qb[4], q[4], da, db;
    key_frame(a, qa, &da);
    key_frame(b, qb, &db);
    vv_quat_slerp(qa, qb, u, q);
    double dist = da + (db - da) * u;
    static const double zf[3] = {0, 0, -1}, yu[3] = {0, 1, 0};
    double f[3], up[3];
    quat_rotate(q, zf, f);
    quat_rotate(q, yu, up);
    for (int i = 0; i < 3; i++) {
        v->center[i] = a->center[i] + (b->center[i] - a->center[i]) * u;
        v->eye[i] = v->center[i] - f[i] * dist;
        v->up[i] = up[i];
    }
    v->fov_deg = a->fov + (b->fov - a->fov) * u;
}

/* The key that gives field `which` at or before key k (-1: none). */
static int giver(const vv_anim *an, int k, int which)
{
    for (; k >= 0; k--) {
        const vv_anim_key *x = &an->keys[k];
        if ((which == 0 && x->have_tf) || (which == 1 && x->labels) ||
            (which == 2 && x->have_cuts) || (which == 3 && x->have_lights) ||
            (which == 4 && x->nxf > 0))
            return k;
    }
    return -1;
}

int vv_anim_state(const vv_anim *an, int frame, vv_anim_state_t *st)
{
    double u;
    int k = vv_anim_key_at(an, frame, &u);
    memset(st, 0, sizeof *st);
    /* The next key that gives each field: only the very next key interpolates. */
    const vv_anim_key *b = k + 1 < an->nkeys ? &an->keys[k + 1] : NULL;
    int g;
    if ((g = giver(an, k, 0)) >= 0) {
        const vv_anim_key *a = &an->keys[g];
        st->have_tf = 1;
        st->tf_n = a->tf_n;
        st->tf_normalized = a->tf_normalized;
        st->tf_json = a->tf_json;
        int lerp = b && b->have_tf && !a->tf_json && !b->tf_json && b->tf_n == a->tf_n &&
                   b->tf_normalized == a->tf_normalized && u > 0;
        for (int j = 0; j < a->tf_n; j++)
            for (int c = 0; c < 5; c++)
                st->tf[j][c] = lerp ? a->tf[j][c] + (b->tf[j][c] - a->tf[j][c]) * u : a->tf[j][c];
    }
    if ((g = giver(an, k, 1)) >= 0)
        st->labels = an->keys[g].labels;
    if ((g = giver(an, k, 2)) >= 0) {
        const vv_anim_key *a = &an->keys[g];
        st->have_cuts = 1;
        st->cut_count = a->cut_count;
        memcpy(st->cuts, a->cuts, sizeof st->cuts);
        int lerp = b && b->have_cuts && b->cut_count == a->cut_count && u > 0;
        for (int j = 0; lerp && j < a->cut_count; j++)
            lerp = a->cuts[j].type == b->cuts[j].type &&
                   a->cuts[j].keep_outside == b->cuts[j].keep_outside;
        for (int j = 0; lerp && j < a->cut_count; j++)
            for (int c = 0; c < 3; c++) {
                st->cuts[j].a[c] = a->cuts[j].a[c] + (b->cuts[j].a[c] - a->cuts[j].a[c]) * u;
                st->cuts[j].b[c] = a->cuts[j].b[c] + (b->cuts[j].b[c] - a->cuts[j].b[c]) * u;
            }
        for (int j = 0; lerp && j < a->cut_count; j++)
            if (st->cuts[j].type == VV_CUT_PLANE)
                normalize(st->cuts[j].b);
    }
    if ((g = giver(an, k, 3)) >= 0) {
        const vv_anim_key *a = &an->keys[g];
        st->have_lights = 1;
        st->light_count = a->light_count;
        memcpy(st->lights, a->lights, sizeof st->lights);
        int lerp = b && b->have_lights && b->light_count == a->light_count && u > 0;
        for (int j = 0; lerp && j < a->light_count; j++) {
            vv_light *L = &st->lights[j];
            const vv_light *la = &a->lights[j], *lb = &b->lights[j];
            double da[3] = {la->vec[0], la->vec[1], la->vec[2]},
                   db[3] = {lb->vec[0], lb->vec[1], lb->vec[2]};
            normalize(da);
            normalize(db);
            for (int c = 0; c < 3; c++) {
                L->vec[c] = da[c] + (db[c] - da[c]) * u;
                L->color[c] = la->color[c] + (lb->color[c] - la->color[c]) * u;
            }
            normalize(L->vec);
            L->intensity = la->intensity + (lb->intensity - la->intensity) * u;
        }
    }
    if ((g = giver(an, k, 4)) >= 0) {
        const vv_anim_key *a = &an->keys[g];
        st->nxf = a->nxf;
        int lerp = b && b->nxf == a->nxf && u > 0;
        for (int j = 0; j < a->nxf; j++) {
            const vv_anim_xform *xa = &a->xf[j];
            vv_anim_xform *x = &st->xf[j];
            *x = *xa;
            if (!lerp || !xa->set)
                continue;
            const vv_anim_xform *xb = &b->xf[j];
            for (int c = 0; c < 3; c++) {
                x->t[c] = xa->t[c] + (xb->t[c] - xa->t[c]) * u;
                x->s[c] = xa->s[c] + (xb->s[c] - xa->s[c]) * u;
            }
            vv_quat_slerp(xa->q, xb->q, u, x->q);
        }
    }
    return k;
}

void vv_anim_xform_matrix(const vv_anim_xform *x, double m[16])
{
    static const double ex[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    memset(m, 0, 16 * sizeof *m);
    for (int c = 0; c < 3; c++) {
        double col[3];
        quat_rotate(x->q, ex[c], col);
        for (int r = 0; r < 3; r++)
            m[4 * r + c] = col[r] * x->s[c];
    }
    for (int r = 0; r < 3; r++)
        m[4 * r + 3] = x->t[r];
    m[15] = 1;
}
