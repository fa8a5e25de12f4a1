/*
 * vv_store.h - the on-disk VolVault store: a transactional Berkeley DB environment in a
 * directory, holding a `meta` database and a B-tree of brick records.
 *
 * Key: 8 bytes big-endian, channel (8 bits) | level (8 bits) | morton(bx, by, bz) (48 bits),
 * so a cursor walks one level of one channel in Z-order.
 * Record: a 32-byte header (see vv_brick_header) then the payload. A uniform brick is header
 * only; an absent brick means every voxel is 0 (background) for that channel.
 * Brick: (B + 2A)^3 voxels, B payload voxels per axis plus a replicated apron of A voxels on
 * every side (clamped to the volume at its border).
 */
#ifndef VV_STORE_H
#define VV_STORE_H

#include <stddef.h>
#include <stdint.h>

#include "vv_common.h"

/* The format this build writes, and the oldest it reads (format 1: no world transform). */
/* The newest format this build reads; it writes 3 only for a store with 32-bit label ids
 * (docs/FORMAT.md, "Versions"), else 2. */
#define VV_STORE_FORMAT_VERSION 3
#define VV_STORE_FORMAT_MIN 1
#define VV_MAX_LEVELS 24
#define VV_BRICK_HEADER_BYTES 32

typedef struct vv_store vv_store;

/* Channels of one grid. */
typedef enum vv_channel {
    VV_CH_SCALAR = 0,
    VV_CH_LABEL = 1,
    VV_CH_GRADIENT = 2,
    VV_CH_LABEL2 = 3,
    VV_CH_COUNT = 4
} vv_channel;

/* "scalar", "label", "gradient", "label2"; vv_channel_parse returns -1 for other text. */
const char *vv_channel_name(int channel);
int vv_channel_parse(const char *name);

/* Payload codecs, as numbered in the record header. LZO1X-1 is the format's own and the
 * default; a store names the one its ingest used (records name their own). */
typedef enum vv_codec {
    VV_CODEC_NONE = 0,
    VV_CODEC_LZO1X1 = 1,
    VV_CODEC_LZ4 = 2,
    VV_CODEC_ZSTD = 3 /* level 1 */
} vv_codec;
/* "none", "lzo", "lz4", "zstd". */
const char *vv_codec_name(vv_codec c);
/* "lzo", "lz4" or "zstd"; VV_EINVAL otherwise. */
int vv_codec_parse(const char *name, vv_codec *c);

/* Record flags. */
enum {
    VV_BRICK_FLAG_UNIFORM = 1, /* header only: every voxel is vmin */
    VV_BRICK_FLAG_SHUFFLE = 2, /* payload holds byte planes (low bytes first), compressed */
    VV_BRICK_FLAG_PREDICT = 4  /* voxels replaced by planar prediction residuals (zigzag
                                * coded) before the shuffle: docs/FORMAT.md */
};

/* What vv_store_brick_get found. */
typedef enum vv_brick_state {
    VV_BRICK_UNKNOWN = 0,
    VV_BRICK_STORED,
    VV_BRICK_UNIFORM,
    VV_BRICK_ABSENT
} vv_brick_state;

typedef struct vv_brick_key {
    uint32_t channel;
    uint32_t level;
    uint32_t x, y, z; /* brick coordinates within the level, < 65536 */
} vv_brick_key;

/* Decoded record header. */
typedef struct vv_brick_header {
    vv_codec codec;
    vv_type type;
    uint32_t flags;
    uint32_t raw_bytes;
    uint32_t payload_bytes;
    uint32_t crc;      /* CRC32C of the raw voxel bytes */
    uint32_t vmin;     /* value range of the whole brick, apron included */
    uint32_t vmax;
    vv_brick_state state; /* filled by vv_store_brick_get */
} vv_brick_header;

typedef struct vv_level_info {
    uint64_t dims[3];   /* voxels at this level: ceil(n / 2^l) */
    uint32_t grid[3];   /* bricks per axis */
    uint64_t stored;    /* bricks with a payload */
    uint64_t uniform;   /* header-only bricks */
    uint64_t absent;    /* bricks not in the database */
    uint64_t raw_bytes; /* raw bytes of stored and uniform bricks */
    uint64_t db_bytes;  /* bytes of their records */
} vv_level_info;

typedef struct vv_channel_info {
    int present;
    vv_type type;        /* stored voxel type: u8, u16 (scalar, labels) or u32 (gradient) */
    vv_type source_type; /* voxel type of the input file */
    vv_type value_type;  /* the type that holds the original values (stored * scale + offset):
                          * the input's, or a wider one when its rescale (NIfTI scl_slope and
                          * scl_inter, DICOM Rescale Slope and Intercept) leaves its range */
    int levels;          /* levels stored for this channel */
    double scale;        /* original value = stored * scale + offset */
    double offset;
    uint32_t vmin, vmax; /* stored value range at level 0 */
    double gradient_max; /* gradient channel: largest Sobel magnitude (kernel units) */
    char source[256];    /* input file name (base name) */
    vv_level_info level[VV_MAX_LEVELS];
} vv_channel_info;

typedef struct vv_label {
    uint32_t id;
    char name[96];
    uint8_t rgb[3];
    int has_rgb;
} vv_label;

typedef struct vv_store_meta {
    int format_version;
    uint64_t dims[3];
    double spacing[3];   /* voxel sizes (the lengths of world's columns) */
    vv_transform world;  /* index-to-world transform (format 2; spacing only before) */
    char unit[16];
    uint32_t brick; /* B */
    uint32_t apron; /* A */
    vv_codec codec; /* the codec of the ingest's records (LZO1X-1 when the meta names none) */
    char filter[32]; /* the filter the scan went through at ingest ("gaussian:1.5",
                      * "median:3"), empty for none */
    int levels;     /* levels of the pyramid; the last holds one brick */
    int complete;   /* 0 while an ingest is under way or was interrupted */
    char state[32]; /* "complete" or "ingesting" */
    vv_channel_info ch[VV_CH_COUNT];
    size_t label_count;
    vv_label *labels; /* owned by the meta record (see vv_store_meta_*) */
} vv_store_meta;

/* Open flags. */
enum {
    VV_STORE_RDONLY = 0,
    VV_STORE_RDWR = 1,
    VV_STORE_CREATE = 2, /* create the directory and databases; refuse an existing store */
    /* With VV_STORE_RDONLY: read every page from the files, through a cache of this process
     * alone, whatever region files the directory holds (stale, copied with the store, from
     * another machine); as a store this process may not write is always read. */
    VV_STORE_DISK = 4,
    /* With VV_STORE_CREATE: 16 KiB pages for the brick database instead of 4 KiB, for records
     * of tens of KiB (a put then walks a quarter of the overflow pages; docs/BENCHMARKS.md,
     * "Page size of the brick database"). */
    VV_STORE_LARGE_PAGES = 8,
    /* The directory's own databases only, not a sharded store's shards (an ingest resuming
     * them each on its own). */
    VV_STORE_ALONE = 16,
    /* With VV_STORE_CREATE or VV_STORE_RDWR: this process alone opens the store while it
     * writes (an ingest's partial store). Its environment lives in this process's memory: no
     * region file is made, recovery runs at every open, and the directory is locked
     * (flock) until the close, so that a second writer is refused with VV_EEXIST instead of
     * joining. Readers that open it meanwhile read the files as they are. */
    VV_STORE_PRIVATE = 32,
};

/* Opens the store at path. VV_STORE_RDONLY joins the environment for reading (several
 * processes may read at once); VV_STORE_RDWR runs recovery first. cache_bytes sizes the
 * Berkeley DB cache (0 = 64 MiB). Thread safe handle: every call may come from any thread.
 * Errors: VV_ENOTFOUND (no store there), VV_EDB, VV_EFORMAT (bad meta). */
int vv_store_open(vv_store **out, const char *path, int flags, uint64_t cache_bytes,
                  vv_error *err);
/* Closes the store; NULL is a no-op. Aborts an open batch transaction. */
void vv_store_close(vv_store *s);
/* Path given at open. */
const char *vv_store_path(const vv_store *s);

/* The meta record read at open (or last put). Borrowed until the next vv_store_meta_put. */
const vv_store_meta *vv_store_meta_get(const vv_store *s);
/* Writes meta (inside the open batch transaction, if any) and keeps a copy. */
int vv_store_meta_put(vv_store *s, const vv_store_meta *m, vv_error *err);
/* Deep copies and frees of meta records (labels are owned). */
int vv_store_meta_copy(vv_store_meta *dst, const vv_store_meta *src);
void vv_store_meta_free(vv_store_meta *m);
/* Fills the per-level dims and grids of m from dims, brick and levels. */
void vv_store_meta_layout(vv_store_meta *m);
/* Number of levels for a grid: the last level fits in one brick on every axis. */
int vv_store_levels_for(const uint64_t dims[3], uint32_t brick);
/* The label entry for id, or NULL. */
const vv_label *vv_store_label_find(const vv_store_meta *m, uint32_t id);

/* Batch transactions: puts between begin and commit are one atomic, durable unit. Only one
 * batch may be open per handle; puts outside a batch commit one by one. A commit writes the
 * batch's pages to the database file and syncs it (a bulk transaction): batches of many
 * megabytes, not of a record. */
int vv_store_txn_begin(vv_store *s, vv_error *err);
int vv_store_txn_commit(vv_store *s, vv_error *err);

/* A checkpoint, once more than min_log_kib KiB of log were written since the last: the pages
 * the log describes are on disk, so that the log files before it are removed (a writer's
 * log stays that long instead of growing with the store). */
int vv_store_checkpoint(vv_store *s, uint32_t min_log_kib, vv_error *err);

/* Writes dirty cache pages until percent of the cache is clean, so that a writer thread
 * finds free buffers without evicting pages itself, and starts the disk writes of the
 * pages written (Linux: sync_file_range). For one background thread per handle during bulk
 * writes, beside the writer. Returns the number of pages written (or a negative error). */
int vv_store_trickle(vv_store *s, int percent, vv_error *err);

/* Whether a process has the store at path open as its VV_STORE_PRIVATE writer now (an
 * ingest running in its partial store). */
int vv_store_busy(const char *path);

/* The transform as JSON: {"matrix": [12 numbers, row-major 3 x 4], "space", "known"}, as
 * info --json, the viewer's store list and OME-Zarr exports print it (a new reference). */
struct json_t;
struct json_t *vv_transform_json(const vv_transform *t);

/* Key packing. */
void vv_brick_key_pack(const vv_brick_key *k, uint8_t out[8]);
void vv_brick_key_unpack(const uint8_t in[8], vv_brick_key *k);

/* Largest record for raw_bytes of voxels. */
size_t vv_brick_encode_bound(size_t raw_bytes);
/* Size of the work memory vv_brick_encode needs for bricks of up to raw_bytes. */
size_t vv_brick_workmem_bytes(size_t raw_bytes);
/* Encodes count voxels of type (u8, u16 or u32) into a record at out (cap >= the bound)
 * with codec (LZO1X-1, LZ4 or zstd; a payload it cannot shrink is stored raw). A uniform
 * brick becomes a header only. hdr (may be NULL) receives the header. Thread safe given
 * distinct workmem. */
int vv_brick_encode(uint8_t *out, size_t cap, size_t *out_len, const void *voxels, size_t count,
                    vv_type type, vv_codec codec, void *workmem, vv_brick_header *hdr,
                    vv_error *err);
/* Parses and checks a record header (magic, header CRC, sizes). */
int vv_brick_header_parse(const uint8_t *rec, size_t len, vv_brick_header *hdr, vv_error *err);
/* Decodes a record into out (cap bytes), verifying sizes and the CRC. Thread safe.
 * Errors: VV_ECORRUPT, VV_ECODEC. */
int vv_brick_decode(const uint8_t *rec, size_t len, void *out, size_t cap, vv_brick_header *hdr,
                    vv_error *err);

/* Voxels of one brick, apron included: (B + 2A)^3. */
size_t vv_store_brick_voxels(const vv_store *s);
/* Writes an encoded record under key (inside the open batch, if any). */
int vv_store_record_put(vv_store *s, const vv_brick_key *key, const uint8_t *rec, size_t len,
                        vv_error *err);
/* Encodes and writes a brick of the channel's stored type; an all-zero brick is not stored
 * (absent) and any record there is deleted. */
int vv_store_brick_put(vv_store *s, const vv_brick_key *key, const void *voxels, vv_error *err);
/* Reads, verifies and decodes a brick into out (cap bytes, at least brick voxels times the
 * channel's type size). An absent brick fills out with zeros and sets hdr->state to
 * VV_BRICK_ABSENT. Thread safe. */
int vv_store_brick_get(vv_store *s, const vv_brick_key *key, void *out, size_t cap,
                       vv_brick_header *hdr, vv_error *err);

/* Calls fn for every record of one channel and level, in key (Z-order) order. The record is
 * borrowed for the duration of the call; fn returns VV_OK to go on, anything else stops the
 * walk and is returned. */
typedef int (*vv_store_record_fn)(void *ctx, const vv_brick_key *key, const uint8_t *rec,
                                  size_t len);
int vv_store_level_iter(vv_store *s, int channel, int level, vv_store_record_fn fn, void *ctx,
                        vv_error *err);
/* The same over the records whose Morton code lies in [morton_lo, morton_hi]; several
 * threads may walk disjoint ranges at once. */
int vv_store_range_iter(vv_store *s, int channel, int level, uint64_t morton_lo,
                        uint64_t morton_hi, vv_store_record_fn fn, void *ctx, vv_error *err);

/* Reads the voxels of [lo, hi) (level coordinates, hi exclusive) of one channel and level
 * into out, x fastest, in the channel's stored type. Reads only the bricks the box crosses;
 * absent bricks read as 0. */
int vv_store_region_read(vv_store *s, int channel, int level, const uint64_t lo[3],
                         const uint64_t hi[3], void *out, vv_error *err);

/* Node index: per channel and level, one entry per brick of the level's grid (x fastest),
 * so that a renderer knows every node's existence and value range without reading bricks. */
typedef struct vv_node_info {
    uint8_t state; /* vv_brick_state: STORED, UNIFORM or ABSENT */
    uint32_t vmin, vmax;
} vv_node_info;

/* Writes the index of one level (n = grid[0] * grid[1] * grid[2] entries). */
int vv_store_nodes_put(vv_store *s, int channel, int level, const vv_node_info *nodes, size_t n,
                       vv_error *err);
/* Reads it into out (n entries); VV_ENOTFOUND when the store has none, VV_ECORRUPT when its
 * size differs from n. */
int vv_store_nodes_get(vv_store *s, int channel, int level, vv_node_info *out, size_t n,
                       vv_error *err);

/* Per-channel histograms of level-0 stored values (65536 bins for u8/u16 channels). */
int vv_store_histogram_put(vv_store *s, int channel, const uint64_t *bins, size_t n,
                           vv_error *err);
/* Reads up to n bins into bins (missing bins are zero); VV_ENOTFOUND when none stored. */
int vv_store_histogram_get(vv_store *s, int channel, uint64_t *bins, size_t n, vv_error *err);

/* Sharded stores (README, "Parallel ingest"): a parallel ingest writes the bricks of the
 * finer levels into one store per rank, by columns of bricks; the store in the directory
 * keeps the meta, the node index, the coarse levels and its own columns, and the shards,
 * the directories shard-1 ... shard-(count - 1) inside it, the others. Opening the store
 * opens its shards (the same flags; the cache is shared out), and every call below reads
 * and walks them as one store. */
typedef struct vv_shard_layout {
    int count;             /* stores, this one included (2..65535) */
    int level;             /* the levels below it are split by column */
    uint32_t span[2];      /* bricks a column spans per axis at level 0 (a power of two) */
    uint32_t columns[2];   /* columns per axis */
    const uint16_t *owner; /* per column (x fastest): the store that holds it, 0 this one */
} vv_shard_layout;
/* Writes the layout record (inside the open batch, if any); the shards must exist when the
 * store is next opened. */
int vv_store_shards_put(vv_store *s, const vv_shard_layout *l, vv_error *err);
/* Stores that hold the bricks: 1 for a plain store. */
int vv_store_shard_count(const vv_store *s);
/* The directory of store k (0: the store's own). */
const char *vv_store_shard_path(const vv_store *s, int k);

/* Writes every dirty page and the log to disk, reporting a failed write (disk full, file
 * size limit) that a close would not. */
int vv_store_flush(vv_store *s, vv_error *err);

/* Named auxiliary records in the meta database (inside the open batch, if any): ingest
 * progress and the like. aux_get mallocs *data; VV_ENOTFOUND when there is none. */
int vv_store_aux_put(vv_store *s, const char *name, const void *data, size_t len, vv_error *err);
int vv_store_aux_get(vv_store *s, const char *name, void **data, size_t *len, vv_error *err);
/* The encoded record of a brick as stored (malloc'd); VV_ENOTFOUND when absent. */
int vv_store_record_get(vv_store *s, const vv_brick_key *key, uint8_t **rec, size_t *len,
                        vv_error *err);

/* Verification: the meta record against the grid, every key's structure, every record
 * header against its channel and the node index, every node the index promises; with deep,
 * every payload decoded and its CRC checked. fn (may be NULL) receives each fault as one
 * line naming the channel, level and brick; the walk goes on past faults. Returns an error
 * only when it cannot run at all (memory). */
typedef struct vv_verify_report {
    uint64_t records;  /* records walked */
    uint64_t uniform;  /* of those, header-only */
    uint64_t decoded;  /* payloads decoded and CRC-checked (deep) */
    uint64_t bytes;    /* bytes of records */
    uint64_t faults;
} vv_verify_report;
typedef void (*vv_verify_fn)(void *ctx, const char *fault);
/* (A sharded store is verified shard by shard: every record must also lie in the shard
 * its column belongs to.) */
int vv_store_verify(vv_store *s, int deep, vv_verify_fn fn, void *ctx, vv_verify_report *rep,
                    vv_error *err);

#endif /* VV_STORE_H */
