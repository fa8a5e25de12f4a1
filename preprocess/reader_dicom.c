/* DICOM series through GDCM (dicom_gdcm.h): a folder, a glob or a list of files (@LIST, one
 * path a line), or one multi-frame file. The files' headers are read first and grouped by
 * Series Instance UID (a folder of several series is refused with the series listed, and
 * --series picks one); the slices are sorted along the normal of Image Orientation
 * (Patient) by Image Position (Patient); uneven spacing, two slices at one position and
 * mismatched sizes are refused, naming the positions. 8-, 12-, 16- and 32-bit, signed and
 * unsigned; Rescale Slope and Intercept become the value mapping; the placement (LPS) is the
 * orientation, the pixel spacing, the slice step and the first slice's position. Slices
 * are decoded one at a time (a multi-frame object whole). */
#include "dicom_series.h"
#include "preprocess_private.h"

#include <dirent.h>
#include <errno.h>
#include <glob.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

typedef struct vv__dicom {
    char **files;   /* the series' files, sorted along the normal */
    size_t count;
    vv__dcm_header h;
    uint8_t *frame;  /* one slice's decoded pixels */
    uint8_t *all;    /* a multi-frame object's pixels, decoded on the first read */
    size_t *frame_order; /* a multi-frame object's frames, front to back */
    size_t slice_bytes;
    uint64_t next;
} vv__dicom;

/* "DICM" at byte 128: a DICOM Part 10 file. */
int vv__dicom_magic(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return 0;
    char b[132];
    size_t n = fread(b, 1, sizeof b, f);
    fclose(f);
    return n == sizeof b && memcmp(b + 128, "DICM", 4) == 0;
}

static uint32_t le16(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8;
}

static uint32_t le32(const uint8_t *p)
{
    return le16(p) | le16(p + 2) << 16;
}

/* Explicit-VR value representations with a 2-byte reserved field and a 4-byte length. */
static int long_vr(const uint8_t *vr)
{
    static const char *const v[] = {"OB", "OW", "OF", "OD", "OL", "OV", "SQ", "SV",
                                    "UC", "UN", "UR", "UT", "UV"};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
        if (vr[0] == v[i][0] && vr[1] == v[i][1])
            return 1;
    return 0;
}

/* A structural walk of a DICOM file: the file meta information (explicit VR little
 * endian) and the data set in its transfer syntax (implicit or explicit VR little endian;
 * others are left to GDCM), element by element, sequences and items included, every length
 * checked against the file. GDCM stops the process on some files cut short instead of
 * failing, so those are refused here first. The Pixel Data element's length is kept
 * (0xffffffff: encapsulated, its fragments checked and ended by the delimiter). */
typedef struct walker {
    FILE *f;
    long long size;
    int implicit;
    uint32_t pixel_len;
    int have_pixels;
    char ts[68];
} walker;

static int rd(walker *w, long long at, void *buf, size_t n)
{
    return at >= 0 && at + (long long)n <= w->size && fseek(w->f, (long)at, SEEK_SET) == 0 &&
                   fread(buf, 1, n, w->f) == n
               ? 0
               : -1;
}

/* Walks elements from *at until end (or, when end < 0, until an item or sequence delimiter,
 * which is consumed); depth bounds nesting. -1 on a structure that leaves the file. */
static int walk(walker *w, long long *at, long long end, int explicit_vr, int depth, int top)
{
    if (depth > 32)
        return -1;
    while (end < 0 || *at < end) {
        uint8_t e[12];
        if (rd(w, *at, e, 8))
            return end < 0 || *at < end ? -1 : 0;
        uint32_t group = le16(e), elem = le16(e + 2);
        if (group == 0xfffe) { /* delimiters: item (E00D) or sequence (E0DD) */
            *at += 8;
            if (elem == 0xe00d || elem == 0xe0dd)
                return end < 0 ? 0 : -1;
            return -1;
        }
        int ex = explicit_vr && group != 0xfffe;
        uint32_t len;
        int sq = 0;
        long long hdr = 8;
        if (ex) {
            if (long_vr(e + 4)) {
                if (rd(w, *at, e, 12))
                    return -1;
                len = le32(e + 8);
                hdr = 12;
            } else {
                len = le16(e + 6);
            }
            sq = e[4] == 'S' && e[5] == 'Q';
        } else {
            len = le32(e + 4);
            sq = len == 0xffffffffu; /* implicit VR: an undefined length is a sequence */
        }
        long long v = *at + hdr;
        int pixels = top && group == 0x7fe0 && elem == 0x0010;
        if (pixels) {
            w->have_pixels = 1;
            w->pixel_len = len;
        }
        if (len == 0xffffffffu) {
            /* A sequence (or encapsulated pixel data, or UN): items until E0DD. */
            long long p = v;
            for (;;) {
                uint8_t it[8];
                if (rd(w, p, it, 8) || le16(it) != 0xfffe)
                    return -1;
                uint32_t ie = le16(it + 2), il = le32(it + 4);
                p += 8;
                if (ie == 0xe0dd)
                    break;
                if (ie != 0xe000)
                    return -1;
                if (il == 0xffffffffu) {
                    if (pixels || walk(w, &p, -1, ex || (!sq && explicit_vr), depth + 1, 0))
                        return -1;
                } else {
                    if (p + (long long)il > w->size)
                        return -1;
                    p += il;
                }
            }
            *at = p;
        } else {
            if (v + (long long)len > w->size)
                return -1;
            *at = v + len;
        }
        if (pixels)
            return 0; /* nothing after the pixels matters here */
    }
    return 0;
}

int vv__dicom_precheck(const char *path, uint32_t *pixel_len, int *have_pixels, char *msg,
                       size_t cap)
{
    walker w = {0};
    *have_pixels = 0;
    *pixel_len = 0;
    w.f = fopen(path, "rb");
    if (w.f == NULL) {
        snprintf(msg, cap, "cannot open: %s", strerror(errno));
        return -1;
    }
    fseek(w.f, 0, SEEK_END);
    w.size = ftell(w.f);
    uint8_t pre[132];
    int rc = -1;
    if (rd(&w, 0, pre, sizeof pre) || memcmp(pre + 128, "DICM", 4) != 0) {
        snprintf(msg, cap, "not a DICOM file");
        goto done;
    }
    /* File meta: group 0002, explicit VR LE; the transfer syntax (0002,0010) is kept. */
    long long at = 132;
    for (;;) {
        uint8_t e[12];
        if (rd(&w, at, e, 8)) {
            snprintf(msg, cap, "truncated in its file meta information");
            goto done;
        }
        if (le16(e) != 0x0002)
            break;
        long long hdr = long_vr(e + 4) ? 12 : 8;
        if (hdr == 12 && rd(&w, at, e, 12)) {
            snprintf(msg, cap, "truncated in its file meta information");
            goto done;
        }
        uint32_t len = hdr == 12 ? le32(e + 8) : le16(e + 6);
        if (len == 0xffffffffu || at + hdr + len > w.size) {
            snprintf(msg, cap, "truncated in its file meta information");
            goto done;
        }
        if (le16(e + 2) == 0x0010 && len < sizeof w.ts) {
            rd(&w, at + hdr, w.ts, len);
            w.ts[len] = '\0';
            for (int k = (int)len - 1; k >= 0 && (w.ts[k] == ' ' || w.ts[k] == '\0'); k--)
                w.ts[k] = '\0';
        }
        at += hdr + len;
    }
    int implicit = strcmp(w.ts, "1.2.840.10008.1.2") == 0;
    int explicit_le = strcmp(w.ts, "1.2.840.10008.1.2.1") == 0 ||
                      (strncmp(w.ts, "1.2.840.10008.1.2.4.", 20) == 0) ||
                      strcmp(w.ts, "1.2.840.10008.1.2.5") == 0;
    if (w.ts[0] == '\0') {
        /* Without it the data set's encoding is a guess, and a wrong guess reads lengths out
         * of pixel bytes. */
        snprintf(msg, cap, "no transfer syntax (0002,0010) in its file meta information");
        goto done;
    }
    if (!implicit && !explicit_le) {
        if (strcmp(w.ts, "1.2.840.10008.1.2.2") != 0 &&
            strcmp(w.ts, "1.2.840.10008.1.2.1.99") != 0) {
            snprintf(msg, cap, "unknown transfer syntax %.64s", w.ts);
            goto done;
        }
        rc = 0; /* deflated or big endian: left to GDCM */
        *have_pixels = 1;
        *pixel_len = 0xffffffffu;
        goto done;
    }
    if (walk(&w, &at, w.size, !implicit, 0, 1)) {
        snprintf(msg, cap, "truncated or damaged (an element at byte %lld runs past the end of "
                 "the file)", at);
        goto done;
    }
    *have_pixels = w.have_pixels;
    *pixel_len = w.pixel_len;
    rc = 0;
done:
    fclose(w.f);
    return rc;
}

/* The pixel data must hold every frame (native data; encapsulated fragments were checked
 * by the walk). */
static int pixel_check(const vv__dcm_header *h, uint32_t len, int have, char *msg, size_t cap)
{
    uint64_t need = (uint64_t)h->rows * (uint64_t)h->cols * (uint64_t)(h->frames > 0 ? h->frames : 1) *
                    (uint64_t)(h->bits_allocated / 8) * (uint64_t)(h->samples > 0 ? h->samples : 1);
    if (!have) {
        snprintf(msg, cap, "no pixel data");
        return -1;
    }
    if (len != 0xffffffffu && len < need) {
        snprintf(msg, cap, "its pixel data holds %u bytes, the image %llu", len,
                 (unsigned long long)need);
        return -1;
    }
    return 0;
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* The candidate files: a folder's regular files (not hidden, not DICOMDIR), a glob's
 * matches, the lines of @LIST, or the file itself; sorted by name. */
static int list_files(const char *path, char ***out, size_t *count, vv_error *err)
{
    char **v = NULL;
    size_t n = 0, cap = 0;
    struct stat st;
    int rc = VV_OK;
#define PUSH(s)                                                                                  \
    do {                                                                                         \
        if (n == cap) {                                                                          \
            cap = cap ? cap * 2 : 64;                                                            \
            char **nv = realloc(v, cap * sizeof *v);                                             \
            if (nv == NULL) {                                                                    \
                rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");                         \
                break;                                                                           \
            }                                                                                    \
            v = nv;                                                                              \
        }                                                                                        \
        if ((v[n] = strdup(s)) == NULL) {                                                        \
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");                             \
            break;                                                                               \
        }                                                                                        \
        n++;                                                                                     \
    } while (0)
    if (path[0] == '@') {
        FILE *f = fopen(path + 1, "r");
        if (f == NULL)
            return vv_error_set(err, VV_EIO, errno, "%s: cannot open: %s", path + 1,
                                strerror(errno));
        char line[4096];
        while (rc == VV_OK && fgets(line, sizeof line, f)) {
            line[strcspn(line, "\r\n")] = '\0';
            if (line[0] && line[0] != '#') {
                char *p = line[0] == '/' ? strdup(line) : vv__path_relative(path + 1, line);
                if (p == NULL) {
                    rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                    break;
                }
                PUSH(p);
                free(p);
            }
        }
        fclose(f);
    } else if (stat(path, &st) == 0 && S_ISDIR(st.st_mode)) {
        DIR *d = opendir(path);
        if (d == NULL)
            return vv_error_set(err, VV_EIO, errno, "%s: cannot list: %s", path, strerror(errno));
        struct dirent *e;
        while (rc == VV_OK && (e = readdir(d)) != NULL) {
            if (e->d_name[0] == '.' || strcmp(e->d_name, "DICOMDIR") == 0)
                continue;
            char p[4400];
            snprintf(p, sizeof p, "%s/%s", path, e->d_name);
            if (stat(p, &st) == 0 && S_ISREG(st.st_mode))
                PUSH(p);
        }
        closedir(d);
    } else if (strpbrk(path, "*?[")) {
        glob_t g;
        if (glob(path, 0, NULL, &g) == 0)
            for (size_t i = 0; rc == VV_OK && i < g.gl_pathc; i++)
                PUSH(g.gl_pathv[i]);
        globfree(&g);
    } else {
        PUSH(path);
    }
#undef PUSH
    if (rc == VV_OK && n > 1)
        qsort(v, n, sizeof *v, cmp_str);
    *out = v;
    *count = n;
    return rc;
}

static void free_list(char **v, size_t n)
{
    for (size_t i = 0; i < n; i++)
        free(v[i]);
    free(v);
}

static double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

int vv__dicom_series_order(const vv__dcm_header *h, size_t n, const char *path, size_t *order,
                           double *step, vv_error *err)
{
    if (n == 0)
        return vv_error_set(err, VV_EFORMAT, 0, "%s: no slices", path);
    const vv__dcm_header *h0 = &h[0];
    for (size_t i = 0; i < n; i++) {
        const vv__dcm_header *x = &h[i];
        if (x->rows != h0->rows || x->cols != h0->cols || x->bits_allocated != h0->bits_allocated ||
            x->pixel_representation != h0->pixel_representation || x->samples != h0->samples)
            return vv_error_set(err, VV_EFORMAT, 0, "%s: slices differ in size or pixel format "
                                "(%dx%d, %d bits against %dx%d, %d bits)", path, x->cols, x->rows,
                                x->bits_allocated, h0->cols, h0->rows, h0->bits_allocated);
        if (n > 1 && (!x->have_position || !x->have_orientation))
            return vv_error_set(err, VV_EFORMAT, 0, "%s: a slice has no Image Position or "
                                "Orientation (Patient): the series cannot be ordered", path);
        for (int k = 0; k < 6; k++)
            if (fabs(x->orientation[k] - h0->orientation[k]) > 1e-4)
                return vv_error_set(err, VV_EFORMAT, 0, "%s: slices have different Image "
                                    "Orientation (Patient)", path);
        for (int k = 0; k < 2; k++)
            if (fabs(x->pixel_spacing[k] - h0->pixel_spacing[k]) > 1e-6 * (1 + h0->pixel_spacing[k]))
                return vv_error_set(err, VV_EFORMAT, 0, "%s: slices have different Pixel "
                                    "Spacing", path);
        if (fabs(x->slope - h0->slope) > 1e-9 * (1 + fabs(h0->slope)) ||
            fabs(x->intercept - h0->intercept) > 1e-9 * (1 + fabs(h0->intercept)))
            return vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: slices have different Rescale "
                                "Slope or Intercept", path);
    }
    double nrm[3] = {h0->orientation[1] * h0->orientation[5] - h0->orientation[2] * h0->orientation[4],
                     h0->orientation[2] * h0->orientation[3] - h0->orientation[0] * h0->orientation[5],
                     h0->orientation[0] * h0->orientation[4] - h0->orientation[1] * h0->orientation[3]};
    double len = sqrt(dot3(nrm, nrm));
    if (n > 1 && !(len > 0.5))
        return vv_error_set(err, VV_EFORMAT, 0, "%s: Image Orientation (Patient) is not two "
                            "directions", path);
    double *s = malloc(n * sizeof *s);
    if (s == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (size_t i = 0; i < n; i++) {
        order[i] = i;
        s[i] = n > 1 ? dot3(nrm, h[i].position) / len : 0;
    }
    /* Insertion sort by position along the normal (series are at most tens of thousands). */
    for (size_t i = 1; i < n; i++)
        for (size_t j = i; j > 0 && s[order[j]] < s[order[j - 1]]; j--) {
            size_t t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    int rc = VV_OK;
    *step = 0;
    if (n > 1) {
        double *d = malloc(n * sizeof *d); /* n > 1: n - 1 gaps */
        if (d == NULL) {
            free(s);
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
        for (size_t i = 0; i + 1 < n; i++)
            d[i] = s[order[i + 1]] - s[order[i]];
        /* The step: the smallest gap; every other must match it. */
        double lo = d[0];
        for (size_t i = 1; i + 1 < n; i++)
            lo = d[i] < lo ? d[i] : lo;
        for (size_t i = 0; i + 1 < n && rc == VV_OK; i++)
            if (d[i] < 1e-3)
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: two slices at the same position "
                                  "(%.4g mm along the normal)", path, s[order[i]]);
        for (size_t i = 0; i + 1 < n && rc == VV_OK; i++) {
            if (fabs(d[i] - lo) > 1e-2 * lo + 1e-3)
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: uneven slice spacing: %.4g mm between "
                                  "the slices at %.4g and %.4g mm (the step elsewhere is %.4g "
                                  "mm; a missing slice?)", path, d[i], s[order[i]],
                                  s[order[i + 1]], lo);
        }
        *step = lo;
        free(d);
    }
    free(s);
    return rc;
}

static vv_type dicom_type(const vv__dcm_header *h)
{
    int sgn = h->pixel_representation == 1;
    switch (h->bits_allocated) {
    case 8:
        return sgn ? VV_TYPE_I8 : VV_TYPE_U8;
    case 16:
        return sgn ? VV_TYPE_I16 : VV_TYPE_U16;
    case 32:
        return sgn ? VV_TYPE_I32 : VV_TYPE_U32;
    default:
        return VV_TYPE_UNKNOWN;
    }
}

int vv__reader_open_dicom(vv_reader *r, const vv_reader_desc *d, vv_error *err)
{
    const char *path = d->path;
    char **files = NULL;
    size_t nfiles = 0;
    int rc = list_files(path, &files, &nfiles, err);
    if (rc != VV_OK)
        return rc;
    vv__dcm_header *h = calloc(nfiles ? nfiles : 1, sizeof *h);
    char **keep = calloc(nfiles ? nfiles : 1, sizeof *keep);
    size_t *order = calloc(nfiles ? nfiles : 1, sizeof *order);
    vv__dicom *dc = calloc(1, sizeof *dc);
    if (h == NULL || keep == NULL || order == NULL || dc == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        goto done;
    }
    /* Headers of the DICOM files (other files in a folder are passed over). */
    size_t n = 0;
    char msg[300] = "";
    for (size_t i = 0; i < nfiles; i++) {
        msg[0] = '\0';
        uint32_t plen = 0;
        int have_px = 0;
        if (!vv__dicom_magic(files[i]) ||
            vv__dicom_precheck(files[i], &plen, &have_px, msg, sizeof msg) ||
            vv__dcm_read_header(files[i], &h[n], msg, sizeof msg) ||
            pixel_check(&h[n], plen, have_px, msg, sizeof msg)) {
            /* A DICOM file that is damaged is an error, not a file to pass over. */
            if (vv__dicom_magic(files[i]) && msg[0] && strcmp(msg, "not a DICOM file") != 0) {
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %s", files[i], msg);
                goto done;
            }
            if (nfiles == 1 || path[0] == '@') {
                rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %s", files[i],
                                  msg[0] ? msg : "not a DICOM file");
                goto done;
            }
            continue;
        }
        keep[n++] = files[i];
    }
    if (n == 0) {
        rc = vv_error_set(err, VV_EFORMAT, 0, "%s: no DICOM files (of %zu files)", path, nfiles);
        goto done;
    }
    /* The series: the one asked for, or the only one. */
    const char *want = d->series;
    size_t nseries = 0;
    char listing[1500] = "";
    for (size_t i = 0; i < n; i++) {
        int first = 1;
        for (size_t j = 0; j < i && first; j++)
            first = strcmp(h[j].series_uid, h[i].series_uid) != 0;
        if (!first)
            continue;
        size_t count = 0;
        for (size_t j = i; j < n; j++)
            count += strcmp(h[j].series_uid, h[i].series_uid) == 0 ? (size_t)h[j].frames : 0;
        nseries++;
        size_t l = strlen(listing);
        snprintf(listing + l, sizeof listing - l, "%s%s '%s' %s %dx%dx%zu", l ? "; " : "",
                 h[i].series_uid, h[i].series_desc, h[i].modality, h[i].cols, h[i].rows, count);
    }
    if (want == NULL && nseries > 1) {
        rc = vv_error_set(err, VV_EINVAL, 0, "%s: %zu series; pick one with --series UID: %s", path,
                          nseries, listing);
        goto done;
    }
    size_t m = 0;
    for (size_t i = 0; i < n; i++)
        if (want == NULL || strcmp(h[i].series_uid, want) == 0) {
            h[m] = h[i];
            keep[m++] = keep[i];
        }
    if (m == 0) {
        rc = vv_error_set(err, VV_EINVAL, 0, "%s: no series %s (the folder holds: %s)", path,
                          want, listing);
        goto done;
    }
    const vv__dcm_header *h0 = &h[0];
    if (h0->samples != 1) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: %d samples per pixel (%s); only "
                          "greyscale images are volumes", keep[0], h0->samples, h0->photometric);
        goto done;
    }
    vv_type t = dicom_type(h0);
    if (t == VV_TYPE_UNKNOWN || h0->bits_stored > h0->bits_allocated || h0->bits_stored < 1) {
        rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: %d bits allocated, %d stored (8, 16 or "
                          "32 allocated)", keep[0], h0->bits_allocated, h0->bits_stored);
        goto done;
    }
    if (h0->rows < 1 || h0->cols < 1 || h0->frames < 1) {
        rc = vv_error_set(err, VV_EFORMAT, 0, "%s: %dx%d pixels, %d frames", keep[0], h0->cols,
                          h0->rows, h0->frames);
        goto done;
    }
    double step = 0;
    if (m > 1) {
        for (size_t i = 0; i < m; i++)
            if (h[i].frames != 1) {
                rc = vv_error_set(err, VV_EUNSUPPORTED, 0, "%s: a series of several multi-frame "
                                  "files", path);
                goto done;
            }
        if ((rc = vv__dicom_series_order(h, m, path, order, &step, err)) != VV_OK)
            goto done;
    } else {
        order[0] = 0;
        step = h0->frames > 1 ? h0->frame_spacing : 1;
        if (!(step > 0))
            step = 1;
        /* A multi-frame object: its frames ordered and checked like a series' slices, by
         * their own positions when the object gives them. */
        if (h0->frames > 1) {
            int nf = h0->frames;
            double *pos = malloc((size_t)nf * 3 * sizeof *pos);
            vv__dcm_header *fh = calloc((size_t)nf, sizeof *fh);
            dc->frame_order = calloc((size_t)nf, sizeof *dc->frame_order);
            if (pos == NULL || fh == NULL || dc->frame_order == NULL) {
                free(pos);
                free(fh);
                rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                goto done;
            }
            int got = vv__dcm_frame_positions(keep[0], pos, nf, msg, sizeof msg);
            for (int k = 0; k < nf; k++)
                dc->frame_order[k] = (size_t)k;
            if (got == nf) {
                for (int k = 0; k < nf; k++) {
                    fh[k] = *h0;
                    fh[k].frames = 1;
                    memcpy(fh[k].position, pos + 3 * k, sizeof fh[k].position);
                    fh[k].have_position = 1;
                }
                rc = vv__dicom_series_order(fh, (size_t)nf, keep[0], dc->frame_order, &step, err);
                if (rc == VV_OK)
                    memcpy(h[0].position, pos + 3 * dc->frame_order[0], sizeof h[0].position);
            }
            free(pos);
            free(fh);
            if (rc != VV_OK)
                goto done;
        }
    }
    vv_volume_info *in = &r->info;
    snprintf(in->format, sizeof in->format, "dicom");
    snprintf(in->unit, sizeof in->unit, "mm");
    in->type = t;
    in->dims[0] = (uint64_t)h0->cols;
    in->dims[1] = (uint64_t)h0->rows;
    in->dims[2] = m > 1 ? m : (uint64_t)h0->frames;
    if ((rc = vv__check_dims(in->dims, t, path, err)) != VV_OK)
        goto done;
    in->spacing[0] = h0->pixel_spacing[1] > 0 ? h0->pixel_spacing[1] : 1;
    in->spacing[1] = h0->pixel_spacing[0] > 0 ? h0->pixel_spacing[0] : 1;
    in->spacing[2] = step;
    if (h0->slope != 1 || h0->intercept != 0) {
        in->scale = h0->slope;
        in->offset = h0->intercept;
    }
    const vv__dcm_header *first = &h[order[0]];
    if (first->have_orientation) {
        const double *o = first->orientation;
        double nrm[3] = {o[1] * o[5] - o[2] * o[4], o[2] * o[3] - o[0] * o[5],
                         o[0] * o[4] - o[1] * o[3]};
        double len = sqrt(dot3(nrm, nrm));
        vv_transform w = {.known = 1};
        for (int a = 0; a < 3; a++) {
            w.m[4 * a + 0] = o[a] * in->spacing[0];
            w.m[4 * a + 1] = o[3 + a] * in->spacing[1];
            w.m[4 * a + 2] = len > 0 ? nrm[a] / len * in->spacing[2] : (a == 2) * in->spacing[2];
            w.m[4 * a + 3] = first->have_position ? first->position[a] : 0;
        }
        snprintf(w.space, sizeof w.space, "LPS");
        if (vv_transform_check(&w) == VV_OK)
            in->world = w;
    }
    dc->h = *h0;
    dc->count = m;
    dc->files = calloc(m, sizeof *dc->files);
    dc->slice_bytes = (size_t)h0->rows * (size_t)h0->cols * vv_type_size(t);
    dc->frame = malloc(dc->slice_bytes);
    if (dc->files == NULL || dc->frame == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        goto done;
    }
    for (size_t i = 0; i < m; i++) {
        dc->files[i] = strdup(keep[order[i]]);
        if (dc->files[i] == NULL) {
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            goto done;
        }
    }
    in->read_bytes = dc->slice_bytes * (m > 1 ? 1 : in->dims[2]);
    r->dicom = dc;
    dc = NULL;
done:
    if (dc) {
        for (size_t i = 0; dc->files && i < dc->count; i++)
            free(dc->files[i]);
        free(dc->files);
        free(dc->frame);
        free(dc->frame_order);
        free(dc);
    }
    free(h);
    free(keep);
    free(order);
    free_list(files, nfiles);
    return rc;
}

/* Bits above bits_stored: masked off (unsigned) or the sign extended (signed). */
static void fix_bits(const vv__dcm_header *h, void *buf, size_t count)
{
    int bits = h->bits_stored, alloc = h->bits_allocated;
    if (bits >= alloc)
        return;
    uint32_t mask = (1u << bits) - 1, sign = 1u << (bits - 1);
    for (size_t i = 0; i < count; i++) {
        uint32_t v = alloc == 8 ? ((uint8_t *)buf)[i] : alloc == 16 ? ((uint16_t *)buf)[i] : ((uint32_t *)buf)[i];
        v &= mask;
        if (h->pixel_representation == 1 && (v & sign))
            v |= ~mask;
        if (alloc == 8)
            ((uint8_t *)buf)[i] = (uint8_t)v;
        else if (alloc == 16)
            ((uint16_t *)buf)[i] = (uint16_t)v;
        else
            ((uint32_t *)buf)[i] = v;
    }
}

int vv__dicom_read(vv_reader *r, void *buf, uint64_t n, vv_error *err)
{
    vv__dicom *dc = r->dicom;
    char msg[300] = "";
    uint8_t *out = buf;
    for (uint64_t i = 0; i < n; i++, dc->next++) {
        const uint8_t *src;
        if (dc->count > 1) {
            if (vv__dcm_read_pixels(dc->files[dc->next], dc->frame, dc->slice_bytes, msg,
                                    sizeof msg))
                return vv_error_set(err, VV_EFORMAT, 0, "%s: %s", dc->files[dc->next], msg);
            src = dc->frame;
        } else {
            if (dc->all == NULL) {
                size_t all = dc->slice_bytes * r->info.dims[2];
                dc->all = malloc(all);
                if (dc->all == NULL)
                    return vv_error_set(err, VV_ENOMEM, 0, "out of memory for %zu bytes of "
                                        "frames", all);
                if (vv__dcm_read_pixels(dc->files[0], dc->all, all, msg, sizeof msg)) {
                    free(dc->all);
                    dc->all = NULL;
                    return vv_error_set(err, VV_EFORMAT, 0, "%s: %s", dc->files[0], msg);
                }
            }
            src = dc->all + (dc->frame_order ? dc->frame_order[dc->next] : dc->next) * dc->slice_bytes;
        }
        memcpy(out + i * dc->slice_bytes, src, dc->slice_bytes);
        fix_bits(&dc->h, out + i * dc->slice_bytes, dc->slice_bytes / (size_t)(dc->h.bits_allocated / 8));
    }
    return VV_OK;
}

void vv__dicom_rewind(vv_reader *r)
{
    if (r->dicom)
        r->dicom->next = 0;
}

void vv__dicom_close(vv_reader *r)
{
    vv__dicom *dc = r->dicom;
    if (dc == NULL)
        return;
    for (size_t i = 0; i < dc->count; i++)
        free(dc->files[i]);
    free(dc->files);
    free(dc->frame);
    free(dc->all);
    free(dc->frame_order);
    free(dc);
    r->dicom = NULL;
}
