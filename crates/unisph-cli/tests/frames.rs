//! Regression guard for restructurings: every shipped scene, run for a short while on one and on
//! two threads, writes frames whose bytes hash to the value recorded in `frame_checksums.txt`.
//!
//! The checksums were recorded with the build before the seams of issue 17 (commit 4f9cfca), so a
//! change that only moves code keeps them. A change that alters the physics on purpose changes
//! them: rerun with `UNISPH_RECORD_CHECKSUMS=1` to write the new values, and say why in the
//! commit. They hold for the default single-precision build on x86_64.

#![allow(clippy::unwrap_used)]

mod common;

use common::files_under;

use std::path::Path;
use std::process::Command;

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// FNV-1a, 64 bit: enough to tell two byte streams apart here.
fn fnv1a(hash: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *hash ^= u64::from(b);
        *hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
}

/// Run `scene` to `end_time` on `threads` threads; the hash of every file written (names and
/// bytes, the copied scene aside) and the number of frames.
fn run(scene: &Path, end_time: &str, threads: &str, out: &Path) -> (u64, usize) {
    let status = Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args(["run", scene.to_str().unwrap(), "-o", out.to_str().unwrap()])
        .args(["--end-time", end_time, "--threads", threads])
        .output()
        .unwrap();
    assert_eq!(
        status.status.code(),
        Some(0),
        "{}: {}",
        scene.display(),
        String::from_utf8_lossy(&status.stderr)
    );
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let mut frames = 0;
    for f in files_under(out) {
        // The copied scene, and the walls' samples written once for images: not frames.
        if f == Path::new("scene.json") || f == Path::new("walls.vtu") {
            continue;
        }
        frames += usize::from(f.extension().is_some_and(|e| e == "vtu" || e == "ply"));
        fnv1a(&mut hash, f.to_string_lossy().as_bytes());
        fnv1a(&mut hash, &std::fs::read(out.join(&f)).unwrap());
    }
    (hash, frames)
}

/// (scene file, end time): each long enough for at least one Z-order reorder after the first
/// (100 steps), so that every method's state is permuted at least once.
const CASES: [(&str, &str); 14] = [
    ("box_stack.json", "0.5"),
    ("cantilever.json", "0.25"),
    ("dam_break.json", "0.1"),
    ("dam_break_dfsph.json", "0.5"),
    ("elastic_cubes_into_water.json", "0.5"),
    ("ferrofluid_droplet_on_magnet.json", "0.08"),
    ("floating_boxes.json", "0.3"),
    ("folding_bar.json", "0.5"),
    ("honey_coiling.json", "0.5"),
    ("honey_dam_break.json", "0.5"),
    ("hydrostatic.json", "0.1"),
    ("incline.json", "0.3"),
    ("sand_column_collapse.json", "0.1"),
    ("viscous_column_buckling.json", "0.5"),
];

#[test]
fn shipped_scenes_write_their_recorded_frames_on_one_and_two_threads() {
    let scenes = manifest().join("../../scenes");
    let record_path = manifest().join("tests/frame_checksums.txt");
    let record = std::env::var_os("UNISPH_RECORD_CHECKSUMS").is_some();
    let recorded = std::fs::read_to_string(&record_path).unwrap_or_default();
    let expected = |name: &str| -> Option<String> {
        recorded
            .lines()
            .filter(|l| !l.starts_with('#'))
            .find_map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                (f.len() == 3 && f[0] == name).then(|| format!("{} {}", f[1], f[2]))
            })
    };
    let mut lines = vec![
        "# scene end_time fnv1a64 of its frames (tests/frames.rs; recorded before issue 17)".into(),
    ];
    let dir = tempfile::tempdir().unwrap();
    let mut wrong = Vec::new();
    for (name, end) in CASES {
        let mut hashes = Vec::new();
        for threads in ["1", "2"] {
            let out = dir.path().join(format!("{name}_{threads}"));
            let (hash, frames) = run(&scenes.join(name), end, threads, &out);
            assert!(frames >= 2, "{name}: {frames} frames");
            hashes.push(format!("{hash:016x}"));
        }
        assert_eq!(
            hashes[0], hashes[1],
            "{name}: the frames differ between 1 and 2 threads"
        );
        let got = format!("{end} {}", hashes[0]);
        lines.push(format!("{name} {got}"));
        if !record && expected(name).as_deref() != Some(got.as_str()) {
            wrong.push(format!("{name}: recorded {:?}, got {got}", expected(name)));
        }
    }
    if record {
        std::fs::write(&record_path, lines.join("\n") + "\n").unwrap();
        return;
    }
    assert!(
        wrong.is_empty(),
        "frames differ from the recorded ones:\n{}",
        wrong.join("\n")
    );
}
