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

pub fn main(a: SweepArgs) -> i32 {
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
    let run_case = |o: &[(String, toml::Value)], case_dir: &Path| -> Result<serde_json::Value, String> {
        let s = load_case(&spec.base, &dir, o)?;
        let opts = RunOptions { progress: false, command_line: format!("fpic sweep {} [{}]", path.display(), crate::sweep::canonical(o)), cancel: None, checkpoint_path: None, checkpoint_every: None };
        let r = solver::run(&s, &opts)?;
        super::run::finish(case_dir, &r)?;
        Ok(r.verdict)
    };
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
