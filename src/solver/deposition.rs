//! The deposition stage (METHOD.md §4): matter is frozen while the ion energy of the part
//! of the bunch that arrives during a step is traced through the cells and handed to the
//! particles. The bunch's time profile spreads the energy over the steps it overlaps
//! (power, not a single kick), and the stage limits dt so that a bunch spans several
//! steps. Rays are drawn once per pulse (deterministic), with that pulse's beam offset;
//! under MPI each rank draws its share of them by index and then keeps the rays of its
//! transverse band (`parallel::deposit`); on a distributed state a rank holds only the
//! cells of its box and of its rays' window.

use super::stage::{DtLimit, StageError, State};
use super::transfer;
use crate::beam::optics::{self, Ray};
use crate::beam::stopping::StoppingTable;
use crate::beam::trace;
use crate::io::results::BeamSpot;
use crate::beam::BunchSpec;
use crate::scene::{Beam, PlaneSpec, Scene, Target};

/// The beam in the form the optics module takes.
pub fn beam_spec(b: &Beam) -> crate::beam::BeamSpec {
    crate::beam::BeamSpec {
        name: b.name.clone(),
        ion: b.ion.clone(),
        charge: b.charge,
        energy_per_u_j: b.energy_per_u,
        ions_per_bunch: b.ions_per_bunch,
        bunch: BunchSpec { profile: b.profile, duration: b.duration },
        origin: b.origin,
        direction: b.direction,
        x: b.x.clone(),
        y: b.y.clone(),
        momentum_spread: b.momentum_spread,
        offsets: vec![],
    }
}

fn rms_at_entry(p: &PlaneSpec) -> f64 {
    match *p {
        PlaneSpec::Waist { sigma, divergence, waist } => (sigma * sigma + divergence * divergence * waist * waist).sqrt(),
        PlaneSpec::Twiss { beta, emittance, .. } => (beta * emittance).sqrt(),
    }
}

/// Default ray count and a note for `fpic check`.
pub fn ray_count(s: &Scene) -> (usize, String) {
    let Some(b) = &s.beam else { return (0, String::new()) };
    if let Some(n) = s.numerics.rays {
        return (n, format!("{n} rays set in [numerics]"));
    }
    let sig = rms_at_entry(&b.x).min(rms_at_entry(&b.y));
    let (n, noise) = optics::default_rays(&s.target.domain.grid(), sig);
    (n, format!("sampling noise on the beam axis ≈ {:.2}% (cell area against 2πσ², σ = {:.3} mm)", noise * 100.0, sig * 1e3))
}

/// Beam footprint for the report.
pub fn beam_spot(b: &Beam, t: &Target) -> BeamSpot {
    let _ = t;
    BeamSpot { center: b.origin, sigma: [rms_at_entry(&b.x), rms_at_entry(&b.y)], direction: b.direction }
}

/// Rotate `p` about the axis through `c` along unit `a` by `ang` (Rodrigues).
fn rotate(p: [f64; 3], c: [f64; 3], a: [f64; 3], ang: f64) -> [f64; 3] {
    let v = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    let (s, co) = ang.sin_cos();
    let dot = v[0] * a[0] + v[1] * a[1] + v[2] * a[2];
    let cr = [a[1] * v[2] - a[2] * v[1], a[2] * v[0] - a[0] * v[2], a[0] * v[1] - a[1] * v[0]];
    [0, 1, 2].map(|k| c[k] + v[k] * co + cr[k] * s + a[k] * dot * (1.0 - co))
}

/// Move a ray's start to where it enters the domain box (it crosses vacuum before);
/// None if it never enters.
fn clip(g: &crate::grid::Grid, r: &Ray) -> Option<Ray> {
    let hi = g.max();
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        if r.dir[a].abs() < 1e-300 {
            if r.start[a] < g.origin[a] || r.start[a] > hi[a] {
                return None;
            }
        } else {
            let (u, v) = ((g.origin[a] - r.start[a]) / r.dir[a], (hi[a] - r.start[a]) / r.dir[a]);
            t0 = t0.max(u.min(v));
            t1 = t1.min(u.max(v));
        }
    }
    if t0 >= t1 {
        return None;
    }
    let mut c = *r;
    // a hair inside, so the first cell is the entry cell
    let t = t0 + 1e-12 * (t1 - t0);
    c.start = [r.start[0] + t * r.dir[0], r.start[1] + t * r.dir[1], r.start[2] + t * r.dir[2]];
    Some(c)
}

/// The stage.
pub struct DepositionStage {
    tables: Vec<StoppingTable>,
    rays: Vec<Ray>,
    /// Energy of rays that never enter the domain this pulse (J per bunch).
    missed_j: f64,
    n_rays: usize,
    bunch: BunchSpec,
    /// Start of the current pulse (s).
    t_pulse: f64,
    window: (f64, f64),
    /// The last trace for a whole bunch: (density, material, J per cell, summary) — reused
    /// while the matter and the rays are unchanged (pulses without dynamics).
    cache: Option<(Vec<f64>, Vec<u16>, Vec<f64>, crate::beam::trace::DepositSummary)>,
    /// The tracer's per-thread accumulators and the J per cell of the current step, kept
    /// from step to step.
    work: trace::Workspace,
    e_cell: Vec<f64>,
    /// The ranks the pulse's rays are split over (the world of the thread that drew them).
    comm: std::rc::Rc<dyn crate::parallel::Comm>,
    /// Under MPI: every rank's window, the cells its rays cross (`parallel::deposit`).
    windows: Vec<crate::parallel::block::Region>,
}

impl DepositionStage {
    pub fn new(s: &Scene) -> Result<DepositionStage, String> {
        let b = s.beam.as_ref().ok_or("deposition needs a beam")?;
        // the stopping uses the equilibrium effective charge whatever the incident charge
        let ion = crate::beam::ions::Ion::parse(&b.ion)?;
        let tables = s
            .target
            .materials
            .iter()
            .map(|m| StoppingTable::for_material(&ion, m, Some(&s.dir)))
            .collect::<Result<Vec<_>, _>>()?;
        let (n_rays, _) = ray_count(s);
        Ok(DepositionStage {
            tables,
            rays: vec![],
            missed_j: 0.0,
            n_rays: n_rays.max(1),
            bunch: BunchSpec { profile: b.profile, duration: b.duration },
            t_pulse: 0.0,
            window: super::run::bunch_window(b),
            cache: None,
            work: trace::Workspace::new(),
            e_cell: Vec::new(),
            comm: crate::parallel::world(),
            windows: Vec::new(),
        })
    }

    /// Draw this pulse's rays (with the pulse's offset or wheel rotation). Collective under
    /// MPI.
    pub fn start_pulse(&mut self, s: &Scene, k: usize, t_pulse: f64) -> Result<(), String> {
        let b = s.beam.as_ref().unwrap();
        let mut off = if b.pulses.offsets.is_empty() { [0.0; 3] } else { b.pulses.offsets[k % b.pulses.offsets.len()] };
        if let Some(r) = &b.pulses.rotation {
            let o2 = rotate(b.origin, r.center, r.axis, r.angle * k as f64);
            for a in 0..3 {
                off[a] += o2[a] - b.origin[a];
            }
        }
        let spec = beam_spec(b);
        let g = s.target.domain.grid();
        // MPI: a rank draws its share of the ray indices (each ray is a function of its
        // index, so the shares together are the one-rank draw bit for bit) for the energy
        // of the rays that miss the domain and the rays per entry column across the beam;
        // then it draws them all again and keeps the rays of its band of columns
        // (`parallel::deposit`: the cells they cross form a narrow box, the rank's window).
        // The set of rays, and with it the field, is the one-rank set; a rank never holds
        // more rays than it keeps. The tracer reduces the quantum's count and maximum over
        // the ranks.
        let comm = crate::parallel::world();
        let (p, me) = (comm.size(), comm.rank());
        let share = crate::parallel::share(self.n_rays, p, me);
        let axis = b.direction;
        let axis = crate::parallel::deposit::band_axis(&g, axis);
        let col = |r: &Ray| trace::entry_ijk(&g, r).map(|c| c[axis]);
        let mut own_missed = Vec::new();
        let mut hist = vec![0u64; if p > 1 { g.n[axis] } else { 0 }];
        let kept = optics::rays_range_kept(&spec, self.n_rays, off, share.clone(), |_, r| match clip(&g, &r) {
            None => {
                own_missed.push(r.weight * r.energy_j);
                None
            }
            Some(c) if p == 1 => Some(c),
            Some(c) => {
                if let Some(k) = col(&c) {
                    hist[k] += 1;
                }
                None
            }
        })
        .unwrap_or_default();
        // the energy of the rays that miss the domain, summed in index order as one rank
        // does: each rank continues the sum from the ranks before it
        let mut missed = 0.0f64;
        for r in 0..p {
            if r == me {
                for e in &own_missed {
                    missed += e;
                }
            }
            if p > 1 {
                let mut b = missed.to_le_bytes().to_vec();
                comm.broadcast_bytes(r, &mut b);
                missed = b.get(..8).and_then(|x| x.try_into().ok()).map_or(f64::NAN, f64::from_le_bytes);
            }
        }
        self.missed_j = missed;
        if p > 1 {
            comm.sum_u64(&mut hist);
            let band = crate::parallel::deposit::bands(&hist, p);
            // a ray the clip lets in that the tracer finds missing stays with its index's rank
            self.rays = optics::rays_range_kept(&spec, self.n_rays, off, 0..self.n_rays, |i, r| {
                let c = clip(&g, &r)?;
                let mine = match col(&c) {
                    Some(k) => band[k] == me,
                    None => share.contains(&i),
                };
                mine.then_some(c)
            })
            .unwrap_or_default();
            self.windows = crate::parallel::deposit::windows(&g, &self.rays, &*comm);
        } else {
            self.rays = kept;
        }
        self.comm = comm;
        // in the order of their entry cells: the tracer's caches stay warm
        trace::order_rays(&g, &mut self.rays);
        self.t_pulse = t_pulse;
        if b.pulses.offsets.len() > 1 || b.pulses.rotation.is_some() {
            self.cache = None;
        }
        Ok(())
    }

    /// How close to the bunch's end (s) counts as its end: 1e-12 of the window, and a few
    /// round-offs of the clock (after a long period `time − t_pulse` cannot come closer
    /// than the clock's ulp, and a remaining step below it would not advance the clock).
    fn end_slack(&self, time: f64) -> f64 {
        1e-12 * self.window.1 + 4.0 * f64::EPSILON * time.abs()
    }

    pub fn dt_limit(&self, st: &State) -> Option<DtLimit> {
        let t = st.time - self.t_pulse;
        let (a, b) = self.window;
        if t >= b - self.end_slack(st.time) {
            return None;
        }
        // at least 8 steps per bunch duration (FWHM for Gaussian): the power is resolved
        let dt = self.bunch.duration / 8.0;
        let dt = if t < a { (a - t).min(dt) } else { dt.min(b - t) };
        Some(DtLimit { dt, reason: "deposition".into(), cell: None })
    }

    pub fn run(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        self.run_spread(st, dt, None)
    }

    /// [`run`](Self::run) on a rank of a distributed state (`parallel::dist`): the rank
    /// holds the matter and the deposits of its box and of its rays' window only
    /// (`parallel::deposit`), and the energy given is summed over the ranks' own particles.
    pub fn run_spread(&mut self, st: &mut State, dt: f64, spread: Option<&dyn crate::parallel::dist::Spread>) -> Result<(), StageError> {
        let (t0, t1) = (st.time - self.t_pulse, st.time + dt - self.t_pulse);
        let end = self.window.1;
        let f1 = if t1 >= end - self.end_slack(st.time + dt) { 1.0 } else { self.bunch.cumulative(t1) };
        let f = f1 - self.bunch.cumulative(t0);
        if f <= 0.0 {
            return Ok(());
        }
        if let Some(sp) = spread {
            return self.run_box(st, f, sp);
        }
        let cm = transfer::cell_matter(&st.grid, &st.particles, st.materials.len());
        let whole = f >= 1.0 - 1e-15;
        let cached = match &self.cache {
            Some((d, m, e, sm)) if whole && *d == cm.density && *m == cm.material => {
                self.e_cell.clone_from(e);
                Some(*sm)
            }
            _ => None,
        };
        let sum = match cached {
            Some(s) => s,
            None => {
                let matter = trace::Matter { grid: &st.grid, density: &cm.density, material: &cm.material, tables: &self.tables };
                let s = self.work.deposit_share_into(&matter, &self.rays, f, trace::LANES_DEFAULT, &mut self.e_cell, &*self.comm).map_err(StageError::Fatal)?;
                if whole {
                    self.cache = Some((cm.density.clone(), cm.material.clone(), self.e_cell.clone(), s));
                }
                s
            }
        };
        let e_cell = &self.e_cell;
        let given = transfer::add_cell_energy(&st.grid, &mut st.particles, &cm.mass, e_cell);
        st.deposited_energy += given;
        st.escaped_energy += sum.escaped_j + f * self.missed_j + (sum.deposited_j - given);
        if let Some(d) = st.deposited_per_cell.as_mut() {
            // cells holding at least 1e-3 of a full cell of their material: the specific energy
            // of a free-surface sliver cell (mass 1e-9 of a cell) is the ratio of two
            // round-off-sized numbers, not a property of the target
            let vc = st.grid.cell_volume();
            for (c, (x, e)) in d.iter_mut().zip(e_cell.iter()).enumerate() {
                let (m, mat) = (cm.mass[c], cm.material[c] as usize);
                let full = st.materials.get(mat).map_or(0.0, |mm| mm.density * vc);
                if m > 0.0 && m >= 1e-3 * full {
                    *x += e / m;
                }
            }
        }
        Ok(())
    }

    /// The fraction `f` of the bunch on a rank of a distributed state: the matter of the
    /// rank's box from its particles (right on its own cells and the ghost layers next to
    /// them), the field on its box from `parallel::deposit` (the one-rank field bit for
    /// bit), handed to the box's particles; the energy given summed over the own particles,
    /// the specific energy per cell updated on the own cells of the box grid's array
    /// (`Distributed::scatter` cut it to the box; the ghost cells stay 0, the owners'
    /// values are gathered onto rank 0 for the outputs and checkpoints).
    fn run_box(&mut self, st: &mut State, f: f64, sp: &dyn crate::parallel::dist::Spread) -> Result<(), StageError> {
        let lg = sp.grid();
        let lay = sp.layout();
        let cm = transfer::cell_matter(lg, &st.particles, st.materials.len());
        let sum = crate::parallel::deposit::deposit(&mut self.work, &st.grid, &lay, &self.windows, &cm.density, &cm.material, &self.tables, &self.rays, f, trace::LANES_DEFAULT, &*self.comm, &mut self.e_cell).map_err(StageError::Fatal)?;
        let e_box = &self.e_cell;
        let given = sp.sum(transfer::add_cell_energy_counted(lg, &mut st.particles, &cm.mass, e_box, &|i| sp.is_own(i)));
        st.deposited_energy += given;
        st.escaped_energy += sum.escaped_j + f * self.missed_j + (sum.deposited_j - given);
        if let Some(d) = st.deposited_per_cell.as_mut() {
            let vc = st.grid.cell_volume();
            let (own, bx) = (&lay.own[lay.rank], &lay.boxes[lay.rank]);
            for k in own[2].clone() {
                for j in own[1].clone() {
                    for i in own[0].clone() {
                        let c = lg.idx(i - bx[0].start, j - bx[1].start, k - bx[2].start);
                        let (m, mat, e) = (cm.mass[c], cm.material[c] as usize, e_box[c]);
                        let full = st.materials.get(mat).map_or(0.0, |mm| mm.density * vc);
                        if m > 0.0 && m >= 1e-3 * full {
                            if let Some(x) = d.get_mut(c) {
                                *x += e / m;
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }
}


