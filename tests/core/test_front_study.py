"""A front study: seeded runs per front algorithm, each saved as it finishes, scored by
hypervolume against one reference point, with p-values against pymoo's NSGA-II defaults."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from core.problem.builtins import builtin
from core.run import front_study as fs
from core.run.front import DEFAULT_FRONT_ALGORITHM, hypervolume


def test_summarise_scores_every_front_against_one_reference_point():
    a = [np.array([[1.0, 4.0], [2.0, 2.0]]), np.array([[1.5, 3.0]]), np.zeros((0, 2))]
    b = [np.array([[1.0, 3.0], [3.0, 1.0]]), np.array([[0.5, 2.0]]), np.array([[1.0, 1.0]])]
    runs = {
        "nsga2": [
            {"front_minimised": f.tolist(), "front_size": len(f), "wall_seconds": 2.0} for f in a
        ],
        "x": [
            {"front_minimised": f.tolist(), "front_size": len(f), "wall_seconds": 4.0} for f in b
        ],
    }
    s = fs.summarise(runs, 2)
    # the union's worst values (3, 4) plus 5 % of its range (2.5, 3)
    assert s["reference_point"] == pytest.approx([3.125, 4.15])
    assert s["reference"] == "nsga2"
    ref = np.array(s["reference_point"])
    for alg, fronts in (("nsga2", a), ("x", b)):
        hv = [hypervolume(f, ref) for f in fronts]
        t = s["table"][alg]
        assert t["hypervolume"] == pytest.approx(hv)
        assert t["mean"] == pytest.approx(np.mean(hv))
        assert t["median"] == pytest.approx(np.median(hv))
        assert t["sd"] == pytest.approx(np.std(hv, ddof=1))
    assert s["table"]["nsga2"]["hypervolume"][2] == 0.0  # an empty front has none
    x, n = s["table"]["x"], s["table"]["nsga2"]
    assert x["welch_p"] == pytest.approx(
        stats.ttest_ind(x["hypervolume"], n["hypervolume"], equal_var=False).pvalue
    )
    assert x["mann_whitney_p"] == pytest.approx(
        stats.mannwhitneyu(x["hypervolume"], n["hypervolume"]).pvalue
    )
    assert x["mann_whitney_greater_p"] == pytest.approx(
        stats.mannwhitneyu(x["hypervolume"], n["hypervolume"], alternative="greater").pvalue
    )
    assert n["welch_p"] is None  # the reference is not tested against itself
    assert (n["front_size_mean"], n["wall_seconds_per_run"]) == (1.0, 2.0)
    assert x["front_size_mean"] == pytest.approx(4 / 3)


@pytest.mark.timeout(60)
def test_a_tiny_study_saves_its_runs_resumes_and_writes_its_table(tmp_path, capsys, monkeypatch):
    from api.cli import main

    out = tmp_path / "study"
    args = [
        "study",
        "mobile_platform",
        "--objectives",
        "total_length,reach",
        "--seeds",
        "2",
        "--population",
        "8",
        "--generations",
        "2",
        "--out",
        str(out),
    ]
    assert main(args) == 0, capsys.readouterr().err
    names = ["nsga2", DEFAULT_FRONT_ALGORITHM]  # the default study: the reference and the default
    saved = sorted(p.name for p in (out / "runs").iterdir())
    assert saved == sorted(f"{a}-{r:02d}.json" for a in names for r in range(2))
    s = json.loads((out / "study.json").read_text())
    assert list(s["table"]) == names and s["objectives"] == ["total_length", "reach"]
    # the reference point is beyond every saved front point, in every objective
    ref = np.array(s["reference_point"])
    for f in (out / "runs").iterdir():
        run = json.loads(f.read_text())
        assert run["evaluations"] == 16 and run["settings"]["population"] == 8
        F = np.asarray(run["front_minimised"]).reshape(-1, 2)
        assert run["front_size"] == len(F) and np.all(F < ref)
        # reach is stored negated (minimised): between -100 and -alpha
        assert np.all((-100.0 <= F[:, 1]) & (F[:, 1] <= -builtin("mobile_platform").alpha))
    table = (out / "study.md").read_text()
    assert "| nsga2 | 2 |" in table and f"| {DEFAULT_FRONT_ALGORITHM} | 2 |" in table
    assert "Mann-Whitney p vs nsga2" in table and (out / "study.png").stat().st_size > 0
    assert table in capsys.readouterr().out

    # a second call finds every run saved and runs none again: the same summary
    def no_run(*a, **kw):
        raise AssertionError("a saved run was run again")

    monkeypatch.setattr(fs, "front_values", no_run)
    assert main(args) == 0
    assert json.loads((out / "study.json").read_text()) == s
    # a saved run of other settings is not reused
    with pytest.raises(AssertionError, match="run again"):
        main([*args[:-2], "--seed", "1", "--out", str(out)])
