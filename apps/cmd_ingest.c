/* volvault ingest, volvault phantom. */
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "vv_datasets.h"
#include "vv_mpi.h"
#include "vv_preprocess.h"

const char vv_usage_ingest[] =
    "usage: volvault ingest INPUT -o STORE [options]\n"
    "\n"
    "Reads INPUT once, slab by slab, and writes a compressed multiresolution brick octree\n"
    "(LZO1X-1, LZ4 or zstd bricks in Berkeley DB). The store is built as STORE.partial and\n"
    "renamed to STORE only when complete.\n"
    "\n"
    "INPUT formats: NRRD (.nrrd, .nhdr; raw or gzip), NIfTI-1 and NIfTI-2 (.nii, .nii.gz,\n"
    "    .hdr/.img), MetaImage (.mhd, .mha), TIFF slices (a folder, a quoted glob, or a\n"
    "    multi-page .tif; BigTIFF, tiles, integer and float samples), OME-Zarr 0.4 and 0.5\n"
    "    (a .zarr folder, a multiscale image group or an array; Zarr v2 and v3 with shards;\n"
    "    raw, blosc, zstd, gzip; an image-label group as --labels), DICOM (a folder, a\n"
    "    quoted glob, @LIST of files one a line, or a multi-frame file; any transfer syntax\n"
    "    GDCM reads), or raw:\n"
    "  --series UID          DICOM: the series to read from a folder of several\n"
    "  --dims X,Y,Z          raw voxels per axis\n"
    "  --type T              raw voxel type: u8 u16 i16 u16be i16be f32 (also u32 i32 f64)\n"
    "  --header-bytes N      bytes to skip at the start of a raw file (default 0)\n"
    "  --spacing A,B,C       voxel size (overrides the header; default 1,1,1)\n"
    "  --unit U              spacing unit (default mm)\n"
    "  --time T              4D/5D NIfTI or Zarr: the time point (0-based; needed when\n"
    "                        there are several)\n"
    "  --channel C           NIfTI or Zarr: the channel (vector component) to ingest\n"
    "\n"
    "Channels:\n"
    "  --labels FILE         segmentation on the same grid: ids of u8, u16 or u32 (stored\n"
    "                        as such; i8/i16 kept in 16 bits and i32/u64/i64 in 32 bits\n"
    "                        when the ids fit, else refused naming the first that does\n"
    "                        not). Raw label files take the scan's --dims and\n"
    "                        --labels-type T (default u8).\n"
    "  --labels2 FILE        a second segmentation, for comparisons (--labels2-type T)\n"
    "  --label-names FILE    label table: lines 'id name [r g b]' (MRIcron .txt files work);\n"
    "                        a .lut beside it with the same stem gives colours\n"
    "  --label-lut FILE      colours from an MRIcron/ImageJ .lut (768 bytes)\n"
    "  --gradients           add the gradient channel (5x5x5 Sobel at level 0, packed\n"
    "                        8:8:8 direction + 8-bit magnitude); reads the scan twice\n"
    "\n"
    "Values: u8 and u16 scans are stored as they are. Signed, 32-bit and float scans are\n"
    "mapped to u16 from their range (one extra pass), exactly when the range spans at most\n"
    "65536 integers; the scale and offset are recorded so values show in original units.\n"
    "  --window LO,HI        map [LO,HI] to 0..65535 instead (no extra pass)\n"
    "  --filter F            filter the scan as it streams in, after that mapping:\n"
    "                        gaussian:SIGMA (voxels, up to 8; reach ceil(3 SIGMA)) or\n"
    "                        median:3|5 (of the 3^3 or 5^3 voxels around); borders clamp,\n"
    "                        labels are not filtered; recorded in the store (info)\n"
    "\n"
    "Layout and resources:\n"
    "  --brick N             brick payload edge (default 32)\n"
    "  --apron N             replicated border voxels per side (default 1)\n"
    "  --codec C             brick codec: lzo (LZO1X-1, the default), lz4 or zstd (level 1);\n"
    "                        every reader reads all three\n"
    "  --memory SIZE         memory budget (default 512M). Whole slices need about\n"
    "                        X*Y*(B+2A+1)*bytes*4/3 per channel plus 60 MiB; when that is\n"
    "                        more, the input is read in columns of bricks instead (the\n"
    "                        widest that fit), whose need does not grow with X*Y. Inputs\n"
    "                        that cannot be read at an offset (gzip, TIFF, Zarr, DICOM)\n"
    "                        are then first copied to a scratch file in STORE.partial (as\n"
    "                        large as the input, uncompressed; removed at the end). A\n"
    "                        budget below every choice is refused with the minimum named\n"
    "  --tile N              read in columns of NxN bricks (N a power of two >= 2)\n"
    "                        whatever the budget\n"
    "  --threads N           compression workers (default: number of CPUs)\n"
    "  --writers N           writer threads, 1..8, each writing its own shard of the store\n"
    "                        (STORE/shard-K; default 2 for inputs of 64 MiB and more, else\n"
    "                        1); --resume needs the same number\n"
    "  --force               replace an existing STORE (once the new one is complete), or\n"
    "                        discard an interrupted STORE.partial and start over\n"
    "  --resume              finish the ingest interrupted at STORE.partial (killed, or out\n"
    "                        of disk space): give the same inputs and options; they are\n"
    "                        checked (path, size, modification time, first and last MiB),\n"
    "                        bricks already committed are not written again, and the store\n"
    "                        comes out the same as an uninterrupted ingest's\n"
    "  --quiet               no progress bar\n"
    "  --verbose             also print where the pipeline's stages waited\n"
    "\n"
    "Under mpirun (mpirun -np N volvault ingest ..., docs/SCALE.md) the ranks split the grid\n"
    "into columns of bricks, at least one per rank, and write a sharded store: rank 0's\n"
    "store holds the meta, the coarser levels and its columns, and STORE/shard-K rank K's\n"
    "columns. Every command opens it as one store, brick for brick the same as a single\n"
    "process's ingest. Each shard resumes on its own (--resume with the same N); rank 0\n"
    "shows the progress of its part; a rank that fails ends every rank with its error.\n";

const char vv_usage_phantom[] =
    "usage: volvault phantom --size N|X,Y,Z -o PREFIX [--kind head|neuron] [--seed S]\n"
    "                        [--noise SD] [--quiet]\n"
    "\n"
    "Writes a deterministic CT-like 16-bit head phantom (soft tissue, bone shell, brain,\n"
    "ventricles, a branching vessel tree, noise of SD units, default 20) and its u8 label\n"
    "volume, streamed slice by slice:\n"
    "  PREFIX.raw, PREFIX.nhdr                 u16 little-endian values and NRRD header\n"
    "  PREFIX-labels.raw, PREFIX-labels.nhdr   u8 labels (0 air, 1 soft tissue, 2 bone,\n"
    "                                          3 brain, 4 vessel, 5 ventricle)\n"
    "  PREFIX-labels.txt                       the label table with colours\n"
    "--kind neuron writes a sparse neuron-like tree instead: a soma (1500, label 3) and\n"
    "seven neurites branching nine times (1350, label 4) over a background of 30.\n";

static int parse_raw(vv_args *a, const char *arg, vv_reader_desc *rd, int *matched)
{
    *matched = 1;
    if (vv_args_opt(a, arg, "--dims")) {
        if (a->value && vv_parse_u64s(a->value, rd->dims, 3) != VV_OK)
            return vv_args_fail(a, "--dims wants X,Y,Z, got '%s'", a->value);
        rd->raw = 1;
    } else if (vv_args_opt(a, arg, "--type")) {
        if (a->value && vv_reader_parse_raw_type(a->value, &rd->type, &rd->big_endian))
            return vv_args_fail(a, "--type: unknown voxel type '%s' (u8 u16 i16 u16be i16be f32)",
                                a->value);
        rd->raw = 1;
    } else if (vv_args_opt(a, arg, "--header-bytes")) {
        return vv_args_u64(a, "--header-bytes", 0, UINT64_MAX / 2, &rd->header_bytes);
    } else if (vv_args_opt(a, arg, "--spacing")) {
        if (a->value && (vv_parse_doubles(a->value, rd->spacing, 3) != VV_OK ||
                         !(rd->spacing[0] > 0 && rd->spacing[1] > 0 && rd->spacing[2] > 0)))
            return vv_args_fail(a, "--spacing wants three positive numbers A,B,C, got '%s'",
                                a->value);
    } else if (vv_args_opt(a, arg, "--unit")) {
        rd->unit = a->value;
    } else if (vv_args_opt(a, arg, "--time")) {
        rd->time_set = 1;
        return vv_args_u64(a, "--time", 0, UINT64_MAX / 2, &rd->time);
    } else if (vv_args_opt(a, arg, "--channel")) {
        rd->channel_set = 1;
        return vv_args_u64(a, "--channel", 0, UINT64_MAX / 2, &rd->channel);
    } else {
        *matched = 0;
    }
    return 0;
}

static int label_desc(vv_args *a, vv_reader_desc *ld, const vv_reader_desc *scan,
                      const char *type)
{
    if (ld->path == NULL)
        return 0;
    size_t n = strlen(ld->path);
    if (n > 4 && strcmp(ld->path + n - 4, ".raw") == 0) {
        ld->raw = 1;
        memcpy(ld->dims, scan->dims, sizeof ld->dims);
        memcpy(ld->spacing, scan->spacing, sizeof ld->spacing);
        if (vv_reader_parse_raw_type(type ? type : "u8", &ld->type, &ld->big_endian))
            return vv_args_fail(a, "unknown label voxel type '%s'", type);
        if (!scan->raw)
            return vv_args_fail(a, "%s: a raw label file needs a raw scan's --dims", ld->path);
    }
    return 0;
}

int vv_cmd_ingest(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "ingest");
    vv_ingest_desc d = {0};
    const char *ltype = NULL, *l2type = NULL, *arg;
    int verbose = 0;
    uint64_t v;
    while ((arg = vv_args_next(&a)) != NULL && !a.bad) {
        int matched;
        parse_raw(&a, arg, &d.scalar, &matched);
        if (matched)
            continue;
        if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output"))
            d.out = a.value;
        else if (vv_args_opt(&a, arg, "--labels"))
            d.labels.path = a.value;
        else if (vv_args_opt(&a, arg, "--labels2"))
            d.labels2.path = a.value;
        else if (vv_args_opt(&a, arg, "--labels-type"))
            ltype = a.value;
        else if (vv_args_opt(&a, arg, "--labels2-type"))
            l2type = a.value;
        else if (vv_args_opt(&a, arg, "--label-names"))
            d.label_names = a.value;
        else if (vv_args_opt(&a, arg, "--label-lut"))
            d.label_lut = a.value;
        else if (vv_args_flag(&a, arg, "--gradients"))
            d.gradients = 1;
        else if (vv_args_opt(&a, arg, "--series"))
            d.scalar.series = a.value;
        else if (vv_args_opt(&a, arg, "--filter")) {
            vv_error fe = {0};
            if (a.value && vv_filter_parse(a.value, &d.filter, &fe) != VV_OK)
                vv_args_fail(&a, "%s", fe.msg);
        } else if (vv_args_opt(&a, arg, "--codec")) {
            if (a.value && vv_codec_parse(a.value, &d.codec) != VV_OK)
                vv_args_fail(&a, "--codec wants lzo, lz4 or zstd, got '%s'", a.value);
        }
        else if (vv_args_flag(&a, arg, "--force"))
            d.force = 1;
        else if (vv_args_flag(&a, arg, "--resume"))
            d.resume = 1;
        else if (vv_args_flag(&a, arg, "--quiet"))
            d.quiet = 1;
        else if (vv_args_flag(&a, arg, "--verbose"))
            verbose = 1;
        else if (vv_args_opt(&a, arg, "--window")) {
            if (a.value && (vv_parse_doubles(a.value, d.window, 2) != VV_OK ||
                            !(d.window[1] > d.window[0])))
                vv_args_fail(&a, "--window wants LO,HI with LO < HI, got '%s'", a.value);
            d.have_window = 1;
        } else if (vv_args_opt(&a, arg, "--brick")) {
            if (vv_args_u64(&a, "--brick", 4, 256, &v) == 0)
                d.brick = (uint32_t)v;
        } else if (vv_args_opt(&a, arg, "--apron")) {
            if (vv_args_u64(&a, "--apron", 0, 4, &v) == 0) {
                d.apron = (uint32_t)v;
                d.apron_set = 1;
            }
        } else if (vv_args_opt(&a, arg, "--threads")) {
            if (vv_args_u64(&a, "--threads", 1, 256, &v) == 0)
                d.threads = (int)v;
        } else if (vv_args_opt(&a, arg, "--writers")) {
            if (vv_args_u64(&a, "--writers", 1, 8, &v) == 0)
                d.writers = (int)v;
        } else if (vv_args_opt(&a, arg, "--tile")) {
            uint64_t t;
            if (vv_args_u64(&a, "--tile", 2, 65536, &t) == 0)
                d.tile = (uint32_t)t;
        } else if (vv_args_opt(&a, arg, "--memory")) {
            vv_args_size(&a, "--memory", &d.memory_bytes);
        } else if (arg[0] == '-' && arg[1] != '\0') {
            vv_args_fail(&a, "unknown option %s (see 'volvault help ingest')", arg);
        } else if (d.scalar.path == NULL) {
            d.scalar.path = arg;
        } else {
            vv_args_fail(&a, "more than one input given ('%s' and '%s')", d.scalar.path, arg);
        }
    }
    if (a.bad)
        return 2;
    if (d.scalar.path == NULL)
        return vv_args_fail(&a, "no input given (see 'volvault help ingest')");
    if (d.out == NULL)
        return vv_args_fail(&a, "no output store given (-o STORE)");
    if (d.scalar.raw && (d.scalar.type == VV_TYPE_UNKNOWN || d.scalar.dims[0] == 0))
        return vv_args_fail(&a, "%s: a raw file needs both --dims and --type", d.scalar.path);
    if (label_desc(&a, &d.labels, &d.scalar, ltype) || label_desc(&a, &d.labels2, &d.scalar, l2type))
        return 2;
    vv_error err = {0};
    vv_ingest_report rep;
    vv_group grp;
    vv_mpi_group(&grp);
    int rank = grp.rank;
    if (grp.size > 1) {
        d.group = &grp;
        d.quiet |= rank > 0; /* rank 0 shows its part's progress */
    }
    if (vv_ingest_run(&d, &rep, &err) != VV_OK) {
        /* One line: from the rank that failed (the others only say that it did). */
        if (grp.size == 1)
            vv_log_error("ingest: %s", err.msg);
        else if (rep.failed_rank < 0 || rep.failed_rank == rank)
            vv_log_error("ingest: rank %d of %d: %s", rank, grp.size, err.msg);
        return 1;
    }
    if (rank > 0)
        return 0;
    if (rep.already_complete) {
        printf("nothing to resume: %s is complete\n", d.out);
        return 0;
    }
    if (verbose)
        vv_log_info("ingest stages: bricker waited %.2f s for workers; workers waited %.2f s "
                    "for bricks and %.2f s for the writer; writer idle %.2f s, puts %.2f s, "
                    "commits %.2f s",
                    rep.wait_bricker, rep.wait_workers, rep.wait_workers_writer, rep.writer_idle,
                    rep.seconds_put, rep.seconds_commit);
    if (rep.resumed)
        printf("resumed: %llu bricks were already committed\n",
               (unsigned long long)rep.bricks_skipped);
    char b1[32], b2[32], b3[32];
    if (rep.tile[0]) {
        printf("read in columns of %ux%u bricks", rep.tile[0], rep.tile[1]);
        if (rep.spilled_bytes)
            printf(" (%s of input copied to a scratch file first: gzip, TIFF, Zarr and DICOM "
                   "inputs cannot be read at an offset)",
                   vv_format_bytes(b1, sizeof b1, rep.spilled_bytes));
        printf("; memory need %s\n", vv_format_bytes(b2, sizeof b2, rep.memory_need));
    }
    /* Three significant digits at least: a small scan takes a tenth of a second. */
    printf("ingested %s -> %s: %d levels, %llu bricks, %s read, store %s, %.*f s (%.0f MB/s), "
           "peak RSS %s\n",
           d.scalar.path, d.out, rep.levels, (unsigned long long)rep.bricks_written,
           vv_format_bytes(b1, sizeof b1, rep.input_bytes),
           vv_format_bytes(b2, sizeof b2, rep.store_bytes), rep.seconds < 1 ? 3 : 2, rep.seconds,
           rep.seconds > 0 ? (double)rep.input_bytes / rep.seconds / 1e6 : 0.0,
           vv_format_bytes(b3, sizeof b3, rep.peak_rss));
    if (grp.size > 1)
        printf("%d ranks, %d shards; rank 0 spent %.2f s in the collective steps (waiting for "
               "the others, exchanging %s)\n",
               grp.size, rep.shards, rep.seconds_waiting,
               vv_format_bytes(b1, sizeof b1, rep.bytes_exchanged));
    return 0;
}

int vv_cmd_phantom(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "phantom");
    vv_phantom_desc d = {0};
    const char *arg;
    int have_size = 0;
    while ((arg = vv_args_next(&a)) != NULL && !a.bad) {
        if (vv_args_opt(&a, arg, "--size")) {
            if (a.value == NULL)
                break;
            if (vv_parse_u64s(a.value, d.dims, 3) != VV_OK) {
                if (vv_parse_u64s(a.value, d.dims, 1) != VV_OK) {
                    vv_args_fail(&a, "--size wants N or X,Y,Z, got '%s'", a.value);
                    break;
                }
                d.dims[1] = d.dims[2] = d.dims[0];
            }
            have_size = 1;
        } else if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output")) {
            d.prefix = a.value;
        } else if (vv_args_opt(&a, arg, "--seed")) {
            uint64_t s;
            if (vv_args_u64(&a, "--seed", 0, UINT32_MAX, &s) == 0)
                d.seed = (uint32_t)s;
        } else if (vv_args_opt(&a, arg, "--noise")) {
            if (a.value && (vv_parse_doubles(a.value, &d.noise, 1) != VV_OK || d.noise < 0))
                vv_args_fail(&a, "--noise wants a non-negative number, got '%s'", a.value);
        } else if (vv_args_flag(&a, arg, "--quiet")) {
            d.quiet = 1;
        } else if (vv_args_opt(&a, arg, "--kind")) {
            if (a.value && strcmp(a.value, "neuron") == 0)
                d.kind = VV_PHANTOM_NEURON;
            else if (a.value && strcmp(a.value, "head") != 0)
                vv_args_fail(&a, "--kind wants head or neuron, got '%s'", a.value);
        } else {
            vv_args_fail(&a, "unknown argument %s (see 'volvault help phantom')", arg);
        }
    }
    if (a.bad)
        return 2;
    if (!have_size || d.prefix == NULL)
        return vv_args_fail(&a, "needs --size and -o PREFIX");
    vv_error err = {0};
    double t0 = vv_now();
    if (vv_phantom_write(&d, &err) != VV_OK) {
        vv_log_error("phantom: %s", err.msg);
        return 1;
    }
    printf("phantom %llux%llux%llu -> %s.nhdr, %s-labels.nhdr (%.1f s)\n",
           (unsigned long long)d.dims[0], (unsigned long long)d.dims[1],
           (unsigned long long)d.dims[2], d.prefix, d.prefix, vv_now() - t0);
    return 0;
}
