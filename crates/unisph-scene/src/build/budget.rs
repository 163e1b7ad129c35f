//! The cost of a scene counted before anything is sampled: every object's particles and wall
//! samples from its extent and the spacing alone, so that a scene too large for the machine is
//! refused with the object that makes it so, instead of aborting on a failed allocation (a
//! particle radius of 1e-5 m in a 1 m box asked for 3·10¹⁵ bytes) or wrapping an integer (a box
//! container to 1e308 m became 27 samples).

use crate::error::SceneError;
use crate::obj::TriMesh;

use super::checks::number;

/// Bytes a dynamic particle holds during a run, and a wall sample: the peak resident memory of
/// the 240k-particle DFSPH dam break (`bench/scaling.sh`) is about 700 B per particle with its
/// 200k lattice samples, and `unisph check` prints the finer estimate once a scene is built.
const BYTES_PER_PARTICLE: f64 = 700.0;
const BYTES_PER_SAMPLE: f64 = 100.0;

/// Particle indices are 32-bit.
const MAX_PARTICLES: f64 = (u32::MAX / 2) as f64;

/// What the objects sampled so far will cost, against the memory limit.
#[derive(Debug, Clone)]
pub(crate) struct Budget {
    /// Bytes the scene may take, and where that limit comes from.
    limit: Option<(f64, &'static str)>,
    particles: f64,
    samples: f64,
    /// The costliest object so far: bytes and JSON path.
    largest: (f64, String),
    /// Particle spacing d (m): coordinates must stay within [`MAX_COORDINATE_SPACINGS`] d.
    spacing: f64,
}

/// Coordinates (m) are stored as f32: beyond this many particle spacings from the origin a
/// position's rounding exceeds 1 % of d.
pub(crate) const MAX_COORDINATE_SPACINGS: f64 = 1e5;

impl Default for Budget {
    fn default() -> Self {
        Self::new(None, 1.0)
    }
}

impl Budget {
    /// A budget of `limit` bytes, or of the memory the machine has available now when `None`,
    /// for objects sampled at spacing `spacing`.
    pub fn new(limit: Option<u64>, spacing: f64) -> Self {
        let limit = match limit {
            Some(b) => Some((b as f64, "limit given")),
            None => available_memory().map(|b| (b as f64, "available on this machine")),
        };
        Self {
            limit,
            particles: 0.0,
            samples: 0.0,
            largest: (0.0, String::new()),
            spacing,
        }
    }

    /// Count the object at `path`, which spans `bounds` (lowest and highest corner, m) and will
    /// add `particles` dynamic particles and `samples` wall samples, before it is sampled.
    /// Counts are f64: an extent of 1e308 m counts as ∞ and is refused, where an integer count
    /// overflowed.
    pub fn take(
        &mut self,
        path: &str,
        bounds: ([f64; 3], [f64; 3]),
        particles: f64,
        samples: f64,
    ) -> Result<(), SceneError> {
        let bytes = particles * BYTES_PER_PARTICLE + samples * BYTES_PER_SAMPLE;
        if bytes.is_nan() || bytes > self.largest.0 {
            self.largest = (bytes, path.to_string());
        }
        self.particles += particles;
        self.samples += samples;
        let total = self.particles * BYTES_PER_PARTICLE + self.samples * BYTES_PER_SAMPLE;
        let what = format!(
            "this object alone is {} particles and {} wall samples at this spacing",
            number(particles.round()),
            number(samples.round())
        );
        let count = self.particles + self.samples;
        if count.is_nan() || count > MAX_PARTICLES {
            return Err(SceneError::at(
                path,
                format!(
                    "{what}: the scene would hold more than {} particles, the most unisph indexes (make the object smaller or the particle_radius larger)",
                    number(MAX_PARTICLES)
                ),
            ));
        }
        if let Some((limit, source)) = self.limit {
            if total > limit {
                let largest = if self.largest.1 == path {
                    String::new()
                } else {
                    format!("; the largest object is {}", self.largest.1)
                };
                return Err(SceneError::at(
                    path,
                    format!(
                        "{what}: the scene would need about {} of memory, more than the {} {source}{largest}. Make the object smaller or the particle_radius larger",
                        bytes_text(total),
                        bytes_text(limit)
                    ),
                ));
            }
        }
        let reach = MAX_COORDINATE_SPACINGS * self.spacing;
        let far = bounds
            .0
            .iter()
            .chain(&bounds.1)
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        if far > reach {
            return Err(SceneError::at(
                path,
                format!(
                    "the object reaches {} m from the origin, beyond ±{} m (10⁵ particle spacings, where positions keep 1 % of d in single precision): move the scene nearer the origin",
                    number(far),
                    number(reach)
                ),
            ));
        }
        Ok(())
    }
}

/// `b` bytes as a person reads them.
fn bytes_text(b: f64) -> String {
    const UNITS: [(&str, f64); 4] = [
        ("TiB", 1099511627776.0),
        ("GiB", 1073741824.0),
        ("MiB", 1048576.0),
        ("KiB", 1024.0),
    ];
    for (unit, size) in UNITS {
        if b >= size {
            return format!("{} {unit}", number((b / size * 10.0).round() / 10.0));
        }
    }
    format!("{b:.0} B")
}

/// MemAvailable of /proc/meminfo, where the system has one.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Lattice points of spacing `d` in [min, max], as `sample::fill_box` places them.
pub(crate) fn box_points(min: [f64; 3], max: [f64; 3], d: f64) -> f64 {
    (0..3)
        .map(|a| ((max[a] - min[a]) / d + 1e-6).floor().max(0.0))
        .product()
}

/// Samples of a box container's walls `layers` deep, as `sample::box_container` places them
/// (an upper bound with an open top).
pub(crate) fn container_points(min: [f64; 3], max: [f64; 3], d: f64, layers: u32) -> f64 {
    let inner: Vec<f64> = (0..3)
        .map(|a| ((max[a] - min[a]) / d).round().max(1.0))
        .collect();
    let outer: f64 = inner.iter().map(|n| n + 2.0 * layers as f64).product();
    if !outer.is_finite() {
        return f64::INFINITY;
    }
    outer - inner.iter().product::<f64>()
}

/// Raw samples `sample::mesh_surface` places on `mesh` before thinning.
pub(crate) fn mesh_points(mesh: &TriMesh, d: f64) -> f64 {
    let len = |u: [f64; 3], v: [f64; 3]| (0..3).map(|k| (u[k] - v[k]).powi(2)).sum::<f64>().sqrt();
    mesh.triangles
        .iter()
        .map(|t| {
            let [p, q, r] = t.map(|i| mesh.vertices[i as usize]);
            let n = (len(p, q).max(len(q, r)).max(len(r, p)) / d)
                .ceil()
                .max(1.0);
            0.5 * (n + 1.0) * (n + 2.0)
        })
        .sum()
}

/// Lattice points of spacing `d` in the bounding box of `mesh` (what `sample::fill_mesh` tests).
pub(crate) fn mesh_box_points(mesh: &TriMesh, d: f64) -> f64 {
    let (lo, hi) = mesh.bounds();
    box_points(lo, hi, d)
}

/// Samples a surface of `area` m² takes at spacing `d`, with room for its edges.
pub(crate) fn surface_points(area: f64, d: f64) -> f64 {
    2.0 * area / (d * d) + 8.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample;

    #[test]
    fn counts_match_the_samplers() {
        let d = 0.1;
        let (lo, hi) = ([0.0; 3], [1.0, 0.55, 0.3]);
        assert_eq!(
            box_points(lo, hi, d),
            sample::fill_box(lo, hi, d).len() as f64
        );
        assert_eq!(
            container_points(lo, hi, d, 2),
            sample::box_container(lo, hi, d, d, 2, None).len() as f64
        );
        // The bound holds with an open top.
        assert!(
            container_points(lo, hi, d, 2)
                >= sample::box_container(lo, hi, d, d, 2, Some(1)).len() as f64
        );
    }

    #[test]
    fn a_scene_beyond_the_limit_is_refused_naming_the_object() {
        let mut b = Budget::new(Some(1 << 30), 0.01);
        let unit = ([0.0; 3], [1.0; 3]);
        b.take("objects[0]", unit, 1000.0, 0.0).unwrap();
        let e = b.take("objects[1]", unit, 1e7, 0.0).unwrap_err();
        assert_eq!(e.path, "objects[1]");
        assert!(e.message.contains("1e7 particles"), "{}", e.message);
        assert!(e.message.contains("about 6.5 GiB"), "{}", e.message);
        assert!(
            e.message.contains("more than the 1 GiB limit given"),
            "{}",
            e.message
        );
        // Infinite and NaN counts (an extent of 1e308 m) are refused, whatever the limit.
        for n in [f64::INFINITY, f64::NAN] {
            let e = Budget::new(None, 0.01)
                .take("objects[2]", unit, 0.0, n)
                .unwrap_err();
            assert!(
                e.message.contains("the most unisph indexes"),
                "{}",
                e.message
            );
        }
    }
}
