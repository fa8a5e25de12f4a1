/* TIFF stacks through libtiff: a folder of 2D slices, a glob, or one multi-page file.
 * 8- and 16-bit greyscale, one sample per pixel, strips (not tiles). */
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
};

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

static int page_info(TIFF *tif, const char *name, uint32_t *w, uint32_t *h, vv_type *type,
                     vv_error *err)
{
    uint16_t bps = 0, spp = 1, fmt = SAMPLEFORMAT_UINT;
    TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, w);
    TIFFGetField(tif, TIFFTAG_IMAGELENGTH, h);
    TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bps);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &spp);
    TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &fmt);
    if (TIFFIsTiled(tif))
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: tiled TIFF is not supported", name);
    if (spp != 1 || (bps != 8 && bps != 16))
        return vv_error_set(err, VV_EUNSUPPORTED, 0,
                            "%s: %u samples of %u bits per pixel (only 8- or 16-bit grey)", name,
                            spp, bps);
    if (fmt == SAMPLEFORMAT_INT)
        *type = bps == 8 ? VV_TYPE_I8 : VV_TYPE_I16;
    else
        *type = bps == 8 ? VV_TYPE_U8 : VV_TYPE_U16;
    return VV_OK;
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
    uint32_t w = 0, h = 0;
    rc = page_info(tif, t->files[0], &w, &h, &in->type, err);
    uint64_t pages = 1;
    if (rc == VV_OK && t->multipage) {
        while (TIFFReadDirectory(tif))
            pages++;
        TIFFSetDirectory(tif, 0);
        t->tif = tif;
    } else {
        TIFFClose(tif);
    }
    if (rc != VV_OK)
        return rc;
    in->dims[0] = w;
    in->dims[1] = h;
    in->dims[2] = t->multipage ? pages : t->nfiles;
    return vv__check_dims(in->dims, in->type, path, err);
}

static int read_page(TIFF *tif, const char *name, const vv_volume_info *in, uint8_t *out,
                     vv_error *err)
{
    uint32_t w = 0, h = 0;
    vv_type type;
    int rc = page_info(tif, name, &w, &h, &type, err);
    if (rc != VV_OK)
        return rc;
    if (w != in->dims[0] || h != in->dims[1] || type != in->type)
        return vv_error_set(err, VV_EMISMATCH, 0,
                            "%s: slice is %ux%u %s, the first slice is %llux%llu %s", name, w, h,
                            vv_type_name(type), (unsigned long long)in->dims[0],
                            (unsigned long long)in->dims[1], vv_type_name(in->type));
    size_t row = (size_t)w * vv_type_size(type);
    if ((size_t)TIFFScanlineSize(tif) != row)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: unexpected scanline size", name);
    for (uint32_t y = 0; y < h; y++) {
        tiff_msg[0] = '\0';
        if (TIFFReadScanline(tif, out + (size_t)y * row, y, 0) < 0)
            return vv_error_set(err, VV_EIO, 0, "%s: cannot read row %u: %s", name, y, tiff_msg);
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
            if (!TIFFSetDirectory(t->tif, (tdir_t)z))
                return vv_error_set(err, VV_EIO, 0, "%s: cannot read page %llu", t->files[0],
                                    (unsigned long long)z);
            rc = read_page(t->tif, t->files[0], &r->info, out, err);
        } else {
            tiff_msg[0] = '\0';
            TIFF *tif = TIFFOpen(t->files[z], "r");
            if (tif == NULL)
                return vv_error_set(err, VV_EIO, 0, "%s: not a readable TIFF: %s", t->files[z],
                                    tiff_msg);
            rc = read_page(tif, t->files[z], &r->info, out, err);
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
    free(t);
    r->tiff = NULL;
}
