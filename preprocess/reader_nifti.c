/* NIfTI-1 (.nii, .nii.gz, .hdr/.img) through niftilib (header only); the data is streamed. */
#include "preprocess_private.h"

#include <errno.h>
#include <math.h>
#include <nifti/nifti1_io.h>
#include <stdio.h>
#include <string.h>
#include <zlib.h>

static vv_type nifti_to_vv(int dt)
{
    switch (dt) {
    case DT_UINT8:
        return VV_TYPE_U8;
    case DT_INT8:
        return VV_TYPE_I8;
    case DT_UINT16:
        return VV_TYPE_U16;
    case DT_INT16:
        return VV_TYPE_I16;
    case DT_UINT32:
        return VV_TYPE_U32;
    case DT_INT32:
        return VV_TYPE_I32;
    case DT_FLOAT32:
        return VV_TYPE_F32;
    case DT_FLOAT64:
        return VV_TYPE_F64;
    default:
        return VV_TYPE_UNKNOWN;
    }
}

static const char *unit_name(int code)
{
    switch (code) {
    case NIFTI_UNITS_METER:
        return "m";
    case NIFTI_UNITS_MICRON:
        return "micron";
    default:
        return "mm";
    }
}

static int ends_gz(const char *s)
{
    size_t n = strlen(s);
    return n > 3 && strcmp(s + n - 3, ".gz") == 0;
}

/* niftilib prints its complaints about a bad header on stderr; we check the fields it would
 * reject first, so that a bad file gets our one line and niftilib only sees sane headers. */
static int precheck_header(const char *path, vv_error *err)
{
    gzFile f = gzopen(path, "rb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path,
                            strerror(errno ? errno : ENOENT));
    uint8_t h[348];
    int n = gzread(f, h, sizeof h);
    gzclose(f);
    if (n != (int)sizeof h)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: too short for a NIfTI-1 header", path);
    int32_t sz;
    memcpy(&sz, h, 4);
    int swap = sz != 348;
    if (swap && __builtin_bswap32((uint32_t)sz) != 348)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a NIfTI-1 file (header size %d)", path,
                            sz);
    int16_t dim[8];
    memcpy(dim, h + 40, sizeof dim);
    for (int i = 0; i < 8; i++)
        if (swap)
            dim[i] = (int16_t)__builtin_bswap16((uint16_t)dim[i]);
    if (dim[0] < 1 || dim[0] > 7)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: NIfTI dim[0] is %d (must be 1..7)", path,
                            dim[0]);
    for (int i = 1; i <= dim[0]; i++)
        if (dim[i] < 1)
            return vv_error_set(err, VV_EFORMAT, 0, "%s: NIfTI dimension %d is %d", path, i,
                                dim[i]);
    /* niftilib turns a zero voxel size into 1; the spatial ones must be given. */
    for (int i = 1; i <= 3 && i <= dim[0]; i++) {
        uint32_t bits;
        memcpy(&bits, h + 76 + 4 * i, 4);
        if (swap)
            bits = __builtin_bswap32(bits);
        float px;
        memcpy(&px, &bits, 4);
        if (!(px > 0) || !isfinite(px))
            return vv_error_set(err, VV_EFORMAT, 0,
                                "%s: pixdim[%d] is %g (voxel sizes must be positive)", path, i,
                                (double)px);
    }
    return VV_OK;
}

int vv__reader_open_nifti(vv_reader *r, const char *path, vv_error *err)
{
    nifti_set_debug_level(0);
    if (!nifti_is_complete_filename(path) || nifti_is_gzfile(path) < 0)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a NIfTI file name", path);
    int rc0 = precheck_header(path, err);
    if (rc0 != VV_OK)
        return rc0;
    nifti_image *nim = nifti_image_read(path, 0);
    if (nim == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a readable NIfTI-1 file", path);
    vv_volume_info *in = &r->info;
    int rc = VV_OK;
    snprintf(in->format, sizeof in->format, "nifti");
    if (nim->ndim > 3 && (nim->nt > 1 || nim->nu > 1 || nim->nv > 1 || nim->nw > 1)) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: %d-dimensional NIfTI (only 3D)", path,
                          nim->ndim);
        goto done;
    }
    int64_t d[3] = {nim->nx, nim->ny, nim->nz};
    double sp[3] = {nim->dx, nim->dy, nim->dz};
    for (int a = 0; a < 3; a++) {
        if (d[a] < 1) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: dimension %d is %lld", path, a,
                              (long long)d[a]);
            goto done;
        }
        in->dims[a] = (uint64_t)d[a];
        if (!(sp[a] > 0) || !isfinite(sp[a])) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: pixdim[%d] is %g (voxel sizes must be "
                              "positive)", path, a + 1, sp[a]);
            goto done;
        }
        in->spacing[a] = sp[a];
    }
    in->type = nifti_to_vv(nim->datatype);
    if (in->type == VV_TYPE_UNKNOWN) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: unsupported NIfTI datatype %d (%s)", path,
                          nim->datatype, nifti_datatype_string(nim->datatype));
        goto done;
    }
    rc = vv__check_dims(in->dims, in->type, path, err);
    if (rc != VV_OK)
        goto done;
    snprintf(in->unit, sizeof in->unit, "%s", unit_name(nim->xyz_units));
    if (nim->scl_slope != 0 && isfinite(nim->scl_slope) && isfinite(nim->scl_inter)) {
        in->scale = nim->scl_slope;
        in->offset = nim->scl_inter;
    }
    uint64_t bytes = in->dims[0] * in->dims[1] * in->dims[2] * vv_type_size(in->type);
    int gz = ends_gz(nim->iname);
    if (!gz) {
        rc = vv__check_file_size(nim->iname, (uint64_t)nim->iname_offset, bytes, 0, err);
        if (rc != VV_OK)
            goto done;
    }
    r->swap = nim->byteorder != nifti_short_order() && vv_type_size(in->type) > 1;
    rc = gz ? vv__stream_open(&r->st, nim->iname, 0, 1, (uint64_t)nim->iname_offset, err)
            : vv__stream_open(&r->st, nim->iname, (uint64_t)nim->iname_offset, 0, 0, err);
done:
    nifti_image_free(nim);
    return rc;
}
