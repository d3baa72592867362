"""Small helpers shared by the rclpy examples: plain rclpy, nothing the twin does not publish.

- ``common_parser``: the options every example takes (``--namespace``, ``--timeout``, ``--json``);
- ``Twin``: clients of the twin's services, subscriptions to ``joint_states`` and
  ``tip_deflection``, and lock-step driving: pause the twin, hold a torque with
  ``set_torque``, advance an exact number of physics steps with ``step`` and read the state
  the twin published for the instant reached. Lock-step runs are deterministic: the same
  commands give the same numbers whatever the machine's load.

Every example runs against a node already running in the same ROS domain, e.g.
``sff_twin run -p command.timeout_s:=0.0`` in one shell and ``python3 examples/<name>.py`` in
another (both with the same ``ROS_DOMAIN_ID``; on a machine where DDS must stay off the
network, both inside one ``unshare -n`` namespace).
"""

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from sff_twin_msgs.msg import TipDeflection
from sff_twin_msgs.srv import GetNaturalFrequencies, SetTorque, Step


def common_parser(description):
    """An argument parser with the options every example shares."""
    p = argparse.ArgumentParser(description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--namespace", default="/",
                   help="the twin's namespace (default /), as given to sff_twin --namespace")
    p.add_argument("--node", default="sff_twin",
                   help="the twin's node name (default sff_twin), for its parameters")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the twin's services and topics (default 30)")
    p.add_argument("--json", action="store_true",
                   help="print the results as one JSON line instead of text")
    return p


def name(namespace, base):
    """The absolute name of ``base`` in ``namespace``."""
    ns = namespace.strip("/")
    return f"/{ns}/{base}" if ns else f"/{base}"


def reliable(depth=100):
    """The QoS of the twin's state topics: reliable, volatile, keep-last."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def stamp_s(msg):
    """A message's header stamp in seconds."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def emit(args, text, **values):
    """Prints ``values`` as one JSON line with ``--json``, else ``text``."""
    if args.json:
        print(json.dumps(values, allow_nan=False), flush=True)
    else:
        print(text, flush=True)


@dataclass
class State:
    """The twin's state at one instant (SI units; angles in rad, the tip in m)."""
    t: float
    motor_angle: float
    hub_angle: float
    motor_rate: float
    hub_rate: float
    torque: float
    spring_torque: float
    tip_deflection: float
    tip_rate: float


class TwinError(RuntimeError):
    """The twin refused a request or did not answer in time."""


class Twin:
    """Clients of one twin and the latest state it published."""

    def __init__(self, node, namespace="/", node_name="sff_twin", timeout=30.0):
        self.node = node
        self.ns = namespace
        self.timeout = timeout
        self.joint_states = []
        self.tips = []
        self.keep_history = False
        self._latest_js = None
        self._latest_tip = None
        node.create_subscription(JointState, name(namespace, "joint_states"),
                                 self._on_js, reliable())
        node.create_subscription(TipDeflection, name(namespace, "tip_deflection"),
                                 self._on_tip, reliable())
        self.c_pause = node.create_client(SetBool, name(namespace, "pause"))
        self.c_step = node.create_client(Step, name(namespace, "step"))
        self.c_torque = node.create_client(SetTorque, name(namespace, "set_torque"))
        self.c_reset = node.create_client(Trigger, name(namespace, "reset"))
        self.c_freq = node.create_client(GetNaturalFrequencies,
                                         name(namespace, "get_natural_frequencies"))
        self.c_params = node.create_client(GetParameters,
                                           name(namespace, f"{node_name}/get_parameters"))

    def _on_js(self, msg):
        self._latest_js = msg
        if self.keep_history:
            self.joint_states.append(msg)

    def _on_tip(self, msg):
        self._latest_tip = msg
        if self.keep_history:
            self.tips.append(msg)

    def spin_until(self, condition, what, timeout=None):
        """Processes callbacks until ``condition()`` holds; ``TwinError`` after the timeout."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not condition():
            if time.monotonic() > deadline:
                raise TwinError(f"timed out waiting for {what}")
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def wait_ready(self):
        """Waits for the services and for a first state message."""
        for c in (self.c_pause, self.c_step, self.c_torque, self.c_reset, self.c_freq):
            if not c.wait_for_service(timeout_sec=self.timeout):
                raise TwinError(f"service {c.srv_name} not available after {self.timeout} s "
                                "(is the twin running in this ROS domain and namespace?)")
        self.spin_until(lambda: self._latest_js is not None and self._latest_tip is not None,
                        "joint_states and tip_deflection")

    def call(self, client, request):
        """One service call; the response, or ``TwinError`` after the timeout."""
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.timeout)
        if not future.done() or future.result() is None:
            raise TwinError(f"no answer from {client.srv_name} after {self.timeout} s")
        return future.result()

    def parameter(self, param, default=None):
        """The value of one of the twin's parameters (double, integer, bool or string)."""
        if not self.c_params.wait_for_service(timeout_sec=self.timeout):
            if default is not None:
                return default
            raise TwinError(f"{self.c_params.srv_name} not available")
        v = self.call(self.c_params, GetParameters.Request(names=[param])).values[0]
        return {1: v.bool_value, 2: v.integer_value, 3: v.double_value,
                4: v.string_value}.get(v.type, default)

    def frequencies(self, hub_speed=0.0, use_current_speed=False, boundary=0,
                    centrifugal_model=0, num_modes=0):
        """The ``get_natural_frequencies`` answer; ``TwinError`` when it fails."""
        r = self.call(self.c_freq, GetNaturalFrequencies.Request(
            hub_speed=float(hub_speed), use_current_speed=use_current_speed,
            boundary=boundary, centrifugal_model=centrifugal_model, num_modes=num_modes))
        if not r.success:
            raise TwinError(f"get_natural_frequencies: {r.message}")
        return r

    def pause(self, on=True):
        r = self.call(self.c_pause, SetBool.Request(data=on))
        if not r.success:
            raise TwinError(f"pause: {r.message}")

    def reset(self):
        r = self.call(self.c_reset, Trigger.Request())
        if not r.success:
            raise TwinError(f"reset: {r.message}")

    def set_torque(self, torque, duration=0.0):
        """Holds ``torque`` [N·m] for ``duration`` s of simulation time (0: until the next)."""
        r = self.call(self.c_torque, SetTorque.Request(torque=float(torque),
                                                       duration=float(duration)))
        if not r.success:
            raise TwinError(f"set_torque: {r.message}")

    def advance(self, steps):
        """While paused: ``steps`` physics steps, then the state published at the new time."""
        r = self.call(self.c_step, Step.Request(steps=int(steps)))
        if not r.success:
            raise TwinError(f"step: {r.message}")
        t = r.sim_time

        def at(m):
            return m is not None and abs(stamp_s(m) - t) < 5e-7

        self.spin_until(lambda: at(self._latest_js) and at(self._latest_tip),
                        f"the state at t = {t} s")
        return self.state()

    def state(self):
        """The latest state received."""
        js, tip = self._latest_js, self._latest_tip
        return State(t=stamp_s(js), motor_angle=js.position[0], hub_angle=js.position[1],
                     motor_rate=js.velocity[0], hub_rate=js.velocity[1], torque=js.effort[0],
                     spring_torque=js.effort[1], tip_deflection=tip.deflection,
                     tip_rate=tip.deflection_rate)

    def physics_step(self):
        """The physics step h [s] (from ``sim.physics_rate_hz``)."""
        return 1.0 / float(self.parameter("sim.physics_rate_hz", 1000.0))


def run(main, args, node_name):
    """Starts rclpy, runs ``main(node, args)``, exits 1 with the reason on a ``TwinError``."""
    rclpy.init()
    node = rclpy.create_node(node_name)
    code = 0
    try:
        main(node, args)
    except TwinError as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        code = 1
    except KeyboardInterrupt:
        code = 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


def finite(x):
    """``x`` when finite, else ``None`` (JSON cannot carry NaN)."""
    return x if isinstance(x, float) and math.isfinite(x) else None
