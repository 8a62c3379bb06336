"""Solution: interpolation, the .npz file format, summaries, plotting."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile

from dataclasses import replace

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.solution import REQUIRED_KEYS

from conftest import make_poly_solution

# --------------------------------------------------------------------------------------------
# Interpolation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 5, 16, 40, 64])
def test_interpolation_exact_on_polynomials(n):
    ps = make_poly_solution(n=n, tf=3.7, seed=n)
    sol = ps.sol
    rng = np.random.default_rng(100 + n)
    t = np.sort(rng.uniform(0.0, sol.tf, 200))
    for what, f in (("q", sol.q_at), ("v", sol.v_at), ("u", sol.u_at)):
        np.testing.assert_allclose(f(t), ps.exact(what, t), rtol=0, atol=1e-12)
    # at the nodes: the node values
    np.testing.assert_allclose(sol.q_at(sol.t), sol.q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sol.q_at(0.0), sol.q[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(sol.q_at(sol.tf), sol.q[-1], rtol=0, atol=1e-14)


def test_interpolation_needs_only_node_times():
    """Any node set works (here Legendre–Gauss points, interior only): no grid kind is stored."""
    nodes = np.polynomial.legendre.leggauss(14)[0]
    ps = make_poly_solution(n=14, tf=2.0, node_fn=lambda n: nodes)
    sol = ps.sol
    # make_poly_solution pins t[0] = 0 and t[-1] = tf; undo that for an interior grid
    sol = replace(sol, t=2.0 * (nodes + 1.0) / 2.0, q=np.polynomial.chebyshev.chebval(nodes, ps.coeffs[0]["q"]).T)
    t = np.linspace(0.0, 2.0, 33)
    np.testing.assert_allclose(sol.q_at(t), ps.exact("q", t), atol=1e-12)


def test_interpolation_shapes():
    sol = make_poly_solution(n=9).sol
    d = sol.n_links
    assert sol.q_at(1.0).shape == (d,)
    assert sol.q_at(np.float64(1.0)).shape == (d,)
    assert sol.q_at([0.5, 1.0, 1.5]).shape == (3, d)
    assert sol.u_at(np.full((2, 4), 0.7)).shape == (2, 4, d)
    assert sol.v_at(np.array([])).shape == (0, d)
    np.testing.assert_array_equal(sol.q_at([1.0])[0], sol.q_at(1.0))


@pytest.mark.parametrize("bad", [-1e-3, -1.0, 3.7 + 1e-6, 10.0, math.nan, math.inf])
def test_out_of_range_raises(bad):
    sol = make_poly_solution(n=9, tf=3.7).sol
    with pytest.raises(ValueError, match="outside"):
        sol.q_at(bad)
    with pytest.raises(ValueError, match="outside"):
        sol.u_at(np.array([0.5, bad]))


def test_rounding_at_the_ends_is_accepted():
    sol = make_poly_solution(n=9, tf=3.7).sol
    eps = 3.7 * 1e-15
    np.testing.assert_allclose(sol.q_at(3.7 + eps), sol.q[-1], atol=1e-13)
    np.testing.assert_allclose(sol.q_at(-eps), sol.q[0], atol=1e-13)


def test_segmented_interpolation():
    ps = make_poly_solution(n=10, tf=6.0, segments=3, seed=3)
    sol = ps.sol
    np.testing.assert_array_equal(sol.segment_bounds, [0.0, 2.0, 4.0, 6.0])
    assert sol.t.size == 30
    rng = np.random.default_rng(7)
    t = np.concatenate([rng.uniform(0, 6, 100), [0.0, 2.0, 4.0, 6.0]])
    for what, f in (("q", sol.q_at), ("v", sol.v_at), ("u", sol.u_at)):
        np.testing.assert_allclose(f(t), ps.exact(what, t), rtol=0, atol=1e-12)
    # a junction uses the segment to its right: node 10 is segment 2's first node
    np.testing.assert_allclose(sol.q_at(2.0), sol.q[10], atol=1e-13)
    np.testing.assert_allclose(sol.q_at(6.0), sol.q[-1], atol=1e-13)


def test_bad_segment_bounds():
    ps = make_poly_solution(n=10, tf=6.0, segments=3)
    sol = ps.sol
    fields = {k: getattr(sol, k) for k in sol.__dataclass_fields__}
    for bad in ([0.0, 3.0, 2.0, 6.0], [0.0], [0.0, 6.0, 1.0]):
        with pytest.raises(ValueError, match="segment_bounds"):
            pm.Solution(**{**fields, "segment_bounds": np.array(bad)})
    with pytest.raises(ValueError, match="equal segments"):
        pm.Solution(**{**fields, "segment_bounds": np.array([0.0, 1.0, 2.0, 3.0, 6.0])})


def test_constructor_validates_shapes():
    sol = make_poly_solution(n=6).sol
    fields = {k: getattr(sol, k) for k in sol.__dataclass_fields__}
    with pytest.raises(ValueError, match="q must have shape"):
        pm.Solution(**{**fields, "q": sol.q[:-1]})
    with pytest.raises(ValueError, match="shapes differ"):
        pm.Solution(**{**fields, "u": np.zeros((6, 5))})
    with pytest.raises(ValueError, match="tf"):
        pm.Solution(**{**fields, "tf": -1.0})


# --------------------------------------------------------------------------------------------
# File format
# --------------------------------------------------------------------------------------------


def assert_same_solution(a: pm.Solution, b: pm.Solution) -> None:
    for key in ("t", "q", "v", "u"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()  # bitwise
    for key in ("problem", "method", "grid", "metric", "n", "tf", "params", "cost", "iterations",
                "status", "success", "timings", "guess", "history"):
        assert getattr(a, key) == getattr(b, key), key
    # the chain is rebuilt as a general Chain from the stored fields: same physics, and
    # Chain.__eq__ also compares the uniform-rod density, which the file does not carry
    for key in ("lengths", "masses", "com", "inertia", "actuated"):
        assert getattr(a.chain, key).tobytes() == getattr(b.chain, key).tobytes(), key
    assert (a.chain.joint_types, a.chain.gravity) == (b.chain.joint_types, b.chain.gravity)
    assert set(a.multipliers) == set(b.multipliers)
    for k in a.multipliers:
        assert np.asarray(a.multipliers[k]).tobytes() == np.asarray(b.multipliers[k]).tobytes()
    if a.segment_bounds is None:
        assert b.segment_bounds is None
    else:
        assert a.segment_bounds.tobytes() == b.segment_bounds.tobytes()


@pytest.mark.parametrize("problem, params, segments", [
    ("acrobot", None, 1),
    ("3crobot-l", {"l2": 0.3141592653589793, "l3": 0.6858407346410207}, 1),
    ("cart-double-pendulum", None, 1),
    ("3crobot", None, 4),
])
def test_save_load_round_trip(tmp_path, problem, params, segments):
    sol = make_poly_solution(n=11, tf=math.pi, problem=problem, params=params, segments=segments).sol
    path = tmp_path / "sol.npz"
    sol.save(path)
    back = pm.load(path)
    assert_same_solution(sol, back)
    # the chain is rebuilt from the stored fields, design lengths applied
    if params:
        np.testing.assert_array_equal(back.chain.lengths, [1.0, params["l2"], params["l3"]])
        np.testing.assert_array_equal(back.chain.masses, sol.chain.masses)
    # and again: saving the loaded solution gives the same arrays
    path2 = tmp_path / "again.npz"
    back.save(str(path2))
    assert_same_solution(sol, pm.load(str(path2)))


def test_file_keys_and_types(tmp_path):
    sol = make_poly_solution(n=7, problem="3crobot-l", params={"l2": 0.4, "l3": 0.6}).sol
    path = tmp_path / "exact-name.npz"
    sol.save(path)
    assert path.exists()
    with zipfile.ZipFile(path) as z:
        names = {n[:-4] for n in z.namelist()}
    assert set(REQUIRED_KEYS) <= names
    with np.load(path, allow_pickle=False) as f:
        assert f["t"].shape == (7,) and f["q"].shape == (7, 3)
        assert f["tf"].shape == () and f["gravity"].shape == ()
        for key in ("problem", "method", "grid", "metric", "status"):
            assert f[key].shape == () and f[key].dtype.kind == "U"
        assert str(f["problem"]) == "3crobot-l"
        assert f["joint_types"].tolist() == ["R", "R", "R"]
        assert f["actuated"].dtype == bool and f["actuated"].tolist() == [False, False, True]
        assert f["success"].dtype == bool and f["success"].shape == ()
        np.testing.assert_array_equal(f["lengths"], [1.0, 0.4, 0.6])
        np.testing.assert_allclose(f["inertia"], np.array([1.0, 0.4, 0.6]) ** 3 / 12, rtol=1e-15)
        assert int(f["iterations"]) == 42 and float(f["cost"]) == sol.cost


def test_save_writes_exactly_the_path(tmp_path):
    sol = make_poly_solution(n=5).sol
    sol.save(tmp_path / "noext")
    assert (tmp_path / "noext").exists() and not (tmp_path / "noext.npz").exists()
    assert pm.load(tmp_path / "noext").n == 5


def test_load_minimal_foreign_file(tmp_path):
    """A file with only the docs/format.md keys (another writer) loads; n and params get defaults."""
    sol = make_poly_solution(n=8, problem="acrobot").sol
    full = tmp_path / "full.npz"
    sol.save(full)
    with np.load(full) as f:
        minimal = {k: f[k] for k in REQUIRED_KEYS}
    path = tmp_path / "minimal.npz"
    np.savez(path, **minimal)
    back = pm.load(path)
    assert back.n == 8 and back.params == {} and back.guess == "" and back.timings == {}
    np.testing.assert_array_equal(back.q, sol.q)
    np.testing.assert_allclose(back.q_at(1.234), sol.q_at(1.234), rtol=0, atol=0)


def test_load_missing_keys(tmp_path):
    sol = make_poly_solution(n=5).sol
    full = tmp_path / "full.npz"
    sol.save(full)
    with np.load(full) as f:
        partial = {k: f[k] for k in f.files if k not in ("masses", "status", "tf")}
    path = tmp_path / "partial.npz"
    np.savez(path, **partial)
    with pytest.raises(ValueError) as info:
        pm.load(path)
    msg = str(info.value)
    assert "tf" in msg and "masses" in msg and "status" in msg and "partial.npz" in msg
    with pytest.raises(ValueError, match="cannot read"):
        pm.load(tmp_path / "does-not-exist.npz")


# --------------------------------------------------------------------------------------------
# Guess and summary
# --------------------------------------------------------------------------------------------


def test_as_guess(poly_solution):
    sol = poly_solution.sol
    g = sol.as_guess()
    t = np.linspace(0, sol.tf, 13)
    assert g.tf == sol.tf and g.params.shape == (0,)
    np.testing.assert_array_equal(g.q(t), sol.q_at(t))
    np.testing.assert_array_equal(g.v(t), sol.v_at(t))
    np.testing.assert_array_equal(g.u(t), sol.u_at(t))
    assert "acrobot" in g.source


def test_to_dict_is_json():
    sol = make_poly_solution(n=6, problem="3crobot-l", params={"l2": 0.25, "l3": 0.75}).sol
    d = sol.to_dict()
    for key in ("problem", "method", "n", "grid", "metric", "guess", "status", "success",
                "iterations", "cost", "tf", "params", "wall_s", "eval_s"):
        assert key in d, key
    back = json.loads(json.dumps(d, allow_nan=False))
    assert back["params"] == {"l2": 0.25, "l3": 0.75}
    assert back["wall_s"] == 1.5 and back["eval_s"] == 0.9
    assert back["n"] == 6 and back["success"] is True and back["iterations"] == 42
    sol = replace(sol, cost=math.nan)
    assert json.loads(json.dumps(sol.to_dict(), allow_nan=False))["cost"] is None


# --------------------------------------------------------------------------------------------
# Plotting
# --------------------------------------------------------------------------------------------


def test_plot_solution(tmp_path):
    from pmoc_rs.plotting import plot_solution

    sol = make_poly_solution(n=12, problem="3crobot").sol
    path = tmp_path / "fig.png"
    fig = plot_solution(sol, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ax_u, ax_q = fig.axes[:2]
    assert len(ax_u.get_legend_handles_labels()[1]) == 1   # one actuated joint
    assert len(ax_q.get_legend_handles_labels()[1]) == 3   # three coordinates
    title = fig._suptitle.get_text()
    assert "3crobot" in title and "pmoc" in title and "n = 12" in title and "0.1235" in title
    # dense curve = the interpolant
    x, y = ax_q.lines[0].get_data()
    np.testing.assert_allclose(y, sol.q_at(x)[:, 0], atol=1e-14)
    # no path: nothing written, figure returned
    fig2 = plot_solution(make_poly_solution(n=8, tf=5.0, segments=2, problem="cart-double-pendulum").sol)
    assert len(fig2.axes) == 2


def test_matplotlib_is_not_imported_by_the_library():
    code = ("import sys, pmoc_rs, pmoc_rs.cli, pmoc_rs.plotting; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_damaged_success_flag_is_a_value_error(tmp_path):
    """``success = "no"`` used to load as True (any non-empty string is truthy)."""
    import io

    import pytest

    sol = pm.solve("pendulum", method="pmoc", n=8, guess="linear")
    arrays = dict(np.load(io.BytesIO(sol.to_bytes()), allow_pickle=False))
    for bad in (np.array("no"), np.array(2.5), np.array([True, False])):
        f = tmp_path / "bad.npz"
        np.savez(f, **{**arrays, "success": bad})
        with pytest.raises(ValueError, match="success must be"):
            pm.load(f)
    for ok, want in ((np.array(True), True), (np.array(0), False), (np.array(1.0), True)):
        np.savez(tmp_path / "ok.npz", **{**arrays, "success": ok})
        assert pm.load(tmp_path / "ok.npz").success is want


def test_a_deeply_nested_json_field_is_a_value_error(tmp_path):
    """A ``history_json`` of 10^5 nested arrays used to raise RecursionError from ``json.loads``."""
    import io

    import pytest

    sol = pm.solve("pendulum", method="pmoc", n=8, guess="linear")
    arrays = dict(np.load(io.BytesIO(sol.to_bytes()), allow_pickle=False))
    for key in ("history_json", "refinement_json", "problem_json", "timings_json"):
        np.savez(tmp_path / "deep.npz", **{**arrays, key: np.array("[" * 100_000 + "]" * 100_000)})
        with pytest.raises(ValueError, match="nested too deeply"):
            pm.load(tmp_path / "deep.npz")


def test_a_malformed_stored_problem_is_a_value_error_at_load(tmp_path):
    """A ``problem_json`` without ``q0`` used to load and then raise KeyError in ``pm.verify``."""
    import io
    import json

    import pytest

    sol = pm.solve("pendulum", method="pmoc", n=8, guess="linear")
    arrays = dict(np.load(io.BytesIO(sol.to_bytes()), allow_pickle=False))
    good = json.loads(str(arrays["problem_json"]))
    bad_ones = [{"name": "x"}, {**good, "q0": "abc"}, {**good, "tf_bounds": [1.0]},
                {k: v for k, v in good.items() if k != "chain"}, {**good, "chain": 5}]
    for bad in bad_ones:
        np.savez(tmp_path / "bad.npz", **{**arrays, "problem_json": np.array(json.dumps(bad))})
        with pytest.raises(ValueError, match="problem_json: "):
            pm.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "good.npz", **{**arrays, "problem_json": np.array(json.dumps(good))})
    assert pm.verify(pm.load(tmp_path / "good.npz")).boundary_source == "problem"
