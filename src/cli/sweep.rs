//! `fpic sweep SWEEP.toml [--jobs N] [--shard i/n]` and `fpic sweep --merge DIR... --out DIR`:
//! pass/fail design sweeps (format in `fpic::sweep`). Each case is a full `fpic run` of the
//! base scene with the case's `--set` overrides, in `cases/<id>/`.

use crate::scene::{SceneInput, Scene};
use crate::solver::{self, RunOptions};
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// The sweep file.
    pub sweep: Option<PathBuf>,
    /// Output folder (default: reports/sweep-<name>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cases run at once (default: 1; each case uses the remaining threads).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Run every n-th case: i/n (0-based i), for a batch system's job array.
    #[arg(long)]
    pub shard: Option<String>,
    /// Merge the folders of finished shards into --out.
    #[arg(long, num_args = 1..)]
    pub merge: Vec<PathBuf>,
}

/// Load the base scene with overrides. A base file path is already resolved against the
/// sweep file's folder ([`crate::sweep::SweepSpec::from_file`]); `sweep_dir` resolves the
/// paths inside an inline base.
pub fn load_case(base: &crate::sweep::Base, sweep_dir: &Path, overrides: &[(String, toml::Value)]) -> Result<Scene, String> {
    let sets: Vec<String> = overrides.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let input = match base {
        crate::sweep::Base::Path(p) => SceneInput::Scene(p.clone()),
        crate::sweep::Base::Inline(t) => SceneInput::Text { name: "sweep base".into(), text: toml::to_string(t).map_err(|e| e.to_string())?, dir: sweep_dir.to_path_buf() },
    };
    crate::scene::load(&input, &sets).map_err(|d| crate::scene::format_diags(&d).trim_end().to_string())
}

/// Run one case (a full `fpic run` on the calling thread's communicator) into `case_dir`;
/// returns its verdict.json.
fn run_one(spec: &crate::sweep::SweepSpec, path: &Path, dir: &Path, o: &[(String, toml::Value)], case_dir: &Path) -> Result<serde_json::Value, String> {
    let s = load_case(&spec.base, dir, o)?;
    let opts = RunOptions { progress: false, command_line: format!("fpic sweep {} [{}]", path.display(), crate::sweep::canonical(o)), cancel: None, checkpoint_path: None, checkpoint_every: None };
    let r = solver::run(&s, &opts)?;
    super::run::finish(case_dir, &r)?;
    Ok(r.verdict)
}

pub fn main(a: SweepArgs) -> i32 {
    if crate::parallel::world().size() > 1 {
        return main_mpi(a);
    }
    if !a.merge.is_empty() {
        let Some(out) = &a.out else {
            eprintln!("error: --merge needs --out DIR");
            return super::EXIT_INPUT;
        };
        return match crate::sweep::merge(&a.merge, out) {
            Ok(s) => {
                println!("merged {} cases into {}", s.cases.len(), out.display());
                0
            }
            Err(e) => {
                eprintln!("error: {e}");
                super::EXIT_INPUT
            }
        };
    }
    let Some(path) = &a.sweep else {
        eprintln!("error: give a sweep file (or --merge DIR... --out DIR)");
        return super::EXIT_INPUT;
    };
    let spec = match crate::sweep::SweepSpec::from_file(path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{}: error: {e}", path.display());
            return super::EXIT_INPUT;
        }
    };
    let shard = match a.shard.as_deref().map(crate::sweep::parse_shard).transpose() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return super::EXIT_INPUT;
        }
    };
    let dir = path.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    // check every case's scene before running any
    let mut bad = 0;
    for o in spec.cases() {
        if let Err(e) = load_case(&spec.base, &dir, &o) {
            eprintln!("case {}: {e}", crate::sweep::canonical(&o));
            bad += 1;
        }
    }
    if bad > 0 {
        eprintln!("{bad} case(s) have scene errors; nothing was run");
        return super::EXIT_INPUT;
    }
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("reports").join(format!("sweep-{}", spec.name)));
    let run_case = |o: &[(String, toml::Value)], case_dir: &Path| run_one(&spec, path, &dir, o, case_dir);
    match crate::sweep::run_sweep(&spec, &out, a.jobs.max(1), shard, &run_case) {
        Ok(s) => {
            println!("sweep `{}`: {} cases in {}", spec.name, s.cases.len(), out.display());
            for w in crate::sweep::consistency(&s) {
                println!("  note: {w}");
            }
            0
        }
        Err(e) => {
            eprintln!("error: {e}");
            super::EXIT_RUN
        }
    }
}

/// `mpirun -n P fpic sweep SWEEP.toml`: rank r runs shard r of P (cases, and bisection
/// designs, with index ≡ r mod P), each case on one rank (the case's communicator is
/// [`crate::parallel::Serial`]); after a barrier rank 0 merges the shards into `--out`,
/// which then holds what the serial sweep writes. The case folders are shared
/// (`<out>/cases/`, linked from each shard's folder `<out>/ranks/<r>/`), so resume works
/// per rank and across rank counts, and a failing case is recorded in its folder as in
/// the serial sweep. A bisection runs on the rank that owns its design: its evaluations
/// depend one on the previous, and evaluating several points of a bracket at once
/// (multisection) would visit other points than the serial bisection, so its result
/// would differ from the serial sweep's.
fn main_mpi(a: SweepArgs) -> i32 {
    let world = crate::parallel::world();
    let root = world.is_root();
    let (rank, size) = (world.rank(), world.size());
    let say = |m: String| {
        if root {
            eprintln!("{m}");
        }
    };
    if !a.merge.is_empty() || a.shard.is_some() {
        say("error: under mpirun the ranks are the shards: --shard and --merge run without mpirun".into());
        return super::EXIT_INPUT;
    }
    let Some(path) = &a.sweep else {
        say("error: give a sweep file".into());
        return super::EXIT_INPUT;
    };
    let spec = match crate::sweep::SweepSpec::from_file(path) {
        Ok(s) => s,
        Err(e) => {
            say(format!("{}: error: {e}", path.display()));
            return super::EXIT_INPUT;
        }
    };
    let dir = path.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let mut bad = 0;
    for o in spec.cases() {
        if let Err(e) = load_case(&spec.base, &dir, &o) {
            say(format!("case {}: {e}", crate::sweep::canonical(&o)));
            bad += 1;
        }
    }
    if bad > 0 {
        say(format!("{bad} case(s) have scene errors; nothing was run"));
        return super::EXIT_INPUT;
    }
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("reports").join(format!("sweep-{}", spec.name)));
    let shard_dir = out.join("ranks").join(rank.to_string());
    let prepare = || -> Result<(), String> {
        let cases = out.join("cases");
        std::fs::create_dir_all(&cases).map_err(|e| format!("{}: {e}", cases.display()))?;
        std::fs::create_dir_all(&shard_dir).map_err(|e| format!("{}: {e}", shard_dir.display()))?;
        let link = shard_dir.join("cases");
        if std::fs::symlink_metadata(&link).is_err() {
            std::os::unix::fs::symlink(Path::new("../../cases"), &link).map_err(|e| format!("{}: {e}", link.display()))?;
        }
        Ok(())
    };
    // the cases run with the one-rank communicator: no collective inside a case
    let previous = crate::parallel::set_world(std::rc::Rc::new(crate::parallel::Serial));
    let run_case = |o: &[(String, toml::Value)], case_dir: &Path| run_one(&spec, path, &dir, o, case_dir);
    let mine = prepare().and_then(|()| crate::sweep::run_sweep(&spec, &shard_dir, a.jobs.max(1), Some((rank, size)), &run_case));
    crate::parallel::set_world(previous);
    let status = match &mine {
        Ok(_) => String::new(),
        Err(e) => format!("rank {rank}: {e}"),
    };
    // the all-gather is the barrier: every shard's sweep.json is written before the merge
    let errors: Vec<String> =
        world.all_gather_bytes(status.as_bytes()).into_iter().map(|b| String::from_utf8_lossy(&b).into_owned()).filter(|s| !s.is_empty()).collect();
    let mut code = vec![0u8];
    if root {
        if !errors.is_empty() {
            for e in &errors {
                eprintln!("error: {e}");
            }
            code[0] = super::EXIT_RUN as u8;
        } else {
            let shards: Vec<PathBuf> = (0..size).map(|r| out.join("ranks").join(r.to_string())).collect();
            match crate::sweep::merge(&shards, &out) {
                Ok(s) => {
                    println!("sweep `{}`: {} cases in {} ({size} ranks)", spec.name, s.cases.len(), out.display());
                    for w in crate::sweep::consistency(&s) {
                        println!("  note: {w}");
                    }
                }
                Err(e) => {
                    eprintln!("error: merging the ranks' shards: {e}");
                    code[0] = super::EXIT_RUN as u8;
                }
            }
        }
    }
    world.broadcast_bytes(0, &mut code);
    i32::from(code.first().copied().unwrap_or(super::EXIT_RUN as u8))
}
