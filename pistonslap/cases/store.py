"""A resumable case store: one recording file per case plus an append-only index.

Layout of a store folder::

    index.jsonl              one JSON object per line, appended, never rewritten
    cases/<case_id>.h5       the recording of a finished case (pistonslap.recording)

Each index line is an *event* for one case: ``status`` is ``"done"`` (with
``file``, ``elapsed_s``) or ``"failed"`` (with ``reason``). The latest event
of a case wins. Why this is safe to kill at any moment:

- a recording is written to a temporary file in ``cases/`` and renamed
  (:meth:`pistonslap.recording.Recording.write`), so a case file is either
  complete or absent;
- the ``done`` line is appended only after the rename, with one ``write``
  call of a whole line and an ``fsync``; a line cut short by a kill is
  ignored when reading (and a newline is added before the next append);
- a case file without an index line (killed between the two steps) is found
  by :meth:`CaseStore.reconcile` and indexed after it passes
  :meth:`Recording.read`'s checks.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Iterable

from ..config import PistonslapError
from .study import Case

INDEX = "index.jsonl"
CASES = "cases"


class StoreError(PistonslapError):
    """The store folder or a query is not usable; the message says why."""


class CaseStore:
    """Recordings of finished cases and an index of every case's outcome.

    Parameters
    ----------
    root : path
        Store folder (created when missing).
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise StoreError(f"{self.root}: exists and is not a folder; allowed: a store folder")
        # folders are made on the first write, so a run that fails early leaves nothing
        self.index_path = self.root / INDEX
        self.skipped_lines = 0

    # -------------------------------------------------------------- reading --
    def events(self) -> list[dict]:
        """All well-formed index lines, oldest first (torn lines are skipped and counted)."""
        self.skipped_lines = 0
        if not self.index_path.exists():
            return []
        out = []
        with open(self.index_path, "rb") as fh:
            for raw in fh:
                if not raw.endswith(b"\n"):  # torn last line of a killed writer
                    self.skipped_lines += 1
                    continue
                try:
                    ev = json.loads(raw)
                except ValueError:
                    self.skipped_lines += 1
                    continue
                if isinstance(ev, dict) and "case_id" in ev and "status" in ev:
                    out.append(ev)
                else:
                    self.skipped_lines += 1
        return out

    def entries(self) -> dict[str, dict]:
        """Latest event per case id."""
        latest: dict[str, dict] = {}
        for ev in self.events():
            latest[ev["case_id"]] = ev
        return latest

    def path_of(self, cid: str) -> Path:
        return self.root / CASES / f"{cid}.h5"

    def is_done(self, cid: str, entries: dict[str, dict] | None = None) -> bool:
        entries = self.entries() if entries is None else entries
        ev = entries.get(cid)
        return bool(ev and ev["status"] == "done" and self.path_of(cid).is_file())

    # -------------------------------------------------------------- writing --
    def _append(self, event: dict) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(event, sort_keys=True, separators=(",", ":")) + "\n").encode()
        fd = os.open(self.index_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            size = os.fstat(fd).st_size
            if size:
                # a killed writer may have left a torn line: start on a fresh one
                with open(self.index_path, "rb") as fh:
                    fh.seek(size - 1)
                    if fh.read(1) != b"\n":
                        line = b"\n" + line
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)

    def record_done(self, case: Case, recording, elapsed_s: float, *, recovered: bool = False) -> Path:
        """Write ``recording`` atomically, then index it as done."""
        path = self.path_of(case.case_id)
        if not recovered:
            recording.write(path)
        self._append({"case_id": case.case_id, "status": "done", "file": f"{CASES}/{path.name}",
                      "elapsed_s": round(float(elapsed_s), 4), "time": time.time(),
                      "params": case.summary(), **({"recovered": True} if recovered else {})})
        return path

    def record_failed(self, case: Case, reason: str, elapsed_s: float = 0.0) -> None:
        self._append({"case_id": case.case_id, "status": "failed", "reason": str(reason)[:2000],
                      "elapsed_s": round(float(elapsed_s), 4), "time": time.time(),
                      "params": case.summary()})

    def reconcile(self, cases: Iterable[Case]) -> int:
        """Index case files that exist but have no ``done`` line (a kill between
        rename and append); files that fail validation are removed. Returns how many
        were indexed."""
        from ..recording import Recording, RecordingError
        entries = self.entries()
        n = 0
        for c in cases:
            p = self.path_of(c.case_id)
            ev = entries.get(c.case_id)
            if p.is_file() and not (ev and ev["status"] == "done"):
                try:
                    Recording.read(p)
                except RecordingError:
                    p.unlink()
                    continue
                self.record_done(c, None, 0.0, recovered=True)
                n += 1
        # stray temporary files of a killed writer
        for t in (self.root / CASES).glob("*.tmp"):
            try:
                t.unlink()
            except OSError:
                pass
        return n

    # -------------------------------------------------------------- queries --
    def query(self, where: dict[str, Any] | None = None, status: str | None = None) -> list[dict]:
        """Latest entries matching ``where`` (parameter -> value) and ``status``.

        A list-valued parameter (``slap_cylinders``, ``misfire``,
        ``clearance_factors``) matches when it contains the value.
        """
        out = []
        for ev in self.entries().values():
            if status is not None and ev["status"] != status:
                continue
            if where and not all(_matches(ev, k, v) for k, v in where.items()):
                continue
            out.append(ev)
        out.sort(key=lambda e: (e["params"].get("study", ""), e["params"].get("fault_state", ""),
                                e["params"].get("speed_rpm", 0), e["params"].get("load_Nm", 0),
                                e["params"].get("seed", 0), e["case_id"]))
        return out

    def get(self, cid_prefix: str) -> dict:
        """The entry whose id starts with ``cid_prefix`` (unique prefix needed)."""
        hits = [e for k, e in self.entries().items() if k.startswith(cid_prefix)]
        if not hits:
            raise StoreError(f"no case with id starting {cid_prefix!r} in {self.root}")
        if len(hits) > 1:
            raise StoreError(f"case id prefix {cid_prefix!r} is ambiguous ({len(hits)} cases); "
                             "allowed: a longer prefix")
        return hits[0]


def _matches(ev: dict, key: str, want) -> bool:
    if key in ("case_id", "status"):
        have = ev.get(key)
    else:
        if key not in ev["params"]:
            return False
        have = ev["params"][key]
    if isinstance(have, list):
        return any(_eq(h, want) for h in have)
    return _eq(have, want)


def _eq(have, want) -> bool:
    if isinstance(have, (int, float)) and not isinstance(have, bool):
        try:
            return float(have) == float(want)
        except (TypeError, ValueError):
            return False
    return str(have) == str(want)


def parse_where(items: Iterable[str]) -> dict[str, Any]:
    """``["speed_rpm=2000", "fault_state=healthy"]`` -> dict; bad items raise StoreError."""
    out = {}
    for it in items:
        k, sep, v = it.partition("=")
        if not sep or not k:
            raise StoreError(f"query {it!r}; allowed: NAME=VALUE, e.g. speed_rpm=2000")
        out[k.strip()] = v.strip()
    return out
