/* volvault measure: distances, polyline lengths and angles between points; surface areas of
 * labels and iso-surfaces (marching cubes); volumes, statistics and histograms of regions.
 * Every figure in world units with the voxel coordinates beside it. */
#define _GNU_SOURCE
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "vv_analysis.h"

const char vv_usage_measure[] =
    "usage: volvault measure STORE WHAT [ARGS] [options]\n"
    "\n"
    "  distance P Q      the distance from P to Q (with --plane, on P's slice)\n"
    "  path P1 P2 ...    the length of the polyline through the points\n"
    "  angle A B C       the angle at B between B->A and B->C, in degrees\n"
    "  area              surface area (and enclosed volume) by marching cubes of\n"
    "                    --label SPEC [--merge] [--channel C] or --iso VALUE [--level L]\n"
    "  volume            voxels, volume, centroid and the scan's statistics of a region:\n"
    "                    --label SPEC [--channel C] and/or --range LO:HI (the scan's original\n"
    "                    values, inclusive), inside --box X0,Y0,Z0,X1,Y1,Z1 (voxels, X1 Y1 Z1\n"
    "                    exclusive) or --ball X,Y,Z,R (centre a point, R in world units) or\n"
    "                    the whole volume; --histogram N adds N bins of the scan over it\n"
    "\n"
    "A point P is X,Y,Z: level-0 voxel indices (fractions allowed), or world coordinates in\n"
    "the store's units with --world. A label SPEC is all, an id, a name, or a list 1,4,7-9.\n"
    "  --world           points (and the ball's centre) are world coordinates\n"
    "  --plane xy|xz|yz  distance: both points on P's slice of that plane (2D distance)\n"
    "  --json            one JSON object on stdout\n"
    "  --csv             CSV on stdout (volume --histogram: the bins)\n"
    "  --quiet           no progress bar\n";

typedef struct pt {
    double v[3]; /* level-0 voxel index */
    double w[3]; /* world */
} pt;

static int parse_point(vv_args *a, const char *text, const vv_store_meta *m, int world, pt *p)
{
    double c[3];
    char *end = NULL;
    const char *q = text;
    for (int k = 0; k < 3; k++) {
        c[k] = strtod(q, &end);
        if (end == q || !isfinite(c[k]) || (k < 2 && *end != ',') || (k == 2 && *end))
            return vv_args_fail(a, "a point is X,Y,Z (three numbers), got '%s'", text);
        q = end + 1;
    }
    if (world) {
        memcpy(p->w, c, sizeof c);
        if (vv_transform_unapply(&m->world, c, p->v) != VV_OK)
            return vv_args_fail(a, "the store's index-to-world map is singular");
    } else {
        memcpy(p->v, c, sizeof c);
        vv_transform_apply(&m->world, c, p->w);
    }
    return 0;
}

static double dist(const double a[3], const double b[3])
{
    double s = 0;
    for (int k = 0; k < 3; k++)
        s += (a[k] - b[k]) * (a[k] - b[k]);
    return sqrt(s);
}

static json_t *pt_json(const pt *p)
{
    return json_pack("{s:[fff],s:[fff]}", "voxel", p->v[0], p->v[1], p->v[2], "world", p->w[0],
                     p->w[1], p->w[2]);
}

static void pt_print(const char *name, const pt *p, const char *unit)
{
    printf("%-6s voxel (%.6g, %.6g, %.6g)  world (%.6g, %.6g, %.6g) %s\n", name, p->v[0],
           p->v[1], p->v[2], p->w[0], p->w[1], p->w[2], unit);
}

static void emit_json(json_t *o)
{
    json_dumpf(o, stdout, JSON_INDENT(2));
    printf("\n");
    json_decref(o);
}

/* distance and path: the points' table and the lengths. */
static int points_out(const char *what, pt *p, int n, const vv_store_meta *m, int fmt)
{
    double total = 0;
    json_t *list = fmt == 1 ? json_array() : NULL;
    if (fmt == 2)
        printf("point,x,y,z,x_world,y_world,z_world,segment_%s,cumulative_%s\n", m->unit,
               m->unit);
    for (int i = 0; i < n; i++) {
        double seg = i ? dist(p[i - 1].w, p[i].w) : 0;
        total += seg;
        if (fmt == 2)
            printf("%d,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g\n", i + 1, p[i].v[0],
                   p[i].v[1], p[i].v[2], p[i].w[0], p[i].w[1], p[i].w[2], seg, total);
        else if (fmt == 1)
            json_array_append_new(list, pt_json(&p[i]));
        else {
            char name[16];
            snprintf(name, sizeof name, "P%d", i + 1);
            pt_print(name, &p[i], m->unit);
        }
    }
    double dv = 0;
    for (int i = 1; i < n; i++)
        dv += dist(p[i - 1].v, p[i].v);
    if (fmt == 1) {
        json_t *o = json_pack("{s:s,s:o,s:f,s:f,s:s}", "measure", what, "points", list,
                              "length", total, "length_voxels", dv, "unit", m->unit);
        if (n == 2) {
            json_t *dl = json_array();
            for (int k = 0; k < 3; k++)
                json_array_append_new(dl, json_real(p[1].w[k] - p[0].w[k]));
            json_object_set_new(o, "delta_world", dl);
        }
        emit_json(o);
    } else if (fmt == 0) {
        printf("%s %.6g %s (%.6g voxels)\n", n == 2 ? "distance" : "length", total, m->unit, dv);
        if (n == 2)
            printf("delta  (%.6g, %.6g, %.6g) %s\n", p[1].w[0] - p[0].w[0],
                   p[1].w[1] - p[0].w[1], p[1].w[2] - p[0].w[2], m->unit);
    }
    return 0;
}

static int angle_out(const pt p[3], const vv_store_meta *m, int fmt)
{
    double u[3], v[3], uu = 0, vv = 0, uv = 0;
    for (int k = 0; k < 3; k++) {
        u[k] = p[0].w[k] - p[1].w[k];
        v[k] = p[2].w[k] - p[1].w[k];
        uu += u[k] * u[k];
        vv += v[k] * v[k];
        uv += u[k] * v[k];
    }
    if (uu == 0 || vv == 0) {
        vv_log_error("measure: angle: A or C is at B: no angle");
        return 2;
    }
    double c = uv / sqrt(uu * vv);
    c = c > 1 ? 1 : c < -1 ? -1 : c;
    double deg = acos(c) * 180.0 / M_PI;
    if (fmt == 1) {
        emit_json(json_pack("{s:s,s:[o,o,o],s:f,s:s}", "measure", "angle", "points",
                            pt_json(&p[0]), pt_json(&p[1]), pt_json(&p[2]), "degrees", deg,
                            "unit", m->unit));
    } else if (fmt == 2) {
        printf("angle_deg,ax,ay,az,bx,by,bz,cx,cy,cz\n%.10g", deg);
        for (int i = 0; i < 3; i++)
            printf(",%.10g,%.10g,%.10g", p[i].w[0], p[i].w[1], p[i].w[2]);
        printf("\n");
    } else {
        static const char *nm[3] = {"A", "B", "C"};
        for (int i = 0; i < 3; i++)
            pt_print(nm[i], &p[i], m->unit);
        printf("angle %.6g degrees\n", deg);
    }
    return 0;
}

static const char *label_name(const vv_store_meta *m, uint32_t id)
{
    const vv_label *l = vv_store_label_find(m, id);
    return l ? l->name : "";
}

static int parse_numbers(const char *text, double *out, int n)
{
    const char *q = text;
    char *end;
    for (int k = 0; k < n; k++) {
        out[k] = strtod(q, &end);
        if (end == q || !isfinite(out[k]) || (k < n - 1 && *end != ',') || (k == n - 1 && *end))
            return 0;
        q = end + 1;
    }
    return 1;
}

int vv_cmd_measure(int argc, char **argv)
{
    vv_args a;
    vv_args_init(&a, argc, argv, "measure");
    const char *path = NULL, *what = NULL, *spec = NULL, *iso = NULL, *range = NULL,
               *box = NULL, *ball = NULL, *plane = NULL;
    const char *pos[64];
    int npos = 0, world = 0, fmt = 0, merge = 0, progress = 1, channel = VV_CH_LABEL;
    uint64_t level = 0, bins = 0;
    for (const char *arg; (arg = vv_args_next(&a));) {
        if (vv_args_opt(&a, arg, "--label")) {
            spec = a.value;
        } else if (vv_args_flag(&a, arg, "--merge")) {
            merge = 1;
        } else if (vv_args_opt(&a, arg, "--channel")) {
            int c = vv_channel_parse(a.value ? a.value : "");
            if (c != VV_CH_LABEL && c != VV_CH_LABEL2)
                vv_args_fail(&a, "--channel wants label or label2, got '%s'",
                             a.value ? a.value : "");
            channel = c;
        } else if (vv_args_opt(&a, arg, "--iso")) {
            iso = a.value;
        } else if (vv_args_opt(&a, arg, "--level")) {
            vv_args_u64(&a, "--level", 0, VV_MAX_LEVELS - 1, &level);
        } else if (vv_args_opt(&a, arg, "--range")) {
            range = a.value;
        } else if (vv_args_opt(&a, arg, "--box")) {
            box = a.value;
        } else if (vv_args_opt(&a, arg, "--ball")) {
            ball = a.value;
        } else if (vv_args_opt(&a, arg, "--histogram")) {
            vv_args_u64(&a, "--histogram", 1, 65536, &bins);
        } else if (vv_args_opt(&a, arg, "--plane")) {
            plane = a.value;
        } else if (vv_args_flag(&a, arg, "--world")) {
            world = 1;
        } else if (vv_args_flag(&a, arg, "--json")) {
            fmt = 1;
        } else if (vv_args_flag(&a, arg, "--csv")) {
            fmt = 2;
        } else if (vv_args_flag(&a, arg, "--quiet")) {
            progress = 0;
        } else if (arg[0] == '-' && !(arg[1] >= '0' && arg[1] <= '9') && arg[1] != '.') {
            vv_args_fail(&a, "unknown option %s (see 'volvault help measure')", arg);
        } else if (path == NULL) {
            path = arg;
        } else if (what == NULL) {
            what = arg;
        } else if (npos < 64) {
            pos[npos++] = arg;
        } else {
            vv_args_fail(&a, "at most 64 points");
        }
    }
    if (a.bad)
        return 2;
    if (path == NULL || what == NULL)
        return vv_args_fail(&a, "needs STORE and one of distance, path, angle, area, volume");
    int kind = strcmp(what, "distance") == 0 ? 0
               : strcmp(what, "path") == 0   ? 1
               : strcmp(what, "angle") == 0  ? 2
               : strcmp(what, "area") == 0   ? 3
               : strcmp(what, "volume") == 0 ? 4
                                             : -1;
    if (kind < 0)
        return vv_args_fail(&a, "'%s' is not distance, path, angle, area or volume", what);
    int want_pts = kind == 0 ? 2 : kind == 2 ? 3 : kind == 1 ? -1 : 0;
    if (want_pts > 0 && npos != want_pts)
        return vv_args_fail(&a, "%s takes %d points, got %d", what, want_pts, npos);
    if (kind == 1 && npos < 2)
        return vv_args_fail(&a, "path takes two points or more, got %d", npos);
    if (kind >= 3 && npos)
        return vv_args_fail(&a, "%s takes no points (got '%s')", what, pos[0]);
    if (plane && kind != 0)
        return vv_args_fail(&a, "--plane goes with distance");
    int drop = -1;
    if (plane) {
        drop = strcmp(plane, "xy") == 0 ? 2 : strcmp(plane, "xz") == 0 ? 1
               : strcmp(plane, "yz") == 0 ? 0 : -1;
        if (drop < 0)
            return vv_args_fail(&a, "--plane wants xy, xz or yz, got '%s'", plane);
    }
    if (kind == 3 && (spec == NULL) == (iso == NULL))
        return vv_args_fail(&a, "area needs one of --label SPEC or --iso VALUE");
    if (kind != 3 && (iso || merge || level))
        return vv_args_fail(&a, "--iso, --merge and --level go with area");
    if (kind != 4 && (range || box || ball || bins))
        return vv_args_fail(&a, "--range, --box, --ball and --histogram go with volume");
    if (kind < 3 && spec)
        return vv_args_fail(&a, "--label goes with area and volume");
    if (box && ball)
        return vv_args_fail(&a, "one of --box or --ball");

    vv_store *s;
    if (vv_cli_open_store(path, &s))
        return 1;
    const vv_store_meta *m = vv_store_meta_get(s);
    int rc = 0;
    if (kind <= 2) {
        pt p[64];
        for (int i = 0; i < npos && !a.bad; i++)
            parse_point(&a, pos[i], m, world, &p[i]);
        if (!a.bad && drop >= 0) {
            p[1].v[drop] = p[0].v[drop];
            vv_transform_apply(&m->world, p[1].v, p[1].w);
        }
        rc = a.bad ? 2 : kind == 2 ? angle_out(p, m, fmt) : points_out(what, p, npos, m, fmt);
        vv_store_close(s);
        return rc;
    }
    uint32_t *ids = NULL;
    size_t nids = 0;
    if (spec && vv_cli_label_set("measure", m, spec, &ids, &nids)) {
        vv_store_close(s);
        return 2;
    }
    vv_error err = {0};
    const char *u = m->unit;
    if (kind == 3) {
        vv_mesh_desc d;
        vv_mesh_desc_default(&d);
        d.channel = channel;
        d.ids = ids;
        d.nids = nids;
        d.merge = merge;
        d.level = (int)level;
        d.progress = progress;
        if (iso) {
            char *end;
            d.channel = VV_CH_SCALAR;
            d.threshold = strtod(iso, &end);
            if (end == iso || *end || !isfinite(d.threshold)) {
                vv_log_error("measure: --iso wants a number, got '%s'", iso);
                rc = 2;
            }
        }
        if (merge && ids == NULL) {
            vv_log_error("measure: --merge needs a list of labels, not all");
            rc = 2;
        }
        vv_mesh_result r;
        if (rc == 0 && vv_mesh_extract(s, &d, NULL, &r, &err) != VV_OK) {
            vv_log_error("measure: %s", err.msg);
            rc = 1;
        } else if (rc == 0) {
            json_t *list = fmt == 1 ? json_array() : NULL;
            if (fmt == 2)
                printf("id,name,triangles,area_%s2,enclosed_volume_%s3\n", u, u);
            else if (fmt == 0)
                printf("%10s %-20s %12s %18s %18s\n", "id", "name", "triangles", "area",
                       "enclosed volume");
            for (size_t i = 0; i < r.count; i++) {
                const vv_mesh_region *g = &r.regions[i];
                const char *nm = iso ? "iso" : label_name(m, g->id);
                if (fmt == 1)
                    json_array_append_new(list, json_pack("{s:I,s:s,s:I,s:f,s:f}", "id",
                                                          (json_int_t)(iso ? 0 : g->id), "name",
                                                          nm, "triangles",
                                                          (json_int_t)g->triangles, "area",
                                                          g->area, "volume", g->volume));
                else if (fmt == 2)
                    printf("%u,%s,%llu,%.10g,%.10g\n", iso ? 0 : g->id, nm,
                           (unsigned long long)g->triangles, g->area, g->volume);
                else {
                    char area[48], vol[48];
                    snprintf(area, sizeof area, "%.6g %s^2", g->area, u);
                    snprintf(vol, sizeof vol, "%.6g %s^3", g->volume, u);
                    printf("%10u %-20s %12llu %18s %18s\n", iso ? 0 : g->id, iso ? iso : nm,
                           (unsigned long long)g->triangles, area, vol);
                }
            }
            if (fmt == 1)
                emit_json(json_pack("{s:s,s:s,s:i,s:s,s:o,s:f}", "measure", "area", "store",
                                    path, "level", (int)level, "unit", u, "surfaces", list,
                                    "seconds", r.seconds));
            if (r.count == 0) {
                vv_log_error("measure: %s: no surface: %s", path,
                             iso ? "the scan does not reach the iso-value"
                                 : "none of these labels occurs in the channel");
                rc = 1;
            }
            vv_mesh_result_free(&r);
        }
        free(ids);
        vv_store_close(s);
        return rc;
    }
    vv_region_desc d;
    vv_region_desc_default(&d);
    d.channel = spec ? channel : -1;
    d.ids = ids;
    d.nids = nids;
    d.bins = (int)bins;
    d.progress = progress;
    double nums[6];
    if (range) {
        const char *colon = strchr(range, ':');
        char *end;
        d.threshold = 1;
        d.lo = colon == range ? -INFINITY : strtod(range, &end);
        if (colon == NULL || (colon != range && end != colon)) {
            vv_log_error("measure: --range wants LO:HI (either may be left out), got '%s'",
                         range);
            rc = 2;
        } else {
            d.hi = colon[1] ? strtod(colon + 1, &end) : INFINITY;
            if (colon[1] && *end) {
                vv_log_error("measure: --range wants LO:HI, got '%s'", range);
                rc = 2;
            }
        }
    }
    if (box) {
        if (!parse_numbers(box, nums, 6)) {
            vv_log_error("measure: --box wants X0,Y0,Z0,X1,Y1,Z1, got '%s'", box);
            rc = 2;
        }
        for (int k = 0; k < 6 && rc == 0; k++)
            if (nums[k] < 0 || nums[k] != floor(nums[k])) {
                vv_log_error("measure: --box wants whole voxel indices >= 0, got '%s'", box);
                rc = 2;
            }
        d.shape = VV_REGION_BOX;
        for (int k = 0; k < 3 && rc == 0; k++) {
            d.box_lo[k] = (uint64_t)nums[k];
            d.box_hi[k] = (uint64_t)nums[k + 3];
        }
    }
    if (ball) {
        if (!parse_numbers(ball, nums, 4) || !(nums[3] > 0)) {
            vv_log_error("measure: --ball wants X,Y,Z,R with R > 0, got '%s'", ball);
            rc = 2;
        } else {
            d.shape = VV_REGION_SPHERE;
            d.radius = nums[3];
            if (world)
                memcpy(d.centre, nums, sizeof d.centre);
            else
                vv_transform_apply(&m->world, nums, d.centre);
        }
    }
    vv_region_result r;
    if (rc == 0 && vv_region_measure(s, &d, &r, &err) != VV_OK) {
        vv_log_error("measure: %s", err.msg);
        rc = 1;
    } else if (rc == 0) {
        if (fmt == 1) {
            json_t *o = json_pack("{s:s,s:s,s:s,s:I,s:f,s:I,s:f,s:f}", "measure", "volume",
                                  "store", path, "unit", u, "voxels", (json_int_t)r.voxels,
                                  "volume", r.volume, "shape_voxels",
                                  (json_int_t)r.shape_voxels, "shape_volume", r.shape_volume,
                                  "voxel_volume", r.voxel_volume);
            if (r.voxels) {
                json_object_set_new(o, "centroid", json_pack("[fff]", r.centroid[0],
                                                             r.centroid[1], r.centroid[2]));
                json_object_set_new(o, "centroid_voxel",
                                    json_pack("[fff]", r.centroid_voxel[0], r.centroid_voxel[1],
                                              r.centroid_voxel[2]));
                json_object_set_new(o, "bbox_voxel",
                                    json_pack("[[III],[III]]", (json_int_t)r.bbox_lo[0],
                                              (json_int_t)r.bbox_lo[1], (json_int_t)r.bbox_lo[2],
                                              (json_int_t)r.bbox_hi[0], (json_int_t)r.bbox_hi[1],
                                              (json_int_t)r.bbox_hi[2]));
            }
            if (r.voxels && r.has_scalar)
                json_object_set_new(o, "scan", json_pack("{s:f,s:f,s:f,s:f}", "mean", r.mean,
                                                         "std", r.std, "min", r.min, "max",
                                                         r.max));
            if (r.hist) {
                json_t *c = json_array();
                for (int k = 0; k < r.bins; k++)
                    json_array_append_new(c, json_integer((json_int_t)r.hist[k]));
                json_object_set_new(o, "histogram", json_pack("{s:f,s:f,s:o}", "lo", r.hist_lo,
                                                              "hi", r.hist_hi, "counts", c));
            }
            emit_json(o);
        } else if (fmt == 2 && r.hist) {
            printf("bin_lo,bin_hi,count\n");
            double wdt = (r.hist_hi - r.hist_lo) / r.bins;
            for (int k = 0; k < r.bins; k++)
                printf("%.10g,%.10g,%llu\n", r.hist_lo + k * wdt, r.hist_lo + (k + 1) * wdt,
                       (unsigned long long)r.hist[k]);
        } else if (fmt == 2) {
            printf("voxels,volume_%s3,shape_voxels,shape_volume_%s3,centroid_x,centroid_y,"
                   "centroid_z,centroid_i,centroid_j,centroid_k,mean,std,min,max\n",
                   u, u);
            printf("%llu,%.10g,%llu,%.10g", (unsigned long long)r.voxels, r.volume,
                   (unsigned long long)r.shape_voxels, r.shape_volume);
            for (int k = 0; k < 3; k++)
                printf(",%.10g", r.centroid[k]);
            for (int k = 0; k < 3; k++)
                printf(",%.10g", r.centroid_voxel[k]);
            if (r.has_scalar)
                printf(",%.10g,%.10g,%.10g,%.10g\n", r.mean, r.std, r.min, r.max);
            else
                printf(",,,,\n");
        } else {
            printf("region   %s: %llu voxels, %.6g %s^3\n",
                   d.shape == VV_REGION_BOX      ? "box"
                   : d.shape == VV_REGION_SPHERE ? "ball"
                                                 : "whole volume",
                   (unsigned long long)r.shape_voxels, r.shape_volume, u);
            printf("selected %llu voxels, %.6g %s^3 (%.4g%% of the region)\n",
                   (unsigned long long)r.voxels, r.volume, u,
                   r.shape_voxels ? 100.0 * r.voxels / r.shape_voxels : 0.0);
            if (r.voxels) {
                printf("centroid world (%.6g, %.6g, %.6g) %s, voxel (%.6g, %.6g, %.6g)\n",
                       r.centroid[0], r.centroid[1], r.centroid[2], u, r.centroid_voxel[0],
                       r.centroid_voxel[1], r.centroid_voxel[2]);
                printf("box      voxels %u-%u, %u-%u, %u-%u\n", r.bbox_lo[0], r.bbox_hi[0],
                       r.bbox_lo[1], r.bbox_hi[1], r.bbox_lo[2], r.bbox_hi[2]);
                if (r.has_scalar)
                    printf("scan     mean %.6g, std %.6g, min %.6g, max %.6g\n", r.mean, r.std,
                           r.min, r.max);
            }
            if (r.hist) {
                double wdt = (r.hist_hi - r.hist_lo) / r.bins;
                printf("histogram (%d bins)\n", r.bins);
                for (int k = 0; k < r.bins; k++)
                    if (r.hist[k])
                        printf("  %12.6g .. %-12.6g %llu\n", r.hist_lo + k * wdt,
                               r.hist_lo + (k + 1) * wdt, (unsigned long long)r.hist[k]);
            }
        }
        vv_region_result_free(&r);
    }
    free(ids);
    vv_store_close(s);
    return rc;
}
