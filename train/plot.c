/* plot.c — line charts as PNG (plot.h): a white canvas with a frame, nice round ticks (1, 2,
 * 2.5, 5 x 10^k; decades on a log axis, with 2..9 minor ticks), light grid lines, curves of at
 * most ten distinct colours (tab10, then repeating), a legend in the top right corner of the
 * frame, an optional right axis, and a title, all text in the 5x7 font below. Each axis range is
 * its data's range widened to the enclosing ticks, so the frame's edges are ticks. Lines are
 * drawn without antialiasing in exact colours, so pixels are deterministic and a test can find
 * each curve by its colour. Does not plot scatter, bars or several x axes. Writes through
 * core/image (atomic). */
#include "plot.h"

#include "image.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---------------------------------------------------------------- the 5x7 font */

/* ASCII 32..126, five columns per glyph, bit 0 the top row (the classic HD44780-style face).
 * g, p, q and y are drawn two rows lower (DESCENDERS): their x-height part is rows 0..4 and
 * their tails rows 5..6, so the tails hang below the baseline instead of squashing the letter. */
static const uint8_t font5x7[95][5] = {
    {0x00, 0x00, 0x00, 0x00, 0x00}, {0x00, 0x00, 0x5f, 0x00, 0x00}, /*   ! */
    {0x00, 0x07, 0x00, 0x07, 0x00}, {0x14, 0x7f, 0x14, 0x7f, 0x14}, /* " # */
    {0x24, 0x2a, 0x7f, 0x2a, 0x12}, {0x23, 0x13, 0x08, 0x64, 0x62}, /* $ % */
    {0x36, 0x49, 0x55, 0x22, 0x50}, {0x00, 0x05, 0x03, 0x00, 0x00}, /* & ' */
    {0x00, 0x1c, 0x22, 0x41, 0x00}, {0x00, 0x41, 0x22, 0x1c, 0x00}, /* ( ) */
    {0x08, 0x2a, 0x1c, 0x2a, 0x08}, {0x08, 0x08, 0x3e, 0x08, 0x08}, /* * + */
    {0x00, 0x50, 0x30, 0x00, 0x00}, {0x08, 0x08, 0x08, 0x08, 0x08}, /* , - */
    {0x00, 0x60, 0x60, 0x00, 0x00}, {0x20, 0x10, 0x08, 0x04, 0x02}, /* . / */
    {0x3e, 0x51, 0x49, 0x45, 0x3e}, {0x00, 0x42, 0x7f, 0x40, 0x00}, /* 0 1 */
    {0x42, 0x61, 0x51, 0x49, 0x46}, {0x21, 0x41, 0x45, 0x4b, 0x31}, /* 2 3 */
    {0x18, 0x14, 0x12, 0x7f, 0x10}, {0x27, 0x45, 0x45, 0x45, 0x39}, /* 4 5 */
    {0x3c, 0x4a, 0x49, 0x49, 0x30}, {0x01, 0x71, 0x09, 0x05, 0x03}, /* 6 7 */
    {0x36, 0x49, 0x49, 0x49, 0x36}, {0x06, 0x49, 0x49, 0x29, 0x1e}, /* 8 9 */
    {0x00, 0x36, 0x36, 0x00, 0x00}, {0x00, 0x56, 0x36, 0x00, 0x00}, /* : ; */
    {0x08, 0x14, 0x22, 0x41, 0x00}, {0x14, 0x14, 0x14, 0x14, 0x14}, /* < = */
    {0x00, 0x41, 0x22, 0x14, 0x08}, {0x02, 0x01, 0x51, 0x09, 0x06}, /* > ? */
    {0x32, 0x49, 0x79, 0x41, 0x3e}, {0x7e, 0x11, 0x11, 0x11, 0x7e}, /* @ A */
    {0x7f, 0x49, 0x49, 0x49, 0x36}, {0x3e, 0x41, 0x41, 0x41, 0x22}, /* B C */
    {0x7f, 0x41, 0x41, 0x22, 0x1c}, {0x7f, 0x49, 0x49, 0x49, 0x41}, /* D E */
    {0x7f, 0x09, 0x09, 0x09, 0x01}, {0x3e, 0x41, 0x49, 0x49, 0x7a}, /* F G */
    {0x7f, 0x08, 0x08, 0x08, 0x7f}, {0x00, 0x41, 0x7f, 0x41, 0x00}, /* H I */
    {0x20, 0x40, 0x41, 0x3f, 0x01}, {0x7f, 0x08, 0x14, 0x22, 0x41}, /* J K */
    {0x7f, 0x40, 0x40, 0x40, 0x40}, {0x7f, 0x02, 0x0c, 0x02, 0x7f}, /* L M */
    {0x7f, 0x04, 0x08, 0x10, 0x7f}, {0x3e, 0x41, 0x41, 0x41, 0x3e}, /* N O */
    {0x7f, 0x09, 0x09, 0x09, 0x06}, {0x3e, 0x41, 0x51, 0x21, 0x5e}, /* P Q */
    {0x7f, 0x09, 0x19, 0x29, 0x46}, {0x46, 0x49, 0x49, 0x49, 0x31}, /* R S */
    {0x01, 0x01, 0x7f, 0x01, 0x01}, {0x3f, 0x40, 0x40, 0x40, 0x3f}, /* T U */
    {0x1f, 0x20, 0x40, 0x20, 0x1f}, {0x3f, 0x40, 0x38, 0x40, 0x3f}, /* V W */
    {0x63, 0x14, 0x08, 0x14, 0x63}, {0x07, 0x08, 0x70, 0x08, 0x07}, /* X Y */
    {0x61, 0x51, 0x49, 0x45, 0x43}, {0x00, 0x7f, 0x41, 0x41, 0x00}, /* Z [ */
    {0x02, 0x04, 0x08, 0x10, 0x20}, {0x00, 0x41, 0x41, 0x7f, 0x00}, /* \ ] */
    {0x04, 0x02, 0x01, 0x02, 0x04}, {0x40, 0x40, 0x40, 0x40, 0x40}, /* ^ _ */
    {0x00, 0x01, 0x02, 0x04, 0x00}, {0x20, 0x54, 0x54, 0x54, 0x78}, /* ` a */
    {0x7f, 0x48, 0x44, 0x44, 0x38}, {0x38, 0x44, 0x44, 0x44, 0x20}, /* b c */
    {0x38, 0x44, 0x44, 0x48, 0x7f}, {0x38, 0x54, 0x54, 0x54, 0x18}, /* d e */
    {0x08, 0x7e, 0x09, 0x01, 0x02}, {0x0e, 0x51, 0x51, 0x51, 0x3f}, /* f g */
    {0x7f, 0x08, 0x04, 0x04, 0x78}, {0x00, 0x44, 0x7d, 0x40, 0x00}, /* h i */
    {0x20, 0x40, 0x44, 0x3d, 0x00}, {0x7f, 0x10, 0x28, 0x44, 0x00}, /* j k */
    {0x00, 0x41, 0x7f, 0x40, 0x00}, {0x7c, 0x04, 0x18, 0x04, 0x78}, /* l m */
    {0x7c, 0x08, 0x04, 0x04, 0x78}, {0x38, 0x44, 0x44, 0x44, 0x38}, /* n o */
    {0x7f, 0x11, 0x11, 0x11, 0x0e}, {0x0e, 0x11, 0x11, 0x11, 0x7f}, /* p q */
    {0x7c, 0x08, 0x04, 0x04, 0x08}, {0x48, 0x54, 0x54, 0x54, 0x20}, /* r s */
    {0x04, 0x3f, 0x44, 0x40, 0x20}, {0x3c, 0x40, 0x40, 0x20, 0x7c}, /* t u */
    {0x1c, 0x20, 0x40, 0x20, 0x1c}, {0x3c, 0x40, 0x30, 0x40, 0x3c}, /* v w */
    {0x44, 0x28, 0x10, 0x28, 0x44}, {0x0f, 0x50, 0x50, 0x50, 0x3f}, /* x y */
    {0x44, 0x64, 0x54, 0x4c, 0x44}, {0x00, 0x08, 0x36, 0x41, 0x00}, /* z { */
    {0x00, 0x00, 0x7f, 0x00, 0x00}, {0x00, 0x41, 0x36, 0x08, 0x00}, /* | } */
    {0x08, 0x04, 0x08, 0x10, 0x08},                                 /* ~ */
};

static const char DESCENDERS[] = "gpqy";

/* ---------------------------------------------------------------- canvas */

typedef struct rgb {
    uint8_t r, g, b;
} rgb;

static const rgb WHITE = {255, 255, 255}, BLACK = {0, 0, 0}, GRID = {228, 228, 228},
                 LEGEND_EDGE = {170, 170, 170};
/* matplotlib's tab10: ten colours told apart also by most colour-blind readers */
static const rgb PALETTE[10] = {
    {31, 119, 180}, {255, 127, 14}, {44, 160, 44},   {214, 39, 40},  {148, 103, 189},
    {140, 86, 75},  {227, 119, 194}, {127, 127, 127}, {188, 189, 34}, {23, 190, 207},
};

typedef struct canvas {
    float *px;
    int w, h;
    int cx0, cy0, cx1, cy1; /* clip rectangle, inclusive */
} canvas;

static void put(canvas *c, int x, int y, rgb col)
{
    if (x < c->cx0 || x > c->cx1 || y < c->cy0 || y > c->cy1) return;
    float *p = c->px + 3 * ((size_t)y * (size_t)c->w + (size_t)x);
    p[0] = col.r / 255.0f, p[1] = col.g / 255.0f, p[2] = col.b / 255.0f;
}

static void fill(canvas *c, int x0, int y0, int x1, int y1, rgb col)
{
    for (int y = y0; y <= y1; y++)
        for (int x = x0; x <= x1; x++) put(c, x, y, col);
}

static void unclip(canvas *c)
{
    c->cx0 = 0, c->cy0 = 0, c->cx1 = c->w - 1, c->cy1 = c->h - 1;
}

/* Bresenham from (x0,y0) to (x1,y1) with a square brush of side t. */
static void line(canvas *c, int x0, int y0, int x1, int y1, int t, rgb col)
{
    int dx = abs(x1 - x0), dy = -abs(y1 - y0), sx = x0 < x1 ? 1 : -1, sy = y0 < y1 ? 1 : -1;
    int e = dx + dy, lo = -(t - 1) / 2, hi = t / 2;
    for (;;) {
        fill(c, x0 + lo, y0 + lo, x0 + hi, y0 + hi, col);
        if (x0 == x1 && y0 == y1) break;
        int e2 = 2 * e;
        if (e2 >= dy) e += dy, x0 += sx;
        if (e2 <= dx) e += dx, y0 += sy;
    }
}

static int text_width(const char *s, int scale)
{
    int n = (int)strlen(s);
    return n ? n * 6 * scale - scale : 0;
}

/* Text with its top-left corner at (x, y); characters outside 32..126 print as '?'. */
static void text(canvas *c, int x, int y, const char *s, int scale, rgb col)
{
    for (; *s; s++, x += 6 * scale) {
        unsigned ch = (unsigned char)*s;
        if (ch < 32 || ch > 126) ch = '?';
        const uint8_t *g = font5x7[ch - 32];
        int y0 = y + (strchr(DESCENDERS, (int)ch) ? 2 * scale : 0);
        for (int gx = 0; gx < 5; gx++)
            for (int gy = 0; gy < 7; gy++)
                if (g[gx] >> gy & 1)
                    fill(c, x + gx * scale, y0 + gy * scale, x + gx * scale + scale - 1,
                         y0 + gy * scale + scale - 1, col);
    }
}

/* ---------------------------------------------------------------- axes and ticks */

#define MAX_TICKS 16

typedef struct axis {
    double lo, hi;  /* range (on a log axis: positive, decades) */
    int log;
    int nticks;
    double tick[MAX_TICKS];
    char label[MAX_TICKS][24];
    int minor;      /* log axis: 2..9 minor ticks drawn */
} axis;

/* "%.*f", or "%.3g" with a compact exponent ("1e6", "2.5e-5") for very large or small values. */
static void format_value(char *out, size_t cap, double v, int decimals)
{
    double a = fabs(v);
    if (a != 0 && (a >= 1e6 || a < 1e-4 || decimals > 5)) {
        char buf[32], *p = buf, *q = out;
        snprintf(buf, sizeof buf, "%.3g", v);
        while (*p && q + 1 < out + cap) {
            if (*p == 'e') {
                *q++ = *p++;
                if (*p == '-') *q++ = *p++;
                else if (*p == '+') p++;
                while (*p == '0' && p[1]) p++;
                continue;
            }
            *q++ = *p++;
        }
        *q = 0;
        return;
    }
    snprintf(out, cap, "%.*f", decimals, v);
    if (strcmp(out, "-0") == 0 || (out[0] == '-' && strspn(out + 1, "0.") == strlen(out + 1)))
        memmove(out, out + 1, strlen(out)); /* no "-0.0" */
}

/* Ticks at multiples of 1, 2, 2.5 or 5 x 10^k: the smallest step giving at most four intervals
 * over [lo, hi] widened to the steps, so 3 to 5 ticks. An empty range is widened first. */
static void linear_axis(axis *a, double lo, double hi)
{
    if (!(lo <= hi)) lo = 0, hi = 1; /* no data */
    if (hi - lo <= 1e-12 * fmax(fabs(lo), fabs(hi))) {
        double d = lo == 0 ? 1 : fabs(lo) * 0.1;
        lo -= d, hi += d;
    }
    static const double mult[5] = {1, 2, 2.5, 5, 10};
    double p = pow(10, floor(log10((hi - lo) / 4))), step = p;
    int k = 0;
    double first = 0, last = 0;
    for (; k < 5; k++) {
        step = mult[k] * p;
        first = floor(lo / step + 1e-9), last = ceil(hi / step - 1e-9);
        if (last - first <= 4) break;
    }
    a->log = 0;
    a->lo = first * step, a->hi = last * step;
    a->nticks = (int)(last - first) + 1;
    int e = (int)floor(log10(step) + 1e-9);
    int decimals = e < 0 ? -e : 0;
    if (mult[k] == 2.5) decimals++;
    for (int i = 0; i < a->nticks; i++) {
        double v = (first + i) * step;
        if (fabs(v) < step * 1e-9) v = 0;
        a->tick[i] = v;
        format_value(a->label[i], sizeof a->label[i], v, decimals);
    }
}

/* Decades enclosing [lo, hi] (positive), a labelled tick every 1, 2, ... decades so there are at
 * most six; minor ticks at 2..9 when every decade is labelled. */
static void log_axis(axis *a, double lo, double hi)
{
    if (!(lo <= hi)) lo = 1, hi = 10; /* no positive data */
    int klo = (int)floor(log10(lo) + 1e-12), khi = (int)ceil(log10(hi) - 1e-12);
    if (khi <= klo) khi = klo + 1;
    int ds = (khi - klo + 4) / 5;
    klo = (int)floor((double)klo / ds) * ds;
    khi = (int)ceil((double)khi / ds) * ds;
    a->log = 1;
    a->lo = pow(10, klo), a->hi = pow(10, khi);
    a->nticks = 0;
    a->minor = ds == 1;
    for (int k = klo; k <= khi && a->nticks < MAX_TICKS; k += ds) {
        a->tick[a->nticks] = pow(10, k);
        if (k >= -3 && k <= 4)
            snprintf(a->label[a->nticks], sizeof a->label[0], "%.*f", k < 0 ? -k : 0, pow(10, k));
        else
            snprintf(a->label[a->nticks], sizeof a->label[0], "1e%d", k);
        a->nticks++;
    }
}

/* Position of v along the axis, 0 at lo and 1 at hi. */
static double axis_t(const axis *a, double v)
{
    if (a->log) return (log10(v) - log10(a->lo)) / (log10(a->hi) - log10(a->lo));
    return (v - a->lo) / (a->hi - a->lo);
}

static int label_width(const axis *a, int scale)
{
    int w = 0;
    for (int i = 0; i < a->nticks; i++) {
        int t = text_width(a->label[i], scale);
        if (t > w) w = t;
    }
    return w;
}

/* Whether y is plotted: finite, and positive on a log axis. */
static int plotted(double y, int log)
{
    return isfinite(y) && (!log || y > 0);
}

/* ---------------------------------------------------------------- the chart */

typedef struct frame {
    int x0, y0, x1, y1; /* the frame's lines: the plot area is inside */
} frame;

static int px_x(const frame *f, const axis *ax, double x)
{
    return f->x0 + (int)lround(axis_t(ax, x) * (f->x1 - f->x0));
}

static int px_y(const frame *f, const axis *ay, double y)
{
    return f->y1 - (int)lround(axis_t(ay, y) * (f->y1 - f->y0));
}

static void draw_series(canvas *c, const frame *f, const axis *ax, const axis *ay,
                        const double *x, const double *y, int n, int lw, rgb col)
{
    for (int i = 0; i < n; i++) {
        if (!plotted(y[i], ay->log)) continue;
        int xa = px_x(f, ax, x[i]), ya = px_y(f, ay, y[i]);
        int prev = i > 0 && plotted(y[i - 1], ay->log);
        int next = i + 1 < n && plotted(y[i + 1], ay->log);
        if (next)
            line(c, xa, ya, px_x(f, ax, x[i + 1]), px_y(f, ay, y[i + 1]), lw, col);
        else if (!prev) /* an isolated point: a dot */
            fill(c, xa - lw, ya - lw, xa + lw, ya + lw, col);
    }
}

static int check_args(const char *path, int width, int height, const double *x, int npoints,
                      const e3g_plot_series *series, int nseries, e3g_err *err)
{
    if (!path) return e3g_fail(err, "plot: no output path");
    if (width < 160 || height < 120 || width > 16384 || height > 16384)
        return e3g_fail(err, "%s: plot size %dx%d: expected 160..16384 x 120..16384", path,
                        width, height);
    if (npoints < 1 || !x) return e3g_fail(err, "%s: no points to plot", path);
    if (nseries < 0 || (nseries > 0 && !series))
        return e3g_fail(err, "%s: %d series: expected a list of 0 or more", path, nseries);
    for (int i = 0; i < npoints; i++)
        if (!isfinite(x[i]) || (i > 0 && !(x[i] > x[i - 1])))
            return e3g_fail(err, "%s: x[%d] = %g: expected finite, increasing values", path, i,
                            x[i]);
    for (int s = 0; s < nseries; s++)
        if (!series[s].y)
            return e3g_fail(err, "%s: series %d ('%s') has no values", path, s,
                            series[s].name ? series[s].name : "");
    return 0;
}

/* Range of the plotted values of the series on one side (lo > hi when there are none). */
static void data_range(const e3g_plot_series *series, int nseries, int npoints, int right,
                       int log, double *lo, double *hi)
{
    *lo = INFINITY, *hi = -INFINITY;
    for (int s = 0; s < nseries; s++) {
        if (!!series[s].right_axis != right) continue;
        for (int i = 0; i < npoints; i++) {
            double y = series[s].y[i];
            if (!plotted(y, log)) continue;
            if (y < *lo) *lo = y;
            if (y > *hi) *hi = y;
        }
    }
}

static void draw_legend(canvas *c, const frame *f, const e3g_plot_series *series, int nseries,
                        int scale, int lw)
{
    if (nseries == 0) return;
    int pad = 4 * scale, swatch = 14 * scale, row = 10 * scale, wmax = 0;
    char name[128];
    for (int s = 0; s < nseries; s++) {
        snprintf(name, sizeof name, "%s%s", series[s].name ? series[s].name : "",
                 series[s].right_axis ? " (right)" : "");
        int t = text_width(name, scale);
        if (t > wmax) wmax = t;
    }
    int bw = pad + swatch + pad + wmax + pad, bh = pad + nseries * row - 3 * scale + pad;
    int bx1 = f->x1 - 6 * scale, bx0 = bx1 - bw, by0 = f->y0 + 6 * scale, by1 = by0 + bh;
    fill(c, bx0, by0, bx1, by1, WHITE);
    line(c, bx0, by0, bx1, by0, 1, LEGEND_EDGE);
    line(c, bx0, by1, bx1, by1, 1, LEGEND_EDGE);
    line(c, bx0, by0, bx0, by1, 1, LEGEND_EDGE);
    line(c, bx1, by0, bx1, by1, 1, LEGEND_EDGE);
    for (int s = 0; s < nseries; s++) {
        int ty = by0 + pad + s * row, mid = ty + 3 * scale;
        line(c, bx0 + pad, mid, bx0 + pad + swatch, mid, lw, PALETTE[s % 10]);
        snprintf(name, sizeof name, "%s%s", series[s].name ? series[s].name : "",
                 series[s].right_axis ? " (right)" : "");
        text(c, bx0 + pad + swatch + pad, ty, name, scale, BLACK);
    }
}

int e3g_plot_write(const char *path, int width, int height, const char *title, const double *x,
                   int npoints, const e3g_plot_series *series, int nseries, int log_y,
                   e3g_err *err)
{
    if (check_args(path, width, height, x, npoints, series, nseries, err)) return -1;
    int has_right = 0;
    for (int s = 0; s < nseries; s++) has_right |= !!series[s].right_axis;

    axis ax, ay, ar;
    double lo, hi;
    linear_axis(&ax, x[0], x[npoints - 1]);
    data_range(series, nseries, npoints, 0, log_y, &lo, &hi);
    if (log_y) log_axis(&ay, lo, hi);
    else linear_axis(&ay, lo, hi);
    data_range(series, nseries, npoints, 1, 0, &lo, &hi);
    linear_axis(&ar, lo, hi);

    /* layout: text scale from the size, margins from the labels */
    int scale = (int)fmax(1, lround(fmin(width, height) / 320.0));
    int chh = 7 * scale, tick = 4 * scale, lw = scale + 1, fw = (scale + 1) / 2;
    int has_title = title && title[0], tscale = scale + 1;
    int top = (has_title ? 7 * tscale + 10 * scale : 0) + chh / 2 + 6 * scale;
    int left = 6 * scale + label_width(&ay, scale) + 3 * scale + tick;
    int last_half = text_width(ax.label[ax.nticks - 1], scale) / 2 + 4 * scale;
    int right = has_right ? tick + 3 * scale + label_width(&ar, scale) + 6 * scale : 10 * scale;
    if (right < last_half) right = last_half;
    int bottom = tick + 3 * scale + chh + 6 * scale;
    frame f = {left, top, width - 1 - right, height - 1 - bottom};
    if (f.x1 - f.x0 < 40 || f.y1 - f.y0 < 40)
        return e3g_fail(err, "%s: plot size %dx%d leaves no room for the plot area inside its "
                             "labels", path, width, height);

    canvas c = {e3g_malloc((size_t)width * (size_t)height * 3 * sizeof(float)), width, height,
                0, 0, 0, 0};
    unclip(&c);
    fill(&c, 0, 0, width - 1, height - 1, WHITE);

    /* grid lines at the x ticks and the left axis's ticks */
    for (int i = 0; i < ax.nticks; i++) {
        int px = px_x(&f, &ax, ax.tick[i]);
        line(&c, px, f.y0, px, f.y1, 1, GRID);
    }
    for (int i = 0; i < ay.nticks; i++) {
        int py = px_y(&f, &ay, ay.tick[i]);
        line(&c, f.x0, py, f.x1, py, 1, GRID);
    }

    /* curves, clipped to the inside of the frame */
    c.cx0 = f.x0 + 1, c.cy0 = f.y0 + 1, c.cx1 = f.x1 - 1, c.cy1 = f.y1 - 1;
    for (int s = 0; s < nseries; s++)
        draw_series(&c, &f, &ax, series[s].right_axis ? &ar : &ay, x, series[s].y, npoints, lw,
                    PALETTE[s % 10]);
    unclip(&c);

    /* frame, ticks, tick labels */
    for (int k = 0; k < fw; k++) {
        line(&c, f.x0 - k, f.y0 - k, f.x1 + k, f.y0 - k, 1, BLACK);
        line(&c, f.x0 - k, f.y1 + k, f.x1 + k, f.y1 + k, 1, BLACK);
        line(&c, f.x0 - k, f.y0 - k, f.x0 - k, f.y1 + k, 1, BLACK);
        line(&c, f.x1 + k, f.y0 - k, f.x1 + k, f.y1 + k, 1, BLACK);
    }
    for (int i = 0; i < ax.nticks; i++) {
        int px = px_x(&f, &ax, ax.tick[i]);
        line(&c, px, f.y1, px, f.y1 + tick, fw, BLACK);
        text(&c, px - text_width(ax.label[i], scale) / 2, f.y1 + tick + 3 * scale, ax.label[i],
             scale, BLACK);
    }
    for (int i = 0; i < ay.nticks; i++) {
        int py = px_y(&f, &ay, ay.tick[i]);
        line(&c, f.x0 - tick, py, f.x0, py, fw, BLACK);
        text(&c, f.x0 - tick - 3 * scale - text_width(ay.label[i], scale), py - chh / 2,
             ay.label[i], scale, BLACK);
        if (ay.log && ay.minor && i + 1 < ay.nticks)
            for (int m = 2; m <= 9; m++) {
                int pm = px_y(&f, &ay, ay.tick[i] * m);
                line(&c, f.x0 - tick / 2, pm, f.x0, pm, fw, BLACK);
            }
    }
    if (has_right)
        for (int i = 0; i < ar.nticks; i++) {
            int py = px_y(&f, &ar, ar.tick[i]);
            line(&c, f.x1, py, f.x1 + tick, py, fw, BLACK);
            text(&c, f.x1 + tick + 3 * scale, py - chh / 2, ar.label[i], scale, BLACK);
        }

    draw_legend(&c, &f, series, nseries, scale, lw);
    if (has_title)
        text(&c, (width - text_width(title, tscale)) / 2, 6 * scale, title, tscale, BLACK);

    int rc = e3g_image_write(path, c.px, width, height, 3, err);
    free(c.px);
    return rc;
}
