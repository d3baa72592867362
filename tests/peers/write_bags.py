"""Writes one arm record as the bags other tools write, with writers that are not the twin's:
the ``rosbags`` library (rosbag2 directories in both storages, as ``ros2 bag record`` lays
them out) and the ``mcap`` + ``mcap-ros2-support`` writer with its defaults.

Input (``SAMPLES.json``): ``t_ns`` (the stamps), ``motor``, ``hub`` (joint positions),
``motor_v``, ``hub_v`` (joint velocities) and ``torque`` (the motor torque), one value per
stamp. Every bag holds ``/joint_states`` (``sensor_msgs/msg/JointState``: joints
``motor_joint`` and ``hub_joint``, the torque as ``effort[0]``, stamped ``t_ns``) and
``/torque_cmd`` (``std_msgs/msg/Float64``, the torque, logged at ``t_ns``); each message is
logged at its stamp.

Written into OUT_DIR:

- ``mcap_default.mcap``: ``mcap_ros2.writer.Writer`` with its defaults (zstd chunks of 1 MiB);
- ``mcap_lz4.mcap``: the same writer with lz4 chunks;
- ``rosbags_mcap/``: ``rosbags.rosbag2.Writer``, MCAP storage (uncompressed chunks);
- ``rosbags_mcap_zstd/``: the same with storage compression (zstd chunks, what
  ``ros2 bag record`` writes by default on Jazzy and Kilted);
- ``rosbags_sqlite3/``: sqlite3 storage (Humble's default);
- ``rosbags_file_zstd/``, ``rosbags_file_zstd_sqlite3/``: MCAP and sqlite3 storage, the file
  compressed by the bag (``--compression-mode file``); ``rosbags_message_zstd/``: sqlite3
  storage, each message compressed (``message``);
- ``rosbags_split/``: MCAP storage split in two files at the middle (each half written by
  ``rosbags``, the second file moved beside the first and the metadata listing both, as a
  split recording has it);
- ``wrong_type.mcap``: ``/joint_states`` declared as ``std_msgs/msg/Float64`` (the torque);
- ``no_joint_states/``: sqlite3 storage with ``/torque_cmd`` alone.

Prints one JSON line: per bag, its files and, for MCAP files, the compression of each chunk.
No DDS: this only writes files.
"""

import argparse
import json
import pathlib

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as McapRos2Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

# The definitions as rosbag2 stores them: the type, then each dependency after a separator.
SEP = "=" * 80
JOINT_STATE_DEF = f"""std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
FLOAT64_DEF = "float64 data\n"
NAMES = ["motor_joint", "hub_joint"]


def samples(path):
    d = json.loads(pathlib.Path(path).read_text())
    n = len(d["t_ns"])
    for k in range(n):
        yield (
            int(d["t_ns"][k]),
            [d["motor"][k], d["hub"][k]],
            [d["motor_v"][k], d["hub_v"][k]],
            d["torque"][k],
        )


def write_mcap(path, rows, compression=None, wrong_type=False):
    with open(path, "wb") as f:
        w = McapRos2Writer(f) if compression is None else McapRos2Writer(f, compression=compression)
        js = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
        fl = w.register_msgdef("std_msgs/msg/Float64", FLOAT64_DEF)
        for t, pos, vel, tau in rows:
            stamp = {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}
            if wrong_type:
                w.write_message("/joint_states", fl, {"data": tau}, log_time=t, publish_time=t)
            else:
                w.write_message(
                    "/joint_states",
                    js,
                    {
                        "header": {"stamp": stamp, "frame_id": ""},
                        "name": NAMES,
                        "position": pos,
                        "velocity": vel,
                        "effort": [tau, 0.0],
                    },
                    log_time=t,
                    publish_time=t,
                )
            w.write_message("/torque_cmd", fl, {"data": tau}, log_time=t, publish_time=t)
        w.finish()


def write_rosbags(path, rows, plugin, compression=None, joint_states=True):
    store = get_typestore(Stores.ROS2_KILTED)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Float64 = store.types["std_msgs/msg/Float64"]
    w = RosbagsWriter(path, version=9, storage_plugin=plugin)
    if compression is not None:
        w.set_compression(compression, CompressionFormat.ZSTD)
    with w:
        js = w.add_connection("/joint_states", JointState.__msgtype__, typestore=store)
        tc = w.add_connection("/torque_cmd", Float64.__msgtype__, typestore=store)
        for t, pos, vel, tau in rows:
            if joint_states:
                msg = JointState(
                    header=Header(
                        stamp=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000),
                        frame_id="",
                    ),
                    name=NAMES,
                    position=np.array(pos, dtype=np.float64),
                    velocity=np.array(vel, dtype=np.float64),
                    effort=np.array([tau, 0.0], dtype=np.float64),
                )
                w.write(js, t, store.serialize_cdr(msg, JointState.__msgtype__))
            w.write(tc, t, store.serialize_cdr(Float64(data=tau), Float64.__msgtype__))


def write_split(path, rows):
    """Two rosbags bags of the two halves, merged into one split bag."""
    half = len(rows) // 2
    first, second = path.with_name(path.name + "_a"), path.with_name(path.name + "_b")
    write_rosbags(first, rows[:half], StoragePlugin.MCAP)
    write_rosbags(second, rows[half:], StoragePlugin.MCAP)
    meta_a = yaml.safe_load((first / "metadata.yaml").read_text())
    meta_b = yaml.safe_load((second / "metadata.yaml").read_text())
    a, b = meta_a["rosbag2_bagfile_information"], meta_b["rosbag2_bagfile_information"]
    name_b = f"{path.name}_1.mcap"
    (second / b["relative_file_paths"][0]).rename(first / name_b)
    name_a = f"{path.name}_0.mcap"
    (first / a["relative_file_paths"][0]).rename(first / name_a)
    a["relative_file_paths"] = [name_a, name_b]
    b["files"][0]["path"] = name_b
    a["files"][0]["path"] = name_a
    a["files"] += b["files"]
    a["message_count"] += b["message_count"]
    counts_b = {t["topic_metadata"]["name"]: t["message_count"] for t in b["topics_with_message_count"]}
    for t in a["topics_with_message_count"]:
        t["message_count"] += counts_b[t["topic_metadata"]["name"]]
    (first / "metadata.yaml").write_text(yaml.safe_dump(meta_a))
    (second / "metadata.yaml").unlink()
    second.rmdir()
    first.rename(path)


def describe(path):
    files = sorted(p for p in path.iterdir() if p.name != "metadata.yaml") if path.is_dir() else [path]
    out = []
    for f in files:
        entry = {"file": f.name, "bytes": f.stat().st_size}
        if f.suffix == ".mcap":
            with open(f, "rb") as fh:
                summary = make_reader(fh).get_summary()
                entry["chunks"] = sorted({c.compression or "none" for c in summary.chunk_indexes})
                entry["library"] = make_reader(open(f, "rb")).get_header().library
        out.append(entry)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("samples")
    ap.add_argument("out_dir")
    args = ap.parse_args()
    rows = list(samples(args.samples))
    out = pathlib.Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bags = {
        "mcap_default.mcap": lambda p: write_mcap(p, rows),
        "mcap_lz4.mcap": lambda p: write_mcap(p, rows, compression=CompressionType.LZ4),
        "rosbags_mcap": lambda p: write_rosbags(p, rows, StoragePlugin.MCAP),
        "rosbags_mcap_zstd": lambda p: write_rosbags(
            p, rows, StoragePlugin.MCAP, compression=CompressionMode.STORAGE
        ),
        "rosbags_sqlite3": lambda p: write_rosbags(p, rows, StoragePlugin.SQLITE3),
        "rosbags_file_zstd": lambda p: write_rosbags(
            p, rows, StoragePlugin.MCAP, compression=CompressionMode.FILE
        ),
        "rosbags_file_zstd_sqlite3": lambda p: write_rosbags(
            p, rows, StoragePlugin.SQLITE3, compression=CompressionMode.FILE
        ),
        "rosbags_message_zstd": lambda p: write_rosbags(
            p, rows, StoragePlugin.SQLITE3, compression=CompressionMode.MESSAGE
        ),
        "rosbags_split": lambda p: write_split(p, rows),
        "wrong_type.mcap": lambda p: write_mcap(p, rows, wrong_type=True),
        "no_joint_states": lambda p: write_rosbags(
            p, rows, StoragePlugin.SQLITE3, joint_states=False
        ),
    }
    report = {}
    for name, write in bags.items():
        path = out / name
        write(path)
        report[name] = describe(path)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
