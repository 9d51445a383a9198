/* camera.h — the project's pinhole camera, OpenCV convention: camera x right, y down, z forward.
 * World to camera: x_c = R x_w + t (R row-major). A camera point projects to
 *   u = fx * x / z + cx,   v = fy * y / z + cy,
 * in pixel units where pixel (i, j) covers [i, i+1) x [j, j+1), so its centre is (i + 0.5, j + 0.5)
 * (with cx = W/2 this is the reference Gaussian rasterizer's convention). Used by the mesh
 * renderer, the views stage (cameras.json holds intrinsics and camera-to-world) and the splat
 * rasterizer. Matrices handed in or out are 4x4 row-major homogeneous transforms. */
#ifndef E3G_CAMERA_H
#define E3G_CAMERA_H

#include "e3g.h"

typedef struct e3g_camera {
    int width, height;       /* image size in pixels */
    double fx, fy, cx, cy;   /* intrinsics in pixels */
    double R[9];             /* world-to-camera rotation, row-major; rows are the camera axes */
    double t[3];             /* world-to-camera translation */
} e3g_camera;

/* Intrinsics from a vertical field of view (radians, in (0, pi)): fy = fx = (H/2) / tan(fov/2),
 * cx = W/2, cy = H/2. Leaves R and t alone. */
void e3g_camera_intrinsics_fov(e3g_camera *cam, int width, int height, double fov_y);

/* Places the camera at `eye` looking at `target`; `up` is the world direction that should appear
 * upwards in the image (it maps to -y in camera space, the y-down convention). Fails without
 * changing cam when eye == target or up is parallel to the viewing direction. */
int e3g_camera_look_at(e3g_camera *cam, const double eye[3], const double target[3],
                       const double up[3], e3g_err *err);

/* Extrinsics from a camera-to-world matrix (the form cameras.json stores). Its upper 3x3 must be a
 * rotation (orthonormal, det +1, within 1e-6) and its last row (0 0 0 1); otherwise fails naming
 * what is wrong, without changing cam. */
int e3g_camera_from_c2w(e3g_camera *cam, const double c2w[16], e3g_err *err);
void e3g_camera_w2c(const e3g_camera *cam, double m[16]);
void e3g_camera_c2w(const e3g_camera *cam, double m[16]);

/* Camera centre in world coordinates (-R^T t). */
void e3g_camera_center(const e3g_camera *cam, double c[3]);
/* World point to camera coordinates. */
void e3g_camera_to_cam(const e3g_camera *cam, const double pw[3], double pc[3]);

/* Projects a world point: *z is its camera depth; (u, v) is set only when z > 0, and the return
 * value says whether it was (1: in front of the camera, 0: on or behind the camera plane). */
int e3g_camera_project(const e3g_camera *cam, const double pw[3], double *u, double *v,
                       double *z);

/* The ray through image point (px, py) (pixel units; a pixel centre is i + 0.5): origin is the
 * camera centre, dir a unit vector in world coordinates. */
void e3g_camera_pixel_ray(const e3g_camera *cam, double px, double py, double origin[3],
                          double dir[3]);

/* The same view at `s` times the resolution (supersampling): width, height, fx, fy, cx, cy scaled
 * by s, so image point (px, py) of cam is image point (s px, s py) of out. */
void e3g_camera_scaled(const e3g_camera *cam, int s, e3g_camera *out);

/* Checks that the camera can be used: positive size (at most 65536 per side), finite positive
 * focal lengths, finite principal point and an orthonormal R. `what` names it in the message. */
int e3g_camera_validate(const e3g_camera *cam, const char *what, e3g_err *err);

#endif
