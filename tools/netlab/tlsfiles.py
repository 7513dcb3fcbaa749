"""A throw-away CA and one certificate for a lab run's tls/ and quic/ endpoints.

Made with the fleet's own PKI (runtime/pki.py). Every member of the lab shares the one
certificate (valid for the lab's addresses): enough to measure what TLS or QUIC does to a lossy
link, not an identity scheme (``adacov certs`` and bus.security do that).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

LAB_HOSTS = ("10.99.0.1", "10.99.0.2", "10.99.0.3", "127.0.0.1")


def lab_certs(directory: Path, hosts: tuple[str, ...] = LAB_HOSTS) -> dict[str, str]:
    """Write ca.pem, lab.pem, lab.key under ``directory`` (once); returns their paths."""
    from adacov.runtime import pki  # needs cryptography

    names = {"ca": "ca.pem", "cert": "lab.pem", "key": "lab.key"}
    paths = {n: directory / f for n, f in names.items()}
    if not all(p.exists() for p in paths.values()):
        ca_key, ca_cert = pki.make_ca("netlab", days=1.0)
        key, cert = pki.issue(ca_key, ca_cert, "netlab", "robot", hosts=hosts, days=1.0)
        pki.write_pair(directory, "ca", ca_key, ca_cert)
        pki.write_pair(directory, "lab", key, cert)
    return {n: str(p) for n, p in paths.items()}


def tls_section(directory: Path) -> dict[str, Any]:
    """The zenoh config part for mutual TLS with the lab's certificate (tls/ and quic/ links)."""
    p = lab_certs(directory)
    tls = {
        "root_ca_certificate": p["ca"],
        "listen_private_key": p["key"],
        "listen_certificate": p["cert"],
        "connect_private_key": p["key"],
        "connect_certificate": p["cert"],
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }
    return {"transport": {"link": {"tls": tls}}}
