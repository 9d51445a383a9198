#!/bin/sh
# run_fuzz.sh — builds the libFuzzer target for the npy/npz readers with clang (ASan + UBSan),
# seeds a corpus with small valid files from our own writer, and runs a bounded number of
# iterations. Exit 77 (skip) only when clang is absent; a crash, leak or build failure fails.
# Env: E3G_SOURCE_ROOT, E3G_BUILD_ROOT (set by tests/meson.build); FUZZ_RUNS overrides -runs.
set -eu

if ! command -v clang >/dev/null 2>&1; then
    echo "run_fuzz.sh: clang not found; skipping the fuzz test"
    exit 77
fi
src=${E3G_SOURCE_ROOT:?E3G_SOURCE_ROOT must be set}
out=${E3G_BUILD_ROOT:?E3G_BUILD_ROOT must be set}/fuzz
runs=${FUZZ_RUNS:-20000}
mkdir -p "$out"

files="$src/core/io/npy.c $src/core/base/e3g.c $src/core/base/fsutil.c"
flags="-std=c17 -g -O1 -D_GNU_SOURCE -D_FILE_OFFSET_BITS=64 -I$src/core/base -I$src/core/io"

# shellcheck disable=SC2086 # $files and $flags are word lists on purpose
clang $flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
    "$src/tests/fuzz/fuzz_npy.c" $files -lz -o "$out/fuzz_npy"
# shellcheck disable=SC2086
clang $flags -DE3G_FUZZ_SEEDS "$src/tests/fuzz/fuzz_npy.c" $files -lz -o "$out/fuzz_npy_seeds"

# A fresh corpus each time keeps the run bounded and repeatable.
rm -rf "$out/corpus"
mkdir -p "$out/corpus"
"$out/fuzz_npy_seeds" "$out/corpus"

# -seed fixed: the same iterations every run. Leak detection is on by default under ASan.
cd "$out"
# libFuzzer exits 77 on a crash by default, which meson would read as "skipped": use 1.
exec ./fuzz_npy -runs="$runs" -max_len=4096 -seed=1 -timeout=10 -rss_limit_mb=2048 \
    -error_exitcode=1 -timeout_exitcode=1 \
    -artifact_prefix="$out/" -print_final_stats=1 "$out/corpus"
