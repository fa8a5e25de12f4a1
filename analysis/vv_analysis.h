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

#endif /* VV_ANALYSIS_H */
