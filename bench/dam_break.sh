#!/usr/bin/env bash
# Dam break: SPlisHSPlasH's DFSPH (pysplishsplash, headless) against unisph's DFSPH.
#
#   bench/dam_break.sh [--radius R] [--end-time T] [--threads N] [--build]
#                      [--splash-only] [--unisph-only] [--bin PATH] [--kernel cubic|precomputed]
#                      [--unisph-tolerance PCT] [--solver cg|jacobi]
#
# Same geometry for both (scenes/dam_break.json: water block [0,0,0]-[0.5,1,0.48] in a closed
# box with inner faces [0,0,0]-[2,1.6,0.48]), same fluid lattice (spacing 2r), DFSPH with a mean
# density error of 0.01 % and a divergence error of 0.1 % per 1 ms step (= 100 %/s), CFL
# Δt = 0.4·2r/v_max clamped to 5 ms, Akinci 2012 walls, cubic spline, standard viscosity
# ν = 0.001 m²/s, XSPH 0.02. Neither writes particle data while timed (unisph writes one PLY
# frame per simulated second with no attributes). --unisph-tolerance sets unisph's density
# tolerance alone (in % of rho0), to compare at equal realised compression: at the same 0.01 %
# unisph realises a slightly larger mean compression than SPlisHSPlasH (its solve stops on the
# linearised error; the realised one is measured after the nonlinear position update).
#
# --solver sets unisph's pressure-solve iteration (default: the scene's, projected CG).
# --bin runs another unisph binary (a build of another commit, to compare two builds).
# Makes bench/.venv with pysplishsplash on first use. Prints, for each code: particles, steps,
# wall seconds, ms per step, µs per particle-step, seconds per simulated second; then the ratio
# SPlisHSPlasH / unisph of wall time per simulated second. Logs go to bench/out/.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)
radius=0.02
end_time=2.0
threads=2
build=0
run_splash=1
run_unisph=1
bin=""
kernel=cubic
unisph_tolerance=""
solver=""

usage() { sed -n '2,22p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --radius) radius=$2; shift 2 ;;
    --end-time) end_time=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --kernel) kernel=$2; shift 2 ;;
    --unisph-tolerance) unisph_tolerance=$2; shift 2 ;;
    --solver) solver=$2; shift 2 ;;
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

busy_warning() {
  # Share of idle CPU time over one second, from /proc/stat (the load average lags by minutes).
  local a b
  a=($(head -1 /proc/stat)); sleep 1; b=($(head -1 /proc/stat))
  local total=0 i
  for i in 1 2 3 4 5 6 7 8; do total=$((total + b[i] - a[i])); done
  local idle=$(( 100 * (b[4] + b[5] - a[4] - a[5]) / (total > 0 ? total : 1) ))
  if [ "$idle" -lt 90 ]; then
    echo "warning: the CPUs were only $idle % idle just before the $1 run: other processes share" \
      "the cores, timings are unreliable (OpenMP's spinning barriers suffer most)" >&2
  fi
}

# --------------------------------------------------------------------------- SPlisHSPlasH
splash_json=""
if [ "$run_splash" = 1 ]; then
  if [ ! -x "$venv/bin/python" ]; then
    echo "creating $venv" >&2
    "$py" -m venv "$venv"
  fi
  # find_spec does not import: importing without the preload below segfaults.
  if ! "$venv/bin/python" -c 'import importlib.util, sys; sys.exit(importlib.util.find_spec("pysplishsplash") is None)'; then
    echo "installing pysplishsplash into $venv" >&2
    "$venv/bin/pip" install --quiet pysplishsplash
  fi
  # The wheel bundles its own libGLdispatch; without the system one preloaded, import segfaults.
  gldispatch=$(ldconfig -p | awk '/libGLdispatch.so.0 /{print $NF; exit}')
  if [ -z "$gldispatch" ]; then
    echo "error: libGLdispatch.so.0 not found (Debian: apt-get install libglvnd0)" >&2
    exit 1
  fi
  busy_warning SPlisHSPlasH
  echo "== SPlisHSPlasH DFSPH: r = $radius m, end time $end_time s, $threads threads"
  OMP_NUM_THREADS=$threads LD_PRELOAD="$gldispatch" "$venv/bin/python" "$here/splash_dam_break.py" \
    --scene "$here/splash_dam_break.json" --unisph-scene "$here/unisph_dam_break.json" \
    --radius "$radius" --end-time "$end_time" --kernel "$kernel" --out "$out/splash" \
    >"$out/splash.log" 2>&1 || { tail -30 "$out/splash.log" >&2; echo "SPlisHSPlasH run failed, log: $out/splash.log" >&2; exit 1; }
  grep '^splash:' "$out/splash.log"
  splash_json=$(sed -n 's/^SPLASH_RESULT //p' "$out/splash.log")
fi

# --------------------------------------------------------------------------- unisph
unisph_json=""
if [ "$run_unisph" = 1 ]; then
  if [ -z "$bin" ]; then
    bin="$root/target/release/unisph"
  fi
  if [ "$build" = 1 ] || [ ! -x "$bin" ]; then
    (cd "$root" && cargo build --release -p unisph-cli)
  fi
  scene="$out/unisph_dam_break.json"
  "$py" - "$here/unisph_dam_break.json" "$scene" "$radius" "$unisph_tolerance" "$solver" <<'EOF'
import json, sys
src, dst, r, tol, solver = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5]
s = json.load(open(src))
s["simulation"]["particle_radius"] = r
if tol:
    s["simulation"]["pressure"]["max_density_error"] = float(tol)
if solver:
    s["simulation"]["pressure"]["solver"] = solver
json.dump(s, open(dst, "w"), indent=2)
EOF
  busy_warning unisph
  echo "== unisph DFSPH${solver:+ ($solver)}: r = $radius m, end time $end_time s, $threads threads${unisph_tolerance:+, density tolerance $unisph_tolerance %}"
  rm -rf "$out/unisph"  # runs refuse a folder holding an earlier run's frames
  "$bin" run "$scene" --end-time "$end_time" --threads "$threads" -o "$out/unisph" --profile \
    >"$out/unisph.log" 2>&1 || { tail -30 "$out/unisph.log" >&2; echo "unisph run failed, log: $out/unisph.log" >&2; exit 1; }
  grep -E '^(done|  wall|  density solve|  divergence solve)' "$out/unisph.log" || true
  echo "unisph profile (unisph run --profile):"
  sed -n '/^stage  /,/step (sum of stages)/p' "$out/unisph.log"
  unisph_json=$("$py" - "$out/unisph.log" <<'EOF'
import json, re, sys
text = open(sys.argv[1], encoding="utf-8").read()
m = re.search(r"done: ([0-9.eE+-]+) s simulated in (\d+) steps", text)
w = re.search(r"wall ([0-9.eE+-]+) s, ([0-9.eE+-]+) ms per step, ([0-9.eE+-]+) µs per particle-step, (\d+) particles", text)
if not (m and w):
    sys.exit("could not parse the unisph summary in " + sys.argv[1])
d = re.search(r"density solve: ([0-9.]+) iterations per step \(max (\d+)\), mean error ([0-9.eE+-]+) % \(max ([0-9.eE+-]+) %\), (\d+) steps at the iteration limit", text)
v = re.search(r"divergence solve: ([0-9.]+) iterations per step", text)
c = re.search(r"realised compression: mean ([0-9.eE+-]+) %", text)
print(json.dumps({
    # "wall" is printed with 2 decimals; ms per step x steps keeps 5 significant digits.
    "sim_time": float(m.group(1)), "steps": int(m.group(2)),
    "wall": float(w.group(2)) * int(m.group(2)) / 1e3,
    "particles": int(w.group(4)),
    "density_iterations": float(d.group(1)) if d else None,
    "mean_error_percent": float(d.group(3)) if d else None,
    "divergence_iterations": float(v.group(1)) if v else None,
    "mean_compression": float(c.group(1)) / 100 if c else None,
}))
EOF
)
fi

# --------------------------------------------------------------------------- summary
"$py" - "$splash_json" "$unisph_json" <<'EOF'
import json, sys
rows = []
for name, raw in (("SPlisHSPlasH", sys.argv[1]), ("unisph", sys.argv[2])):
    if raw:
        rows.append((name, json.loads(raw)))
if not rows:
    sys.exit(0)

def fmt(x, f):
    return "-" if x is None else f % x

print()
print("%-13s %9s %7s %9s %9s %11s %10s %9s %12s" % (
    "", "particles", "steps", "wall s", "ms/step", "us/(p step)", "s/sim s", "rho it", "compr. %"))
per_sim = {}
compression = {}
for name, r in rows:
    steps, wall, n, t = r["steps"], r["wall"], r["particles"], r["sim_time"]
    per_sim[name] = wall / t
    # Realised compression, measured the same way for both: the mean over steps of the mean
    # over particles of max(rho/rho0 - 1, 0) of the density field each step starts from.
    c = r.get("mean_compression")
    err = None if c is None else 100 * c
    compression[name] = err
    print("%-13s %9d %7d %9.3f %9.3f %11.3f %10.3f %9s %12s" % (
        name, n, steps, wall, 1e3 * wall / steps, 1e6 * wall / (steps * n), wall / t,
        fmt(r.get("density_iterations"), "%.2f"), fmt(err, "%.4f")))
if len(per_sim) == 2:
    ratio = per_sim["SPlisHSPlasH"] / per_sim["unisph"]
    print()
    print("ratio SPlisHSPlasH / unisph, wall time per simulated second: %.3f (%s is faster)" % (
        ratio, "unisph" if ratio > 1 else "SPlisHSPlasH"))
    cs, cu = compression.get("SPlisHSPlasH"), compression.get("unisph")
    if cs is not None and cu is not None:
        print("realised compression: unisph %.4f %% %s SPlisHSPlasH %.4f %%" % (
            cu, "<=" if cu <= cs else "> (not at equal or lower error)", cs))
print("(compr.: realised compression, the mean over steps of the mean over particles of"
      " max(rho/rho0 - 1, 0) of the density field each step starts from, for both codes;"
      " SPlisHSPlasH's solver error is not exposed by pysplishsplash)")
EOF
