/* fsutil.h — files written the way every stage must write them: to a temporary name beside the
 * target, flushed, then renamed into place, so a killed program never leaves a half-written file
 * under the real name. Also mkdir -p, rm -rf, whole-file reads and folder listings. */
#ifndef E3G_FSUTIL_H
#define E3G_FSUTIL_H

#include "e3g.h"
#include <stdio.h>

/* An output file being written. e3g_out_open creates "<path>.tmp.<pid>" (creating parent
 * directories); e3g_out_commit fsyncs, closes and renames it to path; e3g_out_abort removes it. */
typedef struct e3g_out {
    FILE *fp;
    char path[4096];
    char tmp[4096 + 32];
} e3g_out;

int e3g_out_open(e3g_out *o, const char *path, e3g_err *err);
int e3g_out_commit(e3g_out *o, e3g_err *err);
void e3g_out_abort(e3g_out *o);

/* Writes a whole buffer atomically (open, write, commit). */
int e3g_write_file_atomic(const char *path, const void *data, size_t n, e3g_err *err);

/* Reads a whole file; *data is malloc'd (NUL-terminated for convenience, not counted in *n). */
int e3g_read_file(const char *path, char **data, size_t *n, e3g_err *err);

/* mkdir -p. */
int e3g_mkdirs(const char *dir, e3g_err *err);
/* mkdir -p of the directory part of path. */
int e3g_mkdirs_for(const char *path, e3g_err *err);

int e3g_file_exists(const char *path);

/* rm -rf path (a file, or a directory and everything under it; links are removed, never
 * followed): 0 when removed, 1 when path did not exist, -1 on failure. */
int e3g_rmtree(const char *path, e3g_err *err);

/* The names of dir's sub-folders, sorted by strcmp: hidden names (leading '.') skipped, and with
 * skip_tmp also "*.tmp.*" leftovers of interrupted writes. *names is malloc'd (free with
 * e3g_free_names); none is an empty list. Fails "DIR: cannot WHAT: reason" when dir cannot be
 * opened. */
int e3g_list_dirs(const char *dir, int skip_tmp, const char *what, char ***names, int *n,
                  e3g_err *err);
void e3g_free_names(char **names, int n);

#endif
