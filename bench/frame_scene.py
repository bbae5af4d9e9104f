#!/usr/bin/env python3
"""Rebuild one frame's whole scene from a rigcal dataset as a single GLB (Python standard library only).

    python3 bench/frame_scene.py DATASET FRAME OUT.glb

A dataset stores its static scene (ground and clutter) once, as `DATASET/scene_static.glb`, and each frame's
targets as `DATASET/frames/NNNNNN/targets.glb` (docs/dataset.md). Both are glTF 2.0 binaries in rigcal's
convention: the vehicle frame under a y-up root node, metres, one buffer, `extras.nir_reflectivity` per
material. This joins them losslessly: the second file's buffer is appended to the first's (4-byte aligned),
and every index into it (buffer views, accessors, images, samplers, textures, materials, meshes, nodes) is
shifted; the scene lists both root nodes. The camera and the lidar see exactly this union.

`merge_glb(a_bytes, b_bytes)` is importable (bench/mitsuba_reference.py uses it).
"""
import json
import struct
import sys
from pathlib import Path

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942


def read_glb(data):
    """(json dict, bin bytes) of a GLB."""
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise ValueError("not a GLB (no glTF magic)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2 or length > len(data):
        raise ValueError(f"GLB version {version}, length {length} of {len(data)} bytes")
    pos, doc, blob = 12, None, b""
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<II", data, pos)
        chunk = data[pos + 8:pos + 8 + size]
        if kind == CHUNK_JSON:
            doc = json.loads(chunk.decode("utf-8"))
        elif kind == CHUNK_BIN:
            blob = bytes(chunk)
        pos += 8 + size
    if doc is None:
        raise ValueError("GLB without a JSON chunk")
    return doc, blob


def write_glb(doc, blob):
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<II", len(text), CHUNK_JSON) + text
    if blob:
        chunks += struct.pack("<II", len(blob), CHUNK_BIN) + blob
    return GLB_MAGIC + struct.pack("<II", 2, 12 + len(chunks)) + chunks


def _texture_refs(material):
    """Every textureInfo object of a glTF material (core fields)."""
    pbr = material.get("pbrMetallicRoughness", {})
    for holder, key in ((pbr, "baseColorTexture"), (pbr, "metallicRoughnessTexture"),
                        (material, "normalTexture"), (material, "occlusionTexture"),
                        (material, "emissiveTexture")):
        if key in holder:
            yield holder[key]


def merge_glb(a_bytes, b_bytes):
    """One GLB holding everything of `a` and `b` (each with at most one buffer, embedded)."""
    a, a_bin = read_glb(a_bytes)
    b, b_bin = read_glb(b_bytes)
    for name, doc in (("first", a), ("second", b)):
        if len(doc.get("buffers", [])) > 1 or any("uri" in buf for buf in doc.get("buffers", [])):
            raise ValueError(f"the {name} GLB has an external or second buffer")
        if doc.get("extensionsRequired"):
            raise ValueError(f"the {name} GLB requires extensions {doc['extensionsRequired']}")
    pad = b"\0" * (-len(a_bin) % 4)
    offset = len(a_bin) + len(pad)
    blob = a_bin + pad + b_bin
    out = json.loads(json.dumps(a))

    def extend(key, items, fix):
        fixed = [fix(json.loads(json.dumps(item))) for item in items]
        if fixed:
            out.setdefault(key, []).extend(fixed)

    views = len(out.get("bufferViews", []))
    accessors = len(out.get("accessors", []))
    images = len(out.get("images", []))
    samplers = len(out.get("samplers", []))
    textures = len(out.get("textures", []))
    materials = len(out.get("materials", []))
    meshes = len(out.get("meshes", []))
    nodes = len(out.get("nodes", []))

    def fix_view(v):
        v["buffer"] = 0
        v["byteOffset"] = v.get("byteOffset", 0) + offset
        return v

    def fix_view_ref(x):
        # An accessor or an image: both point into the buffer through a buffer view.
        if "bufferView" in x:
            x["bufferView"] += views
        return x

    def fix_texture(x):
        if "source" in x:
            x["source"] += images
        if "sampler" in x:
            x["sampler"] += samplers
        return x

    def fix_material(x):
        for ref in _texture_refs(x):
            ref["index"] += textures
        return x

    def fix_mesh(x):
        for prim in x.get("primitives", []):
            prim["attributes"] = {k: v + accessors for k, v in prim["attributes"].items()}
            if "indices" in prim:
                prim["indices"] += accessors
            if "material" in prim:
                prim["material"] += materials
            for target in prim.get("targets", []):
                for k in target:
                    target[k] += accessors
        return x

    def fix_node(x):
        if "mesh" in x:
            x["mesh"] += meshes
        if "children" in x:
            x["children"] = [c + nodes for c in x["children"]]
        return x

    extend("bufferViews", b.get("bufferViews", []), fix_view)
    extend("accessors", b.get("accessors", []), fix_view_ref)
    extend("images", b.get("images", []), fix_view_ref)
    extend("samplers", b.get("samplers", []), lambda x: x)
    extend("textures", b.get("textures", []), fix_texture)
    extend("materials", b.get("materials", []), fix_material)
    extend("meshes", b.get("meshes", []), fix_mesh)
    extend("nodes", b.get("nodes", []), fix_node)
    out["buffers"] = [{"byteLength": len(blob)}] if blob else []
    used = sorted(set(a.get("extensionsUsed", [])) | set(b.get("extensionsUsed", [])))
    if used:
        out["extensionsUsed"] = used
    a_roots = a["scenes"][a.get("scene", 0)]["nodes"] if a.get("scenes") else []
    b_roots = b["scenes"][b.get("scene", 0)]["nodes"] if b.get("scenes") else []
    out["scenes"] = [{"nodes": list(a_roots) + [n + nodes for n in b_roots]}]
    out["scene"] = 0
    return write_glb(out, blob)


def frame_scene(dataset, frame):
    """The whole scene of `frame` of `dataset` as GLB bytes."""
    dataset = Path(dataset)
    static = dataset / "scene_static.glb"
    targets = dataset / "frames" / f"{int(frame):06d}" / "targets.glb"
    for p in (static, targets):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: missing (a dataset generated without its scene files?)")
    return merge_glb(static.read_bytes(), targets.read_bytes())


def main(argv):
    if len(argv) != 4:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        data = frame_scene(argv[1], argv[2])
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    Path(argv[3]).write_bytes(data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
