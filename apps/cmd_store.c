/* volvault info, volvault extract. */
#define _DEFAULT_SOURCE
#include <dirent.h>
#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "cli.h"
#include "vv_preprocess.h"
#include "vv_store.h"

const char vv_usage_info[] =
    "usage: volvault info STORE [--json]\n"
    "\n"
    "Prints the grid, spacing and unit, brick size and apron, every channel with its stored\n"
    "and source types, value mapping and range, per-level brick counts (stored, uniform,\n"
    "absent) and sizes (raw against stored), a histogram summary and the label table.\n"
    "  --json    the same as one JSON object on stdout\n";

const char vv_usage_extract[] =
    "usage: volvault extract STORE -o OUT.raw|OUT.nrrd|OUT.nii|OUT.nii.gz [options]\n"
    "\n"
    "Writes a box of one channel at one level, read brick by brick. At level 0 the output is\n"
    "bit-exact against the ingested input (in the input's voxel type; little-endian). NRRD\n"
    "and NIfTI outputs carry the store's placement for the box and level (NRRD: space,\n"
    "space directions and origin; NIfTI-1: sform and qform in RAS), or the spacing alone\n"
    "for a store placed by voxel sizes. The file appears only once it is complete.\n"
    "  --channel C       scalar (default), label, label2 or gradient\n"
    "  --level L         pyramid level (default 0)\n"
    "  --box X0,Y0,Z0,X1,Y1,Z1   voxel box at that level, X1 Y1 Z1 exclusive (default all)\n"
    "  --stored          write the stored values (u8/u16) instead of the input's type\n"
    "  --force           overwrite OUT\n";

const char vv_usage_verify[] =
    "usage: volvault verify STORE [--deep] [--max-faults N]\n"
    "\n"
    "Checks a store: the meta record against the grid, every key's structure, every record\n"
    "header (magic, header CRC, codec, type, sizes) against its channel and the node index,\n"
    "and that every brick the node index promises has its record. Each fault is one line on\n"
    "stderr naming the channel, level and brick; a summary goes to stdout. Exits 1 when any\n"
    "fault is found. An incomplete store can be verified (and is reported as incomplete).\n"
    "Every page is read from the files, through a cache of this process alone: region files\n"
    "in the directory (copied with the store, stale) play no part.\n"
    "  --deep           also decode every payload and check its CRC32C\n"
    "  --max-faults N   print at most N faults (default 100; all are counted)\n";

typedef struct verify_out {
    const char *path;
    uint64_t shown, max;
} verify_out;

static void verify_fault(void *ctx, const char *msg)
{
    verify_out *o = ctx;
    if (o->shown++ < o->max)
        vv_log_error("verify: %s: %s", o->path, msg);
}

int vv_cmd_verify(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "verify");
    const char *path = NULL;
    int deep = 0;
    uint64_t max = 100;
    for (const char *arg; (arg = vv_args_next(&a));) {
        if (vv_args_flag(&a, arg, "--deep"))
            deep = 1;
        else if (vv_args_opt(&a, arg, "--max-faults"))
            vv_args_u64(&a, "--max-faults", 0, UINT64_MAX, &max);
        else
            vv_args_other(&a, arg, &path);
    }
    if (a.bad)
        return 2;
    if (path == NULL)
        return vv_args_fail(&a, "needs STORE");
    vv_store *s;
    vv_error err = {0};
    /* The files themselves: a copied store's region files may hold clean pages that the
     * disk no longer has. */
    if (vv_store_open(&s, path, VV_STORE_RDONLY | VV_STORE_DISK, 0, &err) != VV_OK) {
        vv_log_error("verify: %s", err.msg);
        return 1;
    }
    verify_out o = {path, 0, max};
    vv_verify_report rep;
    double t0 = vv_now();
    int rc = vv_store_verify(s, deep, verify_fault, &o, &rep, &err);
    vv_store_close(s);
    if (rc != VV_OK) {
        vv_log_error("verify: %s: %s", path, err.msg);
        return 1;
    }
    if (rep.faults > max)
        vv_log_error("verify: %s: %llu more faults not shown", path,
                     (unsigned long long)(rep.faults - max));
    char b[32];
    printf("%s: %llu records (%llu uniform, %s)%s, %llu fault%s, %.2f s\n", path,
           (unsigned long long)rep.records, (unsigned long long)rep.uniform,
           vv_format_bytes(b, sizeof b, rep.bytes),
           deep ? ", every payload decoded and CRC-checked" : "",
           (unsigned long long)rep.faults, rep.faults == 1 ? "" : "s", vv_now() - t0);
    return rep.faults ? 1 : 0;
}

/* Percentile of a histogram, in stored units. */
static double percentile(const uint64_t *h, size_t n, uint64_t total, double q)
{
    uint64_t want = (uint64_t)ceil(q * (double)total), acc = 0;
    for (size_t i = 0; i < n; i++) {
        acc += h[i];
        if (acc >= want && acc > 0)
            return (double)i;
    }
    return (double)(n - 1);
}

typedef struct hist_summary {
    int have;
    double p01, p50, p99, mean;
    uint64_t distinct;
} hist_summary;

static hist_summary summarise(vv_store *s, int c)
{
    hist_summary hs = {0};
    uint64_t *h = calloc(65536, sizeof *h);
    vv_error err = {0};
    if (h && vv_store_histogram_get(s, c, h, 65536, &err) == VV_OK) {
        uint64_t total = 0;
        double sum = 0;
        for (size_t i = 0; i < 65536; i++) {
            total += h[i];
            sum += (double)h[i] * (double)i;
            hs.distinct += h[i] != 0;
        }
        if (total) {
            hs.have = 1;
            hs.p01 = percentile(h, 65536, total, 0.01);
            hs.p50 = percentile(h, 65536, total, 0.50);
            hs.p99 = percentile(h, 65536, total, 0.99);
            hs.mean = sum / (double)total;
        }
    }
    free(h);
    return hs;
}

static int info_json(vv_store *s)
{
    const vv_store_meta *m = vv_store_meta_get(s);
    json_t *o = json_object();
    json_object_set_new(o, "store", json_string(vv_store_path(s)));
    json_object_set_new(o, "state", json_string(m->state));
    json_object_set_new(o, "dims", json_pack("[III]", (json_int_t)m->dims[0],
                                             (json_int_t)m->dims[1], (json_int_t)m->dims[2]));
    json_object_set_new(o, "spacing",
                        json_pack("[fff]", m->spacing[0], m->spacing[1], m->spacing[2]));
    json_object_set_new(o, "unit", json_string(m->unit));
    json_object_set_new(o, "format", json_integer(m->format_version));
    json_object_set_new(o, "world", vv_transform_json(&m->world));
    json_object_set_new(o, "brick", json_integer(m->brick));
    json_object_set_new(o, "apron", json_integer(m->apron));
    json_object_set_new(o, "codec", json_string(vv_codec_name(m->codec)));
    json_object_set_new(o, "shards", json_integer(vv_store_shard_count(s)));
    if (m->filter[0])
        json_object_set_new(o, "filter", json_string(m->filter));
    json_object_set_new(o, "levels", json_integer(m->levels));
    json_t *chs = json_array();
    for (int c = 0; c < VV_CH_COUNT; c++) {
        const vv_channel_info *ci = &m->ch[c];
        if (!ci->present)
            continue;
        json_t *co = json_object();
        json_object_set_new(co, "name", json_string(vv_channel_name(c)));
        json_object_set_new(co, "type", json_string(vv_type_name(ci->type)));
        json_object_set_new(co, "source_type", json_string(vv_type_name(ci->source_type)));
        json_object_set_new(co, "source", json_string(ci->source));
        json_object_set_new(co, "scale", json_real(ci->scale));
        json_object_set_new(co, "offset", json_real(ci->offset));
        json_object_set_new(co, "min", json_integer(ci->vmin));
        json_object_set_new(co, "max", json_integer(ci->vmax));
        if (c == VV_CH_GRADIENT)
            json_object_set_new(co, "gradient_max", json_real(ci->gradient_max));
        uint64_t raw = 0, db = 0;
        json_t *lv = json_array();
        for (int l = 0; l < ci->levels; l++) {
            const vv_level_info *li = &ci->level[l];
            raw += li->raw_bytes;
            db += li->db_bytes;
            json_array_append_new(
                lv, json_pack("{s:[III],s:[iii],s:I,s:I,s:I,s:I,s:I}", "dims",
                              (json_int_t)li->dims[0], (json_int_t)li->dims[1],
                              (json_int_t)li->dims[2], "grid", li->grid[0], li->grid[1],
                              li->grid[2], "stored", (json_int_t)li->stored, "uniform",
                              (json_int_t)li->uniform, "absent", (json_int_t)li->absent,
                              "raw_bytes", (json_int_t)li->raw_bytes, "db_bytes",
                              (json_int_t)li->db_bytes));
        }
        json_object_set_new(co, "levels", lv);
        json_object_set_new(co, "raw_bytes", json_integer((json_int_t)raw));
        json_object_set_new(co, "db_bytes", json_integer((json_int_t)db));
        hist_summary hs = summarise(s, c);
        if (hs.have)
            json_object_set_new(co, "histogram",
                                json_pack("{s:f,s:f,s:f,s:f,s:I}", "p01", hs.p01, "p50", hs.p50,
                                          "p99", hs.p99, "mean", hs.mean, "distinct",
                                          (json_int_t)hs.distinct));
        json_array_append_new(chs, co);
    }
    json_object_set_new(o, "channels", chs);
    json_t *labels = json_array();
    for (size_t i = 0; i < m->label_count; i++) {
        const vv_label *lb = &m->labels[i];
        json_t *e = json_pack("{s:i,s:s}", "id", (int)lb->id, "name", lb->name);
        if (lb->has_rgb)
            json_object_set_new(e, "rgb", json_pack("[iii]", lb->rgb[0], lb->rgb[1], lb->rgb[2]));
        json_array_append_new(labels, e);
    }
    json_object_set_new(o, "labels", labels);
    char *text = json_dumps(o, JSON_INDENT(2));
    puts(text);
    free(text);
    json_decref(o);
    return 0;
}

static void info_text(vv_store *s)
{
    const vv_store_meta *m = vv_store_meta_get(s);
    char b1[32], b2[32];
    printf("store      %s (%s)\n", vv_store_path(s), m->state);
    printf("grid       %llu x %llu x %llu voxels, spacing %g x %g x %g %s\n",
           (unsigned long long)m->dims[0], (unsigned long long)m->dims[1],
           (unsigned long long)m->dims[2], m->spacing[0], m->spacing[1], m->spacing[2], m->unit);
    const vv_transform *t = &m->world;
    if (t->known) {
        double o[3] = {0, 0, 0}, far[3], hi[3];
        for (int k = 0; k < 3; k++)
            hi[k] = (double)m->dims[k] - 1;
        vv_transform_apply(t, o, o);
        vv_transform_apply(t, hi, far);
        printf("world      %s%s, voxel 0 at (%g, %g, %g), voxel %llu,%llu,%llu at (%g, %g, %g) %s\n",
               t->space[0] ? t->space : "space not named",
               vv_transform_oblique(t) ? ", oblique" : "", o[0], o[1], o[2],
               (unsigned long long)m->dims[0] - 1, (unsigned long long)m->dims[1] - 1,
               (unsigned long long)m->dims[2] - 1, far[0], far[1], far[2], m->unit);
        for (int a = 0; a < 3; a++)
            printf("           %c = %9.5g i %+9.5g j %+9.5g k %+9.5g\n", "xyz"[a], t->m[4 * a],
                   t->m[4 * a + 1], t->m[4 * a + 2], t->m[4 * a + 3]);
    } else {
        printf("world      not placed (the input gave voxel sizes only): voxel i at i x spacing\n");
    }
    printf("bricks     %u^3 + apron %u (%u^3 voxels each), %d levels, codec %s\n", m->brick,
           m->apron, m->brick + 2 * m->apron, m->levels, vv_codec_name(m->codec));
    if (m->filter[0])
        printf("filter     %s (applied to the scan at ingest)\n", m->filter);
    if (vv_store_shard_count(s) > 1)
        printf("shards     %d (written side by side: this directory and shard-1 ... shard-%d in it)\n",
               vv_store_shard_count(s), vv_store_shard_count(s) - 1);
    uint64_t all_raw = 0, all_db = 0;
    for (int c = 0; c < VV_CH_COUNT; c++) {
        const vv_channel_info *ci = &m->ch[c];
        if (!ci->present)
            continue;
        printf("\nchannel %s: %s from %s %s", vv_channel_name(c), vv_type_name(ci->type),
               vv_type_name(ci->source_type), ci->source);
        if (c == VV_CH_SCALAR)
            printf(", value = stored * %g + %g, stored range %u..%u", ci->scale, ci->offset,
                   ci->vmin, ci->vmax);
        else if (c == VV_CH_GRADIENT)
            printf(", max magnitude %g (kernel units)", ci->gradient_max);
        else
            printf(", ids %u..%u", ci->vmin, ci->vmax);
        printf("\n  level  dims              grid        stored  uniform   absent  raw        "
               "stored     ratio\n");
        for (int l = 0; l < ci->levels; l++) {
            const vv_level_info *li = &ci->level[l];
            char dims[40], grid[32];
            snprintf(dims, sizeof dims, "%llux%llux%llu", (unsigned long long)li->dims[0],
                     (unsigned long long)li->dims[1], (unsigned long long)li->dims[2]);
            snprintf(grid, sizeof grid, "%ux%ux%u", li->grid[0], li->grid[1], li->grid[2]);
            printf("  %-5d  %-16s  %-10s %7llu  %7llu  %7llu  %-10s %-10s %5.2f\n", l, dims, grid,
                   (unsigned long long)li->stored, (unsigned long long)li->uniform,
                   (unsigned long long)li->absent, vv_format_bytes(b1, sizeof b1, li->raw_bytes),
                   vv_format_bytes(b2, sizeof b2, li->db_bytes),
                   li->db_bytes ? (double)li->raw_bytes / (double)li->db_bytes : 0.0);
            all_raw += li->raw_bytes;
            all_db += li->db_bytes;
        }
        hist_summary hs = summarise(s, c);
        if (hs.have && c == VV_CH_SCALAR)
            printf("  histogram: p1 %g, median %g, p99 %g, mean %.1f (original units)\n",
                   hs.p01 * ci->scale + ci->offset, hs.p50 * ci->scale + ci->offset,
                   hs.p99 * ci->scale + ci->offset, hs.mean * ci->scale + ci->offset);
        else if (hs.have)
            printf("  %llu distinct ids\n", (unsigned long long)hs.distinct);
    }
    printf("\ntotal      %s of bricks stored as %s (ratio %.2f)\n",
           vv_format_bytes(b1, sizeof b1, all_raw), vv_format_bytes(b2, sizeof b2, all_db),
           all_db ? (double)all_raw / (double)all_db : 0.0);
    if (m->label_count) {
        printf("labels     %zu entries:", m->label_count);
        for (size_t i = 0; i < m->label_count && i < 12; i++)
            printf(" %u=%s", m->labels[i].id, m->labels[i].name);
        printf("%s\n", m->label_count > 12 ? " ..." : "");
    }
}

int vv_cmd_info(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "info");
    const char *path = NULL, *arg;
    int json = 0;
    while ((arg = vv_args_next(&a)) != NULL && !a.bad) {
        if (vv_args_flag(&a, arg, "--json"))
            json = 1;
        else
            vv_args_other(&a, arg, &path);
    }
    if (a.bad)
        return 2;
    if (path == NULL)
        return vv_args_fail(&a, "no store given");
    vv_store *s;
    vv_error err = {0};
    if (vv_store_open(&s, path, VV_STORE_RDONLY, 0, &err) != VV_OK) {
        vv_log_error("%s", err.msg);
        return 1;
    }
    if (json)
        info_json(s);
    else
        info_text(s);
    int parts = vv_store_shard_count(s);
    char **dirs = calloc((size_t)parts, sizeof *dirs);
    for (int k = 0; dirs && k < parts; k++)
        dirs[k] = strdup(vv_store_shard_path(s, k));
    vv_store_close(s);
    if (!json) {
        /* The whole directory: the databases, the log and the environment's region files,
         * and a sharded store's shards. */
        uint64_t disk = 0, bytes = 0;
        int files = 0;
        for (int k = 0; dirs && k < parts; k++) {
            DIR *d = dirs[k] ? opendir(dirs[k]) : NULL;
            struct dirent *e;
            while (d && (e = readdir(d)) != NULL) {
                char f[4096];
                struct stat st;
                snprintf(f, sizeof f, "%s/%s", dirs[k], e->d_name);
                if (e->d_name[0] == '.' || stat(f, &st) != 0 || !S_ISREG(st.st_mode))
                    continue;
                files++;
                bytes += (uint64_t)st.st_size;
                disk += (uint64_t)st.st_blocks * 512;
            }
            if (d)
                closedir(d);
        }
        char b1[32], b2[32];
        printf("directory  %d files, %s on disk (%s apparent)\n", files,
               vv_format_bytes(b1, sizeof b1, disk), vv_format_bytes(b2, sizeof b2, bytes));
    }
    for (int k = 0; dirs && k < parts; k++)
        free(dirs[k]);
    free(dirs);
    return 0;
}

/* Converts n stored voxels to the input's type, in place into out. */

/* The command's name in messages: extract, or export for its NIfTI and NRRD outputs. */
static const char *cmd_name = "extract";

static int extract_write(vv_store *s, int ch, int level, const uint64_t lo[3],
                         const uint64_t hi[3], int stored, const char *out)
{
    const vv_store_meta *m = vv_store_meta_get(s);
    const vv_channel_info *ci = &m->ch[ch];
    /* Labels and scalars go back to the input's type; the packed gradient stays u32. */
    vv_type vt = ci->value_type != VV_TYPE_UNKNOWN ? ci->value_type : ci->source_type;
    int convert = !stored && ch != VV_CH_GRADIENT && vt != ci->type;
    vv_type ot = convert ? vt : ci->type;
    size_t svs = vv_type_size(ci->type), ovs = vv_type_size(ot);
    uint64_t ox = hi[0] - lo[0], oy = hi[1] - lo[1];
    vv_writer_desc wd = {.path = out, .type = ot, .scale = 1, .offset = 0};
    for (int k = 0; k < 3; k++)
        wd.dims[k] = hi[k] - lo[k];
    vv_transform_level(&m->world, level, lo, &wd.world);
    snprintf(wd.unit, sizeof wd.unit, "%s", m->unit);
    /* Stored scalar values keep their mapping to original units in the header. */
    if (ch == VV_CH_SCALAR && !convert && ci->scale != 0) {
        wd.scale = ci->scale;
        wd.offset = ci->offset;
    }
    vv_error err = {0};
    vv_writer *w = NULL;
    if (vv_writer_open(&w, &wd, &err) != VV_OK) {
        vv_log_error("%s: %s", cmd_name, err.msg);
        return 1;
    }
    int rc = 0;
    uint64_t slab = m->brick;
    uint8_t *buf = malloc(ox * oy * slab * svs);
    uint8_t *conv = convert ? malloc(ox * oy * slab * ovs) : NULL;
    if (buf == NULL || (convert && conv == NULL)) {
        vv_log_error("%s: out of memory for a %llux%llu slab", cmd_name, (unsigned long long)ox,
                     (unsigned long long)oy);
        rc = 1;
    }
    for (uint64_t z = lo[2]; rc == 0 && z < hi[2]; z += slab) {
        uint64_t l2[3] = {lo[0], lo[1], z}, h2[3] = {hi[0], hi[1], z + slab < hi[2] ? z + slab : hi[2]};
        if (vv_store_region_read(s, ch, level, l2, h2, buf, &err) != VV_OK) {
            vv_log_error("%s: %s: %s", cmd_name, vv_store_path(s), err.msg);
            rc = 1;
            break;
        }
        size_t count = ox * oy * (h2[2] - z);
        if (convert)
            vv_values_to_source(ci, buf, conv, count);
        if (vv_writer_write(w, convert ? conv : buf, count, &err) != VV_OK) {
            vv_log_error("%s: %s", cmd_name, err.msg);
            rc = 1;
        }
    }
    free(buf);
    free(conv);
    if (vv_writer_close(w, rc == 0, &err) != VV_OK && rc == 0) {
        vv_log_error("%s: %s", cmd_name, err.msg);
        rc = 1;
    }
    if (rc == 0)
        printf("extracted %s level %d box %llu,%llu,%llu..%llu,%llu,%llu (%s) -> %s\n",
               vv_channel_name(ch), level, (unsigned long long)lo[0], (unsigned long long)lo[1],
               (unsigned long long)lo[2], (unsigned long long)hi[0], (unsigned long long)hi[1],
               (unsigned long long)hi[2], vv_type_name(ot), out);
    return rc;
}

static int extract_main(int argc, char **argv, const char *name)
{
    cmd_name = name;
    vv_args a;
    vv_args_init(&a, argc, argv, name);
    const char *path = NULL, *out = NULL, *arg;
    int ch = VV_CH_SCALAR, stored = 0, have_box = 0, force = 0;
    uint64_t level = 0, box[6];
    while ((arg = vv_args_next(&a)) != NULL && !a.bad) {
        if (vv_args_opt(&a, arg, "--channel")) {
            if (a.value && (ch = vv_channel_parse(a.value)) < 0)
                vv_args_fail(&a, "--channel wants scalar, label, label2 or gradient, got '%s'",
                             a.value);
        } else if (vv_args_opt(&a, arg, "--level")) {
            vv_args_u64(&a, "--level", 0, VV_MAX_LEVELS - 1, &level);
        } else if (vv_args_opt(&a, arg, "--box")) {
            if (a.value && vv_parse_u64s(a.value, box, 6) != VV_OK)
                vv_args_fail(&a, "--box wants X0,Y0,Z0,X1,Y1,Z1, got '%s'", a.value);
            have_box = 1;
        } else if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output")) {
            out = a.value;
        } else if (vv_args_flag(&a, arg, "--stored")) {
            stored = 1;
        } else if (vv_args_flag(&a, arg, "--force")) {
            force = 1;
        } else {
            vv_args_other(&a, arg, &path);
        }
    }
    if (a.bad)
        return 2;
    if (path == NULL || out == NULL)
        return vv_args_fail(&a, "needs STORE and -o OUT");
    FILE *probe = force ? NULL : fopen(out, "rb");
    if (probe) {
        fclose(probe);
        return vv_args_fail(&a, "%s already exists (use --force)", out);
    }
    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    int rc = 1;
    if (!m->ch[ch].present) {
        vv_log_error("%s: %s has no %s channel", cmd_name, path, vv_channel_name(ch));
    } else if ((int)level >= m->ch[ch].levels) {
        vv_log_error("%s: %s: channel %s has levels 0..%d", cmd_name, path, vv_channel_name(ch),
                     m->ch[ch].levels - 1);
    } else {
        const vv_level_info *li = &m->ch[ch].level[level];
        uint64_t lo[3] = {0, 0, 0}, hi[3] = {li->dims[0], li->dims[1], li->dims[2]};
        int ok = 1;
        if (have_box) {
            for (int k = 0; k < 3; k++) {
                lo[k] = box[k];
                hi[k] = box[k + 3];
                if (lo[k] >= hi[k] || hi[k] > li->dims[k])
                    ok = 0;
            }
        }
        if (!ok)
            vv_log_error("extract: --box must lie in level %llu's %llux%llux%llu with X0<X1, "
                         "Y0<Y1, Z0<Z1",
                         (unsigned long long)level, (unsigned long long)li->dims[0],
                         (unsigned long long)li->dims[1], (unsigned long long)li->dims[2]);
        else
            rc = extract_write(s, ch, (int)level, lo, hi, stored, out);
    }
    vv_store_close(s);
    return rc;
}

int vv_cmd_extract(int argc, char **argv)
{
    return extract_main(argc, argv, "extract");
}

const char vv_usage_export[] =
    "usage: volvault export STORE -o OUT.zarr [--zarr 2|3] [--chunk N] [--force] [--quiet]\n"
    "       volvault export STORE -o OUT.nii|OUT.nii.gz|OUT.nrrd [extract options]\n"
    "\n"
    "Writes the store in a format other tools open. OUT.zarr: OME-Zarr with every level of\n"
    "the scalar channel (a multiscale image) and the label channels as image-label groups\n"
    "(labels/label, labels/label2, with the label table's colours), values in the input's\n"
    "type, the placement as each level's scale and translation (and the whole transform under\n"
    "the attributes' \"volvault\" entry). Each thread (one a CPU) reads its own chunks from\n"
    "the store and compresses them: memory holds a few chunks a thread.\n"
    "  --zarr 2|3   OME-Zarr 0.4 on Zarr v2 (default; blosc-lz4 chunks) or 0.5 on Zarr v3\n"
    "               (shards of N x 8N x 8N voxels, z y x, holding chunks of N^3; blosc-lz4,\n"
    "               the shard index with crc32c)\n"
    "  --chunk N    chunk edge, 8..512 (default 32)\n"
    "  --force      replace an existing OUT (once the new one is complete)\n"
    "  --quiet      no progress bar\n"
    "NIfTI and NRRD outputs take extract's options (--channel, --level, --box, --stored) and\n"
    "carry the placement of that level and box.\n";

static void export_progress(void *ctx, uint64_t done, uint64_t total)
{
    (void)total;
    vv_progress_update(ctx, done);
}

int vv_cmd_export(int argc, char **argv)
{
    const char *out = NULL;
    for (int i = 1; i + 1 < argc; i++)
        if (strcmp(argv[i], "-o") == 0 || strcmp(argv[i], "--output") == 0)
            out = argv[i + 1];
    size_t n = out ? strlen(out) : 0;
    while (n > 1 && out[n - 1] == '/')
        n--;
    if (out == NULL || n < 5 || strncmp(out + n - 5, ".zarr", 5) != 0)
        return extract_main(argc, argv, "export");
    vv_args a;
    vv_args_init(&a, argc, argv, "export");
    const char *path = NULL, *arg;
    uint64_t version = 2, chunk = 32;
    int force = 0, quiet = 0;
    while ((arg = vv_args_next(&a)) != NULL && !a.bad) {
        if (vv_args_opt(&a, arg, "--zarr"))
            vv_args_u64(&a, "--zarr", 2, 3, &version);
        else if (vv_args_opt(&a, arg, "--chunk"))
            vv_args_u64(&a, "--chunk", 8, 512, &chunk);
        else if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output"))
            out = a.value;
        else if (vv_args_flag(&a, arg, "--force"))
            force = 1;
        else if (vv_args_flag(&a, arg, "--quiet"))
            quiet = 1;
        else
            vv_args_other(&a, arg, &path);
    }
    if (a.bad)
        return 2;
    if (path == NULL)
        return vv_args_fail(&a, "needs STORE and -o OUT.zarr");
    struct stat st;
    if (!force && stat(out, &st) == 0)
        return vv_args_fail(&a, "%s already exists (use --force)", out);
    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    uint64_t total = 0;
    static const int chans[3] = {VV_CH_SCALAR, VV_CH_LABEL, VV_CH_LABEL2};
    for (int c = 0; c < 3; c++)
        for (int l = 0; m->ch[chans[c]].present && l < m->ch[chans[c]].levels; l++) {
            const vv_level_info *li = &m->ch[chans[c]].level[l];
            total += li->dims[0] * li->dims[1] * li->dims[2];
        }
    if (vv_transform_oblique(&m->world))
        fprintf(stderr, "export: %s: the store's axes are oblique; OME-Zarr keeps scale and "
                "translation only (the whole transform is kept in the attributes' \"volvault\" "
                "entry)\n", path);
    vv_progress pr;
    double t0 = vv_now();
    if (!quiet)
        vv_progress_begin(&pr, "export", total);
    vv_zarr_export_desc d = {.out = out, .version = (int)version, .chunk = (uint32_t)chunk,
                             .force = force, .progress = quiet ? NULL : export_progress,
                             .ctx = &pr};
    vv_error err = {0};
    int rc = vv_zarr_export(s, &d, &err);
    int labels = m->ch[VV_CH_LABEL].present || m->ch[VV_CH_LABEL2].present;
    if (!quiet)
        vv_progress_end(&pr);
    vv_store_close(s); /* m goes with it */
    if (rc != VV_OK) {
        vv_log_error("export: %s", err.msg);
        return 1;
    }
    printf("exported %s -> %s: OME-Zarr %s (Zarr v%d), %s, %.2f s\n", path, out,
           version == 2 ? "0.4" : "0.5", (int)version, labels ? "scan and labels" : "scan",
           vv_now() - t0);
    return 0;
}
