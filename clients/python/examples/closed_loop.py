#!/usr/bin/env python3
"""Closes the loop between the firmware (under QEMU, or in ``host-sim device`` with
``--host-sim``) and a kinematic plant.

Hello, Configure (the paper's defaults but the tissue speed), a path (a 20 mm straight
line along +y of the insertion frame, or a CSV file of points), Start, then one pose a
period from the plant until the device's telemetry says Done, then Shutdown. It prints
the run's ``twist_digest``, following host-sim's conventions (start pose from R as f32,
each twist held for f64(f32(Ts)), ``t_us = round(k·Ts·1e6)`` from 0, the Done step's
twist included), so that

    python3 examples/closed_loop.py --csv ../../scenarios/polyline.csv --v-tissue 0.005

prints the digest of ``host-sim run --scenario polyline --v-tissue 0.005 --json``.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Optional

from rcm_host import Configure, Phase, Session
from rcm_host.plant import TwistDigest, paper_initial_pose
from rcm_host.postcard import f32
from rcm_host.device import Device, start_host_sim
from rcm_host.qemu import start_qemu

DEFAULT_ELF = Path(__file__).resolve().parents[3] / "target/thumbv7em-none-eabihf/release/rcm-mps2-an386"

Point = tuple[float, float, float]


def line_path(length_m: float, step_m: float) -> list[Point]:
    """A straight line along +y of the insertion frame from R, ``step_m`` apart."""
    n = max(1, round(length_m / step_m))
    return [(0.0, length_m * k / n, 0.0) for k in range(n + 1)]


def csv_path(path: Path) -> list[Point]:
    """Points from a CSV with columns ``x_m,y_m,z_m`` (``#`` lines are comments)."""
    with open(path) as f:
        rows = [line for line in f if not line.lstrip().startswith("#")]
    return [(float(r["x_m"]), float(r["y_m"]), float(r["z_m"])) for r in csv.DictReader(rows)]


def run(device: Device, config: Configure, points: list[Point], max_periods: int = 20_000) -> int:
    try:
        session = Session(device.sock, device.key)
        ready = session.wait_ready()
        print(f"device: protocol v{ready.protocol_version}, schema {ready.schema_hash:#018x}")
        session.open(config, points)
        robot = paper_initial_pose(tuple(f32(c) for c in config.incision_point_world_m))
        ts = f32(config.period_s)
        digest = TwistDigest()
        phase: Optional[Phase] = None
        for k in range(max_periods):
            reply = session.step(round(k * ts * 1e6), robot.position_m, robot.orientation_wxyz)
            if reply.nack is not None:
                print(f"pose {reply.twist.seq} refused: {reply.nack}", file=sys.stderr)
                return 1
            tw = reply.twist
            digest.update(tw.v_ee, tw.w_ee)
            robot.apply(tw.v_ee, tw.w_ee, ts)
            tel = reply.telemetry
            if tel is None:
                continue
            if tel.phase != phase:
                phase = tel.phase
                print(f"t = {k * ts:6.1f} s: {phase.name.lower()} (RCM error {tel.rcm_error:.1e} m)")
            if tel.phase == Phase.DONE:
                print(f"done after {k + 1} periods: path error {tel.path_error:.1e} m, "
                      f"twist digest {digest.hexdigest()}")
                break
        else:
            print("the path did not end", file=sys.stderr)
            return 1
        report = session.shutdown()
        if report is not None and device.name == "QEMU":
            print(f"board: stack {report.stack_used_bytes}/{report.stack_size_bytes} B, "
                  f"pose→twist mean {report.pose_to_twist.mean_ns / 1e3:.0f} µs (emulated)")
        status = device.wait()
        print(f"{device.name} exited with status {status}")
        return 0 if status == 0 else 1
    finally:
        device.kill()


def main() -> int:
    p = argparse.ArgumentParser(description="Close the loop with the firmware, under QEMU or in host-sim.")
    p.add_argument("--elf", type=Path, default=DEFAULT_ELF, help="the rcm-mps2-an386 firmware ELF")
    p.add_argument("--host-sim", metavar="EXE", help="no QEMU: the firmware in `EXE device` (host-sim's binary)")
    p.add_argument("--v-tissue", type=float, default=0.002, help="tip speed along the path, m/s")
    p.add_argument("--length", type=float, default=0.02, help="length of the straight path, m")
    p.add_argument("--csv", type=Path, help="the path's points instead (x_m,y_m,z_m; insertion frame)")
    a = p.parse_args()
    points = csv_path(a.csv) if a.csv else line_path(a.length, 0.002)
    device = start_host_sim(a.host_sim) if a.host_sim else start_qemu(a.elf)
    return run(device, Configure(v_tissue_m_s=a.v_tissue), points)


if __name__ == "__main__":
    sys.exit(main())
