"""`usvd certs`: a small certificate authority for a fleet's mutual TLS (Zenoh `tls/` links).

    usvd certs init DIR                        DIR/ca.crt, DIR/ca.key
    usvd certs issue DIR NAME --role ROLE      DIR/NAME.crt, DIR/NAME.key (signed by DIR/ca.*)

The certificate's common name is NAME: that is what `[zenoh.access]` lists and what Zenoh's
access control matches (`cert_common_names`). The role is recorded as the organizational unit
and decides the key usage: a `vessel` or `router` listens and connects (server and client
authentication), an `operator` or `viewer` only connects (client authentication). The subject
alternative names cover `localhost`, 127.0.0.1 and ::1 (Zenoh's TLS checks the endpoint's host
against them, so loopback tests work) plus NAME when it is a host name, and any `--dns` /
`--ip` given for the real network. Keys are ECDSA P-256, written readable by the owner only
(0600); nothing existing is overwritten.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import os
import re
import sys
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROLES = ("vessel", "operator", "viewer", "router")
CA_NAME = "usvd fleet CA"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")  # also a file name: no '/'
_HOSTNAME = re.compile(
    r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)*$"
)  # noqa: E501
LOCAL_DNS = ("localhost",)
LOCAL_IPS = ("127.0.0.1", "::1")


class CertError(Exception):
    """A refused certs operation (the message says why)."""


_KEY_USAGES = (
    "digital_signature",
    "content_commitment",
    "key_encipherment",
    "data_encipherment",
    "key_agreement",
    "key_cert_sign",
    "crl_sign",
    "encipher_only",
    "decipher_only",
)


def _key_usage(*on: str) -> x509.KeyUsage:
    """A KeyUsage extension with only the usages named in `on` set."""
    return x509.KeyUsage(**{u: u in on for u in _KEY_USAGES})


def _write_new(path: Path, data: bytes, mode: int) -> None:
    """Write a file that must not exist yet, created with `mode` (no window with wider rights)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    except FileExistsError:
        raise CertError(f"{path} exists; not overwritten") from None
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)  # the umask may have narrowed it; never widened


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _name(common_name: str, unit: str | None = None) -> x509.Name:
    attrs = [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "usvd")]
    if unit:
        attrs.append(x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, unit))
    attrs.append(x509.NameAttribute(NameOID.COMMON_NAME, common_name))
    return x509.Name(attrs)


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5)  # clock skew


def init_ca(directory: str | Path, days: int = 3650) -> tuple[Path, Path]:
    """Create a CA in `directory` (made if missing): `ca.crt` (0644) and `ca.key` (0600)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    crt, key_file = d / "ca.crt", d / "ca.key"
    for p in (crt, key_file):
        if p.exists():
            raise CertError(f"{p} exists; not overwritten")
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name(CA_NAME)
    start = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            _key_usage("digital_signature", "key_cert_sign", "crl_sign"),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    _write_new(key_file, _key_pem(key), 0o600)
    _write_new(crt, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return crt, key_file


def _load_ca(d: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    try:
        cert = x509.load_pem_x509_certificate((d / "ca.crt").read_bytes())
        key = serialization.load_pem_private_key((d / "ca.key").read_bytes(), password=None)
    except FileNotFoundError as e:
        raise CertError(f"no CA in {d}: {e.filename} missing (run `usvd certs init {d}`)") from e
    return cert, key  # type: ignore[return-value]


def issue(
    directory: str | Path,
    name: str,
    role: str,
    *,
    dns: list[str] | tuple[str, ...] = (),
    ips: list[str] | tuple[str, ...] = (),
    days: int = 825,
) -> tuple[Path, Path]:
    """Issue `directory/NAME.crt` and `NAME.key` (0600) for `role`, signed by the CA there."""
    if not _NAME.match(name):
        raise CertError(f"name must be 1-64 letters, digits, '_', '.', '-', got {name!r}")
    if role not in ROLES:
        raise CertError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    if name == "ca":
        raise CertError("'ca' names the authority's own files")
    d = Path(directory)
    ca_cert, ca_key = _load_ca(d)
    crt, key_file = d / f"{name}.crt", d / f"{name}.key"
    for p in (crt, key_file):
        if p.exists():
            raise CertError(f"{p} exists; not overwritten")
    try:
        addresses = [ipaddress.ip_address(a) for a in (*LOCAL_IPS, *ips)]
    except ValueError as e:
        raise CertError(str(e)) from None
    bad = [h for h in dns if not _HOSTNAME.match(h)]
    if bad:
        raise CertError(f"not a DNS name: {', '.join(bad)}")
    names = list(dict.fromkeys([*LOCAL_DNS, *([name] if _HOSTNAME.match(name) else []), *dns]))
    san = [x509.DNSName(n) for n in names] + [x509.IPAddress(a) for a in dict.fromkeys(addresses)]
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if role in ("vessel", "router"):
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
    key = ec.generate_private_key(ec.SECP256R1())
    start = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(name, role))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(min(start + dt.timedelta(days=days), ca_cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            _key_usage("digital_signature", "key_agreement"),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.SubjectAlternativeName(san), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    _write_new(key_file, _key_pem(key), 0o600)
    _write_new(crt, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return crt, key_file


def main(argv: list[str]) -> int:
    """`usvd certs init DIR` | `usvd certs issue DIR NAME --role ROLE [--dns H] [--ip A]`."""
    parser = argparse.ArgumentParser(prog="usvd certs", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="action", required=True)
    init = sub.add_parser("init", help="create a certificate authority (ca.crt, ca.key)")
    init.add_argument("dir")
    init.add_argument("--days", type=int, default=3650, help="validity (default 10 years)")
    iss = sub.add_parser("issue", help="issue NAME.crt / NAME.key signed by the CA in DIR")
    iss.add_argument("dir")
    iss.add_argument("name", help="the certificate's common name ([zenoh.access] lists it)")
    iss.add_argument("--role", choices=ROLES, required=True)
    iss.add_argument("--dns", action="append", default=[], help="extra DNS name (repeat)")
    iss.add_argument("--ip", action="append", default=[], help="extra IP address (repeat)")
    iss.add_argument("--days", type=int, default=825, help="validity (default 825 days)")
    args = parser.parse_args(argv)
    try:
        if args.action == "init":
            written = init_ca(args.dir, args.days)
        else:
            written = issue(args.dir, args.name, args.role, dns=args.dns, ips=args.ip,
                            days=args.days)  # fmt: skip
    except CertError as e:
        print(f"usvd certs: {e}", file=sys.stderr)
        return 1
    for p in written:
        print(f"wrote {p}")
    return 0
