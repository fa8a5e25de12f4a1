/* Running under MPI (docs/SCALE.md): `mpirun -np N volvault render ...` renders sort-last,
 * each rank its region of a kd-tree over the world's non-empty bricks, the images composited
 * by binary swap. Without MPI (built with -DVV_MPI=OFF, or not started by mpirun) every call
 * behaves as one process. */
#ifndef VV_APPS_MPI_H
#define VV_APPS_MPI_H

#include <stdint.h>

#include "vv_preprocess.h"
#include "vv_render.h"

#define VV_MPI_MAX_DEPTH 16

/* Starts MPI when the process was launched by mpirun (its environment says so); returns
 * the number of ranks (1 alone). */
int vv_mpi_start(int *argc, char ***argv);
int vv_mpi_rank(void);
int vv_mpi_size(void);
void vv_mpi_end(void);
/* Ends every rank (a failed rank must not leave the others waiting). */
void vv_mpi_abort(int code);

/* Whether MPI lets several threads call it, one at a time (serve's render threads). */
int vv_mpi_threads_ok(void);
/* Rank 0's n bytes at buf to every rank (collective). */
int vv_mpi_bcast(void *buf, size_t n);
/* The largest of each of v's n ints across the ranks, on every rank (collective). */
int vv_mpi_max_ints(int *v, int n);

/* The ranks as a parallel ingest's group (vv_ingest_desc.group): reductions and the
 * agreement on failures over MPI_COMM_WORLD. Alone: one rank. */
void vv_mpi_group(vv_group *g);

/* This rank's region: a leaf of a kd-tree over the world box, each split at the weighted
 * median of the non-empty level-0 bricks' centres along the box's longest axis, the lower
 * half of the ranks below it; and the splits on the way down (depth 0 first). */
typedef struct vv_mpi_part {
    int ranks, depth;
    int mip; /* MIP: pixels composited by the larger maximum (in alpha, 1 + value) */
    double lo[3], hi[3];
    int axis[VV_MPI_MAX_DEPTH];
    double pos[VV_MPI_MAX_DEPTH];
} vv_mpi_part;

/* The part of this rank (size a power of two; VV_EINVAL otherwise), and s clipped to it:
 * rays clipped to the region, only its bricks loaded (vv_render_settings.clip). */
int vv_mpi_partition(const vv_world *w, vv_mpi_part *p, vv_render_settings *s, vv_error *err);

/* Whether several ranks draw these settings (and a comparison view's sides, compare != 0):
 * not the ray tracer, whose shadows and reflections cross regions, nor outlines, an
 * image-space pass over ids that are not composited. VV_MPI_UNDRAWN says so in a message. */
#define VV_MPI_UNDRAWN "the ray tracer and label outlines are not drawn"
int vv_mpi_draws(const vv_render_settings *s, int compare, const int side[2]);

/* Composites the ranks' premultiplied images of view v (each the render of its region) by
 * binary swap in the kd-tree's view order; rank 0 receives the whole image in img, the others
 * keep a slice of rows. bytes: what this rank sent; ms: the time the compositing took. */
int vv_mpi_composite(const vv_mpi_part *p, const vv_view *v, vv_image *img, uint64_t *bytes,
                     double *ms, vv_error *err);

#endif
