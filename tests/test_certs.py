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


def test_bad_days_are_refused_with_a_message(tmp_path, capsys):
    assert main(["init", str(tmp_path), "--days", "0"]) == 1
    assert "--days must be a whole number of days from 1" in capsys.readouterr().err
    init_ca(tmp_path)
    assert main(["issue", str(tmp_path), "alice", "--role", "operator", "--days", "-1"]) == 1
    assert "--days must be a whole number of days from 1 to 36500, got -1" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "alice.crt").exists()


def test_a_revoked_name_is_listed_with_its_serial_in_the_crl_and_never_issued_again(tmp_path):
    import json

    from usvd.access import access_control
    from usvd.certs import load_revoked
    from usvd.config import ZenohConfig

    init_ca(tmp_path)
    crt, _ = issue(tmp_path, "alice", "operator")
    issue(tmp_path, "bob", "operator")
    assert main(["revoke", str(tmp_path), "alice", "--reason", "laptop lost"]) == 0
    main(["revoke", str(tmp_path), "alice"])  # again: nothing new
    cert = load(crt)
    [entry] = load_revoked(tmp_path / "revoked.json")["alice"]
    assert entry["serial"] == format(cert.serial_number, "x") and entry["reason"] == "laptop lost"
    crl = x509.load_pem_x509_crl((tmp_path / "ca.crl").read_bytes())
    ca = load(tmp_path / "ca.crt")
    assert crl.is_signature_valid(ca.public_key())
    assert crl.get_revoked_certificate_by_serial_number(cert.serial_number) is not None
    assert (
        crl.get_revoked_certificate_by_serial_number(load(tmp_path / "bob.crt").serial_number)
        is None
    )
    (tmp_path / "alice.crt").unlink()
    (tmp_path / "alice.key").unlink()
    with pytest.raises(CertError, match="'alice' was revoked and stays revoked"):
        issue(tmp_path, "alice", "operator")
    # the boat's and the router's access control leave the name out of every list
    zc = ZenohConfig(access={"operators": ["alice", "bob"], "viewers": ["alice"],
                             "revoked_file": str(tmp_path / "revoked.json")})  # fmt: skip
    for scope in ("usv/b1", "usv/*"):  # a boat, a router (usvd router)
        text = json.dumps(access_control(zc, scope))
        assert '"bob"' in text and '"alice"' not in text
    (tmp_path / "revoked.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="expected"):
        ZenohConfig(access={"revoked_file": str(tmp_path / "revoked.json")})
