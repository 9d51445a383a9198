/* test_unpickle.c — the restricted unpickler against pickles written by Debian's python3 + numpy
 * (tests/fixtures/make_pickles.py: protocols 2, 4, 5; float32/64, big-endian, Fortran-order, int
 * arrays, numpy scalars, nested plain values), compared exactly with the same arrays saved as npz
 * and read by the project's own npy reader; and hand-written hostile pickles: os.system through
 * GLOBAL and STACK_GLOBAL + REDUCE (a marker file the payload would create must not appear),
 * other refused opcodes, every truncation of a real pickle, absurd lengths, shapes, memo
 * indices, nesting and memory. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "npy.h"
#include "testutil.h"
#include "unpickle.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static char g_dir[64];
static e3g_npz *g_expected;

static const char *fx(const char *name) { return t_path(g_dir, name); }

static int setup(void **state)
{
    (void)state;
    if (t_tmpdir(g_dir, sizeof g_dir, "unpickle") != 0 ||
        t_run_fixture("tests/fixtures/make_pickles.py", g_dir) != 0)
        return -1;
    e3g_err err;
    if (e3g_npz_load(fx("expected.npz"), &g_expected, &err) != 0) {
        fprintf(stderr, "%s\n", err.msg);
        return -1;
    }
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    e3g_npz_free(g_expected);
    t_rmtree(g_dir);
    return 0;
}

/* Every array of expected.npz equals the pickle's, element for element and shape for shape. */
static void check_fit(const char *file)
{
    e3g_pickle *p = NULL;
    e3g_err err;
    if (e3g_unpickle_file(fx(file), &p, &err) != 0)
        fail_msg("%s", err.msg);
    const e3g_pyval *root = e3g_pickle_root(p);
    assert_int_equal(root->type, E3G_PY_DICT);
    static const char *const keys[] = {
        "betas", "global_orient", "body_pose", "transl", "left_hand_pose", "right_hand_pose",
        "jaw_pose", "leye_pose", "reye_pose", "expression", "scale", "f8_fortran", "f8_big",
        "i8", "u1", "f4_3d", "empty", "scalar_f8", "scalar_f4"};
    for (size_t k = 0; k < E3G_ARRAY_LEN(keys); k++) {
        const e3g_pyval *v = e3g_py_dict_get(root, keys[k]);
        const e3g_array *want = e3g_npz_get(g_expected, keys[k]);
        assert_non_null(v);
        assert_non_null(want);
        assert_int_equal(v->type, E3G_PY_NDARRAY);
        if (v->ndim != want->ndim)
            fail_msg("%s: %s: ndim %d, numpy says %d", file, keys[k], v->ndim, want->ndim);
        for (int d = 0; d < v->ndim; d++)
            assert_int_equal(v->shape[d], want->shape[d]);
        assert_int_equal(v->count, want->count);
        const double *w = (const double *)want->data;
        for (int64_t i = 0; i < v->count; i++)
            if (v->data[i] != w[i])
                fail_msg("%s: %s[%lld] = %.17g, numpy says %.17g", file, keys[k], (long long)i,
                         v->data[i], w[i]);
    }
    assert_string_equal(e3g_py_dict_get(root, "betas")->dtype, "<f4");
    assert_string_equal(e3g_py_dict_get(root, "f8_big")->dtype, ">f8");
    double buf[16];
    assert_int_equal(e3g_py_numbers(e3g_py_dict_get(root, "scale"), buf, 16), 1);
    assert_true(buf[0] == 1.25);
    e3g_pickle_free(p);
}

static void test_fit_protocols(void **state)
{
    (void)state;
    check_fit("fit_p2.pkl");
    check_fit("fit_p4.pkl");
    check_fit("fit_p5.pkl");
}

static void test_nested_values(void **state)
{
    (void)state;
    static const char *const files[] = {"fit_p2.pkl", "fit_p4.pkl", "fit_p5.pkl"};
    for (size_t f = 0; f < 3; f++) {
        e3g_pickle *p = NULL;
        e3g_err err;
        assert_int_equal(e3g_unpickle_file(fx(files[f]), &p, &err), 0);
        const e3g_pyval *l = e3g_py_dict_get(e3g_pickle_root(p), "nested");
        assert_non_null(l);
        assert_int_equal(l->type, E3G_PY_LIST);
        assert_int_equal(l->n, 14);
        const int64_t ints[] = {1, -2, (int64_t)1 << 40, -((int64_t)1 << 40)};
        for (int i = 0; i < 4; i++) {
            assert_int_equal(l->items[i]->type, E3G_PY_INT);
            assert_true(l->items[i]->i == ints[i]);
        }
        assert_int_equal(l->items[4]->type, E3G_PY_FLOAT);
        assert_true(l->items[4]->f == 3.5);
        assert_int_equal(l->items[5]->type, E3G_PY_BOOL);
        assert_int_equal(l->items[5]->i, 1);
        assert_int_equal(l->items[6]->i, 0);
        assert_int_equal(l->items[7]->type, E3G_PY_NONE);
        assert_int_equal(l->items[8]->type, E3G_PY_STR);
        assert_string_equal(l->items[8]->s, "h\xc3\xa9llo");
        assert_int_equal(l->items[9]->type, E3G_PY_BYTES);
        assert_int_equal(l->items[9]->len, 3);
        assert_memory_equal(l->items[9]->s, "\x00\x01\xff", 3);
        const e3g_pyval *t = l->items[10];
        assert_int_equal(t->type, E3G_PY_TUPLE);
        assert_int_equal(t->n, 2);
        assert_int_equal(t->items[1]->type, E3G_PY_TUPLE);
        assert_int_equal(t->items[1]->items[1]->i, 3);
        const e3g_pyval *d = l->items[11];
        assert_int_equal(d->type, E3G_PY_DICT);
        assert_int_equal(e3g_py_dict_get(d, "k")->type, E3G_PY_LIST);
        assert_int_equal(e3g_py_dict_get(d, "k")->n, 0);
        assert_int_equal(l->items[12]->i, 300);
        assert_int_equal(l->items[13]->i, 70000);
        e3g_pickle_free(p);
    }
}

/* Parses buf and expects a failure whose message contains `want`. */
static void expect_refused(const void *buf, size_t n, const char *want)
{
    e3g_pickle *p = NULL;
    e3g_err err = {{0}};
    int rc = e3g_unpickle(buf, n, "evil.pkl", &p, &err);
    if (rc == 0) {
        e3g_pickle_free(p);
        fail_msg("pickle accepted; expected an error containing '%s'", want);
    }
    assert_null(p);
    if (!strstr(err.msg, want))
        fail_msg("message '%s' lacks '%s'", err.msg, want);
    assert_non_null(strstr(err.msg, "evil.pkl"));
}

static void test_malicious_global(void **state)
{
    (void)state;
    char marker[600], buf[1400];
    snprintf(marker, sizeof marker, "%s/PWNED", g_dir);
    /* protocol 2: GLOBAL 'os system', ('touch MARKER',), REDUCE, STOP */
    char arg[700];
    int an = snprintf(arg, sizeof arg, "touch %s", marker);
    size_t n = 0;
    n += (size_t)snprintf(buf + n, sizeof buf - n, "\x80\x02" "cos\nsystem\n" "X");
    buf[n++] = (char)(an & 0xff), buf[n++] = (char)(an >> 8), buf[n++] = 0, buf[n++] = 0;
    memcpy(buf + n, arg, (size_t)an), n += (size_t)an;
    buf[n++] = (char)0x85, buf[n++] = 'R', buf[n++] = '.';
    expect_refused(buf, n, "'os.system'");
    assert_int_equal(access(marker, F_OK), -1);

    /* protocol 4: STACK_GLOBAL of builtins.eval */
    const char p4[] = "\x80\x04\x8c\x08" "builtins" "\x8c\x04" "eval" "\x93"
                      "\x8c\x05" "1+1  " "\x85" "R" ".";
    expect_refused(p4, sizeof p4 - 1, "'builtins.eval'");
    /* a lookalike of the numpy path */
    const char p4b[] = "\x80\x04\x8c\x15" "numpy.core.multiarray" "\x8c\x06" "system" "\x93" ".";
    expect_refused(p4b, sizeof p4b - 1, "'numpy.core.multiarray.system'");
    /* INST names its class inline */
    const char inst[] = "\x80\x02" "(" "ios\nsystem\n" ".";
    expect_refused(inst, sizeof inst - 1, "'os.system'");
    assert_int_equal(access(marker, F_OK), -1);
}

static void test_refused_opcodes(void **state)
{
    (void)state;
    const char newobj[] = "\x80\x02" "cnumpy\nndarray\n" ")" "\x81" ".";
    expect_refused(newobj, sizeof newobj - 1, "NEWOBJ");
    const char obj[] = "\x80\x02" "(" "cnumpy\nndarray\n" "o" ".";
    expect_refused(obj, sizeof obj - 1, "OBJ");
    const char ext[] = "\x80\x02" "\x82\x01" ".";
    expect_refused(ext, sizeof ext - 1, "EXT");
    const char persid[] = "\x80\x02" "K\x01" "Q" ".";
    expect_refused(persid, sizeof persid - 1, "BINPERSID");
    const char set[] = "\x80\x04" "\x8f" ".";
    expect_refused(set, sizeof set - 1, "SET");
    const char build[] = "\x80\x02" "}" "}" "b" ".";
    expect_refused(build, sizeof build - 1, "BUILD on something");
    const char reduce_cls[] = "\x80\x02" "cnumpy\nndarray\n" ")" "R" ".";
    expect_refused(reduce_cls, sizeof reduce_cls - 1, "not callable");
    const char proto1[] = "\x80\x01" "N" ".";
    expect_refused(proto1, sizeof proto1 - 1, "protocol 1");
    expect_refused("N.", 2, "not a pickle of protocol 2");
    const char bare[] = "\x80\x02" "cnumpy\ndtype\n" ".";
    expect_refused(bare, sizeof bare - 1, "not an array");
    const char unknown[] = "\x80\x02" "\xff" ".";
    expect_refused(unknown, sizeof unknown - 1, "unknown opcode 0xff");
    const char underflow[] = "\x80\x02" "a" ".";
    expect_refused(underflow, sizeof underflow - 1, "underflow");
    const char badget[] = "\x80\x02" "h\x07" ".";
    expect_refused(badget, sizeof badget - 1, "never stored");
}

/* Every prefix of a real pickle fails cleanly (ASan watches for overreads). */
static void test_truncated(void **state)
{
    (void)state;
    char *data;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_read_file(fx("fit_p4.pkl"), &data, &n, &err), 0);
    for (size_t k = 0; k < n; k++) {
        e3g_pickle *p = NULL;
        char *copy = e3g_malloc(k ? k : 1); /* exact-size buffer: overreads hit the redzone */
        memcpy(copy, data, k);
        int rc = e3g_unpickle(copy, k, "cut.pkl", &p, &err);
        free(copy);
        if (rc == 0)
            fail_msg("prefix of %zu of %zu bytes accepted", k, n);
        assert_null(p);
    }
    free(data);
}

static void test_absurd_sizes(void **state)
{
    (void)state;
    const char str8[] = "\x80\x04\x8d\xff\xff\xff\xff\xff\xff\xff\x3f" "abc" ".";
    expect_refused(str8, sizeof str8 - 1, "truncated");
    const char bytes4[] = "\x80\x03" "B\xff\xff\xff\x7f" "ab" ".";
    expect_refused(bytes4, sizeof bytes4 - 1, "truncated");
    const char memo[] = "\x80\x02" "N" "r\xff\xff\xff\x7f" ".";
    expect_refused(memo, sizeof memo - 1, "memo index");
    const char wide[] = "\x80\x02" "\x8a\x09" "123456789" ".";
    expect_refused(wide, sizeof wide - 1, "64 bits");
    /* _frombuffer with a shape of 2^40 x 2^40 elements and 4 bytes of data */
    const char shape[] = "\x80\x04"
                         "\x8c\x12numpy.core.numeric\x8c\x0b_frombuffer\x93"
                         "(" "C\x04" "abcd"
                         "\x8c\x05numpy\x8c\x05" "dtype\x93" "\x8c\x02" "f4\x89\x88\x87R"
                         "\x8a\x06\x00\x00\x00\x00\x00\x01" "\x8a\x06\x00\x00\x00\x00\x00\x01"
                         "\x86" "\x8c\x01" "C" "t" "R" ".";
    expect_refused(shape, sizeof shape - 1, "absurd");
    /* right shape, wrong byte count */
    const char count[] = "\x80\x04"
                         "\x8c\x12numpy.core.numeric\x8c\x0b_frombuffer\x93"
                         "(" "C\x04" "abcd"
                         "\x8c\x05numpy\x8c\x05" "dtype\x93" "\x8c\x02" "f8\x89\x88\x87R"
                         "K\x01\x85" "\x8c\x01" "C" "t" "R" ".";
    expect_refused(count, sizeof count - 1, "4 bytes of data for 1 elements of 8 bytes");
    const char dtype[] = "\x80\x04" "\x8c\x05numpy\x8c\x05" "dtype\x93" "\x8c\x02" "O8\x89\x88\x87R"
                         ".";
    expect_refused(dtype, sizeof dtype - 1, "dtype 'O8' not supported");
    /* two million nested lists: the mark stack limit, not the C stack */
    size_t n = 2 + 2000000 + 1;
    char *deep = e3g_malloc(n);
    deep[0] = (char)0x80, deep[1] = 2;
    memset(deep + 2, '(', 2000000);
    deep[n - 1] = '.';
    expect_refused(deep, n, "nested marks");
    free(deep);
    /* 400k None values: more value memory than a 400 kB pickle may take */
    n = 2 + 400000 + 1;
    char *many = e3g_malloc(n);
    many[0] = (char)0x80, many[1] = 2;
    memset(many + 2, 'N', 400000);
    many[n - 1] = '.';
    expect_refused(many, n, "MiB of memory");
    free(many);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fit_protocols),
        cmocka_unit_test(test_nested_values),
        cmocka_unit_test(test_malicious_global),
        cmocka_unit_test(test_refused_opcodes),
        cmocka_unit_test(test_truncated),
        cmocka_unit_test(test_absurd_sizes),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
