/* The I/O limit of a level-0 walk: reads every record of one channel's level 0 in key order
 * through one cursor, touching each byte; with --decode also decodes each record, and with
 * --scalar also reads and decodes the scalar brick at each record's key (what a measurement
 * of the scan inside the labels must read). One thread. Prints records, bytes and seconds.
 * Usage: vv_read_bricks STORE CHANNEL [--decode] [--scalar] */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vv_store.h"

typedef struct walk {
    uint64_t records, bytes, sum;
    int decode, scalar;
    vv_store *s;
    void *buf;
    size_t cap;
    vv_error err;
} walk;

static int visit(void *ctx, const vv_brick_key *key, const uint8_t *rec, size_t len)
{
    walk *w = ctx;
    w->records++;
    w->bytes += len;
    if (w->scalar) {
        vv_brick_key k = *key;
        k.channel = VV_CH_SCALAR;
        int rc = vv_store_brick_get(w->s, &k, w->buf, w->cap, NULL, &w->err);
        if (rc != VV_OK)
            return rc;
    }
    if (w->decode)
        return vv_brick_decode(rec, len, w->buf, w->cap, NULL, &w->err);
    for (size_t i = 0; i < len; i += 64) /* the bytes reach the CPU */
        w->sum += rec[i];
    return VV_OK;
}

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: vv_read_bricks STORE CHANNEL [--decode]\n");
        return 2;
    }
    int ch = vv_channel_parse(argv[2]);
    walk w = {0};
    for (int i = 3; i < argc; i++) {
        w.decode |= strcmp(argv[i], "--decode") == 0;
        w.scalar |= strcmp(argv[i], "--scalar") == 0;
    }
    vv_store *s;
    vv_error err = {0};
    if (ch < 0 || vv_store_open(&s, argv[1], VV_STORE_RDONLY, 0, &err) != VV_OK) {
        fprintf(stderr, "vv_read_bricks: %s\n", ch < 0 ? "unknown channel" : err.msg);
        return 1;
    }
    w.s = s;
    w.cap = vv_store_brick_voxels(s) * 4;
    w.buf = malloc(w.cap);
    double t0 = vv_now();
    int rc = vv_store_level_iter(s, ch, 0, visit, &w, &err);
    double dt = vv_now() - t0;
    if (rc != VV_OK) {
        fprintf(stderr, "vv_read_bricks: %s\n", w.err.code ? w.err.msg : err.msg);
        return 1;
    }
    printf("%s level 0: %llu records, %.1f MiB, %.3f s%s%s (checksum %llu)\n", argv[2],
           (unsigned long long)w.records, (double)w.bytes / 1048576.0, dt,
           w.decode ? ", decoded" : "", w.scalar ? ", with the scalar bricks decoded" : "",
           (unsigned long long)w.sum);
    free(w.buf);
    vv_store_close(s);
    return 0;
}
