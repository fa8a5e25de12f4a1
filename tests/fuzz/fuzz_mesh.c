/* libFuzzer target: mesh files (OBJ, PLY ascii and binary, STL binary and ASCII; the first
 * byte picks the reader, the rest is the file). What is read back holds: triangles' indices
 * in range, every coordinate finite; the box hierarchy built over it is walked by rays. */
#define _GNU_SOURCE
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_tmp.h"
#include "render_private.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const char *const ext[3] = {"m.obj", "m.ply", "m.stl"};
    static char paths[3][4200];
    if (!paths[0][0]) {
        fuzz_tmp_init("m.obj");
        char *slash = strrchr(fuzz_path, '/');
        for (int k = 0; k < 3; k++)
            snprintf(paths[k], sizeof paths[k], "%.*s/%s", (int)(slash - fuzz_path), fuzz_path,
                     ext[k]);
    }
    if (size < 1)
        return 0;
    const char *path = paths[data[0] % 3];
    fuzz_put(path, data + 1, size - 1);
    vv_mesh_geom g;
    vv_error e = {0};
    fuzz_capture cap = fuzz_capture_begin();
    int rc = vv_mesh_geom_read(&g, path, &e);
    fuzz_capture_end(&cap, "vv_mesh_geom_read");
    if (rc != VV_OK) {
        if (e.msg[0] == '\0')
            abort(); /* an error says what */
        return 0;
    }
    if (g.nt == 0)
        abort();
    for (size_t i = 0; i < 3 * g.nt; i++)
        if (g.tri[i] >= g.nv)
            abort();
    for (size_t i = 0; i < 3 * g.nv; i++)
        if (!isfinite(g.pos[i]))
            abort();
    static vv_world w;
    memset(&w.meshes[0], 0, sizeof w.meshes[0]);
    w.mesh_count = 1;
    w.meshes[0].geom = &g;
    w.meshes[0].matrix[0] = w.meshes[0].matrix[5] = w.meshes[0].matrix[10] = 1;
    vv__mesh_bvh b;
    if (vv__mesh_bvh_build(&b, &w, &e) == VV_OK) {
        static const float o[4][3] = {{0, 0, -10}, {0.3f, 0.2f, 5}, {-7, 1, 1}, {1e6f, 0, 0}};
        static const float d[4][3] = {{0, 0, 1}, {0, 0, -1}, {1, 0, 0}, {-1, 0, 0}};
        for (int k = 0; k < 4; k++) {
            vv__mesh_hit h;
            if (vv__mesh_trace(&b, &w, o[k], d[k], 0, 1e30f, &h) && !(h.t > 0))
                abort();
        }
        vv__mesh_bvh_free(&b);
    }
    vv_mesh_geom_free(&g);
    return 0;
}
