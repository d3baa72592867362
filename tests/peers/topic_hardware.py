"""A stand-in for ros2_control's topic hardware interface (JointStateTopicSystem), driving the twin.

It does what joint_state_topic_hardware_interface does inside a controller_manager, with the
same topics and QoS: it subscribes to the state topic with ``SensorDataQoS`` (best effort,
keep-last 5) and keeps the latest message (``read()`` uses it), and publishes the commands
with ``QoS(1)`` (reliable, keep-last 1). Each cycle, at a fixed rate like the
controller_manager's ``update_rate``, it reads the latest state, runs a controller law and
writes a command message as ``write()`` does: ``name`` lists every joint of the hardware block
(motor, hub, tip), and ``effort`` / ``velocity`` hold one value for each joint with that
command interface, here the motor alone (``--interfaces``); an interface the law does not
claim holds NaN, as an unclaimed ros2_control command interface does.

``--phases`` is a JSON list, run in order:

- ``{"law": "send", "messages": [{...JointState fields}], "period": s, "then": s}``: publishes
  raw command messages (bad ones), then keeps reading states for ``then`` s;
- ``{"law": "sweep", "rate": hz, "seconds": s, "amplitude": a}``: effort a·sin(2π·0.5·t) plus
  a distinct tiny offset per cycle (so each command is a different number);
- ``{"law": "pd", "rate": hz, "seconds": s, "setpoint": r, "kp": kp, "kd": kd}``: effort
  kp·(r − θm) − kd·θ̇m on the motor joint's state;
- ``{"law": "jtc", "rate": hz, "seconds": s, "move": m, "duration": T, "p": p, "d": d}``:
  JointTrajectoryController's effort law, p·(q_ref − q) + d·(q̇_ref − q̇), on a cubic of
  ``move`` rad in ``T`` s from where the motor is (the spline it makes for a one-point goal);
- ``{"law": "velocity", "rate": hz, "seconds": s, "velocity": v}``: the velocity interface;
- ``{"law": "reset"}``: calls the twin's ``reset`` service.

Each law phase ends with one ``phase`` event: every state received (wall time, stamp, the
motor's position, velocity and effort, the index of the command whose effort equals the
state's motor effort bit for bit, the newest such one sent so far, or -1, the number of
commands sent before it arrived, the tip deflection), every command sent,
the number of state messages that were not complete (an array shorter than ``name``, or a
non-finite value), the names seen, and the latest ``/diagnostics`` values.
"""

import json
import math
import struct
import sys
import threading
import time

import peerlib
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

JOINTS = ["motor_joint", "hub_joint", "tip_joint"]


def bits(x):
    return struct.pack("<d", x)


class StandIn:
    def __init__(self, node, args):
        self.node = node
        self.args = args
        self.latest = None
        self.received = []  # (wall, msg) since the phase began
        self.diag = {}
        node.create_subscription(JointState, args.state_topic, self.on_state, qos_profile_sensor_data)
        node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 10)
        self.pub = node.create_publisher(JointState, args.command_topic, QoSProfile(depth=1))
        self.reset_client = node.create_client(Trigger, "/reset")

    def on_state(self, msg):
        self.latest = msg
        self.received.append((time.monotonic(), msg))

    def on_diag(self, msg):
        if msg.status:
            self.diag = {kv.key: kv.value for kv in msg.status[0].values}

    @staticmethod
    def spin_until(deadline):
        """Sleeps until ``deadline`` (the executor's thread takes the states meanwhile)."""
        left = deadline - time.monotonic()
        if left > 0:
            time.sleep(left)

    @staticmethod
    def wait(condition, timeout, what):
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                peerlib.fail(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.005)

    def command(self, effort=None, velocity=None):
        """A command message as JointStateTopicSystem::write() builds it."""
        m = JointState()
        m.header.stamp = self.node.get_clock().now().to_msg()
        m.name = list(JOINTS)
        interfaces = self.args.interfaces.split(",")
        if "velocity" in interfaces:
            m.velocity = [math.nan if velocity is None else float(velocity)]
        if "effort" in interfaces:
            m.effort = [math.nan if effort is None else float(effort)]
        return m

    def begin(self):
        self.received = []

    def report(self, phase, commands, cycles_late):
        sent = {}  # effort bits -> indices, in order
        for i, (_, e) in enumerate(commands):
            if e is not None:
                sent.setdefault(bits(e), []).append(i)
        rows = []
        incomplete = 0
        names = set()
        k = 0  # commands sent before the state arrived
        for wall, m in self.received:
            while k < len(commands) and commands[k][0] <= wall:
                k += 1
            n = len(m.name)
            names.add(tuple(m.name))
            full = len(m.position) == n and len(m.velocity) == n and len(m.effort) == n
            finite = full and all(math.isfinite(v) for v in [*m.position, *m.velocity, *m.effort])
            if not (full and finite):
                incomplete += 1
                continue
            i = m.name.index("motor_joint")
            match = [j for j in sent.get(bits(m.effort[i]), []) if j < k]
            stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            tip = m.position[m.name.index("tip_joint")]
            rows.append([wall, stamp, m.position[i], m.velocity[i], m.effort[i],
                         match[-1] if match else -1, k, tip])
        peerlib.emit("phase", law=phase["law"], states=rows,
                     commands=[[t, e] for t, e in commands], incomplete=incomplete,
                     names=[list(n) for n in sorted(names)], diagnostics=self.diag,
                     cycles_late=cycles_late)

    def run_law(self, phase):
        law = phase["law"]
        period = 1.0 / phase["rate"]
        n = int(round(phase["seconds"] * phase["rate"]))
        commands = []
        late = 0
        self.begin()
        t0 = time.monotonic()
        for k in range(n):
            deadline = t0 + k * period
            if time.monotonic() > deadline + period:
                late += 1
            self.spin_until(deadline)
            s = self.latest  # read()
            effort = velocity = None
            if law == "sweep":
                effort = phase["amplitude"] * math.sin(math.pi * k * period) + 1e-9 * (k + 1)
            elif law == "pd":
                i = s.name.index("motor_joint")
                effort = phase["kp"] * (phase["setpoint"] - s.position[i]) - phase["kd"] * s.velocity[i]
            elif law == "jtc":
                # JointTrajectoryController on effort: a cubic from the start to
                # start + move in `duration` s (zero end rates), PID on the errors.
                i = s.name.index("motor_joint")
                if k == 0:
                    start = s.position[i]
                tau = min(k * period / phase["duration"], 1.0)
                ref = start + phase["move"] * (3 * tau**2 - 2 * tau**3)
                ref_rate = phase["move"] * (6 * tau - 6 * tau**2) / phase["duration"]
                effort = phase["p"] * (ref - s.position[i]) + phase["d"] * (ref_rate - s.velocity[i])
            elif law == "velocity":
                velocity = phase["velocity"]
            else:
                peerlib.fail(f"unknown law {law!r}")
            # The time before the publish: a state carrying this command can arrive (on the
            # executor's thread) before publish() returns.
            sent = time.monotonic()
            self.pub.publish(self.command(effort, velocity))  # write()
            commands.append((sent, effort))
        self.spin_until(time.monotonic() + phase.get("then", 0.1))
        self.report(phase, commands, late)

    def send(self, phase):
        self.begin()
        for fields in phase["messages"]:
            self.pub.publish(peerlib.fill(JointState(), fields))
            self.spin_until(time.monotonic() + phase.get("period", 0.05))
        self.spin_until(time.monotonic() + phase.get("then", 1.2))
        self.report(phase, [], 0)

    def reset(self):
        future = self.reset_client.call_async(Trigger.Request())
        self.wait(future.done, 10.0, "the reset reply")
        if not future.result().success:
            peerlib.fail("reset failed")
        self.latest = None
        self.spin_until(time.monotonic() + 0.2)
        peerlib.emit("reset")


def main(node, args):
    # The states are taken on a thread of their own, as the interface's subscription is
    # served beside the controller_manager's update loop; the loop only reads the latest.
    # The loop must get the interpreter back within a fraction of a cycle, not Python's
    # default 5 ms.
    sys.setswitchinterval(1e-4)
    s = StandIn(node, args)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    s.wait(lambda: s.pub.get_subscription_count() > 0, 30.0, f"a subscriber on {args.command_topic}")
    s.wait(lambda: s.latest is not None, 30.0, f"a state on {args.state_topic}")
    s.wait(s.reset_client.service_is_ready, 30.0, "the reset service")
    s.spin_until(time.monotonic() + 0.3)
    peerlib.emit("ready", names=list(s.latest.name))
    for phase in json.loads(args.phases):
        if phase["law"] == "reset":
            s.reset()
        elif phase["law"] == "send":
            s.send(phase)
        else:
            s.run_law(phase)
    peerlib.emit("done")


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--phases", required=True, help="JSON list of phases (see the module doc)")
    p.add_argument("--command-topic", default="/robot_joint_commands")
    p.add_argument("--state-topic", default="/robot_joint_states")
    p.add_argument("--interfaces", default="effort",
                   help="the motor joint's command interfaces, comma-separated (effort, velocity)")
    args = p.parse_args()
    peerlib.run(main, args, "topic_hardware_stand_in")
