/* Per-label statistics, segmentation agreement and label histograms over level 0, streamed
 * brick by brick in key (Z-) order by a pool of threads with private accumulators. The node
 * index says which bricks exist and which are uniform, so that absent bricks are never read
 * and uniform ones are used from their value alone. */
#include "vv_analysis.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct acc {
    uint64_t count;
    uint64_t sum;   /* stored scalar values */
    double sumsq;
    uint32_t vmin, vmax;
    uint32_t lo[3], hi[3];
    double c[3];    /* sums of voxel indices */
} acc;

/* One brick to visit: its Z-order code and coordinates. */
typedef struct item {
    uint64_t morton;
    uint32_t x, y, z;
    uint32_t index; /* in the level's grid, x fastest */
} item;

typedef struct job job;

typedef struct worker {
    job *j;
    pthread_t thread;
    acc *a;          /* per id of the measured channel */
    uint64_t *cnt_b; /* per id of the comparison channel */
    uint64_t *both;
    uint64_t *hist;
    uint32_t *la, *lb; /* decoded label bricks, widened to 32 bits */
    uint16_t *sv;      /* the scalar brick, widened to 16 bits */
    void *raw;
    uint64_t uniform, decoded;
    /* Sparse ids (a channel of 32-bit ids): the accumulators are slots, found by id in an
     * open-addressed table (key id + 1, 0 empty); slot_id names each slot's id. */
    uint64_t *keys;
    uint32_t *vals, *slot_id;
    size_t table_cap, nslots, slot_cap;
    int oom; /* a slot could not be made */
} worker;

struct job {
    vv_store *s;
    const vv_store_meta *m;
    const vv_stats_desc *d;
    int scalar;  /* the scalar channel is read */
    int sparse;  /* ids are slots found in a table (else an id is its own slot) */
    uint32_t ids; /* dense: accumulator entries per channel */
    const vv_node_info *na, *nb, *ns;
    const item *items;
    size_t nitems;
    atomic_size_t next, done;
    atomic_int stop;
    pthread_mutex_t mu;
    vv_error err;
};

static int item_cmp(const void *pa, const void *pb)
{
    const item *a = pa, *b = pb;
    return a->morton < b->morton ? -1 : a->morton > b->morton;
}

static void fail(job *j, const vv_error *e)
{
    pthread_mutex_lock(&j->mu);
    if (j->err.code == VV_OK)
        j->err = *e;
    pthread_mutex_unlock(&j->mu);
    atomic_store(&j->stop, 1);
}

/* Fills out (S^3 voxels, out_bytes each: 2 or 4) with one brick of a channel: a uniform or
 * absent brick from its node entry, a stored one decoded from rec (the cursor's) or else read
 * by key. A brick the node index calls stored but the database lacks is an error, not
 * background. */
static int fetch(worker *w, int channel, const vv_node_info *ni, const item *it,
                 const uint8_t *rec, size_t len, void *out, size_t out_bytes, vv_error *err)
{
    job *j = w->j;
    size_t n = vv_store_brick_voxels(j->s);
    if (ni->state != VV_BRICK_STORED) {
        uint32_t v = ni->state == VV_BRICK_UNIFORM ? ni->vmin : 0;
        for (size_t i = 0; i < n; i++)
            if (out_bytes == 4)
                ((uint32_t *)out)[i] = v;
            else
                ((uint16_t *)out)[i] = (uint16_t)v;
        return VV_OK;
    }
    vv_brick_key k = {(uint32_t)channel, 0, it->x, it->y, it->z};
    size_t es = vv_type_size(j->m->ch[channel].type);
    void *dst = es == out_bytes ? out : w->raw;
    vv_brick_header h;
    int rc = rec ? vv_brick_decode(rec, len, dst, n * es, &h, err)
                 : vv_store_brick_get(j->s, &k, dst, n * es, &h, err);
    if (rc == VV_OK && !rec && h.state == VV_BRICK_ABSENT)
        rc = vv_error_set(err, VV_ECORRUPT, 0, "the node index has it stored, the database "
                          "has no record");
    if (rc != VV_OK) {
        if (rec || err->code == VV_ECORRUPT)
            vv_error_prefix(err, "%s: %s level 0 brick (%u,%u,%u)", vv_store_path(j->s),
                            vv_channel_name(channel), it->x, it->y, it->z);
        return rc;
    }
    w->decoded++;
    if (dst == out)
        return VV_OK;
    for (size_t i = 0; i < n; i++) {
        uint32_t v = es == 1   ? ((const uint8_t *)w->raw)[i]
                     : es == 2 ? ((const uint16_t *)w->raw)[i]
                               : ((const uint32_t *)w->raw)[i];
        if (out_bytes == 4)
            ((uint32_t *)out)[i] = v;
        else
            ((uint16_t *)out)[i] = (uint16_t)v;
    }
    return VV_OK;
}

static void acc_clear(acc *e)
{
    memset(e, 0, sizeof *e);
    e->vmin = UINT32_MAX;
    e->lo[0] = e->lo[1] = e->lo[2] = UINT32_MAX;
}

static uint32_t slot_make(worker *w, uint32_t id);

/* *p to n elements of size bytes; non-zero (and *p kept) when out of memory. */
static int grow(void **p, size_t n, size_t size)
{
    void *q = realloc(*p, n * size);
    if (q == NULL)
        return -1;
    *p = q;
    return 0;
}

/* The accumulator slot of an id (made when new); UINT32_MAX, and oom set, when out of
 * memory. */
static uint32_t slot_of(worker *w, uint32_t id)
{
    if (!w->j->sparse)
        return id;
    uint32_t sl = slot_make(w, id);
    w->oom |= sl == UINT32_MAX;
    return sl;
}

static uint32_t slot_make(worker *w, uint32_t id)
{
    if (2 * (w->nslots + 1) > w->table_cap) {
        size_t cap = w->table_cap ? 2 * w->table_cap : 1024;
        uint64_t *k = calloc(cap, sizeof *k);
        uint32_t *v = malloc(cap * sizeof *v);
        if (k == NULL || v == NULL) {
            free(k);
            free(v);
            return UINT32_MAX;
        }
        for (size_t i = 0; i < w->table_cap; i++)
            if (w->keys[i]) {
                size_t h = vv_hash32((uint32_t)(w->keys[i] - 1)) & (cap - 1);
                while (k[h])
                    h = (h + 1) & (cap - 1);
                k[h] = w->keys[i];
                v[h] = w->vals[i];
            }
        free(w->keys);
        free(w->vals);
        w->keys = k;
        w->vals = v;
        w->table_cap = cap;
    }
    size_t h = vv_hash32(id) & (w->table_cap - 1);
    while (w->keys[h]) {
        if (w->keys[h] == (uint64_t)id + 1)
            return w->vals[h];
        h = (h + 1) & (w->table_cap - 1);
    }
    if (w->nslots == w->slot_cap) {
        size_t cap = w->slot_cap ? 2 * w->slot_cap : 256;
        int cmp = w->j->d->compare >= 0;
        if (grow((void **)&w->a, cap, sizeof *w->a) ||
            grow((void **)&w->slot_id, cap, sizeof *w->slot_id) ||
            (cmp && grow((void **)&w->cnt_b, cap, sizeof *w->cnt_b)) ||
            (cmp && grow((void **)&w->both, cap, sizeof *w->both)))
            return UINT32_MAX;
        w->slot_cap = cap;
    }
    uint32_t sl = (uint32_t)w->nslots++;
    acc_clear(&w->a[sl]);
    if (w->cnt_b) {
        w->cnt_b[sl] = 0;
        w->both[sl] = 0;
    }
    w->slot_id[sl] = id;
    w->keys[h] = (uint64_t)id + 1;
    w->vals[h] = sl;
    return sl;
}

static void acc_box(acc *e, const uint32_t lo[3], const uint32_t hi[3])
{
    for (int k = 0; k < 3; k++) {
        if (lo[k] < e->lo[k])
            e->lo[k] = lo[k];
        if (hi[k] > e->hi[k])
            e->hi[k] = hi[k];
    }
}

/* A brick whose label (and comparison label and scalar) is one value throughout: closed
 * forms over its payload box [x0, x1). */
static void visit_uniform(worker *w, const uint32_t x0[3], const uint32_t x1[3], uint32_t la,
                          uint32_t lb, uint32_t sv)
{
    job *j = w->j;
    uint64_t n[3], cnt = 1;
    for (int k = 0; k < 3; k++) {
        n[k] = x1[k] - x0[k];
        cnt *= n[k];
    }
    uint32_t sa = la != 0 ? slot_of(w, la) : 0;
    if (la != 0 && sa != UINT32_MAX) {
        acc *e = &w->a[sa];
        e->count += cnt;
        e->sum += cnt * sv;
        e->sumsq += (double)cnt * sv * sv;
        e->vmin = sv < e->vmin ? sv : e->vmin;
        e->vmax = sv > e->vmax ? sv : e->vmax;
        uint32_t hi[3] = {x1[0] - 1, x1[1] - 1, x1[2] - 1};
        acc_box(e, x0, hi);
        for (int k = 0; k < 3; k++)
            e->c[k] += (double)cnt * (x0[k] + hi[k]) * 0.5;
    }
    if (j->d->compare >= 0) {
        uint32_t sb = slot_of(w, lb), s0 = slot_of(w, la);
        if (sb != UINT32_MAX && s0 != UINT32_MAX) {
            w->cnt_b[sb] += cnt;
            if (la == lb)
                w->both[s0] += cnt;
        }
    }
    if (w->hist && la == (uint32_t)j->d->hist_label)
        w->hist[sv] += cnt;
}

static void visit_voxels(worker *w, const uint32_t x0[3], const uint32_t x1[3])
{
    job *j = w->j;
    const size_t S = j->m->brick + 2 * j->m->apron, A = j->m->apron;
    const int cmp = j->d->compare >= 0, scal = j->scalar;
    const uint32_t hl = j->d->hist_label >= 0 ? (uint32_t)j->d->hist_label : UINT32_MAX;
    const uint32_t nx = x1[0] - x0[0];
    for (uint32_t z = x0[2]; z < x1[2]; z++)
        for (uint32_t y = x0[1]; y < x1[1]; y++) {
            size_t row = ((size_t)(z - x0[2] + A) * S + (y - x0[1] + A)) * S + A;
            const uint32_t *la = w->la + row;
            const uint16_t *sv = scal ? w->sv + row : NULL;
            if (cmp) {
                const uint32_t *lb = w->lb + row;
                for (uint32_t x = 0; x < nx; x++) {
                    uint32_t sb = slot_of(w, lb[x]), s0 = slot_of(w, la[x]);
                    if (sb == UINT32_MAX || s0 == UINT32_MAX)
                        return;
                    w->cnt_b[sb]++;
                    w->both[s0] += la[x] == lb[x];
                }
            }
            /* Runs of one label along the row. */
            for (uint32_t x = 0; x < nx;) {
                uint32_t l = la[x], e = x + 1;
                while (e < nx && la[e] == l)
                    e++;
                uint32_t sl = l != 0 ? slot_of(w, l) : 0;
                if (sl == UINT32_MAX)
                    return;
                if (l != 0) {
                    acc *q = &w->a[sl];
                    uint64_t run = e - x;
                    q->count += run;
                    if (sv) {
                        uint64_t s1 = 0, s2 = 0;
                        uint32_t mn = q->vmin, mx = q->vmax;
                        for (uint32_t i = x; i < e; i++) {
                            uint32_t v = sv[i];
                            s1 += v;
                            s2 += (uint64_t)v * v;
                            mn = v < mn ? v : mn;
                            mx = v > mx ? v : mx;
                        }
                        q->sum += s1;
                        q->sumsq += (double)s2;
                        q->vmin = mn;
                        q->vmax = mx;
                        if (w->hist && l == hl)
                            for (uint32_t i = x; i < e; i++)
                                w->hist[sv[i]]++;
                    }
                    uint32_t lo[3] = {x0[0] + x, y, z}, hi[3] = {x0[0] + e - 1, y, z};
                    acc_box(q, lo, hi);
                    q->c[0] += (double)run * (lo[0] + hi[0]) * 0.5;
                    q->c[1] += (double)run * y;
                    q->c[2] += (double)run * z;
                }
                x = e;
            }
        }
}

/* One brick: label from its record (borrowed from the cursor; NULL when absent), the other
 * channels by key. */
static int visit_item(worker *w, const item *it, const uint8_t *rec, size_t len, vv_error *err)
{
    job *j = w->j;
    const vv_store_meta *m = j->m;
    const vv_node_info *na = &j->na[it->index];
    const vv_node_info *nb = j->nb ? &j->nb[it->index] : NULL;
    const vv_node_info *ns = j->scalar ? &j->ns[it->index] : NULL;
    uint32_t x0[3], x1[3], c[3] = {it->x, it->y, it->z};
    for (int k = 0; k < 3; k++) {
        x0[k] = c[k] * m->brick;
        uint64_t e = (uint64_t)x0[k] + m->brick;
        x1[k] = (uint32_t)(e < m->dims[k] ? e : m->dims[k]);
    }
    int ua = na->state != VV_BRICK_STORED;
    int ub = nb == NULL || nb->state != VV_BRICK_STORED;
    int us = ns == NULL || ns->state != VV_BRICK_STORED;
    w->uniform += na->state == VV_BRICK_UNIFORM;
    if (ua && ub && us) {
        uint32_t la = na->state == VV_BRICK_UNIFORM ? na->vmin : 0;
        uint32_t lb = nb && nb->state == VV_BRICK_UNIFORM ? nb->vmin : 0;
        uint32_t sv = ns && ns->state == VV_BRICK_UNIFORM ? ns->vmin : 0;
        visit_uniform(w, x0, x1, la, lb, sv);
        return w->oom ? vv_error_set(err, VV_ENOMEM, 0, "out of memory for the label table")
                      : VV_OK;
    }
    int rc = fetch(w, j->d->channel, na, it, rec, len, w->la, 4, err);
    if (rc == VV_OK && nb)
        rc = fetch(w, j->d->compare, nb, it, NULL, 0, w->lb, 4, err);
    if (rc == VV_OK && ns)
        rc = fetch(w, VV_CH_SCALAR, ns, it, NULL, 0, w->sv, 2, err);
    if (rc != VV_OK)
        return rc;
    visit_voxels(w, x0, x1);
    return w->oom ? vv_error_set(err, VV_ENOMEM, 0, "out of memory for the label table")
                  : VV_OK;
}

/* A chunk of the brick list, walked with its own cursor over the label records. */
typedef struct walk {
    worker *w;
    size_t pos, end;
    vv_error err;
} walk;

static int walk_record(void *ctx, const vv_brick_key *key, const uint8_t *rec, size_t len)
{
    walk *k = ctx;
    job *j = k->w->j;
    uint64_t mc = vv_morton3(key->x, key->y, key->z);
    if (atomic_load(&j->stop))
        return VV_EINVAL;
    /* Bricks before this record have no label record: background in the measured channel. */
    while (k->pos < k->end && j->items[k->pos].morton <= mc) {
        const item *it = &j->items[k->pos++];
        int rc = visit_item(k->w, it, it->morton == mc ? rec : NULL, len, &k->err);
        if (rc != VV_OK)
            return rc;
        atomic_fetch_add(&j->done, 1);
    }
    return VV_OK;
}

#define CHUNK_ITEMS 64

static void *work(void *arg)
{
    worker *w = arg;
    job *j = w->j;
    for (;;) {
        size_t c = atomic_fetch_add(&j->next, 1);
        size_t lo = c * CHUNK_ITEMS;
        if (lo >= j->nitems || atomic_load(&j->stop))
            break;
        walk k = {.w = w, .pos = lo, .end = lo + CHUNK_ITEMS < j->nitems ? lo + CHUNK_ITEMS : j->nitems};
        int rc = vv_store_range_iter(j->s, j->d->channel, 0, j->items[k.pos].morton,
                                     j->items[k.end - 1].morton, walk_record, &k, &k.err);
        while (rc == VV_OK && k.pos < k.end) {
            const item *it = &j->items[k.pos++];
            rc = visit_item(w, it, NULL, 0, &k.err);
            atomic_fetch_add(&j->done, 1);
        }
        if (rc != VV_OK) {
            if (k.err.code != VV_OK)
                fail(j, &k.err);
            atomic_store(&j->stop, 1);
            break;
        }
    }
    return NULL;
}

void vv_stats_desc_default(vv_stats_desc *d)
{
    memset(d, 0, sizeof *d);
    d->channel = VV_CH_LABEL;
    d->compare = -1;
    d->intensity = 1;
    d->hist_label = -1;
}

void vv_stats_result_free(vv_stats_result *r)
{
    if (r == NULL)
        return;
    free(r->labels);
    free(r->hist);
    memset(r, 0, sizeof *r);
}

static int load_nodes(vv_store *s, int channel, size_t n, vv_node_info **out, vv_error *err)
{
    *out = malloc(n * sizeof **out);
    if (*out == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = vv_store_nodes_get(s, channel, 0, *out, n, err);
    if (rc != VV_OK)
        vv_error_prefix(err, "%s: node index of channel %s", vv_store_path(s),
                        vv_channel_name(channel));
    return rc;
}

static void worker_free(worker *w)
{
    free(w->a);
    free(w->cnt_b);
    free(w->both);
    free(w->hist);
    free(w->la);
    free(w->lb);
    free(w->sv);
    free(w->raw);
    free(w->keys);
    free(w->vals);
    free(w->slot_id);
}

static int worker_init(worker *w, job *j)
{
    size_t n = vv_store_brick_voxels(j->s);
    w->j = j;
    w->la = malloc(n * 4);
    w->raw = malloc(n * 4);
    int ok = w->la && w->raw;
    if (!j->sparse) {
        w->a = malloc(j->ids * sizeof *w->a);
        ok = ok && w->a;
    }
    if (j->d->compare >= 0) {
        if (!j->sparse) {
            w->cnt_b = calloc(j->ids, sizeof *w->cnt_b);
            w->both = calloc(j->ids, sizeof *w->both);
            ok = ok && w->cnt_b && w->both;
        }
        w->lb = malloc(n * 4);
        ok = ok && w->lb;
    }
    if (j->scalar) {
        w->sv = malloc(n * 2);
        ok = ok && w->sv;
    }
    if (j->d->hist_label >= 0) {
        w->hist = calloc(65536, sizeof *w->hist);
        ok = ok && w->hist;
    }
    if (!ok)
        return 0;
    for (uint32_t i = 0; !j->sparse && i < j->ids; i++)
        acc_clear(&w->a[i]);
    return 1;
}

static void acc_merge(acc *x, const acc *y)
{
    if (y->count == 0)
        return;
    x->count += y->count;
    x->sum += y->sum;
    x->sumsq += y->sumsq;
    x->vmin = y->vmin < x->vmin ? y->vmin : x->vmin;
    x->vmax = y->vmax > x->vmax ? y->vmax : x->vmax;
    acc_box(x, y->lo, y->hi);
    for (int k = 0; k < 3; k++)
        x->c[k] += y->c[k];
}

/* Folds worker b's accumulators into a's (by id when sparse); 0 when out of memory. */
static int worker_merge(worker *a, const worker *b, const job *j)
{
    size_t n = j->sparse ? b->nslots : j->ids;
    for (size_t i = 0; i < n; i++) {
        uint32_t sa = j->sparse ? slot_of(a, b->slot_id[i]) : (uint32_t)i;
        if (sa == UINT32_MAX)
            return 0;
        acc_merge(&a->a[sa], &b->a[i]);
        if (a->cnt_b) {
            a->cnt_b[sa] += b->cnt_b[i];
            a->both[sa] += b->both[i];
        }
    }
    if (a->hist)
        for (size_t i = 0; i < 65536; i++)
            a->hist[i] += b->hist[i];
    a->uniform += b->uniform;
    a->decoded += b->decoded;
    return 1;
}

static double ratio(double num, double den)
{
    return den > 0 ? num / den : 0.0;
}

static int cmp_u64(const void *a, const void *b)
{
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return x < y ? -1 : x > y;
}

static int collect(const job *j, const worker *w, vv_stats_result *out, vv_error *err)
{
    const vv_store_meta *m = j->m;
    const vv_channel_info *sc = &m->ch[VV_CH_SCALAR];
    const double *t = m->world.m;
    double voxel = fabs(t[0] * (t[5] * t[10] - t[6] * t[9]) - t[1] * (t[4] * t[10] - t[6] * t[8]) +
                        t[2] * (t[4] * t[9] - t[5] * t[8]));
    /* The slots in id order (dense: the ids themselves). */
    size_t ns = j->sparse ? w->nslots : j->ids, n = 0;
    uint64_t *order = malloc((ns ? ns : 1) * sizeof *order);
    if (order == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (size_t q = 0; q < ns; q++)
        order[q] = j->sparse ? (uint64_t)w->slot_id[q] << 32 | q : q;
    if (j->sparse)
        qsort(order, ns, sizeof *order, cmp_u64);
    for (size_t q = 0; q < ns; q++) {
        uint32_t i = (uint32_t)(j->sparse ? order[q] & 0xffffffffu : order[q]);
        n += w->a[i].count > 0 || (w->cnt_b && w->cnt_b[i] > 0);
    }
    out->labels = calloc(n ? n : 1, sizeof *out->labels);
    if (out->labels == NULL) {
        free(order);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    for (size_t q = 0; q < ns; q++) {
        uint32_t i = (uint32_t)(j->sparse ? order[q] & 0xffffffffu : order[q]);
        uint32_t id = j->sparse ? w->slot_id[i] : i;
        const acc *e = &w->a[i];
        uint64_t nb = w->cnt_b ? w->cnt_b[i] : 0;
        if (id == 0 || (e->count == 0 && nb == 0))
            continue;
        vv_label_stats *l = &out->labels[out->count++];
        l->id = id;
        l->count = e->count;
        l->volume = (double)e->count * voxel;
        if (e->count > 0) {
            double cn = (double)e->count;
            for (int k = 0; k < 3; k++) {
                l->bbox_lo[k] = e->lo[k];
                l->bbox_hi[k] = e->hi[k];
                l->centroid_voxel[k] = e->c[k] / cn;
            }
            vv_transform_apply(&m->world, l->centroid_voxel, l->centroid);
            for (int c = 0; c < 8; c++) {
                double p[3];
                for (int k = 0; k < 3; k++)
                    p[k] = (c >> k & 1) ? e->hi[k] + 0.5 : e->lo[k] - 0.5;
                vv_transform_apply(&m->world, p, p);
                for (int k = 0; k < 3; k++) {
                    l->world_lo[k] = c == 0 ? p[k] : fmin(l->world_lo[k], p[k]);
                    l->world_hi[k] = c == 0 ? p[k] : fmax(l->world_hi[k], p[k]);
                }
            }
            if (j->scalar) {
                double mean = (double)e->sum / cn;
                double var = e->sumsq / cn - mean * mean;
                double lo = e->vmin * sc->scale + sc->offset, hi = e->vmax * sc->scale + sc->offset;
                l->mean = mean * sc->scale + sc->offset;
                l->std = sqrt(var > 0 ? var : 0) * fabs(sc->scale);
                l->min = lo < hi ? lo : hi;
                l->max = lo < hi ? hi : lo;
            }
        }
        out->total_a += e->count;
        if (w->cnt_b) {
            l->count_b = nb;
            l->both = w->both[i];
            l->dice = ratio(2.0 * (double)l->both, (double)(l->count + nb));
            l->jaccard = ratio((double)l->both, (double)(l->count + nb - l->both));
            out->total_b += nb;
            out->agree += l->both;
        }
    }
    if (w->cnt_b) {
        out->compared = 1;
        out->dice = ratio(2.0 * (double)out->agree, (double)(out->total_a + out->total_b));
        out->jaccard =
            ratio((double)out->agree, (double)(out->total_a + out->total_b - out->agree));
    }
    out->intensity = j->scalar;
    free(order);
    return VV_OK;
}

int vv_stats_compute(vv_store *s, const vv_stats_desc *d, vv_stats_result *out, vv_error *err)
{
    memset(out, 0, sizeof *out);
    double t_start = vv_now();
    const vv_store_meta *m = vv_store_meta_get(s);
    const char *path = vv_store_path(s);
    if (!m->complete)
        return vv_error_set(err, VV_EINCOMPLETE, 0,
                            "%s: incomplete ingest of %s; run `volvault ingest --resume`", path,
                            m->ch[VV_CH_SCALAR].source);
    int chans[2] = {d->channel, d->compare};
    for (int k = 0; k < 2; k++) {
        int c = chans[k];
        if (k == 1 && c < 0)
            continue;
        if (c != VV_CH_LABEL && c != VV_CH_LABEL2)
            return vv_error_set(err, VV_EINVAL, 0, "%s: channel %s is not a label channel",
                                path, vv_channel_name(c));
        if (!m->ch[c].present)
            return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no %s channel", path,
                                vv_channel_name(c));
    }
    if (d->compare == d->channel)
        return vv_error_set(err, VV_EINVAL, 0, "%s: a channel compared with itself", path);
    int want_scalar = d->intensity || d->hist_label >= 0;
    if (want_scalar && !m->ch[VV_CH_SCALAR].present)
        return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no scalar channel", path);
    if (d->hist_label > (int64_t)UINT32_MAX)
        return vv_error_set(err, VV_ERANGE, 0, "%s: label id %lld is beyond the 32-bit range",
                            path, (long long)d->hist_label);
    if (d->hist_label == 0)
        return vv_error_set(err, VV_EINVAL, 0,
                            "%s: label 0 is the background, whose bricks are not walked; the "
                            "whole scan's histogram is the one without --label",
                            path);

    job j = {.s = s, .m = m, .d = d, .scalar = want_scalar};
    uint32_t top = m->ch[d->channel].vmax;
    if (d->compare >= 0 && m->ch[d->compare].vmax > top)
        top = m->ch[d->compare].vmax;
    /* Dense accumulators up to 2^20 ids; past that, slots by id. */
    j.sparse = top >= (1u << 20);
    j.ids = j.sparse ? 0 : top + 1;
    const uint32_t *g = m->ch[d->channel].level[0].grid;
    size_t ng = (size_t)g[0] * g[1] * g[2];
    vv_node_info *na = NULL, *nb = NULL, *ns = NULL;
    item *items = NULL;
    worker *ws = NULL;
    int nthreads = d->threads > 0 ? d->threads : vv_cpu_count();
    int rc = load_nodes(s, d->channel, ng, &na, err);
    if (rc == VV_OK && d->compare >= 0)
        rc = load_nodes(s, d->compare, ng, &nb, err);
    if (rc == VV_OK && want_scalar)
        rc = load_nodes(s, VV_CH_SCALAR, ng, &ns, err);
    if (rc == VV_OK && !(items = malloc(ng * sizeof *items)))
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    if (rc != VV_OK)
        goto done;
    /* Bricks where either label channel holds anything but background, in key order. */
    size_t n = 0;
    for (uint32_t z = 0; z < g[2]; z++)
        for (uint32_t y = 0; y < g[1]; y++)
            for (uint32_t x = 0; x < g[0]; x++) {
                uint32_t i = (z * g[1] + y) * g[0] + x;
                int live = na[i].state == VV_BRICK_STORED ||
                           (na[i].state == VV_BRICK_UNIFORM && na[i].vmin != 0);
                if (nb)
                    live |= nb[i].state == VV_BRICK_STORED ||
                            (nb[i].state == VV_BRICK_UNIFORM && nb[i].vmin != 0);
                if (live)
                    items[n++] = (item){vv_morton3(x, y, z), x, y, z, i};
            }
    qsort(items, n, sizeof *items, item_cmp);
    j.na = na;
    j.nb = nb;
    j.ns = ns;
    j.items = items;
    j.nitems = n;
    atomic_init(&j.next, 0);
    atomic_init(&j.done, 0);
    atomic_init(&j.stop, 0);
    pthread_mutex_init(&j.mu, NULL);
    ws = calloc((size_t)nthreads, sizeof *ws);
    if (ws == NULL) {
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        goto destroy;
    }
    int started = 0;
    for (; started < nthreads; started++) {
        if (!worker_init(&ws[started], &j)) {
            worker_free(&ws[started]);
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory for the accumulators");
            break;
        }
        if (pthread_create(&ws[started].thread, NULL, work, &ws[started]) != 0) {
            worker_free(&ws[started]);
            rc = vv_error_set(err, VV_ENOMEM, 0, "cannot start a thread");
            break;
        }
    }
    if (rc != VV_OK)
        atomic_store(&j.stop, 1);
    vv_progress p;
    uint64_t brick_bytes = (uint64_t)m->brick * m->brick * m->brick * 2;
    if (d->progress)
        vv_progress_begin(&p, "stats", n * brick_bytes);
    while (d->progress && atomic_load(&j.done) < n && !atomic_load(&j.stop)) {
        struct timespec ts = {0, 100000000};
        nanosleep(&ts, NULL);
        vv_progress_update(&p, atomic_load(&j.done) * brick_bytes);
    }
    if (d->progress)
        vv_progress_end(&p);
    for (int i = 0; i < started; i++)
        pthread_join(ws[i].thread, NULL);
    if (rc == VV_OK && j.err.code != VV_OK) {
        *err = j.err;
        rc = j.err.code;
    }
    if (rc == VV_OK) {
        int merged = 1;
        for (int i = 1; i < started && merged; i++)
            merged = worker_merge(&ws[0], &ws[i], &j);
        rc = merged ? collect(&j, &ws[0], out, err)
                    : vv_error_set(err, VV_ENOMEM, 0, "out of memory for the label table");
        out->bricks = n;
        out->bricks_uniform = ws[0].uniform;
        out->bricks_decoded = ws[0].decoded;
        if (rc == VV_OK && ws[0].hist) {
            out->hist = ws[0].hist;
            out->hist_bins = m->ch[VV_CH_SCALAR].type == VV_TYPE_U8 ? 256 : 65536;
            ws[0].hist = NULL;
        }
    }
    for (int i = 0; i < started; i++)
        worker_free(&ws[i]);
    free(ws);
destroy:
    pthread_mutex_destroy(&j.mu);
done:
    free(na);
    free(nb);
    free(ns);
    free(items);
    if (rc != VV_OK)
        vv_stats_result_free(out);
    out->seconds = vv_now() - t_start;
    return rc;
}
