#!/usr/bin/env python3
"""Writes a rosbag2 (MCAP) of a rigcal dataset with the `rosbags` writer — not rigcal's — laid out as another
team's recording would be:

    bag_foreign.py DATASET OUT_BAG_DIR OUT_CAPTURE_LOG OUT_NOMINAL

* lidar clouds on `/sensors/<lidar>/cloud` at 10 Hz, fields in another order and without rigcal's extras:
  `intensity z y x echo` (+ `ring` as uint16 on the first lidar; the second has no layer field at all, so the
  importer derives it from the elevation), padded to 20/24 bytes, no `beam`, no angles, no range;
* the camera as `sensor_msgs/CompressedImage` (format "png") on `/cam_front/image_raw/compressed`, several
  images per span (the one nearest the middle is the frame's) and one between spans, with `CameraInfo` on
  `/cam_front/camera_info`;
* `/tf_static` as the only source of the poses: `base_link → <lidar0>` (no `_link`), `base_link → roof_mount →
  <lidar1>_link` (a chain), `base_link → <camera>_optical_frame` (the optical frame only);
* OUT_NOMINAL: the dataset's nominal rig with every pose and the camera intrinsics deliberately wrong, so that
  a correct import must take them from `/tf_static` and `CameraInfo` (`--nominal-from-bag`);
* OUT_CAPTURE_LOG: the capture log with each frame's span on this timeline.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).parent))
from bag_check import read_pcd  # noqa: E402

TS = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_600_000_000_000_000_000
PERIOD = 100_000_000
GAP = 3_000_000_000
M = TS.types


def stamp(ns):
    return M["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns, frame):
    return M["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def quat(rpy_deg):
    r, p, y = (math.radians(v) / 2 for v in rpy_deg)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    # q = qz(yaw) * qy(pitch) * qx(roll)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def tf(parent, child, xyz, q):
    return M["geometry_msgs/msg/TransformStamped"](
        header=header(T0, parent), child_frame_id=child,
        transform=M["geometry_msgs/msg/Transform"](
            translation=M["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=M["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def qrot(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.array(v, dtype=float)
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


def cloud(pts, ns, frame, with_ring):
    names = ["intensity", "z", "y", "x", "echo"] + (["ring"] if with_ring else [])
    formats = ["<f4", "<f4", "<f4", "<f4", "u1"] + (["<u2"] if with_ring else [])
    offsets = [0, 4, 8, 12, 16] + ([18] if with_ring else [])
    step = 24 if with_ring else 20
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    arr = np.zeros(len(pts), dtype=dt)
    for n in ["intensity", "z", "y", "x", "echo"]:
        arr[n] = pts[n]
    if with_ring:
        arr["ring"] = pts["layer"]
    pf = M["sensor_msgs/msg/PointField"]
    fields = [pf(name=n, offset=o, datatype={"<f4": 7, "u1": 2, "<u2": 4}[f], count=1)
              for n, o, f in zip(names, offsets, formats)]
    return M["sensor_msgs/msg/PointCloud2"](
        header=header(ns, frame), height=1, width=len(pts), fields=fields, is_bigendian=False,
        point_step=step, row_step=step * len(pts), data=np.frombuffer(arr.tobytes(), dtype=np.uint8),
        is_dense=True)


def main():
    ds, out, log_out, nominal_out = (Path(p) for p in sys.argv[1:5])
    manifest = json.loads((ds / "manifest.json").read_text())
    log = json.loads((ds / "capture_log.json").read_text())
    nominal = manifest["nominal"]
    lidars = [s for s in nominal["sensors"] if s["kind"] == "lidar"]
    cams = [s for s in nominal["sensors"] if s["kind"] == "camera"]
    assert len(lidars) == 2 and len(cams) == 1, "the script lays out a two-lidar, one-camera rig"
    cam = cams[0]
    c = cam["camera"]
    fx = c["focal_mm"] * 1000 / c["pixel_pitch_um"][0]
    fy = c["focal_mm"] * 1000 / c["pixel_pitch_um"][1]
    cx, cy = c["principal_point_px"]

    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = {}
        for i, l in enumerate(lidars):
            conn[l["name"]] = w.add_connection(f"/sensors/{l['name']}/cloud", "sensor_msgs/msg/PointCloud2",
                                               typestore=TS)
        img_c = w.add_connection("/cam_front/image_raw/compressed", "sensor_msgs/msg/CompressedImage", typestore=TS)
        info_c = w.add_connection("/cam_front/camera_info", "sensor_msgs/msg/CameraInfo", typestore=TS)
        tf_c = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=TS)

        # /tf_static: three different shapes of tree.
        l0, l1 = lidars
        mount_xyz, mount_q = (1.0, 0.0, 1.0), quat([0.0, 0.0, 10.0])
        inv = (-mount_q[0], -mount_q[1], -mount_q[2], mount_q[3])
        l1_in_mount = qrot(inv, np.array(l1["translation_m"]) - np.array(mount_xyz))
        l1_q = qmul(inv, quat(l1["rotation_deg"]))
        body_from_optical = (-0.5, 0.5, -0.5, 0.5)  # x right, y down, z forward in the body frame
        transforms = [
            tf("base_link", l0["name"], l0["translation_m"], quat(l0["rotation_deg"])),
            tf("base_link", "roof_mount", mount_xyz, mount_q),
            tf("roof_mount", f"{l1['name']}_link", l1_in_mount, l1_q),
            tf("base_link", f"{cam['name']}_optical_frame", cam["translation_m"],
               qmul(quat(cam["rotation_deg"]), body_from_optical)),
        ]
        w.write(tf_c, T0, TS.serialize_cdr(M["tf2_msgs/msg/TFMessage"](transforms=transforms),
                                           "tf2_msgs/msg/TFMessage"))

        frames_out = []
        start = T0 + 500_000_000
        for entry in sorted(log["frames"], key=lambda f: f["frame"]):
            fd = ds / "frames" / f"{entry['frame']:06d}"
            if not fd.is_dir():
                continue
            scans = {}
            for l in lidars:
                pts = read_pcd(fd / f"{l['name']}.pcd")
                scans[l["name"]] = [pts[pts["scan"] == s] for s in range(int(pts["scan"].max()) + 1)]
            n = max(len(v) for v in scans.values())
            stop = start + (n - 1) * PERIOD
            mid = start + (stop - start) // 2
            events = []
            for k in range(n):
                for i, l in enumerate(lidars):
                    frame = l["name"] if i == 0 else f"{l['name']}_link"
                    if k < len(scans[l["name"]]):
                        msg = cloud(scans[l["name"]][k], start + k * PERIOD, frame, with_ring=(i == 0))
                        events.append((start + k * PERIOD, conn[l["name"]], msg, "sensor_msgs/msg/PointCloud2"))
            png = np.frombuffer((fd / f"{cam['name']}.png").read_bytes(), dtype=np.uint8)
            # Images at 0.2, the middle and 0.9 of the span (the same picture: the scene stands still), and one
            # in the gap after it, which belongs to no frame.
            for t in sorted({start + (stop - start) // 5, mid, start + (stop - start) * 9 // 10, stop + GAP // 2}):
                img = M["sensor_msgs/msg/CompressedImage"](header=header(t, f"{cam['name']}_optical_frame"),
                                                            format="png", data=png)
                events.append((t, img_c, img, "sensor_msgs/msg/CompressedImage"))
                info = M["sensor_msgs/msg/CameraInfo"](
                    header=header(t, f"{cam['name']}_optical_frame"), height=c["height_px"], width=c["width_px"],
                    distortion_model="plumb_bob", d=np.array(c.get("distortion", [0.0] * 5), dtype=float),
                    k=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=float),
                    r=np.array([1, 0, 0, 0, 1, 0, 0, 0, 1], dtype=float),
                    p=np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=float),
                    binning_x=0, binning_y=0,
                    roi=M["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                              do_rectify=False))
                events.append((t, info_c, info, "sensor_msgs/msg/CameraInfo"))
            for t, cn, msg, typ in sorted(events, key=lambda e: e[0]):
                w.write(cn, t, TS.serialize_cdr(msg, typ))
            frames_out.append(dict(entry, start_stamp_ns=start, stop_stamp_ns=stop))
            start = stop + GAP

    Path(log_out).write_text(json.dumps({"position_tolerance_m": log["position_tolerance_m"],
                                         "frames": frames_out}, indent=2) + "\n")
    # The nominal file: right σ, datasheets and targets, wrong poses and intrinsics.
    wrong = json.loads(json.dumps(nominal))
    for s in wrong["sensors"]:
        s["translation_m"] = [0.0, 0.0, 0.0]
        s["rotation_deg"] = [0.0, 0.0, 0.0]
        if s["kind"] == "camera":
            s["camera"]["focal_mm"] *= 1.5
            s["camera"]["principal_point_px"] = [s["camera"]["width_px"] / 3, s["camera"]["height_px"] / 3]
    Path(nominal_out).write_text(json.dumps(wrong, indent=2) + "\n")
    print(f"wrote {out} ({len(frames_out)} frames), {log_out}, {nominal_out}")


if __name__ == "__main__":
    main()
