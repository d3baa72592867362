"""Checks that the sff_twin_msgs types import and survive CDR serialisation unchanged.

Fills every field of every message, request and response with a distinctive value,
serialises with the Fast DDS type support and deserialises again; emits one ``roundtrip``
event per type with the plain field values before and after, and the constants.
"""

import rclpy.serialization

import peerlib

HEADER = {"stamp": {"sec": 12, "nanosec": 345678901}, "frame_id": "link"}

SAMPLES = {
    "sff_twin_msgs/msg/TipDeflection": {
        "header": HEADER, "deflection": -0.0123, "deflection_rate": 0.25, "slope": 1e-3,
        "position": {"x": 0.9, "y": -0.1, "z": 0.0}, "modal_coordinates": [1e-4, -2e-5, 3.5e-6],
    },
    "sff_twin_msgs/msg/NaturalFrequencies": {
        "header": HEADER, "hub_speed": 3.5, "boundary": 2, "softening": True, "stable": True,
        "frequencies_hz": [2.25, 14.1, 39.5],
    },
    "sff_twin_msgs/srv/GetNaturalFrequencies_Request": {
        "hub_speed": 7.25, "use_current_speed": True, "boundary": 1, "centrifugal_model": 2,
        "num_modes": 4,
    },
    "sff_twin_msgs/srv/GetNaturalFrequencies_Response": {
        "success": True, "message": "ok", "hub_speed": 7.25, "stable": False,
        "frequencies_hz": [3.0, 17.0], "nonrotating_frequencies_hz": [2.0, 16.0],
        "model": "stiffening+softening",
    },
    "sff_twin_msgs/srv/SetTorque_Request": {"torque": -0.75, "duration": 0.2},
    "sff_twin_msgs/srv/SetTorque_Response": {"success": False, "message": "torque is NaN"},
    "sff_twin_msgs/srv/Step_Request": {"steps": 4000000000},
    "sff_twin_msgs/srv/Step_Response": {"success": True, "message": "", "sim_time": 1.5},
}


def resolve(name):
    pkg, kind, rest = name.split("/")
    if kind == "srv":
        srv, part = rest.rsplit("_", 1)
        return getattr(peerlib.interface(f"{pkg}/srv/{srv}"), part)
    return peerlib.interface(name)


def main(node, args):
    del node, args
    for name, fields in SAMPLES.items():
        cls = resolve(name)
        msg = peerlib.fill(cls(), fields)
        wire = rclpy.serialization.serialize_message(msg)
        back = rclpy.serialization.deserialize_message(wire, cls)
        peerlib.emit("roundtrip", type=name, sent=peerlib.plain(msg), received=peerlib.plain(back),
                     fields=list(cls.get_fields_and_field_types().items()), cdr_bytes=len(wire))
    srv = peerlib.interface("sff_twin_msgs/srv/GetNaturalFrequencies").Request
    peerlib.emit("constants", values={n: getattr(srv, n) for n in (
        "BOUNDARY_FREE_MOTOR", "BOUNDARY_LOCKED_MOTOR", "BOUNDARY_LOCKED_HUB",
        "MODEL_CONFIGURED", "MODEL_STIFFENING", "MODEL_STIFFENING_SOFTENING")})
    peerlib.emit("done")


if __name__ == "__main__":
    peerlib.run(main, peerlib.parser(__doc__).parse_args(), "types_roundtrip")
