//! Checkpoints and `unisph resume` (issue 23): a run checkpointed and resumed writes the frames
//! of the run that was never stopped, byte for byte, whatever the threads and however it was
//! stopped (SIGKILL at random moments, SIGTERM); a missing, damaged or foreign checkpoint is
//! refused with exit 2.

#![cfg(unix)]
#![allow(clippy::unwrap_used)]

mod common;

use common::files_under;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn scene(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn unisph(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: Output, what: &str) -> Output {
    assert_eq!(
        out.status.code(),
        Some(0),
        "{what}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Every file a run wrote but its checkpoint and the copied scene, with its bytes.
fn frames(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    files_under(dir)
        .into_iter()
        .filter(|f| f != Path::new("checkpoint.bin") && f != Path::new("scene.json"))
        .map(|f| {
            let bytes = std::fs::read(dir.join(&f)).unwrap();
            (f, bytes)
        })
        .collect()
}

fn assert_same_frames(a: &Path, b: &Path, what: &str) {
    let (fa, fb) = (frames(a), frames(b));
    let names = |f: &[(PathBuf, Vec<u8>)]| f.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&fa), names(&fb), "{what}: the files written");
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{what}: {} differs", name.display());
    }
}

/// Checkpointed at 0.5 s (the end of a run to 0.5 s) and resumed to 0.6 s, on one thread then
/// two and on two then one: the frames of a run to 0.6 s on one thread, for WCSPH, DFSPH with
/// elastic solids, Weiler 2018 viscosity, and rigid bodies (whose `bodies.csv` goes on from the
/// checkpoint's row).
#[test]
fn a_run_checkpointed_at_half_a_second_resumes_to_the_same_frames() {
    let tmp = tempfile::tempdir().unwrap();
    for name in [
        "dam_break.json",
        "elastic_cubes_into_water.json",
        "honey_coiling.json",
        "floating_boxes.json",
    ] {
        let whole = tmp.path().join(format!("whole_{name}"));
        let w = whole.to_str().unwrap();
        ok(
            unisph(&[
                "run",
                &scene(name),
                "-o",
                w,
                "--end-time",
                "0.6",
                "--threads",
                "1",
            ]),
            name,
        );
        for (first, then) in [("1", "2"), ("2", "1")] {
            let dir = tmp.path().join(format!("{name}_{first}_{then}"));
            let d = dir.to_str().unwrap();
            ok(
                unisph(&[
                    "run",
                    &scene(name),
                    "-o",
                    d,
                    "--end-time",
                    "0.5",
                    "--threads",
                    first,
                    "--checkpoint-every",
                    "0.5",
                ]),
                name,
            );
            assert!(dir.join("checkpoint.bin").is_file(), "{name}");
            let out = ok(
                unisph(&["resume", d, "--end-time", "0.6", "--threads", then]),
                name,
            );
            let said = String::from_utf8_lossy(&out.stdout);
            assert!(
                said.contains("resuming") && said.contains("t = 0.5000 s"),
                "{said}"
            );
            assert_same_frames(
                &whole,
                &dir,
                &format!("{name}, threads {first} then {then}"),
            );
        }
    }
}

/// A small xorshift: the same "random" moments on every run of the test.
struct Moments(u64);

impl Moments {
    fn next(&mut self, below: Duration) -> Duration {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        below.mul_f64((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Start `args`, stop it with `signal` after `after` unless it ends first; its exit code
/// (None: killed) and whether the signal reached it.
fn stop_after(args: &[&str], after: Duration, signal: i32) -> (Option<i32>, bool) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_unisph"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while start.elapsed() < after {
        if let Some(status) = child.try_wait().unwrap() {
            return (status.code(), false);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // SAFETY: a plain kill(2) of our own child, which has not been reaped yet.
    unsafe {
        libc::kill(child.id() as i32, signal);
    }
    (child.wait().unwrap().code(), true)
}

/// Runs killed with SIGKILL at random moments, their resumes killed again at others, then
/// resumed to the end, until 20 kills have landed: every one writes the frames of the run never
/// stopped. One more is stopped by SIGTERM, which writes a checkpoint and exits 143.
#[test]
fn runs_killed_at_random_moments_resume_to_the_same_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let s = scene("dam_break_dfsph.json");
    let whole = tmp.path().join("whole");
    let w = whole.to_str().unwrap();
    let start = Instant::now();
    ok(
        unisph(&["run", &s, "-o", w, "--end-time", "0.3", "--threads", "2"]),
        "whole",
    );
    let span = start.elapsed();
    let mut moments = Moments(0x9e37_79b9_7f4a_7c15);
    let mut kills = 0;
    // Trials until 20 kills have landed (a kill that comes after its run ended is no kill), at
    // most 60.
    let mut trial = 0;
    while kills < 20 {
        assert!(trial < 60, "only {kills} kills landed in {trial} trials");
        trial += 1;
        let dir = tmp.path().join(format!("trial{trial}"));
        let d = dir.to_str().unwrap();
        let run = [
            "run",
            &s,
            "-o",
            d,
            "--end-time",
            "0.3",
            "--threads",
            "2",
            "--checkpoint-every",
            "0.02",
            "--overwrite",
        ];
        let (_, killed) = stop_after(&run, moments.next(span), libc::SIGKILL);
        kills += usize::from(killed);
        let resume = ["resume", d, "--threads", "2"];
        if dir.join("checkpoint.bin").is_file() {
            let (_, killed) = stop_after(&resume, moments.next(span), libc::SIGKILL);
            kills += usize::from(killed);
        }
        if dir.join("checkpoint.bin").is_file() {
            ok(unisph(&resume), &format!("trial {trial}"));
        } else {
            // Killed before its first checkpoint: nothing to resume, run it again.
            ok(unisph(&run), &format!("trial {trial}"));
        }
        assert_same_frames(&whole, &dir, &format!("trial {trial}"));
        // Keep the disk small: a trial's folder is 1-2 MB.
        std::fs::remove_dir_all(&dir).unwrap();
    }

    let dir = tmp.path().join("term");
    let d = dir.to_str().unwrap();
    let (code, signalled) = stop_after(
        &["run", &s, "-o", d, "--end-time", "0.3", "--threads", "2"],
        span / 2,
        libc::SIGTERM,
    );
    assert!(signalled);
    assert_eq!(code, Some(143), "SIGTERM exits 143 after its checkpoint");
    ok(unisph(&["resume", d]), "after SIGTERM");
    assert_same_frames(&whole, &dir, "after SIGTERM");
}

#[test]
fn a_missing_damaged_or_foreign_checkpoint_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let d = dir.to_str().unwrap();
    let refused = |out: Output, expect: &str| {
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(expect), "expected `{expect}` in: {err}");
    };
    refused(unisph(&["resume", d]), "no checkpoint.bin to resume from");
    ok(
        unisph(&[
            "run",
            &scene("hydrostatic.json"),
            "-o",
            d,
            "--end-time",
            "0.01",
            "--checkpoint-every",
            "0.005",
        ]),
        "run",
    );
    let path = dir.join("checkpoint.bin");
    let good = std::fs::read(&path).unwrap();
    let named = format!("{}: ", path.display());

    let mut bad = good.clone();
    let at = bad.len() / 2;
    bad[at] ^= 0x40;
    std::fs::write(&path, &bad).unwrap();
    refused(
        unisph(&["resume", d]),
        &format!("{named}damaged checkpoint"),
    );

    std::fs::write(&path, &good[..good.len() - 100]).unwrap();
    refused(
        unisph(&["resume", d]),
        &format!("{named}damaged checkpoint"),
    );

    std::fs::write(&path, b"{\"simulation\": {}}").unwrap();
    refused(
        unisph(&["resume", d]),
        &format!("{named}not a unisph checkpoint"),
    );

    std::fs::write(&path, &good).unwrap();
    let out = ok(unisph(&["resume", d]), "the good one");
    assert!(String::from_utf8_lossy(&out.stdout).contains("at its end time already"));
    refused(
        unisph(&["resume", d, "--checkpoint-every", "0"]),
        "--checkpoint-every: expected a positive time",
    );
}
