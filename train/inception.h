/* inception.h — the FID Inception-v3 (pytorch-fid's network, the one of pt_inception-2015-12-05:
 * torchvision's Inception-v3 with FIDInceptionA in Mixed_5b-d, FIDInceptionC in Mixed_6b-e,
 * FIDInceptionE_1 in Mixed_7b and FIDInceptionE_2 in Mixed_7c), forward only, for the pool3
 * features that FID and KID (fid.h) compare. The weights are not shipped (licence): the user
 * converts the .pth to an .npz (see the project notes) and configures its path.
 *
 * Weights file (.npz), keys the PyTorch state_dict names, float (<f4 as the .pth holds, <f8 or
 * <f2 accepted): for every BasicConv2d X (Conv2d_1a_3x3 ... Mixed_7c.branch_pool)
 *   X.conv.weight (Co,Ci,kh,kw), X.bn.weight, X.bn.bias, X.bn.running_mean, X.bn.running_var (Co)
 * and optionally X.bn.num_batches_tracked, fc.weight, fc.bias (ignored). Kernel sizes are the
 * architecture's; channel counts are read from the weight shapes and checked along the chain
 * (each conv's Ci is what feeds it), so a narrower network of the same layer structure (the test
 * fixture) loads with the same code. Any other key is an error (torchvision's ImageNet Inception,
 * with AuxLogits, is another network).
 *
 * Not done: the logits / Inception Score, the 64/192/768-dimensional blocks, gradients. */
#ifndef E3G_INCEPTION_H
#define E3G_INCEPTION_H

#include "e3g.h"

#include <stdint.h>

typedef struct e3g_inception e3g_inception;

/* Loads and checks the weights (keys, shapes chained conv to conv, finite values, running_var
 * >= 0) and folds each BatchNorm (eval, eps 0.001) into its convolution. Missing key / wrong
 * shape: an error naming the file, the key and the expected shape. */
e3g_inception *e3g_inception_load(const char *npz_path, e3g_err *err);
void e3g_inception_free(e3g_inception *net);

/* Feature size: the output channels of Mixed_7c (2048 for the real weights). */
int e3g_inception_dim(const e3g_inception *net);

/* n RGB images, each h x w x 3 floats in [0,1], pixel-interleaved row-major (the rasterizer's
 * layout), resized to 299x299 bilinear (as pytorch-fid: F.interpolate bilinear,
 * align_corners=False) and mapped to [-1,1] inside; feat receives n x dim doubles, the pool3
 * features (global average pool after Mixed_7c). Images run in parallel on the thread pool, one
 * image per work item, so the result does not depend on the thread count. Returns 0, or -1 with
 * err (no image, non-positive size). */
int e3g_inception_features(const e3g_inception *net, const float *images, int n, int h, int w,
                           double *feat, e3g_err *err);

#endif
