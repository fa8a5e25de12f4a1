/* Private to preprocess/: the streaming gradient engine used by ingest. */
#ifndef VV_INGEST_PRIVATE_H
#define VV_INGEST_PRIVATE_H

#include "preprocess_private.h"

typedef struct vv__grad vv__grad;

/* Receives output slice z as three planes of kernel-unit gradient components. */
typedef int (*vv__grad_fn)(void *ctx, uint64_t z, const int32_t *gx, const int32_t *gy,
                           const int32_t *gz);

vv__grad *vv__grad_create(const uint64_t dims[3], size_t vsize, vv__grad_fn fn, void *ctx);
/* Pushes the next input slice (u8 or u16); outputs follow two slices behind. */
int vv__grad_push(vv__grad *g, const void *slice);
void vv__grad_destroy(vv__grad *g);
uint64_t vv__grad_bytes(const uint64_t dims[3]);

#endif
