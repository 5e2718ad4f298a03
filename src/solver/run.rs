//! The stepper: builds the state and the stages of the plan, runs the pulse train
//! (dynamic phase: deposition + hydro + strength + damage with explicit steps; thermal
//! phase: implicit conduction to the next pulse), retries rejected steps with a smaller
//! dt, tracks histories, peaks and criteria, and assembles the [`Results`].

use super::diagnostics::{derive, CriteriaTracker, Peaks, PulsePeaks};
use super::relax;
use super::stage::{DtLimit, Stage, StageError, State};
use super::transfer;
use super::{init, Plan};
use crate::io::results::*;
use crate::parallel::dist::{Distributed, Spread};
use crate::material::eos::{Eos, EosModel};
use crate::scene::Scene;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// How to run.
#[derive(Clone, Default)]
pub struct RunOptions {
    /// Show a progress bar (only on a terminal).
    pub progress: bool,
    pub command_line: String,
    /// Set to stop the run cleanly (SIGINT/SIGTERM): a checkpoint is written first.
    pub cancel: Option<Arc<AtomicBool>>,
    /// Where checkpoints go (written atomically; the previous one survives until the new
    /// one is complete).
    pub checkpoint_path: Option<std::path::PathBuf>,
    pub checkpoint_every: Option<CheckpointEvery>,
}

/// Estimates for `fpic check` and the progress bar.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// Dynamic phase length per pulse (s).
    pub end_time: f64,
    pub dt: f64,
    pub c_max: f64,
    pub steps: usize,
    pub rays: usize,
    pub ray_note: String,
}

/// Sound speed of a body's material at its initial state (m/s): the longitudinal elastic
/// speed sqrt((K + 4G/3)/ρ) when the material has strength, if larger than the EOS's.
fn body_sound_speed(s: &Scene, eos: &[EosModel], b: &crate::scene::Body) -> f64 {
    let m = &s.target.materials[b.material_index];
    let rho = b.initial.density.unwrap_or(m.density);
    let e = init::energy_for_temperature(&eos[b.material_index], rho, b.initial.temperature);
    let mut cc = eos[b.material_index].eval(rho, e).c;
    if m.strength.is_some() {
        let k = m.bulk_at(b.initial.temperature);
        let g = m.shear_at(b.initial.temperature);
        if k > 0.0 {
            cc = cc.max(((k + 4.0 * g / 3.0) / rho).sqrt());
        }
    }
    cc
}

/// Largest sound speed of the scene's materials at their initial state (m/s).
fn max_sound_speed(s: &Scene, eos: &[EosModel]) -> f64 {
    let mut c = 1.0f64;
    for b in &s.target.bodies {
        let u = b.initial.velocity;
        c = c.max(body_sound_speed(s, eos, b) + (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt());
    }
    c
}

/// The between-pulse relaxation of a scene (`numerics.quasi_static` and its keys): the
/// damping time is `numerics.damping_time`, else the largest over the bodies of
/// [`relax::default_damping_time`] for the body's largest extent and sound speed.
pub fn quasi_static_params(s: &Scene, eos: &[EosModel]) -> relax::QuasiStatic {
    let tau = s.numerics.damping_time.unwrap_or_else(|| {
        let mut tau = 0.0f64;
        for b in &s.target.bodies {
            let (lo, hi) = b.shape.bounds();
            let ext = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
            let c = body_sound_speed(s, eos, b);
            if c > 0.0 && ext.is_finite() {
                tau = tau.max(relax::default_damping_time(ext, c));
            }
        }
        tau
    });
    relax::QuasiStatic { damping_time: tau, tolerance: s.numerics.quasi_static_tolerance, max_steps: s.numerics.quasi_static_max_steps, max_retries: s.numerics.max_retries }
}

/// Length of the dynamic phase of a pulse (s): `numerics.end_time`, else the bunch plus
/// two transits of the largest body extent at the fastest sound speed.
pub fn dynamic_end_time(s: &Scene, plan: &Plan, c_max: f64) -> f64 {
    if let Some(t) = s.numerics.end_time {
        return t;
    }
    let bunch = s.beam.as_ref().map(|b| bunch_window(b).1).unwrap_or(0.0);
    if !plan.hydro {
        return bunch.max(1e-12);
    }
    let mut ext = 0.0f64;
    for b in &s.target.bodies {
        let (lo, hi) = b.shape.bounds();
        for a in 0..3 {
            ext = ext.max(hi[a] - lo[a]);
        }
    }
    bunch + 2.0 * ext / c_max
}

/// Start and end (s, relative to the pulse start) of the bunch's power.
pub fn bunch_window(b: &crate::scene::Beam) -> (f64, f64) {
    (0.0, crate::beam::BunchSpec { profile: b.profile, duration: b.duration }.length())
}

pub fn estimate(s: &Scene, plan: &Plan) -> Estimate {
    let eos = init::build_eos(s).unwrap_or_default();
    let c_max = if eos.is_empty() { 1.0 } else { max_sound_speed(s, &eos) };
    let g = s.target.domain.grid();
    let h = g.dx.iter().cloned().fold(f64::INFINITY, f64::min);
    let end_time = dynamic_end_time(s, plan, c_max);
    let dt = if plan.hydro { s.numerics.cfl * h / c_max } else { end_time / 8.0 };
    let (rays, ray_note) = super::deposition::ray_count(s);
    Estimate { end_time, dt, c_max, steps: (end_time / dt).ceil() as usize + 8, rays, ray_note }
}

/// What a run returns.
pub struct RunOutcome {
    pub results: Results,
    /// verdict.json content.
    pub verdict: serde_json::Value,
    /// The worst value of every criterion (for error estimates by a convergence study).
    pub observations: Vec<crate::verdict::Observation>,
}

/// The run's per-step bookkeeping.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct Book {
    history: History,
    probe_cells: Vec<Option<[usize; 3]>>,
    dt_history: Vec<DtRecord>,
    peaks: Peaks,
    pulse: PulsePeaks,
    pulses: Vec<PulsePeaks>,
    criteria: CriteriaTracker,
    peak_maps: Vec<PeakMap>,
    /// On a distributed state: the peak maps of the rank's box grid (own cells), gathered
    /// onto rank 0 into `peak_maps` at the end of the run and for a checkpoint.
    #[serde(skip)]
    box_maps: Vec<PeakMap>,
    ke_peak: f64,
    initial_energy: f64,
    /// Kinetic energy removed by the between-pulse relaxations so far (J).
    #[serde(default)]
    damped_energy: f64,
}

/// Σ m e over particles (J) and Σ ½ m u² (J).
pub fn energies(p: &crate::particles::Particles) -> (f64, f64) {
    energies_in(p, &|_| true)
}

/// [`energies`] over the particles `keep` selects.
fn energies_in(p: &crate::particles::Particles, keep: &dyn Fn(usize) -> bool) -> (f64, f64) {
    let mut tot = 0.0;
    let mut ke = 0.0;
    for i in (0..p.len()).filter(|&i| keep(i)) {
        let u2 = p.u[0][i] * p.u[0][i] + p.u[1][i] * p.u[1][i] + p.u[2][i] * p.u[2][i];
        tot += p.mass[i] * p.e[i];
        ke += 0.5 * p.mass[i] * u2;
    }
    (tot, ke)
}

/// Refresh temperature (and p, c when hydro is off) from the EOS after energy changed.
fn refresh_eos(st: &mut State, eos: &[EosModel], melt: &mut Vec<f64>) {
    use rayon::prelude::*;
    let p = &mut st.particles;
    let n = p.len();
    melt.resize(n, 0.0);
    let res: Vec<(f64, f64, f64, f64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let e = p.internal_energy(i);
            let m = &eos[p.material[i] as usize];
            let s = m.eval(p.rho[i], e);
            (s.p, s.c, s.t, m.melt_fraction(p.rho[i], e))
        })
        .collect();
    for (i, r) in res.into_iter().enumerate() {
        p.p[i] = r.0;
        p.c[i] = r.1;
        p.temperature[i] = r.2;
        melt[i] = r.3;
    }
}

/// Append a history row and update peaks, criteria and the peak maps. `dist`: the state
/// is a rank's part of a distributed one (its own particles and ghost copies): the values
/// are reduced over the ranks and the maps kept on its box grid.
fn record(book: &mut Book, s: &Scene, st: &State, melt: &[f64], dist: Option<&Distributed>) {
    let p = &st.particles;
    let d = derive(p);
    let (tot, ke) = match dist {
        Some(ds) => {
            let (t, k) = energies_in(p, &|i| ds.is_own(i));
            let mut v = [t, k];
            ds.sums(&mut v);
            (v[0], v[1])
        }
        None => energies(p),
    };
    let mut row = vec![st.time];
    let imax = |v: &[f64]| -> (f64, usize) {
        let mut b = (f64::NEG_INFINITY, 0);
        for (i, &x) in v.iter().enumerate() {
            if x > b.0 {
                b = (x, i)
            }
        }
        b
    };
    let (tmax, ti) = imax(&p.temperature);
    let (pmax, _) = imax(&p.p);
    let (vm, _) = imax(&d.von_mises);
    let (mp, _) = imax(&d.max_principal);
    let por = p.damage.as_ref().map(|dm| dm.vp.iter().cloned().fold(0.0, f64::max)).unwrap_or(0.0);
    let eps = p.strength.as_ref().map(|x| x.eps_p.iter().cloned().fold(0.0, f64::max)).unwrap_or(0.0);
    let [tmax, pmax, vm, mp, por, eps] = match dist {
        Some(ds) => {
            let mut v = [tmax, pmax, vm, mp, por, eps];
            ds.maxes(&mut v);
            v
        }
        None => [tmax, pmax, vm, mp, por, eps],
    };
    row.extend([tmax, pmax]);
    if p.strength.is_some() {
        row.extend([vm, mp]);
    } else {
        row.push(mp);
    }
    if p.damage.is_some() {
        row.push(por);
    }
    row.extend([ke, tot, st.deposited_energy]);
    if book.history.columns.iter().any(|c| c == "damped_energy_J") {
        row.push(book.damped_energy);
    }
    // probes: the particle nearest to the probe's cell centre
    for pc in &book.probe_cells {
        let near = pc.and_then(|c| nearest_particle(st, c));
        let get = |v: &[f64]| near.map(|n| v[n.1]).unwrap_or(0.0);
        let mut vals = vec![near.map_or(f64::INFINITY, |n| n.0), get(&p.temperature), get(&p.p)];
        if p.strength.is_some() {
            vals.push(get(&d.von_mises));
        }
        vals.push(get(&p.rho));
        for a in 0..3 {
            vals.push(get(&p.u[a]));
        }
        if let Some(ds) = dist {
            vals = ds.nearest(&vals);
        }
        row.extend(&vals[1..]);
    }
    book.history.rows.push(row);
    let pk = &mut book.peaks;
    if tmax > pk.temperature {
        pk.temperature = tmax;
        pk.temperature_time = st.time;
        let _ = ti;
    }
    pk.pressure = pk.pressure.max(pmax);
    if vm > pk.von_mises {
        pk.von_mises = vm;
        pk.von_mises_time = st.time;
    }
    pk.max_principal = pk.max_principal.max(mp);
    pk.plastic_strain = pk.plastic_strain.max(eps);
    pk.porosity = pk.porosity.max(por);
    let pp = &mut book.pulse;
    pp.peak_temperature_K = pp.peak_temperature_K.max(tmax);
    pp.max_von_mises_Pa = pp.max_von_mises_Pa.max(vm);
    pp.max_principal_stress_Pa = pp.max_principal_stress_Pa.max(mp);
    pp.plastic_strain = pp.plastic_strain.max(eps);
    pp.max_porosity = pp.max_porosity.max(por);
    book.ke_peak = book.ke_peak.max(ke);
    book.criteria.observe(s, &st.materials, p, &d, melt, st.time, st.pulse);
    // keep maps of the worst instants (a distributed state: of the rank's box grid; the
    // decision is the same on every rank, from the reduced peaks)
    let keep = |name: &str, label: &str, book: &mut Book, q: &[f64], units: &str| {
        let (g, maps) = match dist {
            Some(ds) => (ds.grid(), &mut book.box_maps),
            None => (&st.grid, &mut book.peak_maps),
        };
        let f = Field { name: name.into(), units: units.into(), ncomp: 1, data: transfer::cell_max(g, p, q) };
        match maps.iter_mut().find(|m| m.field.name == name) {
            Some(m) => {
                m.time = st.time;
                m.field = f;
            }
            None => maps.push(PeakMap { label: label.into(), time: st.time, field: f }),
        }
    };
    if tmax >= book.peaks.temperature && book.peaks.temperature_time == st.time {
        keep("temperature", "temperature at its peak", book, &p.temperature, "K");
    }
    if p.strength.is_some() && vm > 0.0 && book.peaks.von_mises_time == st.time {
        keep("von_mises", "von Mises stress at its peak", book, &d.von_mises, "Pa");
    }
    if mp > 0.0 && mp >= book.peaks.max_principal {
        keep("max_principal_stress", "largest principal stress at its peak", book, &d.max_principal, "Pa");
    }
}

/// The peak maps of a distributed state's `book` on rank 0's whole grid: the box maps
/// gathered from the ranks' own cells replace the whole-grid maps of the same name (kept
/// before the state was scattered, after a restart); the other ranks get none. Every
/// rank must call it.
fn gathered_maps(book: &Book, ds: &Distributed) -> Result<Vec<PeakMap>, String> {
    let mut out = book.peak_maps.clone();
    for m in &book.box_maps {
        let Some(data) = ds.gather_cells_root(&m.field.data, 1)? else { continue };
        let f = Field { data, ..m.field.clone() };
        match out.iter_mut().find(|w| w.field.name == m.field.name) {
            Some(w) => *w = PeakMap { field: f, ..m.clone() },
            None => out.push(PeakMap { field: f, ..m.clone() }),
        }
    }
    Ok(if ds.comm().is_root() { out } else { vec![] })
}

/// The cell fields of a snapshot: on a distributed state computed on each rank's box grid
/// and gathered onto rank 0 (the other ranks keep none: rank 0 writes the outputs).
fn snapshot_fields(s: &Scene, plan: &Plan, st: &State, dist: Option<&Distributed>) -> Result<Vec<Field>, String> {
    let Some(ds) = dist else {
        let cm = transfer::cell_matter(&st.grid, &st.particles, st.materials.len());
        return Ok(fields_of(s, plan, st, &cm));
    };
    let g = ds.grid();
    let cm = transfer::cell_matter(g, &st.particles, st.materials.len());
    let mut out = vec![];
    for f in fields_on(s, plan, g, &st.particles, st.deposited_per_cell.as_deref(), &cm) {
        if let Some(data) = ds.gather_cells_root(&f.data, f.ncomp)? {
            out.push(Field { data, ..f });
        }
    }
    Ok(out)
}

/// The particle nearest to the centre of cell `c` within two cell diagonals: (squared
/// distance, index).
fn nearest_particle(st: &State, c: [usize; 3]) -> Option<(f64, usize)> {
    let g = &st.grid;
    let x = g.cell_center(c[0], c[1], c[2]);
    let p = &st.particles;
    let mut best = (f64::INFINITY, None);
    let lim = (g.dx[0].powi(2) + g.dx[1].powi(2) + g.dx[2].powi(2)) * 4.0;
    for i in 0..p.len() {
        let d2 = (p.x[0][i] - x[0]).powi(2) + (p.x[1][i] - x[1]).powi(2) + (p.x[2][i] - x[2]).powi(2);
        if d2 < best.0 && d2 < lim {
            best = (d2, Some(i));
        }
    }
    best.1.map(|i| (best.0, i))
}

fn history_columns(s: &Scene, plan: &Plan, relaxes: bool) -> Vec<String> {
    let mut c = vec!["time_s".to_string(), "max_temperature_K".into(), "max_pressure_Pa".into()];
    if plan.strength {
        c.push("max_von_mises_Pa".into());
    }
    c.push("max_principal_stress_Pa".into());
    if plan.damage {
        c.push("max_porosity".into());
    }
    c.extend(["kinetic_energy_J".to_string(), "total_energy_J".into(), "deposited_energy_J".into()]);
    if relaxes {
        c.push("damped_energy_J".into());
    }
    for pr in &s.target.probes {
        c.push(format!("{}.temperature_K", pr.name));
        c.push(format!("{}.pressure_Pa", pr.name));
        if plan.strength {
            c.push(format!("{}.von_mises_Pa", pr.name));
        }
        c.push(format!("{}.density_kg_per_m3", pr.name));
        for a in ["x", "y", "z"] {
            c.push(format!("{}.velocity_{a}_m_per_s", pr.name));
        }
    }
    c
}

/// When to write checkpoints.
#[derive(Clone, Debug, PartialEq)]
pub enum CheckpointEvery {
    /// Every n accepted steps.
    Steps(u64),
    /// Every this much simulated time (s).
    SimTime(f64),
    /// Every this much wall-clock time (s).
    Wall(f64),
}

impl CheckpointEvery {
    /// Parse "100 steps", "2 us" (simulated time) or "10 min wall".
    pub fn parse(s: &str) -> Result<CheckpointEvery, String> {
        let t = s.trim();
        if let Some(n) = t.strip_suffix("steps").or_else(|| t.strip_suffix("step")) {
            return n.trim().parse::<u64>().ok().filter(|&n| n > 0).map(CheckpointEvery::Steps).ok_or_else(|| format!("`{s}`: expected a positive whole number of steps"));
        }
        if let Some(w) = t.strip_suffix("wall") {
            return crate::units::parse_quantity(w, crate::units::TIME).ok().filter(|&x| x > 0.0).map(CheckpointEvery::Wall).ok_or_else(|| format!("`{s}`: expected a wall-clock time such as \"10 min wall\""));
        }
        crate::units::parse_quantity(t, crate::units::TIME)
            .ok()
            .filter(|&x| x > 0.0)
            .map(CheckpointEvery::SimTime)
            .ok_or_else(|| format!("`{s}`: expected \"N steps\", a simulated time such as \"2 us\", or \"10 min wall\""))
    }
}

/// Loop position, saved in checkpoints.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
struct Progress {
    /// Current pulse.
    k: usize,
    /// The pulse's bookkeeping has been started.
    in_pulse: bool,
    next_snap: usize,
    rec_every: u64,
    since: u64,
    steady_from: Option<usize>,
    /// Wall-clock seconds spent before the last restart.
    wall_before: f64,
}

/// What a checkpoint holds besides the State.
fn encode_extra(s: &Scene, prog: &Progress, book: &Book, snapshots: &[Snapshot], caches: &[Vec<u32>]) -> Result<Vec<u8>, String> {
    let mut w = crate::io::checkpoint::Writer::new();
    w.str(&serde_json::to_string(s).map_err(|e| e.to_string())?);
    w.str(&serde_json::to_string(prog).map_err(|e| e.to_string())?);
    let mut b = book.clone();
    let hist = std::mem::take(&mut b.history);
    w.str(&serde_json::to_string(&b).map_err(|e| format!("checkpoint bookkeeping: {e}"))?);
    w.history(&hist);
    w.str(&serde_json::to_string(snapshots).map_err(|e| e.to_string())?);
    w.str(&serde_json::to_string(caches).map_err(|e| e.to_string())?);
    Ok(w.into_bytes())
}

type Extra = (Scene, Progress, Book, Vec<Snapshot>, Vec<Vec<u32>>);

fn decode_extra(bytes: &[u8]) -> Result<Extra, String> {
    let mut r = crate::io::checkpoint::Reader::new(bytes);
    let bad = |e: serde_json::Error| format!("checkpoint: bookkeeping unreadable: {e}");
    let scene: Scene = serde_json::from_str(&r.str()?).map_err(bad)?;
    let prog: Progress = serde_json::from_str(&r.str()?).map_err(bad)?;
    let mut book: Book = serde_json::from_str(&r.str()?).map_err(bad)?;
    book.history = r.history()?;
    let snaps: Vec<Snapshot> = serde_json::from_str(&r.str()?).map_err(bad)?;
    let caches: Vec<Vec<u32>> = serde_json::from_str(&r.str()?).map_err(bad)?;
    Ok((scene, prog, book, snaps, caches))
}

/// The scene a checkpoint was written for (to resume it).
pub fn checkpoint_scene(path: &std::path::Path) -> Result<Scene, String> {
    let (_, extra) = crate::io::checkpoint::read_checkpoint(path)?;
    Ok(decode_extra(&extra)?.0)
}

/// Run a scene to the end. Errors are run errors (a step that could not be made good);
/// an interrupted run writes a checkpoint and returns [`RunError::Interrupted`].
pub fn run(s: &Scene, opts: &RunOptions) -> Result<RunOutcome, String> {
    run_resumable(s, opts, None).map_err(|e| e.to_string())
}

/// Why a run stopped without a result.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Failed(String),
    #[error("interrupted at t = {time:.6e} s (step {step}); checkpoint written to {path}")]
    Interrupted { path: String, time: f64, step: u64 },
}

impl From<String> for RunError {
    fn from(s: String) -> Self {
        RunError::Failed(s)
    }
}

/// Fresh state of a scene.
/// The state at t = 0; on a distributed run (`dist`) only the rank's box with its ghost
/// layers (the rank's part of the whole store, in its order).
fn fresh_state(s: &Scene, plan: &Plan, eos: &[EosModel], dist: Option<&Distributed>) -> Result<State, String> {
    let grid = s.target.domain.grid();
    let mut particles = init::particles_in(s, eos, dist.map(|d| d.box_cells()).as_ref());
    let empty = match dist {
        Some(ds) => ds.sum(particles.len() as f64) == 0.0,
        None => particles.is_empty(),
    };
    if empty {
        return Err("no matter in the domain: every body lies between cell centres".into());
    }
    if plan.strength {
        let n = particles.len();
        particles.strength = Some(crate::particles::StrengthFields { s: std::array::from_fn(|_| vec![0.0; n]), eps_p: vec![0.0; n] });
    }
    if plan.damage {
        let n = particles.len();
        let vp0: Vec<f64> = particles.material.iter().map(|&m| s.target.materials[m as usize].damage.as_ref().map(|d| d.vp0).unwrap_or(0.0)).collect();
        particles.damage = Some(crate::particles::DamageFields { vp: vp0, sigma_max: vec![0.0; n], fractured: vec![0; n] });
    }
    Ok(State {
        grid: grid.clone(),
        materials: s.target.materials.clone(),
        particles,
        time: 0.0,
        step: 0,
        pulse: 0,
        deposited_energy: 0.0,
        escaped_energy: 0.0,
        // a rank of a distributed run: its box grid's cells (`Distributed::scatter`)
        deposited_per_cell: plan.deposition.then(|| vec![0.0; dist.map_or(grid.cells(), |d| d.grid().cells())]),
        boundary_energy_loss: 0.0,
    })
}

/// Run, or resume from `restart` (a checkpoint file) when given.
pub fn run_resumable(s_in: &Scene, opts: &RunOptions, restart: Option<&std::path::Path>) -> Result<RunOutcome, RunError> {
    let wall = Instant::now();
    let start_time = now_rfc3339();
    let (s_owned, mut st, mut prog, mut book, mut snapshots, caches) = match restart {
        Some(path) => {
            let (st, extra) = crate::io::checkpoint::read_checkpoint(path)?;
            let (scene, prog, book, snaps, caches) = decode_extra(&extra)?;
            (scene, Some(st), prog, Some(book), snaps, caches)
        }
        None => (s_in.clone(), None, Progress { rec_every: 1, ..Default::default() }, None, vec![], vec![]),
    };
    let s = &s_owned;
    let plan = Plan::new(s);
    let eos = init::build_eos(s)?;
    let grid = s.target.domain.grid();
    // MPI: the dynamic phases on a distributed state when the grid allows (`parallel::dist`)
    let mut dist = if plan.hydro { super::stages::distributed(s, &plan)? } else { None };
    let fresh = st.is_none();
    let mut st = match st.take() {
        Some(x) => x,
        None => fresh_state(s, &plan, &eos, dist.as_ref())?,
    };
    // a fresh distributed run holds its box from the start (a restart scatters the whole
    // state it read at its first dynamic pulse)
    if let Some(ds) = dist.as_mut().filter(|_| fresh) {
        ds.scatter(&mut st, &[]);
    }
    let c_max = max_sound_speed(s, &eos);
    let end_time = dynamic_end_time(s, &plan, c_max);
    let mut melt = vec![0.0; st.particles.len()];
    if restart.is_some() {
        refresh_melt(&st, &eos, &mut melt);
    } else {
        refresh_eos(&mut st, &eos, &mut melt);
    }

    // the stages of the plan, in order
    let mut dep = if plan.deposition { Some(super::deposition::DepositionStage::new(s)?) } else { None };
    let mut dynamic: Vec<Box<dyn Stage>> = vec![];
    if plan.hydro {
        dynamic.push(super::stages::hydro(s, &plan, &eos)?);
    }
    if plan.damage {
        dynamic.push(super::stages::damage(s)?);
    }
    // with it the replicated hydro stage (grid-sized arrays) is built only for the
    // between-pulse relaxation (`parallel::dist::Parked` holds its remap ranges till then)
    let mut parked = false;
    if let Some(h) = dynamic.first_mut().filter(|_| dist.is_some()) {
        *h = Box::new(crate::parallel::dist::Parked::default());
        parked = true;
    }
    let mut thermal = if plan.thermal { Some(super::stages::ThermalStage::new(s)?) } else { None };
    let n_pulses = s.beam.as_ref().map(|b| b.pulses.count).unwrap_or(1);
    // between pulses: quasi-static relaxation when there is strength to hold residual stress
    let quasi_static = (plan.hydro && plan.strength && s.numerics.quasi_static == crate::scene::QuasiStaticMode::Auto).then(|| quasi_static_params(s, &eos));
    for (stg, c) in dynamic.iter_mut().zip(caches) {
        stg.set_cache(c);
    }

    let mut book = match book.take() {
        Some(b) => b,
        None => {
            let ds = dist.as_ref().filter(|d| d.active);
            let e0 = match ds {
                Some(ds) => ds.sum(energies_in(&st.particles, &|i| ds.is_own(i)).0),
                None => energies(&st.particles).0,
            };
            let mut b = Book {
                history: History { columns: history_columns(s, &plan, quasi_static.is_some() && n_pulses > 1), rows: vec![] },
                probe_cells: s.target.probes.iter().map(|p| grid.cell_of(p.at)).collect(),
                dt_history: vec![],
                peaks: Peaks::default(),
                pulse: PulsePeaks::default(),
                pulses: vec![],
                criteria: CriteriaTracker::new(s, plan.hydro),
                peak_maps: vec![],
                box_maps: vec![],
                ke_peak: 0.0,
                initial_energy: e0,
                damped_energy: 0.0,
            };
            if let Some(ds) = ds {
                b.criteria.fatigue_on(ds.grid(), |v| ds.to_box(v, 1));
            }
            record(&mut b, s, &st, &melt, ds);
            b
        }
    };
    book.criteria.attach(s);
    let period = s.beam.as_ref().map(|b| b.pulses.period).unwrap_or(end_time);
    let est_steps = (end_time / (if plan.hydro { s.numerics.cfl * grid.dx.iter().cloned().fold(f64::INFINITY, f64::min) / c_max } else { end_time / 8.0 })).ceil() as u64 + 8;
    let bar = progress_bar(opts.progress, est_steps * n_pulses as u64);
    let comm = crate::parallel::world();
    let cancelled = || opts.cancel.as_ref().map(|c| c.load(Ordering::Relaxed)).unwrap_or(false);
    // the copy a rejected step is undone from, filled before each step
    let mut backup = crate::particles::Particles::default();
    let mut last_ck = (st.step, st.time, Instant::now());

    while prog.k < n_pulses {
        let k = prog.k;
        let t_pulse = k as f64 * period;
        st.pulse = k;
        // the dynamic phase runs for the first pulses and the last; the others only
        // deposit and conduct (numerics.dynamic_pulses)
        let dynamic_pulse = plan.hydro && (k < s.numerics.dynamic_pulses || k + 1 == n_pulses);
        if !prog.in_pulse {
            book.pulse = PulsePeaks { pulse: k, dynamic: dynamic_pulse, ..Default::default() };
            prog.in_pulse = true;
        }
        book.criteria.set_stress(dynamic_pulse);
        let phase_wall = Instant::now();
        let t_end = if plan.hydro && !dynamic_pulse {
            // the whole bunch in one deposition step, matter at rest
            t_pulse + s.beam.as_ref().map(|b| bunch_window(b).1).unwrap_or(0.0)
        } else {
            t_pulse + end_time
        };
        // a distributed phase: the rank keeps its slab (before the pulse's rays are drawn,
        // so that the whole state and the rays are not held at once)
        if let Some(ds) = dist.as_mut().filter(|d| dynamic_pulse && !d.active && st.time < t_end * (1.0 - 1e-12)) {
            let cache = dynamic.first().map(|h| h.cache()).unwrap_or_default();
            ds.scatter(&mut st, &cache);
            book.criteria.fatigue_on(ds.grid(), |v| ds.to_box(v, 1));
            if let Some(h) = dynamic.first_mut().filter(|_| !parked) {
                *h = Box::new(crate::parallel::dist::Parked::default());
                parked = true;
            }
            backup = st.particles.clone();
            melt = Vec::new();
            refresh_melt(&st, &eos, &mut melt);
            // the whole state, its backup and the replicated stage are freed
            crate::parallel::return_freed_heap();
        }
        if let Some(d) = dep.as_mut() {
            d.start_pulse(s, k, t_pulse)?;
        }
        while st.time < t_end * (1.0 - 1e-12) {
            // checkpoints: when due, and on SIGINT/SIGTERM
            let stop = cancelled();
            let due = match &opts.checkpoint_every {
                Some(CheckpointEvery::Steps(n)) => st.step >= last_ck.0 + n,
                Some(CheckpointEvery::SimTime(t)) => st.time >= last_ck.1 + t,
                Some(CheckpointEvery::Wall(t)) => last_ck.2.elapsed().as_secs_f64() >= *t,
                None => false,
            };
            // MPI: a signal or the wall clock may reach the ranks at different steps
            let [stop, due] = crate::parallel::any(&*comm, [stop, due]);
            if (due || stop) && opts.checkpoint_path.is_some() {
                let path = opts.checkpoint_path.as_ref().unwrap();
                let mut p2 = prog.clone();
                p2.wall_before += wall.elapsed().as_secs_f64();
                let mut caches: Vec<Vec<u32>> = dynamic.iter().map(|d| d.cache()).collect();
                // a distributed state is gathered onto rank 0 for the checkpoint
                let mut whole = None;
                let mut ck_book = None;
                if let Some(ds) = dist.as_ref().filter(|d| d.active) {
                    let (parts, cs) = ds.gather_root(&mut st.particles, false)?;
                    caches[0] = cs;
                    // each rank updated the specific energy deposited on its own cells
                    let dep = match st.deposited_per_cell.as_ref() {
                        Some(d) => ds.gather_cells_root(d, 1)?,
                        None => None,
                    };
                    let mut b = book.clone();
                    b.criteria = ds.merged_criteria(&mut b.criteria, s)?;
                    if let Some(f) = ds.gathered_fatigue(&b.criteria)? {
                        b.criteria.set_whole_fatigue(f);
                    }
                    b.peak_maps = gathered_maps(&book, ds)?;
                    ck_book = Some(b);
                    whole = Some(State {
                        grid: st.grid.clone(),
                        materials: st.materials.clone(),
                        particles: parts,
                        time: st.time,
                        step: st.step,
                        pulse: st.pulse,
                        deposited_energy: st.deposited_energy,
                        escaped_energy: st.escaped_energy,
                        deposited_per_cell: dep,
                        boundary_energy_loss: st.boundary_energy_loss,
                    });
                }
                let extra = encode_extra(s, &p2, ck_book.as_ref().unwrap_or(&book), &snapshots, &caches)?;
                if comm.is_root() {
                    if let Some(dir) = path.parent() {
                        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
                    }
                    crate::io::checkpoint::write_checkpoint(path, whole.as_ref().unwrap_or(&st), &extra)?;
                }
                last_ck = (st.step, st.time, Instant::now());
                if stop {
                    if let Some(b) = &bar {
                        b.abandon();
                    }
                    return Err(RunError::Interrupted { path: path.display().to_string(), time: st.time, step: st.step });
                }
            } else if stop {
                return Err(RunError::Failed("interrupted (no checkpoint path set)".into()));
            }
            // dt: the smallest stage limit, the bunch resolution, snapshots, the phase end
            let mut lim = DtLimit { dt: t_end - st.time, reason: "end".into(), cell: None };
            let mut consider = |l: Option<DtLimit>| {
                if let Some(l) = l {
                    if l.dt < lim.dt {
                        lim = l;
                    }
                }
            };
            if dynamic_pulse {
                for (j, stg) in dynamic.iter().enumerate() {
                    match dist.as_ref().filter(|d| d.active) {
                        Some(ds) if j == 0 => consider(ds.dt_limit(&st)),
                        _ => consider(stg.dt_limit(&st)),
                    }
                }
                if let Some(d) = dep.as_ref() {
                    consider(d.dt_limit(&st));
                }
            } else if !plan.hydro && k == 0 {
                // the first pulse resolves the bunch's power in time; later pulses of a
                // deposition-only train deposit each bunch in one step
                if let Some(d) = dep.as_ref() {
                    consider(d.dt_limit(&st));
                }
            }
            if !plan.hydro && dep.is_none() {
                consider(Some(DtLimit { dt: end_time / s.numerics.thermal_steps as f64, reason: "thermal".into(), cell: None }));
            }
            if k == 0 {
                if let Some(&ts) = s.output.snapshots.get(prog.next_snap) {
                    if ts > st.time && ts - st.time < lim.dt {
                        lim = DtLimit { dt: ts - st.time, reason: "snapshot".into(), cell: None };
                    }
                }
            }
            let mut dt = lim.dt;
            if !(dt > 0.0) || !dt.is_finite() {
                return Err(format!("time step collapsed to {dt:e} s at t = {:.6e} s ({})", st.time, lim.reason).into());
            }
            // try the step, retrying with a smaller dt on a violation
            let mut tries = 0;
            let (e_dep_before, e_esc_before, loss_before) = (st.deposited_energy, st.escaped_energy, st.boundary_energy_loss);
            let dep_cells_before = if plan.hydro { st.deposited_per_cell.clone() } else { None };
            backup.clone_from(&st.particles);
            loop {
                let r = (|| -> Result<(), StageError> {
                    if let Some(d) = dep.as_mut() {
                        match dist.as_ref().filter(|x| x.active) {
                            Some(ds) => d.run_spread(&mut st, dt, Some(ds as &dyn Spread))?,
                            None => d.run(&mut st, dt)?,
                        }
                    }
                    if dynamic_pulse {
                        for (j, stg) in dynamic.iter_mut().enumerate() {
                            match dist.as_mut().filter(|x| x.active) {
                                Some(ds) if j == 0 => ds.run_hydro(&mut st, dt)?,
                                _ => stg.run(&mut st, dt)?,
                            }
                        }
                    }
                    if let Some(th) = thermal.as_mut() {
                        if !plan.hydro && !plan.deposition {
                            th.run(&mut st, dt)?;
                        }
                    }
                    Ok(())
                })();
                // a distributed state: every rank accepts the step or none does
                let r = match dist.as_ref().filter(|d| d.active) {
                    Some(_) => {
                        let [bad, fatal] = crate::parallel::any(&*comm, [r.is_err(), matches!(r, Err(StageError::Fatal(_)))]);
                        match r {
                            Err(StageError::Fatal(m)) => Err(StageError::Fatal(m)),
                            _ if fatal => Err(StageError::Fatal("a step failed on another rank".into())),
                            Err(v) => Err(v),
                            Ok(()) if bad => Err(StageError::Violation { what: "a violation on another rank".into(), particle: usize::MAX, cell: None, time: st.time, state: String::new() }),
                            Ok(()) => Ok(()),
                        }
                    }
                    None => r,
                };
                match r {
                    Ok(()) => break,
                    Err(StageError::Fatal(m)) => return Err(m.into()),
                    Err(StageError::Violation { what, particle, cell, time, state }) => {
                        tries += 1;
                        if tries > s.numerics.max_retries {
                            return Err(format!(
                                "step rejected {tries} times (dt down to {dt:.3e} s): {what} in particle {particle} (cell {cell:?}) at t = {time:.6e} s; state: {state}"
                            )
                            .into());
                        }
                        st.particles.clone_from(&backup);
                        for stg in dynamic.iter_mut() {
                            stg.invalidate();
                        }
                        if let Some(ds) = dist.as_mut() {
                            ds.invalidate();
                        }
                        st.deposited_energy = e_dep_before;
                        st.escaped_energy = e_esc_before;
                        st.boundary_energy_loss = loss_before;
                        if dep_cells_before.is_some() {
                            st.deposited_per_cell = dep_cells_before.clone();
                        }
                        dt *= 0.5;
                        lim.reason = format!("retry after {what}");
                    }
                }
            }
            if let Some(ds) = dist.as_mut().filter(|d| d.active) {
                ds.exchange(&mut st)?;
            }
            st.time += dt;
            st.step += 1;
            if dynamic_pulse {
                refresh_eos_temperature(&mut st, &eos, &mut melt);
            } else {
                refresh_eos(&mut st, &eos, &mut melt);
            }
            book.dt_history.push(DtRecord { time: st.time - dt, dt, limiter: lim.reason.clone(), cell: lim.cell });
            if let Some(b) = &bar {
                b.inc(1);
            }
            // snapshots
            let snap_due = k == 0 && s.output.snapshots.get(prog.next_snap).map(|&ts| st.time >= ts * (1.0 - 1e-12)).unwrap_or(false);
            prog.since += 1;
            if prog.since >= prog.rec_every || snap_due || st.time >= t_end * (1.0 - 1e-12) {
                prog.since = 0;
                let ds = dist.as_ref().filter(|d| d.active);
                record(&mut book, s, &st, &melt, ds);
                if book.history.rows.len() > 4000 {
                    prog.rec_every = 4;
                }
                if snap_due {
                    let fields = snapshot_fields(s, &plan, &st, ds)?;
                    snapshots.push(Snapshot { time: st.time, fields });
                    prog.next_snap += 1;
                }
            }
            // ring-down: the waves have decayed well below their peak after the bunch
            if dynamic_pulse && s.numerics.end_time.is_none() {
                if let Some(b) = &s.beam {
                    let ke = match dist.as_ref().filter(|d| d.active) {
                        Some(ds) => ds.sum(energies_in(&st.particles, &|i| ds.is_own(i)).1),
                        None => energies(&st.particles).1,
                    };
                    if st.time > t_pulse + 4.0 * bunch_window(b).1 && book.ke_peak > 0.0 && ke < s.numerics.ringdown_fraction * book.ke_peak {
                        break;
                    }
                }
            }
        }
        // a distributed state stays distributed between the pulses (cooling and
        // relaxation run on the ranks' boxes); the criteria are merged at every phase end
        if let Some(ds) = dist.as_ref().filter(|d| d.active) {
            book.criteria = ds.merged_criteria(&mut book.criteria, s)?;
        }
        book.pulse.phase_time_s = phase_wall.elapsed().as_secs_f64();
        // cooling to the next pulse, then the matter is brought to rest in equilibrium
        // with its new temperature field
        if k + 1 < n_pulses {
            let t_next = t_pulse + period;
            if let Some(th) = thermal.as_mut() {
                let dur = t_next - st.time;
                let before = th.halvings;
                // the run's first cooling: its time error, from the plan with halved steps
                let start = book.pulses.is_empty().then(|| st.clone());
                let steps = s.numerics.thermal_steps;
                book.pulse.cooling_steps = match dist.as_mut().filter(|d| d.active) {
                    // the ghost copies are refreshed from their owners at its end
                    Some(ds) => th.cool_distributed(&mut st, ds, dur, steps).map_err(|e| e.to_string())?,
                    None => th.cool(&mut st, dur, steps).map_err(|e| e.to_string())?,
                };
                book.pulse.cooling_halvings = th.halvings - before;
                if let Some(start) = start {
                    let ds = dist.as_mut().filter(|d| d.active);
                    book.pulse.cooling_time_error_bound_K = Some(th.time_error(start, &st, dur, steps, ds).map_err(|e| e.to_string())?);
                }
            }
            st.time = t_next;
            if plan.hydro {
                // quasi-static relaxation after a simulated pulse and before the next
                // simulated one; between two deposition-only pulses (whose stresses are
                // not computed) and without strength the free expansion
                let next_dynamic = k + 1 < s.numerics.dynamic_pulses || k + 2 == n_pulses;
                match &quasi_static {
                    Some(q) if (dynamic_pulse || next_dynamic) && dist.as_ref().is_some_and(|d| d.active) => {
                        let ds = dist.as_mut().ok_or_else(|| RunError::from("distributed relaxation without a distributed state".to_string()))?;
                        let mut others: Vec<&mut dyn Stage> = dynamic.iter_mut().skip(1).map(|b| b.as_mut() as &mut dyn Stage).collect();
                        let r = relax::relax_distributed(&mut st, ds, &mut others, q)?;
                        book.damped_energy += r.damped_energy_J;
                        book.pulse.relaxation = Some(r);
                    }
                    Some(q) if dynamic_pulse || next_dynamic => {
                        if parked {
                            // the replicated stage for a relaxation no distributed phase preceded
                            let cache = dynamic[0].cache();
                            dynamic[0] = super::stages::hydro(s, &plan, &eos)?;
                            dynamic[0].set_cache(cache);
                            parked = false;
                        }
                        let mut stages: Vec<&mut dyn Stage> = dynamic.iter_mut().map(|b| b.as_mut() as &mut dyn Stage).collect();
                        let r = relax::relax(&mut st, &mut stages, q)?;
                        book.damped_energy += r.damped_energy_J;
                        book.pulse.relaxation = Some(r);
                    }
                    _ => {
                        // the specific total energy is kept: the kinetic energy of the
                        // waves left becomes heat
                        for a in 0..3 {
                            for v in st.particles.u[a].iter_mut() {
                                *v = 0.0;
                            }
                        }
                        relax_to_zero_pressure(&mut st, &eos);
                    }
                }
            }
            if thermal.is_some() || plan.hydro {
                refresh_eos(&mut st, &eos, &mut melt);
                let ds = dist.as_ref().filter(|d| d.active);
                record(&mut book, s, &st, &melt, ds);
                // snapshots asked for after the first dynamic phase: the state at the
                // second pulse's start
                while k == 0 && s.output.snapshots.get(prog.next_snap).is_some_and(|&ts| ts <= t_next * (1.0 + 1e-12)) {
                    let fields = snapshot_fields(s, &plan, &st, ds)?;
                    snapshots.push(Snapshot { time: st.time, fields });
                    prog.next_snap += 1;
                }
            }
        }
        let ds = dist.as_ref().filter(|d| d.active);
        book.pulse.end_mean_temperature_K = mean_temperature(&st, ds);
        let mut resid = [derive(&st.particles).von_mises.iter().cloned().fold(0.0, f64::max)];
        if let Some(ds) = ds {
            ds.maxes(&mut resid);
        }
        book.pulse.residual_von_mises_Pa = resid[0];
        book.pulses.push(book.pulse.clone());
        prog.in_pulse = false;
        prog.k += 1;
        // cyclic steady state: the pulse-to-pulse changes of the peak and mean temperature
        // (and of the residual stress) decay geometrically toward the periodic state; with
        // ratio r from the last three changes the change still to come is Δ r/(1 − r).
        // Pulsing stops once that is below numerics.steady_tolerance of the value; the
        // remaining pulses take the extrapolated limit.
        let np = book.pulses.len();
        if np >= 4 && prog.k < n_pulses {
            let tol = s.numerics.steady_tolerance;
            let rest = |f: &dyn Fn(&PulsePeaks) -> f64| -> Option<f64> {
                let v: Vec<f64> = book.pulses[np - 3..].iter().map(f).collect();
                let (d0, d1) = (v[1] - v[0], v[2] - v[1]);
                // changes a hundredth of the tolerance: steady, whatever their ratio
                if d1.abs() <= 0.01 * tol * v[2].abs() {
                    return Some(0.0);
                }
                let r = d1 / d0;
                if !(d0 != 0.0) || !(0.0..0.95).contains(&r) {
                    return None;
                }
                let remaining = d1 * r / (1.0 - r);
                (remaining.abs() <= tol * v[2].abs().max(1e-300)).then_some(remaining)
            };
            let peak = rest(&|p: &PulsePeaks| p.peak_temperature_K);
            let mean = rest(&|p: &PulsePeaks| p.end_mean_temperature_K);
            let resid = rest(&|p: &PulsePeaks| p.residual_von_mises_Pa);
            if let (Some(dp), Some(dm), Some(dr)) = (peak, mean, resid) {
                prog.steady_from = Some(prog.k);
                let last = book.pulses[np - 1].clone();
                for j in prog.k..n_pulses {
                    let mut pp = last.clone();
                    pp.pulse = j;
                    pp.extrapolated = true;
                    pp.phase_time_s = 0.0;
                    pp.peak_temperature_K += dp;
                    pp.end_mean_temperature_K += dm;
                    pp.residual_von_mises_Pa += dr;
                    book.pulses.push(pp);
                }
                // the verdict sees the extrapolated limit of the peak temperature
                let tl = last.peak_temperature_K + dp;
                if tl > book.peaks.temperature {
                    book.peaks.temperature = tl;
                }
                break;
            }
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let steady_from = prog.steady_from;
    // a distributed state is gathered onto rank 0, which writes the outputs; the energy
    // at the end is the ranks' own sums, so every rank has the balance and the verdict
    let mut e_end = None;
    let mut peak_specific = None;
    if let Some(ds) = dist.as_mut().filter(|d| d.active) {
        e_end = Some(ds.sum(energies_in(&st.particles, &|i| ds.is_own(i)).0));
        peak_specific = st.deposited_per_cell.as_ref().map(|d| ds.own_cells_max(d).max(0.0));
        drop(std::mem::take(&mut backup));
        let (parts, _) = ds.gather_root(&mut st.particles, true)?;
        book.criteria = ds.merged_criteria(&mut book.criteria, s)?;
        book.peak_maps = gathered_maps(&book, ds)?;
        book.box_maps = vec![];
        st.particles = parts;
        // each rank updated the specific energy deposited on its own cells
        if let Some(d) = st.deposited_per_cell.take() {
            st.deposited_per_cell = ds.gather_cells_root(&d, 1)?;
        }
        ds.active = false;
    }
    // final record: the cell fields on the rank that writes the outputs
    let fields = if e_end.is_some() && !comm.is_root() {
        vec![]
    } else {
        let cm = transfer::cell_matter(&st.grid, &st.particles, st.materials.len());
        fields_of(s, &plan, &st, &cm)
    };
    let runtime = prog.wall_before + wall.elapsed().as_secs_f64();
    let e_end = e_end.unwrap_or_else(|| energies(&st.particles).0);
    let balance = (e_end - book.initial_energy - st.deposited_energy + st.boundary_energy_loss + book.damped_energy) / (book.initial_energy.abs() + st.deposited_energy).max(1e-300);
    let threads = rayon::current_num_threads();
    let peak_specific = peak_specific.or_else(|| st.deposited_per_cell.as_ref().map(|d| d.iter().cloned().fold(0.0f64, f64::max)));
    book.peaks.specific_energy = peak_specific.unwrap_or(0.0);
    let verdict = super::verdict_doc(s, &plan, &book.criteria, &book.peaks, &book.pulses, st.deposited_energy, book.damped_energy, balance, &grid, st.step, runtime, threads, steady_from);
    let provenance = Provenance {
        fpic_version: env!("CARGO_PKG_VERSION").into(),
        git_hash: env!("FPIC_GIT_HASH").into(),
        command_line: opts.command_line.clone(),
        threads,
        ranks: comm.size(),
        start_time,
        runtime_s: runtime,
    };
    let beam_spot = s.beam.as_ref().map(|b| super::deposition::beam_spot(b, &s.target));
    let observations = book.criteria.observations();
    let results = Results {
        scene_name: s.name.clone(),
        grid: grid.clone(),
        fields,
        snapshots,
        peak_maps: book.peak_maps,
        particles: particle_arrays(&st),
        history: book.history,
        dt_history: book.dt_history,
        material_names: s.target.materials.iter().map(|m| m.name.clone()).collect(),
        beam_spot,
        summary: super::summary_lines(s, &plan),
        verdict: verdict.clone(),
        scene_toml: s.to_toml(),
        provenance,
    };
    Ok(RunOutcome { results, verdict, observations })
}

/// Free thermal expansion between pulses (`numerics.quasi_static = "off"`, no strength,
/// or between two deposition-only pulses): each condensed particle takes the density at
/// which its EOS pressure vanishes at its energy (expansion or contraction after cooling),
/// its box scaled isotropically to keep its mass; the stress deviator and plastic strain
/// are kept. Exact for fluids at rest; for solids it leaves out the residual stress of an
/// incompatible thermal strain field, which [`relax::relax`] computes.
fn relax_to_zero_pressure(st: &mut State, eos: &[EosModel]) {
    use rayon::prelude::*;
    let p = &mut st.particles;
    let mats = &st.materials;
    let new_rho: Vec<f64> = (0..p.len())
        .into_par_iter()
        .map(|i| {
            let m = &eos[p.material[i] as usize];
            let rho = p.rho[i];
            if mats[p.material[i] as usize].phase == crate::material::Phase::Gas {
                return rho;
            }
            let e = p.internal_energy(i);
            let f = |r: f64| m.eval(r, e).p;
            let (mut lo, mut hi) = (0.7 * rho, 1.3 * rho);
            let (mut f_lo, mut f_hi) = (f(lo), f(hi));
            if f_lo > 0.0 || f_hi < 0.0 {
                return rho; // no root nearby: leave the particle as it is
            }
            // the Illinois variant of regula falsi on the bracket (superlinear, the
            // bracket kept; was 60 bisections, the cost of a deposition-only pulse's
            // expansion): to 1e-15 of ρ, bisecting when the secant leaves the bracket
            let mut last = 0;
            for _ in 0..100 {
                let mut x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
                if !(x > lo && x < hi) {
                    x = 0.5 * (lo + hi);
                }
                let fx = f(x);
                if fx > 0.0 {
                    (hi, f_hi) = (x, fx);
                    if last == 1 {
                        f_lo *= 0.5;
                    }
                    last = 1;
                } else {
                    (lo, f_lo) = (x, fx);
                    if last == -1 {
                        f_hi *= 0.5;
                    }
                    last = -1;
                }
                if fx == 0.0 || hi - lo <= 1e-15 * rho {
                    return x;
                }
            }
            0.5 * (lo + hi)
        })
        .collect();
    for (i, r) in new_rho.into_iter().enumerate() {
        let scale = (p.rho[i] / r).cbrt();
        p.rho[i] = r;
        for a in 0..3 {
            p.h[a][i] *= scale;
        }
    }
}

/// Melt fraction from the EOS without touching the state (after a restart).
fn refresh_melt(st: &State, eos: &[EosModel], melt: &mut Vec<f64>) {
    let p = &st.particles;
    melt.resize(p.len(), 0.0);
    for i in 0..p.len() {
        melt[i] = eos[p.material[i] as usize].melt_fraction(p.rho[i], p.internal_energy(i));
    }
}

/// After hydro, refresh T (and the melt fraction) from the EOS; p and c are the hydro's.
fn refresh_eos_temperature(st: &mut State, eos: &[EosModel], melt: &mut Vec<f64>) {
    use rayon::prelude::*;
    let p = &mut st.particles;
    let n = p.len();
    melt.resize(n, 0.0);
    let res: Vec<(f64, f64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let e = p.internal_energy(i);
            let m = &eos[p.material[i] as usize];
            (m.eval(p.rho[i], e).t, m.melt_fraction(p.rho[i], e))
        })
        .collect();
    for (i, r) in res.into_iter().enumerate() {
        p.temperature[i] = r.0;
        melt[i] = r.1;
    }
}

/// Mass-weighted mean temperature (K); on a distributed state over the own particles of
/// every rank (the sums added in rank order).
fn mean_temperature(st: &State, dist: Option<&Distributed>) -> f64 {
    let p = &st.particles;
    let mut v = [0.0, 0.0];
    for i in (0..p.len()).filter(|&i| dist.is_none_or(|ds| ds.is_own(i))) {
        v[0] += p.mass[i] * p.temperature[i];
        v[1] += p.mass[i];
    }
    if let Some(ds) = dist {
        ds.sums(&mut v);
    }
    v[0] / v[1].max(1e-300)
}

/// Cell fields of the state for results.h5 and the report.
pub fn fields_of(s: &Scene, plan: &Plan, st: &State, cm: &transfer::CellMatter) -> Vec<Field> {
    fields_on(s, plan, &st.grid, &st.particles, st.deposited_per_cell.as_deref(), cm)
}

/// [`fields_of`] of particles `p` on grid `g` (the whole grid, or a rank's box grid) with
/// the specific energy deposited per cell of `g`, `dep`, and the cell matter `cm` of `g`.
fn fields_on(s: &Scene, plan: &Plan, g: &crate::grid::Grid, p: &crate::particles::Particles, dep: Option<&[f64]>, cm: &transfer::CellMatter) -> Vec<Field> {
    let want = |n: &str| s.output.fields.is_empty() || s.output.fields.iter().any(|f| f == n);
    let mut out = vec![];
    let mut push = |name: &str, units: &str, data: Vec<f64>, ncomp: usize| {
        if want(name) {
            out.push(Field { name: name.into(), units: units.into(), ncomp, data });
        }
    };
    push("density", "kg/m^3", cm.density.clone(), 1);
    push("temperature", "K", transfer::cell_average(g, p, &p.temperature, &cm.mass), 1);
    if plan.hydro {
        push("pressure", "Pa", transfer::cell_average(g, p, &p.p, &cm.mass), 1);
        let mut vel = vec![0.0; g.cells() * 3];
        for a in 0..3 {
            let va = transfer::cell_average(g, p, &p.u[a], &cm.mass);
            for c in 0..g.cells() {
                vel[c * 3 + a] = va[c];
            }
        }
        push("velocity", "m/s", vel, 3);
    }
    if plan.strength {
        let d = derive(p);
        push("von_mises", "Pa", transfer::cell_average(g, p, &d.von_mises, &cm.mass), 1);
        push("max_principal_stress", "Pa", transfer::cell_average(g, p, &d.max_principal, &cm.mass), 1);
        if let Some(stf) = &p.strength {
            push("plastic_strain", "1", transfer::cell_average(g, p, &stf.eps_p, &cm.mass), 1);
        }
    } else if plan.hydro {
        let d = derive(p);
        push("max_principal_stress", "Pa", transfer::cell_average(g, p, &d.max_principal, &cm.mass), 1);
    }
    if let Some(dm) = &p.damage {
        push("porosity", "m^3/kg", transfer::cell_average(g, p, &dm.vp, &cm.mass), 1);
    }
    if let Some(dep) = dep {
        push("specific_energy_deposited", "J/kg", dep.to_vec(), 1);
    }
    push("material_id", "1", cm.material.iter().map(|&m| if m == transfer::VACUUM { -1.0 } else { m as f64 }).collect(), 1);
    out
}

fn particle_arrays(st: &State) -> Vec<ParticleArray> {
    let p = &st.particles;
    let n = p.len();
    let mut pos = vec![0.0; n * 3];
    let mut vel = vec![0.0; n * 3];
    for i in 0..n {
        for a in 0..3 {
            pos[i * 3 + a] = p.x[a][i];
            vel[i * 3 + a] = p.u[a][i];
        }
    }
    let mut v = vec![
        ParticleArray { name: "position".into(), units: "m".into(), ncomp: 3, data: pos },
        ParticleArray { name: "velocity".into(), units: "m/s".into(), ncomp: 3, data: vel },
        ParticleArray { name: "mass".into(), units: "kg".into(), ncomp: 1, data: p.mass.clone() },
        ParticleArray { name: "density".into(), units: "kg/m^3".into(), ncomp: 1, data: p.rho.clone() },
        ParticleArray { name: "temperature".into(), units: "K".into(), ncomp: 1, data: p.temperature.clone() },
        ParticleArray { name: "pressure".into(), units: "Pa".into(), ncomp: 1, data: p.p.clone() },
        ParticleArray { name: "body".into(), units: "1".into(), ncomp: 1, data: p.body.iter().map(|&b| b as f64).collect() },
        ParticleArray { name: "material_id".into(), units: "1".into(), ncomp: 1, data: p.material.iter().map(|&b| b as f64).collect() },
    ];
    if let Some(stf) = &p.strength {
        let d = derive(p);
        v.push(ParticleArray { name: "von_mises".into(), units: "Pa".into(), ncomp: 1, data: d.von_mises });
        v.push(ParticleArray { name: "max_principal_stress".into(), units: "Pa".into(), ncomp: 1, data: d.max_principal });
        v.push(ParticleArray { name: "plastic_strain".into(), units: "1".into(), ncomp: 1, data: stf.eps_p.clone() });
    }
    if let Some(dm) = &p.damage {
        v.push(ParticleArray { name: "porosity".into(), units: "m^3/kg".into(), ncomp: 1, data: dm.vp.clone() });
        v.push(ParticleArray { name: "fractured".into(), units: "1".into(), ncomp: 1, data: dm.fractured.iter().map(|&f| f as f64).collect() });
    }
    v
}

fn progress_bar(on: bool, len: u64) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if !on || !std::io::stderr().is_terminal() {
        return None;
    }
    let b = indicatif::ProgressBar::new(len);
    b.set_style(indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} steps (ETA {eta})").unwrap());
    Some(b)
}

/// Current UTC time as RFC 3339 (no external crate: from the Unix epoch).
pub fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0) as i64;
    let days = secs.div_euclid(86400);
    let sod = secs.rem_euclid(86400);
    // civil from days (Howard Hinnant's algorithm)
    let z = days + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", sod / 3600, (sod / 60) % 60, sod % 60)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parallel::conduction::tests::{on_ranks, ThreadComm};
    use std::rc::Rc;

    /// The largest difference of two arrays relative to the largest |value| of `a`.
    fn rel(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len(), "array lengths");
        let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
        a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
    }

    /// Every cell field, snapshot field and peak map of `b` against `a`: the worst
    /// relative difference (names, times and shapes must agree).
    fn worst(a: &Results, b: &Results) -> f64 {
        let mut w = 0.0f64;
        let fields = |x: &[Field], y: &[Field], w: &mut f64| {
            assert_eq!(x.iter().map(|f| &f.name).collect::<Vec<_>>(), y.iter().map(|f| &f.name).collect::<Vec<_>>());
            for (f, g) in x.iter().zip(y) {
                *w = w.max(rel(&f.data, &g.data));
            }
        };
        fields(&a.fields, &b.fields, &mut w);
        assert_eq!(a.snapshots.len(), b.snapshots.len(), "snapshots");
        for (x, y) in a.snapshots.iter().zip(&b.snapshots) {
            assert_eq!(x.time, y.time);
            fields(&x.fields, &y.fields, &mut w);
        }
        assert_eq!(a.peak_maps.len(), b.peak_maps.len(), "peak maps");
        for (x, y) in a.peak_maps.iter().zip(&b.peak_maps) {
            assert_eq!((&x.label, x.time), (&y.label, y.time));
            w = w.max(rel(&x.field.data, &y.field.data));
        }
        w
    }

    /// A run on two thread ranks (distributed state: every cell array on a rank's box
    /// grid, the deposited specific energy, peak maps and snapshots gathered onto rank 0
    /// only) gives one rank's cell fields, snapshots and peak maps; its checkpoint (written
    /// by rank 0 from the ranks' own cells) resumed on one rank gives them too.
    #[test]
    fn distributed_run_and_its_checkpoint_give_one_ranks_fields() {
        // with the fatigue criterion: its cells on the ranks' boxes, gathered for the checkpoint
        let sets = ["target.domain.cell=\"2 mm\"", "beam.pulses.count=2", "output.snapshots=[1e-7, 0.5]", "target.criteria.endurance_limit=\"2 MPa\""].map(String::from);
        let s = crate::scene::load(&crate::scene::SceneInput::Default, &sets).unwrap();
        let dir = std::env::temp_dir().join(format!("fpic-dist-ck-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (ck, ck1) = (dir.join("checkpoint.fpic"), dir.join("one.fpic"));
        let every = Some(CheckpointEvery::Steps(25));
        let one = run(&s, &RunOptions { checkpoint_path: Some(ck1.clone()), checkpoint_every: every.clone(), ..Default::default() }).unwrap();
        let opts = RunOptions { checkpoint_path: Some(ck.clone()), checkpoint_every: every, ..Default::default() };
        let runs = on_ranks(2, |comm| {
            let previous = crate::parallel::set_world(Rc::new(ThreadComm { hub: comm.hub.clone(), rank: comm.rank }));
            let out = run(&s, &opts).unwrap();
            crate::parallel::set_world(previous);
            out
        });
        let w = worst(&one.results, &runs[0].results);
        eprintln!("2 thread ranks: fields, snapshots and peak maps within {w:.2e} of one rank");
        assert!(w <= 1e-10, "rank 0's outputs {w:e} off one rank's");
        assert!(runs[1].results.fields.is_empty() && runs[1].results.peak_maps.is_empty() && runs[1].results.snapshots.iter().all(|x| x.fields.is_empty()), "rank 1 holds no whole-grid field");
        let margins = |v: &serde_json::Value| -> Vec<(String, f64)> {
            v["criteria"].as_array().unwrap().iter().map(|c| (c["name"].as_str().unwrap().to_string(), c["margin"].as_f64().unwrap())).collect()
        };
        let m1 = margins(&one.verdict);
        // the first cooling's time-error bound, on one rank and reduced over two
        let bound = |v: &serde_json::Value| v["pulses"][0]["cooling"]["time_error_bound_K"].as_f64();
        let b1 = bound(&one.verdict).expect("a time-error bound for the first cooling");
        assert!(b1 > 0.0 && b1 < 50.0, "time-error bound {b1} K");
        eprintln!("first cooling: time-error bound {b1:.4e} K");
        for r in &runs {
            let b = bound(&r.verdict).unwrap();
            assert!((b - b1).abs() <= 1e-9 * b1, "distributed time-error bound {b} K against one rank's {b1} K");
        }
        assert!(m1.iter().any(|(n, _)| n.contains("fatigue")), "a fatigue criterion in {m1:?}");
        for r in &runs {
            let m = margins(&r.verdict);
            assert_eq!(m.len(), m1.len());
            for ((n, a), (k, b)) in m1.iter().zip(&m) {
                assert!(n == k && (a - b).abs() <= 1e-10 * a.abs().max(1.0), "criterion {n}: margin {b} vs one rank's {a}");
            }
            assert_eq!(r.verdict["verdict"], one.verdict["verdict"]);
            let (a, b) = (one.verdict["peaks"]["specific_energy_J_per_kg"].as_f64().unwrap(), r.verdict["peaks"]["specific_energy_J_per_kg"].as_f64().unwrap());
            assert!(a > 0.0 && (a - b).abs() <= 1e-12 * a, "peak specific energy {b} vs {a}");
        }
        // the last checkpoint of the distributed run, resumed on one rank
        let (ck_state, _) = crate::io::checkpoint::read_checkpoint(&ck).unwrap();
        assert!(ck_state.step > 0 && ck_state.deposited_per_cell.as_ref().is_some_and(|d| d.len() == ck_state.grid.cells()), "a whole-grid checkpoint");
        // its fatigue cells: one rank's at the same step
        let book_of = |p: &std::path::Path| {
            let (st, extra) = crate::io::checkpoint::read_checkpoint(p).unwrap();
            (st.step, decode_extra(&extra).unwrap().2)
        };
        let ((n1, b1), (n2, b2)) = (book_of(&ck1), book_of(&ck));
        assert_eq!(n1, n2, "the last checkpoints are at the same step");
        assert!(b1.criteria.fatigue_bodies() > 0 && b1.criteria.fatigue_bodies() == b2.criteria.fatigue_bodies());
        for b in 0..b1.criteria.fatigue_bodies() {
            let ((h1, l1), (h2, l2)) = (b1.criteria.fatigue_cells(b).unwrap(), b2.criteria.fatigue_cells(b).unwrap());
            let w = rel(h1, h2).max(rel(l1, l2));
            assert!(h1.iter().any(|&x| x > 0.0) && w <= 1e-10, "body {b}: fatigue cells of the checkpoint {w:e} off one rank's");
        }
        let resumed = run_resumable(&s, &RunOptions::default(), Some(&ck)).unwrap();
        for ((n, a), (_, b)) in m1.iter().zip(&margins(&resumed.verdict)) {
            assert!((a - b).abs() <= 1e-10 * a.abs().max(1.0), "resumed: criterion {n}: margin {b} vs {a}");
        }
        let w = worst(&one.results, &resumed.results);
        eprintln!("its checkpoint (step {}) resumed on one rank: within {w:.2e}", ck_state.step);
        assert!(w <= 1e-10, "resumed outputs {w:e} off one rank's");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
