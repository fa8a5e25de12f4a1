/*
 * vv_mpi.c - sort-last rendering on MPI (docs/SCALE.md): the world box is cut into one convex
 * region per rank by a kd-tree balanced by non-empty bricks; each rank renders its region
 * (a world cut), and the premultiplied images are composited by binary swap: at stage k the
 * ranks that differ in bit k exchange halves of the rows they hold, and the one whose side of
 * that kd split faces the camera goes over the other (front-to-back order is the kd-tree's
 * view order, since the split between two groups is a plane every ray crosses once). Rank 0
 * gathers the rows at the end.
 */
#include "vv_mpi.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "vv_store.h"

#ifdef VV_WITH_MPI
#include <mpi.h>

static int started, rank_, size_ = 1, threads_ok;

int vv_mpi_start(int *argc, char ***argv)
{
    /* Launched by mpirun: Open MPI, MPICH/Hydra or a PMI-2 launcher set these. */
    if (!getenv("OMPI_COMM_WORLD_SIZE") && !getenv("PMI_SIZE") && !getenv("PMIX_RANK"))
        return 1;
    /* Serialized: `serve` calls MPI from its render threads, one frame at a time. */
    int provided = MPI_THREAD_SINGLE;
    if (MPI_Init_thread(argc, argv, MPI_THREAD_SERIALIZED, &provided) != MPI_SUCCESS)
        return 1;
    started = 1;
    threads_ok = provided >= MPI_THREAD_SERIALIZED;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    /* A rank that fails ends the run (MPI_Abort), never a hang: errors return, not abort. */
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    return size_;
}

int vv_mpi_rank(void)
{
    return rank_;
}

int vv_mpi_size(void)
{
    return size_;
}

void vv_mpi_end(void)
{
    if (started)
        MPI_Finalize();
    started = 0;
}

void vv_mpi_abort(int code)
{
    if (started && size_ > 1)
        MPI_Abort(MPI_COMM_WORLD, code);
}

static int group_reduce(void *ctx, void *buf, size_t count, vv_group_op op, int to_root)
{
    (void)ctx;
    MPI_Datatype t = MPI_BYTE;
    MPI_Op o = MPI_BOR;
    size_t sz = 1;
    switch (op) {
    case VV_GROUP_SUM_U64: t = MPI_UINT64_T; o = MPI_SUM; sz = 8; break;
    case VV_GROUP_MAX_U32: t = MPI_UINT32_T; o = MPI_MAX; sz = 4; break;
    case VV_GROUP_MIN_U32: t = MPI_UINT32_T; o = MPI_MIN; sz = 4; break;
    case VV_GROUP_MAX_F64: t = MPI_DOUBLE; o = MPI_MAX; sz = 8; break;
    case VV_GROUP_MIN_F64: t = MPI_DOUBLE; o = MPI_MIN; sz = 8; break;
    case VV_GROUP_OR_U8: t = MPI_BYTE; o = MPI_BOR; sz = 1; break;
    }
    /* In pieces that an int counts. */
    const size_t piece = (size_t)1 << 26;
    for (size_t i = 0; i < count; i += piece) {
        int n = (int)(count - i < piece ? count - i : piece);
        char *p = (char *)buf + i * sz;
        int rc = to_root ? MPI_Reduce(rank_ == 0 ? MPI_IN_PLACE : p, p, n, t, o, 0, MPI_COMM_WORLD)
                         : MPI_Allreduce(MPI_IN_PLACE, p, n, t, o, MPI_COMM_WORLD);
        if (rc != MPI_SUCCESS)
            return VV_EIO;
    }
    return VV_OK;
}

static int group_agree(void *ctx, int status)
{
    (void)ctx;
    int mine = status == VV_OK ? size_ : rank_, low = size_;
    if (MPI_Allreduce(&mine, &low, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD) != MPI_SUCCESS)
        vv_mpi_abort(1);
    return low < size_ ? low : -1;
}

void vv_mpi_group(vv_group *g)
{
    *g = (vv_group){rank_, size_, group_reduce, group_agree, NULL};
}

int vv_mpi_threads_ok(void)
{
    return threads_ok;
}

int vv_mpi_bcast(void *buf, size_t n)
{
    const size_t piece = (size_t)1 << 30;
    for (size_t i = 0; i < n; i += piece)
        if (MPI_Bcast((char *)buf + i, (int)(n - i < piece ? n - i : piece), MPI_BYTE, 0,
                      MPI_COMM_WORLD) != MPI_SUCCESS)
            return VV_EIO;
    return VV_OK;
}

int vv_mpi_max_ints(int *v, int n)
{
    return MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_INT, MPI_MAX, MPI_COMM_WORLD) == MPI_SUCCESS
               ? VV_OK
               : VV_EIO;
}
#else
int vv_mpi_start(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    return 1;
}

int vv_mpi_rank(void)
{
    return 0;
}

int vv_mpi_size(void)
{
    return 1;
}

void vv_mpi_end(void)
{
}

void vv_mpi_abort(int code)
{
    (void)code;
}

void vv_mpi_group(vv_group *g)
{
    *g = (vv_group){0, 1, NULL, NULL, NULL};
}

int vv_mpi_threads_ok(void)
{
    return 1;
}

int vv_mpi_bcast(void *buf, size_t n)
{
    (void)buf;
    (void)n;
    return VV_OK;
}

int vv_mpi_max_ints(int *v, int n)
{
    (void)v;
    (void)n;
    return VV_OK;
}
#endif

int vv_mpi_draws(const vv_render_settings *s, int compare, const int side[2])
{
    if (s->trace || s->labels == VV_LABELS_OUTLINE)
        return 0;
    return !compare || (side[0] != VV_LABELS_OUTLINE && side[1] != VV_LABELS_OUTLINE);
}

/* A non-empty level-0 brick's centre in world coordinates. */
typedef struct bpoint {
    double p[3];
} bpoint;

static int by_axis;

static int cmp_point(const void *a, const void *b)
{
    double x = ((const bpoint *)a)->p[by_axis], y = ((const bpoint *)b)->p[by_axis];
    return x < y ? -1 : x > y;
}

/* The world centres of the stored (not uniform, not absent) level-0 bricks of every visible
 * volume. */
static int brick_points(const vv_world *w, bpoint **out, size_t *n, vv_error *err)
{
    *out = NULL;
    *n = 0;
    size_t cap = 0;
    for (int i = 0; i < w->volume_count; i++) {
        const vv_volume_desc *v = &w->volumes[i];
        if (v->hidden)
            continue;
        const vv_store_meta *m = vv_store_meta_get(v->store);
        uint64_t g[3], B = m->brick;
        for (int a = 0; a < 3; a++)
            g[a] = (m->dims[a] + B - 1) / B;
        size_t nb = (size_t)(g[0] * g[1] * g[2]);
        vv_node_info *nodes = malloc(nb * sizeof *nodes);
        if (nodes == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        int rc = vv_store_nodes_get(v->store, VV_CH_SCALAR, 0, nodes, nb, err);
        if (rc != VV_OK) {
            free(nodes);
            return rc;
        }
        for (size_t k = 0; k < nb; k++) {
            if (nodes[k].state != VV_BRICK_STORED)
                continue;
            if (*n == cap) {
                cap = cap ? 2 * cap : 1024;
                bpoint *q = realloc(*out, cap * sizeof *q);
                if (q == NULL) {
                    free(nodes);
                    return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
                }
                *out = q;
            }
            uint64_t c[3] = {k % g[0], k / g[0] % g[1], k / (g[0] * g[1])};
            double vc[3];
            for (int a = 0; a < 3; a++)
                vc[a] = 0.5 * ((double)(c[a] * B) + fmin((double)((c[a] + 1) * B),
                                                         (double)m->dims[a]));
            vv_world_voxel_point(w, i, vc, (*out)[(*n)++].p);
        }
        free(nodes);
    }
    return VV_OK;
}

int vv_mpi_partition(const vv_world *w, vv_mpi_part *p, vv_render_settings *s, vv_error *err)
{
    int n = vv_mpi_size(), r = vv_mpi_rank();
    memset(p, 0, sizeof *p);
    p->ranks = n;
    if (n & (n - 1))
        return vv_error_set(err, VV_EINVAL, 0,
                            "sort-last rendering wants a power of two of ranks, not %d", n);
    /* The kd-tree splits the world box of the volumes; the regions reach to infinity where no
     * split bounds them, so that whatever lies outside that box (meshes) is some rank's. */
    double blo[3], bhi[3];
    vv_world_box(w, blo, bhi);
    for (int a = 0; a < 3; a++) {
        p->lo[a] = -1e30;
        p->hi[a] = 1e30;
    }
    bpoint *pts;
    size_t np;
    int rc = brick_points(w, &pts, &np, err);
    if (rc != VV_OK)
        return rc;
    /* Down the tree to this rank's leaf: at each node the points inside its box. */
    size_t a0 = 0, a1 = np;
    for (int lo = 0, cnt = n; cnt > 1; p->depth++) {
        int ax = 0;
        for (int k = 1; k < 3; k++)
            if (bhi[k] - blo[k] > bhi[ax] - blo[ax])
                ax = k;
        by_axis = ax;
        qsort(pts + a0, a1 - a0, sizeof *pts, cmp_point);
        size_t mid = a0 + (a1 - a0) / 2;
        double pos = a1 > a0 ? pts[mid].p[ax] : 0.5 * (blo[ax] + bhi[ax]);
        if (!(pos > blo[ax] && pos < bhi[ax]))
            pos = 0.5 * (blo[ax] + bhi[ax]);
        p->axis[p->depth] = ax;
        p->pos[p->depth] = pos;
        int half = cnt / 2;
        if (r < lo + half) {
            p->hi[ax] = bhi[ax] = pos;
            while (a1 > a0 && pts[a1 - 1].p[ax] >= pos)
                a1--;
        } else {
            p->lo[ax] = blo[ax] = pos;
            while (a0 < a1 && pts[a0].p[ax] < pos)
                a0++;
            lo += half;
        }
        cnt = half;
    }
    free(pts);
    p->mip = s->mode == VV_MODE_MIP;
    s->clip = 1;
    memcpy(s->clip_lo, p->lo, sizeof p->lo);
    memcpy(s->clip_hi, p->hi, sizeof p->hi);
    return VV_OK;
}

#ifdef VV_WITH_MPI
/* out = front over back, premultiplied, n pixels. */
/* mine over other (or under it) for n pixels of rows w wide; front_low (per column, or NULL
 * for all of them: low_front) says whether the low side of the split is in front. */
static void over_rows(float *mine, const float *other, size_t n, int w, int low,
                      const uint8_t *front_low, int low_front, int mip)
{
    for (size_t i = 0; i < n; i++) {
        float *a = mine + 4 * i;
        const float *b = other + 4 * i;
        if (mip) {
            /* The larger maximum (1 + value in alpha; 0 none); order does not matter. */
            if (b[3] > a[3])
                memcpy(a, b, 4 * sizeof *a);
            continue;
        }
        int mine_front = low == (front_low ? front_low[i % (size_t)w] : low_front);
        if (mine_front) {
            float k = 1 - a[3];
            for (int c = 0; c < 4; c++)
                a[c] += k * b[c];
        } else {
            float k = 1 - b[3];
            for (int c = 0; c < 4; c++)
                a[c] = b[c] + k * a[c];
        }
    }
}

/* The rows [y0, y1) rank r holds after the swaps. */
static void rows_of(int r, int stages, int h, int *y0, int *y1)
{
    int a = 0, b = h;
    for (int k = 0; k < stages; k++) {
        int m = (a + b) / 2;
        if ((r >> k) & 1)
            a = m;
        else
            b = m;
    }
    *y0 = a;
    *y1 = b;
}

int vv_mpi_composite(const vv_mpi_part *p, const vv_view *v, vv_image *img, uint64_t *bytes,
                     double *ms, vv_error *err)
{
    double t0 = vv_now();
    *bytes = 0;
    int n = p->ranks, r = vv_mpi_rank(), W = img->width, H = img->height;
    int stages = p->depth;
    double f[3];
    for (int a = 0; a < 3; a++)
        f[a] = v->center[a] - v->eye[a];
    float *tmp = malloc((size_t)W * (size_t)(H / 2 + 1) * 4 * sizeof *tmp);
    /* A projector view's rays start along a line: which side of a split a ray meets first
     * goes by its origin, column by column (the origins do not change along a column). */
    uint8_t *cols = v->hpo.on ? malloc((size_t)W * (size_t)(stages > 0 ? stages : 1)) : NULL;
    if (tmp == NULL || (v->hpo.on && cols == NULL)) {
        free(tmp);
        free(cols);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory for compositing");
    }
    for (int k = 0; cols && k < stages; k++) {
        int d = stages - 1 - k, ax = p->axis[d];
        for (int x = 0; x < W; x++) {
            double o[3], dir[3];
            vv_view_ray(v, x, H / 2, o, dir);
            cols[(size_t)k * W + x] = o[ax] < p->pos[d] || (o[ax] == p->pos[d] && dir[ax] > 0);
        }
    }
    int y0 = 0, y1 = H, rc = VV_OK;
    for (int k = 0; k < stages && rc == VV_OK; k++) {
        int partner = r ^ (1 << k), d = stages - 1 - k, ax = p->axis[d];
        int low = ((r >> k) & 1) == 0;
        /* The side of the split that faces the camera is in front. */
        int front_low = v->ortho ? f[ax] > 0 : v->eye[ax] < p->pos[d];
        int ym = (y0 + y1) / 2;
        int k0 = low ? y0 : ym, k1 = low ? ym : y1, s0 = low ? ym : y0, s1 = low ? y1 : ym;
        size_t keep = (size_t)(k1 - k0) * (size_t)W * 4, send = (size_t)(s1 - s0) * (size_t)W * 4;
        if (MPI_Sendrecv(img->rgba + (size_t)s0 * W * 4, (int)send, MPI_FLOAT, partner, k,
                         tmp, (int)keep, MPI_FLOAT, partner, k, MPI_COMM_WORLD,
                         MPI_STATUS_IGNORE) != MPI_SUCCESS) {
            rc = vv_error_set(err, VV_EIO, 0, "compositing: rank %d could not swap with rank %d",
                              r, partner);
            break;
        }
        *bytes += send * sizeof(float);
        over_rows(img->rgba + (size_t)k0 * W * 4, tmp, keep / 4, W, low,
                  cols ? cols + (size_t)k * W : NULL, front_low, p->mip);
        y0 = k0;
        y1 = k1;
    }
    free(tmp);
    free(cols);
    /* Rank 0 gathers every rank's rows. */
    int *cnt = NULL, *disp = NULL;
    if (rc == VV_OK && r == 0) {
        cnt = malloc((size_t)n * sizeof *cnt);
        disp = malloc((size_t)n * sizeof *disp);
        if (cnt == NULL || disp == NULL)
            rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        for (int q = 0; rc == VV_OK && q < n; q++) {
            int a, b;
            rows_of(q, stages, H, &a, &b);
            cnt[q] = (b - a) * W * 4;
            disp[q] = a * W * 4;
        }
    }
    int ok = rc == VV_OK;
    if (ok && MPI_Gatherv(r == 0 ? MPI_IN_PLACE : img->rgba + (size_t)y0 * W * 4,
                          (y1 - y0) * W * 4, MPI_FLOAT, img->rgba, cnt, disp, MPI_FLOAT, 0,
                          MPI_COMM_WORLD) != MPI_SUCCESS)
        rc = vv_error_set(err, VV_EIO, 0, "compositing: rank %d could not send its rows", r);
    if (r != 0)
        *bytes += (uint64_t)(y1 - y0) * (uint64_t)W * 4 * sizeof(float);
    if (rc == VV_OK && r == 0 && p->mip)
        for (size_t i = 0; i < (size_t)W * (size_t)H; i++)
            img->rgba[4 * i + 3] = img->rgba[4 * i + 3] > 0 ? 1.0f : 0.0f; /* opaque where hit */
    free(cnt);
    free(disp);
    *ms = (vv_now() - t0) * 1e3;
    return rc;
}
#else
int vv_mpi_composite(const vv_mpi_part *p, const vv_view *v, vv_image *img, uint64_t *bytes,
                     double *ms, vv_error *err)
{
    (void)p;
    (void)v;
    (void)img;
    (void)err;
    *bytes = 0;
    *ms = 0;
    return VV_OK;
}
#endif
