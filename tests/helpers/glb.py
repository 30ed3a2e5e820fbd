"""Reading a GLB as the tests check it: the JSON chunk and an accessor reader over the binary
chunk."""

from __future__ import annotations

import json
import struct

import numpy as np

from addon.formats import gltf as g


def read_glb(path):
    """(glTF JSON, accessor(i) -> numpy array of accessor i) of a GLB file."""
    data = open(path, "rb").read()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    gltf = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    blob = data[28 + jlen:28 + jlen + blen]

    def accessor(i):
        a = gltf["accessors"][i]
        bv = gltf["bufferViews"][a["bufferView"]]
        comp = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}[
            a["componentType"]]
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a["type"]]
        off = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
        arr = np.frombuffer(blob, comp, a["count"] * n, off)
        return arr.reshape(a["count"], n) if n > 1 else arr

    return gltf, accessor


def realistic_field(seed=0, shape=(300, 420)):
    """Building-survey temperatures: -30..90 °C smooth field plus noise, 15 % no data."""
    rng = np.random.default_rng(seed)
    H, W = shape
    y, x = np.mgrid[0:H, 0:W]
    T = 30 + 60 * np.sin(x / 37.0) * np.cos(y / 53.0) + rng.normal(0, 0.3, shape)
    T = T.astype(np.float32)
    T[rng.random(shape) < 0.15] = np.nan
    return T


def tiny_glb(T, meta_extra=None) -> bytes:
    """A minimal valid Thermal 3D GLB (one quad over the whole texture) built by hand."""
    H, W = T.shape
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "<f4")
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], "<f4")
    idx = np.array([0, 1, 2, 0, 2, 3], "<u2")
    png = g.data_texture_png(T)
    parts, views = [], []
    for blob in (pos.tobytes(), uv.tobytes(), idx.tobytes(), png):
        off = sum(len(p) for p in parts)
        views.append({"buffer": 0, "byteOffset": off, "byteLength": len(blob)})
        parts.append(blob + b"\0" * (-len(blob) % 4))
    binary = b"".join(parts)
    meta = g.build_metadata(T, palette="iron", reverse=False, vrange=(0.0, 30.0))
    meta["temperature"].update(texture=0, image=0)
    meta.update(meta_extra or {})
    doc = {
        "asset": {"version": "2.0", "extras": {"thermal3d": meta}},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1},
                                    "indices": 2}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}],
        "bufferViews": views,
        "buffers": [{"byteLength": len(binary)}],
        "images": [{"bufferView": 3, "mimeType": "image/png"}],
        "samplers": [{"magFilter": 9728, "minFilter": 9728}],
        "textures": [{"sampler": 0, "source": 0}],
    }
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)
