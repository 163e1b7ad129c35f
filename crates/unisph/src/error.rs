//! Errors the solver reports; none of them is a panic.

use crate::Real;

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SimError {
    /// A field became non-finite or ran away.
    #[error("simulation blew up at step {step}, t = {time:.6} s: particle {particle} has {field} = {value}")]
    BlowUp {
        step: u64,
        time: f64,
        particle: u32,
        field: &'static str,
        value: String,
    },
    /// A rigid body's state became non-finite or ran away.
    #[error("simulation blew up at step {step}, t = {time:.6} s: rigid body {body} has {field} = {value}")]
    BodyBlowUp {
        step: u64,
        time: f64,
        body: String,
        field: &'static str,
        value: String,
    },
    /// The stability limits asked for a step below the allowed minimum.
    #[error(
        "time step collapsed at step {step}, t = {time:.6} s: the stability limit asks for {dt:.3e} s, below the minimum {min:.3e} s ({reason})"
    )]
    TimeStepCollapse {
        step: u64,
        time: f64,
        dt: Real,
        min: Real,
        reason: &'static str,
    },
    /// The fluid is compressed beyond any use: its pressure cannot hold it (a speed of sound of
    /// 0.01 m/s under WCSPH ran to its end at 118 % mean compression).
    #[error(
        "the fluid is compressed beyond use at step {step}, t = {time:.6} s: mean compression {percent:.1} % of ρ₀, above the bound of {bound:.0} % (a speed of sound or stiffness too low for the scene)"
    )]
    Overcompressed {
        step: u64,
        time: f64,
        percent: Real,
        bound: Real,
    },
    /// The world as given cannot be simulated.
    #[error("invalid set-up: {0}")]
    InvalidSetup(String),
}
