"""Reads a roep MCAP recording with independent decoders (the `mcap` and `mcap-ros2-support`
packages from PyPI; PNGs with `pypng`) and checks it against expectations.

    read_mcap.py FILE.mcap [EXPECT.json]

EXPECT may hold:
  "png":        a PNG whose pixels the first /camera/image must equal, byte for byte
  "rgb_sha256": the SHA-256 of the first /camera/image's pixel bytes
  "scan_bits":  the first /scan's ranges as IEEE-754 single bit patterns (exact round trip)

Every message on every channel is decoded (CDR by its ros2msg schema, JSON by json.loads).
Prints one JSON object (message counts per topic, the episodes, answers, checks made) and exits
non-zero with the reason when a check fails.
"""

import hashlib
import json
import struct
import sys

import png
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def fail(why):
    print(json.dumps({"error": why}))
    sys.exit(1)


def main():
    path = sys.argv[1]
    expect = {}
    if len(sys.argv) > 2:
        with open(sys.argv[2]) as f:
            expect = json.load(f)
    counts = {}
    checks = []
    episodes, answers, decisions = [], [], []
    first = {}
    last_time = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section: the file was not finished")
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if message.log_time < last_time.get(topic, 0):
                fail(f"{topic}: log times go backwards")
            last_time[topic] = message.log_time
            if channel.message_encoding == "cdr":
                decoded = decode(schema, channel, message)
                if hasattr(decoded, "header"):
                    stamp = decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec
                    if stamp != message.log_time:
                        fail(f"{topic}: header stamp {stamp} is not the log time {message.log_time}")
            elif channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                fail(f"{topic}: unexpected encoding {channel.message_encoding}")
            first.setdefault(topic, decoded)
            if topic == "/roep/episode":
                episodes.append({"event": decoded["event"], "episode": decoded["episode"], "label": decoded.get("label"),
                                 "steps": len(decoded["trace"]["steps"]) if decoded["event"] == "end" else None})
            elif topic == "/roep/answer":
                answers.append(decoded["answer"])
            elif topic == "/roep/decision":
                decisions.append(decoded["action"])
    image = first.get("/camera/image")
    if image is not None:
        if image.encoding != "rgb8" or len(image.data) != image.step * image.height or image.step != 3 * image.width:
            fail(f"/camera/image: {image.encoding} {image.width}x{image.height} step {image.step} with {len(image.data)} bytes")
        pixels = bytes(image.data)
        if "png" in expect:
            w, h, rows, _ = png.Reader(filename=expect["png"]).asRGB8()
            want = b"".join(bytes(r) for r in rows)
            if (w, h) != (image.width, image.height) or want != pixels:
                fail(f"/camera/image differs from {expect['png']}")
            checks.append("image equals the PNG")
        if "rgb_sha256" in expect:
            if hashlib.sha256(pixels).hexdigest() != expect["rgb_sha256"]:
                fail("/camera/image pixels differ from the expected hash")
            checks.append("image bytes exact")
    depth = first.get("/camera/depth")
    if depth is not None:
        if depth.encoding != "16UC1" or len(depth.data) != 2 * depth.width * depth.height:
            fail(f"/camera/depth: {depth.encoding} with {len(depth.data)} bytes")
        # Millimetres, 0 where there is no reading (REP 118): the room is all around, so most
        # pixels hold one, and a table seen from the robot's pose lies metres away, not more.
        readings = sorted(v for v in struct.unpack(f"<{depth.width * depth.height}H", bytes(depth.data)) if v > 0)
        if len(readings) < depth.width * depth.height // 2:
            fail(f"/camera/depth: only {len(readings)} pixels hold a reading")
        median_mm = readings[len(readings) // 2]
        if not 300 <= median_mm <= 20000:
            fail(f"/camera/depth: median {median_mm} mm")
        checks.append("depth decodes")
    info = first.get("/camera/camera_info")
    if info is not None and image is not None:
        k = list(info.k)
        w, h = image.width, image.height
        if (info.width, info.height) != (w, h) or info.header.frame_id != image.header.frame_id:
            fail(f"/camera/camera_info: {info.width}x{info.height} in {info.header.frame_id}, the image {w}x{h} in {image.header.frame_id}")
        if k[0] != k[4] or k[2] != (w - 1) / 2 or k[5] != (h - 1) / 2 or k[8] != 1.0 or list(info.p)[:3] != k[:3]:
            fail(f"/camera/camera_info: K {k}")
        if "focal_px" in expect and abs(k[0] - expect["focal_px"]) > 1e-3:
            fail(f"/camera/camera_info: focal length {k[0]} px, expected {expect['focal_px']}")
        tf_children = {t.child_frame_id for t in first["/tf"].transforms} if "/tf" in first else set()
        if info.header.frame_id not in tf_children:
            fail(f"/camera/camera_info: its frame {info.header.frame_id} is not in /tf ({sorted(tf_children)})")
        checks.append("camera info fits the image")
    scene = first.get("/scene")
    if scene is not None:
        entities = scene.get("entities", [])
        if not entities or entities[0].get("id") != "table" or any(e.get("frame_id") != "odom" for e in entities):
            fail(f"/scene: {[(e.get('id'), e.get('frame_id')) for e in entities]}")
        for e in entities:
            if sum(len(e.get(k, [])) for k in ("cubes", "spheres", "cylinders")) != 1:
                fail(f"/scene: entity {e.get('id')} is not one primitive")
        if "scene_objects" in expect and len(entities) - 1 != expect["scene_objects"]:
            fail(f"/scene: {len(entities) - 1} objects, expected {expect['scene_objects']}")
        checks.append("scene drawn")
    if "scan_bits" in expect:
        scan = first.get("/scan")
        if scan is None:
            fail("no /scan message")
        bits = list(struct.unpack(f"<{len(scan.ranges)}I", struct.pack(f"<{len(scan.ranges)}f", *scan.ranges)))
        if bits != expect["scan_bits"]:
            fail(f"/scan ranges differ: {bits[:8]} vs {expect['scan_bits'][:8]}")
        checks.append("scan ranges exact")
    tf = first.get("/tf")
    if tf is not None and not tf.transforms:
        fail("/tf holds no transform")
    print(json.dumps({"counts": counts, "episodes": episodes, "answers": answers, "decisions": decisions, "checks": checks}))


DECODERS = {}


def decode(schema, channel, message):
    """Decodes a CDR message by its schema, one decoder per schema."""
    if schema.id not in DECODERS:
        decoder = DecoderFactory().decoder_for(channel.message_encoding, schema)
        if decoder is None:
            fail(f"{channel.topic}: no decoder for schema {schema.name} ({schema.encoding})")
        DECODERS[schema.id] = decoder
    return DECODERS[schema.id](message.data)

if __name__ == "__main__":
    main()
