/* test_plot.c — train/plot.h: a written chart reads back through core/image at its size on a
 * white background, shows pixels of each series' colour, draws a constant series as a
 * horizontal line where its value falls between the frame's edges (the axis range being the
 * ticks that enclose the data), tolerates gaps, log axes with non-positive values and right-axis
 * series, is the same file for the same input, and refuses zero points, bad sizes and
 * non-increasing x. The colours are the first entries of plot.c's palette (tab10). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "image.h"
#include "plot.h"
#include "testartifact.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const uint8_t colours[3][3] = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44}};

typedef struct img {
    float *px;
    int w, h, ch;
} img;

static img read_back(const char *path)
{
    img m;
    e3g_err err = {{0}};
    if (e3g_image_read(path, &m.px, &m.w, &m.h, &m.ch, &err)) fail_msg("%s", err.msg);
    assert_true(m.ch == 3 || m.ch == 4);
    return m;
}

static int is(const img *m, int x, int y, const uint8_t c[3])
{
    const float *p = m->px + ((size_t)y * m->w + x) * m->ch;
    for (int k = 0; k < 3; k++)
        if (lroundf(p[k] * 255) != c[k]) return 0;
    return 1;
}

static int count_colour(const img *m, const uint8_t c[3])
{
    int n = 0;
    for (int y = 0; y < m->h; y++)
        for (int x = 0; x < m->w; x++) n += is(m, x, y, c);
    return n;
}

/* The frame: rows and columns more than half black (the frame's lines and nothing else). */
static void find_frame(const img *m, int *top, int *bottom, int *left, int *right)
{
    static const uint8_t black[3] = {0, 0, 0};
    *top = *left = *bottom = *right = -1;
    for (int y = 0; y < m->h; y++) {
        int n = 0;
        for (int x = 0; x < m->w; x++) n += is(m, x, y, black);
        if (n > m->w / 2) {
            if (*top < 0) *top = y;
            *bottom = y;
        }
    }
    for (int x = 0; x < m->w; x++) {
        int n = 0;
        for (int y = 0; y < m->h; y++) n += is(m, x, y, black);
        if (n > m->h / 2) {
            if (*left < 0) *left = x;
            *right = x;
        }
    }
    assert_true(*top >= 0 && *bottom > *top + 40 && *left >= 0 && *right > *left + 40);
}

static void test_chart(void **state)
{
    (void)state;
    enum { N = 200 };
    double x[N], loss[N], flat[N], psnr[N];
    for (int i = 0; i < N; i++) {
        x[i] = i * 50;
        loss[i] = 10 * exp(-i / 40.0); /* 10 .. 0.07: left range 0..10 */
        flat[i] = 5;
        psnr[i] = 20 + 10 * (1 - exp(-i / 30.0));
    }
    loss[60] = NAN; /* a gap */
    e3g_plot_series s[3] = {{"loss", loss, 0}, {"constant 5", flat, 0}, {"PSNR", psnr, 1}};
    const char *path = t_path(t_scratch(), "chart.png");
    e3g_err err = {{0}};
    if (e3g_plot_write(path, 640, 400, "training loss", x, N, s, 3, 0, &err))
        fail_msg("%s", err.msg);
    img m = read_back(path);
    assert_int_equal(m.w, 640);
    assert_int_equal(m.h, 400);
    static const uint8_t white[3] = {255, 255, 255};
    assert_true(is(&m, 0, 0, white) && is(&m, m.w - 1, m.h - 1, white));
    for (int k = 0; k < 3; k++)
        if (count_colour(&m, colours[k]) < 100)
            fail_msg("series %d: only %d pixels of its colour", k, count_colour(&m, colours[k]));

    /* the constant 5 on the range 0..10 (the data's, already on ticks) is the frame's middle
     * row, give or take the line's width; in a column away from the legend */
    int top, bottom, left, right;
    find_frame(&m, &top, &bottom, &left, &right);
    int mid = (top + bottom) / 2, col = left + (right - left) / 3, lo = m.h, hi = -1;
    for (int y = top; y <= bottom; y++)
        if (is(&m, col, y, colours[1])) lo = y < lo ? y : lo, hi = y > hi ? y : hi;
    if (!(lo >= mid - 3 && hi <= mid + 3 && hi >= lo))
        fail_msg("constant line at rows %d..%d, frame %d..%d", lo, hi, top, bottom);
    /* every column across the plot has it (a horizontal line), except behind the legend */
    int cols = 0;
    for (int xx = left + 2; xx < right - 1; xx++) {
        int found = 0;
        for (int y = mid - 3; y <= mid + 3; y++) found |= is(&m, xx, y, colours[1]);
        cols += found;
    }
    assert_true(cols > (right - left) * 2 / 3);
    free(m.px);

    /* same input, same bytes */
    const char *again = t_path(t_scratch(), "again.png");
    assert_int_equal(e3g_plot_write(again, 640, 400, "training loss", x, N, s, 3, 0, &err), 0);
    assert_true(t_same_bytes(path, again));

    /* a large version for a look by eye (and a second scale of the font) */
    assert_int_equal(e3g_plot_write(t_path(t_scratch(), "large.png"), 1200, 700,
                                    "Loss and PSNR (log y)", x, N, s, 3, 1, &err), 0);
}

static void test_log_axis(void **state)
{
    (void)state;
    enum { N = 50 };
    double x[N], y[N], z[N];
    for (int i = 0; i < N; i++) {
        x[i] = i + 1;
        y[i] = i % 10 == 3 ? 0 : i % 10 == 7 ? -1 : 1e-3 * pow(10, i / 10.0); /* gaps */
        z[i] = -(double)i;                                  /* never positive */
    }
    e3g_plot_series s[2] = {{"decades", y, 0}, {"all negative", z, 0}};
    const char *path = t_path(t_scratch(), "log.png");
    e3g_err err = {{0}};
    if (e3g_plot_write(path, 400, 300, "log y", x, N, s, 2, 1, &err)) fail_msg("%s", err.msg);
    img m = read_back(path);
    assert_true(m.w == 400 && m.h == 300);
    assert_true(count_colour(&m, colours[0]) > 50);
    free(m.px);
    /* nothing positive at all, one point, no series, a NULL title */
    double one = 1;
    e3g_plot_series neg = {"neg", &(double){-1}, 0};
    assert_int_equal(e3g_plot_write(path, 400, 300, "", &one, 1, &neg, 1, 1, &err), 0);
    assert_int_equal(e3g_plot_write(path, 400, 300, NULL, x, N, NULL, 0, 0, &err), 0);
    double c1 = 3;
    e3g_plot_series dot = {"dot", &c1, 0};
    assert_int_equal(e3g_plot_write(path, 400, 300, "one", &one, 1, &dot, 1, 0, &err), 0);
    m = read_back(path);
    assert_true(count_colour(&m, colours[0]) > 4); /* a single point draws a dot */
    free(m.px);
}

static void test_errors(void **state)
{
    (void)state;
    double x[3] = {0, 1, 2}, y[3] = {1, 2, 3};
    e3g_plot_series s = {"y", y, 0};
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "bad.png");
    assert_int_equal(e3g_plot_write(path, 400, 300, "t", x, 0, &s, 1, 0, &err), -1);
    t_assert_msg2(&err, path, "no points");
    assert_int_equal(e3g_plot_write(path, 10, 300, "t", x, 3, &s, 1, 0, &err), -1);
    t_assert_msg2(&err, path, "size 10x300");
    double xd[3] = {0, 2, 1};
    assert_int_equal(e3g_plot_write(path, 400, 300, "t", xd, 3, &s, 1, 0, &err), -1);
    t_assert_msg2(&err, path, "x[2] = 1: expected finite, increasing");
    e3g_plot_series none = {"empty", NULL, 0};
    assert_int_equal(e3g_plot_write(path, 400, 300, "t", x, 3, &none, 1, 0, &err), -1);
    t_assert_msg2(&err, path, "('empty') has no values");
    assert_false(t_file_exists(path));
    /* an unwritable path is named */
    const char *deep = "/proc/nonexistent/plot.png";
    assert_int_equal(e3g_plot_write(deep, 400, 300, "t", x, 3, &s, 1, 0, &err), -1);
    t_assert_msg2(&err, deep, "");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_chart),
        cmocka_unit_test(test_log_axis),
        cmocka_unit_test(test_errors),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}
