"""Run SPlisHSPlasH's DamBreakWithObjects.json as shipped with pysplishsplash, headless, and print
its timing; write the same set-up as a unisph scene (--unisph-out) for bench/objects.sh.

SPlisHSPlasH's scene: a 1.5 m water cube (r = 0.025 m) in a 3.1 x 8 x 1.6 m box, DFSPH
(maxError 0.05 %, maxErrorV 0.1 %), volume-map boundaries, and three dynamic bodies (a sphere
of radius 0.2 m at 200 kg/m³, a cylinder 0.2 m across and 0.5 m tall at 700 kg/m³, a torus at
100 kg/m³) coupled to the fluid through their boundary samples, colliding through its PBD
rigid-body solver. The unisph scene has the same water, box, bodies (the same OBJ models,
scaled into bench/out) and solver tolerances, with the bodies inside the pressure solve.

Must be imported with the system libGLdispatch preloaded and OMP_NUM_THREADS set (see
objects.sh).
"""

import argparse
import glob
import json
import math
import os
import sys
import time


def data_dir():
    for root in {sys.prefix, os.path.dirname(sys.executable)}:
        hits = glob.glob(os.path.join(root, "**", "Scenes", "DamBreakWithObjects.json"), recursive=True)
        if hits:
            return os.path.dirname(os.path.dirname(os.path.abspath(sorted(hits)[0])))
    raise SystemExit("DamBreakWithObjects.json not found in the pysplishsplash package data")


def read_obj(path):
    vs, fs = [], []
    for line in open(path):
        p = line.split()
        if not p:
            continue
        if p[0] == "v":
            vs.append([float(x) for x in p[1:4]])
        elif p[0] == "f":
            fs.append([int(x.split("/")[0]) for x in p[1:]])
    return vs, fs


def write_obj(path, vs, fs):
    with open(path, "w") as f:
        for v in vs:
            f.write("v %.9g %.9g %.9g\n" % tuple(v))
        for t in fs:
            f.write("f " + " ".join(str(i) for i in t) + "\n")


def euler_xyz(axis, angle):
    """Euler angles (degrees; about x, then y, then z, as unisph's `rotation`) of a rotation by
    `angle` rad about `axis`."""
    n = math.sqrt(sum(a * a for a in axis))
    x, y, z = (a / n for a in axis)
    c, s, t = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    r = [[t * x * x + c, t * x * y - s * z, t * x * z + s * y],
         [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
         [t * x * z - s * y, t * y * z + s * x, t * z * z + c]]
    ry = math.asin(max(-1.0, min(1.0, -r[2][0])))
    rx = math.atan2(r[2][1], r[2][2])
    rz = math.atan2(r[1][0], r[0][0])
    return [math.degrees(rx), math.degrees(ry), math.degrees(rz)]


def unisph_scene(scene, data, out, end_time):
    """The unisph scene of the same set-up, its scaled meshes written into `out`."""
    cfg = scene["Configuration"]
    r = cfg["particleRadius"]
    fb = scene["FluidBlocks"][0]
    t = fb["translation"]
    lo = [fb["start"][a] + t[a] for a in range(3)]
    hi = [fb["end"][a] + t[a] for a in range(3)]
    objects = [{"type": "fluid_block", "material": "water", "min": lo, "max": hi}]
    for rb in scene["RigidBodies"]:
        if not rb.get("isDynamic"):
            c, s = rb["translation"], rb["scale"]
            objects.append({"type": "box_container", "min": [c[a] - s[a] / 2 for a in range(3)],
                            "max": [c[a] + s[a] / 2 for a in range(3)]})
            continue
        src = os.path.normpath(os.path.join(data, "Scenes", rb["geometryFile"]))
        vs, fs = read_obj(src)
        vs = [[v[a] * rb["scale"][a] for a in range(3)] for v in vs]
        name = os.path.join(out, "body_%d.obj" % rb["id"])
        write_obj(name, vs, fs)
        objects.append({"type": "rigid_mesh", "path": name, "translation": rb["translation"],
                        "density": rb["density"], "friction": rb.get("friction", 0.2),
                        "rotation": euler_xyz(rb["rotationAxis"], rb["rotationAngle"])})
    dfsph = cfg["DFSPH"]
    return {
        "simulation": {
            "particle_radius": r, "end_time": end_time, "frame_rate": 1,
            # SPlisHSPlasH's CFL step is cflFactor · 0.4 · 2r / v_max.
            "time_step": {"cfl": 0.4 * cfg["cflFactor"], "max": cfg["cflMaxTimeStepSize"]},
            # maxError is in % of rho0 (as ours); maxErrorV in % per step, here 0.1 % per step
            # at the ~4 ms steps of this scene = 25 %/s.
            "pressure": {"method": "dfsph", "max_density_error": dfsph["maxError"],
                         "max_divergence_error": dfsph["maxErrorV"] / 0.004,
                         "min_iterations": dfsph["minIterations"], "max_iterations": dfsph["maxIterations"]},
        },
        "materials": {"water": {"density": 1000,
                                "viscosity": {"method": "standard", "dynamic_viscosity": 10.0}}},
        "objects": objects,
        "output": {"formats": ["ply"], "attributes": []},
    }


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--end-time", type=float, default=2.0)
    ap.add_argument("--out", default=os.path.join(here, "out", "splash_objects"))
    ap.add_argument("--unisph-out", help="write the unisph scene here and exit")
    args = ap.parse_args()
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    data = data_dir()
    src = os.path.join(data, "Scenes", "DamBreakWithObjects.json")
    with open(src) as f:
        scene = json.load(f)
    if args.unisph_out:
        with open(args.unisph_out, "w") as f:
            json.dump(unisph_scene(scene, data, out, args.end_time), f, indent=1)
        print("unisph scene written to %s" % args.unisph_out)
        return

    import pysplishsplash as sph

    scene["Configuration"]["stopAt"] = args.end_time
    for rb in scene["RigidBodies"]:
        rb["geometryFile"] = os.path.normpath(os.path.join(data, "Scenes", rb["geometryFile"]))
    path = os.path.join(out, "scene.json")
    with open(path, "w") as f:
        json.dump(scene, f, indent=1)
    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=path, useGui=False, outputDir=out, stopAt=args.end_time,
              initialPause=False, useCache=False)
    base.initSimulation()
    base.setValueFloat(base.STOP_AT, args.end_time)
    sim = sph.Simulation.getCurrent()
    ts = sim.getTimeStep()
    fm = sim.getFluidModel(0)
    tm = sph.TimeManager.getCurrent()
    n = fm.numActiveParticles()
    st = {"steps": 0, "it": 0, "itv": 0, "t_first": None}

    def on_step():
        c0 = time.perf_counter()
        st["steps"] += 1
        st["it"] += ts.getValueUInt(sph.TimeStepDFSPH.SOLVER_ITERATIONS)
        st["itv"] += ts.getValueUInt(sph.TimeStepDFSPH.SOLVER_ITERATIONS_V)
        if st["t_first"] is None:
            st["t_first"], st["sim_first"] = c0, tm.getTime()
        st["t_last"], st["sim_last"] = c0, tm.getTime()

    base.setTimeStepCB(on_step)
    t1 = time.perf_counter()
    base.runSimulation()
    wall = time.perf_counter() - t1
    sim_time = tm.getTime()
    nb = sim.numberOfBoundaryModels()  # volume maps: one per body, no boundary particles
    base.cleanup()
    steps = st["steps"]
    print("splash: %d fluid particles, %d volume-map boundaries; %.4f s simulated in %d steps" % (n, nb, sim_time, steps))
    print("splash: wall %.3f s, %.3f ms per step, %.3f s per simulated second; density %.2f, divergence %.2f iterations per step" % (
        wall, 1e3 * wall / steps, wall / sim_time, st["it"] / steps, st["itv"] / steps))


if __name__ == "__main__":
    main()
