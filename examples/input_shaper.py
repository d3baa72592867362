#!/usr/bin/env python3
"""Input shaping against the running twin: the same move unshaped, ZV-shaped and ZVD-shaped.

The move is a bang-bang torque profile (+TAU for T seconds, then -TAU for T seconds): for the
rigid arm a rest-to-rest rotation, so whatever the link still does afterwards is residual
vibration. The shapers come from the twin itself: the first flexible mode's frequency from
the get_natural_frequencies service at the current hub speed (free-motor boundary, the
torque-driven arm) and its damping ratio from the link.damping_ratio parameter:

    ZV:  amplitudes 1/(1+K), K/(1+K)             at 0, Td/2
    ZVD: amplitudes 1, 2K, K^2 (over (1+K)^2)    at 0, Td/2, Td
    with K = exp(-zeta*pi/sqrt(1-zeta^2)), Td = 1/(f1*sqrt(1-zeta^2))

Each shaped profile is the move convolved with the shaper: the same net impulse (zero) and the
same net rotation. The three moves run in lock-step (the twin paused, the torque held with
set_torque, time advanced with step), so the result is deterministic. The residual vibration
is the tip deflection over --window seconds after each move's last switch: its RMS
and its peak, printed for each move.

    sff_twin run -p command.timeout_s:=0.0 &
    python3 examples/input_shaper.py --torque 1.0 --half 0.3 --plot shaper.png
"""

import math

import numpy as np

import twinlib


def zv(f_hz, zeta):
    """The ZV shaper for a mode at f_hz with damping ratio zeta: (times [s], amplitudes)."""
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    td = 1.0 / (f_hz * math.sqrt(1 - zeta * zeta))
    return [0.0, td / 2], [1 / (1 + k), k / (1 + k)]


def zvd(f_hz, zeta):
    """The ZVD shaper: robust to a frequency error, one half period longer."""
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    td = 1.0 / (f_hz * math.sqrt(1 - zeta * zeta))
    s = (1 + k) ** 2
    return [0.0, td / 2, td], [1 / s, 2 * k / s, k * k / s]


def profile(torque, half, shaper, h):
    """Piecewise-constant torque segments (steps, torque) of the move convolved with the
    shaper, every switch rounded to a physics step h."""
    base = [(0.0, torque), (half, -2 * torque), (2 * half, torque)]  # torque changes
    changes = {}
    for ts, amp in zip(*shaper):
        for tb, d in base:
            n = round((tb + ts) / h)
            changes[n] = changes.get(n, 0.0) + amp * d
    level, segments, times = 0.0, [], sorted(changes)
    for a, b in zip(times, times[1:]):
        level += changes[a]
        segments.append((b - a, level))
    return segments, times[-1]


def run_move(twin, segments, sample, window_steps):
    """Runs one move from rest; returns the states sampled every `sample` steps."""
    twin.reset()
    states = [twin.advance(1)]
    for steps, tau in segments:
        twin.set_torque(tau)
        left = steps
        while left > 0:
            n = min(sample, left)
            states.append(twin.advance(n))
            left -= n
    twin.set_torque(0.0)
    end = len(states)
    left = window_steps
    while left > 0:
        n = min(sample, left)
        states.append(twin.advance(n))
        left -= n
    return states, end


def residual(states, end):
    """RMS and peak of the tip deflection after the move, and the mean hub angle there (the
    rotation the move achieved; the hub itself still swings with the link's vibration)."""
    w = np.array([s.tip_deflection for s in states[end:]])
    hub = np.array([s.hub_angle for s in states[end:]])
    return float(np.sqrt(np.mean(w * w))), float(np.max(np.abs(w))), float(hub.mean())


def main(node, args):
    twin = twinlib.Twin(node, args.namespace, args.node, args.timeout)
    twin.wait_ready()
    twin.pause(True)
    h = twin.physics_step()
    r = twin.frequencies(use_current_speed=True, boundary=0, centrifugal_model=0)
    f1 = args.frequency if args.frequency else float(r.frequencies_hz[0])
    zeta = args.zeta if args.zeta is not None else float(twin.parameter("link.damping_ratio", 0.0))
    sample = max(1, round(args.sample / h))
    window_steps = round(args.window / h)
    shapers = {"unshaped": ([0.0], [1.0]), "zv": zv(f1, zeta), "zvd": zvd(f1, zeta)}
    results, traces = {}, {}
    for label, shaper in shapers.items():
        segments, length = profile(args.torque, args.half, shaper, h)
        states, end = run_move(twin, segments, sample, window_steps)
        rms, peak, angle = residual(states, end)
        results[label] = {"rms_m": rms, "peak_m": peak, "move_s": length * h,
                          "mean_hub_angle_rad": angle,
                          "shaper_times_s": list(shaper[0]), "shaper_amplitudes": list(shaper[1])}
        traces[label] = states
    twin.pause(False)
    u = results["unshaped"]
    lines = [f"first mode {f1:.6f} Hz at hub speed {r.hub_speed:g} rad/s, damping ratio {zeta:g}",
             f"move: {args.torque} N·m for {args.half} s, then -{args.torque} N·m for "
             f"{args.half} s; residual over {args.window} s after the move"]
    for label, v in results.items():
        lines.append(f"  {label:8s} move {v['move_s']:.3f} s  mean θ after {v['mean_hub_angle_rad']:.5f} rad"
                     f"  residual RMS {v['rms_m']:.4e} m  peak {v['peak_m']:.4e} m"
                     f"  ({v['rms_m'] / u['rms_m']:.3f} of unshaped)")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
        for label, states in traces.items():
            t = np.array([s.t for s in states])
            t = t - t[0]
            ax[0].plot(t, [s.torque for s in states], label=label)
            ax[1].plot(t, [s.tip_deflection * 1e3 for s in states], label=label)
        ax[0].set_ylabel("torque [N·m]")
        ax[1].set_ylabel("tip deflection [mm]")
        ax[1].set_xlabel("time [s]")
        ax[0].legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
        lines.append(f"plot {args.plot}")
    twinlib.emit(args, "\n".join(lines), frequency_hz=f1, damping_ratio=zeta,
                 hub_speed_rad_s=r.hub_speed, torque_nm=args.torque, half_s=args.half,
                 window_s=args.window, results=results)


if __name__ == "__main__":
    p = twinlib.common_parser(__doc__)
    p.add_argument("--torque", type=float, default=1.0, help="move torque TAU [N·m] (default 1)")
    p.add_argument("--half", type=float, default=0.3,
                   help="duration T of each half of the move [s] (default 0.3)")
    p.add_argument("--window", type=float, default=2.0,
                   help="residual vibration window after the move [s] (default 2)")
    p.add_argument("--sample", type=float, default=0.005,
                   help="sampling period of the lock-step record [s] (default 0.005)")
    p.add_argument("--frequency", type=float, default=None,
                   help="shape for this frequency [Hz] instead of the service's first mode")
    p.add_argument("--zeta", type=float, default=None,
                   help="damping ratio (default: the twin's link.damping_ratio)")
    p.add_argument("--plot", default=None, help="save the torque and tip traces (PNG)")
    twinlib.run(main, p.parse_args(), "input_shaper")
