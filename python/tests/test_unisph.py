"""The Python module against physics and its documented errors (issue #5)."""

import math
import struct

import numpy as np
import pytest

import unisph


def column(method="dfsph"):
    """The Rust test's resting column (crates/unisph-scene/tests/implicit.rs): 10 x 20 x 10
    particles, d = 2 cm, in a closed 0.2 x 0.6 x 0.2 m box."""
    return {
        "simulation": {
            "particle_radius": 0.01,
            "end_time": 2.0,
            "pressure": {"method": method, "max_iterations": 1000},
        },
        "materials": {
            "water": {
                "density": 1000,
                "viscosity": {
                    "method": "standard",
                    "dynamic_viscosity": 1,
                    "boundary_viscosity": 1,
                },
            }
        },
        "objects": [
            {"type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.2, 0.4, 0.2]},
            {"type": "box_container", "min": [0, 0, 0], "max": [0.2, 0.6, 0.2]},
        ],
    }


def free_block(gravity=(0.0, 0.0, 0.0), end_time=0.1, frame_rate=50):
    """A 6^3 block with no walls and no gravity: a uniform velocity is an exact solution."""
    return {
        "simulation": {
            "particle_radius": 0.01,
            "end_time": end_time,
            "frame_rate": frame_rate,
            "gravity": list(gravity),
            "pressure": {"method": "dfsph"},
        },
        "materials": {"water": {"density": 1000}},
        "objects": [
            {"type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12]}
        ],
    }


@pytest.mark.parametrize("method", ["dfsph", "iisph"])
def test_hydrostatic_column_from_python(method):
    # Settle 1.5 s (the Rust test's 0.6 m column waits 2.5 s for its lattice's collapse to
    # decay), average 50 snapshots over the last 0.5 s; layers are ranked by height, 100 particles each, the
    # particles within two layers of the side walls left out; expected ρ₀ g (H − y) in integral
    # form, g m (r + ½) / A with r particles above.
    sim = unisph.Simulation.from_dict(column(method))
    sim.advance(1.5)
    n = sim.particle_count
    layers = n // 100
    ratio, count = np.zeros(layers), np.zeros(layers)
    for _ in range(50):
        sim.advance(0.01)
        x, p, m = sim.position, sim.pressure, sim.mass
        rank = np.empty(n, dtype=int)
        rank[np.argsort(-x[:, 1], kind="stable")] = np.arange(n)
        inner = (np.abs(x[:, 0] - 0.1) < 0.06) & (np.abs(x[:, 2] - 0.1) < 0.06)
        expected = 9.81 * m * (rank + 0.5) / (0.2 * 0.2)
        np.add.at(ratio, rank[inner] // 100, p[inner] / expected[inner])
        np.add.at(count, rank[inner] // 100, 1)
    r = ratio / count
    # Every layer below the top two, the floor layers included. This 0.2 m column has 36 particles
    # per layer away from the walls, and its layer means scatter by 2–4 % with the particle
    # arrangement (the Rust test measures the 2 % in a 0.6 m column); 6 % bounds that.
    assert np.max(np.abs(r[2:] - 1)) < 0.06, (method, r)
    s = sim.stats["density"]
    assert s["converged"] and s["error"] <= 1e-4
    # The solver's own field: the density solve's pressure alone. Under DFSPH the pressure that
    # acted adds the divergence solve's non-negative share to it; under IISPH they are the same.
    assert "density_pressure" in sim.fields
    q = sim.field("density_pressure")
    assert q.shape == (n,) and q.dtype == np.float32
    if method == "dfsph":
        assert np.all(sim.pressure >= q - 1e-3 * np.abs(q).max())
        assert np.mean(sim.pressure - q) > 0
    else:
        np.testing.assert_array_equal(sim.pressure, q)
    with pytest.raises(ValueError, match="unknown field"):
        sim.field("vorticity")


def test_numpy_round_trip_uniform_translation():
    # With no walls and no gravity a uniform velocity field is pressure- and viscosity-free:
    # after the step every particle has the velocity we set and moved by v dt.
    sim = unisph.Simulation.from_dict(free_block())
    x0 = sim.position.astype(np.float64)
    v = np.tile([0.5, -0.25, 0.125], (sim.particle_count, 1))
    sim.velocity = v
    np.testing.assert_allclose(sim.velocity, v, rtol=0, atol=1e-7)
    dt = sim.step()
    assert dt > 0 and sim.step_count == 1 and math.isclose(sim.time, dt, rel_tol=1e-6)
    np.testing.assert_allclose(sim.velocity, v, rtol=0, atol=1e-4)
    np.testing.assert_allclose(sim.position, x0 + v * dt, rtol=0, atol=1e-6)
    # Positions round-trip too (float32 accepted), in creation order.
    moved = (x0 + [1.0, 0.0, 0.0]).astype(np.float32)
    sim.position = moved
    np.testing.assert_array_equal(sim.position, moved)
    assert sim.density.shape == (sim.particle_count,)
    assert sim.material.dtype == np.int32 and set(sim.material) == {0}
    assert sim.materials == ["water"]


def test_on_frame_is_called_once_per_frame():
    sim = unisph.Simulation.from_dict(free_block(gravity=(0, -9.81, 0), end_time=0.1, frame_rate=50))
    calls = []
    reported = sim.run(on_frame=lambda s, k: calls.append((k, s.time)))
    assert reported == 5
    assert [k for k, _ in calls] == [1, 2, 3, 4, 5]
    for k, t in calls:
        assert abs(t - k / 50) < 1e-6
    assert abs(sim.time - 0.1) < 1e-6
    # Nothing left to run: no further call.
    assert sim.run(on_frame=lambda s, k: calls.append(k)) == 0 and len(calls) == 5


def test_on_frame_exceptions_propagate():
    sim = unisph.Simulation.from_dict(free_block())

    def boom(s, k):
        raise RuntimeError(f"stop at {k}")

    with pytest.raises(RuntimeError, match="stop at 1"):
        sim.run(on_frame=boom)
    assert abs(sim.time - 0.02) < 1e-6


def test_progress_bar_goes_to_stderr(capsys):
    sim = unisph.Simulation.from_dict(free_block(end_time=0.04))
    sim.run(progress=True)
    err = capsys.readouterr().err
    assert "frame 2/2" in err


def test_wrong_shape_is_a_value_error():
    sim = unisph.Simulation.from_dict(free_block())
    n = sim.particle_count
    with pytest.raises(ValueError, match=rf"velocity: expected shape \({n}, 3\)"):
        sim.velocity = np.zeros((n, 2))
    with pytest.raises(ValueError, match="position: expected shape"):
        sim.position = np.zeros((n + 1, 3))
    with pytest.raises(ValueError, match="row 3 is not finite"):
        v = np.zeros((n, 3))
        v[3, 1] = np.nan
        sim.velocity = v


def test_wrong_dtype_is_a_type_error():
    sim = unisph.Simulation.from_dict(free_block())
    n = sim.particle_count
    with pytest.raises(TypeError, match="velocity: expected dtype float32 or float64"):
        sim.velocity = np.zeros((n, 3), dtype=np.int64)
    with pytest.raises(TypeError, match="expected a numpy array"):
        sim.velocity = [[0.0, 0.0, 0.0]] * n


def test_bad_scene_dict_is_a_scene_error():
    scene = column()
    scene["materials"]["water"]["density"] = -5
    with pytest.raises(unisph.SceneError, match=r"<dict>: materials\.water\.density: expected a positive"):
        unisph.Simulation.from_dict(scene)
    scene = column()
    scene["simulation"]["particle_radus"] = 0.01
    with pytest.raises(unisph.SceneError, match="particle_radus"):
        unisph.Simulation.from_dict(scene)
    with pytest.raises(TypeError, match="scene: expected a dict"):
        unisph.Simulation.from_dict([1, 2, 3])
    with pytest.raises(unisph.SceneError, match="not expressible as JSON"):
        unisph.Simulation.from_dict({"simulation": object()})


def test_unknown_method_is_a_scene_error():
    scene = column(method="pcisph")
    with pytest.raises(unisph.SceneError, match="simulation.pressure"):
        unisph.Simulation.from_dict(scene)


def test_missing_file_is_a_scene_error(tmp_path):
    with pytest.raises(unisph.SceneError, match="cannot read the scene file"):
        unisph.Simulation.from_file(tmp_path / "nope.json")


def test_blow_up_is_a_simulation_error():
    sim = unisph.Simulation.from_dict(free_block())
    sim.velocity = np.full((sim.particle_count, 3), 2.0e3)
    with pytest.raises(unisph.SimulationError, match="blew up|collapsed"):
        sim.step()


def test_bad_arguments_are_value_or_type_errors():
    sim = unisph.Simulation.from_dict(free_block())
    with pytest.raises(ValueError, match="max_dt"):
        sim.step(max_dt=-1.0)
    with pytest.raises(ValueError, match="duration"):
        sim.advance(-0.1)
    with pytest.raises(TypeError, match="on_frame: expected a callable"):
        sim.run(on_frame=3)


def test_write_frame_formats(tmp_path):
    sim = unisph.Simulation.from_dict(free_block())
    sim.write_frame(tmp_path / "a.ply", attributes=["velocity", "pressure"])
    head = (tmp_path / "a.ply").read_bytes()[:400].decode("latin-1")
    assert head.startswith("ply") and f"element vertex {sim.particle_count}" in head
    assert "property float pressure" in head or "pressure" in head
    sim.write_frame(tmp_path / "b.vtu")
    assert b"<VTKFile" in (tmp_path / "b.vtu").read_bytes()[:200]
    with pytest.raises(ValueError, match="format"):
        sim.write_frame(tmp_path / "c.xyz")
    with pytest.raises(ValueError, match="unknown attribute"):
        sim.write_frame(tmp_path / "d.ply", attributes=["colour"])
    with pytest.raises(unisph.SimulationError):
        sim.write_frame(tmp_path / "missing" / "e.ply")


def test_readme_example_runs_as_written(tmp_path, monkeypatch):
    # The README's Python block, executed from the repository root (its scene path is relative to
    # it); the frame it writes goes to a temporary folder.
    import pathlib
    import re

    root = pathlib.Path(__file__).resolve().parents[2]
    text = (root / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert len([l for l in block.splitlines() if l.strip()]) <= 10, "the README example grew"
    monkeypatch.chdir(root)
    code = block.replace('"frame.ply"', repr(str(tmp_path / "frame.ply")))
    exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "frame.ply").stat().st_size > 0


def test_stepping_releases_the_gil():
    # A Python thread keeps counting while the main thread is inside advance(): it could not if
    # the step held the GIL.
    import threading

    sim = unisph.Simulation.from_dict(column())
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(1)

    t = threading.Thread(target=count)
    t.start()
    try:
        before = len(ticks)
        sim.advance(0.05)
        during = len(ticks) - before
    finally:
        stop.set()
        t.join()
    assert sim.step_count > 5
    assert during > 1000, during


def test_scene_errors_read_as_the_cli_prints_them(tmp_path):
    # `unisph check` prints "error: <message>" for a refused scene; the exception carries the
    # same message. The binary is the one `cargo test --release` built (CI runs that first).
    import pathlib
    import subprocess

    exe = pathlib.Path(__file__).resolve().parents[2] / "target" / "release" / "unisph"
    if not exe.exists():
        pytest.skip(f"{exe} not built (cargo build --release -p unisph-cli)")
    scene = column()
    scene["objects"][0]["max"] = [0.2, 0.4]
    path = tmp_path / "bad.json"
    import json

    path.write_text(json.dumps(scene))
    out = subprocess.run([str(exe), "check", str(path)], capture_output=True, text=True)
    assert out.returncode == 2
    with pytest.raises(unisph.SceneError) as e:
        unisph.Simulation.from_file(path)
    assert out.stderr.strip() == f"error: {e.value}"


def small_dam_break():
    return {
        "simulation": {"particle_radius": 0.01, "end_time": 0.3, "pressure": {"method": "dfsph"}},
        "materials": {"water": {"density": 1000, "viscosity": {"method": "standard", "dynamic_viscosity": 1}}},
        "objects": [
            {"type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.1, 0.2, 0.1]},
            {"type": "box_container", "min": [0, 0, 0], "max": [0.4, 0.3, 0.1]},
        ],
    }


def test_results_do_not_depend_on_the_number_of_threads():
    # A dam break stepped on pools of 1 and 3 threads of the simulations' own: the same steps
    # and bit-identical particles.
    runs = []
    for n in (1, 3):
        sim = unisph.Simulation.from_dict(small_dam_break(), threads=n)
        assert sim.threads == n
        sim.advance(0.15)
        runs.append((sim.step_count, sim.position, sim.velocity, sim.pressure))
    (s1, x1, v1, p1), (s3, x3, v3, p3) = runs
    assert s1 == s3 and s1 > 20
    assert np.array_equal(x1, x3) and np.array_equal(v1, v3) and np.array_equal(p1, p3)
    assert np.abs(v1).max() > 0.5  # the column did collapse
    for bad in (0, -2):
        with pytest.raises(ValueError, match="threads: expected a positive number"):
            unisph.Simulation.from_dict(small_dam_break(), threads=bad)
    assert unisph.Simulation.from_dict(small_dam_break()).threads is None
    # threads=100000 spawned threads until stopped (issue 23, defect 15).
    with pytest.raises(ValueError, match=r"threads: expected at most \d+ \(four per core"):
        unisph.Simulation.from_dict(small_dam_break(), threads=100000)


def test_a_scene_too_large_for_the_memory_is_refused_before_it_is_sampled():
    # A particle radius of 1e-5 m in the dam break's box aborted the process on a failed
    # allocation (issue 23, defect 2); the size is counted first and refused with the object.
    scene = small_dam_break()
    scene["simulation"]["particle_radius"] = 1e-5
    with pytest.raises(unisph.SceneError, match=r"objects\[0\]: this object alone is 2.5e11 particles"):
        unisph.Simulation.from_dict(scene)
    # Within the machine's memory but beyond max_memory: refused the same way, naming the limit.
    with pytest.raises(unisph.SceneError, match="more than the 64 KiB limit given"):
        unisph.Simulation.from_dict(small_dam_break(), max_memory=1 << 16)
    with pytest.raises(ValueError, match="max_memory: expected a positive number of bytes"):
        unisph.Simulation.from_dict(small_dam_break(), max_memory=0)
    assert unisph.Simulation.from_dict(small_dam_break(), max_memory=1 << 30).step_count == 0


def test_an_elastic_cube_in_free_fall_falls_as_a_rigid_body_and_reports_its_solve():
    # A free elastic cube under gravity, no walls: its centre of mass falls by g t^2 / 2 (symplectic
    # Euler on constant steps gives g t (t + dt) / 2) and it stays undeformed, so every particle
    # moves the same.
    scene = {
        "simulation": {
            "particle_radius": 0.02,
            "end_time": 0.2,
            "time_step": {"initial": 0.002, "max": 0.002},
            "pressure": {"method": "dfsph"},
        },
        "materials": {
            "rubber": {
                "density": 1100,
                "elasticity": {"method": "peer2018", "youngs_modulus": 1e6, "poisson_ratio": 0.3},
            }
        },
        "objects": [{"type": "elastic_block", "material": "rubber", "min": [0, 0, 0], "max": [0.2, 0.2, 0.2]}],
    }
    sim = unisph.Simulation.from_dict(scene)
    x0 = sim.position.astype(np.float64)
    sim.advance(0.2)
    t, dt = sim.time, 0.002
    dy = sim.position.astype(np.float64)[:, 1] - x0[:, 1]
    expected = -0.5 * 9.81 * t * (t + dt)
    # Mean within 0.5 %, spread (deformation) below 0.1 mm.
    assert abs(dy.mean() - expected) < 0.005 * abs(expected), (dy.mean(), expected)
    assert dy.max() - dy.min() < 1e-4, dy.max() - dy.min()
    e = sim.stats["elasticity"]
    assert e is not None and e["converged"] and e["iterations"] >= 0
    # One body and nothing else: no pair for the contact guard.
    assert sim.stats["contacts"] == 0


def test_implicit_viscosity_reports_its_solve_and_keeps_a_honey_block_bounded():
    # A 0.1 m block of honey-like fluid (Weiler 2018, 1e3 Pa s) in a box: every step reports a
    # converged viscosity solve, and nothing moves fast (its explicit limit would be 100x below
    # the step it takes).
    scene = {
        "simulation": {"particle_radius": 0.01, "end_time": 0.1, "pressure": {"method": "dfsph"}},
        "materials": {
            "honey": {
                "density": 1000,
                "viscosity": {"method": "weiler2018", "dynamic_viscosity": 1000, "boundary_viscosity": 1000},
            }
        },
        "objects": [
            {"type": "fluid_block", "material": "honey", "min": [0, 0, 0], "max": [0.1, 0.1, 0.1]},
            {"type": "box_container", "min": [0, 0, 0], "max": [0.3, 0.2, 0.1]},
        ],
    }
    sim = unisph.Simulation.from_dict(scene)
    sim.advance(0.1)
    v = sim.stats["viscosity"]
    assert v is not None and v["converged"] and v["iterations"] > 0, v
    assert v["error"] <= 1e-3
    assert np.abs(sim.velocity).max() < 0.1


def test_a_method_field_reaches_numpy_and_frames(tmp_path):
    # Akinci 2013's surface normals: about one at the surface of a free block, near zero inside.
    scene = free_block()
    scene["materials"]["water"]["surface_tension"] = {"method": "akinci2013", "surface_tension": 0.07}
    sim = unisph.Simulation.from_dict(scene)
    assert "surface_normal" in sim.fields
    sim.step()
    n = np.linalg.norm(sim.field("surface_normal"), axis=1)
    assert n.shape == (sim.particle_count,)
    x = sim.position
    lo, hi = x.min(axis=0), x.max(axis=0)
    d = 2 * 0.01  # the block's spacing
    inside = np.all((x > lo + 1.5 * d) & (x < hi - 1.5 * d), axis=1)
    surface = np.any((x < lo + 0.5 * d) | (x > hi - 0.5 * d), axis=1)
    assert inside.any() and surface.any()
    assert n[inside].max() < 0.05 and n[surface].min() > 0.3, (n[inside].max(), n[surface].min())
    sim.write_frame(tmp_path / "n.ply", attributes=["surface_normal"])
    head = (tmp_path / "n.ply").read_bytes()[:400].decode("latin-1")
    assert "property float nx" in head and "property float nz" in head


def bodies_scene():
    """A dynamic box falling onto a floor and a kinematic box moved by script, no fluid, d = 2 cm."""
    return {
        "simulation": {
            "particle_radius": 0.01,
            "end_time": 1.0,
            "pressure": {"method": "dfsph"},
        },
        "materials": {"water": {"density": 1000}},
        "objects": [
            {"type": "wall_block", "min": [-0.2, -0.06, -0.2], "max": [0.8, 0.0, 0.4]},
            {"type": "rigid_box", "min": [0, 0.2, 0], "max": [0.1, 0.3, 0.1], "density": 500},
            {
                "type": "rigid_box",
                "min": [0.4, 0.2, 0],
                "max": [0.5, 0.3, 0.1],
                "density": 500,
                "kinematic": True,
            },
        ],
    }


def test_rigid_bodies_are_read_and_kinematic_ones_scripted_from_python():
    sim = unisph.Simulation.from_dict(bodies_scene())
    assert sim.body_names == ["objects[1]", "objects[2]"]
    assert sim.body_position.shape == (2, 3)
    assert sim.body_orientation.shape == (2, 4)
    np.testing.assert_allclose(sim.body_orientation[:, 3], 1.0)
    start = sim.body_position.copy()
    sim.set_body_velocity(1, [0.5, 0.0, 0.0])
    sim.advance(0.1)
    # The dynamic box falls freely for 0.1 s (it starts 0.2 m above the floor): y drops by g t²/2,
    # and by up to 10 % more (semi-implicit Euler moves with the end-of-step velocity: over n
    # steps it falls g t²/2 (1 + 1/n), 5 % at the ~20 steps of these 0.1 s); the kinematic one
    # moves by its scripted velocity and does not fall.
    drop = start[0, 1] - sim.body_position[0, 1]
    free = 0.5 * 9.81 * 0.1**2
    assert 0.99 * free < drop < 1.1 * free, drop
    assert abs(sim.body_position[1, 0] - start[1, 0] - 0.05) < 1e-4
    assert abs(sim.body_position[1, 1] - start[1, 1]) < 1e-6
    assert sim.body_velocity[0, 1] < -0.9
    with pytest.raises(ValueError, match="dynamic"):
        sim.set_body_velocity(0, [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="does not exist"):
        sim.set_body_velocity(5, [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="3 numbers"):
        sim.set_body_velocity(1, [1.0, 0.0])


def test_plastic_fields_reach_numpy_and_frames(tmp_path):
    # A 6^3 clay block stretched 20 % along x at constant volume: every particle yields at once
    # (the trial stress is 2G times the strain, far past 1 kPa) and keeps a plastic strain of
    # about the stretch; held at 0.1 % of its yield strain it flows nowhere.
    def block(yield_stress):
        return {
            "simulation": {"particle_radius": 0.01, "end_time": 0.1, "gravity": [0, 0, 0], "pressure": {"method": "dfsph"}},
            "materials": {
                "clay": {
                    "density": 1000,
                    "elasticity": {"method": "peer2018", "youngs_modulus": 1e5, "poisson_ratio": 0.3},
                    "plasticity": {"method": "von_mises", "yield_stress": yield_stress, "hardening": 1e4},
                }
            },
            "objects": [{"type": "elastic_block", "material": "clay", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12]}],
        }

    stretch = np.array([1.2, 1.2**-0.5, 1.2**-0.5], dtype=np.float32)
    for yield_stress, flows in [(1e3, True), (1e9, False)]:
        sim = unisph.Simulation.from_dict(block(yield_stress))
        assert {"plastic_strain", "yielded", "von_mises_stress"} <= set(sim.fields)
        x = sim.position
        sim.position = ((x - x.mean(axis=0)) * stretch + x.mean(axis=0)).astype(np.float32)
        sim.step()
        strain, yielded = sim.field("plastic_strain"), sim.field("yielded")
        stress = sim.field("von_mises_stress")
        assert strain.shape == yielded.shape == stress.shape == (sim.particle_count,)
        if flows:
            assert yielded.min() == 1, yielded
            # Equivalent plastic strain of the 20 % stretch less the elastic part: about 0.18.
            assert 0.1 < strain.min() and strain.max() < 0.25, (strain.min(), strain.max())
            # On the hardened yield surface σ_Y + H ᾱ, within 1 %.
            assert np.allclose(stress, yield_stress + 1e4 * strain, rtol=1e-2), stress
        else:
            assert yielded.max() == 0 and strain.max() == 0.0
    sim.write_frame(tmp_path / "clay.ply", attributes=["plastic_strain", "yielded"])
    head = (tmp_path / "clay.ply").read_bytes()[:600].decode("latin-1")
    assert "plastic_strain" in head and "yielded" in head


def test_granular_fields_reach_numpy_and_frames(tmp_path):
    # A sand block beside a water block on a floor, 20 steps: the granular fields are arrays of one
    # value per particle, zero on the water; on the sand the shear stress stays inside the
    # Drucker-Prager cone sqrt(J2) <= 3 alpha p (cohesionless, the inscribed cone at 30 degrees:
    # alpha = tan 30 / sqrt(9 + 12 tan^2 30) = 0.1601), with p the cone's pressure: the pressure
    # of the step before averaged over neighbouring grains, so within that pressure's range.
    scene = {
        "simulation": {"particle_radius": 0.01, "end_time": 1.0, "pressure": {"method": "dfsph"}},
        "materials": {
            "sand": {
                "density": 1600,
                "granular": {"method": "drucker_prager", "friction_angle": 30, "shear_modulus": 5e4},
            },
            "water": {"density": 1000},
        },
        "objects": [
            {"type": "fluid_block", "material": "sand", "min": [0, 0, 0], "max": [0.12, 0.12, 0.12]},
            {"type": "fluid_block", "material": "water", "min": [0.2, 0, 0], "max": [0.32, 0.12, 0.12]},
            {"type": "wall_block", "min": [-0.06, -0.06, -0.06], "max": [0.38, 0, 0.18]},
        ],
    }
    sim = unisph.Simulation.from_dict(scene)
    names = {"plastic_shear_strain", "shear_stress", "stress_norm", "cone_pressure"}
    assert names <= set(sim.fields)
    sand = sim.position[:, 0] < 0.15
    assert sand.sum() == 216 and (~sand).sum() == 216
    alpha = np.tan(np.radians(30)) / np.sqrt(9 + 12 * np.tan(np.radians(30)) ** 2)
    for _ in range(20):
        before = sim.pressure.copy()
        sim.step()
    for name in names:
        values = sim.field(name)
        assert values.shape == (sim.particle_count,), name
        assert np.all(values[~sand] == 0), name
    tau, norm, cone = sim.field("shear_stress"), sim.field("stress_norm"), sim.field("cone_pressure")
    assert norm[sand].max() > 0 and cone[sand].max() > 0
    low, high = before[sand].min(), before[sand].max()
    assert np.all((cone[sand] >= low - 1e-3) & (cone[sand] <= high * (1 + 1e-5) + 1e-3))
    assert np.all(tau[sand] <= 3 * alpha * np.maximum(cone[sand], 0) * (1 + 1e-4) + 1e-6)
    sim.write_frame(tmp_path / "sand.ply", attributes=sorted(names))
    head = (tmp_path / "sand.ply").read_bytes()[:600].decode("latin-1")
    for name in names:
        assert f"property float {name}" in head, name


def test_a_saved_simulation_loads_and_goes_on_bit_for_bit(tmp_path):
    # Saved mid-run and loaded into a new Simulation (on another pool), the next 0.05 s give the
    # same steps and the same bits as the simulation that saved it; a kinematic body's scripted
    # velocity is part of the state. A damaged or foreign file is refused (issue 23).
    for name, scene in (("dam break", small_dam_break()), ("bodies", bodies_scene())):
        sim = unisph.Simulation.from_dict(scene, threads=1)
        if name == "bodies":
            sim.set_body_velocity(1, [0.5, 0.0, 0.0])
        sim.advance(0.05)
        path = tmp_path / f"{name}.checkpoint"
        sim.save(path)
        saved_steps = sim.step_count
        sim.advance(0.05)
        back = unisph.Simulation.load(path, threads=2)
        assert back.step_count == saved_steps and back.time == pytest.approx(0.05)
        back.advance(0.05)
        assert back.step_count == sim.step_count > saved_steps, name
        for field in ("position", "velocity", "density", "pressure"):
            assert np.array_equal(getattr(sim, field), getattr(back, field)), (name, field)
        assert np.array_equal(sim.body_position, back.body_position), name
    good = path.read_bytes()
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 1
    path.write_bytes(bytes(bad))
    with pytest.raises(unisph.SceneError, match="damaged checkpoint"):
        unisph.Simulation.load(path)
    path.write_bytes(b'{"simulation": {}}')
    with pytest.raises(unisph.SceneError, match="not a unisph checkpoint"):
        unisph.Simulation.load(path)
    with pytest.raises(unisph.SceneError, match="cannot read the checkpoint"):
        unisph.Simulation.load(tmp_path / "missing.checkpoint")


def test_render_returns_a_png_of_the_particles_and_jupyter_shows_it(tmp_path):
    sim = unisph.Simulation.from_dict(small_dam_break())
    sim.advance(0.05)
    png = sim.render(attribute="pressure", size=(200, 120))
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", png[16:24]) == (200, 120)
    assert sim.render(attribute="pressure", size=(200, 120)) == png  # the same image again
    path = tmp_path / "now.png"
    assert sim.render(path=path, attribute="material") == path.read_bytes()
    assert sim._repr_png_()[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", sim._repr_png_()[16:24]) == (640, 360)
    with pytest.raises(ValueError, match='attribute: unknown attribute "vorticity"; expected one of velocity'):
        sim.render(attribute="vorticity")
    with pytest.raises(ValueError, match="size: expected"):
        sim.render(size=(4, 4))
    with pytest.raises(ValueError, match="fov: expected"):
        sim.render(fov=0.0)


def test_magnetisation_and_field_reach_numpy():
    # A 6^3 block of ferrofluid (chi = 1) in 10^4 A/m along z: every particle magnetised along
    # the field, the mean near the sphere's 3 chi/(3 + chi) H0 = 7500 A/m (a cube's mean
    # demagnetising factor is 1/3; 7065 at this resolution in the Rust test), and the field H
    # inside below H0 (demagnetisation); a non-positive susceptibility is a SceneError naming it.
    scene = free_block()
    scene["materials"]["water"]["magnetic"] = {
        "method": "huang2019",
        "susceptibility": 1,
        "applied_field": [0, 0, 1e4],
    }
    sim = unisph.Simulation.from_dict(scene)
    assert {"magnetisation", "magnetic_field"} <= set(sim.fields)
    sim.step()
    m, h = sim.field("magnetisation"), sim.field("magnetic_field")
    assert m.shape == (sim.particle_count, 3) and h.shape == m.shape
    assert (m[:, 2] > 0).all()
    assert abs(m[:, 2].mean() / 7500 - 1) < 0.1, m[:, 2].mean()
    # Near the corners the demagnetising field bends M; over the cube the bends cancel.
    assert np.abs(m[:, :2].mean(axis=0)).max() < 1e-3 * m[:, 2].mean()
    assert 0 < h[:, 2].mean() < 1e4, h[:, 2].mean()
    scene["materials"]["water"]["magnetic"]["susceptibility"] = 0
    with pytest.raises(unisph.SceneError, match=r"materials\.water\.magnetic\.susceptibility"):
        unisph.Simulation.from_dict(scene)
