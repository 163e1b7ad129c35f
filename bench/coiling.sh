#!/usr/bin/env bash
# Coiling honey rope: SPlisHSPlasH's own CoilingModel_Weiler2018.json against the same set-up in
# unisph's format (bench/unisph_coiling.json), and unisph's implicit viscosity methods on it.
#
#   bench/coiling.sh [--end-time T] [--threads N] [--build] [--splash-only] [--unisph-only]
#                    [--methods "weiler2018 takahashi2015 peer2015 standard"]
#
# The set-up (SPlisHSPlasH 2.19's data/Scenes/CoilingModel_Weiler2018.json): DFSPH, r = 0.025 m,
# a 2 x 2 x 239-particle column (0.1 m square, 12 m tall, from y = 0.16 m) dropped on a 3 x 3 m
# floor, gravity (0.1, -9.81, 0.02) m/s², CFL factor 1, steps of at most 5 ms, viscosity 5 with
# boundary viscosity 4 (kinematic in this version: μ = 5000 and 4000 Pa·s at ρ₀ = 1000),
# CG to 5 % with at most 200 iterations. SPlisHSPlasH runs it twice: as shipped (volume-map
# walls) and with Akinci wall particles (like unisph's particle walls). unisph runs
# weiler2018 (μ = 5000, μ_b = 4000 Pa·s), takahashi2015 (μ = 5000 Pa·s, no slip), peer2015
# (ξ = 0.05, SPlisHSPlasH's CoilingModel_Peer2015 value) and the explicit standard Laplacian
# (μ = 5000 Pa·s, for at most 0.05 s: its own step limit is ~60 µs).
#
# Prints per run: particles, steps, wall s, ms per step, viscosity CG iterations per step (mean,
# max), and the rope's final height and spread. Logs in bench/out/coiling/.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)
end_time=3.0
threads=2
build=0
run_splash=1
run_unisph=1
methods="weiler2018 takahashi2015 peer2015 standard"

usage() { sed -n '2,20p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --end-time) end_time=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --methods) methods=$2; shift 2 ;;
    --build) build=1; shift ;;
    --splash-only) run_unisph=0; shift ;;
    --unisph-only) run_splash=0; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

out="$here/out/coiling"
mkdir -p "$out"
venv="$here/.venv"
py=python3
results="$out/results.jsonl"
: >"$results"

if [ "$run_splash" = 1 ]; then
  if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
  fi
  if ! "$venv/bin/python" -c 'import importlib.util, sys; sys.exit(importlib.util.find_spec("pysplishsplash") is None)'; then
    "$venv/bin/pip" install --quiet pysplishsplash
  fi
  gldispatch=$(ldconfig -p | awk '/libGLdispatch.so.0 /{print $NF; exit}')
  for walls in "" "--akinci"; do
    tag=splash${walls:+_akinci}
    echo "== SPlisHSPlasH Weiler 2018 ${walls:+(Akinci walls) }to $end_time s, $threads threads"
    OMP_NUM_THREADS=$threads LD_PRELOAD="$gldispatch" "$venv/bin/python" "$here/splash_coiling.py" \
      --method Weiler2018 --end-time "$end_time" $walls --out "$out/$tag" >"$out/$tag.log" 2>&1 \
      || { tail -20 "$out/$tag.log" >&2; exit 1; }
    sed -n 's/^SPLASH_RESULT //p' "$out/$tag.log" >>"$results"
  done
fi

if [ "$run_unisph" = 1 ]; then
  bin="$root/target/release/unisph"
  if [ "$build" = 1 ] || [ ! -x "$bin" ]; then
    (cd "$root" && cargo build --release -p unisph-cli)
  fi
  for m in $methods; do
    scene="$out/unisph_$m.json"
    t=$end_time
    if [ "$m" = standard ]; then t=$("$py" -c "print(min(0.05, $end_time))"); fi
    "$py" - "$here/unisph_coiling.json" "$scene" "$m" <<'EOF'
import json, sys
src, dst, m = sys.argv[1:4]
s = json.load(open(src))
v = {
    "weiler2018": {"method": "weiler2018", "dynamic_viscosity": 5000, "boundary_viscosity": 4000,
                   "tolerance": 0.05, "max_iterations": 200},
    "takahashi2015": {"method": "takahashi2015", "dynamic_viscosity": 5000, "tolerance": 0.05,
                      "max_iterations": 200},
    "peer2015": {"method": "peer2015", "shear_reduction": 0.05, "tolerance": 0.05,
                 "max_iterations": 200},
    "standard": {"method": "standard", "dynamic_viscosity": 5000, "boundary_viscosity": 4000},
}[m]
s["materials"]["honey"]["viscosity"] = v
json.dump(s, open(dst, "w"), indent=2)
EOF
    echo "== unisph $m to $t s, $threads threads"
    rm -rf "$out/unisph_$m"  # runs refuse a folder holding an earlier run's frames
    "$bin" run "$scene" --end-time "$t" --threads "$threads" -o "$out/unisph_$m" --profile \
      >"$out/unisph_$m.log" 2>&1 || { tail -20 "$out/unisph_$m.log" >&2; exit 1; }
    "$py" - "$out/unisph_$m.log" "$m" "$out/unisph_$m" >>"$results" <<'EOF'
import glob, json, re, struct, sys
log, m, frames = sys.argv[1:4]
text = open(log, encoding="utf-8").read()
d = re.search(r"done: ([0-9.eE+-]+) s simulated in (\d+) steps", text)
w = re.search(r"wall ([0-9.eE+-]+) s, ([0-9.eE+-]+) ms per step, ([0-9.eE+-]+) µs per particle-step, (\d+) particles", text)
v = re.search(r"viscosity solve \(CG\): ([0-9.]+) iterations per step \(max (\d+)\)", text)
# The rope's shape from the last PLY frame (binary little-endian float x, y, z first).
last = sorted(glob.glob(frames + "/**/*.ply", recursive=True))[-1]
raw = open(last, "rb").read()
head, body = raw.split(b"end_header\n", 1)
n = int(re.search(rb"element vertex (\d+)", head).group(1))
stride = 4 * len(re.findall(rb"property float", head.split(b"element vertex")[1].split(b"element")[0]))
pts = [struct.unpack_from("<3f", body, i * stride) for i in range(n)]
print(json.dumps({
    "code": "unisph", "method": m, "walls": "lattice particles",
    "particles": int(w.group(4)), "sim_time": float(d.group(1)), "steps": int(d.group(2)),
    "wall": float(w.group(2)) * int(d.group(2)) / 1e3, "ms_per_step": float(w.group(2)),
    "viscosity_iterations": float(v.group(1)) if v else None,
    "viscosity_iterations_max": int(v.group(2)) if v else None,
    "top": max(p[1] for p in pts),
    "spread": max((p[0] ** 2 + p[2] ** 2) ** 0.5 for p in pts),
}))
EOF
  done
fi

"$py" - "$results" <<'EOF'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
print()
print("%-20s %-14s %-18s %6s %6s %8s %8s %8s %6s %7s %7s" % (
    "code", "method", "walls", "parts", "steps", "sim s", "wall s", "ms/step", "CG it", "top m", "spread"))
for r in rows:
    it = r.get("viscosity_iterations")
    print("%-20s %-14s %-18s %6d %6d %8.3f %8.2f %8.3f %6s %7.3f %7.3f" % (
        r["code"], r["method"], r["walls"], r["particles"], r["steps"], r["sim_time"], r["wall"],
        r["ms_per_step"], "-" if it is None else "%.1f" % it, r["top"], r["spread"]))
EOF
