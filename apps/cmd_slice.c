/* volvault slice. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "vv_render.h"

const char vv_usage_slice[] =
    "usage: volvault slice STORE [options]\n"
    "\n"
    "Writes a PNG of one plane through the scan, with the segmentation drawn over it. The\n"
    "image has square pixels in physical units, so anisotropic voxels keep their shape; the\n"
    "scan is sampled trilinearly, labels nearest. Only the bricks the plane crosses are read.\n"
    "Axis slices show x|y (z), x|z (y) and y|z (x) to the right|up.\n"
    "  --axis x|y|z          slice across this axis (default z)\n"
    "  --index I             level-0 voxel index along it (default: the middle)\n"
    "  --plane PX,PY,PZ,NX,NY,NZ   an oblique plane through a point with a normal, in\n"
    "                        physical units; the projection of +z is up\n"
    "  --level L             pyramid level sampled (default 0)\n"
    "  --pixel P             pixel size in physical units (default: the finest in-plane\n"
    "                        voxel size at the level)\n"
    "  --window-level W,L    grayscale window and level in original units (default: the\n"
    "                        1st to 99th percentile of the histogram)\n"
    "  --tf FILE|PRESET      colours of the scan from a transfer function instead\n"
    "  --channel C           label (default when present), label2 or none\n"
    "  --overlay O           fill (default), outline, both or none\n"
    "  --opacity A           opacity of the fill (default 0.4)\n"
    "  --labels SPEC         per-label overrides: SELECTOR:ACTION,... with selectors ID,\n"
    "                        LO-HI, * or a name pattern and actions on, off, opacity=F,\n"
    "                        color=RRGGBB (e.g. '*:off,hippocampus*:on')\n"
    "  --label-names FILE    label names and colours instead of the store's table\n"
    "  -o OUT.png            output (default slice.png)\n";

int vv_cmd_slice(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "slice");
    vv_slice_desc d = {.axis = 2, .label_channel = -2, .overlay = VV_OVERLAY_FILL,
                       .opacity = 0.4};
    const char *path = NULL, *out = "slice.png", *tfname = NULL, *spec = NULL, *names = NULL;
    int have_index = 0, have_wl = 0;
    double wl[2], plane[6];
    uint64_t v;
    for (const char *arg; (arg = vv_args_next(&a)) && !a.bad;) {
        if (vv_args_opt(&a, arg, "--axis")) {
            const char *x = a.value ? a.value : "";
            if (strlen(x) != 1 || !strchr("xyz", x[0]))
                vv_args_fail(&a, "--axis wants x, y or z, got '%s'", x);
            else
                d.axis = x[0] - 'x';
        } else if (vv_args_opt(&a, arg, "--index")) {
            if (vv_args_u64(&a, "--index", 0, UINT32_MAX, &v) == 0)
                d.index = v;
            have_index = 1;
        } else if (vv_args_opt(&a, arg, "--plane")) {
            if (a.value == NULL || vv_parse_doubles(a.value, plane, 6) != VV_OK)
                vv_args_fail(&a, "--plane wants PX,PY,PZ,NX,NY,NZ, got '%s'",
                             a.value ? a.value : "");
            d.axis = -1;
            memcpy(d.point, plane, sizeof d.point);
            memcpy(d.normal, plane + 3, sizeof d.normal);
        } else if (vv_args_opt(&a, arg, "--level")) {
            if (vv_args_u64(&a, "--level", 0, VV_MAX_LEVELS - 1, &v) == 0)
                d.level = (int)v;
        } else if (vv_args_opt(&a, arg, "--pixel")) {
            if (a.value == NULL || vv_parse_doubles(a.value, &d.pixel, 1) != VV_OK ||
                !(d.pixel > 0))
                vv_args_fail(&a, "--pixel wants a positive size, got '%s'",
                             a.value ? a.value : "");
        } else if (vv_args_opt(&a, arg, "--window-level")) {
            if (a.value == NULL || vv_parse_doubles(a.value, wl, 2) != VV_OK || !(wl[0] > 0))
                vv_args_fail(&a, "--window-level wants W,L with W > 0, got '%s'",
                             a.value ? a.value : "");
            have_wl = 1;
        } else if (vv_args_opt(&a, arg, "--tf")) {
            tfname = a.value;
        } else if (vv_args_opt(&a, arg, "--channel")) {
            const char *c = a.value ? a.value : "";
            int ch = vv_channel_parse(c);
            if (strcmp(c, "none") == 0)
                d.label_channel = -1;
            else if (ch == VV_CH_LABEL || ch == VV_CH_LABEL2)
                d.label_channel = ch;
            else
                vv_args_fail(&a, "--channel wants label, label2 or none, got '%s'", c);
        } else if (vv_args_opt(&a, arg, "--overlay")) {
            static const char *names_[] = {"none", "fill", "outline", "both"};
            int k = -1;
            for (int i = 0; a.value && i < 4; i++)
                if (strcmp(a.value, names_[i]) == 0)
                    k = i;
            if (k < 0)
                vv_args_fail(&a, "--overlay wants fill, outline, both or none, got '%s'",
                             a.value ? a.value : "");
            d.overlay = k;
        } else if (vv_args_opt(&a, arg, "--opacity")) {
            if (a.value == NULL || vv_parse_doubles(a.value, &d.opacity, 1) != VV_OK ||
                !(d.opacity >= 0 && d.opacity <= 1))
                vv_args_fail(&a, "--opacity wants a number from 0 to 1, got '%s'",
                             a.value ? a.value : "");
        } else if (vv_args_opt(&a, arg, "--labels")) {
            spec = a.value;
        } else if (vv_args_opt(&a, arg, "--label-names")) {
            names = a.value;
        } else if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output")) {
            out = a.value;
        } else {
            vv_args_other(&a, arg, &path);
        }
    }
    if (a.bad)
        return 2;
    if (path == NULL)
        return vv_args_fail(&a, "needs STORE");
    if (have_index && d.axis < 0)
        return vv_args_fail(&a, "--index goes with --axis, not with --plane");
    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    vv_error err = {0};
    vv_tf *tf = NULL;
    vv_label_lut *lut = NULL;
    vv_image img = {0};
    int rc = 1;
    uint64_t *hist = calloc(65536, sizeof *hist);
    if (hist && vv_store_histogram_get(s, VV_CH_SCALAR, hist, 65536, &err) != VV_OK) {
        free(hist);
        hist = NULL;
        vv_error_clear(&err);
    }
    if (d.label_channel == -2)
        d.label_channel = m->ch[VV_CH_LABEL].present ? VV_CH_LABEL : -1;
    if (d.axis >= 0 && !have_index)
        d.index = m->dims[d.axis] / 2;
    int r = have_wl  ? vv_tf_window(&tf, wl[0], wl[1], m, &err)
            : tfname ? vv_tf_load(&tf, tfname, m, hist, &err)
                     : vv_tf_default(&tf, m, hist, &err);
    if (r == VV_OK && d.label_channel >= 0) {
        r = vv_label_lut_create(&lut, m, names, &err);
        if (r == VV_OK && spec)
            r = vv_label_lut_apply(lut, spec, &err);
    }
    d.tf = tf;
    d.lut = lut;
    vv_slice_stats st;
    if (r == VV_OK)
        r = vv_slice_render(s, &d, &img, NULL, &st, &err);
    const double black[3] = {0, 0, 0};
    if (r == VV_OK)
        r = vv_image_write_png(&img, black, out, &err);
    if (r != VV_OK) {
        vv_log_error("slice: %s: %s", path, err.msg);
    } else {
        rc = 0;
        if (d.axis >= 0)
            printf("wrote %s: %d x %d pixels of %.4g %s, %c = %llu, level %d, %llu bricks read\n",
                   out, img.width, img.height, st.pixel, m->unit, "xyz"[d.axis],
                   (unsigned long long)d.index, d.level, (unsigned long long)st.bricks_read);
        else
            printf("wrote %s: %d x %d pixels of %.4g %s, oblique plane, level %d, %llu bricks "
                   "read\n",
                   out, img.width, img.height, st.pixel, m->unit, d.level,
                   (unsigned long long)st.bricks_read);
    }
    vv_image_free(&img);
    vv_label_lut_destroy(lut);
    vv_tf_destroy(tf);
    free(hist);
    vv_store_close(s);
    return rc;
}
