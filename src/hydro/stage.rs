//! The hydro stage: parameters, the deviator hook for strength, and the `Stage` driver.

use super::*;
use crate::material::eos::{self, EosModel, FloorCounts, Floors};
use crate::material::Material;
use crate::particles::split_merge::{absorb_slivers, apply_walls, remap, remap_scatter, FastRemap, RemapScratch, RemapStats, RemapWindow};
use crate::solver::relax::NodeMomentum;
use crate::solver::stage::{DtLimit, FieldId, Stage, StageError, State};

/// Numerical parameters of the hydro scheme (`[numerics]`).
#[derive(Clone, Debug)]
pub struct HydroParams {
    /// Courant number on (c + |u|)/Δx. Default 0.4.
    pub cfl: f64,
    /// Linear artificial viscosity coefficient Q_l. Default 0.5.
    pub q_lin: f64,
    /// Quadratic artificial viscosity coefficient Q_q (enters squared). Default 2.0.
    pub q_quad: f64,
    /// Christensen's monotonic limiter on the artificial viscosity (`hydro::christensen_psi`):
    /// q acts at velocity jumps (shocks), not in smooth compression such as spherical
    /// convergence. Default false here (the validation cases' established figures; with it
    /// Sod's L1 falls from 1.94/1.09% to 1.60/0.93% at 100/200 cells, but the observed order
    /// between them is 0.795 < 0.8, validation/hydro-sod/README.md); scenes default to false
    /// too (`[numerics] q_limiter`).
    pub q_limiter: bool,
    /// Directional compression viscosity (`hydro::DirectionalQ`): q acts as a uniaxial
    /// stress along the density gradient, on the normal strain rate n·∇u·n, not on ∇·u.
    /// Default false (`[numerics] q_directional`): with `q_limiter` and
    /// `floored_particle_power` every hydro case passes except Sod's minimum order, the
    /// limiter's (validation/hydro-noh/README.md).
    pub q_directional: bool,
    /// Kinetic power at floored nodes from the particle's own mid-step velocity
    /// (`hydro::main_step_with`): same total energy, a per-particle split that follows each
    /// particle's kinetic-energy change there. Default false (measured only on the hydro
    /// validation cases: spherical Noh 16³ energy error 2.75e-12 → 1.85e-12, floors remain).
    pub floored_particle_power: bool,
    /// Fraction of the grid velocity (PIC) blended into the particle velocity update; 0 is
    /// the paper's pure momentum-equation (FLIP) update. Default 0 (Sod: 0.05 raises L1 by
    /// ~10%); kinetic energy a blend removes stays in the total energy as heat.
    pub pic_fraction: f64,
    /// Linear viscosity coefficient in expansion Q_e (`expansion_viscosity`); 0 keeps
    /// the viscosity compression-only. Default 0 (the solver sets 1.0 when strength or
    /// damage runs: solids carry tension, and release fronts ring without it).
    pub q_exp: f64,
    /// Density and sound-speed floors (counted when used).
    pub floors: Floors,
    /// Free-surface node treatment: node volumes below this fraction of V_cell/8 are
    /// floored in the node velocity update (kinematic mass, see the module doc of
    /// `hydro`). 0 switches it off; must be in [0, 1]. Default 0.25.
    pub node_volume_floor: f64,
    /// Lonely particles below this fraction of a cell volume are merged into their
    /// neighbour (`particles::split_merge::absorb_slivers`). Default 1e-3.
    pub sliver_fraction: f64,
}

impl Default for HydroParams {
    fn default() -> Self {
        HydroParams { cfl: 0.4, q_lin: 0.5, q_quad: 2.0, q_limiter: false, q_directional: false, floored_particle_power: false, q_exp: 0.0, pic_fraction: 0.0, floors: Floors::default(), node_volume_floor: 0.25, sliver_fraction: 1e-3 }
    }
}

/// Hook through which a strength model updates the stress deviator of one particle during
/// the main step (Voigt xx, yy, zz, xy, yz, zx; `l[i][j] = ∂u_i/∂x_j` of u^{n+1}).
/// Returns the plastic work per unit mass (J/kg) for bookkeeping: it is already in the
/// total energy through the stress work σ:L.
pub trait DeviatorUpdate: Send + Sync {
    #[allow(clippy::too_many_arguments)]
    fn update(&self, material: u16, s: &mut [f64; 6], eps_p: &mut f64, l: &[[f64; 3]; 3], dt: f64, rho: f64, p: f64, t: f64) -> f64;
    /// Shear modulus G (Pa) of `material` at (ρ, p, T), for the CFL limit on the
    /// longitudinal elastic speed √(c² + 4G/(3ρ)) (c the bulk EOS sound speed). Default 0.
    fn shear_modulus(&self, _material: u16, _rho: f64, _p: f64, _t: f64) -> f64 {
        0.0
    }
}

/// Linear-elastic deviator, ds/dt = 2G dev(D) (no rotation, no yield) — a test hook.
pub struct LinearElastic {
    /// Shear modulus per material (Pa).
    pub g: Vec<f64>,
}

impl DeviatorUpdate for LinearElastic {
    fn update(&self, material: u16, s: &mut [f64; 6], _eps_p: &mut f64, l: &[[f64; 3]; 3], dt: f64, _rho: f64, _p: f64, _t: f64) -> f64 {
        let g = self.g[material as usize];
        let tr = (l[0][0] + l[1][1] + l[2][2]) / 3.0;
        s[0] += 2.0 * g * dt * (l[0][0] - tr);
        s[1] += 2.0 * g * dt * (l[1][1] - tr);
        s[2] += 2.0 * g * dt * (l[2][2] - tr);
        s[3] += g * dt * (l[0][1] + l[1][0]);
        s[4] += g * dt * (l[1][2] + l[2][1]);
        s[5] += g * dt * (l[2][0] + l[0][2]);
        0.0
    }
    fn shear_modulus(&self, material: u16, _rho: f64, _p: f64, _t: f64) -> f64 {
        self.g[material as usize]
    }
}

/// What one hydro step did.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepInfo {
    pub remap: RemapStats,
    pub floors: FloorCounts,
}

/// The FPIC hydrodynamic stage.
pub struct HydroStage {
    pub params: HydroParams,
    /// EOS per material index.
    pub eos: Vec<EosModel>,
    rho_ref: Vec<f64>,
    nodes: Nodes,
    q: Vec<f64>,
    /// Directional viscosity (when `q_directional`): node densities, q_dir and n per
    /// particle.
    qdir: (Vec<f64>, Vec<f64>, [Vec<f64>; 3]),
    /// Particle velocities u^n when some node is floored (`main_step_with`).
    u_old: [Vec<f64>; 3],
    scratch: RemapScratch,
    window: RemapWindow,
    /// Wall-clock seconds spent in: remap, EOS, scatter mass/momentum, scatter force,
    /// node update, main step (cumulative; for profiling).
    pub timings: [f64; 6],
    /// Remaps that fell back to the explicit split/merge.
    pub fallbacks: u64,
    hook: Option<Box<dyn DeviatorUpdate>>,
    /// Floors used so far (cumulative).
    pub floor_counts: FloorCounts,
    /// Mass, momentum and energy that left through free/outflow faces (cumulative).
    pub lost: RemapStats,
    /// Node velocities carried between steps (the quasi-static relaxation,
    /// `solver::relax`); None: the node velocities are rebuilt from the particles.
    carried: Option<NodeMomentum>,
}

impl HydroStage {
    /// A hydro stage for `grid` with the EOS of each material (by material index).
    pub fn new(grid: &Grid, materials: &[Material], params: HydroParams) -> Result<HydroStage, String> {
        if !(params.cfl > 0.0 && params.cfl <= 1.0) {
            return Err(format!("numerics.cfl must be in (0, 1], got {}", params.cfl));
        }
        if !(params.q_lin >= 0.0) || !(params.q_quad >= 0.0) || !(params.q_exp >= 0.0) || !(0.0..=1.0).contains(&params.pic_fraction) {
            return Err("artificial viscosity coefficients must be ≥ 0 and pic_fraction in [0, 1]".into());
        }
        if !(0.0..=1.0).contains(&params.node_volume_floor) {
            return Err(format!("node_volume_floor must be in [0, 1], got {}", params.node_volume_floor));
        }
        if grid.n.iter().any(|&n| n == 0) {
            return Err("grid has no cells".into());
        }
        let eos = materials.iter().map(|m| eos::build(&m.eos, m)).collect::<Result<Vec<_>, _>>()?;
        Ok(HydroStage {
            params,
            eos,
            rho_ref: materials.iter().map(|m| m.density).collect(),
            nodes: Nodes::new(grid),
            q: Vec::new(),
            qdir: Default::default(),
            u_old: Default::default(),
            scratch: RemapScratch::default(),
            window: RemapWindow::default(),
            fallbacks: 0,
            timings: [0.0; 6],
            hook: None,
            floor_counts: FloorCounts::default(),
            lost: RemapStats::default(),
            carried: None,
        })
    }
    /// Rows (along y) of the whole grid when this stage's grid is a box of it (a rank of
    /// `parallel::block`): the remap then orders its sums as on the whole grid.
    pub fn set_whole_rows(&mut self, rows: usize) {
        self.window.whole_rows = rows;
    }
    /// Plug in a deviator update (strength); used when `particles.strength` is Some.
    pub fn with_deviator(mut self, hook: Box<dyn DeviatorUpdate>) -> Self {
        self.hook = Some(hook);
        self
    }
    /// Split/merge, sort and EOS: the state the preliminary step needs (also useful for
    /// outputs after a step).
    pub fn prepare(&mut self, grid: &Grid, parts: &mut Particles) -> StepInfo {
        let t0 = std::time::Instant::now();
        apply_walls(grid, parts);
        let mut st = match remap_scatter(grid, parts, &mut self.scratch.cell_start, &mut self.window) {
            FastRemap::Done(st) => st,
            FastRemap::Fallback => {
                self.fallbacks += 1;
                let st = remap(grid, parts, &mut self.scratch);
                self.scratch.release();
                st
            }
        };
        st.merges += absorb_slivers(grid, parts, &mut self.scratch, self.params.sliver_fraction);
        let t1 = std::time::Instant::now();
        let fc = eos_pass(parts, &self.eos, &self.rho_ref, &self.params.floors);
        self.timings[0] += (t1 - t0).as_secs_f64();
        self.timings[1] += t1.elapsed().as_secs_f64();
        self.floor_counts.add(&fc);
        self.lost.lost_mass += st.lost_mass;
        self.lost.lost_energy += st.lost_energy;
        self.lost.removed += st.removed;
        for a in 0..3 {
            self.lost.lost_momentum[a] += st.lost_momentum[a];
        }
        StepInfo { remap: st, floors: fc }
    }
    /// One hydro step of length dt (prepare, preliminary and main step). On a violation the
    /// particle state is partly advanced: the caller restores its copy.
    pub fn step(&mut self, grid: &Grid, parts: &mut Particles, dt: f64) -> Result<StepInfo, Violation> {
        let info = self.prepare(grid, parts);
        self.advance(grid, parts, dt).map(|()| info)
    }
    /// The preliminary and main step of `step` on particles already prepared (sorted by
    /// cell, `cell_start` valid, EOS evaluated): the domain decomposition
    /// (`parallel::slab`) runs it on a block with its ghost layers. With carried node
    /// velocities (`Stage::carry_node_velocities`, the quasi-static relaxation) the node
    /// momentum is M u of the last step instead of the particles' (the mass still comes
    /// from them), the kinematic masses are the fictitious ones of the relaxation
    /// (`NodeMomentum::stiffness_masses`), the new node velocities are kept for the next
    /// step, and the particle
    /// velocities are left alone: the nodes carry the kinetic energy, the particles
    /// receive only the stress work (`NodeMomentum`).
    pub fn advance(&mut self, grid: &Grid, parts: &mut Particles, dt: f64) -> Result<(), Violation> {
        let n = &mut self.nodes;
        if n.len() != grid.nodes() {
            *n = Nodes::new(grid);
        }
        self.q.resize(parts.len(), 0.0);
        let t0 = std::time::Instant::now();
        scatter_mass_momentum(grid, parts, &self.scratch.cell_start, n);
        let t1 = std::time::Instant::now();
        fold_periodic(grid, &mut n.v, |a, b| {
            both(&mut a.m, &mut b.m);
            both(&mut a.mk, &mut b.mk);
            for k in 0..3 {
                both(&mut a.p[k], &mut b.p[k]);
            }
        });
        if let Some(c) = self.carried.as_ref() {
            c.restore_momentum(n);
        }
        let dirq = self.params.q_directional;
        if dirq {
            node_densities(n, &mut self.qdir.0);
            self.qdir.1.resize(parts.len(), 0.0);
            for d in self.qdir.2.iter_mut() {
                d.resize(parts.len(), 0.0);
            }
        }
        wall_clip_momentum(grid, &mut n.v);
        node_velocities(grid, n, self.params.node_volume_floor);
        if let Some(c) = self.carried.as_mut() {
            let hook = if parts.strength.is_some() { self.hook.as_deref() } else { None };
            c.stiffness_masses(grid, parts, &self.scratch.cell_start, hook, dt, n);
        }
        let dir = if dirq {
            let (rn, qd, [d0, d1, d2]) = &mut self.qdir;
            Some(DirectionalQ { rho_n: rn, qd, dir: [d0, d1, d2] })
        } else {
            None
        };
        scatter_force_with(grid, parts, &self.scratch.cell_start, n, &mut self.q, self.params.q_lin, self.params.q_quad, self.params.q_limiter, self.params.q_exp, dir);
        fold_periodic(grid, &mut n.v, |a, b| {
            for k in 0..3 {
                both(&mut a.f[k], &mut b.f[k]);
            }
        });
        wall_clip_force(grid, n, dt);
        if let Some(c) = self.carried.as_mut() {
            c.record_forces(n);
        }
        let t2 = std::time::Instant::now();
        update_nodes(n, dt);
        let t3 = std::time::Instant::now();
        let hook = if parts.strength.is_some() { self.hook.as_deref() } else { None };
        let pic = self.params.pic_fraction;
        let qdir = if dirq { Some((&self.qdir.1[..], [&self.qdir.2[0][..], &self.qdir.2[1][..], &self.qdir.2[2][..]])) } else { None };
        let r = if let Some(c) = self.carried.as_mut() {
            c.keep_new_velocities(n);
            main_step_with(grid, parts, n, &self.q, qdir, None, dt, hook, None)
        } else if n.floored && self.params.floored_particle_power {
            for a in 0..3 {
                self.u_old[a].clear();
                self.u_old[a].extend_from_slice(&parts.u[a]);
            }
            flip_velocities(grid, parts, n, dt, pic);
            musl_floored_nodes(grid, parts, &self.scratch.cell_start, n);
            let u0 = [&self.u_old[0][..], &self.u_old[1][..], &self.u_old[2][..]];
            main_step_with(grid, parts, n, &self.q, qdir, Some(u0), dt, hook, None)
        } else if n.floored {
            flip_velocities(grid, parts, n, dt, pic);
            musl_floored_nodes(grid, parts, &self.scratch.cell_start, n);
            main_step_with(grid, parts, n, &self.q, qdir, None, dt, hook, None)
        } else {
            main_step_with(grid, parts, n, &self.q, qdir, None, dt, hook, Some(pic))
        };
        let t4 = std::time::Instant::now();
        self.timings[2] += (t1 - t0).as_secs_f64();
        self.timings[3] += (t2 - t1).as_secs_f64();
        self.timings[4] += (t3 - t2).as_secs_f64();
        self.timings[5] += (t4 - t3).as_secs_f64();
        match r {
            Some(v) => Err(v),
            None => Ok(()),
        }
    }
    /// Per-cell particle ranges after the last `prepare` (length cells + 1), e.g. for
    /// `hydro::nodes::classify`.
    pub fn cell_start(&self) -> &[u32] {
        &self.scratch.cell_start
    }
    /// CFL limit from the current state (EOS evaluated on the fly): (dt, particle). With
    /// strength (a deviator hook and `parts.strength`) the signal speed is the longitudinal
    /// elastic one, √(c² + 4G/(3ρ)) with G from `DeviatorUpdate::shear_modulus`.
    pub fn cfl_limit(&self, grid: &Grid, parts: &Particles) -> (f64, usize) {
        let len = parts.len();
        let dxm = grid.dx[0].min(grid.dx[1]).min(grid.dx[2]);
        let cfl = self.params.cfl;
        let hook = if parts.strength.is_some() { self.hook.as_deref() } else { None };
        (0..len.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut best = (f64::INFINITY, usize::MAX);
                for i in c * CHUNK..((c + 1) * CHUNK).min(len) {
                    let u2 = parts.u[0][i].powi(2) + parts.u[1][i].powi(2) + parts.u[2][i].powi(2);
                    let m = parts.material[i] as usize;
                    let ei = parts.e[i] - 0.5 * u2;
                    let mut cs = self.eos[m].eval(parts.rho[i], ei.max(self.eos[m].min_energy(parts.rho[i]))).c.max(parts.c[i]);
                    if let Some(hk) = hook {
                        let gm = hk.shear_modulus(parts.material[i], parts.rho[i], parts.p[i], parts.temperature[i]);
                        if gm > 0.0 {
                            cs = (cs * cs + 4.0 * gm / (3.0 * parts.rho[i])).sqrt();
                        }
                    }
                    let s = cs + u2.sqrt();
                    let dt = if s > 0.0 { cfl * dxm / s } else { f64::INFINITY };
                    if dt < best.0 {
                        best = (dt, i);
                    }
                }
                best
            })
            .reduce(|| (f64::INFINITY, usize::MAX), |a, b| if b.0 < a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a })
    }
    /// Memory held by the stage and the particles, per cell (bytes).
    pub fn bytes_per_cell(&self, grid: &Grid, parts: &Particles) -> f64 {
        let pc = |p: &Particles| p.mass.capacity() * 8 * 15 + p.body.capacity() * 2 * 2;
        let pb = pc(parts) + self.window.bytes();
        let sb = self.scratch_bytes() + self.q.capacity() * 8;
        (pb + sb + self.nodes.bytes()) as f64 / grid.cells() as f64
    }
    fn scratch_bytes(&self) -> usize {
        self.scratch.bytes()
    }
}

pub(crate) fn particle_state(parts: &Particles, i: usize) -> String {
    if i >= parts.len() {
        return String::new();
    }
    format!(
        "x = ({:.4e}, {:.4e}, {:.4e}) m, rho = {:.4e} kg/m3, e = {:.4e} J/kg, p = {:.4e} Pa, u = ({:.3e}, {:.3e}, {:.3e}) m/s, material {}",
        parts.x[0][i], parts.x[1][i], parts.x[2][i], parts.rho[i], parts.e[i], parts.p[i], parts.u[0][i], parts.u[1][i], parts.u[2][i], parts.material[i]
    )
}

impl Stage for HydroStage {
    fn name(&self) -> &'static str {
        "hydro"
    }
    /// The per-cell particle ranges of the last remap: the fast scatter remap of the next
    /// step starts from them (without them it falls back to the reference remap, whose
    /// sums differ at round-off).
    fn invalidate(&mut self) {
        self.scratch.cell_start.clear();
    }
    fn cache(&self) -> Vec<u32> {
        self.scratch.cell_start.clone()
    }
    fn set_cache(&mut self, cache: Vec<u32>) {
        self.scratch.cell_start = cache;
    }
    fn carry_node_velocities(&mut self, on: bool) -> bool {
        self.carried = on.then(NodeMomentum::default);
        true
    }
    fn carried_nodes(&mut self) -> Option<&mut NodeMomentum> {
        self.carried.as_mut()
    }
    fn reads(&self) -> &'static [FieldId] {
        &[FieldId::Position, FieldId::Size, FieldId::Mass, FieldId::Density, FieldId::Energy, FieldId::Velocity, FieldId::StressDeviator]
    }
    fn writes(&self) -> &'static [FieldId] {
        &[
            FieldId::Position,
            FieldId::Size,
            FieldId::Mass,
            FieldId::Density,
            FieldId::Energy,
            FieldId::Pressure,
            FieldId::SoundSpeed,
            FieldId::Velocity,
            FieldId::Temperature,
            FieldId::StressDeviator,
            FieldId::PlasticStrain,
        ]
    }
    fn dt_limit(&self, state: &State) -> Option<DtLimit> {
        let (dt, i) = self.cfl_limit(&state.grid, &state.particles);
        if !dt.is_finite() {
            return None;
        }
        let p = &state.particles;
        let cell = state.grid.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]);
        Some(DtLimit { dt, reason: "cfl".into(), cell })
    }
    fn run(&mut self, state: &mut State, dt: f64) -> Result<(), StageError> {
        let before = self.lost.lost_energy;
        let r = self.step(&state.grid, &mut state.particles, dt);
        state.boundary_energy_loss += self.lost.lost_energy - before;
        match r {
            Ok(_) => Ok(()),
            Err(v) => {
                let p = &state.particles;
                let cell = if v.particle < p.len() { state.grid.cell_of([p.x[0][v.particle], p.x[1][v.particle], p.x[2][v.particle]]) } else { None };
                Err(StageError::Violation { what: v.what, particle: v.particle, cell, time: state.time, state: particle_state(p, v.particle) })
            }
        }
    }
}
