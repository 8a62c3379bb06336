"""Where runs execute: the local process pool (fork where safe) and its signal forwarding."""

from __future__ import annotations

import multiprocessing
import os
import signal
from typing import Any





def _pool_context() -> Any:
    """``fork`` where it is safe (POSIX, this process has one thread): workers start in
    milliseconds and scripts need no ``if __name__ == "__main__"`` guard; otherwise ``spawn``."""
    import threading

    if "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _pool_worker_init(threads: int = 1) -> None:
    """Pool workers ignore SIGINT between runs (a run installs its own handler that stops Ipopt),
    so a Ctrl-C never kills a worker and breaks the pool; and share the cores: each gets
    ``PMOC_THREADS = cores // workers`` for the Rust kernels unless the environment sets it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("PMOC_THREADS", str(int(threads)))


def _interrupt_children() -> None:
    """Forward SIGINT to this process's pool workers (a terminal's Ctrl-C reaches them anyway;
    ``kill -INT`` of the parent alone does not), so their Ipopt stops at the next iteration."""
    for child in multiprocessing.active_children():
        try:
            os.kill(child.pid, signal.SIGINT)
        except (OSError, TypeError):
            pass
