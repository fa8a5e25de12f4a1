/* Label tables: text files of "id name [r g b]" and MRIcron/ImageJ .lut palettes. */
#define _GNU_SOURCE
#include "vv_preprocess.h"

#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

static int parse_u32(const char *s, uint32_t *out)
{
    if (!isdigit((unsigned char)*s))
        return -1;
    errno = 0;
    char *end;
    unsigned long v = strtoul(s, &end, 10);
    if (errno || *end || v > UINT32_MAX)
        return -1;
    *out = (uint32_t)v;
    return 0;
}

static int read_lut(const char *path, uint8_t rgb[256][3], vv_error *err)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
    uint8_t buf[769];
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    if (n != 768)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: a .lut palette is 768 bytes, this is %zu",
                            path, n);
    for (int i = 0; i < 256; i++)
        for (int c = 0; c < 3; c++)
            rgb[i][c] = buf[c * 256 + i];
    return VV_OK;
}

int vv_label_table_read(const char *txt_path, const char *lut_path, vv_label **out,
                        size_t *count, vv_error *err)
{
    *out = NULL;
    *count = 0;
    FILE *f = fopen(txt_path, "r");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", txt_path, strerror(errno));
    vv_label *labels = NULL;
    size_t n = 0, cap = 0;
    char line[1024];
    int lineno = 0, rc = VV_OK;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        char *p = line;
        while (isspace((unsigned char)*p))
            p++;
        if (*p == '\0' || *p == '#')
            continue;
        char *tok[8];
        int nt = 0;
        for (char *save = NULL, *t = strtok_r(p, " \t\r\n", &save); t && nt < 8;
             t = strtok_r(NULL, " \t\r\n", &save))
            tok[nt++] = t;
        uint32_t id;
        if (nt < 2 || parse_u32(tok[0], &id) != 0) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s:%d: expected 'id name [r g b]'", txt_path,
                              lineno);
            break;
        }
        if (n == cap) {
            cap = cap ? cap * 2 : 64;
            vv_label *nl = realloc(labels, cap * sizeof *nl);
            if (nl == NULL) {
                rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                break;
            }
            labels = nl;
        }
        vv_label *lb = &labels[n++];
        memset(lb, 0, sizeof *lb);
        lb->id = id;
        snprintf(lb->name, sizeof lb->name, "%s", tok[1]);
        /* Three trailing numbers 0..255 are a colour; a single number (the AAL code column)
         * is not. */
        uint32_t c[3];
        if (nt >= 5 && parse_u32(tok[nt - 3], &c[0]) == 0 && parse_u32(tok[nt - 2], &c[1]) == 0 &&
            parse_u32(tok[nt - 1], &c[2]) == 0 && c[0] < 256 && c[1] < 256 && c[2] < 256) {
            lb->has_rgb = 1;
            for (int k = 0; k < 3; k++)
                lb->rgb[k] = (uint8_t)c[k];
        }
    }
    fclose(f);
    char *auto_lut = NULL;
    if (rc == VV_OK && lut_path == NULL) {
        size_t l = strlen(txt_path);
        if (l > 4 && strcmp(txt_path + l - 4, ".txt") == 0 &&
            asprintf(&auto_lut, "%.*s.lut", (int)(l - 4), txt_path) >= 0) {
            struct stat st;
            if (stat(auto_lut, &st) == 0)
                lut_path = auto_lut;
        }
    }
    if (rc == VV_OK && lut_path) {
        uint8_t rgb[256][3];
        rc = read_lut(lut_path, rgb, err);
        for (size_t i = 0; rc == VV_OK && i < n; i++)
            if (!labels[i].has_rgb && labels[i].id < 256) {
                memcpy(labels[i].rgb, rgb[labels[i].id], 3);
                labels[i].has_rgb = 1;
            }
    }
    free(auto_lut);
    if (rc != VV_OK) {
        free(labels);
        return rc;
    }
    *out = labels;
    *count = n;
    return VV_OK;
}
