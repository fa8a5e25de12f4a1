/* The Berkeley DB side of a store: environment, databases, batch transactions, gets, puts
 * and cursors. Berkeley DB errors are translated here, keeping their code and text. */
#define _GNU_SOURCE /* sync_file_range */
#include "store_private.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#define META_DB_FILE "meta.db"
#define BRICK_DB_FILE "bricks.db"
/* Brick records are tens of KiB and live on overflow pages, each record on its own chain:
 * small pages waste least at the end of a chain (see docs/BENCHMARKS.md, page size). */
#define BRICK_PAGE_BYTES 4096

/* Berkeley DB's own diagnostics are kept (per thread) for the next error message instead of
 * going to stderr, so that a failure is one line. */
static _Thread_local char db_last_msg[256];

static void db_errcall(const DB_ENV *env, const char *prefix, const char *msg)
{
    (void)env;
    (void)prefix;
    snprintf(db_last_msg, sizeof db_last_msg, "%s", msg);
}

static int db_fail(vv_error *err, int dbrc, const char *what)
{
    int code = dbrc == ENOENT ? VV_ENOTFOUND : VV_EDB;
    char detail[300] = "";
    if (db_last_msg[0]) {
        /* "BDB3037 FILE: problem": keep the problem. */
        const char *m = strstr(db_last_msg, ": ");
        snprintf(detail, sizeof detail, " (%s)", m ? m + 2 : db_last_msg);
        db_last_msg[0] = '\0';
    }
    if (dbrc == ENOSPC)
        return vv_error_set(err, VV_EIO, dbrc, "%s: no space left on device", what);
    if (dbrc == EFBIG)
        return vv_error_set(err, VV_EIO, dbrc, "%s: file size limit reached", what);
    return vv_error_set(err, code, dbrc, "%s: %s%s", what, db_strerror(dbrc), detail);
}

const char *vv_store_path(const vv_store *s)
{
    return s->path;
}

/* Writes a meta record (inside the open batch, if any). */
static int meta_record_put(vv_store *s, const char *name, const void *data, size_t len,
                           const char *what, vv_error *err)
{
    DBT key = {0}, val = {0};
    key.data = (void *)name;
    key.size = (u_int32_t)strlen(name);
    val.data = (void *)data;
    val.size = (u_int32_t)len;
    int rc = s->meta_db->put(s->meta_db, s->batch, &key, &val, 0);
    return rc ? db_fail(err, rc, what) : VV_OK;
}

/* Reads a meta record (value malloc'd into *val); VV_ENOTFOUND when absent. */
static int meta_record_get(vv_store *s, const char *name, DBT *val, const char *what,
                           vv_error *err)
{
    DBT key = {0};
    key.data = (void *)name;
    key.size = (u_int32_t)strlen(name);
    memset(val, 0, sizeof *val);
    val->flags = DB_DBT_MALLOC;
    int rc = s->meta_db->get(s->meta_db, NULL, &key, val, 0);
    if (rc != 0) {
        free(val->data);
        val->data = NULL;
    }
    if (rc == DB_NOTFOUND)
        return vv_error_set(err, VV_ENOTFOUND, 0, "no %s (%s)", what, name);
    return rc ? db_fail(err, rc, what) : VV_OK;
}

int vv_store_aux_put(vv_store *s, const char *name, const void *data, size_t len, vv_error *err)
{
    return meta_record_put(s, name, data, len, name, err);
}

int vv_store_aux_get(vv_store *s, const char *name, void **data, size_t *len, vv_error *err)
{
    DBT val;
    int rc = meta_record_get(s, name, &val, "record", err);
    *data = rc == VV_OK ? val.data : NULL;
    *len = rc == VV_OK ? val.size : 0;
    return rc;
}

static int meta_load(vv_store *s, vv_error *err)
{
    DBT val;
    int rc = meta_record_get(s, "meta", &val, "meta record", err);
    if (rc == VV_ENOTFOUND) {
        vv_error_clear(err);
        return vv_error_set(err, VV_EFORMAT, 0, "store has no meta record");
    }
    if (rc != VV_OK)
        return rc;
    rc = vv__meta_from_json(&s->meta, val.data, val.size, err);
    free(val.data);
    if (rc == VV_OK)
        s->have_meta = 1;
    return rc;
}

/* Whether the directory holds the environment's region files: a writer has it open, or one
 * died in it, or a reader joined one of those. */
static int env_in_use(const char *path)
{
    char f[4200];
    struct stat st;
    snprintf(f, sizeof f, "%s/__db.001", path);
    return stat(f, &st) == 0;
}

/* After the last writer closes, the region files and the register go: a closed store is its
 * databases and its last log file. Berkeley DB refuses (and nothing is removed) while another
 * process still has the environment open; that process's own files then stay until the next
 * writer closes. With DB_FORCE, even while a process is counted in it (a dead one; or a
 * reader that joined: its mapping stays valid after the files go). */
static void env_remove(const char *path, u_int32_t flags)
{
    DB_ENV *e;
    if (db_env_create(&e, 0) != 0)
        return;
    e->set_errcall(e, db_errcall);
    if (e->remove(e, path, flags) == 0) {
        char f[4200];
        snprintf(f, sizeof f, "%s/__db.register", path);
        unlink(f);
    }
    db_last_msg[0] = '\0';
}

int vv_store_busy(const char *path)
{
    int fd = open(path, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    int busy = fd >= 0 && flock(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK;
    if (fd >= 0)
        close(fd);
    return busy;
}

/* Why a reader found no meta record it could read, when the store is an ingest's own while it
 * writes or after it was stopped: that ingest keeps its environment in its memory and its
 * directory locked (VV_STORE_PRIVATE), so a reader sees the files as they are, not yet
 * recovered. The error is reworded where it is one of those. */
static void unreadable_why(const char *path, vv_error *err)
{
    int busy = vv_store_busy(path);
    size_t n = strlen(path);
    while (n > 1 && path[n - 1] == '/')
        n--;
    int partial = n > 8 && strncmp(path + n - 8, ".partial", 8) == 0;
    if (err == NULL || !(busy || partial))
        return;
    char was[sizeof err->msg];
    snprintf(was, sizeof was, "%s", err->msg);
    vv_error_clear(err);
    if (busy)
        vv_error_set(err, VV_EINCOMPLETE, 0,
                     "being written by an ingest right now (nothing to read yet: %s)", was);
    else if (partial)
        vv_error_set(err, VV_EINCOMPLETE, 0,
                     "the store of an interrupted ingest, not readable until it is resumed "
                     "(%s): run `volvault ingest --resume` with the same arguments",
                     was);
}

int vv_store_open(vv_store **out, const char *path, int flags, uint64_t cache_bytes,
                  vv_error *err)
{
    *out = NULL;
    struct stat st;
    int create = (flags & VV_STORE_CREATE) != 0;
    int write = create || (flags & VV_STORE_RDWR);
    if (create) {
        if (stat(path, &st) == 0)
            return vv_error_set(err, VV_EEXIST, 0, "%s already exists", path);
        if (mkdir(path, 0755) != 0)
            return vv_error_set(err, VV_EIO, errno, "cannot create %s: %s", path,
                                strerror(errno));
    } else {
        char probe[4096];
        snprintf(probe, sizeof probe, "%s/" BRICK_DB_FILE, path);
        if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode))
            return vv_error_set(err, VV_ENOTFOUND, errno, "%s is not a store directory", path);
        if (stat(probe, &st) != 0)
            return vv_error_set(err, VV_ENOTFOUND, errno, "%s is not a VolVault store (no %s)",
                                path, BRICK_DB_FILE);
    }
    vv_store *s = calloc(1, sizeof *s);
    if (s == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    s->path = strdup(path);
    s->flags = flags;
    s->brick_fd = -1;
    s->lock_fd = -1;
    int priv_w = write && (flags & VV_STORE_PRIVATE);
    if (priv_w) {
        s->lock_fd = open(path, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
        if (s->lock_fd < 0 || flock(s->lock_fd, LOCK_EX | LOCK_NB) != 0) {
            int e = errno;
            if (e == EWOULDBLOCK)
                vv_error_set(err, VV_EEXIST, 0,
                             "being written by another process (an ingest still running?)");
            else
                vv_error_set(err, VV_EIO, e, "cannot lock the directory: %s", strerror(e));
            goto fail;
        }
        /* Region files of an earlier writer that shared its environment (one that died in
         * it): this writer recovers from the log alone, and they would be stale. */
        if (env_in_use(path))
            env_remove(path, DB_FORCE);
    }
    int rc = db_env_create(&s->env, 0);
    if (rc != 0) {
        db_fail(err, rc, "creating environment");
        goto fail;
    }
    s->env->set_errcall(s->env, db_errcall);
    if (cache_bytes == 0)
        cache_bytes = 64u << 20;
    s->env->set_cachesize(s->env, (u_int32_t)(cache_bytes >> 30),
                          (u_int32_t)(cache_bytes & ((1u << 30) - 1)), 1);
    /* A log buffer of a quarter of the cache, 1 to 8 MiB (a small store does not fault in
     * the pages of a buffer larger than its log), and no sync at each commit: a batch is
     * durable once the log is flushed at close or the next checkpoint; recovery brings the
     * store back to the last flushed commit. */
    uint64_t lg = cache_bytes / 4;
    lg = lg < (1u << 20) ? (1u << 20) : lg > (8u << 20) ? (8u << 20) : lg;
    s->env->set_lg_bsize(s->env, (u_int32_t)lg);
    s->env->set_lg_max(s->env, 16u << 20);
    s->env->set_flags(s->env, DB_TXN_WRITE_NOSYNC, 1);
    /* A writer has every page of the shared regions written when it creates or joins them:
     * their files are mapped into memory, and a page first touched on a full disk would
     * kill the process (SIGBUS) instead of failing a write with ENOSPC. */
    if (write && !priv_w)
        s->env->set_flags(s->env, DB_REGION_INIT, 1);
    s->env->log_set_config(s->env, DB_LOG_AUTO_REMOVE, 1);
    /* Every process registers with the environment; whoever opens it after a process died
     * inside it (a killed ingest) runs recovery first instead of waiting forever on the
     * dead process's locks. Recovery runs only when needed.
     * A store this process may not write (a read-only mount, another user's directory) is
     * read through an environment in this process's memory: no region file, no log and no
     * lock is made there, and the databases open read-only. A complete store needs no
     * recovery (its pages and log were written and checked when it was placed).
     * A reader of a closed store (no region files: no writer has it open, none died in it)
     * reads the same way, so that reading leaves nothing in the directory and any number
     * of readers share nothing; only while a writer has the environment, or after one
     * died in it, does a reader join it (and run recovery when a process died). */
    int private_ro = !write && ((flags & VV_STORE_DISK) || access(path, W_OK) != 0 ||
                                !env_in_use(path));
    u_int32_t env_flags = private_ro ? DB_CREATE | DB_PRIVATE | DB_INIT_MPOOL | DB_THREAD
                                     : DB_CREATE | DB_INIT_MPOOL | DB_INIT_TXN | DB_INIT_LOG |
                                           DB_INIT_LOCK | DB_THREAD | DB_REGISTER | DB_RECOVER;
    /* A private writer's regions are in its memory: nothing to register with, and recovery
     * at each open (cheap when the log is short, as after a clean close). */
    if (priv_w)
        env_flags = (env_flags & ~(u_int32_t)DB_REGISTER) | DB_PRIVATE;
    rc = s->env->open(s->env, path, env_flags, 0644);
    if (rc != 0) {
        db_fail(err, rc, "opening environment");
        goto fail;
    }
    u_int32_t db_flags = DB_THREAD | (private_ro ? 0 : DB_AUTO_COMMIT) |
                         (create ? DB_CREATE : 0) | (write ? 0 : DB_RDONLY);
    if ((rc = db_create(&s->meta_db, s->env, 0)) != 0 ||
        (rc = s->meta_db->open(s->meta_db, NULL, META_DB_FILE, NULL, DB_BTREE, db_flags,
                               0644)) != 0) {
        db_fail(err, rc, "opening " META_DB_FILE);
        goto fail;
    }
    if ((rc = db_create(&s->brick_db, s->env, 0)) != 0) {
        db_fail(err, rc, "creating brick database handle");
        goto fail;
    }
    if (create) {
        const char *ps = getenv("VV_PAGE_BYTES"); /* for page-size experiments (bench/) */
        u_int32_t page = (flags & VV_STORE_LARGE_PAGES) ? 4 * BRICK_PAGE_BYTES : BRICK_PAGE_BYTES;
        s->brick_db->set_pagesize(s->brick_db, ps ? (u_int32_t)atoi(ps) : page);
    }
    rc = s->brick_db->open(s->brick_db, NULL, BRICK_DB_FILE, NULL, DB_BTREE, db_flags, 0644);
    if (rc != 0) {
        db_fail(err, rc, "opening " BRICK_DB_FILE);
        goto fail;
    }
    if (!create && meta_load(s, err) != VV_OK) {
        if (!write)
            unreadable_why(path, err);
        goto fail;
    }
    if (!create && !(flags & VV_STORE_ALONE) && vv__shards_open(s, flags, cache_bytes, err))
        goto fail;
    *out = s;
    return VV_OK;
fail:
    vv_error_prefix(err, "store %s", path);
    vv_store_close(s);
    return err ? err->code : VV_EDB;
}

void vv_store_close(vv_store *s)
{
    if (s == NULL)
        return;
    vv__shards_close(s);
    if (s->brick_fd >= 0)
        close(s->brick_fd);
    if (s->batch)
        s->batch->abort(s->batch);
    if (s->brick_db)
        s->brick_db->close(s->brick_db, 0);
    if (s->meta_db)
        s->meta_db->close(s->meta_db, 0);
    if (s->env) {
        int writer = (s->flags & (VV_STORE_RDWR | VV_STORE_CREATE)) != 0;
        if (writer) {
            s->env->log_flush(s->env, NULL);
            s->env->txn_checkpoint(s->env, 0, 0, DB_FORCE);
            /* The log files the last checkpoint no longer needs. */
            s->env->log_archive(s->env, NULL, DB_ARCH_REMOVE);
        }
        s->env->close(s->env, 0);
        if (writer && !(s->flags & VV_STORE_PRIVATE))
            env_remove(s->path, 0);
    }
    if (s->lock_fd >= 0)
        close(s->lock_fd); /* (its lock goes with it) */
    vv_store_meta_free(&s->meta);
    free(s->path);
    free(s);
}

const vv_store_meta *vv_store_meta_get(const vv_store *s)
{
    return s->have_meta ? &s->meta : NULL;
}

int vv_store_meta_put(vv_store *s, const vv_store_meta *m, vv_error *err)
{
    char *text = vv__meta_to_json(m);
    if (text == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "cannot serialise meta");
    int rc = meta_record_put(s, "meta", text, strlen(text), "writing meta", err);
    free(text);
    if (rc != VV_OK)
        return rc;
    vv_store_meta copy;
    if (vv_store_meta_copy(&copy, m) != VV_OK)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    /* A meta record without a placement is placed by its voxel sizes, as when it is read. */
    if (!copy.world.known)
        vv_transform_from_spacing(&copy.world, copy.spacing);
    vv_store_meta_free(&s->meta);
    s->meta = copy;
    s->have_meta = 1;
    return VV_OK;
}

int vv_store_txn_begin(vv_store *s, vv_error *err)
{
    if (s->batch)
        return vv_error_set(err, VV_EINVAL, 0, "a batch transaction is already open");
    /* A bulk transaction: its commit writes the pages it dirtied to the database file and
     * syncs the file, so that the log need not be flushed page by page before the pages
     * that the writer's cache evicts are written (which cost a sync of the log each). */
    int rc = s->env->txn_begin(s->env, NULL, &s->batch, DB_TXN_BULK);
    if (rc != 0) {
        s->batch = NULL;
        return db_fail(err, rc, "beginning transaction");
    }
    return VV_OK;
}

int vv_store_txn_commit(vv_store *s, vv_error *err)
{
    if (s->batch == NULL)
        return VV_OK;
    int rc = s->batch->commit(s->batch, 0);
    s->batch = NULL;
    if (rc != 0)
        return db_fail(err, rc, "committing transaction");
    return VV_OK;
}

int vv_store_checkpoint(vv_store *s, uint32_t min_log_kib, vv_error *err)
{
    int rc = s->env->txn_checkpoint(s->env, min_log_kib, 0, 0);
    if (rc != 0)
        return db_fail(err, rc, "checkpoint");
    return VV_OK;
}

int vv_store_trickle(vv_store *s, int percent, vv_error *err)
{
    int wrote = 0;
    int rc = s->env->memp_trickle(s->env, percent, &wrote);
    if (rc != 0)
        return db_fail(err, rc, "writing cache pages");
#ifdef SYNC_FILE_RANGE_WRITE
    /* The pages written go on to the disk now, in the background, instead of all at the
     * next commit's or the close's sync. */
    if (wrote > 0) {
        if (s->brick_fd < 0) {
            char f[4200];
            snprintf(f, sizeof f, "%s/" BRICK_DB_FILE, s->path);
            s->brick_fd = open(f, O_RDONLY | O_CLOEXEC);
        }
        if (s->brick_fd >= 0)
            (void)sync_file_range(s->brick_fd, 0, 0, SYNC_FILE_RANGE_WRITE);
    }
#endif
    return wrote;
}

size_t vv_store_brick_voxels(const vv_store *s)
{
    size_t side = s->meta.brick + 2 * s->meta.apron;
    return side * side * side;
}

int vv_store_record_put(vv_store *s, const vv_brick_key *k, const uint8_t *rec, size_t len,
                        vv_error *err)
{
    s = vv__store_route(s, k);
    uint8_t kb[8];
    vv_brick_key_pack(k, kb);
    DBT key = {0}, val = {0};
    key.data = kb;
    key.size = 8;
    val.data = (void *)rec;
    val.size = (u_int32_t)len;
    int rc = s->brick_db->put(s->brick_db, s->batch, &key, &val, 0);
    if (rc != 0)
        return db_fail(err, rc, "writing brick");
    return VV_OK;
}

static int channel_type(const vv_store *s, int channel, vv_type *t, vv_error *err)
{
    if (channel < 0 || channel >= VV_CH_COUNT || !s->meta.ch[channel].present)
        return vv_error_set(err, VV_ENOTFOUND, 0, "store has no %s channel",
                            vv_channel_name(channel));
    *t = s->meta.ch[channel].type;
    return VV_OK;
}

int vv_store_brick_put(vv_store *s, const vv_brick_key *k, const void *voxels, vv_error *err)
{
    vv_type t = VV_TYPE_UNKNOWN;
    int rc = channel_type(s, (int)k->channel, &t, err);
    if (rc != VV_OK)
        return rc;
    size_t n = vv_store_brick_voxels(s);
    size_t cap = vv_brick_encode_bound(n * vv_type_size(t));
    uint8_t *rec = malloc(cap);
    void *wrk = malloc(vv_brick_workmem_bytes(vv_store_brick_voxels(s) * vv_type_size(t)));
    size_t len = 0;
    vv_brick_header h;
    if (rec == NULL || wrk == NULL)
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    else
        rc = vv_brick_encode(rec, cap, &len, voxels, n, t,
                             s->meta.codec ? s->meta.codec : VV_CODEC_LZO1X1, wrk, &h, err);
    if (rc == VV_OK && (h.flags & VV_BRICK_FLAG_UNIFORM) && h.vmin == 0) {
        uint8_t kb[8];
        vv_brick_key_pack(k, kb);
        DBT key = {0};
        key.data = kb;
        key.size = 8;
        vv_store *in = vv__store_route(s, k);
        int dr = in->brick_db->del(in->brick_db, in->batch, &key, 0);
        if (dr != 0 && dr != DB_NOTFOUND)
            rc = db_fail(err, dr, "deleting brick");
    } else if (rc == VV_OK) {
        rc = vv_store_record_put(s, k, rec, len, err);
    }
    free(rec);
    free(wrk);
    return rc;
}

int vv_store_brick_get(vv_store *s, const vv_brick_key *k, void *out, size_t cap,
                       vv_brick_header *hdr, vv_error *err)
{
    vv_type t = VV_TYPE_UNKNOWN;
    int rc = channel_type(s, (int)k->channel, &t, err);
    if (rc != VV_OK)
        return rc;
    size_t raw = vv_store_brick_voxels(s) * vv_type_size(t);
    if (cap < raw)
        return vv_error_set(err, VV_EINVAL, 0, "brick buffer of %zu bytes, need %zu", cap, raw);
    uint8_t kb[8];
    vv_brick_key_pack(k, kb);
    DBT key = {0}, val = {0};
    key.data = kb;
    key.size = 8;
    val.flags = DB_DBT_MALLOC;
    vv_store *in = vv__store_route(s, k);
    rc = in->brick_db->get(in->brick_db, NULL, &key, &val, 0);
    if (rc == DB_NOTFOUND) {
        memset(out, 0, raw);
        if (hdr) {
            memset(hdr, 0, sizeof *hdr);
            hdr->type = t;
            hdr->raw_bytes = (uint32_t)raw;
            hdr->state = VV_BRICK_ABSENT;
        }
        return VV_OK;
    }
    if (rc != 0) {
        free(val.data); /* Berkeley DB may have allocated it before failing */
        return db_fail(err, rc, "reading brick");
    }
    vv_brick_header h;
    rc = vv_brick_decode(val.data, val.size, out, cap, &h, err);
    free(val.data);
    if (rc == VV_OK && (h.type != t || h.raw_bytes != raw))
        rc = vv_error_set(err, VV_ECORRUPT, 0, "brick holds %u bytes of %s, expected %zu of %s",
                          h.raw_bytes, vv_type_name(h.type), raw, vv_type_name(t));
    if (rc != VV_OK) {
        vv_error_prefix(err, "%s level %u brick (%u,%u,%u)", vv_channel_name((int)k->channel),
                        k->level, k->x, k->y, k->z);
        return rc;
    }
    if (hdr)
        *hdr = h;
    return VV_OK;
}

int vv_store_flush(vv_store *s, vv_error *err)
{
    for (int k = 0; k < s->nshards; k++)
        if (vv_store_flush(s->shard[k], err) != VV_OK)
            return err->code;
    int rc = s->brick_db->sync(s->brick_db, 0);
    if (rc != 0)
        return db_fail(err, rc, "writing bricks.db");
    if ((rc = s->meta_db->sync(s->meta_db, 0)) != 0)
        return db_fail(err, rc, "writing meta.db");
    if ((rc = s->env->log_flush(s->env, NULL)) != 0)
        return db_fail(err, rc, "writing the log");
    return VV_OK;
}

int vv_store_record_get(vv_store *s, const vv_brick_key *k, uint8_t **rec, size_t *len,
                        vv_error *err)
{
    uint8_t kb[8];
    vv_brick_key_pack(k, kb);
    DBT key = {0}, val = {0};
    key.data = kb;
    key.size = 8;
    val.flags = DB_DBT_MALLOC;
    *rec = NULL;
    *len = 0;
    vv_store *in = vv__store_route(s, k);
    int rc = in->brick_db->get(in->brick_db, in->batch, &key, &val, 0);
    if (rc == DB_NOTFOUND)
        return vv_error_set(err, VV_ENOTFOUND, 0, "%s level %u brick (%u,%u,%u): no record",
                            vv_channel_name((int)k->channel), k->level, k->x, k->y, k->z);
    if (rc != 0) {
        free(val.data);
        return db_fail(err, rc, "reading a brick record");
    }
    *rec = val.data;
    *len = val.size;
    return VV_OK;
}

/* A cursor over one store's records of a key range, for the walk below. */
typedef struct walk {
    DBC *cur;
    uint8_t key[8];
    DBT k, v;
    int rc; /* 0 while the cursor holds a record of the range */
} walk;

static void walk_step(walk *w, const uint8_t hi[8], u_int32_t how)
{
    w->rc = w->cur->get(w->cur, &w->k, &w->v, how);
    if (w->rc == 0 && (w->k.size != 8 || memcmp(w->key, hi, 8) > 0))
        w->rc = DB_NOTFOUND;
}

int vv_store_range_iter(vv_store *s, int channel, int level, uint64_t morton_lo,
                        uint64_t morton_hi, vv_store_record_fn fn, void *ctx, vv_error *err)
{
    /* Every store that may hold the level's records (a sharded store's shards below its
     * shard level), merged in key order. */
    int n = s->nshards && level < s->shard_level ? s->nshards + 1 : 1;
    walk *w = calloc((size_t)n, sizeof *w);
    if (w == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    const uint64_t top = (1ull << 48) - 1;
    uint64_t base = (uint64_t)(channel & 255) << 56 | (uint64_t)(level & 255) << 48;
    uint8_t khi[8];
    vv_be64_put(khi, base | (morton_hi < top ? morton_hi : top));
    int out = VV_OK;
    for (int i = 0; i < n && out == VV_OK; i++) {
        vv_store *in = i ? s->shard[i - 1] : s;
        int rc = in->brick_db->cursor(in->brick_db, NULL, &w[i].cur, 0);
        if (rc != 0) {
            w[i].cur = NULL;
            out = db_fail(err, rc, "opening cursor");
            break;
        }
        vv_be64_put(w[i].key, base | (morton_lo & top));
        w[i].k.data = w[i].key;
        w[i].k.size = 8;
        w[i].k.ulen = 8;
        w[i].k.flags = DB_DBT_USERMEM;
        w[i].v.flags = DB_DBT_REALLOC;
        walk_step(&w[i], khi, DB_SET_RANGE);
    }
    while (out == VV_OK) {
        int best = -1;
        for (int i = 0; i < n; i++)
            if (w[i].rc == 0 && (best < 0 || memcmp(w[i].key, w[best].key, 8) < 0))
                best = i;
        if (best < 0)
            break;
        vv_brick_key k;
        vv_brick_key_unpack(w[best].key, &k);
        out = fn(ctx, &k, w[best].v.data, w[best].v.size);
        if (out == VV_OK)
            walk_step(&w[best], khi, DB_NEXT);
    }
    for (int i = 0; i < n; i++) {
        if (out == VV_OK && w[i].cur && w[i].rc != 0 && w[i].rc != DB_NOTFOUND)
            out = db_fail(err, w[i].rc, "walking bricks");
        free(w[i].v.data);
        if (w[i].cur)
            w[i].cur->close(w[i].cur);
    }
    free(w);
    return out;
}

int vv_store_level_iter(vv_store *s, int channel, int level, vv_store_record_fn fn, void *ctx,
                        vv_error *err)
{
    return vv_store_range_iter(s, channel, level, 0, UINT64_MAX, fn, ctx, err);
}

int vv_store_histogram_put(vv_store *s, int channel, const uint64_t *bins, size_t n,
                           vv_error *err)
{
    uint8_t *buf = malloc(n * 8);
    if (buf == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (size_t i = 0; i < n; i++)
        vv_be64_put(buf + 8 * i, bins[i]);
    char name[32];
    snprintf(name, sizeof name, "hist:%s", vv_channel_name(channel));
    int rc = meta_record_put(s, name, buf, n * 8, "writing histogram", err);
    free(buf);
    return rc;
}

int vv_store_histogram_get(vv_store *s, int channel, uint64_t *bins, size_t n, vv_error *err)
{
    char name[32];
    snprintf(name, sizeof name, "hist:%s", vv_channel_name(channel));
    DBT val;
    int rc = meta_record_get(s, name, &val, "histogram", err);
    if (rc != VV_OK)
        return rc;
    memset(bins, 0, n * sizeof *bins);
    size_t have = val.size / 8;
    for (size_t i = 0; i < n && i < have; i++)
        bins[i] = vv_be64_get((const uint8_t *)val.data + 8 * i);
    free(val.data);
    return VV_OK;
}

static void nodes_key(char *name, size_t cap, int channel, int level)
{
    snprintf(name, cap, "nodes:%s:%d", vv_channel_name(channel), level);
}

int vv_store_nodes_put(vv_store *s, int channel, int level, const vv_node_info *nodes, size_t n,
                       vv_error *err)
{
    uint8_t *buf = malloc(n * 9 + 1);
    if (buf == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (size_t i = 0; i < n; i++) {
        buf[9 * i] = nodes[i].state;
        vv_be32_put(buf + 9 * i + 1, nodes[i].vmin);
        vv_be32_put(buf + 9 * i + 5, nodes[i].vmax);
    }
    char name[64];
    nodes_key(name, sizeof name, channel, level);
    int rc = meta_record_put(s, name, buf, n * 9, "writing node index", err);
    free(buf);
    return rc;
}

int vv_store_nodes_get(vv_store *s, int channel, int level, vv_node_info *out, size_t n,
                       vv_error *err)
{
    char name[64];
    nodes_key(name, sizeof name, channel, level);
    DBT val;
    int rc = meta_record_get(s, name, &val, "node index", err);
    if (rc != VV_OK)
        return rc;
    int out_rc = VV_OK;
    if (val.size != n * 9) {
        out_rc = vv_error_set(err, VV_ECORRUPT, 0,
                              "node index of %s level %d has %u bytes, expected %zu",
                              vv_channel_name(channel), level, val.size, n * 9);
    } else {
        const uint8_t *b = val.data;
        for (size_t i = 0; i < n; i++) {
            out[i].state = b[9 * i];
            out[i].vmin = vv_be32_get(b + 9 * i + 1);
            out[i].vmax = vv_be32_get(b + 9 * i + 5);
            if (out[i].state < VV_BRICK_STORED || out[i].state > VV_BRICK_ABSENT ||
                out[i].vmin > out[i].vmax) {
                out_rc = vv_error_set(err, VV_ECORRUPT, 0, "node index of %s level %d entry "
                                      "%zu is invalid", vv_channel_name(channel), level, i);
                break;
            }
        }
    }
    free(val.data);
    return out_rc;
}
