/*
 * vv_render.h - the scene model (VolVis: a World of Volumes, Lights and a View), transfer
 * functions, the out-of-core GPU ray caster over a rope octree, and the brute-force CPU
 * reference renderer that the tests use as an oracle.
 *
 * Coordinates: world units are the volume's physical unit (spacing times voxel index). A
 * volume occupies [0, dims * spacing] before its transform; voxel i has its centre at
 * (i + 0.5) * spacing.
 */
#ifndef VV_RENDER_H
#define VV_RENDER_H

#include <stddef.h>
#include <stdint.h>

#include "vv_common.h"
#include "vv_store.h"

/* ---- transfer functions ----------------------------------------------------------------- */

#define VV_TF_SIZE 4096

/* A 1D RGBA transfer function, tabulated at VV_TF_SIZE points over the stored value range
 * (0..255 for u8 channels, 0..65535 for u16), linearly interpolated. rgb and alpha in 0..1;
 * alpha is the opacity of one level-0 voxel of travel. */
typedef struct vv_tf vv_tf;

/* Presets: "ct-bone", "ct-soft" (in Hounsfield units; a store of unsigned values is read as
 * HU + 1024, the usual CT storage), "mri" and "grayscale" (from the store's histogram).
 * hist may be NULL (the value range is used instead). */
int vv_tf_preset(vv_tf **out, const char *name, const vv_store_meta *m, const uint64_t *hist,
                 vv_error *err);
/* The q-quantile (0..1) of the non-background (stored > 0) histogram, in stored units; hist
 * may be NULL (then linear in the value range). */
double vv_hist_percentile(const vv_store_meta *m, const uint64_t *hist, double q);
/* The default for a store with no TF: a grayscale ramp over the 1st..99th percentile of its
 * non-background histogram. */
int vv_tf_default(vv_tf **out, const vv_store_meta *m, const uint64_t *hist, vv_error *err);
/* Window/level in original units: a grayscale ramp of colour and opacity across the window. */
int vv_tf_window(vv_tf **out, double width, double level, const vv_store_meta *m,
                 vv_error *err);
/* Parses a TF JSON document (see docs/TRANSFER_FUNCTIONS.md); name is used in messages. */
int vv_tf_parse(vv_tf **out, const char *json, size_t len, const char *name,
                const vv_store_meta *m, const uint64_t *hist, vv_error *err);
/* Reads a TF JSON file, or takes a preset name. */
int vv_tf_load(vv_tf **out, const char *path_or_preset, const vv_store_meta *m,
               const uint64_t *hist, vv_error *err);
void vv_tf_destroy(vv_tf *tf);
/* VV_TF_SIZE * 4 floats, RGBA. */
const float *vv_tf_table(const vv_tf *tf);
/* Non-zero when every stored value in [lo, hi] maps to zero opacity (O(1), prefix table). */
int vv_tf_range_empty(const vv_tf *tf, uint32_t lo, uint32_t hi);
/* RGBA at a stored value (interpolated as the renderers do). */
void vv_tf_lookup(const vv_tf *tf, float stored, float rgba[4]);
/* The stored maximum the table spans (255 or 65535). */
uint32_t vv_tf_type_max(const vv_tf *tf);

/* ---- label tables ----------------------------------------------------------------------- */

#define VV_LABEL_IDS 65536

/* A colour and an opacity for every 32-bit label id (opacity 0: hidden). */
typedef struct vv_label_lut vv_label_lut;

/* Names and colours from names_path (a label table file, see `volvault help ingest`) when
 * given, else from the store's table (m may be NULL); ids without a colour take the default
 * palette. Every id but 0 (the background) starts visible, opacity 1. */
int vv_label_lut_create(vv_label_lut **out, const vv_store_meta *m, const char *names_path,
                        vv_error *err);
void vv_label_lut_destroy(vv_label_lut *l);
/* Back to the colours and visibility it was created with (a new version for the GPU). */
void vv_label_lut_reset(vv_label_lut *l);
/* Overrides, applied in order: comma-separated SELECTOR:ACTION[:ACTION...] items. Selector:
 * an id, a range LO-HI, '*' (every id but 0) or a name pattern ('hippocampus*', matched
 * without regard to case). Actions: on, off, opacity=F, color=RRGGBB. Errors: VV_EINVAL
 * (syntax), VV_ERANGE (ids beyond 4294967295), VV_ENOTFOUND (a name no label has). */
int vv_label_lut_apply(vv_label_lut *l, const char *spec, vv_error *err);
/* One id's colour (rgb may be NULL to keep it) and opacity (< 0 keeps it). */
void vv_label_lut_set(vv_label_lut *l, uint32_t id, const float rgb[3], float opacity);
/* The dense part: VV_LABEL_IDS * 4 floats (rgb, opacity) for the ids below VV_LABEL_IDS. */
const float *vv_label_lut_table(const vv_label_lut *l);
/* Any id's colour and opacity. */
void vv_label_lut_color(const vv_label_lut *l, uint32_t id, float rgba[4]);
float vv_label_lut_opacity(const vv_label_lut *l, uint32_t id);
/* Name of an id, or NULL. */
const char *vv_label_lut_name(const vv_label_lut *l, uint32_t id);
/* Non-zero when some id in [lo, hi] is visible (O(1) below VV_LABEL_IDS, else the spans'
 * overrides it meets). */
int vv_label_lut_any_visible(const vv_label_lut *l, uint32_t lo, uint32_t hi);
/* The default palette: neighbouring ids get distant hues; ids past 16 bits a hue from
 * vv_label_hash, so that every id has a stable colour. */
void vv_label_palette(uint32_t id, float rgb[3]);
uint32_t vv_label_hash(uint32_t x);

/* ---- view ------------------------------------------------------------------------------- */

/* Light-field projector rays, horizontal parallax only (docs/ALGORITHMS.md, "Light-field
 * display geometry"). Display coordinates in mm: the screen in the plane z = 0 centred at
 * the origin, x to the right, y up, the viewers at z > 0 and the emitters behind the
 * screen. Projector pixel (px, py) lights the screen point S of the same place in the
 * screen rectangle; its scene ray
 * keeps the beam's horizontal slope from the emitter at (emitter_x, -, -emitter_dist) and
 * takes its vertical component from the virtual viewer's eye at height viewer_height and
 * distance viewer_dist: it starts on the viewer line at x_v = s_x + (s_x - emitter_x) *
 * viewer_dist / emitter_dist and passes through S. The display frame sits in the world at
 * the view's center (the screen centre), facing the view's eye, with the view's up; one
 * display mm is world_per_mm world units. */
typedef struct vv_hpo {
    int on;
    double emitter_x;
    double emitter_dist, viewer_dist, viewer_height;
    double screen_w, screen_h;
    double world_per_mm;
} vv_hpo;

typedef struct vv_view {
    int width, height;  /* pixels */
    int ortho;          /* orthographic projection */
    double eye[3];      /* world */
    double center[3];   /* look-at point */
    double up[3];
    double fov_deg;     /* vertical field of view (perspective) */
    double ortho_height; /* world height of the view (orthographic) */
    double shift[2];    /* off-axis window: its centre moved by this many half widths (right)
                         * and half heights (up); 0, 0 = centred (quilts, display observers) */
    vv_hpo hpo;         /* hpo.on: light-field projector rays instead of the camera's */
} vv_view;

/* Orbit around a box: azimuth about +z from -y, elevation towards +z, distance in units of
 * the box diagonal. Keeps width, height, ortho and fov. */
void vv_view_orbit(vv_view *v, const double box_min[3], const double box_max[3], double az_deg,
                   double el_deg, double dist);
/* The ray the renderers cast through pixel (px, py) of v (0, 0 at the top left): its origin
 * (the eye; a point of an orthographic view's plane; a projector view's viewer line) and
 * unit direction, in world coordinates. */
void vv_view_ray(const vv_view *v, int px, int py, double o[3], double d[3]);
/* front back left right top bottom; VV_EINVAL for other names. */
int vv_view_named(vv_view *v, const char *name, const double box_min[3], const double box_max[3],
                  vv_error *err);

/* ---- world ------------------------------------------------------------------------------ */

typedef enum vv_render_mode {
    VV_MODE_DVR = 0, /* direct volume rendering, Phong shaded */
    VV_MODE_MIP,     /* maximum intensity projection */
    VV_MODE_ISO,     /* first-hit isosurface, shaded */
    VV_MODE_BOUNDARY /* DVR with boundary enhancement and view-dependent transparency */
} vv_render_mode;

/* How a volume's segmentation is drawn (its label table is the volume's lut). */
typedef enum vv_label_mode {
    VV_LABELS_NONE = 0, /* the scan alone */
    VV_LABELS_SURFACE,  /* labels alone: shaded label surfaces, normals from the smoothed
                         * boundary, each surface crossed composited at its label's opacity */
    VV_LABELS_TINT,     /* the scan's rendering tinted by the label colour */
    VV_LABELS_OUTLINE,  /* the scan's rendering with the outlines of the first visible label
                         * surfaces drawn over it (image space, one pixel) */
    VV_LABELS_MASK,     /* the scan only inside visible labels */
    VV_LABELS_COMPARE   /* label against label2 as surfaces: agreement, only in label, only
                         * in label2 and both-but-different in vv_compare_colors */
} vv_label_mode;

/* Colours of the comparison classes: agree, only in A, only in B, different ids. */
extern const float vv_compare_colors[4][3];

typedef struct vv_light {
    int directional;  /* 1: direction (towards the light); 0: point at position */
    double vec[3];
    double color[3];
    double intensity;
    double attenuation[3]; /* point lights: 1 / (c + l d + q d^2) at distance d */
} vv_light;

/* Cut geometry (VolVis DataCut). A plane keeps, as its inside, the half-space its normal
 * points away from: dot(p - point, normal) <= 0; a box its interior [min, max]; a sphere its
 * ball. keep_outside keeps the rest instead. World cuts are in world coordinates, a volume's
 * own in the volume's coordinates (voxel index times spacing, before its transform). */
typedef enum vv_cut_type { VV_CUT_PLANE = 0, VV_CUT_BOX, VV_CUT_SPHERE } vv_cut_type;

typedef struct vv_cut {
    int type;
    int keep_outside;
    double a[3]; /* plane: a point; box: min; sphere: centre */
    double b[3]; /* plane: unit normal; box: max; sphere: radius in b[0] */
} vv_cut;

#define VV_MAX_CUTS 8

/* Functionally defined surfaces (docs/WORLD.md; docs/ALGORITHMS.md, "Many volumes"): CSG
 * trees of quadrics with perturbations, compiled to a postfix program over one table per world. A primitive is
 * F'(p) = F(p) + sum_i f_i R_i(p), F and Q_i quadrics, R_i = Q_i^3 where Q_i >= 0 and 0
 * elsewhere; inside is F' >= 0. Union is max, intersection min, difference min(a, -b). */
#define VV_MAX_SURFACES 8
#define VV_MAX_QUADRICS 64
#define VV_MAX_CSG_OPS 128

enum { VV_CSG_PRIM = 0, VV_CSG_MAX, VV_CSG_MIN, VV_CSG_NEG };

typedef struct vv_csg {
    int nq;                        /* quadrics: x^2 y^2 z^2 xy yz xz x y z 1 */
    double q[VV_MAX_QUADRICS][10];
    int qpert[VV_MAX_QUADRICS][2]; /* a primitive's perturbations: first, count */
    int np;
    double pf[VV_MAX_QUADRICS];    /* perturbation weight f_i and its quadric Q_i */
    int pq[VV_MAX_QUADRICS];
    int nops;
    int op[VV_MAX_CSG_OPS][2];     /* opcode, argument (the quadric of VV_CSG_PRIM) */
} vv_csg;

typedef struct vv_surface {
    char name[64];
    int op0, nops;          /* its program in the world's vv_csg */
    double color[3], opacity;
    double ka, kd, ks, shininess;
    double lo[3], hi[3];    /* where rays look for it (world) */
    int hidden;             /* only bounds a volume */
    double reflectance;     /* mirror share of its colour (ray tracer) */
} vv_surface;

/* Triangle meshes (docs/WORLD.md, "Meshes"): what a mesh file holds. */
typedef struct vv_mesh_geom {
    float *pos;     /* 3 per vertex, the file's coordinates */
    size_t nv;
    uint32_t *tri;  /* 3 vertex numbers per triangle (polygons as fans) */
    size_t nt;
} vv_mesh_geom;
/* Reads OBJ, PLY (ascii or binary) or STL (binary or ASCII) by the name's ending. Errors
 * (VV_EFORMAT) name the file and the face, vertex or line: an index out of range, a
 * coordinate that is not finite, a truncated file. */
int vv_mesh_geom_read(vv_mesh_geom *g, const char *path, vv_error *err);
void vv_mesh_geom_free(vv_mesh_geom *g);

#define VV_MAX_MESHES 16

/* A mesh placed in a world. */
typedef struct vv_world_mesh {
    char name[64];
    const vv_mesh_geom *geom; /* borrowed */
    double matrix[12];        /* file coordinates to world, row-major 3x4 */
    double color[3], opacity;
    double ka, kd, ks, shininess;
    int priority;             /* where two meshes' surfaces coincide, the higher is drawn */
    double reflectance;       /* mirror share of its colour (ray tracer) */
    vv_cut cuts[VV_MAX_CUTS]; /* its own cuts, in the file's coordinates */
    int cut_count;
    int hidden;
} vv_world_mesh;

/* One volume of a world: a store's scalar channel with its TF and placement. */
typedef struct vv_volume_desc {
    vv_store *store;   /* borrowed; must stay open while the world is used */
    const vv_tf *tf;   /* borrowed */
    double matrix[16];   /* volume coordinates (voxel index times spacing, the store's unit)
                          * to world: a row-major affine 4x4, applied before translate;
                          * vv_world_single sets the identity */
    double translate[3]; /* world offset of the volume's origin, after matrix */
    int shading;       /* Phong shading on */
    double ka, kd, ks, shininess;
    const vv_label_lut *lut; /* borrowed; non-NULL: the label channels are loaded with the
                              * scan and can be drawn (vv_render_settings.labels) */
    vv_cut cuts[VV_MAX_CUTS]; /* the volume's own cuts, in its coordinates */
    int cut_count;
    int hidden;   /* not drawn */
    int priority; /* overlaps: the higher priority's material wins */
    int bound;    /* 1 + the surface whose inside bounds the volume's data (a shell); 0 none */
} vv_volume_desc;

#define VV_MAX_VOLUMES 128
#define VV_MAX_LIGHTS 8
#define VV_TRACE_MAX_BOUNCES 8

typedef struct vv_world {
    vv_volume_desc volumes[VV_MAX_VOLUMES];
    int volume_count;
    vv_light lights[VV_MAX_LIGHTS];
    int light_count;      /* 0: a headlight */
    double background[3];
    double ambient;       /* WorldShade ambient: scales every volume's ka (0 reads as 1) */
    vv_cut cuts[VV_MAX_CUTS]; /* applied to every volume, world coordinates */
    int cut_count;
    vv_surface surfaces[VV_MAX_SURFACES];
    int surface_count;
    vv_csg csg;
    vv_world_mesh meshes[VV_MAX_MESHES];
    int mesh_count;
} vv_world;

/* F' of surface s at world point p (inside where >= 0), in float as the shader computes it. */
float vv_surface_eval(const vv_world *w, int s, const float p[3]);

/* A world file (docs/WORLD.md) with the stores and transfer functions it opened. */
typedef struct vv_world_file {
    vv_world world;
    vv_view view;          /* when have_view */
    int have_view, have_orbit;
    double orbit[3];
    vv_store *stores[VV_MAX_VOLUMES];
    vv_tf *tfs[VV_MAX_VOLUMES];
    char store_path[VV_MAX_VOLUMES][4096];
    char store_real[VV_MAX_VOLUMES][4096]; /* the store's real path: one handle per store */
    char name[VV_MAX_VOLUMES][64];
    char tf_src[VV_MAX_VOLUMES][4096]; /* preset name or resolved .json path */
    char *tf_json[VV_MAX_VOLUMES];     /* an inline TF object */
    double window[VV_MAX_VOLUMES][2];
    int have_window[VV_MAX_VOLUMES];
    double unit_mm[VV_MAX_VOLUMES];    /* a volume's unit override (0: the store's) */
    char *labels_spec[VV_MAX_VOLUMES]; /* a volume's label overrides (vv_label_lut_apply) */
    /* The label table of each volume whose store has labels (shared by the volumes of one
     * store with the same overrides; luts[] owns them). world.volumes[i].lut stays NULL:
     * a caller that draws label modes sets it to lut[i]. */
    const vv_label_lut *lut[VV_MAX_VOLUMES];
    vv_label_lut *luts[VV_MAX_VOLUMES];
    double world_mm;                   /* the world's unit */
    /* Placement: a volume with "transform" is placed by it; one without, whose store has an
     * index-to-world transform (from its input file), by that transform, turned into the
     * world's patient space (the "space" field, else the first such store's); any other at
     * its own coordinates. */
    int own_transform[VV_MAX_VOLUMES];
    int placed[VV_MAX_VOLUMES];        /* placed by its store's transform */
    char space[4];                     /* "RAS", "LPS" or "" */
    char mesh_path[VV_MAX_MESHES][4096];
    vv_mesh_geom geoms[VV_MAX_MESHES]; /* the meshes' files (world.meshes[i].geom) */
    /* "render" and "trace" (-1: not given): the ray tracer on, its bounces, shadows and
     * shadow grid resolution; they set vv_render_settings' defaults for the world. */
    int trace, bounces, shadows, shadow_res;
} vv_world_file;

/* Parses a world document (stores are not opened); errors name the file and the JSON path
 * of the bad field. */
int vv_world_parse(vv_world_file *wf, const char *json, size_t len, const char *file,
                   vv_error *err);
/* Reads and parses a world file, opens its stores read-only and loads its transfer functions
 * (paths relative to the file's folder). */
int vv_world_open(vv_world_file *wf, const char *file, vv_error *err);
/* The same, taking the stores of shared (open elsewhere in the process, borrowed: they must
 * outlive wf) where the file names them: a store has one handle per process. */
int vv_world_open_shared(vv_world_file *wf, const char *file, vv_store *const *shared,
                         int nshared, vv_error *err);
void vv_world_file_free(vv_world_file *wf);
/* A JSON list of cuts in world-file syntax (docs/WORLD.md): at most VV_MAX_CUTS; errors
 * name name and the item. */
int vv_cuts_parse(const char *json, size_t len, const char *name, vv_cut *cuts, int *n,
                  vv_error *err);
/* ---- key-frame animation (docs/ANIMATION.md) ---- */

/* A volume's animated transform: scale, then rotation q (w, x, y, z), about the volume's
 * centre, then translation t; applied after the scene's own placement. */
typedef struct vv_anim_xform {
    int set;
    double t[3], q[4], s[3];
} vv_anim_xform;

typedef struct vv_anim_key {
    double eye[3], center[3], up[3], fov;
    double orbit[3];
    int have_orbit;          /* until vv_anim_resolve */
    int steps;               /* frames to the next key (0 on the last) */
    int easing;              /* 0 linear, 1 smooth (3u^2 - 2u^3) */
    int have_tf, tf_n, tf_normalized;
    double tf[256][5];       /* TF points: value, r, g, b, alpha */
    char *tf_json;           /* a TF given as a preset or window instead (its JSON text) */
    char *labels;            /* label overrides, or NULL */
    int have_cuts, cut_count;
    vv_cut cuts[VV_MAX_CUTS];
    int have_lights, light_count;
    vv_light lights[VV_MAX_LIGHTS];
    int nxf;                 /* volume transforms given (one per volume, in order) */
    vv_anim_xform xf[VV_MAX_VOLUMES];
} vv_anim_key;

typedef struct vv_anim {
    char file[4096];
    char scene[4096];        /* the store or world file, relative paths resolved */
    int fps, width, height;
    vv_anim_key *keys;
    int nkeys;
    int frames;              /* 1 + the steps of every key */
    int *log_index;          /* while parsing a log: the entry of each key (error paths) */
    int from_log;            /* made from an interaction log: set holds its first state's */
    struct {
        int mode, labels, label2, shading, trace; /* -1: not given */
        double iso;                               /* NAN: not given (original units) */
    } set;
} vv_anim;

/* What a frame shows beside its view: the fields of the last key that gave them,
 * interpolated towards the next key when it gives them too (same count and kinds). */
typedef struct vv_anim_state_t {
    int have_tf, tf_n, tf_normalized;
    double tf[256][5];
    const char *tf_json;     /* the key's preset or window TF (then no points) */
    const char *labels;
    int have_cuts, cut_count;
    vv_cut cuts[VV_MAX_CUTS];
    int have_lights, light_count;
    vv_light lights[VV_MAX_LIGHTS];
    int nxf;
    vv_anim_xform xf[VV_MAX_VOLUMES];
} vv_anim_state_t;

/* Parses an animation file; errors name the file and the JSON path of the bad field. */
int vv_anim_parse(vv_anim *a, const char *json, size_t len, const char *file, vv_error *err);
void vv_anim_free(vv_anim *a);
/* Turns orbit views into eye, centre and up about the scene box. */
void vv_anim_resolve(vv_anim *a, const double lo[3], const double hi[3]);
/* The key frame a frame follows and how far towards the next (eased, 0 at the key). */
int vv_anim_key_at(const vv_anim *a, int frame, double *u);
/* The view of a frame (key frames exactly at their frames). */
void vv_anim_view(const vv_anim *a, int frame, vv_view *v);
/* The rest of a frame's state; returns its key. */
int vv_anim_state(const vv_anim *a, int frame, vv_anim_state_t *st);
/* The row-major 4x4 of an animated transform about the origin (the caller moves it to the
 * volume's centre). */
void vv_anim_xform_matrix(const vv_anim_xform *x, double m[16]);
/* Spherical interpolation of unit quaternions (w, x, y, z), the shorter way. */
void vv_quat_slerp(const double a[4], const double b[4], double u, double out[4]);

/* Length of a unit in mm (nm, micron, um, mm, cm, m, km, inch, in, foot, ft); VV_EINVAL for
 * others. */
int vv_unit_mm(const char *name, double *mm);
/* The world box of all volumes. */
void vv_world_box(const vv_world *w, double lo[3], double hi[3]);

/* Quality and sampling settings shared by the GPU renderer and the CPU reference. */
typedef struct vv_render_settings {
    vv_render_mode mode;
    double step_vox;     /* sample distance in voxels of the node's level (default 0.5) */
    double ert;          /* early ray termination opacity (default 0.99) */
    double iso;          /* isovalue in stored units (iso mode) */
    int jitter;          /* jittered ray starts */
    double pixel_error;  /* largest projected voxel size in pixels (default 1); 0 = level 0 */
    double boundary[3];  /* boundary enhancement kc, ks, ke */
    double view_dep;     /* view-dependent transparency exponent */
    int labels;          /* vv_label_mode, for every volume with a lut and the label channels
                          * it draws (label2 for compare); the others draw their scan */
    int label_channel;   /* VV_CH_LABEL (default) or VV_CH_LABEL2: the one drawn */
    double tint;         /* weight of the label colour in tint mode (default 0.6) */
    int parc;            /* PARC level (2^parc cells per axis of the octree's root cube) whose
                          * non-empty cells bound every ray; -1 (default) = off. Scan modes
                          * and camera rays only (light-field projector rays ignore it). */
    int brute;           /* brute force: every step from entry to exit is sampled, empty
                          * space included (the baseline PARC is measured against) */
    /* The ray tracer (docs/ALGORITHMS.md, "Ray tracing"): every light of the world, shadows
     * through a per-light transmittance grid, mirrors on reflective surfaces and meshes.
     * DVR or iso, labels off, tint or outline. */
    int trace;
    int bounces;         /* reflections followed per ray (default 2, at most
                          * VV_TRACE_MAX_BOUNCES) */
    int shadows;         /* shadows on (default 1) */
    int shadow_res;      /* shadow grid cells along the world box's longest edge (default
                          * 64) */
    /* Sort-last rendering (docs/SCALE.md): only what lies in the world box [clip_lo,
     * clip_hi] is drawn, each ray's segment clipped to it on the sampling grid of the whole
     * ray, and only the bricks that reach into it are loaded. */
    int clip;
    double clip_lo[3], clip_hi[3];
} vv_render_settings;

/* Fills settings with the defaults. */
void vv_render_settings_default(vv_render_settings *s);
/* Fills a world of one volume with default shading and a headlight. */
void vv_world_single(vv_world *w, vv_store *store, const vv_tf *tf);
/* The world point of volume i's level-0 voxel position p (voxel i's centre at i + 0.5). */
void vv_world_voxel_point(const vv_world *w, int i, const double p[3], double out[3]);
/* World box of volume i (the bounding box of its transformed corners). */
void vv_world_volume_box(const vv_world *w, int i, double box_min[3], double box_max[3]);

/* An RGBA float image, premultiplied, row 0 at the top. */
typedef struct vv_image {
    int width, height;
    float *rgba;
} vv_image;

void vv_image_free(vv_image *img);
/* Comparison views of two images of one camera (same size): side by side (out is twice as
 * wide), split at a vertical line (param: its position, 0..1, left of it a), checkerboard
 * (param: cell edge in pixels), or blend (param: weight of b, 0..1). */
typedef enum vv_compose_mode {
    VV_COMPOSE_SIDE = 0,
    VV_COMPOSE_SPLIT,
    VV_COMPOSE_CHECKER,
    VV_COMPOSE_BLEND
} vv_compose_mode;
int vv_image_compose(vv_image *out, const vv_image *a, const vv_image *b, int mode,
                     double param, vv_error *err);
/* Writes an 8-bit RGB PNG, composited over the background colour. Atomic (temp + rename). */
int vv_image_write_png(const vv_image *img, const double background[3], const char *path,
                       vv_error *err);
/* The image composited over the background as 8-bit RGB (width * height * 3 bytes). */
void vv_image_to_rgb8(const vv_image *img, const double background[3], uint8_t *rgb);
/* 8-bit RGB PNG files: written atomically (temp + rename); read back whatever PNG (converted
 * to RGB, *rgb malloc'd). */
int vv_png_write_rgb8(const char *path, int width, int height, const uint8_t *rgb,
                      vv_error *err);
int vv_png_read_rgb8(const char *path, int *width, int *height, uint8_t **rgb, vv_error *err);
/* Peak signal-to-noise ratio of two images' composited 8-bit RGB, in dB (inf if equal). */
double vv_image_psnr(const vv_image *a, const vv_image *b, const double background[3]);

/* ---- slices ----------------------------------------------------------------------------- */

typedef enum vv_overlay {
    VV_OVERLAY_NONE = 0,
    VV_OVERLAY_FILL,    /* label colours blended over the scan */
    VV_OVERLAY_OUTLINE, /* one-pixel outlines on the label side of every boundary */
    VV_OVERLAY_BOTH
} vv_overlay;

typedef struct vv_slice_desc {
    int level;          /* pyramid level sampled */
    int axis;           /* 0, 1, 2 for x, y, z; -1 for the plane below */
    uint64_t index;     /* level-0 voxel index along the axis */
    double point[3];    /* oblique plane: a point and the normal, physical units */
    double normal[3];
    const vv_tf *tf;    /* colours of the scan (its opacity is not used) */
    int label_channel;  /* VV_CH_LABEL, VV_CH_LABEL2 or -1 */
    const vv_label_lut *lut;
    int overlay;        /* vv_overlay */
    double opacity;     /* of the fill */
    double pixel;       /* pixel size in physical units; 0 = the finest in-plane voxel size */
} vv_slice_desc;

typedef struct vv_slice_stats {
    uint64_t bricks_read;
    double pixel;        /* pixel size used */
    double origin[3];    /* top-left corner of the image (physical) */
    double right[3], down[3]; /* unit steps along a row and down a column */
} vv_slice_stats;

/* Renders a slice: scan trilinear, labels nearest. Pixels outside the volume are
 * transparent. Axis slices run x | y (z), x | z (y) and y | z (x) to the right | up; an
 * oblique plane has the projection of +z (of +y when it faces z) up. labels_out (may be
 * NULL) receives the label id of every pixel (malloc'd). Reads only the bricks the plane
 * crosses. Messages do not name the store (the caller does). */
int vv_slice_render(vv_store *s, const vv_slice_desc *d, vv_image *out, uint32_t **labels_out,
                    vv_slice_stats *st, vv_error *err);

/* ---- light-field displays (docs/LIGHTFIELD.md) ------------------------------------------- */

/* A horizontal-parallax-only projection display (docs/LIGHTFIELD.md): projectors on an
 * emitter line behind a screen that keeps beams' horizontal direction and scatters them
 * vertically. Lengths in mm. */
typedef struct vv_display {
    char name[128];
    int projectors;
    int width, height;          /* pixels of one projector image */
    double pixel_mm;            /* screen pixel */
    double screen_w, screen_h;  /* width * pixel_mm, height * pixel_mm */
    double emitter_dist;        /* emitter line behind the screen */
    double viewer_dist, viewer_height; /* the virtual viewer's eye */
    double accuracy_deg;        /* angle between neighbouring projectors' beams */
    double *emitter_x;          /* per projector: position along the emitter line */
    int frame_w, frame_h, header_rows; /* packed stream frames: projector images in a grid
                                        * under a header of header_rows rows */
} vv_display;

/* Reads a display description; errors name the file and the JSON path of the bad field. */
int vv_display_parse(vv_display *d, const char *json, size_t len, const char *name,
                     vv_error *err);
int vv_display_load(vv_display *d, const char *path, vv_error *err);
void vv_display_free(vv_display *d);
/* The display placed in the world: its screen centre at frame's center, facing frame's eye,
 * frame's up, world_per_mm world units per mm. Projector i's rays (vv_hpo). */
void vv_display_projector_view(const vv_display *d, int i, const vv_view *frame,
                               double world_per_mm, vv_view *out);
/* What an observer at x_mm on the viewer line sees through the screen: an off-axis
 * perspective view whose pixels are the screen's (the projector resolution). */
void vv_display_observer_view(const vv_display *d, double x_mm, const vv_view *frame,
                              double world_per_mm, vv_view *out);
/* The projector (fractional index along the emitter line) whose beam through screen column
 * s_x reaches the viewer line at x_mm; outside 0..projectors-1 when none does. */
double vv_display_projector_at(const vv_display *d, double s_x, double x_mm);
/* Packed frames: tiles per frame and frames for all projectors. */
int vv_display_tiles(const vv_display *d);
int vv_display_frame_count(const vv_display *d);
/* Packs frame f (projectors f * tiles ...) from 8-bit RGB projector images into frame_rgb
 * (frame_w * frame_h * 3), header included. */
void vv_display_pack(const vv_display *d, int f, const uint8_t *const *projector_rgb,
                     uint8_t *frame_rgb);
/* Reads a packed frame's header: ids[k] = the projector in tile k, -1 for an unused tile.
 * VV_ECORRUPT when a header cell does not decode. */
int vv_display_header(const vv_display *d, const uint8_t *frame_rgb, int *ids, vv_error *err);
/* The tile k of a packed frame as a projector image (width * height * 3). */
void vv_display_tile(const vv_display *d, const uint8_t *frame_rgb, int k, uint8_t *rgb);
/* View i of n across a view cone of cone_deg degrees (quilts for multi-view displays): the
 * camera moves along frame's right axis at its distance from the centre, keeping frame's
 * image window on the plane through the centre (an asymmetric frustum). */
void vv_quilt_view(const vv_view *frame, int i, int n, double cone_deg, vv_view *out);

/* ---- CPU reference renderer -------------------------------------------------------------- */

/* Brute-force ray casting of a world (every visible volume and surface) at full
 * resolution, in memory (the whole level 0 of every volume is read), with the same segments,
 * sampling and compositing rules as the GPU renderer; label modes apply to the volumes with
 * a label table and the channels the mode draws. For tests. */
int vv_render_reference(vv_image *out, const vv_world *w, const vv_view *v,
                        const vv_render_settings *s, vv_error *err);

/* ---- GPU renderer ------------------------------------------------------------------------ */

/* The out-of-core GPU renderer of a world (docs/ALGORITHMS.md, "The working set and its
 * feedback").
 *
 * Threads: a renderer is used by one thread at a time. Each call that draws makes the
 * renderer's EGL context current on the calling thread, so a renderer may move between
 * threads between calls, and several renderers may share a thread; two calls on one
 * renderer must never overlap. The loader threads it starts are its own: they read and
 * decode bricks and never touch GL or the caller's data.
 *
 * Ownership: the stores, transfer functions and label tables of the world are borrowed and
 * must outlive the renderer (or the next vv_renderer_set_world). An image a frame returns is
 * the caller's, freed with vv_image_free; on an error nothing is allocated into it.
 *
 * Errors: every call that can fail returns VV_OK or a VV_E... code with the message in err.
 * A brick that cannot be read is not an error: it is drawn from its nearest good ancestor and
 * reported once by vv_renderer_failures. A GL failure (an upload the driver refuses, a lost
 * context after a GPU reset: GL error 0x0507) fails the frame with VV_EGPU; a brick whose
 * upload failed is not taken as resident. A lost context is not recovered in place: destroy
 * the renderer and create another. The renderer never prints. */
typedef struct vv_renderer vv_renderer;

typedef struct vv_renderer_desc {
    uint64_t cpu_cache_bytes; /* 0 = 1 GiB */
    uint64_t gpu_cache_bytes; /* 0 = 512 MiB; the atlas takes no more than the bricks the
                               * volumes can ever draw, and for a world of one volume grows
                               * with the working set up to that */
    int loader_threads;       /* 0 = the number of CPUs (at least 2) */
    int max_uploads;          /* bricks uploaded per frame, 0 = 64 */
    int gpu_index;            /* EGL device; -1 = the default (surfaceless) display */
    int top_levels;           /* coarsest levels loaded before the first frame, 0 = 3 */
    int no_gradients;         /* 1: the stores' gradient channels are never read (shading
                               * takes central differences): for callers whose frames do not
                               * shade with them (label surfaces, MIP, unshaded) */
} vv_renderer_desc;

/* What a pixel shows (vv_renderer_pick). */
enum { VV_PICK_NONE = 0, VV_PICK_VOLUME, VV_PICK_SURFACE, VV_PICK_MESH };
typedef struct vv_pick {
    int kind;          /* VV_PICK_* */
    int index;         /* the volume, surface or mesh of the world (-1: none) */
    double world[3];   /* the point picked, world coordinates */
    double distance;   /* along the pixel's ray */
    int64_t voxel[3];  /* a volume's level-0 voxel there */
    double value;      /* its stored value */
} vv_pick;

/* Counters of the last frame. */
typedef struct vv_frame_stats {
    int frame;
    double pixel_error;  /* the pixel error used: larger than asked when the atlas is small */
    int leaves;          /* leaves of the working set */
    int empty_leaves;    /* culled by the TF, frustum or outside the grid */
    int desired;         /* leaves wanting a brick */
    int resident;        /* of those, drawn with their own brick */
    int holes;           /* of those, with no resident brick of their own or an ancestor's */
    int finest_level;    /* finest level drawn */
    int coarsest_level;
    int uploads;         /* bricks uploaded this frame */
    int requests;        /* bricks asked of the loader this frame */
    int atlas_full;      /* a brick could not go in: every slot is drawn this frame */
    int pending;         /* requests the loader has not served */
    uint64_t loads;      /* bricks read from the store so far */
    uint64_t cpu_bytes;  /* CPU cache in use */
    int gpu_slots_used, gpu_slots;
    int converged;       /* every desired leaf drawn with its own brick (or, for bricks that
                          * failed to load, with its nearest good ancestor) */
    int failed;          /* desired bricks that could not be read: drawn from an ancestor */
    uint64_t samples;    /* volume samples the rays took */
    int stale_slots;     /* leaves whose atlas slot was uploaded into after the selection gave
                          * it to them (then given again before the draw): 0 in every frame
                          * of a correct renderer */
    int parc_level;      /* PARC level used (-1: off) and the boxes it drew */
    int parc_boxes;
    double ms_select, ms_upload, ms_encode, ms_gpu, ms_total;
    double ms_cells, ms_poly; /* PARC: cell classification (CPU) and face rasterisation */
    double ms_shadows;   /* ray tracer: filling the shadow grids (in ms_gpu's frame too) */
} vv_frame_stats;

/* Creates the EGL context, the loader threads and the GPU resources for a world (its visible
 * volumes; the world is copied, what it points to is borrowed). Errors: VV_EINVAL (no
 * visible volume), VV_EMISMATCH (volumes of different brick sizes), VV_EBUDGET (caches too
 * small), VV_EUNSUPPORTED (no EGL / OpenGL 4.5), VV_ENOMEM. */
int vv_renderer_create(vv_renderer **out, const vv_world *w, const vv_renderer_desc *d,
                       vv_error *err);
/* Stops the loader threads and frees everything; NULL is a no-op. */
void vv_renderer_destroy(vv_renderer *r);
/* GL_RENDERER of the context (owned by the renderer). */
const char *vv_renderer_gl_name(const vv_renderer *r);
/* Renders one frame with whatever is resident (uploading at most max_uploads bricks and
 * asking the loader for the rest, those the last frame's rays reached): the interactive
 * path, whose time does not wait for loads. out may be NULL (no read-back); st receives the
 * frame's counters. */
int vv_renderer_frame(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                      vv_image *out, vv_frame_stats *st, vv_error *err);
/* Renders until the working set has converged or max_wait_s passed (< 0: no limit); out
 * receives the last frame. The first sharp image fast: for a renderer's first image a pass
 * with a four times longer step finds the bricks the rays reach and, when they fit the
 * caches, all of them are loaded (on the loader threads) and uploaded before the first full
 * frame; after every frame, so are the bricks its rays reached but missed. A repeated call
 * for the same view goes on where the last stopped. */
int vv_renderer_converge(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                         double max_wait_s, vv_image *out, vv_frame_stats *st, vv_error *err);
/* Takes a world of the same volumes as the one the renderer was created with (the same
 * stores and visibility, label tables where there were): their transfer functions, label
 * tables, shading, placements and cuts, and the world's lights, background and cuts. The
 * working sets and caches stay. VV_EINVAL otherwise. */
int vv_renderer_set_world(vv_renderer *r, const vv_world *w, vv_error *err);
/* What pixel (px, py) of view v shows in the renderer's world: along its camera ray, the
 * nearest of the first point where a volume's composited TF opacity reaches alpha (0: one
 * half; level-0 voxels read from the store), the first crossing of a surface and the first
 * mesh hit. kind VV_PICK_NONE when the ray meets none. */
int vv_renderer_pick(vv_renderer *r, const vv_view *v, int px, int py, double alpha,
                     vv_pick *out, vv_error *err);
/* Bricks that could not be read or decoded since the last call, one message each (naming
 * the store and the brick), at most max into msgs; returns how many. Each bad brick is
 * reported once and drawn from its nearest good ancestor (vv_frame_stats.failed counts
 * them); the library never prints them itself. */
int vv_renderer_failures(vv_renderer *r, vv_error *msgs, int max);
/* Bricks read from the store by the loader so far (all levels), and whether a given brick
 * was ever loaded. */
uint64_t vv_renderer_loads(const vv_renderer *r);
int vv_renderer_was_loaded(const vv_renderer *r, int level, uint32_t x, uint32_t y, uint32_t z);

#endif /* VV_RENDER_H */
