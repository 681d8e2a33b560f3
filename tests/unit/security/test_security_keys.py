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

from groundstation.security import SecurityError, check_bundle, check_keys_dir, init_security_dir

ROLES = ("uav-planner", "ugv-planner", "uav-sim", "ugv-sim", "adversary", "insider", "drill")
#: What each role's bundle holds, written out here (not read from the code under test): the
#: CA certificate, its own certificate and key, and the MAVLink team key for the two roles
#: that sign MAVLink.
BUNDLES = {r: {"ca.pem", f"{r}.pem", f"{r}.key", f"zenoh-{r}.json5",
               *({"uav.key"} if r in ("uav-planner", "uav-sim") else set())} for r in ROLES}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("sec") / "keys"
    from groundstation import cli
    assert cli.main(["keys", "init", str(d)]) == 0
    return d


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_the_ca_and_one_bundle_per_role_owner_only(made):
    assert {p.name for p in made.iterdir()} == {"ca", *ROLES}
    assert {p.name for p in (made / "ca").iterdir()} == {"ca.pem", "ca.key"}
    for folder in (made, made / "ca", *(made / r for r in ROLES)):
        assert _mode(folder) == 0o700, folder
    for role in ROLES:
        files = {p.name: _mode(p) for p in (made / role).iterdir()}
        assert files == {f: 0o600 for f in BUNDLES[role]}, role


def test_no_bundle_holds_the_ca_key_or_another_roles_key(made):
    ca_key = (made / "ca" / "ca.key").read_bytes()
    keys = {r: (made / r / f"{r}.key").read_bytes() for r in ROLES}
    for role in ROLES:
        for f in (made / role).iterdir():
            body = f.read_bytes()
            assert body != ca_key, (role, f.name)
            assert all(body != k for r, k in keys.items() if r != role), (role, f.name)


def test_the_team_key_is_64_hex_characters_and_the_same_in_both_bundles(made):
    text = (made / "uav-sim" / "uav.key").read_text().strip()
    assert len(text) == 64 and int(text, 16) >= 0
    assert (made / "uav-planner" / "uav.key").read_text().strip() == text


@pytest.mark.parametrize("role", ROLES)
def test_each_role_certificate_names_the_role_and_is_signed_by_the_ca(made, role):
    ca = x509.load_pem_x509_certificate((made / "ca" / "ca.pem").read_bytes())
    assert (made / role / "ca.pem").read_bytes() == (made / "ca" / "ca.pem").read_bytes()
    cert = x509.load_pem_x509_certificate((made / role / f"{role}.pem").read_bytes())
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
    key = serialization.load_pem_private_key((made / role / f"{role}.key").read_bytes(), None)
    der = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    assert key.public_key().public_bytes(*der) == cert.public_key().public_bytes(*der)


def test_a_valid_folder_is_reused_unchanged(made):
    before = {p: p.read_bytes() for p in made.rglob("*") if p.is_file()}
    _, wrote = init_security_dir(made)
    assert not wrote
    assert {p: p.read_bytes() for p in made.rglob("*") if p.is_file()} == before


def test_a_drills_own_folder_never_writes_the_ca_key(tmp_path):
    d, wrote = init_security_dir(tmp_path / "run" / "security", keep_ca=False)
    assert wrote and not (d.path / "ca").exists()
    assert not any(p.name == "ca.key" for p in d.path.rglob("*"))
    check_keys_dir(d.path)  # the bundles are complete without it


def _copy(src: Path, dst: Path) -> Path:
    """A copy of a folder tree, owner-only, as an operator would carry it to a machine."""
    dst.mkdir(mode=0o700)
    for p in src.iterdir():
        if p.is_dir():
            _copy(p, dst / p.name)
            continue
        fd = os.open(dst / p.name, os.O_WRONLY | os.O_CREAT, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(p.read_bytes())
    return dst


def test_a_file_open_to_others_is_one_line_naming_it(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    os.chmod(d / "ugv-sim" / "ugv-sim.key", 0o644)
    with pytest.raises(SecurityError) as err:
        init_security_dir(d)
    msg = str(err.value)
    assert "ugv-sim.key" in msg and "0644" in msg and "\n" not in msg


def test_an_open_bundle_is_refused(made, tmp_path):
    d = _copy(made / "ugv-sim", tmp_path / "b")
    os.chmod(d, 0o755)
    with pytest.raises(SecurityError, match="0755"):
        check_bundle(d, "ugv-sim")


def test_a_missing_file_is_named(made, tmp_path):
    d = _copy(made, tmp_path / "k")
    (d / "drill" / "drill.pem").unlink()
    with pytest.raises(SecurityError, match="missing drill.pem"):
        init_security_dir(d)
    assert not (d / "drill" / "drill.pem").exists()  # never filled in behind the operator's back


def test_a_certificate_of_another_ca_is_refused(made, tmp_path):
    other, _ = init_security_dir(tmp_path / "other")
    d = _copy(made / "adversary", tmp_path / "b")
    for f in ("adversary.pem", "adversary.key"):
        (d / f).write_bytes((other.bundle("adversary") / f).read_bytes())
    with pytest.raises(SecurityError, match="not signed by"):
        check_bundle(d, "adversary")


def test_a_swapped_key_is_refused(made, tmp_path):
    d = _copy(made / "drill", tmp_path / "b")
    (d / "drill.key").write_bytes((made / "adversary" / "adversary.key").read_bytes())
    with pytest.raises(SecurityError, match="does not match"):
        check_bundle(d, "drill")


@pytest.mark.parametrize(("role", "extra", "source"), [
    ("adversary", "ca.key", "ca/ca.key"),  # could mint a certificate of any role
    ("adversary", "ugv-planner.key", "ugv-planner/ugv-planner.key"),  # could act as a planner
    ("adversary", "uav.key", "uav-sim/uav.key"),  # could sign MAVLink commands
    ("ugv-sim", "uav.key", "uav-sim/uav.key"),  # a UGV simulator does not speak MAVLink
    ("uav-planner", "stolen.pem", "ugv-planner/ugv-planner.key"),  # a key by any other name
])
def test_a_bundle_holding_what_its_role_must_not_is_refused(made, tmp_path, role, extra, source):
    d = _copy(made / role, tmp_path / "b")
    check_bundle(d, role)
    fd = os.open(d / extra, os.O_WRONLY | os.O_CREAT, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write((made / source).read_bytes())
    with pytest.raises(SecurityError) as err:
        check_bundle(d, role)
    assert extra in str(err.value) and "\n" not in str(err.value)


def test_the_whole_folder_or_another_roles_bundle_is_not_a_bundle(made):
    with pytest.raises(SecurityError, match="whole keys folder"):
        check_bundle(made, "ugv-sim")
    with pytest.raises(SecurityError, match="missing ca.pem|ugv-planner.key"):
        check_bundle(made / "ugv-planner", "ugv-sim")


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
    os.chmod(tmp_path / "new" / "adversary" / "ca.pem", 0o640)
    bad = subprocess.run([*gs, "keys", "init", str(tmp_path / "new")], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("groundstation: error: ")
    assert "ca.pem" in bad.stderr and "Traceback" not in bad.stderr
