/* Private to store/: the store handle and the meta codec. */
#ifndef VV_STORE_PRIVATE_H
#define VV_STORE_PRIVATE_H

#include <db.h>

#include "vv_store.h"

struct vv_store {
    char *path;
    int flags;
    DB_ENV *env;
    DB *meta_db;
    DB *brick_db;
    DB_TXN *batch; /* open batch transaction, or NULL */
    vv_store_meta meta;
    int have_meta;
};

/* Meta record <-> JSON text (malloc'd). */
char *vv__meta_to_json(const vv_store_meta *m);
int vv__meta_from_json(vv_store_meta *m, const char *text, size_t len, vv_error *err);

#endif
