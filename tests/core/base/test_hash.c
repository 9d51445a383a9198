/* test_hash.c — unit tests of core/base/hash.c: XXH3-128 against xxHash's published sanity
 * vectors, streaming in pieces equal to one shot, hashing a file, the hex form and the 16-byte
 * forms (bytes, and bytes fetched as int32). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "hash.h"
#include "testutil.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char tmpdir[256];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(tmpdir, sizeof tmpdir, "test_hash");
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

/* The 16-byte form: the bytes in order are the hex string's, and unpack inverts pack. */
static void test_hash_pack(void **state)
{
    (void)state;
    e3g_hash128 h = {0x0123456789abcdefull, 0xfedcba9876543210ull};
    uint8_t b[16];
    e3g_hash_pack(h, b);
    char hex[33], from_bytes[33];
    e3g_hash_hex(h, hex);
    for (int i = 0; i < 16; i++)
        snprintf(from_bytes + 2 * i, 3, "%02x", b[i]);
    assert_string_equal(from_bytes, hex);
    assert_int_equal(b[0], 0x01);
    assert_int_equal(b[15], 0x10);
    assert_true(e3g_hash_eq(e3g_hash_unpack(b), h));
}

/* The 16 bytes as an npz fetch returns them (int32): the packed bytes read back as the hash,
 * the ends 0 and 255 are bytes, and a value outside 0..255 is refused with *out untouched. */
static void test_hash_from_i32(void **state)
{
    (void)state;
    e3g_hash128 h = {0x00ff80017f0a5ac3ull, 0xfe01ff0010203040ull}, got = {0, 0};
    uint8_t b[16];
    int32_t v[16];
    e3g_hash_pack(h, b);
    for (int i = 0; i < 16; i++)
        v[i] = b[i];
    assert_int_equal(e3g_hash_from_i32(v, &got), 0);
    assert_true(e3g_hash_eq(got, h));
    for (int i = 0; i < 16; i++)
        v[i] = i % 2 ? 255 : 0;
    assert_int_equal(e3g_hash_from_i32(v, &got), 0);
    assert_true(got.hi == 0x00ff00ff00ff00ffull && got.lo == 0x00ff00ff00ff00ffull);
    const int32_t bad[] = {256, -1, INT32_MIN, INT32_MAX};
    for (size_t k = 0; k < E3G_ARRAY_LEN(bad); k++)
        for (int at = 0; at < 16; at += 15) {
            e3g_hash_pack(h, b);
            for (int i = 0; i < 16; i++)
                v[i] = b[i];
            v[at] = bad[k];
            e3g_hash128 keep = {1, 2};
            assert_int_equal(e3g_hash_from_i32(v, &keep), -1);
            assert_true(keep.hi == 1 && keep.lo == 2);
        }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_hash_known_answers),
        cmocka_unit_test(test_hash_streaming),
        cmocka_unit_test(test_hash_file),
        cmocka_unit_test(test_hash_hex),
        cmocka_unit_test(test_hash_pack),
        cmocka_unit_test(test_hash_from_i32),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
