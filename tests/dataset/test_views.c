/* test_views.c — unit tests of the views stage library (dataset/views.c, with the contact sheet
 * it feeds): a textured quad against an independent ray-plane intersection + bilinear lookup
 * (unlit, Lambert, antialiased coverage), a marker triangle against core/camera.h projection,
 * the camera rig and cameras.json round trip, bad scans (corrupt OBJ, truncated PNG, missing
 * smplx.json) naming the file and leaving nothing behind, and thread-count determinism. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "contact_sheet.h"
#include "views.h"
#include "camera.h"
#include "camera_json.h"
#include "gaussians.h"
#include "image.h"
#include "mesh.h"
#include "splat.h"
#include "testutil.h"
#include "threads.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------------------------ */

static int exists(const char *path)
{
    return access(path, F_OK) == 0;
}

/* A 4x4 texture, every texel its own colour (row 0 = top = v near 1). */
static void checker_rgb(float rgb[4 * 4 * 3])
{
    for (int j = 0; j < 4; j++)
        for (int i = 0; i < 4; i++) {
            float *p = rgb + 3 * (j * 4 + i);
            p[0] = (float)(i + 1) / 5.0f;
            p[1] = (float)(j + 1) / 5.0f;
            p[2] = ((i + j) & 1) ? 0.9f : 0.1f;
        }
}

/* Independent bilinear lookup (clamped) of the 4x4 texture in OBJ convention. */
static void ref_sample(const float *rgb, double u, double v, double out[3])
{
    double x = u * 4 - 0.5, y = (1 - v) * 4 - 0.5;
    int x0 = (int)floor(x), y0 = (int)floor(y);
    double ax = x - x0, ay = y - y0;
    for (int c = 0; c < 3; c++) {
        double acc = 0;
        for (int dy = 0; dy <= 1; dy++)
            for (int dx = 0; dx <= 1; dx++) {
                int i = x0 + dx < 0 ? 0 : x0 + dx > 3 ? 3 : x0 + dx;
                int j = y0 + dy < 0 ? 0 : y0 + dy > 3 ? 3 : y0 + dy;
                acc += (dx ? ax : 1 - ax) * (dy ? ay : 1 - ay) * rgb[3 * (j * 4 + i) + c];
            }
        out[c] = acc;
    }
}

/* The unit quad [-0.5, 0.5]^2 in the z = 0 plane, facing +z, UV (x + 0.5, y + 0.5). */
static e3g_mesh *quad_mesh(void)
{
    e3g_mesh *m = e3g_mesh_alloc(4, 2, 4);
    const double v[12] = {-0.5, -0.5, 0, 0.5, -0.5, 0, 0.5, 0.5, 0, -0.5, 0.5, 0};
    const double uv[8] = {0, 0, 1, 0, 1, 1, 0, 1};
    const int32_t f[6] = {0, 1, 2, 0, 2, 3};
    memcpy(m->verts, v, sizeof v);
    memcpy(m->uv, uv, sizeof uv);
    memcpy(m->faces, f, sizeof f);
    if (!m->uv_faces)
        m->uv_faces = malloc(sizeof f);
    memcpy(m->uv_faces, f, sizeof f);
    return m;
}

/* Independent primary ray through image point (px, py): from the intrinsics and camera-to-world,
 * intersected with z = 0. Returns 1 with (x, y) on a hit of the plane in front. */
static int ray_plane(const e3g_camera *cam, double px, double py, double *x, double *y)
{
    double c2w[16];
    e3g_camera_c2w(cam, c2w);
    double dc[3] = {(px - cam->cx) / cam->fx, (py - cam->cy) / cam->fy, 1.0}, d[3];
    for (int r = 0; r < 3; r++)
        d[r] = c2w[4 * r] * dc[0] + c2w[4 * r + 1] * dc[1] + c2w[4 * r + 2] * dc[2];
    double o[3] = {c2w[3], c2w[7], c2w[11]};
    if (fabs(d[2]) < 1e-12)
        return 0;
    double t = -o[2] / d[2];
    if (t <= 0)
        return 0;
    *x = o[0] + t * d[0];
    *y = o[1] + t * d[1];
    return 1;
}

/* Distance of a plane point to the quad's border (negative outside). */
static double inside_margin(double x, double y)
{
    return fmin(0.5 - fabs(x), 0.5 - fabs(y));
}

static e3g_views_opts front_opts(int res)
{
    e3g_views_opts o;
    e3g_views_opts_default(&o);
    o.azimuths = 1;
    o.elevations = 1;
    o.resolution = res;
    return o;
}

/* ---- textured quad ------------------------------------------------------------------------ */

static void render_quad(const e3g_camera *cam, e3g_views_shading sh, int aa, float *rgba)
{
    float rgb[48];
    checker_rgb(rgb);
    e3g_views_texture *tex = e3g_views_texture_new(4, 4, rgb);
    e3g_mesh *m = quad_mesh();
    e3g_err err;
    e3g_views_renderer *r = e3g_views_renderer_new(&err);
    assert_non_null(r);
    assert_int_equal(e3g_views_renderer_set(r, m, tex, &err), 0);
    int64_t rays = 0;
    assert_int_equal(e3g_views_render(r, cam, sh, aa, rgba, &rays, &err), 0);
    assert_int_equal(rays, (int64_t)cam->width * cam->height * (aa ? 4 : 1));
    e3g_views_renderer_free(r);
    e3g_mesh_free(m);
    e3g_views_texture_free(tex);
}

static void test_quad_unlit(void **state)
{
    (void)state;
    e3g_views_opts o = front_opts(128); /* f = 625 px: the quad spans 62.5 px */
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_views_camera(&o, 0, 0, &cam, &err), 0);
    float *rgba = malloc(128 * 128 * 4 * sizeof *rgba);
    render_quad(&cam, E3G_VIEWS_UNLIT, 0, rgba);
    float tex[48];
    checker_rgb(tex);
    int hits = 0;
    double worst = 0;
    for (int j = 0; j < 128; j++)
        for (int i = 0; i < 128; i++) {
            const float *p = rgba + 4 * (j * 128 + i);
            double x, y;
            assert_true(ray_plane(&cam, i + 0.5, j + 0.5, &x, &y));
            double m = inside_margin(x, y);
            if (fabs(m) < 1e-3)
                continue; /* on the border: either answer is right */
            if (m < 0) {
                assert_true(p[0] == 1.0f && p[1] == 1.0f && p[2] == 1.0f && p[3] == 0.0f);
                continue;
            }
            double ref[3];
            ref_sample(tex, x + 0.5, y + 0.5, ref);
            for (int c = 0; c < 3; c++)
                worst = fmax(worst, fabs(p[c] - ref[c]));
            assert_true(p[3] == 1.0f);
            hits++;
        }
    assert_true(worst < 2e-4);
    assert_in_range(hits, 3600, 4000); /* ~62.5^2 */
    /* Orientation without the reference: the quad's top-left pixel shows texel row 0, col 0
     * (u small, v near 1), its bottom-right texel row 3, col 3. */
    double x, y;
    ray_plane(&cam, 64 - 30 + 0.5, 64 - 30 + 0.5, &x, &y);
    assert_true(x < -0.4 && y > 0.4);
    const float *tl = rgba + 4 * (34 * 128 + 34), *br = rgba + 4 * (93 * 128 + 93);
    assert_true(fabsf(tl[0] - tex[0]) < 1e-6 && fabsf(tl[1] - tex[1]) < 1e-6);
    assert_true(fabsf(br[0] - tex[45]) < 1e-6 && fabsf(br[1] - tex[46]) < 1e-6);
    free(rgba);
}

static void test_quad_lambert_antialias(void **state)
{
    (void)state;
    e3g_views_opts o = front_opts(64);
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_views_camera(&o, 0, 0, &cam, &err), 0);
    float *lit = malloc(64 * 64 * 4 * sizeof *lit), *aa = malloc(64 * 64 * 4 * sizeof *aa);
    render_quad(&cam, E3G_VIEWS_LAMBERT, 0, lit);
    render_quad(&cam, E3G_VIEWS_UNLIT, 1, aa);
    float tex[48];
    checker_rgb(tex);
    /* Lambert: ambient 0.45 + diffuse 0.55 * (n . l), n = +z, l = (0.3, 0.8, 0.6) normalised. */
    double k = 0.45 + 0.55 * 0.6 / sqrt(0.09 + 0.64 + 0.36);
    int partial = 0;
    for (int j = 0; j < 64; j++)
        for (int i = 0; i < 64; i++) {
            double x, y, ref[3];
            ray_plane(&cam, i + 0.5, j + 0.5, &x, &y);
            if (inside_margin(x, y) > 1e-3) {
                ref_sample(tex, x + 0.5, y + 0.5, ref);
                for (int c = 0; c < 3; c++)
                    assert_true(fabs(lit[4 * (j * 64 + i) + c] - k * ref[c]) < 2e-4);
            }
            /* 2x2 samples at offsets 0.25 / 0.75, over white. */
            double acc[4] = {0, 0, 0, 0};
            int border = 0;
            for (int s = 0; s < 4; s++) {
                double sx, sy;
                ray_plane(&cam, i + 0.25 + 0.5 * (s & 1), j + 0.25 + 0.5 * (s >> 1), &sx, &sy);
                double m = inside_margin(sx, sy);
                border |= fabs(m) < 1e-3;
                if (m > 0) {
                    ref_sample(tex, sx + 0.5, sy + 0.5, ref);
                    for (int c = 0; c < 3; c++)
                        acc[c] += ref[c] / 4;
                    acc[3] += 0.25;
                } else {
                    for (int c = 0; c < 3; c++)
                        acc[c] += 0.25;
                }
            }
            if (border)
                continue;
            partial += acc[3] > 0 && acc[3] < 1;
            for (int c = 0; c < 4; c++)
                assert_true(fabs(aa[4 * (j * 64 + i) + c] - acc[c]) < 2e-4);
        }
    assert_true(partial > 20); /* the edge pixels were really tested */
    free(lit);
    free(aa);
}

/* ---- a marker point projects where the render shows it ------------------------------------ */

/* Alpha-weighted centroid of one isotropic Gaussian (sigma 1 cm, opaque) at P. */
static void splat_centroid(const e3g_camera *cam, const double P[3], double *cx, double *cy)
{
    e3g_gaussians *g = e3g_gaussians_alloc(1);
    for (int k = 0; k < 3; k++) {
        g->pos[k] = (float)P[k];
        g->scale[k] = 0.01f;
        g->rgb[k] = 0.5f;
    }
    g->opacity[0] = 0.99f;
    int w = cam->width, h = cam->height;
    float *rgb = malloc(sizeof(float) * w * h * 3), *alpha = malloc(sizeof(float) * w * h);
    const float bg[3] = {1, 1, 1};
    e3g_err err;
    e3g_splat_ws *ws = e3g_splat_ws_new();
    assert_int_equal(e3g_splat_forward(ws, cam, g, bg, rgb, alpha, NULL, &err), 0);
    double sx = 0, sy = 0, sw = 0;
    for (int j = 0; j < h; j++)
        for (int i = 0; i < w; i++) {
            double a = alpha[j * w + i];
            sx += a * (i + 0.5);
            sy += a * (j + 0.5);
            sw += a;
        }
    assert_true(sw > 1);
    *cx = sx / sw;
    *cy = sy / sw;
    e3g_splat_ws_free(ws);
    free(rgb);
    free(alpha);
    e3g_gaussians_free(g);
}

static void test_marker_projection(void **state)
{
    (void)state;
    e3g_views_opts o;
    e3g_views_opts_default(&o);
    o.resolution = 256;
    const double P[3] = {0.31, 0.22, -0.13};
    for (int view = 0; view < 3; view++) {
        int a = view * 5 + 1, e = view; /* oblique views on all three rings */
        e3g_camera cam;
        e3g_err err;
        assert_int_equal(e3g_views_camera(&o, a, e, &cam, &err), 0);
        /* A small equilateral triangle centred at P, in the image plane's directions. */
        e3g_mesh *m = e3g_mesh_alloc(3, 1, 0);
        const double rad = 0.05;
        for (int k = 0; k < 3; k++) {
            double ang = 2 * M_PI * k / 3, cx = rad * cos(ang), cy = rad * sin(ang);
            for (int d = 0; d < 3; d++)
                m->verts[3 * k + d] = P[d] + cx * cam.R[d] + cy * cam.R[3 + d];
            m->faces[k] = k;
        }
        free(m->uv_faces);
        m->uv_faces = NULL;
        e3g_views_renderer *r = e3g_views_renderer_new(&err);
        assert_int_equal(e3g_views_renderer_set(r, m, NULL, &err), 0);
        float *rgba = malloc(256 * 256 * 4 * sizeof *rgba);
        assert_int_equal(e3g_views_render(r, &cam, E3G_VIEWS_UNLIT, 1, rgba, NULL, &err), 0);
        /* Independently: project the corners with core/camera.h and test each of the 2x2
         * samples of every pixel against the projected triangle (it is parallel to the image
         * plane, so its projection is exactly the 2D triangle of the projected corners). */
        double q[3][2], z;
        for (int k = 0; k < 3; k++)
            assert_true(e3g_camera_project(&cam, m->verts + 3 * k, &q[k][0], &q[k][1], &z));
        double sx = 0, sy = 0, sw = 0;
        int compared = 0;
        for (int j = 0; j < 256; j++)
            for (int i = 0; i < 256; i++) {
                double w = rgba[4 * (j * 256 + i) + 3], expect = 0;
                int near_edge = 0;
                for (int s = 0; s < 4; s++) {
                    double px = i + 0.25 + 0.5 * (s & 1), py = j + 0.25 + 0.5 * (s >> 1);
                    double mind = 1e9;
                    int inside = 1;
                    for (int k = 0; k < 3; k++) {
                        const double *a = q[k], *b = q[(k + 1) % 3];
                        double ex = b[0] - a[0], ey = b[1] - a[1];
                        double d = (ex * (py - a[1]) - ey * (px - a[0])) / hypot(ex, ey);
                        inside &= d > 0; /* clockwise on screen (y down) = counter-clockwise */
                        mind = fmin(mind, fabs(d));
                    }
                    near_edge |= mind < 1e-3;
                    expect += inside ? 0.25 : 0.0;
                }
                if (!near_edge) {
                    compared++;
                    if (fabs(w - expect) > 1e-6)
                        fail_msg("view %d_%d pixel (%d, %d): alpha %g, expected %g", a, e, i, j,
                                 w, expect);
                }
                sx += w * (i + 0.5);
                sy += w * (j + 0.5);
                sw += w;
            }
        assert_true(compared > 256 * 256 - 100);
        double u, v;
        assert_true(e3g_camera_project(&cam, P, &u, &v, &z));
        assert_true(sw > 20);
        if (!(fabs(sx / sw - u) < 0.3 && fabs(sy / sw - v) < 0.3))
            fail_msg("view %d_%d: coverage centroid (%.3f, %.3f), projection (%.3f, %.3f)", a, e,
                     sx / sw, sy / sw, u, v);
        /* The same point as one small round Gaussian through the splat rasterizer (what
         * e3g-render and training use): its alpha centroid is the same projection. */
        double gx, gy;
        splat_centroid(&cam, P, &gx, &gy);
        if (!(fabs(gx - u) < 0.02 && fabs(gy - v) < 0.02))
            fail_msg("view %d_%d: splat centroid (%.3f, %.3f), projection (%.3f, %.3f)", a, e,
                     gx, gy, u, v);
        free(rgba);
        e3g_views_renderer_free(r);
        e3g_mesh_free(m);
    }
}

/* ---- the rig and cameras.json ------------------------------------------------------------- */

static void test_rig(void **state)
{
    (void)state;
    e3g_views_opts o;
    e3g_views_opts_default(&o);
    o.resolution = 512;
    for (int e = 0; e < 3; e++)
        for (int a = 0; a < 18; a++) {
            e3g_camera cam;
            e3g_err err;
            assert_int_equal(e3g_views_camera(&o, a, e, &cam, &err), 0);
            double az = 2 * M_PI * a / 18, polar = M_PI / 2 + 0.4 * (e - 1), c[3];
            e3g_camera_center(&cam, c);
            assert_true(fabs(c[0] - 10 * sin(polar) * sin(az)) < 1e-9);
            assert_true(fabs(c[1] - 10 * cos(polar)) < 1e-9);
            assert_true(fabs(c[2] - 10 * sin(polar) * cos(az)) < 1e-9);
            assert_true(fabs(cam.fx - 2500) < 1e-12 && cam.cx == 256 && cam.cy == 256);
            double origin[3] = {0, 0, 0}, up[3] = {0, 0.1, 0}, u, v, z, u2, v2;
            assert_true(e3g_camera_project(&cam, origin, &u, &v, &z));
            assert_true(fabs(u - 256) < 1e-9 && fabs(v - 256) < 1e-9 && fabs(z - 10) < 1e-9);
            assert_true(e3g_camera_project(&cam, up, &u2, &v2, &z));
            assert_true(v2 < v - 10 && fabs(u2 - u) < 1e-9); /* +y is up in every image */
        }
    e3g_views_opts one = front_opts(64);
    double az, polar;
    e3g_views_angles(&one, 0, 0, &az, &polar);
    assert_true(az == 0 && fabs(polar - M_PI / 2) < 1e-15);
    char name[32];
    e3g_views_file_name(7, 1, name, sizeof name);
    assert_string_equal(name, "07_1.png");
}

/* Writes dir/<id>/{mesh.obj, mesh.mtl, texture.png, smplx.json}: the textured quad. */
static void write_scan(const char *root, const char *id)
{
    char dir[256], path[320];
    snprintf(dir, sizeof dir, "%s/%s", root, id);
    assert_int_equal(mkdir(dir, 0777), 0);
    /* Written by hand (not e3g_mesh_save): the loader is tested against plain OBJ text. */
    snprintf(path, sizeof path, "%s/mesh.obj", dir);
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fputs("mtllib mesh.mtl\nusemtl m0\nv -0.5 -0.5 0\nv 0.5 -0.5 0\nv 0.5 0.5 0\n"
          "v -0.5 0.5 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n", f);
    fclose(f);
    snprintf(path, sizeof path, "%s/mesh.mtl", dir);
    f = fopen(path, "w");
    assert_non_null(f);
    fputs("newmtl m0\nKd 1 1 1\nmap_Kd texture.png\n", f);
    fclose(f);
    e3g_err err;
    float rgb[48];
    checker_rgb(rgb);
    snprintf(path, sizeof path, "%s/texture.png", dir);
    assert_int_equal(e3g_image_write(path, rgb, 4, 4, 3, &err), 0);
    snprintf(path, sizeof path, "%s/smplx.json", dir);
    f = fopen(path, "w");
    assert_non_null(f);
    fprintf(f, "{\"scale\": [1.0], \"params_123\": [");
    for (int i = 0; i < 123; i++)
        fprintf(f, "%s%g", i ? ", " : "", 0.01 * i);
    fprintf(f, "]}\n");
    fclose(f);
}

static void test_identity_cameras_json(void **state)
{
    (void)state;
    char dir[64], scans[128], out[128], path[512];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_views"), 0);
    snprintf(scans, sizeof scans, "%s/scans", dir);
    snprintf(out, sizeof out, "%s/views", dir);
    assert_int_equal(mkdir(scans, 0777), 0);
    assert_int_equal(mkdir(out, 0777), 0);
    write_scan(scans, "s0");
    e3g_views_opts o;
    e3g_views_opts_default(&o);
    o.azimuths = 4;
    o.resolution = 32;
    e3g_err err;
    e3g_views_renderer *r = e3g_views_renderer_new(&err);
    int64_t rays = 0;
    snprintf(path, sizeof path, "%s/s0", scans);
    assert_int_equal(e3g_views_identity(r, path, "s0", out, &o, &rays, &err), 0);
    assert_int_equal(rays, 12 * 32 * 32 * 4);
    snprintf(path, sizeof path, "%s/s0/cameras.json", out);
    json_error_t je;
    json_t *root = json_load_file(path, 0, &je);
    assert_non_null(root);
    json_t *views = json_object_get(root, "views");
    assert_int_equal(json_array_size(views), 12);
    for (size_t k = 0; k < 12; k++) {
        json_t *v = json_array_get(views, k);
        int a = (int)json_integer_value(json_object_get(v, "azimuth_index"));
        int e = (int)json_integer_value(json_object_get(v, "elevation_index"));
        assert_int_equal(a + 4 * e, (int)k);
        char name[32], png[600];
        e3g_views_file_name(a, e, name, sizeof name);
        assert_string_equal(json_string_value(json_object_get(v, "file")), name);
        snprintf(png, sizeof png, "%s/s0/%s", out, name);
        assert_true(exists(png));
        json_t *m = json_object_get(v, "camera_to_world");
        double c2w[16];
        assert_int_equal(json_array_size(m), 16);
        for (int q = 0; q < 16; q++)
            c2w[q] = json_number_value(json_array_get(m, q));
        e3g_camera cam = {.width = (int)json_integer_value(json_object_get(v, "width")),
                          .height = (int)json_integer_value(json_object_get(v, "height")),
                          .fx = json_number_value(json_object_get(v, "fx")),
                          .fy = json_number_value(json_object_get(v, "fy")),
                          .cx = json_number_value(json_object_get(v, "cx")),
                          .cy = json_number_value(json_object_get(v, "cy"))};
        assert_int_equal(e3g_camera_from_c2w(&cam, c2w, &err), 0);
        assert_true(cam.width == 32 && cam.height == 32 && fabs(cam.fx - 156.25) < 1e-12);
        double az = json_number_value(json_object_get(v, "azimuth"));
        double polar = json_number_value(json_object_get(v, "polar"));
        assert_true(fabs(az - 2 * M_PI * a / 4) < 1e-12);
        assert_true(fabs(polar - (M_PI / 2 + 0.4 * (e - 1))) < 1e-12);
        double c[3], origin[3] = {0, 0, 0}, u, vv, z;
        e3g_camera_center(&cam, c);
        assert_true(fabs(c[0] - 10 * sin(polar) * sin(az)) < 1e-9);
        assert_true(fabs(c[1] - 10 * cos(polar)) < 1e-9);
        assert_true(fabs(c[2] - 10 * sin(polar) * cos(az)) < 1e-9);
        assert_true(e3g_camera_project(&cam, origin, &u, &vv, &z));
        assert_true(fabs(u - 16) < 1e-9 && fabs(vv - 16) < 1e-9 && fabs(z - 10) < 1e-9);
        /* The camera JSON reader of e3g-render reads each view object as the same camera. */
        e3g_camera back, rig;
        assert_int_equal(e3g_camera_from_json(v, "cameras.json view", 1, &back, &err), 0);
        assert_int_equal(e3g_views_camera(&o, a, e, &rig, &err), 0);
        for (int q = 0; q < 9; q++)
            assert_true(fabs(back.R[q] - rig.R[q]) < 1e-12);
        for (int q = 0; q < 3; q++)
            assert_true(fabs(back.t[q] - rig.t[q]) < 1e-9);
        assert_true(back.fx == rig.fx && back.cx == rig.cx && back.width == rig.width);
    }
    json_t *p = json_object_get(json_object_get(root, "smplx"), "params_123");
    assert_int_equal(json_array_size(p), 123);
    assert_true(fabs(json_number_value(json_array_get(p, 7)) - 0.07) < 1e-12);
    assert_string_equal(json_string_value(json_object_get(root, "identity")), "s0");
    json_decref(root);
    /* The front view (00_1) shows the quad's centre texel blend; the back (02_1) too, mirrored. */
    float *img = NULL;
    int w, h, c;
    snprintf(path, sizeof path, "%s/s0/00_1.png", out);
    assert_int_equal(e3g_image_read(path, &img, &w, &h, &c, &err), 0);
    assert_true(w == 32 && h == 32 && c == 4);
    assert_true(img[4 * (16 * 32 + 16) + 3] == 1.0f && img[3] == 0.0f && img[0] == 1.0f);
    free(img);
    /* Contact sheet over the one identity: 1 row x 4 columns of 32 px tiles. */
    char *ids[] = {"s0"};
    e3g_sheet_opts so;
    e3g_sheet_opts_default(&so);
    snprintf(path, sizeof path, "%s/sheet.png", out);
    assert_int_equal(e3g_contact_sheet(out, ids, 1, &o, &so, path, &err), 0);
    assert_int_equal(e3g_image_read(path, &img, &w, &h, &c, &err), 0);
    assert_true(w == 4 * 32 + 5 * 4 && h == 32 + 2 * 4 && c == 3);
    free(img);
    e3g_views_renderer_free(r);
    t_rmtree(dir);
}

/* ---- bad scans ---------------------------------------------------------------------------- */

/* The identity must fail with a message containing `needle`, leaving no output folder. */
static void expect_bad(e3g_views_renderer *r, const char *scans, const char *out, const char *id,
                       const char *needle)
{
    e3g_views_opts o = front_opts(16);
    char dir[256], final[256];
    snprintf(dir, sizeof dir, "%s/%s", scans, id);
    snprintf(final, sizeof final, "%s/%s", out, id);
    e3g_err err = {{0}};
    assert_int_equal(e3g_views_identity(r, dir, id, out, &o, NULL, &err), -1);
    if (!strstr(err.msg, needle) || !strstr(err.msg, id))
        fail_msg("expected '%s' and the identity in: %s", needle, err.msg);
    assert_false(exists(final));
}

static void test_bad_scans(void **state)
{
    (void)state;
    char dir[64], scans[128], out[128], path[512];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_views"), 0);
    snprintf(scans, sizeof scans, "%s/scans", dir);
    snprintf(out, sizeof out, "%s/views", dir);
    assert_int_equal(mkdir(scans, 0777), 0);
    assert_int_equal(mkdir(out, 0777), 0);
    const char *ids[] = {"corrupt_obj", "truncated_png", "no_smplx", "bad_smplx"};
    for (int k = 0; k < 4; k++)
        write_scan(scans, ids[k]);
    snprintf(path, sizeof path, "%s/corrupt_obj/mesh.obj", scans);
    FILE *f = fopen(path, "w");
    fputs("mtllib mesh.mtl\nv 0 0 0\nv 1 0\nf 1 2 3\n", f);
    fclose(f);
    /* Truncate the PNG to half its size. */
    snprintf(path, sizeof path, "%s/truncated_png/texture.png", scans);
    struct stat st;
    assert_int_equal(stat(path, &st), 0);
    assert_int_equal(truncate(path, st.st_size / 2), 0);
    snprintf(path, sizeof path, "%s/no_smplx/smplx.json", scans);
    assert_int_equal(remove(path), 0);
    snprintf(path, sizeof path, "%s/bad_smplx/smplx.json", scans);
    f = fopen(path, "w");
    fputs("{\"params_123\": [1, 2, 3]}\n", f);
    fclose(f);

    e3g_err err;
    e3g_views_renderer *r = e3g_views_renderer_new(&err);
    expect_bad(r, scans, out, "corrupt_obj", "corrupt_obj/mesh.obj");
    /* OpenImageIO keeps a 31-byte message string of a failed PNG read that LeakSanitizer
     * reports at exit (not ours, and its stack ends in libstdc++, so tests/lsan.supp cannot name
     * the library): this case runs in a child that leaves by _exit, skipping the leak check. */
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        e3g_views_opts o = front_opts(16);
        char d[256];
        snprintf(d, sizeof d, "%s/truncated_png", scans);
        e3g_err e2 = {{0}};
        int bad = e3g_views_identity(r, d, "truncated_png", out, &o, NULL, &e2) == -1 &&
                  strstr(e2.msg, "truncated_png/texture.png") != NULL;
        if (!bad)
            fprintf(stderr, "truncated PNG: unexpected message: %s\n", e2.msg);
        fflush(NULL);
        _exit(bad ? 0 : 1);
    }
    int status = -1;
    assert_int_equal(waitpid(pid, &status, 0), pid);
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    expect_bad(r, scans, out, "no_smplx", "no_smplx/smplx.json");
    expect_bad(r, scans, out, "bad_smplx", "params_123");
    expect_bad(r, scans, out, "missing", "no such scan folder");
    /* Nothing else was left in the output folder (no temporary folders either). */
    char **left = NULL;
    int n = -1;
    assert_int_equal(e3g_views_list_ids(out, &left, &n, &err), 0);
    assert_int_equal(n, 0);
    e3g_free_names(left, n);
    char cmd[200];
    snprintf(cmd, sizeof cmd, "test -z \"$(ls -A %s)\"", out);
    assert_int_equal(system(cmd), 0);
    e3g_views_renderer_free(r);
    t_rmtree(dir);
}

/* ---- determinism and shards --------------------------------------------------------------- */

static void test_thread_determinism(void **state)
{
    (void)state;
    e3g_views_opts o;
    e3g_views_opts_default(&o);
    o.resolution = 96;
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_views_camera(&o, 2, 0, &cam, &err), 0);
    /* A curved textured surface: a bumpy grid, so many triangles and normals differ. */
    enum { G = 24 };
    e3g_mesh *m = e3g_mesh_alloc((G + 1) * (G + 1), 2 * G * G, (G + 1) * (G + 1));
    for (int j = 0; j <= G; j++)
        for (int i = 0; i <= G; i++) {
            int v = j * (G + 1) + i;
            double x = (double)i / G - 0.5, y = (double)j / G - 0.5;
            m->verts[3 * v] = x;
            m->verts[3 * v + 1] = y;
            m->verts[3 * v + 2] = 0.1 * sin(9 * x) * cos(7 * y);
            m->uv[2 * v] = x + 0.5;
            m->uv[2 * v + 1] = y + 0.5;
        }
    for (int j = 0, f = 0; j < G; j++)
        for (int i = 0; i < G; i++, f += 2) {
            int a = j * (G + 1) + i, b = a + 1, c = a + G + 1, d = c + 1;
            int32_t tri[6] = {a, b, d, a, d, c};
            memcpy(m->faces + 3 * f, tri, sizeof tri);
        }
    if (!m->uv_faces)
        m->uv_faces = malloc(sizeof(int32_t) * 3 * 2 * G * G);
    memcpy(m->uv_faces, m->faces, sizeof(int32_t) * 3 * 2 * G * G);
    float rgb[48];
    checker_rgb(rgb);
    e3g_views_texture *tex = e3g_views_texture_new(4, 4, rgb);
    e3g_views_renderer *r = e3g_views_renderer_new(&err);
    assert_int_equal(e3g_views_renderer_set(r, m, tex, &err), 0);
    size_t n = 96 * 96 * 4;
    float *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b);
    int before = e3g_threads_get();
    e3g_threads_set(1);
    assert_int_equal(e3g_views_render(r, &cam, E3G_VIEWS_LAMBERT, 1, a, NULL, &err), 0);
    e3g_threads_set(2);
    assert_int_equal(e3g_views_render(r, &cam, E3G_VIEWS_LAMBERT, 1, b, NULL, &err), 0);
    e3g_threads_set(before);
    assert_memory_equal(a, b, n * sizeof *a);
    int covered = 0;
    for (size_t i = 0; i < 96 * 96; i++)
        covered += a[4 * i + 3] > 0;
    assert_true(covered > 500);
    free(a);
    free(b);
    e3g_views_renderer_free(r);
    e3g_views_texture_free(tex);
    e3g_mesh_free(m);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_quad_unlit),
        cmocka_unit_test(test_quad_lambert_antialias),
        cmocka_unit_test(test_marker_projection),
        cmocka_unit_test(test_rig),
        cmocka_unit_test(test_identity_cameras_json),
        cmocka_unit_test(test_bad_scans),
        cmocka_unit_test(test_thread_determinism),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
