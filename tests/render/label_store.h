/* A small scan with two segmentations for the render suites, generated in the case's
 * folder. */
#ifndef VV_TEST_LABEL_STORE_H
#define VV_TEST_LABEL_STORE_H

#include "vv_preprocess.h"

static inline void label_store_write(const char *path, const void *a, size_t n)
{
    FILE *f = fopen(path, "wb");
    REQUIRE(f != NULL);
    REQUIRE(fwrite(a, 1, n, f) == n);
    fclose(f);
}

enum {
    LS_SAME = 1, /* label2 equals label */
    LS_PLAIN = 2, /* no value ramp along z, no gradient channel */
    LS_ONE = 4,   /* no label2 channel */
    LS_WIDE = 8   /* 32-bit ids: 7 and 8 become 70007 and 70008, 65535 4000000000 */
};

/* A 40 x 36 x 32 scan with two segmentations and its gradient channel, bricks of 16: two
 * balls and a slab of labels 3, 65535 and 7 (8 in label2, whose first ball is shifted by 3
 * voxels) over a noisy scan brighter inside them and rising along z; flags LS_*. */
static inline int make_label_store_with(const char *name, int flags, char *out, size_t cap,
                                        vv_error *e)
{
    const uint64_t d[3] = {40, 36, 32};
    size_t n = 40 * 36 * 32;
    uint16_t *v = malloc(n * 2), *la = malloc(n * 2), *lb = malloc(n * 2);
    uint64_t s = 9;
    for (size_t i = 0; i < n; i++) {
        double x = (double)(i % 40), y = (double)(i / 40 % 36), z = (double)(i / 1440);
        double r1 = (x - 14) * (x - 14) + (y - 17) * (y - 17) + (z - 15) * (z - 15);
        double r1b = (x - 17) * (x - 17) + (y - 17) * (y - 17) + (z - 15) * (z - 15);
        double r2 = (x - 29) * (x - 29) + (y - 20) * (y - 20) + (z - 18) * (z - 18);
        int box = x >= 6 && x < 34 && y >= 4 && y < 10 && z >= 5 && z < 26;
        uint16_t a = r1 < 64 ? 3 : r2 < 36 ? 65535 : box ? 7 : 0;
        uint16_t b = r1b < 64 ? 3 : r2 < 36 ? 65535 : box ? 8 : 0;
        la[i] = a;
        lb[i] = flags & LS_SAME ? a : b;
        v[i] = (uint16_t)((a ? 2000 + 500 * (a % 3) : 300) + vv_test_rand(&s) % 200 +
                          (flags & LS_PLAIN ? 0 : (uint16_t)(20 * z)));
    }
    static char in[3][4300];
    const void *src[3] = {v, la, lb};
    uint32_t *wide[2] = {NULL, NULL};
    for (int k = 0; k < 2 && (flags & LS_WIDE); k++) {
        const uint16_t *l16 = k ? lb : la;
        wide[k] = malloc(n * 4);
        if (wide[k] == NULL)
            return vv_error_set(e, VV_ENOMEM, 0, "out of memory");
        for (size_t i = 0; i < n; i++)
            wide[k][i] = l16[i] == 65535 ? 4000000000u
                         : l16[i] >= 7   ? 70000u + l16[i]
                                         : l16[i];
        src[1 + k] = wide[k];
    }
    vv_ingest_desc desc = {0};
    vv_reader_desc *rd[3] = {&desc.scalar, &desc.labels, &desc.labels2};
    for (int k = 0; k < (flags & LS_ONE ? 2 : 3); k++) {
        char f[96];
        snprintf(f, sizeof f, "%s-%d.raw", name, k);
        snprintf(in[k], sizeof in[k], "%s", vv_test_path(f));
        int w = k > 0 && (flags & LS_WIDE);
        label_store_write(in[k], src[k], n * (w ? 4 : 2));
        rd[k]->path = in[k];
        rd[k]->raw = 1;
        memcpy(rd[k]->dims, d, sizeof d);
        rd[k]->type = w ? VV_TYPE_U32 : VV_TYPE_U16;
    }
    free(wide[0]);
    free(wide[1]);
    free(v);
    free(la);
    free(lb);
    char o[96];
    snprintf(o, sizeof o, "%s.vv", name);
    snprintf(out, cap, "%s", vv_test_path(o));
    desc.out = out;
    desc.brick = 16;
    desc.quiet = 1;
    desc.threads = 2;
    desc.gradients = !(flags & LS_PLAIN);
    vv_ingest_report rep;
    return vv_ingest_run(&desc, &rep, e);
}

static inline int make_label_store(const char *name, char *out, size_t cap, vv_error *e)
{
    return make_label_store_with(name, 0, out, cap, e);
}

#endif
