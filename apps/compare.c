/* Comparison views shared by `render` and `serve`: what each side shows, and the two sides
 * drawn and composed into one image. */
#include "render_cli.h"

const char *const vv_side_names[VV_SIDES] = {"scan", "surface", "tint",  "outline",
                                             "mask", "compare", "label2"};

int vv_draw_compare(vv_draw_fn draw, void *ctx, const vv_view *v, const vv_render_settings *s,
                    int view, const int side[2], double param, vv_image *img, vv_error *err)
{
    vv_image two[2] = {{0}, {0}};
    int rc = VV_OK;
    for (int k = 0; k < 2 && rc == VV_OK; k++) {
        vv_render_settings sk = *s;
        sk.labels = side[k] == VV_SIDE_LABEL2 ? VV_LABELS_SURFACE : side[k];
        if (side[k] == VV_SIDE_LABEL2)
            sk.label_channel = VV_CH_LABEL2;
        rc = draw(ctx, v, &sk, &two[k], err);
    }
    if (rc == VV_OK)
        rc = vv_image_compose(img, &two[0], &two[1], view - 1, param, err);
    vv_image_free(&two[0]);
    vv_image_free(&two[1]);
    return rc;
}
