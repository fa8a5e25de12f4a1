/* Store verification: the meta record against the grid, every key's structure, every record
 * header against its channel and the node index, every node the index promises, and with
 * deep checking every payload's decode and CRC. Faults are reported one by one; the walk
 * goes on past them. */
#include "store_private.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct checker {
    vv_store *s;
    const vv_store_meta *m;
    vv_verify_fn fn;
    void *ctx;
    vv_verify_report *rep;
    vv_node_info *nodes[VV_CH_COUNT][VV_MAX_LEVELS];
    uint8_t *seen[VV_CH_COUNT][VV_MAX_LEVELS];
} checker;

static void fault(checker *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static void fault(checker *c, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->rep->faults++;
    if (c->fn)
        c->fn(c->ctx, msg);
}

static int channel_type_ok(int ch, vv_type t)
{
    if (ch == VV_CH_GRADIENT)
        return t == VV_TYPE_U32;
    if (ch == VV_CH_SCALAR)
        return t == VV_TYPE_U8 || t == VV_TYPE_U16;
    return t == VV_TYPE_U8 || t == VV_TYPE_U16 || t == VV_TYPE_U32;
}

static void check_meta(checker *c)
{
    const vv_store_meta *m = c->m;
    if (!m->complete)
        fault(c, "meta: incomplete ingest (state '%s')", m->state);
    if (m->levels != vv_store_levels_for(m->dims, m->brick))
        fault(c, "meta: %d levels for a %llux%llux%llu grid in bricks of %u (want %d)",
              m->levels, (unsigned long long)m->dims[0], (unsigned long long)m->dims[1],
              (unsigned long long)m->dims[2], m->brick,
              vv_store_levels_for(m->dims, m->brick));
    if (!m->ch[VV_CH_SCALAR].present)
        fault(c, "meta: no scalar channel");
    for (int ch = 0; ch < VV_CH_COUNT; ch++) {
        const vv_channel_info *ci = &m->ch[ch];
        if (!ci->present)
            continue;
        if (!channel_type_ok(ch, ci->type))
            fault(c, "meta: channel %s has stored type %s", vv_channel_name(ch),
                  vv_type_name(ci->type));
        if (ci->levels < 1 || ci->levels > m->levels)
            fault(c, "meta: channel %s has %d levels of the grid's %d", vv_channel_name(ch),
                  ci->levels, m->levels);
    }
}

/* Loads the node index of every present channel and level, for the cross-checks. */
static int load_nodes(checker *c, vv_error *err)
{
    const vv_store_meta *m = c->m;
    for (int ch = 0; ch < VV_CH_COUNT; ch++) {
        const vv_channel_info *ci = &m->ch[ch];
        if (!ci->present || ci->levels > m->levels)
            continue;
        for (int l = 0; l < ci->levels; l++) {
            const uint32_t *g = ci->level[l].grid;
            size_t n = (size_t)g[0] * g[1] * g[2];
            c->nodes[ch][l] = malloc(n * sizeof(vv_node_info));
            c->seen[ch][l] = calloc(n ? n : 1, 1);
            if (c->nodes[ch][l] == NULL || c->seen[ch][l] == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the node index");
            vv_error e = {0};
            if (vv_store_nodes_get(c->s, ch, l, c->nodes[ch][l], n, &e) != VV_OK) {
                fault(c, "%s level %d: node index: %s", vv_channel_name(ch), l, e.msg);
                free(c->nodes[ch][l]);
                c->nodes[ch][l] = NULL;
            }
        }
    }
    return VV_OK;
}

static const char *state_name(int st)
{
    return st == VV_BRICK_STORED ? "stored" : st == VV_BRICK_UNIFORM ? "uniform" : "absent";
}

static void check_record(checker *c, vv_store *in, const DBT *key, const DBT *val, int deep,
                         void *buf, size_t cap)
{
    vv_verify_report *rep = c->rep;
    const vv_store_meta *m = c->m;
    rep->records++;
    rep->bytes += val->size;
    if (key->size != 8) {
        fault(c, "a key of %u bytes (keys are 8)", (unsigned)key->size);
        return;
    }
    vv_brick_key k;
    vv_brick_key_unpack(key->data, &k);
    const char *chn = k.channel < VV_CH_COUNT ? vv_channel_name((int)k.channel) : "?";
    if (k.channel >= VV_CH_COUNT || !m->ch[k.channel].present) {
        fault(c, "a record of channel %u, which the store does not have", k.channel);
        return;
    }
    const vv_channel_info *ci = &m->ch[k.channel];
    if ((int)k.level >= ci->levels) {
        fault(c, "%s: a record at level %u of %d", chn, k.level, ci->levels);
        return;
    }
    const uint32_t *g = ci->level[k.level].grid;
    if (k.x >= g[0] || k.y >= g[1] || k.z >= g[2]) {
        fault(c, "%s level %u brick (%u,%u,%u): outside the level's %ux%ux%u grid", chn,
              k.level, k.x, k.y, k.z, g[0], g[1], g[2]);
        return;
    }
    size_t idx = ((size_t)k.z * g[1] + k.y) * g[0] + k.x;
    vv_store *home = vv__store_route(c->s, &k);
    if (home != in) {
        /* A sharded store reads each record from its column's shard alone. */
        fault(c, "%s level %u brick (%u,%u,%u): its record is in %s, but its column's is %s",
              chn, k.level, k.x, k.y, k.z, in->path, home->path);
        return;
    }
    const vv_node_info *ni = c->nodes[k.channel][k.level];
    if (ni)
        c->seen[k.channel][k.level][idx] = 1;
    vv_error e = {0};
    vv_brick_header h;
    if (vv_brick_header_parse(val->data, val->size, &h, &e) != VV_OK) {
        fault(c, "%s level %u brick (%u,%u,%u): %s", chn, k.level, k.x, k.y, k.z, e.msg);
        return;
    }
    size_t want = vv_store_brick_voxels(c->s) * vv_type_size(ci->type);
    if (h.type != ci->type || h.raw_bytes != want) {
        fault(c, "%s level %u brick (%u,%u,%u): %s record of %u bytes, the channel keeps %s "
                 "bricks of %zu",
              chn, k.level, k.x, k.y, k.z, vv_type_name(h.type), h.raw_bytes,
              vv_type_name(ci->type), want);
        return;
    }
    int st = (h.flags & VV_BRICK_FLAG_UNIFORM) ? VV_BRICK_UNIFORM : VV_BRICK_STORED;
    rep->uniform += st == VV_BRICK_UNIFORM;
    if (ni) {
        if (ni[idx].state != st || ni[idx].vmin != h.vmin || ni[idx].vmax != h.vmax)
            fault(c, "%s level %u brick (%u,%u,%u): %s record with range %u..%u, the node "
                     "index says %s %u..%u",
                  chn, k.level, k.x, k.y, k.z, state_name(st), h.vmin, h.vmax,
                  state_name(ni[idx].state), ni[idx].vmin, ni[idx].vmax);
    }
    if (deep) {
        if (vv_brick_decode(val->data, val->size, buf, cap, NULL, &e) != VV_OK)
            fault(c, "%s level %u brick (%u,%u,%u): %s", chn, k.level, k.x, k.y, k.z, e.msg);
        else
            rep->decoded++;
    }
}

int vv_store_verify(vv_store *s, int deep, vv_verify_fn fn, void *ctx, vv_verify_report *rep,
                    vv_error *err)
{
    memset(rep, 0, sizeof *rep);
    checker c = {.s = s, .m = &s->meta, .fn = fn, .ctx = ctx, .rep = rep};
    check_meta(&c);
    int rc = load_nodes(&c, err);
    size_t cap = vv_store_brick_voxels(s) * 4;
    void *buf = malloc(cap);
    DBC *cur = NULL;
    if (rc == VV_OK && buf == NULL)
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (int part = 0; rc == VV_OK && part <= s->nshards; part++) {
        vv_store *in = part ? s->shard[part - 1] : s;
        int dr = in->brick_db->cursor(in->brick_db, NULL, &cur, 0);
        if (dr != 0) {
            fault(&c, "bricks database of %s: cannot open a cursor: %s", in->path,
                  db_strerror(dr));
        } else {
            DBT key = {0}, val = {0};
            key.flags = val.flags = DB_DBT_REALLOC;
            while ((dr = cur->get(cur, &key, &val, DB_NEXT)) == 0)
                check_record(&c, in, &key, &val, deep, buf, cap);
            if (dr != DB_NOTFOUND)
                fault(&c, "bricks database of %s: the walk stopped after %llu records: %s",
                      in->path, (unsigned long long)rep->records, db_strerror(dr));
            free(key.data);
            free(val.data);
            cur->close(cur);
        }
    }
    /* Every brick the node index promises has its record. */
    for (int ch = 0; rc == VV_OK && ch < VV_CH_COUNT; ch++)
        for (int l = 0; l < VV_MAX_LEVELS; l++) {
            const vv_node_info *ni = c.nodes[ch][l];
            if (ni == NULL)
                continue;
            const uint32_t *g = s->meta.ch[ch].level[l].grid;
            size_t n = (size_t)g[0] * g[1] * g[2];
            for (size_t i = 0; i < n; i++)
                if (ni[i].state != VV_BRICK_ABSENT && !c.seen[ch][l][i])
                    fault(&c, "%s level %d brick (%zu,%zu,%zu): %s in the node index, but its "
                              "record is missing",
                          vv_channel_name(ch), l, i % g[0], i / g[0] % g[1],
                          i / ((size_t)g[0] * g[1]), state_name(ni[i].state));
        }
    for (int ch = 0; ch < VV_CH_COUNT; ch++)
        for (int l = 0; l < VV_MAX_LEVELS; l++) {
            free(c.nodes[ch][l]);
            free(c.seen[ch][l]);
        }
    free(buf);
    return rc;
}
