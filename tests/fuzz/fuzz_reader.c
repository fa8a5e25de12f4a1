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

#include "fuzz_read.h"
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
    fuzz_put(fuzz_path, data, size);
    vv_reader_desc d = {.path = fuzz_path};
    /* 4D and 5D NIfTI: the last byte picks whether and which time point and channel. */
    if (strstr(FUZZ_EXT, ".nii") && size > 0 && (data[size - 1] & 1)) {
        d.time_set = d.channel_set = 1;
        d.time = (data[size - 1] >> 4) & 3;
        d.channel = data[size - 1] >> 6;
    }
    /* The library never prints (a bad file gets one line, from the caller). */
    fuzz_open_and_read(&d, "fuzz_reader: the reader");
    return 0;
}
