/* NIfTI-1 and NIfTI-2 (.nii, .nii.gz, .hdr/.img) through niftilib's 64-bit interface (header
 * only); the data is streamed. A 4D or 5D image gives the 3D volume of one time point and one
 * channel (vv_reader_desc.time, .channel). */
#include "preprocess_private.h"

#include <errno.h>
#include <math.h>
#include <nifti/nifti2_io.h>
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
    case DT_INT64:
        return VV_TYPE_I64;
    case DT_UINT64:
        return VV_TYPE_U64;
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

static uint64_t get_le(const uint8_t *p, int n, int swap)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v |= (uint64_t)p[swap ? n - 1 - i : i] << (8 * i);
    return v;
}

/* niftilib prints its complaints about a bad header on stderr; we check the fields it would
 * reject first, so that a bad file gets our one line and niftilib only sees sane headers.
 * NIfTI-1: 348-byte header, dim as int16 at 40, pixdim as float at 76; NIfTI-2: 540 bytes,
 * dim as int64 at 16, pixdim as double at 104. Either byte order. */
static int precheck_header(const char *path, vv_error *err)
{
    gzFile f = gzopen(path, "rb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path,
                            strerror(errno ? errno : ENOENT));
    uint8_t h[540];
    int n = gzread(f, h, sizeof h);
    gzclose(f);
    if (n < 348)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: too short for a NIfTI header", path);
    uint32_t sz = (uint32_t)get_le(h, 4, 0);
    int swap = sz != 348 && sz != 540;
    if (swap)
        sz = __builtin_bswap32(sz);
    if (sz != 348 && sz != 540)
        return vv_error_set(err, VV_EFORMAT, 0,
                            "%s: not a NIfTI file (header size %d; NIfTI-1 has 348, NIfTI-2 540)",
                            path, (int)get_le(h, 4, 0));
    int two = sz == 540;
    if (two && n < 540)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: too short for a NIfTI-2 header", path);
    int dt = (int16_t)get_le(h + (two ? 12 : 70), 2, swap);
    if (dt == DT_UNKNOWN || dt == DT_ALL || !nifti_datatype_is_valid(dt, 1))
        return vv_error_set(err, VV_EFORMAT, 0, "%s: NIfTI datatype %d is none NIfTI defines",
                            path, dt);
    int64_t dim[8];
    for (int i = 0; i < 8; i++)
        dim[i] = two ? (int64_t)get_le(h + 16 + 8 * i, 8, swap)
                     : (int16_t)get_le(h + 40 + 2 * i, 2, swap);
    if (dim[0] < 1 || dim[0] > 7)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: NIfTI dim[0] is %lld (must be 1..7)", path,
                            (long long)dim[0]);
    for (int i = 1; i <= dim[0]; i++)
        if (dim[i] < 1 || dim[i] > (int64_t)VV_MAX_VOXELS)
            return vv_error_set(err, VV_EFORMAT, 0, "%s: NIfTI dimension %d is %lld", path, i,
                                (long long)dim[i]);
    /* niftilib turns a zero voxel size into 1; the spatial ones must be given. */
    for (int i = 1; i <= 3 && i <= dim[0]; i++) {
        double px;
        if (two) {
            uint64_t bits = get_le(h + 104 + 8 * i, 8, swap);
            memcpy(&px, &bits, 8);
        } else {
            uint32_t bits = (uint32_t)get_le(h + 76 + 4 * i, 4, swap);
            float pf;
            memcpy(&pf, &bits, 4);
            px = pf;
        }
        if (!(px > 0) || !isfinite(px))
            return vv_error_set(err, VV_EFORMAT, 0,
                                "%s: pixdim[%d] is %g (voxel sizes must be positive)", path, i,
                                px);
    }
    return VV_OK;
}

/* The index along a 4th or 5th axis of n: the one asked for, or 0 when n is 1. */
static int pick_index(const char *path, const char *axis, const char *opt, int64_t n, int set,
                      uint64_t want, uint64_t *out, vv_error *err)
{
    if (set && want >= (uint64_t)n)
        return vv_error_set(err, VV_EINVAL, 0, "%s: %s %llu is past the image's %lld %s (0..%lld)",
                            path, opt, (unsigned long long)want, (long long)n, axis,
                            (long long)n - 1);
    if (!set && n > 1)
        return vv_error_set(err, VV_EINVAL, 0,
                            "%s: the image has %lld %s: pick one with %s N (0..%lld)", path,
                            (long long)n, axis, opt, (long long)n - 1);
    *out = set ? want : 0;
    return VV_OK;
}

int vv__reader_open_nifti(vv_reader *r, const vv_reader_desc *rd, vv_error *err)
{
    const char *path = rd->path;
    nifti_set_debug_level(0);
    if (!nifti_is_complete_filename(path) || nifti_is_gzfile(path) < 0)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a NIfTI file name", path);
    int rc0 = precheck_header(path, err);
    if (rc0 != VV_OK)
        return rc0;
    nifti_image *nim = nifti_image_read(path, 0);
    if (nim == NULL)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: not a readable NIfTI file", path);
    vv_volume_info *in = &r->info;
    int rc = VV_OK;
    snprintf(in->format, sizeof in->format, "nifti");
    int64_t nt = nim->nt > 0 ? nim->nt : 1, nu = nim->nu > 0 ? nim->nu : 1;
    if (nim->ndim > 5 && (nim->nv > 1 || nim->nw > 1)) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0,
                          "%s: %lld-dimensional NIfTI (up to 5D: x, y, z, time, channel)", path,
                          (long long)nim->ndim);
        goto done;
    }
    uint64_t t = 0, c = 0;
    if ((rc = pick_index(path, "time points", "--time", nt, rd->time_set, rd->time, &t, err)) !=
            VV_OK ||
        (rc = pick_index(path, "channels", "--channel", nu, rd->channel_set, rd->channel, &c,
                         err)) != VV_OK)
        goto done;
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
    /* The sform, else the qform (both map voxel centres to RAS); one that is singular or
     * not finite is passed over, as if its code were 0. */
    for (int pass = 0; pass < 2 && !in->world.known; pass++) {
        int code = pass == 0 ? nim->sform_code : nim->qform_code;
        const nifti_dmat44 *x = pass == 0 ? &nim->sto_xyz : &nim->qto_xyz;
        if (code <= 0)
            continue;
        vv_transform w = {.known = 1};
        for (int a = 0; a < 3; a++)
            for (int k = 0; k < 4; k++)
                w.m[4 * a + k] = x->m[a][k];
        snprintf(w.space, sizeof w.space, "RAS");
        if (vv_transform_check(&w) == VV_OK) {
            in->world = w;
            vv_transform_spacing(&w, in->spacing);
        }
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
    /* x fastest, then y, z, time, channel: the volume (t, c) is the (c nt + t)-th. */
    uint64_t bytes = in->dims[0] * in->dims[1] * in->dims[2] * vv_type_size(in->type);
    uint64_t at = (uint64_t)nim->iname_offset + bytes * (c * (uint64_t)nt + t);
    uint64_t all = bytes * (uint64_t)nt * (uint64_t)nu;
    int gz = ends_gz(nim->iname);
    if (!gz) {
        rc = vv__check_file_size(nim->iname, (uint64_t)nim->iname_offset, all, 0, err);
        if (rc != VV_OK)
            goto done;
    }
    r->swap = nim->byteorder != nifti_short_order() && vv_type_size(in->type) > 1;
    rc = gz ? vv__stream_open(&r->st, nim->iname, 0, 1, at, err)
            : vv__stream_open(&r->st, nim->iname, at, 0, 0, err);
done:
    nifti_image_free(nim);
    return rc;
}
