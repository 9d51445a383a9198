/* threads.h — the project's one threading model: a fixed pool of POSIX threads running
 * static-partition parallel-for loops. Work is split into chunks whose boundaries depend only on
 * the problem size and the chunk size, never on the thread count, and each chunk writes only its
 * own outputs; reductions combine per-chunk partials in chunk order. So results are bit-identical
 * for any thread count (the determinism rule), and no OpenMP runtime is involved (sanitizers
 * and Embree's own TBB threads coexist with plain pthreads without surprises). */
#ifndef E3G_THREADS_H
#define E3G_THREADS_H

#include <stdint.h>

/* Sets the number of worker threads (>= 1); 0 means the number of online CPUs, also the default.
 * The env E3G_THREADS overrides the default. */
void e3g_threads_set(int n);
int e3g_threads_get(void);

/* Calls fn(ctx, begin, end, chunk_index) for consecutive chunks [begin, end) of [0, n), each of
 * at most `chunk` items (chunk <= 0 picks a size from n alone). Chunks run concurrently on the
 * pool; the call returns when all are done. chunk_index is begin / chunk. Nested calls from inside
 * fn run serially on the calling thread. */
typedef void (*e3g_range_fn)(void *ctx, int64_t begin, int64_t end, int64_t chunk_index);
void e3g_parallel_for(int64_t n, int64_t chunk, e3g_range_fn fn, void *ctx);

/* Number of chunks e3g_parallel_for will make for (n, chunk): for sizing per-chunk partials. */
int64_t e3g_parallel_chunks(int64_t n, int64_t chunk);

#endif
