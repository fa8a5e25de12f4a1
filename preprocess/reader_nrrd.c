/* NRRD headers through Teem's nrrd library (header only); the data is streamed by us, so a
 * gigavoxel file is never loaded whole. Attached and detached headers, raw and gzip. */
#define _GNU_SOURCE
#include "preprocess_private.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <teem/biff.h>
#include <teem/nrrd.h>

static vv_type nrrd_to_vv(int t)
{
    switch (t) {
    case nrrdTypeChar:
        return VV_TYPE_I8;
    case nrrdTypeUChar:
        return VV_TYPE_U8;
    case nrrdTypeShort:
        return VV_TYPE_I16;
    case nrrdTypeUShort:
        return VV_TYPE_U16;
    case nrrdTypeInt:
        return VV_TYPE_I32;
    case nrrdTypeUInt:
        return VV_TYPE_U32;
    case nrrdTypeFloat:
        return VV_TYPE_F32;
    case nrrdTypeDouble:
        return VV_TYPE_F64;
    case nrrdTypeLLong:
        return VV_TYPE_I64;
    case nrrdTypeULLong:
        return VV_TYPE_U64;
    default:
        return VV_TYPE_UNKNOWN;
    }
}

/* Offset of the first byte after the header's blank line, or -1. */
static long attached_data_offset(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return -1;
    int c, prev = 0;
    long pos = 0, out = -1;
    while ((c = fgetc(f)) != EOF && pos < (16L << 20)) {
        pos++;
        if (c == '\n' && prev == '\n') {
            out = pos;
            break;
        }
        if (c != '\r')
            prev = c;
    }
    fclose(f);
    return out;
}

/* Skips lines of a detached raw data file: returns the byte offset after them. */
static long skip_lines(const char *path, unsigned lines)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return -1;
    unsigned seen = 0;
    int c;
    while (seen < lines && (c = fgetc(f)) != EOF)
        if (c == '\n')
            seen++;
    long pos = seen == lines ? ftell(f) : -1;
    fclose(f);
    return pos;
}

static void biff_first_line(char *out, size_t cap)
{
    char *msg = biffGetDone(NRRD);
    const char *line = msg ? msg : "unknown error";
    /* Teem's messages nest "[nrrd] func: text" lines, innermost last; keep the last one. */
    const char *best = line;
    for (const char *p = line; *p; p++)
        if (*p == '\n' && p[1] != '\0')
            best = p + 1;
    const char *colon = strstr(best, ": ");
    if (colon)
        best = colon + 2;
    snprintf(out, cap, "%.*s", (int)strcspn(best, "\n"), best);
    free(msg);
}

/* Teem reads files without the NRRD magic as other formats (plain text tables, PNM), and
 * leaks on some of their error paths: only NRRD files go to it. */
static int has_magic(const char *path)
{
    char head[10] = {0};
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return 1; /* let Teem report the open failure */
    size_t n = fread(head, 1, sizeof head, f);
    fclose(f);
    /* The first line is exactly NRRD0001 .. NRRD0005. */
    return n >= 9 && memcmp(head, "NRRD000", 7) == 0 && head[7] >= '1' && head[7] <= '5' &&
           (head[8] == '\n' || (head[8] == '\r' && head[9] == '\n'));
}

int vv__reader_open_nrrd(vv_reader *r, const char *path, vv_error *err)
{
    if (!has_magic(path))
        return vv_error_set(err, VV_EFORMAT, 0, "%s: bad NRRD header: the first line is not NRRD0001..NRRD0005", path);
    Nrrd *nrrd = nrrdNew();
    NrrdIoState *nio = nrrdIoStateNew();
    int rc = VV_OK;
    char *datafile = NULL;
    nio->skipData = AIR_TRUE;
    if (nrrdLoad(nrrd, path, nio) != 0) {
        char msg[300];
        biff_first_line(msg, sizeof msg);
        rc = vv_error_set(err, VV_EFORMAT, 0, "%s: bad NRRD header: %s", path, msg);
        goto done;
    }
    vv_volume_info *in = &r->info;
    snprintf(in->format, sizeof in->format, "nrrd");
    snprintf(in->unit, sizeof in->unit, "mm");
    if (nrrd->dim < 2 || nrrd->dim > 3) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: %u-dimensional NRRD (only 2 or 3)", path,
                          nrrd->dim);
        goto done;
    }
    in->type = nrrd_to_vv(nrrd->type);
    for (unsigned a = 0; a < 3; a++) {
        in->dims[a] = a < nrrd->dim ? nrrd->axis[a].size : 1;
        double sp = 1.0;
        if (a < nrrd->dim) {
            if (nrrd->spaceDim > 0) {
                double n2 = 0;
                for (unsigned k = 0; k < nrrd->spaceDim; k++)
                    n2 += nrrd->axis[a].spaceDirection[k] * nrrd->axis[a].spaceDirection[k];
                if (n2 > 0 && isfinite(n2))
                    sp = sqrt(n2);
            } else if (isfinite(nrrd->axis[a].spacing)) {
                sp = nrrd->axis[a].spacing;
            }
            if (!(sp > 0)) {
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: axis %u has spacing %g (voxel sizes "
                                  "must be positive)", path, a, sp);
                goto done;
            }
        }
        in->spacing[a] = sp;
    }
    if (nrrd->spaceDim == 3 && nrrd->dim == 3) {
        /* space directions are the axes' columns; space origin is voxel 0's centre. */
        vv_transform *t = &in->world;
        memset(t, 0, sizeof *t);
        int lps = nrrd->space == nrrdSpaceLeftPosteriorSuperior ||
                  nrrd->space == nrrdSpaceLeftPosteriorSuperiorTime;
        int ras = nrrd->space == nrrdSpaceRightAnteriorSuperior ||
                  nrrd->space == nrrdSpaceRightAnteriorSuperiorTime;
        int las = nrrd->space == nrrdSpaceLeftAnteriorSuperior ||
                  nrrd->space == nrrdSpaceLeftAnteriorSuperiorTime;
        for (int a = 0; a < 3; a++) {
            double flip = las && a == 0 ? -1 : 1; /* left-anterior-superior: x to RAS */
            for (int k = 0; k < 3; k++)
                t->m[4 * a + k] = flip * nrrd->axis[k].spaceDirection[a];
            t->m[4 * a + 3] = isfinite(nrrd->spaceOrigin[a]) ? flip * nrrd->spaceOrigin[a] : 0;
        }
        snprintf(t->space, sizeof t->space, "%s", lps ? "LPS" : ras || las ? "RAS" : "");
        t->known = 1;
        if (vv_transform_check(t) != VV_OK) {
            rc = vv_error_set(err, VV_EFORMAT, 0,
                              "%s: space directions are singular or not finite", path);
            goto done;
        }
    }
    if (nrrd->spaceDim > 0 && nrrd->spaceUnits[0] && nrrd->spaceUnits[0][0])
        snprintf(in->unit, sizeof in->unit, "%s", nrrd->spaceUnits[0]);
    else if (nrrd->axis[0].units && nrrd->axis[0].units[0])
        snprintf(in->unit, sizeof in->unit, "%s", nrrd->axis[0].units);
    rc = vv__check_dims(in->dims, in->type, path, err);
    if (rc != VV_OK)
        goto done;
    int gz = nio->encoding == nrrdEncodingGzip;
    if (!gz && nio->encoding != nrrdEncodingRaw) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0,
                          "%s: NRRD encoding '%s' is not supported (use raw or gzip)", path,
                          nio->encoding->name);
        goto done;
    }
    if (nio->dataFNArr->len > 1 || nio->dataFNFormat) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: NRRD with several data files", path);
        goto done;
    }
    uint64_t bytes = in->dims[0] * in->dims[1] * in->dims[2] * vv_type_size(in->type);
    long offset;
    if (nio->dataFNArr->len == 1) {
        datafile = vv__path_relative(path, nio->dataFN[0]);
        offset = nio->lineSkip ? skip_lines(datafile, nio->lineSkip) : 0;
    } else {
        datafile = strdup(path);
        offset = attached_data_offset(path);
    }
    if (datafile == NULL || offset < 0) {
        rc = vv_error_set(err, VV_EFORMAT, 0, "%s: cannot find where the data starts", path);
        goto done;
    }
    if (gz) {
        if (nio->byteSkip != 0) {
            rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: byte skip with gzip encoding", path);
            goto done;
        }
    } else if (nio->byteSkip == -1) {
        rc = vv__check_file_size(datafile, 0, bytes, 0, err);
        if (rc != VV_OK)
            goto done;
        FILE *f = fopen(datafile, "rb");
        if (f && fseek(f, 0, SEEK_END) == 0)
            offset = ftell(f) - (long)bytes;
        if (f)
            fclose(f);
    } else if (nio->byteSkip > 0) {
        offset += nio->byteSkip;
    }
    if (!gz && (rc = vv__check_file_size(datafile, (uint64_t)offset, bytes, 0, err)) != VV_OK)
        goto done;
    int big = nio->endian == airEndianBig;
    r->swap = vv_type_size(in->type) > 1 && big != (airMyEndian() == airEndianBig);
    rc = vv__stream_open(&r->st, datafile, (uint64_t)offset, gz, 0, err);
done:
    free(datafile);
    nrrdIoStateNix(nio);
    nrrdNuke(nrrd);
    return rc;
}
