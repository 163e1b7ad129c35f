use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use unisph_io::{Frame, PvdSeries};
use unisph_scene::resume::Origin;
use unisph_scene::schema::Format;
use unisph_scene::Built;

use crate::{BAD_INPUT, SIM_FAILED};

pub struct Options {
    pub scene: PathBuf,
    pub output: Option<PathBuf>,
    pub overwrite: bool,
    pub stepping: Stepping,
}

/// `unisph resume`: the run's output folder, and what may change from the run.
pub struct ResumeOptions {
    pub output: PathBuf,
    pub stepping: Stepping,
}

/// How `run` and `resume` step and report.
#[derive(clap::Args)]
pub struct Stepping {
    /// End time in seconds [run: the scene's simulation.end_time; resume: the run's].
    #[arg(long)]
    pub end_time: Option<f64>,
    /// Worker threads [default: all cores]. Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the time spent in each stage of the step at the end.
    #[arg(long)]
    pub profile: bool,
    /// Write one CSV line per step (time, Δt, solver iterations and errors) to this file.
    #[arg(long, value_name = "FILE")]
    pub log_steps: Option<PathBuf>,
    /// Refuse a scene that would need more memory than this (bytes, or with K, M, G, T)
    /// [default: the memory available when it starts].
    #[arg(long, value_name = "SIZE", value_parser = parse_size)]
    pub max_memory: Option<u64>,
    /// Write a checkpoint to OUT/checkpoint.bin every T simulated seconds and at the end
    /// [resume: the run's]; Ctrl-C and SIGTERM write one whatever this says.
    #[arg(long, value_name = "T")]
    pub checkpoint_every: Option<f64>,
    /// Draw each frame as a PNG too (OUT/png/, as `unisph render` does, coloured by speed on
    /// the range seen so far), as it is written.
    #[arg(long)]
    pub preview: bool,
}

/// `--preview`: the images drawn as frames are written, with one camera for the run.
struct Preview {
    camera: unisph_io::render::Camera,
    lines: Vec<([f32; 3], [f32; 3])>,
    /// The speeds seen so far, the colour scale.
    range: Option<(f32, f32)>,
}

/// Size of the preview images.
const PREVIEW_SIZE: (u32, u32) = (960, 540);

impl Preview {
    fn new(built: &Built, scene: &str) -> Self {
        let world = &built.world;
        use unisph_io::render::{box_edges, framing_camera, points_of, to_f32};
        let lines: Vec<_> = unisph_scene::box_containers(scene)
            .into_iter()
            .flat_map(|(lo, hi)| box_edges(lo, hi))
            .collect();
        let radius = to_f32(world.settings.particle_radius);
        let (w, h) = PREVIEW_SIZE;
        let mut camera = framing_camera(
            &points_of(&world.particles.x),
            radius,
            &lines,
            w as f32 / h as f32,
        );
        if let Some(c) = built.config.camera {
            (camera.position, camera.target, camera.fov) = c;
        }
        Self {
            camera,
            lines,
            range: None,
        }
    }

    fn draw(&mut self, world: &unisph::World, path: &Path) -> std::io::Result<()> {
        use unisph_io::render::{render_world, world_coloring, Coloring};
        let mut coloring = world_coloring(world, Some("velocity"), None).unwrap_or(Coloring::Plain);
        if let Coloring::Values { min, max, .. } = &mut coloring {
            let (lo, hi) = self
                .range
                .map_or((*min, *max), |(l, h)| (l.min(*min), h.max(*max)));
            (*min, *max) = (lo, hi);
            self.range = Some((lo, hi));
        }
        let image = render_world(world, &coloring, &self.camera, PREVIEW_SIZE, &self.lines);
        unisph_io::write_atomic(path, &image.png())
    }
}

/// The walls' samples of a run, written once for its images.
pub const WALLS: &str = "walls.vtu";

/// The checkpoint file of an output folder.
pub const CHECKPOINT: &str = "checkpoint.bin";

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
fn load(scene: &Path, max_memory: Option<u64>) -> Result<(Built, Origin), ExitCode> {
    let file = scene.display().to_string();
    let origin = Origin::of_file(scene).map_err(|e| fail(BAD_INPUT, e))?;
    let built = origin
        .build(max_memory)
        .map_err(|e| fail(BAD_INPUT, e.in_file(&file)))?;
    within_memory(&built, &file, max_memory)?;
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
    Ok((built, origin))
}

/// Refuse a world whose estimate exceeds `max_memory` (default: what is available now).
fn within_memory(built: &Built, file: &str, max_memory: Option<u64>) -> Result<(), ExitCode> {
    let limit = max_memory.or_else(unisph_scene::available_memory);
    let estimate = built.world.estimated_memory() as u64;
    if let Some(limit) = limit.filter(|&l| estimate > l) {
        return Err(fail(
            BAD_INPUT,
            format!(
                "{file}: the run would need about {:.1} MiB, more than the {:.1} MiB {} (make the scene smaller or the particle_radius larger)",
                estimate as f64 / 1048576.0,
                limit as f64 / 1048576.0,
                if max_memory.is_some() { "limit given" } else { "available on this machine" }
            ),
        ));
    }
    Ok(())
}

pub fn check(scene: &Path, max_memory: Option<u64>) -> ExitCode {
    let built = match load(scene, max_memory) {
        Ok((b, _)) => b,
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
    /// frame, with the bytes written so far), appended and flushed at every frame.
    bodies_pvd: Option<PvdSeries>,
    bodies_csv: Option<(std::io::BufWriter<std::fs::File>, u64)>,
    preview: Option<Preview>,
    /// The `surface` format's reconstruction, and its series.
    surface: unisph_io::surface::SurfaceParams,
    surface_pvd: Option<PvdSeries>,
}

/// What a checkpoint keeps of a run beside its world: enough to go on writing the same files.
/// Times are kept as the bits of their f64 (serde_json reads some decimals one ulp off, and a
/// frame time one ulp off is another `.pvd`).
#[derive(Serialize, Deserialize)]
struct RunState {
    end_time: u64,
    /// The last frame written.
    frame: u64,
    checkpoint_every: Option<u64>,
    pvd: Vec<(u64, String)>,
    bodies_pvd: Vec<(u64, String)>,
    #[serde(default)]
    surface_pvd: Vec<(u64, String)>,
    bodies_csv_bytes: u64,
}

fn bits(entries: &[(f64, String)]) -> Vec<(u64, String)> {
    entries
        .iter()
        .map(|(t, f)| (t.to_bits(), f.clone()))
        .collect()
}

fn unbits(entries: &[(u64, String)]) -> Vec<(f64, String)> {
    entries
        .iter()
        .map(|(t, f)| (f64::from_bits(*t), f.clone()))
        .collect()
}

impl Writer {
    /// A writer that goes on from `state` (a resumed run) or starts new series.
    fn new(dir: &Path, built: &Built, state: Option<&RunState>) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let formats = built.config.formats.clone();
        for f in &formats {
            std::fs::create_dir_all(dir.join(Self::sub(*f)))?;
        }
        let name = built.config.name.clone();
        let series = |stem: String, entries: Option<&Vec<(u64, String)>>| {
            let path = dir.join(format!("{stem}.pvd"));
            match entries {
                Some(e) => PvdSeries::resumed(&path, unbits(e)),
                None => Ok(PvdSeries::new(&path)),
            }
        };
        let vtu = formats.contains(&Format::Vtu);
        let pvd = vtu
            .then(|| series(name.clone(), state.map(|s| &s.pvd)))
            .transpose()?;
        let surface_pvd = formats
            .contains(&Format::Surface)
            .then(|| series(format!("{name}_surface"), state.map(|s| &s.surface_pvd)))
            .transpose()?;
        let has_bodies = built.summary.rigid_bodies > 0;
        let bodies_pvd = (has_bodies && vtu)
            .then(|| series(format!("{name}_bodies"), state.map(|s| &s.bodies_pvd)))
            .transpose()?;
        let bodies_csv = if has_bodies {
            use std::io::{Seek, Write};
            let path = dir.join("bodies.csv");
            Some(match state {
                // The rows of the frames after the checkpoint go; the resumed run writes them
                // again.
                Some(s) => {
                    let mut f = std::fs::OpenOptions::new().write(true).open(&path)?;
                    f.set_len(s.bodies_csv_bytes)?;
                    f.seek(std::io::SeekFrom::End(0))?;
                    (std::io::BufWriter::new(f), s.bodies_csv_bytes)
                }
                None => {
                    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
                    f.write_all(unisph_io::BODY_CSV_HEADER.as_bytes())?;
                    f.flush()?;
                    (f, unisph_io::BODY_CSV_HEADER.len() as u64)
                }
            })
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
            preview: None,
            surface: surface_params(built.config.surface),
            surface_pvd,
        })
    }

    /// Draw each frame as it is written (`--preview`).
    fn with_preview(mut self, on: bool, built: &Built, scene: &str) -> std::io::Result<Self> {
        if on {
            std::fs::create_dir_all(self.dir.join("png"))?;
            self.preview = Some(Preview::new(built, scene));
        }
        Ok(self)
    }

    fn sub(f: Format) -> &'static str {
        match f {
            Format::Vtu => "vtu",
            Format::Ply => "ply",
            Format::Surface => "surface",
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
        // The fluid's surface (the `surface` format), solids left out.
        if let Some(pvd) = &mut self.surface_pvd {
            let fluid: Vec<unisph::Vec3> = (0..world.particles.len())
                .filter(|&i| !world.materials[world.particles.material[i] as usize].solid)
                .map(|i| world.particles.x[i])
                .collect();
            let radius = unisph_io::render::to_f32(world.settings.particle_radius);
            let points = unisph_io::render::points_of(&fluid);
            let mesh = unisph_io::surface::reconstruct(&points, radius, &self.surface)
                .map_err(std::io::Error::other)?;
            let stem = format!("{}_{index:06}", self.name);
            unisph_io::surface::write_frame(dir, &stem, &mesh, world.time, pvd)?;
        }
        if let Some(p) = &mut self.preview {
            p.draw(
                world,
                &dir.join(format!("png/{}_{index:06}.png", self.name)),
            )?;
        }
        if let Some((csv, bytes)) = &mut self.bodies_csv {
            use std::io::Write;
            let rows = unisph_io::body_csv_rows(world, index);
            csv.write_all(rows.as_bytes())?;
            csv.flush()?;
            *bytes += rows.len() as u64;
        }
        Ok(())
    }

    /// The run's state after frame `frame`.
    fn state(&self, frame: u64, end_time: f64, checkpoint_every: Option<f64>) -> RunState {
        let entries = |p: &Option<PvdSeries>| p.as_ref().map_or(Vec::new(), |p| bits(p.entries()));
        RunState {
            end_time: end_time.to_bits(),
            frame,
            checkpoint_every: checkpoint_every.map(f64::to_bits),
            pvd: entries(&self.pvd),
            bodies_pvd: entries(&self.bodies_pvd),
            surface_pvd: entries(&self.surface_pvd),
            bodies_csv_bytes: self.bodies_csv.as_ref().map_or(0, |c| c.1),
        }
    }
}

/// The scene's surface reconstruction (`output.surface`).
pub fn surface_params(s: [f32; 3]) -> unisph_io::surface::SurfaceParams {
    unisph_io::surface::SurfaceParams {
        smoothing_length: s[0],
        cube_size: s[1],
        iso_surface_threshold: s[2],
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
        if f == Format::Surface {
            continue;
        }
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
            // The fluid's surface: for the particles' series only (`Writer::write`).
            Format::Surface => {}
        }
    }
    Ok(())
}

/// What a run writes into its output folder, besides partial writes.
fn is_output(name: &str) -> bool {
    matches!(
        name,
        "scene.json" | "bodies.csv" | "vtu" | "ply" | "png" | "surface" | CHECKPOINT | WALLS
    ) || name.ends_with(".pvd")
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
    if let Some(n) = opts.stepping.threads {
        if let Err(e) = use_threads(n) {
            return fail(BAD_INPUT, e);
        }
    }
    // The whole run on a worker of the pool, so that no step waits for a hand-over to it
    // (`World::step`).
    rayon::scope(|_| run_on_pool(opts))
}

/// `--end-time`, checked against the smallest step: a run that cannot advance never ends.
fn end_time(t: f64, built: &Built) -> Result<f64, ExitCode> {
    let dt_min = built.world.settings.time_step.min;
    if t.is_finite() && t >= dt_min as f64 {
        Ok(t)
    } else {
        Err(fail(
            BAD_INPUT,
            format!("--end-time: expected at least one step of time_step.min = {dt_min:e} s, found {t:e} s"),
        ))
    }
}

/// `--checkpoint-every`, a positive number of simulated seconds.
fn checkpoint_every(t: Option<f64>) -> Result<Option<f64>, ExitCode> {
    match t {
        Some(t) if !(t.is_finite() && t > 0.0) => Err(fail(
            BAD_INPUT,
            format!("--checkpoint-every: expected a positive time in simulated seconds, found {t}"),
        )),
        t => Ok(t),
    }
}

fn run_on_pool(opts: &Options) -> ExitCode {
    let every = match checkpoint_every(opts.stepping.checkpoint_every) {
        Ok(t) => t,
        Err(code) => return code,
    };
    let (mut built, origin) = match load(&opts.scene, opts.stepping.max_memory) {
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
    if let Some(t) = opts.stepping.end_time {
        match end_time(t, &built) {
            Ok(t) => built.config.end_time = t,
            Err(code) => return code,
        }
    }
    let dir = opts
        .output
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&built.config.name));
    if let Err(e) = prepare_output(&dir, opts.overwrite) {
        return fail(BAD_INPUT, e);
    }
    let writer = Writer::new(&dir, &built, None)
        .and_then(|w| w.with_preview(opts.stepping.preview, &built, &origin.scene));
    let mut writer = match writer {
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
    if let Err(e) = writer.write(0, &built.world) {
        return fail(
            SIM_FAILED,
            format!("writing frame 0 to {}: {e}", dir.display()),
        );
    }
    // The walls, for the images of `render` (they do not move). The copy is dropped before the
    // run: it would hold 12 B per sample throughout.
    let walls = unisph_io::Frame {
        time: 0.0,
        positions: built.world.boundary.x[..built.world.boundary.moving_start()].to_vec(),
        columns: Vec::new(),
    };
    let written = unisph_io::write_vtu(&dir.join(WALLS), &walls);
    drop(walls);
    if let Err(e) = written {
        return fail(
            SIM_FAILED,
            format!("writing {}: {e}", dir.join(WALLS).display()),
        );
    }
    let log = match step_log(opts.stepping.log_steps.as_deref(), &built.world) {
        Ok(l) => l,
        Err(code) => return code,
    };
    drive(
        &mut built,
        Session {
            dir,
            origin,
            writer,
            frame: 0,
            checkpoint_every: every,
            final_checkpoint: every.is_some(),
            profile: opts.stepping.profile,
            log,
        },
    )
}

pub fn resume(opts: &ResumeOptions) -> ExitCode {
    if let Some(n) = opts.stepping.threads {
        if let Err(e) = use_threads(n) {
            return fail(BAD_INPUT, e);
        }
    }
    rayon::scope(|_| resume_on_pool(opts))
}

fn resume_on_pool(opts: &ResumeOptions) -> ExitCode {
    let dir = &opts.output;
    let path = dir.join(CHECKPOINT);
    let file = path.display().to_string();
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return fail(
                BAD_INPUT,
                format!(
                    "{}: no {CHECKPOINT} to resume from (a run writes one with --checkpoint-every T, at its end then, and when Ctrl-C or SIGTERM stops it)",
                    dir.display()
                ),
            )
        }
        Err(e) => return fail(BAD_INPUT, format!("{file}: {e}")),
    };
    let (mut built, origin, extra) =
        match unisph_scene::resume::load(&bytes, &file, opts.stepping.max_memory) {
            Ok(x) => x,
            Err(e) => return fail(BAD_INPUT, e),
        };
    if let Err(code) = within_memory(&built, &file, opts.stepping.max_memory) {
        return code;
    }
    let state: RunState = match serde_json::from_value(extra) {
        Ok(s) => s,
        Err(e) => {
            return fail(
                BAD_INPUT,
                format!("{file}: damaged checkpoint: its run state does not read: {e}"),
            )
        }
    };
    built.config.end_time = match opts.stepping.end_time.map(|t| end_time(t, &built)) {
        Some(Ok(t)) => t,
        Some(Err(code)) => return code,
        None => f64::from_bits(state.end_time),
    };
    let every = opts
        .stepping
        .checkpoint_every
        .or(state.checkpoint_every.map(f64::from_bits));
    let every = match checkpoint_every(every) {
        Ok(t) => t,
        Err(code) => return code,
    };
    // What the stopped run was writing when it stopped.
    for sub in [dir.to_path_buf(), dir.join("vtu"), dir.join("ply")] {
        if sub.is_dir() {
            if let Err(e) = unisph_io::remove_partial_writes(&sub) {
                return fail(BAD_INPUT, format!("{}: {e}", sub.display()));
            }
        }
    }
    let writer = Writer::new(dir, &built, Some(&state))
        .and_then(|w| w.with_preview(opts.stepping.preview, &built, &origin.scene));
    let writer = match writer {
        Ok(w) => w,
        Err(e) => {
            return fail(
                BAD_INPUT,
                format!("{}: cannot go on writing its frames: {e}", dir.display()),
            )
        }
    };
    let log = match step_log(opts.stepping.log_steps.as_deref(), &built.world) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let end = built.config.end_time;
    if built.world.time >= end - 1e-6 * end.max(1e-3) {
        println!(
            "{}: the run is at its end time already (t = {:.4} s); --end-time T goes further",
            dir.display(),
            built.world.time
        );
        return ExitCode::SUCCESS;
    }
    println!(
        "resuming {} at t = {:.4} s (step {}, frame {})",
        dir.display(),
        built.world.time,
        built.world.steps,
        state.frame
    );
    drive(
        &mut built,
        Session {
            dir: dir.clone(),
            origin,
            writer,
            frame: state.frame,
            checkpoint_every: every,
            // The folder's checkpoint stays that of its last state, not of a state the
            // frames are past.
            final_checkpoint: true,
            profile: opts.stepping.profile,
            log,
        },
    )
}

/// A run under way, started or resumed.
struct Session {
    dir: PathBuf,
    origin: Origin,
    writer: Writer,
    /// The last frame written.
    frame: u64,
    checkpoint_every: Option<f64>,
    /// Whether the end writes a checkpoint too.
    final_checkpoint: bool,
    profile: bool,
    log: Option<std::io::BufWriter<std::fs::File>>,
}

impl Session {
    /// Write the checkpoint of the run as it stands (atomically: the last one stays whole until
    /// the new one is).
    fn checkpoint(&self, built: &mut Built) -> Result<(), ExitCode> {
        let state = self
            .writer
            .state(self.frame, built.config.end_time, self.checkpoint_every);
        let extra = serde_json::to_value(state).unwrap_or_default();
        let bytes = unisph_scene::resume::save(&mut built.world, &self.origin, extra);
        let path = self.dir.join(CHECKPOINT);
        unisph_io::write_atomic(&path, &bytes).map_err(|e| {
            fail(
                SIM_FAILED,
                format!("writing the checkpoint {}: {e}", path.display()),
            )
        })
    }
}

/// Step to the end time, writing each frame as it is reached and the checkpoints; stop with a
/// checkpoint on Ctrl-C or SIGTERM.
fn drive(built: &mut Built, mut run: Session) -> ExitCode {
    crate::signals::install();
    let frames = frame_count(built);
    let end = built.config.end_time;
    let interval = 1.0 / built.config.frame_rate;
    let dir = run.dir.clone();
    let n = built.world.particles.len();
    // The next checkpoint time: the first multiple of the interval after now.
    let next_checkpoint = |t: f64, every: f64| ((t / every + 1e-9).floor() + 1.0) * every;
    let mut checkpoint_at = run
        .checkpoint_every
        .map(|e| next_checkpoint(built.world.time, e));
    let bar = ProgressBar::new(frames);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30.cyan/blue} frame {pos}/{len} {msg} [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(run.frame);
    let start = Instant::now();
    let first_step = built.world.steps;
    let mut last_report = (Instant::now(), first_step);
    let mut rate = 0.0;
    let mut stats = built.world.run_stats();
    // The run ends within a millionth of the end time (as the Python module lands on a time):
    // steps are f32, so the sum of the last ones can fall a rounding short of it, and a step of
    // that remainder (1e-12 s) made the density solve remove the fluid's compression in it:
    // 10⁵ m/s at `--end-time 0.0002`.
    let slack = 1e-6 * end.max(1e-3);
    while built.world.time < end - slack {
        let world = &mut built.world;
        let next = (((run.frame + 1) as f64) * interval).min(end);
        let max_dt = (next - world.time).max(0.0) as unisph::Real;
        if let Err(e) = world.step(max_dt) {
            bar.abandon();
            let code = fail(SIM_FAILED, e);
            eprintln!(
                "frames 0..={} in {} stay readable",
                run.frame,
                dir.display()
            );
            return code;
        }
        stats.add(&world.stats);
        if let Some(f) = &mut run.log {
            log_step(f, world);
        }
        if world.time >= next - 1e-6 * interval && run.frame < frames {
            run.frame += 1;
            if let Err(e) = run.writer.write(run.frame, world) {
                bar.abandon();
                return fail(
                    SIM_FAILED,
                    format!("writing frame {} to {}: {e}", run.frame, dir.display()),
                );
            }
            bar.set_position(run.frame);
        }
        let since = last_report.0.elapsed().as_secs_f64();
        if since > 0.5 {
            rate = (world.steps - last_report.1) as f64 / since;
            last_report = (Instant::now(), world.steps);
        }
        if world.steps.is_multiple_of(16) {
            bar.set_message(format!(
                "t = {:.4} s, {rate:.0} steps/s, dt {:.2e} s, {n} particles{}",
                world.time,
                world.last_dt,
                solver_status(&world.stats)
            ));
        }
        if let (Some(at), Some(every)) = (checkpoint_at, run.checkpoint_every) {
            if world.time >= at - 1e-6 * every {
                if let Err(code) = run.checkpoint(built) {
                    bar.abandon();
                    return code;
                }
                checkpoint_at = Some(next_checkpoint(built.world.time, every));
            }
        }
        if let Some((signal, code)) = crate::signals::requested() {
            bar.abandon();
            if let Err(code) = run.checkpoint(built) {
                return code;
            }
            eprintln!(
                "stopped by {signal} at t = {:.4} s (step {}, frame {}): the checkpoint is in {}; `unisph resume {}` goes on",
                built.world.time,
                built.world.steps,
                run.frame,
                dir.join(CHECKPOINT).display(),
                dir.display()
            );
            return ExitCode::from(code);
        }
    }
    bar.finish_and_clear();
    if run.final_checkpoint {
        if let Err(code) = run.checkpoint(built) {
            return code;
        }
    }
    let world = &built.world;
    let wall = start.elapsed().as_secs_f64();
    let steps = (world.steps - first_step).max(1);
    println!(
        "done: {} s simulated in {} steps, {} frames in {}",
        format_args!("{:.4}", world.time),
        world.steps,
        run.frame + 1,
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
    if run.profile {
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
    path: Option<&Path>,
    world: &unisph::World,
) -> Result<Option<std::io::BufWriter<std::fs::File>>, ExitCode> {
    use std::io::Write;
    let Some(path) = path else {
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
