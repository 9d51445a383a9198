#!/usr/bin/python3
"""Counts test results from meson testlog.json files and prints `N passed, N failed`.

A cmocka test program counts as its individual cases ([  PASSED  ] / [  FAILED  ] lines);
a script test as its `ok - ` / `not ok - ` lines; anything else as one result. A program that
failed without reporting a failed case (a crash, a sanitizer report, a timeout) adds one failure.
Skipped tests are counted as skipped."""
import json
import re
import sys

passed = failed = skipped = 0
for path in sys.argv[1:]:
    with open(path, encoding="utf-8") as f:
        for line in f:
            if not line.strip():
                continue
            t = json.loads(line)
            out = (t.get("stdout") or "") + "\n" + (t.get("stderr") or "")
            res = t.get("result", "")
            p = sum(int(m) for m in re.findall(r"^\[  PASSED  \] (\d+) test", out, re.M))
            fl = sum(int(m) for m in re.findall(r"^\[  FAILED  \] (\d+) test", out, re.M))
            p += len(re.findall(r"^ok - ", out, re.M))
            fl += len(re.findall(r"^not ok - ", out, re.M))
            if res == "SKIP":
                skipped += 1
                continue
            if p == 0 and fl == 0:
                if res == "OK":
                    p = 1
                else:
                    fl = 1
            elif res != "OK" and fl == 0:
                fl = 1
            passed += p
            failed += fl
            if res != "OK":
                print(f"failed: {t.get('name')} ({res})", file=sys.stderr)
tail = f", {skipped} skipped" if skipped else ""
print(f"{passed} passed, {failed} failed{tail}")
sys.exit(1 if failed else 0)
