/* Writes hostile and broken input files for the command-line tests into a folder. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <tiffio.h>
#include <zlib.h>

static void put(const char *dir, const char *name, const void *data, size_t n)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (f) {
        fwrite(data, 1, n, f);
        fclose(f);
    }
}

/* A NIfTI-1 single-file header (348 bytes + 4 extension bytes). */
static void nifti_header(uint8_t h[352], int16_t nx, int16_t ny, int16_t nz, int16_t dt,
                         int16_t bits)
{
    memset(h, 0, 352);
    int32_t sz = 348;
    memcpy(h, &sz, 4);
    int16_t dim[8] = {3, nx, ny, nz, 1, 1, 1, 1};
    memcpy(h + 40, dim, 16);
    memcpy(h + 70, &dt, 2);
    memcpy(h + 72, &bits, 2);
    float pix[8] = {1, 1, 1, 1, 1, 1, 1, 1};
    memcpy(h + 76, pix, 32);
    float off = 352;
    memcpy(h + 108, &off, 4);
    memcpy(h + 344, "n+1\0", 4);
}

/* A NIfTI-2 single-file header (540 bytes + 4 extension bytes), nt time points. */
static void nifti2_header(uint8_t h[544], int64_t nx, int64_t ny, int64_t nz, int64_t nt,
                          int16_t dt, int16_t bits)
{
    memset(h, 0, 544);
    int32_t sz = 540;
    memcpy(h, &sz, 4);
    memcpy(h + 4, "n+2\0\r\n\032\n", 8);
    memcpy(h + 12, &dt, 2);
    memcpy(h + 14, &bits, 2);
    int64_t dim[8] = {nt > 1 ? 4 : 3, nx, ny, nz, nt, 1, 1, 1};
    memcpy(h + 16, dim, 64);
    double pix[8] = {1, 1, 1, 1, 1, 1, 1, 1};
    memcpy(h + 104, pix, 64);
    int64_t off = 544;
    memcpy(h + 168, &off, 8);
}

/* A TIFF page of 40 x 24 pixels: spp samples of bits each, in 16 x 16 tiles or strips. */
static void tiff_page(TIFF *t, int spp, int bits, int tiled)
{
    static uint8_t px[40 * 24 * 3 * 2];
    for (size_t i = 0; i < sizeof px; i++)
        px[i] = (uint8_t)(i * 13 + 5);
    TIFFSetField(t, TIFFTAG_IMAGEWIDTH, 40);
    TIFFSetField(t, TIFFTAG_IMAGELENGTH, 24);
    TIFFSetField(t, TIFFTAG_BITSPERSAMPLE, bits);
    TIFFSetField(t, TIFFTAG_SAMPLESPERPIXEL, spp);
    TIFFSetField(t, TIFFTAG_PHOTOMETRIC, spp == 3 ? PHOTOMETRIC_RGB : PHOTOMETRIC_MINISBLACK);
    TIFFSetField(t, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(t, TIFFTAG_COMPRESSION, COMPRESSION_ADOBE_DEFLATE);
    size_t row = 40 * (size_t)spp * (size_t)bits / 8;
    if (tiled) {
        TIFFSetField(t, TIFFTAG_TILEWIDTH, 16);
        TIFFSetField(t, TIFFTAG_TILELENGTH, 16);
        for (uint32_t y = 0; y < 24; y += 16)
            for (uint32_t x = 0; x < 40; x += 16)
                TIFFWriteTile(t, px, x, y, 0, 0);
    } else {
        TIFFSetField(t, TIFFTAG_ROWSPERSTRIP, 8);
        for (uint32_t y = 0; y < 24; y++)
            TIFFWriteScanline(t, px + y * row, y, 0);
    }
    TIFFWriteDirectory(t);
}

static void tiff_file(const char *dir, const char *name, int pages, int spp, int bits,
                      int tiled)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    TIFF *t = TIFFOpen(path, "w");
    if (t == NULL)
        return;
    for (int i = 0; i < pages; i++)
        tiff_page(t, spp, bits, tiled);
    TIFFClose(t);
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: mkbad DIR\n");
        return 2;
    }
    const char *d = argv[1];
    static uint8_t data[64 * 64 * 64 * 2];
    for (size_t i = 0; i < sizeof data; i++)
        data[i] = (uint8_t)(i * 7 + (i >> 9));
    put(d, "short.raw", data, 64 * 64 * 63 * 2);     /* one slice short of 64^3 u16 */
    put(d, "long.raw", data, 64 * 64 * 64 * 2);      /* 64^3 u16, read as 64^3 u8 */
    const char *h1 = "NRRD0004\ntype: blah\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n";
    put(d, "badtype.nrrd", h1, strlen(h1));
    const char *h2 = "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 2000000 2000000 2000000\n"
                     "encoding: raw\nendian: little\n\n";
    put(d, "huge.nrrd", h2, strlen(h2));
    const char *h3 = "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 4 4 -4\nencoding: raw\n\n";
    put(d, "negative.nrrd", h3, strlen(h3));
    const char *h4 = "ObjectType = Image\nNDims = 3\nDimSize = 100000 100000 100000\n"
                     "ElementType = MET_USHORT\nElementDataFile = long.raw\n";
    put(d, "huge.mhd", h4, strlen(h4));
    const char *h5 = "ObjectType = Image\nNDims = 3\nDimSize = 64 64 64\n"
                     "ElementType = MET_USHORT\nElementDataFile = short.raw\n";
    put(d, "short.mhd", h5, strlen(h5));
    uint8_t h[352];
    nifti_header(h, -5, 10, 10, 4, 16);
    put(d, "negdim.nii", h, 352);
    nifti_header(h, 32767, 32767, 32767, 4, 16);
    put(d, "hugedim.nii", h, 352);
    nifti_header(h, 8, 8, 8, 1536 /* DT_FLOAT128 */, 128);
    put(d, "float128.nii", h, 352);
    nifti_header(h, 8, 8, 8, 7777 /* no such type */, 16);
    put(d, "baddt.nii", h, 352);
    /* TIFF: an RGB page, and a tiled 16-bit stack (bad_input.sh damages copies of it). */
    TIFFSetErrorHandler(NULL);
    TIFFSetWarningHandler(NULL);
    tiff_file(d, "rgb.tif", 1, 3, 8, 0);
    tiff_file(d, "tiled.tif", 3, 1, 16, 1);
    /* NIfTI-2: an axis of 2^41 voxels, a header cut short, a 4D series of 3 time points of
     * 4^3 u8 (its data one byte short), and a good 4D one. */
    static uint8_t n2[544 + 3 * 64];
    nifti2_header(n2, (int64_t)1 << 41, 4, 4, 1, 2, 8);
    put(d, "hugedim2.nii", n2, 544);
    nifti2_header(n2, 4, 4, 4, 1, 2, 8);
    put(d, "cut2.nii", n2, 400);
    nifti2_header(n2, 4, 4, 4, 3, 2 /* DT_UINT8 */, 8);
    memcpy(n2 + 544, data, 3 * 64);
    put(d, "series2.nii", n2, sizeof n2);
    put(d, "short2.nii", n2, sizeof n2 - 1);
    /* Zero and negative voxel sizes (pixdim[2], pixdim[3]), with their 512 bytes of data. */
    static uint8_t nii[352 + 512];
    nifti_header(nii, 8, 8, 8, 2 /* DT_UINT8 */, 8);
    float zero = 0, neg = -2;
    memcpy(nii + 76 + 8, &zero, 4);
    put(d, "zerospacing.nii", nii, sizeof nii);
    nifti_header(nii, 8, 8, 8, 2, 8);
    memcpy(nii + 76 + 12, &neg, 4);
    put(d, "negspacing.nii", nii, sizeof nii);
    static char h6[256 + 64];
    int n6 = snprintf(h6, 256, "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\n"
                               "spacings: 1 -1 1\nencoding: raw\n\n");
    put(d, "negspacing.nrrd", h6, (size_t)n6 + 64);
    /* A gzip NIfTI cut in the middle of its data. */
    nifti_header(h, 64, 64, 64, 512 /* DT_UINT16 */, 16);
    uint8_t img[352 + sizeof data];
    memcpy(img, h, 352);
    memcpy(img + 352, data, sizeof data);
    uLongf clen = compressBound(sizeof img) + 64;
    static uint8_t gz[sizeof data + 4096];
    z_stream zs = {0};
    deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
    zs.next_in = img;
    zs.avail_in = sizeof img;
    zs.next_out = gz;
    zs.avail_out = (uInt)clen;
    deflate(&zs, Z_FINISH);
    size_t full = zs.total_out;
    deflateEnd(&zs);
    put(d, "cut.nii.gz", gz, full / 2);
    put(d, "good.nii.gz", gz, full);
    put(d, "notgzip.nii.gz", data, 1000);
    return 0;
}
