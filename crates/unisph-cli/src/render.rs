//! `unisph render OUT`: a PNG per VTU frame of a run, particles as shaded spheres coloured by an
//! attribute, with a colour bar and the time (`unisph_io::render`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use unisph_io::render::{box_edges, coloring_of, render, Camera, Coloring, Decor};

use crate::BAD_INPUT;

pub struct Options {
    pub output: PathBuf,
    pub attribute: Option<String>,
    pub size: (u32, u32),
    pub camera_position: Option<[f32; 3]>,
    pub camera_target: Option<[f32; 3]>,
    pub fov: Option<f32>,
    pub threads: Option<usize>,
    /// Encode the frames into this video too.
    pub video: Option<PathBuf>,
    /// Particles even where the fluid's surface mesh is there.
    pub particles: bool,
}

/// Where the frames of `--video` go: ffmpeg's input, or an animated PNG written here.
enum Video {
    Ffmpeg {
        child: std::process::Child,
        path: PathBuf,
    },
    Apng {
        writer: png::Writer<std::io::BufWriter<std::fs::File>>,
        path: PathBuf,
    },
}

/// A program on the PATH.
fn on_path(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join(program))
            .find(|p| p.is_file())
    })
}

impl Video {
    /// An H.264 MP4 (any extension ffmpeg knows) through ffmpeg when it is on the PATH, else an
    /// animated PNG beside it, saying why.
    fn open(path: &Path, (w, h): (u32, u32), fps: f64, frames: u32) -> Result<Self, String> {
        if let Some(ffmpeg) = on_path("ffmpeg") {
            let child = std::process::Command::new(ffmpeg)
                .args([
                    "-y",
                    "-loglevel",
                    "error",
                    "-f",
                    "rawvideo",
                    "-pix_fmt",
                    "rgb24",
                ])
                .args([
                    "-s",
                    &format!("{w}x{h}"),
                    "-r",
                    &format!("{fps}"),
                    "-i",
                    "-",
                ])
                .args(["-c:v", "libx264", "-pix_fmt", "yuv420p"])
                // yuv420p wants even sizes.
                .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
                .arg(path)
                .stdin(std::process::Stdio::piped())
                .spawn()
                .map_err(|e| format!("--video: cannot start ffmpeg: {e}"))?;
            return Ok(Video::Ffmpeg {
                child,
                path: path.to_path_buf(),
            });
        }
        let apng = path.with_extension("png");
        eprintln!(
            "note: ffmpeg is not on the PATH, so no {}: writing an animated PNG, {}, instead",
            path.display(),
            apng.display()
        );
        let file = std::fs::File::create(&apng).map_err(|e| format!("{}: {e}", apng.display()))?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let delay = (1000.0 / fps).round().clamp(1.0, 65535.0) as u16;
        let writer = enc
            .set_animated(frames.max(1), 0)
            .and_then(|_| enc.set_frame_delay(delay, 1000))
            .and_then(|_| enc.write_header())
            .map_err(|e| format!("{}: {e}", apng.display()))?;
        Ok(Video::Apng { writer, path: apng })
    }

    fn push(&mut self, rgb: &[u8]) -> Result<(), String> {
        use std::io::Write;
        match self {
            Video::Ffmpeg { child, .. } => child
                .stdin
                .as_mut()
                .map_or(Ok(()), |s| s.write_all(rgb))
                .map_err(|e| format!("--video: ffmpeg stopped taking frames: {e}")),
            Video::Apng { writer, path } => writer
                .write_image_data(rgb)
                .map_err(|e| format!("{}: {e}", path.display())),
        }
    }

    /// Close the video; where it is.
    fn finish(self) -> Result<PathBuf, String> {
        match self {
            Video::Ffmpeg { mut child, path } => {
                drop(child.stdin.take());
                let status = child.wait().map_err(|e| format!("--video: ffmpeg: {e}"))?;
                if status.success() {
                    Ok(path)
                } else {
                    Err(format!(
                        "--video: ffmpeg failed ({status}) writing {}",
                        path.display()
                    ))
                }
            }
            Video::Apng { writer, path } => {
                writer
                    .finish()
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                Ok(path)
            }
        }
    }
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

/// `WxH` (or `W×H`): an image size in pixels, 16 to 8192 each way.
pub fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let parts: Vec<&str> = text.split(['x', 'X', '×']).collect();
    match parts[..] {
        [w, h] => match (w.trim().parse::<u32>(), h.trim().parse::<u32>()) {
            (Ok(w), Ok(h)) if (16..=8192).contains(&w) && (16..=8192).contains(&h) => Ok((w, h)),
            _ => Err(format!(
                "expected WxH with 16 to 8192 pixels each, such as 1280x720, found `{text}`"
            )),
        },
        _ => Err(format!("expected WxH, such as 1280x720, found `{text}`")),
    }
}

/// `x,y,z`: a point in metres.
pub fn parse_point(text: &str) -> Result<[f32; 3], String> {
    let v: Vec<Option<f32>> = text
        .split(',')
        .map(|s| s.trim().parse::<f32>().ok().filter(|x| x.is_finite()))
        .collect();
    match v[..] {
        [Some(x), Some(y), Some(z)] => Ok([x, y, z]),
        _ => Err(format!(
            "expected three numbers x,y,z in metres, found `{text}`"
        )),
    }
}

/// The VTU frames of a run's folder, in frame order (the rigid bodies' series left out).
pub fn frame_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("vtu"))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            name.ends_with(".vtu") && !name.starts_with('.') && !name.contains("_bodies_")
        })
        .collect();
    files.sort();
    Ok(files)
}

/// The particle radius of the run's scene (its copy in the output folder) and the edges of its
/// box containers.
#[allow(clippy::type_complexity)]
fn scene_of(dir: &Path) -> Result<(f32, Vec<([f32; 3], [f32; 3])>), String> {
    let path = dir.join("scene.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let radius = v
        .pointer("/simulation/particle_radius")
        .and_then(|r| r.as_f64())
        .filter(|r| *r > 0.0 && r.is_finite())
        .map(|r| r as f32)
        .ok_or_else(|| format!("{}: no simulation.particle_radius", path.display()))?;
    let lines = unisph_scene::box_containers(&text)
        .into_iter()
        .flat_map(|(lo, hi)| box_edges(lo, hi))
        .collect();
    Ok((radius, lines))
}

/// The frame rate of the run's scene (frames per simulated second), 30 where it does not say.
fn scene_frame_rate(dir: &Path) -> f64 {
    std::fs::read_to_string(dir.join("scene.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.pointer("/simulation/frame_rate").and_then(|r| r.as_f64()))
        .filter(|r| r.is_finite() && *r > 0.0)
        .unwrap_or(30.0)
        .clamp(1.0, 240.0)
}

/// Per particle of `frame`: whether it is of a fluid material (not an elastic solid), by the
/// scene's materials (sorted by name, as the `material` attribute numbers them); all fluid
/// without that attribute.
fn fluid_mask(frame: &unisph_io::FrameData, solid: &[bool]) -> Vec<bool> {
    match frame.array("material") {
        None => vec![true; frame.points.len()],
        Some(m) => m
            .values
            .iter()
            .map(|&k| !solid.get(k as usize).copied().unwrap_or(false))
            .collect(),
    }
}

/// Which of the scene's materials are solids, in the order of the `material` attribute.
fn solid_materials(scene: Option<&unisph_scene::Scene>) -> Vec<bool> {
    scene
        .map(|s| {
            s.materials
                .values()
                .map(|m| m.get("elasticity").is_some())
                .collect()
        })
        .unwrap_or_default()
}

/// `values` of the particles with `keep`.
fn pick<T>(values: Vec<T>, keep: &[bool]) -> Vec<T> {
    values
        .into_iter()
        .zip(keep)
        .filter(|(_, &k)| k)
        .map(|(x, _)| x)
        .collect()
}

/// `coloring` of the particles with `keep`.
fn kept(coloring: Coloring, keep: &[bool]) -> Coloring {
    match coloring {
        Coloring::Values {
            values,
            min,
            max,
            label,
        } => Coloring::Values {
            values: pick(values, keep),
            min,
            max,
            label,
        },
        Coloring::Categories(c) => Coloring::Categories(pick(c, keep)),
        Coloring::Plain => Coloring::Plain,
    }
}

/// What `render` and `mesh` read of a run's folder.
struct RunFolder {
    /// The VTU frames, in order.
    files: Vec<PathBuf>,
    radius: f32,
    /// The edges of its box walls.
    walls: Vec<([f32; 3], [f32; 3])>,
    /// The scene as copied there, if it parses.
    scene: Option<unisph_scene::Scene>,
    /// Which materials are solids (`solid_materials`).
    solid: Vec<bool>,
}

impl RunFolder {
    fn open(dir: &Path, command: &str) -> Result<Self, ExitCode> {
        let files = match frame_files(dir) {
            Ok(f) if !f.is_empty() => f,
            _ => {
                return Err(fail(
                    BAD_INPUT,
                    format!(
                        "{}: no VTU frames in {}/vtu ({command} reads the frames of a run whose output.formats has \"vtu\")",
                        dir.display(),
                        dir.display()
                    ),
                ))
            }
        };
        let (radius, walls) = scene_of(dir).map_err(|e| fail(BAD_INPUT, e))?;
        let scene = std::fs::read_to_string(dir.join("scene.json"))
            .ok()
            .and_then(|t| unisph_scene::schema::parse(&t).ok());
        let solid = solid_materials(scene.as_ref());
        Ok(Self {
            files,
            radius,
            walls,
            scene,
            solid,
        })
    }
}

pub fn render_frames(opts: &Options) -> ExitCode {
    if let Some(n) = opts.threads {
        if let Err(e) = crate::run::use_threads(n) {
            return fail(BAD_INPUT, e);
        }
    }
    let dir = &opts.output;
    let RunFolder {
        files,
        radius,
        walls,
        scene: _,
        solid,
    } = match RunFolder::open(dir, "render") {
        Ok(r) => r,
        Err(code) => return code,
    };
    // The walls' samples, which `run` writes once (WALLS).
    let wall_samples = match dir.join(crate::run::WALLS) {
        p if p.is_file() => match unisph_io::read_vtu(&p) {
            Ok(w) => w.points,
            Err(e) => return fail(BAD_INPUT, e),
        },
        _ => Vec::new(),
    };
    let read = |f: &Path| unisph_io::read_vtu(f).map_err(|e| fail(BAD_INPUT, e));
    // First pass: the bounds of every frame (one camera for the whole series) and the
    // attribute's range (one colour scale).
    let first = match read(&files[0]) {
        Ok(f) => f,
        Err(code) => return code,
    };
    let names: Vec<&str> = first.arrays.iter().map(|a| a.name.as_str()).collect();
    let attribute =
        match &opts.attribute {
            Some(a) if names.contains(&a.as_str()) => Some(a.clone()),
            Some(a) => {
                return fail(
                    BAD_INPUT,
                    format!(
                    "--attribute {a}: the frames of {} hold {} (output.attributes of the scene)",
                    dir.display(),
                    if names.is_empty() { "none".to_string() } else { names.join(", ") }
                ),
                )
            }
            None => ["velocity", "pressure", "density"]
                .iter()
                .find(|n| names.contains(n))
                .map(|n| n.to_string()),
        };
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let (mut vmin, mut vmax) = (f32::INFINITY, f32::NEG_INFINITY);
    for (k, f) in files.iter().enumerate() {
        let frame = if k == 0 {
            first.clone()
        } else {
            match read(f) {
                Ok(f) => f,
                Err(code) => return code,
            }
        };
        for p in &frame.points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a] - radius);
                hi[a] = hi[a].max(p[a] + radius);
            }
        }
        if let Some(a) = attribute.as_ref().and_then(|a| frame.array(a)) {
            if let Coloring::Values { min, max, .. } =
                coloring_of(&a.name, a.components, &a.values, None)
            {
                vmin = vmin.min(min);
                vmax = vmax.max(max);
            }
        }
    }
    for &(a, b) in &walls {
        for p in [a, b] {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if !lo[0].is_finite() {
        lo = [-1.0; 3];
        hi = [1.0; 3];
    }
    let (w, h) = opts.size;
    let mut camera = Camera::framing(lo, hi, w as f32 / h as f32);
    // The scene's camera (output.camera), then the command line's.
    let scene_camera = std::fs::read_to_string(dir.join("scene.json"))
        .ok()
        .and_then(|t| unisph_scene::schema::parse(&t).ok())
        .and_then(|s| s.output.camera);
    if let Some(c) = scene_camera {
        (camera.position, camera.target, camera.fov) = c.as_f32();
    }
    if let Some(p) = opts.camera_position {
        camera.position = p;
    }
    if let Some(t) = opts.camera_target {
        camera.target = t;
    }
    if let Some(fov) = opts.fov {
        camera.fov = fov;
    }
    let unit = |name: &str| {
        unisph::methods::fields()
            .iter()
            .find(|f| f.name == name)
            .map_or("", |f| f.unit)
    };
    let font = unisph_io::render::system_font();
    if font.is_none() {
        eprintln!(
            "note: no TrueType font found (set UNISPH_FONT to a .ttf file): images without text"
        );
    }
    let png = dir.join("png");
    if let Err(e) = std::fs::create_dir_all(&png) {
        return fail(
            BAD_INPUT,
            format!("{}: cannot write the images there: {e}", png.display()),
        );
    }
    let fps = scene_frame_rate(dir);
    if let Some(v) = &opts.video {
        let parent = v
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if !parent.is_dir() || v.is_dir() {
            return fail(
                BAD_INPUT,
                format!(
                    "--video {}: expected a file in an existing folder",
                    v.display()
                ),
            );
        }
    }
    let mut video = match &opts.video {
        Some(path) => match Video::open(path, (w, h), fps, files.len() as u32) {
            Ok(v) => Some(v),
            Err(e) => return fail(BAD_INPUT, e),
        },
        None => None,
    };
    let start = Instant::now();
    let mut drawing = 0.0;
    for f in &files {
        let frame = match read(f) {
            Ok(f) => f,
            Err(code) => return code,
        };
        let coloring = match attribute.as_deref().and_then(|a| frame.array(a)) {
            Some(a) => coloring_of(
                &a.name,
                a.components,
                &a.values,
                (vmin <= vmax).then_some((vmin, vmax)),
            ),
            None => Coloring::Plain,
        };
        let caption = format!("t = {:.3} s", frame.time);
        // The fluid's surface, where a mesh of this frame is there and not --particles.
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let obj = dir.join("surface").join(format!("{stem}.obj"));
        let mesh = if opts.particles || !obj.is_file() {
            None
        } else {
            match unisph_io::surface::read_obj(&obj) {
                Ok(m) => Some(m),
                Err(e) => return fail(BAD_INPUT, e),
            }
        };
        // The rigid bodies' samples of this frame, where the run has them.
        let bodies_file = stem
            .rsplit_once('_')
            .map(|(name, k)| f.with_file_name(format!("{name}_bodies_{k}.vtu")))
            .filter(|p| p.is_file());
        let bodies = match bodies_file.map(|p| unisph_io::read_vtu(&p)) {
            Some(Ok(b)) => b.points,
            Some(Err(e)) => return fail(BAD_INPUT, e),
            None => Vec::new(),
        };
        let t = Instant::now();
        let decor = Decor {
            lines: &walls,
            caption: Some(&caption),
            font,
            mesh: mesh.as_ref(),
            bodies: &bodies,
            walls: &wall_samples,
        };
        // Under a surface, the fluid's particles would show through it: only the solids'.
        let (points, coloring) = match &mesh {
            None => (frame.points.clone(), coloring),
            Some(_) => {
                let solid: Vec<bool> = fluid_mask(&frame, &solid).iter().map(|f| !f).collect();
                let points = pick(frame.points.clone(), &solid);
                // No particle left to colour: no colour bar either.
                let coloring = match points.is_empty() {
                    true => Coloring::Plain,
                    false => kept(coloring, &solid),
                };
                (points, coloring)
            }
        };
        let image = render(&points, radius, &coloring, &camera, (w, h), &decor);
        drawing += t.elapsed().as_secs_f64();
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let out = png.join(format!("{stem}.png"));
        if let Err(e) = unisph_io::write_atomic(&out, &image.png()) {
            return fail(
                BAD_INPUT,
                format!("{}: cannot write the image: {e}", out.display()),
            );
        }
        if let Some(v) = &mut video {
            if let Err(e) = v.push(&image.rgb) {
                return fail(crate::SIM_FAILED, e);
            }
        }
    }
    if let Some(v) = video {
        match v.finish() {
            Ok(path) => println!(
                "video {} ({} frames at {fps} per second)",
                path.display(),
                files.len()
            ),
            Err(e) => return fail(crate::SIM_FAILED, e),
        }
    }
    println!(
        "rendered {} frames to {} ({w}x{h}{}): {:.0} ms per frame drawn, {:.2} s in all",
        files.len(),
        png.display(),
        match &attribute {
            Some(a) if vmin <= vmax =>
                format!(", coloured by {a} over [{vmin}, {vmax}] {}", unit(a)),
            Some(a) => format!(", coloured by {a}"),
            None => String::new(),
        },
        1e3 * drawing / files.len() as f64,
        start.elapsed().as_secs_f64()
    );
    ExitCode::SUCCESS
}

/// `unisph mesh OUT`: the fluid's surface of every VTU frame, as OBJ meshes in OUT/surface/.
pub struct MeshOptions {
    pub output: PathBuf,
    pub smoothing_length: Option<f32>,
    pub cube_size: Option<f32>,
    pub iso_surface_threshold: Option<f32>,
    pub threads: Option<usize>,
}

pub fn mesh_frames(opts: &MeshOptions) -> ExitCode {
    if let Some(n) = opts.threads {
        if let Err(e) = crate::run::use_threads(n) {
            return fail(BAD_INPUT, e);
        }
    }
    let dir = &opts.output;
    let RunFolder {
        files,
        radius,
        scene,
        solid,
        ..
    } = match RunFolder::open(dir, "mesh") {
        Ok(r) => r,
        Err(code) => return code,
    };
    let spec = scene.as_ref().map(|s| s.output.surface).unwrap_or_default();
    let mut params = crate::run::surface_params([
        spec.smoothing_length as f32,
        spec.cube_size as f32,
        spec.iso_surface_threshold as f32,
    ]);
    for (value, slot, name, lo, hi) in [
        (
            opts.smoothing_length,
            &mut params.smoothing_length,
            "--smoothing-length",
            1.0,
            10.0,
        ),
        (
            opts.cube_size,
            &mut params.cube_size,
            "--cube-size",
            0.1,
            4.0,
        ),
        (
            opts.iso_surface_threshold,
            &mut params.iso_surface_threshold,
            "--iso-surface-threshold",
            0.05,
            1.5,
        ),
    ] {
        match value {
            Some(v) if v.is_finite() && (lo..=hi).contains(&v) => *slot = v,
            Some(v) => {
                return fail(
                    BAD_INPUT,
                    format!("{name}: expected {lo} to {hi}, found {v}"),
                )
            }
            None => {}
        }
    }
    let out = dir.join("surface");
    if let Err(e) = std::fs::create_dir_all(&out) {
        return fail(
            BAD_INPUT,
            format!("{}: cannot write the meshes there: {e}", out.display()),
        );
    }
    // The series' name: the frames' stem less its frame number.
    let series = files[0]
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .and_then(|s| s.rsplit_once('_').map(|(n, _)| n.to_owned()))
        .unwrap_or_else(|| "scene".into());
    let mut pvd = unisph_io::PvdSeries::new(&dir.join(format!("{series}_surface.pvd")));
    let start = Instant::now();
    let mut triangles = 0;
    for f in &files {
        let frame = match unisph_io::read_vtu(f) {
            Ok(frame) => frame,
            Err(e) => return fail(BAD_INPUT, e),
        };
        let fluid: Vec<[f32; 3]> = frame
            .points
            .iter()
            .zip(fluid_mask(&frame, &solid))
            .filter(|(_, f)| *f)
            .map(|(p, _)| *p)
            .collect();
        let mesh = match unisph_io::surface::reconstruct(&fluid, radius, &params) {
            Ok(m) => m,
            Err(e) => return fail(crate::SIM_FAILED, format!("{}: {e}", f.display())),
        };
        triangles += mesh.triangles.len();
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if let Err(e) = unisph_io::surface::write_frame(dir, &stem, &mesh, frame.time, &mut pvd) {
            return fail(
                BAD_INPUT,
                format!("{}: cannot write the mesh: {e}", out.display()),
            );
        }
    }
    println!(
        "meshed {} frames to {} ({} triangles per frame on average; smoothing length {} r, cube {} r, iso {}), {:.2} s",
        files.len(),
        out.display(),
        triangles / files.len(),
        params.smoothing_length,
        params.cube_size,
        params.iso_surface_threshold,
        start.elapsed().as_secs_f64()
    );
    ExitCode::SUCCESS
}
