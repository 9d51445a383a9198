#!/bin/sh
# fake_stage.sh — a stand-in for any stage program, for driver tests: linked as e3g-body,
# e3g-train, ... into a folder that E3G_BIN_DIR names. It answers --version, records its
# arguments, and writes every output its flags name (a file, or a folder with one file), with
# content that depends on its input files so changes propagate downstream. It does no real work.
# Env (all optional):
#   FAKE_LOG        folder for <program>.argv (the last call's arguments, one line) and
#                   calls.log (every call: program and arguments)
#   FAKE_TRAIN_FAIL e3g-train writes <out>/partial and exits 1
# e3g-train also appends "resumed" or "fresh" to FAKE_LOG/train.starts: whether <out>/partial
# from an unfinished run was there when it started.
prog=$(basename "$0")
if [ "${1:-}" = "--version" ]; then echo "$prog (fake) 1"; exit 0; fi
if [ -n "${FAKE_LOG:-}" ]; then
    echo "$*" >"$FAKE_LOG/$prog.argv"
    echo "$prog $*" >>"$FAKE_LOG/calls.log"
fi
# Content: this program and the inputs it read (files and folders it was handed that exist),
# not the config file (which names the work dir): the same across work dirs.
stamp=""
prev=""
for a in "$@"; do
    if [ "$prev" != --config ]; then
        [ -f "$a" ] && stamp="$stamp $(cksum <"$a")"
        [ -d "$a" ] && stamp="$stamp $(find "$a" -type f | sort | xargs cat 2>/dev/null | cksum)"
    fi
    prev=$a
done
out_file() { mkdir -p "$(dirname "$1")" && echo "$prog$stamp" >"$1"; }
out_dir() { mkdir -p "$1" && echo "$prog$stamp" >"$1/out.txt"; }
while [ $# -gt 0 ]; do
    flag=$1; shift
    case "$prog:$flag" in
        e3g-body:--out|e3g-subdiv:--out|e3g-bake:--anchors|e3g-bake:--volume-out|e3g-bake:--uvmap)
            out_file "$1"; shift ;;
        e3g-body:--preview|e3g-scans:--out-dir|e3g-views:--out|e3g-sample:--out)
            out_dir "$1"; shift ;;
        e3g-train:--out)
            out=$1; shift ;;
    esac
done
if [ "$prog" = e3g-train ]; then
    mkdir -p "$out"
    if [ -n "${FAKE_LOG:-}" ]; then
        if [ -f "$out/partial" ]; then echo resumed; else echo fresh; fi >>"$FAKE_LOG/train.starts"
    fi
    echo partial >"$out/partial"
    [ -n "${FAKE_TRAIN_FAIL:-}" ] && { echo "e3g-train (fake): failing as asked" >&2; exit 1; }
    echo "$prog$stamp" >"$out/avatar.txt"
fi
exit 0
