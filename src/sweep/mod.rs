//! Design sweeps: `fpic sweep SWEEP.toml` (issue 8).
//!
//! A sweep is a base scene plus values for any scene key, given by its `--set` path.
//! Each case is one run of the base scene with its overrides; the run itself is a
//! closure supplied by the caller (`fpic run` in the binary, a fake in tests), so this
//! module knows nothing about the solver: it gets back the case's verdict.json.
//!
//! # Sweep file
//! ```toml
//! name = "graphite-intensity"      # optional; default: the file stem
//! base = "scene.toml"              # a scene file, relative to the sweep file,
//! # [base]                         # … or the scene inline (same content as a scene file)
//! mode = "grid"                    # "grid" (default): every combination of the axes, the
//!                                  # first axis varying slowest; "list": the i-th values of
//!                                  # all axes together (axes of equal length)
//! [set]                            # optional: overrides of every case, as `--set` takes
//! "target.domain.cell" = "1 mm"    # them (a dotted key, quoted, or nested tables)
//! [[axis]]
//! path = "beam.ions_per_bunch"     # any `--set` path
//! values = [1e9, 3e9, 1e10]        # TOML values as `--set` takes them ("1 mm", "tungsten")
//! [[axis]]
//! path = "beam.x.sigma"
//! range = { from = "0.5 mm", to = "3 mm", steps = 6, log = false }
//! also = ["beam.y.sigma"]          # optional: more paths that take the same value (a
//!                                  # round spot); the axis is named by `path`
//!                                  # numbers or quantities (converted to SI numbers);
//!                                  # log = true spaces the values geometrically
//! [map]                            # optional: pass/fail map over two axes
//! x = "beam.ions_per_bunch"
//! y = "beam.x.sigma"
//! [bisect]                         # optional: critical value per design
//! path = "beam.ions_per_bunch"     # the swept quantity (a number, larger = harsher)
//! low = 1e9                        # must satisfy the condition
//! high = 1e13                      # must violate it
//! rel_tol = 0.05                   # stop when high/low − 1 ≤ rel_tol (log) or
//!                                  # (high − low)/low ≤ rel_tol (linear). Default 0.05.
//! for = ["elastic", "not-failure"] # or one of them; default both
//! log = true                       # geometric bisection; default: true when high/low ≥ 10
//! max_evaluations = 40             # per design and condition; default 40
//! ```
//! A *design* for the bisection is one combination of the axes other than `bisect.path`
//! (one design when there are none). The bisection assumes the verdict worsens
//! monotonically along `path`; the result is checked against the grid cases of the same
//! design (`SweepSummary::consistency`).
//!
//! # Layout of the output folder
//! `cases/<id>/` per case (the closure's outputs, `case.json` with the overrides,
//! `verdict.json`, or `error.txt`), `sweep.csv`, `sweep.json` (the summary), `bisect.csv`,
//! `map.png` + `map.pdf`. Resume: a case whose folder holds a complete verdict.json (valid
//! JSON with a `verdict` level) for the same overrides is not rerun. A failing case (error
//! or panic) is recorded with its message and does not stop the others.
//! Shards: `shard = Some((i, n))` (0-based i < n) runs the cases (and bisection designs)
//! whose index ≡ i mod n; [`merge`] combines the shards' folders into one summary, equal to
//! the unsharded one. Spreading over MPI ranks uses the same split (rank, size).

mod map;

use crate::validate::harness::csv_field;
use crate::verdict::Level;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

pub use map::write_map;

/// The scene the sweep varies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Base {
    /// A scene file (resolved against the sweep file's folder).
    Path(PathBuf),
    /// An inline scene table.
    Inline(toml::Table),
}

/// How axes combine into cases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Grid,
    List,
}

/// One swept scene value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    pub path: String,
    /// Further paths set to the same value in every case (`also`).
    #[serde(default)]
    pub also: Vec<String>,
    pub values: Vec<toml::Value>,
    /// Geometric spacing (log scale on the map).
    pub log: bool,
}

impl Axis {
    /// Append this axis's overrides for value `v`: `path`, then every `also` path.
    fn push_value(&self, o: &mut Overrides, v: &toml::Value) {
        o.push((self.path.clone(), v.clone()));
        o.extend(self.also.iter().map(|p| (p.clone(), v.clone())));
    }
}

/// The condition a bisection keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BisectTarget {
    /// The verdict stays elastic.
    Elastic,
    /// The verdict is not failure.
    NotFailure,
}

impl BisectTarget {
    pub fn holds(self, level: Level) -> bool {
        match self {
            BisectTarget::Elastic => level == Level::Elastic,
            BisectTarget::NotFailure => level != Level::Failure,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            BisectTarget::Elastic => "elastic",
            BisectTarget::NotFailure => "not-failure",
        }
    }
}

/// The bisection settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BisectSpec {
    pub path: String,
    pub low: f64,
    pub high: f64,
    pub rel_tol: f64,
    pub targets: Vec<BisectTarget>,
    pub log: bool,
    pub max_evaluations: usize,
}

/// The two axes of the pass/fail map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapSpec {
    pub x: String,
    pub y: String,
}

/// A resolved sweep file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    pub name: String,
    pub base: Base,
    /// The `[set]` overrides, applied to every case before the axes' values.
    #[serde(default)]
    pub fixed: Overrides,
    pub mode: Mode,
    pub axes: Vec<Axis>,
    pub bisect: Option<BisectSpec>,
    pub map: Option<MapSpec>,
}

/// Overrides of one case: (`--set` path, TOML value).
pub type Overrides = Vec<(String, toml::Value)>;

// ---------------------------------------------------------------- file schema

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: Option<String>,
    base: toml::Value,
    set: Option<toml::Table>,
    mode: Option<String>,
    #[serde(default)]
    axis: Vec<AxisFile>,
    bisect: Option<BisectFile>,
    map: Option<MapSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    path: String,
    #[serde(default)]
    also: Vec<String>,
    values: Option<Vec<toml::Value>>,
    range: Option<RangeFile>,
    log: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RangeFile {
    from: toml::Value,
    to: toml::Value,
    steps: usize,
    #[serde(default)]
    log: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BisectFile {
    path: String,
    low: toml::Value,
    high: toml::Value,
    rel_tol: Option<f64>,
    #[serde(rename = "for")]
    target: Option<toml::Value>,
    log: Option<bool>,
    max_evaluations: Option<usize>,
}

/// A number, or a quantity string ("0.5 mm") converted to SI; None otherwise.
pub fn value_as_f64(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::String(s) => quantity_si(s),
        _ => None,
    }
}

/// "<number> <unit>" of any dimension → SI value (the longest numeric prefix is the number).
fn quantity_si(s: &str) -> Option<f64> {
    let s = s.trim();
    let idx: Vec<usize> = s.char_indices().map(|(i, _)| i).chain(std::iter::once(s.len())).collect();
    for &i in idx.iter().rev() {
        if i == 0 {
            break;
        }
        if let Ok(x) = s[..i].trim().parse::<f64>() {
            let (f, _) = crate::units::parse_unit(&s[i..]).ok()?;
            return Some(x * f);
        }
    }
    None
}

/// Compact text of a TOML value (strings unquoted), for csv cells and labels.
pub fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format!("{f}"),
        toml::Value::Integer(i) => format!("{i}"),
        other => other.to_string(),
    }
}

impl SweepSpec {
    /// Read a sweep file.
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "sweep".into());
        Self::from_toml_str(&text, dir, &stem).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parse sweep-file text; `dir` resolves a relative `base`, `default_name` names it.
    /// All semantic problems are reported in one message, one per line.
    pub fn from_toml_str(text: &str, dir: &Path, default_name: &str) -> Result<Self, String> {
        let f: SweepFile = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut errs: Vec<String> = Vec::new();
        let base = match f.base {
            toml::Value::String(p) => Base::Path(dir.join(p)),
            toml::Value::Table(t) => Base::Inline(t),
            other => {
                errs.push(format!("`base` must be a scene file path or a table, got {}", other.type_str()));
                Base::Inline(toml::Table::new())
            }
        };
        let mode = match f.mode.as_deref() {
            None | Some("grid") => Mode::Grid,
            Some("list") => Mode::List,
            Some(m) => {
                errs.push(format!("`mode` must be \"grid\" or \"list\", got \"{m}\""));
                Mode::Grid
            }
        };
        let mut axes = Vec::new();
        for (k, a) in f.axis.into_iter().enumerate() {
            let what = format!("axis {} (`{}`)", k + 1, a.path);
            if a.path.trim().is_empty() {
                errs.push(format!("axis {}: empty `path`", k + 1));
            }
            let (values, log) = match (a.values, a.range) {
                (Some(v), None) => {
                    if v.is_empty() {
                        errs.push(format!("{what}: `values` is empty"));
                    }
                    let nums: Vec<Option<f64>> = v.iter().map(value_as_f64).collect();
                    let auto_log = nums.iter().all(|x| x.is_some_and(|x| x > 0.0)) && {
                        let xs: Vec<f64> = nums.iter().flatten().copied().collect();
                        let (lo, hi) = xs.iter().fold((f64::INFINITY, 0.0_f64), |(l, h), &x| (l.min(x), h.max(x)));
                        xs.len() >= 3 && hi / lo >= 20.0
                    };
                    (v, a.log.unwrap_or(auto_log))
                }
                (None, Some(r)) => {
                    let from = value_as_f64(&r.from);
                    let to = value_as_f64(&r.to);
                    match (from, to) {
                        (Some(from), Some(to)) if r.steps >= 1 && (!r.log || (from > 0.0 && to > 0.0)) => {
                            let n = r.steps;
                            let vals = (0..n)
                                .map(|i| {
                                    let t = if n == 1 { 0.0 } else { i as f64 / (n - 1) as f64 };
                                    let x = if r.log { from * (to / from).powf(t) } else { from + (to - from) * t };
                                    toml::Value::Float(x)
                                })
                                .collect();
                            (vals, a.log.unwrap_or(r.log))
                        }
                        (Some(_), Some(_)) if r.steps == 0 => {
                            errs.push(format!("{what}: `range.steps` must be ≥ 1"));
                            (vec![], false)
                        }
                        (Some(_), Some(_)) => {
                            errs.push(format!("{what}: a log range needs `from` and `to` > 0"));
                            (vec![], false)
                        }
                        _ => {
                            errs.push(format!(
                                "{what}: `range.from` and `range.to` must be numbers or quantities like \"1 mm\""
                            ));
                            (vec![], false)
                        }
                    }
                }
                (Some(_), Some(_)) => {
                    errs.push(format!("{what}: give `values` or `range`, not both"));
                    (vec![], false)
                }
                (None, None) => {
                    errs.push(format!("{what}: needs `values` or `range`"));
                    (vec![], false)
                }
            };
            let taken = |p: &String| axes.iter().any(|x: &Axis| &x.path == p || x.also.contains(p));
            if taken(&a.path) || a.also.iter().any(taken) || a.also.contains(&a.path) {
                errs.push(format!("{what}: path given twice"));
            }
            axes.push(Axis { path: a.path, also: a.also, values, log });
        }
        if mode == Mode::List {
            let lens: Vec<usize> = axes.iter().map(|a| a.values.len()).collect();
            if lens.windows(2).any(|w| w[0] != w[1]) {
                errs.push(format!("mode = \"list\" needs axes of equal length, got {lens:?}"));
            }
        }
        let bisect = f.bisect.map(|b| {
            let low = value_as_f64(&b.low);
            let high = value_as_f64(&b.high);
            if low.is_none() || high.is_none() {
                errs.push("bisect: `low` and `high` must be numbers or quantities".into());
            }
            let (low, high) = (low.unwrap_or(f64::NAN), high.unwrap_or(f64::NAN));
            if low.is_finite() && high.is_finite() && low >= high {
                errs.push(format!("bisect: `low` ({low}) must be smaller than `high` ({high})"));
            }
            let rel_tol = b.rel_tol.unwrap_or(0.05);
            if !(rel_tol > 0.0 && rel_tol.is_finite()) {
                errs.push(format!("bisect: `rel_tol` must be > 0, got {rel_tol}"));
            }
            let parse_t = |s: &str, errs: &mut Vec<String>| match s {
                "elastic" => Some(BisectTarget::Elastic),
                "not-failure" => Some(BisectTarget::NotFailure),
                o => {
                    errs.push(format!("bisect: `for` must be \"elastic\" or \"not-failure\", got \"{o}\""));
                    None
                }
            };
            let targets = match b.target {
                None => vec![BisectTarget::Elastic, BisectTarget::NotFailure],
                Some(toml::Value::String(s)) => parse_t(&s, &mut errs).into_iter().collect(),
                Some(toml::Value::Array(a)) => a
                    .iter()
                    .filter_map(|v| match v {
                        toml::Value::String(s) => parse_t(s, &mut errs),
                        _ => {
                            errs.push("bisect: `for` entries must be strings".into());
                            None
                        }
                    })
                    .collect(),
                Some(_) => {
                    errs.push("bisect: `for` must be a string or a list of strings".into());
                    vec![]
                }
            };
            let log = b.log.unwrap_or(low > 0.0 && high / low >= 10.0);
            if log && low.is_finite() && low <= 0.0 {
                errs.push("bisect: geometric bisection (log) needs `low` > 0".into());
            }
            let max_evaluations = b.max_evaluations.unwrap_or(40);
            if max_evaluations < 3 {
                errs.push("bisect: `max_evaluations` must be ≥ 3".into());
            }
            BisectSpec { path: b.path, low, high, rel_tol, targets, log, max_evaluations }
        });
        if let Some(m) = &f.map {
            for p in [&m.x, &m.y] {
                if !axes.iter().any(|a| &a.path == p) {
                    errs.push(format!("map: `{p}` is not the path of an axis"));
                }
            }
            if m.x == m.y {
                errs.push("map: `x` and `y` must be different axes".into());
            }
        }
        let mut fixed = Overrides::new();
        if let Some(t) = f.set {
            flatten_set("", t, &mut fixed);
        }
        for (p, _) in &fixed {
            if axes.iter().any(|a| &a.path == p || a.also.contains(p)) || bisect.as_ref().is_some_and(|b| &b.path == p) {
                errs.push(format!("set: `{p}` is also swept; give it in one place"));
            }
        }
        if axes.is_empty() && bisect.is_none() {
            errs.push("a sweep needs at least one [[axis]] or a [bisect] table".into());
        }
        if !errs.is_empty() {
            return Err(errs.join("\n"));
        }
        Ok(SweepSpec { name: f.name.unwrap_or_else(|| default_name.to_string()), base, fixed, mode, axes, bisect, map: f.map })
    }

    /// Every combination of `axes`, each after the fixed overrides.
    fn combos(&self, axes: &[&Axis]) -> Vec<Overrides> {
        if axes.is_empty() {
            return vec![self.fixed.clone()];
        }
        match self.mode {
            Mode::List => (0..axes[0].values.len())
                .map(|i| {
                    let mut o = self.fixed.clone();
                    for a in axes {
                        a.push_value(&mut o, &a.values[i]);
                    }
                    o
                })
                .collect(),
            Mode::Grid => {
                let mut out: Vec<Overrides> = vec![self.fixed.clone()];
                for a in axes {
                    out = out
                        .into_iter()
                        .flat_map(|o| {
                            a.values.iter().map(move |v| {
                                let mut o = o.clone();
                                a.push_value(&mut o, v);
                                o
                            })
                        })
                        .collect();
                }
                out
            }
        }
    }

    /// The cases of the sweep, in order (grid: first axis slowest). No axes: none.
    pub fn cases(&self) -> Vec<Overrides> {
        if self.axes.is_empty() {
            return vec![];
        }
        self.combos(&self.axes.iter().collect::<Vec<_>>())
    }

    /// The designs of the bisection: distinct combinations of the other axes.
    pub fn designs(&self) -> Vec<Overrides> {
        let Some(b) = &self.bisect else { return vec![] };
        let others: Vec<&Axis> = self.axes.iter().filter(|a| a.path != b.path).collect();
        let mut seen = std::collections::BTreeSet::new();
        self.combos(&others).into_iter().filter(|o| seen.insert(canonical(o))).collect()
    }
}

/// The leaves of a `[set]` table as (dotted path, value): `a.b = 1` and `"a.b" = 1` alike.
fn flatten_set(prefix: &str, t: toml::Table, out: &mut Overrides) {
    for (k, v) in t {
        let path = if prefix.is_empty() { k } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(t) => flatten_set(&path, t, out),
            v => out.push((path, v)),
        }
    }
}

/// Canonical text of overrides (sorted by path), the identity of a case.
pub fn canonical(o: &[(String, toml::Value)]) -> String {
    let mut v: Vec<String> = o.iter().map(|(p, x)| format!("{p}={x}")).collect();
    v.sort();
    v.join(";")
}

/// FNV-1a 64-bit hash (stable across runs and platforms, for folder names).
fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

// ---------------------------------------------------------------- results

/// One criterion of one case, from its verdict.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriterionCell {
    pub name: String,
    pub value: Option<f64>,
    pub margin: Option<f64>,
    pub status: Option<String>,
}

/// One case of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseRecord {
    /// Position in [`SweepSpec::cases`].
    pub index: usize,
    pub id: String,
    pub overrides: Overrides,
    pub verdict: Option<Level>,
    pub error: Option<String>,
    pub criteria: Vec<CriterionCell>,
}

/// Critical value of one design for one condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BisectResult {
    /// Position in [`SweepSpec::designs`].
    pub design_index: usize,
    pub design: Overrides,
    pub target: BisectTarget,
    /// Largest value found to keep the condition (the lower end of the final bracket).
    pub critical: Option<f64>,
    /// Final bracket [holds, violated].
    pub bracket: Option<(f64, f64)>,
    pub converged: bool,
    /// Cases evaluated (including reused ones).
    pub evaluations: usize,
    pub note: String,
}

/// The result of a sweep (sweep.json).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSummary {
    pub spec: SweepSpec,
    /// 0-based (i, n) when this is one shard.
    pub shard: Option<(usize, usize)>,
    pub total_cases: usize,
    pub total_designs: usize,
    /// Cases run by this shard (all after a merge), by index.
    pub cases: Vec<CaseRecord>,
    pub bisections: Vec<BisectResult>,
    /// Disagreements between the bisection and the grid cases of the same design.
    pub consistency: Vec<String>,
    /// Case runs in this invocation (0 on a complete resume).
    pub ran: usize,
    /// Cases taken from an earlier run's folder.
    pub reused: usize,
    pub failed: usize,
    pub notes: Vec<String>,
}

fn in_shard(i: usize, shard: Option<(usize, usize)>) -> bool {
    shard.is_none_or(|(k, n)| i % n == k)
}

/// Parse `--shard i/n` (1-based i, 1 ≤ i ≤ n, as in "shard 1 of 4") into 0-based (i−1, n).
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once('/').ok_or_else(|| format!("--shard expects i/n (e.g. 1/4), got `{s}`"))?;
    let i: usize = a.trim().parse().map_err(|_| format!("--shard: `{a}` is not a whole number"))?;
    let n: usize = b.trim().parse().map_err(|_| format!("--shard: `{b}` is not a whole number"))?;
    if n == 0 || i == 0 || i > n {
        return Err(format!("--shard i/n needs 1 ≤ i ≤ n, got {i}/{n}"));
    }
    Ok((i - 1, n))
}

/// Read a complete verdict.json: valid JSON with a `verdict` level.
fn read_complete(path: &Path) -> Option<(serde_json::Value, Level)> {
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let level: Level = v.get("verdict")?.as_str()?.parse().ok()?;
    Some((v, level))
}

fn criteria_cells(v: &serde_json::Value) -> Vec<CriterionCell> {
    let mut out: Vec<CriterionCell> = v
        .get("criteria")
        .and_then(|c| c.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|c| {
                    Some(CriterionCell {
                        name: c.get("name")?.as_str()?.to_string(),
                        value: c.get("value").and_then(|x| x.as_f64()),
                        margin: c.get("margin").and_then(|x| x.as_f64()),
                        status: c.get("status").and_then(|x| x.as_str()).map(String::from),
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// The case runner: (overrides, case folder) → the case's verdict.json.
pub type RunCase<'a> = dyn Fn(&[(String, toml::Value)], &Path) -> Result<serde_json::Value, String> + Sync + 'a;

#[derive(Serialize, Deserialize)]
struct CaseFile {
    /// [`canonical`] text of the overrides: the identity checked on resume.
    key: String,
    overrides: Overrides,
}

/// Run (or reuse) one case in `dir`. Returns (verdict, error, criteria, ran).
fn exec_case(
    dir: &Path,
    o: &Overrides,
    run_case: &RunCase<'_>,
) -> (Option<Level>, Option<String>, Vec<CriterionCell>, bool) {
    let case_json = dir.join("case.json");
    let verdict_json = dir.join("verdict.json");
    if let Some((v, level)) = read_complete(&verdict_json) {
        let same = std::fs::read_to_string(&case_json)
            .ok()
            .and_then(|t| serde_json::from_str::<CaseFile>(&t).ok())
            .is_some_and(|c| c.key == canonical(o));
        if same {
            return (Some(level), None, criteria_cells(&v), false);
        }
    }
    if let Err(e) = std::fs::create_dir_all(dir) {
        return (None, Some(format!("cannot create {}: {e}", dir.display())), vec![], false);
    }
    let _ = std::fs::remove_file(&verdict_json);
    let _ = std::fs::remove_file(dir.join("error.txt"));
    let cf = serde_json::to_string_pretty(&CaseFile { key: canonical(o), overrides: o.clone() }).unwrap_or_default();
    if let Err(e) = crate::io::atomic::write(&case_json, cf.as_bytes()) {
        return (None, Some(format!("{}: {e}", case_json.display())), vec![], false);
    }
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_case(o, dir)));
    let res: Result<(serde_json::Value, Level), String> = match r {
        Ok(Ok(v)) => match v.get("verdict").and_then(|x| x.as_str()).map(|s| s.parse::<Level>()) {
            Some(Ok(l)) => Ok((v, l)),
            Some(Err(e)) => Err(format!("verdict.json: {e}")),
            None => Err("the case returned a verdict.json without a `verdict` level".into()),
        },
        Ok(Err(e)) => Err(e),
        Err(p) => Err(format!(
            "panicked: {}",
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        )),
    };
    match res {
        Ok((v, l)) => {
            let text = serde_json::to_string_pretty(&v).unwrap_or_default();
            if let Err(e) = crate::io::atomic::write(&verdict_json, text.as_bytes()) {
                return (Some(l), Some(format!("{}: {e}", verdict_json.display())), criteria_cells(&v), true);
            }
            (Some(l), None, criteria_cells(&v), true)
        }
        Err(e) => {
            let _ = crate::io::atomic::write(&dir.join("error.txt"), e.as_bytes());
            (None, Some(e), vec![], true)
        }
    }
}

fn case_id(index: usize, o: &Overrides) -> String {
    format!("case-{index:04}-{:08x}", fnv1a(&canonical(o)) as u32)
}

fn bisect_id(o: &Overrides) -> String {
    format!("bisect-{:012x}", fnv1a(&canonical(o)) & 0xffff_ffff_ffff)
}

struct Counters {
    ran: usize,
    reused: usize,
}

fn bisect_design(
    spec: &BisectSpec,
    design_index: usize,
    design: &Overrides,
    out_dir: &Path,
    known: &BTreeMap<String, Level>,
    counters: &Mutex<Counters>,
    run_case: &RunCase<'_>,
) -> Vec<BisectResult> {
    let mut memo: BTreeMap<u64, Result<Level, String>> = BTreeMap::new();
    let eval = |memo: &mut BTreeMap<u64, Result<Level, String>>, x: f64| -> Result<Level, String> {
        if let Some(r) = memo.get(&x.to_bits()) {
            return r.clone();
        }
        let mut o = design.clone();
        o.retain(|(p, _)| p != &spec.path);
        o.push((spec.path.clone(), toml::Value::Float(x)));
        let key = canonical(&o);
        let r = if let Some(l) = known.get(&key) {
            Ok(*l)
        } else {
            let (l, e, _, ran) = exec_case(&out_dir.join("cases").join(bisect_id(&o)), &o, run_case);
            let mut c = counters.lock().unwrap_or_else(|p| p.into_inner());
            if ran {
                c.ran += 1;
            } else {
                c.reused += 1;
            }
            match (l, e) {
                (Some(l), None) => Ok(l),
                (_, Some(e)) => Err(e),
                (None, None) => Err("no verdict".into()),
            }
        };
        memo.insert(x.to_bits(), r.clone());
        r
    };
    let width = |lo: f64, hi: f64| if spec.log { hi / lo - 1.0 } else { (hi - lo) / lo.abs().max(f64::MIN_POSITIVE) };
    let mut out = Vec::new();
    for &t in &spec.targets {
        let mut res = BisectResult {
            design_index,
            design: design.clone(),
            target: t,
            critical: None,
            bracket: None,
            converged: false,
            evaluations: 0,
            note: String::new(),
        };
        let mut evals = 0usize;
        let mut ev = |x: f64| {
            evals += 1;
            eval(&mut memo, x)
        };
        let r: Result<(), String> = (|| {
            let (mut lo, mut hi) = (spec.low, spec.high);
            let l_lo = ev(lo)?;
            if !t.holds(l_lo) {
                res.note = format!("already {l_lo} at low = {lo}: critical value below the bracket");
                return Ok(());
            }
            let l_hi = ev(hi)?;
            if t.holds(l_hi) {
                res.note = format!("still {l_hi} at high = {hi}: critical value above the bracket");
                return Ok(());
            }
            let mut n = 2;
            while width(lo, hi) > spec.rel_tol && n < spec.max_evaluations {
                let mid = if spec.log { (lo * hi).sqrt() } else { 0.5 * (lo + hi) };
                n += 1;
                if t.holds(ev(mid)?) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            res.critical = Some(lo);
            res.bracket = Some((lo, hi));
            res.converged = width(lo, hi) <= spec.rel_tol;
            if !res.converged {
                res.note = format!(
                    "stopped after {} evaluations at relative width {:.3e}",
                    spec.max_evaluations,
                    width(lo, hi)
                );
            }
            Ok(())
        })();
        if let Err(e) = r {
            res.note = format!("a case failed: {e}");
        }
        res.evaluations = evals;
        out.push(res);
    }
    out
}

/// Run the sweep (or one shard of it) in `out_dir` with `jobs` cases at a time (0: all
/// cores); `run_case(overrides, case_dir)` runs one case and returns its verdict.json.
/// Writes sweep.csv, sweep.json, bisect.csv and the map (see the module doc).
pub fn run_sweep(
    spec: &SweepSpec,
    out_dir: &Path,
    jobs: usize,
    shard: Option<(usize, usize)>,
    run_case: &RunCase<'_>,
) -> Result<SweepSummary, String> {
    if let Some((i, n)) = shard {
        if n == 0 || i >= n {
            return Err(format!("shard ({i}, {n}) needs 0 ≤ i < n"));
        }
    }
    std::fs::create_dir_all(out_dir.join("cases")).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let cases = spec.cases();
    let designs = spec.designs();
    let counters = Mutex::new(Counters { ran: 0, reused: 0 });
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build().map_err(|e| format!("thread pool: {e}"))?;
    let mine: Vec<usize> = (0..cases.len()).filter(|&i| in_shard(i, shard)).collect();
    let records: Vec<CaseRecord> = pool.install(|| {
        mine.par_iter()
            .map(|&i| {
                let o = &cases[i];
                let id = case_id(i, o);
                let (verdict, error, criteria, ran) = exec_case(&out_dir.join("cases").join(&id), o, run_case);
                {
                    let mut c = counters.lock().unwrap_or_else(|p| p.into_inner());
                    if ran {
                        c.ran += 1;
                    } else {
                        c.reused += 1;
                    }
                }
                CaseRecord { index: i, id, overrides: o.clone(), verdict, error, criteria }
            })
            .collect()
    });
    let known: BTreeMap<String, Level> = records
        .iter()
        .filter_map(|r| r.verdict.filter(|_| r.error.is_none()).map(|l| (canonical(&r.overrides), l)))
        .collect();
    let bisections: Vec<BisectResult> = match &spec.bisect {
        None => vec![],
        Some(b) => {
            let my_designs: Vec<usize> = (0..designs.len()).filter(|&d| in_shard(d, shard)).collect();
            pool.install(|| {
                my_designs
                    .par_iter()
                    .map(|&d| bisect_design(b, d, &designs[d], out_dir, &known, &counters, run_case))
                    .collect::<Vec<_>>()
            })
            .into_iter()
            .flatten()
            .collect()
        }
    };
    let mut bisections = bisections;
    bisections.sort_by_key(|b| (b.design_index, b.target));
    let c = counters.into_inner().unwrap_or_else(|p| p.into_inner());
    let mut summary = SweepSummary {
        spec: spec.clone(),
        shard,
        total_cases: cases.len(),
        total_designs: designs.len(),
        failed: records.iter().filter(|r| r.error.is_some()).count(),
        cases: records,
        bisections,
        consistency: vec![],
        ran: c.ran,
        reused: c.reused,
        notes: vec![],
    };
    summary.consistency = consistency(&summary);
    write_outputs(&mut summary, out_dir)?;
    Ok(summary)
}

/// Check each bisection against the grid cases of its design: a case below the bracket
/// must keep the condition, a case at or above its upper end must violate it.
pub fn consistency(s: &SweepSummary) -> Vec<String> {
    let Some(b) = &s.spec.bisect else { return vec![] };
    let mut out = Vec::new();
    for r in &s.bisections {
        let Some((lo, hi)) = r.bracket else { continue };
        for c in &s.cases {
            let Some(level) = c.verdict else { continue };
            let Some(x) = c.overrides.iter().find(|(p, _)| p == &b.path).and_then(|(_, v)| value_as_f64(v)) else {
                continue;
            };
            let same_design = r.design.iter().all(|d| c.overrides.iter().any(|o| o == d));
            if !same_design {
                continue;
            }
            let holds = r.target.holds(level);
            if x <= lo && !holds {
                out.push(format!(
                    "case {} ({}): {level} at {} = {x} ≤ critical {lo} for {}",
                    c.id,
                    canonical(&c.overrides),
                    b.path,
                    r.target.as_str()
                ));
            }
            if x >= hi && holds {
                out.push(format!(
                    "case {} ({}): {level} at {} = {x} ≥ bracket top {hi} for {}",
                    c.id,
                    canonical(&c.overrides),
                    b.path,
                    r.target.as_str()
                ));
            }
        }
    }
    out
}

fn num(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:e}"),
        _ => String::new(),
    }
}

/// The text of sweep.csv: case index, id, the axis values, verdict, error, the worst
/// criterion and margin, then `<criterion>.value`, `<criterion>.margin` for every
/// criterion name seen in any case (sorted by name).
pub fn sweep_csv(s: &SweepSummary) -> String {
    let names: std::collections::BTreeSet<&str> =
        s.cases.iter().flat_map(|c| c.criteria.iter().map(|x| x.name.as_str())).collect();
    let mut head: Vec<String> = vec!["case".into(), "id".into()];
    head.extend(s.spec.axes.iter().map(|a| csv_field(&a.path)));
    head.extend(["verdict", "error", "worst_criterion", "worst_margin"].map(String::from));
    for n in &names {
        head.push(csv_field(&format!("{n}.value")));
        head.push(csv_field(&format!("{n}.margin")));
    }
    let mut out = head.join(",") + "\n";
    for c in &s.cases {
        let mut row: Vec<String> = vec![c.index.to_string(), c.id.clone()];
        for a in &s.spec.axes {
            row.push(csv_field(
                &c.overrides.iter().find(|(p, _)| p == &a.path).map(|(_, v)| value_text(v)).unwrap_or_default(),
            ));
        }
        row.push(c.verdict.map(|l| l.to_string()).unwrap_or_default());
        row.push(csv_field(c.error.as_deref().unwrap_or("")));
        let worst = c
            .criteria
            .iter()
            .filter(|x| x.margin.is_some())
            .min_by(|a, b| a.margin.partial_cmp(&b.margin).unwrap_or(std::cmp::Ordering::Equal));
        row.push(csv_field(worst.map(|w| w.name.as_str()).unwrap_or("")));
        row.push(num(worst.and_then(|w| w.margin)));
        for n in &names {
            let cell = c.criteria.iter().find(|x| x.name == *n);
            row.push(num(cell.and_then(|x| x.value)));
            row.push(num(cell.and_then(|x| x.margin)));
        }
        out += &(row.join(",") + "\n");
    }
    out
}

/// The text of bisect.csv.
pub fn bisect_csv(s: &SweepSummary) -> String {
    let path = s.spec.bisect.as_ref().map(|b| b.path.as_str()).unwrap_or("value");
    let mut head = vec!["design".to_string()];
    head.extend(s.spec.axes.iter().filter(|a| a.path != path).map(|a| csv_field(&a.path)));
    head.push("for".into());
    head.push(csv_field(&format!("critical_{path}")));
    head.extend(["bracket_low", "bracket_high", "converged", "evaluations", "note"].map(String::from));
    let mut out = head.join(",") + "\n";
    for r in &s.bisections {
        let mut row = vec![r.design_index.to_string()];
        for a in s.spec.axes.iter().filter(|a| a.path != path) {
            row.push(csv_field(
                &r.design.iter().find(|(p, _)| p == &a.path).map(|(_, v)| value_text(v)).unwrap_or_default(),
            ));
        }
        row.push(r.target.as_str().into());
        row.push(num(r.critical));
        row.push(num(r.bracket.map(|b| b.0)));
        row.push(num(r.bracket.map(|b| b.1)));
        row.push(r.converged.to_string());
        row.push(r.evaluations.to_string());
        row.push(csv_field(&r.note));
        out += &(row.join(",") + "\n");
    }
    out
}

fn write_text(path: &Path, text: &str) -> Result<(), String> {
    crate::io::atomic::write(path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}

/// Write sweep.csv, sweep.json, bisect.csv (with a bisection) and map.png/map.pdf (with a
/// map). A failed figure is noted in `summary.notes`, not an error.
pub fn write_outputs(summary: &mut SweepSummary, out_dir: &Path) -> Result<(), String> {
    write_text(&out_dir.join("sweep.csv"), &sweep_csv(summary))?;
    if summary.spec.bisect.is_some() {
        write_text(&out_dir.join("bisect.csv"), &bisect_csv(summary))?;
    }
    if summary.spec.map.is_some() && !summary.cases.is_empty() {
        if let Err(e) = write_map(summary, &out_dir.join("map.png"), &out_dir.join("map.pdf")) {
            summary.notes.push(format!("map not written: {e}"));
        }
    }
    let json = serde_json::to_string_pretty(summary).map_err(|e| format!("sweep.json: {e}"))?;
    write_text(&out_dir.join("sweep.json"), &json)
}

/// Merge the folders of shards (each holding a sweep.json) into `out_dir`: the union of
/// their cases and bisections, equal to an unsharded run. All must share one spec.
pub fn merge(dirs: &[PathBuf], out_dir: &Path) -> Result<SweepSummary, String> {
    if dirs.is_empty() {
        return Err("--merge needs at least one shard folder".into());
    }
    let mut parts = Vec::new();
    for d in dirs {
        let p = d.join("sweep.json");
        let t = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        let s: SweepSummary = serde_json::from_str(&t).map_err(|e| format!("{}: {e}", p.display()))?;
        parts.push((d, s));
    }
    let spec = parts[0].1.spec.clone();
    for (d, s) in &parts[1..] {
        if s.spec != spec {
            return Err(format!("{}: a different sweep (its spec differs from {})", d.display(), parts[0].0.display()));
        }
    }
    let mut cases: BTreeMap<usize, CaseRecord> = BTreeMap::new();
    let mut bis: BTreeMap<(usize, BisectTarget), BisectResult> = BTreeMap::new();
    let (mut ran, mut reused) = (0, 0);
    for (_, s) in &parts {
        ran += s.ran;
        reused += s.reused;
        for c in &s.cases {
            let better = cases.get(&c.index).is_none_or(|old| old.error.is_some() && c.error.is_none());
            if better {
                cases.insert(c.index, c.clone());
            }
        }
        for b in &s.bisections {
            let better =
                bis.get(&(b.design_index, b.target)).is_none_or(|old| old.critical.is_none() && b.critical.is_some());
            if better {
                bis.insert((b.design_index, b.target), b.clone());
            }
        }
    }
    let total_cases = parts[0].1.total_cases;
    let total_designs = parts[0].1.total_designs;
    let mut notes = Vec::new();
    let missing: Vec<usize> = (0..total_cases).filter(|i| !cases.contains_key(i)).collect();
    if !missing.is_empty() {
        notes.push(format!("{} of {total_cases} cases missing from the shards: {missing:?}", missing.len()));
    }
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let cases: Vec<CaseRecord> = cases.into_values().collect();
    let mut summary = SweepSummary {
        spec,
        shard: None,
        total_cases,
        total_designs,
        failed: cases.iter().filter(|c| c.error.is_some()).count(),
        cases,
        bisections: bis.into_values().collect(),
        consistency: vec![],
        ran,
        reused,
        notes,
    };
    summary.consistency = consistency(&summary);
    write_outputs(&mut summary, out_dir)?;
    Ok(summary)
}
