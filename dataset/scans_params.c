/* scans_params.c — the numbers of a scan subject: the per-subject random stream (splitmix64 seeds
 * a xoshiro256** from (seed, index), so a subject never depends on the thread that made it), the
 * random SMPL-X parameters of a synthetic subject (shape, mild standing pose, hands, jaw, eyes,
 * expression) and its look (clothes, colours, patterns, hair), the 123-number layout and the
 * smplx.json writer, and a novel pose (--pose P.json) read and put into a subject's parameters.
 * Does not pose or paint anything. */
#include "scans_internal.h"

#include "e3g_math.h"
#include "json_util.h"

#include <jansson.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- random numbers ---- */

void e3g_rng_seed(e3g_rng *r, uint64_t seed, uint64_t stream)
{
    uint64_t x = seed * 0xD1B54A32D192ED03ull ^ (stream + 0x8CB92BA72F3D8DD7ull);
    for (int i = 0; i < 4; i++)
        r->s[i] = e3g_splitmix64(&x);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

uint64_t e3g_rng_next(e3g_rng *r)
{
    uint64_t *s = r->s;
    uint64_t out = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return out;
}

double e3g_rng_uniform(e3g_rng *r)
{
    return (double)(e3g_rng_next(r) >> 11) * 0x1.0p-53;
}

double e3g_rng_range(e3g_rng *r, double lo, double hi)
{
    return lo + (hi - lo) * e3g_rng_uniform(r);
}

double e3g_rng_normal(e3g_rng *r)
{
    double u = 1.0 - e3g_rng_uniform(r), v = e3g_rng_uniform(r); /* u in (0, 1] */
    return sqrt(-2.0 * log(u)) * cos(2.0 * M_PI * v);
}

int e3g_rng_int(e3g_rng *r, int n)
{
    return (int)(e3g_rng_uniform(r) * n);
}

static double clipped_normal(e3g_rng *r, double sigma, double limit)
{
    double x = sigma * e3g_rng_normal(r);
    return x < -limit ? -limit : x > limit ? limit : x;
}

/* ---- parameters ---- */

/* body_pose holds joints 1..21; joint j's axis-angle starts at 3 (j - 1). */
static double *joint(e3g_scan_params *p, int j)
{
    return p->body_pose + 3 * (j - 1);
}

/* Arms from the T-pose down to 50-75 degrees below horizontal (left arm lies along +x, so it
 * turns about -z), a little forward or back, elbows bent forward 5-35 degrees. */
static void sample_arms(e3g_rng *r, e3g_scan_params *p)
{
    for (int side = 0; side < 2; side++) {
        double sign = side == 0 ? 1.0 : -1.0; /* left, right */
        double *sh = joint(p, 16 + side), *el = joint(p, 18 + side), *co = joint(p, 13 + side);
        sh[2] = -sign * e3g_rng_range(r, 0.85, 1.30);
        sh[1] = -sign * clipped_normal(r, 0.15, 0.3);
        sh[0] = clipped_normal(r, 0.08, 0.2);
        el[1] = -sign * e3g_rng_range(r, 0.08, 0.6);
        co[2] = -sign * clipped_normal(r, 0.05, 0.1);
        double *wr = joint(p, 20 + side);
        for (int k = 0; k < 3; k++)
            wr[k] = clipped_normal(r, 0.12, 0.25);
    }
}

/* Legs: a small stride (one forward, one back), a little apart, knees nearly straight (flexion bends the shank
 * back: +x rotation), feet turned slightly. */
static void sample_legs(e3g_rng *r, e3g_scan_params *p)
{
    double stride = clipped_normal(r, 0.12, 0.3); /* one leg forward, the other back */
    for (int side = 0; side < 2; side++) {
        double sign = side == 0 ? 1.0 : -1.0;
        double *hip = joint(p, 1 + side), *knee = joint(p, 4 + side), *ank = joint(p, 7 + side);
        hip[0] = sign * stride + clipped_normal(r, 0.03, 0.08);
        hip[2] = sign * e3g_rng_range(r, 0.0, 0.12);
        hip[1] = sign * clipped_normal(r, 0.08, 0.2);
        knee[0] = e3g_rng_range(r, 0.0, 0.25) + (hip[0] < 0 ? -hip[0] * 0.5 : 0.0);
        ank[0] = clipped_normal(r, 0.06, 0.15);
        ank[1] = sign * clipped_normal(r, 0.1, 0.2);
    }
}

void e3g_scan_params_sample(e3g_rng *r, e3g_scan_params *p)
{
    memset(p, 0, sizeof *p);
    p->scale = 1.0;
    p->source_scale = 1.0;
    for (int i = 0; i < 10; i++)
        p->betas[i] = clipped_normal(r, 1.0, 2.0);
    for (int i = 0; i < 10; i++)
        p->expression[i] = clipped_normal(r, 0.6, 1.5);
    p->global_orient[1] = e3g_rng_range(r, -0.35, 0.35); /* turned a little left or right */
    p->global_orient[0] = clipped_normal(r, 0.03, 0.08);
    static const int spine[] = {3, 6, 9, 12, 15};
    for (size_t k = 0; k < E3G_ARRAY_LEN(spine); k++)
        for (int a = 0; a < 3; a++)
            joint(p, spine[k])[a] = clipped_normal(r, k >= 3 ? 0.10 : 0.05, 0.2);
    sample_arms(r, p);
    sample_legs(r, p);
    for (int i = 0; i < 12; i++) {
        p->left_hand_pose[i] = clipped_normal(r, 0.6, 1.5);
        p->right_hand_pose[i] = clipped_normal(r, 0.6, 1.5);
    }
    p->jaw_pose[0] = e3g_rng_range(r, 0.0, 0.25);
    for (int a = 0; a < 2; a++) {
        p->leye_pose[a] = clipped_normal(r, 0.05, 0.12);
        p->reye_pose[a] = p->leye_pose[a]; /* eyes look the same way */
    }
}

/* ---- the look ---- */

static void set_rgb(float *c, double r, double g, double b)
{
    c[0] = (float)r, c[1] = (float)g, c[2] = (float)b;
}

/* HSV with h in turns. */
static void hsv(float *c, double h, double s, double v)
{
    h = (h - floor(h)) * 6.0;
    int i = (int)h;
    double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    double rgb[6][3] = {{v, t, p}, {q, v, p}, {p, v, t}, {p, q, v}, {t, p, v}, {v, p, q}};
    set_rgb(c, rgb[i % 6][0], rgb[i % 6][1], rgb[i % 6][2]);
}

static void sample_fabric(e3g_rng *r, e3g_fabric *f, double dark_bias)
{
    hsv(f->base, e3g_rng_uniform(r), e3g_rng_range(r, 0.15, 0.85),
        e3g_rng_range(r, 0.2, 0.95) * (1.0 - dark_bias));
    int contrast = e3g_rng_int(r, 2);
    if (contrast)
        hsv(f->second, e3g_rng_uniform(r), e3g_rng_range(r, 0.0, 0.6), e3g_rng_range(r, 0.7, 1.0));
    else
        for (int k = 0; k < 3; k++)
            f->second[k] = f->base[k] * 0.45f;
    double u = e3g_rng_uniform(r);
    f->pattern = u < 0.45 ? PAT_PLAIN : u < 0.75 ? PAT_STRIPES : PAT_CHECKS;
    f->period = e3g_rng_range(r, 0.025, 0.09);
}

/* Skin tones from light to deep brown, with a little jitter. */
static void sample_skin(e3g_rng *r, float *skin)
{
    static const double tones[][3] = {
        {0.96, 0.80, 0.69}, {0.92, 0.74, 0.60}, {0.86, 0.66, 0.52}, {0.78, 0.57, 0.42},
        {0.66, 0.46, 0.32}, {0.52, 0.35, 0.24}, {0.40, 0.27, 0.19}, {0.30, 0.20, 0.14},
    };
    const double *t = tones[e3g_rng_int(r, (int)E3G_ARRAY_LEN(tones))];
    double j = e3g_rng_range(r, 0.95, 1.05);
    set_rgb(skin, t[0] * j, t[1] * j, t[2] * j);
}

static void sample_hair(e3g_rng *r, float *hair)
{
    static const double colours[][3] = {
        {0.05, 0.04, 0.04}, {0.16, 0.10, 0.06}, {0.30, 0.19, 0.10}, {0.55, 0.40, 0.22},
        {0.80, 0.66, 0.40}, {0.50, 0.18, 0.08}, {0.62, 0.62, 0.60}, {0.10, 0.07, 0.05},
    };
    const double *c = colours[e3g_rng_int(r, (int)E3G_ARRAY_LEN(colours))];
    set_rgb(hair, c[0], c[1], c[2]);
}

void e3g_look_sample(e3g_rng *r, e3g_look *look)
{
    memset(look, 0, sizeof *look);
    sample_skin(r, look->skin);
    sample_hair(r, look->hair);
    set_rgb(look->lips, look->skin[0] * 0.80 + 0.12, look->skin[1] * 0.55, look->skin[2] * 0.55);
    hsv(look->iris, e3g_rng_range(r, 0.05, 0.6), e3g_rng_range(r, 0.3, 0.8),
        e3g_rng_range(r, 0.2, 0.6));
    sample_fabric(r, &look->shirt, 0.0);
    sample_fabric(r, &look->legs, 0.3);
    sample_fabric(r, &look->shoes, 0.5);
    look->shoes.pattern = PAT_PLAIN;
    look->sleeves = e3g_rng_int(r, 2) ? SLEEVE_LONG : SLEEVE_SHORT;
    double u = e3g_rng_uniform(r);
    look->legwear = u < 0.5 ? LEGS_TROUSERS : u < 0.75 ? LEGS_SKIRT : LEGS_SHORTS;
    u = e3g_rng_uniform(r);
    look->hairstyle = u < 0.4 ? HAIR_SHORT : u < 0.7 ? HAIR_BOB : HAIR_LONG;
    look->hair_thickness = e3g_rng_range(r, 0.015, 0.04);
    look->skirt_length = e3g_rng_range(r, -0.25, 0.35);
    look->skirt_flare = e3g_rng_range(r, 0.08, 0.3);
}

/* ---- the 123 numbers and smplx.json ---- */

typedef struct param_field {
    const char *name;
    size_t offset;
    int n;
} param_field;

#define FIELD(name, n) {#name, offsetof(e3g_scan_params, name), n}
static const param_field fields[] = {
    FIELD(scale, 1), FIELD(transl, 3), FIELD(global_orient, 3), FIELD(body_pose, 63),
    FIELD(betas, 10), FIELD(left_hand_pose, 12), FIELD(right_hand_pose, 12), FIELD(jaw_pose, 3),
    FIELD(leye_pose, 3), FIELD(reye_pose, 3), FIELD(expression, 10),
};

static const double *field_ptr(const e3g_scan_params *p, const param_field *f)
{
    return (const double *)((const char *)p + f->offset);
}

void e3g_scan_params_pack(const e3g_scan_params *p, double out[E3G_SCANS_NPARAMS])
{
    int k = 0;
    for (size_t i = 0; i < E3G_ARRAY_LEN(fields); i++)
        for (int j = 0; j < fields[i].n; j++)
            out[k++] = field_ptr(p, &fields[i])[j];
}

void e3g_scan_params_to_pose(const e3g_scan_params *p, e3g_pose_params *pose)
{
    double flat[E3G_SCANS_NPARAMS];
    e3g_scan_params_pack(p, flat);
    e3g_pose_params_from_123(flat, pose); /* the one reader of the 123 numbers (core/body) */
}

static json_t *numbers(const double *x, int n)
{
    json_t *a = json_array();
    for (int i = 0; i < n; i++)
        json_array_append_new(a, json_real(x[i]));
    return a;
}

int e3g_scan_params_write_json(const char *path, const char *id, const char *source,
                               const e3g_scan_params *p, e3g_err *err)
{
    json_t *root = json_object();
    json_object_set_new(root, "id", json_string(id));
    json_object_set_new(root, "source", json_string(source));
    for (size_t i = 0; i < E3G_ARRAY_LEN(fields); i++)
        json_object_set_new(root, fields[i].name, numbers(field_ptr(p, &fields[i]), fields[i].n));
    double flat[E3G_SCANS_NPARAMS];
    e3g_scan_params_pack(p, flat);
    json_object_set_new(root, "params_123", numbers(flat, E3G_SCANS_NPARAMS));
    json_object_set_new(root, "hand_pca", json_integer(E3G_SCANS_HAND_PCA));
    json_object_set_new(root, "flat_hand_mean", json_false());
    json_object_set_new(root, "source_scale", json_real(p->source_scale));
    json_object_set_new(root, "source_transl", numbers(p->source_transl, 3));
    int rc = e3g_json_write_atomic(path, root, JSON_INDENT(1) | JSON_PRESERVE_ORDER |
                                   JSON_REAL_PRECISION(17), err);
    json_decref(root);
    return rc;
}

/* ---- a novel pose (--pose P.json) ---- */

/* What e3g_pose_params_load_json cannot say: which keys P has, and the keys P may not have. */
static int check_pose_keys(const char *path, const json_t *root, e3g_scan_pose *pose,
                           e3g_err *err)
{
    if (!json_is_object(root))
        return 0; /* e3g_pose_params_load_json names it */
    if (json_object_get(root, "betas"))
        return e3g_fail(err, "%s: key 'betas': a novel pose keeps each subject's own shape; "
                        "remove betas from the pose file", path);
    const json_t *pca = json_object_get(root, "hand_pca");
    const json_t *flat = json_object_get(root, "flat_hand_mean");
    pose->has_left_hand = json_object_get(root, "left_hand_pose") != NULL;
    pose->has_right_hand = json_object_get(root, "right_hand_pose") != NULL;
    pose->has_expression = json_object_get(root, "expression") != NULL;
    if ((pose->has_left_hand || pose->has_right_hand || pca) &&
        !(json_is_integer(pca) && json_integer_value(pca) == E3G_SCANS_HAND_PCA))
        return e3g_fail(err, "%s: key 'hand_pca': hand poses of scan subjects are %d PCA "
                        "coefficients (as smplx.json stores them): give left_hand_pose / "
                        "right_hand_pose as %d numbers with \"hand_pca\": %d, or leave the hand "
                        "keys out to keep each subject's own hands", path, E3G_SCANS_HAND_PCA,
                        E3G_SCANS_HAND_PCA, E3G_SCANS_HAND_PCA);
    if (flat && !json_is_false(flat))
        return e3g_fail(err, "%s: key 'flat_hand_mean': scan subjects' hands add hands_mean "
                        "(smplx.json has flat_hand_mean false); omit it or set it false", path);
    return 0;
}

int e3g_scan_pose_load(const char *path, e3g_scan_pose *pose, e3g_err *err)
{
    memset(pose, 0, sizeof *pose);
    json_t *root = json_load_file(path, JSON_REJECT_DUPLICATES, NULL);
    int rc = root ? check_pose_keys(path, root, pose, err) : 0;
    json_decref(root);
    e3g_pose_params pp;
    if (rc == 0 && e3g_pose_params_load_json(path, &pp, err) != 0)
        rc = -1;
    if (rc == 0 && pp.n_expression > E3G_SCANS_NEXPR)
        rc = e3g_fail(err, "%s: key 'expression': expected at most %d numbers (smplx.json holds "
                      "%d), got %d", path, E3G_SCANS_NEXPR, E3G_SCANS_NEXPR, pp.n_expression);
    if (rc != 0) {
        memset(pose, 0, sizeof *pose);
        return -1;
    }
    memcpy(pose->global_orient, pp.global_orient, sizeof pose->global_orient);
    memcpy(pose->body_pose, pp.body_pose, sizeof pose->body_pose);
    memcpy(pose->jaw_pose, pp.jaw_pose, sizeof pose->jaw_pose);
    memcpy(pose->leye_pose, pp.leye_pose, sizeof pose->leye_pose);
    memcpy(pose->reye_pose, pp.reye_pose, sizeof pose->reye_pose);
    memcpy(pose->transl, pp.transl, sizeof pose->transl);
    memcpy(pose->left_hand_pose, pp.left_hand_pose, sizeof pose->left_hand_pose);
    memcpy(pose->right_hand_pose, pp.right_hand_pose, sizeof pose->right_hand_pose);
    memcpy(pose->expression, pp.expression, sizeof pose->expression); /* zeros past n */
    return 0;
}

void e3g_scan_pose_apply(const e3g_scan_pose *pose, e3g_scan_params *p)
{
    memcpy(p->global_orient, pose->global_orient, sizeof p->global_orient);
    memcpy(p->body_pose, pose->body_pose, sizeof p->body_pose);
    memcpy(p->jaw_pose, pose->jaw_pose, sizeof p->jaw_pose);
    memcpy(p->leye_pose, pose->leye_pose, sizeof p->leye_pose);
    memcpy(p->reye_pose, pose->reye_pose, sizeof p->reye_pose);
    memcpy(p->transl, pose->transl, sizeof p->transl);
    if (pose->has_left_hand)
        memcpy(p->left_hand_pose, pose->left_hand_pose, sizeof p->left_hand_pose);
    if (pose->has_right_hand)
        memcpy(p->right_hand_pose, pose->right_hand_pose, sizeof p->right_hand_pose);
    if (pose->has_expression)
        memcpy(p->expression, pose->expression, sizeof p->expression);
}
