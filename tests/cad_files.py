"""Test support: CAD files made in the tests, STEP above all (cascadio reads STEP but does not
write it), and copies of a mesh in every format the workspace reader takes."""

from __future__ import annotations

import numpy as np
import trimesh

from core.problem.builtins import geometry

# SI prefixes of STEP length units, by the unit names of core.workspace.UNITS
STEP_PREFIX = {"mm": ".MILLI.", "cm": ".CENTI.", "m": "$"}


def step_text(mesh: trimesh.Trimesh, units: str = "mm", closed: bool = True) -> str:
    """An ISO 10303-21 (AP214) file of mesh as a faceted B-rep: one planar face per
    triangle (a FACE_SURFACE on a PLANE bounded by a POLY_LOOP), numbers in units. closed:
    a CLOSED_SHELL in a FACETED_BREP solid; else an OPEN_SHELL in a shell-based surface
    model (a surface, not a solid). Coordinates are written in shortest round-trip form."""
    rows: list[str] = []

    def add(entity: str) -> int:
        rows.append(f"#{len(rows) + 1}={entity};")
        return len(rows)

    def point(p) -> int:
        return add("CARTESIAN_POINT('',(" + ",".join(repr(float(v)) for v in p) + "))")

    def direction(d) -> int:
        return add("DIRECTION('',(" + ",".join(repr(float(v)) for v in d) + "))")

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    ids = [point(v) for v in vertices]
    faces = []
    for tri in np.asarray(mesh.faces).tolist():
        a, b, c = vertices[tri]
        normal = np.cross(b - a, c - a)
        x_axis = b - a
        z_dir = direction(normal / np.linalg.norm(normal))
        x_dir = direction(x_axis / np.linalg.norm(x_axis))
        frame = add(f"AXIS2_PLACEMENT_3D('',#{point(a)},#{z_dir},#{x_dir})")
        plane = add(f"PLANE('',#{frame})")
        loop = add("POLY_LOOP('',(" + ",".join(f"#{ids[i]}" for i in tri) + "))")
        bound = add(f"FACE_OUTER_BOUND('',#{loop},.T.)")
        faces.append(add(f"FACE_SURFACE('',(#{bound}),#{plane},.T.)"))
    listed = ",".join(f"#{f}" for f in faces)
    if closed:
        shell = add(f"CLOSED_SHELL('',({listed}))")
        item = add(f"FACETED_BREP('part',#{shell})")
        representation = "FACETED_BREP_SHAPE_REPRESENTATION"
    else:
        shell = add(f"OPEN_SHELL('',({listed}))")
        item = add(f"SHELL_BASED_SURFACE_MODEL('part',(#{shell}))")
        representation = "MANIFOLD_SURFACE_SHAPE_REPRESENTATION"
    length = add(f"( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT({STEP_PREFIX[units]},.METRE.) )")
    angle = add("( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) )")
    solid_angle = add("( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() )")
    accuracy = add(f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),#{length},"
                   "'distance_accuracy_value','confusion accuracy')")  # fmt: skip
    context = add(
        f"( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT((#{accuracy})) "
        f"GLOBAL_UNIT_ASSIGNED_CONTEXT((#{length},#{angle},#{solid_angle})) "
        "REPRESENTATION_CONTEXT('Context #1','3D Context with UNIT and UNCERTAINTY') )"
    )
    origin = add(f"AXIS2_PLACEMENT_3D('',#{point((0, 0, 0))},#{direction((0, 0, 1))},"
                 f"#{direction((1, 0, 0))})")  # fmt: skip
    shape = add(f"{representation}('',(#{origin},#{item}),#{context})")
    app = add("APPLICATION_CONTEXT('core data for automotive mechanical design processes')")
    add(f"APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,"
        f"#{app})")  # fmt: skip
    product_context = add(f"PRODUCT_CONTEXT('',#{app},'mechanical')")
    product = add(f"PRODUCT('part','part','',(#{product_context}))")
    formation = add(f"PRODUCT_DEFINITION_FORMATION('','',#{product})")
    definition_context = add(f"PRODUCT_DEFINITION_CONTEXT('part definition',#{app},'design')")
    definition = add(f"PRODUCT_DEFINITION('design','',#{formation},#{definition_context})")
    definition_shape = add(f"PRODUCT_DEFINITION_SHAPE('','',#{definition})")
    add(f"SHAPE_DEFINITION_REPRESENTATION(#{definition_shape},#{shape})")
    header = (
        "ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('a test part'),'2;1');\n"
        "FILE_NAME('part.step','2026-01-01T00:00:00',(''),(''),'','','');\n"
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n"
    )
    return header + "\n".join(rows) + "\nENDSEC;\nEND-ISO-10303-21;\n"


def copies(mesh: trimesh.Trimesh) -> dict[str, bytes]:
    """mesh (float32-exact vertices) as OBJ, PLY, OFF and GLB, as trimesh writes them."""
    out = {}
    for fmt in ("obj", "ply", "off", "glb"):
        data = mesh.export(file_type=fmt)
        out[fmt] = data.encode() if isinstance(data, str) else data
    return out


def obj_text(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """An OBJ with every vertex coordinate in shortest round-trip form (no rounding)."""
    lines = ["v " + " ".join(repr(float(x)) for x in v) for v in np.asarray(vertices)]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in np.asarray(faces)]
    return ("\n".join(lines) + "\n").encode()


def corrupt(fmt: str, mesh: trimesh.Trimesh) -> bytes:
    """A corrupt file of mesh in each format: cut short, or broken inside."""
    if fmt == "stl":
        return geometry.stl_bytes(mesh)[:600]
    if fmt == "step":
        text = step_text(mesh, "mm")
        return text.replace("CLOSED_SHELL('',(", "CLOSED_SHELL('',((").encode()
    if fmt == "csv":
        return b"x,y,z\n1,2,3\n4,5\n"
    data = copies(mesh)[fmt]
    if fmt == "obj":
        return data.replace(b"f 1", b"f 99", 1)
    return data[: len(data) // 2]


# what the workspace reader says of each corrupt file
CORRUPT_MESSAGES = {
    "stl": "not an STL file: expected a binary STL",
    "obj": "not a valid OBJ file: IndexError",
    "ply": "not a valid PLY file",
    "off": "not a valid OFF file",
    "glb": "not a valid GLB file",
    "step": "not a valid STEP file, or one without a solid: OpenCASCADE read no surface",
    "csv": "CSV point file, line 3: 2 values, expected 3",
}
