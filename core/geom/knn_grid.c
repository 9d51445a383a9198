/* knn_grid.c — exact k nearest OTHER points of a point set by a uniform grid built per call
 * (knn.h, e3g_knn_self_grid): for point sets that move every call (posed Gaussians), where an
 * Embree BVH costs more to build than the queries. The grid is one of columns: square cells over
 * the two axes across the box's longest one, each column's points sorted along that axis by
 * (coordinate, index). A query searches rings of columns outward from its own, in each column
 * walking both ways from its own coordinate until the distance along the axis alone exceeds its
 * k-th best, and stops once a conservative lower bound of the next ring does. Candidates are
 * measured with knn.c's double formula and ranked by (squared distance, index), so rows equal
 * e3g_knn_query_self's bit for bit, for any thread count.
 * Not here: queries from points outside the set, k > 8. */
#include "knn.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GRID_MAX_K 8
#define QUERY_CHUNK 512
#define SORT_CHUNK 256
/* The cell edge: first that of cubic cells over the box, CELLS_PER_POINT per point; when the
 * points fill only part of the box (a surface in 3D), its cubes hold more than REFINE_OCCUPANCY
 * points on average and the edge is refined once towards TARGET_OCCUPANCY. Columns: at most
 * MAX_COLS_PER_POINT per point (the column table is int32). */
#define CELLS_PER_POINT 2.0
#define REFINE_OCCUPANCY 4.0
#define TARGET_OCCUPANCY 2.0
#define MAX_COLS_PER_POINT 2.0
#define MAX_COLS ((int64_t)1 << 28)

typedef struct grid {
    int64_t n;
    int s, u, v;      /* the sorting axis (longest extent) and the column axes */
    int64_t dims[3];  /* columns along u and v; dims[s] = 1 */
    int64_t ncols;
    double lo[3], ext[3];
    double h, inv;    /* cell edge, 1 / h */
    double tol;       /* bound on the error of a cell edge against the points assigned to it */
    int32_t *start;   /* ncols + 1: column c holds sorted positions start[c]..start[c + 1] */
    double *p;        /* n x 3, in column order, along s within a column */
    double *xs;       /* n: the s coordinate of each sorted point */
    int32_t *id;      /* n: the original index of each sorted point */
    void *block;      /* p, xs, id and the build's scratch in one allocation (below) */
} grid;

/* ---- building ------------------------------------------------------------------------------- */

/* The cubic cell edge that splits the box of extents ext into about `target` cells, counting
 * only axes at least one cell long (thinner axes get one cell; all-zero extents: any edge). In
 * logs, so extremely small or large extents do not overflow. */
static double cell_edge(const double ext[3], double target)
{
    int active[3];
    for (int a = 0; a < 3; a++) active[a] = ext[a] > 0;
    double h = 1.0;
    for (int iter = 0; iter < 3; iter++) {
        double logsum = 0;
        int m = 0;
        for (int a = 0; a < 3; a++)
            if (active[a]) logsum += log(ext[a]), m++;
        if (m == 0) return h;
        h = exp((logsum - log(target)) / m);
        int changed = 0;
        for (int a = 0; a < 3; a++)
            if (active[a] && ext[a] < h) active[a] = 0, changed = 1;
        if (!changed) break;
    }
    return h;
}

/* Sets h (at least h0, grown until the columns fit cap) and the column dims. */
static void plan(grid *g, double h0, double cap)
{
    double h = fmax(h0, 1e-290);
    for (;;) {
        int64_t total = 1;
        for (int a = 0; a < 3; a++) {
            double c = a == g->s ? 1 : ceil(g->ext[a] / h);
            g->dims[a] = c >= 1 ? (c < (double)MAX_COLS ? (int64_t)c : MAX_COLS) : 1;
            total = total <= MAX_COLS ? total * g->dims[a] : MAX_COLS + 1;
        }
        if ((double)total <= cap) {
            g->ncols = total;
            break;
        }
        h *= fmax(1.01, sqrt((double)total / cap));
    }
    g->h = h;
    g->inv = 1.0 / h;
}

/* The cell coordinate of x along axis a (rounding may put a point one cell off; the search's
 * tolerance covers that; clamping keeps the box's far faces in the last cell). */
static int64_t coord_of(const grid *g, int a, double x)
{
    double t = (x - g->lo[a]) * g->inv;
    if (!(t >= 1)) return 0;
    return t < (double)g->dims[a] ? (int64_t)t : g->dims[a] - 1;
}

static int64_t column_of(const grid *g, const double *x)
{
    return coord_of(g, g->v, x[g->v]) * g->dims[g->u] + coord_of(g, g->u, x[g->u]);
}

typedef struct entry {
    double x;
    int32_t i;
} entry;

static int entry_before(const entry *a, const entry *b)
{
    return a->x < b->x || (a->x == b->x && a->i < b->i);
}

static int entry_cmp(const void *pa, const void *pb)
{
    const entry *a = pa, *b = pb;
    return entry_before(a, b) ? -1 : entry_before(b, a);
}

typedef struct sort_job {
    grid *g;
    const double *pts;
    entry *e;
} sort_job;

/* Sorts each column of a chunk by (s coordinate, index) and writes its sorted points. */
static void sort_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    sort_job *J = ctx;
    grid *g = J->g;
    for (int64_t c = begin; c < end; c++) {
        int32_t b = g->start[c], m = g->start[c + 1] - b;
        entry *e = J->e + b;
        if (m > 24) {
            qsort(e, (size_t)m, sizeof *e, entry_cmp);
        } else {
            for (int32_t j = 1; j < m; j++) {
                entry t = e[j];
                int32_t l = j;
                for (; l > 0 && entry_before(&t, &e[l - 1]); l--) e[l] = e[l - 1];
                e[l] = t;
            }
        }
        for (int32_t j = 0; j < m; j++) {
            int64_t s = b + j;
            memcpy(g->p + 3 * s, J->pts + 3 * (int64_t)e[j].i, 3 * sizeof *g->p);
            g->xs[s] = e[j].x;
            g->id[s] = e[j].i;
        }
    }
}

/* Counting sort of the points into columns (ascending index), then each column along s. */
static void fill_columns(grid *g, const double *pts, entry *e, int32_t *col)
{
    int64_t n = g->n;
    free(g->start);
    g->start = e3g_calloc((size_t)(g->ncols + 1), sizeof *g->start);
    for (int64_t i = 0; i < n; i++) {
        int64_t c = column_of(g, pts + 3 * i);
        col[i] = (int32_t)c;
        g->start[c + 1]++;
    }
    for (int64_t c = 0; c < g->ncols; c++) g->start[c + 1] += g->start[c];
    int32_t *fill = e3g_malloc((size_t)g->ncols * sizeof *fill);
    memcpy(fill, g->start, (size_t)g->ncols * sizeof *fill);
    for (int64_t i = 0; i < n; i++) {
        entry *t = &e[fill[col[i]]++];
        t->x = pts[3 * i + g->s];
        t->i = (int32_t)i;
    }
    free(fill);
    sort_job J = {g, pts, e};
    e3g_parallel_for(g->ncols, SORT_CHUNK, sort_chunk, &J);
}

/* How many points a cube of edge h holds on average, over the occupied cubes (columns cut along
 * s by the same edge). */
static double occupancy(const grid *g)
{
    int64_t cubes = 0;
    for (int64_t c = 0; c < g->ncols; c++) {
        int64_t last = -1;
        for (int32_t j = g->start[c]; j < g->start[c + 1]; j++) {
            int64_t z = (int64_t)((g->xs[j] - g->lo[g->s]) * g->inv);
            cubes += z != last;
            last = z;
        }
    }
    return (double)g->n / (double)cubes;
}

static int build(grid *g, const double *pts, int64_t n, e3g_err *err)
{
    double hi[3], maxabs = 0, maxext = 0;
    for (int a = 0; a < 3; a++) g->lo[a] = hi[a] = pts[a];
    for (int64_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) {
            double x = pts[3 * i + a];
            if (!isfinite(x))
                return e3g_fail(err, "knn grid: point %lld: expected finite coordinates",
                                (long long)i);
            if (x < g->lo[a]) g->lo[a] = x;
            if (x > hi[a]) hi[a] = x;
        }
    g->s = 0;
    for (int a = 0; a < 3; a++) {
        g->ext[a] = hi[a] - g->lo[a];
        if (g->ext[a] > g->ext[g->s]) g->s = a;
        maxext = fmax(maxext, g->ext[a]);
        maxabs = fmax(maxabs, fmax(fabs(g->lo[a]), fabs(hi[a])));
    }
    g->u = g->s == 0 ? 1 : 0;
    g->v = g->s == 2 ? 1 : 2;
    /* The edges lo + c h and the assignment floor((x - lo) / h) each err by a few ulps of the
     * coordinates' magnitude; a thousand times that keeps the bounds conservative. */
    g->tol = 1e-13 * (maxabs + maxext) + 1e-300;
    g->n = n;
    double cap = fmin(MAX_COLS_PER_POINT * (double)n + 64, (double)MAX_COLS);
    plan(g, cell_edge(g->ext, CELLS_PER_POINT * (double)n), cap);
    /* One block of the same size on every call of the same n: freed whole, malloc hands it
     * back next time instead of fresh pages (first touches are what building costs most). */
    size_t un = (size_t)n;
    g->block = e3g_malloc(un * (3 * sizeof(double) + sizeof(double) + sizeof(entry) +
                                 sizeof(int32_t) + sizeof(int32_t)));
    g->p = g->block;
    g->xs = g->p + 3 * un;
    entry *e = (entry *)(g->xs + un);
    g->id = (int32_t *)(e + un);
    int32_t *col = g->id + un;
    fill_columns(g, pts, e, col);
    double occ = occupancy(g);
    if (occ > REFINE_OCCUPANCY) {
        /* points on a surface: a cube of edge h holds about h^2 of it */
        grid t = *g;
        plan(&t, g->h * sqrt(TARGET_OCCUPANCY / occ), cap);
        if (t.h < g->h) {
            *g = t;
            fill_columns(g, pts, e, col);
        }
    }
    return 0;
}

static void grid_free(grid *g)
{
    free(g->start);
    free(g->block);
}

/* ---- queries -------------------------------------------------------------------------------- */

/* A lower bound of |x_a - q| for the points assigned to cell c along axis a, the query being in
 * cell cq: the distance to the nearer face, less the tolerance (0 in the query's own cell). */
static double axis_gap(const grid *g, int a, int64_t c, int64_t cq, double q)
{
    double gap = c < cq   ? q - (g->lo[a] + (double)(c + 1) * g->h)
                 : c > cq ? (g->lo[a] + (double)c * g->h) - q
                          : 0.0;
    return gap > g->tol ? gap - g->tol : 0.0;
}

/* Whether a lower bound lb of the squared distance (summed from gaps in any order) rules out
 * every point behind it: strictly above the k-th best after a relative margin far above the
 * rounding of either sum, so equal distances with lower indices are never skipped. */
static int beyond(double lb, double worst)
{
    return lb * (1.0 - 1e-12) - 1e-300 > worst;
}

static int before(double da, int32_t ia, double db, int32_t ib)
{
    return da < db || (da == db && ia < ib);
}

typedef struct best {
    int k, count;
    int32_t idx[GRID_MAX_K];
    double d2[GRID_MAX_K];
} best;

static double worst(const best *b)
{
    return b->count == b->k ? b->d2[b->k - 1] : INFINITY;
}

/* Offers sorted point j to the k best; returns 0 if it does not make them. */
static int offer(const grid *g, int32_t j, const double q[3], int32_t self, best *b)
{
    int32_t i = g->id[j];
    if (i == self) return 1;
    const double *p = g->p + 3 * (int64_t)j;
    double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
    double d2 = dx * dx + dy * dy + dz * dz;
    if (b->count == b->k && !before(d2, i, b->d2[b->k - 1], b->idx[b->k - 1]))
        return 0;
    int l = b->count < b->k ? b->count++ : b->k - 1;
    for (; l > 0 && before(d2, i, b->d2[l - 1], b->idx[l - 1]); l--) {
        b->d2[l] = b->d2[l - 1];
        b->idx[l] = b->idx[l - 1];
    }
    b->d2[l] = d2;
    b->idx[l] = i;
    return 1;
}

/* The first of sorted positions [lo, hi) whose s coordinate is >= x (strictly > x: after). */
static int32_t search(const double *xs, int32_t lo, int32_t hi, double x, int after)
{
    while (lo < hi) {
        int32_t mid = lo + (hi - lo) / 2;
        if (xs[mid] < x || (after && xs[mid] == x)) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

/* Where the last query's search in a column (of the 3 x 3 around the query's) started: the next
 * query in the same column, further along s, walks on from there instead of searching. */
typedef struct col_cursor {
    int64_t col;
    int32_t pos;
} col_cursor;

/* Column c for the query q: both ways from q's s coordinate xq, each way ending where the
 * distance along s alone (the same difference the squared distance sums, so a lower bound of it
 * exactly) exceeds the k-th best. */
static void scan_column(const grid *g, int64_t c, const double q[3], int32_t self,
                        col_cursor *cur, best *b)
{
    int32_t lo = g->start[c], hi = g->start[c + 1];
    if (lo == hi) return;
    const double *xs = g->xs;
    double xq = q[g->s];
    int32_t pos;
    if (cur && cur->col == c && (cur->pos == lo || xs[cur->pos - 1] < xq)) {
        for (pos = cur->pos; pos < hi && xs[pos] < xq; pos++) {}
    } else {
        pos = search(xs, lo, hi, xq, 0);
    }
    if (cur) {
        cur->col = c;
        cur->pos = pos;
    }
    double w = worst(b);
    for (int32_t j = pos; j < hi; j++) {
        double ds = xs[j] - xq;
        if (ds * ds > w) break;
        if (offer(g, j, q, self, b)) {
            w = worst(b);
        } else if (ds == 0 && w == 0 && g->id[j] > b->idx[b->k - 1]) {
            /* the k best are at distance 0 with lower indices than the rest of this run of
             * equal coordinates (sorted by index): skip it */
            j = search(xs, j, hi, xq, 1) - 1;
        }
    }
    for (int32_t j = pos - 1; j >= lo; j--) {
        double ds = xs[j] - xq;
        if (ds * ds > w) break;
        if (offer(g, j, q, self, b)) w = worst(b);
    }
}

/* A lower bound of the squared distance to every column at ring r or beyond (Chebyshev column
 * distance >= r from (cu, cv)); -1 when no such column exists. */
static double ring_bound(const grid *g, const int64_t cq[3], const double q[3], int64_t r)
{
    double lb = INFINITY;
    int any = 0;
    int axes[2] = {g->u, g->v};
    for (int t = 0; t < 2; t++) {
        int a = axes[t];
        if (cq[a] + r < g->dims[a]) {
            double gap = axis_gap(g, a, cq[a] + r, cq[a], q[a]);
            if (gap * gap < lb) lb = gap * gap;
            any = 1;
        }
        if (cq[a] - r >= 0) {
            double gap = axis_gap(g, a, cq[a] - r, cq[a], q[a]);
            if (gap * gap < lb) lb = gap * gap;
            any = 1;
        }
    }
    return any ? lb : -1;
}

static void scan_ring(const grid *g, const int64_t cq[3], const double q[3], int32_t self,
                      int64_t r, col_cursor cur[9], best *b)
{
    int u = g->u, v = g->v;
    int64_t du = g->dims[u], dv = g->dims[v];
    int64_t v0 = cq[v] - r < 0 ? 0 : cq[v] - r, v1 = cq[v] + r >= dv ? dv - 1 : cq[v] + r;
    int64_t u0 = cq[u] - r < 0 ? 0 : cq[u] - r, u1 = cq[u] + r >= du ? du - 1 : cq[u] + r;
    for (int64_t y = v0; y <= v1; y++) {
        double gv = axis_gap(g, v, y, cq[v], q[v]);
        if (beyond(gv * gv, worst(b))) continue;
        int full = r == 0 || y == cq[v] - r || y == cq[v] + r;
        int64_t step = full ? 1 : 2 * r;
        for (int64_t x = full ? u0 : cq[u] - r; x <= (full ? u1 : cq[u] + r); x += step) {
            if (x < 0 || x >= du) continue;
            double gu = axis_gap(g, u, x, cq[u], q[u]);
            if (beyond(gu * gu + gv * gv, worst(b))) continue;
            col_cursor *c = r <= 1 ? &cur[(y - cq[v] + 1) * 3 + (x - cq[u] + 1)] : NULL;
            scan_column(g, y * du + x, q, self, c, b);
        }
    }
}

typedef struct grid_job {
    const grid *g;
    int k;
    int32_t *idx;
    double *d2;
} grid_job;

/* Queries in sorted order (neighbouring queries share columns in cache); each writes its own
 * row. */
static void grid_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const grid_job *J = ctx;
    const grid *g = J->g;
    col_cursor cur[9];
    for (int c = 0; c < 9; c++) cur[c].col = -1, cur[c].pos = 0;
    for (int64_t s = begin; s < end; s++) {
        const double *q = g->p + 3 * s;
        int32_t self = g->id[s];
        int64_t cq[3] = {0, 0, 0};
        cq[g->u] = coord_of(g, g->u, q[g->u]);
        cq[g->v] = coord_of(g, g->v, q[g->v]);
        best b = {J->k, 0, {0}, {0}};
        for (int64_t r = 0;; r++) {
            if (r > 0) {
                double lb = ring_bound(g, cq, q, r);
                if (lb < 0 || beyond(lb, worst(&b))) break;
            }
            scan_ring(g, cq, q, self, r, cur, &b);
        }
        int32_t *ri = J->idx + (int64_t)self * J->k;
        double *rd = J->d2 ? J->d2 + (int64_t)self * J->k : NULL;
        for (int j = 0; j < J->k; j++) {
            ri[j] = j < b.count ? b.idx[j] : -1;
            if (rd) rd[j] = j < b.count ? b.d2[j] : INFINITY;
        }
    }
}

int e3g_knn_self_grid(const double *pts, int64_t n, int k, int32_t *idx, double *d2,
                      e3g_err *err)
{
    if (k < 1 || k > GRID_MAX_K)
        return e3g_fail(err, "knn grid: k = %d: expected 1..%d", k, GRID_MAX_K);
    if (n < 1 || n > INT32_MAX)
        return e3g_fail(err, "knn grid: expected 1..2^31-1 points, got %lld", (long long)n);
    grid g;
    memset(&g, 0, sizeof g);
    if (build(&g, pts, n, err) != 0) {
        grid_free(&g);
        return -1;
    }
    grid_job J = {&g, k, idx, d2};
    e3g_parallel_for(n, QUERY_CHUNK, grid_chunk, &J);
    grid_free(&g);
    return 0;
}
