"""Problem files (TOML): read and write a :class:`~pmoc_rs.Problem` of one's own.

Schema (every table but ``[chain]`` and ``[boundary]`` optional; unknown keys are errors, so a
typo never silently falls back to a default)::

    name = "double-pendulum"
    description = "..."                 # optional
    [chain]                             # uniform rods (density 1) unless masses, com, inertia are all given
    lengths = [1.0, 0.7]
    actuated = [true, true]             # default: every joint
    joint_types = "RR"                  # default: all revolute
    gravity = 1.0                       # default: 1
    density = 1.0                       # uniform rods only; default 1
    damping = [0.1, 0.1]                # viscous joint damping b_i >= 0 (force -b_i q_i'); default none
    masses = [...]; com = [...]; inertia = [...]   # a general chain: all three
    [boundary]                          # nan leaves a coordinate free
    q0 = [0.0, 0.0]
    v0 = [0.0, 0.0]
    qf = [3.141592653589793, nan]
    vf = [0.0, 0.0]
    [time]
    tf = [1.0, 10.0]                    # a pair: free within it; one number: fixed (default [1, 10])
    [bounds]                            # [lower, upper] arrays over all joints; inf allowed
    q = [[-inf, -inf], [inf, inf]]
    v = [[-5.0, -5.0], [5.0, 5.0]]      # method ode only
    u = [[-2.0, -2.0], [2.0, 2.0]]
    [cost]
    effort_weights = [1.0, 1.0]         # one per actuated joint (or per joint); default 1
    time_weight = 0.0
    goal_weights = [0, 0, 0, 0]         # qf entries, then vf (or one number); > 0: a penalty, not a condition
    [design]                            # link lengths as decision variables (1-based links)
    links = [2, 3]
    bounds = [[0.05, 0.95], [0.05, 0.95]]
    equalities = [{ coefficients = [1.0, 1.0], rhs = 1.0 }]
    [[path]]                            # path constraints on link end points (1-based links)
    kind = "tip"                        # lower <= tip coordinate <= upper
    link = 2
    axis = "y"
    lower = -1.5
    [[path]]
    kind = "keep_out"                   # the tip stays outside a circle
    link = 2
    center = [1.0, -1.0]
    radius = 0.3

Every error is one line naming the key and the bad value (``ValueError``; ``pmoc`` exits 2).
Sizes are checked before anything is built (at most :data:`MAX_LINKS` links).
"""

from __future__ import annotations

import os
import sys
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs.problem import Problem

__all__ = ["load", "dump", "loads", "dumps", "MAX_LINKS", "MAX_FILE_BYTES"]

#: Largest chain a problem file may describe.
MAX_LINKS = 64
#: Largest problem file read (bytes).
MAX_FILE_BYTES = 1 << 20

_TOP = {"name", "description", "chain", "boundary", "time", "bounds", "cost", "design", "path"}
_PATH_KEYS = {"tip": {"kind", "link", "axis", "lower", "upper"}, "keep_out": {"kind", "link", "center", "radius"}}
_TABLES = {
    "chain": {"lengths", "actuated", "joint_types", "gravity", "density", "masses", "com", "inertia", "damping"},
    "boundary": {"q0", "v0", "qf", "vf"},
    "time": {"tf"},
    "bounds": {"q", "v", "u"},
    "cost": {"effort_weights", "time_weight", "goal_weights"},
    "design": {"links", "bounds", "equalities"},
}


def _toml():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.9/3.10
        import tomli as tomllib
    return tomllib


def _numbers(where: str, value: Any, size: Optional[int] = None) -> List[float]:
    if not isinstance(value, list) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
        raise InvalidInput(f"{where} must be an array of numbers, got {value!r}")
    if size is not None and len(value) != size:
        raise InvalidInput(f"{where} must have {size} entries, got {len(value)}: {value!r}")
    return [float(x) for x in value]


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidInput(f"{where} must be a number, got {value!r}")
    return float(value)


def _pair(where: str, value: Any, size: int) -> tuple:
    if not isinstance(value, list) or len(value) != 2:
        raise InvalidInput(f"{where} must be [lower, upper] (two arrays of {size} numbers), got {value!r}")
    return (np.array(_numbers(f"{where}[0]", value[0], size)), np.array(_numbers(f"{where}[1]", value[1], size)))


def _from_data(data: Dict[str, Any], source: str) -> Problem:
    from pmoc_rs.chain import Chain

    for key in data:
        if key not in _TOP:
            raise InvalidInput(f"{source}: unknown key {key!r}; valid: {', '.join(sorted(_TOP))}")
    for table, keys in _TABLES.items():
        t = data.get(table, {})
        if not isinstance(t, dict):
            raise InvalidInput(f"{source}: {table} must be a table ([{table}]), got {t!r}")
        for key in t:
            if key not in keys:
                raise InvalidInput(f"{source}: unknown key {table}.{key}; valid: {', '.join(sorted(keys))}")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise InvalidInput(f"{source}: name must be a non-empty string, got {name!r}")
    if "chain" not in data or "lengths" not in data["chain"]:
        raise InvalidInput(f"{source}: chain.lengths is required")
    ch = data["chain"]
    raw = ch["lengths"]
    if isinstance(raw, list) and len(raw) > MAX_LINKS:
        raise InvalidInput(f"{source}: chain.lengths has {len(raw)} links, more than {MAX_LINKS}")
    lengths = _numbers("chain.lengths", raw)
    d = len(lengths)
    if d == 0:
        raise InvalidInput(f"{source}: chain.lengths is empty")
    actuated = ch.get("actuated", [True] * d)
    if not isinstance(actuated, list) or len(actuated) != d or any(not isinstance(a, bool) for a in actuated):
        raise InvalidInput(f"chain.actuated must be {d} booleans, got {actuated!r}")
    joint_types = ch.get("joint_types", "R" * d)
    if not isinstance(joint_types, str) or len(joint_types) != d or set(joint_types) - {"R", "P"}:
        raise InvalidInput(f"chain.joint_types must be {d} letters R or P, got {joint_types!r}")
    gravity = _number("chain.gravity", ch.get("gravity", 1.0))
    damping = None
    if "damping" in ch:
        damping = _numbers("chain.damping", ch["damping"], d)
        bad = [(i, b) for i, b in enumerate(damping) if not (np.isfinite(b) and b >= 0.0)]
        if bad:
            raise InvalidInput(f"chain.damping[{bad[0][0]}] = {bad[0][1]!r} must be finite and >= 0")
    general = [k for k in ("masses", "com", "inertia") if k in ch]
    if general and len(general) < 3:
        raise InvalidInput(f"chain: masses, com and inertia go together (given: {', '.join(general)})")
    if general:
        if "density" in ch:
            raise InvalidInput("chain.density applies to uniform rods only, not with masses, com, inertia")
        chain = Chain(lengths, _numbers("chain.masses", ch["masses"], d), _numbers("chain.com", ch["com"], d),
                      _numbers("chain.inertia", ch["inertia"], d), joint_types=joint_types, actuated=actuated,
                      gravity=gravity, damping=damping)
    else:
        if joint_types != "R" * d:
            raise InvalidInput(f"chain.joint_types {joint_types!r}: uniform rods are revolute; give masses, com, "
                               "inertia for prismatic joints")
        chain = Chain.uniform_rods(lengths, actuated=actuated, density=_number("chain.density", ch.get("density", 1.0)),
                                   gravity=gravity, damping=damping)
    b = data.get("boundary", {})
    bc = {}
    for key in ("q0", "v0", "qf", "vf"):
        if key not in b:
            raise InvalidInput(f"{source}: boundary.{key} is required (nan entries leave a coordinate free)")
        bc[key] = np.array(_numbers(f"boundary.{key}", b[key], d))
    tf = data.get("time", {}).get("tf", [1.0, 10.0])
    if isinstance(tf, list):
        if len(tf) != 2:
            raise InvalidInput(f"time.tf must be one number (fixed) or [lower, upper], got {tf!r}")
        tf_bounds = tuple(_numbers("time.tf", tf))
    else:
        x = _number("time.tf", tf)
        tf_bounds = (x, x)
    bounds = data.get("bounds", {})
    q_b = _pair("bounds.q", bounds["q"], d) if "q" in bounds else None
    v_b = _pair("bounds.v", bounds["v"], d) if "v" in bounds else None
    u_b = _pair("bounds.u", bounds["u"], d) if "u" in bounds else None
    cost = data.get("cost", {})
    weights = _numbers("cost.effort_weights", cost["effort_weights"]) if "effort_weights" in cost else None
    time_weight = _number("cost.time_weight", cost.get("time_weight", 0.0))
    goal_weights = None
    if "goal_weights" in cost:
        gw = cost["goal_weights"]
        goal_weights = _number("cost.goal_weights", gw) if not isinstance(gw, list) else _numbers("cost.goal_weights", gw)
    des = data.get("design", {})
    links: Sequence[int] = ()
    dbounds: tuple = ()
    eqs: tuple = ()
    if des:
        raw_links = des.get("links", [])
        if not isinstance(raw_links, list) or any(isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= d
                                                  for i in raw_links):
            raise InvalidInput(f"design.links must be 1-based link numbers in 1..{d}, got {raw_links!r}")
        links = tuple(i - 1 for i in raw_links)
        rb = des.get("bounds")
        if not isinstance(rb, list) or len(rb) != len(links):
            raise InvalidInput(f"design.bounds needs one [lower, upper] per design link ({len(links)}), got {rb!r}")
        dbounds = tuple(tuple(_numbers(f"design.bounds[{i}]", x, 2)) for i, x in enumerate(rb))
        out = []
        for i, e in enumerate(des.get("equalities", [])):
            if not isinstance(e, dict) or set(e) != {"coefficients", "rhs"}:
                raise InvalidInput(f"design.equalities[{i}] must be {{coefficients = [...], rhs = x}}, got {e!r}")
            out.append((tuple(_numbers(f"design.equalities[{i}].coefficients", e["coefficients"], len(links))),
                        _number(f"design.equalities[{i}].rhs", e["rhs"])))
        eqs = tuple(out)
    paths = _paths(data.get("path", []), d)
    return Problem(name=name, chain=chain, tf_bounds=tf_bounds, design=tuple(links), design_bounds=dbounds,
                   design_equalities=eqs, q_bounds=q_b, u_bounds=u_b, v_bounds=v_b,
                   description=str(data.get("description", "")), effort_weights=weights,
                   time_weight=time_weight, goal_weights=goal_weights, path_constraints=paths, **bc)


def _paths(raw: Any, d: int) -> tuple:
    from pmoc_rs.problem import PathConstraint

    if not isinstance(raw, list):
        raise InvalidInput(f"path must be an array of tables [[path]], got {raw!r}")
    out = []
    for i, e in enumerate(raw):
        where = f"path[{i}]"
        if not isinstance(e, dict) or e.get("kind") not in _PATH_KEYS:
            raise InvalidInput(f"{where}.kind must be one of {', '.join(_PATH_KEYS)}, got "
                               f"{e.get('kind') if isinstance(e, dict) else e!r}")
        extra = set(e) - _PATH_KEYS[e["kind"]]
        if extra:
            raise InvalidInput(f"{where}: unknown key {sorted(extra)[0]!r} for kind {e['kind']!r}; valid: "
                               f"{', '.join(sorted(_PATH_KEYS[e['kind']]))}")
        link = e.get("link")
        if isinstance(link, bool) or not isinstance(link, int) or not 1 <= link <= d:
            raise InvalidInput(f"{where}.link must be a 1-based link number in 1..{d}, got {link!r}")
        try:
            if e["kind"] == "tip":
                out.append(PathConstraint("tip", link - 1, e.get("axis", "y"),
                                          _number(f"{where}.lower", e.get("lower", -np.inf)),
                                          _number(f"{where}.upper", e.get("upper", np.inf))))
            else:
                if "center" not in e or "radius" not in e:
                    raise InvalidInput("a keep_out zone needs center = [x, y] and radius")
                out.append(PathConstraint("keep_out", link - 1, center=tuple(_numbers(f"{where}.center", e["center"], 2)),
                                          radius=_number(f"{where}.radius", e["radius"])))
        except ValueError as exc:
            msg = str(exc)
            raise InvalidInput(msg if msg.startswith(where) else f"{where}: {msg}") from None
    return tuple(out)


def loads(text: str, source: str = "<string>") -> Problem:
    """A Problem from the text of a problem file."""
    try:
        data = _toml().loads(text)
    except Exception as exc:  # tomllib.TOMLDecodeError (its class differs between tomllib and tomli)
        raise InvalidInput(f"{source}: not valid TOML: {exc}") from None
    try:
        return _from_data(data, source)
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise InvalidInput(msg if msg.startswith(source) else f"{source}: {msg}") from None


def load(path: Union[str, "os.PathLike[str]"]) -> Problem:
    """Read a problem file (schema: module docstring). ValueError names the key and the value."""
    path = os.fspath(path)
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise InvalidInput(f"{path}: {size} bytes, more than a problem file may have ({MAX_FILE_BYTES})")
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise InvalidInput(f"cannot read problem file {path!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return loads(text, path)


def _vec(a: Any) -> List[float]:
    return [float(x) for x in np.asarray(a, dtype=float).reshape(-1)]


def _toml_value(v: Any) -> str:
    """One TOML value on one line: arrays inline (``[1.0, nan]``), nested arrays and inline tables
    too, floats by ``repr`` (shortest round-trip), non-finite ones as TOML's ``nan`` / ``inf``."""
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if np.isnan(v):
            return "nan"
        if np.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON's escapes are TOML basic-string escapes
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {v!r}")


def _toml_text(data: Dict[str, Any]) -> str:
    """``data`` (top-level scalars, then tables of values, then arrays of tables) as TOML written
    the way the hand-written examples are (``examples/double_pendulum.toml``): a key per line,
    every array on its line."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list))]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list):
            for table in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in table.items()]
    return "\n".join(lines) + "\n"


def dumps(problem: Problem) -> str:
    """The problem-file text of ``problem`` (round-trips through :func:`loads`), one array per
    line as in the hand-written examples."""
    c = problem.chain
    d = problem.n_links
    chain: Dict[str, Any] = {"lengths": _vec(c.lengths), "actuated": [bool(a) for a in c.actuated],
                             "joint_types": str(c.joint_types), "gravity": float(c.gravity)}
    density = c._core.rod_density
    if density is not None:
        chain["density"] = float(density)
    else:
        chain.update(masses=_vec(c.masses), com=_vec(c.com), inertia=_vec(c.inertia))
    if c.damped:
        chain["damping"] = _vec(c.damping)
    data: Dict[str, Any] = {"name": problem.name}
    if problem.description:
        data["description"] = problem.description
    data["chain"] = chain
    data["boundary"] = {k: _vec(getattr(problem, k)) for k in ("q0", "v0", "qf", "vf")}
    lo, hi = problem.tf_bounds
    data["time"] = {"tf": float(lo) if lo == hi else [float(lo), float(hi)]}
    bounds = {}
    for key, attr in (("q", "q_bounds"), ("v", "v_bounds"), ("u", "u_bounds")):
        b = getattr(problem, attr)
        if b is not None:
            bounds[key] = [_vec(b[0]), _vec(b[1])]
    if bounds:
        data["bounds"] = bounds
    data["cost"] = {"effort_weights": _vec(problem.effort_weights), "time_weight": float(problem.time_weight)}
    if problem.soft_goal:
        data["cost"]["goal_weights"] = _vec(problem.goal_weights)
    if problem.design:
        data["design"] = {"links": [i + 1 for i in problem.design], "bounds": [list(b) for b in problem.design_bounds],
                          "equalities": [{"coefficients": list(cf), "rhs": r} for cf, r in problem.design_equalities]}
    if problem.path_constraints:
        data["path"] = []
        for c in problem.path_constraints:
            if c.kind == "tip":
                e: Dict[str, Any] = {"kind": "tip", "link": c.link + 1, "axis": c.axis}
                if np.isfinite(c.lower):
                    e["lower"] = c.lower
                if np.isfinite(c.upper):
                    e["upper"] = c.upper
            else:
                e = {"kind": "keep_out", "link": c.link + 1, "center": list(c.center), "radius": c.radius}
            data["path"].append(e)
    assert d == len(chain["lengths"])
    return _toml_text(data)


def dump(problem: Problem, path: Union[str, "os.PathLike[str]"]) -> None:
    """Write ``problem`` as a problem file."""
    text = dumps(problem)
    with open(os.fspath(path), "w", encoding="utf-8") as fh:
        fh.write(text)

