/* synth_head.c — the synthetic body's head: an implicit surface (smooth union of ellipsoids for
 * cranium, face, jaw, cheekbones, brows, lips, chin and ears; a tapered capsule for the nose;
 * eye sockets carved out and eyeballs set in), sampled as a sphere-like ring grid by casting a
 * ray from the head centre for every vertex. Poles at the crown and under the jaw, seam at the
 * back; rings are dense over the face and one ring runs along the mouth line, where a crease
 * is cut so that opening the jaw parts the lips. */
#include "synth_parts.h"

#include "synth_tube.h"

#include "e3g.h"

#include <math.h>
#include <stdlib.h>

/* All feature geometry in metres for a 1.70 m body, relative to the head centre. */

static double len3(double x, double y, double z)
{
    return sqrt(x * x + y * y + z * z);
}

/* Ellipsoid: exact zero set, distance scaled by the smallest radius (a bound, good enough to
 * blend with). */
static double ellipsoid(const double q[3], double cx, double cy, double cz, double rx, double ry,
                        double rz)
{
    double k = len3((q[0] - cx) / rx, (q[1] - cy) / ry, (q[2] - cz) / rz);
    double rmin = fmin(rx, fmin(ry, rz));
    return (k - 1.0) * rmin;
}

/* Capsule whose radius goes linearly from ra (at a) to rb (at b). */
static double tapered(const double q[3], const double a[3], const double b[3], double ra, double rb)
{
    double ba[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double pa[3] = {q[0] - a[0], q[1] - a[1], q[2] - a[2]};
    double h = (pa[0] * ba[0] + pa[1] * ba[1] + pa[2] * ba[2]) /
               (ba[0] * ba[0] + ba[1] * ba[1] + ba[2] * ba[2]);
    h = h < 0 ? 0 : h > 1 ? 1 : h;
    return len3(pa[0] - h * ba[0], pa[1] - h * ba[1], pa[2] - h * ba[2]) - (ra + h * (rb - ra));
}

/* Polynomial smooth minimum of blend width k. */
static double smin(double a, double b, double k)
{
    double h = fmax(k - fabs(a - b), 0.0) / k;
    return fmin(a, b) - h * h * k * 0.25;
}

static double smax(double a, double b, double k)
{
    return -smin(-a, -b, k);
}

/* Signed field of the head (negative inside), q in head coordinates (metres, 1.70 m body). */
static double head_field(const double q[3])
{
    double m[3] = {fabs(q[0]), q[1], q[2]}; /* left/right symmetric features */
    double d = ellipsoid(q, 0, 0.012, -0.012, 0.074, 0.106, 0.098);                 /* cranium */
    d = smin(d, ellipsoid(q, 0, -0.040, 0.020, 0.060, 0.066, 0.074), 0.040);        /* face */
    d = smin(d, ellipsoid(m, 0.046, -0.060, -0.006, 0.020, 0.028, 0.034), 0.030);   /* jaw angle */
    d = smin(d, ellipsoid(q, 0, -0.092, 0.070, 0.022, 0.017, 0.019), 0.020);        /* chin */
    d = smin(d, ellipsoid(m, 0.040, -0.010, 0.056, 0.028, 0.020, 0.030), 0.020);    /* cheekbone */
    d = smin(d, ellipsoid(m, 0.030, 0.029, 0.079, 0.026, 0.011, 0.013), 0.020);     /* brow */
    d = smax(d, -ellipsoid(m, 0.032, 0.011, 0.102, 0.019, 0.015, 0.018), 0.012);    /* socket */
    double eye = len3(m[0] - E3G_SYNTH_EYE_X, m[1] - E3G_SYNTH_EYE_Y, m[2] - E3G_SYNTH_EYE_Z);
    d = smin(d, eye - 0.0125, 0.004);                                                /* eyeball */
    static const double na[3] = {0, 0.004, 0.089}, nb[3] = {0, -0.035, 0.111};
    d = smin(d, tapered(q, na, nb, 0.0075, 0.0125), 0.010);                          /* nose */
    d = smin(d, len3(m[0] - 0.013, m[1] + 0.040, m[2] - 0.098) - 0.0085, 0.006);    /* nostril */
    d = smin(d, ellipsoid(q, 0, -0.0525, 0.097, 0.024, 0.0075, 0.011), 0.008);      /* upper lip */
    d = smin(d, ellipsoid(q, 0, -0.0665, 0.094, 0.021, 0.0080, 0.011), 0.008);      /* lower lip */
    d = smin(d, ellipsoid(m, 0.075, -0.004, -0.008, 0.016, 0.030, 0.020), 0.010);   /* ear */
    d = smax(d, -ellipsoid(m, 0.092, -0.002, -0.004, 0.008, 0.016, 0.010), 0.008); /* concha */
    return d;
}

/* Outermost crossing of the surface along the ray from the centre: march in from outside,
 * then bisect. */
static double raycast(const double dir[3])
{
    const double far = 0.24, step = 0.0015;
    double t = far;
    for (; t > 0.0; t -= step) {
        double q[3] = {t * dir[0], t * dir[1], t * dir[2]};
        if (head_field(q) < 0.0)
            break;
    }
    double lo = t, hi = t + step;
    for (int it = 0; it < 40; it++) {
        double mid = 0.5 * (lo + hi), q[3] = {mid * dir[0], mid * dir[1], mid * dir[2]};
        if (head_field(q) < 0.0)
            lo = mid;
        else
            hi = mid;
    }
    return 0.5 * (lo + hi);
}

static void direction(double phi, double alpha, double d[3])
{
    d[0] = cos(phi) * sin(alpha);
    d[1] = sin(phi);
    d[2] = cos(phi) * cos(alpha);
}

/* Texture density of the head chart relative to the body's: faces deserve detail. */
#define FACE_UV_SCALE 1.9

#define MOUTH_Y -0.0595   /* mouth line height, between the lips */
#define MOUTH_HALFW 0.025 /* half width of the mouth */
#define MOUTH_DEPTH 0.008 /* depth of the crease between the lips */

/* Elevation of the ray that meets the mouth line at the front: bisection on the ray's hit. */
static double mouth_phi(void)
{
    double lo = -1.2, hi = 0.0;
    for (int it = 0; it < 50; it++) {
        double mid = 0.5 * (lo + hi), d[3];
        direction(mid, 0.0, d);
        if (raycast(d) * d[1] < MOUTH_Y)
            lo = mid;
        else
            hi = mid;
    }
    return 0.5 * (lo + hi);
}

typedef struct head_ctx {
    const e3g_synth_skel *sk;
    int nr, nu;
    double *phi;   /* per ring, -pi/2 .. pi/2 */
    double *alpha; /* per column, 0 = front */
    int ring_mouth;
    double phi_mouth;
} head_ctx;

/* Ring elevations (degrees): sparse under the jaw and over the crown, about 2.5 degrees over
 * the face, and three rings 1.25 degrees apart on the mouth line. Returns the ring count. */
static int make_rings(double phi_m, double *phi, int *ring_mouth)
{
    static const double bottom[] = {-90, -77, -67, -59, -53};
    static const double top[] = {40, 47, 54, 61, 68, 75, 82, 90};
    int n = 0;
    for (size_t i = 0; i < E3G_ARRAY_LEN(bottom); i++)
        phi[n++] = bottom[i];
    double pm = phi_m * 180.0 / M_PI, lo = -48.0, hi = 35.0, step = 2.5;
    double below = pm - 2.5, above = pm + 2.5;
    int nlo = (int)ceil((below - lo) / step), nhi = (int)ceil((hi - above) / step);
    for (int i = 0; i <= nlo; i++)
        phi[n++] = lo + (below - lo) * i / nlo;
    *ring_mouth = n + 1;
    phi[n++] = pm - 1.25;
    phi[n++] = pm;
    phi[n++] = pm + 1.25;
    for (int i = 0; i <= nhi; i++)
        phi[n++] = above + (hi - above) * i / nhi;
    for (size_t i = 0; i < E3G_ARRAY_LEN(top); i++)
        phi[n++] = top[i];
    for (int i = 0; i < n; i++)
        phi[i] *= M_PI / 180.0;
    return n;
}

/* Column angles: twice the average density at the front, half at the back (seam). */
static double column_alpha(int i, int nu)
{
    double t = 2.0 * i / nu - 1.0;
    return M_PI * t * (0.5 + 0.5 * t * t);
}

/* How deep the lip crease is cut at (ring, column): full inside the mouth, fading at the
 * corners, zero away from the mouth ring. */
static double crease(const head_ctx *h, int k, double alpha)
{
    if (k != h->ring_mouth)
        return 0.0;
    double w = fabs(alpha) * 0.105; /* arc length across the face */
    return MOUTH_DEPTH * e3g_smoothstep(MOUTH_HALFW + 0.004, MOUTH_HALFW - 0.010, w) +
           0.0008 * e3g_smoothstep(MOUTH_HALFW + 0.020, MOUTH_HALFW, w);
}

static void head_eval(const void *ctx, int k, int i, double pos[3], double axis[3])
{
    const head_ctx *h = ctx;
    const double *c = h->sk->head_c, s = h->sk->s;
    double d[3];
    direction(h->phi[k], h->alpha[i], d);
    double r = raycast(d) - crease(h, k, h->alpha[i]);
    for (int j = 0; j < 3; j++) {
        pos[j] = c[j] + s * r * d[j];
        axis[j] = c[j];
    }
}

static void to_body(const e3g_synth_skel *sk, double x, double y, double z, double out[3])
{
    out[0] = sk->head_c[0] + sk->s * x;
    out[1] = sk->head_c[1] + sk->s * y;
    out[2] = sk->head_c[2] + sk->s * z;
}

static void landmarks(const e3g_synth_skel *sk, const head_ctx *h, e3g_synth_face *face)
{
    double d[3];
    direction(h->phi_mouth, 0.0, d);
    double r = raycast(d);
    to_body(sk, r * d[0], r * d[1], r * d[2], face->mouth);
    face->mouth_halfw = MOUTH_HALFW * sk->s;
}

void e3g_synth_add_head(e3g_smesh *m, const e3g_synth_skel *sk, e3g_synth_face *face)
{
    head_ctx h = {.sk = sk, .nu = 60};
    double phi[96];
    h.phi_mouth = mouth_phi();
    h.nr = make_rings(h.phi_mouth, phi, &h.ring_mouth);
    h.phi = phi;
    h.alpha = e3g_malloc((size_t)h.nu * sizeof(double));
    for (int i = 0; i < h.nu; i++)
        h.alpha[i] = column_alpha(i, h.nu);
    face->shell = e3g_smesh_add_shell(m, E3G_SHELL_HEAD, 0, -1, h.nr, h.nu, FACE_UV_SCALE,
                                      head_eval, &h);
    face->ring_mouth = h.ring_mouth;
    landmarks(sk, &h, face);
    free(h.alpha);
}

double e3g_synth_jaw_factor(const e3g_smesh *m, const e3g_synth_skel *sk,
                            const e3g_synth_face *face, int v)
{
    if (m->vshell[v] != face->shell)
        return 0.0;
    const double *p = &m->v[3 * v];
    double qx = fabs(p[0] - sk->head_c[0]) / sk->s, qy = (p[1] - sk->head_c[1]) / sk->s;
    double qz = (p[2] - sk->head_c[2]) / sk->s, zm = (face->mouth[2] - sk->head_c[2]) / sk->s;
    int rk = m->ring[v], rm = face->ring_mouth;
    double by_ring = rk < rm ? 1.0 : rk == rm ? 0.5 : 0.0;
    /* The jawline rises from the mouth corners back toward the ear. */
    double line = MOUTH_Y + 0.45 * (zm - qz);
    double by_line = e3g_smoothstep(line + 0.008, line - 0.008, qy) *
                     e3g_smoothstep(-0.035, -0.005, qz);
    double near_mouth = e3g_smoothstep(MOUTH_HALFW + 0.012, MOUTH_HALFW - 0.004, qx) *
                        e3g_smoothstep(0.05, 0.08, qz);
    return near_mouth * by_ring + (1.0 - near_mouth) * by_line;
}
