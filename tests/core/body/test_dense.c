/* test_dense.c — core/body/dense.c without any refinement: the triangle frame of
 * e3g_dense_triangle_frame and its fallbacks (mirrored UVs, degenerate UVs, zero area). Anchors
 * and the dense.npz round trip need a refined body: tests/subdiv/test_dense_build.c. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "dense.h"
#include "log.h"

#include <math.h>

static void test_frame_fallbacks(void **state)
{
    (void)state;
    double p0[3] = {0, 0, 0}, p1[3] = {1, 0, 0}, p2[3] = {0, 1, 0}, fr[9];
    double t0[2] = {0, 0}, t1[2] = {1, 0}, t2[2] = {0, 1}, tz[2] = {0.5, 0.5};
    assert_int_equal(e3g_dense_triangle_frame(p0, p1, p2, t0, t1, t2, fr), 0);
    double want[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int i = 0; i < 9; i++) assert_true(fabs(fr[i] - want[i]) < 1e-15);
    /* mirrored UVs: tangent follows u (now along -x), the frame stays right-handed */
    double m1[2] = {-1, 0};
    assert_int_equal(e3g_dense_triangle_frame(p0, p1, p2, t0, m1, t2, fr), 0);
    assert_true(fabs(fr[0] + 1) < 1e-15 && fabs(fr[8] - 1) < 1e-15 && fabs(fr[4] + 1) < 1e-15);
    /* all UVs equal: tangent along the first edge */
    assert_int_equal(e3g_dense_triangle_frame(p0, p1, p2, tz, tz, tz, fr), 1);
    for (int i = 0; i < 9; i++) assert_true(fabs(fr[i] - want[i]) < 1e-15);
    /* zero-area triangle: identity */
    assert_int_equal(e3g_dense_triangle_frame(p0, p1, p1, t0, t1, t2, fr), 2);
}

int main(void)
{
    e3g_log_set_level(E3G_LOG_WARN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_frame_fallbacks),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
