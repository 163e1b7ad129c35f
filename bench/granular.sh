#!/usr/bin/env bash
# Cost of the granular stress: a block of sand collapsing in a box (0.396 x 0.198 x 0.162 m,
# d = 6 mm: 58,806 particles, DFSPH, phi = 30 degrees, G = 50 kPa) beside the same block of
# fluid at the sand's time step, each run with --profile.
#
#   bench/granular.sh [--end-time T] [--threads N] [--bin PATH]
#
# Prints each run's ms per step and the profile's stage lines. Scenes and logs go to bench/out/.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)
end_time=0.03
threads=2
bin="$root/target/release/unisph"
while [ $# -gt 0 ]; do
  case "$1" in
    --end-time) end_time=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --bin) bin=$2; shift 2 ;;
    -h|--help) sed -n '2,8p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "unknown option: $1" >&2; exit 2 ;;
  esac
done
[ -x "$bin" ] || (cd "$root" && cargo build --release -p unisph-cli)
out="$here/out"
mkdir -p "$out"
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
scene = {
    "simulation": {"particle_radius": 0.003, "end_time": 1.0, "pressure": {"method": "dfsph"}},
    "materials": {"sand": {"density": 1600, "granular": {
        "method": "drucker_prager", "friction_angle": 30, "shear_modulus": 50000}}},
    "objects": [
        {"type": "fluid_block", "material": "sand", "min": [0, 0, 0], "max": [0.396, 0.198, 0.162]},
        {"type": "box_container", "min": [0, 0, 0], "max": [1.2, 0.4, 0.162]},
    ],
}
json.dump(scene, open(f"{out}/granular_sand.json", "w"), indent=2)
del scene["materials"]["sand"]["granular"]
# The sand's step: lambda d / c_s = 0.4 * 0.006 / sqrt(50000 / 1600).
scene["simulation"]["time_step"] = {"max": 0.4 * 0.006 / (50000 / 1600) ** 0.5}
json.dump(scene, open(f"{out}/granular_fluid.json", "w"), indent=2)
PY
for kind in sand fluid; do
  echo "== $kind"
  rm -rf "$out/granular_run"  # runs refuse a folder holding an earlier run's frames
  "$bin" run "$out/granular_$kind.json" --end-time "$end_time" --threads "$threads" \
    -o "$out/granular_run" --profile 2>&1 | grep -E "ms per step|iterations per step|^  [a-z]|^    [a-z]"
done
