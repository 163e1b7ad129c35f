//! Zero-energy-mode (hourglass) control of Ganzenmüller 2015, the stage of the elastic step that
//! follows the elastic force (METHODS.md §8.1, step 5).
//!
//! A kernel-corrected deformation gradient is blind to particle motions that leave every
//! neighbourhood's best-fit gradient unchanged (zig-zag patterns). For each rest pair the two
//! ends predict the pair's current vector with their own deformation gradient; the force
//! −α E V⁰_s Σ_j V⁰_j W(X_sj)/|X_sj|² (δ_s + δ_j) e, with δ the errors of the two predictions
//! along the current pair direction e, pulls the pair back to what its neighbourhood's gradient
//! says (Ganzenmüller writes a factor ½ in front; SPlisHSPlasH omits it, and so do we, so α values
//! are not portable between codes).
//!
//! An explicit method (Solenthaler 2007) adds the force ([`explicit_force`]). Peer 2018 adds it
//! to the right-hand side of its implicit step and, linearised with e and the deformation
//! gradients frozen, as a spring 2 α E V⁰_s V⁰_j W(X_sj)/|X_sj|² e eᵀ per pair to its matrix
//! ([`pair_error`], [`spring`], [`spring_block`], evaluated inside its own passes over the rest
//! pairs): explicit, it is stable only for Δt ≲ 1.5 d √(ρ₀/(α E)) (the cantilever at d = 2.5 cm,
//! E = 5 MPa, α = 0.1 reached 6.6 m/s within 20 steps of 5 ms, against 1 m/s without it);
//! implicit, it is unconditionally stable. (For smooth motion the true linearisation is nearly
//! zero; the spring then only adds damping of the order α times that of implicit Euler itself.)

use rayon::prelude::*;

use super::algebra::outer;
use super::rest_state::Solids;
use crate::parallel::CHUNK;
use crate::{Mat3, Real, Vec3, Vec3A};

/// The current direction e of a rest pair and the two ends' prediction error along it,
/// δ_s + δ_j = ((F_s + F_j) X_sj − 2 x_sj)·e (`now` = x_j − x_s, `rest` = X_j − X_s). A collapsed
/// pair has no direction (e = 0).
#[inline(always)]
pub(crate) fn pair_error(f_s: Mat3, f_j: Mat3, rest: Vec3, now: Vec3A) -> (Vec3A, Real) {
    let len = now.length();
    let e = if len > 1e-9 { now / len } else { Vec3A::ZERO };
    let delta = (Vec3A::from((f_s + f_j) * rest) - now * 2.0).dot(e);
    (e, delta)
}

/// The linearised spring of a pair of weight `c` on a velocity field: c e eᵀ (p_s − p_j).
#[inline(always)]
pub(crate) fn spring(e: Vec3A, c: Real, p_s: Vec3A, p_j: Vec3A) -> Vec3A {
    e * (c * e.dot(p_s - p_j))
}

/// The spring's contribution c e eᵀ to its solid's diagonal block.
#[inline(always)]
pub(crate) fn spring_block(e: Vec3, c: Real) -> Mat3 {
    outer(e, e) * c
}

/// Add the zero-energy-mode force of Ganzenmüller 2015 to `out` for the solids `range`:
/// −α E V⁰_s Σ_j V⁰_j W(X_sj)/|X_sj|² (δ_s + δ_j) e, with δ the error of each end's
/// deformation-gradient prediction of the pair along the current pair direction e.
pub(crate) fn explicit_force(
    solids: &Solids,
    x: &[Vec3],
    deformation: &[Mat3],
    stiffness: Real,
    range: std::ops::Range<usize>,
    out: &mut [Vec3],
) {
    if stiffness == 0.0 {
        return;
    }
    let off = range.start;
    out[range.clone()]
        .par_iter_mut()
        .with_min_len(CHUNK)
        .enumerate()
        .for_each(|(k, f)| {
            let s = off + k;
            let mut g = Vec3::ZERO;
            let pr = solids.pairs(s);
            for (&j, &w) in solids.neighbors.indices[pr.clone()]
                .iter()
                .zip(&solids.pair_weight[pr])
            {
                let j = j as usize;
                let rest = solids.rest_x[j] - solids.rest_x[s];
                let now = x[j] - x[s];
                let len = now.length();
                if len < 1e-9 {
                    continue;
                }
                let e = now / len;
                let delta =
                    (deformation[s] * rest - now).dot(e) + (deformation[j] * rest - now).dot(e);
                g += e * (w * delta);
            }
            *f -= g * (stiffness * solids.rest_volume[s]);
        });
}

/// Current pair directions e (zero where the pair has collapsed), if the springs are on.
#[cfg(test)]
pub(crate) fn pair_directions(
    solids: &Solids,
    x: &[Vec3],
    alpha_e: Real,
    range: std::ops::Range<usize>,
    out: &mut Vec<Vec3>,
) {
    out.resize(solids.neighbors.indices.len(), Vec3::ZERO);
    if alpha_e == 0.0 {
        return;
    }
    let (lo, hi) = (
        solids.pairs(range.start).start,
        solids.pairs(range.end - 1).end,
    );
    let nb = &solids.neighbors;
    let off = lo;
    out[lo..hi]
        .par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, chunk)| {
            // Pair k of the chunk belongs to the solid whose row holds it.
            let first = off + c * CHUNK;
            let mut s = nb.offsets.partition_point(|&o| o as usize <= first) - 1;
            for (k, e) in chunk.iter_mut().enumerate() {
                let pair = first + k;
                while nb.offsets[s + 1] as usize <= pair {
                    s += 1;
                }
                let d = x[nb.indices[pair] as usize] - x[s];
                let len = d.length();
                *e = if len > 1e-9 { d / len } else { Vec3::ZERO };
            }
        });
}
