"""What the operator tools (monitor, fleet, record) share: bus arguments, the fleet and its config.

A tool joins the fleet as a zenoh peer that connects to the given endpoints (``--connect``), or to
the endpoints of the robot or fleet YAML given with ``--config``; gossip meshes it with the rest.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_FLEET = "lab"


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fleet", help=f"fleet name (default: from --config, else {DEFAULT_FLEET})"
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
        help="a robot or fleet config: fleet name, endpoints, coverage region/basis, robot list",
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

    def bus_settings(self) -> Any:
        from adacov.runtime.zenoh_bus import BusSettings

        return BusSettings(
            mode="peer", listen=self.listen, connect=self.connect, zenoh_config=self.zenoh_config
        )

    def coverage_params(self) -> Any:
        """CoverageParams from the config's ``coverage`` section, or None without one."""
        if self.coverage is None:
            return None
        from adacov.runtime.coverage.params import CoverageParams

        return CoverageParams.from_config(self.coverage, path="coverage")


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
    return OpsConfig(
        fleet=args.fleet or _fleet_name(raw) or DEFAULT_FLEET,
        connect=tuple(args.connect or cfg_eps or [DEFAULT_ENDPOINT]),
        listen=tuple(args.listen),
        coverage=coverage if isinstance(coverage, Mapping) else None,
        truth=truth if isinstance(truth, Mapping) else None,
        roster=_roster(raw),
        zenoh_config=_zenoh_file(getattr(args, "zenoh_config", None)),
        raw=raw,
    )


def _zenoh_file(name: str | None) -> Path | None:
    if name is None:
        return None
    from adacov.runtime.config import ConfigError
    from adacov.runtime.zenoh_bus import BusSettings, check_zenoh_config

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


def open_bus(cfg: OpsConfig) -> Any:
    """An opened ZenohBus for ``cfg`` (the caller closes it, e.g. ``with open_bus(cfg) as bus``)."""
    from adacov.runtime.zenoh_bus import ZenohBus

    bus = ZenohBus(cfg.bus_settings())
    bus.open()
    return bus
