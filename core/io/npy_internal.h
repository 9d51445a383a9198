/* npy_internal.h — test-only hooks of core/io/npy.c, for the unit tests and the fuzz target's
 * seed writer; deliberately not part of npy.h and never called by the programs. */
#ifndef E3G_NPY_INTERNAL_H
#define E3G_NPY_INTERNAL_H

#include <stdint.h>

/* Sizes and offsets at or above limit get zip64 fields (0 restores the real 0xFFFFFFFF), so the
 * zip64 path can be exercised on small files. */
void e3g_npz_set_zip64_limit_for_tests(uint64_t limit);

#endif
