/* hash.h — content hashing with xxHash XXH3-128: for stamps (config sections, input artifacts,
 * program versions). Hex form is 32 lowercase hex digits. */
#ifndef E3G_HASH_H
#define E3G_HASH_H

#include "e3g.h"

typedef struct { uint64_t hi, lo; } e3g_hash128;

e3g_hash128 e3g_hash_bytes(const void *data, size_t n);
int e3g_hash_file(const char *path, e3g_hash128 *out, e3g_err *err); /* streams the file */
void e3g_hash_hex(e3g_hash128 h, char out[33]);
int e3g_hash_from_hex(const char *hex, e3g_hash128 *out);
int e3g_hash_eq(e3g_hash128 a, e3g_hash128 b);
/* The 16-byte form artifacts store (hi then lo, each big-endian: the bytes in order read as the
 * hex string of e3g_hash_hex), and back. */
void e3g_hash_pack(e3g_hash128 h, uint8_t out[16]);
e3g_hash128 e3g_hash_unpack(const uint8_t in[16]);
/* The same 16 bytes as an npz fetch hands them back (a |u1 array read with e3g_npz_get_i32):
 * fills *out and returns 0, or returns -1 and leaves *out as it was when a value lies outside
 * 0..255 (the array was not written as bytes); the caller names the file and key. */
int e3g_hash_from_i32(const int32_t v[16], e3g_hash128 *out);

/* Streaming hasher. */
typedef struct e3g_hasher e3g_hasher;
e3g_hasher *e3g_hasher_new(void);
void e3g_hasher_update(e3g_hasher *h, const void *data, size_t n);
void e3g_hasher_update_str(e3g_hasher *h, const char *s); /* includes the terminating NUL */
e3g_hash128 e3g_hasher_final(e3g_hasher *h); /* frees h */

#endif
