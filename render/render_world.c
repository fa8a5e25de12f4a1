/* World files (docs/WORLD.md): the VolVis scene as JSON — units, WorldShade, lights, cuts,
 * volumes with transforms, transfer functions, shading, cuts, visibility and priority, and
 * the view. Every error names the file and the JSON path of the bad field. */
#define _GNU_SOURCE
#include "render_private.h"

#include <jansson.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct wctx {
    const char *file;
    char dir[4096]; /* folder of the file: store and TF paths are relative to it */
    vv_error *err;
} wctx;

static int fail(wctx *c, const char *path, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static int fail(wctx *c, const char *path, const char *fmt, ...)
{
    char what[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    return vv_error_set(c->err, VV_EFORMAT, 0, "%s: %s: %s", c->file, path, what);
}

/* Lengths of the units a world or a store may name, in mm. */
static const struct {
    const char *name;
    double mm;
} units[] = {{"nm", 1e-6},    {"micron", 1e-3}, {"um", 1e-3},    {"mm", 1.0},
             {"cm", 10.0},    {"m", 1000.0},    {"km", 1e6},     {"inch", 25.4},
             {"in", 25.4},    {"foot", 304.8},  {"ft", 304.8}};

int vv_unit_mm(const char *name, double *mm)
{
    for (size_t i = 0; i < sizeof units / sizeof units[0]; i++)
        if (strcmp(name, units[i].name) == 0) {
            *mm = units[i].mm;
            return VV_OK;
        }
    return VV_EINVAL;
}

static int get_vec(wctx *c, json_t *o, const char *key, const char *path, int n, int required,
                   double *out)
{
    json_t *v = json_object_get(o, key);
    char p[512];
    snprintf(p, sizeof p, "%.400s%s%.100s", path, path[0] ? "." : "", key);
    if (v == NULL)
        return required ? fail(c, p, "missing") : VV_OK;
    if (!json_is_array(v) || (int)json_array_size(v) != n)
        return fail(c, p, "wants %d numbers", n);
    for (int i = 0; i < n; i++) {
        json_t *e = json_array_get(v, (size_t)i);
        if (!json_is_number(e) || !isfinite(json_number_value(e)))
            return fail(c, p, "wants %d numbers (item %d is not one)", n, i);
        out[i] = json_number_value(e);
    }
    return VV_OK;
}

static int get_num(wctx *c, json_t *o, const char *key, const char *path, double lo, double hi,
                   int required, double *out)
{
    json_t *v = json_object_get(o, key);
    char p[512];
    snprintf(p, sizeof p, "%.400s%s%.100s", path, path[0] ? "." : "", key);
    if (v == NULL)
        return required ? fail(c, p, "missing") : VV_OK;
    if (!json_is_number(v))
        return fail(c, p, "wants a number");
    double x = json_number_value(v);
    if (!(x >= lo && x <= hi))
        return fail(c, p, "%g is outside %g..%g", x, lo, hi);
    *out = x;
    return VV_OK;
}

/* Only the named keys are accepted: a misspelt key is an error, not a silent default. */
static int only_keys(wctx *c, json_t *o, const char *path, const char *const *keys)
{
    const char *k;
    json_t *v;
    json_object_foreach(o, k, v)
    {
        int ok = 0;
        for (int i = 0; keys[i]; i++)
            ok |= strcmp(k, keys[i]) == 0;
        if (!ok) {
            char p[512];
            snprintf(p, sizeof p, "%.400s%s%.100s", path, path[0] ? "." : "", k);
            return fail(c, p, "unknown field");
        }
    }
    return VV_OK;
}

static int parse_cut(wctx *c, json_t *o, const char *path, vv_cut *cut)
{
    static const char *const keys[] = {"type", "keep", "point", "normal", "min", "max", "center",
                                       "radius", NULL};
    if (!json_is_object(o))
        return fail(c, path, "wants an object");
    int rc = only_keys(c, o, path, keys);
    if (rc != VV_OK)
        return rc;
    memset(cut, 0, sizeof *cut);
    const char *type = json_string_value(json_object_get(o, "type"));
    const char *keep = json_string_value(json_object_get(o, "keep"));
    char p[512];
    snprintf(p, sizeof p, "%.400s.keep", path);
    if (keep && strcmp(keep, "outside") == 0)
        cut->keep_outside = 1;
    else if (keep && strcmp(keep, "inside") != 0)
        return fail(c, p, "wants inside or outside");
    snprintf(p, sizeof p, "%.400s.type", path);
    if (type == NULL)
        return fail(c, p, "wants plane, box or sphere");
    if (strcmp(type, "plane") == 0) {
        cut->type = VV_CUT_PLANE;
        if ((rc = get_vec(c, o, "point", path, 3, 1, cut->a)) != VV_OK ||
            (rc = get_vec(c, o, "normal", path, 3, 1, cut->b)) != VV_OK)
            return rc;
        double n = sqrt(cut->b[0] * cut->b[0] + cut->b[1] * cut->b[1] + cut->b[2] * cut->b[2]);
        snprintf(p, sizeof p, "%.400s.normal", path);
        if (!(n > 0))
            return fail(c, p, "is the zero vector");
        for (int a = 0; a < 3; a++)
            cut->b[a] /= n;
    } else if (strcmp(type, "box") == 0) {
        cut->type = VV_CUT_BOX;
        if ((rc = get_vec(c, o, "min", path, 3, 1, cut->a)) != VV_OK ||
            (rc = get_vec(c, o, "max", path, 3, 1, cut->b)) != VV_OK)
            return rc;
        snprintf(p, sizeof p, "%.400s.max", path);
        for (int a = 0; a < 3; a++)
            if (!(cut->b[a] > cut->a[a]))
                return fail(c, p, "must exceed min on every axis");
    } else if (strcmp(type, "sphere") == 0) {
        cut->type = VV_CUT_SPHERE;
        if ((rc = get_vec(c, o, "center", path, 3, 1, cut->a)) != VV_OK ||
            (rc = get_num(c, o, "radius", path, 1e-12, 1e300, 1, &cut->b[0])) != VV_OK)
            return rc;
    } else {
        return fail(c, p, "wants plane, box or sphere, got '%s'", type);
    }
    return VV_OK;
}

static int parse_cuts(wctx *c, json_t *o, const char *path, vv_cut *cuts, int *n)
{
    json_t *v = json_object_get(o, "cuts");
    char p[512];
    snprintf(p, sizeof p, "%.400s%scuts", path, path[0] ? "." : "");
    *n = 0;
    if (v == NULL)
        return VV_OK;
    if (!json_is_array(v))
        return fail(c, p, "wants a list");
    if (json_array_size(v) > VV_MAX_CUTS)
        return fail(c, p, "holds %zu cuts; at most %d", json_array_size(v), VV_MAX_CUTS);
    for (size_t i = 0; i < json_array_size(v); i++) {
        char q[600];
        snprintf(q, sizeof q, "%.400s[%zu]", p, i);
        int rc = parse_cut(c, json_array_get(v, i), q, &cuts[i]);
        if (rc != VV_OK)
            return rc;
    }
    *n = (int)json_array_size(v);
    return VV_OK;
}

int vv_cuts_parse(const char *json, size_t len, const char *name, vv_cut *cuts, int *n,
                  vv_error *err)
{
    wctx c = {.file = name, .err = err};
    json_error_t je;
    *n = 0;
    json_t *v = json_loadb(json, len, JSON_REJECT_DUPLICATES, &je);
    if (v == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: line %d: %s", name, je.line, je.text);
    json_t *o = json_pack("{sO}", "cuts", v);
    int rc = o ? parse_cuts(&c, o, "", cuts, n)
               : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    json_decref(o);
    json_decref(v);
    return rc;
}

static void mat_mul(const double a[16], const double b[16], double out[16])
{
    double t[16];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            double s = 0;
            for (int k = 0; k < 4; k++)
                s += a[4 * i + k] * b[4 * k + j];
            t[4 * i + j] = s;
        }
    memcpy(out, t, sizeof t);
}

/* One step of a transform list as a matrix: translate, rotate (axis, degrees), scale (one
 * number or three) or matrix (16 numbers, row-major, affine). */
static int parse_step(wctx *c, json_t *o, const char *path, double m[16])
{
    static const char *const keys[] = {"translate", "rotate", "scale", "matrix", NULL};
    if (!json_is_object(o) || json_object_size(o) != 1)
        return fail(c, path, "wants one of translate, rotate, scale or matrix");
    int rc = only_keys(c, o, path, keys);
    if (rc != VV_OK)
        return rc;
    memset(m, 0, 16 * sizeof *m);
    for (int i = 0; i < 4; i++)
        m[5 * i] = 1;
    char p[512];
    if (json_object_get(o, "translate")) {
        double t[3];
        if ((rc = get_vec(c, o, "translate", path, 3, 1, t)) != VV_OK)
            return rc;
        m[3] = t[0];
        m[7] = t[1];
        m[11] = t[2];
    } else if (json_object_get(o, "scale")) {
        json_t *s = json_object_get(o, "scale");
        double v[3];
        snprintf(p, sizeof p, "%.400s.scale", path);
        if (json_is_number(s)) {
            v[0] = v[1] = v[2] = json_number_value(s);
        } else if ((rc = get_vec(c, o, "scale", path, 3, 1, v)) != VV_OK) {
            return rc;
        }
        for (int a = 0; a < 3; a++) {
            if (!(fabs(v[a]) > 0) || !isfinite(v[a]))
                return fail(c, p, "a scale of 0 (or not finite) flattens the volume");
            m[5 * a] = v[a];
        }
    } else if (json_object_get(o, "rotate")) {
        json_t *r = json_object_get(o, "rotate");
        snprintf(p, sizeof p, "%.400s.rotate", path);
        static const char *const rkeys[] = {"axis", "degrees", NULL};
        if (!json_is_object(r))
            return fail(c, p, "wants {\"axis\": [x, y, z], \"degrees\": D}");
        double ax[3], deg = 0;
        if ((rc = only_keys(c, r, p, rkeys)) != VV_OK ||
            (rc = get_vec(c, r, "axis", p, 3, 1, ax)) != VV_OK ||
            (rc = get_num(c, r, "degrees", p, -1e6, 1e6, 1, &deg)) != VV_OK)
            return rc;
        double n = sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2]);
        if (!(n > 0)) {
            char q[600];
            snprintf(q, sizeof q, "%.400s.axis", p);
            return fail(c, q, "is the zero vector");
        }
        double x = ax[0] / n, y = ax[1] / n, z = ax[2] / n, a = deg * M_PI / 180.0;
        double cs = cos(a), sn = sin(a), t = 1 - cs;
        double R[9] = {t * x * x + cs,     t * x * y - sn * z, t * x * z + sn * y,
                       t * x * y + sn * z, t * y * y + cs,     t * y * z - sn * x,
                       t * x * z - sn * y, t * y * z + sn * x, t * z * z + cs};
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                m[4 * i + j] = R[3 * i + j];
    } else {
        json_t *v = json_object_get(o, "matrix");
        snprintf(p, sizeof p, "%.400s.matrix", path);
        if (!json_is_array(v) || json_array_size(v) != 16)
            return fail(c, p, "wants 16 numbers (row-major 4x4)");
        for (int i = 0; i < 16; i++) {
            json_t *e = json_array_get(v, (size_t)i);
            if (!json_is_number(e) || !isfinite(json_number_value(e)))
                return fail(c, p, "item %d is not a number", i);
            m[i] = json_number_value(e);
        }
        if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1)
            return fail(c, p, "the last row must be 0 0 0 1 (an affine transform)");
        double det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                     m[2] * (m[4] * m[9] - m[5] * m[8]);
        if (!(fabs(det) > 1e-12))
            return fail(c, p, "is singular (determinant %g)", det);
    }
    return VV_OK;
}

/* The transform list: each step is applied after the ones before it (new transforms
 * concatenate on the left, as in VolVis). */
static int parse_transform(wctx *c, json_t *o, const char *path, double m[16])
{
    memset(m, 0, 16 * sizeof *m);
    for (int i = 0; i < 4; i++)
        m[5 * i] = 1;
    json_t *v = json_object_get(o, "transform");
    char p[512];
    snprintf(p, sizeof p, "%.400s.transform", path);
    if (v == NULL)
        return VV_OK;
    if (json_is_object(v)) {
        return parse_step(c, v, p, m);
    }
    if (!json_is_array(v))
        return fail(c, p, "wants a list of steps");
    for (size_t i = 0; i < json_array_size(v); i++) {
        char q[600];
        snprintf(q, sizeof q, "%.400s[%zu]", p, i);
        double s[16];
        int rc = parse_step(c, json_array_get(v, i), q, s);
        if (rc != VV_OK)
            return rc;
        mat_mul(s, m, m);
    }
    return VV_OK;
}

/* ---- functionally defined surfaces ---- */

typedef struct csgctx {
    wctx *c;
    vv_world *w;
    json_t *shapes;           /* named shapes */
    const char *stack[32];    /* names being compiled: a name met again is a cycle */
    int depth;
} csgctx;

/* A primitive as a quadric's 10 coefficients (x^2 y^2 z^2 xy yz xz x y z 1). */
static int parse_quadric(csgctx *x, json_t *o, const char *path, double q[10])
{
    wctx *c = x->c;
    memset(q, 0, 10 * sizeof *q);
    int rc;
    char p[512];
    json_t *v;
    if ((v = json_object_get(o, "quadric")) != NULL) {
        snprintf(p, sizeof p, "%.400s.quadric", path);
        if (!json_is_array(v) || json_array_size(v) != 10)
            return fail(c, p, "wants 10 coefficients (x^2 y^2 z^2 xy yz xz x y z 1)");
        for (int i = 0; i < 10; i++) {
            json_t *e = json_array_get(v, (size_t)i);
            if (!json_is_number(e) || !isfinite(json_number_value(e)))
                return fail(c, p, "item %d is not a number", i);
            q[i] = json_number_value(e);
        }
        int any = 0;
        for (int i = 0; i < 9; i++)
            any |= q[i] != 0;
        if (!any)
            return fail(c, p, "is constant (no surface)");
        return VV_OK;
    }
    if ((v = json_object_get(o, "sphere")) != NULL || (v = json_object_get(o, "ellipsoid"))) {
        int sphere = json_object_get(o, "sphere") != NULL;
        snprintf(p, sizeof p, "%.400s.%s", path, sphere ? "sphere" : "ellipsoid");
        double ctr[3], r[3];
        if (!json_is_object(v))
            return fail(c, p, "wants an object");
        if ((rc = get_vec(c, v, "center", p, 3, 1, ctr)) != VV_OK)
            return rc;
        if (sphere) {
            if ((rc = get_num(c, v, "radius", p, 1e-12, 1e300, 1, &r[0])) != VV_OK)
                return rc;
            r[1] = r[2] = r[0];
        } else {
            if ((rc = get_vec(c, v, "radii", p, 3, 1, r)) != VV_OK)
                return rc;
            for (int a = 0; a < 3; a++)
                if (!(r[a] > 0))
                    return fail(c, p, "radii must be > 0");
        }
        /* 1 - sum ((p - c) / r)^2, scaled by r0^2 so that a sphere reads r^2 - |p - c|^2. */
        double s = r[0] * r[0];
        q[9] = s;
        for (int a = 0; a < 3; a++) {
            double k = s / (r[a] * r[a]);
            q[a] = -k;
            q[6 + a] = 2 * k * ctr[a];
            q[9] -= k * ctr[a] * ctr[a];
        }
        return VV_OK;
    }
    if ((v = json_object_get(o, "cylinder")) != NULL) {
        snprintf(p, sizeof p, "%.400s.cylinder", path);
        double ctr[3], r;
        if (!json_is_object(v))
            return fail(c, p, "wants an object");
        const char *axis = json_string_value(json_object_get(v, "axis"));
        int ax = axis && strlen(axis) == 1 && axis[0] >= 'x' && axis[0] <= 'z' ? axis[0] - 'x' : -1;
        if (ax < 0) {
            char q2[600];
            snprintf(q2, sizeof q2, "%.400s.axis", p);
            return fail(c, q2, "wants x, y or z");
        }
        if ((rc = get_vec(c, v, "center", p, 3, 1, ctr)) != VV_OK ||
            (rc = get_num(c, v, "radius", p, 1e-12, 1e300, 1, &r)) != VV_OK)
            return rc;
        q[9] = r * r;
        for (int a = 0; a < 3; a++) {
            if (a == ax)
                continue;
            q[a] = -1;
            q[6 + a] = 2 * ctr[a];
            q[9] -= ctr[a] * ctr[a];
        }
        return VV_OK;
    }
    if ((v = json_object_get(o, "halfspace")) != NULL) {
        snprintf(p, sizeof p, "%.400s.halfspace", path);
        double pt[3], n[3];
        if (!json_is_object(v))
            return fail(c, p, "wants an object");
        if ((rc = get_vec(c, v, "point", p, 3, 1, pt)) != VV_OK ||
            (rc = get_vec(c, v, "normal", p, 3, 1, n)) != VV_OK)
            return rc;
        double l = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (!(l > 0))
            return fail(c, p, "normal is the zero vector");
        /* Inside behind the plane, as a plane cut keeps: -dot(p - point, n). */
        for (int a = 0; a < 3; a++) {
            q[6 + a] = -n[a] / l;
            q[9] += pt[a] * n[a] / l;
        }
        return VV_OK;
    }
    return fail(c, path, "wants quadric, sphere, ellipsoid, cylinder, halfspace, union, "
                "intersection, difference or ref");
}

static int csg_op(csgctx *x, const char *path, int op, int arg)
{
    vv_csg *g = &x->w->csg;
    if (g->nops == VV_MAX_CSG_OPS)
        return fail(x->c, path, "the world's surfaces need more than %d CSG steps",
                    VV_MAX_CSG_OPS);
    g->op[g->nops][0] = op;
    g->op[g->nops][1] = arg;
    g->nops++;
    return VV_OK;
}

static int csg_node(csgctx *x, json_t *o, const char *path)
{
    wctx *c = x->c;
    vv_csg *g = &x->w->csg;
    int rc;
    if (json_is_string(o) || (json_is_object(o) && json_object_get(o, "ref"))) {
        const char *name = json_is_string(o) ? json_string_value(o)
                                             : json_string_value(json_object_get(o, "ref"));
        if (name == NULL)
            return fail(c, path, "ref wants a shape's name");
        for (int i = 0; i < x->depth; i++)
            if (strcmp(x->stack[i], name) == 0)
                return fail(c, path, "shape '%s' refers to itself (a cyclic CSG)", name);
        json_t *t = json_object_get(x->shapes, name);
        if (t == NULL)
            return fail(c, path, "no shape named '%s' in shapes", name);
        if (x->depth == 32)
            return fail(c, path, "shapes nest deeper than 32");
        x->stack[x->depth++] = name;
        char p[512];
        snprintf(p, sizeof p, "shapes.%.400s", name);
        rc = csg_node(x, t, p);
        x->depth--;
        return rc;
    }
    if (!json_is_object(o))
        return fail(c, path, "wants a shape object");
    static const char *const sets[] = {"union", "intersection", "difference"};
    for (int k = 0; k < 3; k++) {
        json_t *list = json_object_get(o, sets[k]);
        if (list == NULL)
            continue;
        char p[512];
        snprintf(p, sizeof p, "%.400s.%s", path, sets[k]);
        if (!json_is_array(list) || json_array_size(list) == 0)
            return fail(c, p, "is empty (a CSG set needs shapes)");
        if (k == 2 && json_array_size(list) < 2)
            return fail(c, p, "wants a shape and what to take away from it");
        for (size_t i = 0; i < json_array_size(list); i++) {
            char q[600];
            snprintf(q, sizeof q, "%.400s[%zu]", p, i);
            if ((rc = csg_node(x, json_array_get(list, i), q)) != VV_OK)
                return rc;
            if (i == 0)
                continue;
            if (k == 2 && (rc = csg_op(x, q, VV_CSG_NEG, 0)) != VV_OK)
                return rc;
            if ((rc = csg_op(x, q, k == 0 ? VV_CSG_MAX : VV_CSG_MIN, 0)) != VV_OK)
                return rc;
        }
        return VV_OK;
    }
    /* A primitive and its perturbations. */
    if (g->nq == VV_MAX_QUADRICS)
        return fail(c, path, "the world's surfaces need more than %d quadrics", VV_MAX_QUADRICS);
    int qi = g->nq++;
    if ((rc = parse_quadric(x, o, path, g->q[qi])) != VV_OK)
        return rc;
    json_t *pert = json_object_get(o, "perturb");
    g->qpert[qi][0] = g->np;
    g->qpert[qi][1] = 0;
    if (pert) {
        char p[512];
        snprintf(p, sizeof p, "%.400s.perturb", path);
        if (!json_is_array(pert))
            return fail(c, p, "wants a list of {\"f\": F, and a primitive}");
        for (size_t i = 0; i < json_array_size(pert); i++) {
            char q[600];
            snprintf(q, sizeof q, "%.400s[%zu]", p, i);
            json_t *e = json_array_get(pert, i);
            double f = 0;
            if (!json_is_object(e))
                return fail(c, q, "wants {\"f\": F, and a primitive}");
            if ((rc = get_num(c, e, "f", q, -1e300, 1e300, 1, &f)) != VV_OK)
                return rc;
            if (g->nq == VV_MAX_QUADRICS || g->np == VV_MAX_QUADRICS)
                return fail(c, q, "the world's surfaces need more than %d quadrics",
                            VV_MAX_QUADRICS);
            int pi = g->nq++;
            if ((rc = parse_quadric(x, e, q, g->q[pi])) != VV_OK)
                return rc;
            g->pf[g->np] = f;
            g->pq[g->np] = pi;
            g->np++;
            g->qpert[qi][1]++;
        }
    }
    return csg_op(x, path, VV_CSG_PRIM, qi);
}

/* Material fields shared by volumes, surfaces and meshes: "shading": {ka, kd, ks, shininess}. */
static int parse_material(wctx *c, json_t *o, const char *path, double *ka, double *kd,
                          double *ks, double *shininess)
{
    json_t *sh = json_object_get(o, "shading");
    char p[512];
    snprintf(p, sizeof p, "%.400s.shading", path);
    if (sh == NULL)
        return VV_OK;
    static const char *const skeys[] = {"ka", "kd", "ks", "shininess", NULL};
    if (!json_is_object(sh))
        return fail(c, p, "wants {ka, kd, ks, shininess}");
    int rc;
    if ((rc = only_keys(c, sh, p, skeys)) != VV_OK ||
        (rc = get_num(c, sh, "ka", p, 0, 10, 0, ka)) != VV_OK ||
        (rc = get_num(c, sh, "kd", p, 0, 10, 0, kd)) != VV_OK ||
        (rc = get_num(c, sh, "ks", p, 0, 10, 0, ks)) != VV_OK ||
        (rc = get_num(c, sh, "shininess", p, 0, 10000, 0, shininess)) != VV_OK)
        return rc;
    return VV_OK;
}

static int parse_surfaces(vv_world_file *wf, wctx *c, json_t *root)
{
    vv_world *w = &wf->world;
    json_t *shapes = json_object_get(root, "shapes");
    if (shapes && !json_is_object(shapes))
        return fail(c, "shapes", "wants an object of named shapes");
    json_t *list = json_object_get(root, "surfaces");
    if (list == NULL)
        return VV_OK;
    if (!json_is_array(list) || json_array_size(list) > VV_MAX_SURFACES)
        return fail(c, "surfaces", "wants a list of at most %d surfaces", VV_MAX_SURFACES);
    static const char *const keys[] = {"name", "shape", "color", "opacity", "shading", "bounds",
                                       "visible", "reflectance", NULL};
    csgctx x = {.c = c, .w = w, .shapes = shapes};
    for (size_t i = 0; i < json_array_size(list); i++) {
        json_t *o = json_array_get(list, i);
        char path[64], p[512];
        snprintf(path, sizeof path, "surfaces[%zu]", i);
        if (!json_is_object(o))
            return fail(c, path, "wants an object");
        int rc = only_keys(c, o, path, keys);
        if (rc != VV_OK)
            return rc;
        vv_surface *s = &w->surfaces[i];
        const char *name = json_string_value(json_object_get(o, "name"));
        snprintf(s->name, sizeof s->name, "%s", name ? name : "");
        json_t *shape = json_object_get(o, "shape");
        snprintf(p, sizeof p, "%s.shape", path);
        if (shape == NULL)
            return fail(c, p, "missing");
        s->op0 = w->csg.nops;
        if ((rc = csg_node(&x, shape, p)) != VV_OK)
            return rc;
        s->nops = w->csg.nops - s->op0;
        /* The shaders evaluate with a stack of 16. */
        int depth = 0, most = 0;
        for (int k = s->op0; k < s->op0 + s->nops; k++) {
            int op = w->csg.op[k][0];
            depth += op == VV_CSG_PRIM ? 1 : op == VV_CSG_NEG ? 0 : -1;
            most = depth > most ? depth : most;
        }
        if (most > 16)
            return fail(c, p, "nests %d deep; at most 16", most);
        s->color[0] = s->color[1] = s->color[2] = 0.85;
        s->opacity = 1;
        s->ka = 0.3;
        s->kd = 0.7;
        s->ks = 0.4;
        s->shininess = 32;
        if ((rc = get_vec(c, o, "color", path, 3, 0, s->color)) != VV_OK ||
            (rc = get_num(c, o, "opacity", path, 0, 1, 0, &s->opacity)) != VV_OK ||
            (rc = get_num(c, o, "reflectance", path, 0, 1, 0, &s->reflectance)) != VV_OK)
            return rc;
        if ((rc = parse_material(c, o, path, &s->ka, &s->kd, &s->ks, &s->shininess)) != VV_OK)
            return rc;
        json_t *b = json_object_get(o, "bounds");
        snprintf(p, sizeof p, "%s.bounds", path);
        s->lo[0] = NAN; /* the world box, once the volumes are placed */
        if (b) {
            if (!json_is_object(b))
                return fail(c, p, "wants {\"min\": [x, y, z], \"max\": [x, y, z]}");
            if ((rc = get_vec(c, b, "min", p, 3, 1, s->lo)) != VV_OK ||
                (rc = get_vec(c, b, "max", p, 3, 1, s->hi)) != VV_OK)
                return rc;
            for (int a = 0; a < 3; a++)
                if (!(s->hi[a] > s->lo[a]))
                    return fail(c, p, "max must exceed min on every axis");
        }
        json_t *vis = json_object_get(o, "visible");
        if (vis && !json_is_boolean(vis)) {
            snprintf(p, sizeof p, "%s.visible", path);
            return fail(c, p, "wants true or false");
        }
        s->hidden = json_is_false(vis);
        w->surface_count = (int)i + 1;
    }
    return VV_OK;
}

static void resolve(wctx *c, const char *rel, char *out, size_t cap)
{
    if (rel[0] == '/' || c->dir[0] == '\0')
        snprintf(out, cap, "%s", rel);
    else
        snprintf(out, cap, "%.2000s/%.2000s", c->dir, rel);
}

/* "meshes": triangle mesh files placed in the world (read by vv_world_open). */
static int parse_meshes(vv_world_file *wf, wctx *c, json_t *root)
{
    vv_world *w = &wf->world;
    json_t *list = json_object_get(root, "meshes");
    if (list == NULL)
        return VV_OK;
    if (!json_is_array(list) || json_array_size(list) > VV_MAX_MESHES)
        return fail(c, "meshes", "wants a list of at most %d meshes", VV_MAX_MESHES);
    static const char *const keys[] = {"file", "name", "transform", "unit", "color", "opacity",
                                       "shading", "cuts", "visible", "priority", "reflectance",
                                       NULL};
    for (size_t i = 0; i < json_array_size(list); i++) {
        json_t *o = json_array_get(list, i);
        char path[64], p[512];
        snprintf(path, sizeof path, "meshes[%zu]", i);
        if (!json_is_object(o))
            return fail(c, path, "wants an object");
        int rc = only_keys(c, o, path, keys);
        if (rc != VV_OK)
            return rc;
        vv_world_mesh *m = &w->meshes[i];
        const char *file = json_string_value(json_object_get(o, "file"));
        snprintf(p, sizeof p, "%s.file", path);
        if (file == NULL)
            return fail(c, p, "wants the path of an .obj, .ply or .stl file");
        resolve(c, file, wf->mesh_path[i], sizeof wf->mesh_path[i]);
        const char *name = json_string_value(json_object_get(o, "name"));
        snprintf(m->name, sizeof m->name, "%s", name ? name : "");
        double t[16];
        if ((rc = parse_transform(c, o, path, t)) != VV_OK)
            return rc;
        /* The file's unit (default the world's) to the world's, then the transform. */
        double umm = wf->world_mm;
        json_t *u = json_object_get(o, "unit");
        snprintf(p, sizeof p, "%s.unit", path);
        if (u && (!json_is_string(u) || vv_unit_mm(json_string_value(u), &umm) != VV_OK))
            return fail(c, p, "unknown unit '%s' (nm, micron, um, mm, cm, m, km, inch, in, foot, ft)",
                        json_is_string(u) ? json_string_value(u) : "?");
        double f = umm / wf->world_mm;
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 4; k++)
                m->matrix[4 * r + k] = k < 3 ? t[4 * r + k] * f : t[4 * r + k];
        m->color[0] = m->color[1] = m->color[2] = 0.85;
        m->opacity = 1;
        m->ka = 0.3;
        m->kd = 0.7;
        m->ks = 0.4;
        m->shininess = 32;
        if ((rc = get_vec(c, o, "color", path, 3, 0, m->color)) != VV_OK ||
            (rc = get_num(c, o, "opacity", path, 0, 1, 0, &m->opacity)) != VV_OK ||
            (rc = get_num(c, o, "reflectance", path, 0, 1, 0, &m->reflectance)) != VV_OK ||
            (rc = parse_material(c, o, path, &m->ka, &m->kd, &m->ks, &m->shininess)) != VV_OK ||
            (rc = parse_cuts(c, o, path, m->cuts, &m->cut_count)) != VV_OK)
            return rc;
        for (int a = 0; a < 3; a++)
            if (m->color[a] < 0 || m->color[a] > 1) {
                snprintf(p, sizeof p, "%s.color", path);
                return fail(c, p, "wants [r, g, b] in 0..1");
            }
        json_t *vis = json_object_get(o, "visible");
        snprintf(p, sizeof p, "%s.visible", path);
        if (vis && !json_is_boolean(vis))
            return fail(c, p, "wants true or false");
        m->hidden = json_is_false(vis);
        double prio = 0;
        if ((rc = get_num(c, o, "priority", path, -1000000, 1000000, 0, &prio)) != VV_OK)
            return rc;
        m->priority = (int)prio;
        w->mesh_count = (int)i + 1;
    }
    return VV_OK;
}

/* "render": "cast" or "trace", and "trace": {bounces, shadows, shadow_res}. */
static int parse_render(vv_world_file *wf, wctx *c, json_t *root)
{
    json_t *r = json_object_get(root, "render");
    wf->trace = -1;
    wf->bounces = wf->shadow_res = wf->shadows = -1;
    if (r) {
        const char *m = json_string_value(r);
        if (m == NULL || (strcmp(m, "cast") != 0 && strcmp(m, "trace") != 0))
            return fail(c, "render", "wants \"cast\" or \"trace\"");
        wf->trace = strcmp(m, "trace") == 0;
    }
    json_t *t = json_object_get(root, "trace");
    if (t == NULL)
        return VV_OK;
    static const char *const keys[] = {"bounces", "shadows", "shadow_res", NULL};
    if (!json_is_object(t))
        return fail(c, "trace", "wants {\"bounces\", \"shadows\", \"shadow_res\"}");
    int rc = only_keys(c, t, "trace", keys);
    if (rc != VV_OK)
        return rc;
    double b = -1, res = -1;
    if ((rc = get_num(c, t, "bounces", "trace", 0, VV_TRACE_MAX_BOUNCES, 0, &b)) != VV_OK ||
        (rc = get_num(c, t, "shadow_res", "trace", 8, 512, 0, &res)) != VV_OK)
        return rc;
    if (json_object_get(t, "bounces") && b != floor(b))
        return fail(c, "trace.bounces", "wants a whole number");
    if (json_object_get(t, "shadow_res") && res != floor(res))
        return fail(c, "trace.shadow_res", "wants a whole number");
    wf->bounces = json_object_get(t, "bounces") ? (int)b : -1;
    wf->shadow_res = json_object_get(t, "shadow_res") ? (int)res : -1;
    json_t *sh = json_object_get(t, "shadows");
    if (sh && !json_is_boolean(sh))
        return fail(c, "trace.shadows", "wants true or false");
    wf->shadows = sh ? json_is_true(sh) : -1;
    return VV_OK;
}

static int parse_volume(vv_world_file *wf, wctx *c, json_t *o, int i, double world_mm)
{
    static const char *const keys[] = {"name", "store", "channel", "transform", "unit", "tf",
                                       "window", "shading", "cuts", "visible", "priority", "bound",
                                       "labels", NULL};
    char path[64];
    snprintf(path, sizeof path, "volumes[%d]", i);
    if (!json_is_object(o))
        return fail(c, path, "wants an object");
    int rc = only_keys(c, o, path, keys);
    if (rc != VV_OK)
        return rc;
    vv_volume_desc *v = &wf->world.volumes[i];
    const char *store = json_string_value(json_object_get(o, "store"));
    char p[512];
    snprintf(p, sizeof p, "%.400s.store", path);
    if (store == NULL)
        return fail(c, p, "wants the path of a store");
    resolve(c, store, wf->store_path[i], sizeof wf->store_path[i]);
    json_t *ch = json_object_get(o, "channel");
    snprintf(p, sizeof p, "%.400s.channel", path);
    if (ch && (!json_is_string(ch) || strcmp(json_string_value(ch), "scalar") != 0))
        return fail(c, p, "only the scalar channel is drawn as a volume");
    const char *name = json_string_value(json_object_get(o, "name"));
    snprintf(wf->name[i], sizeof wf->name[i], "%s", name ? name : "");
    double m[16];
    if ((rc = parse_transform(c, o, path, m)) != VV_OK)
        return rc;
    memcpy(v->matrix, m, sizeof m);
    wf->own_transform[i] = json_object_get(o, "transform") != NULL;
    json_t *u = json_object_get(o, "unit");
    snprintf(p, sizeof p, "%.400s.unit", path);
    wf->unit_mm[i] = 0;
    if (u) {
        if (!json_is_string(u) || vv_unit_mm(json_string_value(u), &wf->unit_mm[i]) != VV_OK)
            return fail(c, p, "unknown unit '%s' (nm, micron, um, mm, cm, m, km, inch, in, foot, ft)",
                        json_is_string(u) ? json_string_value(u) : "?");
    }
    wf->world_mm = world_mm;
    json_t *tf = json_object_get(o, "tf");
    snprintf(p, sizeof p, "%.400s.tf", path);
    wf->tf_src[i][0] = '\0';
    wf->tf_json[i] = NULL;
    if (tf && json_is_string(tf)) {
        const char *t = json_string_value(tf);
        size_t l = strlen(t);
        if (l >= 5 && strcmp(t + l - 5, ".json") == 0)
            resolve(c, t, wf->tf_src[i], sizeof wf->tf_src[i]);
        else
            snprintf(wf->tf_src[i], sizeof wf->tf_src[i], "%s", t);
    } else if (tf && json_is_object(tf)) {
        wf->tf_json[i] = json_dumps(tf, JSON_COMPACT);
    } else if (tf) {
        return fail(c, p, "wants a preset name, a .json file or a TF object");
    }
    json_t *lab = json_object_get(o, "labels");
    snprintf(p, sizeof p, "%.400s.labels", path);
    if (lab && !json_is_string(lab))
        return fail(c, p, "wants label overrides as a string (\"*:off,3:on\")");
    if (lab && (wf->labels_spec[i] = strdup(json_string_value(lab))) == NULL)
        return fail(c, p, "out of memory");
    if ((rc = get_vec(c, o, "window", path, 2, 0, wf->window[i])) != VV_OK)
        return rc;
    wf->have_window[i] = json_object_get(o, "window") != NULL;
    snprintf(p, sizeof p, "%.400s.window", path);
    if (wf->have_window[i] && !(wf->window[i][0] > 0))
        return fail(c, p, "wants [width, level] with width > 0");
    v->shading = 1;
    v->ka = 0.35;
    v->kd = 0.65;
    v->ks = 0.25;
    v->shininess = 24;
    json_t *sh = json_object_get(o, "shading");
    snprintf(p, sizeof p, "%.400s.shading", path);
    if (json_is_false(sh)) {
        v->shading = 0;
    } else if (json_is_object(sh)) {
        if ((rc = parse_material(c, o, path, &v->ka, &v->kd, &v->ks, &v->shininess)) != VV_OK)
            return rc;
    } else if (sh && !json_is_true(sh)) {
        return fail(c, p, "wants true, false or {ka, kd, ks, shininess}");
    }
    if ((rc = parse_cuts(c, o, path, v->cuts, &v->cut_count)) != VV_OK)
        return rc;
    json_t *vis = json_object_get(o, "visible");
    snprintf(p, sizeof p, "%.400s.visible", path);
    if (vis && !json_is_boolean(vis))
        return fail(c, p, "wants true or false");
    v->hidden = json_is_false(vis);
    double prio = 0;
    if ((rc = get_num(c, o, "priority", path, -1000000, 1000000, 0, &prio)) != VV_OK)
        return rc;
    v->priority = (int)prio;
    json_t *bound = json_object_get(o, "bound");
    if (bound) {
        snprintf(p, sizeof p, "%s.bound", path);
        const char *bn = json_string_value(bound);
        v->bound = 0;
        for (int k = 0; bn && k < wf->world.surface_count; k++)
            if (strcmp(wf->world.surfaces[k].name, bn) == 0)
                v->bound = k + 1;
        if (v->bound == 0)
            return fail(c, p, "no surface named '%s'", bn ? bn : "?");
    }
    return VV_OK;
}

static int parse_light(wctx *c, json_t *o, int i, vv_light *l)
{
    static const char *const keys[] = {"type", "direction", "position", "color", "intensity",
                                       "attenuation", NULL};
    char path[64], p[512];
    snprintf(path, sizeof path, "lights[%d]", i);
    if (!json_is_object(o))
        return fail(c, path, "wants an object");
    int rc = only_keys(c, o, path, keys);
    if (rc != VV_OK)
        return rc;
    memset(l, 0, sizeof *l);
    const char *type = json_string_value(json_object_get(o, "type"));
    snprintf(p, sizeof p, "%.400s.type", path);
    if (type && strcmp(type, "directional") == 0) {
        l->directional = 1;
        if ((rc = get_vec(c, o, "direction", path, 3, 1, l->vec)) != VV_OK)
            return rc;
        if (!(l->vec[0] * l->vec[0] + l->vec[1] * l->vec[1] + l->vec[2] * l->vec[2] > 0)) {
            snprintf(p, sizeof p, "%.400s.direction", path);
            return fail(c, p, "is the zero vector");
        }
    } else if (type && strcmp(type, "point") == 0) {
        if ((rc = get_vec(c, o, "position", path, 3, 1, l->vec)) != VV_OK)
            return rc;
    } else {
        return fail(c, p, "wants directional or point");
    }
    l->color[0] = l->color[1] = l->color[2] = 1;
    l->intensity = 1;
    l->attenuation[0] = 1;
    if ((rc = get_vec(c, o, "color", path, 3, 0, l->color)) != VV_OK ||
        (rc = get_num(c, o, "intensity", path, 0, 1e6, 0, &l->intensity)) != VV_OK ||
        (rc = get_vec(c, o, "attenuation", path, 3, 0, l->attenuation)) != VV_OK)
        return rc;
    snprintf(p, sizeof p, "%.400s.attenuation", path);
    if (l->attenuation[0] < 0 || l->attenuation[1] < 0 || l->attenuation[2] < 0 ||
        l->attenuation[0] + l->attenuation[1] + l->attenuation[2] <= 0)
        return fail(c, p, "wants constant, linear and quadratic factors >= 0, not all 0");
    return VV_OK;
}

static int parse_view(vv_world_file *wf, wctx *c, json_t *o)
{
    static const char *const keys[] = {"eye", "center", "up", "fov", "ortho", "ortho_height",
                                       "orbit", "size", NULL};
    if (o == NULL)
        return VV_OK;
    if (!json_is_object(o))
        return fail(c, "view", "wants an object");
    int rc = only_keys(c, o, "view", keys);
    if (rc != VV_OK)
        return rc;
    vv_view *v = &wf->view;
    wf->have_view = 1;
    double size[2] = {512, 512}, fov = 30;
    if ((rc = get_vec(c, o, "size", "view", 2, 0, size)) != VV_OK ||
        (rc = get_num(c, o, "fov", "view", 1, 170, 0, &fov)) != VV_OK)
        return rc;
    if (!(size[0] >= 1 && size[0] <= 16384 && size[1] >= 1 && size[1] <= 16384) ||
        size[0] != floor(size[0]) || size[1] != floor(size[1]))
        return fail(c, "view.size", "wants [width, height] in 1..16384");
    v->width = (int)size[0];
    v->height = (int)size[1];
    v->fov_deg = fov;
    json_t *ortho = json_object_get(o, "ortho");
    if (ortho && !json_is_boolean(ortho))
        return fail(c, "view.ortho", "wants true or false");
    v->ortho = json_is_true(ortho);
    if ((rc = get_num(c, o, "ortho_height", "view", 1e-12, 1e300, 0, &v->ortho_height)) != VV_OK)
        return rc;
    if (json_object_get(o, "orbit")) {
        if ((rc = get_vec(c, o, "orbit", "view", 3, 1, wf->orbit)) != VV_OK)
            return rc;
        if (!(wf->orbit[2] > 0))
            return fail(c, "view.orbit", "wants [azimuth, elevation, distance > 0]");
        wf->have_orbit = 1;
        return VV_OK;
    }
    v->up[2] = 1;
    if ((rc = get_vec(c, o, "eye", "view", 3, 1, v->eye)) != VV_OK ||
        (rc = get_vec(c, o, "center", "view", 3, 1, v->center)) != VV_OK ||
        (rc = get_vec(c, o, "up", "view", 3, 0, v->up)) != VV_OK)
        return rc;
    double d[3] = {v->center[0] - v->eye[0], v->center[1] - v->eye[1], v->center[2] - v->eye[2]};
    double x[3] = {d[1] * v->up[2] - d[2] * v->up[1], d[2] * v->up[0] - d[0] * v->up[2],
                   d[0] * v->up[1] - d[1] * v->up[0]};
    if (!(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] > 0))
        return fail(c, "view", "eye and center coincide, or up is along the view direction");
    return VV_OK;
}

void vv_world_file_free(vv_world_file *wf)
{
    for (int i = 0; i < VV_MAX_MESHES; i++)
        vv_mesh_geom_free(&wf->geoms[i]);
    for (int i = 0; i < VV_MAX_VOLUMES; i++) {
        vv_tf_destroy(wf->tfs[i]);
        vv_store_close(wf->stores[i]);
        vv_label_lut_destroy(wf->luts[i]);
        free(wf->tf_json[i]);
        free(wf->labels_spec[i]);
    }
    memset(wf, 0, sizeof *wf);
}

int vv_world_parse(vv_world_file *wf, const char *json, size_t len, const char *file,
                   vv_error *err)
{
    memset(wf, 0, sizeof *wf);
    wctx c = {.file = file, .err = err};
    const char *slash = strrchr(file, '/');
    if (slash)
        snprintf(c.dir, sizeof c.dir, "%.*s", (int)(slash - file), file);
    json_error_t je;
    json_t *root = json_loadb(json, len, 0, &je);
    if (root == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: line %d: %s", file, je.line, je.text);
    static const char *const keys[] = {"units", "space", "background", "ambient", "lights",
                                       "cuts", "volumes", "surfaces", "shapes", "meshes", "view",
                                       "render", "trace", NULL};
    int rc = VV_OK;
    if (!json_is_object(root)) {
        rc = fail(&c, "(top)", "wants an object");
        goto done;
    }
    if ((rc = only_keys(&c, root, "", keys)) != VV_OK)
        goto done;
    vv_world *w = &wf->world;
    json_t *un = json_object_get(root, "units");
    wf->world_mm = 1.0;
    if (un && (!json_is_string(un) || vv_unit_mm(json_string_value(un), &wf->world_mm) != VV_OK)) {
        rc = fail(&c, "units", "unknown unit '%s' (nm, micron, um, mm, cm, m, km, inch, in, foot, ft)",
                  json_is_string(un) ? json_string_value(un) : "?");
        goto done;
    }
    json_t *sp = json_object_get(root, "space");
    if (sp && (!json_is_string(sp) || (strcmp(json_string_value(sp), "RAS") != 0 &&
                                       strcmp(json_string_value(sp), "LPS") != 0))) {
        rc = fail(&c, "space", "wants \"RAS\" or \"LPS\"");
        goto done;
    }
    snprintf(wf->space, sizeof wf->space, "%s", sp ? json_string_value(sp) : "");
    w->ambient = 1;
    if ((rc = get_vec(&c, root, "background", "", 3, 0, w->background)) != VV_OK ||
        (rc = get_num(&c, root, "ambient", "", 0, 10, 0, &w->ambient)) != VV_OK)
        goto done;
    json_t *lights = json_object_get(root, "lights");
    if (lights && (!json_is_array(lights) || json_array_size(lights) > VV_MAX_LIGHTS)) {
        rc = fail(&c, "lights", "wants a list of at most %d lights", VV_MAX_LIGHTS);
        goto done;
    }
    for (size_t i = 0; lights && i < json_array_size(lights); i++)
        if ((rc = parse_light(&c, json_array_get(lights, i), (int)i, &w->lights[i])) != VV_OK)
            goto done;
    w->light_count = lights ? (int)json_array_size(lights) : 0;
    if ((rc = parse_cuts(&c, root, "", w->cuts, &w->cut_count)) != VV_OK)
        goto done;
    if ((rc = parse_surfaces(wf, &c, root)) != VV_OK ||
        (rc = parse_meshes(wf, &c, root)) != VV_OK)
        goto done;
    json_t *vols = json_object_get(root, "volumes");
    if (!json_is_array(vols) || json_array_size(vols) == 0) {
        rc = fail(&c, "volumes", "wants a list of at least one volume");
        goto done;
    }
    if (json_array_size(vols) > VV_MAX_VOLUMES) {
        rc = fail(&c, "volumes", "holds %zu volumes; at most %d", json_array_size(vols),
                  VV_MAX_VOLUMES);
        goto done;
    }
    for (size_t i = 0; i < json_array_size(vols); i++)
        if ((rc = parse_volume(wf, &c, json_array_get(vols, i), (int)i, wf->world_mm)) != VV_OK)
            goto done;
    w->volume_count = (int)json_array_size(vols);
    if ((rc = parse_render(wf, &c, root)) != VV_OK)
        goto done;
    rc = parse_view(wf, &c, json_object_get(root, "view"));
done:
    json_decref(root);
    if (rc != VV_OK)
        vv_world_file_free(wf);
    return rc;
}

int vv_world_open(vv_world_file *wf, const char *file, vv_error *err)
{
    return vv_world_open_shared(wf, file, NULL, 0, err);
}

/* Places volume i by its store's index-to-world transform T: a point of the volume's
 * coordinates v (voxel index i at (i + 1/2) spacing) is at T (v / spacing - 1/2), scaled by
 * f from the store's unit to the world's, in the world's patient space. */
static void place_by_store(vv_world_file *wf, int i, const vv_store_meta *m, double f)
{
    vv_transform t = m->world;
    if (wf->space[0] == '\0')
        snprintf(wf->space, sizeof wf->space, "%s", t.space);
    if (wf->space[0])
        vv_transform_to_space(&t, wf->space);
    double *o = wf->world.volumes[i].matrix;
    memset(o, 0, 16 * sizeof *o);
    for (int r = 0; r < 3; r++) {
        double shift = 0;
        for (int k = 0; k < 3; k++) {
            o[4 * r + k] = f * t.m[4 * r + k] / m->spacing[k];
            shift += t.m[4 * r + k] * 0.5;
        }
        o[4 * r + 3] = f * (t.m[4 * r + 3] - shift);
    }
    o[15] = 1;
    wf->placed[i] = 1;
}

int vv_world_open_shared(vv_world_file *wf, const char *file, vv_store *const *shared,
                         int nshared, vv_error *err)
{
    char *buf;
    size_t len;
    int rc = vv_read_file(file, 16u << 20, &buf, &len, err);
    if (rc != VV_OK)
        return rc;
    rc = vv_world_parse(wf, buf, len, file, err);
    free(buf);
    if (rc != VV_OK)
        return rc;
    vv_world *w = &wf->world;
    uint64_t *hist = calloc(65536, sizeof *hist);
    for (int i = 0; i < w->volume_count && rc == VV_OK; i++) {
        vv_volume_desc *v = &w->volumes[i];
        char p[64];
        snprintf(p, sizeof p, "volumes[%d].store", i);
        /* Volumes of one store share its handle (one environment handle per process). */
        char real[PATH_MAX];
        const char *id = realpath(wf->store_path[i], real) ? real : wf->store_path[i];
        snprintf(wf->store_real[i], sizeof wf->store_real[i], "%s", id);
        for (int k = 0; k < i && v->store == NULL; k++)
            if (strcmp(wf->store_real[k], wf->store_real[i]) == 0)
                v->store = w->volumes[k].store;
        for (int k = 0; k < nshared && v->store == NULL; k++) {
            char sreal[PATH_MAX];
            if (realpath(vv_store_path(shared[k]), sreal) && strcmp(sreal, id) == 0)
                v->store = shared[k];
        }
        if (v->store == NULL)
            rc = vv_store_open(&wf->stores[i], wf->store_path[i], VV_STORE_RDONLY, 0, err);
        if (rc != VV_OK) {
            vv_error_prefix(err, "%s: %s", file, p);
            break;
        }
        if (v->store == NULL)
            v->store = wf->stores[i];
        const vv_store_meta *m = vv_store_meta_get(v->store);
        /* The store's unit to the world's: a scale applied first. */
        double vmm = wf->unit_mm[i];
        if (vmm == 0 && vv_unit_mm(m->unit[0] ? m->unit : "mm", &vmm) != VV_OK) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %s: the store's unit '%s' is unknown; "
                              "give volumes[%d].unit", file, p, m->unit, i);
            break;
        }
        double f = vmm / wf->world_mm;
        if (!wf->own_transform[i] && m->world.known)
            place_by_store(wf, i, m, f);
        else
            for (int r = 0; r < 3; r++)
                for (int k = 0; k < 3; k++)
                    v->matrix[4 * r + k] *= f;
        /* A store with labels gets a label table: the store's names and colours with the
         * volume's overrides; volumes of one store with the same overrides share one. */
        const char *spec = wf->labels_spec[i];
        snprintf(p, sizeof p, "volumes[%d].labels", i);
        if (m->ch[VV_CH_LABEL].present) {
            for (int k = 0; k < i && wf->lut[i] == NULL; k++)
                if (w->volumes[k].store == v->store && wf->lut[k] &&
                    (spec == NULL) == (wf->labels_spec[k] == NULL) &&
                    (spec == NULL || strcmp(spec, wf->labels_spec[k]) == 0))
                    wf->lut[i] = wf->lut[k];
            if (wf->lut[i] == NULL) {
                rc = vv_label_lut_create(&wf->luts[i], m, NULL, err);
                if (rc == VV_OK && spec)
                    rc = vv_label_lut_apply(wf->luts[i], spec, err);
                if (rc != VV_OK) {
                    vv_error_prefix(err, "%s: %s", file, p);
                    break;
                }
                wf->lut[i] = wf->luts[i];
            }
        } else if (spec) {
            rc = vv_error_set(err, VV_EINVAL, 0, "%s: %s: %s has no label channel", file, p,
                              wf->store_path[i]);
            break;
        }
        /* A volume of the same store with the same TF text shares the earlier one's TF. */
        for (int k = 0; k < i && v->tf == NULL; k++) {
            const vv_volume_desc *u = &w->volumes[k];
            if (u->store == v->store && strcmp(wf->tf_src[k], wf->tf_src[i]) == 0 &&
                wf->have_window[k] == wf->have_window[i] &&
                (!wf->have_window[i] || (wf->window[k][0] == wf->window[i][0] &&
                                         wf->window[k][1] == wf->window[i][1])) &&
                (wf->tf_json[k] == NULL) == (wf->tf_json[i] == NULL) &&
                (wf->tf_json[i] == NULL || strcmp(wf->tf_json[k], wf->tf_json[i]) == 0))
                v->tf = u->tf;
        }
        if (v->tf != NULL)
            continue;
        if (hist && vv_store_histogram_get(v->store, VV_CH_SCALAR, hist, 65536, NULL) != VV_OK)
            memset(hist, 0, 65536 * sizeof *hist);
        snprintf(p, sizeof p, "volumes[%d].tf", i);
        rc = wf->have_window[i] ? vv_tf_window(&wf->tfs[i], wf->window[i][0], wf->window[i][1], m,
                                               err)
             : wf->tf_json[i]   ? vv_tf_parse(&wf->tfs[i], wf->tf_json[i], strlen(wf->tf_json[i]),
                                              p, m, hist, err)
             : wf->tf_src[i][0] ? vv_tf_load(&wf->tfs[i], wf->tf_src[i], m, hist, err)
                                : vv_tf_default(&wf->tfs[i], m, hist, err);
        if (rc != VV_OK) {
            vv_error_prefix(err, "%s: %s", file, p);
            break;
        }
        v->tf = wf->tfs[i];
    }
    free(hist);
    /* The meshes' files. */
    for (int k = 0; rc == VV_OK && k < w->mesh_count; k++) {
        rc = vv_mesh_geom_read(&wf->geoms[k], wf->mesh_path[k], err);
        if (rc != VV_OK)
            vv_error_prefix(err, "%s: meshes[%d].file", file, k);
        w->meshes[k].geom = &wf->geoms[k];
    }
    /* Surfaces without bounds are looked for in the world box. */
    double blo[3], bhi[3];
    if (rc == VV_OK)
        vv_world_box(w, blo, bhi);
    for (int k = 0; rc == VV_OK && k < w->surface_count; k++)
        if (isnan(w->surfaces[k].lo[0]))
            for (int a = 0; a < 3; a++) {
                w->surfaces[k].lo[a] = blo[a];
                w->surfaces[k].hi[a] = bhi[a];
            }
    if (rc == VV_OK && wf->have_view && wf->have_orbit) {
        double lo[3], hi[3];
        vv_world_box(w, lo, hi);
        vv_view_orbit(&wf->view, lo, hi, wf->orbit[0], wf->orbit[1], wf->orbit[2]);
    }
    if (rc != VV_OK)
        vv_world_file_free(wf);
    return rc;
}

void vv_world_box(const vv_world *w, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; a++) {
        lo[a] = INFINITY;
        hi[a] = -INFINITY;
    }
    for (int i = 0; i < w->volume_count; i++) {
        double l[3], h[3];
        vv_world_volume_box(w, i, l, h);
        for (int a = 0; a < 3; a++) {
            lo[a] = fmin(lo[a], l[a]);
            hi[a] = fmax(hi[a], h[a]);
        }
    }
}

static float quadric(const double *q, const float p[3])
{
    float x = p[0], y = p[1], z = p[2];
    return (float)q[0] * x * x + (float)q[1] * y * y + (float)q[2] * z * z + (float)q[3] * x * y +
           (float)q[4] * y * z + (float)q[5] * x * z + (float)q[6] * x + (float)q[7] * y +
           (float)q[8] * z + (float)q[9];
}

float vv_surface_eval(const vv_world *w, int s, const float p[3])
{
    const vv_csg *g = &w->csg;
    const vv_surface *sf = &w->surfaces[s];
    float st[VV_MAX_CSG_OPS];
    int sp = 0;
    for (int i = sf->op0; i < sf->op0 + sf->nops; i++) {
        int op = g->op[i][0], a = g->op[i][1];
        if (op == VV_CSG_PRIM) {
            float f = quadric(g->q[a], p);
            for (int k = g->qpert[a][0]; k < g->qpert[a][0] + g->qpert[a][1]; k++) {
                float qv = quadric(g->q[g->pq[k]], p);
                if (qv >= 0)
                    f += (float)g->pf[k] * qv * qv * qv;
            }
            st[sp++] = f;
        } else if (op == VV_CSG_NEG) {
            st[sp - 1] = -st[sp - 1];
        } else {
            float b = st[--sp];
            st[sp - 1] = op == VV_CSG_MAX ? fmaxf(st[sp - 1], b) : fminf(st[sp - 1], b);
        }
    }
    return sp > 0 ? st[0] : -1.0f;
}

/* A bound of |grad F'| of surface s over its bounds box (the skip of surface-only samples,
 * vv__surf_lipschitz in render_private.h); 0 when there is none (perturbed primitives). The
 * gradient of a quadric is linear, so its length is largest at a corner of the box; min, max
 * and negation keep the largest of their operands' bounds. */
float vv__surf_lipschitz(const vv_world *w, int s)
{
    const vv_surface *sf = &w->surfaces[s];
    const vv_csg *g = &w->csg;
    double L = 0;
    for (int i = sf->op0; i < sf->op0 + sf->nops; i++) {
        if (g->op[i][0] != VV_CSG_PRIM)
            continue;
        int q = g->op[i][1];
        if (g->qpert[q][1] > 0)
            return 0;
        const double *c = g->q[q];
        for (int k = 0; k < 8; k++) {
            double x = k & 1 ? sf->hi[0] : sf->lo[0], y = k & 2 ? sf->hi[1] : sf->lo[1],
                   z = k & 4 ? sf->hi[2] : sf->lo[2];
            double gx = 2 * c[0] * x + c[3] * y + c[5] * z + c[6];
            double gy = 2 * c[1] * y + c[3] * x + c[4] * z + c[7];
            double gz = 2 * c[2] * z + c[4] * y + c[5] * x + c[8];
            L = fmax(L, sqrt(gx * gx + gy * gy + gz * gz));
        }
    }
    return isfinite(L) ? (float)L : 0.0f;
}

size_t vv__csg_floats(const vv_world *w, float *out, int *quad0, int *pert0, int *op0)
{
    const vv_csg *g = &w->csg;
    *quad0 = 20 * w->surface_count;
    *pert0 = *quad0 + 12 * g->nq;
    *op0 = *pert0 + 2 * g->np;
    size_t n = (size_t)*op0 + 2 * (size_t)g->nops;
    if (out == NULL)
        return n;
    for (int s = 0; s < w->surface_count; s++) {
        const vv_surface *sf = &w->surfaces[s];
        float *o = out + 20 * s;
        for (int a = 0; a < 3; a++) {
            o[a] = (float)sf->color[a];
            o[8 + a] = (float)sf->lo[a];
            o[11 + a] = (float)sf->hi[a];
        }
        o[3] = (float)sf->opacity;
        o[4] = (float)sf->ka;
        o[5] = (float)sf->kd;
        o[6] = (float)sf->ks;
        o[7] = (float)sf->shininess;
        o[14] = vv__surf_lipschitz(w, s);
        o[15] = 0;
        o[16] = (float)sf->op0;
        o[17] = (float)sf->nops;
        o[18] = sf->hidden ? 1.0f : 0.0f;
        o[19] = (float)sf->reflectance;
    }
    for (int q = 0; q < g->nq; q++) {
        float *o = out + *quad0 + 12 * q;
        for (int k = 0; k < 10; k++)
            o[k] = (float)g->q[q][k];
        o[10] = (float)g->qpert[q][0];
        o[11] = (float)g->qpert[q][1];
    }
    for (int k = 0; k < g->np; k++) {
        out[*pert0 + 2 * k] = (float)g->pf[k];
        out[*pert0 + 2 * k + 1] = (float)g->pq[k];
    }
    for (int i = 0; i < g->nops; i++) {
        out[*op0 + 2 * i] = (float)g->op[i][0];
        out[*op0 + 2 * i + 1] = (float)g->op[i][1];
    }
    return n;
}

float vv__surf_step(const vv_world *w, double step_vox)
{
    double best = INFINITY;
    for (int i = 0; i < w->volume_count; i++) {
        if (w->volumes[i].hidden)
            continue;
        vv__place pl;
        vv__place_make(&pl, &w->volumes[i], vv_store_meta_get(w->volumes[i].store));
        /* The shortest voxel edge in the world. */
        for (int j = 0; j < 3; j++) {
            const double *a = pl.v2w;
            double l = sqrt(a[j] * a[j] + a[4 + j] * a[4 + j] + a[8 + j] * a[8 + j]);
            best = l < best ? l : best;
        }
    }
    return (float)((step_vox > 0 ? step_vox : 0.5) * (isfinite(best) ? best : 1.0));
}
