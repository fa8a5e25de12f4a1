/* libFuzzer target: world files (the parser and the surfaces' CSG programs; no store is
 * opened), light-field display descriptions and animation files (every frame's state). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "vv_render.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static vv_world_file wf;
    vv_error e = {0};
    if (vv_world_parse(&wf, (const char *)data, size, "fuzz.world.json", &e) == VV_OK) {
        /* Every surface's program runs to one value. */
        for (int s = 0; s < wf.world.surface_count; s++) {
            const float p[3] = {1.5f, -2.0f, 3.25f};
            (void)vv_surface_eval(&wf.world, s, p);
        }
        vv_world_file_free(&wf);
    }
    vv_anim an;
    vv_error e3 = {0};
    if (vv_anim_parse(&an, (const char *)data, size, "fuzz.anim.json", &e3) == VV_OK) {
        static const double lo[3] = {0, 0, 0}, hi[3] = {10, 20, 30};
        vv_anim_resolve(&an, lo, hi);
        vv_anim_state_t *st = malloc(sizeof *st);
        for (int f = 0; st && f < an.frames && f < 64; f++) {
            vv_view v;
            vv_anim_view(&an, f, &v);
            vv_anim_state(&an, f, st);
            for (int a = 0; a < 3; a++)
                if (!isfinite(v.eye[a]) || !isfinite(v.center[a]))
                    abort();
        }
        free(st);
        vv_anim_free(&an);
    }
    vv_display d;
    vv_error e2 = {0};
    if (vv_display_parse(&d, (const char *)data, size, "fuzz.json", &e2) == VV_OK) {
        (void)vv_display_projector_at(&d, 1.0, 2.0);
        (void)vv_display_frame_count(&d);
        vv_display_free(&d);
    }
    return 0;
}
