"""A PLY reader in numpy: ``binary_little_endian``, ``binary_big_endian`` and ``ascii``, any elements and
properties, list properties (fast path when every list has the same length, as triangle faces do).

Used for MP3D ``<scan>_semantic.ply`` (vertex ``float x,y,z`` + ``uchar red,green,blue``; face
``list uchar int vertex_indices`` + ``int object_id``) and ``house_segmentations/<scan>.ply`` (face
``material_id/segment_id/category_id``, also spelt ``face_material/face_segment/face_category``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ltrrie.core.errors import InputError

_END_HEADER = re.compile(rb"^end_header[ \t]*\r?$", re.MULTILINE)

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
    "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}


@dataclass
class _Prop:
    name: str
    dtype: str
    count_dtype: str | None = None  # list property: the count's type


@dataclass
class _Element:
    name: str
    count: int
    props: list
    line: int


def _header(path: Path, data: bytes):
    m = _END_HEADER.search(data)  # the line 'end_header', not the word inside a comment
    end = m.start() if m else -1
    if not data.startswith(b"ply") or end < 0:
        raise InputError(path, "not a PLY file (no 'ply' magic or no end_header)")
    nl = data.find(b"\n", end)
    if nl < 0:
        raise InputError(path, "truncated PLY: nothing after end_header")
    fmt, elements = None, []
    for n, line in enumerate(data[:end].decode("ascii", "replace").splitlines(), 1):
        t = line.split()
        if not t or t[0] in ("ply", "comment", "obj_info"):
            continue
        if t[0] == "format":
            fmt = t[1] if len(t) > 1 else None
        elif t[0] == "element":
            try:
                elements.append(_Element(t[1], int(t[2]), [], n))
            except (IndexError, ValueError):
                raise InputError(path, f"bad element line {line!r}", n) from None
        elif t[0] == "property":
            if not elements:
                raise InputError(path, "property before any element", n)
            try:
                if t[1] == "list":
                    elements[-1].props.append(_Prop(t[4], _TYPES[t[3]], _TYPES[t[2]]))
                else:
                    elements[-1].props.append(_Prop(t[2], _TYPES[t[1]]))
            except (IndexError, KeyError):
                raise InputError(path, f"bad property line {line!r}", n) from None
        else:
            raise InputError(path, f"unknown header line {line!r}", n)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(path, f"unsupported PLY format {fmt!r}")
    return fmt, elements, nl + 1


def read_ply(path) -> dict[str, dict[str, np.ndarray]]:
    """{element: {property: array}}; a list property of constant length k comes back as (N, k), otherwise
    as an object array of 1-D arrays."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    data = path.read_bytes()
    fmt, elements, start = _header(path, data)
    if fmt == "ascii":
        return _read_ascii(path, data[start:], elements)
    bo = "<" if fmt == "binary_little_endian" else ">"
    out, pos = {}, start
    for el in elements:
        out[el.name], pos = _read_binary_element(path, data, pos, el, bo)
    return out


def _read_binary_element(path, data, pos, el: _Element, bo: str):
    if el.count == 0:
        return {p.name: np.zeros(0, bo + p.dtype) for p in el.props}, pos
    lists = [p for p in el.props if p.count_dtype]
    if not lists:
        dt = np.dtype([(p.name, bo + p.dtype) for p in el.props])
        return _structured(path, data, pos, el, dt)
    # fast path: guess every list has the length of the first one, then verify the counts
    fields, off = [], pos
    for p in el.props:
        if p.count_dtype:
            if off + np.dtype(p.count_dtype).itemsize > len(data):
                raise InputError(path, f"truncated PLY: element {el.name!r} ends early")
            k = int(np.frombuffer(data, bo + p.count_dtype, 1, off)[0])
            fields += [(f"__n_{p.name}", bo + p.count_dtype), (p.name, bo + p.dtype, (k,))]
            off += np.dtype(p.count_dtype).itemsize + k * np.dtype(p.dtype).itemsize
        else:
            fields.append((p.name, bo + p.dtype))
            off += np.dtype(p.dtype).itemsize
    dt = np.dtype(fields)
    if pos + dt.itemsize * el.count <= len(data):
        arr = np.frombuffer(data, dt, el.count, pos)
        if all((arr[f"__n_{p.name}"] == dt[p.name].shape[0]).all() for p in lists):
            return {p.name: np.ascontiguousarray(arr[p.name]) for p in el.props}, pos + dt.itemsize * el.count
    return _read_binary_varlist(path, data, pos, el, bo)


def _structured(path, data, pos, el, dt):
    end = pos + dt.itemsize * el.count
    if end > len(data):
        have = (len(data) - pos) // dt.itemsize
        raise InputError(path, f"truncated PLY: element {el.name!r} should have {el.count} entries, "
                               f"the file holds {max(have, 0)}")
    arr = np.frombuffer(data, dt, el.count, pos)
    return {n: np.ascontiguousarray(arr[n]) for n in dt.names}, end


def _read_binary_varlist(path, data, pos, el, bo):
    cols = {p.name: [] for p in el.props}
    mv = memoryview(data)
    try:
        for _ in range(el.count):
            for p in el.props:
                if p.count_dtype:
                    cdt = np.dtype(bo + p.count_dtype)
                    k = int(np.frombuffer(mv, cdt, 1, pos)[0])
                    pos += cdt.itemsize
                    vdt = np.dtype(bo + p.dtype)
                    cols[p.name].append(np.frombuffer(mv, vdt, k, pos).copy())
                    pos += k * vdt.itemsize
                else:
                    vdt = np.dtype(bo + p.dtype)
                    cols[p.name].append(np.frombuffer(mv, vdt, 1, pos)[0])
                    pos += vdt.itemsize
    except ValueError:
        raise InputError(path, f"truncated PLY: element {el.name!r} ends early") from None
    out = {}
    for p in el.props:
        if p.count_dtype:
            a = np.empty(el.count, object)
            a[:] = cols[p.name]
            out[p.name] = a
        else:
            out[p.name] = np.array(cols[p.name], dtype=p.dtype)
    return out, pos


def _read_ascii(path, body: bytes, elements):
    lines = body.decode("ascii", "replace").splitlines()
    out, li = {}, 0
    for el in elements:
        cols = {p.name: [] for p in el.props}
        for _ in range(el.count):
            while li < len(lines) and not lines[li].strip():
                li += 1
            if li >= len(lines):
                raise InputError(path, f"truncated PLY: element {el.name!r} ends early")
            t, k = lines[li].split(), 0
            try:
                for p in el.props:
                    if p.count_dtype:
                        n = int(t[k])
                        cols[p.name].append(np.array(t[k + 1:k + 1 + n], dtype=p.dtype))
                        k += 1 + n
                    else:
                        cols[p.name].append(t[k])
                        k += 1
            except (IndexError, ValueError):
                raise InputError(path, f"bad {el.name} entry {lines[li]!r}") from None
            li += 1
        res = {}
        for p in el.props:
            if p.count_dtype:
                lens = {len(v) for v in cols[p.name]}
                if len(lens) == 1:
                    res[p.name] = np.stack(cols[p.name]) if cols[p.name] else np.zeros((0, 3), p.dtype)
                else:
                    a = np.empty(el.count, object)
                    a[:] = cols[p.name]
                    res[p.name] = a
            else:
                res[p.name] = np.array(cols[p.name], dtype=p.dtype)
        out[el.name] = res
    return out


def triangles(path, face_lists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) triangles from a face list property, and for each triangle the index of its source face
    (polygons are fanned)."""
    if face_lists.dtype != object:
        if face_lists.ndim != 2 or face_lists.shape[1] < 3:
            raise InputError(path, "faces with fewer than 3 vertices")
        k = face_lists.shape[1]
        if k == 3:
            return face_lists.astype(np.int64), np.arange(len(face_lists))
        tri = np.concatenate([face_lists[:, [0, j, j + 1]] for j in range(1, k - 1)])
        src = np.tile(np.arange(len(face_lists)), k - 2)
        return tri.astype(np.int64), src
    tris, src = [], []
    for i, f in enumerate(face_lists):
        for j in range(1, len(f) - 1):
            tris.append((f[0], f[j], f[j + 1]))
            src.append(i)
    return np.array(tris, np.int64).reshape(-1, 3), np.array(src, np.int64)
