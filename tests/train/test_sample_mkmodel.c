/* test_sample_mkmodel.c — a test helper (not a test): writes a train/model.npz with the random
 * initial weights of the avatar model and the UNet of a config's [train] section, for the tests
 * of e3g-sample until e3g-train writes one. The UNet's zero-initialised layers (its output
 * convolution among them) get small random values, so that its predictions are not all zero and
 * the samples depend on the network.
 * usage: test_sample_mkmodel --config CFG --model BODY --dense DENSE --volume SKIN
 *                            --anchors ANCHORS --out MODEL.npz */
#include "e3g_math.h"
#include "fit.h"
#include "hash.h"
#include "model.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void perturb_zero_params(e3g_nn_params *P, uint64_t seed)
{
    for (int i = 0; i < e3g_nn_params_count(P); i++) {
        e3g_nn_tensor *t = e3g_nn_params_tensor(P, i);
        if (e3g_nn_params_group(P, i) < 0)
            continue;
        int64_t n = e3g_nn_numel(t), nz = 0;
        for (int64_t k = 0; k < n; k++)
            nz += t->v[k] != 0.0f;
        if (nz)
            continue;
        uint64_t s = seed ^ (uint64_t)i * 0x9E3779B97F4A7C15ull;
        for (int64_t k = 0; k < n; k++)
            t->v[k] = (float)(0.1 * (e3g_splitmix_unit(&s) - 0.5));
    }
}

int main(int argc, char **argv)
{
    const char *cfgp = NULL, *model = NULL, *dense = NULL, *volume = NULL, *anchors = NULL,
               *out = NULL;
    for (int i = 1; i + 1 < argc; i += 2) {
        const char **dst = !strcmp(argv[i], "--config")    ? &cfgp
                           : !strcmp(argv[i], "--model")   ? &model
                           : !strcmp(argv[i], "--dense")   ? &dense
                           : !strcmp(argv[i], "--volume")  ? &volume
                           : !strcmp(argv[i], "--anchors") ? &anchors
                           : !strcmp(argv[i], "--out")     ? &out
                                                           : NULL;
        if (!dst) {
            fprintf(stderr, "test_sample_mkmodel: unknown option %s\n", argv[i]);
            return 2;
        }
        *dst = argv[i + 1];
    }
    if (!cfgp || !model || !dense || !volume || !anchors || !out) {
        fprintf(stderr, "test_sample_mkmodel: every option is required\n");
        return 2;
    }
    e3g_err err = {{0}};
    e3g_config *cfg = NULL;
    e3g_fit_config fc;
    e3g_body *body = NULL;
    e3g_dense *dn = NULL;
    e3g_skin_volume *vol = NULL;
    e3g_am *am = NULL;
    e3g_nn_params *up = NULL;
    e3g_unet *u = NULL;
    e3g_hash128 th, fp = {0};
    int rc = 1;
    if (e3g_config_load(cfgp, &cfg, &err) || e3g_fit_config_from(cfg, &fc, &err) ||
        e3g_body_load(model, &body, &err) || e3g_dense_load(dense, &dn, &err) ||
        e3g_skin_volume_load(volume, &vol, &err) || e3g_hash_file(anchors, &th, &err))
        goto done;
    if (!(am = e3g_am_new(body, dn, vol, fc.code_channels, fc.code_size, fc.code_size, fc.seed,
                          &err)))
        goto done;
    if (fc.prior) {
        up = e3g_nn_params_create(fc.seed + 1);
        if (!(u = e3g_unet_create(up, "unet", &fc.unet, &err)))
            goto done;
        perturb_zero_params(up, fc.seed + 2);
    }
    if (e3g_model_save(out, am->P, up, 7, th, fp, &err) == 0)
        rc = 0;
done:
    if (rc)
        fprintf(stderr, "test_sample_mkmodel: %s\n", err.msg);
    e3g_unet_free(u);
    e3g_nn_params_free(up);
    e3g_am_free(am);
    e3g_skin_volume_free(vol);
    e3g_dense_free(dn);
    e3g_body_free(body);
    e3g_config_free(cfg);
    return rc;
}
