"""MCAP interop with the reference Python clients (PyPI `mcap` + `mcap-ros2-support`).

    python3 mcap_interop.py write OUT.mcap
        Writes sensor_msgs/msg/Image frames with mcap_ros2's writer: topic /camera/image_raw,
        N_FRAMES mono8 frames and /camera/color/image_raw rgb8 and bgr8 frames, pixels from
        pattern() below, log times k * 33 ms.

    python3 mcap_interop.py read FILE EXPECTED.json
        Reads FILE (written by vservo) with mcap's reader and mcap_ros2's decoder and checks it
        against EXPECTED.json: {"topics": {topic: {"schema", "schema_encoding",
        "message_encoding", "count"}}, "image": {"topic", "index", "width", "height",
        "encoding", "data_hex"}}. Prints "ok" and exits 0, or prints what differs and exits 1.
"""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

SEP = "=" * 80 + "\n"
IMAGE_MSGDEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
    + SEP
    + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + SEP
    + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
N_FRAMES = 5
W, H = 8, 6


def pattern(k, x, y, c):
    """Pixel value of frame k at (x, y), channel c (the Rust test computes the same)."""
    return (x * 3 + y * 7 + k * 11 + c * 50) % 256


def image_msg(k, encoding, channels, order):
    data = bytearray()
    for y in range(H):
        for x in range(W):
            for c in order:
                data.append(pattern(k, x, y, c))
    stamp_ns = k * 33_000_000
    return {
        "header": {
            "stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
            "frame_id": "camera",
        },
        "height": H,
        "width": W,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": W * channels,
        "data": bytes(data),
    }


def write(path):
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSGDEF)
        for k in range(N_FRAMES):
            t = k * 33_000_000
            w.write_message("/camera/image_raw", schema, image_msg(k, "mono8", 1, [0]), t, t, k)
            w.write_message(
                "/camera/color/image_raw", schema, image_msg(k, "rgb8", 3, [0, 1, 2]), t, t, k
            )
            w.write_message(
                "/camera/bgr/image_raw", schema, image_msg(k, "bgr8", 3, [2, 1, 0]), t, t, k
            )
        w.finish()
    print("ok")


def read(path, expected_path):
    with open(expected_path) as f:
        expected = json.load(f)
    problems = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            print("no summary")
            return 1
        schemas = summary.schemas
        counts = summary.statistics.channel_message_counts
        by_topic = {c.topic: c for c in summary.channels.values()}
        for topic, want in expected["topics"].items():
            ch = by_topic.get(topic)
            if ch is None:
                problems.append(f"no channel {topic}")
                continue
            s = schemas[ch.schema_id]
            got = {
                "schema": s.name,
                "schema_encoding": s.encoding,
                "message_encoding": ch.message_encoding,
                "count": counts.get(ch.id, 0),
            }
            if got != want:
                problems.append(f"{topic}: expected {want}, found {got}")
        img = expected["image"]
        found = None
        for i, (_schema, _channel, _message, msg) in enumerate(
            reader.iter_decoded_messages(topics=[img["topic"]])
        ):
            if i == img["index"]:
                found = msg
                break
        if found is None:
            problems.append(f"no message {img['index']} on {img['topic']}")
        else:
            got = (found.width, found.height, found.encoding, bytes(found.data).hex())
            want = (img["width"], img["height"], img["encoding"], img["data_hex"])
            if got[:3] != want[:3]:
                problems.append(f"image header: expected {want[:3]}, found {got[:3]}")
            if got[3] != want[3]:
                problems.append("image pixels differ")
    if problems:
        print("; ".join(problems))
        return 1
    print("ok")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "write":
        write(sys.argv[2])
        sys.exit(0)
    if len(sys.argv) == 4 and sys.argv[1] == "read":
        sys.exit(read(sys.argv[2], sys.argv[3]))
    print(__doc__)
    sys.exit(2)
