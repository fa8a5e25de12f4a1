/* Shared by the reader fuzz targets: open a volume and, when its slices are small, read the
 * first two, with stderr captured (anything printed is a finding, named by who). */
#ifndef VV_FUZZ_READ_H
#define VV_FUZZ_READ_H

#include "fuzz_tmp.h"
#include "vv_preprocess.h"

static inline void fuzz_open_and_read(const vv_reader_desc *d, const char *who)
{
    vv_reader *r;
    vv_error e = {0};
    fuzz_capture cap = fuzz_capture_begin();
    if (vv_reader_open(&r, d, &e) == VV_OK) {
        const vv_volume_info *in = vv_reader_info(r);
        size_t slice = in->dims[0] * in->dims[1] * vv_type_size(in->type);
        if (slice > 0 && slice <= (1u << 20) && in->dims[2] > 0) {
            void *buf = malloc(slice * 2);
            uint64_t n = in->dims[2] < 2 ? in->dims[2] : 2;
            if (buf)
                vv_reader_read(r, buf, n, &e);
            free(buf);
        }
        vv_reader_close(r);
    }
    fuzz_capture_end(&cap, who);
}

#endif
