/* fsutil.c — atomic output files (temp name beside the target, fsync, rename), mkdir -p and
 * whole-file reads, rm -rf. Every artifact in the project is written through e3g_out_* so that a killed
 * program leaves at most a "<name>.tmp.<pid>" file, never a half-written artifact. */
#include "fsutil.h"

#include <dirent.h>
#include <errno.h>
#include <ftw.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

int e3g_mkdirs(const char *dir, e3g_err *err)
{
    char buf[4096];
    size_t n = strlen(dir);
    if (n == 0)
        return 0;
    if (n >= sizeof buf)
        return e3g_fail(err, "%s: path too long", dir);
    memcpy(buf, dir, n + 1);
    for (size_t i = 1; i <= n; i++) {
        if (buf[i] != '/' && buf[i] != '\0')
            continue;
        char c = buf[i];
        buf[i] = '\0';
        if (mkdir(buf, 0777) != 0 && errno != EEXIST)
            return e3g_fail(err, "%s: cannot create directory: %s", buf, strerror(errno));
        buf[i] = c;
    }
    struct stat st;
    if (stat(dir, &st) != 0 || !S_ISDIR(st.st_mode))
        return e3g_fail(err, "%s: not a directory", dir);
    return 0;
}

int e3g_mkdirs_for(const char *path, e3g_err *err)
{
    const char *slash = strrchr(path, '/');
    if (!slash || slash == path)
        return 0;
    char dir[4096];
    size_t n = (size_t)(slash - path);
    if (n >= sizeof dir)
        return e3g_fail(err, "%s: path too long", path);
    memcpy(dir, path, n);
    dir[n] = '\0';
    return e3g_mkdirs(dir, err);
}

int e3g_out_open(e3g_out *o, const char *path, e3g_err *err)
{
    memset(o, 0, sizeof *o);
    if (strlen(path) >= sizeof o->path)
        return e3g_fail(err, "%s: path too long", path);
    if (e3g_mkdirs_for(path, err) != 0)
        return -1;
    snprintf(o->path, sizeof o->path, "%s", path);
    snprintf(o->tmp, sizeof o->tmp, "%s.tmp.%ld", path, (long)getpid());
    o->fp = fopen(o->tmp, "wb");
    if (!o->fp)
        return e3g_fail(err, "%s: cannot create: %s", o->tmp, strerror(errno));
    return 0;
}

int e3g_out_commit(e3g_out *o, e3g_err *err)
{
    if (!o->fp)
        return e3g_fail(err, "%s: not open", o->path);
    /* saved: errno of the first call that failed, the reason worth reporting */
    int bad = ferror(o->fp), saved = 0;
    if (fflush(o->fp) != 0) {
        bad = 1;
        saved = errno;
    }
    if (!bad && fsync(fileno(o->fp)) != 0) {
        bad = 1;
        saved = errno;
    }
    if (fclose(o->fp) != 0) {
        if (!saved)
            saved = errno;
        bad = 1;
    }
    o->fp = NULL;
    if (bad) {
        remove(o->tmp);
        return e3g_fail(err, "%s: write failed: %s", o->path, strerror(saved ? saved : EIO));
    }
    if (rename(o->tmp, o->path) != 0) {
        saved = errno;
        remove(o->tmp);
        return e3g_fail(err, "%s: cannot rename into place: %s", o->path, strerror(saved));
    }
    return 0;
}

void e3g_out_abort(e3g_out *o)
{
    if (o->fp) {
        fclose(o->fp);
        o->fp = NULL;
    }
    if (o->tmp[0])
        remove(o->tmp);
}

int e3g_write_file_atomic(const char *path, const void *data, size_t n, e3g_err *err)
{
    e3g_out o;
    if (e3g_out_open(&o, path, err) != 0)
        return -1;
    if (n && fwrite(data, 1, n, o.fp) != n) {
        e3g_out_abort(&o);
        return e3g_fail(err, "%s: write failed: %s", path, strerror(errno));
    }
    return e3g_out_commit(&o, err);
}

int e3g_read_file(const char *path, char **data, size_t *n, e3g_err *err)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return e3g_fail(err, "%s: cannot open: %s", path, strerror(errno));
    size_t cap = 1 << 16, len = 0;
    char *buf = e3g_malloc(cap + 1);
    for (;;) {
        size_t got = fread(buf + len, 1, cap - len, fp);
        len += got;
        if (len < cap)
            break;
        cap *= 2;
        buf = e3g_realloc(buf, cap + 1);
    }
    int bad = ferror(fp), saved = errno;
    fclose(fp);
    if (bad) {
        free(buf);
        return e3g_fail(err, "%s: read failed: %s", path, strerror(saved)); /* e.g. a directory */
    }
    buf[len] = '\0';
    *data = buf;
    *n = len;
    return 0;
}

int e3g_file_exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0;
}

static int remove_entry(const char *path, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path) != 0 && errno != ENOENT ? -1 : 0;
}

int e3g_rmtree(const char *path, e3g_err *err)
{
    struct stat st;
    if (lstat(path, &st) != 0)
        return 1;
    /* Depth first, never following links: a link is removed, not what it points to. */
    if (nftw(path, remove_entry, 16, FTW_DEPTH | FTW_PHYS) != 0)
        return e3g_fail(err, "%s: cannot remove: %s", path, strerror(errno));
    return 0;
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

int e3g_list_dirs(const char *dir, int skip_tmp, const char *what, char ***names, int *n,
                  e3g_err *err)
{
    *names = NULL;
    *n = 0;
    DIR *d = opendir(dir);
    if (!d)
        return e3g_fail(err, "%s: cannot %s: %s", dir, what, strerror(errno));
    char **v = NULL;
    int cnt = 0, cap = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL) {
        if (e->d_name[0] == '.' || (skip_tmp && strstr(e->d_name, ".tmp.")))
            continue;
        char path[4400];
        struct stat st;
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode))
            continue;
        if (cnt == cap) {
            cap = cap ? 2 * cap : 64;
            v = e3g_realloc(v, (size_t)cap * sizeof *v);
        }
        v[cnt++] = e3g_strdup(e->d_name);
    }
    closedir(d);
    if (cnt > 1)
        qsort(v, (size_t)cnt, sizeof *v, cmp_str);
    *names = v;
    *n = cnt;
    return 0;
}

void e3g_free_names(char **names, int n)
{
    for (int i = 0; i < n; i++)
        free(names[i]);
    free(names);
}
