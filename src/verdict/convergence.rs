//! Discretisation error from runs at several resolutions (`fpic run --convergence`).
//!
//! Richardson extrapolation with the observed order (Roache 1998, "Verification and
//! Validation in Computational Science and Engineering"; Celik et al. 2008, J. Fluids
//! Eng. 130, 078001, for non-uniform refinement ratios): with f(h) = f0 + C h^p and three
//! cell sizes h1 > h2 > h3, the observed order p solves
//!   (f1 − f2)/(f2 − f3) = (h1^p − h2^p)/(h2^p − h3^p),
//! found here by bisection on the logarithm of both sides (the right side is monotone in
//! p for any ratios, so the root is unique and the solve cannot fail to converge). Then
//! f0 = f3 + (f3 − f2)/((h2/h3)^p − 1), and the error of each level's value is
//! |f_i − f0|. The error *estimate* multiplies it by Roache's safety factor: 1.25 when
//! the levels are in the asymptotic range, 3 when not.
//!
//! Not in the asymptotic range (flagged, with a `note`): oscillatory convergence
//! (the differences change sign: convergence ratio (f3−f2)/(f2−f1) < 0), divergence
//! (ratio ≥ 1), an observed order outside [`P_MIN`, `P_MAX`], or, with four or more
//! levels, an order that changes by more than 25 % between the two finest triples.
//! Oscillatory or divergent studies get the error estimate Fs·½(max − min) of the three
//! finest values (Stern et al. 2001, J. Fluids Eng. 123, 793).
//!
//! Cost: run time ~ a h^−q is fitted by least squares in log–log, and the cell size that
//! reaches a requested relative accuracy is predicted from each quantity's error model
//! Fs |C| h^p / |f0|, the strictest quantity deciding.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Smallest observed order taken as asymptotic.
pub const P_MIN: f64 = 0.5;
/// Largest observed order taken as asymptotic: the FPIC scheme is at most second order,
/// so p > 4 means error cancellation, not a 4th-order scheme. Also the cap used for
/// the error estimate when p is larger (the larger error is the conservative one).
pub const P_MAX: f64 = 4.0;
/// Roache's safety factor for a three-level study in the asymptotic range.
pub const FS_ASYMPTOTIC: f64 = 1.25;
/// Roache's safety factor otherwise.
pub const FS_OTHER: f64 = 3.0;

/// One resolution of the study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelInfo {
    pub h_m: f64,
    pub runtime_s: f64,
}

/// Convergence of one quantity (a criterion value or a peak).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QuantityConvergence {
    pub name: String,
    /// Values per level, coarse to fine (the order of `ConvergenceReport::levels`).
    pub values: Vec<f64>,
    /// Observed order from the three finest levels (None: oscillatory, divergent, or
    /// fewer than three levels).
    pub observed_order: Option<f64>,
    /// Richardson-extrapolated value f0 (None when there is no usable order).
    pub extrapolated: Option<f64>,
    /// |f_i − f0| per level (or the oscillation band when there is no f0).
    pub errors: Vec<f64>,
    /// Safety factor × errors: the error estimate to quote and to compare margins with.
    pub error_estimates: Vec<f64>,
    /// error_estimates / |f0| (or / |f_finest|); None when that is zero.
    pub relative_error_estimates: Vec<Option<f64>>,
    pub safety_factor: f64,
    /// True when the levels are in the asymptotic range (see the module doc).
    pub asymptotic: bool,
    /// Why not asymptotic, or other remarks; empty when all is well.
    pub note: String,
    /// Cell size reaching the target relative error (None: no target or not predictable).
    pub target_h_m: Option<f64>,
}

impl QuantityConvergence {
    /// Error estimate of the finest level's value.
    pub fn finest_error_estimate(&self) -> f64 {
        *self.error_estimates.last().unwrap_or(&f64::NAN)
    }
}

/// Fitted cost model runtime = prefactor · h^−exponent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostFit {
    pub exponent: f64,
    pub prefactor: f64,
}

impl CostFit {
    pub fn runtime(&self, h: f64) -> f64 {
        self.prefactor * h.powf(-self.exponent)
    }
}

/// Which resolution reaches the requested accuracy, at what cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetPrediction {
    /// Requested relative error (0.02 for `--target-error 2%`).
    pub target_error: f64,
    /// Index of the coarsest level of the study whose estimates all meet the target.
    pub met_by_level: Option<usize>,
    /// Predicted cell size reaching the target for every predictable quantity (m).
    pub h_m: Option<f64>,
    /// Predicted run time at `h_m` (s), from the cost fit.
    pub runtime_s: Option<f64>,
    /// Cells relative to the finest level: (h_finest / h)^3.
    pub cells_factor: Option<f64>,
    /// The quantity that needs the finest cells.
    pub limiting_quantity: Option<String>,
    pub note: String,
}

/// The whole study (serialised to convergence.json).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvergenceReport {
    /// Levels, coarse to fine.
    pub levels: Vec<LevelInfo>,
    pub quantities: Vec<QuantityConvergence>,
    pub cost: Option<CostFit>,
    pub target: Option<TargetPrediction>,
    pub notes: Vec<String>,
}

impl ConvergenceReport {
    pub fn quantity(&self, name: &str) -> Option<&QuantityConvergence> {
        self.quantities.iter().find(|q| q.name == name)
    }
    /// Finest-level absolute error estimate per quantity (for `Observation::error_estimate`).
    pub fn finest_error_estimates(&self) -> BTreeMap<String, f64> {
        self.quantities.iter().map(|q| (q.name.clone(), q.finest_error_estimate())).collect()
    }
}

/// ln[(h1^p − h2^p)/(h2^p − h3^p)] with r21 = h1/h2, r32 = h2/h3 (both > 1), stable at p → 0.
fn ln_phi(p: f64, ln21: f64, ln32: f64) -> f64 {
    if p.abs() < 1e-12 {
        return (ln21 / ln32).ln();
    }
    // φ = r32^p (r21^p − 1)/(r32^p − 1)
    p * ln32 + ((p * ln21).exp_m1() / (p * ln32).exp_m1()).ln()
}

/// Observed order p from three levels (h1 > h2 > h3) given R = (f1 − f2)/(f2 − f3) > 0.
/// Bisection on [−60, 60]; returns None when R is out of reach (|p| > 60).
pub fn observed_order(h: [f64; 3], ratio: f64) -> Option<f64> {
    if !(ratio > 0.0 && ratio.is_finite()) {
        return None;
    }
    let ln21 = (h[0] / h[1]).ln();
    let ln32 = (h[1] / h[2]).ln();
    if !(ln21 > 0.0 && ln32 > 0.0) {
        return None;
    }
    let target = ratio.ln();
    let g = |p: f64| ln_phi(p, ln21, ln32) - target;
    let (mut a, mut b) = (-60.0_f64, 60.0_f64);
    let (ga, gb) = (g(a), g(b));
    if !(ga < 0.0 && gb > 0.0) {
        return None;
    }
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if g(m) > 0.0 {
            b = m;
        } else {
            a = m;
        }
        if b - a < 1e-13 {
            break;
        }
    }
    Some(0.5 * (a + b))
}

fn same(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-13 * scale
}

fn analyse(name: &str, h: &[f64], f: &[f64]) -> QuantityConvergence {
    let n = f.len();
    let mut q = QuantityConvergence {
        name: name.to_string(),
        values: f.to_vec(),
        observed_order: None,
        extrapolated: None,
        errors: vec![f64::NAN; n],
        error_estimates: vec![f64::NAN; n],
        relative_error_estimates: vec![None; n],
        safety_factor: FS_OTHER,
        asymptotic: false,
        note: String::new(),
        target_h_m: None,
    };
    let mut notes: Vec<String> = Vec::new();
    if f.iter().any(|v| !v.is_finite()) {
        q.note = "non-finite value at some level".into();
        return q;
    }
    let scale = f.iter().fold(0.0_f64, |m, v| m.max(v.abs())).max(f64::MIN_POSITIVE);
    let fin = f[n - 1];
    let band = |k: usize| {
        let s = &f[n.saturating_sub(k)..];
        let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, u), &v| (l.min(v), u.max(v)));
        0.5 * (hi - lo)
    };
    let mut f0: Option<f64> = None;
    if n == 2 {
        notes.push("two levels only: no observed order; error taken as the difference of the two values".into());
        let d = (f[1] - f[0]).abs();
        q.errors = vec![d, d];
    } else {
        let (f1, f2, f3) = (f[n - 3], f[n - 2], f[n - 1]);
        let hh = [h[n - 3], h[n - 2], h[n - 1]];
        let (e21, e32) = (f2 - f1, f3 - f2);
        if same(f1, f2, scale) && same(f2, f3, scale) {
            notes.push("values identical at the three finest levels: converged to round-off".into());
            f0 = Some(f3);
            q.asymptotic = true;
        } else if same(f2, f3, scale) {
            notes.push(
                "the two finest values agree to round-off while the coarsest differs: order unbounded, not asymptotic"
                    .into(),
            );
            f0 = Some(f3);
        } else {
            let conv_ratio = e32 / e21;
            if conv_ratio < 0.0 {
                notes.push(format!(
                    "oscillatory convergence (convergence ratio {conv_ratio:.3} < 0): no observed order; error from the oscillation band"
                ));
            } else if conv_ratio >= 1.0 && observed_order(hh, e21 / e32).is_none_or(|p| p <= 0.0) {
                notes.push(format!(
                    "diverging (convergence ratio {conv_ratio:.3} ≥ 1): the differences do not shrink with h; refine"
                ));
            } else {
                match observed_order(hh, e21 / e32) {
                    None => notes.push("observed order out of reach (|p| > 60)".into()),
                    Some(p) if p <= 0.0 => {
                        notes.push(format!("observed order p = {p:.3} ≤ 0: not converging; refine"));
                    }
                    Some(p) => {
                        q.observed_order = Some(p);
                        let mut asym = true;
                        if !(P_MIN..=P_MAX).contains(&p) {
                            asym = false;
                            notes.push(format!(
                                "observed order p = {p:.3} outside the plausible range {P_MIN}–{P_MAX}: not in the asymptotic range"
                            ));
                        }
                        if n >= 4 {
                            let (g1, g2, g3) = (f[n - 4], f[n - 3], f[n - 2]);
                            let prev = if same(g2, g3, scale) {
                                None
                            } else {
                                observed_order([h[n - 4], h[n - 3], h[n - 2]], (g1 - g2) / (g2 - g3))
                            };
                            match prev {
                                Some(pp) if ((pp - p) / p).abs() <= 0.25 => {}
                                Some(pp) => {
                                    asym = false;
                                    notes.push(format!("order changes from {pp:.3} to {p:.3} between the finest triples: not asymptotic"));
                                }
                                None => {
                                    asym = false;
                                    notes.push("the coarser triple has no order: not asymptotic".into());
                                }
                            }
                        }
                        q.asymptotic = asym;
                        let pe = p.min(P_MAX);
                        let r32 = hh[1] / hh[2];
                        f0 = Some(f3 + (f3 - f2) / (r32.powf(pe) - 1.0));
                    }
                }
            }
        }
        if f0.is_none() {
            let b = band(3);
            q.errors = f.iter().map(|v| (v - fin).abs() + b).collect();
        }
    }
    if let Some(f0) = f0 {
        q.extrapolated = Some(f0);
        q.errors = f.iter().map(|v| (v - f0).abs()).collect();
    }
    q.safety_factor = if q.asymptotic { FS_ASYMPTOTIC } else { FS_OTHER };
    q.error_estimates = q.errors.iter().map(|e| e * q.safety_factor).collect();
    let denom = if is_margin(name) { 1.0 } else { q.extrapolated.unwrap_or(fin).abs() };
    q.relative_error_estimates =
        q.error_estimates.iter().map(|e| if denom > 0.0 { Some(e / denom) } else { None }).collect();
    q.note = notes.join("; ");
    q
}

/// Name of the worst margin that `fpic run --convergence` studies besides the criterion
/// values and peaks: the margin of the criterion whose *extrapolated* margin is smallest
/// (see [`worst_of_margins`]).
pub const WORST_MARGIN: &str = "margin.worst";

/// Prefix of a criterion's margin 1 − value/limit as a study quantity:
/// "margin.slab.brittle-tension".
pub const MARGIN_PREFIX: &str = "margin.";

/// Study quantity name of the margin of criterion `criterion` ("slab.yield").
pub fn margin_name(criterion: &str) -> String {
    format!("{MARGIN_PREFIX}{criterion}")
}

/// The worst margin from the studies of every criterion's margin: the criterion with the
/// smallest extrapolated margin (the finest value where there is no extrapolation), its
/// values, errors and order under the name [`WORST_MARGIN`]. Estimated per criterion, not
/// as the per-level minimum over criteria: when the worst criterion changes between
/// levels, that minimum jumps from one criterion's error curve to another's and has no
/// observed order even when every criterion converges. None without criterion margins.
pub fn worst_of_margins(qs: &[QuantityConvergence]) -> Option<QuantityConvergence> {
    let best = |q: &QuantityConvergence| q.extrapolated.unwrap_or(*q.values.last().unwrap_or(&f64::NAN));
    let w = qs
        .iter()
        .filter(|q| q.name.starts_with(MARGIN_PREFIX) && q.name != WORST_MARGIN)
        .filter(|q| best(q).is_finite())
        .min_by(|a, b| best(a).total_cmp(&best(b)))?;
    let mut out = w.clone();
    out.name = WORST_MARGIN.into();
    let from = format!("the worst of the extrapolated criterion margins: {}", &w.name[MARGIN_PREFIX.len()..]);
    out.note = if w.note.is_empty() { from } else { format!("{from}; {}", w.note) };
    Some(out)
}

/// Margins ("margin.…") are fractions of their limit already: their "relative" error is the
/// absolute error of the margin (a margin of 0.30 ± 0.02 has relative error 0.02), which
/// stays meaningful where the margin itself is near zero.
pub fn is_margin(name: &str) -> bool {
    name.starts_with("margin.")
}

/// The worst margin of a set of (value, limit) pairs: min of 1 − value/limit; None for none.
pub fn worst_margin(pairs: impl IntoIterator<Item = (f64, f64)>) -> Option<f64> {
    pairs.into_iter().map(|(v, l)| 1.0 - v / l).fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.min(x))))
}

/// Least-squares fit of ln t = ln a − q ln h (levels with t > 0).
fn fit_cost(levels: &[LevelInfo]) -> Option<CostFit> {
    let pts: Vec<(f64, f64)> = levels
        .iter()
        .filter(|l| l.runtime_s > 0.0 && l.runtime_s.is_finite())
        .map(|l| (l.h_m.ln(), l.runtime_s.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    Some(CostFit { exponent: -slope, prefactor: (my - slope * mx).exp() })
}

/// A convergence study over `levels` = (h in m, run time in s, quantity → value).
/// Levels may come in any order (sorted coarse → fine here); quantities missing at some
/// level are left out with a note. `target_error` is relative (0.02 = 2 %).
pub fn convergence_study(
    levels: &[(f64, f64, BTreeMap<String, f64>)],
    target_error: Option<f64>,
) -> Result<ConvergenceReport, String> {
    if levels.len() < 2 {
        return Err(format!("a convergence study needs at least two resolutions, got {}", levels.len()));
    }
    for (h, t, _) in levels {
        if !(h.is_finite() && *h > 0.0) {
            return Err(format!("cell size must be a positive length, got {h}"));
        }
        if !t.is_finite() || *t < 0.0 {
            return Err(format!("run time must be ≥ 0 s, got {t}"));
        }
    }
    if let Some(t) = target_error {
        if !(t.is_finite() && t > 0.0) {
            return Err(format!("target error must be > 0, got {t}"));
        }
    }
    let mut order: Vec<usize> = (0..levels.len()).collect();
    order.sort_by(|&a, &b| levels[b].0.partial_cmp(&levels[a].0).unwrap_or(std::cmp::Ordering::Equal));
    for w in order.windows(2) {
        let (a, b) = (levels[w[0]].0, levels[w[1]].0);
        if (a - b).abs() <= 1e-12 * a {
            return Err(format!("two resolutions have the same cell size {a} m"));
        }
    }
    let lv: Vec<LevelInfo> = order.iter().map(|&i| LevelInfo { h_m: levels[i].0, runtime_s: levels[i].1 }).collect();
    let h: Vec<f64> = lv.iter().map(|l| l.h_m).collect();
    let mut notes = Vec::new();
    let mut names: Vec<String> = levels[order[0]].2.keys().cloned().collect();
    names.retain(|n| {
        let all = order.iter().all(|&i| levels[i].2.contains_key(n));
        if !all {
            notes.push(format!("`{n}` is missing at some resolution: left out"));
        }
        all
    });
    for &i in &order[1..] {
        for k in levels[i].2.keys() {
            if !levels[order[0]].2.contains_key(k) && !notes.iter().any(|n| n.contains(&format!("`{k}`"))) {
                notes.push(format!("`{k}` is missing at some resolution: left out"));
            }
        }
    }
    let mut quantities: Vec<QuantityConvergence> = names
        .iter()
        .map(|n| {
            let f: Vec<f64> = order.iter().map(|&i| levels[i].2[n]).collect();
            analyse(n, &h, &f)
        })
        .collect();
    if !quantities.iter().any(|q| q.name == WORST_MARGIN) {
        if let Some(w) = worst_of_margins(&quantities) {
            quantities.push(w);
        }
    }
    let cost = fit_cost(&lv);
    let target = target_error.map(|te| predict(te, &h, &mut quantities, cost.as_ref()));
    Ok(ConvergenceReport { levels: lv, quantities, cost, target, notes })
}

fn predict(te: f64, h: &[f64], qs: &mut [QuantityConvergence], cost: Option<&CostFit>) -> TargetPrediction {
    let n = h.len();
    let met_by_level = (0..n).find(|&i| qs.iter().all(|q| q.relative_error_estimates[i].is_some_and(|e| e <= te)));
    let mut notes = Vec::new();
    let mut h_need = f64::INFINITY;
    let mut limiting = None;
    for q in qs.iter_mut() {
        let fin_ok = q.relative_error_estimates[n - 1].is_some_and(|e| e <= te);
        let (Some(p), Some(f0)) = (q.observed_order, q.extrapolated) else {
            if !fin_ok {
                notes.push(format!("`{}`: no error model (no observed order): not predictable", q.name));
            }
            continue;
        };
        let pe = p.min(P_MAX);
        let c = (q.values[n - 1] - f0) / h[n - 1].powf(pe);
        let scale = if is_margin(&q.name) { 1.0 } else { f0.abs() };
        if scale == 0.0 {
            notes.push(format!("`{}`: extrapolated value is zero, relative error undefined", q.name));
            continue;
        }
        let hq = if c == 0.0 { f64::INFINITY } else { (te * scale / (q.safety_factor * c.abs())).powf(1.0 / pe) };
        q.target_h_m = Some(hq).filter(|v| v.is_finite());
        if hq < h_need {
            h_need = hq;
            limiting = Some(q.name.clone());
        }
    }
    let h_m = if h_need.is_finite() { Some(h_need) } else { None };
    let runtime_s = match (h_m, cost) {
        (Some(hm), Some(c)) => Some(c.runtime(hm)),
        _ => None,
    };
    if cost.is_none() {
        notes.push("no cost fit (run times missing)".into());
    }
    TargetPrediction {
        target_error: te,
        met_by_level,
        h_m,
        runtime_s,
        cells_factor: h_m.map(|hm| (h[n - 1] / hm).powi(3)),
        limiting_quantity: limiting,
        note: notes.join("; "),
    }
}

/// The quantities of one run that a convergence study follows: every criterion value by
/// its name ("slab.yield"), its margin ("margin.slab.yield", from which the study takes
/// the worst margin) and every peak ("peaks.temperature_K", …).
pub fn quantities_of(doc: &super::VerdictDoc) -> BTreeMap<String, f64> {
    let mut q: BTreeMap<String, f64> = doc.criteria.iter().map(|c| (c.name.clone(), c.value)).collect();
    for c in &doc.criteria {
        if let Some(m) = worst_margin([(c.value, c.limit)]) {
            q.insert(margin_name(&c.name), m);
        }
    }
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(&doc.peaks) {
        for (k, v) in m {
            if let Some(x) = v.as_f64() {
                q.insert(format!("peaks.{k}"), x);
            }
        }
    }
    q
}

/// Give the criteria of `doc` (the run at the finest resolution of the study) the
/// finest-level error estimates of `report` and judge them again: statuses ("inconclusive:
/// refine" where |margin| < its error), order and verdict level.
pub fn apply_to_verdict(doc: &mut super::VerdictDoc, report: &ConvergenceReport) {
    let est = report.finest_error_estimates();
    let obs: Vec<super::Observation> = doc
        .criteria
        .iter()
        .map(|c| super::Observation {
            kind: c.kind,
            body: c.body.clone(),
            material: c.material.clone(),
            value: c.value,
            limit: c.limit,
            location: c.location,
            time_s: c.time_s,
            pulse: c.pulse,
            // A non-finite estimate (no usable study) makes the criterion inconclusive.
            error_estimate: est.get(&c.name).copied().or(c.error_estimate),
        })
        .collect();
    let v = super::evaluate(&obs);
    doc.verdict = v.level;
    doc.verdict_best_estimate = v.best_estimate;
    doc.conclusive = v.conclusive();
    doc.criteria = v.criteria;
}

/// The default resolutions of `fpic run --convergence` from the scene's cell size h:
/// h, h/√2, h/2 (each step doubles the cell count in 3D approximately ×2.8).
pub fn default_resolutions(h: f64) -> [f64; 3] {
    [h, h / std::f64::consts::SQRT_2, 0.5 * h]
}

/// A study from the verdicts of runs at several resolutions (cell size `numerics.dx_m`,
/// run time `numerics.runtime_s`, quantities from [`quantities_of`]).
pub fn study_from_docs(docs: &[super::VerdictDoc], target_error: Option<f64>) -> Result<ConvergenceReport, String> {
    let levels: Vec<(f64, f64, BTreeMap<String, f64>)> =
        docs.iter().map(|d| (d.numerics.dx_m, d.numerics.runtime_s, quantities_of(d))).collect();
    convergence_study(&levels, target_error)
}

/// Plot of the relative error estimate of every quantity (the absolute error for margins,
/// see [`is_margin`]) against run time (log–log), with the target error and the predicted
/// point; PNG + PDF (or SVG by extension). Of the margins only the worst is drawn (each
/// criterion's margin has the error curve of its value, already drawn, over its limit).
pub fn write_convergence_plot(report: &ConvergenceReport, png: &Path, pdf_or_svg: &Path) -> Result<(), String> {
    use super::plot::{draw_loglog, svg_figure, write_outputs, Series};
    // the worst margin and the peak temperature first: they lead the legend
    let rank = |n: &str| match n {
        WORST_MARGIN => 0,
        "peak.temperature_K" | "peaks.temperature_K" => 1,
        _ => 2,
    };
    let mut shown: Vec<&QuantityConvergence> =
        report.quantities.iter().filter(|q| !is_margin(&q.name) || q.name == WORST_MARGIN).collect();
    shown.sort_by_key(|q| rank(&q.name));
    let mut series: Vec<Series> = shown
        .into_iter()
        .map(|q| Series {
            label: format!(
                "{}{}{}",
                q.name,
                if is_margin(&q.name) { " (absolute)" } else { "" },
                q.observed_order.map(|p| format!(" (p = {p:.2})")).unwrap_or_default()
            ),
            points: report
                .levels
                .iter()
                .zip(&q.relative_error_estimates)
                .filter_map(|(l, e)| e.map(|e| (l.runtime_s, e)))
                .collect(),
            dashed: !q.asymptotic,
        })
        .collect();
    let mut hl = Vec::new();
    if let Some(t) = &report.target {
        hl.push((t.target_error, format!("target {:.3} %", 100.0 * t.target_error)));
        if let Some(rt) = t.runtime_s {
            series.push(Series { label: "predicted".into(), points: vec![(rt, t.target_error)], dashed: false });
        }
    }
    let svg = svg_figure(800, 560, |a| {
        draw_loglog(
            a,
            "Discretisation error against run time",
            "run time (s)",
            "relative error estimate (-)",
            &series,
            &hl,
        )
    })?;
    write_outputs(&svg, png, pdf_or_svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(hs: &[f64], f: impl Fn(f64) -> f64, target: Option<f64>) -> ConvergenceReport {
        let levels: Vec<_> =
            hs.iter().map(|&h| (h, 1e-6 * h.powf(-4.0), BTreeMap::from([("q".to_string(), f(h))]))).collect();
        convergence_study(&levels, target).unwrap()
    }

    #[test]
    fn recovers_order_and_limit_with_ratio_sqrt2() {
        let s2 = 2f64.sqrt();
        let r = study(&[1e-3, 1e-3 / s2, 0.5e-3], |h| 3000.0 + 2e9 * h * h, None);
        let q = r.quantity("q").unwrap();
        assert!((q.observed_order.unwrap() - 2.0).abs() < 1e-7, "{:?}", q.observed_order);
        assert!((q.extrapolated.unwrap() - 3000.0).abs() < 1e-7);
        assert!(q.asymptotic, "{}", q.note);
        assert!((q.errors[2] - 2e9 * 0.25e-6).abs() < 1e-6);
        assert_eq!(q.safety_factor, FS_ASYMPTOTIC);
    }

    #[test]
    fn recovers_order_with_unequal_ratios() {
        for p in [0.7, 1.0, 1.5, 2.0, 3.3] {
            let r = study(&[1.0, 0.6, 0.25], |h| -5.0 + 0.8 * h.powf(p), None);
            let q = r.quantity("q").unwrap();
            assert!((q.observed_order.unwrap() - p).abs() < 1e-7, "p {p}: {:?}", q.observed_order);
            assert!((q.extrapolated.unwrap() + 5.0).abs() < 1e-8);
        }
    }

    #[test]
    fn oscillatory_is_flagged() {
        let levels = vec![
            (1.0, 1.0, BTreeMap::from([("q".to_string(), 10.0)])),
            (0.5, 8.0, BTreeMap::from([("q".to_string(), 9.0)])),
            (0.25, 64.0, BTreeMap::from([("q".to_string(), 9.5)])),
        ];
        let r = convergence_study(&levels, None).unwrap();
        let q = r.quantity("q").unwrap();
        assert!(!q.asymptotic);
        assert!(q.observed_order.is_none());
        assert!(q.note.contains("oscillatory"), "{}", q.note);
        // band ½(10 − 9) = 0.5 at the finest level, × Fs = 3.
        assert!((q.error_estimates[2] - 1.5).abs() < 1e-12);
    }

    #[test]
    fn implausible_order_is_flagged() {
        let r = study(&[1.0, 0.5, 0.25], |h| 1.0 + h.powi(6), None);
        let q = r.quantity("q").unwrap();
        assert!((q.observed_order.unwrap() - 6.0).abs() < 1e-6);
        assert!(!q.asymptotic && q.note.contains("plausible"));
        // Pre-asymptotic mix of orders: p = 1.94 from the coarse triple, 1.37 from the fine.
        let r = study(&[1.0, 0.5, 0.25, 0.125], |h| 1.0 + h + h * h * h, None);
        let q = r.quantity("q").unwrap();
        assert!((q.observed_order.unwrap() - 1.3738148365523308).abs() < 1e-9);
        assert!(!q.asymptotic && q.note.contains("changes"), "{}", q.note);
        assert_eq!(q.safety_factor, FS_OTHER);
    }

    #[test]
    fn cost_fit_and_target_prediction() {
        // f = 100 (1 + h²), runtime = 1e-6 h^-4.
        let r = study(&[1.0, 0.5, 0.25], |h| 100.0 * (1.0 + h * h), Some(0.01));
        let c = r.cost.as_ref().unwrap();
        assert!((c.exponent - 4.0).abs() < 1e-9);
        let t = r.target.as_ref().unwrap();
        // Fs h² ≤ 0.01 → h = sqrt(0.01 / 1.25).
        let h = (0.01f64 / 1.25).sqrt();
        assert!((t.h_m.unwrap() - h).abs() < 1e-8, "{:?}", t.h_m);
        assert!((t.runtime_s.unwrap() - 1e-6 * h.powi(-4)).abs() < 1e-6);
        assert_eq!(t.met_by_level, None);
        let r = study(&[1.0, 0.5, 0.25], |h| 100.0 * (1.0 + h * h), Some(0.1));
        assert_eq!(r.target.unwrap().met_by_level, Some(2));
    }

    #[test]
    fn margins_carry_absolute_errors() {
        // margin m(h) = 0.01 + 0.4 h²: near zero, so its relative error would be huge; the
        // margin's error is quoted in units of the limit.
        let levels: Vec<_> = [1.0, 0.5, 0.25]
            .iter()
            .map(|&h| (h, 1.0 / (h * h * h), BTreeMap::from([(WORST_MARGIN.to_string(), 0.01 + 0.4 * h * h)])))
            .collect();
        let r = convergence_study(&levels, Some(0.02)).unwrap();
        let q = r.quantity(WORST_MARGIN).unwrap();
        assert!((q.observed_order.unwrap() - 2.0).abs() < 1e-9);
        let e = q.errors[2];
        assert!((e - 0.4 * 0.0625).abs() < 1e-12);
        assert_eq!(q.relative_error_estimates[2], Some(q.error_estimates[2]));
        // 1.25 · 0.4 h² ≤ 0.02 → h = 0.2
        assert!((q.target_h_m.unwrap() - 0.2).abs() < 1e-9, "{:?}", q.target_h_m);
        assert_eq!(worst_margin([(1.0, 4.0), (3.0, 4.0), (1.0, 2.0)]), Some(0.25));
        assert_eq!(worst_margin(std::iter::empty()), None);
    }

    #[test]
    fn worst_margin_is_the_worst_extrapolated_criterion() {
        // margin a = 0.10 + 0.4 h², margin b = 0.20 − 0.3 h²: b is the smaller at h = 1
        // and 0.5, a at 0.25, so the per-level minimum (−0.1, 0.125, 0.125) has no order;
        // per criterion, a extrapolates to 0.10 < 0.20 and is the worst.
        let levels: Vec<_> = [1.0, 0.5, 0.25]
            .iter()
            .map(|&h: &f64| {
                let m = BTreeMap::from([
                    (margin_name("s.a"), 0.10 + 0.4 * h * h),
                    (margin_name("s.b"), 0.20 - 0.3 * h * h),
                ]);
                (h, 1.0 / (h * h * h), m)
            })
            .collect();
        let r = convergence_study(&levels, None).unwrap();
        let w = r.quantity(WORST_MARGIN).unwrap();
        let a = r.quantity("margin.s.a").unwrap();
        assert!((w.observed_order.unwrap() - 2.0).abs() < 1e-9);
        assert!((w.extrapolated.unwrap() - 0.10).abs() < 1e-12);
        assert_eq!((&w.values, &w.error_estimates), (&a.values, &a.error_estimates));
        assert!(w.asymptotic && w.note.contains("s.a"), "{}", w.note);
        assert!(w.error_estimates[0] > w.error_estimates[1] && w.error_estimates[1] > w.error_estimates[2]);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(convergence_study(&[], None).is_err());
        let l = vec![(1.0, 1.0, BTreeMap::new()), (1.0, 2.0, BTreeMap::new())];
        assert!(convergence_study(&l, None).is_err());
        let l = vec![(1.0, 1.0, BTreeMap::new()), (-1.0, 2.0, BTreeMap::new())];
        assert!(convergence_study(&l, None).is_err());
    }

    #[test]
    fn plot_is_written() {
        let dir = std::env::temp_dir().join(format!("fpic-conv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = study(&[1.0, 0.5, 0.25], |h| 100.0 * (1.0 + h * h), Some(0.01));
        write_convergence_plot(&r, &dir.join("c.png"), &dir.join("c.pdf")).unwrap();
        assert!(std::fs::read(dir.join("c.pdf")).unwrap().starts_with(b"%PDF"));
        assert!(std::fs::metadata(dir.join("c.png")).unwrap().len() > 1000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
