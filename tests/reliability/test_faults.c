/* Faults injected on purpose: bytes flipped inside brick records and a truncated brick
 * database. verify finds every one, readers report an error for that brick and never
 * crash, and the renderer draws the nearest good ancestor. */
#include "../vv_test.h"

#include <dirent.h>
#include <fcntl.h>
#include <math.h>
#include <unistd.h>

#include "vv_analysis.h"
#include "vv_datasets.h"
#include "vv_preprocess.h"
#include "vv_render.h"

static int make_store(const char *name, uint64_t n, uint32_t B, char *out, size_t cap,
                      vv_error *e)
{
    char prefix[4200], in[4300], lab[4300];
    snprintf(prefix, sizeof prefix, "%s", vv_test_path(name));
    vv_phantom_desc pd = {.dims = {n, n, n}, .seed = 3, .prefix = prefix, .quiet = 1};
    int rc = vv_phantom_write(&pd, e);
    if (rc != VV_OK)
        return rc;
    snprintf(in, sizeof in, "%s.nhdr", prefix);
    snprintf(lab, sizeof lab, "%s-labels.nhdr", prefix);
    snprintf(out, cap, "%s.vv", prefix);
    vv_ingest_desc d = {0};
    d.scalar.path = in;
    d.labels.path = lab;
    d.out = out;
    d.brick = B;
    d.quiet = 1;
    d.threads = 2;
    vv_ingest_report rep;
    return vv_ingest_run(&d, &rep, e);
}

/* Drops the environment's shared regions, so that the next open reads the files afresh
 * (as a new process on a rebooted machine would). */
static void drop_regions(const char *store)
{
    DIR *d = opendir(store);
    REQUIRE(d != NULL);
    for (struct dirent *e; (e = readdir(d));)
        if (strncmp(e->d_name, "__db.", 5) == 0) {
            char p[4400];
            snprintf(p, sizeof p, "%s/%s", store, e->d_name);
            unlink(p);
        }
    closedir(d);
}

static uint8_t *read_all(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return NULL;
    fseek(f, 0, SEEK_END);
    *n = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *b = malloc(*n);
    if (b && fread(b, 1, *n, f) != *n) {
        free(b);
        b = NULL;
    }
    fclose(f);
    return b;
}

/* A brick to damage: its key and the first bytes of its record. */
typedef struct target {
    vv_brick_key key;
    uint8_t head[48];
    int picked;
} target;

typedef struct picker {
    target *t;
    int want, have;
    uint32_t every, seen;
} picker;

static int pick(void *ctx, const vv_brick_key *k, const uint8_t *rec, size_t len)
{
    picker *p = ctx;
    /* Stored records with a payload, spread over the level. */
    if (len < 64 || p->have >= p->want || p->seen++ % p->every != 0)
        return VV_OK;
    target *t = &p->t[p->have++];
    t->key = *k;
    memcpy(t->head, rec, sizeof t->head);
    t->picked = 1;
    return VV_OK;
}

static int verify_mentions(const char *faults, const vv_brick_key *k)
{
    char want[128];
    snprintf(want, sizeof want, "%s level %u brick (%u,%u,%u)", vv_channel_name((int)k->channel),
             k->level, k->x, k->y, k->z);
    return strstr(faults, want) != NULL;
}

typedef struct sink {
    char text[65536];
    size_t n;
} sink;

static void collect(void *ctx, const char *msg)
{
    sink *s = ctx;
    int w = snprintf(s->text + s->n, sizeof s->text - s->n, "%s\n", msg);
    if (w > 0 && s->n + (size_t)w < sizeof s->text)
        s->n += (size_t)w;
}

static void flipped_bytes(void)
{
    char store[4400];
    vv_error e = {0};
    REQUIRE_OK(make_store("fb", 64, 16, store, sizeof store, &e), &e);
    /* Pick 4 scalar bricks at level 0, 2 at level 1 and 2 label bricks at level 0. */
    target t[8] = {0};
    vv_store *s;
    REQUIRE_OK(vv_store_open(&s, store, VV_STORE_RDONLY, 0, &e), &e);
    picker p0 = {t, 4, 0, 7, 0}, p1 = {t + 4, 2, 0, 3, 0}, p2 = {t + 6, 2, 0, 5, 0};
    REQUIRE_OK(vv_store_level_iter(s, VV_CH_SCALAR, 0, pick, &p0, &e), &e);
    REQUIRE_OK(vv_store_level_iter(s, VV_CH_SCALAR, 1, pick, &p1, &e), &e);
    REQUIRE_OK(vv_store_level_iter(s, VV_CH_LABEL, 0, pick, &p2, &e), &e);
    vv_store_close(s);
    REQUIRE(p0.have == 4 && p1.have == 2 && p2.have == 2);
    /* Flip one byte in each: even targets in the header (the header CRC catches it), odd
     * ones in the payload (only the payload CRC or the decoder catches it). */
    char db[4500];
    snprintf(db, sizeof db, "%s/bricks.db", store);
    size_t n;
    uint8_t *file = read_all(db, &n);
    REQUIRE(file != NULL);
    for (int i = 0; i < 8; i++) {
        /* Every copy: free pages may still hold an earlier one. */
        int copies = 0;
        for (uint8_t *at = file; (at = memmem(at, n - (size_t)(at - file), t[i].head, 32));) {
            size_t off = (size_t)(at - file) + (i % 2 == 0 ? 9 : 40);
            file[off] ^= 0x5a;
            copies++;
            at += 32;
        }
        CHECK(copies >= 1);
    }
    FILE *f = fopen(db, "r+b");
    REQUIRE(f != NULL);
    REQUIRE(fwrite(file, 1, n, f) == n);
    fclose(f);
    free(file);
    drop_regions(store);

    REQUIRE_OK(vv_store_open(&s, store, VV_STORE_RDONLY, 0, &e), &e);
    /* verify: the shallow walk finds the header faults, the deep one all eight. */
    static sink shallow, deep;
    vv_verify_report rep;
    REQUIRE_OK(vv_store_verify(s, 0, collect, &shallow, &rep, &e), &e);
    for (int i = 0; i < 8; i += 2)
        CHECK(verify_mentions(shallow.text, &t[i].key));
    REQUIRE_OK(vv_store_verify(s, 1, collect, &deep, &rep, &e), &e);
    fprintf(stderr, "deep verify: %llu faults in %llu records:\n%s",
            (unsigned long long)rep.faults, (unsigned long long)rep.records, deep.text);
    CHECK_EQ(rep.faults, 8);
    for (int i = 0; i < 8; i++)
        CHECK(verify_mentions(deep.text, &t[i].key));
    /* Readers: an error for that brick, never a crash. */
    size_t cap = vv_store_brick_voxels(s) * 2;
    void *buf = malloc(cap);
    for (int i = 0; i < 8; i++) {
        vv_error be = {0};
        int rc = vv_store_brick_get(s, &t[i].key, buf, cap, NULL, &be);
        CHECK(rc == VV_ECORRUPT || rc == VV_ECODEC);
        CHECK(strstr(be.msg, "brick") != NULL);
    }
    free(buf);
    /* stats refuses with the brick named. */
    vv_stats_desc sd;
    vv_stats_desc_default(&sd);
    vv_stats_result sr;
    vv_error se = {0};
    CHECK(vv_stats_compute(s, &sd, &sr, &se) != VV_OK);
    CHECK(strstr(se.msg, "brick") != NULL);
    /* The renderer converges with the bad level-0 bricks drawn from their ancestors, and
     * reads each of them only once. */
    vv_tf *tf;
    REQUIRE_OK(vv_tf_preset(&tf, "ct-bone", vv_store_meta_get(s), NULL, &e), &e);
    vv_world w;
    vv_world_single(&w, s, tf);
    double lo[3], hi[3];
    vv_world_volume_box(&w, 0, lo, hi);
    vv_view v = {.width = 64, .height = 64, .fov_deg = 30};
    vv_view_orbit(&v, lo, hi, 30, 20, 1.8);
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1};
    REQUIRE_OK(vv_renderer_create(&r, &w, &rd, &e), &e);
    vv_render_settings rs;
    vv_render_settings_default(&rs);
    rs.pixel_error = 0;
    vv_image img;
    vv_frame_stats st;
    /* The library prints nothing: stderr goes to a file that must stay empty. */
    char quiet_path[4300];
    snprintf(quiet_path, sizeof quiet_path, "%s", vv_test_path("stderr.txt"));
    fflush(stderr);
    int saved = dup(2);
    FILE *qf = fopen(quiet_path, "w");
    REQUIRE(saved >= 0 && qf != NULL);
    dup2(fileno(qf), 2);
    double t0 = vv_now();
    int crc = vv_renderer_converge(r, &v, &rs, 60, &img, &st, &e);
    double secs = vv_now() - t0;
    /* One message per bad brick drawn (scalar ones only: labels are not rendered here),
     * never repeated by the second convergence. */
    vv_error msgs[16];
    int nmsg = vv_renderer_failures(r, msgs, 16);
    int failed1 = st.failed, converged1 = st.converged, holes1 = st.holes;
    uint64_t loads = vv_renderer_loads(r);
    vv_image img2 = {0};
    int crc2 = vv_renderer_converge(r, &v, &rs, 60, &img2, &st, &e);
    vv_error again[16];
    int nagain = vv_renderer_failures(r, again, 16);
    fflush(stderr);
    dup2(saved, 2);
    close(saved);
    fclose(qf);
    fprintf(stderr, "render: converged %d, %d failed bricks, %d holes, %.1f s\n", converged1,
            failed1, holes1, secs);
    REQUIRE_OK(crc, &e);
    REQUIRE_OK(crc2, &e);
    vv_image_free(&img2);
    CHECK(converged1);
    CHECK(failed1 >= 1);
    CHECK_EQ(holes1, 0);
    CHECK(secs < 30);
    CHECK_EQ(vv_renderer_loads(r), loads);
    for (int i = 0; i < nmsg; i++)
        fprintf(stderr, "renderer failure: %s\n", msgs[i].msg);
    CHECK(nmsg >= failed1 && nmsg <= 6);
    CHECK_EQ(nagain, 0);
    for (int i = 0; i < 6; i++) {
        char want[128];
        snprintf(want, sizeof want, "scalar level %u brick (%u,%u,%u)", t[i].key.level,
                 t[i].key.x, t[i].key.y, t[i].key.z);
        int seen = 0;
        for (int k = 0; k < nmsg; k++)
            seen += strstr(msgs[k].msg, want) != NULL && strstr(msgs[k].msg, vv_store_path(s)) != NULL;
        CHECK(seen <= 1); /* at most once, naming the store */
    }
    size_t qn;
    char *quiet = (char *)read_all(quiet_path, &qn);
    REQUIRE(quiet != NULL);
    CHECK_EQ(qn, 0);
    free(quiet);
    double lit = 0;
    for (size_t i = 0; i < (size_t)64 * 64; i++)
        lit += img.rgba[4 * i + 3];
    CHECK(lit > 100); /* the volume is drawn, not a blank image */
    vv_image_free(&img);
    vv_renderer_destroy(r);
    vv_tf_destroy(tf);
    vv_store_close(s);
}

/* Cut to 60 % of its size: at a page boundary (opens; the walk and reads fail cleanly) and
 * in the middle of a page (refused at open with one message naming the store). */
static void truncated_db(void)
{
    for (int mid_page = 0; mid_page < 2; mid_page++) {
        char store[4400];
        vv_error e = {0};
        REQUIRE_OK(make_store(mid_page ? "tm" : "tp", 64, 16, store, sizeof store, &e), &e);
        char db[4500];
        snprintf(db, sizeof db, "%s/bricks.db", store);
        struct stat sb;
        REQUIRE(stat(db, &sb) == 0);
        off_t cut = sb.st_size * 6 / 10 / 4096 * 4096 + (mid_page ? 1000 : 0);
        REQUIRE(truncate(db, cut) == 0);
        drop_regions(store);
        vv_store *s;
        int rc = vv_store_open(&s, store, VV_STORE_RDONLY, 0, &e);
        if (rc != VV_OK) {
            fprintf(stderr, "open refused: %s\n", e.msg);
            CHECK(mid_page); /* whole pages open: their faults are found by the walk */
            CHECK(strstr(e.msg, store) != NULL);
            CHECK(strchr(e.msg, '\n') == NULL);
            continue;
        }
        CHECK(!mid_page); /* a partial page is refused at open */
        if (mid_page) {
            vv_store_close(s);
            continue;
        }
        static sink out;
        out.n = 0;
        vv_verify_report rep;
        REQUIRE_OK(vv_store_verify(s, 1, collect, &out, &rep, &e), &e);
        fprintf(stderr, "truncated: %llu faults, %llu records walked; first faults:\n%.600s\n",
                (unsigned long long)rep.faults, (unsigned long long)rep.records, out.text);
        CHECK(rep.faults > 0);
        /* Reading every level-0 brick either works or fails cleanly. */
        const vv_store_meta *m = vv_store_meta_get(s);
        const uint32_t *g = m->ch[VV_CH_SCALAR].level[0].grid;
        size_t cap = vv_store_brick_voxels(s) * 2, bad = 0;
        void *buf = malloc(cap);
        for (uint32_t z = 0; z < g[2]; z++)
            for (uint32_t y = 0; y < g[1]; y++)
                for (uint32_t x = 0; x < g[0]; x++) {
                    vv_brick_key k = {VV_CH_SCALAR, 0, x, y, z};
                    vv_error be = {0};
                    if (vv_store_brick_get(s, &k, buf, cap, NULL, &be) != VV_OK) {
                        bad++;
                        CHECK(be.msg[0] != '\0');
                    }
                }
        fprintf(stderr, "truncated: %zu of %u level-0 bricks unreadable\n", bad,
                g[0] * g[1] * g[2]);
        free(buf);
        vv_stats_desc sd;
        vv_stats_desc_default(&sd);
        vv_stats_result sr;
        vv_error se = {0};
        if (vv_stats_compute(s, &sd, &sr, &se) == VV_OK)
            vv_stats_result_free(&sr);
        else
            CHECK(se.msg[0] != '\0');
        vv_store_close(s);
    }
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"flipped_bytes", flipped_bytes},
        {"truncated_db", truncated_db},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
