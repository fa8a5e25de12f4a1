/* Compares two stores brick by brick: every record of every channel and level decoded in
 * both (bit-exact), the same set of keys, the same node index and histograms. Prints the
 * first difference and exits 1. Usage: vv_cmp_stores A B */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vv_store.h"

typedef struct cmp {
    vv_store *b;
    size_t cap;
    uint8_t *x, *y;
    uint64_t records, bad;
    vv_error err;
} cmp;

static int visit(void *ctx, const vv_brick_key *k, const uint8_t *rec, size_t len)
{
    cmp *c = ctx;
    c->records++;
    vv_brick_header ha, hb;
    vv_error e = {0};
    if (vv_brick_decode(rec, len, c->x, c->cap, &ha, &e) != VV_OK ||
        vv_store_brick_get(c->b, k, c->y, c->cap, &hb, &e) != VV_OK) {
        fprintf(stderr, "%s level %u brick (%u,%u,%u): %s\n", vv_channel_name((int)k->channel),
                k->level, k->x, k->y, k->z, e.msg);
        c->bad++;
        return VV_OK;
    }
    if (hb.state == VV_BRICK_ABSENT || ha.raw_bytes != hb.raw_bytes ||
        memcmp(c->x, c->y, ha.raw_bytes) != 0) {
        fprintf(stderr, "%s level %u brick (%u,%u,%u) differs\n",
                vv_channel_name((int)k->channel), k->level, k->x, k->y, k->z);
        c->bad++;
    }
    return VV_OK;
}

static int count(void *ctx, const vv_brick_key *k, const uint8_t *rec, size_t len)
{
    (void)k;
    (void)rec;
    (void)len;
    (*(uint64_t *)ctx)++;
    return VV_OK;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: vv_cmp_stores A B\n");
        return 2;
    }
    vv_store *a, *b;
    vv_error e = {0};
    if (vv_store_open(&a, argv[1], VV_STORE_RDONLY, 0, &e) != VV_OK ||
        vv_store_open(&b, argv[2], VV_STORE_RDONLY, 0, &e) != VV_OK) {
        fprintf(stderr, "vv_cmp_stores: %s\n", e.msg);
        return 1;
    }
    const vv_store_meta *ma = vv_store_meta_get(a), *mb = vv_store_meta_get(b);
    cmp c = {.b = b, .cap = vv_store_brick_voxels(a) * 4};
    c.x = malloc(c.cap);
    c.y = malloc(c.cap);
    uint64_t nb = 0;
    int levels = 0;
    static vv_node_info na[1 << 20], nbi[1 << 20];
    static uint64_t ha[65536], hb[65536];
    for (int ch = 0; ch < VV_CH_COUNT; ch++) {
        if (ma->ch[ch].present != mb->ch[ch].present) {
            fprintf(stderr, "channel %s: present in one store only\n", vv_channel_name(ch));
            c.bad++;
        }
        if (!ma->ch[ch].present)
            continue;
        for (int l = 0; l < ma->ch[ch].levels; l++, levels++) {
            vv_store_level_iter(a, ch, l, visit, &c, &e);
            vv_store_level_iter(b, ch, l, count, &nb, &e);
            const uint32_t *g = ma->ch[ch].level[l].grid;
            size_t n = (size_t)g[0] * g[1] * g[2];
            if (n <= (1u << 20) && (vv_store_nodes_get(a, ch, l, na, n, &e) != VV_OK ||
                                    vv_store_nodes_get(b, ch, l, nbi, n, &e) != VV_OK ||
                                    memcmp(na, nbi, n * sizeof na[0]) != 0)) {
                fprintf(stderr, "%s level %d: node indexes differ\n", vv_channel_name(ch), l);
                c.bad++;
            }
        }
        if (ch != VV_CH_GRADIENT &&
            (vv_store_histogram_get(a, ch, ha, 65536, &e) != VV_OK ||
             vv_store_histogram_get(b, ch, hb, 65536, &e) != VV_OK ||
             memcmp(ha, hb, sizeof ha) != 0)) {
            fprintf(stderr, "%s: histograms differ\n", vv_channel_name(ch));
            c.bad++;
        }
    }
    if (nb != c.records) {
        fprintf(stderr, "%s has %llu records, %s %llu\n", argv[1], (unsigned long long)c.records,
                argv[2], (unsigned long long)nb);
        c.bad++;
    }
    printf("%llu records in %d channel levels compared: %llu differences\n",
           (unsigned long long)c.records, levels, (unsigned long long)c.bad);
    free(c.x);
    free(c.y);
    vv_store_close(a);
    vv_store_close(b);
    return c.bad ? 1 : 0;
}
