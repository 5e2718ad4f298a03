//! Building the stages of the plan: hydro (with the strength hook when strength runs),
//! spall damage, and heat conduction with the particle ↔ grid energy exchange.

use rayon::prelude::*;
use super::stage::{DtLimit, FieldId, Stage, StageError, State};
use super::transfer;
use super::Plan;
use crate::hydro::stage::{DeviatorUpdate, HydroParams, HydroStage};
use crate::material::damage::kanel_1996::{self, Kanel};
use crate::material::eos::EosModel;
use crate::material::strength::StrengthModel;
use crate::grid::Grid;
use crate::parallel::block;
use crate::parallel::dist::{Distributed, Spread};
use crate::scene::{Scene, ThermalBoundary};

/// Strength models per material, as the hydro's deviator hook. A material without a
/// model (liquid, gas) carries no deviator.
pub struct StrengthHook {
    models: Vec<Option<StrengthModel>>,
}

impl StrengthHook {
    /// The hook of `materials` (by material index); an error names a strength spec that
    /// cannot be resolved.
    pub fn new(materials: &[crate::material::Material]) -> Result<StrengthHook, String> {
        Ok(StrengthHook { models: materials.iter().map(StrengthModel::try_from_material).collect::<Result<Vec<_>, _>>()? })
    }
}

impl DeviatorUpdate for StrengthHook {
    fn update(&self, material: u16, s: &mut [f64; 6], eps_p: &mut f64, l: &[[f64; 3]; 3], dt: f64, rho: f64, p: f64, t: f64) -> f64 {
        match &self.models[material as usize] {
            Some(m) => m.update(s, eps_p, l, dt, rho, p, t),
            None => {
                *s = [0.0; 6];
                0.0
            }
        }
    }
    fn shear_modulus(&self, material: u16, rho: f64, p: f64, t: f64) -> f64 {
        self.models[material as usize].as_ref().map(|m| m.shear_modulus(rho, p, t)).unwrap_or(0.0)
    }
}

/// Expansion viscosity Q_e (`hydro::expansion_viscosity`, Christensen-limited) of a run
/// with strength or damage when `numerics.q_expansion` is not given. Measured on the
/// heated-slab spall pair (validation/solid-heated-slab), overshoot of the meeting
/// releases at 100 / 200 / 400 cells: 0 → 1.34, 1.32, 1.30 p0; 0.5 → 1.16; 0.75 →
/// 1.08–1.06; 1.0 → 1.025, 1.014, 1.005 (the least); 1.5 → 1.03–1.02; 2.0 → 1.03–1.02,
/// the release front no sharper. Through the limiter the ringing is damped and a resolved
/// front is not: its threshold level comes 10.7 ns late at 400 cells (0 here: 12.4 ns).
pub const Q_EXPANSION_SOLID: f64 = 1.0;

/// The hydro stage of a scene.
/// Under mpirun, when the dynamic phases cannot run on a distributed state
/// (`parallel::dist::plan`), the hydro's preliminary and main step run on slabs when the
/// grid allows (`parallel::slab::plan_axis`), replicated otherwise.
pub fn hydro(s: &Scene, plan: &Plan, _eos: &[EosModel]) -> Result<Box<dyn Stage>, String> {
    let make = |g: &crate::grid::Grid| hydro_on(s, plan, g);
    let grid = s.target.domain.grid();
    let comm = crate::parallel::world();
    // with a distributed dynamic phase (`parallel::dist`) this stage only relaxes between
    // pulses, replicated: no second slab stage with its grid-sized arrays
    if comm.size() > 1 && crate::parallel::dist::plan(&grid, comm.size()).is_err() {
        if let Ok(axis) = crate::parallel::slab::plan_axis(&grid, comm.size()) {
            return Ok(Box::new(crate::parallel::slab::DecomposedHydro::new(&grid, axis, comm.size(), comm.rank(), make)?));
        }
    }
    Ok(Box::new(make(&grid)?))
}

/// The scene's hydro stage on grid `g` (the whole grid or a rank's slab of it).
fn hydro_on(s: &Scene, plan: &Plan, g: &crate::grid::Grid) -> Result<HydroStage, String> {
    let q_exp = s.numerics.q_expansion.unwrap_or(if plan.strength || plan.damage { Q_EXPANSION_SOLID } else { 0.0 });
    let params = HydroParams { cfl: s.numerics.cfl, q_lin: s.numerics.q_linear, q_quad: s.numerics.q_quadratic, q_limiter: s.numerics.q_limiter, q_directional: s.numerics.q_directional, q_exp, ..HydroParams::default() };
    let mut h = HydroStage::new(g, &s.target.materials, params)?;
    if plan.strength {
        h = h.with_deviator(Box::new(StrengthHook::new(&s.target.materials)?));
    }
    Ok(h)
}

/// Under mpirun, the rank's part of the distributed state of the dynamic phases
/// (`parallel::dist`) when the grid allows it; None otherwise.
pub fn distributed(s: &Scene, plan: &Plan) -> Result<Option<crate::parallel::dist::Distributed>, String> {
    crate::parallel::dist::Distributed::for_run(&s.target.domain.grid(), |g| hydro_on(s, plan, g))
}

/// Kanel et al. (1996) porosity growth per particle after each hydro step; a fractured
/// particle has its stresses relaxed (it gets a free surface).
pub struct DamageStage {
    models: Vec<Option<Kanel>>,
    /// In the quasi-static relaxation: fractured particles still carry no tension, but
    /// pores do not grow and σ_max does not record the pseudo-time transient.
    pseudo_time: bool,
}

impl DamageStage {
    /// The damage stage of `materials` (by material index; a material without a Kanel
    /// spec takes no damage).
    pub fn new(materials: &[crate::material::Material]) -> Result<DamageStage, String> {
        Ok(DamageStage { models: materials.iter().map(Kanel::try_from_material).collect::<Result<Vec<_>, _>>()?, pseudo_time: false })
    }
}

/// The damage stage of a scene.
pub fn damage(s: &Scene) -> Result<Box<dyn Stage>, String> {
    Ok(Box::new(DamageStage::new(&s.target.materials)?))
}

impl Stage for DamageStage {
    fn name(&self) -> &'static str {
        "damage"
    }
    fn reads(&self) -> &'static [FieldId] {
        &[FieldId::Pressure, FieldId::StressDeviator]
    }
    fn writes(&self) -> &'static [FieldId] {
        &[FieldId::Porosity, FieldId::StressDeviator, FieldId::Pressure]
    }
    fn dt_limit(&self, _state: &State) -> Option<DtLimit> {
        None
    }
    fn set_pseudo_time(&mut self, on: bool) {
        self.pseudo_time = on;
    }
    fn run(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        let p = &mut st.particles;
        let Some(dm) = p.damage.as_mut() else { return Ok(()) };
        kanel_1996::damage_pass(&self.models, self.pseudo_time, &p.material, &mut p.p, p.strength.as_mut().map(|s| &mut s.s), dm, dt).map_err(StageError::Fatal)
    }
}

/// Heat conduction on the grid (implicit ADI) with the energy exchange to the particles.
pub struct ThermalStage {
    /// The serial solver, or under mpirun the one distributed over z slabs.
    cond: crate::parallel::conduction::Conductor,
    /// Thermal properties per material: the particles get ρV ∫Cp dT over the cell's
    /// temperature change, the heat content the conduction conserves, so no energy is lost
    /// between grid and particles (a tabulated caloric curve would differ by its
    /// tabulation error, ~1e-6 of the energy moved).
    props: Vec<crate::thermal::ThermalProps>,
    /// The lowest and highest temperature a boundary imposes (K: the fixed temperature,
    /// the ambient of convective and radiative faces and surfaces); None if every boundary
    /// is insulated. With the old field's extremes they bound the new field (the maximum
    /// principle of conduction without sources).
    env: Option<[f64; 2]>,
    /// Steps halved since the stage was built (a conduction failure or a new field out of
    /// the old field's and the boundaries' bounds); see [`ThermalStage::step_on`].
    pub halvings: usize,
    /// The materials the conduction sees: the state's, then per material its copies with
    /// the conductivity scaled by the fill levels 2^(−b/8), b = 1..=[`FILL_LEVELS`] (see
    /// [`conduction_material`]); built for the state's material count.
    partial: Vec<crate::material::Material>,
    /// During a cooling ([`ThermalStage::cool_plan`]: the particles do not move, only their
    /// energy and temperature change) the cell matter, the conduction's material per cell
    /// and the particles' cell overlaps, taken once at its start and used by every step
    /// (the same values and bits: 2 of the 4 particle passes of a step saved, the other
    /// two without the box–cell intersection, one of them in parallel).
    held: Option<std::sync::Arc<Held>>,
}

/// What a cooling's steps share ([`ThermalStage::held`]).
struct Held {
    cm: transfer::CellMatter,
    cmat: Vec<u16>,
    /// The particles' cell overlaps.
    table: transfer::OverlapTable,
}

/// Fill levels of partial cells, 8 per octave: down to a fill of 2⁻²⁰ ≈ 1e-6.
const FILL_LEVELS: usize = 160;

/// The material index the conduction sees for a cell of material `m` (of `n_mat`) filled
/// to the volume fraction `fill`: a partial cell conducts as its matter does, with
/// k_eff = fill · k (the parallel, Voigt mixture of matter and vacuum, exact for heat
/// flowing along a thin skin), rounded to the nearest of 8 levels per octave (within
/// ±4.4 %); a cell filled to ≥ 2^(−1/16) ≈ 96 % is full. With the full k a thin skin
/// cell (5 % of a cell's heat capacity) is 20 times stiffer than the bulk, and the ADI
/// splitting error of a long step there was tens of kelvin (issue 7).
fn conduction_material(m: u16, fill: f64, n_mat: usize) -> u16 {
    if m == transfer::VACUUM {
        return m;
    }
    let b = (-8.0 * fill.max(1e-300).log2()).round();
    if !(b >= 1.0) {
        return m;
    }
    let b = (b as usize).min(FILL_LEVELS);
    (n_mat + m as usize * FILL_LEVELS + b - 1) as u16
}

/// The materials of [`conduction_material`]'s indices: `mats`, then per material its
/// copies at the fill levels 2^(−b/8) (only the conductivity scaled); None when the
/// indices would pass the u16 range (then partial cells keep the full k).
fn partial_materials(mats: &[crate::material::Material]) -> Option<Vec<crate::material::Material>> {
    use crate::material::Prop;
    if mats.len() * (FILL_LEVELS + 1) >= transfer::VACUUM as usize {
        return None;
    }
    let mut out = mats.to_vec();
    for m in mats {
        for b in 1..=FILL_LEVELS {
            let f = (-(b as f64) / 8.0).exp2();
            let mut c = m.clone();
            c.conductivity = match &m.conductivity {
                Prop::Const(v) => Prop::Const(v * f),
                Prop::Table { temperature, value } => Prop::Table { temperature: temperature.clone(), value: value.iter().map(|v| v * f).collect() },
            };
            out.push(c);
        }
    }
    Some(out)
}

/// Times a thermal step is halved, recursively, before it fails: 2¹² = 4096 sub-steps
/// (a 5 % partial cell of graphite at 1 mm needs steps ≲ 2 ms: Crank–Nicolson is monotone
/// there only for Δt < C/(θ ΣG), its capacity C being 5 % of a full cell's).
const MAX_HALVINGS: usize = 12;

/// Tolerance of the maximum-principle check, relative to the temperature range it bounds:
/// Crank–Nicolson's small overshoots at a steep front pass, a factorisation error that
/// hands a low-capacity cell its neighbour's increment does not.
const BOUND_TOLERANCE: f64 = 0.01;

impl ThermalStage {
    /// The stage of conductor `cond` run with `params` (its boundaries bound the field).
    pub fn with(cond: crate::parallel::conduction::Conductor, props: Vec<crate::thermal::ThermalProps>, params: &crate::thermal::adi::ThermalParams) -> ThermalStage {
        use crate::thermal::adi::BoundaryCondition;
        let amb: Vec<f64> = params.domain.iter().chain(std::iter::once(&params.surface)).filter(|b| **b != BoundaryCondition::Insulated).map(|b| b.ambient()).collect();
        let env = (!amb.is_empty()).then(|| [amb.iter().cloned().fold(f64::INFINITY, f64::min), amb.iter().cloned().fold(f64::NEG_INFINITY, f64::max)]);
        ThermalStage { cond, props, env, halvings: 0, partial: Vec::new(), held: None }
    }

    pub fn new(s: &Scene) -> Result<ThermalStage, String> {
        use crate::thermal::adi::{BoundaryCondition, ThermalParams};
        let bc = match &s.target.thermal {
            ThermalBoundary::Insulated => BoundaryCondition::Insulated,
            ThermalBoundary::Fixed { temperature } => BoundaryCondition::Fixed { t: *temperature },
            ThermalBoundary::Convective { h, ambient } => BoundaryCondition::Convective { h: *h, t_inf: *ambient },
            ThermalBoundary::Radiative { emissivity, ambient } => BoundaryCondition::Radiative { emissivity: *emissivity, t_inf: *ambient },
        };
        let params = ThermalParams::uniform(bc);
        let cond = crate::parallel::conduction::Conductor::new(&*crate::parallel::world(), &s.target.domain.grid(), params.clone())?;
        Ok(ThermalStage::with(cond, crate::thermal::ThermalProps::all(&s.target.materials)?, &params))
    }

    /// Conduct for `duration` in `steps` implicit steps growing geometrically (ratio 1.5),
    /// so the steep gradients just after a pulse get short steps.
    /// Returns the steps taken (more than `steps` where steps were halved).
    pub fn cool(&mut self, st: &mut State, duration: f64, steps: usize) -> Result<usize, StageError> {
        self.cool_plan(st, &cooling_steps(duration, steps), None)
    }

    /// [`ThermalStage::cool`] on a distributed state (`parallel::dist`): the same steps,
    /// each [`ThermalStage::run_distributed`], then the ghost copies refreshed from their
    /// owners (`Distributed::exchange`; the particles did not move, so the hydro's cell
    /// ranges hold), so that the state leaves the cooling with exact ghosts.
    pub fn cool_distributed(&mut self, st: &mut State, ds: &mut Distributed, duration: f64, steps: usize) -> Result<usize, StageError> {
        self.cool_plan(st, &cooling_steps(duration, steps), Some(ds))
    }

    /// The steps `dts` one after the other, on the whole grid or (`ds`) the rank's box.
    fn cool_plan(&mut self, st: &mut State, dts: &[f64], ds: Option<&mut Distributed>) -> Result<usize, StageError> {
        if dts.is_empty() {
            return Ok(0);
        }
        let g = ds.as_ref().map_or_else(|| st.grid.clone(), |d| d.grid().clone());
        self.held = Some(std::sync::Arc::new(self.matter(&g, st)));
        let r = self.cool_plan_held(st, dts, ds);
        self.held = None;
        r
    }

    /// The cell matter of the particles on grid `g`, the material each cell conducts
    /// with (partial cells: their fill's share of k, [`conduction_material`]) and the
    /// particles' cell overlaps.
    fn matter(&mut self, g: &Grid, st: &State) -> Held {
        let nm = st.materials.len();
        if self.partial.len() != nm * (FILL_LEVELS + 1) {
            self.partial = partial_materials(&st.materials).unwrap_or_default();
        }
        let cm = transfer::cell_matter(g, &st.particles, nm);
        let cmat = if self.partial.is_empty() {
            cm.material.clone()
        } else {
            let fill = transfer::cell_fill(g, &st.particles);
            cm.material.iter().zip(&fill).map(|(&m, &f)| conduction_material(m, f, nm)).collect()
        };
        Held { cm, cmat, table: transfer::OverlapTable::new(g, &st.particles) }
    }

    fn cool_plan_held(&mut self, st: &mut State, dts: &[f64], ds: Option<&mut Distributed>) -> Result<usize, StageError> {
        let mut taken = 0;
        match ds {
            None => {
                let g = st.grid.clone();
                for &dt in dts {
                    taken += self.step_on(&g, st, dt, None)?;
                }
            }
            Some(ds) => {
                for &dt in dts {
                    taken += self.run_distributed(st, ds, dt)?;
                }
                if !dts.is_empty() {
                    ds.exchange(st).map_err(StageError::Fatal)?;
                }
            }
        }
        Ok(taken)
    }

    /// The time error of a cooling (K, Richardson): `before` is the state the cooling of
    /// [`ThermalStage::cool`] (`duration`, `steps`) started from and `after` its result;
    /// `before` is cooled again with every step of the plan halved, and the plan's error
    /// is bounded by 2 max |T_plan − T_halved| over the (own) particles — the Richardson
    /// estimate for order 1, an upper bound for any order ≥ 1: the conduction is second
    /// order in time (Douglas–Gunn on Crank–Nicolson; the estimate is then 1.5× the
    /// error), but the particle–cell transfer of each step is first order where a
    /// particle straddles cells (a particle lying in one cell, as after the remap, does
    /// not). Costs twice the cooling; leaves the stage as it was (its halving count; the
    /// conduction keeps no history across a field it did not return). `before` is
    /// consumed.
    pub fn time_error(&mut self, mut before: State, after: &State, duration: f64, steps: usize, mut ds: Option<&mut Distributed>) -> Result<f64, StageError> {
        let plan = cooling_steps(duration, steps);
        let halved: Vec<f64> = plan.iter().flat_map(|&dt| [0.5 * dt, dt - 0.5 * dt]).collect();
        let halvings = self.halvings;
        if after.particles.len() != before.particles.len() {
            return Err(StageError::Fatal("thermal time error: the states differ".into()));
        }
        self.cool_plan(&mut before, &halved, ds.as_deref_mut())?;
        let ds = ds.as_deref();
        self.halvings = halvings;
        let (a, b) = (&after.particles, &before.particles);
        let own = |i: usize| ds.is_none_or(|d| d.is_own(i));
        let mut worst = [(0..a.len()).filter(|&i| own(i)).map(|i| (a.temperature[i] - b.temperature[i]).abs()).fold(0.0f64, f64::max)];
        if let Some(d) = ds {
            d.maxes(&mut worst);
        }
        Ok(2.0 * worst[0])
    }

    /// [`Stage::run`] on a distributed state between pulses (issue 9): `st.particles` is
    /// the rank's store (own particles and ghost copies, `parallel::dist`), `st.grid` the
    /// whole grid. The cell matter and temperatures are taken on the rank's grid (its box
    /// with the ghost layers: complete on the own cells and the inner ghost layers), the
    /// conduction steps the own cells (`Conductor::step_own`: the conductor's boxes must be
    /// the hydro's), the energy and temperature change of the own cells are sent to the
    /// neighbours' ghost cells (`Distributed::exchange_cells`), and every particle of the
    /// store takes its cells' share: an own particle gets the one-rank increments of the
    /// replicated [`Stage::run`] on the same ranks, bit for bit. Ghost copies that overlap
    /// the outermost ghost layer (whose cell mass misses the particles beyond the box)
    /// take a wrong share: stale, as after a hydro step, until the next
    /// `Distributed::exchange` (which [`ThermalStage::cool_distributed`] makes at its end).
    /// Arrays of the rank's grid only; the boundary loss is the sum over the ranks, on
    /// every rank.
    pub fn run_distributed(&mut self, st: &mut State, ds: &Distributed, dt: f64) -> Result<usize, StageError> {
        if !ds.active {
            return Err(StageError::Fatal("the distributed cooling ran on a replicated state".into()));
        }
        self.step_on(ds.grid(), st, dt, Some(ds))
    }

    /// A step of `dt` on grid `g` ([`ThermalStage::attempt`]) under step control: a step
    /// the conduction fails (a non-positive temperature, Picard not converging) or whose
    /// new field leaves the bounds of the old field and the boundaries (the maximum
    /// principle, within [`BOUND_TOLERANCE`] of their range) is replaced by two half steps,
    /// recursively, up to [`MAX_HALVINGS`] times; then it fails naming the cause. Such a
    /// step arises where a low-capacity partial cell (a few % of matter) is coupled to a
    /// bulk cell: the ADI factorisation error of a long step hands it the bulk cell's
    /// increment. Returns the steps taken.
    fn step_on(&mut self, g: &Grid, st: &mut State, dt: f64, ds: Option<&Distributed>) -> Result<usize, StageError> {
        self.step_halving(g, st, dt, ds, 0)
    }

    fn step_halving(&mut self, g: &Grid, st: &mut State, dt: f64, ds: Option<&Distributed>, depth: usize) -> Result<usize, StageError> {
        match self.attempt(g, st, dt, ds)? {
            None => Ok(1),
            Some(_) if depth < MAX_HALVINGS => {
                self.halvings += 1;
                let h = 0.5 * dt;
                Ok(self.step_halving(g, st, h, ds, depth + 1)? + self.step_halving(g, st, dt - h, ds, depth + 1)?)
            }
            Some(why) => Err(StageError::Fatal(format!("{why}; the thermal step still fails after halving it {MAX_HALVINGS} times (to {dt:.3e} s) at t = {:.6e} s", st.time))),
        }
    }

    /// One step on grid `g` (the whole grid, or with `ds` the rank's box of it): cell
    /// matter and temperature from the particles, the conduction (all cells, or the own
    /// cells of `ds` with the ghost cells' changes from their owners), the energy change
    /// ρV ∫Cp dT per cell to the particles, the cell temperature change to the particles
    /// whose centre lies in it. A step the conduction fails or whose field breaks the
    /// bounds (see [`ThermalStage::step_on`]) changes nothing and returns why (the same on
    /// every rank).
    fn attempt(&mut self, g: &Grid, st: &mut State, dt: f64, ds: Option<&Distributed>) -> Result<Option<String>, StageError> {
        // held over a cooling's steps (the particles do not move), else taken now
        let held = match self.held.clone() {
            Some(h) if h.table.len() == st.particles.len() => h,
            _ => std::sync::Arc::new(self.matter(g, st)),
        };
        let (cm, cmat, table) = (&held.cm, &held.cmat, &held.table);
        let mats: &[crate::material::Material] = if self.partial.is_empty() { &st.materials } else { &self.partial };
        let t_old = table.cell_average(g.cells(), &st.particles, &st.particles.temperature, &cm.mass);
        // energy change per cell: the heat content ρV ∫Cp dT of its material
        let de_of = |c: usize, t_new: f64| {
            let m = cm.material[c];
            if m == transfer::VACUUM {
                0.0
            } else {
                let cp = &self.props[m as usize].cp;
                cm.mass[c] * (cp.integral(t_new) - cp.integral(t_old[c]))
            }
        };
        let env = self.env;
        // the old field's and the boundaries' bounds, widened by the tolerance; the first
        // cell of `cells` outside them
        let bounds = |lo: f64, hi: f64| {
            let (lo, hi) = match env {
                Some([a, b]) => (lo.min(a), hi.max(b)),
                None => (lo, hi),
            };
            let tol = BOUND_TOLERANCE * (hi - lo) + 1e-9 * hi.abs();
            [lo - tol, hi + tol]
        };
        let outside = |cells: &mut dyn Iterator<Item = (usize, f64)>, b: [f64; 2]| {
            for (c, t) in cells {
                if cm.material[c] != transfer::VACUUM && !(t >= b[0] && t <= b[1]) {
                    return Some((c, t));
                }
            }
            None
        };
        let name = |c: usize, t: f64, b: [f64; 2]| {
            let [i, j, k] = g.ijk(c);
            let f = g.first;
            format!("thermal step of {dt:.3e} s: cell ({}, {}, {}) went to {t:.6e} K, out of the old field's and the boundaries' range [{:.6e}, {:.6e}] K", i + f[0], j + f[1], k + f[2], b[0], b[1])
        };
        let (de, dtc, info) = match ds {
            None => {
                let (lo, hi) = (0..g.cells())
                    .into_par_iter()
                    .filter(|&c| cm.material[c] != transfer::VACUUM)
                    .fold(|| (f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| (a.min(t_old[c]), b.max(t_old[c])))
                    .reduce(|| (f64::INFINITY, f64::NEG_INFINITY), |(a, b), (c, d)| (a.min(c), b.max(d)));
                let mut t_new = t_old.clone();
                let info = match self.cond.step(&mut t_new, &cm.density, &cmat, mats, dt) {
                    Ok(i) => i,
                    Err(why) => return Ok(Some(why)),
                };
                let b = bounds(lo, hi);
                if let Some((c, t)) = outside(&mut t_new.iter().cloned().enumerate(), b) {
                    return Ok(Some(name(c, t, b)));
                }
                let de: Vec<f64> = (0..g.cells()).into_par_iter().map(|c| de_of(c, t_new[c])).collect();
                let dtc: Vec<f64> = t_new.par_iter().zip(&t_old).map(|(a, b)| a - b).collect();
                (de, dtc, info)
            }
            Some(ds) => {
                let (own, own_local) = ds.own_cells();
                let cells: Vec<usize> = block::rows(g, &own_local).flatten().collect();
                let mut t: Vec<f64> = cells.iter().map(|&c| t_old[c]).collect();
                let rho: Vec<f64> = cells.iter().map(|&c| cm.density[c]).collect();
                let mat: Vec<u16> = cells.iter().map(|&c| cmat[c]).collect();
                // the bounds over every rank's own matter cells
                let mut ext = cells.iter().filter(|&&c| cm.material[c] != transfer::VACUUM).fold([f64::NEG_INFINITY, f64::NEG_INFINITY], |[a, b], &c| [a.max(-t_old[c]), b.max(t_old[c])]);
                ds.maxes(&mut ext);
                let info = match self.cond.step_own(ds.comm(), ds.dims(), &own, &mut t, &rho, &mat, mats, dt) {
                    Ok(i) => i,
                    Err(why) => return Ok(Some(why)),
                };
                // out of bounds on any rank: every rank rejects the step, the lowest
                // rank's first cell named
                let b = bounds(-ext[0], ext[1]);
                let bad = outside(&mut cells.iter().zip(&t).map(|(&c, &t)| (c, t)), b);
                let mut flag = [if bad.is_some() { -(ds.comm().rank() as f64) } else { f64::NEG_INFINITY }];
                ds.maxes(&mut flag);
                if flag[0] > f64::NEG_INFINITY {
                    let why = bad.map(|(c, t)| name(c, t, b)).unwrap_or_default();
                    let all = ds.comm().all_gather_bytes(why.as_bytes());
                    let r = (-flag[0]) as usize;
                    return Ok(Some(String::from_utf8_lossy(&all[r]).into_owned()));
                }
                // (ΔE, ΔT) per cell, the ghost cells' from their owners
                let mut dq = vec![0.0; 2 * g.cells()];
                for (&c, &tn) in cells.iter().zip(&t) {
                    dq[2 * c] = de_of(c, tn);
                    dq[2 * c + 1] = tn - t_old[c];
                }
                ds.exchange_cells(&mut dq, 2).map_err(StageError::Fatal)?;
                let de = dq.iter().step_by(2).copied().collect();
                let dtc = dq.iter().skip(1).step_by(2).copied().collect();
                (de, dtc, info)
            }
        };
        st.boundary_energy_loss += info.boundary_loss;
        // particles take the new cell temperature shift
        table.add_cell_energy(&mut st.particles, &cm.mass, &de);
        table.add_centre_shift(&mut st.particles.temperature, &dtc);
        Ok(None)
    }
}

/// The steps of a cooling of `duration` (s) in `steps` implicit steps growing
/// geometrically, the last one ending at `duration` exactly; none for a duration ≤ 0.
/// The ratio is 1.5 up to 20 steps (the default plan: its last step a third of the
/// duration) and 1.5^(20/steps) above, so that the last-to-first step ratio stays
/// 1.5¹⁹ and every step shrinks as 1/steps: the plan converges at the scheme's order as
/// `numerics.thermal_steps` grows. (With the ratio fixed at 1.5 more steps only added
/// ever shorter first steps: the last steps, and the time error, stayed the same —
/// 2.15 K at 20, 40 or 80 steps in the test below — and 1.5ⁿ overflowed past n ≈ 1750.)
fn cooling_steps(duration: f64, steps: usize) -> Vec<f64> {
    if duration <= 0.0 {
        return Vec::new();
    }
    let r: f64 = if steps <= 20 { 1.5 } else { 1.5f64.powf(20.0 / steps as f64) };
    let n = steps.max(1) as i32;
    let dt0 = duration * (r - 1.0) / (r.powi(n) - 1.0);
    let mut t = 0.0;
    let mut out = Vec::with_capacity(n as usize);
    for k in 0..n {
        let dt = if k == n - 1 { duration - t } else { dt0 * r.powi(k) };
        out.push(dt);
        t += dt;
    }
    out
}

impl Stage for ThermalStage {
    fn name(&self) -> &'static str {
        "thermal"
    }
    fn reads(&self) -> &'static [FieldId] {
        &[FieldId::Temperature, FieldId::Density]
    }
    fn writes(&self) -> &'static [FieldId] {
        &[FieldId::Energy, FieldId::Temperature]
    }
    fn dt_limit(&self, _state: &State) -> Option<DtLimit> {
        None
    }
    fn run(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        let g = st.grid.clone();
        self.step_on(&g, st, dt, None).map(|_| ())
    }
}

#[cfg(test)]
mod thermal_stage_tests {
    use super::*;
    use crate::material::CaloricCurve;
    use crate::grid::Grid;
    use crate::material::library;
    use crate::particles::Particles;
    use crate::thermal::adi::{BoundaryCondition, Conduction, ThermalParams};

    /// Push a graphite particle at rest: centre `x`, sizes `h` (m), temperature `t` (K).
    fn push_graphite(p: &mut Particles, m: &crate::material::Material, cu: &CaloricCurve, x: [f64; 3], h: [f64; 3], t: f64) {
        p.body.push(0);
        p.material.push(0);
        for a in 0..3 {
            p.x[a].push(x[a]);
            p.h[a].push(h[a]);
            p.u[a].push(0.0);
        }
        p.mass.push(m.density * h[0] * h[1] * h[2]);
        p.rho.push(m.density);
        p.temperature.push(t);
        p.e.push(cu.energy(t));
        p.p.push(0.0);
        p.c.push(0.0);
    }

    /// 5³ graphite particles of one cell size, offset so that each straddles 8 cells of a
    /// 6³ grid; the two x-first layers at 1500 K if `hot`, the rest at 500 K.
    fn state(hot: bool) -> State {
        lattice([6, 6, 6], [0..5, 0..5, 0..5], 0.8, |c, _| if hot && c[0] < 2 { 1500.0 } else { 500.0 })
    }

    /// Graphite particles of one cell size (1 mm cells on an `n` grid), one per cell of
    /// `cells` (x fastest), each at `offset` of a cell from its cell's lower corner (0.5:
    /// centred, else straddling 8 cells), at temperature `t(cell, centre)`.
    fn lattice(n: [usize; 3], cells: [std::ops::Range<usize>; 3], offset: f64, t: impl Fn([usize; 3], [f64; 3]) -> f64) -> State {
        let g = Grid::new([0.0; 3], [1e-3; 3], n);
        let m = library::graphite();
        let cu = CaloricCurve::new(&m);
        let mut p = Particles::default();
        for k in cells[2].clone() {
            for j in cells[1].clone() {
                for i in cells[0].clone() {
                    let x = [(i as f64 + offset) * 1e-3, (j as f64 + offset) * 1e-3, (k as f64 + offset) * 1e-3];
                    push_graphite(&mut p, &m, &cu, x, [1e-3; 3], t([i, j, k], x));
                }
            }
        }
        State::at_rest(g, vec![m], p)
    }

    fn stage(st: &State) -> ThermalStage {
        let mut p = ThermalParams::uniform(BoundaryCondition::Insulated);
        p.picard_tol = 1e-9;
        ThermalStage::with(Conduction::new(&st.grid, p.clone()).unwrap().into(), crate::thermal::ThermalProps::all(&st.materials).unwrap(), &p)
    }

    fn energy(st: &State) -> f64 {
        let p = &st.particles;
        (0..p.len()).map(|i| p.mass[i] * p.e[i]).sum()
    }

    /// A uniform field in an insulated body: conduction is a no-op, and the particles'
    /// energy is unchanged to round-off.
    #[test]
    fn no_op_conduction_keeps_particle_energy() {
        let mut st = state(false);
        let e0 = energy(&st);
        let mut th = stage(&st);
        th.run(&mut st, 0.5).unwrap();
        let e1 = energy(&st);
        assert!((e1 - e0).abs() <= 1e-13 * e0, "{e0} → {e1}");
        assert_eq!(st.boundary_energy_loss, 0.0);
        assert!(st.particles.temperature.iter().all(|&t| (t - 500.0).abs() < 1e-9));
    }

    /// A hot layer conducting into the rest of an insulated body: the energy the grid
    /// moves goes back to the particles without loss (Σ m e conserved to the Picard
    /// tolerance, 1e-9 K here), and heat did flow.
    #[test]
    fn conduction_moves_energy_between_particles_without_loss() {
        let mut st = state(true);
        let e0 = energy(&st);
        let hot0: f64 = (0..st.particles.len()).filter(|&i| st.particles.x[0][i] < 2.5e-3).map(|i| st.particles.mass[i] * st.particles.e[i]).sum();
        let mut th = stage(&st);
        for _ in 0..4 {
            th.run(&mut st, 2e-3).unwrap();
        }
        let e1 = energy(&st);
        let hot1: f64 = (0..st.particles.len()).filter(|&i| st.particles.x[0][i] < 2.5e-3).map(|i| st.particles.mass[i] * st.particles.e[i]).sum();
        let moved = hot0 - hot1;
        eprintln!("particle energy {e0:.9e} → {e1:.9e} J (rel {:.2e}); moved out of the hot layers {moved:.4e} J", (e1 - e0) / e0);
        assert!(moved > 1e-3 * hot0, "heat flowed: {moved}");
        assert!((e1 - e0).abs() <= 1e-9 * moved, "lost {} J of {moved} J moved", e0 - e1);
    }

    /// Graphite on an `nx` × 8 × 9 grid of 1 mm cells: a bulk of one particle per cell in
    /// the layers k = 1..8 (400–900 K, a gradient along x over the first 8 columns and along z) over a thin cold skin in
    /// the bottom layer k = 0 (particles 0.05 mm thick against the bulk: a 5 % partial
    /// cell at 300 K), the domain faces at `bc`.
    fn skin_state(nx: usize) -> State {
        let g = Grid::new([0.0; 3], [1e-3; 3], [nx, 8, 9]);
        let m = library::graphite();
        let cu = CaloricCurve::new(&m);
        let mut p = Particles::default();
        for k in 0..9 {
            for j in 0..8 {
                for i in 0..nx {
                    let (z, hz, t) = if k == 0 { (1e-3 - 0.025e-3, 0.05e-3, 300.0) } else { ((k as f64 + 0.5) * 1e-3, 1e-3, 400.0 + 300.0 * (i as f64 / 7.0).min(1.0) + 200.0 * (k - 1) as f64 / 7.0) };
                    push_graphite(&mut p, &m, &cu, [(i as f64 + 0.5) * 1e-3, (j as f64 + 0.5) * 1e-3, z], [1e-3, 1e-3, hz], t);
                }
            }
        }
        State::at_rest(g, vec![m], p)
    }

    /// The step control and the partial cells (issue 7): 1 s of cooling of a cold 5 %
    /// skin under a hot bulk. One ADI step of the conduction alone fails there (Picard
    /// does not converge); the stage halves it until every sub-step keeps the field within
    /// the old field's and the boundaries' range. In 1, 10, 20 and 40 geometric steps: the
    /// field stays in [300, 900] K, Σ m e (+ the boundary loss: radiating faces) is
    /// conserved to round-off, and from 10 steps on it is within 1.5 K (0.25 % of the
    /// initial spread) of 4000 steps of 0.25 ms (measured 0.82–0.92 K; with the full k in
    /// the skin cells, before `conduction_material`, 20 steps were 2.9 K and 9.2 K off
    /// there, the ADI splitting error of a cell 20 times stiffer than the bulk).
    #[test]
    fn halving_keeps_a_partial_cell_within_the_maximum_principle() {
        use crate::solver::transfer;
        for radiative in [false, true] {
            let st0 = skin_state(8);
            let bc = if radiative { BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 } } else { BoundaryCondition::Insulated };
            let mut params = ThermalParams::uniform(bc);
            params.picard_tol = 1e-9;
            let props = crate::thermal::ThermalProps::all(&st0.materials).unwrap();
            let make = || ThermalStage::with(Conduction::new(&st0.grid, params.clone()).unwrap().into(), props.clone(), &params);
            // the conduction alone: one step of 1 s
            let g = &st0.grid;
            let cm = transfer::cell_matter(g, &st0.particles, 1);
            let t_old = transfer::cell_average(g, &st0.particles, &st0.particles.temperature, &cm.mass);
            assert!((cm.density[g.idx(3, 3, 0)] / st0.materials[0].density - 0.05).abs() < 1e-9, "a 5 % skin cell");
            let mut t1 = t_old.clone();
            let fill = transfer::cell_fill(g, &st0.particles);
            let cmat: Vec<u16> = cm.material.iter().zip(&fill).map(|(&m, &f)| conduction_material(m, f, 1)).collect();
            assert_eq!(cmat[g.idx(3, 3, 0)], 1 + 35 - 1, "the skin's fill level: round(−8 log₂ 0.05) = 35");
            let raw = Conduction::new(g, params.clone()).unwrap().step(&mut t1, &cm.density, &cmat, &partial_materials(&st0.materials).unwrap(), 1.0);
            let raw_min = t1.iter().zip(&cm.material).filter(|(_, &m)| m != transfer::VACUUM).map(|(t, _)| *t).fold(f64::INFINITY, f64::min);
            eprintln!("radiative {radiative}: one ADI step of 1 s alone: {}", match &raw { Ok(_) => format!("min T {raw_min:.2} K (old min 300 K)"), Err(e) => e.clone() });
            assert!(raw.is_err() || raw_min < 300.0 - 0.01 * 600.0, "the case needs the control");
            // reference: 4000 steps of 0.25 ms
            let mut rf = st0.clone();
            let mut th_ref = make();
            for _ in 0..4000 {
                th_ref.run(&mut rf, 2.5e-4).unwrap();
            }
            let e = |s: &State| energy(s) + s.boundary_energy_loss;
            let e0 = energy(&st0);
            let er = e(&rf);
            for steps in [1, 10, 20, 40] {
                // the stage, controlled: 1 s in `steps` geometric steps
                let mut st = st0.clone();
                let mut th = make();
                let taken = th.cool(&mut st, 1.0, steps).unwrap();
                let e1 = e(&st);
                let moved: f64 = (0..st.particles.len()).map(|i| st.particles.mass[i] * (st.particles.e[i] - st0.particles.e[i]).abs()).sum();
                let pt = &st.particles.temperature;
                let (lo, hi) = pt.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
                let worst = pt.iter().zip(&rf.particles.temperature).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                eprintln!(
                    "radiative {radiative}: {steps} steps asked, {taken} taken ({} halvings), T {lo:.3} .. {hi:.3} K, against 4000 steps within {worst:.3} K; Σ m e + loss − E0 = {:.3e} J (reference {:.3e} J) of {moved:.3e} J moved, loss {:.3e} J (reference {:.3e} J, {} halvings)",
                    th.halvings,
                    e1 - e0,
                    er - e0,
                    st.boundary_energy_loss,
                    rf.boundary_energy_loss,
                    th_ref.halvings
                );
                assert!(lo >= 300.0 - 1e-9 && hi <= 900.0 + 1e-9, "T {lo} .. {hi} K out of [300, 900] K");
                assert!((e1 - e0).abs() <= 1e-9 * moved && (er - e0).abs() <= 1e-9 * moved, "energy defect {} J, reference {} J", e1 - e0, er - e0);
                if radiative {
                    assert!(st.boundary_energy_loss > 1e-3 * moved, "the faces radiate");
                }
                if steps >= 10 {
                    assert!(worst <= 1.5, "{steps} steps: {worst} K from the reference, more than 0.25 % of the initial 600 K spread");
                }
                if steps == 1 {
                    assert!(th.halvings > 0 && taken == th.halvings + 1, "{taken} steps, {} halvings", th.halvings);
                }
            }
        }
    }

    /// The step control on a distributed state: the skin of
    /// `halving_keeps_a_partial_cell_within_the_maximum_principle` on 16 × 8 × 9 cells,
    /// radiating, cut in x over 2 thread ranks, 1 s of cooling in one step. Every rank
    /// halves exactly as one rank does (the same steps taken and halved, the decisions
    /// agreed over the ranks), and the gathered field is one rank's within 1e-12.
    #[test]
    fn distributed_cooling_halves_as_one_rank() {
        use crate::parallel::conduction::tests::{on_ranks, ThreadComm};
        use crate::parallel::conduction::Conductor;
        use std::rc::Rc;
        let st0 = skin_state(16);
        let cs: Vec<u32> = (0..=st0.grid.cells() as u32).collect();
        assert_eq!(st0.particles.len(), st0.grid.cells(), "one particle per cell, in cell order");
        let mut params = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
        params.picard_tol = 1e-9;
        let props = crate::thermal::ThermalProps::all(&st0.materials).unwrap();
        let mut one = st0.clone();
        let mut th1 = ThermalStage::with(Conduction::new(&one.grid, params.clone()).unwrap().into(), props.clone(), &params);
        let taken1 = th1.cool(&mut one, 1.0, 1).unwrap();
        assert!(th1.halvings > 0, "the case needs the control");
        let runs = on_ranks(2, |comm| {
            crate::parallel::set_world(Rc::new(ThreadComm { hub: comm.hub.clone(), rank: comm.rank }));
            let make = |g: &Grid| HydroStage::new(g, &st0.materials, HydroParams::default());
            let mut ds = crate::parallel::dist::Distributed::for_run(&st0.grid, make).unwrap().expect("a distributed state");
            assert_eq!(ds.dims(), [2, 1, 1]);
            let mut st = st0.clone();
            ds.scatter(&mut st, &cs);
            let mut th = ThermalStage::with(Conductor::new(comm, &st.grid, params.clone()).unwrap(), props.clone(), &params);
            let taken = th.cool_distributed(&mut st, &mut ds, 1.0, 1).unwrap();
            let (whole, _) = ds.gather(&mut st.particles, false).unwrap();
            (taken, th.halvings, whole, st.boundary_energy_loss)
        });
        let p1 = &one.particles;
        for (r, (taken, halvings, w, loss)) in runs.iter().enumerate() {
            assert_eq!((*taken, *halvings), (taken1, th1.halvings), "rank {r}: steps taken and halved");
            assert_eq!(w.len(), p1.len(), "rank {r}: gathered particles");
            let worst = (0..w.len()).map(|i| (w.temperature[i] - p1.temperature[i]).abs() / p1.temperature[i]).fold(0.0, f64::max);
            assert!(worst <= 1e-12, "rank {r}: T within {worst:e} of one rank");
            assert!((loss - one.boundary_energy_loss).abs() <= 1e-10 * one.boundary_energy_loss, "rank {r}: boundary loss {loss} vs {}", one.boundary_energy_loss);
            eprintln!("rank {r}: {taken} steps ({halvings} halved) as on one rank, T within {worst:.2e}");
        }
    }

    /// A graphite block in vacuum on an `n` grid of 1 mm cells (one vacuum layer on each
    /// face, two at the +x face): one particle of one cell size per cell, its centre 0.8
    /// of a cell into it (each straddles 8 cells), a hot spot of 1900 K at the grid's
    /// centre (across the block cuts) over 400 K; and the whole grid's per-cell ranges of
    /// the store (it is in cell order).
    fn block_state(n: [usize; 3]) -> (State, Vec<u32>) {
        let g = Grid::new([0.0; 3], [1e-3; 3], n);
        let m = library::graphite();
        let cu = CaloricCurve::new(&m);
        let mut p = Particles::default();
        let mut count = vec![0u32; g.cells()];
        for k in 1..n[2] - 1 {
            for j in 1..n[1] - 1 {
                for i in 1..n[0] - 2 {
                    let x = [(i as f64 + 0.8) * 1e-3, (j as f64 + 0.8) * 1e-3, (k as f64 + 0.8) * 1e-3];
                    count[g.idx(i, j, k)] += 1;
                    let r2: f64 = (0..3).map(|a| (x[a] * 1e3 - 0.5 * n[a] as f64).powi(2)).sum();
                    push_graphite(&mut p, &m, &cu, x, [1e-3; 3], 400.0 + 1500.0 * (-r2 / 6.0).exp());
                }
            }
        }
        let mut cs = vec![0u32];
        for c in count {
            cs.push(cs[cs.len() - 1] + c);
        }
        (State::at_rest(g, vec![m], p), cs)
    }

    /// The cooling's time error (`ThermalStage::time_error`, Richardson with the plan's
    /// steps halved) against the error measured on a reference of the same plan halved
    /// five times (640 steps): a graphite block with a 1900 K hot spot over 400 K (k(T),
    /// Cp(T): Picard to 1e-10), radiating faces, 0.1 s (the spot spreads over ~4 mm) in
    /// 20, 40 and 80 geometric steps ([`cooling_steps`]). With one particle centred in
    /// each cell (as after a remap) the error falls at second order (measured 2.15, 0.569,
    /// 0.148 K: orders 1.92, 1.95) and the bound is 1.5× it; with particles straddling 8
    /// cells each (`block_state`) the particle–cell transfer makes it first order (35.1,
    /// 16.8, 6.6 K: 1.06, 1.35) and the bound is 1.1–1.3× it. The bound is never below the
    /// error, nor above twice it.
    #[test]
    fn cooling_time_error_bound_holds_and_converges() {
        let n = [14, 12, 12];
        let spot = |x: [f64; 3]| 400.0 + 1500.0 * (-(0..3).map(|a| (x[a] * 1e3 - 0.5 * n[a] as f64).powi(2)).sum::<f64>() / 6.0).exp();
        let centred = lattice(n, [1..13, 1..11, 1..11], 0.5, |_, x| spot(x));
        let (straddling, _) = block_state(n);
        let mut params = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
        params.picard_tol = 1e-10;
        let halve = |p: &[f64]| -> Vec<f64> { p.iter().flat_map(|&dt| [0.5 * dt, dt - 0.5 * dt]).collect() };
        let dur = 0.1;
        for (name, st0, min_order) in [("centred", centred, 1.8), ("straddling", straddling, 0.95)] {
            let props = crate::thermal::ThermalProps::all(&st0.materials).unwrap();
            let make = || ThermalStage::with(Conduction::new(&st0.grid, params.clone()).unwrap().into(), props.clone(), &params);
            let mut plan = cooling_steps(dur, 20);
            for _ in 0..5 {
                plan = halve(&plan);
            }
            let mut rf = st0.clone();
            make().cool_plan(&mut rf, &plan, None).unwrap();
            let mut errs = vec![];
            for n in [20, 40, 80] {
                let mut th = make();
                let mut st = st0.clone();
                th.cool(&mut st, dur, n).unwrap();
                let bound = th.time_error(st0.clone(), &st, dur, n, None).unwrap();
                let err = (0..st.particles.len()).map(|i| (st.particles.temperature[i] - rf.particles.temperature[i]).abs()).fold(0.0f64, f64::max);
                eprintln!("{name}, {n} steps: time error bound {bound:.4e} K, measured against 640 steps {err:.4e} K (ratio {:.3})", bound / err);
                assert!(err > 1e-6 && bound >= err && bound <= 2.0 * err, "{name}, {n} steps: bound {bound:e} K against the measured {err:e} K");
                errs.push(err);
            }
            for w in errs.windows(2) {
                let order = (w[0] / w[1]).log2();
                eprintln!("{name}: order {order:.2} in time");
                assert!(order >= min_order, "{name}: order {order:.2} in time");
            }
        }
    }

    /// The cooling of a distributed state (`run_distributed` through `cool_distributed`)
    /// on thread ranks — 2 × 1 × 1 and 2 × 2 × 1 blocks (`Conductor::Blocks`) and 1 × 1 × 2
    /// (z slabs, the upper box with its padding layer) — against the replicated cooling on
    /// the same ranks (the field gathered every step) and one rank's: graphite (k(T),
    /// Cp(T): Picard), radiating surfaces, 5 steps of 0.2 s in all. Own particles, gathered
    /// in the one-rank order: T and e bit for bit the replicated run's, the boundary loss
    /// too; against one rank within 1e-12 (the partitioned sweeps round differently from
    /// Thomas); Σ m e + loss conserved as on one rank. The ghost copies, refreshed at the
    /// end, are the replicated run's bits as well.
    #[test]
    fn distributed_cooling_matches_one_rank() {
        use crate::parallel::conduction::tests::{on_ranks, ThreadComm};
        use crate::parallel::conduction::Conductor;
        use crate::parallel::dist::Spread;
        use std::collections::HashMap;
        use std::rc::Rc;
        let (duration, steps) = (0.2, 5);
        let bits = |v: f64| v.to_bits();
        for (n, dims) in [([16, 8, 8], [2, 1, 1]), ([14, 14, 6], [2, 2, 1]), ([6, 6, 17], [1, 1, 2])] {
            let ranks: usize = dims.iter().product();
            let (st0, cs) = block_state(n);
            let mut params = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
            params.picard_tol = 1e-10;
            let props = crate::thermal::ThermalProps::all(&st0.materials).unwrap();
            let energy = |p: &Particles| (0..p.len()).map(|i| p.mass[i] * p.e[i]).sum::<f64>();
            let e0 = energy(&st0.particles);
            // one rank
            let mut one = st0.clone();
            let mut th1 = ThermalStage::with(Conduction::new(&one.grid, params.clone()).unwrap().into(), props.clone(), &params);
            th1.cool(&mut one, duration, steps).unwrap();
            let runs = on_ranks(ranks, |comm| {
                crate::parallel::set_world(Rc::new(ThreadComm { hub: comm.hub.clone(), rank: comm.rank }));
                let make = |g: &Grid| HydroStage::new(g, &st0.materials, HydroParams::default());
                let mut ds = crate::parallel::dist::Distributed::for_run(&st0.grid, make).unwrap().expect("a distributed state");
                assert_eq!(ds.dims(), dims);
                let mut st = st0.clone();
                ds.scatter(&mut st, &cs);
                let mut th = ThermalStage::with(Conductor::new(comm, &st.grid, params.clone()).unwrap(), props.clone(), &params);
                th.cool_distributed(&mut st, &mut ds, duration, steps).unwrap();
                let mut rep = st0.clone();
                let mut th_rep = ThermalStage::with(Conductor::new(comm, &rep.grid, params.clone()).unwrap(), props.clone(), &params);
                th_rep.cool(&mut rep, duration, steps).unwrap();
                // the store's ghost copies (refreshed at the end) against the replicated run
                let at: HashMap<[u64; 3], usize> = (0..rep.particles.len()).map(|i| ([0, 1, 2].map(|a| bits(rep.particles.x[a][i])), i)).collect();
                let (p, q) = (&st.particles, &rep.particles);
                let mut ghosts = 0;
                for i in (0..p.len()).filter(|&i| !ds.is_own(i)) {
                    let k = at[&[0, 1, 2].map(|a| bits(p.x[a][i]))];
                    assert_eq!((bits(p.temperature[i]), bits(p.e[i])), (bits(q.temperature[k]), bits(q.e[k])), "{dims:?}, rank {}: ghost {i}", comm.rank);
                    ghosts += 1;
                }
                let own = ds.counts(&st.particles).0;
                let (whole, _) = ds.gather(&mut st.particles, false).unwrap();
                (whole, st.boundary_energy_loss, rep, own, ghosts)
            });
            let (whole, loss, _, _, _) = &runs[0];
            let (mut worst_t, mut worst_e) = (0.0f64, 0.0f64);
            for (r, (w, l, rp, own, ghosts)) in runs.iter().enumerate() {
                assert_eq!(w.len(), one.particles.len(), "{dims:?}, rank {r}: gathered particles");
                for i in 0..w.len() {
                    assert_eq!((bits(w.temperature[i]), bits(w.e[i])), (bits(rp.particles.temperature[i]), bits(rp.particles.e[i])), "{dims:?}, rank {r}: particle {i} against the replicated run");
                    assert_eq!((bits(w.temperature[i]), bits(w.e[i])), (bits(whole.temperature[i]), bits(whole.e[i])), "{dims:?}: rank {r}'s gather");
                }
                assert_eq!(bits(*l), bits(rp.boundary_energy_loss), "{dims:?}, rank {r}: boundary loss against the replicated run");
                assert_eq!(bits(*l), bits(*loss), "{dims:?}, rank {r}: boundary loss");
                assert!(*ghosts > 0, "{dims:?}, rank {r}: ghosts checked");
                eprintln!("{dims:?} rank {r}: {own} own particles, {ghosts} ghost copies, all the replicated run's bits");
            }
            let (p1, pw) = (&one.particles, whole);
            for i in 0..pw.len() {
                assert_eq!([0, 1, 2].map(|a| bits(pw.x[a][i])), [0, 1, 2].map(|a| bits(p1.x[a][i])), "{dims:?}: particle order");
                let dt = (pw.temperature[i] - p1.temperature[i]).abs() / p1.temperature[i];
                let de = (pw.e[i] - p1.e[i]).abs() / p1.e[i].abs();
                worst_t = worst_t.max(dt);
                worst_e = worst_e.max(de);
                assert!(dt <= 1e-12 && de <= 1e-12, "{dims:?}: particle {i}: T {} vs {} K, e {} vs {} J/kg", pw.temperature[i], p1.temperature[i], pw.e[i], p1.e[i]);
            }
            let moved = (0..p1.len()).map(|i| p1.mass[i] * (p1.e[i] - st0.particles.e[i]).abs()).sum::<f64>();
            let (d1, dd) = (energy(p1) + one.boundary_energy_loss - e0, energy(pw) + loss - e0);
            let rel_loss = (loss - one.boundary_energy_loss).abs() / one.boundary_energy_loss;
            eprintln!(
                "{dims:?}: against one rank T within {worst_t:.2e}, e within {worst_e:.2e} (relative); boundary loss {loss:.6e} J ({rel_loss:.1e} from one rank's), |Δe| moved {moved:.4e} J; Σ m e + loss − E0: {dd:.3e} J here, {d1:.3e} J on one rank (E0 {e0:.6e} J)"
            );
            assert!(one.boundary_energy_loss > 1e-3 * moved, "{dims:?}: the surfaces radiate");
            assert!(rel_loss <= 1e-10, "{dims:?}: boundary loss {loss:e} vs {:e}", one.boundary_energy_loss);
            assert!(dd.abs() <= 1e-9 * moved, "{dims:?}: energy defect {dd:e} J of {moved:e} J moved");
            assert!((dd - d1).abs() <= 1e-12 * e0, "{dims:?}: energy defect {dd:e} J vs one rank's {d1:e} J");
        }
    }
}
