/* Image error against references, for bench/matched.sh: the PSNR (dB) of the mean squared
 * error over the 8-bit RGB values of every pair (REF IMG), all pairs pooled, and the share
 * of the reference's pixels that are not black (so that two empty images are seen as such).
 * Usage: vv_psnr REF1.png IMG1.png [REF2.png IMG2.png ...]
 * Prints: PSNR_DB SHOWN_FRACTION */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "vv_render.h"

int main(int argc, char **argv)
{
    if (argc < 3 || (argc - 1) % 2 != 0) {
        fprintf(stderr, "usage: vv_psnr REF1.png IMG1.png [REF2.png IMG2.png ...]\n");
        return 2;
    }
    double sse = 0;
    size_t values = 0, shown = 0, pixels = 0;
    for (int k = 1; k + 1 < argc; k += 2) {
        int w[2], h[2];
        uint8_t *rgb[2] = {NULL, NULL};
        for (int j = 0; j < 2; j++) {
            vv_error err = {0};
            if (vv_png_read_rgb8(argv[k + j], &w[j], &h[j], &rgb[j], &err) != VV_OK) {
                fprintf(stderr, "vv_psnr: %s: %s\n", argv[k + j], err.msg);
                free(rgb[0]);
                return 1;
            }
        }
        if (w[0] != w[1] || h[0] != h[1]) {
            fprintf(stderr, "vv_psnr: %s is %dx%d, %s %dx%d\n", argv[k], w[0], h[0], argv[k + 1],
                    w[1], h[1]);
            free(rgb[0]);
            free(rgb[1]);
            return 1;
        }
        size_t n = (size_t)w[0] * h[0];
        for (size_t i = 0; i < n; i++) {
            const uint8_t *a = rgb[0] + 3 * i, *b = rgb[1] + 3 * i;
            for (int c = 0; c < 3; c++) {
                double d = (double)a[c] - b[c];
                sse += d * d;
            }
            shown += a[0] > 2 || a[1] > 2 || a[2] > 2;
        }
        values += 3 * n;
        pixels += n;
        free(rgb[0]);
        free(rgb[1]);
    }
    double mse = sse / (double)values;
    printf("%.2f %.3f\n", mse > 0 ? 10 * log10(255.0 * 255.0 / mse) : INFINITY,
           (double)shown / (double)pixels);
    return 0;
}
