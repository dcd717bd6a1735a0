"""The answer store: SQLite in WAL mode, one short transaction per answer.

Each committed answer is on disk (``synchronous=FULL``) before the server replies, so
killing the server loses nothing that a viewer was told was recorded. A viewer answers each
clip at most once (a ``UNIQUE (viewer, clip)`` constraint), and only the clip that is
current in that viewer's order.
"""

from __future__ import annotations

import os
import secrets
import sqlite3
import time
from contextlib import closing
from pathlib import Path

from vsynth.errors import FormatError, VsynthError

from .study import Study

__all__ = ["AnswerStore", "StoreError", "ANSWERS", "DB_NAME"]

ANSWERS = ("real", "synthetic")
DB_NAME = "answers.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS viewers (
    viewer TEXT PRIMARY KEY,
    started_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS shown (
    viewer TEXT NOT NULL REFERENCES viewers(viewer),
    clip TEXT NOT NULL,
    shown_at REAL NOT NULL,
    PRIMARY KEY (viewer, clip)
);
CREATE TABLE IF NOT EXISTS answers (
    id INTEGER PRIMARY KEY,
    viewer TEXT NOT NULL REFERENCES viewers(viewer),
    clip TEXT NOT NULL,
    position INTEGER NOT NULL,
    answer TEXT NOT NULL CHECK (answer IN ('real', 'synthetic')),
    shown_at REAL,
    answered_at REAL NOT NULL,
    elapsed_ms INTEGER,
    replays INTEGER,
    watched INTEGER,
    UNIQUE (viewer, clip),
    UNIQUE (viewer, position)
);
"""


class StoreError(VsynthError):
    """A request the store refuses; ``status`` is the HTTP status that fits."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


class AnswerStore:
    """Answers of one study, in ``<study>/answers.sqlite``.

    Every method opens its own connection, so one store serves many threads.

    Parameters
    ----------
    study : Study
    path : path-like, optional
        Database file; default ``<study>/answers.sqlite``.
    synchronous : {"FULL", "NORMAL"}
        SQLite's ``synchronous`` setting. ``FULL`` (the server's) also survives a power
        cut; ``NORMAL`` survives a killed process only, and is much faster for bulk use
        such as simulated viewers.
    """

    def __init__(self, study: Study, path: str | os.PathLike | None = None,
                 synchronous: str = "FULL"):
        if synchronous not in ("FULL", "NORMAL"):
            raise VsynthError(f"synchronous={synchronous!r}: use 'FULL' or 'NORMAL'")
        self._sync = synchronous
        self.study = study
        self.path = Path(path) if path is not None else study.path / DB_NAME
        self._orders: dict[str, list[str]] = {}
        # Held open for the store's life: the last connection to close checkpoints the WAL
        # and deletes it, which would make every short-lived connection's close slow.
        c = self._anchor = self._connect().thing
        try:
            c.execute("PRAGMA journal_mode=WAL")
            c.executescript(_SCHEMA)
            c.execute("INSERT OR IGNORE INTO meta VALUES ('study', ?)", (study.study_id,))
            row = c.execute("SELECT value FROM meta WHERE key = 'study'").fetchone()
        except sqlite3.DatabaseError as e:
            c.close()
            raise FormatError(f"{self.path}: not a usable answer database ({e})") from e
        if row[0] != study.study_id:
            c.close()
            raise FormatError(f"{self.path}: holds answers of study {row[0]!r}, "
                              f"not {study.study_id!r}")

    def close(self) -> None:
        """Close the store's long-lived connection (checkpointing the WAL)."""
        self._anchor.close()

    def _connect(self) -> closing[sqlite3.Connection]:
        c = None
        try:
            c = sqlite3.connect(self.path, timeout=15.0, isolation_level=None)
            c.execute(f"PRAGMA synchronous={self._sync}")
            c.execute("PRAGMA foreign_keys=ON")
        except sqlite3.Error as e:
            if c is not None:
                c.close()
            raise FormatError(f"{self.path}: not a usable answer database ({e})") from e
        return closing(c)

    def order(self, viewer: str) -> list[str]:
        """The clip order of ``viewer`` (cached)."""
        o = self._orders.get(viewer)
        if o is None:
            o = self._orders[viewer] = self.study.viewer_order(viewer)
        return o

    def new_viewer(self, viewer: str | None = None, limit: int | None = None) -> str:
        """Register a viewer and return its anonymous id (random unless given).

        With ``limit``, refuse (503) once that many viewers exist.
        """
        viewer = viewer or secrets.token_hex(16)
        with self._connect() as c:
            c.execute("BEGIN IMMEDIATE")
            if limit is not None and c.execute(
                    "SELECT COUNT(*) FROM viewers").fetchone()[0] >= limit:
                raise StoreError(503, f"this study already has {limit} viewers")
            try:
                c.execute("INSERT INTO viewers VALUES (?, ?)", (viewer, time.time()))
                c.execute("COMMIT")
            except sqlite3.IntegrityError as e:
                raise StoreError(409, f"viewer {viewer} already exists") from e
        return viewer

    def _check_viewer(self, c, viewer: str) -> None:
        if c.execute("SELECT 1 FROM viewers WHERE viewer = ?", (viewer,)).fetchone() is None:
            raise StoreError(403, "unknown viewer session; reload the page to start again")

    def _position(self, c, viewer: str) -> int:
        return c.execute("SELECT COUNT(*) FROM answers WHERE viewer = ?",
                         (viewer,)).fetchone()[0]

    def next_clip(self, viewer: str) -> tuple[int, str | None]:
        """Return ``(position, clip id)`` of the viewer's current clip (``None`` when done).

        Records when the clip was first shown.
        """
        with self._connect() as c:
            c.execute("BEGIN IMMEDIATE")
            self._check_viewer(c, viewer)
            pos = self._position(c, viewer)
            order = self.order(viewer)
            clip = order[pos] if pos < len(order) else None
            if clip is not None:
                c.execute("INSERT OR IGNORE INTO shown VALUES (?, ?, ?)",
                          (viewer, clip, time.time()))
            c.execute("COMMIT")
        return pos, clip

    def record(self, viewer: str, clip: str, answer: str, elapsed_ms: int | None = None,
               replays: int | None = None, watched: bool | None = None) -> int:
        """Record one answer in its own transaction; return the number answered so far.

        Raises
        ------
        StoreError
            403 for an unknown viewer, 404 for a clip not in the study, 409 for a clip
            already answered by this viewer or not the viewer's current clip, 400 for an
            answer other than ``"real"`` or ``"synthetic"``.
        """
        if answer not in ANSWERS:
            raise StoreError(400, f"answer must be 'real' or 'synthetic', not {answer!r}")
        if clip not in self.study.key:
            raise StoreError(404, "no such clip in this study")
        with self._connect() as c:
            c.execute("BEGIN IMMEDIATE")
            try:
                self._check_viewer(c, viewer)
                done = c.execute("SELECT 1 FROM answers WHERE viewer = ? AND clip = ?",
                                 (viewer, clip)).fetchone()
                if done:
                    raise StoreError(409, "this clip has already been answered by this "
                                          "viewer; the first answer stands")
                pos = self._position(c, viewer)
                order = self.order(viewer)
                if pos >= len(order) or order[pos] != clip:
                    raise StoreError(409, "this clip is not the viewer's current clip; "
                                          "ask /api/next for the current one")
                row = c.execute("SELECT shown_at FROM shown WHERE viewer = ? AND clip = ?",
                                (viewer, clip)).fetchone()
                c.execute("INSERT INTO answers (viewer, clip, position, answer, shown_at, "
                          "answered_at, elapsed_ms, replays, watched) "
                          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                          (viewer, clip, pos, answer, row[0] if row else None, time.time(),
                           elapsed_ms, replays, None if watched is None else int(watched)))
                c.execute("COMMIT")
            except sqlite3.IntegrityError as e:
                c.execute("ROLLBACK")
                raise StoreError(409, "this clip has already been answered by this "
                                      "viewer; the first answer stands") from e
            except BaseException:
                c.execute("ROLLBACK")
                raise
        return pos + 1

    def answers(self) -> list[dict]:
        """Every answer, joined with the key, ordered by viewer start time and position."""
        with self._connect() as c:
            c.row_factory = sqlite3.Row
            rows = c.execute(
                "SELECT a.* FROM answers a JOIN viewers v USING (viewer) "
                "ORDER BY v.started_at, a.viewer, a.position").fetchall()
        out = []
        for r in rows:
            d = dict(r)
            k = self.study.key.get(d["clip"])
            if k is None:
                raise FormatError(f"{self.path}: answer for clip {d['clip']} that is not in "
                                  "the study")
            d.update(real=k["real"], sentence=k["sentence"], mode=k["mode"],
                     correct=(d["answer"] == "real") == k["real"])
            out.append(d)
        return out

