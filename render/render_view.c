/* Views, the shared camera and ray math, world defaults, images and PNG output. */
#define _GNU_SOURCE
#include "render_private.h"

#include <errno.h>
#include <math.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double deg = M_PI / 180.0;

void vv_view_orbit(vv_view *v, const double lo[3], const double hi[3], double az_deg,
                   double el_deg, double dist)
{
    double c[3], diag = 0;
    for (int a = 0; a < 3; a++) {
        c[a] = 0.5 * (lo[a] + hi[a]);
        diag += (hi[a] - lo[a]) * (hi[a] - lo[a]);
    }
    diag = sqrt(diag);
    double az = az_deg * deg, el = el_deg * deg, r = dist * diag;
    double dir[3] = {sin(az) * cos(el), -cos(az) * cos(el), sin(el)};
    for (int a = 0; a < 3; a++) {
        v->center[a] = c[a];
        v->eye[a] = c[a] + r * dir[a];
    }
    /* Up is +z unless looking straight along it. */
    v->up[0] = 0;
    v->up[1] = fabs(el_deg) > 89.0 ? 1 : 0;
    v->up[2] = fabs(el_deg) > 89.0 ? 0 : 1;
    if (v->fov_deg <= 0)
        v->fov_deg = 30;
    if (v->ortho_height <= 0)
        v->ortho_height = diag;
}

int vv_view_named(vv_view *v, const char *name, const double lo[3], const double hi[3],
                  vv_error *err)
{
    static const struct {
        const char *name;
        double az, el;
    } views[] = {{"front", 0, 0},  {"back", 180, 0}, {"left", -90, 0},
                 {"right", 90, 0}, {"top", 0, 90},   {"bottom", 0, -90}};
    for (size_t i = 0; i < sizeof views / sizeof views[0]; i++)
        if (strcmp(name, views[i].name) == 0) {
            vv_view_orbit(v, lo, hi, views[i].az, views[i].el, 2.2);
            return VV_OK;
        }
    return vv_error_set(err, VV_EINVAL, 0,
                        "unknown view '%s' (front back left right top bottom)", name);
}

static void normalize3(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (n > 0)
        for (int a = 0; a < 3; a++)
            v[a] /= n;
}

static void cross3(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

void vv__cam_setup(vv__cam *c, const vv_view *v)
{
    double f[3], r[3], u[3];
    memset(c, 0, sizeof *c);
    for (int a = 0; a < 3; a++)
        f[a] = v->center[a] - v->eye[a];
    normalize3(f);
    cross3(f, v->up, r);
    normalize3(r);
    cross3(r, f, u);
    for (int a = 0; a < 3; a++) {
        c->eye[a] = (float)v->eye[a];
        c->center[a] = (float)v->center[a];
        c->fwd[a] = (float)f[a];
        c->right[a] = (float)r[a];
        c->up[a] = (float)u[a];
    }
    c->tan_half = (float)tan(0.5 * (v->fov_deg > 0 ? v->fov_deg : 30) * deg);
    c->aspect = (float)v->width / (float)v->height;
    c->ortho = v->ortho;
    c->type = v->ortho ? 1 : 0;
    c->ortho_half_h = (float)(0.5 * v->ortho_height);
    c->width = v->width;
    c->height = v->height;
    double hh = v->ortho ? 0.5 * v->ortho_height : tan(0.5 * (v->fov_deg > 0 ? v->fov_deg : 30) * deg);
    double hw = hh * v->width / v->height;
    c->win[0] = (float)hw;
    c->win[1] = (float)hh;
    c->win[2] = (float)(v->shift[0] * hw);
    c->win[3] = (float)(v->shift[1] * hh);
    if (v->hpo.on) {
        const vv_hpo *h = &v->hpo;
        c->type = 2;
        c->ortho = 0;
        c->hpo[0] = (float)h->emitter_x;
        c->hpo[1] = (float)h->emitter_dist;
        c->hpo[2] = (float)h->viewer_dist;
        c->hpo[3] = (float)h->viewer_height;
        c->hpo_half[0] = (float)(0.5 * h->screen_w);
        c->hpo_half[1] = (float)(0.5 * h->screen_h);
        c->hpo_mm = (float)h->world_per_mm;
        /* For level of detail: the central virtual viewer seeing the whole screen. */
        for (int a = 0; a < 3; a++)
            c->eye[a] = (float)(v->center[a] - f[a] * h->viewer_dist * h->world_per_mm);
        c->tan_half = (float)(0.5 * h->screen_h / h->viewer_dist);
        c->aspect = (float)(h->screen_w / h->screen_h);
    }
}

/* The same float operations as the shader's camera_ray(). */
void vv__cam_ray(const vv__cam *c, int px, int py, float o[3], float d[3])
{
    float x = 2.0f * ((float)px + 0.5f) / (float)c->width - 1.0f;
    float y = 1.0f - 2.0f * ((float)py + 0.5f) / (float)c->height;
    float n = 0;
    if (c->type == 1) {
        float sx = x * c->win[0] + c->win[2], sy = y * c->win[1] + c->win[3];
        for (int a = 0; a < 3; a++) {
            o[a] = c->eye[a] + sx * c->right[a] + sy * c->up[a];
            d[a] = c->fwd[a];
        }
        return;
    }
    if (c->type == 2) {
        float sx = x * c->hpo_half[0], sy = y * c->hpo_half[1];
        float xv = sx + (sx - c->hpo[0]) / c->hpo[1] * c->hpo[2];
        for (int a = 0; a < 3; a++) {
            o[a] = c->center[a] +
                   c->hpo_mm * (xv * c->right[a] + c->hpo[3] * c->up[a] - c->hpo[2] * c->fwd[a]);
            d[a] = (sx - xv) * c->right[a] + (sy - c->hpo[3]) * c->up[a] + c->hpo[2] * c->fwd[a];
        }
    } else {
        float sx = x * c->win[0] + c->win[2], sy = y * c->win[1] + c->win[3];
        for (int a = 0; a < 3; a++) {
            o[a] = c->eye[a];
            d[a] = c->fwd[a] + sx * c->right[a] + sy * c->up[a];
        }
    }
    for (int a = 0; a < 3; a++)
        n += d[a] * d[a];
    n = sqrtf(n);
    for (int a = 0; a < 3; a++)
        d[a] /= n;
}

void vv_view_ray(const vv_view *v, int px, int py, double o[3], double d[3])
{
    vv__cam c;
    vv__cam_setup(&c, v);
    float fo[3], fd[3];
    vv__cam_ray(&c, px, py, fo, fd);
    for (int a = 0; a < 3; a++) {
        o[a] = fo[a];
        d[a] = fd[a];
    }
}

int vv__cam_box_rect(const vv__cam *c, const double v2w[12], const float box[4], float rect[4])
{
    if (c->type == 2)
        return -1;
    float x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
    for (int k = 0; k < 8; k++) {
        double p[3] = {box[0] + (k & 1 ? box[3] : 0), box[1] + (k & 2 ? box[3] : 0),
                       box[2] + (k & 4 ? box[3] : 0)},
               w[3];
        vv__place_point(v2w, p, w);
        double q[3], z = 0, sx = 0, sy = 0, q2 = 0;
        for (int a = 0; a < 3; a++) {
            q[a] = w[a] - c->eye[a];
            z += q[a] * c->fwd[a];
            sx += q[a] * c->right[a];
            sy += q[a] * c->up[a];
            q2 += q[a] * q[a];
        }
        if (c->type == 0) {
            /* A corner at or behind the eye plane: the box may cover any pixel. */
            if (z <= 1e-6 * sqrt(q2))
                return -1;
            sx /= z;
            sy /= z;
        }
        /* The inverse of vv__cam_ray's pixel-centre arithmetic. */
        float x = (float)(((sx - c->win[2]) / c->win[0] + 1) * 0.5 * c->width - 0.5);
        float y = (float)((1 - (sy - c->win[3]) / c->win[1]) * 0.5 * c->height - 0.5);
        x0 = fminf(x0, x);
        x1 = fmaxf(x1, x);
        y0 = fminf(y0, y);
        y1 = fmaxf(y1, y);
    }
    rect[0] = x0;
    rect[1] = y0;
    rect[2] = x1;
    rect[3] = y1;
    return 0;
}

float vv__jitter(uint32_t x, uint32_t y)
{
    uint32_t h = x * 0x8da6b343u ^ y * 0xd8163841u;
    h ^= h >> 15;
    h *= 0x2c1b3c6du;
    h ^= h >> 12;
    h *= 0x297a2d39u;
    h ^= h >> 15;
    return (float)(h >> 8) * (1.0f / 16777216.0f);
}

void vv__place_point(const double a[12], const double p[3], double out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = a[4 * i] * p[0] + a[4 * i + 1] * p[1] + a[4 * i + 2] * p[2] + a[4 * i + 3];
}

void vv__place_vec(const double a[12], const double p[3], double out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = a[4 * i] * p[0] + a[4 * i + 1] * p[1] + a[4 * i + 2] * p[2];
}

void vv__place_make(vv__place *p, const vv_volume_desc *v, const vv_store_meta *m)
{
    /* v2w = [M3 | M t + translate] * diag(spacing, 1); an all-zero matrix reads as the
     * identity (descriptors filled by hand before matrices existed). */
    double M[16];
    int zero = 1;
    for (int i = 0; i < 16; i++)
        zero &= v->matrix[i] == 0;
    for (int i = 0; i < 16; i++)
        M[i] = zero ? (i % 5 == 0) : v->matrix[i];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            p->v2w[4 * i + j] = M[4 * i + j] * m->spacing[j];
        p->v2w[4 * i + 3] = M[4 * i + 3] + v->translate[i];
    }
    const double *a = p->v2w;
    memset(p->w2v, 0, sizeof p->w2v);
    double det = vv_affine_inverse(a, p->w2v);
    p->max_voxel = 0;
    for (int j = 0; j < 3; j++) {
        double l = sqrt(a[j] * a[j] + a[4 + j] * a[4 + j] + a[8 + j] * a[8 + j]);
        p->max_voxel = l > p->max_voxel ? l : p->max_voxel;
    }
    p->scale = cbrt(fabs(det) / (m->spacing[0] * m->spacing[1] * m->spacing[2]));
}

void vv_world_voxel_point(const vv_world *w, int i, const double p[3], double out[3])
{
    vv__place pl;
    vv__place_make(&pl, &w->volumes[i], vv_store_meta_get(w->volumes[i].store));
    vv__place_point(pl.v2w, p, out);
}

void vv__vray_make(vv__vray *r, const float o[3], const float d[3], const vv__place *p)
{
    const double *w = p->w2v;
    float n = 0;
    for (int i = 0; i < 3; i++) {
        r->o[i] = (float)(w[4 * i] * o[0] + w[4 * i + 1] * o[1] + w[4 * i + 2] * o[2] + w[4 * i + 3]);
        r->u[i] = (float)(w[4 * i] * d[0] + w[4 * i + 1] * d[1] + w[4 * i + 2] * d[2]);
        n += r->u[i] * r->u[i];
        r->world_dir[i] = d[i];
    }
    n = sqrtf(n);
    for (int a = 0; a < 3; a++)
        r->u[a] /= n;
}

int vv__ray_box(const float o[3], const float u[3], const float lo[3], const float hi[3],
                float *t0, float *t1)
{
    float a = -INFINITY, b = INFINITY;
    for (int k = 0; k < 3; k++) {
        if (u[k] == 0.0f) {
            if (o[k] < lo[k] || o[k] > hi[k])
                return 0;
            continue;
        }
        float inv = 1.0f / u[k];
        float ta = (lo[k] - o[k]) * inv, tb = (hi[k] - o[k]) * inv;
        if (ta > tb) {
            float t = ta;
            ta = tb;
            tb = t;
        }
        a = ta > a ? ta : a;
        b = tb < b ? tb : b;
    }
    *t0 = a;
    *t1 = b;
    return a <= b;
}

void vv_render_settings_default(vv_render_settings *s)
{
    memset(s, 0, sizeof *s);
    s->mode = VV_MODE_DVR;
    s->step_vox = 0.5;
    s->ert = 0.99;
    s->jitter = 1;
    s->pixel_error = 1.0;
    s->boundary[0] = 0.3;
    s->boundary[1] = 2.0;
    s->boundary[2] = 1.0;
    s->view_dep = 1.5;
    s->label_channel = VV_CH_LABEL;
    s->tint = 0.6;
    s->parc = -1;
    s->bounces = 2;
    s->shadows = 1;
    s->shadow_res = 64;
}

void vv_world_single(vv_world *w, vv_store *store, const vv_tf *tf)
{
    memset(w, 0, sizeof *w);
    w->volume_count = 1;
    vv_volume_desc *v = &w->volumes[0];
    v->store = store;
    v->tf = tf;
    for (int i = 0; i < 4; i++)
        v->matrix[5 * i] = 1;
    v->shading = 1;
    v->ka = 0.35;
    v->kd = 0.65;
    v->ks = 0.25;
    v->shininess = 24;
}

void vv_world_volume_box(const vv_world *w, int i, double lo[3], double hi[3])
{
    const vv_store_meta *m = vv_store_meta_get(w->volumes[i].store);
    vv__place pl;
    vv__place_make(&pl, &w->volumes[i], m);
    for (int a = 0; a < 3; a++) {
        lo[a] = INFINITY;
        hi[a] = -INFINITY;
    }
    for (int k = 0; k < 8; k++) {
        double c[3], q[3];
        for (int a = 0; a < 3; a++)
            c[a] = (k >> a) & 1 ? (double)m->dims[a] : 0.0;
        vv__place_point(pl.v2w, c, q);
        for (int a = 0; a < 3; a++) {
            lo[a] = fmin(lo[a], q[a]);
            hi[a] = fmax(hi[a], q[a]);
        }
    }
}

void vv__cuts_make(vv__cuts *c, const vv_world *w, const double world_m[12],
                   const vv_cut *own, int nown, const double own_m[12])
{
    memset(c, 0, sizeof *c);
    for (int k = 0; k < w->cut_count + nown; k++) {
        int world = k < w->cut_count;
        const vv_cut *cut = world ? &w->cuts[k] : &own[k - w->cut_count];
        const double *m = world ? world_m : own_m;
        for (int i = 0; i < 12; i++)
            c->m[c->n][i] = (float)m[i];
        c->type[c->n] = cut->type;
        c->keep_outside[c->n] = cut->keep_outside;
        for (int a = 0; a < 3; a++) {
            c->a[c->n][a] = (float)cut->a[a];
            c->b[c->n][a] = (float)cut->b[a];
        }
        c->n++;
    }
}

void vv__cuts_setup(vv__cuts *c, const vv_world *w, int vi)
{
    const vv_volume_desc *v = &w->volumes[vi];
    const vv_store_meta *m = vv_store_meta_get(v->store);
    vv__place pl;
    vv__place_make(&pl, v, m);
    /* World cuts see world coordinates (v2w); the volume's own its coordinates. */
    double own[12] = {0};
    for (int r = 0; r < 3; r++)
        own[5 * r] = m->spacing[r];
    vv__cuts_make(c, w, pl.v2w, v->cuts, v->cut_count, own);
}

/* A box goes when what the cut keeps of it has no volume: faces touching the kept region
 * do not keep a box (no sample lies on them but on a measure-zero set). */
int vv__box_cut_away(const vv__cuts *c, const double lo[3], const double hi[3])
{
    for (int i = 0; i < c->n; i++) {
        /* The box's corners in the cut's coordinates, and their bounding box. */
        const float *m = c->m[i];
        double qlo[3] = {INFINITY, INFINITY, INFINITY}, qhi[3] = {-INFINITY, -INFINITY, -INFINITY};
        double dmin = INFINITY;
        int all_in = 1;
        for (int k = 0; k < 8; k++) {
            double p[3] = {(k & 1) ? hi[0] : lo[0], (k & 2) ? hi[1] : lo[1], (k & 4) ? hi[2] : lo[2]};
            double q[3];
            for (int r = 0; r < 3; r++) {
                q[r] = m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3];
                qlo[r] = fmin(qlo[r], q[r]);
                qhi[r] = fmax(qhi[r], q[r]);
            }
            double dd = 0, e2 = 0;
            int in_box = 1;
            for (int r = 0; r < 3; r++) {
                dd += (q[r] - c->a[i][r]) * c->b[i][r];
                e2 += (q[r] - c->a[i][r]) * (q[r] - c->a[i][r]);
                in_box &= q[r] >= c->a[i][r] && q[r] <= c->b[i][r];
            }
            dmin = fmin(dmin, dd);
            all_in &= c->type[i] == VV_CUT_PLANE  ? dd <= 0
                      : c->type[i] == VV_CUT_BOX ? in_box
                                                 : e2 <= (double)c->b[i][0] * c->b[i][0];
        }
        if (c->keep_outside[i]) {
            /* Keeping the outside of a convex region: the box goes when all of it is in. */
            if (all_in)
                return 1;
            continue;
        }
        if (c->type[i] == VV_CUT_PLANE) {
            if (dmin >= 0)
                return 1;
        } else if (c->type[i] == VV_CUT_BOX) {
            for (int r = 0; r < 3; r++)
                if (qhi[r] <= c->a[i][r] || qlo[r] >= c->b[i][r])
                    return 1;
        } else {
            double d2 = 0;
            for (int r = 0; r < 3; r++) {
                double e = c->a[i][r] < qlo[r] ? qlo[r] - c->a[i][r]
                           : c->a[i][r] > qhi[r] ? c->a[i][r] - qhi[r]
                                                 : 0;
                d2 += e * e;
            }
            if (d2 >= (double)c->b[i][0] * c->b[i][0])
                return 1;
        }
    }
    return 0;
}

int vv__label_mode(const vv_volume_desc *v, const vv_render_settings *s)
{
    const vv_store_meta *m = vv_store_meta_get(v->store);
    int need2 = s->labels == VV_LABELS_COMPARE || s->label_channel == VV_CH_LABEL2;
    int has = v->lut && m->ch[VV_CH_LABEL].present && (!need2 || m->ch[VV_CH_LABEL2].present);
    return has ? s->labels : VV_LABELS_NONE;
}

void vv__shade_setup(vv__shade *sh, const vv_world *w, int vi, const vv_render_settings *s)
{
    const vv_volume_desc *v = &w->volumes[vi];
    const vv_store_meta *m = vv_store_meta_get(v->store);
    memset(sh, 0, sizeof *sh);
    sh->mode = (int)s->mode;
    sh->step = (float)(s->step_vox > 0 ? s->step_vox : 0.5);
    sh->ert = (float)(s->ert > 0 ? s->ert : 0.99);
    sh->iso = (float)s->iso;
    sh->jitter = s->jitter;
    sh->shading = v->shading;
    sh->ka = (float)v->ka;
    sh->kd = (float)v->kd;
    sh->ks = (float)v->ks;
    sh->shininess = (float)v->shininess;
    vv__place pl;
    vv__place_make(&pl, v, m);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            sh->g2w[3 * i + j] = (float)pl.w2v[4 * j + i];
    for (int a = 0; a < 3; a++)
        sh->bnd[a] = (float)s->boundary[a];
    sh->view_dep = (float)s->view_dep;
    sh->labels = vv__label_mode(v, s);
    sh->label_comp = s->label_channel == VV_CH_LABEL2;
    sh->tint = (float)s->tint;
    sh->type_max = (float)vv_tf_type_max(v->tf);
    if (w->ambient > 0)
        sh->ka *= (float)w->ambient;
    vv__cuts_setup(&sh->cuts, w, vi);
    /* The world's first light, or a white headlight. A point light is taken as directional
     * from the volume's centre, attenuated by 1 / (c + l d + q d^2) at the centre's distance
     * d (a per-volume approximation: the direction and attenuation do not vary inside it). */
    sh->headlight = 1;
    for (int a = 0; a < 3; a++)
        sh->light_color[a] = 1.0f;
    if (w->light_count > 0) {
        const vv_light *l = &w->lights[0];
        double dir[3], lo[3], hi[3], n = 0;
        vv_world_volume_box(w, vi, lo, hi);
        for (int a = 0; a < 3; a++) {
            dir[a] = l->directional ? l->vec[a] : l->vec[a] - 0.5 * (lo[a] + hi[a]);
            n += dir[a] * dir[a];
        }
        n = sqrt(n);
        double att = 1;
        if (!l->directional) {
            double k = l->attenuation[0] + l->attenuation[1] * n + l->attenuation[2] * n * n;
            att = k > 0 ? 1.0 / k : 1.0;
        }
        if (n > 0) {
            sh->headlight = 0;
            for (int a = 0; a < 3; a++) {
                sh->light_dir[a] = (float)(dir[a] / n);
                sh->light_color[a] =
                    (float)(l->color[a] * (l->intensity > 0 ? l->intensity : 1) * att);
            }
        }
    }
}

void vv_image_free(vv_image *img)
{
    if (img == NULL)
        return;
    free(img->rgba);
    img->rgba = NULL;
}

static uint8_t to8(float premul, float alpha, double bg)
{
    double v = premul + (1.0 - alpha) * bg;
    long q = lround(v * 255.0);
    return (uint8_t)(q < 0 ? 0 : q > 255 ? 255 : q);
}

int vv_image_compose(vv_image *out, const vv_image *a, const vv_image *b, int mode,
                     double param, vv_error *err)
{
    memset(out, 0, sizeof *out);
    if (a->width != b->width || a->height != b->height)
        return vv_error_set(err, VV_EINVAL, 0, "compose: images of %dx%d and %dx%d", a->width,
                            a->height, b->width, b->height);
    const int w = a->width, h = a->height, W = mode == VV_COMPOSE_SIDE ? 2 * w : w;
    out->rgba = malloc((size_t)W * h * 4 * sizeof(float));
    if (out->rgba == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    out->width = W;
    out->height = h;
    int cell = param >= 1 ? (int)param : 16;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < W; x++) {
            float *o = out->rgba + ((size_t)y * W + x) * 4;
            const float *pa = a->rgba + ((size_t)y * w + x % w) * 4;
            const float *pb = b->rgba + ((size_t)y * w + x % w) * 4;
            const float *src = pa;
            switch (mode) {
            case VV_COMPOSE_SIDE:
                src = x < w ? pa : pb;
                break;
            case VV_COMPOSE_SPLIT:
                src = x + 0.5 < param * w ? pa : pb;
                break;
            case VV_COMPOSE_CHECKER:
                src = ((x / cell) + (y / cell)) % 2 == 0 ? pa : pb;
                break;
            default:
                for (int k = 0; k < 4; k++)
                    o[k] = (float)((1 - param) * pa[k] + param * pb[k]);
                continue;
            }
            memcpy(o, src, 4 * sizeof *o);
        }
    return VV_OK;
}

void vv_image_to_rgb8(const vv_image *img, const double bg[3], uint8_t *rgb)
{
    size_t n = (size_t)img->width * img->height;
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++)
            rgb[3 * i + c] = to8(img->rgba[4 * i + c], img->rgba[4 * i + 3], bg[c]);
}

int vv_png_write_rgb8(const char *path, int width, int height, const uint8_t *rgb,
                      vv_error *err)
{
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "wb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", path, strerror(errno));
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    int rc = VV_OK;
    if (png == NULL || info == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    } else if (setjmp(png_jmpbuf(png))) {
        rc = vv_error_set(err, VV_EIO, 0, "%s: PNG write failed", path);
    } else {
        png_init_io(png, f);
        png_set_IHDR(png, info, (png_uint_32)width, (png_uint_32)height, 8, PNG_COLOR_TYPE_RGB,
                     PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
        png_write_info(png, info);
        for (int y = 0; y < height; y++)
            png_write_row(png, rgb + (size_t)y * width * 3);
        png_write_end(png, NULL);
    }
    png_destroy_write_struct(&png, &info);
    if (fclose(f) != 0 && rc == VV_OK)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", path, strerror(errno));
    if (rc == VV_OK && rename(tmp, path) != 0)
        rc = vv_error_set(err, VV_EIO, errno, "%s: cannot rename: %s", path, strerror(errno));
    if (rc != VV_OK)
        remove(tmp);
    return rc;
}

int vv_png_read_rgb8(const char *path, int *width, int *height, uint8_t **rgb, vv_error *err)
{
    png_image im;
    memset(&im, 0, sizeof im);
    im.version = PNG_IMAGE_VERSION;
    *rgb = NULL;
    if (!png_image_begin_read_from_file(&im, path))
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a readable PNG (%s)", path, im.message);
    im.format = PNG_FORMAT_RGB;
    uint8_t *buf = malloc(PNG_IMAGE_SIZE(im));
    if (buf == NULL) {
        png_image_free(&im);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    if (!png_image_finish_read(&im, NULL, buf, 0, NULL)) {
        free(buf);
        png_image_free(&im);
        return vv_error_set(err, VV_EFORMAT, 0, "%s: PNG read failed (%s)", path, im.message);
    }
    *width = (int)im.width;
    *height = (int)im.height;
    *rgb = buf;
    return VV_OK;
}

int vv_image_write_png(const vv_image *img, const double bg[3], const char *path, vv_error *err)
{
    uint8_t *rgb = malloc((size_t)img->width * img->height * 3 + 1);
    if (rgb == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    vv_image_to_rgb8(img, bg, rgb);
    int rc = vv_png_write_rgb8(path, img->width, img->height, rgb, err);
    free(rgb);
    return rc;
}

double vv_image_psnr(const vv_image *a, const vv_image *b, const double bg[3])
{
    if (a->width != b->width || a->height != b->height)
        return -1;
    double se = 0;
    size_t n = (size_t)a->width * a->height;
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) {
            double d = (double)to8(a->rgba[4 * i + c], a->rgba[4 * i + 3], bg[c]) -
                       (double)to8(b->rgba[4 * i + c], b->rgba[4 * i + 3], bg[c]);
            se += d * d;
        }
    if (se == 0)
        return INFINITY;
    double mse = se / (double)(n * 3);
    return 10.0 * log10(255.0 * 255.0 / mse);
}
