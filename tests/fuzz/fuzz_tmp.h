/* Shared by the fuzz targets that go through files: a scratch folder made once per process,
 * and the path of the one file in it that each input is written to. */
#ifndef VV_FUZZ_TMP_H
#define VV_FUZZ_TMP_H

#include <stdio.h>
#include <stdlib.h>

static char fuzz_path[4096];

static void fuzz_tmp_init(const char *file_name)
{
    const char *tmp = getenv("TMPDIR");
    char dir[4000];
    snprintf(dir, sizeof dir, "%s/vvfuzz-XXXXXX", tmp ? tmp : "/tmp");
    if (mkdtemp(dir) == NULL)
        abort();
    snprintf(fuzz_path, sizeof fuzz_path, "%s/%s", dir, file_name);
}

#endif
