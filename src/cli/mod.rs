//! The `fpic` command line (clap): one file per subcommand. Exit codes: 0 done,
//! 1 verdict at or above `--fail-on` (or a failed validation), 2 bad input, 3 run error.

pub mod bench;
pub mod check;
pub mod convergence;
pub mod eos;
pub mod export;
pub mod materials;
pub mod run;
pub mod signals;
pub mod stopping;
pub mod sweep;
pub mod validate;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// Exit code for bad input.
pub const EXIT_INPUT: i32 = 2;
/// Exit code for a run that could not complete.
pub const EXIT_RUN: i32 = 3;

#[derive(Parser, Debug)]
#[command(name = "fpic", version, about = "FPIC design tool for high-power accelerator targets: beam deposition, thermo-elastoplastic and shock response, spall, cooling; elastic / plastic / failure verdict")]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

/// Where the scene comes from (shared by run, check).
#[derive(Args, Debug, Clone, Default)]
pub struct SceneArgs {
    /// Scene file (target + beam + what to compute); none: the built-in default scene.
    pub scene: Option<PathBuf>,
    /// Target file (instead of a scene file).
    #[arg(long)]
    pub target: Option<PathBuf>,
    /// Beam file (with --target).
    #[arg(long)]
    pub beam: Option<PathBuf>,
    /// Override a scene value: --set beam.ions_per_bunch=1e12 (TOML value, else string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl SceneArgs {
    pub fn input(&self) -> Result<fpic_scene::SceneInput, String> {
        use fpic_scene::SceneInput;
        match (&self.scene, &self.target) {
            (Some(_), Some(_)) => Err("give either a scene file or --target, not both".into()),
            (Some(s), None) => {
                if self.beam.is_some() {
                    return Err("--beam goes with --target; a scene file names its beam itself".into());
                }
                Ok(SceneInput::Scene(s.clone()))
            }
            (None, Some(t)) => Ok(SceneInput::Files { target: t.clone(), beam: self.beam.clone() }),
            (None, None) => {
                if self.beam.is_some() {
                    return Err("--beam needs --target".into());
                }
                Ok(SceneInput::Default)
            }
        }
    }
    /// Load the scene or print every error and return the exit code.
    pub fn load(&self) -> Result<crate::scene::Scene, i32> {
        let input = self.input().map_err(|e| {
            eprintln!("error: {e}");
            EXIT_INPUT
        })?;
        crate::scene::load(&input, &self.set).map_err(|d| {
            eprint!("{}", crate::scene::format_diags(&d));
            eprintln!("{} error{} in the scene; nothing was run or written", d.len(), if d.len() == 1 { "" } else { "s" });
            EXIT_INPUT
        })
    }
}

use crate::scene as fpic_scene;

#[derive(Subcommand, Debug)]
pub enum Cmd {
    /// Run a scene (default: the built-in Super-FRS-like graphite target) and write the report.
    Run(run::RunArgs),
    /// Print the resolved scene, the modules that will run and why, sizes and estimates.
    Check(check::CheckArgs),
    /// List the built-in materials, or show one with units and sources.
    Materials(materials::MaterialsArgs),
    /// Stopping power and range of an ion in a material.
    Stopping(stopping::StoppingArgs),
    /// Pass/fail design sweep over scene values; critical intensity by bisection.
    Sweep(sweep::SweepArgs),
    /// Run the validation cases at several resolutions (error against run time).
    Validate(validate::ValidateArgs),
    /// Export results.h5 for ParaView / meshio.
    Export(export::ExportArgs),
    /// Benchmarks (JSON lines).
    Bench(bench::BenchArgs),
    /// Equation-of-state tools.
    Eos(eos::EosArgs),
}

/// Entry point; returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_INPUT } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    // under mpirun (feature `mpi`): `run` is distributed, `check` prints on rank 0, `sweep`
    // spreads its cases over the ranks
    let _mpi = crate::parallel::start();
    let comm = crate::parallel::world();
    let weak_scaling = matches!(&cli.cmd, Cmd::Bench(b) if (b.which == "hydro" && !b.strength) || b.which == "thermal");
    if comm.size() > 1 && !matches!(cli.cmd, Cmd::Run(_) | Cmd::Check(_) | Cmd::Sweep(_)) && !weak_scaling {
        if comm.is_root() {
            eprintln!("error: only `fpic run`, `fpic check`, `fpic sweep`, `fpic bench hydro` and `fpic bench thermal` run under mpirun; start the other commands without it");
        }
        return EXIT_INPUT;
    }
    match cli.cmd {
        Cmd::Run(a) => run::main(a),
        Cmd::Check(a) => check::main(a),
        Cmd::Materials(a) => materials::main(a),
        Cmd::Stopping(a) => stopping::main(a),
        Cmd::Sweep(a) => sweep::main(a),
        Cmd::Validate(a) => validate::main(a),
        Cmd::Export(a) => export::main(a),
        Cmd::Bench(a) => bench::main(a),
        Cmd::Eos(a) => eos::main(a),
    }
}

/// Configure the rayon pool; returns the thread count in use.
pub fn set_threads(n: Option<usize>) -> usize {
    if let Some(n) = n {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global();
    }
    rayon::current_num_threads()
}
