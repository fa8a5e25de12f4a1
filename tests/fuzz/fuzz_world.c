/* libFuzzer target: world files (the parser and the surfaces' CSG programs; no store is
 * opened) and light-field display descriptions. */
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
    vv_display d;
    vv_error e2 = {0};
    if (vv_display_parse(&d, (const char *)data, size, "fuzz.json", &e2) == VV_OK) {
        (void)vv_display_projector_at(&d, 1.0, 2.0);
        (void)vv_display_frame_count(&d);
        vv_display_free(&d);
    }
    return 0;
}
