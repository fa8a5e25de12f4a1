/* Brick keys and brick records: header layout, LZO1X-1, LZ4 and zstd payloads, CRC32C
 * checks. */
#include "vv_store.h"

#include <lz4.h>
#include <lzo/lzo1x.h>
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <zstd.h>

/* Record header, big-endian:
 *  0  'V' 'V' 'B' version   4  codec (0 none, 1 LZO1X-1, 2 LZ4, 3 zstd)   5  voxel type
 *  6  flags   7  reserved (0)
 *     flags: 1 uniform (no payload, min == max is the value), 2 byte-plane shuffled payload,
 *            4 planar prediction residuals (before the shuffle)
 *  8  raw bytes            12  payload bytes          16  CRC32C of the raw bytes
 * 20  min                  24  max                    28  CRC32C of bytes 0..27 */
static const uint8_t record_magic[3] = {'V', 'V', 'B'};
#define RECORD_VERSION 1

const char *vv_channel_name(int channel)
{
    switch (channel) {
    case VV_CH_SCALAR:
        return "scalar";
    case VV_CH_LABEL:
        return "label";
    case VV_CH_GRADIENT:
        return "gradient";
    case VV_CH_LABEL2:
        return "label2";
    default:
        return "unknown";
    }
}

int vv_channel_parse(const char *name)
{
    for (int c = 0; c < VV_CH_COUNT; c++)
        if (strcmp(name, vv_channel_name(c)) == 0)
            return c;
    return -1;
}

void vv_brick_key_pack(const vv_brick_key *k, uint8_t out[8])
{
    uint64_t m = vv_morton3(k->x, k->y, k->z) & 0xffffffffffffULL;
    uint64_t v = ((uint64_t)(k->channel & 0xff) << 56) | ((uint64_t)(k->level & 0xff) << 48) | m;
    vv_be64_put(out, v);
}

void vv_brick_key_unpack(const uint8_t in[8], vv_brick_key *k)
{
    uint64_t v = vv_be64_get(in);
    k->channel = (uint32_t)(v >> 56);
    k->level = (uint32_t)((v >> 48) & 0xff);
    vv_morton3_decode(v & 0xffffffffffffULL, &k->x, &k->y, &k->z);
}

static int lzo_ready;

static int lzo_start(vv_error *err)
{
    if (__atomic_load_n(&lzo_ready, __ATOMIC_ACQUIRE))
        return VV_OK;
    if (lzo_init() != LZO_E_OK)
        return vv_error_set(err, VV_ECODEC, 0, "LZO library failed to initialise");
    __atomic_store_n(&lzo_ready, 1, __ATOMIC_RELEASE);
    return VV_OK;
}

const char *vv_codec_name(vv_codec c)
{
    switch (c) {
    case VV_CODEC_NONE:
        return "none";
    case VV_CODEC_LZO1X1:
        return "lzo";
    case VV_CODEC_LZ4:
        return "lz4";
    case VV_CODEC_ZSTD:
        return "zstd";
    default:
        return "unknown";
    }
}

int vv_codec_parse(const char *name, vv_codec *c)
{
    static const vv_codec all[] = {VV_CODEC_LZO1X1, VV_CODEC_LZ4, VV_CODEC_ZSTD};
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        if (strcmp(name, vv_codec_name(all[i])) == 0) {
            *c = all[i];
            return VV_OK;
        }
    return VV_EINVAL;
}

/* zstd level 1, as `zstd -1`: the fastest of its ordinary levels. */
#define ZSTD_LEVEL 1

size_t vv_brick_encode_bound(size_t raw_bytes)
{
    size_t lzo = raw_bytes + raw_bytes / 16 + 64 + 3;
    size_t lz4 = (size_t)LZ4_compressBound((int)raw_bytes);
    size_t zs = ZSTD_compressBound(raw_bytes);
    size_t m = lzo > lz4 ? lzo : lz4;
    return VV_BRICK_HEADER_BYTES + (m > zs ? m : zs);
}

/* The work memory: the codec's state (LZO's dictionary or LZ4's table), then a plane
 * buffer for the shuffled or predicted voxels. zstd keeps a context per thread instead. */
static size_t state_bytes(void)
{
    size_t lzo = LZO1X_1_MEM_COMPRESS, lz4 = (size_t)LZ4_sizeofState();
    return ((lzo > lz4 ? lzo : lz4) + 63) / 64 * 64;
}

size_t vv_brick_workmem_bytes(size_t raw_bytes)
{
    return state_bytes() + raw_bytes;
}

/* zstd contexts, one per thread and kind, freed when the thread ends. */
static pthread_key_t zkey[2];
static pthread_once_t zonce = PTHREAD_ONCE_INIT;

static void free_cctx(void *p)
{
    ZSTD_freeCCtx(p);
}

static void free_dctx(void *p)
{
    ZSTD_freeDCtx(p);
}

static void zkeys(void)
{
    pthread_key_create(&zkey[0], free_cctx);
    pthread_key_create(&zkey[1], free_dctx);
}

static void *zctx(int decode)
{
    pthread_once(&zonce, zkeys);
    void *c = pthread_getspecific(zkey[decode]);
    if (c == NULL) {
        c = decode ? (void *)ZSTD_createDCtx() : (void *)ZSTD_createCCtx();
        if (c != NULL && pthread_setspecific(zkey[decode], c) != 0) {
            if (decode)
                ZSTD_freeDCtx(c);
            else
                ZSTD_freeCCtx(c);
            c = NULL;
        }
    }
    return c;
}

/* Compresses n bytes; returns the payload size, 0 when it does not fit in cap or failed
 * (the caller then stores the voxels raw), or -1 with err set. */
static long compress_with(vv_codec codec, const uint8_t *src, size_t n, uint8_t *dst, size_t cap,
                          void *state, vv_error *err)
{
    if (codec == VV_CODEC_LZO1X1) {
        lzo_uint clen = 0;
        int lr = lzo1x_1_compress(src, n, dst, &clen, state);
        if (lr != LZO_E_OK) {
            vv_error_set(err, VV_ECODEC, lr, "LZO compression failed (code %d)", lr);
            return -1;
        }
        return (long)clen;
    }
    if (codec == VV_CODEC_LZ4) {
        int c = LZ4_compress_fast_extState(state, (const char *)src, (char *)dst, (int)n,
                                           (int)cap, 1);
        return c > 0 ? c : 0;
    }
    ZSTD_CCtx *cc = zctx(0);
    if (cc == NULL) {
        vv_error_set(err, VV_ENOMEM, 0, "out of memory for a zstd context");
        return -1;
    }
    size_t c = ZSTD_compressCCtx(cc, dst, cap, src, n, ZSTD_LEVEL);
    if (ZSTD_isError(c)) { /* cap is at least the bound: no output overflow */
        vv_error_set(err, VV_ECODEC, 0, "zstd compression failed: %s", ZSTD_getErrorName(c));
        return -1;
    }
    return (long)c;
}

/* Decompresses exactly raw bytes; VV_ECORRUPT otherwise. */
static int decompress_with(vv_codec codec, const uint8_t *src, size_t n, uint8_t *dst,
                           size_t raw, vv_error *err)
{
    if (codec == VV_CODEC_LZO1X1) {
        lzo_uint dlen = raw;
        int lr = lzo1x_decompress_safe(src, n, dst, &dlen, NULL);
        if (lr != LZO_E_OK || dlen != raw)
            return vv_error_set(err, VV_ECORRUPT, lr, "LZO payload does not decode (code %d)",
                                lr);
        return VV_OK;
    }
    if (codec == VV_CODEC_LZ4) {
        int d = LZ4_decompress_safe((const char *)src, (char *)dst, (int)n, (int)raw);
        if (d < 0 || (size_t)d != raw)
            return vv_error_set(err, VV_ECORRUPT, 0, "LZ4 payload does not decode");
        return VV_OK;
    }
    ZSTD_DCtx *dc = zctx(1);
    if (dc == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for a zstd context");
    size_t d = ZSTD_decompressDCtx(dc, dst, raw, src, n);
    if (ZSTD_isError(d) || d != raw)
        return vv_error_set(err, VV_ECORRUPT, 0, "zstd payload does not decode%s%s",
                            ZSTD_isError(d) ? ": " : "", ZSTD_isError(d) ? ZSTD_getErrorName(d) : "");
    return VV_OK;
}

/* Byte-plane shuffle: all low bytes, then the next bytes, ... CT and MRI values vary in their
 * low byte and hardly in the high one, so the planes separate noise from redundancy and LZO
 * finds long matches in the high plane (about 1.5x smaller records on noisy CT). */
static void shuffle(uint8_t *dst, const uint8_t *src, size_t count, size_t size)
{
    if (size == 2) {
        /* The common case, written so that the compiler vectorises it. */
        uint8_t *lo = dst, *hi = dst + count;
        for (size_t i = 0; i < count; i++) {
            uint16_t v;
            memcpy(&v, src + 2 * i, 2);
            lo[i] = (uint8_t)v;
            hi[i] = (uint8_t)(v >> 8);
        }
        return;
    }
    for (size_t b = 0; b < size; b++) {
        uint8_t *d = dst + b * count;
        const uint8_t *s = src + b;
        for (size_t i = 0; i < count; i++)
            d[i] = s[i * size];
    }
}

static void unshuffle(uint8_t *dst, const uint8_t *src, size_t count, size_t size)
{
    if (size == 2) {
        const uint8_t *lo = src, *hi = src + count;
        for (size_t i = 0; i < count; i++) {
            uint16_t v = (uint16_t)(lo[i] | (hi[i] << 8));
            memcpy(dst + 2 * i, &v, 2);
        }
        return;
    }
    for (size_t b = 0; b < size; b++) {
        const uint8_t *s = src + b * count;
        uint8_t *d = dst + b;
        for (size_t i = 0; i < count; i++)
            d[i * size] = s[i];
    }
}

/* Planar prediction (u8 and u16 bricks of S^3 voxels): each voxel is predicted from its
 * neighbours in its z-plane, left + up - up-left (0 outside the brick), and replaced by the
 * residual modulo 2^bits, zigzag coded so that small residuals of either sign are small
 * numbers (their high byte 0). Smooth and noisy scans alike leave residuals LZO packs
 * tighter: 28 % smaller on 8-bit MRI, 9 % on the 16-bit phantom (docs/BENCHMARKS.md).
 *
 * cube_edge: the edge of a cube of count voxels (2..1024), or 0. */
static size_t cube_edge(size_t count)
{
    size_t s = (size_t)(cbrt((double)count) + 0.5);
    return s >= 2 && s <= 1024 && s * s * s == count ? s : 0;
}

/* Residuals of voxels into dst: one byte a voxel (u8), or the low bytes then the high bytes
 * (u16, shuffled as the payload is). Per row the residual is v - left - up + up-left with
 * the missing neighbours 0 (the first row and column of a plane), computed in the voxel
 * type's wrap-around arithmetic in loops the compiler vectorises. */
#define PREDICT_ROWS(T, PUT)                                                             \
    do {                                                                                  \
        const T *v = voxels;                                                              \
        T *r = scratch;                                                                   \
        for (size_t z = 0; z < s; z++)                                                    \
            for (size_t y = 0; y < s; y++) {                                              \
                size_t row = (z * s + y) * s;                                             \
                const T *c = v + row, *u = y ? c - s : NULL;                              \
                if (u) {                                                                  \
                    r[0] = (T)(c[0] - u[0]);                                              \
                    for (size_t x = 1; x < s; x++)                                        \
                        r[x] = (T)(c[x] - c[x - 1] - u[x] + u[x - 1]);                    \
                } else {                                                                  \
                    r[0] = c[0];                                                          \
                    for (size_t x = 1; x < s; x++)                                        \
                        r[x] = (T)(c[x] - c[x - 1]);                                      \
                }                                                                         \
                for (size_t x = 0; x < s; x++) {                                          \
                    T q = r[x];                                                           \
                    T zz = (T)((T)(q << 1) ^ (T)(0u - (T)(q >> (8 * sizeof(T) - 1))));    \
                    PUT(row + x, zz);                                                     \
                }                                                                         \
            }                                                                             \
    } while (0)

static void predict(uint8_t *dst, const void *voxels, size_t s, size_t ts)
{
    size_t count = s * s * s;
    if (ts == 1) {
        uint8_t scratch[1024];
#define PUT8(i, q) (dst[i] = (q))
        PREDICT_ROWS(uint8_t, PUT8);
#undef PUT8
    } else {
        uint16_t scratch[1024];
#define PUT16(i, q) (dst[i] = (uint8_t)(q), dst[count + (i)] = (uint8_t)((q) >> 8))
        PREDICT_ROWS(uint16_t, PUT16);
#undef PUT16
    }
}

/* The inverse of predict: residual planes in src, voxels into out. Per row, the part that
 * does not depend on the row itself, residual + up - up-left, is computed first (the
 * compiler vectorises it), then the row is a running sum along x; a serial chain of one
 * addition a voxel instead of the whole prediction. */
#define UNPREDICT_ROWS(T, RESIDUAL)                                                     \
    do {                                                                                  \
        T *o = out;                                                                       \
        T *d = scratch_row;                                                               \
        for (size_t z = 0; z < s; z++)                                                    \
            for (size_t y = 0; y < s; y++) {                                              \
                size_t row = (z * s + y) * s;                                             \
                const T *up = y ? o + row - s : NULL;                                     \
                for (size_t x = 0; x < s; x++) {                                          \
                    uint32_t u = RESIDUAL(row + x);                                       \
                    T r = (T)((u >> 1) ^ (T)(0u - (u & 1)));                              \
                    d[x] = up ? (T)(r + up[x] - (x ? up[x - 1] : 0)) : r;                 \
                }                                                                         \
                T acc = 0;                                                                \
                for (size_t x = 0; x < s; x++)                                            \
                    o[row + x] = acc = (T)(acc + d[x]);                                   \
            }                                                                             \
    } while (0)

static void unpredict(void *out, const uint8_t *src, size_t s, size_t ts)
{
    size_t count = s * s * s;
    uint16_t scratch_row_buf[1024];
    void *scratch_row = scratch_row_buf; /* s <= 1024: bricks are at most 1024 voxels wide */
#define RES8(i) ((uint32_t)src[i])
#define RES16(i) ((uint32_t)src[i] | (uint32_t)src[count + (i)] << 8)
    if (ts == 1)
        UNPREDICT_ROWS(uint8_t, RES8);
    else
        UNPREDICT_ROWS(uint16_t, RES16);
#undef RES8
#undef RES16
}

static void range_of(const void *voxels, size_t count, vv_type type, uint32_t *lo, uint32_t *hi)
{
    uint32_t mn = UINT32_MAX, mx = 0;
    if (type == VV_TYPE_U8) {
        const uint8_t *v = voxels;
        uint8_t a = 255, b = 0;
        for (size_t i = 0; i < count; i++) {
            a = v[i] < a ? v[i] : a;
            b = v[i] > b ? v[i] : b;
        }
        mn = a;
        mx = b;
    } else if (type == VV_TYPE_U16) {
        const uint16_t *v = voxels;
        uint16_t a = 65535, b = 0;
        for (size_t i = 0; i < count; i++) {
            a = v[i] < a ? v[i] : a;
            b = v[i] > b ? v[i] : b;
        }
        mn = a;
        mx = b;
    } else {
        const uint32_t *v = voxels;
        for (size_t i = 0; i < count; i++) {
            mn = v[i] < mn ? v[i] : mn;
            mx = v[i] > mx ? v[i] : mx;
        }
    }
    if (count == 0)
        mn = mx = 0;
    *lo = mn;
    *hi = mx;
}

static void header_write(uint8_t *out, const vv_brick_header *h)
{
    memcpy(out, record_magic, 3);
    out[3] = RECORD_VERSION;
    out[4] = (uint8_t)h->codec;
    out[5] = (uint8_t)h->type;
    out[6] = (uint8_t)h->flags;
    out[7] = 0;
    vv_be32_put(out + 8, h->raw_bytes);
    vv_be32_put(out + 12, h->payload_bytes);
    vv_be32_put(out + 16, h->crc);
    vv_be32_put(out + 20, h->vmin);
    vv_be32_put(out + 24, h->vmax);
    vv_be32_put(out + 28, vv_crc32c(0, out, 28));
}

int vv_brick_encode(uint8_t *out, size_t cap, size_t *out_len, const void *voxels, size_t count,
                    vv_type type, vv_codec codec, void *workmem, vv_brick_header *hdr,
                    vv_error *err)
{
    if (codec != VV_CODEC_LZO1X1 && codec != VV_CODEC_LZ4 && codec != VV_CODEC_ZSTD)
        return vv_error_set(err, VV_EINVAL, 0, "no codec %d", (int)codec);
    if (type != VV_TYPE_U8 && type != VV_TYPE_U16 && type != VV_TYPE_U32)
        return vv_error_set(err, VV_EINVAL, 0, "brick type %s cannot be stored",
                            vv_type_name(type));
    size_t raw = count * vv_type_size(type);
    if (raw > UINT32_MAX || cap < vv_brick_encode_bound(raw))
        return vv_error_set(err, VV_EINVAL, 0, "brick of %zu bytes does not fit its buffer", raw);
    int rc = lzo_start(err);
    if (rc != VV_OK)
        return rc;
    vv_brick_header h = {0};
    h.type = type;
    h.raw_bytes = (uint32_t)raw;
    h.crc = vv_crc32c(0, voxels, raw);
    range_of(voxels, count, type, &h.vmin, &h.vmax);
    if (h.vmin == h.vmax) {
        h.codec = VV_CODEC_NONE;
        h.flags = VV_BRICK_FLAG_UNIFORM;
        h.payload_bytes = 0;
    } else {
        const uint8_t *src = voxels;
        size_t ts = vv_type_size(type), edge = ts <= 2 ? cube_edge(count) : 0;
        uint8_t *plane = (uint8_t *)workmem + state_bytes();
        if (edge) {
            predict(plane, voxels, edge, ts);
            src = plane;
            h.flags |= VV_BRICK_FLAG_PREDICT | (ts > 1 ? VV_BRICK_FLAG_SHUFFLE : 0);
        } else if (ts > 1) {
            shuffle(plane, voxels, count, ts);
            src = plane;
            h.flags |= VV_BRICK_FLAG_SHUFFLE;
        }
        long clen = compress_with(codec, src, raw, out + VV_BRICK_HEADER_BYTES,
                                  cap - VV_BRICK_HEADER_BYTES, workmem, err);
        if (clen < 0)
            return err ? err->code : VV_ECODEC;
        if (clen > 0 && (size_t)clen < raw) {
            h.codec = codec;
            h.payload_bytes = (uint32_t)clen;
        } else {
            /* Incompressible noise is kept raw: it decodes faster and is no larger. */
            h.codec = VV_CODEC_NONE;
            h.flags &= ~(uint32_t)(VV_BRICK_FLAG_SHUFFLE | VV_BRICK_FLAG_PREDICT);
            h.payload_bytes = (uint32_t)raw;
            memcpy(out + VV_BRICK_HEADER_BYTES, voxels, raw);
        }
    }
    header_write(out, &h);
    *out_len = VV_BRICK_HEADER_BYTES + h.payload_bytes;
    if (hdr)
        *hdr = h;
    return VV_OK;
}

int vv_brick_header_parse(const uint8_t *rec, size_t len, vv_brick_header *hdr, vv_error *err)
{
    if (len < VV_BRICK_HEADER_BYTES)
        return vv_error_set(err, VV_ECORRUPT, 0, "record of %zu bytes is shorter than its header",
                            len);
    if (memcmp(rec, record_magic, 3) != 0 || rec[3] != RECORD_VERSION)
        return vv_error_set(err, VV_ECORRUPT, 0, "record header has a bad magic or version");
    if (vv_be32_get(rec + 28) != vv_crc32c(0, rec, 28))
        return vv_error_set(err, VV_ECORRUPT, 0, "record header CRC mismatch");
    vv_brick_header h = {0};
    h.codec = rec[4];
    h.type = rec[5];
    h.flags = rec[6];
    h.raw_bytes = vv_be32_get(rec + 8);
    h.payload_bytes = vv_be32_get(rec + 12);
    h.crc = vv_be32_get(rec + 16);
    h.vmin = vv_be32_get(rec + 20);
    h.vmax = vv_be32_get(rec + 24);
    if (h.codec != VV_CODEC_NONE && h.codec != VV_CODEC_LZO1X1 && h.codec != VV_CODEC_LZ4 &&
        h.codec != VV_CODEC_ZSTD)
        return vv_error_set(err, VV_ECORRUPT, 0, "record has unknown codec %d", (int)h.codec);
    if (h.type != VV_TYPE_U8 && h.type != VV_TYPE_U16 && h.type != VV_TYPE_U32)
        return vv_error_set(err, VV_ECORRUPT, 0, "record has bad voxel type %d", (int)h.type);
    if (h.raw_bytes % vv_type_size(h.type) != 0)
        return vv_error_set(err, VV_ECORRUPT, 0, "record raw size %u is not whole voxels",
                            h.raw_bytes);
    if ((size_t)h.payload_bytes != len - VV_BRICK_HEADER_BYTES)
        return vv_error_set(err, VV_ECORRUPT, 0, "record payload is %zu bytes, header says %u",
                            len - VV_BRICK_HEADER_BYTES, h.payload_bytes);
    if (h.flags & VV_BRICK_FLAG_UNIFORM) {
        if (h.payload_bytes != 0 || h.vmin != h.vmax)
            return vv_error_set(err, VV_ECORRUPT, 0, "uniform record has a payload");
    } else if (h.codec == VV_CODEC_NONE && h.payload_bytes != h.raw_bytes) {
        return vv_error_set(err, VV_ECORRUPT, 0, "raw record payload size mismatch");
    }
    if (h.flags & ~(uint32_t)(VV_BRICK_FLAG_UNIFORM | VV_BRICK_FLAG_SHUFFLE |
                              VV_BRICK_FLAG_PREDICT))
        return vv_error_set(err, VV_ECORRUPT, 0, "record has unknown flags 0x%x", h.flags);
    if ((h.flags & (VV_BRICK_FLAG_SHUFFLE | VV_BRICK_FLAG_PREDICT)) &&
        h.codec == VV_CODEC_NONE)
        return vv_error_set(err, VV_ECORRUPT, 0, "record shuffle or predict flag without a codec");
    if ((h.flags & VV_BRICK_FLAG_PREDICT) &&
        (vv_type_size(h.type) > 2 || !cube_edge(h.raw_bytes / vv_type_size(h.type)) ||
         (vv_type_size(h.type) == 2) != !!(h.flags & VV_BRICK_FLAG_SHUFFLE)))
        return vv_error_set(err, VV_ECORRUPT, 0, "record predict flag on a brick that cannot "
                            "have it");
    *hdr = h;
    return VV_OK;
}

static void fill_uniform(void *out, size_t count, vv_type type, uint32_t v)
{
    if (type == VV_TYPE_U8) {
        memset(out, (int)v, count);
    } else if (type == VV_TYPE_U16) {
        uint16_t *o = out;
        for (size_t i = 0; i < count; i++)
            o[i] = (uint16_t)v;
    } else {
        uint32_t *o = out;
        for (size_t i = 0; i < count; i++)
            o[i] = v;
    }
}

int vv_brick_decode(const uint8_t *rec, size_t len, void *out, size_t cap, vv_brick_header *hdr,
                    vv_error *err)
{
    vv_brick_header h;
    int rc = vv_brick_header_parse(rec, len, &h, err);
    if (rc != VV_OK)
        return rc;
    if (h.raw_bytes > cap)
        return vv_error_set(err, VV_ECORRUPT, 0, "record holds %u bytes, expected at most %zu",
                            h.raw_bytes, cap);
    const uint8_t *payload = rec + VV_BRICK_HEADER_BYTES;
    if (h.flags & VV_BRICK_FLAG_UNIFORM) {
        fill_uniform(out, h.raw_bytes / vv_type_size(h.type), h.type, h.vmin);
        h.state = VV_BRICK_UNIFORM;
    } else if (h.codec == VV_CODEC_NONE) {
        memcpy(out, payload, h.raw_bytes);
        h.state = VV_BRICK_STORED;
    } else {
        if (h.codec == VV_CODEC_LZO1X1 && (rc = lzo_start(err)) != VV_OK)
            return rc;
        /* Shuffled and predicted payloads decode into a scratch buffer first. */
        uint8_t *scratch = NULL, *dst = out;
        if (h.flags & (VV_BRICK_FLAG_SHUFFLE | VV_BRICK_FLAG_PREDICT)) {
            scratch = malloc(h.raw_bytes);
            if (scratch == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            dst = scratch;
        }
        rc = decompress_with(h.codec, payload, h.payload_bytes, dst, h.raw_bytes, err);
        if (rc != VV_OK) {
            free(scratch);
            return rc;
        }
        if (scratch) {
            size_t ts = vv_type_size(h.type);
            if (h.flags & VV_BRICK_FLAG_PREDICT)
                unpredict(out, scratch, cube_edge(h.raw_bytes / ts), ts);
            else
                unshuffle(out, scratch, h.raw_bytes / ts, ts);
            free(scratch);
        }
        h.state = VV_BRICK_STORED;
    }
    if (vv_crc32c(0, out, h.raw_bytes) != h.crc)
        return vv_error_set(err, VV_ECORRUPT, 0, "brick CRC32C mismatch");
    if (hdr)
        *hdr = h;
    return VV_OK;
}
