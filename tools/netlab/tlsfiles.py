"""A throw-away CA and one certificate for a lab run's tls/ and quic/ endpoints (``cryptography``).

Every member of the lab shares the certificate (valid for the lab's addresses): enough to measure
what TLS or QUIC does to a lossy link, not an identity scheme (the fleet's own PKI does that).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

LAB_HOSTS = ("10.99.0.1", "10.99.0.2", "10.99.0.3", "127.0.0.1")


def _cert(subject: str, issuer: str, key: Any, signer: Any, hosts: tuple[str, ...]) -> Any:
    now = dt.datetime.now(dt.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
        .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer)]))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=not hosts, path_length=None), critical=True)
    )
    if hosts:
        sans = [x509.IPAddress(ipaddress.ip_address(h)) for h in hosts]
        builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
    return builder.sign(signer, hashes.SHA256())


def _pem(path: Path, data: bytes) -> str:
    path.write_bytes(data)
    path.chmod(0o600)
    return str(path)


def lab_certs(directory: Path, hosts: tuple[str, ...] = LAB_HOSTS) -> dict[str, str]:
    """Write ca.pem, lab.pem, lab.key under ``directory`` (once); returns their paths."""
    paths = {
        n: directory / f for n, f in (("ca", "ca.pem"), ("cert", "lab.pem"), ("key", "lab.key"))
    }
    if all(p.exists() for p in paths.values()):
        return {n: str(p) for n, p in paths.items()}
    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca = _cert("netlab CA", "netlab CA", ca_key, ca_key, ())
    cert = _cert("netlab", "netlab CA", key, ca_key, hosts)
    pem = serialization.Encoding.PEM
    key_pem = key.private_bytes(
        pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return {
        "ca": _pem(paths["ca"], ca.public_bytes(pem)),
        "cert": _pem(paths["cert"], cert.public_bytes(pem)),
        "key": _pem(paths["key"], key_pem),
    }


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
