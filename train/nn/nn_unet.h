/* nn_unet.h — the two UV-feature decoders of E3Gen (geometry, appearance) and a diffusion UNet
 * in the guided-diffusion / SSDNeRF form (ResBlocks with timestep embedding and scale-shift GroupNorm,
 * self-attention at chosen resolutions, strided-conv downsampling, nearest + conv upsampling,
 * concatenated skips, zero-initialised output convolutions), built from nn.h ops.
 * Parameter names read like "unet.down.0.res.1.conv1.weight" (see unet.c for the scheme). */
#ifndef E3G_NN_UNET_H
#define E3G_NN_UNET_H

#include "nn.h"

typedef struct e3g_unet_config {
    int in_channels, out_channels;
    int base_channels;
    int nlevels;
    float mult[8];        /* channels at level l: (int)(mult[l] * base); fractions allowed */
    int num_res_blocks;
    int nattn;
    int attn_res[8];      /* feature resolutions (pixels) that get self-attention */
    int image_size;       /* input resolution the attention resolutions refer to */
    int heads;
    int groups;           /* GroupNorm groups (32 in guided-diffusion) */
    int scale_shift;      /* 1: GN(h) * (1 + scale) + shift from the embedding; 0: h + emb */
    int mid_attention;    /* attention in the middle block */
    int group;            /* optimiser group of the UNet's parameters */
} e3g_unet_config;

/* "small": 32 in/out, 64^2, base 64, mult 1 2 2, 2 blocks, attention at 16 and 8 and the middle,
 * 4 heads, 32 groups. "paper": 32 in/out, 256^2, base 128, mult 0.5 1 2 2 4 4, 2 blocks,
 * attention at 32, 16, 8, 4 heads, 32 groups. Both scale-shift. */
void e3g_unet_config_small(e3g_unet_config *c);
void e3g_unet_config_paper(e3g_unet_config *c);

typedef struct e3g_unet e3g_unet;

/* Adds the parameters to P under prefix (e.g. "unet"); checks the configuration (channel counts
 * divisible by groups and heads, image size divisible by 2^(levels-1)). */
e3g_unet *e3g_unet_create(e3g_nn_params *P, const char *prefix, const e3g_unet_config *c,
                          e3g_err *err);
void e3g_unet_free(e3g_unet *u);
const e3g_unet_config *e3g_unet_get_config(const e3g_unet *u);
/* x (N, in, S, S) with S = image_size, t (N,1,1,1) timesteps -> (N, out, S, S). */
e3g_nn_tensor *e3g_unet_forward(e3g_nn_graph *g, const e3g_unet *u, e3g_nn_tensor *x,
                                e3g_nn_tensor *t);

/* Decoders: conv3x3(in -> hidden) + norm + SiLU, then 1x1 heads.
 * geometry (D_g): hidden 64, heads opacity (1, sigmoid) and offset (3, linear, initialised near
 * zero: weights U(-1e-5, 1e-5) as the reference, bias 0); appearance (D_a): hidden 128, one head of 9
 * sigmoid channels (rgb, scale factor, rotation). */
typedef enum { E3G_DECODER_GEOMETRY, E3G_DECODER_APPEARANCE } e3g_decoder_kind;
typedef enum { E3G_DECODER_BATCHNORM, E3G_DECODER_GROUPNORM } e3g_decoder_norm;

typedef struct e3g_decoder e3g_decoder;

/* groups: for GROUPNORM (must divide hidden); ignored for BATCHNORM. */
e3g_decoder *e3g_decoder_create(e3g_nn_params *P, const char *prefix, e3g_decoder_kind kind,
                                int in_channels, e3g_decoder_norm norm, int groups, int group,
                                e3g_err *err);
void e3g_decoder_free(e3g_decoder *d);
/* x (N, in, H, W). Geometry: out[0] opacity (N,1,H,W), out[1] offset (N,3,H,W); appearance:
 * out[0] (N,9,H,W). training selects batch statistics for BatchNorm. Returns 0 or -1 (the graph
 * holds the message). */
int e3g_decoder_forward(e3g_nn_graph *g, const e3g_decoder *d, e3g_nn_tensor *x, int training,
                        e3g_nn_tensor *out[2]);

#endif
