"""The dashboard's password file for HTTP basic authentication (`usvd shore passwd`).

    usvd shore passwd FILE USER [--password-stdin]

One line per user, `USER:scrypt$N$r$p$SALT$HASH` (salt and hash base64), hashed with scrypt
(`hashlib.scrypt`, OpenSSL's memory-hard KDF; N = 2**15, r = 8, p = 1: about 32 MiB and a few
tens of milliseconds per guess). The file is written readable by its owner only (0600); adding
a user that exists replaces their line. A password is checked in constant time.
"""

from __future__ import annotations

import argparse
import base64
import getpass
import hashlib
import hmac
import os
import re
import secrets
import sys
from pathlib import Path

N, R, P = 2**15, 8, 1
MAXMEM = 64 * 1024 * 1024
USER = re.compile(r"^[A-Za-z0-9_.@\-]{1,64}$")
MIN_PASSWORD = 8


class PasswordFileError(ValueError):
    """A password file that cannot be used (the message names the file and line)."""


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode("ascii")


def hash_password(password: str, *, n: int = N, r: int = R, p: int = P) -> str:
    """`scrypt$N$r$p$SALT$HASH` for `password` (a fresh 16-byte salt)."""
    salt = secrets.token_bytes(16)
    digest = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, maxmem=MAXMEM, dklen=32)
    return f"scrypt${n}${r}${p}${_b64(salt)}${_b64(digest)}"


def verify_password(password: str, stored: str) -> bool:
    """True when `password` hashes to `stored` (a line's part after the user name)."""
    try:
        scheme, n, r, p, salt, digest = stored.split("$")
        if scheme != "scrypt":
            return False
        want = base64.b64decode(digest, validate=True)
        got = hashlib.scrypt(
            password.encode(),
            salt=base64.b64decode(salt, validate=True),
            n=int(n),
            r=int(r),
            p=int(p),
            maxmem=MAXMEM,
            dklen=len(want),
        )
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got, want)


def load(path: str | Path) -> dict[str, str]:
    """USER -> stored hash from a password file; PasswordFileError naming what is wrong."""
    p = Path(path)
    try:
        text = p.read_text()
        mode = p.stat().st_mode
    except OSError as e:
        raise PasswordFileError(f"password file {p}: {e.strerror}") from None
    if mode & 0o077:
        raise PasswordFileError(
            f"password file {p} is readable by group or others (mode {mode & 0o777:o}): "
            f"chmod 600 {p}"
        )
    users: dict[str, str] = {}
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        user, sep, stored = line.partition(":")
        if not sep or not USER.match(user) or not stored.startswith("scrypt$"):
            raise PasswordFileError(f"password file {p} line {i}: expected USER:scrypt$...")
        users[user] = stored
    if not users:
        raise PasswordFileError(f"password file {p} has no user (usvd shore passwd {p} USER)")
    return users


def set_password(path: str | Path, user: str, password: str) -> None:
    """Add or replace `user` in the file (created 0600), written whole then renamed."""
    if not USER.match(user):
        raise PasswordFileError(f"user must be 1-64 letters, digits, '_.@-', got {user!r}")
    if len(password) < MIN_PASSWORD:
        raise PasswordFileError(f"the password must have at least {MIN_PASSWORD} characters")
    p = Path(path)
    lines = []
    if p.exists():
        lines = [ln for ln in p.read_text().splitlines() if ln.partition(":")[0] != user]
    lines.append(f"{user}:{hash_password(password)}")
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, p)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="usvd shore passwd", description="add or change a dashboard user (--http-auth FILE)"
    )
    parser.add_argument("file")
    parser.add_argument("user")
    parser.add_argument(
        "--password-stdin", action="store_true", help="read the password from stdin (one line)"
    )
    args = parser.parse_args(argv)
    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\n")
    else:
        password = getpass.getpass(f"password for {args.user}: ")
        if getpass.getpass("again: ") != password:
            print("usvd shore passwd: the passwords differ", file=sys.stderr)
            return 1
    try:
        set_password(args.file, args.user, password)
    except (PasswordFileError, OSError) as e:
        print(f"usvd shore passwd: {e}", file=sys.stderr)
        return 1
    print(f"{args.user} set in {args.file}")
    return 0
