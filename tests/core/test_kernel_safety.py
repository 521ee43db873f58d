"""Every compiled kernel against absurd input: run in a subprocess, it must exit cleanly.

Numba does not check array bounds, so a NaN or a huge value that turns into a wild index
kills the process (a pool worker, in the service) or silently reads past an array instead of
raising. Each case below feeds one public entry point over a compiled kernel the extreme
values NaN, +-inf, +-1e308, 1e-300, zeros and empty arrays; it passes when every call either
raises ValueError or returns a result whose checks hold. The cases run in one child process
with numba's bounds checking on (restarted after a crash), so an out-of-bounds access fails
the case that made it and nothing else.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

EXTREMES = (np.nan, np.inf, -np.inf, 1e308, -1e308, 1e-300, 0.0)
R_MIN = (10.22, 8.3, 8.3)
LENGTHS = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])


def _frame():
    from core.kinematics import base_frame

    return base_frame([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])


def _poked(base: np.ndarray) -> Iterator[tuple[str, np.ndarray]]:
    """Copies of base with one entry, then every entry, set to each extreme value."""
    for v in EXTREMES:
        one = np.array(base, dtype=float, copy=True)
        one.flat[0] = v
        yield f"first={v!r}", one
        yield f"all={v!r}", np.full_like(np.asarray(base, dtype=float), v)


def _clean(fn: Callable[[], object]) -> object | None:
    """fn's result, or None when it refused its input with ValueError."""
    try:
        return fn()
    except ValueError:
        return None


def _poke_each(
    call: Callable[..., object], arrays: dict[str, np.ndarray], extreme: tuple[str, ...] = ()
) -> None:
    """call with one keyword argument changed at a time: to each poked copy (_poked) of
    arrays[name], then to each extreme value for each name in extreme (_clean: a ValueError
    is a fine answer, anything else fails)."""
    for name, base in arrays.items():
        for _, v in _poked(base):
            _clean(lambda name=name, v=v: call(**{name: v}))
    for name in extreme:
        for v in EXTREMES:
            _clean(lambda name=name, v=v: call(**{name: v}))


# ----------------------------------------------------------------------------- cases


def case_forward() -> None:
    from core.kinematics import forward

    f0 = _frame()
    rng = np.random.default_rng(0)
    k, t = rng.random((5, 3)) / np.asarray(R_MIN), rng.random((5, 3)) * 6.28

    def fk(lengths=LENGTHS, kappa=k, theta=t, pos=f0[0]):
        out = forward(
            lengths=lengths,
            kappa=kappa,
            theta=theta,
            base_position=pos,
            base_tangent=f0[1],
            base_normal=f0[2],
        )
        assert out.shape == (np.shape(kappa)[0], 3)
        return out

    for _, lengths in _poked(LENGTHS):
        _clean(lambda lengths=lengths: fk(lengths=lengths))
    for _, kk in _poked(k):
        _clean(lambda kk=kk: fk(kappa=kk))
        _clean(lambda kk=kk: fk(theta=kk))
    for _, pos in _poked(f0[0]):
        _clean(lambda pos=pos: fk(pos=pos))
    assert fk(kappa=np.zeros((0, 3)), theta=np.zeros((0, 3))).shape == (0, 3)


def case_tips_kernel() -> None:
    """The raw FK kernel refuses mismatched arrays instead of reading past them."""
    from core.kinematics import tips_kernel

    f0 = _frame()
    kT = np.zeros((3, 10))
    for out, kt in (
        (np.empty((5, 3)), kT),  # output too short
        (np.empty((10, 3)), np.zeros((2, 10))),  # fewer joints than lengths
        (np.empty((10, 3)), np.zeros((3, 0))),
    ):
        try:
            tips_kernel(LENGTHS, kt, kT, kT, f0, out)
        except ValueError:
            continue
        assert kt.shape[1] == 0 or out.shape[0] == kt.shape[1]
    for _, v in _poked(kT):
        out = np.empty((10, 3))
        tips_kernel(LENGTHS, v, v, v, f0, out)


def case_tip_and_jacobian() -> None:
    from core.kinematics import tip_and_jacobian

    f0 = _frame()
    for tip, jac in ((np.empty(3), np.empty((3, 2))), (np.empty(1), np.empty((3, 6)))):
        try:
            tip_and_jacobian(LENGTHS, np.zeros(3), np.zeros(3), f0, tip, jac)
            raise AssertionError("mismatched output arrays were accepted")
        except ValueError:
            pass
    try:
        tip_and_jacobian(LENGTHS, np.zeros(2), np.zeros(2), f0, np.empty(3), np.empty((3, 6)))
        raise AssertionError("a configuration of 2 joints was accepted for 3")
    except ValueError:
        pass
    for _, v in _poked(np.full(3, 0.05)):
        tip_and_jacobian(LENGTHS, v, v, f0, np.empty(3), np.empty((3, 6)))
    for _, lengths in _poked(LENGTHS):
        tip_and_jacobian(lengths, np.zeros(3), np.zeros(3), f0, np.empty(3), np.empty((3, 6)))


def _check_reach(r, ws) -> None:
    assert 0.0 <= r.fraction <= 1.0
    assert r.reached.shape == (ws.n_targets,)
    assert r.n_fk + r.n_ik == int(r.reached.sum())
    idx = np.flatnonzero(r.reached)
    assert np.all(np.isfinite(r.kappa[idx])) and np.all(np.isfinite(r.theta[idx]))


def _box_workspace(scale: float = 1.0, pitch: float = 3.0):
    import trimesh

    from core.workspace import Workspace

    mesh = trimesh.creation.box(extents=(30.0 * scale, 15.0 * scale, 24.0 * scale))
    mesh.apply_translation((10.0 * scale, 120.0 * scale, 0.0))
    return Workspace.from_mesh(mesh, pitch=pitch * scale)


def case_estimate() -> None:
    """FK binning and IK of the reachability estimate, in both modes."""
    import dataclasses

    from core.reachability import MODES, estimate
    from core.workspace import Workspace

    f0 = _frame()
    box = _box_workspace()
    pts = Workspace.from_points([[0.0, 60.0, 5.0], [10.0, 100.0, -20.0]])
    small = dataclasses.replace(MODES["paper"], n_samples=20_000)

    def run(ws, lengths=LENGTHS, r_min=R_MIN, frame=f0, eps=1.0, mode="fast"):
        r = estimate(
            lengths,
            r_min,
            frame,
            ws,
            mode=mode,
            eps=eps,
            alpha=0.95,
            ik_band_low=0.0,
            settings=small if mode == "paper" else None,
        )
        _check_reach(r, ws)

    for ws in (box, pts):
        for mode in ("fast", "paper"):
            for _, lengths in _poked(LENGTHS):
                _clean(lambda ws=ws, lengths=lengths, mode=mode: run(ws, lengths, mode=mode))
            for lengths in ([[1e307, 1e308, 0.0]] * 3, [[1e30, 0.0, 0.0]] * 3):
                _clean(lambda ws=ws, lengths=lengths, mode=mode: run(ws, lengths, mode=mode))
        for _, rm in _poked(np.asarray(R_MIN)):
            _clean(lambda ws=ws, rm=rm: run(ws, r_min=tuple(rm)))
        for v in (1e-300, 1e-150, 1e300):
            _clean(lambda ws=ws, v=v: run(ws, r_min=(v, v, v)))
        for _, frame in _poked(f0):
            _clean(lambda ws=ws, frame=frame: run(ws, frame=frame))
        for v in EXTREMES:
            _clean(lambda ws=ws, v=v: run(ws, eps=v))
    for scale in (1e-100, 1e100):
        _clean(lambda scale=scale: run(_box_workspace(scale)))
    for points in ([[1e308, 0.0, 0.0], [-1e308, 0.0, 0.0]], [[1e300, 1e300, 1e300]], [[0.0] * 3]):
        for pitch in (3.0, 1e-300, 1e300):
            _clean(lambda points=points, pitch=pitch: run(Workspace.from_points(points, pitch)))


def case_hits_kernel() -> None:
    """The FK-and-bin kernel refuses mismatched arrays and drops out-of-grid tips."""
    from core.kinematics import samples
    from core.reachability import PLAIN, fk_hits

    f0 = _frame()
    s = samples(0, R_MIN, 4096, "sobol")
    lut = np.full((4, 4, 4), -1, dtype=np.int32)
    lut[1, 1, 1] = 5  # a target id past the end of first_hit
    first_hit = np.full(2, -1, dtype=np.int64)
    kern = fk_hits
    args = (LENGTHS, s.kappa, s.cos, s.sin, f0)
    for origin, inv in ((np.zeros(3), 1e-300), (np.full(3, -60.0), 0.03), (np.zeros(3), 1e300)):
        cells = np.full((*lut.shape, 1), -1, dtype=np.int64)
        kern(*args, origin, inv, lut, first_hit, cells, 0, *PLAIN)
        assert np.all(first_hit == -1)
    for bad_cells, bad_origin in ((np.full((2, 2, 2, 1), -1, np.int64), np.zeros(3)),):
        try:
            kern(*args, bad_origin, 1.0, lut, first_hit, bad_cells, 0, *PLAIN)
            raise AssertionError("a cell table of the wrong shape was accepted")
        except ValueError:
            pass
    for _, v in _poked(np.zeros(3)):
        cells = np.full((*lut.shape, 1), -1, dtype=np.int64)
        kern(*args, v, 1.0, lut, first_hit, cells, 0, *PLAIN)
        kern(*args, np.zeros(3), float(v[0]), lut, first_hit, cells, 0, *PLAIN)
    for _, lengths in _poked(LENGTHS):
        cells = np.full((*lut.shape, 1), -1, dtype=np.int64)
        kern(
            lengths, s.kappa, s.cos, s.sin, f0, np.full(3, -60.0), 0.03, lut, first_hit, cells, 0,
            *PLAIN,
        )  # fmt: skip


def case_position_ik() -> None:
    from core.ik import position_ik

    f0 = _frame()
    rng = np.random.default_rng(1)
    targets = np.array([[0.0, 100.0, 10.0], [30.0, 60.0, 0.0]])
    sk = rng.random((2, 3, 3)) / np.asarray(R_MIN)
    st = rng.random((2, 3, 3)) * 6.28

    def ik(lengths=LENGTHS, r_min=R_MIN, tg=targets, k=sk, t=st, eps=1.0, box=0.0, it=40):
        sol = position_ik(lengths, r_min, f0, tg, k, t, eps=eps, box_half=box, max_iter=it)
        assert sol.success.shape == (len(tg),)
        ok = sol.success
        assert np.all(np.isfinite(sol.tip[ok])) and np.all(np.isfinite(sol.kappa[ok]))

    arrays = {"tg": targets, "k": sk, "t": st, "lengths": LENGTHS, "r_min": np.asarray(R_MIN)}
    _poke_each(ik, arrays, ("eps", "box"))
    for it in (0, -5):
        _clean(lambda it=it: ik(it=it))
    _clean(lambda: ik(tg=np.zeros((0, 3)), k=np.zeros((0, 3, 3)), t=np.zeros((0, 3, 3))))
    _clean(lambda: ik(k=np.zeros((2, 0, 3)), t=np.zeros((2, 0, 3))))
    _clean(lambda: ik(k=sk[:, :, :2], t=st[:, :, :2]))


def case_evaluate() -> None:
    """A whole evaluation of the built-in problems with absurd designs and settings."""
    import dataclasses

    from core.problem.builtins import builtin

    for name in ("mobile_platform", "spot_welding"):
        p = builtin(name)
        for x in (p.robot.upper, p.robot.lower):
            for v in EXTREMES:
                xx = np.array(x, dtype=float)
                xx[0] = v
                ev = _clean(lambda xx=xx, p=p: p.evaluate(xx, mode="fast"))
                if ev is not None:
                    assert 0.0 <= ev.reachability <= 1.0
        robot = dataclasses.replace(p.robot, lower=(0.0,) * p.n_var, upper=(1e308,) * p.n_var)
        q = dataclasses.replace(p, robot=robot)
        for x in (np.full(p.n_var, 1e308), np.full(p.n_var, 1e-300), np.zeros(p.n_var)):
            _clean(lambda x=x, q=q: q.evaluate(x, mode="fast"))


def case_statics() -> None:
    """Torque kernels of core.torque.statics through their public functions."""
    from helpers import torque_jacobian

    from core.torque import statics

    f0 = _frame()
    k = np.full((2, 3), 0.05)
    t = np.full((2, 3), 1.0)
    calls = (
        lambda L, kk, tt, g, m: statics.tip_and_torques(L, kk, tt, f0, 1.0, m, g),
        lambda L, kk, tt, g, m: statics.joint_centroids(L, kk, tt, f0),
        lambda L, kk, tt, g, m: torque_jacobian(L, kk.ravel()[:3], tt.ravel()[:3], f0, 1.0, m, g),
    )
    for call in calls:
        for _, v in _poked(LENGTHS):
            _clean(lambda v=v, call=call: call(v, k, t, (0, 0, -9.81), 1.0))
        for _, v in _poked(k):
            _clean(lambda v=v, call=call: call(LENGTHS, v, t, (0, 0, -9.81), 1.0))
            _clean(lambda v=v, call=call: call(LENGTHS, k, v, (0, 0, -9.81), 1.0))
        for _, v in _poked(np.array([0.0, 0.0, -9.81])):
            _clean(lambda v=v, call=call: call(LENGTHS, k, t, v, 1.0))
            _clean(lambda v=v, call=call: call(LENGTHS, k, t, (0, 0, -9.81), v))
        _clean(lambda call=call: call(LENGTHS, np.zeros((0, 3)), np.zeros((0, 3)), (0, 0, -9.8), 1))
    _clean(lambda: statics.torque_objective(np.zeros((0, 3, 3))))


def case_torque_ik() -> None:
    """Torque-minimising IK of core.torque.solve through its public functions."""
    from core.torque import solve as torque_ik

    f0 = _frame()
    targets = np.array([[0.0, 100.0, 10.0], [30.0, 60.0, 0.0]])

    def solve(lengths=LENGTHS, r_min=R_MIN, tg=targets, seeds=None, payload=1.0, g=None):
        res = torque_ik.min_torque_ik(
            lengths,
            r_min,
            f0,
            tg,
            seeds,
            payload=payload,
            gravity=(0.0, 0.0, -9.81) if g is None else g,
            max_iter=20,
        )
        assert res.success.shape == (len(np.atleast_2d(tg)),)

    arrays = {"tg": targets, "lengths": LENGTHS, "r_min": np.asarray(R_MIN)}
    _poke_each(solve, {**arrays, "seeds": np.zeros((2, 2, 6))}, ("payload",))
    for v in EXTREMES:
        _clean(lambda v=v: solve(g=(0.0, 0.0, v)))
    _clean(lambda: solve(tg=np.zeros((0, 3))))
    _clean(lambda: solve(seeds=np.zeros((2, 0, 6))))


def _obstacles(scale: float = 1.0, clearance: float = 2.0):
    import trimesh

    from core.constraints import Obstacle, Obstacles

    mesh = trimesh.creation.box(extents=(10.0 * scale, 10.0 * scale, 10.0 * scale))
    mesh.apply_translation((40.0 * scale, 60.0 * scale, 0.0))
    return Obstacles.build([Obstacle(mesh)], clearance)


def case_obstacles() -> None:
    """The distance field, exact distances and clearance kernels of core.constraints."""
    f0 = _frame()
    obs = _obstacles()
    for scale in (1e-100, 1e100, 1e300):
        _clean(lambda scale=scale: _obstacles(scale))
    for clearance in (1e-300, 1e300):
        _clean(lambda clearance=clearance: _obstacles(1.0, clearance))
    for _, pts in _poked(np.array([[40.0, 60.0, 8.0], [0.0, 0.0, 0.0]])):
        _clean(lambda pts=pts: obs.distances(pts))
        _clean(lambda pts=pts: obs.distance_field.lower_bound(pts))
    k = np.full((2, 3), 0.05)
    for _, v in _poked(k):
        _clean(lambda v=v: obs.clear(LENGTHS, v, k, f0))
        _clean(lambda v=v: obs.clear(LENGTHS, k, v, f0, exact=False))
    for _, v in _poked(LENGTHS):
        _clean(lambda v=v: obs.clear(LENGTHS * 0 + v, k, k, f0))
    _clean(lambda: obs.clear(LENGTHS, np.zeros((0, 3)), np.zeros((0, 3)), f0))


def case_constrained_estimate() -> None:
    """The constrained FK pass and IK (approach cone and obstacles) of
    core.reachability.constrained."""
    import dataclasses

    from helpers import estimate_constrained

    from core.constraints import Approach, TaskConstraints
    from core.reachability import MODES
    from core.workspace import Workspace

    f0 = _frame()
    box = _box_workspace()
    pts = Workspace.from_points([[0.0, 60.0, 5.0], [10.0, 100.0, -20.0]])
    small = dataclasses.replace(MODES["fast"], n_samples=4096)

    def run(ws, lengths=LENGTHS, r_min=R_MIN, frame=f0, eps=1.0, obstacles=True):
        tc = TaskConstraints(
            Approach.uniform((0.0, 1.0, 0.0), 60.0, ws.n_targets),
            _obstacles() if obstacles else None,
        )
        r = estimate_constrained(
            lengths, r_min, frame, ws, tc, mode="fast", eps=eps, settings=small
        )
        _check_reach(r, ws)

    for ws in (box, pts):
        for obstacles in (False, True):
            for _, lengths in _poked(LENGTHS):
                _clean(lambda ws=ws, lengths=lengths, o=obstacles: run(ws, lengths, obstacles=o))
            _clean(lambda ws=ws, o=obstacles: run(ws, [[1e307, 1e308, 0.0]] * 3, obstacles=o))
        for _, rm in _poked(np.asarray(R_MIN)):
            _clean(lambda ws=ws, rm=rm: run(ws, r_min=tuple(rm)))
        _clean(lambda ws=ws: run(ws, r_min=(1e-300,) * 3))
        for _, frame in _poked(f0):
            _clean(lambda ws=ws, frame=frame: run(ws, frame=frame))
        for v in EXTREMES:
            _clean(lambda ws=ws, v=v: run(ws, eps=v))


def case_constrained_ik() -> None:
    from core.ik import constrained_ik

    f0 = _frame()
    obs = _obstacles()
    rng = np.random.default_rng(2)
    targets = np.array([[0.0, 100.0, 10.0], [30.0, 60.0, 0.0]])
    dirs = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    sk = rng.random((2, 3, 3)) / np.asarray(R_MIN)
    st = rng.random((2, 3, 3)) * 6.28

    def ik(tg=targets, k=sk, t=st, d=dirs, angle=30.0, lengths=LENGTHS, eps=1.0, box=0.0):
        sol = constrained_ik(
            lengths, R_MIN, f0, tg, k, t, directions=d, max_angle=angle, obstacles=obs,
            eps=eps, box_half=box, max_iter=20,
        )  # fmt: skip
        assert sol.success.shape == (len(tg),)

    arrays = {"tg": targets, "k": sk, "t": st, "d": dirs, "lengths": LENGTHS}
    _poke_each(ik, arrays, ("angle", "eps", "box"))
    _clean(lambda: ik(tg=np.zeros((0, 3)), k=np.zeros((0, 3, 3)), t=np.zeros((0, 3, 3)), d=None))
    _clean(lambda: ik(k=np.zeros((2, 0, 3)), t=np.zeros((2, 0, 3))))


def case_workspace_mesh() -> None:
    """The voxeliser's kernels through Workspace.from_mesh, at absurd scales and pitches."""
    import trimesh

    from core.workspace import Workspace

    box = trimesh.creation.box(extents=(30.0, 15.0, 24.0))
    for scale in (1e-300, 1e-150, 1e150, 1e300):
        for pitch in (3.0, 1e-300, 1e300):
            m = box.copy()
            m.apply_scale(scale)
            _clean(lambda m=m, pitch=pitch: Workspace.from_mesh(m, pitch=pitch))


def case_workspace_points() -> None:
    from core.workspace import Workspace

    for _, pts in _poked(np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]])):
        for pitch in (3.0, 1e-300, 1e300):
            _clean(lambda pts=pts, pitch=pitch: Workspace.from_points(pts, pitch))


def _box_arrays():
    import trimesh

    box = trimesh.creation.box(extents=(30.0, 15.0, 24.0))
    v = np.asarray(box.vertices, dtype=float)
    return v, np.asarray(box.faces, dtype=np.int64), v.min(axis=0)


def case_inside_grid_values() -> None:
    from core.workspace import inside_grid

    v, f, lo = _box_arrays()
    for _, vv in _poked(v):
        _clean(lambda vv=vv: inside_grid(vv, f, lo, 3.0, (10, 5, 8)))
    for _, o in _poked(lo):
        _clean(lambda o=o: inside_grid(v, f, o, 3.0, (10, 5, 8)))
    for pitch in EXTREMES:
        _clean(lambda pitch=pitch: inside_grid(v, f, lo, pitch, (10, 5, 8)))


def case_inside_grid_faces() -> None:
    """Face indices past the vertex array."""
    from core.workspace import inside_grid

    v, f, lo = _box_arrays()
    for bad in (f + 100, -f - 100, np.zeros((0, 3), np.int64)):
        _clean(lambda bad=bad: inside_grid(v, bad, lo, 3.0, (10, 5, 8)))


def case_inside_grid_shape() -> None:
    from core.workspace import inside_grid

    v, f, lo = _box_arrays()
    for shape in ((0, 0, 0), (0, 5, 8), (-1, 5, 8)):
        _clean(lambda shape=shape: inside_grid(v, f, lo, 3.0, shape))


CASES: dict[str, Callable[[], None]] = {
    name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")
}


def _child(names: list[str]) -> None:
    for name in names:
        print(f"BEGIN {name}", flush=True)
        try:
            CASES[name]()
        except BaseException as exc:  # report and go on: the parent reads every case
            print(f"ERROR {name} {type(exc).__name__}: {str(exc)[:300]}", flush=True)
        else:
            print(f"END {name}", flush=True)


@pytest.fixture(scope="module")
def outcomes(request, tmp_path_factory) -> dict[str, str]:
    """'ok', an error message, or the exit status of a crash, per case.

    The child compiles every kernel with numba's bounds checking, so an out-of-bounds read
    or write raises IndexError there even where it would not crash a production build. Its
    compiled kernels are cached apart from the production ones (numba's cache key does not
    include the flag) in pytest's cache directory, so only the first run compiles them.
    """
    env = dict(os.environ)
    env["NUMBA_BOUNDSCHECK"] = "1"
    cache = getattr(request.config, "cache", None)  # absent under -p no:cacheprovider
    cache_dir = cache.mkdir("numba-boundscheck") if cache else tmp_path_factory.mktemp("numba")
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    todo = list(CASES)
    out: dict[str, str] = {}
    while todo:
        proc = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), *todo],
            capture_output=True,
            text=True,
            timeout=900,
            env=env,
        )
        current = None
        for line in proc.stdout.splitlines():
            word, _, rest = line.partition(" ")
            name, _, msg = rest.partition(" ")
            if word == "BEGIN":
                current = name
            elif word == "END":
                out[name], current = "ok", None
            elif word == "ERROR":
                out[name], current = msg, None
        if current is None:
            if proc.returncode != 0:
                raise AssertionError(f"the kernel-safety child failed: {proc.stderr[-2000:]}")
            break
        out[current] = f"process died with exit status {proc.returncode}: {proc.stderr[-500:]}"
        todo = todo[todo.index(current) + 1 :]
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_kernel_exits_cleanly_on_extreme_input(outcomes, name):
    assert outcomes[name] == "ok"


if __name__ == "__main__":
    _child(sys.argv[1:])
