//! Checkpoint files of scenes: the world's state (`unisph::checkpoint`) with the scene as run in
//! its header, so that a checkpoint alone builds the world again and goes on from it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unisph::World;

use crate::{build_within, schema, Built, SceneError};

/// Where a world came from: enough to build it again.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Origin {
    /// The scene's JSON text, as run.
    pub scene: String,
    /// The folder its relative paths (meshes) are resolved against (absolute in a checkpoint,
    /// where it can be).
    pub dir: PathBuf,
    /// The scene's name (output files).
    pub name: String,
}

impl Origin {
    /// A scene as text, with the folder of its relative paths.
    pub fn new(scene: String, dir: &Path, name: &str) -> Self {
        Self {
            scene,
            dir: dir.to_path_buf(),
            name: name.to_owned(),
        }
    }

    /// The scene file at `path`, read.
    pub fn of_file(path: &Path) -> Result<Self, SceneError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| SceneError::new(&file, "", format!("cannot read the scene file: {e}")))?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scene".into());
        Ok(Self::new(
            text,
            path.parent().unwrap_or(Path::new(".")),
            &name,
        ))
    }

    /// Parse the scene and build its world.
    pub fn build(&self, max_memory: Option<u64>) -> Result<Built, SceneError> {
        let scene = schema::parse(&self.scene)?;
        build_within(&scene, &self.dir, &self.name, max_memory)
    }
}

/// The header of a checkpoint file.
#[derive(Serialize, Deserialize)]
struct Meta {
    /// The unisph version that wrote it.
    unisph: String,
    origin: Origin,
    /// What the caller keeps beside the world (the CLI's frame counter, Python's next frame).
    extra: serde_json::Value,
}

/// A checkpoint of `world`, built from `origin`, with the caller's `extra`.
pub fn save(world: &mut World, origin: &Origin, extra: serde_json::Value) -> Vec<u8> {
    let mut origin = origin.clone();
    if let Ok(dir) = std::fs::canonicalize(&origin.dir) {
        origin.dir = dir;
    }
    let meta = Meta {
        unisph: env!("CARGO_PKG_VERSION").into(),
        origin,
        extra,
    };
    let text = serde_json::to_string(&meta).unwrap_or_default();
    world.checkpoint(&text)
}

/// The world of checkpoint `bytes` (read from `file`, for messages), rebuilt from its scene and
/// loaded, its origin, and the caller's `extra`.
pub fn load(
    bytes: &[u8],
    file: &str,
    max_memory: Option<u64>,
) -> Result<(Built, Origin, serde_json::Value), SceneError> {
    let refuse = |m: String| SceneError::new(file, "", m);
    let (text, _) = unisph::checkpoint::open(bytes).map_err(|e| refuse(e.to_string()))?;
    let meta: Meta = serde_json::from_str(text)
        .map_err(|e| refuse(format!("damaged checkpoint: its header does not read: {e}")))?;
    let mut built = meta.origin.build(max_memory).map_err(|e| {
        refuse(format!(
            "the checkpoint's scene (folder {}) no longer builds: {e}",
            meta.origin.dir.display()
        ))
    })?;
    built
        .world
        .resume_from(bytes)
        .map_err(|e| refuse(e.to_string()))?;
    Ok((built, meta.origin, meta.extra))
}
