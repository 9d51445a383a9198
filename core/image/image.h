/* image.h — image files through OpenImageIO (core/image/oiio_bridge.cpp): PNG and EXR, read and write.
 * Pixels are float, interleaved, row-major, top row first, `channels` per pixel (1, 3 or 4).
 * PNG is written as 8-bit sRGB-encoded values clamped to [0,1] (no colour conversion: values are
 * taken as already display-encoded); EXR as 32-bit float. Writes are atomic (temp + rename). */
#ifndef E3G_IMAGE_H
#define E3G_IMAGE_H

#include "e3g.h"

#ifdef __cplusplus
extern "C" {
#endif

int e3g_image_write(const char *path, const float *pixels, int width, int height, int channels,
                    e3g_err *err);
/* *pixels is malloc'd. */
int e3g_image_read(const char *path, float **pixels, int *width, int *height, int *channels,
                   e3g_err *err);

#ifdef __cplusplus
}
#endif

#endif
