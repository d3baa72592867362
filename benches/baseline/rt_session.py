"""One real-time measurement session, run INSIDE a loopback-only network namespace
(``scripts/bench`` starts it with ``unshare -n``; it refuses to run where any interface but
``lo`` exists).

Starts ``tcpdump -i lo`` (UDP), then the twin under test (``ours``: the ``sff_twin`` node at a
1 kHz publish rate; ``rclpy``: ``twin_rclpy.py``), then ``probe.py``; samples the twin's CPU time
and RSS from ``/proc`` once a second; finally parses the capture: RTPS DATA submessages of the
``joint_states`` writer (recognised by the joint names in its payload), one time per sequence
number, and their period jitter ``|Δt − 1 ms|``. Prints one JSON object.
"""

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TICK = os.sysconf("SC_CLK_TCK")


def only_loopback():
    """Whether this network namespace has no interface but ``lo`` (``ip`` asks the kernel
    through netlink; ``/sys/class/net`` may still show the parent namespace's sysfs)."""
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True)
    names = [line.split(":")[1].strip().split("@")[0] for line in links.stdout.splitlines()]
    return names == ["lo"]


def proc_sample(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / TICK
    rss = None
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1]) * 1024
    return time.monotonic(), cpu, rss


def pcts(values):
    if len(values) == 0:
        return None
    v = np.asarray(values)
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "n": int(len(v))}


def rtps_data(path, marker=b"motor_joint"):
    """Capture time of each joint_states sample: {writer GUID: {sn: first time}}."""
    with open(path, "rb") as f:
        buf = f.read()
    magic = struct.unpack("<I", buf[:4])[0]
    endian = "<" if magic in (0xA1B2C3D4, 0xA1B23C4D) else ">"
    nano = magic in (0xA1B23C4D, 0x4D3CB2A1)
    linktype = struct.unpack(endian + "I", buf[20:24])[0]
    link_hdr = {1: 14, 113: 16, 0: 4}.get(linktype, 14)
    off = 24
    writers = {}
    while off + 16 <= len(buf):
        sec, frac, incl, _orig = struct.unpack(endian + "IIII", buf[off : off + 16])
        pkt = buf[off + 16 : off + 16 + incl]
        off += 16 + incl
        t = sec + frac * (1e-9 if nano else 1e-6)
        ip = pkt[link_hdr:]
        if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != 17:
            continue
        rtps = ip[(ip[0] & 15) * 4 + 8 :]
        if rtps[:4] != b"RTPS":
            continue
        prefix = rtps[8:20]
        p = 20
        while p + 4 <= len(rtps):
            sid, flags = rtps[p], rtps[p + 1]
            e = "<" if flags & 1 else ">"
            length = struct.unpack(e + "H", rtps[p + 2 : p + 4])[0]
            body = rtps[p + 4 : p + 4 + length] if length else rtps[p + 4 :]
            if sid == 0x15 and len(body) >= 20 and marker in body:
                writer = (prefix + body[8:12]).hex()
                hi, lo = struct.unpack(e + "iI", body[12:20])
                sn = (hi << 32) | lo
                writers.setdefault(writer, {}).setdefault(sn, t)
            if length == 0:
                break
            p += 4 + length
    return writers


def wire_jitter(path):
    writers = rtps_data(path)
    if not writers:
        return None
    w = max(writers.values(), key=len)
    times = np.array([w[sn] for sn in sorted(w)])
    gaps = np.diff(times)
    out = pcts(np.abs(gaps - 1e-3))
    out["rate_hz"] = float((len(times) - 1) / (times[-1] - times[0]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("which", choices=["ours", "rclpy"])
    ap.add_argument("--binary", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--pcap", required=True)
    a = ap.parse_args()
    if not only_loopback():
        sys.exit("rt_session: refusing to run DDS outside a loopback-only network namespace")
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    env = dict(os.environ)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"  # rclpy to rclpy would use shared memory
    tcpdump = subprocess.Popen(["tcpdump", "-i", "lo", "-U", "-s", "2048", "-w", a.pcap, "udp"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    if a.which == "ours":
        cmd = [a.binary, "run", "-p", "sim.publish_rate_hz:=1000.0"]
    else:
        cmd = [a.python, os.path.join(HERE, "twin_rclpy.py"), a.model]
    twin = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    probe_cmd = [a.python, os.path.join(HERE, "probe.py"), "--duration", str(a.duration),
                 "--calls", str(a.calls)]
    if a.which == "rclpy":
        probe_cmd.append("--no-service")
    t_start = time.monotonic()
    probe = subprocess.Popen(probe_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # The same stream at the twin's own real-time Rust subscriber (`sff_twin hz`), over a
    # window inside the probe's, with the machine's stalls measured beside it.
    hz = subprocess.Popen([a.binary, "hz", "--json", "--nominal-hz", "1000",
                           "--duration", str(max(1.0, a.duration - 4.0)), "--warmup", "3",
                           "--match-timeout", "30"],
                          env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    samples = []
    while probe.poll() is None:
        try:
            samples.append(proc_sample(twin.pid))
        except (FileNotFoundError, ProcessLookupError):
            break
        time.sleep(1.0)
    out, err = probe.communicate(timeout=120)
    hz_out, hz_err = hz.communicate(timeout=60)
    os.killpg(twin.pid, signal.SIGINT)
    try:
        _, twin_err = twin.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(twin.pid, signal.SIGKILL)
        _, twin_err = twin.communicate()
    time.sleep(0.5)
    tcpdump.send_signal(signal.SIGTERM)
    tcpdump.wait(timeout=10)
    if probe.returncode != 0:
        sys.exit(f"probe failed: {err.decode()[-2000:]}\ntwin: {twin_err.decode()[-2000:]}")
    result = json.loads(out.decode().strip().splitlines()[-1])
    # CPU share and RSS over the probe's recording window (from 5 s in to the end of it).
    win = [s for s in samples if t_start + 5 <= s[0] <= t_start + 3 + a.duration]
    if len(win) >= 2:
        result["cpu_share"] = (win[-1][1] - win[0][1]) / (win[-1][0] - win[0][0])
    rss = [s[2] for s in samples if s[2] is not None and s[0] >= t_start + 5]
    if rss:
        result["rss_bytes"] = {"start": rss[0], "end": rss[-1], "max": max(rss)}
    result["wire_jitter_s"] = wire_jitter(a.pcap)
    if hz.returncode == 0:
        report = json.loads(hz_out.decode().strip().splitlines()[-1])
        gaps = report.pop("long_gaps")
        report["long_gaps"] = len(gaps)
        result["rust_subscriber"] = report
    else:
        result["rust_subscriber_error"] = hz_err.decode()[-500:]
    result["which"] = a.which
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
