"""crdesign compare: two seeded runs side by side."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

CRDESIGN = Path(sys.executable).with_name("crdesign")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([CRDESIGN, *args], capture_output=True, text=True, timeout=600)


def test_compare_two_seeds(tmp_path):
    dirs = []
    for seed in ("1", "2"):
        out = tmp_path / f"s{seed}"
        proc = run("optimize", "mobile_platform", "--population", "8", "--generations", "2",
                   "--workers", "1", "--quiet", "--seed", seed, "--out", str(out))  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        dirs.append(out)
    png = tmp_path / "cmp.png"
    proc = run("compare", *map(str, dirs), "--out", str(png), "--json")
    assert proc.returncode == 0, proc.stderr
    table = json.loads(proc.stdout)
    assert table["runs"] == ["s1", "s2"] and table["differ"] == ["seed"]
    rows = {r[0]: r[1:] for r in table["rows"]}
    assert rows["seed"] == [1, 2]
    res = [json.loads((d / "result.json").read_text()) for d in dirs]
    assert rows["objective (cm)"] == [r["best"]["objective"] for r in res]
    assert rows["l_t3 cm"] == [r["best"]["lengths"]["l_t3"] for r in res]
    assert rows["reachability %"] == [100 * r["best"]["reachability"] for r in res]
    assert png.stat().st_size > 10_000
    text = run("compare", *map(str, dirs), "--out", str(png)).stdout
    assert text.splitlines()[0].split() == ["s1", "s2"]
    bad = run("compare", str(dirs[0]), str(tmp_path / "nowhere"), "--out", str(png))
    assert bad.returncode == 2 and "result.json is missing" in bad.stderr
