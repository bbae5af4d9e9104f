#!/usr/bin/env python3
"""Reads a bag written by `rigcal dataset export-bag` independently of rigcal and checks it against the dataset.

    bag_check.py DATASET BAG.mcap CAPTURE_LOG [--calibration calibration.json]

Two readers that share no code with rigcal, nor with each other's decoding:
  * `mcap` + `mcap_ros2` (Foxglove) decode every message from the schema text embedded in the bag, so the
    `ros2msg` definitions and the CDR payloads must agree;
  * `rosbags` (Ternaris) deserialises the same payloads with its own ROS 2 Humble type store, and its
    `generate_msgdef` must give the embedded definitions byte for byte.

Checked against the dataset on disk (PCD, PNG, manifest, labels): the header profile and per-channel encodings,
message counts per topic, topic types, each PointCloud2's field layout, the points of every lidar's first scan
of every frame (float32-exact), every stamp inside its capture-log span, the first image's pixels, and the
/tf_static tree (ground truth, camera optical frames, the `_calibrated` tree). Prints one line per check and
`bag_check: OK` at the end; exits 1 on the first mismatch.
"""

import argparse
import json
import math
import struct
import sys
import zlib
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4",
             ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4"}
ROS_DT = {1: "i1", 2: "u1", 3: "<i2", 4: "<u2", 5: "<i4", 6: "<u4", 7: "<f4", 8: "<f8"}
EXPECTED_FIELDS = ["x", "y", "z", "intensity", "layer", "echo", "beam", "azimuth_deg", "elevation_deg", "range_m"]


def fail(msg):
    print(f"bag_check: FAIL: {msg}")
    sys.exit(1)


def ok(msg):
    print(f"ok: {msg}")


def read_pcd(path):
    data = path.read_bytes()
    header = {}
    off = 0
    while True:
        end = data.index(b"\n", off)
        line = data[off:end].decode()
        off = end + 1
        if line.startswith("#") or not line.strip():
            continue
        key, *vals = line.split()
        header[key] = vals
        if key == "DATA":
            break
    if header["DATA"][0] != "binary":
        fail(f"{path}: expected DATA binary")
    dtype = np.dtype([(n, PCD_TYPES[(t, int(s))]) for n, s, t in
                      zip(header["FIELDS"], header["SIZE"], header["TYPE"])])
    n = int(header["POINTS"][0])
    return np.frombuffer(data, dtype=dtype, count=n, offset=off)


def read_png(path):
    """8-bit, non-interlaced PNG → (width, height, channels, bytes) with the five scanline filters undone."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            assert depth == 8 and interlace == 0, "8-bit non-interlaced only"
            ch = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    raw = zlib.decompress(idat)
    stride = w * ch
    out = bytearray(h * stride)
    prev = bytearray(stride)
    for r in range(h):
        f = raw[r * (stride + 1)]
        line = bytearray(raw[r * (stride + 1) + 1:(r + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - ch] if i >= ch else 0
            b = prev[i]
            c = prev[i - ch] if i >= ch else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 255
        out[r * stride:(r + 1) * stride] = line
        prev = line
    return w, h, ch, bytes(out)


def rot_rpy(rpy_deg):
    r, p, y = (math.radians(v) for v in rpy_deg)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def rot_quat(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def check_edge(tf, parent, child, translation, rotation, what):
    t = tf.get(child)
    if t is None:
        fail(f"/tf_static has no frame {child} ({what}); frames: {sorted(tf)}")
    if t.header.frame_id != parent:
        fail(f"/tf_static: {child}'s parent is {t.header.frame_id}, expected {parent}")
    tr = t.transform.translation
    dt = np.abs(np.array([tr.x, tr.y, tr.z]) - np.array(translation)).max()
    dr = np.abs(rot_quat(t.transform.rotation) - rotation).max()
    if dt > 1e-9 or dr > 1e-9:
        fail(f"/tf_static {parent} -> {child} differs from the {what}: |dt| {dt:.3g} m, |dR| {dr:.3g}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("bag", type=Path)
    ap.add_argument("capture_log", type=Path)
    ap.add_argument("--calibration", type=Path)
    a = ap.parse_args()
    manifest = json.loads((a.dataset / "manifest.json").read_text())
    log = json.loads(a.capture_log.read_text())
    sensors = manifest["nominal"]["sensors"]
    lidars = [s["name"] for s in sensors if s["kind"] == "lidar"]
    cameras = [s["name"] for s in sensors if s["kind"] == "camera"]
    frames = sorted(p for p in (a.dataset / "frames").iterdir() if p.name.isdigit() and len(p.name) == 6)
    spans = {f["frame"]: (f["start_stamp_ns"], f["stop_stamp_ns"]) for f in log["frames"]}

    # Expected counts from the dataset itself.
    expected = {"/tf_static": 1}
    for fd in frames:
        for l in lidars:
            p = fd / f"{l}.pcd"
            if p.exists():
                pts = read_pcd(p)
                scans = int(pts["scan"].max()) + 1 if "scan" in pts.dtype.names and len(pts) else 1
                expected[f"/{l}/points"] = expected.get(f"/{l}/points", 0) + scans
        for c in cameras:
            if (fd / f"{c}.png").exists():
                for t in (f"/{c}/image_raw", f"/{c}/camera_info"):
                    expected[t] = expected.get(t, 0) + 1
        if (fd / "labels.json").exists():
            expected["/rigcal/labels"] = expected.get("/rigcal/labels", 0) + 1
    types = {"/tf_static": "tf2_msgs/msg/TFMessage", "/rigcal/labels": "visualization_msgs/msg/MarkerArray"}
    types.update({f"/{l}/points": "sensor_msgs/msg/PointCloud2" for l in lidars})
    types.update({f"/{c}/image_raw": "sensor_msgs/msg/Image" for c in cameras})
    types.update({f"/{c}/camera_info": "sensor_msgs/msg/CameraInfo" for c in cameras})

    counts, tf, clouds, images = {}, {}, {}, {}
    with a.bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != "ros2":
            fail(f"MCAP header profile {header.profile!r}, expected 'ros2'")
        summary = reader.get_summary()
        for ch in summary.channels.values():
            sc = summary.schemas[ch.schema_id]
            if ch.message_encoding != "cdr" or sc.encoding != "ros2msg":
                fail(f"{ch.topic}: encodings {ch.message_encoding}/{sc.encoding}, expected cdr/ros2msg")
            want = types.get(ch.topic)
            if sc.name != want:
                fail(f"{ch.topic}: type {sc.name}, expected {want}")
            msgdef, _ = TYPESTORE.generate_msgdef(sc.name, ros_version=2)
            if sc.data.decode() != msgdef:
                fail(f"{ch.topic}: the embedded {sc.name} definition differs from rosbags' ROS 2 Humble one")
        ok(f"profile ros2; {len(summary.channels)} channels, cdr + ros2msg, definitions as rosbags generates them")
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            # rosbags' own CDR reader on the same payload.
            other = TYPESTORE.deserialize_cdr(message.data, schema.name)
            stamp = None
            if topic == "/tf_static":
                for t in other.transforms:
                    tf[t.child_frame_id] = t
                if len(decoded.transforms) != len(other.transforms):
                    fail("/tf_static: the two readers disagree")
            else:
                if topic == "/rigcal/labels":
                    h = other.markers[0].header if other.markers else None
                else:
                    h = other.header
                    if (decoded.header.stamp.sec, decoded.header.stamp.nanosec) != (h.stamp.sec, h.stamp.nanosec):
                        fail(f"{topic}: the two readers disagree on a stamp")
                if h is not None:
                    stamp = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
                    if stamp != message.log_time:
                        fail(f"{topic}: header stamp {stamp} != log_time {message.log_time}")
                    if not any(s <= stamp <= e for s, e in spans.values()):
                        fail(f"{topic}: stamp {stamp} lies in no capture-log span")
            if schema.name == "sensor_msgs/msg/PointCloud2":
                names = [fl.name for fl in other.fields]
                if names != EXPECTED_FIELDS or [fl.name for fl in decoded.fields] != names:
                    fail(f"{topic}: fields {names}, expected {EXPECTED_FIELDS}")
                if other.header.frame_id != topic.split("/")[1] + "_link":
                    fail(f"{topic}: frame_id {other.header.frame_id}")
                if bytes(decoded.data) != bytes(other.data.tobytes()):
                    fail(f"{topic}: the two readers disagree on the point data")
                clouds.setdefault(topic, []).append((stamp, other))
            if schema.name == "sensor_msgs/msg/Image" and topic not in images:
                images[topic] = other
    if counts != expected:
        fail(f"message counts {counts}, expected {expected}")
    ok(f"message counts per topic agree with the dataset: {counts}")

    # The points of each frame's first scan, field by field, against the PCD.
    for l in lidars:
        topic = f"/{l}/points"
        msgs = sorted(clouds.get(topic, []), key=lambda m: m[0])
        checked = 0
        for fd in frames:
            frame = int(fd.name)
            start, _ = spans[frame]
            first = [m for s, m in msgs if s == start]
            if not first:
                fail(f"{topic}: no cloud at frame {frame}'s span start {start}")
            pc = first[0]
            dt = np.dtype({"names": [fl.name for fl in pc.fields],
                           "formats": [ROS_DT[fl.datatype] for fl in pc.fields],
                           "offsets": [fl.offset for fl in pc.fields], "itemsize": pc.point_step})
            got = np.frombuffer(pc.data.tobytes(), dtype=dt, count=pc.width * pc.height)
            pts = read_pcd(fd / f"{l}.pcd")
            want = pts[pts["scan"] == 0] if "scan" in pts.dtype.names else pts
            if len(got) != len(want):
                fail(f"{topic} frame {frame}: {len(got)} points, the PCD's scan 0 has {len(want)}")
            for name in EXPECTED_FIELDS:
                if not np.array_equal(got[name], want[name], equal_nan=True):
                    fail(f"{topic} frame {frame}: field {name} differs from the PCD")
            checked += len(got)
        ok(f"{topic}: fields {EXPECTED_FIELDS}; first scans of {len(frames)} frames ({checked} points) equal the PCDs")

    for c in cameras:
        topic = f"/{c}/image_raw"
        img = images.get(topic)
        if img is None:
            continue
        w, h, ch, px = read_png(frames[0] / f"{c}.png")
        enc = {1: "mono8", 3: "rgb8", 4: "rgba8"}[ch]
        if (img.width, img.height, img.encoding, img.step) != (w, h, enc, w * ch):
            fail(f"{topic}: {img.width}x{img.height} {img.encoding}, the PNG is {w}x{h} {enc}")
        if img.data.tobytes() != px:
            fail(f"{topic}: the first image's pixels differ from {frames[0].name}/{c}.png")
        ok(f"{topic}: the first image is the PNG's {w}x{h} {enc} pixels")

    truth = manifest.get("ground_truth")
    rig = {s["name"]: s for s in (truth["sensors"] if truth else sensors)}
    optical = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    for name, s in rig.items():
        check_edge(tf, "base_link", f"{name}_link", s["translation_m"], rot_rpy(s["rotation_deg"]),
                   "ground truth" if truth else "nominal rig")
        if s["kind"] == "camera":
            check_edge(tf, f"{name}_link", f"{name}_optical_frame", [0, 0, 0], optical, "optical frame")
    n_cal = 0
    if a.calibration:
        cal = json.loads(a.calibration.read_text())
        for s in cal["sensors"]:
            check_edge(tf, "base_link", f"{s['name']}_link_calibrated", s["translation_m"],
                       rot_rpy(s["rotation_deg"]), "calibration")
            n_cal += 1
    ok(f"/tf_static: {len(tf)} frames, the {'ground truth' if truth else 'nominal rig'} of {len(rig)} sensors"
       + (f" and the calibrated tree of {n_cal}" if a.calibration else ""))
    print("bag_check: OK")


if __name__ == "__main__":
    main()
