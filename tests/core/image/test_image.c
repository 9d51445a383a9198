/* test_image.c — unit tests of core/image (image.h, the OpenImageIO bridge): PNG and EXR round
 * trips for every channel count, and errors naming the file. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "image.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static t_rng g_rng = {0x9E3779B97F4A7C15ull};

/* ---- image I/O ---------------------------------------------------------------------------- */

/* Writes px (w x h x ch) to dir/name, reads it back, checks the size and channel count, and
 * returns the pixels read (the caller frees them). */
static float *write_read(const char *dir, const char *name, const float *px, int w, int h, int ch)
{
    const char *path = t_path(dir, name);
    e3g_err err;
    if (e3g_image_write(path, px, w, h, ch, &err) != 0) fail_msg("%s", err.msg);
    float *back;
    int bw, bh, bc;
    if (e3g_image_read(path, &back, &bw, &bh, &bc, &err) != 0) fail_msg("%s", err.msg);
    assert_int_equal(bw, w);
    assert_int_equal(bh, h);
    assert_int_equal(bc, ch);
    return back;
}

static void check_png_roundtrip(const char *dir, int ch)
{
    enum { W = 17, H = 11 };
    float px[W * H * 4];
    for (int i = 0; i < W * H * ch; i++)
        px[i] = (float)t_urange(&g_rng, -0.1, 1.1);
    px[0] = NAN;
    char name[32];
    snprintf(name, sizeof name, "rt%d.png", ch);
    float *back = write_read(dir, name, px, W, H, ch);
    for (int i = 0; i < W * H * ch; i++) {
        double v = isnan(px[i]) ? 0 : fmin(fmax(px[i], 0), 1);
        double q = round(v * 255) / 255; /* the 8-bit value the file must hold */
        assert_true(fabs(back[i] - q) < 1e-6);
    }
    free(back);
}

static void check_exr_roundtrip(const char *dir, int ch)
{
    enum { W = 13, H = 7 };
    float px[W * H * 4];
    for (int i = 0; i < W * H * ch; i++)
        px[i] = (float)(t_urange(&g_rng, -2, 2) * pow(10, t_urange(&g_rng, -6, 6)));
    px[1] = 1e-30f;
    px[2] = -0.0f;
    char name[32];
    snprintf(name, sizeof name, "rt%d.exr", ch);
    float *back = write_read(dir, name, px, W, H, ch);
    assert_memory_equal(back, px, sizeof(float) * W * H * ch);
    free(back);
}

static void test_image_roundtrip(void **state)
{
    (void)state;
    char dir[64];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_image"), 0);
    for (int ch = 1; ch <= 4; ch++) {
        if (ch == 2)
            continue;
        check_png_roundtrip(dir, ch);
        check_exr_roundtrip(dir, ch);
    }
    /* no temporary file was left beside the six images */
    assert_int_equal(t_count_entries(dir), 6);
    t_rmtree(dir);
}

static void test_image_errors(void **state)
{
    (void)state;
    char dir[64], path[256];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_image"), 0);
    float px[4 * 4 * 3] = {0};
    e3g_err err;

    snprintf(path, sizeof path, "%s/missing/sub/x.png", dir);
    assert_int_equal(e3g_image_write(path, px, 4, 4, 3, &err), -1);
    assert_non_null(strstr(err.msg, path));

    snprintf(path, sizeof path, "%s/x.notaformat", dir);
    assert_int_equal(e3g_image_write(path, px, 4, 4, 3, &err), -1);
    assert_non_null(strstr(err.msg, path));

    snprintf(path, sizeof path, "%s/x.png", dir);
    assert_int_equal(e3g_image_write(path, px, 4, 4, 2, &err), -1);
    assert_non_null(strstr(err.msg, "channels"));
    assert_int_equal(t_count_entries(dir), 0); /* failures leave nothing behind */

    float *back = NULL;
    int w, h, c;
    snprintf(path, sizeof path, "%s/text.png", dir);
    FILE *fp = fopen(path, "w");
    assert_non_null(fp);
    fputs("this is not an image\n", fp);
    fclose(fp);
    assert_int_equal(e3g_image_read(path, &back, &w, &h, &c, &err), -1);
    assert_non_null(strstr(err.msg, path));
    snprintf(path, sizeof path, "%s/nothere.exr", dir);
    assert_int_equal(e3g_image_read(path, &back, &w, &h, &c, &err), -1);
    assert_non_null(strstr(err.msg, path));
    assert_null(back);
    t_rmtree(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_image_roundtrip),
        cmocka_unit_test(test_image_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
