#!/usr/bin/env bash
# SPlisHSPlasH's DamBreakWithObjects.json as shipped (pysplishsplash, headless) against the same
# set-up in unisph (bench/splash_objects.py writes it: same water, box, OBJ bodies, tolerances),
# side by side: time per step and per simulated second, iterations, unisph's rigid solve.
#
#   bench/objects.sh [--end-time T] [--threads N]
#
# Makes bench/.venv with pysplishsplash on first use (as dam_break.sh). Logs in bench/out/.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)
end_time=2.0
threads=2
while [ $# -gt 0 ]; do
  case "$1" in
    --end-time) end_time=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    *) sed -n '2,8p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 2 ;;
  esac
done
venv="$here/.venv"
out="$here/out"
mkdir -p "$out"
if [ ! -x "$venv/bin/python" ]; then python3 -m venv "$venv"; fi
if ! "$venv/bin/python" -c 'import importlib.util, sys; sys.exit(importlib.util.find_spec("pysplishsplash") is None)'; then
  "$venv/bin/pip" install --quiet pysplishsplash
fi
gldispatch=$(ldconfig -p | awk '/libGLdispatch.so.0 /{print $NF; exit}')
"$venv/bin/python" "$here/splash_objects.py" --end-time "$end_time" --out "$out/splash_objects" \
  --unisph-out "$out/unisph_objects.json"
echo "== SPlisHSPlasH DamBreakWithObjects: end time $end_time s, $threads threads"
OMP_NUM_THREADS=$threads LD_PRELOAD="$gldispatch" "$venv/bin/python" "$here/splash_objects.py" \
  --end-time "$end_time" --out "$out/splash_objects" >"$out/splash_objects.log" 2>&1 \
  || { tail -20 "$out/splash_objects.log" >&2; exit 1; }
grep '^splash:' "$out/splash_objects.log"
echo "== unisph: the same set-up"
bin="$root/target/release/unisph"
[ -x "$bin" ] || (cd "$root" && cargo build --release -p unisph-cli)
rm -rf "$out/unisph_objects"  # runs refuse a folder holding an earlier run's frames
"$bin" run "$out/unisph_objects.json" -o "$out/unisph_objects" --threads "$threads" 2>&1 \
  | tee "$out/unisph_objects.log" | grep -E "particles|rigid|done|wall|density solve|divergence solve"
