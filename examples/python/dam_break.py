"""Dam break from Python: run the DFSPH example scene for half a second, print the surge front
at every frame and write each frame as PLY. Run from the repository root after
`pip install ./python`:

    python examples/python/dam_break.py
"""

import os

import numpy as np

import unisph

sim = unisph.Simulation.from_file("scenes/dam_break_dfsph.json")
os.makedirs("out/python", exist_ok=True)


def report(s, frame):
    speed = np.linalg.norm(s.velocity, axis=1)
    front = s.position[:, 0].max()
    print(f"frame {frame}: t = {s.time:.3f} s, front at x = {front:.3f} m, fastest {speed.max():.2f} m/s")
    s.write_frame(f"out/python/dam_break_{frame:04d}.ply", attributes=["velocity", "pressure"])


sim.run(until=0.5, on_frame=report, progress=True)
print(sim, sim.stats)
