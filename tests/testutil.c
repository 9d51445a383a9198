/* testutil.c — the unit tests' shared helpers (see testutil.h): temp folders, recursive delete,
 * a scratch folder per test program, path joining, fixture scripts through $E3G_PYTHON, a
 * program's first output line, and a splitmix64 generator. Test code only: it reports failures
 * on stderr and leaves the assertion to the caller. */
#include "testutil.h"

#include <dirent.h>
#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>

int t_tmpdir(char *dir, size_t n, const char *tag)
{
    int len = snprintf(dir, n, "/tmp/e3g_%s_XXXXXX", tag);
    if (len < 0 || (size_t)len >= n || !mkdtemp(dir)) {
        fprintf(stderr, "t_tmpdir: cannot create /tmp/e3g_%s_XXXXXX (capacity %zu)\n", tag, n);
        if (n)
            dir[0] = '\0';
        return -1;
    }
    return 0;
}

static int rm_entry(const char *p, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb, (void)flag, (void)ftw;
    return remove(p);
}

int t_rmtree(const char *dir)
{
    if (!dir || !dir[0])
        return 0;
    return nftw(dir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
}

static char g_scratch[64];

int t_scratch_setup(void **state)
{
    (void)state;
    return t_tmpdir(g_scratch, sizeof g_scratch, "scratch");
}

int t_scratch_teardown(void **state)
{
    (void)state;
    int rc = t_rmtree(g_scratch);
    g_scratch[0] = '\0';
    return rc;
}

const char *t_scratch(void) { return g_scratch; }

const char *t_path(const char *dir, const char *name)
{
    static char buf[8][1024];
    static int k;
    k = (k + 1) % 8;
    snprintf(buf[k], sizeof buf[k], "%s/%s", dir, name);
    return buf[k];
}

int t_run_fixture_args(const char *script_rel, const char *args)
{
    const char *src = getenv("E3G_SOURCE_ROOT"), *py = getenv("E3G_PYTHON");
    if (!src || !py) {
        fprintf(stderr, "E3G_SOURCE_ROOT and E3G_PYTHON must be set (meson test does)\n");
        return -1;
    }
    char cmd[4096];
    int len = snprintf(cmd, sizeof cmd, "'%s' '%s/%s' %s", py, src, script_rel, args);
    if (len < 0 || (size_t)len >= sizeof cmd) {
        fprintf(stderr, "fixture command too long: %s %s\n", script_rel, args);
        return -1;
    }
    int st = system(cmd);
    if (st == -1 || !WIFEXITED(st) || WEXITSTATUS(st) != 0) {
        fprintf(stderr, "fixture script failed: %s\n", cmd);
        return -1;
    }
    return 0;
}

int t_program_line(const char *prog_rel, const char *args, char *line, size_t n)
{
    const char *build = getenv("E3G_BUILD_ROOT");
    if (!build) {
        fprintf(stderr, "E3G_BUILD_ROOT must be set (meson test does)\n");
        return -1;
    }
    char cmd[4096];
    int len = snprintf(cmd, sizeof cmd, "'%s/%s' %s", build, prog_rel, args);
    if (len < 0 || (size_t)len >= sizeof cmd) {
        fprintf(stderr, "program command too long: %s %s\n", prog_rel, args);
        return -1;
    }
    FILE *p = popen(cmd, "r");
    if (!p) {
        fprintf(stderr, "cannot run: %s\n", cmd);
        return -1;
    }
    int got = fgets(line, (int)n, p) != NULL;
    int st = pclose(p);
    if (!got || st == -1 || !WIFEXITED(st) || WEXITSTATUS(st) != 0) {
        fprintf(stderr, "%s: %s\n", cmd, got ? "failed" : "printed nothing");
        return -1;
    }
    return 0;
}

int t_run_fixture(const char *script_rel, const char *dir)
{
    char arg[1100];
    int len = snprintf(arg, sizeof arg, "'%s'", dir);
    if (len < 0 || (size_t)len >= sizeof arg) {
        fprintf(stderr, "fixture folder path too long: %s\n", dir);
        return -1;
    }
    return t_run_fixture_args(script_rel, arg);
}

void t_rng_seed(t_rng *r, uint64_t seed) { r->state = seed; }

double t_urand(t_rng *r)
{
    uint64_t z = (r->state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) / 9007199254740992.0;
}

double t_urange(t_rng *r, double a, double b) { return a + (b - a) * t_urand(r); }

void t_random_quat(t_rng *r, float q[4])
{
    for (int k = 0; k < 4; k++)
        q[k] = (float)t_urange(r, -1, 1);
}

double t_qnorm(const float q[4])
{
    return sqrt((double)q[0] * q[0] + (double)q[1] * q[1] + (double)q[2] * q[2] +
                (double)q[3] * q[3]);
}

int t_count_entries(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d)
        return -1;
    int n = 0;
    for (struct dirent *e; (e = readdir(d));)
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, ".."))
            n++;
    closedir(d);
    return n;
}

double t_dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

void t_cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
