#!/usr/bin/env python3
"""Issue 10's limits on the firmware under QEMU, checked by running it.

The control step's cost and the stack are measured by the board itself under
`qemu-system-arm -icount` (instructions between two reads of its clock in
`App::control`, in 40-instruction ticks; the stack's high-water mark from the
painted stack), and printed by `host-sim hil --qemu --json`. This script runs two
scenarios and fails if a figure is over issue 10's limit, or missing:

- the default scenario (precise): approach mean <= 550, insertion mean <= 1,600 and
  maximum <= 3,000 instructions, stack <= 2,048 B;
- the default scenario's path sampled at `sample_step_m = 0.000215`, 511 points (the
  firmware holds 512): the insertion maximum only, <= 3,000 (its mean is printed).

Usage: check.py HOST_SIM ELF   (e.g. target/release/host-sim
target/thumbv7em-none-eabihf/release/rcm-mps2-an386)
"""

import json
import re
import subprocess
import sys
import tempfile


def run(cmd):
    """`cmd`'s standard output; exits with its error output if it fails."""
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"check.py: `{' '.join(cmd)}` exited with {p.returncode}:\n{p.stderr}")
    return p.stdout


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    host_sim, elf = sys.argv[1], sys.argv[2]
    paper = run([host_sim, "scenario", "print", "paper"])
    dense, n = re.subn(r"(?m)^sample_step_m = [^\s#]+", "sample_step_m = 0.000215", paper)
    if n != 1:
        sys.exit(f"check.py: {n} `sample_step_m` lines in `host-sim scenario print paper`, not 1")
    failures = []

    def figure(label, name, value, bound=None):
        if not isinstance(value, (int, float)):
            print(f"  {name:<34} {'missing':>9}")
            failures.append(f"{label}: {name} missing")
            return
        over = bound is not None and value > bound
        note = "" if bound is None else f"  (limit {bound}){'  OVER' if over else ''}"
        print(f"  {name:<34} {value:>9.1f}{note}")
        if over:
            failures.append(f"{label}: {name}")

    with tempfile.NamedTemporaryFile("w", suffix=".toml") as f:
        f.write(dense)
        f.flush()
        for label, scenario, full in (("default scenario", "paper", True),
                                      ("511-point path", f.name, False)):
            r = json.loads(run([host_sim, "hil", "--qemu", "--elf", elf, "--scenario", scenario, "--json"]))
            d = r.get("device") or {}
            approach, insertion = d.get("step_cycles_approach") or {}, d.get("step_cycles_insertion") or {}
            print(f"{label}: digest {r.get('twist_digest')}")
            figure(label, "approach, mean (instructions)", approach.get("mean"), 550 if full else None)
            figure(label, "insertion, mean (instructions)", insertion.get("mean"), 1600 if full else None)
            figure(label, "insertion, max (instructions)", insertion.get("max"), 3000)
            figure(label, "stack high-water mark (B)", r.get("stack_used_bytes"), 2048 if full else None)
    if failures:
        sys.exit(f"over issue 10's limits: {'; '.join(failures)}")


if __name__ == "__main__":
    main()
