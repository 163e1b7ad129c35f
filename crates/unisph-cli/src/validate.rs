//! `unisph validate NAME`: run a validation case of `validation/`, print measured against
//! reference, and write the curve as CSV and PNG.
//!
//! A case is a folder `validation/NAME/` with `scene.json` and `reference.csv` (two columns with
//! a header line). What is measured, and the tolerance, are defined here, one function per case.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use unisph::{Real, World};
use unisph_scene::schema;

use crate::{BAD_INPUT, SIM_FAILED};

pub struct Options {
    pub name: String,
    /// Folder that holds the cases.
    pub cases: PathBuf,
    pub method: Option<String>,
    pub particle_radius: Option<f64>,
    pub output: PathBuf,
    pub threads: Option<usize>,
}

/// Points of a curve: (x, y).
type Curve = Vec<(f64, f64)>;
/// Runs the case's world and measures its curve at the reference's x values.
type Measure = fn(&mut World, &[(f64, f64)]) -> Result<Curve, String>;

/// One validation case.
struct Case {
    name: &'static str,
    what: &'static str,
    x_label: &'static str,
    y_label: &'static str,
    /// Largest accepted relative deviation from the reference.
    tolerance: f64,
    measure: Measure,
}

const CASES: [Case; 2] = [
    Case {
        name: "dam_break",
        what: "surge front of a collapsing column (width a, height 2a) against Martin & Moyce 1952, T ≤ 3",
        x_label: "T = t sqrt(2g/a)",
        y_label: "Z = z/a",
        tolerance: 0.10,
        measure: surge_front,
    },
    Case {
        name: "hydrostatic",
        what: "pressure of a water column at rest, p / rho0 g (H - y) per layer below the top two",
        x_label: "layer from the top",
        y_label: "p / rho0 g (H - y)",
        tolerance: 0.02,
        measure: hydrostatic,
    },
];

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

pub fn list() -> String {
    CASES
        .iter()
        .map(|c| format!("  {:<14} {}\n", c.name, c.what))
        .collect()
}

pub fn validate(opts: &Options) -> ExitCode {
    let Some(case) = CASES.iter().find(|c| c.name == opts.name) else {
        return fail(
            BAD_INPUT,
            format!(
                "unknown validation case `{}`; the cases are:\n{}",
                opts.name,
                list()
            ),
        );
    };
    if let Some(n) = opts.threads {
        if let Err(e) = crate::run::use_threads(n) {
            return fail(BAD_INPUT, e);
        }
    }
    let dir = opts.cases.join(case.name);
    let scene_path = dir.join("scene.json");
    let reference = match read_reference(&dir.join("reference.csv")) {
        Ok(r) => r,
        Err(e) => return fail(BAD_INPUT, e),
    };
    let mut world = match build(&scene_path, opts) {
        Ok(w) => w,
        Err(e) => return fail(BAD_INPUT, e),
    };
    println!(
        "validate {}: {} ({} particles, {})",
        case.name,
        case.what,
        world.particles.len(),
        scene_path.display()
    );
    let measured = match (case.measure)(&mut world, &reference) {
        Ok(m) => m,
        Err(e) => return fail(SIM_FAILED, e),
    };
    println!(
        "  {:>10}  {:>10}  {:>10}  {:>8}",
        "x", "reference", "measured", "error"
    );
    let mut worst: f64 = 0.0;
    for (&(x, r), &(_, m)) in reference.iter().zip(&measured) {
        let err = (m - r) / r;
        worst = worst.max(err.abs());
        println!("  {x:>10.3}  {r:>10.4}  {m:>10.4}  {:>+7.2} %", 100.0 * err);
    }
    let pass = worst <= case.tolerance;
    println!(
        "  worst deviation {:.2} % (tolerance {:.0} %): {}",
        100.0 * worst,
        100.0 * case.tolerance,
        if pass { "pass" } else { "FAIL" }
    );
    if let Err(e) = std::fs::create_dir_all(&opts.output) {
        return fail(BAD_INPUT, format!("{}: {e}", opts.output.display()));
    }
    let csv = opts.output.join(format!("{}.csv", case.name));
    let mut text = String::from("x,reference,measured\n");
    for (&(x, r), &(_, m)) in reference.iter().zip(&measured) {
        text += &format!("{x},{r},{m}\n");
    }
    if let Err(e) = unisph_io::write_atomic(&csv, text.as_bytes()) {
        return fail(SIM_FAILED, format!("{}: {e}", csv.display()));
    }
    let png = opts.output.join(format!("{}.png", case.name));
    match plot(&png, case, &reference, &measured) {
        Ok(()) => println!("  wrote {} and {}", csv.display(), png.display()),
        Err(e) => println!("  wrote {}; no plot: {e}", csv.display()),
    }
    if pass {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// The case's scene, with the method and radius the options ask for.
fn build(path: &Path, opts: &Options) -> Result<World, String> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{file}: {e}"))?;
    let mut value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{file}: {e}"))?;
    if let Some(m) = &opts.method {
        value["simulation"]["pressure"]["method"] = serde_json::Value::String(m.clone());
    }
    if let Some(r) = opts.particle_radius {
        value["simulation"]["particle_radius"] = serde_json::json!(r);
    }
    let scene = schema::parse(&value.to_string()).map_err(|e| e.in_file(&file).to_string())?;
    let dir = path.parent().unwrap_or(Path::new("."));
    unisph_scene::build(&scene, dir, "validate")
        .map(|b| b.world)
        .map_err(|e| e.in_file(&file).to_string())
}

fn read_reference(path: &Path) -> Result<Vec<(f64, f64)>, String> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{file}: {e}"))?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<Result<f64, _>> = line.split(',').map(|c| c.trim().parse::<f64>()).collect();
        match cols.as_slice() {
            [Ok(x), Ok(y)] => out.push((*x, *y)),
            _ => {
                return Err(format!(
                    "{file}: line {}: expected two numbers separated by a comma, found `{line}`",
                    n + 1
                ))
            }
        }
    }
    if out.is_empty() {
        return Err(format!("{file}: no data lines"));
    }
    Ok(out)
}

fn run_until(world: &mut World, t_end: f64) -> Result<(), String> {
    while world.time < t_end - 1e-9 {
        world
            .step((t_end - world.time) as Real)
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The column's width a and height: the extent of the fluid along x and y at the start.
fn extent(world: &World, axis: usize) -> f64 {
    let (lo, hi) = world
        .particles
        .x
        .iter()
        .fold((Real::MAX, Real::MIN), |(lo, hi), x| {
            (lo.min(x[axis]), hi.max(x[axis]))
        });
    (hi - lo) as f64 + world.spacing() as f64
}

/// Front position Z = x_max/a at each reference T; the column stands at x = 0 against the wall.
fn surge_front(world: &mut World, reference: &[(f64, f64)]) -> Result<Curve, String> {
    let a = extent(world, 0);
    let g = world.settings.gravity.length() as f64;
    let mut out = Vec::with_capacity(reference.len());
    for &(tt, _) in reference {
        run_until(world, tt / (2.0 * g / a).sqrt())?;
        let front = world.particles.x.iter().map(|x| x.x).fold(0.0, Real::max) as f64;
        out.push((tt, front / a));
    }
    Ok(out)
}

/// Settle 2 s, then p / ρ₀ g (H − y) averaged per layer over 5 snapshots in 0.25 s, the depth
/// counted by the fluid above each particle (as in tests/implicit.rs); particles within two
/// layers of the side walls left out. Reference rows are the layers (from the top) to report.
fn hydrostatic(world: &mut World, reference: &[(f64, f64)]) -> Result<Curve, String> {
    let d = world.spacing() as f64;
    let (wx, wz) = (extent(world, 0), extent(world, 2));
    let (x0, z0) = world
        .particles
        .x
        .iter()
        .fold((Real::MAX, Real::MAX), |(a, b), x| (a.min(x.x), b.min(x.z)));
    let (cx, cz) = (
        x0 as f64 - 0.5 * d + 0.5 * wx,
        z0 as f64 - 0.5 * d + 0.5 * wz,
    );
    let per_layer = ((wx / d).round() * (wz / d).round()) as usize;
    let g = world.settings.gravity.length() as f64;
    let n = world.particles.len();
    let layers = n / per_layer.max(1);
    let (mut ratio, mut count) = (vec![0.0; layers], vec![0usize; layers]);
    run_until(world, 2.0)?;
    for s in 0..5 {
        run_until(world, 2.0 + 0.05 * (s + 1) as f64)?;
        let p = &world.particles;
        let mut by_height: Vec<usize> = (0..n).collect();
        by_height.sort_by(|&a, &b| p.x[b].y.total_cmp(&p.x[a].y));
        for (rank, &i) in by_height.iter().enumerate() {
            let x = p.x[i];
            let inner = |c: f64, w: f64, v: Real| (v as f64 - c).abs() < 0.5 * w - 2.0 * d;
            if inner(cx, wx, x.x) && inner(cz, wz, x.z) && rank / per_layer < layers {
                let expected = g * p.mass[i] as f64 * (rank as f64 + 0.5) / (wx * wz);
                ratio[rank / per_layer] += p.pressure[i] as f64 / expected;
                count[rank / per_layer] += 1;
            }
        }
    }
    Ok(reference
        .iter()
        .map(|&(layer, _)| {
            let l = (layer as usize).min(layers.saturating_sub(1));
            (layer, ratio[l] / count[l].max(1) as f64)
        })
        .collect())
}

/// A TrueType font for the plot's text.
pub fn font() -> Option<&'static [u8]> {
    unisph_io::render::system_font()
}

fn plot(
    path: &Path,
    case: &Case,
    reference: &[(f64, f64)],
    measured: &[(f64, f64)],
) -> Result<(), String> {
    use plotters::prelude::*;
    let bytes = font().ok_or("no TrueType font found (set UNISPH_FONT to a .ttf file)")?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| "the font could not be read")?;
    let all = reference.iter().chain(measured);
    let (x0, x1, y0, y1) = all.fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    let (px, py) = (0.05 * (x1 - x0).max(1e-9), 0.1 * (y1 - y0).max(1e-9));
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("unisph validate {}", case.name), ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc(case.x_label)
        .y_desc(case.y_label)
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|x| e(&x))?;
    chart
        .draw_series(
            reference
                .iter()
                .map(|&(x, y)| Circle::new((x, y), 5, RED.filled())),
        )
        .map_err(|x| e(&x))?
        .label("reference")
        .legend(|(x, y)| Circle::new((x, y), 5, RED.filled()));
    chart
        .draw_series(LineSeries::new(
            measured.iter().copied(),
            BLUE.stroke_width(2),
        ))
        .map_err(|x| e(&x))?
        .label("unisph")
        .legend(|(x, y)| PathElement::new(vec![(x - 10, y), (x + 10, y)], BLUE.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
