/* stamp.h — stage stamps: what a stage was last run from (its canonical config text, the content
 * hashes of its inputs, its program's version) and what it wrote (content hashes of its outputs),
 * stored as <work_dir>/.e3gen/<stage>.stamp (JSON). A stage is fresh when the stamp it would have
 * now equals the stored one and every output still has the recorded content. Content, never
 * mtimes: touching a file changes nothing. A stage with a resumable output also has
 * <stage>.started while it runs: what a run that did not finish was started from. */
#ifndef E3G_PIPELINE_STAMP_H
#define E3G_PIPELINE_STAMP_H

#include "e3g.h"
#include "hash.h"
#include "graph.h"

/* Reasons a stage is stale, joined by "; ". */
typedef struct e3g_why {
    char text[4096];
    int n;
} e3g_why;

void e3g_why_add(e3g_why *w, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

typedef struct e3g_stamp e3g_stamp;

void e3g_stamp_free(e3g_stamp *st);

/* The stamp stage s would have now, without outputs. Returns 0 with *out set; 1 when it cannot
 * be computed because an input is missing (why says which; *out NULL); -1 on error (the
 * program is missing or its --version fails, an input cannot be read). */
int e3g_stamp_compute(const e3g_stage *s, const e3g_pipeline *p, e3g_stamp **out, e3g_why *why,
                      e3g_err *err);

/* The key: XXH3-128 of everything but the outputs. */
e3g_hash128 e3g_stamp_key(const e3g_stamp *st);

/* Hashes the stage's enabled outputs into st; fails naming an output that is missing. */
int e3g_stamp_add_outputs(e3g_stamp *st, const e3g_stage *s, const e3g_pipeline *p,
                          e3g_err *err);
/* Whether two stamps record the same outputs with the same content. */
int e3g_stamp_outputs_equal(const e3g_stamp *a, const e3g_stamp *b);

/* <work_dir>/.e3gen/<stage>.stamp, malloc'd. */
char *e3g_stamp_path(const e3g_pipeline *p, const char *stage);
/* <work_dir>/.e3gen/<stage>.started, malloc'd: the stamp (without outputs) a stage with a
 * resumable output was last started with; written before its program runs, removed when it
 * completes. What a run that did not finish left behind was made from these inputs. */
char *e3g_started_path(const e3g_pipeline *p, const char *stage);
/* Whether `now` comes from the same program version, external files and input artifacts as
 * `old`; the config sections are not compared (nor an external that the config now names by
 * another path: that is a config change). 1 when they are the same; 0 when not, with why
 * saying what changed. */
int e3g_stamp_same_inputs(const e3g_stamp *old, const e3g_stamp *now, e3g_why *why);
/* Reads a stamp file: 0 with *out set; 1 when there is none; -1 when it cannot be read or
 * parsed (err says why). */
int e3g_stamp_read(const char *path, e3g_stamp **out, e3g_err *err);
/* Writes atomically (temp + rename). */
int e3g_stamp_write(const e3g_stamp *st, const char *path, e3g_err *err);

/* Freshness of stage s. Returns 1 fresh, 0 stale (why filled), -1 error. On success *now_out is
 * the current stamp (NULL when an input is missing) and *old_out the stored one (NULL when
 * there is none); both may be NULL pointers when the caller does not want them. */
int e3g_stage_check(const e3g_stage *s, const e3g_pipeline *p, e3g_stamp **now_out,
                    e3g_stamp **old_out, e3g_why *why, e3g_err *err);

/* Content hash of an artifact. A file: its bytes. A directory: the sorted list of
 * (relative path, content hash) of the files below it, skipping "*.tmp.*" leftovers.
 * Returns 0; 1 when it does not exist (or is not of the declared kind); -1 on read errors. */
int e3g_artifact_hash(const char *path, int is_dir, e3g_hash128 *out, e3g_err *err);

#endif
