"""The STL reader (binary or ASCII) that needs no mesh library: exact vertices, one face per
record."""

from __future__ import annotations

import io

import numpy as np
import trimesh

from .limits import STL_RECORD


def parse_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 vertices and (F, 3) int64 faces of a binary or ASCII STL."""
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    # Binary STL: the triangle count in the header matches the file size exactly.
    if n >= 0 and len(data) == 84 + 50 * n:
        return _binary_records(data, n)
    # ASCII STL is text without NULs; binary records nearly always hold some
    try:
        text: str | None = None if b"\0" in data else data.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or not text[:4096].lstrip().lower().startswith("solid"):
        # Not ASCII STL text. Binary STLs may start their free-form header with "solid" and
        # some writers pad the records: take the records the header counts.
        if n >= 0 and len(data) > 84 + 50 * n:
            return _binary_records(data, n)
        why = (
            f"; read as binary, its header counts {n} triangles ({84 + 50 * n} bytes) but "
            f"the file has {len(data)} bytes"
            if n >= 0 and text is None
            else ""
        )
        raise ValueError(
            "not an STL file: expected a binary STL (80-byte header, triangle count, records) "
            f"or an ASCII STL starting with 'solid'{why}"
        )
    try:
        # decoded here: trimesh would guess other encodings with an optional module
        loaded = trimesh.exchange.stl.load_stl_ascii(io.StringIO(text))
    except Exception as exc:  # trimesh raises assorted types on malformed text
        raise ValueError(f"not an STL file: the ASCII STL could not be parsed ({exc})") from exc
    parts = [loaded] if "vertices" in loaded else list(loaded.get("geometry", {}).values())
    if not parts:
        if "endsolid" in text.lower():
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        raise ValueError("not an STL file: no 'endsolid' found in the ASCII STL")
    vertices_list, faces_list, base = [], [], 0
    for part in parts:
        v = np.asarray(part["vertices"], dtype=np.float64).reshape(-1, 3)
        f = np.asarray(part["faces"], dtype=np.int64).reshape(-1, 3)
        vertices_list.append(v)
        faces_list.append(f + base)
        base += len(v)
    return np.concatenate(vertices_list), np.concatenate(faces_list)


def _binary_records(data: bytes, n: int) -> tuple[np.ndarray, np.ndarray]:
    rec = np.frombuffer(data, dtype=STL_RECORD, count=n, offset=84)
    vertices = rec["vertices"].reshape(-1, 3).astype(np.float64)
    return vertices, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
