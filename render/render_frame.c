/* The out-of-core renderer: per frame, select the working set, upload a bounded number of
 * loaded bricks into the GPU atlas (LRU), ask the loader for the rest, encode the rope tree,
 * cast rays, and read back which leaves the rays reached (occlusion feedback). */
#include "render_private.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

struct vv_renderer {
    vv_world world;
    vv_renderer_desc desc;
    vv__octree oct;
    vv__octree loct, loct2; /* label channels, when the volume has a label table */
    int labels;             /* label channels loaded: 0, 1 or 2 */
    vv__loader *loader;
    vv__gl *gl;
    int S, vsize, nslots;
    int32_t *slot_brick;  /* per slot: brick id or -1 */
    uint32_t *slot_used;  /* per slot: last frame it was drawn */
    uint8_t *slot_pinned; /* top levels: never evicted */
    int32_t *brick_slot;  /* per brick id: slot or -1 */
    uint32_t *reached;    /* per brick id: last frame a ray reached it (GPU feedback) */
    uint32_t (*cell_lo)[64], (*cell_hi)[64]; /* per slot: value range of each 4x4x4 cell */
    int cell_edge;        /* voxels per cell edge (B / 4), 0 when B is not a multiple of 4 */
    int gradients;        /* the store has a gradient channel: level-0 slots carry it too */
    const vv_render_settings *cur; /* settings of the frame being built */
    uint32_t frame;
    int preloaded;
    vv__cut cut;
    float *rgba;
    size_t rgba_cap;
    float *ids; /* outline mode: first visible label per pixel */
    vv__parc *parc;
    float *parc_boxes;
    int parc_cap;
};

static int slot_of(void *ctx, uint32_t id)
{
    vv_renderer *r = ctx;
    return r->brick_slot[id];
}

/* A slot the cut draws: it stays resident this frame (ancestors standing in for missing
 * leaves included), and its occupancy tells which cells of the brick the current TF and mode
 * can see; the shader leaps over the others. Cell ranges include the one-voxel
 * neighbourhood trilinear sampling reads. */
static void slot_drawn(void *ctx, int slot, uint32_t occ[2])
{
    vv_renderer *r = ctx;
    r->slot_used[slot] = r->frame;
    if (r->cell_edge == 0) {
        occ[0] = occ[1] = UINT32_MAX;
        return;
    }
    const vv_tf *tf = r->world.volumes[0].tf;
    const vv_render_settings *s = r->cur;
    occ[0] = occ[1] = 0;
    for (int c = 0; c < 64; c++) {
        uint32_t lo = r->cell_lo[slot][c], hi = r->cell_hi[slot][c];
        int visible = s->mode == VV_MODE_MIP   ? hi > 0
                      : s->mode == VV_MODE_ISO ? (double)hi >= s->iso
                                               : !vv_tf_range_empty(tf, lo, hi);
        if (visible)
            occ[c >> 5] |= 1u << (c & 31);
    }
}

static void cell_ranges(vv_renderer *r, int slot, const void *data)
{
    if (r->cell_edge == 0)
        return;
    const int S = r->S, E = r->cell_edge, A = (S - 4 * E) / 2;
    for (int c = 0; c < 64; c++) {
        int cx = c & 3, cy = (c >> 2) & 3, cz = c >> 4;
        uint32_t lo = UINT32_MAX, hi = 0;
        for (int z = A + cz * E - 1; z <= A + (cz + 1) * E; z++)
            for (int y = A + cy * E - 1; y <= A + (cy + 1) * E; y++)
                for (int x = A + cx * E - 1; x <= A + (cx + 1) * E; x++) {
                    size_t i = ((size_t)z * S + y) * S + x;
                    uint32_t v = r->vsize == 1 ? ((const uint8_t *)data)[i]
                                               : ((const uint16_t *)data)[i];
                    lo = v < lo ? v : lo;
                    hi = v > hi ? v : hi;
                }
        r->cell_lo[slot][c] = lo;
        r->cell_hi[slot][c] = hi;
    }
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
    if (r->desc.cpu_cache_bytes == 0)
        r->desc.cpu_cache_bytes = 1ull << 30;
    if (r->desc.gpu_cache_bytes == 0)
        r->desc.gpu_cache_bytes = 512ull << 20;
    if (r->desc.max_uploads <= 0)
        r->desc.max_uploads = 64;
    if (r->desc.top_levels <= 0)
        r->desc.top_levels = 3;
    vv_store *s = w->volumes[0].store;
    const vv_store_meta *m = vv_store_meta_get(s);
    int rc = vv__octree_load(&r->oct, s, VV_CH_SCALAR, err);
    if (rc == VV_OK && w->volumes[0].lut && m->ch[VV_CH_LABEL].present) {
        r->labels = m->ch[VV_CH_LABEL2].present ? 2 : 1;
        rc = vv__octree_load(&r->loct, s, VV_CH_LABEL, err);
        if (rc == VV_OK && r->labels == 2)
            rc = vv__octree_load(&r->loct2, s, VV_CH_LABEL2, err);
    }
    if (rc == VV_OK)
        rc = vv__loader_create(&r->loader, s, &r->oct, r->desc.cpu_cache_bytes,
                               r->desc.loader_threads, r->labels > 0, err);
    if (rc == VV_OK)
        rc = vv__gl_create(&r->gl, d->gpu_index, err);
    r->S = (int)(m->brick + 2 * m->apron);
    r->vsize = (int)vv_type_size(m->ch[VV_CH_SCALAR].type);
    r->gradients = m->ch[VV_CH_GRADIENT].present;
    /* A slot costs 2 bytes a voxel of scalars (the atlas is 16-bit), 4 more of label pairs
     * with labels and 4 more of packed gradients with gradients. */
    uint64_t per_voxel = 2 + (r->labels ? 4 : 0) + (r->gradients ? 4 : 0);
    if (rc == VV_OK)
        rc = vv__gl_atlas(r->gl, r->S, r->vsize, r->desc.gpu_cache_bytes * 2 / per_voxel,
                          &r->nslots, err);
    if (rc == VV_OK && r->gradients)
        rc = vv__gl_gradient_atlas(r->gl, err);
    if (rc == VV_OK && r->labels)
        rc = vv__gl_label_atlas(r->gl, err);
    if (rc == VV_OK) {
        r->slot_brick = malloc((size_t)r->nslots * sizeof *r->slot_brick);
        r->slot_used = calloc((size_t)r->nslots, sizeof *r->slot_used);
        r->slot_pinned = calloc((size_t)r->nslots, 1);
        r->brick_slot = malloc(r->oct.total * sizeof *r->brick_slot);
        r->reached = calloc(r->oct.total + 1, sizeof *r->reached);
        r->cell_lo = calloc((size_t)r->nslots, sizeof *r->cell_lo);
        r->cell_hi = calloc((size_t)r->nslots, sizeof *r->cell_hi);
        if (m->brick % 4 == 0 && m->apron >= 1)
            r->cell_edge = (int)m->brick / 4;
        if (!r->slot_brick || !r->slot_used || !r->slot_pinned || !r->brick_slot || !r->reached ||
            !r->cell_lo || !r->cell_hi)
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    if (rc != VV_OK) {
        vv_renderer_destroy(r);
        return rc;
    }
    for (int i = 0; i < r->nslots; i++)
        r->slot_brick[i] = -1;
    for (uint32_t i = 0; i < r->oct.total; i++)
        r->brick_slot[i] = -1;
    *out = r;
    return VV_OK;
}

void vv_renderer_destroy(vv_renderer *r)
{
    if (r == NULL)
        return;
    vv__gl_destroy(r->gl);
    vv__loader_destroy(r->loader);
    vv__octree_free(&r->oct);
    vv__octree_free(&r->loct);
    vv__octree_free(&r->loct2);
    vv__cut_free(&r->cut);
    vv__parc_destroy(r->parc);
    free(r->parc_boxes);
    free(r->ids);
    free(r->slot_brick);
    free(r->slot_used);
    free(r->slot_pinned);
    free(r->brick_slot);
    free(r->reached);
    free(r->cell_lo);
    free(r->cell_hi);
    free(r->rgba);
    free(r);
}

const char *vv_renderer_gl_name(const vv_renderer *r)
{
    return vv__gl_renderer(r->gl);
}

uint64_t vv_renderer_loads(const vv_renderer *r)
{
    return vv__loader_loads(r->loader);
}

int vv_renderer_was_loaded(const vv_renderer *r, int level, uint32_t x, uint32_t y, uint32_t z)
{
    if (level < 0 || level >= r->oct.levels)
        return 0;
    const uint32_t *g = r->oct.grid[level];
    if (x >= g[0] || y >= g[1] || z >= g[2])
        return 0;
    return vv__loader_was_loaded(r->loader, vv__brick_id(&r->oct, level, x, y, z));
}

/* A free slot, or the least recently drawn one not drawn this frame and not pinned. */
static int take_slot(vv_renderer *r)
{
    int best = -1;
    uint32_t best_used = UINT32_MAX;
    for (int i = 0; i < r->nslots; i++) {
        if (r->slot_brick[i] < 0)
            return i;
        if (!r->slot_pinned[i] && r->slot_used[i] < r->frame && r->slot_used[i] < best_used) {
            best = i;
            best_used = r->slot_used[i];
        }
    }
    return best;
}

/* Uploads a cached brick: 1 done, 0 not cached, -1 no slot free (every slot drawn now). */
static int upload(vv_renderer *r, uint32_t id, int pin)
{
    const void *data = vv__loader_pin(r->loader, id);
    if (data == NULL)
        return 0;
    int slot = take_slot(r);
    if (slot < 0) {
        vv__loader_unpin(r->loader, id);
        return -1;
    }
    if (r->slot_brick[slot] >= 0)
        r->brick_slot[r->slot_brick[slot]] = -1;
    vv__gl_upload(r->gl, slot, data);
    cell_ranges(r, slot, data);
    int level;
    uint32_t co[3];
    vv__brick_coords(&r->oct, id, &level, co);
    if (r->labels)
        vv__gl_upload_labels(r->gl, slot,
                             (const uint16_t *)((const uint8_t *)data +
                                                vv__loader_label_offset(r->loader)));
    if (r->gradients && level == 0)
        vv__gl_upload_gradient(r->gl, slot,
                               (const uint32_t *)((const uint8_t *)data +
                                                  vv__loader_gradient_offset(r->loader)));
    vv__loader_unpin(r->loader, id);
    r->slot_brick[slot] = (int32_t)id;
    r->brick_slot[id] = slot;
    r->slot_used[slot] = r->frame;
    r->slot_pinned[slot] = (uint8_t)pin;
    return 1;
}

/* The coarsest levels go in before the first frame, so that it has no holes. */
static int preload(vv_renderer *r, vv_error *err)
{
    const vv__octree *o = &r->oct;
    int lowest = o->levels - r->desc.top_levels;
    lowest = lowest < 0 ? 0 : lowest;
    for (int l = o->levels - 1; l >= lowest; l--) {
        const uint32_t *g = o->grid[l];
        for (uint32_t z = 0; z < g[2]; z++)
            for (uint32_t y = 0; y < g[1]; y++)
                for (uint32_t x = 0; x < g[0]; x++) {
                    uint32_t id = vv__brick_id(o, l, x, y, z);
                    if (o->lo[id] == o->hi[id] || r->brick_slot[id] >= 0)
                        continue;
                    if (vv__loader_load_now(r->loader, id, err) != VV_OK) {
                        /* A bad top brick: warn and draw without it. */
                        vv_log_error("warning: %s: %s", vv_store_path(r->world.volumes[0].store),
                                     err->msg);
                        vv_error_clear(err);
                        continue;
                    }
                    if (upload(r, id, 1) < 0)
                        return VV_OK; /* the atlas is full of top levels */
                }
    }
    return VV_OK;
}

/* PARC: classify the cells of the level, rasterise their faces into the depth buffers. */
static int parc_pass(vv_renderer *r, const vv__cam *cam, const vv_render_settings *s,
                     const vv_store_meta *m, float *tmax, vv_frame_stats *st, vv_error *err)
{
    const vv_volume_desc *vd = &r->world.volumes[0];
    int rc;
    if (r->parc == NULL && (rc = vv__parc_create(&r->parc, vd->store, &r->oct, err)) != VV_OK)
        return rc;
    vv__place pl;
    vv__place_make(&pl, vd, m);
    vv__parc_desc pd = {.level = s->parc, .mode = (int)s->mode, .tf = vd->tf,
                        .iso = (float)s->iso, .place = &pl};
    memcpy(pd.eye, cam->eye, sizeof pd.eye);
    double t0 = vv_now();
    int nb = 0;
    if ((rc = vv__parc_boxes(r->parc, &pd, &r->parc_boxes, &nb, &r->parc_cap, err)) != VV_OK)
        return rc;
    st->ms_cells = (vv_now() - t0) * 1e3;
    /* Depth 1 lies beyond the farthest corner of the volume (and its margin). */
    double far2 = 0;
    for (int k = 0; k < 8; k++) {
        double c[3], q[3], q2 = 0;
        for (int a = 0; a < 3; a++)
            c[a] = (k >> a) & 1 ? (double)m->dims[a] + 1 : -1.0;
        vv__place_point(pl.v2w, c, q);
        for (int a = 0; a < 3; a++)
            q2 += (q[a] - cam->eye[a]) * (q[a] - cam->eye[a]);
        far2 = q2 > far2 ? q2 : far2;
    }
    *tmax = (float)(sqrt(far2) * 1.01);
    if ((rc = vv__gl_parc(r->gl, cam, &pl, r->parc_boxes, nb, *tmax, &st->ms_poly, err)) !=
        VV_OK)
        return rc;
    st->parc_level = s->parc < vv__parc_max_level(&r->oct) ? s->parc : vv__parc_max_level(&r->oct);
    st->parc_boxes = nb;
    return VV_OK;
}

int vv_renderer_frame(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                      vv_image *out, vv_frame_stats *st, vv_error *err)
{
    double t_start = vv_now();
    memset(st, 0, sizeof *st);
    r->frame++;
    if (!r->preloaded) {
        int rc = preload(r, err);
        if (rc != VV_OK)
            return rc;
        r->preloaded = 1;
    }
    const vv_volume_desc *vd = &r->world.volumes[0];
    const vv_store_meta *m = vv_store_meta_get(vd->store);
    int lmode = s->labels;
    if ((s->parc >= 0 || s->brute) && lmode != VV_LABELS_NONE)
        return vv_error_set(err, VV_EINVAL, 0, "%s: PARC and brute force draw the scan, not "
                            "label modes", vv_store_path(vd->store));
    if (lmode != VV_LABELS_NONE) {
        if (r->labels == 0)
            return vv_error_set(err, VV_EINVAL, 0,
                                vd->lut ? "%s: the store has no label channel"
                                        : "%s: label modes need the volume's label table",
                                vv_store_path(vd->store));
        if ((lmode == VV_LABELS_COMPARE || s->label_channel == VV_CH_LABEL2) && r->labels < 2)
            return vv_error_set(err, VV_EINVAL, 0, "%s: the store has no label2 channel",
                                vv_store_path(vd->store));
    }
    vv__cut_desc cd = {.o = &r->oct,
                       .lab = r->labels ? &r->loct : NULL,
                       .lab2 = r->labels > 1 ? &r->loct2 : NULL,
                       .labels = lmode,
                       .label_comp = s->label_channel == VV_CH_LABEL2,
                       .lut = vd->lut,
                       .tf = vd->tf,
                       .mode = (int)s->mode,
                       .iso = (float)s->iso,
                       .brute = s->brute,
                       .pixel_error = s->pixel_error,
                       .view = v,
                       .slot_of = slot_of,
                       .slot_drawn = slot_drawn,
                       .ctx = r};
    r->cur = s;
    vv__gl_atlas_slots(r->gl, cd.atlas_slots);
    vv__place place;
    vv__place_make(&place, vd, m);
    cd.place = &place;
    vv__cuts cuts;
    vv__cuts_setup(&cuts, &r->world, 0);
    cd.cuts = &cuts;
    double t0 = vv_now();
    int rc = vv__cut_build(&r->cut, &cd, err);
    if (rc != VV_OK)
        return rc;
    /* A cut that wants more bricks than the atlas can hold would end as a patchwork of
     * levels: coarsen it (a larger pixel error) until it fits. */
    int free_slots = r->nslots;
    for (int i = 0; i < r->nslots; i++)
        free_slots -= r->slot_pinned[i];
    for (int k = 0; k < 12 && r->cut.nwant > free_slots; k++) {
        cd.pixel_error = cd.pixel_error > 0 ? cd.pixel_error * 1.5 : 0.5;
        if ((rc = vv__cut_build(&r->cut, &cd, err)) != VV_OK)
            return rc;
    }
    st->pixel_error = cd.pixel_error;
    st->ms_select = (vv_now() - t0) * 1e3;
    /* Residency and uploads: bricks drawn keep their slots; visible missing ones come in. */
    t0 = vv_now();
    int uploads = 0, missing_visible = 0, atlas_full = 0, failed = 0;
    /* With too few slots for everything, coarse and near leaves get theirs first. */
    vv__want_sort(r->cut.want, r->cut.nwant);
    int nreq = 0;
    vv__want *req = malloc((size_t)(r->cut.nwant + 1) * sizeof *req);
    for (int i = 0; i < r->cut.nwant; i++) {
        uint32_t id = r->cut.want[i].brick_id;
        int slot = r->brick_slot[id];
        if (slot >= 0) {
            r->slot_used[slot] = r->frame;
            continue;
        }
        /* Occlusion: only bricks that rays reached in the previous frame are fetched. */
        if (r->reached[id] == 0 || r->reached[id] + 1 < r->frame)
            continue;
        /* A bad brick stays drawn by its ancestor. */
        if (vv__loader_failed(r->loader, id)) {
            failed++;
            continue;
        }
        missing_visible++;
        if (uploads < r->desc.max_uploads && !atlas_full) {
            int u = upload(r, id, 0);
            if (u > 0) {
                uploads++;
                continue;
            }
            if (u < 0) {
                atlas_full = 1;
                continue;
            }
        }
        if (req && !atlas_full)
            req[nreq++] = r->cut.want[i];
    }
    if (req)
        vv__loader_request(r->loader, req, nreq);
    free(req);
    st->ms_upload = (vv_now() - t0) * 1e3;
    if (uploads > 0) {
        rc = vv__cut_build(&r->cut, &cd, err);
        if (rc != VV_OK)
            return rc;
    }
    t0 = vv_now();
    vv__cam cam;
    vv__cam_setup(&cam, v);
    vv__shade sh;
    vv__shade_setup(&sh, &r->world, s);
    size_t px = (size_t)v->width * v->height * 4;
    if (out) {
        if (r->rgba_cap < px) {
            free(r->rgba);
            r->rgba = malloc(px * sizeof(float));
            r->rgba_cap = r->rgba ? px : 0;
            if (r->rgba == NULL)
                return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
    }
    int outline = lmode == VV_LABELS_OUTLINE && out;
    if (outline) {
        free(r->ids);
        r->ids = malloc((size_t)v->width * v->height * sizeof *r->ids);
        if (r->ids == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    /* Label surfaces and outlines look at voxels the scan's TF hides: no leaping there. */
    int leap = !s->brute &&
               (lmode == VV_LABELS_NONE || lmode == VV_LABELS_TINT || lmode == VV_LABELS_MASK);
    st->parc_level = -1;
    float tmax = 0;
    if (s->parc >= 0 && cam.type != 2) {
        if ((rc = parc_pass(r, &cam, s, m, &tmax, st, err)) != VV_OK)
            return rc;
    }
    vv__gl_frame f = {.cam = &cam,
                      .sh = &sh,
                      .nodes = r->cut.nodes,
                      .nnodes = r->cut.n,
                      .tf_table = vv_tf_table(vd->tf),
                      .place = &place,
                      .B = (int)m->brick,
                      .A = (int)m->apron,
                      .cell_edge = leap ? r->cell_edge : 0,
                      .label_table = lmode ? vv_label_lut_table(vd->lut) : NULL,
                      .label_version = lmode ? vv__label_lut_version(vd->lut) : 0,
                      .ids_out = outline ? r->ids : NULL,
                      .gradients = r->gradients,
                      .gradient_scale = (float)(m->ch[VV_CH_GRADIENT].gradient_max / 2048.0),
                      .total_bricks = r->oct.total,
                      .brute = s->brute,
                      .parc = st->parc_level >= 0,
                      .parc_tmax = tmax,
                      .frame = r->frame};
    for (int a = 0; a < 3; a++)
        f.dims[a] = (float)m->dims[a];
    st->ms_encode = (vv_now() - t0) * 1e3;
    rc = vv__gl_render(r->gl, &f, out ? r->rgba : NULL, r->reached, &st->ms_gpu, err);
    if (rc != VV_OK)
        return rc;
    if (out) {
        out->width = v->width;
        out->height = v->height;
        out->rgba = malloc(px * sizeof(float));
        if (out->rgba == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        memcpy(out->rgba, r->rgba, px * sizeof(float));
        if (outline)
            vv__outline_apply(out, r->ids, vd->lut);
    }
    int used = 0;
    for (int i = 0; i < r->nslots; i++)
        used += r->slot_brick[i] >= 0;
    /* Converged: every leaf the rays reached this frame is drawn with its own brick. */
    int missing_reached = 0;
    for (int i = 0; i < r->cut.nwant; i++) {
        uint32_t id = r->cut.want[i].brick_id;
        if (r->brick_slot[id] < 0 && r->reached[id] == r->frame &&
            !vv__loader_failed(r->loader, id))
            missing_reached++;
    }
    st->frame = (int)r->frame;
    st->leaves = r->cut.leaves;
    st->empty_leaves = r->cut.empty_leaves;
    st->desired = r->cut.nwant;
    st->resident = r->cut.resident;
    st->holes = r->cut.holes;
    st->finest_level = r->cut.finest;
    st->coarsest_level = r->cut.coarsest;
    st->uploads = uploads;
    st->requests = nreq;
    st->atlas_full = atlas_full;
    st->pending = vv__loader_pending(r->loader);
    st->loads = vv__loader_loads(r->loader);
    st->cpu_bytes = vv__loader_bytes(r->loader);
    st->gpu_slots_used = used;
    st->gpu_slots = r->nslots;
    st->converged = missing_reached == 0 && missing_visible == 0 && uploads == 0;
    st->failed = failed;

    st->samples = r->reached[r->oct.total];
    st->ms_total = (vv_now() - t_start) * 1e3;
    return VV_OK;
}

int vv_renderer_converge(vv_renderer *r, const vv_view *v, const vv_render_settings *s,
                         double max_wait_s, vv_image *out, vv_frame_stats *st, vv_error *err)
{
    double t0 = vv_now();
    int stuck = 0;
    out->rgba = NULL;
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
        /* The working set can only get further once loads land. */
        if (st->uploads == 0 && !st->atlas_full && (st->pending > 0 || st->requests > 0)) {
            if (st->pending > 0)
                vv__loader_wait(r->loader, 0.05);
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
