"""`usvd certs`: a fleet CA and certificates whose common name is what access control matches."""

from __future__ import annotations

import ipaddress
import stat
import subprocess
import sys

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from usvd.certs import CertError, init_ca, issue, main


def load(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_init_makes_a_ca_whose_key_only_the_owner_reads(tmp_path):
    crt, key = init_ca(tmp_path / "ca")
    assert (crt.name, key.name) == ("ca.crt", "ca.key")
    assert mode(key) == 0o600 and mode(crt) == 0o644
    ca = load(crt)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    ca.verify_directly_issued_by(ca)  # self-signed


@pytest.mark.parametrize(
    "role,usages",
    [
        ("vessel", {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}),
        ("router", {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}),
        ("operator", {ExtendedKeyUsageOID.CLIENT_AUTH}),
        ("viewer", {ExtendedKeyUsageOID.CLIENT_AUTH}),
    ],
)
def test_issue_names_the_certificate_and_covers_loopback(tmp_path, role, usages):
    init_ca(tmp_path)
    crt, key = issue(tmp_path, "boat-7", role, dns=["boat7.lake.example"], ips=["10.1.2.3"])
    assert (crt.name, key.name) == ("boat-7.crt", "boat-7.key")
    assert mode(key) == 0o600
    cert = load(crt)
    cert.verify_directly_issued_by(load(tmp_path / "ca.crt"))
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "boat-7"
    assert cert.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value == role
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.DNSName)) == {
        "localhost",
        "boat-7",
        "boat7.lake.example",
    }
    assert set(san.get_values_for_type(x509.IPAddress)) == {
        ipaddress.ip_address(a) for a in ("127.0.0.1", "::1", "10.1.2.3")
    }
    eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert set(eku) == usages


def test_nothing_is_overwritten_and_bad_input_is_refused(tmp_path):
    init_ca(tmp_path)
    ca_before = (tmp_path / "ca.crt").read_bytes()
    with pytest.raises(CertError, match="exists"):
        init_ca(tmp_path)
    assert (tmp_path / "ca.crt").read_bytes() == ca_before
    issue(tmp_path, "alice", "operator")
    key_before = (tmp_path / "alice.key").read_bytes()
    with pytest.raises(CertError, match="exists"):
        issue(tmp_path, "alice", "viewer")
    assert (tmp_path / "alice.key").read_bytes() == key_before
    with pytest.raises(CertError, match="name must be"):
        issue(tmp_path, "../evil", "operator")
    with pytest.raises(CertError, match="role must be"):
        issue(tmp_path, "bob", "admiral")
    with pytest.raises(CertError, match="not a DNS name"):
        issue(tmp_path, "bob", "viewer", dns=["bad_name!"])
    with pytest.raises(CertError, match="does not appear to be an IPv4 or IPv6"):
        issue(tmp_path, "bob", "viewer", ips=["300.1.1.1"])
    assert not (tmp_path / "bob.crt").exists() and not (tmp_path / "bob.key").exists()


def test_issue_without_a_ca_says_how_to_make_one(tmp_path, capsys):
    assert main(["issue", str(tmp_path), "alice", "--role", "operator"]) == 1
    assert "run `usvd certs init" in capsys.readouterr().err


def test_cli(tmp_path):
    def run(*args):
        cmd = [sys.executable, "-m", "usvd.cli", "certs", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)

    r = run("init", str(tmp_path))
    assert r.returncode == 0 and "ca.key" in r.stdout, r.stderr
    r = run("issue", str(tmp_path), "shore-router", "--role", "router")
    assert r.returncode == 0 and (tmp_path / "shore-router.crt").is_file(), r.stderr
    r = run("issue", str(tmp_path), "x", "--role", "captain")
    assert r.returncode == 2 and "invalid choice" in r.stderr
