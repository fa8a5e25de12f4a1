/* The view state of volvault serve: parsed strictly (unknown fields, wrong types and values
 * out of range are errors naming the field), so that what reaches the renderer is valid. */
#include <jansson.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "serve.h"

static int bad(vv_error *err, const char *field, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static int bad(vv_error *err, const char *field, const char *fmt, ...)
{
    char what[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    return vv_error_set(err, VV_EINVAL, 0, "view state: %s: %s", field, what);
}

static int only_keys(json_t *o, const char *field, const char *const *keys, vv_error *err)
{
    const char *k;
    json_t *v;
    json_object_foreach(o, k, v)
    {
        int ok = 0;
        for (int i = 0; keys[i]; i++)
            ok |= strcmp(k, keys[i]) == 0;
        if (!ok)
            return bad(err, field, "unknown field '%.64s'", k);
    }
    return VV_OK;
}

static int get_vec(json_t *o, const char *key, int n, double lim, double *out, vv_error *err)
{
    json_t *v = json_object_get(o, key);
    if (!json_is_array(v) || (int)json_array_size(v) != n)
        return bad(err, key, "wants %d numbers", n);
    for (int i = 0; i < n; i++) {
        json_t *e = json_array_get(v, (size_t)i);
        double x = json_number_value(e);
        if (!json_is_number(e) || !isfinite(x) || fabs(x) > lim)
            return bad(err, key, "item %d is not a number within +-%g", i, lim);
        out[i] = x;
    }
    return VV_OK;
}

static int get_num(json_t *o, const char *key, double lo, double hi, double *out, vv_error *err)
{
    json_t *v = json_object_get(o, key);
    if (v == NULL)
        return VV_OK;
    double x = json_number_value(v);
    if (!json_is_number(v) || !(x >= lo && x <= hi))
        return bad(err, key, "wants a number in %g..%g", lo, hi);
    *out = x;
    return VV_OK;
}

static int get_bool(json_t *o, const char *key, int *out, vv_error *err)
{
    json_t *v = json_object_get(o, key);
    if (v == NULL)
        return VV_OK;
    if (!json_is_boolean(v))
        return bad(err, key, "wants true or false");
    *out = json_is_true(v);
    return VV_OK;
}

/* A string among names: its index. */
static int get_enum(json_t *o, const char *key, const char *const *names, int *out, vv_error *err)
{
    json_t *v = json_object_get(o, key);
    if (v == NULL)
        return VV_OK;
    const char *x = json_string_value(v);
    for (int i = 0; x && names[i]; i++)
        if (strcmp(x, names[i]) == 0) {
            *out = i;
            return VV_OK;
        }
    char list[256] = "";
    for (int i = 0; names[i]; i++)
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", i ? ", " : "", names[i]);
    return bad(err, key, "wants one of %s", list);
}

static int parse_camera(vv_serve_state *st, json_t *c, vv_error *err)
{
    static const char *const keys[] = {"eye", "center", "up", "fov", "ortho", "height", NULL};
    vv_view *v = &st->view;
    int rc = only_keys(c, "camera", keys, err);
    if (rc == VV_OK && (rc = get_vec(c, "eye", 3, 1e12, v->eye, err)) == VV_OK &&
        (rc = get_vec(c, "center", 3, 1e12, v->center, err)) == VV_OK &&
        (rc = get_vec(c, "up", 3, 1e12, v->up, err)) == VV_OK &&
        (rc = get_num(c, "fov", 1, 170, &v->fov_deg, err)) == VV_OK &&
        (rc = get_bool(c, "ortho", &v->ortho, err)) == VV_OK)
        rc = get_num(c, "height", 1e-9, 1e12, &v->ortho_height, err);
    if (rc != VV_OK)
        return rc;
    double d = 0, u = 0, dot = 0;
    for (int a = 0; a < 3; a++) {
        double f = v->center[a] - v->eye[a];
        d += f * f;
        u += v->up[a] * v->up[a];
        dot += f * v->up[a];
    }
    if (!(d > 0) || !(u > 0))
        return bad(err, "camera", "eye and center coincide or up is zero");
    if (dot * dot > 0.999999 * d * u)
        return bad(err, "camera.up", "is parallel to the view direction");
    return VV_OK;
}

static int parse_labels(vv_serve_state *st, json_t *l, vv_error *err)
{
    static const char *const keys[] = {"mode", "channel", "spec", NULL};
    static const char *const modes[] = {"none", "surface", "tint", "outline",
                                        "mask", "compare", NULL};
    static const char *const chans[] = {"label", "label2", NULL};
    int rc = only_keys(l, "labels", keys, err), ch = 0;
    if (rc == VV_OK && (rc = get_enum(l, "mode", modes, &st->s.labels, err)) == VV_OK)
        rc = get_enum(l, "channel", chans, &ch, err);
    if (rc != VV_OK)
        return rc;
    st->s.label_channel = ch ? VV_CH_LABEL2 : VV_CH_LABEL;
    json_t *spec = json_object_get(l, "spec");
    if (spec) {
        const char *x = json_string_value(spec);
        if (x == NULL || strlen(x) >= sizeof st->labels_spec)
            return bad(err, "labels.spec", "wants a string of at most %zu bytes",
                       sizeof st->labels_spec - 1);
        snprintf(st->labels_spec, sizeof st->labels_spec, "%s", x);
    }
    return VV_OK;
}

static int parse_compare(vv_serve_state *st, json_t *c, vv_error *err)
{
    static const char *const keys[] = {"view", "param", "left", "right", NULL};
    static const char *const views[] = {"none", "side", "split", "checker", "blend", NULL};
    const char *sides[VV_SIDES + 1] = {NULL};
    for (int i = 0; i < VV_SIDES; i++)
        sides[i] = vv_side_names[i];
    int rc = only_keys(c, "compare", keys, err);
    if (rc == VV_OK)
        rc = get_enum(c, "view", views, &st->compare, err);
    const char *const names[2] = {"left", "right"};
    for (int k = 0; k < 2 && rc == VV_OK; k++)
        rc = get_enum(c, names[k], sides, &st->side[k], err);
    if (rc != VV_OK)
        return rc;
    st->compare_param = st->compare == 3 ? 16 : 0.5; /* checker cells; split, blend */
    double hi = st->compare == 3 ? 4096 : 1;
    if ((rc = get_num(c, "param", st->compare == 3 ? 1 : 0, hi, &st->compare_param, err)) != 0)
        return rc;
    return VV_OK;
}

int vv_serve_state_parse(vv_serve_state *st, const char *json, size_t len, int nstores,
                         vv_error *err)
{
    static const char *const keys[] = {
        "store",   "camera",      "orbit",        "size",   "mode",    "iso",
        "shading", "pixel_error", "tf",           "labels", "compare", "cuts",
        "quality", "format",      "jpeg_quality", "slices", "trace", "hidden_meshes", NULL};
    static const char *const modes[] = {"dvr", "mip", "iso", "boundary", NULL};
    static const char *const qualities[] = {"interactive", "final", "screenshot", NULL};
    static const char *const formats[] = {"jpeg", "png", NULL};
    memset(st, 0, sizeof *st);
    vv_render_settings_default(&st->s);
    st->view.fov_deg = 30;
    st->shading = 1;
    st->jpeg_quality = 85;
    st->side[1] = VV_LABELS_SURFACE;
    st->quality = VV_Q_FINAL;
    if (len > VV_SERVE_MAX_BODY)
        return bad(err, "(body)", "%zu bytes; at most %d", len, VV_SERVE_MAX_BODY);
    json_error_t je;
    json_t *o = json_loadb(json, len, JSON_REJECT_DUPLICATES, &je);
    if (o == NULL)
        return vv_error_set(err, VV_EINVAL, 0, "view state: line %d: %s", je.line, je.text);
    int rc = VV_OK;
    if (!json_is_object(o))
        rc = bad(err, "(body)", "wants a JSON object");
    if (rc == VV_OK)
        rc = only_keys(o, "(body)", keys, err);
    double x = 0;
    if (rc == VV_OK && (rc = get_num(o, "store", 0, nstores - 1, &x, err)) == VV_OK) {
        st->store = (int)x;
        if (x != st->store)
            rc = bad(err, "store", "wants an integer");
    }
    double size[2] = {512, 512};
    if (rc == VV_OK && json_object_get(o, "size"))
        rc = get_vec(o, "size", 2, 1e6, size, err);
    if (rc == VV_OK)
        rc = get_enum(o, "quality", qualities, &st->quality, err);
    int side = st->quality == VV_Q_SCREENSHOT ? VV_SERVE_MAX_SIDE : VV_SERVE_MAX_VIEW;
    for (int k = 0; k < 2 && rc == VV_OK; k++)
        if (!(size[k] >= 16 && size[k] <= side && size[k] == floor(size[k])))
            rc = bad(err, "size", "wants two whole numbers of pixels in 16..%d", side);
    st->view.width = (int)size[0];
    st->view.height = (int)size[1];
    json_t *cam = json_object_get(o, "camera");
    if (rc == VV_OK && cam) {
        rc = json_is_object(cam) ? parse_camera(st, cam, err)
                                 : bad(err, "camera", "wants an object");
    } else if (rc == VV_OK && json_object_get(o, "orbit")) {
        st->have_orbit = 1;
        rc = get_vec(o, "orbit", 3, 1e6, st->orbit, err);
        if (rc == VV_OK && !(st->orbit[2] > 0))
            rc = bad(err, "orbit", "wants a positive distance");
    } else if (rc == VV_OK) {
        rc = bad(err, "camera", "missing (or give orbit: [az, el, dist])");
    }
    int mode = 0;
    if (rc == VV_OK && (rc = get_enum(o, "mode", modes, &mode, err)) == VV_OK)
        st->s.mode = (vv_render_mode)mode;
    if (rc == VV_OK && json_object_get(o, "iso")) {
        st->have_iso = 1;
        rc = get_num(o, "iso", -1e30, 1e30, &st->iso_value, err);
    }
    if (rc == VV_OK)
        rc = get_bool(o, "shading", &st->shading, err);
    if (rc == VV_OK)
        rc = get_bool(o, "trace", &st->trace, err);
    json_t *hm = json_object_get(o, "hidden_meshes");
    if (rc == VV_OK && hm) {
        if (!json_is_array(hm) || json_array_size(hm) > VV_MAX_MESHES)
            rc = bad(err, "hidden_meshes", "wants a list of mesh indices 0..%d", VV_MAX_MESHES - 1);
        for (size_t i = 0; rc == VV_OK && i < json_array_size(hm); i++) {
            json_t *mi = json_array_get(hm, i);
            if (!json_is_integer(mi) || json_integer_value(mi) < 0 ||
                json_integer_value(mi) >= VV_MAX_MESHES)
                rc = bad(err, "hidden_meshes", "wants a list of mesh indices 0..%d",
                         VV_MAX_MESHES - 1);
            else
                st->mesh_off |= 1u << json_integer_value(mi);
        }
    }
    if (rc == VV_OK)
        rc = get_num(o, "pixel_error", 0, 64, &st->s.pixel_error, err);
    json_t *tf = json_object_get(o, "tf");
    if (rc == VV_OK && tf) {
        if (!json_is_object(tf))
            rc = bad(err, "tf", "wants a transfer function object");
        else if ((st->tf_json = json_dumps(tf, JSON_COMPACT)) == NULL)
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    json_t *lab = json_object_get(o, "labels");
    if (rc == VV_OK && lab)
        rc = json_is_object(lab) ? parse_labels(st, lab, err)
                                 : bad(err, "labels", "wants an object");
    json_t *cmp = json_object_get(o, "compare");
    if (rc == VV_OK && cmp)
        rc = json_is_object(cmp) ? parse_compare(st, cmp, err)
                                 : bad(err, "compare", "wants an object");
    json_t *cuts = json_object_get(o, "cuts");
    if (rc == VV_OK && cuts) {
        char *text = json_dumps(cuts, JSON_COMPACT | JSON_ENCODE_ANY);
        rc = text ? vv_cuts_parse(text, strlen(text), "view state", st->cuts, &st->cut_count, err)
                  : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        free(text);
        if (rc != VV_OK)
            err->code = VV_EINVAL;
    }
    int fmt = 0;
    if (rc == VV_OK && (rc = get_enum(o, "format", formats, &fmt, err)) == VV_OK)
        st->png = fmt == 1;
    x = st->jpeg_quality;
    if (rc == VV_OK && (rc = get_num(o, "jpeg_quality", 10, 100, &x, err)) == VV_OK)
        st->jpeg_quality = (int)x;
    json_t *sl = json_object_get(o, "slices");
    if (rc == VV_OK && sl) {
        double ix[3];
        rc = get_vec(o, "slices", 3, 1e9, ix, err); /* the page's slice positions */
    }
    json_decref(o);
    if (rc != VV_OK)
        vv_serve_state_free(st);
    return rc;
}

void vv_serve_state_free(vv_serve_state *st)
{
    free(st->tf_json);
    st->tf_json = NULL;
}
