"""What the operator tools (monitor, fleet, record) share: bus arguments, the fleet and its config.

A tool joins the fleet as a zenoh peer that connects to the given endpoints (``--connect``), or to
the endpoints of the robot or fleet YAML given with ``--config``; gossip meshes it with the rest.
It never listens unless ``--listen`` says so. With the config's ``bus.security`` (or ``--certs``)
it joins over mutual TLS as ``--identity`` (``DIR/NAME.pem``), under the fleet's access control.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_FLEET = "lab"


def add_bus_arguments(parser: argparse.ArgumentParser, identity: str = "observer") -> None:
    """``identity``: the certificate this tool presents by default (observers only watch)."""
    parser.add_argument(
        "--fleet",
        help=f"fleet name (default: from --config, else the CA's fleet over TLS, else the one "
        f"fleet on the bus, else {DEFAULT_FLEET})",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="EP",
        default=[],
        help=f"zenoh endpoint to connect to, repeatable (default: from --config, else "
        f"{DEFAULT_ENDPOINT})",
    )
    parser.add_argument(
        "--listen", action="append", metavar="EP", default=[], help="zenoh endpoint to listen on"
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="JSON5",
        help="a zenoh config file for this tool's session (TLS, access control); the endpoints "
        "above override its own",
    )
    parser.add_argument(
        "--config",
        metavar="YAML",
        help="a robot or fleet config: fleet name, endpoints, coverage region/basis, robot list, "
        "bus.security",
    )
    parser.add_argument(
        "--certs",
        metavar="DIR",
        help="the fleet's certificate folder (adacov certs): join over mutual TLS (default: the "
        "config's bus.security.dir); robots, operators and routers the config does not list "
        "are read from the certificates in it",
    )
    parser.add_argument(
        "--identity",
        default=identity,
        metavar="NAME",
        help=f"certificate to present, DIR/NAME.pem and DIR/NAME.key (default {identity})",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="plain links even if the config has bus.security (anyone can listen in)",
    )


@dataclass
class OpsConfig:
    """The parts of a robot or fleet YAML an operator tool uses (all optional)."""

    fleet: str = DEFAULT_FLEET
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    coverage: Mapping[str, Any] | None = None
    truth: Mapping[str, Any] | None = None
    roster: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    raw: Mapping[str, Any] = field(default_factory=dict)
    security: Any = None  # runtime.bus_security.SecuritySettings, None for plain links
    fleet_given: bool = True  # False: no --fleet and no config fleet (discover_fleet may pick)

    def bus_settings(self) -> Any:
        from adacov.runtime.zenoh_config import BusSettings, make_config

        settings = BusSettings(
            mode="peer",
            listen=self.listen,
            connect=self.connect,
            zenoh_config=self.zenoh_config,
            security=self.security,
        )
        make_config(settings)  # a plain endpoint with security on is a config error here
        return settings

    def coverage_params(self) -> Any:
        """CoverageParams from the config's ``coverage`` section, or None without one."""
        if self.coverage is None:
            return None
        from adacov.runtime.coverage_config import parse_coverage

        return parse_coverage(self.coverage, path="coverage")


def _reachable(endpoint: str) -> str:
    """A listen endpoint on every interface is reached through the loopback from this host."""
    return endpoint.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


def _roster(raw: Mapping[str, Any]) -> tuple[str, ...]:
    """The robots a fleet file lists (``robots: {id: overrides}``); a robot file lists none."""
    robots = raw.get("robots")
    if isinstance(robots, Mapping):
        return tuple(str(r) for r in robots)
    if isinstance(robots, list):
        ids = [r.get("id") if isinstance(r, Mapping) else r for r in robots]
        return tuple(str(r) for r in ids if r is not None)
    return ()


def _fleet_name(raw: Mapping[str, Any]) -> str | None:
    fleet = raw.get("fleet")
    if isinstance(fleet, Mapping):
        fleet = fleet.get("name")
    return fleet if isinstance(fleet, str) else None


def load_ops_config(args: argparse.Namespace) -> OpsConfig:
    """Command line over config file over defaults. Raises ConfigError for an unreadable file."""
    from adacov.runtime.config import load_yaml

    raw: Mapping[str, Any] = load_yaml(Path(args.config)) if args.config else {}
    cfg_eps = _config_endpoints(raw)
    coverage = raw.get("coverage")
    truth = raw.get("truth")
    security = _security(args, raw)
    named = args.fleet or _fleet_name(raw)
    return OpsConfig(
        # over TLS the fleet is the CA's (its certificate's O) unless named
        fleet=named or (security.fleet if security else DEFAULT_FLEET),
        connect=tuple(args.connect or cfg_eps or [DEFAULT_ENDPOINT]),
        listen=tuple(args.listen),
        coverage=coverage if isinstance(coverage, Mapping) else None,
        truth=truth if isinstance(truth, Mapping) else None,
        roster=_roster(raw),
        zenoh_config=_zenoh_file(getattr(args, "zenoh_config", None)),
        raw=raw,
        security=security,
        fleet_given=bool(named or security),
    )


def _security(args: argparse.Namespace, raw: Mapping[str, Any]) -> Any:
    """The tool's SecuritySettings: the config's ``bus.security`` shared part, ``--certs`` as
    its folder, ``--identity`` as the certificate; None with ``--insecure`` or neither given."""
    from adacov.runtime.bus_security import SecuritySettings
    from adacov.runtime.config import ConfigError

    bus = raw.get("bus") if isinstance(raw.get("bus"), Mapping) else {}
    section = bus.get("security") if isinstance(bus, Mapping) else None
    certs = getattr(args, "certs", None)
    if getattr(args, "insecure", False) or (section is None and certs is None):
        return None
    if section is not None and not isinstance(section, Mapping):
        raise ConfigError("bus.security", "must be a mapping")
    mapping = {k: v for k, v in (section or {}).items() if k not in ("cert", "key")}
    if certs is not None:
        mapping = {**mapping, "dir": str(Path(certs).resolve()), "insecure": False}
    base = Path(args.config).parent if args.config else None
    named = args.fleet or _fleet_name(raw)
    sec = SecuritySettings.from_config(
        mapping,
        "bus.security",
        fleet=named or DEFAULT_FLEET,
        identity=args.identity,
        roster=_roster(raw),
        base_dir=base,
    )
    return None if sec is None else _from_folder(sec, mapping, bool(named))


def _from_folder(sec: Any, mapping: Mapping[str, Any], fleet_named: bool) -> Any:
    """What the config does not give, from the CA folder: the fleet (the CA certificate's O)
    and the rosters (an operator's ``adacov certs`` folder holds every member's certificate).
    The tool's own access control admits robot X's state and token only when X is listed, for
    the fleet it is built for, so without them a tool would see no robot."""
    import dataclasses
    import logging

    from adacov.runtime.pki import CertError, identity, load_cert, members_by_role

    try:
        found = members_by_role(sec.ca.parent)
        ca_fleet = identity(load_cert(sec.ca)).fleet
    except CertError:
        found, ca_fleet = {}, ""  # the CA itself is checked, and reported, when the bus opens
    changes: dict[str, Any] = {}
    if not fleet_named and ca_fleet:
        changes["fleet"] = ca_fleet
    if not sec.robots_given and found.get("robot"):
        changes |= {"robots": found["robot"], "robots_given": True}
    for key, role in (("operators", "operator"), ("routers", "router")):
        if key not in mapping and found.get(role):
            changes[key] = tuple(dict.fromkeys((*getattr(sec, key), *found[role])))
    sec = dataclasses.replace(sec, **changes)
    if not sec.robots_given:
        logging.getLogger("adacov.bus").warning(
            "bus.security: no robot listed (no fleet file, no robot certificate in %s): "
            "no robot's state will be let in; give --config FLEET.yaml",
            sec.ca.parent,
        )
    return sec


def _zenoh_file(name: str | None) -> Path | None:
    if name is None:
        return None
    from adacov.runtime.config import ConfigError
    from adacov.runtime.zenoh_config import BusSettings, check_zenoh_config

    path = Path(name)
    if not path.is_file():
        raise ConfigError("--zenoh-config", f"no such file: {path}")
    check_zenoh_config(BusSettings(zenoh_config=path), "--zenoh-config")
    return path


def _config_endpoints(raw: Mapping[str, Any]) -> list[str]:
    """The endpoints a config's robots listen on or connect to (a fleet file's overrides too)."""
    sections = [raw.get("bus")]
    robots = raw.get("robots")
    if isinstance(robots, Mapping):
        sections += [r.get("bus") for r in robots.values() if isinstance(r, Mapping)]
    out: list[str] = []
    for bus in sections:
        if isinstance(bus, Mapping):
            out += _as_list(bus.get("connect")) + [
                _reachable(e) for e in _as_list(bus.get("listen"))
            ]
    return list(dict.fromkeys(out))


def _as_list(value: Any) -> list[str]:
    if value is None:
        return []
    return [value] if isinstance(value, str) else [str(v) for v in value]


def open_bus(cfg: OpsConfig, roles: Sequence[str] | None = None) -> Any:
    """An opened ZenohBus for ``cfg`` (the caller closes it, e.g. ``with open_bus(cfg) as bus``);
    with security on, the tool's certificate must be of one of ``roles`` (any when None)."""
    from adacov.runtime.zenoh_bus import ZenohBus
    from adacov.runtime.zenoh_config import warn_if_insecure

    settings = cfg.bus_settings()
    warn_if_insecure(settings, "this tool")
    if settings.security is not None:
        check_tool_certificates(settings.security, roles)
    bus = ZenohBus(settings)
    bus.open()
    return bus


#: how long discovery listens for liveliness tokens: all of them, once the first is in
DISCOVER_TIMEOUT_S, DISCOVER_SETTLE_S = 2.0, 0.3


def discover_fleet(
    bus: Any, default: str, clock: Callable[[], float] = time.monotonic
) -> tuple[str, list[str]]:
    """(the fleet to watch, every fleet seen): the one fleet whose daemons hold liveliness
    tokens ``adacov/<fleet>/alive/<robot>`` on ``bus``, else ``default``. Several fleets are a
    ConfigError naming them (the operator picks one with --fleet)."""
    from adacov.runtime.config import ConfigError
    from adacov.runtime.messages import valid_id

    seen: dict[str, float] = {}
    lock = threading.Lock()

    def on_token(key: str, alive: bool) -> None:
        parts = key.split("/")
        if alive and len(parts) == 4 and valid_id(parts[1]):
            with lock:
                seen.setdefault(parts[1], clock())

    handle = bus.watch_liveliness("adacov/*/alive/*", on_token)
    try:
        _wait_for_tokens(seen, lock, clock)
    finally:
        handle.undeclare()
    fleets = sorted(seen)
    if len(fleets) > 1:
        raise ConfigError("--fleet", f"several fleets on the bus ({', '.join(fleets)}): pick one")
    return (fleets[0] if fleets else default), fleets


def _wait_for_tokens(seen: dict[str, float], lock: threading.Lock, clock: Any) -> None:
    """Until DISCOVER_SETTLE_S after the first token (the rest arrive with it), at most
    DISCOVER_TIMEOUT_S when none comes."""
    start = clock()
    while True:
        with lock:
            first = min(seen.values(), default=None)
        now = clock()
        if first is not None and now - first >= DISCOVER_SETTLE_S:
            return
        if now - start >= DISCOVER_TIMEOUT_S:
            return
        time.sleep(0.02)


def choose_fleet(cfg: OpsConfig, bus: Any) -> str:
    """``cfg.fleet`` as given, or the one fleet found on the bus (see ``discover_fleet``)."""
    if cfg.fleet_given:
        return cfg.fleet
    from adacov.runtime.config import parse_or_exit

    fleet, _ = parse_or_exit(lambda: discover_fleet(bus, cfg.fleet))
    return fleet


def check_tool_certificates(security: Any, roles: Sequence[str] | None = None) -> None:
    """A tool's bad certificate (or one of a role not in ``roles``) is a one-line error naming
    the file, exit 3."""
    import sys

    from adacov.runtime.bus_security import check_certificates
    from adacov.runtime.pki import CertError

    try:
        check_certificates(security, roles=roles)
    except CertError as exc:
        print(f"certificate unusable: {exc}", file=sys.stderr)
        raise SystemExit(3) from exc
