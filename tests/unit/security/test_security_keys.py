"""`keys init`: files, permissions, certificates per role signed by the CA, reuse, bad folders."""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from groundstation.security import SecurityError, check_security_dir, init_security_dir

ROLES = ("uav-planner", "ugv-planner", "uav-sim", "ugv-sim", "adversary", "drill")
FILES = {"uav.key", "ca.pem", "ca.key", *(f"{r}.{e}" for r in ROLES for e in ("pem", "key"))}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("sec") / "keys"
    _, wrote = init_security_dir(d)
    assert wrote
    return d


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_every_file_is_there_and_owner_only(made):
    assert {p.name for p in made.iterdir()} == FILES
    assert _mode(made) == 0o700
    assert {p.name: _mode(p) for p in made.iterdir()} == {f: 0o600 for f in FILES}


def test_team_key_is_64_hex_characters(made):
    text = (made / "uav.key").read_text().strip()
    assert len(text) == 64 and int(text, 16) >= 0


@pytest.mark.parametrize("role", ROLES)
def test_each_role_certificate_names_the_role_and_is_signed_by_the_ca(made, role):
    ca = x509.load_pem_x509_certificate((made / "ca.pem").read_bytes())
    cert = x509.load_pem_x509_certificate((made / f"{role}.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
    assert cert.issuer == ca.subject
    cert.verify_directly_issued_by(ca)  # raises if the CA did not sign it
    ca_public = ca.public_key()
    assert isinstance(ca_public, ec.EllipticCurvePublicKey)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1")]
    eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(eku)
    now = dt.datetime.now(dt.UTC)
    assert cert.not_valid_before_utc <= now < cert.not_valid_after_utc
    key = serialization.load_pem_private_key((made / f"{role}.key").read_bytes(), None)
    der = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    assert key.public_key().public_bytes(*der) == cert.public_key().public_bytes(*der)


def test_a_valid_folder_is_reused_unchanged(made):
    before = {p.name: p.read_bytes() for p in made.iterdir()}
    _, wrote = init_security_dir(made)
    assert not wrote
    assert {p.name: p.read_bytes() for p in made.iterdir()} == before


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir(mode=0o700)
    for p in src.iterdir():
        fd = os.open(dst / p.name, os.O_WRONLY | os.O_CREAT, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(p.read_bytes())
    return dst


def test_a_file_open_to_others_is_one_line_naming_it(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    os.chmod(d / "ugv-sim.key", 0o644)
    with pytest.raises(SecurityError) as err:
        init_security_dir(d)
    msg = str(err.value)
    assert "ugv-sim.key" in msg and "0644" in msg and "\n" not in msg


def test_an_open_folder_is_refused(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    os.chmod(d, 0o755)
    with pytest.raises(SecurityError, match="0755"):
        check_security_dir(d)


def test_a_missing_file_is_named(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    (d / "drill.pem").unlink()
    with pytest.raises(SecurityError, match="missing drill.pem"):
        init_security_dir(d)
    assert not (d / "drill.pem").exists()  # never filled in behind the operator's back


def test_a_certificate_of_another_ca_is_refused(made, tmp_path):
    other, _ = init_security_dir(tmp_path / "other")
    d = _copy(made, tmp_path / "k")
    (d / "adversary.pem").write_bytes((other.path / "adversary.pem").read_bytes())
    (d / "adversary.key").write_bytes((other.path / "adversary.key").read_bytes())
    with pytest.raises(SecurityError, match="not signed by"):
        check_security_dir(d)


def test_a_swapped_key_is_refused(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    (d / "drill.key").write_bytes((made / "adversary.key").read_bytes())
    with pytest.raises(SecurityError, match="does not match"):
        check_security_dir(d)


def test_a_laptop_with_only_its_roles_passes_for_those(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    for role in ROLES:
        if role != "ugv-sim":
            (d / f"{role}.pem").unlink()
            (d / f"{role}.key").unlink()
    (d / "ca.key").unlink()  # the CA's key stays on the laptop that made the folder
    (d / "uav.key").unlink()  # the MAVLink team key stays with the UAV side
    assert check_security_dir(d, ("ugv-sim",)).cert("ugv-sim") == d / "ugv-sim.pem"
    with pytest.raises(SecurityError, match="missing uav.key, drill.pem, drill.key"):
        check_security_dir(d, ("drill",))


def test_a_file_in_place_of_the_folder_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(SecurityError, match="not a folder"):
        init_security_dir(f)


def test_keys_init_command_exit_codes(made, tmp_path):
    gs = [sys.executable, "-m", "groundstation.cli"]
    fresh = subprocess.run([*gs, "keys", "init", str(tmp_path / "new")], capture_output=True,
                           text=True, timeout=60)
    assert fresh.returncode == 0 and "wrote" in fresh.stdout, fresh.stderr
    again = subprocess.run([*gs, "keys", "init", str(tmp_path / "new")], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 0 and "reused" in again.stdout
    os.chmod(tmp_path / "new" / "ca.pem", 0o640)
    bad = subprocess.run([*gs, "keys", "init", str(tmp_path / "new")], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("groundstation: error: ")
    assert "ca.pem" in bad.stderr and "Traceback" not in bad.stderr
