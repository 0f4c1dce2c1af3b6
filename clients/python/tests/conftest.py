"""Fixtures: the firmware ELF (built once with cargo unless ``RCM_FIRMWARE_ELF`` names
it) and a fresh QEMU board per test. With ``REQUIRE_QEMU=1`` a missing QEMU, cargo or
ELF fails the tests instead of skipping them."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Iterator, NoReturn

import pytest

from rcm_host import Session
from rcm_host.qemu import Qemu, start_qemu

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


@pytest.fixture
def board(firmware_elf: Path) -> Iterator[Qemu]:
    """A freshly booted board (its own random key); killed at teardown."""
    qemu = start_qemu(firmware_elf)
    try:
        yield qemu
    finally:
        qemu.kill()


@pytest.fixture
def session(board: Qemu) -> Session:
    """A session with ``board`` whose ``Ready`` has been read."""
    s = Session(board.sock, board.key)
    s.wait_ready()
    return s
