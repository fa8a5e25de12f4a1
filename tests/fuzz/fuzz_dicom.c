/* libFuzzer target: the callers of the DICOM interface (preprocess/reader_dicom.c), not
 * GDCM itself: the structural walk that guards GDCM from truncated files
 * (vv__dicom_precheck, the input written as a file), and the series ordering and checks
 * (vv__dicom_series_order) over slice headers made from the input's bytes: sizes, pixel
 * formats, orientations, positions, spacings and rescales. Any crash, sanitizer report or
 * leak is a finding. */
#define _GNU_SOURCE
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dicom_series.h"
#include "fuzz_tmp.h"

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_tmp_init("input.dcm");
    return 0;
}

static double take(const uint8_t **p, const uint8_t *end)
{
    if (*p + 2 > end)
        return 0;
    int16_t v;
    memcpy(&v, *p, 2);
    *p += 2;
    return v / 64.0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_put(fuzz_path, data, size);
    uint32_t len;
    int have;
    char msg[300];
    vv__dicom_precheck(fuzz_path, &len, &have, msg, sizeof msg);
    /* Headers: one per 40 input bytes, up to 64. */
    size_t n = size / 40 > 64 ? 64 : size / 40;
    if (n == 0)
        return 0;
    vv__dcm_header *h = calloc(n, sizeof *h);
    size_t *order = calloc(n, sizeof *order);
    const uint8_t *p = data, *end = data + size;
    for (size_t i = 0; i < n && h && order; i++) {
        vv__dcm_header *x = &h[i];
        x->rows = 1 + (p[0] & 3);
        x->cols = 1 + (p[1] & 3);
        x->frames = 1;
        x->bits_allocated = p[2] & 1 ? 16 : 8;
        x->pixel_representation = p[3] & 1;
        x->samples = 1 + (p[3] >> 7);
        x->have_position = !(p[4] & 1);
        x->have_orientation = !(p[4] & 2);
        p += 5;
        for (int k = 0; k < 3; k++)
            x->position[k] = take(&p, end);
        for (int k = 0; k < 6; k++)
            x->orientation[k] = take(&p, end) / 64.0;
        x->pixel_spacing[0] = take(&p, end);
        x->pixel_spacing[1] = 1;
        x->slope = 1;
        x->intercept = take(&p, end) > 100 ? 1 : 0;
        p = data + 40 * (i + 1);
    }
    if (h && order) {
        vv_error e = {0};
        double step = 0;
        if (vv__dicom_series_order(h, n, "fuzz", order, &step, &e) == VV_OK) {
            /* A permutation, sorted along the normal, with a positive step. */
            for (size_t i = 0; i < n; i++)
                if (order[i] >= n)
                    abort();
            if (n > 1 && !(step > 0) && !isnan(step))
                abort();
        }
    }
    free(h);
    free(order);
    return 0;
}
