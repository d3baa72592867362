#!/usr/bin/env python3
"""The twin's joint_states DATA in a loopback capture, its gaps held against the machine's stalls.

Usage: wire_gaps.py CAPTURE.pcap HZ.json [--periods N] [--rate HZ]

CAPTURE.pcap is ``tcpdump -i lo -w`` of a twin publishing joint_states at RATE (default
1000 Hz); HZ.json is the report of ``sff_twin hz --json --stall-windows`` run beside it, whose
``wall_clock`` holds its window and the windows in which its per-CPU SCHED_FIFO 99 sleepers
were stalled, on the capture's clock (CLOCK_REALTIME). Over the hz report's window, every gap between consecutive joint_states samples on the wire (first copy
of each sequence number of the twin's writer) longer than N periods (default 3) counts as
explained when the stalls cover all of it but N periods, the rule ``sff_twin hz`` applies to
the gaps it receives. Prints the count of samples, missing sequence numbers, the period
jitter, every long gap with its cover, and exits with status 1 when a gap is unexplained.
The decoding is benches/baseline/rt_session.py's (which needs numpy).
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benches",
                                "baseline"))
from rt_session import rtps_data  # noqa: E402


def covered(windows, a, b):
    """Length of [a, b] covered by disjoint sorted windows."""
    return sum(max(0.0, min(e, b) - max(s, a)) for s, e in windows if e > a and s < b)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture")
    ap.add_argument("hz")
    ap.add_argument("--periods", type=float, default=3.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    a = ap.parse_args()
    with open(a.hz) as f:
        report = json.loads(f.read().strip().splitlines()[-1])
    clock = report.get("wall_clock")
    if clock is None:
        sys.exit("wire_gaps: the hz report has no wall_clock (run sff_twin hz with --stall-windows)")
    windows = clock["machine_stalls_unix_s"]
    lo, end = clock["window_unix_s"]
    writers = rtps_data(a.capture)
    if not writers:
        sys.exit("wire_gaps: no joint_states DATA in the capture")
    samples = max(writers.values(), key=len)
    sns = sorted(samples)
    period = 1.0 / a.rate
    limit = a.periods * period
    kept = [(sn, samples[sn]) for sn in sns if lo <= samples[sn] <= end]
    missing = sum(b - a_ - 1 for (a_, _), (b, _) in zip(kept, kept[1:]))
    gaps = [(t0, t1 - t0) for (_, t0), (_, t1) in zip(kept, kept[1:])]
    jitter = sorted(abs(g - period) for _, g in gaps)
    long = []
    for t0, g in gaps:
        if g > limit:
            cover = covered(windows, t0, t0 + g)
            long.append((t0, g, cover, g - cover <= limit))
    unexplained = [x for x in long if not x[3]]
    print(f"joint_states on the wire: {len(kept)} samples over {kept[-1][1] - kept[0][1]:.3f} s, "
          f"{missing} sequence numbers missing")
    if jitter:
        pick = lambda q: jitter[min(len(jitter) - 1, int(q * len(jitter)))]  # noqa: E731
        print(f"period jitter p50 / p99 / max: {pick(0.5) * 1e6:.0f} / {pick(0.99) * 1e6:.0f} / "
              f"{jitter[-1] * 1e6:.0f} us")
    print(f"machine stall windows: {len(windows)}; sff_twin hz: {report['count']} received, "
          f"{len(report['long_gaps'])} long gaps, {report['unexplained_long_gaps']} unexplained")
    print(f"gaps over {limit * 1e3:.1f} ms on the wire: {len(long)}, unexplained: {len(unexplained)}")
    for t0, g, cover, ok in long:
        print(f"  at {t0 - lo:8.3f} s: {g * 1e3:6.2f} ms, stalls cover {cover * 1e3:6.2f} ms"
              f" -> {'machine' if ok else 'UNEXPLAINED'}")
    # Each gap the subscriber could not blame on the machine, against the wire at that time:
    # the longest gap on the wire that overlaps it.
    for g in report["long_gaps"]:
        if g["explained_by_machine"]:
            continue
        a0, a1 = lo + g["at_s"], lo + g["at_s"] + g["gap_s"]
        on_wire = max((w for t0, w in gaps if t0 < a1 and t0 + w > a0), default=0.0)
        print(f"  sff_twin hz at {g['at_s']:8.3f} s: {g['gap_s'] * 1e3:6.2f} ms unexplained; "
              f"longest overlapping gap on the wire {on_wire * 1e3:6.2f} ms")
    sys.exit(1 if unexplained or missing else 0)


if __name__ == "__main__":
    main()
