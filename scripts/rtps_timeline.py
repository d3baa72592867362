#!/usr/bin/env python3
"""Per-trial timeline of one-shot publishes to the twin, read from a loopback packet capture.

Reads a pcap written by ``tcpdump -i lo -w FILE udp`` (scripts/one_shot_trace writes one) and
decodes the RTPS traffic between the twin (RustDDS, vendor 01.12) and each new Fast DDS
participant that announces a ``torque_cmd`` writer. For every such participant it prints, in
ms from that participant's first SPDP announcement:

  match    Fast DDS's first HEARTBEAT to the twin's SEDP publications reader (it has matched
           the twin's built-in readers, so it has processed the twin's SPDP)
  request  the twin's first ACKNACK asking that SEDP writer for samples
  publish  the first DATA of the torque writer to the twin (dropped by RustDDS when it comes
           before the SEDP data)
  sedp     the SEDP publication DATA that announces the torque writer to the twin
  preack   the twin's first ACKNACK to the torque writer: it has matched the writer (with
           rustdds patch 0003, the pre-emptive one: base 0, empty set)
  ask      the twin's first ACKNACK asking the torque writer for sample 1
  resend   the torque writer's first DATA after that request
  arrival  the publish when the twin had already matched the writer; else the resend when
           the twin asked for one; else the match (preack), at which the twin delivers the
           sample it kept from before the match (rustdds patch 0004)
  latency  arrival - publish

and a summary: how many participants discovered the twin later than 200 ms, how long after
its request for their SEDP samples the twin matched their torque writer, the latencies.
Standard library only. Usage: rtps_timeline.py CAPTURE.pcap [--trials]
"""

import signal
import statistics
import struct
import sys

RUSTDDS = bytes([0x01, 0x12])
FAST_DDS = bytes([0x01, 0x0F])
SPDP_WRITER = bytes.fromhex("000100c2")
SEDP_PUB_WRITER = bytes.fromhex("000003c2")
SEDP_PUB_READER = bytes.fromhex("000003c7")
PID_TOPIC_NAME = 0x0005
PID_ENDPOINT_GUID = 0x005A
PID_SENTINEL = 0x0001
TOPIC = "rt/torque_cmd"


def packets(path):
    """(time s, UDP payload) of every IPv4 UDP packet in a pcap file."""
    data = open(path, "rb").read()
    magic = data[:4]
    if magic in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1"):
        end = "<"
    elif magic in (b"\xa1\xb2\xc3\xd4", b"\xa1\xb2\x3c\x4d"):
        end = ">"
    else:
        raise SystemExit(f"{path}: not a pcap file")
    nano = magic in (b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d")
    link = struct.unpack_from(end + "I", data, 20)[0]
    header = {1: 14, 113: 16, 0: 4}.get(link)
    if header is None:
        raise SystemExit(f"{path}: link type {link} not handled")
    o = 24
    while o + 16 <= len(data):
        sec, frac, incl, _ = struct.unpack_from(end + "IIII", data, o)
        pkt = data[o + 16:o + 16 + incl]
        o += 16 + incl
        ip = pkt[header:]
        if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != 17:
            continue
        udp = ip[(ip[0] & 15) * 4:]
        yield sec + frac * (1e-9 if nano else 1e-6), udp[8:]


def submessages(payload):
    """(source prefix, destination prefix or None, id, flags, body) of an RTPS message."""
    if payload[:4] != b"RTPS" or len(payload) < 20:
        return
    src, dst = payload[8:20], None
    o = 20
    while o + 4 <= len(payload):
        sid, flags = payload[o], payload[o + 1]
        length = struct.unpack_from("<H" if flags & 1 else ">H", payload, o + 2)[0]
        body = payload[o + 4:o + 4 + length] if length else payload[o + 4:]
        if sid == 0x0E:
            dst = body[:12]
        else:
            yield src, dst, sid, flags, body
        if length == 0:
            return
        o += 4 + length


def sn(body, at, le):
    high, low = struct.unpack_from("<iI" if le else ">iI", body, at)
    return (high << 32) | low


def acknack_set(body, le):
    """Sequence numbers an ACKNACK body asks for."""
    base = sn(body, 8, le)
    bits = struct.unpack_from("<I" if le else ">I", body, 16)[0]
    words = struct.unpack_from(("<" if le else ">") + "I" * ((bits + 31) // 32), body, 20)
    return [base + i for i in range(bits) if words[i // 32] >> (31 - i % 32) & 1]


def data_payload(body, flags):
    """Serialized payload of a DATA body (after its inline QoS), or b"" for none."""
    if not flags & 0x04:
        return b""
    le = flags & 1
    at = 4 + struct.unpack_from("<H" if le else ">H", body, 2)[0]
    if flags & 0x02:  # inline QoS: a parameter list ending with a sentinel
        while at + 4 <= len(body):
            pid, ln = struct.unpack_from("<HH" if le else ">HH", body, at)
            at += 4 + ln
            if pid == PID_SENTINEL:
                break
    return body[at:]


def writer_topic(payload):
    """(writer entity id, topic name) of a SEDP publication sample, or None."""
    if len(payload) < 4 or payload[:2] not in (b"\x00\x02", b"\x00\x03"):
        return None
    le = payload[1] == 3
    at, entity, topic = 4, None, None
    while at + 4 <= len(payload):
        pid, ln = struct.unpack_from("<HH" if le else ">HH", payload, at)
        value = payload[at + 4:at + 4 + ln]
        if pid == PID_SENTINEL:
            break
        if pid == PID_ENDPOINT_GUID and ln >= 16:
            entity = value[12:16]
        elif pid == PID_TOPIC_NAME and ln >= 4:
            n = struct.unpack_from("<I" if le else ">I", value, 0)[0]
            topic = value[4:4 + n].rstrip(b"\x00").decode("utf-8", "replace")
        at += 4 + ((ln + 3) & ~3)
    return (entity, topic) if entity and topic else None


def trials(path):
    twin = None
    first_spdp, torque_writer, events = {}, {}, {}
    announced = {}  # (participant, destination prefix) -> first torque writer announcement
    stream = []
    for t, payload in packets(path):
        for src, dst, sid, flags, body in submessages(payload):
            stream.append((t, src, dst, sid, flags, body))
            if src[:2] == RUSTDDS and twin is None:
                twin = src
            if sid == 0x15 and src[:2] == FAST_DDS and body[8:12] == SPDP_WRITER:
                first_spdp.setdefault(src, t)
            if sid == 0x15 and src[:2] == FAST_DDS and body[8:12] == SEDP_PUB_WRITER:
                wt = writer_topic(data_payload(body, flags))
                if wt and wt[1] == TOPIC:
                    torque_writer[src] = wt[0]
                    announced.setdefault((src, dst), t)
    if twin is None:
        raise SystemExit(f"{path}: no RustDDS participant in the capture")
    for p in torque_writer:
        events[p] = {"sedp": announced[(p, twin)]} if (p, twin) in announced else {}
    for t, src, dst, sid, flags, body in stream:
        le = flags & 1
        if src in torque_writer and dst == twin:
            ev, w = events[src], torque_writer[src]
            if sid == 0x07 and body[0:4] == SEDP_PUB_READER:
                ev.setdefault("match", t)
            elif sid == 0x15 and body[8:12] == w and sn(body, 12, le) == 1:
                if "ask" in ev and t > ev["ask"] and ev.get("publish", t) < ev["ask"]:
                    ev.setdefault("resend", t)
                ev.setdefault("publish", t)
        elif src == twin and dst in torque_writer and sid == 0x06:
            ev, w = events[dst], torque_writer[dst]
            asked = acknack_set(body, le)
            if body[4:8] == SEDP_PUB_WRITER and asked:
                ev.setdefault("request", t)
            elif body[4:8] == w:
                ev.setdefault("preack", t)
                if 1 in asked:
                    ev.setdefault("ask", t)
    rows = []
    for p, ev in sorted(events.items(), key=lambda kv: first_spdp.get(kv[0], 0)):
        t0 = first_spdp.get(p)
        if t0 is None:
            continue
        row = {k: (v - t0) * 1e3 for k, v in ev.items()}
        if "publish" in row:
            # Taken directly when the twin had matched the writer before the publish;
            # otherwise it arrives with the resend the twin asked for, or, kept from before
            # the match, at the match.
            if "preack" in row and row["publish"] > row["preack"]:
                row["arrival"] = row["publish"]
            elif "ask" in row:
                row["arrival"] = row.get("resend")
            else:
                row["arrival"] = row.get("preack")
        if row.get("arrival") is not None:
            row["latency"] = row["arrival"] - row["publish"]
        rows.append((p.hex(), row))
    return rows


def spread(values):
    if not values:
        return "none"
    v = sorted(values)
    return f"{v[0]:.1f} / {statistics.median(v):.1f} / {v[-1]:.1f} (n {len(v)})"


def main():
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    rows = trials(sys.argv[1])
    keys = ["match", "request", "publish", "sedp", "preack", "ask", "resend", "arrival",
            "latency"]
    if "--trials" in sys.argv[2:]:
        print("participant               " + " ".join(f"{k:>8}" for k in keys))
        for p, row in rows:
            cells = [f"{row[k]:8.1f}" if row.get(k) is not None else "       -" for k in keys]
            print(p + "  " + " ".join(cells))
    stalled = [r for _, r in rows if r.get("match", 1e9) > 200]
    prompt = [r for _, r in rows if r.get("match", 1e9) <= 200]
    print(f"trials: {len(rows)}; discovery of the twin later than 200 ms: {len(stalled)}")
    print("all in ms, min / median / max")
    print("  match:                    " + spread([r["match"] for _, r in rows if "match" in r]))
    print("  preack - request:         " + spread(
        [r["preack"] - r["request"] for _, r in rows if "preack" in r and "request" in r]))
    print("  resend - ask:             " + spread(
        [r["resend"] - r["ask"] for _, r in rows if "resend" in r and "ask" in r]))
    print(f"  resends asked for:        {sum(1 for _, r in rows if 'ask' in r)}")
    print("  latency, all:             " + spread(
        [r["latency"] for _, r in rows if "latency" in r]))
    print("  latency, prompt discovery: " + spread(
        [r["latency"] for r in prompt if "latency" in r]))
    print("  latency, late discovery:   " + spread(
        [r["latency"] for r in stalled if "latency" in r]))
    print(f"  no arrival seen: {sum(1 for _, r in rows if r.get('arrival') is None)}")


if __name__ == "__main__":
    main()
