"""``adacov certs``: a fleet's certificate authority in one folder (X.509 in runtime/pki.py).

``init`` writes ``ca.pem``/``ca.key``; ``robot``, ``operator``, ``observer`` and ``router`` write
``NAME.pem``/``NAME.key`` signed by it; ``check`` lists what is there and when it expires (exit 1
when something is expired, foreign or missing its key). A name keeps one role: zenoh's ACL
matches the CN only, so issuing a name under another role needs --force.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path
from typing import Any

DEFAULT_DIR = Path("certs")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    init = sub.add_parser("init", help="a new fleet CA (ca.pem, ca.key) in --out")
    init.add_argument("--fleet", required=True, help="fleet name (the certificates' O)")
    init.add_argument("--out", type=Path, default=DEFAULT_DIR, help="folder (default certs/)")
    init.add_argument("--days", type=float, default=3650.0, help="validity (default 3650)")
    init.add_argument("--force", action="store_true", help="replace an existing CA")
    for role in ("robot", "operator", "observer", "router"):
        p = sub.add_parser(role, help=f"a key and certificate for a {role}, signed by the CA")
        p.add_argument("name", help=f"the {role}'s id (the certificate's CN)")
        p.add_argument(
            "--out",
            "--dir",
            dest="out",
            type=Path,
            default=DEFAULT_DIR,
            help="the CA's folder: ca.pem, ca.key in, NAME.pem, NAME.key out (default certs/)",
        )
        p.add_argument("--days", type=float, default=365.0, help="validity (default 365)")
        p.add_argument(
            "--force",
            action="store_true",
            help="replace NAME's certificate even if it holds another role",
        )
        p.add_argument(
            "--host",
            action="append",
            default=[],
            help="a host name or IP it is reached at (SAN), repeatable; localhost, 127.0.0.1 "
            "and ::1 are always in",
        )
    check = sub.add_parser("check", help="list the certificates in DIR and when they expire")
    check.add_argument("dir", type=Path, nargs="?", default=DEFAULT_DIR)


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.pki import CertError

    try:
        if args.action == "init":
            return _init(args)
        if args.action == "check":
            return _check(args.dir)
        return _member(args)
    except CertError as exc:
        print(f"certs: {exc}", file=sys.stderr)
        return 1


def _init(args: argparse.Namespace) -> int:
    from adacov.runtime.messages import valid_id
    from adacov.runtime.pki import make_ca, write_pair

    if not valid_id(args.fleet) or not args.days > 0:
        print("config error: --fleet must match [A-Za-z0-9_-]{1,64}, --days > 0", file=sys.stderr)
        return 2
    if (args.out / "ca.key").exists() and not args.force:
        print(f"certs: {args.out / 'ca.key'} exists (--force replaces it)", file=sys.stderr)
        return 1
    key, cert = make_ca(args.fleet, days=args.days)
    path = write_pair(args.out, "ca", key, cert)
    print(f"{path}: CA of fleet {args.fleet}, expires {cert.not_valid_after_utc:%Y-%m-%d}")
    return 0


def _member(args: argparse.Namespace) -> int:
    from adacov.runtime.messages import valid_id
    from adacov.runtime.pki import issue, load_cert, load_key, write_pair

    if not valid_id(args.name) or args.name == "ca" or not args.days > 0:
        msg = "config error: NAME must match [A-Za-z0-9_-]{1,64} (not 'ca'), --days > 0"
        print(msg, file=sys.stderr)
        return 2
    held = _held_role(args.out / f"{args.name}.pem")
    if held not in (None, args.action) and not args.force:
        # the fleet's ACL grants rights by CN: a name keeps one role, or an observer named
        # like an operator would command
        print(
            f"certs: {args.out / args.name}.pem is a {held} certificate: a name has one role in "
            "a fleet (--force replaces it)",
            file=sys.stderr,
        )
        return 1
    ca_key = load_key(args.out / "ca.key")
    ca_cert = load_cert(args.out / "ca.pem")
    key, cert = issue(
        ca_key, ca_cert, args.name, args.action, hosts=tuple(args.host), days=args.days
    )
    path = write_pair(args.out, args.name, key, cert)
    print(f"{path}: {args.action} {args.name}, expires {cert.not_valid_after_utc:%Y-%m-%d}")
    return 0


def _held_role(pem: Path) -> str | None:
    """The role of the certificate already at ``pem``, None when there is none; one that cannot
    be read is a CertError (its owner sorts it out before a new one replaces it)."""
    from adacov.runtime.pki import identity, load_cert

    return identity(load_cert(pem)).role if pem.exists() else None


def _check(folder: Path) -> int:
    from adacov.runtime.pki import load_cert

    ca_path = folder / "ca.pem"
    load_cert(ca_path)  # no CA: nothing in the folder can be checked
    now = dt.datetime.now(dt.UTC)
    bad = 0
    print(f"{'file':<24} {'role':<9} {'CN':<24} {'expires (UTC)':<17} status")
    for pem in sorted(folder.glob("*.pem")):
        who, status = _status(ca_path, pem, now)
        bad += status.startswith("BAD")
        print(f"{pem.name:<24} {who.role:<9} {who.cn:<24} {who.not_after:%Y-%m-%d %H:%M} {status}")
    return 1 if bad else 0


def _status(ca_path: Path, pem: Path, now: dt.datetime) -> tuple[Any, str]:
    """(identity, "ok, N days left" or "BAD: why"); a robot's folder has the CA but not its key."""
    from adacov.runtime import pki

    cert = pki.load_cert(pem)
    who = pki.identity(cert)
    try:
        if pem == ca_path:
            pki.check_valid_now(cert, pem, now)
        else:
            pki.check_identity(ca_path, pem, pem.with_suffix(".key"), now=now)
    except pki.CertError as exc:
        return who, f"BAD: {exc}"
    return who, f"ok, {(who.not_after - now).days} days left"
