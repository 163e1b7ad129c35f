//! VTK XML unstructured grid, binary (base64 inline arrays with UInt64 size headers, the form every
//! VTK reader accepts), one vertex cell per particle so every reader shows the points.

use std::fmt::Write as _;
use std::path::Path;

use unisph::field::FieldValues;

use crate::frame::{push_real, real_is_f64, Frame};
use crate::write_atomic;

/// A binary data array: a UInt64 byte count, then the bytes, in base64.
fn array(xml: &mut String, ty: &str, name: &str, comps: usize, data: Vec<u8>) {
    let mut block = (data.len() as u64).to_le_bytes().to_vec();
    block.extend_from_slice(&data);
    let _ = writeln!(
        xml,
        "        <DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{comps}\" format=\"binary\">{}</DataArray>",
        base64(&block)
    );
}

/// Encode a frame as VTU bytes.
pub fn encode_vtu(frame: &Frame) -> Vec<u8> {
    let n = frame.len();
    let float = if real_is_f64() { "Float64" } else { "Float32" };
    let mut xml = String::new();
    let _ = write!(
        xml,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n    <FieldData>\n      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{}</DataArray>\n    </FieldData>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n      <PointData>\n",
        frame.time
    );
    for col in &frame.columns {
        let mut b = Vec::new();
        match &col.values {
            FieldValues::Vector(v) => {
                for p in v {
                    push_real(&mut b, p.x);
                    push_real(&mut b, p.y);
                    push_real(&mut b, p.z);
                }
                array(&mut xml, float, col.name, 3, b);
            }
            FieldValues::Scalar(s) => {
                s.iter().for_each(|&x| push_real(&mut b, x));
                array(&mut xml, float, col.name, 1, b);
            }
            FieldValues::Integer(s) => {
                s.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
                array(&mut xml, "Int32", col.name, 1, b);
            }
        }
    }
    xml += "      </PointData>\n      <Points>\n";
    let mut b = Vec::with_capacity(n * 3 * std::mem::size_of::<unisph::Real>());
    for p in &frame.positions {
        push_real(&mut b, p.x);
        push_real(&mut b, p.y);
        push_real(&mut b, p.z);
    }
    array(&mut xml, float, "Points", 3, b);
    xml += "      </Points>\n      <Cells>\n";
    let ints =
        |f: &dyn Fn(usize) -> i64| (0..n).flat_map(|i| f(i).to_le_bytes()).collect::<Vec<u8>>();
    array(&mut xml, "Int64", "connectivity", 1, ints(&|i| i as i64));
    array(&mut xml, "Int64", "offsets", 1, ints(&|i| i as i64 + 1));
    array(&mut xml, "UInt8", "types", 1, vec![1u8; n]);
    xml += "      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n";
    xml.into_bytes()
}

/// Encode a triangle mesh at `time` as VTU bytes (triangle cells), for ParaView.
pub fn encode_mesh_vtu(mesh: &crate::surface::Mesh, time: f64) -> Vec<u8> {
    let (n, m) = (mesh.vertices.len(), mesh.triangles.len());
    let mut xml = String::new();
    let _ = write!(
        xml,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n    <FieldData>\n      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{time}</DataArray>\n    </FieldData>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{m}\">\n      <Points>\n"
    );
    let points: Vec<u8> = mesh
        .vertices
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    array(&mut xml, "Float32", "Points", 3, points);
    xml += "      </Points>\n      <Cells>\n";
    let conn: Vec<u8> = mesh
        .triangles
        .iter()
        .flatten()
        .flat_map(|&i| (i as i64).to_le_bytes())
        .collect();
    array(&mut xml, "Int64", "connectivity", 1, conn);
    let offsets: Vec<u8> = (1..=m).flat_map(|k| (3 * k as i64).to_le_bytes()).collect();
    array(&mut xml, "Int64", "offsets", 1, offsets);
    array(&mut xml, "UInt8", "types", 1, vec![5u8; m]);
    xml += "      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n";
    xml.into_bytes()
}

/// Write a frame as a binary VTU file, atomically.
pub fn write_vtu(path: &Path, frame: &Frame) -> std::io::Result<()> {
    write_atomic(path, &encode_vtu(frame))
}

/// Standard base64 (RFC 4648) with padding.
pub fn base64(data: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let v = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ABC[(v >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (plain, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(super::base64(plain.as_bytes()), enc);
        }
    }
}
