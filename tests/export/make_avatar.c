/* make_avatar.c — test helper (never installed): writes an avatar file (core/body/avatar.h) for
 * a dense template without training one, for the export tests. Usage:
 *   export_make_avatar --dense DENSE.npz --anchors ANCHORS.npz --seed S --out A.npz
 * Each Gaussian sits at its anchor plus an offset of up to 1 cm; opacity 0.4..1, colour a
 * seed-dependent tint with noise, scale factor -0.5..0.5, rotation -1..1 rad per axis; a 2 x 4 x 4
 * code in [-1, 1]; the template hash of ANCHORS.npz. The same seed gives the same file. */
#include "avatar.h"
#include "dense.h"
#include "hash.h"
#include "testutil.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int main(int argc, char **argv)
{
    const char *dense_path = NULL, *anchors = NULL, *out = NULL;
    long seed = 0;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--dense") == 0)
            dense_path = argv[i + 1];
        else if (strcmp(argv[i], "--anchors") == 0)
            anchors = argv[i + 1];
        else if (strcmp(argv[i], "--out") == 0)
            out = argv[i + 1];
        else if (strcmp(argv[i], "--seed") == 0)
            seed = strtol(argv[i + 1], NULL, 10);
    }
    if (!dense_path || !anchors || !out) {
        fprintf(stderr, "usage: export_make_avatar --dense D.npz --anchors A.npz --seed S "
                "--out A.npz\n");
        return 2;
    }
    e3g_err err = {{0}};
    e3g_dense *d = NULL;
    e3g_hash128 h;
    if (e3g_dense_load(dense_path, &d, &err) != 0 || e3g_hash_file(anchors, &h, &err) != 0) {
        fprintf(stderr, "export_make_avatar: %s\n", err.msg);
        e3g_dense_free(d);
        return 1;
    }
    e3g_avatar *a = e3g_avatar_alloc(2, 4, 4, d->nf);
    t_rng rng;
    t_rng_seed(&rng, (uint64_t)seed);
    for (int k = 0; k < 2 * 4 * 4; k++)
        a->code[k] = (float)t_urange(&rng, -1, 1);
    double tint[3] = {t_urange(&rng, 0.2, 0.8), t_urange(&rng, 0.2, 0.8), t_urange(&rng, 0.2, 0.8)};
    for (int64_t i = 0; i < a->n; i++) {
        a->opacity[i] = (float)t_urange(&rng, 0.4, 1.0);
        for (int k = 0; k < 3; k++) {
            a->position[3 * i + k] =
                (float)(d->anchor_position[3 * i + k] + t_urange(&rng, -0.01, 0.01));
            a->rgb[3 * i + k] = (float)(tint[k] + t_urange(&rng, -0.15, 0.15));
            a->scale_factor[3 * i + k] = (float)t_urange(&rng, -0.5, 0.5);
            a->rotation[3 * i + k] = (float)t_urange(&rng, -1.0, 1.0);
        }
    }
    a->template_hash = h;
    int rc = e3g_avatar_save(a, out, &err);
    if (rc != 0)
        fprintf(stderr, "export_make_avatar: %s\n", err.msg);
    e3g_avatar_free(a);
    e3g_dense_free(d);
    return rc ? 1 : 0;
}
