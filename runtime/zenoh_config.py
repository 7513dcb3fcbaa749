"""The ``bus:`` section of a robot config and the zenoh config built from it (docs/protocol.md).

``BusSettings`` validates the section (endpoints, lease, payload limits, security); ``make_config``
builds the ``zenoh.Config``: the json5 file if any, then the section's values on top, with no
default plain listener and, with ``bus.security``, only ``tls/`` endpoints.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adacov.runtime.bus_security import SECURE_PROTOCOLS, SecuritySettings
from adacov.runtime.config import (
    CONFIG_DIR,
    ConfigError,
    check_keys,
    integer,
    join,
    number,
    section,
    string,
)
from adacov.runtime.validation import DEFAULT_MAX_PAYLOAD_BYTES, DEFAULT_SEQ_WINDOW

BUS_KEYS = (
    "mode",
    "listen",
    "connect",
    "zenoh_config",
    "lease_ms",
    "multicast_scouting",
    "security",
    "isolated_after_s",
    "max_payload_bytes",
    "seq_window",
    "stamp_interval_ms",
)
#: a received state is stamped within this long after its arrival (runtime.zenoh_slots)
DEFAULT_STAMP_INTERVAL_MS = 20
#: a lease longer than 10 minutes would keep a dead robot's token alive that long
MAX_LEASE_MS = 600_000
MAX_ZENOH_CONFIG_BYTES = 1 << 20
_RUST_WHERE = re.compile(r"\s+at \S+\.rs:\d+\.?")
log = logging.getLogger("adacov.bus")
#: zenoh's own limit (transport/link/rx/max_message_size) is the payload limit plus this much
#: for the key, encoding and message headers: a larger message is never reassembled at all
ZENOH_HEADER_BYTES = 4096
ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
#: of two listening peers that learn of each other by gossip only the one with the greater zenoh
#: id dials (zenoh's rule, so a pair gets one link, not two; docs/protocol.md, "Session
#: configuration")
GOSSIP_STRATEGY = {"peer": {"to_peer": "greater-zid", "to_router": "always"}}


def robot_zid(fleet: str, robot: str, listen: tuple[str, ...]) -> str:
    """A robot's zenoh id, the same on every start: derived from its fleet, its id and its listen
    endpoints (two daemons of one robot id on other endpoints, as tests run them, differ), so a
    fleet file can have each pair dialled by the greater id, as gossip dials it."""
    text = "\n".join(("adacov", fleet, robot, *listen))
    digest = hashlib.sha256(text.encode()).hexdigest()[:32]
    return digest if digest[0] != "0" else "1" + digest[1:]  # zenoh refuses leading zeros


def zid_order(zid: str) -> bytes:
    """The key zenoh orders ids by ("greater-zid"): the id's 16 bytes least significant first,
    compared as bytes (measured: tests/integration/test_zenoh_facts.py)."""
    return bytes.fromhex(zid.rjust(32, "0"))[::-1]


@dataclass(frozen=True)
class BusSettings:
    """The validated ``bus:`` section of a robot config."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    lease_ms: int = 10000
    multicast_scouting: bool = False
    security: SecuritySettings | None = None  # None: plain links, anyone on the network joins
    max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES  # larger received payloads: dropped
    seq_window: int = DEFAULT_SEQ_WINDOW  # a seq jump beyond it is not adopted on its own
    #: how often received states are taken from zenoh's rings and stamped (0: at each drain)
    stamp_interval_ms: int = DEFAULT_STAMP_INTERVAL_MS
    isolated_after_s: float = 10.0  # no peer this long while the config names some: reported
    zid: str | None = None  # the zenoh id; None: a random one (tools). A daemon's: robot_zid

    @classmethod
    def from_config(
        cls,
        mapping: Mapping[str, Any],
        path: str = "bus",
        base_dir: Path | None = None,
        *,
        fleet: str | None = None,
        identity: str = "",
        roster: tuple[str, ...] = (),
    ) -> BusSettings:
        """``zenoh_config`` may be absolute, relative to ``base_dir`` (the YAML file's folder)
        or a name in the project's configs/zenoh/. With ``fleet`` given ``security`` is required
        (``insecure: true`` to ask for plain links); ``identity`` names this node's certificate."""
        check_keys(mapping, BUS_KEYS, path)
        mode = string(mapping, "mode", path, "peer", choices=("peer", "client", "router"))
        listen = _endpoints(mapping.get("listen"), join(path, "listen"))
        connect = _endpoints(mapping.get("connect"), join(path, "connect"))
        if mode == "client" and not connect:
            raise ConfigError(join(path, "connect"), "a client needs at least one endpoint")
        zc = mapping.get("zenoh_config")
        zpath = None
        if zc is not None:
            if not isinstance(zc, str):
                raise ConfigError(join(path, "zenoh_config"), f"must be a path, got {zc!r}")
            candidates = [Path(zc)] if Path(zc).is_absolute() else []
            candidates += [] if base_dir is None else [base_dir / zc]
            candidates += [CONFIG_DIR / "zenoh" / zc]
            zpath = next((c for c in candidates if c.is_file()), candidates[0])
            if not zpath.is_file():
                raise ConfigError(join(path, "zenoh_config"), f"no such file: {zpath}")
        lease_ms = integer(mapping, "lease_ms", path, 10000, lo=100, hi=MAX_LEASE_MS)
        scouting = mapping.get("multicast_scouting", False)
        if not isinstance(scouting, bool):
            raise ConfigError(join(path, "multicast_scouting"), "must be true or false")
        security = _security(mapping, path, base_dir, fleet, identity, roster)
        max_payload = _bounded(mapping, "max_payload_bytes", path, DEFAULT_MAX_PAYLOAD_BYTES, 1024)
        window = _bounded(mapping, "seq_window", path, DEFAULT_SEQ_WINDOW, 1)
        settings = cls(
            mode,
            listen,
            connect,
            zpath,
            lease_ms,
            scouting,
            security,
            max_payload_bytes=max_payload,
            seq_window=window,
            stamp_interval_ms=integer(
                mapping, "stamp_interval_ms", path, DEFAULT_STAMP_INTERVAL_MS, lo=0, hi=1000
            ),
            isolated_after_s=number(
                mapping, "isolated_after_s", path, 10.0, lo=0.0, hi=3600.0, strict_lo=True
            ),
            zid=robot_zid(fleet, identity, listen) if fleet and identity else None,
        )
        # builds the zenoh config: a broken file, or a plain endpoint with security on, fails here
        check_zenoh_config(settings, join(path, "zenoh_config") if zpath else path)
        return settings

    def zenoh_config_json(self) -> dict[str, str]:
        """The json5 values this section inserts into the zenoh config (they override the file)."""
        out = {
            "mode": json.dumps(self.mode),
            "scouting/multicast/enabled": json.dumps(self.multicast_scouting),
            "transport/link/tx/lease": str(self.lease_ms),
            "transport/link/rx/max_message_size": str(self.max_payload_bytes + ZENOH_HEADER_BYTES),
            # zenoh 1.10 negotiates shared memory between sessions of one host, and a message
            # that comes that way is not held to max_message_size (a 12 MB one got through
            # whole); states are ~2 kB, so nothing is lost without it (docs/protocol.md)
            "transport/shared_memory/enabled": "false",
        }
        if self.zid is not None:
            out["id"] = json.dumps(self.zid)
        if self.listen:
            out["listen/endpoints"] = json.dumps(list(self.listen))
        if self.connect:
            out["connect/endpoints"] = json.dumps(list(self.connect))
        if self.security is not None:
            out |= self.security.zenoh_json()
        return out


def zenoh_error_text(exc: BaseException) -> str:
    """A zenoh error on one line, without the Rust source location it ends with."""
    return " ".join(_RUST_WHERE.sub("", str(exc)).split())


def check_zenoh_config(settings: BusSettings, where: str) -> None:
    """Build the zenoh config now (json5 file and this section on top), so a file that is not a
    zenoh json5 config (``/etc/passwd``, a broken one) is a config error at check time."""
    import zenoh

    zc = settings.zenoh_config
    if zc is not None and zc.stat().st_size > MAX_ZENOH_CONFIG_BYTES:
        raise ConfigError(where, f"{zc}: larger than {MAX_ZENOH_CONFIG_BYTES} bytes")
    try:
        make_config(settings)
    except zenoh.ZError as exc:
        raise ConfigError(where, f"not a valid zenoh config: {zenoh_error_text(exc)}") from exc


def _endpoint_port(ep: str) -> int | None:
    """The port of ``proto/host:port`` (None when the address has none, e.g. a unix socket)."""
    addr = ep.partition("/")[2].partition("#")[0].partition("?")[0]
    host, sep, port = addr.rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return int(port)


def _security(
    mapping: Mapping[str, Any],
    path: str,
    base_dir: Path | None,
    fleet: str | None,
    identity: str,
    roster: tuple[str, ...],
) -> SecuritySettings | None:
    where = join(path, "security")
    if mapping.get("security") is None:
        if fleet is None:
            return None
        raise ConfigError(
            where,
            "missing: the fleet's certificates (dir: a folder made by `adacov certs`) or "
            "insecure: true to run plain TCP that anyone on the network can join",
        )
    return SecuritySettings.from_config(
        section(mapping, "security", path),
        where,
        fleet=fleet or "",
        identity=identity,
        roster=roster,
        base_dir=base_dir,
    )


def _bounded(mapping: Mapping[str, Any], key: str, path: str, default: int, lo: int) -> int:
    """An integer in [lo, 2^26]: receive limits beyond 64 MiB would not limit anything."""
    value = integer(mapping, key, path, default, lo=lo)
    if value > 2**26:
        raise ConfigError(join(path, key), f"must be <= {2**26}, got {value}")
    return value


def _endpoints(value: Any, path: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list):
        raise ConfigError(path, "must be a list of endpoints like 'tcp/127.0.0.1:7447'")
    for i, ep in enumerate(value):
        proto, _, addr = str(ep).partition("/")
        if not isinstance(ep, str) or proto not in ENDPOINT_PROTOCOLS or not addr:
            raise ConfigError(join(path, i), f"not an endpoint (e.g. 'tcp/127.0.0.1:7447'): {ep!r}")
        port = _endpoint_port(ep)
        if proto != "unixsock-stream" and (port is None or not 0 <= port <= 65535):
            raise ConfigError(join(path, i), f"needs a port in [0, 65535] (host:port): {ep!r}")
    return tuple(value)


def make_config(settings: BusSettings) -> Any:
    """A ``zenoh.Config``: the json5 file if any, then the section's values on top.

    Without a listen endpoint none is opened (zenoh's default would be a plain ``tcp/[::]:0``
    that peers learn by gossip). Raises ConfigError for a plain endpoint with security on."""
    import zenoh

    if settings.zenoh_config is not None:
        cfg = zenoh.Config.from_file(str(settings.zenoh_config))
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("listen/endpoints", "[]")
    for key, value in settings.zenoh_config_json().items():
        cfg.insert_json5(key, value)
    _check_protocols(cfg, settings.security is not None)
    if configured_endpoints(cfg, "listen"):
        # only a session others can dial leaves the dialling to the greater id; one without a
        # listener (a tool, a robot without one) must dial whoever gossip names
        cfg.insert_json5("scouting/gossip/autoconnect_strategy", json.dumps(GOSSIP_STRATEGY))
    return cfg


def configured_endpoints(cfg: Any, which: str) -> list[str]:
    """``listen`` or ``connect`` endpoints of a zenoh config (a per-mode mapping flattened)."""
    value = json.loads(cfg.get_json(f"{which}/endpoints"))
    if isinstance(value, dict):
        mode = json.loads(cfg.get_json("mode")) or "peer"
        value = value.get(mode, [])
    return [str(v) for v in value or []]


def _check_protocols(cfg: Any, secure: bool) -> None:
    for which in ("listen", "connect"):
        for i, ep in enumerate(configured_endpoints(cfg, which)):
            proto = ep.partition("/")[0]
            if secure and proto not in SECURE_PROTOCOLS:
                raise ConfigError(
                    f"bus.{which}[{i}]",
                    f"{ep!r} is not TLS with bus.security on (use tls/{ep.partition('/')[2]})",
                )
            if not secure and proto in SECURE_PROTOCOLS and not _file_has_tls(cfg):
                raise ConfigError(f"bus.{which}[{i}]", f"{ep!r} needs bus.security (certificates)")


def _file_has_tls(cfg: Any) -> bool:
    """A hand-written zenoh file may bring its own TLS files (no access control from us)."""
    return json.loads(cfg.get_json("transport/link/tls/root_ca_certificate")) is not None


def warn_if_insecure(settings: BusSettings, who: str) -> None:
    """The start-up line that says a session takes anyone who can reach it."""
    if settings.security is None:
        log.warning(
            "%s: INSECURE bus: plain links, no certificates, no access control (anyone who "
            "can reach the endpoints can publish states and commands)",
            who,
        )
