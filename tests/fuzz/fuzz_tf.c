/* libFuzzer target: transfer function JSON documents, against a u16 scan with a histogram. */
#include <stdlib.h>
#include <string.h>

#include "vv_render.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static vv_store_meta m;
    static uint64_t hist[65536];
    if (!m.ch[VV_CH_SCALAR].present) {
        m.ch[VV_CH_SCALAR].present = 1;
        m.ch[VV_CH_SCALAR].type = VV_TYPE_U16;
        m.ch[VV_CH_SCALAR].source_type = VV_TYPE_I16;
        m.ch[VV_CH_SCALAR].scale = 1;
        m.ch[VV_CH_SCALAR].offset = -1024;
        m.ch[VV_CH_SCALAR].vmax = 4000;
        for (int i = 0; i < 4000; i++)
            hist[i] = (uint64_t)(i % 97);
    }
    vv_tf *tf = NULL;
    vv_error e = {0};
    if (vv_tf_parse(&tf, (const char *)data, size, "fuzz.json", &m, hist, &e) == VV_OK) {
        float rgba[4];
        vv_tf_lookup(tf, 1234.5f, rgba);
        vv_tf_range_empty(tf, 0, 65535);
        vv_tf_destroy(tf);
    }
    return 0;
}
