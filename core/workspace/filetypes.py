"""The file formats a workspace or obstacle may be read from: the one list that the reader,
the problem schema, the service and the command line read (the docs are checked against it).

Light by rule: it imports no numerical library (the command line reads it before the engine
loads)."""

from __future__ import annotations

# The formats read_file understands, with the names its messages use.
FORMATS = {
    "stl": "STL",
    "obj": "OBJ",
    "ply": "PLY",
    "off": "OFF",
    "glb": "GLB",
    "step": "STEP",
    "csv": "CSV point",
}
SUFFIXES = {
    ".stl": "stl",
    ".obj": "obj",
    ".ply": "ply",
    ".off": "off",
    ".glb": "glb",
    ".step": "step",
    ".stp": "step",
    ".csv": "csv",
}
MESH_FORMATS = tuple(k for k in FORMATS if k != "csv")


def words(names, last: str = "or") -> str:
    """names as prose: 'a, b or c'."""
    names = list(names)
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} {last} {names[-1]}"


def mesh_names(last: str = "or") -> str:
    """The mesh formats' names as prose: 'STL, OBJ, PLY, OFF, GLB or STEP'."""
    return words((FORMATS[k] for k in MESH_FORMATS), last)
