/* TIFF stacks through libtiff: a folder of 2D slices, a glob, or one multi-page file, classic
 * or BigTIFF, in strips or tiles, any compression libtiff decodes. One grey sample per pixel:
 * 8-, 16- and 32-bit integers (unsigned or signed), 16-, 32- and 64-bit floats (16-bit ones
 * read as 32-bit floats). */
#define _GNU_SOURCE
#include "preprocess_private.h"

#include <dirent.h>
#include <glob.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <tiffio.h>

struct vv__tiff_stack {
    char **files;
    size_t nfiles;
    int multipage; /* one file, one page per slice */
    TIFF *tif;     /* open multi-page file */
    uint64_t dir;  /* its current page */
    uint8_t *tmp;  /* a row or tile as stored */
    size_t tmp_cap;
};

/* How a page stores its pixels. */
typedef struct page {
    uint32_t w, h;
    vv_type type;  /* as delivered */
    int half;      /* 16-bit floats, widened to 32-bit */
    size_t fsize;  /* bytes per stored sample */
    int tiled;
    uint32_t tw, th;
} page;

/* libtiff reports through handlers; keep the last message for our own error line. */
static __thread char tiff_msg[256];

static void tiff_handler(const char *module, const char *fmt, va_list ap)
{
    (void)module;
    vsnprintf(tiff_msg, sizeof tiff_msg, fmt, ap);
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

static int is_tiff_name(const char *n)
{
    size_t l = strlen(n);
    return (l > 4 && strcasecmp(n + l - 4, ".tif") == 0) ||
           (l > 5 && strcasecmp(n + l - 5, ".tiff") == 0);
}

static int list_files(vv__tiff_stack *t, const char *path, vv_error *err)
{
    DIR *dir = opendir(path);
    if (dir) {
        struct dirent *e;
        size_t cap = 0;
        while ((e = readdir(dir)) != NULL) {
            if (e->d_name[0] == '.' || !is_tiff_name(e->d_name))
                continue;
            if (t->nfiles == cap) {
                cap = cap ? cap * 2 : 256;
                char **nf = realloc(t->files, cap * sizeof *nf);
                if (nf == NULL) {
                    closedir(dir);
                    return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                }
                t->files = nf;
            }
            if (asprintf(&t->files[t->nfiles], "%s/%s", path, e->d_name) < 0) {
                closedir(dir);
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            }
            t->nfiles++;
        }
        closedir(dir);
    } else if (strpbrk(path, "*?[")) {
        glob_t g;
        if (glob(path, 0, NULL, &g) == 0) {
            t->files = calloc(g.gl_pathc, sizeof *t->files);
            for (size_t i = 0; t->files && i < g.gl_pathc; i++)
                t->files[t->nfiles++] = strdup(g.gl_pathv[i]);
        }
        globfree(&g);
    } else {
        t->files = calloc(1, sizeof *t->files);
        if (t->files) {
            t->files[0] = strdup(path);
            t->nfiles = 1;
            t->multipage = 1;
        }
    }
    if (t->nfiles == 0)
        return vv_error_set(err, VV_ENOTFOUND, 0, "%s: no TIFF slices found", path);
    /* Names sort in slice order when numbered with leading zeros, the usual export. */
    qsort(t->files, t->nfiles, sizeof *t->files, cmp_str);
    return VV_OK;
}

static int page_info(TIFF *tif, const char *name, page *pg, vv_error *err)
{
    uint16_t bps = 0, spp = 1, fmt = SAMPLEFORMAT_UINT;
    memset(pg, 0, sizeof *pg);
    TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &pg->w);
    TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &pg->h);
    TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bps);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &spp);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &fmt);
    vv_type t = VV_TYPE_UNKNOWN;
    if (spp == 1 && fmt == SAMPLEFORMAT_UINT)
        t = bps == 8    ? VV_TYPE_U8
            : bps == 16 ? VV_TYPE_U16
            : bps == 32 ? VV_TYPE_U32
            : bps == 64 ? VV_TYPE_U64
                        : t;
    else if (spp == 1 && fmt == SAMPLEFORMAT_INT)
        t = bps == 8    ? VV_TYPE_I8
            : bps == 16 ? VV_TYPE_I16
            : bps == 32 ? VV_TYPE_I32
            : bps == 64 ? VV_TYPE_I64
                        : t;
    else if (spp == 1 && fmt == SAMPLEFORMAT_IEEEFP)
        t = bps == 16 || bps == 32 ? VV_TYPE_F32 : bps == 64 ? VV_TYPE_F64 : t;
    if (t == VV_TYPE_UNKNOWN)
        return vv_error_set(err, VV_EUNSUPPORTED, 0,
                            "%s: %u samples of %u bits per pixel, sample format %u (only one "
                            "grey sample: 8/16/32/64-bit integers, 16/32/64-bit floats)",
                            name, spp, bps, fmt);
    pg->type = t;
    pg->half = fmt == SAMPLEFORMAT_IEEEFP && bps == 16;
    pg->fsize = bps / 8;
    pg->tiled = TIFFIsTiled(tif);
    if (pg->tiled) {
        TIFFGetField(tif, TIFFTAG_TILEWIDTH, &pg->tw);
        TIFFGetField(tif, TIFFTAG_TILELENGTH, &pg->th);
        if (pg->tw == 0 || pg->th == 0 || (uint64_t)pg->tw * pg->th > (1u << 26))
            return vv_error_set(err, VV_EFORMAT, 0, "%s: tiles of %ux%u pixels", name, pg->tw,
                                pg->th);
    }
    return VV_OK;
}

/* IEEE 754 binary16 to binary32. */
static float half_to_float(uint16_t h)
{
    uint32_t sign = (uint32_t)(h & 0x8000u) << 16, e = (h >> 10) & 31, m = h & 1023u, bits;
    if (e == 0) {
        if (m == 0) {
            bits = sign;
        } else { /* subnormal: normalise */
            e = 127 - 15 + 1;
            while (!(m & 1024u)) {
                m <<= 1;
                e--;
            }
            bits = sign | (e << 23) | ((m & 1023u) << 13);
        }
    } else if (e == 31) {
        bits = sign | 0x7f800000u | (m << 13); /* inf, nan */
    } else {
        bits = sign | ((e + 127 - 15) << 23) | (m << 13);
    }
    float f;
    memcpy(&f, &bits, 4);
    return f;
}

/* n samples as stored to the delivered type. */
static void widen(const page *pg, const uint8_t *in, uint8_t *out, size_t n)
{
    if (!pg->half) {
        memcpy(out, in, n * pg->fsize);
        return;
    }
    for (size_t i = 0; i < n; i++) {
        uint16_t h;
        memcpy(&h, in + 2 * i, 2);
        float f = half_to_float(h);
        memcpy(out + 4 * i, &f, 4);
    }
}

int vv__reader_open_tiff(vv_reader *r, const char *path, vv_error *err)
{
    TIFFSetErrorHandler(tiff_handler);
    TIFFSetWarningHandler(NULL);
    vv__tiff_stack *t = calloc(1, sizeof *t);
    if (t == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    r->tiff = t;
    int rc = list_files(t, path, err);
    if (rc != VV_OK)
        return rc;
    vv_volume_info *in = &r->info;
    snprintf(in->format, sizeof in->format, "tiff");
    snprintf(in->unit, sizeof in->unit, "mm");
    in->spacing[0] = in->spacing[1] = in->spacing[2] = 1.0;
    tiff_msg[0] = '\0';
    TIFF *tif = TIFFOpen(t->files[0], "r");
    if (tif == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a readable TIFF: %s", t->files[0],
                            tiff_msg);
    page pg;
    rc = page_info(tif, t->files[0], &pg, err);
    in->type = pg.type;
    uint64_t pages = 1;
    if (rc == VV_OK && t->multipage) {
        /* The pages: a chain that breaks (a directory past the end of a cut file) is an
         * error, not a shorter stack. */
        tiff_msg[0] = '\0';
        while (TIFFReadDirectory(tif))
            pages++;
        if (tiff_msg[0] != '\0') {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: cannot read page %llu: %s", t->files[0],
                              (unsigned long long)pages, tiff_msg);
            TIFFClose(tif);
            return rc;
        }
        TIFFSetDirectory(tif, 0);
        t->tif = tif;
    } else {
        TIFFClose(tif);
    }
    if (rc != VV_OK)
        return rc;
    in->dims[0] = pg.w;
    in->dims[1] = pg.h;
    in->dims[2] = t->multipage ? pages : t->nfiles;
    return vv__check_dims(in->dims, in->type, path, err);
}

static uint8_t *tmp_buf(vv__tiff_stack *t, size_t n)
{
    if (t->tmp_cap < n) {
        uint8_t *b = realloc(t->tmp, n);
        if (b == NULL)
            return NULL;
        t->tmp = b;
        t->tmp_cap = n;
    }
    return t->tmp;
}

static int read_page(vv__tiff_stack *t, TIFF *tif, const char *name, const vv_volume_info *in,
                     uint8_t *out, vv_error *err)
{
    page pg;
    int rc = page_info(tif, name, &pg, err);
    if (rc != VV_OK)
        return rc;
    if (pg.w != in->dims[0] || pg.h != in->dims[1] || pg.type != in->type)
        return vv_error_set(err, VV_EMISMATCH, 0,
                            "%s: slice is %ux%u %s, the first slice is %llux%llu %s", name, pg.w,
                            pg.h, vv_type_name(pg.type), (unsigned long long)in->dims[0],
                            (unsigned long long)in->dims[1], vv_type_name(in->type));
    size_t osz = vv_type_size(pg.type), row = (size_t)pg.w * osz;
    if (!pg.tiled) {
        if ((size_t)TIFFScanlineSize(tif) != (size_t)pg.w * pg.fsize)
            return vv_error_set(err, VV_EFORMAT, 0, "%s: unexpected scanline size", name);
        uint8_t *buf = pg.half ? tmp_buf(t, (size_t)pg.w * pg.fsize) : NULL;
        if (pg.half && buf == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        for (uint32_t y = 0; y < pg.h; y++) {
            uint8_t *dst = out + (size_t)y * row;
            tiff_msg[0] = '\0';
            if (TIFFReadScanline(tif, pg.half ? buf : dst, y, 0) < 0)
                return vv_error_set(err, VV_EIO, 0, "%s: cannot read row %u: %s", name, y,
                                    tiff_msg);
            if (pg.half)
                widen(&pg, buf, dst, pg.w);
        }
        return VV_OK;
    }
    /* Tiles: each read whole (edge tiles are padded), its rows copied into the slice. */
    size_t tsize = (size_t)pg.tw * pg.th * pg.fsize;
    if ((size_t)TIFFTileSize(tif) != tsize)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: unexpected tile size", name);
    uint8_t *buf = tmp_buf(t, tsize);
    if (buf == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (uint32_t ty = 0; ty < pg.h; ty += pg.th)
        for (uint32_t tx = 0; tx < pg.w; tx += pg.tw) {
            tiff_msg[0] = '\0';
            if (TIFFReadTile(tif, buf, tx, ty, 0, 0) < 0)
                return vv_error_set(err, VV_EIO, 0, "%s: cannot read the tile at %u,%u: %s",
                                    name, tx, ty, tiff_msg);
            uint32_t nx = pg.w - tx < pg.tw ? pg.w - tx : pg.tw;
            uint32_t ny = pg.h - ty < pg.th ? pg.h - ty : pg.th;
            for (uint32_t y = 0; y < ny; y++)
                widen(&pg, buf + (size_t)y * pg.tw * pg.fsize,
                      out + (size_t)(ty + y) * row + (size_t)tx * osz, nx);
        }
    return VV_OK;
}

int vv__tiff_read(vv_reader *r, void *buf, uint64_t n, vv_error *err)
{
    vv__tiff_stack *t = r->tiff;
    size_t slice = r->info.dims[0] * r->info.dims[1] * vv_type_size(r->info.type);
    for (uint64_t k = 0; k < n; k++) {
        uint64_t z = r->next_z + k;
        uint8_t *out = (uint8_t *)buf + k * slice;
        int rc;
        if (t->multipage) {
            /* The next page follows the chain; only a jump (a rewind) seeks from the first. */
            int ok = z == t->dir ? 1
                     : z == t->dir + 1 ? TIFFReadDirectory(t->tif)
                                       : TIFFSetDirectory(t->tif, (tdir_t)z);
            if (!ok)
                return vv_error_set(err, VV_EIO, 0, "%s: cannot read page %llu", t->files[0],
                                    (unsigned long long)z);
            t->dir = z;
            rc = read_page(t, t->tif, t->files[0], &r->info, out, err);
        } else {
            tiff_msg[0] = '\0';
            TIFF *tif = TIFFOpen(t->files[z], "r");
            if (tif == NULL)
                return vv_error_set(err, VV_EIO, 0, "%s: not a readable TIFF: %s", t->files[z],
                                    tiff_msg);
            rc = read_page(t, tif, t->files[z], &r->info, out, err);
            TIFFClose(tif);
        }
        if (rc != VV_OK)
            return rc;
    }
    return VV_OK;
}

void vv__tiff_close(vv_reader *r)
{
    vv__tiff_stack *t = r->tiff;
    if (t == NULL)
        return;
    if (t->tif)
        TIFFClose(t->tif);
    for (size_t i = 0; i < t->nfiles; i++)
        free(t->files[i]);
    free(t->files);
    free(t->tmp);
    free(t);
    r->tiff = NULL;
}
