/* test_views_shard.c — unit tests of dataset/views_shard.c: every identity owned by exactly one
 * shard, the K/N parser and its errors, and the shard taken from the MPI / Slurm environment. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "testutil.h"
#include "views.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

static void test_shards(void **state)
{
    (void)state;
    for (int total = 0; total <= 9; total++)
        for (int n = 1; n <= 5; n++) {
            int seen[9] = {0};
            for (int k = 0; k < n; k++)
                for (int i = 0; i < total; i++)
                    seen[i] += e3g_views_shard_owns(i, k, n);
            for (int i = 0; i < total; i++)
                assert_int_equal(seen[i], 1);
        }
    int k, n;
    e3g_err err;
    assert_int_equal(e3g_views_shard_parse("2/5", &k, &n, &err), 0);
    assert_true(k == 2 && n == 5);
    const char *bad[] = {"5/5", "1", "-1/3", "a/b", "1/0", "1/2x", ""};
    for (size_t i = 0; i < E3G_ARRAY_LEN(bad); i++)
        assert_int_equal(e3g_views_shard_parse(bad[i], &k, &n, &err), -1);
    assert_non_null(strstr(err.msg, "--shard"));

    const char *src = NULL;
    unsetenv("OMPI_COMM_WORLD_RANK");
    unsetenv("PMI_RANK");
    unsetenv("SLURM_ARRAY_TASK_ID");
    assert_int_equal(e3g_views_shard_from_env(&k, &n, &src, &err), 0);
    setenv("PMI_RANK", "3", 1);
    setenv("PMI_SIZE", "4", 1);
    assert_int_equal(e3g_views_shard_from_env(&k, &n, &src, &err), 1);
    assert_true(k == 3 && n == 4 && strcmp(src, "PMI_RANK") == 0);
    setenv("OMPI_COMM_WORLD_RANK", "1", 1); /* Open MPI first */
    setenv("OMPI_COMM_WORLD_SIZE", "2", 1);
    assert_int_equal(e3g_views_shard_from_env(&k, &n, &src, &err), 1);
    assert_true(k == 1 && n == 2);
    setenv("OMPI_COMM_WORLD_RANK", "2", 1);
    assert_int_equal(e3g_views_shard_from_env(&k, &n, &src, &err), -1);
    assert_non_null(strstr(err.msg, "OMPI_COMM_WORLD_RANK=2"));
    unsetenv("OMPI_COMM_WORLD_RANK");
    unsetenv("OMPI_COMM_WORLD_SIZE");
    unsetenv("PMI_RANK");
    unsetenv("PMI_SIZE");
    setenv("SLURM_ARRAY_TASK_ID", "11", 1); /* --array=10-13 */
    setenv("SLURM_ARRAY_TASK_MIN", "10", 1);
    setenv("SLURM_ARRAY_TASK_COUNT", "4", 1);
    assert_int_equal(e3g_views_shard_from_env(&k, &n, &src, &err), 1);
    assert_true(k == 1 && n == 4);
    unsetenv("SLURM_ARRAY_TASK_ID");
    unsetenv("SLURM_ARRAY_TASK_MIN");
    unsetenv("SLURM_ARRAY_TASK_COUNT");

    /* The identity list: sorted folders only, no hidden or temporary ones. */
    char dir[64], p[128];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_views"), 0);
    const char *names[] = {"b", "a10", "a2", ".hidden", "c.tmp.123"};
    for (int i = 0; i < 5; i++) {
        snprintf(p, sizeof p, "%s/%s", dir, names[i]);
        assert_int_equal(mkdir(p, 0777), 0);
    }
    snprintf(p, sizeof p, "%s/file.png", dir);
    fclose(fopen(p, "w"));
    char **ids = NULL;
    assert_int_equal(e3g_views_list_ids(dir, &ids, &n, &err), 0);
    assert_int_equal(n, 3);
    assert_string_equal(ids[0], "a10");
    assert_string_equal(ids[1], "a2");
    assert_string_equal(ids[2], "b");
    e3g_free_names(ids, n);
    t_rmtree(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_shards),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
