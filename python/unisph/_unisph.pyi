"""Type stubs of the native module (crates/unisph-py)."""

import os
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class SceneError(Exception):
    """A scene was refused; the message names the file (``<dict>`` for from_dict), the JSON path
    and what was expected, exactly as ``unisph run`` prints it."""

class SimulationError(Exception):
    """The simulation could not go on (blow-up, collapsed time step) or a frame could not be
    written."""

def scene_schema() -> str:
    """The JSON Schema of scene files, as ``unisph schema`` prints it."""

class Simulation:
    @staticmethod
    def from_file(
        path: Union[str, os.PathLike[str]],
        threads: Optional[int] = None,
        max_memory: Optional[int] = None,
    ) -> "Simulation":
        """Load, validate and build a scene file. Raises SceneError. `threads`: step on a pool
        of that many threads of this simulation's own (default: rayon's global pool, all
        cores); results do not depend on it. ValueError unless positive and at most four per
        core. `max_memory` (bytes): SceneError, naming the object, for a scene whose objects
        would need more, counted before anything is sampled (default: the memory available)."""
    @staticmethod
    def from_dict(
        scene: Mapping[str, Any],
        base_dir: Optional[Union[str, os.PathLike[str]]] = None,
        name: str = "scene",
        threads: Optional[int] = None,
        max_memory: Optional[int] = None,
    ) -> "Simulation":
        """Build a scene given as a dict with a scene file's layout. Raises TypeError if `scene`
        is not a dict, SceneError if it is refused. Relative paths resolve against `base_dir`.
        `threads` and `max_memory` as in `from_file`."""
    @staticmethod
    def load(
        path: Union[str, os.PathLike[str]],
        threads: Optional[int] = None,
        max_memory: Optional[int] = None,
    ) -> "Simulation":
        """Go on from a checkpoint written by `save` (or by `unisph run --checkpoint-every`):
        the scene is built again and its state loaded, so stepping gives what the saved
        simulation would have, bit for bit. Raises SceneError for a damaged or foreign file, or
        a scene that no longer builds. `threads` and `max_memory` as in `from_file`."""
    def render(
        self,
        path: Optional[Union[str, os.PathLike[str]]] = None,
        attribute: Optional[str] = "velocity",
        size: Tuple[int, int] = (640, 360),
        camera_position: Optional[Sequence[float]] = None,
        camera_target: Optional[Sequence[float]] = None,
        fov: Optional[float] = None,
    ) -> bytes:
        """A PNG image of the particles as they are now (also written to `path` if given): each a
        shaded sphere of the particle radius coloured by `attribute` (a vector by its length,
        "material" by material, None: one colour) over its present range, with a colour bar,
        the time and the box containers' edges. The camera frames the particles unless
        `camera_position` / `camera_target` (m) or `fov` (degrees) are given. ValueError for an
        unknown attribute, a size outside 16..8192 or a fov outside (1, 170)."""
    def _repr_png_(self) -> bytes:
        """What Jupyter shows: `render()` at its defaults."""
    def save(self, path: Union[str, os.PathLike[str]]) -> None:
        """Write a checkpoint of the simulation as it stands (atomically): every particle field,
        the solvers' warm starts, each method's state, the clock and the scene. Raises
        SimulationError if the file cannot be written."""

    @property
    def threads(self) -> Optional[int]:
        """Threads of this simulation's own pool, or None (rayon's global pool)."""
    @property
    def time(self) -> float:
        """Simulated time (s)."""
    @property
    def dt(self) -> float:
        """The last step's Δt (s); 0 before the first step."""
    @property
    def step_count(self) -> int:
        """Steps taken so far."""
    @property
    def end_time(self) -> float:
        """The scene's end time (s), the default `until` of run()."""
    @property
    def frame_rate(self) -> float:
        """Frames per simulated second."""
    @property
    def particle_count(self) -> int:
        """Number of dynamic particles n."""
    @property
    def materials(self) -> list[str]:
        """Material names; `material[k]` indexes this list."""
    @property
    def body_names(self) -> list[str]:
        """The rigid bodies' names (their JSON paths, "objects[3]"); row b of every body array is
        body b. Empty without rigid bodies."""
    @property
    def body_position(self) -> npt.NDArray[np.floating]:
        """Centres of mass of the rigid bodies (m), shape (bodies, 3), a copy."""
    @property
    def body_orientation(self) -> npt.NDArray[np.floating]:
        """Orientations as unit quaternions (x, y, z, w), shape (bodies, 4), a copy."""
    @property
    def body_velocity(self) -> npt.NDArray[np.floating]:
        """Velocities of the bodies' centres (m/s), shape (bodies, 3), a copy."""
    @property
    def body_angular_velocity(self) -> npt.NDArray[np.floating]:
        """Angular velocities (rad/s, world frame), shape (bodies, 3), a copy."""
    def set_body_velocity(
        self,
        body: int,
        velocity: Sequence[float],
        angular_velocity: Optional[Sequence[float]] = None,
    ) -> None:
        """Script a kinematic body ("kinematic": true): its velocity and angular velocity from
        the next step on. ValueError for a dynamic body, an unknown index or values that are not
        three finite numbers."""

    def step(self, max_dt: Optional[float] = None) -> float:
        """One adaptive step of at most `max_dt` s; returns Δt. Raises SimulationError, or
        ValueError for a non-positive `max_dt`."""
    def advance(self, duration: float) -> None:
        """Advance by `duration` s exactly. Raises SimulationError, or ValueError if negative."""
    def run(
        self,
        until: Optional[float] = None,
        on_frame: Optional[Callable[["Simulation", int], Any]] = None,
        progress: bool = False,
    ) -> int:
        """Run until `until` s (default end_time), calling on_frame(sim, k) once at each frame
        time k / frame_rate reached (k ≥ 1). Returns the number of frames reported. With
        `progress`, a one-line bar on sys.stderr. Raises SimulationError; TypeError if on_frame
        is not callable; exceptions from on_frame propagate."""

    @property
    def position(self) -> npt.NDArray[np.float32]:
        """(n, 3) positions (m), a copy in creation order."""
    @position.setter
    def position(self, value: npt.ArrayLike) -> None:
        """Set from an (n, 3) float32/float64 array: ValueError for a wrong shape or non-finite
        values, TypeError for another dtype or a non-array."""
    @property
    def velocity(self) -> npt.NDArray[np.float32]:
        """(n, 3) velocities (m/s), a copy in creation order."""
    @velocity.setter
    def velocity(self, value: npt.ArrayLike) -> None:
        """Set like `position`."""
    @property
    def density(self) -> npt.NDArray[np.float32]:
        """(n,) densities (kg/m³) of the last step."""
    @property
    def pressure(self) -> npt.NDArray[np.float32]:
        """(n,) pressures (Pa) that acted over the last step (DFSPH: both solves together)."""
    @property
    def material(self) -> npt.NDArray[np.int32]:
        """(n,) material indices into `materials`."""
    @property
    def mass(self) -> npt.NDArray[np.float32]:
        """(n,) masses (kg)."""
    @property
    def stats(self) -> dict[str, Any]:
        """The last step's solver statistics: one key per solve any method reports ("density",
        "divergence", "viscosity", "elasticity", ...: None, or a dict of "iterations", "error",
        "converged"; a CG solve's error is its |r|/|b|), one int per count ("contacts") and
        "compression" (realised mean compression)."""
    @property
    def fields(self) -> list[str]:
        """Names of the per-particle fields this simulation can give: the particles' own
        (velocity, density, pressure, material, id) and those of the scene's methods."""
    def field(self, name: str) -> npt.NDArray[Any]:
        """One field as a copy in creation order: (n, 3) for a vector, (n,) otherwise.
        ValueError for an unknown name."""

    def write_frame(
        self,
        path: Union[str, os.PathLike[str]],
        format: Optional[str] = None,
        attributes: Optional[Sequence[str]] = None,
    ) -> None:
        """Write one frame: "vtu" or "ply" (default from the extension), attributes from
        `fields` (default all). ValueError for an unknown format or attribute, SimulationError
        if the file cannot be written."""
