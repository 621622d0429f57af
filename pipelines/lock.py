"""One build per output folder, enforced by an advisory lock the kernel drops when the process dies."""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path

from gomp_data.errors import GompDataError


class BuildLocked(GompDataError):
    """Another build holds the output folder."""


class BuildLock:
    """`flock` on OUT/.build.lock; a killed build leaves no stale lock because the kernel releases it."""

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / ".build.lock"
        self._fd: int | None = None

    def __enter__(self) -> "BuildLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
            os.close(fd)
            raise BuildLocked(f"another build is running on {self.path.parent} ({holder or 'holder unknown'}); wait for it or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}).encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
