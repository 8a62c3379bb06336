"""Helpers shared by the bench scripts (run them from the repository root: ``python bench/X.py``)."""

from __future__ import annotations

import os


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
