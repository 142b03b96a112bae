"""``fraglab token``, ``backup`` and ``restore``: the data directory's tokens (the admin token and
the per-user ones) and its database."""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
import time

from .serve_cmd import DEFAULT_DATA, data_dir_ok
from .text import fail


def cmd_token(args) -> int:
    from fraglab.service.auth import ensure_token, rotate_token

    data_dir_ok(args.data)
    if getattr(args, "token_cmd", None):
        return _cmd_user_token(args)
    if args.rotate:
        token = rotate_token(args.data)
        print(token)
        print("fraglab: token rotated; the old one no longer works", file=sys.stderr)
    else:
        token, created = ensure_token(args.data)
        print(token)
        if created:
            print(f"fraglab: created a new token in {args.data}", file=sys.stderr)
    return 0


def _cmd_user_token(args) -> int:
    """``fraglab token create NAME [--admin] | list | revoke NAME``: per-user tokens in the
    data directory's database (only their hashes are stored)."""
    import sqlite3

    from fraglab.service import auth
    from fraglab.service.db import DatabaseError
    from fraglab.service.queue import Queue

    try:
        q = Queue(args.data)
    except (DatabaseError, OSError, sqlite3.Error) as e:
        return fail(f"cannot open the database in {args.data}: {e}")
    try:
        if args.token_cmd == "create":
            try:
                token = auth.create_token(q.tokens, args.name, admin=args.admin)
            except ValueError as e:
                return fail(str(e))
            print(token)
            print(
                f"fraglab: created the {'admin ' if args.admin else ''}token of {args.name!r}: it is shown "
                "only this once (only its hash is stored)",
                file=sys.stderr,
            )
        elif args.token_cmd == "list":
            rows = q.tokens.listing()
            if args.json:
                print(json.dumps([r.to_json() for r in rows]))
                return 0
            print(f"{auth.ADMIN_NAME:<24} admin  (the data directory's token file)")
            for r in rows:
                created = time.strftime("%Y-%m-%d %H:%M", time.localtime(r.created_at))
                print(f"{r.name:<24} {'admin' if r.admin else 'user ':<6} created {created}")
        else:
            if not q.tokens.revoke(args.name):
                return fail(f"no valid token named {args.name!r} (see `fraglab token list`)")
            print(f"fraglab: revoked the token of {args.name!r}; it no longer works", file=sys.stderr)
        return 0
    finally:
        q.close()


def cmd_backup(args) -> int:
    from fraglab.service.backup import BackupError, backup_to_dir

    t0 = time.monotonic()
    try:
        path = backup_to_dir(args.data, args.dir)
    except BackupError as e:
        return fail(str(e))
    print(f"wrote {path} ({path.stat().st_size / 1024:.1f} KiB, integrity checked, {time.monotonic() - t0:.2f} s)")
    return 0


def cmd_restore(args) -> int:
    from fraglab.service.backup import BackupError, restore

    try:
        aside = restore(args.data, args.file)
    except (BackupError, OSError) as e:
        return fail(str(e))
    print(f"restored the database of {args.data} from {args.file}; the files it replaced are in {aside}")
    return 0


def cmd_salvage(args) -> int:
    from fraglab.service.backup import BackupError
    from fraglab.service.data.salvage import salvage

    try:
        report, aside = salvage(args.data)
    except (BackupError, OSError, sqlite3.Error) as e:
        return fail(str(e))
    print(f"{report.text()}; the damaged files are in {aside}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("token", help="show (or rotate) the service's admin token; create, list, revoke per-user tokens")
    p.add_argument("--data", default=DEFAULT_DATA, help="data directory (default ./fraglab-data)")
    p.add_argument("--rotate", action="store_true", help="replace the token by a new one")
    p.set_defaults(func=cmd_token)
    tsub = p.add_subparsers(
        dest="token_cmd",
        metavar="{create,list,revoke}",
        help="per-user tokens (without one: show the data directory's admin token)",
    )
    tp = tsub.add_parser("create", help="create a user's token and print it (once: only its hash is stored)")
    tp.add_argument("name", help="the user (owner of the sweeps submitted with the token)")
    tp.add_argument("--admin", action="store_true", help="an admin token: may cancel any user's sweep")
    tp.add_argument("--data", default=argparse.SUPPRESS, help="data directory (default ./fraglab-data)")
    tp = tsub.add_parser("list", help="list the tokens: names, created, admin flag (never the tokens)")
    tp.add_argument("--json", action="store_true")
    tp.add_argument("--data", default=argparse.SUPPRESS, help="data directory (default ./fraglab-data)")
    tp = tsub.add_parser("revoke", help="revoke a user's token (at once, also for a running server)")
    tp.add_argument("name")
    tp.add_argument("--data", default=argparse.SUPPRESS, help="data directory (default ./fraglab-data)")

    p = sub.add_parser(
        "backup",
        help="copy the service's database, online, into a directory",
        description="An online, integrity-checked copy of DATA/fraglab.sqlite (SQLite's backup "
        "API; the service may run meanwhile) as DIR/fraglab-<UTC time>.sqlite.",
    )
    p.add_argument("dir", help="directory for the copy (created if missing)")
    p.add_argument("--data", default=DEFAULT_DATA, help="data directory (default ./fraglab-data)")
    p.set_defaults(func=cmd_backup)

    p = sub.add_parser(
        "restore",
        help="put a backup in place of the service's database (server stopped)",
        description="Check FILE, move DATA/fraglab.sqlite and its WAL aside into "
        "DATA/damaged-<time>/, and put FILE in its place. Refused while a fraglab "
        "serve runs on DATA. Snapshots that serve keeps are in DATA/snapshots/.",
    )
    p.add_argument("file", help="a backup (fraglab backup) or a snapshot (DATA/snapshots/fraglab-*.sqlite)")
    p.add_argument("--data", default=DEFAULT_DATA, help="data directory (default ./fraglab-data)")
    p.set_defaults(func=cmd_restore)

    p = sub.add_parser(
        "salvage",
        help="rebuild a damaged store from what can still be read (server stopped)",
        description="Read every sweep, token, task and result that can still be read from "
        "DATA/fraglab.sqlite (with and without its WAL), the newest sound snapshot and the "
        "workers' spool (DATA/spool/) into a fresh database; keep only results whose SHA-256 "
        "matches, queue again every task whose result is gone; check it and put it in place "
        "(the damaged files go to DATA/damaged-<time>/). Refused while a fraglab serve runs on DATA.",
    )
    p.add_argument("--data", default=DEFAULT_DATA, help="data directory (default ./fraglab-data)")
    p.set_defaults(func=cmd_salvage)
