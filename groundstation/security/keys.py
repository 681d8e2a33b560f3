"""`groundstation keys init DIR`: the MAVLink team key, a small CA and one certificate per role.

Everything a secured drill needs, in one folder with owner-only permissions (0700 folder,
0600 files). Certificates are X.509 with EC P-256 keys made by the ``cryptography``
package; Zenoh's TLS links (rustls) verify them against ``ca.pem`` and read the role from
the certificate's common name (Zenoh access control ``cert_common_names``).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import logging
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from groundstation.protocol.mavlink_codec import SigningKeyError, load_signing_key

log = logging.getLogger(__name__)

#: The process roles, one certificate each (common name = the role).
ROLES = ("uav-planner", "ugv-planner", "uav-sim", "ugv-sim", "adversary", "drill")
#: The MAVLink 2 signing key of the UAV team (64 hex characters), as the drill wrote it.
TEAM_KEY = "uav.key"
#: The roles that need the team key (a laptop with only UGV roles may leave it out).
KEY_ROLES = ("uav-planner", "uav-sim", "drill")
CA_CERT, CA_KEY = "ca.pem", "ca.key"
#: Validity of the CA and of every role certificate from ``keys init``.
VALID_DAYS = 365
#: A certificate expiring sooner than this is not reused: ``keys init`` refuses the folder.
MIN_LEFT = dt.timedelta(days=1)
CA_NAME = "groundstation drill CA"


class SecurityError(ValueError):
    """A security folder is missing, incomplete, too open or holds invalid files (one line)."""


def cert_file(role: str) -> str:
    """File name of ``role``'s certificate (PEM) in a security folder."""
    return f"{role}.pem"


def key_file(role: str) -> str:
    """File name of ``role``'s private key (PKCS#8 PEM) in a security folder."""
    return f"{role}.key"


def expected_files() -> tuple[str, ...]:
    """Every file ``keys init`` writes, in the order it writes them."""
    return (TEAM_KEY, CA_CERT, CA_KEY,
            *(f for r in ROLES for f in (cert_file(r), key_file(r))))


def check_role(role: str) -> str:
    """``role`` if it is one of :data:`ROLES`; :class:`SecurityError` otherwise."""
    if role not in ROLES:
        raise SecurityError(f"unknown security role {role!r}: one of {', '.join(ROLES)}")
    return role


@dataclass(frozen=True)
class SecurityDir:
    """A checked security folder: where each of its files is."""

    path: Path

    @property
    def ca_cert(self) -> Path:
        return self.path / CA_CERT

    @property
    def team_key(self) -> Path:
        return self.path / TEAM_KEY

    def cert(self, role: str) -> Path:
        return self.path / cert_file(check_role(role))

    def key(self, role: str) -> Path:
        return self.path / key_file(check_role(role))


def _write_private(path: Path, data: bytes) -> None:
    """Create ``path`` with mode 0600 from the start (never readable by others)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)  # the umask may have taken bits away, never added
    log.debug("wrote %s (mode 0600)", path)


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _ca(now: dt.datetime) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name(CA_NAME)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, key_cert_sign=True, crl_sign=True,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def _leaf(role: str, ca_key: ec.EllipticCurvePrivateKey, ca_cert: x509.Certificate,
          now: dt.datetime) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """``role``'s key and certificate: CN = role, SAN localhost and 127.0.0.1, usable as
    TLS server and client (a peer both listens and connects)."""
    key = ec.generate_private_key(ec.SECP256R1())
    san = x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                       x509.IPAddress(ipaddress.ip_address("127.0.0.1"))])
    cert = (x509.CertificateBuilder().subject_name(_name(role)).issuer_name(ca_cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(san, critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return key, cert


def _check_mode(path: Path, wanted: int, what: str) -> None:
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise SecurityError(f"{path}: {what} has permissions {mode:04o}, must be {wanted:04o} "
                            f"(owner only): chmod {wanted:o} {path}")


def _load_cert(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except ValueError:
        raise SecurityError(f"{path}: not a PEM certificate") from None


def _load_key(path: Path) -> ec.EllipticCurvePrivateKey:
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (ValueError, TypeError):
        raise SecurityError(f"{path}: not an unencrypted PEM private key") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise SecurityError(f"{path}: not an EC private key")
    return key


def _common_name(cert: x509.Certificate) -> str:
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else ""


def _check_cert(path: Path, cert: x509.Certificate, cn: str, now: dt.datetime) -> None:
    if _common_name(cert) != cn:
        raise SecurityError(f"{path}: common name is {_common_name(cert)!r}, expected {cn!r}")
    if cert.not_valid_before_utc > now or cert.not_valid_after_utc - now < MIN_LEFT:
        raise SecurityError(f"{path}: not valid now or expires within a day "
                            f"({cert.not_valid_before_utc:%Y-%m-%d} to "
                            f"{cert.not_valid_after_utc:%Y-%m-%d}): run keys init on a new folder")


def _same_public_key(a: ec.EllipticCurvePublicKey, b: ec.EllipticCurvePublicKey) -> bool:
    fmt = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return a.public_bytes(*fmt) == b.public_bytes(*fmt)


def check_security_dir(path: str | Path, roles: tuple[str, ...] = ROLES) -> SecurityDir:
    """Check a security folder written by :func:`init_security_dir`.

    Parameters
    ----------
    path : str or Path
        The folder (``--security DIR``).
    roles : tuple of str
        The roles whose certificate and key must be there (a laptop given only its own
        roles' files passes for those roles).

    Returns
    -------
    SecurityDir
        The folder, checked: owner-only permissions (0700 folder, 0600 files), the team
        key of 64 hex characters (when a role of :data:`KEY_ROLES` is asked for, or when
        present), the CA and each role's certificate (CN = role, signed by the CA, valid
        for at least a day) with its matching private key.

    Raises
    ------
    SecurityError
        One line naming the file and what is wrong.
    """
    d = Path(path)
    if not d.is_dir():
        raise SecurityError(f"security folder {d} does not exist (groundstation keys init {d})")
    _check_mode(d, 0o700, "the security folder")
    team_key = any(r in KEY_ROLES for r in roles) or (d / TEAM_KEY).exists()
    wanted = [*([TEAM_KEY] if team_key else []), CA_CERT,
              *(f for r in roles for f in (cert_file(r), key_file(r)))]
    missing = [f for f in wanted if not (d / f).is_file()]
    if missing:
        raise SecurityError(f"security folder {d} is missing {', '.join(missing)} "
                            f"(groundstation keys init on a new folder)")
    for f in wanted + ([CA_KEY] if (d / CA_KEY).exists() else []):
        _check_mode(d / f, 0o600, "the file")
    try:
        if team_key:
            load_signing_key(d / TEAM_KEY)
    except SigningKeyError as exc:
        raise SecurityError(str(exc)) from None
    now = dt.datetime.now(dt.UTC)
    ca = _load_cert(d / CA_CERT)
    _check_cert(d / CA_CERT, ca, CA_NAME, now)
    ca_public = ca.public_key()
    assert isinstance(ca_public, ec.EllipticCurvePublicKey)
    for role in roles:
        cert = _load_cert(d / cert_file(role))
        _check_cert(d / cert_file(role), cert, role, now)
        try:
            cert.verify_directly_issued_by(ca)
        except (ValueError, TypeError, InvalidSignature):
            raise SecurityError(f"{d / cert_file(role)}: not signed by {d / CA_CERT}") from None
        public = cert.public_key()
        key = _load_key(d / key_file(role))
        if not isinstance(public, ec.EllipticCurvePublicKey) or not _same_public_key(
                public, key.public_key()):
            raise SecurityError(f"{d / key_file(role)}: does not match {d / cert_file(role)}")
    return SecurityDir(d)


def init_security_dir(path: str | Path) -> tuple[SecurityDir, bool]:
    """``groundstation keys init DIR``: write the team key, the CA and a certificate per role.

    Parameters
    ----------
    path : str or Path
        The folder; created with mode 0700 when absent. An existing folder with every file
        valid (:func:`check_security_dir`) is reused unchanged; an empty one is filled.

    Returns
    -------
    (SecurityDir, bool)
        The checked folder and whether anything was written (False: reused).

    Raises
    ------
    SecurityError
        The folder exists with some files missing or invalid, or with permissions open to
        others (never overwritten: one line says what is wrong).
    """
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise SecurityError(f"{d} exists and is not a folder")
    if d.is_dir() and any(d.iterdir()):
        return check_security_dir(d), False
    if d.is_dir():
        _check_mode(d, 0o700, "the security folder")
    else:
        d.mkdir(parents=True, mode=0o700)
        os.chmod(d, 0o700)
    now = dt.datetime.now(dt.UTC)
    _write_private(d / TEAM_KEY, (secrets.token_hex(32) + "\n").encode("ascii"))
    ca_key, ca_cert = _ca(now)
    _write_private(d / CA_CERT, ca_cert.public_bytes(serialization.Encoding.PEM))
    _write_private(d / CA_KEY, _pem_key(ca_key))
    for role in ROLES:
        key, cert = _leaf(role, ca_key, ca_cert, now)
        _write_private(d / cert_file(role), cert.public_bytes(serialization.Encoding.PEM))
        _write_private(d / key_file(role), _pem_key(key))
    return check_security_dir(d), True
