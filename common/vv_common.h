/*
 * vv_common.h - error values, logging, progress, voxel types and small helpers shared by
 * every VolVault module. Knows nothing of stores, images or GL.
 */
#ifndef VV_COMMON_H
#define VV_COMMON_H

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#define VV_VERSION_STRING "0.1.0"

/* Error codes: one table yields the enum, vv_strerror() and vv_errname(). */
#define VV_ERRNO_MAP(X)                                                                        \
    X(OK, 0, "success")                                                                        \
    X(EINVAL, -1, "invalid argument")                                                          \
    X(EIO, -2, "input/output error")                                                           \
    X(ENOMEM, -3, "out of memory")                                                             \
    X(EFORMAT, -4, "bad file format")                                                          \
    X(ECORRUPT, -5, "corrupt data")                                                            \
    X(ENOTFOUND, -6, "not found")                                                              \
    X(EEXIST, -7, "already exists")                                                            \
    X(ERANGE, -8, "value out of range")                                                        \
    X(EDB, -9, "database error")                                                               \
    X(ECODEC, -10, "codec error")                                                              \
    X(EINCOMPLETE, -11, "incomplete store")                                                    \
    X(EUNSUPPORTED, -12, "unsupported")                                                        \
    X(EMISMATCH, -13, "mismatch")                                                              \
    X(EBUDGET, -14, "memory budget too small")                                                 \
    X(EGPU, -15, "GPU error")

enum {
#define VV__ERR_ENUM(name, val, text) VV_##name = (val),
    VV_ERRNO_MAP(VV__ERR_ENUM)
#undef VV__ERR_ENUM
};

/* Caller-owned error record. The first failure sticks; layers may prefix context. */
typedef struct vv_error {
    int code;      /* VV_OK or a negative VV_E... value */
    int sys;       /* errno, Berkeley DB or library code behind it, 0 if none */
    char msg[512]; /* one line, no trailing newline */
} vv_error;

/* Text of an error code ("corrupt data") and its symbolic name ("VV_ECORRUPT"). */
const char *vv_strerror(int code);
const char *vv_errname(int code);

/* Records a failure in err (when err is non-NULL and holds none yet) and returns code. */
int vv_error_set(vv_error *err, int code, int sys, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* Prepends "context: " to the message of a recorded failure; no-op when there is none. */
void vv_error_prefix(vv_error *err, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Resets err to VV_OK. */
void vv_error_clear(vv_error *err);

/* Voxel types as read from files. Stored channels use U8, U16 and U32 only. */
typedef enum vv_type {
    VV_TYPE_UNKNOWN = 0,
    VV_TYPE_U8,
    VV_TYPE_I8,
    VV_TYPE_U16,
    VV_TYPE_I16,
    VV_TYPE_U32,
    VV_TYPE_I32,
    VV_TYPE_F32,
    VV_TYPE_F64,
    VV_TYPE_U64, /* inputs only (label volumes whose ids fit in 32 bits) */
    VV_TYPE_I64
} vv_type;

/* Bytes per voxel of a type (0 for unknown). */
size_t vv_type_size(vv_type t);
/* Lower-case name ("u16"), "unknown" for an unknown type. */
const char *vv_type_name(vv_type t);
/* Parses a name given by vv_type_name(); VV_TYPE_UNKNOWN when it is none. */
vv_type vv_type_parse(const char *name);
/* Non-zero for the signed and floating-point types. */
int vv_type_is_signed(vv_type t);
/* Value of voxel i of a buffer of type t, as a double. */
double vv_type_get(vv_type t, const void *buf, size_t i);

/* CRC32C (Castagnoli) of a buffer, continuing from crc (start with 0). Hardware when the
 * CPU has SSE4.2, else a table. */
uint32_t vv_crc32c(uint32_t crc, const void *buf, size_t len);

/* 3D Morton code: bit i of x goes to bit 3i, of y to 3i+1, of z to 3i+2 (16 bits each). */
uint64_t vv_morton3(uint32_t x, uint32_t y, uint32_t z);
void vv_morton3_decode(uint64_t m, uint32_t *x, uint32_t *y, uint32_t *z);

/* Big-endian stores and loads. */
void vv_be32_put(uint8_t *p, uint32_t v);
uint32_t vv_be32_get(const uint8_t *p);
void vv_be64_put(uint8_t *p, uint64_t v);
uint64_t vv_be64_get(const uint8_t *p);

/* Monotonic seconds. */
double vv_now(void);
/* Peak resident set size of this process in bytes (0 when unknown). */
uint64_t vv_peak_rss_bytes(void);
/* Number of online CPUs (at least 1). */
int vv_cpu_count(void);

/* Parses "512", "64K", "512M", "1G", "1.5G" into bytes; VV_EINVAL on bad text. */
int vv_parse_size(const char *text, uint64_t *out);
/* Parses "a,b,c" into n numbers (n <= 6); VV_EINVAL when the count or a number is wrong. */
int vv_parse_doubles(const char *text, double *out, int n);
/* Reads a whole file of at most max bytes into *buf (malloc'd, NUL-terminated); errors name
 * the file. */
int vv_read_file(const char *path, size_t max, char **buf, size_t *len, vv_error *err);
int vv_parse_u64s(const char *text, uint64_t *out, int n);
/* The last component of a path ("a/b/c.nii" -> "c.nii"); borrowed from path. */
const char *vv_path_base(const char *path);
/* Formats a byte count as "1.50 GiB" into buf. */
const char *vv_format_bytes(char *buf, size_t cap, uint64_t bytes);

/* Index-to-world transform of a scan: world = m * (i, j, k, 1) for voxel indices i, j, k
 * (voxel centres at integer indices), m row-major 3 x 4. The columns of its 3 x 3 part are
 * the directions of the i, j and k axes times the spacing; the last column is the position
 * of voxel (0, 0, 0). */
typedef struct vv_transform {
    double m[12];
    char space[4]; /* "RAS" or "LPS" (the patient space the file names), or "" */
    int known;     /* 0: the file gives the spacing only (m = diag(spacing), origin 0) */
} vv_transform;

/* The transform of a file that gives only voxel sizes. */
void vv_transform_from_spacing(vv_transform *t, const double spacing[3]);
/* xyz = m * (ijk, 1). */
void vv_transform_apply(const vv_transform *t, const double ijk[3], double xyz[3]);
/* ijk = the inverse map at xyz; VV_EINVAL when the map is singular. */
int vv_transform_unapply(const vv_transform *t, const double xyz[3], double ijk[3]);
/* The inverse of a row-major 3x4 affine (cofactors of its 3x3 part, then the offset) and
 * the determinant of that part; inv is left alone when it is 0 or not finite. */
double vv_affine_inverse(const double a[12], double inv[12]);
/* Room for need elements of size bytes in the array p holds (*cap of them): p itself, or
 * a larger copy (at least twice the room) with *cap updated; NULL when out of memory (p and
 * *cap unchanged, p still to be freed). */
void *vv_reserve(void *p, size_t *cap, size_t need, size_t size);
/* A hash of 32-bit ids (for tables keyed by label id; the shaders' hash colour too). */
uint32_t vv_hash32(uint32_t x);
/* The voxel size along each axis (the column lengths). */
void vv_transform_spacing(const vv_transform *t, double spacing[3]);
/* Scales the columns to the given voxel sizes, keeping directions and origin. */
void vv_transform_set_spacing(vv_transform *t, const double spacing[3]);
/* Rewrites t in space ("RAS" or "LPS"; the two differ in the signs of x and y). A transform
 * without a space is left as it is. */
void vv_transform_to_space(vv_transform *t, const char *space);
/* The transform of a level's box: index j of the box (level l, its corner at lo in level-l
 * voxels) is level-0 index (lo + j) 2^l + (2^l - 1) / 2, the centre of the voxels it
 * averages. */
void vv_transform_level(const vv_transform *t, int level, const uint64_t lo[3],
                        vv_transform *out);
/* Non-zero when the 3 x 3 part is not diagonal (axes not aligned with the world's). */
int vv_transform_oblique(const vv_transform *t);
/* VV_EINVAL unless every entry is finite and the 3 x 3 part is not singular. */
int vv_transform_check(const vv_transform *t);

/* Progress of long work: bytes (or items) done of a total. The library never prints: each
 * update goes to the program's drawer, if it installed one (vv_progress_set_drawer; the
 * volvault program draws a bar on stderr when it is a terminal). Not thread safe: update it
 * from one thread. */
typedef struct vv_progress {
    const char *label;
    uint64_t total;
    uint64_t done;
    double t_start; /* vv_now() at begin */
    double t_last;  /* the drawer's own: when it last drew */
    int shown;      /* the drawer's own: it has drawn */
    const char *unit; /* set after begin to count items ("views") instead of bytes */
} vv_progress;

/* end: 0 for an update, 1 when the work is over (erase what was drawn; the caller prints
 * its own summary line). */
typedef void (*vv_progress_drawer)(vv_progress *p, int end);
void vv_progress_set_drawer(vv_progress_drawer draw);

void vv_progress_begin(vv_progress *p, const char *label, uint64_t total_bytes);
void vv_progress_update(vv_progress *p, uint64_t done_bytes);
void vv_progress_end(vv_progress *p);

#endif /* VV_COMMON_H */
