//! Any text as a scene file: parsed and, when it parses, built under a 64 MiB limit (meshes
//! resolve against the shipped scenes' folder). Refusals are fine; a panic or an abort is a bug.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(scene) = unisph_scene::schema::parse(text) else {
        return;
    };
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    if let Ok(built) = unisph_scene::build_within(&scene, &dir, "fuzz", Some(64 << 20)) {
        let _ = built.world.estimated_memory();
        let _ = built.world.initial_time_step();
    }
});
