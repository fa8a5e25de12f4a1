/* Image checks shared by the render suites: an image comparison also asserts that the
 * images show something, so that two blank images never pass. */
#ifndef VV_TEST_IMAGE_H
#define VV_TEST_IMAGE_H

#include "vv_render.h"

/* The share of pixels that are not background: opacity at least 2 in 255. */
static inline double image_shown(const vv_image *img)
{
    size_t n = (size_t)img->width * (size_t)img->height, shown = 0;
    if (img->rgba == NULL || n == 0)
        return 0;
    for (size_t i = 0; i < n; i++)
        shown += img->rgba[4 * i + 3] >= 2.0f / 255.0f;
    return (double)shown / (double)n;
}

/* Every image the suites compare covers at least this share of its pixels. */
#define MIN_SHOWN 0.01

#define CHECK_SHOWN(img)                                                                       \
    do {                                                                                       \
        double shown_ = image_shown(img);                                                      \
        if (shown_ < MIN_SHOWN) {                                                              \
            fprintf(stderr, "%s:%d: %s shows %.4f of its pixels (a blank image)\n", __FILE__, \
                    __LINE__, #img, shown_);                                                   \
            vv_test_failures++;                                                                \
        }                                                                                      \
    } while (0)

#endif
