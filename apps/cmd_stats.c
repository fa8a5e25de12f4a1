/* volvault stats, volvault histogram. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "vv_analysis.h"
#include "vv_render.h"

const char vv_usage_stats[] =
    "usage: volvault stats STORE [options]\n"
    "\n"
    "Measures every label of a segmentation at full resolution, streaming the level-0 bricks\n"
    "with bounded memory (absent bricks are skipped, uniform ones used from their header):\n"
    "voxel count, volume in physical units, bounding box (voxels, inclusive; and in world\n"
    "coordinates with --csv and --json), centroid in world coordinates (the store's\n"
    "placement: NIfTI sform/qform, NRRD or MetaImage transform; voxel i at i x spacing for a\n"
    "store placed by voxel sizes) and as a voxel index, and the scan's mean, std, min and\n"
    "max inside the label in original units. Label 0 is the background and is not listed.\n"
    "  --channel C      label (default) or label2\n"
    "  --compare C      the other label channel: per label and overall Dice and Jaccard,\n"
    "                   voxels only in A and only in B (overall: any non-zero label, agreeing\n"
    "                   where both hold the same id)\n"
    "  --no-intensity   skip the scan's intensity (reads the label bricks only)\n"
    "  --csv | --json   machine-readable output on stdout (default: a table)\n"
    "  --threads N      worker threads (default: number of CPUs)\n"
    "  --quiet          no progress bar and no summary line on stderr\n";

const char vv_usage_histogram[] =
    "usage: volvault histogram STORE [options]\n"
    "\n"
    "Writes the histogram of the scan at level 0, or of the scan inside one label, as CSV\n"
    "(bin_lo,bin_hi,count in original units) and as a PNG plot (log counts).\n"
    "  --label ID|NAME  only voxels of this label (by id, or by name from the label table)\n"
    "  --channel C      label channel that --label refers to (default label)\n"
    "  --bins N         bins across the value range (default 256)\n"
    "  -o PREFIX        writes PREFIX.csv and PREFIX.png (default: histogram)\n"
    "  --threads N      worker threads for --label (default: number of CPUs)\n"
    "  --quiet          no progress bar\n";

static const char *label_name(const vv_store_meta *m, uint32_t id)
{
    const vv_label *l = vv_store_label_find(m, id);
    return l ? l->name : "";
}

static void print_table(const vv_store_meta *m, const vv_stats_result *r)
{
    const char *u = m->unit;
    printf("%6s %-20s %12s %14s %-26s %-30s %-22s", "id", "name", "voxels", "volume",
           "bbox (voxels)", "centroid (world)", "centroid (voxel)");
    if (r->intensity)
        printf(" %10s %9s %9s %9s", "mean", "std", "min", "max");
    if (r->compared)
        printf(" %12s %10s %10s %8s %8s", "voxels_b", "only_a", "only_b", "dice", "jaccard");
    printf("\n");
    for (size_t i = 0; i < r->count; i++) {
        const vv_label_stats *l = &r->labels[i];
        char vol[32], box[64], cen[96], cv[64];
        snprintf(vol, sizeof vol, "%.6g %s^3", l->volume, u);
        if (l->count)
            snprintf(box, sizeof box, "%u-%u,%u-%u,%u-%u", l->bbox_lo[0], l->bbox_hi[0],
                     l->bbox_lo[1], l->bbox_hi[1], l->bbox_lo[2], l->bbox_hi[2]);
        else
            snprintf(box, sizeof box, "-");
        if (l->count)
            snprintf(cen, sizeof cen, "%.2f,%.2f,%.2f %s", l->centroid[0], l->centroid[1],
                     l->centroid[2], u);
        else
            snprintf(cen, sizeof cen, "-");
        if (l->count)
            snprintf(cv, sizeof cv, "%.1f,%.1f,%.1f", l->centroid_voxel[0],
                     l->centroid_voxel[1], l->centroid_voxel[2]);
        else
            snprintf(cv, sizeof cv, "-");
        printf("%6u %-20.20s %12llu %14s %-26s %-30s %-22s", l->id, label_name(m, l->id),
               (unsigned long long)l->count, vol, box, cen, cv);
        if (r->intensity) {
            if (l->count)
                printf(" %10.4g %9.4g %9.4g %9.4g", l->mean, l->std, l->min, l->max);
            else
                printf(" %10s %9s %9s %9s", "-", "-", "-", "-");
        }
        if (r->compared)
            printf(" %12llu %10llu %10llu %8.5f %8.5f", (unsigned long long)l->count_b,
                   (unsigned long long)(l->count - l->both),
                   (unsigned long long)(l->count_b - l->both), l->dice, l->jaccard);
        printf("\n");
    }
    if (r->compared)
        printf("overall: voxels_a %llu voxels_b %llu agree %llu only_a %llu only_b %llu "
               "dice %.6f jaccard %.6f\n",
               (unsigned long long)r->total_a, (unsigned long long)r->total_b,
               (unsigned long long)r->agree, (unsigned long long)(r->total_a - r->agree),
               (unsigned long long)(r->total_b - r->agree), r->dice, r->jaccard);
}

static void csv_name(const char *s)
{
    putchar('"');
    for (; *s; s++) {
        if (*s == '"')
            putchar('"');
        putchar(*s);
    }
    putchar('"');
}

static void print_csv(const vv_store_meta *m, const vv_stats_result *r)
{
    printf("id,name,voxels,volume_%s3,bbox_x0,bbox_x1,bbox_y0,bbox_y1,bbox_z0,bbox_z1,"
           "centroid_x,centroid_y,centroid_z,centroid_i,centroid_j,centroid_k,world_x0,world_x1,"
           "world_y0,world_y1,world_z0,world_z1",
           m->unit);
    if (r->intensity)
        printf(",mean,std,min,max");
    if (r->compared)
        printf(",voxels_b,both,only_a,only_b,dice,jaccard");
    printf("\n");
    for (size_t i = 0; i < r->count; i++) {
        const vv_label_stats *l = &r->labels[i];
        printf("%u,", l->id);
        csv_name(label_name(m, l->id));
        printf(",%llu,%.17g", (unsigned long long)l->count, l->volume);
        if (l->count)
            printf(",%u,%u,%u,%u,%u,%u,%.17g,%.17g,%.17g", l->bbox_lo[0], l->bbox_hi[0],
                   l->bbox_lo[1], l->bbox_hi[1], l->bbox_lo[2], l->bbox_hi[2], l->centroid[0],
                   l->centroid[1], l->centroid[2]);
        else
            printf(",,,,,,,,,");
        if (l->count)
            printf(",%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g", l->centroid_voxel[0],
                   l->centroid_voxel[1], l->centroid_voxel[2], l->world_lo[0], l->world_hi[0],
                   l->world_lo[1], l->world_hi[1], l->world_lo[2], l->world_hi[2]);
        else
            printf(",,,,,,,,,");
        if (r->intensity) {
            if (l->count)
                printf(",%.17g,%.17g,%.17g,%.17g", l->mean, l->std, l->min, l->max);
            else
                printf(",,,,");
        }
        if (r->compared)
            printf(",%llu,%llu,%llu,%llu,%.17g,%.17g", (unsigned long long)l->count_b,
                   (unsigned long long)l->both, (unsigned long long)(l->count - l->both),
                   (unsigned long long)(l->count_b - l->both), l->dice, l->jaccard);
        printf("\n");
    }
    if (r->compared) {
        printf("all,\"all labels\",%llu,,,,,,,,,,,,,,,,,,,", (unsigned long long)r->total_a);
        if (r->intensity)
            printf(",,,,");
        printf(",%llu,%llu,%llu,%llu,%.17g,%.17g\n", (unsigned long long)r->total_b,
               (unsigned long long)r->agree, (unsigned long long)(r->total_a - r->agree),
               (unsigned long long)(r->total_b - r->agree), r->dice, r->jaccard);
    }
}

static json_t *u32_array(const uint32_t *v)
{
    return json_pack("[III]", (json_int_t)v[0], (json_int_t)v[1], (json_int_t)v[2]);
}

static void print_json(const vv_store_meta *m, const vv_stats_result *r)
{
    json_t *labels = json_array();
    for (size_t i = 0; i < r->count; i++) {
        const vv_label_stats *l = &r->labels[i];
        json_t *o = json_pack("{s:I,s:s,s:I,s:f}", "id", (json_int_t)l->id, "name",
                              label_name(m, l->id), "voxels", (json_int_t)l->count, "volume",
                              l->volume);
        if (l->count) {
            json_object_set_new(o, "bbox_lo", u32_array(l->bbox_lo));
            json_object_set_new(o, "bbox_hi", u32_array(l->bbox_hi));
            json_object_set_new(o, "centroid", json_pack("[fff]", l->centroid[0],
                                                         l->centroid[1], l->centroid[2]));
            json_object_set_new(o, "centroid_voxel",
                                json_pack("[fff]", l->centroid_voxel[0], l->centroid_voxel[1],
                                          l->centroid_voxel[2]));
            json_object_set_new(o, "world_lo", json_pack("[fff]", l->world_lo[0],
                                                         l->world_lo[1], l->world_lo[2]));
            json_object_set_new(o, "world_hi", json_pack("[fff]", l->world_hi[0],
                                                         l->world_hi[1], l->world_hi[2]));
            if (r->intensity)
                json_object_update_new(o, json_pack("{s:f,s:f,s:f,s:f}", "mean", l->mean, "std",
                                                    l->std, "min", l->min, "max", l->max));
        }
        if (r->compared)
            json_object_update_new(
                o, json_pack("{s:I,s:I,s:I,s:I,s:f,s:f}", "voxels_b", (json_int_t)l->count_b,
                             "both", (json_int_t)l->both, "only_a",
                             (json_int_t)(l->count - l->both), "only_b",
                             (json_int_t)(l->count_b - l->both), "dice", l->dice, "jaccard",
                             l->jaccard));
        json_array_append_new(labels, o);
    }
    json_t *root = json_pack("{s:s,s:[fff],s:s,s:o}", "unit", m->unit, "spacing", m->spacing[0],
                             m->spacing[1], m->spacing[2], "space", m->world.space, "labels",
                             labels);
    if (r->compared)
        json_object_set_new(
            root, "overall",
            json_pack("{s:I,s:I,s:I,s:f,s:f}", "voxels_a", (json_int_t)r->total_a, "voxels_b",
                      (json_int_t)r->total_b, "agree", (json_int_t)r->agree, "dice", r->dice,
                      "jaccard", r->jaccard));
    char *text = json_dumps(root, JSON_INDENT(2) | JSON_REAL_PRECISION(17));
    if (text)
        printf("%s\n", text);
    free(text);
    json_decref(root);
}

static int parse_channel(vv_args *a, const char *opt, int *out)
{
    int c = vv_channel_parse(a->value ? a->value : "");
    if (c != VV_CH_LABEL && c != VV_CH_LABEL2)
        return vv_args_fail(a, "%s wants label or label2, got '%s'", opt,
                            a->value ? a->value : "");
    *out = c;
    return 0;
}

int vv_cmd_stats(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "stats");
    vv_stats_desc d;
    vv_stats_desc_default(&d);
    d.progress = 1;
    const char *path = NULL;
    int format = 0; /* 0 table, 1 csv, 2 json */
    uint64_t threads = 0;
    for (const char *arg; (arg = vv_args_next(&a));) {
        if (vv_args_opt(&a, arg, "--channel")) {
            parse_channel(&a, "--channel", &d.channel);
        } else if (vv_args_opt(&a, arg, "--compare")) {
            parse_channel(&a, "--compare", &d.compare);
        } else if (vv_args_flag(&a, arg, "--no-intensity")) {
            d.intensity = 0;
        } else if (vv_args_flag(&a, arg, "--csv")) {
            format = 1;
        } else if (vv_args_flag(&a, arg, "--json")) {
            format = 2;
        } else if (vv_args_opt(&a, arg, "--threads")) {
            vv_args_u64(&a, "--threads", 1, 256, &threads);
        } else if (vv_args_flag(&a, arg, "--quiet")) {
            d.progress = 0;
        } else {
            vv_args_other(&a, arg, &path);
        }
    }
    if (a.bad)
        return 2;
    if (path == NULL)
        return vv_args_fail(&a, "needs STORE");
    if (d.compare == d.channel)
        return vv_args_fail(&a, "--compare names the measured channel itself");
    d.threads = (int)threads;
    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    if (d.intensity && !m->ch[VV_CH_SCALAR].present)
        d.intensity = 0;
    vv_stats_result r;
    vv_error err = {0};
    int rc = vv_stats_compute(s, &d, &r, &err);
    if (rc != VV_OK) {
        vv_log_error("stats: %s", err.msg);
        vv_store_close(s);
        return 1;
    }
    if (format == 1)
        print_csv(m, &r);
    else if (format == 2)
        print_json(m, &r);
    else
        print_table(m, &r);
    if (d.progress)
        fprintf(stderr, "stats: %zu labels, %llu bricks (%llu uniform label bricks used from "
                        "their headers, %llu records decoded) in %.2f s, peak RSS %.0f MiB\n",
                r.count, (unsigned long long)r.bricks, (unsigned long long)r.bricks_uniform,
                (unsigned long long)r.bricks_decoded, r.seconds,
                (double)vv_peak_rss_bytes() / (1 << 20));
    vv_stats_result_free(&r);
    vv_store_close(s);
    return 0;
}

/* ---- histogram -------------------------------------------------------------------------- */

/* A label id from a number or a name of the label table; -1 when neither. */
static long long find_label(const vv_store_meta *m, const char *text)
{
    char *end;
    long long v = strtoll(text, &end, 10);
    if (*text && *end == '\0')
        return v;
    for (size_t i = 0; i < m->label_count; i++)
        if (strcmp(m->labels[i].name, text) == 0)
            return m->labels[i].id;
    return -1;
}

static void fill_rect(vv_image *img, int x0, int y0, int x1, int y1, const float rgb[3])
{
    for (int y = y0 < 0 ? 0 : y0; y < y1 && y < img->height; y++)
        for (int x = x0 < 0 ? 0 : x0; x < x1 && x < img->width; x++) {
            float *p = img->rgba + ((size_t)y * img->width + x) * 4;
            p[0] = rgb[0];
            p[1] = rgb[1];
            p[2] = rgb[2];
            p[3] = 1;
        }
}

/* Bars of log10(1 + count), with a frame and a tick every tenth of the range. */
static int plot(const uint64_t *bins, int n, const char *path, vv_error *err)
{
    const int W = 720, H = 360, L = 40, R = 10, T = 10, Bm = 30;
    vv_image img = {W, H, calloc((size_t)W * H * 4, sizeof(float))};
    if (img.rgba == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    double top = 0;
    for (int i = 0; i < n; i++)
        top = fmax(top, log10(1.0 + (double)bins[i]));
    const float bar[3] = {0.2f, 0.4f, 0.75f}, axis[3] = {0.1f, 0.1f, 0.1f},
                tick[3] = {0.6f, 0.6f, 0.6f};
    int pw = W - L - R, ph = H - T - Bm;
    for (int k = 0; k <= 10; k++) {
        int x = L + k * pw / 10;
        fill_rect(&img, x, H - Bm, x + 1, H - Bm + 6, axis);
    }
    for (int d = 1; top > 0 && d <= (int)top; d++) {
        int y = H - Bm - (int)(d / top * ph);
        fill_rect(&img, L, y, W - R, y + 1, tick);
    }
    for (int i = 0; i < n; i++) {
        int x0 = L + i * pw / n, x1 = L + (i + 1) * pw / n;
        double h = top > 0 ? log10(1.0 + (double)bins[i]) / top : 0;
        fill_rect(&img, x0, H - Bm - (int)(h * ph), x1 > x0 ? x1 : x0 + 1, H - Bm, bar);
    }
    fill_rect(&img, L, T, L + 1, H - Bm, axis);
    fill_rect(&img, L, H - Bm, W - R, H - Bm + 1, axis);
    const double white[3] = {1, 1, 1};
    int rc = vv_image_write_png(&img, white, path, err);
    vv_image_free(&img);
    return rc;
}

static int write_histogram(const vv_store_meta *m, const uint64_t *full, size_t nfull,
                           int bins, const char *prefix)
{
    const vv_channel_info *sc = &m->ch[VV_CH_SCALAR];
    size_t lo = 0, hi = 0;
    while (lo + 1 < nfull && full[lo] == 0)
        lo++;
    for (size_t i = lo; i < nfull; i++)
        if (full[i])
            hi = i;
    hi = hi < lo ? lo : hi;
    uint64_t *b = calloc((size_t)bins, sizeof *b);
    if (b == NULL) {
        vv_log_error("histogram: out of memory");
        return 1;
    }
    if ((size_t)bins > hi - lo + 1)
        bins = (int)(hi - lo + 1); /* no bin narrower than one stored value */
    double width = (double)(hi - lo + 1) / bins;
    for (size_t i = lo; i <= hi; i++) {
        int k = (int)((double)(i - lo) / width);
        b[k < bins ? k : bins - 1] += full[i];
    }
    char csv[4096], png[4096], tmp[4200];
    snprintf(csv, sizeof csv, "%s.csv", prefix);
    snprintf(png, sizeof png, "%s.png", prefix);
    snprintf(tmp, sizeof tmp, "%s.tmp", csv);
    FILE *f = fopen(tmp, "w");
    int rc = 1;
    if (f == NULL) {
        vv_log_error("histogram: cannot write %s", csv);
    } else {
        fprintf(f, "bin_lo,bin_hi,count\n");
        for (int k = 0; k < bins; k++) {
            double a = lo + k * width, z = lo + (k + 1) * width;
            fprintf(f, "%.10g,%.10g,%llu\n", a * sc->scale + sc->offset,
                    z * sc->scale + sc->offset, (unsigned long long)b[k]);
        }
        if (fclose(f) != 0 || rename(tmp, csv) != 0) {
            vv_log_error("histogram: cannot write %s", csv);
            remove(tmp);
        } else {
            vv_error err = {0};
            if (plot(b, bins, png, &err) != VV_OK)
                vv_log_error("histogram: %s", err.msg);
            else
                rc = 0;
        }
    }
    free(b);
    return rc;
}

int vv_cmd_histogram(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "histogram");
    const char *path = NULL, *label = NULL, *prefix = "histogram";
    uint64_t bins = 256, threads = 0;
    int channel = VV_CH_LABEL, progress = 1;
    for (const char *arg; (arg = vv_args_next(&a));) {
        if (vv_args_opt(&a, arg, "--label")) {
            label = a.value;
        } else if (vv_args_opt(&a, arg, "--channel")) {
            parse_channel(&a, "--channel", &channel);
        } else if (vv_args_opt(&a, arg, "--bins")) {
            vv_args_u64(&a, "--bins", 1, 65536, &bins);
        } else if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output")) {
            prefix = a.value;
        } else if (vv_args_opt(&a, arg, "--threads")) {
            vv_args_u64(&a, "--threads", 1, 256, &threads);
        } else if (vv_args_flag(&a, arg, "--quiet")) {
            progress = 0;
        } else {
            vv_args_other(&a, arg, &path);
        }
    }
    if (a.bad)
        return 2;
    if (path == NULL)
        return vv_args_fail(&a, "needs STORE");
    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    vv_error err = {0};
    int rc = 1;
    if (label == NULL) {
        uint64_t *h = calloc(65536, sizeof *h);
        if (h && vv_store_histogram_get(s, VV_CH_SCALAR, h, 65536, &err) == VV_OK)
            rc = write_histogram(m, h, 65536, (int)bins, prefix);
        else
            vv_log_error("histogram: %s: %s", path, h ? err.msg : "out of memory");
        free(h);
    } else {
        long long id = find_label(m, label);
        vv_stats_desc d;
        vv_stats_desc_default(&d);
        d.channel = channel;
        d.intensity = 0;
        d.hist_label = id;
        d.threads = (int)threads;
        d.progress = progress;
        vv_stats_result r;
        if (id < 0 || id > 4294967295LL)
            vv_log_error("histogram: %s: no label '%s' (ids are 0..4294967295 or names of the "
                         "label table)",
                         path, label);
        else if (vv_stats_compute(s, &d, &r, &err) != VV_OK)
            vv_log_error("histogram: %s", err.msg);
        else {
            uint64_t n = 0;
            for (size_t i = 0; i < r.hist_bins; i++)
                n += r.hist[i];
            if (n == 0)
                vv_log_error("histogram: %s: label %lld does not occur in channel %s", path, id,
                             vv_channel_name(channel));
            else
                rc = write_histogram(m, r.hist, r.hist_bins, (int)bins, prefix);
            /* The region: the label's voxel box and its box in world coordinates. */
            for (size_t i = 0; rc == 0 && i < r.count; i++) {
                const vv_label_stats *l = &r.labels[i];
                if (l->id != (uint32_t)id || l->count == 0)
                    continue;
                printf("label %lld %s: %llu voxels, voxels %u-%u,%u-%u,%u-%u, world "
                       "(%.6g, %.6g, %.6g)..(%.6g, %.6g, %.6g) %s%s%s\n",
                       id, label_name(m, l->id), (unsigned long long)l->count, l->bbox_lo[0],
                       l->bbox_hi[0], l->bbox_lo[1], l->bbox_hi[1], l->bbox_lo[2],
                       l->bbox_hi[2], l->world_lo[0], l->world_lo[1], l->world_lo[2],
                       l->world_hi[0], l->world_hi[1], l->world_hi[2], m->unit,
                       m->world.space[0] ? " " : "", m->world.space);
            }
            vv_stats_result_free(&r);
        }
    }
    if (rc == 0 && progress)
        fprintf(stderr, "histogram: wrote %s.csv and %s.png\n", prefix, prefix);
    vv_store_close(s);
    return rc;
}
