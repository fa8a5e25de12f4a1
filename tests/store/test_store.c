/* store/: records, keys, bit-exact brick round trips, absent and uniform bricks, cursors,
 * meta and histograms, region reads. */
#include "../vv_test.h"
#include "vv_store.h"

static void fill_noise(void *buf, size_t n, vv_type t, uint64_t seed, uint32_t range)
{
    uint64_t s = seed;
    for (size_t i = 0; i < n; i++) {
        uint32_t v = 1000 + (uint32_t)(i % 7) * 3 + vv_test_rand(&s) % range;
        if (t == VV_TYPE_U8)
            ((uint8_t *)buf)[i] = (uint8_t)v;
        else if (t == VV_TYPE_U16)
            ((uint16_t *)buf)[i] = (uint16_t)v;
        else
            ((uint32_t *)buf)[i] = v * 77777u;
    }
}

/* The codec the record cases encode with (each runs once per codec). */
static vv_codec codec = VV_CODEC_LZO1X1;
static const vv_codec codecs[] = {VV_CODEC_LZO1X1, VV_CODEC_LZ4, VV_CODEC_ZSTD};

/* Encodes n voxels and decodes them again into back: bit-exact, CRC and size kept, the
 * codec named in the header (or none, for a raw payload); *state (may be NULL) receives
 * the decoded brick's state. */
static void encode_decode(const void *vox, void *back, size_t n, vv_type t, uint8_t *rec,
                          void *wrk, size_t *len, vv_brick_header *h, int *state)
{
    size_t raw = n * vv_type_size(t);
    vv_brick_header h2;
    vv_error e = {0};
    REQUIRE_OK(vv_brick_encode(rec, vv_brick_encode_bound(raw), len, vox, n, t, codec, wrk, h,
                               &e),
               &e);
    CHECK(*len <= vv_brick_encode_bound(raw));
    CHECK(h->codec == codec || h->codec == VV_CODEC_NONE);
    CHECK(h->codec == VV_CODEC_NONE || *len < VV_BRICK_HEADER_BYTES + raw);
    memset(back, 0xAB, raw);
    REQUIRE_OK(vv_brick_decode(rec, *len, back, raw, &h2, &e), &e);
    CHECK(memcmp(vox, back, raw) == 0);
    CHECK_EQ(h2.crc, vv_crc32c(0, vox, raw));
    CHECK_EQ(h2.raw_bytes, raw);
    if (state)
        *state = (int)h2.state;
}

static void record_roundtrip_codec(void)
{
    const vv_type types[] = {VV_TYPE_U8, VV_TYPE_U16, VV_TYPE_U32};
    const size_t n = 34 * 34 * 34;
    for (int ti = 0; ti < 3; ti++) {
        vv_type t = types[ti];
        size_t raw = n * vv_type_size(t);
        uint8_t *vox = malloc(raw), *back = malloc(raw), *rec = malloc(vv_brick_encode_bound(raw));
        void *wrk = malloc(vv_brick_workmem_bytes(raw));
        for (uint32_t range = 1; range <= 65536; range *= 16) {
            fill_noise(vox, n, t, range, range);
            size_t len = 0;
            vv_brick_header h;
            int state = -1;
            encode_decode(vox, back, n, t, rec, wrk, &len, &h, &state);
            CHECK(state == VV_BRICK_STORED);
            /* Flipping any single payload or header byte is detected. */
            for (size_t at = 0; at < len; at += len / 13 + 1) {
                rec[at] ^= 0x5a;
                vv_error e2 = {0};
                int rc = vv_brick_decode(rec, len, back, raw, NULL, &e2);
                CHECK(rc == VV_ECORRUPT);
                CHECK(e2.msg[0] != '\0');
                rec[at] ^= 0x5a;
            }
            /* Truncation is detected. */
            vv_error e3 = {0};
            CHECK(vv_brick_decode(rec, len > 40 ? len - 7 : 10, back, raw, NULL, &e3) ==
                  VV_ECORRUPT);
        }
        /* A uniform brick is header only. */
        memset(vox, 0, raw);
        if (t == VV_TYPE_U8)
            memset(vox, 9, raw);
        else if (t == VV_TYPE_U16)
            for (size_t i = 0; i < n; i++)
                ((uint16_t *)vox)[i] = 4242;
        else
            for (size_t i = 0; i < n; i++)
                ((uint32_t *)vox)[i] = 0xdeadbeef;
        size_t len;
        vv_brick_header h;
        vv_error e = {0};
        REQUIRE_OK(vv_brick_encode(rec, vv_brick_encode_bound(raw), &len, vox, n, t, codec, wrk,
                                   &h, &e),
                   &e);
        CHECK_EQ(len, VV_BRICK_HEADER_BYTES);
        CHECK(h.flags & VV_BRICK_FLAG_UNIFORM);
        memset(back, 0, raw);
        REQUIRE_OK(vv_brick_decode(rec, len, back, raw, &h, &e), &e);
        CHECK(memcmp(vox, back, raw) == 0);
        CHECK(h.state == VV_BRICK_UNIFORM);
        free(vox);
        free(back);
        free(rec);
        free(wrk);
    }
}

/* Every record case with every codec. */
static void record_roundtrip(void)
{
    for (size_t c = 0; c < sizeof codecs / sizeof codecs[0]; c++) {
        codec = codecs[c];
        record_roundtrip_codec();
    }
    codec = VV_CODEC_LZO1X1;
}

/* Planar prediction: smooth data shrinks, extreme residuals (0 next to the maximum) and
 * every edge of the cube round trip, a count that is not a cube is not predicted. */
static void record_predict_codec(void)
{
    const size_t edge = 34, n = edge * edge * edge;
    for (int ti = 0; ti < 2; ti++) {
        vv_type t = ti ? VV_TYPE_U16 : VV_TYPE_U8;
        size_t ts = vv_type_size(t), raw = n * ts;
        uint32_t max = ti ? 65535 : 255;
        uint8_t *vox = malloc(raw), *back = malloc(raw), *rec = malloc(vv_brick_encode_bound(raw));
        void *wrk = malloc(vv_brick_workmem_bytes(raw));
        uint64_t seed = 7;
        for (int pattern = 0; pattern < 3; pattern++) {
            for (size_t i = 0; i < n; i++) {
                size_t x = i % edge, y = i / edge % edge, z = i / (edge * edge);
                uint32_t v = pattern == 0   ? (uint32_t)(x * 3 + y * 2 + z) % (max + 1)
                             : pattern == 1 ? ((x + y + z) & 1 ? max : 0)
                                            : vv_test_rand(&seed) % (max + 1);
                if (ts == 1)
                    vox[i] = (uint8_t)v;
                else
                    ((uint16_t *)vox)[i] = (uint16_t)v;
            }
            size_t len = 0;
            vv_brick_header h;
            encode_decode(vox, back, n, t, rec, wrk, &len, &h, NULL);
            if (pattern < 2) { /* compressible: predicted, and a ramp to almost nothing */
                CHECK(h.flags & VV_BRICK_FLAG_PREDICT);
                CHECK(!!(h.flags & VV_BRICK_FLAG_SHUFFLE) == (ts == 2));
            }
            if (pattern == 0)
                CHECK(len < raw / 20);
        }
        /* 1000 voxels are a cube (predicted), 999 are not (shuffled only, or plain). */
        for (size_t m = 999; m <= 1000; m++) {
            for (size_t i = 0; i < m; i++)
                if (ts == 1)
                    vox[i] = (uint8_t)(i / 7);
                else
                    ((uint16_t *)vox)[i] = (uint16_t)(i * 5);
            size_t len = 0;
            vv_brick_header h;
            encode_decode(vox, back, m, t, rec, wrk, &len, &h, NULL);
            CHECK(!!(h.flags & VV_BRICK_FLAG_PREDICT) == (m == 1000));
        }
        free(vox);
        free(back);
        free(rec);
        free(wrk);
    }
}


static void record_predict(void)
{
    for (size_t c = 0; c < sizeof codecs / sizeof codecs[0]; c++) {
        codec = codecs[c];
        record_predict_codec();
    }
    codec = VV_CODEC_LZO1X1;
}

static void key_order(void)
{
    /* Packed keys sort by channel, then level, then Morton code. */
    vv_brick_key a = {0, 0, 65535, 65535, 65535}, b = {0, 1, 0, 0, 0}, c = {1, 0, 0, 0, 0},
                 d = {0, 0, 1, 0, 0}, e = {0, 0, 0, 1, 0};
    uint8_t ka[8], kb[8], kc[8], kd[8], ke[8];
    vv_brick_key_pack(&a, ka);
    vv_brick_key_pack(&b, kb);
    vv_brick_key_pack(&c, kc);
    vv_brick_key_pack(&d, kd);
    vv_brick_key_pack(&e, ke);
    CHECK(memcmp(ka, kb, 8) < 0);
    CHECK(memcmp(kb, kc, 8) < 0);
    CHECK(memcmp(kd, ke, 8) < 0);
    CHECK(ka[0] == 0 && ka[1] == 0 && kb[1] == 1 && kc[0] == 1);
    vv_brick_key u;
    vv_brick_key_unpack(ka, &u);
    CHECK(u.x == 65535 && u.y == 65535 && u.z == 65535 && u.level == 0 && u.channel == 0);
    vv_brick_key f = {3, 17, 123, 4567, 89};
    uint8_t kf[8];
    vv_brick_key_pack(&f, kf);
    vv_brick_key_unpack(kf, &u);
    CHECK(u.channel == 3 && u.level == 17 && u.x == 123 && u.y == 4567 && u.z == 89);
}

static vv_store_meta small_meta(void)
{
    vv_store_meta m = {0};
    m.format_version = VV_STORE_FORMAT_VERSION;
    m.dims[0] = 40;
    m.dims[1] = 20;
    m.dims[2] = 9;
    m.spacing[0] = 0.5;
    m.spacing[1] = 0.5;
    m.spacing[2] = 2.0;
    snprintf(m.unit, sizeof m.unit, "mm");
    m.brick = 8;
    m.apron = 1;
    m.levels = vv_store_levels_for(m.dims, m.brick);
    snprintf(m.state, sizeof m.state, "complete");
    m.complete = 1;
    m.ch[VV_CH_SCALAR].present = 1;
    m.ch[VV_CH_SCALAR].type = VV_TYPE_U16;
    m.ch[VV_CH_SCALAR].source_type = VV_TYPE_I16;
    m.ch[VV_CH_SCALAR].levels = m.levels;
    m.ch[VV_CH_SCALAR].scale = 1.0;
    m.ch[VV_CH_SCALAR].offset = -1024.0;
    m.ch[VV_CH_LABEL].present = 1;
    m.ch[VV_CH_LABEL].type = VV_TYPE_U8;
    m.ch[VV_CH_LABEL].source_type = VV_TYPE_U8;
    m.ch[VV_CH_LABEL].levels = m.levels;
    vv_store_meta_layout(&m);
    return m;
}

static void store_roundtrip(void)
{
    vv_error e = {0};
    vv_store *s;
    const char *path = vv_test_path("a.vv");
    REQUIRE_OK(vv_store_open(&s, path, VV_STORE_CREATE, 0, &e), &e);
    vv_store_meta m = small_meta();
    m.label_count = 2;
    vv_label labels[2] = {{1, "liver", {200, 10, 20}, 1}, {65535, "max_id", {0}, 0}};
    m.labels = labels;
    REQUIRE_OK(vv_store_meta_put(s, &m, &e), &e);
    m.labels = NULL;
    size_t n = vv_store_brick_voxels(s);
    CHECK_EQ(n, 1000);
    uint16_t *vox = malloc(n * 2), *back = malloc(n * 2);
    REQUIRE_OK(vv_store_txn_begin(s, &e), &e);
    for (uint32_t z = 0; z < 2; z++)
        for (uint32_t y = 0; y < 3; y++)
            for (uint32_t x = 0; x < 5; x++) {
                fill_noise(vox, n, VV_TYPE_U16, x * 100 + y * 10 + z, 4000);
                vv_brick_key k = {VV_CH_SCALAR, 0, x, y, z};
                REQUIRE_OK(vv_store_brick_put(s, &k, vox, &e), &e);
            }
    uint8_t *lab = calloc(n, 1);
    vv_brick_key lk = {VV_CH_LABEL, 0, 1, 1, 0};
    REQUIRE_OK(vv_store_brick_put(s, &lk, lab, &e), &e); /* all zero: absent */
    memset(lab, 7, n);
    vv_brick_key lk2 = {VV_CH_LABEL, 0, 2, 1, 0};
    REQUIRE_OK(vv_store_brick_put(s, &lk2, lab, &e), &e); /* uniform 7 */
    uint64_t hist[256] = {0};
    hist[7] = 1000;
    hist[0] = 5;
    REQUIRE_OK(vv_store_histogram_put(s, VV_CH_LABEL, hist, 256, &e), &e);
    REQUIRE_OK(vv_store_txn_commit(s, &e), &e);
    vv_store_close(s);

    REQUIRE_OK(vv_store_open(&s, path, VV_STORE_RDONLY, 0, &e), &e);
    const vv_store_meta *rm = vv_store_meta_get(s);
    REQUIRE(rm != NULL);
    CHECK(rm->dims[0] == 40 && rm->dims[1] == 20 && rm->dims[2] == 9);
    CHECK(rm->spacing[2] == 2.0 && strcmp(rm->unit, "mm") == 0);
    CHECK(rm->brick == 8 && rm->apron == 1 && rm->levels == m.levels);
    CHECK(rm->ch[VV_CH_SCALAR].offset == -1024.0);
    CHECK(rm->ch[VV_CH_SCALAR].source_type == VV_TYPE_I16);
    CHECK(!rm->ch[VV_CH_GRADIENT].present);
    CHECK_EQ(rm->label_count, 2);
    const vv_label *l1 = vv_store_label_find(rm, 1), *l2 = vv_store_label_find(rm, 65535);
    REQUIRE(l1 && l2);
    CHECK(strcmp(l1->name, "liver") == 0 && l1->has_rgb && l1->rgb[0] == 200);
    CHECK(!l2->has_rgb && strcmp(l2->name, "max_id") == 0);
    for (uint32_t z = 0; z < 2; z++)
        for (uint32_t y = 0; y < 3; y++)
            for (uint32_t x = 0; x < 5; x++) {
                fill_noise(vox, n, VV_TYPE_U16, x * 100 + y * 10 + z, 4000);
                vv_brick_key k = {VV_CH_SCALAR, 0, x, y, z};
                vv_brick_header h;
                REQUIRE_OK(vv_store_brick_get(s, &k, back, n * 2, &h, &e), &e);
                CHECK(memcmp(vox, back, n * 2) == 0);
                CHECK(h.state == VV_BRICK_STORED);
            }
    vv_brick_header h;
    memset(lab, 0xff, n);
    REQUIRE_OK(vv_store_brick_get(s, &lk, lab, n, &h, &e), &e);
    CHECK(h.state == VV_BRICK_ABSENT);
    CHECK(lab[0] == 0 && lab[n - 1] == 0);
    REQUIRE_OK(vv_store_brick_get(s, &lk2, lab, n, &h, &e), &e);
    CHECK(h.state == VV_BRICK_UNIFORM && lab[0] == 7 && lab[n - 1] == 7);
    /* A buffer too small is refused, not overrun. */
    CHECK(vv_store_brick_get(s, &lk2, lab, n - 1, &h, &e) == VV_EINVAL);
    vv_error_clear(&e);
    uint64_t hb[256];
    REQUIRE_OK(vv_store_histogram_get(s, VV_CH_LABEL, hb, 256, &e), &e);
    CHECK(hb[7] == 1000 && hb[0] == 5 && hb[1] == 0);
    CHECK(vv_store_histogram_get(s, VV_CH_SCALAR, hb, 256, &e) == VV_ENOTFOUND);
    vv_store_close(s);
    free(vox);
    free(back);
    free(lab);
}

typedef struct walk {
    int count;
    uint8_t last[8];
    int ordered;
    int wrong;
} walk;

static int walk_fn(void *ctx, const vv_brick_key *k, const uint8_t *rec, size_t len)
{
    walk *w = ctx;
    uint8_t kb[8];
    vv_brick_key_pack(k, kb);
    if (w->count > 0 && memcmp(w->last, kb, 8) >= 0)
        w->ordered = 0;
    memcpy(w->last, kb, 8);
    vv_brick_header h;
    if (k->channel != VV_CH_SCALAR || k->level != 1 || vv_brick_header_parse(rec, len, &h, NULL))
        w->wrong++;
    w->count++;
    return VV_OK;
}

static void level_iteration(void)
{
    vv_error e = {0};
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, vv_test_path("b.vv"), VV_STORE_CREATE, 0, &e), &e);
    vv_store_meta m = small_meta();
    REQUIRE_OK(vv_store_meta_put(s, &m, &e), &e);
    size_t n = vv_store_brick_voxels(s);
    uint16_t *vox = malloc(n * 2);
    fill_noise(vox, n, VV_TYPE_U16, 3, 100);
    /* Levels 0, 1 and 2, written in reverse order. */
    for (int l = 2; l >= 0; l--)
        for (int z = 1; z >= 0; z--)
            for (int y = 2; y >= 0; y--)
                for (int x = 4; x >= 0; x--) {
                    vv_brick_key k = {VV_CH_SCALAR, (uint32_t)l, (uint32_t)x, (uint32_t)y,
                                      (uint32_t)z};
                    REQUIRE_OK(vv_store_brick_put(s, &k, vox, &e), &e);
                }
    walk w = {.ordered = 1};
    REQUIRE_OK(vv_store_level_iter(s, VV_CH_SCALAR, 1, walk_fn, &w, &e), &e);
    CHECK_EQ(w.count, 30);
    CHECK(w.ordered);
    CHECK_EQ(w.wrong, 0);
    walk w2 = {.ordered = 1};
    REQUIRE_OK(vv_store_level_iter(s, VV_CH_LABEL, 0, walk_fn, &w2, &e), &e);
    CHECK_EQ(w2.count, 0);
    vv_store_close(s);
    free(vox);
}

static void region_read(void)
{
    vv_error e = {0};
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, vv_test_path("c.vv"), VV_STORE_CREATE, 0, &e), &e);
    vv_store_meta m = small_meta();
    REQUIRE_OK(vv_store_meta_put(s, &m, &e), &e);
    /* Bricks whose voxels encode their own level-0 coordinates. */
    const int S = 10, B = 8, A = 1;
    uint16_t *vox = malloc(1000 * 2);
    for (uint32_t bz = 0; bz < 2; bz++)
        for (uint32_t by = 0; by < 3; by++)
            for (uint32_t bx = 0; bx < 5; bx++) {
                for (int k = 0; k < S; k++)
                    for (int j = 0; j < S; j++)
                        for (int i = 0; i < S; i++) {
                            int x = (int)bx * B + i - A, y = (int)by * B + j - A,
                                z = (int)bz * B + k - A;
                            vox[(k * S + j) * S + i] = (uint16_t)(x + 40 * y + 800 * z + 5000);
                        }
                if (bx == 4 && by == 0 && bz == 0)
                    continue; /* absent: reads as 0 */
                vv_brick_key key = {VV_CH_SCALAR, 0, bx, by, bz};
                REQUIRE_OK(vv_store_brick_put(s, &key, vox, &e), &e);
            }
    uint64_t lo[3] = {3, 2, 1}, hi[3] = {40, 19, 9};
    size_t cnt = (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
    uint16_t *out = malloc(cnt * 2);
    REQUIRE_OK(vv_store_region_read(s, VV_CH_SCALAR, 0, lo, hi, out, &e), &e);
    size_t i = 0, bad = 0;
    for (uint64_t z = lo[2]; z < hi[2]; z++)
        for (uint64_t y = lo[1]; y < hi[1]; y++)
            for (uint64_t x = lo[0]; x < hi[0]; x++, i++) {
                int absent = x >= 32 && y < 8 && z < 8;
                uint16_t want = absent ? 0 : (uint16_t)(x + 40 * y + 800 * z + 5000);
                bad += out[i] != want;
            }
    CHECK_EQ(bad, 0);
    uint64_t badhi[3] = {41, 19, 9};
    CHECK(vv_store_region_read(s, VV_CH_SCALAR, 0, lo, badhi, out, &e) == VV_EINVAL);
    vv_store_close(s);
    free(vox);
    free(out);
}

static void open_errors(void)
{
    vv_error e = {0};
    vv_store *s = NULL;
    CHECK(vv_store_open(&s, vv_test_path("missing.vv"), VV_STORE_RDONLY, 0, &e) == VV_ENOTFOUND);
    CHECK(s == NULL && strstr(e.msg, "missing.vv") != NULL);
    vv_error_clear(&e);
    REQUIRE_OK(vv_store_open(&s, vv_test_path("d.vv"), VV_STORE_CREATE, 0, &e), &e);
    vv_store_close(s);
    /* A second create is refused; a store without meta is refused on open. */
    CHECK(vv_store_open(&s, vv_test_path("d.vv"), VV_STORE_CREATE, 0, &e) == VV_EEXIST);
    vv_error_clear(&e);
    CHECK(vv_store_open(&s, vv_test_path("d.vv"), VV_STORE_RDONLY, 0, &e) == VV_EFORMAT);
    CHECK(strstr(e.msg, "meta") != NULL);
    vv_store_close(NULL); /* closing NULL is a no-op */
}

/* A sharded store built by hand: level 0 of the 5x3x2 grid in columns of 2x2 bricks owned
 * by stores 0, 0, 1, 1, 2, 2 (the layout a parallel ingest writes), level 1 in the store
 * itself. Read back as one store: every brick bit-exact through its shard, a level walk merged
 * in key order, a Morton range, a region across columns, verify walking every shard; a
 * record put into the wrong shard is found; a missing shard and a bad record are refused. */
typedef struct wrong_ctx {
    int wrong, faults;
} wrong_ctx;

static void count_wrong(void *ctx, const char *fault)
{
    wrong_ctx *w = ctx;
    w->faults++;
    w->wrong += strstr(fault, "but its column's is") != NULL && strstr(fault, "shard-2") != NULL;
}

static void brick_of(uint16_t *vox, size_t n, const vv_brick_key *k)
{
    for (size_t i = 0; i < n; i++)
        vox[i] = (uint16_t)(1 + k->level * 1000 + k->x * 100 + k->y * 10 + k->z + (i % 5));
}

static void sharded(void)
{
    vv_error e = {0};
    char main_path[4200], part[3][4300];
    snprintf(main_path, sizeof main_path, "%s", vv_test_path("sh.vv"));
    vv_store *st[3];
    vv_store_meta m = small_meta();
    REQUIRE_OK(vv_store_open(&st[0], main_path, VV_STORE_CREATE, 0, &e), &e);
    snprintf(part[0], sizeof part[0], "%s", main_path);
    for (int k = 1; k < 3; k++) {
        snprintf(part[k], sizeof part[k], "%s/shard-%d", main_path, k);
        REQUIRE_OK(vv_store_open(&st[k], part[k], VV_STORE_CREATE, 0, &e), &e);
    }
    for (int k = 0; k < 3; k++) {
        vv_store_meta mk = m;
        if (k)
            snprintf(mk.state, sizeof mk.state, "shard");
        REQUIRE_OK(vv_store_meta_put(st[k], &mk, &e), &e);
    }
    const uint16_t owner[6] = {0, 0, 1, 1, 2, 2};
    vv_shard_layout lay = {3, 1, {2, 2}, {3, 2}, owner};
    REQUIRE_OK(vv_store_shards_put(st[0], &lay, &e), &e);
    size_t n = vv_store_brick_voxels(st[0]);
    uint16_t *vox = malloc(n * 2), *back = malloc(n * 2);
    int count0 = 0;
    for (uint32_t z = 0; z < 2; z++)
        for (uint32_t y = 0; y < 3; y++)
            for (uint32_t x = 0; x < 5; x++) {
                vv_brick_key k = {VV_CH_SCALAR, 0, x, y, z};
                brick_of(vox, n, &k);
                int o = owner[(y / 2) * 3 + x / 2];
                REQUIRE_OK(vv_store_brick_put(st[o], &k, vox, &e), &e);
                count0++;
            }
    for (uint32_t y = 0; y < 2; y++)
        for (uint32_t x = 0; x < 3; x++) {
            vv_brick_key k = {VV_CH_SCALAR, 1, x, y, 0};
            brick_of(vox, n, &k);
            REQUIRE_OK(vv_store_brick_put(st[0], &k, vox, &e), &e);
        }
    for (int k = 2; k >= 0; k--)
        vv_store_close(st[k]);

    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, main_path, VV_STORE_RDONLY, 0, &e), &e);
    CHECK_EQ(vv_store_shard_count(s), 3);
    CHECK(strstr(vv_store_shard_path(s, 2), "shard-2") != NULL);
    int bad = 0;
    for (uint32_t z = 0; z < 2; z++)
        for (uint32_t y = 0; y < 3; y++)
            for (uint32_t x = 0; x < 5; x++) {
                vv_brick_key k = {VV_CH_SCALAR, 0, x, y, z};
                vv_brick_header h;
                brick_of(vox, n, &k);
                REQUIRE_OK(vv_store_brick_get(s, &k, back, n * 2, &h, &e), &e);
                bad += h.state == VV_BRICK_ABSENT || memcmp(vox, back, n * 2) != 0;
            }
    CHECK_EQ(bad, 0);
    walk w = {.ordered = 1};
    REQUIRE_OK(vv_store_level_iter(s, VV_CH_SCALAR, 1, walk_fn, &w, &e), &e);
    CHECK_EQ(w.count, 6);
    /* Level 0 merged from three stores, in key order. */
    walk w0 = {.ordered = 1};
    vv_store_level_iter(s, VV_CH_SCALAR, 0, walk_fn, &w0, &e);
    CHECK_EQ(w0.count, count0);
    CHECK(w0.ordered);
    CHECK_EQ(w0.wrong, count0); /* walk_fn counts level-0 records as not level 1 */
    /* A Morton range: bricks with codes 0..7 (x, y, z < 2). */
    walk wr = {.ordered = 1};
    vv_store_range_iter(s, VV_CH_SCALAR, 0, 0, 7, walk_fn, &wr, &e);
    CHECK_EQ(wr.count, 8);
    CHECK(wr.ordered);
    /* A region across the columns equals the bricks' own voxels. */
    uint64_t lo[3] = {0, 0, 0}, hi[3] = {40, 20, 9};
    uint16_t *reg = malloc(40 * 20 * 9 * 2);
    REQUIRE_OK(vv_store_region_read(s, VV_CH_SCALAR, 0, lo, hi, reg, &e), &e);
    size_t mism = 0;
    const int S = 10;
    for (uint64_t z = 0; z < 9; z++)
        for (uint64_t y = 0; y < 20; y++)
            for (uint64_t x = 0; x < 40; x++) {
                vv_brick_key k = {VV_CH_SCALAR, 0, (uint32_t)(x / 8), (uint32_t)(y / 8),
                                  (uint32_t)(z / 8)};
                size_t i = ((z % 8 + 1) * S + y % 8 + 1) * S + x % 8 + 1;
                uint16_t want = (uint16_t)(1 + k.x * 100 + k.y * 10 + k.z + (i % 5));
                mism += reg[(z * 20 + y) * 40 + x] != want;
            }
    CHECK_EQ(mism, 0);
    free(reg);
    vv_verify_report rep;
    wrong_ctx wc = {0, 0};
    REQUIRE_OK(vv_store_verify(s, 1, count_wrong, &wc, &rep, &e), &e);
    CHECK_EQ(rep.records, (uint64_t)count0 + 6);
    CHECK_EQ(rep.decoded, (uint64_t)count0 + 6);
    CHECK_EQ(wc.wrong, 0);
    vv_store_close(s);

    /* A record of column 0 (store 0's) put into shard 2: verify names it. */
    REQUIRE_OK(vv_store_open(&st[2], part[2], VV_STORE_RDWR, 0, &e), &e);
    vv_brick_key stray = {VV_CH_SCALAR, 0, 0, 0, 1};
    brick_of(vox, n, &stray);
    REQUIRE_OK(vv_store_brick_put(st[2], &stray, vox, &e), &e);
    vv_store_close(st[2]);
    REQUIRE_OK(vv_store_open(&s, main_path, VV_STORE_RDONLY, 0, &e), &e);
    wc = (wrong_ctx){0, 0};
    REQUIRE_OK(vv_store_verify(s, 0, count_wrong, &wc, &rep, &e), &e);
    CHECK_EQ(wc.wrong, 1);
    vv_store_close(s);

    /* A missing shard is named; a shard record that names a store past its count is refused. */
    char moved[4400];
    snprintf(moved, sizeof moved, "%s.away", part[1]);
    CHECK(rename(part[1], moved) == 0);
    CHECK(vv_store_open(&s, main_path, VV_STORE_RDONLY, 0, &e) == VV_ENOTFOUND);
    CHECK(strstr(e.msg, "shard-1") != NULL);
    vv_error_clear(&e);
    CHECK(rename(moved, part[1]) == 0);
    REQUIRE_OK(vv_store_open(&st[0], main_path, VV_STORE_RDWR, 0, &e), &e);
    const uint16_t bad_owner[6] = {0, 0, 1, 1, 2, 7};
    vv_shard_layout badlay = {3, 1, {2, 2}, {3, 2}, bad_owner};
    REQUIRE_OK(vv_store_shards_put(st[0], &badlay, &e), &e);
    vv_store_close(st[0]);
    CHECK(vv_store_open(&s, main_path, VV_STORE_RDONLY, 0, &e) == VV_EFORMAT);
    CHECK(strstr(e.msg, "shard record") != NULL);
    free(vox);
    free(back);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"record_roundtrip", record_roundtrip}, {"record_predict", record_predict},
        {"key_order", key_order},
        {"store_roundtrip", store_roundtrip},   {"level_iteration", level_iteration},
        {"region_read", region_read},           {"open_errors", open_errors},
        {"sharded", sharded},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
