"""Property-based fuzzing of the boundary between Python and the Rust core: the harness. The
properties are in ``tests/test_fuzz_*.py``, one file per group of entry points.

The contract, for every public entry point: **any input gives a result or a ValueError**. Never a
Rust panic (surfacing as RuntimeError), an abort or segfault, a hang, or another exception type
(TypeError, IndexError, OverflowError, MemoryError, ConvergenceError, ...). The one documented
exception is :meth:`pmoc_rs.Chain.forward_dynamics`, which raises ``ConvergenceError`` for a
*singular* mass matrix (accepted here only when the mass matrix at that ``q`` is finite and
numerically singular).

Isolation: a crash must not take pytest down, a hang must not stall it, and a huge allocation must
not eat the machine. So no library code runs in the pytest process: every example is sent to one
worker process (this file run as ``python tests/fuzz_harness.py --worker``, which imports pmoc_rs
once) and executed there in a *forked child* with an address-space limit (``PMOC_FUZZ_MEMORY_MB``,
default 3072), no core dumps and a timeout (``PMOC_FUZZ_TIMEOUT`` seconds: 30 in ci (a loaded CI machine must not read as a hang), 20 in long;
solves 1.5 times and certificates twice that).
Each example starts from the same pristine state, so a crash or a hang is attributed to exactly
that input, and hypothesis shrinks it like any other failure.

Profiles: ``ci`` (the default; derandomized, 30 examples per property, no shrinking, each property
stops at its first violation; the whole file takes well under a minute when the library honours
the contract) and ``long`` (``PMOC_FUZZ_PROFILE=long``; 1000 examples per property).
``PMOC_FUZZ_EXAMPLES=N`` overrides the per-property budget of either profile (costly properties,
solves and certificates, run a fraction of it). ``PMOC_FUZZ_MODE``: ``raise`` (the ci default)
fails a property at its first violation, which hypothesis shrinks when the profile shrinks
(long); ``collect`` (the long default) runs all examples, records every distinct violation with
the shortest input seen for it, and fails the property at its end with all of them.
``bench/fuzz.py`` runs the long profile and prints a table; with ``PMOC_FUZZ_STATS=path`` this
module writes, at exit, the examples per property and every distinct violation seen.
"""

from __future__ import annotations

import atexit
import io
import json
import math
import os
import pickle
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import zipfile
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent
MISSING = "\x00<missing>\x00"  # an argument left out of the call (a marker, picklable across processes)
MARK = "__pmoc_fuzz__"  # dict key of the markers that the child turns into objects (solutions, guesses)

# ============================================================================================
# The child side: the cases (run in a forked child of the worker; build every object there)
# ============================================================================================


def _pm():
    import pmoc_rs

    return pmoc_rs


def _kw(d: dict) -> dict:
    return {k: v for k, v in d.items() if not (isinstance(v, str) and v == MISSING)}


def _brief(x, limit: int = 160) -> str:
    try:
        with np.printoptions(threshold=12, edgeitems=2, precision=4):
            s = repr(x)
    except Exception as exc:  # noqa: BLE001  (a repr that fails is not our concern)
        s = f"<unrepresentable {type(x).__name__}: {exc}>"
    return s if len(s) <= limit else s[:limit] + "..."


def _build_chain(spec):
    """A chain from a spec dict (``kind`` rods / general), or the junk value itself."""
    pm = _pm()
    if not (isinstance(spec, dict) and spec.get(MARK) == "chain"):
        return spec
    if spec["kind"] == "rods":
        return pm.Chain.uniform_rods(spec["lengths"], actuated=spec["actuated"], density=spec["density"],
                                     gravity=spec["gravity"])
    return pm.Chain(spec["lengths"], spec["masses"], spec["com"], spec["inertia"], joint_types=spec["joint_types"],
                    actuated=spec["actuated"], gravity=spec["gravity"])


def _build_problem(spec):
    pm = _pm()
    if isinstance(spec, dict) and spec.get(MARK) == "preset":
        return pm.problems.get(spec["name"])
    if isinstance(spec, dict) and spec.get(MARK) == "problem":
        kw = dict(spec["kw"])
        kw["chain"] = _build_chain(kw["chain"])
        return pm.Problem(**_kw(kw))
    return spec


def _junk_callable(kind: str):
    """Guess callables returning wrong things (the library must turn them into ValueError)."""
    table = {
        "nan": lambda t: np.full((np.size(t), 2), np.nan),
        "wrong-shape": lambda t: np.zeros((np.size(t) + 1, 2)),
        "scalar": lambda t: 0.0,
        "none": lambda t: None,
        "strings": lambda t: np.array([["a", "b"]] * np.size(t)),
        "ragged": lambda t: [[0.0], [0.0, 1.0]],
        "complex": lambda t: np.zeros((np.size(t), 2)) + 1j,
        "huge": lambda t: np.full((np.size(t), 2), 1e308),
        "objects": lambda t: np.array([[None, None]] * np.size(t), dtype=object),
    }
    return table[kind]


def _resolve(value):
    """Markers -> objects (a Solution read from bytes, a Guess with junk callables)."""
    pm = _pm()
    if isinstance(value, dict) and value.get(MARK) == "solution":
        return pm.load(value["data"])
    if isinstance(value, dict) and value.get(MARK) == "guess":
        junk = _junk_callable(value["junk"])
        good = lambda t: np.zeros((np.size(t), 2))  # noqa: E731
        return pm.Guess(tf=value["tf"], params=value["params"], q=junk if "q" in value["where"] else good,
                        u=junk if "u" in value["where"] else good, v=junk if "v" in value["where"] else None,
                        source="fuzz")
    return value


def case_chain_init(kw):
    return _brief(_pm().Chain(**_kw(kw)))


def case_uniform_rods(kw):
    return _brief(_pm().Chain.uniform_rods(**_kw(kw)))


def _singular_mass_matrix(chain, q) -> bool:
    """Whether ``ConvergenceError`` is the documented answer: a finite, numerically singular M(q)."""
    try:
        n = chain.n_links
        M = np.asarray(chain.mass_matrix(q), dtype=float).reshape(-1, n, n)
    except ValueError:
        return False
    if not np.all(np.isfinite(M)):
        return False
    for m in M:
        w = np.linalg.eigvalsh(m)
        if not (w[0] > 1e-12 * max(abs(w[-1]), np.finfo(float).tiny)):
            return True
    return False


def case_chain_method(spec, method, q, v, u):
    pm = _pm()
    chain = _build_chain(spec)
    if method == "mass_matrix":
        return _brief(chain.mass_matrix(q))
    if method == "forward_dynamics":
        try:
            return _brief(chain.forward_dynamics(q, v, u))
        except pm.ConvergenceError:
            if _singular_mass_matrix(chain, q):
                return "documented ConvergenceError (singular mass matrix)"
            raise
    return _brief(getattr(chain, method)(q, v))


def case_grid(n, kind, calls):
    g = _pm().Grid(n) if isinstance(kind, str) and kind == MISSING else _pm().Grid(n, kind)
    out = []
    for call in calls:
        name, args = call[0], call[1:]
        try:
            attr = getattr(g, name)
            r = attr(*args) if callable(attr) else attr
            out.append(np.shape(r))
        except ValueError as exc:
            out.append(f"ValueError: {exc}"[:60])
    return _brief(out)


def case_quadrature(rule, kw):
    x, w = getattr(_pm().quadrature, rule)(**_kw(kw))
    return _brief((np.shape(x), np.shape(w)))


def case_problem(spec):
    return _brief(_build_problem(spec), 100)


def case_problems_get(name):
    return _pm().problems.get(name).name


def case_initial_guess(problem_spec, spec, times):
    pm = _pm()
    problem = _build_problem(problem_spec)
    g = pm.problems.initial_guess(problem, _resolve(spec))
    out = [g.tf, g.params.shape]
    t = np.asarray(times, dtype=float) * g.tf
    for f in (g.q, g.u, g.v):
        if f is not None:
            out.append(np.shape(f(t)))
    return _brief(out)


def case_solve(problem_spec, kw):
    pm = _pm()
    problem = _build_problem(problem_spec)
    kw = {k: _resolve(v) for k, v in _kw(kw).items()}
    assert 0 <= kw["max_iter"] <= 5, "the fuzzer must bound Ipopt"
    sol = pm.solve(problem, **kw)
    return _brief((sol.status, sol.t.shape, sol.cost))


def case_make_solution(problem, kw):
    return _pm().solve(problem, **kw).to_bytes()


def case_load(data):
    sol = _pm().load(data)
    return _brief((sol.status, sol.t.shape, sol.q.shape, sol.tf))


def case_load_verify(data, verify_kw):
    pm = _pm()
    sol = pm.load(data)
    cert = pm.verify(sol, **_kw(verify_kw))
    return _brief((cert.certified, cert.residual_rel, cert.replay_status))


def case_verify_path(path):
    cert = _pm().verify(path, n_check=20, replay=False)
    return _brief(cert.certified)


CASES = {name: f for name, f in dict(globals()).items() if name.startswith("case_")}


def _short_path(path: str) -> str:
    """``pmoc_rs/chain.py`` (wherever the package lives), ``numpy/...``, or the path."""
    for key in ("pmoc_rs/", "site-packages/"):
        if key in path:
            return (key if key == "pmoc_rs/" else "") + path.rsplit(key, 1)[1]
    return path


def _execute(name, args):
    """Run one case; the outcome tuple: ok / value_error / error (with the innermost frame)."""
    try:
        return ("ok", CASES[name](*args))
    except ValueError as exc:
        return ("value_error", type(exc).__name__, str(exc)[:300])
    except BaseException as exc:  # noqa: BLE001  (everything else breaks the contract)
        tb = traceback.extract_tb(exc.__traceback__)
        where = ""
        for fr in reversed(tb):
            if "pmoc_rs" in fr.filename or fr is tb[-1]:
                where = f"{_short_path(fr.filename)}:{fr.lineno} in {fr.name}"
                break
        text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__.tb_next))  # without _execute
        return ("error", type(exc).__name__, str(exc)[:500], where, text[-4000:])


# ============================================================================================
# The worker: reads (case, args, timeout, memory) requests, runs each in a forked child
# ============================================================================================

_FRAME = struct.Struct("<Q")


def _write_frame(fh, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_FRAME.pack(len(data)) + data)
    fh.flush()


def _read_exact_fd(fd: int, n: int, deadline: float | None) -> bytes:
    chunks, got = [], 0
    while got < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise TimeoutError
        b = os.read(fd, min(n - got, 1 << 20))
        if not b:
            raise EOFError
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def _tail(path: str, limit: int = 2500) -> str:
    """The child's last output, without faulthandler's long list of extension modules."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 4 * limit))
            text = fh.read().decode("utf-8", "replace")
    except OSError:
        return ""
    lines = [ln for ln in text.splitlines() if not ln.startswith("Extension modules:")]
    return "\n".join(lines).strip()[-limit:]


def _run_forked(name, args, timeout: float, memory: int, log_path: str):
    import resource

    with open(log_path, "wb"):
        pass  # truncate
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: isolate, limit, run, report, exit without cleanup
        try:
            os.close(r)
            os.setpgid(0, 0)
            fd = os.open(log_path, os.O_WRONLY | os.O_APPEND)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
            resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
            import faulthandler

            faulthandler.enable(file=sys.stderr)  # crashes: the Python stack goes to the log
            faulthandler.dump_traceback_later(max(0.5, 0.9 * timeout), exit=False, file=sys.stderr)  # hangs too
            outcome = _execute(name, args)
            faulthandler.cancel_dump_traceback_later()
            try:
                data = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
            except Exception:  # noqa: BLE001
                data = pickle.dumps(tuple(_brief(x) for x in outcome))
            with os.fdopen(w, "wb") as fh:
                fh.write(data)
            for s in (sys.stdout, sys.stderr):
                try:
                    s.flush()
                except Exception:  # noqa: BLE001
                    pass
        finally:
            os._exit(0)
    os.close(w)
    deadline = time.monotonic() + timeout
    chunks, timed_out = [], False
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([r], [], [], left)[0]:
                timed_out = True
                break
            b = os.read(r, 1 << 20)
            if not b:
                break
            chunks.append(b)
    finally:
        os.close(r)
    if timed_out:
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
        return ("hang", timeout, _tail(log_path))
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        return ("crash", f"killed by {signal.Signals(sig).name}", _tail(log_path))
    if os.WEXITSTATUS(status) != 0 or not chunks:
        return ("crash", f"exit status {os.WEXITSTATUS(status)} without an answer", _tail(log_path))
    return pickle.loads(b"".join(chunks))


def _worker_main() -> None:
    proto = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # C-level prints (Ipopt) must not corrupt the protocol
    import pmoc_rs  # noqa: F401  (import everything once, before any fork)
    import cyipopt  # noqa: F401
    import scipy.integrate  # noqa: F401

    from pmoc_rs import _core

    so_path = _core.__file__
    so_stamp = os.stat(so_path).st_mtime_ns  # a rebuilt extension makes forked children crash
    log_dir = tempfile.mkdtemp(prefix="pmoc-fuzz-")
    atexit.register(shutil.rmtree, log_dir, True)
    log_path = os.path.join(log_dir, "child.log")
    stdin = sys.stdin.buffer
    _write_frame(proto, ("ready", os.getpid()))
    while True:
        head = stdin.read(_FRAME.size)
        if len(head) < _FRAME.size:
            return
        req = pickle.loads(stdin.read(_FRAME.unpack(head)[0]))
        name, args, timeout, memory = req
        try:
            stale = os.stat(so_path).st_mtime_ns != so_stamp
        except OSError:
            stale = True
        if stale:  # the parent restarts the worker on the new build and sends the example again
            _write_frame(proto, ("stale", so_path))
            return
        try:
            out = _run_forked(name, args, timeout, memory, log_path)
        except Exception as exc:  # noqa: BLE001
            out = ("error", "WorkerError", f"{type(exc).__name__}: {exc}", "worker", traceback.format_exc())
        _write_frame(proto, out)


if __name__ == "__main__" and "--worker" in sys.argv:
    _worker_main()
    sys.exit(0)

# ============================================================================================
# The pytest side
# ============================================================================================

import pytest  # noqa: E402
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

PROFILE = os.environ.get("PMOC_FUZZ_PROFILE", "ci")
_OVERRIDE = os.environ.get("PMOC_FUZZ_EXAMPLES")
#: raise: fail at the first violation (hypothesis shrinks it in the long profile); collect: run all
#: examples, record every distinct violation, fail at the end of the property with all of them.
MODE = os.environ.get("PMOC_FUZZ_MODE", "raise" if PROFILE == "ci" else "collect")
TIMEOUT = float(os.environ.get("PMOC_FUZZ_TIMEOUT", "30" if PROFILE == "ci" else "20"))
MEMORY = int(float(os.environ.get("PMOC_FUZZ_MEMORY_MB", "3072")) * 2**20)

# ci: no shrinking (a failure is reported as found, at once: known bugs must not make CI slow);
# long: shrinking on, so every failure comes back minimal.
settings.register_profile(
    "ci", max_examples=int(_OVERRIDE or 30), deadline=None, derandomize=True, database=None,
    suppress_health_check=list(HealthCheck), print_blob=False,
    phases=(Phase.explicit, Phase.reuse, Phase.generate))
settings.register_profile(
    "long", max_examples=int(_OVERRIDE or 1000), deadline=None, derandomize=False, database=None,
    suppress_health_check=list(HealthCheck), print_blob=True,
    phases=(Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink))
if PROFILE not in ("ci", "long"):
    raise ValueError(f"PMOC_FUZZ_PROFILE={PROFILE!r}: use 'ci' or 'long'")
if MODE not in ("raise", "collect"):
    raise ValueError(f"PMOC_FUZZ_MODE={MODE!r}: use 'raise' or 'collect'")


def fuzz(weight: float = 1.0):
    """This module's profile (not loaded globally: other test files keep theirs), with the
    property's share of the example budget (solves and certificates cost more)."""
    base = settings.get_profile(PROFILE)
    return settings(base, max_examples=max(3, int(round(base.max_examples * weight))))


# --- the worker client ----------------------------------------------------------------------


class _Worker:
    def __init__(self) -> None:
        self.proc = None
        self.errlog = None
        self.rebuilds = 0  # how often the extension changed under a running worker

    def start(self) -> None:
        env = dict(os.environ)
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", RUST_BACKTRACE="0",
                   PYTHONWARNINGS="ignore", PYTHONFAULTHANDLER="1", PYTHONDONTWRITEBYTECODE="1")
        paths = [p for p in sys.path if p] + [str(ROOT / "python")]
        env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
        self.errlog = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, str(HERE), "--worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.errlog, env=env, cwd=_tmpdir())
        try:
            hello = self._recv(time.monotonic() + 120)
        except (EOFError, TimeoutError):
            self.errlog.seek(0)
            raise RuntimeError(f"the fuzz worker did not start: {self.errlog.read()[-3000:].decode(errors='replace')}")
        assert hello[0] == "ready", hello

    def _recv(self, deadline):
        fd = self.proc.stdout.fileno()
        n = _FRAME.unpack(_read_exact_fd(fd, _FRAME.size, deadline))[0]
        return pickle.loads(_read_exact_fd(fd, n, deadline))

    def call(self, name, args, timeout: float):
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        try:
            _write_frame(self.proc.stdin, (name, args, timeout, MEMORY))
            out = self._recv(time.monotonic() + timeout + 120)
        except (EOFError, TimeoutError, BrokenPipeError, OSError) as exc:
            self.stop()
            return ("crash", f"the worker itself failed ({type(exc).__name__})", "")
        if out[0] == "stale":  # pmoc_rs/_core was rebuilt meanwhile: continue on the new build
            self.stop()
            self.rebuilds += 1
            return self.call(name, args, timeout)
        return out

    def stop(self) -> None:
        if self.proc is not None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self.proc = None


_WORKER = _Worker()
_TMP: list = []


@atexit.register
def _cleanup() -> None:
    _WORKER.stop()
    for d in _TMP:
        shutil.rmtree(d, ignore_errors=True)


def _tmpdir() -> str:
    if not _TMP:
        _TMP.append(tempfile.mkdtemp(prefix="pmoc-fuzz-files-"))
    return _TMP[0]


# --- recording and the contract ---------------------------------------------------------------

_STATS: dict = {}


def _current_test() -> str:
    return os.environ.get("PYTEST_CURRENT_TEST", "?").rsplit(" ", 1)[0].split("::")[-1]


def _short(x, limit: int = 1500) -> str:
    def clean(o):
        if isinstance(o, (bytes, bytearray)) and len(o) > 64:
            return f"<{len(o)} bytes>"
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return type(o)(clean(v) for v in o)
        return o

    s = _brief(clean(x), limit)
    return s


def _norm(s: str) -> str:
    s = re.sub(r"'[^']*'|\"[^\"]*\"", "'.'", s)
    return re.sub(r"0x[0-9a-f]+|-?\d+(\.\d+)?(e[+-]?\d+)?", "N", s)[:100]


def _stack_frame(text: str) -> str:
    """The innermost pmoc_rs frame of a faulthandler dump (most recent call first)."""
    for m in re.finditer(r'File "([^"]+)", line (\d+) in (\S+)', text):
        if "pmoc_rs" in m.group(1):
            return f"{_short_path(m.group(1))}:{m.group(2)} in {m.group(3)}"
    return "?"


def _signature(case: str, out: tuple) -> tuple:
    """``(signature, message)``: violations are grouped by kind and place; the message varies."""
    if out[0] == "error":
        return f"{case}: {out[1]} @ {out[3]}", _norm(out[2].splitlines()[0] if out[2] else "")
    lines = [ln.strip() for ln in out[2].splitlines() if ln.strip()]
    if out[0] == "crash":
        keys = ("memory allocation of", "panicked at", "Fatal Python error", "error", "Error")
        first = next((ln for k in keys for ln in lines if k in ln), lines[0] if lines else "")
        return f"{case}: CRASH {out[1]} @ {_stack_frame(out[2])}", _norm(first)
    return f"{case}: HANG > {out[1]:.0f} s @ {_stack_frame(out[2])}", ""


_REPLAYS: dict = {}  # (test, case, pickled args) -> a violating outcome: replays cost no second hang


def check(case: str, *args, label=None, timeout: float | None = None):
    """Runs ``case(*args)`` in the worker; a result or a ValueError passes, anything else breaks
    the contract: raised at once (mode ``raise``) or recorded for the end of the test (``collect``)."""
    test = _current_test()
    rec = _STATS.setdefault(test, {"examples": 0, "value_errors": 0, "violations": {}})
    rec["examples"] += 1
    try:
        key = (test, case, pickle.dumps(args, protocol=4))
    except Exception:  # noqa: BLE001
        key = None
    out = _REPLAYS.get(key) if key is not None else None
    if out is None:
        out = _WORKER.call(case, args, TIMEOUT if timeout is None else timeout)
    if out[0] == "ok":
        return out
    if out[0] == "value_error":
        rec["value_errors"] += 1
        return out
    if key is not None:
        _REPLAYS[key] = out
    shown = _short(args) if label is None else _short(label)
    sig, message = _signature(case, out)
    if out[0] == "error":
        detail = f"{out[1]}: {out[2]}\n--- traceback (child) ---\n{out[4]}"
    elif out[0] == "crash":
        detail = f"CRASH ({out[1]}); last output of the child:\n{out[2]}"
    else:
        detail = f"HANG: no answer within {out[1]} s; where the child was (faulthandler):\n{out[2]}"
    v = rec["violations"].setdefault(sig, {"count": 0, "input": shown, "detail": detail[:3000], "messages": {}})
    v["count"] += 1
    if len(shown) < len(v["input"]):
        v["input"], v["detail"] = shown, detail[:3000]
    if message in v["messages"] or len(v["messages"]) < 6:
        m = v["messages"].setdefault(message, {"count": 0, "input": shown})
        m["count"] += 1
        if len(shown) < len(m["input"]):
            m["input"] = shown
    if MODE == "raise":
        raise AssertionError(f"contract broken (result or ValueError expected) by {case}{shown}:\n{detail}")
    return out


@pytest.fixture(autouse=True)
def _collected_violations(request):
    """Mode ``collect``: the property ran all its examples; now fail with every distinct violation."""
    yield
    if MODE != "collect":
        return
    rec = _STATS.get(request.node.name)
    if rec and rec["violations"]:
        lines = [f"{len(rec['violations'])} distinct contract violation(s) in {rec['examples']} examples:"]
        for sig, v in rec["violations"].items():
            lines.append(f"- {sig}  [{v['count']}x]\n    shortest input: {v['input']}\n    "
                         + "\n    ".join(v["detail"].splitlines()[:6]))
        pytest.fail("\n".join(lines), pytrace=False)


def _write_stats() -> None:
    path = os.environ.get("PMOC_FUZZ_STATS")
    if path and _STATS:
        with open(path, "w") as fh:
            json.dump({"profile": PROFILE, "mode": MODE, "rebuilds": _WORKER.rebuilds, "tests": _STATS}, fh, indent=1)


atexit.register(_write_stats)

# ============================================================================================
# Strategies
# ============================================================================================

nan, inf = float("nan"), float("inf")
FINITE_SPECIALS = (0.0, -0.0, 1.0, -1.0, 0.5, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1e300, -1e300,
                   1.7976931348623157e308, -1.7976931348623157e308, 1e16, 2.0**53 + 1, math.pi)
SPECIAL_FLOATS = FINITE_SPECIALS + (nan, -nan, inf, -inf)
JUNK = (None, "", "abc", "1.5", "nan", b"1", 1j, complex(nan, 0), True, False, [], [[]], {}, (), {"a": 1},
        Fraction(1, 3), Decimal("1.5"), Decimal("nan"), 2**64, -2**64, 2**2000, np.float32(1.5), np.float16(nan),
        np.int64(-3), np.uint64(2**64 - 1), np.bool_(True), np.complex128(1 + 1j), np.array(1.0), np.array([]),
        np.array("x"), np.array([[1.0, 2.0]]), np.datetime64("2020-01-01"), np.timedelta64(3, "s"), range(3),
        frozenset([1]), bytearray(b"ab"), slice(1, 2), Ellipsis, Path("/nonexistent"))
#: Counts that are huge but must fail fast (a ValueError, never an allocation or a long loop).
HUGE_COUNTS = (2**31, 2**32 + 3, 10**12, 2**63 - 1, 2**63, 2**64, 10**30, -2**63, np.int64(2**62), np.uint64(2**64 - 1),
               1e20, 1e300)

floats_any = st.one_of(st.sampled_from(SPECIAL_FLOATS), st.floats(), st.floats(-10, 10))
floats_finite = st.one_of(st.sampled_from(FINITE_SPECIALS), st.floats(allow_nan=False, allow_infinity=False),
                          st.floats(-10, 10))
junk = st.sampled_from(JUNK)
numberish = st.one_of(floats_any, st.integers(-10, 10), junk)
texts = st.text(max_size=12)
OTHER_DTYPES = ("<f4", "<f2", "<i8", "<i4", "<u8", "|b1", "<c16", "<U3", "|S2", "<M8[s]", "<m8[s]", ">f8")


def counts(lo: int, hi: int):
    """Node counts: mostly valid, then small invalid, huge, non-integral and junk."""
    return st.one_of(st.integers(lo, hi), st.integers(lo, hi), st.integers(-3, lo + 1), st.sampled_from(HUGE_COUNTS),
                     st.sampled_from([float(lo + 1), lo + 0.5, nan, inf, np.float64(lo), np.int32(lo + 1)]), junk)


def shapes_for(w: int):
    return st.sampled_from([(w,), (w,), (0,), (w + 1,), (max(w - 1, 0),), (1, w), (2, w), (0, w), (w, 1), (),
                            (1, 1, w)])


def vectors(w: int, elements=floats_any):
    """Array-likes meant to have ``w`` entries: valid lists, float arrays of odd shapes and values,
    other dtypes, ragged lists, junk."""
    return st.one_of(
        st.lists(st.floats(-4, 4), min_size=w, max_size=w),
        st.lists(elements, min_size=w, max_size=w),
        hnp.arrays(np.float64, shapes_for(w), elements=elements),
        hnp.arrays(st.sampled_from(OTHER_DTYPES), shapes_for(w)),
        st.lists(st.one_of(elements, junk), max_size=w + 2),
        st.lists(st.lists(st.floats(-2, 2), max_size=3), min_size=1, max_size=3),
        st.builds(lambda xs: np.array(xs, dtype=object), st.lists(st.one_of(st.floats(-2, 2), st.none(), texts),
                                                                  min_size=w, max_size=w)),
        junk,
    )


def states(w: int):
    """``q``/``v``/``u`` inputs: mostly (w,) or (N, w) float arrays with any values, else anything."""
    shape = st.one_of(st.just((w,)), st.integers(0, 3).map(lambda n: (n, w)))
    return st.one_of(hnp.arrays(np.float64, shape, elements=floats_any),
                     hnp.arrays(np.float64, shape, elements=st.floats(-5, 5)),
                     vectors(w))


POSITIVE = st.one_of(st.floats(0.05, 3.0), st.sampled_from([1.0, 0.5, 1e-300, 5e-324, 1e-8, 1e8, 1e100, 1e300]))


def actuated_specs(n: int):
    return st.one_of(
        st.none(), st.lists(st.booleans(), min_size=n, max_size=n),
        st.lists(st.integers(0, n - 1), unique=True, max_size=n),
        st.lists(st.integers(-2, n + 1), max_size=n + 1), st.lists(st.booleans(), max_size=n + 2),
        hnp.arrays(st.sampled_from(["|b1", "<i8", "<u8", "<f8", "<U1"]), shapes_for(n)), junk)


@st.composite
def chain_specs(draw, max_links: int = 3, weird_actuation: bool = True):
    """Valid-ish chains (any positive sizes, tiny and huge included), as a spec built in the child."""
    n = draw(st.integers(1, max_links))
    act = draw(actuated_specs(n) if weird_actuation else st.lists(st.booleans(), min_size=n, max_size=n))
    gravity = draw(st.one_of(st.floats(-10, 10), st.sampled_from([1.0, 0.0, 1e300, -1e300, 5e-324])))
    if draw(st.booleans()):
        return {MARK: "chain", "kind": "rods", "lengths": draw(st.lists(POSITIVE, min_size=n, max_size=n)),
                "actuated": act, "density": draw(POSITIVE), "gravity": gravity}
    jt = draw(st.text("RP", min_size=n, max_size=n))
    lengths = [draw(POSITIVE) if c == "R" else draw(st.one_of(st.just(0.0), POSITIVE)) for c in jt]
    nonneg = st.one_of(st.just(0.0), POSITIVE)
    return {MARK: "chain", "kind": "general", "lengths": lengths,
            "masses": draw(st.lists(POSITIVE, min_size=n, max_size=n)),
            "com": draw(st.lists(st.one_of(st.floats(-2, 2), POSITIVE), min_size=n, max_size=n)),
            "inertia": draw(st.lists(nonneg, min_size=n, max_size=n)), "joint_types": jt, "actuated": act,
            "gravity": gravity}


def n_links_of(spec) -> int:
    return len(spec["lengths"])


PRESETS = ("acrobot", "3crobot", "3crobot-l", "pendulum", "cart-double-pendulum", "chain-2", "chain-3")
ALL_PRESETS = PRESETS + tuple(f"chain-{k}" for k in range(4, 11))
METHODS = ("pmoc", "dae", "ode", "galerkin", "dmoc")
GRIDS = ("chebyshev-lobatto", "chebyshev-gauss", "legendre-lobatto", "legendre-gauss")
METRICS = ("gauss", "lobatto", "quadrature")
FAMILIES = ("legendre", "chebyshev", "jacobi")
PROBLEM_FIELDS = ("name", "chain", "q0", "v0", "qf", "vf", "tf_bounds", "design", "design_bounds",
                  "design_equalities", "q_bounds", "u_bounds", "effort_weights", "time_weight", "preset",
                  "description")


def _field_junk(field: str, d: int):
    vec = vectors(d)
    pairs = st.one_of(st.tuples(numberish, numberish), st.lists(numberish, max_size=3), junk)
    return {
        "name": st.one_of(texts, junk), "description": st.one_of(texts, junk),
        "chain": st.sampled_from([None, "acrobot", 3, 1.5, (), {"a": 1}]),
        "q0": vec, "v0": vec, "qf": vec, "vf": vec,
        "tf_bounds": st.one_of(st.tuples(numberish, numberish), st.lists(floats_any, max_size=3), junk,
                               hnp.arrays(np.float64, st.sampled_from([(2,), (3,), (1, 2), ()]))),
        "design": st.one_of(st.lists(st.one_of(st.integers(-3, d + 2), junk), max_size=3), junk, texts,
                            st.lists(st.floats(-1, 3), max_size=2)),
        "design_bounds": st.one_of(st.lists(pairs, max_size=3), junk),
        "design_equalities": st.one_of(st.lists(st.one_of(st.tuples(st.lists(numberish, max_size=3), numberish),
                                                          st.lists(numberish, max_size=3), junk), max_size=2), junk),
        "q_bounds": st.one_of(st.tuples(vec, vec), st.lists(vec, max_size=3), junk,
                              hnp.arrays(np.float64, st.sampled_from([(2, d), (d, 2), (2,)]), elements=floats_any)),
        "u_bounds": st.one_of(st.tuples(vec, vec), st.lists(vec, max_size=3), junk),
        "effort_weights": st.one_of(vectors(d), vectors(1), junk),
        "time_weight": numberish,
        "preset": st.one_of(st.sampled_from(ALL_PRESETS), texts, junk),
    }[field]


@st.composite
def problem_specs(draw, corrupt: int = 0, max_links: int = 3):
    """A Problem spec: valid-ish values with extremes (huge boundary values, tiny/huge times and
    lengths, degenerate equalities), then up to ``corrupt`` fields replaced by junk."""
    chain = draw(chain_specs(max_links=max_links, weird_actuation=False))
    d = n_links_of(chain)
    act = [bool(a) for a in chain["actuated"]]
    na = sum(act)
    coord = st.one_of(st.floats(-4, 4), st.sampled_from([0.0, -0.0, math.pi, 1e300, -1e300, 1e20, 5e-324, 1e8]))
    vec = st.lists(coord, min_size=d, max_size=d)
    tf_lo = draw(st.one_of(st.floats(0.5, 5), st.sampled_from([1.0, 5e-324, 1e-300, 1e-8, 1e8, 1e300])))
    tf_hi = draw(st.one_of(st.just(tf_lo), st.floats(1, 10).map(lambda f: tf_lo * f),
                           st.sampled_from([1e300, 1.7976931348623157e308])))
    kw = {"name": draw(st.one_of(st.just("fuzz"), texts)), "chain": chain, "q0": draw(vec), "v0": draw(vec),
          "qf": draw(vec), "vf": draw(vec), "tf_bounds": (tf_lo, max(tf_lo, tf_hi))}
    design = draw(st.lists(st.integers(0, d - 1), unique=True, max_size=min(d, 2)))
    if design:
        kw["design"] = tuple(design)
        bnd = st.one_of(st.tuples(st.floats(0.05, 1.0), st.floats(1.0, 3.0)),
                        st.sampled_from([(1e-300, 1e-300), (5e-324, 1.0), (1e300, 1e300), (0.5, 0.5), (1.0, 1e300)]))
        kw["design_bounds"] = tuple(draw(bnd) for _ in design)
        eqs = draw(st.lists(st.tuples(st.lists(st.one_of(st.floats(-2, 2), st.just(0.0)), min_size=len(design),
                                               max_size=len(design)), st.floats(-2, 2)), max_size=2))
        kw["design_equalities"] = tuple((tuple(c), r) for c, r in eqs)
    bound = st.one_of(st.floats(-10, 10), st.sampled_from([inf, -inf, 0.0, 1e300, -1e300]))
    for key in ("q_bounds", "u_bounds"):
        if draw(st.booleans()):
            a, b = draw(st.lists(bound, min_size=d, max_size=d)), draw(st.lists(bound, min_size=d, max_size=d))
            kw[key] = (np.minimum(a, b), np.maximum(a, b))
    if draw(st.booleans()):
        weight = st.one_of(st.floats(0, 10), st.sampled_from([0.0, 1e300, 5e-324]))
        kw["effort_weights"] = draw(st.lists(weight, min_size=na, max_size=na) | st.lists(weight, min_size=d, max_size=d))
    if draw(st.booleans()):
        kw["time_weight"] = draw(st.one_of(st.floats(0, 10), st.sampled_from([0.0, 1e300, 5e-324])))
    if draw(st.booleans()):
        kw["preset"] = draw(st.sampled_from(ALL_PRESETS))
    for field in draw(st.sets(st.sampled_from(PROBLEM_FIELDS), max_size=corrupt)) if corrupt else ():
        kw[field] = draw(_field_junk(field, d))
    return {MARK: "problem", "kw": kw}


# --- solution files -------------------------------------------------------------------------

#: Real solution files, made once by the worker (Ipopt bounded; converged or not, all valid files).
BASE_SPECS = {
    "acrobot-pmoc": ("acrobot", dict(n=8, guess="linear", max_iter=5)),
    "pendulum-hp": ("pendulum", dict(n=6, segments=2, guess="linear", max_iter=30)),
    "acrobot-dmoc": ("acrobot", dict(method="dmoc", n=6, guess="linear", max_iter=5)),
    "3crobot-l-ode": ("3crobot-l", dict(method="ode", n=6, guess="random:1", max_iter=5)),
}
_BASES: dict = {}


def base_solution(key: str) -> bytes:
    if key not in _BASES:
        problem, kw = BASE_SPECS[key]
        out = _WORKER.call("case_make_solution", (problem, kw), 120)
        assert out[0] == "ok", f"could not make the base solution {key}: {out}"
        _BASES[key] = out[1]
    return _BASES[key]


def _npz_members(data: bytes) -> dict:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return {i.filename: zf.read(i.filename) for i in zf.infolist()}


def _zip(members: dict, method=zipfile.ZIP_STORED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    return buf.getvalue()


def _npy(arr) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=True)
    return buf.getvalue()


def _npy_raw(descr, shape, fortran: bool, data: bytes) -> bytes:
    header = f"{{'descr': {descr!r}, 'fortran_order': {fortran}, 'shape': {shape!r}, }}".encode("latin1")
    pad = 64 - (10 + len(header) + 1) % 64
    header += b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + data


SOLUTION_KEYS = ("t", "q", "v", "u", "tf", "lengths", "masses", "com", "inertia", "gravity", "joint_types",
                 "actuated", "problem", "method", "grid", "metric", "status", "success", "cost", "iterations", "n",
                 "params_names", "params_values", "guess", "timings_json", "history_json", "refinement_json",
                 "certified", "problem_json", "segment_bounds", "multipliers__dynamics")
NUMERIC_KEYS = ("t", "q", "v", "u", "tf", "lengths", "masses", "com", "inertia", "gravity", "cost", "segment_bounds",
                "params_values", "n", "iterations")
JSON_KEYS = ("timings_json", "history_json", "refinement_json", "problem_json")
PROBLEM_JSON_FIELDS = ("q0", "v0", "qf", "vf", "effort_weights", "time_weight", "tf_bounds", "design", "chain",
                       "name", "preset")

json_values = st.recursive(st.none() | st.booleans() | st.floats() | st.integers(-10**20, 10**20) | texts,
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(texts, c, max_size=3), max_leaves=8)
json_texts = st.one_of(json_values.map(json.dumps), texts,
                       st.sampled_from(["[" * k + "]" * k for k in (10, 2000, 200000)] + ["{", "NaN", "1e999", ""]))
npz_values = st.one_of(
    hnp.arrays(st.sampled_from(("<f8",) + OTHER_DTYPES), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)),
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=14), elements=floats_any),
    texts.map(np.array), json_texts.map(np.array),
    st.lists(texts, max_size=3).map(lambda xs: np.array(xs, dtype=str)),
    st.lists(st.one_of(st.floats(), st.none()), max_size=3).map(lambda xs: np.array(xs, dtype=object)),
)
npy_headers = st.tuples(
    st.sampled_from(["<f8", "<U3", "|b1", "<i8", "|O", "<c16", ">f8", "|V8", "<M8[s]", "garbage", "<f8,<i4"]),
    st.one_of(st.tuples(st.sampled_from([0, 1, 2, 12, -1, 10**6, 10**9, 10**12, 2**62, 2**64]),
                        st.sampled_from([2, 1, 0, 10**9])),
              st.tuples(st.sampled_from([1, 12, 2**40, 2**63, -5]))),
    st.booleans(), st.sampled_from([b"", b"\x00" * 8, b"\x00" * 192, b"\xff" * 100]))
struct_ops = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(SOLUTION_KEYS), npz_values),
    st.tuples(st.just("drop"), st.sampled_from(SOLUTION_KEYS)),
    st.tuples(st.just("perturb"), st.sampled_from(NUMERIC_KEYS), st.floats(0, 1), floats_any),
    st.tuples(st.just("reshape"), st.sampled_from(NUMERIC_KEYS + ("joint_types", "actuated")),
              st.sampled_from(["flat", "T", "scalar", "triple", "empty", "2d"])),
    st.tuples(st.just("json"), st.sampled_from(JSON_KEYS), json_texts),
    st.tuples(st.just("problem_json"), st.sampled_from(PROBLEM_JSON_FIELDS), json_values),
    st.tuples(st.just("raw_npy"), st.sampled_from(SOLUTION_KEYS), npy_headers),
    st.tuples(st.just("rezip"), st.sampled_from([zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA])),
)


def apply_struct_ops(data: bytes, ops) -> bytes:
    """Well-formed zips whose members have wrong dtypes/shapes/values (CRCs are right)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    members = _npz_members(data)
    method = zipfile.ZIP_STORED
    for op in ops:
        kind, key = op[0], op[1] if len(op) > 1 else None
        name = f"{key}.npy"
        if kind == "set":
            members[name] = _npy(op[2])
        elif kind == "drop":
            members.pop(name, None)
        elif kind == "perturb" and key in arrays:
            a = np.array(arrays[key], dtype=float)
            if a.size:
                a.reshape(-1)[min(int(op[2] * a.size), a.size - 1)] = op[3]
            members[name] = _npy(a)
        elif kind == "reshape" and key in arrays:
            a = arrays[key]
            a = {"flat": lambda: a.reshape(-1), "T": lambda: a.T, "scalar": lambda: a.reshape(-1)[:1].reshape(()),
                 "triple": lambda: np.stack([a] * 3), "empty": lambda: a.reshape(-1)[:0],
                 "2d": lambda: a.reshape(1, -1)}[op[2]]() if (a.size or op[2] not in ("scalar",)) else a
            members[name] = _npy(a)
        elif kind == "json":
            members[name] = _npy(np.array(op[2]))
        elif kind == "problem_json" and "problem_json" in arrays:
            d = json.loads(str(arrays["problem_json"][()]))
            d[key] = op[2]
            members["problem_json.npy"] = _npy(np.array(json.dumps(d)))
        elif kind == "raw_npy":
            descr, shape, fortran, payload = op[2]
            members[name] = _npy_raw(descr, shape, fortran, payload)
        elif kind == "rezip":
            method = op[1]
    return _zip(members, method)


REGIONS = ("any", "head", "tail")
raw_ops = st.one_of(
    st.tuples(st.just("flip"), st.sampled_from(REGIONS), st.integers(0, 10**6), st.integers(0, 7)),
    st.tuples(st.just("set"), st.sampled_from(REGIONS), st.integers(0, 10**6), st.integers(0, 255)),
    st.tuples(st.just("truncate"), st.sampled_from(REGIONS), st.integers(0, 10**6)),
    st.tuples(st.just("insert"), st.sampled_from(REGIONS), st.integers(0, 10**6), st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("delete"), st.sampled_from(REGIONS), st.integers(0, 10**6), st.integers(1, 64)),
    st.tuples(st.just("cd_field"), st.integers(0, 40),
              st.sampled_from([("flags", 8, 2), ("method", 10, 2), ("crc", 16, 4), ("csize", 20, 4), ("usize", 24, 4),
                               ("name_len", 28, 2), ("extra_len", 30, 2), ("comment_len", 32, 2), ("offset", 42, 4)]),
              st.sampled_from([0, 1, 8, 12, 14, 99, 0xFFFF, 2**31, 2**32 - 1])),
)


def apply_raw_ops(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op in ops:
        if op[0] == "cd_field":
            starts = [m.start() for m in re.finditer(re.escape(b"PK\x01\x02"), bytes(b))]
            if not starts:
                continue
            at = starts[op[1] % len(starts)]
            _, off, size = op[2]
            value = op[3] % (1 << (8 * size))
            b[at + off:at + off + size] = value.to_bytes(size, "little")
            continue
        kind, region, pos = op[0], op[1], op[2]
        n = len(b)
        if n == 0:
            break
        lo, hi = {"any": (0, n), "head": (0, min(n, 128)), "tail": (max(0, n - 4096), n)}[region]
        i = lo + pos % max(1, hi - lo)
        if kind == "flip":
            b[i] ^= 1 << op[3]
        elif kind == "set":
            b[i] = op[3]
        elif kind == "truncate":
            del b[i:]
        elif kind == "insert":
            b[i:i] = op[3]
        elif kind == "delete":
            del b[i:i + op[3]]
    return bytes(b)


def solution_file(key: str) -> str:
    path = os.path.join(_tmpdir(), f"{key}.npz")
    if not os.path.exists(path):
        with open(path, "wb") as fh:
            fh.write(base_solution(key))
    return path


def special_paths() -> list:
    tmp = _tmpdir()
    junk_file, empty_file = os.path.join(tmp, "junk.npz"), os.path.join(tmp, "empty.npz")
    if not os.path.exists(junk_file):
        with open(junk_file, "wb") as fh:
            fh.write(b"PK\x03\x04" + b"\x00" * 100)
        open(empty_file, "wb").close()
        os.makedirs(os.path.join(tmp, "adir.npz"), exist_ok=True)
    return [solution_file("acrobot-pmoc"), junk_file, empty_file, os.path.join(tmp, "adir.npz"), tmp,
            os.path.join(tmp, "missing.npz"), "/dev/null", "/dev/zero", "/", "", ".", "\x00", "a\x00b.npz",
            "x" * 5000, "/proc/self/mem", Path(solution_file("pendulum-hp"))]


N_SPECIAL_PATHS = 16
special_path_values = st.integers(0, N_SPECIAL_PATHS - 1).map(lambda i: special_paths()[i])


# Guesses: the strings pm.solve / initial_guess take, junk, and solutions (objects and files).
GUESS_SPECS = ("paper", "linear", "random:0", "random:7", "random:-1", "random:abc", "random:", "random:1.5",
               "random: 1", "random:99999999999999999999999999", "random:" + "9" * 5000, "random:\u0663", "",
               "paper ", "\x00", "/nonexistent.npz", "a" * 5000)


def guess_values(draw_solution: bool = True):
    options = [st.sampled_from(GUESS_SPECS), texts, junk,
               st.builds(lambda s: f"random:{s}", st.one_of(st.integers(-5, 2**70).map(str), texts))]
    if draw_solution:
        options += [st.sampled_from(sorted(BASE_SPECS)).map(lambda k: {MARK: "solution", "data": base_solution(k)}),
                    st.sampled_from(sorted(BASE_SPECS)).map(solution_file), special_path_values]
    return st.one_of(*options)
