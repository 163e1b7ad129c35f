//! `unisph`: run, check and describe scenes.
//!
//! Exit codes: 0 done, 2 bad input (scene, arguments), 3 the simulation failed.

mod run;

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
        /// End time in seconds, overriding the scene's simulation.end_time.
        #[arg(long)]
        end_time: Option<f64>,
        /// Worker threads [default: all cores]. Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Print the time spent in each stage of the step at the end.
        #[arg(long)]
        profile: bool,
        /// Write one CSV line per step (time, Δt, solver iterations and errors) to this file.
        #[arg(long, value_name = "FILE")]
        log_steps: Option<PathBuf>,
    },
    /// Validate a scene and print particle counts, support radius, masses, memory and Δt.
    Check {
        /// Scene file (JSON).
        scene: PathBuf,
    },
    /// Print the JSON Schema of scene files.
    Schema,
}

/// Exit code for refused input.
pub const BAD_INPUT: u8 = 2;
/// Exit code for a simulation that failed.
pub const SIM_FAILED: u8 = 3;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            scene,
            output,
            end_time,
            threads,
            profile,
            log_steps,
        } => run::run(&run::Options {
            scene,
            output,
            end_time,
            threads,
            profile,
            log_steps,
        }),
        Command::Check { scene } => run::check(&scene),
        Command::Schema => {
            println!("{}", unisph_scene::json_schema());
            ExitCode::SUCCESS
        }
    }
}
