/* The 64^3 head phantom (seed 11) in bricks of 16, generated and ingested in the case's
 * folder, for the render suites. */
#ifndef VV_TEST_PHANTOM_STORE_H
#define VV_TEST_PHANTOM_STORE_H

#include "vv_datasets.h"
#include "vv_preprocess.h"

/* Writes the store; its path goes to path. */
static inline int phantom_store_make(char *path, size_t cap, vv_error *e)
{
    char prefix[4200], in[4300];
    snprintf(prefix, sizeof prefix, "%s", vv_test_path("head"));
    vv_phantom_desc pd = {.dims = {64, 64, 64}, .seed = 11, .prefix = prefix, .quiet = 1};
    int rc = vv_phantom_write(&pd, e);
    if (rc != VV_OK)
        return rc;
    snprintf(in, sizeof in, "%s.nhdr", prefix);
    snprintf(path, cap, "%s.vv", prefix);
    vv_ingest_desc d = {.out = path, .brick = 16, .quiet = 1};
    d.scalar.path = in;
    vv_ingest_report rep;
    return vv_ingest_run(&d, &rep, e);
}

#endif
