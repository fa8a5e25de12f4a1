/* Volume writers: raw, NRRD and NIfTI-1 (.nii, .nii.gz), streamed slab by slab into
 * PATH.tmp and renamed into place when complete. The index-to-world transform goes into
 * NRRD's space directions and origin and NIfTI's sform and qform. */
#include "preprocess_private.h"

#include <errno.h>
#include <math.h>
#include <nifti/nifti2_io.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

struct vv_writer {
    char *path, *tmp;
    FILE *f;
    gzFile gz;
    uint64_t voxels, written;
    size_t vsize;
};

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcmp(s + n - m, suffix) == 0;
}

int vv_writer_format(const char *path)
{
    if (ends_with(path, ".nrrd"))
        return VV_WRITE_NRRD;
    if (ends_with(path, ".nii") || ends_with(path, ".nii.gz"))
        return VV_WRITE_NIFTI;
    return VV_WRITE_RAW;
}

static const char *nrrd_type(vv_type t)
{
    switch (t) {
    case VV_TYPE_U8:
        return "uchar";
    case VV_TYPE_I8:
        return "signed char";
    case VV_TYPE_U16:
        return "ushort";
    case VV_TYPE_I16:
        return "short";
    case VV_TYPE_U32:
        return "uint";
    case VV_TYPE_I32:
        return "int";
    case VV_TYPE_F32:
        return "float";
    default:
        return "double";
    }
}

static int nifti_type(vv_type t)
{
    switch (t) {
    case VV_TYPE_U8:
        return DT_UINT8;
    case VV_TYPE_I8:
        return DT_INT8;
    case VV_TYPE_U16:
        return DT_UINT16;
    case VV_TYPE_I16:
        return DT_INT16;
    case VV_TYPE_U32:
        return DT_UINT32;
    case VV_TYPE_I32:
        return DT_INT32;
    case VV_TYPE_F32:
        return DT_FLOAT32;
    default:
        return DT_FLOAT64;
    }
}

static int nifti_unit(const char *unit)
{
    if (strcmp(unit, "m") == 0)
        return NIFTI_UNITS_METER;
    if (strcmp(unit, "micron") == 0 || strcmp(unit, "um") == 0)
        return NIFTI_UNITS_MICRON;
    return NIFTI_UNITS_MM;
}

static void nrrd_header(FILE *f, const vv_writer_desc *d)
{
    fprintf(f, "NRRD0004\ntype: %s\ndimension: 3\n", nrrd_type(d->type));
    const vv_transform *t = &d->world;
    if (t->known) {
        if (strcmp(t->space, "RAS") == 0)
            fprintf(f, "space: right-anterior-superior\n");
        else if (strcmp(t->space, "LPS") == 0)
            fprintf(f, "space: left-posterior-superior\n");
        else
            fprintf(f, "space dimension: 3\n");
    }
    fprintf(f, "sizes: %llu %llu %llu\n", (unsigned long long)d->dims[0],
            (unsigned long long)d->dims[1], (unsigned long long)d->dims[2]);
    if (t->known) {
        fprintf(f, "space directions:");
        for (int k = 0; k < 3; k++)
            fprintf(f, " (%.17g,%.17g,%.17g)", t->m[k], t->m[4 + k], t->m[8 + k]);
        fprintf(f, "\nspace origin: (%.17g,%.17g,%.17g)\n", t->m[3], t->m[7], t->m[11]);
        if (d->unit[0])
            fprintf(f, "space units: \"%s\" \"%s\" \"%s\"\n", d->unit, d->unit, d->unit);
    } else {
        double sp[3];
        vv_transform_spacing(t, sp);
        fprintf(f, "spacings: %.17g %.17g %.17g\n", sp[0], sp[1], sp[2]);
        if (d->unit[0])
            fprintf(f, "units: \"%s\" \"%s\" \"%s\"\n", d->unit, d->unit, d->unit);
    }
    if (d->scale != 1 || d->offset != 0)
        fprintf(f, "# original value = stored * %.17g + %.17g\n", d->scale, d->offset);
    fprintf(f, "encoding: raw\nendian: little\n\n");
}

/* The NIfTI-1 header with the transform as sform and qform (RAS; an LPS transform is
 * turned). A transform of voxel sizes only is written as pixdim alone (method 1). */
static void nifti_header(nifti_1_header *h, const vv_writer_desc *d)
{
    memset(h, 0, sizeof *h);
    h->sizeof_hdr = 348;
    h->dim[0] = 3;
    for (int k = 0; k < 3; k++)
        h->dim[k + 1] = (short)d->dims[k];
    for (int k = 4; k < 8; k++)
        h->dim[k] = 1;
    h->datatype = (short)nifti_type(d->type);
    h->bitpix = (short)(8 * vv_type_size(d->type));
    vv_transform t = d->world;
    vv_transform_to_space(&t, "RAS");
    double sp[3];
    vv_transform_spacing(&t, sp);
    h->pixdim[0] = 1;
    for (int k = 0; k < 3; k++)
        h->pixdim[k + 1] = (float)sp[k];
    h->vox_offset = 352;
    h->scl_slope = (float)d->scale;
    h->scl_inter = (float)d->offset;
    if (d->scale == 1 && d->offset == 0)
        h->scl_slope = h->scl_inter = 0;
    h->xyzt_units = (char)nifti_unit(d->unit);
    snprintf(h->descrip, sizeof h->descrip, "VolVault");
    if (t.known) {
        int code = t.space[0] ? NIFTI_XFORM_SCANNER_ANAT : NIFTI_XFORM_ALIGNED_ANAT;
        h->sform_code = (short)code;
        for (int k = 0; k < 4; k++) {
            h->srow_x[k] = (float)t.m[k];
            h->srow_y[k] = (float)t.m[4 + k];
            h->srow_z[k] = (float)t.m[8 + k];
        }
        nifti_dmat44 r;
        memset(&r, 0, sizeof r);
        for (int a = 0; a < 3; a++)
            for (int k = 0; k < 4; k++)
                r.m[a][k] = t.m[4 * a + k];
        r.m[3][3] = 1;
        double qb, qc, qd, qx, qy, qz, dx, dy, dz, qfac;
        nifti_dmat44_to_quatern(r, &qb, &qc, &qd, &qx, &qy, &qz, &dx, &dy, &dz, &qfac);
        h->qform_code = (short)code;
        h->quatern_b = (float)qb;
        h->quatern_c = (float)qc;
        h->quatern_d = (float)qd;
        h->qoffset_x = (float)qx;
        h->qoffset_y = (float)qy;
        h->qoffset_z = (float)qz;
        h->pixdim[0] = (float)qfac;
    }
    memcpy(h->magic, "n+1\0", 4);
}

int vv_writer_open(vv_writer **out, const vv_writer_desc *d, vv_error *err)
{
    *out = NULL;
    int fmt = vv_writer_format(d->path);
    if (fmt == VV_WRITE_NIFTI)
        for (int k = 0; k < 3; k++)
            if (d->dims[k] > 32767)
                return vv_error_set(err, VV_ERANGE, 0,
                                    "%s: %llu voxels on axis %d do not fit NIfTI-1 (at most "
                                    "32767); write NRRD or raw",
                                    d->path, (unsigned long long)d->dims[k], k);
    vv_writer *w = calloc(1, sizeof *w);
    if (w == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    w->path = strdup(d->path);
    w->tmp = malloc(strlen(d->path) + 5);
    if (w->path == NULL || w->tmp == NULL) {
        vv_writer_close(w, 0, NULL);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    sprintf(w->tmp, "%s.tmp", d->path);
    w->vsize = vv_type_size(d->type);
    w->voxels = d->dims[0] * d->dims[1] * d->dims[2];
    w->f = fopen(w->tmp, "wb");
    if (w->f == NULL) {
        int e = errno;
        vv_writer_close(w, 0, NULL);
        return vv_error_set(err, VV_EIO, e, "%s: cannot create: %s", d->path, strerror(e));
    }
    if (fmt == VV_WRITE_NRRD) {
        nrrd_header(w->f, d);
    } else if (fmt == VV_WRITE_NIFTI) {
        nifti_1_header h;
        nifti_header(&h, d);
        uint8_t ext[4] = {0, 0, 0, 0};
        if (ends_with(d->path, ".gz")) {
            int fd = dup(fileno(w->f));
            w->gz = fd >= 0 ? gzdopen(fd, "wb1") : NULL;
            if (w->gz == NULL || gzwrite(w->gz, &h, sizeof h) != (int)sizeof h ||
                gzwrite(w->gz, ext, 4) != 4) {
                vv_writer_close(w, 0, NULL);
                return vv_error_set(err, VV_EIO, 0, "%s: cannot start the gzip stream",
                                    d->path);
            }
        } else {
            fwrite(&h, sizeof h, 1, w->f);
            fwrite(ext, 4, 1, w->f);
        }
    }
    if (ferror(w->f)) {
        int e = errno;
        vv_writer_close(w, 0, NULL);
        return vv_error_set(err, VV_EIO, e, "%s: write failed: %s", d->path, strerror(e));
    }
    *out = w;
    return VV_OK;
}

int vv_writer_write(vv_writer *w, const void *buf, uint64_t voxels, vv_error *err)
{
    if (voxels > w->voxels - w->written)
        return vv_error_set(err, VV_EINVAL, 0, "%s: more voxels than the header declares",
                            w->path);
    uint64_t bytes = voxels * w->vsize;
    if (w->gz) {
        const uint8_t *p = buf;
        while (bytes > 0) {
            unsigned n = bytes > (1u << 30) ? 1u << 30 : (unsigned)bytes;
            if (gzwrite(w->gz, p, n) != (int)n) {
                int e = 0;
                const char *m = gzerror(w->gz, &e);
                return vv_error_set(err, VV_EIO, e == Z_ERRNO ? errno : 0,
                                    "%s: write failed: %s", w->path,
                                    e == Z_ERRNO ? strerror(errno) : m);
            }
            p += n;
            bytes -= n;
        }
    } else if (fwrite(buf, 1, bytes, w->f) != bytes) {
        return vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->path,
                            strerror(errno));
    }
    w->written += voxels;
    return VV_OK;
}

int vv_writer_close(vv_writer *w, int commit, vv_error *err)
{
    if (w == NULL)
        return VV_OK;
    int rc = VV_OK;
    if (commit && w->written != w->voxels)
        rc = vv_error_set(err, VV_EINVAL, 0, "%s: %llu of %llu voxels written", w->path,
                          (unsigned long long)w->written, (unsigned long long)w->voxels);
    if (w->gz && gzclose(w->gz) != Z_OK && rc == VV_OK && commit)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->path,
                          strerror(errno));
    if (w->f && fflush(w->f) != 0 && rc == VV_OK && commit)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->path,
                          strerror(errno));
    if (w->f && commit && rc == VV_OK && fsync(fileno(w->f)) != 0)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->path,
                          strerror(errno));
    if (w->f && fclose(w->f) != 0 && rc == VV_OK && commit)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->path,
                          strerror(errno));
    if (w->tmp && commit && rc == VV_OK && rename(w->tmp, w->path) != 0)
        rc = vv_error_set(err, VV_EIO, errno, "%s: cannot rename into place: %s", w->path,
                          strerror(errno));
    if (w->tmp && (!commit || rc != VV_OK))
        remove(w->tmp);
    free(w->path);
    free(w->tmp);
    free(w);
    return rc;
}
