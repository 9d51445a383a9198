/* contact_sheet.c — the views contact sheet: a grid of identities x azimuths (middle ring) made
 * from the PNGs on disk, each box-filtered by a whole factor into its tile, with thin grey
 * gutters. The views' RGB is already composited over white (views.h), so alpha is not needed
 * here. Renders nothing itself, so it is cheap to run after all shards of a views run. */
#include "contact_sheet.h"

#include "config.h"
#include "image.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { GUTTER = 4 };
static const float GUTTER_GREY = 0.75f;

void e3g_sheet_opts_default(e3g_sheet_opts *o)
{
    o->max_identities = (int)e3g_config_int(NULL, "views", "sheet_identities"); /* schema's */
    o->columns = (int)e3g_config_int(NULL, "views", "sheet_views");
    o->tile = 128;
}

/* Box-filters a view (side res, c channels) by factor f into the sheet at (x0, y0). */
static void paste_tile(float *sheet, int sw, int x0, int y0, const float *img, int res, int c,
                       int f)
{
    int t = res / f;
    for (int j = 0; j < t; j++)
        for (int i = 0; i < t; i++) {
            float acc[3] = {0, 0, 0};
            for (int dy = 0; dy < f; dy++)
                for (int dx = 0; dx < f; dx++) {
                    const float *p = img + (size_t)c * ((size_t)(j * f + dy) * res + i * f + dx);
                    for (int k = 0; k < 3; k++)
                        acc[k] += p[c >= 3 ? k : 0];
                }
            float *o = sheet + 3 * ((size_t)(y0 + j) * sw + x0 + i);
            for (int k = 0; k < 3; k++)
                o[k] = acc[k] / (float)(f * f);
        }
}

static int paste_view(float *sheet, int sw, int x0, int y0, const char *path, int res, int f,
                      e3g_err *err)
{
    float *img = NULL;
    int w, h, c;
    if (e3g_image_read(path, &img, &w, &h, &c, err) != 0)
        return e3g_failwrap(err, "contact sheet: view");
    int rc = 0;
    if (w != res || h != res)
        rc = e3g_fail(err, "contact sheet: %s is %dx%d, expected %dx%d as configured", path, w,
                      h, res, res);
    else
        paste_tile(sheet, sw, x0, y0, img, res, c, f);
    free(img);
    return rc;
}

int e3g_contact_sheet(const char *views_dir, char *const *ids, int nids,
                      const e3g_views_opts *vo, const e3g_sheet_opts *so, const char *out_path,
                      e3g_err *err)
{
    int rows = nids < so->max_identities ? nids : so->max_identities;
    int cols = so->columns < vo->azimuths ? so->columns : vo->azimuths;
    if (rows < 1 || cols < 1 || so->tile < 1)
        return e3g_fail(err, "contact sheet: %d identities x %d views (tile %d), expected at "
                        "least one of each", rows, cols, so->tile);
    int res = vo->resolution;
    int f = (res + so->tile - 1) / so->tile, t = res / f;
    int sw = cols * t + (cols + 1) * GUTTER, sh = rows * t + (rows + 1) * GUTTER;
    float *sheet = e3g_malloc((size_t)sw * sh * 3 * sizeof *sheet);
    for (size_t i = 0; i < (size_t)sw * sh * 3; i++)
        sheet[i] = GUTTER_GREY;
    int e = vo->elevations / 2; /* the middle ring (the equator for 1 or 3 rings) */
    int rc = 0;
    for (int r = 0; r < rows && rc == 0; r++)
        for (int k = 0; k < cols && rc == 0; k++) {
            char name[32], path[4400];
            e3g_views_file_name(k * vo->azimuths / cols, e, name, sizeof name);
            snprintf(path, sizeof path, "%s/%s/%s", views_dir, ids[r], name);
            rc = paste_view(sheet, sw, GUTTER + k * (t + GUTTER), GUTTER + r * (t + GUTTER),
                            path, res, f, err);
        }
    if (rc == 0)
        rc = e3g_image_write(out_path, sheet, sw, sh, 3, err);
    free(sheet);
    return rc;
}
