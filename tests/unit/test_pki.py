"""The fleet CA (runtime/pki.py, adacov certs): openssl as the independent verifier, and every
start-up failure names the file at fault."""

from __future__ import annotations

import datetime as dt
import shutil
import subprocess
from pathlib import Path

import pytest

from adacov.runtime.bus_security import SecuritySettings, check_certificates
from adacov.runtime.pki import CertError, check_identity, issue, make_ca, write_pair
from adacov.tools.cli import main

NOW = dt.datetime(2026, 6, 1, tzinfo=dt.UTC)
openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")


@pytest.fixture
def ca_dir(tmp_path: Path) -> Path:
    assert main(["certs", "init", "--fleet", "lab", "--out", str(tmp_path)]) == 0
    assert main(["certs", "robot", "r1", "--out", str(tmp_path), "--host", "10.1.2.3"]) == 0
    assert main(["certs", "operator", "op", "--out", str(tmp_path)]) == 0
    return tmp_path


def _openssl(*args: str) -> str:
    return subprocess.run(["openssl", *args], capture_output=True, text=True, check=True).stdout


@openssl
def test_openssl_verifies_the_chain_and_reads_cn_role_and_sans(ca_dir: Path) -> None:
    ca, r1 = str(ca_dir / "ca.pem"), str(ca_dir / "r1.pem")
    assert "r1.pem: OK" in _openssl("verify", "-CAfile", ca, "-purpose", "sslserver", r1)
    assert "OK" in _openssl("verify", "-CAfile", ca, "-purpose", "sslclient", r1)
    text = _openssl("x509", "-in", r1, "-noout", "-subject", "-ext", "subjectAltName")
    assert "OU = robot" in text and "CN = r1" in text
    for san in ("IP Address:10.1.2.3", "IP Address:127.0.0.1", "DNS:localhost"):
        assert san in text
    assert (ca_dir / "r1.key").stat().st_mode & 0o077 == 0  # the key is private to its owner


def test_check_identity_reads_cn_and_role(ca_dir: Path) -> None:
    who = check_identity(ca_dir / "ca.pem", ca_dir / "op.pem", ca_dir / "op.key")
    assert (who.cn, who.role, who.fleet) == ("op", "operator", "lab")


def test_expired_foreign_missing_and_mismatched_files_are_named(tmp_path: Path) -> None:
    ca_key, ca = make_ca("lab", now=NOW)
    write_pair(tmp_path, "ca", ca_key, ca)
    key, old = issue(ca_key, ca, "r1", "robot", days=30, now=NOW - dt.timedelta(days=60))
    write_pair(tmp_path, "old", key, old)
    other_key, other_ca = make_ca("intruders", now=NOW)
    write_pair(tmp_path, "evil", *issue(other_key, other_ca, "r2", "robot", now=NOW))
    write_pair(tmp_path, "good", *issue(ca_key, ca, "r3", "robot", now=NOW))
    ca_pem = tmp_path / "ca.pem"
    cases = [
        (tmp_path / "old.pem", tmp_path / "old.key", "old.pem", "expired on"),
        (tmp_path / "evil.pem", tmp_path / "evil.key", "evil.pem", "not signed by the CA"),
        (tmp_path / "good.pem", tmp_path / "none.key", "none.key", "missing"),
        (tmp_path / "good.pem", tmp_path / "old.key", "old.key", "does not belong"),
    ]
    for cert, key_path, named, why in cases:
        with pytest.raises(CertError) as err:
            check_identity(ca_pem, cert, key_path, now=NOW)
        assert str(err.value).startswith(str(tmp_path / named)) and why in str(err.value)


def test_certs_check_lists_members_and_flags_an_expired_one(
    ca_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["certs", "check", str(ca_dir)]) == 0
    out = capsys.readouterr().out
    assert "r1.pem" in out and "robot" in out and "op.pem" in out and "BAD" not in out
    (ca_dir / "op.key").unlink()
    assert main(["certs", "check", str(ca_dir)]) == 1
    assert "op.key: private key file missing" in capsys.readouterr().out


def test_certs_refuses_bad_names_and_an_existing_ca(ca_dir: Path) -> None:
    assert main(["certs", "robot", "no/slash", "--out", str(ca_dir)]) == 2
    assert main(["certs", "init", "--fleet", "lab", "--out", str(ca_dir)]) == 1


def test_a_name_keeps_its_role_unless_forced(
    ca_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """zenoh's ACL grants by CN: an observer certificate named like the operator is refused."""
    assert main(["certs", "observer", "op", "--out", str(ca_dir)]) == 1
    assert "op.pem is a operator certificate" in capsys.readouterr().err
    assert (
        check_identity(ca_dir / "ca.pem", ca_dir / "op.pem", ca_dir / "op.key").role == "operator"
    )
    assert main(["certs", "operator", "op", "--out", str(ca_dir), "--days", "30"]) == 0  # renewal
    assert main(["certs", "observer", "op", "--out", str(ca_dir), "--force"]) == 0
    assert (
        check_identity(ca_dir / "ca.pem", ca_dir / "op.pem", ca_dir / "op.key").role == "observer"
    )


def _security(ca_dir: Path, identity: str, **section: object) -> SecuritySettings:
    sec = SecuritySettings.from_config(
        {"dir": str(ca_dir), **section}, "bus.security", fleet="lab", identity=identity
    )
    assert sec is not None
    return sec


def test_a_certificate_must_hold_the_role_its_use_and_rosters_ask(ca_dir: Path) -> None:
    assert main(["certs", "observer", "watcher", "--out", str(ca_dir)]) == 0
    assert check_certificates(_security(ca_dir, "watcher")).role == "observer"  # any role
    with pytest.raises(CertError, match="watcher.pem: a certificate of role 'observer', this"):
        check_certificates(_security(ca_dir, "watcher"), roles=("operator",))
    assert check_certificates(_security(ca_dir, "op"), roles=("operator",)).cn == "op"
    # a roster naming the observer's CN as an operator would let zenoh's ACL obey it
    with pytest.raises(CertError, match="CN 'watcher' is a operator in bus.security"):
        check_certificates(_security(ca_dir, "watcher", operators=["op", "watcher"]))
    with pytest.raises(CertError, match="CN 'op' is a robot in bus.security"):
        check_certificates(_security(ca_dir, "op", robots=["r1", "op"]))


def test_fleet_commands_need_an_operator_certificate(
    ca_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Refused at start, exit 3 naming the file, before any zenoh session is opened."""
    assert main(["certs", "observer", "watcher", "--out", str(ca_dir)]) == 0
    args = ["fleet", "estop", "--certs", str(ca_dir), "--identity", "watcher", "--fleet", "lab"]
    args += ["--connect", "tls/127.0.0.1:9"]  # never dialled
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 3
    assert f"certificate unusable: {ca_dir / 'watcher.pem'}: a certificate of role" in (
        capsys.readouterr().err
    )
