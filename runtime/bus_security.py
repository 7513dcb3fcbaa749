"""``bus.security``: mutual TLS and the fleet's zenoh ``access_control`` (docs/operations.md).

Robot X may put only ``adacov/<fleet>/state/X`` and declare only the token
``adacov/<fleet>/alive/X``; operators may put commands; routers relay; every other certificate of
the fleet's CA (observers) may only subscribe. Default deny. Every node carries the same rules,
since zenoh enforces an ACL only on the faces of the node that holds it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adacov.runtime.config import ConfigError, boolean, check_keys, join

SECURITY_KEYS = (
    "insecure",
    "dir",
    "ca",
    "cert",
    "key",
    "robots",
    "operators",
    "routers",
    "verify_name_on_connect",
)
#: endpoint protocols that carry the certificates (zenoh's QUIC uses the same tls section)
SECURE_PROTOCOLS = ("tls", "quic")
#: what a member may do on the fleet's keys whatever its role: watch
WATCH = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
#: what this node sends to members (the receivers' own rules decide what they accept)
SEND = ["put", "liveliness_token", "reply", *WATCH]


@dataclass(frozen=True)
class SecuritySettings:
    """Validated ``bus.security``: this node's certificate and the fleet's roster by CN."""

    fleet: str
    ca: Path
    cert: Path
    key: Path
    robots: tuple[str, ...] = ()
    operators: tuple[str, ...] = ("operator",)
    routers: tuple[str, ...] = ("router",)
    verify_name_on_connect: bool = True
    #: ``robots`` came from the config (a list or a fleet file's roster), not the fallback of
    #: this node's own identity
    robots_given: bool = True

    @classmethod
    def from_config(
        cls,
        mapping: Mapping[str, Any],
        path: str,
        *,
        fleet: str,
        identity: str,
        roster: Sequence[str] = (),
        base_dir: Path | None = None,
    ) -> SecuritySettings | None:
        """None when the section says ``insecure: true``; ``identity`` names this node's
        certificate in ``dir`` (``dir/ca.pem``, ``dir/<identity>.pem``, ``dir/<identity>.key``)
        unless ``ca``, ``cert``, ``key`` name the files."""
        check_keys(mapping, SECURITY_KEYS, path)
        if boolean(mapping, "insecure", path, False):
            return None
        files = {k: _path(mapping, k, path, base_dir) for k in ("dir", "ca", "cert", "key")}
        folder = files["dir"]
        default = {"ca": "ca.pem", "cert": f"{identity}.pem", "key": f"{identity}.key"}
        for name, file in default.items():
            if files[name] is None and folder is None:
                raise ConfigError(join(path, name), "missing (or give dir: the certs folder)")
            files[name] = files[name] or folder / file  # type: ignore[operator]
        return cls(
            fleet=fleet,
            ca=files["ca"],  # type: ignore[arg-type]
            cert=files["cert"],  # type: ignore[arg-type]
            key=files["key"],  # type: ignore[arg-type]
            robots=_names(mapping, "robots", path, tuple(roster) or (identity,)),
            operators=_names(mapping, "operators", path, ("operator",)),
            routers=_names(mapping, "routers", path, ("router",)),
            verify_name_on_connect=boolean(mapping, "verify_name_on_connect", path, True),
            robots_given=mapping.get("robots") is not None or bool(roster),
        )

    def tls_json(self) -> dict[str, Any]:
        """``transport/link/tls``: one certificate for both directions, peers verified."""
        return {
            "root_ca_certificate": str(self.ca),
            "listen_certificate": str(self.cert),
            "listen_private_key": str(self.key),
            "connect_certificate": str(self.cert),
            "connect_private_key": str(self.key),
            "enable_mtls": True,
            "verify_name_on_connect": self.verify_name_on_connect,
            "close_link_on_expiration": True,
        }

    def zenoh_json(self) -> dict[str, str]:
        """The json5 values security inserts into a zenoh config."""
        return {
            "transport/link/tls": json.dumps(self.tls_json()),
            "access_control": json.dumps(access_control(self)),
        }


def access_control(sec: SecuritySettings) -> dict[str, Any]:
    """The fleet's rules, subjects and policies; anything they do not allow is denied."""
    root = f"adacov/{sec.fleet}"
    rules = [
        _rule("watch", WATCH, "ingress", [f"{root}/**"]),
        _rule("send", SEND, "egress", [f"{root}/**"]),
        _rule("command", ["put"], "ingress", [f"{root}/cmd", f"{root}/cmd/**"]),
        _rule("relay", ["put", "liveliness_token", "reply"], "ingress", [f"{root}/**"]),
    ]
    subjects: list[dict[str, Any]] = [
        {"id": "member", "link_protocols": list(SECURE_PROTOCOLS)},
        {"id": "operator", "cert_common_names": list(sec.operators)},
        {"id": "router", "cert_common_names": list(sec.routers)},
    ]
    policies = [
        {"id": "members watch", "rules": ["watch", "send"], "subjects": ["member"]},
        {"id": "operators command", "rules": ["command"], "subjects": ["operator"]},
        {"id": "routers relay", "rules": ["relay"], "subjects": ["router"]},
    ]
    for robot in sec.robots:
        rules.append(_rule(f"own {robot}", ["put"], "ingress", [f"{root}/state/{robot}"]))
        rules.append(
            _rule(f"alive {robot}", ["liveliness_token"], "ingress", [f"{root}/alive/{robot}"])
        )
        subjects.append({"id": f"robot {robot}", "cert_common_names": [robot]})
        policies.append(
            {"rules": [f"own {robot}", f"alive {robot}"], "subjects": [f"robot {robot}"]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rule_id: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    }


def _path(mapping: Mapping[str, Any], key: str, path: str, base_dir: Path | None) -> Path | None:
    value = mapping.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ConfigError(join(path, key), f"must be a file path, got {value!r}")
    p = Path(value).expanduser()
    return p if p.is_absolute() or base_dir is None else base_dir / p


def _names(
    mapping: Mapping[str, Any], key: str, path: str, default: tuple[str, ...]
) -> tuple[str, ...]:
    from adacov.runtime.messages import valid_id

    value = mapping.get(key)
    if value is None:
        return default
    if not isinstance(value, list) or not all(isinstance(v, str) and valid_id(v) for v in value):
        raise ConfigError(join(path, key), f"must be a list of ids [A-Za-z0-9_-], got {value!r}")
    return tuple(value)


def check_certificates(
    sec: SecuritySettings, cn: str | None = None, roles: Sequence[str] | None = None
) -> Any:
    """The node's identity (runtime.pki.Identity) once its files pass: CA, certificate (valid
    now, signed by the CA, CN ``cn`` and role (OU) in ``roles`` when given) and key. Raises
    pki.CertError naming the file: zenoh's own handshake failure would only show as a fleet
    that never forms, and zenoh's ACL sees the CN only, so the role is held to here."""
    from adacov.runtime.pki import CertError, check_identity

    who = check_identity(sec.ca, sec.cert, sec.key)
    if cn is not None and who.cn != cn:
        raise CertError(sec.cert, f"its CN is {who.cn!r}, not {cn!r}: the fleet would drop us")
    if roles is not None and who.role not in roles:
        wanted = " or ".join(roles)
        raise CertError(sec.cert, f"a certificate of role {who.role!r}, this needs {wanted}")
    _check_roster(sec, who)
    return who


def _check_roster(sec: SecuritySettings, who: Any) -> None:
    """zenoh's ACL grants rights by CN through the config's rosters: a certificate whose CN a
    roster names must hold that roster's role, or its holder would get rights its CA did not
    give it (an observer named like an operator)."""
    from adacov.runtime.pki import CertError

    rosters = [("operator", sec.operators), ("router", sec.routers)]
    rosters += [("robot", sec.robots)] if sec.robots_given else []
    for role, names in rosters:
        if who.cn in names and who.role != role:
            raise CertError(
                sec.cert,
                f"CN {who.cn!r} is a {role} in bus.security but the certificate's role is "
                f"{who.role!r}",
            )


def certificates_ok(settings: Any, robot_id: str) -> bool:
    """A daemon's start-up check of its ``bus.security`` files (runtime.zenoh_config.BusSettings):
    a bad one is printed naming the file (the caller exits 3); plain links are logged insecure."""
    import logging
    import sys

    from adacov.runtime.pki import CertError
    from adacov.runtime.zenoh_config import warn_if_insecure

    if settings.security is None:
        warn_if_insecure(settings, robot_id)
        return True
    try:
        who = check_certificates(settings.security, cn=robot_id, roles=("robot",))
    except CertError as exc:
        print(f"certificate unusable: {exc}", file=sys.stderr)
        return False
    logging.getLogger("adacov.bus").info(
        "%s: mutual TLS as %s (%s), expires %s", robot_id, who.cn, who.role, who.not_after
    )
    return True
