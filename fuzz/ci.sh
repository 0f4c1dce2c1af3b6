#!/usr/bin/env bash
# Builds every fuzz target and runs each for a bounded time, one process at a time
# (one core), from the seed corpus in corpus/<target>/. Exits nonzero if any target
# crashes (a panic, an assertion of the harness, a timeout or running out of memory),
# printing the panic and where libFuzzer wrote the input.
#
#   fuzz/ci.sh                      # 30 s a target: about 2.5 min plus the build
#   FUZZ_SECONDS=600 fuzz/ci.sh     # longer
#   FUZZ_TARGETS="app_session" fuzz/ci.sh
#
# Stable toolchain: `-s none` (no sanitizer). The default AddressSanitizer build needs
# `-Zsanitizer=address`, a nightly flag; every crate fuzzed here forbids `unsafe`, so
# ASan would add little. Debug assertions and overflow checks are on (cargo-fuzz's
# default without `-O`), on top of opt-level 3.
set -euo pipefail
cd "$(dirname "$0")"

seconds="${FUZZ_SECONDS:-30}"
targets="${FUZZ_TARGETS:-serial_frame message_decode can_reassembly path_config app_session}"
start=$(date +%s)

if ! command -v cargo-fuzz >/dev/null 2>&1; then
    echo "== installing cargo-fuzz (not counted in the fuzzing budget)"
    cargo install cargo-fuzz --locked
fi

echo "== build ($(cargo fuzz --version))"
cargo fuzz build -s none

failed=()
for t in $targets; do
    mkdir -p "work/$t" "artifacts/$t"
    log="work/$t.log"
    echo "== $t: ${seconds} s"
    if cargo fuzz run -s none "$t" "work/$t" "corpus/$t" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 >"$log" 2>&1; then
        grep -E '^#[0-9]+\s+DONE' "$log" | tail -1 || true
        grep -E '^stat::(number_of_executed_units|average_exec_per_sec)' "$log" || true
    else
        echo "!! $t FAILED; the end of its log ($log):"
        grep -E -A3 'panicked at|ERROR: libFuzzer|Test unit written' "$log" | head -40 || tail -40 "$log"
        failed+=("$t")
    fi
done

# The reproducers of the findings reported before (README.md, "Findings"), all fixed:
# each must run without a crash (the harness checks their rules always).
echo "== fixed findings (regressions)"
bin="target/x86_64-unknown-linux-gnu/release"
for f in artifacts/known/*; do
    [ -e "$f" ] || continue
    t="$(basename "$f")"
    t="${t%%-*}"
    if "$bin/$t" "$f" >"work/known.log" 2>&1; then
        echo "   $f: passes"
    else
        echo "!! $f reproduces again:"
        grep -A2 'panicked at' work/known.log | head -5 || true
        failed+=("$f")
    fi
done

echo "== total $(($(date +%s) - start)) s"
if [ ${#failed[@]} -gt 0 ]; then
    echo "FAILED: ${failed[*]}"
    exit 1
fi
echo "all fuzz targets ran without a crash"
