/* OME-Zarr export: every level of the scalar channel as a multiscale image and the label
 * channels as image-label groups (labels/label, labels/label2), values in the input's type,
 * the placement as coordinate transformations (scale and translation per level; the whole
 * index-to-world matrix also under the attributes' "volvault" entry, which OME cannot hold
 * when the axes are oblique). Zarr v2 (OME-Zarr 0.4): chunks of C^3 compressed with blosc
 * (lz4, byte shuffle). Zarr v3 (0.5): shards of C x 8C x 8C (z, y, x) holding chunks of C^3,
 * each bytes + blosc, the index bytes + crc32c at the end. Each thread reads its chunks'
 * boxes from the store and compresses them (bounded memory: a few chunks a thread); the
 * folder is written as OUT.partial and renamed when complete. */
#define _GNU_SOURCE
#include "preprocess_private.h"

#include <blosc.h>
#include <errno.h>
#include <ftw.h>
#include <jansson.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define SHARD_XY 8 /* chunks per shard along y and x (v3) */

void vv_values_to_source(const vv_channel_info *ci, const void *in, void *out, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        double st = ci->type == VV_TYPE_U8    ? ((const uint8_t *)in)[i]
                    : ci->type == VV_TYPE_U16 ? ((const uint16_t *)in)[i]
                                              : ((const uint32_t *)in)[i];
        double v = st * ci->scale + ci->offset;
        switch (ci->value_type != VV_TYPE_UNKNOWN ? ci->value_type : ci->source_type) {
        case VV_TYPE_U8:
            ((uint8_t *)out)[i] = (uint8_t)lround(v);
            break;
        case VV_TYPE_I8:
            ((int8_t *)out)[i] = (int8_t)lround(v);
            break;
        case VV_TYPE_U16:
            ((uint16_t *)out)[i] = (uint16_t)lround(v);
            break;
        case VV_TYPE_I16:
            ((int16_t *)out)[i] = (int16_t)lround(v);
            break;
        case VV_TYPE_U32:
            ((uint32_t *)out)[i] = (uint32_t)llround(v);
            break;
        case VV_TYPE_I32:
            ((int32_t *)out)[i] = (int32_t)llround(v);
            break;
        case VV_TYPE_F32:
            ((float *)out)[i] = (float)v;
            break;
        default:
            ((double *)out)[i] = v;
            break;
        }
    }
}

typedef struct zx {
    vv_store *s;
    const vv_zarr_export_desc *d;
    const vv_store_meta *m;
    char *root; /* OUT.partial */
    uint32_t C;
    uint64_t done, total;
    vv_error *err;
} zx;

static int mkdirs(const char *path, vv_error *err)
{
    char p[4400];
    snprintf(p, sizeof p, "%s", path);
    for (char *q = p + 1; *q; q++)
        if (*q == '/') {
            *q = '\0';
            if (mkdir(p, 0755) != 0 && errno != EEXIST)
                return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", p,
                                    strerror(errno));
            *q = '/';
        }
    if (mkdir(p, 0755) != 0 && errno != EEXIST)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", p, strerror(errno));
    return VV_OK;
}

static int put_file(const char *path, const void *data, size_t n, vv_error *err)
{
    FILE *f = fopen(path, "wb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", path, strerror(errno));
    size_t w = fwrite(data, 1, n, f);
    int bad = w != n || fclose(f) != 0;
    if (bad)
        return vv_error_set(err, errno == ENOSPC ? VV_EIO : VV_EIO, errno, "%s: write failed: %s",
                            path, strerror(errno));
    return VV_OK;
}

static int put_json(const char *dir, const char *name, json_t *j, vv_error *err)
{
    char p[4400];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    char *text = json_dumps(j, JSON_INDENT(2));
    json_decref(j);
    if (text == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = put_file(p, text, strlen(text), err);
    free(text);
    return rc;
}

/* The multiscales entry of one channel: axes z, y, x and per level its scale and the
 * translation of its voxel 0's centre (the diagonal of the store's transform). */
static json_t *multiscales(const zx *x, int channel, const char *name)
{
    const vv_store_meta *m = x->m;
    const vv_transform *t = &m->world;
    json_t *axes = json_array();
    const char *unit = vv__ome_unit(m->unit);
    for (int k = 2; k >= 0; k--) {
        json_t *a = json_pack("{s:s,s:s}", "name", (const char *[]){"x", "y", "z"}[k], "type",
                              "space");
        if (unit)
            json_object_set_new(a, "unit", json_string(unit));
        json_array_append_new(axes, a);
    }
    json_t *dsets = json_array();
    for (int l = 0; l < m->ch[channel].levels; l++) {
        double f = ldexp(1.0, l), sc[3], tr[3];
        for (int k = 0; k < 3; k++) {
            sc[k] = m->spacing[k] * f;
            tr[k] = t->m[4 * k + 3] + t->m[5 * k] * (f - 1) / 2;
        }
        char path[16];
        snprintf(path, sizeof path, "%d", l);
        json_array_append_new(
            dsets, json_pack("{s:s,s:[{s:s,s:[fff]},{s:s,s:[fff]}]}", "path", path,
                             "coordinateTransformations", "type", "scale", "scale", sc[2], sc[1],
                             sc[0], "type", "translation", "translation", tr[2], tr[1], tr[0]));
    }
    json_t *ms = json_pack("{s:s,s:o,s:o}", "name", name, "axes", axes, "datasets", dsets);
    if (x->d->version == 2)
        json_object_set_new(ms, "version", json_string("0.4"));
    return json_pack("[o]", ms);
}

/* The attributes of an image group (scalar) or an image-label group (a label channel). */
static json_t *attributes(const zx *x, int channel)
{
    const vv_store_meta *m = x->m;
    json_t *a = json_object();
    json_object_set_new(a, "multiscales", multiscales(x, channel, vv_channel_name(channel)));
    if (channel != VV_CH_SCALAR) {
        json_t *colors = json_array();
        for (size_t i = 0; i < m->label_count; i++) {
            const vv_label *lb = &m->labels[i];
            if (lb->has_rgb)
                json_array_append_new(colors, json_pack("{s:I,s:[iiii]}", "label-value",
                                                        (json_int_t)lb->id, "rgba", lb->rgb[0],
                                                        lb->rgb[1], lb->rgb[2], 255));
        }
        json_t *il = json_pack("{s:o,s:{s:s}}", "colors", colors, "source", "image", "../../");
        if (x->d->version == 2)
            json_object_set_new(il, "version", json_string("0.4"));
        json_object_set_new(a, "image-label", il);
    }
    json_object_set_new(a, "volvault", json_pack("{s:o,s:s}", "world", vv_transform_json(&m->world),
                                                 "unit", m->unit));
    if (x->d->version == 3) {
        json_object_set_new(a, "version", json_string("0.5"));
        return json_pack("{s:o}", "ome", a);
    }
    return a;
}

static json_t *blosc_v3(size_t ts)
{
    return json_pack("{s:s,s:{s:s,s:i,s:s,s:i,s:i}}", "name", "blosc", "configuration", "cname",
                     "lz4", "clevel", 5, "shuffle", ts > 1 ? "shuffle" : "noshuffle", "typesize",
                     (int)ts, "blocksize", 0);
}

static json_t *array_meta(const zx *x, const uint64_t dims[3], vv_type t)
{
    uint64_t C = x->C;
    size_t ts = vv_type_size(t);
    char v2_dtype[8]; /* numpy's: little-endian, or '|' for bytes */
    snprintf(v2_dtype, sizeof v2_dtype, "%c%s", ts == 1 ? '|' : '<', vv__zarr_type_name(t, 2));
    if (x->d->version == 2)
        return json_pack("{s:i,s:[III],s:[III],s:s,s:{s:s,s:s,s:i,s:i,s:i},s:i,s:s,s:n,s:s}",
                         "zarr_format", 2, "shape", (json_int_t)dims[2], (json_int_t)dims[1],
                         (json_int_t)dims[0], "chunks", (json_int_t)C, (json_int_t)C,
                         (json_int_t)C, "dtype", v2_dtype, "compressor", "id", "blosc",
                         "cname", "lz4", "clevel", 5, "shuffle", ts > 1 ? 1 : 0, "blocksize", 0,
                         "fill_value", 0, "order", "C", "filters", "dimension_separator", "/");
    json_t *inner = json_pack("[{s:s,s:{s:s}},o]", "name", "bytes", "configuration", "endian",
                              "little", blosc_v3(ts));
    json_t *index = json_pack("[{s:s,s:{s:s}},{s:s}]", "name", "bytes", "configuration",
                              "endian", "little", "name", "crc32c");
    json_t *shard = json_pack("{s:s,s:{s:[III],s:o,s:o,s:s}}", "name", "sharding_indexed",
                              "configuration", "chunk_shape", (json_int_t)C, (json_int_t)C,
                              (json_int_t)C, "codecs", inner, "index_codecs", index,
                              "index_location", "end");
    return json_pack("{s:i,s:s,s:[III],s:s,s:{s:s,s:{s:[III]}},s:{s:s,s:{s:s}},s:i,s:[o],"
                     "s:[sss]}",
                     "zarr_format", 3, "node_type", "array", "shape", (json_int_t)dims[2],
                     (json_int_t)dims[1], (json_int_t)dims[0], "data_type", vv__zarr_type_name(t, 3),
                     "chunk_grid", "name", "regular", "configuration", "chunk_shape",
                     (json_int_t)C, (json_int_t)(C * SHARD_XY), (json_int_t)(C * SHARD_XY),
                     "chunk_key_encoding", "name", "default", "configuration", "separator", "/",
                     "fill_value", 0, "codecs", shard, "dimension_names", "z", "y", "x");
}

static int group(const zx *x, const char *dir, json_t *attrs, vv_error *err)
{
    int rc = mkdirs(dir, err);
    if (rc != VV_OK) {
        json_decref(attrs);
        return rc;
    }
    if (x->d->version == 2) {
        rc = put_json(dir, ".zgroup", json_pack("{s:i}", "zarr_format", 2), err);
        if (rc == VV_OK)
            rc = put_json(dir, ".zattrs", attrs, err);
        else
            json_decref(attrs);
        return rc;
    }
    return put_json(dir, "zarr.json",
                    json_pack("{s:i,s:s,s:o}", "zarr_format", 3, "node_type", "group",
                              "attributes", attrs),
                    err);
}

static void le64_put(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 8; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

/* One chunk row of a level, shared by the threads that compress it: v2 chunks or v3 shards
 * are numbered and each thread takes every T-th. */
typedef struct row_job {
    const zx *x;
    const char *dir;
    int channel, level;
    const vv_channel_info *ci;
    int convert;
    const uint64_t *dims;
    uint64_t z0, nz, zi, nx, ny, sx, sy;
    size_t sts, ts, cap;
    int nthreads;
} row_job;

typedef struct row_worker {
    const row_job *j;
    int index;
    uint8_t *box, *conv;          /* the chunk's voxels as stored, and in the output type */
    uint8_t *chunk, *enc, *shard; /* the padded chunk, its encoding, a shard (v3) */
    int rc;
    vv_error err;
} row_worker;

/* Reads the chunk at (x0, y0) of the row from the store (each thread its own chunks: the
 * store's decoding runs on every thread), pads it with 0 past the level's edge and
 * compresses it with blosc into out. */
static int chunk_encode(row_worker *w, uint64_t x0, uint64_t y0, uint8_t *out, size_t *len)
{
    const row_job *j = w->j;
    uint32_t C = j->x->C;
    size_t ts = j->ts, raw = (size_t)C * C * C * ts;
    uint64_t wx = x0 + C <= j->dims[0] ? C : j->dims[0] - x0;
    uint64_t wy = y0 + C <= j->dims[1] ? C : j->dims[1] - y0;
    uint64_t lo[3] = {x0, y0, j->z0}, hi[3] = {x0 + wx, y0 + wy, j->z0 + j->nz};
    int rc = vv_store_region_read(j->x->s, j->channel, j->level, lo, hi, w->box, &w->err);
    if (rc != VV_OK)
        return rc;
    const uint8_t *src = w->box;
    if (j->convert) {
        vv_values_to_source(j->ci, w->box, w->conv, (size_t)(wx * wy * j->nz));
        src = w->conv;
    }
    memset(w->chunk, 0, raw);
    for (uint64_t z = 0; z < j->nz; z++)
        for (uint64_t y = 0; y < wy; y++)
            memcpy(w->chunk + ((z * C + y) * C) * ts, src + ((z * wy + y) * wx) * ts, wx * ts);
    int n = blosc_compress_ctx(5, ts > 1 ? BLOSC_SHUFFLE : BLOSC_NOSHUFFLE, ts, raw, w->chunk,
                               out, j->cap, "lz4", 0, 1);
    if (n <= 0)
        return vv_error_set(&w->err, VV_ECODEC, 0, "blosc compression failed (%d)", n);
    *len = (size_t)n;
    return VV_OK;
}

static void *row_main(void *arg)
{
    row_worker *w = arg;
    const row_job *j = w->j;
    uint32_t C = j->x->C;
    char path[4600];
    w->rc = VV_OK;
    if (j->x->d->version == 2) {
        for (uint64_t u = (uint64_t)w->index; w->rc == VV_OK && u < j->nx * j->ny;
             u += (uint64_t)j->nthreads) {
            uint64_t yi = u / j->nx, xi = u % j->nx;
            size_t len;
            w->rc = chunk_encode(w, xi * C, yi * C, w->enc, &len);
            if (w->rc == VV_OK) {
                snprintf(path, sizeof path, "%s/%llu/%llu", j->dir, (unsigned long long)j->zi,
                         (unsigned long long)yi);
                w->rc = mkdirs(path, &w->err);
            }
            if (w->rc == VV_OK) {
                size_t l = strlen(path);
                snprintf(path + l, sizeof path - l, "/%llu", (unsigned long long)xi);
                w->rc = put_file(path, w->enc, len, &w->err);
            }
        }
        return NULL;
    }
    for (uint64_t u = (uint64_t)w->index; w->rc == VV_OK && u < j->sx * j->sy;
         u += (uint64_t)j->nthreads) {
        uint64_t syi = u / j->sx, sxi = u % j->sx;
        size_t used = 0, ib = SHARD_XY * SHARD_XY * 16;
        uint8_t index[SHARD_XY * SHARD_XY * 16 + 4];
        for (int k = 0; w->rc == VV_OK && k < SHARD_XY * SHARD_XY; k++) {
            uint64_t yi = syi * SHARD_XY + (uint64_t)k / SHARD_XY;
            uint64_t xi = sxi * SHARD_XY + (uint64_t)k % SHARD_XY;
            if (yi >= j->ny || xi >= j->nx) { /* past the array: an empty chunk */
                le64_put(index + 16 * k, UINT64_MAX);
                le64_put(index + 16 * k + 8, UINT64_MAX);
                continue;
            }
            size_t len;
            w->rc = chunk_encode(w, xi * C, yi * C, w->shard + used, &len);
            le64_put(index + 16 * k, used);
            le64_put(index + 16 * k + 8, len);
            used += len;
        }
        if (w->rc != VV_OK)
            break;
        uint32_t crc = vv_crc32c(0, index, ib);
        for (int i = 0; i < 4; i++)
            index[ib + i] = (uint8_t)(crc >> (8 * i));
        memcpy(w->shard + used, index, ib + 4);
        snprintf(path, sizeof path, "%s/c/%llu/%llu", j->dir, (unsigned long long)j->zi,
                 (unsigned long long)syi);
        w->rc = mkdirs(path, &w->err);
        if (w->rc == VV_OK) {
            size_t l = strlen(path);
            snprintf(path + l, sizeof path - l, "/%llu", (unsigned long long)sxi);
            w->rc = put_file(path, w->shard, used + ib + 4, &w->err);
        }
    }
    return NULL;
}

#define MAX_THREADS 8

/* Writes one level of one channel: the array's metadata, then chunk rows of C slices, each
 * compressed by up to one thread a CPU. */
static int write_level(zx *x, int channel, int level, const char *dir)
{
    const vv_store_meta *m = x->m;
    const vv_channel_info *ci = &m->ch[channel];
    const vv_level_info *li = &ci->level[level];
    vv_type ot = ci->value_type != VV_TYPE_UNKNOWN   ? ci->value_type
                 : ci->source_type != VV_TYPE_UNKNOWN ? ci->source_type
                                                      : ci->type;
    int convert = ot != ci->type;
    size_t sts = vv_type_size(ci->type), ts = vv_type_size(ot);
    const uint64_t *dims = li->dims;
    uint32_t C = x->C;
    int rc = mkdirs(dir, x->err);
    if (rc == VV_OK)
        rc = put_json(dir, x->d->version == 2 ? ".zarray" : "zarr.json",
                      array_meta(x, dims, ot), x->err);
    if (rc != VV_OK)
        return rc;
    size_t slice = (size_t)(dims[0] * dims[1]);
    size_t raw = (size_t)C * C * C * ts, cap = raw + BLOSC_MAX_OVERHEAD;
    row_job job = {.x = x, .dir = dir, .channel = channel, .level = level, .ci = ci,
                   .convert = convert, .dims = dims, .sts = sts, .ts = ts, .cap = cap};
    job.nx = (dims[0] + C - 1) / C;
    job.ny = (dims[1] + C - 1) / C;
    job.sx = (job.nx + SHARD_XY - 1) / SHARD_XY;
    job.sy = (job.ny + SHARD_XY - 1) / SHARD_XY;
    uint64_t units = x->d->version == 2 ? job.nx * job.ny : job.sx * job.sy;
    int nt = vv_cpu_count();
    nt = nt > MAX_THREADS ? MAX_THREADS : nt;
    job.nthreads = (uint64_t)nt > units ? (int)units : nt;
    if (job.nthreads < 1)
        job.nthreads = 1;
    /* v3: a shard's inner chunks, back to back, and its index, per thread. */
    size_t scap = x->d->version == 3
                      ? (size_t)SHARD_XY * SHARD_XY * cap + SHARD_XY * SHARD_XY * 16 + 4
                      : 0;
    row_worker w[MAX_THREADS];
    memset(w, 0, sizeof w);
    int ok = 1;
    for (int t = 0; t < job.nthreads; t++) {
        w[t].j = &job;
        w[t].index = t;
        w[t].box = malloc((size_t)C * C * C * sts);
        w[t].conv = convert ? malloc(raw) : NULL;
        w[t].chunk = malloc(raw);
        w[t].enc = malloc(cap);
        w[t].shard = scap ? malloc(scap) : NULL;
        ok &= w[t].box != NULL && (!convert || w[t].conv != NULL) && w[t].chunk != NULL &&
              w[t].enc != NULL && (!scap || w[t].shard != NULL);
    }
    if (!ok)
        rc = vv_error_set(x->err, VV_ENOMEM, 0, "out of memory for %d chunk buffers of %u^3",
                          job.nthreads, C);
    for (uint64_t z0 = 0, zi = 0; rc == VV_OK && z0 < dims[2]; z0 += C, zi++) {
        job.z0 = z0;
        job.nz = z0 + C <= dims[2] ? C : dims[2] - z0;
        job.zi = zi;
        pthread_t th[MAX_THREADS];
        int started = 0;
        for (int t = 1; t < job.nthreads; t++)
            if (pthread_create(&th[t], NULL, row_main, &w[t]) == 0)
                started = t;
            else
                break;
        /* This thread takes its share, and the shares of threads that did not start. */
        row_main(&w[0]);
        for (int t = started + 1; t < job.nthreads && w[0].rc == VV_OK; t++)
            row_main(&w[t]);
        for (int t = 1; t <= started; t++)
            pthread_join(th[t], NULL);
        for (int t = 0; t < job.nthreads && rc == VV_OK; t++)
            if (w[t].rc != VV_OK) {
                rc = w[t].rc;
                *x->err = w[t].err;
            }
        x->done += slice * job.nz;
        if (rc == VV_OK && x->d->progress)
            x->d->progress(x->d->ctx, x->done, x->total);
    }
    for (int t = 0; t < job.nthreads; t++) {
        free(w[t].box);
        free(w[t].conv);
        free(w[t].chunk);
        free(w[t].enc);
        free(w[t].shard);
    }
    return rc;
}

static int rm_entry(const char *path, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path);
}

int vv_zarr_export(vv_store *s, const vv_zarr_export_desc *d, vv_error *err)
{
    if (d->version != 2 && d->version != 3)
        return vv_error_set(err, VV_EINVAL, 0, "OME-Zarr export writes Zarr 2 or 3, not %d",
                            d->version);
    struct stat st;
    if (!d->force && stat(d->out, &st) == 0)
        return vv_error_set(err, VV_EEXIST, 0, "%s already exists (use --force)", d->out);
    zx x = {.s = s, .d = d, .m = vv_store_meta_get(s), .C = d->chunk ? d->chunk : 32, .err = err};
    if (x.C < 8 || x.C > 512)
        return vv_error_set(err, VV_EINVAL, 0, "chunk edge %u is outside 8..512", x.C);
    size_t n = strlen(d->out) + 16;
    x.root = malloc(n);
    if (x.root == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    snprintf(x.root, n, "%s.partial", d->out);
    nftw(x.root, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
    static const int chans[3] = {VV_CH_SCALAR, VV_CH_LABEL, VV_CH_LABEL2};
    for (int c = 0; c < 3; c++) {
        const vv_channel_info *ci = &x.m->ch[chans[c]];
        for (int l = 0; ci->present && l < ci->levels; l++)
            x.total += ci->level[l].dims[0] * ci->level[l].dims[1] * ci->level[l].dims[2];
    }
    int rc = group(&x, x.root, attributes(&x, VV_CH_SCALAR), err);
    int nlab = x.m->ch[VV_CH_LABEL].present + x.m->ch[VV_CH_LABEL2].present;
    char dir[4500];
    if (rc == VV_OK && nlab) {
        json_t *names = json_array();
        for (int c = 1; c < 3; c++)
            if (x.m->ch[chans[c]].present)
                json_array_append_new(names, json_string(vv_channel_name(chans[c])));
        json_t *la = json_pack("{s:o}", "labels", names);
        if (d->version == 3) {
            json_object_set_new(la, "version", json_string("0.5"));
            la = json_pack("{s:o}", "ome", la);
        }
        snprintf(dir, sizeof dir, "%s/labels", x.root);
        rc = group(&x, dir, la, err);
    }
    for (int c = 0; rc == VV_OK && c < 3; c++) {
        const vv_channel_info *ci = &x.m->ch[chans[c]];
        if (!ci->present)
            continue;
        char base[4500];
        if (c == 0)
            snprintf(base, sizeof base, "%s", x.root);
        else
            snprintf(base, sizeof base, "%s/labels/%s", x.root, vv_channel_name(chans[c]));
        if (c > 0)
            rc = group(&x, base, attributes(&x, chans[c]), err);
        for (int l = 0; rc == VV_OK && l < ci->levels; l++) {
            snprintf(dir, sizeof dir, "%.4400s/%d", base, l);
            rc = write_level(&x, chans[c], l, dir);
        }
    }
    /* Into place: an existing OUT (with force) moves aside first and goes once the new one
     * is there. */
    char old[4600] = "";
    if (rc == VV_OK && stat(d->out, &st) == 0) {
        snprintf(old, sizeof old, "%s.old-%ld", d->out, (long)getpid());
        if (rename(d->out, old) != 0)
            rc = vv_error_set(err, VV_EIO, errno, "%s: cannot move aside: %s", d->out,
                              strerror(errno));
    }
    if (rc == VV_OK && rename(x.root, d->out) != 0) {
        rc = vv_error_set(err, VV_EIO, errno, "%s: cannot rename into place: %s", d->out,
                          strerror(errno));
        if (old[0])
            rename(old, d->out);
        old[0] = '\0';
    }
    if (old[0])
        nftw(old, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
    if (rc != VV_OK)
        nftw(x.root, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
    free(x.root);
    return rc;
}
