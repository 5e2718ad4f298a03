//! The `fpic` command: parse the command line and hand over to `fpic::cli`.
fn main() {
    restore_sigpipe();
    std::process::exit(fpic::cli::main());
}

/// Rust starts programs with SIGPIPE ignored, so `println!` into a closed pipe
/// (`fpic bench … | head -1`) panics with "failed printing to stdout". Restore the default
/// action, as command-line tools expect: the process ends quietly when its reader goes.
#[cfg(unix)]
fn restore_sigpipe() {
    extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    const SIGPIPE: i32 = 13;
    const SIG_DFL: usize = 0;
    // SAFETY: signal(2) with SIG_DFL at start-up, before any thread exists.
    unsafe {
        signal(SIGPIPE, SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_sigpipe() {}
