//! What the solves of a step report, declared by the methods that run them.
//!
//! A method declares each solve it reports as a [`ReportSpec`] (a key, a label and what its error
//! measures) and each count as a [`CountSpec`]; the step collects them into [`StepStats`], a run
//! totals them in [`RunStats`]. The run summary, the step log, the progress bar and the Python
//! statistics are all generated from the specs, so a new method's reports reach them with no
//! edit outside its own file.

use crate::Real;

/// The outcome of one iterative solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    pub iterations: u32,
    /// The solve's error measure (see [`ErrorKind`]).
    pub error: Real,
    pub converged: bool,
}

impl SolveReport {
    /// Two solves reported under one key: the most iterations, the largest error, converged if
    /// both did.
    pub fn merge(self, other: SolveReport) -> SolveReport {
        SolveReport {
            iterations: self.iterations.max(other.iterations),
            error: self.error.max(other.error),
            converged: self.converged && other.converged,
        }
    }
}

/// What a solve's error measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// Mean compression as a fraction of the rest density (printed in %).
    Compression,
    /// Mean compression rate as a fraction of the rest density per second (printed in %/s).
    CompressionRate,
    /// Relative residual ‖r‖/‖b‖ of a CG solve.
    Residual,
}

/// A solve a method reports every step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReportSpec {
    /// Key in the step log (`{key}_iterations`, `{key}_error` or `{key}_residual`) and in
    /// Python's `stats`.
    pub key: &'static str,
    /// Name in the run summary ("density solve").
    pub label: &'static str,
    /// Name on the progress bar ("ρ", "viscous CG").
    pub short: &'static str,
    pub error: ErrorKind,
}

impl ReportSpec {
    /// The step log's column for the error.
    pub fn error_column(&self) -> String {
        match self.error {
            ErrorKind::Residual => format!("{}_residual", self.key),
            _ => format!("{}_error", self.key),
        }
    }
}

/// A count a method reports every step (pairs corrected, contacts).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CountSpec {
    /// Key in the step log and in Python's `stats`.
    pub key: &'static str,
    /// Name in the run summary ("contact guard").
    pub label: &'static str,
    /// What is counted, plural ("pairs of different bodies held apart").
    pub noun: &'static str,
}

/// What the solvers did in the last step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepStats {
    /// The solves, in the order they ran.
    pub solves: Vec<(&'static ReportSpec, SolveReport)>,
    pub counts: Vec<(&'static CountSpec, u32)>,
    /// Mean over particles of max(ρ/ρ₀ − 1, 0) of the densities the step started from: the
    /// compression the last step actually left (walls included), the same measure for any solver.
    pub compression: Real,
}

impl StepStats {
    /// Record a solve; a second one under the same key is merged into the first.
    pub fn add(&mut self, spec: &'static ReportSpec, r: SolveReport) {
        match self.solves.iter_mut().find(|(s, _)| s.key == spec.key) {
            Some((_, old)) => *old = old.merge(r),
            None => self.solves.push((spec, r)),
        }
    }

    /// Record a count (added to one under the same key).
    pub fn count(&mut self, spec: &'static CountSpec, n: u32) {
        match self.counts.iter_mut().find(|(s, _)| s.key == spec.key) {
            Some((_, old)) => *old += n,
            None => self.counts.push((spec, n)),
        }
    }

    /// The solve reported under `key` this step.
    pub fn solve(&self, key: &str) -> Option<SolveReport> {
        self.solves.iter().find(|(s, _)| s.key == key).map(|s| s.1)
    }

    /// The count reported under `key` this step (0 if none).
    pub fn counted(&self, key: &str) -> u32 {
        self.counts
            .iter()
            .find(|(s, _)| s.key == key)
            .map_or(0, |s| s.1)
    }
}

/// Totals of one solve over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveTally {
    pub solves: u64,
    pub iterations: u64,
    pub max_iterations: u32,
    /// Solves that stopped at their iteration limit above tolerance.
    pub unconverged: u64,
    pub error_sum: f64,
    pub max_error: Real,
}

impl SolveTally {
    pub fn add(&mut self, r: &SolveReport) {
        self.solves += 1;
        self.iterations += r.iterations as u64;
        self.max_iterations = self.max_iterations.max(r.iterations);
        self.unconverged += (!r.converged) as u64;
        self.error_sum += r.error as f64;
        self.max_error = self.max_error.max(r.error);
    }

    pub fn mean_iterations(&self) -> f64 {
        self.iterations as f64 / self.solves.max(1) as f64
    }

    pub fn mean_error(&self) -> f64 {
        self.error_sum / self.solves.max(1) as f64
    }
}

/// Solver totals over a run, for the summary at its end.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// Per solve, in the order first seen.
    pub solves: Vec<(&'static ReportSpec, SolveTally)>,
    /// Per count: the total and the steps in which it was non-zero.
    pub counts: Vec<(&'static CountSpec, u64, u64)>,
    pub steps: u64,
    pub compression_sum: f64,
    pub max_compression: Real,
}

impl RunStats {
    pub fn add(&mut self, s: &StepStats) {
        for &(spec, r) in &s.solves {
            match self.solves.iter_mut().find(|(k, _)| k.key == spec.key) {
                Some((_, t)) => t.add(&r),
                None => {
                    let mut t = SolveTally::default();
                    t.add(&r);
                    self.solves.push((spec, t));
                }
            }
        }
        for &(spec, n) in &s.counts {
            let i = match self.counts.iter().position(|(k, ..)| k.key == spec.key) {
                Some(i) => i,
                None => {
                    self.counts.push((spec, 0, 0));
                    self.counts.len() - 1
                }
            };
            self.counts[i].1 += u64::from(n);
            self.counts[i].2 += u64::from(n > 0);
        }
        self.steps += 1;
        self.compression_sum += s.compression as f64;
        self.max_compression = self.max_compression.max(s.compression);
    }

    /// The totals of the solve reported under `key`.
    pub fn tally(&self, key: &str) -> Option<&SolveTally> {
        self.solves.iter().find(|(s, _)| s.key == key).map(|s| &s.1)
    }

    /// Mean of the per-step realised compression.
    pub fn mean_compression(&self) -> f64 {
        self.compression_sum / self.steps.max(1) as f64
    }

    /// Lines for the end-of-run summary.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "  realised compression: mean {:.4} % (max {:.4} %) of ρ₀ over steps\n",
            100.0 * self.mean_compression(),
            100.0 * self.max_compression
        );
        for (spec, t) in &self.solves {
            let errors = match spec.error {
                ErrorKind::Compression => format!(
                    "mean error {:.4} % (max {:.4} %)",
                    100.0 * t.mean_error(),
                    100.0 * t.max_error
                ),
                ErrorKind::CompressionRate => format!(
                    "mean error {:.3} %/s (max {:.3} %/s)",
                    100.0 * t.mean_error(),
                    100.0 * t.max_error
                ),
                ErrorKind::Residual => format!(
                    "mean residual {:.2e} (max {:.2e})",
                    t.mean_error(),
                    t.max_error
                ),
            };
            s += &format!(
                "  {}: {:.1} iterations per step (max {}), {errors}, {} steps at the iteration limit\n",
                spec.label,
                t.mean_iterations(),
                t.max_iterations,
                t.unconverged
            );
        }
        for (spec, total, steps) in &self.counts {
            if *total > 0 {
                s += &format!(
                    "  {}: {total} {}, in {steps} of {} steps\n",
                    spec.label, spec.noun, self.steps
                );
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DENSITY: ReportSpec = ReportSpec {
        key: "density",
        label: "density solve",
        short: "ρ",
        error: ErrorKind::Compression,
    };
    const CG: ReportSpec = ReportSpec {
        key: "viscosity",
        label: "viscosity solve (CG)",
        short: "viscous CG",
        error: ErrorKind::Residual,
    };
    const PAIRS: CountSpec = CountSpec {
        key: "contacts",
        label: "contact guard",
        noun: "pairs held apart",
    };

    #[test]
    fn reports_under_one_key_merge_and_runs_total_them() {
        let r = |iterations, error, converged| SolveReport {
            iterations,
            error,
            converged,
        };
        let mut step = StepStats::default();
        step.add(&CG, r(5, 1e-4, true));
        step.add(&CG, r(3, 2e-4, false));
        step.add(&DENSITY, r(7, 1e-4, true));
        step.count(&PAIRS, 2);
        assert_eq!(step.solve("viscosity"), Some(r(5, 2e-4, false)));
        assert_eq!(step.counted("contacts"), 2);
        assert_eq!(step.solve("divergence"), None);
        let mut run = RunStats::default();
        run.add(&step);
        let mut quiet = StepStats::default();
        quiet.add(&DENSITY, r(3, 3e-4, true));
        quiet.count(&PAIRS, 0);
        run.add(&quiet);
        let d = run.tally("density").unwrap();
        assert_eq!((d.solves, d.iterations, d.max_iterations), (2, 10, 7));
        assert_eq!((run.counts[0].1, run.counts[0].2), (2, 1));
        let text = run.summary();
        assert!(
            text.contains("density solve: 5.0 iterations per step (max 7), mean error 0.0200 %")
        );
        assert!(text.contains(
            "viscosity solve (CG): 5.0 iterations per step (max 5), mean residual 2.00e-4"
        ));
        assert!(text.contains("1 steps at the iteration limit"));
        assert!(text.contains("contact guard: 2 pairs held apart, in 1 of 2 steps"));
        assert_eq!(CG.error_column(), "viscosity_residual");
        assert_eq!(DENSITY.error_column(), "density_error");
    }
}
