"""What Blender's mesh importers do not refuse: checks of PLY, OBJ and glTF files before import.

Blender's PLY reader turns a NaN coordinate into (0, 0, 0) and drops a face that names a
vertex the file does not have; its OBJ reader does the same with faces, and its glTF reader
takes NaN positions, indices past the vertex count and accessors that point past the end of
their buffer. Each would give a survey a silently different surface. :func:`check_mesh_file`
reads the vertices and faces itself (PLY ASCII and binary, OBJ, glTF 2.0 as .gltf with
external or base64 ``data:`` buffers and as .glb) and raises SurveyError naming the file and,
for text, the line; glTF messages name the mesh, primitive, accessor and bufferView.

glTF conventions: a buffer's file must lie in the .gltf's folder (a relative URI with no
``..``, no drive, no absolute path or URL: nothing outside it is read); Draco and meshopt
compressed data cannot be checked and is refused; every declared count and offset is checked
against the bytes actually there before anything is read, and accessors are numpy views of
the file's bytes (no copy), so memory stays bounded by the file size.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import struct
from urllib.parse import unquote

import numpy as np

from ..errors import SurveyError

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_FIX = "Export the mesh again from the reconstruction software."
_INDEX_LISTS = ("vertex_indices", "vertex_index")


def check_mesh_file(path: str) -> None:
    """SurveyError for a PLY, OBJ, glTF or GLB file with a non-finite vertex coordinate, a
    face that names a vertex it does not have, or (glTF) data that is not where the file says
    (other formats: nothing is checked here)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".ply":
        _check_ply(path)
    elif ext == ".obj":
        _check_obj(path)
    elif ext in (".gltf", ".glb"):
        _check_gltf(path, ext)


# ------------------------------------------------------------------------------ PLY

def _ply_header(data: bytes, path: str):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise SurveyError("this is not a PLY file (no 'ply' / 'end_header').", path,
                          hint=_FIX)
    lines = data[:end].decode("ascii", "replace").splitlines()
    fmt, elements = None, []
    for no, line in enumerate(lines[1:], 2):
        w = line.split()
        if not w or w[0] in ("comment", "obj_info"):
            continue
        try:
            if w[0] == "format":
                fmt = w[1]
            elif w[0] == "element":
                elements.append({"name": w[1], "count": int(w[2]), "props": [], "line": no})
            elif w[0] == "property":
                if w[1] == "list":
                    prop = ("list", _PLY_TYPES[w[2]], _PLY_TYPES[w[3]], w[4])
                    if prop[1][0] == "f" or (prop[2][0] == "f" and w[4] in _INDEX_LISTS):
                        raise SurveyError(f"the PLY list '{w[4]}' has {w[2]} counts and {w[3]}"
                                          " items; counts and vertex indices are integers.",
                                          path, no, hint=_FIX)
                else:
                    prop = ("scalar", _PLY_TYPES[w[1]], None, w[2])
                elements[-1]["props"].append(prop)
        except (IndexError, KeyError, ValueError):
            raise SurveyError(f"the PLY header line '{line.strip()}' cannot be read.", path, no,
                              hint=_FIX) from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise SurveyError(f"unknown PLY format {fmt!r}.", path, hint=_FIX)
    nl = data.find(b"\n", end)
    if nl < 0:
        raise SurveyError("the PLY header does not end with a line break (truncated?).", path,
                          hint=_FIX)
    return fmt, elements, nl + 1, len(lines) + 1


def _check_ply(path: str) -> None:
    with open(path, "rb") as f:
        data = f.read()
    fmt, elements, start, header_lines = _ply_header(data, path)
    for el in elements:
        names = [p[3] for p in el["props"]]
        if len(set(names)) != len(names):
            raise SurveyError(f"the PLY element '{el['name']}' names a property twice "
                              f"({', '.join(names)}).", path, el["line"], hint=_FIX)
        if el["name"] == "vertex" and not {"x", "y", "z"} <= set(names):
            raise SurveyError("the PLY vertices have no x, y and z properties "
                              f"({', '.join(names) or 'none'}).", path, el["line"], hint=_FIX)
        if el["count"] < 0:
            raise SurveyError(f"the PLY header gives {el['count']} {el['name']} records.",
                              path, el["line"], hint=_FIX)
    if fmt == "ascii":
        _check_ply_ascii(data[start:].decode("ascii", "replace").splitlines(), elements, path,
                         header_lines)
        return
    order = "<" if fmt == "binary_little_endian" else ">"
    pos, n_vert = start, None
    for el in elements:
        if el["name"] == "vertex":
            dt, pos = _scalar_block(el, order, data, pos, path)
            if dt is None:
                return
            xyz = np.stack([dt[c].astype(np.float64) for c in "xyz"], axis=1)
            bad = np.flatnonzero(~np.isfinite(xyz).all(axis=1))
            if len(bad):
                raise SurveyError(f"vertex {bad[0]} has a non-finite coordinate "
                                  f"{tuple(xyz[bad[0]])} ({len(bad)} such vertices).", path,
                                  hint=_FIX)
            n_vert = len(xyz)
        elif el["name"] == "face" and n_vert is not None:
            pos = _check_binary_faces(el, order, data, pos, n_vert, path)
        else:
            return                       # other elements: their layout is not needed here


def _scalar_block(el, order, data, pos, path):
    """The element's records (scalar properties only; None for one with a list) and the
    position after them."""
    if any(p[0] == "list" for p in el["props"]):
        return None, len(data)
    dt = np.dtype([(p[3], order + p[1]) for p in el["props"]])
    need = dt.itemsize * el["count"]
    if pos + need > len(data):
        raise SurveyError(f"the file ends inside its {el['count']} {el['name']} records "
                          "(truncated).", path, hint="Copy or export the file again.")
    return np.frombuffer(data, dt, count=el["count"], offset=pos), pos + need


def _check_binary_faces(el, order, data, pos, n_vert, path) -> int:
    props = el["props"]
    if not props or props[0][0] != "list":
        return len(data)
    _, count_t, index_t, _ = props[0]
    rest = np.dtype([(p[3], order + p[1]) for p in props[1:] if p[0] == "scalar"])
    if len(rest) != len(props) - 1:
        return len(data)                 # several lists: not checked
    ct, it = np.dtype(order + count_t), np.dtype(order + index_t)
    n_faces = el["count"]
    first = int(np.frombuffer(data, ct, 1, pos)[0]) \
        if n_faces and pos + ct.itemsize <= len(data) else 3
    size = ct.itemsize + it.itemsize * first + rest.itemsize
    # (a negative first count, or one the file cannot hold, is no dtype numpy can make)
    if first >= 0 and pos + size * n_faces <= len(data) and size < 2 ** 31:
        uniform = np.dtype([("n", ct), ("v", it, (first,))] + [(k, rest[k]) for k in rest.names])
        rec = np.frombuffer(data, uniform, count=n_faces, offset=pos)
        if np.all(rec["n"] == first):
            _check_indices(rec["v"], n_vert, path, None)
            return pos + uniform.itemsize * n_faces
    for k in range(n_faces):              # faces of different sizes: one at a time
        if pos + ct.itemsize > len(data):
            raise SurveyError(f"the file ends inside face {k} (truncated).", path,
                              hint="Copy or export the file again.")
        n = int(np.frombuffer(data, ct, 1, pos)[0])
        pos += ct.itemsize
        if n < 0 or pos + it.itemsize * n + rest.itemsize > len(data):
            raise SurveyError(f"the file ends inside face {k} (truncated).", path,
                              hint="Copy or export the file again.")
        idx = np.frombuffer(data, it, n, pos)
        pos += it.itemsize * n + rest.itemsize
        _check_indices(idx[None, :], n_vert, path, None, offset=k)
    return pos


def _check_indices(idx, n_vert, path, line, offset=0):
    bad = np.flatnonzero(((idx < 0) | (idx >= n_vert)).any(axis=1))
    if len(bad):
        k = int(bad[0])
        v = int(idx[k][(idx[k] < 0) | (idx[k] >= n_vert)][0])
        raise SurveyError(f"face {k + offset} names vertex {v}, but the file has {n_vert} "
                          f"vertices (0 to {n_vert - 1}).", path, line, hint=_FIX)


def _check_ply_ascii(lines, elements, path, first_line) -> None:
    row = 0
    n_vert = None
    for el in elements:
        props = el["props"]
        for k in range(el["count"]):
            if row >= len(lines):
                raise SurveyError(f"the file ends inside its {el['count']} {el['name']} "
                                  "records (truncated).", path, hint="Copy or export it again.")
            tok = lines[row].split()
            no = first_line + row + 1
            row += 1
            if el["name"] == "vertex":
                names = [p[3] for p in props]
                try:
                    xyz = [float(tok[names.index(c)]) for c in "xyz"]
                except (ValueError, IndexError):
                    raise SurveyError("this vertex line is not numbers.", path, no,
                                      hint=_FIX) from None
                if not all(np.isfinite(xyz)):
                    raise SurveyError(f"vertex {k} has a non-finite coordinate "
                                      f"{tuple(xyz)}.", path, no, hint=_FIX)
            elif el["name"] == "face" and n_vert is not None and props and \
                    props[0][0] == "list":
                try:
                    n = int(tok[0])
                    idx = np.array([int(t) for t in tok[1:1 + n]], np.int64)
                except (ValueError, IndexError):
                    raise SurveyError("this face line is not a count and vertex indices.",
                                      path, no, hint=_FIX) from None
                if len(idx) != n:
                    raise SurveyError(f"this face promises {n} vertices but lists {len(idx)}.",
                                      path, no, hint=_FIX)
                _check_indices(idx[None, :], n_vert, path, no, offset=k)
        if el["name"] == "vertex":
            n_vert = el["count"]


# ------------------------------------------------------------------------------ OBJ

def _check_obj(path: str) -> None:
    with open(path, "rb") as f:
        text = f.read().decode("utf-8", "replace")
    n_vert = 0
    for no, line in enumerate(text.splitlines(), 1):
        if line.startswith("v "):
            tok = line.split()[1:4]
            try:
                xyz = [float(t) for t in tok]
            except ValueError:
                xyz = []
            if len(xyz) != 3 or not all(np.isfinite(xyz)):
                raise SurveyError(f"vertex {n_vert + 1} is not three finite numbers "
                                  f"({' '.join(tok)!r}).", path, no, hint=_FIX)
            n_vert += 1
        elif line.startswith("f "):
            for corner in line.split()[1:]:
                head = corner.split("/", 1)[0]
                try:
                    i = int(head)
                except ValueError:
                    raise SurveyError(f"the face corner {corner!r} has no vertex number.",
                                      path, no, hint=_FIX) from None
                v = i if i > 0 else n_vert + 1 + i          # negative: relative to the end
                if i == 0 or not 1 <= v <= n_vert:
                    raise SurveyError(f"this face names vertex {i}, but only {n_vert} "
                                      "vertices are defined before it.", path, no, hint=_FIX)


# ------------------------------------------------------------------------------ glTF

_GL_DTYPES = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_GL_NAMES = {5120: "BYTE", 5121: "UNSIGNED_BYTE", 5122: "SHORT", 5123: "UNSIGNED_SHORT",
             5125: "UNSIGNED_INT", 5126: "FLOAT"}
_GL_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_INDEX_TYPES = (5121, 5123, 5125)
_DRACO, _MESHOPT = "KHR_draco_mesh_compression", "EXT_meshopt_compression"
_UNCOMPRESSED = "Export the mesh again as uncompressed glTF/GLB (no Draco or meshopt " \
                "compression): compressed data cannot be checked before import."
_AGAIN = "Copy or export the file again."
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_gltf(path: str, ext: str) -> None:
    with open(path, "rb") as f:
        data = f.read()
    if ext == ".glb":
        raw, blob = _glb_chunks(data, path)
    else:
        raw, blob = data, None
    _Gltf(_gltf_json(raw, path, ext == ".gltf"), blob, path).check()


def _glb_chunks(data: bytes, path: str):
    """(JSON chunk bytes, BIN chunk as a memoryview or None) of a GLB file's contents."""
    if len(data) < 12 or data[:4] != b"glTF":
        raise SurveyError("this is not a GLB file (it does not start with 'glTF').", path,
                          hint=_FIX)
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise SurveyError(f"this is a glTF {version} binary; only glTF 2.0 is read.", path,
                          hint=_FIX)
    if length != len(data):
        why = "truncated" if length > len(data) else "bytes after its end"
        raise SurveyError(f"the GLB header gives {length} bytes but the file has {len(data)} "
                          f"({why}).", path, hint=_AGAIN)
    chunks, pos = [], 12
    while pos < length:
        if pos + 8 > length:
            raise SurveyError(f"the file ends inside the header of GLB chunk {len(chunks)} "
                              "(truncated).", path, hint=_AGAIN)
        n, kind = struct.unpack_from("<I4s", data, pos)
        if pos + 8 + n > length:
            raise SurveyError(f"GLB chunk {len(chunks)} claims {n} bytes but only "
                              f"{length - pos - 8} follow (truncated).", path, hint=_AGAIN)
        if kind == b"BIN\x00" and len(chunks) != 1:
            raise SurveyError(f"GLB chunk {len(chunks)} is a BIN chunk; the only one allowed "
                              "is the chunk after the JSON.", path, hint=_FIX)
        chunks.append((kind, pos + 8, n))
        pos += 8 + n
    if not chunks or chunks[0][0] != b"JSON":
        raise SurveyError("the first GLB chunk is not the JSON chunk.", path, hint=_FIX)
    _, start, n = chunks[0]
    blob = None
    if len(chunks) > 1 and chunks[1][0] == b"BIN\x00":
        blob = memoryview(data)[chunks[1][1]:chunks[1][1] + chunks[1][2]]
    return data[start:start + n], blob


def _gltf_json(raw: bytes, path: str, text_file: bool) -> dict:
    """The glTF JSON object (UTF-8, a byte-order mark tolerated); line numbers are given for
    a .gltf, whose lines are the file's."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SurveyError(f"the glTF JSON is not UTF-8 text (byte 0x{raw[e.start]:02x} at "
                          f"offset {e.start}).", path, hint=_FIX) from None
    try:
        doc = json.loads(text[1:] if text.startswith("\ufeff") else text)
    except json.JSONDecodeError as e:
        where = "" if text_file else f" (line {e.lineno} of the JSON chunk)"
        raise SurveyError(f"the glTF JSON cannot be read: {e.msg}{where}.", path,
                          e.lineno if text_file else None, hint=_FIX) from None
    except (ValueError, RecursionError) as e:       # huge integers, absurd nesting
        raise SurveyError(f"the glTF JSON cannot be read ({type(e).__name__}).", path,
                          hint=_FIX) from None
    if not isinstance(doc, dict):
        raise SurveyError(f"the glTF JSON is a {type(doc).__name__}, not an object.", path,
                          hint=_FIX)
    return doc


class _Gltf:
    """Checks of one parsed glTF document: positions and indices of every mesh primitive.

    Errors name the file and the element (``mesh m primitive p``, ``accessor a``,
    ``bufferView v``, ``buffer b``, all 0-based as in the JSON)."""

    def __init__(self, doc: dict, blob, path: str):
        self.doc, self.blob, self.path = doc, blob, path
        self.folder = os.path.dirname(os.path.abspath(path))
        self.buffers: dict[int, memoryview] = {}
        self.positions: dict[int, int] = {}          # POSITION accessor checked -> count
        self.indices: set[tuple[int, int]] = set()   # (indices accessor, vertex count) checked
        self.spans: set[tuple[int, int]] = set()     # (accessor, count) whose bytes fit
        used = self.strings("extensionsUsed") + self.strings("extensionsRequired")
        self.quantized = "KHR_mesh_quantization" in used

    def fail(self, message: str, hint: str = _FIX):
        raise SurveyError(message, self.path, hint=hint)

    def strings(self, key: str) -> list:
        v = self.doc.get(key, [])
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            self.fail(f"the glTF '{key}' is not a list of names.")
        return v

    def num(self, obj: dict, key: str, who: str, default=None, lo: int = 0) -> int:
        v = obj.get(key, default)
        if v is None:
            self.fail(f"{who} has no {key}.")
        if not _is_int(v) or v < lo:
            self.fail(f"{who} has {key} {v!r}; it must be a whole number >= {lo}.")
        return v

    def item(self, key: str, i, who: str) -> dict:
        arr = self.doc.get(key, [])
        n = len(arr) if isinstance(arr, list) else 0
        if not _is_int(i) or not 0 <= i < n:
            self.fail(f"{who} names {key[:-1]} {i!r}, but the file has {n} {key}.")
        if not isinstance(arr[i], dict):
            self.fail(f"{key[:-1]} {i} is not a JSON object.")
        return arr[i]

    # -------------------------------------------------------------------- the document

    def check(self) -> None:
        asset = self.doc.get("asset")
        version = asset.get("version") if isinstance(asset, dict) else None
        if not isinstance(version, str) or version.split(".")[0] != "2":
            self.fail(f"the glTF asset version is {version!r}; only glTF 2.0 is read.")
        required = self.strings("extensionsRequired")
        for ext in (_DRACO, _MESHOPT):
            if ext in required:
                self.fail(f"the mesh is compressed ({ext}).", _UNCOMPRESSED)
        meshes = self.doc.get("meshes", [])
        if not isinstance(meshes, list):
            self.fail("the glTF 'meshes' is not a list.")
        for m, mesh in enumerate(meshes):
            prims = mesh.get("primitives") if isinstance(mesh, dict) else None
            if not isinstance(prims, list):
                self.fail(f"mesh {m} has no list of primitives.")
            for p, prim in enumerate(prims):
                if not isinstance(prim, dict):
                    self.fail(f"mesh {m} primitive {p} is not a JSON object.")
                self.primitive(prim, f"mesh {m} primitive {p}")

    def primitive(self, prim: dict, who: str) -> None:
        ext = prim.get("extensions", {})
        if isinstance(ext, dict) and _DRACO in ext:
            self.fail(f"{who} is compressed ({_DRACO}).", _UNCOMPRESSED)
        mode = self.num(prim, "mode", who, 4)
        if mode > 6:
            self.fail(f"{who} has mode {mode}; glTF modes are 0 to 6 (4: triangles).")
        attrs = prim.get("attributes")
        if not isinstance(attrs, dict) or "POSITION" not in attrs:
            self.fail(f"{who} has no POSITION attribute.")
        n_vert = self.position(attrs["POSITION"], who)
        for name, a in attrs.items():
            if name != "POSITION":
                self.attribute(a, n_vert, f"{who} {name}")
        if "indices" in prim:
            n_corner = self.index(prim["indices"], n_vert, who)
        else:
            n_corner = n_vert
        if mode == 4 and n_corner % 3:
            what = "indices" if "indices" in prim else "vertices (no indices)"
            self.fail(f"{who} is a triangle list of {n_corner} {what}, not a multiple of 3.")

    def position(self, i, who: str) -> int:
        """Vertex count of POSITION accessor ``i`` after checking that it is VEC3 (FLOAT, or
        integers under KHR_mesh_quantization), fits its buffer and is finite."""
        if _is_int(i) and i in self.positions:
            return self.positions[i]
        comps = (5126, 5120, 5121, 5122, 5123) if self.quantized else (5126,)
        base, sparse, n = self.accessor(i, f"{who} POSITION", ("VEC3",), comps)
        if base is not None and base.dtype.kind == "f":
            bad = ~np.isfinite(base).all(axis=1)
            if sparse is not None:
                bad[sparse[0]] = False                # replaced by the sparse values
            self.finite(bad, base, i, who, "")
        if sparse is not None and sparse[1].dtype.kind == "f":
            self.finite(~np.isfinite(sparse[1]).all(axis=1), sparse[1], i, who, "sparse ",
                        sparse[0])
        self.positions[i] = n
        return n

    def finite(self, bad, xyz, i, who, kind, rows=None) -> None:
        k = np.flatnonzero(bad)
        if len(k):
            v = int(k[0] if rows is None else rows[k[0]])
            self.fail(f"{who}: {kind}vertex {v} of POSITION (accessor {i}) has a non-finite "
                      f"coordinate {tuple(float(c) for c in xyz[k[0]])} ({len(k)} such "
                      "vertices).")

    def index(self, i, n_vert: int, who: str) -> int:
        """Index count of indices accessor ``i`` after checking that it is an unsigned SCALAR
        accessor that fits its buffer and names only vertices 0 to ``n_vert - 1``."""
        if _is_int(i) and (i, n_vert) in self.indices:
            return self.doc["accessors"][i]["count"]
        base, sparse, n = self.accessor(i, f"{who} indices", ("SCALAR",), _INDEX_TYPES,
                                        packed=True)
        if n:
            top = int(base.max()) if base is not None else 0
            if sparse is not None:
                top = max(top, int(sparse[1].max()))
            if top >= n_vert:
                self.bad_index(base, sparse, n, n_vert, i, who)
        self.indices.add((i, n_vert))
        return n

    def bad_index(self, base, sparse, n, n_vert, i, who) -> None:
        values = np.zeros(n, np.int64) if base is None else base[:, 0].astype(np.int64)
        if sparse is not None:
            values[sparse[0]] = sparse[1][:, 0]
        k = int(np.flatnonzero(values >= n_vert)[0])
        self.fail(f"{who}: index {k} (triangle {k // 3}) of accessor {i} names vertex "
                  f"{int(values[k])}, but POSITION has {n_vert} vertices (0 to {n_vert - 1}).")

    def attribute(self, i, n_vert: int, who: str) -> None:
        """Another vertex attribute: as many elements as POSITION, inside its buffer."""
        acc = self.item("accessors", i, who)
        n = self.num(acc, "count", f"accessor {i} ({who})")
        if n != n_vert:
            self.fail(f"{who} (accessor {i}) has {n} elements but POSITION has {n_vert}.")
        if (i, n) not in self.spans:
            self.accessor(i, who, tuple(_GL_NCOMP), tuple(_GL_DTYPES), read=False)

    # -------------------------------------------------------------------- accessors

    def accessor(self, i, who: str, types: tuple, comps: tuple, read: bool = True,
                 packed: bool = False):
        """(base (count, ncomp) view or None where the accessor has no bufferView (zeros),
        sparse (indices, (n, ncomp) values) or None, count) of accessor ``i``, every byte
        checked to lie inside its bufferView and buffer. ``read=False``: bounds only;
        ``packed``: no byteStride allowed (index data)."""
        acc = self.item("accessors", i, who)
        what = f"accessor {i} ({who})"
        ctype, atype = acc.get("componentType"), acc.get("type")
        if not (_is_int(ctype) and ctype in comps and isinstance(atype, str)
                and atype in types):
            want = " or ".join(_GL_NAMES[c] for c in comps[:5]) + " " + "/".join(types[:4])
            got = _GL_NAMES.get(ctype, ctype) if _is_int(ctype) else ctype
            self.fail(f"{what} is {got} {atype}; it must be {want}.")
        count = self.num(acc, "count", what)
        dt = np.dtype("<" + _GL_DTYPES[ctype])
        ncomp = _GL_NCOMP[atype]
        elem = dt.itemsize * ncomp
        if atype.startswith("MAT"):                 # each column padded to 4 bytes
            cols = int(atype[3])
            elem = cols * (-(-cols * dt.itemsize // 4) * 4)
        base = None
        if "bufferView" in acc:
            off = self.num(acc, "byteOffset", what, 0)
            base = self.span(acc["bufferView"], off, count, dt, ncomp, elem, what,
                             elem if packed else None, read)
        sparse = self.sparse(acc["sparse"], count, dt, ncomp, what, read) \
            if "sparse" in acc else None
        self.spans.add((i, count))
        return base, sparse, count

    def sparse(self, sp, count: int, dt, ncomp: int, what: str, read: bool):
        swhat = f"the sparse part of {what}"
        if not isinstance(sp, dict) or not isinstance(sp.get("indices"), dict) \
                or not isinstance(sp.get("values"), dict):
            self.fail(f"{swhat} has no indices and values objects.")
        n = self.num(sp, "count", swhat, lo=1)
        if n > count:
            self.fail(f"{swhat} replaces {n} elements, but the accessor has {count}.")
        ind, val = sp["indices"], sp["values"]
        ictype = ind.get("componentType")
        if not (_is_int(ictype) and ictype in _INDEX_TYPES):
            self.fail(f"{swhat} has indices of componentType {ictype!r}; they must be "
                      "UNSIGNED_BYTE, UNSIGNED_SHORT or UNSIGNED_INT.")
        it = np.dtype("<" + _GL_DTYPES[ictype])
        rows = self.span(ind.get("bufferView"), self.num(ind, "byteOffset", swhat, 0), n, it,
                         1, it.itemsize, f"{swhat} (indices)", it.itemsize, read)
        values = self.span(val.get("bufferView"), self.num(val, "byteOffset", swhat, 0), n,
                           dt, ncomp, dt.itemsize * ncomp, f"{swhat} (values)",
                           dt.itemsize * ncomp, read)
        if not read:
            return None
        rows = rows[:, 0]
        if int(rows.max()) >= count:
            k = int(np.flatnonzero(rows >= count)[0])
            self.fail(f"{swhat} replaces element {int(rows[k])}, but the accessor has {count} "
                      f"(0 to {count - 1}).")
        return rows, values

    def span(self, v, offset: int, count: int, dt, ncomp: int, elem: int, what: str,
             stride, read: bool):
        """(count, ncomp) view of ``count`` elements of ``elem`` bytes at ``offset`` in
        bufferView ``v`` (its byteStride, else tightly packed; ``stride``: indices and sparse
        data, which must be packed), after checking that all of them lie inside the view and
        the view inside its buffer."""
        bv = self.item("bufferViews", v, what)
        vwhat = f"bufferView {v}"
        data = self.buffer(bv.get("buffer"), vwhat)
        start = self.num(bv, "byteOffset", vwhat, 0)
        length = self.num(bv, "byteLength", vwhat, lo=1)
        if start + length > len(data):
            self.fail(f"{vwhat} spans bytes {start} to {start + length} of buffer "
                      f"{bv['buffer']}, which has {len(data)} bytes: it points past the end.",
                      _AGAIN)
        if stride is None:
            stride = self.num(bv, "byteStride", vwhat, elem, lo=1)
        elif bv.get("byteStride", stride) != stride:
            self.fail(f"{vwhat} has byteStride {bv['byteStride']!r}, but {what} must be "
                      "tightly packed (no byteStride).")
        if stride < elem:
            self.fail(f"{vwhat} has byteStride {stride}, less than one element of {what} "
                      f"({elem} bytes).")
        need = offset + stride * (count - 1) + elem if count else 0
        if need > length:
            self.fail(f"{what} needs {need} bytes of {vwhat} (byteOffset {offset}, {count} "
                      f"elements of {elem} bytes every {stride}), which has {length}: it "
                      "points past the end.", _AGAIN)
        if not read:
            return None
        return np.ndarray((count, ncomp), dt, buffer=data, offset=start + offset,
                          strides=(stride, dt.itemsize))

    # -------------------------------------------------------------------- buffers

    def buffer(self, b, who: str) -> memoryview:
        """The bytes of buffer ``b`` (the GLB's BIN chunk, a base64 data: URI or a file in
        the glTF's folder), no more than its byteLength."""
        if _is_int(b) and b in self.buffers:
            return self.buffers[b]
        buf = self.item("buffers", b, who)
        declared = self.num(buf, "byteLength", f"buffer {b}", lo=1)
        uri = buf.get("uri")
        if uri is None:
            ext = buf.get("extensions", {})
            if isinstance(ext, dict) and _MESHOPT in ext:
                self.fail(f"buffer {b} is a meshopt fallback with no data ({_MESHOPT}).",
                          _UNCOMPRESSED)
            if b != 0 or self.blob is None:
                self.fail(f"buffer {b} has no uri and no GLB binary chunk holds it.")
            data = self.blob
        elif not isinstance(uri, str):
            self.fail(f"buffer {b} has uri {uri!r}, which is not text.")
        elif uri.startswith("data:"):
            data = self.data_uri(uri, b)
        else:
            data = self.buffer_file(uri, b)
        if declared > len(data):
            self.fail(f"buffer {b} declares {declared} bytes but holds {len(data)} "
                      "(truncated).", _AGAIN)
        self.buffers[b] = memoryview(data)[:declared]
        return self.buffers[b]

    def data_uri(self, uri: str, b: int) -> bytes:
        head, _, payload = uri.partition(",")
        if not head.endswith(";base64"):
            self.fail(f"buffer {b} has a data: URI that is not base64 ({head[:40]!r}).")
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            self.fail(f"buffer {b} has a data: URI whose base64 text is damaged.", _AGAIN)

    def buffer_file(self, uri: str, b: int) -> bytes:
        name = unquote(uri)
        norm = name.replace("\\", "/")
        parts = norm.split("/")
        if not norm.strip() or norm.startswith("/") or _SCHEME.match(norm) or ".." in parts \
                or "\x00" in norm:
            self.fail(f"buffer {b} has uri '{uri}', which points outside the folder of the "
                      "glTF file (an absolute path, a drive, a URL or a '..' component): it is "
                      "not read.", "Keep the glTF's .bin files in its folder and name them "
                      "by relative paths, or export a .glb.")
        full = os.path.join(self.folder, *[p for p in parts if p not in ("", ".")])
        try:
            with open(full, "rb") as f:
                return f.read()
        except FileNotFoundError:
            self.fail(f"buffer {b}'s file '{name}' ({full}) does not exist.",
                      "Copy the .bin file that came with the .gltf into its folder, or "
                      "export a .glb.")
        except OSError as e:
            self.fail(f"buffer {b}'s file '{name}' ({full}) cannot be read "
                      f"({e.strerror or e}).", "Check the file and its permissions.")
