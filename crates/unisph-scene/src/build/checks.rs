//! Value checks shared by the builders; each refusal names its JSON path.

use unisph::{Real, Vec3};

use crate::error::{join, SceneError};

/// `v` as a message shows it: plain in [1e-4, 1e6), else in scientific notation with four
/// significant digits (1e308 had 309 digits).
pub(crate) fn number(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        // Four significant digits, without trailing zeros: 2.147e9, 1e308.
        let s = format!("{v:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        format!("{mantissa}e{exponent}")
    } else {
        format!("{v}")
    }
}

pub(crate) fn positive(path: &str, v: f64) -> Result<f64, SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(SceneError::at(
            path,
            format!("expected a positive number, found {v}"),
        ))
    }
}

pub(crate) fn finite3(path: &str, v: [f64; 3]) -> Result<[f64; 3], SceneError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(v),
        Some(i) => Err(SceneError::at(
            format!("{path}[{i}]"),
            format!("expected a finite number, found {}", v[i]),
        )),
    }
}

pub(crate) fn ordered_box(path: &str, min: [f64; 3], max: [f64; 3]) -> Result<(), SceneError> {
    finite3(&join(path, "min"), min)?;
    finite3(&join(path, "max"), max)?;
    for a in 0..3 {
        if max[a] <= min[a] {
            return Err(SceneError::at(
                format!("{}[{a}]", join(path, "max")),
                format!(
                    "expected a value greater than min[{a}] = {}, found {}",
                    min[a], max[a]
                ),
            ));
        }
    }
    Ok(())
}

pub(crate) fn vec3(p: [f64; 3]) -> Vec3 {
    Vec3::new(p[0] as Real, p[1] as Real, p[2] as Real)
}

/// The axis most opposed to gravity ("up"); y when there is none.
pub(crate) fn up_axis(g: [f64; 3]) -> usize {
    if g.iter().all(|&x| x == 0.0) {
        return 1;
    }
    (0..3)
        .max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs()))
        .unwrap_or(1)
}

pub(crate) fn dedup<T: PartialEq + Clone>(v: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for x in v {
        if !out.contains(x) {
            out.push(x.clone());
        }
    }
    out
}
