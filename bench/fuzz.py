"""Fuzz campaign: the properties of ``tests/test_fuzz_*.py`` with the long profile, and a table.

Run (from the repository root): ``python bench/fuzz.py --examples 2000``

Every public entry point must give a result or a ValueError (see the docstring of
``tests/fuzz_harness.py``). This script runs pytest on those files with ``PMOC_FUZZ_PROFILE=long``,
``PMOC_FUZZ_EXAMPLES=N`` (solves and certificates run a fraction of ``N``; the table says how many
ran) and, by default, ``PMOC_FUZZ_MODE=collect``: each property runs all of its examples and
records *every* distinct violation with the shortest input seen for it, instead of stopping at the
first one. ``--mode raise`` stops each property at its first violation and lets hypothesis shrink
it to a minimal example instead.

Crashes (segfaults, aborts), hangs and huge allocations never stop the run: each example executes
in a forked child with a memory limit and a timeout (``--timeout``, ``--memory-mb``).

Output: a table ``property | examples | ValueError | time | violations | result`` and, for every
violation, its signature (exception type, message, innermost library frame; or CRASH / HANG), how
often it was seen, and the shortest input. ``--json PATH`` also writes all of it as JSON.
Hypothesis keeps its files (patches of failing examples) in a temporary directory, not in the
repository.
"""

from __future__ import annotations

import argparse
import json
import glob
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The property files (``tests/fuzz_harness.py`` is their harness).
TESTS = sorted(glob.glob(os.path.join(ROOT, "tests", "test_fuzz_*.py")))


def _provenance() -> str:
    """Git HEAD (``+dirty`` if python/ or rust/ differ from it) and the extension's build time."""
    so = [f for f in os.listdir(os.path.join(ROOT, "python", "pmoc_rs"))
          if f.startswith("_core") and f.endswith((".so", ".pyd"))]
    built = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(os.path.getmtime(
        os.path.join(ROOT, "python", "pmoc_rs", so[0])))) if so else "?"
    try:
        head = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no", "python", "rust"],
                               capture_output=True, text=True).stdout.strip()
    except OSError:
        head, dirty = "?", ""
    return f"git {head}{'+dirty' if dirty else ''}, _core built {built}"


def _junit(path: str) -> dict:
    """``{test name: (outcome, seconds, message)}`` from pytest's JUnit XML."""
    out = {}
    if not os.path.exists(path):
        return out
    for case in ET.parse(path).getroot().iter("testcase"):
        name = case.get("name", "?")
        outcome, message = "passed", ""
        for tag in ("failure", "error", "skipped"):
            el = case.find(tag)
            if el is not None:
                outcome = {"failure": "FAILED", "error": "ERROR", "skipped": "skipped"}[tag]
                message = (el.get("message") or el.text or "").strip()
                break
        out[name] = (outcome, float(case.get("time", 0.0)), message)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=2000, help="examples per property (default 2000)")
    ap.add_argument("--profile", default="long", choices=["long", "ci"])
    ap.add_argument("--mode", default="collect", choices=["collect", "raise"],
                    help="collect: all examples, every distinct violation; raise: stop and shrink")
    ap.add_argument("-k", dest="select", default=None, help="pytest -k expression (a subset of properties)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per example before it counts as a hang")
    ap.add_argument("--memory-mb", type=float, default=None, help="address-space limit of each example")
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--quiet", action="store_true", help="do not echo pytest's output")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (JUnit XML, stats, snapshot)")
    ap.add_argument("--snapshot", action="store_true",
                    help="fuzz a copy of python/pmoc_rs taken at the start (safe against rebuilds during the run)")
    args = ap.parse_args(argv)

    tmp = tempfile.mkdtemp(prefix="pmoc-fuzz-bench-")
    stats_path, xml_path = os.path.join(tmp, "stats.json"), os.path.join(tmp, "junit.xml")
    env = dict(os.environ)
    env.update(PMOC_FUZZ_PROFILE=args.profile, PMOC_FUZZ_EXAMPLES=str(args.examples), PMOC_FUZZ_MODE=args.mode,
               PMOC_FUZZ_STATS=stats_path, HYPOTHESIS_STORAGE_DIRECTORY=os.path.join(tmp, "hypothesis"))
    if args.timeout is not None:
        env["PMOC_FUZZ_TIMEOUT"] = str(args.timeout)
    if args.memory_mb is not None:
        env["PMOC_FUZZ_MEMORY_MB"] = str(args.memory_mb)
    lib = os.path.join(ROOT, "python")
    if args.snapshot:  # fuzz a private copy: the extension may be rebuilt while a long run goes on
        lib = os.path.join(tmp, "lib")
        shutil.copytree(os.path.join(ROOT, "python", "pmoc_rs"), os.path.join(lib, "pmoc_rs"),
                        ignore=shutil.ignore_patterns("__pycache__"))
        print(f"fuzzing a snapshot of python/pmoc_rs in {lib} ({_provenance()})", flush=True)
    paths = ([lib] if args.snapshot else []) + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p] + [lib]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    cmd = [sys.executable, "-m", "pytest", *TESTS, "-q", "-p", "no:cacheprovider", "--junitxml", xml_path,
           "-W", "ignore::DeprecationWarning", "--tb=line", "-rN"]
    if args.select:
        cmd += ["-k", args.select]
    if not args.snapshot:
        print(f"fuzzing {lib} ({_provenance()})", flush=True)
    print(f"$ PMOC_FUZZ_PROFILE={args.profile} PMOC_FUZZ_EXAMPLES={args.examples} PMOC_FUZZ_MODE={args.mode} "
          + " ".join(cmd[1:]), flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL if args.quiet else None)
    wall = time.perf_counter() - t0

    junit = _junit(xml_path)
    stats = {}
    if os.path.exists(stats_path):
        with open(stats_path) as fh:
            stats = json.load(fh)["tests"]
    names = list(dict.fromkeys(list(junit) + list(stats)))
    rows = []
    for name in names:
        outcome, seconds, _ = junit.get(name, ("?", float("nan"), ""))
        st = stats.get(name, {"examples": 0, "value_errors": 0, "violations": {}})
        rows.append((name, st["examples"], st["value_errors"], seconds, len(st["violations"]), outcome))

    w = max([len("property")] + [len(r[0]) for r in rows])
    print()
    print(f"{'property':<{w}}  {'examples':>8}  {'ValueError':>10}  {'time [s]':>8}  {'violations':>10}  result")
    print(f"{'-' * w}  {'-' * 8}  {'-' * 10}  {'-' * 8}  {'-' * 10}  ------")
    for name, n, nv, seconds, nviol, outcome in rows:
        print(f"{name:<{w}}  {n:>8}  {nv:>10}  {seconds:>8.1f}  {nviol:>10}  {outcome}")
    total_viol = sum(r[4] for r in rows)
    print(f"{'total':<{w}}  {sum(r[1] for r in rows):>8}  {sum(r[2] for r in rows):>10}  {wall:>8.1f}  "
          f"{total_viol:>10}")

    if stats_rebuilds := (json.load(open(stats_path)).get("rebuilds", 0) if os.path.exists(stats_path) else 0):
        print(f"note: the extension was rebuilt {stats_rebuilds} time(s) during the run (use --snapshot)")
    if total_viol:
        print("\nViolations (signature [times seen]; shortest input; first lines of the report):")
        for name in names:
            for sig, v in stats.get(name, {}).get("violations", {}).items():
                print(f"\n[{name}] {sig}  [{v['count']}x]")
                print(f"  input: {v['input']}")
                for msg, m in v.get("messages", {}).items():
                    if msg and len(v.get("messages", {})) > 1:
                        print(f"  message variant [{m['count']}x]: {msg}\n      e.g. {m['input'][:300]}")
                lines = v["detail"].splitlines()
                for line in lines[:1] + (["  ..."] if len(lines) > 9 else []) + lines[1:][-8:]:
                    print(f"  | {line}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"profile": args.profile, "examples": args.examples, "mode": args.mode, "wall_s": wall,
                       "pytest_exit": proc.returncode, "junit": junit, "stats": stats}, fh, indent=1)
        print(f"\nwrote {args.json}")
    if args.keep:
        print(f"kept {tmp}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
