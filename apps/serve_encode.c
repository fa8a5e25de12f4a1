/* Frames into memory: JPEG through libjpeg-turbo, PNG through libpng. */
#include <png.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <jpeglib.h>

#include "serve.h"

typedef struct jerr {
    struct jpeg_error_mgr mgr;
    jmp_buf jump;
    char msg[JMSG_LENGTH_MAX];
} jerr;

static void jpeg_fail(j_common_ptr c)
{
    jerr *e = (jerr *)c->err;
    (*c->err->format_message)(c, e->msg);
    longjmp(e->jump, 1);
}

int vv_encode_jpeg(const uint8_t *rgb, int w, int h, int quality, uint8_t **out, size_t *len,
                   vv_error *err)
{
    struct jpeg_compress_struct c;
    jerr e;
    unsigned char *volatile buf = NULL;
    unsigned long size = 0;
    *out = NULL;
    *len = 0;
    memset(&c, 0, sizeof c);
    c.err = jpeg_std_error(&e.mgr);
    e.mgr.error_exit = jpeg_fail;
    if (setjmp(e.jump)) {
        jpeg_destroy_compress(&c);
        free(buf);
        return vv_error_set(err, VV_ECODEC, 0, "JPEG encoding: %s", e.msg);
    }
    jpeg_create_compress(&c);
    unsigned char *b = NULL;
    jpeg_mem_dest(&c, &b, &size);
    c.image_width = (JDIMENSION)w;
    c.image_height = (JDIMENSION)h;
    c.input_components = 3;
    c.in_color_space = JCS_RGB;
    jpeg_set_defaults(&c);
    jpeg_set_quality(&c, quality, TRUE);
    jpeg_start_compress(&c, TRUE);
    while (c.next_scanline < c.image_height) {
        JSAMPROW row = (JSAMPROW)(rgb + (size_t)c.next_scanline * (size_t)w * 3);
        jpeg_write_scanlines(&c, &row, 1);
    }
    jpeg_finish_compress(&c);
    buf = b;
    jpeg_destroy_compress(&c);
    *out = buf;
    *len = size;
    return VV_OK;
}

typedef struct membuf {
    uint8_t *p;
    size_t len, cap;
    int failed;
} membuf;

static void png_put(png_structp png, png_bytep data, png_size_t n)
{
    membuf *m = png_get_io_ptr(png);
    if (m->failed)
        return;
    if (m->len + n > m->cap) {
        size_t cap = m->cap ? m->cap * 2 : 65536;
        while (cap < m->len + n)
            cap *= 2;
        uint8_t *q = realloc(m->p, cap);
        if (q == NULL) {
            m->failed = 1;
            return;
        }
        m->p = q;
        m->cap = cap;
    }
    memcpy(m->p + m->len, data, n);
    m->len += n;
}

static void png_flush_none(png_structp png)
{
    (void)png;
}

int vv_encode_png(const uint8_t *rgb, int w, int h, uint8_t **out, size_t *len, vv_error *err)
{
    *out = NULL;
    *len = 0;
    membuf m = {0};
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (info == NULL) {
        png_destroy_write_struct(&png, NULL);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    if (setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        free(m.p);
        return vv_error_set(err, VV_ECODEC, 0, "PNG encoding failed");
    }
    png_set_write_fn(png, &m, png_put, png_flush_none);
    png_set_compression_level(png, 3); /* frames: speed over the last percent of size */
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, 8, PNG_COLOR_TYPE_RGB,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    for (int y = 0; y < h; y++)
        png_write_row(png, (png_const_bytep)(rgb + (size_t)y * (size_t)w * 3));
    png_write_end(png, info);
    png_destroy_write_struct(&png, &info);
    if (m.failed) {
        free(m.p);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    *out = m.p;
    *len = m.len;
    return VV_OK;
}
