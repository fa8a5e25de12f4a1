/* libFuzzer target: label tables and label overrides. The first byte splits the input: the
 * rest is a label table file (id name [r g b] lines) when it is even, an override spec
 * ("hippocampus*:on,0:off") applied to a table with names when it is odd; then
 * vv_label_lut_any_visible must agree with the ids' own opacities over windows across the
 * 16-bit edge and at the top of the 32-bit range (a disagreement aborts). */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fuzz_tmp.h"
#include "vv_preprocess.h"
#include "vv_render.h"

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_tmp_init("labels.txt");
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    vv_error e = {0};
    if ((data[0] & 1) == 0) {
        FILE *f = fopen(fuzz_path, "wb");
        if (f == NULL)
            return 0;
        fwrite(data + 1, 1, size - 1, f);
        fclose(f);
        vv_label *labels = NULL;
        size_t n = 0;
        if (vv_label_table_read(fuzz_path, NULL, &labels, &n, &e) == VV_OK)
            free(labels);
        return 0;
    }
    static vv_label names[4] = {{.id = 37, .name = "Hippocampus_L"},
                                {.id = 38, .name = "Hippocampus_R"},
                                {.id = 65535, .name = "top"},
                                {.id = 4000000000u, .name = "far", .rgb = {1, 2, 3}, .has_rgb = 1}};
    vv_store_meta m = {.labels = names, .label_count = 4};
    vv_label_lut *l;
    if (vv_label_lut_create(&l, &m, NULL, &e) != VV_OK)
        return 0;
    char *spec = malloc(size);
    if (spec) {
        memcpy(spec, data + 1, size - 1);
        spec[size - 1] = '\0';
        vv_label_lut_apply(l, spec, &e);
        free(spec);
    }
    static const uint32_t base[3] = {65536 - 40, 4000000000u - 40, UINT32_MAX - 79};
    for (int w = 0; w < 3; w++) {
        float op[80];
        for (uint32_t i = 0; i < 80; i++)
            op[i] = vv_label_lut_opacity(l, base[w] + i);
        for (uint32_t a = 0; a < 80; a += 7)
            for (uint32_t b = a; b < 80; b += 5) {
                int want = 0;
                for (uint32_t i = a; i <= b; i++)
                    want |= op[i] > 0;
                if (vv_label_lut_any_visible(l, base[w] + a, base[w] + b) != want)
                    abort();
            }
    }
    vv_label_lut_destroy(l);
    return 0;
}
