#!/usr/bin/env python3
"""Torque step response of the running twin: joint_states and tip_deflection, plotted.

Holds a torque step with the set_torque service (delivered even from a fresh process; the
twin ends it after --duration seconds of simulation time), records joint_states and
tip_deflection while the twin runs in real time, saves a plot, and prints the steady figures
of the second half of the hold: the hub's angular acceleration (a line fitted to the hub
speed), the mean tip deflection (the quasi-static bend under that acceleration) and the mean
joint spring torque. `sff_twin simulate --torque step:TAU --duration D` computes the same
figures offline.

    sff_twin run &
    python3 examples/step_response.py --torque 0.2 --duration 2 --out step.png
"""

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import twinlib  # noqa: E402


def steady(t, hub_rate, tip, spring, t0, duration):
    """Figures over [t0 + duration/2, t0 + duration): acceleration, mean tip, mean spring."""
    sel = (t >= t0 + duration / 2) & (t < t0 + duration)
    if sel.sum() < 3:
        raise twinlib.TwinError("too few samples in the steady window")
    accel = np.polyfit(t[sel], hub_rate[sel], 1)[0]
    return float(accel), float(tip[sel].mean()), float(spring[sel].mean()), int(sel.sum())


def main(node, args):
    twin = twinlib.Twin(node, args.namespace, args.node, args.timeout)
    twin.wait_ready()
    twin.keep_history = True
    twin.spin_until(lambda: len(twin.joint_states) >= 5, "a few joint_states")
    twin.set_torque(args.torque, args.duration)
    # The first sample with the torque applied marks the onset (to within one publish period).
    twin.spin_until(lambda: any(m.effort[0] != 0.0 for m in twin.joint_states),
                    "the torque to act", timeout=args.timeout)
    onset_msg = next(m for m in twin.joint_states if m.effort[0] != 0.0)
    t_first = twinlib.stamp_s(onset_msg)
    end = t_first + args.duration + args.tail
    twin.spin_until(lambda: twinlib.stamp_s(twin.joint_states[-1]) >= end
                    and twinlib.stamp_s(twin.tips[-1]) >= end,
                    "the end of the record", timeout=args.duration + args.tail + args.timeout)

    js = twin.joint_states
    tips = {round(twinlib.stamp_s(m), 6): m for m in twin.tips}
    rows = [(twinlib.stamp_s(m), m.effort[0], m.position[1], m.velocity[1], m.effort[1],
             tips[round(twinlib.stamp_s(m), 6)].deflection)
            for m in js if round(twinlib.stamp_s(m), 6) in tips]
    a = np.array(rows)
    t, tau, hub, hub_rate, spring, tip = a.T
    # The torque started between the last zero sample and the first non-zero one.
    i_first = int(np.argmax(tau != 0.0))
    period = float(np.median(np.diff(t)))
    t0 = t_first - period / 2 if i_first > 0 else t_first
    accel, mean_tip, mean_spring, n = steady(t, hub_rate, tip, spring, t0, args.duration)

    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    rel = t - t0
    ax[0].plot(rel, tau, label="applied τ")
    ax[0].plot(rel, spring, label="spring k(θm−θ)")
    ax[0].set_ylabel("torque [N·m]")
    ax[0].legend()
    ax[1].plot(rel, hub, label="hub angle θ [rad]")
    ax[1].plot(rel, hub_rate, label="hub speed θ̇ [rad/s]")
    ax[1].legend()
    ax[2].plot(rel, tip * 1e3)
    ax[2].axhline(mean_tip * 1e3, ls="--", c="gray", label="steady mean")
    ax[2].set_ylabel("tip deflection w(L) [mm]")
    ax[2].set_xlabel("time since the step [s]")
    ax[2].legend()
    fig.suptitle(f"torque step {args.torque} N·m for {args.duration} s")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)

    twinlib.emit(
        args,
        f"step {args.torque} N·m for {args.duration} s, {len(t)} samples, plot {args.out}\n"
        f"  steady (second half of the hold, {n} samples):\n"
        f"  hub acceleration  {accel:.6g} rad/s²\n"
        f"  mean tip deflection {mean_tip:.6g} m\n"
        f"  mean spring torque  {mean_spring:.6g} N·m",
        torque_nm=args.torque, duration_s=args.duration, samples=len(t), onset_s=t0,
        hub_acceleration_rad_s2=accel, mean_tip_deflection_m=mean_tip,
        mean_spring_torque_nm=mean_spring, steady_samples=n, png=args.out)


if __name__ == "__main__":
    p = twinlib.common_parser(__doc__)
    p.add_argument("--torque", type=float, default=0.2, help="step torque [N·m] (default 0.2)")
    p.add_argument("--duration", type=float, default=2.0,
                   help="how long the torque is held [s] (default 2)")
    p.add_argument("--tail", type=float, default=0.5,
                   help="recorded after the step ends [s] (default 0.5)")
    p.add_argument("--out", default="step_response.png", help="the plot (PNG)")
    twinlib.run(main, p.parse_args(), "step_response")
