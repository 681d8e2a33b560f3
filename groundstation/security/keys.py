"""`groundstation keys init DIR`: a small CA and one credential bundle per process role.

``DIR/ca/`` holds the CA (``ca.pem``, ``ca.key``): no process is ever given it. ``DIR/<role>/``
is the bundle a process of that role is given (``--security DIR/<role>``): the CA
certificate, the role's certificate and private key and, for the two roles that speak
MAVLink (``uav-planner``, ``uav-sim``), the UAV team's signing key ``uav.key``. Folders are
0700 from their creation and files 0600. Certificates are X.509 with EC P-256 keys made by
the ``cryptography`` package; Zenoh's TLS links (rustls) verify them against ``ca.pem`` and
read the role from the certificate's common name (Zenoh access control
``cert_common_names``). A bundle holding the CA key or a private key of another role is
refused: a process holds its own credential only.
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
ROLES = ("uav-planner", "ugv-planner", "uav-sim", "ugv-sim", "adversary", "insider", "drill")
#: The MAVLink 2 signing key of the UAV team (64 hex characters), as the drill wrote it.
TEAM_KEY = "uav.key"
#: The roles whose bundle holds the team key: the two ends of the UAV team's MAVLink.
KEY_ROLES = ("uav-planner", "uav-sim")
CA_CERT, CA_KEY = "ca.pem", "ca.key"
#: The folder of ``keys init DIR`` that holds the CA (kept offline: no process needs it).
CA_DIR = "ca"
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


def bundle_files(role: str) -> tuple[str, ...]:
    """The files of ``role``'s bundle (``DIR/<role>/``)."""
    return (CA_CERT, cert_file(role), key_file(role),
            *((TEAM_KEY,) if role in KEY_ROLES else ()))


def check_role(role: str) -> str:
    """``role`` if it is one of :data:`ROLES`; :class:`SecurityError` otherwise."""
    if role not in ROLES:
        raise SecurityError(f"unknown security role {role!r}: one of {', '.join(ROLES)}")
    return role


@dataclass(frozen=True)
class Bundle:
    """A checked credential bundle of one role: where each of its files is."""

    path: Path
    role: str

    @property
    def ca_cert(self) -> Path:
        return self.path / CA_CERT

    @property
    def cert(self) -> Path:
        return self.path / cert_file(self.role)

    @property
    def key(self) -> Path:
        return self.path / key_file(self.role)

    @property
    def team_key(self) -> Path | None:
        """The MAVLink team key (None: this role is not given it)."""
        return self.path / TEAM_KEY if self.role in KEY_ROLES else None


@dataclass(frozen=True)
class KeysDir:
    """A checked folder of ``keys init``: one bundle per role (and maybe the CA)."""

    path: Path

    def bundle(self, role: str) -> Path:
        """``DIR/<role>``: what a process of ``role`` is given."""
        return self.path / check_role(role)

    @property
    def has_ca_key(self) -> bool:
        return (self.path / CA_DIR / CA_KEY).exists()


def _private_dir(path: Path) -> None:
    """Create ``path`` with mode 0700 before anything is written into it."""
    path.mkdir(mode=0o700)
    os.chmod(path, 0o700)  # the umask may have taken bits away, never added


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


def _foreign_secrets(d: Path, role: str) -> list[str]:
    """The files of bundle ``d`` that ``role`` must not hold: the CA key, another role's
    private key, the team key outside :data:`KEY_ROLES`, any other PEM private key."""
    own = {key_file(role), *((TEAM_KEY,) if role in KEY_ROLES else ())}
    found = []
    for f in sorted(d.iterdir()):
        if f.name in own or not f.is_file():
            continue
        if f.name in (CA_KEY, TEAM_KEY) or f.suffix == ".key":
            found.append(f.name)
        elif b"PRIVATE KEY-----" in f.read_bytes()[:1 << 16]:
            found.append(f.name)
    return found


def check_bundle(path: str | Path, role: str) -> Bundle:
    """Check the credential bundle ``--security DIR/<role>`` of a process of ``role``.

    Parameters
    ----------
    path : str or Path
        The bundle folder written by :func:`init_security_dir` (``DIR/<role>``).
    role : str
        The role of the process that is given it.

    Returns
    -------
    Bundle
        The bundle, checked: owner-only permissions (0700 folder, 0600 files), the CA
        certificate, the role's certificate (CN = role, signed by the CA, valid for at
        least a day) with its matching private key, and the team key of 64 hex characters
        for a role of :data:`KEY_ROLES`.

    Raises
    ------
    SecurityError
        One line naming the file and what is wrong; also when the folder holds what the
        role must not: the CA key, another role's private key, the team key of a role that
        does not speak MAVLink, or when it is a whole ``keys init`` folder.
    """
    d = Path(path)
    check_role(role)
    if not d.is_dir():
        raise SecurityError(f"security bundle {d} does not exist (groundstation keys init "
                            f"DIR, then --security DIR/{role})")
    if (d / CA_DIR).is_dir() or (d / role).is_dir():
        raise SecurityError(f"{d} is a whole keys folder, not a bundle: give this process "
                            f"its own bundle, --security {d / role}")
    _check_mode(d, 0o700, "the security bundle")
    foreign = _foreign_secrets(d, role)
    if foreign:
        raise SecurityError(f"security bundle {d} holds {', '.join(foreign)}, which a "
                            f"{role} process must not be given (only {role}.key"
                            f"{' and uav.key' if role in KEY_ROLES else ''}): refused")
    missing = [f for f in bundle_files(role) if not (d / f).is_file()]
    if missing:
        raise SecurityError(f"security bundle {d} is missing {', '.join(missing)} "
                            f"(groundstation keys init on a new folder)")
    for f in bundle_files(role):
        _check_mode(d / f, 0o600, "the file")
    if role in KEY_ROLES:
        try:
            load_signing_key(d / TEAM_KEY)
        except SigningKeyError as exc:
            raise SecurityError(str(exc)) from None
    now = dt.datetime.now(dt.UTC)
    ca = _load_cert(d / CA_CERT)
    _check_cert(d / CA_CERT, ca, CA_NAME, now)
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
    return Bundle(d, role)


def check_keys_dir(path: str | Path, roles: tuple[str, ...] = ROLES) -> KeysDir:
    """Check a folder of ``keys init``: 0700, and the bundle of each of ``roles``
    (:func:`check_bundle`), all certified by the same CA. :class:`SecurityError` otherwise."""
    d = Path(path)
    if not d.is_dir():
        raise SecurityError(f"security folder {d} does not exist (groundstation keys init {d})")
    if (d / CA_CERT).exists() and not (d / CA_DIR).exists():
        raise SecurityError(f"{d} is a credential bundle or an old flat folder, not a keys "
                            f"folder: run groundstation keys init on a new folder")
    _check_mode(d, 0o700, "the security folder")
    if (d / CA_DIR).exists():
        _check_mode(d / CA_DIR, 0o700, "the CA folder")
        for f in (CA_CERT, CA_KEY):
            if (d / CA_DIR / f).exists():
                _check_mode(d / CA_DIR / f, 0o600, "the file")
    cas = {check_bundle(d / r, r).ca_cert.read_bytes() for r in roles}
    if len(cas) > 1:
        raise SecurityError(f"security folder {d}: its bundles hold different CA certificates")
    return KeysDir(d)


def init_security_dir(path: str | Path, keep_ca: bool = True) -> tuple[KeysDir, bool]:
    """``groundstation keys init DIR``: a CA and one credential bundle per role.

    Parameters
    ----------
    path : str or Path
        The folder; created with mode 0700 when absent. An existing folder whose bundles
        are all valid (:func:`check_keys_dir`) is reused unchanged; an empty one is filled.
    keep_ca : bool
        Write the CA (``ca.pem``, ``ca.key``) into ``DIR/ca/`` to mint more later. False
        (a drill's own folder): the CA key is never written anywhere.

    Returns
    -------
    (KeysDir, bool)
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
        return check_keys_dir(d), False
    if d.is_dir():
        _check_mode(d, 0o700, "the security folder")
    else:
        d.parent.mkdir(parents=True, exist_ok=True)
        _private_dir(d)
    now = dt.datetime.now(dt.UTC)
    team_key = (secrets.token_hex(32) + "\n").encode("ascii")
    ca_key, ca_cert = _ca(now)
    ca_pem = ca_cert.public_bytes(serialization.Encoding.PEM)
    if keep_ca:
        _private_dir(d / CA_DIR)
        _write_private(d / CA_DIR / CA_CERT, ca_pem)
        _write_private(d / CA_DIR / CA_KEY, _pem_key(ca_key))
    for role in ROLES:
        b = d / role
        _private_dir(b)
        key, cert = _leaf(role, ca_key, ca_cert, now)
        _write_private(b / CA_CERT, ca_pem)
        _write_private(b / cert_file(role), cert.public_bytes(serialization.Encoding.PEM))
        _write_private(b / key_file(role), _pem_key(key))
        if role in KEY_ROLES:
            _write_private(b / TEAM_KEY, team_key)
    return check_keys_dir(d), True
