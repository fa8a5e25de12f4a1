/* NIfTI-1 (.nii, .nii.gz, .hdr/.img) through niftilib (header only); the data is streamed. */
#include "preprocess_private.h"

#include <math.h>
#include <nifti/nifti1_io.h>
#include <stdio.h>
#include <string.h>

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

int vv__reader_open_nifti(vv_reader *r, const char *path, vv_error *err)
{
    /* niftilib reports problems on stderr at debug level >= 1; we report them ourselves. */
    nifti_set_debug_level(0);
    if (!nifti_is_complete_filename(path) || nifti_is_gzfile(path) < 0)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a NIfTI file name", path);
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
        sp[a] = fabs(sp[a]);
        in->spacing[a] = sp[a] > 0 && isfinite(sp[a]) ? sp[a] : 1.0;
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
