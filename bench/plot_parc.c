/* Plots parc-calibrate CSV tables (level,boxes,poly_ms,ray_ms,over_ms,total_ms; level -1 is
 * the frame without PARC) as one PNG: one panel per table, T_poly (blue), T_ray (red),
 * T_over (green) and T_total (black) against the level, the frame without PARC as a grey
 * line; axes labelled with a small built-in font.
 * Usage: vv_plot_parc OUT.png TITLE1 A.csv [TITLE2 B.csv ...] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vv_render.h"

#define W 520
#define H 360
#define ML 64 /* margins: left, right, top, bottom */
#define MR 16
#define MT 28
#define MB 44

/* 3x5 glyphs, rows top down, bit 2 = left column. */
static const struct {
    char c;
    unsigned char rows[5];
} font[] = {
    {'0', {7, 5, 5, 5, 7}}, {'1', {2, 6, 2, 2, 7}}, {'2', {7, 1, 7, 4, 7}}, {'3', {7, 1, 7, 1, 7}},
    {'4', {5, 5, 7, 1, 1}}, {'5', {7, 4, 7, 1, 7}}, {'6', {7, 4, 7, 5, 7}}, {'7', {7, 1, 1, 1, 1}},
    {'8', {7, 5, 7, 5, 7}}, {'9', {7, 5, 7, 1, 7}}, {'.', {0, 0, 0, 0, 2}}, {'-', {0, 0, 7, 0, 0}},
    {'_', {0, 0, 0, 0, 7}}, {' ', {0, 0, 0, 0, 0}}, {'a', {0, 7, 1, 7, 7}}, {'b', {4, 4, 7, 5, 7}},
    {'c', {0, 7, 4, 4, 7}}, {'d', {1, 1, 7, 5, 7}}, {'e', {7, 5, 7, 4, 7}}, {'f', {3, 4, 6, 4, 4}},
    {'g', {7, 5, 7, 1, 7}}, {'h', {4, 4, 7, 5, 5}}, {'i', {2, 0, 2, 2, 2}}, {'k', {4, 5, 6, 5, 5}},
    {'l', {6, 2, 2, 2, 7}}, {'m', {0, 7, 7, 5, 5}}, {'n', {0, 6, 5, 5, 5}}, {'o', {0, 7, 5, 5, 7}},
    {'p', {7, 5, 7, 4, 4}}, {'r', {0, 7, 4, 4, 4}}, {'s', {7, 4, 7, 1, 7}}, {'t', {4, 7, 4, 4, 3}},
    {'u', {0, 5, 5, 5, 7}}, {'v', {0, 5, 5, 5, 2}}, {'w', {0, 5, 7, 7, 7}}, {'x', {0, 5, 2, 5, 5}},
    {'y', {5, 5, 7, 1, 7}}, {'z', {7, 1, 2, 4, 7}}, {'(', {1, 2, 2, 2, 1}}, {')', {4, 2, 2, 2, 4}},
    {'/', {1, 1, 2, 4, 4}}, {'=', {0, 7, 0, 7, 0}}, {',', {0, 0, 0, 2, 4}},
};

typedef struct canvas {
    int w, h;
    unsigned char *rgb;
} canvas;

static void px(canvas *c, int x, int y, const unsigned char col[3])
{
    if (x < 0 || y < 0 || x >= c->w || y >= c->h)
        return;
    memcpy(c->rgb + ((size_t)y * c->w + x) * 3, col, 3);
}

static void text(canvas *c, int x, int y, int scale, const char *s, const unsigned char col[3])
{
    for (; *s; s++, x += 4 * scale) {
        char ch = (char)(*s >= 'A' && *s <= 'Z' ? *s - 'A' + 'a' : *s);
        for (size_t g = 0; g < sizeof font / sizeof font[0]; g++) {
            if (font[g].c != ch)
                continue;
            for (int r = 0; r < 5; r++)
                for (int k = 0; k < 3; k++)
                    if (font[g].rows[r] & (4 >> k))
                        for (int dy = 0; dy < scale; dy++)
                            for (int dx = 0; dx < scale; dx++)
                                px(c, x + k * scale + dx, y + r * scale + dy, col);
            break;
        }
    }
}

static void line(canvas *c, double x0, double y0, double x1, double y1, int thick,
                 const unsigned char col[3])
{
    int n = (int)(fmax(fabs(x1 - x0), fabs(y1 - y0)) + 1);
    for (int i = 0; i <= n; i++) {
        double t = (double)i / n;
        int x = (int)lround(x0 + t * (x1 - x0)), y = (int)lround(y0 + t * (y1 - y0));
        for (int d = -(thick / 2); d <= thick / 2; d++) {
            px(c, x + d, y, col);
            px(c, x, y + d, col);
        }
    }
}

typedef struct table {
    int n;
    double level[32], v[32][4]; /* poly, ray, over, total */
    double off;
} table;

static int load(const char *path, table *t)
{
    FILE *f = fopen(path, "r");
    if (f == NULL)
        return -1;
    char buf[256];
    memset(t, 0, sizeof *t);
    t->off = -1;
    while (fgets(buf, sizeof buf, f)) {
        double l, b, p, r, o, tot;
        if (sscanf(buf, "%lf,%lf,%lf,%lf,%lf,%lf", &l, &b, &p, &r, &o, &tot) != 6)
            continue;
        if (l < 0) {
            t->off = tot;
        } else if (t->n < 32) {
            t->level[t->n] = l;
            t->v[t->n][0] = p;
            t->v[t->n][1] = r;
            t->v[t->n][2] = o;
            t->v[t->n][3] = tot;
            t->n++;
        }
    }
    fclose(f);
    return t->n > 0 ? 0 : -1;
}

static void panel(canvas *c, int ox, const char *title, const table *t)
{
    static const unsigned char black[3] = {0, 0, 0}, grey[3] = {170, 170, 170},
                               cols[4][3] = {{30, 80, 220}, {220, 40, 40}, {30, 160, 60}, {0, 0, 0}};
    double ymax = t->off;
    double lmax = 0;
    for (int i = 0; i < t->n; i++) {
        lmax = fmax(lmax, t->level[i]);
        for (int k = 0; k < 4; k++)
            ymax = fmax(ymax, t->v[i][k]);
    }
    /* A round axis top: 1, 2 or 5 times a power of ten. */
    double step = pow(10, floor(log10(ymax > 0 ? ymax : 1)));
    double top = step;
    while (top < ymax)
        top += step;
    const int x0 = ox + ML, x1 = ox + W - MR, y0 = H - MB, y1 = MT;
    lmax = lmax > 0 ? lmax : 1;
#define XS(l) (x0 + (l) / lmax * (x1 - x0))
#define YS(v) (y0 - (v) / top * (y0 - y1))
    line(c, x0, y0, x1, y0, 1, black);
    line(c, x0, y0, x0, y1, 1, black);
    char lab[64];
    for (int i = 0; i <= (int)lmax; i++) {
        line(c, XS(i), y0, XS(i), y0 + 4, 1, black);
        snprintf(lab, sizeof lab, "%d", i);
        text(c, (int)XS(i) - 2, y0 + 8, 2, lab, black);
    }
    for (int k = 0; k <= 4; k++) {
        double v = top * k / 4;
        line(c, x0 - 4, YS(v), x0, YS(v), 1, black);
        snprintf(lab, sizeof lab, "%g", v);
        text(c, x0 - 8 - 8 * (int)strlen(lab), (int)YS(v) - 5, 2, lab, black);
    }
    text(c, (x0 + x1) / 2 - 20, y0 + 26, 2, "level", black);
    text(c, ox + 4, 6, 2, title, black);
    text(c, ox + 4, y1 - 2, 1, "ms", black);
    if (t->off > 0)
        for (double x = x0; x < x1; x += 8)
            line(c, x, YS(t->off), fmin(x + 4, x1), YS(t->off), 1, grey);
    for (int k = 0; k < 4; k++)
        for (int i = 0; i + 1 < t->n; i++)
            line(c, XS(t->level[i]), YS(t->v[i][k]), XS(t->level[i + 1]), YS(t->v[i + 1][k]),
                 k == 3 ? 3 : 2, cols[k]);
    /* Legend. */
    static const char *names[4] = {"t_poly", "t_ray", "t_over", "t_total"};
    for (int k = 0; k < 4; k++) {
        int lx = x1 - 90, ly = y1 + 6 + 14 * k;
        line(c, lx, ly + 4, lx + 16, ly + 4, 2, cols[k]);
        text(c, lx + 22, ly, 2, names[k], black);
    }
    int ly = y1 + 6 + 14 * 4;
    line(c, x1 - 90, ly + 4, x1 - 74, ly + 4, 1, grey);
    text(c, x1 - 68, ly, 2, "no parc", black);
#undef XS
#undef YS
}

int main(int argc, char **argv)
{
    if (argc < 4 || argc % 2 != 0) {
        fprintf(stderr, "usage: vv_plot_parc OUT.png TITLE A.csv [TITLE B.csv ...]\n");
        return 2;
    }
    int panels = (argc - 2) / 2;
    canvas c = {W * panels, H, NULL};
    c.rgb = malloc((size_t)c.w * c.h * 3);
    if (c.rgb == NULL)
        return 1;
    memset(c.rgb, 255, (size_t)c.w * c.h * 3);
    for (int p = 0; p < panels; p++) {
        table t;
        if (load(argv[3 + 2 * p], &t) != 0) {
            fprintf(stderr, "vv_plot_parc: %s: no table\n", argv[3 + 2 * p]);
            free(c.rgb);
            return 1;
        }
        panel(&c, p * W, argv[2 + 2 * p], &t);
    }
    vv_error e = {0};
    int rc = vv_png_write_rgb8(argv[1], c.w, c.h, c.rgb, &e);
    if (rc != VV_OK)
        fprintf(stderr, "vv_plot_parc: %s\n", e.msg);
    free(c.rgb);
    return rc == VV_OK ? 0 : 1;
}
