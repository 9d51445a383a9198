/* threads.c — the project's parallel-for: a persistent pool of pthreads, created on first use,
 * that runs the chunks of one loop at a time. Chunk boundaries depend only on (n, chunk), chunks
 * are claimed through an atomic counter, and the calling thread works too; so which thread runs
 * a chunk varies but what each chunk computes does not. Nested or concurrent calls run serially
 * on their own thread. The pool is joined at exit, so leak checkers stay quiet. */
#include "threads.h"

#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "e3g.h"
#include "log.h"

#define MAX_THREADS 256

typedef struct {
    e3g_range_fn fn;
    void *ctx;
    int64_t n, chunk, nchunks;
} job;

static struct {
    pthread_mutex_t mu;      /* guards everything below but `next` */
    pthread_cond_t wake;     /* workers: a new generation or shutdown */
    pthread_cond_t idle;     /* caller: the last worker finished the generation */
    pthread_t *tids;
    int nworkers;            /* threads in the pool (the caller is one more) */
    int shutdown;
    uintptr_t gen;           /* bumped once per loop */
    int busy;                /* workers still on the current generation */
    job cur;
    atomic_llong next;       /* next chunk to claim */
} pool = {.mu = PTHREAD_MUTEX_INITIALIZER, .wake = PTHREAD_COND_INITIALIZER,
            .idle = PTHREAD_COND_INITIALIZER};

/* One loop at a time on the pool; a second caller (another thread) runs its loop serially. */
static pthread_mutex_t submit_mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_once_t env_once = PTHREAD_ONCE_INIT;
static atomic_int want_threads;    /* total threads for a loop, caller included */
static int env_threads;            /* E3G_THREADS, 0 if unset */
static _Thread_local int in_loop;  /* this thread is running a chunk: nested calls go serial */

static int online_cpus(void)
{
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n < 1 ? 1 : n > MAX_THREADS ? MAX_THREADS : (int)n;
}

static void read_env(void)
{
    const char *s = getenv("E3G_THREADS");
    if (s && *s) {
        char *end;
        long n = strtol(s, &end, 10);
        if (*end || n < 0 || n > MAX_THREADS)
            e3g_warn("E3G_THREADS='%s': expected an integer in [0, %d]; ignored", s, MAX_THREADS);
        else
            env_threads = (int)n;
    }
    if (atomic_load(&want_threads) == 0)
        atomic_store(&want_threads, env_threads > 0 ? env_threads : online_cpus());
}

void e3g_threads_set(int n)
{
    pthread_once(&env_once, read_env);
    if (n <= 0)
        n = env_threads > 0 ? env_threads : online_cpus();
    if (n > MAX_THREADS)
        n = MAX_THREADS;
    atomic_store(&want_threads, n); /* the pool is resized by the next loop */
}

int e3g_threads_get(void)
{
    pthread_once(&env_once, read_env);
    return atomic_load(&want_threads);
}

int64_t e3g_parallel_chunks(int64_t n, int64_t chunk)
{
    if (n <= 0)
        return 0;
    if (chunk <= 0)
        chunk = n / 64 + (n % 64 != 0); /* ceil(n / 64): a function of n alone */
    return n / chunk + (n % chunk != 0);
}

static int64_t chunk_size(int64_t n, int64_t chunk)
{
    if (chunk > 0)
        return chunk;
    int64_t c = n / 64 + (n % 64 != 0);
    return c < 1 ? 1 : c;
}

static void run_chunks(const job *j)
{
    int64_t c;
    while ((c = atomic_fetch_add(&pool.next, 1)) < j->nchunks) {
        int64_t b = c * j->chunk;
        int64_t e = b + j->chunk < j->n ? b + j->chunk : j->n;
        j->fn(j->ctx, b, e, c);
    }
}

/* arg: the generation current when the worker was made; it waits for the next one. (Reading
 * pool.gen here instead could miss a loop the caller started before this thread got going.) */
static void *worker(void *arg)
{
    uintptr_t seen = (uintptr_t)arg;
    in_loop = 1; /* anything a worker runs is inside a loop */
    pthread_mutex_lock(&pool.mu);
    for (;;) {
        while (pool.gen == seen && !pool.shutdown)
            pthread_cond_wait(&pool.wake, &pool.mu);
        if (pool.shutdown)
            break;
        seen = pool.gen;
        job j = pool.cur;
        pthread_mutex_unlock(&pool.mu);
        run_chunks(&j);
        pthread_mutex_lock(&pool.mu);
        if (--pool.busy == 0)
            pthread_cond_signal(&pool.idle);
    }
    pthread_mutex_unlock(&pool.mu);
    return NULL;
}

/* Joins every worker. Caller holds submit_mu (or is the only thread left that uses the pool). */
static void pool_stop(void)
{
    pthread_mutex_lock(&pool.mu);
    pool.shutdown = 1;
    pthread_cond_broadcast(&pool.wake);
    pthread_mutex_unlock(&pool.mu);
    for (int i = 0; i < pool.nworkers; i++)
        pthread_join(pool.tids[i], NULL);
    free(pool.tids);
    pool.tids = NULL;
    pool.nworkers = 0;
    pool.shutdown = 0;
}

static void pool_atexit(void)
{
    /* A loop still running on another thread at exit keeps its pool; never block exit. */
    if (pthread_mutex_trylock(&submit_mu) != 0)
        return;
    pool_stop();
    pthread_mutex_unlock(&submit_mu);
}

/* Makes the pool hold `nworkers` threads. Workers block the signals a program handles (SIGINT,
 * SIGTERM, ...) so those reach the main thread. If threads cannot be made, fewer are used. */
static void pool_resize(int nworkers)
{
    static int atexit_done;
    if (pool.nworkers == nworkers)
        return;
    pool_stop();
    if (!atexit_done) {
        atexit(pool_atexit);
        atexit_done = 1;
    }
    if (nworkers == 0)
        return;
    sigset_t block, old;
    sigemptyset(&block);
    int sigs[] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2, SIGALRM, SIGCHLD, SIGPIPE};
    for (size_t i = 0; i < E3G_ARRAY_LEN(sigs); i++)
        sigaddset(&block, sigs[i]);
    pthread_sigmask(SIG_BLOCK, &block, &old);
    pool.tids = e3g_calloc((size_t)nworkers, sizeof *pool.tids);
    pthread_mutex_lock(&pool.mu);
    void *gen = (void *)(uintptr_t)pool.gen;
    pthread_mutex_unlock(&pool.mu);
    int made = 0;
    while (made < nworkers && pthread_create(&pool.tids[made], NULL, worker, gen) == 0)
        made++;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    pool.nworkers = made;
}

static void run_serial(const job *j)
{
    int outer = in_loop;
    in_loop = 1;
    for (int64_t c = 0; c < j->nchunks; c++) {
        int64_t b = c * j->chunk;
        int64_t e = b + j->chunk < j->n ? b + j->chunk : j->n;
        j->fn(j->ctx, b, e, c);
    }
    in_loop = outer;
}

void e3g_parallel_for(int64_t n, int64_t chunk, e3g_range_fn fn, void *ctx)
{
    if (n <= 0)
        return;
    job j = {fn, ctx, n, chunk_size(n, chunk), 0};
    j.nchunks = e3g_parallel_chunks(n, j.chunk);
    int threads = e3g_threads_get();
    if (in_loop || threads <= 1 || j.nchunks <= 1 || pthread_mutex_trylock(&submit_mu) != 0) {
        run_serial(&j);
        return;
    }
    pool_resize(threads - 1);
    pthread_mutex_lock(&pool.mu);
    pool.cur = j;
    atomic_store(&pool.next, 0);
    pool.busy = pool.nworkers;
    pool.gen++;
    pthread_cond_broadcast(&pool.wake);
    pthread_mutex_unlock(&pool.mu);

    in_loop = 1;
    run_chunks(&j);
    in_loop = 0;

    pthread_mutex_lock(&pool.mu);
    while (pool.busy > 0)
        pthread_cond_wait(&pool.idle, &pool.mu);
    pthread_mutex_unlock(&pool.mu);
    pthread_mutex_unlock(&submit_mu);
}
