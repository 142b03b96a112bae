"""The per-user tokens (table ``tokens``): only the SHA-256 of each token is stored, never
the token (:mod:`fraglab.service.auth` makes and checks them)."""

from __future__ import annotations

from .. import db
from .views import TokenInfo


class TokenTable:
    """The token rows of one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database

    def add(self, name: str, token_hash: str, admin: bool) -> None:
        """Store the hash of ``name``'s new token; a revoked name may get a new token, a valid
        one may not (ValueError)."""
        conn = self.db.conn
        with db.write_txn(conn):
            row = conn.execute("SELECT revoked_at FROM tokens WHERE name = ?", (name,)).fetchone()
            if row is not None and row[0] is None:
                raise ValueError(f"a token named {name!r} exists: revoke it first (`fraglab token revoke {name}`)")
            conn.execute(
                "INSERT OR REPLACE INTO tokens (name, token_hash, admin, created_at, revoked_at)"
                " VALUES (?, ?, ?, ?, NULL)",
                (name, token_hash, int(bool(admin)), self.db.now()),
            )

    def listing(self, include_revoked: bool = False) -> list[TokenInfo]:
        """Names, admin flags, creation and revocation times (never a hash), by name."""
        where = "" if include_revoked else " WHERE revoked_at IS NULL"
        return [
            TokenInfo(name=r[0], admin=bool(r[1]), created_at=r[2], revoked_at=r[3])
            for r in self.db.conn.execute(
                f"SELECT name, admin, created_at, revoked_at FROM tokens{where} ORDER BY name"
            )
        ]

    def revoke(self, name: str) -> bool:
        """Revoke ``name``'s valid token; False if there is none."""
        conn = self.db.conn
        with db.write_txn(conn):
            cur = conn.execute(
                "UPDATE tokens SET revoked_at = ? WHERE name = ? AND revoked_at IS NULL", (self.db.now(), name)
            )
        return cur.rowcount > 0

    def find(self, token_hash: str) -> tuple[str, str, bool, float | None] | None:
        """``(name, token_hash, admin, revoked_at)`` of the token with this hash, or None."""
        row = self.db.conn.execute(
            "SELECT name, token_hash, admin, revoked_at FROM tokens WHERE token_hash = ?", (token_hash,)
        ).fetchone()
        return None if row is None else (row[0], row[1], bool(row[2]), row[3])
