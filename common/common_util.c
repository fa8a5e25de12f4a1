/* Voxel types, CRC32C, Morton codes, byte order, clocks, parsing and the progress bar. */
#define _GNU_SOURCE
#include "vv_common.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

static const struct {
    vv_type type;
    const char *name;
    size_t size;
} type_table[] = {
    {VV_TYPE_U8, "u8", 1},   {VV_TYPE_I8, "i8", 1},   {VV_TYPE_U16, "u16", 2},
    {VV_TYPE_I16, "i16", 2}, {VV_TYPE_U32, "u32", 4}, {VV_TYPE_I32, "i32", 4},
    {VV_TYPE_F32, "f32", 4}, {VV_TYPE_F64, "f64", 8}, {VV_TYPE_U64, "u64", 8},
    {VV_TYPE_I64, "i64", 8},
};

size_t vv_type_size(vv_type t)
{
    for (size_t i = 0; i < sizeof type_table / sizeof type_table[0]; i++)
        if (type_table[i].type == t)
            return type_table[i].size;
    return 0;
}

const char *vv_type_name(vv_type t)
{
    for (size_t i = 0; i < sizeof type_table / sizeof type_table[0]; i++)
        if (type_table[i].type == t)
            return type_table[i].name;
    return "unknown";
}

vv_type vv_type_parse(const char *name)
{
    for (size_t i = 0; i < sizeof type_table / sizeof type_table[0]; i++)
        if (strcmp(type_table[i].name, name) == 0)
            return type_table[i].type;
    return VV_TYPE_UNKNOWN;
}

int vv_type_is_signed(vv_type t)
{
    return t == VV_TYPE_I8 || t == VV_TYPE_I16 || t == VV_TYPE_I32 || t == VV_TYPE_F32 ||
           t == VV_TYPE_F64 || t == VV_TYPE_I64;
}

double vv_type_get(vv_type t, const void *buf, size_t i)
{
    switch (t) {
    case VV_TYPE_U8:
        return ((const uint8_t *)buf)[i];
    case VV_TYPE_I8:
        return ((const int8_t *)buf)[i];
    case VV_TYPE_U16:
        return ((const uint16_t *)buf)[i];
    case VV_TYPE_I16:
        return ((const int16_t *)buf)[i];
    case VV_TYPE_U32:
        return ((const uint32_t *)buf)[i];
    case VV_TYPE_I32:
        return ((const int32_t *)buf)[i];
    case VV_TYPE_F32:
        return ((const float *)buf)[i];
    case VV_TYPE_F64:
        return ((const double *)buf)[i];
    case VV_TYPE_U64:
        return (double)((const uint64_t *)buf)[i];
    case VV_TYPE_I64:
        return (double)((const int64_t *)buf)[i];
    default:
        return 0.0;
    }
}

/* CRC32C: the reflected Castagnoli polynomial 0x82F63B78. */
static uint32_t crc_table[8][256];
static pthread_once_t crc_once = PTHREAD_ONCE_INIT;
static int crc_hw;

static void crc_init(void)
{
    for (uint32_t i = 0; i < 256; i++) {
        uint32_t c = i;
        for (int k = 0; k < 8; k++)
            c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
        crc_table[0][i] = c;
    }
    for (uint32_t i = 0; i < 256; i++)
        for (int t = 1; t < 8; t++)
            crc_table[t][i] = (crc_table[t - 1][i] >> 8) ^ crc_table[0][crc_table[t - 1][i] & 0xff];
#if defined(__x86_64__)
    __builtin_cpu_init();
    crc_hw = __builtin_cpu_supports("sse4.2");
#endif
}

static uint32_t crc_sw(uint32_t c, const uint8_t *p, size_t len)
{
    while (len >= 8) {
        uint64_t w;
        memcpy(&w, p, 8);
        w ^= c; /* little-endian hosts only use this path after the byte loop below */
        c = crc_table[7][w & 0xff] ^ crc_table[6][(w >> 8) & 0xff] ^
            crc_table[5][(w >> 16) & 0xff] ^ crc_table[4][(w >> 24) & 0xff] ^
            crc_table[3][(w >> 32) & 0xff] ^ crc_table[2][(w >> 40) & 0xff] ^
            crc_table[1][(w >> 48) & 0xff] ^ crc_table[0][w >> 56];
        p += 8;
        len -= 8;
    }
    while (len--)
        c = (c >> 8) ^ crc_table[0][(c ^ *p++) & 0xff];
    return c;
}

#if defined(__x86_64__)
__attribute__((target("sse4.2"))) static uint32_t crc_hw_run(uint32_t c, const uint8_t *p,
                                                             size_t len)
{
    uint64_t c64 = c;
    while (len >= 8) {
        uint64_t w;
        memcpy(&w, p, 8);
        c64 = __builtin_ia32_crc32di(c64, w);
        p += 8;
        len -= 8;
    }
    c = (uint32_t)c64;
    while (len--)
        c = __builtin_ia32_crc32qi(c, *p++);
    return c;
}
#endif

uint32_t vv_crc32c(uint32_t crc, const void *buf, size_t len)
{
    pthread_once(&crc_once, crc_init);
    uint32_t c = ~crc;
#if defined(__x86_64__)
    if (crc_hw)
        return ~crc_hw_run(c, buf, len);
#endif
#if __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    c = crc_sw(c, buf, len);
#else
    const uint8_t *p = buf;
    while (len--)
        c = (c >> 8) ^ crc_table[0][(c ^ *p++) & 0xff];
#endif
    return ~c;
}

static uint64_t spread3(uint32_t v)
{
    uint64_t x = v & 0xffffu;
    x = (x | (x << 16)) & 0x0000ff0000ffULL;
    x = (x | (x << 8)) & 0x00f00f00f00fULL;
    x = (x | (x << 4)) & 0x0c30c30c30c3ULL;
    x = (x | (x << 2)) & 0x249249249249ULL;
    return x;
}

static uint32_t compact3(uint64_t x)
{
    x &= 0x249249249249ULL;
    x = (x | (x >> 2)) & 0x0c30c30c30c3ULL;
    x = (x | (x >> 4)) & 0x00f00f00f00fULL;
    x = (x | (x >> 8)) & 0x0000ff0000ffULL;
    x = (x | (x >> 16)) & 0xffffULL;
    return (uint32_t)x;
}

uint64_t vv_morton3(uint32_t x, uint32_t y, uint32_t z)
{
    return spread3(x) | (spread3(y) << 1) | (spread3(z) << 2);
}

void vv_morton3_decode(uint64_t m, uint32_t *x, uint32_t *y, uint32_t *z)
{
    *x = compact3(m);
    *y = compact3(m >> 1);
    *z = compact3(m >> 2);
}

void vv_be32_put(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

uint32_t vv_be32_get(const uint8_t *p)
{
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
}

void vv_be64_put(uint8_t *p, uint64_t v)
{
    vv_be32_put(p, (uint32_t)(v >> 32));
    vv_be32_put(p + 4, (uint32_t)v);
}

uint64_t vv_be64_get(const uint8_t *p)
{
    return ((uint64_t)vv_be32_get(p) << 32) | vv_be32_get(p + 4);
}

double vv_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

uint64_t vv_peak_rss_bytes(void)
{
    struct rusage ru;
    if (getrusage(RUSAGE_SELF, &ru) != 0)
        return 0;
    return (uint64_t)ru.ru_maxrss * 1024u;
}

int vv_cpu_count(void)
{
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n < 1 ? 1 : (int)n;
}

int vv_parse_size(const char *text, uint64_t *out)
{
    if (text == NULL || *text == '\0')
        return VV_EINVAL;
    errno = 0;
    char *end;
    double v = strtod(text, &end);
    if (errno != 0 || end == text || !(v >= 0) || !isfinite(v))
        return VV_EINVAL;
    double mul = 1;
    switch (toupper((unsigned char)*end)) {
    case '\0':
        break;
    case 'K':
        mul = 1024.0;
        end++;
        break;
    case 'M':
        mul = 1024.0 * 1024;
        end++;
        break;
    case 'G':
        mul = 1024.0 * 1024 * 1024;
        end++;
        break;
    case 'T':
        mul = 1024.0 * 1024 * 1024 * 1024;
        end++;
        break;
    default:
        return VV_EINVAL;
    }
    if (*end == 'i' || *end == 'I')
        end++;
    if (*end == 'B' || *end == 'b')
        end++;
    if (*end != '\0' || v * mul > 1.8e19)
        return VV_EINVAL;
    *out = (uint64_t)(v * mul);
    return VV_OK;
}

int vv_parse_doubles(const char *text, double *out, int n)
{
    const char *p = text;
    for (int i = 0; i < n; i++) {
        errno = 0;
        char *end;
        double v = strtod(p, &end);
        if (end == p || errno != 0 || !isfinite(v))
            return VV_EINVAL;
        out[i] = v;
        p = end;
        if (i + 1 < n) {
            if (*p != ',' && *p != 'x')
                return VV_EINVAL;
            p++;
        }
    }
    return *p == '\0' ? VV_OK : VV_EINVAL;
}

int vv_parse_u64s(const char *text, uint64_t *out, int n)
{
    const char *p = text;
    for (int i = 0; i < n; i++) {
        if (!isdigit((unsigned char)*p))
            return VV_EINVAL;
        errno = 0;
        char *end;
        unsigned long long v = strtoull(p, &end, 10);
        if (errno != 0)
            return VV_EINVAL;
        out[i] = v;
        p = end;
        if (i + 1 < n) {
            if (*p != ',' && *p != 'x')
                return VV_EINVAL;
            p++;
        }
    }
    return *p == '\0' ? VV_OK : VV_EINVAL;
}

const char *vv_path_base(const char *path)
{
    const char *s = strrchr(path, '/');
    return s ? s + 1 : path;
}

const char *vv_format_bytes(char *buf, size_t cap, uint64_t bytes)
{
    const char *unit[] = {"B", "KiB", "MiB", "GiB", "TiB"};
    double v = (double)bytes;
    int u = 0;
    while (v >= 1024.0 && u < 4) {
        v /= 1024.0;
        u++;
    }
    if (u == 0)
        snprintf(buf, cap, "%llu B", (unsigned long long)bytes);
    else
        snprintf(buf, cap, "%.2f %s", v, unit[u]);
    return buf;
}

static vv_progress_drawer progress_draw;

void vv_progress_set_drawer(vv_progress_drawer draw)
{
    progress_draw = draw;
}

void vv_progress_begin(vv_progress *p, const char *label, uint64_t total_bytes)
{
    memset(p, 0, sizeof *p);
    p->label = label;
    p->total = total_bytes;
    p->t_start = vv_now();
}

void vv_progress_update(vv_progress *p, uint64_t done_bytes)
{
    p->done = done_bytes;
    if (progress_draw)
        progress_draw(p, 0);
}

void vv_progress_end(vv_progress *p)
{
    if (progress_draw)
        progress_draw(p, 1);
}

int vv_read_file(const char *path, size_t max, char **buf, size_t *len, vv_error *err)
{
    *buf = NULL;
    *len = 0;
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
    char *b = malloc(max + 1);
    size_t n = b ? fread(b, 1, max + 1, f) : 0;
    int ioerr = ferror(f);
    fclose(f);
    if (b == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    if (ioerr || n > max) {
        free(b);
        if (ioerr)
            return vv_error_set(err, VV_EIO, 0, "%s: read failed", path);
        char sz[32];
        return vv_error_set(err, VV_EFORMAT, 0, "%s: larger than %s", path,
                            vv_format_bytes(sz, sizeof sz, max));
    }
    b[n] = '\0';
    *buf = b;
    *len = n;
    return VV_OK;
}

void vv_transform_from_spacing(vv_transform *t, const double spacing[3])
{
    memset(t, 0, sizeof *t);
    for (int a = 0; a < 3; a++)
        t->m[5 * a] = spacing[a] > 0 ? spacing[a] : 1.0;
}

double vv_affine_inverse(const double a[12], double inv[12])
{
    double c[9] = {a[5] * a[10] - a[6] * a[9], a[2] * a[9] - a[1] * a[10], a[1] * a[6] - a[2] * a[5],
                   a[6] * a[8] - a[4] * a[10], a[0] * a[10] - a[2] * a[8], a[2] * a[4] - a[0] * a[6],
                   a[4] * a[9] - a[5] * a[8],  a[1] * a[8] - a[0] * a[9],  a[0] * a[5] - a[1] * a[4]};
    double det = a[0] * c[0] + a[1] * c[3] + a[2] * c[6];
    if (det == 0 || !isfinite(det))
        return det;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            inv[4 * i + j] = c[3 * i + j] / det;
        inv[4 * i + 3] = -(inv[4 * i] * a[3] + inv[4 * i + 1] * a[7] + inv[4 * i + 2] * a[11]);
    }
    return det;
}

int vv_transform_unapply(const vv_transform *t, const double xyz[3], double ijk[3])
{
    double inv[12];
    double det = vv_affine_inverse(t->m, inv);
    if (det == 0 || !isfinite(det))
        return VV_EINVAL;
    vv_transform ti = {.known = 1};
    memcpy(ti.m, inv, sizeof inv);
    vv_transform_apply(&ti, xyz, ijk);
    return VV_OK;
}

void *vv_reserve(void *p, size_t *cap, size_t need, size_t size)
{
    if (need <= *cap && p != NULL)
        return p;
    size_t nc = *cap * 2 > need ? *cap * 2 : need;
    nc = nc < 16 ? 16 : nc;
    if (size && nc > SIZE_MAX / size)
        return NULL;
    void *q = realloc(p, nc * size);
    if (q != NULL)
        *cap = nc;
    return q;
}

uint32_t vv_hash32(uint32_t x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

void vv_transform_apply(const vv_transform *t, const double ijk[3], double xyz[3])
{
    double r[3];
    for (int a = 0; a < 3; a++)
        r[a] = t->m[4 * a] * ijk[0] + t->m[4 * a + 1] * ijk[1] + t->m[4 * a + 2] * ijk[2] +
               t->m[4 * a + 3];
    memcpy(xyz, r, sizeof r);
}

void vv_transform_spacing(const vv_transform *t, double spacing[3])
{
    for (int k = 0; k < 3; k++)
        spacing[k] = sqrt(t->m[k] * t->m[k] + t->m[4 + k] * t->m[4 + k] +
                          t->m[8 + k] * t->m[8 + k]);
}

void vv_transform_set_spacing(vv_transform *t, const double spacing[3])
{
    double old[3];
    vv_transform_spacing(t, old);
    for (int k = 0; k < 3; k++) {
        double f = old[k] > 0 ? spacing[k] / old[k] : 0;
        for (int r = 0; r < 3; r++)
            t->m[4 * r + k] = f != 0 ? t->m[4 * r + k] * f : (r == k ? spacing[k] : 0);
    }
}

void vv_transform_to_space(vv_transform *t, const char *space)
{
    if (t->space[0] == '\0' || strcmp(t->space, space) == 0)
        return;
    if ((strcmp(space, "RAS") != 0 && strcmp(space, "LPS") != 0) ||
        (strcmp(t->space, "RAS") != 0 && strcmp(t->space, "LPS") != 0))
        return;
    for (int k = 0; k < 8; k++)
        t->m[k] = -t->m[k];
    snprintf(t->space, sizeof t->space, "%s", space);
}

void vv_transform_level(const vv_transform *t, int level, const uint64_t lo[3],
                        vv_transform *out)
{
    vv_transform r = *t;
    double f = ldexp(1.0, level), c[3];
    for (int k = 0; k < 3; k++)
        c[k] = (double)lo[k] * f + (f - 1) / 2;
    vv_transform_apply(t, c, c);
    for (int a = 0; a < 3; a++) {
        for (int k = 0; k < 3; k++)
            r.m[4 * a + k] = t->m[4 * a + k] * f;
        r.m[4 * a + 3] = c[a];
    }
    *out = r;
}

int vv_transform_oblique(const vv_transform *t)
{
    for (int a = 0; a < 3; a++)
        for (int k = 0; k < 3; k++)
            if (a != k && t->m[4 * a + k] != 0)
                return 1;
    return 0;
}

int vv_transform_check(const vv_transform *t)
{
    for (int k = 0; k < 12; k++)
        if (!isfinite(t->m[k]))
            return VV_EINVAL;
    const double *m = t->m;
    double det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                 m[2] * (m[4] * m[9] - m[5] * m[8]);
    double s[3];
    vv_transform_spacing(t, s);
    double scale = s[0] * s[1] * s[2];
    return isfinite(det) && scale > 0 && fabs(det) > 1e-9 * scale ? VV_OK : VV_EINVAL;
}
