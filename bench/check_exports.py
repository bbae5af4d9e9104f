#!/usr/bin/env python3
"""Reads `rigcal export`'s files with the readers a vehicle stack uses and checks them against each other and
against calibration.json (docs/export.md).

usage: check_exports.py EXPORT_DIR CALIBRATION_JSON [CAMERA_NAME]

* `<camera>.opencv.yaml` through OpenCV's own `cv2.FileStorage` (the `%YAML:1.0` header and the
  `!!opencv-matrix` tags are OpenCV's, so only OpenCV can say it loads);
* `<camera>.camera_info.yaml` and `tf_static.yaml` through PyYAML's `safe_load` (YAML 1.1, what ROS's Python
  tools use: every number must come back a float, not a string);
* `rig.urdf` through `xml.etree`, its `rpy` turned into a matrix as URDF defines it (fixed axes X, Y, Z:
  R = Rz·Ry·Rx) and compared with tf_static's quaternion;
* `cv2.projectPoints` with the file's K, distortion and `optical_from_vehicle` against a hand projection.

Exit 0 when every check holds, 1 otherwise. Needs: pip install opencv-python-headless numpy pyyaml
"""

import json
import math
import os
import sys
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import yaml

failures = []
passed = 0


def check(ok, what):
    global passed
    if ok:
        passed += 1
    else:
        failures.append(what)
        print("FAIL:", what)


def quat_to_matrix(x, y, z, w):
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rpy_to_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def all_floats(node):
    """No number in a PyYAML tree came back as a string (YAML 1.1 reads `1e-7` as one; rigcal writes `1.0e-7`)."""
    if isinstance(node, dict):
        return all(all_floats(v) for v in node.values())
    if isinstance(node, list):
        return all(all_floats(v) for v in node)
    if isinstance(node, str):
        try:
            float(node)
            return False
        except ValueError:
            return True
    return True


def main():
    if len(sys.argv) < 3:
        print(__doc__)
        return 2
    out, cal_path = sys.argv[1], sys.argv[2]
    cam = sys.argv[3] if len(sys.argv) > 3 else "camera"
    cal = json.load(open(cal_path))
    sensors = {s["name"]: s for s in cal["sensors"]}
    c = sensors[cam]

    # OpenCV FileStorage.
    path = os.path.join(out, f"{cam}.opencv.yaml")
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    check(fs.isOpened(), f"cv2.FileStorage opens {path}")
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    T = fs.getNode("optical_from_vehicle").mat()
    width = int(fs.getNode("image_width").real())
    height = int(fs.getNode("image_height").real())
    fs.release()
    check(K is not None and K.shape == (3, 3) and K.dtype == np.float64, f"camera_matrix is 3x3 f64: {K}")
    check(D is not None and D.shape == (1, 5), f"distortion_coefficients is 1x5: {D}")
    check(T is not None and T.shape == (4, 4), f"optical_from_vehicle is 4x4: {T}")
    if c.get("fx_px") is not None:
        check(K[0, 0] == c["fx_px"] and K[1, 1] == c["fy_px"], f"fx, fy bit-exact: {K[0,0]} {K[1,1]} vs {c['fx_px']} {c['fy_px']}")
    if c.get("principal_point_px") is not None:
        check([K[0, 2], K[1, 2]] == c["principal_point_px"], "principal point bit-exact")
    if c.get("distortion") is not None:
        check(list(D[0]) == c["distortion"], "distortion bit-exact")

    # camera_info through PyYAML (YAML 1.1).
    info = yaml.safe_load(open(os.path.join(out, f"{cam}.camera_info.yaml")))
    check(all_floats(info), "camera_info: every number reads as a number under YAML 1.1")
    check(info["image_width"] == width and info["image_height"] == height, "image size agrees with OpenCV's")
    check(info["distortion_model"] == "plumb_bob", "plumb_bob")
    check(np.array_equal(np.array(info["camera_matrix"]["data"]).reshape(3, 3), K), "camera_info K == OpenCV K")
    check(np.array_equal(np.array(info["distortion_coefficients"]["data"]), D[0]), "camera_info D == OpenCV D")
    P = np.array(info["projection_matrix"]["data"]).reshape(3, 4)
    check(np.array_equal(P[:, :3], K) and not P[:, 3].any(), "P = [K | 0]")
    check(np.array_equal(np.array(info["rectification_matrix"]["data"]).reshape(3, 3), np.eye(3)), "R = I")

    # tf_static through PyYAML; compose base_link -> camera_link -> camera_optical_frame.
    tf = yaml.safe_load(open(os.path.join(out, "tf_static.yaml")))
    check(all_floats(tf), "tf_static: every number reads as a number under YAML 1.1")
    frames = {}
    for t in tf["transforms"]:
        tr, q = t["transform"]["translation"], t["transform"]["rotation"]
        check(all(isinstance(v, float) for v in list(tr.values()) + list(q.values())), f"{t['child_frame_id']}: floats")
        M = np.eye(4)
        M[:3, :3] = quat_to_matrix(q["x"], q["y"], q["z"], q["w"])
        M[:3, 3] = [tr["x"], tr["y"], tr["z"]]
        frames[t["child_frame_id"]] = (t["header"]["frame_id"], M)
    for name, s in sensors.items():
        parent, M = frames[f"{name}_link"]
        check(parent == "base_link", f"{name}_link under base_link")
        check(list(M[:3, 3]) == s["translation_m"], f"{name}: translation bit-exact")
        R = rpy_to_matrix(*[math.radians(a) for a in s["rotation_deg"]])
        check(np.abs(M[:3, :3] - R).max() < 1e-12, f"{name}: tf rotation == Rz·Ry·Rx of rotation_deg")
    parent, M_opt = frames[f"{cam}_optical_frame"]
    check(parent == f"{cam}_link", "optical frame under the camera link")
    vehicle_from_optical = frames[f"{cam}_link"][1] @ M_opt
    check(np.abs(np.linalg.inv(vehicle_from_optical) - T).max() < 1e-12, "tf chain == inverse of OpenCV optical_from_vehicle")

    # URDF: rpy as URDF defines it equals tf_static's rotation.
    robot = ET.parse(os.path.join(out, "rig.urdf")).getroot()
    for j in robot.findall("joint"):
        child = j.find("child").get("link")
        o = j.find("origin")
        xyz = [float(v) for v in o.get("xyz").split()]
        rpy = [float(v) for v in o.get("rpy").split()]
        parent, M = frames[child]
        check(j.find("parent").get("link") == parent, f"URDF {child}: parent {parent}")
        check(xyz == list(M[:3, 3]), f"URDF {child}: xyz == tf translation")
        check(np.abs(rpy_to_matrix(*rpy) - M[:3, :3]).max() < 1e-12, f"URDF {child}: rpy matrix == tf rotation")

    # cv2.projectPoints with the file's numbers == K·distort(R·p + t).
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    pts = np.array([[8.0, 1.0, 0.5], [12.0, -2.5, 2.0], [6.0, 0.0, 1.0]])
    uv, _ = cv2.projectPoints(pts, rvec, T[:3, 3], K, D)
    k1, k2, p1, p2, k3 = D[0]
    for p, got in zip(pts, uv[:, 0, :]):
        o = T[:3, :3] @ p + T[:3, 3]
        x, y = o[0] / o[2], o[1] / o[2]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        want = [K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]]
        check(np.abs(got - want).max() < 1e-6, f"projectPoints {p}: {got} vs {want}")

    print(f"OpenCV {cv2.__version__}, PyYAML {yaml.__version__}: {passed} passed, {len(failures)} failed")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
