//! `fpic validate [--fast] [--case NAME] [--levels 0,1,2]`: the validation cases at several
//! resolutions, validation.csv and the error-against-run-time figure.

use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ValidateArgs {
    /// Only the fast subset (CI).
    #[arg(long)]
    pub fast: bool,
    /// Only the case of this name, or else the cases whose name contains it.
    #[arg(long)]
    pub case: Option<String>,
    /// Resolution levels (0 = coarsest).
    #[arg(long, value_delimiter = ',', default_values_t = [0usize, 1, 2])]
    pub levels: Vec<usize>,
    /// Output folder.
    #[arg(long, default_value = "reports/validation")]
    pub out: PathBuf,
    /// Cases run in parallel.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// List the cases and stop.
    #[arg(long)]
    pub list: bool,
}

pub fn main(a: ValidateArgs) -> i32 {
    use crate::validate::harness;
    let mut cases = crate::validate::cases();
    if let Some(c) = &a.case {
        // an exact name selects that case alone ("hydro-noh" is also a prefix of others)
        if cases.iter().any(|k| k.name == c.as_str()) {
            cases.retain(|k| k.name == c.as_str());
        } else {
            cases.retain(|k| k.name.contains(c.as_str()));
        }
    }
    if a.list {
        for c in &cases {
            println!("{}{}", c.name, if c.fast { "  (fast)" } else { "" });
        }
        return 0;
    }
    if cases.is_empty() {
        eprintln!("error: no validation case matches");
        return super::EXIT_INPUT;
    }
    let outcomes = harness::run_cases(&cases, &a.levels, a.fast, a.jobs.max(1));
    if let Err(e) = std::fs::create_dir_all(&a.out) {
        eprintln!("error: cannot create {}: {e}", a.out.display());
        return super::EXIT_RUN;
    }
    let csv = a.out.join("validation.csv");
    if let Err(e) = harness::write_validation_csv(&csv, &outcomes) {
        eprintln!("error: {e}");
        return super::EXIT_RUN;
    }
    if let Err(e) = harness::write_validation_plot(&outcomes, &a.out.join("validation.png"), &a.out.join("validation.pdf")) {
        eprintln!("warning: validation plot: {e}");
    }
    let mut failed = 0;
    for o in &outcomes {
        println!("{:<34} {}", o.name, if o.passed { "passed" } else { "FAILED" });
        for m in &o.metrics {
            let last = m.rows.last();
            println!(
                "    {:<40} error {:>10}  tol {:>9}  orders {:?}  {}",
                m.metric,
                last.map(|r| format!("{:.3e}", r.error)).unwrap_or_default(),
                last.map(|r| format!("{:.1e}", r.tolerance)).unwrap_or_default(),
                m.observed_orders.iter().map(|o| o.map(|x| (x * 100.0).round() / 100.0)).collect::<Vec<_>>(),
                m.reason
            );
        }
        for e in &o.errors {
            println!("    error: {e}");
        }
        if !o.passed {
            failed += 1;
        }
    }
    println!("wrote {}", csv.display());
    if failed > 0 {
        1
    } else {
        0
    }
}
