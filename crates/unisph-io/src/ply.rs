//! Binary little-endian PLY: one `vertex` element with x, y, z and the chosen attributes
//! (a vector as three, velocity as vx, vy, vz).

use std::path::Path;

use unisph::field::FieldValues;

use crate::frame::{push_real, real_is_f64, Frame};
use crate::write_atomic;

pub fn encode_ply(frame: &Frame) -> Vec<u8> {
    let float = if real_is_f64() { "double" } else { "float" };
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment unisph frame, time {} s\nelement vertex {}\n",
        frame.time,
        frame.len()
    );
    for a in ["x", "y", "z"] {
        header += &format!("property {float} {a}\n");
    }
    for col in &frame.columns {
        match col.values {
            FieldValues::Vector(_) => {
                for c in ["x", "y", "z"] {
                    header += &format!("property {float} {}{c}\n", col.ply_prefix);
                }
            }
            FieldValues::Scalar(_) => header += &format!("property {float} {}\n", col.name),
            FieldValues::Integer(_) => header += &format!("property int {}\n", col.name),
        }
    }
    header += "end_header\n";
    let mut out = header.into_bytes();
    for i in 0..frame.len() {
        let p = frame.positions[i];
        push_real(&mut out, p.x);
        push_real(&mut out, p.y);
        push_real(&mut out, p.z);
        for col in &frame.columns {
            match &col.values {
                FieldValues::Vector(v) => {
                    push_real(&mut out, v[i].x);
                    push_real(&mut out, v[i].y);
                    push_real(&mut out, v[i].z);
                }
                FieldValues::Scalar(s) => push_real(&mut out, s[i]),
                FieldValues::Integer(s) => out.extend_from_slice(&s[i].to_le_bytes()),
            }
        }
    }
    out
}

/// Write a frame as a binary PLY file, atomically.
pub fn write_ply(path: &Path, frame: &Frame) -> std::io::Result<()> {
    write_atomic(path, &encode_ply(frame))
}
