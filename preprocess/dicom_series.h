/* Private to preprocess/: ordering a DICOM series (reader_dicom.c), exposed for the fuzz
 * target of the DICOM interface's callers. */
#ifndef VV_DICOM_SERIES_H
#define VV_DICOM_SERIES_H

#include <stddef.h>

#include "dicom_gdcm.h"
#include "vv_common.h"

/* Checks that n slice headers form one volume (same size, pixel format, orientation, pixel
 * spacing and rescale; a position and orientation each) and sorts them along the normal of
 * the orientation: order[] receives the indices front to back and *step the slice step
 * (mm). Two slices at one position, or uneven steps (a missing slice), are refused with the
 * positions named; path names the series in messages. */
int vv__dicom_series_order(const vv__dcm_header *h, size_t n, const char *path, size_t *order,
                           double *step, vv_error *err);
/* Whether path starts like a DICOM Part 10 file ("DICM" at byte 128). */
int vv__dicom_magic(const char *path);
/* Walks the file's structure (file meta, then the data set in implicit or explicit VR
 * little endian, sequences and items included) checking every length against the file:
 * GDCM aborts on some truncated files. Receives the Pixel Data element's length
 * (0xffffffff: encapsulated) and whether there is one. 0, or -1 with msg. */
int vv__dicom_precheck(const char *path, uint32_t *pixel_len, int *have_pixels, char *msg,
                       size_t cap);

#endif
