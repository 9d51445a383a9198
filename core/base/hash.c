/* hash.c — XXH3-128 content hashes (libxxhash) for the driver's stamps: one-shot over a buffer,
 * streaming, and over a whole file read in 1 MiB chunks so large artifacts never sit in memory.
 * The hex form is xxhsum's canonical one (high 64 bits first), 32 lowercase digits. */
#include "hash.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <xxhash.h>

#define HASH_CHUNK (1u << 20)

struct e3g_hasher {
    XXH3_state_t *st;
};

static e3g_hash128 from_xxh(XXH128_hash_t h)
{
    e3g_hash128 r = {h.high64, h.low64};
    return r;
}

e3g_hash128 e3g_hash_bytes(const void *data, size_t n)
{
    return from_xxh(XXH3_128bits(n ? data : NULL, n));
}

e3g_hasher *e3g_hasher_new(void)
{
    e3g_hasher *h = e3g_malloc(sizeof *h);
    h->st = XXH3_createState();
    if (!h->st) {
        fprintf(stderr, "e3gen: out of memory allocating the hash state\n");
        abort();
    }
    XXH3_128bits_reset(h->st);
    return h;
}

void e3g_hasher_update(e3g_hasher *h, const void *data, size_t n)
{
    if (n)
        XXH3_128bits_update(h->st, data, n);
}

void e3g_hasher_update_str(e3g_hasher *h, const char *s)
{
    e3g_hasher_update(h, s, strlen(s) + 1);
}

e3g_hash128 e3g_hasher_final(e3g_hasher *h)
{
    e3g_hash128 r = from_xxh(XXH3_128bits_digest(h->st));
    XXH3_freeState(h->st);
    free(h);
    return r;
}

int e3g_hash_file(const char *path, e3g_hash128 *out, e3g_err *err)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return e3g_fail(err, "%s: cannot open for hashing: %s", path, strerror(errno));
    unsigned char *buf = e3g_malloc(HASH_CHUNK);
    e3g_hasher *h = e3g_hasher_new();
    size_t got;
    while ((got = fread(buf, 1, HASH_CHUNK, fp)) > 0)
        e3g_hasher_update(h, buf, got);
    int bad = ferror(fp);
    int saved = errno;
    fclose(fp);
    free(buf);
    e3g_hash128 r = e3g_hasher_final(h);
    if (bad)
        return e3g_fail(err, "%s: read failed while hashing: %s", path, strerror(saved));
    *out = r;
    return 0;
}

void e3g_hash_hex(e3g_hash128 h, char out[33])
{
    snprintf(out, 33, "%016llx%016llx", (unsigned long long)h.hi, (unsigned long long)h.lo);
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    if (c >= 'a' && c <= 'f')
        return c - 'a' + 10;
    if (c >= 'A' && c <= 'F')
        return c - 'A' + 10;
    return -1;
}

/* Exactly 32 hex digits (either case); anything else is rejected with -1. */
int e3g_hash_from_hex(const char *hex, e3g_hash128 *out)
{
    uint64_t w[2] = {0, 0};
    for (int i = 0; i < 32; i++) {
        int d = hex_digit(hex[i]);
        if (d < 0)
            return -1; /* also stops at a short string's NUL */
        w[i / 16] = (w[i / 16] << 4) | (uint64_t)d;
    }
    if (hex[32] != '\0')
        return -1;
    out->hi = w[0];
    out->lo = w[1];
    return 0;
}

int e3g_hash_eq(e3g_hash128 a, e3g_hash128 b)
{
    return a.hi == b.hi && a.lo == b.lo;
}

void e3g_hash_pack(e3g_hash128 h, uint8_t out[16])
{
    for (int i = 0; i < 8; i++) {
        out[i] = (uint8_t)(h.hi >> (56 - 8 * i));
        out[8 + i] = (uint8_t)(h.lo >> (56 - 8 * i));
    }
}

e3g_hash128 e3g_hash_unpack(const uint8_t in[16])
{
    e3g_hash128 h = {0, 0};
    for (int i = 0; i < 8; i++) {
        h.hi = h.hi << 8 | in[i];
        h.lo = h.lo << 8 | in[8 + i];
    }
    return h;
}

int e3g_hash_from_i32(const int32_t v[16], e3g_hash128 *out)
{
    uint8_t b[16];
    for (int i = 0; i < 16; i++) {
        if (v[i] < 0 || v[i] > 255)
            return -1;
        b[i] = (uint8_t)v[i];
    }
    *out = e3g_hash_unpack(b);
    return 0;
}
