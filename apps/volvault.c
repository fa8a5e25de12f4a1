/* volvault: the command-line program. Each subcommand lives in its own file. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cli.h"
#include "vv_mpi.h"
#include "vv_common.h"

static int cmd_help(int argc, char **argv);

static const vv_cmd commands[] = {
    {"ingest", "turn a scan (and its segmentations) into a store", vv_usage_ingest,
     vv_cmd_ingest},
    {"info", "describe a store: grid, levels, bricks, sizes, histogram, labels", vv_usage_info,
     vv_cmd_info},
    {"extract", "write a box of one channel and level as raw, NRRD or NIfTI", vv_usage_extract,
     vv_cmd_extract},
    {"export", "write a store as OME-Zarr (every level, labels), NIfTI or NRRD", vv_usage_export,
     vv_cmd_export},
    {"verify", "check a store's records, headers and node index (--deep: every CRC)",
     vv_usage_verify, vv_cmd_verify},
    {"render", "ray cast a store on the GPU into PNG images", vv_usage_render, vv_cmd_render},
    {"parc-calibrate", "measure PARC's time per level and record the best for this GPU",
     vv_usage_parc, vv_cmd_parc_calibrate},
    {"lightfield", "projector images and packed frames for a light-field display; quilts",
     vv_usage_lightfield, vv_cmd_lightfield},
    {"world", "check a world file (several volumes, lights, cuts, view) and describe it",
     vv_usage_world, vv_cmd_world},
    {"serve", "serve the browser viewer: render the stores here for a browser, interactively",
     vv_usage_serve, vv_cmd_serve},
    {"slice", "a PNG of an axis or oblique plane with the labels over the scan",
     vv_usage_slice, vv_cmd_slice},
    {"stats", "per-label volumes, intensities and Dice/Jaccard of segmentations",
     vv_usage_stats, vv_cmd_stats},
    {"histogram", "histogram of the scan, or of the scan inside a label (CSV and PNG)",
     vv_usage_histogram, vv_cmd_histogram},
    {"animate", "render an animation (key frames, flight paths) to an MP4 or PNG frames",
     vv_usage_animate, vv_cmd_animate},
    {"mesh", "label surfaces or an iso-surface by marching cubes, as OBJ, PLY or STL",
     vv_usage_mesh, vv_cmd_mesh},
    {"measure", "distances, paths, angles, surface areas, volumes and histograms of regions",
     vv_usage_measure, vv_cmd_measure},
    {"phantom", "generate the procedural CT-like phantom and its labels", vv_usage_phantom,
     vv_cmd_phantom},
    {"help", "show help for a command", "usage: volvault help [COMMAND]\n", cmd_help},
};
#define NCOMMANDS (sizeof commands / sizeof commands[0])

static void overview(FILE *f)
{
    fprintf(f, "VolVault %s - out-of-core multiresolution volume store\n\n"
               "usage: volvault COMMAND [ARGS]\n       volvault --version\n\ncommands:\n",
            VV_VERSION_STRING);
    for (size_t i = 0; i < NCOMMANDS; i++)
        fprintf(f, "  %-10s %s\n", commands[i].name, commands[i].summary);
    fprintf(f, "\nRun 'volvault help COMMAND' for its options.\n");
}

static const vv_cmd *find(const char *name)
{
    for (size_t i = 0; i < NCOMMANDS; i++)
        if (strcmp(commands[i].name, name) == 0)
            return &commands[i];
    return NULL;
}

static int cmd_help(int argc, char **argv)
{
    if (argc < 2) {
        overview(stdout);
        return 0;
    }
    const vv_cmd *c = find(argv[1]);
    if (c == NULL) {
        vv_log_error("help: unknown command '%s' (see 'volvault help')", argv[1]);
        return 2;
    }
    fputs(c->usage, stdout);
    return 0;
}

void vv_args_init(vv_args *a, int argc, char **argv, const char *cmd)
{
    memset(a, 0, sizeof *a);
    a->argc = argc;
    a->argv = argv;
    a->i = 1;
    a->cmd = cmd;
}

const char *vv_args_next(vv_args *a)
{
    return a->i < a->argc ? a->argv[a->i++] : NULL;
}

int vv_args_flag(vv_args *a, const char *arg, const char *name)
{
    (void)a;
    return strcmp(arg, name) == 0;
}

int vv_args_opt(vv_args *a, const char *arg, const char *name)
{
    size_t n = strlen(name);
    if (strncmp(arg, name, n) != 0)
        return 0;
    if (arg[n] == '=') {
        a->value = arg + n + 1;
        return 1;
    }
    if (arg[n] != '\0')
        return 0;
    if (a->i >= a->argc) {
        vv_args_fail(a, "option %s needs a value", name);
        a->value = NULL;
        return 1;
    }
    a->value = a->argv[a->i++];
    return 1;
}

int vv_args_fail(vv_args *a, const char *fmt, ...)
{
    if (a->bad)
        return 2;
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    vv_log_error("%s: %s", a->cmd, msg);
    a->bad = 1;
    return 2;
}

void vv_args_other(vv_args *a, const char *arg, const char **store)
{
    if (arg[0] == '-')
        vv_args_fail(a, "unknown option %s (see 'volvault help %s')", arg, a->cmd);
    else if (*store == NULL)
        *store = arg;
    else
        vv_args_fail(a, "one store at a time");
}

int vv_args_u64(vv_args *a, const char *name, uint64_t lo, uint64_t hi, uint64_t *out)
{
    uint64_t v;
    if (a->value == NULL || vv_parse_u64s(a->value, &v, 1) != VV_OK || v < lo || v > hi)
        return vv_args_fail(a, "%s wants a whole number from %llu to %llu, got '%s'", name,
                            (unsigned long long)lo, (unsigned long long)hi,
                            a->value ? a->value : "");
    *out = v;
    return 0;
}

int vv_args_size(vv_args *a, const char *name, uint64_t *out)
{
    if (a->value == NULL || vv_parse_size(a->value, out) != VV_OK)
        return vv_args_fail(a, "%s wants a size such as 512M or 2G, got '%s'", name,
                            a->value ? a->value : "");
    return 0;
}

/* The message for a store whose ingest did not finish: from its meta record when it can be
 * read. */
static void incomplete(const char *shown, const char *path)
{
    vv_store *p;
    vv_error e = {0};
    const char *src = "its input";
    char buf[256];
    if (vv_store_open(&p, path, VV_STORE_RDONLY, 0, &e) == VV_OK) {
        snprintf(buf, sizeof buf, "%s", vv_store_meta_get(p)->ch[VV_CH_SCALAR].source);
        src = buf[0] ? buf : src;
        vv_store_close(p);
    }
    if (vv_store_busy(path))
        vv_log_error("%s: incomplete ingest of %s, being written by an ingest now", shown, src);
    else
        vv_log_error("%s: incomplete ingest of %s; run `volvault ingest --resume` (with the "
                     "same inputs and options)",
                     shown, src);
}

int vv_cli_open_store(const char *path, vv_store **s)
{
    vv_error err = {0};
    if (vv_store_open(s, path, VV_STORE_RDONLY, 0, &err) != VV_OK) {
        /* An interrupted ingest lives at PATH.partial until it is finished. */
        char partial[4200];
        snprintf(partial, sizeof partial, "%s.partial", path);
        struct stat st;
        if (err.code == VV_ENOTFOUND && stat(partial, &st) == 0)
            incomplete(path, partial);
        else
            vv_log_error("%s", err.msg);
        return 1;
    }
    if (strcmp(vv_store_meta_get(*s)->state, "shard") == 0) {
        vv_store_close(*s);
        vv_log_error("%s: a shard of the sharded store that holds it; open that store", path);
        return 1;
    }
    if (!vv_store_meta_get(*s)->complete) {
        vv_store_close(*s);
        incomplete(path, path);
        return 1;
    }
    return 0;
}

/* The progress of long work as a bar on stderr (percent, MB/s or a count, ETA), at most five
 * times a second, when stderr is a terminal; nothing otherwise. */
static void draw_progress(vv_progress *p, int end)
{
    static int tty = -1;
    if (tty < 0)
        tty = isatty(STDERR_FILENO);
    if (!tty)
        return;
    if (end) {
        if (p->shown) {
            fprintf(stderr, "\r%*s\r", 79, "");
            fflush(stderr);
        }
        return;
    }
    double now = vv_now();
    if (p->shown && now - p->t_last < 0.2 && p->done < p->total)
        return;
    p->t_last = now;
    p->shown = 1;
    double el = now - p->t_start;
    double frac = p->total ? (double)p->done / (double)p->total : 0.0;
    if (frac > 1)
        frac = 1;
    double mbs = el > 0 ? (double)p->done / el / 1e6 : 0.0;
    double eta = frac > 0 ? el * (1 - frac) / frac : 0.0;
    char bar[31];
    int fill = (int)(frac * 30);
    for (int i = 0; i < 30; i++)
        bar[i] = i < fill ? '#' : '.';
    bar[30] = '\0';
    if (p->unit)
        fprintf(stderr, "\r%s [%s] %llu/%llu %s ETA %4.0fs ", p->label, bar,
                (unsigned long long)p->done, (unsigned long long)p->total, p->unit, eta);
    else
        fprintf(stderr, "\r%s [%s] %5.1f%% %7.1f MB/s ETA %4.0fs ", p->label, bar, frac * 100,
                mbs, eta);
    fflush(stderr);
}

int main(int argc, char **argv)
{
    vv_log_set_program("volvault");
    vv_progress_set_drawer(draw_progress);
    /* Under mpirun every rank runs the command (docs/SCALE.md). */
    vv_mpi_start(&argc, &argv);
    if (argc < 2) {
        overview(stderr);
        return 2;
    }
    if (strcmp(argv[1], "--version") == 0 || strcmp(argv[1], "version") == 0) {
        printf("volvault %s\n", VV_VERSION_STRING);
        return 0;
    }
    if (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0)
        return cmd_help(1, argv);
    const vv_cmd *c = find(argv[1]);
    if (c == NULL) {
        vv_log_error("unknown command '%s' (see 'volvault help')", argv[1]);
        return 2;
    }
    for (int i = 2; i < argc; i++)
        if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            fputs(c->usage, stdout);
            return 0;
        }
    int rc = c->run(argc - 1, argv + 1);
    vv_mpi_end();
    return rc;
}
