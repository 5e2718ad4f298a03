//! `fpic run [SCENE]`: run a scene and write verdict.json, report.pdf/png, history.csv,
//! results.h5 and results.xdmf into the output folder. Everything is first written into
//! a staging folder inside it and moved over the old files only when the whole run and
//! every writer succeeded, so an earlier report is never lost to a failed run. Bad input
//! writes nothing at all.

use super::{SceneArgs, EXIT_RUN};
use crate::scene::Scene;
use crate::solver::{self, RunOptions};
use crate::verdict::Level;
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Output folder (default: reports/<scene name>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Exit with code 1 when the verdict is at or above this level.
    #[arg(long, value_parser = ["plastic", "failure"])]
    pub fail_on: Option<String>,
    /// Run at three resolutions (h, h/√2, h/2) and estimate the discretization error of
    /// every criterion and peak (Richardson extrapolation).
    #[arg(long)]
    pub convergence: bool,
    /// Cell sizes for --convergence, e.g. "0.4 mm,0.28 mm,0.2 mm" (default h, h/√2, h/2).
    #[arg(long)]
    pub levels: Option<String>,
    /// Accuracy to reach with --convergence, e.g. 2%.
    #[arg(long)]
    pub target_error: Option<String>,
    /// Write a checkpoint every "N steps", simulated time ("2 us") or "10 min wall"
    /// (to <out>/checkpoint.fpic; SIGINT/SIGTERM always write one).
    #[arg(long)]
    pub checkpoint_every: Option<String>,
    /// Resume from a checkpoint (the scene comes from the checkpoint).
    #[arg(long)]
    pub restart: Option<PathBuf>,
}

/// Exit code of a run stopped by SIGINT/SIGTERM (after writing its checkpoint).
pub const EXIT_INTERRUPTED: i32 = 130;

/// Write all outputs of a finished run into `dir` (a staging folder).
pub fn write_outputs(dir: &Path, out: &solver::RunOutcome) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let v = serde_json::to_string_pretty(&out.verdict).map_err(|e| e.to_string())?;
    crate::io::atomic::write(&dir.join("verdict.json"), v.as_bytes()).map_err(|e| format!("verdict.json: {e}"))?;
    crate::io::history::write_history_csv(&dir.join("history.csv"), &out.results.history)?;
    let h5 = dir.join("results.h5");
    crate::io::hdf5::write_results(&h5, &out.results)?;
    crate::io::xdmf::write_beside(&h5, &out.results)?;
    crate::report::write_report(dir, &out.results)?;
    Ok(())
}

/// Move every file of `staging` into `dir` (replacing older ones), then remove `staging`.
pub fn publish(staging: &Path, dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut moved = vec![];
    let entries = std::fs::read_dir(staging).map_err(|e| e.to_string())?;
    for e in entries.flatten() {
        let to = dir.join(e.file_name());
        std::fs::rename(e.path(), &to).map_err(|er| format!("cannot move {} to {}: {er}", e.path().display(), to.display()))?;
        moved.push(to);
    }
    let _ = std::fs::remove_dir_all(staging);
    moved.sort();
    Ok(moved)
}

/// Default output folder of a scene.
pub fn default_out(s: &Scene) -> PathBuf {
    s.output.dir.clone().unwrap_or_else(|| PathBuf::from("reports").join(sanitize(&s.name)))
}

fn sanitize(n: &str) -> String {
    n.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' }).collect()
}

/// Install SIGINT/SIGTERM handling that sets the flag (the run then stops cleanly).
fn cancel_flag() -> Arc<AtomicBool> {
    let f = Arc::new(AtomicBool::new(false));
    crate::cli::signals::install(f.clone());
    f
}

pub fn main(a: RunArgs) -> i32 {
    let s = match &a.restart {
        Some(p) => {
            if a.scene.scene.is_some() || a.scene.target.is_some() || !a.scene.set.is_empty() {
                eprintln!("error: --restart continues the checkpoint's own scene: give no scene, --target or --set");
                return super::EXIT_INPUT;
            }
            match solver::run::checkpoint_scene(p) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: cannot resume from {}: {e}", p.display());
                    return super::EXIT_INPUT;
                }
            }
        }
        None => match a.scene.load() {
            Ok(s) => s,
            Err(code) => return code,
        },
    };
    let every = match a.checkpoint_every.as_deref().map(solver::run::CheckpointEvery::parse).transpose() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: --checkpoint-every {e}");
            return super::EXIT_INPUT;
        }
    };
    let threads = super::set_threads(a.threads);
    // under mpirun every rank runs the scene; rank 0 alone reports and writes
    let comm = crate::parallel::world();
    let root = comm.is_root();
    if comm.size() > 1 && a.convergence {
        if root {
            eprintln!("error: --convergence does not run under mpirun yet; run it without mpirun");
        }
        return super::EXIT_INPUT;
    }
    let out_dir = a.out.clone().unwrap_or_else(|| default_out(&s));
    let ck = out_dir.join("checkpoint.fpic");
    let opts = RunOptions {
        progress: !a.quiet && root,
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
        cancel: Some(cancel_flag()),
        checkpoint_path: Some(ck.clone()),
        checkpoint_every: every,
    };
    if opts.checkpoint_every.is_some() || a.restart.is_some() {
        if let Err(e) = std::fs::create_dir_all(&out_dir) {
            eprintln!("error: cannot create {}: {e}", out_dir.display());
            return EXIT_RUN;
        }
    }
    if a.convergence {
        return super::convergence::main(&a, &s, &out_dir, &opts);
    }
    if !a.quiet && root {
        let plan = solver::Plan::new(&s);
        let on: Vec<&str> = plan.decisions.iter().filter(|d| d.on).map(|d| d.module).collect();
        let ranks = if comm.size() > 1 { format!("{} ranks × ", comm.size()) } else { String::new() };
        eprintln!("fpic: running `{}` on {ranks}{threads} thread(s): {}; output to {}", s.name, on.join(", "), out_dir.display());
    }
    let out = match solver::run::run_resumable(&s, &opts, a.restart.as_deref()) {
        Ok(o) => o,
        Err(solver::run::RunError::Interrupted { .. }) if !root => return EXIT_INTERRUPTED,
        Err(solver::run::RunError::Interrupted { path, time, step }) => {
            eprintln!("fpic: interrupted at t = {time:.6e} s (step {step}); the state is saved in {path}");
            eprintln!("resume with: fpic run --restart {path} --out {}", out_dir.display());
            return EXIT_INTERRUPTED;
        }
        Err(e) => {
            eprintln!("error: the run did not complete: {e}");
            eprintln!("no report in {} was changed", out_dir.display());
            return EXIT_RUN;
        }
    };
    let level = out.verdict.get("verdict").and_then(|v| v.as_str()).unwrap_or("failure");
    if !root {
        return fail_code(level, a.fail_on.as_deref());
    }
    match finish(&out_dir, &out) {
        Ok(files) => {
            // the run is complete: its checkpoint is stale
            let _ = std::fs::remove_file(&ck);
            if !a.quiet {
                for f in files {
                    eprintln!("  wrote {}", f.display());
                }
            }
        }
        Err(e) => {
            eprintln!("error: writing the outputs failed: {e}; the earlier report in {} is untouched", out_dir.display());
            return EXIT_RUN;
        }
    }
    println!("verdict: {level}");
    if let Some(c) = out.verdict.get("criteria").and_then(|c| c.as_array()) {
        for c in c.iter().take(3) {
            println!(
                "  {:<40} margin {:>8.3}  ({})",
                c.get("name").and_then(|x| x.as_str()).unwrap_or(""),
                c.get("margin").and_then(|x| x.as_f64()).unwrap_or(f64::NAN),
                c.get("status").and_then(|x| x.as_str()).unwrap_or("")
            );
        }
    }
    fail_code(level, a.fail_on.as_deref())
}

/// Exit code for `--fail-on`.
pub fn fail_code(level: &str, fail_on: Option<&str>) -> i32 {
    let lv = |s: &str| match s {
        "elastic" => Level::Elastic,
        "plastic" => Level::Plastic,
        _ => Level::Failure,
    };
    crate::verdict::exit_code(lv(level), fail_on.map(lv))
}

/// Stage outputs and publish them into `out_dir`.
pub fn finish(out_dir: &Path, out: &solver::RunOutcome) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(out_dir).map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    let staging = out_dir.join(format!(".staging-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    if let Err(e) = write_outputs(&staging, out) {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(e);
    }
    publish(&staging, out_dir)
}
