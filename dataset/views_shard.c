/* views_shard.c — which identities a views process renders: the sorted sub-folders of the scans
 * folder, split round-robin into shards (identity i goes to shard i mod n). The shard comes from
 * --shard K/N or from an MPI launcher's or a Slurm array's environment, so `mpirun -n 8
 * e3g-views ...` splits the batch with no MPI library linked: the work is embarrassingly
 * parallel and needs no messages. Each identity's files depend only on that identity. */
#include "views.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int e3g_views_list_ids(const char *dir, char ***ids, int *n, e3g_err *err)
{
    return e3g_list_dirs(dir, 1, "list the identities", ids, n, err);
}

/* A whole decimal number >= 0, or -1. */
static long parse_count(const char *s, const char **end)
{
    if (*s < '0' || *s > '9')
        return -1;
    char *e;
    errno = 0;
    long v = strtol(s, &e, 10);
    if (errno || v > 1000000)
        return -1;
    *end = e;
    return v;
}

int e3g_views_shard_parse(const char *s, int *k, int *n, e3g_err *err)
{
    const char *p = s, *q;
    long kk = parse_count(p, &q);
    long nn = kk >= 0 && *q == '/' ? parse_count(q + 1, &q) : -1;
    if (kk < 0 || nn < 1 || *q != '\0' || kk >= nn)
        return e3g_fail(err, "--shard '%s': expected K/N with 0 <= K < N (e.g. 0/4)", s);
    *k = (int)kk;
    *n = (int)nn;
    return 0;
}

/* One rank/size pair of variables: 1 found, 0 absent, -1 malformed. */
static int env_pair(const char *rank_var, const char *size_var, long offset, int *k, int *n,
                    e3g_err *err)
{
    const char *r = getenv(rank_var), *s = getenv(size_var);
    if (!r || !s)
        return 0;
    const char *end;
    long kk = parse_count(r, &end);
    if (kk >= 0 && *end)
        kk = -1;
    long nn = parse_count(s, &end);
    if (nn >= 0 && *end)
        nn = -1;
    kk -= offset;
    if (kk < 0 || nn < 1 || kk >= nn)
        return e3g_fail(err, "environment: %s=%s, %s=%s: expected a rank from 0 to size - 1",
                        rank_var, r, size_var, s);
    *k = (int)kk;
    *n = (int)nn;
    return 1;
}

int e3g_views_shard_from_env(int *k, int *n, const char **source, e3g_err *err)
{
    static const char *const pairs[][2] = {
        {"OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"},
        {"PMI_RANK", "PMI_SIZE"},
        {"SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT"},
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(pairs); i++) {
        long offset = 0;
        const char *min = i == 2 ? getenv("SLURM_ARRAY_TASK_MIN") : NULL;
        if (min) {
            const char *end;
            offset = parse_count(min, &end);
            if (offset < 0 || *end)
                return e3g_fail(err, "environment: SLURM_ARRAY_TASK_MIN=%s: expected a number",
                                min);
        }
        int rc = env_pair(pairs[i][0], pairs[i][1], offset, k, n, err);
        if (rc != 0) {
            if (source)
                *source = pairs[i][0];
            return rc;
        }
    }
    return 0;
}
