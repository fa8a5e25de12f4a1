/* libFuzzer target: label tables and label overrides. The first byte splits the input: the
 * rest is a label table file (id name [r g b] lines) when it is even, an override spec
 * ("hippocampus*:on,0:off") applied to a table with names when it is odd. */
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
    static vv_label names[3] = {{.id = 37, .name = "Hippocampus_L"},
                                {.id = 38, .name = "Hippocampus_R"},
                                {.id = 65535, .name = "top"}};
    vv_store_meta m = {.labels = names, .label_count = 3};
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
    vv_label_lut_destroy(l);
    return 0;
}
