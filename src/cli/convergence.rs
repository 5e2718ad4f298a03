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
        let name = format!("{}.{}", o.body, o.kind.as_str());
        if let Some(m) = crate::verdict::convergence::worst_margin([(o.value, o.limit)]) {
            q.insert(crate::verdict::convergence::margin_name(&name), m);
        }
        q.insert(name, o.value);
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

/// Cell sizes near `h` whose cell counts per axis have the parity of `parity` (the scene's
/// grid). The domain centre, where a beam axis usually lies, then stays on a cell face
/// (even count) or a cell centre (odd) at every level: grids that alternate would sample
/// a peak on the axis differently and make the study oscillate (seen with 1, 0.7, 0.5 mm
/// on the default slab: 16, 23, 32 cells across, peak temperature 2758, 3432, 3316 K).
fn same_parity_cells(d: &crate::scene::Domain, parity: [usize; 3], h: f64) -> [f64; 3] {
    std::array::from_fn(|a| {
        let len = d.max[a] - d.min[a];
        let x = len / h;
        let want = parity[a] % 2;
        let lo = (x.floor() as usize).max(1);
        let cands = [lo.saturating_sub(1), lo, lo + 1, lo + 2];
        let n = cands
            .into_iter()
            .filter(|&n| n >= 1 && n % 2 == want)
            .min_by(|&p, &q| (p as f64 - x).abs().total_cmp(&(q as f64 - x).abs()))
            .unwrap_or(lo);
        len / n as f64
    })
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
    let parity = s.target.domain.counts();
    for (i, &h_asked) in hs.iter().enumerate() {
        let mut sc = s.clone();
        sc.target.domain.cell = same_parity_cells(&s.target.domain, parity, h_asked);
        let h = sc.target.domain.grid().dx[0];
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
            (Some(l), _, _) => println!("  target error {:.2}%: met at level {} (cell {:.4} mm)", t.target_error * 100.0, l + 1, report.levels[l].h_m * 1e3),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_keep_the_parity_of_the_cell_counts() {
        let s = crate::scene::load(&crate::scene::SceneInput::Default, &[]).unwrap();
        let d = &s.target.domain;
        // 16 × 16 × 42 mm at 0.4 mm: 40 × 40 × 105 cells
        let parity = d.counts();
        assert_eq!(parity, [40, 40, 105]);
        let n = |h: f64| {
            let mut d2 = d.clone();
            d2.cell = same_parity_cells(d, parity, h);
            d2.counts()
        };
        // 0.7 mm would give 23 (odd) across: 22 instead; 60 along z is even: 59 or 61
        let c = n(0.7e-3);
        assert_eq!([c[0], c[1]], [22, 22]);
        assert!(c[2] == 59 || c[2] == 61, "{c:?}");
        assert_eq!(n(0.566e-3), [28, 28, 75]);
        assert_eq!(n(0.4e-3), parity);
        assert_eq!(n(1.0), [2, 2, 1]);
    }
}
