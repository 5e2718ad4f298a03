//! Quasi-static relaxation between pulses by dynamic relaxation: the hydro (with strength)
//! and damage stages run without deposition while the velocities are damped,
//! du/dt = −u/τ_d, until the body is at rest in equilibrium with its temperature field.
//! The equilibrium is the thermoelastic(-plastic) state of that field: incompatible thermal
//! strains leave residual stress, free surfaces stay traction-free, yield acts during the
//! relaxation as in the dynamic phase (a yielding residual state is kept), and fractured
//! particles carry no tension. The damage kinetics (a rate in real time) is frozen: the
//! relaxation's pseudo-time transient is not a physical history (`Stage::set_pseudo_time`).
//! The kinetic energy taken by the damping leaves the system (it is returned for the
//! energy balance); the internal energy, and so the thermal strain, is untouched by it.
//! The artificial viscosity (compression q, and for solids the limited expansion
//! viscosity) acts as in the dynamic phase: zero at rest, it leaves the equilibrium
//! alone but adds damping and heats by its work (misaligned heated box of the README:
//! the cell temperatures spread by 7e-5 K after a 20 K heating, 5e-5 K with no
//! viscosity); it changes the path, and so where the stop rule ends while slow modes
//! are left (README, Known limitations: 8.55e-3 p0 before the limited Q_e 1.0, 1.14e-2
//! with it).
//!
//! Nodal dynamic relaxation: the momentum lives on the grid nodes, as in a finite-element
//! dynamic relaxation with the lumped (kinematic) node masses as the fictitious masses
//! (Underwood 1983). The hydro carries its node velocities from step to step
//! (`Stage::carry_node_velocities`): u_n^{n+1} = u_n^n + Δt F_n/M'_n, then the damping acts
//! on u_n. The particles are moved and strained by the node velocities as in the dynamic
//! step but carry no velocity themselves (their kinetic energy goes to the nodes after the
//! first step). Rebuilding the node velocities from the particles every step, as the
//! dynamic step does, loses the node-velocity patterns that interpolate to zero at every
//! particle centre; with off-centre particles (bodies whose faces are not on cell faces)
//! those patterns still strain the particles, by Δt² F/M per step, so part of the body
//! crept to equilibrium at first order while the kinetic energy said "at rest" (measured:
//! a uniformly heated free box with misaligned faces stopped at 6.6e-3 of its initial
//! pressure). A stage without nodes (the slab-decomposed hydro under MPI) keeps that
//! particle form: the particle velocities are damped.
//!
//! Damping: a mode of angular frequency ω under du/dt = F/m − u/τ_d is critically damped
//! at τ_d = 1/(2ω); then it and every faster mode decay as e^{−t/(2τ_d)} or faster. The
//! default τ_d is that of the slowest extensional mode, the free–free bar mode of the
//! largest body extent L at the longitudinal elastic speed c_L = √((K + 4G/3)/ρ):
//! T_0 = 2L/c_L, τ_d = T_0/(4π) (see Underwood 1983, "Dynamic relaxation", in
//! Computational Methods for Transient Analysis, for the critical-damping choice). Modes
//! slower than T_0 (bending of a slender body) are overdamped and converge more slowly.
//! In the nodal form the damping adapts (Underwood 1983): τ_d = 1/(2ω) with ω² the
//! Rayleigh quotient of the node velocity field (`NodeMomentum::rayleigh_omega2`), which
//! late in a relaxation is the frequency of the slowest mode left; τ_d stays between the
//! default and [`ADAPTIVE_DAMPING_CAP`] times it. The node masses are fictitious, scaled
//! to the stiffness (`NodeMomentum::stiffness_masses`), so that no node is a slow mode
//! of its own.
//!
//! Equilibrium criterion: once the pseudo-time passed τ_d, the kinetic energy below
//! `tolerance` × its peak during this relaxation (KE ∝ amplitude², so the default 1e-8
//! leaves 1e-4 of the out-of-balance displacement), or its peak below 1e-15 of Σ m|e|
//! (nothing to relax, round-off); and, in the nodal form, the out-of-balance force
//! ‖F‖ = (Σ_n |F_n|²)^½ (wall-clipped components left out) below √`tolerance` × its peak
//! (the force is linear in the displacement error). Or the step cap, reported as not
//! converged.
//!
//! Noise floor (nodal form): the scheme's own noise — the split/merge remap of particles
//! that straddle cells, the viscosity — keeps a floor of out-of-balance motion. A smooth
//! thermal load (the relaxation before a dynamic pulse that follows a deposition-only
//! one) has a small peak kinetic energy, and the floor can sit above `tolerance` × that
//! peak: on the default scene at 1.6 mm the kinetic energy stayed at 1.2e-8 of its peak
//! and the residual stress estimate (below) at 1.9–2.4 kPa from step 2,000 to step
//! 19,672. So the relaxation also ends, reported as `stalled`, when the residual energy
//! estimate has stopped falling: from the first step it is under [`STALL_GUARD`] of its
//! peak in this relaxation (a stress error under 1 % of its peak), in windows of
//! [`STALL_WINDOW`] damping times, once the lowest estimate of a window is above
//! [`STALL_FACTOR`] times the lowest of the window before (a critically damped mode
//! loses all but e^(−20) of its energy in a window: a relaxation that still converges
//! falls far more than 4×). That case now ends after 641 steps (2.3 s against 61 s),
//! residual estimate 4.8 kPa.
//!
//! Residual error (nodal form, reported; a stop criterion only as the noise floor): with ω² the last
//! Rayleigh quotient (`slowest_omega_rad_s`, unbounded by the damping range), the energy
//! still to be released is estimated as the node kinetic energy plus ½ Σ |F|²/M' / ω²
//! (the strain energy of the out-of-balance force were it all in a mode of frequency ω;
//! in the M'-normalised modes it is ½ Σ (φ·F)²/ω_i², so this bounds it from below once ω
//! is the lowest frequency present), and the stress error as √(2 E M̄ / V), M̄ the
//! volume-mean P-wave modulus. It does not see stress that the node forces hardly feel:
//! on the misaligned heated box (README, Known limitations) it gives 153 Pa against a
//! measured 2.3 kPa rms von Mises residual, the remainder in hourglass modes of the node
//! planes outside faces that are not on cell faces (u_x ∝ (−1)^(i+j) on the plane; 51 %
//! of the node kinetic energy at the end on one such plane), resisted only by the edge
//! particles that are off-centre in two directions, > 100× slower than the fundamental.
//!
//! Energy: in the nodal form the particles' total energy Σ m e changes by the stress work
//! only, and the nodes' kinetic energy Σ ½ M' u² by the kinetic power Σ F·ū, which cancel
//! within a step; the damped energy reported is the decrease of Σ m e over the relaxation
//! (less what left through the boundary): the damping's sum plus the node kinetic energy
//! left at the end and the changes of M' as the particles move (`damping_work_J` is the
//! damping's sum alone).
//!
//! Sums and ranks: every sum of the loop (forces, kinetic energies, the Rayleigh
//! quotient's terms, the energies) is exact ([`ExactSum`]), so it does not depend on the
//! order of its terms: the adaptive damping amplifies round-off (added in another order,
//! the final stresses of the misaligned test body moved by 1e-7 of their largest
//! magnitude). On a distributed state ([`relax_distributed`], `parallel::dist`) each rank
//! relaxes its box: its hydro carries the velocities of its box's nodes, the ghost nodes'
//! taken from their owners after every step (`Distributed::exchange_nodes`), the sums
//! run over its own nodes and particles and are added over the ranks, and a step
//! rejected on any rank is retried on every rank; the result is the one-rank relaxation
//! bit for bit (test below, on x and x–y cuts and with a retry).

use super::stage::{Stage, StageError, State};
use crate::grid::Grid;
use crate::hydro::{self, DeviatorUpdate, Nodes, SyncPtr, CHUNK};
use crate::parallel::dist::{Distributed, Spread};
use crate::particles::Particles;
use rayon::prelude::*;
use std::ops::Range;
use std::time::Instant;

/// Parameters of a relaxation (`[numerics] quasi_static`, `damping_time`,
/// `quasi_static_tolerance`, `quasi_static_max_steps`).
#[derive(Clone, Debug)]
pub struct QuasiStatic {
    /// Velocity damping time τ_d (s).
    pub damping_time: f64,
    /// Stop when the kinetic energy is below this fraction of its peak (and the
    /// out-of-balance force below its square root times its peak).
    pub tolerance: f64,
    /// Step cap; reaching it ends the relaxation unconverged.
    pub max_steps: usize,
    /// Retries of a rejected step, each halving dt.
    pub max_retries: usize,
}

/// What one relaxation did (verdict.json `pulses[].relaxation`).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
#[allow(non_snake_case)]
pub struct Relaxation {
    /// Explicit steps taken.
    pub steps: usize,
    /// Pseudo-time relaxed (s); the simulated clock does not advance.
    pub pseudo_time_s: f64,
    /// Damping time the relaxation started with (s).
    pub damping_time_s: f64,
    /// Damping time at the end (s): in the nodal form the adaptive damping sets it from
    /// the Rayleigh quotient of the velocity field, between `damping_time_s` and
    /// [`ADAPTIVE_DAMPING_CAP`] times it.
    #[serde(default)]
    pub final_damping_time_s: f64,
    /// Kinetic energy removed by the relaxation (J; see the module doc, "Energy").
    pub damped_energy_J: f64,
    /// Kinetic energy the damping removed step by step (J); in the nodal form
    /// `damped_energy_J` also holds the node kinetic energy left at the end and the
    /// changes of the node masses.
    #[serde(default)]
    pub damping_work_J: f64,
    /// Kinetic energy at the end over its peak.
    pub final_ke_ratio: f64,
    /// Out-of-balance node force at the end over its peak (nodal form; 0 otherwise).
    #[serde(default)]
    pub final_force_ratio: f64,
    /// True if the node velocities were carried (nodal dynamic relaxation).
    #[serde(default)]
    pub nodal: bool,
    /// Lowest angular frequency the velocity field showed at the end (rad/s): the
    /// Rayleigh quotient, not bounded by the damping range (nodal form; 0 otherwise).
    #[serde(default)]
    pub slowest_omega_rad_s: f64,
    /// Estimate of the mechanical energy still to be released (J): the node kinetic
    /// energy plus ½ Σ |F|²/M' / ω², the strain energy of the out-of-balance force if it
    /// all sat in the slowest mode seen (see the module doc, "Residual error": a lower
    /// estimate, blind to the near-null hourglass modes).
    #[serde(default)]
    pub residual_energy_J: f64,
    /// Root-mean-square stress error estimate (Pa), √(2 E_res M̄ / V) with M̄ the
    /// volume-mean P-wave modulus ρ c_L² and V the body volume (of `residual_energy_J`,
    /// so also a lower estimate).
    #[serde(default)]
    pub residual_stress_Pa: f64,
    /// False if the step cap ended it.
    pub converged: bool,
    /// True if the noise-floor rule ended it (module doc, "Noise floor"): converged as far
    /// as the scheme's noise allows, not to `tolerance`.
    #[serde(default)]
    pub stalled: bool,
    /// Wall-clock time (s).
    pub wall_s: f64,
}

/// Noise-floor rule (module doc): the window, in damping times (τ at the window's start).
pub const STALL_WINDOW: f64 = 20.0;
/// Noise-floor rule: the lowest residual energy estimate of a window must fall below
/// this fraction of the lowest of the window before, or the relaxation has stalled.
pub const STALL_FACTOR: f64 = 0.25;
/// Noise-floor rule: it applies only once the residual energy estimate is below this
/// fraction of its peak in the relaxation (a stress error of √ of it, 1 %, of its peak).
pub const STALL_GUARD: f64 = 1e-4;

/// Largest adaptive damping time over the default one: the adaptive damping follows
/// modes down to 1/100 of the fundamental frequency (slower ones stay overdamped).
pub const ADAPTIVE_DAMPING_CAP: f64 = 100.0;

/// Fundamental period T_0 = 2L/c_L (s) of a body of largest extent `extent` (m) and
/// longitudinal elastic speed `c_l` (m/s); the default damping time is T_0/(4π).
pub fn default_damping_time(extent: f64, c_l: f64) -> f64 {
    2.0 * extent / c_l / (4.0 * std::f64::consts::PI)
}

/// The node velocities of the nodal dynamic relaxation, carried from one hydro step to
/// the next (`Stage::carry_node_velocities`), and what the driver needs of the last step.
#[derive(Clone, Debug, Default)]
pub struct NodeMomentum {
    /// u^{n+1} of the last step per node (m/s); empty before the first step, which starts
    /// from the particles' momentum.
    pub u: Vec<[f64; 3]>,
    /// Kinematic mass M' of the last step per node (kg; `hydro::node_velocities`).
    pub mass: Vec<f64>,
    /// Σ |F|² of the last step over the nodes with mass, wall-clipped components left
    /// out (N²). The sums are exact ([`ExactSum`]).
    pub force2: ExactSum,
    /// Σ |F|²/M' of the last step over the same components (N²/kg = W/s).
    pub force2_mass: ExactSum,
    /// Σ_p V_p ρ_p c_L,p² (J) and Σ_p V_p (m³) of the last step: the volume-mean P-wave
    /// modulus of the residual-stress estimate.
    pub modulus_volume: [ExactSum; 2],
    /// Σ_n u_n·(F_n − F_n^prev) over the carried velocities u and the forces of this
    /// and the last step (W; 0 on the first step): −Δt times the Rayleigh quotient's
    /// numerator u·K u of the velocity field (`rayleigh_omega2`).
    pub work_change: ExactSum,
    /// Σ_n M'_n |u_n|² of the carried velocities with the last step's masses (kg m²/s²).
    pub mu2: ExactSum,
    /// Stiffness row-sum bound per node (N/m; scratch of `stiffness_masses`).
    k: Vec<f64>,
    /// The last step's node forces (N).
    f_prev: Vec<[f64; 3]>,
    /// On a rank of a distributed state (`count_own`): the cells and nodes of its box
    /// that its sums count; None: every node and particle.
    own: Option<Counted>,
}

/// The part of a rank's box the sums of [`NodeMomentum`] count.
#[derive(Clone, Debug)]
struct Counted {
    /// Own cells, in the box grid's indices.
    cells: [Range<usize>; 3],
    /// Per node of the box grid: whether it is own.
    nodes: Vec<bool>,
}

impl NodeMomentum {
    /// Count only the own part of a rank's box grid `g` in the sums (`force2`,
    /// `force2_mass`, `modulus_volume`, `work_change`, `mu2`, `kinetic`, `damp`): the
    /// particles of the own cells `cells` (box grid indices) and the own nodes. A node
    /// belongs to the rank whose own cell range [lo, hi) holds its index along every
    /// axis, the top node plane of the whole grid to the last box (its `hi` is the box
    /// grid's top), so every node of the whole grid is own on exactly one rank.
    pub fn count_own(&mut self, g: &Grid, cells: [Range<usize>; 3]) {
        let own_node = |a: usize, i: usize| cells[a].contains(&i) || (i == cells[a].end && cells[a].end == g.n[a]);
        let mut nodes = Vec::with_capacity(g.nodes());
        for k in 0..=g.n[2] {
            for j in 0..=g.n[1] {
                for i in 0..=g.n[0] {
                    nodes.push(own_node(0, i) && own_node(1, j) && own_node(2, k));
                }
            }
        }
        self.own = Some(Counted { cells, nodes });
    }
    /// Whether node `j` is counted in the sums.
    #[inline]
    fn counts(&self, j: usize) -> bool {
        self.own.as_ref().is_none_or(|o| o.nodes[j])
    }
    /// After the mass and momentum scatter (periodic copies folded): the node momentum
    /// becomes M u of the carried velocities (nodes that had no mass start at rest).
    pub fn restore_momentum(&self, n: &mut Nodes) {
        if self.u.len() != n.v.len() {
            return;
        }
        n.v.par_chunks_mut(CHUNK).zip(self.u.par_chunks(CHUNK)).for_each(|(v, u)| {
            for (nd, u) in v.iter_mut().zip(u) {
                nd.p = [nd.m * u[0], nd.m * u[1], nd.m * u[2]];
            }
        });
    }
    /// After `hydro::node_velocities`: the fictitious node masses of the dynamic
    /// relaxation, M'_n = max(M_n, (Δt²/4) k_n) with k_n = Σ_p V_p ρ_p c_L,p² |∇S_np|₁
    /// Σ_m |∇S_mp|₁, a Gershgorin bound of the row sum Σ |K_nm| of the stiffness (P-wave
    /// modulus ρ c_L² = ρ c² + 4G/3): Underwood's mass scaling (Underwood 1983, "Dynamic
    /// relaxation", Computational Methods for Transient Analysis, ch. 5: m_ii ≥ (h²/4) Σ_j
    /// |k_ij| keeps the central-difference step h stable), bounded below by the lumped
    /// mass, which the dynamic step uses at this Δt. It replaces the volume floor of the
    /// dynamic step (`hydro::node_volume_floor`), whose mass at a node touched only by a
    /// small off-centre particle is far above that particle's stiffness: such a node is a
    /// slow, overdamped mode (measured: the corner cells of a misaligned heated box kept
    /// 3e-2 of the initial pressure as von Mises stress).
    pub fn stiffness_masses(&mut self, g: &Grid, parts: &Particles, cell_start: &[u32], hook: Option<&dyn DeviatorUpdate>, dt: f64, n: &mut Nodes) {
        self.k.clear();
        self.k.resize(n.v.len(), 0.0);
        let off = hydro::corner_offsets(g);
        let inv = [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]];
        let kp = SyncPtr(self.k.as_mut_ptr());
        let moduli = |i: usize| {
            let rho = parts.rho[i];
            let gm = hook.map_or(0.0, |h| h.shear_modulus(parts.material[i], rho, parts.p[i], parts.temperature[i]));
            rho * parts.c[i] * parts.c[i] + 4.0 / 3.0 * gm.max(0.0)
        };
        self.modulus_volume = match &self.own {
            None => (0..parts.len().div_ceil(CHUNK))
                .into_par_iter()
                .map(|c| {
                    let mut a = [ExactSum::default(), ExactSum::default()];
                    for i in c * CHUNK..((c + 1) * CHUNK).min(parts.len()) {
                        let v = parts.volume(i);
                        a[0].add(v * moduli(i));
                        a[1].add(v);
                    }
                    a
                })
                .reduce(Default::default, merged),
            Some(o) => {
                // the particles of the own cells, row by row (the store is sorted by cell)
                let mut a = [ExactSum::default(), ExactSum::default()];
                for k in o.cells[2].clone() {
                    for j in o.cells[1].clone() {
                        let c = g.idx(o.cells[0].start, j, k);
                        for i in cell_start[c] as usize..cell_start[c + o.cells[0].len()] as usize {
                            let v = parts.volume(i);
                            a[0].add(v * moduli(i));
                            a[1].add(v);
                        }
                    }
                }
                a
            }
        };
        hydro::for_each_layer_coloured(g, cell_start, |r| {
            for i in r {
                let st = hydro::stencil_inv(g, &inv, [parts.x[0][i], parts.x[1][i], parts.x[2][i]]);
                let modulus = moduli(i);
                let g1: [f64; 8] = std::array::from_fn(|k| st.gs[k][0].abs() + st.gs[k][1].abs() + st.gs[k][2].abs());
                let w = parts.volume(i) * modulus * g1.iter().sum::<f64>();
                for k in 0..8 {
                    // SAFETY: layer colouring makes node planes disjoint between threads.
                    unsafe {
                        let j = st.base + off[k];
                        kp.set(j, kp.get(j) + w * g1[k]);
                    }
                }
            }
        });
        for (nd, &k) in n.v.iter_mut().zip(&self.k) {
            nd.mk = k;
        }
        hydro::fold_periodic(g, &mut n.v, |a, b| hydro::both(&mut a.mk, &mut b.mk));
        let q = 0.25 * dt * dt;
        // the first step takes the particles' momentum: u = P/M' (the kinetic energy
        // P²/2M' is at most the particles')
        let first = self.u.len() != n.v.len();
        n.v.par_chunks_mut(CHUNK).for_each(|v| {
            for nd in v {
                nd.mk = nd.m.max(q * nd.mk);
                if first && nd.m > 0.0 {
                    nd.ub = [nd.p[0] / nd.mk, nd.p[1] / nd.mk, nd.p[2] / nd.mk];
                }
            }
        });
    }
    /// After the forces are final (`hydro::wall_clip_force`): keep the kinematic masses
    /// and the squared out-of-balance force.
    pub fn record_forces(&mut self, n: &Nodes) {
        let [mut wc, mut mu2] = [ExactSum::default(), ExactSum::default()];
        if self.u.len() == n.v.len() && self.f_prev.len() == n.v.len() {
            [wc, mu2] = n
                .v
                .par_chunks(CHUNK)
                .zip(n.clip.par_chunks(CHUNK))
                .zip(self.u.par_chunks(CHUNK).zip(self.f_prev.par_chunks(CHUNK)).zip(self.mass.par_chunks(CHUNK)))
                .enumerate()
                .map(|(q, ((v, c), ((u, fp), m)))| {
                    let mut s = [ExactSum::default(), ExactSum::default()];
                    for i in (0..v.len()).filter(|&i| self.counts(q * CHUNK + i)) {
                        for a in 0..3 {
                            if v[i].m > 0.0 && c[i] & (1u8 << a) == 0 {
                                s[0].add(u[i][a] * (v[i].f[a] - fp[i][a]));
                            }
                            s[1].add(m[i] * u[i][a] * u[i][a]);
                        }
                    }
                    s
                })
                .reduce(Default::default, merged);
        }
        self.work_change = wc;
        self.mu2 = mu2;
        self.f_prev.resize(n.v.len(), [0.0; 3]);
        self.f_prev.par_chunks_mut(CHUNK).zip(n.v.par_chunks(CHUNK)).for_each(|(f, v)| {
            for (f, nd) in f.iter_mut().zip(v) {
                *f = if nd.m > 0.0 { nd.f } else { [0.0; 3] };
            }
        });
        self.mass.resize(n.v.len(), 0.0);
        self.mass.par_chunks_mut(CHUNK).zip(n.v.par_chunks(CHUNK)).for_each(|(m, v)| {
            for (m, nd) in m.iter_mut().zip(v) {
                *m = if nd.m > 0.0 { nd.mk } else { 0.0 };
            }
        });
        [self.force2, self.force2_mass] = n
            .v
            .par_chunks(CHUNK)
            .zip(n.clip.par_chunks(CHUNK))
            .enumerate()
            .map(|(q, (v, c))| {
                let mut s = [ExactSum::default(), ExactSum::default()];
                for (i, (nd, &c)) in v.iter().zip(c).enumerate() {
                    if nd.m > 0.0 && self.counts(q * CHUNK + i) {
                        for a in 0..3 {
                            if c & (1u8 << a) == 0 {
                                s[0].add(nd.f[a] * nd.f[a]);
                                s[1].add(nd.f[a] * nd.f[a] / nd.mk);
                            }
                        }
                    }
                }
                s
            })
            .reduce(Default::default, merged);
    }
    /// After `hydro::update_nodes`: keep u^{n+1} for the next step, and zero the kinetic
    /// power a·ū the main step would give the particles (the nodes carry the kinetic
    /// energy; the particles receive only the stress work).
    pub fn keep_new_velocities(&mut self, n: &mut Nodes) {
        self.u.resize(n.v.len(), [0.0; 3]);
        self.u.par_chunks_mut(CHUNK).zip(n.v.par_chunks_mut(CHUNK)).for_each(|(u, v)| {
            for (u, nd) in u.iter_mut().zip(v) {
                *u = nd.p;
                nd.m = 0.0;
            }
        });
    }
    /// The Rayleigh quotient ω² = u·K u / u·M' u (1/s²) of the carried velocity field,
    /// with K u = −(F − F^prev)/Δt from the forces of this step and the last (`dt` the
    /// last step's); None when it is not positive (first step, no motion, round-off).
    /// Late in a relaxation the velocity is dominated by the slowest modes, so this is
    /// Underwood's estimate of the lowest frequency for the adaptive damping (Underwood
    /// 1983, §5; he forms u·K u with the diagonal of K, here the full K acts).
    pub fn rayleigh_omega2(&self, dt: f64) -> Option<f64> {
        rayleigh_omega2(self.work_change.value(), self.mu2.value(), dt)
    }
    /// Σ ½ M' |u|² (J).
    pub fn kinetic(&self) -> ExactSum {
        self.u
            .par_chunks(CHUNK)
            .zip(self.mass.par_chunks(CHUNK))
            .enumerate()
            .map(|(q, (u, m))| {
                let mut s = ExactSum::default();
                for (_, (u, m)) in u.iter().zip(m).enumerate().filter(|&(i, _)| self.counts(q * CHUNK + i)) {
                    s.add(0.5 * m * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]));
                }
                s
            })
            .reduce(ExactSum::default, |mut a, b| {
                a.merge(&b);
                a
            })
    }
    /// u ← u f (the kinetic energy falls by the factor f²).
    pub fn damp(&mut self, f: f64) {
        self.u.par_iter_mut().for_each(|u| {
            for x in u.iter_mut() {
                *x *= f;
            }
        });
    }
}

/// Pairs of exact sums added.
fn merged(mut a: [ExactSum; 2], b: [ExactSum; 2]) -> [ExactSum; 2] {
    a[0].merge(&b[0]);
    a[1].merge(&b[1]);
    a
}

/// [`NodeMomentum::rayleigh_omega2`] of the sums `work_change` and `mu2` (over the ranks).
fn rayleigh_omega2(work_change: f64, mu2: f64, dt: f64) -> Option<f64> {
    let w2 = -work_change / (dt * mu2);
    (mu2 > 0.0 && w2 > 0.0 && w2.is_finite()).then_some(w2)
}

/// Digits of [`ExactSum`]: 32-bit digits from 2^−1074 (the smallest subnormal) up past
/// the largest f64 with the digits a 53-bit mantissa shifted by up to 31 bits spans.
const EXACT_DIGITS: usize = 66;

/// An exact sum of f64 values (a fixed-point superaccumulator): every term is added as the
/// integer it is in units of 2^−1074, in 32-bit digits kept in i64 (carries deferred, so up
/// to 2^31 terms), so the sum is the same integer whatever the order and grouping of the
/// terms: over the chunks of a parallel pass, and over the ranks of a distributed state
/// (`Distributed::sum_exact`). The relaxation's sums feed its adaptive damping, whose path
/// is sensitive to round-off (a change of summation order moved the final stresses of
/// the test below by 1e-7 of their largest magnitude): with exact sums a distributed
/// relaxation gives the one-rank bits. `value` rounds the sum to an f64 (deterministic,
/// within an ulp).
#[derive(Clone, Debug, PartialEq)]
pub struct ExactSum {
    d: [i64; EXACT_DIGITS],
    /// A NaN or infinite term (the sum is then NaN).
    bad: bool,
}

impl Default for ExactSum {
    fn default() -> Self {
        ExactSum { d: [0; EXACT_DIGITS], bad: false }
    }
}

impl ExactSum {
    /// Add `x` exactly.
    #[inline]
    pub fn add(&mut self, x: f64) {
        if x == 0.0 {
            return;
        }
        if !x.is_finite() {
            self.bad = true;
            return;
        }
        let b = x.to_bits();
        let e = ((b >> 52) & 0x7ff) as usize;
        let frac = b & ((1u64 << 52) - 1);
        // |x| = m 2^(s − 1074), s = max(e, 1) − 1
        let (m, s) = if e == 0 { (frac, 0) } else { (frac | (1u64 << 52), e - 1) };
        let (k, r) = (s / 32, s % 32);
        let v = u128::from(m) << r;
        let part = |q: u32| ((v >> q) & 0xffff_ffff) as i64;
        if x > 0.0 {
            self.d[k] += part(0);
            self.d[k + 1] += part(32);
            self.d[k + 2] += part(64);
        } else {
            self.d[k] -= part(0);
            self.d[k + 1] -= part(32);
            self.d[k + 2] -= part(64);
        }
    }
    /// Add another sum exactly.
    pub fn merge(&mut self, o: &ExactSum) {
        for (a, b) in self.d.iter_mut().zip(&o.d) {
            *a += b;
        }
        self.bad |= o.bad;
    }
    /// The digits with the carries propagated: each in [0, 2^32) but the top one, which
    /// holds the sign.
    fn normalised(&self) -> [i64; EXACT_DIGITS] {
        let mut d = self.d;
        for k in 0..EXACT_DIGITS - 1 {
            let carry = d[k] >> 32;
            d[k] -= carry << 32;
            d[k + 1] += carry;
        }
        d
    }
    /// The sum rounded to an f64: the top 96 bits of its magnitude, rounded once more.
    pub fn value(&self) -> f64 {
        if self.bad {
            return f64::NAN;
        }
        let mut d = self.normalised();
        let negative = d[EXACT_DIGITS - 1] < 0;
        if negative {
            // two's complement of the digit string
            let mut carry = 1i64;
            for x in d.iter_mut() {
                let v = (!*x & 0xffff_ffff) + carry;
                *x = v & 0xffff_ffff;
                carry = v >> 32;
            }
        }
        let Some(h) = (0..EXACT_DIGITS).rev().find(|&k| d[k] != 0) else { return 0.0 };
        let lo = h.saturating_sub(2);
        let mut top = 0u128;
        for k in (lo..=h).rev() {
            top = (top << 32) | d[k] as u128;
        }
        // top × 2^(32 lo − 1074), scaled in two exact steps (no intermediate under- or
        // overflow of the factors)
        let e = 32 * lo as i32 - 1074;
        let v = top as f64 * 2f64.powi(e / 2) * 2f64.powi(e - e / 2);
        if negative {
            -v
        } else {
            v
        }
    }
    /// The digits as bytes (for a reduction over the ranks).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b: Vec<u8> = self.d.iter().flat_map(|x| x.to_le_bytes()).collect();
        b.push(u8::from(self.bad));
        b
    }
    /// A sum from `to_bytes` (None when the length does not fit).
    pub fn from_bytes(b: &[u8]) -> Option<ExactSum> {
        if b.len() != 8 * EXACT_DIGITS + 1 {
            return None;
        }
        let mut s = ExactSum::default();
        for (x, c) in s.d.iter_mut().zip(b.chunks_exact(8)) {
            *x = i64::from_le_bytes(c.try_into().ok()?);
        }
        s.bad = b[8 * EXACT_DIGITS] != 0;
        Some(s)
    }
}

/// Damp the velocities over `dt` by u ← u e^{−dt/τ}, taking the removed kinetic energy
/// out of the specific total energy `e` (so the internal energy is unchanged). Returns the
/// energy removed (J), summed in particle order.
pub fn damp(p: &mut Particles, dt: f64, tau: f64) -> f64 {
    damp_counted(p, dt, tau, &|_| true).value()
}

/// [`damp`], the energy removed summed over the particles `counted` (own) only.
fn damp_counted(p: &mut Particles, dt: f64, tau: f64, counted: &dyn Fn(usize) -> bool) -> ExactSum {
    let f = (-dt / tau).exp();
    let loss = 1.0 - f * f;
    let mut removed = ExactSum::default();
    for i in 0..p.len() {
        let u2 = p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2);
        for a in 0..3 {
            p.u[a][i] *= f;
        }
        let de = 0.5 * u2 * loss;
        p.e[i] -= de;
        if counted(i) {
            removed.add(p.mass[i] * de);
        }
    }
    removed
}

/// Bring the particles to rest, their kinetic energy taken out of `e` (the internal
/// energy is unchanged): the nodes carry it from the first nodal step on.
fn stop_particles(p: &mut Particles) {
    for i in 0..p.len() {
        let u2 = p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2);
        p.e[i] -= 0.5 * u2;
        for a in 0..3 {
            p.u[a][i] = 0.0;
        }
    }
}

/// Σ over the particles `counted` of `term(i)`, exact.
fn particle_sum(p: &Particles, counted: &dyn Fn(usize) -> bool, term: impl Fn(usize) -> f64) -> ExactSum {
    let mut s = ExactSum::default();
    for i in (0..p.len()).filter(|&i| counted(i)) {
        s.add(term(i));
    }
    s
}

/// Σ ½ m u² (J) over the particles `counted`.
fn kinetic(p: &Particles, counted: &dyn Fn(usize) -> bool) -> ExactSum {
    particle_sum(p, counted, |i| 0.5 * p.mass[i] * (p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2)))
}

/// Σ m e (J) over the particles `counted`.
fn total_energy(p: &Particles, counted: &dyn Fn(usize) -> bool) -> ExactSum {
    particle_sum(p, counted, |i| p.mass[i] * p.e[i])
}

/// Σ m |e| (J) over the particles `counted`.
fn energy_scale(p: &Particles, counted: &dyn Fn(usize) -> bool) -> ExactSum {
    particle_sum(p, counted, |i| p.mass[i] * p.e[i].abs())
}

/// What the relaxation loop steps: the whole state with its stages ([`relax`]), or a
/// rank's part of a distributed state ([`relax_distributed`]). Every sum the loop forms is
/// the counted (own) part of the rank, then [`Relaxed::sum`] over the ranks.
trait Relaxed {
    /// The smallest dt limit of the stages (over the ranks; +∞ without one).
    fn dt_limit(&self, st: &State) -> f64;
    /// One step of every stage. A violation on any rank is one on every rank; an
    /// accepted step leaves the ghost particles and ghost node velocities refreshed.
    fn step(&mut self, st: &mut State, dt: f64) -> Result<(), StageError>;
    /// Keep a copy of the store and the carried node velocities before a step.
    fn save(&mut self, st: &State);
    /// Put the copy back after a rejected step; the stages forget the particle order.
    fn restore(&mut self, st: &mut State);
    /// The carried node velocities (nodal dynamic relaxation).
    fn carried(&mut self) -> Option<&mut NodeMomentum>;
    /// Whether particle `i` of the store is counted in the sums (own).
    fn counted(&self, i: usize) -> bool;
    /// Sums of the ranks' parts, exact (so in any order the one-rank sums), as f64.
    fn sum<const N: usize>(&self, v: [ExactSum; N]) -> [f64; N];
}

/// The whole state on one rank (or replicated) with its stages.
struct Replicated<'a, 'b> {
    stages: &'a mut [&'b mut dyn Stage],
    backup: Particles,
    node_backup: NodeMomentum,
}

impl Relaxed for Replicated<'_, '_> {
    fn dt_limit(&self, st: &State) -> f64 {
        self.stages.iter().filter_map(|s| s.dt_limit(st)).map(|l| l.dt).fold(f64::INFINITY, f64::min)
    }
    fn step(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        self.stages.iter_mut().try_for_each(|s| s.run(st, dt))
    }
    fn save(&mut self, st: &State) {
        self.backup.clone_from(&st.particles);
        if let Some(c) = carried(self.stages) {
            self.node_backup.clone_from(c);
        }
    }
    fn restore(&mut self, st: &mut State) {
        st.particles.clone_from(&self.backup);
        if let Some(c) = carried(self.stages) {
            c.clone_from(&self.node_backup);
        }
        for s in self.stages.iter_mut() {
            s.invalidate();
        }
    }
    fn carried(&mut self) -> Option<&mut NodeMomentum> {
        carried(self.stages)
    }
    fn counted(&self, _i: usize) -> bool {
        true
    }
    fn sum<const N: usize>(&self, v: [ExactSum; N]) -> [f64; N] {
        v.map(|s| s.value())
    }
}

/// A rank's part of a distributed state: its hydro (`Distributed::relax_step`) and the
/// other stages, which act per particle on its store.
struct OnRanks<'a, 'b> {
    ds: &'a mut Distributed,
    others: &'a mut [&'b mut dyn Stage],
    backup: Particles,
    node_backup: NodeMomentum,
}

impl Relaxed for OnRanks<'_, '_> {
    fn dt_limit(&self, st: &State) -> f64 {
        // the hydro's limit is global; the others' over the rank's store, folded over the ranks
        let others = self.others.iter().filter_map(|s| s.dt_limit(st)).map(|l| l.dt).fold(f64::INFINITY, f64::min);
        self.ds.dt_limit(st).map_or(f64::INFINITY, |l| l.dt).min(self.ds.min(others))
    }
    fn step(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        self.ds.relax_step(st, self.others, dt)
    }
    fn save(&mut self, st: &State) {
        self.backup.clone_from(&st.particles);
        if let Some(c) = self.ds.carried_nodes() {
            self.node_backup.clone_from(c);
        }
    }
    fn restore(&mut self, st: &mut State) {
        // the store of the last exchange back: its own particles are those the rank had
        // then; the rank's hydro forgets its remap ranges, as one rank's does
        st.particles.clone_from(&self.backup);
        if let Some(c) = self.ds.carried_nodes() {
            c.clone_from(&self.node_backup);
        }
        self.ds.invalidate();
        for s in self.others.iter_mut() {
            s.invalidate();
        }
    }
    fn carried(&mut self) -> Option<&mut NodeMomentum> {
        self.ds.carried_nodes()
    }
    fn counted(&self, i: usize) -> bool {
        self.ds.is_own(i)
    }
    fn sum<const N: usize>(&self, mut v: [ExactSum; N]) -> [f64; N] {
        self.ds.sum_exact(&mut v);
        v.map(|s| s.value())
    }
}

/// Relax `st` to equilibrium with `stages` (hydro with strength, then damage) under the
/// velocity damping of `q`; dt is the smallest stage limit, a rejected step is retried
/// with half the dt. `st.time` and `st.step` are left as they are. An error is a step
/// that could not be made good.
pub fn relax(st: &mut State, stages: &mut [&mut dyn Stage], q: &QuasiStatic) -> Result<Relaxation, String> {
    let wall = Instant::now();
    check(q)?;
    let mut nodal = false;
    for s in stages.iter_mut() {
        s.set_pseudo_time(true);
        nodal |= s.carry_node_velocities(true);
    }
    let mut r = Replicated { stages, backup: Particles::default(), node_backup: NodeMomentum::default() };
    let out = relax_with(st, &mut r, q, nodal, wall);
    for s in r.stages.iter_mut() {
        s.set_pseudo_time(false);
        s.carry_node_velocities(false);
    }
    out
}

/// [`relax`] on a distributed state (`parallel::dist`, between `scatter` and `gather`):
/// the rank's hydro with carried node velocities on its box (its ghost node velocities
/// refreshed from their owners after every step, `Distributed::exchange_nodes`) and
/// `others` (the damage stage) on its store; every sum of the loop over the rank's own
/// nodes and particles, added over the ranks in rank order, so that every rank takes the
/// same decisions: the one-rank relaxation but for the round-off of those sums. Every
/// rank gets the same report.
pub fn relax_distributed(st: &mut State, ds: &mut Distributed, others: &mut [&mut dyn Stage], q: &QuasiStatic) -> Result<Relaxation, String> {
    let wall = Instant::now();
    check(q)?;
    if !ds.active {
        return Err("quasi-static relaxation: the state is not distributed".into());
    }
    let mut nodal = ds.set_relaxation(true);
    for s in others.iter_mut() {
        s.set_pseudo_time(true);
        nodal |= s.carry_node_velocities(true);
    }
    let mut r = OnRanks { ds, others, backup: Particles::default(), node_backup: NodeMomentum::default() };
    let out = relax_with(st, &mut r, q, nodal, wall);
    r.ds.set_relaxation(false);
    for s in r.others.iter_mut() {
        s.set_pseudo_time(false);
        s.carry_node_velocities(false);
    }
    out
}

/// The damping time must be positive.
fn check(q: &QuasiStatic) -> Result<(), String> {
    if !(q.damping_time > 0.0 && q.damping_time.is_finite()) {
        return Err(format!("quasi-static relaxation: the damping time must be positive, got {:e} s", q.damping_time));
    }
    Ok(())
}

/// The relaxation of [`relax`] on what `r` steps, its stages' modes set (`nodal`: the node
/// velocities are carried).
fn relax_with<R: Relaxed>(st: &mut State, r: &mut R, q: &QuasiStatic, nodal: bool, wall: Instant) -> Result<Relaxation, String> {
    let [e_scale, e_start] = r.sum([energy_scale(&st.particles, &|i| r.counted(i)), total_energy(&st.particles, &|i| r.counted(i))]);
    let loss_start = st.boundary_energy_loss;
    let mut out = Relaxation { damping_time_s: q.damping_time, nodal, ..Default::default() };
    relax_loop(st, r, q, &mut out, e_scale)?;
    if nodal {
        // the node kinetic energy left is dropped with the carried velocities
        let [e_end] = r.sum([total_energy(&st.particles, &|i| r.counted(i))]);
        out.damped_energy_J = e_start - e_end - (st.boundary_energy_loss - loss_start);
    } else {
        out.damped_energy_J = out.damping_work_J;
    }
    out.wall_s = wall.elapsed().as_secs_f64();
    Ok(out)
}

/// The carried node velocities of the first stage that has them.
fn carried<'a>(stages: &'a mut [&mut dyn Stage]) -> Option<&'a mut NodeMomentum> {
    stages.iter_mut().find_map(|s| s.carried_nodes())
}

/// The mechanical energy still to be released (J; module doc, "Residual error"): the node
/// kinetic energy `ke` plus ½ Σ|F|²/M' (`force2_mass`) over the slowest ω² seen (none
/// without an ω² yet).
fn residual_energy(ke: f64, force2_mass: f64, w2: f64) -> f64 {
    ke + if w2 > 0.0 { 0.5 * force2_mass / w2 } else { 0.0 }
}

/// A window of the noise-floor rule (module doc, "Noise floor"): its start and length in
/// pseudo-time (s), the lowest residual energy estimate of the window before (J; at the
/// first window, the estimate at its start) and of this one so far.
#[derive(Clone, Copy)]
struct Window {
    start: f64,
    len: f64,
    before: f64,
    low: f64,
}

/// The damped steps of [`relax`] until equilibrium or the step cap.
fn relax_loop<R: Relaxed>(st: &mut State, r: &mut R, q: &QuasiStatic, out: &mut Relaxation, e_scale: f64) -> Result<(), String> {
    let mut ke = 0.0;
    if !out.nodal {
        [ke] = r.sum([kinetic(&st.particles, &|i| r.counted(i))]);
    }
    let mut ke_peak = 0.0f64;
    let (mut force, mut force_peak) = (0.0f64, 0.0f64);
    let force_tol = q.tolerance.sqrt();
    let (mut tau, mut dt_prev) = (q.damping_time, 0.0);
    let mut w2_seen = 0.0;
    // the noise-floor rule: the residual energy estimate's peak, the current window (from
    // the first step the estimate is under STALL_GUARD of its peak) and whether it stalled
    let (mut res_peak, mut window, mut stalled) = (0.0f64, None::<Window>, false);
    loop {
        ke_peak = ke_peak.max(ke);
        force_peak = force_peak.max(force);
        let at_rest = ke <= q.tolerance * ke_peak || ke_peak <= 1e-15 * e_scale;
        let balanced = !out.nodal || force <= force_tol * force_peak;
        if out.pseudo_time_s >= q.damping_time && ((at_rest && balanced) || stalled) {
            out.converged = true;
            out.stalled = !(at_rest && balanced);
            break;
        }
        if out.steps >= q.max_steps {
            break;
        }
        let mut dt = r.dt_limit(st);
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(format!("quasi-static relaxation: no admissible time step (dt = {dt:e} s) after {} steps", out.steps));
        }
        r.save(st);
        let loss_before = st.boundary_energy_loss;
        let mut tries = 0;
        loop {
            match r.step(st, dt) {
                Ok(()) => break,
                Err(StageError::Fatal(m)) => return Err(m),
                Err(v @ StageError::Violation { .. }) => {
                    tries += 1;
                    if tries > q.max_retries {
                        return Err(format!("quasi-static relaxation: step {} rejected {tries} times (dt down to {dt:.3e} s): {v}", out.steps));
                    }
                    r.restore(st);
                    st.boundary_energy_loss = loss_before;
                    dt *= 0.5;
                }
            }
        }
        if let Some(c) = r.carried() {
            if out.steps == 0 {
                stop_particles(&mut st.particles);
            }
            // adaptive damping: critical for the slowest mode the velocity shows, never
            // heavier than the default
            let v = [c.work_change.clone(), c.mu2.clone()];
            let [work_change, mu2] = r.sum(v);
            if let Some(w2) = rayleigh_omega2(work_change, mu2, dt_prev) {
                w2_seen = w2;
                tau = (0.5 / w2.sqrt()).clamp(q.damping_time, ADAPTIVE_DAMPING_CAP * q.damping_time);
            }
            let f = (-dt / tau).exp();
            let c = r.carried().ok_or("quasi-static relaxation: the carried node velocities went away")?;
            let (before, f2, f2m) = (c.kinetic(), c.force2.clone(), c.force2_mass.clone());
            let [before, f2, f2m] = r.sum([before, f2, f2m]);
            let c = r.carried().ok_or("quasi-static relaxation: the carried node velocities went away")?;
            c.damp(f);
            let after = c.kinetic();
            [ke] = r.sum([after]);
            out.damping_work_J += before * (1.0 - f * f);
            force = f2.sqrt();
            if w2_seen > 0.0 {
                let res = residual_energy(ke, f2m, w2_seen);
                res_peak = res_peak.max(res);
                let now = out.pseudo_time_s + dt;
                if let Some(w) = window.as_mut() {
                    w.low = w.low.min(res);
                    if now - w.start >= w.len {
                        // a window without a 1/STALL_FACTOR fall of the lowest estimate
                        stalled = w.low > STALL_FACTOR * w.before;
                        *w = Window { start: now, len: STALL_WINDOW * tau, before: w.low, low: res };
                    }
                } else if res <= STALL_GUARD * res_peak {
                    window = Some(Window { start: now, len: STALL_WINDOW * tau, before: res, low: res });
                }
            }
        } else {
            let removed = damp_counted(&mut st.particles, dt, q.damping_time, &|i| r.counted(i));
            let [removed, k] = r.sum([removed, kinetic(&st.particles, &|i| r.counted(i))]);
            out.damping_work_J += removed;
            ke = k;
        }
        out.pseudo_time_s += dt;
        out.steps += 1;
        dt_prev = dt;
    }
    out.final_damping_time_s = tau;
    if let Some(c) = r.carried() {
        let v = [c.force2_mass.clone(), c.modulus_volume[0].clone(), c.modulus_volume[1].clone()];
        let [force2_mass, mv, vol] = r.sum(v);
        out.slowest_omega_rad_s = w2_seen.sqrt();
        out.residual_energy_J = residual_energy(ke, force2_mass, w2_seen);
        if vol > 0.0 {
            out.residual_stress_Pa = (2.0 * out.residual_energy_J * (mv / vol) / vol).sqrt();
        }
    }
    out.final_ke_ratio = if ke_peak > 0.0 { ke / ke_peak } else { 0.0 };
    out.final_force_ratio = if force_peak > 0.0 { force / force_peak } else { 0.0 };
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Boundary;
    use crate::hydro::{HydroParams, HydroStage};
    use crate::material::{library, Material};
    use crate::parallel::conduction::tests::{on_ranks, ThreadComm};
    use crate::particles::init::{push, CellInit};
    use crate::particles::{DamageFields, StrengthFields};
    use crate::solver::stage::DtLimit;
    use crate::solver::stages::{DamageStage, StrengthHook, Q_EXPANSION_SOLID};
    use std::rc::Rc;

    /// A stage that rejects its `at`-th run (counted from 1) when `on`: a violation on
    /// some ranks only.
    struct Reject {
        at: usize,
        on: bool,
        calls: usize,
    }

    impl Stage for Reject {
        fn name(&self) -> &'static str {
            "reject"
        }
        fn reads(&self) -> &'static [crate::solver::stage::FieldId] {
            &[]
        }
        fn writes(&self) -> &'static [crate::solver::stage::FieldId] {
            &[]
        }
        fn dt_limit(&self, _state: &State) -> Option<DtLimit> {
            None
        }
        fn run(&mut self, state: &mut State, _dt: f64) -> Result<(), StageError> {
            self.calls += 1;
            if self.on && self.calls == self.at {
                return Err(StageError::Violation { what: "test rejection".into(), particle: 0, cell: None, time: state.time, state: String::new() });
            }
            Ok(())
        }
    }

    fn make(mats: &[Material], g: &Grid) -> Result<HydroStage, String> {
        Ok(HydroStage::new(g, mats, HydroParams { q_exp: Q_EXPANSION_SOLID, ..HydroParams::default() })?.with_deviator(Box::new(StrengthHook::new(mats)?)))
    }

    /// A free graphite box with faces 0.1–0.7 of a cell off the cell faces (partial-cell
    /// particles at its faces, 0.5 mm cells) and a tungsten insert of whole cells, heated
    /// to 300 K + 40 K exp(−r²/2σ²) (σ 1.5 mm, off-centre), with strength and damage
    /// fields: the particles sorted by the whole grid's first remap, its cell ranges, and
    /// the body's damping time.
    fn heated_body() -> (State, Vec<u32>, f64) {
        let mut g = Grid::new([0.0; 3], [0.5e-3; 3], [16, 14, 10]);
        g.boundary = [Boundary::Free; 3];
        let mats = vec![library::graphite(), library::tungsten()];
        let mut hydro = make(&mats, &g).unwrap();
        let (lo, hi) = ([0.8e-3, 0.65e-3, 0.9e-3], [7.3e-3, 6.4e-3, 4.15e-3]);
        let mut p = Particles::default();
        for k in 0..g.n[2] {
            for j in 0..g.n[1] {
                for i in 0..g.n[0] {
                    let c = [i, j, k];
                    let span: [(f64, f64); 3] = std::array::from_fn(|a| ((c[a] as f64 * g.dx[a]).max(lo[a]), ((c[a] + 1) as f64 * g.dx[a]).min(hi[a])));
                    if span.iter().any(|s| s.1 <= s.0) {
                        continue;
                    }
                    let x = span.map(|s| 0.5 * (s.0 + s.1));
                    let h = span.map(|s| s.1 - s.0);
                    let m = usize::from((9..12).contains(&i) && (4..8).contains(&j) && (3..6).contains(&k));
                    let r2 = (x[0] - 3.0e-3).powi(2) + (x[1] - 3.5e-3).powi(2) + (x[2] - 2.2e-3).powi(2);
                    let t = 300.0 + 40.0 * (-r2 / (2.0 * 1.5e-3f64.powi(2))).exp();
                    let rho = mats[m].density;
                    let e = crate::solver::init::energy_for_temperature(&hydro.eos[m], rho, t);
                    push(&mut p, &g, &hydro.eos, x, h, CellInit { body: 0, material: m as u16, rho, e_internal: e, u: [0.0; 3] }).unwrap();
                }
            }
        }
        let n = p.len();
        p.strength = Some(StrengthFields { s: std::array::from_fn(|_| vec![0.0; n]), eps_p: vec![0.0; n] });
        let vp = p.material.iter().map(|&m| mats[m as usize].damage.as_ref().map_or(0.0, |d| d.vp0)).collect();
        p.damage = Some(DamageFields { vp, sigma_max: vec![0.0; n], fractured: vec![0; n] });
        hydro.prepare(&g, &mut p);
        // the graphite's longitudinal speed over the body's largest extent
        let hook = StrengthHook::new(&mats).unwrap();
        let i = (0..p.len()).find(|&i| p.material[i] == 0).unwrap();
        let gm = hook.shear_modulus(0, p.rho[i], p.p[i], p.temperature[i]);
        let c_l = (p.c[i] * p.c[i] + 4.0 * gm / (3.0 * p.rho[i])).sqrt();
        let tau = default_damping_time(hi[0] - lo[0], c_l);
        let cs = hydro.cell_start().to_vec();
        (State::at_rest(g, mats, p), cs, tau)
    }

    /// Exact sums: the same bits in any order and grouping, exact where the f64 sum
    /// rounds (1e16 + 1 − 1e16, subnormals, cancellation), NaN with a NaN term.
    #[test]
    fn exact_sums_are_order_free() {
        let mut seed = 99u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let xs: Vec<f64> = (0..5000).map(|k| (rnd() - 0.5) * 10f64.powi((k % 40) as i32 - 20)).collect();
        let sum = |v: &mut dyn Iterator<Item = &f64>| {
            let mut s = ExactSum::default();
            v.for_each(|&x| s.add(x));
            s
        };
        let fwd = sum(&mut xs.iter());
        let back = sum(&mut xs.iter().rev());
        let (mut a, b) = (sum(&mut xs[..1234].iter()), sum(&mut xs[1234..].iter()));
        a.merge(&b);
        assert_eq!(fwd.value().to_bits(), back.value().to_bits());
        assert_eq!(fwd, a);
        assert_eq!(ExactSum::from_bytes(&fwd.to_bytes()), Some(fwd.clone()));
        // against a compensated (Neumaier) sum, in ulps of the result
        let (mut s, mut c) = (0.0f64, 0.0f64);
        for &x in &xs {
            let t = s + x;
            c += if s.abs() >= x.abs() { (s - t) + x } else { (x - t) + s };
            s = t;
        }
        assert!((fwd.value() - (s + c)).abs() <= 2.0 * f64::EPSILON * (s + c).abs(), "{} vs {}", fwd.value(), s + c);
        let mut e = ExactSum::default();
        for x in [1e16, 1.0, -1e16, 5e-324, 5e-324, -3.0, 0.25] {
            e.add(x);
        }
        assert_eq!(e.value(), -1.75 + 1e-323);
        let mut t = ExactSum::default();
        t.add(5e-324);
        t.add(5e-324);
        assert_eq!(t.value(), 1e-323);
        t.add(f64::MAX);
        t.add(-f64::MAX);
        assert_eq!(t.value(), 1e-323);
        t.add(f64::NAN);
        assert!(t.value().is_nan());
        assert_eq!(ExactSum::default().value(), 0.0);
    }

    /// Every f64 field of a store, named.
    fn fields(p: &Particles) -> Vec<(String, &Vec<f64>)> {
        let mut v: Vec<(String, &Vec<f64>)> = Vec::new();
        for a in 0..3 {
            v.push((format!("x{a}"), &p.x[a]));
            v.push((format!("h{a}"), &p.h[a]));
            v.push((format!("u{a}"), &p.u[a]));
        }
        for (n, f) in [("mass", &p.mass), ("rho", &p.rho), ("e", &p.e), ("p", &p.p), ("c", &p.c), ("T", &p.temperature)] {
            v.push((n.into(), f));
        }
        let s = p.strength.as_ref().unwrap();
        for k in 0..6 {
            v.push((format!("s{k}"), &s.s[k]));
        }
        v.push(("eps_p".into(), &s.eps_p));
        let d = p.damage.as_ref().unwrap();
        v.push(("vp".into(), &d.vp));
        v.push(("sigma_max".into(), &d.sigma_max));
        v
    }

    /// The relaxation on a distributed state (2 ranks cut along x, 4 ranks 2 × 2 × 1,
    /// one step rejected on one rank only) against the one-rank relaxation, the state
    /// gathered: the same steps, every particle field and every figure of the report bit
    /// for bit (measured: 1022 steps, 1344 particles, all three cases; the sums are exact
    /// and the own nodes' forces are the one-rank bits). With the rounded sums of before
    /// (added per rank, then over the ranks) 2 ranks differed from one by 1.1e-7 of a
    /// stress component's largest magnitude and by 1.3e-4 in the last Rayleigh frequency:
    /// the adaptive damping amplifies round-off.
    #[test]
    fn distributed_relaxation_matches_one_rank() {
        let (st0, cs, tau) = heated_body();
        let q = QuasiStatic { damping_time: tau, tolerance: 1e-8, max_steps: 3000, max_retries: 8 };
        for (ranks, dims, reject) in [(2, [2, 1, 1], None), (4, [2, 2, 1], None), (4, [2, 2, 1], Some(37))] {
            let mut st1 = st0.clone();
            let mut hydro = make(&st0.materials, &st0.grid).unwrap();
            hydro.set_cache(cs.clone());
            let mut damage = DamageStage::new(&st0.materials).unwrap();
            let mut rej = Reject { at: reject.unwrap_or(0), on: reject.is_some(), calls: 0 };
            let one = relax(&mut st1, &mut [&mut hydro, &mut damage, &mut rej], &q).unwrap();
            let runs = on_ranks(ranks, |comm| {
                let previous = crate::parallel::set_world(Rc::new(ThreadComm { hub: comm.hub.clone(), rank: comm.rank }));
                let mut ds = Distributed::for_run(&st0.grid, |g| make(&st0.materials, g)).unwrap().expect("a distributed state");
                assert_eq!(ds.dims(), dims);
                let mut st = st0.clone();
                ds.scatter(&mut st, &cs);
                let mut damage = DamageStage::new(&st.materials).unwrap();
                let mut rej = Reject { at: reject.unwrap_or(0), on: reject.is_some() && comm.rank == ranks - 1, calls: 0 };
                let r = relax_distributed(&mut st, &mut ds, &mut [&mut damage, &mut rej], &q).unwrap();
                let (whole, _) = ds.gather(&mut st.particles, true).unwrap();
                crate::parallel::set_world(previous);
                (r, whole, st.boundary_energy_loss, rej.calls)
            });
            let (r, whole, loss, calls) = &runs[0];
            assert!(one.converged && one.nodal, "{one:?}");
            assert!(one.final_damping_time_s > q.damping_time, "the adaptive damping acted: {one:?}");
            assert_eq!(*calls, rej.calls, "{ranks} ranks: runs of the other stages (a retry adds one)");
            assert_eq!(r.steps, one.steps, "{ranks} ranks: steps");
            assert_eq!(*loss, st1.boundary_energy_loss);
            for (x, _, _, _) in &runs[1..] {
                assert_eq!(format!("{x:?}").split("wall_s").next(), format!("{r:?}").split("wall_s").next(), "every rank gets the same report");
            }
            let worst_report = [
                ("pseudo_time_s", r.pseudo_time_s, one.pseudo_time_s),
                ("damped_energy_J", r.damped_energy_J, one.damped_energy_J),
                ("damping_work_J", r.damping_work_J, one.damping_work_J),
                ("final_damping_time_s", r.final_damping_time_s, one.final_damping_time_s),
                ("final_ke_ratio", r.final_ke_ratio, one.final_ke_ratio),
                ("final_force_ratio", r.final_force_ratio, one.final_force_ratio),
                ("slowest_omega_rad_s", r.slowest_omega_rad_s, one.slowest_omega_rad_s),
                ("residual_energy_J", r.residual_energy_J, one.residual_energy_J),
                ("residual_stress_Pa", r.residual_stress_Pa, one.residual_stress_Pa),
            ]
            .into_iter()
            .map(|(n, a, b)| {
                assert_eq!(a.to_bits(), b.to_bits(), "{ranks} ranks: {n} {a:e} vs {b:e}");
                (a - b).abs() / b.abs()
            })
            .fold(0.0f64, f64::max);
            assert_eq!(whole.len(), st1.particles.len());
            assert_eq!(whole.material, st1.particles.material);
            let (mut worst, mut differ) = (0.0f64, 0usize);
            for ((n, a), (_, b)) in fields(whole).into_iter().zip(fields(&st1.particles)) {
                let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(f64::MIN_POSITIVE);
                for (i, (x, y)) in a.iter().zip(b).enumerate() {
                    let d = (x - y).abs() / scale;
                    assert_eq!(x.to_bits(), y.to_bits(), "{ranks} ranks: {n} of particle {i}: {x:e} vs {y:e} ({d:.1e})");
                    worst = worst.max(d);
                    differ += usize::from(x.to_bits() != y.to_bits());
                }
            }
            eprintln!(
                "distributed relaxation, {ranks} ranks {dims:?}{}: {} steps, {} particles; fields: largest difference {worst:.2e} of the field's largest magnitude, {differ} values not bit-identical; report: largest relative difference {worst_report:.2e} (damped {:.10e} J vs {:.10e} J); final damping time {:.4e} s of {:.4e} s",
                if reject.is_some() { ", a step rejected on the last rank" } else { "" },
                one.steps,
                whole.len(),
                r.damped_energy_J,
                one.damped_energy_J,
                one.final_damping_time_s,
                q.damping_time
            );
        }
    }

    /// The noise-floor rule: on the heated body, the default tolerance ends by the
    /// relative rule (not `stalled`, 1022 steps, as before the rule); a tolerance no
    /// relaxation reaches (1e-30 of the peak kinetic energy) ends `stalled`, long before
    /// the step cap, further relaxed than the relative rule leaves it (measured: 3969
    /// steps, kinetic energy 4.5e-10 of its peak, residual estimate 67 against 276 Pa;
    /// the deviators moved by 3.9e-3 of their largest magnitude meanwhile — the slow
    /// modes that the estimate does not see, README, Known limitations).
    #[test]
    fn a_stalled_relaxation_ends_at_its_noise_floor() {
        let (st0, cs, tau) = heated_body();
        let run = |tolerance: f64| {
            let mut st = st0.clone();
            let mut hydro = make(&st0.materials, &st0.grid).unwrap();
            hydro.set_cache(cs.clone());
            let q = QuasiStatic { damping_time: tau, tolerance, max_steps: 100_000, max_retries: 8 };
            let r = relax(&mut st, &mut [&mut hydro], &q).unwrap();
            (r, st)
        };
        let (a, sa) = run(1e-8);
        let (b, sb) = run(1e-30);
        assert!(a.converged && !a.stalled, "{a:?}");
        assert!(b.converged && b.stalled, "{b:?}");
        assert!(b.steps > a.steps && b.steps < 20_000, "{} steps vs {}", b.steps, a.steps);
        assert!(b.residual_stress_Pa < a.residual_stress_Pa, "{b:?}");
        let (sa, sb) = (sa.particles.strength.as_ref().unwrap(), sb.particles.strength.as_ref().unwrap());
        let mut worst = 0.0f64;
        for k in 0..6 {
            let scale = sa.s[k].iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for (x, y) in sa.s[k].iter().zip(&sb.s[k]) {
                worst = worst.max((x - y).abs() / scale);
            }
        }
        eprintln!(
            "noise floor: tolerance 1e-8 {} steps (residual {:.3e} Pa), 1e-30 stalled after {} steps (residual {:.3e} Pa, kinetic energy {:.2e} of its peak); deviator difference {worst:.2e} of its largest",
            a.steps, a.residual_stress_Pa, b.steps, b.residual_stress_Pa, b.final_ke_ratio
        );
        assert!(b.final_ke_ratio < 1e-8, "went further than the relative rule: {b:?}");
    }
}
