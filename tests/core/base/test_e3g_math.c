/* test_e3g_math.c — unit tests of core/base/e3g_math.h: e3g_splitmix64 against the reference
 * sequence and e3g_smoothstep. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "e3g_math.h"

static void test_math(void **state)
{
    (void)state;
    /* splitmix64 from state 0: the reference sequence (Vigna's splitmix64.c). */
    uint64_t s = 0;
    assert_true(e3g_splitmix64(&s) == 0xE220A8397B1DCDAFull);
    assert_true(e3g_splitmix64(&s) == 0x6E789E6AA1B965F4ull);
    assert_true(s == 2 * 0x9E3779B97F4A7C15ull);
    /* The unit draw: the first value's top 53 bits over 2^53, in [0, 1). */
    s = 0;
    assert_true(e3g_splitmix_unit(&s) == (double)(0xE220A8397B1DCDAFull >> 11) / 9007199254740992.0);
    assert_true(e3g_splitmix_unit(&s) < 1.0);
    assert_true(e3g_smoothstep(0, 1, -1) == 0.0);
    assert_true(e3g_smoothstep(0, 1, 2) == 1.0);
    assert_true(e3g_smoothstep(0, 1, 0.5) == 0.5);
    assert_true(e3g_smoothstep(1, 0, 0.25) == e3g_smoothstep(0, 1, 0.75)); /* falling step */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_math),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
