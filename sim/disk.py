"""A full disk for real: a file that takes every byte a file system has left (the full-disk
tests, the chaos soak's `full_disk` fault)."""

from __future__ import annotations

import errno
import os
from pathlib import Path


def fill(where: Path, name: str = "filler") -> Path:
    """A file in `where` that grows until the file system has no byte left."""
    path = where / name
    block = b"x" * 65536
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        for size in (65536, 4096, 1):
            while True:
                try:
                    if os.write(fd, block[:size]) == 0:
                        break
                except OSError as exc:
                    if exc.errno != errno.ENOSPC:
                        raise
                    break
    finally:
        os.close(fd)
    return path
