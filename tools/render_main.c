/* render_main.c — the `e3g-render` program: renders an Inria 3DGS PLY seen by one camera (JSON)
 * with the core splat rasterizer and writes a PNG, an EXR or an NPZ (see usage()). Thin: parse
 * arguments, load and check both inputs, one timed forward call, one atomic write. It is a viewer
 * of outputs, not a pipeline stage: it renders no turntables and poses nothing. */
#include "camera_json.h"
#include "cli.h"
#include "fsutil.h"
#include "gaussians_ply.h"
#include "image.h"
#include "log.h"
#include "npy.h"
#include "splat.h"
#include "threads.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#define RENDER_VERSION "e3g-render " E3G_VERSION " (render-1)"

/* 2^28 pixels (16384 x 16384): beyond this the buffers alone pass 8 GiB. */
#define MAX_PIXELS (1LL << 28)

typedef enum { OUT_PNG, OUT_EXR, OUT_NPZ } out_kind;

typedef struct render_args {
    const char *gaussians, *camera, *out, *background, *threads, *view;
} render_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-render --gaussians G.ply --camera C.json --out OUT\n"
          "                  [--view K|NAME] [--background R,G,B] [--threads N]\n"
          "       e3g-render --version | --help\n"
          "\n"
          "Renders the 3D Gaussians of G.ply (Inria 3DGS layout: x y z f_dc_0..2 [f_rest_*]\n"
          "opacity(logit) scale_0..2(log) rot_0..3(wxyz); binary little-endian or ASCII) seen by\n"
          "the camera of C.json ({\"width\",\"height\",\"fx\",\"fy\",\"cx\",\"cy\",\n"
          "\"world_to_camera\": 16 numbers row-major}, OpenCV axes: x right, y down, z forward;\n"
          "or \"camera_to_world\" instead) with the core splat rasterizer, and writes OUT:\n"
          "  OUT.png  8-bit; RGBA with straight (unassociated) alpha, or RGB over --background\n"
          "  OUT.exr  32-bit float; RGBA with premultiplied alpha (EXR's convention), or RGB over\n"
          "           --background\n"
          "  OUT.npz  rgb (H,W,3) and alpha (H,W), float32: rgb is the image over the background\n"
          "           (black, i.e. premultiplied colour, without --background)\n"
          "Options:\n"
          "  --view K|NAME       C.json holds several views (the views stage's cameras.json,\n"
          "                      {\"views\": [...]}, or a JSON array of cameras): render entry K\n"
          "                      (0-based) or the one whose \"file\" is NAME (e.g. 00_1.png)\n"
          "  --background R,G,B  composite over this colour (three numbers >= 0, usually 0..1)\n"
          "                      and write an opaque image\n"
          "  --threads N         worker threads (default: E3G_THREADS, else every CPU); the\n"
          "                      image is the same for any N\n"
          "Prints 'render: X ms' on stdout: the time of the one forward call (no warm-up, so it\n"
          "includes first-call workspace allocation; loading and writing are not counted).\n"
          "Exit status: 0 done, 1 bad input or failed write (nothing is written), 2 usage.\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-render", RENDER_VERSION, usage, 1};

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-render: %s\n", err->msg);
    return 1;
}

/* Returns -1 to continue, else an exit code (0 for --help / --version). */
static int parse_args(int argc, char **argv, render_args *a)
{
    memset(a, 0, sizeof *a);
    const e3g_cli_opt opts[] = {
        {"--gaussians", E3G_CLI_VALUE, .value = &a->gaussians},
        {"--camera", E3G_CLI_VALUE, .value = &a->camera},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--background", E3G_CLI_VALUE, .value = &a->background},
        {"--threads", E3G_CLI_VALUE, .value = &a->threads},
        {"--view", E3G_CLI_VALUE, .value = &a->view},
        {0},
    };
    int rc = e3g_cli_parse(argc, argv, opts, &cli);
    if (rc >= 0)
        return rc;
    if (!a->gaussians)
        return e3g_cli_usage_error(&cli, "missing --gaussians G.ply");
    if (!a->camera)
        return e3g_cli_usage_error(&cli, "missing --camera C.json");
    if (!a->out)
        return e3g_cli_usage_error(&cli, "missing --out OUT (.png, .exr or .npz)");
    return -1;
}

static int out_kind_of(const char *path, out_kind *k)
{
    const char *slash = strrchr(path, '/');
    const char *base = slash ? slash + 1 : path;
    const char *dot = strrchr(base, '.');
    if (!dot || dot == base) /* no extension, or a name that is only one (".png") */
        return -1;
    if (strcasecmp(dot, ".png") == 0)
        *k = OUT_PNG;
    else if (strcasecmp(dot, ".exr") == 0)
        *k = OUT_EXR;
    else if (strcasecmp(dot, ".npz") == 0)
        *k = OUT_NPZ;
    else
        return -1;
    return 0;
}

/* "r,g,b": three finite numbers >= 0. */
static int parse_background(const char *s, float bg[3])
{
    const char *p = s;
    for (int k = 0; k < 3; k++) {
        char *end;
        double v = strtod(p, &end);
        if (end == p || !isfinite(v) || v < 0)
            return -1;
        bg[k] = (float)v;
        p = end;
        if (k < 2 && *p++ != ',')
            return -1;
    }
    while (isspace((unsigned char)*p))
        p++;
    return *p ? -1 : 0;
}

/* ---- outputs ------------------------------------------------------------------------------ */

/* The image file's pixels. With a background: RGB as rendered. Without: RGBA, colour straight
 * (rgb / alpha: the render used a black background, so rgb is premultiplied) for PNG and
 * premultiplied for EXR. */
static float *image_pixels(const float *rgb, const float *alpha, int64_t npix, out_kind kind,
                           int opaque, int *channels)
{
    *channels = opaque ? 3 : 4;
    float *px = e3g_malloc((size_t)npix * (size_t)*channels * sizeof(float));
    for (int64_t i = 0; i < npix; i++) {
        float *o = px + i * *channels;
        const float *c = rgb + 3 * i;
        if (opaque) {
            o[0] = c[0], o[1] = c[1], o[2] = c[2];
            continue;
        }
        float a = alpha[i];
        float s = kind == OUT_PNG ? (a > 0 ? 1.0f / a : 0.0f) : 1.0f;
        o[0] = c[0] * s, o[1] = c[1] * s, o[2] = c[2] * s, o[3] = a;
    }
    return px;
}

static int write_npz(const char *path, const float *rgb, const float *alpha, int w, int h,
                     e3g_err *err)
{
    e3g_npz *z = e3g_npz_new();
    e3g_array a;
    e3g_array_init(&a, "rgb", E3G_F4, 3, (int64_t[]){h, w, 3});
    memcpy(a.data, rgb, (size_t)w * (size_t)h * 3 * sizeof(float));
    e3g_npz_take(z, &a);
    e3g_array_init(&a, "alpha", E3G_F4, 2, (int64_t[]){h, w});
    memcpy(a.data, alpha, (size_t)w * (size_t)h * sizeof(float));
    e3g_npz_take(z, &a);
    int rc = e3g_npz_save(z, path, 0, err);
    e3g_npz_free(z);
    return rc;
}

static int write_output(const char *path, out_kind kind, const float *rgb, const float *alpha,
                        const e3g_camera *cam, int opaque, e3g_err *err)
{
    if (e3g_mkdirs_for(path, err) != 0)
        return -1;
    if (kind == OUT_NPZ)
        return write_npz(path, rgb, alpha, cam->width, cam->height, err);
    int channels;
    int64_t npix = (int64_t)cam->width * cam->height;
    float *px = image_pixels(rgb, alpha, npix, kind, opaque, &channels);
    int rc = e3g_image_write(path, px, cam->width, cam->height, channels, err);
    free(px);
    return rc;
}

/* ---- main --------------------------------------------------------------------------------- */

/* Loads both inputs; on failure frees what it took. */
static int load_inputs(const render_args *a, e3g_gaussians **g, e3g_camera *cam, e3g_err *err)
{
    if ((a->view ? e3g_camera_load_json_view(a->camera, a->view, cam, err)
                 : e3g_camera_load_json(a->camera, cam, err)) != 0)
        return -1;
    if ((int64_t)cam->width * cam->height > MAX_PIXELS)
        return e3g_fail(err, "%s: image %dx%d has more than %lld pixels", a->camera, cam->width,
                        cam->height, (long long)MAX_PIXELS);
    return e3g_gaussians_load_ply(a->gaussians, g, err);
}

static int render(const render_args *a, out_kind kind, const float bg[3], int opaque)
{
    e3g_err err = {{0}};
    e3g_gaussians *g = NULL;
    e3g_camera cam;
    if (load_inputs(a, &g, &cam, &err) != 0)
        return runtime_error(&err);
    int64_t npix = (int64_t)cam.width * cam.height;
    float *rgb = e3g_malloc((size_t)npix * 3 * sizeof(float));
    float *alpha = e3g_malloc((size_t)npix * sizeof(float));
    e3g_splat_ws *ws = e3g_splat_ws_new();
    double t0 = e3g_now();
    int rc = e3g_splat_forward(ws, &cam, g, bg, rgb, alpha, NULL, &err);
    double ms = 1e3 * (e3g_now() - t0);
    if (rc != 0)
        e3g_failwrap(&err, "%s", a->gaussians);
    else
        rc = write_output(a->out, kind, rgb, alpha, &cam, opaque, &err);
    if (rc == 0) {
        printf("render: %.3f ms\n", ms);
        e3g_info("%s: %dx%d, %lld Gaussians, %d threads", a->out, cam.width, cam.height,
                 (long long)g->n, e3g_threads_get());
    }
    e3g_splat_ws_free(ws);
    free(rgb);
    free(alpha);
    e3g_gaussians_free(g);
    return rc == 0 ? 0 : runtime_error(&err);
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-render");
    render_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    out_kind kind;
    if (out_kind_of(a.out, &kind) != 0)
        return e3g_cli_usage_error(&cli,
                                   "--out '%s': unknown extension (expected .png, .exr or .npz)",
                                   a.out);
    float bg[3] = {0, 0, 0};
    if (a.background && parse_background(a.background, bg) != 0)
        return e3g_cli_usage_error(&cli, "--background '%s': expected three numbers >= 0 as R,G,B",
                                   a.background);
    int threads;
    if (a.threads) {
        if (e3g_cli_int(a.threads, 1, 1024, &threads) != 0)
            return e3g_cli_usage_error(&cli, "--threads '%s': expected a whole number in 1..1024",
                                       a.threads);
        e3g_threads_set(threads);
    }
    return render(&a, kind, bg, a.background != NULL);
}
