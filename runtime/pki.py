"""The fleet's X.509 certificates (``cryptography``): a CA per fleet, one key and cert per member.

A member's certificate has CN = its id (what zenoh's ``access_control`` matches on), OU = its role
(robot, operator, observer, router), O = the fleet, and SANs for the hosts it is reached at.
``check_identity`` is what a daemon runs before it opens zenoh: every failure names the file.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROLES = ("robot", "operator", "observer", "router")
#: hosts every certificate is valid for, so zenoh's verify_name_on_connect passes on one machine
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")
PrivateKey = ec.EllipticCurvePrivateKey


class CertError(ValueError):
    """A certificate or key file that cannot be used; the message starts with the file."""

    def __init__(self, path: Path | str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = Path(path)


@dataclass(frozen=True)
class Identity:
    """Who a certificate names: common name, role, fleet and when it expires."""

    cn: str
    role: str
    fleet: str
    not_before: dt.datetime
    not_after: dt.datetime


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _name(cn: str, fleet: str, role: str | None) -> x509.Name:
    attrs = [x509.NameAttribute(NameOID.ORGANIZATION_NAME, fleet)]
    if role is not None:
        attrs.append(x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role))
    return x509.Name([*attrs, x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(hosts: tuple[str, ...]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys(hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def make_ca(
    fleet: str, *, days: float = 3650.0, now: dt.datetime | None = None
) -> tuple[PrivateKey, x509.Certificate]:
    """A self-signed CA that may sign leaves only (path length 0)."""
    key = ec.generate_private_key(ec.SECP256R1())
    start = now or _now()
    name = _name(f"adacov {fleet} CA", fleet, None)
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start - dt.timedelta(minutes=5))  # a robot clock a little behind
        .not_valid_after(start + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_usage(ca=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
    )
    return key, builder.sign(key, hashes.SHA256())


def _usage(*, ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=not ca,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )


def issue(
    ca_key: PrivateKey,
    ca_cert: x509.Certificate,
    cn: str,
    role: str,
    *,
    hosts: tuple[str, ...] = (),
    days: float = 365.0,
    now: dt.datetime | None = None,
) -> tuple[PrivateKey, x509.Certificate]:
    """A key and a certificate for ``cn`` in ``role``, valid as TLS client and server (a zenoh
    peer is both) for ``hosts`` plus localhost."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    key = ec.generate_private_key(ec.SECP256R1())
    start = now or _now()
    fleet = _attr(ca_cert.subject, NameOID.ORGANIZATION_NAME)
    eku = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
    ca_ski = ca_cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(cn, fleet, role))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start - dt.timedelta(minutes=5))
        .not_valid_after(start + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_usage(ca=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(eku), critical=False)
        .add_extension(_san((*hosts, *DEFAULT_HOSTS)), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski), False
        )
    )
    return key, builder.sign(ca_key, hashes.SHA256())


def write_pair(folder: Path, name: str, key: PrivateKey, cert: x509.Certificate) -> Path:
    """``folder/name.pem`` and ``folder/name.key`` (mode 0600); returns the certificate's path."""
    folder.mkdir(parents=True, exist_ok=True)
    key_path = folder / f"{name}.key"
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    cert_path = folder / f"{name}.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path


def _attr(name: x509.Name, oid: x509.ObjectIdentifier) -> str:
    found = name.get_attributes_for_oid(oid)
    return str(found[0].value) if found else ""


def identity(cert: x509.Certificate) -> Identity:
    subject = cert.subject
    return Identity(
        cn=_attr(subject, NameOID.COMMON_NAME),
        role=_attr(subject, NameOID.ORGANIZATIONAL_UNIT_NAME) or "ca",
        fleet=_attr(subject, NameOID.ORGANIZATION_NAME),
        not_before=cert.not_valid_before_utc,
        not_after=cert.not_valid_after_utc,
    )


def members_by_role(folder: Path) -> dict[str, tuple[str, ...]]:
    """role -> the CNs of the certificates in ``folder`` that its ``ca.pem`` signed (the layout
    ``adacov certs`` writes); files that cannot be read or that another CA signed are left out."""
    ca = load_cert(folder / "ca.pem")
    found: dict[str, list[str]] = {}
    for pem in sorted(folder.glob("*.pem")):
        try:
            cert = load_cert(pem)
            cert.verify_directly_issued_by(ca)
        except (CertError, ValueError, TypeError, InvalidSignature):
            continue
        who = identity(cert)
        if who.role != "ca":
            found.setdefault(who.role, []).append(who.cn)
    return {role: tuple(cns) for role, cns in found.items()}


def load_cert(path: Path) -> x509.Certificate:
    data = _read(path, "certificate")
    try:
        return x509.load_pem_x509_certificate(data)
    except ValueError as exc:
        raise CertError(path, f"not a PEM certificate ({exc})") from exc


def load_key(path: Path) -> PrivateKey:
    data = _read(path, "private key")
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        raise CertError(path, f"not an unencrypted PEM private key ({exc})") from exc
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise CertError(path, "not an EC private key (adacov certs makes P-256 keys)")
    return key


def _read(path: Path, what: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise CertError(path, f"{what} file missing") from None
    except OSError as exc:
        raise CertError(path, f"cannot read the {what}: {exc.strerror}") from None


def check_valid_now(cert: x509.Certificate, path: Path, now: dt.datetime) -> None:
    if now < cert.not_valid_before_utc:
        raise CertError(path, f"not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC")
    if now > cert.not_valid_after_utc:
        raise CertError(path, f"expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC")


def check_identity(
    ca_path: Path, cert_path: Path, key_path: Path, *, now: dt.datetime | None = None
) -> Identity:
    """The identity of ``cert_path`` once it is valid now, signed by the CA and matches the key;
    else a CertError naming the file at fault."""
    at = now or _now()
    ca = load_cert(ca_path)
    check_valid_now(ca, ca_path, at)
    cert = load_cert(cert_path)
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        raise CertError(cert_path, f"not signed by the CA in {ca_path}") from None
    check_valid_now(cert, cert_path, at)
    key = load_key(key_path)
    if key.public_key() != cert.public_key():
        raise CertError(key_path, f"this key does not belong to {cert_path}")
    return identity(cert)
