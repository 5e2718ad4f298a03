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
}

pub fn main(a: BenchArgs) -> i32 {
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
