/* Private to preprocess/: reader internals, the byte stream, the pyramid level streams. */
#ifndef VV_PREPROCESS_PRIVATE_H
#define VV_PREPROCESS_PRIVATE_H

#include <zlib.h>

#include "vv_preprocess.h"

/* A sequential byte source: a plain file from an offset, or a gzip/zlib stream whose
 * decompressed bytes are skipped up to an offset. */
typedef struct vv__stream {
    char *path;
    int fd;
    uint64_t file_offset; /* where the data (or the compressed stream) starts */
    int compressed;
    uint64_t skip;        /* decompressed bytes to drop before the data */
    z_stream zs;
    int zinit;
    uint8_t *in;
    size_t in_cap;
    uint64_t got; /* data bytes delivered since the start */
} vv__stream;

int vv__stream_open(vv__stream *st, const char *path, uint64_t file_offset, int compressed,
                    uint64_t skip, vv_error *err);
/* Reads exactly n bytes; a short file is VV_EIO "data ends after N bytes". */
int vv__stream_read(vv__stream *st, void *buf, size_t n, vv_error *err);
int vv__stream_rewind(vv__stream *st, vv_error *err);
void vv__stream_close(vv__stream *st);

typedef struct vv__tiff_stack vv__tiff_stack;
typedef struct vv__zarr vv__zarr;
typedef struct vv__dicom vv__dicom;

struct vv_reader {
    vv_volume_info info;
    char *path;
    int swap;            /* data byte order differs from the host's */
    vv__stream st;       /* all formats but TIFF */
    vv__tiff_stack *tiff; /* TIFF slices */
    vv__zarr *zarr;       /* Zarr and OME-Zarr */
    vv__dicom *dicom;     /* DICOM series */
    uint64_t next_z;
};

/* Format openers fill r->info, r->swap and open r->st (or r->tiff). */
int vv__reader_open_raw(vv_reader *r, const vv_reader_desc *d, vv_error *err);
int vv__reader_open_nrrd(vv_reader *r, const char *path, vv_error *err);
int vv__reader_open_nifti(vv_reader *r, const vv_reader_desc *d, vv_error *err);
int vv__reader_open_mhd(vv_reader *r, const char *path, vv_error *err);
int vv__reader_open_tiff(vv_reader *r, const char *path, vv_error *err);
int vv__tiff_read(vv_reader *r, void *buf, uint64_t n, vv_error *err);
int vv__reader_open_zarr(vv_reader *r, const vv_reader_desc *d, vv_error *err);
int vv__zarr_read(vv_reader *r, void *buf, uint64_t n, vv_error *err);
void vv__zarr_rewind(vv_reader *r);
void vv__zarr_close(vv_reader *r);
/* Zarr's name of a voxel type: v2 numpy's without the byte order ("u2"), v3's ("uint16"). */
const char *vv__zarr_type_name(vv_type t, int version);
/* The OME axis unit of a store unit ("micron" -> "micrometer"), or NULL. */
const char *vv__ome_unit(const char *store_unit);
int vv__reader_open_dicom(vv_reader *r, const vv_reader_desc *d, vv_error *err);
int vv__dicom_read(vv_reader *r, void *buf, uint64_t n, vv_error *err);
void vv__dicom_rewind(vv_reader *r);
void vv__dicom_close(vv_reader *r);
void vv__tiff_close(vv_reader *r);

/* Reverses the bytes of each of count values of size bytes. */
void vv__swap_bytes(void *buf, size_t count, size_t size);

/* Checks dims and type from a header: each >= 1, product <= VV_MAX_VOXELS. */
int vv__check_dims(const uint64_t dims[3], vv_type type, const char *path, vv_error *err);
/* Checks that a plain data file holds need bytes from offset (exact: no more either). */
int vv__check_file_size(const char *path, uint64_t offset, uint64_t need, int exact,
                        vv_error *err);
/* Resolves name relative to the folder of header_path (malloc'd). */
char *vv__path_relative(const char *header_path, const char *name);

/* One pyramid level of one channel, fed whole z-slices in order. It keeps a ring of B + 2A
 * slices, emits each brick row (with apron, clamped at the volume border) as soon as its last
 * slice arrives, and feeds the next level 2x2x2-reduced slices. */
typedef struct vv__lstream vv__lstream;

typedef enum { VV__REDUCE_NONE = 0, VV__REDUCE_AVERAGE, VV__REDUCE_MODE } vv__reduce;

/* Receives a finished brick: buf holds (B+2A)^3 voxels and is owned by the callee. */
typedef int (*vv__brick_fn)(void *ctx, int channel, int level, uint32_t bx, uint32_t by,
                            uint32_t bz, void *buf);

/* Gives a buffer of at least (B+2A)^3 voxels for the next brick (NULL: out of memory). */
typedef void *(*vv__alloc_fn)(void *ctx);

/* Receives the reduction of a window's last level (one slice of the level below it, z in
 * that level, the window's part of it: global origin org and extent size). */
typedef int (*vv__slice_fn)(void *ctx, int channel, uint64_t z, const void *slice,
                            const uint64_t org[2], const uint64_t size[2]);

/* A column of the volume: the slices pushed cover only [org, org + size) in x and y, and
 * only the bricks named are emitted, those of the column and its parents at coarser levels.
 * The caller gives the window a margin wide enough for every emitted brick's apron and
 * every reduction under it; org is a multiple of 2^levels and org + size either the
 * volume's edge or such a multiple, so that the window's voxels pair up as the volume's do
 * and its bricks are bit-exact with the whole volume's. */
typedef struct vv__lwindow {
    uint64_t org[2], size[2]; /* level 0 */
    uint32_t bricks[4];       /* level-0 bricks emitted: x0, x1, y0, y1 (end exclusive) */
    int level0;               /* the store's level of the chain's first */
    vv__slice_fn sink;        /* receives the reduction below the last level (or NULL) */
} vv__lwindow;

/* bytes of memory, 2 MiB-aligned and in huge pages from 2 MiB up (malloc below); free(). */
void *vv__huge_alloc(size_t bytes);

/* Creates the chain for levels 0..levels-1 of a channel whose level 0 (the store's level
 * w->level0) has dims, over the window w (NULL: the whole volume from level 0). Brick
 * buffers come from alloc (malloc when NULL) and pass to fn. */
vv__lstream *vv__lstream_create(int channel, const uint64_t dims[3], size_t vsize, uint32_t B,
                                uint32_t A, int levels, vv__reduce reduce,
                                const vv__lwindow *w, vv__brick_fn fn, vv__alloc_fn alloc,
                                void *ctx);
/* Pushes the next level-0 slice (dims[0] * dims[1] voxels; a window's size[0] * size[1]). */
int vv__lstream_push(vv__lstream *ls, const void *slice);
/* Where the next pushed slice is kept: a caller that fills this buffer and pushes it saves
 * the copy (valid until that push). */
void *vv__lstream_next_slot(vv__lstream *ls);
void vv__lstream_destroy(vv__lstream *ls);
/* Bytes the chain holds. */
uint64_t vv__lstream_bytes(const uint64_t dims[3], size_t vsize, uint32_t B, uint32_t A,
                           int levels);
/* v clamped to 0..hi: an index past a border reads the border's voxel. */
static inline int64_t vv__clampi(int64_t v, int64_t hi)
{
    return v < 0 ? 0 : v > hi ? hi : v;
}

/* The ingest's filter over a stream of nz slices of nx * ny voxels (u8 or u16, vs bytes):
 * push each slice, then take every output slice that is ready (vv__filter_next, NULL when
 * none is) before the next push (after the last push, the last r come out); an output's buffer lasts until the next call. threads
 * share each slice's rows. */
typedef struct vv__filter vv__filter;
vv__filter *vv__filter_create(const vv_filter *f, uint64_t nx, uint64_t ny, uint64_t nz,
                              size_t vs, int threads);
int vv__filter_push(vv__filter *q, const void *slice);
const void *vv__filter_next(vv__filter *q);
void vv__filter_destroy(vv__filter *q);
/* Bytes a filter over slices of nx * ny voxels holds. */
uint64_t vv__filter_bytes(const vv_filter *f, uint64_t nx, uint64_t ny, size_t vs);

/* Reduces two slices (b may be NULL at an odd end) of nx * ny voxels into one of
 * ceil(nx/2) * ceil(ny/2): average rounds half up; mode takes the most frequent value, ties to
 * the smallest. Exposed for the tests' naive pyramid. */
void vv__reduce_slices(const void *a, const void *b, void *out, uint64_t nx, uint64_t ny,
                       size_t vsize, vv__reduce reduce);

#endif
