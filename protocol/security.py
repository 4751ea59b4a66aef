"""Who may speak as whom: per-run credentials, Zenoh authentication and an access-control list.

Secure by default (`[security] mode = "auth"`): every process of a run has its own identity
(`world`, `robot-0`, `robot-1`, ...) with a random password, written by `write_credentials`
into one file per identity (mode 0600, in a 0700 directory), never printed and never in
`scenario.json` or a log. The world's embedded router loads the dictionary
(`transport.auth.usrpwd.dictionary_file`): a session with no, a wrong or an unknown
password is refused at connection. It also loads `acl()`, with `default_permission: "deny"`:

    robot-k   put          ingress  share/k, share/*/k, act/k, hello/k, stats/k    (what it says)
              declare_sub  egress   share/*, share/*/*, act/*, hello/*, stats/*   (who listens)
              declare_sub  ingress  sense/k, share/*, share/*/*, ctl    (what it asks to hear)
              put          egress   sense/k, share/*, share/*/*, ctl    (what it is told)
    world     put          ingress  sense/*, ctl
              declare_sub  egress   sense/*, ctl
              declare_sub  ingress  act/*, hello/*, stats/*
              put          egress   act/*, hello/*, stats/*

all under `swarm/<run>/`. Everything else (other keys, other runs, queries, deletes,
liveliness) is denied. Checked, rule by rule, on eclipse-zenoh 1.10.2 from Python
(tests/test_security_runs.py, and by hand): without the egress put rule nothing reaches a
robot; without the egress declare_subscriber rule, or with one on `act/2` where the world
subscribes to `act/*`, a declared publisher delivers its first message and then none (it
never learns that anyone subscribes: a rule covers a subscription only if it includes its
key expression); a robot that
subscribes to `swarm/**` still hears only what its egress rule lets through; a put by
robot-1 on share/2, act/2, sense/2, ctl or hello/3 never leaves the router. The world's own
session is the router, so its local puts and subscriptions are not filtered (its rules
are for an external `zenohd`: `swarm config router`). Sessions may still deliver their own
puts to their own subscribers locally; that is no one else's business.

Optional TLS (`--tls DIR`, certificates from `swarm certs DIR`): endpoints become `tls/`,
the router asks for client certificates (`enable_mtls`), and the ACL's subjects are the
certificates' common names instead of usernames.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

ROBOT_SAYS = ("share", "act", "hello", "stats")
ENV_CREDENTIALS = "SWARM_CREDENTIALS"
DICTIONARY = "dictionary.txt"


def identity(robot_id: int | None) -> str:
    return "world" if robot_id is None else f"robot-{int(robot_id)}"


@dataclass(frozen=True)
class Credentials:
    user: str
    password: str
    dictionary_file: Path | None = None  # the world's: every identity's password, for its router

    def __repr__(self) -> str:  # never print a password, not even in a traceback
        return f"Credentials(user={self.user!r}, password=<hidden>, dictionary_file={self.dictionary_file!r})"


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # also when the file existed with wider permissions


def router_identity(k: int) -> str:
    """A standalone router of a mesh (hocbf_swarm/router.py)."""
    return f"router-{int(k)}"


def router_zid(run_id: str, k: int) -> str:
    """Router k's Zenoh id in run `run_id` (set in its config, so the ACL can name it)."""
    import hashlib

    return hashlib.sha256(f"{run_id}/{router_identity(k)}".encode()).hexdigest()[:32]


def write_credentials(directory: Path, n_robots: int, n_routers: int = 0) -> dict[str, Path]:
    """One credentials file per identity, and the router's dictionary. Returns {identity: path}.
    Routers of a mesh (`n_routers`) get the dictionary too: each checks whoever connects to it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    names = ([identity(None)] + [identity(i) for i in range(n_robots)]
             + [router_identity(k) for k in range(n_routers)])
    passwords = {name: secrets.token_urlsafe(24) for name in names}
    _write_private(directory / DICTIONARY, "".join(f"{name}:{pw}\n" for name, pw in passwords.items()))
    paths = {}
    for name in names:
        body: dict[str, Any] = {"user": name, "password": passwords[name]}
        if name == "world" or name.startswith("router-"):
            body["dictionary_file"] = DICTIONARY
        paths[name] = directory / f"{name}.json"
        _write_private(paths[name], json.dumps(body))
    return paths


def read_credentials(path: str | Path) -> Credentials:
    path = Path(path)
    try:
        body = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"--credentials {path}: cannot read a credentials file ({exc})") from None
    if not isinstance(body, dict) or not isinstance(body.get("user"), str) or not isinstance(body.get("password"), str):
        raise ValueError(f"--credentials {path}: expected {{\"user\": ..., \"password\": ...}}")
    dictionary = body.get("dictionary_file")
    return Credentials(body["user"], body["password"], (path.parent / dictionary) if dictionary else None)


def _allow(rule_id: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "messages": messages, "flows": [flow], "key_exprs": keys}


def acl(run_id: str, n_robots: int, by: str = "usernames", n_routers: int = 0) -> dict[str, Any]:
    """The access-control list of a run (see the module docstring). `by`: "usernames" (with
    usrpwd) or "cert_common_names" (with mTLS). Routers of a mesh (`n_routers`) may carry
    everything of the run between each other: each router enforces the rules below for the
    sessions that connect to it, so a message is checked once, where it enters."""
    root = f"swarm/{run_id}"
    rules, subjects, policies = [], [], []
    if n_routers:
        every = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
                 "declare_liveliness_subscriber", "liveliness_query"]
        for flow in ("ingress", "egress"):
            rules.append(_allow(f"routers-{flow}", every, flow, [f"{root}/**"]))
        # A router is known by its name where it connected (the listener authenticated it),
        # by its Zenoh id where it is connected to (usrpwd proves only the connecting side).
        names = [router_identity(k) for k in range(n_routers)]
        subjects += [{"id": name, by: [name]} for name in names]
        subjects += [{"id": f"{name}-zid", "zids": [router_zid(run_id, k)]} for k, name in enumerate(names)]
        policies.append({"rules": ["routers-ingress", "routers-egress"],
                         "subjects": names + [f"{name}-zid" for name in names]})

    def grant(name: str, says: list[str], audience: list[str], hears: list[str], told: list[str]) -> None:
        rules.extend([_allow(f"{name}-says", ["put"], "ingress", says),
                      # A declared publisher sends only while it knows of a subscriber, so it
                      # must be told of the subscriptions to what it says, as they were declared
                      # (`act/*`, not `act/2`: a rule covers a subscription it includes).
                      _allow(f"{name}-audience", ["declare_subscriber"], "egress", audience),
                      _allow(f"{name}-asks", ["declare_subscriber"], "ingress", hears),
                      _allow(f"{name}-told", ["put"], "egress", told)])
        subjects.append({"id": name, by: [name]})
        policies.append({"rules": [f"{name}-{r}" for r in ("says", "audience", "asks", "told")], "subjects": [name]})

    grant("world", [f"{root}/sense/*", f"{root}/ctl"], [f"{root}/sense/*", f"{root}/ctl"],
          [f"{root}/{c}/*" for c in ("act", "hello", "stats")], [f"{root}/{c}/*" for c in ("act", "hello", "stats")])
    rules.extend([_allow("world-watches", ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                         [f"{root}/alive/*"]),
                  _allow("world-sees", ["liveliness_token", "reply"], "egress", [f"{root}/alive/*"])])
    policies[-1]["rules"] += ["world-watches", "world-sees"]
    for k in range(n_robots):
        # share/<cell>/k: scoped shares (geometry/cells.py), one chunk more.
        hears = [f"{root}/sense/{k}", f"{root}/share/*", f"{root}/share/*/*", f"{root}/ctl"]
        grant(identity(k), [f"{root}/{c}/{k}" for c in ROBOT_SAYS] + [f"{root}/share/*/{k}"],
              [f"{root}/{c}/*" for c in ROBOT_SAYS] + [f"{root}/share/*/*"], hears, hears)
        # Liveliness (realtime, agents/node.py): robot k declares its own token only, and
        # watches everyone's.
        name = identity(k)
        rules.extend([_allow(f"{name}-token", ["liveliness_token"], "ingress", [f"{root}/alive/{k}"]),
                      _allow(f"{name}-watches", ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                             [f"{root}/alive/*"]),
                      _allow(f"{name}-sees", ["liveliness_token", "reply"], "egress", [f"{root}/alive/*"])])
        policies[-1]["rules"] += [f"{name}-token", f"{name}-watches", f"{name}-sees"]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def apply_auth(conf: zenoh.Config, creds: Credentials, run_id: str, n_robots: int, router: bool,
               tls_dir: Path | None = None, n_routers: int = 0) -> None:
    """Authenticate this session as creds.user; a router also checks everyone else's
    passwords against the dictionary and enforces the run's ACL."""
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps(creds.user))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(creds.password))
    if router:
        if creds.dictionary_file is None:
            raise ValueError(f"{creds.user}: a router needs the credentials file with the dictionary (the world's)")
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(creds.dictionary_file)))
        conf.insert_json5("access_control", json.dumps(acl(run_id, n_robots,
                                                            "cert_common_names" if tls_dir else "usernames",
                                                            n_routers)))
    if tls_dir is not None:
        apply_tls(conf, tls_dir, creds.user, router)


def apply_tls(conf: zenoh.Config, tls_dir: Path, name: str, router: bool) -> None:
    """mTLS with the certificates of `swarm certs`: ca.pem, <name>.pem, <name>.key."""
    tls_dir = Path(tls_dir)
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(tls_dir / "ca.pem")))
    conf.insert_json5("transport/link/tls/enable_mtls", "true")
    # A router is a server to its clients and, in a mesh, a client where it connects to another
    # router: it presents its certificate on both sides.
    for side in ("listen", "connect") if router else ("connect",):
        conf.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(str(tls_dir / f"{name}.pem")))
        conf.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(str(tls_dir / f"{name}.key")))


def router_config(run_id: str, n_robots: int, dictionary_file: Path, listen: list[str]) -> dict[str, Any]:
    """A zenohd configuration for a run on an external router (`swarm config router`)."""
    return {"mode": "router", "listen": {"endpoints": listen}, "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"dictionary_file": str(dictionary_file)}}},
            "access_control": acl(run_id, n_robots)}
