"""``fraglab delete``, ``archive``, ``usage`` and ``gc``: taking things out of the shared store.

``archive`` = the sweep's HDF5 export (every realisation with its provenance: spec hash, seed,
model version, engine digest, sound speed), written and checked on this machine, then the
deletion of the sweep; the store keeps every result another sweep still refers to
(:mod:`fraglab.service.data.removal`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .client_cmd import _add_conn, _client_command
from .serve_cmd import DEFAULT_DATA
from .text import fail, usage_error

TERMINAL = ("succeeded", "failed", "cancelled")


def _size(n: int) -> str:
    return f"{n / 1024:.1f} KiB" if n < 1 << 20 else f"{n / (1 << 20):.1f} MiB"


def _removed_line(sweep_id: str, r: dict) -> str:
    return (
        f"deleted sweep {sweep_id}: {r['tasks']} task(s), {r['results']} stored result(s) no other "
        f"sweep uses ({_size(r['bytes'])} freed)"
    )


def cmd_delete(args, client) -> int:
    r = client.delete(args.id)
    print(json.dumps(r) if args.json else _removed_line(args.id, r))
    return 0


def _check_archive(path: Path, sweep_id: str, expected: int) -> int:
    """The realisations in the archive ``path`` of sweep ``sweep_id``; exit with one line unless
    they are the ``expected`` number (the sweep's succeeded tasks)."""
    from fraglab.engine.io.results_io import ResultsFileError, read_sweep_h5

    try:
        points, attrs = read_sweep_h5(path)
    except ResultsFileError as e:
        raise SystemExit(fail(f"the archive is not a sound sweep file ({e}): nothing was deleted")) from None
    n = sum(p.n_realisations for p in points)
    if str(attrs.get("sweep_id")) != sweep_id or n != expected:
        raise SystemExit(
            fail(
                f"the archive {path} holds {n} realisation(s) of sweep {attrs.get('sweep_id')!r}, not the "
                f"{expected} of sweep {sweep_id}: nothing was deleted"
            )
        )
    return n


def cmd_archive(args, client) -> int:
    out = Path(args.output or f"sweep-{args.id}.h5")
    if out.exists() and not args.overwrite:
        return fail(f"{out} exists: choose another --output, or --overwrite")
    s = client.sweep(args.id)
    if s["state"] not in TERMINAL:
        return fail(f"sweep {args.id} is {s['state']}: cancel it (fraglab cancel) or wait for it to end, then archive")
    size = client.fetch(args.id, out)
    n = _check_archive(out, args.id, int(s["counts"]["succeeded"]))
    r = client.delete(args.id)
    print(f"archived {n} realisation(s) of sweep {args.id} in {out} ({_size(size)}); {_removed_line(args.id, r)}")
    return 0


def cmd_usage(args, client) -> int:
    u = client.usage()
    if args.json:
        print(json.dumps(u))
        return 0
    print(f"{'user':<24} {'sweeps':>7} {'open tasks':>11} {'results':>8} {'stored':>10}")
    for row in u["users"]:
        print(
            f"{row['owner']:<24} {row['sweeps']:>7} {row['open_tasks']:>11} {row['results']:>8} "
            f"{_size(row['bytes']):>10}"
        )
    print(f"quotas: {u['max_queued_per_user']} open tasks per user, {u['max_queued_tasks']} in all")
    return 0


def cmd_gc(args) -> int:
    from fraglab.service.health import StoreFailed, StoreHealth
    from fraglab.service.queue import Queue

    if not os.path.isdir(args.data):
        return usage_error(f"--data {args.data}: no such data directory")
    health = StoreHealth(args.data, 0)
    try:
        health.ensure_writable()
    except StoreFailed as e:
        return fail(str(e))
    q = Queue(args.data)
    try:
        r = q.collect_garbage()
    finally:
        q.close()
        health.close()
    print(f"removed {r.results} stored result(s) that no sweep refers to ({_size(r.bytes)})")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "delete",
        help="delete a finished sweep and the results no other sweep uses (its owner or an admin)",
        description="Delete a sweep that has no queued or running task (cancel it first): its "
        "tasks, and every stored result that no other sweep refers to. Results another sweep "
        "still uses stay.",
    )
    p.add_argument("id", help="sweep id")
    p.add_argument("--json", action="store_true", help="print what was removed as JSON")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_delete))

    p = sub.add_parser(
        "archive",
        help="export a finished sweep's HDF5 (with its provenance), check it, then delete the sweep",
        description="Download the sweep's HDF5 file (every realisation with its spec hash, seed, "
        "model version, engine digest and sound speed), check that it holds every finished "
        "realisation, and only then delete the sweep from the store (as `fraglab delete`).",
    )
    p.add_argument("id", help="sweep id")
    p.add_argument("-o", "--output", default=None, help="the archive file (default sweep-ID.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing archive file")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_archive))

    p = sub.add_parser("usage", help="what each user holds in the store, beside the quotas")
    p.add_argument("--json", action="store_true")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_usage))

    p = sub.add_parser(
        "gc",
        help="remove the stored results that no sweep refers to (on the data directory)",
        description="Remove every stored result that no task of any sweep refers to (a sweep "
        "deleted by an older fraglab, or rows left by a restore). The server may run.",
    )
    p.add_argument("--data", default=DEFAULT_DATA, help="data directory (default ./fraglab-data)")
    p.set_defaults(func=cmd_gc)
