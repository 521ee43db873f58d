"""The file formats are one list each (core.workspace.filetypes, core.handoff.formats): the
help strings are made from them and the docs that name them in prose are checked here."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from core.handoff.formats import FORMATS as EXPORT_FORMATS
from core.workspace.filetypes import FORMATS, MESH_FORMATS, SUFFIXES, mesh_names, words

ROOT = Path(__file__).resolve().parents[2]


def _paragraph(path: str, start: str) -> str:
    """The paragraph (or list item) of a doc that begins with start."""
    text = (ROOT / path).read_text(encoding="utf-8")
    at = text.index(start)
    end = re.search(r"\n\s*\n|\n- ", text[at + 1 :])
    return text[at : at + 1 + end.start()] if end else text[at:]


def test_words():
    assert words(["a"]) == "a"
    assert words(["a", "b", "c"]) == "a, b or c"
    assert mesh_names("and") == "STL, OBJ, PLY, OFF, GLB and STEP"


def test_every_format_has_a_suffix():
    assert set(SUFFIXES.values()) == set(FORMATS)
    assert set(MESH_FORMATS) == set(FORMATS) - {"csv"}


@pytest.mark.parametrize(
    ("path", "start"),
    [
        ("README.md", "`workspace.file` takes a mesh"),
        ("docs/METHOD.md", "- Formats, detected from the content"),
        ("core/workspace/__init__.py", "- :func:`read_file`"),
    ],
)
def test_the_docs_name_every_read_format(path, start):
    prose = _paragraph(path, start)
    for k in MESH_FORMATS:
        assert re.search(rf"\b{FORMATS[k]}\b", prose), (path, FORMATS[k])
    assert "CSV" in prose


def test_the_readme_names_every_export_format():
    prose = _paragraph("README.md", "- **The robot as CAD**")
    for k in EXPORT_FORMATS:
        assert f"`{k}`" in prose or f"--format {k}" in prose, k


def test_the_help_strings_come_from_the_lists():
    from core.spec import ObstacleSpec, WorkspaceSpec

    for model in (WorkspaceSpec, ObstacleSpec):
        assert mesh_names() in (model.model_fields["file"].description or "")
    from api.schemas import WorkspacePublic

    assert WorkspacePublic.model_fields["format"].description == f"{words(FORMATS)}."
