"""Every example runs to a certified solution and a figure; every Python block of the README runs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # every example script and the README's blocks: minutes

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


#: What the README quotes beyond its example table, as the script prints it.
QUOTED = {
    "drake_acrobot": ("closed loop: |q - q*| 1.41e-05",),
    "arm_min_time": ("differ by 7.3e-10",),
}


def readme_table() -> dict:
    """The README's example table: per script stem, the strings its output must contain (the
    quoted cost as printed, ``cost X``, and ``N nodes``), so no quoted number drifts."""
    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        m = re.match(r"\| `(\w+)\.py` \|.*\| yes \| ([0-9.]+) \| ([0-9.]+) \| (\d+) \| [0-9.]+ s \|$", line)
        if m:
            rows[m.group(1)] = (f"cost {m.group(2)}", f"{m.group(4)} nodes")
    return rows


def test_the_readme_table_names_every_example_once():
    rows = readme_table()
    assert sorted(rows) == sorted(p.stem for p in EXAMPLES)


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_certified(script, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=900,
                       env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "certified yes" in r.stdout
    for expected in QUOTED.get(script.stem, ()) + readme_table()[script.stem]:
        assert expected in r.stdout, (expected, r.stdout[-1500:])
    pngs = list(tmp_path.glob("*.png"))
    npzs = list(tmp_path.glob("*.npz"))
    assert pngs and npzs and all(p.stat().st_size > 5000 for p in pngs)
    # The file alone certifies: pmoc verify judges it by the problem it carries.
    v = subprocess.run([sys.executable, "-m", "pmoc_rs.cli", "verify", str(npzs[0])], capture_output=True,
                       text=True, timeout=300)
    assert v.returncode == 0 and "CERTIFIED" in v.stdout and "(problem: q0" in v.stdout


def _python_blocks(text: str):
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_blocks_run(tmp_path):
    blocks = _python_blocks((ROOT / "README.md").read_text())
    assert blocks
    code = "\n".join(blocks)
    # The tracking block loads the main job's output (pmoc search acrobot --out acrobot.npz).
    shutil.copy(ROOT / "tests" / "data" / "acrobot-search-best.npz", tmp_path / "acrobot.npz")
    # The blocks read problem files as a user in the repository's root would: examples/NAME.toml.
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    # The README's search block uses the default 12 starts; keep it, but on a small problem budget.
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1500, cwd=tmp_path,
                       env=dict(os.environ, MPLBACKEND="Agg"))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
