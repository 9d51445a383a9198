/* knn_grid.c — exact k nearest OTHER points of a point set by a uniform grid built per call
 * (knn.h, e3g_knn_self_grid): for point sets that move every call (posed Gaussians), where an
 * Embree BVH costs more to build than the queries. Cubic cells sized from the bounding box and n
 * (zero-extent axes get one cell), points counting-sorted into cells (ascending index within a
 * cell), each query searching rings of cells outward from its own and stopping once a
 * conservative lower bound of the next ring exceeds its k-th best. Candidates are measured with
 * knn.c's double formula and ranked by (squared distance, index), so rows equal
 * e3g_knn_query_self's bit for bit. Not here: queries from points outside the set, k > 8. */
#include "knn.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GRID_MAX_K 8
#define QUERY_CHUNK 512
/* Cells per point of the first plan, and the most the grid may hold (per point, and overall:
 * the cell table is int32 per cell). */
#define CELLS_PER_POINT 2.0
#define MAX_CELLS_PER_POINT 4.0
#define MAX_CELLS ((int64_t)1 << 28)
/* When points fill only part of the box (a surface in 3D), the occupied cells hold more than
 * this many points on average: the plan is refined once with smaller cells. */
#define REFINE_OCCUPANCY 4.0
#define TARGET_OCCUPANCY 2.5

typedef struct grid {
    int64_t n;
    int64_t dims[3], ncells;
    double lo[3];
    double h, inv;  /* cell edge, 1 / h */
    double tol;     /* bound on the error of a cell edge against the points assigned to it */
    int32_t *start; /* ncells + 1: the points of cell c are sorted positions start[c]..[c+1] */
    double *p;      /* n x 3, in cell order */
    int32_t *id;    /* n: the original index of each sorted point */
    int32_t *cell;  /* n: each point's cell (original order) */
} grid;

/* ---- the plan: cell size and grid dimensions ------------------------------------------------ */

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

static int64_t plan_dims(grid *g, const double ext[3], double h)
{
    int64_t total = 1;
    for (int a = 0; a < 3; a++) {
        double c = ceil(ext[a] / h);
        g->dims[a] = c >= 1 ? (c < (double)MAX_CELLS ? (int64_t)c : MAX_CELLS) : 1;
        total = total < MAX_CELLS ? total * g->dims[a] : MAX_CELLS + 1;
    }
    return total;
}

/* Sets h and dims for about `target` cells, never more than cap. */
static void plan(grid *g, const double ext[3], double target, double cap)
{
    double h = fmax(cell_edge(ext, target), 1e-290);
    int64_t total;
    while ((double)(total = plan_dims(g, ext, h)) > cap)
        h *= fmax(1.01, cbrt((double)total / cap));
    g->h = h;
    g->inv = 1.0 / h;
    g->ncells = total;
}

/* The cell coordinate of x along axis a (rounding may put a point one cell off; the search's
 * tolerance covers that; clamping keeps the box's far faces in the last cell). */
static int64_t coord_of(const grid *g, int a, double x)
{
    double t = (x - g->lo[a]) * g->inv;
    if (!(t >= 1)) return 0;
    int64_t c = t < (double)g->dims[a] ? (int64_t)t : g->dims[a] - 1;
    return c;
}

/* Assigns every point its cell and counts the cells into start[c + 1]; returns how many cells
 * are occupied. */
static int64_t assign(grid *g, const double *pts)
{
    memset(g->start, 0, (size_t)(g->ncells + 1) * sizeof *g->start);
    int64_t occupied = 0;
    for (int64_t i = 0; i < g->n; i++) {
        const double *x = pts + 3 * i;
        int64_t c = (coord_of(g, 2, x[2]) * g->dims[1] + coord_of(g, 1, x[1])) * g->dims[0] +
                    coord_of(g, 0, x[0]);
        g->cell[i] = (int32_t)c;
        occupied += g->start[c + 1]++ == 0;
    }
    return occupied;
}

static int build(grid *g, const double *pts, int64_t n, e3g_err *err)
{
    double hi[3], maxabs = 0;
    for (int a = 0; a < 3; a++) g->lo[a] = hi[a] = pts[a];
    for (int64_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) {
            double x = pts[3 * i + a];
            if (!isfinite(x))
                return e3g_fail(err, "knn grid: point %lld: expected finite coordinates",
                                (long long)i);
            g->lo[a] = fmin(g->lo[a], x);
            hi[a] = fmax(hi[a], x);
        }
    double ext[3], maxext = 0;
    for (int a = 0; a < 3; a++) {
        ext[a] = hi[a] - g->lo[a];
        maxext = fmax(maxext, ext[a]);
        maxabs = fmax(maxabs, fmax(fabs(g->lo[a]), fabs(hi[a])));
    }
    /* The edges lo + c h and the assignment floor((x - lo) / h) each err by a few ulps of the
     * coordinates' magnitude; a thousand times that keeps the bounds conservative. */
    g->tol = 1e-13 * (maxabs + maxext) + 1e-300;
    g->n = n;
    double cap = fmin(MAX_CELLS_PER_POINT * (double)n + 64, (double)MAX_CELLS);
    plan(g, ext, fmin(CELLS_PER_POINT * (double)n, cap), cap);
    g->cell = e3g_malloc((size_t)n * sizeof *g->cell);
    g->start = e3g_malloc((size_t)(g->ncells + 1) * sizeof *g->start);
    int64_t occupied = assign(g, pts);
    double occ = (double)n / (double)occupied;
    if (occ > REFINE_OCCUPANCY && (double)g->ncells < cap) {
        /* points on a surface: cells of edge h hold about h^2 of it */
        double target = fmin((double)g->ncells * pow(occ / TARGET_OCCUPANCY, 1.5), cap);
        plan(g, ext, target, cap);
        free(g->start);
        g->start = e3g_malloc((size_t)(g->ncells + 1) * sizeof *g->start);
        assign(g, pts);
    }
    for (int64_t c = 0; c < g->ncells; c++) g->start[c + 1] += g->start[c];
    /* Counting sort, stable: ascending index within each cell. */
    g->p = e3g_malloc((size_t)n * 3 * sizeof *g->p);
    g->id = e3g_malloc((size_t)n * sizeof *g->id);
    int32_t *fill = e3g_malloc((size_t)g->ncells * sizeof *fill);
    memcpy(fill, g->start, (size_t)g->ncells * sizeof *fill);
    for (int64_t i = 0; i < n; i++) {
        int32_t s = fill[g->cell[i]]++;
        memcpy(g->p + 3 * (int64_t)s, pts + 3 * i, 3 * sizeof *g->p);
        g->id[s] = (int32_t)i;
    }
    free(fill);
    return 0;
}

static void grid_free(grid *g)
{
    free(g->start);
    free(g->p);
    free(g->id);
    free(g->cell);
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

/* Scans cell c's points (ascending index) for the query q (sorted position self excluded). */
static void scan_cell(const grid *g, int64_t c, const double q[3], int32_t self, best *b)
{
    for (int32_t s = g->start[c], e = g->start[c + 1]; s < e; s++) {
        int32_t i = g->id[s];
        if (i == self) continue;
        const double *p = g->p + 3 * (int64_t)s;
        double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
        double d2 = dx * dx + dy * dy + dz * dz;
        if (b->count == b->k && !before(d2, i, b->d2[b->k - 1], b->idx[b->k - 1])) {
            /* the k best are at distance 0 with lower indices than all the rest of the cell */
            if (b->d2[b->k - 1] == 0 && i > b->idx[b->k - 1]) return;
            continue;
        }
        int j = b->count < b->k ? b->count++ : b->k - 1;
        for (; j > 0 && before(d2, i, b->d2[j - 1], b->idx[j - 1]); j--) {
            b->d2[j] = b->d2[j - 1];
            b->idx[j] = b->idx[j - 1];
        }
        b->d2[j] = d2;
        b->idx[j] = i;
    }
}

/* A lower bound of the squared distance to every cell at ring r or beyond (Chebyshev cell
 * distance >= r from cq); -1 when no such cell exists. */
static double ring_bound(const grid *g, const int64_t cq[3], const double q[3], int64_t r)
{
    double lb = INFINITY;
    int any = 0;
    for (int a = 0; a < 3; a++) {
        if (cq[a] + r < g->dims[a]) {
            double gap = axis_gap(g, a, cq[a] + r, cq[a], q[a]);
            lb = fmin(lb, gap * gap);
            any = 1;
        }
        if (cq[a] - r >= 0) {
            double gap = axis_gap(g, a, cq[a] - r, cq[a], q[a]);
            lb = fmin(lb, gap * gap);
            any = 1;
        }
    }
    return any ? lb : -1;
}

static void scan_ring(const grid *g, const int64_t cq[3], const double q[3], int32_t self,
                      int64_t r, best *b)
{
    const int64_t *d = g->dims;
    int64_t z0 = cq[2] - r < 0 ? 0 : cq[2] - r, z1 = cq[2] + r >= d[2] ? d[2] - 1 : cq[2] + r;
    int64_t y0 = cq[1] - r < 0 ? 0 : cq[1] - r, y1 = cq[1] + r >= d[1] ? d[1] - 1 : cq[1] + r;
    int64_t x0 = cq[0] - r < 0 ? 0 : cq[0] - r, x1 = cq[0] + r >= d[0] ? d[0] - 1 : cq[0] + r;
    for (int64_t z = z0; z <= z1; z++) {
        double gz = axis_gap(g, 2, z, cq[2], q[2]);
        for (int64_t y = y0; y <= y1; y++) {
            double gy = axis_gap(g, 1, y, cq[1], q[1]);
            double row = gy * gy + gz * gz;
            if (beyond(row, worst(b))) continue;
            int64_t base = (z * d[1] + y) * d[0];
            int full = z == cq[2] - r || z == cq[2] + r || y == cq[1] - r || y == cq[1] + r;
            int64_t step = full || r == 0 ? 1 : 2 * r;
            for (int64_t x = full ? x0 : cq[0] - r; x <= (full ? x1 : cq[0] + r); x += step) {
                if (x < 0 || x >= d[0]) continue;
                double gx = axis_gap(g, 0, x, cq[0], q[0]);
                if (beyond(gx * gx + row, worst(b))) continue;
                scan_cell(g, base + x, q, self, b);
            }
        }
    }
}

typedef struct grid_job {
    const grid *g;
    int k;
    int32_t *idx;
    double *d2;
} grid_job;

/* Queries in cell order (neighbouring queries share cells in cache); each writes its own row. */
static void grid_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const grid_job *J = ctx;
    const grid *g = J->g;
    for (int64_t s = begin; s < end; s++) {
        const double *q = g->p + 3 * s;
        int32_t self = g->id[s];
        int64_t cq[3];
        for (int a = 0; a < 3; a++) cq[a] = coord_of(g, a, q[a]);
        best b = {J->k, 0, {0}, {0}};
        for (int64_t r = 0;; r++) {
            if (r > 0) {
                double lb = ring_bound(g, cq, q, r);
                if (lb < 0 || beyond(lb, worst(&b))) break;
            }
            scan_ring(g, cq, q, self, r, &b);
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
