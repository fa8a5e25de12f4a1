/* A small test harness: cases registered in a table, run one by name (as CTest does) or all,
 * each in its own temporary directory. CHECK failures print file:line and fail the case. */
#ifndef VV_TEST_H
#define VV_TEST_H

#define _GNU_SOURCE
#include <ftw.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

typedef struct vv_test_case {
    const char *name;
    void (*fn)(void);
} vv_test_case;

static int vv_test_failures;
static char vv_test_dir[4096];

#define CHECK(cond)                                                                            \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);           \
            vv_test_failures++;                                                                \
        }                                                                                      \
    } while (0)

#define CHECK_EQ(a, b)                                                                         \
    do {                                                                                       \
        long long va_ = (long long)(a), vb_ = (long long)(b);                                  \
        if (va_ != vb_) {                                                                      \
            fprintf(stderr, "%s:%d: CHECK_EQ failed: %s == %lld, %s == %lld\n", __FILE__,      \
                    __LINE__, #a, va_, #b, vb_);                                               \
            vv_test_failures++;                                                                \
        }                                                                                      \
    } while (0)

/* Stops the case at the first failure of a check whose failure makes the rest meaningless. */
#define REQUIRE(cond)                                                                          \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            fprintf(stderr, "%s:%d: REQUIRE failed: %s\n", __FILE__, __LINE__, #cond);         \
            vv_test_failures++;                                                                \
            return;                                                                            \
        }                                                                                      \
    } while (0)

#define REQUIRE_OK(call, errp)                                                                 \
    do {                                                                                       \
        int rc_ = (call);                                                                      \
        if (rc_ != 0) {                                                                        \
            fprintf(stderr, "%s:%d: %s returned %d: %s\n", __FILE__, __LINE__, #call, rc_,     \
                    (errp)->msg);                                                              \
            vv_test_failures++;                                                                \
            return;                                                                            \
        }                                                                                      \
    } while (0)

/* Path inside the case's temporary directory (static buffer rotation of 8). */
static inline const char *vv_test_path(const char *name)
{
    static char bufs[8][4200];
    static int next;
    char *b = bufs[next++ % 8];
    snprintf(b, sizeof bufs[0], "%s/%s", vv_test_dir, name);
    return b;
}

static int vv_test_rm(const char *p, const struct stat *s, int f, struct FTW *w)
{
    (void)s;
    (void)f;
    (void)w;
    return remove(p);
}

static inline int vv_test_main(int argc, char **argv, const vv_test_case *cases, size_t n)
{
    int ran = 0, failed = 0;
    for (size_t i = 0; i < n; i++) {
        if (argc > 1 && strcmp(argv[1], cases[i].name) != 0)
            continue;
        const char *tmp = getenv("TMPDIR");
        snprintf(vv_test_dir, sizeof vv_test_dir, "%s/vvtest-XXXXXX", tmp ? tmp : "/tmp");
        if (mkdtemp(vv_test_dir) == NULL) {
            perror("mkdtemp");
            return 1;
        }
        vv_test_failures = 0;
        cases[i].fn();
        ran++;
        if (vv_test_failures) {
            failed++;
            fprintf(stderr, "FAIL %s (%d checks failed; files kept in %s)\n", cases[i].name,
                    vv_test_failures, vv_test_dir);
        } else if (getenv("VV_TEST_KEEP")) {
            printf("ok   %s (files kept in %s)\n", cases[i].name, vv_test_dir);
        } else {
            printf("ok   %s\n", cases[i].name);
            nftw(vv_test_dir, vv_test_rm, 16, FTW_DEPTH | FTW_PHYS);
        }
    }
    if (ran == 0) {
        fprintf(stderr, "no test named %s\n", argc > 1 ? argv[1] : "(none)");
        return 1;
    }
    return failed ? 1 : 0;
}

/* Deterministic pseudo-random numbers for test data. */
static inline uint32_t vv_test_rand(uint64_t *s)
{
    *s = *s * 6364136223846793005ULL + 1442695040888963407ULL;
    return (uint32_t)(*s >> 33);
}

#endif
