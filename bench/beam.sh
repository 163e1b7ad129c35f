#!/usr/bin/env bash
# Peer et al. 2018 elastic beam: SPlisHSPlasH (pysplishsplash, headless) against unisph.
#
#   bench/beam.sh [--end-time T] [--threads N] [--build] [--splash-only] [--unisph-only] [--bin PATH]
#                 [--unisph-tolerance TOL] [--no-preconditioner] [--pressure dfsph|wcsph]
#
# SPlisHSPlasH: its own Beam.json switched to Peer 2018 (bench/splash_beam.py): 7822 particles of
# radius 0.025 m in a 4 x 0.5 x 0.5 m beam, x < -1.5 clamped, E = 5 MPa, nu = 0.33, alpha = 0.1,
# standard viscosity 0.01 m^2/s, fixed 2 ms steps, WCSPH with stiffness 0 (no pressure), CG to
# |r| < 1e-4 |b| without preconditioner.
# unisph: bench/unisph_beam.json, the same beam on a cubic lattice (8000 particles), the same
# material and steps, under DFSPH (unisph's solids always take part in the pressure solve),
# block-Jacobi PCG. --pressure wcsph runs it like SPlisHSPlasH's scene instead: WCSPH with a
# speed of sound of 0.01 m/s, i.e. no pressure to speak of, for a like-for-like pipeline. --unisph-tolerance sets its CG tolerance (default 7e-5, which keeps its
# realised |r|/|b| at or below SPlisHSPlasH's 1e-4; unisph stops on the sizes of b's two parts).
#
# --bin runs another unisph binary (a build of another commit, to compare two builds).
# Prints both runs' ms per step, us per particle-step, CG iterations, elasticity stage time, the
# end face's mean y-displacement at 0.2 s intervals for both, and the ratios. Logs in bench/out/.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)
end_time=1.0
threads=2
build=0
run_splash=1
run_unisph=1
bin=""
tolerance=7e-5
preconditioner=true
pressure=dfsph

usage() { sed -n '2,19p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --end-time) end_time=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --unisph-tolerance) tolerance=$2; shift 2 ;;
    --no-preconditioner) preconditioner=false; shift ;;
    --pressure) pressure=$2; shift 2 ;;
    --build) build=1; shift ;;
    --splash-only) run_unisph=0; shift ;;
    --unisph-only) run_splash=0; shift ;;
    --bin) bin=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

out="$here/out"
mkdir -p "$out"
venv="$here/.venv"
py=python3

if [ "$run_splash" = 1 ]; then
  if [ ! -x "$venv/bin/python" ]; then
    echo "creating $venv" >&2
    "$py" -m venv "$venv"
  fi
  if ! "$venv/bin/python" -c 'import importlib.util, sys; sys.exit(importlib.util.find_spec("pysplishsplash") is None)'; then
    echo "installing pysplishsplash into $venv" >&2
    "$venv/bin/pip" install --quiet pysplishsplash numpy
  fi
  echo "== SPlisHSPlasH Peer 2018 beam: end time $end_time s, $threads threads"
  "$venv/bin/python" "$here/splash_beam.py" --end-time "$end_time" --threads "$threads" \
    --tip-log "$out/splash_beam_tip.csv" --no-geometry >"$out/splash_beam.log" 2>&1 \
    || { tail -30 "$out/splash_beam.log" >&2; echo "SPlisHSPlasH run failed: $out/splash_beam.log" >&2; exit 1; }
  grep -E '^splash: (particles|simulated|wall|elasticity CG)' "$out/splash_beam.log"
fi

if [ "$run_unisph" = 1 ]; then
  if [ -z "$bin" ]; then
    bin="$root/target/release/unisph"
  fi
  if [ "$build" = 1 ] || [ ! -x "$bin" ]; then
    (cd "$root" && cargo build --release -p unisph-cli)
  fi
  scene="$out/unisph_beam.json"
  "$py" - "$here/unisph_beam.json" "$scene" "$tolerance" "$preconditioner" "$pressure" <<'PYEOF'
import json, sys
src, dst, tol, pre, pressure = sys.argv[1:6]
s = json.load(open(src))
e = s["materials"]["beam"]["elasticity"]
e["tolerance"] = float(tol)
e["preconditioner"] = pre == "true"
if pressure == "wcsph":
    s["simulation"]["pressure"] = {"method": "wcsph", "speed_of_sound": 0.01}
elif pressure != "dfsph":
    sys.exit("--pressure: expected dfsph or wcsph, found " + pressure)
json.dump(s, open(dst, "w"), indent=2)
PYEOF
  echo "== unisph Peer 2018 beam: end time $end_time s, $threads threads, CG tolerance $tolerance, preconditioner $preconditioner, pressure $pressure"
  rm -rf "$out/unisph_beam"
  rm -rf "$out/unisph_beam"  # runs refuse a folder holding an earlier run's frames
  "$bin" run "$scene" --end-time "$end_time" --threads "$threads" -o "$out/unisph_beam" --profile \
    --log-steps "$out/unisph_beam_steps.csv" >"$out/unisph_beam.log" 2>&1 \
    || { tail -30 "$out/unisph_beam.log" >&2; echo "unisph run failed: $out/unisph_beam.log" >&2; exit 1; }
  grep -E '^(done|  wall|  elasticity solve)' "$out/unisph_beam.log" || true
  sed -n '/^stage  /,/step (sum of stages)/p' "$out/unisph_beam.log"
fi

"$py" - "$out" "$run_splash" "$run_unisph" <<'PYEOF'
import glob, json, os, re, struct, sys
out, run_splash, run_unisph = sys.argv[1], sys.argv[2] == "1", sys.argv[3] == "1"

def read_ply(path):
    """x, y, z and int id of unisph's binary PLY frame."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    n = int(re.search(r"element vertex (\d+)", header).group(1))
    t = float(re.search(r"time ([0-9.eE+-]+) s", header).group(1))
    props = re.findall(r"property (\w+) (\w+)", header)
    fmt = "<" + "".join({"float": "f", "double": "d", "int": "i"}[p[0]] for p in props)
    size = struct.calcsize(fmt)
    rows = [struct.unpack_from(fmt, data, end + i * size) for i in range(n)]
    names = [p[1] for p in props]
    return t, {k: [r[i] for r in rows] for i, k in enumerate(names)}

rows = {}
if run_splash:
    log = open(os.path.join(out, "splash_beam.log")).read()
    r = json.loads(re.search(r"^SPLASH_RESULT (.*)$", log, re.M).group(1))
    face = {}
    for line in open(os.path.join(out, "splash_beam_tip.csv")).read().splitlines()[1:]:
        f = line.split(",")
        face[round(float(f[1]), 4)] = float(f[7])
    rows["SPlisHSPlasH"] = dict(particles=r["particles"], steps=r["steps"], ms=r["ms_per_step"],
                                us=r["us_per_particle_step"], it=r["cg_iterations"],
                                el=1e3 * r["elasticity_wall"] / r["steps"] if r["elasticity_wall"] else None,
                                res=None, face=face)
if run_unisph:
    log = open(os.path.join(out, "unisph_beam.log"), encoding="utf-8").read()
    w = re.search(r"wall ([0-9.]+) s, ([0-9.]+) ms per step, ([0-9.]+) µs per particle-step, (\d+) particles", log)
    m = re.search(r"simulated in (\d+) steps", log)
    e = re.search(r"elasticity solve \(CG\): ([0-9.]+) iterations per step \(max (\d+)\), mean residual ([0-9.eE+-]+) \(max ([0-9.eE+-]+)\)", log)
    el = re.search(r"^  elasticity\s+([0-9.]+)", log, re.M)
    frames = sorted(glob.glob(os.path.join(out, "unisph_beam", "ply", "*.ply")))
    t0, f0 = read_ply(frames[0])
    x0 = dict(zip(f0["id"], zip(f0["x"], f0["y"])))
    xmax = max(v[0] for v in x0.values())
    ids = {i for i, v in x0.items() if v[0] > xmax - 0.025}
    y0 = sum(x0[i][1] for i in ids) / len(ids)
    face = {}
    for p in frames:
        t, f = read_ply(p)
        ys = [y for i, y in zip(f["id"], f["y"]) if i in ids]
        face[round(t, 4)] = sum(ys) / len(ys) - y0
    steps = int(m.group(1))
    rows["unisph"] = dict(particles=int(w.group(4)), steps=steps, ms=float(w.group(2)),
                          us=float(w.group(3)), it=float(e.group(1)),
                          el=1e3 * float(el.group(1)) / steps if el else None,
                          res=float(e.group(3)), face=face)

print()
print("%-13s %9s %6s %9s %11s %8s %14s %12s" % ("", "particles", "steps", "ms/step", "us/(p step)",
                                                "CG it", "elastic ms/st", "|r|/|b| mean"))
for name, r in rows.items():
    print("%-13s %9d %6d %9.2f %11.3f %8.2f %14s %12s" % (
        name, r["particles"], r["steps"], r["ms"], r["us"], r["it"],
        "-" if r["el"] is None else "%.2f" % r["el"], "< 1e-4" if r["res"] is None else "%.2e" % r["res"]))
if len(rows) == 2:
    s, u = rows["SPlisHSPlasH"], rows["unisph"]
    print()
    print("ratio SPlisHSPlasH / unisph: %.2f per step, %.2f per particle-step, %.2f in the elasticity stage" % (
        s["ms"] / u["ms"], s["us"] / u["us"], s["el"] / u["el"] if s["el"] and u["el"] else float("nan")))
    print()
    print("end face mean y-displacement (m):")
    print("%8s %14s %10s" % ("t (s)", "SPlisHSPlasH", "unisph"))
    for k in range(1, 11):
        t = round(0.1 * k, 4)
        if t in s["face"] and t in u["face"]:
            print("%8.2f %14.4f %10.4f" % (t, s["face"][t], u["face"][t]))
PYEOF
