"""Helpers shared by the bench scripts (run them from the repository root: ``python bench/X.py``)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from typing import Any, Dict, Optional, Sequence, Tuple


def provenance() -> str:
    """Git HEAD (with a ``+dirty`` mark) and the build time of the loaded ``_core`` extension."""
    import datetime
    import subprocess as _sp

    from pmoc_rs import _core

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = _sp.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        dirty = _sp.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no", "rust"],
                        capture_output=True, text=True).stdout.strip()
    except OSError:
        head, dirty = "?", ""
    built = datetime.datetime.fromtimestamp(os.path.getmtime(_core.__file__)).strftime("%Y-%m-%d %H:%M:%S")
    return f"git {head}{'+dirty rust/' if dirty else ''}, _core built {built}"


#: One line of Ipopt's timing statistics (``print_timing_statistics yes``):
#: ``Name.....: CPU (sys: SYS wall: WALL)`` (CPU is user time).
_IPOPT_TIMER = re.compile(r"^\s*(\S[^.:\n]*?)\.*:\s+([-\d.]+) \(sys:\s+([-\d.]+) wall:\s+([-\d.]+)\)", re.M)


def ipopt_timers(text: str) -> Dict[str, Tuple[float, float, float]]:
    """Ipopt's timing statistics in ``text``: ``{name: (user, sys, wall)}`` in seconds."""
    return {m.group(1).strip(): (float(m.group(2)), float(m.group(3)), float(m.group(4)))
            for m in _IPOPT_TIMER.finditer(text)}


def same_path(r: Dict[str, Any], b: Dict[str, Any]) -> bool:
    """The same iteration count and final objective to 1e-9 (relative) as the baseline run ``b``."""
    return r["iterations"] == b["iterations"] and abs(r["cost"] - b["cost"]) <= 1e-9 * max(1.0, abs(b["cost"]))


def run_child(script: str, args: Sequence[str], pythonpath: Optional[str], label: str,
              env: Optional[Dict[str, str]] = None) -> Tuple[Dict[str, Any], str]:
    """Run ``script --child ARGS`` in a fresh interpreter whose ``PYTHONPATH`` starts with
    ``pythonpath`` (when given), ``env`` on top of this process's environment; the child prints one
    ``RESULT {json}`` line. Returns that object and the child's whole stdout; a child that fails
    or prints no result is a RuntimeError naming ``label``."""
    full = dict(os.environ, **(env or {}))
    if pythonpath:
        full["PYTHONPATH"] = os.pathsep.join([os.path.abspath(pythonpath)] + [x for x in [full.get("PYTHONPATH")] if x])
    proc = subprocess.run([sys.executable, os.path.abspath(script), "--child", *args], capture_output=True,
                          text=True, env=full)
    res = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not res:
        raise RuntimeError(f"{label} failed (exit {proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(res[-1][len("RESULT "):]), proc.stdout
