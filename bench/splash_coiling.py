"""Run one of SPlisHSPlasH's own coiling scenes (data/Scenes/CoilingModel_<method>.json of the
pysplishsplash package), headless, and print its timing and viscosity-solver iterations.

The scene is taken as shipped (DFSPH, r = 0.025 m, a 3 x 3 x 239-particle column about 12 m tall
dropped on a 3 x 0.5 x 3 m box, tilted gravity); only stopAt is set, and --akinci switches the
walls from volume maps to Akinci particles. Driven like splash_dam_break.py (SimulatorBase, a
step callback that reads the solver iterations). Must run with the system libGLdispatch
preloaded and OMP_NUM_THREADS set (see coiling.sh).
"""

import argparse
import glob
import json
import os
import sys
import time


def find_scene(method):
    for root in {sys.prefix, os.path.dirname(sys.executable)}:
        hits = glob.glob(os.path.join(root, "**", "Scenes", "CoilingModel_%s.json" % method), recursive=True)
        if hits:
            return os.path.abspath(sorted(hits)[0])
    raise SystemExit("CoilingModel_%s.json not found in the pysplishsplash package data" % method)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="Weiler2018", choices=["Weiler2018", "Takahashi2015", "Peer2015"])
    ap.add_argument("--end-time", type=float, default=2.0)
    ap.add_argument("--akinci", action="store_true", help="Akinci 2012 wall particles instead of volume maps")
    ap.add_argument("--track", metavar="FILE.csv",
                    help="every 0.05 s, write the centre of the rope's particles 0.3-0.6 m above "
                    "the floor (t, count, x, z): coiling turns it round the axis, folding swings it")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "splash_coiling"))
    args = ap.parse_args()

    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    src = find_scene(args.method)
    with open(src) as f:
        scene = json.load(f)
    scene["Configuration"]["stopAt"] = args.end_time
    if args.akinci:
        scene["Configuration"]["boundaryHandlingMethod"] = 0
    # Relative paths (the floor's UnitBox.obj) resolve against the scene's folder.
    for rb in scene.get("RigidBodies", []):
        rb["geometryFile"] = os.path.normpath(os.path.join(os.path.dirname(src), rb["geometryFile"]))
    path = os.path.join(out, "scene.json")
    with open(path, "w") as f:
        json.dump(scene, f, indent=1)

    import importlib.metadata
    import numpy as np
    import pysplishsplash as sph

    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=path, useGui=False, outputDir=out, stopAt=args.end_time,
              initialPause=False, useCache=False)
    base.initSimulation()
    base.setValueFloat(base.STOP_AT, args.end_time)
    sim = sph.Simulation.getCurrent()
    fm = sim.getFluidModel(0)
    tm = sph.TimeManager.getCurrent()
    ts = sim.getTimeStep()
    visc = fm.getViscosityBase()
    cls = getattr(sph, "Viscosity_" + args.method)
    n = fm.numActiveParticles()
    def read_iterations():
        for get in ("getValueUInt", "getValueInt"):
            try:
                return int(getattr(visc, get)(cls.ITERATIONS))
            except Exception:
                continue
        return 0

    print("splash: viscosity parameters", {k: getattr(cls, k) for k in ("ITERATIONS", "MAX_ITERATIONS", "MAX_ERROR", "VISCOSITY_COEFFICIENT")},
          "iterations read as", read_iterations(), type(visc).__name__)
    st = {"steps": 0, "vit": 0, "vit_max": 0, "it": 0, "cb": 0.0, "t_first": None}

    track = open(args.track, "w") if args.track else None
    if track:
        track.write("t,count,x,z\n")
    st["next_track"] = 0.0

    def on_step():
        c0 = time.perf_counter()
        st["steps"] += 1
        if track and tm.getTime() >= st["next_track"]:
            st["next_track"] += 0.05
            p = np.frombuffer(fm.getFieldBuffer("position"), dtype=np.float32, count=3 * n).reshape(n, 3)
            band = (p[:, 1] > 0.3) & (p[:, 1] < 0.6)
            if band.any():
                c = p[band].mean(axis=0)
                track.write("%.4f,%d,%.5f,%.5f\n" % (tm.getTime(), band.sum(), c[0], c[2]))
        vit = read_iterations()
        st["vit"] += vit
        st["vit_max"] = max(st["vit_max"], vit)
        st["it"] += ts.getValueUInt(sph.TimeStepDFSPH.SOLVER_ITERATIONS)
        if st["t_first"] is None:
            st["t_first"], st["sim_first"] = c0, tm.getTime()
        st["t_last"], st["sim_last"] = c0, tm.getTime()
        st["cb"] += time.perf_counter() - c0

    base.setTimeStepCB(on_step)
    t1 = time.perf_counter()
    base.runSimulation()
    wall = time.perf_counter() - t1 - st["cb"]
    sim_time = tm.getTime()
    x = np.frombuffer(fm.getFieldBuffer("position"), dtype=np.float32, count=3 * n).reshape(n, 3)
    top = float(x[:, 1].max())
    spread = float(np.sqrt(x[:, 0] ** 2 + x[:, 2] ** 2).max())
    # Volume maps have no particles.
    nb = sum(getattr(sim.getBoundaryModel(i), "numberOfParticles", lambda: 0)()
             for i in range(sim.numberOfBoundaryModels()))
    base.cleanup()
    steps = st["steps"]
    result = {
        "code": "SPlisHSPlasH %s" % importlib.metadata.version("pysplishsplash"),
        "method": args.method,
        "walls": "Akinci particles" if args.akinci else "volume maps",
        "particles": n,
        "boundary_particles": nb,
        "sim_time": sim_time,
        "steps": steps,
        "wall": wall,
        "ms_per_step": 1e3 * wall / steps,
        "viscosity_iterations": st["vit"] / steps,
        "viscosity_iterations_max": st["vit_max"],
        "density_iterations": st["it"] / steps,
        "top": top,
        "spread": spread,
    }
    print("splash: " + json.dumps(result))
    print("SPLASH_RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
