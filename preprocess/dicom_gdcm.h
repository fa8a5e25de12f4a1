/* A thin C interface to GDCM (preprocess/dicom_gdcm.cxx): the header fields a volume needs
 * from one DICOM file, and its pixels decoded from any transfer syntax GDCM reads (raw,
 * JPEG lossless and lossy, JPEG-LS, JPEG 2000, RLE). Nothing here prints: problems come
 * back as text in msg. */
#ifndef VV_DICOM_GDCM_H
#define VV_DICOM_GDCM_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct vv__dcm_header {
    char series_uid[68];
    char series_desc[68];
    char modality[20];
    char transfer_syntax[68];
    char photometric[20];
    int rows, cols, frames;
    int bits_allocated, bits_stored, pixel_representation, samples;
    double position[3];    /* Image Position (Patient) of the first frame, mm (LPS) */
    double orientation[6]; /* Image Orientation (Patient): row, then column direction */
    double pixel_spacing[2]; /* between rows, between columns (mm) */
    double frame_spacing;  /* multi-frame: the distance between frames (0 when unknown) */
    double slope, intercept;
    int have_position, have_orientation;
} vv__dcm_header;

/* Reads the header of path (up to the pixel data). 0 on success; -1 when path is not a
 * DICOM file or cannot be read (msg says why). The caller checks the file's structure first
 * (vv__dicom_precheck): GDCM aborts on some truncated files instead of failing. */
int vv__dcm_read_header(const char *path, vv__dcm_header *h, char *msg, size_t cap);

/* A multi-frame object's per-frame Image Position (Patient), from its Per-frame Functional
 * Groups (Plane Position Sequence): up to n positions into pos (3 each); returns how many
 * frames have one (0 when the object has none), or -1 with msg. */
int vv__dcm_frame_positions(const char *path, double *pos, int n, char *msg, size_t cap);

/* Decodes every frame of path into buf (rows x cols x frames samples of bits_allocated,
 * little-endian, frame after frame). 0 on success, -1 with msg. */
int vv__dcm_read_pixels(const char *path, void *buf, size_t cap, char *msg, size_t msgcap);

#ifdef __cplusplus
}
#endif

#endif
