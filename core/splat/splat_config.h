/* splat_config.h — every constant of the splat rasterizer in one place, with the values of the
 * graphdeco-inria reference (its config.h and auxiliary.h / forward.cu literals). Both passes read
 * them from here, so forward and backward can never disagree on a threshold. */
#ifndef E3G_SPLAT_CONFIG_H
#define E3G_SPLAT_CONFIG_H

#define E3G_SPLAT_TILE 16              /* tile side in pixels (reference BLOCK_X = BLOCK_Y) */
#define E3G_SPLAT_NEAR 0.2f            /* Gaussians with camera z <= this are culled */
#define E3G_SPLAT_FOV_CLAMP 1.3f       /* EWA: x/z, y/z clamped to +-1.3 tan(fov/2) */
#define E3G_SPLAT_LOWPASS 0.3f         /* added to the 2D covariance diagonal (pixels^2) */
#define E3G_SPLAT_LAMBDA_FLOOR 0.1f    /* radius: lambda = mid + sqrt(max(0.1, mid^2 - det)) */
#define E3G_SPLAT_RADIUS_SIGMAS 3.0f   /* radius = ceil(3 sqrt(lambda_max)) */
#define E3G_SPLAT_ALPHA_MAX 0.99f      /* alpha = min(0.99, o exp(power)) */
#define E3G_SPLAT_ALPHA_MIN (1.0f / 255.0f) /* splats with alpha below this are skipped */
#define E3G_SPLAT_T_MIN 0.0001f        /* a pixel stops before its transmittance falls below this */

#endif
