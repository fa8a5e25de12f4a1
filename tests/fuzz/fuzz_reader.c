/* libFuzzer target: volume headers (and the first slices they describe), one format per
 * build: FUZZ_EXT is the file name's extension (".nrrd", ".nii", ".nii.gz", ".mha",
 * ".tif"). The input is written to a file of that name, opened with vv_reader_open (for
 * NIfTI the last byte picks a time point and channel of 4D and 5D images) and, when its
 * slices are small, read. Any crash, sanitizer report, leak or output on stderr is a
 * finding. */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fuzz_tmp.h"
#include "vv_preprocess.h"

#ifndef FUZZ_EXT
#define FUZZ_EXT ".nrrd"
#endif

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_tmp_init("input" FUZZ_EXT);
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    FILE *f = fopen(fuzz_path, "wb");
    if (f == NULL)
        return 0;
    if (size)
        fwrite(data, 1, size, f);
    fclose(f);
    vv_reader_desc d = {.path = fuzz_path};
    /* 4D and 5D NIfTI: the last byte picks whether and which time point and channel. */
    if (strstr(FUZZ_EXT, ".nii") && size > 0 && (data[size - 1] & 1)) {
        d.time_set = d.channel_set = 1;
        d.time = (data[size - 1] >> 4) & 3;
        d.channel = data[size - 1] >> 6;
    }
    vv_reader *r;
    vv_error e = {0};
    /* The library never prints (a bad file gets one line, from the caller): what it or the
     * format libraries write on stderr while reading is caught in a file, and anything there
     * is a finding. */
    fflush(stderr);
    int saved = dup(2);
    FILE *cap = tmpfile();
    if (saved >= 0 && cap)
        dup2(fileno(cap), 2);
    if (vv_reader_open(&r, &d, &e) == VV_OK) {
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
    fflush(stderr);
    long printed = 0;
    if (saved >= 0 && cap) {
        dup2(saved, 2);
        fseek(cap, 0, SEEK_END);
        printed = ftell(cap);
    }
    if (saved >= 0)
        close(saved);
    if (cap)
        fclose(cap);
    if (printed > 0) {
        fprintf(stderr, "fuzz_reader: the reader printed %ld bytes on stderr\n", printed);
        abort();
    }
    return 0;
}
