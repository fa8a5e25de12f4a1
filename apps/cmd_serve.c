/* volvault serve: an HTTP server (libmicrohttpd) that renders the stores named at start on
 * the GPU for the browser viewer it ships (docs/SERVE.md).
 *
 * Threads: libmicrohttpd runs a thread per connection; each store has one render thread
 * owning its GPU renderer (one working set shared by every client of that store). A client
 * has at most one frame waiting: a newer request supersedes the waiting one, which is
 * answered 409 at once. Slices and probes are read on the connection's thread.
 * Under mpirun, rank 0 serves; the other ranks' main threads take each frame rank 0 sends
 * and hand it to that store's render thread, and all ranks draw and composite it. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <jansson.h>
#include <limits.h>
#include <math.h>
#include <microhttpd.h>
#include <netinet/in.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cli.h"
#include "render_cli.h"
#include "serve.h"
#include "vv_mpi.h"

const char vv_usage_serve[] =
    "usage: volvault serve STORE|WORLD.json [STORE2|WORLD2.json ...] [options]\n"
    "\n"
    "Serves the browser viewer and renders the stores on this machine's GPU (llvmpipe where\n"
    "there is none): open the printed address in a browser. Each client has its own view;\n"
    "frames are rendered at half resolution while the view moves and refined when it stops.\n"
    "Only the page, its script and its API are served, and only the stores named here. A\n"
    "world file (docs/WORLD.md) is served as one entry with all its volumes, lights, cuts and\n"
    "surfaces: a TF from the viewer replaces every volume's, label modes and overrides apply\n"
    "to each volume with labels (after the file's own), the viewer's cuts join the world's;\n"
    "slices, probes and the listed grid are its first volume's.\n"
    "  --port P           TCP port (default 8080; 0 picks a free one)\n"
    "  --bind ADDR        address to listen on (default 127.0.0.1); any other address needs\n"
    "                     --token\n"
    "  --token T          a secret every request must carry (the page passes it on from the\n"
    "                     address ?token=T)\n"
    "  --cpu-cache B      each store's CPU brick cache (default 1G)\n"
    "  --gpu-cache B      each store's GPU brick atlas (default 512M)\n"
    "  --max-wait S       longest a refined frame waits for its bricks (default 10)\n"
    "  --clients N        most clients with a view at once (default 64)\n"
    "  --gpu N            EGL device index (default: the first)\n"
    "  --verbose          a line per request on stderr\n"
    "Under mpirun (mpirun -np N volvault serve ..., N a power of two) rank 0 serves and every\n"
    "rank draws its region of each frame, composited sort-last (docs/SCALE.md); the ray\n"
    "tracer and outlines are refused there.\n";

extern const char vv__web_index_html[], vv__web_viewer_js[], vv__web_viewer_css[];

enum { J_QUEUED = 0, J_RUNNING, J_DONE };

typedef struct job {
    vv_serve_state st;
    int client;
    int state;
    int status;    /* HTTP status of the answer */
    uint8_t *body; /* image or error text */
    size_t len;
    const char *ctype;
    char info[640];   /* X-VV-Frame: the frame's JSON summary */
    int pick, px, py; /* /api/pick: what pixel (px, py) of the view shows, not a frame */
    char *state_json; /* on several ranks: the view state as sent, for the other ranks */
    size_t state_len;
    struct job *next; /* in its store's queue */
} job;

typedef struct client {
    char id[40];
    double last_seen;
    job *queued; /* its frame waiting for the render thread, at most one */
    int running; /* a frame of it is being rendered */
    uint64_t frames;
} client;

struct server;

typedef struct sstore {
    struct server *srv;
    int index;
    const char *path;
    vv_store *s;              /* a world's first volume's */
    vv_world_file *wf;        /* a world file, or NULL */
    const vv_store_meta *m;
    uint64_t *hist;
    /* The label list /api/labels pages through, by id: the table's entries, or without one
     * the ids an 8- or 16-bit channel holds (from its histogram). */
    vv_label *list;
    size_t nlist;
    char *info_json; /* /api/stores entry */
    /* render thread */
    pthread_t thread;
    int started, ready, failed;
    char fail_msg[600];
    pthread_cond_t wake;
    job *head, *tail;
    vv_renderer *r;
    vv_label_lut *lut; /* the render thread's, NULL without labels */
    vv_tf *tf_default;
    double iso_default;
    /* On several ranks: this rank's region of the frame being drawn (render thread). */
    vv_mpi_part part;
    int split;
} sstore;

typedef struct server {
    sstore *stores;
    int nstores;
    const char *token;
    int verbose, max_clients, gpu;
    double max_wait;
    uint64_t cpu_cache, gpu_cache;
    pthread_mutex_t mu;
    pthread_cond_t done; /* a job finished */
    int stop;
    client *clients;
    uint64_t requests, superseded;
    /* Under mpirun (docs/SCALE.md): rank 0 serves HTTP and its render threads send each
     * frame's view state to the other ranks, which draw their regions of it; one frame at a
     * time (mpi_mu, rank 0). */
    int rank, ranks;
    pthread_mutex_t mpi_mu;
} server;

enum { MPI_CMD_STOP = 0, MPI_CMD_FRAME = 1 };

/* Frames and slices are composited over black. */
static const double black[3] = {0, 0, 0};

/* ---- the render threads ---------------------------------------------------------------- */

/* A world file's world with every label table in place (label modes can be asked). */
static void world_with_labels(const sstore *ss, vv_world *w)
{
    *w = ss->wf->world;
    for (int i = 0; i < w->volume_count; i++)
        w->volumes[i].lut = ss->wf->lut[i];
}

static int sstore_setup(sstore *ss, vv_error *err)
{
    server *srv = ss->srv;
    int rc = vv_tf_default(&ss->tf_default, ss->m, ss->hist, err);
    if (rc == VV_OK && ss->m->ch[VV_CH_LABEL].present && ss->wf == NULL)
        rc = vv_label_lut_create(&ss->lut, ss->m, NULL, err);
    if (rc != VV_OK)
        return rc;
    vv_world w;
    vv_world_single(&w, ss->s, ss->tf_default);
    w.volumes[0].lut = ss->lut;
    if (ss->wf)
        world_with_labels(ss, &w);
    vv_renderer_desc d = {.cpu_cache_bytes = srv->cpu_cache,
                          .gpu_cache_bytes = srv->gpu_cache,
                          .gpu_index = srv->gpu};
    rc = vv_renderer_create(&ss->r, &w, &d, err);
    ss->iso_default = vv_hist_percentile(ss->m, ss->hist, 0.5);
    return rc;
}

/* The client's queued frame was taken or superseded: a newer one waits. */
static int superseded(server *srv, const job *j)
{
    pthread_mutex_lock(&srv->mu);
    int newer = srv->clients[j->client].queued != NULL || srv->stop;
    pthread_mutex_unlock(&srv->mu);
    return newer;
}

static int others_waiting(server *srv, const sstore *ss)
{
    pthread_mutex_lock(&srv->mu);
    int w = ss->head != NULL;
    pthread_mutex_unlock(&srv->mu);
    return w;
}

/* On several ranks, after each rank drew its region: every rank's status, then the images
 * composited into rank 0's; converged when every rank's region is. */
static int mpi_finish(sstore *ss, const vv_view *v, int rc, vv_image *img, vv_frame_stats *fst,
                      vv_error *err)
{
    int f[2] = {rc != VV_OK, !fst->converged};
    if (vv_mpi_max_ints(f, 2) != VV_OK)
        vv_mpi_abort(1);
    if (f[0])
        return rc != VV_OK ? rc
                           : vv_error_set(err, VV_EIO, 0, "another rank failed to draw the frame");
    uint64_t b = 0;
    double ms = 0;
    rc = vv_mpi_composite(&ss->part, v, img, &b, &ms, err);
    fst->converged = !f[1];
    return rc;
}

/* Rank 0's choice, on every rank. */
static int mpi_choice(int v)
{
    if (vv_mpi_bcast(&v, sizeof v) != VV_OK)
        vv_mpi_abort(1);
    return v;
}

/* One image of the job's view with settings s: a single frame while interacting, else
 * frames until the working set converged, the time is up or a newer view waits. On several
 * ranks each turn is drawn by every rank and composited, and rank 0 decides whether another
 * follows. */
static int draw_frames(sstore *ss, const job *j, const vv_view *v, const vv_render_settings *s,
                       vv_image *img, vv_frame_stats *fst, vv_error *err)
{
    server *srv = ss->srv;
    if (ss->split) {
        if (j->st.quality != VV_Q_FINAL) {
            int rc = j->st.quality == VV_Q_INTERACTIVE
                         ? vv_renderer_frame(ss->r, v, s, img, fst, err)
                         : vv_renderer_converge(ss->r, v, s, srv->max_wait, img, fst, err);
            return mpi_finish(ss, v, rc, img, fst, err);
        }
        double t0 = vv_now();
        for (;;) {
            int quick = mpi_choice(srv->rank == 0 && others_waiting(srv, ss));
            int rc = vv_renderer_converge(ss->r, v, s, quick ? 0.25 : 1.0, img, fst, err);
            rc = mpi_finish(ss, v, rc, img, fst, err);
            int stop = srv->rank == 0 && (rc != VV_OK || fst->converged ||
                                          vv_now() - t0 >= srv->max_wait ||
                                          others_waiting(srv, ss) || superseded(srv, j));
            if (mpi_choice(stop) || rc != VV_OK)
                return rc;
            vv_image_free(img);
        }
    }
    if (j->st.quality == VV_Q_INTERACTIVE)
        return vv_renderer_frame(ss->r, v, s, img, fst, err);
    if (j->st.quality == VV_Q_SCREENSHOT)
        return vv_renderer_converge(ss->r, v, s, srv->max_wait, img, fst, err);
    double t0 = vv_now();
    for (;;) {
        /* Short turns while other clients wait, so that one refinement does not hold them. */
        double turn = others_waiting(srv, ss) ? 0.25 : 1.0;
        int rc = vv_renderer_converge(ss->r, v, s, turn, img, fst, err);
        if (rc != VV_OK || fst->converged || vv_now() - t0 >= srv->max_wait ||
            others_waiting(srv, ss) || superseded(srv, j))
            return rc;
        vv_image_free(img);
    }
}

/* The same, then a warning line for each brick that could not be read (drawn from its
 * ancestor). */
static int draw_once(sstore *ss, const job *j, const vv_view *v, const vv_render_settings *s,
                     vv_image *img, vv_frame_stats *fst, vv_error *err)
{
    int rc = draw_frames(ss, j, v, s, img, fst, err);
    vv_print_failures(ss->r);
    return rc;
}

/* One side of a comparison: drawn as a single view; converged only when both sides are. */
typedef struct side_ctx {
    sstore *ss;
    const job *j;
    vv_frame_stats *fst;
    int converged;
} side_ctx;

static int draw_side(void *ctx, const vv_view *v, const vv_render_settings *s, vv_image *img,
                     vv_error *err)
{
    side_ctx *c = ctx;
    int rc = draw_once(c->ss, c->j, v, s, img, c->fst, err);
    c->converged &= c->fst->converged;
    return rc;
}

static int draw_view(sstore *ss, const job *j, const vv_view *v, const vv_render_settings *s,
                     vv_image *img, vv_frame_stats *fst, vv_error *err)
{
    const vv_serve_state *st = &j->st;
    if (!st->compare)
        return draw_once(ss, j, v, s, img, fst, err);
    side_ctx c = {ss, j, fst, 1};
    int rc =
        vv_draw_compare(draw_side, &c, v, s, st->compare, st->side, st->compare_param, img, err);
    fst->converged = c.converged;
    return rc;
}

/* A screenshot in tiles of at most VV_SERVE_TILE pixels, each an off-axis part of the view,
 * so that memory does not grow with the requested size. */
static int draw_tiled(sstore *ss, const job *j, const vv_view *v, const vv_render_settings *s,
                      uint8_t *rgb, int *out_w, vv_frame_stats *fst, vv_error *err)
{
    int W = v->width, H = v->height, nx = (W + VV_SERVE_TILE - 1) / VV_SERVE_TILE;
    int ny = (H + VV_SERVE_TILE - 1) / VV_SERVE_TILE, rc = VV_OK, converged = 1;
    int scale = j->st.compare == 1 ? 2 : 1; /* side by side: twice as wide */
    *out_w = W * scale;
    for (int ty = 0; ty < ny && rc == VV_OK; ty++)
        for (int tx = 0; tx < nx && rc == VV_OK; tx++) {
            int x0 = tx * W / nx, x1 = (tx + 1) * W / nx, y0 = ty * H / ny, y1 = (ty + 1) * H / ny;
            vv_view t = *v;
            t.width = x1 - x0;
            t.height = y1 - y0;
            double fy = (double)(y1 - y0) / H;
            if (v->ortho)
                t.ortho_height = v->ortho_height * fy;
            else
                t.fov_deg = 2 * atan(tan(0.5 * v->fov_deg * M_PI / 180) * fy) * 180 / M_PI;
            t.shift[0] = (-1.0 + (double)(x0 + x1) / W) * W / (x1 - x0);
            t.shift[1] = (1.0 - (double)(y0 + y1) / H) * H / (y1 - y0);
            vv_image img = {0};
            rc = draw_view(ss, j, &t, s, &img, fst, err);
            converged &= fst->converged;
            if (rc != VV_OK || ss->srv->rank > 0) {
                vv_image_free(&img); /* the other ranks keep a part of the rows */
                continue;
            }
            uint8_t *part = malloc((size_t)img.width * (size_t)img.height * 3);
            if (part == NULL) {
                vv_image_free(&img);
                rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                break;
            }
            vv_image_to_rgb8(&img, black, part);
            /* Side by side: the tile's two halves go to the two halves of the image. */
            int tw = t.width;
            for (int y = 0; y < t.height; y++)
                for (int half = 0; half < scale; half++)
                    memcpy(rgb + ((size_t)(y0 + y) * (size_t)*out_w + (size_t)half * W + x0) * 3,
                           part + ((size_t)y * (size_t)img.width + (size_t)half * tw) * 3,
                           (size_t)tw * 3);
            free(part);
            vv_image_free(&img);
        }
    fst->converged = converged;
    return rc;
}

static void job_fail(job *j, int status, const char *msg)
{
    free(j->body);
    size_t n = strlen(msg);
    j->body = malloc(n + 2);
    if (j->body) {
        memcpy(j->body, msg, n);
        j->body[n] = '\n';
        j->len = n + 1;
    } else {
        j->len = 0;
    }
    j->ctype = "text/plain; charset=utf-8";
    j->status = status;
}

/* A world file's frame: the viewer's TF parsed for each store (into tfs, owned), label
 * overrides after the file's own on each table, shading off where the viewer turns it off,
 * the viewer's cuts after the world's. */
static int world_job(sstore *ss, const vv_serve_state *st, vv_world *w, vv_tf **tfs,
                     vv_error *err)
{
    vv_world_file *wf = ss->wf;
    world_with_labels(ss, w);
    int rc = VV_OK, labelled = 0;
    for (int i = 0; i < w->volume_count && rc == VV_OK; i++) {
        vv_volume_desc *v = &w->volumes[i];
        labelled |= v->lut != NULL;
        if (wf->luts[i]) {
            vv_label_lut_reset(wf->luts[i]);
            if (wf->labels_spec[i])
                rc = vv_label_lut_apply(wf->luts[i], wf->labels_spec[i], err);
            if (rc == VV_OK && st->labels_spec[0])
                rc = vv_label_lut_apply(wf->luts[i], st->labels_spec, err);
        }
        if (rc == VV_OK && st->tf_json) {
            /* One TF per store: the viewer's is in the units of each. */
            int k = 0;
            while (k < i && w->volumes[k].store != v->store)
                k++;
            if (k < i) {
                v->tf = w->volumes[k].tf;
            } else {
                rc = vv_tf_parse(&tfs[i], st->tf_json, strlen(st->tf_json), "tf",
                                 vv_store_meta_get(v->store), i == 0 ? ss->hist : NULL, err);
                v->tf = tfs[i];
            }
        }
        if (!st->shading)
            v->shading = 0;
    }
    if (rc == VV_OK && !labelled && (st->s.labels != VV_LABELS_NONE || st->compare))
        rc = vv_error_set(err, VV_EINVAL, 0, "labels: no volume of the world has a label "
                          "channel");
    for (int k = 0; k < st->cut_count && w->cut_count < VV_MAX_CUTS; k++)
        w->cuts[w->cut_count++] = st->cuts[k];
    for (int k = 0; k < w->mesh_count; k++)
        if (st->mesh_off >> k & 1)
            w->meshes[k].hidden = 1;
    return rc;
}

/* /api/pick's answer: what the pixel shows, as JSON (docs/SERVE.md). */
static void pick_job(sstore *ss, job *j, const vv_world *w, const vv_view *v, vv_error *err,
                     int *rc)
{
    vv_pick pk;
    if ((*rc = vv_renderer_pick(ss->r, v, j->px, j->py, 0.5, &pk, err)) != VV_OK)
        return;
    static const char *const kinds[] = {"none", "volume", "surface", "mesh"};
    json_t *o = json_pack("{s:s,s:i}", "hit", kinds[pk.kind], "index", pk.index);
    if (pk.kind != VV_PICK_NONE) {
        json_object_set_new(o, "world", json_pack("[f,f,f]", pk.world[0], pk.world[1],
                                                  pk.world[2]));
        json_object_set_new(o, "distance", json_real(pk.distance));
    }
    const char *name = "";
    if (pk.kind == VV_PICK_VOLUME) {
        const vv_store_meta *m = vv_store_meta_get(w->volumes[pk.index].store);
        const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
        json_object_set_new(o, "voxel", json_pack("[I,I,I]", (json_int_t)pk.voxel[0],
                                                  (json_int_t)pk.voxel[1],
                                                  (json_int_t)pk.voxel[2]));
        json_object_set_new(o, "value", json_real(pk.value * ci->scale + ci->offset));
        name = ss->wf ? ss->wf->name[pk.index] : "";
    } else if (pk.kind == VV_PICK_SURFACE) {
        name = w->surfaces[pk.index].name;
    } else if (pk.kind == VV_PICK_MESH) {
        name = w->meshes[pk.index].name;
        json_object_set_new(o, "triangles",
                            json_integer((json_int_t)(w->meshes[pk.index].geom
                                                          ? w->meshes[pk.index].geom->nt
                                                          : 0)));
    }
    json_object_set_new(o, "name", json_string(name));
    char *txt = json_dumps(o, JSON_COMPACT);
    json_decref(o);
    if (txt == NULL) {
        *rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        return;
    }
    j->len = strlen(txt);
    j->body = (uint8_t *)txt;
    j->ctype = "application/json";
    j->status = 200;
}

static void render_job(sstore *ss, job *j)
{
    vv_serve_state *st = &j->st;
    vv_error err = {0};
    vv_tf *tf = NULL;
    vv_tf *tfs[VV_MAX_VOLUMES] = {0};
    int rc = VV_OK;
    vv_world w;
    if (ss->wf) {
        rc = world_job(ss, st, &w, tfs, &err);
    } else {
        if (st->tf_json)
            rc = vv_tf_parse(&tf, st->tf_json, strlen(st->tf_json), "tf", ss->m, ss->hist,
                             &err);
        if (rc == VV_OK && ss->lut) {
            vv_label_lut_reset(ss->lut);
            if (st->labels_spec[0])
                rc = vv_label_lut_apply(ss->lut, st->labels_spec, &err);
        } else if (rc == VV_OK && (st->s.labels != VV_LABELS_NONE || st->compare)) {
            rc = vv_error_set(&err, VV_EINVAL, 0, "labels: the store has no label channel");
        }
        vv_world_single(&w, ss->s, tf ? tf : ss->tf_default);
        w.volumes[0].lut = ss->lut;
        w.volumes[0].shading = st->shading;
        memcpy(w.cuts, st->cuts, sizeof st->cuts);
        w.cut_count = st->cut_count;
    }
    if (rc == VV_OK)
        rc = vv_renderer_set_world(ss->r, &w, &err);
    vv_view v = st->view;
    double lo[3], hi[3], diag = 0;
    vv_world_box(&w, lo, hi);
    for (int a = 0; a < 3; a++)
        diag += (hi[a] - lo[a]) * (hi[a] - lo[a]);
    if (st->have_orbit)
        vv_view_orbit(&v, lo, hi, st->orbit[0], st->orbit[1], st->orbit[2]);
    if (v.ortho && v.ortho_height <= 0) /* an orthographic camera without a height */
        v.ortho_height = sqrt(diag);
    vv_render_settings s = st->s;
    const vv_channel_info *ci = &ss->m->ch[VV_CH_SCALAR];
    s.iso = st->have_iso ? (st->iso_value - ci->offset) / (ci->scale != 0 ? ci->scale : 1)
                         : ss->iso_default;
    /* The ray tracer draws the still frames; moving ones are cast. */
    s.trace = st->trace && st->quality != VV_Q_INTERACTIVE;
    if (st->quality == VV_Q_INTERACTIVE) {
        /* Half the pixels each way, and a coarser cut of the octree. */
        v.width = v.width / 2 > 16 ? v.width / 2 : 16;
        v.height = v.height / 2 > 16 ? v.height / 2 : 16;
        s.pixel_error = s.pixel_error > 0 ? s.pixel_error * 2 : 1;
    }
    server *srv = ss->srv;
    ss->split = srv->ranks > 1 && !j->pick;
    if (ss->split) {
        /* Every rank draws its region of this frame (the same checks give the same answer on
         * each; a failure of one is every rank's). */
        if (rc == VV_OK && !vv_mpi_draws(&s, st->compare, st->side))
            rc = vv_error_set(&err, VV_EINVAL, 0, "on %d ranks %s (serve it alone)", srv->ranks,
                              VV_MPI_UNDRAWN);
        if (rc == VV_OK)
            rc = vv_mpi_partition(&w, &ss->part, &s, &err);
        int f = rc != VV_OK;
        if (vv_mpi_max_ints(&f, 1) != VV_OK)
            vv_mpi_abort(1);
        if (f && rc == VV_OK)
            rc = vv_error_set(&err, VV_EIO, 0, "another rank could not set up the frame");
    }
    if (rc == VV_OK && j->pick) {
        pick_job(ss, j, &w, &v, &err, &rc);
        vv_tf_destroy(tf);
        for (int i = 0; i < VV_MAX_VOLUMES; i++)
            vv_tf_destroy(tfs[i]);
        if (rc != VV_OK)
            job_fail(j, rc == VV_EINVAL ? 400 : 500, err.msg);
        return;
    }
    vv_frame_stats fst = {0};
    uint8_t *rgb = NULL;
    int out_w = 0, out_h = v.height;
    double t0 = vv_now();
    if (rc == VV_OK && st->quality == VV_Q_SCREENSHOT) {
        size_t n = (size_t)v.width * (st->compare == 1 ? 2 : 1) * (size_t)v.height * 3;
        rgb = srv->rank == 0 ? calloc(n, 1) : NULL; /* the other ranks only draw */
        rc = rgb || srv->rank > 0 ? draw_tiled(ss, j, &v, &s, rgb, &out_w, &fst, &err)
                                  : vv_error_set(&err, VV_ENOMEM, 0, "out of memory");
    } else if (rc == VV_OK) {
        vv_image img = {0};
        rc = draw_view(ss, j, &v, &s, &img, &fst, &err);
        if (rc == VV_OK && srv->rank == 0) {
            out_w = img.width;
            out_h = img.height;
            rgb = malloc((size_t)img.width * (size_t)img.height * 3);
            if (rgb)
                vv_image_to_rgb8(&img, black, rgb);
            else
                rc = vv_error_set(&err, VV_ENOMEM, 0, "out of memory");
        }
        vv_image_free(&img);
    }
    double ms = (vv_now() - t0) * 1e3;
    if (srv->rank > 0) {
        /* Rank 0 answers. */
        free(rgb);
        vv_tf_destroy(tf);
        for (int i = 0; i < VV_MAX_VOLUMES; i++)
            vv_tf_destroy(tfs[i]);
        job_fail(j, rc == VV_OK ? 200 : 500, rc == VV_OK ? "" : err.msg);
        return;
    }
    if (rc == VV_OK) {
        int png = st->png || st->quality == VV_Q_SCREENSHOT;
        rc = png ? vv_encode_png(rgb, out_w, out_h, &j->body, &j->len, &err)
                 : vv_encode_jpeg(rgb, out_w, out_h, st->jpeg_quality, &j->body, &j->len, &err);
        j->ctype = png ? "image/png" : "image/jpeg";
        j->status = 200;
    }
    free(rgb);
    vv_tf_destroy(tf);
    for (int i = 0; i < VV_MAX_VOLUMES; i++)
        vv_tf_destroy(tfs[i]);
    if (rc != VV_OK) {
        job_fail(j,
                 rc == VV_EINVAL || rc == VV_EFORMAT || rc == VV_ENOTFOUND || rc == VV_ERANGE ? 400
                                                                                              : 500,
                 err.msg);
        return;
    }
    static const char *const q[] = {"interactive", "final", "screenshot"};
    snprintf(j->info, sizeof j->info,
             "{\"quality\":\"%s\",\"width\":%d,\"height\":%d,\"ms\":%.1f,\"converged\":%s,"
             "\"pending\":%d,\"finest_level\":%d,\"coarsest_level\":%d,\"pixel_error\":%g,"
             "\"leaves\":%d,\"desired\":%d,\"resident\":%d,\"loads\":%llu,\"gpu_slots_used\":%d,"
             "\"gpu_slots\":%d,\"cpu_bytes\":%llu,\"samples\":%llu,\"ranks\":%d}",
             q[st->quality], out_w, out_h, ms, fst.converged ? "true" : "false", fst.pending,
             fst.finest_level, fst.coarsest_level, fst.pixel_error, fst.leaves, fst.desired,
             fst.resident, (unsigned long long)fst.loads, fst.gpu_slots_used, fst.gpu_slots,
             (unsigned long long)fst.cpu_bytes, (unsigned long long)fst.samples, srv->ranks);
}

static void *render_main(void *arg)
{
    sstore *ss = arg;
    server *srv = ss->srv;
    vv_error err = {0};
    int rc = sstore_setup(ss, &err);
    pthread_mutex_lock(&srv->mu);
    ss->ready = 1;
    ss->failed = rc != VV_OK;
    if (rc != VV_OK)
        snprintf(ss->fail_msg, sizeof ss->fail_msg, "%s", err.msg);
    pthread_cond_broadcast(&srv->done);
    while (rc == VV_OK) {
        while (ss->head == NULL && !srv->stop)
            pthread_cond_wait(&ss->wake, &srv->mu);
        if (srv->stop)
            break;
        job *j = ss->head;
        ss->head = j->next;
        if (ss->head == NULL)
            ss->tail = NULL;
        client *c = &srv->clients[j->client];
        c->queued = NULL;
        c->running = 1;
        j->state = J_RUNNING;
        pthread_mutex_unlock(&srv->mu);
        if (srv->ranks > 1 && srv->rank == 0 && !j->pick) {
            /* The other ranks draw the same frame: its store and view state first. */
            pthread_mutex_lock(&srv->mpi_mu);
            int hdr[3] = {MPI_CMD_FRAME, ss->index, (int)j->state_len};
            if (vv_mpi_bcast(hdr, sizeof hdr) != VV_OK ||
                vv_mpi_bcast(j->state_json, j->state_len) != VV_OK)
                vv_mpi_abort(1);
            render_job(ss, j);
            pthread_mutex_unlock(&srv->mpi_mu);
        } else {
            render_job(ss, j);
        }
        pthread_mutex_lock(&srv->mu);
        c->running = 0;
        c->frames++;
        j->state = J_DONE;
        pthread_cond_broadcast(&srv->done);
    }
    /* Stopping: the renderer goes with the thread its context is current in, and whatever
     * still waits is answered. */
    pthread_mutex_unlock(&srv->mu);
    vv_renderer_destroy(ss->r);
    ss->r = NULL;
    pthread_mutex_lock(&srv->mu);
    for (job *j = ss->head; j; j = j->next) {
        job_fail(j, 503, "the server is stopping");
        j->state = J_DONE;
    }
    ss->head = ss->tail = NULL;
    pthread_cond_broadcast(&srv->done);
    pthread_mutex_unlock(&srv->mu);
    return NULL;
}

/* Queues a frame for its client and waits for it. A frame of the same client still waiting
 * is answered 409 (superseded) at once. */
static void submit(server *srv, job *j)
{
    sstore *ss = &srv->stores[j->st.store];
    pthread_mutex_lock(&srv->mu);
    client *c = &srv->clients[j->client];
    job *old = c->queued;
    if (old) {
        sstore *os = &srv->stores[old->st.store];
        job **pp = &os->head, *prev = NULL;
        while (*pp && *pp != old) {
            prev = *pp;
            pp = &(*pp)->next;
        }
        if (*pp) {
            *pp = old->next;
            if (os->tail == old)
                os->tail = prev;
        }
        job_fail(old, 409, "superseded by a newer view of the same client");
        old->state = J_DONE;
        srv->superseded++;
    }
    c->queued = j;
    j->next = NULL;
    if (ss->tail)
        ss->tail->next = j;
    else
        ss->head = j;
    ss->tail = j;
    pthread_cond_signal(&ss->wake);
    pthread_cond_broadcast(&srv->done);
    while (j->state != J_DONE)
        pthread_cond_wait(&srv->done, &srv->mu);
    pthread_mutex_unlock(&srv->mu);
}

/* The client slot of an id (hex, 8..32 characters), made on first use; the least recently
 * seen idle client gives way when the table is full. -1: bad id, -2: table full. */
static int client_slot(server *srv, const char *id)
{
    size_t n = id ? strlen(id) : 0;
    if (n < 8 || n > 32 || strspn(id, "0123456789abcdefABCDEF") != n)
        return -1;
    pthread_mutex_lock(&srv->mu);
    int found = -1, idle = -1, empty = -1;
    for (int i = 0; i < srv->max_clients; i++) {
        client *c = &srv->clients[i];
        if (c->id[0] == 0) {
            if (empty < 0)
                empty = i;
        } else if (strcmp(c->id, id) == 0) {
            found = i;
            break;
        } else if (!c->queued && !c->running &&
                   (idle < 0 || c->last_seen < srv->clients[idle].last_seen)) {
            idle = i;
        }
    }
    if (found < 0 && (found = empty >= 0 ? empty : idle) >= 0) {
        memset(&srv->clients[found], 0, sizeof srv->clients[found]);
        snprintf(srv->clients[found].id, sizeof srv->clients[found].id, "%s", id);
    }
    if (found >= 0)
        srv->clients[found].last_seen = vv_now();
    pthread_mutex_unlock(&srv->mu);
    return found >= 0 ? found : -2;
}

/* ---- store descriptions, slices and probes --------------------------------------------- */

/* Labels in /api/stores (the first page) and at most per /api/labels page. */
#define LABEL_PAGE 256
#define LABEL_PAGE_MAX 2000

static json_t *label_json(const vv_label *lb)
{
    float rgb[3];
    vv_label_palette(lb->id, rgb);
    int c[3];
    for (int k = 0; k < 3; k++)
        c[k] = lb->has_rgb ? lb->rgb[k] : (int)lrintf(rgb[k] * 255);
    return json_pack("{s:I,s:s,s:[iii]}", "id", (json_int_t)lb->id, "name", lb->name, "rgb",
                     c[0], c[1], c[2]);
}

static int cmp_label(const void *a, const void *b)
{
    uint32_t x = ((const vv_label *)a)->id, y = ((const vv_label *)b)->id;
    return x < y ? -1 : x > y;
}

/* The store's label list, by id: its table, or the ids an 8/16-bit label channel holds
 * under their numbers (a 32-bit channel without a table lists nothing; an id is found by
 * number). */
static int label_list(sstore *ss, vv_error *err)
{
    const vv_store_meta *m = ss->m;
    if (m->label_count > 0) {
        ss->list = malloc(m->label_count * sizeof *ss->list);
        if (ss->list == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        memcpy(ss->list, m->labels, m->label_count * sizeof *ss->list);
        ss->nlist = m->label_count;
        qsort(ss->list, ss->nlist, sizeof *ss->list, cmp_label);
        return VV_OK;
    }
    const vv_channel_info *ci = &m->ch[VV_CH_LABEL];
    if (!ci->present || vv_type_size(ci->type) > 2)
        return VV_OK;
    uint64_t *h = calloc(65536, sizeof *h);
    if (h == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    int rc = vv_store_histogram_get(ss->s, VV_CH_LABEL, h, 65536, err);
    size_t n = 0;
    for (uint32_t id = 1; rc == VV_OK && id < 65536; id++)
        n += h[id] > 0;
    ss->list = rc == VV_OK ? calloc(n ? n : 1, sizeof *ss->list) : NULL;
    if (rc == VV_OK && ss->list == NULL)
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    for (uint32_t id = 1; rc == VV_OK && id < 65536; id++)
        if (h[id] > 0) {
            vv_label *lb = &ss->list[ss->nlist++];
            lb->id = id;
            snprintf(lb->name, sizeof lb->name, "label %u", id);
        }
    free(h);
    return rc;
}

/* Whether a label matches a search: its name contains q (case aside), or q is its id. */
static int label_match(const vv_label *lb, const char *q, int qid, uint32_t id)
{
    return q[0] == '\0' || (qid && lb->id == id) || strcasestr(lb->name, q) != NULL;
}


static char *store_info(sstore *ss)
{
    const vv_store_meta *m = ss->m;
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    json_t *o = json_object();
    json_object_set_new(o, "index", json_integer(ss->index));
    json_object_set_new(o, "name", json_string(vv_path_base(ss->path)));
    json_object_set_new(o, "volumes", json_integer(ss->wf ? ss->wf->world.volume_count : 1));
    json_t *ms = json_array();
    for (int k = 0; ss->wf && k < ss->wf->world.mesh_count; k++) {
        const vv_world_mesh *wm = &ss->wf->world.meshes[k];
        json_array_append_new(ms, json_pack("{s:s,s:s,s:I,s:b}", "name", wm->name, "file",
                                            vv_path_base(ss->wf->mesh_path[k]), "triangles",
                                            (json_int_t)(wm->geom ? wm->geom->nt : 0),
                                            "visible", !wm->hidden));
    }
    json_object_set_new(o, "meshes", ms);
    json_object_set_new(
        o, "dims",
        json_pack("[III]", (json_int_t)m->dims[0], (json_int_t)m->dims[1], (json_int_t)m->dims[2]));
    json_object_set_new(o, "spacing",
                        json_pack("[fff]", m->spacing[0], m->spacing[1], m->spacing[2]));
    json_object_set_new(o, "unit", json_string(m->unit));
    json_object_set_new(o, "world", vv_transform_json(&m->world));
    json_object_set_new(o, "levels", json_integer(m->levels));
    json_object_set_new(o, "brick", json_integer(m->brick));
    json_object_set_new(o, "scale", json_real(ci->scale));
    json_object_set_new(o, "offset", json_real(ci->offset));
    json_object_set_new(o, "stored_range", json_pack("[ii]", (int)ci->vmin, (int)ci->vmax));
    json_object_set_new(o, "type_max", json_integer(vv_type_size(ci->type) == 1 ? 255 : 65535));
    json_object_set_new(o, "label", json_boolean(m->ch[VV_CH_LABEL].present));
    json_object_set_new(o, "label2", json_boolean(m->ch[VV_CH_LABEL2].present));
    json_object_set_new(o, "gradients", json_boolean(m->ch[VV_CH_GRADIENT].present));
    /* 256 bins over the stored range for the TF editor, and the default window. */
    json_t *h = json_array();
    uint32_t lo = ci->vmin, hi = ci->vmax > ci->vmin ? ci->vmax : ci->vmin + 1;
    for (int b = 0; b < 256; b++) {
        uint64_t sum = 0;
        uint64_t a = lo + (uint64_t)(hi - lo + 1) * (uint64_t)b / 256;
        uint64_t e = lo + (uint64_t)(hi - lo + 1) * (uint64_t)(b + 1) / 256;
        for (uint64_t v = a; v < e && v < 65536; v++)
            sum += ss->hist[v];
        json_array_append_new(h, json_integer((json_int_t)sum));
    }
    json_object_set_new(o, "histogram", h);
    double wlo = vv_hist_percentile(m, ss->hist, 0.01) * ci->scale + ci->offset;
    double whi = vv_hist_percentile(m, ss->hist, 0.99) * ci->scale + ci->offset;
    json_object_set_new(o, "window",
                        json_pack("[ff]", whi > wlo ? whi - wlo : 1, 0.5 * (whi + wlo)));
    json_object_set_new(o, "median", json_real(ss->iso_default * ci->scale + ci->offset));
    /* The first page of the label list; /api/labels has the rest and searches it. */
    json_t *labels = json_array();
    for (size_t i = 0; i < ss->nlist && i < LABEL_PAGE; i++)
        json_array_append_new(labels, label_json(&ss->list[i]));
    json_object_set_new(o, "labels", labels);
    json_object_set_new(o, "label_total", json_integer((json_int_t)ss->nlist));
    json_object_set_new(o, "label_ids",
                        json_integer(m->ch[VV_CH_LABEL].present &&
                                             vv_type_size(m->ch[VV_CH_LABEL].type) == 4
                                         ? 32
                                         : 16));
    char *text = json_dumps(o, JSON_COMPACT);
    json_decref(o);
    return text;
}

/* ---- HTTP ------------------------------------------------------------------------------ */

typedef struct request {
    char *body;
    size_t len;
    int too_big;
} request;

static enum MHD_Result reply(struct MHD_Connection *conn, int status, const char *ctype, void *body,
                             size_t len, int must_free, const char *frame_info)
{
    struct MHD_Response *r = MHD_create_response_from_buffer(
        len, body, must_free ? MHD_RESPMEM_MUST_FREE : MHD_RESPMEM_PERSISTENT);
    if (r == NULL) {
        if (must_free)
            free(body);
        return MHD_NO;
    }
    MHD_add_response_header(r, "Content-Type", ctype);
    MHD_add_response_header(r, "Cache-Control", "no-store");
    MHD_add_response_header(r, "X-Content-Type-Options", "nosniff");
    if (frame_info && frame_info[0])
        MHD_add_response_header(r, "X-VV-Frame", frame_info);
    enum MHD_Result ok = MHD_queue_response(conn, (unsigned)status, r);
    MHD_destroy_response(r);
    return ok;
}

static enum MHD_Result reply_text(struct MHD_Connection *conn, int status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static enum MHD_Result reply_text(struct MHD_Connection *conn, int status, const char *fmt, ...)
{
    char *text = NULL;
    va_list ap;
    va_start(ap, fmt);
    int n = vasprintf(&text, fmt, ap);
    va_end(ap);
    if (n < 0)
        return MHD_NO;
    return reply(conn, status, "text/plain; charset=utf-8", text, (size_t)n, 1, NULL);
}

static enum MHD_Result reply_json(struct MHD_Connection *conn, json_t *o)
{
    char *text = json_dumps(o, JSON_COMPACT);
    json_decref(o);
    if (text == NULL)
        return reply_text(conn, 500, "out of memory\n");
    return reply(conn, 200, "application/json", text, strlen(text), 1, NULL);
}

/* Constant-time comparison of the token. */
static int token_ok(const server *srv, const char *given)
{
    if (srv->token == NULL)
        return 1;
    if (given == NULL)
        return 0;
    size_t a = strlen(srv->token), b = strlen(given);
    unsigned diff = (unsigned)(a ^ b);
    for (size_t i = 0; i < a; i++)
        diff |= (unsigned char)srv->token[i] ^ (unsigned char)(i < b ? given[i] : 0);
    return diff == 0;
}

static enum MHD_Result api_slice(server *srv, struct MHD_Connection *conn, const request *rq)
{
    json_error_t je;
    json_t *o = json_loadb(rq->body ? rq->body : "", rq->len, JSON_REJECT_DUPLICATES, &je);
    if (!json_is_object(o)) {
        json_decref(o);
        return reply_text(conn, 400, "slice: wants a JSON object (%s)\n", o ? "" : je.text);
    }
    json_int_t store = json_integer_value(json_object_get(o, "store"));
    const char *axis = json_string_value(json_object_get(o, "axis"));
    json_t *jix = json_object_get(o, "index"), *win = json_object_get(o, "window");
    const char *overlay = json_string_value(json_object_get(o, "overlay"));
    const char *spec = json_string_value(json_object_get(o, "spec"));
    const char *channel = json_string_value(json_object_get(o, "channel"));
    json_t *jlv = json_object_get(o, "level");
    char msg[300] = "";
    if (!json_is_integer(json_object_get(o, "store")) || store < 0 || store >= srv->nstores)
        snprintf(msg, sizeof msg, "store: wants 0..%d", srv->nstores - 1);
    else if (axis == NULL || strlen(axis) != 1 || !strchr("xyz", axis[0]))
        snprintf(msg, sizeof msg, "axis: wants x, y or z");
    else if (!json_is_integer(jix) || json_integer_value(jix) < 0 ||
             (uint64_t)json_integer_value(jix) >= srv->stores[store].m->dims[axis[0] - 'x'])
        snprintf(msg, sizeof msg, "index: outside the grid");
    else if (jlv && (!json_is_integer(jlv) || json_integer_value(jlv) < 0 ||
                     json_integer_value(jlv) >= srv->stores[store].m->levels))
        snprintf(msg, sizeof msg, "level: wants 0..%d", srv->stores[store].m->levels - 1);
    else if (spec && strlen(spec) >= VV_SERVE_MAX_SPEC)
        snprintf(msg, sizeof msg, "spec: longer than %d bytes", VV_SERVE_MAX_SPEC - 1);
    else if (win && (!json_is_array(win) || json_array_size(win) != 2 ||
                     !(json_number_value(json_array_get(win, 0)) > 0)))
        snprintf(msg, sizeof msg, "window: wants [width > 0, level]");
    if (msg[0]) {
        json_decref(o);
        return reply_text(conn, 400, "slice: %s\n", msg);
    }
    sstore *ss = &srv->stores[store];
    vv_error err = {0};
    vv_tf *tf = NULL;
    vv_label_lut *lut = NULL;
    int rc = win ? vv_tf_window(&tf, json_number_value(json_array_get(win, 0)),
                                json_number_value(json_array_get(win, 1)), ss->m, &err)
                 : vv_tf_default(&tf, ss->m, ss->hist, &err);
    int ch = -1;
    if (ss->m->ch[VV_CH_LABEL].present && !(channel && strcmp(channel, "none") == 0))
        ch = channel && strcmp(channel, "label2") == 0 && ss->m->ch[VV_CH_LABEL2].present
                 ? VV_CH_LABEL2
                 : VV_CH_LABEL;
    if (rc == VV_OK && ch >= 0)
        rc = vv_label_lut_create(&lut, ss->m, NULL, &err);
    if (rc == VV_OK && lut && spec && spec[0])
        rc = vv_label_lut_apply(lut, spec, &err);
    int ov = VV_OVERLAY_OUTLINE;
    if (overlay && strcmp(overlay, "fill") == 0)
        ov = VV_OVERLAY_FILL;
    else if (overlay && strcmp(overlay, "both") == 0)
        ov = VV_OVERLAY_BOTH;
    else if (overlay && strcmp(overlay, "none") == 0)
        ov = VV_OVERLAY_NONE;
    vv_slice_desc d = {.axis = axis[0] - 'x',
                       .index = (uint64_t)json_integer_value(jix),
                       .level = jlv ? (int)json_integer_value(jlv) : 0,
                       .tf = tf,
                       .label_channel = ch,
                       .lut = lut,
                       .overlay = ch >= 0 ? ov : 0,
                       .opacity = 0.4};
    json_decref(o);
    vv_image img = {0};
    vv_slice_stats sst = {0};
    if (rc == VV_OK)
        rc = vv_slice_render(ss->s, &d, &img, NULL, &sst, &err);
    uint8_t *rgb = NULL, *png = NULL;
    size_t len = 0;
    if (rc == VV_OK && (rgb = malloc((size_t)img.width * (size_t)img.height * 3)) == NULL)
        rc = vv_error_set(&err, VV_ENOMEM, 0, "out of memory");
    if (rc == VV_OK) {
        vv_image_to_rgb8(&img, black, rgb);
        rc = vv_encode_png(rgb, img.width, img.height, &png, &len, &err);
    }
    char info[512];
    snprintf(info, sizeof info,
             "{\"width\":%d,\"height\":%d,\"pixel\":%.9g,\"origin\":[%.9g,%.9g,%.9g],"
             "\"right\":[%g,%g,%g],\"down\":[%g,%g,%g],\"bricks_read\":%llu}",
             img.width, img.height, sst.pixel, sst.origin[0], sst.origin[1], sst.origin[2],
             sst.right[0], sst.right[1], sst.right[2], sst.down[0], sst.down[1], sst.down[2],
             (unsigned long long)sst.bricks_read);
    free(rgb);
    vv_image_free(&img);
    vv_tf_destroy(tf);
    vv_label_lut_destroy(lut);
    if (rc != VV_OK)
        return reply_text(conn,
                          rc == VV_ENOTFOUND || rc == VV_EINVAL || rc == VV_ERANGE ? 400 : 500,
                          "slice: %s\n", err.msg);
    return reply(conn, 200, "image/png", png, len, 1, info);
}

/* GET /api/labels?store=N[&q=TEXT][&offset=K][&limit=L]: a page of the label list by id,
 * the labels matching q (see label_match), with the number that match. For a 32-bit label
 * channel a numeric q finds its id even when no table names it. */
static enum MHD_Result api_labels(server *srv, struct MHD_Connection *conn)
{
    const char *st = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "store");
    const char *qs = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "q");
    const char *os = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "offset");
    const char *ls = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "limit");
    uint64_t si = 0, off = 0, lim = 100;
    if (st == NULL || vv_parse_u64s(st, &si, 1) != VV_OK || si >= (uint64_t)srv->nstores)
        return reply_text(conn, 400, "labels: store wants 0..%d\n", srv->nstores - 1);
    if ((os && vv_parse_u64s(os, &off, 1) != VV_OK) ||
        (ls && (vv_parse_u64s(ls, &lim, 1) != VV_OK || lim < 1 || lim > LABEL_PAGE_MAX)))
        return reply_text(conn, 400, "labels: offset wants a count, limit 1..%d\n",
                          LABEL_PAGE_MAX);
    const char *q = qs ? qs : "";
    if (strlen(q) > 200)
        return reply_text(conn, 400, "labels: q is longer than 200 characters\n");
    char *end;
    unsigned long long qv = strtoull(q, &end, 10);
    int qid = q[0] >= '0' && q[0] <= '9' && *end == '\0' && qv <= UINT32_MAX;
    sstore *ss = &srv->stores[si];
    json_t *page = json_array();
    uint64_t total = 0;
    int listed = 0;
    for (size_t i = 0; i < ss->nlist; i++) {
        if (!label_match(&ss->list[i], q, qid, (uint32_t)qv))
            continue;
        listed |= qid && ss->list[i].id == (uint32_t)qv;
        if (total >= off && total < off + lim)
            json_array_append_new(page, label_json(&ss->list[i]));
        total++;
    }
    const vv_channel_info *ci = &ss->m->ch[VV_CH_LABEL];
    if (qid && !listed && ss->m->label_count == 0 && ci->present &&
        vv_type_size(ci->type) == 4 && qv >= ci->vmin && qv <= ci->vmax && qv > 0) {
        vv_label lb = {.id = (uint32_t)qv};
        snprintf(lb.name, sizeof lb.name, "label %llu", qv);
        if (off == 0)
            json_array_append_new(page, label_json(&lb));
        total++;
    }
    return reply_json(conn, json_pack("{s:I,s:I,s:o}", "total", (json_int_t)total, "offset",
                                      (json_int_t)off, "labels", page));
}

static enum MHD_Result api_probe(server *srv, struct MHD_Connection *conn)
{
    const char *st = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "store");
    const char *vx = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "voxel");
    uint64_t si = 0, p[3];
    if (st == NULL || vv_parse_u64s(st, &si, 1) != VV_OK || si >= (uint64_t)srv->nstores)
        return reply_text(conn, 400, "probe: store wants 0..%d\n", srv->nstores - 1);
    sstore *ss = &srv->stores[si];
    const vv_store_meta *m = ss->m;
    if (vx == NULL || strlen(vx) > 64 || vv_parse_u64s(vx, p, 3) != VV_OK || p[0] >= m->dims[0] ||
        p[1] >= m->dims[1] || p[2] >= m->dims[2])
        return reply_text(conn, 400, "probe: voxel wants X,Y,Z inside %llux%llux%llu\n",
                          (unsigned long long)m->dims[0], (unsigned long long)m->dims[1],
                          (unsigned long long)m->dims[2]);
    uint64_t hi[3] = {p[0] + 1, p[1] + 1, p[2] + 1};
    uint8_t buf[8];
    vv_error err = {0};
    json_t *o = json_object();
    json_object_set_new(o, "voxel",
                        json_pack("[III]", (json_int_t)p[0], (json_int_t)p[1], (json_int_t)p[2]));
    /* The voxel centre in world coordinates (the store's placement). */
    double ijk[3] = {(double)p[0], (double)p[1], (double)p[2]}, xyz[3];
    vv_transform_apply(&m->world, ijk, xyz);
    json_object_set_new(o, "position", json_pack("[fff]", xyz[0], xyz[1], xyz[2]));
    json_object_set_new(o, "space", json_string(m->world.space));
    json_object_set_new(o, "unit", json_string(m->unit));
    const vv_channel_info *ci = &m->ch[VV_CH_SCALAR];
    int rc = vv_store_region_read(ss->s, VV_CH_SCALAR, 0, p, hi, buf, &err);
    if (rc == VV_OK) {
        double stored = vv_type_get(ci->type, buf, 0);
        json_object_set_new(o, "stored", json_real(stored));
        json_object_set_new(o, "value", json_real(stored * ci->scale + ci->offset));
    }
    static const int chans[2] = {VV_CH_LABEL, VV_CH_LABEL2};
    static const char *const keys[2] = {"label", "label2"};
    for (int k = 0; k < 2 && rc == VV_OK; k++) {
        if (!m->ch[chans[k]].present)
            continue;
        if ((rc = vv_store_region_read(ss->s, chans[k], 0, p, hi, buf, &err)) != VV_OK)
            break;
        uint32_t id = (uint32_t)vv_type_get(m->ch[chans[k]].type, buf, 0);
        const char *name = NULL;
        for (size_t i = 0; i < m->label_count; i++)
            if (m->labels[i].id == id)
                name = m->labels[i].name;
        json_object_set_new(o, keys[k],
                            json_pack("{s:I,s:s?}", "id", (json_int_t)id, "name", name));
    }
    if (rc != VV_OK) {
        json_decref(o);
        return reply_text(conn, 500, "probe: %s: %s\n", ss->path, err.msg);
    }
    return reply_json(conn, o);
}

/* A frame's or a pick's job from a request (the client id and the view state); NULL after
 * answering the request's error into *res. pick >= 0: the pixel (x, y) of a pick. */
static job *request_job(server *srv, struct MHD_Connection *conn, const request *rq,
                        const char *what, int pick, int x, int y, enum MHD_Result *res)
{
    const char *id = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "client");
    int slot = client_slot(srv, id);
    if (slot < 0) {
        *res = slot == -1
                   ? reply_text(conn, 400, "%s: client wants an id of 8 to 32 hex digits\n", what)
                   : reply_text(conn, 503, "%s: %d clients are busy; try again\n", what,
                                srv->max_clients);
        return NULL;
    }
    job *j = calloc(1, sizeof *j);
    if (j == NULL) {
        *res = reply_text(conn, 500, "out of memory\n");
        return NULL;
    }
    vv_error err = {0};
    if (vv_serve_state_parse(&j->st, rq->body ? rq->body : "", rq->len, srv->nstores, &err) !=
        VV_OK) {
        free(j);
        *res = reply_text(conn, 400, "%s\n", err.msg);
        return NULL;
    }
    j->client = slot;
    if (srv->ranks > 1 && !pick) {
        j->state_len = rq->body ? rq->len : 0;
        j->state_json = malloc(j->state_len + 1);
        if (j->state_json == NULL) {
            vv_serve_state_free(&j->st);
            free(j);
            *res = reply_text(conn, 500, "out of memory\n");
            return NULL;
        }
        if (j->state_len)
            memcpy(j->state_json, rq->body, j->state_len);
    }
    if (pick) {
        j->pick = 1;
        j->px = x;
        j->py = y;
        j->st.quality = VV_Q_FINAL;
    }
    return j;
}

/* Runs a job on its store's render thread and answers with what it made. */
static enum MHD_Result run_job(server *srv, struct MHD_Connection *conn, job *j)
{
    submit(srv, j);
    enum MHD_Result ok =
        reply(conn, j->status, j->ctype, j->body, j->len, 1, j->pick ? NULL : j->info);
    vv_serve_state_free(&j->st);
    free(j->state_json);
    free(j);
    return ok;
}

/* A rank other than 0: draws its region of every frame rank 0 sends, on that store's render
 * thread, until rank 0 says stop. */
static int follow(server *srv)
{
    for (;;) {
        int hdr[3] = {0, 0, 0};
        if (vv_mpi_bcast(hdr, sizeof hdr) != VV_OK)
            return 1;
        if (hdr[0] == MPI_CMD_STOP)
            return 0;
        job *j = calloc(1, sizeof *j);
        char *text = malloc((size_t)hdr[2] + 1);
        vv_error err = {0};
        if (j == NULL || text == NULL || hdr[1] < 0 || hdr[1] >= srv->nstores ||
            vv_mpi_bcast(text, (size_t)hdr[2]) != VV_OK ||
            vv_serve_state_parse(&j->st, text, (size_t)hdr[2], srv->nstores, &err) != VV_OK) {
            vv_log_error("serve: rank %d: a frame from rank 0 could not be read%s%s", srv->rank,
                         err.msg[0] ? ": " : "", err.msg);
            vv_mpi_abort(1);
            return 1;
        }
        free(text);
        j->st.store = hdr[1];
        submit(srv, j);
        vv_serve_state_free(&j->st);
        free(j->body);
        free(j);
    }
}

static enum MHD_Result api_render(server *srv, struct MHD_Connection *conn, const request *rq)
{
    enum MHD_Result res = MHD_NO;
    job *j = request_job(srv, conn, rq, "render", 0, 0, 0, &res);
    return j ? run_job(srv, conn, j) : res;
}

/* POST /api/pick?client=ID&x=PX&y=PY with a view state: what that pixel shows. Answered
 * by the store's render thread (its world as the view state sets it), as a frame is. */
static enum MHD_Result api_pick(server *srv, struct MHD_Connection *conn, const request *rq)
{
    const char *xs = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "x");
    const char *ys = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "y");
    char *e1 = NULL, *e2 = NULL;
    long x = xs ? strtol(xs, &e1, 10) : -1, y = ys ? strtol(ys, &e2, 10) : -1;
    if (!xs || !ys || *e1 || *e2 || x < 0 || y < 0 || x > 1 << 16 || y > 1 << 16)
        return reply_text(conn, 400, "pick: wants x and y, the pixel (whole numbers)\n");
    enum MHD_Result res = MHD_NO;
    job *j = request_job(srv, conn, rq, "pick", 1, (int)x, (int)y, &res);
    return j ? run_job(srv, conn, j) : res;
}

static enum MHD_Result api_stores(server *srv, struct MHD_Connection *conn)
{
    json_t *a = json_array();
    for (int i = 0; i < srv->nstores; i++) {
        json_t *e = json_loads(srv->stores[i].info_json, 0, NULL);
        if (e)
            json_array_append_new(a, e);
    }
    json_t *o = json_pack("{s:o,s:[ssss]}", "stores", a, "presets", "ct-bone", "ct-soft", "mri",
                          "grayscale");
    return reply_json(conn, o);
}

static enum MHD_Result handle(void *cls, struct MHD_Connection *conn, const char *url,
                              const char *method, const char *version, const char *upload,
                              size_t *upload_size, void **con_cls)
{
    (void)version;
    server *srv = cls;
    request *rq = *con_cls;
    int post = strcmp(method, "POST") == 0;
    if (rq == NULL) {
        /* First call: headers only. Bodies are refused early when announced too big. */
        if ((rq = calloc(1, sizeof *rq)) == NULL)
            return MHD_NO;
        *con_cls = rq;
        const char *cl = MHD_lookup_connection_value(conn, MHD_HEADER_KIND, "Content-Length");
        uint64_t n = 0;
        if (cl && (vv_parse_u64s(cl, &n, 1) != VV_OK || n > VV_SERVE_MAX_BODY))
            rq->too_big = 1;
        return MHD_YES;
    }
    if (*upload_size) {
        if (!rq->too_big && rq->len + *upload_size <= VV_SERVE_MAX_BODY) {
            char *b = realloc(rq->body, rq->len + *upload_size + 1);
            if (b == NULL)
                return MHD_NO;
            memcpy(b + rq->len, upload, *upload_size);
            rq->len += *upload_size;
            b[rq->len] = 0;
            rq->body = b;
        } else {
            rq->too_big = 1;
        }
        *upload_size = 0;
        return MHD_YES;
    }
    pthread_mutex_lock(&srv->mu);
    srv->requests++;
    pthread_mutex_unlock(&srv->mu);
    if (srv->verbose)
        fprintf(stderr, "volvault serve: %s %.200s\n", method, url);
    /* The token: a header, the address's ?token= or the cookie the page was given. */
    const char *tok = MHD_lookup_connection_value(conn, MHD_HEADER_KIND, "X-VV-Token");
    if (tok == NULL)
        tok = MHD_lookup_connection_value(conn, MHD_GET_ARGUMENT_KIND, "token");
    if (tok == NULL)
        tok = MHD_lookup_connection_value(conn, MHD_COOKIE_KIND, "vv_token");
    enum MHD_Result res;
    if (strstr(url, "..") || strchr(url, '\\') || strstr(url, "//") || url[0] != '/') {
        res = reply_text(conn, 400, "bad path\n");
    } else if (!token_ok(srv, tok)) {
        res = reply_text(conn, 401, "a valid token is needed (open the address with ?token=)\n");
    } else if (rq->too_big) {
        res = reply_text(conn, 413, "request body larger than %d bytes\n", VV_SERVE_MAX_BODY);
    } else if (strcmp(url, "/") == 0 || strcmp(url, "/index.html") == 0 ||
               strcmp(url, "/viewer.js") == 0 || strcmp(url, "/viewer.css") == 0) {
        if (strcmp(method, "GET") != 0 && strcmp(method, "HEAD") != 0)
            return reply_text(conn, 405, "%s: use GET\n", url);
        const char *body = vv__web_index_html, *ct = "text/html; charset=utf-8";
        if (strcmp(url, "/viewer.js") == 0) {
            body = vv__web_viewer_js;
            ct = "text/javascript; charset=utf-8";
        } else if (strcmp(url, "/viewer.css") == 0) {
            body = vv__web_viewer_css;
            ct = "text/css; charset=utf-8";
        }
        struct MHD_Response *r =
            MHD_create_response_from_buffer(strlen(body), (void *)body, MHD_RESPMEM_PERSISTENT);
        if (r == NULL)
            return MHD_NO;
        MHD_add_response_header(r, "Content-Type", ct);
        MHD_add_response_header(r, "X-Content-Type-Options", "nosniff");
        MHD_add_response_header(r, "Content-Security-Policy",
                                "default-src 'self'; img-src 'self' blob: data:");
        if (srv->token && ct[5] == 'h') {
            char cookie[600];
            snprintf(cookie, sizeof cookie, "vv_token=%.500s; Path=/; HttpOnly; SameSite=Strict",
                     srv->token);
            MHD_add_response_header(r, "Set-Cookie", cookie);
        }
        res = MHD_queue_response(conn, MHD_HTTP_OK, r);
        MHD_destroy_response(r);
    } else if (strcmp(url, "/api/stores") == 0) {
        res = strcmp(method, "GET") ? reply_text(conn, 405, "%s: use GET\n", url)
                                    : api_stores(srv, conn);
    } else if (strcmp(url, "/api/labels") == 0) {
        res = strcmp(method, "GET") ? reply_text(conn, 405, "%s: use GET\n", url)
                                    : api_labels(srv, conn);
    } else if (strcmp(url, "/api/probe") == 0) {
        res = strcmp(method, "GET") ? reply_text(conn, 405, "%s: use GET\n", url)
                                    : api_probe(srv, conn);
    } else if (strcmp(url, "/api/render") == 0) {
        res = post ? api_render(srv, conn, rq) : reply_text(conn, 405, "%s: use POST\n", url);
    } else if (strcmp(url, "/api/pick") == 0) {
        res = post ? api_pick(srv, conn, rq) : reply_text(conn, 405, "%s: use POST\n", url);
    } else if (strcmp(url, "/api/slice") == 0) {
        res = post ? api_slice(srv, conn, rq) : reply_text(conn, 405, "%s: use POST\n", url);
    } else if (strcmp(url, "/api/stats") == 0) {
        pthread_mutex_lock(&srv->mu);
        json_t *o =
            json_pack("{s:I,s:I,s:I}", "requests", (json_int_t)srv->requests, "superseded",
                      (json_int_t)srv->superseded, "peak_rss", (json_int_t)vv_peak_rss_bytes());
        pthread_mutex_unlock(&srv->mu);
        res = reply_json(conn, o);
    } else {
        res = reply_text(conn, 404, "%.200s: not found\n", url);
    }
    return res;
}

static void completed(void *cls, struct MHD_Connection *conn, void **con_cls,
                      enum MHD_RequestTerminationCode toe)
{
    (void)conn;
    (void)toe;
    (void)cls;
    request *rq = *con_cls;
    if (rq) {
        free(rq->body);
        free(rq);
        *con_cls = NULL;
    }
}

/* libmicrohttpd's own messages, with --verbose. */
static void log_error(void *cls, const char *fmt, va_list ap)
{
    server *srv = cls;
    if (srv->verbose) {
        fprintf(stderr, "volvault serve: ");
        vfprintf(stderr, fmt, ap);
    }
}

int vv_cmd_serve(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "serve");
    const char *paths[64];
    int npaths = 0;
    uint64_t port = 8080, v = 0, max_clients = 64;
    const char *bind = "127.0.0.1", *token = NULL;
    server srv = {.max_wait = 10, .gpu = -1, .cpu_cache = 1ull << 30, .gpu_cache = 512ull << 20};
    for (const char *arg; (arg = vv_args_next(&a)) && !a.bad;) {
        if (vv_args_opt(&a, arg, "--port")) {
            vv_args_u64(&a, "--port", 0, 65535, &port);
        } else if (vv_args_opt(&a, arg, "--bind")) {
            bind = a.value;
        } else if (vv_args_opt(&a, arg, "--token")) {
            token = a.value;
            if (token && (strlen(token) < 8 || strlen(token) > 256 ||
                          strspn(token, "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
                                        "0123456789-_.~") != strlen(token)))
                vv_args_fail(&a, "--token wants 8 to 256 letters, digits or -_.~");
        } else if (vv_args_opt(&a, arg, "--cpu-cache")) {
            vv_args_size(&a, "--cpu-cache", &srv.cpu_cache);
        } else if (vv_args_opt(&a, arg, "--gpu-cache")) {
            vv_args_size(&a, "--gpu-cache", &srv.gpu_cache);
        } else if (vv_args_opt(&a, arg, "--max-wait")) {
            if (a.value == NULL || vv_parse_doubles(a.value, &srv.max_wait, 1) != VV_OK ||
                !(srv.max_wait >= 0 && srv.max_wait <= 3600))
                vv_args_fail(&a, "--max-wait wants seconds in 0..3600, got '%s'",
                             a.value ? a.value : "");
        } else if (vv_args_opt(&a, arg, "--clients")) {
            vv_args_u64(&a, "--clients", 1, 1024, &max_clients);
        } else if (vv_args_opt(&a, arg, "--gpu")) {
            if (vv_args_u64(&a, "--gpu", 0, 64, &v) == 0)
                srv.gpu = (int)v;
        } else if (vv_args_flag(&a, arg, "--verbose")) {
            srv.verbose = 1;
        } else if (arg[0] == '-') {
            vv_args_fail(&a, "unknown option '%s' (see 'volvault help serve')", arg);
        } else if (npaths < 64) {
            paths[npaths++] = arg;
        } else {
            vv_args_fail(&a, "at most 64 stores");
        }
    }
    if (a.bad)
        return 2;
    if (npaths == 0)
        return vv_args_fail(&a, "no store given (see 'volvault help serve')");
    if (bind == NULL)
        return vv_args_fail(&a, "--bind wants an address");
    for (int i = 0; i < npaths; i++)
        for (int k = 0; k < i; k++) {
            char ri[PATH_MAX], rk[PATH_MAX];
            if (realpath(paths[i], ri) && realpath(paths[k], rk) && strcmp(ri, rk) == 0)
                return vv_args_fail(&a, "%s and %s are the same store: name it once", paths[k],
                                    paths[i]);
        }
    struct sockaddr_in sa;
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    sa.sin_port = htons((uint16_t)port);
    if (inet_pton(AF_INET, bind, &sa.sin_addr) != 1)
        return vv_args_fail(&a, "--bind wants an IPv4 address, got '%s'", bind);
    if (strcmp(bind, "127.0.0.1") != 0 && token == NULL)
        return vv_args_fail(&a, "--bind %s is reachable from other machines: give --token", bind);
    srv.token = token;
    srv.max_clients = (int)max_clients;
    srv.nstores = npaths;
    srv.stores = calloc((size_t)npaths, sizeof *srv.stores);
    srv.clients = calloc(max_clients, sizeof *srv.clients);
    if (srv.stores == NULL || srv.clients == NULL) {
        free(srv.stores);
        free(srv.clients);
        vv_log_error("serve: out of memory");
        return 1;
    }
    pthread_mutex_init(&srv.mu, NULL);
    pthread_cond_init(&srv.done, NULL);
    pthread_mutex_init(&srv.mpi_mu, NULL);
    srv.rank = vv_mpi_rank();
    srv.ranks = vv_mpi_size();
    int status = 0;
    if (srv.ranks > 1 && ((srv.ranks & (srv.ranks - 1)) != 0 || !vv_mpi_threads_ok())) {
        if (srv.rank == 0)
            vv_log_error("serve: on MPI the ranks must be a power of two (got %d) and MPI must "
                         "allow calls from several threads", srv.ranks);
        status = 1;
    }
    /* Stores first, then worlds, which take the stores open already (one handle each). */
    vv_store **open = calloc((size_t)npaths, sizeof *open);
    int nopen = 0;
    if (open == NULL) {
        vv_log_error("serve: out of memory");
        status = 1;
    }
    for (int pass = 0; pass < 2 && status == 0; pass++) {
        for (int i = 0; i < npaths && status == 0; i++) {
            sstore *ss = &srv.stores[i];
            if (vv_is_world_path(paths[i]) != pass)
                continue;
            ss->srv = &srv;
            ss->index = i;
            ss->path = paths[i];
            pthread_cond_init(&ss->wake, NULL);
            if (pass == 1) {
                vv_error werr = {0};
                ss->wf = calloc(1, sizeof *ss->wf);
                if (ss->wf == NULL ||
                    vv_world_open_shared(ss->wf, paths[i], open, nopen, &werr) != VV_OK) {
                    vv_log_error("serve: %s", ss->wf ? werr.msg : "out of memory");
                    free(ss->wf);
                    ss->wf = NULL;
                    status = 1;
                    break;
                }
                ss->s = ss->wf->world.volumes[0].store;
            } else if (vv_cli_open_store(paths[i], &ss->s) != 0) {
                status = 1;
                break;
            } else {
                open[nopen++] = ss->s;
            }
            ss->m = vv_store_meta_get(ss->s);
            vv_error err = {0};
            ss->hist = calloc(65536, sizeof *ss->hist);
            if (ss->hist == NULL ||
                vv_store_histogram_get(ss->s, VV_CH_SCALAR, ss->hist, 65536, &err) != VV_OK) {
                vv_log_error("serve: %s: %s", paths[i], ss->hist ? err.msg : "out of memory");
                status = 1;
            } else if (label_list(ss, &err) != VV_OK) {
                vv_log_error("serve: %s: %s", paths[i], err.msg);
                status = 1;
            }
        }
    }
    free(open);
    /* Signals go to the main thread only, which waits for them. */
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGINT);
    sigaddset(&sigs, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &sigs, NULL);
    signal(SIGPIPE, SIG_IGN);
    for (int i = 0; i < npaths && status == 0; i++) {
        sstore *ss = &srv.stores[i];
        if (pthread_create(&ss->thread, NULL, render_main, ss) != 0) {
            vv_log_error("serve: cannot start a render thread");
            status = 1;
            break;
        }
        ss->started = 1;
        pthread_mutex_lock(&srv.mu);
        while (!ss->ready)
            pthread_cond_wait(&srv.done, &srv.mu);
        pthread_mutex_unlock(&srv.mu);
        if (ss->failed) {
            vv_log_error("serve: %s: %s", paths[i], ss->fail_msg);
            status = 1;
            break;
        }
        ss->info_json = store_info(ss);
    }
    struct MHD_Daemon *d = NULL;
    int following = 0; /* the other ranks wait for frames */
    if (srv.ranks > 1) {
        /* Every rank set up, or every rank stops. */
        if (vv_mpi_max_ints(&status, 1) != VV_OK)
            vv_mpi_abort(1);
        following = status == 0;
        if (status == 0 && srv.rank > 0) {
            status = follow(&srv);
            goto stop;
        }
    }
    if (status == 0) {
        d = MHD_start_daemon(
            MHD_USE_THREAD_PER_CONNECTION | MHD_USE_INTERNAL_POLLING_THREAD | MHD_USE_ERROR_LOG,
            (uint16_t)port, NULL, NULL, handle, &srv, MHD_OPTION_SOCK_ADDR, (struct sockaddr *)&sa,
            MHD_OPTION_CONNECTION_LIMIT, (unsigned)(max_clients + 16),
            MHD_OPTION_CONNECTION_TIMEOUT, 60u, MHD_OPTION_CONNECTION_MEMORY_LIMIT,
            (size_t)(128 * 1024), MHD_OPTION_NOTIFY_COMPLETED, completed, &srv,
            MHD_OPTION_EXTERNAL_LOGGER, log_error, &srv, MHD_OPTION_END);
        if (d == NULL) {
            vv_log_error("serve: cannot listen on %s:%u: %s", bind, (unsigned)port,
                         strerror(errno ? errno : EADDRINUSE));
            status = 1;
        }
    }
    if (status == 0) {
        const union MHD_DaemonInfo *info = MHD_get_daemon_info(d, MHD_DAEMON_INFO_BIND_PORT);
        unsigned p = info ? info->port : (unsigned)port;
        char ranks[48] = "";
        if (srv.ranks > 1)
            snprintf(ranks, sizeof ranks, ", %d ranks drawing every frame", srv.ranks);
        printf("volvault serve: http://%s:%u/%s%s (%d store%s, %s%s; Ctrl-C stops)\n", bind, p,
               token ? "?token=" : "", token ? token : "", npaths, npaths == 1 ? "" : "s",
               vv_renderer_gl_name(srv.stores[0].r), ranks);
        fflush(stdout);
        int sig = 0;
        sigwait(&sigs, &sig);
        fprintf(stderr, "volvault serve: stopping (%llu requests, %llu frames superseded)\n",
                (unsigned long long)srv.requests, (unsigned long long)srv.superseded);
        MHD_stop_daemon(d);
    }
    if (srv.ranks > 1 && srv.rank == 0) {
        /* After the last frame: the other ranks stop too. */
        pthread_mutex_lock(&srv.mpi_mu);
        int hdr[3] = {MPI_CMD_STOP, 0, 0};
        if (following)
            vv_mpi_bcast(hdr, sizeof hdr);
        pthread_mutex_unlock(&srv.mpi_mu);
    }
stop:
    pthread_mutex_lock(&srv.mu);
    srv.stop = 1;
    for (int i = 0; i < npaths; i++)
        pthread_cond_broadcast(&srv.stores[i].wake);
    pthread_mutex_unlock(&srv.mu);
    for (int i = 0; i < npaths; i++) {
        sstore *ss = &srv.stores[i];
        if (ss->started)
            pthread_join(ss->thread, NULL);
        vv_label_lut_destroy(ss->lut);
        vv_tf_destroy(ss->tf_default);
        free(ss->hist);
        free(ss->list);
        free(ss->info_json);
        if (ss->wf) {
            vv_world_file_free(ss->wf);
            free(ss->wf);
        } else {
            vv_store_close(ss->s);
        }
        pthread_cond_destroy(&ss->wake);
    }
    free(srv.stores);
    free(srv.clients);
    pthread_cond_destroy(&srv.done);
    pthread_mutex_destroy(&srv.mu);
    pthread_mutex_destroy(&srv.mpi_mu);
    return status;
}
