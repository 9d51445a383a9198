/* test_log.c — unit tests of core/base/log.c: log lines and progress reports written to a
 * non-terminal (program prefix, levels, no redraws or escape codes, the final summary). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "log.h"
#include "testutil.h"
#include "threads.h"

#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static char tmpdir[256];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(tmpdir, sizeof tmpdir, "test_log");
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

/* ======================= log and progress ======================= */

/* Runs fn with stderr sent to a file; returns the file's content (malloc'd). */
static char *capture_stderr(void (*fn)(void))
{
    char path[512];
    tmp_path(path, sizeof path, "stderr.txt");
    fflush(stderr);
    int saved = dup(STDERR_FILENO);
    int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(saved >= 0 && fd >= 0);
    dup2(fd, STDERR_FILENO);
    close(fd);
    fn();
    fflush(stderr);
    dup2(saved, STDERR_FILENO);
    close(saved);
    char *text;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_read_file(path, &text, &n, &err), 0);
    return text;
}

static void progress_fn(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    e3g_progress_add(vctx, e - b);
}

static void log_and_progress(void)
{
    e3g_log_set_program("e3g-test");
    e3g_log_set_level(E3G_LOG_INFO);
    e3g_info("refining level %d ...", 1);
    e3g_debug("hidden debug line");
    e3g_warn("careful\n");
    e3g_threads_set(4);
    e3g_progress *p = e3g_progress_begin("items", 5000);
    e3g_parallel_for(5000, 7, progress_fn, p);
    e3g_progress_end(p);
    e3g_threads_set(0);
    e3g_log_set_level(E3G_LOG_WARN);
    e3g_info("hidden info line");
    e3g_error("bad %s", "thing");
    p = e3g_progress_begin("quiet", 10);
    e3g_progress_add(p, 10);
    e3g_progress_end(p);
    e3g_log_set_level(E3G_LOG_INFO);
}

/* A resumed count: 90 of 100 done before, 10 now; the rate counts the 10 only. */
static void resumed_progress(void)
{
    e3g_log_set_program("e3g-test");
    e3g_log_set_level(E3G_LOG_INFO);
    e3g_progress *p = e3g_progress_begin("resumed", 100);
    e3g_progress_resume(p, 90);
    struct timespec ts = {0, 300000000};
    nanosleep(&ts, NULL);
    e3g_progress_add(p, 10);
    e3g_progress_end(p);
}

static void test_progress_resumed_rate(void **state)
{
    (void)state;
    char *out = capture_stderr(resumed_progress);
    const char *l = strstr(out, "e3g-test: resumed: 100/100 done in ");
    assert_non_null(l);
    double dt = 0, rate = 0;
    assert_int_equal(sscanf(l, "e3g-test: resumed: 100/100 done in %lfs (%lf/s)", &dt, &rate), 2);
    /* rate x time is the 10 items of this run, not the 100 counted */
    assert_true(dt >= 0.25 && rate * dt > 5 && rate * dt < 20);
    free(out);
}

static void test_log_progress_plain(void **state)
{
    (void)state;
    char *out = capture_stderr(log_and_progress);
    assert_non_null(strstr(out, "e3g-test: refining level 1 ...\n"));
    assert_non_null(strstr(out, "e3g-test: warning: careful\n"));
    assert_non_null(strstr(out, "e3g-test: error: bad thing\n"));
    assert_null(strstr(out, "hidden"));
    assert_null(strstr(out, "quiet"));
    assert_null(strchr(out, '\r')); /* not a terminal: no redraws */
    assert_null(strstr(out, "\033["));
    const char *fin = strstr(out, "e3g-test: items: ");
    assert_non_null(fin);
    long long done, total;
    double secs, rate;
    char tail[8] = "";
    assert_int_equal(sscanf(fin, "e3g-test: items: %lld/%lld done in %lfs (%lf/s%7s", &done, &total,
                            &secs, &rate, tail), 5);
    assert_int_equal(done, 5000);
    assert_int_equal(total, 5000);
    assert_true(secs >= 0 && secs < 60);
    assert_string_equal(tail, ")");
    free(out);

    double t0 = e3g_now(), t1 = e3g_now();
    assert_true(t1 >= t0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_log_progress_plain),
        cmocka_unit_test(test_progress_resumed_rate),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
