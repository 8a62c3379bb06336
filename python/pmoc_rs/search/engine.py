"""Where runs execute: engines behind one protocol (:class:`Engine`), in this process or on any
:class:`concurrent.futures.Executor` (the local process pool, fork where safe, or Dask's
``Client.get_executor()``), with the signal forwarding of the local pool.

An engine runs jobs ``(index, fn, args)`` -- ``fn(*args)`` returns ``(record, blob)`` -- and hands
each result to ``done(index, record, blob)`` as it arrives. It asks its controller (the search)
three things while it runs: ``cutoff`` (runs with an index at or past it are not started, or are
cancelled: patience), ``interrupted()`` (SIGINT: stop starting runs) and ``overdue()`` (past the
deadline by more than the grace: cancel what is left), and tells it ``stop`` when it ends early.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
from typing import Any, Callable, Optional, Protocol, Sequence, Tuple

Job = Tuple[int, Callable[..., Tuple[Any, Optional[bytes]]], tuple]
Done = Callable[[int, Any, Optional[bytes]], None]


class Controller(Protocol):
    """What an engine reads from (and reports to) the search that drives it."""

    cutoff: int
    stop: str

    def interrupted(self) -> bool: ...

    def overdue(self) -> bool: ...

    def failed(self, index: int, exc: BaseException) -> Tuple[Any, Optional[bytes]]: ...


class Engine(Protocol):
    def run(self, jobs: Sequence[Job], done: Done, ctl: Controller) -> None: ...

    def close(self) -> None: ...


class InlineEngine:
    """Every job in this process, in order (``workers=1``, or a single job)."""

    def run(self, jobs: Sequence[Job], done: Done, ctl: Controller) -> None:
        for i, fn, args in jobs:
            if i >= ctl.cutoff:
                break
            if ctl.interrupted():
                ctl.stop = "interrupted"
                break
            done(i, *fn(*args))

    def close(self) -> None:
        pass


class FuturesEngine:
    """Jobs on an executor: a local process pool this engine owns (made on first use, SIGINT
    forwarded to its workers) or one given (a Dask client's; the client closed with the engine
    when this engine opened it)."""

    def __init__(self, executor: Optional[cf.Executor] = None, workers: int = 1, client: Any = None) -> None:
        self.executor, self.workers, self.client = executor, int(workers), client
        self.own: Optional[cf.Executor] = None

    def _executor(self, n_jobs: int) -> cf.Executor:
        if self.executor is None:
            self.own = cf.ProcessPoolExecutor(max_workers=max(1, min(self.workers, n_jobs)),
                                              mp_context=_pool_context(), initializer=_pool_worker_init,
                                              initargs=(max(1, (os.cpu_count() or 1) // self.workers),))
            self.executor = self.own
        return self.executor

    def run(self, jobs: Sequence[Job], done: Done, ctl: Controller) -> None:
        ex = self._executor(len(jobs))
        futures = {ex.submit(fn, *args): i for i, fn, args in jobs}
        pending = set(futures)
        while pending:
            finished, pending = cf.wait(pending, timeout=0.25, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                i = futures[fut]
                try:
                    rec, blob = fut.result()
                except cf.CancelledError:
                    continue
                except Exception as exc:  # noqa: BLE001 - a lost worker, unpicklable result
                    rec, blob = ctl.failed(i, exc)
                done(i, rec, blob)
            for fut in list(pending):
                if futures[fut] >= ctl.cutoff and fut.cancel():
                    pending.discard(fut)
            if ctl.interrupted() and ctl.stop != "interrupted":
                ctl.stop = "interrupted"
                for fut in list(pending):
                    if fut.cancel():
                        pending.discard(fut)
                if self.own is not None:
                    _interrupt_children()
            if ctl.overdue():
                ctl.stop = "time budget"
                for fut in list(pending):
                    fut.cancel()
                break

    def close(self) -> None:
        if self.own is not None:
            self.own.shutdown(wait=True, cancel_futures=True)
        if self.client is not None:
            self.client.close()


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
