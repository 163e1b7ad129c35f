//! A ParaView `.pvd` collection listing every VTU frame with its time; rewritten atomically after
//! each frame so it always opens.

use std::path::{Path, PathBuf};

use crate::write_atomic;

pub struct PvdSeries {
    path: PathBuf,
    entries: Vec<(f64, String)>,
}

impl PvdSeries {
    /// A series at `path`; frame files are given relative to its folder.
    pub fn new(path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
            entries: Vec::new(),
        }
    }

    /// A series that goes on from `entries` (a resumed run), written at once.
    pub fn resumed(path: &Path, entries: Vec<(f64, String)>) -> std::io::Result<Self> {
        let s = Self {
            path: path.to_path_buf(),
            entries,
        };
        write_atomic(&s.path, s.encode().as_bytes())?;
        Ok(s)
    }

    /// (time, frame file) of every frame listed.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }

    pub fn push(&mut self, time: f64, relative_file: &str) -> std::io::Result<()> {
        self.entries.push((time, relative_file.to_string()));
        write_atomic(&self.path, self.encode().as_bytes())
    }

    fn encode(&self) -> String {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, f) in &self.entries {
            let f = attribute(f);
            s += &format!("    <DataSet timestep=\"{t}\" group=\"\" part=\"0\" file=\"{f}\"/>\n");
        }
        s += "  </Collection>\n</VTKFile>\n";
        s
    }
}

/// `text` as an XML attribute value: a scene named `R&D.json` wrote `file="vtu/R&D_000000.vtu"`,
/// which no XML reader accepts.
fn attribute(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_are_escaped() {
        let mut pvd = PvdSeries::new(Path::new("unused.pvd"));
        pvd.entries
            .push((0.5, "vtu/R&D <\"1\"> it's_000001.vtu".into()));
        let xml = pvd.encode();
        assert!(
            xml.contains(r#"file="vtu/R&amp;D &lt;&quot;1&quot;&gt; it&apos;s_000001.vtu""#),
            "{xml}"
        );
        // Every & left in the text opens an entity.
        for (i, _) in xml.match_indices('&') {
            let rest = &xml[i..];
            assert!(
                ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                    .iter()
                    .any(|e| rest.starts_with(e)),
                "{xml}"
            );
        }
    }
}
