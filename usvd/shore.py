"""`usvd shore`: the shore side of the Zenoh link - add and cancel sampling points, send commands,
reset the bottle rack, watch the boat live.

Commands go through `usv/<v>/rpc/<verb>` with a timeout and print the daemon's reply (one JSON
line); the exit status is 0 when the daemon accepted, 1 when it refused or did not answer.
`watch` prints one line per status, path, event and liveliness change until Ctrl-C or
`--duration`, and declares `usv/<v>/shore/<name>` so the boat knows a shore client is there.
`serve` is the web dashboard (`usvd.dashboard`). The Zenoh session comes from `--config`'s
`[zenoh]` section with the flags on top (`open_session`, the same for every shore command).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import queue
import signal
import socket
import sys
import time
import uuid
from datetime import datetime, timezone
from typing import Any

import zenoh

from usvd.bus import rpc_call, zenoh_config
from usvd.campaign.files import CampaignFileError, read_campaign
from usvd.config import LOOPBACK_LISTEN, Config, ConfigError, ZenohConfig, load_config
from usvd.messages import VERBS, keys

RPC_TIMEOUT_S = 5.0  # default --timeout
CAMPAIGN_TIMEOUT_S = 60.0  # default --timeout of `campaign load`


def add_session_args(p: argparse.ArgumentParser) -> None:
    """The flags of every shore command that opens a Zenoh session (this one, `serve`)."""
    p.add_argument(
        "--config",
        help="a usvd.toml: its vessel_id and the session ([zenoh]: mode, endpoints, TLS keys, "
        "user/password); the flags below override it",
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="e.g. tls/HOST:7447 (default: the file's, else tcp/127.0.0.1:7447)",
    )
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="default: nowhere")
    p.add_argument("--mode", choices=["peer", "client"], help="default: from --config, else peer")
    p.add_argument("--no-multicast-scouting", action="store_true", help="(off by default)")
    p.add_argument("--insecure", action="store_true", help="zenoh.insecure = true")


def shore_config(args: argparse.Namespace, overrides: dict[str, Any] | None = None) -> Config:
    """The shore's configuration: `--config` (else the defaults), then `overrides` and the
    session flags; ConfigError naming each bad key (closed by default, as the daemon)."""
    o = dict(overrides or {})
    for flag in ("connect", "listen"):
        given = getattr(args, flag)
        if given:
            o[f"zenoh.{flag}"] = [e for v in given for e in v.split(",") if e]
    if args.mode:
        o["zenoh.mode"] = args.mode
    if args.no_multicast_scouting:
        o["zenoh.multicast_scouting"] = False
    if args.insecure:
        o["zenoh.insecure"] = True
    return load_config(args.config, o)


def open_session(zc: ZenohConfig) -> zenoh.Session:
    """A shore tool's Zenoh session from a `[zenoh]` section (TLS keys, user/password, mode,
    endpoints): the one place where `usvd shore`, `usvd shore serve` and the demo's shore turn
    configuration into a session.

    A shore tool serves nothing: it listens only where `zc.listen` says, and has no access
    control of its own. With no connect endpoint and no multicast scouting it connects to the
    daemon's loopback default (`tcp/127.0.0.1:7447`), so on the boat itself no flags are needed.
    Raises zenoh.ZError when the session cannot open (in client mode: no router reachable).
    """
    if not zc.connect and not zc.multicast_scouting:
        zc = zc.model_copy(update={"connect": [LOOPBACK_LISTEN]})
    return zenoh.open(zenoh_config(zc))


def _print_reply(reply: dict[str, Any]) -> int:
    print(json.dumps(reply), flush=True)
    if not reply.get("ok"):
        error = str(reply.get("error"))
        if error.startswith("no daemon answered"):  # down, or Zenoh's access control said no
            error += " (is it up, and does its [zenoh.access] allow this certificate or user?)"
        print(f"usvd shore: refused: {error}", file=sys.stderr)
        return 1
    return 0


def _fmt(v: Any, spec: str = "") -> str:
    return "-" if v is None else format(v, spec)


def _bottles(b: dict[str, Any] | None) -> str:
    return "-" if not b else f"{b.get('left')}/{b.get('bottles')}"


def _battery(b: dict[str, Any] | None) -> str:
    b = b or {}
    return f"{_fmt(b.get('remaining_pct'), '.0f')}%,{_fmt(b.get('left_mah'), '.0f')}mAh"


def format_status(st: dict[str, Any]) -> str:
    pose = st.get("pose") or {}
    links = st.get("links") or {}
    loop = st.get("loop") or {}
    return (
        f"status  state={st.get('mission_state')} mode={_fmt(st.get('mode'))} "
        f"armed={'yes' if st.get('armed') else 'no'} task={_fmt(st.get('current_task'))} "
        f"queue={st.get('queue_length')} samples={st.get('samples_taken')} "
        f"bottles={_bottles(st.get('bottles'))} battery={_battery(st.get('battery'))} "
        f"pos={_fmt(pose.get('lat'), '.6f')},{_fmt(pose.get('lon'), '.6f')} "
        f"hdg={_fmt(pose.get('heading_deg'), '.0f')} spd={_fmt(pose.get('speed_m_s'), '.2f')} "
        f"autopilot={'ok' if links.get('autopilot') else 'LOST'} "
        f"loop_p99={_fmt(loop.get('period_ms_p99'), '.1f')}ms "
        f"plan={_fmt(loop.get('plan_ms_last'), '.1f')}ms"
    )


def format_path(p: dict[str, Any]) -> str:
    return (
        f"path    task={_fmt(p.get('task_id'))} reason={p.get('reason')} "
        f"planner={p.get('planner')} {len(p.get('waypoints', []))} waypoints "
        f"{_fmt(p.get('length_m'), '.1f')} m in {_fmt(p.get('planning_ms'), '.1f')} ms"
    )


def format_event(e: dict[str, Any]) -> str:
    text = e.get("message") or e.get("reason") or ""
    if e.get("kind") == "command_rejected":
        text = f"{e.get('key')}: {e.get('reason')}"
    return f"event   #{e.get('seq')} [{e.get('severity')}] {e.get('kind')} {text}"


def watch(session: zenoh.Session, vessel_id: str, duration_s: float | None, pose: bool) -> int:
    """Print the boat's live status, path, events (and pose) lines."""
    k = keys(vessel_id)
    lines: queue.Queue[str] = queue.Queue()

    def on(fmt):
        def cb(sample: zenoh.Sample) -> None:
            try:
                lines.put(fmt(json.loads(sample.payload.to_bytes())))
            except (ValueError, TypeError) as e:
                lines.put(f"bad     {sample.key_expr}: {e}")

        return cb

    def on_alive(sample: zenoh.Sample) -> None:
        up = sample.kind == zenoh.SampleKind.PUT
        lines.put(f"alive   {sample.key_expr} {'up' if up else 'DOWN'}")

    declared = [
        session.declare_subscriber(k.status, on(format_status)),
        session.declare_subscriber(k.path, on(format_path)),
        session.declare_subscriber(k.events, on(format_event)),
        session.liveliness().declare_subscriber(k.alive, on_alive, history=True),
        session.liveliness().declare_token(
            k.shore(f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}")
        ),
    ]
    if pose:
        declared.append(
            session.declare_subscriber(
                k.pose,
                on(lambda p: f"pose    {p['lat']:.7f},{p['lon']:.7f} hdg={p['heading_deg']:.1f}"),
            )
        )
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop and (end is None or time.monotonic() < end):
            with contextlib.suppress(queue.Empty):
                print(lines.get(timeout=0.1), flush=True)
    finally:
        for d in reversed(declared):
            d.undeclare()
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def print_samples(reply: dict[str, Any]) -> int:
    if not reply.get("ok"):
        return _print_reply(reply)
    rows = reply.get("samples")
    if rows is None:
        return _print_reply(reply)
    for r in rows:
        started = r.get("started_utc")
        if started is None and isinstance(r.get("started"), (int, float)):
            started = datetime.fromtimestamp(r["started"], tz=timezone.utc).isoformat(
                timespec="seconds"
            )
        print(
            f"{started}  {r.get('task_id')!s:<16} {r.get('status')!s:<11} "
            f"{_fmt(r.get('lat'), '.7f')} {_fmt(r.get('lon'), '.7f')}  {r.get('pump_result')}"
        )
    print(f"{len(rows)} sample record(s)")
    return 0


def campaign_payload(
    path: str, name: str | None, keep_order: bool, partial: bool
) -> dict[str, Any]:
    """The `rpc/campaign_load` payload of a campaign file (CampaignFileError if it has a
    problem); warnings go to stderr."""
    c = read_campaign(path, name, partial)
    for w in c.warnings:
        print(f"usvd shore: warning: {w}", file=sys.stderr)
    stations = [
        {k: v for k, v in dataclasses.asdict(s).items() if v is not None} for s in c.stations
    ]
    payload = {
        "name": c.name,
        "file": str(path)[-300:],
        "stations": stations,
        "keep_order": keep_order,
        "return_home": c.return_home,
    }
    if c.cruise_speed_m_s is not None:
        payload["cruise_speed_m_s"] = c.cruise_speed_m_s
    return payload


def load_campaign(call, path: str, name: str | None, keep_order: bool, partial: bool) -> int:
    """`campaign load`: read the file here, send the stations; each refused one on stderr."""
    try:
        payload = campaign_payload(path, name, keep_order, partial)
    except CampaignFileError as e:
        for line in str(e).splitlines():
            print(f"usvd shore: {line}", file=sys.stderr)
        return 1
    reply = call("campaign_load", payload)
    if not reply.get("ok"):
        for r in reply.get("refused") or []:
            print(
                f"usvd shore: {path}: {r['where']} ({r['task_id']}): {r['reason']}", file=sys.stderr
            )
    return _print_reply(reply)


def fleet_campaign(session: zenoh.Session, args: argparse.Namespace, timeout_of) -> int:
    """`campaign load|status|cancel|release --fleet`: the fleet service's rpc
    (`usvd.fleet.service`)."""
    fleet = shore_config(args).fleet.name
    verbs = {"load": "campaign_load", "status": "status", "cancel": "cancel"}

    def call(verb: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        name = {"campaign_load": "load"}.get(verb, verb)
        return rpc_call(session, fleet, name, payload, timeout_s=timeout_of(verbs["load"]))

    if args.campaign_command == "load":

        def with_boats(verb: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
            return call(verb, {**(payload or {}), **({"boats": args.boats} if args.boats else {})})

        return load_campaign(with_boats, args.file, args.name, args.keep_order, args.partial)
    if args.campaign_command == "cancel":
        return _print_reply(call("cancel", {"name": args.name}))
    if args.campaign_command == "release":
        return _print_reply(call("release", {"campaign": args.name, "station": args.station}))
    return print_fleet(call("status"))


def print_fleet(reply: dict[str, Any]) -> int:
    """`campaign status --fleet`: each boat (with the charge it has for stations and what its
    route needs), then each station (status, boat, epoch, note: why one is unassigned), then
    the last events."""
    if not reply.get("ok"):
        return _print_reply(reply)
    for name, b in (reply.get("boats") or {}).items():
        fit = "" if not b.get("unfit") else f"  unfit: {b['unfit']}"
        energy = b.get("energy") or {}
        print(f"boat {name:<10} alive={b.get('alive')} state={b.get('state')} "
              f"lease answered {_fmt(b.get('last_lease_s'), '.1f')} s ago "
              f"battery {_fmt(energy.get('usable_mah'), '.0f')} mAh usable, its route needs "
              f"{_fmt(b.get('planned_need_mah'), '.0f')}{fit}")  # fmt: skip
    for st in reply.get("stations") or []:
        mark = " (taken)" if st["started"] and st["status"] == "assigned" else ""
        mark += " (in doubt)" if st.get("in_doubt") else ""
        print(f"{st['campaign']:<12} {st['station_id']:<14} {st['status']:<10}{mark} "
              f"boat={st['boat'] or '-'} epoch={st['epoch']} {st['note']}")  # fmt: skip
    for e in reply.get("events") or []:
        print(f"event {e['seq']}: {e['kind']}: {e['message']}")
    counts = reply.get("counts") or {}
    print(", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "no stations")
    return 0


def print_campaign(reply: dict[str, Any]) -> int:
    """`campaign status`: the queue in visiting order, then what is left."""
    if not reply.get("ok") or "tasks" not in reply:
        return _print_reply(reply)
    n = 0
    for t in reply["tasks"]:
        todo = t.get("status") in ("queued", "active")
        n += todo
        print(
            f"{(str(n) if todo else '-'):>4} {t.get('task_id')!s:<20} {t.get('status')!s:<9} "
            f"{_fmt(t.get('lat'), '.6f')} {_fmt(t.get('lon'), '.6f')} "
            f"leg={_fmt(t.get('leg_m'), '.0f')} m  {t.get('campaign') or ''}"
        )
    plan = reply.get("plan") or {}
    left = plan.get("time_s")
    print(
        f"{n} station(s) to visit: {_fmt(plan.get('distance_m'), '.0f')} m over water, "
        f"about {_fmt(None if left is None else left / 60, '.0f')} min left "
        f"(bottles left {_fmt(plan.get('bottles_left'))}, "
        f"battery left {_fmt(plan.get('battery_pct_left'), '.0f')} %); "
        f"ordered: {plan.get('reason') or '-'}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="usvd shore",
        description=__doc__.splitlines()[0],
        epilog="usvd shore serve --http HOST:PORT ...: the web dashboard (usvd shore serve -h); "
        "usvd shore passwd FILE USER: a dashboard login (--http-auth FILE)",
    )
    p.add_argument("--vessel-id", help="vessel id (default: from --config, else usv1)")
    add_session_args(p)
    p.add_argument(
        "--timeout",
        type=float,
        help=f"rpc timeout, seconds (default 5; campaign load: {CAMPAIGN_TIMEOUT_S:g})",
    )
    sub = p.add_subparsers(dest="command", required=True)
    sample = sub.add_parser("sample", help="add or cancel a sampling point")
    ssub = sample.add_subparsers(dest="sample_command", required=True)
    add = ssub.add_parser("add", help="add (or update) a sampling point")
    add.add_argument("--lat", type=float, required=True)
    add.add_argument("--lon", type=float, required=True)
    add.add_argument("--id", dest="task_id", help="task id (default: a new one)")
    add.add_argument("--hold-s", type=float, help="station-keep this long before pumping")
    add.add_argument("--pump-s", type=float, help="pump run time")
    add.add_argument("--depth-m", type=float)
    add.add_argument("--priority", type=int, default=0)
    cancel = ssub.add_parser("cancel", help="cancel a sampling point")
    cancel.add_argument("task_id")
    camp = sub.add_parser("campaign", help="load a campaign file; the queue in visiting order")
    csub = camp.add_subparsers(dest="campaign_command", required=True)
    load = csub.add_parser(
        "load", help="load a .plan, .waypoints, GeoJSON or CSV station list (all or nothing)"
    )
    load.add_argument("file")
    load.add_argument("--name", help="campaign name (default: the file's name)")
    load.add_argument("--keep-order", action="store_true", help="visit in the file's order")
    load.add_argument(
        "--partial", action="store_true", help="skip .plan commands usvd does not do (warning)"
    )
    status = csub.add_parser(
        "status", help="the stations in visiting order, distance and time left"
    )
    fcancel = csub.add_parser("cancel", help="cancel a fleet campaign (--fleet)")
    fcancel.add_argument("name")
    release = csub.add_parser(
        "release", help="put a fleet station in doubt (its boat lost) back for reassignment "
        "(--fleet): only when you know that boat will not sample it",
    )  # fmt: skip
    release.add_argument("name", help="the campaign")
    release.add_argument("station", help="the station id")
    for c in (load, status, fcancel, release):
        c.add_argument(
            "--fleet", action="store_true",
            help="to the fleet service (usv/<fleet.name>/rpc/...), not to one boat",
        )  # fmt: skip
    load.add_argument(
        "--boat", action="append", dest="boats", help="with --fleet: only this boat (repeat)"
    )
    w = sub.add_parser("watch", help="print live status, path and events")
    w.add_argument("--duration", type=float, help="stop after this many seconds")
    w.add_argument("--pose", action="store_true", help="also print every pose (10 Hz)")
    bottles = sub.add_parser("bottles", help="the sample-bottle rack")
    bsub = bottles.add_subparsers(dest="bottles_command", required=True)
    reset = bsub.add_parser("reset", help="a fresh rack is on the boat: no bottle used")
    reset.add_argument("--reason", help="recorded in the events")
    sub.add_parser("samples", help="list the samples taken")
    sub.add_parser("status", help="print the latest status (status queryable)")
    for verb in VERBS:
        v = sub.add_parser(verb, help=f"{verb} the mission")
        v.add_argument("--reason", help="recorded in the events")
    return p


def main(argv: list[str]) -> int:
    if argv[:1] == ["serve"]:
        from usvd.dashboard.server import main as serve

        return serve(argv[1:])
    if argv[:1] == ["passwd"]:
        from usvd.dashboard.passwords import main as passwd

        return passwd(argv[1:])
    args = build_parser().parse_args(argv)
    # the config's rules (a vessel id is one key chunk: no '/' or wildcards; closed by default)
    overrides = {"vessel_id": args.vessel_id} if args.vessel_id is not None else None
    try:
        config = shore_config(args, overrides)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 1
    vessel_id = config.vessel_id
    try:
        session = open_session(config.zenoh)
    except (ValueError, zenoh.ZError) as e:
        print(f"usvd shore: cannot open the Zenoh session: {e}", file=sys.stderr)
        return 1
    try:
        return _run(session, vessel_id, args)
    finally:
        session.close()


def _run(session: zenoh.Session, vessel_id: str, args: argparse.Namespace) -> int:
    def call(verb: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        return rpc_call(session, vessel_id, verb, payload, timeout_s=timeout_of(verb))

    def timeout_of(verb: str) -> float:
        # a campaign is checked and ordered on the boat first: seconds for hundreds of stations
        if args.timeout is not None:
            return args.timeout
        return CAMPAIGN_TIMEOUT_S if verb == "campaign_load" else RPC_TIMEOUT_S

    if args.command == "sample" and args.sample_command == "add":
        payload = {
            "task_id": args.task_id or uuid.uuid4().hex[:12],  # ours, so a retry is idempotent
            "lat": args.lat,
            "lon": args.lon,
            "hold_s": args.hold_s,
            "pump_s": args.pump_s,
            "depth_m": args.depth_m,
            "priority": args.priority,
        }
        return _print_reply(call("sample_add", {k: v for k, v in payload.items() if v is not None}))
    if args.command == "sample":
        return _print_reply(call("sample_cancel", {"task_id": args.task_id}))
    if args.command == "campaign" and getattr(args, "fleet", False):
        return fleet_campaign(session, args, timeout_of)
    if args.command == "campaign" and args.campaign_command in ("cancel", "release"):
        print(f"usvd shore: campaign {args.campaign_command} is for a fleet campaign: add --fleet",
              file=sys.stderr)  # fmt: skip
        return 1
    if args.command == "campaign" and args.campaign_command == "load":
        return load_campaign(call, args.file, args.name, args.keep_order, args.partial)
    if args.command == "campaign":
        return print_campaign(call("tasks"))
    if args.command == "watch":
        return watch(session, vessel_id, args.duration, args.pose)
    if args.command == "samples":
        return print_samples(call("samples"))
    if args.command == "status":
        for reply in session.get(keys(vessel_id).status, timeout=timeout_of("status")):
            if reply.ok is not None:
                print(reply.ok.payload.to_string(), flush=True)
                return 0
            print(f"usvd shore: {reply.err.payload.to_string()}", file=sys.stderr)
            return 1
        print(
            f"usvd shore: no status from {vessel_id} within {timeout_of('status')} s",
            file=sys.stderr,
        )
        return 1
    reason = {"reason": args.reason} if args.reason else {}
    if args.command == "bottles":
        return _print_reply(call("bottles_reset", reason))
    return _print_reply(call(args.command, reason))
