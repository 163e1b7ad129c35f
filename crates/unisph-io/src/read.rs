//! Reading back the VTU frames unisph writes (`vtu.rs`): positions, the time and every point
//! array, for `unisph render` and the like. Not a general VTK reader: a file in another layout is
//! refused with what was not found.

use std::io::{Error, ErrorKind};
use std::path::Path;

/// One point array of a frame, its components interleaved.
#[derive(Clone, Debug, PartialEq)]
pub struct PointArray {
    pub name: String,
    pub components: usize,
    pub values: Vec<f32>,
}

/// A frame as read back.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameData {
    /// Simulated time (s).
    pub time: f64,
    pub points: Vec<[f32; 3]>,
    pub arrays: Vec<PointArray>,
}

impl FrameData {
    pub fn array(&self, name: &str) -> Option<&PointArray> {
        self.arrays.iter().find(|a| a.name == name)
    }
}

fn bad(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::new(
        ErrorKind::InvalidData,
        format!("{}: not a unisph VTU frame: {what}", path.display()),
    )
}

/// The value of attribute `key` in the tag text `tag`.
fn attribute<'a>(tag: &'a str, key: &str) -> Option<&'a str> {
    let start = tag.find(&format!(" {key}=\""))? + key.len() + 3;
    let len = tag[start..].find('"')?;
    Some(&tag[start..start + len])
}

/// Read a VTU frame written by unisph.
pub fn read_vtu(path: &Path) -> std::io::Result<FrameData> {
    let text = std::fs::read_to_string(path)?;
    if !text.contains("<VTKFile type=\"UnstructuredGrid\"") {
        return Err(bad(path, "no UnstructuredGrid"));
    }
    let mut frame = FrameData::default();
    let mut points = None;
    let mut rest = text.as_str();
    while let Some(at) = rest.find("<DataArray ") {
        rest = &rest[at..];
        let close = rest.find('>').ok_or_else(|| bad(path, "an unclosed tag"))?;
        let tag = &rest[..close];
        let body_end = rest
            .find("</DataArray>")
            .ok_or_else(|| bad(path, "an unclosed DataArray"))?;
        let body = rest[close + 1..body_end].trim();
        rest = &rest[body_end..];
        let name = attribute(tag, "Name").unwrap_or_default();
        if name == "TimeValue" {
            frame.time = body
                .parse()
                .map_err(|_| bad(path, format!("a time of `{body}`")))?;
            continue;
        }
        if matches!(name, "connectivity" | "offsets" | "types") {
            continue;
        }
        if attribute(tag, "format") != Some("binary") {
            return Err(bad(path, format!("array `{name}` is not binary")));
        }
        let components: usize = attribute(tag, "NumberOfComponents")
            .and_then(|c| c.parse().ok())
            .unwrap_or(1);
        let bytes = base64_decode(body).ok_or_else(|| bad(path, format!("array `{name}`")))?;
        let values = decode(attribute(tag, "type").unwrap_or_default(), &bytes)
            .ok_or_else(|| bad(path, format!("array `{name}` of an unknown type or size")))?;
        if components == 0 || values.len() % components != 0 {
            return Err(bad(path, format!("array `{name}`")));
        }
        if name == "Points" {
            points = Some(values);
        } else {
            frame.arrays.push(PointArray {
                name: name.to_owned(),
                components,
                values,
            });
        }
    }
    let points = points.ok_or_else(|| bad(path, "no Points"))?;
    frame.points = points.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    let n = frame.points.len();
    if let Some(a) = frame
        .arrays
        .iter()
        .find(|a| a.values.len() != n * a.components)
    {
        return Err(bad(
            path,
            format!("array `{}` does not have {n} points", a.name),
        ));
    }
    Ok(frame)
}

/// The values of a binary block (a UInt64 byte count, then the data) as f32.
fn decode(ty: &str, block: &[u8]) -> Option<Vec<f32>> {
    let (head, data) = block.split_at_checked(8)?;
    let len = u64::from_le_bytes(head.try_into().ok()?) as usize;
    let data = data.get(..len)?;
    fn each<const N: usize>(data: &[u8], f: impl Fn([u8; N]) -> f32) -> Option<Vec<f32>> {
        data.len().is_multiple_of(N).then(|| {
            data.chunks_exact(N)
                .map(|c| f(c.try_into().unwrap_or([0; N])))
                .collect()
        })
    }
    match ty {
        "Float32" => each(data, f32::from_le_bytes),
        "Float64" => each(data, |b| f64::from_le_bytes(b) as f32),
        "Int32" => each(data, |b| i32::from_le_bytes(b) as f32),
        "Int64" => each(data, |b| i64::from_le_bytes(b) as f32),
        "UInt8" => each(data, |b: [u8; 1]| b[0] as f32),
        _ => None,
    }
}

/// Standard base64 with padding, as `vtu.rs` writes it.
fn base64_decode(text: &str) -> Option<Vec<u8>> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let bytes = text.as_bytes();
    if !bytes.len().is_multiple_of(4) {
        return None;
    }
    let mut out = Vec::with_capacity(bytes.len() / 4 * 3);
    for chunk in bytes.chunks_exact(4) {
        let pad = chunk.iter().rev().take_while(|&&c| c == b'=').count();
        let mut v = 0u32;
        for &c in &chunk[..4 - pad] {
            v = v << 6 | value(c)?;
        }
        v <<= 6 * pad as u32;
        let three = [(v >> 16) as u8, (v >> 8) as u8, v as u8];
        out.extend_from_slice(&three[..3 - pad.min(2)]);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_written_frame_reads_back() {
        use crate::{Column, Frame};
        use unisph::field::FieldValues;
        use unisph::Vec3;
        let frame = Frame {
            time: 0.125,
            positions: vec![Vec3::new(0.5, -1.0, 2.0), Vec3::new(1e-3, 7.0, -3.5)],
            columns: vec![
                Column {
                    name: "velocity",
                    ply_prefix: "v",
                    values: FieldValues::Vector(vec![Vec3::X, Vec3::new(0.0, -2.5, 1.0)]),
                },
                Column {
                    name: "material",
                    ply_prefix: "",
                    values: FieldValues::Integer(vec![3, 0]),
                },
            ],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.vtu");
        crate::write_vtu(&path, &frame).unwrap();
        let back = read_vtu(&path).unwrap();
        assert_eq!(back.time, 0.125);
        assert_eq!(back.points, vec![[0.5, -1.0, 2.0], [1e-3, 7.0, -3.5]]);
        let v = back.array("velocity").unwrap();
        assert_eq!(
            (v.components, v.values.clone()),
            (3, vec![1.0, 0.0, 0.0, 0.0, -2.5, 1.0])
        );
        assert_eq!(back.array("material").unwrap().values, vec![3.0, 0.0]);
        std::fs::write(&path, "<VTKFile type=\"PolyData\">").unwrap();
        let e = read_vtu(&path).unwrap_err().to_string();
        assert!(e.contains("not a unisph VTU frame"), "{e}");
    }

    #[test]
    fn base64_decodes_rfc4648_vectors() {
        for (plain, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64_decode(enc).unwrap(), plain.as_bytes(), "{enc}");
        }
        assert!(base64_decode("Zm9").is_none());
        assert!(base64_decode("Zm9*").is_none());
    }
}
