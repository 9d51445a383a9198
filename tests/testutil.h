/* testutil.h — helpers shared by the cmocka unit tests only (never linked into the programs):
 * scratch folders under /tmp, path joining, running a Python fixture script and a seeded
 * splitmix64 generator whose state each test owns (with random quaternions drawn from it). */
#ifndef E3G_TESTUTIL_H
#define E3G_TESTUTIL_H

#include <stddef.h>
#include <stdint.h>

/* Creates a fresh folder /tmp/e3g_<tag>_XXXXXX (mkdtemp) and writes its path to dir (capacity n).
 * Returns 0, or -1 with a message on stderr (dir is then ""). */
int t_tmpdir(char *dir, size_t n, const char *tag);

/* cmocka group setup / teardown of one scratch folder per test program (t_tmpdir with tag
 * "scratch", removed by the teardown), and its path ("" outside the group). */
int t_scratch_setup(void **state);
int t_scratch_teardown(void **state);
const char *t_scratch(void);

/* Removes dir and everything below it (no symlinks followed). Does nothing for NULL or "".
 * Returns 0, or the failing nftw/remove status. */
int t_rmtree(const char *dir);

/* "<dir>/<name>" in one of 8 rotating static buffers: up to 8 results may be held at once. */
const char *t_path(const char *dir, const char *name);

/* Runs "$E3G_PYTHON $E3G_SOURCE_ROOT/<script_rel> '<dir>'". Returns 0, or -1 with a message on
 * stderr when either variable is unset or the script does not exit with status 0. */
int t_run_fixture(const char *script_rel, const char *dir);

/* As t_run_fixture, with args pasted into the command line as they are (the caller quotes). */
int t_run_fixture_args(const char *script_rel, const char *args);

/* Runs "$E3G_BUILD_ROOT/<prog_rel> <args>" and copies the first line of its standard output
 * (newline included) into line. Returns 0 when a line was read and the program exited with
 * status 0, else -1 with a message on stderr. */
int t_program_line(const char *prog_rel, const char *args, char *line, size_t n);

/* Entries of dir other than . and .., or -1 when it cannot be opened. */
int t_count_entries(const char *dir);

/* 3-vectors: dot product, and c = a x b. */
double t_dot3(const double a[3], const double b[3]);
void t_cross3(const double a[3], const double b[3], double c[3]);

/* splitmix64. Initialise with {seed} or t_rng_seed; the first draw advances the state first,
 * so a given seed yields the same sequence as the generators the tests carried before. */
typedef struct {
    uint64_t state;
} t_rng;

void t_rng_seed(t_rng *r, uint64_t seed);
double t_urand(t_rng *r);                       /* [0, 1), 53 bits */
double t_urange(t_rng *r, double a, double b); /* a + (b - a) * t_urand */

/* A quaternion with each component uniform in [-1, 1) (not normalised), and a quaternion's norm
 * in double. */
void t_random_quat(t_rng *r, float q[4]);
double t_qnorm(const float q[4]);

#endif
