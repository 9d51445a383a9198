/* test_preview.c — unit tests of body/preview.c: the four PNG previews of the synthetic body,
 * framed and coloured by part, the same for any thread count. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "camera.h"
#include "image.h"
#include "preview.h"
#include "synth_body.h"
#include "testutil.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- body preview ------------------------------------------------------------------------- */

typedef struct silhouette {
    int x0, y0, x1, y1, count; /* bounding box (inclusive) and pixel count of non-white pixels */
    double blue_x, green_x;    /* mean x of the left-hand (blue) and right-hand (green) pixels */
    int blue, green;
} silhouette;

static silhouette measure(const float *px, int w, int h)
{
    silhouette s = {w, h, -1, -1, 0, 0, 0, 0, 0};
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            const float *p = px + 3 * (y * w + x);
            if (p[0] > 0.97f && p[1] > 0.97f && p[2] > 0.97f)
                continue;
            s.count++;
            s.x0 = x < s.x0 ? x : s.x0;
            s.y0 = y < s.y0 ? y : s.y0;
            s.x1 = x > s.x1 ? x : s.x1;
            s.y1 = y > s.y1 ? y : s.y1;
            if (p[2] > p[0] + 0.05f && p[2] > p[1]) {
                s.blue++;
                s.blue_x += x;
            } else if (p[1] > p[0] + 0.05f && p[1] > p[2]) {
                s.green++;
                s.green_x += x;
            }
        }
    if (s.blue)
        s.blue_x /= s.blue;
    if (s.green)
        s.green_x /= s.green;
    return s;
}

static silhouette check_preview_png(const char *dir, const char *name, int W, int H)
{
    char path[256];
    snprintf(path, sizeof path, "%s/%s.png", dir, name);
    float *px;
    int w, h, c;
    e3g_err err;
    assert_int_equal(e3g_image_read(path, &px, &w, &h, &c, &err), 0);
    assert_int_equal(w, W);
    assert_int_equal(h, H);
    assert_int_equal(c, 3);
    silhouette s = measure(px, w, h);
    free(px);
    print_message("%s: silhouette %d..%d x %d..%d, %.1f%% of pixels\n", name, s.x0, s.x1, s.y0,
                  s.y1, 100.0 * s.count / (w * h));
    /* framed: inside the image with a margin on every side, and substantial */
    assert_true(s.x0 > 0 && s.y0 > 0 && s.x1 < W - 1 && s.y1 < H - 1);
    assert_true(s.count * 20 > w * h);
    return s;
}

static int read_file(const char *path, char **data, long *n)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return -1;
    fseek(fp, 0, SEEK_END);
    *n = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    *data = malloc(*n ? *n : 1);
    long got = (long)fread(*data, 1, *n, fp);
    fclose(fp);
    return got == *n ? 0 : -1;
}

static void test_body_preview(void **state)
{
    (void)state;
    e3g_synth_opts o;
    e3g_synth_opts_default(&o);
    e3g_body *b = NULL;
    e3g_err err;
    assert_int_equal(e3g_synth_body_build(&o, &b, &err), 0);
    char dir[64], sub[2][128];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_preview"), 0);
    int saved = e3g_threads_get();
    for (int k = 0; k < 2; k++) {
        snprintf(sub[k], sizeof sub[k], "%s/t%d/preview", dir, k + 1);
        e3g_threads_set(k + 1);
        if (e3g_body_preview(b, sub[k], 160, &err) != 0)
            fail_msg("%s", err.msg);
    }
    e3g_threads_set(saved);
    const int H = 160, W = 120;
    const char *names[4] = {"tpose_front", "tpose_side", "posed_front", "posed_side"};
    silhouette s[4];
    for (int i = 0; i < 4; i++) {
        s[i] = check_preview_png(sub[0], names[i], W, H);
        /* byte-identical whatever the thread count */
        char p1[256], p2[256], *d1, *d2;
        long n1, n2;
        snprintf(p1, sizeof p1, "%s/%s.png", sub[0], names[i]);
        snprintf(p2, sizeof p2, "%s/%s.png", sub[1], names[i]);
        assert_int_equal(read_file(p1, &d1, &n1), 0);
        assert_int_equal(read_file(p2, &d2, &n2), 0);
        assert_int_equal(n1, n2);
        assert_memory_equal(d1, d2, n1);
        free(d1);
        free(d2);
    }
    /* T-pose from the front: about as wide as tall; the left hand (blue, the body's +x) is on
     * the image's right, the right hand (green) on its left. */
    double ar_t = (double)(s[0].x1 - s[0].x0 + 1) / (s[0].y1 - s[0].y0 + 1);
    assert_true(ar_t > 0.7 && ar_t < 1.4);
    assert_true(s[0].blue > 0 && s[0].green > 0);
    assert_true(s[0].blue_x > 0.75 * W && s[0].green_x < 0.25 * W);
    /* From the side the T-pose is narrow: arms point at the camera. */
    double ar_s = (double)(s[1].x1 - s[1].x0 + 1) / (s[1].y1 - s[1].y0 + 1);
    assert_true(ar_s < 0.6);
    /* Bent elbows bring the forearms forward: narrower from the front, deeper from the side. */
    double ar_pf = (double)(s[2].x1 - s[2].x0 + 1) / (s[2].y1 - s[2].y0 + 1);
    double ar_ps = (double)(s[3].x1 - s[3].x0 + 1) / (s[3].y1 - s[3].y0 + 1);
    print_message("aspect: tpose front %.2f side %.2f, posed front %.2f side %.2f\n", ar_t, ar_s,
                  ar_pf, ar_ps);
    assert_true(ar_pf < 0.9 * ar_t);
    assert_true(ar_ps > 1.1 * ar_s);
    /* a preview into an unusable directory fails with a message */
    char bad[192];
    snprintf(bad, sizeof bad, "%s/t1/preview/tpose_front.png/x", dir);
    assert_int_equal(e3g_body_preview(b, bad, 32, &err), -1);
    assert_true(strlen(err.msg) > 0);
    t_rmtree(dir);
    e3g_body_free(b);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_body_preview),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
