/* contact_sheet.h — a PNG grid of already rendered views for a person to look at: rows are
 * identities, columns azimuths of the middle elevation ring, each view box-filtered down to a
 * tile and composited over white. Reads views/<id>/<aa>_<e>.png as e3g-views wrote them. */
#ifndef E3G_CONTACT_SHEET_H
#define E3G_CONTACT_SHEET_H

#include "views.h"

typedef struct e3g_sheet_opts {
    int max_identities; /* rows: the first identities in sorted order (default 6) */
    int columns;        /* azimuths, evenly spaced over the ring (default 6; at most azimuths) */
    int tile;           /* largest tile side in pixels (default 128); views are shrunk by a
                           whole factor to fit */
} e3g_sheet_opts;

/* The [views] sheet keys' schema defaults (config_schema.c); tile 128. */
void e3g_sheet_opts_default(e3g_sheet_opts *o);

/* Writes out_path from views_dir/<ids[r]>/... for the first rows of ids. Errors name the view
 * file that is missing or unreadable. */
int e3g_contact_sheet(const char *views_dir, char *const *ids, int nids,
                      const e3g_views_opts *vo, const e3g_sheet_opts *so, const char *out_path,
                      e3g_err *err);

#endif
