//! unisph exports: binary VTU frames with a `.pvd` time series (ParaView) and binary PLY frames
//! (Blender, Houdini). Every file is written atomically: a temporary file in the same folder, then
//! a rename, so a reader never sees half a frame and a crash leaves earlier frames intact.

mod bodies;
mod frame;
mod ply;
mod pvd;
mod vtu;

pub use bodies::{body_csv_rows, BODY_CSV_HEADER};
pub use frame::{Column, Frame, UnknownField};
pub use ply::write_ply;
pub use pvd::PvdSeries;
pub use vtu::write_vtu;

use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` atomically (temporary sibling, flush, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
    }
    std::fs::rename(&tmp, path)
}
