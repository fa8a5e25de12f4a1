/* Octree metadata, the per-frame working set (cut selection), ropes and the stackless
 * traversal (docs/ALGORITHMS.md, "Rope octree, stackless traversal"). */
#include "render_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

uint32_t vv__brick_id(const vv__octree *o, int level, uint32_t x, uint32_t y, uint32_t z)
{
    const uint32_t *g = o->grid[level];
    return o->level_offset[level] + (z * g[1] + y) * g[0] + x;
}

void vv__brick_coords(const vv__octree *o, uint32_t id, int *level, uint32_t c[3])
{
    int l = o->levels - 1;
    while (l > 0 && id < o->level_offset[l])
        l--;
    uint32_t i = id - o->level_offset[l];
    const uint32_t *g = o->grid[l];
    c[0] = i % g[0];
    c[1] = (i / g[0]) % g[1];
    c[2] = i / (g[0] * g[1]);
    *level = l;
}

int vv__octree_load(vv__octree *o, vv_store *s, int channel, vv_error *err)
{
    memset(o, 0, sizeof *o);
    const vv_store_meta *m = vv_store_meta_get(s);
    const vv_channel_info *ci = &m->ch[channel];
    o->levels = ci->levels;
    o->B = m->brick;
    o->A = m->apron;
    memcpy(o->dims, m->dims, sizeof o->dims);
    uint32_t total = 0;
    for (int l = 0; l < o->levels; l++) {
        memcpy(o->grid[l], ci->level[l].grid, sizeof o->grid[l]);
        o->level_offset[l] = total;
        total += o->grid[l][0] * o->grid[l][1] * o->grid[l][2];
    }
    o->total = total;
    o->state = calloc(total, 1);
    o->lo = calloc(total, sizeof *o->lo);
    o->hi = calloc(total, sizeof *o->hi);
    vv_node_info *tmp = calloc(total, sizeof *tmp);
    if (!o->state || !o->lo || !o->hi || !tmp) {
        free(tmp);
        vv__octree_free(o);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for %u nodes", total);
    }
    for (int l = 0; l < o->levels; l++) {
        uint32_t n = o->grid[l][0] * o->grid[l][1] * o->grid[l][2];
        int rc = vv_store_nodes_get(s, channel, l, tmp + o->level_offset[l], n, err);
        if (rc != VV_OK) {
            free(tmp);
            vv__octree_free(o);
            return rc;
        }
    }
    for (uint32_t i = 0; i < total; i++) {
        o->state[i] = tmp[i].state;
        o->lo[i] = tmp[i].vmin;
        o->hi[i] = tmp[i].vmax;
    }
    free(tmp);
    /* Subtree ranges, bottom up: an average's range is narrower than its children's, so a
     * node's own range would hide visible children from the TF test. */
    for (int l = 1; l < o->levels; l++) {
        const uint32_t *g = o->grid[l], *cg = o->grid[l - 1];
        for (uint32_t z = 0; z < g[2]; z++)
            for (uint32_t y = 0; y < g[1]; y++)
                for (uint32_t x = 0; x < g[0]; x++) {
                    uint32_t id = vv__brick_id(o, l, x, y, z);
                    for (uint32_t k = 0; k < 8; k++) {
                        uint32_t c[3] = {2 * x + (k & 1), 2 * y + ((k >> 1) & 1),
                                         2 * z + ((k >> 2) & 1)};
                        if (c[0] >= cg[0] || c[1] >= cg[1] || c[2] >= cg[2])
                            continue;
                        uint32_t cid = vv__brick_id(o, l - 1, c[0], c[1], c[2]);
                        o->lo[id] = o->lo[cid] < o->lo[id] ? o->lo[cid] : o->lo[id];
                        o->hi[id] = o->hi[cid] > o->hi[id] ? o->hi[cid] : o->hi[id];
                    }
                }
    }
    return VV_OK;
}

void vv__octree_free(vv__octree *o)
{
    free(o->state);
    free(o->lo);
    free(o->hi);
    memset(o, 0, sizeof *o);
}

/* ---- cut selection ---------------------------------------------------------------------- */

typedef struct frustum {
    float n[5][3];
    float d[5]; /* inside: dot(n, p) + d >= 0 */
} frustum;

static void fr_plane(frustum *f, int i, const float n[3], const float p[3])
{
    float l = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int a = 0; a < 3; a++)
        f->n[i][a] = n[a] / l;
    f->d[i] = -(f->n[i][0] * p[0] + f->n[i][1] * p[1] + f->n[i][2] * p[2]);
}

static void cross3f(const float a[3], const float b[3], float o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

static void frustum_setup(frustum *f, const vv__cam *c)
{
    const float *w = c->win;
    if (c->type == 2) {
        /* Projector rays start all along the viewer line: no culling. */
        for (int i = 0; i < 5; i++) {
            f->n[i][0] = 1;
            f->n[i][1] = f->n[i][2] = 0;
            f->d[i] = INFINITY;
        }
        return;
    }
    if (c->ortho) {
        const float *axes[2] = {c->right, c->up};
        for (int k = 0; k < 2; k++)
            for (int s = 0; s < 2; s++) {
                float n[3], p[3];
                float off = w[2 + k] + (s ? w[k] : -w[k]);
                for (int a = 0; a < 3; a++) {
                    n[a] = s ? -axes[k][a] : axes[k][a];
                    p[a] = c->eye[a] + off * axes[k][a];
                }
                fr_plane(f, 2 * k + s, n, p);
            }
    } else {
        float e[4][3], mid[3];
        for (int a = 0; a < 3; a++) {
            e[0][a] = c->fwd[a] + (w[2] + w[0]) * c->right[a];
            e[1][a] = c->fwd[a] + (w[2] - w[0]) * c->right[a];
            e[2][a] = c->fwd[a] + (w[3] + w[1]) * c->up[a];
            e[3][a] = c->fwd[a] + (w[3] - w[1]) * c->up[a];
            mid[a] = c->fwd[a] + w[2] * c->right[a] + w[3] * c->up[a];
        }
        const float *other[4] = {c->up, c->up, c->right, c->right};
        for (int i = 0; i < 4; i++) {
            float n[3];
            cross3f(other[i], e[i], n);
            if (n[0] * mid[0] + n[1] * mid[1] + n[2] * mid[2] < 0)
                for (int a = 0; a < 3; a++)
                    n[a] = -n[a];
            fr_plane(f, i, n, c->eye);
        }
    }
    fr_plane(f, 4, c->fwd, c->eye);
    if (c->ortho)
        f->d[4] = INFINITY; /* an orthographic view sees behind its eye point too */
}

static int sphere_visible(const frustum *f, const float ctr[3], float r)
{
    for (int i = 0; i < 5; i++)
        if (f->n[i][0] * ctr[0] + f->n[i][1] * ctr[1] + f->n[i][2] * ctr[2] + f->d[i] < -r)
            return 0;
    return 1;
}

typedef struct selector {
    const vv__cut_desc *d;
    vv__cut *c;
    vv__cam cam;
    frustum fr;
    float max_spacing;
    double eye_vox[3]; /* the eye in voxel coordinates */
    vv_error *err;
    int failed;
} selector;

static int push_nodes(vv__cut *c, int count)
{
    if (c->n + count > c->cap) {
        int cap = c->cap ? c->cap * 2 : 4096;
        while (cap < c->n + count)
            cap *= 2;
        vv__wsnode *nn = realloc(c->nodes, (size_t)cap * sizeof *nn);
        if (nn == NULL)
            return -1;
        c->nodes = nn;
        c->cap = cap;
    }
    int first = c->n;
    c->n += count;
    memset(c->nodes + first, 0, (size_t)count * sizeof *c->nodes);
    return first;
}

static void want_push(selector *S, uint32_t id, int level, float dist)
{
    vv__cut *c = S->c;
    if (c->nwant == c->capwant) {
        int cap = c->capwant ? c->capwant * 2 : 1024;
        vv__want *nw = realloc(c->want, (size_t)cap * sizeof *nw);
        if (nw == NULL) {
            S->failed = 1;
            return;
        }
        c->want = nw;
        c->capwant = cap;
    }
    c->want[c->nwant++] = (vv__want){id, level, dist};
}

int vv__range_empty(int mode, const vv_tf *tf, float iso, uint32_t lo, uint32_t hi)
{
    switch (mode) {
    case VV_MODE_MIP:
        return hi == 0;
    case VV_MODE_ISO:
        return (float)hi < iso;
    default:
        return vv_tf_range_empty(tf, lo, hi);
    }
}

static int scalar_empty(const selector *S, uint32_t lo, uint32_t hi)
{
    return vv__range_empty(S->d->mode, S->d->tf, S->d->iso, lo, hi);
}

/* Nothing of the node shows: by the scan's TF and mode, and in label modes by which labels
 * the table shows. */
/* Whether the voxel box [lo, hi] lies wholly outside the world box [clo, chi]. */
static int outside_clip(const vv__place *pl, const double lo[3], const double hi[3],
                        const double *clo, const double *chi)
{
    double a[3] = {INFINITY, INFINITY, INFINITY}, b[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int c = 0; c < 8; c++) {
        double p[3] = {c & 1 ? hi[0] : lo[0], c & 2 ? hi[1] : lo[1], c & 4 ? hi[2] : lo[2]}, q[3];
        vv__place_point(pl->v2w, p, q);
        for (int k = 0; k < 3; k++) {
            a[k] = fmin(a[k], q[k]);
            b[k] = fmax(b[k], q[k]);
        }
    }
    for (int k = 0; k < 3; k++)
        if (b[k] < clo[k] || a[k] > chi[k])
            return 1;
    return 0;
}

static int node_empty(const selector *S, uint32_t id)
{
    const vv__cut_desc *d = S->d;
    if (d->clip_lo || (d->cuts && d->cuts->n > 0)) {
        /* The node's voxel box, against the clip box and the cuts. */
        int level;
        uint32_t c[3];
        vv__brick_coords(d->o, id, &level, c);
        double size = (double)d->o->B * (double)(1u << level), lo[3], hi[3];
        for (int a = 0; a < 3; a++) {
            lo[a] = c[a] * size;
            hi[a] = fmin(lo[a] + size, (double)d->o->dims[a]);
        }
        if (d->clip_lo && outside_clip(d->place, lo, hi, d->clip_lo, d->clip_hi))
            return 1;
        if (d->cuts && d->cuts->n > 0 && vv__box_cut_away(d->cuts, lo, hi))
            return 1;
    }
    if (d->brute)
        return 0;
    int se = scalar_empty(S, d->o->lo[id], d->o->hi[id]);
    if (d->labels == VV_LABELS_NONE || d->lab == NULL)
        return se;
    const vv__octree *L = d->label_comp && d->lab2 ? d->lab2 : d->lab;
    int lv = vv_label_lut_any_visible(d->lut, L->lo[id], L->hi[id]);
    switch (d->labels) {
    case VV_LABELS_SURFACE:
        return !lv;
    case VV_LABELS_OUTLINE:
        return se && !lv;
    case VV_LABELS_MASK:
        return se || !lv;
    case VV_LABELS_COMPARE:
        return !vv_label_lut_any_visible(d->lut, d->lab->lo[id], d->lab->hi[id]) &&
               !(d->lab2 && vv_label_lut_any_visible(d->lut, d->lab2->lo[id], d->lab2->hi[id]));
    default:
        return se;
    }
}

/* The whole subtree holds one value in every channel the mode reads: no brick is needed,
 * data receives the values. Label surfaces need a brick for their normals. */
static int node_uniform(const selector *S, uint32_t id, float data[4])
{
    const vv__cut_desc *d = S->d;
    const vv__octree *o = d->o, *la = d->lab, *lb = d->lab2;
    int u = o->lo[id] == o->hi[id];
    data[0] = (float)o->lo[id];
    data[1] = data[2] = 0;
    if (d->labels == VV_LABELS_NONE || la == NULL)
        return u;
    if (d->labels == VV_LABELS_SURFACE || d->labels == VV_LABELS_COMPARE)
        u = 1; /* the scan is not drawn */
    u = u && la->lo[id] == la->hi[id] && (lb == NULL || lb->lo[id] == lb->hi[id]);
    if (!u)
        return 0;
    uint32_t a = la->lo[id], b = lb ? lb->lo[id] : 0;
    /* The ids as bits: a float holds only 24 of them. */
    memcpy(&data[1], &a, 4);
    memcpy(&data[2], &b, 4);
    if (d->labels == VV_LABELS_SURFACE)
        return vv_label_lut_opacity(d->lut, d->label_comp ? b : a) <= 0;
    if (d->labels == VV_LABELS_COMPARE)
        return vv__compare_class(d->lut, a, b) == 0;
    return 1;
}

/* World distance from the eye to a node's box, and its bounding sphere. */
/* World distance from the eye to a node's box (measured in voxel space, where the box is
 * axis aligned, and scaled back), and the box's bounding sphere in the world. */
static float node_geometry(const selector *S, const float box[4], float ctr[3], float *radius)
{
    const vv__place *pl = S->d->place;
    double c[3], cw[3], half[3], hw[3], q[3], qw[3];
    for (int a = 0; a < 3; a++) {
        double lo = box[a], hi = (double)box[a] + box[3];
        c[a] = 0.5 * (lo + hi);
        half[a] = 0.5 * box[3];
        double e = S->eye_vox[a];
        q[a] = e < lo ? lo - e : e > hi ? e - hi : 0;
    }
    vv__place_point(pl->v2w, c, cw);
    vv__place_vec(pl->v2w, q, qw);
    /* The radius: the longest transformed half diagonal. */
    double r2 = 0;
    for (int k = 0; k < 4; k++) {
        double h[3] = {half[0], k & 1 ? -half[1] : half[1], k & 2 ? -half[2] : half[2]}, l2 = 0;
        vv__place_vec(pl->v2w, h, hw);
        for (int a = 0; a < 3; a++)
            l2 += hw[a] * hw[a];
        r2 = l2 > r2 ? l2 : r2;
    }
    for (int a = 0; a < 3; a++)
        ctr[a] = (float)cw[a];
    *radius = (float)sqrt(r2);
    return (float)sqrt(qw[0] * qw[0] + qw[1] * qw[1] + qw[2] * qw[2]);
}

/* What a node of the octree is for the view: NODE_EMPTY (outside the grid, nothing shows,
 * or outside the frustum), NODE_UNIFORM (one value in the whole subtree: uni receives it) or
 * NODE_DATA, with its brick id, distance and projected voxel size in pixels. */
enum { NODE_EMPTY, NODE_UNIFORM, NODE_DATA };

static int classify(const selector *S, int level, const uint32_t co[3], const float box[4],
                    uint32_t *id, float *dist, float *proj, float uni[4])
{
    const vv__octree *o = S->d->o;
    const uint32_t *g = o->grid[level];
    if (co[0] >= g[0] || co[1] >= g[1] || co[2] >= g[2])
        return NODE_EMPTY;
    *id = vv__brick_id(o, level, co[0], co[1], co[2]);
    if (node_empty(S, *id))
        return NODE_EMPTY;
    float ctr[3], radius;
    *dist = node_geometry(S, box, ctr, &radius);
    int off = !sphere_visible(&S->fr, ctr, radius);
    if (off && !S->d->all)
        return NODE_EMPTY;
    if (node_uniform(S, *id, uni))
        return NODE_UNIFORM;
    float vox = S->max_spacing * (float)(1u << level) / (off ? VV__OFF_VIEW : 1.0f);
    if (S->cam.ortho)
        *proj = vox * (float)S->cam.height / (2.0f * S->cam.ortho_half_h);
    else
        *proj =
            *dist > 0 ? vox * (float)S->cam.height / (2.0f * *dist * S->cam.tan_half) : INFINITY;
    return NODE_DATA;
}

static void node_box_of(const vv__octree *o, int level, const uint32_t co[3], float box[4])
{
    float size = (float)o->B * (float)(1u << level);
    for (int a = 0; a < 3; a++)
        box[a] = (float)co[a] * size;
    box[3] = size;
}

static void select_node(selector *S, int idx, int level, const uint32_t co[3])
{
    const vv__cut_desc *d = S->d;
    vv__cut *c = S->c;
    vv__wsnode *nd = &c->nodes[idx];
    nd->level = level;
    nd->child = -1;
    nd->slot = VV__SLOT_EMPTY;
    nd->brick_id = -1;
    node_box_of(d->o, level, co, nd->box);
    c->leaves++;
    uint32_t id = 0;
    float dist = 0, proj = 0, uni[4];
    int kind = classify(S, level, co, nd->box, &id, &dist, &proj, uni);
    if (kind == NODE_EMPTY) {
        c->empty_leaves++;
        return;
    }
    if (kind == NODE_UNIFORM) {
        /* The whole subtree holds one value: no brick needed at any level. */
        nd->slot = VV__SLOT_UNIFORM;
        memcpy(nd->data, uni, 3 * sizeof uni[0]);
        return;
    }
    if (level > 0 && proj > d->pixel_error) {
        c->leaves--;
        int first = push_nodes(c, 8);
        if (first < 0) {
            S->failed = 1;
            return;
        }
        c->nodes[idx].child = first;
        for (int k = 0; k < 8; k++) {
            uint32_t cc[3] = {2 * co[0] + (k & 1), 2 * co[1] + ((k >> 1) & 1),
                              2 * co[2] + ((k >> 2) & 1)};
            select_node(S, first + k, level - 1, cc);
            if (S->failed)
                return;
        }
        return;
    }
    /* A desired leaf: drawn with its own brick or its nearest resident ancestor once the
     * frame's uploads are done (vv__cut_attach). */
    nd->brick_id = (int32_t)id;
    want_push(S, id, level, dist);
    c->finest = level < c->finest ? level : c->finest;
    c->coarsest = level > c->coarsest ? level : c->coarsest;
}

static void selector_setup(selector *S)
{
    const vv__cut_desc *d = S->d;
    vv__cam_setup(&S->cam, d->view);
    frustum_setup(&S->fr, &S->cam);
    S->max_spacing = (float)d->place->max_voxel;
    double eye[3] = {S->cam.eye[0], S->cam.eye[1], S->cam.eye[2]};
    vv__place_point(d->place->w2v, eye, S->eye_vox);
}

/* Adds to want[k] the desired leaves of the subtree at pixel error pe[k] (not held by a
 * pinned slot), for each k < kn where the node's parent was refined: the node is a leaf for
 * the k whose pixel error its voxels fit, and refined for the finer ones. */
static void count_wants(const selector *S, int level, const uint32_t co[3], const double *pe,
                        int kn, int (*pinned)(void *, uint32_t), int *want)
{
    const vv__octree *o = S->d->o;
    float box[4], dist = 0, proj = 0, uni[4];
    uint32_t id = 0;
    node_box_of(o, level, co, box);
    if (classify(S, level, co, box, &id, &dist, &proj, uni) != NODE_DATA)
        return;
    int kl = 0; /* the first k at which it is a leaf */
    if (level > 0)
        while (kl < kn && proj > pe[kl])
            kl++;
    if (!pinned(S->d->ctx, id))
        for (int k = kl; k < kn; k++)
            want[k]++;
    if (kl == 0)
        return;
    for (int j = 0; j < 8; j++) {
        uint32_t cc[3] = {2 * co[0] + (j & 1), 2 * co[1] + ((j >> 1) & 1),
                          2 * co[2] + ((j >> 2) & 1)};
        count_wants(S, level - 1, cc, pe, kl, pinned, want);
    }
}

int vv__cut_fit(const vv__cut_desc *d, const double *pe, int kn, int limit,
                int (*pinned)(void *ctx, uint32_t brick_id))
{
    selector S = {.d = d};
    selector_setup(&S);
    int want[VV__FIT_STEPS] = {0};
    kn = kn < VV__FIT_STEPS ? kn : VV__FIT_STEPS;
    uint32_t root[3] = {0, 0, 0};
    count_wants(&S, d->o->levels - 1, root, pe, kn, pinned, want);
    for (int k = 0; k < kn; k++)
        if (want[k] <= limit)
            return k;
    return kn - 1;
}

int vv__cut_build(vv__cut *c, const vv__cut_desc *d, vv_error *err)
{
    selector S = {.d = d, .c = c, .err = err};
    selector_setup(&S);
    c->n = 0;
    c->nref = 0;
    c->nwant = 0;
    c->leaves = c->empty_leaves = c->resident = c->holes = 0;
    c->finest = d->o->levels;
    c->coarsest = -1;
    if (push_nodes(c, 1) < 0)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the working set");
    uint32_t root[3] = {0, 0, 0};
    select_node(&S, 0, d->o->levels - 1, root);
    if (S.failed)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the working set");
    for (int f = 0; f < 6; f++)
        c->nodes[0].rope[f] = -1;
    vv__ropes_build(c->nodes);
    return VV_OK;
}

int vv__cut_attach(vv__cut *c, const vv__cut_desc *d, vv_error *err)
{
    const vv__octree *o = d->o;
    const int *as = d->atlas_slots;
    if (c->capref < c->n) {
        vv__slot_id *nr = realloc(c->ref, (size_t)c->cap * sizeof *nr);
        if (nr == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the working set");
        c->ref = nr;
        c->capref = c->cap;
    }
    c->resident = c->holes = 0;
    for (int i = 0; i < c->n; i++) {
        vv__wsnode *nd = &c->nodes[i];
        c->ref[i] = (vv__slot_id){-1, 0};
        if (nd->child >= 0 || nd->brick_id < 0)
            continue;
        int level;
        uint32_t co[3];
        vv__brick_coords(o, (uint32_t)nd->brick_id, &level, co);
        nd->slot = VV__SLOT_EMPTY;
        for (int l = level; l < o->levels; l++) {
            uint32_t sh = (uint32_t)(l - level);
            uint32_t aid = vv__brick_id(o, l, co[0] >> sh, co[1] >> sh, co[2] >> sh);
            vv__slot_id id = d->slot_of(d->ctx, aid);
            if (id.slot < 0)
                continue;
            int slot = id.slot;
            c->ref[i] = id;
            nd->slot = (slot % as[0]) | (((slot / as[0]) % as[1]) << 8) |
                       ((slot / (as[0] * as[1])) << 16);
            if (d->slot_drawn)
                d->slot_drawn(d->ctx, slot, nd->occ);
            else
                nd->occ[0] = nd->occ[1] = UINT32_MAX;
            float asz = (float)o->B * (float)(1u << l);
            for (int a = 0; a < 3; a++)
                nd->data[a] = (float)(co[a] >> sh) * asz;
            nd->data[3] = (float)(1u << l);
            if (l == level)
                c->resident++;
            break;
        }
        if (nd->slot == VV__SLOT_EMPTY)
            c->holes++;
    }
    c->nref = c->n;
    return VV_OK;
}

int vv__cut_stale(const vv__cut *c, const vv__cut_desc *d)
{
    if (c->nref != c->n)
        return c->n;
    int n = 0;
    for (int i = 0; i < c->n; i++)
        if (c->ref[i].slot >= 0 && d->slot_gen(d->ctx, c->ref[i].slot) != c->ref[i].gen)
            n++;
    return n;
}

void vv__cut_free(vv__cut *c)
{
    free(c->nodes);
    free(c->ref);
    free(c->want);
    memset(c, 0, sizeof *c);
}

/* ---- ropes ------------------------------------------------------------------------------ */

static void ropes_children(vv__wsnode *nodes, int i)
{
    int c0 = nodes[i].child;
    if (c0 < 0)
        return;
    for (int k = 0; k < 8; k++) {
        vv__wsnode *c = &nodes[c0 + k];
        for (int a = 0; a < 3; a++) {
            int bit = (k >> a) & 1;
            for (int s = 0; s < 2; s++) {
                int f = 2 * a + s;
                if (bit != s) {
                    /* The face looks into the parent: the sibling on the other side. */
                    c->rope[f] = c0 + (k ^ (1 << a));
                    continue;
                }
                /* An outer face: the parent's rope M is a leaf (keep it) or a node of the
                 * parent's size, whose child across the face has this child's size. */
                int M = nodes[i].rope[f];
                if (M >= 0 && nodes[M].child >= 0)
                    M = nodes[M].child + (k ^ (1 << a));
                c->rope[f] = M;
            }
        }
    }
    for (int k = 0; k < 8; k++)
        ropes_children(nodes, c0 + k);
}

void vv__ropes_build(vv__wsnode *nodes)
{
    ropes_children(nodes, 0);
}

static int descend(const vv__wsnode *nodes, int n, const float p[3])
{
    while (nodes[n].child >= 0) {
        const float *b = nodes[n].box;
        float h = 0.5f * b[3];
        int k = (p[0] >= b[0] + h) | ((p[1] >= b[1] + h) << 1) | ((p[2] >= b[2] + h) << 2);
        n = nodes[n].child + k;
    }
    return n;
}

int vv__ropes_traverse(const vv__wsnode *nodes, const float o[3], const float u[3], float t0,
                       float t1, vv__leaf_fn fn, void *ctx)
{
    const float *rb = nodes[0].box;
    float lo[3] = {rb[0], rb[1], rb[2]}, hi[3] = {rb[0] + rb[3], rb[1] + rb[3], rb[2] + rb[3]};
    float ta, tb;
    if (!vv__ray_box(o, u, lo, hi, &ta, &tb))
        return 0;
    ta = ta > t0 ? ta : t0;
    tb = tb < t1 ? tb : t1;
    if (ta >= tb)
        return 0;
    const float eps = 1e-3f;
    float t = ta, p[3];
    for (int a = 0; a < 3; a++)
        p[a] = o[a] + u[a] * (t + eps);
    int n = descend(nodes, 0, p), visited = 0;
    for (int guard = 0; guard < 1 << 22; guard++) {
        const float *b = nodes[n].box;
        float tx = INFINITY;
        int face = -1;
        for (int a = 0; a < 3; a++) {
            if (u[a] > 0) {
                float te = (b[a] + b[3] - o[a]) / u[a];
                if (te < tx) {
                    tx = te;
                    face = 2 * a + 1;
                }
            } else if (u[a] < 0) {
                float te = (b[a] - o[a]) / u[a];
                if (te < tx) {
                    tx = te;
                    face = 2 * a;
                }
            }
        }
        if (tx < t)
            tx = t;
        float te = tx < tb ? tx : tb;
        fn(ctx, n, t, te);
        visited++;
        if (tx >= tb || face < 0)
            break;
        int M = nodes[n].rope[face];
        if (M < 0)
            break;
        t = tx;
        for (int a = 0; a < 3; a++)
            p[a] = o[a] + u[a] * (t + eps);
        n = descend(nodes, M, p);
    }
    return visited;
}
