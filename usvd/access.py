"""Who may do what: `[zenoh.access]` as Zenoh's own access control (`access_control` config).

Zenoh filters every message crossing a link by its kind, key and direction against rules
granted to subjects: the remote's TLS certificate common name (`cert_common_names`), its
user/password name (`usernames`) or the local interface the link runs over (`interfaces`).
Everything not granted is denied (`default_permission: deny`), so a refused put or query never
reaches our handlers: it changes nothing and gets no answer. Messages between a session's own
publishers and subscribers cross no link and are never filtered.

A session only sees its direct neighbours. On the boat they are shore tools connected to it,
or a router relaying for them; a router (`usvd router`) enforces the same lists for every
vessel behind it, so the boat lists the router under `routers` and the router lists the
operators and viewers (and the `vessels`, each confined to its own `usv/<name>/**`).

Roles (`V` is `usv/<vessel_id>` on a boat, `usv/*` on a router):
- operators: everything viewers may, plus put/delete `V/cmd/**`, query `V/rpc/**` and declare
  a shore token `V/shore/<name>`: shore presence, which keeps the shore-link failsafe quiet, so
  only someone who could act counts as shore contact;
- viewers: subscribe to `V/status`, `V/pose`, `V/path`, `V/map/delta`, `V/events`; query
  `V/status`, `V/map`, `V/rpc/samples`, `V/rpc/tasks`; follow the `V/alive` token (a viewer's
  shore token is refused: watching is no contact);
- routers: anything under `V` (they relay, and enforce their own lists);
- vessels (routers only): anything under their own `usv/<name>/**`.
All of them receive what the session sends under `V` (publications, replies, declarations).
Subscriptions and liveliness interest may also name every vessel (`usv/*/status`, the
dashboard's): Zenoh lets a declaration through only when a rule's key includes it, and such a
subscription still only receives what is sent to it. Routers and vessels may relay any
subscription under `usv/*/`; queries must name one vessel (`usv/<v>/...`).

With every list empty, only links over the loopback interface get in, with the router role:
processes on the same machine, the tests, the demo. `zenoh.insecure = true` with empty lists
turns access control off (anyone who can connect is an operator).

Revocation: Zenoh's access control sees a certificate's common name only (and its TLS takes no
revocation list), so a revoked certificate is refused by its name: every name in
`access.revoked_file` (`usvd certs revoke`) is left out of every list here, and what is not
granted is denied.
"""

from __future__ import annotations

import logging
from typing import Any

from usvd.config import ZenohConfig

log = logging.getLogger(__name__)

ALL_MESSAGES = [
    "put",
    "delete",
    "query",
    "reply",
    "declare_subscriber",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
OUT_MESSAGES = [m for m in ALL_MESSAGES if m not in ("query", "liveliness_query")]
SUBSCRIPTIONS = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
LOOPBACK_INTERFACES = ["lo", "lo0"]  # Linux, macOS / BSD


def _both(v: str, key: str) -> list[str]:
    """`key` under `v` and under any vessel: Zenoh matches a declaration only when a rule's key
    expression includes it, so a fleet-wide `usv/*/status` subscription (the dashboard's) needs
    its own entry. It only ever receives what this session sends, i.e. `v`'s."""
    return list(dict.fromkeys([f"{v}/{key}", f"usv/*/{key}"]))


def _read_rules(v: str) -> list[dict[str, Any]]:
    subs = [k for key in ("status", "pose", "path", "map/delta", "events") for k in _both(v, key)]
    return [
        _rule("read-sub", ["declare_subscriber"], subs),
        _rule("read-query", ["query"],
              [f"{v}/status", f"{v}/map", f"{v}/rpc/samples", f"{v}/rpc/tasks"]),
        _rule("read-alive", ["declare_liveliness_subscriber", "liveliness_query"],
              _both(v, "alive")),
    ]  # fmt: skip


def _rule(
    rule_id: str, messages: list[str], key_exprs: list[str], flows: tuple[str, ...] = ("ingress",)
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": list(flows),
        "messages": messages,
        "key_exprs": key_exprs,
    }


def _subjects(subject_id: str, names: list[str]) -> list[dict[str, Any]]:
    """A name may be a certificate's common name or a user name: one subject for each (the
    lists inside one subject are AND-ed; an empty list would match everyone, so none is made)."""
    if not names:
        return []
    return [
        {"id": f"{subject_id}-cert", "cert_common_names": list(names)},
        {"id": f"{subject_id}-user", "usernames": list(names)},
    ]


def access_control(zc: ZenohConfig, scope: str) -> dict[str, Any] | None:
    """Zenoh's `access_control` section for a session serving `scope` (`usv/<vessel_id>` on a
    boat, `usv/*` on a router); None when access control is off (insecure, nobody listed)."""
    a = zc.access
    if a.empty and zc.insecure:
        return None
    v = scope
    everything = f"{v}/**"
    rules = [
        _rule("send", OUT_MESSAGES, [everything], ("egress",)),
        _rule("relay", ALL_MESSAGES, [everything], ("ingress", "egress")),
        _rule("relay-any", SUBSCRIPTIONS, ["usv/*/**"], ("ingress", "egress")),
        _rule("command", ["put", "delete"], [f"{v}/cmd/**"]),
        _rule("command-rpc", ["query"], [f"{v}/rpc/**"]),
        _rule("shore-token", ["liveliness_token"], [f"{v}/shore/*"]),
        *_read_rules(v),
    ]
    read = [r["id"] for r in rules if r["id"].startswith("read-")]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    revoked = a.revoked()
    if revoked & {*a.operators, *a.viewers, *a.routers, *a.vessels}:
        log.warning("revoked, so left out of [zenoh.access]: %s", ", ".join(sorted(revoked)))

    def grant(subject_id: str, names: list[str], rule_ids: list[str]) -> None:
        made = _subjects(subject_id, [n for n in names if n not in revoked])
        if made:
            subjects.extend(made)
            policies.append(
                {"id": subject_id, "rules": rule_ids, "subjects": [s["id"] for s in made]}
            )

    if a.empty:
        subjects.append({"id": "loopback", "interfaces": LOOPBACK_INTERFACES})
        policies.append(
            {"id": "loopback", "rules": ["relay", "relay-any"], "subjects": ["loopback"]}
        )
    grant("operators", a.operators, ["send", "command", "command-rpc", "shore-token", *read])
    grant("viewers", a.viewers, ["send", *read])
    grant("routers", a.routers, ["relay", "relay-any"])
    for name in (n for n in a.vessels if n not in revoked):
        both = ("ingress", "egress")
        rules.append(_rule(f"vessel-{name}", ALL_MESSAGES, [f"usv/{name}/**"], both))
        grant(f"vessel-{name}", [name], [f"vessel-{name}", "relay-any"])
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
