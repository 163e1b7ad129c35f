"""Run SPlisHSPlasH's DFSPH on the unisph dam break, headless, and print its timing.

Driven through pysplishsplash's SimulatorBase (the `splash` entry point needs a display):

    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=..., useGui=False, outputDir=..., stopAt=T, initialPause=False)
    base.initSimulation()      # reads the scene, samples fluid and walls (not timed)
    base.setTimeStepCB(cb)     # called after every time step
    base.runSimulation()       # deferred init + loop of timeStepNoGUI() until t > stopAt
    base.cleanup()             # deletes the Simulation: read everything before

The geometry comes from the unisph scene (fluid_block and box_container), so both codes
simulate the same particles: the fluid lattice is unisph's (spacing d = 2r, n = floor(extent/d)
particles per axis, centred in the block) and the SPlisHSPlasH wall surface lies d/2 outside the
container's inner faces (rounded to whole spacings, as unisph does), i.e. one spacing from the
outermost lattice positions of a full container, which is where SPlisHSPlasH puts its fluid
blocks relative to their walls.

Must be imported with the system libGLdispatch preloaded (see dam_break.sh) and with
OMP_NUM_THREADS set before the import.
"""

import argparse
import glob
import json
import math
import os
import sys
import time


def unisph_geometry(path):
    """Fluid block and box container of a unisph scene."""
    with open(path) as f:
        scene = json.load(f)
    block = next(o for o in scene["objects"] if o["type"] == "fluid_block")
    box = next(o for o in scene["objects"] if o["type"] == "box_container")
    return block, box, scene


def lattice_block(bmin, bmax, d):
    """SPlisHSPlasH FluidBlock start/end (denseMode 0) reproducing unisph's fill_box lattice.

    unisph: n = floor(extent/d + 1e-6) points per axis, first at min + (extent - n d)/2 + d/2.
    SPlisHSPlasH (denseMode 0): round(extent'/d) - 1 points, first at start + d.
    So start = first - d and end = start + (n + 1) d.
    """
    start, end, counts = [], [], []
    for a in range(3):
        ext = bmax[a] - bmin[a]
        n = int(math.floor(ext / d + 1e-6))
        first = bmin[a] + 0.5 * (ext - n * d) + 0.5 * d
        s = first - d
        start.append(s)
        end.append(s + (n + 1) * d)
        counts.append(n)
    return start, end, counts


def container_box(cmin, cmax, d):
    """Translation and scale of the unit box whose faces carry the SPlisHSPlasH wall samples."""
    lo, hi = [], []
    for a in range(3):
        ext = cmax[a] - cmin[a]
        inner = max(round(ext / d), 1)
        pad = 0.5 * (inner * d - ext)
        lo.append(cmin[a] - pad - 0.5 * d)
        hi.append(cmax[a] + pad + 0.5 * d)
    return [0.5 * (l + h) for l, h in zip(lo, hi)], [h - l for l, h in zip(lo, hi)], lo, hi


def find_unit_box():
    """UnitBox.obj from the pysplishsplash package data (installed under <venv>/bin/data)."""
    for root in {sys.prefix, os.path.dirname(sys.executable)}:
        hits = glob.glob(os.path.join(root, "**", "models", "UnitBox.obj"), recursive=True)
        if hits:
            return os.path.abspath(sorted(hits)[0])
    raise SystemExit("UnitBox.obj not found in the pysplishsplash package data")


def write_scene(args, out):
    with open(args.scene) as f:
        scene = json.load(f)
    block, box, uscene = unisph_geometry(args.unisph_scene)
    r = args.radius
    d = 2.0 * r
    cfg = scene["Configuration"]
    cfg["particleRadius"] = r
    cfg["stopAt"] = args.end_time
    start, end, counts = lattice_block(block["min"], block["max"], d)
    fb = scene["FluidBlocks"][0]
    fb.update({"start": start, "end": end, "translation": [0, 0, 0], "scale": [1, 1, 1]})
    centre, size, lo, hi = container_box(box["min"], box["max"], d)
    rb = scene["RigidBodies"][0]
    rb["geometryFile"] = find_unit_box()
    rb["translation"] = centre
    rb["scale"] = size
    path = os.path.join(out, "scene.json")
    with open(path, "w") as f:
        json.dump(scene, f, indent=1)
    geo = {
        "fluid_lattice": counts,
        "fluid_expected": counts[0] * counts[1] * counts[2],
        "fluid_start": start,
        "fluid_end": end,
        "wall_min": lo,
        "wall_max": hi,
    }
    return path, geo


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=os.path.join(here, "splash_dam_break.json"))
    ap.add_argument("--unisph-scene", default=os.path.join(here, "..", "scenes", "dam_break.json"))
    ap.add_argument("--radius", type=float, default=0.02)
    ap.add_argument("--end-time", type=float, default=2.0)
    ap.add_argument("--out", default=os.path.join(here, "out", "splash"))
    ap.add_argument(
        "--kernel",
        choices=["cubic", "precomputed"],
        default="cubic",
        help="SimulatorBase forces the precomputed (tabulated) cubic spline in 3D whatever the "
        "scene says; 'cubic' sets the exact one back after initSimulation",
    )
    ap.add_argument("--no-density-error", action="store_true",
                    help="skip the per-step density read-back (numpy) in the step callback")
    ap.add_argument("--dump", metavar="FILE.npz",
                    help="at the end, save every scalar and vector particle field of the fluid "
                    "(position, density, 'p / rho^2', ...) to FILE.npz, in SPlisHSPlasH's particle order")
    ap.add_argument("--log-steps", metavar="FILE.csv",
                    help="write one line per step: step, time, dt and the fastest fluid particle's "
                    "speed (as unisph run --log-steps, to compare the step sizes)")
    args = ap.parse_args()

    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    scene_path, geo = write_scene(args, out)

    import importlib.metadata
    import numpy as np
    import pysplishsplash as sph

    try:
        version = importlib.metadata.version("pysplishsplash")
    except importlib.metadata.PackageNotFoundError:
        version = "?"

    base = sph.Exec.SimulatorBase()
    # useCache=False: sample the walls anew (the cache would land beside the scene, in out/).
    base.init(sceneFile=scene_path, useGui=False, outputDir=out, stopAt=args.end_time,
              initialPause=False, useCache=False)
    t0 = time.perf_counter()
    base.initSimulation()
    # readParameters() in initSimulation re-reads stopAt from the scene: set it again.
    base.setValueFloat(base.STOP_AT, args.end_time)
    sim = sph.Simulation.getCurrent()
    if args.kernel == "cubic":
        sim.setValueInt(sim.KERNEL_METHOD, sim.ENUM_KERNEL_CUBIC)
        sim.setValueInt(sim.GRAD_KERNEL_METHOD, sim.ENUM_GRADKERNEL_CUBIC)
    ts = sim.getTimeStep()
    fm = sim.getFluidModel(0)
    tm = sph.TimeManager.getCurrent()
    n = fm.numActiveParticles()
    rho0 = fm.getDensity0()
    it_id = sph.TimeStepDFSPH.SOLVER_ITERATIONS  # parameter ids, valid once initParameters ran
    itv_id = sph.TimeStepDFSPH.SOLVER_ITERATIONS_V
    settings = {
        "kernel": sim.getValueInt(sim.KERNEL_METHOD),
        "gradKernel": sim.getValueInt(sim.GRAD_KERNEL_METHOD),
        "boundaryHandlingMethod": sim.getValueInt(sim.BOUNDARY_HANDLING_METHOD),
        "cflMethod": sim.getValueInt(sim.CFL_METHOD),
        "cflFactor": sim.getValueFloat(sim.CFL_FACTOR),
        "cflMaxTimeStepSize": sim.getValueFloat(sim.CFL_MAX_TIMESTEPSIZE),
        "maxError": ts.getValueFloat(sph.TimeStepDFSPH.MAX_ERROR),
        "maxErrorV": ts.getValueFloat(sph.TimeStepDFSPH.MAX_ERROR_V),
        "viscosity": fm.getViscosityBase().getValueFloat(sph.Viscosity_Standard.VISCOSITY_COEFFICIENT),
        "xsph": fm.getXSPH().getValueFloat(sph.XSPH.FLUID_COEFFICIENT),
        "stopAt": base.getValueFloat(base.STOP_AT),
    }
    t_init = time.perf_counter() - t0

    st = {"steps": 0, "it": 0, "it_max": 0, "itv": 0, "at_limit": 0, "cb": 0.0,
          "err_sum": 0.0, "err_max": 0.0, "err_n": 0, "t_first": None, "sim_first": None}
    max_it = ts.getValueUInt(sph.TimeStepDFSPH.MAX_ITERATIONS)

    log = open(args.log_steps, "w") if args.log_steps else None
    if log:
        log.write("step,time,dt,v_max\n")

    def on_step():
        c0 = time.perf_counter()
        st["steps"] += 1
        if log:
            v = np.frombuffer(fm.getFieldBuffer("velocity"), dtype=np.float32, count=3 * n)
            v_max = float(np.sqrt((v.reshape(n, 3) ** 2).sum(axis=1).max()))
            log.write("%d,%.6f,%.4e,%.4e\n" % (st["steps"], tm.getTime(), tm.getTimeStepSize(), v_max))
        it = ts.getValueUInt(it_id)
        st["it"] += it
        st["it_max"] = max(st["it_max"], it)
        st["at_limit"] += it >= max_it
        st["itv"] += ts.getValueUInt(itv_id)
        if not args.no_density_error and st["steps"] > 1:
            # The density field holds the densities computed at the start of this step, i.e. at
            # the positions the previous step's constant-density solve produced.
            rho = np.frombuffer(fm.getFieldBuffer("density"), dtype=np.float32, count=n)
            e = float(np.maximum(rho / rho0 - 1.0, 0.0).mean())
            st["err_sum"] += e
            st["err_max"] = max(st["err_max"], e)
            st["err_n"] += 1
        if st["t_first"] is None:
            st["t_first"] = c0
            st["sim_first"] = tm.getTime()
        st["t_last"] = c0
        st["sim_last"] = tm.getTime()
        st["cb"] += time.perf_counter() - c0

    base.setTimeStepCB(on_step)
    t1 = time.perf_counter()
    base.runSimulation()
    wall_loop = time.perf_counter() - t1 - st["cb"]
    sim_time = tm.getTime()
    simstep = sum(v.totalTime for v in sph.Utilities.Timing.m_averageTimes.values()
                  if v.name == "SimStep") / 1e3
    counts = {k: (v.sum, v.numberOfCalls) for k, v in sph.Utilities.Counting.m_averageCounts.items()}
    nb = sum(sim.getBoundaryModel(i).numberOfParticles() for i in range(sim.numberOfBoundaryModels()))
    if args.dump:
        fields = {}
        for k in range(fm.numberOfFields()):
            fld = fm.getField(k)
            width = {0: 1, 1: 3}.get(int(fld.type), None)
            if width is None:
                continue
            try:
                buf = np.frombuffer(fm.getFieldBuffer(fld.name), dtype=np.float32, count=n * width)
            except Exception:  # fields of other types (ids, ints) are left out
                continue
            fields[fld.name] = buf.reshape(n, width) if width == 3 else buf.copy()
        np.savez(args.dump, **fields)
        print("splash: dumped fields %s to %s" % (sorted(fields), args.dump))
    base.cleanup()

    steps = st["steps"]
    # Steady-state rate from the first to the last callback (skips the first step and the
    # deferred init inside runSimulation), minus the time spent in the callback itself.
    steady = st["t_last"] - st["t_first"] - st["cb"]
    steady_sim = st["sim_last"] - st["sim_first"]
    print("splash: SPlisHSPlasH %s DFSPH (pysplishsplash), scene %s" % (version, scene_path))
    print("splash: settings " + json.dumps({k: round(v, 6) if isinstance(v, float) else v
                                            for k, v in settings.items()}))
    print("splash: fluid lattice %s = %d expected, wall box %s .. %s" % (
        geo["fluid_lattice"], geo["fluid_expected"],
        [round(x, 4) for x in geo["wall_min"]], [round(x, 4) for x in geo["wall_max"]]))
    print("splash: particles %d fluid, %d boundary" % (n, nb))
    print("splash: init %.2f s (scene, sampling; not timed below)" % t_init)
    print("splash: simulated %.4f s in %d steps, mean dt %.3e s" % (sim_time, steps, sim_time / max(steps, 1)))
    print("splash: wall %.3f s, %.3f ms per step, %.3f us per particle-step, %.3f s per simulated second" % (
        wall_loop, 1e3 * wall_loop / steps, 1e6 * wall_loop / (steps * n), wall_loop / sim_time))
    print("splash: SimStep timer %.3f s (%.3f ms per step); steady steps 2..%d: %.3f ms per step, %.3f s per simulated second" % (
        simstep, 1e3 * simstep / steps, steps, 1e3 * steady / max(steps - 1, 1), steady / max(steady_sim, 1e-12)))
    print("splash: density solve %.2f iterations per step (max %d, %d steps at the limit %d), divergence solve %.2f iterations per step" % (
        st["it"] / steps, st["it_max"], st["at_limit"], max_it, st["itv"] / steps))
    if "DFSPH - iterations" in counts:
        s, c = counts["DFSPH - iterations"]
        print("splash: counter 'DFSPH - iterations' %.2f per step over %d steps" % (s / max(c, 1), c))
    if st["err_n"]:
        print("splash: realized mean compression %.4f %% (max %.4f %%) of rho0, from the density field each step" % (
            100 * st["err_sum"] / st["err_n"], 100 * st["err_max"]))
    print("splash: callback overhead %.3f s (subtracted)" % st["cb"])
    # SPlisHSPlasH's own stage timers (Utilities::Timing), the profile to set beside unisph's.
    timers = {}
    for v in sph.Utilities.Timing.m_averageTimes.values():
        total, calls = timers.get(v.name, (0.0, 0))
        timers[v.name] = (total + v.totalTime / 1e3, calls + getattr(v, "counter", 0))
    print("splash: profile (its timers; nested timers are included in their parents)")
    print("splash:   %-32s %10s %7s %14s" % ("timer", "total [s]", "share", "per step [ms]"))
    for name, (total, calls) in sorted(timers.items(), key=lambda kv: -kv[1][0]):
        print("splash:   %-32s %10.3f %6.1f %% %14.3f" % (
            name, total, 100 * total / max(simstep, 1e-12), 1e3 * total / max(steps, 1)))
    # One machine-readable line for dam_break.sh.
    print("SPLASH_RESULT " + json.dumps({
        "particles": n, "boundary": nb, "steps": steps, "sim_time": sim_time, "wall": wall_loop,
        "simstep_wall": simstep, "init": t_init, "density_iterations": st["it"] / steps,
        "divergence_iterations": st["itv"] / steps,
        "mean_compression": st["err_sum"] / st["err_n"] if st["err_n"] else None,
    }))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
