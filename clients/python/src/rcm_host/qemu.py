"""The emulated board under QEMU (``mps2-an386``), as ``host/src/qemu.rs`` starts it:
the board's UART connects to a loopback socket the host listens on, and its key page
(0x003F_F000) is written with QEMU's generic loader."""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

#: The mps2-an386 board's key page.
KEY_PAGE_MPS2 = 0x003F_F000


class QemuError(RuntimeError):
    """QEMU could not be started or the firmware did not connect."""


@dataclass
class Qemu:
    """A running QEMU and the socket its UART0 is connected to."""

    process: subprocess.Popen[bytes]
    sock: socket.socket
    key: bytes

    def wait(self, timeout_s: float = 10.0) -> Optional[int]:
        """QEMU's exit status (the firmware's), or ``None`` if it had to be killed."""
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


def qemu_available() -> bool:
    return shutil.which("qemu-system-arm") is not None


def start_qemu(elf: Path, key: Optional[bytes] = None, *, count_instructions: bool = True,
               log: Optional[Path] = None) -> Qemu:
    """Starts the firmware ``elf`` under QEMU with ``key`` (default: 32 random bytes) in
    its key page; returns once the UART has connected."""
    key = secrets.token_bytes(32) if key is None else key
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    fd, key_path = tempfile.mkstemp(prefix="rcm-key-", suffix=".bin")
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    args = ["qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
            "-semihosting-config", "enable=on,target=native"]
    if count_instructions:
        args += ["-icount", "shift=0"]
    args += ["-chardev", f"socket,id=u0,host=127.0.0.1,port={port},server=off,nodelay=on",
             "-serial", "chardev:u0",
             "-device", f"loader,file={key_path},addr={KEY_PAGE_MPS2:#x},force-raw=on",
             "-kernel", str(elf)]
    out = open(log, "wb") if log is not None else subprocess.DEVNULL
    try:
        process = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.PIPE)
    except OSError as e:
        os.unlink(key_path)
        listener.close()
        raise QemuError(f"cannot start qemu-system-arm: {e}") from e
    finally:
        if log is not None:
            out.close()  # type: ignore[union-attr]
    listener.settimeout(0.05)
    deadline = time.monotonic() + 10.0
    try:
        while True:
            try:
                sock, _ = listener.accept()
                break
            except (socket.timeout, TimeoutError):
                code = process.poll()
                if code is not None:
                    err = process.stderr.read().decode(errors="replace") if process.stderr else ""
                    raise QemuError(f"QEMU exited with {code} before connecting: {err}")
                if time.monotonic() > deadline:
                    process.kill()
                    process.wait()
                    raise QemuError("QEMU did not connect within 10 s")
    finally:
        listener.close()
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    # QEMU reads the key image when it resets the machine, possibly after connecting:
    # the file goes once the firmware has sent something.
    sock.settimeout(5.0)
    try:
        sock.recv(1, socket.MSG_PEEK)
    except (socket.timeout, TimeoutError):
        pass
    finally:
        os.unlink(key_path)
    return Qemu(process, sock, key)
