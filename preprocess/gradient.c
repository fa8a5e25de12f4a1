/* 5x5x5 Sobel-like gradients (docs/ALGORITHMS.md, "Gradients"), in exact integers.
 * Derivative [-1 -2 0 2 1] along the axis, smoothing [1 4 6 4 1] across it; coordinates clamp
 * at the volume border. The streaming engine computes the same sums separably. */
#include "ingest_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const int32_t kD[5] = {-1, -2, 0, 2, 1};
static const int32_t kS[5] = {1, 4, 6, 4, 1};

static int32_t voxel(const void *vol, size_t vsize, const uint64_t d[3], int64_t x, int64_t y,
                     int64_t z)
{
    uint64_t i = ((uint64_t)vv__clampi(z, (int64_t)d[2] - 1) * d[1] +
                  (uint64_t)vv__clampi(y, (int64_t)d[1] - 1)) * d[0] +
                 (uint64_t)vv__clampi(x, (int64_t)d[0] - 1);
    return vsize == 1 ? ((const uint8_t *)vol)[i] : ((const uint16_t *)vol)[i];
}

void vv_gradient_at(const void *vol, size_t vsize, const uint64_t dims[3], int64_t x, int64_t y,
                    int64_t z, int32_t g[3])
{
    int64_t gx = 0, gy = 0, gz = 0;
    for (int k = 0; k < 5; k++)
        for (int j = 0; j < 5; j++)
            for (int i = 0; i < 5; i++) {
                int32_t f = voxel(vol, vsize, dims, x + i - 2, y + j - 2, z + k - 2);
                gx += (int64_t)kD[i] * kS[j] * kS[k] * f;
                gy += (int64_t)kS[i] * kD[j] * kS[k] * f;
                gz += (int64_t)kS[i] * kS[j] * kD[k] * f;
            }
    g[0] = (int32_t)gx;
    g[1] = (int32_t)gy;
    g[2] = (int32_t)gz;
}

uint32_t vv_gradient_pack(const int32_t g[3], double max_mag)
{
    double m = sqrt((double)g[0] * g[0] + (double)g[1] * g[1] + (double)g[2] * g[2]);
    uint32_t b[4] = {128, 128, 128, 0};
    if (m > 0) {
        for (int a = 0; a < 3; a++) {
            long v = lround(((double)g[a] / m + 1.0) * 0.5 * 255.0);
            b[a] = (uint32_t)(v < 0 ? 0 : v > 255 ? 255 : v);
        }
        if (max_mag > 0) {
            long v = lround(m / max_mag * 255.0);
            b[3] = (uint32_t)(v < 0 ? 0 : v > 255 ? 255 : v);
        }
    }
    return b[0] | (b[1] << 8) | (b[2] << 16) | (b[3] << 24);
}

struct vv__grad {
    uint64_t dims[3];
    size_t vsize;
    size_t n;       /* voxels per slice */
    int32_t *tmp_d; /* derivative along x */
    int32_t *tmp_s; /* smoothing along x */
    int32_t *ring;  /* 5 slices of 3 planes: P_x = S_y D_x f, P_y = D_y S_x f, P_z = S_y S_x f */
    int32_t *out;   /* 3 planes of the output slice */
    uint64_t in_z;  /* slices pushed */
    uint64_t out_z; /* slices produced */
    vv__grad_fn fn;
    void *ctx;
};

uint64_t vv__grad_bytes(const uint64_t dims[3])
{
    return dims[0] * dims[1] * 4 * (2 + 15 + 3);
}

vv__grad *vv__grad_create(const uint64_t dims[3], size_t vsize, vv__grad_fn fn, void *ctx)
{
    vv__grad *g = calloc(1, sizeof *g);
    if (g == NULL)
        return NULL;
    memcpy(g->dims, dims, sizeof g->dims);
    g->vsize = vsize;
    g->n = dims[0] * dims[1];
    g->tmp_d = malloc(g->n * sizeof(int32_t));
    g->tmp_s = malloc(g->n * sizeof(int32_t));
    g->ring = malloc(g->n * 15 * sizeof(int32_t));
    g->out = malloc(g->n * 3 * sizeof(int32_t));
    g->fn = fn;
    g->ctx = ctx;
    if (!g->tmp_d || !g->tmp_s || !g->ring || !g->out) {
        vv__grad_destroy(g);
        return NULL;
    }
    return g;
}

void vv__grad_destroy(vv__grad *g)
{
    if (g == NULL)
        return;
    free(g->tmp_d);
    free(g->tmp_s);
    free(g->ring);
    free(g->out);
    free(g);
}

static int32_t *planes(vv__grad *g, uint64_t z)
{
    return g->ring + (z % 5) * 3 * g->n;
}

static void slice_planes(vv__grad *g, const void *slice, int32_t *p)
{
    const int64_t nx = (int64_t)g->dims[0], ny = (int64_t)g->dims[1];
    for (int64_t y = 0; y < ny; y++) {
        for (int64_t x = 0; x < nx; x++) {
            int32_t d = 0, s = 0;
            for (int i = 0; i < 5; i++) {
                int64_t xx = vv__clampi(x + i - 2, nx - 1);
                int32_t f = g->vsize == 1 ? ((const uint8_t *)slice)[y * nx + xx]
                                          : ((const uint16_t *)slice)[y * nx + xx];
                d += kD[i] * f;
                s += kS[i] * f;
            }
            g->tmp_d[y * nx + x] = d;
            g->tmp_s[y * nx + x] = s;
        }
    }
    int32_t *px = p, *py = p + g->n, *pz = p + 2 * g->n;
    for (int64_t y = 0; y < ny; y++) {
        for (int64_t x = 0; x < nx; x++) {
            int32_t a = 0, b = 0, c = 0;
            for (int j = 0; j < 5; j++) {
                int64_t yy = vv__clampi(y + j - 2, ny - 1);
                a += kS[j] * g->tmp_d[yy * nx + x];
                b += kD[j] * g->tmp_s[yy * nx + x];
                c += kS[j] * g->tmp_s[yy * nx + x];
            }
            px[y * nx + x] = a;
            py[y * nx + x] = b;
            pz[y * nx + x] = c;
        }
    }
}

static int produce(vv__grad *g, uint64_t o)
{
    const int64_t last = (int64_t)g->dims[2] - 1;
    int32_t *gx = g->out, *gy = g->out + g->n, *gz = g->out + 2 * g->n;
    memset(g->out, 0, g->n * 3 * sizeof(int32_t));
    for (int k = 0; k < 5; k++) {
        const int32_t *p = planes(g, (uint64_t)vv__clampi((int64_t)o + k - 2, last));
        const int32_t *px = p, *py = p + g->n, *pz = p + 2 * g->n;
        for (size_t i = 0; i < g->n; i++) {
            gx[i] += kS[k] * px[i];
            gy[i] += kS[k] * py[i];
            gz[i] += kD[k] * pz[i];
        }
    }
    return g->fn(g->ctx, o, gx, gy, gz);
}

int vv__grad_push(vv__grad *g, const void *slice)
{
    uint64_t z = g->in_z++;
    slice_planes(g, slice, planes(g, z));
    int rc = VV_OK;
    /* Output o needs inputs up to o + 2 (clamped to the last slice). */
    while (rc == VV_OK && g->out_z < g->dims[2] &&
           (g->out_z + 2 <= z || z + 1 == g->dims[2]))
        rc = produce(g, g->out_z++);
    return rc;
}
