"""The result store (table ``results``): its rules, inside the queue's transactions, and
:class:`ResultStore`, the reads and repairs of stored results.

* The store is keyed by (spec hash, model version): a realisation is a pure function of
  its spec, so a duplicate run (at-least-once delivery) stores nothing twice.

* Every row holds its bytes (zlib-compressed JSON of a ``RealisationResult``), their SHA-256,
  and the engine source digest of the code that computed it (schema version 4).
* A result computed again for a spec already stored must agree with the stored one on
  everything a result is judged by (:func:`fraglab.engine.run.golden.result_digest`): a
  different result is a :class:`ResultConflict`, never a silent replacement, and the stored
  row stays.  Bit-identical code (a refactor: another source digest, the same results)
  keeps the store.
* A row whose bytes fail their checksum counts as missing: it is set aside into
  ``results_damaged`` (bytes kept for inspection), and every task that took its result
  from it is queued again, so that the realisation is computed afresh (:func:`set_aside`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sqlite3
import zlib
from typing import Iterable

from fraglab.engine.result import RealisationResult
from fraglab.engine.run.golden import result_digest
from fraglab.engine.version import MODEL_VERSION, engine_source_digest

from .. import db
from ..db import QUEUED, SUCCEEDED

log = logging.getLogger(__name__)


class CorruptResult(RuntimeError):
    """A stored result cannot be decoded, or its bytes no longer match their SHA-256."""


class ResultConflict(RuntimeError):
    """A result computed again differs from the one stored for the same spec and model version."""


def encode_result(result: RealisationResult) -> bytes:
    return zlib.compress(json.dumps(result.to_dict(), separators=(",", ":")).encode(), 6)


def decode_result(data: bytes, encoding: str = "json+zlib") -> RealisationResult:
    if encoding != "json+zlib":
        raise ValueError(f"unknown result encoding {encoding!r}")
    return RealisationResult.from_dict(json.loads(zlib.decompress(data)))


def read_stored(row, what: str) -> RealisationResult:
    """Decode a ``results`` row (``data``, ``encoding``, ``sha256``) after checking its
    checksum; :class:`CorruptResult` names ``what`` (the result) when either fails."""
    data = bytes(row["data"])
    got = db.sha256_hex(data)
    if got != row["sha256"]:
        raise CorruptResult(
            f"the stored result of {what} is corrupt: its bytes do not match the SHA-256 stored "
            f"with them (stored {row['sha256'][:16] or 'none'}, now {got[:16]})"
        )
    try:
        result = decode_result(data, row["encoding"])
    except (zlib.error, ValueError, KeyError, TypeError) as e:
        raise CorruptResult(
            f"the stored result of {what} is corrupt and cannot be read: {type(e).__name__}: {e}"
        ) from None
    if not result.engine_digest and "engine_digest" in row.keys():
        result = dataclasses.replace(result, engine_digest=row["engine_digest"])  # stored before the field
    return result


def _chunks(values: list[str], n: int = 500):
    for i in range(0, len(values), n):
        yield values[i : i + n]


def insert_result(
    conn, spec_hash: str, result: RealisationResult, blob: bytes, *, task_id: int, now: float, engine_digest: str
) -> None:
    """Store ``result`` (its bytes ``blob``) unless the same spec is stored already; then the
    two must agree (:class:`ResultConflict` otherwise), and a stored row that fails its
    checksum is set aside and replaced.  Runs inside the caller's write transaction."""

    def insert():
        return conn.execute(
            "INSERT OR IGNORE INTO results (spec_hash, model_version, encoding, data, sha256,"
            " n_fragments, wall_time, task_id, created_at, engine_digest)"
            " VALUES (?, ?, 'json+zlib', ?, ?, ?, ?, ?, ?, ?)",
            (
                spec_hash,
                MODEL_VERSION,
                blob,
                db.sha256_hex(blob),
                result.n_fragments,
                float(result.wall_time),
                task_id,
                now,
                engine_digest,
            ),
        ).rowcount

    if insert():
        return
    row = conn.execute(
        "SELECT encoding, data, sha256, engine_digest FROM results WHERE spec_hash = ? AND model_version = ?",
        (spec_hash, MODEL_VERSION),
    ).fetchone()
    try:
        stored = read_stored(row, f"spec hash {spec_hash[:16]}")
    except CorruptResult as e:
        set_aside(conn, [spec_hash], str(e), now)
        insert()
        return
    if result_digest(stored) != result_digest(result):
        raise ResultConflict(
            f"the result computed for spec hash {spec_hash[:16]} differs from the one stored for {MODEL_VERSION} "
            f"(stored by engine {row['engine_digest'] or 'unknown'}, computed by engine {engine_digest}): the "
            "stored result is kept; code that changes results must bump MODEL_VERSION"
        )
    if row["engine_digest"] != engine_digest:  # the same bits from other code: reusable by this engine now
        conn.execute(
            "UPDATE results SET engine_digest = ? WHERE spec_hash = ? AND model_version = ?",
            (engine_digest, spec_hash, MODEL_VERSION),
        )
        log.info(
            "engine %s reproduced the result of spec hash %s stored by engine %s bit for bit",
            engine_digest,
            spec_hash[:16],
            row["engine_digest"] or "unknown",
        )


def set_aside(conn, spec_hashes: Iterable[str], reason: str, now: float) -> set[str]:
    """Move damaged rows into ``results_damaged`` and queue again every task that took its
    result from them; returns the sweep ids touched.  Inside the caller's write transaction."""
    hashes = sorted(set(spec_hashes))
    touched: set[str] = set()
    for chunk in _chunks(hashes):
        q = ",".join("?" * len(chunk))
        conn.execute(
            "INSERT INTO results_damaged (spec_hash, model_version, encoding, data, sha256, engine_digest,"
            " created_at, set_aside_at, reason)"
            " SELECT spec_hash, model_version, encoding, data, sha256, engine_digest, created_at, ?, ?"
            f" FROM results WHERE model_version = ? AND spec_hash IN ({q})",
            (now, reason[:1000], MODEL_VERSION, *chunk),
        )
        conn.execute(f"DELETE FROM results WHERE model_version = ? AND spec_hash IN ({q})", (MODEL_VERSION, *chunk))
        touched.update(
            r[0]
            for r in conn.execute(
                f"UPDATE tasks SET status = '{QUEUED}', from_store = 0, attempts = 0, run_after = 0, error = NULL,"
                f" finished_at = NULL WHERE status = '{SUCCEEDED}' AND spec_hash IN ({q})"
                " AND sweep_id IN (SELECT id FROM sweeps WHERE model_version = ?) RETURNING sweep_id",
                (*chunk, MODEL_VERSION),
            )
        )
    for sid in touched:
        conn.execute("UPDATE sweeps SET finished_at = NULL WHERE id = ?", (sid,))
    if hashes:
        log.error(
            "set aside %d damaged stored result(s) (%s), their tasks queued again: %s",
            len(hashes),
            ", ".join(h[:16] for h in hashes[:5]),
            reason,
        )
    return touched


def _stored_among(conn, hashes: Iterable[str], condition: str = "", params: tuple = ()) -> set[str]:
    """Those of ``hashes`` with a row in the store that meets ``condition`` (SQL on ``results``,
    with its ``params``)."""
    out: set[str] = set()
    for chunk in _chunks(sorted(set(hashes))):
        q = ",".join("?" * len(chunk))
        out.update(
            r[0]
            for r in conn.execute(
                f"SELECT spec_hash FROM results WHERE model_version = ? AND spec_hash IN ({q}){condition}",
                (MODEL_VERSION, *chunk, *params),
            )
        )
    return out


def damaged_hashes(conn, hashes: Iterable[str]) -> set[str]:
    """Those of ``hashes`` whose stored row fails its checksum (absent ones are not damaged)."""
    return _stored_among(conn, hashes, " AND sha256_hex(data) <> sha256")


def reusable_hashes(conn, hashes: Iterable[str]) -> set[str]:
    """Those of ``hashes`` with a row in the store (sound or not) that this engine may reuse:
    stored, or reproduced bit for bit, by code of this engine source digest.  A row of other
    code (an edit the golden cases do not exercise) is computed again, and
    :func:`insert_result` then either finds the same bits or refuses the difference."""
    return _stored_among(conn, hashes, " AND engine_digest = ?", (engine_source_digest(),))


def is_reusable(conn, spec_hash: str) -> bool:
    """Whether the store holds a row for ``spec_hash`` (sound or not) that this engine may
    reuse (:func:`reusable_hashes`)."""
    return bool(reusable_hashes(conn, [spec_hash]))


class ResultStore:
    """Reads and repairs of the stored results of one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database

    def has_result(self, spec_hash: str) -> bool:
        """Whether a sound result that this engine may reuse is stored (:func:`reusable_hashes`);
        a damaged one is set aside (and counts as missing)."""
        conn = self.db.conn
        if not is_reusable(conn, spec_hash):
            return False
        if not damaged_hashes(conn, [spec_hash]):
            return True
        self.set_aside([spec_hash], "its bytes do not match their SHA-256 (found before reuse)")
        return False

    def get_result(self, spec_hash: str) -> RealisationResult | None:
        """The stored result (checksum verified: :class:`CorruptResult` otherwise), or None."""
        row = self.db.conn.execute(
            "SELECT encoding, data, sha256, engine_digest FROM results WHERE spec_hash = ? AND model_version = ?",
            (spec_hash, MODEL_VERSION),
        ).fetchone()
        return read_stored(row, f"spec hash {spec_hash[:16]}") if row else None

    def set_aside(self, spec_hashes: Iterable[str], reason: str) -> set[str]:
        """Set damaged stored results aside and queue their tasks again (:func:`set_aside`)."""
        with db.write_txn(self.db.conn):
            return set_aside(self.db.conn, spec_hashes, reason, self.db.now())

    def set_aside_or_keep(self, spec_hash: str, error: CorruptResult) -> None:
        """Set a damaged result found by a read aside; if the store cannot be written now, the
        read still reports the damage (and the next submission or claim sets it aside)."""
        try:
            self.set_aside([spec_hash], str(error))
        except sqlite3.Error:
            raise error from None
