"""Studies: same initial population per run index, peers as rows of the same table, p-values
against the default, the evaluator fingerprint, resuming saved runs."""

import dataclasses
import json
from unittest import mock

import numpy as np
import pytest
from scipy import stats

from core.optim import DEFAULT_ALGORITHM, STUDY_ALGORITHMS
from core.problem.builtins import builtin
from core.reachability import MODES
from core.run.study import fingerprint, study

ALGS = ["eda", DEFAULT_ALGORITHM, "pymoo-de"]


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    p = builtin("mobile_platform")
    summary = study(p, ALGS, 3, out, population=8, generations=2, workers=2,
                    progress=lambda s: None)  # fmt: skip
    return p, out, summary


def saved(out, alg, r):
    return json.loads((out / "runs" / f"{alg}-{r:02d}.json").read_text())


def test_every_algorithm_of_a_run_index_starts_from_the_same_population(small_study):
    _, out, _ = small_study
    for r in range(3):
        first = saved(out, ALGS[0], r)["history"][0]
        for alg in ALGS[1:]:
            h = saved(out, alg, r)["history"][0]
            for key in ("best_x", "best_objective", "fitness_min", "fitness_median"):
                assert h[key] == first[key]
            assert saved(out, alg, r)["settings"]["seed"] == r


def test_table_and_p_values_against_the_default_match_scipy(small_study):
    _, out, summary = small_study
    finals = {}
    for alg in ALGS:
        finals[alg] = np.array([saved(out, alg, r)["best"]["objective"] for r in range(3)])
        t = summary["table"][alg]
        assert t["mean"] == pytest.approx(finals[alg].mean())
        assert t["sd"] == pytest.approx(finals[alg].std(ddof=1))
        assert t["peer"] == (alg == "pymoo-de")
    assert summary["reference"] == DEFAULT_ALGORITHM
    assert [(p["a"], p["b"]) for p in summary["pairs"]] == [
        (DEFAULT_ALGORITHM, "eda"), (DEFAULT_ALGORITHM, "pymoo-de")
    ]  # fmt: skip
    for pair in summary["pairs"]:
        a, b = finals[pair["a"]], finals[pair["b"]]
        if np.ptp(np.concatenate([a, b])) == 0:
            continue  # scipy's tests are undefined for identical samples
        assert pair["welch_p"] == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue,
                                                nan_ok=True)  # fmt: skip
        assert pair["mann_whitney_p"] == pytest.approx(
            stats.mannwhitneyu(a, b, alternative="two-sided").pvalue
        )
    md = (out / "study.md").read_text()
    fp = summary["settings"]["fingerprint"]
    assert f"evaluator fingerprint {fp}" in md
    assert f"| eda | 3 (3) | {finals['eda'].mean():.2f} |" in md
    assert "| pymoo-de (peer) | 3 (3) |" in md
    assert f"| {DEFAULT_ALGORITHM} | 3 (3) | {finals[DEFAULT_ALGORITHM].mean():.2f} |" in md
    assert f"Welch p vs {DEFAULT_ALGORITHM}" in md
    assert (out / "study.png").stat().st_size > 0


def test_saved_runs_are_not_run_again(small_study):
    p, out, summary = small_study
    before = {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()}
    said = []
    again = study(p, ALGS, 3, out, population=8, generations=2, workers=2,
                  progress=said.append)  # fmt: skip
    assert said == ["mobile_platform: 9 runs saved, 0 to go"]
    assert {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()} == before
    assert again["table"] == summary["table"]


def test_the_fingerprint_tells_evaluators_apart_and_their_runs_are_not_mixed(small_study):
    p, out, summary = small_study
    fp = summary["settings"]["fingerprint"]
    assert fp == fingerprint(builtin("mobile_platform"), "fast") and len(fp) == 16
    assert fingerprint(p, "paper") != fp
    other = dataclasses.replace(p, sigma=0.5)
    assert fingerprint(other, "fast") != fp
    # IK seeds from a KD tree instead of the FK cells: the probes' fractions and reached
    # targets stay the same, their certificates do not, and the runs would differ
    kd = dataclasses.replace(MODES["fast"], cell_seeds=False)
    with mock.patch.dict(MODES, {"fast": kd}):
        assert fingerprint(p, "fast") != fp
    # a saved run of another evaluator is run again, not reused
    f = out / "runs" / "eda-00.json"
    st = json.loads(f.read_text())
    f.write_text(json.dumps(st | {"fingerprint": "0" * 16}))
    said = []
    study(p, ALGS, 3, out, population=8, generations=2, workers=1, progress=said.append)
    assert said[0] == "mobile_platform: 8 runs saved, 1 to go"
    rerun = json.loads(f.read_text())
    assert rerun["fingerprint"] == fp
    assert {**rerun["best"], "seconds": 0} == {**st["best"], "seconds": 0}


def test_the_default_study_compares_the_default_the_paper_and_the_peers():
    assert STUDY_ALGORITHMS == (DEFAULT_ALGORITHM, "eda", "ga", "cma-es", "pymoo-ga", "pymoo-de")
