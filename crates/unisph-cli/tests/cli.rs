//! The `unisph` binary end to end: refused scenes, thread-count independence, frames read back by
//! independent readers (vtkio, ply-rs).

#![allow(clippy::unwrap_used)]

mod common;

use common::files_under;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn unisph(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args(args)
        .output()
        .expect("the unisph binary runs")
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
}

const VALID: &str = r#"{
  "simulation": { "particle_radius": 0.05, "end_time": 0.1, "pressure": { "method": "wcsph" } },
  "materials": { "water": { "density": 1000 } },
  "objects": [
    { "type": "fluid_block", "material": "water", "min": [0, 0, 0], "max": [0.5, 0.5, 0.5] },
    { "type": "box_container", "min": [0, 0, 0], "max": [1, 1, 1] }
  ]
}"#;

/// `VALID` with `from` replaced by `to` (which must occur).
fn variant(from: &str, to: &str) -> String {
    assert!(VALID.contains(from), "{from}");
    VALID.replacen(from, to, 1)
}

#[test]
fn malformed_scenes_are_refused_with_their_path() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("not_obj.obj"),
        "solid cube\nfacet normal 0 0 1\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("binary.obj"), [0xffu8, 0xfe, 0x00, 0x81]).unwrap();
    let mesh = |p: &str| {
        variant(
            r#"{ "type": "box_container""#,
            &format!(r#"{{ "type": "mesh_wall", "path": "{p}" }}, {{ "type": "box_container""#),
        )
    };
    // (name, scene text, what the message must contain)
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "not_json",
            "{ simulation: 1 ".into(),
            vec!["not valid JSON", "line 1"],
        ),
        ("empty_file", "".into(), vec!["not valid JSON"]),
        (
            "missing_field",
            variant(r#""particle_radius": 0.05, "#, ""),
            vec!["simulation", "missing field `particle_radius`"],
        ),
        (
            "wrong_type",
            variant(
                r#""particle_radius": 0.05"#,
                r#""particle_radius": "small""#,
            ),
            vec!["simulation.particle_radius", "invalid type"],
        ),
        (
            "unknown_key",
            variant(r#""density": 1000"#, r#""density": 1000, "densty": 3"#),
            vec!["materials.water", "unknown field `densty`"],
        ),
        (
            "unknown_key_in_object",
            variant(
                r#""max": [0.5, 0.5, 0.5]"#,
                r#""max": [0.5, 0.5, 0.5], "colour": 1"#,
            ),
            vec!["objects[0]", "unknown field `colour`"],
        ),
        (
            "negative_density",
            variant(r#""density": 1000"#, r#""density": -1"#),
            vec![
                "materials.water.density",
                "expected a positive number, found -1",
            ],
        ),
        (
            "empty_fluid_block",
            variant(r#""max": [0.5, 0.5, 0.5]"#, r#""max": [0.5, 0.01, 0.5]"#),
            vec!["objects[0]", "holds no particle"],
        ),
        (
            "inverted_block",
            variant(r#""max": [0.5, 0.5, 0.5]"#, r#""max": [0.5, -0.5, 0.5]"#),
            vec!["objects[0].max[1]", "greater than min[1]"],
        ),
        (
            "unknown_method",
            variant(r#""method": "wcsph""#, r#""method": "sph9000""#),
            vec![
                "simulation.pressure.method",
                "unknown method `sph9000`",
                "`wcsph`",
            ],
        ),
        (
            "dfsph_tolerance_zero",
            variant(
                r#""method": "wcsph""#,
                r#""method": "dfsph", "max_density_error": 0"#,
            ),
            vec![
                "simulation.pressure.max_density_error",
                "expected a percentage in (0, 100], found 0",
            ],
        ),
        (
            "dfsph_unknown_parameter",
            variant(
                r#""method": "wcsph""#,
                r#""method": "dfsph", "max_eror": 0.1"#,
            ),
            vec!["simulation.pressure", "max_eror"],
        ),
        (
            "iisph_iterations_inverted",
            variant(
                r#""method": "wcsph""#,
                r#""method": "iisph", "min_iterations": 5, "max_iterations": 3"#,
            ),
            vec![
                "simulation.pressure.max_iterations",
                "at least min_iterations (5)",
            ],
        ),
        (
            "unknown_object_type",
            variant(r#""type": "box_container""#, r#""type": "box_contianer""#),
            vec!["objects[1].type", "unknown type `box_contianer`"],
        ),
        (
            "unknown_material",
            variant(r#""material": "water""#, r#""material": "honey""#),
            vec!["objects[0].material", "unknown material `honey`"],
        ),
        (
            "missing_mesh_file",
            mesh("nowhere.obj"),
            vec!["objects[1].path", "cannot read mesh file", "nowhere.obj"],
        ),
        (
            "mesh_not_obj",
            mesh("not_obj.obj"),
            vec!["objects[1].path", "not a valid Wavefront OBJ", "line 1"],
        ),
        (
            "mesh_not_text",
            mesh("binary.obj"),
            vec!["objects[1].path", "not a Wavefront OBJ file"],
        ),
        (
            "negative_end_time",
            variant(r#""end_time": 0.1"#, r#""end_time": -1"#),
            vec![
                "simulation.end_time",
                "expected a positive number, found -1",
            ],
        ),
        (
            "wrong_array_length",
            variant(
                r#""min": [0, 0, 0], "max": [0.5"#,
                r#""min": [0, 0], "max": [0.5"#,
            ),
            vec!["objects[0].min", "invalid length 2"],
        ),
        (
            "unknown_output_attribute",
            variant(
                r#""objects""#,
                r#""output": { "attributes": ["velocity", "vorticity"] }, "objects""#,
            ),
            vec!["output.attributes[1]", "unknown variant `vorticity`"],
        ),
        (
            "method_field_without_its_method",
            variant(
                r#""objects""#,
                r#""output": { "attributes": ["velocity", "density_pressure"] }, "objects""#,
            ),
            vec![
                "output.attributes[1]",
                "`density_pressure` is written by the pressure solver",
            ],
        ),
        (
            "surface_tension_negative",
            variant(
                r#""density": 1000 }"#,
                r#""density": 1000, "surface_tension": { "method": "akinci2013", "surface_tension": -0.07 } }"#,
            ),
            vec![
                "materials.water.surface_tension.surface_tension",
                "expected a number ≥ 0 N/m, found -0.07",
            ],
        ),
        (
            "surface_tension_not_finite",
            variant(
                r#""density": 1000 }"#,
                r#""density": 1000, "surface_tension": { "method": "akinci2013", "surface_tension": 1e999 } }"#,
            ),
            vec![
                "materials.water.surface_tension.surface_tension",
                "number out of range",
            ],
        ),
        (
            "periodic_not_whole_spacings",
            variant(
                r#""pressure": { "method": "wcsph" } }"#,
                r#""pressure": { "method": "wcsph" }, "periodic": { "x": [0, 1.03] } }"#,
            ),
            vec![
                "simulation.periodic.x",
                "whole number of particle spacings",
                "max = 1",
            ],
        ),
        (
            "periodic_too_short",
            variant(
                r#""pressure": { "method": "wcsph" } }"#,
                r#""pressure": { "method": "wcsph" }, "periodic": { "z": [0, 0.3] } }"#,
            ),
            vec!["simulation.periodic.z", "at least twice the support radius"],
        ),
        (
            "periodic_reversed",
            variant(
                r#""pressure": { "method": "wcsph" } }"#,
                r#""pressure": { "method": "wcsph" }, "periodic": { "y": [1, 0] } }"#,
            ),
            vec!["simulation.periodic.y", "min < max"],
        ),
        (
            "peer2015_shear_reduction_above_one",
            variant(
                r#""density": 1000 }"#,
                r#""density": 1000, "viscosity": { "method": "peer2015", "shear_reduction": 2 } }"#,
            ),
            vec![
                "materials.water.viscosity.shear_reduction",
                "fraction in [0, 1]",
            ],
        ),
        (
            "takahashi2015_negative_viscosity",
            variant(
                r#""density": 1000 }"#,
                r#""density": 1000, "viscosity": { "method": "takahashi2015", "dynamic_viscosity": -1 } }"#,
            ),
            vec!["materials.water.viscosity.dynamic_viscosity"],
        ),
        // Strict JSON (issue 23, defects 5–7): serde_json alone read the first document and
        // ignored what followed, kept the last of two equal keys, and read the scene from an
        // array by position.
        (
            "text_after_the_scene",
            format!("{VALID} x"),
            vec!["text after the scene's object at line 8"],
        ),
        (
            "a_second_document",
            format!("{VALID}\n{VALID}"),
            vec!["text after the scene's object at line 9 column 1"],
        ),
        (
            "duplicate_method",
            variant(
                r#""method": "wcsph""#,
                r#""method": "dfsph", "method": "wcsph""#,
            ),
            vec!["simulation.pressure.method", "duplicate key `method`"],
        ),
        (
            "duplicate_object_type",
            variant(
                r#"{ "type": "box_container""#,
                r#"{ "type": "box_container", "type": "box_container""#,
            ),
            vec!["objects[1].type", "duplicate key `type`"],
        ),
        (
            "duplicate_material",
            variant(
                r#""water": { "density": 1000 }"#,
                r#""water": { "density": 1000 }, "water": { "density": 2000 }"#,
            ),
            vec!["materials.water", "duplicate key `water`"],
        ),
        (
            "scene_in_an_array",
            format!("[{VALID}]"),
            vec!["invalid type: an array, expected a scene object"],
        ),
        (
            "material_as_an_array",
            variant(
                r#""water": { "density": 1000 }"#,
                r#""water": { "density": 1000 }, "w": [1000]"#,
            ),
            vec!["materials.w", "expected a material object"],
        ),
        // Numbers out of range where they are read (issue 23, defects 4, 10, 11): each passed
        // `check`, and `run` then stepped with Δt = 0 for ever (frame_rate 1e308), below
        // time_step.min (9e15), or blew up (density 1e308, periodic bounds that became ∞ or NaN).
        (
            "frame_rate_1e308",
            variant(
                r#""end_time": 0.1"#,
                r#""end_time": 0.1, "frame_rate": 1e308"#,
            ),
            vec![
                "simulation.frame_rate",
                "at most 1/time_step.min = 1e7 frames per second",
                "found 1e308",
            ],
        ),
        (
            "frame_rate_9e15",
            variant(
                r#""end_time": 0.1"#,
                r#""end_time": 0.1, "frame_rate": 9e15"#,
            ),
            vec!["simulation.frame_rate", "found 9e15"],
        ),
        (
            "end_time_below_a_step",
            variant(r#""end_time": 0.1"#, r#""end_time": 1e-300"#),
            vec![
                "simulation.end_time",
                "at least one step of time_step.min = 1e-7 s",
            ],
        ),
        (
            "density_1e308",
            variant(r#""density": 1000"#, r#""density": 1e308"#),
            vec!["materials.water.density", "at most 1e5 kg/m³, found 1e308"],
        ),
        (
            "periodic_period_infinite",
            variant(
                r#""end_time": 0.1"#,
                r#""end_time": 0.1, "periodic": { "x": [-1e308, 1e308] }"#,
            ),
            vec!["simulation.periodic.x", "found [-1e308, 1e308]"],
        ),
        (
            "periodic_bound_beyond_f32",
            variant(
                r#""end_time": 0.1"#,
                r#""end_time": 0.1, "periodic": { "x": [0, 1e300] }"#,
            ),
            vec!["simulation.periodic.x", "within ±10000 m"],
        ),
    ];
    assert!(cases.len() >= 10);
    for (name, text, needles) in &cases {
        let path = dir.path().join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        for cmd in ["check", "run"] {
            let out_dir = dir.path().join(format!("out_{name}"));
            let out = unisph(
                &[cmd, path.to_str().unwrap(), "-o", out_dir.to_str().unwrap()]
                    [..if cmd == "check" { 2 } else { 4 }],
            );
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{name} ({cmd}): exit code, stderr: {stderr}"
            );
            assert!(!stderr.contains("panicked"), "{name}: {stderr}");
            let file = path.display().to_string();
            assert!(
                stderr.contains(&format!("{file}: ")),
                "{name}: the message must name the file: {stderr}"
            );
            for needle in needles {
                assert!(
                    stderr.contains(needle),
                    "{name} ({cmd}): expected `{needle}` in: {stderr}"
                );
            }
            assert!(
                !out_dir.exists(),
                "{name}: a refused scene must write nothing"
            );
        }
    }
    // Sizes counted before anything is allocated (issue 23, defects 1–3, 8, 9, 15): each
    // panicked on a capacity overflow, aborted on a failed allocation, wrapped an integer, read a
    // device until killed, or blocked for ever. Each is refused with the object's path; a hang
    // would hold the test here.
    let fifo = dir.path().join("fifo.obj");
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .map(|s| s.success());
    std::os::unix::fs::symlink("/dev/urandom", dir.path().join("urandom.obj")).unwrap();
    std::fs::write(
        dir.path().join("huge_triangle.obj"),
        "v 0 0 0\nv 2000000 0 0\nv 0 2000000 0\nf 1 2 3\n",
    )
    .unwrap();
    let mut sizes: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "block_to_1e308",
            variant(r#""max": [0.5, 0.5, 0.5]"#, r#""max": [1e308, 0.2, 0.2]"#),
            vec!["objects[0]", "inf particles", "the most unisph indexes"],
        ),
        (
            "block_beyond_2_to_53",
            variant(
                r#""max": [0.5, 0.5, 0.5]"#,
                r#""max": [0.2, 9007199254740993, 0.2]"#,
            ),
            vec!["objects[0]", "particles"],
        ),
        (
            "radius_1e-5",
            variant(r#""particle_radius": 0.05"#, r#""particle_radius": 1e-5"#),
            vec!["objects[0]", "1.562e13 particles"],
        ),
        (
            "container_to_1e308",
            variant(r#""max": [1, 1, 1]"#, r#""max": [1e308, 1e308, 1e308]"#),
            vec!["objects[1]", "inf wall samples"],
        ),
        (
            "first_step_below_the_minimum",
            variant(
                r#""density": 1000 }"#,
                r#""density": 1000, "viscosity": { "method": "standard", "dynamic_viscosity": 1e9 } }"#,
            ),
            vec![
                "simulation.time_step.min: time step collapsed at step 0",
                "(explicit viscosity)",
            ],
        ),
        (
            "block_far_from_the_origin",
            variant(
                r#""min": [0, 0, 0], "max": [0.5, 0.5, 0.5]"#,
                r#""min": [10000, 0, 0], "max": [10000.5, 0.5, 0.5]"#,
            ),
            vec![
                "objects[0]",
                "the object reaches 10000.5 m from the origin, beyond ±10000 m",
            ],
        ),
        (
            "a_triangle_of_2e6_m",
            mesh("huge_triangle.obj"),
            vec!["objects[1]", "wall samples"],
        ),
        (
            "mesh_from_a_device",
            mesh("urandom.obj"),
            vec!["objects[1].path", "not a regular file"],
        ),
    ];
    if made.unwrap_or(false) {
        sizes.push((
            "mesh_from_a_fifo",
            mesh("fifo.obj"),
            vec!["objects[1].path", "not a regular file"],
        ));
    }
    for (name, text, needles) in &sizes {
        let path = dir.path().join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        let out = unisph(&["check", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        for needle in needles {
            assert!(
                stderr.contains(needle),
                "{name}: expected `{needle}` in: {stderr}"
            );
        }
    }
    // A scene within the machine's memory but beyond --max-memory, and a sensible thread count.
    let ok = dir.path().join("valid.json");
    std::fs::write(&ok, VALID).unwrap();
    let out = unisph(&["check", ok.to_str().unwrap(), "--max-memory", "64K"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("objects[0]: this object alone is 125 particles")
            && stderr.contains("more than the 64 KiB limit given"),
        "{stderr}"
    );
    let out = unisph(&[
        "run",
        ok.to_str().unwrap(),
        "--threads",
        "100000",
        "-o",
        dir.path().join("out_threads").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--threads: expected 1 to") && stderr.contains("found 100000"),
        "{stderr}"
    );
    // An end time shorter than the smallest step stepped for ever (issue 23, defect 10).
    let out_dir = dir.path().join("out_end_time");
    let out = unisph(&[
        "run",
        ok.to_str().unwrap(),
        "--end-time",
        "1e-300",
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(
            "--end-time: expected at least one step of time_step.min = 1e-7 s, found 1e-300 s"
        ),
        "{stderr}"
    );
    // A missing scene file is bad input too.
    let out = unisph(&["check", "/nonexistent/scene.json"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/scene.json: cannot read"));
    // The valid base scene passes, so each refusal above is due to its one change.
    let ok = dir.path().join("valid.json");
    std::fs::write(&ok, VALID).unwrap();
    let out = unisph(&["check", ok.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("dynamic particles   125"), "{text}");
}

#[test]
fn frames_are_identical_on_one_and_two_threads() {
    // A fluid, and elastic solids in water (the CG's reductions and the rest state included).
    for name in ["dam_break.json", "elastic_cubes_into_water.json"] {
        let dir = tempfile::tempdir().unwrap();
        let scene = scenes().join(name);
        let mut outs = Vec::new();
        for threads in ["1", "2"] {
            let out_dir = dir.path().join(format!("t{threads}"));
            let out = unisph(&[
                "run",
                scene.to_str().unwrap(),
                "-o",
                out_dir.to_str().unwrap(),
                "--end-time",
                "0.2",
                "--threads",
                threads,
            ]);
            assert_eq!(
                out.status.code(),
                Some(0),
                "{name}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            outs.push(out_dir);
        }
        let files = files_under(&outs[0]);
        assert_eq!(files, files_under(&outs[1]));
        // 0.2 s at 30 frames/s: frames 0..=6 (and the walls' samples, not a frame).
        let frames = files
            .iter()
            .filter(|f| f.extension().is_some_and(|e| e == "vtu") && f.starts_with("vtu"))
            .count();
        assert_eq!(frames, 7, "{name}: {files:?}");
        for f in &files {
            let a = std::fs::read(outs[0].join(f)).unwrap();
            let b = std::fs::read(outs[1].join(f)).unwrap();
            assert!(
                a == b,
                "{name}: {} differs between 1 and 2 threads",
                f.display()
            );
        }
    }
}

#[test]
fn written_frames_read_back_with_independent_readers() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("dam_break.json");
    let out_dir = dir.path().join("out");
    let out = unisph(&[
        "run",
        scene.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
        "--end-time",
        "0.1",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let n = 12 * 25 * 12; // the dam break's fluid block at d = 0.04 m
    let last = "dam_break_000003";

    // VTU through vtkio.
    let vtk = vtkio::Vtk::import(out_dir.join(format!("vtu/{last}.vtu"))).unwrap();
    let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        panic!("not an unstructured grid")
    };
    let piece = pieces
        .into_iter()
        .next()
        .unwrap()
        .into_loaded_piece_data(None)
        .unwrap();
    let points: Vec<f32> = piece.points.cast_into().unwrap();
    assert_eq!(points.len(), 3 * n);
    // Inside the container: 0 < x < 2, y > 0, 0 < z < 0.48 m.
    for p in points.chunks(3) {
        assert!(
            p[0] > 0.0 && p[0] < 2.0 && p[1] > 0.0 && p[2] > 0.0 && p[2] < 0.48,
            "{p:?}"
        );
    }
    let mut seen = Vec::new();
    for attr in &piece.data.point {
        let vtkio::model::Attribute::DataArray(a) = attr else {
            continue;
        };
        let values: Vec<f64> = a.data.clone().cast_into().unwrap();
        seen.push(a.name.clone());
        let (lo, hi) = values
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
        match a.name.as_str() {
            // Falling for 0.1 s: speeds below g t plus the pressure-driven spread (< 3 m/s).
            "velocity" => assert!(
                values.len() == 3 * n && lo > -3.0 && hi < 3.0,
                "velocity in [{lo}, {hi}]"
            ),
            // Weakly compressible: densities within a few percent of 1000 kg/m³ in the bulk.
            "density" => assert!(
                values.len() == n && lo > 500.0 && hi < 1100.0,
                "density in [{lo}, {hi}]"
            ),
            // Pressure clamped at 0, bounded by a few times ρ g H ≈ 10 kPa.
            "pressure" => assert!(
                values.len() == n && lo >= 0.0 && hi > 1000.0 && hi < 50_000.0,
                "pressure in [{lo}, {hi}]"
            ),
            "material" => assert!(values.len() == n && lo == 0.0 && hi == 0.0),
            other => panic!("unexpected attribute {other}"),
        }
    }
    assert_eq!(seen, ["velocity", "density", "pressure", "material"]);

    // PVD series lists every frame.
    let pvd = std::fs::read_to_string(out_dir.join("dam_break.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet ").count(), 4);

    // PLY through ply-rs.
    let mut f = std::fs::File::open(out_dir.join(format!("ply/{last}.ply"))).unwrap();
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser.read_ply(&mut f).unwrap();
    let vertices = &ply.payload["vertex"];
    assert_eq!(vertices.len(), n);
    let float = |e: &ply_rs_bw::ply::DefaultElement, k: &str| match e[k] {
        ply_rs_bw::ply::Property::Float(v) => v as f64,
        ply_rs_bw::ply::Property::Double(v) => v,
        ref other => panic!("{k}: {other:?}"),
    };
    for (k, e) in vertices.iter().enumerate() {
        // The same particle, in the same order, as in the VTU.
        for (a, axis) in ["x", "y", "z"].iter().enumerate() {
            assert_eq!(float(e, axis) as f32, points[3 * k + a]);
        }
        let rho = float(e, "density");
        assert!(rho > 500.0 && rho < 1100.0);
        assert!(float(e, "pressure") >= 0.0);
        assert!(float(e, "vy").abs() < 3.0);
        assert_eq!(e["material"], ply_rs_bw::ply::Property::Int(0));
    }
}

/// `unisph check scene.json | head -1`: once the reader has gone, printing must end the process
/// quietly (SIGPIPE), not panic in println! (exit 101 and a backtrace, as before).
#[test]
fn a_closed_stdout_ends_check_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    // A few thousand particles, so that the scene is still being built when the pipe closes.
    std::fs::write(
        &scene,
        variant(r#""particle_radius": 0.05"#, r#""particle_radius": 0.01"#),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args(["check", scene.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_ne!(out.status.code(), Some(101), "{stderr}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}", out.status);
    }
}

#[test]
fn schema_lists_units_and_methods() {
    let out = unisph(&["schema"]);
    assert_eq!(out.status.code(), Some(0));
    let schema: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = schema.to_string();
    for needle in [
        "particle_radius",
        "(m)",
        "wcsph",
        "fluid_block",
        "box_container",
        "mesh_wall",
        "weiler2018",
        "dynamic_viscosity",
        "Pa·s",
        // Generated from the methods' own declarations: a method's name, its parameters with
        // their units and ranges, and the fields it can show.
        "akinci2013",
        "surface_tension",
        "N/m",
        "exclusiveMaximum",
        "surface_normal",
    ] {
        assert!(text.contains(needle), "schema lacks {needle}");
    }
}

#[test]
fn a_run_ends_on_its_end_time_without_a_step_of_the_rounding_left() {
    // The DFSPH dam break at r = 0.04 (432 particles), run to 0.2 ms: its one step of f32
    // 0.0002 lands a rounding short of the end, and the run used to take a second step of that
    // remainder and blow up at 6·10⁴ m/s. Now it stops after the one.
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("dam.json");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bench/unisph_dam_break.json"),
    )
    .unwrap()
    .replacen("\"particle_radius\": 0.02", "\"particle_radius\": 0.04", 1);
    std::fs::write(&scene, text).unwrap();
    let out_dir = dir.path().join("out");
    let out = unisph(&[
        "run",
        scene.to_str().unwrap(),
        "--end-time",
        "0.0002",
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}{stderr}");
    assert!(
        format!("{stdout}{stderr}").contains("in 1 steps"),
        "{stdout}{stderr}"
    );
}

#[test]
fn a_blow_up_stops_with_exit_3_and_keeps_written_frames() {
    let dir = tempfile::tempdir().unwrap();
    // A block thrown at 2000 m/s exceeds max_speed (1000 m/s) on the first step.
    let scene = dir.path().join("throw.json");
    std::fs::write(
        &scene,
        variant(
            r#""max": [0.5, 0.5, 0.5] }"#,
            r#""max": [0.5, 0.5, 0.5], "velocity": [2000, 0, 0] }"#,
        ),
    )
    .unwrap();
    let out_dir = dir.path().join("out");
    let out = unisph(&[
        "run",
        scene.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for needle in [
        "blew up at step 1",
        "t = ",
        "particle ",
        "has speed = ",
        "limit 1000 m/s",
        "stay readable",
    ] {
        assert!(stderr.contains(needle), "expected `{needle}` in: {stderr}");
    }
    // Frame 0 was written before the failure and still reads back whole.
    let vtk = vtkio::Vtk::import(out_dir.join("vtu/throw_000000.vtu")).unwrap();
    let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        panic!("not an unstructured grid")
    };
    let piece = pieces
        .into_iter()
        .next()
        .unwrap()
        .into_loaded_piece_data(None)
        .unwrap();
    assert_eq!(piece.points.len(), 3 * 125);
}

#[test]
fn validate_lists_cases_refuses_unknown_ones_and_writes_the_curve() {
    let list = unisph(&["validate"]);
    let text = String::from_utf8_lossy(&list.stdout);
    assert!(list.status.success() && text.contains("dam_break") && text.contains("hydrostatic"));
    let unknown = unisph(&["validate", "nosuch"]);
    let err = String::from_utf8_lossy(&unknown.stderr);
    assert_eq!(unknown.status.code(), Some(2), "{err}");
    assert!(err.contains("unknown validation case `nosuch`") && err.contains("dam_break"));
    // A coarse run of the Martin & Moyce case (d = 2 cm, 1000 particles): exit 0 (pass) or 1
    // (above tolerance), a table row per reference point, and the CSV beside the plot.
    let dir = tempfile::tempdir().unwrap();
    let cases = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../validation");
    let out = unisph(&[
        "validate",
        "dam_break",
        "--cases",
        cases.to_str().unwrap(),
        "--particle-radius",
        "0.01",
        "-o",
        dir.path().to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{stdout}");
    assert!(stdout.contains("worst deviation"), "{stdout}");
    let csv = std::fs::read_to_string(dir.path().join("dam_break.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 13);
    // The reference column is Martin & Moyce's; the front has moved forward and stays in the tank.
    assert_eq!((rows[0][0], rows[0][1]), (0.41, 1.11));
    for w in rows.windows(2) {
        assert!(w[1][2] >= w[0][2] && w[1][2] < 6.0, "{csv}");
    }
}

/// `--log-steps` writes one line per step: the times add up, every Δt keeps the CFL condition
/// with the logged v_max, and the steps logged as CFL-limited meet it exactly.
#[test]
fn the_step_log_names_what_limited_each_step() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    // DFSPH, the block thrown at 10 m/s, so that the advection CFL sets some of the steps.
    let text = variant(r#""wcsph""#, r#""dfsph""#).replacen(
        r#""max": [0.5, 0.5, 0.5] }"#,
        r#""max": [0.5, 0.5, 0.5], "velocity": [10, 0, 0] }"#,
        1,
    );
    std::fs::write(&scene, text).unwrap();
    let log = dir.path().join("steps.csv");
    let out = unisph(&[
        "run",
        scene.to_str().unwrap(),
        "-o",
        dir.path().join("out").to_str().unwrap(),
        "--log-steps",
        log.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (time, dt, limit, v_max) = (col("time"), col("dt"), col("limit"), col("v_max"));
    let (mut t, mut steps, mut cfl) = (0.0f64, 0, 0);
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len(), "{line}");
        let num = |k: usize| f[k].parse::<f64>().unwrap();
        t += num(dt);
        assert!((num(time) - t).abs() < 1e-5, "{line}: time {t} expected");
        assert!(!f[limit].is_empty(), "{line}");
        // Every step keeps the CFL condition, Δt ≤ 0.4 d / v_max (d = 2 × 0.05 m, the default
        // Courant number 0.4); the steps it limited meet it exactly unless shortened to land on
        // a frame. Δt is printed to 5 digits.
        let bound = 0.4 * 0.1 / num(v_max);
        assert!(num(dt) <= bound * (1.0 + 1e-4), "{line}: Δt above {bound}");
        if f[limit] == "advection CFL" && (num(dt) / bound - 1.0).abs() < 1e-4 {
            cfl += 1;
        }
        steps += 1;
    }
    assert!(
        steps > 10 && (t - 0.1).abs() < 1e-6,
        "{steps} steps to {t} s"
    );
    assert!(cfl > 0, "no step set by the advection CFL");
    eprintln!("{steps} steps, {cfl} limited by the advection CFL");
}

/// Each (name, scene text, needles) written to `dir` is refused by `unisph check` with exit 2, no
/// panic, and a message that names the file and holds every needle.
fn assert_refused(dir: &Path, cases: &[(&str, String, Vec<&str>)]) {
    for (name, text, needles) in cases {
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        let out = unisph(&["check", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert!(
            stderr.contains(&path.display().to_string()),
            "{name}: {stderr}"
        );
        for needle in needles {
            assert!(
                stderr.contains(needle),
                "{name}: expected `{needle}` in: {stderr}"
            );
        }
    }
}

const ELASTIC: &str = r#"{
  "simulation": { "particle_radius": 0.05, "end_time": 0.02, "pressure": { "method": "dfsph" } },
  "materials": {
    "rubber": { "density": 1000,
      "elasticity": { "method": "peer2018", "youngs_modulus": 1e6, "poisson_ratio": 0.3 } },
    "water": { "density": 1000 }
  },
  "objects": [
    { "type": "elastic_block", "material": "rubber", "min": [0, 0, 0], "max": [0.5, 0.5, 0.5] }
  ]
}"#;

#[test]
fn elastic_scenes_with_bad_parameters_or_open_meshes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    // The unit cube's six faces as triangles, and the same with one face missing.
    let cube = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\nv 1 1 1\n\
                f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
    std::fs::write(dir.path().join("cube.obj"), cube).unwrap();
    let open: String = cube.lines().take(13).map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.path().join("open.obj"), open).unwrap();
    let var = |from: &str, to: &str| {
        assert!(ELASTIC.contains(from), "{from}");
        ELASTIC.replacen(from, to, 1)
    };
    let mesh = |p: &str| {
        var(
            r#"{ "type": "elastic_block", "material": "rubber", "min": [0, 0, 0], "max": [0.5, 0.5, 0.5] }"#,
            &format!(
                r#"{{ "type": "elastic_mesh", "material": "rubber", "path": "{p}", "scale": 0.5 }}"#
            ),
        )
    };
    // The scene with the unused water material given `viscosity`.
    let water = |viscosity: &str| {
        var(
            r#""water": { "density": 1000 }"#,
            &format!(r#""water": {{ "density": 1000, "viscosity": {viscosity} }}"#),
        )
    };
    // The rubber made plastic with `plasticity`.
    let plastic = |plasticity: &str| {
        var(
            r#""poisson_ratio": 0.3 } },"#,
            &format!(r#""poisson_ratio": 0.3 }}, "plasticity": {plasticity} }},"#),
        )
    };
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "yield_stress_zero",
            plastic(r#"{ "method": "von_mises", "yield_stress": 0 }"#),
            vec![
                "materials.rubber.plasticity.yield_stress",
                "> 0 Pa",
                "found 0",
            ],
        ),
        (
            "hardening_negative",
            plastic(r#"{ "method": "von_mises", "yield_stress": 1e4, "hardening": -1 }"#),
            vec!["materials.rubber.plasticity.hardening", "≥ 0", "found -1"],
        ),
        (
            "plasticity_without_elasticity",
            water(
                r#"{ "method": "standard", "dynamic_viscosity": 1 }, "plasticity": { "method": "von_mises", "yield_stress": 1e4 }"#,
            ),
            vec![
                "materials.water.plasticity",
                "needs `elasticity`",
                "\"peer2018\"",
            ],
        ),
        (
            "plasticity_of_an_explicit_elasticity",
            plastic(r#"{ "method": "von_mises", "yield_stress": 1e4 }"#).replacen(
                r#""method": "peer2018""#,
                r#""method": "solenthaler2007""#,
                1,
            ),
            vec!["materials.rubber.plasticity", "\"solenthaler2007\""],
        ),
        (
            "poisson_half",
            var(r#""poisson_ratio": 0.3"#, r#""poisson_ratio": 0.5"#),
            vec![
                "materials.rubber.elasticity.poisson_ratio",
                "(−1, 0.5)",
                "0.5",
            ],
        ),
        (
            "poisson_minus_one",
            var(r#""poisson_ratio": 0.3"#, r#""poisson_ratio": -1"#),
            vec!["materials.rubber.elasticity.poisson_ratio", "found -1"],
        ),
        (
            "youngs_zero",
            var(r#""youngs_modulus": 1e6"#, r#""youngs_modulus": 0"#),
            vec!["materials.rubber.elasticity.youngs_modulus", "> 0 Pa"],
        ),
        (
            "youngs_negative",
            var(r#""youngs_modulus": 1e6"#, r#""youngs_modulus": -5"#),
            vec!["materials.rubber.elasticity.youngs_modulus", "found -5"],
        ),
        (
            "unknown_method",
            var(r#""method": "peer2018""#, r#""method": "peer2017""#),
            vec![
                "materials.rubber.elasticity.method",
                "unknown method `peer2017`",
            ],
        ),
        (
            "open_mesh",
            mesh("open.obj"),
            vec!["objects[0].path", "not closed", "4 of its 17 edges"],
        ),
        (
            "fluid_material_in_an_elastic_block",
            var(
                r#""material": "rubber", "min""#,
                r#""material": "water", "min""#,
            ),
            vec!["objects[0].material", "no `elasticity` block"],
        ),
        (
            "kinematic_viscosity_of_older_scenes",
            water(r#"{ "method": "standard", "kinematic_viscosity": 0.001 }"#),
            vec![
                "materials.water.viscosity.kinematic_viscosity",
                "dynamic_viscosity",
                "Pa·s",
            ],
        ),
        (
            "weiler_tolerance_above_one",
            water(r#"{ "method": "weiler2018", "dynamic_viscosity": 10, "tolerance": 2 }"#),
            vec!["materials.water.viscosity.tolerance", "(0, 1)", "found 2"],
        ),
        (
            "weiler_negative_viscosity",
            water(r#"{ "method": "weiler2018", "dynamic_viscosity": -3 }"#),
            vec![
                "materials.water.viscosity.dynamic_viscosity",
                "≥ 0",
                "found -3",
            ],
        ),
        (
            "contact_distance_of_a_spacing",
            var(
                r#""end_time": 0.02,"#,
                r#""end_time": 0.02, "contact_distance": 1.0,"#,
            ),
            vec!["simulation.contact_distance", "in [0, 1)", "found 1"],
        ),
        (
            "elastic_material_in_a_fluid_block",
            var(r#""type": "elastic_block""#, r#""type": "fluid_block""#),
            vec!["objects[0].material", "is elastic"],
        ),
    ];
    assert_refused(dir.path(), &cases);
    // The closed cube and the base scene pass, so each refusal is due to its one change.
    for (name, text) in [
        ("closed_mesh", mesh("cube.obj")),
        ("valid", ELASTIC.to_string()),
        (
            "plastic",
            plastic(
                r#"{ "method": "von_mises", "yield_stress": 1e4, "hardening": 1e5, "flow_rate": 10 }"#,
            ),
        ),
    ] {
        let path = dir.path().join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        let out = unisph(&["check", path.to_str().unwrap()]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("elastic bodies      1"), "{name}: {stdout}");
    }
}

#[test]
fn every_example_scene_passes_check() {
    let mut checked = 0;
    for entry in std::fs::read_dir(scenes()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let out = unisph(&["check", path.to_str().unwrap()]);
            assert_eq!(
                out.status.code(),
                Some(0),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            checked += 1;
        }
    }
    // dam_break, dam_break_dfsph, hydrostatic, cantilever, elastic_cubes_into_water, folding_bar.
    assert!(checked >= 6, "{checked} scenes");
}

#[test]
fn check_names_the_periodic_axes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("channel.json");
    std::fs::write(
        &path,
        r#"{
  "simulation": { "particle_radius": 0.0005, "end_time": 0.01, "pressure": { "method": "dfsph" },
                  "periodic": { "x": [0, 0.006], "z": [0, 0.004] } },
  "materials": { "oil": { "density": 1000 } },
  "objects": [
    { "type": "fluid_block", "material": "oil", "min": [0, 0, 0], "max": [0.006, 0.004, 0.004] },
    { "type": "wall_block", "min": [0, -0.002, 0], "max": [0.006, 0, 0.004] }
  ]
}"#,
    )
    .unwrap();
    let out = unisph(&["check", path.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("periodic axes       x [0, 0.006] m, z [0, 0.004] m"),
        "{stdout}"
    );
    // 6 x 4 x 4 fluid particles, 6 x 2 x 4 wall samples.
    assert!(stdout.contains("dynamic particles   96"), "{stdout}");
    assert!(stdout.contains("boundary particles  48"), "{stdout}");
}

const SAND: &str = r#"{
  "simulation": { "particle_radius": 0.05, "end_time": 0.02, "pressure": { "method": "dfsph" } },
  "materials": {
    "sand": { "density": 1600,
      "granular": { "method": "drucker_prager", "friction_angle": 30, "shear_modulus": 5e4 } }
  },
  "objects": [
    { "type": "fluid_block", "material": "sand", "min": [0, 0, 0], "max": [0.5, 0.5, 0.5] }
  ]
}"#;

#[test]
fn granular_scenes_with_bad_parameters_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let var = |from: &str, to: &str| {
        assert!(SAND.contains(from), "{from}");
        SAND.replacen(from, to, 1)
    };
    let angle = |v: &str| {
        var(
            r#""friction_angle": 30"#,
            &format!(r#""friction_angle": {v}"#),
        )
    };
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "friction_angle_zero",
            angle("0"),
            vec![
                "materials.sand.granular.friction_angle",
                "in (0, 90) °",
                "found 0",
            ],
        ),
        (
            "friction_angle_right",
            angle("90"),
            vec!["materials.sand.granular.friction_angle", "found 90"],
        ),
        (
            "friction_angle_negative",
            angle("-5"),
            vec!["materials.sand.granular.friction_angle", "found -5"],
        ),
        (
            "cohesion_negative",
            var(
                r#""friction_angle": 30"#,
                r#""friction_angle": 30, "cohesion": -1"#,
            ),
            vec!["materials.sand.granular.cohesion", "≥ 0 Pa", "found -1"],
        ),
        (
            "stiffness_not_finite",
            var(r#""shear_modulus": 5e4"#, r#""shear_modulus": 1e999"#),
            vec!["materials.sand.granular.shear_modulus"],
        ),
        (
            "stiffness_zero",
            var(r#""shear_modulus": 5e4"#, r#""shear_modulus": 0"#),
            vec!["materials.sand.granular.shear_modulus", "> 0 Pa"],
        ),
        (
            "both_moduli",
            var(
                r#""shear_modulus": 5e4"#,
                r#""shear_modulus": 5e4, "youngs_modulus": 1e5"#,
            ),
            vec!["materials.sand.granular", "not both"],
        ),
        (
            "no_modulus",
            var(r#", "shear_modulus": 5e4"#, ""),
            vec!["materials.sand.granular", "shear_modulus"],
        ),
        (
            "granular_and_elastic",
            var(
                r#""shear_modulus": 5e4 }"#,
                r#""shear_modulus": 5e4 }, "elasticity": { "method": "peer2018", "youngs_modulus": 1e6 }"#,
            ),
            vec!["materials.sand", "elastic"],
        ),
        (
            "unknown_cone",
            var(
                r#""shear_modulus": 5e4"#,
                r#""shear_modulus": 5e4, "cone": "outer""#,
            ),
            vec!["materials.sand.granular.cone", "outer"],
        ),
    ];
    assert_refused(dir.path(), &cases);
    // The base scene and the other way to give the stiffness pass, so each refusal is due to its
    // one change.
    for (name, text) in [
        ("valid", SAND.to_string()),
        (
            "youngs",
            var(
                r#""shear_modulus": 5e4"#,
                r#""youngs_modulus": 1.3e5, "poisson_ratio": 0.3, "cohesion": 100, "wall_friction_angle": 20, "cone": "plane_strain""#,
            ),
        ),
    ] {
        let path = dir.path().join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        let out = unisph(&["check", path.to_str().unwrap()]);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

const FERRO: &str = r#"{
  "simulation": { "particle_radius": 0.0005, "end_time": 0.001, "pressure": { "method": "dfsph" } },
  "materials": {
    "ferro": { "density": 1200,
      "magnetic": { "method": "huang2019", "susceptibility": 1, "applied_field": [0, 10000, 0] } }
  },
  "objects": [
    { "type": "fluid_block", "material": "ferro", "min": [0, 0, 0], "max": [0.005, 0.005, 0.005] }
  ]
}"#;

#[test]
fn ferrofluid_scenes_with_bad_parameters_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let var = |from: &str, to: &str| {
        assert!(FERRO.contains(from), "{from}");
        FERRO.replacen(from, to, 1)
    };
    let chi = |v: &str| {
        var(
            r#""susceptibility": 1"#,
            &format!(r#""susceptibility": {v}"#),
        )
    };
    let field = |v: &str| {
        var(
            r#""applied_field": [0, 10000, 0]"#,
            &format!(r#""applied_field": {v}"#),
        )
    };
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "susceptibility_zero",
            chi("0"),
            vec!["materials.ferro.magnetic.susceptibility", "> 0", "found 0"],
        ),
        (
            "susceptibility_negative",
            chi("-2"),
            vec!["materials.ferro.magnetic.susceptibility", "found -2"],
        ),
        (
            "field_not_finite",
            field("[0, 1e999, 0]"),
            vec!["materials.ferro.magnetic.applied_field", "finite"],
        ),
        (
            "field_not_a_vector",
            field("[0, 10000]"),
            vec!["materials.ferro.magnetic.applied_field", "[x, y, z]"],
        ),
        (
            "magnet_inside",
            field(
                r#"[0, 0, 0], "magnet_moment": [0, 1, 0], "magnet_position": [0.0025, 0.0025, 0.0025]"#,
            ),
            vec![
                "materials.ferro.magnetic.magnet_position",
                "outside the magnetic fluid",
            ],
        ),
    ];
    assert_refused(dir.path(), &cases);
    let path = dir.path().join("valid.json");
    std::fs::write(&path, FERRO).unwrap();
    let out = unisph(&["check", path.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

// Issue 23, defects 12–14 and 16: the output folder of a run, and a result that is physically
// meaningless.
#[test]
fn output_folders_are_kept_apart_and_a_crushed_fluid_stops_the_run() {
    let dir = tempfile::tempdir().unwrap();
    // A scene named R&D wrote a .pvd with `file="vtu/R&D_000000.vtu"`, not XML.
    let scene = dir.path().join("R&D.json");
    std::fs::write(&scene, variant(r#""end_time": 0.1"#, r#""end_time": 0.04"#)).unwrap();
    let out = dir.path().join("out");
    let run = |extra: &[&str]| {
        let mut args = vec!["run", scene.to_str().unwrap(), "-o", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        unisph(&args)
    };
    let first = run(&[]);
    assert_eq!(
        first.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let pvd = std::fs::read_to_string(out.join("R&D.pvd")).unwrap();
    assert!(pvd.contains(r#"file="vtu/R&amp;D_000001.vtu""#), "{pvd}");
    assert!(!pvd.contains("R&D"), "{pvd}");
    // A killed write left a hidden partial frame; a frame of a longer earlier run stays unlisted.
    std::fs::write(out.join("vtu/.R&D_000009.vtu.tmp"), b"partial").unwrap();
    std::fs::write(out.join("vtu/R&D_000099.vtu"), b"from another run").unwrap();
    let again = run(&[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(again.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("holds the output of an earlier run") && stderr.contains("--overwrite"),
        "{stderr}"
    );
    assert!(
        !out.join("vtu/.R&D_000009.vtu.tmp").exists(),
        "the partial write is removed at the next start"
    );
    assert!(
        out.join("vtu/R&D_000099.vtu").exists(),
        "nothing of the earlier run is removed without --overwrite"
    );
    let replaced = run(&["--overwrite"]);
    assert_eq!(
        replaced.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&replaced.stderr)
    );
    assert!(
        !out.join("vtu/R&D_000099.vtu").exists(),
        "--overwrite removes the earlier run's frames"
    );
    assert!(out.join("vtu/R&D_000001.vtu").exists());
    // A speed of sound of 0.01 m/s ran to its end at 118 % mean compression with exit 0.
    let soft = dir.path().join("soft.json");
    std::fs::write(
        &soft,
        variant(
            r#""method": "wcsph""#,
            r#""method": "wcsph", "speed_of_sound": 0.01"#,
        )
        .replace(r#""end_time": 0.1"#, r#""end_time": 1"#),
    )
    .unwrap();
    let crushed = unisph(&[
        "run",
        soft.to_str().unwrap(),
        "-o",
        dir.path().join("soft").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&crushed.stderr);
    assert_eq!(crushed.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("compressed beyond use") && stderr.contains("above the bound of 10 %"),
        "{stderr}"
    );
}

/// `unisph render` draws every VTU frame of a run as a PNG of the size asked for, the particles
/// over the background and the colour bar at its place; an attribute the frames do not hold, or
/// a folder without frames, is refused with exit 2.
#[test]
fn render_draws_each_frame_and_refuses_what_it_cannot_draw() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let o = out_dir.to_str().unwrap();
    let scene = scenes().join("dam_break.json");
    let run = unisph(&["run", scene.to_str().unwrap(), "-o", o, "--end-time", "0.1"]);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let r = unisph(&["render", o, "--size", "320x180", "--attribute", "pressure"]);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let pngs: Vec<_> = files_under(&out_dir.join("png"));
    assert_eq!(pngs.len(), 4, "{pngs:?}");
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(out_dir.join("png/dam_break_000003.png")).unwrap(),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (320, 180));
    let px = |x: u32, y: u32| {
        let i = 3 * (y * 320 + x) as usize;
        [buf[i], buf[i + 1], buf[i + 2]]
    };
    let (x0, y0, x1, y1) = unisph_io::render::colorbar_rect(320, 180);
    assert_eq!(px((x0 + x1) / 2, y0), unisph_io::render::colormap(1.0));
    assert_eq!(px((x0 + x1) / 2, y1 - 1), unisph_io::render::colormap(0.0));
    // The fluid block fills a good part of the framed view.
    let drawn = (0..180)
        .flat_map(|y| (0..x0).map(move |x| (x, y)))
        .filter(|&(x, y)| px(x, y) != unisph_io::render::BACKGROUND)
        .count();
    assert!(drawn > 320 * 180 / 20, "{drawn} pixels drawn");

    let bad = unisph(&["render", o, "--attribute", "vorticity"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--attribute vorticity: the frames of")
            && err.contains("velocity, density, pressure, material"),
        "{err}"
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let none = unisph(&["render", empty.to_str().unwrap()]);
    assert_eq!(none.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&none.stderr).contains("no VTU frames"));
    let size = unisph(&["render", o, "--size", "10x10"]);
    assert_eq!(size.status.code(), Some(2));
    // Unwritable targets: a video in a folder that is not there, and a png/ that is a file.
    let video = unisph(&["render", o, "--video", "/nonexistent/folder/clip.mp4"]);
    let err = String::from_utf8_lossy(&video.stderr);
    assert_eq!(video.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--video /nonexistent/folder/clip.mp4: expected a file in an existing folder"),
        "{err}"
    );
    std::fs::remove_dir_all(out_dir.join("png")).unwrap();
    std::fs::write(out_dir.join("png"), b"not a folder").unwrap();
    let blocked = unisph(&["render", o]);
    let err = String::from_utf8_lossy(&blocked.stderr);
    assert_eq!(blocked.status.code(), Some(2), "{err}");
    assert!(err.contains("png: cannot write the images there"), "{err}");
}

/// The first of `names` found on the PATH, if any.
fn on_path(names: &[&str]) -> Option<PathBuf> {
    let paths = std::env::var_os("PATH")?;
    names
        .iter()
        .flat_map(|name| std::env::split_paths(&paths).map(move |d| d.join(name)))
        .find(|p| p.is_file())
}

/// `render --video`: with ffmpeg on the PATH an MP4 of every frame at the scene's frame rate
/// (ffmpeg itself counts its frames and reads its size); without, a note naming ffmpeg and an
/// animated PNG of every frame instead. CI puts ffmpeg on the PATH (imageio-ffmpeg), so both are
/// tested there; elsewhere the MP4 half runs where ffmpeg is installed.
#[test]
fn render_video_is_an_mp4_through_ffmpeg_or_an_animated_png() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let o = out_dir.to_str().unwrap();
    let scene = scenes().join("dam_break.json");
    let run = unisph(&["run", scene.to_str().unwrap(), "-o", o, "--end-time", "0.1"]);
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let empty = dir.path().join("no-programs");
    std::fs::create_dir_all(&empty).unwrap();
    let video = out_dir.join("clip.mp4");
    let r = Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args([
            "render",
            o,
            "--size",
            "160x90",
            "--video",
            video.to_str().unwrap(),
        ])
        .env("PATH", &empty)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(0), "{err}");
    assert!(
        err.contains("ffmpeg is not on the PATH") && err.contains("clip.png"),
        "{err}"
    );
    let apng = std::fs::read(out_dir.join("clip.png")).unwrap();
    // acTL: the animation control chunk, its frame count first.
    let at = apng
        .windows(4)
        .position(|w| w == b"acTL")
        .expect("an animated PNG");
    let frames = u32::from_be_bytes(apng[at + 4..at + 8].try_into().unwrap());
    assert_eq!(frames, 4);
    assert_eq!(apng.windows(4).filter(|w| *w == b"fcTL").count(), 4);

    let Some(ffmpeg) = on_path(&["ffmpeg"]) else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have ffmpeg on the PATH"
        );
        eprintln!("note: no ffmpeg on the PATH: the MP4 half of this test did not run");
        return;
    };
    let r = unisph(&[
        "render",
        o,
        "--size",
        "161x91",
        "--video",
        video.to_str().unwrap(),
    ]);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let probe = Command::new(ffmpeg)
        .args([
            "-hide_banner",
            "-i",
            video.to_str().unwrap(),
            "-f",
            "null",
            "-",
        ])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&probe.stderr);
    assert!(
        said.contains("Video: h264") && said.contains("162x92") && said.contains("30 fps"),
        "{said}"
    );
    let counted = said
        .rsplit("frame=")
        .next()
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse::<u32>().ok());
    assert_eq!(counted, Some(4), "{said}");
}

/// `run --preview` draws each frame as a PNG as it is written, 960x540, one per VTU frame, and
/// writes the same VTU frames as a run without it.
#[test]
fn run_preview_draws_each_frame_as_it_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("dam_break.json");
    let (with, without) = (dir.path().join("with"), dir.path().join("without"));
    for (out, extra) in [(&with, Some("--preview")), (&without, None)] {
        let mut args = vec!["run", scene.to_str().unwrap(), "-o", out.to_str().unwrap()];
        args.extend(["--end-time", "0.1"]);
        args.extend(extra);
        let r = unisph(&args);
        assert_eq!(
            r.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&r.stderr)
        );
    }
    let pngs = files_under(&with.join("png"));
    assert_eq!(pngs.len(), 4, "{pngs:?}");
    for p in &pngs {
        let bytes = std::fs::read(with.join("png").join(p)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let size = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
        assert_eq!((size(16), size(20)), (960, 540), "{}", p.display());
    }
    for f in files_under(&without.join("vtu")) {
        let a = std::fs::read(with.join("vtu").join(&f)).unwrap();
        assert!(
            a == std::fs::read(without.join("vtu").join(&f)).unwrap(),
            "{}",
            f.display()
        );
    }
}

/// `output.camera` in the scene is the camera of `render` (the same image as the command line's
/// camera at those values, another than the default framing), and a bad one is refused with its
/// path.
#[test]
fn the_scenes_camera_is_the_images_camera_and_a_bad_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let camera = r#""camera": { "position": [3, 2, 4], "target": [0.4, 0.3, 0.5], "fov": 30 }"#;
    let scene = VALID.replacen(
        "\n  ]\n}",
        &format!("\n  ],\n  \"output\": {{ {camera} }}\n}}"),
        1,
    );
    let path = dir.path().join("framed.json");
    std::fs::write(&path, &scene).unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let r = unisph(&["run", path.to_str().unwrap(), "-o", o, "--end-time", "0.02"]);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let image = |args: &[&str]| {
        let mut all = vec!["render", o, "--size", "200x120"];
        all.extend(args);
        let r = unisph(&all);
        assert_eq!(
            r.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&r.stderr)
        );
        std::fs::read(out.join("png/framed_000000.png")).unwrap()
    };
    let from_scene = image(&[]);
    let given = [
        "--camera-position",
        "3,2,4",
        "--camera-target",
        "0.4,0.3,0.5",
        "--fov",
        "30",
    ];
    assert!(
        image(&given) == from_scene,
        "the scene's camera is not the one used"
    );
    assert!(image(&["--camera-position", "-3,2,4"]) != from_scene);

    let bad = |from: &str, to: &str| scene.replacen(from, to, 1);
    assert_refused(
        dir.path(),
        &[
            (
                "fov",
                bad("\"fov\": 30", "\"fov\": 0"),
                vec!["output.camera.fov: expected a field of view between 1 and 170 degrees"],
            ),
            (
                "target",
                bad("[0.4, 0.3, 0.5]", "[3, 2, 4]"),
                vec!["output.camera.target: expected a point other than the camera's position"],
            ),
            (
                "unknown",
                bad("\"fov\": 30", "\"zoom\": 2"),
                vec!["output.camera", "zoom"],
            ),
        ],
    );
}

/// Parse an OBJ file's vertices and triangles (1-based), and the enclosed volume.
fn obj_volume(path: &Path) -> (usize, usize, f64) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut v: Vec<[f64; 3]> = Vec::new();
    let mut faces = 0;
    let mut volume = 0.0;
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.map(|x| x.parse().unwrap()).collect();
                v.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let i: Vec<usize> = it.map(|x| x.parse::<usize>().unwrap() - 1).collect();
                let (a, b, c) = (v[i[0]], v[i[1]], v[i[2]]);
                volume += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0;
                faces += 1;
            }
            _ => {}
        }
    }
    (v.len(), faces, volume)
}

/// A dam break meshes without error, during the run (`output.formats` with "surface") and
/// after it (`unisph mesh`), to the same surfaces: each encloses about the water's volume.
/// Bad reconstruction parameters are refused with their path or option.
#[test]
fn dam_break_frames_mesh_during_and_after_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenes().join("dam_break_dfsph.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(v["output"]["formats"]
        .as_array()
        .unwrap()
        .contains(&"vtu".into()));
    let with_surface = text.replacen(
        "\"formats\": [\"vtu\"",
        "\"formats\": [\"vtu\", \"surface\"",
        1,
    );
    assert_ne!(with_surface, text);
    let path = dir.path().join("meshed.json");
    std::fs::write(&path, &with_surface).unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let r = unisph(&["run", path.to_str().unwrap(), "-o", o, "--end-time", "0.1"]);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let during: Vec<_> = files_under(&out.join("surface"))
        .into_iter()
        .filter(|f| f.extension().is_some_and(|e| e == "obj"))
        .collect();
    assert_eq!(during.len(), 4, "{during:?}");
    // ParaView's series of the surfaces: VTU triangle cells as many as the OBJ's faces, read
    // by vtkio.
    let pvd = std::fs::read_to_string(out.join("meshed_surface.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet ").count(), 4, "{pvd}");
    let vtk = vtkio::Vtk::import(out.join("surface/meshed_000002.vtu")).unwrap();
    let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        panic!("not an unstructured grid")
    };
    let piece = pieces
        .into_iter()
        .next()
        .unwrap()
        .into_loaded_piece_data(None)
        .unwrap();
    let (_, faces, _) = obj_volume(&out.join("surface/meshed_000002.obj"));
    assert_eq!(piece.cells.types.len(), faces);
    assert!(piece
        .cells
        .types
        .iter()
        .all(|t| *t == vtkio::model::CellType::Triangle));
    let volumes: Vec<f64> = during
        .iter()
        .map(|f| obj_volume(&out.join("surface").join(f)).2)
        .collect();
    let m = unisph(&["mesh", o]);
    assert_eq!(
        m.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&m.stderr)
    );
    // The water block of the scene: 0.5 x 1 x 0.48 m (r = 0.02 m).
    let water = 0.5 * 1.0 * 0.48;
    for (f, during) in during.iter().zip(&volumes) {
        let (verts, faces, after) = obj_volume(&out.join("surface").join(f));
        assert!(
            verts > 1000 && faces > 2000,
            "{}: {verts} vertices, {faces} faces",
            f.display()
        );
        assert!(
            (after / during - 1.0).abs() < 1e-4,
            "{}: {after} vs {during}",
            f.display()
        );
        assert!(
            (after / water - 1.0).abs() < 0.1,
            "{}: {after} m³ of {water}",
            f.display()
        );
    }
    // render draws the surface where there is one, the particles with --particles.
    let frame = out.join("png/meshed_000003.png");
    let draw = |extra: &[&str]| {
        let mut args = vec!["render", o, "--size", "160x90", "--attribute", "pressure"];
        args.extend(extra);
        let r = unisph(&args);
        assert_eq!(
            r.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&r.stderr)
        );
        std::fs::read(&frame).unwrap()
    };
    let (surface, particles) = (draw(&[]), draw(&["--particles"]));
    assert!(surface != particles, "the surface is not drawn");
    let bad = unisph(&["mesh", o, "--cube-size", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("--cube-size: expected 0.1 to 4, found 0")
    );
    let refused = with_surface.replacen(
        "\"output\": {",
        "\"output\": { \"surface\": { \"smoothing_length\": 0.2 },",
        1,
    );
    std::fs::write(&path, refused).unwrap();
    let c = unisph(&["check", path.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&c.stderr);
    assert_eq!(c.status.code(), Some(2), "{err}");
    assert!(
        err.contains("output.surface.smoothing_length: expected 1 to 10, found 0.2"),
        "{err}"
    );
}

/// `unisph view` writes a page that a real headless Chromium opens from the file (no server):
/// stepping through three frames, the page's own draw call draws as many points as each frame
/// has particles, its canvas is covered where the fluid is, and a screenshot is not blank.
/// Skipped with a note where no Chromium is installed, but not in CI (`.ci/run` installs it).
#[test]
fn the_viewer_plays_the_frames_in_a_real_browser() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let scene = scenes().join("dam_break.json");
    let r = unisph(&["run", scene.to_str().unwrap(), "-o", o, "--end-time", "0.1"]);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let v = unisph(&["view", o]);
    assert_eq!(
        v.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&v.stderr)
    );
    let page = out.join("view.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "the page fetches nothing"
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_eq!(
        unisph(&["view", empty.to_str().unwrap()]).status.code(),
        Some(2)
    );

    // --serve: the same page over HTTP on localhost.
    let port = 20000 + (std::process::id() % 20000) as u16;
    let mut server = Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args(["view", o, "--serve", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut served = String::new();
    for _ in 0..100 {
        use std::io::{Read, Write};
        if let Ok(mut c) = std::net::TcpStream::connect(("127.0.0.1", port)) {
            c.write_all(b"GET / HTTP/1.0\r\n\r\n").unwrap();
            c.read_to_string(&mut served).unwrap();
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    server.kill().unwrap();
    let _ = server.wait();
    assert!(
        served.starts_with("HTTP/1.1 200 OK"),
        "{}",
        &served[..served.len().min(200)]
    );
    assert!(
        served.ends_with(&html),
        "the served page is the written one"
    );

    // A headless Chromium.
    let Some(browser) = on_path(&["chromium", "chromium-browser", "google-chrome"]) else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have chromium on the PATH"
        );
        eprintln!("note: no chromium on the PATH: the browser half of this test did not run");
        return;
    };
    let url = format!("file://{}?steps=0,2,3", page.display());
    let flags = [
        "--headless",
        "--no-sandbox",
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        "--window-size=800,600",
    ];
    let dom = Command::new(&browser)
        .args(flags)
        .args(["--dump-dom", &url])
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&dom.stdout);
    let status = dom
        .split("<pre id=\"status\">")
        .nth(1)
        .and_then(|s| s.split("</pre>").next())
        .unwrap_or_else(|| panic!("no status in the page: {dom}"));
    let report: serde_json::Value = serde_json::from_str(status).unwrap();
    // The scene's metadata on the page: its pressure solver and material with its method.
    let meta = dom.split("<div id=\"meta\">").nth(1).unwrap_or_default();
    assert!(
        meta.starts_with("dam_break: wcsph; water (standard)"),
        "{}",
        &meta[..meta.len().min(200)]
    );
    let n = 12 * 25 * 12; // the dam break's fluid block at d = 0.04 m
    assert_eq!(report["frames"], 4, "{report}");
    let steps = report["report"].as_array().unwrap();
    assert_eq!(steps.len(), 3);
    for (s, frame) in steps.iter().zip([0, 2, 3]) {
        assert_eq!(s["frame"], frame, "{report}");
        assert_eq!(s["points"], n, "{report}");
        assert_eq!(report["particles"][frame], n, "{report}");
        assert!(
            s["covered"].as_u64().unwrap() > 2000,
            "little drawn: {report}"
        );
    }
    let shot = dir.path().join("shot.png");
    let r = Command::new(&browser)
        .args(flags)
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .output()
        .unwrap();
    assert!(shot.is_file(), "{}", String::from_utf8_lossy(&r.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.line_size / info.width as usize;
    let first = buf[..3].to_vec();
    let differing = buf.chunks(channels).filter(|p| p[..3] != first[..]).count();
    assert!(
        differing > (info.width * info.height / 50) as usize,
        "a blank screenshot: {differing} pixels"
    );
}
