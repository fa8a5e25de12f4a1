/* libFuzzer target: brick records as they come out of the database: the header parser and
 * the decoder (LZO1X-1, LZ4, zstd, byte-plane shuffle, prediction, CRC) into a brick buffer,
 * and key unpacking. */
#include <stdlib.h>
#include <string.h>

#include "vv_store.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static uint8_t out[34 * 34 * 34 * 4];
    vv_error e = {0};
    vv_brick_header h;
    if (size >= 8) {
        vv_brick_key k;
        vv_brick_key_unpack(data, &k);
    }
    if (vv_brick_header_parse(data, size, &h, &e) == VV_OK)
        vv_brick_decode(data, size, out, sizeof out, &h, &e);
    /* A small output buffer must be refused, not overrun. */
    vv_brick_decode(data, size, out, 100, &h, &e);
    return 0;
}
