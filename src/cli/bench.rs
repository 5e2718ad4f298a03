//! `fpic bench deposition|hydro|thermal --json [--threads N]`: one JSON object per line.

use clap::Args;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// deposition, hydro or thermal.
    #[arg(value_parser = ["deposition", "hydro", "thermal"])]
    pub which: String,
    /// JSON lines (the default output is also JSON; kept for scripts).
    #[arg(long)]
    pub json: bool,
    /// Threads (default: 1 and all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Hydro with strength and damage (cost relative to pure hydro).
    #[arg(long)]
    pub strength: bool,
    /// Hydro under mpirun (weak scaling): cells per rank along each axis (default 100).
    #[arg(long)]
    pub cells: Option<usize>,
    /// Hydro under mpirun: timed steps (default 10).
    #[arg(long)]
    pub steps: Option<usize>,
}

pub fn main(a: BenchArgs) -> i32 {
    if crate::parallel::world().size() > 1 {
        // under mpirun: the weak-scaling hydro benchmark (the CLI admits only `hydro`)
        return match crate::bench::hydro::run_weak(a.cells.unwrap_or(100).max(2 * crate::parallel::slab::HALO_GHOST + 2), a.steps.unwrap_or(10).max(1), a.threads.unwrap_or(1).max(1)) {
            Ok(Some(r)) => {
                println!("{}", serde_json::to_string(&r).unwrap_or_default());
                0
            }
            Ok(None) => 0,
            Err(e) => {
                eprintln!("error: {e}");
                1
            }
        };
    }
    let rows = match a.which.as_str() {
        "deposition" => crate::bench::deposition::run(a.threads),
        "hydro" if a.strength => crate::bench::strength::run(a.threads),
        "hydro" => crate::bench::hydro::run(a.threads, false),
        _ => crate::bench::thermal::run(a.threads),
    };
    for r in rows {
        println!("{}", serde_json::to_string(&r).unwrap());
    }
    0
}
