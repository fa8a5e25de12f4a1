/*
 * vv_preprocess.h - volume readers and the streaming ingest into a store.
 *
 * Readers deliver whole z-slices in the file's voxel type, host byte order, front to back.
 * Ingest reads its inputs once (twice with --gradients or a float/signed scan without a
 * window: a first pass finds the value or gradient range), slab by slab, and never holds more
 * than a few brick rows per pyramid level in memory.
 */
#ifndef VV_PREPROCESS_H
#define VV_PREPROCESS_H

#include <stddef.h>
#include <stdint.h>

#include "vv_common.h"
#include "vv_store.h"

typedef struct vv_reader vv_reader;

/* What to open. For a raw file, dims and type are required; the other formats read them from
 * their headers and treat these fields as unset. */
typedef struct vv_reader_desc {
    const char *path;     /* file, or a folder or glob of TIFF slices */
    int raw;              /* non-zero: headerless raw file */
    uint64_t dims[3];     /* raw: voxels per axis */
    vv_type type;         /* raw: voxel type */
    int big_endian;       /* raw: data is big-endian (u16be, i16be) */
    uint64_t header_bytes; /* raw: bytes to skip at the start */
    double spacing[3];    /* raw: voxel size, 0 = 1 */
    const char *unit;     /* raw: spacing unit, NULL = "mm" */
    /* 4D and 5D images (NIfTI): the time point (4th axis) and the channel or component (5th)
     * of the 3D volume to read; an image with more than one along an axis needs it set. */
    int time_set, channel_set;
    uint64_t time, channel;
    const char *series; /* DICOM: the Series Instance UID to read from a folder of several */
} vv_reader_desc;

typedef struct vv_volume_info {
    uint64_t dims[3];
    vv_type type;
    double spacing[3];
    vv_transform world; /* index to world: NIfTI sform (else qform), NRRD space directions
                         * and origin, MetaImage TransformMatrix and Offset; else spacing */
    char unit[16];
    double scale;  /* original value = file value * scale + offset (NIfTI scl_slope) */
    double offset;
    char format[16]; /* "raw", "nrrd", "nifti", "metaimage", "tiff", "zarr", "dicom" */
    uint64_t read_bytes; /* memory the reader itself holds (Zarr: one chunk row), 0 if small */
} vv_volume_info;

/* Largest voxel count a header may declare (2^40, 2 TiB of u16). */
#define VV_MAX_VOXELS (1ULL << 40)

/* Parses a raw type name as the ingest command takes it: u8, u16, i16, u16be, i16be, f32
 * (and u32, i32, f64, u16le...). */
int vv_reader_parse_raw_type(const char *text, vv_type *type, int *big_endian);

/* Opens a volume; the format comes from desc->raw or the file name (.nrrd .nhdr .nii
 * .nii.gz .mhd .mha .tif .tiff, a folder, or a glob). Header sizes are checked before any
 * allocation and against the data file's size. Errors name the file. */
int vv_reader_open(vv_reader **out, const vv_reader_desc *desc, vv_error *err);
const vv_volume_info *vv_reader_info(const vv_reader *r);
/* Reads the next n z-slices into buf (n * dims[0] * dims[1] voxels of info->type).
 * VV_EIO with "data ends after ..." when the file is short. */
int vv_reader_read(vv_reader *r, void *buf, uint64_t n, vv_error *err);
/* Goes back to slice 0. */
int vv_reader_rewind(vv_reader *r, vv_error *err);
void vv_reader_close(vv_reader *r);

/* Volume writers: raw (any other name), NRRD (.nrrd) or NIfTI-1 (.nii, .nii.gz; axes up to
 * 32767), chosen by the name. The file is written as PATH.tmp and renamed into place by
 * vv_writer_close(w, 1, ...); the transform goes into NRRD's space directions and origin
 * (spacings when it is spacing only) and NIfTI's sform and qform (in RAS). */
enum { VV_WRITE_RAW, VV_WRITE_NRRD, VV_WRITE_NIFTI };
typedef struct vv_writer vv_writer;
typedef struct vv_writer_desc {
    const char *path;
    uint64_t dims[3];
    vv_type type;
    vv_transform world;
    char unit[16];
    double scale, offset; /* original value = value * scale + offset (1, 0: the values) */
} vv_writer_desc;
int vv_writer_format(const char *path);
int vv_writer_open(vv_writer **out, const vv_writer_desc *d, vv_error *err);
/* Appends voxels (x fastest, then y, z) of the writer's type, host byte order (little). */
int vv_writer_write(vv_writer *w, const void *buf, uint64_t voxels, vv_error *err);
/* commit: checks every voxel was written and renames into place; else removes PATH.tmp. */
int vv_writer_close(vv_writer *w, int commit, vv_error *err);

/* Stored values of a channel back in its input's type (original = stored * scale + offset,
 * rounded for integer types). */
void vv_values_to_source(const vv_channel_info *ci, const void *in, void *out, size_t n);

/* OME-Zarr export (README, "volvault export"): every level of the scalar channel and the label channels
 * as image-label groups, in the input's types, with the placement as coordinate
 * transformations. version 2 writes OME-Zarr 0.4 (Zarr v2, blosc chunks), 3 writes 0.5
 * (Zarr v3, sharded). Written as OUT.partial and renamed into place; an existing OUT is
 * refused unless force. */
typedef struct vv_zarr_export_desc {
    const char *out;
    int version;    /* 2 or 3 */
    uint32_t chunk; /* chunk edge (0 = 32) */
    int force;
    void (*progress)(void *ctx, uint64_t done, uint64_t total); /* voxels written */
    void *ctx;
} vv_zarr_export_desc;
int vv_zarr_export(vv_store *s, const vv_zarr_export_desc *d, vv_error *err);

/* Label table from a text file ("id name [r g b]" per line; tab or space separated; '#'
 * comments) and, optionally, an ImageJ/MRIcron .lut (768 bytes: 256 reds, greens, blues).
 * When lut_path is NULL, a .lut with the text file's stem is used if present. The returned
 * array is malloc'd. */
int vv_label_table_read(const char *txt_path, const char *lut_path, vv_label **out,
                        size_t *count, vv_error *err);

/* A filter applied to the scan as it streams in: a Gaussian of sigma voxels (its reach
 * ceil(3 sigma), sigma up to 8) or a median of size^3 voxels (3 or 5); the borders clamp. */
typedef enum { VV_FILTER_NONE = 0, VV_FILTER_GAUSSIAN, VV_FILTER_MEDIAN } vv_filter_kind;
typedef struct vv_filter {
    vv_filter_kind kind;
    double sigma;
    int size;
} vv_filter;
/* "gaussian:SIGMA" or "median:3|5"; VV_EINVAL otherwise. */
int vv_filter_parse(const char *text, vv_filter *f, vv_error *err);
/* The text vv_filter_parse reads ("none" for none). */
void vv_filter_name(const vv_filter *f, char *buf, size_t cap);
/* Voxels a filtered voxel reads on each side. */
int vv_filter_reach(const vv_filter *f);

/* A parallel ingest's ranks (README, "Parallel ingest"): every rank runs vv_ingest_run with the
 * same description and its own rank; the ranks split the columns of bricks, each writes its
 * columns' bricks of the finer levels into its own shard, and rank 0 builds the coarser
 * levels from what the others send and writes the meta, the node index and the shard
 * record. The result reads brick for brick as a single process's ingest. The calls are
 * collective: every rank makes the same ones in the same order. */
typedef enum {
    VV_GROUP_SUM_U64,
    VV_GROUP_MAX_U32,
    VV_GROUP_MIN_U32,
    VV_GROUP_MAX_F64,
    VV_GROUP_MIN_F64,
    VV_GROUP_OR_U8,
} vv_group_op;
typedef struct vv_group {
    int rank, size;
    /* Combines buf (count items) across the ranks in place: on every rank, or with to_root
     * on rank 0 only (the others' buf is then unspecified). */
    int (*reduce)(void *ctx, void *buf, size_t count, vv_group_op op, int to_root);
    /* Every rank gives its status; returns the lowest rank whose status is not VV_OK, or
     * -1 when none. */
    int (*agree)(void *ctx, int status);
    void *ctx;
} vv_group;

typedef struct vv_ingest_desc {
    vv_reader_desc scalar;
    vv_reader_desc labels;  /* used when labels.path != NULL */
    vv_reader_desc labels2; /* used when labels2.path != NULL */
    const char *label_names; /* label table text file, or NULL */
    const char *label_lut;   /* .lut colours, or NULL */
    const char *out;         /* store directory */
    int force;               /* replace an existing store (only once the new one is complete) */
    uint32_t brick;          /* 0 = 32 */
    uint32_t apron;          /* default 1 (use apron_set to give 0) */
    int apron_set;
    uint64_t memory_bytes;   /* 0 = 512 MiB */
    uint32_t tile;           /* read in columns of tile x tile bricks (a power of two >= 2);
                              * 0: whole slices when they fit memory_bytes, else the widest
                              * columns that do */
    int threads;             /* compress workers; 0 = number of CPUs */
    int gradients;           /* add the gradient channel */
    vv_filter filter;        /* applied to the scan before anything else (stored in the meta) */
    vv_codec codec;          /* record codec (0 = LZO1X-1, the format's own) */
    int have_window;         /* map [window[0], window[1]] of a signed/float scan to u16 */
    double window[2];
    int quiet;               /* no progress bar */
    int resume;              /* finish the interrupted ingest at OUT.partial (same inputs and
                              * options), or start afresh when there is none */
    int writers;             /* writer threads, each its own shard of the store (0: two for
                              * inputs of 64 MiB and more, else one; one per rank under MPI) */
    const vv_group *group;   /* a parallel ingest's ranks (NULL: one process) */
} vv_ingest_desc;

typedef struct vv_ingest_report {
    double seconds;
    uint64_t input_bytes;    /* bytes of voxels read (one pass) */
    uint64_t store_bytes;    /* size of the store's database files */
    uint64_t bricks_written; /* records put, all channels and levels */
    uint64_t peak_rss;
    uint64_t memory_need;    /* the bound computed for this grid and reading */
    uint32_t tile[2];        /* bricks per axis of the columns read (0: whole slices) */
    uint64_t spilled_bytes;  /* inputs copied to scratch files to be read in columns */
    int levels;
    int resumed;             /* an interrupted ingest was finished */
    uint64_t bricks_skipped; /* bricks it had committed, not written again */
    int already_complete;    /* --resume found OUT complete and nothing interrupted */
    /* Where the pipeline's stages waited (s): the bricker for the workers, the workers for
     * bricks and for the writer, the writer for compressed bricks; its puts and commits. */
    double wait_bricker, wait_workers, wait_workers_writer, writer_idle;
    double seconds_put, seconds_commit;
    /* A parallel ingest: the shards written, the rank whose failure stopped it (-1: none;
     * that rank's error is its own, the others' say which rank failed), this rank's
     * seconds in the collective steps (waiting for the others and exchanging) and the bytes
     * it gave to them. */
    int shards;
    int writers; /* writer threads (shards of this rank's store) */
    int failed_rank;
    double seconds_waiting;
    uint64_t bytes_exchanged;
} vv_ingest_report;

/* Memory an ingest of this grid needs when it reads whole slices: the sliding windows of
 * every level and channel, the brick queues and the database cache. (When that exceeds the
 * budget the ingest reads columns of bricks instead, whose need does not grow with the
 * slice.) */
uint64_t vv_ingest_memory_need(const vv_ingest_desc *d, const vv_volume_info *info);

/* Runs an ingest. The store is built as OUT.partial and renamed to OUT when complete. Every
 * batch transaction also records the progress (the z-slabs of bricks complete per channel
 * and level) and the inputs' identity, so that an ingest killed at any point can be resumed
 * (desc->resume): the inputs are replayed, bricks of committed slabs are counted from the
 * store instead of compressed and written, and the result is the same as an uninterrupted
 * ingest's. On failure the partial store is removed (nothing at OUT changes), unless the
 * disk was full or a resumed ingest failed: then it is kept for another --resume. */
int vv_ingest_run(const vv_ingest_desc *d, vv_ingest_report *rep, vv_error *err);

/* Gradient of one voxel position from a 5x5x5 neighbourhood (Sobel-like: smoothing
 * [1 4 6 4 1] across, derivative [-1 -2 0 2 1] along), in kernel units, clamped at borders.
 * vol is u16 or u8 (vsize 1 or 2). Exposed for tests. */
void vv_gradient_at(const void *vol, size_t vsize, const uint64_t dims[3], int64_t x, int64_t y,
                    int64_t z, int32_t g[3]);
/* Packs a gradient: three direction bytes (n + 1) / 2 * 255 and a magnitude byte scaled by
 * max_mag, as x | y << 8 | z << 16 | m << 24. */
uint32_t vv_gradient_pack(const int32_t g[3], double max_mag);

#endif /* VV_PREPROCESS_H */
