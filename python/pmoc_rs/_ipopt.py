"""The only module that imports cyipopt: one Ipopt run on an NLP given by callbacks.

Two drivers run the same Ipopt (the library cyipopt's wheel ships): ``"c"``, Ipopt's C interface
called from Rust (``_core.ipopt_solve``: the callbacks evaluate the Rust NLP and write into
Ipopt's arrays with the GIL released, nothing per value in Python), the default whenever that
library is found; and ``"cyipopt"``, cyipopt's ``Problem`` (its callbacks copy each Jacobian and
Hessian value through a Python index, ~90 ns per value: 45 ms per iteration at 1392 nodes of
the condensed ``ode``). ``PMOC_IPOPT_DRIVER=cyipopt`` forces the latter (``bench/`` compares
them), ``PMOC_IPOPT_LIBRARY`` names another libipopt 3.14.

Known traps handled here (from cyipopt's users): Ipopt wants the Hessian's lower triangle
only (the Rust core emits exactly that); ``n`` and ``m`` must be plain Python ints; option
values are strictly typed (an int option given as a float is an error, so values are checked
here and the error names the option); cyipopt's ``info`` has no iteration count, so it is taken
from the ``intermediate`` callback; Ipopt's ``new_x`` flag does not reach Python, so the Rust
core caches its point-wise evaluation per ``z`` instead.
"""

from __future__ import annotations

import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Mapping, Optional

import numpy as np

from pmoc_rs import _core
from pmoc_rs.errors import InvalidInput, SingularMatrixError

__all__ = ["IpoptResult", "run_ipopt", "STATUS_NAMES", "SUCCESS_CODES", "INTERRUPTED", "interruptible",
           "interrupt_requested", "clear_interrupt", "request_interrupt"]

#: Ipopt's ApplicationReturnStatus codes (IpReturnCodes_inc.h).
STATUS_NAMES = {
    0: "solve_succeeded",
    1: "solved_to_acceptable_level",
    2: "infeasible_problem_detected",
    3: "search_direction_becomes_too_small",
    4: "diverging_iterates",
    5: "user_requested_stop",
    6: "feasible_point_found",
    -1: "maximum_iterations_exceeded",
    -2: "restoration_failed",
    -3: "error_in_step_computation",
    -4: "maximum_cputime_exceeded",
    -5: "maximum_walltime_exceeded",
    -10: "not_enough_degrees_of_freedom",
    -11: "invalid_problem_definition",
    -12: "invalid_option",
    -13: "invalid_number_detected",
    -100: "unrecoverable_exception",
    -101: "nonipopt_exception_thrown",
    -102: "insufficient_memory",
    -199: "internal_error",
}
#: Statuses reported as ``success``: converged to ``tol``, or to Ipopt's acceptable tolerances
#: (the status string says which).
SUCCESS_CODES = (0, 1)

# Options whose values Ipopt reads as integers / strings; everything else numeric is a float.
_INT_OPTIONS = {"max_iter", "print_level", "acceptable_iter", "limited_memory_max_history",
                "max_soc", "watchdog_shortened_iter_trigger", "file_print_level",
                "max_refinement_steps", "min_refinement_steps", "print_frequency_iter",
                "mumps_mem_percent", "mumps_pivot_order", "mumps_permuting_scaling", "mumps_scaling",
                "mumps_print_level", "max_resto_iter"}


@dataclass
class IpoptResult:
    x: np.ndarray
    status_code: int
    status: str
    message: str
    success: bool
    iterations: int
    obj: float
    mult_g: np.ndarray
    mult_x_L: np.ndarray
    mult_x_U: np.ndarray
    ipopt_s: float
    callbacks_s: float
    history: list = field(default_factory=list)


def _typed_option(key: str, value: Any) -> Any:
    if isinstance(value, bool):
        raise InvalidInput(f"Ipopt option {key}={value!r}: booleans are not Ipopt values (use 'yes'/'no')")
    if key in _INT_OPTIONS:
        if isinstance(value, (int, np.integer)) or (isinstance(value, float) and value.is_integer()):
            return int(value)
        raise InvalidInput(f"Ipopt option {key}={value!r} must be an integer")
    if isinstance(value, (int, float, np.integer, np.floating)):
        v = float(value)
        if not np.isfinite(v):
            raise InvalidInput(f"Ipopt option {key}={value!r} must be finite")
        return v
    if isinstance(value, str):
        return value
    raise InvalidInput(f"Ipopt option {key}={value!r} has an unsupported type {type(value).__name__}")


class _Callbacks:
    """cyipopt's problem object: every call is one crossing into Rust, timed."""

    def __init__(self, core: Any, progress: Optional[Callable[[Dict[str, float]], None]]) -> None:
        self.core = core
        self.progress = progress
        self.seconds = 0.0
        self.iterations = 0
        self.history: list = []
        self._jac_structure = core.jacobian_structure()
        self._hess_structure = core.hessian_structure()

    def _timed(self, f: Callable, *args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return f(*args)
        finally:
            self.seconds += time.perf_counter() - t0

    def objective(self, x: np.ndarray) -> float:
        return self._timed(self.core.objective, x)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self._timed(self.core.gradient, x)

    def constraints(self, x: np.ndarray) -> np.ndarray:
        return self._timed(self.core.constraints, x)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        return self._timed(self.core.jacobian, x)

    def jacobianstructure(self):
        return self._jac_structure

    def hessian(self, x: np.ndarray, lagrange: np.ndarray, obj_factor: float) -> np.ndarray:
        return self._timed(self.core.hessian, x, float(obj_factor), np.ascontiguousarray(lagrange, dtype=float))

    def hessianstructure(self):
        return self._hess_structure

    def intermediate(self, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
                     regularization_size, alpha_du, alpha_pr, ls_trials) -> bool:
        self.iterations = int(iter_count)
        if _INTERRUPT.is_set():
            return False  # Ipopt stops with user_requested_stop; run_ipopt reports "interrupted"
        row = {"iter": int(iter_count), "obj": float(obj_value), "inf_pr": float(inf_pr),
               "inf_du": float(inf_du), "mu": float(mu)}
        self.history.append(row)
        if self.progress is not None:
            self.progress(row)
        return True


_LINEAR_SOLVERS = ("mumps", "ma27", "ma57", "ma77", "ma86", "ma97", "pardiso", "pardisomkl", "spral", "wsmp")


_PROBE = """
import sys
import numpy as np
import cyipopt

class P:  # min (x - 1)^2 subject to x = 1: solvable by any working linear solver
    def objective(self, x): return float((x[0] - 1.0) ** 2)
    def gradient(self, x): return np.array([2.0 * (x[0] - 1.0)])
    def constraints(self, x): return np.array([x[0]])
    def jacobian(self, x): return np.array([1.0])

nlp = cyipopt.Problem(n=1, m=1, problem_obj=P(), lb=[-10.0], ub=[10.0], cl=[1.0], cu=[1.0])
for k, v in (("print_level", 0), ("sb", "yes"), ("hessian_approximation", "limited-memory"),
             ("linear_solver", sys.argv[1])):
    nlp.add_option(k, v)
_, info = nlp.solve(np.array([0.0]))
sys.exit(0 if int(info["status"]) in (0, 1) else 3)
"""


def available_linear_solvers() -> list:
    """The linear solvers this Python's Ipopt can actually load and use.

    Each candidate is probed on a 1-variable NLP in a child process: a failed option assignment
    can leave Ipopt's C++ state unusable (a later solve in the same process was seen to crash),
    so the probe never runs in the caller's process. Only called on the error path."""
    import subprocess
    import sys

    found = []
    for name in _LINEAR_SOLVERS:
        try:
            r = subprocess.run([sys.executable, "-c", _PROBE, name], capture_output=True, timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if r.returncode == 0:
            found.append(name)
    return found


#: The values of ``PMOC_IPOPT_DRIVER``.
DRIVERS = ("c", "cyipopt")


def ipopt_library() -> Optional[str]:
    """The path of the Ipopt shared library that cyipopt's wheel ships (``PMOC_IPOPT_LIBRARY``
    when set), or None when there is none to open (then cyipopt drives Ipopt)."""
    import glob
    import importlib.util
    import os

    env = os.environ.get("PMOC_IPOPT_LIBRARY")
    if env:
        if not os.path.isfile(env):
            raise InvalidInput(f"PMOC_IPOPT_LIBRARY={env!r} is not a file")
        return env
    spec = importlib.util.find_spec("ipopt_wrapper")  # cyipopt's extension module
    if spec is None or not spec.origin:
        return None
    site = os.path.dirname(spec.origin)
    found = sorted(glob.glob(os.path.join(site, "cyipopt_wheels.libs", "libipopt*.so*")))
    return found[0] if found else None


def driver() -> str:
    """The driver :func:`run_ipopt` uses (module doc): ``PMOC_IPOPT_DRIVER`` when set, else
    ``"c"`` when :func:`ipopt_library` finds the library, else ``"cyipopt"``."""
    return _driver_and_library()[0]


def _driver_and_library() -> tuple:
    """``(driver(), the library the "c" driver opens or None)``, the library looked up once."""
    import os

    env = os.environ.get("PMOC_IPOPT_DRIVER")
    if env and env not in DRIVERS:
        raise InvalidInput(f"PMOC_IPOPT_DRIVER={env!r}; valid: {', '.join(DRIVERS)}")
    if env == "cyipopt":
        return "cyipopt", None
    library = ipopt_library()
    if env == "c" and library is None:
        raise InvalidInput("PMOC_IPOPT_DRIVER=c but no Ipopt library was found (set PMOC_IPOPT_LIBRARY)")
    return ("c", library) if library is not None else ("cyipopt", None)


#: Set by the SIGINT handler that :func:`interruptible` installs; read by every Ipopt iteration.
_INTERRUPT = threading.Event()


@contextmanager
def interruptible():
    """While inside, SIGINT (Ctrl-C) stops the running Ipopt at its next iteration instead of
    being swallowed by the C library; outside, the previous handler is back. Only the main
    thread can own signal handlers: elsewhere this is a no-op (the caller's own handler rules).
    A second SIGINT while a stop is pending raises KeyboardInterrupt as usual."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):  # noqa: ARG001
        if _INTERRUPT.is_set():
            raise KeyboardInterrupt
        _INTERRUPT.set()

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


_LOCAL = threading.local()


@contextmanager
def job():
    """One user-level job (a solve, a refinement, a search): entering the outermost one forgets
    an old interrupt, and SIGINT anywhere inside (in Ipopt or between solves) sets the flag that
    stops the current Ipopt run and that refinement and search check between runs."""
    depth = getattr(_LOCAL, "depth", 0)
    if depth == 0 and threading.current_thread() is threading.main_thread():
        _INTERRUPT.clear()
    _LOCAL.depth = depth + 1
    try:
        with interruptible():
            yield
    finally:
        _LOCAL.depth = depth


def interrupt_requested() -> bool:
    """Whether a SIGINT arrived since :func:`clear_interrupt` (refinement and search stop on it)."""
    return _INTERRUPT.is_set()


def clear_interrupt() -> None:
    _INTERRUPT.clear()


def request_interrupt() -> None:
    """Ask the running (and any later) Ipopt solve in this process to stop at its next iteration."""
    _INTERRUPT.set()


#: The status of a solve stopped by SIGINT / :func:`request_interrupt` (Ipopt's user_requested_stop).
INTERRUPTED = "interrupted"


def run_ipopt(core: Any, x0: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              options: Mapping[str, Any], hessian: str = "exact",
              progress: Optional[Callable[[Dict[str, float]], None]] = None,
              cl: Optional[np.ndarray] = None, cu: Optional[np.ndarray] = None) -> IpoptResult:
    """Solves ``min f(z) s.t. cl <= c(z) <= cu, lb <= z <= ub`` with Ipopt (MUMPS); ``cl = cu = 0``
    (equalities) unless given."""
    if hessian not in ("exact", "limited-memory"):
        raise InvalidInput(f"hessian={hessian!r}; valid: 'exact', 'limited-memory'")
    cb = _Callbacks(core, progress)
    m = int(core.n_cons)
    cl = np.zeros(m) if cl is None else np.asarray(cl, dtype=float)
    cu = np.zeros(m) if cu is None else np.asarray(cu, dtype=float)
    opts: Dict[str, Any] = {"print_level": 0, "sb": "yes", "hessian_approximation": hessian,
                            "honor_original_bounds": "yes"}
    opts.update(options)
    typed = [(key, _typed_option(key, value)) for key, value in opts.items()]
    # The C driver evaluates the Rust NLP directly: a Python wrapper around it (a bench's timer)
    # goes through cyipopt.
    library = _driver_and_library()[1] if isinstance(core, _core.NlpCore) else None
    x0 = np.ascontiguousarray(x0, dtype=float)
    t0 = time.perf_counter()
    with interruptible():
        try:
            if library is not None:
                info = _solve_c(core, library, x0, lb, ub, cl, cu, typed, cb)
                x = info["x"]
            else:
                x, info = _solve_cyipopt(core, x0, lb, ub, cl, cu, typed, cb)
        except SingularMatrixError as exc:
            # Physical chains have an SPD mass matrix at every q: singular means degenerate data.
            raise InvalidInput(f"the chain's mass matrix became singular during the solve ({exc}): degenerate "
                               "chain data (lengths, masses, inertias, gravity)") from None
    ipopt_s = time.perf_counter() - t0
    code = int(info["status"])
    status = STATUS_NAMES.get(code, f"status_{code}")
    if code == 5 and _INTERRUPT.is_set():
        status = INTERRUPTED
    if code == -12:  # invalid_option: bad input, not a failed solve
        given = ", ".join(f"{k}={v!r}" for k, v in options.items()) or "(none)"
        extra = ""
        if "linear_solver" in opts:
            extra = f"; linear solvers available in this Ipopt build: {', '.join(available_linear_solvers())}"
        raise InvalidInput(f"Ipopt rejected the options {given} (invalid_option){extra}")
    msg = info.get("status_msg", status.replace("_", " "))
    msg = msg.decode() if isinstance(msg, bytes) else str(msg)
    return IpoptResult(
        x=np.asarray(x, dtype=float), status_code=code, status=status,
        message=msg, success=code in SUCCESS_CODES, iterations=cb.iterations, obj=float(info["obj_val"]),
        mult_g=np.asarray(info["mult_g"], dtype=float), mult_x_L=np.asarray(info["mult_x_L"], dtype=float),
        mult_x_U=np.asarray(info["mult_x_U"], dtype=float), ipopt_s=ipopt_s,
        callbacks_s=float(info.get("callbacks_s", cb.seconds)),
        history=cb.history)


def _solve_cyipopt(core: Any, x0: np.ndarray, lb: np.ndarray, ub: np.ndarray, cl: np.ndarray, cu: np.ndarray,
                   typed: list, cb: _Callbacks) -> tuple:
    """One run through cyipopt's ``Problem`` (the fallback driver)."""
    import cyipopt

    nlp = cyipopt.Problem(n=int(core.n_vars), m=int(core.n_cons), problem_obj=cb, lb=lb, ub=ub, cl=cl, cu=cu)
    for key, value in typed:
        try:
            nlp.add_option(key, value)
        except (TypeError, ValueError) as exc:  # unknown name or value of the wrong kind
            raise InvalidInput(f"Ipopt rejected the option {key}={value!r}: {' '.join(str(exc).split())}") from None
    return nlp.solve(x0)


def _solve_c(core: Any, library: str, x0: np.ndarray, lb: np.ndarray, ub: np.ndarray, cl: np.ndarray,
             cu: np.ndarray, typed: list, cb: _Callbacks) -> Dict[str, Any]:
    """One run through Ipopt's C interface from Rust (``_core.ipopt_solve``); ``cb.intermediate``
    is called once per iteration, as cyipopt calls it."""
    import cyipopt  # noqa: F401  (loads libipopt with its bundled MUMPS, which have no RPATH of their own)

    f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    try:
        return _core.ipopt_solve(core, library, x0, f64(lb), f64(ub), f64(cl), f64(cu), typed, cb.intermediate)
    except InvalidInput:
        raise
    except ValueError as exc:  # a rejected option: the message names it
        if "option" not in str(exc):
            raise
        raise InvalidInput(" ".join(str(exc).split())) from None
