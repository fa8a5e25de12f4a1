/* Private to analysis/: helpers the measurements share. */
#ifndef VV_ANALYSIS_PRIVATE_H
#define VV_ANALYSIS_PRIVATE_H

#include <stddef.h>
#include <stdint.h>

/* Whether a sorted list of n label ids holds id (binary search). */
static inline int vv__ids_has(const uint32_t *ids, size_t n, uint32_t id)
{
    size_t lo = 0, hi = n;
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (ids[mid] < id)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo < n && ids[lo] == id;
}

#endif
