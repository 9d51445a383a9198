/* test_camera.c — unit tests of core/camera/camera.c: projection and rays round-trip, the pixel
 * convention, look-at, and the matrices. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "camera.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static t_rng g_rng = {0x9E3779B97F4A7C15ull};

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
        assert_true(fabs(t_dot3(d, d) - 1) < 1e-12);
        double p[3] = {o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]}, u, v, z;
        assert_int_equal(e3g_camera_project(&cam, p, &u, &v, &z), 1);
        assert_true(fabs(u - px) < 1e-7 && fabs(v - py) < 1e-7);
        /* depth is the component along the optical axis, the third row of R */
        assert_true(fabs(z - s * t_dot3(d, cam.R + 6)) < 1e-9 * s);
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
                assert_true(fabs(t_dot3(R + 3 * i, R + 3 * j) - (i == j)) < 1e-12);
        double c[3];
        t_cross3(R, R + 3, c);
        assert_true(fabs(t_dot3(c, R + 6) - 1) < 1e-12); /* right-handed: x cross y = z */
        double u, v, z, dist = sqrt((target[0] - eye[0]) * (target[0] - eye[0]) +
                                    (target[1] - eye[1]) * (target[1] - eye[1]) +
                                    (target[2] - eye[2]) * (target[2] - eye[2]));
        assert_int_equal(e3g_camera_project(&cam, target, &u, &v, &z), 1);
        assert_true(fabs(u - cam.cx) < 1e-9 && fabs(v - cam.cy) < 1e-9);
        assert_true(fabs(z - dist) < 1e-9 * dist);
        /* world up maps into the camera's y-z plane, pointing to -y (image up) */
        double upc[3] = {t_dot3(R, up), t_dot3(R + 3, up), t_dot3(R + 6, up)};
        assert_true(fabs(upc[0]) < 1e-12 * sqrt(t_dot3(up, up)) && upc[1] < 0);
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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_camera_project_ray_roundtrip),
        cmocka_unit_test(test_camera_pixel_convention),
        cmocka_unit_test(test_camera_look_at),
        cmocka_unit_test(test_camera_matrices),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
