/* libFuzzer target: the parsers behind command-line values: sizes (--memory), number lists
 * (--dims, --spacing, --box, --orbit), raw type names (--type), channel and type names. */
#include <stdlib.h>
#include <string.h>

#include "vv_common.h"
#include "vv_preprocess.h"
#include "vv_store.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *s = malloc(size + 1);
    if (s == NULL)
        return 0;
    memcpy(s, data, size);
    s[size] = '\0';
    uint64_t u[6], v;
    double d[6];
    vv_type t;
    int be;
    vv_parse_size(s, &v);
    for (int n = 1; n <= 6; n++) {
        vv_parse_doubles(s, d, n);
        vv_parse_u64s(s, u, n);
    }
    vv_reader_parse_raw_type(s, &t, &be);
    vv_channel_parse(s);
    vv_type_parse(s);
    vv_path_base(s);
    free(s);
    return 0;
}
