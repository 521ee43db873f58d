"""Imported by the build processes' forkserver (api.builds): one tiny build of each kind
loads the compiled kernels there, so every build process forks with them ready and its
first real build is not charged their loading against the time limit."""

from __future__ import annotations

import trimesh

from core.spec import ProblemSpec


def warm() -> None:
    try:
        box = trimesh.creation.box(extents=(10.0, 10.0, 10.0)).export(file_type="stl")
        from core.workspace import Workspace

        Workspace.from_stl(box, pitch=2.0)
        spec = {"workspace": {"points": [[0.0, 0.0, 30.0], [5.0, 0.0, 30.0]], "pitch": 1.0}}
        ProblemSpec.model_validate(spec).to_problem(allow_paths=False)
        ProblemSpec.builtin("mobile_platform").to_problem(allow_paths=False)
    except Exception:  # a cold start is only slower; the builds report their own errors
        pass


warm()
