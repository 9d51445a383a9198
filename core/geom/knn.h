/* knn.h — exact nearest-neighbour queries with Embree's rtcPointQuery, as a library for bake,
 * train and export: k nearest points of a point set (an Embree user geometry of points whose
 * callback keeps a k-heap and shrinks the query radius, so the BVH prunes), and the closest point
 * on a triangle mesh (a user geometry of triangles, the exact closest point in double).
 *
 * Exactness and determinism: Embree's BVH is in float, so boxes are rounded outward and the
 * pruning radius carries a small margin; every candidate is then measured in double against the
 * double query point. Answers are exact sets under the order (squared distance, index): among
 * equal distances the lower index wins. So results equal a brute force over the same double
 * formula bit for bit, and do not depend on the BVH's shape or on the thread count. */
#ifndef E3G_KNN_H
#define E3G_KNN_H

#include "e3g.h"
#include "embree_device.h"

#define E3G_KNN_MAX_K 64

/* ---- k nearest points ----------------------------------------------------------------------- */

typedef struct e3g_knn e3g_knn;

/* An index over n points (n x 3, copied). dev: a device to share, or NULL to own one.
 * Errors: n < 1, non-finite coordinates (naming the point), Embree failures. */
e3g_knn *e3g_knn_new(e3g_embree *dev, const double *points, int64_t n, e3g_err *err);
void e3g_knn_free(e3g_knn *t);
int64_t e3g_knn_count(const e3g_knn *t);

/* The min(k, n) nearest points to q, sorted by (squared distance, index): idx[0..] and their
 * squared distances d2[0..] (d2 may be NULL). Returns how many were written. 1 <= k <= MAX_K. */
int e3g_knn_query(const e3g_knn *t, const double q[3], int k, int32_t *idx, double *d2);

/* The same answer, found faster when q is near the cursor's previous query: the cursor (zeroed
 * before first use, one per thread) keeps the last answer, whose points seed the search. The
 * result never depends on the cursor. */
typedef struct e3g_knn_cursor {
    int n;
    int32_t idx[E3G_KNN_MAX_K];
} e3g_knn_cursor;
int e3g_knn_query_from(const e3g_knn *t, e3g_knn_cursor *cur, const double q[3], int k,
                       int32_t *idx, double *d2);

/* e3g_knn_query for nq points (nq x 3), in parallel (e3g_parallel_for): row i of idx / d2
 * (nq x k) holds query i's answer; when n < k the tail of a row is idx -1, d2 INFINITY.
 * Returns 0, or -1 for a bad k. */
int e3g_knn_query_many(const e3g_knn *t, const double *q, int64_t nq, int k, int32_t *idx,
                       double *d2, e3g_err *err);

/* For every indexed point i, its k nearest OTHER points (i itself excluded by index; duplicates
 * of i at distance 0 count as others), rows as e3g_knn_query_many. */
int e3g_knn_query_self(const e3g_knn *t, int k, int32_t *idx, double *d2, e3g_err *err);

/* For every point of pts (n x 3), its k nearest OTHER points, the same rows as
 * e3g_knn_query_self over the same points (bit for bit: same double formula, same (d2, index)
 * order), found with a uniform grid built in this call (counting-sorted cubic cells, crowded
 * blocks refined; each query searching the 3 x 3 x 3 cells around its own, widened until the
 * distance to the searched region's boundary exceeds the k-th distance; sets of crowded
 * duplicates go to a column grid): for point sets that move every call (posed Gaussians), where
 * building a BVH costs more than the queries. Parallel, deterministic.
 * 1 <= k <= 8, n >= 1 (rows of points with fewer than k others end with idx -1, d2 INFINITY).
 * Errors: bad k or n, non-finite coordinates (naming the point). */
int e3g_knn_self_grid(const double *pts, int64_t n, int k, int32_t *idx, double *d2,
                      e3g_err *err);

/* The grid's scratch, kept between calls so that repeated calls (every training step) reuse
 * their pages instead of touching fresh ones; grown to the largest n seen. One per thread at a
 * time. e3g_knn_self_grid keeps one per calling thread itself (never freed). */
typedef struct e3g_knn_grid_ws e3g_knn_grid_ws;
e3g_knn_grid_ws *e3g_knn_grid_ws_new(void);
void e3g_knn_grid_ws_free(e3g_knn_grid_ws *ws);

/* e3g_knn_self_grid with the scratch of ws; idx may be NULL too (only d2 wanted). The float
 * variant takes the points to double exactly: the same rows as e3g_knn_self_grid over the
 * doubles of pts. */
int e3g_knn_self_grid_ws(e3g_knn_grid_ws *ws, const double *pts, int64_t n, int k,
                         int32_t *idx, double *d2, e3g_err *err);
int e3g_knn_self_grid_wsf(e3g_knn_grid_ws *ws, const float *pts, int64_t n, int k,
                          int32_t *idx, double *d2, e3g_err *err);

/* ---- closest point on triangles ------------------------------------------------------------- */

typedef struct e3g_closest e3g_closest;

typedef struct e3g_closest_hit {
    int32_t face;     /* triangle index, -1 if the mesh is empty */
    double bary[3];   /* weights of the triangle's vertices faces[face][0..2] */
    double point[3];  /* the closest point */
    double d2;        /* its squared distance to the query */
} e3g_closest_hit;

/* An index over nf triangles (faces nf x 3 into verts nv x 3; both copied). Degenerate triangles
 * are allowed (their closest point is that of the segment or point they collapse to). */
e3g_closest *e3g_closest_new(e3g_embree *dev, const double *verts, int64_t nv,
                             const int32_t *faces, int64_t nf, e3g_err *err);
void e3g_closest_free(e3g_closest *c);

/* The closest point of the mesh to p; among triangles at equal distance the lowest index. */
void e3g_closest_query(const e3g_closest *c, const double p[3], e3g_closest_hit *hit);
/* The same answer, found faster when p is near the previous query: *prev_face (-1 at first)
 * is the previous answer's triangle, whose distance starts the search; updated to this one. */
void e3g_closest_query_near(const e3g_closest *c, int32_t *prev_face, const double p[3],
                            e3g_closest_hit *hit);
/* For np points (np x 3), in parallel. */
void e3g_closest_query_many(const e3g_closest *c, const double *p, int64_t np,
                            e3g_closest_hit *hits);

/* The exact closest point of triangle (a, b, c) to p, in double: writes the point and the
 * barycentric weights (wa, wb, wc) that give it, and returns the squared distance. This is the
 * formula the index uses, exposed so brute-force checks use the same arithmetic. */
double e3g_closest_on_triangle(const double p[3], const double a[3], const double b[3],
                               const double c[3], double point[3], double bary[3]);

#endif
