//! Any bytes as a Wavefront OBJ file, as `load_mesh` reads them: text, then the OBJ parser.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = unisph_scene::obj::parse(text);
    }
});
