//! Records the git commit of the build (FPIC_GIT_HASH) for provenance in every output.
use std::path::PathBuf;
use std::process::Command;

/// Output of `git <args>`, trimmed; None outside a git checkout.
fn git(args: &[&str]) -> Option<String> {
    let o = Command::new("git").args(args).output().ok().filter(|o| o.status.success())?;
    Some(String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    let hash = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=FPIC_GIT_HASH={hash}");
    // rerun when HEAD or a ref moves; the paths asked of git, so that a linked worktree
    // (whose .git is a file) watches its own HEAD and the shared refs. A path that does
    // not exist would make cargo rerun this script on every build, so only existing ones.
    let watch = [git(&["rev-parse", "--git-path", "HEAD"]), git(&["rev-parse", "--git-path", "refs"]), git(&["rev-parse", "--git-path", "packed-refs"])];
    for p in watch.into_iter().flatten().map(PathBuf::from).filter(|p| p.exists()) {
        println!("cargo:rerun-if-changed={}", p.display());
    }
}
