/* Procedural CT-like head phantom. Geometry is defined in normalised coordinates [-1, 1]^3 so
 * that every size shows the same anatomy; noise is a per-voxel hash, so it is deterministic
 * and realistic for compression (the low bits are incompressible, as in a real scan). */
#define _GNU_SOURCE
#include "vv_datasets.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <unistd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_SEGMENTS 4096

typedef struct segment {
    double a[3], b[3]; /* end points, normalised coordinates */
    double r;          /* radius */
} segment;

struct vv_phantom_gen {
    int kind;
    uint64_t dims[3];
    uint32_t seed;
    double noise;
    segment seg[MAX_SEGMENTS];
    int nseg;
};

static uint32_t hash32(uint64_t x)
{
    x ^= x >> 33;
    x *= 0xff51afd7ed558ccdULL;
    x ^= x >> 33;
    x *= 0xc4ceb9fe1a85ec53ULL;
    x ^= x >> 33;
    return (uint32_t)x;
}

static double rng_next(uint64_t *s)
{
    *s = *s * 6364136223846793005ULL + 1442695040888963407ULL;
    return (double)(hash32(*s) >> 8) / 16777216.0;
}

/* A vessel tree: a trunk rising from the neck, splitting in two at each node. */
static void grow(vv_phantom_gen *g, uint64_t *rs, const double p[3], const double dir[3],
                 double len, double r, int depth)
{
    if (depth == 0 || g->nseg >= MAX_SEGMENTS || r < 0.004)
        return;
    for (int k = 0; k < 3; k++)
        if (fabs(p[k] + dir[k] * len) > 0.95)
            return; /* the tree stays inside the volume */
    segment *s = &g->seg[g->nseg++];
    memcpy(s->a, p, sizeof s->a);
    for (int k = 0; k < 3; k++)
        s->b[k] = p[k] + dir[k] * len;
    s->r = r;
    for (int c = 0; c < 2; c++) {
        double d[3];
        for (int k = 0; k < 3; k++)
            d[k] = dir[k] + (rng_next(rs) - 0.5) * 1.3;
        double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int k = 0; k < 3; k++)
            d[k] /= n;
        grow(g, rs, s->b, d, len * (0.65 + 0.2 * rng_next(rs)), r * 0.72, depth - 1);
    }
}

int vv_phantom_gen_create(vv_phantom_gen **out, const vv_phantom_desc *d, vv_error *err)
{
    *out = NULL;
    for (int a = 0; a < 3; a++)
        if (d->dims[a] < 1 || d->dims[a] > 65536)
            return vv_error_set(err, VV_EINVAL, 0, "phantom size must be 1..65536 per axis");
    vv_phantom_gen *g = calloc(1, sizeof *g);
    if (g == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    memcpy(g->dims, d->dims, sizeof g->dims);
    g->seed = d->seed;
    g->noise = d->noise > 0 ? d->noise : 20.0;
    uint64_t rs = 0x9e3779b97f4a7c15ULL ^ d->seed;
    g->kind = d->kind;
    if (d->kind == VV_PHANTOM_NEURON) {
        /* Neurites leave the soma in seven directions and branch nine times. */
        for (int i = 0; i < 7; i++) {
            double dir[3], n = 0;
            for (int k = 0; k < 3; k++) {
                dir[k] = rng_next(&rs) - 0.5;
                n += dir[k] * dir[k];
            }
            n = sqrt(n);
            double p[3];
            for (int k = 0; k < 3; k++) {
                dir[k] /= n;
                p[k] = 0.07 * dir[k];
            }
            grow(g, &rs, p, dir, 0.28, 0.022, 9);
        }
        *out = g;
        return VV_OK;
    }
    double root[3] = {0.0, 0.05, -0.75}, up[3] = {0.0, 0.0, 1.0};
    grow(g, &rs, root, up, 0.35, 0.05, 8);
    double root2[3] = {-0.25, -0.1, -0.7}, up2[3] = {0.3, 0.2, 0.93};
    grow(g, &rs, root2, up2, 0.3, 0.035, 7);
    *out = g;
    return VV_OK;
}

void vv_phantom_gen_destroy(vv_phantom_gen *g)
{
    free(g);
}

static double ell(double x, double y, double z, double rx, double ry, double rz)
{
    return (x * x) / (rx * rx) + (y * y) / (ry * ry) + (z * z) / (rz * rz);
}

static double seg_dist2(const segment *s, const double p[3])
{
    double ab[3], ap[3], t = 0, l2 = 0;
    for (int k = 0; k < 3; k++) {
        ab[k] = s->b[k] - s->a[k];
        ap[k] = p[k] - s->a[k];
        t += ab[k] * ap[k];
        l2 += ab[k] * ab[k];
    }
    t = l2 > 0 ? t / l2 : 0;
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    double d2 = 0;
    for (int k = 0; k < 3; k++) {
        double e = ap[k] - t * ab[k];
        d2 += e * e;
    }
    return d2;
}

/* The neuron: background, the soma, then each neurite crossing the slice over its box. */
static void neuron_slice(const vv_phantom_gen *g, uint64_t z, uint16_t *values, uint8_t *labels)
{
    const uint64_t nx = g->dims[0], ny = g->dims[1], nz = g->dims[2];
    const double pz = ((double)z + 0.5) / (double)nz * 2.0 - 1.0;
    double *v = malloc(nx * ny * sizeof *v);
    if (v == NULL)
        return;
    for (uint64_t i = 0; i < nx * ny; i++) {
        v[i] = 30;
        labels[i] = VV_PHANTOM_AIR;
    }
    for (uint64_t y = 0; y < ny; y++)
        for (uint64_t x = 0; x < nx; x++) {
            double px = ((double)x + 0.5) / (double)nx * 2.0 - 1.0;
            double py = ((double)y + 0.5) / (double)ny * 2.0 - 1.0;
            if (px * px + py * py + pz * pz <= 0.09 * 0.09) {
                v[y * nx + x] = 1500;
                labels[y * nx + x] = VV_PHANTOM_BRAIN;
            }
        }
    for (int i = 0; i < g->nseg; i++) {
        const segment *s = &g->seg[i];
        if (pz < fmin(s->a[2], s->b[2]) - s->r || pz > fmax(s->a[2], s->b[2]) + s->r)
            continue;
        double lo[2], hi[2];
        for (int k = 0; k < 2; k++) {
            lo[k] = fmin(s->a[k], s->b[k]) - s->r;
            hi[k] = fmax(s->a[k], s->b[k]) + s->r;
        }
        uint64_t n2[2] = {nx, ny}, i0[2], i1[2];
        for (int k = 0; k < 2; k++) {
            double a = floor((lo[k] + 1.0) * 0.5 * (double)n2[k]);
            double b = ceil((hi[k] + 1.0) * 0.5 * (double)n2[k]);
            i0[k] = a < 0 ? 0 : (uint64_t)a;
            i1[k] = b > (double)n2[k] ? n2[k] : (uint64_t)b;
        }
        for (uint64_t y = i0[1]; y < i1[1]; y++)
            for (uint64_t x = i0[0]; x < i1[0]; x++) {
                double p[3] = {((double)x + 0.5) / (double)nx * 2.0 - 1.0,
                               ((double)y + 0.5) / (double)ny * 2.0 - 1.0, pz};
                if (seg_dist2(s, p) <= s->r * s->r && labels[y * nx + x] == VV_PHANTOM_AIR) {
                    v[y * nx + x] = 1350;
                    labels[y * nx + x] = VV_PHANTOM_VESSEL;
                }
            }
    }
    for (uint64_t i = 0; i < nx * ny; i++) {
        uint64_t idx = z * nx * ny + i;
        uint32_t h = hash32(idx * 0x100000001b3ULL ^ g->seed);
        double n = ((h & 0xff) + ((h >> 8) & 0xff) + ((h >> 16) & 0xff) + (h >> 24)) / 255.0 - 2.0;
        long iv = lround(v[i] + n * g->noise * 1.732);
        values[i] = (uint16_t)(iv < 0 ? 0 : iv > 65535 ? 65535 : iv);
    }
    free(v);
}

void vv_phantom_gen_slice(const vv_phantom_gen *g, uint64_t z, uint16_t *values, uint8_t *labels)
{
    if (g->kind == VV_PHANTOM_NEURON) {
        neuron_slice(g, z, values, labels);
        return;
    }
    const uint64_t nx = g->dims[0], ny = g->dims[1], nz = g->dims[2];
    const double pz = ((double)z + 0.5) / (double)nz * 2.0 - 1.0;
    /* Segments this slice crosses, for the vessel raster. */
    int active[MAX_SEGMENTS], na = 0;
    for (int i = 0; i < g->nseg; i++) {
        const segment *s = &g->seg[i];
        double lo = fmin(s->a[2], s->b[2]) - s->r, hi = fmax(s->a[2], s->b[2]) + s->r;
        if (pz >= lo && pz <= hi)
            active[na++] = i;
    }
    for (uint64_t y = 0; y < ny; y++) {
        const double py = ((double)y + 0.5) / (double)ny * 2.0 - 1.0;
        for (uint64_t x = 0; x < nx; x++) {
            const double px = ((double)x + 0.5) / (double)nx * 2.0 - 1.0;
            uint64_t idx = (z * ny + y) * nx + x;
            double v;
            uint8_t lab;
            double head = ell(px, py, pz, 0.80, 0.90, 0.85);
            double inner = ell(px, py, pz, 0.72, 0.82, 0.77);
            double brain = ell(px, py, pz, 0.68, 0.78, 0.73);
            int noisy = 1;
            if (head > 1.0) {
                if (px * px + py * py > 0.95 * 0.95) {
                    v = 0;
                    noisy = 0; /* outside the scanner's field of view */
                } else {
                    v = 30;
                }
                lab = VV_PHANTOM_AIR;
            } else if (inner > 1.0 && brain > 1.0) {
                v = 1040;
                lab = VV_PHANTOM_SOFT;
                if (inner <= 1.25 && ell(px, py, pz, 0.755, 0.855, 0.805) <= 1.0) {
                    v = 2000 + 300 * sin(px * 40) * cos(py * 37) * sin(pz * 29);
                    lab = VV_PHANTOM_BONE;
                }
            } else if (brain > 1.0) {
                v = 2100 + 250 * sin(px * 31 + pz * 17) * cos(py * 23);
                lab = VV_PHANTOM_BONE;
            } else {
                double folds = sin(px * 18 + 2 * sin(py * 7)) * sin(py * 15) * cos(pz * 13);
                v = 1035 + 12 * (folds > 0.1 ? 1 : -1);
                lab = VV_PHANTOM_BRAIN;
                if (ell(px - 0.12, py, pz - 0.05, 0.08, 0.25, 0.12) <= 1.0 ||
                    ell(px + 0.12, py, pz - 0.05, 0.08, 0.25, 0.12) <= 1.0) {
                    v = 1005;
                    lab = VV_PHANTOM_VENTRICLE;
                }
            }
            if (head <= 1.0) {
                double p[3] = {px, py, pz};
                for (int i = 0; i < na; i++) {
                    const segment *s = &g->seg[active[i]];
                    if (seg_dist2(s, p) <= s->r * s->r) {
                        v = 1350;
                        lab = VV_PHANTOM_VESSEL;
                        break;
                    }
                }
            }
            if (noisy) {
                uint32_t h = hash32(idx * 0x100000001b3ULL ^ g->seed);
                /* Sum of four uniforms: close to a Gaussian of the given deviation. */
                double n = ((h & 0xff) + ((h >> 8) & 0xff) + ((h >> 16) & 0xff) + (h >> 24)) /
                               255.0 -
                           2.0;
                v += n * g->noise * 1.732;
            }
            long iv = lround(v);
            values[y * nx + x] = (uint16_t)(iv < 0 ? 0 : iv > 65535 ? 65535 : iv);
            labels[y * nx + x] = lab;
        }
    }
}

static int write_text(const char *path, const char *text, vv_error *err)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    if (f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", tmp, strerror(errno));
    int ok = fputs(text, f) >= 0;
    ok &= fclose(f) == 0;
    if (!ok || rename(tmp, path) != 0) {
        remove(tmp);
        return vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", path, strerror(errno));
    }
    return VV_OK;
}

/* Slices are computed by every CPU, a batch at a time, and written in order; a batch holds
 * at most 16 slices and about 32 MiB. */
#define BATCH_MAX 16

typedef struct batch_job {
    const vv_phantom_gen *g;
    uint64_t z0, nz;
    uint16_t *v;
    uint8_t *l;
    int part, parts;
} batch_job;

static void *batch_main(void *arg)
{
    batch_job *b = arg;
    size_t n = b->g->dims[0] * b->g->dims[1];
    for (uint64_t k = (uint64_t)b->part; k < b->nz; k += (uint64_t)b->parts)
        vv_phantom_gen_slice(b->g, b->z0 + k, b->v + k * n, b->l + k * n);
    return NULL;
}

int vv_phantom_write(const vv_phantom_desc *d, vv_error *err)
{
    vv_phantom_gen *g;
    int rc = vv_phantom_gen_create(&g, d, err);
    if (rc != VV_OK)
        return rc;
    char vpath[4096], lpath[4096], vtmp[4200], ltmp[4200];
    snprintf(vpath, sizeof vpath, "%s.raw", d->prefix);
    snprintf(lpath, sizeof lpath, "%s-labels.raw", d->prefix);
    snprintf(vtmp, sizeof vtmp, "%s.tmp", vpath);
    snprintf(ltmp, sizeof ltmp, "%s.tmp", lpath);
    FILE *fv = fopen(vtmp, "wb"), *fl = fopen(ltmp, "wb");
    size_t n = d->dims[0] * d->dims[1];
    uint64_t batch = (32u << 20) / (3 * n);
    batch = batch < 1 ? 1 : batch > BATCH_MAX ? BATCH_MAX : batch;
    uint16_t *v = malloc(n * 2 * batch);
    uint8_t *l = malloc(n * batch);
    long ncpu = sysconf(_SC_NPROCESSORS_ONLN);
    int parts = ncpu < 1 ? 1 : ncpu > 16 ? 16 : (int)ncpu;
    if (fv == NULL || fl == NULL) {
        rc = vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", fv ? ltmp : vtmp,
                          strerror(errno));
    } else if (v == NULL || l == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    } else {
        vv_progress p;
        vv_progress_begin(&p, "phantom", n * 3 * d->dims[2]);
        for (uint64_t z = 0; z < d->dims[2] && rc == VV_OK; z += batch) {
            uint64_t nz = d->dims[2] - z < batch ? d->dims[2] - z : batch;
            pthread_t th[16];
            batch_job jobs[16];
            for (int t = 0; t < parts; t++) {
                jobs[t] = (batch_job){g, z, nz, v, l, t, parts};
                pthread_create(&th[t], NULL, batch_main, &jobs[t]);
            }
            for (int t = 0; t < parts; t++)
                pthread_join(th[t], NULL);
            size_t cnt = n * nz;
            /* Raw files are little-endian, as the headers below say. */
#if __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
            for (size_t i = 0; i < cnt; i++)
                v[i] = (uint16_t)((v[i] >> 8) | (v[i] << 8));
#endif
            if (fwrite(v, 2, cnt, fv) != cnt || fwrite(l, 1, cnt, fl) != cnt)
                rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", d->prefix,
                                  strerror(errno));
            if (!d->quiet)
                vv_progress_update(&p, (z + nz) * n * 3);
        }
        if (!d->quiet)
            vv_progress_end(&p);
    }
    if (fv && fclose(fv) != 0 && rc == VV_OK)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", vtmp, strerror(errno));
    if (fl && fclose(fl) != 0 && rc == VV_OK)
        rc = vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", ltmp, strerror(errno));
    free(v);
    free(l);
    vv_phantom_gen_destroy(g);
    if (rc == VV_OK && (rename(vtmp, vpath) != 0 || rename(ltmp, lpath) != 0))
        rc = vv_error_set(err, VV_EIO, errno, "%s: rename failed: %s", d->prefix,
                          strerror(errno));
    if (rc != VV_OK) {
        remove(vtmp);
        remove(ltmp);
        return rc;
    }
    char hdr[8192], path[4200];
    const char *fmt = "NRRD0004\n# VolVault procedural phantom, seed %u\ntype: %s\n"
                      "dimension: 3\nsizes: %llu %llu %llu\nspacings: 1 1 1\n"
                      "encoding: raw\nendian: little\ndata file: %s\n";
    snprintf(hdr, sizeof hdr, fmt, d->seed, "ushort", (unsigned long long)d->dims[0],
             (unsigned long long)d->dims[1], (unsigned long long)d->dims[2], vv_path_base(vpath));
    snprintf(path, sizeof path, "%s.nhdr", d->prefix);
    rc = write_text(path, hdr, err);
    snprintf(hdr, sizeof hdr, fmt, d->seed, "uchar", (unsigned long long)d->dims[0],
             (unsigned long long)d->dims[1], (unsigned long long)d->dims[2], vv_path_base(lpath));
    snprintf(path, sizeof path, "%s-labels.nhdr", d->prefix);
    if (rc == VV_OK)
        rc = write_text(path, hdr, err);
    snprintf(path, sizeof path, "%s-labels.txt", d->prefix);
    if (rc == VV_OK)
        rc = write_text(path,
                        "0 air 0 0 0\n1 soft_tissue 230 180 160\n2 bone 250 250 230\n"
                        "3 brain 200 120 130\n4 vessel 220 30 30\n5 ventricle 60 120 230\n",
                        err);
    return rc;
}
