//! `unisph`: run, check and describe scenes.
//!
//! Exit codes: 0 done, 2 bad input (scene, arguments), 3 the simulation failed; 130 and 143
//! stopped by Ctrl-C or SIGTERM, with a checkpoint.

mod render;
mod run;
mod signals;
mod validate;
mod view;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "unisph",
    version,
    about = "SPH for graphics research: one particle world, every material"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene and write its frames.
    Run {
        /// Scene file (JSON).
        scene: PathBuf,
        /// Output folder [default: out/<scene name>].
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Replace the frames of an earlier run in the output folder (without it, such a
        /// folder is refused).
        #[arg(long)]
        overwrite: bool,
        #[command(flatten)]
        stepping: run::Stepping,
    },
    /// Go on with a run from the checkpoint in its output folder: the frames are the ones the
    /// run would have written, bit for bit.
    Resume {
        /// The run's output folder (holding checkpoint.bin).
        output: PathBuf,
        #[command(flatten)]
        stepping: run::Stepping,
    },
    /// Draw each VTU frame of a run as a PNG (OUT/png/): particles as shaded spheres coloured
    /// by an attribute, with a colour bar and the time.
    Render {
        /// The run's output folder.
        output: PathBuf,
        /// The attribute that colours the particles (its length for a vector) [default:
        /// velocity, else pressure, else density]; `material` colours by material.
        #[arg(long)]
        attribute: Option<String>,
        /// Image size in pixels.
        #[arg(long, default_value = "1280x720", value_parser = render::parse_size)]
        size: (u32, u32),
        /// Camera position x,y,z in metres [default: framing every frame from the front right,
        /// above].
        #[arg(long, value_name = "X,Y,Z", value_parser = render::parse_point, allow_hyphen_values = true)]
        camera_position: Option<[f32; 3]>,
        /// The point the camera looks at, x,y,z in metres [default: the frames' centre].
        #[arg(long, value_name = "X,Y,Z", value_parser = render::parse_point, allow_hyphen_values = true)]
        camera_target: Option<[f32; 3]>,
        /// Vertical field of view in degrees [default: 35].
        #[arg(long, value_parser = parse_fov)]
        fov: Option<f32>,
        /// Worker threads [default: all cores]. Images do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Encode the frames into a video (H.264 through ffmpeg, at the scene's frame rate);
        /// without ffmpeg on the PATH, an animated PNG beside it instead.
        #[arg(long, value_name = "FILE.mp4")]
        video: Option<PathBuf>,
        /// Draw the particles even where the run has the fluid's surface (OUT/surface/), which
        /// is drawn instead otherwise.
        #[arg(long)]
        particles: bool,
    },
    /// Reconstruct the fluid's surface of each VTU frame of a run as an OBJ mesh (OUT/surface/,
    /// splashsurf; the parameters default to the scene's output.surface).
    Mesh {
        /// The run's output folder.
        output: PathBuf,
        /// Smoothing length of the reconstruction's kernel, in particle radii (1 to 10).
        #[arg(long)]
        smoothing_length: Option<f32>,
        /// Edge of the marching-cubes cells, in particle radii (0.1 to 4).
        #[arg(long)]
        cube_size: Option<f32>,
        /// The iso-surface as a fraction of the rest density (0.05 to 1.5).
        #[arg(long)]
        iso_surface_threshold: Option<f32>,
        /// Worker threads [default: all cores].
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Write OUT/view.html: a page that plays the run's frames in the browser with WebGL
    /// (orbit camera, timeline, colour by attribute, point size), with the frames in it.
    View {
        /// The run's output folder.
        output: PathBuf,
        /// Put every k-th frame in the page only (a smaller page for a long run).
        #[arg(long, default_value_t = 1)]
        every: usize,
        /// Serve the page at http://127.0.0.1:PORT/ too, until stopped.
        #[arg(long, value_name = "PORT")]
        serve: Option<u16>,
    },
    /// Validate a scene and print particle counts, support radius, masses, memory and Δt.
    Check {
        /// Scene file (JSON).
        scene: PathBuf,
        /// Refuse a scene that would need more memory than this (bytes, or with K, M, G, T)
        /// [default: the memory available now].
        #[arg(long, value_name = "SIZE", value_parser = run::parse_size)]
        max_memory: Option<u64>,
    },
    /// Print the JSON Schema of scene files.
    Schema,
    /// Run a validation case of validation/ and compare it with its reference (no NAME: list).
    Validate {
        /// The case (`unisph validate` lists them).
        name: Option<String>,
        /// Folder of the cases.
        #[arg(long, default_value = "validation")]
        cases: PathBuf,
        /// Pressure method, overriding the case's (dfsph, iisph, wcsph).
        #[arg(long)]
        method: Option<String>,
        /// Particle radius in m, overriding the case's (coarser runs faster).
        #[arg(long)]
        particle_radius: Option<f64>,
        /// Folder for the CSV and PNG.
        #[arg(short, long, default_value = "out/validate")]
        output: PathBuf,
        /// Worker threads [default: all cores].
        #[arg(long)]
        threads: Option<usize>,
    },
}

/// A field of view in degrees, in (1, 170).
fn parse_fov(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(f) if f > 1.0 && f < 170.0 => Ok(f),
        _ => Err(format!(
            "expected a field of view between 1 and 170 degrees, found `{text}`"
        )),
    }
}

/// Exit code for refused input.
pub const BAD_INPUT: u8 = 2;
/// Exit code for a simulation that failed.
pub const SIM_FAILED: u8 = 3;

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so `unisph check scene.json | head` panicked in println! once head
    // had closed the pipe. Take the default action instead: end quietly, as other Unix tools do.
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any other thread exists; SIG_DFL is a valid
    // disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    // A panic is a bug, not bad input: say so and exit 3 like any failed run, frames written
    // before it kept (the default hook exits 101 with a backtrace hint).
    std::panic::set_hook(Box::new(|info| {
        eprintln!(
            "error: internal error, a bug in unisph (please report it with the scene): {info}"
        );
    }));
    std::panic::catch_unwind(|| dispatch(cli)).unwrap_or(ExitCode::from(SIM_FAILED))
}

fn dispatch(cli: Cli) -> ExitCode {
    match cli.command {
        Command::Run {
            scene,
            output,
            overwrite,
            stepping,
        } => run::run(&run::Options {
            scene,
            output,
            overwrite,
            stepping,
        }),
        Command::Resume { output, stepping } => {
            run::resume(&run::ResumeOptions { output, stepping })
        }
        Command::Render {
            output,
            attribute,
            size,
            camera_position,
            camera_target,
            fov,
            threads,
            video,
            particles,
        } => render::render_frames(&render::Options {
            output,
            attribute,
            size,
            camera_position,
            camera_target,
            fov,
            threads,
            video,
            particles,
        }),
        Command::Mesh {
            output,
            smoothing_length,
            cube_size,
            iso_surface_threshold,
            threads,
        } => render::mesh_frames(&render::MeshOptions {
            output,
            smoothing_length,
            cube_size,
            iso_surface_threshold,
            threads,
        }),
        Command::View {
            output,
            every,
            serve,
        } => view::view(&view::Options {
            output,
            every,
            serve,
        }),
        Command::Check { scene, max_memory } => run::check(&scene, max_memory),
        Command::Validate { name: None, .. } => {
            print!("validation cases:\n{}", validate::list());
            ExitCode::SUCCESS
        }
        Command::Validate {
            name: Some(name),
            cases,
            method,
            particle_radius,
            output,
            threads,
        } => validate::validate(&validate::Options {
            name,
            cases,
            method,
            particle_radius,
            output,
            threads,
        }),
        Command::Schema => {
            println!("{}", unisph_scene::json_schema());
            ExitCode::SUCCESS
        }
    }
}
