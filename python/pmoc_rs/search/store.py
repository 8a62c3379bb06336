"""Keys and the store: the fingerprint of a problem, the digest of a search, and the SQLite store of
finished runs (``docs/format.md``)."""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import time
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from pmoc_rs.errors import InvalidInput
from pmoc_rs.problem import Problem
from pmoc_rs.records import Run

from pmoc_rs.search.specs import _SCHEMA

# --------------------------------------------------------------------------------------------
# Keys and the store
# --------------------------------------------------------------------------------------------

def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in sorted(x.items())}
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return repr(float(x))  # exact, and nan/inf-safe
    return str(x)


def problem_fingerprint(problem: Problem) -> Dict[str, Any]:
    """Everything that defines ``problem`` (:meth:`Problem.to_dict`: chain, boundary values,
    bounds, cost weights, the preset that keys its ``paper`` guess), as plain data for keys."""
    return _plain(problem.to_dict())


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


class RunStore:
    """An SQLite file of finished runs: one row per run, its record (JSON) and solution (.npz bytes).

    Every :meth:`put` commits at once (WAL journal), so a process killed mid-search loses at most
    the runs still in flight.
    """

    def __init__(self, path: Union[str, "os.PathLike[str]"]) -> None:
        self.path = os.fspath(path)
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise InvalidInput(f"store {self.path!r}: directory {parent!r} does not exist")
        try:
            self._db = sqlite3.connect(self.path, timeout=30.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("CREATE TABLE IF NOT EXISTS runs (key TEXT PRIMARY KEY, search TEXT NOT NULL, "
                             "idx INTEGER NOT NULL, record TEXT NOT NULL, solution BLOB, created REAL NOT NULL)")
            self._db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(_SCHEMA),))
            self._db.commit()
            (schema,) = self._db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise InvalidInput(f"store {self.path!r} is not a usable SQLite file: {exc}") from None
        if schema != str(_SCHEMA):
            raise InvalidInput(f"store {self.path!r} has schema {schema}, this library writes {_SCHEMA}")

    def get(self, key: str) -> Optional[Tuple[Run, Optional[bytes]]]:
        row = self._db.execute("SELECT record, solution FROM runs WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        return Run.from_dict(json.loads(row[0])), (bytes(row[1]) if row[1] is not None else None)

    def put(self, key: str, search_key: str, record: Union[Run, Dict[str, Any]], solution: Optional[bytes]) -> None:
        rec = Run.from_dict(record)
        self._db.execute("INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?, ?, ?)",
                         (key, search_key, int(rec.index), json.dumps(rec.to_dict()), solution, time.time()))
        self._db.commit()

    def records(self, search_key: Optional[str] = None) -> List[Run]:
        q = "SELECT record FROM runs" + (" WHERE search = ?" if search_key else "") + " ORDER BY idx"
        return [Run.from_dict(json.loads(r[0])) for r in self._db.execute(q, (search_key,) if search_key else ())]

    def close(self) -> None:
        self._db.close()
