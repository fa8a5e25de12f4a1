/* Reader dispatch, the byte stream, raw files and MetaImage headers. */
#define _GNU_SOURCE
#include "preprocess_private.h"
#include "dicom_series.h"

#include <dirent.h>
#include <glob.h>

#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define STREAM_IN_BYTES (1u << 20)

int vv__stream_open(vv__stream *st, const char *path, uint64_t file_offset, int compressed,
                    uint64_t skip, vv_error *err)
{
    memset(st, 0, sizeof *st);
    st->fd = open(path, O_RDONLY | O_CLOEXEC);
    if (st->fd < 0)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
    st->path = strdup(path);
    st->file_offset = file_offset;
    st->compressed = compressed;
    st->skip = skip;
    return vv__stream_rewind(st, err);
}

static int stream_fill(vv__stream *st, vv_error *err)
{
    ssize_t n = read(st->fd, st->in, st->in_cap);
    if (n < 0)
        return vv_error_set(err, VV_EIO, errno, "%s: read failed: %s", st->path,
                            strerror(errno));
    st->zs.next_in = st->in;
    st->zs.avail_in = (uInt)n;
    return (int)n;
}

static int stream_raw_read(vv__stream *st, uint8_t *buf, size_t n, size_t *got, vv_error *err)
{
    *got = 0;
    if (!st->compressed) {
        while (*got < n) {
            ssize_t r = read(st->fd, buf + *got, n - *got);
            if (r < 0 && errno == EINTR)
                continue;
            if (r < 0)
                return vv_error_set(err, VV_EIO, errno, "%s: read failed: %s", st->path,
                                    strerror(errno));
            if (r == 0)
                break;
            *got += (size_t)r;
        }
        return VV_OK;
    }
    st->zs.next_out = buf;
    st->zs.avail_out = (uInt)n;
    while (st->zs.avail_out > 0) {
        if (st->zs.avail_in == 0) {
            int r = stream_fill(st, err);
            if (r < 0)
                return VV_EIO;
            if (r == 0)
                break;
        }
        int zr = inflate(&st->zs, Z_NO_FLUSH);
        if (zr == Z_STREAM_END)
            break;
        if (zr != Z_OK && zr != Z_BUF_ERROR)
            return vv_error_set(err, VV_EFORMAT, zr, "%s: compressed data is corrupt (%s)",
                                st->path, st->zs.msg ? st->zs.msg : "zlib error");
    }
    *got = n - st->zs.avail_out;
    return VV_OK;
}

int vv__stream_read(vv__stream *st, void *buf, size_t n, vv_error *err)
{
    size_t got = 0;
    int rc = stream_raw_read(st, buf, n, &got, err);
    if (rc != VV_OK)
        return rc;
    if (got < n)
        return vv_error_set(err, VV_EIO, 0, "%s: data ends after %llu bytes (truncated file?)",
                            st->path, (unsigned long long)(st->got + got));
    st->got += n;
    return VV_OK;
}

int vv__stream_rewind(vv__stream *st, vv_error *err)
{
    st->got = 0;
    if (lseek(st->fd, (off_t)st->file_offset, SEEK_SET) < 0)
        return vv_error_set(err, VV_EIO, errno, "%s: seek failed: %s", st->path,
                            strerror(errno));
    if (!st->compressed)
        return VV_OK;
    if (st->zinit)
        inflateEnd(&st->zs);
    memset(&st->zs, 0, sizeof st->zs);
    if (st->in == NULL) {
        st->in_cap = STREAM_IN_BYTES;
        st->in = malloc(st->in_cap);
        if (st->in == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    /* 15 + 32: accept both zlib (MetaImage) and gzip (NIfTI, NRRD) headers. */
    if (inflateInit2(&st->zs, 15 + 32) != Z_OK)
        return vv_error_set(err, VV_ENOMEM, 0, "zlib failed to initialise");
    st->zinit = 1;
    uint8_t tmp[65536];
    uint64_t left = st->skip;
    while (left > 0) {
        size_t chunk = left < sizeof tmp ? (size_t)left : sizeof tmp;
        size_t got;
        int rc = stream_raw_read(st, tmp, chunk, &got, err);
        if (rc != VV_OK)
            return rc;
        if (got < chunk)
            return vv_error_set(err, VV_EIO, 0, "%s: data ends inside its header", st->path);
        left -= chunk;
    }
    return VV_OK;
}

void vv__stream_close(vv__stream *st)
{
    if (st->zinit)
        inflateEnd(&st->zs);
    if (st->path)
        close(st->fd);
    free(st->in);
    free(st->path);
    memset(st, 0, sizeof *st);
}

int vv__check_dims(const uint64_t dims[3], vv_type type, const char *path, vv_error *err)
{
    if (type == VV_TYPE_UNKNOWN)
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: unsupported voxel type", path);
    uint64_t n = 1;
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 1 || dims[a] > (1u << 21))
            return vv_error_set(err, VV_EFORMAT, 0, "%s: dimension %d is %llu (must be 1..%u)",
                                path, a, (unsigned long long)dims[a], 1u << 21);
        n *= dims[a];
        if (n > VV_MAX_VOXELS)
            return vv_error_set(err, VV_ERANGE, 0,
                                "%s: %llux%llux%llu voxels exceed the limit of 2^40", path,
                                (unsigned long long)dims[0], (unsigned long long)dims[1],
                                (unsigned long long)dims[2]);
    }
    return VV_OK;
}

int vv__check_file_size(const char *path, uint64_t offset, uint64_t need, int exact,
                        vv_error *err)
{
    struct stat st;
    if (stat(path, &st) != 0)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
    if (!S_ISREG(st.st_mode))
        return vv_error_set(err, VV_EIO, 0, "%s: not a regular file", path);
    uint64_t have = (uint64_t)st.st_size;
    if (have < offset + need || (exact && have != offset + need))
        return vv_error_set(err, VV_EMISMATCH, 0,
                            "%s: file is %llu bytes but the header/dims need %llu (%llu header + "
                            "%llu data)",
                            path, (unsigned long long)have, (unsigned long long)(offset + need),
                            (unsigned long long)offset, (unsigned long long)need);
    return VV_OK;
}

char *vv__path_relative(const char *header_path, const char *name)
{
    if (name[0] == '/')
        return strdup(name);
    const char *slash = strrchr(header_path, '/');
    if (slash == NULL)
        return strdup(name);
    char *out = NULL;
    if (asprintf(&out, "%.*s/%s", (int)(slash - header_path), header_path, name) < 0)
        return NULL;
    return out;
}

int vv_reader_parse_raw_type(const char *text, vv_type *type, int *big_endian)
{
    char base[16];
    size_t n = strlen(text);
    *big_endian = 0;
    if (n >= sizeof base)
        return VV_EINVAL;
    memcpy(base, text, n + 1);
    if (n > 2 && strcmp(base + n - 2, "be") == 0) {
        *big_endian = 1;
        base[n - 2] = '\0';
    } else if (n > 2 && strcmp(base + n - 2, "le") == 0) {
        base[n - 2] = '\0';
    }
    *type = vv_type_parse(base);
    return *type == VV_TYPE_UNKNOWN ? VV_EINVAL : VV_OK;
}

static int host_big_endian(void)
{
    return __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__;
}

int vv__reader_open_raw(vv_reader *r, const vv_reader_desc *d, vv_error *err)
{
    vv_volume_info *in = &r->info;
    memcpy(in->dims, d->dims, sizeof in->dims);
    in->type = d->type;
    int rc = vv__check_dims(in->dims, in->type, d->path, err);
    if (rc != VV_OK)
        return rc;
    for (int a = 0; a < 3; a++) {
        if (d->spacing[a] < 0)
            return vv_error_set(err, VV_EINVAL, 0, "%s: spacing must be positive", d->path);
        in->spacing[a] = d->spacing[a] > 0 ? d->spacing[a] : 1.0;
    }
    snprintf(in->unit, sizeof in->unit, "%s", d->unit ? d->unit : "mm");
    snprintf(in->format, sizeof in->format, "raw");
    uint64_t bytes = in->dims[0] * in->dims[1] * in->dims[2] * vv_type_size(in->type);
    rc = vv__check_file_size(d->path, d->header_bytes, bytes, 1, err);
    if (rc != VV_OK)
        return rc;
    r->swap = vv_type_size(in->type) > 1 && d->big_endian != host_big_endian();
    return vv__stream_open(&r->st, d->path, d->header_bytes, 0, 0, err);
}

/* MetaImage: "Key = Value" lines, ending with ElementDataFile. */
static vv_type met_type(const char *v)
{
    static const struct {
        const char *name;
        vv_type type;
    } map[] = {{"MET_UCHAR", VV_TYPE_U8},  {"MET_CHAR", VV_TYPE_I8},   {"MET_USHORT", VV_TYPE_U16},
               {"MET_SHORT", VV_TYPE_I16}, {"MET_UINT", VV_TYPE_U32},  {"MET_INT", VV_TYPE_I32},
               {"MET_FLOAT", VV_TYPE_F32}, {"MET_DOUBLE", VV_TYPE_F64},
               {"MET_ULONG_LONG", VV_TYPE_U64}, {"MET_LONG_LONG", VV_TYPE_I64}};
    for (size_t i = 0; i < sizeof map / sizeof map[0]; i++)
        if (strcmp(v, map[i].name) == 0)
            return map[i].type;
    return VV_TYPE_UNKNOWN;
}

static char *trim(char *s)
{
    while (isspace((unsigned char)*s))
        s++;
    char *e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1]))
        *--e = '\0';
    return s;
}

static int is_true(const char *v)
{
    return strcasecmp(v, "true") == 0 || strcmp(v, "1") == 0;
}

int vv__reader_open_mhd(vv_reader *r, const char *path, vv_error *err)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
    vv_volume_info *in = &r->info;
    int ndims = 0, msb = 0, compressed = 0, have_dims = 0, channels = 1;
    int have_dir = 0, have_origin = 0;
    double dir[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, origin[3] = {0, 0, 0};
    long long header_size = 0;
    char datafile[1024] = "";
    char line[4096];
    int rc = VV_OK;
    in->spacing[0] = in->spacing[1] = in->spacing[2] = 1.0;
    snprintf(in->unit, sizeof in->unit, "mm");
    snprintf(in->format, sizeof in->format, "metaimage");
    int lines = 0;
    while (rc == VV_OK && fgets(line, sizeof line, f)) {
        if (++lines > 1000) {
            rc = vv_error_set(err, VV_EFORMAT, 0, "%s: header has no ElementDataFile", path);
            break;
        }
        char *eq = strchr(line, '=');
        if (eq == NULL)
            continue;
        *eq = '\0';
        char *k = trim(line), *v = trim(eq + 1);
        if (strcmp(k, "NDims") == 0) {
            ndims = atoi(v);
        } else if (strcmp(k, "DimSize") == 0) {
            uint64_t d[3] = {1, 1, 1};
            int got = 0;
            char *p = v;
            while (got < 3 && *p) {
                char *end;
                errno = 0;
                long long x = strtoll(p, &end, 10);
                if (end == p)
                    break;
                if (errno != 0 || x < 1) {
                    rc = vv_error_set(err, VV_EFORMAT, 0, "%s: DimSize '%s' is not positive",
                                      path, v);
                    break;
                }
                d[got++] = (uint64_t)x;
                p = end;
            }
            memcpy(in->dims, d, sizeof d);
            have_dims = got;
        } else if (strcmp(k, "ElementSpacing") == 0 || strcmp(k, "ElementSize") == 0) {
            double s[3] = {1, 1, 1};
            int got = sscanf(v, "%lf %lf %lf", &s[0], &s[1], &s[2]);
            for (int a = 0; a < got; a++) {
                if (!(s[a] > 0)) {
                    rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %s must be positive", path, k);
                    break;
                }
                in->spacing[a] = s[a];
            }
        } else if (strcmp(k, "TransformMatrix") == 0 || strcmp(k, "Rotation") == 0 ||
                   strcmp(k, "Orientation") == 0) {
            int got = sscanf(v, "%lf %lf %lf %lf %lf %lf %lf %lf %lf", &dir[0], &dir[1],
                             &dir[2], &dir[3], &dir[4], &dir[5], &dir[6], &dir[7], &dir[8]);
            if (got != 9 && !(got == 4 && ndims == 2))
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %s wants 9 numbers, got '%s'", path,
                                  k, v);
            if (got == 4) { /* a 2D image: the 2 x 2 matrix, z along z */
                double d2[4] = {dir[0], dir[1], dir[2], dir[3]};
                double d3[9] = {d2[0], d2[1], 0, d2[2], d2[3], 0, 0, 0, 1};
                memcpy(dir, d3, sizeof d3);
            }
            have_dir = 1;
        } else if (strcmp(k, "Offset") == 0 || strcmp(k, "Origin") == 0 ||
                   strcmp(k, "Position") == 0) {
            int got = sscanf(v, "%lf %lf %lf", &origin[0], &origin[1], &origin[2]);
            if (got < 2)
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %s wants 3 numbers, got '%s'", path,
                                  k, v);
            have_origin = 1;
        } else if (strcmp(k, "ElementType") == 0) {
            in->type = met_type(v);
            if (in->type == VV_TYPE_UNKNOWN)
                rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: unsupported ElementType %s",
                                  path, v);
        } else if (strcmp(k, "ElementByteOrderMSB") == 0 ||
                   strcmp(k, "BinaryDataByteOrderMSB") == 0) {
            msb = is_true(v);
        } else if (strcmp(k, "CompressedData") == 0) {
            compressed = is_true(v);
        } else if (strcmp(k, "HeaderSize") == 0) {
            header_size = atoll(v);
        } else if (strcmp(k, "ElementNumberOfChannels") == 0) {
            channels = atoi(v);
        } else if (strcmp(k, "ElementDataFile") == 0) {
            snprintf(datafile, sizeof datafile, "%s", v);
            break;
        }
    }
    long data_pos = ftell(f);
    fclose(f);
    if (rc != VV_OK)
        return rc;
    /* ITK's convention: TransformMatrix lists the i axis's direction, then j's, then k's, in
     * its physical space (LPS); Offset is the position of the first voxel's centre. */
    if (have_dir || have_origin) {
        vv_transform *t = &in->world;
        memset(t, 0, sizeof *t);
        for (int a = 0; a < 3; a++) {
            for (int k = 0; k < 3; k++)
                t->m[4 * a + k] = dir[3 * k + a] * in->spacing[k];
            t->m[4 * a + 3] = origin[a];
        }
        snprintf(t->space, sizeof t->space, "LPS");
        t->known = 1;
        if (vv_transform_check(t) != VV_OK)
            return vv_error_set(err, VV_EFORMAT, 0,
                                "%s: TransformMatrix is singular or not finite", path);
    }
    if (datafile[0] == '\0' || in->type == VV_TYPE_UNKNOWN || have_dims < 2)
        return vv_error_set(err, VV_EFORMAT, 0,
                            "%s: not a MetaImage header (need DimSize, ElementType and "
                            "ElementDataFile)",
                            path);
    if (ndims != 0 && (ndims < 2 || ndims > 3))
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: NDims %d (only 2 or 3)", path, ndims);
    if (channels != 1)
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: %d channels per voxel (only 1)", path,
                            channels);
    if (strstr(datafile, "%") || strncmp(datafile, "LIST", 4) == 0)
        return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: multi-file data is not supported",
                            path);
    rc = vv__check_dims(in->dims, in->type, path, err);
    if (rc != VV_OK)
        return rc;
    uint64_t bytes = in->dims[0] * in->dims[1] * in->dims[2] * vv_type_size(in->type);
    char *data = strcmp(datafile, "LOCAL") == 0 ? strdup(path) : vv__path_relative(path, datafile);
    if (data == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    uint64_t offset = strcmp(datafile, "LOCAL") == 0 ? (uint64_t)data_pos : 0;
    if (header_size > 0)
        offset += (uint64_t)header_size;
    if (!compressed) {
        struct stat sb;
        if (header_size == -1 && stat(data, &sb) == 0 && (uint64_t)sb.st_size >= bytes)
            offset = (uint64_t)sb.st_size - bytes;
        rc = vv__check_file_size(data, offset, bytes, 0, err);
    }
    r->swap = vv_type_size(in->type) > 1 && msb != host_big_endian();
    if (rc == VV_OK)
        rc = vv__stream_open(&r->st, data, offset, compressed, 0, err);
    free(data);
    return rc;
}

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcasecmp(s + n - m, suffix) == 0;
}

/* A Zarr array or (OME-)Zarr group: a folder named *.zarr, or one holding zarr.json,
 * .zarray or .zattrs. */
static int is_zarr(const char *path, int is_dir)
{
    if (!is_dir)
        return 0;
    size_t n = strlen(path);
    while (n > 1 && path[n - 1] == '/')
        n--;
    if (n >= 5 && strncasecmp(path + n - 5, ".zarr", 5) == 0)
        return 1;
    static const char *const names[] = {"zarr.json", ".zarray", ".zattrs", ".zgroup"};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        char p[4200];
        struct stat st;
        snprintf(p, sizeof p, "%.*s/%s", (int)n, path, names[i]);
        if (stat(p, &st) == 0)
            return 1;
    }
    return 0;
}

/* A DICOM input: @LIST, a .dcm file, a DICOM Part 10 file, a folder one of whose first
 * files is one, or a glob whose first match is one. */
static int is_dicom(const char *path, int is_dir)
{
    if (path[0] == '@' || ends_with(path, ".dcm") || (!is_dir && vv__dicom_magic(path)))
        return 1;
    int found = 0;
    if (is_dir) {
        /* Any of the first files read (a folder may hold notes or a DICOMDIR beside). */
        DIR *dir = opendir(path);
        struct dirent *e;
        int looked = 0;
        while (dir && !found && looked < 16 && (e = readdir(dir)) != NULL) {
            if (e->d_name[0] == '.' || strcmp(e->d_name, "DICOMDIR") == 0)
                continue;
            char p[4400];
            snprintf(p, sizeof p, "%s/%s", path, e->d_name);
            found = vv__dicom_magic(p);
            looked++;
        }
        if (dir)
            closedir(dir);
    } else if (strpbrk(path, "*?[")) {
        glob_t g;
        if (glob(path, 0, NULL, &g) == 0 && g.gl_pathc > 0)
            found = vv__dicom_magic(g.gl_pathv[0]);
        globfree(&g);
    }
    return found;
}

int vv_reader_open(vv_reader **out, const vv_reader_desc *d, vv_error *err)
{
    *out = NULL;
    if (d->path == NULL)
        return vv_error_set(err, VV_EINVAL, 0, "no input file given");
    vv_reader *r = calloc(1, sizeof *r);
    if (r == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    r->path = strdup(d->path);
    r->info.scale = 1.0;
    struct stat sb;
    int is_dir = stat(d->path, &sb) == 0 && S_ISDIR(sb.st_mode);
    int rc;
    if (d->raw)
        rc = vv__reader_open_raw(r, d, err);
    else if (ends_with(d->path, ".nrrd") || ends_with(d->path, ".nhdr"))
        rc = vv__reader_open_nrrd(r, d->path, err);
    else if (ends_with(d->path, ".nii") || ends_with(d->path, ".nii.gz") ||
             ends_with(d->path, ".hdr") || ends_with(d->path, ".hdr.gz"))
        rc = vv__reader_open_nifti(r, d, err);
    else if (ends_with(d->path, ".mhd") || ends_with(d->path, ".mha"))
        rc = vv__reader_open_mhd(r, d->path, err);
    else if (is_zarr(d->path, is_dir))
        rc = vv__reader_open_zarr(r, d, err);
    else if (is_dicom(d->path, is_dir))
        rc = vv__reader_open_dicom(r, d, err);
    else if (is_dir || ends_with(d->path, ".tif") || ends_with(d->path, ".tiff") ||
             strpbrk(d->path, "*?["))
        rc = vv__reader_open_tiff(r, d->path, err);
    else if (ends_with(d->path, ".raw"))
        rc = vv_error_set(err, VV_EINVAL, 0, "%s: a raw file needs --dims and --type", d->path);
    else
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0,
                          "%s: unknown format (use .nrrd .nhdr .nii .nii.gz .mhd .mha .tif, a "
                          "TIFF folder, or --dims/--type for raw)",
                          d->path);
    if (rc == VV_OK && (d->time_set || d->channel_set) && strcmp(r->info.format, "nifti") != 0 &&
        strcmp(r->info.format, "zarr") != 0)
        rc = vv_error_set(err, VV_EINVAL, 0,
                          "%s: --time and --channel pick a volume of a 4D or 5D NIfTI or Zarr "
                          "image; this input is 3D",
                          d->path);
    if (rc == VV_OK && !d->raw) {
        /* An explicit --spacing overrides the header (TIFF stacks often have none). */
        for (int a = 0; a < 3; a++)
            if (d->spacing[a] > 0)
                r->info.spacing[a] = d->spacing[a];
        if (r->info.world.known)
            vv_transform_set_spacing(&r->info.world, r->info.spacing);
        if (d->unit)
            snprintf(r->info.unit, sizeof r->info.unit, "%s", d->unit);
    }
    if (rc == VV_OK && !r->info.world.known)
        vv_transform_from_spacing(&r->info.world, r->info.spacing);
    if (rc != VV_OK) {
        vv_reader_close(r);
        return rc;
    }
    *out = r;
    return VV_OK;
}

const vv_volume_info *vv_reader_info(const vv_reader *r)
{
    return &r->info;
}

void vv__swap_bytes(void *buf, size_t count, size_t size)
{
    uint8_t *p = buf;
    for (size_t i = 0; i < count; i++, p += size)
        for (size_t a = 0, b = size - 1; a < b; a++, b--) {
            uint8_t t = p[a];
            p[a] = p[b];
            p[b] = t;
        }
}

int vv_reader_read(vv_reader *r, void *buf, uint64_t n, vv_error *err)
{
    if (r->next_z + n > r->info.dims[2])
        return vv_error_set(err, VV_EINVAL, 0, "%s: read past the last slice", r->path);
    uint64_t count = r->info.dims[0] * r->info.dims[1] * n;
    size_t ts = vv_type_size(r->info.type);
    int rc = r->tiff    ? vv__tiff_read(r, buf, n, err)
             : r->zarr  ? vv__zarr_read(r, buf, n, err)
             : r->dicom ? vv__dicom_read(r, buf, n, err)
                        : vv__stream_read(&r->st, buf, count * ts, err);
    if (rc != VV_OK)
        return rc;
    if (r->swap)
        vv__swap_bytes(buf, count, ts);
    r->next_z += n;
    return VV_OK;
}

int vv_reader_rewind(vv_reader *r, vv_error *err)
{
    r->next_z = 0;
    if (r->tiff)
        return VV_OK;
    if (r->zarr) {
        vv__zarr_rewind(r);
        return VV_OK;
    }
    if (r->dicom) {
        vv__dicom_rewind(r);
        return VV_OK;
    }
    return vv__stream_rewind(&r->st, err);
}

void vv_reader_close(vv_reader *r)
{
    if (r == NULL)
        return;
    vv__stream_close(&r->st);
    vv__tiff_close(r);
    vv__zarr_close(r);
    vv__dicom_close(r);
    free(r->path);
    free(r);
}
