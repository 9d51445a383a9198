/* test_render.c — unit tests for core/camera (projection and rays, look-at, matrices), the Embree
 * mesh renderer (against a brute-force double-precision Möller–Trumbore over every triangle,
 * thread-count determinism, errors), the OpenImageIO bridge (PNG/EXR round trips, errors naming
 * the file) and the body previews (four PNGs of the synthetic body, framed and coloured by part). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "camera.h"
#include "image.h"
#include "meshrender.h"
#include "preview.h"
#include "synth_body.h"
#include "testutil.h"
#include "threads.h"

#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------------------------ */

static t_rng g_rng = {0x9E3779B97F4A7C15ull};

static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static int count_entries(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d)
        return -1;
    int n = 0;
    for (struct dirent *e; (e = readdir(d));)
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, ".."))
            n++;
    closedir(d);
    return n;
}

static void random_camera(e3g_camera *cam)
{
    double eye[3] = {t_urange(&g_rng, -6, 6), t_urange(&g_rng, -6, 6), t_urange(&g_rng, -6, 6)};
    double target[3] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1)};
    double up[3] = {t_urange(&g_rng, -0.3, 0.3), 1, t_urange(&g_rng, -0.3, 0.3)};
    if (fabs(eye[0] - target[0]) + fabs(eye[2] - target[2]) < 0.5)
        eye[0] += 2;
    e3g_err err;
    assert_int_equal(e3g_camera_look_at(cam, eye, target, up, &err), 0);
    cam->width = 64 + (int)(t_urand(&g_rng) * 512);
    cam->height = 48 + (int)(t_urand(&g_rng) * 512);
    cam->fx = t_urange(&g_rng, 50, 2000);
    cam->fy = cam->fx * t_urange(&g_rng, 0.9, 1.1);
    cam->cx = cam->width * t_urange(&g_rng, 0.4, 0.6);
    cam->cy = cam->height * t_urange(&g_rng, 0.4, 0.6);
}

/* ---- camera ------------------------------------------------------------------------------- */

static void test_camera_project_ray_roundtrip(void **state)
{
    (void)state;
    for (int trial = 0; trial < 200; trial++) {
        e3g_camera cam;
        random_camera(&cam);
        double px = t_urange(&g_rng, 0, cam.width), py = t_urange(&g_rng, 0, cam.height),
               s = t_urange(&g_rng, 0.1, 50);
        double o[3], d[3];
        e3g_camera_pixel_ray(&cam, px, py, o, d);
        assert_true(fabs(dot3(d, d) - 1) < 1e-12);
        double p[3] = {o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]}, u, v, z;
        assert_int_equal(e3g_camera_project(&cam, p, &u, &v, &z), 1);
        assert_true(fabs(u - px) < 1e-7 && fabs(v - py) < 1e-7);
        /* depth is the component along the optical axis, the third row of R */
        assert_true(fabs(z - s * dot3(d, cam.R + 6)) < 1e-9 * s);
        /* a point behind the camera is reported as such */
        double q[3] = {o[0] - s * d[0], o[1] - s * d[1], o[2] - s * d[2]};
        assert_int_equal(e3g_camera_project(&cam, q, &u, &v, &z), 0);
        assert_true(z < 0);
    }
}

static void test_camera_pixel_convention(void **state)
{
    (void)state;
    e3g_camera cam;
    double eye[3] = {0, 0, 5}, target[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, NULL), 0);
    e3g_camera_intrinsics_fov(&cam, 640, 480, 0.8);
    assert_true(fabs(cam.cx - 320) < 1e-12 && fabs(cam.cy - 240) < 1e-12);
    /* the ray through the top edge's middle leaves the axis at half the vertical fov, upwards */
    double o[3], d[3];
    e3g_camera_pixel_ray(&cam, 320, 0, o, d);
    assert_true(fabs(acos(-d[2]) - 0.4) < 1e-12);
    assert_true(d[1] > 0 && fabs(d[0]) < 1e-15);
    /* the pixel centre of (0, 0) is (0.5, 0.5): a point on that ray projects into pixel (0, 0) */
    e3g_camera_pixel_ray(&cam, 0.5, 0.5, o, d);
    assert_true(d[0] < 0 && d[1] > 0); /* top left of the image is world -x, +y from the front */
    /* world +x appears to the right, world +y upwards (smaller v) */
    double px[3] = {1, 0, 0}, py[3] = {0, 1, 0}, u, v, z;
    e3g_camera_project(&cam, px, &u, &v, &z);
    assert_true(u > 320 && fabs(v - 240) < 1e-9 && fabs(z - 5) < 1e-12);
    e3g_camera_project(&cam, py, &u, &v, &z);
    assert_true(v < 240 && fabs(u - 320) < 1e-9);
}

static void test_camera_look_at(void **state)
{
    (void)state;
    for (int trial = 0; trial < 200; trial++) {
        double eye[3] = {t_urange(&g_rng, -5, 5), t_urange(&g_rng, -5, 5), t_urange(&g_rng, -5, 5)};
        double target[3] = {t_urange(&g_rng, -5, 5), t_urange(&g_rng, -5, 5),
                            t_urange(&g_rng, -5, 5)};
        double up[3] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1)};
        e3g_camera cam;
        e3g_camera_intrinsics_fov(&cam, 100, 80, 1.0);
        assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, NULL), 0);
        const double *R = cam.R;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                assert_true(fabs(dot3(R + 3 * i, R + 3 * j) - (i == j)) < 1e-12);
        double c[3];
        cross3(R, R + 3, c);
        assert_true(fabs(dot3(c, R + 6) - 1) < 1e-12); /* right-handed: x cross y = z */
        double u, v, z, dist = sqrt((target[0] - eye[0]) * (target[0] - eye[0]) +
                                    (target[1] - eye[1]) * (target[1] - eye[1]) +
                                    (target[2] - eye[2]) * (target[2] - eye[2]));
        assert_int_equal(e3g_camera_project(&cam, target, &u, &v, &z), 1);
        assert_true(fabs(u - cam.cx) < 1e-9 && fabs(v - cam.cy) < 1e-9);
        assert_true(fabs(z - dist) < 1e-9 * dist);
        /* world up maps into the camera's y-z plane, pointing to -y (image up) */
        double upc[3] = {dot3(R, up), dot3(R + 3, up), dot3(R + 6, up)};
        assert_true(fabs(upc[0]) < 1e-12 * sqrt(dot3(up, up)) && upc[1] < 0);
        double centre[3];
        e3g_camera_center(&cam, centre);
        for (int d = 0; d < 3; d++)
            assert_true(fabs(centre[d] - eye[d]) < 1e-12 * 10);
    }
    /* the analytic front and side cameras the previews use */
    e3g_camera cam;
    double up[3] = {0, 1, 0}, o[3] = {0, 0, 0}, front[3] = {0, 0, 3}, side[3] = {3, 0, 0};
    assert_int_equal(e3g_camera_look_at(&cam, front, o, up, NULL), 0);
    const double RF[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};
    for (int i = 0; i < 9; i++)
        assert_true(fabs(cam.R[i] - RF[i]) < 1e-15);
    assert_int_equal(e3g_camera_look_at(&cam, side, o, up, NULL), 0);
    const double RS[9] = {0, 0, -1, 0, -1, 0, -1, 0, 0};
    for (int i = 0; i < 9; i++)
        assert_true(fabs(cam.R[i] - RS[i]) < 1e-15);
    /* degenerate requests fail with a message */
    e3g_err err;
    assert_int_equal(e3g_camera_look_at(&cam, o, o, up, &err), -1);
    assert_non_null(strstr(err.msg, "eye"));
    double above[3] = {0, 5, 0};
    assert_int_equal(e3g_camera_look_at(&cam, above, o, up, &err), -1);
    assert_non_null(strstr(err.msg, "up"));
}

static void test_camera_matrices(void **state)
{
    (void)state;
    for (int trial = 0; trial < 100; trial++) {
        e3g_camera cam, back;
        random_camera(&cam);
        double w2c[16], c2w[16];
        e3g_camera_w2c(&cam, w2c);
        e3g_camera_c2w(&cam, c2w);
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) {
                double s = 0;
                for (int k = 0; k < 4; k++)
                    s += c2w[4 * i + k] * w2c[4 * k + j];
                assert_true(fabs(s - (i == j)) < 1e-12);
            }
        back = cam;
        memset(back.R, 0, sizeof back.R);
        memset(back.t, 0, sizeof back.t);
        assert_int_equal(e3g_camera_from_c2w(&back, c2w, NULL), 0);
        for (int i = 0; i < 9; i++)
            assert_true(fabs(back.R[i] - cam.R[i]) < 1e-12);
        for (int i = 0; i < 3; i++)
            assert_true(fabs(back.t[i] - cam.t[i]) < 1e-11);
        /* the c2w translation column is the camera centre */
        double pc[3], cc[3] = {c2w[3], c2w[7], c2w[11]};
        e3g_camera_to_cam(&cam, cc, pc);
        assert_true(fabs(pc[0]) + fabs(pc[1]) + fabs(pc[2]) < 1e-11);
    }
    e3g_camera cam;
    random_camera(&cam);
    double m[16];
    e3g_camera_c2w(&cam, m);
    m[0] *= 1.1;
    e3g_err err;
    assert_int_equal(e3g_camera_from_c2w(&cam, m, &err), -1);
    assert_non_null(strstr(err.msg, "rotation"));
    e3g_camera_c2w(&cam, m);
    m[14] = 0.5;
    assert_int_equal(e3g_camera_from_c2w(&cam, m, &err), -1);
    assert_non_null(strstr(err.msg, "last row"));
}

/* ---- mesh renderer vs brute force --------------------------------------------------------- */

typedef struct test_mesh {
    int nv, nf;
    double *v;
    int32_t *f;
} test_mesh;

static double f32(double x) { return (double)(float)x; }

/* A bumpy closed sphere (lat x lon grid) plus loose random triangles crossing it and each other,
 * vertices rounded to float so Embree and the brute force see the same geometry. */
static test_mesh make_test_mesh(void)
{
    enum { LAT = 10, LON = 14, LOOSE = 40 };
    test_mesh m;
    m.nv = 2 + (LAT - 1) * LON + 3 * LOOSE;
    m.nf = 2 * LON * (LAT - 1) + LOOSE;
    m.v = malloc(sizeof(double) * 3 * m.nv);
    m.f = malloc(sizeof(int32_t) * 3 * m.nf);
    int nv = 0, nf = 0;
    double *v = m.v;
    v[3 * nv + 0] = 0, v[3 * nv + 1] = 1, v[3 * nv + 2] = 0, nv++;
    for (int i = 1; i < LAT; i++)
        for (int j = 0; j < LON; j++) {
            double th = M_PI * i / LAT, ph = 2 * M_PI * j / LON, r = t_urange(&g_rng, 0.85, 1.15);
            v[3 * nv + 0] = f32(r * sin(th) * cos(ph));
            v[3 * nv + 1] = f32(r * cos(th));
            v[3 * nv + 2] = f32(r * sin(th) * sin(ph));
            nv++;
        }
    int south = nv;
    v[3 * nv + 0] = 0, v[3 * nv + 1] = -1, v[3 * nv + 2] = 0, nv++;
    int32_t *f = m.f;
#define RING(i, j) (1 + ((i) - 1) * LON + ((j) % LON))
    for (int j = 0; j < LON; j++) {
        f[3 * nf] = 0, f[3 * nf + 1] = RING(1, j + 1), f[3 * nf + 2] = RING(1, j), nf++;
        f[3 * nf] = south, f[3 * nf + 1] = RING(LAT - 1, j), f[3 * nf + 2] = RING(LAT - 1, j + 1),
        nf++;
    }
    for (int i = 1; i < LAT - 1; i++)
        for (int j = 0; j < LON; j++) {
            int a = RING(i, j), b = RING(i, j + 1), c = RING(i + 1, j), d = RING(i + 1, j + 1);
            f[3 * nf] = a, f[3 * nf + 1] = b, f[3 * nf + 2] = c, nf++;
            f[3 * nf] = b, f[3 * nf + 1] = d, f[3 * nf + 2] = c, nf++;
        }
#undef RING
    for (int k = 0; k < LOOSE; k++) {
        double c[3] = {t_urange(&g_rng, -1.3, 1.3), t_urange(&g_rng, -1.3, 1.3),
                       t_urange(&g_rng, -1.3, 1.3)};
        for (int q = 0; q < 3; q++) {
            for (int d = 0; d < 3; d++)
                v[3 * nv + d] = f32(c[d] + t_urange(&g_rng, -0.5, 0.5));
            f[3 * nf + q] = nv++;
        }
        nf++;
    }
    assert_int_equal(nv, m.nv);
    assert_int_equal(nf, m.nf);
    return m;
}

static void free_test_mesh(test_mesh *m)
{
    free(m->v);
    free(m->f);
}

/* Möller–Trumbore without the inside test: t along the ray and barycentrics (u, v) of the plane
 * hit; returns 0 for a ray parallel to the plane. */
static int mt(const double o[3], const double d[3], const double *a, const double *b,
              const double *c, double *t, double *u, double *v)
{
    double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    double p[3], q[3], s[3] = {o[0] - a[0], o[1] - a[1], o[2] - a[2]};
    cross3(d, e2, p);
    double det = dot3(e1, p);
    if (fabs(det) < 1e-300)
        return 0;
    cross3(s, e1, q);
    *u = dot3(s, p) / det;
    *v = dot3(d, q) / det;
    *t = dot3(e2, q) / det;
    return 1;
}

typedef struct bf_hit {
    int prim;      /* nearest inside hit, -1 for none */
    double t, u, v;
} bf_hit;

static double bary_margin(double u, double v) { return fmin(fmin(u, v), 1 - u - v); }

static bf_hit brute_force(const test_mesh *m, const double o[3], const double d[3])
{
    bf_hit h = {-1, INFINITY, 0, 0};
    for (int f = 0; f < m->nf; f++) {
        double t, u, v;
        const int32_t *tri = m->f + 3 * f;
        if (!mt(o, d, m->v + 3 * tri[0], m->v + 3 * tri[1], m->v + 3 * tri[2], &t, &u, &v))
            continue;
        if (bary_margin(u, v) >= 0 && t > 0 && t < h.t) {
            h.prim = f;
            h.t = t;
            h.u = u;
            h.v = v;
        }
    }
    return h;
}

/* The ray Embree sees: the double ray rounded to float. */
static void float_ray(const e3g_camera *cam, int i, int j, double o[3], double d[3])
{
    e3g_camera_pixel_ray(cam, i + 0.5, j + 0.5, o, d);
    for (int k = 0; k < 3; k++) {
        o[k] = f32(o[k]);
        d[k] = f32(d[k]);
    }
}

/* A disagreement is explained if one side's triangle is hit within 1e-4 of an edge (grazing) or
 * both triangles are hit at depths within 1e-4 relative (a tie). */
static int explained(const test_mesh *m, const double o[3], const double d[3], bf_hit bf,
                     int eprim)
{
    const double EPS = 1e-4;
    if (bf.prim >= 0 && bary_margin(bf.u, bf.v) < EPS)
        return 1;
    if (eprim < 0)
        return 0;
    const int32_t *tri = m->f + 3 * eprim;
    double t, u, v;
    if (!mt(o, d, m->v + 3 * tri[0], m->v + 3 * tri[1], m->v + 3 * tri[2], &t, &u, &v))
        return 0;
    if (fabs(bary_margin(u, v)) < EPS)
        return 1;
    return bf.prim >= 0 && bary_margin(u, v) > -EPS && fabs(t - bf.t) < EPS * bf.t;
}

static void test_meshrender_brute_force(void **state)
{
    (void)state;
    test_mesh m = make_test_mesh();
    e3g_err err;
    e3g_meshrender *r = e3g_meshrender_new(&err);
    assert_non_null(r);
    assert_int_equal(e3g_meshrender_set_mesh(r, m.v, m.nv, m.f, m.nf, &err), 0);
    assert_int_equal(e3g_meshrender_nf(r), m.nf);
    e3g_camera cam;
    double eye[3] = {0.7, 0.9, 3.6}, target[3] = {0.05, -0.1, 0}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
    e3g_camera_intrinsics_fov(&cam, 80, 60, 0.75);
    e3g_hitbuf hb = {0};
    assert_int_equal(e3g_meshrender_trace(r, &cam, &hb, &err), 0);
    assert_int_equal(hb.width, 80);
    assert_int_equal(hb.height, 60);

    int npix = 80 * 60, hits = 0, mismatches = 0, unexplained = 0;
    for (int j = 0; j < 60; j++)
        for (int i = 0; i < 80; i++) {
            int s = j * 80 + i, ep = hb.prim[s];
            double o[3], d[3];
            float_ray(&cam, i, j, o, d);
            bf_hit bf = brute_force(&m, o, d);
            hits += ep >= 0;
            if (ep != bf.prim) {
                mismatches++;
                unexplained += !explained(&m, o, d, bf, ep);
                continue;
            }
            if (ep < 0) {
                assert_true(hb.depth[s] == 0 && hb.bary[2 * s] == 0);
                continue;
            }
            /* depth is camera z of the brute-force hit */
            double zb = bf.t * dot3(d, cam.R + 6);
            assert_true(fabs(hb.depth[s] - zb) < 1e-4 * zb);
            assert_true(fabs(hb.bary[2 * s] - bf.u) < 1e-3 && fabs(hb.bary[2 * s + 1] - bf.v) < 1e-3);
            /* barycentrics reconstruct a point that projects to the pixel centre at that depth */
            const int32_t *tri = m.f + 3 * ep;
            double bu = hb.bary[2 * s], bv = hb.bary[2 * s + 1], p[3], u, v, z;
            for (int k = 0; k < 3; k++)
                p[k] = (1 - bu - bv) * m.v[3 * tri[0] + k] + bu * m.v[3 * tri[1] + k] +
                       bv * m.v[3 * tri[2] + k];
            assert_int_equal(e3g_camera_project(&cam, p, &u, &v, &z), 1);
            assert_true(fabs(u - (i + 0.5)) < 0.01 && fabs(v - (j + 0.5)) < 0.01);
            assert_true(fabs(z - hb.depth[s]) < 1e-4 * z);
            /* geometric normal: (v1 - v0) x (v2 - v0), unit */
            double e1[3], e2[3], n[3];
            for (int k = 0; k < 3; k++) {
                e1[k] = m.v[3 * tri[1] + k] - m.v[3 * tri[0] + k];
                e2[k] = m.v[3 * tri[2] + k] - m.v[3 * tri[0] + k];
            }
            cross3(e1, e2, n);
            double nn = sqrt(dot3(n, n)), hn[3] = {hb.normal[3 * s], hb.normal[3 * s + 1],
                                                   hb.normal[3 * s + 2]};
            assert_true(dot3(n, hn) / nn > 0.99999);
        }
    print_message("meshrender: %d/%d pixels hit, %d mismatches vs brute force (%d unexplained)\n",
                  hits, npix, mismatches, unexplained);
    assert_true(hits > npix / 4 && hits < npix); /* the view sees both mesh and background */
    assert_int_equal(unexplained, 0);
    assert_true(mismatches * 200 < npix); /* < 0.5% */
    e3g_hitbuf_free(&hb);
    e3g_meshrender_free(r);
    free_test_mesh(&m);
}

static void render_rgba(e3g_meshrender *r, const e3g_camera *cam, const float *rgb, float *out)
{
    const float bg[3] = {1.0f, 0.5f, 0.25f};
    e3g_err err;
    assert_int_equal(e3g_meshrender_render(r, cam, 2, rgb, bg, out, &err), 0);
}

static void test_meshrender_threads_and_coverage(void **state)
{
    (void)state;
    test_mesh m = make_test_mesh();
    e3g_err err;
    e3g_meshrender *r = e3g_meshrender_new(&err);
    assert_int_equal(e3g_meshrender_set_mesh(r, m.v, m.nv, m.f, m.nf, &err), 0);
    float *rgb = malloc(sizeof(float) * 3 * m.nv);
    for (int i = 0; i < 3 * m.nv; i++)
        rgb[i] = (float)t_urand(&g_rng);
    e3g_camera cam;
    double eye[3] = {-2.0, 1.0, 3.0}, target[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
    e3g_camera_intrinsics_fov(&cam, 97, 61, 0.8); /* odd sizes: chunks do not divide evenly */
    size_t n = (size_t)97 * 61 * 4;
    float *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b);
    int saved = e3g_threads_get();
    e3g_threads_set(1);
    render_rgba(r, &cam, rgb, a);
    e3g_threads_set(2);
    render_rgba(r, &cam, rgb, b);
    e3g_threads_set(saved);
    assert_memory_equal(a, b, n * sizeof *a);

    /* alpha is the coverage of the 2x2 samples, i.e. the traced hits of the doubled camera */
    e3g_camera big;
    e3g_camera_scaled(&cam, 2, &big);
    e3g_hitbuf hb = {0};
    assert_int_equal(e3g_meshrender_trace(r, &big, &hb, &err), 0);
    int partial = 0;
    for (int j = 0; j < 61; j++)
        for (int i = 0; i < 97; i++) {
            int k = 0;
            for (int dy = 0; dy < 2; dy++)
                for (int dx = 0; dx < 2; dx++)
                    k += hb.prim[(2 * j + dy) * 194 + 2 * i + dx] >= 0;
            const float *p = a + 4 * (j * 97 + i);
            assert_true(p[3] == k / 4.0f);
            partial += k == 1 || k == 2 || k == 3;
            if (k == 0) /* pure background */
                assert_true(p[0] == 1.0f && p[1] == 0.5f && p[2] == 0.25f);
            for (int c = 0; c < 3; c++)
                assert_true(p[c] >= 0 && p[c] <= 1);
        }
    assert_true(partial > 0); /* silhouette edges are antialiased */
    e3g_hitbuf_free(&hb);
    free(a);
    free(b);
    free(rgb);
    e3g_meshrender_free(r);
    free_test_mesh(&m);
}

/* Lambert sanity: a plane facing the camera is brighter than the same plane tilted away. */
static void test_meshrender_shading(void **state)
{
    (void)state;
    double v[12] = {-1, -1, 0, 1, -1, 0, 1, 1, 0, -1, 1, 0};
    int32_t f[6] = {0, 1, 2, 0, 2, 3};
    e3g_err err;
    e3g_meshrender *r = e3g_meshrender_new(&err);
    e3g_camera cam;
    double eye[3] = {0, 0, 4}, target[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
    e3g_camera_intrinsics_fov(&cam, 16, 16, 0.3);
    float rgba[16 * 16 * 4], grey[3] = {0, 0, 0};
    assert_int_equal(e3g_meshrender_set_mesh(r, v, 4, f, 2, &err), 0);
    assert_int_equal(e3g_meshrender_render(r, &cam, 1, NULL, grey, rgba, &err), 0);
    float facing = rgba[4 * (8 * 16 + 8)];
    for (int i = 0; i < 16 * 16; i++)
        assert_true(rgba[4 * i + 3] == 1.0f); /* the plane fills the view */
    for (int i = 0; i < 4; i++) { /* tilt 70 degrees about y */
        double x = v[3 * i];
        v[3 * i] = x * cos(1.22);
        v[3 * i + 2] = -x * sin(1.22);
    }
    assert_int_equal(e3g_meshrender_set_mesh(r, v, 4, f, 2, &err), 0);
    assert_int_equal(e3g_meshrender_render(r, &cam, 1, NULL, grey, rgba, &err), 0);
    float tilted = rgba[4 * (8 * 16 + 8)];
    assert_true(rgba[4 * (8 * 16 + 8) + 3] == 1.0f);
    assert_true(facing > tilted + 0.05f && tilted > 0.1f);
    e3g_meshrender_free(r);
}

static void test_meshrender_errors(void **state)
{
    (void)state;
    e3g_err err;
    e3g_meshrender *r = e3g_meshrender_new(&err);
    e3g_camera cam;
    double eye[3] = {0, 0, 4}, target[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    e3g_camera_look_at(&cam, eye, target, up, &err);
    e3g_camera_intrinsics_fov(&cam, 8, 8, 0.5);
    e3g_hitbuf hb = {0};
    assert_int_equal(e3g_meshrender_trace(r, &cam, &hb, &err), -1);
    assert_non_null(strstr(err.msg, "no mesh"));
    double v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    int32_t f[3] = {0, 1, 3};
    assert_int_equal(e3g_meshrender_set_mesh(r, v, 3, f, 1, &err), -1);
    assert_non_null(strstr(err.msg, "face 0 corner 2"));
    f[2] = 2;
    v[4] = NAN;
    assert_int_equal(e3g_meshrender_set_mesh(r, v, 3, f, 1, &err), -1);
    assert_non_null(strstr(err.msg, "vertex 1"));
    v[4] = 0;
    assert_int_equal(e3g_meshrender_set_mesh(r, v, 3, f, 1, &err), 0);
    cam.fx = -1;
    assert_int_equal(e3g_meshrender_trace(r, &cam, &hb, &err), -1);
    assert_non_null(strstr(err.msg, "focal"));
    cam.fx = cam.fy;
    assert_int_equal(e3g_meshrender_trace(r, &cam, &hb, &err), 0);
    float rgba[4 * 64], bg[3] = {1, 1, 1};
    e3g_camera other = cam;
    other.width = 9;
    assert_int_equal(e3g_meshrender_shade(r, &other, &hb, NULL, bg, rgba, &err), -1);
    assert_non_null(strstr(err.msg, "hit buffer"));
    assert_int_equal(e3g_meshrender_render(r, &cam, 5, NULL, bg, rgba, &err), -1);
    assert_non_null(strstr(err.msg, "supersample"));
    e3g_hitbuf_free(&hb);
    e3g_meshrender_free(r);
}

/* ---- image I/O ---------------------------------------------------------------------------- */

static void check_png_roundtrip(const char *dir, int ch)
{
    enum { W = 17, H = 11 };
    float px[W * H * 4];
    for (int i = 0; i < W * H * ch; i++)
        px[i] = (float)t_urange(&g_rng, -0.1, 1.1);
    px[0] = NAN;
    char path[256];
    snprintf(path, sizeof path, "%s/rt%d.png", dir, ch);
    e3g_err err;
    assert_int_equal(e3g_image_write(path, px, W, H, ch, &err), 0);
    float *back;
    int w, h, c;
    assert_int_equal(e3g_image_read(path, &back, &w, &h, &c, &err), 0);
    assert_int_equal(w, W);
    assert_int_equal(h, H);
    assert_int_equal(c, ch);
    for (int i = 0; i < W * H * ch; i++) {
        double v = isnan(px[i]) ? 0 : fmin(fmax(px[i], 0), 1);
        double q = round(v * 255) / 255; /* the 8-bit value the file must hold */
        assert_true(fabs(back[i] - q) < 1e-6);
    }
    free(back);
}

static void check_exr_roundtrip(const char *dir, int ch)
{
    enum { W = 13, H = 7 };
    float px[W * H * 4];
    for (int i = 0; i < W * H * ch; i++)
        px[i] = (float)(t_urange(&g_rng, -2, 2) * pow(10, t_urange(&g_rng, -6, 6)));
    px[1] = 1e-30f;
    px[2] = -0.0f;
    char path[256];
    snprintf(path, sizeof path, "%s/rt%d.exr", dir, ch);
    e3g_err err;
    assert_int_equal(e3g_image_write(path, px, W, H, ch, &err), 0);
    float *back;
    int w, h, c;
    assert_int_equal(e3g_image_read(path, &back, &w, &h, &c, &err), 0);
    assert_int_equal(w, W);
    assert_int_equal(h, H);
    assert_int_equal(c, ch);
    assert_memory_equal(back, px, sizeof(float) * W * H * ch);
    free(back);
}

static void test_image_roundtrip(void **state)
{
    (void)state;
    char dir[64];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_render"), 0);
    for (int ch = 1; ch <= 4; ch++) {
        if (ch == 2)
            continue;
        check_png_roundtrip(dir, ch);
        check_exr_roundtrip(dir, ch);
    }
    /* no temporary file was left beside the six images */
    assert_int_equal(count_entries(dir), 6);
    t_rmtree(dir);
}

static void test_image_errors(void **state)
{
    (void)state;
    char dir[64], path[256];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_render"), 0);
    float px[4 * 4 * 3] = {0};
    e3g_err err;

    snprintf(path, sizeof path, "%s/missing/sub/x.png", dir);
    assert_int_equal(e3g_image_write(path, px, 4, 4, 3, &err), -1);
    assert_non_null(strstr(err.msg, path));

    snprintf(path, sizeof path, "%s/x.notaformat", dir);
    assert_int_equal(e3g_image_write(path, px, 4, 4, 3, &err), -1);
    assert_non_null(strstr(err.msg, path));

    snprintf(path, sizeof path, "%s/x.png", dir);
    assert_int_equal(e3g_image_write(path, px, 4, 4, 2, &err), -1);
    assert_non_null(strstr(err.msg, "channels"));
    assert_int_equal(count_entries(dir), 0); /* failures leave nothing behind */

    float *back = NULL;
    int w, h, c;
    snprintf(path, sizeof path, "%s/text.png", dir);
    FILE *fp = fopen(path, "w");
    assert_non_null(fp);
    fputs("this is not an image\n", fp);
    fclose(fp);
    assert_int_equal(e3g_image_read(path, &back, &w, &h, &c, &err), -1);
    assert_non_null(strstr(err.msg, path));
    snprintf(path, sizeof path, "%s/nothere.exr", dir);
    assert_int_equal(e3g_image_read(path, &back, &w, &h, &c, &err), -1);
    assert_non_null(strstr(err.msg, path));
    assert_null(back);
    t_rmtree(dir);
}

/* ---- body preview ------------------------------------------------------------------------- */

typedef struct silhouette {
    int x0, y0, x1, y1, count; /* bounding box (inclusive) and pixel count of non-white pixels */
    double blue_x, green_x;    /* mean x of the left-hand (blue) and right-hand (green) pixels */
    int blue, green;
} silhouette;

static silhouette measure(const float *px, int w, int h)
{
    silhouette s = {w, h, -1, -1, 0, 0, 0, 0, 0};
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            const float *p = px + 3 * (y * w + x);
            if (p[0] > 0.97f && p[1] > 0.97f && p[2] > 0.97f)
                continue;
            s.count++;
            s.x0 = x < s.x0 ? x : s.x0;
            s.y0 = y < s.y0 ? y : s.y0;
            s.x1 = x > s.x1 ? x : s.x1;
            s.y1 = y > s.y1 ? y : s.y1;
            if (p[2] > p[0] + 0.05f && p[2] > p[1]) {
                s.blue++;
                s.blue_x += x;
            } else if (p[1] > p[0] + 0.05f && p[1] > p[2]) {
                s.green++;
                s.green_x += x;
            }
        }
    if (s.blue)
        s.blue_x /= s.blue;
    if (s.green)
        s.green_x /= s.green;
    return s;
}

static silhouette check_preview_png(const char *dir, const char *name, int W, int H)
{
    char path[256];
    snprintf(path, sizeof path, "%s/%s.png", dir, name);
    float *px;
    int w, h, c;
    e3g_err err;
    assert_int_equal(e3g_image_read(path, &px, &w, &h, &c, &err), 0);
    assert_int_equal(w, W);
    assert_int_equal(h, H);
    assert_int_equal(c, 3);
    silhouette s = measure(px, w, h);
    free(px);
    print_message("%s: silhouette %d..%d x %d..%d, %.1f%% of pixels\n", name, s.x0, s.x1, s.y0,
                  s.y1, 100.0 * s.count / (w * h));
    /* framed: inside the image with a margin on every side, and substantial */
    assert_true(s.x0 > 0 && s.y0 > 0 && s.x1 < W - 1 && s.y1 < H - 1);
    assert_true(s.count * 20 > w * h);
    return s;
}

static int read_file(const char *path, char **data, long *n)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return -1;
    fseek(fp, 0, SEEK_END);
    *n = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    *data = malloc(*n ? *n : 1);
    long got = (long)fread(*data, 1, *n, fp);
    fclose(fp);
    return got == *n ? 0 : -1;
}

static void test_body_preview(void **state)
{
    (void)state;
    e3g_synth_opts o;
    e3g_synth_opts_default(&o);
    e3g_body *b = NULL;
    e3g_err err;
    assert_int_equal(e3g_synth_body_build(&o, &b, &err), 0);
    char dir[64], sub[2][128];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "test_render"), 0);
    int saved = e3g_threads_get();
    for (int k = 0; k < 2; k++) {
        snprintf(sub[k], sizeof sub[k], "%s/t%d/preview", dir, k + 1);
        e3g_threads_set(k + 1);
        if (e3g_body_preview(b, sub[k], 160, &err) != 0)
            fail_msg("%s", err.msg);
    }
    e3g_threads_set(saved);
    const int H = 160, W = 120;
    const char *names[4] = {"tpose_front", "tpose_side", "posed_front", "posed_side"};
    silhouette s[4];
    for (int i = 0; i < 4; i++) {
        s[i] = check_preview_png(sub[0], names[i], W, H);
        /* byte-identical whatever the thread count */
        char p1[256], p2[256], *d1, *d2;
        long n1, n2;
        snprintf(p1, sizeof p1, "%s/%s.png", sub[0], names[i]);
        snprintf(p2, sizeof p2, "%s/%s.png", sub[1], names[i]);
        assert_int_equal(read_file(p1, &d1, &n1), 0);
        assert_int_equal(read_file(p2, &d2, &n2), 0);
        assert_int_equal(n1, n2);
        assert_memory_equal(d1, d2, n1);
        free(d1);
        free(d2);
    }
    /* T-pose from the front: about as wide as tall; the left hand (blue, the body's +x) is on
     * the image's right, the right hand (green) on its left. */
    double ar_t = (double)(s[0].x1 - s[0].x0 + 1) / (s[0].y1 - s[0].y0 + 1);
    assert_true(ar_t > 0.7 && ar_t < 1.4);
    assert_true(s[0].blue > 0 && s[0].green > 0);
    assert_true(s[0].blue_x > 0.75 * W && s[0].green_x < 0.25 * W);
    /* From the side the T-pose is narrow: arms point at the camera. */
    double ar_s = (double)(s[1].x1 - s[1].x0 + 1) / (s[1].y1 - s[1].y0 + 1);
    assert_true(ar_s < 0.6);
    /* Bent elbows bring the forearms forward: narrower from the front, deeper from the side. */
    double ar_pf = (double)(s[2].x1 - s[2].x0 + 1) / (s[2].y1 - s[2].y0 + 1);
    double ar_ps = (double)(s[3].x1 - s[3].x0 + 1) / (s[3].y1 - s[3].y0 + 1);
    print_message("aspect: tpose front %.2f side %.2f, posed front %.2f side %.2f\n", ar_t, ar_s,
                  ar_pf, ar_ps);
    assert_true(ar_pf < 0.9 * ar_t);
    assert_true(ar_ps > 1.1 * ar_s);
    /* a preview into an unusable directory fails with a message */
    char bad[192];
    snprintf(bad, sizeof bad, "%s/t1/preview/tpose_front.png/x", dir);
    assert_int_equal(e3g_body_preview(b, bad, 32, &err), -1);
    assert_true(strlen(err.msg) > 0);
    t_rmtree(dir);
    e3g_body_free(b);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_camera_project_ray_roundtrip),
        cmocka_unit_test(test_camera_pixel_convention),
        cmocka_unit_test(test_camera_look_at),
        cmocka_unit_test(test_camera_matrices),
        cmocka_unit_test(test_meshrender_brute_force),
        cmocka_unit_test(test_meshrender_threads_and_coverage),
        cmocka_unit_test(test_meshrender_shading),
        cmocka_unit_test(test_meshrender_errors),
        cmocka_unit_test(test_image_roundtrip),
        cmocka_unit_test(test_image_errors),
        cmocka_unit_test(test_body_preview),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
