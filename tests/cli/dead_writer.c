/* Opens a store as a writer, reads every record of every channel and level (so that the
 * environment's cache, in its region files, holds their pages) and ends without closing
 * it, as a writer killed at that moment would: the directory keeps the region files.
 * Usage: vv_dead_writer STORE */
#include <stdio.h>
#include <unistd.h>

#include "vv_store.h"

static int visit(void *ctx, const vv_brick_key *k, const uint8_t *rec, size_t len)
{
    (void)k;
    (void)rec;
    *(size_t *)ctx += len;
    return VV_OK;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: vv_dead_writer STORE\n");
        return 2;
    }
    vv_error e = {0};
    vv_store *s;
    if (vv_store_open(&s, argv[1], VV_STORE_RDWR, 0, &e) != VV_OK) {
        fprintf(stderr, "vv_dead_writer: %s\n", e.msg);
        return 1;
    }
    const vv_store_meta *m = vv_store_meta_get(s);
    size_t bytes = 0;
    for (int ch = 0; ch < VV_CH_COUNT; ch++)
        for (int l = 0; m->ch[ch].present && l < m->ch[ch].levels; l++)
            if (vv_store_level_iter(s, ch, l, visit, &bytes, &e) != VV_OK) {
                fprintf(stderr, "vv_dead_writer: %s\n", e.msg);
                return 1;
            }
    printf("read %zu bytes of records; ending without closing\n", bytes);
    fflush(stdout);
    _exit(0);
}
