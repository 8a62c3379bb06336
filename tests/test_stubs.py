"""The extension's type stubs match the runtime module (``mypy.stubtest``)."""

import subprocess
import sys

import pytest


def test_core_stubs_match_the_extension():
    pytest.importorskip("mypy", reason="mypy is in the test extras")
    r = subprocess.run([sys.executable, "-m", "mypy.stubtest", "pmoc_rs._core"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
