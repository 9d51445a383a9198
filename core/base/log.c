/* log.c — log lines on stderr ("e3g-subdiv: warning: ...") filtered by level (E3G_LOG or
 * e3g_log_set_level), and a progress reporter. On a terminal the progress line redraws in place
 * about 10 times a second; elsewhere (CI, batch logs) it prints a plain line at most every 5 s and
 * a final "done in" line. One mutex orders all output, so lines from threads never interleave. */
#include "log.h"

#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <pthread.h>
#include <time.h>
#include <unistd.h>

#include "e3g.h"

#define TTY_INTERVAL 0.1   /* seconds between redraws on a terminal */
#define PLAIN_INTERVAL 5.0 /* seconds between plain progress lines */

static pthread_mutex_t log_mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_once_t log_once = PTHREAD_ONCE_INIT;
static char log_prog[64] = "e3gen";
static atomic_int log_level = E3G_LOG_INFO;
static int progress_on_screen; /* a tty progress line is drawn without its newline (under log_mu) */

static const char *level_names[] = {"debug", "info", "warn", "error"};

static void read_env(void)
{
    const char *s = getenv("E3G_LOG");
    if (!s || !*s)
        return;
    for (int i = 0; i < (int)E3G_ARRAY_LEN(level_names); i++)
        if (!strcasecmp(s, level_names[i])) {
            atomic_store(&log_level, i);
            return;
        }
    fprintf(stderr, "%s: warning: E3G_LOG='%s': expected debug|info|warn|error; using info\n",
            log_prog, s);
}

void e3g_log_set_program(const char *name)
{
    pthread_mutex_lock(&log_mu);
    snprintf(log_prog, sizeof log_prog, "%s", name);
    pthread_mutex_unlock(&log_mu);
}

void e3g_log_set_level(e3g_log_level level)
{
    pthread_once(&log_once, read_env); /* so a later first log cannot undo this with the env */
    atomic_store(&log_level, (int)level);
}

static int enabled(e3g_log_level level)
{
    pthread_once(&log_once, read_env);
    return (int)level >= atomic_load(&log_level);
}

/* Under log_mu: removes a half-drawn progress line so a log line starts at column 0. */
static void clear_progress(void)
{
    if (progress_on_screen) {
        fputs("\r\033[K", stderr);
        progress_on_screen = 0;
    }
}

void e3g_log(e3g_log_level level, const char *fmt, ...)
{
    static const char *prefix[] = {"debug: ", "", "warning: ", "error: "};
    if (!enabled(level))
        return;
    char msg[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    size_t n = strlen(msg);
    while (n && msg[n - 1] == '\n') /* callers may or may not end with a newline */
        msg[--n] = '\0';
    const char *pre = (unsigned)level < E3G_ARRAY_LEN(prefix) ? prefix[level] : "";
    pthread_mutex_lock(&log_mu);
    clear_progress();
    fprintf(stderr, "%s: %s%s\n", log_prog, pre, msg);
    fflush(stderr);
    pthread_mutex_unlock(&log_mu);
}

double e3g_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* ---- progress ---- */

struct e3g_progress {
    char what[128];
    int64_t total;
    atomic_llong done;
    int64_t base;  /* done before this run (a resumed job): counted, not in the rate */
    double t0;
    _Atomic double last; /* time of the last line drawn: read racily to skip the lock */
    int tty;
    int quiet;     /* level above info: say nothing */
    char note[160]; /* shown after the counts ("loss 0.03, held-out PSNR 30.4 dB"); under log_mu */
};

static void format_eta(double s, char *buf, size_t cap)
{
    long t = (long)(s + 0.5);
    if (t < 60)
        snprintf(buf, cap, "%lds", t);
    else if (t < 3600)
        snprintf(buf, cap, "%ldm%02lds", t / 60, t % 60);
    else
        snprintf(buf, cap, "%ldh%02ldm", t / 3600, (t / 60) % 60);
}

/* "what: 1234/5000 (24.7%) 512.3/s ETA 7s" */
static void format_status(const e3g_progress *p, int64_t done, double now, char *buf, size_t cap)
{
    double dt = now - p->t0;
    double rate = dt > 0 ? (double)(done - p->base) / dt : 0;
    int n = snprintf(buf, cap, "%s: %lld", p->what, (long long)done);
    if (p->total > 0 && n >= 0 && (size_t)n < cap)
        n += snprintf(buf + n, cap - (size_t)n, "/%lld (%.1f%%)", (long long)p->total,
                      100.0 * (double)done / (double)p->total);
    if (n >= 0 && (size_t)n < cap)
        n += snprintf(buf + n, cap - (size_t)n, " %.1f/s", rate);
    if (p->total > 0 && rate > 0 && done < p->total && n >= 0 && (size_t)n < cap) {
        char eta[32];
        format_eta((double)(p->total - done) / rate, eta, sizeof eta);
        snprintf(buf + n, cap - (size_t)n, " ETA %s", eta);
    }
}

/* Under log_mu. */
static void draw(e3g_progress *p, int64_t done, double now)
{
    char line[720];
    format_status(p, done, now, line, sizeof line);
    if (p->note[0]) {
        size_t len = strlen(line);
        snprintf(line + len, sizeof line - len, ", %s", p->note);
    }
    if (p->tty) {
        fprintf(stderr, "\r%s: %s\033[K", log_prog, line);
        progress_on_screen = 1;
    } else {
        fprintf(stderr, "%s: %s\n", log_prog, line);
    }
    fflush(stderr);
    atomic_store(&p->last, now);
}

e3g_progress *e3g_progress_begin(const char *what, int64_t total)
{
    e3g_progress *p = e3g_calloc(1, sizeof *p);
    snprintf(p->what, sizeof p->what, "%s", what);
    p->total = total;
    atomic_init(&p->done, 0);
    p->t0 = e3g_now();
    atomic_init(&p->last, p->t0);
    p->tty = isatty(STDERR_FILENO);
    p->quiet = !enabled(E3G_LOG_INFO);
    return p;
}

void e3g_progress_add(e3g_progress *p, int64_t done_delta)
{
    int64_t done = atomic_fetch_add(&p->done, done_delta) + done_delta;
    if (p->quiet)
        return;
    double now = e3g_now();
    double interval = p->tty ? TTY_INTERVAL : PLAIN_INTERVAL;
    if (now - atomic_load(&p->last) < interval)
        return;
    if (pthread_mutex_trylock(&log_mu) != 0)
        return; /* someone is printing; a worker never waits for the terminal */
    if (now - atomic_load(&p->last) >= interval) /* another thread may have drawn meanwhile */
        draw(p, done, now);
    pthread_mutex_unlock(&log_mu);
}

void e3g_progress_note(e3g_progress *p, const char *fmt, ...)
{
    if (!p)
        return;
    pthread_mutex_lock(&log_mu);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(p->note, sizeof p->note, fmt, ap);
    va_end(ap);
    pthread_mutex_unlock(&log_mu);
}

void e3g_progress_resume(e3g_progress *p, int64_t done)
{
    if (!p)
        return;
    p->base = done;
    atomic_store(&p->done, done);
}

void e3g_progress_end(e3g_progress *p)
{
    if (!p)
        return;
    if (!p->quiet) {
        int64_t done = atomic_load(&p->done);
        double dt = e3g_now() - p->t0;
        double rate = dt > 0 ? (double)(done - p->base) / dt : 0;
        char count[64];
        if (p->total > 0)
            snprintf(count, sizeof count, "%lld/%lld", (long long)done, (long long)p->total);
        else
            snprintf(count, sizeof count, "%lld", (long long)done);
        pthread_mutex_lock(&log_mu);
        clear_progress();
        fprintf(stderr, "%s: %s: %s done in %.1fs (%.1f/s)\n", log_prog, p->what, count, dt, rate);
        fflush(stderr);
        pthread_mutex_unlock(&log_mu);
    }
    free(p);
}
