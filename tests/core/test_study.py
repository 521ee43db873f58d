"""Studies: same initial population per run index, statistics, resuming saved runs."""

import json

import numpy as np
import pytest
from scipy import stats

from core.problems import builtin
from core.study import study


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    p = builtin("mobile_platform")
    summary = study(p, ["eda", "ga"], 3, out, population=8, generations=2, workers=2,
                    progress=lambda s: None)  # fmt: skip
    return p, out, summary


def test_every_algorithm_of_a_run_index_starts_from_the_same_population(small_study):
    _, out, _ = small_study
    for r in range(3):
        a = json.loads((out / "runs" / f"eda-{r:02d}.json").read_text())
        b = json.loads((out / "runs" / f"ga-{r:02d}.json").read_text())
        ha, hb = a["history"][0], b["history"][0]
        for key in ("best_x", "best_objective", "fitness_min", "fitness_median"):
            assert ha[key] == hb[key]
        assert a["settings"]["seed"] == b["settings"]["seed"] == r


def test_table_and_p_values_match_scipy(small_study):
    _, out, summary = small_study
    finals = {}
    for alg in ("eda", "ga"):
        finals[alg] = np.array([
            json.loads((out / "runs" / f"{alg}-{r:02d}.json").read_text())["best"]["objective"]
            for r in range(3)
        ])  # fmt: skip
        t = summary["table"][alg]
        assert t["mean"] == pytest.approx(finals[alg].mean())
        assert t["sd"] == pytest.approx(finals[alg].std(ddof=1))
    (pair,) = summary["pairs"]
    assert pair["welch_p"] == pytest.approx(
        stats.ttest_ind(finals["eda"], finals["ga"], equal_var=False).pvalue
    )
    assert pair["mann_whitney_p"] == pytest.approx(
        stats.mannwhitneyu(finals["eda"], finals["ga"], alternative="two-sided").pvalue
    )
    md = (out / "study.md").read_text()
    assert "| eda | 3 (3) |" in md and "| eda vs ga |" in md
    assert (out / "study.png").stat().st_size > 0


def test_saved_runs_are_not_run_again(small_study):
    p, out, summary = small_study
    before = {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()}
    said = []
    again = study(p, ["eda", "ga"], 3, out, population=8, generations=2, workers=2,
                  progress=said.append)  # fmt: skip
    assert said == ["mobile_platform: 6 runs saved, 0 to go"]
    assert {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()} == before
    assert again["table"] == summary["table"]
