//! A small Wavefront OBJ reader: vertices and faces (polygons fan-triangulated); texture
//! coordinates, normals, groups and materials are accepted and ignored. Anything else is refused,
//! so a file that is not OBJ gets a clear message instead of an empty wall.

/// A triangle mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The lowest and highest corner of the vertices' bounding box (∞ and −∞ when empty).
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in &self.vertices {
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
        (lo, hi)
    }
}

/// Parse OBJ text. Errors name the 1-based line.
pub fn parse(text: &str) -> Result<TriMesh, String> {
    let mut mesh = TriMesh::default();
    for (n, line) in text.lines().enumerate() {
        let lineno = n + 1;
        let line = line.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        let Some(keyword) = words.next() else {
            continue;
        };
        match keyword {
            "v" => {
                let c: Vec<f64> = words
                    .take(3)
                    .map(|w| w.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| format!("line {lineno}: vertex coordinates must be numbers"))?;
                if c.len() != 3 || c.iter().any(|x| !x.is_finite()) {
                    return Err(format!(
                        "line {lineno}: a vertex needs three finite coordinates"
                    ));
                }
                mesh.vertices.push([c[0], c[1], c[2]]);
            }
            "f" => {
                let mut idx = Vec::new();
                for w in words {
                    let first = w.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        format!("line {lineno}: face index `{w}` is not an integer")
                    })?;
                    let nv = mesh.vertices.len() as i64;
                    let resolved = if i > 0 { i - 1 } else { nv + i };
                    if i == 0 || resolved < 0 || resolved >= nv {
                        return Err(format!(
                            "line {lineno}: face index {i} refers to no vertex ({nv} so far)"
                        ));
                    }
                    idx.push(resolved as u32);
                }
                if idx.len() < 3 {
                    return Err(format!(
                        "line {lineno}: a face needs at least three vertices"
                    ));
                }
                for k in 1..idx.len() - 1 {
                    mesh.triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            "vt" | "vn" | "vp" | "o" | "g" | "s" | "usemtl" | "mtllib" | "l" | "p" => {}
            other => {
                let shown: String = other.chars().take(20).collect();
                return Err(format!("line {lineno}: `{shown}` is not an OBJ statement"));
            }
        }
    }
    if mesh.triangles.is_empty() {
        return Err("the file holds no faces".into());
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quad_with_slashes_and_negative_indices() {
        let m = parse(
            "# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 -2//1 -1//1\n",
        )
        .unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn refuses_what_is_not_obj() {
        assert!(parse("ply\nformat ascii 1.0\n")
            .unwrap_err()
            .contains("line 1"));
        assert!(parse("v 0 0 0\nf 1 2 3\n")
            .unwrap_err()
            .contains("refers to no vertex"));
        assert!(parse("v 0 0 0\n").unwrap_err().contains("no faces"));
        assert!(parse("v 0 x 0\n").unwrap_err().contains("numbers"));
    }
}
