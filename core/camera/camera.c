/* camera.c — pinhole camera in the OpenCV convention (x right, y down, z forward): look-at and
 * field-of-view set-up, camera-to-world / world-to-camera matrices, projection of points and the
 * ray through an image point. All in double precision; see camera.h for the pixel convention. */
#include "camera.h"

#include <math.h>
#include <string.h>

static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross3(const double a[3], const double b[3], double out[3])
{
    double c[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    memcpy(out, c, sizeof c);
}

/* Normalises v in place; returns its former length. */
static double normalize3(double v[3])
{
    double n = sqrt(dot3(v, v));
    if (n > 0) {
        v[0] /= n;
        v[1] /= n;
        v[2] /= n;
    }
    return n;
}

void e3g_camera_intrinsics_fov(e3g_camera *cam, int width, int height, double fov_y)
{
    cam->width = width;
    cam->height = height;
    cam->fy = 0.5 * height / tan(0.5 * fov_y);
    cam->fx = cam->fy;
    cam->cx = 0.5 * width;
    cam->cy = 0.5 * height;
}

int e3g_camera_look_at(e3g_camera *cam, const double eye[3], const double target[3],
                       const double up[3], e3g_err *err)
{
    double z[3] = {target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]};
    double scale = fmax(sqrt(dot3(eye, eye)), 1.0);
    if (!(normalize3(z) > 1e-12 * scale))
        return e3g_fail(err, "camera look-at: eye and target coincide (expected distinct points)");
    /* x = forward x up points right; y = z x x then points down, opposite the world up. */
    double x[3];
    cross3(z, up, x);
    if (!(normalize3(x) > 1e-9 * fmax(sqrt(dot3(up, up)), 1e-300)))
        return e3g_fail(err, "camera look-at: up vector is zero or parallel to the viewing "
                             "direction (expected a direction across it)");
    double y[3];
    cross3(z, x, y);
    memcpy(cam->R, x, sizeof x);
    memcpy(cam->R + 3, y, sizeof y);
    memcpy(cam->R + 6, z, sizeof z);
    for (int r = 0; r < 3; r++)
        cam->t[r] = -dot3(cam->R + 3 * r, eye);
    return 0;
}

/* Max deviation of R R^T from I, and det R. */
static void rotation_error(const double R[9], double *orth, double *det)
{
    double e = 0;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            e = fmax(e, fabs(dot3(R + 3 * i, R + 3 * j) - (i == j)));
    double c[3];
    cross3(R, R + 3, c);
    *orth = e;
    *det = dot3(c, R + 6);
}

int e3g_camera_from_c2w(e3g_camera *cam, const double c2w[16], e3g_err *err)
{
    for (int i = 0; i < 16; i++)
        if (!isfinite(c2w[i]))
            return e3g_fail(err, "camera-to-world matrix: entry %d is not finite", i);
    if (c2w[12] != 0 || c2w[13] != 0 || c2w[14] != 0 || c2w[15] != 1)
        return e3g_fail(err, "camera-to-world matrix: last row is (%g %g %g %g), expected (0 0 0 1)",
                        c2w[12], c2w[13], c2w[14], c2w[15]);
    double Rc[9] = {c2w[0], c2w[1], c2w[2], c2w[4], c2w[5], c2w[6], c2w[8], c2w[9], c2w[10]};
    double orth, det;
    rotation_error(Rc, &orth, &det);
    if (orth > 1e-6 || fabs(det - 1) > 1e-6)
        return e3g_fail(err, "camera-to-world matrix: rotation part is not a rotation "
                             "(|R R^T - I| = %.3g, det = %.6g; expected orthonormal, det +1)",
                        orth, det);
    double C[3] = {c2w[3], c2w[7], c2w[11]};
    /* R = Rc^T, t = -Rc^T C. */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            cam->R[3 * i + j] = Rc[3 * j + i];
    for (int i = 0; i < 3; i++)
        cam->t[i] = -dot3(cam->R + 3 * i, C);
    return 0;
}

void e3g_camera_w2c(const e3g_camera *cam, double m[16])
{
    for (int i = 0; i < 3; i++) {
        m[4 * i + 0] = cam->R[3 * i + 0];
        m[4 * i + 1] = cam->R[3 * i + 1];
        m[4 * i + 2] = cam->R[3 * i + 2];
        m[4 * i + 3] = cam->t[i];
    }
    m[12] = m[13] = m[14] = 0;
    m[15] = 1;
}

void e3g_camera_center(const e3g_camera *cam, double c[3])
{
    const double *R = cam->R, *t = cam->t;
    for (int j = 0; j < 3; j++)
        c[j] = -(R[j] * t[0] + R[3 + j] * t[1] + R[6 + j] * t[2]);
}

void e3g_camera_c2w(const e3g_camera *cam, double m[16])
{
    double c[3];
    e3g_camera_center(cam, c);
    for (int i = 0; i < 3; i++) {
        m[4 * i + 0] = cam->R[0 + i];
        m[4 * i + 1] = cam->R[3 + i];
        m[4 * i + 2] = cam->R[6 + i];
        m[4 * i + 3] = c[i];
    }
    m[12] = m[13] = m[14] = 0;
    m[15] = 1;
}

void e3g_camera_to_cam(const e3g_camera *cam, const double pw[3], double pc[3])
{
    double p[3];
    for (int i = 0; i < 3; i++)
        p[i] = dot3(cam->R + 3 * i, pw) + cam->t[i];
    memcpy(pc, p, sizeof p);
}

int e3g_camera_project(const e3g_camera *cam, const double pw[3], double *u, double *v,
                       double *z)
{
    double pc[3];
    e3g_camera_to_cam(cam, pw, pc);
    *z = pc[2];
    if (!(pc[2] > 0))
        return 0;
    *u = cam->fx * pc[0] / pc[2] + cam->cx;
    *v = cam->fy * pc[1] / pc[2] + cam->cy;
    return 1;
}

void e3g_camera_pixel_ray(const e3g_camera *cam, double px, double py, double origin[3],
                          double dir[3])
{
    double dc[3] = {(px - cam->cx) / cam->fx, (py - cam->cy) / cam->fy, 1.0};
    normalize3(dc);
    const double *R = cam->R;
    for (int j = 0; j < 3; j++)
        dir[j] = R[j] * dc[0] + R[3 + j] * dc[1] + R[6 + j] * dc[2];
    e3g_camera_center(cam, origin);
}

void e3g_camera_scaled(const e3g_camera *cam, int s, e3g_camera *out)
{
    *out = *cam;
    out->width = cam->width * s;
    out->height = cam->height * s;
    out->fx = cam->fx * s;
    out->fy = cam->fy * s;
    out->cx = cam->cx * s;
    out->cy = cam->cy * s;
}

int e3g_camera_validate(const e3g_camera *cam, const char *what, e3g_err *err)
{
    if (cam->width <= 0 || cam->height <= 0 || cam->width > 65536 || cam->height > 65536)
        return e3g_fail(err, "%s: image size %dx%d, expected 1..65536 per side", what,
                        cam->width, cam->height);
    if (!(isfinite(cam->fx) && isfinite(cam->fy) && cam->fx > 0 && cam->fy > 0))
        return e3g_fail(err, "%s: focal lengths fx=%g fy=%g, expected finite and positive", what,
                        cam->fx, cam->fy);
    if (!(isfinite(cam->cx) && isfinite(cam->cy)))
        return e3g_fail(err, "%s: principal point (%g, %g) is not finite", what, cam->cx, cam->cy);
    for (int i = 0; i < 3; i++)
        if (!isfinite(cam->t[i]))
            return e3g_fail(err, "%s: translation is not finite", what);
    double orth, det;
    rotation_error(cam->R, &orth, &det);
    if (!(orth <= 1e-6 && fabs(det - 1) <= 1e-6))
        return e3g_fail(err, "%s: R is not a rotation (|R R^T - I| = %.3g, det = %.6g)", what,
                        orth, det);
    return 0;
}
