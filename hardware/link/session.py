"""The zenoh session of a link config: its options, as zenoh config entries (json5 path ->
JSON value), built from `hardware.link.config` (no zenoh needed; with security on, the
certificate files are checked first, `hardware.link.identity.check_files`).

`zenoh_options` gives every session its mode, only the endpoints the config lists, and
multicast scouting as the file says (off by default). With ``[link.security] enabled`` it
adds `security_options`:

- ``transport/link/protocols = ["tls"]`` and ``transport/link/tls``: the CA, this process's
  certificate and key for both listening and connecting, client certificates required
  (``enable_mtls``), the server's name checked against its certificate
  (``verify_name_on_connect``), links closed when a certificate expires;
- in client mode, ``access_control`` pinning the router (`router_pin`): every message to and
  from a server whose certificate's common name is one of ``router_names``, nothing to or
  from any other (also after a reconnect; `hardware.link.identity` names the refusal);
- in router mode, ``access_control`` (`access_control`): each topic of the link published
  only by the identities of the roles `hardware.link.config.TOPIC_ROLES` names (the e-stop
  by ``estop_roles``) and read only by its reader roles (their subscriptions accepted and
  its samples sent to them), rmw_zenoh's graph (liveliness) open to every role, and
  nothing to anyone else (``default_permission = "deny"``: an identity of no role, any
  other topic, queries). Rules match rmw_zenoh's key expressions
  ``<domain>/<topic>/<type>/<hash>`` with ``*`` for type and hash, so a publisher with
  another type or hash is denied too. `access_table` is the same data as a Markdown table
  (hardware/SECURITY.md renders it).

The router enforces the rules on the messages it receives from its remote peers and on
those it sends them; what a router's own session publishes (the emulator's simulated
platform and motion capture) is not filtered on its way in.
`router_config` is the same security for the lab's own router (rmw_zenohd), as its config
file nests it. See hardware/SECURITY.md.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from hardware.link.config import (
    ROLES,
    SCENE_ROLES,
    TOPIC_ROLES,
    LinkConfig,
    SecuritySettings,
    load_link_config,
)
from hardware.link.identity import check_files

# Every message kind zenoh's access control knows (zenoh 1.x, DEFAULT_CONFIG.json5).
ACL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)


def zenoh_options(config: LinkConfig) -> dict[str, Any]:
    """The zenoh config entries of `config`'s link: json5 path -> JSON value."""
    settings = config.link
    options: dict[str, Any] = {
        "mode": settings.mode,
        "connect/endpoints": list(settings.connect),
        "listen/endpoints": list(settings.listen),
        "scouting/multicast/enabled": settings.multicast_scouting,
    }
    if settings.security.enabled:
        options.update(security_options(config))
    return options


def topic_key_expressions(domain_id: int, topics: tuple[str, ...]) -> list[str]:
    """rmw_zenoh's key expressions of `topics` on `domain_id`, any type and type hash."""
    return [f"{domain_id}/{topic.strip('/')}/*/*" for topic in topics]


def tls_options(security: SecuritySettings) -> dict[str, Any]:
    """zenoh's ``transport/link/tls`` for one identity (the same files to listen and connect)."""
    return {
        "root_ca_certificate": security.ca_certificate,
        "listen_certificate": security.certificate,
        "listen_private_key": security.private_key,
        "connect_certificate": security.certificate,
        "connect_private_key": security.private_key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }


def topic_roles(config: LinkConfig) -> list[tuple[str, str, tuple[str, ...], tuple[str, ...]]]:
    """Each topic of `config` as (its `TopicNames` field, its name, the roles that may
    publish it, the roles that may read it): `TOPIC_ROLES` with the lab's ``estop_roles``,
    then the ``[scene]`` topics it names (`SCENE_ROLES`; a body's field ``scene.bodies.NAME``)."""
    rows = []
    for field, (publishers, readers) in TOPIC_ROLES.items():
        if field == "estop":
            publishers = config.link.security.estop_roles
        rows.append((field, getattr(config.topics, field), publishers, readers))
    scene = config.scene
    named = {f"bodies.{name}": topic for name, topic in scene.bodies.items()}
    named.update((name, getattr(scene, name)) for name in ("latch", "contact"))
    for field, topic in named.items():
        if topic is not None:
            publishers, readers = SCENE_ROLES[field.partition(".")[0]]
            rows.append((f"scene.{field}", topic, publishers, readers))
    return rows


def access_control(config: LinkConfig) -> dict[str, Any]:
    """zenoh's ``access_control`` for a router: see the module docstring."""
    security, domain = config.link.security, config.link.domain_id
    graph = ["liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
    rules = [_rule("ros_graph", graph, ["ingress", "egress"], ["@ros2_lv/**"])]
    policies = []
    named = [role for role in ROLES if security.names(role)]  # zenoh takes no empty subject
    for role in named:
        published = tuple(t for _, t, pub, _ in topic_roles(config) if role in pub)
        read = tuple(t for _, t, _, readers in topic_roles(config) if role in readers)
        role_rules = [
            (f"{role}_publishes", ["put", "delete"], "ingress", published),
            (f"{role}_hears_its_readers", ["declare_subscriber"], "egress", published),
            (f"{role}_subscribes", ["declare_subscriber"], "ingress", read),
            (f"{role}_receives", ["put", "delete"], "egress", read),
        ]
        ids = ["ros_graph"]
        for rule_id, messages, flow, topics in role_rules:
            if topics:
                rules.append(
                    _rule(rule_id, messages, [flow], topic_key_expressions(domain, topics))
                )
                ids.append(rule_id)
        policies.append({"id": role, "rules": ids, "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": r, "cert_common_names": list(security.names(r))} for r in named],
        "policies": policies,
    }


def _rule(rule_id: str, messages: list[str], flows: list[str], keys: list[str]) -> dict:
    """One allow rule of zenoh's ``access_control``."""
    return {
        "id": rule_id,
        "permission": "allow",
        "messages": messages,
        "flows": flows,
        "key_exprs": keys,
    }


def access_table() -> str:
    """The router's rules for the lab's link TOML (`topic_roles`, ``*_names``) as Markdown:
    who may publish and who may read each topic, and each role's common names."""
    config = load_link_config()
    security = config.link.security
    lines = [
        "| topic (its key) | published only by | read only by |",
        "|---|---|---|",
    ]
    for field, topic, publishers, readers in topic_roles(config):
        chosen = " (`estop_roles`)" if field == "estop" else ""
        lines.append(
            f"| `{topic}` (`{field}`) | {', '.join(publishers) or 'no role'}{chosen} "
            f"| {', '.join(readers)} |"
        )
    lines += ["", "| role | common names (shipped) |", "|---|---|"]
    lines += [
        f"| {role} | `{role}_names = {list(security.names(role))}` |".replace("'", '"')
        for role in ROLES
    ]
    return "\n".join(lines) + "\n"


def router_pin(security: SecuritySettings) -> dict[str, Any]:
    """zenoh's ``access_control`` of a client: everything allowed to and from a server whose
    certificate common name is one of ``router_names``, nothing otherwise."""
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "router",
                "permission": "allow",
                "messages": list(ACL_MESSAGES),
                "flows": ["ingress", "egress"],
                "key_exprs": ["**"],
            }
        ],
        "subjects": [{"id": "router", "cert_common_names": list(security.router_names)}],
        "policies": [{"id": "router", "rules": ["router"], "subjects": ["router"]}],
    }


def security_options(config: LinkConfig) -> dict[str, Any]:
    """The zenoh config entries (json5 path -> value) that security adds to `config`;
    `hardware.link.identity.CertificateError` when a certificate or key file cannot serve."""
    settings = config.link
    security = settings.security
    check_files(security)  # every fault of the files in one line before zenoh reads them
    options: dict[str, Any] = {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": tls_options(security),
    }
    if settings.mode == "router":
        options["access_control"] = access_control(config)
    elif settings.mode == "client":
        options["access_control"] = router_pin(security)
    return options


def router_config(
    config: LinkConfig, certificate: Path, private_key: Path, ca_certificate: Path, listen: str
) -> dict[str, Any]:
    """The security part of a lab router's zenoh config (nested, as in a json5 file): the
    same options the emulator's router gets from `config`, with the router's own files."""
    security = replace(
        config.link.security,
        enabled=True,
        ca_certificate=str(ca_certificate),
        certificate=str(certificate),
        private_key=str(private_key),
    )
    link = replace(config.link, mode="router", connect=(), listen=(listen,), security=security)
    nested: dict[str, Any] = {}
    for path, value in zenoh_options(replace(config, link=link)).items():
        if path.startswith(("scouting/", "connect/")):
            continue  # the router's scouting and its links to other routers are the lab's
        *parents, leaf = path.split("/")
        node = nested
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested
