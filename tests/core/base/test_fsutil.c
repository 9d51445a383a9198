/* test_fsutil.c — unit tests of core/base/fsutil.c: atomic writes leave no temp file, aborted
 * outputs vanish, binary round trips across the reader's growth steps, mkdirs and its errors,
 * e3g_rmtree (links not followed). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "testutil.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static char tmpdir[256];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(tmpdir, sizeof tmpdir, "test_fsutil");
}

static int group_teardown(void **state)
{
    (void)state;
    return t_rmtree(tmpdir);
}

static void tmp_path(char *buf, size_t cap, const char *name)
{
    snprintf(buf, cap, "%s/%s", tmpdir, name);
}

/* ======================= fsutil ======================= */

static int dir_entries(const char *dir)
{
    DIR *d = opendir(dir);
    int n = 0;
    for (struct dirent *e; d && (e = readdir(d));)
        n += strcmp(e->d_name, ".") && strcmp(e->d_name, "..");
    if (d)
        closedir(d);
    return n;
}

static void test_fsutil(void **state)
{
    (void)state;
    char dir[512], path[600], *text;
    size_t n;
    e3g_err err = {{0}};
    tmp_path(dir, sizeof dir, "fs/a/b");
    snprintf(path, sizeof path, "%s/out.txt", dir);
    assert_int_equal(e3g_write_file_atomic(path, "one", 3, &err), 0); /* creates fs/a/b */
    assert_int_equal(e3g_write_file_atomic(path, "second", 6, &err), 0);
    assert_int_equal(e3g_read_file(path, &text, &n, &err), 0);
    assert_int_equal(n, 6);
    assert_string_equal(text, "second");
    free(text);
    assert_int_equal(dir_entries(dir), 1); /* no temp file left beside it */

    e3g_out o;
    snprintf(path, sizeof path, "%s/aborted.txt", dir);
    assert_int_equal(e3g_out_open(&o, path, &err), 0);
    fputs("partial", o.fp);
    e3g_out_abort(&o);
    assert_false(e3g_file_exists(path));
    assert_int_equal(dir_entries(dir), 1);

    /* Binary round trip across the reader's growth steps (64 KiB start). */
    static const size_t sizes[] = {0, 1, 65535, 65536, 65537, 200001};
    for (size_t k = 0; k < E3G_ARRAY_LEN(sizes); k++) {
        size_t sz = sizes[k];
        unsigned char *data = malloc(sz + 1);
        for (size_t i = 0; i < sz; i++)
            data[i] = (unsigned char)(i * 131 + k);
        snprintf(path, sizeof path, "%s/bin%zu", dir, k);
        assert_int_equal(e3g_write_file_atomic(path, data, sz, &err), 0);
        assert_int_equal(e3g_read_file(path, &text, &n, &err), 0);
        assert_int_equal(n, sz);
        if (sz)
            assert_memory_equal(text, data, sz);
        assert_int_equal(text[n], '\0');
        free(text);
        free(data);
    }

    tmp_path(dir, sizeof dir, "fs/x/y/z/");
    assert_int_equal(e3g_mkdirs(dir, &err), 0);
    assert_int_equal(e3g_mkdirs(dir, &err), 0); /* idempotent */
    struct stat st;
    assert_int_equal(stat(dir, &st), 0);
    assert_true(S_ISDIR(st.st_mode));

    snprintf(path, sizeof path, "%s/file", dir);
    assert_int_equal(e3g_write_file_atomic(path, "x", 1, &err), 0);
    snprintf(path, sizeof path, "%s/file/sub", dir);
    assert_int_equal(e3g_mkdirs(path, &err), -1); /* a component is a file */
    assert_int_equal(e3g_read_file(path, &text, &n, &err), -1);
    assert_non_null(strstr(err.msg, path));
    assert_int_equal(e3g_read_file(dir, &text, &n, &err), -1); /* a directory is not a file */
    assert_non_null(strstr(err.msg, dir));
}

/* ======================= rmtree ======================= */

static void test_rmtree(void **state)
{
    (void)state;
    char dir[256];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "helpers"), 0);
    e3g_err err;
    const char *tree = t_path(dir, "tree");
    assert_int_equal(e3g_mkdirs(t_path(tree, "a/b"), &err), 0);
    assert_int_equal(e3g_write_file_atomic(t_path(tree, "a/b/f"), "x", 1, &err), 0);
    assert_int_equal(e3g_write_file_atomic(t_path(dir, "keep"), "k", 1, &err), 0);
    assert_int_equal(symlink(t_path(dir, "keep"), t_path(tree, "link")), 0);
    assert_int_equal(e3g_rmtree(tree, &err), 0);
    assert_int_equal(access(tree, F_OK), -1);
    assert_int_equal(access(t_path(dir, "keep"), F_OK), 0); /* the link's target stays */
    assert_int_equal(e3g_rmtree(tree, &err), 1);             /* nothing there */
    assert_int_equal(e3g_rmtree(t_path(dir, "keep"), &err), 0); /* a plain file */
    assert_int_equal(t_rmtree(dir), 0);
}

/* ======================= folder listing ======================= */

static void test_list_dirs(void **state)
{
    (void)state;
    char dir[256];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "listdirs"), 0);
    e3g_err err = {{0}};
    const char *made[] = {"s10", "s2", "a", ".hidden", "x.tmp.123"};
    for (int i = 0; i < 5; i++)
        assert_int_equal(e3g_mkdirs(t_path(dir, made[i]), &err), 0);
    assert_int_equal(e3g_write_file_atomic(t_path(dir, "file"), "f", 1, &err), 0); /* not a dir */
    char **v;
    int n;
    /* strcmp order, hidden names and plain files skipped; *.tmp.* only with skip_tmp. */
    assert_int_equal(e3g_list_dirs(dir, 0, "list", &v, &n, &err), 0);
    assert_int_equal(n, 4);
    const char *all[] = {"a", "s10", "s2", "x.tmp.123"};
    for (int i = 0; i < 4; i++)
        assert_string_equal(v[i], all[i]);
    e3g_free_names(v, n);
    assert_int_equal(e3g_list_dirs(dir, 1, "list", &v, &n, &err), 0);
    assert_int_equal(n, 3);
    assert_string_equal(v[2], "s2");
    e3g_free_names(v, n);
    /* The error names the folder and what was being done. */
    assert_int_equal(e3g_list_dirs(t_path(dir, "missing"), 0, "list the things", &v, &n, &err),
                     -1);
    assert_null(v);
    assert_int_equal(n, 0);
    assert_non_null(strstr(err.msg, "/missing: cannot list the things: "));
    assert_int_equal(t_rmtree(dir), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fsutil),
        cmocka_unit_test(test_rmtree),
        cmocka_unit_test(test_list_dirs),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
