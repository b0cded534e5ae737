"""`usvd certs`: a small certificate authority for a fleet's mutual TLS (Zenoh `tls/` links).

    usvd certs init DIR                        DIR/ca.crt, DIR/ca.key
    usvd certs issue DIR NAME --role ROLE      DIR/NAME.crt, DIR/NAME.key (signed by DIR/ca.*)
    usvd certs revoke DIR NAME                 DIR/revoked.json and DIR/ca.crl list NAME

The certificate's common name is NAME: that is what `[zenoh.access]` lists and what Zenoh's
access control matches (`cert_common_names`). The role is recorded as the organizational unit
and decides the key usage: a `vessel` or `router` listens and connects (server and client
authentication), an `operator` or `viewer` only connects (client authentication). The subject
alternative names cover `localhost`, 127.0.0.1 and ::1 (Zenoh's TLS checks the endpoint's host
against them, so loopback tests work) plus NAME when it is a host name, and any `--dns` /
`--ip` given for the real network. Keys are ECDSA P-256, written readable by the owner only
(0600); nothing existing is overwritten.

Revocation: Zenoh's TLS takes no revocation list and its access control sees the common name
only, never the serial, so a certificate is revoked by its name: `revoke` records the name (with
the certificate's serial and SHA-256 fingerprint) in `DIR/revoked.json`, the list a boat and a
router read (`zenoh.access.revoked_file`): a revoked name gets no rule in the access control,
so its certificate, old or new, gets nothing (default deny). The name is not issued again: give
the person a new one (alice-2) and list that. `DIR/ca.crl` is the same list as an X.509 CRL
signed by the CA, for TLS stacks that take one.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROLES = ("vessel", "operator", "viewer", "router")
REVOKED = "revoked.json"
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


def _check_days(days: int) -> None:
    if not isinstance(days, int) or not 1 <= days <= 36500:
        raise CertError(f"--days must be a whole number of days from 1 to 36500, got {days}")


def init_ca(directory: str | Path, days: int = 3650) -> tuple[Path, Path]:
    """Create a CA in `directory` (made if missing): `ca.crt` (0644) and `ca.key` (0600)."""
    _check_days(days)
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
    _check_days(days)
    d = Path(directory)
    ca_cert, ca_key = _load_ca(d)
    if name in load_revoked(d / REVOKED, missing_ok=True):
        raise CertError(
            f"{name!r} was revoked and stays revoked: issue a new name (e.g. {name}-2) and "
            "list that in [zenoh.access]"
        )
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


def load_revoked(path: str | Path, missing_ok: bool = False) -> dict[str, list[dict[str, Any]]]:
    """NAME -> its revoked certificates (serial, fingerprint, when) from a `revoked.json`;
    CertError naming the file and what is wrong."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        if missing_ok:
            return {}
        raise CertError(f"revocation list {p} not found") from None
    except (OSError, ValueError) as e:
        raise CertError(f"revocation list {p}: {e}") from None
    names = data.get("revoked") if isinstance(data, dict) else None
    if not isinstance(names, dict) or not all(
        isinstance(k, str) and isinstance(v, list) for k, v in names.items()
    ):
        raise CertError(f'revocation list {p}: expected {{"revoked": {{NAME: [...]}}}}')
    return names


def revoke(directory: str | Path, name: str, reason: str = "") -> Path:
    """Revoke NAME: add it (and its certificate's serial and fingerprint, if DIR/NAME.crt is
    there) to DIR/revoked.json, and rewrite DIR/ca.crl. Revoking again adds nothing new."""
    if not _NAME.match(name) or name == "ca":
        raise CertError(f"not a certificate name: {name!r}")
    d = Path(directory)
    ca_cert, ca_key = _load_ca(d)
    listed = load_revoked(d / REVOKED, missing_ok=True)
    entry: dict[str, Any] = {"revoked_at": dt.datetime.now(dt.timezone.utc).isoformat(),
                             "reason": reason}  # fmt: skip
    crt = d / f"{name}.crt"
    if crt.exists():
        cert = x509.load_pem_x509_certificate(crt.read_bytes())
        entry |= {"serial": format(cert.serial_number, "x"),
                  "sha256": cert.fingerprint(hashes.SHA256()).hex()}  # fmt: skip
    entries = listed.setdefault(name, [])
    if not any(e.get("serial") == entry.get("serial") for e in entries):
        entries.append(entry)
    out = d / REVOKED
    tmp = d / f".{REVOKED}.tmp"
    tmp.write_text(json.dumps({"revoked": listed}, indent=2) + "\n")
    os.chmod(tmp, 0o644)
    os.replace(tmp, out)
    _write_crl(d, ca_cert, ca_key, listed)
    return out


def _write_crl(d: Path, ca_cert: x509.Certificate, ca_key: Any, listed: dict) -> None:
    """DIR/ca.crl: every revoked serial, signed by the CA (valid 30 days; `revoke` renews)."""
    now = dt.datetime.now(dt.timezone.utc)
    b = (
        x509.CertificateRevocationListBuilder()
        .issuer_name(ca_cert.subject)
        .last_update(now)
        .next_update(now + dt.timedelta(days=30))
    )
    for entries in listed.values():
        for e in entries:
            if "serial" in e:
                b = b.add_revoked_certificate(
                    x509.RevokedCertificateBuilder()
                    .serial_number(int(e["serial"], 16))
                    .revocation_date(dt.datetime.fromisoformat(e["revoked_at"]))
                    .build()
                )
    crl = b.sign(ca_key, hashes.SHA256())
    tmp = d / ".ca.crl.tmp"
    tmp.write_bytes(crl.public_bytes(serialization.Encoding.PEM))
    os.replace(tmp, d / "ca.crl")


def main(argv: list[str]) -> int:
    """`usvd certs init DIR` | `usvd certs issue DIR NAME --role ROLE [--dns H] [--ip A]` |
    `usvd certs revoke DIR NAME`."""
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
    rev = sub.add_parser("revoke", help="revoke NAME: DIR/revoked.json (boats, routers), ca.crl")
    rev.add_argument("dir")
    rev.add_argument("name")
    rev.add_argument("--reason", default="", help="recorded in the list")
    args = parser.parse_args(argv)
    try:
        if args.action == "init":
            written = init_ca(args.dir, args.days)
        elif args.action == "revoke":
            written = [revoke(args.dir, args.name, args.reason), Path(args.dir) / "ca.crl"]
        else:
            written = issue(args.dir, args.name, args.role, dns=args.dns, ips=args.ip,
                            days=args.days)  # fmt: skip
    except CertError as e:
        print(f"usvd certs: {e}", file=sys.stderr)
        return 1
    for p in written:
        print(f"wrote {p}")
    return 0
