"""The shared vocabulary: job states, objectives with their units, algorithms and modes, the
workspace files' formats, units and pitch, so that clients (the web page among them) render
them without keeping a copy."""

from __future__ import annotations

from typing import get_args

from fastapi import APIRouter

from api.deps import Owner
from api.schemas import MetaPublic, ObjectivePublic, ServiceMode, WorkspaceMetaPublic
from core import workspace
from core.optim import ALGORITHMS, DEFAULT_ALGORITHM
from core.problem import DEFAULT_OBJECTIVE, OBJECTIVES
from core.reachability import DEFAULT_MODE
from worker.states import FINAL, STATES

router = APIRouter(prefix="/v1/meta", tags=["meta"])


@router.get("")
def read_meta(owner: Owner) -> MetaPublic:
    """Names and units every client of this service shares."""
    return MetaPublic(
        job_states=list(STATES),
        final_states=list(FINAL),
        objectives=[
            ObjectivePublic(
                name=o.name,
                unit=o.unit,
                description=o.description,
                select_applies=o.select_applies,
            )
            for o in OBJECTIVES.values()
        ],
        default_objective=DEFAULT_OBJECTIVE,
        algorithms=list(ALGORITHMS),
        default_algorithm=DEFAULT_ALGORITHM,
        modes=list(get_args(ServiceMode)),
        default_mode=DEFAULT_MODE,
        workspace=WorkspaceMetaPublic(
            formats=workspace.FORMATS,
            suffixes=list(workspace.SUFFIXES),
            units=list(workspace.UNITS),
            default_units=workspace.DEFAULT_UNITS,
            step_units=workspace.STEP_UNITS,
            default_pitch=workspace.DEFAULT_PITCH,
            min_pitch=workspace.MIN_PITCH,
            max_pitch=workspace.MAX_PITCH,
        ),
    )
