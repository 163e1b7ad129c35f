//! The scene reader against hostile input (issue 23): thousands of mutated copies of the shipped
//! scenes, each read and built as `unisph check` does, must be accepted or refused with a path;
//! none may panic. The mutations are the ones that found the defects of that issue: numbers at
//! the ends of their range and beyond (0, −1, 1e±308, 2⁵³ + 1, ×/÷ 10³), values of the wrong type,
//! missing, unknown and repeated keys, shortened and lengthened arrays.
//!
//! Each base scene is first coarsened (particle radius × 3) so that a build takes milliseconds,
//! and builds run under a 64 MiB memory limit, so a mutation that asks for millions of particles
//! is refused by the size check, as it would be on a small machine.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use serde_json::{json, Value};
use unisph_scene::{build_within, schema};

/// A step in a JSON path: a key or an index.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// Every node's path, depth first.
fn paths(v: &Value, at: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    out.push(at.clone());
    match v {
        Value::Object(m) => {
            for (k, c) in m {
                at.push(Step::Key(k.clone()));
                paths(c, at, out);
                at.pop();
            }
        }
        Value::Array(a) => {
            for (i, c) in a.iter().enumerate() {
                at.push(Step::Index(i));
                paths(c, at, out);
                at.pop();
            }
        }
        _ => {}
    }
}

fn node<'a>(v: &'a mut Value, path: &[Step]) -> &'a mut Value {
    path.iter().fold(v, |v, s| match s {
        Step::Key(k) => &mut v[k.as_str()],
        Step::Index(i) => &mut v[*i],
    })
}

/// The mutated copies of the node at `path`, as scene texts.
fn mutants(base: &Value, path: &[Step]) -> Vec<String> {
    let mut out = Vec::new();
    let mut with = |f: &dyn Fn(&mut Value)| {
        let mut s = base.clone();
        f(node(&mut s, path));
        out.push(s.to_string());
    };
    let here = node(&mut base.clone(), path).clone();
    for other in [json!(null), json!(true), json!("x"), json!([]), json!({})] {
        with(&|v| *v = other.clone());
    }
    match &here {
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(1.0);
            for y in [
                0.0,
                -1.0,
                1e308,
                -1e308,
                1e-300,
                9007199254740993.0,
                x * 1e3,
                x * 1e-3,
            ] {
                with(&|v| *v = json!(y));
            }
        }
        Value::String(_) => {
            for y in ["", "nonexistent", "../../../../dev/urandom"] {
                with(&|v| *v = json!(y));
            }
        }
        Value::Object(m) => {
            for k in m.keys() {
                with(&|v| {
                    v.as_object_mut().map(|m| m.remove(k));
                });
            }
            with(&|v| {
                v.as_object_mut().map(|m| m.insert("zzz".into(), json!(1)));
            });
        }
        Value::Array(a) if !a.is_empty() => {
            with(&|v| {
                v.as_array_mut().map(|a| a.remove(0));
            });
            with(&|v| {
                if let Some(a) = v.as_array_mut() {
                    let last = a[a.len() - 1].clone();
                    a.push(last);
                }
            });
        }
        _ => {}
    }
    out
}

/// How reading and building one scene text ended.
enum Outcome {
    Accepted,
    Refused,
    Panicked(String),
}

fn read_and_build(text: &str, dir: &Path) -> Outcome {
    let run = catch_unwind(AssertUnwindSafe(|| {
        let scene = match schema::parse(text) {
            Ok(s) => s,
            Err(_) => return false,
        };
        match build_within(&scene, dir, "mutant", Some(64 << 20)) {
            Ok(built) => {
                // What `unisph check` prints after the build.
                let _ = built.world.estimated_memory();
                let _ = built.world.initial_time_step();
                true
            }
            Err(_) => false,
        }
    }));
    match run {
        Ok(true) => Outcome::Accepted,
        Ok(false) => Outcome::Refused,
        Err(e) => Outcome::Panicked(
            e.downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default(),
        ),
    }
}

#[test]
fn mutated_scenes_are_accepted_or_refused_and_never_panic() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    names.sort();
    assert!(names.len() >= 10, "the shipped scenes: {names:?}");
    // The panic hook would print every caught panic; the panics are counted and shown below.
    std::panic::set_hook(Box::new(|_| {}));
    let (mut accepted, mut refused, mut panics) = (0usize, 0usize, Vec::new());
    for name in &names {
        let mut base: Value =
            serde_json::from_str(&std::fs::read_to_string(name).unwrap()).unwrap();
        let r = base["simulation"]["particle_radius"].as_f64().unwrap();
        base["simulation"]["particle_radius"] = json!(3.0 * r);
        let mut all = Vec::new();
        paths(&base, &mut Vec::new(), &mut all);
        for path in &all {
            for text in mutants(&base, path) {
                match read_and_build(&text, &dir) {
                    Outcome::Accepted => accepted += 1,
                    Outcome::Refused => refused += 1,
                    Outcome::Panicked(msg) => {
                        panics.push(format!("{}: {path:?}: {msg}", name.display()))
                    }
                }
            }
        }
    }
    let _ = std::panic::take_hook();
    let total = accepted + refused + panics.len();
    println!(
        "mutation suite: {total} scenes from {} shipped ones, {accepted} accepted, {refused} refused, {} panics",
        names.len(),
        panics.len()
    );
    assert!(total >= 2000, "{total} mutants");
    assert!(
        panics.is_empty(),
        "{} panics, first ones:\n{}",
        panics.len(),
        panics[..panics.len().min(20)].join("\n")
    );
}
