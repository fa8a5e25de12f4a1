/* libFuzzer target: view states of volvault serve (the bodies of frame requests), parsed as
 * the server parses them, and, when valid, the transfer function and cuts they carry. */
#include <stdlib.h>
#include <string.h>

#include "serve.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static vv_store_meta m;
    if (!m.ch[VV_CH_SCALAR].present) {
        m.ch[VV_CH_SCALAR].present = 1;
        m.ch[VV_CH_SCALAR].type = VV_TYPE_U16;
        m.ch[VV_CH_SCALAR].scale = 1;
        m.ch[VV_CH_SCALAR].vmax = 4000;
    }
    vv_serve_state st;
    vv_error e = {0};
    if (vv_serve_state_parse(&st, (const char *)data, size, 2, &e) != VV_OK)
        return 0;
    if (st.view.width < 16 || st.view.height < 16 || st.store < 0 || st.store > 1 ||
        st.cut_count > VV_MAX_CUTS || strlen(st.labels_spec) >= sizeof st.labels_spec)
        abort(); /* the parser let an invalid state through */
    if (st.tf_json) {
        vv_tf *tf = NULL;
        if (vv_tf_parse(&tf, st.tf_json, strlen(st.tf_json), "tf", &m, NULL, &e) == VV_OK)
            vv_tf_destroy(tf);
    }
    vv_serve_state_free(&st);
    return 0;
}
