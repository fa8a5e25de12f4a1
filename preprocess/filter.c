/* Filters applied to the scan while it streams in (docs/ALGORITHMS.md, "Filters at
 * ingest"): a separable Gaussian and a 3D median, over a ring of the 2r + 1 slices around the
 * output slice (r the kernel's reach), the volume's borders clamped. Slices are those of
 * the stored type (u8 or u16); a column's window is filtered as its own volume, which its
 * margin makes right where it matters. */
#include "preprocess_private.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The largest Gaussian sigma, in voxels: its ring of 2 * ceil(3 sigma) + 1 float slices. */
#define SIGMA_MAX 8.0
/* At most this many threads share a slice's rows. */
#define FILTER_THREADS 16

struct vv__filter {
    vv_filter f;
    int r, n;          /* reach; ring slices 2r + 1 */
    uint64_t nx, ny, nz;
    size_t vs;         /* bytes of a stored voxel */
    float *w;          /* Gaussian weights w[0..2r] for offsets -r..r */
    void *ring;        /* n slices: floats filtered in-plane (Gaussian) or voxels (median) */
    float *tmp;        /* Gaussian: one slice filtered along x */
    uint8_t *out;      /* the output slice */
    uint32_t *nb;      /* median: a neighbourhood's values, per thread */
    int threads;       /* that share each slice's rows */
    uint64_t pushed, next_out;
    /* the slice being worked on */
    const void *in;
    float *dst;
    int64_t z;
};

typedef void (*rows_fn)(vv__filter *q, int64_t y0, int64_t y1, int t);

typedef struct rows_job {
    vv__filter *q;
    rows_fn fn;
    int64_t y0, y1;
    int t;
} rows_job;

static void *rows_main(void *arg)
{
    rows_job *j = arg;
    j->fn(j->q, j->y0, j->y1, j->t);
    return NULL;
}

/* fn over the rows 0..ny-1, in as many bands as threads (the calling thread takes the
 * first); a thread that cannot start leaves its band to the caller. */
static void run_rows(vv__filter *q, rows_fn fn)
{
    const int64_t ny = (int64_t)q->ny;
    int n = q->threads < ny ? q->threads : (int)ny;
    if (n <= 1) {
        fn(q, 0, ny, 0);
        return;
    }
    rows_job jobs[FILTER_THREADS];
    pthread_t th[FILTER_THREADS];
    int started[FILTER_THREADS] = {0};
    for (int t = 0; t < n; t++)
        jobs[t] = (rows_job){q, fn, ny * t / n, ny * (t + 1) / n, t};
    for (int t = 1; t < n; t++)
        started[t] = pthread_create(&th[t], NULL, rows_main, &jobs[t]) == 0;
    fn(q, jobs[0].y0, jobs[0].y1, 0);
    for (int t = 1; t < n; t++) {
        if (started[t])
            pthread_join(th[t], NULL);
        else
            fn(q, jobs[t].y0, jobs[t].y1, t);
    }
}

int vv_filter_parse(const char *text, vv_filter *f, vv_error *err)
{
    memset(f, 0, sizeof *f);
    char *end;
    if (strncmp(text, "gaussian:", 9) == 0) {
        double s = strtod(text + 9, &end);
        if (end == text + 9 || *end || !(s > 0 && s <= SIGMA_MAX))
            return vv_error_set(err, VV_EINVAL, 0,
                                "--filter gaussian:SIGMA wants a sigma above 0 and at most %g "
                                "voxels, got '%s'",
                                SIGMA_MAX, text + 9);
        f->kind = VV_FILTER_GAUSSIAN;
        f->sigma = s;
        return VV_OK;
    }
    if (strncmp(text, "median:", 7) == 0) {
        long k = strtol(text + 7, &end, 10);
        if (end == text + 7 || *end || (k != 3 && k != 5))
            return vv_error_set(err, VV_EINVAL, 0,
                                "--filter median:N wants a size of 3 or 5, got '%s'", text + 7);
        f->kind = VV_FILTER_MEDIAN;
        f->size = (int)k;
        return VV_OK;
    }
    return vv_error_set(err, VV_EINVAL, 0,
                        "--filter wants gaussian:SIGMA or median:3|5, got '%s'", text);
}

void vv_filter_name(const vv_filter *f, char *buf, size_t cap)
{
    if (f->kind == VV_FILTER_GAUSSIAN)
        snprintf(buf, cap, "gaussian:%g", f->sigma);
    else if (f->kind == VV_FILTER_MEDIAN)
        snprintf(buf, cap, "median:%d", f->size);
    else
        snprintf(buf, cap, "none");
}

int vv_filter_reach(const vv_filter *f)
{
    if (f->kind == VV_FILTER_GAUSSIAN)
        return (int)ceil(3.0 * f->sigma);
    if (f->kind == VV_FILTER_MEDIAN)
        return f->size / 2;
    return 0;
}

uint64_t vv__filter_bytes(const vv_filter *f, uint64_t nx, uint64_t ny, size_t vs)
{
    if (f->kind == VV_FILTER_NONE)
        return 0;
    uint64_t slice = nx * ny, n = 2 * (uint64_t)vv_filter_reach(f) + 1;
    if (f->kind == VV_FILTER_GAUSSIAN)
        return (n + 1) * slice * sizeof(float) + slice * vs;
    return n * slice * vs + slice * vs;
}

vv__filter *vv__filter_create(const vv_filter *f, uint64_t nx, uint64_t ny, uint64_t nz,
                              size_t vs, int threads)
{
    vv__filter *q = calloc(1, sizeof *q);
    if (q == NULL)
        return NULL;
    q->f = *f;
    q->threads = threads < 1 ? 1 : threads > FILTER_THREADS ? FILTER_THREADS : threads;
    q->r = vv_filter_reach(f);
    q->n = 2 * q->r + 1;
    q->nx = nx;
    q->ny = ny;
    q->nz = nz;
    q->vs = vs;
    size_t slice = (size_t)(nx * ny);
    int ok = 1;
    if (f->kind == VV_FILTER_GAUSSIAN) {
        q->w = malloc((size_t)q->n * sizeof *q->w);
        q->ring = malloc((size_t)q->n * slice * sizeof(float));
        q->tmp = malloc(slice * sizeof *q->tmp);
        ok = q->w && q->ring && q->tmp;
        double sum = 0;
        for (int j = -q->r; ok && j <= q->r; j++)
            sum += exp(-(double)j * j / (2 * f->sigma * f->sigma));
        for (int j = -q->r; ok && j <= q->r; j++)
            q->w[j + q->r] = (float)(exp(-(double)j * j / (2 * f->sigma * f->sigma)) / sum);
    } else {
        q->ring = malloc((size_t)q->n * slice * vs);
        q->nb = malloc((size_t)q->threads * q->n * q->n * q->n * sizeof *q->nb);
        ok = q->ring && q->nb;
    }
    q->out = malloc(slice * vs);
    if (!ok || q->out == NULL) {
        vv__filter_destroy(q);
        return NULL;
    }
    return q;
}

void vv__filter_destroy(vv__filter *q)
{
    if (q == NULL)
        return;
    free(q->w);
    free(q->ring);
    free(q->tmp);
    free(q->out);
    free(q->nb);
    free(q);
}

static inline uint32_t get(const void *p, size_t vs, size_t i)
{
    return vs == 1 ? ((const uint8_t *)p)[i] : ((const uint16_t *)p)[i];
}

/* Gaussian, in-plane: along x into tmp, then along y into the ring, each sum from -r to r. */
static void rows_x(vv__filter *q, int64_t y0, int64_t y1, int t)
{
    (void)t;
    const int64_t nx = (int64_t)q->nx, r = q->r;
    for (int64_t y = y0; y < y1; y++)
        for (int64_t x = 0; x < nx; x++) {
            float s = 0;
            for (int64_t j = -r; j <= r; j++)
                s += q->w[j + r] * (float)get(q->in, q->vs, (size_t)(y * nx + vv__clampi(x + j, nx - 1)));
            q->tmp[y * nx + x] = s;
        }
}

static void rows_y(vv__filter *q, int64_t y0, int64_t y1, int t)
{
    (void)t;
    const int64_t nx = (int64_t)q->nx, ny = (int64_t)q->ny, r = q->r;
    for (int64_t y = y0; y < y1; y++)
        for (int64_t x = 0; x < nx; x++) {
            float s = 0;
            for (int64_t j = -r; j <= r; j++)
                s += q->w[j + r] * q->tmp[vv__clampi(y + j, ny - 1) * nx + x];
            q->dst[y * nx + x] = s;
        }
}

int vv__filter_push(vv__filter *q, const void *slice)
{
    const size_t n = (size_t)(q->nx * q->ny);
    size_t at = (size_t)(q->pushed % (uint64_t)q->n) * n;
    q->pushed++;
    if (q->f.kind == VV_FILTER_MEDIAN) {
        memcpy((uint8_t *)q->ring + at * q->vs, slice, n * q->vs);
        return VV_OK;
    }
    q->in = slice;
    q->dst = (float *)q->ring + at;
    run_rows(q, rows_x);
    run_rows(q, rows_y);
    return VV_OK;
}

/* The k-th smallest of v[0..n-1] (reorders v). */
static uint32_t select_kth(uint32_t *v, int n, int k)
{
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        uint32_t pivot = v[lo + (hi - lo) / 2];
        int i = lo, j = hi;
        while (i <= j) {
            while (v[i] < pivot)
                i++;
            while (v[j] > pivot)
                j--;
            if (i <= j) {
                uint32_t t = v[i];
                v[i++] = v[j];
                v[j--] = t;
            }
        }
        if (k <= j)
            hi = j;
        else if (k >= i)
            lo = i;
        else
            return v[k];
    }
    return v[k];
}

static void put(vv__filter *q, size_t i, uint32_t u)
{
    if (q->vs == 1)
        q->out[i] = (uint8_t)u;
    else
        ((uint16_t *)q->out)[i] = (uint16_t)u;
}

/* Gaussian along z, for the output slice q->z. */
static void rows_z(vv__filter *q, int64_t y0, int64_t y1, int t)
{
    (void)t;
    const int64_t nz = (int64_t)q->nz, r = q->r, z = q->z;
    const size_t slice = (size_t)(q->nx * q->ny);
    const uint32_t top = q->vs == 1 ? 255u : 65535u;
    const float *ring = q->ring;
    for (size_t i = (size_t)y0 * q->nx; i < (size_t)y1 * q->nx; i++) {
        float s = 0;
        for (int64_t j = -r; j <= r; j++)
            s += q->w[j + r] * ring[(size_t)(vv__clampi(z + j, nz - 1) % q->n) * slice + i];
        float v = floorf(s + 0.5f);
        put(q, i, v < 0 ? 0 : v > (float)top ? top : (uint32_t)v);
    }
}

/* The median of the k^3 voxels around each voxel of the output slice q->z. */
static void rows_median(vv__filter *q, int64_t y0, int64_t y1, int t)
{
    const int64_t nx = (int64_t)q->nx, ny = (int64_t)q->ny, nz = (int64_t)q->nz, r = q->r;
    const int64_t z = q->z;
    const size_t slice = (size_t)(nx * ny);
    const int m = q->n * q->n * q->n;
    uint32_t *nb = q->nb + (size_t)t * (size_t)m;
    for (int64_t y = y0; y < y1; y++)
        for (int64_t x = 0; x < nx; x++) {
            int k = 0;
            for (int64_t dz = -r; dz <= r; dz++) {
                const uint8_t *sl = (const uint8_t *)q->ring +
                                    (size_t)(vv__clampi(z + dz, nz - 1) % q->n) * slice * q->vs;
                for (int64_t dy = -r; dy <= r; dy++) {
                    size_t row = (size_t)(vv__clampi(y + dy, ny - 1) * nx);
                    for (int64_t dx = -r; dx <= r; dx++)
                        nb[k++] = get(sl, q->vs, row + (size_t)vv__clampi(x + dx, nx - 1));
                }
            }
            put(q, (size_t)(y * nx + x), select_kth(nb, m, m / 2));
        }
}

const void *vv__filter_next(vv__filter *q)
{
    const int64_t nz = (int64_t)q->nz, r = q->r, z = (int64_t)q->next_out;
    if (z >= nz)
        return NULL;
    /* Ready once the slice r past it (or the last) is in. */
    int64_t need = z + r < nz - 1 ? z + r : nz - 1;
    if ((int64_t)q->pushed <= need)
        return NULL;
    q->next_out++;
    q->z = z;
    run_rows(q, q->f.kind == VV_FILTER_GAUSSIAN ? rows_z : rows_median);
    return q->out;
}
