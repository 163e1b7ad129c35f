//! Adaptive time step from the stability limits of METHODS.md §3.

use crate::Real;

/// Limits on Δt (s) and the Courant number.
#[derive(Clone, Copy, Debug)]
pub struct TimeStepSettings {
    /// Courant number λ in Δt ≤ λ d / v_max (Ihmsen 2014; 0.4 is the usual choice).
    pub cfl: Real,
    /// Smallest step the run accepts; a smaller limit is reported as a collapse (s).
    pub min: Real,
    /// Largest step (s).
    pub max: Real,
    /// Largest first step (s).
    pub initial: Real,
    /// Largest ratio of a step's limit to the previous step's limit (≥ 1).
    pub growth: Real,
}

impl Default for TimeStepSettings {
    fn default() -> Self {
        Self {
            cfl: 0.4,
            min: 1e-7,
            max: 5e-3,
            initial: 1e-3,
            growth: 1.25,
        }
    }
}

/// One stability limit: its Δt and the reason it is there.
#[derive(Clone, Copy, Debug)]
pub struct Limit {
    pub dt: Real,
    pub reason: &'static str,
}

/// The tightest of the limits, clamped to `max`.
pub fn tightest(limits: &[Limit], max: Real) -> Limit {
    limits.iter().copied().fold(
        Limit {
            dt: max,
            reason: "maximum step",
        },
        |a, b| if b.dt < a.dt { b } else { a },
    )
}
