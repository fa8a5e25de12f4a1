/* Sharded stores: the layout record, opening the shards and routing a key to the store that
 * holds its record (see vv_store.h, "Sharded stores"). */
#include "store_private.h"

#include <jansson.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define SHARDS_RECORD "shards"
#define MIN_SHARD_CACHE (16u << 20)

int vv_store_shards_put(vv_store *s, const vv_shard_layout *l, vv_error *err)
{
    size_t n = (size_t)l->columns[0] * l->columns[1];
    if (l->count < 2 || l->count > 65535 || l->level < 1 || n == 0)
        return vv_error_set(err, VV_EINVAL, 0, "a shard layout of %d stores at level %d",
                            l->count, l->level);
    json_t *owner = json_array();
    for (size_t i = 0; i < n; i++)
        json_array_append_new(owner, json_integer(l->owner[i]));
    json_t *o = json_pack("{s:i,s:i,s:[ii],s:[ii],s:o}", "count", l->count, "level", l->level,
                          "span", (int)l->span[0], (int)l->span[1], "columns",
                          (int)l->columns[0], (int)l->columns[1], "owner", owner);
    char *t = o ? json_dumps(o, JSON_COMPACT) : NULL;
    json_decref(o);
    if (t == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = vv_store_aux_put(s, SHARDS_RECORD, t, strlen(t), err);
    free(t);
    return rc;
}

int vv_store_shard_count(const vv_store *s)
{
    return s->nshards + 1;
}

const char *vv_store_shard_path(const vv_store *s, int k)
{
    return k <= 0 || k > s->nshards ? s->path : s->shard[k - 1]->path;
}

vv_store *vv__store_route(vv_store *s, const vv_brick_key *k)
{
    if (s->nshards == 0 || (int)k->level >= s->shard_level)
        return s;
    uint32_t tx = k->x / (s->span[0] >> k->level), ty = k->y / (s->span[1] >> k->level);
    if (tx >= s->ntiles[0] || ty >= s->ntiles[1])
        return s; /* outside the grid: not found anywhere */
    uint16_t o = s->owner[(size_t)ty * s->ntiles[0] + tx];
    return o == 0 ? s : s->shard[o - 1];
}

static int bad_layout(vv_store *s, vv_error *err, const char *what)
{
    return vv_error_set(err, VV_EFORMAT, 0, "%s: the shard record %s", s->path, what);
}

int vv__shards_open(vv_store *s, int flags, uint64_t cache_bytes, vv_error *err)
{
    void *text = NULL;
    size_t len = 0;
    int rc = vv_store_aux_get(s, SHARDS_RECORD, &text, &len, err);
    if (rc == VV_ENOTFOUND) {
        vv_error_clear(err);
        return VV_OK; /* a plain store */
    }
    if (rc != VV_OK)
        return rc;
    json_error_t je;
    json_t *o = json_loadb(text, len, 0, &je);
    free(text);
    if (o == NULL)
        return bad_layout(s, err, "does not parse");
    int count = (int)json_integer_value(json_object_get(o, "count"));
    int level = (int)json_integer_value(json_object_get(o, "level"));
    json_t *span = json_object_get(o, "span"), *cols = json_object_get(o, "columns");
    json_t *owner = json_object_get(o, "owner");
    for (int a = 0; a < 2; a++) {
        json_int_t sp = json_integer_value(json_array_get(span, (size_t)a));
        json_int_t nc = json_integer_value(json_array_get(cols, (size_t)a));
        s->span[a] = sp > 0 && sp < 65536 && (sp & (sp - 1)) == 0 ? (uint32_t)sp : 0;
        s->ntiles[a] = nc > 0 && nc < 65536 ? (uint32_t)nc : 0;
    }
    size_t n = (size_t)s->ntiles[0] * s->ntiles[1];
    if (count < 2 || count > 65535 || level < 1 || level >= VV_MAX_LEVELS || n == 0 ||
        s->span[0] < (1u << level) || s->span[1] < (1u << level) ||
        json_array_size(owner) != n) {
        json_decref(o);
        return bad_layout(s, err, "is malformed");
    }
    s->owner = malloc(n * sizeof *s->owner);
    s->shard = calloc((size_t)count - 1, sizeof *s->shard);
    if (s->owner == NULL || s->shard == NULL) {
        json_decref(o);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    for (size_t i = 0; i < n; i++) {
        json_int_t v = json_integer_value(json_array_get(owner, i));
        if (v < 0 || v >= count) {
            json_decref(o);
            return bad_layout(s, err, "names a shard that is not there");
        }
        s->owner[i] = (uint16_t)v;
    }
    json_decref(o);
    s->shard_level = level;
    uint64_t share = cache_bytes / (uint64_t)count;
    share = share < MIN_SHARD_CACHE ? MIN_SHARD_CACHE : share;
    for (int k = 1; k < count; k++) {
        char path[4200];
        snprintf(path, sizeof path, "%s/shard-%d", s->path, k);
        rc = vv_store_open(&s->shard[k - 1], path, flags & ~VV_STORE_CREATE, share, err);
        if (rc != VV_OK)
            return rc;
        s->nshards = k;
    }
    return VV_OK;
}

void vv__shards_close(vv_store *s)
{
    for (int k = 0; k < s->nshards; k++)
        vv_store_close(s->shard[k]);
    free(s->shard);
    free(s->owner);
    s->shard = NULL;
    s->owner = NULL;
    s->nshards = 0;
}
