"""rclpy probe of a running twin (ours or the rclpy baseline), as a user's node sees it.

1. Waits for ``joint_states`` and lets discovery settle.
2. For ``--duration`` s records the receive time of every ``joint_states`` message (subscriber
   period jitter) while publishing ``torque_cmd`` every ``--torque-period`` s, alternating
   between ``+a`` and ``−a``; the reaction latency is the time from each publish to the first
   received ``joint_states`` whose ``effort[0]`` (the applied torque) equals the new command.
3. Unless ``--no-service``: ``--calls`` calls of ``get_natural_frequencies`` with a hub speed
   never asked before (cold: the node solves) and as many with one repeated request (cached).

Prints one JSON object on stdout.
"""

import argparse
import json
import time

import numpy as np
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def pcts(values):
    if len(values) == 0:
        return None
    v = np.asarray(values)
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "n": int(len(v))}


def spin_until(node, cond, timeout):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise TimeoutError("probe timed out")
        rclpy.spin_once(node, timeout_sec=0.01)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--torque-period", type=float, default=0.1)
    ap.add_argument("--torque", type=float, default=0.02)
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--no-service", action="store_true")
    a = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("bench_probe")
    recv = []
    pending = {}
    latencies = []

    def on_js(msg):
        t = time.monotonic()
        recv.append(t)
        if pending and len(msg.effort) > 0 and abs(msg.effort[0] - pending["value"]) < 1e-12:
            latencies.append(t - pending["t"])
            pending.clear()

    sub = node.create_subscription(JointState, "joint_states", on_js, QOS)
    pub = node.create_publisher(Float64, "torque_cmd", QOS)
    spin_until(node, lambda: sub.get_publisher_count() > 0 and pub.get_subscription_count() > 0, 60)
    spin_until(node, lambda: len(recv) > 0, 60)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    recv.clear()
    start = time.monotonic()
    end = start + a.duration
    k = 0
    next_cmd = start
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_cmd:
            value = a.torque if k % 2 == 0 else -a.torque
            pending.clear()
            pending.update(value=value, t=time.monotonic())
            pub.publish(Float64(data=value))
            k += 1
            next_cmd += a.torque_period
        rclpy.spin_once(node, timeout_sec=max(0.0, min(0.005, next_cmd - time.monotonic())))
    gaps = np.diff(np.asarray(recv))
    out = {
        "messages": len(recv),
        "rate_hz": (len(recv) - 1) / (recv[-1] - recv[0]) if len(recv) > 1 else 0.0,
        "sub_jitter_s": pcts(np.abs(gaps - 1e-3)) if len(gaps) else None,
        "reaction_s": pcts(latencies),
        "commands": k,
    }
    pub.publish(Float64(data=0.0))
    if not a.no_service:
        from sff_twin_msgs.srv import GetNaturalFrequencies
        cli = node.create_client(GetNaturalFrequencies, "get_natural_frequencies")
        spin_until(node, cli.service_is_ready, 60)

        def call(speed):
            req = GetNaturalFrequencies.Request()
            req.hub_speed = speed
            req.use_current_speed = False
            req.num_modes = 5
            t0 = time.perf_counter()
            fut = cli.call_async(req)
            spin_until(node, fut.done, 30)
            dt = time.perf_counter() - t0
            if not fut.result().success:
                raise RuntimeError(fut.result().message)
            return dt

        call(0.5)  # first call of this client: matching, not the solver
        cold = [call(1.0 + 0.01 * i) for i in range(a.calls)]
        cached = [call(1.0) for _ in range(a.calls)]
        out["service_cold_s"] = pcts(cold)
        out["service_cached_s"] = pcts(cached)
    print(json.dumps(out), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
