//! The verdict: safety criteria, margins and their error estimates (issue 8).
//!
//! The stepper reduces every criterion to one [`Observation`] per body: the worst ratio
//! value/limit over space and time (see [`Tracker`]). [`evaluate`] turns observations
//! into a [`Verdict`]: margin = 1 − value/limit, a status per criterion ("passed",
//! "failed", or "inconclusive: refine" when |margin| is smaller than the margin's error
//! estimate), ordered worst first, and the level:
//! `failure` if any failure criterion is not passed, else `plastic` if yield is not
//! passed, else `elastic`. An inconclusive criterion counts as crossed for the level
//! (the conservative reading an engineer can defend); [`Verdict::best_estimate`] is the
//! level from the values alone. [`VerdictDoc`] is the verdict.json of issue 2.
//!
//! Decoupled from the solver: only plain data (values, limits, materials) comes in.

pub mod convergence;
pub mod plot;

use crate::material::{Material, Phase};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Margins within this distance of zero count as "at the limit", i.e. crossed: after a
/// radial return (Wilkins) σ_vm sits at Y to round-off, and such a particle has yielded.
pub const AT_LIMIT_EPS: f64 = 1e-9;

/// Verdict level, ordered elastic < plastic < failure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    Elastic,
    Plastic,
    Failure,
}

impl Level {
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Elastic => "elastic",
            Level::Plastic => "plastic",
            Level::Failure => "failure",
        }
    }
}

impl std::fmt::Display for Level {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Level {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "elastic" => Ok(Level::Elastic),
            "plastic" => Ok(Level::Plastic),
            "failure" => Ok(Level::Failure),
            other => Err(format!("unknown verdict level `{other}`, expected one of `elastic`, `plastic`, `failure`")),
        }
    }
}

/// One safety criterion. Value and limit of each (SI units) are documented per variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CriterionKind {
    /// Von Mises stress σ_vm (Pa) against Y(T) / yield_safety_factor. Plastic, not failure.
    Yield,
    /// Brittle fracture in tension: equivalent stress (Pa) against tensile strength(T) /
    /// fracture_safety_factor.
    BrittleTension,
    /// Brittle fracture in compression: |most compressive principal stress| (Pa) against
    /// compressive strength(T) / fracture_safety_factor.
    BrittleCompression,
    /// Temperature (K) against the solid limit: melting, or sublimation for graphite.
    Melting,
    /// Temperature (K) of a liquid (lithium) against its boiling temperature.
    Boiling,
    /// Temperature (K) against the user cap `max_temperature` (oxidation, outgassing).
    TemperatureCap,
    /// Specific pore volume (m³/kg) against the critical one (Kanel et al. 1996 model).
    Porosity,
    /// Number of fractured particles against 1 (any fractured particle fails).
    Fractured,
    /// Accumulated equivalent plastic strain over the pulse train (-) against
    /// `max_plastic_strain`.
    Ratcheting,
    /// Alternating stress amplitude (Pa) over the pulse train against `endurance_limit`.
    Fatigue,
}

impl CriterionKind {
    pub const ALL: [CriterionKind; 10] = [
        CriterionKind::Yield,
        CriterionKind::BrittleTension,
        CriterionKind::BrittleCompression,
        CriterionKind::Melting,
        CriterionKind::Boiling,
        CriterionKind::TemperatureCap,
        CriterionKind::Porosity,
        CriterionKind::Fractured,
        CriterionKind::Ratcheting,
        CriterionKind::Fatigue,
    ];

    /// The level a crossing of this criterion implies: `Plastic` for yield, else `Failure`.
    pub fn severity(self) -> Level {
        match self {
            CriterionKind::Yield => Level::Plastic,
            _ => Level::Failure,
        }
    }

    /// Name used in verdict.json, sweep.csv and the report ("brittle-tension").
    pub fn as_str(self) -> &'static str {
        match self {
            CriterionKind::Yield => "yield",
            CriterionKind::BrittleTension => "brittle-tension",
            CriterionKind::BrittleCompression => "brittle-compression",
            CriterionKind::Melting => "melting",
            CriterionKind::Boiling => "boiling",
            CriterionKind::TemperatureCap => "temperature-cap",
            CriterionKind::Porosity => "porosity",
            CriterionKind::Fractured => "fractured",
            CriterionKind::Ratcheting => "ratcheting",
            CriterionKind::Fatigue => "fatigue",
        }
    }

    /// SI unit of value and limit, for tables.
    pub fn unit(self) -> &'static str {
        match self {
            CriterionKind::Yield
            | CriterionKind::BrittleTension
            | CriterionKind::BrittleCompression
            | CriterionKind::Fatigue => "Pa",
            CriterionKind::Melting | CriterionKind::Boiling | CriterionKind::TemperatureCap => "K",
            CriterionKind::Porosity => "m3/kg",
            CriterionKind::Fractured => "particles",
            CriterionKind::Ratcheting => "-",
        }
    }
}

impl std::fmt::Display for CriterionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn default_max_plastic_strain() -> f64 {
    DEFAULT_MAX_PLASTIC_STRAIN
}

/// Default ratcheting limit: 0.2 % accumulated plastic strain. This is the permanent
/// strain by which engineering yield is defined (the 0.2 % proof stress R_p0.2,
/// ISO 6892-1): a target that accumulates more over the simulated train has visibly and
/// permanently deformed, and would keep doing so pulse after pulse. Design codes for a
/// whole life allow more (ASME BPVC III-5 strain limits, of order 1 % membrane [verify]);
/// the simulated train is only a few pulses of months of operation, so the default is the
/// stricter one. Override with `max_plastic_strain`.
pub const DEFAULT_MAX_PLASTIC_STRAIN: f64 = 0.002;

/// The target's `[criteria]` table (SI values; the scene reader adds unit parsing).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriteriaSpec {
    /// Divides the yield strength: yield when σ_vm > Y(T)/factor. Default 1.0.
    #[serde(default = "one")]
    pub yield_safety_factor: f64,
    /// Divides tensile and compressive strengths for brittle fracture. Default 1.0.
    #[serde(default = "one")]
    pub fracture_safety_factor: f64,
    /// User temperature cap (K), e.g. an oxidation or outgassing limit. Default: none.
    #[serde(default)]
    pub max_temperature: Option<f64>,
    /// Critical specific pore volume (m³/kg). Default: the material's `KanelSpec.vp_crit`.
    #[serde(default)]
    pub max_porosity: Option<f64>,
    /// Ratcheting limit on accumulated plastic strain over the train (-). Default 0.002,
    /// see [`DEFAULT_MAX_PLASTIC_STRAIN`].
    #[serde(default = "default_max_plastic_strain")]
    pub max_plastic_strain: f64,
    /// Endurance limit for the alternating stress amplitude (Pa). Default: none (no
    /// fatigue criterion).
    #[serde(default)]
    pub endurance_limit: Option<f64>,
    /// Solid bodies must stay solid: melting (or sublimation) is a failure. Default true;
    /// false drops the melting criterion (e.g. a dump allowed to melt locally).
    #[serde(default = "yes")]
    pub melting_must_stay_solid: bool,
}

impl Default for CriteriaSpec {
    fn default() -> Self {
        CriteriaSpec {
            yield_safety_factor: 1.0,
            fracture_safety_factor: 1.0,
            max_temperature: None,
            max_porosity: None,
            max_plastic_strain: DEFAULT_MAX_PLASTIC_STRAIN,
            endurance_limit: None,
            melting_must_stay_solid: true,
        }
    }
}

impl CriteriaSpec {
    /// Check the settings; every problem in one message list.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut e = Vec::new();
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !pos(self.yield_safety_factor) {
            e.push(format!("criteria.yield_safety_factor must be > 0, got {}", self.yield_safety_factor));
        }
        if !pos(self.fracture_safety_factor) {
            e.push(format!("criteria.fracture_safety_factor must be > 0, got {}", self.fracture_safety_factor));
        }
        if !pos(self.max_plastic_strain) {
            e.push(format!("criteria.max_plastic_strain must be > 0, got {}", self.max_plastic_strain));
        }
        for (n, v) in [
            ("max_temperature", self.max_temperature),
            ("max_porosity", self.max_porosity),
            ("endurance_limit", self.endurance_limit),
        ] {
            if let Some(v) = v {
                if !pos(v) {
                    e.push(format!("criteria.{n} must be > 0, got {v}"));
                }
            }
        }
        if e.is_empty() {
            Ok(())
        } else {
            Err(e)
        }
    }

    /// The criteria that apply to a body of `material`, in [`CriterionKind::ALL`] order.
    pub fn applicable(&self, material: &Material) -> Vec<CriterionKind> {
        CriterionKind::ALL.into_iter().filter(|&k| self.limit(k, material, 300.0).is_some()).collect()
    }

    /// The limit of criterion `kind` for `material` at temperature `t` (K), in the unit of
    /// [`CriterionKind::unit`]; `None` when the criterion does not apply (no data, or
    /// not asked for). The stepper compares value against this at each particle.
    pub fn limit(&self, kind: CriterionKind, material: &Material, t: f64) -> Option<f64> {
        let solid = material.phase == Phase::Solid;
        match kind {
            CriterionKind::Yield => {
                if !solid || material.strength.is_none() {
                    return None;
                }
                material.yield_strength.as_ref().map(|y| y.at(t) / self.yield_safety_factor)
            }
            CriterionKind::BrittleTension => {
                if !solid || !material.brittle {
                    return None;
                }
                material.tensile_strength.as_ref().map(|s| s.at(t) / self.fracture_safety_factor)
            }
            CriterionKind::BrittleCompression => {
                if !solid || !material.brittle {
                    return None;
                }
                material.compressive_strength.as_ref().map(|s| s.at(t) / self.fracture_safety_factor)
            }
            CriterionKind::Melting => {
                if !solid || !self.melting_must_stay_solid {
                    return None;
                }
                material.solid_limit_temperature()
            }
            CriterionKind::Boiling => {
                if material.phase != Phase::Liquid {
                    return None;
                }
                material.boiling_temperature
            }
            CriterionKind::TemperatureCap => self.max_temperature,
            CriterionKind::Porosity => {
                let d = material.damage.as_ref()?;
                Some(self.max_porosity.unwrap_or(d.vp_crit))
            }
            CriterionKind::Fractured => material.damage.as_ref().map(|_| 1.0),
            CriterionKind::Ratcheting => {
                if !solid || material.strength.is_none() || material.yield_strength.is_none() {
                    return None;
                }
                Some(self.max_plastic_strain)
            }
            CriterionKind::Fatigue => {
                if !solid {
                    return None;
                }
                self.endurance_limit
            }
        }
    }
}

/// The worst value over space and time of one criterion in one body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub kind: CriterionKind,
    pub body: String,
    pub material: String,
    /// Value at the worst point (unit of `kind`).
    pub value: f64,
    /// Limit at the worst point (it may depend on the local temperature).
    pub limit: f64,
    /// Where (m).
    pub location: [f64; 3],
    /// When (s, from the start of the run).
    pub time_s: f64,
    /// In which pulse (0-based).
    pub pulse: usize,
    /// Absolute error estimate of `value` (unit of `kind`), from a convergence study
    /// (Richardson, with its safety factor); None when not estimated.
    pub error_estimate: Option<f64>,
}

impl Observation {
    /// value / limit, the quantity maximised over space and time.
    pub fn ratio(&self) -> f64 {
        self.value / self.limit
    }
}

/// Keeps the worst observation per (kind, body), for the stepper. Ties are broken by
/// (time, location) so that the result does not depend on the order of offers, hence not
/// on the thread count; [`Tracker::merge`] combines per-thread trackers.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    worst: BTreeMap<(CriterionKind, String), Observation>,
}

fn worse(a: &Observation, b: &Observation) -> bool {
    // Is `a` worse than `b`? Larger ratio; NaN is worst; ties: earlier, then smaller location.
    let (ra, rb) = (a.ratio(), b.ratio());
    match (ra.is_nan(), rb.is_nan()) {
        (true, false) => return true,
        (false, true) => return false,
        _ => {}
    }
    if ra != rb && !(ra.is_nan() && rb.is_nan()) {
        return ra > rb;
    }
    if a.time_s != b.time_s {
        return a.time_s < b.time_s;
    }
    a.location.partial_cmp(&b.location) == Some(std::cmp::Ordering::Less)
}

impl Tracker {
    pub fn new() -> Self {
        Self::default()
    }
    /// Offer a candidate; kept when worse than the current one of its (kind, body).
    pub fn offer(&mut self, obs: Observation) {
        let key = (obs.kind, obs.body.clone());
        match self.worst.get(&key) {
            Some(cur) if !worse(&obs, cur) => {}
            _ => {
                self.worst.insert(key, obs);
            }
        }
    }
    /// Combine another tracker (order-independent).
    pub fn merge(&mut self, other: Tracker) {
        for (_, o) in other.worst {
            self.offer(o);
        }
    }
    /// The observations, by (kind, body).
    pub fn observations(&self) -> Vec<Observation> {
        self.worst.values().cloned().collect()
    }
}

/// Status of one criterion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Status {
    #[serde(rename = "passed")]
    Passed,
    #[serde(rename = "failed")]
    Failed,
    #[serde(rename = "inconclusive: refine")]
    Inconclusive,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Passed => "passed",
            Status::Failed => "failed",
            Status::Inconclusive => "inconclusive: refine",
        }
    }
}

/// One criterion in verdict.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriterionResult {
    /// "<body>.<kind>", e.g. "slab.yield" (the sweep.csv column prefix).
    pub name: String,
    pub value: f64,
    pub limit: f64,
    /// 1 − value/limit.
    pub margin: f64,
    /// True only for status "passed".
    pub passed: bool,
    #[serde(rename = "where")]
    pub location: [f64; 3],
    pub time_s: f64,
    pub pulse: usize,
    pub status: Status,
    pub kind: CriterionKind,
    pub body: String,
    pub material: String,
    /// Absolute error estimate of `value`.
    pub error_estimate: Option<f64>,
    /// Error estimate of the margin: error_estimate / |limit|.
    pub margin_error: Option<f64>,
    /// The level this criterion implies when crossed.
    pub severity: Level,
}

/// The verdict over all criteria.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// The level, counting inconclusive criteria as crossed.
    pub level: Level,
    /// The level from the values alone (inconclusive counted by their margin's sign).
    pub best_estimate: Level,
    /// Criteria, worst (smallest margin) first.
    pub criteria: Vec<CriterionResult>,
}

impl Verdict {
    /// True when no criterion is inconclusive.
    pub fn conclusive(&self) -> bool {
        self.criteria.iter().all(|c| c.status != Status::Inconclusive)
    }
    /// Exit code for `--fail-on`, see [`exit_code`].
    pub fn exit_code(&self, fail_on: Option<Level>) -> i32 {
        exit_code(self.level, fail_on)
    }
}

/// Margin, margin error and status of one observation.
pub fn judge(value: f64, limit: f64, error_estimate: Option<f64>) -> (f64, Option<f64>, Status) {
    let margin = 1.0 - value / limit;
    let merr = error_estimate.map(|e| e.abs() / limit.abs());
    if !margin.is_finite() {
        return (margin, merr, Status::Failed);
    }
    if let Some(me) = merr {
        if margin.abs() < me || !me.is_finite() {
            return (margin, merr, Status::Inconclusive);
        }
    }
    let st = if margin > AT_LIMIT_EPS { Status::Passed } else { Status::Failed };
    (margin, merr, st)
}

/// Evaluate observations into a verdict: margins, statuses, worst first, the level.
pub fn evaluate(obs: &[Observation]) -> Verdict {
    let mut criteria: Vec<CriterionResult> = obs
        .iter()
        .map(|o| {
            let (margin, margin_error, status) = judge(o.value, o.limit, o.error_estimate);
            CriterionResult {
                name: if o.body.is_empty() { o.kind.as_str().to_string() } else { format!("{}.{}", o.body, o.kind) },
                value: o.value,
                limit: o.limit,
                margin,
                passed: status == Status::Passed,
                location: o.location,
                time_s: o.time_s,
                pulse: o.pulse,
                status,
                kind: o.kind,
                body: o.body.clone(),
                material: o.material.clone(),
                error_estimate: o.error_estimate,
                margin_error,
                severity: o.kind.severity(),
            }
        })
        .collect();
    // Worst first: NaN margins first, then ascending margin; ties by kind, then body.
    criteria.sort_by(|a, b| {
        let key = |c: &CriterionResult| if c.margin.is_nan() { f64::NEG_INFINITY } else { c.margin };
        key(a)
            .partial_cmp(&key(b))
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.kind.cmp(&b.kind))
            .then(a.body.cmp(&b.body))
    });
    let mut level = Level::Elastic;
    let mut best = Level::Elastic;
    for c in &criteria {
        if c.status != Status::Passed {
            level = level.max(c.severity);
        }
        let crossed = c.status == Status::Failed || (c.status == Status::Inconclusive && c.margin <= AT_LIMIT_EPS);
        if crossed {
            best = best.max(c.severity);
        }
    }
    Verdict { level, best_estimate: best, criteria }
}

/// `--fail-on LEVEL`: 1 when the verdict is at or above `fail_on`, else 0.
pub fn exit_code(verdict: Level, fail_on: Option<Level>) -> i32 {
    match fail_on {
        Some(f) if verdict >= f => 1,
        _ => 0,
    }
}

/// The criteria as a text table, worst first (as in verdict.json): criterion, value, limit,
/// unit, margin, status, where (mm), time (µs), pulse. With `ansi`, the status is coloured
/// (green passed, red failed, yellow inconclusive) for a terminal.
pub fn format_table(criteria: &[CriterionResult], ansi: bool) -> String {
    let head = ["criterion", "value", "limit", "unit", "margin", "status", "where (mm)", "time (µs)", "pulse"];
    let rows: Vec<[String; 9]> = criteria
        .iter()
        .map(|c| {
            let err = c.margin_error.map(|e| format!(" ± {e:.3}")).unwrap_or_default();
            [
                c.name.clone(),
                format!("{:.4e}", c.value),
                format!("{:.4e}", c.limit),
                c.kind.unit().to_string(),
                format!("{:+.4}{err}", c.margin),
                c.status.as_str().to_string(),
                format!("{:.2}, {:.2}, {:.2}", 1e3 * c.location[0], 1e3 * c.location[1], 1e3 * c.location[2]),
                format!("{:.3}", 1e6 * c.time_s),
                c.pulse.to_string(),
            ]
        })
        .collect();
    let mut w: Vec<usize> = head.iter().map(|h| h.chars().count()).collect();
    for r in &rows {
        for (i, x) in r.iter().enumerate() {
            w[i] = w[i].max(x.chars().count());
        }
    }
    let pad = |s: &str, n: usize| format!("{s}{}", " ".repeat(n.saturating_sub(s.chars().count())));
    let mut out = head.iter().enumerate().map(|(i, h)| pad(h, w[i])).collect::<Vec<_>>().join("  ");
    out = out.trim_end().to_string() + "\n";
    for (r, c) in rows.iter().zip(criteria) {
        let cells: Vec<String> = r
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let t = pad(x, w[i]);
                if ansi && i == 5 {
                    let code = match c.status {
                        Status::Passed => "32",
                        Status::Failed => "31",
                        Status::Inconclusive => "33",
                    };
                    format!("\x1b[{code}m{t}\x1b[0m")
                } else {
                    t
                }
            })
            .collect();
        out += cells.join("  ").trim_end();
        out.push('\n');
    }
    out
}

/// Peaks over the whole run (SI).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Peaks {
    #[serde(rename = "temperature_K")]
    pub temperature_k: f64,
    #[serde(rename = "specific_energy_J_per_kg")]
    pub specific_energy_j_per_kg: f64,
    #[serde(rename = "pressure_Pa")]
    pub pressure_pa: f64,
    #[serde(rename = "von_mises_Pa")]
    pub von_mises_pa: f64,
    #[serde(rename = "max_principal_stress_Pa")]
    pub max_principal_stress_pa: f64,
    pub plastic_strain: f64,
    /// Specific pore volume (m³/kg).
    pub porosity: f64,
}

/// Energy accounting.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Energy {
    #[serde(rename = "beam_deposited_J")]
    pub beam_deposited_j: f64,
    /// |E_final − E_initial − deposited − boundary work| / deposited.
    pub balance_error_relative: f64,
}

/// Per-pulse peaks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PulseSummary {
    pub pulse: usize,
    #[serde(rename = "peak_temperature_K")]
    pub peak_temperature_k: f64,
    #[serde(rename = "max_von_mises_Pa")]
    pub max_von_mises_pa: f64,
    #[serde(rename = "max_principal_stress_Pa")]
    pub max_principal_stress_pa: f64,
    /// Accumulated equivalent plastic strain at the end of the pulse (-).
    pub plastic_strain: f64,
    pub max_porosity: f64,
    /// Wall-clock time the pulse's dynamic phase took to compute (s; 0 for pulses taken
    /// from the steady-state extrapolation): the "time the phase took" of issue 7.
    pub phase_time_s: f64,
}

/// Numerics of the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Numerics {
    pub cells: [usize; 3],
    pub dx_m: f64,
    pub steps: u64,
    pub runtime_s: f64,
    pub threads: usize,
    pub ranks: usize,
}

/// verdict.json (issue 2's shape; SI units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerdictDoc {
    pub scene: String,
    pub verdict: Level,
    /// Level from the values alone, ignoring error estimates.
    pub verdict_best_estimate: Level,
    /// False when any criterion is "inconclusive: refine".
    pub conclusive: bool,
    pub criteria: Vec<CriterionResult>,
    pub peaks: Peaks,
    pub energy: Energy,
    pub pulses: Vec<PulseSummary>,
    pub modules: BTreeMap<String, bool>,
    pub numerics: Numerics,
}

impl VerdictDoc {
    pub fn new(
        scene: &str,
        verdict: &Verdict,
        peaks: Peaks,
        energy: Energy,
        pulses: Vec<PulseSummary>,
        modules: BTreeMap<String, bool>,
        numerics: Numerics,
    ) -> Self {
        VerdictDoc {
            scene: scene.to_string(),
            verdict: verdict.level,
            verdict_best_estimate: verdict.best_estimate,
            conclusive: verdict.conclusive(),
            criteria: verdict.criteria.clone(),
            peaks,
            energy,
            pulses,
            modules,
            numerics,
        }
    }
    /// Pretty JSON (non-finite numbers become null).
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
    pub fn from_json_str(s: &str) -> Result<Self, String> {
        serde_json::from_str(s).map_err(|e| format!("verdict.json: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::library;

    fn ob(kind: CriterionKind, body: &str, value: f64, limit: f64, err: Option<f64>) -> Observation {
        Observation {
            kind,
            body: body.into(),
            material: "m".into(),
            value,
            limit,
            location: [0.0, 0.0, 1e-3],
            time_s: 1e-6,
            pulse: 0,
            error_estimate: err,
        }
    }

    #[test]
    fn margin_is_one_minus_ratio() {
        let v = evaluate(&[ob(CriterionKind::BrittleTension, "slab", 10e6, 40e6, None)]);
        assert_eq!(v.criteria[0].margin, 0.75);
        assert!(v.criteria[0].passed);
        assert_eq!(v.criteria[0].name, "slab.brittle-tension");
        assert_eq!(v.level, Level::Elastic);
        let v = evaluate(&[ob(CriterionKind::Melting, "slab", 4000.0, 3900.0, None)]);
        assert!((v.criteria[0].margin - (1.0 - 4000.0 / 3900.0)).abs() < 1e-15);
        assert!(!v.criteria[0].passed);
        assert_eq!(v.level, Level::Failure);
    }

    #[test]
    fn ordering_is_worst_first() {
        let v = evaluate(&[
            ob(CriterionKind::Melting, "a", 1000.0, 3900.0, None),
            ob(CriterionKind::Yield, "a", 1.1e9, 1e9, None),
            ob(CriterionKind::BrittleTension, "a", 30e6, 40e6, None),
            ob(CriterionKind::Porosity, "a", f64::NAN, 1e-6, None),
        ]);
        let names: Vec<_> = v.criteria.iter().map(|c| c.kind).collect();
        assert_eq!(
            names,
            vec![CriterionKind::Porosity, CriterionKind::Yield, CriterionKind::BrittleTension, CriterionKind::Melting]
        );
        assert_eq!(v.criteria[0].status, Status::Failed);
    }

    #[test]
    fn verdict_levels() {
        let el = evaluate(&[
            ob(CriterionKind::Yield, "a", 0.5e9, 1e9, None),
            ob(CriterionKind::Melting, "a", 1e3, 3.7e3, None),
        ]);
        assert_eq!(el.level, Level::Elastic);
        let pl = evaluate(&[
            ob(CriterionKind::Yield, "a", 1e9, 1e9, None),
            ob(CriterionKind::Melting, "a", 1e3, 3.7e3, None),
        ]);
        assert_eq!(pl.level, Level::Plastic, "σ_vm at Y after radial return counts as yielded");
        let fa = evaluate(&[
            ob(CriterionKind::Yield, "a", 2e9, 1e9, None),
            ob(CriterionKind::Fractured, "a", 1.0, 1.0, None),
        ]);
        assert_eq!(fa.level, Level::Failure);
        let none = evaluate(&[]);
        assert_eq!(none.level, Level::Elastic);
        assert_eq!(exit_code(pl.level, Some(Level::Plastic)), 1);
        assert_eq!(exit_code(pl.level, Some(Level::Failure)), 0);
        assert_eq!(exit_code(fa.level, None), 0);
        assert_eq!(exit_code(el.level, Some(Level::Plastic)), 0);
    }

    #[test]
    fn inconclusive_is_never_passed() {
        // margin 0.05, error of the margin 0.1 → inconclusive, counted as crossed.
        let v = evaluate(&[ob(CriterionKind::BrittleTension, "a", 38e6, 40e6, Some(4e6))]);
        let c = &v.criteria[0];
        assert_eq!(c.status, Status::Inconclusive);
        assert!(!c.passed);
        assert_eq!(v.level, Level::Failure);
        assert_eq!(v.best_estimate, Level::Elastic);
        assert!(!v.conclusive());
        // Slightly negative margin within the error: inconclusive too, best estimate failed.
        let v = evaluate(&[ob(CriterionKind::Yield, "a", 1.01e9, 1e9, Some(0.05e9))]);
        assert_eq!(v.criteria[0].status, Status::Inconclusive);
        assert_eq!(v.best_estimate, Level::Plastic);
        // A margin larger than its error passes.
        let v = evaluate(&[ob(CriterionKind::Yield, "a", 0.5e9, 1e9, Some(0.05e9))]);
        assert_eq!(v.criteria[0].status, Status::Passed);
        assert_eq!(v.level, Level::Elastic);
        let j = serde_json::to_value(&v.criteria[0]).unwrap();
        assert_eq!(j["status"], "passed");
    }

    #[test]
    fn tracker_is_order_independent() {
        let mk = |v: f64, t: f64| Observation { time_s: t, ..ob(CriterionKind::Yield, "a", v, 1e9, None) };
        let cands = [mk(0.5e9, 1.0), mk(0.9e9, 3.0), mk(0.9e9, 2.0), mk(0.1e9, 0.0)];
        let mut a = Tracker::new();
        for c in cands.iter() {
            a.offer(c.clone());
        }
        let mut b1 = Tracker::new();
        let mut b2 = Tracker::new();
        for c in cands.iter().rev().take(2) {
            b1.offer(c.clone());
        }
        for c in cands.iter().take(2) {
            b2.offer(c.clone());
        }
        b2.merge(b1);
        assert_eq!(a.observations(), b2.observations());
        assert_eq!(a.observations()[0].time_s, 2.0);
    }

    #[test]
    fn limits_from_materials() {
        let spec = CriteriaSpec::default();
        let g = library::graphite();
        let kinds = spec.applicable(&g);
        assert!(kinds.contains(&CriterionKind::BrittleTension));
        assert!(kinds.contains(&CriterionKind::Melting));
        assert!(!kinds.contains(&CriterionKind::Boiling));
        assert_eq!(spec.limit(CriterionKind::BrittleTension, &g, 300.0), Some(40e6));
        let half = CriteriaSpec { fracture_safety_factor: 2.0, ..CriteriaSpec::default() };
        assert_eq!(half.limit(CriterionKind::BrittleTension, &g, 300.0), Some(20e6));
        let li = library::lithium_liquid();
        assert!(spec.applicable(&li).contains(&CriterionKind::Boiling));
        assert!(!spec.applicable(&li).contains(&CriterionKind::Melting));
        let parsed: CriteriaSpec = toml::from_str("max_temperature = 2000.0").unwrap();
        assert_eq!(parsed.max_plastic_strain, 0.002);
        assert_eq!(parsed.limit(CriterionKind::TemperatureCap, &g, 300.0), Some(2000.0));
        assert!(toml::from_str::<CriteriaSpec>("max_temprature = 2000.0").is_err());
        let w = library::tungsten();
        let kw = spec.applicable(&w);
        for k in [
            CriterionKind::Yield,
            CriterionKind::Ratcheting,
            CriterionKind::Melting,
            CriterionKind::Porosity,
            CriterionKind::Fractured,
        ] {
            assert!(kw.contains(&k), "{k}");
        }
        assert!(!kw.contains(&CriterionKind::BrittleTension) && !kw.contains(&CriterionKind::Fatigue));
        assert_eq!(spec.limit(CriterionKind::Melting, &w, 300.0), w.melting_temperature);
        assert!(CriteriaSpec { yield_safety_factor: 0.0, ..spec }.validate().is_err());
    }

    #[test]
    fn verdict_json_shape() {
        let v = evaluate(&[ob(CriterionKind::Yield, "slab", 0.5e9, 1e9, None)]);
        let doc = VerdictDoc::new(
            "s",
            &v,
            Peaks::default(),
            Energy::default(),
            vec![PulseSummary::default()],
            BTreeMap::from([("hydro".to_string(), true)]),
            Numerics { cells: [2, 3, 4], ..Numerics::default() },
        );
        let j: serde_json::Value = serde_json::from_str(&doc.to_json_string()).unwrap();
        for k in ["scene", "verdict", "criteria", "peaks", "energy", "pulses", "modules", "numerics"] {
            assert!(j.get(k).is_some(), "{k}");
        }
        assert_eq!(j["verdict"], "elastic");
        for k in [
            "name",
            "value",
            "limit",
            "margin",
            "passed",
            "where",
            "time_s",
            "pulse",
            "status",
            "kind",
            "body",
            "error_estimate",
        ] {
            assert!(j["criteria"][0].get(k).is_some(), "{k}");
        }
        for k in [
            "temperature_K",
            "specific_energy_J_per_kg",
            "pressure_Pa",
            "von_mises_Pa",
            "max_principal_stress_Pa",
            "plastic_strain",
            "porosity",
        ] {
            assert!(j["peaks"].get(k).is_some(), "{k}");
        }
        for k in ["beam_deposited_J", "balance_error_relative"] {
            assert!(j["energy"].get(k).is_some(), "{k}");
        }
        for k in ["cells", "dx_m", "steps", "runtime_s", "threads", "ranks"] {
            assert!(j["numerics"].get(k).is_some(), "{k}");
        }
        assert_eq!(j["numerics"]["cells"][2], 4);
        assert_eq!(j["criteria"][0]["kind"], "yield");
        let table = format_table(&doc.criteria, false);
        assert!(table.starts_with("criterion"));
        assert!(table.lines().nth(1).unwrap().starts_with("slab.yield  5.0000e8"), "{table}");
        assert!(table.contains("+0.5000") && table.contains("passed"));
        assert!(format_table(&doc.criteria, true).contains("\x1b[32mpassed"));
        let back = VerdictDoc::from_json_str(&doc.to_json_string()).unwrap();
        assert_eq!(back, doc);
    }
}
