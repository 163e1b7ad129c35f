"""unisph: SPH for graphics research, driven from Python.

    import unisph
    sim = unisph.Simulation.from_file("scenes/dam_break.json")
    sim.run(until=1.0, on_frame=lambda s, k: print(k, s.time))

Per-particle arrays (``position``, ``velocity``, ``density``, ``pressure``, ``material``,
``mass``) are numpy copies in creation order: row k is the same particle in every call and
in every exported frame. Stepping releases the GIL.
"""

from ._unisph import SceneError, Simulation, SimulationError, __version__, scene_schema

__all__ = ["Simulation", "SceneError", "SimulationError", "scene_schema", "__version__"]
