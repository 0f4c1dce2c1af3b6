"""A device process on a loopback socket: the host listens, starts the device (QEMU, or
``host-sim device``) pointed at its port with the link key in a file, and takes the one
connection it makes. :func:`start_host_sim` runs the real firmware in ``host-sim``'s
process on that socket (the serial framing, sealed envelopes), where QEMU is not
installed; :mod:`rcm_host.qemu` runs the firmware binary under QEMU."""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional


class DeviceError(RuntimeError):
    """The device could not be started or did not connect."""


@dataclass
class Device:
    """A running device process and the socket it connected on."""

    process: subprocess.Popen[bytes]
    sock: socket.socket
    key: bytes
    #: What it is ("QEMU", "host-sim device").
    name: str = "device"

    def wait(self, timeout_s: float = 10.0) -> Optional[int]:
        """The process's exit status (the firmware's), or ``None`` if it had to be killed."""
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            return None

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        try:
            self.sock.close()
        except OSError:
            pass


def spawn_connected(args_for: Callable[[int, str], list[str]], key: bytes, key_file_bytes: bytes, *,
                    what: str, stdout: Optional[Path] = None, timeout_s: float = 10.0) -> Device:
    """Listens on a loopback port, writes ``key_file_bytes`` to a private temporary file,
    starts ``args_for(port, key_path)`` and returns once the device has connected and
    sent its first byte (the key file is then removed)."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    fd, key_path = tempfile.mkstemp(prefix="rcm-key-")
    with os.fdopen(fd, "wb") as f:
        f.write(key_file_bytes)
    out = open(stdout, "wb") if stdout is not None else subprocess.DEVNULL
    try:
        process = subprocess.Popen(args_for(port, key_path), stdin=subprocess.DEVNULL, stdout=out,
                                   stderr=subprocess.PIPE)
    except OSError as e:
        os.unlink(key_path)
        listener.close()
        raise DeviceError(f"cannot start {what}: {e}") from e
    finally:
        if stdout is not None:
            out.close()  # type: ignore[union-attr]
    listener.settimeout(0.05)
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            try:
                sock, _ = listener.accept()
                break
            except (socket.timeout, TimeoutError):
                code = process.poll()
                if code is not None:
                    err = process.stderr.read().decode(errors="replace") if process.stderr else ""
                    os.unlink(key_path)
                    raise DeviceError(f"{what} exited with {code} before connecting: {err}")
                if time.monotonic() > deadline:
                    process.kill()
                    process.wait()
                    os.unlink(key_path)
                    raise DeviceError(f"{what} did not connect within {timeout_s:g} s")
    finally:
        listener.close()
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    # QEMU reads the key image when it resets the machine, possibly after connecting:
    # the file goes once the device has sent something (its `Ready`).
    sock.settimeout(5.0)
    try:
        sock.recv(1, socket.MSG_PEEK)
    except (socket.timeout, TimeoutError):
        pass
    finally:
        os.unlink(key_path)
    return Device(process, sock, key, what)


def start_host_sim(exe: str, key: Optional[bytes] = None) -> Device:
    """``host-sim device``: the real firmware in host-sim's process, provisioned with
    ``key`` (default: 32 random bytes), connected to a loopback socket; returns once it
    has connected. It sends ``Ready`` and serves one session; it exits with 0 after
    ``Shutdown`` (its ``Report`` has only ``auth_refused``: no board to measure)."""
    key = secrets.token_bytes(32) if key is None else key
    return spawn_connected(lambda port, key_path: [exe, "device", "--connect", f"127.0.0.1:{port}",
                                                    "--key-file", key_path],
                           key, key.hex().encode(), what="host-sim device")
