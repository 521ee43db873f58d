"""Workspaces: target points from a voxelised watertight mesh or from a point list, and the
reading and placing of the files they come from (limits, placement, formats with its own STL
reader in stl, the closed-mesh checks and inside-test kernels in inside, the Workspace and its
constructors in model).

Two units that every part read from a file uses alike (a workspace, an obstacle):

- :class:`Placement`: where a file's geometry sits in the robot frame. Its numbers are in
  the file's ``units`` (mm, cm, m or in; default cm), times an extra ``scale``; the pose is
  a ``rotation`` (a 3x3 matrix, or intrinsic XYZ Euler angles in degrees through
  :meth:`Placement.from_euler`) and a ``translation`` in cm. Applied in this order: scale
  about the file's origin (units, then scale), rotate, translate (docs/METHOD.md,
  Workspaces and voxelisation).
- :func:`read_file`: a file given as a path or as its bytes, in any of :data:`FORMATS` (STL
  binary or ASCII, OBJ, PLY, OFF, GLB, STEP, CSV points), detected from the content where it
  can be and else from the file name (:func:`detect_format`), placed in the robot frame, cm.
  :func:`load_mesh` adds the checks a closed mesh must pass; :func:`from_file` voxelises it
  (or takes a point file's points) into a :class:`Workspace`.

Every bad input raises ValueError with a message that names the problem and what to change.

Names load on first use (the stub __init__.pyi lists them), so reading the units loads no
mesh library.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
