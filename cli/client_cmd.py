"""The commands that talk to a running service over HTTP (:class:`fraglab.service.client.ServiceClient`):
``fraglab submit``, ``status``, ``watch``, ``cancel`` and ``fetch``."""

from __future__ import annotations

import json
import sys
import time

from fraglab.engine.textfmt import fmt_eta
from fraglab.service.data.states import TERMINAL

from .grid_flags import add_grid_flags
from .serve_cmd import DEFAULT_DATA
from .text import fail, plural, usage_error


def _client(args):
    from fraglab.service.client import ServiceClient

    return ServiceClient(url=args.url, token=args.token, data_dir=args.data, allow_plain_http=args.insecure_http)


def _client_command(fn, prepare=None):
    """Run fn(args, client); connection and HTTP errors become one line on stderr.
    ``prepare(args)``, if given, checks the command's own input before the server is
    asked for (a usage error exits 2 whether or not a server runs)."""

    def run(args):
        from fraglab.service.client import ClientError

        if prepare is not None:
            prepare(args)
        try:
            with _client(args) as c:
                return fn(args, c)
        except ClientError as e:
            return fail(str(e))

    return run


def _add_conn(p):
    p.add_argument(
        "--url",
        default=None,
        help="service URL (default: $FRAGLAB_URL, else the server.json of "
        "the fraglab serve running on --data; no other fallback)",
    )
    p.add_argument("--token", default=None, help="write token (default: $FRAGLAB_TOKEN, the data dir's token)")
    p.add_argument("--data", default=DEFAULT_DATA, help="local data directory (default ./fraglab-data)")
    p.add_argument(
        "--insecure-http",
        action="store_true",
        help="send the token over plain http:// to a server that is not on loopback "
        "(anyone on the way can read it; prefer https:// or an ssh tunnel)",
    )


def build_body(args) -> dict:
    from fraglab.engine.run.sweepgrid import RUNNER_KEYS
    from fraglab.engine.spec import SpecError

    from .grid_flags import grid_from_args, load_spec_file

    body: dict = {}
    if args.spec and args.spec_opt:
        raise SystemExit(usage_error("give the TOML spec once (positional or --spec)"))
    args.spec = args.spec or args.spec_opt
    try:
        if args.spec:
            # options of the local runner (`fraglab sweep`) are not part of the sweep
            body = {k: v for k, v in load_spec_file(args.spec).items() if k not in RUNNER_KEYS}
        body = grid_from_args(body, args)
    except SpecError as e:
        raise SystemExit(usage_error(str(e))) from None
    if args.priority is not None:
        body["priority"] = args.priority
    if args.name is not None:
        body["name"] = args.name
    missing = [k for k in ("thicknesses", "velocities", "realisations") if k not in body]
    if missing:
        flags = {"thicknesses": "--H", "velocities": "--v0", "realisations": "--realisations"}
        raise SystemExit(usage_error("missing " + ", ".join(flags[m] for m in missing) + " (or give a TOML spec)"))
    return body


def _prepare_submit(args) -> None:
    args.body = build_body(args)


def cmd_submit(args, client) -> int:
    created = client.submit(args.body)
    if args.json:
        print(json.dumps(created))
    else:
        what = "submitted" if created["created"] else "already known (identical sweep)"
        print(f"sweep {created['id']} {what}: {plural(created['n_tasks'], 'task')}, state {created['state']}")
    if args.watch:
        return _watch(client, created["id"], args.interval, quiet_json=args.json)
    return 0


# ---- status / watch / cancel / fetch --------------------------------------------------------
def _line(v: dict) -> str:
    c = v["counts"]
    done = v["done"]
    rate = v.get("rate_per_s")
    extra = ""
    if rate is not None:
        extra = f", {rate * 60:.1f}/min, ETA {fmt_eta(v.get('eta_s'))}"
    return (
        f"{v['id']}  {v['state']:<10} {done}/{v['n_tasks']} done ({100 * v['progress']:.0f}%): "
        f"{c['succeeded']} succeeded ({v.get('from_store', 0)} from store), {c['running']} running, "
        f"{c['queued']} queued, {c['failed']} failed, {c['cancelled']} cancelled{extra}"
    )


def cmd_status(args, client) -> int:
    if args.id:
        v = client.sweep(args.id)
        if args.json:
            print(json.dumps(v))
            return 0
        print(_line(v))
        if v.get("name"):
            print(f"  name: {v['name']}")
        sp = v["spec"]
        print(
            f"  H = {sp['thicknesses']}  v0/c = {sp['velocities']}  realisations = {sp['realisations']}"
            f"  seed = {sp['seed']}"
        )
        for r in v.get("running", []):
            p = r.get("progress") or {}
            print(
                f"  running task {r['task']} (H={r['H']:g}, v0={r['v0']:g}, r={r['realisation']}) on "
                f"{r['worker']}: step {p.get('step', '?')}, broken {p.get('n_broken', '?')}"
            )
        for e in v.get("errors", []):
            print(f"  failed task {e['task']} (H={e['H']:g}, v0={e['v0']:g}, r={e['realisation']}): {e['error']}")
        return 0
    sweeps = client.sweeps(limit=args.limit)
    if args.json:
        print(json.dumps(sweeps))
        return 0
    if not sweeps:
        print("no sweeps")
    for v in sweeps:
        done = v["done"]
        created = time.strftime("%Y-%m-%d %H:%M", time.localtime(v["created_at"]))
        print(f"{v['id']}  {v['state']:<10} {done:>6}/{v['n_tasks']:<6} {created}  {v['name']}")
    return 0


def _watch(client, sweep_id: str, interval: float, quiet_json: bool = False) -> int:
    from tqdm import tqdm

    v = client.sweep(sweep_id)
    bar = tqdm(
        total=v["n_tasks"],
        unit="task",
        desc=sweep_id,
        file=sys.stderr,
        dynamic_ncols=True,
        bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
    )
    try:
        while True:
            c = v["counts"]
            bar.n = v["done"]
            rate = v.get("rate_per_s")
            bar.set_postfix_str(
                f"{v['state']}, {c['running']} running"
                + (f", {rate * 60:.1f}/min, ETA {fmt_eta(v.get('eta_s'))}" if rate else ""),
                refresh=False,
            )
            bar.refresh()
            if v["state"] in TERMINAL:
                break
            time.sleep(interval)
            v = client.sweep(sweep_id)
    finally:
        bar.close()
    if not quiet_json:
        print(_line(v))
    return 0 if v["state"] == "succeeded" else 1


def cmd_watch(args, client) -> int:
    return _watch(client, args.id, args.interval)


def cmd_cancel(args, client) -> int:
    v = client.cancel(args.id)
    if args.json:
        print(json.dumps(v))
    else:
        print(
            f"sweep {v['id']}: {v['state']} ({plural(v['counts']['cancelled'], 'task')} cancelled, "
            f"{v['counts']['running']} running tasks stop at their next heartbeat)"
        )
    return 0


def cmd_fetch(args, client) -> int:
    if args.summary:
        s = client.summary(args.id)
        text = json.dumps(s, indent=2)
        if args.output:
            with open(args.output, "w") as f:
                f.write(text + "\n")
            print(f"wrote the summary of sweep {args.id} to {args.output}")
        else:
            print(text)
        return 0
    out = args.output or f"sweep-{args.id}.h5"
    n = client.fetch(args.id, out)
    print(f"wrote {out} ({n / 1024:.1f} KiB)")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "submit",
        help="submit a sweep to the service",
        description="Submit a grid of thicknesses x velocities with realisations per point. "
        "Ranges: a:b:n (n values), a,b,c or a.",
    )
    p.add_argument("spec", nargs="?", help="TOML sweep spec (as for `fraglab sweep`; flags override it)")
    p.add_argument("--spec", dest="spec_opt", metavar="FILE.toml", help="the same, as an option")
    add_grid_flags(p)
    p.add_argument("--priority", type=int, default=None, help="-100..100, larger runs first (default 0)")
    p.add_argument("--name", default=None, help="a label for the sweep")
    p.add_argument("--watch", action="store_true", help="then show a progress bar until done")
    p.add_argument("--interval", type=float, default=1.0, help="seconds between polls with --watch")
    p.add_argument("--json", action="store_true", help="print the created sweep as JSON")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_submit, prepare=_prepare_submit))

    p = sub.add_parser("status", help="list sweeps, or show one sweep's progress")
    p.add_argument("id", nargs="?", help="sweep id")
    p.add_argument("--limit", type=int, default=50, help="sweeps to list (default 50)")
    p.add_argument("--json", action="store_true")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_status))

    p = sub.add_parser("watch", help="live progress bar of a sweep until it is done")
    p.add_argument("id", help="sweep id")
    p.add_argument("--interval", type=float, default=1.0, help="seconds between polls (default 1)")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_watch))

    p = sub.add_parser("cancel", help="cancel a sweep (queued tasks at once, running ones at their next heartbeat)")
    p.add_argument("id", help="sweep id")
    p.add_argument("--json", action="store_true")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_cancel))

    p = sub.add_parser("fetch", help="download a sweep's results as HDF5 (or its JSON summary)")
    p.add_argument("id", help="sweep id")
    p.add_argument("-o", "--output", default=None, help="output file (default sweep-ID.h5)")
    p.add_argument("--summary", action="store_true", help="the analysis table as JSON instead of HDF5")
    _add_conn(p)
    p.set_defaults(func=_client_command(cmd_fetch))
