/* preprocess/: every reader and type round trips bit-exactly through a store; the pyramid,
 * aprons, label rule and gradients match naive in-memory computations. */
#include "../vv_test.h"

#include <math.h>
#include <nifti2_io.h>
#include <tiffio.h>
#include <zlib.h>

#include "preprocess_private.h"
#include "vv_preprocess.h"
#include "vv_store.h"

/* ---- helpers ---------------------------------------------------------------------------- */

static void write_file(const char *path, const void *a, size_t na, const void *b, size_t nb)
{
    FILE *f = fopen(path, "wb");
    if (f == NULL)
        return;
    if (na)
        fwrite(a, 1, na, f);
    if (nb)
        fwrite(b, 1, nb, f);
    fclose(f);
}

/* A test volume in type t: smooth structure plus noise, negative values for signed types. */
static void *make_volume(const uint64_t d[3], vv_type t, uint64_t seed, int fractional)
{
    size_t n = d[0] * d[1] * d[2];
    uint8_t *buf = malloc(n * vv_type_size(t) + 1);
    uint64_t s = seed;
    for (size_t i = 0; i < n; i++) {
        uint64_t x = i % d[0], y = (i / d[0]) % d[1], z = i / (d[0] * d[1]);
        double v = 40.0 * sin((double)x * 0.3) + 30.0 * cos((double)y * 0.2 + (double)z * 0.1) +
                   (double)(vv_test_rand(&s) % 20);
        switch (t) {
        case VV_TYPE_U8:
            ((uint8_t *)buf)[i] = (uint8_t)(v + 100);
            break;
        case VV_TYPE_I8:
            ((int8_t *)buf)[i] = (int8_t)(v * 0.5);
            break;
        case VV_TYPE_U16:
            ((uint16_t *)buf)[i] = (uint16_t)(v * 300 + 30000);
            break;
        case VV_TYPE_I16:
            ((int16_t *)buf)[i] = (int16_t)(v * 200 - 1024);
            break;
        case VV_TYPE_U32:
            ((uint32_t *)buf)[i] = (uint32_t)(v * 10 + 100000);
            break;
        case VV_TYPE_I32:
            ((int32_t *)buf)[i] = (int32_t)(v * 10 - 3000);
            break;
        case VV_TYPE_F32:
            ((float *)buf)[i] = fractional ? (float)(v * 0.731 + 0.25) : (float)floor(v * 5);
            break;
        default:
            ((double *)buf)[i] = fractional ? v * 1e3 + 0.1 : floor(v);
            break;
        }
    }
    return buf;
}

static void swap_copy(void *dst, const void *src, size_t n, size_t ts)
{
    const uint8_t *s = src;
    uint8_t *o = dst;
    for (size_t i = 0; i < n; i++)
        for (size_t b = 0; b < ts; b++)
            o[i * ts + b] = s[i * ts + ts - 1 - b];
}

static vv_ingest_desc base_desc(const char *in, const char *out)
{
    vv_ingest_desc d = {0};
    d.scalar.path = in;
    d.out = out;
    d.brick = 8;
    d.quiet = 1;
    d.threads = 2;
    return d;
}

/* Reads a whole level of a channel as uint32 values. */
static uint32_t *read_level(vv_store *s, int ch, int level, uint64_t dims_out[3])
{
    const vv_store_meta *m = vv_store_meta_get(s);
    const vv_level_info *li = &m->ch[ch].level[level];
    uint64_t lo[3] = {0, 0, 0};
    size_t n = li->dims[0] * li->dims[1] * li->dims[2];
    size_t vs = vv_type_size(m->ch[ch].type);
    uint8_t *raw = malloc(n * vs);
    uint32_t *out = malloc(n * sizeof *out);
    vv_error e = {0};
    if (vv_store_region_read(s, ch, level, lo, li->dims, raw, &e) != VV_OK) {
        fprintf(stderr, "region read: %s\n", e.msg);
        free(raw);
        free(out);
        return NULL;
    }
    for (size_t i = 0; i < n; i++)
        out[i] = vs == 1 ? raw[i] : vs == 2 ? ((uint16_t *)raw)[i] : ((uint32_t *)raw)[i];
    free(raw);
    memcpy(dims_out, li->dims, sizeof li->dims);
    return out;
}

/* Ingests and checks that stored * scale + offset gives back every input value exactly
 * (or within half a quantisation step when exact is 0). */
/* Ingests and compares level 0 in original units with orig (of type t) times slope plus
 * inter: exactly, or within half a stored step. */
static void check_scaled(const vv_ingest_desc *d, const void *orig, vv_type t,
                         const uint64_t dims[3], int exact, double slope, double inter);

static void check_roundtrip(const vv_ingest_desc *d, const void *orig, vv_type t,
                            const uint64_t dims[3], int exact)
{
    check_scaled(d, orig, t, dims, exact, 1.0, 0.0);
}

static void check_scaled(const vv_ingest_desc *d, const void *orig, vv_type t,
                         const uint64_t dims[3], int exact, double slope, double inter)
{
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(d, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, d->out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    CHECK(m->complete);
    CHECK(m->dims[0] == dims[0] && m->dims[1] == dims[1] && m->dims[2] == dims[2]);
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    CHECK(ci->source_type == t);
    uint64_t ld[3];
    uint32_t *v = read_level(s, VV_CH_SCALAR, 0, ld);
    if (v == NULL) {
        vv_store_close(s);
        CHECK(0);
        return;
    }
    size_t n = dims[0] * dims[1] * dims[2], bad = 0;
    double tol = exact ? 0.0 : ci->scale * 0.5 + 1e-6 * fabs(ci->offset) + 1e-9;
    for (size_t i = 0; i < n; i++) {
        double want = vv_type_get(t, orig, i) * slope + inter;
        double got = v[i] * ci->scale + ci->offset;
        if (fabs(got - want) > tol && bad++ < 5)
            fprintf(stderr, "voxel %zu: got %.6f want %.6f (scale %g offset %g)\n", i, got,
                    want, ci->scale, ci->offset);
    }
    CHECK_EQ(bad, 0);
    free(v);
    vv_store_close(s);
}

/* ---- readers ---------------------------------------------------------------------------- */

static void readers_raw(void)
{
    const uint64_t dims[3] = {23, 17, 11};
    const size_t n = dims[0] * dims[1] * dims[2];
    const struct {
        const char *name;
        int fractional;
    } types[] = {{"u8", 0},  {"u16", 0}, {"i16", 0}, {"u16be", 0}, {"i16be", 0},
                 {"f32", 0}, {"f32", 1}, {"i32", 0}, {"u32", 0},   {"f64", 1}};
    for (size_t k = 0; k < sizeof types / sizeof types[0]; k++) {
        vv_type t;
        int be;
        REQUIRE(vv_reader_parse_raw_type(types[k].name, &t, &be) == VV_OK);
        void *vol = make_volume(dims, t, k + 1, types[k].fractional);
        size_t bytes = n * vv_type_size(t);
        void *file = malloc(bytes);
        if (be)
            swap_copy(file, vol, n, vv_type_size(t));
        else
            memcpy(file, vol, bytes);
        char in[64], out[64];
        snprintf(in, sizeof in, "in%zu.raw", k);
        snprintf(out, sizeof out, "out%zu.vv", k);
        const char hdr[13] = "HEADERBYTES!";
        write_file(vv_test_path(in), hdr, k % 2 ? 13 : 0, file, bytes);
        vv_ingest_desc d = base_desc(vv_test_path(in), vv_test_path(out));
        d.scalar.raw = 1;
        memcpy(d.scalar.dims, dims, sizeof dims);
        d.scalar.type = t;
        d.scalar.big_endian = be;
        d.scalar.header_bytes = k % 2 ? 13 : 0;
        d.scalar.spacing[0] = 0.5;
        d.scalar.spacing[1] = 0.5;
        d.scalar.spacing[2] = 3.0;
        fprintf(stderr, "raw %s%s\n", types[k].name, types[k].fractional ? " fractional" : "");
        check_roundtrip(&d, vol, t, dims, !types[k].fractional);
        vv_store *s;
        vv_error e = {0};
        if (vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e) == VV_OK) {
            const vv_store_meta *m = vv_store_meta_get(s);
            CHECK(m->spacing[0] == 0.5 && m->spacing[2] == 3.0);
            CHECK(m->ch[VV_CH_SCALAR].type == (t == VV_TYPE_U8 ? VV_TYPE_U8 : VV_TYPE_U16));
            vv_store_close(s);
        }
        free(vol);
        free(file);
    }
}

static void write_gz(const char *path, const char *hdr, const void *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    fputs(hdr, f);
    fclose(f);
    gzFile g = gzopen(path, "ab");
    gzwrite(g, data, (unsigned)n);
    gzclose(g);
}

static void readers_nrrd(void)
{
    const uint64_t dims[3] = {19, 13, 21};
    const size_t n = dims[0] * dims[1] * dims[2];
    /* Attached, raw, big-endian u16. */
    uint16_t *u = make_volume(dims, VV_TYPE_U16, 11, 0);
    uint16_t *ub = malloc(n * 2);
    swap_copy(ub, u, n, 2);
    const char *h1 = "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 19 13 21\n"
                     "spacings: 0.7 0.8 1.5\nencoding: raw\nendian: big\n\n";
    write_file(vv_test_path("a.nrrd"), h1, strlen(h1), ub, n * 2);
    vv_ingest_desc d = base_desc(vv_test_path("a.nrrd"), vv_test_path("a.vv"));
    check_roundtrip(&d, u, VV_TYPE_U16, dims, 1);
    /* Attached, gzip, i16, with space directions. */
    int16_t *s16 = make_volume(dims, VV_TYPE_I16, 12, 0);
    const char *h2 = "NRRD0004\ntype: short\ndimension: 3\nspace: left-posterior-superior\n"
                     "sizes: 19 13 21\nspace directions: (0.5,0,0) (0,0.5,0) (0,0,2)\n"
                     "space units: \"mm\" \"mm\" \"mm\"\nencoding: gzip\nendian: little\n\n";
    write_gz(vv_test_path("b.nrrd"), h2, s16, n * 2);
    d = base_desc(vv_test_path("b.nrrd"), vv_test_path("b.vv"));
    check_roundtrip(&d, s16, VV_TYPE_I16, dims, 1);
    vv_store *s;
    vv_error e = {0};
    if (vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e) == VV_OK) {
        const vv_store_meta *m = vv_store_meta_get(s);
        CHECK(fabs(m->spacing[0] - 0.5) < 1e-12 && fabs(m->spacing[2] - 2.0) < 1e-12);
        vv_store_close(s);
    }
    /* Detached header with a data file beside it, f32 integral values. */
    float *f = make_volume(dims, VV_TYPE_F32, 13, 0);
    write_file(vv_test_path("c.data"), f, n * 4, NULL, 0);
    const char *h3 = "NRRD0004\ntype: float\ndimension: 3\nsizes: 19 13 21\nencoding: raw\n"
                     "endian: little\ndata file: c.data\n";
    write_file(vv_test_path("c.nhdr"), h3, strlen(h3), NULL, 0);
    d = base_desc(vv_test_path("c.nhdr"), vv_test_path("c.vv"));
    check_roundtrip(&d, f, VV_TYPE_F32, dims, 1);
    free(u);
    free(ub);
    free(s16);
    free(f);
}

/* A NIfTI file of up to 5 dimensions (nt time points, nu channels), NIfTI-1 through
 * niftilib's writer, NIfTI-2 written here from niftilib's header (its writer leaves the
 * NIfTI-2 header out): the 540-byte header, 4 bytes of no extensions, the data. */
static void write_nifti_nd(const char *path, const uint64_t d[3], int64_t nt, int64_t nu,
                           int dt, const void *data, size_t bytes, float dx, int version)
{
    int64_t dims[8] = {nu > 1 ? 5 : nt > 1 ? 4 : 3, (int64_t)d[0], (int64_t)d[1], (int64_t)d[2],
                       nt, nu, 1, 1};
    if (version == 2) {
        nifti_2_header *h = nifti_make_new_n2_header(dims, dt);
        h->pixdim[1] = h->pixdim[2] = dx;
        h->pixdim[3] = 2 * dx;
        h->vox_offset = 544;
        h->xyzt_units = NIFTI_UNITS_MM;
        memcpy(h->magic, "n+2\0\r\n\032\n", 8);
        size_t n = strlen(path);
        int gz = n > 3 && strcmp(path + n - 3, ".gz") == 0;
        gzFile f = gzopen(path, gz ? "wb" : "wbT");
        REQUIRE(f != NULL);
        const char ext[4] = {0};
        CHECK_EQ(gzwrite(f, h, 540), 540);
        CHECK_EQ(gzwrite(f, ext, 4), 4);
        CHECK_EQ(gzwrite(f, data, (unsigned)bytes), (int)bytes);
        gzclose(f);
        free(h);
        return;
    }
    nifti_image *nim = nifti_make_new_nim(dims, dt, 0);
    nim->dx = nim->pixdim[1] = dx;
    nim->dy = nim->pixdim[2] = dx;
    nim->dz = nim->pixdim[3] = 2 * dx;
    nim->xyz_units = NIFTI_UNITS_MM;
    nifti_set_filenames(nim, path, 0, 1);
    nim->data = malloc(bytes);
    memcpy(nim->data, data, bytes);
    nifti_image_write(nim);
    nifti_image_free(nim);
}

static void write_nifti(const char *path, const uint64_t d[3], int dt, const void *data,
                        size_t bytes, float dx)
{
    write_nifti_nd(path, d, 1, 1, dt, data, bytes, dx, 1);
}

/* The header size a NIfTI file starts with (348 NIfTI-1, 540 NIfTI-2). */
static int nifti_header_size(const char *path)
{
    gzFile f = gzopen(path, "rb");
    int32_t sz = 0;
    if (f) {
        if (gzread(f, &sz, 4) != 4)
            sz = 0;
        gzclose(f);
    }
    return sz;
}

/* 4D and 5D NIfTI (both versions): each time point and channel ingests as the 3D volume at
 * its place in the file; several without --time / --channel, or one out of range, is refused
 * naming the option. */
static void readers_nifti_nd(void)
{
    const uint64_t dims[3] = {9, 7, 5};
    const size_t n = dims[0] * dims[1] * dims[2];
    const int64_t nt = 3, nu = 2;
    int16_t *all = malloc(n * (size_t)(nt * nu) * 2);
    for (int64_t k = 0; k < nt * nu; k++) {
        int16_t *v = make_volume(dims, VV_TYPE_I16, 40 + (uint64_t)k, 0);
        memcpy(all + (size_t)k * n, v, n * 2);
        free(v);
    }
    vv_error e = {0};
    vv_ingest_report rep;
    /* 4D, NIfTI-2, plain and gzip. */
    const char *four[] = {"t4.nii", "t4.nii.gz"};
    for (int f = 0; f < 2; f++) {
        write_nifti_nd(vv_test_path(four[f]), dims, nt, 1, DT_INT16, all, n * (size_t)nt * 2,
                       1.0f, 2);
        CHECK_EQ(nifti_header_size(vv_test_path(four[f])), 540);
        for (int64_t t = 0; t < nt; t++) {
            char out[64];
            snprintf(out, sizeof out, "t4-%d-%d.vv", f, (int)t);
            vv_ingest_desc d = base_desc(vv_test_path(four[f]), vv_test_path(out));
            d.scalar.time_set = 1;
            d.scalar.time = (uint64_t)t;
            check_roundtrip(&d, all + (size_t)t * n, VV_TYPE_I16, dims, 1);
        }
        vv_ingest_desc d = base_desc(vv_test_path(four[f]), vv_test_path("t4-none.vv"));
        e = (vv_error){0};
        CHECK_EQ(vv_ingest_run(&d, &rep, &e), VV_EINVAL);
        CHECK(strstr(e.msg, "3 time points") && strstr(e.msg, "--time"));
        d.scalar.time_set = 1;
        d.scalar.time = 3;
        e = (vv_error){0};
        CHECK_EQ(vv_ingest_run(&d, &rep, &e), VV_EINVAL);
        CHECK(strstr(e.msg, "--time 3") && strstr(e.msg, "0..2"));
        d.scalar.time = 0;
        d.scalar.channel_set = 1;
        d.scalar.channel = 1;
        e = (vv_error){0};
        CHECK_EQ(vv_ingest_run(&d, &rep, &e), VV_EINVAL);
        CHECK(strstr(e.msg, "--channel 1"));
    }
    /* 5D, NIfTI-1: volume (t, c) is the (c nt + t)-th. */
    write_nifti_nd(vv_test_path("t5.nii.gz"), dims, nt, nu, DT_INT16, all,
                   n * (size_t)(nt * nu) * 2, 1.0f, 1);
    CHECK_EQ(nifti_header_size(vv_test_path("t5.nii.gz")), 348);
    for (int64_t c = 0; c < nu; c++)
        for (int64_t t = 0; t < nt; t += 2) {
            char out[64];
            snprintf(out, sizeof out, "t5-%d-%d.vv", (int)t, (int)c);
            vv_ingest_desc d = base_desc(vv_test_path("t5.nii.gz"), vv_test_path(out));
            d.scalar.time_set = d.scalar.channel_set = 1;
            d.scalar.time = (uint64_t)t;
            d.scalar.channel = (uint64_t)c;
            check_roundtrip(&d, all + (size_t)(c * nt + t) * n, VV_TYPE_I16, dims, 1);
        }
    vv_ingest_desc d = base_desc(vv_test_path("t5.nii.gz"), vv_test_path("t5-none.vv"));
    d.scalar.time_set = 1;
    e = (vv_error){0};
    CHECK_EQ(vv_ingest_run(&d, &rep, &e), VV_EINVAL);
    CHECK(strstr(e.msg, "2 channels") && strstr(e.msg, "--channel"));
    /* A 3D NIfTI-2 reads as any 3D file; --time on a 3D file of another format is refused. */
    write_nifti_nd(vv_test_path("n2.nii"), dims, 1, 1, DT_INT16, all, n * 2, 0.5f, 2);
    CHECK_EQ(nifti_header_size(vv_test_path("n2.nii")), 540);
    d = base_desc(vv_test_path("n2.nii"), vv_test_path("n2.vv"));
    check_roundtrip(&d, all, VV_TYPE_I16, dims, 1);
    free(all);
}

static void readers_nifti(void)
{
    const uint64_t dims[3] = {17, 23, 9};
    const size_t n = dims[0] * dims[1] * dims[2];
    int16_t *s16 = make_volume(dims, VV_TYPE_I16, 21, 0);
    write_nifti(vv_test_path("a.nii"), dims, DT_INT16, s16, n * 2, 0.75f);
    vv_ingest_desc d = base_desc(vv_test_path("a.nii"), vv_test_path("a.vv"));
    check_roundtrip(&d, s16, VV_TYPE_I16, dims, 1);
    vv_store *s;
    vv_error e = {0};
    if (vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e) == VV_OK) {
        const vv_store_meta *m = vv_store_meta_get(s);
        CHECK(fabs(m->spacing[0] - 0.75) < 1e-6 && fabs(m->spacing[2] - 1.5) < 1e-6);
        CHECK(strcmp(m->unit, "mm") == 0);
        vv_store_close(s);
    }
    uint8_t *u8 = make_volume(dims, VV_TYPE_U8, 22, 0);
    write_nifti(vv_test_path("b.nii.gz"), dims, DT_UINT8, u8, n, 1.0f);
    d = base_desc(vv_test_path("b.nii.gz"), vv_test_path("b.vv"));
    check_roundtrip(&d, u8, VV_TYPE_U8, dims, 1);
    uint16_t *u16 = make_volume(dims, VV_TYPE_U16, 23, 0);
    write_nifti(vv_test_path("c.nii.gz"), dims, DT_UINT16, u16, n * 2, 1.0f);
    d = base_desc(vv_test_path("c.nii.gz"), vv_test_path("c.vv"));
    check_roundtrip(&d, u16, VV_TYPE_U16, dims, 1);
    free(s16);
    free(u8);
    free(u16);
}

static void readers_mhd(void)
{
    const uint64_t dims[3] = {21, 11, 14};
    const size_t n = dims[0] * dims[1] * dims[2];
    uint16_t *u = make_volume(dims, VV_TYPE_U16, 31, 0);
    write_file(vv_test_path("a.raw"), u, n * 2, NULL, 0);
    const char *h = "ObjectType = Image\nNDims = 3\nBinaryData = True\n"
                    "BinaryDataByteOrderMSB = False\nCompressedData = False\n"
                    "ElementSpacing = 0.9 0.9 1.8\nDimSize = 21 11 14\n"
                    "ElementType = MET_USHORT\nElementDataFile = a.raw\n";
    write_file(vv_test_path("a.mhd"), h, strlen(h), NULL, 0);
    vv_ingest_desc d = base_desc(vv_test_path("a.mhd"), vv_test_path("a.vv"));
    check_roundtrip(&d, u, VV_TYPE_U16, dims, 1);
    /* .mha with local, zlib-compressed, big-endian i16 data. */
    int16_t *s = make_volume(dims, VV_TYPE_I16, 32, 0), *sb = malloc(n * 2);
    swap_copy(sb, s, n, 2);
    uLongf clen = compressBound(n * 2);
    uint8_t *comp = malloc(clen);
    compress2(comp, &clen, (const Bytef *)sb, n * 2, 6);
    char hb[512];
    snprintf(hb, sizeof hb,
             "ObjectType = Image\nNDims = 3\nDimSize = 21 11 14\nElementType = MET_SHORT\n"
             "ElementByteOrderMSB = True\nCompressedData = True\nCompressedDataSize = %lu\n"
             "ElementDataFile = LOCAL\n",
             (unsigned long)clen);
    write_file(vv_test_path("b.mha"), hb, strlen(hb), comp, clen);
    d = base_desc(vv_test_path("b.mha"), vv_test_path("b.vv"));
    check_roundtrip(&d, s, VV_TYPE_I16, dims, 1);
    free(u);
    free(s);
    free(sb);
    free(comp);
}

/* Float to IEEE 754 binary16 for values it holds exactly (whole numbers up to 2048 in
 * magnitude, zero). */
static uint16_t float_to_half(float f)
{
    uint32_t b;
    memcpy(&b, &f, 4);
    uint32_t sign = (b >> 16) & 0x8000u;
    int e = (int)((b >> 23) & 255) - 127 + 15;
    uint32_t m = b & 0x7fffffu;
    if ((b & 0x7fffffffu) == 0)
        return (uint16_t)sign;
    return (uint16_t)(sign | ((uint32_t)e << 10) | (m >> 13));
}

/* A page of any sample layout: strips or tiles (tw x th), a sample format and bit depth,
 * Deflate-compressed. */
static void write_tiff_any(TIFF *t, const void *data, uint32_t w, uint32_t h, int bits, int fmt,
                           uint32_t tw, uint32_t th)
{
    TIFFSetField(t, TIFFTAG_IMAGEWIDTH, w);
    TIFFSetField(t, TIFFTAG_IMAGELENGTH, h);
    TIFFSetField(t, TIFFTAG_BITSPERSAMPLE, bits);
    TIFFSetField(t, TIFFTAG_SAMPLEFORMAT, fmt);
    TIFFSetField(t, TIFFTAG_SAMPLESPERPIXEL, 1);
    TIFFSetField(t, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(t, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(t, TIFFTAG_COMPRESSION, COMPRESSION_ADOBE_DEFLATE);
    size_t bpp = (size_t)bits / 8, row = (size_t)w * bpp;
    if (tw == 0) {
        TIFFSetField(t, TIFFTAG_ROWSPERSTRIP, 3);
        for (uint32_t y = 0; y < h; y++)
            TIFFWriteScanline(t, (uint8_t *)data + y * row, y, 0);
        return;
    }
    TIFFSetField(t, TIFFTAG_TILEWIDTH, tw);
    TIFFSetField(t, TIFFTAG_TILELENGTH, th);
    uint8_t *tile = calloc((size_t)tw * th, bpp);
    for (uint32_t ty = 0; ty < h; ty += th)
        for (uint32_t tx = 0; tx < w; tx += tw) {
            memset(tile, 0, (size_t)tw * th * bpp);
            for (uint32_t y = 0; y < th && ty + y < h; y++)
                for (uint32_t x = 0; x < tw && tx + x < w; x++)
                    memcpy(tile + ((size_t)y * tw + x) * bpp,
                           (uint8_t *)data + (size_t)(ty + y) * row + (size_t)(tx + x) * bpp,
                           bpp);
            TIFFWriteTile(t, tile, tx, ty, 0, 0);
        }
    free(tile);
}

/* A page of 8- or 16-bit unsigned integers in strips. */
static void write_tiff_page(TIFF *t, const void *data, uint32_t w, uint32_t h, int bits)
{
    write_tiff_any(t, data, w, h, bits, SAMPLEFORMAT_UINT, 0, 0);
}

static void readers_tiff(void)
{
    const uint64_t dims[3] = {25, 18, 12};
    const size_t slice = dims[0] * dims[1];
    REQUIRE(mkdir(vv_test_path("slices8"), 0755) == 0);
    uint8_t *u8 = make_volume(dims, VV_TYPE_U8, 41, 0);
    for (uint64_t z = 0; z < dims[2]; z++) {
        char name[64];
        snprintf(name, sizeof name, "slices8/img_%04llu.tif", (unsigned long long)z);
        TIFF *t = TIFFOpen(vv_test_path(name), "w");
        REQUIRE(t != NULL);
        write_tiff_page(t, u8 + z * slice, 25, 18, 8);
        TIFFClose(t);
    }
    vv_ingest_desc d = base_desc(vv_test_path("slices8"), vv_test_path("a.vv"));
    check_roundtrip(&d, u8, VV_TYPE_U8, dims, 1);
    /* The same slices by glob. */
    d = base_desc(vv_test_path("slices8/img_*.tif"), vv_test_path("b.vv"));
    check_roundtrip(&d, u8, VV_TYPE_U8, dims, 1);
    /* 16-bit multi-page file. */
    uint16_t *u16 = make_volume(dims, VV_TYPE_U16, 42, 0);
    TIFF *t = TIFFOpen(vv_test_path("stack16.tif"), "w");
    REQUIRE(t != NULL);
    for (uint64_t z = 0; z < dims[2]; z++) {
        write_tiff_page(t, u16 + z * slice, 25, 18, 16);
        TIFFWriteDirectory(t);
    }
    TIFFClose(t);
    d = base_desc(vv_test_path("stack16.tif"), vv_test_path("c.vv"));
    check_roundtrip(&d, u16, VV_TYPE_U16, dims, 1);
    free(u8);
    free(u16);
}

/* TIFF beyond 8/16-bit strips: tiled pages (edge tiles partly outside the image), BigTIFF,
 * 32-bit integers, 16-bit floats read as floats (exactly: the values are ones binary16
 * holds), 32- and 64-bit floats; and a page of another layout in a stack refused naming it. */
static void readers_tiff_formats(void)
{
    const uint64_t dims[3] = {37, 21, 6};
    const size_t slice = dims[0] * dims[1], n = slice * dims[2];
    uint16_t *u16 = make_volume(dims, VV_TYPE_U16, 51, 0);
    const struct {
        const char *name, *mode;
        uint32_t tw, th;
    } stacks[] = {{"tiled.tif", "w", 16, 16}, {"big.tif", "w8", 0, 0},
                  {"bigtiled.tif", "w8", 32, 16}};
    for (size_t k = 0; k < sizeof stacks / sizeof stacks[0]; k++) {
        TIFF *t = TIFFOpen(vv_test_path(stacks[k].name), stacks[k].mode);
        REQUIRE(t != NULL);
        for (uint64_t z = 0; z < dims[2]; z++) {
            write_tiff_any(t, u16 + z * slice, 37, 21, 16, SAMPLEFORMAT_UINT, stacks[k].tw,
                           stacks[k].th);
            TIFFWriteDirectory(t);
        }
        TIFFClose(t);
        char out[64];
        snprintf(out, sizeof out, "tf%zu.vv", k);
        vv_ingest_desc d = base_desc(vv_test_path(stacks[k].name), vv_test_path(out));
        check_roundtrip(&d, u16, VV_TYPE_U16, dims, 1);
    }
    /* BigTIFF as written: the header's version is 43. */
    FILE *f = fopen(vv_test_path("big.tif"), "rb");
    uint8_t head[4] = {0};
    REQUIRE(f != NULL);
    CHECK_EQ(fread(head, 1, 4, f), 4);
    fclose(f);
    CHECK_EQ(head[2], 43);
    /* Other sample formats, each a multi-page file; 16-bit floats also tiled. */
    uint32_t *u32 = malloc(n * 4);
    float *f32 = malloc(n * 4), *h32 = malloc(n * 4);
    double *f64 = malloc(n * 8);
    uint16_t *f16 = malloc(n * 2);
    for (size_t i = 0; i < n; i++) {
        u32[i] = (uint32_t)u16[i] * 70000u + (uint32_t)i;
        f32[i] = (float)u16[i] * 0.37f - 11.0f;
        f64[i] = (double)u16[i] * 1e-3 + 1e6;
        h32[i] = (float)((int)(i % 4096) - 2048); /* whole numbers binary16 holds */
        f16[i] = float_to_half(h32[i]);
    }
    const struct {
        const char *name;
        const void *file, *want;
        int bits, fmt;
        vv_type type;
        uint32_t tw;
    } kinds[] = {{"u32.tif", u32, u32, 32, SAMPLEFORMAT_UINT, VV_TYPE_U32, 0},
                 {"f32.tif", f32, f32, 32, SAMPLEFORMAT_IEEEFP, VV_TYPE_F32, 0},
                 {"f64.tif", f64, f64, 64, SAMPLEFORMAT_IEEEFP, VV_TYPE_F64, 0},
                 {"f16.tif", f16, h32, 16, SAMPLEFORMAT_IEEEFP, VV_TYPE_F32, 0},
                 {"f16tiled.tif", f16, h32, 16, SAMPLEFORMAT_IEEEFP, VV_TYPE_F32, 16}};
    for (size_t k = 0; k < sizeof kinds / sizeof kinds[0]; k++) {
        TIFF *t = TIFFOpen(vv_test_path(kinds[k].name), "w");
        REQUIRE(t != NULL);
        size_t bpp = (size_t)kinds[k].bits / 8;
        for (uint64_t z = 0; z < dims[2]; z++) {
            write_tiff_any(t, (const uint8_t *)kinds[k].file + z * slice * bpp, 37, 21,
                           kinds[k].bits, kinds[k].fmt, kinds[k].tw, kinds[k].tw);
            TIFFWriteDirectory(t);
        }
        TIFFClose(t);
        char out[64];
        snprintf(out, sizeof out, "tk%zu.vv", k);
        vv_ingest_desc d = base_desc(vv_test_path(kinds[k].name), vv_test_path(out));
        /* Whole numbers within 65536 of each other map exactly; the others within half a
         * stored step. */
        check_roundtrip(&d, kinds[k].want, kinds[k].type, dims, kinds[k].bits == 16);
    }
    /* A stack whose third page is 32-bit float among 16-bit ones. */
    TIFF *t = TIFFOpen(vv_test_path("mixed.tif"), "w");
    REQUIRE(t != NULL);
    for (uint64_t z = 0; z < dims[2]; z++) {
        if (z == 2)
            write_tiff_any(t, f32 + z * slice, 37, 21, 32, SAMPLEFORMAT_IEEEFP, 0, 0);
        else
            write_tiff_any(t, u16 + z * slice, 37, 21, 16, SAMPLEFORMAT_UINT, 0, 0);
        TIFFWriteDirectory(t);
    }
    TIFFClose(t);
    vv_ingest_desc d = base_desc(vv_test_path("mixed.tif"), vv_test_path("mixed.vv"));
    vv_error e = {0};
    vv_ingest_report rep;
    CHECK_EQ(vv_ingest_run(&d, &rep, &e), VV_EMISMATCH);
    CHECK(strstr(e.msg, "mixed.tif: slice is 37x21 f32, the first slice is 37x21 u16") != NULL);
    free(u16);
    free(u32);
    free(f32);
    free(h32);
    free(f64);
    free(f16);
}

/* ---- pyramid ---------------------------------------------------------------------------- */

/* Naive reduction of a whole level, written independently of pyramid.c. */
static uint32_t *naive_reduce(const uint32_t *v, const uint64_t d[3], uint64_t o[3], int mode)
{
    for (int a = 0; a < 3; a++)
        o[a] = (d[a] + 1) / 2;
    uint32_t *out = malloc(o[0] * o[1] * o[2] * sizeof *out);
    for (uint64_t z = 0; z < o[2]; z++)
        for (uint64_t y = 0; y < o[1]; y++)
            for (uint64_t x = 0; x < o[0]; x++) {
                uint32_t c[8];
                int n = 0;
                for (uint64_t k = 2 * z; k < 2 * z + 2 && k < d[2]; k++)
                    for (uint64_t j = 2 * y; j < 2 * y + 2 && j < d[1]; j++)
                        for (uint64_t i = 2 * x; i < 2 * x + 2 && i < d[0]; i++)
                            c[n++] = v[(k * d[1] + j) * d[0] + i];
                uint32_t r;
                if (mode) {
                    int best = 0;
                    r = UINT32_MAX;
                    for (int p = 0; p < n; p++) {
                        int cnt = 0;
                        for (int q = 0; q < n; q++)
                            cnt += c[q] == c[p];
                        if (cnt > best || (cnt == best && c[p] < r)) {
                            best = cnt;
                            r = c[p];
                        }
                    }
                } else {
                    uint64_t sum = 0;
                    for (int p = 0; p < n; p++)
                        sum += c[p];
                    r = (uint32_t)((2 * sum + (uint64_t)n) / (2 * (uint64_t)n)); /* half up */
                }
                out[(z * o[1] + y) * o[0] + x] = r;
            }
    return out;
}

static uint32_t clamped(const uint32_t *v, const uint64_t d[3], int64_t x, int64_t y, int64_t z)
{
    x = x < 0 ? 0 : x >= (int64_t)d[0] ? (int64_t)d[0] - 1 : x;
    y = y < 0 ? 0 : y >= (int64_t)d[1] ? (int64_t)d[1] - 1 : y;
    z = z < 0 ? 0 : z >= (int64_t)d[2] ? (int64_t)d[2] - 1 : z;
    return v[((uint64_t)z * d[1] + (uint64_t)y) * d[0] + (uint64_t)x];
}

/* Checks every level of a channel against the naive pyramid, and every brick's apron. */
static void check_pyramid(vv_store *s, int ch, const uint32_t *level0, const uint64_t d0[3],
                          int mode)
{
    const vv_store_meta *m = vv_store_meta_get(s);
    const int S = (int)(m->brick + 2 * m->apron), B = (int)m->brick, A = (int)m->apron;
    size_t vs = vv_type_size(m->ch[ch].type);
    uint8_t *brick = malloc((size_t)S * S * S * vs);
    uint64_t d[3] = {d0[0], d0[1], d0[2]};
    uint32_t *want = malloc(d[0] * d[1] * d[2] * sizeof *want);
    memcpy(want, level0, d[0] * d[1] * d[2] * sizeof *want);
    for (int l = 0; l < m->ch[ch].levels; l++) {
        if (l > 0) {
            uint64_t nd[3];
            uint32_t *next = naive_reduce(want, d, nd, mode);
            free(want);
            want = next;
            memcpy(d, nd, sizeof d);
        }
        uint64_t gd[3];
        uint32_t *got = read_level(s, ch, l, gd);
        REQUIRE(got != NULL);
        CHECK(gd[0] == d[0] && gd[1] == d[1] && gd[2] == d[2]);
        size_t bad = 0;
        for (size_t i = 0; i < d[0] * d[1] * d[2]; i++)
            bad += got[i] != want[i];
        if (bad)
            fprintf(stderr, "channel %d level %d: %zu voxels differ\n", ch, l, bad);
        CHECK_EQ(bad, 0);
        free(got);
        /* Aprons: every voxel of every brick equals the clamped level voxel. */
        const vv_level_info *li = &m->ch[ch].level[l];
        size_t abad = 0, nbad = 0, nn = (size_t)li->grid[0] * li->grid[1] * li->grid[2];
        vv_node_info *nodes = calloc(nn, sizeof *nodes);
        vv_error ne = {0};
        REQUIRE_OK(vv_store_nodes_get(s, ch, l, nodes, nn, &ne), &ne);
        for (uint32_t bz = 0; bz < li->grid[2]; bz++)
            for (uint32_t by = 0; by < li->grid[1]; by++)
                for (uint32_t bx = 0; bx < li->grid[0]; bx++) {
                    vv_brick_key k = {(uint32_t)ch, (uint32_t)l, bx, by, bz};
                    vv_error e = {0};
                    vv_brick_header bh;
                    REQUIRE_OK(vv_store_brick_get(s, &k, brick, (size_t)S * S * S * vs, &bh, &e),
                               &e);
                    /* The node index agrees with the record headers. */
                    const vv_node_info *ni = &nodes[((size_t)bz * li->grid[1] + by) * li->grid[0] + bx];
                    nbad += ni->state != bh.state || ni->vmin != bh.vmin || ni->vmax != bh.vmax;
                    for (int kz = 0; kz < S; kz++)
                        for (int ky = 0; ky < S; ky++)
                            for (int kx = 0; kx < S; kx++) {
                                size_t i = ((size_t)kz * S + ky) * S + kx;
                                uint32_t g = vs == 1 ? brick[i] : ((uint16_t *)brick)[i];
                                uint32_t w = clamped(want, d, (int64_t)bx * B + kx - A,
                                                     (int64_t)by * B + ky - A,
                                                     (int64_t)bz * B + kz - A);
                                abad += g != w;
                            }
                }
        CHECK_EQ(abad, 0);
        CHECK_EQ(nbad, 0);
        free(nodes);
    }
    free(want);
    free(brick);
}

static void pyramid_levels(void)
{
    const uint64_t dims[3] = {37, 23, 19};
    const size_t n = dims[0] * dims[1] * dims[2];
    uint16_t *v = make_volume(dims, VV_TYPE_U16, 51, 0);
    uint8_t *lab = malloc(n);
    uint64_t rs = 9;
    for (size_t i = 0; i < n; i++)
        lab[i] = (uint8_t)(vv_test_rand(&rs) % 4 == 0 ? 0 : 1 + (i / 97) % 5);
    write_file(vv_test_path("v.raw"), v, n * 2, NULL, 0);
    write_file(vv_test_path("l.raw"), lab, n, NULL, 0);
    vv_ingest_desc d = base_desc(vv_test_path("v.raw"), vv_test_path("p.vv"));
    d.scalar.raw = 1;
    memcpy(d.scalar.dims, dims, sizeof dims);
    d.scalar.type = VV_TYPE_U16;
    d.labels = d.scalar;
    d.labels.path = vv_test_path("l.raw");
    d.labels.type = VV_TYPE_U8;
    d.apron = 2;
    d.apron_set = 1;
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    CHECK_EQ(m->levels, 4); /* 37 -> 19 -> 10 -> 5 <= 8 */
    CHECK_EQ(m->apron, 2);
    uint32_t *v32 = malloc(n * 4), *l32 = malloc(n * 4);
    for (size_t i = 0; i < n; i++) {
        v32[i] = v[i];
        l32[i] = lab[i];
    }
    check_pyramid(s, VV_CH_SCALAR, v32, dims, 0);
    check_pyramid(s, VV_CH_LABEL, l32, dims, 1);
    /* The histogram counts level-0 voxels exactly. */
    uint64_t *h = calloc(65536, sizeof *h), total = 0;
    REQUIRE_OK(vv_store_histogram_get(s, VV_CH_SCALAR, h, 65536, &e), &e);
    size_t hbad = 0;
    uint64_t *brute = calloc(65536, sizeof *brute);
    for (size_t i = 0; i < n; i++)
        brute[v[i]]++;
    for (int i = 0; i < 65536; i++) {
        total += h[i];
        hbad += h[i] != brute[i];
    }
    CHECK_EQ(total, n);
    CHECK_EQ(hbad, 0);
    vv_store_close(s);
    free(h);
    free(brute);
    free(v);
    free(lab);
    free(v32);
    free(l32);
}

static void label_rule(void)
{
    /* Ties go to the smallest id; background 0 counts like any label. */
    uint8_t a[4] = {1, 1, 2, 2}, b[4] = {3, 3, 0, 0}, o[1];
    vv__reduce_slices(a, b, o, 2, 2, 1, VV__REDUCE_MODE);
    CHECK_EQ(o[0], 0);
    uint8_t c[4] = {5, 5, 5, 7}, e[4] = {7, 7, 0, 0};
    vv__reduce_slices(c, e, o, 2, 2, 1, VV__REDUCE_MODE);
    CHECK_EQ(o[0], 5); /* 5 and 7 three each: 5 wins */
    uint16_t f[4] = {65535, 65535, 9, 9}, g[4] = {65535, 4, 4, 4}, p[1];
    vv__reduce_slices(f, g, p, 2, 2, 2, VV__REDUCE_MODE);
    CHECK_EQ(p[0], 4); /* 4 four times beats 65535 three times */
    /* Edges: a 3x1 slice with no partner slice reduces 2 and then 1 children. */
    uint16_t h[3] = {8, 9, 30}, q[2];
    vv__reduce_slices(h, NULL, q, 3, 1, 2, VV__REDUCE_AVERAGE);
    CHECK_EQ(q[0], 9); /* (8 + 9) / 2 = 8.5 rounds half up */
    CHECK_EQ(q[1], 30);
    vv__reduce_slices(h, NULL, q, 3, 1, 2, VV__REDUCE_MODE);
    CHECK_EQ(q[0], 8);
    uint16_t big[8] = {65535, 65535, 65535, 65535, 65535, 65535, 65535, 65534};
    vv__reduce_slices(big, big + 4, p, 2, 2, 2, VV__REDUCE_AVERAGE);
    CHECK_EQ(p[0], 65535); /* 65534.875 rounds up without overflow */
}

static void ingest_raw_u16(const char *name, const uint64_t dims[3], const uint16_t *v,
                           uint32_t brick, vv_ingest_desc *d)
{
    size_t n = dims[0] * dims[1] * dims[2];
    char in[64], out[64];
    snprintf(in, sizeof in, "%s.raw", name);
    snprintf(out, sizeof out, "%s.vv", name);
    write_file(vv_test_path(in), v, n * 2, NULL, 0);
    *d = base_desc(vv_test_path(in), vv_test_path(out));
    d->scalar.raw = 1;
    memcpy(d->scalar.dims, dims, 3 * sizeof dims[0]);
    d->scalar.type = VV_TYPE_U16;
    d->brick = brick;
}

static void odd_sizes(void)
{
    const uint64_t sizes[3][3] = {{1, 1, 1}, {33, 1, 65}, {2, 3, 1}};
    const int want_levels[3] = {1, 3, 1};
    for (int k = 0; k < 3; k++) {
        size_t n = sizes[k][0] * sizes[k][1] * sizes[k][2];
        uint16_t *v = make_volume(sizes[k], VV_TYPE_U16, 61 + (uint64_t)k, 0);
        char name[16];
        snprintf(name, sizeof name, "odd%d", k);
        vv_ingest_desc d;
        ingest_raw_u16(name, sizes[k], v, 32, &d);
        d.brick = 32;
        check_roundtrip(&d, v, VV_TYPE_U16, sizes[k], 1);
        vv_store *s;
        vv_error e = {0};
        REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
        CHECK_EQ(vv_store_meta_get(s)->levels, want_levels[k]);
        uint32_t *v32 = malloc(n * 4);
        for (size_t i = 0; i < n; i++)
            v32[i] = v[i];
        check_pyramid(s, VV_CH_SCALAR, v32, sizes[k], 0);
        vv_store_close(s);
        free(v32);
        free(v);
    }
}

static void uniform_absent(void)
{
    /* 32^3 in bricks of 8: z < 8 is all zero (absent), 8 <= z < 16 is constant 500 (uniform),
     * the rest noise (stored). */
    const uint64_t dims[3] = {32, 32, 32};
    size_t n = 32 * 32 * 32;
    uint16_t *v = malloc(n * 2);
    uint64_t s = 3;
    for (size_t i = 0; i < n; i++) {
        uint64_t z = i / 1024;
        v[i] = z < 8 ? 0 : z < 16 ? 500 : (uint16_t)(600 + vv_test_rand(&s) % 50);
    }
    vv_ingest_desc d;
    ingest_raw_u16("ua", dims, v, 8, &d);
    d.apron = 0;
    d.apron_set = 1; /* without an apron the rows do not see their neighbours */
    check_roundtrip(&d, v, VV_TYPE_U16, dims, 1);
    vv_store *st;
    vv_error e = {0};
    REQUIRE_OK(vv_store_open(&st, d.out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_level_info *l0 = &vv_store_meta_get(st)->ch[VV_CH_SCALAR].level[0];
    CHECK_EQ(l0->absent, 16);
    CHECK_EQ(l0->uniform, 16);
    CHECK_EQ(l0->stored, 32);
    vv_brick_key k0 = {VV_CH_SCALAR, 0, 1, 1, 0}, k1 = {VV_CH_SCALAR, 0, 2, 3, 1};
    vv_brick_header h;
    uint16_t *buf = malloc(512 * 2);
    REQUIRE_OK(vv_store_brick_get(st, &k0, buf, 1024, &h, &e), &e);
    CHECK(h.state == VV_BRICK_ABSENT && buf[0] == 0);
    REQUIRE_OK(vv_store_brick_get(st, &k1, buf, 1024, &h, &e), &e);
    CHECK(h.state == VV_BRICK_UNIFORM && buf[511] == 500);
    vv_store_close(st);
    free(buf);
    free(v);
}

static void gradients(void)
{
    const uint64_t dims[3] = {30, 27, 13};
    size_t n = dims[0] * dims[1] * dims[2];
    uint16_t *v = make_volume(dims, VV_TYPE_U16, 71, 0);
    vv_ingest_desc d;
    ingest_raw_u16("g", dims, v, 8, &d);
    d.gradients = 1;
    vv_error e = {0};
    vv_ingest_report rep;
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_channel_info *gc = &vv_store_meta_get(s)->ch[VV_CH_GRADIENT];
    CHECK(gc->present && gc->type == VV_TYPE_U32 && gc->levels == 1);
    double max = 0;
    int32_t *g = malloc(n * 3 * sizeof *g);
    for (uint64_t z = 0; z < dims[2]; z++)
        for (uint64_t y = 0; y < dims[1]; y++)
            for (uint64_t x = 0; x < dims[0]; x++) {
                int32_t *gi = g + 3 * ((z * dims[1] + y) * dims[0] + x);
                vv_gradient_at(v, 2, dims, (int64_t)x, (int64_t)y, (int64_t)z, gi);
                double m = sqrt((double)gi[0] * gi[0] + (double)gi[1] * gi[1] +
                                (double)gi[2] * gi[2]);
                max = m > max ? m : max;
            }
    CHECK(fabs(gc->gradient_max - max) <= 1e-9 * max);
    uint64_t ld[3];
    uint32_t *got = read_level(s, VV_CH_GRADIENT, 0, ld);
    REQUIRE(got != NULL);
    size_t bad = 0;
    for (size_t i = 0; i < n; i++)
        bad += got[i] != vv_gradient_pack(g + 3 * i, max);
    CHECK_EQ(bad, 0);
    /* A linear ramp along x points the packed direction along +x. */
    int32_t ramp[3] = {2048, 0, 0};
    uint32_t p = vv_gradient_pack(ramp, 4096);
    CHECK_EQ(p & 0xff, 255);
    CHECK_EQ((p >> 8) & 0xff, 128);
    CHECK_EQ(p >> 24, 128);
    vv_store_close(s);
    free(got);
    free(g);
    free(v);
}

/* The filters written out naively over the whole volume in memory (the streaming code's
 * arithmetic: separable x, y then z sums in float of offsets -r..r, borders clamped, rounded
 * half up; the median of the clamped k^3 neighbourhood). */
static int64_t clamp64(int64_t v, int64_t hi)
{
    return v < 0 ? 0 : v > hi ? hi : v;
}

static uint16_t *naive_filter(const uint16_t *v, const uint64_t d[3], const vv_filter *f)
{
    const int64_t nx = (int64_t)d[0], ny = (int64_t)d[1], nz = (int64_t)d[2];
    size_t n = (size_t)(nx * ny * nz);
    uint16_t *out = malloc(n * 2);
    int r = vv_filter_reach(f);
#define AT(a, x, y, z) (a)[((size_t)(z) * (size_t)ny + (size_t)(y)) * (size_t)nx + (size_t)(x)]
    if (f->kind == VV_FILTER_GAUSSIAN) {
        float w[64], *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b);
        double sum = 0;
        for (int j = -r; j <= r; j++)
            sum += exp(-(double)j * j / (2 * f->sigma * f->sigma));
        for (int j = -r; j <= r; j++)
            w[j + r] = (float)(exp(-(double)j * j / (2 * f->sigma * f->sigma)) / sum);
        for (int64_t z = 0; z < nz; z++)
            for (int64_t y = 0; y < ny; y++)
                for (int64_t x = 0; x < nx; x++) {
                    float t = 0;
                    for (int j = -r; j <= r; j++)
                        t += w[j + r] * (float)AT(v, clamp64(x + j, nx - 1), y, z);
                    AT(a, x, y, z) = t;
                }
        for (int64_t z = 0; z < nz; z++)
            for (int64_t y = 0; y < ny; y++)
                for (int64_t x = 0; x < nx; x++) {
                    float t = 0;
                    for (int j = -r; j <= r; j++)
                        t += w[j + r] * AT(a, x, clamp64(y + j, ny - 1), z);
                    AT(b, x, y, z) = t;
                }
        for (int64_t z = 0; z < nz; z++)
            for (int64_t y = 0; y < ny; y++)
                for (int64_t x = 0; x < nx; x++) {
                    float t = 0;
                    for (int j = -r; j <= r; j++)
                        t += w[j + r] * AT(b, x, y, clamp64(z + j, nz - 1));
                    float q = floorf(t + 0.5f);
                    AT(out, x, y, z) = (uint16_t)(q < 0 ? 0 : q > 65535 ? 65535 : q);
                }
        free(a);
        free(b);
    } else {
        int k = 2 * r + 1, m = k * k * k;
        uint32_t nb[125];
        for (int64_t z = 0; z < nz; z++)
            for (int64_t y = 0; y < ny; y++)
                for (int64_t x = 0; x < nx; x++) {
                    int c = 0;
                    for (int dz = -r; dz <= r; dz++)
                        for (int dy = -r; dy <= r; dy++)
                            for (int dx = -r; dx <= r; dx++)
                                nb[c++] = AT(v, clamp64(x + dx, nx - 1), clamp64(y + dy, ny - 1),
                                             clamp64(z + dz, nz - 1));
                    for (int i = 1; i < m; i++) /* insertion sort: a different way there */
                        for (int j = i; j > 0 && nb[j - 1] > nb[j]; j--) {
                            uint32_t t = nb[j];
                            nb[j] = nb[j - 1];
                            nb[j - 1] = t;
                        }
                    AT(out, x, y, z) = (uint16_t)nb[m / 2];
                }
    }
#undef AT
    return out;
}

/* Every level of the scan and the gradient channel of two stores, equal. */
static size_t stores_differ(const char *a, const char *b)
{
    vv_store *sa, *sb;
    vv_error e = {0};
    if (vv_store_open(&sa, a, VV_STORE_RDONLY, 0, &e) != VV_OK)
        return 1;
    if (vv_store_open(&sb, b, VV_STORE_RDONLY, 0, &e) != VV_OK) {
        vv_store_close(sa);
        return 1;
    }
    size_t bad = 0;
    const vv_store_meta *m = vv_store_meta_get(sa);
    for (int c = 0; c < VV_CH_COUNT; c++)
        for (int l = 0; m->ch[c].present && l < m->ch[c].levels; l++) {
            uint64_t da[3], db[3];
            uint32_t *x = read_level(sa, c, l, da), *y = read_level(sb, c, l, db);
            size_t n = da[0] * da[1] * da[2];
            if (x == NULL || y == NULL || memcmp(da, db, sizeof da) != 0)
                bad++;
            else
                for (size_t i = 0; i < n; i++)
                    bad += x[i] != y[i];
            free(x);
            free(y);
        }
    vv_store_close(sa);
    vv_store_close(sb);
    return bad;
}

/* Filters at ingest: level 0 equals the naive filter of the input, exactly; the store of a
 * filtered ingest equals the plain ingest of the filtered volume in every level and in the
 * gradient channel; reading in columns (--tile 2) gives the same store; the meta records
 * the filter; bad filters are refused. */
static void filters(void)
{
    const uint64_t dims[3] = {45, 38, 37};
    size_t n = dims[0] * dims[1] * dims[2];
    uint16_t *v = make_volume(dims, VV_TYPE_U16, 91, 0);
    static const char *specs[] = {"gaussian:1.2", "median:3", "median:5", "gaussian:0.6"};
    for (int k = 0; k < 4; k++) {
        vv_filter f;
        vv_error e = {0};
        REQUIRE_OK(vv_filter_parse(specs[k], &f, &e), &e);
        char name[32], ref[32], col[32];
        snprintf(name, sizeof name, "flt%d", k);
        vv_ingest_desc d;
        ingest_raw_u16(name, dims, v, 8, &d);
        d.filter = f;
        d.gradients = 1;
        vv_ingest_report rep;
        REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
        vv_store *s;
        REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
        CHECK(strcmp(vv_store_meta_get(s)->filter, specs[k]) == 0);
        uint64_t ld[3];
        uint32_t *got = read_level(s, VV_CH_SCALAR, 0, ld);
        vv_store_close(s);
        uint16_t *want = naive_filter(v, dims, &f);
        REQUIRE(got != NULL && want != NULL);
        size_t bad = 0, changed = 0;
        for (size_t i = 0; i < n; i++) {
            bad += got[i] != want[i];
            changed += want[i] != v[i];
        }
        CHECK_EQ(bad, 0);
        CHECK(changed > n / 4); /* the filter did something */
        /* The filtered volume ingested plainly: the same store. */
        snprintf(ref, sizeof ref, "fref%d", k);
        vv_ingest_desc dr;
        ingest_raw_u16(ref, dims, want, 8, &dr);
        dr.gradients = 1;
        REQUIRE_OK(vv_ingest_run(&dr, &rep, &e), &e);
        char pa[4300], pb[4300];
        snprintf(pa, sizeof pa, "%s", d.out);
        snprintf(pb, sizeof pb, "%s", dr.out);
        CHECK_EQ(stores_differ(pa, pb), 0);
        /* In columns of 2x2 bricks (the margin grows by the filter's reach). */
        snprintf(col, sizeof col, "fcol%d", k);
        vv_ingest_desc dc;
        ingest_raw_u16(col, dims, v, 8, &dc);
        dc.filter = f;
        dc.gradients = 1;
        dc.tile = 2;
        REQUIRE_OK(vv_ingest_run(&dc, &rep, &e), &e);
        CHECK(rep.tile[0] == 2 && rep.tile[1] == 2);
        snprintf(pb, sizeof pb, "%s", dc.out);
        CHECK_EQ(stores_differ(pa, pb), 0);
        free(got);
        free(want);
    }
    vv_filter f;
    vv_error e = {0};
    CHECK_EQ(vv_filter_parse("gaussian:9", &f, &e), VV_EINVAL);
    CHECK_EQ(vv_filter_parse("median:4", &f, &e), VV_EINVAL);
    vv_error_clear(&e);
    CHECK_EQ(vv_filter_parse("box:3", &f, &e), VV_EINVAL);
    CHECK(strstr(e.msg, "gaussian:SIGMA or median:3|5") != NULL);
    free(v);
}

static void refusals(void)
{
    const uint64_t dims[3] = {64, 64, 8};
    uint16_t *v = make_volume(dims, VV_TYPE_U16, 81, 0);
    vv_ingest_desc d;
    ingest_raw_u16("r", dims, v, 8, &d);
    /* A budget too small names the minimum and leaves nothing behind. */
    d.memory_bytes = 1 << 20;
    vv_error e = {0};
    vv_ingest_report rep;
    CHECK(vv_ingest_run(&d, &rep, &e) == VV_EBUDGET);
    CHECK(strstr(e.msg, "needs at least") != NULL);
    struct stat st;
    CHECK(stat(d.out, &st) != 0);
    /* Labels on another grid. */
    d.memory_bytes = 0;
    const uint64_t ld[3] = {64, 63, 8};
    uint8_t *lab = calloc(64 * 63 * 8, 1);
    write_file(vv_test_path("l.raw"), lab, 64 * 63 * 8, NULL, 0);
    d.labels = d.scalar;
    d.labels.path = vv_test_path("l.raw");
    d.labels.type = VV_TYPE_U8;
    memcpy(d.labels.dims, ld, sizeof ld);
    vv_error_clear(&e);
    CHECK(vv_ingest_run(&d, &rep, &e) == VV_EMISMATCH);
    CHECK(strstr(e.msg, "does not match") != NULL);
    CHECK(stat(d.out, &st) != 0);
    /* u32 labels: stored as u32, exactly, past 16 bits too. (Paths of their own: the
     * helper's buffers are reused.) */
    char scan[4300], l32p[4300], l64p[4300], i64p[4300];
    snprintf(scan, sizeof scan, "%s", d.scalar.path);
    snprintf(l32p, sizeof l32p, "%s", vv_test_path("l32.raw"));
    snprintf(l64p, sizeof l64p, "%s", vv_test_path("l64.raw"));
    snprintf(i64p, sizeof i64p, "%s", vv_test_path("i64.raw"));
    d.scalar.path = scan;
    uint32_t *l32 = calloc(64 * 64 * 8, 4);
    l32[5] = 65535;
    l32[64 * 64 * 5 + 7] = 4000000000u;
    write_file(l32p, l32, 64 * 64 * 8 * 4, NULL, 0);
    d.labels.path = l32p;
    d.labels.type = VV_TYPE_U32;
    memcpy(d.labels.dims, dims, sizeof dims);
    vv_error_clear(&e);
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
    CHECK(vv_store_meta_get(s)->ch[VV_CH_LABEL].type == VV_TYPE_U32);
    CHECK(vv_store_meta_get(s)->ch[VV_CH_LABEL].vmax == 4000000000u);
    vv_store_close(s);
    /* u64 and i64: accepted while the ids fit in 32 bits, the first that does not named. */
    uint64_t *l64 = calloc(64 * 64 * 8, 8);
    l64[9] = 4294967295u;
    write_file(l64p, l64, 64 * 64 * 8 * 8, NULL, 0);
    d.labels.path = l64p;
    d.labels.type = VV_TYPE_U64;
    d.out = vv_test_path("r64.vv");
    vv_error_clear(&e);
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
    CHECK(vv_store_meta_get(s)->ch[VV_CH_LABEL].vmax == 4294967295u);
    vv_store_close(s);
    l64[64 * 64 * 5 + 7] = 4294967296ull;
    l64[64 * 64 * 6] = 1ull << 40;
    write_file(l64p, l64, 64 * 64 * 8 * 8, NULL, 0);
    d.out = vv_test_path("r2.vv");
    vv_error_clear(&e);
    CHECK(vv_ingest_run(&d, &rep, &e) == VV_ERANGE);
    CHECK(strstr(e.msg, "4294967296") != NULL && strstr(e.msg, "(7,0,5)") != NULL);
    CHECK(stat(d.out, &st) != 0);
    int64_t *i64 = calloc(64 * 64 * 8, 8);
    i64[64 * 3 + 2] = -3;
    write_file(i64p, i64, 64 * 64 * 8 * 8, NULL, 0);
    d.labels.path = i64p;
    d.labels.type = VV_TYPE_I64;
    vv_error_clear(&e);
    CHECK(vv_ingest_run(&d, &rep, &e) == VV_ERANGE);
    CHECK(strstr(e.msg, "label -3 at voxel (2,3,0)") != NULL);
    free(l64);
    free(i64);
    char partial[4300];
    snprintf(partial, sizeof partial, "%s.partial", d.out);
    CHECK(stat(partial, &st) != 0);
    free(v);
    free(lab);
    free(l32);
}

static void label_tables(void)
{
    const char *txt = "# comment\n0\tUnclassified\n1 Precentral_L 2001\n2 Hippo 10 200 30\n";
    write_file(vv_test_path("t.txt"), txt, strlen(txt), NULL, 0);
    uint8_t lut[768];
    for (int i = 0; i < 256; i++) {
        lut[i] = (uint8_t)i;
        lut[256 + i] = (uint8_t)(255 - i);
        lut[512 + i] = 7;
    }
    write_file(vv_test_path("t.lut"), lut, 768, NULL, 0);
    vv_label *l;
    size_t n;
    vv_error e = {0};
    REQUIRE_OK(vv_label_table_read(vv_test_path("t.txt"), NULL, &l, &n, &e), &e);
    REQUIRE(n == 3);
    CHECK(l[0].id == 0 && strcmp(l[0].name, "Unclassified") == 0);
    CHECK(l[1].id == 1 && strcmp(l[1].name, "Precentral_L") == 0);
    CHECK(l[1].has_rgb && l[1].rgb[0] == 1 && l[1].rgb[1] == 254 && l[1].rgb[2] == 7);
    CHECK(l[2].has_rgb && l[2].rgb[0] == 10 && l[2].rgb[1] == 200); /* the file's own colour */
    free(l);
    const char *bad = "1 ok\nnot-a-number name\n";
    write_file(vv_test_path("bad.txt"), bad, strlen(bad), NULL, 0);
    CHECK(vv_label_table_read(vv_test_path("bad.txt"), NULL, &l, &n, &e) == VV_EFORMAT);
    CHECK(strstr(e.msg, "bad.txt:2") != NULL);
}

/* A file a Debian package ships: a failed check naming the package when it is missing. */
static int have_package_file(const char *path, const char *package)
{
    struct stat st;
    if (stat(path, &st) == 0)
        return 1;
    fprintf(stderr, "%s is missing: install Debian's %s\n", path, package);
    CHECK(0);
    return 0;
}

static void real_mricron(void)
{
    /* ch2better from Debian's mricron-data: 301x370x316 u8, 0.5 mm. */
    const char *path = "/usr/share/mricron/templates/ch2better.nii.gz";
    if (!have_package_file(path, "mricron-data"))
        return;
    nifti_set_debug_level(0);
    nifti_image *nim = nifti_image_read(path, 1);
    REQUIRE(nim != NULL && nim->datatype == DT_UINT8);
    uint64_t dims[3] = {(uint64_t)nim->nx, (uint64_t)nim->ny, (uint64_t)nim->nz};
    CHECK(dims[0] == 301 && dims[1] == 370 && dims[2] == 316);
    vv_ingest_desc d = base_desc(path, vv_test_path("ch2better.vv"));
    d.brick = 32;
    check_roundtrip(&d, nim->data, VV_TYPE_U8, dims, 1);
    vv_store *s;
    vv_error e = {0};
    REQUIRE_OK(vv_store_open(&s, d.out, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *m = vv_store_meta_get(s);
    CHECK(fabs(m->spacing[0] - 0.5) < 1e-6 && m->levels == 5);
    vv_store_close(s);
    nifti_image_free(nim);
}

static vv_type nifti_type(int dt)
{
    switch (dt) {
    case DT_UINT8:
        return VV_TYPE_U8;
    case DT_INT16:
        return VV_TYPE_I16;
    case DT_UINT16:
        return VV_TYPE_U16;
    case DT_FLOAT32:
        return VV_TYPE_F32;
    default:
        return VV_TYPE_UNKNOWN;
    }
}

/* The NIfTI files Debian's python3-nibabel ships for its own tests: big-endian integers and
 * floats, 4D series, NIfTI-2; each ingested (one time point of a series) and compared voxel
 * for voxel with what niftilib reads from the same file. A NIfTI-2 header without its image
 * file is refused naming the file. */
static void nibabel_files(void)
{
    const char *dir = "/usr/lib/python3/dist-packages/nibabel/tests/data";
    if (!have_package_file(dir, "python3-nibabel"))
        return;
    struct stat st;
    const struct {
        const char *name;
        int time;    /* -1: 3D */
        int version; /* header: 1 or 2 */
        int big;     /* big-endian */
    } files[] = {{"anatomical.nii", -1, 1, 1},      {"reoriented_anat_moved.nii", -1, 1, 1},
                 {"standard.nii.gz", -1, 1, 0},     {"example4d.nii.gz", 1, 1, 0},
                 {"example_nifti2.nii.gz", 1, 2, 0}, {"functional.nii", 7, 1, 0}};
    nifti_set_debug_level(0);
    for (size_t k = 0; k < sizeof files / sizeof files[0]; k++) {
        char path[512], out[64];
        snprintf(path, sizeof path, "%s/%s", dir, files[k].name);
        snprintf(out, sizeof out, "nib%zu.vv", k);
        CHECK_EQ(nifti_header_size(path), files[k].big ? (files[k].version == 2 ? 0x1c020000
                                                                                : 0x5c010000)
                                                       : (files[k].version == 2 ? 540 : 348));
        nifti_image *nim = nifti_image_read(path, 1);
        REQUIRE(nim != NULL);
        vv_type t = nifti_type(nim->datatype);
        CHECK(t != VV_TYPE_UNKNOWN);
        CHECK_EQ(files[k].time >= 0, nim->nt > 1);
        uint64_t dims[3] = {(uint64_t)nim->nx, (uint64_t)nim->ny, (uint64_t)nim->nz};
        size_t vol = (size_t)(dims[0] * dims[1] * dims[2]) * (size_t)nim->nbyper;
        vv_ingest_desc d = base_desc(path, vv_test_path(out));
        if (files[k].time >= 0) {
            d.scalar.time_set = 1;
            d.scalar.time = (uint64_t)files[k].time;
        }
        fprintf(stderr, "%s: %llux%llux%llu, %lld time points, %s, scale %g offset %g\n",
                files[k].name, (unsigned long long)dims[0], (unsigned long long)dims[1],
                (unsigned long long)dims[2], (long long)nim->nt, vv_type_name(t),
                nim->scl_slope, nim->scl_inter);
        /* Values in original units: the file's scaling applied (functional.nii has one). */
        int scaled = nim->scl_slope != 0 && isfinite(nim->scl_slope) &&
                     (nim->scl_slope != 1 || nim->scl_inter != 0);
        size_t t0 = files[k].time > 0 ? (size_t)files[k].time : 0;
        const uint8_t *first = (const uint8_t *)nim->data + vol * t0;
        check_scaled(&d, first, t, dims, t != VV_TYPE_F32 && !scaled,
                     scaled ? nim->scl_slope : 1.0, scaled ? nim->scl_inter : 0.0);
        nifti_image_free(nim);
    }
    char path[512];
    snprintf(path, sizeof path, "%s/nifti2.hdr", dir);
    vv_ingest_desc d = base_desc(path, vv_test_path("nib-hdr.vv"));
    vv_error e = {0};
    vv_ingest_report rep;
    CHECK(vv_ingest_run(&d, &rep, &e) != VV_OK);
    CHECK(strstr(e.msg, "nifti2.img") != NULL);
    fprintf(stderr, "%s\n", e.msg);
    CHECK(stat(vv_test_path("nib-hdr.vv"), &st) != 0);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"readers_raw", readers_raw},       {"readers_nrrd", readers_nrrd},
        {"readers_nifti", readers_nifti},   {"readers_mhd", readers_mhd},
        {"readers_nifti_nd", readers_nifti_nd}, {"readers_tiff_formats", readers_tiff_formats},
        {"readers_tiff", readers_tiff},     {"pyramid_levels", pyramid_levels},
        {"label_rule", label_rule},         {"odd_sizes", odd_sizes},
        {"uniform_absent", uniform_absent}, {"gradients", gradients},
        {"refusals", refusals},
        {"filters", filters},             {"label_tables", label_tables},
        {"real_mricron", real_mricron},     {"nibabel_files", nibabel_files},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
