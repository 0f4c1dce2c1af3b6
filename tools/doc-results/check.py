#!/usr/bin/env python3
"""Check (or regenerate) the command outputs quoted in the docs.

A document quotes what a command prints like this:

    <!-- output of: cargo run --release -p host-sim -- table -->
    ```text
    ...exactly what the command writes to stdout...
    ```

or, for output that is itself Markdown (a table), unfenced up to an end marker:

    <!-- output of: cargo run --release -p host-sim -- table -->
    | method | ... |
    <!-- end of output -->

and, for a command that must end with a given exit status,

    <!-- output of (exit 3): cargo run --release -p host-sim -- run --scenario X -->

This script runs every such command from the repository's root, compares its standard
output with the fenced block under the marker, and fails on any difference (printing a
unified diff). With `--update` it writes the fresh output into the documents instead.

Why a diff and not a re-measurement: the simulator is deterministic (seeded noise, the
controller in f32 exactly as on the target), so every figure it prints is reproducible
bit for bit on the same toolchain; a document that differs from a fresh run is stale.
Timings are never quoted in such blocks.

Usage: tools/doc-results/check.py [--update] FILE.md [FILE.md ...]
"""

from __future__ import annotations

import difflib
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

MARKER = re.compile(r"^<!-- output of(?: \(exit (?P<exit>\d+)\))?: (?P<command>.+?) -->\s*$")
FENCE_OPEN = re.compile(r"^```(?:text)?\s*$")
FENCE_CLOSE = "```"
END_MARKER = "<!-- end of output -->"

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Quote:
    """One quoted output: the marker's line index and the block's line range."""

    command: str
    exit_status: int
    body_start: int  # first line of the quoted output
    body_end: int  # the closing fence's line


def find_quotes(lines: list[str], path: Path) -> list[Quote]:
    quotes = []
    for i, line in enumerate(lines):
        m = MARKER.match(line)
        if not m:
            continue
        fenced = i + 1 < len(lines) and FENCE_OPEN.match(lines[i + 1])
        start = i + 2 if fenced else i + 1
        closing = FENCE_CLOSE if fenced else END_MARKER
        end = start
        while end < len(lines) and lines[end].rstrip() != closing:
            end += 1
        if end == len(lines):
            raise SystemExit(f"{path}:{i + 1}: the quoted output is never closed by `{closing}`")
        status = int(m.group("exit") or 0)
        quotes.append(Quote(m.group("command"), status, start, end))
    return quotes


def run(command: str) -> tuple[int, list[str]]:
    done = subprocess.run(command, shell=True, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return done.returncode, done.stdout.splitlines()


def main(argv: list[str]) -> int:
    update = "--update" in argv
    files = [Path(a) for a in argv if a != "--update"]
    if not files:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    failures = 0
    cache: dict[str, tuple[int, list[str]]] = {}
    for path in files:
        lines = path.read_text().splitlines()
        quotes = find_quotes(lines, path)
        # From the last to the first, so that replacing a block keeps the others' lines.
        for q in reversed(quotes):
            if q.command not in cache:
                cache[q.command] = run(q.command)
            status, out = cache[q.command]
            quoted = lines[q.body_start : q.body_end]
            where = f"{path}:{q.body_start}"
            if status != q.exit_status:
                print(f"{where}: `{q.command}` exited with {status}, the document says {q.exit_status}")
                failures += 1
                continue
            if quoted == out:
                print(f"{where}: ok: {q.command}")
                continue
            if update:
                lines[q.body_start : q.body_end] = out
                print(f"{where}: updated: {q.command}")
            else:
                print(f"{where}: differs from a fresh run of `{q.command}`:")
                sys.stdout.writelines(
                    d + "\n" for d in difflib.unified_diff(quoted, out, "document", "fresh run", lineterm="")
                )
                failures += 1
        if update:
            path.write_text("\n".join(lines) + "\n")
    if failures:
        print(f"{failures} quoted output(s) do not match; `tools/doc-results/check.py --update FILE` rewrites them")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
