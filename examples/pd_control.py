#!/usr/bin/env python3
"""Hub-angle PD control with tip-rate feedback, closed around the running twin in lock-step.

Every control period the controller reads the twin's state and holds the torque

    tau = Kp (theta_ref - theta) - Kd theta_m_dot - Kw w_dot(L)

(theta: hub angle; theta_m_dot: motor rate; w_dot(L): tip deflection rate in the hub frame,
positive in the direction of rotation), saturated to --limit,
for one period: the twin is paused, the torque is held with set_torque and the period is
advanced with step, so the loop is a discrete controller with a zero-order hold and no
transport delay, and the run is deterministic. The rate term uses the motor rate, collocated
with the torque: a hub-rate term acts across the joint spring and destabilises the loop at
these gains (try --damp hub). The tip-rate term damps the link's first mode, which the PD
alone leaves ringing; its sign and size were found on the twin (Kw = 3 N·s settles in 1.1 s
with the default Kp, Kd; Kw = 0 in 2.9 s; Kw = 5 is near the edge; the opposite sign is
unstable). Printed: the 2 % settling time of the hub angle, the
overshoot, and the residual tip vibration.

    sff_twin run -p command.timeout_s:=0.0 &
    python3 examples/pd_control.py --setpoint 0.3 --plot pd.png
    python3 examples/pd_control.py --kw 0        # without the tip-rate term, for comparison
"""

import numpy as np

import twinlib


def settling(t, y, ref, band=0.02):
    """The last time |y - ref| left the band (band x |ref|), or None if it never entered."""
    tol = band * abs(ref)
    outside = np.nonzero(np.abs(y - ref) > tol)[0]
    if len(outside) == 0:
        return 0.0
    if outside[-1] == len(y) - 1:
        return None
    return float(t[outside[-1] + 1])


def main(node, args):
    twin = twinlib.Twin(node, args.namespace, args.node, args.timeout)
    twin.wait_ready()
    twin.pause(True)
    h = twin.physics_step()
    period = max(1, round(args.period / h))
    twin.reset()
    s = twin.advance(1)
    t0 = s.t
    rows = []
    for _ in range(round(args.duration / (period * h))):
        e = args.setpoint - s.hub_angle
        rate = s.motor_rate if args.damp == "motor" else s.hub_rate
        tau = args.kp * e - args.kd * rate - args.kw * s.tip_rate
        tau = max(-args.limit, min(args.limit, tau))
        rows.append((s.t - t0, s.hub_angle, s.hub_rate, s.tip_deflection, tau))
        twin.set_torque(tau)
        s = twin.advance(period)
    rows.append((s.t - t0, s.hub_angle, s.hub_rate, s.tip_deflection, 0.0))
    twin.set_torque(0.0)
    twin.pause(False)
    a = np.array(rows)
    t, theta, rate, tip, tau = a.T
    ts = settling(t, theta, args.setpoint)
    overshoot = max(0.0, float((theta.max() - args.setpoint) / args.setpoint * 100.0))
    last = t >= t[-1] - 0.5
    tip_rms = float(np.sqrt(np.mean(tip[last] ** 2)))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
        ax[0].plot(t, theta)
        ax[0].axhline(args.setpoint, ls="--", c="gray")
        ax[0].set_ylabel("hub angle [rad]")
        ax[1].plot(t, tip * 1e3)
        ax[1].set_ylabel("tip deflection [mm]")
        ax[2].step(t, tau, where="post")
        ax[2].set_ylabel("torque [N·m]")
        ax[2].set_xlabel("time [s]")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
    twinlib.emit(
        args,
        f"set point {args.setpoint} rad, Kp {args.kp}, Kd {args.kd} ({args.damp} rate), Kw {args.kw}, "
        f"period {period * h * 1e3:g} ms\n"
        f"  settling time (2 %): {'not settled' if ts is None else f'{ts:.3f} s'}\n"
        f"  overshoot: {overshoot:.2f} %\n"
        f"  final hub angle {theta[-1]:.6f} rad, tip RMS over the last 0.5 s {tip_rms:.3e} m"
        + (f"\n  plot {args.plot}" if args.plot else ""),
        setpoint_rad=args.setpoint, kp=args.kp, kd=args.kd, kw=args.kw,
        period_s=period * h, settled=ts is not None, settling_time_s=ts,
        overshoot_percent=overshoot, final_hub_angle_rad=float(theta[-1]),
        peak_torque_nm=float(np.abs(tau).max()), final_tip_rms_m=tip_rms)


if __name__ == "__main__":
    p = twinlib.common_parser(__doc__)
    p.add_argument("--setpoint", type=float, default=0.3, help="hub angle set point [rad]")
    p.add_argument("--kp", type=float, default=10.0, help="proportional gain [N·m/rad]")
    p.add_argument("--kd", type=float, default=5.0, help="rate gain [N·m·s/rad], on the rate --damp names")
    p.add_argument("--kw", type=float, default=3.0, help="tip-rate gain [N·s]")
    p.add_argument("--damp", choices=["hub", "motor"], default="motor",
                   help="rate the Kd term uses: the motor (default, collocated) or the hub")
    p.add_argument("--limit", type=float, default=5.0, help="torque saturation [N·m]")
    p.add_argument("--period", type=float, default=0.005, help="control period [s]")
    p.add_argument("--duration", type=float, default=4.0, help="run length [s]")
    p.add_argument("--plot", default=None, help="save the response (PNG)")
    twinlib.run(main, p.parse_args(), "pd_control")
