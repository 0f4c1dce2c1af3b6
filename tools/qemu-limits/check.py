#!/usr/bin/env python3
"""Issue 10's limits on the firmware under QEMU, checked by running it.

The control step's cost and the stack are measured by the board itself under
`qemu-system-arm -icount` (instructions between two reads of its clock in
`App::control`; the stack's high-water mark from the painted stack), and printed by
`host-sim hil --qemu --json`. This script runs two scenarios and fails if a figure is
over issue 10's limit:

- the default scenario (precise): approach mean <= 550, insertion mean <= 1,600 and
  maximum <= 3,000 instructions, stack <= 2,048 B;
- the same on a path of the firmware's whole capacity (`sample_step_m = 0.000215`:
  511 points): insertion maximum <= 3,000.

Usage: check.py HOST_SIM ELF   (e.g. target/release/host-sim
target/thumbv7em-none-eabihf/release/rcm-mps2-an386)
"""

import json
import re
import subprocess
import sys
import tempfile


def hil(host_sim, elf, scenario):
    out = subprocess.run(
        [host_sim, "hil", "--qemu", "--elf", elf, "--scenario", scenario, "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    host_sim, elf = sys.argv[1], sys.argv[2]
    paper = subprocess.run([host_sim, "scenario", "print", "paper"], check=True,
                           capture_output=True, text=True).stdout
    dense, n = re.subn(r"(?m)^sample_step_m = [0-9.e-]+", "sample_step_m = 0.000215", paper)
    if n != 1:
        sys.exit("check.py: no `sample_step_m` line in `host-sim scenario print paper`")
    failures = []

    def limit(name, value, bound):
        ok = value <= bound
        print(f"  {name:<34} {value:>9.1f}  (limit {bound}){'' if ok else '  OVER'}")
        if not ok:
            failures.append(name)

    with tempfile.NamedTemporaryFile("w", suffix=".toml") as f:
        f.write(dense)
        f.flush()
        for label, scenario, full in (("default scenario", "paper", True),
                                      ("511-point path", f.name, False)):
            r = hil(host_sim, elf, scenario)
            d = r["device"]
            print(f"{label}: digest {r['twist_digest']}")
            if full:
                limit("approach, mean (instructions)", d["step_cycles_approach"]["mean"], 550)
                limit("insertion, mean (instructions)", d["step_cycles_insertion"]["mean"], 1600)
                limit("stack high-water mark (B)", r["stack_used_bytes"], 2048)
            limit("insertion, max (instructions)", d["step_cycles_insertion"]["max"], 3000)
    if failures:
        sys.exit(f"over issue 10's limits: {', '.join(failures)}")


if __name__ == "__main__":
    main()
