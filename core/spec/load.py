"""Reading problem files (YAML or JSON, a built-in name) and the messages of their errors."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pydantic
import yaml

from core.problem import Problem
from core.problem import builtins as problems

from .problem import ProblemSpec


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's floats: plain 1e3 and 2E-1 are numbers, as in
    JSON, not strings (YAML 1.1 needs a dot). Quoted "8" stays a string and is refused."""


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_spec(path: str | Path) -> ProblemSpec:
    """Read a problem file: JSON for .json, YAML otherwise. Unreadable or unparsable files
    raise ValueError; an invalid spec raises pydantic.ValidationError (also a ValueError).
    A relative workspace.stl is resolved against the file's directory by to_problem()."""
    path = Path(path)
    spec = ProblemSpec.model_validate(read_problem_file(path))
    spec._base_dir = path.resolve().parent
    return spec


def read_problem_file(path: Path) -> dict[str, Any]:
    """The fields a problem file holds, not yet validated; ValueError for a file that cannot
    be read or parsed, or that holds no mapping."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ValueError(f"problem file not found: {path}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read problem file {path}: {exc}") from exc
    data: Any
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(
                f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
            ) from exc
    else:
        try:
            data = yaml.load(text, Loader=_YamlLoader)
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: invalid YAML: {exc}") from exc
    if data is None:
        raise ValueError(f"{path}: the problem file is empty")
    if not isinstance(data, dict):
        raise ValueError(
            f"{path}: a problem file must hold a mapping of fields (name, workspace, robot, "
            f"...), got {type(data).__name__}"
        )
    return data


def problem_from_arg(arg: str) -> Problem:
    """A Problem from a built-in name or the path of a YAML/JSON problem file; every failure
    raises ValueError with a user-facing message (validation errors one per line)."""
    if arg in problems.NAMES:
        return problems.builtin(arg)
    return spec_from_arg(arg).to_problem()


def spec_from_arg(arg: str) -> ProblemSpec:
    """The spec of a built-in name or of a YAML/JSON problem file; failures raise ValueError
    as problem_from_arg's do."""
    if arg in problems.NAMES:
        return ProblemSpec.builtin(arg)
    path = Path(arg).expanduser()
    if not path.is_file():
        raise ValueError(
            f"unknown problem {arg!r}: not a built-in problem "
            f"({', '.join(problems.NAMES)}) nor an existing problem file"
        )
    try:
        return load_spec(path)
    except pydantic.ValidationError as exc:
        raise ValueError(f"invalid problem file {path}:\n{format_validation_error(exc)}") from exc


def format_validation_error(
    exc: pydantic.ValidationError, names: dict[str, str] | None = None
) -> str:
    """One "field.path: message" line per error, e.g.
    "robot.joints.0.r_min: Input should be greater than 0". names : what to call a
    top-level field instead (a command-line option, say)."""
    lines = []
    for err in exc.errors():
        parts = [str(part) for part in err["loc"]]
        if parts and names and parts[0] in names:
            parts[0] = names[parts[0]]
        loc = ".".join(parts) or "(spec)"
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        if err["type"] == "extra_forbidden" and exc.title == ProblemSpec.__name__:
            msg += _did_you_mean(err["loc"])
        lines.append(f"{loc}: {msg}")
    return "\n".join(lines)


def _did_you_mean(loc: tuple[Any, ...]) -> str:
    """The hint after a misspelt field of a problem file ("; did you mean 'pitch'?"), from
    the fields the spec has at that place; empty when none is close."""
    import difflib
    import typing

    model: type[pydantic.BaseModel] = ProblemSpec
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return ""
        # the model inside Optional[...], list[...] or a union with plain values
        found = [
            t
            for t in (field.annotation, *typing.get_args(field.annotation))
            for t in (t, *typing.get_args(t))
            if isinstance(t, type) and issubclass(t, pydantic.BaseModel)
        ]
        if not found:
            return ""
        model = found[0]
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""
