/* e3g.c — the error record and the allocation helpers every module uses. Errors are formatted
 * into a caller-owned buffer; allocation failure is the one condition that aborts. */
#include "e3g.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int e3g_fail(e3g_err *err, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return -1;
}

int e3g_failwrap(e3g_err *err, const char *fmt, ...)
{
    if (!err)
        return -1;
    char prefix[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(prefix, sizeof prefix, fmt, ap);
    va_end(ap);
    size_t np = strlen(prefix), nm = strlen(err->msg);
    if (np + 2 >= sizeof err->msg)
        np = sizeof err->msg - 3;
    if (np + 2 + nm >= sizeof err->msg)
        nm = sizeof err->msg - np - 3;
    memmove(err->msg + np + 2, err->msg, nm);
    memcpy(err->msg, prefix, np);
    err->msg[np] = ':';
    err->msg[np + 1] = ' ';
    err->msg[np + 2 + nm] = '\0';
    return -1;
}

static void *oom(size_t n)
{
    fprintf(stderr, "e3gen: out of memory allocating %zu bytes\n", n);
    abort();
}

void *e3g_malloc(size_t n)
{
    void *p = malloc(n ? n : 1);
    return p ? p : oom(n);
}

void *e3g_calloc(size_t count, size_t size)
{
    void *p = calloc(count ? count : 1, size ? size : 1);
    return p ? p : oom(count * size);
}

void *e3g_realloc(void *p, size_t n)
{
    void *q = realloc(p, n ? n : 1);
    return q ? q : oom(n);
}

char *e3g_strdup(const char *s)
{
    size_t n = strlen(s) + 1;
    return memcpy(e3g_malloc(n), s, n);
}
