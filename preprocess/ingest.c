/* Streaming ingest: reader -> per-level bricker (this thread) -> N compress workers -> one
 * Berkeley DB writer in batched transactions. Memory is bounded by the sliding windows of the
 * level streams and the two bounded queues, independent of the volume's depth.
 *
 * When whole slices do not fit the budget, the volume is read in columns: bands of 2^L rows
 * of level-0 bricks across the whole width, or when those do not fit either, squares of
 * 2^L x 2^L bricks, with a margin, each streamed through z on its own. A column makes
 * its bricks of levels 0..L-1 and hands its part of level L to a small in-memory volume of
 * level L, from which the levels above are made once every column is done. Inputs that
 * cannot be read at an offset are first copied to a scratch file in the partial store. */
#define _GNU_SOURCE
#include "ingest_private.h"

#include <errno.h>
#include <fcntl.h>
#include <ftw.h>
#include <jansson.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

/* A batch: its commit syncs its pages to the database file (a bulk transaction), so that
 * large batches cost fewer syncs (docs/RELIABILITY.md). */
#define BATCH_MIN 256
#define BATCH_RECORDS 2048
#define BATCH_BYTES (32u << 20)
/* After a commit, a checkpoint once this much log was written since the last (the log files
 * before it are removed): small ingests take none before the end. */
#define CHECKPOINT_KIB (64u << 10)
#define DB_CACHE_BYTES (8u << 20) /* a writer's database cache at most */
#define HIST_BINS 65536
#define MAX_WRITERS 8
#define ROWBUF_BYTES (1u << 20) /* column reads: rows read together */

/* ---- bounded queue ---------------------------------------------------------------------- */

typedef struct job {
    vv_brick_key key;
    void *voxels;
    vv_type type;
    uint8_t *rec;
    size_t rec_len;
    vv_brick_header hdr;
    int skip; /* resume: committed before the interruption; counted, not written again */
    int zero; /* skip: every voxel is 0 (absent) */
} job;

typedef struct queue {
    pthread_mutex_t mu;
    pthread_cond_t not_empty, not_full;
    job **items;
    size_t cap, head, count;
    int closed;
    double wait_push, wait_pop; /* seconds producers and consumers spent blocked */
} queue;

static int queue_init(queue *q, size_t cap)
{
    memset(q, 0, sizeof *q);
    q->items = calloc(cap, sizeof *q->items);
    q->cap = cap;
    pthread_mutex_init(&q->mu, NULL);
    pthread_cond_init(&q->not_empty, NULL);
    pthread_cond_init(&q->not_full, NULL);
    return q->items ? 0 : -1;
}

static void queue_free(queue *q)
{
    free(q->items);
    pthread_mutex_destroy(&q->mu);
    pthread_cond_destroy(&q->not_empty);
    pthread_cond_destroy(&q->not_full);
}

static void queue_push(queue *q, job *j)
{
    pthread_mutex_lock(&q->mu);
    if (q->count == q->cap) {
        double t0 = vv_now();
        while (q->count == q->cap)
            pthread_cond_wait(&q->not_full, &q->mu);
        q->wait_push += vv_now() - t0;
    }
    q->items[(q->head + q->count++) % q->cap] = j;
    pthread_cond_signal(&q->not_empty);
    pthread_mutex_unlock(&q->mu);
}

static job *queue_pop(queue *q)
{
    pthread_mutex_lock(&q->mu);
    if (q->count == 0 && !q->closed) {
        double t0 = vv_now();
        while (q->count == 0 && !q->closed)
            pthread_cond_wait(&q->not_empty, &q->mu);
        q->wait_pop += vv_now() - t0;
    }
    job *j = NULL;
    if (q->count) {
        j = q->items[q->head];
        q->head = (q->head + 1) % q->cap;
        q->count--;
        pthread_cond_signal(&q->not_full);
    }
    pthread_mutex_unlock(&q->mu);
    return j;
}

static void queue_close(queue *q)
{
    pthread_mutex_lock(&q->mu);
    q->closed = 1;
    pthread_cond_broadcast(&q->not_empty);
    pthread_mutex_unlock(&q->mu);
}

/* A free list of equal-sized buffers: bricks and records are recycled rather than returned
 * to malloc, which would hand them back to the kernel and fault them in again. The first cap
 * buffers are cut from one block in huge pages, touched only as they are handed out (one
 * fault for each 2 MiB instead of one for each 4 KiB page); further ones come from malloc. */
typedef struct pool {
    pthread_mutex_t mu;
    void **items;
    size_t n, cap, size;
    uint8_t *slab;
    size_t slab_bytes, cut; /* the block, and how many buffers were cut from it */
} pool;

static int pool_init(pool *p, size_t size, size_t cap)
{
    memset(p, 0, sizeof *p);
    pthread_mutex_init(&p->mu, NULL);
    p->size = (size + 63) & ~(size_t)63;
    p->cap = cap;
    /* Room for every buffer of the block and as many from malloc. */
    p->items = calloc(2 * cap, sizeof *p->items);
    p->slab_bytes = p->size * cap;
    p->slab = vv__huge_alloc(p->slab_bytes);
    return p->items ? 0 : -1;
}

static int in_slab(const pool *p, const void *b)
{
    return p->slab && (const uint8_t *)b >= p->slab &&
           (const uint8_t *)b < p->slab + p->slab_bytes;
}

static void *pool_get(pool *p)
{
    void *b = NULL;
    pthread_mutex_lock(&p->mu);
    if (p->n)
        b = p->items[--p->n];
    else if (p->slab && p->cut < p->cap)
        b = p->slab + p->size * p->cut++;
    pthread_mutex_unlock(&p->mu);
    return b ? b : malloc(p->size);
}

static void pool_put(pool *p, void *b)
{
    if (b == NULL)
        return;
    pthread_mutex_lock(&p->mu);
    if (in_slab(p, b) || p->n < p->cap) {
        p->items[p->n++] = b;
        b = NULL;
    }
    pthread_mutex_unlock(&p->mu);
    free(b);
}

static void pool_free(pool *p)
{
    for (size_t i = 0; p->items && i < p->n; i++)
        if (!in_slab(p, p->items[i]))
            free(p->items[i]);
    free(p->items);
    free(p->slab);
    if (p->cap)
        pthread_mutex_destroy(&p->mu);
}

/* ---- value mapping ---------------------------------------------------------------------- */

typedef enum { MAP_IDENT, MAP_SHIFT, MAP_LINEAR } map_kind;

typedef struct source {
    const char *role; /* "scan", "labels", "labels2" */
    const char *path; /* the input file */
    int channel;
    vv_reader *r;
    const vv_volume_info *info;
    vv_type stored;
    map_kind map;
    double lo, hi;   /* MAP_SHIFT: lo is the shift; MAP_LINEAR: [lo, hi] -> [0, 65535] */
    int integral;    /* the range pass saw only whole numbers */
    void *native;    /* one slice in the file's type (a column's part of it) */
    void *conv;      /* one slice in the stored type */
    void *native_buf; /* what native points to but while a stored-as-read slice is read
                       * straight into its level stream's ring */
    vv__lstream *ls;
    /* Column reading: the file read at offsets (the input's own or its scratch copy). */
    int box_fd;
    uint64_t box_off;
    int box_swap;
    char *spill;       /* the scratch copy of an input that cannot be read at an offset */
    uint8_t *rowbuf;   /* ROWBUF_BYTES */
    uint8_t *coarse;   /* level L of the whole volume, filled by the columns */
} source;

struct ingest;

/* A writer thread and the store it writes: the first the store's own, the others its shards
 * (shard-K inside it), each its own Berkeley DB environment, so that puts, their logs and
 * commits run side by side (README "Parallel writes"). Each keeps its own progress: bricks
 * seen per unit (a z-slab of bricks, of a column's with columns) of those it writes, the
 * leading complete units (committed with the batch that completes them) and on resume the
 * units committed before. */
typedef struct writer {
    struct ingest *g;
    int index;
    vv_store *store;
    queue done; /* compressed bricks for it */
    pthread_t thread, trickler;
    int stop_trickle;
    /* The trickle thread's failure (set before trickle_failed): on a full disk its page
     * writes are the first to fail, and the puts only find the cache full after them. */
    vv_error trickle_err;
    int trickle_failed;
    double t_put, t_commit; /* seconds in puts and in commits */
    uint64_t written, skipped;
    uint32_t batch_records; /* records a batch commits at most */
    int store_fault;        /* a write to the store failed (disk full, file size limit, I/O) */
    uint32_t *slab_count[VV_CH_COUNT][VV_MAX_LEVELS];
    uint32_t *unit_need[VV_CH_COUNT][VV_MAX_LEVELS]; /* bricks of each unit it writes */
    uint32_t done_prefix[VV_CH_COUNT][VV_MAX_LEVELS];
    uint32_t skip_prefix[VV_CH_COUNT][VV_MAX_LEVELS];
} writer;

typedef struct ingest {
    const vv_ingest_desc *d;
    int rescaled; /* the scan's file has a rescale (slope, intercept) */
    writer wr[MAX_WRITERS];
    int nw;
    vv_store_meta meta;
    uint32_t B, A;
    size_t brick_voxels;
    size_t voxel_bytes; /* of the widest channel stored: the size of the brick buffers */
    /* A fresh ingest's stores are made by the opener thread while the first slices are read
     * (opened: set when it is done, under open_mu; open_err its failure). */
    int deferred, opener_started, opened, large_pages;
    pthread_t opener;
    pthread_mutex_t open_mu;
    pthread_cond_t open_cv;
    vv_error open_err;
    vv_store_meta open_meta; /* the meta record as setup left it, for the opener */
    const char *open_partial; /* (vv_ingest_run's, alive until the opener is joined) */
    source src[3];
    int nsrc;
    vv__grad *grad;
    vv__lstream *grad_ls;
    uint32_t *grad_slice;
    double grad_max;
    queue work;
    pool bricks, records;
    int threads;
    pthread_t *workers;
    uint64_t (*hist)[VV_CH_COUNT][HIST_BINS]; /* per worker */
    uint32_t (*ids)[VV_CH_COUNT][2];          /* per worker: u32 label channels' id range */
    pthread_mutex_t err_mu;
    vv_error err;
    int failed;
    vv_node_info *nodes[VV_CH_COUNT][VV_MAX_LEVELS]; /* node index, filled by the writers */
    json_t *identity; /* inputs and parameters, checked on resume */
    int resumed;
    uint64_t need; /* the memory bound of the mode chosen */
    /* Columns (tile_l 0: whole slices). */
    int tile_l;              /* L: columns 2^L bricks deep make levels 0..L-1 */
    uint32_t span[2];        /* bricks a column spans per axis: 2^L, or a band's power of two
                              * at least the grid's width */
    uint64_t halo;           /* level-0 voxels read around a column */
    uint32_t ntiles[2];
    uint64_t org[2], size[2];  /* the column being read, margin included */
    uint64_t in_lo[2], in_hi[2]; /* its own voxels (global, level 0) */
    uint64_t cdims[3];       /* level L of the volume */
    uint64_t gslice;         /* voxels of a slice the gradient engine gets */
    uint64_t spilled;        /* bytes copied to scratch files */
    /* A parallel ingest (d->group of more than one rank): this rank, the ranks, the rank
     * that makes each column, the first rank that failed and the time spent waiting at the
     * collective steps. Rank 0 also makes the levels from L up. */
    int rank, ranks;
    uint16_t *owner;
    int failed_rank;
    double t_wait;
    uint64_t exchanged; /* bytes this rank gave to the reductions */
} ingest;

static int group_agree(ingest *g, int rc, vv_error *err);
static int wait_open(ingest *g);
static int group_reduce(ingest *g, void *buf, size_t n, vv_group_op op, int to_root,
                        vv_error *err);

static void fail_with(ingest *g, const vv_error *e)
{
    pthread_mutex_lock(&g->err_mu);
    if (!g->failed) {
        g->err = *e;
        __atomic_store_n(&g->failed, 1, __ATOMIC_RELEASE);
    }
    pthread_mutex_unlock(&g->err_mu);
}

static int has_failed(ingest *g)
{
    return __atomic_load_n(&g->failed, __ATOMIC_ACQUIRE);
}

/* Label ids of a signed or wider input into the stored u16 or u32, exactly: the first id
 * outside the stored type's range is an error naming it and its voxel. */
static int convert_labels(source *s, uint64_t n, uint64_t nx, uint64_t x0, uint64_t y0,
                          uint64_t z, vv_error *err)
{
    vv_type t = s->info->type;
    const uint64_t top = s->stored == VV_TYPE_U32 ? UINT32_MAX : UINT16_MAX;
    for (uint64_t i = 0; i < n; i++) {
        int64_t v;
        uint64_t u = 0;
        int bad;
        if (t == VV_TYPE_U64) {
            u = ((const uint64_t *)s->native)[i];
            bad = u > top;
            v = 0;
        } else {
            v = t == VV_TYPE_I64 ? ((const int64_t *)s->native)[i]
                                 : (int64_t)vv_type_get(t, s->native, i);
            bad = v < 0 || (uint64_t)v > top;
            u = (uint64_t)v;
        }
        if (bad) {
            char id[32];
            if (t == VV_TYPE_U64)
                snprintf(id, sizeof id, "%llu", (unsigned long long)u);
            else
                snprintf(id, sizeof id, "%lld", (long long)v);
            return vv_error_set(err, VV_ERANGE, 0,
                                "label %s at voxel (%llu,%llu,%llu) does not fit in %d bits "
                                "(ids from 0 to %llu)",
                                id, (unsigned long long)(i % nx + x0),
                                (unsigned long long)(i / nx + y0), (unsigned long long)z,
                                s->stored == VV_TYPE_U32 ? 32 : 16, (unsigned long long)top);
        }
        if (s->stored == VV_TYPE_U32)
            ((uint32_t *)s->conv)[i] = (uint32_t)u;
        else
            ((uint16_t *)s->conv)[i] = (uint16_t)u;
    }
    return VV_OK;
}

/* Converts one slice of a source (or of a column: rows of nx voxels from x0, y0) into its
 * stored type. */
static int convert_slice(source *s, uint64_t n, uint64_t nx, uint64_t x0, uint64_t y0,
                         uint64_t z, vv_error *err)
{
    vv_type t = s->info->type;
    if (s->map == MAP_IDENT)
        return VV_OK; /* conv is native */
    if (s->channel != VV_CH_SCALAR)
        return convert_labels(s, n, nx, x0, y0, z, err);
    for (uint64_t i = 0; i < n; i++) {
        double v = vv_type_get(t, s->native, i);
        double o;
        if (s->map == MAP_SHIFT)
            o = v - s->lo;
        else
            o = isnan(v) ? 0 : floor((v - s->lo) / (s->hi - s->lo) * 65535.0 + 0.5);
        o = o < 0 ? 0 : o > 65535 ? 65535 : o;
        if (s->stored == VV_TYPE_U8)
            ((uint8_t *)s->conv)[i] = (uint8_t)o;
        else
            ((uint16_t *)s->conv)[i] = (uint16_t)o;
    }
    return VV_OK;
}

static void range_update(vv_type t, const void *buf, uint64_t n, double *lo, double *hi,
                         int *integral)
{
    for (uint64_t i = 0; i < n; i++) {
        double v = vv_type_get(t, buf, i);
        if (isnan(v))
            continue;
        *lo = v < *lo ? v : *lo;
        *hi = v > *hi ? v : *hi;
        *integral &= v == floor(v);
    }
}

static int pread_full(int fd, void *buf, size_t n, uint64_t off, const char *path,
                      vv_error *err)
{
    size_t got = 0;
    while (got < n) {
        ssize_t r = pread(fd, (uint8_t *)buf + got, n - got, (off_t)(off + got));
        if (r < 0 && errno == EINTR)
            continue;
        if (r < 0)
            return vv_error_set(err, VV_EIO, errno, "%s: read failed: %s", path,
                                strerror(errno));
        if (r == 0)
            return vv_error_set(err, VV_EIO, 0, "%s: data ends after %llu bytes", path,
                                (unsigned long long)(off + got));
        got += (size_t)r;
    }
    return VV_OK;
}

static void scratch_name(char *out, size_t cap, const char *partial, const char *role)
{
    snprintf(out, cap, "%s/scratch-%s.raw", partial, role);
}

static const char *box_path(const source *s)
{
    return s->spill ? s->spill : s->r->st.path ? s->r->st.path : s->path;
}

static int range_pass(ingest *g, source *s, vv_progress *p, uint64_t *done, vv_error *err)
{
    const vv_volume_info *in = s->info;
    uint64_t n = in->dims[0] * in->dims[1];
    size_t ts = vv_type_size(in->type);
    double lo = INFINITY, hi = -INFINITY;
    int integral = 1;
    int rc = VV_OK;
    if (g->tile_l) {
        /* Columns: the file in pieces of ROWBUF_BYTES, no slice in memory; in a parallel
         * ingest, this rank's share of it. */
        uint64_t total = n * in->dims[2], per = ROWBUF_BYTES / ts;
        uint64_t first = total / (uint64_t)g->ranks * (uint64_t)g->rank;
        uint64_t end = g->rank + 1 == g->ranks ? total : total / (uint64_t)g->ranks * (g->rank + 1);
        for (uint64_t i = first; i < end && rc == VV_OK; i += per) {
            uint64_t k = end - i < per ? end - i : per;
            rc = pread_full(s->box_fd, s->rowbuf, k * ts, s->box_off + i * ts, box_path(s), err);
            if (rc != VV_OK)
                break;
            if (s->box_swap)
                vv__swap_bytes(s->rowbuf, k, ts);
            range_update(in->type, s->rowbuf, k, &lo, &hi, &integral);
            *done += k * ts;
            if (!g->d->quiet)
                vv_progress_update(p, *done);
        }
    } else {
        for (uint64_t z = 0; z < in->dims[2] && rc == VV_OK; z++) {
            rc = vv_reader_read(s->r, s->native, 1, err);
            if (rc != VV_OK)
                break;
            range_update(in->type, s->native, n, &lo, &hi, &integral);
            *done += n * ts;
            if (!g->d->quiet)
                vv_progress_update(p, *done);
        }
    }
    rc = group_agree(g, rc, err);
    double v[3] = {lo, -hi, integral ? 0 : -1};
    if (rc == VV_OK)
        rc = group_reduce(g, v, 3, VV_GROUP_MIN_F64, 0, err);
    if (rc != VV_OK)
        return rc;
    lo = v[0];
    hi = -v[1];
    integral = v[2] == 0;
    if (!(lo <= hi))
        lo = hi = 0;
    s->lo = lo;
    s->hi = hi;
    s->integral = integral;
    return g->tile_l ? VV_OK : vv_reader_rewind(s->r, err);
}

static void *brick_alloc(void *ctx)
{
    ingest *g = ctx;
    return pool_get(&g->bricks);
}

/* The largest gradient of the column's own voxels (its margin's are another column's). */
static int grad_max_cb(void *ctx, uint64_t z, const int32_t *gx, const int32_t *gy,
                       const int32_t *gz)
{
    (void)z;
    ingest *g = ctx;
    uint64_t nx = g->size[0];
    double m2 = g->grad_max * g->grad_max;
    for (uint64_t y = g->in_lo[1]; y < g->in_hi[1]; y++) {
        size_t row = (size_t)((y - g->org[1]) * nx);
        for (uint64_t x = g->in_lo[0]; x < g->in_hi[0]; x++) {
            size_t i = row + (size_t)(x - g->org[0]);
            double v = (double)gx[i] * gx[i] + (double)gy[i] * gy[i] + (double)gz[i] * gz[i];
            if (v > m2)
                m2 = v;
        }
    }
    g->grad_max = sqrt(m2);
    return VV_OK;
}

static int grad_out_cb(void *ctx, uint64_t z, const int32_t *gx, const int32_t *gy,
                       const int32_t *gz)
{
    (void)z;
    ingest *g = ctx;
    size_t n = g->gslice;
    for (size_t i = 0; i < n; i++) {
        int32_t v[3] = {gx[i], gy[i], gz[i]};
        g->grad_slice[i] = vv_gradient_pack(v, g->grad_max);
    }
    return vv__lstream_push(g->grad_ls, g->grad_slice);
}

/* ---- ranks ------------------------------------------------------------------------------- */

static int parallel(const ingest *g)
{
    return g->ranks > 1;
}

static int owns_column(const ingest *g, uint32_t t)
{
    return !parallel(g) || g->owner[t] == g->rank;
}

/* A collective step: every rank's status. VV_OK when every rank's is; else this rank's own
 * error, or one that names the rank that failed. */
static int group_agree(ingest *g, int rc, vv_error *err)
{
    if (!parallel(g))
        return rc;
    double t0 = vv_now();
    int bad = g->d->group->agree(g->d->group->ctx, rc);
    g->t_wait += vv_now() - t0;
    if (bad < 0)
        return VV_OK;
    if (g->failed_rank < 0)
        g->failed_rank = bad;
    if (rc == VV_OK) {
        vv_error_clear(err);
        rc = vv_error_set(err, VV_EIO, 0, "stopped: rank %d of the ingest failed", bad);
    }
    return rc;
}

static int group_reduce(ingest *g, void *buf, size_t n, vv_group_op op, int to_root,
                        vv_error *err)
{
    if (!parallel(g) || n == 0)
        return VV_OK;
    double t0 = vv_now();
    int rc = g->d->group->reduce(g->d->group->ctx, buf, n, op, to_root);
    g->t_wait += vv_now() - t0;
    g->exchanged += n * (op == VV_GROUP_OR_U8 ? 1 : op == VV_GROUP_MAX_U32 || op == VV_GROUP_MIN_U32 ? 4 : 8);
    return rc == VV_OK ? VV_OK
                       : vv_error_set(err, rc, 0, "exchanging results between the ranks failed");
}

/* ---- progress units ---------------------------------------------------------------------- */

/* A level's bricks are committed in units: z-slabs of bricks, or with columns, a column's
 * slab (columns in order, each bottom to top), as the bricker makes them. A level made from
 * whole slices (all of them without columns, those from L up with) has one column. */
static int column_level(const ingest *g, uint32_t level)
{
    return g->tile_l && level < (uint32_t)g->tile_l;
}

static uint32_t level_units(const ingest *g, int c, int l)
{
    uint32_t gz = g->meta.ch[c].level[l].grid[2];
    return column_level(g, (uint32_t)l) ? gz * g->ntiles[0] * g->ntiles[1] : gz;
}

static uint32_t unit_of(const ingest *g, const vv_brick_key *k)
{
    if (!column_level(g, k->level))
        return k->z;
    uint32_t t = (k->y / (g->span[1] >> k->level)) * g->ntiles[0] +
                 k->x / (g->span[0] >> k->level);
    return t * g->meta.ch[k->channel].level[k->level].grid[2] + k->z;
}

/* The writer of a brick: with several, level 0 goes by columns of 2x2 bricks, alternating
 * in x and y (so that every stretch of the grid the bricker makes keeps all of them busy);
 * the rest is the first's. */
static int writer_of(const ingest *g, const vv_brick_key *k)
{
    if (g->nw == 1 || k->level != 0)
        return 0;
    return (int)((k->x / 2 + k->y / 2) % (uint32_t)g->nw);
}

/* Bricks of a unit that writer w writes (none where another rank makes them). */
static uint32_t unit_bricks(const ingest *g, int w, int c, int l, uint32_t unit)
{
    const vv_level_info *li = &g->meta.ch[c].level[l];
    uint32_t x0 = 0, x1 = li->grid[0], y0 = 0, y1 = li->grid[1];
    if (!column_level(g, (uint32_t)l)) {
        if (g->rank != 0)
            return 0;
    } else {
        uint32_t t = unit / li->grid[2], sx = g->span[0] >> l, sy = g->span[1] >> l;
        if (!owns_column(g, t))
            return 0;
        uint32_t tx = t % g->ntiles[0], ty = t / g->ntiles[0];
        x0 = tx * sx;
        y0 = ty * sy;
        x1 = (tx + 1) * sx < li->grid[0] ? (tx + 1) * sx : li->grid[0];
        y1 = (ty + 1) * sy < li->grid[1] ? (ty + 1) * sy : li->grid[1];
    }
    if (g->nw == 1 || l != 0)
        return w == 0 ? (x1 - x0) * (y1 - y0) : 0;
    uint32_t n = 0;
    for (uint32_t y = y0; y < y1; y++)
        for (uint32_t x = x0; x < x1; x++) {
            vv_brick_key k = {(uint32_t)c, 0, x, y, 0};
            n += writer_of(g, &k) == w;
        }
    return n;
}

/* ---- pipeline --------------------------------------------------------------------------- */

static int on_brick(void *ctx, int channel, int level, uint32_t bx, uint32_t by, uint32_t bz,
                    void *buf)
{
    ingest *g = ctx;
    if (buf == NULL)
        return VV_ENOMEM;
    if (has_failed(g)) {
        pool_put(&g->bricks, buf);
        return VV_EIO;
    }
    job *j = calloc(1, sizeof *j);
    if (j == NULL) {
        pool_put(&g->bricks, buf);
        return VV_ENOMEM;
    }
    j->key = (vv_brick_key){(uint32_t)channel, (uint32_t)level, bx, by, bz};
    j->voxels = buf;
    j->type = g->meta.ch[channel].type;
    j->skip = unit_of(g, &j->key) < g->wr[writer_of(g, &j->key)].skip_prefix[channel][level];
    queue_push(&g->work, j);
    return VV_OK;
}

/* The bins of channel c's histogram in use: 256 for u8, all for u16, none for 32-bit ids,
 * the gradient or a channel the store does not have. The tables are laid out for the
 * largest, but only these are touched (each page of the rest would cost a fault). */
static size_t hist_bins(const ingest *g, int c)
{
    const vv_channel_info *ci = &g->meta.ch[c];
    if (!ci->present || c == VV_CH_GRADIENT)
        return 0;
    return ci->type == VV_TYPE_U8 ? 256 : ci->type == VV_TYPE_U16 ? HIST_BINS : 0;
}

typedef struct worker_arg {
    ingest *g;
    int index;
} worker_arg;

/* A brick's own voxels into worker w's histogram of its channel, after the brick was
 * encoded (a uniform one counts at once); every other voxel into h2 (the worker's second
 * table, added in when it ends), so that runs of equal values, common in scans, do not
 * make each count wait for the one before. */
static void histogram_core(ingest *g, int w, const job *j, uint64_t *h2)
{
    const vv_store_meta *m = &g->meta;
    uint64_t *h = g->hist[w][j->key.channel];
    const uint32_t S = g->B + 2 * g->A;
    uint32_t n[3], o[3] = {j->key.x, j->key.y, j->key.z};
    for (int a = 0; a < 3; a++) {
        uint64_t left = m->dims[a] - (uint64_t)o[a] * g->B;
        n[a] = left < g->B ? (uint32_t)left : g->B;
    }
    if (j->rec && (j->hdr.flags & VV_BRICK_FLAG_UNIFORM)) {
        /* Encoded as one value (apron included): its own voxels are all that value. */
        if (j->type == VV_TYPE_U32) {
            uint32_t *r = g->ids[w][j->key.channel];
            r[0] = j->hdr.vmin < r[0] ? j->hdr.vmin : r[0];
            r[1] = j->hdr.vmin > r[1] ? j->hdr.vmin : r[1];
        } else {
            h[j->hdr.vmin] += (uint64_t)n[0] * n[1] * n[2];
        }
        return;
    }
    for (uint32_t k = 0; k < n[2]; k++)
        for (uint32_t jj = 0; jj < n[1]; jj++) {
            size_t base = ((size_t)(k + g->A) * S + (jj + g->A)) * S + g->A;
            uint32_t i = 0;
            if (j->type == VV_TYPE_U8) {
                const uint8_t *v = (const uint8_t *)j->voxels + base;
                for (; i + 1 < n[0]; i += 2) {
                    h[v[i]]++;
                    h2[v[i + 1]]++;
                }
                if (i < n[0])
                    h[v[i]]++;
            } else if (j->type == VV_TYPE_U16) {
                const uint16_t *v = (const uint16_t *)j->voxels + base;
                for (; i + 1 < n[0]; i += 2) {
                    h[v[i]]++;
                    h2[v[i + 1]]++;
                }
                if (i < n[0])
                    h[v[i]]++;
            } else {
                /* 32-bit ids: no histogram, their range only. */
                const uint32_t *v = (const uint32_t *)j->voxels + base;
                uint32_t *r = g->ids[w][j->key.channel];
                for (; i < n[0]; i++) {
                    r[0] = v[i] < r[0] ? v[i] : r[0];
                    r[1] = v[i] > r[1] ? v[i] : r[1];
                }
            }
        }
}

static void *worker_main(void *arg)
{
    worker_arg *wa = arg;
    ingest *g = wa->g;
    pthread_setname_np(pthread_self(), "vv-compress");
    void *wrk = malloc(vv_brick_workmem_bytes(g->brick_voxels * g->voxel_bytes));
    uint64_t(*h2)[HIST_BINS] = calloc(VV_CH_COUNT, sizeof *h2);
    job *j;
    while ((j = queue_pop(&g->work)) != NULL) {
        if (j->skip) {
            /* Already in the store: only whether it is all background matters here. */
            size_t bytes = g->brick_voxels * vv_type_size(j->type);
            const uint8_t *v = j->voxels;
            size_t i = 0;
            while (i < bytes && v[i] == 0)
                i++;
            j->zero = i == bytes;
        } else if (!has_failed(g) && wrk != NULL) {
            j->rec = pool_get(&g->records);
            vv_error e = {0};
            if (j->rec == NULL)
                vv_error_set(&e, VV_ENOMEM, 0, "out of memory");
            else
                vv_brick_encode(j->rec, g->records.size, &j->rec_len, j->voxels,
                                g->brick_voxels, j->type, g->meta.codec, wrk, &j->hdr, &e);
            if (e.code != VV_OK)
                fail_with(g, &e);
        } else if (wrk == NULL) {
            vv_error e = {0};
            vv_error_set(&e, VV_ENOMEM, 0, "out of memory");
            fail_with(g, &e);
        }
        if (!has_failed(g) && wrk != NULL && j->key.level == 0 &&
            j->key.channel != VV_CH_GRADIENT)
            histogram_core(g, wa->index, j,
                           h2 ? h2[j->key.channel] : g->hist[wa->index][j->key.channel]);
        pool_put(&g->bricks, j->voxels);
        j->voxels = NULL;
        queue_push(&g->wr[writer_of(g, &j->key)].done, j);
    }
    for (int c = 0; h2 && c < VV_CH_COUNT; c++)
        for (size_t b = 0, nb = hist_bins(g, c); b < nb; b++)
            g->hist[wa->index][c][b] += h2[c][b];
    free(h2);
    free(wrk);
    return NULL;
}

/* A brick reached its writer: its slab's count, and the leading slabs now complete. */
static void count_slab(writer *w, const vv_brick_key *k)
{
    ingest *g = w->g;
    int ch = (int)k->channel, l = (int)k->level;
    uint32_t *c = w->slab_count[ch][l], *need = w->unit_need[ch][l];
    uint32_t *p = &w->done_prefix[ch][l];
    uint32_t units = level_units(g, ch, l);
    c[unit_of(g, k)]++;
    while (*p < units && c[*p] == need[*p])
        (*p)++;
}

/* A writer's progress record, put inside the batch that it describes. */
static int put_progress(writer *w, vv_error *err)
{
    ingest *g = w->g;
    json_t *o = json_deep_copy(g->identity), *done = json_object();
    for (int c = 0; c < VV_CH_COUNT; c++) {
        if (!g->meta.ch[c].present)
            continue;
        json_t *a = json_array();
        /* Slabs committed before a resume count as done until the replay passes them. */
        for (int l = 0; l < g->meta.ch[c].levels; l++) {
            uint32_t v = w->done_prefix[c][l];
            json_array_append_new(a, json_integer(v > w->skip_prefix[c][l] ? v : w->skip_prefix[c][l]));
        }
        json_object_set_new(done, vv_channel_name(c), a);
    }
    json_object_set_new(o, "done", done);
    char *t = json_dumps(o, JSON_COMPACT);
    json_decref(o);
    if (t == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = vv_store_aux_put(w->store, "resume", t, strlen(t), err);
    free(t);
    return rc;
}

/* The node index entry and level counters of a brick in the store (or absent). */
static void note_brick(ingest *g, const job *j)
{
    vv_level_info *li = &g->meta.ch[j->key.channel].level[j->key.level];
    vv_node_info *ni = &g->nodes[j->key.channel][j->key.level]
                                [((size_t)j->key.z * li->grid[1] + j->key.y) * li->grid[0] +
                                 j->key.x];
    ni->vmin = j->hdr.vmin;
    ni->vmax = j->hdr.vmax;
    int uniform = (j->hdr.flags & VV_BRICK_FLAG_UNIFORM) != 0;
    ni->state = uniform ? (j->hdr.vmin == 0 ? VV_BRICK_ABSENT : VV_BRICK_UNIFORM)
                        : VV_BRICK_STORED;
    if (ni->state == VV_BRICK_ABSENT)
        return;
    /* (Several writers count into the same level.) */
    __atomic_fetch_add(uniform ? &li->uniform : &li->stored, 1, __ATOMIC_RELAXED);
    __atomic_fetch_add(&li->raw_bytes, j->hdr.raw_bytes, __ATOMIC_RELAXED);
    __atomic_fetch_add(&li->db_bytes, j->rec_len, __ATOMIC_RELAXED);
}

/* Free space an ingest keeps on the store's file system: a batch of records and a cache of
 * pages, so that the writer stops with the message of a full disk before a write fails
 * part way through a batch. */
#define ROOM_BYTES ((uint64_t)DB_CACHE_BYTES + BATCH_BYTES)

/* A writer's database cache: 1/256 of the scan, from 1 to DB_CACHE_BYTES (8 MiB). A small
 * one is faster (each commit and each trickle go through the whole cache's buffers), as long
 * as it holds the pages a put touches: mean internal times of 10 alternating runs, ch2better
 * (34 MiB) 0.148 s with 1 MiB against 0.163 s with 4.4 MiB and 0.180 s with 8 MiB; the
 * smooth 512^3 volume 0.56 s with 1 MiB against 0.64 s with 8 and 0.78 s with 32 MiB. */
static uint64_t db_cache_bytes(const vv_volume_info *info)
{
    uint64_t c = info->dims[0] * info->dims[1] * info->dims[2] * vv_type_size(info->type) / 256;
    return c < (1u << 20) ? (1u << 20) : c > DB_CACHE_BYTES ? DB_CACHE_BYTES : c;
}

static int room_left(const char *dir, vv_error *err)
{
    struct statvfs sv;
    if (statvfs(dir, &sv) != 0)
        return VV_OK; /* no answer: the writes will tell */
    uint64_t avail = (uint64_t)sv.f_bavail * sv.f_frsize;
    if (avail >= ROOM_BYTES)
        return VV_OK;
    return vv_error_set(err, VV_EIO, ENOSPC,
                        "the store's file system is full (%.1f MiB free; an ingest keeps %u MiB "
                        "free for a batch and the database cache)",
                        (double)avail / 1048576.0, (unsigned)(ROOM_BYTES >> 20));
}

/* The writer's store failed: the ingest stops, keeping the partial store for --resume. Its
 * error, or the trickle thread's when that one was the disk's (the cause of this). */
static void store_failed(writer *w, const vv_error *e)
{
    w->store_fault = 1;
    int full = __atomic_load_n(&w->trickle_failed, __ATOMIC_ACQUIRE) &&
               (w->trickle_err.sys == ENOSPC || w->trickle_err.sys == EFBIG);
    fail_with(w->g, full ? &w->trickle_err : e);
}

static void *writer_main(void *arg)
{
    writer *w = arg;
    ingest *g = w->g;
    char name[16];
    snprintf(name, sizeof name, "vv-writer%d", w->index);
    pthread_setname_np(pthread_self(), name);
    vv_error e = {0};
    size_t batch_n = 0, batch_bytes = 0;
    double t0;
    job *j;
    if (wait_open(g) != VV_OK)
        fail_with(g, &g->open_err);
    while ((j = queue_pop(&w->done)) != NULL) {
        if (has_failed(g)) {
            /* drained */
        } else if (j->skip) {
            /* Resumed: an absent brick needs nothing; a stored one is counted from its
             * record. */
            uint8_t *rec = NULL;
            if (j->zero) {
                count_slab(w, &j->key);
            } else if (vv_store_record_get(w->store, &j->key, &rec, &j->rec_len, &e) != VV_OK ||
                       vv_brick_header_parse(rec, j->rec_len, &j->hdr, &e) != VV_OK) {
                vv_error_prefix(&e, "resume: a brick of a committed slab");
                fail_with(g, &e);
            } else {
                note_brick(g, j);
                count_slab(w, &j->key);
                w->skipped++;
            }
            free(rec);
        } else if (j->rec) {
            note_brick(g, j);
            if ((j->hdr.flags & VV_BRICK_FLAG_UNIFORM) && j->hdr.vmin == 0) {
                /* All background: left out of the database (counted as absent at the end). */
                count_slab(w, &j->key);
            } else if (batch_n == 0 && (room_left(vv_store_path(w->store), &e) != VV_OK ||
                                        vv_store_txn_begin(w->store, &e) != VV_OK)) {
                store_failed(w, &e);
            } else if (t0 = vv_now(),
                       vv_store_record_put(w->store, &j->key, j->rec, j->rec_len, &e) != VV_OK) {
                store_failed(w, &e);
            } else {
                w->t_put += vv_now() - t0;
                count_slab(w, &j->key);
                w->written++;
                batch_n++;
                batch_bytes += j->rec_len;
                if (batch_n >= w->batch_records || batch_bytes >= BATCH_BYTES) {
                    t0 = vv_now();
                    if (put_progress(w, &e) != VV_OK ||
                        vv_store_txn_commit(w->store, &e) != VV_OK ||
                        vv_store_checkpoint(w->store, CHECKPOINT_KIB, &e) != VV_OK) {
                        store_failed(w, &e);
                    }
                    w->t_commit += vv_now() - t0;
                    batch_n = batch_bytes = 0;
                }
            }
        }
        pool_put(&g->records, j->rec);
        free(j);
    }
    if (batch_n && !has_failed(g) &&
        (put_progress(w, &e) != VV_OK || vv_store_txn_commit(w->store, &e) != VV_OK)) {
        store_failed(w, &e);
    }
    return NULL;
}

/* Keeps most of a writer's database cache clean while it puts (and the pages written on
 * their way to the disk), so that neither its puts nor its commits stop to write pages. */
static void *trickle_main(void *arg)
{
    writer *w = arg;
    pthread_setname_np(pthread_self(), "vv-trickle");
    if (wait_open(w->g) != VV_OK)
        return NULL;
    while (!__atomic_load_n(&w->stop_trickle, __ATOMIC_ACQUIRE)) {
        vv_error e = {0};
        int wrote = vv_store_trickle(w->store, 90, &e);
        if (wrote < 0) {
            w->trickle_err = e;
            __atomic_store_n(&w->trickle_failed, 1, __ATOMIC_RELEASE);
            break;
        }
        if (wrote == 0)
            usleep(5000);
    }
    return NULL;
}

static void *close_main(void *arg)
{
    pthread_setname_np(pthread_self(), "vv-close");
    vv_store_close(arg);
    return NULL;
}

/* ---- setup ------------------------------------------------------------------------------ */

static int open_source(ingest *g, source *s, const vv_reader_desc *rd, const char *role,
                       int channel, vv_error *err)
{
    s->role = role;
    s->path = rd->path;
    s->channel = channel;
    s->box_fd = -1;
    int rc = vv_reader_open(&s->r, rd, err);
    if (rc != VV_OK)
        return rc;
    s->info = vv_reader_info(s->r);
    vv_type t = s->info->type;
    int label = channel != VV_CH_SCALAR;
    if (label && (t == VV_TYPE_F32 || t == VV_TYPE_F64))
        return vv_error_set(err, VV_EUNSUPPORTED, 0,
                            "%s: label volumes must hold integers, this one is %s", rd->path,
                            vv_type_name(t));
    if (label && (t == VV_TYPE_U32 || t == VV_TYPE_I32 || t == VV_TYPE_U64 ||
                  t == VV_TYPE_I64)) {
        /* 32-bit ids: stored as u32, exactly (64-bit inputs when their ids fit). */
        s->stored = VV_TYPE_U32;
        s->map = t == VV_TYPE_U32 ? MAP_IDENT : MAP_SHIFT;
        s->lo = 0;
    } else if (t == VV_TYPE_U8 && !(g->d->have_window && !label)) {
        s->stored = VV_TYPE_U8;
        s->map = MAP_IDENT;
    } else if (t == VV_TYPE_U16 && !(g->d->have_window && !label)) {
        s->stored = VV_TYPE_U16;
        s->map = MAP_IDENT;
    } else {
        s->stored = VV_TYPE_U16;
        s->map = label ? MAP_SHIFT : MAP_LINEAR;
        s->lo = 0;
        if (!label && g->d->have_window) {
            s->lo = g->d->window[0];
            s->hi = g->d->window[1];
            if (!(s->hi > s->lo))
                return vv_error_set(err, VV_EINVAL, 0, "--window needs lo < hi");
        }
    }
    return VV_OK;
}

/* Slice buffers: whole slices, or with columns the largest column's and the level-L volume. */
static int alloc_buffers(ingest *g, vv_error *err)
{
    uint64_t slice = g->meta.dims[0] * g->meta.dims[1];
    if (g->tile_l) {
        uint64_t wx = (uint64_t)g->span[0] * g->B + 2 * g->halo;
        uint64_t wy = (uint64_t)g->span[1] * g->B + 2 * g->halo;
        slice = (g->meta.dims[0] < wx ? g->meta.dims[0] : wx) *
                (g->meta.dims[1] < wy ? g->meta.dims[1] : wy);
    }
    for (int i = 0; i < g->nsrc; i++) {
        source *s = &g->src[i];
        s->native = s->native_buf = malloc(slice * vv_type_size(s->info->type));
        /* Stored as read: the slice is converted in place (no copy). */
        s->conv = s->map == MAP_IDENT ? s->native : malloc(slice * vv_type_size(s->stored));
        if (s->native == NULL || s->conv == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        if (g->tile_l) {
            s->rowbuf = malloc(ROWBUF_BYTES);
            /* Zeros where other ranks' columns go (a parallel ingest gathers them by OR). */
            s->coarse = calloc(g->cdims[0] * g->cdims[1] * g->cdims[2], vv_type_size(s->stored));
            if (s->rowbuf == NULL || s->coarse == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
    }
    if (g->d->gradients && (g->grad_slice = malloc(slice * 4)) == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    return VV_OK;
}

/* The type that holds the scan's original values. Without a rescale in the file they are
 * the input's; with one (slope fs, intercept fo) the stored range maps to
 * [offset, scale * max + offset], which a file type such as u16 with a negative intercept
 * cannot hold (over the stored range at level 0): the smallest integer type that does when
 * the mapping is whole numbers, else f32 (f64 stays). */
static vv_type value_type(const vv_channel_info *ci, int rescaled)
{
    if (!rescaled)
        return ci->source_type;
    double a = ci->scale * ci->vmin + ci->offset, b = ci->scale * ci->vmax + ci->offset;
    double lo = a < b ? a : b, hi = a < b ? b : a;
    if (ci->source_type == VV_TYPE_F64)
        return VV_TYPE_F64;
    if (ci->scale != floor(ci->scale) || ci->offset != floor(ci->offset))
        return VV_TYPE_F32;
    static const struct {
        vv_type t;
        double lo, hi;
    } ints[] = {{VV_TYPE_U8, 0, 255},           {VV_TYPE_I8, -128, 127},
                {VV_TYPE_U16, 0, 65535},        {VV_TYPE_I16, -32768, 32767},
                {VV_TYPE_U32, 0, 4294967295.0}, {VV_TYPE_I32, -2147483648.0, 2147483647.0}};
    /* The input's own type when it holds them, else the smallest that does. */
    for (size_t i = 0; i < sizeof ints / sizeof ints[0]; i++)
        if (ints[i].t == ci->source_type && lo >= ints[i].lo && hi <= ints[i].hi)
            return ci->source_type;
    for (size_t i = 0; i < sizeof ints / sizeof ints[0]; i++)
        if (lo >= ints[i].lo && hi <= ints[i].hi)
            return ints[i].t;
    return VV_TYPE_F32;
}

/* After a range pass: pick an exact integer shift when the values are whole numbers (any
 * integer type, or floats that hold integers) spanning at most 65536 of them. */
static void finish_mapping(source *s, int have_window)
{
    if (s->channel != VV_CH_SCALAR || s->map != MAP_LINEAR || have_window)
        return;
    if (s->integral && s->hi - s->lo <= 65535.0) {
        s->map = MAP_SHIFT;
    } else if (!(s->hi > s->lo)) {
        s->map = MAP_SHIFT; /* constant volume: everything maps to 0 */
    }
}

/* What every ingest holds beside its slices: the queues and pools of bricks and records,
 * the database cache, the workers' histograms and the readers' own buffers. */
/* Writer threads: as asked, else two for scans of 64 MiB and more (one per rank under MPI). */
static int writers_for(const vv_ingest_desc *d, const vv_volume_info *info)
{
    if (d->writers > 0)
        return d->writers;
    if (d->group && d->group->size > 1)
        return 1;
    uint64_t bytes = info->dims[0] * info->dims[1] * info->dims[2] * vv_type_size(info->type);
    return bytes >= (64ull << 20) ? 2 : 1;
}

/* Bricks the queues hold (each queue: to the workers, and to each writer): deep enough
 * that the bricker goes on reading while the workers compress the bricks of a slab (which
 * come all at once), up to 128, within an eighth of the memory budget; at least 4 per
 * worker. */
static size_t queue_cap(const vv_ingest_desc *d, const vv_volume_info *info)
{
    uint32_t B = d->brick ? d->brick : 32;
    uint32_t A = d->apron_set ? d->apron : 1;
    uint64_t S = B + 2 * A, nw = (uint64_t)writers_for(d, info);
    int threads = d->threads > 0 ? d->threads : vv_cpu_count();
    uint64_t budget = d->memory_bytes ? d->memory_bytes : (512u << 20);
    uint64_t fit = budget / 8 / ((1 + nw) * vv_brick_encode_bound(S * S * S * 4));
    uint64_t least = 4 * (uint64_t)threads + 8, q = fit < 128 ? fit : 128;
    return (size_t)(q > least ? q : least);
}

static uint64_t fixed_need(const vv_ingest_desc *d, const vv_volume_info *info, int inputs)
{
    uint32_t B = d->brick ? d->brick : 32;
    uint32_t A = d->apron_set ? d->apron : 1;
    int threads = d->threads > 0 ? d->threads : vv_cpu_count();
    uint64_t S = B + 2 * A, nw = (uint64_t)writers_for(d, info);
    uint64_t qcap = queue_cap(d, info);
    /* The bricks queued for the workers and the records for each writer, each writer's
     * database cache and other regions (its log buffer: a quarter of the cache, 1 MiB at
     * least), each input's reader. */
    return info->read_bytes * (uint64_t)inputs + (4u << 20) * (uint64_t)inputs +
           (1 + nw) * qcap * vv_brick_encode_bound(S * S * S * 4) + nw * db_cache_bytes(info) +
           (16u << 20) + (nw - 1) * (10u << 20) +
           (uint64_t)threads * ((uint64_t)VV_CH_COUNT * HIST_BINS * 8 * 2 + (64u << 10));
}

static int desc_inputs(const vv_ingest_desc *d)
{
    return 1 + (d->labels.path != NULL) + (d->labels2.path != NULL);
}

/* Bytes per stored voxel of each input (the scalar's, then the label channels'). */
typedef struct input_sizes {
    int n;
    size_t vs[3];
} input_sizes;

/* Without the inputs open: every input as wide as the scalar. */
static input_sizes sizes_of_desc(const vv_ingest_desc *d, const vv_volume_info *info)
{
    input_sizes z = {desc_inputs(d), {0}};
    for (int i = 0; i < z.n; i++)
        z.vs[i] = info->type == VV_TYPE_U8 ? 1 : 2;
    return z;
}

static uint64_t whole_need(const vv_ingest_desc *d, const vv_volume_info *info,
                           const input_sizes *z)
{
    uint32_t B = d->brick ? d->brick : 32;
    uint32_t A = d->apron_set ? d->apron : 1;
    int levels = vv_store_levels_for(info->dims, B);
    uint64_t slice = info->dims[0] * info->dims[1];
    uint64_t need = 0;
    for (int i = 0; i < z->n; i++)
        need += vv__lstream_bytes(info->dims, z->vs[i], B, A, levels) + slice * (8 + z->vs[i]);
    if (d->gradients)
        need += vv__grad_bytes(info->dims) + vv__lstream_bytes(info->dims, 4, B, A, 1) + slice * 4;
    need += vv__filter_bytes(&d->filter, info->dims[0], info->dims[1], z->vs[0]);
    return need + fixed_need(d, info, z->n);
}

uint64_t vv_ingest_memory_need(const vv_ingest_desc *d, const vv_volume_info *info)
{
    input_sizes z = sizes_of_desc(d, info);
    return whole_need(d, info, &z);
}

/* Level-0 voxels read on each side of a column of 2^L bricks: the aprons of its bricks at
 * levels below L (A voxels of level L-1 are A * 2^(L-1) of level 0), the gradient's reach
 * (2 voxels beyond an apron), rounded up to a multiple of 2^L so that the column's voxels
 * pair up at every level as the volume's do. */
static uint64_t column_halo(uint32_t A, int L, int gradients, int filter_reach)
{
    uint64_t need = (uint64_t)A << (L - 1), unit = 1ull << L;
    if (gradients && need < A + 2)
        need = A + 2;
    need += (uint64_t)filter_reach; /* the filtered voxels those read */
    return (need + unit - 1) / unit * unit;
}

static uint64_t level_dim(uint64_t d, int level)
{
    for (int k = 0; k < level; k++)
        d = (d + 1) / 2;
    return d;
}

/* The need when read in columns 2^L bricks deep (a band: across the whole width);
 * copy_slice is the buffer of inputs copied to scratch files a slice at a time. */
static uint64_t column_need(const vv_ingest_desc *d, const vv_volume_info *info,
                            const input_sizes *z, int L, int band, uint64_t copy_slice)
{
    uint32_t B = d->brick ? d->brick : 32;
    uint32_t A = d->apron_set ? d->apron : 1;
    int levels = vv_store_levels_for(info->dims, B);
    uint64_t H = column_halo(A, L, d->gradients, vv_filter_reach(&d->filter)),
             w = ((uint64_t)B << L) + 2 * H;
    uint64_t sub[3] = {info->dims[0] < w || band ? info->dims[0] : w,
                       info->dims[1] < w ? info->dims[1] : w, info->dims[2]};
    uint64_t cd[3] = {level_dim(info->dims[0], L), level_dim(info->dims[1], L),
                      level_dim(info->dims[2], L)};
    uint64_t slice = sub[0] * sub[1];
    uint64_t need = copy_slice;
    for (int i = 0; i < z->n; i++) {
        size_t vs = z->vs[i];
        need += vv__lstream_bytes(sub, vs, B, A, L + 1) + slice * (8 + vs) + ROWBUF_BYTES +
                cd[0] * cd[1] * cd[2] * vs + vv__lstream_bytes(cd, vs, B, A, levels - L);
    }
    if (d->gradients)
        need += vv__grad_bytes(sub) + vv__lstream_bytes(sub, 4, B, A, 1) + slice * 4;
    need += vv__filter_bytes(&d->filter, sub[0], sub[1], z->vs[0]);
    return need + fixed_need(d, info, z->n);
}

/* Readers that deliver whole slices only (their copy to a scratch file goes a slice at a
 * time); the others are byte streams. */
static int slice_reader(const vv_reader *r)
{
    return r->tiff != NULL || r->zarr != NULL || r->dicom != NULL;
}

/* An input read at offsets in place: an uncompressed file of one data block (raw, NRRD,
 * NIfTI, MetaImage). Others (gzip streams, TIFF, Zarr, DICOM) are copied first. */
static int seekable(const vv_reader *r)
{
    return !slice_reader(r) && !r->st.compressed && r->st.path != NULL;
}

/* Whole slices when they fit the budget (and no column size is asked for); else the
 * deepest bands that fit, else the largest square columns. Bands read every row of the file
 * once; squares narrower than the file's pages read them again for each column beside, which
 * costs when the input is larger than the page cache. */
static int choose_columns(ingest *g, uint64_t budget, vv_error *err)
{
    const vv_ingest_desc *d = g->d;
    const vv_volume_info *in = g->src[0].info;
    input_sizes z = {g->nsrc, {0}};
    for (int i = 0; i < g->nsrc; i++)
        z.vs[i] = vv_type_size(g->src[i].stored);
    uint64_t whole = whole_need(d, in, &z);
    uint64_t nmax = in->dims[0] > in->dims[1] ? in->dims[0] : in->dims[1];
    uint64_t copy_slice = 0;
    for (int i = 0; i < g->nsrc; i++)
        if (slice_reader(g->src[i].r))
            copy_slice += in->dims[0] * in->dims[1] * 8; /* TIFF, Zarr, DICOM: a slice */
    int chosen = 0, band = 0;
    uint64_t need = whole, least = whole;
    if (d->tile) {
        int L = 0;
        while ((1u << L) < d->tile)
            L++;
        if ((1u << L) != d->tile || L < 1 || L >= g->meta.levels)
            return vv_error_set(err, VV_EINVAL, 0, "--tile wants a power of two from 2 to %u, "
                                "got %u", 1u << (g->meta.levels - 1), d->tile);
        if (((uint64_t)g->B << L) < nmax) {
            chosen = L;
            need = column_need(d, in, &z, L, 0, copy_slice);
        }
    } else if (g->ranks > 1) {
        /* A parallel ingest reads square columns, at least one per rank: the deepest that
         * fit the budget (the fewer the columns, the less the halos read twice and the
         * smaller the levels left to rank 0). */
        const vv_level_info *l0 = &g->meta.ch[VV_CH_SCALAR].level[0];
        for (int L = 1; L < g->meta.levels && ((uint64_t)g->B << L) < nmax; L++) {
            uint64_t cols = (uint64_t)((l0->grid[0] + (1u << L) - 1) >> L) *
                            ((l0->grid[1] + (1u << L) - 1) >> L);
            if (cols < (uint64_t)g->ranks)
                break;
            uint64_t n = column_need(d, in, &z, L, 0, copy_slice);
            if (chosen == 0 || n <= budget) {
                chosen = L;
                need = n;
            }
        }
        if (chosen == 0)
            return vv_error_set(err, VV_EINVAL, 0, "%s: a grid of %ux%u bricks cannot be split "
                                "into %d columns (one per rank): use fewer ranks or a smaller "
                                "--brick", d->scalar.path, l0->grid[0], l0->grid[1], g->ranks);
    } else if (whole > budget) {
        for (int b = 1; b >= 0 && chosen == 0; b--)
            for (int L = 1; L < g->meta.levels &&
                            ((uint64_t)g->B << L) < (b ? in->dims[1] : nmax); L++) {
                uint64_t n = column_need(d, in, &z, L, b, copy_slice);
                least = n < least ? n : least;
                if (n <= budget) {
                    chosen = L;
                    band = b;
                    need = n;
                }
            }
        if (chosen == 0)
            need = least;
    }
    g->need = need;
    if (need > budget) {
        char a[32], b[32];
        return vv_error_set(err, VV_EBUDGET, 0,
                            "%s: a %llux%llu grid needs at least %s of --memory (given %s)",
                            d->scalar.path, (unsigned long long)in->dims[0],
                            (unsigned long long)in->dims[1], vv_format_bytes(a, sizeof a, need),
                            vv_format_bytes(b, sizeof b, budget));
    }
    /* Whole slices are one column that spans the grid, without a margin. */
    const vv_level_info *l0 = &g->meta.ch[VV_CH_SCALAR].level[0];
    g->tile_l = chosen;
    g->span[0] = chosen ? 1u << chosen : l0->grid[0];
    g->span[1] = chosen ? 1u << chosen : l0->grid[1];
    while (band && g->span[0] < l0->grid[0])
        g->span[0] *= 2;
    g->halo = chosen ? column_halo(g->A, chosen, d->gradients, vv_filter_reach(&d->filter)) : 0;
    for (int a = 0; a < 2; a++)
        g->ntiles[a] = (l0->grid[a] + g->span[a] - 1) / g->span[a];
    for (int a = 0; a < 3 && chosen; a++)
        g->cdims[a] = level_dim(in->dims[a], chosen);
    if (g->ranks > 1) {
        /* Contiguous runs of columns (rows of them, as the file's rows lie) per rank. */
        uint32_t n = g->ntiles[0] * g->ntiles[1];
        if (!chosen || n < (uint32_t)g->ranks)
            return vv_error_set(err, VV_EINVAL, 0, "%s: --tile %u gives %u columns, fewer than "
                                "the %d ranks", d->scalar.path, d->tile, n, g->ranks);
        if ((g->owner = malloc(n * sizeof *g->owner)) == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        for (uint32_t t = 0; t < n; t++)
            g->owner[t] = (uint16_t)((uint64_t)t * (uint64_t)g->ranks / n);
    }
    return VV_OK;
}

static int rm_entry(const char *path, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path);
}

static void remove_tree(const char *path)
{
    nftw(path, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
}

static uint64_t dir_bytes(const char *path, const char *name)
{
    char p[4400];
    snprintf(p, sizeof p, "%s/%s", path, name);
    struct stat st;
    return stat(p, &st) == 0 ? (uint64_t)st.st_size : 0;
}

static int check_grids(const source *a, const source *b, vv_error *err)
{
    for (int k = 0; k < 3; k++)
        if (a->info->dims[k] != b->info->dims[k])
            return vv_error_set(err, VV_EMISMATCH, 0,
                                "%s grid %llux%llux%llu does not match the scan's %llux%llux%llu",
                                b->role,
                                (unsigned long long)b->info->dims[0],
                                (unsigned long long)b->info->dims[1],
                                (unsigned long long)b->info->dims[2],
                                (unsigned long long)a->info->dims[0],
                                (unsigned long long)a->info->dims[1],
                                (unsigned long long)a->info->dims[2]);
    return VV_OK;
}

/* CRC32C of the first and the last MiB of a file (0 for folders and globs). */
static void file_ends(const char *path, uint64_t size, uint32_t *head, uint32_t *tail)
{
    *head = *tail = 0;
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return;
    /* Read in pieces through one small buffer: a fresh 1 MiB one costs more in page faults
     * than the reading does. */
    enum { MIB = 1 << 20, PIECE = 64 << 10 };
    uint8_t *buf = malloc(PIECE);
    for (int end = 0; buf && end < 2; end++) {
        uint64_t off = end == 0 || size <= MIB ? 0 : size - MIB;
        uint32_t crc = 0;
        for (uint64_t done = 0; done < MIB;) {
            ssize_t n = pread(fd, buf, PIECE, (off_t)(off + done));
            if (n <= 0)
                break;
            crc = vv_crc32c(crc, buf, (size_t)n);
            done += (uint64_t)n;
        }
        *(end == 0 ? head : tail) = crc;
    }
    free(buf);
    close(fd);
}

/* What a resumed ingest must find unchanged: its inputs (path, size, modification time, the
 * first and last MiB) and the parameters that shape the store. */
static json_t *make_identity(const ingest *g)
{
    const vv_ingest_desc *d = g->d;
    json_t *src = json_array();
    for (int i = 0; i < g->nsrc; i++) {
        /* The file named, and a detached data file (NRRD, MetaImage) when there is one. */
        const char *files[2] = {g->src[i].path, g->src[i].r->st.path};
        for (int k = 0; k < 2; k++) {
            const char *path = files[k];
            if (path == NULL || (k == 1 && strcmp(path, files[0]) == 0))
                continue;
            struct stat st = {0};
            stat(path, &st);
            uint32_t head = 0, tail = 0;
            if (S_ISREG(st.st_mode))
                file_ends(path, (uint64_t)st.st_size, &head, &tail);
            json_array_append_new(
                src, json_pack("{s:s,s:I,s:I,s:I,s:I}", "path", path, "size",
                               (json_int_t)st.st_size, "mtime", (json_int_t)st.st_mtime, "head",
                               (json_int_t)head, "tail", (json_int_t)tail));
        }
    }
    json_t *o = json_pack("{s:i,s:i,s:i,s:i,s:o}", "version", 1, "brick", (int)g->B, "apron",
                          (int)g->A, "gradients", d->gradients ? 1 : 0, "sources", src);
    if (d->have_window)
        json_object_set_new(o, "window", json_pack("[ff]", d->window[0], d->window[1]));
    if (d->label_names)
        json_object_set_new(o, "label_names", json_string(d->label_names));
    if (d->codec && d->codec != VV_CODEC_LZO1X1)
        json_object_set_new(o, "codec", json_string(vv_codec_name(d->codec)));
    if (d->filter.kind != VV_FILTER_NONE) {
        char f[64];
        vv_filter_name(&d->filter, f, sizeof f);
        json_object_set_new(o, "filter", json_string(f));
    }
    if (g->tile_l)
        json_object_set_new(o, "tile", json_pack("[ii]", (int)g->span[0], (int)g->span[1]));
    if (parallel(g))
        json_object_set_new(o, "ranks", json_pack("[ii]", g->rank, g->ranks));
    if (g->nw > 1)
        json_object_set_new(o, "writers", json_integer(g->nw));
    if (d->scalar.time_set || d->scalar.channel_set)
        json_object_set_new(o, "pick",
                            json_pack("[II]", (json_int_t)d->scalar.time,
                                      (json_int_t)d->scalar.channel));
    return o;
}

/* Compares the recorded identity with this run's; names what differs. */
static int check_identity(const json_t *was, const json_t *now, const char *partial,
                          vv_error *err)
{
    static const char *params[] = {"version", "brick", "apron", "gradients", "window",
                                   "label_names", "pick", "codec", "tile", "filter", "ranks",
                                   "writers"};
    for (size_t i = 0; i < sizeof params / sizeof params[0]; i++) {
        json_t *a = json_object_get(was, params[i]), *b = json_object_get(now, params[i]);
        if (strcmp(params[i], "ranks") == 0 && ((a == NULL) != (b == NULL) || (a && !json_equal(a, b)))) {
            json_int_t n = a ? json_integer_value(json_array_get(a, 1)) : 1;
            return vv_error_set(err, VV_EMISMATCH, 0,
                                "%s: cannot resume: the interrupted ingest ran on %lld rank%s; "
                                "resume it on as many (mpirun -np %lld)",
                                partial, (long long)n, n == 1 ? "" : "s", (long long)n);
        }
        if ((a == NULL) != (b == NULL) || (a && !json_equal(a, b)))
            return vv_error_set(err, VV_EMISMATCH, 0,
                                "%s: cannot resume: '%s' differs from the interrupted ingest "
                                "(give the same options)",
                                partial, params[i]);
    }
    json_t *sa = json_object_get(was, "sources"), *sb = json_object_get(now, "sources");
    if (json_array_size(sa) != json_array_size(sb))
        return vv_error_set(err, VV_EMISMATCH, 0,
                            "%s: cannot resume: the interrupted ingest had %zu inputs, this one "
                            "%zu",
                            partial, json_array_size(sa), json_array_size(sb));
    static const char *what[] = {"path", "size", "mtime", "head", "tail"};
    static const char *why[] = {"another file", "its size changed", "it was modified since",
                                "its first MiB changed", "its last MiB changed"};
    for (size_t i = 0; i < json_array_size(sa); i++)
        for (int k = 0; k < 5; k++) {
            json_t *a = json_object_get(json_array_get(sa, i), what[k]);
            json_t *b = json_object_get(json_array_get(sb, i), what[k]);
            if (a == NULL || b == NULL || !json_equal(a, b))
                return vv_error_set(
                    err, VV_EMISMATCH, 0, "%s: cannot resume: %s is not the input of the "
                    "interrupted ingest (%s)",
                    partial, json_string_value(json_object_get(json_array_get(sb, i), "path")),
                    why[k]);
        }
    return VV_OK;
}

/* Opens a writer's interrupted store (recovery runs), checks it is the same ingest and takes
 * the slabs its last committed batch completed. */
static int open_resumed(ingest *g, writer *w, const char *partial, vv_error *err)
{
    int rc = vv_store_open(&w->store, partial, VV_STORE_RDWR | VV_STORE_ALONE | VV_STORE_PRIVATE,
                           db_cache_bytes(g->src[0].info), err);
    if (rc != VV_OK)
        return rc;
    void *text = NULL;
    size_t len = 0;
    rc = vv_store_aux_get(w->store, "resume", &text, &len, err);
    if (rc != VV_OK) {
        vv_error_prefix(err, "%s: cannot resume", partial);
        return rc;
    }
    json_error_t je;
    json_t *was = json_loadb(text, len, 0, &je);
    free(text);
    if (was == NULL)
        return vv_error_set(err, VV_ECORRUPT, 0, "%s: the progress record does not parse: %s",
                            partial, je.text);
    rc = check_identity(was, g->identity, partial, err);
    json_t *done = json_object_get(was, "done");
    for (int c = 0; rc == VV_OK && c < VV_CH_COUNT; c++) {
        if (!g->meta.ch[c].present)
            continue;
        json_t *a = json_object_get(done, vv_channel_name(c));
        for (int l = 0; l < g->meta.ch[c].levels; l++) {
            json_int_t v = json_integer_value(json_array_get(a, (size_t)l));
            uint32_t gz = level_units(g, c, l);
            w->skip_prefix[c][l] = v > 0 ? (uint32_t)(v < (json_int_t)gz ? v : gz) : 0;
        }
    }
    json_decref(was);
    return rc;
}

/* Writer k's store: STORE.partial, or its shard-K inside. */
static void store_dir(char *out, size_t cap, const char *partial, int k)
{
    snprintf(out, cap, k ? "%s/shard-%d" : "%s", partial, k);
}

/* Makes writer w's store. */
static int make_store(ingest *g, writer *w, const char *partial, vv_error *err)
{
    char path[4200];
    store_dir(path, sizeof path, partial, w->index);
    return vv_store_open(&w->store, path,
                         VV_STORE_CREATE | VV_STORE_PRIVATE |
                             (g->large_pages ? VV_STORE_LARGE_PAGES : 0),
                         db_cache_bytes(g->src[0].info), err);
}

/* The meta record and the progress record (nothing done yet, or what a resumed ingest found)
 * go in before any brick, so that an interrupted store can be resumed. */
static int first_records(writer *w, const vv_store_meta *m, vv_error *err)
{
    int rc = vv_store_txn_begin(w->store, err);
    if (rc == VV_OK)
        rc = vv_store_meta_put(w->store, m, err);
    if (rc == VV_OK)
        rc = put_progress(w, err);
    if (rc == VV_OK)
        rc = vv_store_txn_commit(w->store, err);
    return rc;
}

static void *opener_main(void *arg)
{
    ingest *g = arg;
    pthread_setname_np(pthread_self(), "vv-open");
    vv_error e = {0};
    for (int k = 0; k < g->nw && e.code == VV_OK; k++)
        if (make_store(g, &g->wr[k], g->open_partial, &e) == VV_OK)
            first_records(&g->wr[k], &g->open_meta, &e);
    pthread_mutex_lock(&g->open_mu);
    g->open_err = e;
    g->opened = 1;
    pthread_cond_broadcast(&g->open_cv);
    pthread_mutex_unlock(&g->open_mu);
    return NULL;
}

/* Waits for the stores (at once when setup made them); VV_OK or the opener's error. */
static int wait_open(ingest *g)
{
    if (!g->deferred)
        return VV_OK;
    pthread_mutex_lock(&g->open_mu);
    while (!g->opened)
        pthread_cond_wait(&g->open_cv, &g->open_mu);
    pthread_mutex_unlock(&g->open_mu);
    return g->open_err.code;
}

static int setup(ingest *g, const char *partial, vv_error *err)
{
    const vv_ingest_desc *d = g->d;
    int rc = open_source(g, &g->src[0], &d->scalar, "scan", VV_CH_SCALAR, err);
    g->nsrc = 1;
    if (rc == VV_OK && d->labels.path) {
        rc = open_source(g, &g->src[1], &d->labels, "labels", VV_CH_LABEL, err);
        g->nsrc = 2;
        if (rc == VV_OK && (rc = check_grids(&g->src[0], &g->src[1], err)) != VV_OK)
            vv_error_prefix(err, "%s", d->labels.path);
    }
    if (rc == VV_OK && d->labels2.path) {
        rc = open_source(g, &g->src[g->nsrc], &d->labels2, "labels2", VV_CH_LABEL2, err);
        g->nsrc++;
        if (rc == VV_OK && (rc = check_grids(&g->src[0], &g->src[g->nsrc - 1], err)) != VV_OK)
            vv_error_prefix(err, "%s", d->labels2.path);
    }
    if (rc != VV_OK)
        return rc;
    const vv_volume_info *in = g->src[0].info;
    vv_store_meta *m = &g->meta;
    memset(m, 0, sizeof *m);
    memcpy(m->dims, in->dims, sizeof m->dims);
    memcpy(m->spacing, in->spacing, sizeof m->spacing);
    m->world = in->world;
    snprintf(m->unit, sizeof m->unit, "%s", in->unit);
    m->brick = g->B;
    m->apron = g->A;
    m->codec = d->codec ? d->codec : VV_CODEC_LZO1X1;
    if (d->filter.kind != VV_FILTER_NONE)
        vv_filter_name(&d->filter, m->filter, sizeof m->filter);
    m->levels = vv_store_levels_for(m->dims, g->B);
    for (int k = 0; k < 3; k++)
        if ((m->dims[k] + g->B - 1) / g->B > 65535)
            return vv_error_set(err, VV_ERANGE, 0, "%s: %llu voxels on axis %d need more than "
                                "65535 bricks; use a larger --brick",
                                d->scalar.path, (unsigned long long)m->dims[k], k);
    snprintf(m->state, sizeof m->state, "ingesting");
    vv_store_meta_layout(m);
    rc = choose_columns(g, d->memory_bytes ? d->memory_bytes : (512u << 20), err);
    if (rc == VV_OK)
        rc = alloc_buffers(g, err);
    if (rc != VV_OK)
        return rc;
    if (d->label_names) {
        rc = vv_label_table_read(d->label_names, d->label_lut, &m->labels, &m->label_count, err);
        if (rc != VV_OK)
            return rc;
    }
    /* Format 3 only where it is needed: older builds read every store without 32-bit ids. */
    m->format_version = 2;
    for (int i = 0; i < g->nsrc; i++) {
        source *s = &g->src[i];
        vv_channel_info *ci = &m->ch[s->channel];
        ci->present = 1;
        ci->type = s->stored;
        if (s->stored == VV_TYPE_U32)
            m->format_version = 3;
        ci->source_type = s->info->type;
        ci->levels = m->levels;
        snprintf(ci->source, sizeof ci->source, "%s", vv_path_base(s->path));
    }
    if (d->gradients) {
        vv_channel_info *ci = &m->ch[VV_CH_GRADIENT];
        ci->present = 1;
        ci->type = VV_TYPE_U32;
        ci->source_type = in->type;
        ci->levels = 1;
        ci->scale = 1.0;
        snprintf(ci->source, sizeof ci->source, "%s", vv_path_base(d->scalar.path));
    }
    g->nw = writers_for(d, in);
    if (parallel(g))
        g->nw = 1; /* a rank writes its own shard */
    if (g->nw > MAX_WRITERS)
        return vv_error_set(err, VV_EINVAL, 0, "--writers wants 1 to %d, got %d", MAX_WRITERS,
                            g->nw);
    uint64_t bricks[MAX_WRITERS] = {0}; /* of each writer, for its batch size */
    for (int c = 0; c < VV_CH_COUNT; c++)
        for (int l = 0; m->ch[c].present && l < m->ch[c].levels; l++) {
            const vv_level_info *li = &m->ch[c].level[l];
            size_t n = (size_t)li->grid[0] * li->grid[1] * li->grid[2];
            uint32_t units = level_units(g, c, l);
            g->nodes[c][l] = calloc(n, sizeof(vv_node_info));
            if (g->nodes[c][l] == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            for (size_t i = 0; i < n; i++)
                g->nodes[c][l][i].state = VV_BRICK_ABSENT;
            for (int k = 0; k < g->nw; k++) {
                writer *w = &g->wr[k];
                w->slab_count[c][l] = calloc(units, sizeof(uint32_t));
                w->unit_need[c][l] = malloc(units * sizeof(uint32_t));
                if (w->slab_count[c][l] == NULL || w->unit_need[c][l] == NULL)
                    return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                for (uint32_t u = 0; u < units; u++) {
                    w->unit_need[c][l][u] = unit_bricks(g, k, c, l, u);
                    bricks[k] += w->unit_need[c][l][u];
                }
            }
        }
    /* A batch: a sixteenth of the bricks a writer writes (so that an interrupted ingest keeps
     * most of what it did), BATCH_MIN to BATCH_RECORDS records. */
    for (int k = 0; k < g->nw; k++) {
        uint64_t b = bricks[k] / 16;
        g->wr[k].batch_records =
            b < BATCH_MIN ? BATCH_MIN : b > BATCH_RECORDS ? BATCH_RECORDS : (uint32_t)b;
    }
    g->identity = make_identity(g);
    if (g->identity == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    /* Large pages where records are large: bricks of 64 KiB and more (u16 scans in bricks of
     * 32), whose records stay tens of KiB after compression. */
    uint64_t S = (uint64_t)g->B + 2 * g->A;
    g->large_pages = S * S * S * vv_type_size(g->src[0].stored) >= (64u << 10);
    /* A fresh ingest in one process: the opener thread makes the stores (their environments,
     * databases and first records take as long as reading the first slices). */
    g->deferred = !g->resumed && !parallel(g);
    for (int k = 0; k < g->nw; k++) {
        g->wr[k].g = g;
        g->wr[k].index = k;
    }
    if (g->deferred) {
        g->open_partial = partial;
        if (vv_store_meta_copy(&g->open_meta, m) != VV_OK) {
            g->deferred = 0; /* (nothing will wait for an opener) */
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
    }
    for (int k = 0; k < g->nw && rc == VV_OK && !g->deferred; k++) {
        writer *w = &g->wr[k];
        char path[4200];
        store_dir(path, sizeof path, partial, k);
        struct stat st;
        int resumed = g->resumed && (k == 0 || stat(path, &st) == 0);
        if (resumed) {
            rc = open_resumed(g, w, path, err);
            if (rc == VV_ENOTFOUND || rc == VV_EFORMAT) {
                /* Killed before this store or its first commit existed: nothing to keep (of
                 * the whole ingest when it is the first writer's). */
                vv_store_close(w->store);
                w->store = NULL;
                remove_tree(k ? path : partial);
                vv_error_clear(err);
                resumed = 0;
                memset(w->skip_prefix, 0, sizeof w->skip_prefix);
                if (k == 0)
                    g->resumed = 0;
                rc = VV_OK;
            }
        }
        if (rc == VV_OK && !resumed)
            rc = make_store(g, w, partial, err);
        if (rc == VV_OK)
            rc = first_records(w, m, err);
    }
    if (rc != VV_OK)
        return rc;
    for (int i = 0; i < g->nsrc; i++) {
        /* A scratch copy left by a killed ingest is made again. */
        char path[4200];
        scratch_name(path, sizeof path, partial, g->src[i].role);
        unlink(path);
    }
    return VV_OK;
}

/* ---- columns ---------------------------------------------------------------------------- */

static int write_full(int fd, const void *buf, size_t n, uint64_t off, const char *path,
                      vv_error *err)
{
    size_t put = 0;
    while (put < n) {
        ssize_t r = pwrite(fd, (const uint8_t *)buf + put, n - put, (off_t)(off + put));
        if (r < 0 && errno == EINTR)
            continue;
        if (r < 0)
            return vv_error_set(err, VV_EIO, errno, "%s: cannot write: %s", path,
                                strerror(errno));
        put += (size_t)r;
    }
    return VV_OK;
}

/* Copies an input that cannot be read at an offset (a gzip stream, TIFF, Zarr, DICOM) to a
 * scratch file in the partial store, in its own voxel type and the host's byte order. */
static int spill_source(ingest *g, source *s, const char *partial, vv_progress *p,
                        uint64_t *done, vv_error *err)
{
    char path[4200];
    scratch_name(path, sizeof path, partial, s->role);
    s->spill = strdup(path);
    if (s->spill == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    s->box_fd = open(path, O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (s->box_fd < 0)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot create a scratch copy: %s", path,
                            strerror(errno));
    s->box_off = 0;
    s->box_swap = 0;
    const vv_volume_info *in = s->info;
    size_t ts = vv_type_size(in->type);
    uint64_t slice = in->dims[0] * in->dims[1] * ts, total = slice * in->dims[2];
    uint8_t *buf = slice_reader(s->r) ? malloc(slice) : s->rowbuf;
    if (buf == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = VV_OK;
    for (uint64_t off = 0; off < total && rc == VV_OK;) {
        size_t k;
        if (slice_reader(s->r)) {
            k = slice;
            rc = vv_reader_read(s->r, buf, 1, err);
        } else {
            k = total - off < ROWBUF_BYTES ? (size_t)(total - off) : ROWBUF_BYTES;
            rc = vv__stream_read(&s->r->st, buf, k, err);
            if (rc == VV_OK && s->r->swap)
                vv__swap_bytes(buf, k / ts, ts);
        }
        if (rc == VV_OK && (rc = write_full(s->box_fd, buf, k, off, path, err)) != VV_OK &&
            (err->sys == ENOSPC || err->sys == EFBIG))
            g->wr[0].store_fault = 1;
        off += k;
        *done += k;
        if (!g->d->quiet)
            vv_progress_update(p, *done);
    }
    if (buf != s->rowbuf)
        free(buf);
    g->spilled += total;
    return rc;
}

static void drop_spills(ingest *g)
{
    for (int i = 0; i < g->nsrc; i++) {
        source *s = &g->src[i];
        if (s->spill == NULL)
            continue;
        if (s->box_fd >= 0)
            close(s->box_fd);
        s->box_fd = -1;
        unlink(s->spill);
        free(s->spill);
        s->spill = NULL;
    }
}

/* Reads slice z of the column being read (g->org, g->size) into s->native: the next whole
 * slice from the reader, or the column's part of it from the file. */
static int read_box(ingest *g, source *s, uint64_t z, vv_error *err)
{
    if (!g->tile_l)
        return vv_reader_read(s->r, s->native, 1, err);
    const uint64_t nx = s->info->dims[0], ny = s->info->dims[1];
    const size_t ts = vv_type_size(s->info->type);
    const uint64_t x0 = g->org[0], w = g->size[0], y0 = g->org[1], h = g->size[1];
    const uint64_t base = s->box_off + z * ny * nx * ts;
    const char *path = box_path(s);
    uint8_t *out = s->native;
    int rc = VV_OK;
    if (w == nx) {
        rc = pread_full(s->box_fd, out, h * nx * ts, base + y0 * nx * ts, path, err);
    } else if (nx * ts > 16384 || nx * ts > ROWBUF_BYTES || (parallel(g) && nx > 2 * w)) {
        /* Long rows, or ranks sharing a file whose rows are more than twice the column's
         * width (whole rows would read the file several times over): the column's part of
         * each. */
        for (uint64_t y = 0; y < h && rc == VV_OK; y++)
            rc = pread_full(s->box_fd, out + y * w * ts, w * ts, base + ((y0 + y) * nx + x0) * ts,
                            path, err);
    } else {
        /* Short rows: several whole ones a read (one call instead of many). */
        uint64_t per = ROWBUF_BYTES / (nx * ts);
        for (uint64_t y = 0; y < h && rc == VV_OK; y += per) {
            uint64_t k = h - y < per ? h - y : per;
            rc = pread_full(s->box_fd, s->rowbuf, k * nx * ts, base + (y0 + y) * nx * ts, path,
                            err);
            for (uint64_t r = 0; r < k && rc == VV_OK; r++)
                memcpy(out + (y + r) * w * ts, s->rowbuf + (r * nx + x0) * ts, w * ts);
        }
    }
    if (rc == VV_OK && s->box_swap)
        vv__swap_bytes(out, w * h, ts);
    return rc;
}

static source *source_of(ingest *g, int channel)
{
    for (int i = 0; i < g->nsrc; i++)
        if (g->src[i].channel == channel)
            return &g->src[i];
    return NULL;
}

/* Level L of a column's own part, into the level-L volume. */
static int coarse_sink(void *ctx, int channel, uint64_t z, const void *slice,
                       const uint64_t org[2], const uint64_t size[2])
{
    ingest *g = ctx;
    source *s = source_of(g, channel);
    size_t vs = vv_type_size(s->stored);
    int L = g->tile_l;
    uint64_t x0 = g->in_lo[0] >> L, x1 = level_dim(g->in_hi[0], L);
    uint64_t y0 = g->in_lo[1] >> L, y1 = level_dim(g->in_hi[1], L);
    for (uint64_t y = y0; y < y1; y++)
        memcpy(s->coarse + ((z * g->cdims[1] + y) * g->cdims[0] + x0) * vs,
               (const uint8_t *)slice + ((y - org[1]) * size[0] + (x0 - org[0])) * vs,
               (x1 - x0) * vs);
    return VV_OK;
}

static vv__reduce reduce_of(int channel)
{
    return channel == VV_CH_SCALAR ? VV__REDUCE_AVERAGE : VV__REDUCE_MODE;
}

enum { COLUMNS_GRAD_MAX, COLUMNS_MAIN };

/* One pass over the columns: the gradient's largest magnitude (the scan only), or the
 * bricks of levels 0..L-1 of every channel and level L into the level-L volumes (whole
 * slices: one column, every level). */
/* One slice of a source to its level stream (the main pass) and, for the scan, to the
 * gradient. */
static int push_scan(ingest *g, source *s, int kind, const void *slice)
{
    int rc = VV_OK;
    if (kind == COLUMNS_MAIN)
        rc = vv__lstream_push(s->ls, slice);
    if (rc == VV_OK && s->channel == VV_CH_SCALAR && g->grad)
        rc = vv__grad_push(g->grad, slice);
    return rc;
}

static int column_pass(ingest *g, int kind, vv_progress *p, uint64_t *done, vv_error *err)
{
    const vv_ingest_desc *d = g->d;
    const uint64_t *dims = g->meta.dims;
    const uint64_t span[2] = {(uint64_t)g->span[0] * g->B, (uint64_t)g->span[1] * g->B};
    const vv_level_info *l0 = &g->meta.ch[VV_CH_SCALAR].level[0];
    int rc = VV_OK;
    for (uint32_t ty = 0; ty < g->ntiles[1] && rc == VV_OK; ty++)
        for (uint32_t tx = 0; tx < g->ntiles[0] && rc == VV_OK; tx++) {
            if (!owns_column(g, ty * g->ntiles[0] + tx))
                continue; /* another rank's */
            uint32_t t[2] = {tx, ty};
            for (int a = 0; a < 2; a++) {
                g->in_lo[a] = t[a] * span[a];
                g->in_hi[a] = g->in_lo[a] + span[a] < dims[a] ? g->in_lo[a] + span[a] : dims[a];
                g->org[a] = g->in_lo[a] > g->halo ? g->in_lo[a] - g->halo : 0;
                uint64_t e = g->in_hi[a] + g->halo < dims[a] ? g->in_hi[a] + g->halo : dims[a];
                g->size[a] = e - g->org[a];
            }
            uint64_t n = g->size[0] * g->size[1];
            uint64_t own = (g->in_hi[0] - g->in_lo[0]) * (g->in_hi[1] - g->in_lo[1]);
            vv__lwindow w = {{g->org[0], g->org[1]},
                             {g->size[0], g->size[1]},
                             {tx * g->span[0], (tx + 1) * g->span[0] < l0->grid[0]
                                                   ? (tx + 1) * g->span[0]
                                                   : l0->grid[0],
                              ty * g->span[1], (ty + 1) * g->span[1] < l0->grid[1]
                                                   ? (ty + 1) * g->span[1]
                                                   : l0->grid[1]},
                             0,
                             g->tile_l ? coarse_sink : NULL};
            int levels = g->tile_l ? g->tile_l : g->meta.levels;
            int nsrc = kind == COLUMNS_MAIN ? g->nsrc : 1;
            for (int i = 0; i < nsrc && kind == COLUMNS_MAIN; i++) {
                source *s = &g->src[i];
                s->ls = vv__lstream_create(s->channel, dims, vv_type_size(s->stored),
                                                  g->B, g->A, levels, reduce_of(s->channel),
                                                  &w, on_brick, brick_alloc, g);
                if (s->ls == NULL)
                    rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            }
            if (d->gradients && rc == VV_OK) {
                uint64_t sub[3] = {g->size[0], g->size[1], dims[2]};
                g->gslice = n;
                g->grad = vv__grad_create(sub, vv_type_size(g->src[0].stored),
                                          kind == COLUMNS_MAIN ? grad_out_cb : grad_max_cb, g);
                if (g->grad == NULL)
                    rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                if (kind == COLUMNS_MAIN && rc == VV_OK) {
                    vv__lwindow gw = w;
                    gw.sink = NULL;
                    g->grad_ls = vv__lstream_create(VV_CH_GRADIENT, dims, 4, g->B, g->A,
                                                           1, VV__REDUCE_NONE, &gw, on_brick,
                                                           brick_alloc, g);
                    if (g->grad_ls == NULL)
                        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                }
            }
            vv__filter *filt = NULL;
            if (d->filter.kind != VV_FILTER_NONE && rc == VV_OK &&
                (filt = vv__filter_create(&d->filter, g->size[0], g->size[1], dims[2],
                                          vv_type_size(g->src[0].stored), g->threads)) == NULL)
                rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            for (uint64_t z = 0; z < dims[2] && rc == VV_OK; z++) {
                for (int i = 0; i < nsrc && rc == VV_OK; i++) {
                    source *s = &g->src[i];
                    int filtered = filt && s->channel == VV_CH_SCALAR;
                    /* Stored as read: straight into the ring of level 0 (no copy). */
                    s->native = kind == COLUMNS_MAIN && s->map == MAP_IDENT && !filtered
                                    ? vv__lstream_next_slot(s->ls)
                                    : s->native_buf;
                    if (s->map == MAP_IDENT)
                        s->conv = s->native;
                    rc = read_box(g, s, z, err);
                    if (rc == VV_OK)
                        rc = convert_slice(s, n, g->size[0], g->org[0], g->org[1], z, err);
                    if (rc != VV_OK) {
                        if (strncmp(err->msg, s->path, strlen(s->path)) != 0)
                            vv_error_prefix(err, "%s", s->path);
                        break;
                    }
                    if (filtered) {
                        /* The filter's output lags its input by its reach. */
                        rc = vv__filter_push(filt, s->conv);
                        for (const void *o; rc == VV_OK && (o = vv__filter_next(filt));)
                            rc = push_scan(g, s, kind, o);
                    } else {
                        rc = push_scan(g, s, kind, s->conv);
                    }
                    *done += own * vv_type_size(s->info->type);
                }
                if (has_failed(g) && rc == VV_OK)
                    rc = VV_EIO;
                if (!d->quiet)
                    vv_progress_update(p, *done);
            }
            vv__filter_destroy(filt);
            for (int i = 0; i < g->nsrc; i++) {
                vv__lstream_destroy(g->src[i].ls);
                g->src[i].ls = NULL;
            }
            vv__grad_destroy(g->grad);
            g->grad = NULL;
            vv__lstream_destroy(g->grad_ls);
            g->grad_ls = NULL;
        }
    return rc;
}

/* Levels L and up of every channel, from the level-L volumes the columns filled. */
static int coarse_levels(ingest *g, vv_error *err)
{
    uint32_t grid[2] = {(uint32_t)((g->cdims[0] + g->B - 1) / g->B),
                        (uint32_t)((g->cdims[1] + g->B - 1) / g->B)};
    vv__lwindow w = {{0, 0}, {g->cdims[0], g->cdims[1]}, {0, grid[0], 0, grid[1]},
                     g->tile_l, NULL};
    int rc = VV_OK;
    for (int i = 0; i < g->nsrc && rc == VV_OK; i++) {
        source *s = &g->src[i];
        size_t vs = vv_type_size(s->stored);
        s->ls = vv__lstream_create(s->channel, g->cdims, vs, g->B, g->A,
                                          g->meta.levels - g->tile_l, reduce_of(s->channel),
                                          &w, on_brick, brick_alloc, g);
        if (s->ls == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        size_t slice = (size_t)(g->cdims[0] * g->cdims[1]) * vs;
        for (uint64_t z = 0; z < g->cdims[2] && rc == VV_OK && !has_failed(g); z++)
            rc = vv__lstream_push(s->ls, s->coarse + z * slice);
        vv__lstream_destroy(s->ls);
        s->ls = NULL;
    }
    if (rc != VV_OK && err->code == VV_OK)
        vv_error_set(err, rc, 0, "ingest stopped: %s", vv_strerror(rc));
    return rc;
}

/* The scan's value mapping, once its range is known. */
static void set_mapping(ingest *g)
{
    source *sc = &g->src[0];
    const vv_volume_info *in = sc->info;
    finish_mapping(sc, g->d->have_window);
    vv_channel_info *ci = &g->meta.ch[VV_CH_SCALAR];
    double fs = in->scale, fo = in->offset;
    if (sc->map == MAP_IDENT) {
        ci->scale = fs;
        ci->offset = fo;
    } else if (sc->map == MAP_SHIFT) {
        ci->scale = fs;
        ci->offset = fs * sc->lo + fo;
    } else {
        double sl = (sc->hi - sc->lo) / 65535.0;
        ci->scale = fs * sl;
        ci->offset = fs * sc->lo + fo;
    }
    ci->value_type = ci->source_type; /* widened at the end if the rescale needs it */
    g->rescaled = fs != 1 || fo != 0;
    for (int i = 1; i < g->nsrc; i++) {
        g->meta.ch[g->src[i].channel].value_type = g->meta.ch[g->src[i].channel].source_type;
        g->meta.ch[g->src[i].channel].scale = 1.0;
        g->meta.ch[g->src[i].channel].offset = 0.0;
    }
}

static int run_passes(ingest *g, const char *partial, vv_progress *p, vv_error *err)
{
    const vv_ingest_desc *d = g->d;
    source *sc = &g->src[0];
    uint64_t done = 0;
    int rc = VV_OK;
    for (int i = 0; i < g->nsrc && rc == VV_OK && g->tile_l; i++) {
        source *s = &g->src[i];
        if (seekable(s->r)) {
            s->box_fd = s->r->st.fd;
            s->box_off = s->r->st.file_offset;
            s->box_swap = s->r->swap;
        } else if (wait_open(g) != VV_OK) {
            /* (the scratch copy goes into the store's folder) */
            fail_with(g, &g->open_err);
            rc = VV_EIO;
        } else {
            rc = spill_source(g, s, partial, p, &done, err);
        }
    }
    /* In a parallel ingest every rank takes the steps below in this order, failed or not:
     * each ends in a collective step. */
    rc = group_agree(g, rc, err);
    if (rc == VV_OK && sc->map == MAP_LINEAR && !d->have_window)
        rc = range_pass(g, sc, p, &done, err);
    if (rc != VV_OK)
        return rc;
    set_mapping(g);
    if (d->gradients) {
        rc = column_pass(g, COLUMNS_GRAD_MAX, p, &done, err);
        if (rc == VV_OK && !g->tile_l)
            rc = vv_reader_rewind(sc->r, err);
        rc = group_agree(g, rc, err);
        if (rc == VV_OK)
            rc = group_reduce(g, &g->grad_max, 1, VV_GROUP_MAX_F64, 0, err);
        if (rc != VV_OK)
            return rc;
        g->meta.ch[VV_CH_GRADIENT].gradient_max = g->grad_max;
    }
    rc = column_pass(g, COLUMNS_MAIN, p, &done, err);
    if (rc == VV_OK && has_failed(g))
        rc = VV_EIO;
    if (parallel(g)) {
        /* The level-L parts of the other ranks' columns, to rank 0. */
        rc = group_agree(g, rc, err);
        for (int i = 0; i < g->nsrc && rc == VV_OK; i++)
            rc = group_reduce(g, g->src[i].coarse,
                              g->cdims[0] * g->cdims[1] * g->cdims[2] *
                                  vv_type_size(g->src[i].stored),
                              VV_GROUP_OR_U8, 1, err);
    }
    if (rc == VV_OK && g->tile_l && !has_failed(g) && g->rank == 0)
        rc = coarse_levels(g, err);
    if (rc != VV_OK && err->code == VV_OK)
        vv_error_set(err, rc, 0, "ingest stopped: %s", vv_strerror(rc));
    return rc;
}

/* Whether this rank makes brick (x, y) of level l. */
static int makes(const ingest *g, int l, uint32_t x, uint32_t y)
{
    if (!column_level(g, (uint32_t)l))
        return g->rank == 0;
    uint32_t t = (y / (g->span[1] >> l)) * g->ntiles[0] + x / (g->span[0] >> l);
    return owns_column(g, t);
}

/* A parallel ingest: what every rank counted, to rank 0 (collective): the node index
 * entries of the bricks each made, the level counters, histograms and id ranges. */
static int gather_results(ingest *g, vv_error *err)
{
    vv_store_meta *m = &g->meta;
    int rc = VV_OK;
    for (int c = 0; c < VV_CH_COUNT && rc == VV_OK; c++)
        for (int l = 0; m->ch[c].present && l < m->ch[c].levels && rc == VV_OK; l++) {
            vv_level_info *li = &m->ch[c].level[l];
            size_t n = (size_t)li->grid[0] * li->grid[1] * li->grid[2];
            uint32_t *e = malloc(n * 3 * sizeof *e);
            if (e == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            vv_node_info *ni = g->nodes[c][l];
            for (size_t i = 0; i < n; i++) {
                int mine = makes(g, l, (uint32_t)(i % li->grid[0]),
                                 (uint32_t)(i / li->grid[0] % li->grid[1]));
                e[3 * i] = mine ? ni[i].state : 0;
                e[3 * i + 1] = mine ? ni[i].vmin : 0;
                e[3 * i + 2] = mine ? ni[i].vmax : 0;
            }
            rc = group_reduce(g, e, n * 3, VV_GROUP_MAX_U32, 1, err);
            for (size_t i = 0; i < n && g->rank == 0 && rc == VV_OK; i++)
                ni[i] = (vv_node_info){(uint8_t)e[3 * i], e[3 * i + 1], e[3 * i + 2]};
            free(e);
            uint64_t k[4] = {li->stored, li->uniform, li->raw_bytes, li->db_bytes};
            if (rc == VV_OK)
                rc = group_reduce(g, k, 4, VV_GROUP_SUM_U64, 1, err);
            li->stored = k[0];
            li->uniform = k[1];
            li->raw_bytes = k[2];
            li->db_bytes = k[3];
        }
    /* Each rank's workers' histograms and id ranges in its first worker's, then across. */
    for (int w = 1; w < g->threads; w++)
        for (int c = 0; c < VV_CH_COUNT; c++) {
            size_t nb = hist_bins(g, c);
            for (size_t i = 0; i < nb; i++)
                g->hist[0][c][i] += g->hist[w][c][i];
            memset(g->hist[w][c], 0, nb * sizeof g->hist[w][c][0]);
            g->ids[0][c][0] = g->ids[w][c][0] < g->ids[0][c][0] ? g->ids[w][c][0] : g->ids[0][c][0];
            g->ids[0][c][1] = g->ids[w][c][1] > g->ids[0][c][1] ? g->ids[w][c][1] : g->ids[0][c][1];
            g->ids[w][c][0] = UINT32_MAX;
            g->ids[w][c][1] = 0;
        }
    uint32_t lo[VV_CH_COUNT], hi[VV_CH_COUNT];
    for (int c = 0; c < VV_CH_COUNT; c++) {
        lo[c] = g->ids[0][c][0];
        hi[c] = g->ids[0][c][1];
    }
    if (rc == VV_OK)
        rc = group_reduce(g, g->hist[0], (size_t)VV_CH_COUNT * HIST_BINS, VV_GROUP_SUM_U64, 1,
                          err);
    if (rc == VV_OK)
        rc = group_reduce(g, lo, VV_CH_COUNT, VV_GROUP_MIN_U32, 1, err);
    if (rc == VV_OK)
        rc = group_reduce(g, hi, VV_CH_COUNT, VV_GROUP_MAX_U32, 1, err);
    for (int c = 0; c < VV_CH_COUNT; c++) {
        g->ids[0][c][0] = lo[c];
        g->ids[0][c][1] = hi[c];
    }
    return rc;
}

/* Where the shards are, for the shard record: the ranks' columns, or the writers' columns
 * of 2x2 bricks at level 0; and each one's owner. */
static int put_shards(ingest *g, vv_error *err)
{
    if (parallel(g)) {
        vv_shard_layout l = {g->ranks, g->tile_l, {g->span[0], g->span[1]},
                             {g->ntiles[0], g->ntiles[1]}, g->owner};
        return vv_store_shards_put(g->wr[0].store, &l, err);
    }
    const uint32_t *g0 = g->meta.ch[VV_CH_SCALAR].level[0].grid;
    uint32_t cx = (g0[0] + 1) / 2, cy = (g0[1] + 1) / 2;
    uint16_t *owner = malloc((size_t)cx * cy * sizeof *owner);
    if (owner == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (uint32_t y = 0; y < cy; y++)
        for (uint32_t x = 0; x < cx; x++) {
            vv_brick_key k = {0, 0, 2 * x, 2 * y, 0};
            owner[(size_t)y * cx + x] = (uint16_t)writer_of(g, &k);
        }
    vv_shard_layout l = {g->nw, 1, {2, 2}, {cx, cy}, owner};
    int rc = vv_store_shards_put(g->wr[0].store, &l, err);
    free(owner);
    return rc;
}

/* A shard's meta record: its bricks alone, read through the store that holds it. */
static int finish_shard(ingest *g, vv_store *s, vv_error *err)
{
    vv_store_meta m = g->meta;
    snprintf(m.state, sizeof m.state, "shard");
    m.complete = 0;
    int rc = vv_store_txn_begin(s, err);
    if (rc == VV_OK)
        rc = vv_store_meta_put(s, &m, err);
    if (rc == VV_OK)
        rc = vv_store_txn_commit(s, err);
    return rc;
}

static int finish_meta(ingest *g, vv_error *err)
{
    vv_store_meta *m = &g->meta;
    int rc = VV_OK;
    for (int k = 1; k < g->nw && rc == VV_OK; k++)
        rc = finish_shard(g, g->wr[k].store, err);
    if (rc != VV_OK || g->rank > 0)
        return rc == VV_OK ? finish_shard(g, g->wr[0].store, err) : rc;
    for (int c = 0; c < VV_CH_COUNT; c++) {
        vv_channel_info *ci = &m->ch[c];
        if (!ci->present)
            continue;
        for (int l = 0; l < ci->levels; l++) {
            vv_level_info *li = &ci->level[l];
            uint64_t total = (uint64_t)li->grid[0] * li->grid[1] * li->grid[2];
            li->absent = total - li->stored - li->uniform;
        }
    }
    rc = vv_store_txn_begin(g->wr[0].store, err);
    for (int c = 0; c < VV_CH_COUNT && rc == VV_OK; c++) {
        if (!m->ch[c].present || c == VV_CH_GRADIENT)
            continue;
        if (m->ch[c].type == VV_TYPE_U32) {
            uint32_t lo = UINT32_MAX, hi = 0;
            for (int w = 0; w < g->threads; w++) {
                lo = g->ids[w][c][0] < lo ? g->ids[w][c][0] : lo;
                hi = g->ids[w][c][1] > hi ? g->ids[w][c][1] : hi;
            }
            m->ch[c].vmin = lo <= hi ? lo : 0;
            m->ch[c].vmax = lo <= hi ? hi : 0;
            continue;
        }
        size_t bins = hist_bins(g, c);
        if (bins == 0)
            continue;
        uint64_t *h = calloc(bins, sizeof *h);
        if (h == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        for (int w = 0; w < g->threads; w++)
            for (size_t i = 0; i < bins; i++)
                h[i] += g->hist[w][c][i];
        size_t lo = 0, hi = bins - 1;
        while (lo < bins - 1 && h[lo] == 0)
            lo++;
        while (hi > 0 && h[hi] == 0)
            hi--;
        m->ch[c].vmin = (uint32_t)(lo <= hi ? lo : 0);
        m->ch[c].vmax = (uint32_t)(lo <= hi ? hi : 0);
        rc = vv_store_histogram_put(g->wr[0].store, c, h, bins, err);
        free(h);
    }
    m->ch[VV_CH_SCALAR].value_type = value_type(&m->ch[VV_CH_SCALAR], g->rescaled);
    for (int c = 0; c < VV_CH_COUNT && rc == VV_OK; c++)
        for (int l = 0; m->ch[c].present && l < m->ch[c].levels && rc == VV_OK; l++) {
            const vv_level_info *li = &m->ch[c].level[l];
            rc = vv_store_nodes_put(g->wr[0].store, c, l, g->nodes[c][l],
                                    (size_t)li->grid[0] * li->grid[1] * li->grid[2], err);
        }
    snprintf(m->state, sizeof m->state, "complete");
    m->complete = 1;
    if (rc == VV_OK && (parallel(g) || g->nw > 1))
        rc = put_shards(g, err);
    if (rc == VV_OK)
        rc = vv_store_meta_put(g->wr[0].store, m, err);
    if (rc == VV_OK)
        rc = vv_store_txn_commit(g->wr[0].store, err);
    return rc;
}

static int place_store(const char *partial, const char *out, int force, vv_error *err)
{
    struct stat st;
    char old[4096] = "";
    if (stat(out, &st) == 0) {
        if (!force)
            return vv_error_set(err, VV_EEXIST, 0, "%s already exists (use --force)", out);
        snprintf(old, sizeof old, "%s.old-%ld", out, (long)getpid());
        if (rename(out, old) != 0)
            return vv_error_set(err, VV_EIO, errno, "%s: cannot move aside: %s", out,
                                strerror(errno));
    }
    if (rename(partial, out) != 0) {
        int e = errno;
        if (old[0])
            rename(old, out);
        return vv_error_set(err, VV_EIO, e, "%s: cannot rename into place: %s", out,
                            strerror(e));
    }
    if (old[0])
        remove_tree(old);
    return VV_OK;
}

int vv_ingest_run(const vv_ingest_desc *d, vv_ingest_report *rep, vv_error *err)
{
    memset(rep, 0, sizeof *rep);
    rep->failed_rank = -1;
    double t0 = vv_now();
    const vv_group *grp = d->group && d->group->size > 1 ? d->group : NULL;
    int rank = grp ? grp->rank : 0;
    struct stat st;
    char *partial = NULL, *mine = NULL; /* the store's partial folder, and this rank's */
    int have_partial = 0, rc = VV_OK;
    if (d->out == NULL)
        rc = vv_error_set(err, VV_EINVAL, 0, "no output store given (-o STORE)");
    else if (asprintf(&partial, "%s.partial", d->out) < 0 ||
             (rank > 0 ? asprintf(&mine, "%s/shard-%d", partial, rank) < 0
                       : (mine = strdup(partial)) == NULL))
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    else if ((have_partial = stat(partial, &st) == 0, d->resume && !have_partial &&
                                                          stat(d->out, &st) == 0))
        rep->already_complete = 1; /* nothing was interrupted */
    else if (!d->force && stat(d->out, &st) == 0)
        rc = vv_error_set(err, VV_EEXIST, 0, "%s already exists (use --force to replace it)",
                          d->out);
    else if (have_partial && vv_store_busy(partial))
        rc = vv_error_set(err, VV_EEXIST, 0,
                          "%s.partial is being written by another ingest now (wait for it to end)",
                          d->out);
    else if (have_partial && !d->resume && !d->force)
        rc = vv_error_set(err, VV_EEXIST, 0,
                          "%s.partial holds an interrupted ingest: add --resume to finish it, "
                          "or --force to start over",
                          d->out);
    if (grp) {
        /* Every rank has looked before any changes anything. */
        int bad = grp->agree(grp->ctx, rc);
        if (bad >= 0 && rc == VV_OK)
            rc = vv_error_set(err, VV_EIO, 0, "stopped: rank %d of the ingest failed", bad);
        rep->failed_rank = bad;
    }
    ingest *g = rc == VV_OK && !rep->already_complete ? calloc(1, sizeof *g) : NULL;
    if (g == NULL) {
        free(partial);
        free(mine);
        return rc != VV_OK || rep->already_complete
                   ? rc
                   : vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    g->d = d;
    g->rank = rank;
    g->ranks = grp ? grp->size : 1;
    g->failed_rank = -1;
    g->B = d->brick ? d->brick : 32;
    g->A = d->apron_set ? d->apron : 1;
    if (g->B < 4 || g->B > 256 || g->A > 4 || g->A * 2 > g->B) {
        free(g);
        free(partial);
        return vv_error_set(err, VV_EINVAL, 0, "--brick must be 4..256 and --apron 0..4");
    }
    uint64_t S = g->B + 2 * g->A;
    g->brick_voxels = (size_t)(S * S * S);
    g->threads = d->threads > 0 ? d->threads : vv_cpu_count();
    pthread_mutex_init(&g->err_mu, NULL);
    pthread_mutex_init(&g->open_mu, NULL);
    pthread_cond_init(&g->open_cv, NULL);
    g->resumed = d->resume && have_partial;
    if (rank == 0 && have_partial && !g->resumed)
        remove_tree(partial); /* --force: start over */
    int started = 0;
    /* Rank 0 makes the store's partial folder, then the others their shards inside it. */
    if (rank == 0)
        rc = setup(g, partial, err);
    if (rc == VV_OK && g->deferred) {
        g->opener_started = pthread_create(&g->opener, NULL, opener_main, g) == 0;
        if (!g->opener_started)
            opener_main(g);
    }
    rc = group_agree(g, rc, err);
    if (rank > 0 && rc == VV_OK) {
        g->resumed = d->resume && stat(mine, &st) == 0;
        rc = setup(g, mine, err);
    }
    rc = group_agree(g, rc, err);
    vv_progress prog;
    if (rc == VV_OK) {
        const vv_volume_info *in = g->src[0].info;
        uint64_t one = 0;
        for (int i = 0; i < g->nsrc; i++)
            one += in->dims[0] * in->dims[1] * in->dims[2] * vv_type_size(g->src[i].info->type);
        int passes_extra = (g->src[0].map == MAP_LINEAR && !d->have_window) + d->gradients;
        uint64_t copies = 0;
        for (int i = 0; i < g->nsrc && g->tile_l; i++)
            if (!seekable(g->src[i].r))
                copies += in->dims[0] * in->dims[1] * in->dims[2] *
                          vv_type_size(g->src[i].info->type);
        rep->input_bytes = one;
        rep->memory_need = g->need;
        /* A parallel ingest's rank shows its part: its columns' share of the grid. */
        double part = 1.0;
        if (parallel(g)) {
            uint64_t own = 0;
            for (uint32_t t = 0; t < g->ntiles[0] * g->ntiles[1]; t++)
                if (owns_column(g, t)) {
                    uint64_t x0 = (uint64_t)(t % g->ntiles[0]) * g->span[0] * g->B;
                    uint64_t y0 = (uint64_t)(t / g->ntiles[0]) * g->span[1] * g->B;
                    uint64_t x1 = x0 + (uint64_t)g->span[0] * g->B, y1 = y0 + (uint64_t)g->span[1] * g->B;
                    own += ((x1 < in->dims[0] ? x1 : in->dims[0]) - x0) *
                           ((y1 < in->dims[1] ? y1 : in->dims[1]) - y0);
                }
            part = (double)own / (double)(in->dims[0] * in->dims[1]);
        }
        vv_progress_begin(&prog, "ingest",
                          (uint64_t)(part * (double)(one + copies +
                                                     (uint64_t)passes_extra * in->dims[0] *
                                                         in->dims[1] * in->dims[2] *
                                                         vv_type_size(in->type))));
        size_t qcap = queue_cap(d, g->src[0].info);
        g->hist = calloc((size_t)g->threads, sizeof *g->hist);
        g->ids = malloc((size_t)g->threads * sizeof *g->ids);
        for (int w = 0; g->ids && w < g->threads; w++)
            for (int c = 0; c < VV_CH_COUNT; c++) {
                g->ids[w][c][0] = UINT32_MAX;
                g->ids[w][c][1] = 0;
            }
        g->workers = calloc((size_t)g->threads, sizeof *g->workers);
        worker_arg *wa = calloc((size_t)g->threads, sizeof *wa);
        g->voxel_bytes = 1;
        for (int c = 0; c < VV_CH_COUNT; c++)
            if (g->meta.ch[c].present && vv_type_size(g->meta.ch[c].type) > g->voxel_bytes)
                g->voxel_bytes = vv_type_size(g->meta.ch[c].type);
        size_t brick_bytes = g->brick_voxels * g->voxel_bytes;
        if (!g->hist || !g->ids || !g->workers || !wa || queue_init(&g->work, qcap) ||
            pool_init(&g->bricks, brick_bytes, 2 * qcap + 8) ||
            pool_init(&g->records, vv_brick_encode_bound(brick_bytes),
                      (2 + (size_t)g->nw) * qcap + 8))
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        for (int k = 0; k < g->nw && rc == VV_OK; k++)
            if (queue_init(&g->wr[k].done, qcap))
                rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        if ((rc = group_agree(g, rc, err)) == VV_OK) {
            started = 1;
            for (int k = 0; k < g->nw; k++) {
                pthread_create(&g->wr[k].thread, NULL, writer_main, &g->wr[k]);
                pthread_create(&g->wr[k].trickler, NULL, trickle_main, &g->wr[k]);
            }
            for (int i = 0; i < g->threads; i++) {
                wa[i] = (worker_arg){g, i};
                pthread_create(&g->workers[i], NULL, worker_main, &wa[i]);
            }
            rc = run_passes(g, mine, &prog, err);
            drop_spills(g);
            queue_close(&g->work);
            for (int i = 0; i < g->threads; i++)
                pthread_join(g->workers[i], NULL);
            for (int k = 0; k < g->nw; k++)
                queue_close(&g->wr[k].done);
            rep->wait_bricker = g->work.wait_push;
            rep->wait_workers = g->work.wait_pop;
            for (int k = 0; k < g->nw; k++) {
                writer *w = &g->wr[k];
                pthread_join(w->thread, NULL);
                __atomic_store_n(&w->stop_trickle, 1, __ATOMIC_RELEASE);
                pthread_join(w->trickler, NULL);
                /* Over the writers: the workers' waits added, the writers' the longest. */
                rep->wait_workers_writer += w->done.wait_push;
                rep->writer_idle = w->done.wait_pop > rep->writer_idle ? w->done.wait_pop
                                                                       : rep->writer_idle;
                rep->seconds_put = w->t_put > rep->seconds_put ? w->t_put : rep->seconds_put;
                rep->seconds_commit += w->t_commit;
            }
        }
        free(wa);
        if (!d->quiet)
            vv_progress_end(&prog);
        if (g->failed) {
            vv_error_clear(err);
            *err = g->err;
            rc = err->code ? err->code : VV_EIO;
            vv_error_prefix(err, "%s", d->out);
        }
        /* A parallel ingest's counts, to rank 0; every rank's bricks are in. */
        if (started && (rc = group_agree(g, rc, err)) == VV_OK && parallel(g))
            rc = gather_results(g, err);
        if (rc == VV_OK && (rc = finish_meta(g, err)) != VV_OK)
            g->wr[0].store_fault = 1;
        /* Pages still in the cache go to disk now, so that a full disk shows here and not
         * as a silently short file. */
        for (int k = 0; k < g->nw && rc == VV_OK; k++)
            if ((rc = vv_store_flush(g->wr[k].store, err)) != VV_OK)
                g->wr[k].store_fault = 1;
        if (started)
            rc = group_agree(g, rc, err);
    }
    rep->levels = g->meta.levels;
    for (int a = 0; a < 2 && g->tile_l; a++) {
        uint32_t grid = g->meta.ch[VV_CH_SCALAR].level[0].grid[a];
        rep->tile[a] = g->span[a] < grid ? g->span[a] : grid;
    }
    rep->spilled_bytes = g->spilled;
    if (g->opener_started)
        pthread_join(g->opener, NULL);
    int store_made = g->wr[0].store != NULL;
    int full = err->sys == ENOSPC || err->sys == EFBIG;
    uint64_t written = 0, skipped = 0, bytes = 0;
    /* The writers' stores close side by side (each a final checkpoint: its last pages
     * written and synced): the shards' on threads of their own, started first, the first
     * store (and any whose thread did not start) on this one. */
    char *paths[MAX_WRITERS] = {0};
    pthread_t closer[MAX_WRITERS];
    int closing[MAX_WRITERS] = {0};
    for (int k = 0; k < g->nw; k++) {
        writer *w = &g->wr[k];
        full |= w->store_fault;
        written += w->written;
        skipped += w->skipped;
        paths[k] = w->store ? strdup(vv_store_path(w->store)) : NULL;
        if (k > 0 && w->store)
            closing[k] = pthread_create(&closer[k], NULL, close_main, w->store) == 0;
    }
    for (int k = 0; k < g->nw; k++)
        if (!closing[k])
            vv_store_close(g->wr[k].store);
    for (int k = 0; k < g->nw; k++) {
        writer *w = &g->wr[k];
        if (closing[k])
            pthread_join(closer[k], NULL);
        if (paths[k] && rc == VV_OK)
            bytes += dir_bytes(paths[k], "bricks.db") + dir_bytes(paths[k], "meta.db");
        free(paths[k]);
        w->store = NULL;
    }
    /* A store that ran out of space, or one being resumed, is kept for --resume; any other
     * failure leaves nothing behind. In a parallel ingest, so is every shard when any
     * rank's is. */
    uint64_t sums[5] = {(uint64_t)full, (uint64_t)g->resumed, bytes, written, skipped};
    if (parallel(g)) {
        vv_error e = {0};
        if (group_reduce(g, sums, 5, VV_GROUP_SUM_U64, 0, &e) != VV_OK && rc == VV_OK)
            rc = vv_error_set(err, e.code, 0, "%s", e.msg);
        full = sums[0] > 0;
        g->resumed = sums[1] > 0;
    }
    if (rc == VV_OK) {
        rep->store_bytes = sums[2];
        if (rank == 0)
            rc = place_store(partial, d->out, d->force, err);
        rc = group_agree(g, rc, err);
    }
    rep->shards = g->ranks;
    if (rc != VV_OK && store_made && (full || (g->resumed && err->code != VV_EMISMATCH))) {
        char tail[200];
        snprintf(tail, sizeof tail, "; %s.partial is kept: %srun the same command with --resume",
                 d->out, full ? "make space (a full disk or a file size limit?) and " : "");
        size_t n = strlen(err->msg);
        snprintf(err->msg + n, sizeof err->msg - n, "%s", tail);
    } else if (rc != VV_OK && !(g->resumed && err->code == VV_EMISMATCH) && rank == 0 &&
               !(parallel(g) && g->resumed) && err->code != VV_EEXIST) {
        /* (VV_EEXIST: another ingest has the partial store; it is that one's.) */
        remove_tree(partial);
    }
    rep->failed_rank = g->failed_rank;
    rep->seconds_waiting = g->t_wait;
    rep->bytes_exchanged = g->exchanged;
    rep->bricks_written = sums[3];
    rep->resumed = g->resumed;
    rep->bricks_skipped = sums[4];
    rep->writers = g->nw;
    for (int i = 0; i < g->nsrc; i++) {
        vv_reader_close(g->src[i].r);
        if (g->src[i].conv != g->src[i].native)
            free(g->src[i].conv);
        free(g->src[i].native_buf);
        free(g->src[i].rowbuf);
        free(g->src[i].coarse);
        vv__lstream_destroy(g->src[i].ls);
    }
    vv__grad_destroy(g->grad);
    vv__lstream_destroy(g->grad_ls);
    free(g->grad_slice);
    if (started)
        queue_free(&g->work);
    for (int k = 0; k < g->nw; k++)
        if (g->wr[k].done.items)
            queue_free(&g->wr[k].done);
    pool_free(&g->bricks);
    pool_free(&g->records);
    free(g->hist);
    free(g->ids);
    free(g->workers);
    for (int c = 0; c < VV_CH_COUNT; c++)
        for (int l = 0; l < VV_MAX_LEVELS; l++) {
            free(g->nodes[c][l]);
            for (int k = 0; k < MAX_WRITERS; k++) {
                free(g->wr[k].slab_count[c][l]);
                free(g->wr[k].unit_need[c][l]);
            }
        }
    json_decref(g->identity);
    vv_store_meta_free(&g->meta);
    vv_store_meta_free(&g->open_meta);
    pthread_mutex_destroy(&g->err_mu);
    pthread_mutex_destroy(&g->open_mu);
    pthread_cond_destroy(&g->open_cv);
    free(g->owner);
    free(partial);
    free(mine);
    free(g);
    rep->seconds = vv_now() - t0;
    rep->peak_rss = vv_peak_rss_bytes();
    return rc;
}
