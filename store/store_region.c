/* Region reads: copy the payload voxels of the bricks a box crosses into a dense buffer. */
#include "store_private.h"

#include <stdlib.h>
#include <string.h>

int vv_store_region_read(vv_store *s, int channel, int level, const uint64_t lo[3],
                         const uint64_t hi[3], void *out, vv_error *err)
{
    const vv_store_meta *m = &s->meta;
    if (channel < 0 || channel >= VV_CH_COUNT || !m->ch[channel].present)
        return vv_error_set(err, VV_ENOTFOUND, 0, "store has no %s channel",
                            vv_channel_name(channel));
    const vv_channel_info *ci = &m->ch[channel];
    if (level < 0 || level >= ci->levels)
        return vv_error_set(err, VV_EINVAL, 0, "level %d out of range (channel %s has %d)",
                            level, vv_channel_name(channel), ci->levels);
    const vv_level_info *li = &ci->level[level];
    for (int a = 0; a < 3; a++)
        if (lo[a] >= hi[a] || hi[a] > li->dims[a])
            return vv_error_set(err, VV_EINVAL, 0,
                                "box %llu..%llu on axis %d is outside level %d (0..%llu)",
                                (unsigned long long)lo[a], (unsigned long long)hi[a], a, level,
                                (unsigned long long)li->dims[a]);
    const size_t vs = vv_type_size(ci->type);
    const uint64_t B = m->brick, A = m->apron, S = B + 2 * A;
    const size_t brick_bytes = vv_store_brick_voxels(s) * vs;
    uint8_t *brick = malloc(brick_bytes);
    if (brick == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    const uint64_t ox = hi[0] - lo[0], oy = hi[1] - lo[1];
    int rc = VV_OK;
    for (uint64_t bz = lo[2] / B; rc == VV_OK && bz <= (hi[2] - 1) / B; bz++)
        for (uint64_t by = lo[1] / B; rc == VV_OK && by <= (hi[1] - 1) / B; by++)
            for (uint64_t bx = lo[0] / B; rc == VV_OK && bx <= (hi[0] - 1) / B; bx++) {
                vv_brick_key k = {(uint32_t)channel, (uint32_t)level, (uint32_t)bx,
                                  (uint32_t)by, (uint32_t)bz};
                rc = vv_store_brick_get(s, &k, brick, brick_bytes, NULL, err);
                if (rc != VV_OK)
                    break;
                uint64_t b0[3] = {bx * B, by * B, bz * B}, c0[3], c1[3];
                for (int a = 0; a < 3; a++) {
                    c0[a] = b0[a] > lo[a] ? b0[a] : lo[a];
                    c1[a] = b0[a] + B < hi[a] ? b0[a] + B : hi[a];
                }
                size_t run = (size_t)(c1[0] - c0[0]) * vs;
                for (uint64_t z = c0[2]; z < c1[2]; z++)
                    for (uint64_t y = c0[1]; y < c1[1]; y++) {
                        const uint8_t *src =
                            brick + (((z - b0[2] + A) * S + (y - b0[1] + A)) * S +
                                     (c0[0] - b0[0] + A)) * vs;
                        uint8_t *dst = (uint8_t *)out +
                                       (((z - lo[2]) * oy + (y - lo[1])) * ox + (c0[0] - lo[0])) *
                                           vs;
                        memcpy(dst, src, run);
                    }
            }
    free(brick);
    return rc;
}
