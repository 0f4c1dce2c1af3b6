"""Fixtures: a fresh device per test, each test run against both kinds:

- ``qemu``: the firmware binary under QEMU (the ELF built once with cargo unless
  ``RCM_FIRMWARE_ELF`` names it);
- ``host-sim``: the same firmware code in ``host-sim device``'s process on the socket
  (``RCM_HOST_SIM`` names the binary, else ``target/release/host-sim``, else one on
  ``PATH``).

With ``REQUIRE_QEMU=1`` a missing QEMU, cargo, ELF or host-sim fails the tests instead
of skipping them."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Iterator, NoReturn, Optional

import pytest

from rcm_host import Session
from rcm_host.device import Device, start_host_sim
from rcm_host.qemu import start_qemu

WORKSPACE = Path(__file__).resolve().parents[3]
ELF_IN_TARGET = WORKSPACE / "target/thumbv7em-none-eabihf/release/rcm-mps2-an386"


def _unavailable(reason: str) -> NoReturn:
    if os.environ.get("REQUIRE_QEMU") == "1":
        pytest.fail(f"REQUIRE_QEMU=1 but {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def firmware_elf() -> Path:
    if shutil.which("qemu-system-arm") is None:
        _unavailable("qemu-system-arm is not installed (apt-get install qemu-system-arm)")
    given = os.environ.get("RCM_FIRMWARE_ELF")
    if given:
        elf = Path(given)
        if not elf.is_file():
            _unavailable(f"RCM_FIRMWARE_ELF={given} does not exist")
        return elf
    if shutil.which("cargo") is None or not (WORKSPACE / "Cargo.toml").is_file():
        _unavailable("no RCM_FIRMWARE_ELF and no cargo workspace to build the firmware in")
    build = subprocess.run(
        ["cargo", "build", "-p", "firmware", "--release", "--features", "board-mps2-an386",
         "--target", "thumbv7em-none-eabihf", "--bin", "rcm-mps2-an386"],
        cwd=WORKSPACE, capture_output=True, text=True)
    if build.returncode != 0:
        _unavailable(f"building the firmware failed:\n{build.stderr[-3000:]}")
    if not ELF_IN_TARGET.is_file():
        _unavailable(f"{ELF_IN_TARGET} missing after the build")
    return ELF_IN_TARGET


def host_sim_binary() -> Optional[str]:
    """``host-sim``: ``RCM_HOST_SIM``, else the workspace's release build, else ``PATH``'s."""
    given = os.environ.get("RCM_HOST_SIM")
    if given:
        return given
    built = WORKSPACE / "target/release/host-sim"
    return str(built) if built.is_file() else shutil.which("host-sim")


@pytest.fixture(scope="session")
def host_sim() -> str:
    exe = host_sim_binary()
    if exe is None or not Path(exe).is_file():
        _unavailable("host-sim is not built (cargo build --release -p host-sim, or set RCM_HOST_SIM)")
    return exe


@pytest.fixture(params=["qemu", "host-sim"])
def board(request: pytest.FixtureRequest) -> Iterator[Device]:
    """A freshly booted device (its own random key): the firmware under QEMU, or in
    ``host-sim device``; killed at teardown."""
    if request.param == "qemu":
        device = start_qemu(request.getfixturevalue("firmware_elf"))
    else:
        device = start_host_sim(request.getfixturevalue("host_sim"))
    try:
        yield device
    finally:
        device.kill()


@pytest.fixture
def session(board: Device) -> Session:
    """A session with ``board`` whose ``Ready`` has been read."""
    s = Session(board.sock, board.key)
    s.wait_ready()
    return s
