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
    /// Hydro under mpirun: timed steps (default 30; a 10-step run is ~3 s on the 2-core
    /// VM, within its timer and load jitter).
    #[arg(long)]
    pub steps: Option<usize>,
}

pub fn main(a: BenchArgs) -> i32 {
    if crate::parallel::world().size() > 1 && a.which == "thermal" {
        // under mpirun: the conduction step on z slabs (strong scaling)
        return match crate::bench::thermal_ranks::run(a.threads.unwrap_or(1)) {
            Ok(rows) => {
                if crate::parallel::world().is_root() {
                    for r in rows {
                        println!("{}", serde_json::to_string(&r).unwrap_or_default());
                    }
                }
                0
            }
            Err(e) => {
                eprintln!("error: {e}");
                1
            }
        };
    }
    if crate::parallel::world().size() > 1 {
        // under mpirun: the weak-scaling hydro benchmark (the CLI admits only `hydro` and `thermal`)
        return match crate::bench::hydro::run_weak(a.cells.unwrap_or(100).max(2 * crate::parallel::slab::HALO_GHOST + 2), a.steps.unwrap_or(30).max(1), a.threads.unwrap_or(1).max(1)) {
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
    let one = |threads: Option<usize>| match a.which.as_str() {
        "deposition" => crate::bench::deposition::run(threads),
        "hydro" if a.strength => crate::bench::strength::run(threads),
        "hydro" => crate::bench::hydro::run(threads, false),
        _ => crate::bench::thermal::run(threads),
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut rows = match (a.threads, a.which.as_str()) {
        // the hydro benchmarks run 1 thread and all cores themselves
        (None, "deposition" | "thermal") if cores > 1 => [one(Some(1)), one(Some(cores))].concat(),
        _ => one(a.threads),
    };
    add_speedup(&mut rows);
    for r in rows {
        println!("{}", serde_json::to_string(&r).unwrap());
    }
    0
}

/// The rate keys of the benchmarks (per second of wall clock).
const RATES: [&str; 3] = ["ray_cell_steps_per_s", "particle_steps_per_s", "cell_sweeps_per_s"];

/// Each multi-thread row gets `speedup`: its rate over the 1-thread row of the same case
/// (same benchmark name and ray count) when both ran.
fn add_speedup(rows: &mut [serde_json::Value]) {
    let key = |r: &serde_json::Value| (r["benchmark"].to_string(), r["rays"].to_string());
    let rate = |r: &serde_json::Value| RATES.iter().find_map(|k| r[*k].as_f64());
    let singles: Vec<_> = rows.iter().filter(|r| r["threads"].as_u64() == Some(1)).filter_map(|r| Some((key(r), rate(r)?))).collect();
    for r in rows.iter_mut() {
        if r["threads"].as_u64().is_some_and(|t| t > 1) {
            if let (Some(v), Some((_, v1))) = (rate(r), singles.iter().find(|(k, _)| *k == key(r))) {
                r["speedup"] = serde_json::json!(v / v1);
            }
        }
    }
}
