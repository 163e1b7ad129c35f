//! Any bytes as a checkpoint (issue 23). The first byte picks the path: even, the rest is read
//! as a whole file (header, version, precision, hash); odd, the rest is wrapped in a valid header
//! and hash, so the fuzzer reaches the records themselves, loaded over a small world of
//! `fuzz/checkpoint_scene.json` (fluid with Weiler 2018 viscosity, a Peer 2018 cube, a rigid box,
//! lattice walls under DFSPH). Refusals are fine; a panic, an abort or a huge allocation is a bug.
#![no_main]

use libfuzzer_sys::fuzz_target;

const SCENE: &str = include_str!("../checkpoint_scene.json");

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    if pick % 2 == 0 {
        let _ = unisph::checkpoint::open(rest);
        return;
    }
    let Ok(scene) = unisph_scene::schema::parse(SCENE) else {
        return;
    };
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let Ok(mut built) = unisph_scene::build(&scene, dir, "fuzz") else {
        return;
    };
    let file = unisph::checkpoint::assemble("{}", rest);
    let _ = built.world.resume_from(&file);
});
