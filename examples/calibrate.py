"""Calibrate the twin to an arm, the loop a lab runs: excite the arm, record a bag, identify,
start the twin with the fitted parameters, and check it now follows the arm on a new command.

1. Excitation: the arm is paused and driven lock-step (``set_torque`` then ``step`` by one
   sample interval) through pulses; at every sample the arm's own ``joint_states`` and
   ``tip_deflection`` messages are written, as received, to an MCAP bag (ROS 2 profile, CDR),
   with the torque applied from that instant on a ``torque_applied`` topic
   (``std_msgs/msg/Float64``, log time = the sample's stamp).
2. ``sff_twin identify --data BAG --namespace ARM --torque-topic torque_applied --fit …
   --out FITTED.yaml --json``.
3. ``sff_twin run --params-file FITTED.yaml --namespace /fitted`` is started.
4. Validation on a command not used in the fit (a frequency sweep): the arm, the uncalibrated
   twin (``--twin-namespace``, the configuration the fit started from) and the fitted twin
   are driven lock-step with it; the RMS differences from the arm of the hub angle and the
   tip deflection are reported before and after calibration.

In a lab, the "arm" is the real arm behind the same topics and services; in the project's
test it is a second twin with other parameter values. Every process runs in the caller's
ROS domain (on a machine where DDS must stay off the network, inside one ``unshare -n``
namespace with the arm and the twins).
"""

import json
import math
import os
import signal
import subprocess
import sys
import tempfile

import rclpy
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64

from mcap.writer import CompressionType, Writer

import twinlib

JOINT_STATE_DEF = ("std_msgs/Header header\nstring[] name\nfloat64[] position\n"
                   "float64[] velocity\nfloat64[] effort\n")
HEADER_DEF = "builtin_interfaces/Time stamp\nstring frame_id\n"
TIME_DEF = "int32 sec\nuint32 nanosec\n"
SEP = "=" * 80


def definition(main, deps):
    """A ``ros2msg`` schema: the main definition, then each dependency after the separator."""
    text = main
    for name, body in deps:
        text += f"{SEP}\nMSG: {name}\n{body}"
    return text.encode()


def pulses(t):
    """The excitation: a pulse pair, then a smaller pair at 1.5 s (N·m)."""
    if 0.1 <= t < 0.25:
        return 0.6
    if 0.25 <= t < 0.4:
        return -0.6
    if 1.5 <= t < 1.6:
        return -0.4
    if 1.6 <= t < 1.7:
        return 0.4
    return 0.0


def sweep(t, duration):
    """The validation command, not used in the fit: a 0.5 → 3 Hz sweep of 0.25 N·m."""
    f0, f1 = 0.5, 3.0
    return 0.25 * math.sin(2 * math.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / duration))


def drive(twin, command, duration, per_sample, on_sample=None):
    """Lock-step: from rest, holds ``command(t)`` over each sample interval; the states."""
    twin.pause(True)
    twin.reset()
    twin.set_torque(0.0)
    state = twin.advance(per_sample)
    t0 = state.t
    states = []
    samples = int(round(duration / (per_sample * twin.physics_step())))
    for k in range(samples + 1):
        t = state.t - t0
        tau = command(t) if k < samples else 0.0
        if on_sample is not None:
            on_sample(state, tau)
        states.append((t, state))
        if k == samples:
            break
        twin.set_torque(tau)
        state = twin.advance(per_sample)
    twin.set_torque(0.0)
    return states


def record_bag(arm, path, ns, duration, per_sample):
    """Drives the arm through the pulses and writes the bag; returns the sample count."""
    with open(path, "wb") as f:
        # zstd chunks, as `ros2 bag record` writes by default on Jazzy and Kilted.
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="sff_twin examples/calibrate.py")
        js_schema = w.register_schema(
            "sensor_msgs/msg/JointState", "ros2msg",
            definition(JOINT_STATE_DEF, [("std_msgs/Header", HEADER_DEF),
                                         ("builtin_interfaces/Time", TIME_DEF)]))
        tip_schema = w.register_schema(
            "sff_twin_msgs/msg/TipDeflection", "ros2msg",
            definition("std_msgs/Header header\nfloat64 deflection\nfloat64 deflection_rate\n"
                       "float64 slope\ngeometry_msgs/Point position\n"
                       "float64[] modal_coordinates\n",
                       [("std_msgs/Header", HEADER_DEF), ("builtin_interfaces/Time", TIME_DEF),
                        ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n")]))
        f64_schema = w.register_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data\n")
        js_ch = w.register_channel(twinlib.name(ns, "joint_states"), "cdr", js_schema)
        tip_ch = w.register_channel(twinlib.name(ns, "tip_deflection"), "cdr", tip_schema)
        tau_ch = w.register_channel(twinlib.name(ns, "torque_applied"), "cdr", f64_schema)
        count = 0

        def on_sample(_state, tau):
            nonlocal count
            js, tip = arm._latest_js, arm._latest_tip
            t_ns = js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec
            for ch, msg in ((js_ch, js), (tip_ch, tip), (tau_ch, Float64(data=float(tau)))):
                w.add_message(ch, log_time=t_ns, publish_time=t_ns,
                              data=serialize_message(msg))
            count += 1

        drive(arm, pulses, duration, per_sample, on_sample)
        w.finish()
    return count


def rms_difference(a, b, field):
    """RMS over the samples of ``field`` of ``a`` minus ``b`` (same command, same instants)."""
    n = min(len(a), len(b))
    return math.sqrt(sum((getattr(a[i][1], field) - getattr(b[i][1], field)) ** 2
                         for i in range(n)) / n)


def main(node, args):
    arm = twinlib.Twin(node, args.namespace, timeout=args.timeout)
    arm.wait_ready()
    h = arm.physics_step()
    per_sample = max(1, int(round(1.0 / (args.rate * h))))
    work = args.workdir or tempfile.mkdtemp(prefix="calibrate_")
    bag = os.path.join(work, "excitation.mcap")
    fitted = os.path.join(work, "fitted.yaml")
    samples = record_bag(arm, bag, args.namespace, args.duration, per_sample)

    cmd = [args.sff_twin, "identify", "--data", bag, "--namespace", args.namespace,
           "--torque-topic", "torque_applied", "--fit", args.fit, "--out", fitted, "--json"]
    cmd += args.identify_arg
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout * 10)
    if done.returncode != 0:
        raise twinlib.TwinError(f"identify failed ({done.returncode}): {done.stderr.strip()}")
    report = json.loads(done.stdout)

    proc = subprocess.Popen([args.sff_twin, "run", "--params-file", fitted,
                             "--namespace", args.fitted_namespace,
                             "-p", "command.timeout_s:=0.0"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        fitted_twin = twinlib.Twin(node, args.fitted_namespace, timeout=args.timeout)
        fitted_twin.wait_ready()
        command = lambda t: sweep(t, args.validate_duration)  # noqa: E731
        ref = drive(arm, command, args.validate_duration, per_sample)
        after = drive(fitted_twin, command, args.validate_duration, per_sample)
        result = {
            "bag": bag, "fitted_file": fitted, "samples": samples,
            "parameters": {k: v["value"] for k, v in report["parameters"].items()},
            "std_errors": {k: v["std_error"] for k, v in report["parameters"].items()},
            "converged": report["converged"],
            "rms_hub_angle_after_rad": rms_difference(after, ref, "hub_angle"),
            "rms_tip_deflection_after_m": rms_difference(after, ref, "tip_deflection"),
            "rms_hub_angle_before_rad": None, "rms_tip_deflection_before_m": None,
            "validation_samples": len(ref),
        }
        if args.twin_namespace:
            twin = twinlib.Twin(node, args.twin_namespace, timeout=args.timeout)
            twin.wait_ready()
            before = drive(twin, command, args.validate_duration, per_sample)
            result["rms_hub_angle_before_rad"] = rms_difference(before, ref, "hub_angle")
            result["rms_tip_deflection_before_m"] = rms_difference(before, ref, "tip_deflection")
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    text = "\n".join(
        [f"{k} = {v:.6g} ± {result['std_errors'][k]:.2g}" for k, v in result["parameters"].items()]
        + [f"hub angle RMS difference on the sweep: before {result['rms_hub_angle_before_rad']}"
           f" rad, after {result['rms_hub_angle_after_rad']:.3g} rad",
           f"tip deflection RMS difference: before {result['rms_tip_deflection_before_m']}"
           f" m, after {result['rms_tip_deflection_after_m']:.3g} m",
           f"fitted parameter file: {fitted}"])
    twinlib.emit(args, text, **result)


if __name__ == "__main__":
    p = twinlib.common_parser(__doc__)
    p.add_argument("--sff-twin", default="sff_twin", help="the sff_twin binary (default: on PATH)")
    p.add_argument("--fit", default="joint.stiffness,link.flexural_rigidity,payload.mass",
                   help="the parameters to fit (default: %(default)s)")
    p.add_argument("--twin-namespace", default=None,
                   help="namespace of an uncalibrated twin to compare with (optional)")
    p.add_argument("--fitted-namespace", default="/fitted",
                   help="namespace the fitted twin is started in (default /fitted)")
    p.add_argument("--duration", type=float, default=3.0, help="excitation length in s")
    p.add_argument("--validate-duration", type=float, default=2.0,
                   help="validation sweep length in s")
    p.add_argument("--rate", type=float, default=200.0, help="sample rate in Hz")
    p.add_argument("--workdir", default=None, help="where the bag and the fitted file go")
    p.add_argument("--identify-arg", action="append", default=[],
                   help="extra argument for sff_twin identify (repeatable), e.g. -p=NAME:=V")
    args = p.parse_args()
    twinlib.run(main, args, "calibrate")
