/* engine_scene.c — test-only helper of test_engine.sh (never installed):
 *   engine_scene make DIR  writes a small recognisable Gaussian scene (a ring of 720 Gaussians
 *       coloured by angle around a sphere of 300 and a flat white bar, 1,060 in all) as
 *       DIR/scene.ply (Inria PLY), DIR/scene.spz (our SPZ) and, when built with the .glb writer,
 *       DIR/scene_meshopt.glb, scene_quantized.glb, scene_draco.glb, a camera as DIR/camera.json
 *       (core/camera's JSON: 256 x 192, off-centre principal point, looking at the scene from
 *       above right), and our rasterizer's renders of that camera over the background
 *       0.15 0.15 0.2: DIR/ref_ply.png (the Gaussians as written), DIR/ref_spz.png (as our
 *       decoder reads the SPZ back, so an engine's SPZ image is compared with the same values)
 *       and DIR/ref_bg.png (the background alone: what an engine that draws nothing shows);
 *   engine_scene compare A.png B.png MIN_PSNR MAX_MEAN [A B MIN MAX ...]  prints, per pair, the
 *       PSNR (dB), the mean absolute difference (0..1 units, over RGB), the share of pixels off
 *       by more than 0.1 in a channel and "within" or "OUTSIDE" the tolerance, and exits 1 when
 *       any pair has PSNR < MIN_PSNR or mean > MAX_MEAN (or sizes differ). Several pairs in one
 *       run: the program's start (its image libraries) costs ~1 s here.
 * The scene is fixed (seeded), so its renders are the same on every run. */
#include "camera_json.h"
#ifdef E3G_HAVE_GLB
#include "glb.h"
#endif
#include "gaussians_ply.h"
#include "image.h"
#include "spz.h"
#include "splat.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const float background[3] = {0.15f, 0.15f, 0.2f};

static uint64_t rng_state = 12345;

static double urand(void) /* splitmix64, [0, 1) */
{
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return (double)((z ^ (z >> 31)) >> 11) * 0x1.0p-53;
}

static void hue(double h, float rgb[3])
{
    for (int k = 0; k < 3; k++) {
        double t = fmod(h + k / 3.0, 1.0);
        rgb[k] = (float)(0.5 + 0.45 * cos(2 * M_PI * t));
    }
}

static e3g_gaussians *make_scene(void)
{
    enum { RING = 720, BALL = 300, BAR = 40 };
    e3g_gaussians *g = e3g_gaussians_alloc(RING + BALL + BAR);
    for (int i = 0; i < RING; i++) { /* a ring of radius 1 in the x-z plane, tilted */
        double a = 2 * M_PI * i / RING, r = 1.0 + 0.05 * (urand() - 0.5);
        float *p = g->pos + 3 * i;
        p[0] = (float)(r * cos(a)), p[1] = (float)(0.3 * sin(a)), p[2] = (float)(r * sin(a));
        float ax[3] = {(float)(0.2 * (urand() - 0.5)), (float)a, 0};
        e3g_quat_from_axis_angle(ax, g->rot + 4 * i);
        g->scale[3 * i] = 0.04f, g->scale[3 * i + 1] = 0.015f, g->scale[3 * i + 2] = 0.01f;
        g->opacity[i] = 0.8f;
        hue((double)i / RING, g->rgb + 3 * i);
    }
    for (int i = RING; i < RING + BALL; i++) { /* a sphere of radius 0.35 at the centre */
        double u = 2 * urand() - 1, a = 2 * M_PI * urand(), s = sqrt(1 - u * u);
        float *p = g->pos + 3 * i;
        p[0] = (float)(0.35 * s * cos(a)), p[1] = (float)(0.35 * u), p[2] = (float)(0.35 * s * sin(a));
        float ax[3] = {(float)(urand() - 0.5), (float)(urand() - 0.5), (float)(urand() - 0.5)};
        e3g_quat_from_axis_angle(ax, g->rot + 4 * i);
        for (int k = 0; k < 3; k++)
            g->scale[3 * i + k] = (float)(0.03 + 0.03 * urand());
        g->opacity[i] = 0.9f;
        g->rgb[3 * i] = 0.9f, g->rgb[3 * i + 1] = (float)(0.3 + 0.4 * (u + 1) / 2);
        g->rgb[3 * i + 2] = 0.2f;
    }
    for (int i = RING + BALL; i < RING + BALL + BAR; i++) { /* a white bar above, along x */
        float *p = g->pos + 3 * i;
        p[0] = (float)(-0.8 + 1.6 * (i - RING - BALL) / (BAR - 1)), p[1] = 0.75f, p[2] = 0;
        g->scale[3 * i] = 0.03f, g->scale[3 * i + 1] = 0.03f, g->scale[3 * i + 2] = 0.03f;
        g->opacity[i] = 1.0f;
        g->rgb[3 * i] = g->rgb[3 * i + 1] = g->rgb[3 * i + 2] = 0.95f;
    }
    return g;
}

static int render(const e3g_camera *cam, const e3g_gaussians *g, const char *path, e3g_err *err)
{
    size_t np = (size_t)cam->width * (size_t)cam->height;
    float *rgb = e3g_malloc(np * 3 * sizeof(float));
    e3g_splat_ws *ws = e3g_splat_ws_new();
    int rc = e3g_splat_forward(ws, cam, g, background, rgb, NULL, NULL, err);
    if (rc == 0)
        rc = e3g_image_write(path, rgb, cam->width, cam->height, 3, err);
    e3g_splat_ws_free(ws);
    free(rgb);
    return rc;
}

static int cmd_make(const char *dir)
{
    char p[4096];
    e3g_err err;
    e3g_gaussians *g = make_scene(), *d = NULL;
    e3g_camera cam;
    e3g_camera_intrinsics_fov(&cam, 256, 192, 0.75);
    cam.cx = 120, cam.cy = 100; /* off-centre, so the engine's projection must honour it */
    const double eye[3] = {1.2, 1.4, 2.6}, target[3] = {0, 0.1, 0}, up[3] = {0, 1, 0};
    int rc = e3g_camera_look_at(&cam, eye, target, up, &err);
#define STEP(call) rc = rc ? rc : (call)
    snprintf(p, sizeof p, "%s/camera.json", dir);
    STEP(e3g_camera_save_json(p, &cam, E3G_CAMERA_W2C, &err));
    snprintf(p, sizeof p, "%s/scene.ply", dir);
    STEP(e3g_gaussians_save_ply(p, g, &err));
    snprintf(p, sizeof p, "%s/scene.spz", dir);
    STEP(e3g_spz_save(p, g, &err));
    STEP(e3g_spz_load(p, &d, &err));
#ifdef E3G_HAVE_GLB
    /* the .glb exports an engine can load: meshopt (default), quantized, draco */
    const e3g_glb_compression comps[3] = {E3G_GLB_MESHOPT, E3G_GLB_QUANTIZED, E3G_GLB_DRACO};
    for (int c = 0; c < 3; c++) {
        e3g_glb_options o;
        e3g_glb_options_default(&o);
        o.compression = comps[c];
        if (comps[c] == E3G_GLB_MESHOPT) /* e3g-export's [export] defaults (right-aligned grid) */
            o.position_bits = 10, o.rotation_bits = 6, o.scale_bits = 5, o.sh_bits = 5;
        snprintf(p, sizeof p, "%s/scene_%s.glb", dir, e3g_glb_compression_name(comps[c]));
        STEP(e3g_glb_save(p, g, &o, &err));
    }
#endif
    snprintf(p, sizeof p, "%s/ref_ply.png", dir);
    STEP(render(&cam, g, p, &err));
    snprintf(p, sizeof p, "%s/ref_spz.png", dir);
    STEP(render(&cam, d, p, &err));
    /* the background alone: what an engine that draws nothing shows */
    const size_t np = (size_t)cam.width * (size_t)cam.height;
    float *bg = e3g_malloc(np * 3 * sizeof(float));
    for (size_t i = 0; i < np * 3; i++) bg[i] = background[i % 3];
    snprintf(p, sizeof p, "%s/ref_bg.png", dir);
    STEP(e3g_image_write(p, bg, cam.width, cam.height, 3, &err));
    free(bg);
#undef STEP
    if (rc)
        fprintf(stderr, "engine_scene: %s\n", err.msg);
    else
        printf("engine_scene: %lld Gaussians\n", (long long)g->n);
    e3g_gaussians_free(g);
    e3g_gaussians_free(d);
    return rc ? 1 : 0;
}

static int cmd_compare(const char *a, const char *b, double min_psnr, double max_mean)
{
    float *pa = NULL, *pb = NULL;
    int wa, ha, ca, wb, hb, cb;
    e3g_err err;
    if (e3g_image_read(a, &pa, &wa, &ha, &ca, &err) != 0 ||
        e3g_image_read(b, &pb, &wb, &hb, &cb, &err) != 0) {
        fprintf(stderr, "engine_scene: %s\n", err.msg);
        free(pa);
        return 1;
    }
    int rc = 0;
    if (wa != wb || ha != hb || ca < 3 || cb < 3) {
        fprintf(stderr, "engine_scene: %s is %dx%dx%d, %s %dx%dx%d\n", a, wa, ha, ca, b, wb, hb,
                cb);
        rc = 1;
    } else {
        double se = 0, sa = 0;
        long off = 0, np = (long)wa * ha;
        for (long i = 0; i < np; i++) {
            int bad = 0;
            for (int k = 0; k < 3; k++) {
                double d = (double)pa[i * ca + k] - pb[i * cb + k];
                se += d * d, sa += fabs(d), bad |= fabs(d) > 0.1;
            }
            off += bad;
        }
        double mse = se / (3.0 * np), mean = sa / (3.0 * np);
        double psnr = mse > 0 ? 10 * log10(1.0 / mse) : INFINITY;
        rc = psnr < min_psnr || mean > max_mean;
        printf("compare %s %s: PSNR %.2f dB, mean |diff| %.4f, pixels off by > 0.1: %.2f%% (%s "
               "%g dB / %g)\n", a, b, psnr, mean, 100.0 * off / np, rc ? "OUTSIDE" : "within",
               min_psnr, max_mean);
    }
    free(pa);
    free(pb);
    return rc;
}

int main(int argc, char **argv)
{
    if (argc == 3 && strcmp(argv[1], "make") == 0)
        return cmd_make(argv[2]);
    if (argc >= 6 && (argc - 2) % 4 == 0 && strcmp(argv[1], "compare") == 0) {
        int rc = 0;
        for (int i = 2; i < argc; i += 4)
            rc |= cmd_compare(argv[i], argv[i + 1], atof(argv[i + 2]), atof(argv[i + 3]));
        return rc;
    }
    fprintf(stderr, "usage: engine_scene make DIR | compare A.png B.png MIN_PSNR MAX_MEAN [A B MIN MAX ...]\n");
    return 1;
}
