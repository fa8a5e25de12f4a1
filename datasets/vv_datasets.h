/*
 * vv_datasets.h - deterministic procedural phantoms: a CT-like 16-bit head (soft tissue, a
 * bone shell, brain with grey/white texture, ventricles, a branching vessel tree, noise) and
 * its label volume, streamed to disk slice by slice at any size.
 */
#ifndef VV_DATASETS_H
#define VV_DATASETS_H

#include <stdint.h>

#include "vv_common.h"

/* Label ids of the phantom. */
enum {
    VV_PHANTOM_AIR = 0,
    VV_PHANTOM_SOFT = 1,
    VV_PHANTOM_BONE = 2,
    VV_PHANTOM_BRAIN = 3,
    VV_PHANTOM_VESSEL = 4,
    VV_PHANTOM_VENTRICLE = 5
};

typedef struct vv_phantom_desc {
    uint64_t dims[3];
    uint32_t seed;     /* same seed and dims give the same bytes */
    double noise;      /* standard deviation of the noise in CT units; 0 = 20 */
    const char *prefix; /* writes PREFIX.raw, PREFIX.nhdr, PREFIX-labels.raw/.nhdr/.txt */
    int quiet;         /* no progress bar */
    int kind;          /* VV_PHANTOM_HEAD (default) or VV_PHANTOM_NEURON */
} vv_phantom_desc;

/* Phantom kinds: the CT-like head, or a sparse neuron-like tree (a soma and branching
 * neurites of value 1350 over a background of 30 with the same noise; labels 4 on the
 * neurites and 3 on the soma). */
enum { VV_PHANTOM_HEAD = 0, VV_PHANTOM_NEURON = 1 };

typedef struct vv_phantom_gen vv_phantom_gen;

/* Slice-by-slice generator, for writers and for tests that want the data in memory. */
int vv_phantom_gen_create(vv_phantom_gen **out, const vv_phantom_desc *d, vv_error *err);
/* Computes slice z: dims[0] * dims[1] u16 values and u8 labels. Thread safe. */
void vv_phantom_gen_slice(const vv_phantom_gen *g, uint64_t z, uint16_t *values, uint8_t *labels);
void vv_phantom_gen_destroy(vv_phantom_gen *g);

/* Writes the phantom files (atomically: each file is written under a temporary name and
 * renamed when complete). */
int vv_phantom_write(const vv_phantom_desc *d, vv_error *err);

#endif
