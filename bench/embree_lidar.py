#!/usr/bin/env python3
"""Embree peer for the lidar benchmark (see bench/LIDAR.md).

Runs `cargo bench --bench lidar` (unless --no-rust), which writes bench/out/{scene.glb, rays.f32, hits.u32,
lidar_bench.json}; then traces the very same rays with Embree (embreex) over the same scene.glb, checks that
the hit distances agree with ours, and prints rays/s and the ratio ours/Embree: one thread against one
thread, all threads against all threads (Embree in one process per core, each with its own scene, since
embreex's `run` is a single-threaded C loop).

With --scene site:N it runs `cargo bench --bench corpus -- site N 1 nocamera` instead, which writes
bench/out/site/ (frame 0 of `paper-site` with the test site at N triangles, both lidars' first-scan sub-rays
and our hits, our rays/s as per-beam bundles and full scans, and our static BVH build time), and compares on
that scene: rays/s at 1 thread and at --processes, and the BVH build time (Embree's: the mesh and
rtcCommitScene, timed from the first ray of a fresh scene; ours: obvhs's build of the static scene, the
triangles the frame's targets add are built apart, per frame).

Needs: pip install embreex numpy   (bench-only; never a runtime dependency of rigcal)
"""

import argparse
import json
import multiprocessing as mp
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out"
MIN_MEASURE_S = 1.5
# Distances agree if within this (f32 Möller–Trumbore in both; the scene spans ~60 m).
DT_TOLERANCE_M = 1e-3
# Fraction of rays that one tracer may hit and the other miss (edge cases on shared edges).
MAX_HIT_MISMATCH_FRACTION = 1e-4


# rigcal's GLBs hold the vehicle frame (z up) under a root node turning it into glTF's y-up frame:
# point_in_gltf = GLTF_FROM_VEHICLE · point_in_vehicle, (x, y, z) -> (x, z, -y) (src/scene/gltf_io.rs).
GLTF_FROM_VEHICLE = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=np.float64)


def _node_matrix(node):
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    m = np.eye(4)
    if "scale" in node:
        m = np.diag(list(node["scale"]) + [1.0]) @ m
    if "rotation" in node:
        x, y, z, w = node["rotation"]
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        rm = np.eye(4)
        rm[:3, :3] = r
        m = rm @ m
    if "translation" in node:
        t = np.eye(4)
        t[:3, 3] = node["translation"]
        m = t @ m
    return m


def read_glb_triangles(path):
    """Every triangle of a GLB in the vehicle frame, (n, 3, 3) float32, in node (depth-first) order."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or length != len(data):
        raise ValueError(f"{path}: not a glTF 2 binary")
    off = 12
    doc = bin_chunk = None
    while off < len(data):
        clen, ctype = struct.unpack_from("<I4s", data, off)
        body = data[off + 8 : off + 8 + clen]
        if ctype == b"JSON":
            doc = json.loads(body)
        elif ctype == b"BIN\0":
            bin_chunk = body
        off += 8 + clen

    def accessor(i):
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "u1"}[acc["componentType"]]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        return np.frombuffer(bin_chunk, dtype=dtype, count=acc["count"] * width, offset=start).reshape(-1, width)

    tris = []

    def visit(index, parent):
        node = doc["nodes"][index]
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            for prim in doc["meshes"][node["mesh"]]["primitives"]:
                if prim.get("mode", 4) != 4:
                    continue
                pos = accessor(prim["attributes"]["POSITION"]).astype(np.float64)
                pos = pos @ world[:3, :3].T + world[:3, 3]
                idx = accessor(prim["indices"]).reshape(-1, 3) if "indices" in prim else \
                    np.arange(len(pos)).reshape(-1, 3)
                tris.append(pos[idx])
        for child in node.get("children", []):
            visit(child, world)

    for root in doc["scenes"][doc.get("scene", 0)]["nodes"]:
        visit(root, np.eye(4))
    gltf = np.concatenate(tris)
    vehicle = gltf @ GLTF_FROM_VEHICLE  # row vectors: p_vehicle = GLTF_FROM_VEHICLEᵀ · p_gltf
    return np.ascontiguousarray(vehicle.astype(np.float32))


def embree_scene(tris):
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, tris)
    return scene


def time_embree_build(tris, origins, dirs, tmax, repeats=3):
    """Seconds to build and commit an Embree scene of `tris` (best of `repeats`); embreex commits on the
    first `run`, so one ray is traced after the mesh is made and that is included."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        scene = embree_scene(tris)
        scene.run(origins[:1], dirs[:1], dists=tmax[:1].copy())
        best = min(best, time.perf_counter() - start)
    return best


def time_embree(scene, origins, dirs, tmax):
    """Closest-hit rays/s of one thread (embreex's run loops rtcIntersect1 in C)."""
    scene.run(origins, dirs, dists=tmax)  # warm-up (and commit)
    reps, start = 0, time.perf_counter()
    while time.perf_counter() - start < MIN_MEASURE_S:
        scene.run(origins, dirs, dists=tmax)
        reps += 1
    return reps * len(origins) / (time.perf_counter() - start)


def _worker(tris, origins, dirs, tmax, reps, barrier, results):
    scene = embree_scene(tris)
    scene.run(origins[:16], dirs[:16], dists=tmax[:16])
    barrier.wait()
    for _ in range(reps):
        scene.run(origins, dirs, dists=tmax)
    results.put(reps * len(origins))


def time_embree_parallel(tris, origins, dirs, tmax, processes, one_thread_rate):
    """All-cores rays/s: one process per core, each tracing its share of the rays; wall time from a barrier."""
    ctx = mp.get_context("fork")
    share = np.array_split(np.arange(len(origins)), processes)
    reps = max(1, int(MIN_MEASURE_S * one_thread_rate / len(origins)))
    barrier = ctx.Barrier(processes + 1)
    results = ctx.Queue()
    procs = [
        ctx.Process(
            target=_worker,
            args=(tris, origins[s], dirs[s], tmax[s], reps, barrier, results),
        )
        for s in share
    ]
    for p in procs:
        p.start()
    barrier.wait()
    start = time.perf_counter()
    total = sum(results.get() for _ in procs)
    elapsed = time.perf_counter() - start
    for p in procs:
        p.join()
    return total / elapsed


def check_agreement(ours, out_dir):
    """Traces out_dir's rays with Embree once and compares with our hits."""
    tris = read_glb_triangles(out_dir / "scene.glb")
    rays = np.fromfile(out_dir / "rays.f32", dtype="<f4").reshape(-1, 9)
    our_tri = np.fromfile(out_dir / "hits.u32", dtype="<u4")
    origins = np.ascontiguousarray(rays[:, 0:3])
    dirs = np.ascontiguousarray(rays[:, 3:6])
    tmin, tmax = rays[:, 6], np.ascontiguousarray(rays[:, 7])
    our_t = rays[:, 8]
    if len(tris) != ours["triangles"] or len(rays) != ours["rays"]:
        sys.exit("bench/out is inconsistent: rerun without --no-rust")
    # embreex starts every ray at tnear = 0; ours start at t_min (the lidar's minimum range). Nothing in the
    # bench scene is that close, which the agreement check below confirms.
    scene = embree_scene(tris)
    res = scene.run(origins, dirs, dists=tmax.copy(), output=1)
    e_hit = res["primID"] >= 0
    e_t = np.where(e_hit, res["tfar"], np.inf).astype(np.float32)
    o_hit = np.isfinite(our_t)
    both = e_hit & o_hit
    dt = np.abs(e_t[both] - our_t[both])
    too_near = e_hit & (e_t < tmin)
    print(f"\nEmbree check over {len(rays)} rays, {len(tris)} triangles:")
    print(f"  hit by both {both.sum()}, missed by both {(~e_hit & ~o_hit).sum()}, "
          f"only Embree {(e_hit & ~o_hit).sum()}, only ours {(o_hit & ~e_hit).sum()}, "
          f"Embree hits nearer than t_min {too_near.sum()}")
    print(f"  max |Δt| {dt.max() if dt.size else 0.0:.3e} m, same triangle {np.mean(res['primID'][both] == our_tri[both]):.5f}")
    # Rays grazing a shared edge may be caught by one tracer's edge test and not the other's.
    mismatch = np.mean(e_hit != o_hit)
    agree = mismatch <= MAX_HIT_MISMATCH_FRACTION and (dt.size == 0 or dt.max() <= DT_TOLERANCE_M)

    return tris, origins, dirs, tmax, agree


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-rust", action="store_true", help="reuse bench/out from an earlier cargo bench run")
    ap.add_argument("--processes", type=int, default=os.cpu_count(), help="Embree processes for all-threads")
    ap.add_argument("--scenario", default="paper", help="preset name or scenario TOML path")
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--scene", default=None, metavar="site:N",
                    help="the test site at N triangles (frame 0 of paper-site) instead of --scenario/--frame")
    ap.add_argument("--frames", type=int, default=1,
                    help="with --scene: frames the corpus bench runs (it dumps frame 0)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="interleaved rounds of (ours, Embree); the best of each is reported (shared machines)")
    args = ap.parse_args()

    out = OUT
    if args.scene is not None:
        kind, _, n = args.scene.partition(":")
        if kind != "site" or not n.isdigit():
            sys.exit(f"--scene {args.scene}: expected site:N")
        out = OUT / "site"
        command = ["cargo", "bench", "--bench", "corpus", "--", "site", n, str(args.frames), "nocamera"]
    else:
        command = ["cargo", "bench", "--bench", "lidar", "--", args.scenario, str(args.frame)]
    rounds = []
    for r in range(max(1, args.repeats)):
        if not args.no_rust:
            subprocess.run(command, cwd=ROOT, check=True)
        ours_r = json.loads((out / "lidar_bench.json").read_text())
        rounds.append(ours_r)
        if r == 0:
            tris, origins, dirs, tmax, agree = check_agreement(ours_r, out)
            build_s = time_embree_build(tris, origins, dirs, tmax)
            print(f"  Embree BVH build (mesh + commit) of {len(tris)} triangles: {build_s:.3f} s")
            if "static_bvh_build_s" in ours_r:
                ours_build = ours_r["static_bvh_build_s"]
                print(f"  ours (obvhs, the static scene, once per run): {ours_build:.3f} s "
                      f"({ours_build / build_s:.2f}x Embree's)")
            scene = embree_scene(tris)
        e1_r = time_embree(scene, origins, dirs, tmax)
        en_r = time_embree_parallel(tris, origins, dirs, tmax, args.processes, e1_r)
        rounds[-1]["embree_1"] = e1_r
        rounds[-1]["embree_n"] = en_r
        print(f"round {r + 1}: Embree 1 thread {e1_r / 1e6:.3f} M, all {en_r / 1e6:.3f} M rays/s")
    ours = {k: max(rr[k] for rr in rounds) for k in rounds[0] if isinstance(rounds[0][k], float)}
    ours["threads"] = rounds[0]["threads"]
    e1, en = ours["embree_1"], ours["embree_n"]
    print(f"\nbest of {len(rounds)} rounds:")
    print("\nclosest-hit rays/s over the same rays and scene (Embree: rtcIntersect1 per ray):")
    print(f"  Embree      1 thread  {e1 / 1e6:8.3f} M    all ({args.processes} processes) {en / 1e6:8.3f} M")
    for label, key in [("ours, single rays ", "raw_trace"), ("ours, beam bundles", "bundle_trace")]:
        if f"{key}_rays_per_s_1_thread" not in ours:
            continue
        o1 = ours[f"{key}_rays_per_s_1_thread"]
        on = ours[f"{key}_rays_per_s_all_threads"]
        print(f"  {label} 1 thread  {o1 / 1e6:8.3f} M ({o1 / e1:.2f}x Embree)    "
              f"all ({ours['threads']} threads) {on / 1e6:8.3f} M ({on / en:.2f}x Embree)")
    print(f"  full lidar scans (ours, echoes + noise included): 1 thread "
          f"{ours['scan_rays_per_s_1_thread'] / 1e6:.3f} M, all {ours['scan_rays_per_s_all_threads'] / 1e6:.3f} M rays/s")
    if not agree:
        sys.exit("hit distances disagree with Embree")


if __name__ == "__main__":
    main()
