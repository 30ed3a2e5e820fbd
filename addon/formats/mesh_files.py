"""What Blender's mesh importers do not refuse: checks of PLY and OBJ files before import.

Blender's PLY reader turns a NaN coordinate into (0, 0, 0) and drops a face that names a
vertex the file does not have; its OBJ reader does the same with faces. Both would give a
survey a silently different surface. :func:`check_mesh_file` reads the vertices and faces
itself (PLY ASCII and binary, OBJ) and raises SurveyError naming the file and, for text, the
line. glTF files are left to Blender's importer, which validates their accessors.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import SurveyError

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_FIX = "Export the mesh again from the reconstruction software."


def check_mesh_file(path: str) -> None:
    """SurveyError for a PLY or OBJ file with a non-finite vertex coordinate or a face that
    names a vertex it does not have (other formats: nothing is checked here)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".ply":
        _check_ply(path)
    elif ext == ".obj":
        _check_obj(path)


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
    uniform = np.dtype([("n", ct), ("v", it, (first,))] + [(k, rest[k]) for k in rest.names])
    if pos + uniform.itemsize * n_faces <= len(data):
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
