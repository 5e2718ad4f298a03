//! `fpic run --convergence`: the scene at three resolutions (h, h/√2, h/2 or a given
//! set), Richardson extrapolation of every criterion value and peak, a plot of error
//! against run time, the resolution that reaches `--target-error`, and the verdict of the
//! finest run with the error estimates: a criterion whose margin is smaller than its
//! error is "inconclusive: refine", never passed.

use super::run::{finish, RunArgs};
use super::{EXIT_INPUT, EXIT_RUN};
use crate::scene::Scene;
use crate::solver::{self, RunOptions};
use crate::units;
use std::collections::BTreeMap;
use std::path::Path;

fn quantities(out: &solver::RunOutcome) -> BTreeMap<String, f64> {
    let mut q = BTreeMap::new();
    for o in &out.observations {
        q.insert(format!("{}.{}", o.body, o.kind.as_str()), o.value);
    }
    if let Some(m) = crate::verdict::convergence::worst_margin(out.observations.iter().map(|o| (o.value, o.limit))) {
        q.insert(crate::verdict::convergence::WORST_MARGIN.into(), m);
    }
    if let Some(p) = out.verdict.get("peaks").and_then(|p| p.as_object()) {
        for (k, v) in p {
            if let Some(x) = v.as_f64() {
                if x != 0.0 {
                    q.insert(format!("peak.{k}"), x);
                }
            }
        }
    }
    q
}

pub fn main(a: &RunArgs, s: &Scene, out_dir: &Path, opts: &RunOptions) -> i32 {
    let h0 = s.target.domain.cell.iter().cloned().fold(f64::INFINITY, f64::min);
    let hs: Vec<f64> = match &a.levels {
        Some(l) => {
            let mut v = vec![];
            for part in l.split(',') {
                match units::parse_quantity(part, units::LENGTH).or_else(|_| part.trim().parse::<f64>().map_err(|e| e.to_string())) {
                    Ok(h) if h > 0.0 => v.push(h),
                    _ => {
                        eprintln!("error: --levels: `{part}` is not a cell size (e.g. \"0.2 mm\")");
                        return EXIT_INPUT;
                    }
                }
            }
            v
        }
        None => vec![h0, h0 / 2f64.sqrt(), h0 / 2.0],
    };
    if hs.len() < 3 {
        eprintln!("error: --levels needs at least three cell sizes");
        return EXIT_INPUT;
    }
    let target = match &a.target_error {
        Some(t) => match units::parse_quantity(t, units::DIMENSIONLESS) {
            Ok(x) if x > 0.0 => Some(x),
            _ => {
                eprintln!("error: --target-error: `{t}` is not a positive fraction (e.g. 2%)");
                return EXIT_INPUT;
            }
        },
        None => None,
    };
    let mut levels = vec![];
    let mut last = None;
    for (i, &h) in hs.iter().enumerate() {
        let mut sc = s.clone();
        sc.target.domain.cell = [h; 3];
        eprintln!("fpic: convergence level {}/{}: cell {:.4} mm", i + 1, hs.len(), h * 1e3);
        let out = match solver::run(&sc, opts) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("error: level {} (cell {h:e} m) did not complete: {e}", i + 1);
                return EXIT_RUN;
            }
        };
        levels.push((h, out.results.provenance.runtime_s, quantities(&out)));
        last = Some(out);
    }
    let report = match crate::verdict::convergence::convergence_study(&levels, target) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: convergence study: {e}");
            return EXIT_RUN;
        }
    };
    let mut out = last.unwrap();
    // error estimates of the finest level into the criteria; a criterion the study could
    // not follow (missing at some resolution) has no usable estimate: NaN, inconclusive
    let mut obs = out.observations.clone();
    for o in obs.iter_mut() {
        let name = format!("{}.{}", o.body, o.kind.as_str());
        let q = report.quantities.iter().find(|q| q.name == name);
        o.error_estimate = Some(q.and_then(|q| q.error_estimates.last().copied()).unwrap_or(f64::NAN));
    }
    let v = crate::verdict::evaluate(&obs);
    if let Some(m) = out.verdict.as_object_mut() {
        m.insert("verdict".into(), serde_json::to_value(v.level).unwrap());
        m.insert("verdict_best_estimate".into(), serde_json::to_value(v.best_estimate).unwrap());
        m.insert("conclusive".into(), v.conclusive().into());
        m.insert("criteria".into(), serde_json::to_value(&v.criteria).unwrap());
        m.insert("convergence".into(), serde_json::to_value(&report).unwrap());
    }
    out.results.verdict = out.verdict.clone();
    match finish(out_dir, &out) {
        Ok(_) => {}
        Err(e) => {
            eprintln!("error: writing outputs: {e}");
            return EXIT_RUN;
        }
    }
    let json = serde_json::to_string_pretty(&report).unwrap();
    let _ = crate::io::atomic::write(&out_dir.join("convergence.json"), json.as_bytes());
    if let Err(e) = crate::verdict::convergence::write_convergence_plot(&report, &out_dir.join("convergence.png"), &out_dir.join("convergence.pdf")) {
        eprintln!("warning: convergence plot: {e}");
    }
    println!("verdict: {} ({})", v.level.as_str(), if v.conclusive() { "conclusive" } else { "inconclusive: refine" });
    for q in &report.quantities {
        println!(
            "  {:<44} order {:>6}  error at finest {:>10}  {}",
            q.name,
            q.observed_order.map(|p| format!("{p:.2}")).unwrap_or_else(|| "-".into()),
            q.relative_error_estimates.last().copied().flatten().map(|e| format!("{:.2}%", e * 100.0)).unwrap_or_else(|| "-".into()),
            q.note
        );
    }
    if let Some(t) = &report.target {
        match (t.met_by_level, t.h_m, t.runtime_s) {
            (Some(l), _, _) => println!("  target error {:.2}%: met at level {} (cell {:.4} mm)", t.target_error * 100.0, l + 1, hs[l] * 1e3),
            (None, Some(h), Some(rt)) => println!(
                "  target error {:.2}%: needs a cell of about {:.4} mm, about {:.0} s of run time ({}){}",
                t.target_error * 100.0,
                h * 1e3,
                rt,
                t.limiting_quantity.as_deref().unwrap_or("all quantities"),
                if t.note.is_empty() { String::new() } else { format!("; {}", t.note) }
            ),
            _ => println!("  target error {:.2}%: {}", t.target_error * 100.0, t.note),
        }
    }
    super::run::fail_code(v.level.as_str(), a.fail_on.as_deref())
}
