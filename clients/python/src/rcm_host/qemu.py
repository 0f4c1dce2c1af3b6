"""The emulated board under QEMU (``mps2-an386``), as ``host/src/qemu.rs`` starts it:
the board's UART connects to a loopback socket the host listens on, and its key page
(0x003F_F000) is written with QEMU's generic loader."""

from __future__ import annotations

import secrets
import shutil
from pathlib import Path
from typing import Optional

from .device import Device, DeviceError, spawn_connected

#: The mps2-an386 board's key page.
KEY_PAGE_MPS2 = 0x003F_F000


#: A board under QEMU (the same as any device process on a socket).
Qemu = Device
#: QEMU could not be started or the firmware did not connect.
QemuError = DeviceError


def qemu_available() -> bool:
    return shutil.which("qemu-system-arm") is not None


def start_qemu(elf: Path, key: Optional[bytes] = None, *, count_instructions: bool = True,
               log: Optional[Path] = None) -> Qemu:
    """Starts the firmware ``elf`` under QEMU with ``key`` (default: 32 random bytes) in
    its key page; returns once the UART has connected."""
    key = secrets.token_bytes(32) if key is None else key

    def args_for(port: int, key_path: str) -> list[str]:
        args = ["qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
                "-semihosting-config", "enable=on,target=native"]
        if count_instructions:
            args += ["-icount", "shift=0"]
        return args + ["-chardev", f"socket,id=u0,host=127.0.0.1,port={port},server=off,nodelay=on",
                       "-serial", "chardev:u0",
                       "-device", f"loader,file={key_path},addr={KEY_PAGE_MPS2:#x},force-raw=on",
                       "-kernel", str(elf)]

    return spawn_connected(args_for, key, key, what="QEMU", stdout=log)
