#!/usr/bin/env python3
"""Closes the loop between the QEMU firmware and a kinematic plant: Hello, Configure
(the paper's defaults, faster tissue speed), a 20 mm straight path, Start, one pose a
period until the device says Done, then Shutdown.

    python3 examples/closed_loop.py [--elf PATH] [--v-tissue 0.002] [--length 0.02]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rcm_host import Configure, Phase, Session, State
from rcm_host.plant import TwistDigest, paper_initial_pose
from rcm_host.qemu import start_qemu

DEFAULT_ELF = Path(__file__).resolve().parents[3] / "target/thumbv7em-none-eabihf/release/rcm-mps2-an386"


def line_path(length_m: float, step_m: float) -> list[tuple[float, float, float]]:
    """A straight line along +y of the insertion frame from R, ``step_m`` apart."""
    n = max(1, round(length_m / step_m))
    return [(0.0, length_m * k / n, 0.0) for k in range(n + 1)]


def run(elf: Path, v_tissue: float, length_m: float, max_periods: int = 20_000) -> int:
    config = Configure(v_tissue_m_s=v_tissue)
    qemu = start_qemu(elf)
    try:
        session = Session(qemu.sock, qemu.key)
        ready = session.wait_ready()
        print(f"device: protocol v{ready.protocol_version}, schema {ready.schema_hash:#018x}")
        session.open(config, line_path(length_m, 0.002))
        robot = paper_initial_pose(config.incision_point_world_m)
        digest = TwistDigest()
        period_us = round(config.period_s * 1e6)
        t_us = 1_000_000
        phase = Phase.APPROACH
        for k in range(max_periods):
            reply = session.step(t_us, robot.position_m, robot.orientation_wxyz)
            if reply.nack is not None:
                print(f"pose {reply.twist.seq} refused: {reply.nack}", file=sys.stderr)
                return 1
            tw = reply.twist
            digest.update(tw.v_ee, tw.w_ee)
            robot.apply(tw.v_ee, tw.w_ee, config.period_s)
            t_us += period_us
            tel = reply.telemetry
            if tel is not None and tel.phase != phase:
                phase = tel.phase
                print(f"t = {k * config.period_s:6.1f} s: {phase.name.lower()} (rcm error {tel.rcm_error:.2e} m)")
            if tel is not None and (tel.state == State.DONE or tel.phase == Phase.DONE):
                print(f"done after {k + 1} periods; path error {tel.path_error:.2e} m, "
                      f"twist digest {digest.hexdigest()}")
                break
        else:
            print("the path did not end", file=sys.stderr)
            return 1
        report = session.shutdown()
        print(f"report: {report}")
        status = qemu.wait()
        print(f"QEMU exited with {status}")
        return 0 if status == 0 else 1
    finally:
        qemu.kill()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--elf", type=Path, default=DEFAULT_ELF)
    p.add_argument("--v-tissue", type=float, default=0.002, help="tip speed along the path, m/s")
    p.add_argument("--length", type=float, default=0.02, help="path length, m")
    a = p.parse_args()
    return run(a.elf, a.v_tissue, a.length)


if __name__ == "__main__":
    sys.exit(main())
