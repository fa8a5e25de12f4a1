/*
 * vv_analysis.h - quantitative measurements over a store, out-of-core: per-label statistics
 * of a segmentation against the scan, agreement of two segmentations, and histograms of the
 * scan inside a label. Streams level-0 bricks with bounded memory; knows nothing of images.
 */
#ifndef VV_ANALYSIS_H
#define VV_ANALYSIS_H

#include <stddef.h>
#include <stdint.h>

#include "vv_common.h"
#include "vv_store.h"

/* What to measure. */
typedef struct vv_stats_desc {
    int channel;   /* label channel measured (VV_CH_LABEL or VV_CH_LABEL2) */
    int compare;   /* second label channel for Dice/Jaccard, or -1 */
    int intensity; /* also the scan's intensity inside each label (needs a scalar channel) */
    int64_t hist_label; /* > 0: histogram of stored scalar values inside this label id */
    int threads;   /* 0 = number of CPUs */
    int progress;  /* progress bar on stderr */
} vv_stats_desc;

/* Statistics of one label id (0, the background, is never reported). Voxel coordinates are
 * level-0 indices; world positions come from the store's index-to-world transform (voxel
 * centres at integer indices; a store placed by voxel sizes has voxel i at i * spacing). */
typedef struct vv_label_stats {
    uint32_t id;
    uint64_t count;       /* voxels in the measured channel */
    double volume;        /* count times the voxel volume (unit^3) */
    uint32_t bbox_lo[3];  /* inclusive voxel bounding box (count > 0) */
    uint32_t bbox_hi[3];
    double centroid[3];   /* world position */
    double centroid_voxel[3]; /* level-0 voxel index */
    double world_lo[3];   /* world box of the voxel box (voxels' full extent, so half a */
    double world_hi[3];   /* voxel beyond the centres; for an oblique scan, its corners' box) */
    double mean, std;     /* scan intensity in original units (population std) */
    double min, max;
    /* With a comparison channel: */
    uint64_t count_b;     /* voxels with this id in the other channel */
    uint64_t both;        /* voxels with this id in both */
    double dice, jaccard; /* 2|A^B| / (|A|+|B|), |A^B| / |AuB| */
} vv_label_stats;

typedef struct vv_stats_result {
    vv_label_stats *labels; /* ids present in either channel, ascending */
    size_t count;
    int compared, intensity;
    /* Over all non-background voxels: A = channel != 0, B = compare != 0, agreement where
     * both hold the same id. */
    uint64_t total_a, total_b, agree;
    double dice, jaccard;
    uint64_t *hist;  /* hist_label >= 0: hist_bins counts by stored scalar value */
    size_t hist_bins;
    /* Work done: */
    uint64_t bricks;          /* bricks visited */
    uint64_t bricks_uniform;  /* label bricks used from their header alone */
    uint64_t bricks_decoded;  /* records decoded (all channels) */
    double seconds;
} vv_stats_result;

void vv_stats_desc_default(vv_stats_desc *d);
/* Measures a complete store. Errors: VV_EINVAL (a channel the store lacks), VV_EINCOMPLETE,
 * VV_ECORRUPT / VV_ECODEC naming the brick that failed. */
int vv_stats_compute(vv_store *s, const vv_stats_desc *d, vv_stats_result *out, vv_error *err);
void vv_stats_result_free(vv_stats_result *r);

/* Surfaces by marching cubes (docs/ALGORITHMS.md, "Surfaces by marching cubes"): label
 * surfaces (each label its own closed surface; where two labels meet, both have one) or the
 * iso-surface of the scan, over one level, a brick row in memory at a time. */
typedef struct vv_mesh_desc {
    int channel;         /* a label channel, or VV_CH_SCALAR for an iso-surface */
    const uint32_t *ids; /* label ids meshed, ascending; NULL: every id but 0 */
    size_t nids;
    int merge;           /* the ids as one region, reported under the first */
    double threshold;    /* scalar: inside where the original value >= threshold */
    int level;
    int voxel_coords;    /* vertices in level-0 voxel indices instead of world positions */
    int progress;        /* progress bar on stderr */
} vv_mesh_desc;

/* Where the mesh goes, a slab at a time: first the slab's new vertices (numbered from 0 in
 * the order given, over the whole mesh), then its triangles, a region at a time (three
 * vertex numbers each, counter-clockwise seen from outside). */
typedef struct vv_mesh_sink {
    void *ctx;
    int (*vertices)(void *ctx, const float *xyz, size_t n, vv_error *err);
    int (*triangles)(void *ctx, uint32_t id, const uint32_t *idx, size_t n, vv_error *err);
} vv_mesh_sink;

typedef struct vv_mesh_region {
    uint32_t id;        /* label id (scalar: 1) */
    uint64_t triangles;
    double area;        /* in the output's units squared */
    double volume;      /* enclosed by the (closed) surface, units cubed */
} vv_mesh_region;

typedef struct vv_mesh_result {
    vv_mesh_region *regions; /* ascending ids */
    size_t count;
    uint64_t vertices, triangles; /* vertices: those given to the sink (0 without one) */
    double seconds;
} vv_mesh_result;

void vv_mesh_desc_default(vv_mesh_desc *d);
/* sink may be NULL: areas and volumes only. Errors: VV_EINVAL (channel, level, iso-value),
 * VV_EINCOMPLETE, VV_ENOMEM, what the store or the sink reports. */
int vv_mesh_extract(vv_store *s, const vv_mesh_desc *d, const vv_mesh_sink *sink,
                    vv_mesh_result *out, vv_error *err);
void vv_mesh_result_free(vv_mesh_result *r);
/* The case table: edges (three per triangle, edge e along axis e / 4) of case cs (bit n set:
 * corner (n & 1, n >> 1 & 1, n >> 2 & 1) inside); returns the triangle count. */
int vv_mesh_case_triangles(int cs, uint8_t *edges);

/* Volumes and histograms of regions: the level-0 voxels inside a shape (the whole volume,
 * a voxel box, or a ball in world coordinates: a voxel is inside when its centre is) that a
 * label list and/or a window of the scan's values select. */
enum { VV_REGION_ALL = 0, VV_REGION_BOX = 1, VV_REGION_SPHERE = 2 };

typedef struct vv_region_desc {
    int channel;          /* label channel that selects voxels, or -1 */
    const uint32_t *ids;  /* ids selected, ascending; NULL: every id but 0 */
    size_t nids;
    int threshold;        /* also select by the scan: lo <= value <= hi (original units) */
    double lo, hi;
    int shape;            /* VV_REGION_* */
    uint64_t box_lo[3], box_hi[3]; /* VV_REGION_BOX: voxels, hi exclusive */
    double centre[3], radius;      /* VV_REGION_SPHERE: world coordinates and units */
    int bins;             /* > 0: histogram of the scan over the selected voxels */
    int progress;         /* progress bar on stderr */
} vv_region_desc;

typedef struct vv_region_result {
    uint64_t voxels;        /* selected voxels inside the shape */
    uint64_t shape_voxels;  /* voxels inside the shape */
    double voxel_volume;    /* of one voxel, units cubed */
    double volume, shape_volume;
    uint64_t box_lo[3], box_hi[3]; /* the voxel box walked (hi exclusive) */
    uint32_t bbox_lo[3], bbox_hi[3]; /* inclusive box of the selected voxels (voxels > 0) */
    double centroid[3], centroid_voxel[3];
    int has_scalar;          /* the scan's statistics over the selected voxels: */
    double mean, std, min, max;
    uint64_t *hist;          /* bins counts over [hist_lo, hist_hi) in original units */
    int bins;
    double hist_lo, hist_hi;
    double seconds;
} vv_region_result;

void vv_region_desc_default(vv_region_desc *d);
/* Errors: VV_EINVAL (channel, box, radius, window), VV_EINCOMPLETE, what the store reports. */
int vv_region_measure(vv_store *s, const vv_region_desc *d, vv_region_result *out,
                      vv_error *err);
void vv_region_result_free(vv_region_result *r);

#endif /* VV_ANALYSIS_H */
