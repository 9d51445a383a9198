/* spz_tool.c — test-only helper of test_spz_interop.sh (never installed):
 *   spz_tool random N SEED SH_DEGREE DIR  writes N random Gaussians (avatar-sized, with the edge
 *       cases of test_spz.c's generator) as DIR/random.ply (our Inria PLY writer),
 *       DIR/random.spz (our SPZ, version 2), DIR/random_v3.spz (version 3) and DIR/random.f32,
 *       the exact values for other readers: int32 n, int32 K (sh_rest per Gaussian), then
 *       float32 pos[3n] scale[3n] (linear) rot[4n] (w x y z) opacity[n] rgb[3n] sh_rest[Kn]
 *       (channel-major);
 *   spz_tool check REF.ply FILE.spz VERSION  decodes FILE.spz with our decoder (it may come from
 *       another encoder) and checks its header version, count and every value against REF.ply
 *       within the derived bounds (spz_bounds.c); prints the largest errors.
 * Exit status 0 on success, 1 on a failed check or bad input. */
#include "gaussians_ply.h"
#include "spz.h"
#include "spz_bounds.h"

#include "fsutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint64_t rng_state;

static double urand(void) /* splitmix64, [0, 1) */
{
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return (double)((z ^ (z >> 31)) >> 11) * 0x1.0p-53;
}

static double urange(double a, double b) { return a + (b - a) * urand(); }

static e3g_gaussians *random_set(int64_t n, int sh_degree)
{
    static const int dims[4] = {0, 3, 8, 15};
    int rest = 3 * dims[sh_degree];
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    g->sh_rest_count = rest;
    g->sh_rest = rest ? e3g_malloc((size_t)(n * rest) * sizeof(float)) : NULL;
    for (int64_t i = 0; i < n; i++) {
        double q[4], nq = 0;
        for (int k = 0; k < 3; k++) {
            g->pos[3 * i + k] = (float)urange(-1, 1);
            g->scale[3 * i + k] = (float)exp(urange(-7, -1));
            g->rgb[3 * i + k] = (float)urange(0, 1);
        }
        for (int k = 0; k < 4; k++)
            q[k] = urange(-1, 1), nq += q[k] * q[k];
        for (int k = 0; k < 4; k++)
            g->rot[4 * i + k] = (float)(q[k] / sqrt(nq));
        /* opacity inside (0, 1): the PLY stores a logit */
        g->opacity[i] = (float)urange(0.002, 0.998);
        for (int r = 0; r < rest; r++)
            g->sh_rest[i * rest + r] = (float)urange(-0.9, 0.9);
    }
    return g;
}

static int write_f32(const char *path, const e3g_gaussians *g, e3g_err *err)
{
    size_t n = (size_t)g->n, K = (size_t)g->sh_rest_count;
    size_t floats = n * (14 + K), bytes = 8 + 4 * floats;
    unsigned char *buf = e3g_malloc(bytes);
    int32_t head[2] = {(int32_t)n, (int32_t)K};
    memcpy(buf, head, 8);
    unsigned char *p = buf + 8;
    const struct {
        const float *a;
        size_t len;
    } parts[] = {{g->pos, 3 * n}, {g->scale, 3 * n}, {g->rot, 4 * n}, {g->opacity, n},
                 {g->rgb, 3 * n}, {g->sh_rest, K * n}};
    for (size_t k = 0; k < E3G_ARRAY_LEN(parts); k++) {
        if (parts[k].len)
            memcpy(p, parts[k].a, 4 * parts[k].len);
        p += 4 * parts[k].len;
    }
    int rc = e3g_write_file_atomic(path, buf, bytes, err);
    free(buf);
    return rc;
}

static int cmd_random(int argc, char **argv)
{
    if (argc != 6) {
        fprintf(stderr, "usage: spz_tool random N SEED SH_DEGREE DIR\n");
        return 1;
    }
    int64_t n = atoll(argv[2]);
    rng_state = strtoull(argv[3], NULL, 10);
    int deg = atoi(argv[4]);
    const char *dir = argv[5];
    if (n < 0 || deg < 0 || deg > 3) {
        fprintf(stderr, "spz_tool: bad N or SH_DEGREE\n");
        return 1;
    }
    e3g_gaussians *g = random_set(n, deg);
    char path[4096];
    e3g_err err;
    e3g_spz_opts v3 = {.version = 3};
    int rc = 0;
    snprintf(path, sizeof path, "%s/random.ply", dir);
    rc = rc ? rc : e3g_gaussians_save_ply(path, g, &err);
    snprintf(path, sizeof path, "%s/random.spz", dir);
    rc = rc ? rc : e3g_spz_save(path, g, &err);
    snprintf(path, sizeof path, "%s/random_v3.spz", dir);
    rc = rc ? rc : e3g_spz_save_opts(path, g, &v3, &err);
    snprintf(path, sizeof path, "%s/random.f32", dir);
    rc = rc ? rc : write_f32(path, g, &err);
    if (rc)
        fprintf(stderr, "spz_tool: %s\n", err.msg);
    e3g_gaussians_free(g);
    return rc ? 1 : 0;
}

static int cmd_check(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: spz_tool check REF.ply FILE.spz VERSION\n");
        return 1;
    }
    e3g_err err;
    e3g_gaussians *ref = NULL, *dec = NULL;
    char *data = NULL;
    size_t n;
    e3g_spz_info info;
    int rc = e3g_gaussians_load_ply(argv[2], &ref, &err);
    rc = rc ? rc : e3g_read_file(argv[3], &data, &n, &err);
    rc = rc ? rc : e3g_spz_decode_opts(data, n, argv[3], 0, &dec, &info, &err);
    free(data);
    if (rc) {
        fprintf(stderr, "spz_tool: %s\n", err.msg);
        e3g_gaussians_free(ref);
        return 1;
    }
    spz_errors e;
    spz_compare(ref, dec, info.version, info.fractional_bits, &e);
    printf("%s: version %d, %lld points, fractionalBits %d, SH degree %d; max errors pos %.3g, "
           "opacity %.3g, rgb %.3g, |dln scale| %.3g, rotation %.3g deg (mean %.3g), sh %.3g\n",
           argv[3], info.version, (long long)info.n, info.fractional_bits, info.sh_degree, e.pos,
           e.opacity, e.rgb, e.log_scale, e.rot_deg, e.rot_deg_mean, e.sh);
    int want = atoi(argv[4]);
    if (info.version != want) {
        fprintf(stderr, "spz_tool: %s is version %d (expected %d)\n", argv[3], info.version, want);
        rc = 1;
    }
    if (e.failures) {
        fprintf(stderr, "spz_tool: %s: %lld values out of bounds; first: %s\n", argv[3],
                (long long)e.failures, e.first);
        rc = 1;
    }
    e3g_gaussians_free(ref);
    e3g_gaussians_free(dec);
    return rc;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "random") == 0)
        return cmd_random(argc, argv);
    if (argc >= 2 && strcmp(argv[1], "check") == 0)
        return cmd_check(argc, argv);
    fprintf(stderr, "usage: spz_tool random N SEED SH_DEGREE DIR | check REF.ply FILE.spz "
                    "VERSION\n");
    return 1;
}
