//! unisph scene files: the JSON schema (serde + JSON Schema), validation with path-naming errors,
//! and the builders that turn a scene into a [`unisph::World`].
//!
//! Every field is in SI units, stated in the schema. Unknown keys are errors: a typo is never
//! silently ignored.

mod blocks;
mod build;
mod error;
pub mod obj;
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
    let text = std::fs::read_to_string(path)
        .map_err(|e| SceneError::new(&file, "", format!("cannot read the scene file: {e}")))?;
    let scene = schema::parse(&text).map_err(|e| e.in_file(&file))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    build_within(&scene, dir, &name, max_memory).map_err(|e| e.in_file(&file))
}

/// The JSON Schema of scene files, pretty-printed.
pub fn json_schema() -> String {
    let schema = schemars::schema_for!(Scene);
    serde_json::to_string_pretty(&schema).unwrap_or_default()
}
