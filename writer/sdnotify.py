"""systemd's readiness and watchdog protocol (sd_notify(3)), in a few lines of Python.

A service of ``Type=notify`` tells systemd how it is doing by sending one datagram per message
to the ``AF_UNIX`` socket named by ``$NOTIFY_SOCKET``: newline-separated ``KEY=VALUE``
assignments such as ``READY=1``, ``STATUS=...``, ``WATCHDOG=1``, ``STOPPING=1``. A name that
starts with ``@`` is an abstract socket (the ``@`` stands for a leading NUL byte). With
``WatchdogSec=`` in the unit, systemd sets ``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``) and restarts
the service when no ``WATCHDOG=1`` came for that long.

Written here rather than taken from a package: the protocol is one ``sendto``, and the packages
that offer it either need a C build against libsystemd (``systemd-python``) or are unmaintained.
Without ``$NOTIFY_SOCKET`` (the writer started by hand, or by a unit of another type) every call
is a no-op, and without ``$WATCHDOG_USEC`` (or with a ``$WATCHDOG_PID`` naming another process)
no ``WATCHDOG=1`` is ever sent.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Mapping

__all__ = ["Notifier", "watchdog_period_s"]

log = logging.getLogger("shmtf.writer.sdnotify")


def watchdog_period_s(env: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """systemd's watchdog timeout for this process in seconds (``$WATCHDOG_USEC``), or None.

    None when the variable is missing, not a positive integer, or ``$WATCHDOG_PID`` names
    another process (the watchdog is then not ours: sd_watchdog_enabled(3)'s rule).
    """
    env = os.environ if env is None else env
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    if usec <= 0:
        return None
    owner = env.get("WATCHDOG_PID", "").strip()
    if owner and owner != str(os.getpid() if pid is None else pid):
        return None
    return usec / 1e6


class Notifier:
    """Messages to systemd over ``$NOTIFY_SOCKET`` (nothing at all when it is unset).

    Args:
        env: where to find ``NOTIFY_SOCKET`` and the watchdog variables (default: the process's).

    Sending never raises: a failing socket (systemd gone, a full queue) is logged once at
    debug level and the writer goes on, as sd_notify(3) callers do.
    """

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        path = env.get("NOTIFY_SOCKET", "")
        self._address: str | bytes | None = None
        if path.startswith("@"):
            self._address = b"\0" + path[1:].encode()
        elif path.startswith("/"):
            self._address = path
        #: Seconds after which systemd restarts a writer that sent no WATCHDOG=1 (None: off).
        self.watchdog_s = watchdog_period_s(env) if self._address is not None else None
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self._last_watchdog = 0.0
        self._failed = False
        #: Whether READY=1 was sent.
        self.is_ready = False

    @property
    def enabled(self) -> bool:
        """Whether there is a socket to talk to."""
        return self._address is not None

    def send(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` lines as one datagram; return whether it went out."""
        if self._address is None:
            return False
        data = "\n".join(assignments).encode()
        with self._lock:
            try:
                if self._sock is None:
                    self._sock = socket.socket(
                        socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC
                    )
                self._sock.sendto(data, self._address)
            except OSError as exc:
                if not self._failed:
                    log.debug("sd_notify to %r failed: %s", self._address, exc)
                    self._failed = True
                return False
        return True

    def ready(self, status: str) -> bool:
        """``READY=1``: the service can serve (with its first status line)."""
        self.is_ready = True
        return self.send("READY=1", f"STATUS={_one_line(status)}")

    def status(self, status: str) -> bool:
        """``STATUS=``: one line for ``systemctl status``."""
        return self.send(f"STATUS={_one_line(status)}")

    def stopping(self, status: str) -> bool:
        """``STOPPING=1``: the service is on its way out."""
        return self.send("STOPPING=1", f"STATUS={_one_line(status)}")

    def watchdog(self, min_interval_s: float = 0.0) -> bool:
        """``WATCHDOG=1``, if the watchdog is on and the last one is ``min_interval_s`` old.

        Call it from the place that decides the writer is healthy; never from a timer of its
        own, which would keep a hung writer alive.
        """
        if self.watchdog_s is None:
            return False
        now = time.monotonic()
        if now - self._last_watchdog < min_interval_s:
            return False
        self._last_watchdog = now
        return self.send("WATCHDOG=1")

    def close(self) -> None:
        """Close the socket (a later send opens a new one)."""
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None


def _one_line(text: str) -> str:
    return " ".join(text.split())
