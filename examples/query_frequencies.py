#!/usr/bin/env python3
"""Ask the running twin for its natural frequencies (the get_natural_frequencies service).

The same numbers as `sff_twin frequencies` for the same configuration: exact roots at rest,
the FEM with centrifugal stiffening (and, with --model softening, in-plane softening) when
rotating.

Run it against a running node (same ROS_DOMAIN_ID):

    sff_twin run &
    python3 examples/query_frequencies.py                       # at rest, free motor
    python3 examples/query_frequencies.py --hub-speed 8 --model softening
    python3 examples/query_frequencies.py --current --boundary locked-hub --json
"""

import twinlib

BOUNDARIES = {"free-motor": 0, "locked-motor": 1, "locked-hub": 2}
MODELS = {"configured": 0, "stiffening": 1, "softening": 2}


def main(node, args):
    twin = twinlib.Twin(node, args.namespace, args.node, args.timeout)
    if not twin.c_freq.wait_for_service(timeout_sec=args.timeout):
        raise twinlib.TwinError(f"{twin.c_freq.srv_name} not available after {args.timeout} s")
    r = twin.frequencies(hub_speed=args.hub_speed, use_current_speed=args.current,
                         boundary=BOUNDARIES[args.boundary],
                         centrifugal_model=MODELS[args.model], num_modes=args.modes)
    freqs = list(r.frequencies_hz)
    rest = list(r.nonrotating_frequencies_hz)
    lines = [f"hub speed {r.hub_speed:g} rad/s, boundary {args.boundary}, model {r.model}, "
             f"{'stable' if r.stable else 'UNSTABLE'}"]
    for i, (f, f0) in enumerate(zip(freqs, rest), start=1):
        lines.append(f"  mode {i}: {f:.9f} Hz   (at rest {f0:.9f} Hz, ratio {f / f0:.6f})")
    twinlib.emit(args, "\n".join(lines), hub_speed_rad_s=r.hub_speed, boundary=args.boundary,
                 model=r.model, stable=r.stable, frequencies_hz=freqs,
                 nonrotating_frequencies_hz=rest)


if __name__ == "__main__":
    p = twinlib.common_parser(__doc__)
    p.add_argument("--hub-speed", type=float, default=0.0, help="hub speed [rad/s] (default 0)")
    p.add_argument("--current", action="store_true",
                   help="use the twin's current hub speed (or speed set-point) instead")
    p.add_argument("--boundary", choices=sorted(BOUNDARIES), default="free-motor",
                   help="drive boundary (default free-motor: the torque-driven arm)")
    p.add_argument("--model", choices=sorted(MODELS), default="configured",
                   help="centrifugal model: stiffening only, with softening, or the node's "
                        "model.softening (default)")
    p.add_argument("--modes", type=int, default=0, help="number of modes (0: the node's default)")
    twinlib.run(main, p.parse_args(), "query_frequencies")
