/* Private to store/: the store handle and the meta codec. */
#ifndef VV_STORE_PRIVATE_H
#define VV_STORE_PRIVATE_H

#include <db.h>

#include "vv_store.h"

struct vv_store {
    char *path;
    int flags;
    DB_ENV *env;
    DB *meta_db;
    DB *brick_db;
    DB_TXN *batch; /* open batch transaction, or NULL */
    int brick_fd;  /* the brick file, opened by vv_store_trickle to start its writeback */
    int lock_fd;   /* the directory, locked while a VV_STORE_PRIVATE writer has it */
    vv_store_meta meta;
    int have_meta;
    /* A sharded store (a parallel ingest's, README "Parallel ingest"): the bricks of levels
     * below shard_level lie in columns of span bricks (at level 0; halved per level), and
     * column t's bricks in the store of owner[t] (0: this one, k: shard[k - 1], the
     * directory shard-k inside this one). Levels from shard_level up are all here. */
    int nshards;
    struct vv_store **shard;
    int shard_level;
    uint32_t span[2], ntiles[2];
    uint16_t *owner;
};

/* The store that holds key's record: s itself, or the shard of its column. */
vv_store *vv__store_route(vv_store *s, const vv_brick_key *k);
/* Reads the shard record and opens the shards (flags and a share of cache_bytes). */
int vv__shards_open(vv_store *s, int flags, uint64_t cache_bytes, vv_error *err);
void vv__shards_close(vv_store *s);

/* Meta record <-> JSON text (malloc'd). */
char *vv__meta_to_json(const vv_store_meta *m);
int vv__meta_from_json(vv_store_meta *m, const char *text, size_t len, vv_error *err);

#endif
