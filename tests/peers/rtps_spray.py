"""Sends malformed RTPS datagrams to one process's DDS ports, on loopback only.

Datagrams come from corpus files in the reproducer format (repeated to the end of the file,
little-endian: ``u16`` port offset, ``u32`` length, ``length`` bytes of UDP payload; the port
offset is the destination port minus ``250 * ROS_DOMAIN_ID``):

- ``--replay FILE``: every datagram of FILE, in order, unchanged, to the port it names
  (``offset + 250 * ROS_DOMAIN_ID``), as the reproducer's README prescribes;
- ``--corpus FILE... --seed S --count N``: N datagrams made from the corpus by a seeded
  mutator (bit flips, interesting integers over length, count and sequence-number fields,
  truncation, splices, duplicated submessages, random tails) and, for one datagram in five,
  from nothing (a valid RTPS header with random submessages, or random bytes).

Mutated datagrams go to the UDP ports that process ``--pid`` has open (read from ``/proc``): one
meant for a participant's unicast port goes to the process's own port of that kind (discovery
or user traffic), one meant for a port the OS chose to any of its ports. Everything goes to
127.0.0.1; with ``--multicast`` (only inside a loopback-only network namespace, where lo is the
only interface) replayed datagrams and mutated ones for the multicast ports also go to the
default SPDP group 239.255.0.1, sent out of lo. Nothing is sent to any other address. Emits ``targets``
with the ports, then ``sent`` with the count, bytes and send errors, and exits 0.
"""

import argparse
import json
import os
import random
import socket
import struct
import sys
import time

PORT_BASE = 7400
DOMAIN_GAIN = 250

# Integers that make length, count and sequence-number fields interesting.
INTERESTING_32 = [0, 1, 2, 0x7F, 0x80, 0xFF, 0x100, 0x7FFF, 0x8000, 0xFFFF, 0x10000,
                  0x7FFFFFFF, 0x80000000, 0xFFFFFFFE, 0xFFFFFFFF]
INTERESTING_64 = [0, 1, 0x7FFFFFFF, 0xFFFFFFFF, 0x100000000, 0x7FFFFFFFFFFFFFFF,
                  0x8000000000000000, 0xFFFFFFFFFFFFFFFF, 0xD6000000000]


def emit(event, **fields):
    print(json.dumps({"event": event, **fields}), flush=True)


def read_corpus(path):
    """The (port offset, payload) pairs of one corpus file."""
    data = open(path, "rb").read()
    out, i = [], 0
    while i < len(data):
        if i + 6 > len(data):
            raise SystemExit(f"{path}: truncated record header at byte {i}")
        offset, length = struct.unpack_from("<HI", data, i)
        i += 6
        if i + length > len(data):
            raise SystemExit(f"{path}: record at byte {i - 6} claims {length} bytes, "
                             f"{len(data) - i} left")
        out.append((offset, data[i:i + length]))
        i += length
    return out


def owned_udp_ports(pid):
    """The local UDP ports of the sockets process ``pid`` has open."""
    inodes = set()
    fd_dir = f"/proc/{pid}/fd"
    for fd in os.listdir(fd_dir):
        try:
            link = os.readlink(os.path.join(fd_dir, fd))
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    ports = set()
    for table in ("udp", "udp6"):
        try:
            lines = open(f"/proc/{pid}/net/{table}").read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) > 9 and cols[9] in inodes:
                ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return sorted(ports)


def submessages(payload):
    """(start, end) of each submessage of an RTPS datagram, as far as the lengths hold."""
    spans, i = [], 20
    while i + 4 <= len(payload):
        flags = payload[i + 1]
        fmt = "<H" if flags & 1 else ">H"
        length = struct.unpack_from(fmt, payload, i + 2)[0]
        end = len(payload) if length == 0 else min(len(payload), i + 4 + length)
        spans.append((i, end))
        if end <= i + 4 and length != 0:
            break
        i = end if length else len(payload)
    return spans


class Mutator:
    def __init__(self, corpus, rng):
        self.corpus = corpus
        self.rng = rng

    def pick(self):
        return self.rng.choice(self.corpus)

    def mutate(self, data):
        r = self.rng
        b = bytearray(data)
        for _ in range(r.randint(1, 4)):
            kind = r.randrange(9)
            if not b:
                b = bytearray(r.randbytes(r.randint(1, 64)))
            if kind == 0:  # bit flip
                i = r.randrange(len(b))
                b[i] ^= 1 << r.randrange(8)
            elif kind == 1:  # random byte
                b[r.randrange(len(b))] = r.randrange(256)
            elif kind in (2, 3) and len(b) >= 8:  # interesting 32-bit field, either order
                i = r.randrange(0, len(b) - 3) & ~3
                v = r.choice(INTERESTING_32)
                struct.pack_into("<I" if r.random() < 0.5 else ">I", b, i, v)
            elif kind == 4 and len(b) >= 12:  # interesting 64-bit (sequence number) field
                i = r.randrange(0, len(b) - 7) & ~3
                v = r.choice(INTERESTING_64)
                hi, lo = v >> 32, v & 0xFFFFFFFF
                struct.pack_into("<iI" if r.random() < 0.5 else ">iI", b, i,
                                 hi - (1 << 32) if hi >= 1 << 31 else hi, lo)
            elif kind == 5:  # truncate
                b = b[:r.randrange(len(b) + 1)]
            elif kind == 6:  # splice the tail of another datagram
                other = self.pick()[1]
                b = b[:r.randrange(len(b) + 1)] + other[r.randrange(len(other) + 1):]
            elif kind == 7:  # duplicate or drop a submessage
                spans = submessages(bytes(b))
                if spans:
                    s, e = r.choice(spans)
                    if r.random() < 0.5:
                        b = b[:e] + b[s:e] + b[e:]
                    else:
                        b = b[:s] + b[e:]
            else:  # random tail
                b += r.randbytes(r.randint(1, 128))
        return bytes(b)

    def from_nothing(self):
        r = self.rng
        if r.random() < 0.5:
            return r.randbytes(r.randint(0, 1500))
        head = b"RTPS" + bytes([2, r.choice([1, 3, 4, 5])]) + bytes([r.randrange(256), r.randrange(256)])
        head += r.randbytes(12)
        body = bytearray()
        for _ in range(r.randint(1, 6)):
            kind = r.choice([0x06, 0x07, 0x08, 0x09, 0x0E, 0x12, 0x13, 0x15, 0x16, r.randrange(256)])
            flags = r.randrange(256)
            content = r.randbytes(r.randint(0, 96))
            length = len(content) if r.random() < 0.8 else r.choice(INTERESTING_32) & 0xFFFF
            body += struct.pack("<BBH" if flags & 1 else ">BBH", kind, flags, length) + content
        return head + bytes(body)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pid", type=int, required=True, help="the process whose ports to spray")
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    p.add_argument("--replay", help="a corpus file to send unchanged")
    p.add_argument("--corpus", nargs="*", default=[], help="corpus files to mutate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--count", type=int, default=0, help="mutated datagrams to send")
    p.add_argument("--rate", type=float, default=20000.0, help="datagrams per second")
    p.add_argument("--multicast", action="store_true",
                   help="also send to 239.255.0.1 on lo (loopback-only namespace only)")
    a = p.parse_args()

    ports = owned_udp_ports(a.pid)
    if not ports:
        raise SystemExit(f"process {a.pid} has no UDP socket")
    # A corpus offset is the port minus 250 D; ports 7400 and 7401 + 250 D are the multicast
    # ports (discovery, user), 7410 + 2 i and 7411 + 2 i + 250 D the unicast ports of
    # participant i; any other is a port the OS chose.
    shift = DOMAIN_GAIN * a.domain
    base = PORT_BASE + shift
    unicast = [q for q in ports if 10 <= q - base < DOMAIN_GAIN]
    discovery = [q for q in unicast if (q - base) % 2 == 0] or ports
    user = [q for q in unicast if (q - base) % 2 == 1] or ports
    emit("targets", ports=ports, base=base)

    def port_for(offset, rng):
        k = offset - PORT_BASE
        if k in (0, 1) and base + k in ports:
            return base + k
        if 10 <= k < DOMAIN_GAIN:
            return (discovery if k % 2 == 0 else user)[0]
        return rng.choice(ports)

    rng = random.Random(a.seed)
    datagrams = []
    if a.replay:
        datagrams = [(shift + o, d) for o, d in read_corpus(a.replay)]
    corpus = [rec for f in a.corpus for rec in read_corpus(f)]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if a.multicast:
        # Multicast leaves through lo only.
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    sent = errors = size = 0
    period = 1.0 / a.rate
    start = time.monotonic()

    def send(port, data, group=False):
        nonlocal sent, errors, size
        for addr in ("127.0.0.1", "239.255.0.1") if group and a.multicast else ("127.0.0.1",):
            try:
                sock.sendto(data, (addr, port))
                sent += 1
                size += len(data)
            except OSError:
                errors += 1
        # Paced, so that the count is what the process was offered, not what the socket
        # buffer dropped.
        lag = start + (sent + errors) * period - time.monotonic()
        if lag > 0:
            time.sleep(lag)

    for port, data in datagrams:
        # At high domain ids an offset the OS chose can name no port at all.
        if port <= 65535:
            send(port, data, group=True)
    if a.count:
        if not corpus:
            raise SystemExit("--count needs --corpus")
        m = Mutator(corpus, rng)
        for _ in range(a.count):
            if rng.random() < 0.2:
                data, port = m.from_nothing(), rng.choice(ports)
            else:
                offset, seed = m.pick()
                data, port = m.mutate(seed), port_for(offset, rng)
            send(port, data[:65507], group=port - base in (0, 1))
    emit("sent", datagrams=sent, bytes=size, errors=errors,
         seconds=round(time.monotonic() - start, 3))


if __name__ == "__main__":
    sys.exit(main())
