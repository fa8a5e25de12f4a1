/* Label tables for rendering: a colour and an opacity for every 16-bit id, from the store's
 * table, a names file or a default palette, with visibility, opacity and colour overrides
 * by id, id range or name. */
#define _GNU_SOURCE
#include "render_private.h"

#include <ctype.h>
#include <fnmatch.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vv_preprocess.h"

struct vv_label_lut {
    float rgba[VV_LABEL_IDS * 4];
    uint32_t visible[VV_LABEL_IDS + 1]; /* prefix counts of ids with opacity > 0 */
    uint64_t version; /* bumped by every change, so that the GPU copy is refreshed */
    vv_label *names; /* owned copy of the table the names come from */
    size_t count;
    char source[256];
};

static void update_prefix(vv_label_lut *l)
{
    l->version++;
    l->visible[0] = 0;
    for (uint32_t id = 0; id < VV_LABEL_IDS; id++)
        l->visible[id + 1] = l->visible[id] + (l->rgba[4 * id + 3] > 0);
}

/* Hue steps by the golden ratio, so that neighbouring ids land far apart on the colour
 * wheel; saturation and value alternate as well. */
void vv_label_palette(uint32_t id, float rgb[3])
{
    double h = fmod((double)id * 0.6180339887498949, 1.0) * 6.0;
    double s = (id & 1) ? 0.55 : 0.85, v = (id & 2) ? 0.78 : 0.96;
    int i = (int)h;
    double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    double r[6] = {v, q, p, p, t, v}, g[6] = {t, v, v, q, p, p}, b[6] = {p, p, t, v, v, q};
    rgb[0] = (float)r[i % 6];
    rgb[1] = (float)g[i % 6];
    rgb[2] = (float)b[i % 6];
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
    for (size_t i = 0; i < l->count; i++)
        if (l->names[i].has_rgb && l->names[i].id < VV_LABEL_IDS)
            for (int k = 0; k < 3; k++)
                l->rgba[4 * l->names[i].id + k] = l->names[i].rgb[k] / 255.0f;
    update_prefix(l);
}

void vv_label_lut_destroy(vv_label_lut *l)
{
    if (l == NULL)
        return;
    free(l->names);
    free(l);
}

const float *vv_label_lut_table(const vv_label_lut *l)
{
    return l->rgba;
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
    if (id >= VV_LABEL_IDS)
        return;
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

static void apply_one(vv_label_lut *l, uint32_t id, const action *act)
{
    float *p = l->rgba + 4 * id;
    if (act->set_rgb)
        memcpy(p, act->rgb, 3 * sizeof *p);
    if (act->set_alpha)
        p[3] = act->alpha;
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

int vv_label_lut_apply(vv_label_lut *l, const char *spec, vv_error *err)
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
        if (strcmp(item, "*") == 0) {
            for (uint32_t id = 1; id < VV_LABEL_IDS; id++)
                apply_one(l, id, &act);
        } else if (parse_ids(item, &lo, &hi)) {
            if (hi >= VV_LABEL_IDS || lo > hi)
                return vv_error_set(err, VV_ERANGE, 0,
                                    "--labels: ids '%s' outside 0..65535 (or backwards)", item);
            for (uint64_t id = lo; id <= hi; id++)
                apply_one(l, (uint32_t)id, &act);
        } else {
            int hits = 0;
            for (size_t i = 0; i < l->count; i++)
                if (l->names[i].id < VV_LABEL_IDS &&
                    fnmatch(item, l->names[i].name, FNM_CASEFOLD) == 0) {
                    apply_one(l, l->names[i].id, &act);
                    hits++;
                }
            if (hits == 0)
                return vv_error_set(err, VV_ENOTFOUND, 0,
                                    "--labels: no label named '%s' in %s", item, l->source);
        }
        p += n + (e != NULL);
    }
    update_prefix(l);
    return VV_OK;
}

int vv_label_lut_any_visible(const vv_label_lut *l, uint32_t lo, uint32_t hi)
{
    if (lo > hi || lo >= VV_LABEL_IDS)
        return 0;
    hi = hi < VV_LABEL_IDS ? hi : VV_LABEL_IDS - 1;
    return l->visible[hi + 1] > l->visible[lo];
}

const float vv_compare_colors[4][3] = {
    {0.78f, 0.78f, 0.74f}, /* agree: neutral */
    {0.92f, 0.30f, 0.22f}, /* only in A */
    {0.20f, 0.48f, 0.95f}, /* only in B */
    {0.95f, 0.80f, 0.15f}, /* both labelled, different ids */
};

int vv__compare_class(const float *lut, uint32_t a, uint32_t b)
{
    int va = lut[4 * a + 3] > 0, vb = lut[4 * b + 3] > 0;
    if (va && vb)
        return a == b ? 1 : 4;
    return va ? 2 : vb ? 3 : 0;
}

void vv__outline_apply(vv_image *img, const float *ids, const vv_label_lut *const *luts,
                       int nluts)
{
    const int w = img->width, h = img->height;
    static const int dx[4] = {1, -1, 0, 0}, dy[4] = {0, 0, 1, -1};
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float id = ids[(size_t)y * w + x];
            if (!(id >= 0))
                continue;
            int edge = 0;
            for (int k = 0; k < 4 && !edge; k++) {
                int xx = x + dx[k], yy = y + dy[k];
                if (xx < 0 || yy < 0 || xx >= w || yy >= h)
                    continue;
                float n = ids[(size_t)yy * w + xx];
                edge = !isnan(n) && n != id;
            }
            if (!edge)
                continue;
            uint32_t k = (uint32_t)id / VV_LABEL_IDS;
            if (k >= (uint32_t)nluts)
                continue;
            float *p = img->rgba + ((size_t)y * w + x) * 4;
            const float *c = vv_label_lut_table(luts[k]) + 4 * ((uint32_t)id % VV_LABEL_IDS);
            p[0] = c[0];
            p[1] = c[1];
            p[2] = c[2];
            p[3] = 1;
        }
}
