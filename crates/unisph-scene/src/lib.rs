//! unisph scene files: the JSON schema (serde + JSON Schema), validation with path-naming errors,
//! and the builders that turn a scene into a [`unisph::World`].
//!
//! Every field is in SI units, stated in the schema. Unknown keys are errors: a typo is never
//! silently ignored.

mod blocks;
mod build;
mod error;
pub mod obj;
pub mod resume;
pub mod sample;
pub mod schema;
mod strict;

pub use build::{available_memory, build, build_within, Built, RunConfig, Summary, START_OVERLAP};
pub use error::SceneError;
pub use schema::Scene;

use std::path::Path;

/// Read, parse and validate a scene file, then build its world.
pub fn load(path: &Path) -> Result<Built, SceneError> {
    load_within(path, None)
}

/// [`load`], refusing a scene that would need more than `max_memory` bytes (`None`: the memory
/// available now).
pub fn load_within(path: &Path, max_memory: Option<u64>) -> Result<Built, SceneError> {
    let file = path.display().to_string();
    resume::Origin::of_file(path)?
        .build(max_memory)
        .map_err(|e| e.in_file(&file))
}

/// The boxes (min, max corners, m) of a scene's `box_container` and `wall_block` objects, read
/// from its JSON text as far as it reads (for previews: nothing for a text that does not).
pub fn box_containers(text: &str) -> Vec<([f32; 3], [f32; 3])> {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(text) else {
        return Vec::new();
    };
    let point = |p: Option<&serde_json::Value>| -> Option<[f32; 3]> {
        let c: Vec<f32> = p?
            .as_array()?
            .iter()
            .filter_map(|x| x.as_f64())
            .map(|x| x as f32)
            .collect();
        (c.len() == 3).then(|| [c[0], c[1], c[2]])
    };
    v["objects"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|o| o["type"] == "box_container" || o["type"] == "wall_block")
        .filter_map(|o| Some((point(o.get("min"))?, point(o.get("max"))?)))
        .collect()
}

/// The JSON Schema of scene files, pretty-printed.
pub fn json_schema() -> String {
    let schema = schemars::schema_for!(Scene);
    serde_json::to_string_pretty(&schema).unwrap_or_default()
}
