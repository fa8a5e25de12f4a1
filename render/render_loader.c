/* The asynchronous brick loader: pthread workers read requested bricks from the store,
 * verify and decode them (vv_store_brick_get checks the CRC) into an LRU CPU cache. Requests
 * are served coarsest first, then nearest. */
#define _GNU_SOURCE
#include "render_private.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct centry {
    uint32_t id;
    int pins;
    void *data;
    struct centry *prev, *next;
} centry;

struct vv__loader {
    vv_store *store;
    const vv__octree *o;
    size_t brick_bytes;  /* bytes of one cache entry: a vv__brick, then its voxels */
    size_t scalar_bytes; /* the scalar brick as u16, first after the header */
    size_t label_bytes;  /* then the label pairs (0 without labels) */
    int vsize;           /* bytes of a stored scalar */
    int S, E, A;         /* brick edge with apron, occupancy cell edge (0: none), apron */
    int labels;          /* ids handed over per voxel: 0, 1 (label) or 2 (label, label2) */
    int label2;          /* the store has label2 (else the second id is 0) */
    int id_bytes;        /* bytes of an id handed over: 2 or 4 */
    int gradients;       /* level-0 entries carry the gradient brick last */
    pthread_mutex_t mu;
    pthread_cond_t work_cv, done_cv;
    centry **map;    /* by brick id */
    centry lru;      /* sentinel: next is the most recently used */
    uint64_t bytes, budget;
    vv__want *req;
    int nreq, capreq, next;
    uint8_t *inflight, *failed, *ever;
    uint64_t loads;
    int busy;
    pthread_t *threads;
    int nthreads;
    int stop;
    /* Failures not yet taken by vv__loader_failures: the first VV__FAIL_QUEUE messages, then
     * a count of those that did not fit. */
    vv_error fails[VV__FAIL_QUEUE];
    int nfails, fails_dropped;
};

static void lru_unlink(centry *e)
{
    e->prev->next = e->next;
    e->next->prev = e->prev;
}

static void lru_front(vv__loader *l, centry *e)
{
    e->next = l->lru.next;
    e->prev = &l->lru;
    l->lru.next->prev = e;
    l->lru.next = e;
}

/* Makes room for one more brick; returns 0 when every cached brick is pinned. */
static int evict_for(vv__loader *l)
{
    while (l->bytes + l->brick_bytes > l->budget) {
        centry *e = l->lru.prev;
        while (e != &l->lru && e->pins > 0)
            e = e->prev;
        if (e == &l->lru)
            return 0;
        lru_unlink(e);
        l->map[e->id] = NULL;
        free(e->data);
        free(e);
        l->bytes -= l->brick_bytes;
    }
    return 1;
}

/* Called with the lock held: stores a loaded brick (or drops it when nothing can go). */
static void insert(vv__loader *l, uint32_t id, void *data)
{
    if (l->map[id] || !evict_for(l)) {
        free(data);
        return;
    }
    centry *e = calloc(1, sizeof *e);
    if (e == NULL) {
        free(data);
        return;
    }
    e->id = id;
    e->data = data;
    l->map[id] = e;
    lru_front(l, e);
    l->bytes += l->brick_bytes;
}

/* Value and id ranges of the brick's 4x4x4 occupancy cells, each with the one-voxel
 * neighbourhood trilinear sampling reads. */
static void cell_ranges(const vv__loader *l, vv__brick *b)
{
    const int S = l->S, E = l->E, A = l->A;
    for (int c = 0; c < 64; c++) {
        int cx = c & 3, cy = (c >> 2) & 3, cz = c >> 4;
        uint32_t lo = UINT32_MAX, hi = 0;
        uint32_t llo[2] = {UINT32_MAX, UINT32_MAX}, lhi[2] = {0, 0};
        for (int z = A + cz * E - 1; z <= A + (cz + 1) * E; z++)
            for (int y = A + cy * E - 1; y <= A + (cy + 1) * E; y++)
                for (int x = A + cx * E - 1; x <= A + (cx + 1) * E; x++) {
                    size_t i = ((size_t)z * S + y) * S + x;
                    uint32_t v = b->scalar[i];
                    lo = v < lo ? v : lo;
                    hi = v > hi ? v : hi;
                    for (int k = 0; k < b->nlabels; k++) {
                        uint32_t q = vv__brick_label(b, i, k);
                        llo[k] = q < llo[k] ? q : llo[k];
                        lhi[k] = q > lhi[k] ? q : lhi[k];
                    }
                }
        /* Scalars were widened by 257: the ranges are kept in stored units. */
        b->cell_lo[c] = l->vsize == 1 ? lo / 257u : lo;
        b->cell_hi[c] = l->vsize == 1 ? hi / 257u : hi;
        for (int k = 0; k < 2; k++) {
            b->label_lo[k][c] = k < b->nlabels ? llo[k] : 0;
            b->label_hi[k][c] = k < b->nlabels ? lhi[k] : 0;
        }
    }
    b->cells = 1;
}

static int load_brick(vv__loader *l, uint32_t id, void **out, vv_error *err)
{
    int level;
    uint32_t c[3];
    vv__brick_coords(l->o, id, &level, c);
    vv_brick_key k = {VV_CH_SCALAR, (uint32_t)level, c[0], c[1], c[2]};
    uint8_t *buf = malloc(l->brick_bytes);
    if (buf == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    vv__brick *b = (vv__brick *)buf;
    memset(b, 0, sizeof *b);
    uint8_t *vox = buf + sizeof *b;
    size_t n = vv_store_brick_voxels(l->store);
    uint16_t *scalar = (uint16_t *)vox;
    /* u8 bricks are decoded into the upper half and widened to u16 in place, back to front
     * (v * 257 is v / 255 exactly in unorm16: the atlas is always 16-bit). */
    int rc = vv_store_brick_get(l->store, &k, l->vsize == 1 ? (uint8_t *)scalar + n : vox,
                                l->vsize == 1 ? n : l->scalar_bytes, NULL, err);
    if (rc == VV_OK && l->vsize == 1) {
        const uint8_t *b8 = (const uint8_t *)scalar + n;
        for (size_t i = 0; i < n; i++)
            scalar[i] = (uint16_t)(b8[i] * 257u);
    }
    b->scalar = scalar;
    /* Label ids as u16 or u32 (id_bytes) whatever the stored type, one per voxel with one
     * channel, pairs with two (a missing label2 reads as 0); each channel is decoded into a
     * scratch brick and spread. */
    uint8_t *pairs = vox + l->scalar_bytes;
    const vv_store_meta *m = vv_store_meta_get(l->store);
    const int nl = l->labels, ib = l->id_bytes;
    uint8_t *scratch = nl ? malloc(n * 4) : NULL;
    if (nl && scratch == NULL)
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    if (rc == VV_OK && nl == 2 && !l->label2)
        memset(pairs, 0, (size_t)2 * n * (size_t)ib);
    for (int ch = 0; rc == VV_OK && ch < nl && (ch == 0 || l->label2); ch++) {
        int channel = ch == 0 ? VV_CH_LABEL : VV_CH_LABEL2;
        vv_brick_key lk = {(uint32_t)channel, (uint32_t)level, c[0], c[1], c[2]};
        rc = vv_store_brick_get(l->store, &lk, scratch, n * 4, NULL, err);
        if (rc != VV_OK)
            break;
        const size_t es = vv_type_size(m->ch[channel].type);
        for (size_t i = 0; i < n; i++) {
            uint32_t v = es == 1   ? scratch[i]
                         : es == 2 ? ((const uint16_t *)scratch)[i]
                                   : ((const uint32_t *)scratch)[i];
            size_t j = (size_t)nl * i + (size_t)ch;
            if (ib == 4)
                ((uint32_t *)pairs)[j] = v;
            else
                ((uint16_t *)pairs)[j] = (uint16_t)v; /* ids below 65536 (the caller's rule) */
        }
    }
    free(scratch);
    b->nlabels = nl;
    b->id_bytes = ib;
    if (l->labels)
        b->pairs = pairs;
    if (rc == VV_OK && l->gradients && level == 0) {
        vv_brick_key gk = {VV_CH_GRADIENT, 0, c[0], c[1], c[2]};
        size_t off = l->scalar_bytes + l->label_bytes;
        rc = vv_store_brick_get(l->store, &gk, vox + off, n * 4, NULL, err);
        b->gradient = (const uint32_t *)(vox + off);
    }
    if (rc != VV_OK) {
        free(buf);
        return rc;
    }
    if (l->E > 0)
        cell_ranges(l, b);
    *out = buf;
    return VV_OK;
}

/* With the lock held: records the outcome of a load. A brick that fails is drawn from its
 * nearest good ancestor from then on and never asked for again. */
static void finish_load(vv__loader *l, uint32_t id, int rc, void *data, const vv_error *e)
{
    if (rc == VV_OK) {
        /* Atomic: vv__loader_loads() reads the count without the lock. */
        __atomic_fetch_add(&l->loads, 1, __ATOMIC_RELAXED);
        l->ever[id] = 1;
        insert(l, id, data);
    } else if (!l->failed[id]) {
        l->failed[id] = 1;
        if (l->nfails < VV__FAIL_QUEUE) {
            vv_error *f = &l->fails[l->nfails++];
            *f = *e;
            vv_error_prefix(f, "%s", vv_store_path(l->store));
        } else {
            l->fails_dropped++;
        }
    }
}

int vv__loader_failures(vv__loader *l, vv_error *out, int max, int *dropped)
{
    pthread_mutex_lock(&l->mu);
    int n = l->nfails < max ? l->nfails : max;
    memcpy(out, l->fails, (size_t)n * sizeof *out);
    memmove(l->fails, l->fails + n, (size_t)(l->nfails - n) * sizeof *l->fails);
    l->nfails -= n;
    *dropped = l->nfails == 0 ? l->fails_dropped : 0;
    if (l->nfails == 0)
        l->fails_dropped = 0;
    pthread_mutex_unlock(&l->mu);
    return n;
}

static void *worker(void *arg)
{
    vv__loader *l = arg;
    pthread_setname_np(pthread_self(), "vv-loader");
    pthread_mutex_lock(&l->mu);
    while (!l->stop) {
        uint32_t id = UINT32_MAX;
        while (l->next < l->nreq) {
            uint32_t cand = l->req[l->next++].brick_id;
            if (!l->map[cand] && !l->inflight[cand] && !l->failed[cand]) {
                id = cand;
                break;
            }
        }
        if (id == UINT32_MAX) {
            pthread_cond_wait(&l->work_cv, &l->mu);
            continue;
        }
        l->inflight[id] = 1;
        l->busy++;
        pthread_mutex_unlock(&l->mu);
        void *data = NULL;
        vv_error e = {0};
        int rc = load_brick(l, id, &data, &e);
        pthread_mutex_lock(&l->mu);
        l->busy--;
        l->inflight[id] = 0;
        finish_load(l, id, rc, data, &e); /* a failed brick is not asked for again */
        pthread_cond_broadcast(&l->done_cv);
    }
    pthread_mutex_unlock(&l->mu);
    return NULL;
}

int vv__loader_create(vv__loader **out, vv_store *s, const vv__octree *o, uint64_t budget,
                      int threads, int labels, int id_bytes, int gradients, vv_error *err)
{
    vv__loader *l = calloc(1, sizeof *l);
    if (l == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    l->store = s;
    l->o = o;
    const vv_store_meta *m = vv_store_meta_get(s);
    l->vsize = (int)vv_type_size(m->ch[VV_CH_SCALAR].type);
    l->scalar_bytes = (vv_store_brick_voxels(s) * 2 + 7) & ~(size_t)7; /* pairs stay aligned */
    l->A = (int)m->apron;
    l->S = (int)(m->brick + 2 * m->apron);
    l->E = m->brick % 4 == 0 && m->apron >= 1 ? (int)m->brick / 4 : 0;
    l->gradients = gradients && m->ch[VV_CH_GRADIENT].present;
    if (labels > 0 && m->ch[VV_CH_LABEL].present) {
        l->labels = labels > 1 ? 2 : 1;
        l->label2 = m->ch[VV_CH_LABEL2].present;
    }
    l->id_bytes = id_bytes == 4 ? 4 : 2;
    l->label_bytes =
        ((size_t)l->labels * vv_store_brick_voxels(s) * (size_t)l->id_bytes + 7) & ~(size_t)7;
    l->brick_bytes = sizeof(vv__brick) + l->scalar_bytes + l->label_bytes +
                     (l->gradients ? vv_store_brick_voxels(s) * 4 : 0);
    l->budget = budget;
    l->lru.next = l->lru.prev = &l->lru;
    l->map = calloc(o->total, sizeof *l->map);
    l->inflight = calloc(o->total, 1);
    l->failed = calloc(o->total, 1);
    l->ever = calloc(o->total, 1);
    l->nthreads = threads > 0 ? threads : 2;
    l->threads = calloc((size_t)l->nthreads, sizeof *l->threads);
    if (!l->map || !l->inflight || !l->failed || !l->ever || !l->threads) {
        vv__loader_destroy(l);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    pthread_mutex_init(&l->mu, NULL);
    pthread_cond_init(&l->work_cv, NULL);
    pthread_cond_init(&l->done_cv, NULL);
    for (int i = 0; i < l->nthreads; i++)
        pthread_create(&l->threads[i], NULL, worker, l);
    *out = l;
    return VV_OK;
}

void vv__loader_destroy(vv__loader *l)
{
    if (l == NULL)
        return;
    if (l->threads && l->threads[0]) {
        pthread_mutex_lock(&l->mu);
        l->stop = 1;
        pthread_cond_broadcast(&l->work_cv);
        pthread_mutex_unlock(&l->mu);
        for (int i = 0; i < l->nthreads; i++)
            pthread_join(l->threads[i], NULL);
        pthread_mutex_destroy(&l->mu);
        pthread_cond_destroy(&l->work_cv);
        pthread_cond_destroy(&l->done_cv);
    }
    for (centry *e = l->lru.next; e && e != &l->lru;) {
        centry *n = e->next;
        free(e->data);
        free(e);
        e = n;
    }
    free(l->map);
    free(l->inflight);
    free(l->failed);
    free(l->ever);
    free(l->threads);
    free(l->req);
    free(l);
}

static int cmp_want(const void *a, const void *b)
{
    const vv__want *x = a, *y = b;
    if (x->level != y->level)
        return y->level - x->level; /* coarsest first */
    return x->dist < y->dist ? -1 : x->dist > y->dist;
}

void vv__want_sort(vv__want *w, int n)
{
    if (n > 1)
        qsort(w, (size_t)n, sizeof *w, cmp_want);
}

void vv__loader_request(vv__loader *l, const vv__want *w, int n)
{
    pthread_mutex_lock(&l->mu);
    if (n > l->capreq) {
        vv__want *nr = realloc(l->req, (size_t)n * sizeof *nr);
        if (nr == NULL) {
            pthread_mutex_unlock(&l->mu);
            return;
        }
        l->req = nr;
        l->capreq = n;
    }
    int k = 0;
    for (int i = 0; i < n; i++)
        if (!l->map[w[i].brick_id] && !l->failed[w[i].brick_id])
            l->req[k++] = w[i];
    vv__want_sort(l->req, k);
    l->nreq = k;
    l->next = 0;
    pthread_cond_broadcast(&l->work_cv);
    pthread_mutex_unlock(&l->mu);
}

const vv__brick *vv__loader_pin(vv__loader *l, uint32_t id)
{
    pthread_mutex_lock(&l->mu);
    centry *e = l->map[id];
    if (e) {
        e->pins++;
        lru_unlink(e);
        lru_front(l, e);
    }
    pthread_mutex_unlock(&l->mu);
    return e ? (const vv__brick *)e->data : NULL;
}

void vv__loader_unpin(vv__loader *l, uint32_t id)
{
    pthread_mutex_lock(&l->mu);
    if (l->map[id] && l->map[id]->pins > 0)
        l->map[id]->pins--;
    pthread_mutex_unlock(&l->mu);
}

int vv__loader_load_now(vv__loader *l, uint32_t id, vv_error *err)
{
    pthread_mutex_lock(&l->mu);
    int have = l->map[id] != NULL;
    pthread_mutex_unlock(&l->mu);
    if (have)
        return VV_OK;
    void *data = NULL;
    int rc = load_brick(l, id, &data, err);
    pthread_mutex_lock(&l->mu);
    finish_load(l, id, rc, data, err);
    pthread_mutex_unlock(&l->mu);
    return rc;
}

int vv__loader_fits(const vv__loader *l, int n)
{
    return (uint64_t)n * l->brick_bytes <= l->budget;
}

int vv__loader_pending(vv__loader *l)
{
    pthread_mutex_lock(&l->mu);
    int n = l->busy;
    for (int i = l->next; i < l->nreq; i++) {
        uint32_t id = l->req[i].brick_id;
        n += !l->map[id] && !l->inflight[id] && !l->failed[id];
    }
    pthread_mutex_unlock(&l->mu);
    return n;
}

/* The absolute time timeout_s from now, for pthread_cond_timedwait. */
static struct timespec deadline_in(double timeout_s)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    long ns = ts.tv_nsec + (long)(timeout_s * 1e9);
    ts.tv_sec += ns / 1000000000L;
    ts.tv_nsec = ns % 1000000000L;
    return ts;
}

void vv__loader_wait(vv__loader *l, double timeout_s)
{
    struct timespec ts = deadline_in(timeout_s);
    pthread_mutex_lock(&l->mu);
    pthread_cond_timedwait(&l->done_cv, &l->mu, &ts);
    pthread_mutex_unlock(&l->mu);
}

void vv__loader_wait_for(vv__loader *l, uint32_t id, double timeout_s)
{
    struct timespec ts = deadline_in(timeout_s);
    pthread_mutex_lock(&l->mu);
    int rc = 0;
    while (rc == 0 && !l->map[id] && !l->failed[id] && (l->busy > 0 || l->next < l->nreq))
        rc = pthread_cond_timedwait(&l->done_cv, &l->mu, &ts);
    pthread_mutex_unlock(&l->mu);
}

uint64_t vv__loader_loads(const vv__loader *l)
{
    return __atomic_load_n(&l->loads, __ATOMIC_RELAXED);
}

uint64_t vv__loader_bytes(vv__loader *l)
{
    pthread_mutex_lock(&l->mu);
    uint64_t b = l->bytes;
    pthread_mutex_unlock(&l->mu);
    return b;
}

int vv__loader_failed(vv__loader *l, uint32_t id)
{
    pthread_mutex_lock(&l->mu);
    int f = l->failed[id];
    pthread_mutex_unlock(&l->mu);
    return f;
}

int vv__loader_was_loaded(const vv__loader *l, uint32_t id)
{
    return id < l->o->total && l->ever[id];
}
