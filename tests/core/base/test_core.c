/* test_core.c — unit tests of core/: config (parsing, every error kind with its file:line and
 * suggestion, canonical section text), XXH3-128 hashing against xxHash's published sanity
 * vectors, the parallel-for (coverage, bit-identical reductions across thread counts, nesting),
 * log and progress output to a non-terminal, and the atomic-file helpers. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <dirent.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "config.h"
#include "fsutil.h"
#include "hash.h"
#include "log.h"
#include "testutil.h"
#include "threads.h"

static char tmpdir[256];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(tmpdir, sizeof tmpdir, "test_core");
}

static int group_teardown(void **state)
{
    (void)state;
    return t_rmtree(tmpdir);
}

static void tmp_path(char *buf, size_t cap, const char *name)
{
    snprintf(buf, cap, "%s/%s", tmpdir, name);
}

/* ======================= config ======================= */

static e3g_config *parse_ok(const char *text)
{
    e3g_config *c = NULL;
    e3g_err err = {{0}};
    int r = e3g_config_parse(text, "t.ini", &c, &err);
    if (r != 0)
        print_error("unexpected config error: %s\n", err.msg);
    assert_int_equal(r, 0);
    assert_non_null(c);
    return c;
}

/* Parses text expecting failure; checks that each of the NULL-terminated substrings occurs. */
static void parse_fails(const char *text, ...)
{
    e3g_config *c = (e3g_config *)1;
    e3g_err err = {{0}};
    int r = e3g_config_parse(text, "t.ini", &c, &err);
    if (r == 0)
        print_error("config unexpectedly parsed:\n%s\n", text);
    assert_int_equal(r, -1);
    assert_null(c);
    va_list ap;
    va_start(ap, text);
    for (const char *want; (want = va_arg(ap, const char *));) {
        if (!strstr(err.msg, want))
            print_error("message: %s\nwanted:  %s\n", err.msg, want);
        assert_non_null(strstr(err.msg, want));
    }
    va_end(ap);
}

static void test_config_defaults(void **state)
{
    (void)state;
    e3g_config *c = parse_ok("");
    /* The defaults the issue lists, written out independently of the schema table. */
    assert_string_equal(e3g_config_str(c, "pipeline", "work_dir"), "work");
    assert_int_equal(e3g_config_int(c, "pipeline", "seed"), 0);
    assert_string_equal(e3g_config_str(c, "body", "model"), "");
    assert_true(e3g_config_float(c, "body", "height") == 1.70);
    assert_int_equal(e3g_config_bool(c, "body", "preview"), 1);
    assert_int_equal(e3g_config_int(c, "body", "preview_size"), 768);
    assert_int_equal(e3g_config_int(c, "subdiv", "level"), 1);
    assert_string_equal(e3g_config_str(c, "subdiv", "scheme"), "linear");
    assert_int_equal(e3g_config_int(c, "subdiv", "num_betas"), 10);
    assert_int_equal(e3g_config_int(c, "subdiv", "num_expression"), 10);
    assert_int_equal(e3g_config_bool(c, "subdiv", "posedirs"), 1);
    assert_int_equal(e3g_config_line(c, "subdiv", "level"), 0);
    assert_string_equal(e3g_config_path(c), "t.ini");
    e3g_config_free(c);
}

static void test_config_good_file(void **state)
{
    (void)state;
    const char *text =
        "; a comment\n"
        "# another comment\n"
        "[pipeline]\n"
        "work_dir = out dir;with semicolon ; trailing comment\n"
        "   seed=42   \n"
        "\n"
        "[ subdiv ]\r\n"
        "level = 2 ; two levels\r\n"
        "\tscheme = loop\n"
        "[body]\n"
        "model =\n"
        "height: 1.85\n"
        "preview = Off\n"
        "[subdiv]\n"
        "posedirs = no\n"
        "num_betas = +300\n";
    e3g_config *c = parse_ok(text);
    assert_string_equal(e3g_config_str(c, "pipeline", "work_dir"), "out dir;with semicolon");
    assert_int_equal(e3g_config_int(c, "pipeline", "seed"), 42);
    assert_int_equal(e3g_config_line(c, "pipeline", "seed"), 5);
    assert_int_equal(e3g_config_int(c, "subdiv", "level"), 2);
    assert_int_equal(e3g_config_line(c, "subdiv", "level"), 8);
    assert_string_equal(e3g_config_str(c, "subdiv", "scheme"), "loop");
    assert_string_equal(e3g_config_str(c, "body", "model"), "");
    assert_int_equal(e3g_config_line(c, "body", "model"), 11);
    assert_true(e3g_config_float(c, "body", "height") == 1.85);
    assert_int_equal(e3g_config_bool(c, "body", "preview"), 0);
    assert_int_equal(e3g_config_bool(c, "subdiv", "posedirs"), 0);   /* merged second [subdiv] */
    assert_int_equal(e3g_config_int(c, "subdiv", "num_betas"), 300); /* inclusive upper bound */
    assert_int_equal(e3g_config_int(c, "subdiv", "num_expression"), 10);
    assert_int_equal(e3g_config_line(c, "subdiv", "num_expression"), 0);
    e3g_config_free(c);

    static const char *bools[][2] = {{"true", "1"}, {"YES", "1"}, {"on", "1"}, {"1", "1"},
                                     {"false", "0"}, {"no", "0"}, {"OFF", "0"}, {"0", "0"}};
    for (size_t i = 0; i < E3G_ARRAY_LEN(bools); i++) {
        char t[64];
        snprintf(t, sizeof t, "[body]\npreview = %s\n", bools[i][0]);
        c = parse_ok(t);
        assert_int_equal(e3g_config_bool(c, "body", "preview"), bools[i][1][0] - '0');
        e3g_config_free(c);
    }

    /* A long value (a deep model path) is fine. */
    char *big = malloc(3000);
    memcpy(big, "[body]\nmodel = ", 15);
    memset(big + 15, 'p', 2900);
    strcpy(big + 2915, "\n");
    c = parse_ok(big);
    assert_int_equal(strlen(e3g_config_str(c, "body", "model")), 2900);
    e3g_config_free(c);
    free(big);
}

static void test_config_errors(void **state)
{
    (void)state;
    parse_fails("[pipeline]\nseed = 1\n[subdivv]\nlevel = 1\n",
                "t.ini:3: unknown section [subdivv]; did you mean [subdiv]?", NULL);
    parse_fails("[Body]\n", "t.ini:1: unknown section [Body]; did you mean [body]?", NULL);
    parse_fails("[zzqqxxyy]\n", "t.ini:1: unknown section [zzqqxxyy]; known sections: ",
                "[pipeline]", "[body]", "[subdiv]", NULL);
    parse_fails("[subdiv]\nlevle = 2\n",
                "t.ini:2: [subdiv] unknown key 'levle'; did you mean 'level'?", NULL);
    parse_fails("[body]\n\npreview_szie = 64\n",
                "t.ini:3: [body] unknown key 'preview_szie'; did you mean 'preview_size'?", NULL);
    parse_fails("[subdiv]\nfrobnicate = 1\n", "t.ini:2: [subdiv] unknown key 'frobnicate'; known keys: ",
                "level, scheme, num_betas, num_expression, posedirs", NULL);
    /* 'level' exists, but in [subdiv], not [body]. */
    parse_fails("[body]\nlevel = 1\n", "t.ini:2: [body] unknown key 'level'", NULL);

    parse_fails("[subdiv]\n\nlevel = abc\n", "t.ini:3: [subdiv] level = 'abc': expected an integer",
                NULL);
    parse_fails("[subdiv]\nlevel = 1.5\n", "t.ini:2: [subdiv] level = '1.5': expected an integer",
                NULL);
    parse_fails("[subdiv]\nlevel =\n", "t.ini:2: [subdiv] level = '': expected an integer", NULL);
    parse_fails("[subdiv]\nlevel = 9\n", "t.ini:2: [subdiv] level = 9: expected an integer in [0, 4]",
                NULL);
    parse_fails("[subdiv]\nlevel = -1\n", "level = -1: expected an integer in [0, 4]", NULL);
    parse_fails("[pipeline]\nseed = 2147483648\n",
                "t.ini:2: [pipeline] seed = 2147483648: expected an integer in [0, 2147483647]", NULL);
    parse_fails("[pipeline]\nseed = 99999999999999999999999\n", "expected an integer in [0, 2147483647]",
                NULL);
    parse_fails("[body]\nheight = tall\n", "t.ini:2: [body] height = 'tall': expected a number", NULL);
    parse_fails("[body]\nheight = nan\n", "[body] height = 'nan': expected a number", NULL);
    parse_fails("[body]\nheight = 2.6\n", "t.ini:2: [body] height = 2.6: expected a number in [1, 2.5]",
                NULL);
    parse_fails("[body]\npreview = maybe\n",
                "t.ini:2: [body] preview = 'maybe': expected a boolean (true/false, yes/no, on/off, 1/0)",
                NULL);
    parse_fails("[subdiv]\nscheme = catmark\n",
                "t.ini:2: [subdiv] scheme = 'catmark': expected one of linear|loop", NULL);
    parse_fails("[subdiv]\nscheme = lin\n", "expected one of linear|loop", NULL);

    parse_fails("[subdiv]\nlevel = 1\n[body]\n[subdiv]\nlevel = 2\n",
                "t.ini:5: [subdiv] duplicate key 'level' (first set on line 2)", NULL);
    parse_fails("level = 1\n", "t.ini:1: key 'level' is outside any [section]", NULL);
    parse_fails("[subdiv]\nlevel\n", "t.ini:2: expected '[section]' or 'key = value', got 'level'",
                NULL);
    parse_fails("[subdiv\nlevel = 1\n", "t.ini:1: section header '[subdiv' has no closing ']'", NULL);
    parse_fails("[subdiv] level = 1\n", "t.ini:1: unexpected text after [subdiv]", NULL);
    /* The first error in the file is the one reported, whoever found it. */
    parse_fails("[subdiv]\njunk\nlevel = 9\n", "t.ini:2: expected", NULL);
    parse_fails("[subdiv]\nlevel = 9\njunk\n", "t.ini:2: [subdiv] level = 9", NULL);
    parse_fails("[subdiv]\nlevel = 1\nlevle = 1\nlevel = 2\n", "t.ini:3:", "did you mean 'level'",
                NULL);

    char *big = malloc(6000);
    memcpy(big, "[body]\nmodel = ", 15);
    memset(big + 15, 'p', 5000);
    strcpy(big + 5015, "\n");
    parse_fails(big, "t.ini:2: line longer than", NULL);
    free(big);
}

static void test_config_load(void **state)
{
    (void)state;
    char path[512];
    e3g_err err = {{0}};
    e3g_config *c;
    tmp_path(path, sizeof path, "cfg.ini");
    const char *text = "[subdiv]\nlevel = 3\n";
    assert_int_equal(e3g_write_file_atomic(path, text, strlen(text), &err), 0);
    assert_int_equal(e3g_config_load(path, &c, &err), 0);
    assert_int_equal(e3g_config_int(c, "subdiv", "level"), 3);
    assert_string_equal(e3g_config_path(c), path);
    e3g_config_free(c);

    text = "[subdiv]\nlevel = 7\n";
    assert_int_equal(e3g_write_file_atomic(path, text, strlen(text), &err), 0);
    assert_int_equal(e3g_config_load(path, &c, &err), -1);
    char want[600];
    snprintf(want, sizeof want, "%s:2: [subdiv] level = 7", path);
    assert_non_null(strstr(err.msg, want));

    assert_int_equal(e3g_write_file_atomic(path, "[subdiv]\0x", 10, &err), 0);
    assert_int_equal(e3g_config_load(path, &c, &err), -1);
    assert_non_null(strstr(err.msg, "NUL"));

    tmp_path(path, sizeof path, "missing.ini");
    assert_int_equal(e3g_config_load(path, &c, &err), -1);
    assert_non_null(strstr(err.msg, path));
}

/* A getter asking for a key the schema lacks, or with the wrong type, aborts. */
static void expect_abort(int which)
{
    e3g_config *c = parse_ok("");
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        int devnull = open("/dev/null", O_WRONLY);
        dup2(devnull, STDERR_FILENO);
        if (which == 0)
            e3g_config_int(c, "subdiv", "nope");
        else if (which == 1)
            e3g_config_float(c, "subdiv", "level");
        else
            e3g_config_str(c, "body", "preview");
        _exit(0);
    }
    int status;
    assert_int_equal(waitpid(pid, &status, 0), pid);
    assert_true(WIFSIGNALED(status) && WTERMSIG(status) == SIGABRT);
    e3g_config_free(c);
}

static void test_config_getter_abort(void **state)
{
    (void)state;
    for (int i = 0; i < 3; i++)
        expect_abort(i);
}

static char *canon(const char *text, const char *section)
{
    e3g_config *c = parse_ok(text);
    char *s = e3g_config_section_canonical(c, section);
    e3g_config_free(c);
    return s;
}

static void test_config_canonical(void **state)
{
    (void)state;
    char *base = canon("", "subdiv");
    assert_string_equal(base, "level=1\nscheme=linear\nnum_betas=10\nnum_expression=10\nposedirs=true\n");
    free(base);

    const char *ref = "[subdiv]\nlevel = 2\nscheme = loop\n[body]\nheight = 1.8\npreview = no\n";
    static const char *same[] = {
        "[body]\npreview = off\nheight = 1.80\n[subdiv]\nscheme = loop\nlevel = 2\n",
        "; comment\n[subdiv]\n  level=2 ; c\n\nscheme=loop\n[body]\nheight=18e-1\npreview=0\n",
        ("[subdiv]\nlevel = 2\nscheme = loop\nnum_betas = 10\nposedirs = true\n"
         "[body]\nheight = 1.8\npreview = false\nmodel =\npreview_size = 768\n[pipeline]\nseed = 0\n"),
        "[subdiv]\nlevel = +2\n[body]\nheight = 1.8\n[subdiv]\nscheme = loop\n[body]\npreview = NO\n",
        /* other sections do not enter this section's text */
        "[subdiv]\nlevel = 2\nscheme = loop\n[body]\nheight = 1.8\npreview = no\n[pipeline]\nseed = 9\n",
    };
    static const char *diff_subdiv[] = {
        "[subdiv]\nlevel = 3\nscheme = loop\n",
        "[subdiv]\nlevel = 2\nscheme = linear\n",
        "[subdiv]\nlevel = 2\nscheme = loop\nnum_betas = 11\n",
        "[subdiv]\nlevel = 2\nscheme = loop\nnum_expression = 0\n",
        "[subdiv]\nlevel = 2\nscheme = loop\nposedirs = false\n",
    };
    static const char *diff_body[] = {
        "[body]\nheight = 1.8000001\npreview = no\n",
        "[body]\nheight = 1.8\npreview = yes\n",
        "[body]\nheight = 1.8\npreview = no\nmodel = m.npz\n",
        "[body]\nheight = 1.8\npreview = no\nmodel = m.npz \n",  /* trimmed: same as above */
        "[body]\nheight = 1.8\npreview = no\npreview_size = 64\n",
    };
    char *rs = canon(ref, "subdiv"), *rb = canon(ref, "body");
    for (size_t i = 0; i < E3G_ARRAY_LEN(same); i++) {
        char *s = canon(same[i], "subdiv"), *b = canon(same[i], "body");
        assert_string_equal(s, rs);
        assert_string_equal(b, rb);
        free(s);
        free(b);
    }
    for (size_t i = 0; i < E3G_ARRAY_LEN(diff_subdiv); i++) {
        char *s = canon(diff_subdiv[i], "subdiv");
        assert_string_not_equal(s, rs);
        free(s);
    }
    for (size_t i = 0; i < E3G_ARRAY_LEN(diff_body); i++) {
        char *b = canon(diff_body[i], "body");
        assert_string_not_equal(b, rb);
        free(b);
    }
    char *m1 = canon(diff_body[2], "body"), *m2 = canon(diff_body[3], "body");
    assert_string_equal(m1, m2);
    assert_non_null(strstr(m1, "model=m.npz\n"));
    assert_non_null(strstr(rb, "height=1.8\n"));
    free(m1);
    free(m2);
    free(rs);
    free(rb);
}

/* Levenshtein by its recursive definition, for short strings. */
static int lev_naive(const char *a, const char *b)
{
    if (!*a)
        return (int)strlen(b);
    if (!*b)
        return (int)strlen(a);
    int sub = lev_naive(a + 1, b + 1) + (*a != *b);
    int del = lev_naive(a + 1, b) + 1;
    int ins = lev_naive(a, b + 1) + 1;
    int m = sub < del ? sub : del;
    return m < ins ? m : ins;
}

static void test_edit_distance(void **state)
{
    (void)state;
    assert_int_equal(e3g_edit_distance("", ""), 0);
    assert_int_equal(e3g_edit_distance("abc", ""), 3);
    assert_int_equal(e3g_edit_distance("", "abcd"), 4);
    assert_int_equal(e3g_edit_distance("level", "level"), 0);
    assert_int_equal(e3g_edit_distance("kitten", "sitting"), 3);
    assert_int_equal(e3g_edit_distance("flaw", "lawn"), 2);
    assert_int_equal(e3g_edit_distance("levle", "level"), 2);
    assert_int_equal(e3g_edit_distance("saturday", "sunday"), 3);
    assert_int_equal(e3g_edit_distance("subdivv", "subdiv"), 1);
    uint32_t s = 12345;
    for (int t = 0; t < 300; t++) {
        char a[8], b[8];
        for (char *p = a; p < a + 8; p++) {
            s = s * 1103515245u + 12345u;
            *p = (char)('a' + (s >> 16) % 3);
        }
        for (char *p = b; p < b + 8; p++) {
            s = s * 1103515245u + 12345u;
            *p = (char)('a' + (s >> 16) % 3);
        }
        a[(s >> 8) % 7] = '\0';
        b[(s >> 20) % 7] = '\0';
        assert_int_equal(e3g_edit_distance(a, b), lev_naive(a, b));
        assert_int_equal(e3g_edit_distance(b, a), lev_naive(a, b));
    }
}

/* ======================= hash ======================= */

/* xxHash's sanity buffer (cli/xsum_sanity_check.c): byte i = top byte of PRIME32 * PRIME64^i. */
static void fill_sanity(unsigned char *buf, size_t n)
{
    uint64_t g = 2654435761u;
    for (size_t i = 0; i < n; i++) {
        buf[i] = (unsigned char)(g >> 56);
        g *= 11400714785074694797ull;
    }
}

/* XXH3_128bits with seed 0 of the sanity buffer's first len bytes, as xxHash publishes them
 * (XSUM_XXH128_testdata): {low64, high64}. */
static const struct { size_t len; uint64_t lo, hi; } kat[] = {
    {0, 0x6001C324468D497Full, 0x99AA06D3014798D8ull},
    {1, 0xC44BDFF4074EECDBull, 0xA6CD5E9392000F6Aull},
    {6, 0x3E7039BDDA43CFC6ull, 0x082AFE0B8162D12Aull},
    {12, 0x061A192713F69AD9ull, 0x6E3EFD8FC7802B18ull},
    {24, 0x1E7044D28B1B901Dull, 0x0CE966E4678D3761ull},
    {48, 0xF942219AED80F67Bull, 0xA002AC4E5478227Eull},
    {81, 0x5E8BAFB9F95FB803ull, 0x4952F58181AB0042ull},
    {222, 0xF1AEBD597CEC6B3Aull, 0x337E09641B948717ull},
    {403, 0xCDEB804D65C6DEA4ull, 0x1B6DE21E332DD73Dull},
    {512, 0x617E49599013CB6Bull, 0x18D2D110DCC9BCA1ull},
    {2048, 0xDD59E2C3A5F038E0ull, 0xF736557FD47073A5ull},
    {2240, 0x6E73A90539CF2948ull, 0xCCB134FBFA7CE49Dull},
    {2367, 0xCB37AEB9E5D361EDull, 0xE89C0F6FF369B427ull},
};

static void test_hash_known_answers(void **state)
{
    (void)state;
    unsigned char buf[2367];
    fill_sanity(buf, sizeof buf);
    for (size_t i = 0; i < E3G_ARRAY_LEN(kat); i++) {
        e3g_hash128 h = e3g_hash_bytes(buf, kat[i].len);
        assert_true(h.hi == kat[i].hi);
        assert_true(h.lo == kat[i].lo);
    }
    char hex[33];
    e3g_hash_hex(e3g_hash_bytes("", 0), hex);
    assert_string_equal(hex, "99aa06d3014798d86001c324468d497f"); /* xxhsum -H2 of an empty file */
}

static void test_hash_streaming(void **state)
{
    (void)state;
    unsigned char buf[2367];
    fill_sanity(buf, sizeof buf);
    for (size_t i = 0; i < E3G_ARRAY_LEN(kat); i++) {
        size_t n = kat[i].len;
        e3g_hash128 want = {kat[i].hi, kat[i].lo};
        for (size_t cut = 0; cut <= n; cut += n > 600 ? 7 : 1) {
            e3g_hasher *h = e3g_hasher_new();
            e3g_hasher_update(h, buf, cut);
            e3g_hasher_update(h, buf + cut, n - cut);
            assert_true(e3g_hash_eq(e3g_hasher_final(h), want));
        }
        /* many small pieces of varying size */
        e3g_hasher *h = e3g_hasher_new();
        for (size_t p = 0, step = 1; p < n; p += step, step = step % 37 + 1)
            e3g_hasher_update(h, buf + p, p + step > n ? n - p : step);
        assert_true(e3g_hash_eq(e3g_hasher_final(h), want));
    }
    e3g_hasher *h = e3g_hasher_new();
    e3g_hasher_update_str(h, "abc");
    assert_true(e3g_hash_eq(e3g_hasher_final(h), e3g_hash_bytes("abc", 4))); /* NUL included */
    assert_false(e3g_hash_eq(e3g_hash_bytes("abc", 3), e3g_hash_bytes("abc", 4)));
}

static void test_hash_file(void **state)
{
    (void)state;
    size_t n = 3 * (1u << 20) + 123; /* several 1 MiB chunks and a partial one */
    unsigned char *data = malloc(n);
    uint64_t s = 88172645463325252ull;
    for (size_t i = 0; i < n; i++) {
        s ^= s << 13, s ^= s >> 7, s ^= s << 17;
        data[i] = (unsigned char)s;
    }
    char path[512];
    e3g_err err = {{0}};
    tmp_path(path, sizeof path, "blob.bin");
    assert_int_equal(e3g_write_file_atomic(path, data, n, &err), 0);
    e3g_hash128 hf;
    assert_int_equal(e3g_hash_file(path, &hf, &err), 0);
    assert_true(e3g_hash_eq(hf, e3g_hash_bytes(data, n)));
    data[n / 2] ^= 1;
    assert_false(e3g_hash_eq(hf, e3g_hash_bytes(data, n)));
    free(data);

    tmp_path(path, sizeof path, "empty.bin");
    assert_int_equal(e3g_write_file_atomic(path, "", 0, &err), 0);
    assert_int_equal(e3g_hash_file(path, &hf, &err), 0);
    assert_true(hf.hi == kat[0].hi && hf.lo == kat[0].lo);

    tmp_path(path, sizeof path, "no-such-file");
    assert_int_equal(e3g_hash_file(path, &hf, &err), -1);
    assert_non_null(strstr(err.msg, path));
}

static void test_hash_hex(void **state)
{
    (void)state;
    uint64_t s = 0x9E3779B97F4A7C15ull;
    for (int i = 0; i < 100; i++) {
        s ^= s << 13, s ^= s >> 7, s ^= s << 17;
        e3g_hash128 h = {s, s * 0xBF58476D1CE4E5B9ull}, back;
        char hex[33];
        e3g_hash_hex(h, hex);
        assert_int_equal(strlen(hex), 32);
        assert_int_equal(strspn(hex, "0123456789abcdef"), 32);
        assert_int_equal(e3g_hash_from_hex(hex, &back), 0);
        assert_true(e3g_hash_eq(h, back));
    }
    e3g_hash128 h;
    assert_int_equal(e3g_hash_from_hex("99AA06D3014798D86001C324468D497F", &h), 0);
    assert_true(h.hi == 0x99AA06D3014798D8ull && h.lo == 0x6001C324468D497Full);
    assert_int_equal(e3g_hash_from_hex("99aa06d3014798d86001c324468d497", &h), -1);   /* 31 */
    assert_int_equal(e3g_hash_from_hex("99aa06d3014798d86001c324468d497f0", &h), -1); /* 33 */
    assert_int_equal(e3g_hash_from_hex("99aa06d3014798d86001c324468d497g", &h), -1);
    assert_int_equal(e3g_hash_from_hex("", &h), -1);
}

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

/* ======================= log and progress ======================= */

/* Runs fn with stderr sent to a file; returns the file's content (malloc'd). */
static char *capture_stderr(void (*fn)(void))
{
    char path[512];
    tmp_path(path, sizeof path, "stderr.txt");
    fflush(stderr);
    int saved = dup(STDERR_FILENO);
    int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(saved >= 0 && fd >= 0);
    dup2(fd, STDERR_FILENO);
    close(fd);
    fn();
    fflush(stderr);
    dup2(saved, STDERR_FILENO);
    close(saved);
    char *text;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_read_file(path, &text, &n, &err), 0);
    return text;
}

static void progress_fn(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    e3g_progress_add(vctx, e - b);
}

static void log_and_progress(void)
{
    e3g_log_set_program("e3g-test");
    e3g_log_set_level(E3G_LOG_INFO);
    e3g_info("refining level %d ...", 1);
    e3g_debug("hidden debug line");
    e3g_warn("careful\n");
    e3g_threads_set(4);
    e3g_progress *p = e3g_progress_begin("items", 5000);
    e3g_parallel_for(5000, 7, progress_fn, p);
    e3g_progress_end(p);
    e3g_threads_set(0);
    e3g_log_set_level(E3G_LOG_WARN);
    e3g_info("hidden info line");
    e3g_error("bad %s", "thing");
    p = e3g_progress_begin("quiet", 10);
    e3g_progress_add(p, 10);
    e3g_progress_end(p);
    e3g_log_set_level(E3G_LOG_INFO);
}

static void test_log_progress_plain(void **state)
{
    (void)state;
    char *out = capture_stderr(log_and_progress);
    assert_non_null(strstr(out, "e3g-test: refining level 1 ...\n"));
    assert_non_null(strstr(out, "e3g-test: warning: careful\n"));
    assert_non_null(strstr(out, "e3g-test: error: bad thing\n"));
    assert_null(strstr(out, "hidden"));
    assert_null(strstr(out, "quiet"));
    assert_null(strchr(out, '\r')); /* not a terminal: no redraws */
    assert_null(strstr(out, "\033["));
    const char *fin = strstr(out, "e3g-test: items: ");
    assert_non_null(fin);
    long long done, total;
    double secs, rate;
    char tail[8] = "";
    assert_int_equal(sscanf(fin, "e3g-test: items: %lld/%lld done in %lfs (%lf/s%7s", &done, &total,
                            &secs, &rate, tail), 5);
    assert_int_equal(done, 5000);
    assert_int_equal(total, 5000);
    assert_true(secs >= 0 && secs < 60);
    assert_string_equal(tail, ")");
    free(out);

    double t0 = e3g_now(), t1 = e3g_now();
    assert_true(t1 >= t0);
}

/* ======================= fsutil ======================= */

static int dir_entries(const char *dir)
{
    DIR *d = opendir(dir);
    int n = 0;
    for (struct dirent *e; d && (e = readdir(d));)
        n += strcmp(e->d_name, ".") && strcmp(e->d_name, "..");
    if (d)
        closedir(d);
    return n;
}

static void test_fsutil(void **state)
{
    (void)state;
    char dir[512], path[600], *text;
    size_t n;
    e3g_err err = {{0}};
    tmp_path(dir, sizeof dir, "fs/a/b");
    snprintf(path, sizeof path, "%s/out.txt", dir);
    assert_int_equal(e3g_write_file_atomic(path, "one", 3, &err), 0); /* creates fs/a/b */
    assert_int_equal(e3g_write_file_atomic(path, "second", 6, &err), 0);
    assert_int_equal(e3g_read_file(path, &text, &n, &err), 0);
    assert_int_equal(n, 6);
    assert_string_equal(text, "second");
    free(text);
    assert_int_equal(dir_entries(dir), 1); /* no temp file left beside it */

    e3g_out o;
    snprintf(path, sizeof path, "%s/aborted.txt", dir);
    assert_int_equal(e3g_out_open(&o, path, &err), 0);
    fputs("partial", o.fp);
    e3g_out_abort(&o);
    assert_false(e3g_file_exists(path));
    assert_int_equal(dir_entries(dir), 1);

    /* Binary round trip across the reader's growth steps (64 KiB start). */
    static const size_t sizes[] = {0, 1, 65535, 65536, 65537, 200001};
    for (size_t k = 0; k < E3G_ARRAY_LEN(sizes); k++) {
        size_t sz = sizes[k];
        unsigned char *data = malloc(sz + 1);
        for (size_t i = 0; i < sz; i++)
            data[i] = (unsigned char)(i * 131 + k);
        snprintf(path, sizeof path, "%s/bin%zu", dir, k);
        assert_int_equal(e3g_write_file_atomic(path, data, sz, &err), 0);
        assert_int_equal(e3g_read_file(path, &text, &n, &err), 0);
        assert_int_equal(n, sz);
        if (sz)
            assert_memory_equal(text, data, sz);
        assert_int_equal(text[n], '\0');
        free(text);
        free(data);
    }

    tmp_path(dir, sizeof dir, "fs/x/y/z/");
    assert_int_equal(e3g_mkdirs(dir, &err), 0);
    assert_int_equal(e3g_mkdirs(dir, &err), 0); /* idempotent */
    struct stat st;
    assert_int_equal(stat(dir, &st), 0);
    assert_true(S_ISDIR(st.st_mode));

    snprintf(path, sizeof path, "%s/file", dir);
    assert_int_equal(e3g_write_file_atomic(path, "x", 1, &err), 0);
    snprintf(path, sizeof path, "%s/file/sub", dir);
    assert_int_equal(e3g_mkdirs(path, &err), -1); /* a component is a file */
    assert_int_equal(e3g_read_file(path, &text, &n, &err), -1);
    assert_non_null(strstr(err.msg, path));
    assert_int_equal(e3g_read_file(dir, &text, &n, &err), -1); /* a directory is not a file */
    assert_non_null(strstr(err.msg, dir));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_config_defaults),
        cmocka_unit_test(test_config_good_file),
        cmocka_unit_test(test_config_errors),
        cmocka_unit_test(test_config_load),
        cmocka_unit_test(test_config_getter_abort),
        cmocka_unit_test(test_config_canonical),
        cmocka_unit_test(test_edit_distance),
        cmocka_unit_test(test_hash_known_answers),
        cmocka_unit_test(test_hash_streaming),
        cmocka_unit_test(test_hash_file),
        cmocka_unit_test(test_hash_hex),
        cmocka_unit_test(test_parallel_for_covers),
        cmocka_unit_test(test_parallel_reduction_deterministic),
        cmocka_unit_test(test_parallel_nested),
        cmocka_unit_test(test_parallel_concurrent_callers),
        cmocka_unit_test(test_log_progress_plain),
        cmocka_unit_test(test_fsutil),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
