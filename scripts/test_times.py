#!/usr/bin/env python3
"""Runs a `cargo test` command and reports how long each test binary and test took.

Usage: scripts/test_times.py REPORT.tsv -- cargo test [ARGS...]

The command's output is passed through unchanged (stdout and stderr merged, in order) and
each line is stamped with the monotonic time it arrived. At the end, whether the command
passed or not, a report is printed and written to REPORT.tsv, one row per test binary and
per test, so that two runs can be compared with `sort`/`join` or a spreadsheet:

    kind     name                                  seconds   result
    binary   tests/ros_shadow.rs                   68.412    ok
    test     tests/ros_shadow.rs::the_shadow_...   61.905    ok

- A binary's time is from its `Running ...` line to the next binary's (or the end of the
  output): its whole wall time, start-up included.
- A test's time is from the later of the binary's start and the previous test result of
  that binary to its own result line. libtest runs a binary's tests on parallel threads
  unless the binary serialises them (the ROS tests do, through their bench), so for a
  parallel binary this is an upper bound on the test's own time, not its duration.

The exit code is the command's.
"""

import re
import subprocess
import sys
import time

RUNNING = re.compile(r"^\s*Running (?:unittests )?(\S+)")
DOCTESTS = re.compile(r"^\s*Doc-tests (\S+)")
RESULT = re.compile(r"^test (\S+) \.\.\. (ok|FAILED|ignored)")
SUMMARY = re.compile(r"^test result: (ok|FAILED)\.")


def main() -> int:
    if len(sys.argv) < 4 or sys.argv[2] != "--":
        print(__doc__, file=sys.stderr)
        return 2
    report_path, command = sys.argv[1], sys.argv[3:]
    start = time.monotonic()
    binaries = []  # [name, start, end, result, summarised]
    tests = []  # [binary, name, seconds, result]
    last_mark = start
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=0
    )
    assert proc.stdout is not None
    for raw in iter(proc.stdout.readline, b""):
        now = time.monotonic()
        sys.stdout.buffer.write(raw)
        sys.stdout.flush()
        line = raw.decode("utf-8", "replace").rstrip("\n")
        started = RUNNING.match(line) or DOCTESTS.match(line)
        if started:
            if binaries and binaries[-1][2] is None:
                binaries[-1][2] = now
            name = started.group(1)
            if DOCTESTS.match(line):
                name = f"doc-tests {name}"
            binaries.append([name, now, None, "ok", False])
            last_mark = now
            continue
        summary = SUMMARY.match(line)
        if summary and binaries:
            binaries[-1][4] = True
            if summary.group(1) == "FAILED":
                binaries[-1][3] = "FAILED"
            continue
        result = RESULT.match(line)
        if result and binaries:
            tests.append([binaries[-1][0], result.group(1), now - last_mark, result.group(2)])
            last_mark = now
            if result.group(2) == "FAILED":
                binaries[-1][3] = "FAILED"
    code = proc.wait()
    end = time.monotonic()
    if binaries and binaries[-1][2] is None:
        binaries[-1][2] = end
        # A binary that ended without its summary line (it crashed, or cargo stopped there).
        if code != 0 and not binaries[-1][4]:
            binaries[-1][3] = "FAILED"

    rows = [("binary", b[0], b[2] - b[1], b[3]) for b in binaries]
    rows += [("test", f"{t[0]}::{t[1]}", t[2], t[3]) for t in tests if t[3] != "ignored"]
    with open(report_path, "w", encoding="utf-8") as f:
        f.write("kind\tname\tseconds\tresult\n")
        for kind, name, seconds, res in rows:
            f.write(f"{kind}\t{name}\t{seconds:.3f}\t{res}\n")

    total = end - start
    print(f"\n=== test times (whole command {total:.1f} s; {report_path})")
    print("binaries, slowest first:")
    for name, b_start, b_end, res, _ in sorted(binaries, key=lambda b: b[1] - b[2]):
        print(f"  {b_end - b_start:8.1f} s  {res:6}  {name}")
    slow = sorted((t for t in tests if t[3] != "ignored"), key=lambda t: -t[2])[:15]
    print("slowest tests (time since the binary's previous result):")
    for binary, name, seconds, res in slow:
        print(f"  {seconds:8.1f} s  {res:6}  {binary}::{name}")
    return code


if __name__ == "__main__":
    sys.exit(main())
