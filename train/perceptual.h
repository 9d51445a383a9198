/* perceptual.h — the perceptual loss of the reference (E3Gen per_loss.py): the VGG16 of
 * StyleGAN2-ADA's metrics (`vgg16.pt`, LPIPS mode) with weights from a user-supplied .npz (the
 * weights are licence-restricted and not shipped; the loader is tested on a small random fixture
 * of the same format). Runs on train/nn (forward and backward).
 *
 * Weights file (.npz), keys:
 *   conv{i}.weight (Co,Ci,3,3) <f4, conv{i}.bias (Co) <f4   i = 0..12: VGG16's 13 convolutions
 *                       (64 64 | 128 128 | 256 256 256 | 512 512 512 | 512 512 512), padding 1,
 *                       each followed by ReLU; 2x2 max pooling after convs 1, 3, 6, 9
 *   lin{k} (C_k) <f4    k = 0..4: the LPIPS channel weights of the taps after convs 1, 3, 6, 9,
 *                       12 (ReLU outputs; C = 64, 128, 256, 512, 512), >= 0
 *   mean (3) <f4, std (3) <f4   input normalisation: x' = (x / 255 - mean) / std
 * Channel counts other than VGG16's are accepted when consistent (tests use narrow ones); the
 * layer structure is fixed. Features per tap: f / (sqrt(sum_c f^2) + 1e-10) per pixel, times
 * sqrt(lin_c), divided by sqrt(H W): the squared distance of two images' feature vectors, summed
 * over all taps, is their LPIPS distance. */
#ifndef E3G_PERCEPTUAL_H
#define E3G_PERCEPTUAL_H

#include "e3g.h"
#include "nn.h"

typedef struct e3g_vgg e3g_vgg;

/* Loads and checks the file (keys, dtypes, shapes chained layer to layer, finite values); errors
 * name the file and the key. */
e3g_vgg *e3g_vgg_load(const char *path, e3g_err *err);
void e3g_vgg_free(e3g_vgg *v);

/* sum over items and taps of |phi(a) - phi(b)|^2 -> scalar tensor (the reference sums over the
 * batch). a, b (N,3,H,W) in 0..255 (the caller clamps to [0,1] and scales by 255); H, W divisible
 * by 16. Gradient flows to a (and to b if it needs one). */
e3g_nn_tensor *e3g_vgg_distance(e3g_nn_graph *g, const e3g_vgg *v, e3g_nn_tensor *a,
                                e3g_nn_tensor *b);

#endif
