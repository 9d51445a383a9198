#!/usr/bin/python3
"""test_layout.py — checks the library layout of docs/design.md against what meson built.

From the build tree (build.ninja, compile_commands.json) it checks that
- each library of core/ and each stage library sees the headers of the libraries it may use and
  no others (its compile lines' -I flags for project folders), and
- every executable links only the external libraries its project libraries may use: the driver
  links core/base alone, and nothing that links only train/nn pulls in Embree, OpenImageIO,
  OpenMesh or OpenSubdiv.
The table below is the rule; docs/design.md states it in words. Prints `ok - ` / `not ok - `
lines. Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT (set by meson test)."""
import json
import os
import re
import sys

BUILD = os.environ["E3G_BUILD_ROOT"]
SRC = os.path.realpath(os.environ["E3G_SOURCE_ROOT"])

# library folder -> (project libraries it uses directly, external libraries it uses directly)
LIBS = {
    "core/base": ([], ["m", "inih", "jansson", "xxhash"]),
    "core/io": (["core/base"], ["z"]),
    "core/image": (["core/base", "core/camera"], ["OpenImageIO", "OpenImageIO_Util"]),
    "core/mesh": (["core/base"], ["OpenMeshCore"]),
    "core/camera": (["core/base"], []),
    "core/geom": (["core/base", "core/camera"], ["embree3"]),
    "core/body": (["core/base", "core/io", "core/geom"], []),
    "core/splat": (["core/base", "core/camera"], []),
    "body": (["core/body", "core/image"], []),
    "subdiv": (["core/body"], ["osdCPU"]),
    "bake": (["core/body"], []),
    "dataset": (["core/body", "core/mesh", "core/image", "core/camera", "core/geom"], []),
    "train/nn": (["core/base", "core/io"], ["openblas"]),
    # train/: e3g_train and e3g-train (MPI for `mpirun -n N`, when meson found one); the folder's
    # narrower libraries (e3g_codecache: base, io; e3g_plot: base, image) are checked as this row.
    "train": (["train/nn", "core/io", "core/body", "core/splat", "core/image", "core/camera"],
              ["mpi"]),
    "edit": (["train", "core/geom"], []),
    "export": (["core/body", "core/splat", "core/image", "core/camera", "core/io"],
               ["tinygltf", "draco", "meshoptimizer"]),
    "tools": (["core/splat", "core/io", "core/image", "core/camera"], []),
    "pipeline": (["core/base"], []),
}
HEAVY = ["embree3", "OpenImageIO", "OpenMeshCore", "osdCPU"]
# Libraries any program may link (the C and C++ runtime, threads, the test framework).
ALWAYS = {"m", "pthread", "dl", "stdc++", "cmocka"}

results = []


def check(name, ok, detail=""):
    results.append(ok)
    print(f"{'ok' if ok else 'not ok'} - {name}" + ("" if ok or not detail else f": {detail}"))


def closure(folder, seen=None):
    seen = set() if seen is None else seen
    for d in LIBS[folder][0]:
        if d not in seen:
            seen.add(d)
            closure(d, seen)
    return seen


def externals(folder):
    ext = set(LIBS[folder][1])
    for d in closure(folder):
        ext |= set(LIBS[d][1])
    return ext


def folder_of(path):
    """The LIBS folder holding a source path (relative to the source root), or None."""
    best = None
    for f in LIBS:
        if path.startswith(f + "/") and (best is None or len(f) > len(best)):
            best = f
    return best


# 1. Every folder of core/ is a library of the table with its own meson.build.
core_dirs = sorted(d for d in os.listdir(os.path.join(SRC, "core"))
                   if os.path.isdir(os.path.join(SRC, "core", d)))
for d in core_dirs:
    check(f"core/{d} is a library of the layout table with its own meson.build",
          f"core/{d}" in LIBS and os.path.isfile(os.path.join(SRC, "core", d, "meson.build")))

# 2. Compile lines: a library's sources see only its own and its dependencies' project headers.
with open(os.path.join(BUILD, "compile_commands.json"), encoding="utf-8") as f:
    commands = json.load(f)
seen_bad = {}
checked = set()
for c in commands:
    src = os.path.relpath(os.path.realpath(os.path.join(c["directory"], c["file"])), SRC)
    folder = folder_of(src)
    if folder is None or src.startswith("tests/"):
        continue
    allowed = closure(folder) | {folder}
    for inc in re.findall(r"-I(\S+)", c["command"]):
        p = os.path.realpath(os.path.join(c["directory"], inc))
        if not p.startswith(SRC + "/"):
            continue
        rel = os.path.relpath(p, SRC)
        dep = folder_of(rel + "/")
        if dep is not None and dep not in allowed and rel == dep:
            seen_bad.setdefault(folder, set()).add(dep)
    checked.add(folder)
for folder in sorted(checked):
    bad = seen_bad.get(folder, set())
    check(f"{folder} sees only the headers of {sorted(closure(folder)) or 'no other library'}",
          not bad, f"also sees {sorted(bad)}")

# 3. Link lines: an executable links only the external libraries its project libraries may use.
with open(os.path.join(BUILD, "build.ninja"), encoding="utf-8") as f:
    ninja = f.read()
LIB_NAME = {}  # libe3g_x.a -> folder
for m in re.finditer(r"^build (\S+/lib(e3g_\w+)\.a): ", ninja, re.M):
    LIB_NAME[m.group(1)] = os.path.dirname(m.group(1))
links = re.findall(r"^build (\S+): c(?:pp)?_LINKER [^\n]*\n LINK_ARGS = ([^\n]*)", ninja, re.M)
for exe, args in links:
    ours = [a for a in args.split() if a in LIB_NAME]
    folders = {LIB_NAME[a] for a in ours}
    allowed = set(ALWAYS)
    for fo in folders:
        if fo in LIBS:
            allowed |= externals(fo)
    if os.path.dirname(exe) in LIBS:
        allowed |= externals(os.path.dirname(exe))
    ext = set()
    for a in args.split():
        m = re.match(r"-l(\S+)$", a) or re.match(r".*/lib([A-Za-z0-9_+]+?)(?:-[\d.]+)?\.(?:so|a)(?:\.[\d.]+)?$", a)
        if m and a not in LIB_NAME:
            ext.add(m.group(1))
    unknown_folders = [fo for fo in folders if fo not in LIBS and not fo.startswith("tests")]
    extra = sorted(e for e in ext - allowed if e.replace("-", "_") not in allowed)
    if exe.startswith("tests/"):
        continue  # tests link what they test; their libraries are checked through the programs
    check(f"{exe} links only what its libraries may use", not extra and not unknown_folders,
          f"also links {extra} {unknown_folders}")

driver = [a for e, a in links if e == "pipeline/e3gen"]
check("the driver links core/base and no other project library",
      len(driver) == 1 and [a for a in driver[0].split() if a in LIB_NAME] == ["core/base/libe3g_base.a"],
      str(driver))
for exe, args in links:
    ours = {LIB_NAME[a] for a in args.split() if a in LIB_NAME}
    if ours and ours <= {"train/nn", "core/base", "core/io", "tests"}:
        heavy = [h for h in HEAVY if re.search(r"(-l|/lib)" + re.escape(h) + r"\b", args)]
        check(f"{exe} (train/nn and below) links no Embree, OpenImageIO, OpenMesh, OpenSubdiv",
              not heavy, str(heavy))

sys.exit(0 if all(results) else 1)
