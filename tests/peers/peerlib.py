"""Shared helpers for the rclpy test peers.

Every peer writes one JSON object per line on stdout (``{"event": ..., ...}``), waits on the
ROS graph only with a deadline, and exits on its own after ``--max-seconds`` even when nobody
stops it. Errors are reported as an ``error`` event and a non-zero exit status.
"""

import argparse
import array
import importlib
import json
import math
import os
import signal
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions


def plain(value):
    """Converts a ROS message (or a field value) into JSON-ready Python values.

    Non-finite floats become the strings "NaN", "inf" and "-inf", which JSON cannot carry.
    """
    if hasattr(value, "get_fields_and_field_types"):
        return {name: plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, float):
        if math.isfinite(value):
            return value
        return "NaN" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == "ndarray":
        return [plain(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return plain(value.item())
    return value


def fill(msg, fields):
    """Sets the fields of ``msg`` from a dict (nested dicts fill nested messages).

    The strings "NaN", "inf" and "-inf" become the corresponding floats, also in lists.
    """
    def special(v):
        return isinstance(v, str) and v in ("NaN", "inf", "-inf")

    for name, value in fields.items():
        current = getattr(msg, name)
        if isinstance(value, dict):
            fill(current, value)
            continue
        if isinstance(value, list):
            value = [float(v.replace("NaN", "nan")) if special(v) else v for v in value]
        elif special(value):
            value = float(value.replace("NaN", "nan"))
        elif isinstance(current, float) and isinstance(value, int):
            value = float(value)
        setattr(msg, name, value)
    return msg


def interface(type_name):
    """Imports an interface class from its ROS name, e.g. ``std_msgs/msg/Float64``."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv"):
        raise ValueError(f"interface name must be pkg/msg/Name or pkg/srv/Name, got {type_name!r}")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


def emit(event, **fields):
    """Writes one JSON line on stdout and flushes it."""
    sys.stdout.write(json.dumps({"event": event, **fields}, allow_nan=False) + "\n")
    sys.stdout.flush()


def fail(reason, **fields):
    """Reports an error event and exits with status 2."""
    emit("error", reason=reason, **fields)
    sys.stdout.flush()
    os._exit(2)


def qos(reliability="reliable", durability="volatile", depth=10):
    """A keep-last QoS profile from plain names."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability={
            "reliable": ReliabilityPolicy.RELIABLE,
            "best_effort": ReliabilityPolicy.BEST_EFFORT,
        }[reliability],
        durability={
            "volatile": DurabilityPolicy.VOLATILE,
            "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
        }[durability],
    )


def parser(description):
    """An argument parser with the options every peer shares."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--max-seconds", type=float, default=120.0,
                   help="watchdog: exit with an error after this long, whatever happens")
    p.add_argument("--node-name", default=None, help="this peer's ROS node name")
    return p


def run(main, args, default_name):
    """Starts rclpy, runs ``main(node, args)``, and shuts down cleanly on SIGINT/SIGTERM.

    The watchdog (``--max-seconds``) ends the process even if the test that started it died.
    """

    def on_alarm(_sig, _frame):
        fail(f"watchdog: still running after {args.max_seconds} s")

    def on_term(_sig, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, args.max_seconds)
    signal.signal(signal.SIGTERM, on_term)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(args.node_name or f"{default_name}_{os.getpid()}")
    code = 0
    try:
        main(node, args)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except Exception as e:  # report any failure as an event the test can show
        emit("error", reason=f"{type(e).__name__}: {e}")
        code = 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


def wait_until(node, condition, timeout, what):
    """Spins ``node`` until ``condition()`` holds; fails with ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            fail(f"timed out after {timeout} s waiting for {what}")
        rclpy.spin_once(node, timeout_sec=0.02)


def settle(node, seconds):
    """Spins ``node`` for ``seconds`` (lets discovery and matching finish both ways)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=min(0.02, max(0.0, end - time.monotonic())))


def full_name(namespace, name):
    """Joins a namespace and a relative name into an absolute ROS name."""
    if name.startswith("/"):
        return name
    return "/" + "/".join(p for p in (namespace.strip("/"), name) if p)


def wait_for_node(node, name, namespace, timeout):
    """Waits until the node ``namespace``/``name`` is in the ROS graph."""
    wait_until(node, lambda: (name, namespace) in node.get_node_names_and_namespaces(),
               timeout, f"node {full_name(namespace, name)} in the graph")


def wait_for_subscribers(node, publisher, timeout):
    """Waits until ``publisher`` has at least one matched subscription."""
    wait_until(node, lambda: publisher.get_subscription_count() > 0, timeout,
               f"a subscriber on {publisher.topic_name}")


def wait_for_publishers(node, subscription, timeout):
    """Waits until ``subscription`` has at least one matched publisher."""
    wait_until(node, lambda: subscription.get_publisher_count() > 0, timeout,
               f"a publisher on {subscription.topic_name}")
