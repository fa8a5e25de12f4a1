/* libFuzzer target: Zarr arrays (the v2 and v3 metadata parsers, the codecs and the shard
 * index). The input is split: byte 0 picks v2 (even) or v3 (odd) and the time/channel pick
 * (bits 1-4), bytes 1-2 (little-endian) the length L of the metadata that follows (.zarray
 * or zarr.json), and the rest is the first chunk or shard (0.0.0, or c/0/0/0). The array is
 * opened with vv_reader_open and, when its slices are small, two slices are read. Any crash,
 * sanitizer report, leak or output on stderr is a finding. */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fuzz_read.h"
#include "vv_preprocess.h"

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static char dir[4200];

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_tmp_init("a.zarr");
    snprintf(dir, sizeof dir, "%s", fuzz_path);
    return 0;
}

static void put(const char *name, const uint8_t *p, size_t n)
{
    char path[4400];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    fuzz_put(path, p, n);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 3)
        return 0;
    int v3 = data[0] & 1;
    size_t len = (size_t)data[1] | (size_t)data[2] << 8;
    if (len > size - 3)
        len = size - 3;
    char cmd[4400];
    snprintf(cmd, sizeof cmd, "%s/c/0/0", dir);
    mkdir(dir, 0755);
    char p[4400];
    snprintf(p, sizeof p, "%s/c", dir);
    mkdir(p, 0755);
    snprintf(p, sizeof p, "%s/c/0", dir);
    mkdir(p, 0755);
    mkdir(cmd, 0755);
    /* Only this input's files: the other version's metadata goes. */
    snprintf(p, sizeof p, "%s/%s", dir, v3 ? ".zarray" : "zarr.json");
    unlink(p);
    put(v3 ? "zarr.json" : ".zarray", data + 3, len);
    put(v3 ? "c/0/0/0" : "0.0.0", data + 3 + len, size - 3 - len);
    vv_reader_desc d = {.path = dir};
    if (data[0] & 2) {
        d.time_set = 1;
        d.time = (data[0] >> 2) & 1;
    }
    if (data[0] & 8) {
        d.channel_set = 1;
        d.channel = (data[0] >> 4) & 1;
    }
    /* The library never prints (a bad file gets one line, from the caller). */
    fuzz_open_and_read(&d, "fuzz_zarr: the reader");
    return 0;
}
