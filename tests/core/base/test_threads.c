/* test_threads.c — unit tests of core/base/threads.c: the parallel-for covers every index once
 * with the documented chunks, reductions are bit-identical across thread counts, nested calls
 * and concurrent callers get complete results. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "e3g.h"
#include "threads.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ======================= threads ======================= */

typedef struct {
    atomic_int *hits;       /* per index */
    atomic_int *chunk_hits; /* per chunk index */
    int64_t n, chunk, nchunks;
    atomic_int bad;
} cover_ctx;

static void cover_fn(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    cover_ctx *c = vctx;
    if (b >= e || e > c->n || e - b > c->chunk || ci != b / c->chunk || ci >= c->nchunks ||
        (e != c->n && e - b != c->chunk))
        atomic_fetch_add(&c->bad, 1);
    else
        atomic_fetch_add(&c->chunk_hits[ci], 1);
    for (int64_t i = b; i < e && i < c->n; i++)
        atomic_fetch_add(&c->hits[i], 1);
}

static void test_parallel_for_covers(void **state)
{
    (void)state;
    static const int64_t ns[] = {0, 1, 2, 7, 63, 64, 65, 129, 1000, 4097};
    static const int64_t chunks[] = {-5, 0, 1, 3, 64, 1000, 5000};
    for (int t = 1; t <= 5; t++) {
        e3g_threads_set(t);
        assert_int_equal(e3g_threads_get(), t);
        for (size_t a = 0; a < E3G_ARRAY_LEN(ns); a++)
            for (size_t b = 0; b < E3G_ARRAY_LEN(chunks); b++) {
                int64_t n = ns[a], ch = chunks[b];
                int64_t eff = ch > 0 ? ch : (n + 63) / 64 > 0 ? (n + 63) / 64 : 1;
                int64_t nch = n > 0 ? (n + eff - 1) / eff : 0;
                assert_int_equal(e3g_parallel_chunks(n, ch), nch);
                cover_ctx c = {calloc((size_t)n + 1, sizeof(atomic_int)),
                               calloc((size_t)nch + 1, sizeof(atomic_int)), n, eff, nch, 0};
                e3g_parallel_for(n, ch, cover_fn, &c);
                assert_int_equal(atomic_load(&c.bad), 0);
                for (int64_t i = 0; i < n; i++)
                    assert_int_equal(atomic_load(&c.hits[i]), 1);
                for (int64_t i = 0; i < nch; i++)
                    assert_int_equal(atomic_load(&c.chunk_hits[i]), 1);
                free(c.hits);
                free(c.chunk_hits);
            }
    }
    e3g_threads_set(0);
    assert_true(e3g_threads_get() >= 1);
}

typedef struct {
    double *partial;
} reduce_ctx;

static double term(int64_t i)
{
    return sin((double)i * 0.37) * 1e-3 + 1.0 / (double)(i + 1);
}

static void reduce_fn(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    reduce_ctx *c = vctx;
    double s = 0;
    for (int64_t i = b; i < e; i++)
        s += term(i);
    c->partial[ci] = s;
}

static double chunked_sum(int64_t n, int threads)
{
    e3g_threads_set(threads);
    int64_t nch = e3g_parallel_chunks(n, 0);
    reduce_ctx c = {calloc((size_t)nch, sizeof(double))};
    e3g_parallel_for(n, 0, reduce_fn, &c);
    double total = 0;
    for (int64_t i = 0; i < nch; i++)
        total += c.partial[i];
    free(c.partial);
    return total;
}

static void test_parallel_reduction_deterministic(void **state)
{
    (void)state;
    const int64_t n = 100003;
    /* The same chunking written out serially: ceil(n / 64) items per chunk. */
    int64_t chunk = (n + 63) / 64;
    double want = 0;
    for (int64_t b = 0; b < n; b += chunk) {
        double s = 0;
        for (int64_t i = b; i < b + chunk && i < n; i++)
            s += term(i);
        want += s;
    }
    static const int counts[] = {1, 2, 3, 7};
    for (size_t k = 0; k < E3G_ARRAY_LEN(counts); k++) {
        double got = chunked_sum(n, counts[k]);
        assert_memory_equal(&got, &want, sizeof got);
    }
    e3g_threads_set(0);
}

typedef struct {
    atomic_int *cells; /* outer x inner */
    int64_t inner;
} nest_ctx;

typedef struct {
    nest_ctx *outer;
    int64_t row;
} nest_row;

static void inner_fn(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    nest_row *r = vctx;
    for (int64_t i = b; i < e; i++)
        atomic_fetch_add(&r->outer->cells[r->row * r->outer->inner + i], 1);
}

static void outer_fn(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    for (int64_t row = b; row < e; row++) {
        nest_row r = {vctx, row};
        e3g_parallel_for(((nest_ctx *)vctx)->inner, 7, inner_fn, &r);
    }
}

static void test_parallel_nested(void **state)
{
    (void)state;
    e3g_threads_set(4);
    nest_ctx c = {calloc(16 * 100, sizeof(atomic_int)), 100};
    e3g_parallel_for(16, 1, outer_fn, &c);
    for (int i = 0; i < 16 * 100; i++)
        assert_int_equal(atomic_load(&c.cells[i]), 1);
    free(c.cells);
    e3g_threads_set(0);
}

/* Two threads of the program calling parallel_for at once both get complete results. */
static void *concurrent_caller(void *arg)
{
    cover_ctx *c = arg;
    for (int rep = 0; rep < 20; rep++)
        e3g_parallel_for(c->n, c->chunk, cover_fn, c);
    return NULL;
}

static void test_parallel_concurrent_callers(void **state)
{
    (void)state;
    e3g_threads_set(3);
    cover_ctx c[2];
    for (int k = 0; k < 2; k++) {
        cover_ctx init = {calloc(500, sizeof(atomic_int)), calloc(50, sizeof(atomic_int)), 500, 10,
                          50, 0};
        c[k] = init;
    }
    pthread_t t;
    assert_int_equal(pthread_create(&t, NULL, concurrent_caller, &c[0]), 0);
    concurrent_caller(&c[1]);
    pthread_join(t, NULL);
    for (int k = 0; k < 2; k++) {
        assert_int_equal(atomic_load(&c[k].bad), 0);
        for (int i = 0; i < 500; i++)
            assert_int_equal(atomic_load(&c[k].hits[i]), 20);
        free(c[k].hits);
        free(c[k].chunk_hits);
    }
    e3g_threads_set(0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_parallel_for_covers),
        cmocka_unit_test(test_parallel_reduction_deterministic),
        cmocka_unit_test(test_parallel_nested),
        cmocka_unit_test(test_parallel_concurrent_callers),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
