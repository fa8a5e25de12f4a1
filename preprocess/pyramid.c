/* Streaming bricker and pyramid: one sliding window of slices per level and channel.
 * Level l+1 is the 2x2x2 reduction of level l (box average rounded half up for scalars, the
 * most frequent label for labels, ties to the smallest id; edges with fewer than 8 children
 * use those present), as in docs/ALGORITHMS.md, "Levels of detail". */
#include "preprocess_private.h"

#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

struct vv__lstream {
    int channel;
    int level;        /* the store's level (the window's level0 plus the depth) */
    uint64_t gdims[3]; /* the whole level */
    uint64_t dims[3];  /* the slices held: x, y extent of the window at this level; z whole */
    uint64_t org[2];   /* global x, y of the slices' first voxel */
    uint32_t bx0, bx1, by0, by1; /* bricks emitted */
    size_t vsize;
    uint32_t B, A, R; /* brick, apron, ring slices = B + 2A */
    uint32_t grid[3];
    vv__reduce reduce;
    size_t slice_bytes;
    uint8_t *ring;
    uint8_t *down;
    uint64_t next_z;
    uint32_t next_row;
    vv__lstream *child;
    vv__slice_fn sink; /* the last level's reduction, when the chain ends below the top */
    vv__brick_fn fn;
    vv__alloc_fn alloc;
    void *ctx;
};

static uint32_t value_at(const uint8_t *p, size_t vsize, uint64_t i)
{
    return vsize == 1 ? p[i] : vsize == 2 ? ((const uint16_t *)p)[i] : ((const uint32_t *)p)[i];
}

static void value_put(uint8_t *p, size_t vsize, uint64_t i, uint32_t v)
{
    if (vsize == 1)
        p[i] = (uint8_t)v;
    else if (vsize == 2)
        ((uint16_t *)p)[i] = (uint16_t)v;
    else
        ((uint32_t *)p)[i] = v;
}

static uint32_t mode_of(uint32_t *v, int n)
{
    for (int i = 1; i < n; i++) {
        uint32_t x = v[i];
        int j = i - 1;
        while (j >= 0 && v[j] > x) {
            v[j + 1] = v[j];
            j--;
        }
        v[j + 1] = x;
    }
    /* Sorted ascending: the first run of the greatest length is the smallest id among ties. */
    uint32_t best = v[0];
    int best_n = 0;
    for (int i = 0; i < n;) {
        int j = i;
        while (j < n && v[j] == v[i])
            j++;
        if (j - i > best_n) {
            best_n = j - i;
            best = v[i];
        }
        i = j;
    }
    return best;
}

/* The mean of 8 children, rounded half up, for the output x below ox_end of row y (every one
 * with two x children): the common case, in a loop the compiler vectorises. */
#define AVG_INTERIOR(NAME, T)                                                               \
    static void NAME(const T *a, const T *b, T *o, uint64_t nx, uint64_t y, uint64_t ox_end) \
    {                                                                                       \
        const T *a0 = a + 2 * y * nx, *a1 = a0 + nx, *b0 = b + 2 * y * nx, *b1 = b0 + nx;   \
        for (uint64_t x = 0; x < ox_end; x++) {                                             \
            uint64_t i = 2 * x;                                                             \
            uint32_t s = (uint32_t)a0[i] + a0[i + 1] + a1[i] + a1[i + 1] + b0[i] +          \
                         b0[i + 1] + b1[i] + b1[i + 1];                                     \
            o[x] = (T)((s + 4) >> 3);                                                       \
        }                                                                                   \
    }
AVG_INTERIOR(reduce_avg8_interior, uint8_t)
AVG_INTERIOR(reduce_avg16_interior, uint16_t)

void vv__reduce_slices(const void *a, const void *b, void *out, uint64_t nx, uint64_t ny,
                       size_t vsize, vv__reduce reduce)
{
    uint64_t ox = (nx + 1) / 2, oy = (ny + 1) / 2;
    const uint8_t *src[2] = {a, b};
    int ns = b ? 2 : 1;
    for (uint64_t y = 0; y < oy; y++) {
        uint64_t x_start = 0;
        int full_y = 2 * y + 1 < ny;
        if (reduce == VV__REDUCE_AVERAGE && vsize <= 2 && ns == 2 && full_y) {
            x_start = nx / 2; /* every output x below nx/2 has two x children */
            if (vsize == 2)
                reduce_avg16_interior(a, b, (uint16_t *)out + y * ox, nx, y, x_start);
            else
                reduce_avg8_interior(a, b, (uint8_t *)out + y * ox, nx, y, x_start);
        }
        for (uint64_t x = x_start; x < ox; x++) {
            uint32_t v[8];
            int n = 0;
            for (int s = 0; s < ns; s++)
                for (uint64_t yy = 2 * y; yy < 2 * y + 2 && yy < ny; yy++)
                    for (uint64_t xx = 2 * x; xx < 2 * x + 2 && xx < nx; xx++)
                        v[n++] = value_at(src[s], vsize, yy * nx + xx);
            uint32_t r;
            if (reduce == VV__REDUCE_MODE) {
                r = mode_of(v, n);
            } else {
                uint64_t sum = 0;
                for (int i = 0; i < n; i++)
                    sum += v[i];
                r = (uint32_t)((sum + (uint64_t)n / 2) / (uint64_t)n);
            }
            value_put(out, vsize, y * ox + x, r);
        }
    }
}

static uint64_t level_dim(uint64_t d, int level)
{
    for (int k = 0; k < level; k++)
        d = (d + 1) / 2;
    return d;
}

uint64_t vv__lstream_bytes(const uint64_t dims[3], size_t vsize, uint32_t B, uint32_t A,
                           int levels)
{
    uint64_t total = 0;
    for (int l = 0; l < levels; l++) {
        uint64_t nx = level_dim(dims[0], l), ny = level_dim(dims[1], l);
        uint64_t nz = level_dim(dims[2], l);
        uint64_t r = B + 2 * A;
        if (r > nz)
            r = nz;
        total += nx * ny * vsize * (r + 1); /* ring and the reduced slice for the next level */
    }
    return total;
}

/* Memory in huge pages where the system gives them (fewer page faults and TLB misses): for a
 * ring of slices (tens of MiB read across, a row of each slice per brick row) and for the
 * ingest's brick pools. Freed with free(). */
void *vv__huge_alloc(size_t bytes)
{
    const size_t huge = (size_t)2 << 20;
    if (bytes < huge)
        return malloc(bytes);
    size_t n = (bytes + huge - 1) & ~(huge - 1);
    void *p = aligned_alloc(huge, n);
#ifdef MADV_HUGEPAGE
    if (p != NULL)
        (void)madvise(p, n, MADV_HUGEPAGE);
#endif
    return p;
}

vv__lstream *vv__lstream_create(int channel, const uint64_t dims[3], size_t vsize, uint32_t B,
                                uint32_t A, int levels, vv__reduce reduce,
                                const vv__lwindow *w, vv__brick_fn fn, vv__alloc_fn alloc,
                                void *ctx)
{
    vv__lstream *head = NULL, **link = &head;
    for (int l = 0; l < levels; l++) {
        vv__lstream *ls = calloc(1, sizeof *ls);
        if (ls == NULL)
            goto fail;
        *link = ls;
        link = &ls->child;
        ls->channel = channel;
        ls->level = (w ? w->level0 : 0) + l;
        for (int a = 0; a < 3; a++) {
            ls->gdims[a] = level_dim(dims[a], l);
            ls->dims[a] = ls->gdims[a];
            ls->grid[a] = (uint32_t)((ls->gdims[a] + B - 1) / B);
        }
        ls->bx0 = ls->by0 = 0;
        ls->bx1 = ls->grid[0];
        ls->by1 = ls->grid[1];
        if (w) {
            /* The window's origin is a multiple of 2^levels, so its voxels pair up as the
             * whole level's do; its far edge is either the volume's or such a multiple. */
            for (int a = 0; a < 2; a++) {
                ls->org[a] = w->org[a] >> l;
                ls->dims[a] = level_dim(w->size[a], l);
            }
            ls->bx0 = w->bricks[0] >> l;
            ls->bx1 = (uint32_t)level_dim(w->bricks[1], l);
            ls->by0 = w->bricks[2] >> l;
            ls->by1 = (uint32_t)level_dim(w->bricks[3], l);
            if (l + 1 == levels)
                ls->sink = w->sink;
        }
        ls->vsize = vsize;
        ls->B = B;
        ls->A = A;
        ls->R = B + 2 * A;
        if (ls->R > ls->dims[2])
            ls->R = (uint32_t)ls->dims[2];
        ls->reduce = reduce;
        ls->fn = fn;
        ls->alloc = alloc;
        ls->ctx = ctx;
        ls->slice_bytes = ls->dims[0] * ls->dims[1] * vsize;
        ls->ring = vv__huge_alloc(ls->slice_bytes * ls->R);
        if (ls->ring == NULL)
            goto fail;
        if (l + 1 < levels || ls->sink) {
            ls->down = malloc(level_dim(ls->dims[0], 1) * level_dim(ls->dims[1], 1) * vsize);
            if (ls->down == NULL)
                goto fail;
        }
    }
    return head;
fail:
    vv__lstream_destroy(head);
    return NULL;
}

void vv__lstream_destroy(vv__lstream *ls)
{
    while (ls) {
        vv__lstream *next = ls->child;
        free(ls->ring);
        free(ls->down);
        free(ls);
        ls = next;
    }
}

static const uint8_t *slot(const vv__lstream *ls, uint64_t z)
{
    return ls->ring + (z % ls->R) * ls->slice_bytes;
}

/* Bricks of a row are filled EMIT_CHUNK at a time: each source row is read once, left to
 * right, into every brick of the chunk, instead of once per brick with a jump of a row at
 * every S voxels (the copies are bound by memory, not by the bytes moved). */
#define EMIT_CHUNK 16

static int emit_row(vv__lstream *ls, uint32_t bz)
{
    const int64_t S = ls->B + 2 * (int64_t)ls->A;
    const int64_t gx = (int64_t)ls->gdims[0], gy = (int64_t)ls->gdims[1];
    const int64_t nz = (int64_t)ls->gdims[2];
    const int64_t nx = (int64_t)ls->dims[0];
    const int64_t ox = (int64_t)ls->org[0], oy = (int64_t)ls->org[1];
    const size_t vs = ls->vsize;
    int rc = VV_OK;
    for (uint32_t by = ls->by0; by < ls->by1 && rc == VV_OK; by++) {
        for (uint32_t c0 = ls->bx0; c0 < ls->bx1 && rc == VV_OK; c0 += EMIT_CHUNK) {
            uint32_t n = ls->bx1 - c0 < EMIT_CHUNK ? ls->bx1 - c0 : EMIT_CHUNK;
            uint8_t *buf[EMIT_CHUNK];
            int64_t x0[EMIT_CHUNK], lo[EMIT_CHUNK], hi[EMIT_CHUNK];
            uint32_t got = 0;
            for (; got < n; got++) {
                buf[got] = ls->alloc ? ls->alloc(ls->ctx) : malloc((size_t)(S * S * S) * vs);
                if (buf[got] == NULL)
                    break;
                /* Apron voxels clamp at the volume's border; within a window they lie in
                 * the window (its caller gives it the margin). Of a row, [lo, hi) lies in
                 * the volume; voxels left and right of it repeat the volume's first and
                 * last. */
                x0[got] = (int64_t)(c0 + got) * ls->B - ls->A;
                lo[got] = x0[got] < 0 ? -x0[got] : 0;
                hi[got] = x0[got] + S > gx ? gx - x0[got] : S;
            }
            if (got < n) {
                /* Out of memory: the bricks it has are still made and go to fn. */
                rc = VV_ENOMEM;
                n = got;
            }
            for (int64_t k = 0; k < S; k++) {
                const uint8_t *src =
                    slot(ls, (uint64_t)vv__clampi((int64_t)bz * ls->B - ls->A + k, nz - 1));
                for (int64_t j = 0; j < S; j++) {
                    int64_t yy = vv__clampi((int64_t)by * ls->B - ls->A + j, gy - 1) - oy;
                    const uint8_t *row = src + (size_t)(yy * nx) * vs;
                    size_t at = (size_t)((k * S + j) * S) * vs;
                    for (uint32_t t = 0; t < n; t++) {
                        uint8_t *o = buf[t] + at;
                        memcpy(o + (size_t)lo[t] * vs, row + (size_t)(x0[t] + lo[t] - ox) * vs,
                               (size_t)(hi[t] - lo[t]) * vs);
                        for (int64_t i = 0; i < lo[t]; i++)
                            memcpy(o + (size_t)i * vs, row + (size_t)(0 - ox) * vs, vs);
                        for (int64_t i = hi[t]; i < S; i++)
                            memcpy(o + (size_t)i * vs, row + (size_t)(gx - 1 - ox) * vs, vs);
                    }
                }
            }
            /* fn owns each buffer it is given (it queues or frees it), also after an error. */
            for (uint32_t t = 0; t < n; t++) {
                int r = ls->fn(ls->ctx, ls->channel, ls->level, c0 + t, by, bz, buf[t]);
                if (rc == VV_OK)
                    rc = r;
            }
        }
    }
    return rc;
}

void *vv__lstream_next_slot(vv__lstream *ls)
{
    return ls->ring + (ls->next_z % ls->R) * ls->slice_bytes;
}

int vv__lstream_push(vv__lstream *ls, const void *slice)
{
    uint64_t z = ls->next_z++;
    uint8_t *dst = ls->ring + (z % ls->R) * ls->slice_bytes;
    if (slice != dst)
        memcpy(dst, slice, ls->slice_bytes);
    int rc = VV_OK;
    if (ls->child || ls->sink) {
        if (z % 2 == 1 || z + 1 == ls->dims[2]) {
            const uint8_t *a = z % 2 == 1 ? slot(ls, z - 1) : slot(ls, z);
            const uint8_t *b = z % 2 == 1 ? slot(ls, z) : NULL;
            /* Into the next level's ring directly when there is one. */
            void *down = ls->child ? vv__lstream_next_slot(ls->child) : ls->down;
            vv__reduce_slices(a, b, down, ls->dims[0], ls->dims[1], ls->vsize, ls->reduce);
            if (ls->child) {
                rc = vv__lstream_push(ls->child, down);
            } else {
                uint64_t org[2] = {ls->org[0] / 2, ls->org[1] / 2};
                uint64_t size[2] = {level_dim(ls->dims[0], 1), level_dim(ls->dims[1], 1)};
                rc = ls->sink(ls->ctx, ls->channel, z / 2, ls->down, org, size);
            }
            if (rc != VV_OK)
                return rc;
        }
    }
    while (ls->next_row < ls->grid[2]) {
        uint64_t last = (uint64_t)ls->next_row * ls->B + ls->B + ls->A - 1;
        if (last >= ls->dims[2])
            last = ls->dims[2] - 1;
        if (z < last)
            break;
        rc = emit_row(ls, ls->next_row++);
        if (rc != VV_OK)
            return rc;
    }
    return VV_OK;
}
