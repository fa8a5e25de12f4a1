/* OME-Zarr input: v0.4 (Zarr v2) and v0.5 (Zarr v3, with sharding_indexed), chunk codecs
 * raw, blosc, zstd, gzip, zlib and crc32c, C and F order (v3: transpose), little and big
 * endian. A multiscale image group (its first dataset, the full resolution) or an array.
 * The spatial axes are the last three (z, y, x); leading time and channel axes are picked
 * with --time and --channel. Slices are read one chunk row at a time: the chunks (or inner
 * chunks of shards) that hold the next chunk-height of z-slices are decoded into one slab;
 * a missing chunk is its fill value, as the specification says. */
#include "preprocess_private.h"

#include <blosc.h>
#include <errno.h>
#include <fcntl.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zstd.h>

#define MAX_DIM 5
#define MAX_B2B 4
/* A chunk larger than this is refused (its decoded bytes are held whole), and so is a chunk
 * row (the slab of slices read at once) larger than MAX_SLAB_BYTES. */
#define MAX_CHUNK_BYTES (256ull << 20)
#define MAX_SLAB_BYTES (1ull << 30)

enum { B2B_BLOSC = 1, B2B_ZSTD, B2B_GZIP, B2B_ZLIB, B2B_CRC32C };

typedef struct pipeline {
    int order[MAX_DIM]; /* stored axis k is array axis order[k] */
    int transposed;
    int big;            /* elements big-endian */
    int nb2b;
    int b2b[MAX_B2B];   /* bytes-to-bytes codecs, in encoding order */
} pipeline;

struct vv__zarr {
    char *dir;     /* the array's folder */
    int version;   /* 2 or 3 */
    int ndim;
    uint64_t shape[MAX_DIM];
    uint64_t chunk[MAX_DIM]; /* the grid's chunk (v3 sharded: the shard) */
    char sep;                /* chunk key separator */
    int v3_default;          /* v3 "default" keys: "c/" prefix */
    pipeline pipe;           /* of a chunk (sharded: of an inner chunk) */
    int sharded;
    uint64_t inner[MAX_DIM];
    pipeline ipipe;          /* of the shard index */
    int index_at_start;
    double fill;
    uint64_t pick[MAX_DIM]; /* the leading axes' indices */
    /* The slab: the z-slices [slab_z0, slab_z0 + slab_n) of the picked volume. */
    uint8_t *slab;
    uint64_t slab_z0, slab_n, slab_cap;
    uint64_t next_z;
    uint8_t *cbuf, *dbuf; /* a chunk's stored bytes and its decoded bytes */
    size_t cbuf_cap, dbuf_cap;
};

static int fail(vv_error *err, int code, const char *path, const char *fmt, const char *a)
{
    char m[400];
    snprintf(m, sizeof m, fmt, a ? a : "");
    return vv_error_set(err, code, 0, "%s: %s", path, m);
}

static json_t *load_json(const char *dir, const char *name, vv_error *err, int quiet)
{
    char p[4400];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    struct stat st;
    if (stat(p, &st) != 0)
        return NULL;
    char *buf;
    size_t len;
    if (vv_read_file(p, 16u << 20, &buf, &len, err) != VV_OK)
        return NULL;
    json_error_t je;
    json_t *j = json_loadb(buf, len, 0, &je);
    free(buf);
    if (j == NULL && !quiet)
        vv_error_set(err, VV_EFORMAT, 0, "%s: line %d: %s", p, je.line, je.text);
    return j;
}

/* Zarr's names of the voxel types (v2: numpy's, without the byte-order character) and the
 * OME units' names of the store's units, one table each way (export writes them too). */
static const struct {
    vv_type t;
    const char *v2, *v3;
} zarr_types[] = {{VV_TYPE_U8, "u1", "uint8"},    {VV_TYPE_I8, "i1", "int8"},
                  {VV_TYPE_U16, "u2", "uint16"},  {VV_TYPE_I16, "i2", "int16"},
                  {VV_TYPE_U32, "u4", "uint32"},  {VV_TYPE_I32, "i4", "int32"},
                  {VV_TYPE_F32, "f4", "float32"}, {VV_TYPE_F64, "f8", "float64"},
                  {VV_TYPE_U64, "u8", "uint64"},  {VV_TYPE_I64, "i8", "int64"}};

const char *vv__zarr_type_name(vv_type t, int version)
{
    for (size_t i = 0; i < sizeof zarr_types / sizeof zarr_types[0]; i++)
        if (zarr_types[i].t == t)
            return version == 2 ? zarr_types[i].v2 : zarr_types[i].v3;
    return version == 2 ? "f8" : "float64";
}

static int zarr_type_parse(const char *s, int version, vv_type *t)
{
    for (size_t i = 0; i < sizeof zarr_types / sizeof zarr_types[0]; i++)
        if (strcmp(s, version == 2 ? zarr_types[i].v2 : zarr_types[i].v3) == 0) {
            *t = zarr_types[i].t;
            return 0;
        }
    return -1;
}

/* numpy dtype strings (v2): a byte order ('<', '>', '|') and a name: "<u2", "|u1". */
static int v2_dtype(const char *s, vv_type *t, int *big)
{
    if (strlen(s) != 3 || (s[0] != '<' && s[0] != '>' && s[0] != '|'))
        return -1;
    *big = s[0] == '>';
    return zarr_type_parse(s + 1, 2, t);
}

/* OME axis units and the store's units: the first row of an OME name gives the store's. */
static const char *const units[][2] = {
    {"micrometer", "micron"}, {"micrometer", "um"},   {"millimeter", "mm"},
    {"nanometer", "nm"},      {"meter", "m"},         {"centimeter", "cm"},
    {"kilometer", "km"},      {"inch", "inch"},       {"inch", "in"},
    {"foot", "foot"},         {"foot", "ft"}};

const char *vv__ome_unit(const char *store_unit)
{
    for (size_t i = 0; store_unit && i < sizeof units / sizeof units[0]; i++)
        if (strcmp(store_unit, units[i][1]) == 0)
            return units[i][0];
    return NULL;
}

static const char *unit_of(const char *u)
{
    for (size_t i = 0; u && i < sizeof units / sizeof units[0]; i++)
        if (strcmp(u, units[i][0]) == 0)
            return units[i][1];
    return NULL;
}

static int get_u64s(json_t *a, uint64_t *out, int n)
{
    if (!json_is_array(a) || (int)json_array_size(a) != n)
        return -1;
    for (int i = 0; i < n; i++) {
        json_t *v = json_array_get(a, (size_t)i);
        if (!json_is_integer(v) || json_integer_value(v) < 0)
            return -1;
        out[i] = (uint64_t)json_integer_value(v);
    }
    return 0;
}

static void identity_order(pipeline *p, int n)
{
    for (int k = 0; k < n; k++)
        p->order[k] = k;
}

/* The fill value: a number, or "NaN"/"Infinity"/"-Infinity" (v2 and v3), or null (0). */
static double fill_of(json_t *v)
{
    if (json_is_number(v))
        return json_number_value(v);
    if (json_is_string(v)) {
        const char *s = json_string_value(v);
        if (strcmp(s, "NaN") == 0)
            return NAN;
        if (strcmp(s, "Infinity") == 0)
            return INFINITY;
        if (strcmp(s, "-Infinity") == 0)
            return -INFINITY;
    }
    return 0;
}

static int v2_compressor(vv__zarr *z, json_t *c, const char *path, vv_error *err)
{
    if (c == NULL || json_is_null(c))
        return VV_OK;
    const char *id = json_string_value(json_object_get(c, "id"));
    int kind = id == NULL                 ? 0
               : strcmp(id, "blosc") == 0 ? B2B_BLOSC
               : strcmp(id, "zstd") == 0  ? B2B_ZSTD
               : strcmp(id, "gzip") == 0  ? B2B_GZIP
               : strcmp(id, "zlib") == 0  ? B2B_ZLIB
                                          : 0;
    if (kind == 0)
        return fail(err, VV_EUNSUPPORTED, path,
                    "compressor '%s' is not supported (blosc, zstd, gzip, zlib or none)",
                    id ? id : "?");
    z->pipe.b2b[z->pipe.nb2b++] = kind;
    return VV_OK;
}

static int parse_v2(vv__zarr *z, json_t *a, const char *path, vv_error *err)
{
    z->version = 2;
    json_t *shape = json_object_get(a, "shape"), *chunks = json_object_get(a, "chunks");
    int n = json_is_array(shape) ? (int)json_array_size(shape) : 0;
    if (n < 3 || n > MAX_DIM || get_u64s(shape, z->shape, n) || get_u64s(chunks, z->chunk, n))
        return fail(err, VV_EFORMAT, path,
                    ".zarray: shape and chunks want 3 to 5 whole numbers each%s", NULL);
    z->ndim = n;
    const char *dt = json_string_value(json_object_get(a, "dtype"));
    vv_type t = VV_TYPE_UNKNOWN;
    if (dt == NULL || v2_dtype(dt, &t, &z->pipe.big))
        return fail(err, VV_EUNSUPPORTED, path, ".zarray: dtype '%s' is not supported (u1, i1, "
                    "u2, i2, u4, i4, f4, f8)", dt ? dt : "?");
    const char *order = json_string_value(json_object_get(a, "order"));
    identity_order(&z->pipe, n);
    if (order && strcmp(order, "F") == 0) {
        for (int k = 0; k < n; k++)
            z->pipe.order[k] = n - 1 - k;
        z->pipe.transposed = 1;
    } else if (order && strcmp(order, "C") != 0) {
        return fail(err, VV_EFORMAT, path, ".zarray: order '%s' (C or F)", order);
    }
    json_t *filters = json_object_get(a, "filters");
    if (filters && !json_is_null(filters) && json_array_size(filters) > 0)
        return fail(err, VV_EUNSUPPORTED, path, ".zarray: filters are not supported%s", NULL);
    int rc = v2_compressor(z, json_object_get(a, "compressor"), path, err);
    if (rc != VV_OK)
        return rc;
    const char *sep = json_string_value(json_object_get(a, "dimension_separator"));
    z->sep = sep && strcmp(sep, "/") == 0 ? '/' : '.';
    z->fill = fill_of(json_object_get(a, "fill_value"));
    z->dir = NULL;
    (void)t;
    return (int)t; /* the caller takes the type (>= 0) */
}

/* A v3 codec list into p (array-to-array transpose, array-to-bytes "bytes", then
 * bytes-to-bytes); a sharding_indexed codec fills the shard fields (outer only). */
static int v3_codecs(vv__zarr *z, json_t *list, pipeline *p, int n, int outer, const char *path,
                     vv_error *err)
{
    identity_order(p, n);
    if (!json_is_array(list) || json_array_size(list) == 0)
        return fail(err, VV_EFORMAT, path, "zarr.json: codecs wants a list%s", NULL);
    int have_bytes = 0;
    for (size_t i = 0; i < json_array_size(list); i++) {
        json_t *c = json_array_get(list, i), *cfg = json_object_get(c, "configuration");
        const char *name = json_string_value(json_object_get(c, "name"));
        if (name == NULL)
            return fail(err, VV_EFORMAT, path, "zarr.json: a codec without a name%s", NULL);
        if (strcmp(name, "transpose") == 0 && !have_bytes) {
            json_t *o = json_object_get(cfg, "order");
            uint64_t ord[MAX_DIM];
            if (get_u64s(o, ord, n))
                return fail(err, VV_EFORMAT, path, "zarr.json: transpose wants an order of the "
                            "array's axes%s", NULL);
            int seen = 0;
            for (int k = 0; k < n; k++) {
                if (ord[k] >= (uint64_t)n || (seen >> ord[k] & 1))
                    return fail(err, VV_EFORMAT, path, "zarr.json: transpose order is not a "
                                "permutation%s", NULL);
                seen |= 1 << ord[k];
                p->order[k] = (int)ord[k];
            }
            p->transposed = 1;
        } else if (strcmp(name, "bytes") == 0 && !have_bytes) {
            const char *e = json_string_value(json_object_get(cfg, "endian"));
            p->big = e && strcmp(e, "big") == 0;
            have_bytes = 1;
        } else if (strcmp(name, "sharding_indexed") == 0 && outer && !have_bytes && i == 0) {
            z->sharded = 1;
            if (get_u64s(json_object_get(cfg, "chunk_shape"), z->inner, n))
                return fail(err, VV_EFORMAT, path, "zarr.json: sharding_indexed wants a "
                            "chunk_shape for every axis%s", NULL);
            for (int k = 0; k < n; k++)
                if (z->inner[k] == 0 || z->chunk[k] % z->inner[k] != 0)
                    return fail(err, VV_EFORMAT, path, "zarr.json: the inner chunk shape does "
                                "not divide the shard shape%s", NULL);
            int rc = v3_codecs(z, json_object_get(cfg, "codecs"), p, n, 0, path, err);
            if (rc == VV_OK)
                rc = v3_codecs(z, json_object_get(cfg, "index_codecs"), &z->ipipe, 1, 0, path,
                               err);
            if (rc != VV_OK)
                return rc;
            const char *loc = json_string_value(json_object_get(cfg, "index_location"));
            z->index_at_start = loc && strcmp(loc, "start") == 0;
            if (json_array_size(list) != 1)
                return fail(err, VV_EUNSUPPORTED, path, "zarr.json: codecs after "
                            "sharding_indexed are not supported%s", NULL);
            return VV_OK;
        } else if (have_bytes && p->nb2b < MAX_B2B &&
                   (strcmp(name, "blosc") == 0 || strcmp(name, "zstd") == 0 ||
                    strcmp(name, "gzip") == 0 || strcmp(name, "crc32c") == 0)) {
            p->b2b[p->nb2b++] = name[0] == 'b' ? B2B_BLOSC : name[0] == 'z' ? B2B_ZSTD
                                : name[0] == 'g' ? B2B_GZIP : B2B_CRC32C;
        } else {
            return fail(err, VV_EUNSUPPORTED, path, "zarr.json: codec '%s' is not supported "
                        "here (transpose, bytes, blosc, zstd, gzip, crc32c, sharding_indexed)",
                        name);
        }
    }
    if (!have_bytes)
        return fail(err, VV_EFORMAT, path, "zarr.json: no array-to-bytes codec (bytes)%s", NULL);
    return VV_OK;
}

static int parse_v3(vv__zarr *z, json_t *a, const char *path, vv_error *err)
{
    z->version = 3;
    json_t *shape = json_object_get(a, "shape");
    int n = json_is_array(shape) ? (int)json_array_size(shape) : 0;
    json_t *grid = json_object_get(a, "chunk_grid");
    const char *gname = json_string_value(json_object_get(grid, "name"));
    if (n < 3 || n > MAX_DIM || get_u64s(shape, z->shape, n))
        return fail(err, VV_EFORMAT, path, "zarr.json: shape wants 3 to 5 whole numbers%s", NULL);
    if (gname == NULL || strcmp(gname, "regular") != 0 ||
        get_u64s(json_object_get(json_object_get(grid, "configuration"), "chunk_shape"),
                 z->chunk, n))
        return fail(err, VV_EUNSUPPORTED, path, "zarr.json: chunk_grid must be regular with a "
                    "chunk_shape for every axis%s", NULL);
    z->ndim = n;
    const char *dt = json_string_value(json_object_get(a, "data_type"));
    vv_type t = VV_TYPE_UNKNOWN;
    if (dt == NULL || zarr_type_parse(dt, 3, &t))
        return fail(err, VV_EUNSUPPORTED, path, "zarr.json: data_type '%s' is not supported "
                    "(uint8, int8, uint16, int16, uint32, int32, float32, float64)",
                    dt ? dt : "?");
    json_t *ke = json_object_get(a, "chunk_key_encoding");
    const char *kname = json_string_value(json_object_get(ke, "name"));
    const char *ksep =
        json_string_value(json_object_get(json_object_get(ke, "configuration"), "separator"));
    z->v3_default = kname == NULL || strcmp(kname, "default") == 0;
    if (kname && strcmp(kname, "default") != 0 && strcmp(kname, "v2") != 0)
        return fail(err, VV_EUNSUPPORTED, path, "zarr.json: chunk_key_encoding '%s'", kname);
    z->sep = ksep ? ksep[0] : (z->v3_default ? '/' : '.');
    if (z->sep != '/' && z->sep != '.')
        return fail(err, VV_EFORMAT, path, "zarr.json: chunk key separator '%s'", ksep);
    z->fill = fill_of(json_object_get(a, "fill_value"));
    int rc = v3_codecs(z, json_object_get(a, "codecs"), &z->pipe, n, 1, path, err);
    return rc != VV_OK ? rc : (int)t;
}

/* Applies a coordinateTransformations list (scale, then translation) to scale/shift, per
 * array axis. */
static int apply_transforms(json_t *list, int n, double *scale, double *shift)
{
    size_t i;
    json_t *t;
    json_array_foreach(list, i, t)
    {
        const char *type = json_string_value(json_object_get(t, "type"));
        json_t *v = json_object_get(t, type ? type : "");
        if (type == NULL || (!json_is_array(v) && strcmp(type, "identity") != 0))
            return -1;
        if (strcmp(type, "identity") == 0)
            continue;
        if ((int)json_array_size(v) != n)
            return -1;
        for (int k = 0; k < n; k++) {
            double x = json_number_value(json_array_get(v, (size_t)k));
            if (!isfinite(x))
                return -1;
            if (strcmp(type, "scale") == 0) {
                if (!(x > 0))
                    return -1;
                scale[k] *= x;
                shift[k] *= x;
            } else if (strcmp(type, "translation") == 0) {
                shift[k] += x;
            } else {
                return -1;
            }
        }
    }
    return 0;
}

/* The OME multiscales of a group: the path of its first (full-resolution) dataset, the
 * spacing, origin and unit of the spatial axes, and the axes' kinds. */
static int multiscales(json_t *attrs, const char *path, char *ds, size_t cap, vv_volume_info *in,
                       int *n_axes, char *kinds, vv_error *err)
{
    json_t *ms = json_object_get(attrs, "multiscales");
    json_t *m = json_array_get(ms, 0);
    json_t *dsets = json_object_get(m, "datasets");
    const char *p = json_string_value(json_object_get(json_array_get(dsets, 0), "path"));
    if (p == NULL || strstr(p, "..") || p[0] == '/')
        return fail(err, VV_EFORMAT, path, "multiscales[0].datasets[0].path is missing or bad%s",
                    NULL);
    snprintf(ds, cap, "%s", p);
    json_t *axes = json_object_get(m, "axes");
    int n = (int)json_array_size(axes);
    *n_axes = n;
    double scale[MAX_DIM], shift[MAX_DIM];
    for (int k = 0; k < MAX_DIM; k++) {
        scale[k] = 1;
        shift[k] = 0;
    }
    if (n >= 3 && n <= MAX_DIM) {
        if (apply_transforms(json_object_get(json_array_get(dsets, 0), "coordinateTransformations"),
                             n, scale, shift) ||
            apply_transforms(json_object_get(m, "coordinateTransformations"), n, scale, shift))
            return fail(err, VV_EFORMAT, path, "multiscales: a coordinateTransformations entry "
                        "is not a positive scale or a translation of every axis%s", NULL);
        const char *u = NULL;
        for (int k = 0; k < 3; k++) {
            json_t *ax = json_array_get(axes, (size_t)(n - 1 - k));
            const char *type = json_string_value(json_object_get(ax, "type"));
            if (json_is_object(ax) && type && strcmp(type, "space") != 0)
                return fail(err, VV_EUNSUPPORTED, path, "multiscales: the last three axes must "
                            "be spatial (z, y, x), one is '%s'", type);
            in->spacing[k] = scale[n - 1 - k];
            if (u == NULL)
                u = unit_of(json_string_value(json_object_get(ax, "unit")));
        }
        if (u)
            snprintf(in->unit, sizeof in->unit, "%s", u);
        for (int a = 0; a < n - 3; a++) {
            json_t *ax = json_array_get(axes, (size_t)a);
            const char *type = json_string_value(json_object_get(ax, "type"));
            const char *name = json_is_string(ax) ? json_string_value(ax)
                                                  : json_string_value(json_object_get(ax, "name"));
            kinds[a] = (type && strcmp(type, "time") == 0) || (name && strcmp(name, "t") == 0)
                           ? 't'
                       : (type && strcmp(type, "channel") == 0) || (name && strcmp(name, "c") == 0)
                           ? 'c'
                           : 0;
        }
        vv_transform *t = &in->world;
        memset(t, 0, sizeof *t);
        for (int k = 0; k < 3; k++) {
            t->m[5 * k] = in->spacing[k];
            t->m[4 * k + 3] = shift[n - 1 - k];
        }
        t->known = 1;
        /* A VolVault export keeps the whole transform (oblique axes, the patient space). */
        json_t *vw = json_object_get(json_object_get(attrs, "volvault"), "world");
        json_t *mat = json_object_get(vw, "matrix");
        if (json_is_true(json_object_get(vw, "known")) && json_array_size(mat) == 12) {
            vv_transform w = {.known = 1};
            for (size_t k = 0; k < 12; k++)
                w.m[k] = json_number_value(json_array_get(mat, k));
            const char *sp = json_string_value(json_object_get(vw, "space"));
            snprintf(w.space, sizeof w.space, "%s",
                     sp && (strcmp(sp, "RAS") == 0 || strcmp(sp, "LPS") == 0) ? sp : "");
            if (vv_transform_check(&w) == VV_OK) {
                *t = w;
                vv_transform_spacing(&w, in->spacing);
            }
        }
        const char *vu = json_string_value(json_object_get(json_object_get(attrs, "volvault"), "unit"));
        if (vu && strlen(vu) < sizeof in->unit)
            snprintf(in->unit, sizeof in->unit, "%s", vu);
    } else if (n != 0) {
        return fail(err, VV_EUNSUPPORTED, path, "multiscales: %s axes (3 to 5: [t,] [c,] z, y, x)",
                    n < 3 ? "fewer than 3" : "more than 5");
    }
    return VV_OK;
}

int vv__reader_open_zarr(vv_reader *r, const vv_reader_desc *d, vv_error *err)
{
    vv_error local = {0};
    if (err == NULL)
        err = &local;
    const char *path = d->path;
    vv_volume_info *in = &r->info;
    snprintf(in->format, sizeof in->format, "zarr");
    snprintf(in->unit, sizeof in->unit, "mm");
    in->spacing[0] = in->spacing[1] = in->spacing[2] = 1;
    vv__zarr *z = calloc(1, sizeof *z);
    if (z == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    r->zarr = z;
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", path);
    size_t dl = strlen(dir);
    while (dl > 1 && dir[dl - 1] == '/')
        dir[--dl] = '\0';
    /* A group (v2 .zattrs, v3 zarr.json node_type group) names its first dataset. */
    int n_axes = 0;
    char kinds[MAX_DIM] = {0};
    json_t *g3 = load_json(dir, "zarr.json", err, 0);
    json_t *g2 = g3 ? NULL : load_json(dir, ".zattrs", err, 0);
    if (err->code)
        goto bad;
    json_t *attrs = NULL;
    if (g3 && json_is_string(json_object_get(g3, "node_type")) &&
        strcmp(json_string_value(json_object_get(g3, "node_type")), "group") == 0) {
        json_t *at = json_object_get(g3, "attributes");
        attrs = json_object_get(at, "ome") ? json_object_get(at, "ome") : at;
    } else if (g2 && json_object_get(g2, "multiscales")) {
        attrs = g2;
    }
    if (attrs) {
        char ds[1024];
        int rc = multiscales(attrs, path, ds, sizeof ds, in, &n_axes, kinds, err);
        if (rc != VV_OK) {
            json_decref(g3);
            json_decref(g2);
            return rc;
        }
        size_t l = strlen(dir);
        snprintf(dir + l, sizeof dir - l, "/%s", ds);
        json_decref(g3);
        json_decref(g2);
        g3 = load_json(dir, "zarr.json", err, 0);
        g2 = NULL;
        if (err->code)
            goto bad;
    } else {
        json_decref(g2);
        g2 = NULL;
    }
    json_t *a2 = g3 ? NULL : load_json(dir, ".zarray", err, 0);
    if (err->code) {
        json_decref(g3);
        goto bad;
    }
    int t;
    if (g3 && json_is_string(json_object_get(g3, "node_type")) &&
        strcmp(json_string_value(json_object_get(g3, "node_type")), "array") == 0 &&
        json_integer_value(json_object_get(g3, "zarr_format")) == 3)
        t = parse_v3(z, g3, path, err);
    else if (a2 && json_integer_value(json_object_get(a2, "zarr_format")) == 2)
        t = parse_v2(z, a2, path, err);
    else
        t = fail(err, VV_EFORMAT, path, "not a Zarr array or OME-Zarr image (no zarr.json or "
                 ".zarray with zarr_format 3 or 2 at %s)", dir);
    json_decref(g3);
    json_decref(a2);
    if (t < 0)
        return t;
    in->type = (vv_type)t;
    z->dir = strdup(dir);
    if (n_axes && n_axes != z->ndim)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: multiscales name %d axes, the array has %d",
                            path, n_axes, z->ndim);
    /* Hostile sizes: every chunk dimension positive, a chunk at most 1 GiB decoded. */
    uint64_t cvox = 1, ivox = 1;
    for (int k = 0; k < z->ndim; k++) {
        if (z->chunk[k] == 0 || z->shape[k] == 0)
            return vv_error_set(err, VV_EFORMAT, 0, "%s: a zero shape or chunk size", path);
        if (z->chunk[k] > (1ull << 31) || z->shape[k] > (1ull << 40))
            return vv_error_set(err, VV_EFORMAT, 0, "%s: shape or chunk too large", path);
        cvox *= z->sharded ? z->inner[k] : z->chunk[k];
        ivox *= z->sharded ? z->chunk[k] / z->inner[k] : 1;
        if (cvox * vv_type_size(in->type) > MAX_CHUNK_BYTES || ivox > (1ull << 24))
            return vv_error_set(err, VV_EFORMAT, 0, "%s: chunks of over 256 MiB (or shards of "
                                "over 2^24 chunks) are not supported", path);
    }
    int n = z->ndim;
    for (int k = 0; k < 3; k++)
        in->dims[k] = z->shape[n - 1 - k];
    int rc = vv__check_dims(in->dims, in->type, path, err);
    if (rc != VV_OK)
        return rc;
    /* Leading axes: time then channel (t, c, z, y, x), or one of them (c or t, z, y, x). */
    uint64_t want[2] = {d->time, d->channel};
    int set[2] = {d->time_set, d->channel_set};
    const char *opt[2] = {"--time", "--channel"};
    int lead = n - 3;
    for (int k = 0; k < 2; k++)
        if (set[k] && lead == 0)
            return vv_error_set(err, VV_EINVAL, 0, "%s: %s picks a volume of a 4D or 5D image; "
                                "this array is 3D", path, opt[k]);
    if (lead == 1 && set[0] && set[1] && !kinds[0])
        return vv_error_set(err, VV_EINVAL, 0, "%s: a 4D array has one of time or channel; give "
                            "--time or --channel", path);
    for (int a = 0; a < lead; a++) {
        /* The axes' types say which is which; without them two leading axes are time and
         * channel, and one is the channel when --channel is given, else time. */
        int which = kinds[a] ? kinds[a] == 'c' : lead == 2 ? a : (set[1] && !set[0] ? 1 : 0);
        if (lead == 1 && set[!which])
            return vv_error_set(err, VV_EINVAL, 0, "%s: the image has no %s axis (%s)", path,
                                which ? "time" : "channel", opt[!which]);
        uint64_t size = z->shape[a];
        if (!set[which] && size > 1)
            return vv_error_set(err, VV_EINVAL, 0, "%s: the image has %llu %s; pick one with %s",
                                path, (unsigned long long)size,
                                which ? "channels" : "time points", opt[which]);
        if (set[which] && want[which] >= size)
            return vv_error_set(err, VV_EINVAL, 0, "%s: %s %llu is past the end (0..%llu)", path,
                                opt[which], (unsigned long long)want[which],
                                (unsigned long long)size - 1);
        z->pick[a] = set[which] ? want[which] : 0;
    }
    /* The slab and a chunk's stored and decoded bytes (twice: blosc/zstd over gzip). */
    uint64_t height = z->sharded ? z->inner[n - 3] : z->chunk[n - 3];
    in->read_bytes = (in->dims[0] * in->dims[1] * height + 3 * cvox) * vv_type_size(in->type);
    return VV_OK;
bad:
    return err->code;
}

/* The stored key of a chunk (or shard) at grid coordinates c. */
static void chunk_path(const vv__zarr *z, const uint64_t *c, char *out, size_t cap)
{
    size_t l = (size_t)snprintf(out, cap, "%s/%s", z->dir, z->version == 3 && z->v3_default ? "c" : "");
    for (int k = 0; k < z->ndim && l < cap; k++) {
        int first = k == 0 && !(z->version == 3 && z->v3_default);
        l += (size_t)snprintf(out + l, cap - l, "%s%llu", first ? "" : (char[2]){z->sep, 0},
                              (unsigned long long)c[k]);
    }
}

static int grow(uint8_t **buf, size_t *cap, size_t need)
{
    if (*cap >= need)
        return 0;
    uint8_t *p = realloc(*buf, need);
    if (p == NULL)
        return -1;
    *buf = p;
    *cap = need;
    return 0;
}

/* blosc's own threads for a chunk: the ingest's reader thread decodes while the workers
 * compress, so decoding alone would bound the ingest on a few cores. */
static int blosc_threads(void)
{
    int n = vv_cpu_count();
    return n > 4 ? 4 : n;
}

/* Runs the bytes-to-bytes decoders of p on src (n bytes) and leaves the result in *out
 * (*out_n bytes; may be src itself or one of the two work buffers). */
static int b2b_decode(const pipeline *p, uint8_t *src, size_t n, size_t raw, uint8_t **out,
                      size_t *out_n, uint8_t **w1, size_t *c1, const char *what, vv_error *err)
{
    uint8_t *cur = src;
    size_t cn = n;
    for (int i = p->nb2b - 1; i >= 0; i--) {
        int kind = p->b2b[i];
        if (kind == B2B_CRC32C) {
            if (cn < 4)
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: shorter than its crc32c", what);
            uint32_t want = (uint32_t)cur[cn - 4] | (uint32_t)cur[cn - 3] << 8 |
                            (uint32_t)cur[cn - 2] << 16 | (uint32_t)cur[cn - 1] << 24;
            if (vv_crc32c(0, cur, cn - 4) != want)
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: crc32c mismatch", what);
            cn -= 4;
            continue;
        }
        /* Decompress into the work buffer that cur is not. */
        uint8_t **dst = w1;
        size_t *dcap = c1;
        uint8_t *tmp = NULL;
        size_t tcap = 0;
        if (cur == *w1) {
            dst = &tmp;
            dcap = &tcap;
        }
        size_t got = 0;
        if (kind == B2B_BLOSC) {
            size_t nbytes = 0, cbytes = 0, bsize = 0;
            if (cn < 16)
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: blosc header truncated", what);
            blosc_cbuffer_sizes(cur, &nbytes, &cbytes, &bsize);
            if (cbytes > cn)
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: blosc data is truncated (%zu of "
                                    "%zu compressed bytes)", what, cn, cbytes);
            if (nbytes != raw)
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: blosc data holds %zu bytes, the "
                                    "chunk %zu", what, nbytes, raw);
            if (grow(dst, dcap, nbytes ? nbytes : 1))
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            int d = blosc_decompress_ctx(cur, *dst, nbytes, blosc_threads());
            if (d < 0 || (size_t)d != nbytes) {
                free(tmp);
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: blosc payload does not decode",
                                    what);
            }
            got = nbytes;
        } else if (kind == B2B_ZSTD) {
            unsigned long long fs = ZSTD_getFrameContentSize(cur, cn);
            size_t want = fs == ZSTD_CONTENTSIZE_UNKNOWN ? raw : (size_t)fs;
            if (fs == ZSTD_CONTENTSIZE_ERROR || want > MAX_CHUNK_BYTES || want != raw)
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: zstd frame does not hold the "
                                    "chunk's %zu bytes", what, raw);
            if (grow(dst, dcap, want ? want : 1))
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            size_t d = ZSTD_decompress(*dst, want, cur, cn);
            if (ZSTD_isError(d) || d != want) {
                free(tmp);
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: zstd payload does not decode",
                                    what);
            }
            got = want;
        } else { /* gzip or zlib */
            if (grow(dst, dcap, raw ? raw : 1))
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            z_stream zs;
            memset(&zs, 0, sizeof zs);
            if (inflateInit2(&zs, kind == B2B_GZIP ? 16 + MAX_WBITS : MAX_WBITS) != Z_OK)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            zs.next_in = cur;
            zs.avail_in = (uInt)cn;
            zs.next_out = *dst;
            zs.avail_out = (uInt)raw;
            int zr = inflate(&zs, Z_FINISH);
            got = raw - zs.avail_out;
            inflateEnd(&zs);
            if (zr != Z_STREAM_END || got != raw) {
                free(tmp);
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: %s payload does not decode", what,
                                    kind == B2B_GZIP ? "gzip" : "zlib");
            }
        }
        if (tmp) { /* swap the temporary into w1's place */
            free(*w1);
            *w1 = tmp;
            *c1 = tcap;
        }
        cur = *w1;
        cn = got;
    }
    *out = cur;
    *out_n = cn;
    return VV_OK;
}

static uint64_t le64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--)
        v = v << 8 | p[i];
    return v;
}

/* Reads n bytes at off (n = UINT64_MAX: the whole file; *got its size); a file that does
 * not exist sets *missing. */
/* Reads n bytes at off of an open file into *buf. */
static int pread_all(int fd, const char *file, uint64_t off, uint64_t n, uint8_t **buf,
                     size_t *cap, vv_error *err)
{
    if (grow(buf, cap, n ? n : 1))
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    uint64_t got = 0;
    while (got < n) {
        ssize_t k = pread(fd, *buf + got, n - got, (off_t)(off + got));
        if (k <= 0)
            return k == 0 ? vv_error_set(err, VV_EIO, 0, "%s: file ends before byte %llu", file,
                                         (unsigned long long)(off + n))
                          : vv_error_set(err, VV_EIO, errno, "%s: read failed: %s", file,
                                         strerror(errno));
        got += (uint64_t)k;
    }
    return VV_OK;
}

/* Opens a chunk or shard file: -1 with *missing set when there is none (its fill value),
 * -1 with err set on another failure; *size receives its length. */
static int open_chunk(const char *file, int *missing, uint64_t *size, vv_error *err)
{
    *missing = 0;
    int fd = open(file, O_RDONLY);
    struct stat st;
    if (fd < 0) {
        if (errno == ENOENT)
            *missing = 1;
        else
            vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", file, strerror(errno));
        return -1;
    }
    if (fstat(fd, &st) != 0) {
        vv_error_set(err, VV_EIO, errno, "%s: %s", file, strerror(errno));
        close(fd);
        return -1;
    }
    *size = (uint64_t)st.st_size;
    return fd;
}


/* Copies a decoded chunk (C order over its stored axis order, host byte order after the
 * swap) into the slab: origin is the chunk's first element in array coordinates, cshape
 * its shape. */
static void place_chunk(vv__zarr *z, const vv_volume_info *in, const uint8_t *data,
                        const uint64_t *origin, const uint64_t *cshape)
{
    int n = z->ndim;
    size_t ts = vv_type_size(in->type);
    /* Strides of the stored layout, in elements, per array axis. */
    uint64_t stride[MAX_DIM], s = 1;
    for (int k = n - 1; k >= 0; k--) {
        stride[z->pipe.order[k]] = s;
        s *= cshape[z->pipe.order[k]];
    }
    uint64_t lo[3], hi[3]; /* x, y, z range inside the slab */
    for (int k = 0; k < 3; k++) {
        int a = n - 1 - k;
        lo[k] = origin[a];
        uint64_t end = origin[a] + cshape[a];
        uint64_t lim = k == 2 ? z->slab_z0 + z->slab_n : in->dims[k];
        hi[k] = end < lim ? end : lim;
    }
    if (lo[2] < z->slab_z0)
        lo[2] = z->slab_z0;
    uint64_t base = 0;
    for (int a = 0; a < n - 3; a++)
        base += (z->pick[a] - origin[a]) * stride[a];
    uint64_t sx = stride[n - 1], sy = stride[n - 2], sz = stride[n - 3];
    for (uint64_t zz = lo[2]; zz < hi[2]; zz++)
        for (uint64_t y = lo[1]; y < hi[1]; y++) {
            uint8_t *dst = z->slab + (((zz - z->slab_z0) * in->dims[1] + y) * in->dims[0] + lo[0]) * ts;
            uint64_t e = base + (zz - origin[n - 3]) * sz + (y - origin[n - 2]) * sy;
            if (sx == 1) {
                memcpy(dst, data + (e + 0) * ts, (hi[0] - lo[0]) * ts);
            } else {
                for (uint64_t x = lo[0]; x < hi[0]; x++)
                    memcpy(dst + (x - lo[0]) * ts, data + (e + (x - origin[n - 1]) * sx) * ts, ts);
            }
        }
}

static void fill_value(void *dst, vv_type t, double v, uint64_t count)
{
    size_t ts = vv_type_size(t);
    uint8_t one[8];
    switch (t) {
    case VV_TYPE_F32: {
        float f = (float)v;
        memcpy(one, &f, 4);
        break;
    }
    case VV_TYPE_F64:
        memcpy(one, &v, 8);
        break;
    default: {
        int64_t i = isfinite(v) ? (int64_t)v : 0;
        memcpy(one, &i, ts); /* little-endian host: the low bytes */
        break;
    }
    }
    uint8_t *p = dst;
    size_t zero = 1;
    for (size_t i = 0; i < ts; i++)
        zero &= one[i] == 0;
    if (zero || count == 0) {
        memset(p, 0, count * ts);
        return;
    }
    /* The value, then copies of what is filled so far, doubling. */
    memcpy(p, one, ts);
    for (uint64_t done = 1; done < count;) {
        uint64_t n = done < count - done ? done : count - done;
        memcpy(p + done * ts, p, n * ts);
        done += n;
    }
}

static void swap_elems(uint8_t *p, uint64_t count, size_t ts)
{
    for (uint64_t i = 0; i < count; i++, p += ts)
        for (size_t a = 0, b = ts - 1; a < b; a++, b--) {
            uint8_t t = p[a];
            p[a] = p[b];
            p[b] = t;
        }
}

/* Decodes one stored chunk (bytes src, n) of shape cshape at origin into the slab. */
static int decode_chunk(vv__zarr *z, const vv_volume_info *in, uint8_t *src, size_t n,
                        const uint64_t *origin, const uint64_t *cshape, const char *what,
                        vv_error *err)
{
    size_t ts = vv_type_size(in->type);
    uint64_t elems = 1;
    for (int k = 0; k < z->ndim; k++)
        elems *= cshape[k];
    size_t raw = (size_t)(elems * ts);
    uint8_t *data = NULL;
    size_t dn = 0;
    int rc = b2b_decode(&z->pipe, src, n, raw, &data, &dn, &z->dbuf, &z->dbuf_cap, what, err);
    if (rc != VV_OK)
        return rc;
    if (dn != raw)
        return vv_error_set(err, VV_ECORRUPT, 0, "%s: decodes to %zu bytes, the chunk holds %zu",
                            what, dn, raw);
    if (z->pipe.big && ts > 1)
        swap_elems(data, elems, ts);
    place_chunk(z, in, data, origin, cshape);
    return VV_OK;
}

/* Reads the slab of z-slices starting at z0 (one chunk height, or an inner chunk's in a
 * sharded array). */
static int load_slab(vv_reader *r, uint64_t z0, vv_error *err)
{
    vv__zarr *z = r->zarr;
    const vv_volume_info *in = &r->info;
    int n = z->ndim;
    size_t ts = vv_type_size(in->type);
    uint64_t ch = z->sharded ? z->inner[n - 3] : z->chunk[n - 3];
    z->slab_z0 = z0 / ch * ch;
    z->slab_n = z->slab_z0 + ch <= in->dims[2] ? ch : in->dims[2] - z->slab_z0;
    uint64_t need = in->dims[0] * in->dims[1] * z->slab_n * ts;
    if (need > MAX_SLAB_BYTES)
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: a row of chunks holds %llu slices of "
                            "%llux%llu voxels, over 1 GiB (rechunk with fewer slices a chunk)",
                            z->dir, (unsigned long long)z->slab_n,
                            (unsigned long long)in->dims[0], (unsigned long long)in->dims[1]);
    if (grow(&z->slab, (size_t *)&z->slab_cap, need))
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for a %llu-slice slab",
                            (unsigned long long)z->slab_n);
    fill_value(z->slab, in->type, z->fill, need / ts);
    /* The grid coordinates of the chunks (or shards) that hold the slab. */
    uint64_t c[MAX_DIM];
    for (int a = 0; a < n - 3; a++)
        c[a] = z->pick[a] / z->chunk[a];
    c[n - 3] = z->slab_z0 / z->chunk[n - 3];
    uint64_t ny = (in->dims[1] + z->chunk[n - 2] - 1) / z->chunk[n - 2];
    uint64_t nx = (in->dims[0] + z->chunk[n - 1] - 1) / z->chunk[n - 1];
    for (uint64_t cy = 0; cy < ny; cy++)
        for (uint64_t cx = 0; cx < nx; cx++) {
            c[n - 2] = cy;
            c[n - 1] = cx;
            char file[4400];
            chunk_path(z, c, file, sizeof file);
            uint64_t origin[MAX_DIM];
            for (int k = 0; k < n; k++)
                origin[k] = c[k] * z->chunk[k];
            int missing, rc;
            if (!z->sharded) {
                uint64_t len = 0;
                int fd = open_chunk(file, &missing, &len, err);
                if (fd < 0) {
                    if (missing)
                        continue;
                    return err->code;
                }
                rc = len > MAX_CHUNK_BYTES * 2
                         ? vv_error_set(err, VV_EFORMAT, 0, "%s: a chunk file of over 512 MiB", file)
                         : pread_all(fd, file, 0, len, &z->cbuf, &z->cbuf_cap, err);
                close(fd);
                if (rc == VV_OK)
                    rc = decode_chunk(z, in, z->cbuf, (size_t)len, origin, z->chunk, file, err);
                if (rc != VV_OK)
                    return rc;
                continue;
            }
            /* A shard: its index of (offset, nbytes) per inner chunk, little-endian u64s,
             * then the inner chunks of this slab. */
            uint64_t per[MAX_DIM], count = 1;
            for (int k = 0; k < n; k++) {
                per[k] = z->chunk[k] / z->inner[k];
                count *= per[k];
            }
            uint64_t fsize = 0;
            int fd = open_chunk(file, &missing, &fsize, err);
            if (fd < 0) {
                if (missing)
                    continue; /* a missing shard: the fill value */
                return err->code;
            }
            int crc = z->ipipe.nb2b == 1 && z->ipipe.b2b[0] == B2B_CRC32C;
            if (z->ipipe.nb2b > (crc ? 1 : 0)) {
                close(fd);
                return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: index codecs other than bytes "
                                    "and crc32c", file);
            }
            uint64_t ib = count * 16 + (crc ? 4 : 0);
            if (fsize < ib) {
                close(fd);
                return vv_error_set(err, VV_ECORRUPT, 0, "%s: shorter than its index (%llu bytes)",
                                    file, (unsigned long long)ib);
            }
            uint64_t ioff = z->index_at_start ? 0 : fsize - ib;
            uint8_t *index = NULL;
            size_t icap = 0;
            rc = pread_all(fd, file, ioff, ib, &index, &icap, err);
            if (rc == VV_OK && crc) {
                uint32_t want = (uint32_t)index[ib - 4] | (uint32_t)index[ib - 3] << 8 |
                                (uint32_t)index[ib - 2] << 16 | (uint32_t)index[ib - 1] << 24;
                if (vv_crc32c(0, index, ib - 4) != want)
                    rc = vv_error_set(err, VV_ECORRUPT, 0, "%s: the shard index's crc32c does "
                                      "not match", file);
            }
            /* Inner chunks whose z range is the slab's. */
            uint64_t iz = (z->slab_z0 - origin[n - 3]) / z->inner[n - 3];
            uint64_t ic[MAX_DIM];
            for (uint64_t k = 0; rc == VV_OK && k < count; k++) {
                uint64_t rem = k;
                for (int a = n - 1; a >= 0; a--) {
                    ic[a] = rem % per[a];
                    rem /= per[a];
                }
                int keep = ic[n - 3] == iz;
                for (int a = 0; a < n - 3; a++)
                    keep &= origin[a] + ic[a] * z->inner[a] <= z->pick[a] &&
                            z->pick[a] < origin[a] + (ic[a] + 1) * z->inner[a];
                if (!keep)
                    continue;
                uint64_t off = le64(index + 16 * k), nb = le64(index + 16 * k + 8);
                if (off == UINT64_MAX && nb == UINT64_MAX)
                    continue; /* an empty inner chunk: the fill value */
                if (off > fsize || nb > fsize - off) {
                    rc = vv_error_set(err, VV_ECORRUPT, 0, "%s: inner chunk %llu lies outside "
                                      "the shard", file, (unsigned long long)k);
                    break;
                }
                uint64_t io[MAX_DIM];
                for (int a = 0; a < n; a++)
                    io[a] = origin[a] + ic[a] * z->inner[a];
                rc = pread_all(fd, file, off, nb, &z->cbuf, &z->cbuf_cap, err);
                if (rc == VV_OK) {
                    char what[4500];
                    snprintf(what, sizeof what, "%s: inner chunk %llu", file,
                             (unsigned long long)k);
                    rc = decode_chunk(z, in, z->cbuf, (size_t)nb, io, z->inner, what, err);
                }
            }
            close(fd);
            free(index);
            if (rc != VV_OK)
                return rc;
        }
    return VV_OK;
}

int vv__zarr_read(vv_reader *r, void *buf, uint64_t n, vv_error *err)
{
    vv__zarr *z = r->zarr;
    size_t slice = r->info.dims[0] * r->info.dims[1] * vv_type_size(r->info.type);
    uint8_t *out = buf;
    for (uint64_t i = 0; i < n; i++) {
        uint64_t zz = z->next_z;
        if (z->slab_n == 0 || zz < z->slab_z0 || zz >= z->slab_z0 + z->slab_n) {
            int rc = load_slab(r, zz, err);
            if (rc != VV_OK)
                return rc;
        }
        memcpy(out + i * slice, z->slab + (zz - z->slab_z0) * slice, slice);
        z->next_z++;
    }
    return VV_OK;
}

void vv__zarr_rewind(vv_reader *r)
{
    if (r->zarr) {
        r->zarr->next_z = 0;
    }
}

void vv__zarr_close(vv_reader *r)
{
    vv__zarr *z = r->zarr;
    if (z == NULL)
        return;
    free(z->dir);
    free(z->slab);
    free(z->cbuf);
    free(z->dbuf);
    free(z);
    r->zarr = NULL;
}
