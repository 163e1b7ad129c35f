//! What the CLI's test binaries share.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// Every file below `dir`, as paths relative to it, sorted.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("a readable output folder") {
            let p = e.expect("a readable entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).expect("below the folder").to_path_buf());
            }
        }
    }
    out.sort();
    out
}
