"""Runs the offline baselines on the problems the crate exported and writes their results.

Usage: offline.py MODEL.json OUT.json [REPEAT_S]
"""

import json
import sys

import fem
import reduced


def main():
    with open(sys.argv[1]) as f:
        model = json.load(f)
    repeat_s = float(sys.argv[3]) if len(sys.argv) > 3 else 1.0
    out = {"fem": fem.compare(model, repeat_s), "reduced": reduced.compare(model)}
    with open(sys.argv[2], "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
