//! A small scope timer: every stage of the step adds its wall time here, and `report` prints a
//! tree of where the time went. Stage names are paths: "pressure/density solve" is a child of
//! "pressure".

use std::time::{Duration, Instant};

#[derive(Default, Clone, Debug)]
pub struct Profile {
    stages: Vec<(&'static str, Duration, u64)>,
}

impl Profile {
    /// Run `f` and add its wall time to stage `name`.
    #[inline]
    pub fn time<R>(&mut self, name: &'static str, f: impl FnOnce() -> R) -> R {
        let start = Instant::now();
        let r = f();
        self.add(name, start.elapsed());
        r
    }

    pub fn add(&mut self, name: &'static str, d: Duration) {
        match self.stages.iter_mut().find(|s| s.0 == name) {
            Some(s) => {
                s.1 += d;
                s.2 += 1;
            }
            None => self.stages.push((name, d, 1)),
        }
    }

    /// Stages in first-seen order with total time and call count.
    pub fn stages(&self) -> &[(&'static str, Duration, u64)] {
        &self.stages
    }

    /// Time of a stage: its own if timed, else the sum of its children.
    pub fn stage_time(&self, path: &str) -> Duration {
        if let Some(s) = self.stages.iter().find(|s| s.0 == path) {
            return s.1;
        }
        let prefix = format!("{path}/");
        self.stages
            .iter()
            .filter(|s| s.0.starts_with(&prefix) && !s.0[prefix.len()..].contains('/'))
            .map(|s| s.1)
            .sum()
    }

    /// Total of the top-level stages.
    pub fn total(&self) -> Duration {
        self.nodes()
            .iter()
            .filter(|n| !n.contains('/'))
            .map(|n| self.stage_time(n))
            .sum()
    }

    /// Every node of the tree (timed stages and their ancestors), parents before children, in
    /// first-seen order.
    fn nodes(&self) -> Vec<String> {
        let mut nodes: Vec<String> = Vec::new();
        for (name, _, _) in &self.stages {
            let mut path = String::new();
            for part in name.split('/') {
                if !path.is_empty() {
                    path.push('/');
                }
                path.push_str(part);
                if !nodes.contains(&path) {
                    nodes.push(path.clone());
                }
            }
        }
        // Depth-first order: children right after their parent.
        let mut ordered = Vec::with_capacity(nodes.len());
        fn visit(parent: &str, nodes: &[String], out: &mut Vec<String>) {
            for n in nodes {
                let is_child = match parent {
                    "" => !n.contains('/'),
                    p => n
                        .strip_prefix(p)
                        .is_some_and(|r| r.starts_with('/') && !r[1..].contains('/')),
                };
                if is_child {
                    out.push(n.clone());
                    visit(n, nodes, out);
                }
            }
        }
        visit("", &nodes, &mut ordered);
        ordered
    }

    /// A tree of stages: total seconds, share of the step, mean per call.
    pub fn report(&self) -> String {
        let total = self.total().as_secs_f64().max(1e-12);
        let mut s =
            String::from("stage                          total [s]   share   per call [ms]\n");
        for node in self.nodes() {
            let depth = node.matches('/').count();
            let label = node.rsplit('/').next().unwrap_or(&node);
            let d = self.stage_time(&node).as_secs_f64();
            let calls = self
                .stages
                .iter()
                .find(|s| s.0 == node)
                .map(|s| s.2)
                .unwrap_or(0);
            let per_call = if calls > 0 {
                format!("{:>12.3}", 1e3 * d / calls as f64)
            } else {
                String::new()
            };
            let name = format!("{}{label}", "  ".repeat(depth + 1));
            s += &format!(
                "{name:<30} {d:>9.3}  {:>5.1} %  {per_call}\n",
                100.0 * d / total
            );
        }
        s += &format!("  {:<28} {total:>9.3}\n", "step (sum of stages)");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn children_sum_into_untimed_parents_and_print_below_them() {
        let mut p = Profile::default();
        p.add("search", Duration::from_millis(10));
        p.add("pressure/factors", Duration::from_millis(2));
        p.add("viscosity", Duration::from_millis(1));
        p.add("pressure/density solve", Duration::from_millis(5));
        p.add("pressure/density solve", Duration::from_millis(5));
        assert_eq!(p.stage_time("pressure"), Duration::from_millis(12));
        assert_eq!(p.total(), Duration::from_millis(23));
        let r = p.report();
        let lines: Vec<&str> = r.lines().collect();
        let pos = |s: &str| lines.iter().position(|l| l.trim_start().starts_with(s));
        // parent, then its children, then the next top-level stage
        assert!(pos("pressure").unwrap() < pos("factors").unwrap());
        assert!(pos("density solve").unwrap() < pos("viscosity").unwrap());
        assert!(
            lines[pos("density solve").unwrap()].ends_with("5.000"),
            "{r}"
        );
    }
}
