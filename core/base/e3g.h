/* e3g.h — what every e3gen file needs: the error record, status convention and small helpers.
 * Convention: functions return 0 on success and -1 on failure, having written a message a user
 * can read into an e3g_err (file, field, what was expected). No library function exits or aborts
 * on bad input; only programs (main) turn an error into a non-zero exit. */
#ifndef E3G_H
#define E3G_H

#include <stddef.h>
#include <stdint.h>

#define E3G_VERSION "0.1.0"

typedef struct e3g_err {
    char msg[2048];
} e3g_err;

/* Formats the message into err (if err is non-NULL) and returns -1, so error paths read
 * `return e3g_fail(err, "%s: array '%s': expected ...", path, name);`. */
int e3g_fail(e3g_err *err, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Prefixes context to an existing message: "ctx: old message". Returns -1. */
int e3g_failwrap(e3g_err *err, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Allocation that never returns NULL for n > 0: out of memory is the one thing we abort on. */
void *e3g_malloc(size_t n);
void *e3g_calloc(size_t count, size_t size);
void *e3g_realloc(void *p, size_t n);
char *e3g_strdup(const char *s);

#define E3G_ARRAY_LEN(a) (sizeof(a) / sizeof((a)[0]))

#endif
