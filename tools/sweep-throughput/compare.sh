#!/bin/bash
# Side-by-side throughput of two host-sim builds on the 20 × 20 β × v_tissue sweep of the
# default scenario: the runs alternate (old, new, old, ...) so that both see the same
# sharing of the machine. Prints, per build, the in-process steps per second the sweep
# reports (mean, min, max) and the CPU time (user + sys) and wall time of the whole
# command, and whether the two wrote the same sweep.csv.
#
#   tools/sweep-throughput/compare.sh OLD_HOST_SIM NEW_HOST_SIM [RUNS]
#
# e.g. with the build of an older commit in its own worktree:
#   git worktree add /tmp/tp-old 46867ac && (cd /tmp/tp-old && cargo build --release -p host-sim)
#   cargo build --release -p host-sim
#   tools/sweep-throughput/compare.sh /tmp/tp-old/target/release/host-sim target/release/host-sim 10
set -euo pipefail
old=$1 new=$2 runs=${3:-10}
args=(sweep --quiet --x beta=-19:-1:20 --y v_tissue=0.0005:0.01:20)
work=$(mktemp -d)
for i in $(seq "$runs"); do
  for b in old new; do
    bin=$old; [ "$b" = new ] && bin=$new
    sps=$(/usr/bin/time -f "$b %U %S %e" -a -o "$work/time" "$bin" "${args[@]}" --out "$work/$b" |
      grep -o '[0-9]* per second' | cut -d' ' -f1)
    echo "$b $sps" >>"$work/sps"
  done
done
for b in old new; do
  awk -v b="$b" '$1==b{n++; s+=$2; if($2>mx)mx=$2; if(mn==""||$2<mn)mn=$2}
    END{printf "%s: %.2f M steps/s mean (%.2f to %.2f), ", b, s/n/1e6, mn/1e6, mx/1e6}' "$work/sps"
  awk -v b="$b" '$1==b{n++; c+=$2+$3; w+=$4} END{printf "CPU %.3f s, wall %.3f s (mean of %d)\n", c/n, w/n, n}' "$work/time"
done
if cmp -s "$work/old/sweep.csv" "$work/new/sweep.csv"; then echo "sweep.csv: identical"; else echo "sweep.csv: DIFFERENT"; fi
rm -r "$work"
