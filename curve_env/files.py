"""Bounded reads of users' files: regular files only, a size cap, UTF-8 text."""

from __future__ import annotations

import os
import stat
from pathlib import Path


def read_text(path: Path, max_bytes: int, where: str) -> str:
    """The UTF-8 text (a BOM dropped) of regular file `path`, at most `max_bytes` long.

    Devices, FIFOs, sockets and directories are refused before they are read: opened without
    blocking, checked with fstat, and read with a size cap (so a file growing meanwhile cannot
    exhaust memory either). Raises `ValueError` starting with `where`.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise ValueError(f"{where}: cannot read: no such file") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise ValueError(f"{where}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{where}: not a regular file (a device, FIFO, socket or directory)")
        if info.st_size > max_bytes:
            raise ValueError(f"{where}: larger than {max_bytes} bytes ({info.st_size} bytes)")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise ValueError(f"{where}: cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise ValueError(f"{where}: larger than {max_bytes} bytes")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: not UTF-8 text (byte {exc.start})") from None
