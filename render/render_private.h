/* Private to render/: camera math shared by the CPU and GPU paths, the octree and its
 * per-frame working set with ropes, the loader, the GL backend. */
#ifndef VV_RENDER_PRIVATE_H
#define VV_RENDER_PRIVATE_H

#include <math.h>

#include "vv_render.h"

/* Camera in float, set up identically for the GLSL shader and the CPU reference. */
typedef struct vv__cam {
    float eye[3], right[3], up[3], fwd[3];
    float tan_half, aspect, ortho_half_h;
    int ortho;
    int type;      /* 0 perspective, 1 orthographic, 2 light-field projector (vv_hpo) */
    float win[4];  /* image window: half width, half height, centre x, y (tangent units in
                    * perspective, world units in orthographic) */
    float hpo[4];  /* emitter x, emitter distance, viewer distance, viewer height (mm) */
    float hpo_half[2]; /* half screen width and height (mm) */
    float hpo_mm;  /* world units per mm */
    float center[3]; /* screen centre (world) */
    int width, height;
} vv__cam;

void vv__cam_setup(vv__cam *c, const vv_view *v);
/* World-space ray through the centre of pixel (px, py); row 0 at the top. */
void vv__cam_ray(const vv__cam *c, int px, int py, float o[3], float d[3]);
/* The screen rectangle (x0, y0, x1, y1 in pixels, pixel (i, j) centred at (i, j)) that holds
 * the projection of a box (level-0 voxel min corner and edge, placed by v2w); -1 where no
 * rectangle bounds it (a corner at or behind the eye, or the light-field camera). */
int vv__cam_box_rect(const vv__cam *c, const double v2w[12], const float box[4], float rect[4]);
/* Jitter hash in [0, 1), the same integer arithmetic as the shader's. */
float vv__jitter(uint32_t x, uint32_t y);

/* Ray of a volume in its level-0 voxel space (voxel i centred at i + 0.5): origin, unit
 * direction, and the world direction for shading. */
typedef struct vv__vray {
    float o[3], u[3];
    float world_dir[3];
} vv__vray;

/* A volume's placement as row-major 3x4 affines: level-0 voxel coordinates (voxel i centred
 * at i + 0.5) to world and back. */
typedef struct vv__place {
    double v2w[12], w2v[12];
    double max_voxel; /* world length of the longest voxel edge */
    double scale;     /* cube root of the voxel-to-world determinant over the voxel volume:
                       * world length per voxel-space length for rigid or uniform placements */
} vv__place;

void vv__place_make(vv__place *p, const vv_volume_desc *v, const vv_store_meta *m);
/* out = a * (p, 1); vectors (no translation) with vv__place_vec. */
void vv__place_point(const double a[12], const double p[3], double out[3]);
void vv__place_vec(const double a[12], const double p[3], double out[3]);

void vv__vray_make(vv__vray *r, const float o[3], const float d[3], const vv__place *p);
/* Slab intersection with [lo, hi]; returns 0 when missed. */
int vv__ray_box(const float o[3], const float u[3], const float lo[3], const float hi[3],
                float *t0, float *t1);

/* The cuts a volume's samples pass (the world's and its own), each with the affine from
 * level-0 voxel coordinates into the cut's own coordinates. */
typedef struct vv__cuts {
    int n;
    int type[2 * VV_MAX_CUTS], keep_outside[2 * VV_MAX_CUTS];
    float m[2 * VV_MAX_CUTS][12]; /* voxel -> cut coordinates, row-major 3x4 */
    float a[2 * VV_MAX_CUTS][3], b[2 * VV_MAX_CUTS][3];
} vv__cuts;

/* Non-zero when the voxel-space point p is cut away (the shader's cut_away()). */
static inline int vv__cut_away(const vv__cuts *c, const float p[3])
{
    for (int i = 0; i < c->n; i++) {
        const float *m = c->m[i];
        float q[3];
        for (int k = 0; k < 3; k++)
            q[k] = m[4 * k] * p[0] + m[4 * k + 1] * p[1] + m[4 * k + 2] * p[2] + m[4 * k + 3];
        int in;
        if (c->type[i] == VV_CUT_PLANE) {
            in = (q[0] - c->a[i][0]) * c->b[i][0] + (q[1] - c->a[i][1]) * c->b[i][1] +
                     (q[2] - c->a[i][2]) * c->b[i][2] <=
                 0.0f;
        } else if (c->type[i] == VV_CUT_BOX) {
            in = q[0] >= c->a[i][0] && q[1] >= c->a[i][1] && q[2] >= c->a[i][2] &&
                 q[0] <= c->b[i][0] && q[1] <= c->b[i][1] && q[2] <= c->b[i][2];
        } else {
            float e0 = q[0] - c->a[i][0], e1 = q[1] - c->a[i][1], e2 = q[2] - c->a[i][2];
            in = e0 * e0 + e1 * e1 + e2 * e2 <= c->b[i][0] * c->b[i][0];
        }
        if (in == c->keep_outside[i])
            return 1;
    }
    return 0;
}

/* Fills the cuts of volume i of a world. */
void vv__cuts_setup(vv__cuts *c, const vv_world *w, int i);
/* The world's cuts, mapped by world_m (row-major 3x4: the caller's points to world
 * coordinates), then own cuts, mapped by own_m (the caller's points to theirs). */
void vv__cuts_make(vv__cuts *c, const vv_world *w, const double world_m[12],
                   const vv_cut *own, int nown, const double own_m[12]);
/* Non-zero when every point of the voxel-space box [lo, hi] is cut away (conservative: it
 * may say 0 for a box that is). */
int vv__box_cut_away(const vv__cuts *c, const double lo[3], const double hi[3]);

/* Meshes (render_mesh.c): one hierarchy of boxes over every visible mesh's triangles in
 * world coordinates, in depth-first order (skip: the node after a node's subtree); leaves
 * hold up to 4 triangles. Both renderers walk it alike. */
typedef struct vv__mesh_node {
    float lo[3], hi[3];
    int32_t skip, first, count; /* count 0: an inner node, its first child follows it */
} vv__mesh_node;

typedef struct vv__mesh_tri {
    float p[3][3]; /* world positions */
    float n[3][3]; /* unit vertex normals */
    int mesh;
} vv__mesh_tri;

typedef struct vv__mesh_bvh {
    vv__mesh_node *nodes;
    int nnodes;
    vv__mesh_tri *tris;
    size_t ntris;
    vv__cuts cuts[VV_MAX_MESHES]; /* per mesh: the world's cuts and its own, world -> cut */
    uint64_t gen; /* differs for every build (the GL copy follows it) */
} vv__mesh_bvh;

typedef struct vv__mesh_hit {
    float t;     /* ray distance */
    int mesh;
    float n[3];  /* interpolated normal (not unit) */
} vv__mesh_hit;

int vv__mesh_bvh_build(vv__mesh_bvh *b, const vv_world *w, vv_error *err);
void vv__mesh_bvh_free(vv__mesh_bvh *b);
/* The nearest hit with tmin < t <= tmax that no cut removes (ties: the higher priority);
 * 0 when none. */
int vv__mesh_trace(const vv__mesh_bvh *b, const vv_world *w, const float o[3],
                   const float d[3], float tmin, float tmax, vv__mesh_hit *h);
/* The shader's buffer (out NULL: its size in floats): nodes from 0, triangles from *tri0,
 * materials from *mat0. */
size_t vv__mesh_floats(const vv__mesh_bvh *b, const vv_world *w, float *out, int *tri0,
                       int *mat0);

/* Shared shading and compositing parameters, in the form both renderers use. */
typedef struct vv__shade {
    int mode;
    float step;     /* level-0 voxels */
    float ert;
    float iso;      /* stored units */
    int jitter;
    int shading;
    float ka, kd, ks, shininess;
    float g2w[9];   /* gradient (voxel space) to world: the transpose of the world-to-voxel
                     * linear part, row-major */
    float bnd[3];   /* boundary enhancement kc, ks, ke */
    float view_dep;
    float type_max;
    int headlight;       /* 1: light from the eye; 0: the world's first light */
    float light_dir[3];  /* unit direction towards the light (world) */
    float light_color[3]; /* colour times intensity */
    int labels;          /* vv_label_mode */
    int label_comp;      /* 0: label, 1: label2 (the component of the label pair drawn) */
    float tint;
    vv__cuts cuts;
} vv__shade;

/* Blinn-Phong of a surface or mesh point with the surfaces' light (light: the first
 * volume's shading), both sides lit, n a unit normal (the shader's surface_lit()). */
void vv__surface_lit(const float rgb[3], const float n[3], const float view[3],
                     const vv__shade *light, float ka, float kd, float ks, float shininess,
                     float out[3]);
/* A mesh hit's colour and opacity: its material lit at normal n (not unit). */
void vv__mesh_shade(const vv_world_mesh *m, const float n[3], const float view[3],
                    const vv__shade *light, float out[4]);

void vv__shade_setup(vv__shade *sh, const vv_world *w, int vi, const vv_render_settings *s);
/* The label mode a volume draws: the settings' where it has a label table and the label
 * channels the mode and channel need (label2 for compare or label2), else none (its scan). */
int vv__label_mode(const vv_volume_desc *v, const vv_render_settings *s);
/* A voxel-space gradient in world axes (sh->g2w * g), as the shader computes it. */
static inline void vv__grad_world(const vv__shade *sh, const float g[3], float gw[3])
{
    for (int i = 0; i < 3; i++)
        gw[i] = sh->g2w[3 * i] * g[0] + sh->g2w[3 * i + 1] * g[1] + sh->g2w[3 * i + 2] * g[2];
}

/* ---- the ray tracer (render_trace.c; docs/ALGORITHMS.md, "Ray tracing") ---- */

typedef struct vv__tlight {
    int point;        /* 0 directional, 1 point */
    float v[3];       /* unit direction towards the light, or its position */
    float color[3];   /* colour times intensity */
    float att[3];     /* point: 1 / (c + l d + q d^2) */
} vv__tlight;

/* Lights, the shadow grid and the bounces, as both renderers use them. The grid holds, per
 * light, the transmittance from each of its points towards the light: point (i, j, k) at
 * lo + h (i, j, k), n[0] x n[1] x n[2] points. It is filled plane by plane along axis[l],
 * away from plane i0[l] (the light's, clamped to the grid) in fronts[l] fronts: a point
 * takes the value where its ray to the light crosses the plane before (bilinear), times the
 * segment's own transmittance. */
typedef struct vv__trace {
    int nl;                     /* 0: a headlight, no shadows */
    vv__tlight l[VV_MAX_LIGHTS];
    int shadows;
    float lo[3], h;
    int n[3];
    int axis[VV_MAX_LIGHTS], i0[VV_MAX_LIGHTS], fronts[VV_MAX_LIGHTS];
    int bounces;
    float bg[3];                /* what reflected rays that leave the world see */
    float eps;                  /* a reflected ray's offset from its mirror */
    float *T;                   /* the reference renderer's grids (nl of them) */
} vv__trace;

/* Lights, grid and plans for the world and its meshes' hierarchy under the settings;
 * VV_EINVAL for a mode or label mode the tracer does not draw (names in err). */
int vv__trace_setup(vv__trace *t, const vv_world *w, const vv__mesh_bvh *bvh,
                    const vv_render_settings *s, vv_error *err);
/* Where grid point (plane index ip along the light's axis, in-plane b, c) looks back to:
 * sets q (the point on the plane before, or the light) and returns the plane index of q, or
 * -1 when q is the light itself or lies off the grid (its transmittance is 1). */
int vv__trace_back(const vv__trace *t, int l, const float p[3], float q[3]);
/* Transmittance of grid l at world point x (trilinear; 1 off the grid). */
float vv__trace_shadow(const vv__trace *t, int l, const float x[3]);
/* The surfaces' and meshes' share of a segment's transmittance (both renderers). */
float vv__trace_geometry(const vv_world *w, const vv__mesh_bvh *bvh, const float p[3],
                         const float q[3]);
/* Fills t->T (allocating it): seg gives the volumes' transmittance of a segment. */
int vv__trace_sweep(vv__trace *t, const vv_world *w, const vv__mesh_bvh *bvh,
                    float (*seg)(void *ctx, const float p[3], const float q[3]), void *ctx,
                    vv_error *err);
/* Blinn-Phong, both sides, with every light and its shadow at world point x: n a unit
 * normal or zero (no orientation: diffuse as facing the light, no highlight); k = ka, kd,
 * ks, shininess; hard: x lies on a surface (the grid is read off it along the normal). */
void vv__trace_lit(const vv__trace *t, const float rgb[3], const float n[3],
                   const float view[3], const float k[4], const float x[3], int hard,
                   float out[3]);
void vv__trace_free(vv__trace *t);
/* The samples a shadow segment of world length len takes (at its sub-segments' middles). */
static inline int vv__trace_samples(const vv__trace *t, float len)
{
    float m = ceilf(len / (0.5f * t->h));
    return m < 1 ? 1 : m > 32 ? 32 : (int)m;
}

/* vv_renderer_pick of a world and its meshes' hierarchy (render_pick.c). */
int vv__world_pick(const vv_world *w, const vv__mesh_bvh *bvh, const vv_view *v, int px, int py,
                   double alpha, vv_pick *out, vv_error *err);

/* ---- octree metadata -------------------------------------------------------------------- */

typedef struct vv__octree {
    int levels;
    uint32_t B, A;
    uint64_t dims[3];
    uint32_t grid[VV_MAX_LEVELS][3];
    uint32_t level_offset[VV_MAX_LEVELS]; /* global brick id = offset + linear index */
    uint32_t total;
    uint8_t *state;       /* per global id: vv_brick_state of its own record */
    uint32_t *lo, *hi;    /* per global id: value range of the whole subtree, apron included */
} vv__octree;

int vv__octree_load(vv__octree *o, vv_store *s, int channel, vv_error *err);
void vv__octree_free(vv__octree *o);
uint32_t vv__brick_id(const vv__octree *o, int level, uint32_t x, uint32_t y, uint32_t z);
void vv__brick_coords(const vv__octree *o, uint32_t id, int *level, uint32_t c[3]);

/* ---- working set ------------------------------------------------------------------------ */

#define VV__SLOT_EMPTY (-1)
#define VV__SLOT_UNIFORM (-2)

/* One node of the per-frame working-set tree, as the shader reads it (std430, 80 bytes).
 * Ropes: face 2*axis for the low side, 2*axis+1 for the high side; -1 at the border. */
typedef struct vv__wsnode {
    int32_t child;    /* index of the first of 8 children (x fastest), or -1 for a leaf */
    int32_t slot;     /* atlas slot of the data brick as x | y << 8 | z << 16 (slot
                       * coordinates in the atlas), VV__SLOT_EMPTY or VV__SLOT_UNIFORM */
    int32_t brick_id; /* the brick this leaf wants (for feedback), -1 for none */
    int32_t level;
    int32_t rope[6];
    uint32_t occ[2]; /* occupancy of the data brick's 4x4x4 cells under the TF (bit x+4y+16z) */
    float box[4];  /* min corner (level-0 voxels) and edge */
    float data[4]; /* data brick origin (level-0 voxels) and voxel size; uniform: the
                    * scalar value, label and label2 */
} vv__wsnode;

/* An atlas slot as the working set refers to it: the slot (-1: none) and the generation of
 * its contents, which every upload into the slot advances, so that a reference taken before
 * an upload is seen to be stale (vv__cut_stale). */
typedef struct vv__slot_id {
    int32_t slot;
    uint32_t gen;
} vv__slot_id;

/* The ray tracer keeps the nodes outside the view at this many times the pixel error. */
#define VV__OFF_VIEW 4.0f

/* Inputs of a cut selection. */
typedef struct vv__cut_desc {
    const vv__octree *o;
    /* Label modes: the label channels' octrees (same grid; lab2 may be NULL), the mode and
     * the label table that decides which labels show. */
    const vv__octree *lab, *lab2;
    int labels, label_comp;
    const vv_label_lut *lut;
    const vv_tf *tf;
    int mode;
    float iso;
    int brute;   /* no culling by the TF or mode: every node in the frustum is drawn */
    int all;     /* ray tracer: nodes outside the frustum are kept too (secondary rays reach
                  * them), at a quarter of the detail (VV__OFF_VIEW times the pixel error) */
    const double *clip_lo, *clip_hi; /* sort-last: nodes wholly outside this world box are
                                      * empty (NULL: none) */
    double pixel_error;
    const vv_view *view;
    const vv__place *place;
    const vv__cuts *cuts; /* nodes wholly cut away are empty (never loaded); may be NULL */
    /* Atlas slot of a resident brick (slot -1: not resident), and the current generation of
     * a slot. */
    vv__slot_id (*slot_of)(void *ctx, uint32_t brick_id);
    uint32_t (*slot_gen)(void *ctx, int32_t slot);
    /* Called for every slot a leaf of the cut draws (its own brick or an ancestor's): gives
     * the slot's occupancy mask, and lets the caller keep the slot from eviction. */
    void (*slot_drawn)(void *ctx, int slot, uint32_t occ[2]);
    int atlas_slots[3]; /* slots per atlas axis, for the packed slot coordinates */
    void *ctx;
} vv__cut_desc;

typedef struct vv__want {
    uint32_t brick_id;
    int level;
    float dist; /* world distance from the eye */
} vv__want;

typedef struct vv__cut {
    vv__wsnode *nodes;
    int n, cap;
    vv__slot_id *ref; /* per node: the slot its leaf draws (vv__cut_attach), slot -1 none */
    int nref, capref; /* nref: nodes attached (0 after a build) */
    vv__want *want; /* desired leaves, one per leaf that has a brick to show */
    int nwant, capwant;
    int leaves, empty_leaves, resident, holes, finest, coarsest;
} vv__cut;

/* Selects the working set for a view (the nodes, their desired bricks, the ropes): which
 * bricks are resident plays no part, so a frame selects once (more only while the cut has to
 * be coarsened to fit the atlas). The leaves draw nothing until vv__cut_attach. */
int vv__cut_build(vv__cut *c, const vv__cut_desc *d, vv_error *err);
/* The coarsening steps a frame may take (pixel errors raised by 1.5 each, up to 12 times). */
#define VV__FIT_STEPS 13
/* The first of the pixel errors pe[0 .. kn - 1] (ascending) at which the cut would want at
 * most limit bricks that pinned() does not hold, by one walk of the octree; kn - 1 when none
 * fits. */
int vv__cut_fit(const vv__cut_desc *d, const double *pe, int kn, int limit,
                int (*pinned)(void *ctx, uint32_t brick_id));
/* Gives every desired leaf the slot of its own brick or of its nearest resident ancestor
 * (calling slot_drawn for each), and recounts resident leaves and holes. Called once the
 * frame's uploads are done, and again whenever slots changed since. */
int vv__cut_attach(vv__cut *c, const vv__cut_desc *d, vv_error *err);
/* Leaves whose slot was uploaded into since vv__cut_attach (0 when the cut is current; every
 * node when it was built and not attached since). */
int vv__cut_stale(const vv__cut *c, const vv__cut_desc *d);
void vv__cut_free(vv__cut *c);
/* Computes the ropes of a tree whose root is node 0 (used by vv__cut_build; exposed so that
 * tests can build unbalanced trees by hand). */
void vv__ropes_build(vv__wsnode *nodes);
/* Stackless traversal: calls fn for each leaf the ray crosses within [t0, t1], front to back,
 * with its entry and exit distances. The same loop as the shader's. Returns leaves visited. */
typedef void (*vv__leaf_fn)(void *ctx, int node, float ta, float tb);
int vv__ropes_traverse(const vv__wsnode *nodes, const float o[3], const float u[3], float t0,
                       float t1, vv__leaf_fn fn, void *ctx);

/* Non-zero when nothing in the value range [lo, hi] shows under the mode (the TF for DVR and
 * boundary, the isovalue for iso, zero for MIP). */
int vv__range_empty(int mode, const vv_tf *tf, float iso, uint32_t lo, uint32_t hi);

/* ---- PARC (render_parc.c) --------------------------------------------------------------- */

typedef struct vv__parc vv__parc;

typedef struct vv__parc_desc {
    int level;        /* 2^level cells per axis of the root cube */
    int mode;
    const vv_tf *tf;
    float iso;
    const vv__place *place;
    float eye[3];     /* world */
} vv__parc_desc;

int vv__parc_create(vv__parc **out, vv_store *s, const vv__octree *o, vv_error *err);
void vv__parc_destroy(vv__parc *p);
/* The finest level the octree's root cube divides into (cells of one voxel at most). */
int vv__parc_max_level(const vv__octree *o);
/* The non-empty cells as boxes of 8 floats (voxel min x, y, z, face mask, max x, y, z, 0):
 * face bit 2 * axis + side set for faces that border empty cells or the outside, bit 6 for a
 * box that holds the eye. *boxes grows as needed (*cap boxes). */
int vv__parc_boxes(vv__parc *p, const vv__parc_desc *d, float **boxes, int *nboxes, int *cap,
                   vv_error *err);

/* ---- loader and CPU cache --------------------------------------------------------------- */

typedef struct vv__loader vv__loader;

/* labels: ids handed over per voxel (0 none, 1 label, 2 label and label2, 0 where the store
 * has no label2), each id_bytes wide (2 or 4); gradients: read the gradient channel of level
 * 0 (where the store has one). */
int vv__loader_create(vv__loader **out, vv_store *s, const vv__octree *o, uint64_t budget,
                      int threads, int labels, int id_bytes, int gradients, vv_error *err);

void vv__loader_destroy(vv__loader *l);
/* Orders wants coarsest first, then nearest: the order of uploads and of loads. */
void vv__want_sort(vv__want *w, int n);
/* Replaces the pending requests (served coarsest first, then nearest). */
void vv__loader_request(vv__loader *l, const vv__want *w, int n);
/* A brick as the loader threads hand it over, ready for upload: every array S^3 voxels of
 * the brick with its apron. */
typedef struct vv__brick {
    const uint16_t *scalar;   /* widened to u16 (u8 values times 257) */
    const void *pairs;        /* nlabels ids per voxel, label (and label2), each id_bytes wide
                               * (2: u16, 4: u32); NULL with none */
    int nlabels;              /* label channels read: 0, 1 or 2 */
    int id_bytes;
    const uint32_t *gradient; /* packed gradients (level 0 of a store that has them), or NULL */
    int cells;                /* the ranges below are set (brick edge a multiple of 4, apron) */
    uint32_t cell_lo[64], cell_hi[64]; /* per 4x4x4 cell (bit x + 4y + 16z), the one-voxel
                                        * neighbourhood included: stored value range */
    uint32_t label_lo[2][64], label_hi[2][64]; /* label and label2 id ranges, likewise */
} vv__brick;
/* Id i of component k (0 label, 1 label2) of a brick's pairs. */
static inline uint32_t vv__brick_label(const vv__brick *b, size_t i, int k)
{
    size_t j = (size_t)b->nlabels * i + (size_t)k;
    return b->id_bytes == 4 ? ((const uint32_t *)b->pairs)[j] : ((const uint16_t *)b->pairs)[j];
}
/* Pins a cached brick (NULL when not cached); it stays valid until vv__loader_unpin. */
const vv__brick *vv__loader_pin(vv__loader *l, uint32_t brick_id);
void vv__loader_unpin(vv__loader *l, uint32_t brick_id);
/* Loads a brick synchronously (for the top levels before the first frame). */
int vv__loader_load_now(vv__loader *l, uint32_t brick_id, vv_error *err);
/* Failures not yet taken: up to max messages (each prefixed with the store's path) into
 * out, oldest first; *dropped receives, once the queue is empty, the failures that did not
 * fit it. */
#define VV__FAIL_QUEUE 32
int vv__loader_failures(vv__loader *l, vv_error *out, int max, int *dropped);
/* Non-zero when n bricks fit the CPU cache's budget together. */
int vv__loader_fits(const vv__loader *l, int n);
int vv__loader_pending(vv__loader *l);
/* Waits until a load completes or timeout_s passes. */
void vv__loader_wait(vv__loader *l, double timeout_s);
/* Waits until brick id is cached or failed, nothing more is being loaded, or timeout_s
 * passes. */
void vv__loader_wait_for(vv__loader *l, uint32_t id, double timeout_s);
uint64_t vv__loader_loads(const vv__loader *l);
uint64_t vv__loader_bytes(vv__loader *l);
int vv__loader_was_loaded(const vv__loader *l, uint32_t brick_id);
/* The brick could not be read or decoded: it was reported once and is never asked again;
 * its leaves draw the nearest good ancestor. */
int vv__loader_failed(vv__loader *l, uint32_t brick_id);

/* ---- GL backend ------------------------------------------------------------------------- */

typedef struct vv__gl vv__gl;

int vv__gl_create(vv__gl **out, int gpu_index, vv_error *err);
void vv__gl_destroy(vv__gl *g);
/* Makes the renderer's context current in the calling thread (several renderers may share
 * a thread). */
void vv__gl_current(vv__gl *g);
const char *vv__gl_renderer(const vv__gl *g);
/* Lays out the brick atlas: the fewest slots of S^3 voxels (16-bit) that hold need bricks,
 * within budget bytes (fewer when the budget holds fewer; VV_EBUDGET under 8); *slots
 * receives their number. Only the layers that hold the first `initial` slots are made (all
 * of them when initial <= 0); the rest come with vv__gl_atlas_grow. */
int vv__gl_atlas(vv__gl *g, int S, uint64_t budget, uint64_t need, int initial, int *slots,
                 vv_error *err);
/* Slots made so far (slots 0 .. n - 1 can be uploaded to). */
int vv__gl_atlas_allocated(const vv__gl *g);
/* Makes the layers of slots that hold `slots` slots (up to the layout's), copying every
 * atlas's contents; slot coordinates do not change. VV_EGPU when GL refuses (the atlas then
 * stays as it was). */
int vv__gl_atlas_grow(vv__gl *g, int slots, vv_error *err);
/* Uploads a brick into a slot: its u16 scalars, and its label pairs and packed gradients
 * where the atlases have them and the brick does (NULL: the slot's old ones stay, unread).
 * VV_EGL with the GL error when GL refused it (the slot's contents are then undefined). */
int vv__gl_upload(vv__gl *g, int slot, const uint16_t *scalar, const void *pairs,
                  const uint32_t *gradient, vv_error *err);
/* With gradients: a second atlas of RGBA8 packed gradients, slot for slot. */
int vv__gl_gradient_atlas(vv__gl *g, vv_error *err);
/* With labels: an atlas of the ids of n label channels (R16UI for one, RG16UI for two; R32UI
 * and RG32UI when wide), slot for slot (nearest, exact ids; a missing label2 reads as 0). */
int vv__gl_label_atlas(vv__gl *g, int n, int wide, vv_error *err);
/* Tests: the next n uploads fail as GL_OUT_OF_MEMORY would. */
void vv__gl_fail_uploads(vv__gl *g, int n);
/* Tests: a renderer's GL backend. */
vv__gl *vv__renderer_gl(vv_renderer *r);
void vv__gl_atlas_slots(const vv__gl *g, int slots[3]);
/* Lookup in a table of VV_TF_SIZE RGBA (vv_tf_lookup's interpolation). */
void vv__tf_lookup_in(const float *table, float type_max, float stored, float rgba[4]);
/* out (rows + 1 tables of VV_TF_SIZE RGBA): the table, then for each level L < rows the
 * table with every opacity a replaced by 1 - (1 - a)^(step 2^L), that of a step of step
 * voxels of level L. The ray casters look opacities up there instead of correcting each
 * sample (the correction of the interpolated opacity, not the same to the last bit). */
#define VV_TF_LEVEL_ROWS 16
void vv__tf_step_rows(const float *table, double step, int rows, float *out);

/* One volume of a frame as the ray caster reads it. */
typedef struct vv__gl_vol {
    int root, nnodes;         /* its working set in the frame's nodes */
    const vv__place *place;
    vv__shade sh;             /* shading, TF range, light, cuts, label mode */
    const float *tf_table;    /* VV_TF_SIZE RGBA */
    const vv_label_lut *label_lut; /* when it draws the label mode, else NULL (uploaded again
                                    * when the table or its version changes) */
    float dims[3];
    float gradient_scale;     /* stored magnitude byte 1.0 -> value units per voxel */
    int priority, bound;      /* overlaps; 1 + the surface bounding its data, 0 none */
} vv__gl_vol;

/* Runs the ray caster over a world of volumes into a width x height image, writing feedback
 * (frame number per brick id the rays reached). The frame-wide settings (mode, step,
 * termination, jitter, isovalue, boundary enhancement, label channel, tint) are the first
 * volume's shade's. */
typedef struct vv__gl_frame {
    const vv__cam *cam;
    const vv__wsnode *nodes;  /* the volumes' working sets, concatenated (brick ids offset
                               * per volume) */
    int nnodes;
    const vv__gl_vol *vols;
    int nvol;
    int A;
    int cell_edge; /* occupancy cell edge in voxels, 0 = no leaping */
    int labels;    /* the label mode of the volumes that draw labels (vv_label_mode) */
    int gradients; /* level-0 leaves shade with the stored gradient channel (every volume
                    * has one) */
    uint32_t total_bricks;
    uint32_t frame;
    uint32_t *ids_out;        /* outline mode: per pixel the first visible label (two u32,
                               * as vv__outline_apply reads them) */
    int brute;                /* sample every step from entry to exit (no skipping) */
    int parc;                 /* rays bounded by the PARC depth buffers (vv__gl_parc) */
    float parc_tmax;          /* world distance of depth 1 */
    int draft;                /* another frame follows if this one has holes: rays that reach
                               * level-0 leaves drawn from an ancestor's brick may leave them
                               * unshaded (stored-gradient frames), saying so in *unshaded */
    int *unshaded;
    const vv_world *world;    /* its surfaces (may be NULL) */
    const vv__mesh_bvh *bvh;  /* its meshes (may be NULL) */
    float surf_step;          /* sample distance where only surfaces are */
    const vv__trace *trace;   /* the ray tracer, or NULL */
    const double *clip_lo, *clip_hi; /* sort-last: rays clipped to this world box (or NULL) */
    double *shadow_ms;        /* receives the shadow pass's time (may be NULL) */
} vv__gl_frame;
/* PARC: rasterises the boxes' faces (vv__parc_boxes) for the camera into the near buffer
 * (front faces, less; eye boxes' back faces at 0) and the far buffer (back faces, greater),
 * each set's boxes in its voxel coordinates placed by its place (all sets into the same
 * buffers: the closest near and farthest far),
 * depth = world ray distance / tmax. */
typedef struct vv__parc_set {
    const vv__place *place;
    const float *boxes;
    int nboxes;
} vv__parc_set;
int vv__gl_parc(vv__gl *g, const vv__cam *c, const vv__parc_set *sets, int nsets, float tmax,
                double *ms, vv_error *err);
int vv__gl_render(vv__gl *g, const vv__gl_frame *f, float *rgba_out, uint32_t *feedback,
                  double *gpu_ms, vv_error *err);

/* Changes with every edit of the table. */
uint64_t vv__label_lut_version(const vv_label_lut *l);
/* The GPU's view of a label table's spans, which follows its dense table in the buffer
 * (render_labels.c). */
const float *vv__label_lut_spans(const vv_label_lut *l, size_t *floats);
/* Outline ids: two u32 per pixel, the first VV_OUTLINE_OUTSIDE (not a neighbour: outside a
 * slice's volume), VV_OUTLINE_NONE (no visible label) or VV_OUTLINE_TABLE + k for a label
 * of table luts[k], the second that label's id. */
#define VV_OUTLINE_OUTSIDE 0u
#define VV_OUTLINE_NONE 1u
#define VV_OUTLINE_TABLE 2u
/* Outline mode: paints, over img, the label colour on every pixel whose first visible label
 * differs from a 4-neighbour's, on the label's side. Shared by both renderers and slices. */
void vv__outline_apply(vv_image *img, const uint32_t *ids, const vv_label_lut *const *luts,
                       int nluts);
/* The comparison class of a label pair under a label table: 0 none, 1 agree, 2 only A,
 * 3 only B, 4 different ids. */
int vv__compare_class(const vv_label_lut *lut, uint32_t a, uint32_t b);

/* A bound of |grad F'| of surface s over its bounds (0: none, no skipping). Where only
 * surfaces are (no volume box holds the sample), both renderers skip the samples of the
 * grid that lie within |F'| / bound of the last one: there no surface can cross. */
float vv__surf_lipschitz(const vv_world *w, int s);
/* The samples of the step dt such a sample may skip: floor(0.9 |F'| / (L dt)), 0 when L is
 * 0 (then every sample is taken). */
static inline float vv__surf_skip(float f, float L, float dt)
{
    return L > 0 ? floorf(0.9f * fabsf(f) / (L * dt)) : 0.0f;
}
/* The world shader's sample distance for surfaces: step times the finest world voxel. */
float vv__surf_step(const vv_world *w, double step_vox);
/* The surfaces' table as the world shader reads it (vv__csg_floats: count, then fill). */
size_t vv__csg_floats(const vv_world *w, float *out, int *quad0, int *pert0, int *op0);

extern const char vv__raycast_glsl[], vv__raycast_common_glsl[];

#endif
