/* log.h — logging to stderr and a progress line. On a terminal the progress line redraws in place
 * with rate and ETA; otherwise it prints a plain log line at most every few seconds (and at the
 * end), so logs in CI and batch jobs stay readable. */
#ifndef E3G_LOG_H
#define E3G_LOG_H

#include <stdint.h>

typedef enum { E3G_LOG_DEBUG, E3G_LOG_INFO, E3G_LOG_WARN, E3G_LOG_ERROR } e3g_log_level;

/* Program name shown in each line ("e3g-subdiv"); default "e3gen". */
void e3g_log_set_program(const char *name);
void e3g_log_set_level(e3g_log_level level);  /* also from env E3G_LOG=debug|info|warn|error */
void e3g_log(e3g_log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
#define e3g_info(...) e3g_log(E3G_LOG_INFO, __VA_ARGS__)
#define e3g_warn(...) e3g_log(E3G_LOG_WARN, __VA_ARGS__)
#define e3g_error(...) e3g_log(E3G_LOG_ERROR, __VA_ARGS__)
#define e3g_debug(...) e3g_log(E3G_LOG_DEBUG, __VA_ARGS__)

/* Progress over `total` units of work named `what` ("texels", "steps"). Thread-safe update. */
typedef struct e3g_progress e3g_progress;
e3g_progress *e3g_progress_begin(const char *what, int64_t total);
void e3g_progress_add(e3g_progress *p, int64_t done_delta);
/* Starts the count at done (work a resumed job did before): shown in the counts, left out of the
 * rate and so of the ETA. Call before the first e3g_progress_add. */
void e3g_progress_resume(e3g_progress *p, int64_t done);
void e3g_progress_end(e3g_progress *p); /* prints the final line and frees */
/* Text shown after the counts on the following progress lines (training: the loss and the last
 * held-out PSNR). */
void e3g_progress_note(e3g_progress *p, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Monotonic seconds. */
double e3g_now(void);

#endif
