use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use unisph_io::{Frame, PvdSeries};
use unisph_scene::schema::Format;
use unisph_scene::Built;

use crate::{BAD_INPUT, SIM_FAILED};

pub struct Options {
    pub scene: PathBuf,
    pub output: Option<PathBuf>,
    pub end_time: Option<f64>,
    pub threads: Option<usize>,
    pub profile: bool,
    pub log_steps: Option<PathBuf>,
    pub max_memory: Option<u64>,
    pub overwrite: bool,
}

/// A size in bytes: a number, optionally followed by K, M, G or T (powers of 1024; `KiB`, `GB`
/// and the like read the same).
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let scale: f64 = match unit
        .trim()
        .to_ascii_uppercase()
        .trim_end_matches('B')
        .trim_end_matches('I')
    {
        "" => 1.0,
        "K" => 1024.0,
        "M" => 1024.0 * 1024.0,
        "G" => 1024.0 * 1024.0 * 1024.0,
        "T" => 1024.0 * 1024.0 * 1024.0 * 1024.0,
        _ => {
            return Err(format!(
                "expected a size such as 8G, 512M or 1000000 (bytes), found `{text}`"
            ))
        }
    };
    match num.parse::<f64>() {
        Ok(v) if v > 0.0 && (v * scale) < u64::MAX as f64 => Ok((v * scale) as u64),
        _ => Err(format!(
            "expected a positive size such as 8G, 512M or 1000000 (bytes), found `{text}`"
        )),
    }
}

/// Use `n` worker threads for the whole process, at most `max_threads`.
pub fn use_threads(n: usize) -> Result<(), String> {
    use unisph::parallel::{cores, max_threads};
    if n == 0 || n > max_threads() {
        return Err(format!(
            "--threads: expected 1 to {} (four per core of the {} here), found {n}",
            max_threads(),
            cores()
        ));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .map_err(|e| format!("--threads: {e}"))
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

/// Load the scene, refusing it when its objects (counted before they are sampled) or, once
/// built, the run's estimate would need more than `max_memory` (default: what is available now).
fn load(scene: &Path, max_memory: Option<u64>) -> Result<Built, ExitCode> {
    let built = unisph_scene::load_within(scene, max_memory).map_err(|e| fail(BAD_INPUT, e))?;
    let limit = max_memory.or_else(unisph_scene::available_memory);
    let estimate = built.world.estimated_memory() as u64;
    if let Some(limit) = limit.filter(|&l| estimate > l) {
        return Err(fail(
            BAD_INPUT,
            format!(
                "{}: the run would need about {:.1} MiB, more than the {:.1} MiB {} (make the scene smaller or the particle_radius larger)",
                scene.display(),
                estimate as f64 / 1048576.0,
                limit as f64 / 1048576.0,
                if max_memory.is_some() { "limit given" } else { "available on this machine" }
            ),
        ));
    }
    // A first step below time_step.min: `check` said "ok" and then failed without a path, and
    // `run` failed at step 0 with exit 3.
    if let Err(e) = built.world.initial_time_step() {
        return Err(fail(
            BAD_INPUT,
            format!(
                "{}: simulation.time_step.min: {e}; a smaller time_step.min, or a gentler value of the parameter behind that limit, lets it run",
                scene.display()
            ),
        ));
    }
    Ok(built)
}

pub fn check(scene: &Path, max_memory: Option<u64>) -> ExitCode {
    let built = match load(scene, max_memory) {
        Ok(b) => b,
        Err(code) => return code,
    };
    let s = &built.summary;
    println!("scene {}: ok", scene.display());
    println!("  dynamic particles   {}", s.fluid_particles);
    for (name, n, m) in &s.materials {
        println!("    {name:<16}  {n} particles, mass {m:.6e} kg");
    }
    if s.left_out > 0 {
        println!(
            "    left out           {} (they would start compressed against a wall or other fluid, or inside a rigid body)",
            s.left_out
        );
    }
    if s.elastic_bodies > 0 {
        println!(
            "  elastic bodies      {} ({} particles clamped; {} kernel-gradient corrections regularised)",
            s.elastic_bodies, s.fixed_particles, s.regularised_corrections
        );
    }
    if s.rigid_bodies > 0 {
        println!(
            "  rigid bodies        {} ({} surface samples, in the pressure solve)",
            s.rigid_bodies, s.rigid_samples
        );
    }
    println!("  boundary particles  {}", s.boundary_particles);
    println!("  spacing d           {} m", s.spacing);
    println!("  support radius h    {} m", s.support_radius);
    let per = &built.world.settings.periodic;
    if per.any() {
        let axes: Vec<String> = (0..3)
            .filter(|&a| per.is_periodic(a))
            .map(|a| {
                let (lo, l) = (per.min(a), per.length(a));
                format!("{} [{lo}, {}] m", ["x", "y", "z"][a], lo + l)
            })
            .collect();
        println!("  periodic axes       {}", axes.join(", "));
    }
    println!("  pressure            {}", s.pressure);
    // The process itself before any scene: code, the runtime and the threads' stacks (a
    // 432-particle dam break peaks at 6.6 MiB).
    const PROCESS_BYTES: usize = 6 << 20;
    let mem = built.world.estimated_memory() + PROCESS_BYTES;
    println!(
        "  estimated memory    {:.1} MiB ({:.0} B per dynamic particle)",
        mem as f64 / 1048576.0,
        mem as f64 / s.fluid_particles as f64
    );
    if let Ok(dt) = built.world.initial_time_step() {
        println!("  initial time step   {dt:.3e} s");
    }
    println!(
        "  end time            {} s, {} frames at {} per second",
        built.config.end_time,
        frame_count(&built),
        built.config.frame_rate
    );
    ExitCode::SUCCESS
}

fn frame_count(b: &Built) -> u64 {
    (b.config.end_time * b.config.frame_rate + 1e-9).floor() as u64
}

/// Writes frames in the formats a scene asked for.
struct Writer {
    dir: PathBuf,
    name: String,
    formats: Vec<Format>,
    attributes: Vec<String>,
    pvd: Option<PvdSeries>,
    /// With rigid bodies: their samples' VTU series, and `bodies.csv` (one row per body and
    /// frame), appended and flushed at every frame.
    bodies_pvd: Option<PvdSeries>,
    bodies_csv: Option<std::io::BufWriter<std::fs::File>>,
}

impl Writer {
    fn new(dir: &Path, built: &Built) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let formats = built.config.formats.clone();
        for f in &formats {
            std::fs::create_dir_all(dir.join(Self::sub(*f)))?;
        }
        let name = built.config.name.clone();
        let pvd = formats
            .contains(&Format::Vtu)
            .then(|| PvdSeries::new(&dir.join(format!("{name}.pvd"))));
        let has_bodies = built.summary.rigid_bodies > 0;
        let bodies_pvd = (has_bodies && formats.contains(&Format::Vtu))
            .then(|| PvdSeries::new(&dir.join(format!("{name}_bodies.pvd"))));
        let bodies_csv = if has_bodies {
            use std::io::Write;
            let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join("bodies.csv"))?);
            f.write_all(unisph_io::BODY_CSV_HEADER.as_bytes())?;
            Some(f)
        } else {
            None
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            name,
            formats,
            attributes: built.config.attributes.clone(),
            pvd,
            bodies_pvd,
            bodies_csv,
        })
    }

    fn sub(f: Format) -> &'static str {
        match f {
            Format::Vtu => "vtu",
            Format::Ply => "ply",
        }
    }

    fn write(&mut self, index: u64, world: &unisph::World) -> std::io::Result<()> {
        let frame = Frame::from_world(world, &self.attributes)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let (dir, formats) = (&self.dir, &self.formats);
        write_series(dir, formats, &self.name, index, &frame, self.pvd.as_mut())?;
        if let Some(samples) = Frame::bodies(world) {
            let stem = format!("{}_bodies", self.name);
            write_series(
                dir,
                formats,
                &stem,
                index,
                &samples,
                self.bodies_pvd.as_mut(),
            )?;
        }
        if let Some(csv) = &mut self.bodies_csv {
            use std::io::Write;
            csv.write_all(unisph_io::body_csv_rows(world, index).as_bytes())?;
            csv.flush()?;
        }
        Ok(())
    }
}

/// Frame `index` of the series `stem` in every format, `<fmt>/<stem>_<index>.<fmt>`, listed in
/// `pvd` (the VTU series).
fn write_series(
    dir: &Path,
    formats: &[Format],
    stem: &str,
    index: u64,
    frame: &Frame,
    mut pvd: Option<&mut PvdSeries>,
) -> std::io::Result<()> {
    for &f in formats {
        let ext = Writer::sub(f);
        let rel = format!("{ext}/{stem}_{index:06}.{ext}");
        let path = dir.join(&rel);
        match f {
            Format::Vtu => {
                unisph_io::write_vtu(&path, frame)?;
                if let Some(pvd) = pvd.as_deref_mut() {
                    pvd.push(frame.time, &rel)?;
                }
            }
            Format::Ply => unisph_io::write_ply(&path, frame)?,
        }
    }
    Ok(())
}

/// What a run writes into its output folder, besides partial writes.
fn is_output(name: &str) -> bool {
    matches!(name, "scene.json" | "bodies.csv" | "vtu" | "ply") || name.ends_with(".pvd")
}

/// Make `dir` ready for a run: the hidden partial files of a killed or failed write go, and the
/// output of an earlier run is refused unless `overwrite`, which removes it (only what a run
/// writes). Re-running into a folder kept the old run's later frames, unlisted in the new .pvd.
fn prepare_output(dir: &Path, overwrite: bool) -> Result<(), String> {
    if !dir.is_dir() {
        return Ok(());
    }
    let io = |e: std::io::Error| format!("{}: {e}", dir.display());
    for sub in [dir.to_path_buf(), dir.join("vtu"), dir.join("ply")] {
        if sub.is_dir() {
            unisph_io::remove_partial_writes(&sub).map_err(io)?;
        }
    }
    let mut earlier: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok())
        .filter(|e| is_output(&e.file_name().to_string_lossy()))
        .map(|e| e.path())
        .collect();
    if earlier.is_empty() {
        return Ok(());
    }
    earlier.sort();
    if !overwrite {
        let names: Vec<String> = earlier
            .iter()
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        return Err(format!(
            "{}: holds the output of an earlier run ({}): pass --overwrite to replace it, or -o another folder",
            dir.display(),
            names.join(", ")
        ));
    }
    for p in earlier {
        if p.is_dir() {
            std::fs::remove_dir_all(&p)
        } else {
            std::fs::remove_file(&p)
        }
        .map_err(io)?;
    }
    Ok(())
}

/// Peak resident memory of this process (bytes), where the OS tells.
fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

pub fn run(opts: &Options) -> ExitCode {
    if let Some(n) = opts.threads {
        if let Err(e) = use_threads(n) {
            return fail(BAD_INPUT, e);
        }
    }
    // The whole run on a worker of the pool, so that no step waits for a hand-over to it
    // (`World::step`).
    rayon::scope(|_| run_on_pool(opts))
}

fn run_on_pool(opts: &Options) -> ExitCode {
    let mut built = match load(&opts.scene, opts.max_memory) {
        Ok(b) => b,
        Err(code) => return code,
    };
    if built.summary.left_out > 0 {
        println!(
            "note: {} fluid particles left out: they would start more than {} % compressed against a wall or other fluid",
            built.summary.left_out,
            100.0 * unisph_scene::START_OVERLAP
        );
    }
    if let Some(t) = opts.end_time {
        let dt_min = built.world.settings.time_step.min;
        if !(t.is_finite() && t >= dt_min as f64) {
            return fail(
                BAD_INPUT,
                format!("--end-time: expected at least one step of time_step.min = {dt_min:e} s, found {t:e} s"),
            );
        }
        built.config.end_time = t;
    }
    let dir = opts
        .output
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&built.config.name));
    if let Err(e) = prepare_output(&dir, opts.overwrite) {
        return fail(BAD_INPUT, e);
    }
    let mut writer = match Writer::new(&dir, &built) {
        Ok(w) => w,
        Err(e) => {
            return fail(
                BAD_INPUT,
                format!("{}: cannot create the output folder: {e}", dir.display()),
            )
        }
    };
    if let Err(e) = std::fs::copy(&opts.scene, dir.join("scene.json")) {
        return fail(
            BAD_INPUT,
            format!("{}: cannot copy the scene: {e}", dir.display()),
        );
    }
    let frames = frame_count(&built);
    let end = built.config.end_time;
    let interval = 1.0 / built.config.frame_rate;
    let world = &mut built.world;
    let n = world.particles.len();
    if let Err(e) = writer.write(0, world) {
        return fail(
            SIM_FAILED,
            format!("writing frame 0 to {}: {e}", dir.display()),
        );
    }
    let bar = ProgressBar::new(frames);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30.cyan/blue} frame {pos}/{len} {msg} [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let mut frame = 0u64;
    let mut last_report = (Instant::now(), 0u64);
    let mut rate = 0.0;
    let mut stats = world.run_stats();
    let mut log = match step_log(opts, world) {
        Ok(l) => l,
        Err(code) => return code,
    };
    // The run ends within a millionth of the end time (as the Python module lands on a time):
    // steps are f32, so the sum of the last ones can fall a rounding short of it, and a step of
    // that remainder (1e-12 s) made the density solve remove the fluid's compression in it:
    // 10⁵ m/s at `--end-time 0.0002`.
    let slack = 1e-6 * end.max(1e-3);
    while world.time < end - slack {
        let next = (((frame + 1) as f64) * interval).min(end);
        let max_dt = (next - world.time).max(0.0) as unisph::Real;
        if let Err(e) = world.step(max_dt) {
            bar.abandon();
            let code = fail(SIM_FAILED, e);
            eprintln!("frames 0..={frame} in {} stay readable", dir.display());
            return code;
        }
        stats.add(&world.stats);
        if let Some(f) = &mut log {
            log_step(f, world);
        }
        if world.time >= next - 1e-6 * interval && frame < frames {
            frame += 1;
            if let Err(e) = writer.write(frame, world) {
                bar.abandon();
                return fail(
                    SIM_FAILED,
                    format!("writing frame {frame} to {}: {e}", dir.display()),
                );
            }
            bar.set_position(frame);
        }
        let since = last_report.0.elapsed().as_secs_f64();
        if since > 0.5 {
            rate = (world.steps - last_report.1) as f64 / since;
            last_report = (Instant::now(), world.steps);
        }
        if world.steps % 16 == 0 {
            bar.set_message(format!(
                "t = {:.4} s, {rate:.0} steps/s, dt {:.2e} s, {n} particles{}",
                world.time,
                world.last_dt,
                solver_status(&world.stats)
            ));
        }
    }
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let steps = world.steps.max(1);
    println!(
        "done: {} s simulated in {} steps, {} frames in {}",
        format_args!("{:.4}", world.time),
        world.steps,
        frame + 1,
        dir.display()
    );
    println!(
        "  wall {wall:.2} s, {:.3} ms per step, {:.3} µs per particle-step, {n} particles",
        1e3 * wall / steps as f64,
        1e6 * wall / (steps as f64 * n.max(1) as f64)
    );
    if let Some(rss) = peak_rss() {
        println!(
            "  peak memory {:.1} MiB ({:.0} B per particle)",
            rss as f64 / 1048576.0,
            rss as f64 / n.max(1) as f64
        );
    }
    print!("{}", stats.summary());
    if opts.profile {
        print!("{}", world.profile.report());
    }
    ExitCode::SUCCESS
}

/// Iterations (and the density error) of the last step's solves, for the progress bar.
fn solver_status(s: &unisph::report::StepStats) -> String {
    use unisph::report::ErrorKind;
    let mut out = String::new();
    for (spec, r) in &s.solves {
        out += &format!(", {} {} it", spec.short, r.iterations);
        if spec.error == ErrorKind::Compression {
            out += &format!(", err {:.3} %", 100.0 * r.error);
        }
    }
    out
}

/// `--log-steps FILE`: one CSV line per step, a pair of columns per solve the world reports and
/// one per count.
fn step_log(
    opts: &Options,
    world: &unisph::World,
) -> Result<Option<std::io::BufWriter<std::fs::File>>, ExitCode> {
    use std::io::Write;
    let Some(path) = opts.log_steps.as_ref() else {
        return Ok(None);
    };
    let bad = |e: std::io::Error| fail(BAD_INPUT, format!("--log-steps {}: {e}", path.display()));
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(bad)?);
    let mut header = String::from("step,time,dt,limit,v_max");
    for r in world.reports() {
        header += &format!(",{}_iterations,{}", r.key, r.error_column());
    }
    for c in world.counts() {
        header += &format!(",{}", c.key);
    }
    writeln!(f, "{header}").map_err(bad)?;
    Ok(Some(f))
}

fn log_step(f: &mut std::io::BufWriter<std::fs::File>, w: &unisph::World) {
    use std::io::Write;
    let mut line = format!(
        "{},{:.6},{:.4e},{},{:.4e}",
        w.steps, w.time, w.last_dt, w.last_limit_reason, w.last_v_max
    );
    for r in w.reports() {
        let (i, e) = w
            .stats
            .solve(r.key)
            .map_or((0, 0.0), |s| (s.iterations, s.error));
        line += &format!(",{i},{e:.4e}");
    }
    for c in w.counts() {
        line += &format!(",{}", w.stats.counted(c.key));
    }
    let _ = writeln!(f, "{line}");
}
