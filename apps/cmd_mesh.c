/* volvault mesh: label surfaces (or an iso-surface of the scan) by marching cubes, written
 * as OBJ, PLY or STL while the store is walked, a brick row at a time. */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include <jansson.h>

#include "cli.h"
#include "vv_analysis.h"

const char vv_usage_mesh[] =
    "usage: volvault mesh STORE (--label SPEC | --iso VALUE) -o OUT.obj|OUT.ply|OUT.stl\n"
    "\n"
    "Writes the surfaces of labels (each label a closed surface) or the iso-surface of the\n"
    "scan, by marching cubes over one level, in world coordinates (the store's index-to-world\n"
    "transform), triangles counter-clockwise seen from outside. Prints each surface's\n"
    "triangles, area and enclosed volume.\n"
    "  --label SPEC   all, an id, a name from the label table, or a list: 1,4,7-9,bone\n"
    "  --merge        the listed labels as one surface (their union)\n"
    "  --channel C    label channel (label or label2, default label)\n"
    "  --iso VALUE    the surface where the scan crosses VALUE (original units)\n"
    "  --level L      pyramid level (default 0, full resolution)\n"
    "  --voxel        vertices in level-0 voxel indices instead of world coordinates\n"
    "  -o FILE        .obj (a group per label), .ply (binary, a label per face) or .stl\n"
    "                 (binary; one solid, no labels); written to FILE.tmp, then renamed\n"
    "  --json         the summary as JSON on stdout\n"
    "  --quiet        no progress bar\n";

/* ---- label sets ---- */

static int u32_cmp(const void *pa, const void *pb)
{
    uint32_t a = *(const uint32_t *)pa, b = *(const uint32_t *)pb;
    return a < b ? -1 : a > b;
}

int vv_cli_label_set(const char *cmd, const vv_store_meta *m, const char *spec, uint32_t **ids,
                     size_t *n)
{
    *ids = NULL;
    *n = 0;
    if (strcmp(spec, "all") == 0)
        return 0;
    size_t cap = 16;
    uint32_t *v = malloc(cap * sizeof *v);
    char *copy = strdup(spec);
    int rc = 0;
    if (v == NULL || copy == NULL) {
        vv_log_error("%s: out of memory", cmd);
        rc = 2;
    }
    for (char *save = NULL, *tok = copy ? strtok_r(copy, ",", &save) : NULL; tok && !rc;
         tok = strtok_r(NULL, ",", &save)) {
        unsigned long long lo, hi;
        char *end;
        int found = 0;
        errno = 0;
        lo = strtoull(tok, &end, 10);
        if (end != tok && tok[0] != '-' && !errno) {
            hi = lo;
            if (*end == '-') {
                char *e2;
                hi = strtoull(end + 1, &e2, 10);
                found = e2 != end + 1 && *e2 == '\0' && !errno && end[1] != '-';
            } else {
                found = *end == '\0';
            }
            if (found && (lo == 0 || hi < lo || hi > UINT32_MAX)) {
                vv_log_error("%s: --label '%s': ids are 1..4294967295 (0 is the background), "
                             "ranges A-B with A <= B",
                             cmd, tok);
                rc = 2;
                break;
            }
            if (found && hi - lo > 10000000) {
                vv_log_error("%s: --label '%s': a range of more than 10 000 000 ids", cmd, tok);
                rc = 2;
                break;
            }
        }
        if (!found) {
            for (size_t i = 0; i < m->label_count && !found; i++)
                if (strcmp(m->labels[i].name, tok) == 0) {
                    lo = hi = m->labels[i].id;
                    found = 1;
                }
            if (!found) {
                vv_log_error("%s: --label '%s' is neither an id nor a name of the label table",
                             cmd, tok);
                rc = 2;
                break;
            }
        }
        for (unsigned long long id = lo; id <= hi && !rc; id++) {
            uint32_t *g = vv_reserve(v, &cap, *n + 1, sizeof *v);
            if (g == NULL) {
                vv_log_error("%s: out of memory", cmd);
                rc = 2;
                break;
            }
            v = g;
            v[(*n)++] = (uint32_t)id;
        }
    }
    free(copy);
    if (rc) {
        free(v);
        *n = 0;
        return rc;
    }
    qsort(v, *n, sizeof *v, u32_cmp);
    size_t k = 0;
    for (size_t i = 0; i < *n; i++)
        if (k == 0 || v[k - 1] != v[i])
            v[k++] = v[i];
    *n = k;
    *ids = v;
    return 0;
}

/* ---- writers ---- */

enum { FMT_OBJ, FMT_PLY, FMT_STL };

typedef struct writer {
    int fmt;
    FILE *f, *faces; /* PLY: faces wait in a second file until the vertices are out */
    char path[4096], tmp[4200], ftmp[4200];
    const vv_store_meta *m;
    int labelled;        /* PLY: a label per face */
    uint64_t nv, nt;
    int64_t group;       /* OBJ: the region of the last group line (-1 none) */
    /* STL: the vertices of this slab and the one before (triangles use no older ones). */
    float *win;
    uint64_t win_first, win_n, prev_first;
    size_t win_cap; /* floats */
    long count_at;       /* where the counts go */
} writer;

static int io_fail(writer *w, vv_error *err)
{
    return vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->tmp, strerror(errno));
}

static int put_vertices(void *ctx, const float *xyz, size_t n, vv_error *err)
{
    writer *w = ctx;
    if (w->fmt == FMT_OBJ) {
        for (size_t i = 0; i < n; i++)
            if (fprintf(w->f, "v %.9g %.9g %.9g\n", xyz[3 * i], xyz[3 * i + 1],
                        xyz[3 * i + 2]) < 0)
                return io_fail(w, err);
    } else if (w->fmt == FMT_PLY) {
        if (fwrite(xyz, 3 * sizeof *xyz, n, w->f) != n)
            return io_fail(w, err);
    } else {
        /* Keep the previous slab's vertices and this one's. */
        uint64_t keep = w->win_first + w->win_n - w->prev_first;
        if (w->prev_first > w->win_first) {
            memmove(w->win, w->win + 3 * (w->prev_first - w->win_first),
                    (size_t)keep * 3 * sizeof *w->win);
            w->win_first = w->prev_first;
            w->win_n = keep;
        }
        w->prev_first = w->nv;
        float *p = vv_reserve(w->win, &w->win_cap, (size_t)(w->win_n + n) * 3, sizeof *p);
        if (p == NULL)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory for the STL window");
        w->win = p;
        memcpy(w->win + 3 * w->win_n, xyz, n * 3 * sizeof *xyz);
        w->win_n += n;
    }
    w->nv += n;
    return VV_OK;
}

static const char *label_name(const vv_store_meta *m, uint32_t id)
{
    const vv_label *l = vv_store_label_find(m, id);
    return l ? l->name : "";
}

static int put_triangles(void *ctx, uint32_t id, const uint32_t *idx, size_t n, vv_error *err)
{
    writer *w = ctx;
    if (w->fmt == FMT_OBJ) {
        if (w->group != (int64_t)id) {
            char name[128];
            const char *ln = label_name(w->m, id);
            size_t k = 0;
            for (; ln[k] && k + 1 < sizeof name; k++)
                name[k] = (ln[k] == ' ' || ln[k] == '\t') ? '_' : ln[k];
            name[k] = '\0';
            if (fprintf(w->f, "g label_%u%s%s\n", id, k ? "_" : "", name) < 0)
                return io_fail(w, err);
            w->group = id;
        }
        for (size_t i = 0; i < n; i++)
            if (fprintf(w->f, "f %llu %llu %llu\n", (unsigned long long)idx[3 * i] + 1,
                        (unsigned long long)idx[3 * i + 1] + 1,
                        (unsigned long long)idx[3 * i + 2] + 1) < 0)
                return io_fail(w, err);
    } else if (w->fmt == FMT_PLY) {
        for (size_t i = 0; i < n; i++) {
            uint8_t rec[17];
            rec[0] = 3;
            for (int k = 0; k < 3; k++) {
                int32_t v = (int32_t)idx[3 * i + k];
                memcpy(rec + 1 + 4 * k, &v, 4);
            }
            int32_t l = (int32_t)id;
            memcpy(rec + 13, &l, 4);
            size_t len = w->labelled ? 17 : 13;
            if (fwrite(rec, 1, len, w->faces) != len)
                return vv_error_set(err, VV_EIO, errno, "%s: write failed: %s", w->ftmp,
                                    strerror(errno));
        }
    } else {
        for (size_t i = 0; i < n; i++) {
            float rec[12];
            const float *p[3];
            for (int k = 0; k < 3; k++) {
                uint64_t v = idx[3 * i + k];
                if (v < w->win_first || v >= w->win_first + w->win_n)
                    return vv_error_set(err, VV_EINVAL, 0, "STL: vertex %llu is not at hand",
                                        (unsigned long long)v);
                p[k] = w->win + 3 * (v - w->win_first);
            }
            double u[3], q[3], nn[3];
            for (int a = 0; a < 3; a++) {
                u[a] = p[1][a] - p[0][a];
                q[a] = p[2][a] - p[0][a];
            }
            nn[0] = u[1] * q[2] - u[2] * q[1];
            nn[1] = u[2] * q[0] - u[0] * q[2];
            nn[2] = u[0] * q[1] - u[1] * q[0];
            double len = sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]);
            for (int a = 0; a < 3; a++)
                rec[a] = len > 0 ? (float)(nn[a] / len) : 0.0f;
            for (int k = 0; k < 3; k++)
                memcpy(rec + 3 + 3 * k, p[k], 3 * sizeof(float));
            uint16_t attr = 0;
            if (fwrite(rec, sizeof rec, 1, w->f) != 1 || fwrite(&attr, 2, 1, w->f) != 1)
                return io_fail(w, err);
        }
    }
    w->nt += n;
    return VV_OK;
}

static int writer_open(writer *w, const char *path, const vv_store_meta *m, int labelled,
                       vv_error *err)
{
    memset(w, 0, sizeof *w);
    w->m = m;
    w->group = -1;
    w->labelled = labelled;
    size_t n = strlen(path);
    const char *ext = n >= 4 ? path + n - 4 : "";
    if (strcasecmp(ext, ".obj") == 0)
        w->fmt = FMT_OBJ;
    else if (strcasecmp(ext, ".ply") == 0)
        w->fmt = FMT_PLY;
    else if (strcasecmp(ext, ".stl") == 0)
        w->fmt = FMT_STL;
    else
        return vv_error_set(err, VV_EINVAL, 0, "%s: the output must end in .obj, .ply or .stl",
                            path);
    snprintf(w->path, sizeof w->path, "%s", path);
    snprintf(w->tmp, sizeof w->tmp, "%s.tmp", path);
    snprintf(w->ftmp, sizeof w->ftmp, "%s.faces.tmp", path);
    w->f = fopen(w->tmp, "wb");
    if (w->f == NULL)
        return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", w->tmp,
                            strerror(errno));
    int ok = 1;
    if (w->fmt == FMT_OBJ) {
        ok = fprintf(w->f, "# VolVault mesh (marching cubes), %s\n",
                     m->world.known ? "world coordinates" : "coordinates = index x spacing") >= 0;
    } else if (w->fmt == FMT_PLY) {
        w->faces = fopen(w->ftmp, "w+b");
        if (w->faces == NULL) {
            fclose(w->f);
            remove(w->tmp);
            return vv_error_set(err, VV_EIO, errno, "%s: cannot create: %s", w->ftmp,
                                strerror(errno));
        }
        ok = fprintf(w->f, "ply\nformat binary_little_endian 1.0\ncomment VolVault mesh\n") >= 0;
        w->count_at = ftell(w->f);
        ok &= fprintf(w->f, "element vertex %010llu\nproperty float x\nproperty float y\n"
                            "property float z\nelement face %010llu\n"
                            "property list uchar int vertex_indices\n%s"
                            "end_header\n",
                      0ULL, 0ULL, labelled ? "property int label\n" : "") >= 0;
    } else {
        char head[80] = "VolVault mesh (marching cubes)";
        uint32_t zero = 0;
        ok = fwrite(head, 80, 1, w->f) == 1;
        w->count_at = 80;
        ok &= fwrite(&zero, 4, 1, w->f) == 1;
    }
    return ok ? VV_OK : io_fail(w, err);
}

/* Appends the faces (PLY), writes the counts, and renames; or removes it all. */
static int writer_close(writer *w, int keep, vv_error *err)
{
    int rc = VV_OK;
    if (keep && w->fmt == FMT_PLY) {
        rewind(w->faces);
        char buf[1 << 16];
        size_t got;
        while (rc == VV_OK && (got = fread(buf, 1, sizeof buf, w->faces)) > 0)
            if (fwrite(buf, 1, got, w->f) != got)
                rc = io_fail(w, err);
        if (rc == VV_OK && ferror(w->faces))
            rc = vv_error_set(err, VV_EIO, errno, "%s: read failed", w->ftmp);
        if (rc == VV_OK && (fseek(w->f, w->count_at, SEEK_SET) != 0 ||
                            fprintf(w->f, "element vertex %010llu", (unsigned long long)w->nv) < 0))
            rc = io_fail(w, err);
        long face_at = w->count_at + (long)strlen("element vertex 0000000000\nproperty float x\n"
                                                  "property float y\nproperty float z\n");
        if (rc == VV_OK && (fseek(w->f, face_at, SEEK_SET) != 0 ||
                            fprintf(w->f, "element face %010llu", (unsigned long long)w->nt) < 0))
            rc = io_fail(w, err);
    } else if (keep && w->fmt == FMT_STL) {
        uint32_t c = (uint32_t)w->nt;
        if (w->nt > UINT32_MAX)
            rc = vv_error_set(err, VV_ERANGE, 0, "%s: %llu triangles do not fit in STL's count",
                              w->path, (unsigned long long)w->nt);
        else if (fseek(w->f, w->count_at, SEEK_SET) != 0 || fwrite(&c, 4, 1, w->f) != 1)
            rc = io_fail(w, err);
    }
    if (w->faces) {
        fclose(w->faces);
        remove(w->ftmp);
    }
    if (fclose(w->f) != 0 && rc == VV_OK && keep)
        rc = io_fail(w, err);
    if (rc == VV_OK && keep && rename(w->tmp, w->path) != 0)
        rc = vv_error_set(err, VV_EIO, errno, "%s: cannot rename to %s: %s", w->tmp, w->path,
                          strerror(errno));
    if (rc != VV_OK || !keep)
        remove(w->tmp);
    free(w->win);
    return rc;
}

/* ---- the command ---- */

int vv_cmd_mesh(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "mesh");
    const char *path = NULL, *spec = NULL, *out = NULL, *iso = NULL;
    vv_mesh_desc d;
    vv_mesh_desc_default(&d);
    d.progress = 1;
    uint64_t level = 0;
    int json = 0;
    for (const char *arg; (arg = vv_args_next(&a));) {
        if (vv_args_opt(&a, arg, "--label")) {
            spec = a.value;
        } else if (vv_args_flag(&a, arg, "--merge")) {
            d.merge = 1;
        } else if (vv_args_opt(&a, arg, "--channel")) {
            int c = vv_channel_parse(a.value ? a.value : "");
            if (c != VV_CH_LABEL && c != VV_CH_LABEL2)
                vv_args_fail(&a, "--channel wants label or label2, got '%s'",
                             a.value ? a.value : "");
            d.channel = c;
        } else if (vv_args_opt(&a, arg, "--iso")) {
            iso = a.value;
        } else if (vv_args_opt(&a, arg, "--level")) {
            vv_args_u64(&a, "--level", 0, VV_MAX_LEVELS - 1, &level);
        } else if (vv_args_flag(&a, arg, "--voxel")) {
            d.voxel_coords = 1;
        } else if (vv_args_opt(&a, arg, "-o") || vv_args_opt(&a, arg, "--output")) {
            out = a.value;
        } else if (vv_args_flag(&a, arg, "--json")) {
            json = 1;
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
    if ((spec == NULL) == (iso == NULL))
        return vv_args_fail(&a, "needs one of --label SPEC or --iso VALUE");
    if (out == NULL)
        return vv_args_fail(&a, "needs -o OUT.obj|OUT.ply|OUT.stl");
    if (iso) {
        char *end;
        d.threshold = strtod(iso, &end);
        if (end == iso || *end || !isfinite(d.threshold))
            return vv_args_fail(&a, "--iso wants a number, got '%s'", iso);
        d.channel = VV_CH_SCALAR;
    }
    if (d.merge && spec == NULL)
        return vv_args_fail(&a, "--merge goes with --label");
    d.level = (int)level;
    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    uint32_t *ids = NULL;
    size_t nids = 0;
    if (spec && vv_cli_label_set("mesh", m, spec, &ids, &nids)) {
        vv_store_close(s);
        return 2;
    }
    if (d.merge && ids == NULL) {
        vv_log_error("mesh: --merge needs a list of labels, not all");
        vv_store_close(s);
        return 2;
    }
    d.ids = ids;
    d.nids = nids;
    vv_error err = {0};
    writer w;
    vv_mesh_result r;
    int rc = writer_open(&w, out, m, !iso, &err);
    if (rc == VV_OK) {
        vv_mesh_sink sink = {&w, put_vertices, put_triangles};
        rc = vv_mesh_extract(s, &d, &sink, &r, &err);
        int keep = rc == VV_OK && r.count > 0;
        if (rc == VV_OK && !keep)
            rc = vv_error_set(&err, VV_ENOTFOUND, 0, "%s: no surface: %s; %s not written", path,
                              iso ? "the scan does not reach the iso-value"
                                  : "none of these labels occurs in the channel",
                              out);
        vv_error e2 = {0};
        int rc2 = writer_close(&w, keep, &e2);
        if (rc == VV_OK && rc2 != VV_OK) {
            err = e2;
            rc = rc2;
        }
        if (rc != VV_OK && keep)
            vv_mesh_result_free(&r);
    }
    if (rc != VV_OK) {
        vv_log_error("mesh: %s", err.msg);
        free(ids);
        vv_store_close(s);
        return 1;
    }
    const char *u = d.voxel_coords ? "voxel" : m->unit;
    if (json) {
        json_t *o = json_object(), *list = json_array();
        json_object_set_new(o, "store", json_string(path));
        json_object_set_new(o, "output", json_string(out));
        json_object_set_new(o, "level", json_integer(d.level));
        json_object_set_new(o, "unit", json_string(u));
        json_object_set_new(o, "vertices", json_integer((json_int_t)r.vertices));
        json_object_set_new(o, "triangles", json_integer((json_int_t)r.triangles));
        json_object_set_new(o, "seconds", json_real(r.seconds));
        for (size_t i = 0; i < r.count; i++) {
            const vv_mesh_region *g = &r.regions[i];
            json_array_append_new(
                list, json_pack("{s:I,s:s,s:I,s:f,s:f}", "id", (json_int_t)(iso ? 0 : g->id),
                                "name", iso ? "iso" : label_name(m, g->id), "triangles",
                                (json_int_t)g->triangles, "area", g->area, "volume",
                                g->volume));
        }
        json_object_set_new(o, "surfaces", list);
        json_dumpf(o, stdout, JSON_INDENT(2));
        printf("\n");
        json_decref(o);
    } else {
        printf("%10s %-20s %12s %16s %16s\n", "id", "name", "triangles", "area", "volume");
        for (size_t i = 0; i < r.count; i++) {
            const vv_mesh_region *g = &r.regions[i];
            char id[16], area[48], vol[48];
            snprintf(id, sizeof id, "%u", g->id);
            snprintf(area, sizeof area, "%.6g %s^2", g->area, u);
            snprintf(vol, sizeof vol, "%.6g %s^3", g->volume, u);
            printf("%10s %-20s %12llu %16s %16s\n", iso ? "iso" : id,
                   iso ? iso : label_name(m, g->id), (unsigned long long)g->triangles, area, vol);
        }
        printf("mesh: %s: %llu vertices, %llu triangles, level %d, %.2f s\n", out,
               (unsigned long long)r.vertices, (unsigned long long)r.triangles, d.level,
               r.seconds);
    }
    vv_mesh_result_free(&r);
    free(ids);
    vv_store_close(s);
    return 0;
}
