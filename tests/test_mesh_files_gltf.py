"""glTF/GLB meshes checked before Blender imports them (addon/formats/mesh_files.py): bad
input by class (container, JSON, POSITION, indices, sparse, compression, buffer URIs), each a
SurveyError naming the file and the problem; valid files of every layout pass; a seeded
mutation fuzz of a valid GLB never raises anything but a SurveyError naming the file.

Files are built here with struct/json/numpy: ``_mesh`` gives a glTF document and its binary
buffer (positions, then indices), ``_glb``/``_gltf`` write them."""

from __future__ import annotations

import base64
import copy
import json
import random
import struct
import time

import numpy as np
import pytest

from addon.errors import SurveyError
from addon.formats.mesh_files import check_mesh_file

V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]], np.float32)
F = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4]])
INDEX_DTYPE = {5121: "<u1", 5123: "<u2", 5125: "<u4"}


def _pad(b: bytes, fill: bytes = b"\x00") -> bytes:
    return b + fill * (-len(b) % 4)


def _mesh(verts=V, faces=F, index_type=5125):
    """(glTF document, buffer bytes) of one indexed triangle primitive: bufferView 0 holds
    the float32 positions, bufferView 1 the indices."""
    pos = np.asarray(verts, "<f4").tobytes()
    idx = _pad(np.asarray(faces).astype(INDEX_DTYPE[index_type]).tobytes())
    blob = pos + idx
    doc = {
        "asset": {"version": "2.0", "generator": "tests"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos), "target": 34962},
            {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx), "target": 34963}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(verts), "type": "VEC3"},
            {"bufferView": 1, "componentType": index_type, "count": int(np.size(faces)),
             "type": "SCALAR"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
    }
    return doc, blob


def _glb_bytes(doc, blob=b"", json_bytes=None) -> bytes:
    j = _pad(json_bytes if json_bytes is not None else json.dumps(doc).encode(), b" ")
    body = struct.pack("<I4s", len(j), b"JSON") + j
    if blob:
        b = _pad(blob)
        body += struct.pack("<I4s", len(b), b"BIN\x00") + b
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _glb(path, doc, blob=b"", json_bytes=None):
    path.write_bytes(_glb_bytes(doc, blob, json_bytes))
    return path


def _gltf(path, doc, blob, uri="m.bin"):
    """A .gltf whose buffer 0 is ``uri`` ('data' for a base64 data: URI, None: keep the
    document's buffers), the buffer file written next to it under ``uri``."""
    doc = copy.deepcopy(doc)
    if uri == "data":
        doc["buffers"][0]["uri"] = ("data:application/octet-stream;base64,"
                                    + base64.b64encode(blob).decode())
    elif uri is not None and isinstance(doc.get("buffers"), list):
        doc["buffers"][0]["uri"] = uri
        (path.parent / "m.bin").write_bytes(blob)
    path.write_text(json.dumps(doc, indent=1))
    return path


def _refused(path, *words):
    with pytest.raises(SurveyError) as e:
        check_mesh_file(str(path))
    assert e.value.path == str(path), e.value
    assert e.value.hint, "every refusal says what to do"
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    return e.value


def _edit(fn, verts=V, faces=F, index_type=5125):
    doc, blob = _mesh(verts, faces, index_type)
    fn(doc)
    return doc, blob


# ------------------------------------------------------------------------ valid files

@pytest.mark.parametrize("index_type", [5121, 5123, 5125])
def test_valid_glb_and_gltf_of_every_buffer_kind_pass(tmp_path, index_type):
    doc, blob = _mesh(index_type=index_type)
    check_mesh_file(str(_glb(tmp_path / "m.glb", doc, blob)))
    check_mesh_file(str(_gltf(tmp_path / "m.gltf", doc, blob)))
    check_mesh_file(str(_gltf(tmp_path / "d.gltf", doc, blob, "data")))
    (tmp_path / "sub dir").mkdir()
    (tmp_path / "sub dir" / "m.bin").write_bytes(blob)
    check_mesh_file(str(_gltf(tmp_path / "s.gltf", doc, blob, "./sub%20dir/m.bin")))


def test_valid_layouts_pass(tmp_path):
    """Interleaved positions and normals, a second primitive sharing them without indices,
    KHR_mesh_quantization SHORT positions, an accessor with no bufferView (zeros), a
    sparse accessor whose replaced vertex is NaN in the base (it is not used)."""
    n = len(V)
    inter = np.zeros((n, 6), "<f4")
    inter[:, :3] = V
    inter[:, 3:] = [0, 0, 1]
    idx = F.astype("<u2").tobytes()
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes()
    q = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0]], "<i2")
    qb = _pad(np.hstack([q, np.zeros((3, 1), "<i2")]).tobytes())     # 8-byte aligned rows
    blob = inter.tobytes() + _pad(idx) + tri + qb
    o1, o2, o3 = len(inter.tobytes()), len(inter.tobytes()) + len(_pad(idx)), \
        len(inter.tobytes()) + len(_pad(idx)) + len(tri)
    sp_idx = np.array([1], "<u4").tobytes()
    sp_val = np.array([[1, 0, 0]], "<f4").tobytes()
    o4 = len(blob)
    blob += sp_idx + sp_val
    nanpos = np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], "<f4").tobytes()
    o5 = len(blob)
    blob += nanpos
    doc = {
        "asset": {"version": "2.0"}, "extensionsUsed": ["KHR_mesh_quantization"],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [{"buffer": 0, "byteLength": o1, "byteStride": 24},
                        {"buffer": 0, "byteOffset": o1, "byteLength": len(idx)},
                        {"buffer": 0, "byteOffset": o2, "byteLength": len(tri)},
                        {"buffer": 0, "byteOffset": o3, "byteLength": len(qb),
                         "byteStride": 8},
                        {"buffer": 0, "byteOffset": o4, "byteLength": 4},
                        {"buffer": 0, "byteOffset": o4 + 4, "byteLength": 12},
                        {"buffer": 0, "byteOffset": o5, "byteLength": len(nanpos)}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3"},
            {"bufferView": 0, "byteOffset": 12, "componentType": 5126, "count": n,
             "type": "VEC3"},
            {"bufferView": 1, "componentType": 5123, "count": F.size, "type": "SCALAR"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 3, "componentType": 5122, "count": 3, "type": "VEC3"},
            {"componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 6, "componentType": 5126, "count": 3, "type": "VEC3",
             "sparse": {"count": 1, "indices": {"bufferView": 4, "componentType": 5125},
                        "values": {"bufferView": 5}}}],
        "meshes": [{"primitives": [
            {"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2},
            {"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "mode": 1},
            {"attributes": {"POSITION": 3}},
            {"attributes": {"POSITION": 4}},
            {"attributes": {"POSITION": 5}},
            {"attributes": {"POSITION": 6}}]}],
    }
    check_mesh_file(str(_glb(tmp_path / "m.glb", doc, blob)))


def test_a_million_triangles_checked_fast(tmp_path):
    k = 709                                              # (k - 1)^2 * 2 = 1.0 M triangles
    y, x = np.mgrid[0:k, 0:k]
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(k * k)], 1).astype(np.float32)
    a = (y[:-1, :-1] * k + x[:-1, :-1]).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + k], 1), np.stack([a + 1, a + k + 1, a + k],
                                                                     1)])
    assert len(faces) >= 1_000_000
    doc, blob = _mesh(verts, faces)
    p = _glb(tmp_path / "big.glb", doc, blob)
    t = time.perf_counter()
    check_mesh_file(str(p))
    dt = time.perf_counter() - t
    print(f"\n{len(faces)} triangles, {p.stat().st_size / 1e6:.1f} MB GLB: {dt * 1e3:.0f} ms")
    assert dt < 2.0
    faces[-1, 2] = len(verts)
    doc, blob = _mesh(verts, faces)
    _refused(_glb(tmp_path / "bad.glb", doc, blob),
             f"index {faces.size - 1} (triangle {len(faces) - 1})",
             f"names vertex {len(verts)}, but POSITION has {len(verts)} vertices")


# ------------------------------------------------------------------------ container / JSON

def test_broken_glb_containers(tmp_path):
    doc, blob = _mesh()
    good = _glb_bytes(doc, blob)
    jlen = struct.unpack_from("<I", good, 12)[0]
    cases = {
        "magic.glb": (b"gltf" + good[4:], "not a GLB file"),
        "v1.glb": (good[:4] + struct.pack("<I", 1) + good[8:], "glTF 1 binary"),
        "short.glb": (good[:-7], "truncated"),
        "tail.glb": (good + b"\0" * 4, "bytes after its end"),
        "tiny.glb": (good[:10], "not a GLB file"),
        "chunk.glb": (good[:12] + struct.pack("<I", jlen + 10 ** 6) + good[16:],
                      "GLB chunk 0 claims"),
        "first.glb": (good[:16] + b"BIN\x00" + good[20:], "BIN chunk"),
        "other.glb": (good[:16] + b"XXXX" + good[20:], "first GLB chunk is not the JSON"),
        "cut.glb": (struct.pack("<4sII", b"glTF", 2, 16) + b"\0" * 4, "header of GLB chunk"),
    }
    for name, (data, words) in cases.items():
        (tmp_path / name).write_bytes(data)
        _refused(tmp_path / name, words)
    no_bin = _glb(tmp_path / "nobin.glb", doc)
    _refused(no_bin, "buffer 0 has no uri and no GLB binary chunk")


@pytest.mark.parametrize("ext", ["glb", "gltf"])
def test_json_that_is_not_a_gltf_object(tmp_path, ext):
    doc, blob = _mesh()
    texts = {
        "latin1": ('{"asset": {"version": "2.0", "generator": "caf\xe9"}}'.encode("latin-1"),
                   "not UTF-8 text (byte 0xe9"),
        "syntax": (b'{"asset":\n {"version": "2.0",,}}', "cannot be read: Expecting"),
        "list": (b"[1, 2, 3]", "is a list, not an object"),
        "deep": (b"[" * 100000 + b"]" * 100000, "cannot be read"),
        "huge": (b'{"a": ' + b"9" * 5000 + b"}", "cannot be read"),
        "version": (json.dumps(dict(doc, asset={"version": "1.0"})).encode(),
                    "asset version is '1.0'"),
        "noasset": (json.dumps({k: v for k, v in doc.items() if k != "asset"}).encode(),
                    "asset version is None"),
    }
    for name, (raw, words) in texts.items():
        p = tmp_path / f"{name}.{ext}"
        if ext == "glb":
            _glb(p, doc, blob, json_bytes=raw)
        else:
            p.write_bytes(raw)
        e = _refused(p, words)
        if name == "syntax":
            assert (e.line == 2) if ext == "gltf" else ("line 2 of the JSON chunk" in str(e))
    p = tmp_path / f"bom.{ext}"
    raw = "\ufeff".encode() + json.dumps(doc).encode()
    if ext == "glb":
        check_mesh_file(str(_glb(p, doc, blob, json_bytes=raw)))
    else:
        doc["buffers"][0]["uri"] = "data:;base64," + base64.b64encode(blob).decode()
        p.write_bytes("\ufeff".encode() + json.dumps(doc).encode())
        check_mesh_file(str(p))


# ------------------------------------------------------------------------ POSITION

def _set(path, value):
    """An edit of the document: ``path`` 'accessors.0.count' set to ``value`` (a missing
    value: the key is removed)."""
    def fn(doc):
        *head, last = path.split(".")
        obj = doc
        for k in head:
            obj = obj[int(k)] if k.isdigit() else obj[k]
        if value is KeyError:
            del obj[int(last) if last.isdigit() else last]
        else:
            obj[int(last) if last.isdigit() else last] = value
    return fn


POSITION_CASES = [
    ("meshes.0.primitives.0.attributes.POSITION", KeyError, "has no POSITION attribute"),
    ("meshes.0.primitives.0.attributes.POSITION", 7, "names accessor 7, but the file has 2"),
    ("meshes.0.primitives.0.attributes.POSITION", "0", "names accessor '0'"),
    ("accessors.0.componentType", 5123, "is UNSIGNED_SHORT VEC3; it must be FLOAT VEC3"),
    ("accessors.0.componentType", 5130, "is 5130 VEC3"),
    ("accessors.0.type", "VEC2", "is FLOAT VEC2; it must be FLOAT VEC3"),
    ("accessors.0.type", ["VEC3"], "it must be FLOAT VEC3"),
    ("accessors.0.count", 6, "needs 72 bytes of bufferView 0"),
    ("accessors.0.count", 10 ** 12, "points past the end"),
    ("accessors.0.count", -1, "count -1; it must be a whole number >= 0"),
    ("accessors.0.count", 5.0, "count 5.0"),
    ("accessors.0.count", True, "count True"),
    ("accessors.0.count", KeyError, "has no count"),
    ("accessors.0.byteOffset", 4, "needs 64 bytes of bufferView 0 (byteOffset 4"),
    ("accessors.0.byteOffset", -12, "byteOffset -12"),
    ("accessors.0.bufferView", 9, "names bufferView 9, but the file has 2"),
    ("bufferViews.0.byteLength", 10 ** 9, "bufferView 0 spans bytes 0 to 1000000000 of "
                                          "buffer 0, which has"),
    ("bufferViews.0.byteOffset", 100, "points past the end"),
    ("bufferViews.0.byteStride", 8, "byteStride 8, less than one element"),
    ("bufferViews.0.byteStride", 16, "needs 76 bytes of bufferView 0"),
    ("bufferViews.0.buffer", 1, "names buffer 1, but the file has 1 buffers"),
    ("buffers.0.byteLength", 10 ** 6, "buffer 0 declares 1000000 bytes but holds"),
    ("buffers", {}, "names buffer 0, but the file has 0 buffers"),
    ("accessors.0", "x", "accessor 0 is not a JSON object"),
    ("meshes.0.primitives.0.mode", 9, "mode 9; glTF modes are 0 to 6"),
    ("meshes.0.primitives", {}, "mesh 0 has no list of primitives"),
    ("meshes", {}, "'meshes' is not a list"),
]


@pytest.mark.parametrize("key, value, words", POSITION_CASES,
                         ids=[f"{c[0]}={c[1]!r}"[:60] for c in POSITION_CASES])
def test_position_accessor_and_its_buffer_checked(tmp_path, key, value, words):
    doc, blob = _edit(_set(key, value))
    _refused(_glb(tmp_path / "m.glb", doc, blob), words)
    _refused(_gltf(tmp_path / "m.gltf", doc, blob), words)


@pytest.mark.parametrize("bad, words", [
    (np.nan, "vertex 3 of POSITION (accessor 0) has a non-finite coordinate (0.0, 1.0, nan)"),
    (np.inf, "vertex 3 of POSITION (accessor 0) has a non-finite coordinate (0.0, 1.0, inf)"),
    (-np.inf, "(1 such vertices)"),
])
def test_non_finite_positions_refused(tmp_path, bad, words):
    v = V.copy()
    v[3, 2] = bad
    doc, blob = _mesh(v)
    _refused(_glb(tmp_path / "m.glb", doc, blob), "mesh 0 primitive 0", words)
    _refused(_gltf(tmp_path / "m.gltf", doc, blob, "data"), words)


def test_other_attributes_must_match_position_and_fit(tmp_path):
    doc, blob = _mesh()
    doc["accessors"].append({"bufferView": 0, "componentType": 5126, "count": 4,
                             "type": "VEC3"})
    doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 2
    _refused(_glb(tmp_path / "a.glb", doc, blob), "NORMAL (accessor 2) has 4 elements but "
                                                  "POSITION has 5")
    doc["accessors"][2].update(count=5, byteOffset=8)
    _refused(_glb(tmp_path / "b.glb", doc, blob), "accessor 2 (mesh 0 primitive 0 NORMAL) "
                                                  "needs 68 bytes")


# ------------------------------------------------------------------------ indices

@pytest.mark.parametrize("index_type", [5121, 5123, 5125])
def test_indices_past_the_vertices_refused(tmp_path, index_type):
    f = F.copy()
    f[2, 1] = 5
    doc, blob = _mesh(faces=f, index_type=index_type)
    _refused(_glb(tmp_path / "m.glb", doc, blob),
             "mesh 0 primitive 0: index 7 (triangle 2) of accessor 1 names vertex 5, but "
             "POSITION has 5 vertices (0 to 4)")
    f[2, 1] = {5121: 255, 5123: 65535, 5125: 2 ** 32 - 1}[index_type]
    doc, blob = _mesh(faces=f, index_type=index_type)
    _refused(_gltf(tmp_path / "m.gltf", doc, blob), f"names vertex {f[2, 1]}")


@pytest.mark.parametrize("key, value, words", [
    ("accessors.1.componentType", 5126, "is FLOAT SCALAR; it must be UNSIGNED_BYTE or "
                                        "UNSIGNED_SHORT or UNSIGNED_INT SCALAR"),
    ("accessors.1.componentType", 5122, "is SHORT SCALAR"),
    ("accessors.1.type", "VEC3", "is UNSIGNED_INT VEC3"),
    ("accessors.1.count", 12, "needs 48 bytes of bufferView 1"),
    ("accessors.1.count", 8, "triangle list of 8 indices, not a multiple of 3"),
    ("meshes.0.primitives.0.indices", 5, "names accessor 5"),
    ("meshes.0.primitives.0.indices", None, "names accessor None"),
    ("bufferViews.1.byteOffset", 64, "bufferView 1 spans bytes 64 to 100 of buffer 0, "
                                     "which has 96 bytes"),
    ("bufferViews.1.byteStride", 8, "bufferView 1 has byteStride 8, but accessor 1 (mesh 0 "
                                    "primitive 0 indices) must be tightly packed"),
])
def test_index_accessor_checked(tmp_path, key, value, words):
    doc, blob = _edit(_set(key, value))
    _refused(_glb(tmp_path / "m.glb", doc, blob), words)


def test_triangles_without_indices_come_in_threes(tmp_path):
    doc, blob = _edit(lambda d: d["meshes"][0]["primitives"][0].pop("indices"))
    _refused(_glb(tmp_path / "m.glb", doc, blob),
             "triangle list of 5 vertices (no indices), not a multiple of 3")
    doc["meshes"][0]["primitives"][0]["mode"] = 0                       # points: any count
    check_mesh_file(str(_glb(tmp_path / "p.glb", doc, blob)))


# ------------------------------------------------------------------------ sparse

def _sparse(values, rows=(3,), index_type=5125, count=None):
    """The test mesh with a sparse part on POSITION replacing ``rows`` by ``values``."""
    doc, blob = _mesh()
    extra = _pad(np.asarray(rows).astype(INDEX_DTYPE[index_type]).tobytes())
    vals = np.asarray(values, "<f4").tobytes()
    n = len(blob)
    blob = blob + extra + vals
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": n, "byteLength": len(extra)},
                           {"buffer": 0, "byteOffset": n + len(extra), "byteLength": len(vals)}]
    doc["accessors"][0]["sparse"] = {
        "count": len(rows) if count is None else count,
        "indices": {"bufferView": 2, "componentType": index_type},
        "values": {"bufferView": 3}}
    return doc, blob


def test_sparse_positions_checked(tmp_path):
    check_mesh_file(str(_glb(tmp_path / "ok.glb", *_sparse([[2, 2, 2]]))))
    _refused(_glb(tmp_path / "nan.glb", *_sparse([[0, 0, 0], [np.nan, 0, 0]], (1, 4))),
             "sparse vertex 4 of POSITION (accessor 0) has a non-finite coordinate")
    _refused(_glb(tmp_path / "row.glb", *_sparse([[0, 0, 0]], (5,), 5123)),
             "the sparse part of accessor 0", "replaces element 5, but the accessor has 5")
    _refused(_glb(tmp_path / "cnt.glb", *_sparse([[0, 0, 0]], count=3)),
             "(indices) needs 12 bytes of bufferView 2")
    _refused(_glb(tmp_path / "big.glb", *_sparse([[0, 0, 0]], count=9)),
             "replaces 9 elements, but the accessor has 5")
    doc, blob = _sparse([[0, 0, 0]])
    doc["bufferViews"][3]["byteStride"] = 16
    _refused(_glb(tmp_path / "st.glb", doc, blob), "bufferView 3 has byteStride 16, but the "
                                                   "sparse part of accessor 0")
    del doc["bufferViews"][3]["byteStride"]
    doc["accessors"][0]["sparse"]["indices"]["componentType"] = 5126
    _refused(_glb(tmp_path / "it.glb", doc, blob), "indices of componentType 5126")
    del doc["accessors"][0]["sparse"]["values"]
    _refused(_glb(tmp_path / "nv.glb", doc, blob), "has no indices and values objects")


def test_sparse_indices_checked(tmp_path):
    doc, blob = _mesh()
    n = len(blob)
    blob += np.array([4], "<u4").tobytes() + np.array([5], "<u4").tobytes()
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": n, "byteLength": 4},
                           {"buffer": 0, "byteOffset": n + 4, "byteLength": 4}]
    doc["accessors"][1]["sparse"] = {"count": 1,
                                     "indices": {"bufferView": 2, "componentType": 5125},
                                     "values": {"bufferView": 3}}
    _refused(_glb(tmp_path / "m.glb", doc, blob), "index 4 (triangle 1) of accessor 1 names "
                                                  "vertex 5")


# ------------------------------------------------------------------------ compression

@pytest.mark.parametrize("edit, words", [
    (lambda d: d.update(extensionsRequired=["KHR_draco_mesh_compression"],
                        extensionsUsed=["KHR_draco_mesh_compression"]),
     "compressed (KHR_draco_mesh_compression)"),
    (lambda d: d.update(extensionsRequired=["EXT_meshopt_compression"]),
     "compressed (EXT_meshopt_compression)"),
    (lambda d: d["meshes"][0]["primitives"][0].update(
        extensions={"KHR_draco_mesh_compression": {"bufferView": 1, "attributes": {
            "POSITION": 0}}}), "mesh 0 primitive 0 is compressed (KHR_draco"),
    (lambda d: d["buffers"].append({"byteLength": 60, "extensions": {
        "EXT_meshopt_compression": {"fallback": True}}}) or d["bufferViews"][0].update(
        buffer=1, extensions={"EXT_meshopt_compression": {"buffer": 0}}),
     "meshopt fallback with no data"),
])
def test_compressed_meshes_refused_with_the_fix(tmp_path, edit, words):
    doc, blob = _edit(edit)
    e = _refused(_glb(tmp_path / "m.glb", doc, blob), words)
    assert "uncompressed" in e.hint


def test_compression_only_used_with_uncompressed_fallback_is_checked(tmp_path):
    doc, blob = _edit(lambda d: d.update(extensionsUsed=["EXT_meshopt_compression"]))
    check_mesh_file(str(_glb(tmp_path / "m.glb", doc, blob)))


# ------------------------------------------------------------------------ buffer URIs

@pytest.mark.parametrize("uri", ["../m.bin", "sub/../../m.bin", "%2E%2E/m.bin", "..\\m.bin",
                                 "/tmp/m.bin", "\\\\server\\share\\m.bin", "C:/m.bin",
                                 "C:m.bin", "file:///etc/passwd", "http://example.com/m.bin",
                                 "", "m.bin%00"])
def test_buffer_uris_outside_the_folder_are_not_read(tmp_path, uri):
    doc, blob = _mesh()
    (tmp_path / "m.bin").write_bytes(blob)          # a good buffer one folder up: never read
    (tmp_path / "in").mkdir()
    p = tmp_path / "in" / "m.gltf"
    doc["buffers"][0]["uri"] = uri
    p.write_text(json.dumps(doc))
    e = _refused(p, f"buffer 0 has uri '{uri}', which points outside the folder")
    assert ".glb" in e.hint


def test_buffer_files_and_data_uris(tmp_path):
    doc, blob = _mesh()
    _refused(_gltf(tmp_path / "a.gltf", doc, blob, None), "buffer 0 has no uri")
    doc["buffers"][0]["uri"] = "gone.bin"
    (tmp_path / "b.gltf").write_text(json.dumps(doc))
    e = _refused(tmp_path / "b.gltf", "buffer 0's file 'gone.bin'", "does not exist")
    assert str(tmp_path / "gone.bin") in str(e)
    (tmp_path / "dir.bin").mkdir()
    doc["buffers"][0]["uri"] = "dir.bin"
    (tmp_path / "c.gltf").write_text(json.dumps(doc))
    _refused(tmp_path / "c.gltf", "buffer 0's file 'dir.bin'", "cannot be read")
    (tmp_path / "short.bin").write_bytes(blob[:-8])
    doc["buffers"][0]["uri"] = "short.bin"
    (tmp_path / "d.gltf").write_text(json.dumps(doc))
    _refused(tmp_path / "d.gltf", "buffer 0 declares 96 bytes but holds 88 (truncated)")
    good = base64.b64encode(blob).decode()
    for uri, words in [("data:application/octet-stream;base64," + good[:-3] + "!!!",
                        "base64 text is damaged"),
                       ("data:application/octet-stream," + good, "not base64"),
                       ("data:application/gltf-buffer;base64," + good[:-8],
                        "buffer 0 declares 96 bytes but holds")]:
        doc["buffers"][0]["uri"] = uri
        (tmp_path / "e.gltf").write_text(json.dumps(doc))
        _refused(tmp_path / "e.gltf", words)
    doc["buffers"][0]["uri"] = 12
    (tmp_path / "f.gltf").write_text(json.dumps(doc))
    _refused(tmp_path / "f.gltf", "uri 12, which is not text")


def test_an_external_buffer_of_a_glb_is_read_from_its_folder(tmp_path):
    doc, blob = _mesh()
    doc["buffers"][0]["uri"] = "m.bin"
    (tmp_path / "m.bin").write_bytes(blob)
    check_mesh_file(str(_glb(tmp_path / "m.glb", doc)))
    doc["buffers"][0]["uri"] = "../m.bin"
    _refused(_glb(tmp_path / "n.glb", doc), "points outside the folder")


# ------------------------------------------------------------------------ fuzz

FUZZ_CASES = 200
FUZZ_LIMIT_S = 5.0
TOKENS = [-1, 0, 1, 3, 7, 255, 2 ** 31, 2 ** 32 + 1, 10 ** 15, -(2 ** 40), 1.5, None, "x",
          [], {}, True]


def _json_mutation(doc, rng):
    """The document with one number, list or object somewhere in it changed."""
    doc = copy.deepcopy(doc)
    spots = []

    def walk(obj):
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        for k, v in list(items):
            spots.append((obj, k))
            if isinstance(v, (dict, list)):
                walk(v)
    walk(doc)
    obj, k = rng.choice(spots)
    if rng.random() < 0.15 and isinstance(obj, dict):
        del obj[k]
    elif isinstance(obj[k], int) and not isinstance(obj[k], bool) and rng.random() < 0.5:
        obj[k] += rng.choice([-4, -1, 1, 2, 12, 4096])
    else:
        obj[k] = rng.choice(TOKENS)
    return doc


def _byte_mutation(data: bytes, rng) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(4)
    i = rng.randrange(len(b))
    if kind == 0:
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
    elif kind == 1:
        del b[i:]
    elif kind == 2:
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    else:
        del b[i:i + rng.randint(1, 16)]
    return bytes(b)


def test_mutated_glb_passes_or_is_refused_naming_the_file(tmp_path):
    """Seeded: half the cases mutate the GLB's bytes (flips, truncation, insertion,
    deletion; the header's length is fixed up in a third of them so the chunks are read),
    half one value of its JSON (then the container is rebuilt). Each passes or raises a
    SurveyError naming the file; never another exception."""
    rng = random.Random(20240611)
    doc, blob = _sparse([[2, 2, 2]])                  # positions, indices and a sparse part
    doc["meshes"][0]["primitives"].append({"attributes": {"POSITION": 0}, "mode": 0})
    good = _glb_bytes(doc, blob)
    check_mesh_file(str(_glb(tmp_path / "good.glb", doc, blob)))
    outcomes = {"passed": 0, "refused": 0}
    t0 = time.perf_counter()
    for case in range(FUZZ_CASES):
        if case % 2:
            data = _glb_bytes(_json_mutation(doc, rng), blob)
        else:
            data = _byte_mutation(good, rng)
            if rng.random() < 0.33 and len(data) >= 12:
                data = data[:8] + struct.pack("<I", len(data)) + data[12:]
        p = tmp_path / f"case{case}.glb"
        p.write_bytes(data)
        try:
            check_mesh_file(str(p))
            outcomes["passed"] += 1
        except SurveyError as e:
            assert e.path == str(p) and e.hint, (case, e)
            outcomes["refused"] += 1
        except Exception as e:                      # noqa: BLE001 - the point of the test
            pytest.fail(f"case {case}: {type(e).__name__}: {e}")
        p.unlink()
    dt = time.perf_counter() - t0
    print(f"\n{FUZZ_CASES} mutations in {dt:.2f} s: {outcomes}")
    assert dt < FUZZ_LIMIT_S
    assert outcomes["refused"] > FUZZ_CASES // 4 and outcomes["passed"] > 0
