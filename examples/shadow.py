#!/usr/bin/env python3
"""Shadow mode: a twin that follows a real arm from its sensors, reports the tip deflection
nobody measures, and says when the arm stops behaving like the model.

Two twins run: ``/arm`` plays the real arm (simulate mode, with a payload the shadow is not
told and its sensors as noisy and quantized as configured), ``/shadow`` runs with
``twin.mode:=shadow``. The example

- relays what the arm's sensors read (``/arm/sensors``) the way a real arm's driver would
  publish it: stamped by the wall clock (the ROS clock, seconds since 1970) at the arm's
  sample instants (the arm's simulation time plus the wall clock's lead on it at the first
  reading), the encoder readings as a ``sensor_msgs/JointState`` of ``motor_joint`` and
  ``hub_joint`` on ``/shadow/measured/joint_states``, the message itself on
  ``/shadow/measured/sensors`` (used when the shadow's ``shadow.sensors`` names the strain
  gauge or the accelerometer);
- drives both with the same torque, a sine of ``--amplitude`` N·m at ``--frequency`` Hz on
  ``torque_cmd`` (the controller commands the arm, the shadow hears the same command);
- for ``--follow`` seconds compares the shadow's published tip deflection
  (``/shadow/tip_deflection``, with its standard deviation from ``/shadow/estimate``) with the
  arm's true one (``/arm/tip_deflection``, the same instants: the shadow's stamps less the
  wall clock's lead), from ``--settle`` seconds on: the
  RMS error against the true RMS, the share of samples whose truth lies within 3 standard
  deviations, and any mismatch reported (there should be none);
- then sets the arm's ``payload.mass`` to ``--new-payload`` kg live, without telling the
  shadow, and times the mismatch on ``/shadow/estimate`` and on ``/diagnostics``;
- plots the true tip deflection against the estimate with its 2σ band (``--out``).

    sff_twin run --namespace /arm -p payload.mass:=0.55 &
    sff_twin run --namespace /shadow -p twin.mode:=shadow &
    python3 examples/shadow.py --out shadow.png
"""

import math
import time

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import rclpy  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from sff_twin_msgs.msg import Estimate, Sensors, TipDeflection  # noqa: E402

import twinlib  # noqa: E402

MISMATCH = 2


class Shadowing:
    """The relay, the torque, and what both twins publish, by stamp."""

    def __init__(self, node, args):
        self.node = node
        self.args = args
        arm, shadow = args.arm, args.shadow
        qos = twinlib.reliable(200)
        self.measured_js = node.create_publisher(
            JointState, twinlib.name(shadow, "measured/joint_states"), qos)
        self.measured_sensors = node.create_publisher(
            Sensors, twinlib.name(shadow, "measured/sensors"), qos)
        self.torque_pubs = [node.create_publisher(Float64, twinlib.name(ns, "torque_cmd"), 10)
                            for ns in (arm, shadow)]
        node.create_subscription(Sensors, twinlib.name(arm, "sensors"), self.relay, qos)
        node.create_subscription(TipDeflection, twinlib.name(arm, "tip_deflection"),
                                 self.on_truth, qos)
        node.create_subscription(Estimate, twinlib.name(shadow, "estimate"),
                                 self.on_estimate, qos)
        node.create_subscription(TipDeflection, twinlib.name(shadow, "tip_deflection"),
                                 self.on_shadow_tip, qos)
        node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 50)
        self.set_params = node.create_client(
            SetParameters, twinlib.name(arm, f"{args.node}/set_parameters"))
        self.shadow_id = twinlib.name(shadow, args.node)
        self.arm_id = twinlib.name(arm, args.node)
        self.arm_overruns = None
        self.truth = {}       # stamp (µs) -> tip deflection [m]
        self.shadow_tips = {}  # stamp (µs) -> the shadow's published tip deflection [m]
        self.estimates = []   # (wall s, stamp s, message)
        self.diagnostics = []  # (wall s, level, {key: value}, message)
        self.relayed = 0
        self.lead_ns = None   # the wall clock less the arm's simulation time [ns]
        self.t0 = time.monotonic()
        node.create_timer(1.0 / args.command_rate, self.command)

    def relay(self, m):
        arm_ns = stamp_ns(m)
        if self.lead_ns is None:
            self.lead_ns = time.time_ns() - arm_ns
        ns = arm_ns + self.lead_ns
        header = Header(frame_id=m.header.frame_id,
                        stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))
        js = JointState()
        js.header = header
        js.name = ["motor_joint", "hub_joint"]
        js.position = [m.motor_angle, m.hub_angle]
        self.measured_js.publish(js)
        m.header = header
        self.measured_sensors.publish(m)
        self.relayed += 1

    def arm_time(self, m):
        """The arm's simulation time [s] of a stamp of the shadow's (the driver's clock)."""
        return (stamp_ns(m) - self.lead_ns) * 1e-9

    def command(self):
        t = time.monotonic() - self.t0
        a = self.args
        msg = Float64(data=a.amplitude * math.sin(2.0 * math.pi * a.frequency * t))
        for p in self.torque_pubs:
            p.publish(msg)

    def on_truth(self, m):
        self.truth[round(twinlib.stamp_s(m) * 1e6)] = m.deflection

    def on_shadow_tip(self, m):
        if self.lead_ns is not None:
            self.shadow_tips[round(self.arm_time(m) * 1e6)] = m.deflection

    def on_estimate(self, m):
        if self.lead_ns is not None:
            self.estimates.append((time.monotonic(), self.arm_time(m), m))

    def on_diagnostics(self, m):
        for s in m.status:
            if s.hardware_id == self.arm_id:
                self.arm_overruns = int({kv.key: kv.value for kv in s.values}["loop_overruns"])
            if s.hardware_id == self.shadow_id:
                values = {kv.key: kv.value for kv in s.values}
                level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
                self.diagnostics.append((time.monotonic(), level, values, s.message))

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def spin_until(self, condition, what, timeout):
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                raise twinlib.TwinError(f"timed out after {timeout} s waiting for {what}")
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def set_arm_payload(self, mass):
        if not self.set_params.wait_for_service(timeout_sec=self.args.timeout):
            raise twinlib.TwinError("the arm's set_parameters service is not available")
        p = Parameter(name="payload.mass",
                      value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                           double_value=float(mass)))
        future = self.set_params.call_async(SetParameters.Request(parameters=[p]))
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.args.timeout)
        result = future.result()
        if result is None or not result.results[0].successful:
            raise twinlib.TwinError(f"the arm refused payload.mass = {mass}: {result}")

    def overruns(self):
        """The shadow's loop overruns in its latest /diagnostics, or None before any."""
        return int(self.diagnostics[-1][2]["loop_overruns"]) if self.diagnostics else None

    def overruns_without_stall(self, first):
        """The shadow's overruns, from its report number ``first`` on, in report intervals
        whose worst wake-up was under a period (1 ms): overruns the machine did not cause by
        waking the loop late, so the loop's own work did."""
        count = 0
        for (_, _, a, _), (_, _, b, _) in zip(self.diagnostics[first:], self.diagnostics[first + 1:]):
            more = int(b["loop_overruns"]) - int(a["loop_overruns"])
            if more > 0 and float(b["max_wake_latency_us"]) < 1000.0:
                count += more
        return count


def stamp_ns(m):
    """A message's header stamp in ns, exact (a float of seconds since 1970 is not)."""
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def accuracy(sh, t_from, t_to):
    """Over the shadow's samples stamped in [t_from, t_to): the RMS error of its published
    tip_deflection, the true RMS, the share within 3σ (the estimate's standard deviation of the
    same stamp), and whether tip_deflection and estimate carry the same deflection."""
    rows, same = [], True
    for _, s, m in sh.estimates:
        key = round(s * 1e6)
        if t_from <= s < t_to and key in sh.truth and key in sh.shadow_tips:
            same = same and sh.shadow_tips[key] == m.tip_deflection
            rows.append((s, sh.shadow_tips[key], m.tip_deflection_std, sh.truth[key]))
    if len(rows) < 10:
        raise twinlib.TwinError(f"only {len(rows)} estimates matched the arm's samples")
    a = np.array(rows)
    err = a[:, 1] - a[:, 3]
    return dict(samples=len(rows), rms_error_m=float(np.sqrt(np.mean(err ** 2))),
                true_rms_m=float(np.sqrt(np.mean(a[:, 3] ** 2))),
                within_3_std_share=float(np.mean(np.abs(err) <= 3.0 * a[:, 2])),
                tip_deflection_is_the_estimate=same)


def plot(sh, t_change, out):
    s = np.array([s for _, s, _ in sh.estimates])
    est = np.array([m.tip_deflection for _, _, m in sh.estimates])
    std = np.array([m.tip_deflection_std for _, _, m in sh.estimates])
    ratio = np.array([m.window_nis / m.window_nis_bound if m.window_nis_bound > 0 else 0.0
                      for _, _, m in sh.estimates])
    ts = sorted(sh.truth)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True,
                                   gridspec_kw={"height_ratios": [3, 1]})
    ax1.fill_between(s, (est - 2 * std) * 1e3, (est + 2 * std) * 1e3, color="tab:orange",
                     alpha=0.3, label="estimate ± 2σ")
    ax1.plot(np.array(ts) * 1e-6, np.array([sh.truth[k] for k in ts]) * 1e3, color="k",
             lw=1.0, label="arm (true)")
    ax1.plot(s, est * 1e3, color="tab:orange", lw=0.8, label="shadow's estimate")
    ax1.set_ylabel("tip deflection [mm]")
    ax1.legend(loc="upper right")
    ax2.plot(s, ratio, color="tab:blue", lw=0.8)
    ax2.axhline(1.0, color="tab:red", lw=0.8, ls="--")
    ax2.set_ylabel("window NIS / bound")
    ax2.set_xlabel("arm time [s]")
    if t_change is not None:
        for ax in (ax1, ax2):
            ax.axvline(t_change, color="tab:red", lw=0.8)
        ax1.annotate("payload changed on the arm", (t_change, ax1.get_ylim()[1]),
                     ha="right", va="top", fontsize=8, color="tab:red")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(node, args):
    sh = Shadowing(node, args)
    sh.spin_until(lambda: len(sh.estimates) > 20 and sh.diagnostics, "the shadow's estimates",
                  args.timeout)
    start = sh.estimates[-1][1]
    overruns_before = sh.overruns()
    first_report = len(sh.diagnostics) - 1
    arm_overruns_before = sh.arm_overruns or 0
    sh.spin_for(args.follow)
    follow_end = sh.estimates[-1][1]
    followed = accuracy(sh, start + args.settle, follow_end)
    false_estimate = sum(1 for _, s, m in sh.estimates
                         if s >= start + args.settle and m.agreement == MISMATCH)
    false_diag = sum(1 for _, level, _, _ in sh.diagnostics if level >= 2)
    overruns_follow = sh.overruns() - overruns_before
    unexplained = sh.overruns_without_stall(first_report)
    arm_overruns_follow = (sh.arm_overruns or 0) - arm_overruns_before

    n_diag = len(sh.diagnostics)
    n_est = len(sh.estimates)
    wall_change = time.monotonic()
    sh.set_arm_payload(args.new_payload)
    stamp_change = sh.estimates[-1][1]
    sh.spin_until(lambda: any(m.agreement == MISMATCH for _, _, m in sh.estimates[n_est:])
                  and any(level >= 2 for _, level, _, _ in sh.diagnostics[n_diag:]),
                  "the mismatch to be reported", args.timeout)
    by_estimate = next(w for w, _, m in sh.estimates[n_est:] if m.agreement == MISMATCH)
    by_diag = next(d for d in sh.diagnostics[n_diag:] if d[1] >= 2)
    sh.spin_for(0.5)
    if args.out:
        plot(sh, stamp_change, args.out)
    values = dict(
        follow_s=args.follow, settle_s=args.settle, **followed,
        rms_error_share=followed["rms_error_m"] / followed["true_rms_m"],
        false_mismatch_estimates=false_estimate, false_mismatch_diagnostics=false_diag,
        shadow_overruns=overruns_follow, shadow_overruns_without_stall=unexplained,
        arm_overruns=arm_overruns_follow, relayed=sh.relayed,
        mismatch_after_s_estimate=by_estimate - wall_change,
        mismatch_after_s_diagnostics=by_diag[0] - wall_change,
        mismatch_message=by_diag[3], png=args.out)
    twinlib.emit(args, "\n".join([
        f"followed {args.follow} s: tip deflection RMS error {followed['rms_error_m'] * 1e3:.3f} mm"
        f" against a true RMS of {followed['true_rms_m'] * 1e3:.3f} mm"
        f" ({100 * values['rms_error_share']:.1f} %), truth within 3 sigma in"
        f" {100 * followed['within_3_std_share']:.1f} % of {followed['samples']} samples",
        f"false mismatches: {false_estimate} estimates, {false_diag} diagnostics;"
        f" loop overruns: shadow {overruns_follow} ({unexplained} without a late wake-up),"
        f" arm {arm_overruns_follow}",
        f"payload changed to {args.new_payload} kg: mismatch on estimate after"
        f" {values['mismatch_after_s_estimate']:.3f} s, on /diagnostics after"
        f" {values['mismatch_after_s_diagnostics']:.3f} s",
        f"  {by_diag[3]}",
    ]), **values)


if __name__ == "__main__":
    p = twinlib.common_parser(__doc__)
    p.add_argument("--arm", default="/arm", help="the arm twin's namespace (default /arm)")
    p.add_argument("--shadow", default="/shadow",
                   help="the shadow twin's namespace (default /shadow)")
    p.add_argument("--amplitude", type=float, default=1.0, help="torque amplitude [N m]")
    p.add_argument("--frequency", type=float, default=1.0, help="torque frequency [Hz]")
    p.add_argument("--command-rate", type=float, default=100.0,
                   help="torque commands per second (default 100)")
    p.add_argument("--follow", type=float, default=20.0,
                   help="seconds to follow before the payload changes (default 20)")
    p.add_argument("--settle", type=float, default=1.0,
                   help="seconds after the start left out of the accuracy (default 1)")
    p.add_argument("--new-payload", type=float, default=1.0,
                   help="the payload mass set on the arm live [kg] (default 1.0)")
    p.add_argument("--out", default="shadow.png", help="the plot (PNG)")
    args = p.parse_args()
    twinlib.run(main, args, "shadow_example")
