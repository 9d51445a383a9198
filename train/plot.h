/* plot.h — line charts as PNG (train/loss.png): curves over a shared x axis, optional log y, a
 * frame, tick labels and a legend drawn with a built-in 5x7 bitmap font. No dependencies beyond
 * core/image. Deterministic pixels. */
#ifndef E3G_PLOT_H
#define E3G_PLOT_H

#include "e3g.h"

typedef struct e3g_plot_series {
    const char *name;     /* legend text (ASCII) */
    const double *y;      /* npoints values; non-finite values are gaps */
    int right_axis;       /* 1: plotted against a second y axis on the right (e.g. PSNR) */
} e3g_plot_series;

/* Writes a width x height RGB PNG atomically. x: npoints increasing values (e.g. steps);
 * log_y: logarithmic left axis (non-positive values are gaps). Errors: no points, bad sizes,
 * write failures (naming the path). */
int e3g_plot_write(const char *path, int width, int height, const char *title, const double *x,
                   int npoints, const e3g_plot_series *series, int nseries, int log_y,
                   e3g_err *err);

#endif
