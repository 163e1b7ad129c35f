//! unisph exports: binary VTU frames with a `.pvd` time series (ParaView) and binary PLY frames
//! (Blender, Houdini). Every file is written atomically: a temporary file in the same folder, then
//! a rename, so a reader never sees half a frame and a crash leaves earlier frames intact.

mod bodies;
mod frame;
mod ply;
mod pvd;
mod read;
pub mod render;
pub mod surface;
mod vtu;

pub use bodies::{body_csv_rows, BODY_CSV_HEADER};
pub use frame::{Column, Frame, UnknownField};
pub use ply::write_ply;
pub use pvd::PvdSeries;
pub use read::{read_vtu, FrameData, PointArray};
pub use vtu::{base64, encode_mesh_vtu, write_vtu};

use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` atomically (temporary sibling, flush, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        std::fs::rename(&tmp, path)
    })();
    // A failed write (a full disk) left its partial file behind, and kept the disk full.
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Remove what a killed run's `write_atomic` left in `dir`: its hidden `.*.tmp` files.
pub fn remove_partial_writes(dir: &Path) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with('.') && name.ends_with(".tmp") && entry.file_type()?.is_file() {
            std::fs::remove_file(entry.path())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    // A write that fails (here the rename, onto a folder; on a full disk the write itself)
    // leaves no partial file behind, and a killed run's leftovers are found and removed.
    #[test]
    fn failed_and_killed_writes_leave_no_partial_file() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("frame.vtu");
        std::fs::create_dir(&target).unwrap();
        assert!(write_atomic(&target, b"data").is_err());
        assert!(!dir.path().join(".frame.vtu.tmp").exists());
        std::fs::write(dir.path().join(".a_000003.vtu.tmp"), b"partial").unwrap();
        std::fs::write(dir.path().join("a_000002.vtu"), b"whole").unwrap();
        remove_partial_writes(dir.path()).unwrap();
        assert!(!dir.path().join(".a_000003.vtu.tmp").exists());
        assert!(dir.path().join("a_000002.vtu").exists());
    }
}
