/* knn_grid.c — exact k nearest OTHER points of a point set by a uniform grid built per call
 * (knn.h, e3g_knn_self_grid): for point sets that move every call (posed Gaussians), where an
 * Embree BVH costs more to build than the queries. Two grids answer:
 * - the cell grid (most sets): cubic cells about as big as the neighbourhoods, points
 *   counting-sorted by cell, queries answered cell by cell against the 3 x 3 x 3 block around
 *   the cell (crowded blocks refined into finer local cells), exact when the k-th distance is
 *   below the distance to the searched region's boundary, else searched in wider blocks until
 *   it is; its arrays live in a workspace kept between calls (first touches of fresh pages cost
 *   more than the search);
 * - the column grid (sets whose cells would hold many points, e.g. clusters of duplicates):
 *   square columns across the box's longest axis, each sorted along it by (coordinate, index),
 *   searched ring by ring outward, runs of equal coordinates skipped.
 * Both measure candidates with knn.c's double formula and rank them by (squared distance,
 * index), so rows equal e3g_knn_query_self's bit for bit, for any thread count.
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

/* Points as given: double, or float converted exactly. */
typedef struct src {
    const double *d;
    const float *f;
} src;

static inline double src_at(const src *in, int64_t i)
{
    return in->d ? in->d[i] : (double)in->f[i];
}

/* The box both grids start from: the lower corner lo and extents ext, the axis s of the longest
 * extent and the two others u, v, and tol, a bound on the error of a cell edge lo + c h and of
 * the assignment floor((x - lo) / h) (a few ulps of the coordinates' magnitude; a thousand times
 * that keeps the bounds conservative). Errors on non-finite coordinates. */
static int box_of(const src *in, int64_t n, double lo[3], double ext[3], int *s, int *u, int *v,
                  double *tol, e3g_err *err)
{
    double hi[3], maxabs = 0, maxext = 0;
    for (int a = 0; a < 3; a++) lo[a] = hi[a] = src_at(in, a);
    for (int64_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) {
            double x = src_at(in, 3 * i + a);
            if (!isfinite(x))
                return e3g_fail(err, "knn grid: point %lld: expected finite coordinates",
                                (long long)i);
            if (x < lo[a]) lo[a] = x;
            if (x > hi[a]) hi[a] = x;
        }
    *s = 0;
    for (int a = 0; a < 3; a++) {
        ext[a] = hi[a] - lo[a];
        if (ext[a] > ext[*s]) *s = a;
        maxext = fmax(maxext, ext[a]);
        maxabs = fmax(maxabs, fmax(fabs(lo[a]), fabs(hi[a])));
    }
    *u = *s == 0 ? 1 : 0;
    *v = *s == 2 ? 1 : 2;
    *tol = 1e-13 * (maxabs + maxext) + 1e-300;
    return 0;
}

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

/* ==== the column grid ======================================================================== */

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
    src in = {pts, NULL};
    if (box_of(&in, n, g->lo, g->ext, &g->s, &g->u, &g->v, &g->tol, err) != 0)
        return -1;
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
    const uint8_t *only; /* if not NULL, only the points i with only[i] */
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
        if (J->only && !J->only[self]) continue;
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
        int32_t *ri = J->idx ? J->idx + (int64_t)self * J->k : NULL;
        double *rd = J->d2 ? J->d2 + (int64_t)self * J->k : NULL;
        for (int j = 0; j < J->k; j++) {
            if (ri) ri[j] = j < b.count ? b.idx[j] : -1;
            if (rd) rd[j] = j < b.count ? b.d2[j] : INFINITY;
        }
    }
}

/* The column grid's rows for the points i with only[i] (all if only is NULL): the path for
 * clustered points. */
static int column_self(const double *pts, int64_t n, int k, int32_t *idx, double *d2,
                       const uint8_t *only, e3g_err *err)
{
    grid g;
    memset(&g, 0, sizeof g);
    if (build(&g, pts, n, err) != 0) {
        grid_free(&g);
        return -1;
    }
    grid_job J = {&g, k, idx, d2, only};
    e3g_parallel_for(n, QUERY_CHUNK, grid_chunk, &J);
    grid_free(&g);
    return 0;
}


/* ==== the cell grid ============================================================================
 * Cubic cells of edge h over the box, the points counting-sorted by column (cells over the two
 * axes across the longest one, s) and within a column by (cell along s, index): a column's cells
 * are consecutive runs, and the 3 cells along s of a 3 x 3 x 3 block are one run of each of the
 * 9 neighbouring columns. Queries go cell by cell: the block's 9 runs are found once and each
 * point of the cell measured against their points with knn.c's formula (the centre column
 * first, so the k-th best falls early). The k best within a region are the answer when the
 * k-th squared distance is strictly below that of the region's boundary, less the tolerance
 * (`beyond`).
 * Densities vary (a body's hands and face against its trunk), so h is sized for the sparse
 * parts and a crowded block is refined: its points near the centre cell bucketed into a local
 * grid of fine cells (edge h / R, R = 2 or 4 from the block's count, from sub-cells kept per
 * point), each query searching the (2r + 1)^3 fine cells around its own (r = 1, 2), then the
 * whole block; a query the block does not prove (a sparse neighbourhood) searches blocks of
 * half-width r in the grid, r grown until it does. */

#define CELL_CHUNK 1024   /* sorted points per query chunk */
#define CAND_MAX 1024     /* points a refined block holds; larger blocks are scanned whole */
/* Blocks of at most SMALL_BLOCK points are scanned whole per query, up to REFINE_MID refined
 * with R = 2, larger ones with R = 4. */
#define SMALL_BLOCK 96
#define REFINE_MID 200
#define MAX_R 4
#define SUB 4 /* the sub-cells (along each axis) each point's place in its cell is kept in */
/* The edge: a first grid of about CELLS_PER_POINT cubes per point (at most
 * ESTIMATE_CUBES_PER_POINT) measures the mean occupancy of its occupied cubes; the edge is set so
 * that occupied cells hold about POINTS_PER_CELL, as if the points lay on a surface
 * (occupancy ~ h^2) when they crowd, in a volume (~ h^3) when they spread. */
#define ESTIMATE_CUBES_PER_POINT 8.0
#define POINTS_PER_CELL 4.0
/* Crowded cells (sum over cells of count^2 above HEAVY_PER_POINT n: clusters, duplicates) send
 * the set to the column grid, whose runs of equal coordinates keep them near n log n. */
#define HEAVY_PER_POINT 64.0
#define MAX_S_CELLS_PER_POINT 8.0

typedef struct grid_mem {
    int64_t cap, cap_starts;
    void *block;     /* the per-point arrays, one allocation */
    int32_t *starts; /* column starts, then the counting sort's starts along s */
} grid_mem;

struct e3g_knn_grid_ws {
    grid_mem mem;
    int64_t cap_words;
    uint64_t *bits;  /* the occupancy bitmap of the edge estimate */
};

e3g_knn_grid_ws *e3g_knn_grid_ws_new(void)
{
    return e3g_calloc(1, sizeof(e3g_knn_grid_ws));
}

void e3g_knn_grid_ws_free(e3g_knn_grid_ws *ws)
{
    if (!ws) return;
    free(ws->mem.block);
    free(ws->mem.starts);
    free(ws->bits);
    free(ws);
}

/* Grows *buf (*cap elements of size) to at least want, contents not kept. */
static void *reserve(void *buf, int64_t *cap, int64_t want, size_t size)
{
    if (want <= *cap) return buf;
    free(buf);
    *cap = want + want / 8;
    return e3g_malloc((size_t)*cap * size);
}

/* The input points, double or float (taken to double exactly). */
typedef struct cgrid {
    int64_t n;
    int s, u, v;       /* the column axis (longest extent) and the axes across it */
    int64_t dims[3];   /* cells along each axis */
    int64_t ncols;     /* dims[u] x dims[v] */
    double lo[3], ext[3];
    double h, inv, tol;
    int32_t *colstart; /* ncols + 1: column c holds sorted positions colstart[c]..[c + 1] */
    double *p;         /* n x 3, sorted by (column, cell along s, index) */
    int32_t *id;       /* n: original index of each sorted point */
    int32_t *cs;       /* n: its cell along s */
    int32_t *col;      /* n: its column */
    uint8_t *sub;      /* n: its quarter of its cell along each axis a, 2 bits at 2a */
} cgrid;

/* The cell of x along an axis of a grid starting at lo with 1 / edge inv and dims cells
 * (rounding may put a point one cell off: the tolerance covers it). */
static inline int64_t cell_at(double x, double lo, double inv, int64_t dims)
{
    double t = (x - lo) * inv;
    if (!(t >= 1)) return 0;
    return t < (double)dims ? (int64_t)t : dims - 1;
}

static int64_t cells_along(double ext, double h, int64_t max)
{
    double c = ceil(ext / h);
    return c >= 1 ? (c < (double)max ? (int64_t)c : max) : 1;
}

/* The edge (POINTS_PER_CELL): occupancy of a first grid, counted in a bitmap. */
static double estimate_edge(const cgrid *g, e3g_knn_grid_ws *ws, const src *in)
{
    int64_t n = g->n, d[3];
    double cap = ESTIMATE_CUBES_PER_POINT * (double)n + 64;
    double h = fmax(cell_edge(g->ext, CELLS_PER_POINT * (double)n), 1e-290);
    for (;;) {
        double total = 1;
        for (int a = 0; a < 3; a++) {
            d[a] = cells_along(g->ext[a], h, (int64_t)cap + 1);
            total *= (double)d[a];
        }
        if (total <= cap) break;
        h *= fmax(1.01, cbrt(total / cap));
    }
    int64_t words = (d[0] * d[1] * d[2] + 63) / 64;
    ws->bits = reserve(ws->bits, &ws->cap_words, words, sizeof *ws->bits);
    uint64_t *bits = ws->bits;
    memset(bits, 0, (size_t)words * sizeof *bits);
    double inv = 1.0 / h;
    int64_t occupied = 0;
    for (int64_t i = 0; i < n; i++) {
        int64_t c = cell_at(src_at(in, 3 * i), g->lo[0], inv, d[0]) +
                    d[0] * (cell_at(src_at(in, 3 * i + 1), g->lo[1], inv, d[1]) +
                            d[1] * cell_at(src_at(in, 3 * i + 2), g->lo[2], inv, d[2]));
        uint64_t bit = (uint64_t)1 << (c & 63);
        occupied += !(bits[c >> 6] & bit);
        bits[c >> 6] |= bit;
    }
    double occ = (double)n / (double)occupied, t = POINTS_PER_CELL;
    return occ > t ? h * sqrt(t / occ) : h * cbrt(t / occ);
}

/* Lays out the grid of edge at least h (grown until the columns and the cells along s fit) in
 * mem and sorts the points into it: counting sorts by cell along s, then (stable) by column, so
 * by (column, cell along s, index). Returns the sum over cells of count^2. */
static double cgrid_layout(cgrid *g, grid_mem *mem, const src *in, double h)
{
    int64_t n = g->n;
    h = fmax(h, 1e-290);
    double colcap = fmin(MAX_COLS_PER_POINT * (double)n + 64, (double)MAX_COLS);
    double scap = MAX_S_CELLS_PER_POINT * (double)n + 64;
    for (;;) {
        for (int a = 0; a < 3; a++) g->dims[a] = cells_along(g->ext[a], h, MAX_COLS);
        double cols = (double)g->dims[g->u] * (double)g->dims[g->v];
        double over = fmax(sqrt(cols / colcap), (double)g->dims[g->s] / scap);
        if (over <= 1) break;
        h *= fmax(1.01, over);
    }
    g->h = h;
    g->inv = 1.0 / h;
    g->ncols = g->dims[g->u] * g->dims[g->v];
    mem->block = reserve(mem->block, &mem->cap, n, 3 * sizeof(double) + 6 * sizeof(int32_t) + 1);
    mem->starts = reserve(mem->starts, &mem->cap_starts, g->ncols + 1 + g->dims[g->s],
                          sizeof(int32_t));
    size_t cap = (size_t)mem->cap;
    g->p = mem->block;
    g->id = (int32_t *)(g->p + 3 * cap);
    g->cs = g->id + cap;
    g->col = g->cs + cap;
    int32_t *col_of = g->col + cap, *cs_of = col_of + cap, *tmp = cs_of + cap;
    g->sub = (uint8_t *)(tmp + cap);
    g->colstart = mem->starts;
    int32_t *cstart = g->colstart, *sstart = cstart + g->ncols + 1;
    memset(cstart, 0, (size_t)(g->ncols + 1 + g->dims[g->s]) * sizeof *cstart);
    const int u = g->u, v = g->v, s = g->s;
    for (int64_t i = 0; i < n; i++) {
        int64_t c = cell_at(src_at(in, 3 * i + v), g->lo[v], g->inv, g->dims[v]) * g->dims[u] +
                    cell_at(src_at(in, 3 * i + u), g->lo[u], g->inv, g->dims[u]);
        int64_t z = cell_at(src_at(in, 3 * i + s), g->lo[s], g->inv, g->dims[s]);
        col_of[i] = (int32_t)c;
        cs_of[i] = (int32_t)z;
        cstart[c + 1]++;
        sstart[z]++;
    }
    int32_t sum = 0;
    for (int64_t z = 0; z < g->dims[s]; z++) {
        int32_t m = sstart[z];
        sstart[z] = sum;
        sum += m;
    }
    sum = 0;
    for (int64_t c = 0; c < g->ncols; c++) {
        int32_t m = cstart[c + 1];
        cstart[c + 1] = sum; /* the start of column c: runs to its end in the scatter */
        sum += m;
    }
    for (int64_t i = 0; i < n; i++) tmp[sstart[cs_of[i]]++] = (int32_t)i;
    for (int64_t t = 0; t < n; t++) {
        int32_t i = tmp[t], c = col_of[i];
        int32_t j = cstart[c + 1]++;
        for (int a = 0; a < 3; a++) g->p[3 * (int64_t)j + a] = src_at(in, 3 * (int64_t)i + a);
        g->id[j] = i;
        g->cs[j] = cs_of[i];
        g->col[j] = c;
        int64_t cell[3];
        cell[u] = c % g->dims[u];
        cell[v] = c / g->dims[u];
        cell[s] = cs_of[i];
        unsigned sub = 0;
        for (int a = 0; a < 3; a++) {
            double t = ((g->p[3 * (int64_t)j + a] - g->lo[a]) * g->inv - (double)cell[a]) * SUB;
            t = t < 0 ? 0 : t;
            t = t > SUB - 1 ? SUB - 1 : t;
            sub |= (unsigned)t << (2 * a);
        }
        g->sub[j] = (uint8_t)sub;
    }
    /* now cstart[c + 1] is the end of column c, cstart[0] = 0: the column starts */
    double heavy = 0;
    for (int64_t j = 0, b = 0; j <= n; j++)
        if (j == n || g->col[j] != g->col[b] || g->cs[j] != g->cs[b]) {
            heavy += (double)(j - b) * (double)(j - b);
            b = j;
        }
    return heavy;
}

/* ---- cell grid queries ---------------------------------------------------------------------- */

static inline void take(double d2, int32_t i, best *b)
{
    if (b->count == b->k && !before(d2, i, b->d2[b->k - 1], b->idx[b->k - 1])) return;
    int l = b->count < b->k ? b->count++ : b->k - 1;
    for (; l > 0 && before(d2, i, b->d2[l - 1], b->idx[l - 1]); l--) {
        b->d2[l] = b->d2[l - 1];
        b->idx[l] = b->idx[l - 1];
    }
    b->d2[l] = d2;
    b->idx[l] = i;
}

/* Whether the k best within the block of half-width r around the query's cell cq are its
 * answer: a point outside lies in a cell beyond one of the block's faces, so at least that
 * face's distance (less the tolerance) away; the k-th best must be strictly below it (beyond).
 * A block with no cells outside it holds every point. */
static int block_exact(const cgrid *g, const double q[3], const int64_t cq[3], int64_t r,
                       double w)
{
    double gap = INFINITY;
    for (int a = 0; a < 3; a++) {
        if (cq[a] - r - 1 >= 0) {
            double t = q[a] - (g->lo[a] + (double)(cq[a] - r) * g->h);
            gap = t < gap ? t : gap;
        }
        if (cq[a] + r + 1 <= g->dims[a] - 1) {
            double t = (g->lo[a] + (double)(cq[a] + r + 1) * g->h) - q[a];
            gap = t < gap ? t : gap;
        }
    }
    if (gap == INFINITY) return 1;
    gap -= g->tol;
    return beyond(gap > 0 ? gap * gap : 0.0, w);
}

/* The first of sorted positions [lo, hi) whose cell along s is >= z. */
static int32_t cs_search(const int32_t *cs, int32_t lo, int32_t hi, int64_t z)
{
    while (lo < hi) {
        int32_t mid = lo + (hi - lo) / 2;
        if (cs[mid] < z) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

/* A lower bound of |x - q| along axis a for the points of cell c, q being in cell cq. */
static inline double cell_gap(const cgrid *g, int a, int64_t c, int64_t cq, double q)
{
    double gap = c < cq   ? q - (g->lo[a] + (double)(c + 1) * g->h)
                 : c > cq ? (g->lo[a] + (double)c * g->h) - q
                          : 0.0;
    return gap > g->tol ? gap - g->tol : 0.0;
}

/* The k best of q (original index self) within the block of half-width r, from scratch;
 * columns wholly beyond the k-th best so far are skipped. */
static void block_search(const cgrid *g, const double q[3], int32_t self, const int64_t cq[3],
                         int64_t r, best *b)
{
    const int u = g->u, v = g->v, s = g->s;
    b->count = 0;
    int64_t u0 = cq[u] - r < 0 ? 0 : cq[u] - r;
    int64_t u1 = cq[u] + r >= g->dims[u] ? g->dims[u] - 1 : cq[u] + r;
    int64_t v0 = cq[v] - r < 0 ? 0 : cq[v] - r;
    int64_t v1 = cq[v] + r >= g->dims[v] ? g->dims[v] - 1 : cq[v] + r;
    for (int64_t y = v0; y <= v1; y++) {
        double gv = cell_gap(g, v, y, cq[v], q[v]);
        if (beyond(gv * gv, worst(b))) continue;
        for (int64_t x = u0; x <= u1; x++) {
            double gu = cell_gap(g, u, x, cq[u], q[u]);
            if (beyond(gu * gu + gv * gv, worst(b))) continue;
            int64_t c = y * g->dims[u] + x;
            int32_t lo = g->colstart[c], hi = g->colstart[c + 1];
            if (lo == hi) continue;
            int32_t a = cs_search(g->cs, lo, hi, cq[s] - r);
            int32_t e = cs_search(g->cs, a, hi, cq[s] + r + 1);
            for (int32_t j = a; j < e; j++) {
                if (g->id[j] == self) continue;
                const double *p = g->p + 3 * (int64_t)j;
                double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
                take(dx * dx + dy * dy + dz * dz, g->id[j], b);
            }
        }
    }
}

/* Grows the block from half-width 1 (whose k best b holds) until its bound proves them. */
static void widen(const cgrid *g, const double q[3], int32_t self, const int64_t cq[3], best *b)
{
    int64_t maxdim = g->dims[0];
    for (int a = 1; a < 3; a++)
        if (g->dims[a] > maxdim) maxdim = g->dims[a];
    for (int64_t r = 1; r < maxdim && !block_exact(g, q, cq, r, worst(b));) {
        int64_t next = 2 * r;
        if (b->count == b->k) {
            /* every point within the k-th distance lies within this many cells */
            double need = ceil((sqrt(worst(b)) + 2 * g->tol) * g->inv) + 2;
            next = need > (double)r ? (need < (double)maxdim ? (int64_t)need : maxdim) : r + 1;
        }
        r = next < maxdim ? next : maxdim; /* a block of half-width maxdim holds every cell */
        block_search(g, q, self, cq, r, b);
    }
}

typedef struct cell_job {
    const cgrid *g;
    int k;
    int32_t *idx;
    double *d2;
} cell_job;

static void write_row(const cell_job *J, int32_t self, const best *b)
{
    int32_t *ri = J->idx ? J->idx + (int64_t)self * J->k : NULL;
    double *rd = J->d2 ? J->d2 + (int64_t)self * J->k : NULL;
    for (int j = 0; j < J->k; j++) {
        if (ri) ri[j] = j < b->count ? b->idx[j] : -1;
        if (rd) rd[j] = j < b->count ? b->d2[j] : INFINITY;
    }
}

/* A refined block: its points near its centre cell bucketed by fine cell. The block's fine
 * cells: 3R per axis (R = 2 or 4: a point's is its cell's offset in the block times R plus its
 * sub-cell, SUB / R of them a fine cell) from o, its low corner, edge hf; the local grid keeps
 * those within 2 of the centre cell's (R .. 2R - 1): fine indices R - 2 .. 2R + 1, L = R + 4
 * per axis, all that searches of radius 1 and 2 from the centre cell's points reach. */
typedef struct block {
    int R, L;
    double o[3], hf;
    double bx[CAND_MAX], by[CAND_MAX], bz[CAND_MAX];
    int32_t bid[CAND_MAX];
    int16_t key[CAND_MAX];
    int32_t pos[CAND_MAX];
    int32_t start[(MAX_R + 4) * (MAX_R + 4) * (MAX_R + 4) + 1];
} block;

/* The fine cell of sorted point j along axis a, its cell being at offset off in the block. */
static inline __attribute__((always_inline)) int fine_of(const cgrid *g, int32_t j, int a,
                                                         int off, int R)
{
    int sub = (g->sub[j] >> (2 * a)) & 3;
    return off * R + (R == SUB ? sub : sub >> 1);
}

/* Buckets the points of the block of cell cq (the 9 runs) near its centre into the local grid. */
static inline __attribute__((always_inline)) void refine_r(const cgrid *g, const int64_t cq[3],
                                                           const int32_t run_b[9],
                                                           const int32_t run_e[9], const int R,
                                                           block *B)
{
    const int L = R + 4, nb = L * L * L, off = R - 2;
    const int u = g->u, v = g->v, s = g->s;
    B->R = R;
    B->L = L;
    B->hf = g->h / R;
    for (int a = 0; a < 3; a++) B->o[a] = g->lo[a] + (double)(cq[a] - 1) * g->h;
    memset(B->start, 0, (size_t)(nb + 1) * sizeof *B->start);
    int m = 0;
    for (int t = 0; t < 9; t++) {
        int offs[3];
        offs[u] = t % 3;
        offs[v] = t / 3;
        for (int32_t a = run_b[t]; a < run_e[t]; a++) {
            offs[s] = (int)(g->cs[a] - cq[s]) + 1;
            unsigned x = (unsigned)(fine_of(g, a, 0, offs[0], R) - off);
            unsigned y = (unsigned)(fine_of(g, a, 1, offs[1], R) - off);
            unsigned z = (unsigned)(fine_of(g, a, 2, offs[2], R) - off);
            if (x >= (unsigned)L || y >= (unsigned)L || z >= (unsigned)L) continue;
            int key = (int)((z * L + y) * L + x);
            B->key[m] = (int16_t)key;
            B->pos[m++] = a;
            B->start[key + 1]++;
        }
    }
    int32_t sum = 0;
    for (int c = 0; c < nb; c++) {
        int32_t k = B->start[c + 1];
        B->start[c + 1] = sum;
        sum += k;
    }
    for (int t = 0; t < m; t++) {
        int32_t j = B->start[B->key[t] + 1]++;
        const double *p = g->p + 3 * (int64_t)B->pos[t];
        B->bx[j] = p[0];
        B->by[j] = p[1];
        B->bz[j] = p[2];
        B->bid[j] = g->id[B->pos[t]];
    }
}

/* The k best of q among the fine cells within r <= 2 of its fine cell f (in R .. 2R - 1), from
 * scratch. */
static void local_search(const block *B, const double q[3], int32_t self, const int f[3], int r,
                         best *b)
{
    const int L = B->L, off = B->R - 2;
    b->count = 0;
    double w = INFINITY;
    int x0 = f[0] - r - off, x1 = f[0] + r - off, side = 2 * r + 1;
    for (int o = 0; o < side * side; o++) {
        /* r = 1: the centre row first, then its sides, then the corners (as scan_runs) */
        static const int order[9] = {4, 1, 3, 5, 7, 0, 2, 6, 8};
        int rc = r == 1 ? order[o] : o;
        int z = f[2] - r - off + rc / side, y = f[1] - r - off + rc % side;
        int row = (z * L + y) * L;
        for (int32_t t = B->start[row + x0], e = B->start[row + x1 + 1]; t < e; t++) {
            double dx = B->bx[t] - q[0], dy = B->by[t] - q[1], dz = B->bz[t] - q[2];
            double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 <= w && B->bid[t] != self) {
                take(d2, B->bid[t], b);
                w = worst(b);
            }
        }
    }
}

/* Whether the local region within r of f proves the k best: its faces, or where it reaches the
 * block's edge the block's own (the cells beyond it, if any). */
static int local_exact(const cgrid *g, const block *B, const double q[3], const int64_t cq[3],
                       const int f[3], int r, double w)
{
    double gap = INFINITY;
    for (int a = 0; a < 3; a++) {
        double lo = f[a] - r - 1 >= 0   ? B->o[a] + (double)(f[a] - r) * B->hf
                    : cq[a] - 2 >= 0    ? B->o[a]
                                        : -INFINITY;
        double hi = f[a] + r + 1 < 3 * B->R ? B->o[a] + (double)(f[a] + r + 1) * B->hf
                    : cq[a] + 2 < g->dims[a] ? g->lo[a] + (double)(cq[a] + 2) * g->h
                                             : INFINITY;
        double t = q[a] - lo;
        gap = t < gap ? t : gap;
        t = hi - q[a];
        gap = t < gap ? t : gap;
    }
    if (gap == INFINITY) return 1;
    gap -= g->tol;
    return beyond(gap > 0 ? gap * gap : 0.0, w);
}

/* The k best of q among the points of the 9 runs. */
static void refine(const cgrid *g, const int64_t cq[3], const int32_t run_b[9],
                   const int32_t run_e[9], int R, block *B)
{
    if (R == 2) refine_r(g, cq, run_b, run_e, 2, B);
    else refine_r(g, cq, run_b, run_e, SUB, B);
}

static inline void scan_runs(const cgrid *g, const int32_t run_b[9], const int32_t run_e[9],
                             const double q[3], int32_t self, best *b)
{
    const double qx = q[0], qy = q[1], qz = q[2];
    /* the centre column first, then its sides, then the corners: the k-th best falls early and
     * fewer points are taken in */
    static const int order[9] = {4, 1, 3, 5, 7, 0, 2, 6, 8};
    b->count = 0;
    double w = INFINITY;
    for (int o = 0; o < 9; o++)
        for (int32_t a = run_b[order[o]], e = run_e[order[o]]; a < e; a++) {
            const double *p = g->p + 3 * (int64_t)a;
            double dx = p[0] - qx, dy = p[1] - qy, dz = p[2] - qz;
            double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 <= w && g->id[a] != self) {
                take(d2, g->id[a], b);
                w = worst(b);
            }
        }
}

/* The cells that start in sorted positions [begin, end), in order: the 9 neighbouring columns'
 * runs of cells cs - 1 .. cs + 1 found by cursors that only move forward along a column. */
static inline __attribute__((always_inline)) void cells(const cell_job *J, int64_t begin,
                                                         int64_t end, const int k)
{
    const cgrid *g = J->g;
    const int u = g->u, v = g->v, s = g->s;
    block B;
    int32_t cur[9], ecur[9], stop[9], run_b[9], run_e[9];
    int64_t colq = -1;
    int64_t j = begin;
    while (j > 0 && j < end && g->col[j] == g->col[j - 1] && g->cs[j] == g->cs[j - 1]) j++;
    for (int64_t next; j < end; j = next) {
        int64_t c = g->col[j], z = g->cs[j];
        for (next = j + 1; next < g->n && g->col[next] == c && g->cs[next] == z; next++) {}
        int64_t cq[3];
        cq[u] = c % g->dims[u];
        cq[v] = c / g->dims[u];
        cq[s] = z;
        if (c != colq) {
            colq = c;
            for (int t = 0; t < 9; t++) {
                int64_t x = cq[u] + t % 3 - 1, y = cq[v] + t / 3 - 1;
                if (x < 0 || x >= g->dims[u] || y < 0 || y >= g->dims[v]) {
                    cur[t] = ecur[t] = stop[t] = 0;
                } else {
                    cur[t] = ecur[t] = g->colstart[y * g->dims[u] + x];
                    stop[t] = g->colstart[y * g->dims[u] + x + 1];
                }
            }
        }
        int m = 0;
        for (int t = 0; t < 9; t++) {
            /* both ends only move forward as z grows along the column */
            int32_t a = cur[t];
            while (a < stop[t] && g->cs[a] < z - 1) a++;
            cur[t] = a;
            int32_t e = ecur[t] > a ? ecur[t] : a;
            while (e < stop[t] && g->cs[e] <= z + 1) e++;
            ecur[t] = e;
            run_b[t] = a;
            run_e[t] = e;
            m += e - a;
        }
        int R = m <= SMALL_BLOCK ? 1 : m <= REFINE_MID ? 2 : SUB;
        if (R > 1 && m <= CAND_MAX) refine(g, cq, run_b, run_e, R, &B);
        for (int64_t i = j; i < next; i++) {
            int32_t self = g->id[i];
            const double *q = g->p + 3 * i;
            best b;
            b.k = k;
            b.count = 0;
            int done = 0;
            if (R > 1 && m <= CAND_MAX) {
                int f[3];
                for (int a = 0; a < 3; a++) f[a] = fine_of(g, (int32_t)i, a, 1, R);
                for (int r = 1; r <= 2 && !done; r++) {
                    local_search(&B, q, self, f, r, &b);
                    done = local_exact(g, &B, q, cq, f, r, worst(&b));
                }
            }
            if (!done) {
                scan_runs(g, run_b, run_e, q, self, &b);
                widen(g, q, self, cq, &b);
            }
            write_row(J, self, &b);
        }
    }
}

static void cell_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const cell_job *J = ctx;
    if (J->k == 3) cells(J, begin, end, 3); /* the posed scales' k, its loops unrolled */
    else cells(J, begin, end, J->k);
}

static int self_grid(e3g_knn_grid_ws *ws, const src *in, int64_t n, int k, int32_t *idx,
                     double *d2, e3g_err *err)
{
    if (k < 1 || k > GRID_MAX_K)
        return e3g_fail(err, "knn grid: k = %d: expected 1..%d", k, GRID_MAX_K);
    if (n < 1 || n > INT32_MAX)
        return e3g_fail(err, "knn grid: expected 1..2^31-1 points, got %lld", (long long)n);
    cgrid g;
    memset(&g, 0, sizeof g);
    if (box_of(in, n, g.lo, g.ext, &g.s, &g.u, &g.v, &g.tol, err) != 0) return -1;
    g.n = n;
    double heavy = cgrid_layout(&g, &ws->mem, in, estimate_edge(&g, ws, in));
    if (heavy > HEAVY_PER_POINT * (double)n) {
        if (in->d) return column_self(in->d, n, k, idx, d2, NULL, err);
        double *p = e3g_malloc((size_t)n * 3 * sizeof *p);
        for (int64_t i = 0; i < 3 * n; i++) p[i] = in->f[i];
        int rc = column_self(p, n, k, idx, d2, NULL, err);
        free(p);
        return rc;
    }
    cell_job J = {&g, k, idx, d2};
    e3g_parallel_for(n, CELL_CHUNK, cell_chunk, &J);
    return 0;
}

int e3g_knn_self_grid_ws(e3g_knn_grid_ws *ws, const double *pts, int64_t n, int k,
                         int32_t *idx, double *d2, e3g_err *err)
{
    src in = {pts, NULL};
    return self_grid(ws, &in, n, k, idx, d2, err);
}

int e3g_knn_self_grid_wsf(e3g_knn_grid_ws *ws, const float *pts, int64_t n, int k,
                          int32_t *idx, double *d2, e3g_err *err)
{
    src in = {NULL, pts};
    return self_grid(ws, &in, n, k, idx, d2, err);
}

/* One workspace per calling thread, kept for its next call (never freed: about 60 bytes per
 * point of the largest call). */
static _Thread_local e3g_knn_grid_ws *tls_ws;

int e3g_knn_self_grid(const double *pts, int64_t n, int k, int32_t *idx, double *d2,
                      e3g_err *err)
{
    if (!tls_ws) tls_ws = e3g_knn_grid_ws_new();
    return e3g_knn_self_grid_ws(tls_ws, pts, n, k, idx, d2, err);
}
