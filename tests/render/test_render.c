/* render/: the GPU ray caster against the CPU reference (PSNR), ropes on the CPU, TF
 * culling by load counts, progressive refinement. Runs on whatever EGL gives (llvmpipe). */
#include "../vv_test.h"
#include "test_image.h"

#include <math.h>

#include "render_private.h"
#include "vv_datasets.h"
#include "vv_preprocess.h"
#include "vv_render.h"

#define MIN_PSNR 40.0

/* Generates the phantom at n^3 and ingests it with bricks of B (and gradients). */
static int make_store_g(const char *name, uint64_t n, uint32_t B, int gradients, vv_error *e);

static int make_store(const char *name, uint64_t n, uint32_t B, vv_error *e)
{
    return make_store_g(name, n, B, 0, e);
}

static int make_store_g(const char *name, uint64_t n, uint32_t B, int gradients, vv_error *e)
{
    char prefix[4200], out[4300];
    snprintf(prefix, sizeof prefix, "%s", vv_test_path(name));
    vv_phantom_desc pd = {.dims = {n, n, n}, .seed = 5, .prefix = prefix, .quiet = 1};
    int rc = vv_phantom_write(&pd, e);
    if (rc != VV_OK)
        return rc;
    char in[4300];
    snprintf(in, sizeof in, "%s.nhdr", prefix);
    snprintf(out, sizeof out, "%s.vv", prefix);
    vv_ingest_desc d = {0};
    d.scalar.path = in;
    d.out = out;
    d.brick = B;
    d.quiet = 1;
    d.gradients = gradients;
    vv_ingest_report rep;
    return vv_ingest_run(&d, &rep, e);
}

typedef struct fixture {
    vv_store *s;
    vv_tf *tf;
    vv_world w;
    double lo[3], hi[3];
} fixture;

static int fixture_open(fixture *f, const char *store, const char *tf, vv_error *e)
{
    memset(f, 0, sizeof *f);
    int rc = vv_store_open(&f->s, store, VV_STORE_RDONLY, 0, e);
    if (rc != VV_OK)
        return rc;
    const vv_store_meta *m = vv_store_meta_get(f->s);
    uint64_t *h = calloc(65536, sizeof *h);
    vv_store_histogram_get(f->s, VV_CH_SCALAR, h, 65536, NULL);
    rc = tf ? vv_tf_load(&f->tf, tf, m, h, e) : vv_tf_default(&f->tf, m, h, e);
    free(h);
    if (rc != VV_OK)
        return rc;
    vv_world_single(&f->w, f->s, f->tf);
    vv_world_volume_box(&f->w, 0, f->lo, f->hi);
    return VV_OK;
}

static void fixture_close(fixture *f)
{
    vv_tf_destroy(f->tf);
    vv_store_close(f->s);
}

/* Renders one view on the GPU (converged, full resolution) and with the reference. */
static double compare(fixture *f, const vv_view *v, const vv_render_settings *s,
                      const char *png)
{
    vv_error e = {0};
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1};
    if (vv_renderer_create(&r, &f->w, &rd, &e) != VV_OK) {
        fprintf(stderr, "renderer: %s\n", e.msg);
        return -1;
    }
    vv_image gpu = {0}, ref = {0};
    vv_frame_stats st;
    double psnr = -1;
    if (vv_renderer_converge(r, v, s, 60, &gpu, &st, &e) == VV_OK &&
        vv_render_reference(&ref, &f->w, v, s, &e) == VV_OK) {
        CHECK_SHOWN(&gpu);
        CHECK_SHOWN(&ref);
        psnr = vv_image_psnr(&gpu, &ref, f->w.background);
        if (!st.converged || st.finest_level != 0)
            fprintf(stderr, "not converged at level 0 (finest %d)\n", st.finest_level);
        CHECK(st.converged);
        CHECK_EQ(st.holes, 0);
        if (png) {
            char a[128], b[128];
            snprintf(a, sizeof a, "%s-gpu.png", png);
            snprintf(b, sizeof b, "%s-ref.png", png);
            vv_image_write_png(&gpu, f->w.background, vv_test_path(a), NULL);
            vv_image_write_png(&ref, f->w.background, vv_test_path(b), NULL);
        }
    } else {
        fprintf(stderr, "render: %s\n", e.msg);
    }
    vv_image_free(&gpu);
    vv_image_free(&ref);
    vv_renderer_destroy(r);
    return psnr;
}

static void views_of(const fixture *f, vv_view v[4])
{
    for (int i = 0; i < 4; i++) {
        memset(&v[i], 0, sizeof v[i]);
        v[i].width = v[i].height = 128;
        v[i].fov_deg = 30;
    }
    vv_view_orbit(&v[0], f->lo, f->hi, 30, 20, 1.8);
    vv_view_orbit(&v[1], f->lo, f->hi, 200, -35, 1.5);
    /* Inside the volume, looking along +x from near the middle. */
    for (int a = 0; a < 3; a++) {
        v[2].eye[a] = 0.5 * (f->lo[a] + f->hi[a]);
        v[2].center[a] = v[2].eye[a];
    }
    v[2].eye[0] = f->lo[0] + 0.3 * (f->hi[0] - f->lo[0]);
    v[2].center[0] = f->hi[0];
    v[2].up[2] = 1;
    v[2].fov_deg = 60;
    v[3].ortho = 1;
    vv_view_orbit(&v[3], f->lo, f->hi, 75, 10, 2.0);
}

static void psnr_modes(const char *store, const char *tf, int full)
{
    fixture f;
    vv_error e = {0};
    REQUIRE_OK(fixture_open(&f, store, tf, &e), &e);
    vv_view v[4];
    views_of(&f, v);
    const vv_store_meta *m = vv_store_meta_get(f.s);
    for (int mode = 0; mode < 4; mode++) {
        for (int k = 0; k < 4; k++) {
            if (!full && k != (mode % 4) && k != 2)
                continue; /* a real volume: every mode once, inside once */
            vv_render_settings s;
            vv_render_settings_default(&s);
            s.mode = (vv_render_mode)mode;
            s.pixel_error = 0;
            s.iso = 0.45 * (m->ch[VV_CH_SCALAR].vmin + m->ch[VV_CH_SCALAR].vmax);
            char name[64];
            snprintf(name, sizeof name, "m%d-v%d", mode, k);
            double p = compare(&f, &v[k], &s, name);
            fprintf(stderr, "mode %d view %d: PSNR %.2f dB\n", mode, k, p);
            CHECK(p >= MIN_PSNR);
        }
    }
    fixture_close(&f);
}

static void psnr_phantom(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store("ph", 80, 16, &e), &e);
    psnr_modes(vv_test_path("ph.vv"), "ct-bone", 1);
    psnr_modes(vv_test_path("ph.vv"), NULL, 0);
    /* A coloured directional light instead of the headlight. */
    fixture f;
    REQUIRE_OK(fixture_open(&f, vv_test_path("ph.vv"), "ct-bone", &e), &e);
    f.w.light_count = 1;
    f.w.lights[0] = (vv_light){.directional = 1, .vec = {1, -1, 2}, .color = {1, 0.9, 0.8},
                               .intensity = 1.2};
    vv_view v[4];
    views_of(&f, v);
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    double p = compare(&f, &v[0], &s, "light");
    fprintf(stderr, "directional light: PSNR %.2f dB\n", p);
    CHECK(p >= MIN_PSNR);
    fixture_close(&f);
    /* A store with the gradient channel: both renderers shade with it. */
    REQUIRE_OK(make_store_g("phg", 64, 16, 1, &e), &e);
    REQUIRE_OK(fixture_open(&f, vv_test_path("phg.vv"), "ct-bone", &e), &e);
    views_of(&f, v);
    for (int mode = 0; mode < 4; mode += 3) {
        s.mode = (vv_render_mode)mode;
        for (int k = 0; k < 4; k += 2) {
            p = compare(&f, &v[k], &s, "grad");
            fprintf(stderr, "gradient channel, mode %d view %d: PSNR %.2f dB\n", mode, k, p);
            CHECK(p >= MIN_PSNR);
        }
    }
    fixture_close(&f);
}

static void psnr_mricron(void)
{
    const char *path = "/usr/share/mricron/templates/ch2.nii.gz";
    vv_ingest_desc d = {0};
    d.scalar.path = path;
    d.out = vv_test_path("ch2.vv");
    d.quiet = 1;
    vv_ingest_report rep;
    vv_error e = {0};
    REQUIRE_OK(vv_ingest_run(&d, &rep, &e), &e);
    psnr_modes(d.out, "mri", 0);
}

/* ---- ropes on the CPU ------------------------------------------------------------------- */

static int add_children(vv__wsnode **nodes, int *n, int *cap, int parent)
{
    if (*n + 8 > *cap) {
        *cap *= 2;
        *nodes = realloc(*nodes, (size_t)*cap * sizeof **nodes);
    }
    int first = *n;
    *n += 8;
    vv__wsnode *p = &(*nodes)[parent];
    p->child = first;
    float h = 0.5f * p->box[3];
    for (int k = 0; k < 8; k++) {
        vv__wsnode *c = &(*nodes)[first + k];
        memset(c, 0, sizeof *c);
        c->child = -1;
        c->level = p->level - 1;
        c->box[0] = p->box[0] + (k & 1) * h;
        c->box[1] = p->box[1] + ((k >> 1) & 1) * h;
        c->box[2] = p->box[2] + ((k >> 2) & 1) * h;
        c->box[3] = h;
    }
    return first;
}

typedef struct visit {
    int seq[4096];
    float ta[4096], tb[4096];
    int n;
} visit;

static void record(void *ctx, int node, float ta, float tb)
{
    visit *v = ctx;
    if (v->n < 4096) {
        v->seq[v->n] = node;
        v->ta[v->n] = ta;
        v->tb[v->n] = tb;
        v->n++;
    }
}

static void ropes_unbalanced(void)
{
    int cap = 64, n = 1;
    vv__wsnode *nodes = calloc((size_t)cap, sizeof *nodes);
    nodes[0].child = -1;
    nodes[0].level = 8;
    nodes[0].box[3] = 256;
    for (int f = 0; f < 6; f++)
        nodes[0].rope[f] = -1;
    /* Refine towards the low corner six times, and one far child three times, so that
     * leaves of sizes 256/2 .. 256/64 meet each other across faces. */
    int at = 0;
    for (int d = 0; d < 6; d++) {
        int first = add_children(&nodes, &n, &cap, at);
        if (d == 1) {
            int far = first + 7;
            for (int e = 0; e < 3; e++)
                far = add_children(&nodes, &n, &cap, far) + 3;
        }
        at = first + (d % 2 ? 6 : 0);
    }
    vv__ropes_build(nodes);
    /* Every rope points to a node adjacent across that face, at least as large. */
    size_t bad_rope = 0;
    for (int i = 0; i < n; i++) {
        if (nodes[i].child >= 0)
            continue;
        for (int f = 0; f < 6; f++) {
            int M = nodes[i].rope[f], a = f / 2, hi = f % 2;
            const float *b = nodes[i].box;
            int border = hi ? b[a] + b[3] >= 256 : b[a] <= 0;
            if (M < 0) {
                bad_rope += !border;
                continue;
            }
            const float *mb = nodes[M].box;
            float face = hi ? b[a] + b[3] : b[a];
            float mface = hi ? mb[a] : mb[a] + mb[3];
            bad_rope += mface != face || mb[3] < b[3];
            for (int o = 0; o < 3; o++)
                if (o != a)
                    bad_rope += mb[o] > b[o] || mb[o] + mb[3] < b[o] + b[3];
        }
    }
    CHECK_EQ(bad_rope, 0);
    /* Rays: the traversal visits exactly the leaves a brute-force box test finds, in order,
     * each once. */
    uint64_t seed = 11;
    size_t bad = 0, total = 0, rays = 0;
    for (int r = 0; r < 2000; r++) {
        float o[3], u[3], len = 0;
        for (int a = 0; a < 3; a++) {
            o[a] = (float)(vv_test_rand(&seed) % 100000) / 100000.0f * 400.0f - 72.0f;
            u[a] = (float)(vv_test_rand(&seed) % 100000) / 50000.0f - 1.0f;
            len += u[a] * u[a];
        }
        len = sqrtf(len);
        for (int a = 0; a < 3; a++)
            u[a] /= len;
        visit v = {.n = 0};
        vv__ropes_traverse(nodes, o, u, 0.0f, 1e9f, record, &v);
        /* Brute force: leaves whose box the ray crosses for more than a sliver. */
        int want[4096], nw = 0;
        float wt[4096];
        for (int i = 0; i < n; i++) {
            if (nodes[i].child >= 0)
                continue;
            const float *b = nodes[i].box;
            float lo[3] = {b[0], b[1], b[2]}, hi[3] = {b[0] + b[3], b[1] + b[3], b[2] + b[3]};
            float t0, t1;
            if (vv__ray_box(o, u, lo, hi, &t0, &t1) && t1 > 0 && t1 - fmaxf(t0, 0) > 1e-2f) {
                int k = nw++;
                while (k > 0 && wt[k - 1] > t0) {
                    want[k] = want[k - 1];
                    wt[k] = wt[k - 1];
                    k--;
                }
                want[k] = i;
                wt[k] = t0;
            }
        }
        /* Compare, ignoring visited slivers (a ray grazing an edge). */
        int j = 0;
        for (int i = 0; i < v.n; i++) {
            if (v.tb[i] - v.ta[i] <= 1e-2f)
                continue;
            if (j >= nw || v.seq[i] != want[j])
                bad++;
            j++;
        }
        bad += (size_t)(j != nw);
        for (int i = 0; i + 1 < v.n; i++)
            for (int k = i + 1; k < v.n; k++)
                bad += v.seq[i] == v.seq[k];
        total += (size_t)nw;
        rays += nw > 0;
    }
    fprintf(stderr, "%zu rays crossed %zu leaves in all\n", rays, total);
    CHECK(rays > 400 && total > 1500);
    CHECK_EQ(bad, 0);
    free(nodes);
}

/* ---- loading behaviour ------------------------------------------------------------------ */

static void tf_culling(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store("tc", 128, 16, &e), &e);
    fixture f;
    /* Only bone (above 1700) is visible: bricks whose whole range lies below never load. */
    const char *json = "{\"points\": [[1700, 1, 1, 1, 0], [2200, 1, 1, 1, 0.8]]}";
    FILE *tfile = fopen(vv_test_path("bone.json"), "w");
    fputs(json, tfile);
    fclose(tfile);
    REQUIRE_OK(fixture_open(&f, vv_test_path("tc.vv"), vv_test_path("bone.json"), &e), &e);
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1};
    REQUIRE_OK(vv_renderer_create(&r, &f.w, &rd, &e), &e);
    vv_view v = {.width = 96, .height = 96, .fov_deg = 30};
    vv_view_orbit(&v, f.lo, f.hi, 20, 15, 1.8);
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    vv_image img;
    vv_frame_stats st;
    REQUIRE_OK(vv_renderer_converge(r, &v, &s, 60, &img, &st, &e), &e);
    vv_image_free(&img);
    vv__octree o;
    REQUIRE_OK(vv__octree_load(&o, f.s, VV_CH_SCALAR, &e), &e);
    int transparent = 0, loaded_transparent = 0, loaded = 0;
    const uint32_t *g = o.grid[0];
    for (uint32_t z = 0; z < g[2]; z++)
        for (uint32_t y = 0; y < g[1]; y++)
            for (uint32_t x = 0; x < g[0]; x++) {
                uint32_t id = vv__brick_id(&o, 0, x, y, z);
                int empty = vv_tf_range_empty(f.tf, o.lo[id], o.hi[id]);
                int was = vv_renderer_was_loaded(r, 0, x, y, z);
                transparent += empty;
                loaded_transparent += empty && was;
                loaded += was;
            }
    fprintf(stderr, "level 0: %d bricks transparent under the TF, %d loaded in all\n",
            transparent, loaded);
    CHECK(transparent > 50);
    CHECK(loaded > 20);
    CHECK_EQ(loaded_transparent, 0);
    /* The loader read no more bricks than the frames asked for. */
    CHECK((uint64_t)loaded <= vv_renderer_loads(r));
    vv__octree_free(&o);
    vv_renderer_destroy(r);
    fixture_close(&f);
}

static void progressive(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store("pg", 96, 8, &e), &e);
    fixture f;
    REQUIRE_OK(fixture_open(&f, vv_test_path("pg.vv"), "ct-bone", &e), &e);
    vv_renderer *r;
    vv_renderer_desc rd = {.gpu_index = -1, .top_levels = 2, .max_uploads = 16};
    REQUIRE_OK(vv_renderer_create(&r, &f.w, &rd, &e), &e);
    vv_view v = {.width = 96, .height = 96, .fov_deg = 30};
    vv_view_orbit(&v, f.lo, f.hi, 40, 25, 1.6);
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    vv_image first = {0}, last = {0}, ref = {0};
    vv_frame_stats st;
    REQUIRE_OK(vv_renderer_frame(r, &v, &s, &first, &st, &e), &e);
    /* The first frame comes before any load: coarse, and without holes. */
    CHECK_EQ(st.holes, 0);
    CHECK(st.resident < st.desired);
    CHECK(st.loads > 0);
    REQUIRE_OK(vv_render_reference(&ref, &f.w, &v, &s, &e), &e);
    CHECK_SHOWN(&first);
    CHECK_SHOWN(&ref);
    double p_first = vv_image_psnr(&first, &ref, f.w.background);
    int frames = 1;
    double prev = p_first;
    int worse = 0;
    while (frames < 200) {
        vv_image img = {0};
        REQUIRE_OK(vv_renderer_frame(r, &v, &s, &img, &st, &e), &e);
        frames++;
        CHECK_EQ(st.holes, 0);
        CHECK_EQ(st.stale_slots, 0);
        CHECK_SHOWN(&img);
        CHECK_SHOWN(&ref);
        double p = vv_image_psnr(&img, &ref, f.w.background);
        worse += p < prev - 1.0; /* refinement may wobble, never fall far */
        prev = p;
        vv_image_free(&last);
        last = img;
        if (st.converged)
            break;
        if (st.uploads == 0 && st.pending > 0)
            usleep(20000);
    }
    CHECK_SHOWN(&last);
    CHECK_SHOWN(&ref);
    double p_last = vv_image_psnr(&last, &ref, f.w.background);
    fprintf(stderr, "first frame %.2f dB, frame %d %.2f dB (converged %d)\n", p_first, frames,
            p_last, st.converged);
    CHECK(st.converged);
    CHECK(frames > 3);
    CHECK(p_first < p_last);
    CHECK(p_last >= MIN_PSNR);
    CHECK_EQ(worse, 0);
    vv_image_free(&last);
    vv_image_free(&ref);
    vv_renderer_destroy(r);
    fixture_close(&f);
    /* The same first frame from a store with the gradient channel: its leaves draw coarser
     * data, which has no stored gradients, so they shade with central differences exactly as
     * without the channel (the caster tries stored gradients alone first, and must see that
     * its rays reached coarser data and draw the frame again). */
    REQUIRE_OK(make_store_g("pgg", 96, 8, 1, &e), &e);
    REQUIRE_OK(fixture_open(&f, vv_test_path("pgg.vv"), "ct-bone", &e), &e);
    REQUIRE_OK(vv_renderer_create(&r, &f.w, &rd, &e), &e);
    vv_image firstg = {0};
    REQUIRE_OK(vv_renderer_frame(r, &v, &s, &firstg, &st, &e), &e);
    CHECK(st.resident < st.desired);
    CHECK_SHOWN(&firstg);
    CHECK_SHOWN(&first);
    double same = vv_image_psnr(&firstg, &first, f.w.background);
    fprintf(stderr, "first frame with the gradient channel against without: %.2f dB\n", same);
    CHECK(same >= 90);
    vv_image_free(&firstg);
    vv_image_free(&first);
    vv_renderer_destroy(r);
    fixture_close(&f);
}

/* A fake atlas for cut_slots: every brick of the given level and above is resident, in the
 * slot of its id, with a generation per slot. */
typedef struct fake_atlas {
    const vv__octree *o;
    int min_level;
    uint32_t gen[4096];
    int drawn;
} fake_atlas;

static vv__slot_id fake_slot_of(void *ctx, uint32_t id)
{
    fake_atlas *a = ctx;
    int level;
    uint32_t c[3];
    vv__brick_coords(a->o, id, &level, c);
    if (level < a->min_level || id >= 4096)
        return (vv__slot_id){-1, 0};
    return (vv__slot_id){(int32_t)id, a->gen[id]};
}

static uint32_t fake_slot_gen(void *ctx, int32_t slot)
{
    return ((fake_atlas *)ctx)->gen[slot];
}

static void fake_slot_drawn(void *ctx, int slot, uint32_t occ[2])
{
    (void)slot;
    ((fake_atlas *)ctx)->drawn++;
    occ[0] = occ[1] = UINT32_MAX;
}

static int fake_pinned(void *ctx, uint32_t id)
{
    fake_atlas *a = ctx;
    int level;
    uint32_t c[3];
    vv__brick_coords(a->o, id, &level, c);
    return level == a->o->levels - 1; /* the root only */
}

/* Cut selection and slots: a cut is built without slots and attached after; an upload into
 * a slot it draws makes it stale until attached again; the coarsening step found by one walk
 * (vv__cut_fit) is the one that building the cut at each step finds. */
static void cut_slots(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store("cs", 128, 16, &e), &e);
    fixture f;
    REQUIRE_OK(fixture_open(&f, vv_test_path("cs.vv"), "ct-bone", &e), &e);
    vv__octree o;
    REQUIRE_OK(vv__octree_load(&o, f.s, VV_CH_SCALAR, &e), &e);
    CHECK(o.levels >= 3);
    CHECK(o.total <= 4096);
    vv__place pl;
    vv__place_make(&pl, &f.w.volumes[0], vv_store_meta_get(f.s));
    vv_view v = {.width = 256, .height = 256, .fov_deg = 30};
    vv_view_orbit(&v, f.lo, f.hi, 30, 20, 1.4);
    fake_atlas a = {.o = &o, .min_level = 1};
    vv__cut_desc d = {.o = &o,
                      .tf = f.tf,
                      .mode = VV_MODE_DVR,
                      .pixel_error = 0,
                      .view = &v,
                      .place = &pl,
                      .slot_of = fake_slot_of,
                      .slot_gen = fake_slot_gen,
                      .slot_drawn = fake_slot_drawn,
                      .atlas_slots = {16, 16, 16},
                      .ctx = &a};
    vv__cut c = {0};
    REQUIRE_OK(vv__cut_build(&c, &d, &e), &e);
    CHECK(c.nwant > 8);
    /* Built, not attached: no leaf draws anything yet, and it is all stale. */
    int with_slot = 0;
    for (int i = 0; i < c.n; i++)
        with_slot += c.nodes[i].child < 0 && c.nodes[i].slot >= 0;
    CHECK_EQ(with_slot, 0);
    CHECK_EQ(vv__cut_stale(&c, &d), c.n);
    REQUIRE_OK(vv__cut_attach(&c, &d, &e), &e);
    CHECK_EQ(vv__cut_stale(&c, &d), 0);
    /* Level 0 is not resident: every desired leaf draws its level-1 parent. */
    CHECK_EQ(c.resident, 0);
    CHECK_EQ(c.holes, 0);
    CHECK_EQ(a.drawn, c.nwant);
    int slot = -1, users = 0;
    for (int i = 0; i < c.n; i++)
        if (c.nodes[i].child < 0 && c.nodes[i].slot >= 0 && slot < 0)
            slot = c.ref[i].slot;
    for (int i = 0; i < c.n; i++)
        users += c.ref[i].slot == slot;
    CHECK(slot >= 0);
    CHECK(users >= 1);
    a.gen[slot]++; /* an upload into it */
    CHECK_EQ(vv__cut_stale(&c, &d), users);
    /* Now level 0 too: attached again, the leaves draw their own bricks. */
    a.min_level = 0;
    REQUIRE_OK(vv__cut_attach(&c, &d, &e), &e);
    CHECK_EQ(vv__cut_stale(&c, &d), 0);
    CHECK_EQ(c.resident, c.nwant);
    /* The coarsening steps: wants by one walk against builds at each step. */
    double pe[VV__FIT_STEPS];
    pe[0] = 0;
    for (int i = 1; i < VV__FIT_STEPS; i++)
        pe[i] = pe[i - 1] > 0 ? pe[i - 1] * 1.5 : 0.5;
    int wants[VV__FIT_STEPS];
    for (int k = 0; k < VV__FIT_STEPS; k++) {
        d.pixel_error = pe[k];
        REQUIRE_OK(vv__cut_build(&c, &d, &e), &e);
        wants[k] = 0;
        for (int i = 0; i < c.nwant; i++)
            wants[k] += !fake_pinned(&a, c.want[i].brick_id);
    }
    CHECK(wants[0] > wants[VV__FIT_STEPS - 1]);
    int limits[] = {0, 1, wants[VV__FIT_STEPS - 1], wants[4], wants[2] - 1, wants[0], 100000};
    for (size_t j = 0; j < sizeof limits / sizeof limits[0]; j++) {
        int expect = VV__FIT_STEPS - 1;
        for (int k = 0; k < VV__FIT_STEPS; k++)
            if (wants[k] <= limits[j]) {
                expect = k;
                break;
            }
        CHECK_EQ(vv__cut_fit(&d, pe, VV__FIT_STEPS, limits[j], fake_pinned), expect);
        /* From a later first step, the index counts from there. */
        int from = 3, e2 = VV__FIT_STEPS - 1 - from;
        for (int k = from; k < VV__FIT_STEPS; k++)
            if (wants[k] <= limits[j]) {
                e2 = k - from;
                break;
            }
        CHECK_EQ(vv__cut_fit(&d, pe + from, VV__FIT_STEPS - from, limits[j], fake_pinned), e2);
    }
    fprintf(stderr, "wants by step: %d %d %d %d ... %d\n", wants[0], wants[1], wants[2],
            wants[3], wants[VV__FIT_STEPS - 1]);
    vv__cut_free(&c);
    vv__octree_free(&o);
    fixture_close(&f);
}

static void tf_files(void)
{
    vv_store_meta m = {0};
    m.ch[VV_CH_SCALAR].present = 1;
    m.ch[VV_CH_SCALAR].type = VV_TYPE_U16;
    m.ch[VV_CH_SCALAR].scale = 1;
    m.ch[VV_CH_SCALAR].offset = -1024;
    m.ch[VV_CH_SCALAR].source_type = VV_TYPE_I16;
    m.ch[VV_CH_SCALAR].vmax = 4000;
    vv_tf *tf;
    vv_error e = {0};
    const char *ok = "{\"points\": [[0, 0, 0, 0, 0], [1000, 1, 0.5, 0.25, 1]]}";
    REQUIRE_OK(vv_tf_parse(&tf, ok, strlen(ok), "t.json", &m, NULL, &e), &e);
    float c[4];
    vv_tf_lookup(tf, 1024 + 500, c); /* value 500 in original units */
    CHECK(fabsf(c[3] - 0.5f) < 0.01f && fabsf(c[1] - 0.25f) < 0.01f);
    CHECK(vv_tf_range_empty(tf, 0, 1000));     /* values below 0: transparent */
    CHECK(!vv_tf_range_empty(tf, 1000, 1100)); /* crosses 0 */
    CHECK(!vv_tf_range_empty(tf, 3000, 4000));
    /* Step rows: row 0 the table, row 1 + L the opacity of a step of 0.5 * 2^L voxels,
     * colours unchanged; looked up like the table. */
    const float *tab = vv_tf_table(tf);
    float *rows = malloc(4 * VV_TF_SIZE * 4 * sizeof *rows);
    REQUIRE(rows != NULL);
    vv__tf_step_rows(tab, 0.5, 3, rows);
    CHECK(memcmp(rows, tab, VV_TF_SIZE * 4 * sizeof *rows) == 0);
    int bad_rows = 0;
    for (int l = 0; l < 3; l++)
        for (int i = 0; i < VV_TF_SIZE; i += 7) {
            const float *q = rows + ((size_t)(l + 1) * VV_TF_SIZE + i) * 4, *t = tab + 4 * i;
            double want = 1.0 - pow(1.0 - t[3], 0.5 * (1 << l));
            bad_rows += fabs(q[3] - want) > 1e-6 || memcmp(q, t, 3 * sizeof *q) != 0;
        }
    CHECK_EQ(bad_rows, 0);
    float c1[4];
    vv__tf_lookup_in(rows + VV_TF_SIZE * 4, 65535.0f, 1024 + 500, c1);
    CHECK(fabsf(c1[1] - c[1]) < 1e-6f && fabsf(c1[3] - (1.0f - sqrtf(1.0f - c[3]))) < 0.01f);
    free(rows);
    vv_tf_destroy(tf);
    const char *bad[] = {"[1,2]", "{\"points\": []}", "{\"points\": [[0, 2, 0, 0, 0]]}",
                         "{\"points\": [[0, 0, 0, 0]]}", "{\"space\": \"x\", \"points\": [[0,0,0,0,0]]}",
                         "{\"preset\": \"nope\"}", "not json"};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        vv_error_clear(&e);
        CHECK(vv_tf_parse(&tf, bad[i], strlen(bad[i]), "bad.json", &m, NULL, &e) != VV_OK);
        CHECK(e.msg[0] != '\0');
    }
    /* An unknown key is refused and named: a misspelt "space" would otherwise read
     * normalised points as original units. */
    const char *typo = "{\"spcae\": \"normalized\", \"points\": [[0.5, 1, 1, 1, 1]]}";
    vv_error_clear(&e);
    CHECK_EQ(vv_tf_parse(&tf, typo, strlen(typo), "typo.json", &m, NULL, &e), VV_EFORMAT);
    CHECK(strstr(e.msg, "typo.json") != NULL && strstr(e.msg, "\"spcae\"") != NULL);
    const char *presets[] = {"ct-bone", "ct-soft", "mri", "grayscale"};
    for (int i = 0; i < 4; i++) {
        REQUIRE_OK(vv_tf_preset(&tf, presets[i], &m, NULL, &e), &e);
        CHECK(!vv_tf_range_empty(tf, 0, 65535));
        vv_tf_destroy(tf);
    }
    /* ct-bone: HU 1000 (stored 2024 here) is visible, HU 0 is not. */
    REQUIRE_OK(vv_tf_preset(&tf, "ct-bone", &m, NULL, &e), &e);
    CHECK(vv_tf_range_empty(tf, 1000, 1100));
    CHECK(!vv_tf_range_empty(tf, 2000, 2100));
    vv_tf_destroy(tf);
}

/* A brick upload that GL refuses fails the frame with the GL error named, and its slot is
 * not taken as filled: once uploads work again the same renderer converges to the image of
 * a renderer that never failed. */
static void upload_failure(void)
{
    vv_error e = {0};
    REQUIRE_OK(make_store("uf", 64, 16, &e), &e);
    fixture f;
    REQUIRE_OK(fixture_open(&f, vv_test_path("uf.vv"), "ct-bone", &e), &e);
    vv_view v = {.width = 64, .height = 64, .fov_deg = 30};
    vv_view_orbit(&v, f.lo, f.hi, 30, 20, 1.8);
    vv_render_settings s;
    vv_render_settings_default(&s);
    s.pixel_error = 0;
    vv_renderer_desc rd = {.gpu_index = -1};
    vv_renderer *good, *bad;
    REQUIRE_OK(vv_renderer_create(&good, &f.w, &rd, &e), &e);
    REQUIRE_OK(vv_renderer_create(&bad, &f.w, &rd, &e), &e);
    vv_image want = {0}, got = {0};
    vv_frame_stats st;
    REQUIRE_OK(vv_renderer_converge(good, &v, &s, 60, &want, &st, &e), &e);
    CHECK(st.converged);
    /* The first uploads are the pinned top levels, then the view's working set. */
    vv__gl_fail_uploads(vv__renderer_gl(bad), 3);
    int fails = 0, rc = VV_OK;
    for (int i = 0; i < 5; i++) {
        vv_error_clear(&e);
        rc = vv_renderer_converge(bad, &v, &s, 60, &got, &st, &e);
        if (rc == VV_OK)
            break;
        fails++;
        CHECK_EQ(rc, VV_EGPU);
        CHECK(strstr(e.msg, "uf.vv") != NULL && strstr(e.msg, "atlas slot") != NULL);
        CHECK_EQ(e.sys, 0x0505); /* GL_OUT_OF_MEMORY */
    }
    CHECK(fails >= 1);
    REQUIRE_OK(rc, &e);
    CHECK(st.converged);
    CHECK(image_shown(&got) >= 0.05);
    CHECK_SHOWN(&got);
    CHECK_SHOWN(&want);
    double p = vv_image_psnr(&got, &want, f.w.background);
    printf("after %d failed frames: %.1f dB against a renderer that never failed\n", fails, p);
    CHECK(p >= 60);
    vv_image_free(&want);
    vv_image_free(&got);
    vv_renderer_destroy(good);
    vv_renderer_destroy(bad);
    fixture_close(&f);
}

/* vv__cam_box_rect against brute force: every pixel whose centre ray (vv__cam_ray) meets a
 * box in front of the camera lies inside the rectangle with the pixel of margin the block
 * list adds, for perspective, orthographic and shifted cameras and a rotated, anisotropic
 * placement; boxes around the eye and the light-field camera get no rectangle. */
static void box_rect(void)
{
    /* Voxels of 0.5 x 0.8 x 1.2 turned 30 degrees about z, then moved. */
    double c30 = cos(M_PI / 6), s30 = sin(M_PI / 6), sp[3] = {0.5, 0.8, 1.2};
    vv__place pl = {0};
    double R[3][3] = {{c30, -s30, 0}, {s30, c30, 0}, {0, 0, 1}}, T[3] = {3, -2, 1};
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            pl.v2w[4 * i + j] = R[i][j] * sp[j];
            pl.w2v[4 * j + i] = R[i][j] / sp[j]; /* (R S)^-1 = S^-1 R^T */
        }
        pl.v2w[4 * i + 3] = T[i];
    }
    for (int j = 0; j < 3; j++)
        pl.w2v[4 * j + 3] = -(pl.w2v[4 * j] * T[0] + pl.w2v[4 * j + 1] * T[1] +
                              pl.w2v[4 * j + 2] * T[2]);
    double lo[3] = {-20, -20, -20}, hi[3] = {40, 40, 40};
    int inside = 0, outside = 0;
    for (int cam = 0; cam < 4; cam++) {
        vv_view v = {.width = 64, .height = 48, .fov_deg = 40};
        v.ortho = cam == 1;
        if (cam == 2) {
            v.shift[0] = 0.3;
            v.shift[1] = -0.2;
        }
        vv_view_orbit(&v, lo, hi, 40.0 + 70 * cam, 25.0 - 20 * cam, cam == 3 ? 0.9 : 1.6);
        vv__cam c;
        vv__cam_setup(&c, &v);
        uint32_t h = 12345u + (uint32_t)cam;
        for (int b = 0; b < 40; b++) {
            float box[4];
            for (int a = 0; a < 4; a++) {
                h = h * 1103515245u + 12345u;
                box[a] = (float)((h >> 8) % 6000) / 100.0f - (a < 3 ? 10.0f : -1.0f);
            }
            float r[4];
            int rc = vv__cam_box_rect(&c, pl.v2w, box, r);
            float bl[3] = {box[0], box[1], box[2]},
                  bh[3] = {box[0] + box[3], box[1] + box[3], box[2] + box[3]};
            for (int py = 0; py < v.height; py++)
                for (int px = 0; px < v.width; px++) {
                    float o[3], d[3], t0, t1;
                    vv__cam_ray(&c, px, py, o, d);
                    vv__vray ray;
                    vv__vray_make(&ray, o, d, &pl);
                    if (!vv__ray_box(ray.o, ray.u, bl, bh, &t0, &t1) || t1 <= 0)
                        continue;
                    if (rc != 0)
                        continue; /* no rectangle: every block is listed */
                    int in = px >= ceilf(r[0] - 1) && px <= floorf(r[2] + 1) &&
                             py >= ceilf(r[1] - 1) && py <= floorf(r[3] + 1);
                    if (!in)
                        fprintf(stderr,
                                "camera %d box %d: pixel %d,%d outside %.2f,%.2f..%.2f,%.2f\n",
                                cam, b, px, py, r[0], r[1], r[2], r[3]);
                    CHECK(in);
                    inside++;
                }
            if (rc == 0 && (r[0] > 0 || r[1] > 0 || r[2] < v.width - 1 || r[3] < v.height - 1))
                outside++; /* a rectangle that leaves part of the image out */
        }
    }
    fprintf(stderr, "%d pixels checked inside their box's rectangle, %d rectangles smaller than "
            "the image\n", inside, outside);
    CHECK(inside > 1000);
    CHECK(outside > 20);
    /* A box around the eye, and the light-field camera: no rectangle. */
    vv_view v = {.width = 32, .height = 32, .fov_deg = 30};
    vv_view_orbit(&v, lo, hi, 10, 10, 1.6);
    vv__cam c;
    vv__cam_setup(&c, &v);
    double ev[3], ew[3] = {c.eye[0], c.eye[1], c.eye[2]};
    vv__place_point(pl.w2v, ew, ev);
    float around[4] = {(float)ev[0] - 5, (float)ev[1] - 5, (float)ev[2] - 5, 10}, r[4];
    CHECK_EQ(vv__cam_box_rect(&c, pl.v2w, around, r), -1);
    c.type = 2;
    float far_box[4] = {0, 0, 0, 1};
    CHECK_EQ(vv__cam_box_rect(&c, pl.v2w, far_box, r), -1);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"tf_files", tf_files},         {"ropes_unbalanced", ropes_unbalanced},
        {"psnr_phantom", psnr_phantom}, {"psnr_mricron", psnr_mricron},
        {"tf_culling", tf_culling},     {"progressive", progressive},
        {"box_rect", box_rect},         {"upload_failure", upload_failure},
        {"cut_slots", cut_slots},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
