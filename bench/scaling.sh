#!/usr/bin/env bash
# Scaling of unisph's DFSPH step with the particle count: the dam break of bench/dam_break.sh
# (water 0.5 × 1 × 0.48 m in a closed 2 × 1.6 × 0.48 m box, density tolerance 0.01 %) at a
# series of particle radii, for each pressure-solver iteration given.
#
#   bench/scaling.sh [--radii "0.02 0.01 0.005"] [--end-time T] [--threads N]
#                    [--solvers "cg jacobi"] [--bin PATH] [--build]
#
# Prints one row per run: fluid particles, steps, ms per step, µs per particle-step, density-solve
# iterations per step (mean, max, steps at the cap), divergence iterations, ns per
# particle-iteration of the density solve (its profiled time / iterations / particles), peak
# RSS per fluid particle and `unisph check`'s estimate of it. r = 0.0025 is about 2 M particles: give it a short --end-time (0.01 s
# is a few steps). Logs go to bench/out/scaling_*.log.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)
radii="0.02 0.01 0.005"
end_time=0.05
threads=2
solvers="cg jacobi"
bin=""
build=0

usage() { sed -n '2,13p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --radii) radii=$2; shift 2 ;;
    --end-time) end_time=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --solvers) solvers=$2; shift 2 ;;
    --bin) bin=$2; shift 2 ;;
    --build) build=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

out="$here/out"
mkdir -p "$out"
if [ -z "$bin" ]; then
  bin="$root/target/release/unisph"
  if [ "$build" = 1 ] || [ ! -x "$bin" ]; then
    (cd "$root" && cargo build --release -p unisph-cli)
  fi
fi

printf "%-7s %-6s %9s %6s %9s %8s %7s %5s %5s %6s %9s %8s %8s\n" \
  "r (m)" solver fluid steps "ms/step" "us/p-st" "rho it" max cap "div it" "ns/p-it" "B/p RSS" "B/p est"
for r in $radii; do
  for solver in $solvers; do
    scene="$out/scaling_${r}_${solver}.json"
    log="$out/scaling_${r}_${solver}.log"
    python3 - "$here/unisph_dam_break.json" "$scene" "$r" "$solver" <<'EOF'
import json, sys
src, dst, r, solver = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
s = json.load(open(src))
s["simulation"]["particle_radius"] = r
s["simulation"]["pressure"]["solver"] = solver
json.dump(s, open(dst, "w"), indent=2)
EOF
    "$bin" check "$scene" >"$log.check" 2>&1 || { cat "$log.check" >&2; exit 1; }
    rm -rf "$out/scaling_run"  # runs refuse a folder holding an earlier run's frames
    "$bin" run "$scene" --end-time "$end_time" --threads "$threads" -o "$out/scaling_run" \
      --profile >"$log" 2>&1 || { tail -20 "$log" >&2; echo "run failed: $log" >&2; exit 1; }
    python3 - "$log" "$r" "$solver" <<'EOF'
import re, sys
text = open(sys.argv[1]).read()
estimate = re.search(r"estimated memory\s+[0-9.]+ MiB \((\d+) B per dynamic particle\)",
                     open(sys.argv[1] + ".check").read())
r, solver = sys.argv[2], sys.argv[3]
done = re.search(r"done: ([0-9.]+) s simulated in (\d+) steps", text)
wall = re.search(r"wall ([0-9.]+) s, ([0-9.]+) ms per step, ([0-9.]+) µs per particle-step, (\d+) particles", text)
rho = re.search(r"density solve: ([0-9.]+) iterations per step \(max (\d+)\).*?(\d+) steps at the iteration limit", text)
div = re.search(r"divergence solve: ([0-9.]+) iterations per step", text)
peak = re.search(r"peak memory [0-9.]+ MiB \((\d+) B per particle\)", text)
prof = re.search(r"^\s+density solve\s+([0-9.]+)", text, re.M)
steps, n = int(done.group(2)), int(wall.group(4))
ns = "-"
if prof and rho and float(rho.group(1)) > 0:
    # profile column: total seconds of the stage over the run
    total_s = float(prof.group(1))
    ns = "%.0f" % (1e9 * total_s / (steps * float(rho.group(1)) * n))
print("%-7s %-6s %9d %6d %9s %8s %7s %5s %5s %6s %9s %8s %8s" % (
    r, solver, n, steps, wall.group(2), wall.group(3),
    rho.group(1) if rho else "-", rho.group(2) if rho else "-", rho.group(3) if rho else "-",
    div.group(1) if div else "-", ns, peak.group(1) if peak else "-",
    estimate.group(1) if estimate else "-"))
EOF
  done
done
