"""Reads an MCAP recording of the twin with the `mcap` and `mcap-ros2-support` packages (the
readers ros2 bag's and Foxglove's tools build on) and reports what it holds as one JSON line.

Reported: the header profile, whether the file has its summary (written only when the
recording was finished), and per channel: topic, schema name and encoding, message encoding,
message count, whether log and publish times equal the header stamps and increase, the first
and last stamps, and for joint_states every (stamp, effort[0]) pair.
With ``--mode stream`` the file is read instead as a recording left by a crash is read: by
the ``mcap`` stream reader (``StreamReader``) from the start, record by record, until the
footer or until the data ends or breaks off; reported: how it ended (``end``: ``footer`` or
the reader's exception), the message count per topic with the first and last log times, and
the total. With ``--mode indexed`` the summary is required and the messages are read through
it (``make_reader(...).iter_messages()``, in log-time order); reported: the summary's
statistics (message and chunk counts, per-topic counts) beside the counts read.

No DDS: this only reads a file.
"""

import argparse
import json

from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory


def tally(counts, topic, log_time):
    c = counts.setdefault(topic, {"count": 0, "first_ns": None, "last_ns": None})
    c["count"] += 1
    if c["first_ns"] is None or log_time < c["first_ns"]:
        c["first_ns"] = log_time
    if c["last_ns"] is None or log_time > c["last_ns"]:
        c["last_ns"] = log_time


def stream(path):
    topics, counts, end = {}, {}, "data ended without a footer"
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    tally(counts, topics.get(record.channel_id, str(record.channel_id)),
                          record.log_time)
                elif isinstance(record, Footer):
                    end = "footer"
        except Exception as e:  # noqa: BLE001 - how the reader stops is what is reported
            end = f"{type(e).__name__}: {e}"
    return {"mode": "stream", "end": end, "channels": counts,
            "messages": sum(c["count"] for c in counts.values())}


def indexed(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return {"mode": "indexed", "has_summary": False}
        counts = {}
        for _schema, channel, message in reader.iter_messages():
            tally(counts, channel.topic, message.log_time)
        st = summary.statistics
        return {"mode": "indexed", "has_summary": True, "channels": counts,
                "messages": sum(c["count"] for c in counts.values()),
                "summary_messages": st.message_count, "summary_chunks": st.chunk_count,
                "chunk_indexes": len(summary.chunk_indexes),
                "summary_counts": {summary.channels[k].topic: v
                                   for k, v in st.channel_message_counts.items()}}


def stamp_ns(msg):
    if hasattr(msg, "header"):
        s = msg.header.stamp
    elif hasattr(msg, "clock"):
        s = msg.clock
    else:
        return None
    return s.sec * 1_000_000_000 + s.nanosec


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file")
    p.add_argument("--mode", choices=["decoded", "stream", "indexed"], default="decoded")
    a = p.parse_args()
    if a.mode == "stream":
        print(json.dumps(stream(a.file)))
        return
    if a.mode == "indexed":
        print(json.dumps(indexed(a.file)))
        return
    with open(a.file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        channels = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            c = channels.setdefault(channel.topic, {
                "topic": channel.topic, "schema": schema.name, "schema_encoding": schema.encoding,
                "message_encoding": channel.message_encoding, "count": 0,
                "times_are_stamps": True, "monotonic": True, "first_ns": None, "last_ns": None,
                "definition_has_dependencies": "\nMSG: " in schema.data.decode(),
            })
            c["count"] += 1
            s = stamp_ns(decoded)
            if s != message.log_time or s != message.publish_time:
                c["times_are_stamps"] = False
            if c["last_ns"] is not None and s <= c["last_ns"]:
                c["monotonic"] = False
            if c["first_ns"] is None:
                c["first_ns"] = s
            c["last_ns"] = s
            if channel.topic.endswith("/joint_states"):
                c.setdefault("effort", []).append([s, decoded.effort[0], list(decoded.name)])
            if channel.topic.endswith("/tip_deflection"):
                c["modes"] = len(decoded.modal_coordinates)
            if channel.topic.endswith("/natural_frequencies"):
                c["frequencies_hz"] = list(decoded.frequencies_hz)
                c["hub_speed"] = decoded.hub_speed
                c["boundary"] = decoded.boundary
                c["softening"] = decoded.softening
            if channel.topic == "/diagnostics":
                c["keys"] = [kv.key for kv in decoded.status[0].values]
        print(json.dumps({
            "profile": header.profile,
            "library": header.library,
            "has_summary": summary is not None,
            "summary_channels": sorted(ch.topic for ch in summary.channels.values()) if summary else [],
            "summary_counts": ({summary.channels[k].topic: v for k, v in
                                summary.statistics.channel_message_counts.items()}
                               if summary and summary.statistics else {}),
            "channels": channels,
        }))


if __name__ == "__main__":
    main()
