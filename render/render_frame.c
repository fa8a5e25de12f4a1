/* The out-of-core renderer: per frame, select the working set, upload a bounded number of
 * loaded bricks into the GPU atlas (LRU), ask the loader for the rest, encode the rope tree,
 * cast rays, and read back which leaves the rays reached (occlusion feedback). */
#include "render_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* One volume's share of the renderer: its octrees, loader and CPU cache, its range of atlas
 * slots and its working set. */
typedef struct vv__vol {
    vv_renderer *r;
    int index;              /* in the world */
    vv__octree oct;
    vv__octree loct, loct2; /* label channels, when the volume has a label table */
    int labels;             /* label channels loaded: 0, 1 or 2 */
    int lmode;              /* the label mode it draws this frame (vv__label_mode) */
    vv__loader *loader;
    int slot0, nslots;      /* its atlas slots: slot0 .. slot0 + nslots - 1 */
    int32_t *slot_brick;    /* per slot (local): brick id or -1 */
    uint32_t *slot_used;    /* per slot: last frame it was drawn */
    uint32_t *slot_gen;     /* per slot: generation of its contents (every upload advances it) */
    uint8_t *slot_pinned;   /* top levels: never evicted */
    int32_t *brick_slot;    /* per brick id: local slot or -1 */
    uint32_t *reached;      /* per brick id: last frame a ray reached it (GPU feedback) */
    uint32_t (*cell_lo)[64], (*cell_hi)[64]; /* per slot: value range of each 4x4x4 cell */
    uint32_t (*cell_llo)[2][64], (*cell_lhi)[2][64]; /* with labels: id ranges of label and
                                                       * label2 in each cell */
    int cell_edge;          /* voxels per cell edge (B / 4), 0 when B is not a multiple of 4 */
    int gradients;          /* the store has a gradient channel: level-0 slots carry it too */
    int preloaded;
    int coarsen;         /* steps of 1.5 by which the last cut's pixel error was raised */
    double coarsen_base; /* of the pixel error asked then */
    vv__cut cut;
    vv__cut_desc cd; /* the last selection's inputs (valid while its frame is drawn) */
    vv__place place;
    vv__cuts cuts;
    vv__parc *parc;
    float *parc_boxes;
    int parc_cap;
} vv__vol;

struct vv_renderer {
    vv_world world;
    vv_renderer_desc desc;
    vv__gl *gl;
    int S;
    int nvol;               /* visible volumes, in world order */
    vv__vol *vols;
    const vv_render_settings *cur; /* settings of the frame being built */
    uint32_t frame;
    float *rgba;
    size_t rgba_cap;
    uint32_t *ids; /* outline mode: first visible label per pixel (two u32 each) */
    /* Worlds of several volumes: the concatenated working sets and feedback. */
    vv__wsnode *wnodes;
    int wcap;
    uint32_t *wfeedback;
    size_t wfb_cap;
    int draft; /* frames inside vv_renderer_converge: one with holes is followed by another */
    vv__mesh_bvh bvh; /* the world's meshes (none: no triangles) */
};

static vv__slot_id slot_of(void *ctx, uint32_t id)
{
    vv__vol *vo = ctx;
    int local = vo->brick_slot[id];
    if (local < 0)
        return (vv__slot_id){-1, 0};
    return (vv__slot_id){vo->slot0 + local, vo->slot_gen[local]};
}

static uint32_t slot_gen(void *ctx, int32_t slot)
{
    vv__vol *vo = ctx;
    return vo->slot_gen[slot - vo->slot0];
}

/* A slot the cut draws: it stays resident this frame (ancestors standing in for missing
 * leaves included), and its occupancy tells which cells of the brick the current TF and mode
 * can see; the shader leaps over the others. Cell ranges include the one-voxel
 * neighbourhood trilinear sampling reads. */
static void slot_drawn(void *ctx, int slot, uint32_t occ[2])
{
    vv__vol *vo = ctx;
    vv_renderer *r = vo->r;
    int local = slot - vo->slot0;
    vo->slot_used[local] = r->frame;
    if (vo->cell_edge == 0) {
        occ[0] = occ[1] = UINT32_MAX;
        return;
    }
    const vv_volume_desc *vd = &r->world.volumes[vo->index];
    const vv_render_settings *s = r->cur;
    occ[0] = occ[1] = 0;
    if (vo->lmode == VV_LABELS_SURFACE || vo->lmode == VV_LABELS_COMPARE) {
        /* Label surfaces: a cell (and the voxel around it) of hidden ids only has no surface
         * to draw. */
        int comp = s->label_channel == VV_CH_LABEL2;
        for (int c = 0; c < 64; c++) {
            int visible;
            if (vo->lmode == VV_LABELS_COMPARE)
                visible = vv_label_lut_any_visible(vd->lut, vo->cell_llo[local][0][c],
                                                   vo->cell_lhi[local][0][c]) ||
                          vv_label_lut_any_visible(vd->lut, vo->cell_llo[local][1][c],
                                                   vo->cell_lhi[local][1][c]);
            else
                visible = vv_label_lut_any_visible(vd->lut, vo->cell_llo[local][comp][c],
                                                   vo->cell_lhi[local][comp][c]);
            if (visible)
                occ[c >> 5] |= 1u << (c & 31);
        }
        return;
    }
    for (int c = 0; c < 64; c++) {
        uint32_t lo = vo->cell_lo[local][c], hi = vo->cell_hi[local][c];
        int visible = s->mode == VV_MODE_MIP   ? hi > 0
                      : s->mode == VV_MODE_ISO ? (double)hi >= s->iso
                                               : !vv_tf_range_empty(vd->tf, lo, hi);
        if (visible)
            occ[c >> 5] |= 1u << (c & 31);
    }
}

static void vol_free(vv__vol *vo)
{
    vv__loader_destroy(vo->loader);
    vv__octree_free(&vo->oct);
    vv__octree_free(&vo->loct);
    vv__octree_free(&vo->loct2);
    vv__cut_free(&vo->cut);
    vv__parc_destroy(vo->parc);
    free(vo->parc_boxes);
    free(vo->slot_brick);
    free(vo->slot_used);
    free(vo->slot_gen);
    free(vo->slot_pinned);
    free(vo->brick_slot);
    free(vo->reached);
    free(vo->cell_lo);
    free(vo->cell_hi);
    free(vo->cell_llo);
    free(vo->cell_lhi);
}

/* Octrees and loader of one volume (its share of the CPU cache). */
static int vol_open(vv_renderer *r, vv__vol *vo, int index, uint64_t cpu_budget, int threads,
                    int label_ids, int id_bytes, vv_error *err)
{
    const vv_volume_desc *vd = &r->world.volumes[index];
    vv_store *s = vd->store;
    const vv_store_meta *m = vv_store_meta_get(s);
    vo->r = r;
    vo->index = index;
    int rc = vv__octree_load(&vo->oct, s, VV_CH_SCALAR, err);
    if (rc == VV_OK && vd->lut && m->ch[VV_CH_LABEL].present) {
        vo->labels = m->ch[VV_CH_LABEL2].present ? 2 : 1;
        rc = vv__octree_load(&vo->loct, s, VV_CH_LABEL, err);
        if (rc == VV_OK && vo->labels == 2)
            rc = vv__octree_load(&vo->loct2, s, VV_CH_LABEL2, err);
    }
    if (rc == VV_OK)
        rc = vv__loader_create(&vo->loader, s, &vo->oct, cpu_budget, threads,
                               vo->labels > 0 ? label_ids : 0, id_bytes,
                               m->ch[VV_CH_GRADIENT].present && !r->desc.no_gradients, err);
    vo->gradients = m->ch[VV_CH_GRADIENT].present && !r->desc.no_gradients;
    if (m->brick % 4 == 0 && m->apron >= 1)
        vo->cell_edge = (int)m->brick / 4;
    vv__place_make(&vo->place, vd, m);
    vv__cuts_setup(&vo->cuts, &r->world, index);
    return rc;
}

/* Bricks of a volume that a cut could ever draw: all but those whose subtree is one
 * value in every channel loaded, the label channels' value being background. */
static uint64_t vol_drawable(const vv__vol *vo)
{
    const vv__octree *o = &vo->oct;
    uint64_t n = 0;
    for (uint32_t id = 0; id < o->total; id++) {
        int uniform = o->lo[id] == o->hi[id];
        if (vo->labels >= 1)
            uniform = uniform && vo->loct.hi[id] == 0;
        if (vo->labels >= 2)
            uniform = uniform && vo->loct2.hi[id] == 0;
        n += !uniform;
    }
    return n;
}

static int vol_slots(vv__vol *vo, int slot0, int nslots, vv_error *err)
{
    vo->slot0 = slot0;
    vo->nslots = nslots;
    vo->slot_brick = malloc((size_t)nslots * sizeof *vo->slot_brick);
    vo->slot_used = calloc((size_t)nslots, sizeof *vo->slot_used);
    vo->slot_gen = calloc((size_t)nslots, sizeof *vo->slot_gen);
    vo->slot_pinned = calloc((size_t)nslots, 1);
    vo->brick_slot = malloc(vo->oct.total * sizeof *vo->brick_slot);
    vo->reached = calloc(vo->oct.total + 1, sizeof *vo->reached);
    vo->cell_lo = calloc((size_t)nslots, sizeof *vo->cell_lo);
    vo->cell_hi = calloc((size_t)nslots, sizeof *vo->cell_hi);
    if (vo->labels) {
        vo->cell_llo = calloc((size_t)nslots, sizeof *vo->cell_llo);
        vo->cell_lhi = calloc((size_t)nslots, sizeof *vo->cell_lhi);
        if (!vo->cell_llo || !vo->cell_lhi)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    if (!vo->slot_brick || !vo->slot_used || !vo->slot_gen || !vo->slot_pinned || !vo->brick_slot ||
        !vo->reached || !vo->cell_lo || !vo->cell_hi)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (int i = 0; i < nslots; i++)
        vo->slot_brick[i] = -1;
    for (uint32_t i = 0; i < vo->oct.total; i++)
        vo->brick_slot[i] = -1;
    return VV_OK;
}

int vv_renderer_create(vv_renderer **out, const vv_world *w, const vv_renderer_desc *d,
                       vv_error *err)
{
    *out = NULL;
    if (w->volume_count < 1)
        return vv_error_set(err, VV_EINVAL, 0, "the world has no volume");
    vv_renderer *r = calloc(1, sizeof *r);
    if (r == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    r->world = *w;
    r->desc = *d;
    if (vv__mesh_bvh_build(&r->bvh, &r->world, err) != VV_OK) {
        free(r);
        return err->code;
    }
    if (r->desc.cpu_cache_bytes == 0)
        r->desc.cpu_cache_bytes = 1ull << 30;
    if (r->desc.gpu_cache_bytes == 0)
        r->desc.gpu_cache_bytes = 512ull << 20;
    if (r->desc.max_uploads <= 0)
        r->desc.max_uploads = 64;
    if (r->desc.top_levels <= 0)
        r->desc.top_levels = 3;
    int rc = VV_OK;
    int vis[VV_MAX_VOLUMES], nvis = 0;
    for (int i = 0; i < w->volume_count; i++)
        if (!w->volumes[i].hidden)
            vis[nvis++] = i;
    if (nvis == 0) {
        free(r);
        return vv_error_set(err, VV_EINVAL, 0, "the world has no visible volume");
    }
    /* One atlas for all: the volumes' bricks must have one shape. */
    const vv_store_meta *m0 = vv_store_meta_get(w->volumes[vis[0]].store);
    for (int k = 1; k < nvis; k++) {
        const vv_store_meta *m = vv_store_meta_get(w->volumes[vis[k]].store);
        if (m->brick != m0->brick || m->apron != m0->apron) {
            free(r);
            return vv_error_set(err, VV_EMISMATCH, 0,
                                "%s has bricks of %u (apron %u), %s of %u (apron %u): the "
                                "volumes of a world need one brick size",
                                vv_store_path(w->volumes[vis[0]].store), m0->brick, m0->apron,
                                vv_store_path(w->volumes[vis[k]].store), m->brick, m->apron);
        }
    }
    r->vols = calloc((size_t)nvis, sizeof *r->vols);
    if (r->vols == NULL) {
        free(r);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    r->nvol = nvis;
    r->S = (int)(m0->brick + 2 * m0->apron);
    long cpus = sysconf(_SC_NPROCESSORS_ONLN);
    int threads = r->desc.loader_threads > 0 ? r->desc.loader_threads
                  : cpus > 2                 ? (int)(cpus < 64 ? cpus : 64)
                                             : 2;
    int per_vol_threads = nvis > 1 ? (threads / nvis > 1 ? threads / nvis : 1) : threads;
    /* One label atlas for all: as many ids per voxel as the volume with most channels, 32-bit
     * ids when some volume has ids past 16 bits. */
    int gradients = 1, label_ids = 0, id_bytes = 2;
    for (int k = 0; k < nvis; k++) {
        const vv_volume_desc *vd = &w->volumes[vis[k]];
        const vv_store_meta *m = vv_store_meta_get(vd->store);
        if (vd->lut && m->ch[VV_CH_LABEL].present) {
            int n = m->ch[VV_CH_LABEL2].present ? 2 : 1;
            label_ids = n > label_ids ? n : label_ids;
            for (int c = 0; c < 2; c++) {
                const vv_channel_info *ci = &m->ch[c ? VV_CH_LABEL2 : VV_CH_LABEL];
                if (ci->present && ci->vmax > UINT16_MAX)
                    id_bytes = 4;
            }
        }
    }
    for (int k = 0; k < nvis && rc == VV_OK; k++) {
        rc = vol_open(r, &r->vols[k], vis[k], r->desc.cpu_cache_bytes / (uint64_t)nvis,
                      per_vol_threads, label_ids, id_bytes, err);
        gradients &= r->vols[k].gradients;
    }
    if (rc == VV_OK)
        rc = vv__gl_create(&r->gl, d->gpu_index, err);
    /* A slot costs 2 bytes a voxel of scalars (the atlas is 16-bit), 2 or 4 more per label
     * id with labels and 4 more of packed gradients with gradients (when every volume has
     * them: one atlas for all). */
    if (!gradients)
        for (int k = 0; k < nvis; k++)
            r->vols[k].gradients = 0;
    uint64_t per_voxel = 2 + (uint64_t)id_bytes * (uint64_t)label_ids + (gradients ? 4 : 0);
    /* No more slots than the bricks that could ever be drawn (a small store does not take
     * the whole budget: llvmpipe makes and clears an atlas in host memory), a few more for
     * each volume so that the LRU always has a choice. */
    uint64_t need = 0, vneed[VV_MAX_VOLUMES];
    for (int k = 0; k < nvis; k++) {
        vneed[k] = vol_drawable(&r->vols[k]) + 8;
        need += vneed[k];
    }
    uint64_t budget = r->desc.gpu_cache_bytes * 2 / per_voxel;
    int nslots = 0;
    if (rc == VV_OK)
        /* A single volume's atlas grows as its working set does (its slots are laid out in
         * layers that keep their place); a world's volumes share the layers, so theirs is
         * made whole. */
        rc = vv__gl_atlas(r->gl, r->S, budget, need, nvis == 1 ? 64 : 0, &nslots, err);
    if (rc == VV_OK && gradients)
        rc = vv__gl_gradient_atlas(r->gl, err);
    if (rc == VV_OK && label_ids > 0)
        rc = vv__gl_label_atlas(r->gl, label_ids, id_bytes == 4, err);
    /* Each volume has a share of the slots in proportion to the bricks it can draw, at least
     * 8. */
    if (rc == VV_OK && nslots < 8 * nvis)
        rc = vv_error_set(err, VV_EBUDGET, 0,
                          "--gpu-cache holds %d bricks: fewer than 8 for each of %d volumes",
                          nslots, nvis);
    int slot0 = 0;
    uint64_t need_left = need;
    for (int k = 0; k < nvis && rc == VV_OK; k++) {
        int left = nslots - slot0, n = left;
        if (k + 1 < nvis) {
            n = (int)((double)left * (double)vneed[k] / (double)need_left);
            n = n < 8 ? 8 : n;
            n = n > left - 8 * (nvis - k - 1) ? left - 8 * (nvis - k - 1) : n;
        }
        need_left -= vneed[k];
        rc = vol_slots(&r->vols[k], slot0, n, err);
        slot0 += n;
    }
    if (rc != VV_OK) {
        vv_renderer_destroy(r);
        return rc;
    }
    *out = r;
    return VV_OK;
}

void vv_renderer_destroy(vv_renderer *r)
{
    if (r == NULL)
        return;
    vv__gl_destroy(r->gl);
    for (int k = 0; k < r->nvol; k++)
        vol_free(&r->vols[k]);
    free(r->vols);
    free(r->ids);
    free(r->rgba);
    free(r->wnodes);
    free(r->wfeedback);
    vv__mesh_bvh_free(&r->bvh);
    free(r);
}

int vv_renderer_set_world(vv_renderer *r, const vv_world *w, vv_error *err)
{
    if (w->volume_count != r->world.volume_count)
        return vv_error_set(err, VV_EINVAL, 0, "the world has %d volumes, the renderer %d",
                            w->volume_count, r->world.volume_count);
    for (int i = 0; i < w->volume_count; i++) {
        const vv_volume_desc *a = &w->volumes[i], *b = &r->world.volumes[i];
        if (a->store != b->store || a->hidden != b->hidden || !a->lut != !b->lut)
            return vv_error_set(err, VV_EINVAL, 0,
                                "volume %d: another store, visibility or label table than the "
                                "renderer was made for", i);
        if (a->tf == NULL)
            return vv_error_set(err, VV_EINVAL, 0, "volume %d has no transfer function", i);
    }
    /* The meshes' hierarchy again only when they or the world's cuts changed. */
    int same = w->mesh_count == r->world.mesh_count && w->cut_count == r->world.cut_count &&
               memcmp(w->meshes, r->world.meshes, sizeof w->meshes) == 0 &&
               memcmp(w->cuts, r->world.cuts, sizeof w->cuts) == 0;
    if (!same) {
        vv__mesh_bvh bvh;
        int rc = vv__mesh_bvh_build(&bvh, w, err);
        if (rc != VV_OK)
            return rc;
        vv__mesh_bvh_free(&r->bvh);
        r->bvh = bvh;
    }
    r->world = *w;
    for (int k = 0; k < r->nvol; k++) {
        vv__vol *vo = &r->vols[k];
        vv__place_make(&vo->place, &r->world.volumes[vo->index],
                       vv_store_meta_get(r->world.volumes[vo->index].store));
        vv__cuts_setup(&vo->cuts, &r->world, vo->index);
    }
    return VV_OK;
}

int vv_renderer_pick(vv_renderer *r, const vv_view *v, int px, int py, double alpha,
                     vv_pick *out, vv_error *err)
{
    return vv__world_pick(&r->world, &r->bvh, v, px, py, alpha, out, err);
}

int vv_renderer_failures(vv_renderer *r, vv_error *msgs, int max)
{
    int n = 0;
    for (int k = 0; k < r->nvol && n < max; k++) {
        int dropped = 0;
        n += vv__loader_failures(r->vols[k].loader, msgs + n, max - n, &dropped);
        if (dropped > 0 && n < max)
            vv_error_set(&msgs[n++], VV_ECORRUPT, 0, "%s: %d more bricks could not be read",
                         vv_store_path(r->world.volumes[r->vols[k].index].store), dropped);
    }
    return n;
}

vv__gl *vv__renderer_gl(vv_renderer *r)
{
    return r->gl;
}

const char *vv_renderer_gl_name(const vv_renderer *r)
{
    return vv__gl_renderer(r->gl);
}

uint64_t vv_renderer_loads(const vv_renderer *r)
{
    uint64_t n = 0;
    for (int k = 0; k < r->nvol; k++)
        n += vv__loader_loads(r->vols[k].loader);
    return n;
}

int vv_renderer_was_loaded(const vv_renderer *r, int level, uint32_t x, uint32_t y, uint32_t z)
{
    const vv__vol *vo = &r->vols[0];
    if (level < 0 || level >= vo->oct.levels)
        return 0;
    const uint32_t *g = vo->oct.grid[level];
    if (x >= g[0] || y >= g[1] || z >= g[2])
        return 0;
    return vv__loader_was_loaded(vo->loader, vv__brick_id(&vo->oct, level, x, y, z));
}

/* Slots of the volume's range that the atlas has made so far. */
static int vol_slots_made(const vv__vol *vo)
{
    int n = vv__gl_atlas_allocated(vo->r->gl) - vo->slot0;
    return n < 0 ? 0 : n < vo->nslots ? n : vo->nslots;
}

/* Makes the atlas hold n more bricks of the volume than it holds now, and a quarter more
 * for the frames that follow (within its range): one copy of the atlas, not several. */
static int vol_slots_reserve(vv__vol *vo, int n, vv_error *err)
{
    int used = 0, made = vol_slots_made(vo);
    for (int i = 0; i < made; i++)
        used += vo->slot_brick[i] >= 0;
    if (used + n <= made)
        return VV_OK;
    int want = used + n + n / 4;
    want = want < vo->nslots ? want : vo->nslots;
    return vv__gl_atlas_grow(vo->r->gl, vo->slot0 + want, err);
}

/* A free slot, else a new one (the atlas grows before anything is evicted), else the least
 * recently drawn one not drawn this frame and not pinned (local index in the volume's
 * range); -1 when every slot is drawn now, -2 when GL could not grow the atlas. */
static int take_slot(vv__vol *vo, vv_error *err)
{
    int best = -1, made = vol_slots_made(vo);
    uint32_t best_used = UINT32_MAX, frame = vo->r->frame;
    for (int i = 0; i < made; i++) {
        if (vo->slot_brick[i] < 0)
            return i;
        if (!vo->slot_pinned[i] && vo->slot_used[i] < frame && vo->slot_used[i] < best_used) {
            best = i;
            best_used = vo->slot_used[i];
        }
    }
    if (made < vo->nslots) {
        /* Twice as many (amortised: each slot is copied about once). */
        int want = 2 * made > made + 1 ? 2 * made : made + 1;
        want = want < vo->nslots ? want : vo->nslots;
        if (vv__gl_atlas_grow(vo->r->gl, vo->slot0 + want, err) != VV_OK)
            return -2;
        return made;
    }
    return best;
}

/* Uploads a cached brick: 1 done, 0 not cached, -1 no slot free (every slot drawn now), -2
 * when GL refused it (err set; the slot is left empty, its old brick gone). */
static int upload(vv__vol *vo, uint32_t id, int pin, vv_error *err)
{
    vv_renderer *r = vo->r;
    const vv__brick *b = vv__loader_pin(vo->loader, id);
    if (b == NULL)
        return 0;
    int local = take_slot(vo, err);
    if (local < 0) {
        vv__loader_unpin(vo->loader, id);
        return local;
    }
    int slot = vo->slot0 + local;
    if (vo->slot_brick[local] >= 0)
        vo->brick_slot[vo->slot_brick[local]] = -1;
    vo->slot_brick[local] = -1;
    vo->slot_pinned[local] = 0;
    vo->slot_gen[local]++; /* whatever referred to its old contents is stale now */
    int rc = vv__gl_upload(r->gl, slot, b->scalar, vo->labels ? b->pairs : NULL,
                           vo->gradients ? b->gradient : NULL, err);
    if (rc == VV_OK && b->cells) {
        memcpy(vo->cell_lo[local], b->cell_lo, sizeof b->cell_lo);
        memcpy(vo->cell_hi[local], b->cell_hi, sizeof b->cell_hi);
        if (vo->labels) {
            memcpy(vo->cell_llo[local], b->label_lo, sizeof b->label_lo);
            memcpy(vo->cell_lhi[local], b->label_hi, sizeof b->label_hi);
        }
    }
    vv__loader_unpin(vo->loader, id);
    if (rc != VV_OK) {
        vv_error_prefix(err, "%s", vv_store_path(r->world.volumes[vo->index].store));
        return -2;
    }
    vo->slot_brick[local] = (int32_t)id;
    vo->brick_slot[id] = local;
    vo->slot_used[local] = r->frame;
    vo->slot_pinned[local] = (uint8_t)pin;
    return 1;
}

/* Uploads brick id once the loader has it, waiting while it is still coming (until deadline,
 * 0: none): upload's codes, 0 when it is resident or failed already, not coming (the CPU
 * cache let it go) or the time ran out. */
static int upload_landed(vv__vol *vo, uint32_t id, int pin, double deadline, vv_error *err)
{
    for (;;) {
        if (vo->brick_slot[id] >= 0 || vv__loader_failed(vo->loader, id))
            return 0;
        int u = upload(vo, id, pin, err);
        if (u != 0 || vv__loader_pending(vo->loader) == 0 ||
            (deadline > 0 && vv_now() >= deadline))
            return u;
        vv__loader_wait_for(vo->loader, id, 0.05);
    }
}

/* The coarsest levels go in before the first frame, so that it has no holes: the loader
 * threads read them all at once, this thread uploads each as it lands and pins it. */
static int preload(vv__vol *vo, vv_error *err)
{
    const vv__octree *o = &vo->oct;
    int lowest = o->levels - vo->r->desc.top_levels;
    lowest = lowest < 0 ? 0 : lowest;
    int n = 0;
    for (int l = o->levels - 1; l >= lowest; l--)
        n += (int)(o->grid[l][0] * o->grid[l][1] * o->grid[l][2]);
    vv__want *list = calloc((size_t)n + 1, sizeof *list);
    if (list == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    n = 0;
    for (int l = o->levels - 1; l >= lowest; l--) {
        const uint32_t *g = o->grid[l];
        for (uint32_t z = 0; z < g[2]; z++)
            for (uint32_t y = 0; y < g[1]; y++)
                for (uint32_t x = 0; x < g[0]; x++) {
                    uint32_t id = vv__brick_id(o, l, x, y, z);
                    if (o->lo[id] != o->hi[id] && vo->brick_slot[id] < 0)
                        list[n++] = (vv__want){.brick_id = id, .level = l};
                }
    }
    vv__loader_request(vo->loader, list, n);
    if (vol_slots_reserve(vo, n, err) != VV_OK) {
        free(list);
        return err->code;
    }
    /* Uploaded in the list's order as they land (the slots, and so the image to the last
     * bit, do not depend on the order the threads finish in). */
    int rc = VV_OK, full = 0;
    for (int i = 0; i < n && rc == VV_OK && !full; i++) {
        uint32_t id = list[i].brick_id;
        int u = upload_landed(vo, id, 1, 0, err);
        if (u == 0 && vo->brick_slot[id] < 0 && !vv__loader_failed(vo->loader, id)) {
            /* Not coming (the CPU cache let it go): read it here, once. A bad top brick is
             * drawn without (vv_renderer_failures tells); one that cannot stay in the cache
             * is left to the frames. */
            if (vv__loader_load_now(vo->loader, id, err) != VV_OK)
                vv_error_clear(err);
            else
                u = upload(vo, id, 1, err);
        }
        if (u == -2)
            rc = err->code;
        full = u == -1; /* the slots are full of top levels */
    }
    free(list);
    if (rc == VV_OK && !full)
        vo->preloaded = 1;
    return rc;
}

/* PARC: classify the cells of the level in every volume drawn, rasterise their faces (and,
 * in worlds, the boxes of the surfaces' bounds) into the depth buffers. */
static int parc_pass(vv_renderer *r, const vv__cam *cam, const vv_render_settings *s,
                     float *tmax, vv_frame_stats *st, vv_error *err)
{
    const vv_world *w = &r->world;
    int nsets = r->nvol + w->surface_count + 1, rc = VV_OK;
    vv__parc_set *sets = calloc((size_t)nsets, sizeof *sets);
    float *sboxes = calloc((size_t)w->surface_count + 1, 8 * sizeof(float));
    if (sets == NULL || sboxes == NULL) {
        free(sets);
        free(sboxes);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    double t0 = vv_now(), far2 = 0;
    int total = 0, n = 0, maxl = 0;
    for (int k = 0; k < r->nvol && rc == VV_OK; k++) {
        vv__vol *vo = &r->vols[k];
        const vv_volume_desc *vd = &w->volumes[vo->index];
        const vv_store_meta *m = vv_store_meta_get(vd->store);
        if (vo->parc == NULL &&
            (rc = vv__parc_create(&vo->parc, vd->store, &vo->oct, err)) != VV_OK)
            break;
        vv__parc_desc pd = {.level = s->parc, .mode = (int)s->mode, .tf = vd->tf,
                            .iso = (float)s->iso, .place = &vo->place};
        memcpy(pd.eye, cam->eye, sizeof pd.eye);
        int nb = 0;
        if ((rc = vv__parc_boxes(vo->parc, &pd, &vo->parc_boxes, &nb, &vo->parc_cap, err)) !=
            VV_OK)
            break;
        sets[n++] = (vv__parc_set){&vo->place, vo->parc_boxes, nb};
        total += nb;
        int ml = vv__parc_max_level(&vo->oct);
        maxl = ml > maxl ? ml : maxl;
        /* Depth 1 lies beyond the farthest corner of every volume (and its margin). */
        for (int c = 0; c < 8; c++) {
            double v[3], q[3], q2 = 0;
            for (int a = 0; a < 3; a++)
                v[a] = (c >> a) & 1 ? (double)m->dims[a] + 1 : -1.0;
            vv__place_point(vo->place.v2w, v, q);
            for (int a = 0; a < 3; a++)
                q2 += (q[a] - cam->eye[a]) * (q[a] - cam->eye[a]);
            far2 = q2 > far2 ? q2 : far2;
        }
    }
    /* Surfaces are looked for within their bounds: those go in whole. */
    static const vv__place identity = {.v2w = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0},
                                       .w2v = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0},
                                       .max_voxel = 1,
                                       .scale = 1};
    /* Surfaces are looked for within their bounds, meshes within their box: those go in
     * whole. */
    for (int k = 0; k <= w->surface_count && rc == VV_OK; k++) {
        double lo[3], hi[3];
        if (k < w->surface_count) {
            const vv_surface *sf = &w->surfaces[k];
            if (sf->hidden)
                continue;
            memcpy(lo, sf->lo, sizeof lo);
            memcpy(hi, sf->hi, sizeof hi);
        } else {
            if (r->bvh.nnodes == 0)
                continue;
            for (int a = 0; a < 3; a++) {
                lo[a] = r->bvh.nodes[0].lo[a];
                hi[a] = r->bvh.nodes[0].hi[a];
            }
        }
        float *b = sboxes + 8 * k;
        int inside = 1;
        for (int a = 0; a < 3; a++) {
            b[a] = (float)lo[a];
            b[4 + a] = (float)hi[a];
            inside &= cam->eye[a] >= lo[a] - 1 && cam->eye[a] <= hi[a] + 1;
        }
        b[3] = (float)(63 | (inside ? 64 : 0));
        sets[n++] = (vv__parc_set){&identity, b, 1};
        total++;
        for (int c = 0; c < 8; c++) {
            double q2 = 0;
            for (int a = 0; a < 3; a++) {
                double q = (c >> a) & 1 ? hi[a] : lo[a];
                q2 += (q - cam->eye[a]) * (q - cam->eye[a]);
            }
            far2 = q2 > far2 ? q2 : far2;
        }
    }
    st->ms_cells = (vv_now() - t0) * 1e3;
    *tmax = (float)(sqrt(far2) * 1.01 + 2);
    if (rc == VV_OK)
        rc = vv__gl_parc(r->gl, cam, sets, n, *tmax, &st->ms_poly, err);
    free(sets);
    free(sboxes);
    if (rc != VV_OK)
        return rc;
    st->parc_level = s->parc < maxl ? s->parc : maxl;
    st->parc_boxes = total;
    return VV_OK;
}

/* The brick is resident in a pinned slot (the top levels). */
static int brick_pinned(void *ctx, uint32_t id)
{
    const vv__vol *vo = ctx;
    int local = vo->brick_slot[id];
    return local >= 0 && vo->slot_pinned[local];
}

/* Bricks the cut wants that are not held by a pinned slot. */
static int unpinned_wants(vv__vol *vo)
{
    int n = 0;
    for (int i = 0; i < vo->cut.nwant; i++)
        n += !brick_pinned(vo, vo->cut.want[i].brick_id);
    return n;
}

/* Counters one volume's selection adds to the frame's. */
typedef struct vol_frame {
    int uploads, missing_visible, atlas_full, failed, nreq;
    double pixel_error;
} vol_frame;

/* Selects one volume's working set for the view, keeps drawn bricks resident, uploads a
 * bounded number of the missing ones and asks the loader for the rest. */
static int vol_select(vv__vol *vo, const vv_view *v, const vv_render_settings *s, int max_uploads,
                      vol_frame *vf, vv_error *err)
{
    vv_renderer *r = vo->r;
    const vv_volume_desc *vd = &r->world.volumes[vo->index];
    memset(vf, 0, sizeof *vf);
    vo->lmode = vv__label_mode(vd, s);
    int rc0;
    if (!vo->preloaded && (rc0 = preload(vo, err)) != VV_OK)
        return rc0;
    vv__cut_desc cd = {.o = &vo->oct,
                       .lab = vo->labels ? &vo->loct : NULL,
                       .lab2 = vo->labels > 1 ? &vo->loct2 : NULL,
                       .labels = vo->lmode,
                       .label_comp = s->label_channel == VV_CH_LABEL2,
                       .lut = vd->lut,
                       .tf = vd->tf,
                       .mode = (int)s->mode,
                       .iso = (float)s->iso,
                       .brute = s->brute,
                       .all = s->trace,
                       .clip_lo = s->clip ? s->clip_lo : NULL,
                       .clip_hi = s->clip ? s->clip_hi : NULL,
                       .pixel_error = s->pixel_error,
                       .view = v,
                       .place = &vo->place,
                       .cuts = &vo->cuts,
                       .slot_of = slot_of,
                       .slot_gen = slot_gen,
                       .slot_drawn = slot_drawn,
                       .ctx = vo};
    vv__gl_atlas_slots(r->gl, cd.atlas_slots);
    /* A cut that wants more bricks than the slots can hold would end as a patchwork of
     * levels: coarsen it (a larger pixel error) until it fits. Pinned slots (the top levels)
     * hold their bricks for good: only the other wants need the other slots. The cut is
     * built one step finer than the last frame's result; when that does not fit, one walk
     * of the octree counts the wants of every coarser step and the cut is built once more,
     * at the first that fits: at most two selections a frame. */
    int free_slots = vo->nslots;
    for (int i = 0; i < vo->nslots; i++)
        free_slots -= vo->slot_pinned[i];
    if (s->pixel_error != vo->coarsen_base) {
        vo->coarsen_base = s->pixel_error;
        vo->coarsen = 0;
    }
    double pe[VV__FIT_STEPS];
    pe[0] = s->pixel_error;
    for (int i = 1; i < VV__FIT_STEPS; i++)
        pe[i] = pe[i - 1] > 0 ? pe[i - 1] * 1.5 : 0.5;
    int k = vo->coarsen > 0 ? vo->coarsen - 1 : 0;
    cd.pixel_error = pe[k];
    int rc = vv__cut_build(&vo->cut, &cd, err);
    if (rc != VV_OK)
        return rc;
    if (k + 1 < VV__FIT_STEPS && unpinned_wants(vo) > free_slots) {
        k += 1 + vv__cut_fit(&cd, pe + k + 1, VV__FIT_STEPS - k - 1, free_slots, brick_pinned);
        cd.pixel_error = pe[k];
        if ((rc = vv__cut_build(&vo->cut, &cd, err)) != VV_OK)
            return rc;
    }
    vo->coarsen = k;
    vf->pixel_error = cd.pixel_error;
    /* The slots the cut draws now (ancestors standing in for missing leaves included) are
     * kept from eviction by this frame's uploads. */
    if ((rc = vv__cut_attach(&vo->cut, &cd, err)) != VV_OK)
        return rc;
    /* With too few slots for everything, coarse and near leaves get theirs first. */
    vv__want_sort(vo->cut.want, vo->cut.nwant);
    vv__want *req = malloc((size_t)(vo->cut.nwant + 1) * sizeof *req);
    for (int i = 0; i < vo->cut.nwant; i++) {
        uint32_t id = vo->cut.want[i].brick_id;
        int local = vo->brick_slot[id];
        if (local >= 0) {
            vo->slot_used[local] = r->frame;
            continue;
        }
        /* Occlusion: only bricks that rays reached in the previous frame are fetched. */
        if (vo->reached[id] == 0 || vo->reached[id] + 1 < r->frame)
            continue;
        /* A bad brick stays drawn by its ancestor. */
        if (vv__loader_failed(vo->loader, id)) {
            vf->failed++;
            continue;
        }
        vf->missing_visible++;
        if (vf->uploads < max_uploads && !vf->atlas_full) {
            int u = upload(vo, id, 0, err);
            if (u == -2) {
                free(req);
                return err->code;
            }
            if (u > 0) {
                vf->uploads++;
                continue;
            }
            if (u < 0) {
                vf->atlas_full = 1;
                continue;
            }
        }
        if (req && !vf->atlas_full)
            req[vf->nreq++] = vo->cut.want[i];
    }
    if (req)
        vv__loader_request(vo->loader, req, vf->nreq);
    free(req);
    vo->cd = cd;
    /* The slots again, now that the frame's uploads are in. */
    return vf->uploads > 0 ? vv__cut_attach(&vo->cut, &cd, err) : VV_OK;
}

/* Converged: every leaf the rays reached this frame is drawn with its own brick. */
static int vol_missing_reached(const vv__vol *vo)
{
    int n = 0;
    for (int i = 0; i < vo->cut.nwant; i++) {
        uint32_t id = vo->cut.want[i].brick_id;
        if (vo->brick_slot[id] < 0 && vo->reached[id] == vo->r->frame &&
            !vv__loader_failed(vo->loader, id))
            n++;
    }
    return n;
}

static int image_buffers(vv_renderer *r, const vv_view *v, int outline, vv_error *err)
{
    size_t px = (size_t)v->width * v->height * 4;
    if (r->rgba_cap < px) {
        free(r->rgba);
        r->rgba = malloc(px * sizeof(float));
        r->rgba_cap = r->rgba ? px : 0;
        if (r->rgba == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    if (outline) {
        free(r->ids);
        r->ids = malloc((size_t)v->width * v->height * 2 * sizeof *r->ids);
        if (r->ids == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    return VV_OK;
}

/* The frame read back, as the caller's image. */
static int copy_out(const vv_renderer *r, const vv_view *v, vv_image *out, vv_error *err)
{
    size_t px = (size_t)v->width * v->height * 4;
    out->width = v->width;
    out->height = v->height;
    out->rgba = malloc(px * sizeof(float));
    if (out->rgba == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    memcpy(out->rgba, r->rgba, px * sizeof(float));
    return VV_OK;
}

/* The store a message about the frame names: the volume's when there is one, else the
 * first. */
static const char *frame_name(const vv_renderer *r)
{
    return vv_store_path(r->world.volumes[r->vols[0].index].store);
}

/* Label modes: which volumes draw them (label channels enough for the mode and the channel
 * asked, and a label table); an error when none can. */
static int labels_check(const vv_renderer *r, const vv_render_settings *s, int need,
                        vv_error *err)
{
    if (s->labels == VV_LABELS_NONE)
        return VV_OK;
    if (s->parc >= 0 || s->brute)
        return vv_error_set(err, VV_EINVAL, 0, "%s: PARC and brute force draw the scan, not "
                            "label modes", frame_name(r));
    int most = 0, lut = 0;
    for (int k = 0; k < r->nvol; k++) {
        const vv_volume_desc *vd = &r->world.volumes[r->vols[k].index];
        most = r->vols[k].labels > most ? r->vols[k].labels : most;
        lut |= vd->lut != NULL;
    }
    if (most == 0)
        return vv_error_set(err, VV_EINVAL, 0,
                            lut ? "%s: the store has no label channel"
                                : "%s: label modes need the volume's label table",
                            frame_name(r));
    if (most < need)
        return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no label2 channel",
                            frame_name(r));
    return VV_OK;
}

int vv_renderer_frame(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                      vv_image *out, vv_frame_stats *st, vv_error *err)
{
    double t_start = vv_now();
    memset(st, 0, sizeof *st);
    vv__gl_current(r->gl);
    r->frame++;
    r->cur = s;
    const int lmode = s->labels;
    const int need = lmode == VV_LABELS_COMPARE || s->label_channel == VV_CH_LABEL2 ? 2 : 1;
    int rc = labels_check(r, s, need, err);
    if (rc != VV_OK)
        return rc;
    vv__trace tr;
    if (s->trace && (rc = vv__trace_setup(&tr, &r->world, &r->bvh, s, err)) != VV_OK)
        return rc;
    /* Every volume's working set: uploads shared out, at least 4 each. */
    int uploads = 0, missing = 0, full = 0, failed = 0, nreq = 0, total_nodes = 0;
    uint32_t total_fb = 0;
    st->pixel_error = s->pixel_error;
    st->finest_level = 1 << 30;
    st->coarsest_level = -1;
    int share = r->nvol == 1 ? r->desc.max_uploads
                : r->desc.max_uploads / r->nvol > 4 ? r->desc.max_uploads / r->nvol
                                                     : 4;
    for (int k = 0; k < r->nvol && rc == VV_OK; k++) {
        vv__vol *vo = &r->vols[k];
        vol_frame vf;
        rc = vol_select(vo, v, s, share, &vf, err);
        uploads += vf.uploads;
        missing += vf.missing_visible;
        full |= vf.atlas_full;
        failed += vf.failed;
        nreq += vf.nreq;
        st->pixel_error = vf.pixel_error > st->pixel_error ? vf.pixel_error : st->pixel_error;
        total_nodes += vo->cut.n;
        total_fb += vo->oct.total;
    }
    if (rc != VV_OK)
        return rc;
    /* Every leaf draws the slot contents it was given: a slot uploaded into since is given
     * again (none is, as long as uploads happen only inside the selection). */
    for (int k = 0; k < r->nvol && rc == VV_OK; k++) {
        vv__vol *vo = &r->vols[k];
        int stale = vv__cut_stale(&vo->cut, &vo->cd);
        st->stale_slots += stale;
        if (stale > 0)
            rc = vv__cut_attach(&vo->cut, &vo->cd, err);
    }
    if (rc != VV_OK)
        return rc;
    st->ms_select = (vv_now() - t_start) * 1e3;
    double t0 = vv_now();
    /* One volume draws its own working set and feedback; several, theirs concatenated
     * (child and rope indices moved by each volume's base, brick ids by its first). */
    const vv__wsnode *nodes = r->vols[0].cut.nodes;
    uint32_t *feedback = r->vols[0].reached;
    if (r->nvol > 1) {
        if (r->wcap < total_nodes) {
            free(r->wnodes);
            r->wnodes = malloc((size_t)total_nodes * sizeof *r->wnodes);
            r->wcap = r->wnodes ? total_nodes : 0;
            if (r->wnodes == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
        if (r->wfb_cap < (size_t)total_fb + 1) {
            free(r->wfeedback);
            r->wfeedback = calloc((size_t)total_fb + 1, sizeof *r->wfeedback);
            r->wfb_cap = r->wfeedback ? (size_t)total_fb + 1 : 0;
            if (r->wfeedback == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
        nodes = r->wnodes;
        feedback = r->wfeedback;
    }
    vv__gl_vol *gv = calloc((size_t)r->nvol, sizeof *gv);
    const vv_label_lut **luts = calloc((size_t)r->nvol, sizeof *luts);
    if (gv == NULL || luts == NULL) {
        free(gv);
        free(luts);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    int base = 0, nluts = 0;
    uint32_t fb = 0;
    for (int k = 0; k < r->nvol; k++) {
        vv__vol *vo = &r->vols[k];
        const vv_volume_desc *vd = &r->world.volumes[vo->index];
        const vv_store_meta *m = vv_store_meta_get(vd->store);
        if (r->nvol > 1)
            for (int i = 0; i < vo->cut.n; i++) {
                vv__wsnode n = vo->cut.nodes[i];
                if (n.child >= 0)
                    n.child += base;
                for (int f = 0; f < 6; f++)
                    if (n.rope[f] >= 0)
                        n.rope[f] += base;
                if (n.brick_id >= 0)
                    n.brick_id += (int32_t)fb;
                r->wnodes[base + i] = n;
            }
        vv__gl_vol *g = &gv[k];
        g->root = base;
        g->nnodes = vo->cut.n;
        g->place = &vo->place;
        vv__shade_setup(&g->sh, &r->world, vo->index, s);
        g->tf_table = vv_tf_table(vd->tf);
        if (g->sh.labels != VV_LABELS_NONE) {
            /* Its label table, in the order the GL side lists them (outline ids). */
            g->label_lut = vd->lut;
            int j = 0;
            while (j < nluts && luts[j] != vd->lut)
                j++;
            if (j == nluts)
                luts[nluts++] = vd->lut;
        }
        for (int a = 0; a < 3; a++)
            g->dims[a] = (float)m->dims[a];
        g->gradient_scale = (float)(m->ch[VV_CH_GRADIENT].gradient_max / 2048.0);
        g->priority = vd->priority;
        g->bound = vd->bound;
        base += vo->cut.n;
        fb += vo->oct.total;
        st->leaves += vo->cut.leaves;
        st->empty_leaves += vo->cut.empty_leaves;
        st->desired += vo->cut.nwant;
        st->resident += vo->cut.resident;
        st->holes += vo->cut.holes;
        if (vo->cut.nwant > 0 || vo->cut.resident > 0 || r->nvol == 1) {
            st->finest_level =
                vo->cut.finest < st->finest_level ? vo->cut.finest : st->finest_level;
            st->coarsest_level =
                vo->cut.coarsest > st->coarsest_level ? vo->cut.coarsest : st->coarsest_level;
        }
    }
    if (st->coarsest_level < 0)
        st->finest_level = st->coarsest_level = 0;
    vv__cam cam;
    vv__cam_setup(&cam, v);
    int outline = lmode == VV_LABELS_OUTLINE && out;
    if (out && (rc = image_buffers(r, v, outline, err)) != VV_OK)
        goto done;
    st->parc_level = -1;
    float ptmax = 0;
    if (s->parc >= 0 && cam.type != 2 && (rc = parc_pass(r, &cam, s, &ptmax, st, err)) != VV_OK)
        goto done;
    /* Outlines look at voxels the scan's TF hides: no leaping there. Label surfaces leap
     * over cells of hidden ids (slot_drawn). */
    int leap = !s->brute && lmode != VV_LABELS_OUTLINE;
    int unshaded = 0;
    const vv_store_meta *m0 = vv_store_meta_get(r->world.volumes[r->vols[0].index].store);
    vv__gl_frame f = {.cam = &cam,
                      .nodes = nodes,
                      .nnodes = total_nodes,
                      .vols = gv,
                      .nvol = r->nvol,
                      .A = (int)m0->apron,
                      .cell_edge = leap ? r->vols[0].cell_edge : 0,
                      .labels = nluts > 0 ? lmode : VV_LABELS_NONE,
                      .gradients = r->vols[0].gradients,
                      .total_bricks = total_fb,
                      .frame = r->frame,
                      .ids_out = outline ? r->ids : NULL,
                      .brute = s->brute,
                      .parc = st->parc_level >= 0,
                      .parc_tmax = ptmax,
                      .draft = r->draft,
                      .unshaded = &unshaded,
                      .world = &r->world,
                      .bvh = &r->bvh,
                      .surf_step = vv__surf_step(&r->world, s->step_vox),
                      .trace = s->trace ? &tr : NULL,
                      .clip_lo = s->clip ? s->clip_lo : NULL,
                      .clip_hi = s->clip ? s->clip_hi : NULL,
                      .shadow_ms = &st->ms_shadows};
    st->ms_encode = (vv_now() - t0) * 1e3;
    rc = vv__gl_render(r->gl, &f, out ? r->rgba : NULL, feedback, &st->ms_gpu, err);
    if (rc != VV_OK)
        goto done;
    /* Feedback back to each volume. */
    fb = 0;
    int missing_reached = 0, used = 0, slots = 0, pending = 0;
    uint64_t loads = 0, bytes = 0;
    for (int k = 0; k < r->nvol; k++) {
        vv__vol *vo = &r->vols[k];
        if (r->nvol > 1)
            memcpy(vo->reached, feedback + fb, vo->oct.total * sizeof *vo->reached);
        fb += vo->oct.total;
        missing_reached += vol_missing_reached(vo);
        for (int i = 0; i < vo->nslots; i++)
            used += vo->slot_brick[i] >= 0;
        slots += vo->nslots;
        loads += vv__loader_loads(vo->loader);
        bytes += vv__loader_bytes(vo->loader);
        pending += vv__loader_pending(vo->loader);
    }
    if (out) {
        if ((rc = copy_out(r, v, out, err)) != VV_OK)
            goto done;
        if (outline)
            vv__outline_apply(out, r->ids, luts, nluts);
    }
    st->frame = (int)r->frame;
    st->uploads = uploads;
    st->requests = nreq;
    st->atlas_full = full;
    st->pending = pending;
    st->loads = loads;
    st->cpu_bytes = bytes;
    st->gpu_slots_used = used;
    st->gpu_slots = slots;
    st->converged = missing_reached == 0 && missing == 0 && uploads == 0 && !unshaded;
    st->failed = failed;
    st->samples = feedback[total_fb];
    st->ms_total = (vv_now() - t_start) * 1e3;
done:
    free(gv);
    free(luts);
    return rc;
}

/* Waits for any volume's loader. */
static void wait_loads(vv_renderer *r, double timeout_s)
{
    for (int k = 0; k < r->nvol; k++)
        if (vv__loader_pending(r->vols[k].loader) > 0) {
            vv__loader_wait(r->vols[k].loader, timeout_s);
            return;
        }
}

/* Bricks of a volume that rays reached in the last frame and that its cut wants drawn with
 * their own brick but are not resident; -1 when they do not fit the free GPU slots or the
 * CPU cache at once. */
static int vol_reached_missing(vv__vol *vo, vv__want *list)
{
    int n = 0, room = 0;
    uint32_t frame = vo->r->frame;
    for (int i = 0; i < vo->nslots; i++)
        room += vo->slot_brick[i] < 0 || (!vo->slot_pinned[i] && vo->slot_used[i] < frame);
    for (int i = 0; i < vo->cut.nwant; i++) {
        uint32_t id = vo->cut.want[i].brick_id;
        if (vo->brick_slot[id] < 0 && vo->reached[id] == frame &&
            !vv__loader_failed(vo->loader, id))
            list[n++] = vo->cut.want[i];
    }
    return n <= room && vv__loader_fits(vo->loader, n) ? n : -1;
}

/* Loads every brick that rays reached in the last frame and that is not resident, when
 * they fit the caches: the loader reads and decodes them on its threads while this thread
 * uploads each as it lands. *uploaded (may be NULL) receives the number uploaded (0 when
 * none was missing or they did not fit: the frames' own feedback then goes on,
 * max_uploads at a time). */
static int fill_reached(vv_renderer *r, double deadline, int *uploaded, vv_error *err)
{
    if (uploaded)
        *uploaded = 0;
    int total = 0;
    for (int k = 0; k < r->nvol; k++)
        total += r->vols[k].cut.nwant;
    vv__want *list = malloc((size_t)(total + 1) * sizeof *list);
    int n[VV_MAX_VOLUMES] = {0};
    if (list == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int base = 0;
    for (int k = 0; k < r->nvol; k++) {
        vv__vol *vo = &r->vols[k];
        n[k] = vol_reached_missing(vo, list + base);
        if (n[k] > 0) {
            vv__loader_request(vo->loader, list + base, n[k]);
            if (vol_slots_reserve(vo, n[k], err) != VV_OK) {
                free(list);
                return err->code;
            }
        }
        n[k] = n[k] > 0 ? n[k] : 0;
        base += n[k];
    }
    /* Upload in the order of the list as the bricks land (the loader decodes them in any
     * order; the slots they take, and so the image to the last bit, do not depend on it),
     * until every one is in or failed, or the time is up. */
    int rc = VV_OK;
    base = 0;
    for (int k = 0; k < r->nvol && rc == VV_OK; k++) {
        vv__vol *vo = &r->vols[k];
        /* -1: no slot after all, the frames' feedback goes on from here. */
        for (int i = 0, u = 0; i < n[k] && u != -1; i++) {
            if (deadline > 0 && vv_now() >= deadline)
                break;
            u = upload_landed(vo, list[base + i].brick_id, 0, deadline, err);
            if (u == -2) {
                rc = err->code;
                break;
            }
            if (u > 0 && uploaded)
                (*uploaded)++;
        }
        base += n[k];
    }
    free(list);
    return rc;
}

/* The first sharp image fast: one pass of the same rays with a sample distance four times
 * as long (a quarter of the samples; the rays visit the same leaves, and those they reach
 * before they are opaque are the ones that matter, give or take the termination depth)
 * tells which leaves the rays reach; their bricks are loaded and uploaded at once
 * (fill_reached) before the first full frame, instead of being discovered over many
 * frames. */
static int fill(vv_renderer *r, const vv_view *v, const vv_render_settings *s, double deadline,
                vv_error *err)
{
    vv_render_settings ls = *s;
    ls.step_vox = 4 * (s->step_vox > 0 ? s->step_vox : 0.5);
    vv_frame_stats st;
    int rc = vv_renderer_frame(r, v, &ls, NULL, &st, err);
    if (rc == VV_OK)
        rc = fill_reached(r, deadline, NULL, err);
    return rc;
}

static int converge(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                    double max_wait_s, vv_image *out, vv_frame_stats *st, vv_error *err);

int vv_renderer_converge(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                         double max_wait_s, vv_image *out, vv_frame_stats *st, vv_error *err)
{
    r->draft = 1;
    int rc = converge(r, v, s, max_wait_s, out, st, err);
    r->draft = 0;
    if (rc != VV_OK)
        vv_image_free(out); /* on error the caller has nothing to free */
    return rc;
}

static int converge(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                    double max_wait_s, vv_image *out, vv_frame_stats *st, vv_error *err)
{
    double t0 = vv_now();
    int stuck = 0;
    out->rgba = NULL;
    /* The feedback pass serves a renderer's first image, when nothing it needs is resident
     * yet; later calls start from a frame, whose own feedback (fill_reached below) brings in
     * what it misses, usually nothing after a small move. With no time to wait, nothing
     * could be loaded anyway. */
    if (max_wait_s != 0 && r->frame == 0) {
        int rc = fill(r, v, s, max_wait_s >= 0 ? t0 + max_wait_s : 0, err);
        if (rc != VV_OK)
            return rc;
    }
    for (;;) {
        vv_image img = {0};
        int rc = vv_renderer_frame(r, v, s, &img, st, err);
        if (rc != VV_OK)
            return rc;
        vv_image_free(out);
        *out = img;
        if (st->converged && st->frame > 1)
            return VV_OK;
        if (max_wait_s >= 0 && vv_now() - t0 >= max_wait_s)
            return VV_OK;
        /* What the rays reached and missed goes in at once when it fits the caches. */
        int uploaded = 0;
        int rc2 = fill_reached(r, max_wait_s >= 0 ? t0 + max_wait_s : 0, &uploaded, err);
        if (rc2 != VV_OK)
            return rc2;
        if (uploaded > 0) {
            stuck = 0;
            continue;
        }
        /* The working set can only get further once loads land. */
        if (st->uploads == 0 && !st->atlas_full && (st->pending > 0 || st->requests > 0)) {
            if (st->pending > 0)
                wait_loads(r, 0.05);
            stuck = 0;
        } else if (st->uploads == 0 && (st->atlas_full || (st->requests == 0 && st->pending == 0))) {
            /* Nothing asked, loading or uploaded: the caches are full of bricks in use. */
            if (++stuck >= 3)
                return VV_OK;
        } else {
            stuck = 0;
        }
    }
}
