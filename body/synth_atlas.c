/* synth_atlas.c — UV atlas of the synthetic body: every shell's rectangular chart (its size is
 * the surface's, times a density weight) is placed by skyline bottom-left packing, tallest
 * first, each in a cell one gap larger than the chart; the skyline width is searched for the
 * smallest enclosing square, and the gap re-solved so it is at least E3G_SYNTH_UV_MARGIN after
 * scaling into [0,1]^2. Charts never overlap each other or leave the unit square. */
#include "synth_atlas.h"

#include "e3g.h"

#include <stdlib.h>

typedef struct placed {
    double x, y; /* lower-left corner of the chart, atlas units */
} placed;

typedef struct span {
    double x, w, y; /* the skyline is at height y over [x, x + w) */
} span;

/* Chart order for packing: tallest first, ties by shell id (insertion sort: a few dozen). */
static void sort_by_height(const e3g_smesh *m, int *order)
{
    for (int i = 0; i < m->nshells; i++)
        order[i] = i;
    for (int i = 1; i < m->nshells; i++) {
        int s = order[i], j = i;
        while (j > 0 && m->shells[order[j - 1]].uv_h < m->shells[s].uv_h) {
            order[j] = order[j - 1];
            j--;
        }
        order[j] = s;
    }
}

/* Height of the skyline under [x, x + w), starting the scan at span i. */
static double floor_under(const span *sk, int n, int i, double x, double w)
{
    double y = 0.0;
    for (; i < n && sk[i].x < x + w; i++)
        if (sk[i].x + sk[i].w > x && sk[i].y > y)
            y = sk[i].y;
    return y;
}

/* Raises the skyline to y over [x, x + w): keeps what is left and right of it (splitting the
 * spans it cuts), replaces what it covers. At most two spans are added per chart. */
static int raise(span *sk, int n, double x, double w, double y)
{
    span out[2 * E3G_SYNTH_MAX_CHARTS + 2];
    int k = 0, done = 0;
    for (int i = 0; i < n; i++) {
        double a = sk[i].x, b = sk[i].x + sk[i].w;
        if (b <= x) {
            out[k++] = sk[i];
            continue;
        }
        if (a < x)
            out[k++] = (span){a, x - a, sk[i].y};
        if (!done && a < x + w) {
            out[k++] = (span){x, w, y};
            done = 1;
        }
        if (b > x + w)
            out[k++] = a >= x + w ? sk[i] : (span){x + w, b - x - w, sk[i].y};
    }
    for (int i = 0; i < k; i++)
        sk[i] = out[i];
    return k;
}

/* Skyline packing into width W with gap g; returns the side of the enclosing square, or a huge
 * value if some chart does not fit the width. */
static double skyline(const e3g_smesh *m, const int *order, double W, double g, placed *out)
{
    span sk[2 * E3G_SYNTH_MAX_CHARTS + 2] = {{0.0, W, 0.0}};
    int n = 1;
    double top = 0.0, right = 0.0;
    for (int c = 0; c < m->nshells; c++) {
        const e3g_shell *sh = &m->shells[order[c]];
        double w = sh->uv_w + g, h = sh->uv_h + g, best_y = 0.0, best_x = -1.0;
        for (int i = 0; i < n; i++) {
            if (sk[i].x + w > W * (1.0 + 1e-12))
                break;
            double y = floor_under(sk, n, i, sk[i].x, w);
            if (best_x < 0.0 || y + h < best_y + h - 1e-15) {
                best_y = y;
                best_x = sk[i].x;
            }
        }
        if (best_x < 0.0)
            return 1e30;
        out[order[c]].x = best_x + 0.5 * g;
        out[order[c]].y = best_y + 0.5 * g;
        n = raise(sk, n, best_x, w, best_y + h);
        top = best_y + h > top ? best_y + h : top;
        right = best_x + w > right ? best_x + w : right;
    }
    return top > right ? top : right;
}

/* Tries skyline widths between the widest chart and the sum of all widths. */
static double best_packing(const e3g_smesh *m, const int *order, double g, placed *out)
{
    double wmax = 0.0, wsum = 0.0;
    for (int s = 0; s < m->nshells; s++) {
        double w = m->shells[s].uv_w + g;
        wmax = w > wmax ? w : wmax;
        wsum += w;
    }
    double best = -1.0, bestW = wmax;
    const int steps = 400;
    for (int i = 0; i <= steps; i++) {
        double W = wmax + (wsum - wmax) * i / steps;
        double side = skyline(m, order, W, g, out);
        if (best < 0.0 || side < best) {
            best = side;
            bestW = W;
        }
    }
    return skyline(m, order, bestW, g, out);
}

void e3g_synth_pack_atlas(e3g_smesh *m)
{
    int *order = e3g_malloc((size_t)m->nshells * sizeof(int));
    placed *pl = e3g_malloc((size_t)m->nshells * sizeof(placed));
    sort_by_height(m, order);
    /* The gap is in atlas units, the margin in normalised ones: iterate to a fixed point, with
     * the gap kept a little larger than needed. */
    double g = 0.0, side = best_packing(m, order, g, pl);
    for (int it = 0; it < 8; it++) {
        g = 1.05 * E3G_SYNTH_UV_MARGIN * side;
        side = best_packing(m, order, g, pl);
    }
    for (int s = 0; s < m->nshells; s++) {
        const e3g_shell *sh = &m->shells[s];
        for (int t = sh->vt0; t < sh->vt0 + sh->nvt; t++) {
            m->vt[2 * t] = (pl[s].x + m->vt[2 * t]) / side;
            m->vt[2 * t + 1] = (pl[s].y + m->vt[2 * t + 1]) / side;
        }
    }
    free(order);
    free(pl);
}
