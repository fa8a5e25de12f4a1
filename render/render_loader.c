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
    size_t brick_bytes;  /* bytes of one cache entry */
    size_t scalar_bytes; /* the scalar brick at its start */
    size_t label_bytes;  /* then the label pairs (0 without labels) */
    int labels;          /* label channels present: 1 label, 2 label and label2 */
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

static int load_brick(vv__loader *l, uint32_t id, void **out, vv_error *err)
{
    int level;
    uint32_t c[3];
    vv__brick_coords(l->o, id, &level, c);
    vv_brick_key k = {VV_CH_SCALAR, (uint32_t)level, c[0], c[1], c[2]};
    uint8_t *buf = malloc(l->brick_bytes);
    if (buf == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = vv_store_brick_get(l->store, &k, buf, l->scalar_bytes, NULL, err);
    /* Label pairs, as u16 whatever the stored type: label is decoded into the pair area's
     * upper half and spread forwards (each pair written lies at or before what is still to
     * read); label2 goes through a scratch brick. */
    size_t n = vv_store_brick_voxels(l->store);
    uint16_t *pairs = (uint16_t *)(buf + l->scalar_bytes);
    const vv_store_meta *m = vv_store_meta_get(l->store);
    uint16_t *scratch = NULL;
    for (int ch = 0; rc == VV_OK && ch < l->labels; ch++) {
        int channel = ch == 0 ? VV_CH_LABEL : VV_CH_LABEL2;
        vv_brick_key lk = {(uint32_t)channel, (uint32_t)level, c[0], c[1], c[2]};
        uint16_t *tmp = ch == 0 ? pairs + n : (scratch = malloc(n * 2));
        if (tmp == NULL) {
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
            break;
        }
        rc = vv_store_brick_get(l->store, &lk, tmp, n * 2, NULL, err);
        if (rc != VV_OK)
            break;
        if (m->ch[channel].type == VV_TYPE_U8) {
            const uint8_t *b8 = (const uint8_t *)tmp;
            for (size_t i = n; i-- > 0;) /* back to front: in place */
                tmp[i] = b8[i];
        }
        for (size_t i = 0; i < n; i++) {
            uint16_t v = tmp[i];
            if (ch == 0) {
                pairs[2 * i] = v;
                pairs[2 * i + 1] = 0;
            } else {
                pairs[2 * i + 1] = v;
            }
        }
    }
    free(scratch);
    if (rc == VV_OK && l->gradients && level == 0) {
        vv_brick_key gk = {VV_CH_GRADIENT, 0, c[0], c[1], c[2]};
        size_t off = l->scalar_bytes + l->label_bytes;
        rc = vv_store_brick_get(l->store, &gk, buf + off, l->brick_bytes - off, NULL, err);
    }
    if (rc != VV_OK) {
        free(buf);
        return rc;
    }
    *out = buf;
    return VV_OK;
}

/* With the lock held: records the outcome of a load. A brick that fails is drawn from its
 * nearest good ancestor from then on and never asked for again. */
static void finish_load(vv__loader *l, uint32_t id, int rc, void *data)
{
    if (rc == VV_OK) {
        /* Atomic: vv__loader_loads() reads the count without the lock. */
        __atomic_fetch_add(&l->loads, 1, __ATOMIC_RELAXED);
        l->ever[id] = 1;
        insert(l, id, data);
    } else {
        l->failed[id] = 1;
    }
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
        finish_load(l, id, rc, data);
        if (rc != VV_OK) /* once per brick: it is not asked for again */
            vv_log_error("warning: %s: %s", vv_store_path(l->store), e.msg);
        pthread_cond_broadcast(&l->done_cv);
    }
    pthread_mutex_unlock(&l->mu);
    return NULL;
}

int vv__loader_create(vv__loader **out, vv_store *s, const vv__octree *o, uint64_t budget,
                      int threads, int labels, vv_error *err)
{
    vv__loader *l = calloc(1, sizeof *l);
    if (l == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    l->store = s;
    l->o = o;
    const vv_store_meta *m = vv_store_meta_get(s);
    l->scalar_bytes = vv_store_brick_voxels(s) * vv_type_size(m->ch[VV_CH_SCALAR].type);
    l->gradients = m->ch[VV_CH_GRADIENT].present;
    if (labels && m->ch[VV_CH_LABEL].present)
        l->labels = m->ch[VV_CH_LABEL2].present ? 2 : 1;
    l->label_bytes = l->labels ? vv_store_brick_voxels(s) * 4 : 0;
    l->brick_bytes = l->scalar_bytes + l->label_bytes +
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

const void *vv__loader_pin(vv__loader *l, uint32_t id)
{
    pthread_mutex_lock(&l->mu);
    centry *e = l->map[id];
    if (e) {
        e->pins++;
        lru_unlink(e);
        lru_front(l, e);
    }
    pthread_mutex_unlock(&l->mu);
    return e ? e->data : NULL;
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
    finish_load(l, id, rc, data);
    pthread_mutex_unlock(&l->mu);
    return rc;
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

void vv__loader_wait(vv__loader *l, double timeout_s)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    long ns = ts.tv_nsec + (long)(timeout_s * 1e9);
    ts.tv_sec += ns / 1000000000L;
    ts.tv_nsec = ns % 1000000000L;
    pthread_mutex_lock(&l->mu);
    pthread_cond_timedwait(&l->done_cv, &l->mu, &ts);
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

size_t vv__loader_label_offset(const vv__loader *l)
{
    return l->scalar_bytes;
}

size_t vv__loader_gradient_offset(const vv__loader *l)
{
    return l->scalar_bytes + l->label_bytes;
}

int vv__loader_was_loaded(const vv__loader *l, uint32_t id)
{
    return id < l->o->total && l->ever[id];
}
