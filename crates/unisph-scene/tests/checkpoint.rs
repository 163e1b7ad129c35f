//! Checkpoints (issue 23): a world rebuilt from its scene and loaded from a checkpoint goes on
//! bit for bit as the world that wrote it, for every shipped scene; other scenes' and damaged
//! checkpoints are refused.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use unisph::checkpoint::CheckpointError;
use unisph::{Real, World};

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
}

fn world(name: &str) -> World {
    unisph_scene::load(&scenes().join(name))
        .unwrap_or_else(|e| panic!("{e}"))
        .world
}

const WEILER: &str =
    "\"method\": \"weiler2018\", \"dynamic_viscosity\": 50, \"boundary_viscosity\": 50";

/// A shipped scene with `from` replaced by `to` in its text: the methods no shipped scene uses.
fn variant(name: &str, from: &str, to: &str) -> World {
    let text = std::fs::read_to_string(scenes().join(name)).unwrap();
    assert!(text.contains(from), "{name}");
    let scene = unisph_scene::schema::parse(&text.replace(from, to)).unwrap();
    unisph_scene::build(&scene, &scenes(), "variant")
        .unwrap_or_else(|e| panic!("{e}"))
        .world
}

fn steps(w: &mut World, n: u64, name: &str) {
    for _ in 0..n {
        w.step(Real::INFINITY)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// Checkpointed after 92 steps, both worlds go to step 112: through a reorder after the load
/// and the Z-order reorder at step 100, two plastic rest-state rebuilds (every 10 steps at most)
/// and far enough for a missed warm start to change the bits. Compared: the whole
/// state the next checkpoint holds, every particle field and every stage's, byte for byte.
#[test]
fn every_shipped_scene_resumes_bit_for_bit() {
    let mut names: Vec<String> = std::fs::read_dir(scenes())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".json"))
        .collect();
    names.sort();
    assert!(names.len() >= 20, "{names:?}");
    let variants = [
        ("dam_break_dfsph.json", "\"dfsph\"", "\"iisph\""),
        (
            "honey_dam_break.json",
            WEILER,
            "\"method\": \"takahashi2015\", \"dynamic_viscosity\": 50",
        ),
        (
            "honey_dam_break.json",
            WEILER,
            "\"method\": \"peer2015\", \"shear_reduction\": 0.5",
        ),
        ("cantilever.json", "\"peer2018\"", "\"solenthaler2007\""),
    ];
    let cases = names.iter().map(|n| (n.clone(), None)).chain(
        variants
            .iter()
            .map(|&(n, f, t)| (format!("{n} with {t}"), Some((n, f, t)))),
    );
    for (name, variant_of) in cases {
        let name = &name;
        let world = |_: &str| match variant_of {
            Some((n, f, t)) => variant(n, f, t),
            None => world(name),
        };
        let mut a = world(name);
        steps(&mut a, 92, name);
        let saved = a.checkpoint("meta");
        // A reorder right after the checkpoint, in both: one that moves every particle (the
        // scene's own reorders barely move the slow ones'), so state kept per particle or per
        // member must map through it.
        let reverse: Vec<u32> = (0..a.particles.len() as u32).rev().collect();
        a.permute(&reverse);
        steps(&mut a, 20, name);

        let mut b = world(name);
        b.resume_from(&saved)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(b.steps, 92, "{name}");
        b.permute(&reverse);
        steps(&mut b, 20, name);
        assert_eq!(a.time.to_bits(), b.time.to_bits(), "{name}: time");
        let (ca, cb) = (a.checkpoint(""), b.checkpoint(""));
        assert_eq!(ca.len(), cb.len(), "{name}: state sizes");
        if let Some(at) = ca.iter().zip(&cb).position(|(x, y)| x != y) {
            let moved = (0..a.particles.len())
                .filter(|&i| {
                    a.particles.x[i].to_array().map(Real::to_bits)
                        != b.particles.x[i].to_array().map(Real::to_bits)
                })
                .count();
            panic!("{name}: the resumed state differs from byte {at} of {} ({moved} particle positions differ)", ca.len());
        }
    }
}

#[test]
fn another_scenes_or_a_damaged_checkpoint_is_refused() {
    let mut a = world("dam_break.json");
    steps(&mut a, 3, "dam_break.json");
    let saved = a.checkpoint("meta");

    let mut other = world("hydrostatic.json");
    let e = other.resume_from(&saved).unwrap_err();
    assert!(matches!(e, CheckpointError::Mismatch(_)), "{e}");
    assert!(e.to_string().contains("this world has"), "{e}");

    let mut cut = world("dam_break.json");
    let e = cut.resume_from(&saved[..saved.len() / 2]).unwrap_err();
    assert!(matches!(e, CheckpointError::Damaged(_)), "{e}");

    let mut flipped = saved.clone();
    let mid = flipped.len() / 3;
    flipped[mid] ^= 1;
    let e = world("dam_break.json").resume_from(&flipped).unwrap_err();
    assert!(e.to_string().contains("hash does not match"), "{e}");

    let e = world("dam_break.json")
        .resume_from(b"{\"simulation\": {}}")
        .unwrap_err();
    assert!(matches!(e, CheckpointError::Foreign), "{e}");
}
