/* Label tables for rendering: a colour and an opacity for every 32-bit id, from the store's
 * table, a names file or a default palette, with visibility, opacity and colour overrides
 * by id, id range or name. Ids below VV_LABEL_IDS have a dense table; above it, sorted
 * spans of overrides, and every id outside them its palette colour at opacity 1. */
#define _GNU_SOURCE
#include "render_private.h"

#include <ctype.h>
#include <fnmatch.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vv_preprocess.h"

/* Overrides of ids lo..hi (all >= VV_LABEL_IDS): a colour (set & 1), an opacity (set & 2). */
typedef struct span {
    uint32_t lo, hi, set;
    float rgba[4];
} span;

struct vv_label_lut {
    float rgba[VV_LABEL_IDS * 4]; /* the dense table */
    /* The GPU's view of the spans: a header of 4 floats (the span count, as bits) and per
     * span 8 (lo, hi, set as bits, 0, rgba). */
    float *gspans;
    size_t gspan_floats, gspan_cap;
    uint32_t visible[VV_LABEL_IDS + 1]; /* prefix counts of dense ids with opacity > 0 */
    span *spans;
    size_t nspans;
    uint64_t version; /* bumped by every change, so that the GPU copy is refreshed */
    vv_label *names; /* owned copy of the table the names come from */
    size_t count;
    char source[256];
};

static void put_bits(float *f, uint32_t u)
{
    memcpy(f, &u, 4);
}

static int update_prefix(vv_label_lut *l)
{
    l->version++;
    l->visible[0] = 0;
    for (uint32_t id = 0; id < VV_LABEL_IDS; id++)
        l->visible[id + 1] = l->visible[id] + (l->rgba[4 * id + 3] > 0);
    size_t need = 4 + 8 * l->nspans;
    if (need > l->gspan_cap) {
        float *b = realloc(l->gspans, need * sizeof *b);
        if (b == NULL)
            return -1;
        l->gspans = b;
        l->gspan_cap = need;
    }
    float *h = l->gspans;
    memset(h, 0, 4 * sizeof *h);
    put_bits(h, (uint32_t)l->nspans);
    for (size_t i = 0; i < l->nspans; i++) {
        float *e = h + 4 + 8 * i;
        put_bits(e, l->spans[i].lo);
        put_bits(e + 1, l->spans[i].hi);
        put_bits(e + 2, l->spans[i].set);
        e[3] = 0;
        memcpy(e + 4, l->spans[i].rgba, 4 * sizeof(float));
    }
    l->gspan_floats = need;
    return 0;
}

/* Hue steps by the golden ratio, so that neighbouring ids land far apart on the colour
 * wheel; saturation and value alternate as well. Ids past 16 bits take the hue from an
 * integer hash of the id (the same in the shader, exactly). */
void vv_label_palette(uint32_t id, float rgb[3])
{
    double h;
    uint32_t sv = id;
    if (id < VV_LABEL_IDS) {
        h = fmod((double)id * 0.6180339887498949, 1.0) * 6.0;
    } else {
        uint32_t x = vv_label_hash(id);
        h = (double)(x >> 8) / 16777216.0 * 6.0;
        sv = x;
    }
    double s = (sv & 1) ? 0.55 : 0.85, v = (sv & 2) ? 0.78 : 0.96;
    int i = (int)h;
    double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    double r[6] = {v, q, p, p, t, v}, g[6] = {t, v, v, q, p, p}, b[6] = {p, p, t, v, v, q};
    rgb[0] = (float)r[i % 6];
    rgb[1] = (float)g[i % 6];
    rgb[2] = (float)b[i % 6];
}

uint32_t vv_label_hash(uint32_t x)
{
    return vv_hash32(x);
}

/* The first span whose hi is at or past id (nspans when none). */
static size_t span_find(const vv_label_lut *l, uint32_t id)
{
    size_t lo = 0, hi = l->nspans;
    while (lo < hi) {
        size_t m = lo + (hi - lo) / 2;
        if (l->spans[m].hi < id)
            lo = m + 1;
        else
            hi = m;
    }
    return lo;
}

void vv_label_lut_color(const vv_label_lut *l, uint32_t id, float rgba[4])
{
    if (id < VV_LABEL_IDS) {
        memcpy(rgba, l->rgba + 4 * (size_t)id, 4 * sizeof *rgba);
        return;
    }
    vv_label_palette(id, rgba);
    rgba[3] = 1;
    size_t i = span_find(l, id);
    if (i < l->nspans && l->spans[i].lo <= id) {
        const span *sp = &l->spans[i];
        if (sp->set & 1)
            memcpy(rgba, sp->rgba, 3 * sizeof *rgba);
        if (sp->set & 2)
            rgba[3] = sp->rgba[3];
    }
}

float vv_label_lut_opacity(const vv_label_lut *l, uint32_t id)
{
    float c[4];
    if (id < VV_LABEL_IDS)
        return l->rgba[4 * (size_t)id + 3];
    vv_label_lut_color(l, id, c);
    return c[3];
}

/* sp over ids lo..hi with an override (set & 1: rgb, set & 2: opacity) on top. */
static span overridden(span sp, uint32_t lo, uint32_t hi, uint32_t set, const float rgba[4])
{
    sp.lo = lo;
    sp.hi = hi;
    sp.set |= set;
    if (set & 1)
        memcpy(sp.rgba, rgba, 3 * sizeof *rgba);
    if (set & 2)
        sp.rgba[3] = rgba[3];
    return sp;
}

/* Applies an override (set & 1: rgb, set & 2: opacity) to ids lo..hi, all past the dense
 * table: spans that overlap are split, the uncovered gaps get spans of their own. */
static int spans_apply(vv_label_lut *l, uint32_t lo, uint32_t hi, uint32_t set,
                       const float rgba[4])
{
    size_t cap = l->nspans * 2 + 2 + (l->nspans + 1);
    span *out = malloc(cap * sizeof *out);
    if (out == NULL)
        return -1;
    size_t n = 0;
    const span none = {0}; /* an id outside every span: nothing overridden */
    uint64_t cur = lo; /* the next id of [lo, hi] not yet covered */
    for (size_t i = 0; i < l->nspans; i++) {
        span sp = l->spans[i];
        if (sp.hi < lo || sp.lo > hi) {
            if (sp.lo > hi && cur <= hi) { /* the gap before the first span past hi */
                out[n++] = overridden(none, (uint32_t)cur, hi, set, rgba);
                cur = (uint64_t)hi + 1;
            }
            out[n++] = sp;
            continue;
        }
        if (sp.lo < lo) { /* the part before lo keeps its own */
            out[n] = sp;
            out[n++].hi = lo - 1;
        }
        uint32_t a = sp.lo > lo ? sp.lo : lo, b = sp.hi < hi ? sp.hi : hi;
        if (cur < a)
            out[n++] = overridden(none, (uint32_t)cur, a - 1, set, rgba);
        out[n++] = overridden(sp, a, b, set, rgba);
        cur = (uint64_t)b + 1;
        if (sp.hi > hi) { /* the part after hi */
            out[n] = sp;
            out[n++].lo = hi + 1;
        }
    }
    if (cur <= hi)
        out[n++] = overridden(none, (uint32_t)cur, hi, set, rgba);
    free(l->spans);
    l->spans = out;
    l->nspans = n;
    return 0;
}

static int cmp_u32(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return x < y ? -1 : x > y;
}

/* The override (as spans_apply) for each of n single ids past the dense table, in one sweep
 * over the spans: ids sorted, each splitting the span it falls in or making its own. */
static int spans_apply_ids(vv_label_lut *l, uint32_t *ids, size_t n, uint32_t set,
                           const float rgba[4])
{
    qsort(ids, n, sizeof *ids, cmp_u32);
    span *out = malloc((3 * l->nspans + 2 * n + 1) * sizeof *out);
    if (out == NULL)
        return -1;
    size_t k = 0, j = 0;
    const span none = {0};
    for (size_t i = 0; i <= l->nspans; i++) {
        const span *sp = i < l->nspans ? &l->spans[i] : NULL;
        /* The ids before this span: spans of their own. */
        for (; j < n && (sp == NULL || ids[j] < sp->lo); j++) {
            if (j && ids[j] == ids[j - 1])
                continue;
            out[k++] = overridden(none, ids[j], ids[j], set, rgba);
        }
        if (sp == NULL)
            break;
        uint64_t cur = sp->lo;
        for (; j < n && ids[j] <= sp->hi; j++) {
            if (ids[j] < cur)
                continue; /* the same id again */
            if (ids[j] > cur) {
                out[k] = *sp;
                out[k].lo = (uint32_t)cur;
                out[k++].hi = ids[j] - 1;
            }
            out[k++] = overridden(*sp, ids[j], ids[j], set, rgba);
            cur = (uint64_t)ids[j] + 1;
        }
        if (cur <= sp->hi) {
            out[k] = *sp;
            out[k++].lo = (uint32_t)cur;
        }
    }
    free(l->spans);
    l->spans = out;
    l->nspans = k;
    return 0;
}

static int cmp_label_id(const void *a, const void *b)
{
    uint32_t x = ((const vv_label *)a)->id, y = ((const vv_label *)b)->id;
    return x < y ? -1 : x > y;
}

int vv_label_lut_create(vv_label_lut **out, const vv_store_meta *m, const char *names_path,
                        vv_error *err)
{
    *out = NULL;
    vv_label_lut *l = calloc(1, sizeof *l);
    if (l == NULL)
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    if (names_path) {
        if (vv_label_table_read(names_path, NULL, &l->names, &l->count, err) != VV_OK) {
            free(l);
            return err->code;
        }
        snprintf(l->source, sizeof l->source, "%s", names_path);
    } else if (m && m->label_count > 0) {
        l->names = malloc(m->label_count * sizeof *l->names);
        if (l->names == NULL) {
            free(l);
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        }
        memcpy(l->names, m->labels, m->label_count * sizeof *l->names);
        l->count = m->label_count;
        snprintf(l->source, sizeof l->source, "the store's label table");
    } else {
        snprintf(l->source, sizeof l->source, "the label table (the store has none)");
    }
    vv_label_lut_reset(l);
    if (l->gspans == NULL) {
        vv_label_lut_destroy(l);
        return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    }
    *out = l;
    return VV_OK;
}

void vv_label_lut_reset(vv_label_lut *l)
{
    for (uint32_t id = 0; id < VV_LABEL_IDS; id++) {
        float *p = l->rgba + 4 * id;
        vv_label_palette(id, p);
        p[3] = id == 0 ? 0.0f : 1.0f; /* the background is hidden */
    }
    /* Table colours past 16 bits: one span each, in id order (the names stay as read). */
    free(l->spans);
    l->spans = NULL;
    l->nspans = 0;
    size_t high = 0;
    for (size_t i = 0; i < l->count; i++)
        high += l->names[i].has_rgb && l->names[i].id >= VV_LABEL_IDS;
    vv_label *sorted = high ? malloc(high * sizeof *sorted) : NULL;
    l->spans = high ? malloc(high * sizeof *l->spans) : NULL;
    if (high && (sorted == NULL || l->spans == NULL)) {
        free(sorted);
        high = 0;
    }
    size_t k = 0;
    for (size_t i = 0; i < l->count && high; i++)
        if (l->names[i].has_rgb && l->names[i].id >= VV_LABEL_IDS)
            sorted[k++] = l->names[i];
    if (high)
        qsort(sorted, high, sizeof *sorted, cmp_label_id);
    for (size_t i = 0; i < high; i++) {
        if (l->nspans && l->spans[l->nspans - 1].lo == sorted[i].id)
            l->nspans--; /* the same id twice: one of them */
        span *sp = &l->spans[l->nspans++];
        sp->lo = sp->hi = sorted[i].id;
        sp->set = 1;
        for (int c = 0; c < 3; c++)
            sp->rgba[c] = sorted[i].rgb[c] / 255.0f;
        sp->rgba[3] = 1;
    }
    free(sorted);
    for (size_t i = 0; i < l->count; i++)
        if (l->names[i].has_rgb && l->names[i].id < VV_LABEL_IDS)
            for (int c = 0; c < 3; c++)
                l->rgba[4 * l->names[i].id + c] = l->names[i].rgb[c] / 255.0f;
    update_prefix(l);
}

void vv_label_lut_destroy(vv_label_lut *l)
{
    if (l == NULL)
        return;
    free(l->names);
    free(l->gspans);
    free(l->spans);
    free(l);
}

const float *vv_label_lut_table(const vv_label_lut *l)
{
    return l->rgba;
}

const float *vv__label_lut_spans(const vv_label_lut *l, size_t *floats)
{
    *floats = l->gspan_floats;
    return l->gspans;
}

uint64_t vv__label_lut_version(const vv_label_lut *l)
{
    return l->version;
}

const char *vv_label_lut_name(const vv_label_lut *l, uint32_t id)
{
    for (size_t i = 0; i < l->count; i++)
        if (l->names[i].id == id)
            return l->names[i].name;
    return NULL;
}

void vv_label_lut_set(vv_label_lut *l, uint32_t id, const float rgb[3], float opacity)
{
    if (id >= VV_LABEL_IDS) {
        float c[4] = {0, 0, 0, opacity};
        if (rgb)
            memcpy(c, rgb, 3 * sizeof *c);
        if (rgb || opacity >= 0)
            spans_apply(l, id, id, (rgb ? 1u : 0u) | (opacity >= 0 ? 2u : 0u), c);
        update_prefix(l);
        return;
    }
    float *p = l->rgba + 4 * id;
    if (rgb)
        memcpy(p, rgb, 3 * sizeof *p);
    if (opacity >= 0)
        p[3] = opacity;
    update_prefix(l);
}

/* One action of a spec item, applied to [lo, hi] or to the ids whose name matches. */
typedef struct action {
    int set_alpha;
    float alpha;
    int set_rgb;
    float rgb[3];
} action;

static int parse_action(const char *a, size_t n, action *act, const char *spec, vv_error *err)
{
    char buf[64];
    if (n >= sizeof buf)
        return vv_error_set(err, VV_EINVAL, 0, "--labels: action too long in '%s'", spec);
    memcpy(buf, a, n);
    buf[n] = '\0';
    char *end;
    if (strcmp(buf, "on") == 0) {
        act->set_alpha = 1;
        act->alpha = 1;
    } else if (strcmp(buf, "off") == 0) {
        act->set_alpha = 1;
        act->alpha = 0;
    } else if (strncmp(buf, "opacity=", 8) == 0) {
        double v = strtod(buf + 8, &end);
        if (end == buf + 8 || *end || !(v >= 0 && v <= 1))
            return vv_error_set(err, VV_EINVAL, 0,
                                "--labels: opacity wants a number from 0 to 1, got '%s'",
                                buf + 8);
        act->set_alpha = 1;
        act->alpha = (float)v;
    } else if (strncmp(buf, "color=", 6) == 0 || strncmp(buf, "colour=", 7) == 0) {
        const char *h = strchr(buf, '=') + 1;
        h += *h == '#';
        unsigned long c = strtoul(h, &end, 16);
        if (strlen(h) != 6 || *end)
            return vv_error_set(err, VV_EINVAL, 0,
                                "--labels: colour wants six hex digits (RRGGBB), got '%s'", h);
        act->set_rgb = 1;
        for (int k = 0; k < 3; k++)
            act->rgb[k] = (float)((c >> (16 - 8 * k)) & 255) / 255.0f;
    } else {
        return vv_error_set(err, VV_EINVAL, 0,
                            "--labels: unknown action '%s' (on, off, opacity=F, color=RRGGBB)",
                            buf);
    }
    return VV_OK;
}

/* The action over ids lo..hi: the dense part entry by entry, the rest as a span. */
static int apply_range(vv_label_lut *l, uint64_t lo, uint64_t hi, const action *act)
{
    for (uint64_t id = lo; id <= hi && id < VV_LABEL_IDS; id++) {
        float *p = l->rgba + 4 * id;
        if (act->set_rgb)
            memcpy(p, act->rgb, 3 * sizeof *p);
        if (act->set_alpha)
            p[3] = act->alpha;
    }
    if (hi < VV_LABEL_IDS || !(act->set_rgb || act->set_alpha))
        return 0;
    float c[4] = {act->rgb[0], act->rgb[1], act->rgb[2], act->alpha};
    return spans_apply(l, (uint32_t)(lo > VV_LABEL_IDS ? lo : VV_LABEL_IDS), (uint32_t)hi,
                       (act->set_rgb ? 1u : 0u) | (act->set_alpha ? 2u : 0u), c);
}

/* A selector of digits, or of digits-digits; 0 when it is a name. */
static int parse_ids(const char *s, uint64_t *lo, uint64_t *hi)
{
    char *end;
    if (!isdigit((unsigned char)s[0]))
        return 0;
    *lo = strtoull(s, &end, 10);
    if (*end == '\0') {
        *hi = *lo;
        return 1;
    }
    if (*end != '-' || !isdigit((unsigned char)end[1]))
        return 0;
    *hi = strtoull(end + 1, &end, 10);
    return *end == '\0';
}

/* The items of a spec in order, up to the first bad one. */
static int apply_spec(vv_label_lut *l, const char *spec, vv_error *err)
{
    const char *p = spec;
    while (*p) {
        const char *e = strchr(p, ',');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        char item[256];
        if (n >= sizeof item)
            return vv_error_set(err, VV_EINVAL, 0, "--labels: item too long in '%s'", spec);
        memcpy(item, p, n);
        item[n] = '\0';
        char *colon = strchr(item, ':');
        if (colon == NULL || colon == item)
            return vv_error_set(err, VV_EINVAL, 0,
                                "--labels: '%s' is not SELECTOR:ACTION (e.g. 5:off, "
                                "hippocampus*:on, 10-20:opacity=0.3)",
                                item);
        *colon = '\0';
        action act = {0};
        for (const char *a = colon + 1; *a;) {
            const char *c = strchr(a, ':');
            size_t an = c ? (size_t)(c - a) : strlen(a);
            int rc = parse_action(a, an, &act, spec, err);
            if (rc != VV_OK)
                return rc;
            a += an + (c != NULL);
        }
        uint64_t lo, hi;
        int bad = 0;
        if (strcmp(item, "*") == 0) {
            bad = apply_range(l, 1, UINT32_MAX, &act);
        } else if (parse_ids(item, &lo, &hi)) {
            if (hi > UINT32_MAX || lo > hi)
                return vv_error_set(err, VV_ERANGE, 0,
                                    "--labels: ids '%s' outside 0..4294967295 (or backwards)",
                                    item);
            bad = apply_range(l, lo, hi, &act);
        } else {
            /* The dense ids one by one; those past it gathered, to go in in one sweep. */
            size_t hits = 0, nhigh = 0;
            uint32_t *high = NULL;
            for (size_t i = 0; i < l->count && !bad; i++)
                if (fnmatch(item, l->names[i].name, FNM_CASEFOLD) == 0) {
                    uint32_t id = l->names[i].id;
                    hits++;
                    if (id < VV_LABEL_IDS) {
                        bad = apply_range(l, id, id, &act);
                    } else if (act.set_rgb || act.set_alpha) {
                        if ((nhigh & (nhigh - 1)) == 0) { /* 0, 1, 2, 4, ...: grow */
                            uint32_t *h = realloc(high, (nhigh ? 2 * nhigh : 1) * sizeof *h);
                            bad = h == NULL;
                            high = h ? h : high;
                        }
                        if (!bad)
                            high[nhigh++] = id;
                    }
                }
            if (!bad && nhigh) {
                float c[4] = {act.rgb[0], act.rgb[1], act.rgb[2], act.alpha};
                bad = spans_apply_ids(l, high, nhigh,
                                      (act.set_rgb ? 1u : 0u) | (act.set_alpha ? 2u : 0u), c);
            }
            free(high);
            if (hits == 0 && !bad)
                return vv_error_set(err, VV_ENOTFOUND, 0,
                                    "--labels: no label named '%s' in %s", item, l->source);
        }
        if (bad)
            return vv_error_set(err, VV_ENOMEM, 0, "out of memory");
        p += n + (e != NULL);
    }
    return VV_OK;
}

int vv_label_lut_apply(vv_label_lut *l, const char *spec, vv_error *err)
{
    int rc = apply_spec(l, spec, err);
    /* What was applied, the items before a bad one too, is counted. */
    if (update_prefix(l) && rc == VV_OK)
        rc = vv_error_set(err, VV_ENOMEM, 0, "out of memory");
    return rc;
}

int vv_label_lut_any_visible(const vv_label_lut *l, uint32_t lo, uint32_t hi)
{
    if (lo > hi)
        return 0;
    if (lo < VV_LABEL_IDS) {
        uint32_t h = hi < VV_LABEL_IDS ? hi : VV_LABEL_IDS - 1;
        if (l->visible[h + 1] > l->visible[lo])
            return 1;
        if (hi < VV_LABEL_IDS)
            return 0;
        lo = VV_LABEL_IDS;
    }
    /* Past the dense table: a gap between spans is visible (opacity 1), a span by its own. */
    uint64_t cur = lo;
    for (size_t i = span_find(l, lo); i < l->nspans && cur <= hi; i++) {
        const span *sp = &l->spans[i];
        if (sp->lo > cur)
            return 1;
        if (!(sp->set & 2) || sp->rgba[3] > 0)
            return 1;
        cur = (uint64_t)sp->hi + 1;
    }
    return cur <= hi;
}

const float vv_compare_colors[4][3] = {
    {0.78f, 0.78f, 0.74f}, /* agree: neutral */
    {0.92f, 0.30f, 0.22f}, /* only in A */
    {0.20f, 0.48f, 0.95f}, /* only in B */
    {0.95f, 0.80f, 0.15f}, /* both labelled, different ids */
};

int vv__compare_class(const vv_label_lut *lut, uint32_t a, uint32_t b)
{
    int va = vv_label_lut_opacity(lut, a) > 0, vb = vv_label_lut_opacity(lut, b) > 0;
    if (va && vb)
        return a == b ? 1 : 4;
    return va ? 2 : vb ? 3 : 0;
}

void vv__outline_apply(vv_image *img, const uint32_t *ids, const vv_label_lut *const *luts,
                       int nluts)
{
    const int w = img->width, h = img->height;
    static const int dx[4] = {1, -1, 0, 0}, dy[4] = {0, 0, 1, -1};
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            const uint32_t *q = ids + 2 * ((size_t)y * w + x);
            if (q[0] < VV_OUTLINE_TABLE)
                continue;
            int edge = 0;
            for (int k = 0; k < 4 && !edge; k++) {
                int xx = x + dx[k], yy = y + dy[k];
                if (xx < 0 || yy < 0 || xx >= w || yy >= h)
                    continue;
                const uint32_t *n = ids + 2 * ((size_t)yy * w + xx);
                edge = n[0] != VV_OUTLINE_OUTSIDE && (n[0] != q[0] || n[1] != q[1]);
            }
            if (!edge)
                continue;
            uint32_t k = q[0] - VV_OUTLINE_TABLE;
            if (k >= (uint32_t)nluts)
                continue;
            float *p = img->rgba + ((size_t)y * w + x) * 4, c[4];
            vv_label_lut_color(luts[k], q[1], c);
            p[0] = c[0];
            p[1] = c[1];
            p[2] = c[2];
            p[3] = 1;
        }
}
