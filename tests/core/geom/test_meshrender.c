/* test_meshrender.c — unit tests of core/geom/meshrender.c, the Embree mesh renderer: against a
 * brute-force double-precision Moller-Trumbore over every triangle, thread-count determinism and
 * coverage, shading, and errors. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "camera.h"
#include "meshrender.h"
#include "testutil.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static t_rng g_rng = {0x9E3779B97F4A7C15ull};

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
    t_cross3(d, e2, p);
    double det = t_dot3(e1, p);
    if (fabs(det) < 1e-300)
        return 0;
    t_cross3(s, e1, q);
    *u = t_dot3(s, p) / det;
    *v = t_dot3(d, q) / det;
    *t = t_dot3(e2, q) / det;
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
            double zb = bf.t * t_dot3(d, cam.R + 6);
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
            t_cross3(e1, e2, n);
            double nn = sqrt(t_dot3(n, n)), hn[3] = {hb.normal[3 * s], hb.normal[3 * s + 1],
                                                   hb.normal[3 * s + 2]};
            assert_true(t_dot3(n, hn) / nn > 0.99999);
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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_meshrender_brute_force),
        cmocka_unit_test(test_meshrender_threads_and_coverage),
        cmocka_unit_test(test_meshrender_shading),
        cmocka_unit_test(test_meshrender_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
