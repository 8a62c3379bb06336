"""The README's install works with the stock pip of a fresh ``python3 -m venv``.

A fresh venv ships the pip bundled with its Python (23.2.1 for 3.11), which does not take
pre-releases unless a requirement names one; cyipopt-wheels has only a pre-release. The check
resolves the project's requirements (``pip install --dry-run``) in a new venv with that pip:
this builds the metadata with maturin and resolves every dependency from the index, without
compiling the Rust core (the suite's own install already did that).
"""

from __future__ import annotations

import os
import socket
import subprocess
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # fresh virtual environments and pip resolutions

ROOT = Path(__file__).resolve().parents[1]


def _index_reachable() -> bool:
    try:
        with socket.create_connection(("pypi.org", 443), timeout=5):
            return True
    except OSError:
        return False


@pytest.mark.skipif(not _index_reachable(), reason="the package index (pypi.org:443) is not reachable")
@pytest.mark.parametrize("extra", ["", "[test]"])
def test_fresh_venv_stock_pip_resolves_the_install(tmp_path, extra):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True, clear=True).create(env_dir)
    py = env_dir / "bin" / "python"
    pip_version = subprocess.run([str(py), "-m", "pip", "--version"], capture_output=True, text=True, check=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PIP_", "PYTHONPATH"))}
    r = subprocess.run([str(py), "-m", "pip", "install", "--dry-run", "--disable-pip-version-check",
                        f"{ROOT}{extra}"], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, f"{pip_version.stdout.strip()}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    assert "cyipopt-wheels" in r.stdout and "Would install" in r.stdout
    if extra:
        assert "distributed" in r.stdout
