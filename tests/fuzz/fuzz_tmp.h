/* Shared by the fuzz targets that go through files: a scratch folder made once per process,
 * the path of the one file in it that each input is written to, and a capture of what is
 * printed on stderr meanwhile (the library never prints: anything there is a finding). */
#ifndef VV_FUZZ_TMP_H
#define VV_FUZZ_TMP_H

#include <ftw.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

static char fuzz_path[4096];
static char fuzz_dir[4000];

static int fuzz_rm_one(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st;
    (void)flag;
    (void)ftw;
    remove(path);
    return 0;
}

/* At exit the scratch folder goes, with whatever the last input left in it. */
static void fuzz_tmp_cleanup(void)
{
    if (fuzz_dir[0])
        nftw(fuzz_dir, fuzz_rm_one, 16, FTW_DEPTH | FTW_PHYS);
}

static void fuzz_tmp_init(const char *file_name)
{
    const char *tmp = getenv("TMPDIR");
    snprintf(fuzz_dir, sizeof fuzz_dir, "%s/vvfuzz-XXXXXX", tmp ? tmp : "/tmp");
    if (mkdtemp(fuzz_dir) == NULL)
        abort();
    atexit(fuzz_tmp_cleanup);
    snprintf(fuzz_path, sizeof fuzz_path, "%s/%s", fuzz_dir, file_name);
}

/* Writes n bytes to path (fuzz_path for the one-file targets). */
static inline void fuzz_put(const char *path, const uint8_t *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (f == NULL)
        return;
    if (n)
        fwrite(data, 1, n, f);
    fclose(f);
}

typedef struct fuzz_capture {
    int saved;
    FILE *cap;
} fuzz_capture;

/* From here stderr goes to a temporary file. */
static inline fuzz_capture fuzz_capture_begin(void)
{
    fuzz_capture c;
    fflush(stderr);
    c.saved = dup(2);
    c.cap = tmpfile();
    if (c.saved >= 0 && c.cap)
        dup2(fileno(c.cap), 2);
    return c;
}

/* Restores stderr and aborts (a finding) when anything was printed, naming who. */
static inline void fuzz_capture_end(fuzz_capture *c, const char *who)
{
    fflush(stderr);
    long printed = 0;
    if (c->saved >= 0 && c->cap) {
        dup2(c->saved, 2);
        fseek(c->cap, 0, SEEK_END);
        printed = ftell(c->cap);
    }
    if (c->saved >= 0)
        close(c->saved);
    if (c->cap)
        fclose(c->cap);
    if (printed > 0) {
        fprintf(stderr, "%s: printed %ld bytes on stderr\n", who, printed);
        abort();
    }
}

#endif
