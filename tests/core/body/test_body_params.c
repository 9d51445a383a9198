/* test_body_params.c — core/body/body_params.c, the JSON pose-parameter reader: every error
 * message (with the file's name and a suggestion for a misspelt key) and a good file's values. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body.h"
#include "body_fixture.h"

#include <stdio.h>
#include <string.h>

/* ------------------------------------------------------------------ JSON parameters */

static char *numbers(int n)
{
    static char buf[4096];
    size_t k = 0;
    buf[k++] = '[';
    for (int i = 0; i < n; i++)
        k += (size_t)snprintf(buf + k, sizeof buf - k, "%s0.01", i ? "," : "");
    snprintf(buf + k, sizeof buf - k, "]");
    return buf;
}

static void expect_param_error(const char *json, const char *want)
{
    const char *path = t_body_file("bad_params.json");
    t_write_text(path, json);
    e3g_pose_params p;
    e3g_err err = {{0}};
    assert_int_equal(e3g_pose_params_load_json(path, &p, &err), -1);
    if (!strstr(err.msg, want) || !strstr(err.msg, "bad_params.json"))
        fail_msg("for %s expected a message with \"%s\", got: %s", json, want, err.msg);
}

static void test_params_json(void **state)
{
    (void)state;
    char buf[8192];
    snprintf(buf, sizeof buf, "{\"body_pose\": %s}", numbers(60));
    expect_param_error(buf, "key 'body_pose': expected 63 numbers, got 60");
    expect_param_error("{\"body_pos\": []}", "unknown key 'body_pos' (did you mean 'body_pose'?)");
    expect_param_error("{\"zzzzzzzzzzzz\": 1}", "unknown key 'zzzzzzzzzzzz'");
    expect_param_error("{\"transl\": [1, \"a\", 2]}", "key 'transl': element 1: expected a number");
    expect_param_error("{\"transl\": 3}", "key 'transl': expected an array");
    snprintf(buf, sizeof buf, "{\"hand_pca\": 6, \"left_hand_pose\": %s}", numbers(45));
    expect_param_error(buf, "key 'left_hand_pose': expected 6 numbers, got 45");
    expect_param_error("{\"hand_pca\": 46}", "key 'hand_pca'");
    expect_param_error("{\"hand_pca\": 0}", "key 'hand_pca'");
    snprintf(buf, sizeof buf, "{\"betas\": %s}", numbers(301));
    expect_param_error(buf, "key 'betas': expected at most 300 numbers, got 301");
    expect_param_error("{\"flat_hand_mean\": 1}", "key 'flat_hand_mean'");
    expect_param_error("[1, 2]", "expected a JSON object");
    expect_param_error("{\"betas\": [1,", "invalid JSON");
    expect_param_error("{\"transl\": [1e999, 0, 0]}", "bad_params.json");

    const char *path = t_body_file("good_params.json");
    snprintf(buf, sizeof buf, "{\"betas\": [1, 2.5], \"hand_pca\": 3, \"right_hand_pose\": "
             "[0.5, -1, 2], \"flat_hand_mean\": true, \"jaw_pose\": [0.1, 0.2, 0.3]}");
    t_write_text(path, buf);
    e3g_pose_params p;
    e3g_err err;
    if (e3g_pose_params_load_json(path, &p, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(p.n_betas, 2);
    assert_true(p.betas[1] == 2.5 && p.betas[2] == 0);
    assert_int_equal(p.n_expression, 0);
    assert_int_equal(p.hand_pca, 3);
    assert_true(p.right_hand_pose[1] == -1 && p.left_hand_pose[0] == 0);
    assert_int_equal(p.flat_hand_mean, 1);
    assert_true(p.jaw_pose[2] == 0.3 && p.body_pose[62] == 0 && p.transl[0] == 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_params_json),
    };
    return cmocka_run_group_tests(tests, t_body_setup_dir, t_body_teardown);
}
