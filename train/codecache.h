/* codecache.h — the code cache: every training subject's raw (pre-activation) UV features code
 * and its Adam state, kept in 16 bits in memory and on disk as the reference does
 * (SSDNeRF/E3Gen `cache_16bit`: the code in IEEE half precision, clamped to the half range; the
 * Adam moments exp_avg and exp_avg_sq in bfloat16), and loaded into float32 per batch.
 *
 * train/codes.npz (stored, not deflated: 16-bit data gain under 20% from deflate, for minutes
 * per checkpoint at the paper's scale; keys in this order), S subjects, code C x H x W:
 *   ids (S,32) |u1            subject ids, NUL-padded ASCII (1..31 characters, [A-Za-z0-9_.-])
 *   code (S,C,H,W) <f2        raw code, half precision, finite
 *   exp_avg (S,C,H,W) <u2     Adam first moment, bfloat16 bit patterns, finite
 *   exp_avg_sq (S,C,H,W) <u2  Adam second moment, bfloat16 bit patterns, finite and >= 0
 *   step (S) <i8              Adam steps taken per subject, >= 0
 * Loading checks exactly these keys and dtypes, the shapes (one S, C, H, W), the ranges, that the
 * ids are distinct, and — when the caller gives the expected ids and extents — that they match;
 * errors name the file and the key. Rounding: float -> half and float -> bfloat16 round to nearest even (the reference's
 * torch .half() / .bfloat16()); half values beyond +-65504 are clamped first. */
#ifndef E3G_CODECACHE_H
#define E3G_CODECACHE_H

#include "e3g.h"
#include "npy.h"

#include <stdint.h>

#define E3G_CODE_ID_MAX 32

typedef struct e3g_codecache {
    int s, c, h, w;
    char (*ids)[E3G_CODE_ID_MAX];   /* s ids */
    uint16_t *code;                 /* s x c x h x w, half */
    uint16_t *exp_avg;              /* bfloat16 */
    uint16_t *exp_avg_sq;           /* bfloat16 */
    int64_t *step;                  /* s */
} e3g_codecache;

/* Half and bfloat16 conversions (round to nearest even; half clamps to +-65504 first). */
uint16_t e3g_f32_to_f16(float x);
float e3g_f16_to_f32(uint16_t h);
uint16_t e3g_f32_to_bf16(float x);
float e3g_bf16_to_f32(uint16_t b);

/* A cache for the given ids with codes drawn U(-init, init) from a stream seeded by (seed,
 * subject index) alone (so a subject's initial code does not depend on the others), moments 0,
 * steps 0. The reference: init 1e-4. Errors: a bad id, duplicate ids, bad extents. */
e3g_codecache *e3g_codecache_new(int s, const char *const *ids, int c, int h, int w, float init,
                                 uint64_t seed, e3g_err *err);
void e3g_codecache_free(e3g_codecache *cc);
int64_t e3g_codecache_numel(const e3g_codecache *cc);   /* c * h * w */

/* Subject i's code and moments into float32 arrays (numel each; m, v may be NULL). */
void e3g_codecache_get(const e3g_codecache *cc, int i, float *code, float *m, float *v);
/* Stores them back (rounded to 16 bits as documented). */
void e3g_codecache_put(e3g_codecache *cc, int i, const float *code, const float *m,
                       const float *v);

/* One Adam step (PyTorch's formulation, bias-corrected, weight decay 0) on subject i's code in
 * float32 from its 16-bit state: get, update with grad (numel), increment step, put. The
 * reference builds a fresh Adam per iteration and restores this state, so lr may change freely.
 * Deterministic, parallel over elements. */
void e3g_codecache_adam_step(e3g_codecache *cc, int i, const float *grad, float lr, float beta1,
                             float beta2, float eps);

int e3g_codecache_check(const e3g_codecache *cc, const char *path, e3g_err *err);
int e3g_codecache_to_npz(const e3g_codecache *cc, e3g_npz **out, e3g_err *err);
/* Checks, then writes atomically (stored). */
int e3g_codecache_save(const e3g_codecache *cc, const char *path, e3g_err *err);
/* expect_ids (s of them) / extents: NULL / 0 to skip those checks. A mismatch names the first
 * differing id or extent. */
int e3g_codecache_load(const char *path, int expect_s, const char *const *expect_ids,
                       int expect_c, int expect_h, int expect_w, e3g_codecache **out,
                       e3g_err *err);

#endif
