/* model.c — train/model.npz (model.h). */
#include "model.h"

#include "hash.h"
#include "nn_optim.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int e3g_model_save(const char *path, const e3g_nn_params *am_params,
                   const e3g_nn_params *unet_params, int64_t iteration,
                   e3g_hash128 template_hash, e3g_hash128 fingerprint, e3g_err *err)
{
    e3g_npz *z = e3g_npz_new();
    e3g_nn_checkpoint_to_npz(z, am_params, NULL, NULL);
    if (unet_params)
        e3g_nn_checkpoint_to_npz(z, unet_params, NULL, NULL);
    int64_t one = 1, sixteen = 16;
    double it = (double)iteration;
    uint8_t th[16], fp[16];
    e3g_hash_pack(template_hash, th);
    e3g_hash_pack(fingerprint, fp);
    e3g_npz_add_f64(z, "model.iteration", E3G_I8, &it, 1, &one);
    e3g_npz_add_u8(z, "model.template_hash", th, 1, &sixteen);
    e3g_npz_add_u8(z, "model.fingerprint", fp, 1, &sixteen);
    int rc = e3g_npz_save(z, path, 0, err);
    e3g_npz_free(z);
    return rc;
}

e3g_model *e3g_model_load(const char *path, const e3g_fit_config *c, const e3g_body *body,
                          const e3g_dense *dense, const e3g_skin_volume *vol,
                          e3g_hash128 template_hash, e3g_hash128 fingerprint, e3g_err *err)
{
    e3g_npz *z = NULL;
    if (e3g_npz_load(path, &z, err) != 0)
        return NULL;
    e3g_model *m = e3g_calloc(1, sizeof *m);
    int64_t one = 1, sixteen = 16, *it = NULL;
    int32_t *th = NULL, *fp = NULL;
    if (e3g_npz_get_i64(z, "model.iteration", 1, &one, &it, err) != 0 ||
        e3g_npz_get_i32(z, "model.template_hash", 1, &sixteen, &th, err) != 0 ||
        e3g_npz_get_i32(z, "model.fingerprint", 1, &sixteen, &fp, err) != 0)
        goto fail;
    e3g_hash128 stored;
    const char *bad = e3g_hash_from_i32(th, &m->template_hash) != 0 ? "model.template_hash"
                      : e3g_hash_from_i32(fp, &stored) != 0         ? "model.fingerprint"
                                                                    : NULL;
    if (bad) {
        e3g_fail(err, "%s: key '%s': expected 16 byte values (0..255)", path, bad);
        goto fail;
    }
    m->iteration = it[0];
    if (!e3g_hash_eq(m->template_hash, template_hash)) {
        e3g_fail(err, "%s: key 'model.template_hash': made over other anchors than the ones "
                 "given (retrain, or pass the bake/anchors.npz it was trained on)", path);
        goto fail;
    }
    if (!e3g_hash_eq(stored, fingerprint)) {
        e3g_fail(err, "%s: key 'model.fingerprint': made with another [train] configuration, "
                 "seed or training subject list than the ones given (retrain with this "
                 "configuration, or give the config file and views it was trained with)", path);
        goto fail;
    }
    if (e3g_diffusion_schedule_init(&m->sched, c->diffusion_T, c->beta_start, c->beta_end) != 0) {
        e3g_fail(err, "[train] diffusion_T = %d, beta_start = %g, beta_end = %g: not a valid "
                 "schedule", c->diffusion_T, c->beta_start, c->beta_end);
        goto fail;
    }
    m->am = e3g_am_new(body, dense, vol, c->code_channels, c->code_size, c->code_size, c->seed,
                       err);
    if (!m->am || e3g_nn_checkpoint_from_npz(z, m->am->P, NULL, NULL, err) != 0)
        goto fail_wrap;
    if (c->prior) {
        m->unet_params = e3g_nn_params_create(c->seed);
        m->unet = e3g_unet_create(m->unet_params, "unet", &c->unet, err);
        e3g_nn_tensor *mean = m->unet && c->prior_center
                                  ? e3g_nn_buffer(m->unet_params, E3G_MODEL_CODE_MEAN, 1,
                                                  c->code_channels, c->code_size, c->code_size,
                                                  0.0f, err)
                                  : NULL;
        if (!m->unet || (c->prior_center && !mean) ||
            e3g_nn_checkpoint_from_npz(z, m->unet_params, NULL, NULL, err) != 0)
            goto fail_wrap;
        m->code_mean = mean ? mean->v : NULL;
    }
    free(it), free(th), free(fp);
    e3g_npz_free(z);
    return m;
fail_wrap:
    e3g_failwrap(err, "%s (does [train] match the run that wrote it?)", path);
fail:
    free(it), free(th), free(fp);
    e3g_npz_free(z);
    e3g_model_free(m);
    return NULL;
}

void e3g_model_free(e3g_model *m)
{
    if (!m)
        return;
    e3g_unet_free(m->unet);
    e3g_nn_params_free(m->unet_params);
    e3g_am_free(m->am);
    free(m);
}
