//! Implicit conduction distributed over z slabs (METHOD.md §5, FPIC3D §3; issue 9).
//!
//! The Douglas–Gunn ADI step of [`crate::thermal::adi`] on P ranks, rank r holding the
//! z planes `block_range(nz, P, r)` — the slabs of the distributed dynamic phase
//! (`parallel::dist`) — plus one ghost plane of each neighbour:
//! - x and y lines lie whole in a plane: each rank runs the serial plane pass (k(T) at the
//!   iterate, chord ρCp, harmonic face conductances, surface terms, the right-hand side
//!   Δt (A Tⁿ + b) and the x and y sweeps) on its slab solver ([`Conduction`] on the
//!   slab's grid, `thermal::adi::slab`). The right-hand side of an edge plane reads the
//!   ghost plane's T and k: Tⁿ, ρ and the material of the ghost planes are exchanged once
//!   per step, the Picard iterate once per pass after the first.
//! - z lines cross the ranks: the partitioned sweep ([`super::sweep::Batch`]) on every
//!   line of the slab at once, one all-gather of 1 + 10 nx ny doubles per rank per pass.
//! - The Picard control of the serial step (extrapolated first iterate, tolerance,
//!   under-relaxation, acceptance) on global reductions: the largest change (exact, so
//!   every rank takes the same number of passes), the boundary and source sums and the
//!   heat-content change (added in rank order), the temperature range.
//!
//! What is exact: the x and y sweeps and everything per cell are the serial arithmetic
//! on the same operands; the z lines differ from the Thomas algorithm at round-off (the
//! partitioned elimination), so T agrees with one rank to round-off (on one rank the
//! driver gives the serial bits, tested). The energy sums are the serial terms added in
//! another order.
//!
//! [`Conductor`] is what the thermal stage holds: under mpirun with more than one rank
//! the blocks of `super::block_conduction` when the hydro's decomposition cuts x or y,
//! else with at least one z plane per rank the slabs, else the serial solver; the stage's
//! fields are replicated between pulses, so the ranks' planes are gathered into every
//! rank's field after each step ([`SlabConduction::step_replicated`]).

use super::block_conduction::BlockConduction;
use super::sweep::{Batch, LANE_SUMMARY};
use super::{any, block_range, Comm};
use crate::grid::Grid;
use crate::material::Material;
use crate::thermal::adi::slab::{slab_extrapolate, slab_surface_g, SlabIterate};
use crate::thermal::adi::{BoundaryCondition, Conduction, PicardControl, StepInfo, ThermalParams};
use crate::thermal::{check_cells, VACUUM};
use rayon::prelude::*;
use std::ops::Range;

/// Adjacent y rows per task of the z sweep (the lines of a task are 4 nx contiguous
/// cells of each plane, as in the serial z sweep).
const ROW_RUN: usize = 4;

/// What one rank sent in the last step (bytes; collectives counted once per call).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Traffic {
    /// Ghost planes sent to the neighbours (Tⁿ, ρ, material at the start; the iterate per
    /// later pass).
    pub halo_bytes: usize,
    /// This rank's part of the all-gathers (the z sweep's summaries, the reductions, and
    /// for a replicated field its planes of the result).
    pub gather_bytes: usize,
    pub collectives: usize,
    /// Picard passes of the step.
    pub passes: usize,
}

/// A raw pointer shared by tasks that write disjoint cells.
#[derive(Clone, Copy)]
struct Ptr(*mut f64);
unsafe impl Send for Ptr {}
unsafe impl Sync for Ptr {}

impl Ptr {
    /// The pointer (a method, so that closures capture the whole `Ptr`).
    #[inline(always)]
    fn get(self) -> *mut f64 {
        self.0
    }
}

/// One task of the z sweep: y rows `j`, their lines' partitioned sweep.
struct Task {
    j: Range<usize>,
    batch: Batch,
    x: Vec<f64>,
}

/// The conduction of one rank's z slab.
pub struct SlabConduction {
    /// This rank and the rank count (the communicator is passed to each step).
    rank: usize,
    ranks: usize,
    n: [usize; 3],
    dx: [f64; 3],
    vol: f64,
    params: ThermalParams,
    /// The rank's own planes (whole-grid z) and its ghost planes below and above (0 or 1).
    own: Range<usize>,
    below: usize,
    above: usize,
    /// The serial solver on the slab's grid (own planes and ghosts).
    local: Conduction,
    /// Tⁿ, ρ and material of the slab's planes.
    t: Vec<f64>,
    rho: Vec<f64>,
    mat: Vec<u16>,
    tasks: Vec<Task>,
    bufs: [Vec<u8>; 4],
    /// What the last step sent.
    pub traffic: Traffic,
}

/// The conduction solver of a run.
pub enum Conductor {
    One(Conduction),
    Slabs(SlabConduction),
    /// px × py × pz blocks with an x or y cut (`super::block_conduction`).
    Blocks(Box<BlockConduction>),
}

impl From<Conduction> for Conductor {
    fn from(c: Conduction) -> Self {
        Conductor::One(c)
    }
}

impl Conductor {
    /// On more than one rank the hydro's decomposition (`block::dims`: the fewest ghost
    /// cells, or `FPIC_BLOCKS`): blocks when it cuts x or y, else z slabs when every rank
    /// gets a z plane; else the serial solver on the whole grid.
    pub fn new(comm: &dyn Comm, grid: &Grid, params: ThermalParams) -> Result<Conductor, String> {
        if comm.size() > 1 {
            if let Ok(d) = super::block::dims(grid, comm.size()) {
                if d[0] * d[1] > 1 {
                    return BlockConduction::new(comm, grid, d, params).map(|b| Conductor::Blocks(Box::new(b)));
                }
            }
        }
        if comm.size() > 1 && grid.n[2] >= comm.size() {
            return SlabConduction::new(comm, grid, params).map(Conductor::Slabs);
        }
        Conduction::new(grid, params).map(Conductor::One)
    }

    /// [`Conduction::step`] of the whole, replicated field (every rank gets the new field;
    /// the slabs on the calling thread's [`super::world`]).
    pub fn step(&mut self, t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        match self {
            Conductor::One(c) => c.step(t, rho, mat, materials, dt),
            Conductor::Slabs(s) => s.step_replicated(&*super::world(), t, rho, mat, materials, dt),
            Conductor::Blocks(b) => b.step_replicated(&*super::world(), t, rho, mat, materials, dt),
        }
    }

    /// One step of the own cells of a distributed state (`super::dist`: the hydro's box
    /// `own`, whole-grid cell ranges, of the decomposition `dims`): `t`, `rho`, `mat` of
    /// those cells, x fastest, `t` advanced in place ([`BlockConduction::step_own`],
    /// [`SlabConduction::step_own`]). The boundary loss and the heat change of the info
    /// are the sums over all ranks. An error on every rank when the conductor's boxes are
    /// not the hydro's (the serial solver, another decomposition).
    #[allow(clippy::too_many_arguments)]
    pub fn step_own(&mut self, comm: &dyn Comm, dims: [usize; 3], own: &[Range<usize>; 3], t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        let mismatch = |what: String| format!("distributed conduction: the hydro's box x {:?} y {:?} z {:?} of {} x {} x {} blocks is not the conduction's ({what})", own[0], own[1], own[2], dims[0], dims[1], dims[2]);
        match self {
            Conductor::One(_) => Err(mismatch("the serial solver on the whole grid".into())),
            Conductor::Slabs(s) => {
                let same = dims == [1, 1, s.ranks] && own[0] == (0..s.n[0]) && own[1] == (0..s.n[1]) && own[2] == s.own;
                if !same {
                    return Err(mismatch(format!("z slabs on {} ranks, planes {:?}", s.ranks, s.own)));
                }
                s.step_own(comm, t, rho, mat, materials, dt)
            }
            Conductor::Blocks(b) => {
                if b.dims() != dims || b.own() != *own {
                    let (d, o) = (b.dims(), b.own());
                    return Err(mismatch(format!("{} x {} x {} blocks, box x {:?} y {:?} z {:?}", d[0], d[1], d[2], o[0], o[1], o[2])));
                }
                b.step_own(comm, t, rho, mat, materials, dt)
            }
        }
    }
}

impl SlabConduction {
    /// The slab of rank `comm.rank()`; needs at least one z plane per rank.
    pub fn new(comm: &dyn Comm, grid: &Grid, params: ThermalParams) -> Result<SlabConduction, String> {
        let (r, p) = (comm.rank(), comm.size());
        let [nx, ny, nz] = grid.n;
        if nz < p {
            return Err(format!("distributed conduction: {nz} z planes for {p} ranks"));
        }
        let (lo, hi) = block_range(nz, p, r);
        let (below, above) = (usize::from(r > 0), usize::from(r + 1 < p));
        let mut lg = grid.clone();
        lg.n[2] = hi - lo + below + above;
        lg.origin[2] = grid.origin[2] + (lo - below) as f64 * grid.dx[2];
        let local = Conduction::new(&lg, params.clone())?;
        let nl = lg.cells();
        let tasks = (0..ny).step_by(ROW_RUN).map(|j| Task { j: j..(j + ROW_RUN).min(ny), batch: Batch::default(), x: vec![0.0; ROW_RUN * nx] }).collect();
        Ok(SlabConduction {
            rank: r,
            ranks: p,
            n: grid.n,
            dx: grid.dx,
            vol: grid.cell_volume(),
            params,
            own: lo..hi,
            below,
            above,
            local,
            t: vec![0.0; nl],
            rho: vec![0.0; nl],
            mat: vec![VACUUM; nl],
            tasks,
            bufs: Default::default(),
            traffic: Traffic::default(),
        })
    }

    /// The rank's own z planes.
    pub fn planes(&self) -> Range<usize> {
        self.own.clone()
    }

    fn plane(&self) -> usize {
        self.n[0] * self.n[1]
    }

    /// [`Conduction::step`] on the whole field, replicated on every rank: each rank steps
    /// its planes, then every rank's planes are gathered into `t` on every rank.
    pub fn step_replicated(&mut self, comm: &dyn Comm, t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        let pl = self.plane();
        let nc = pl * self.n[2];
        if t.len() != nc || rho.len() != nc || mat.len() != nc {
            return check_cells(nc, t, rho, mat, materials.len()).map(|_| StepInfo::default());
        }
        let own = self.own.start * pl..self.own.end * pl;
        let mut mine = t[own.clone()].to_vec();
        let info = self.step_own(comm, &mut mine, &rho[own.clone()], &mat[own], materials, dt)?;
        let mut bytes = vec![0u8; 8 * mine.len()];
        for (b, v) in bytes.chunks_exact_mut(8).zip(&mine) {
            b.copy_from_slice(&v.to_le_bytes());
        }
        let all = comm.all_gather_bytes(&bytes);
        self.traffic.gather_bytes += bytes.len();
        self.traffic.collectives += 1;
        let p = self.ranks;
        for (s, b) in all.iter().enumerate() {
            let (lo, hi) = block_range(self.n[2], p, s);
            let dst = &mut t[lo * pl..hi * pl];
            if b.len() != 8 * dst.len() {
                return Err(format!("distributed conduction: rank {s} sent {} bytes for {} cells", b.len(), dst.len()));
            }
            for (v, c) in dst.iter_mut().zip(b.chunks_exact(8)) {
                *v = f64::from_le_bytes(c.try_into().unwrap_or([0; 8]));
            }
        }
        Ok(info)
    }

    /// One step of the rank's own planes (`t`, `rho`, `mat`: those planes, z slowest; `t`
    /// advanced by `dt` in place). Every rank must call it with the same `materials` and
    /// `dt`; errors are the same on every rank, and leave `t` unchanged.
    pub fn step_own(&mut self, comm: &dyn Comm, t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        let pl = self.plane();
        let no = self.own.len();
        let nown = no * pl;
        if t.len() != nown || rho.len() != nown || mat.len() != nown {
            return Err(format!("distributed conduction: {} / {} / {} values for the {nown} cells of planes {:?}", t.len(), rho.len(), mat.len(), self.own));
        }
        if comm.rank() != self.rank || comm.size() != self.ranks {
            return Err(format!("distributed conduction: built for rank {} of {}, stepped on rank {} of {}", self.rank, self.ranks, comm.rank(), comm.size()));
        }
        if !(dt > 0.0) || !dt.is_finite() {
            return Err(format!("thermal step dt = {dt} s must be > 0"));
        }
        self.traffic = Traffic::default();
        let o = self.below * pl;
        self.t[o..o + nown].copy_from_slice(t);
        self.rho[o..o + nown].copy_from_slice(rho);
        self.mat[o..o + nown].copy_from_slice(mat);
        self.exchange_fields(comm);
        let planes = self.below..self.below + no;
        let cls = self.local.slab_classify(&self.mat, materials, planes.clone())?;
        let [bad_index, nonlin, has_vacuum, other_mat] = self.any(comm, [cls.bad_index, cls.nonlinear, cls.vacuum, !cls.same_mat]);
        if bad_index {
            return Err(self.cell_error(comm, t, rho, mat, materials.len()));
        }
        let radiative = [self.params.surface].iter().chain(&self.params.domain).any(|b| matches!(b, BoundaryCondition::Radiative { .. }));
        let (history, prev_dt) = self.local.slab_history();
        let mut hist = history && !other_mat;
        let f = if hist { dt / prev_dt } else { 0.0 };
        self.local.slab_set_history(false, dt);
        if !hist {
            self.local.slab_restart(&self.t, &self.mat);
        }
        let linear = !radiative && !nonlin;
        let surface = has_vacuum && self.params.surface != BoundaryCondition::Insulated;
        let maxit = if linear { 1 } else { self.params.max_iterations };
        let mut info = StepInfo::default();
        let mut loss = 0.0;
        let mut picard = PicardControl::new(maxit, self.params.picard_tol);
        let mut relax = None;
        for it in 1..=maxit {
            let first = it == 1;
            let mut src = match (first, hist) {
                (false, _) => SlabIterate::Array,
                (true, true) => SlabIterate::Extrapolate(f),
                (true, false) => SlabIterate::Start,
            };
            if let Some(om) = relax {
                self.local.slab_relax(om);
                self.exchange_guess(comm);
            }
            self.local.slab_plane_pass(&self.t, &self.rho, &self.mat, dt, surface, has_vacuum, src, first);
            if first {
                let (mut bad, mut same) = (false, true);
                for p in planes.clone() {
                    let (_, b, s) = self.local.slab_plane_out(p);
                    bad |= b;
                    same &= s;
                }
                let [bad, differs] = self.any(comm, [bad, !same]);
                if bad {
                    return Err(self.cell_error(comm, t, rho, mat, materials.len()));
                }
                if hist && differs {
                    hist = false;
                    src = SlabIterate::Start;
                    self.local.slab_restart(&self.t, &self.mat);
                    self.local.slab_plane_pass(&self.t, &self.rho, &self.mat, dt, surface, has_vacuum, src, first);
                }
            }
            let (ez, change) = self.z_sweep(comm, dt, src, first, first && maxit > 1, surface)?;
            let mut part = [0.0; 3];
            for p in planes.clone() {
                let (s, _, _) = self.local.slab_plane_out(p);
                part[0] += s[0];
                part[1] += s[1];
            }
            // Σ B Δ as the serial step adds it: the x sweeps, the y sweeps, then the z sweep
            let (ex, ey) = planes.clone().map(|p| self.local.slab_plane_out(p).0).fold((0.0, 0.0), |(a, b), s| (a + s[2], b + s[3]));
            part[2] = ex + ey + ez;
            let [loss_rate, ssum, e_sw, change] = self.reduce(comm, [part[0], part[1], part[2], change], [Fold::Sum, Fold::Sum, Fold::Sum, Fold::MaxNan]);
            self.traffic.passes = it;
            loss = self.vol * dt * (loss_rate + self.params.theta * e_sw);
            info.source_energy = self.vol * dt * ssum;
            info.iterations = it;
            info.picard_change = change;
            if !change.is_finite() {
                return Err(format!("thermal step produced a non-finite temperature (dt = {dt:e} s)"));
            }
            relax = picard.after_pass(it, change, linear, dt)?;
            if relax.is_none() {
                break;
            }
        }
        let (lo, hi, dh) = self.accept_range();
        let [tmin, tmax, dh] = self.reduce(comm, [lo, hi, dh], [Fold::Min, Fold::Max, Fold::Sum]);
        if !(tmin > 0.0) {
            return Err(format!("thermal step gave a non-positive temperature {tmin} K (dt = {dt:e} s)"));
        }
        // the new field into the own matter cells
        let a = self.local.slab_arrays();
        for c in 0..nown {
            if mat[c] != VACUUM {
                t[c] = a.w[o + c];
            }
        }
        self.local.slab_set_history(true, dt);
        info.heat_change = dh * self.vol;
        info.boundary_loss = loss;
        info.balance_residual = info.heat_change - (info.source_energy - info.boundary_loss);
        info.max_temperature = tmax;
        Ok(info)
    }

    /// The z sweep of one pass over the own planes: the partitioned solve of
    /// (C − θΔt A_z) Δ₃ = C Δ₂ on every line, then w := Tⁿ + Δ₃, its largest change against
    /// the pass's iterate, and on the first pass t_old := Tⁿ (and the iterate kept when
    /// passes follow). Returns (Σ B Δ₃ per volume, the largest change).
    fn z_sweep(&mut self, comm: &dyn Comm, dt: f64, src: SlabIterate, first: bool, keep_guess: bool, surface: bool) -> Result<(f64, f64), String> {
        let [nx, _, nz] = self.n;
        let pl = self.plane();
        let (r, p) = (self.rank, self.ranks);
        let no = self.own.len();
        let (below, z0) = (self.below, self.own.start);
        let tdt = self.params.theta * dt;
        let dz = self.dx[2];
        let a = self.local.slab_arrays();
        let (gz, cap, k, rs, flo, fhi) = (a.gz, a.cap, a.k, a.rs, a.face_lo, a.face_hi);
        // the boundary conductance B of local row q, lanes from cell `c0` (the serial z
        // sweep's: body surfaces along z, then the −z and +z domain faces)
        let boundary = |q: usize, c0: usize, l0: usize, bb: &mut [f64]| {
            let kz = z0 + q;
            for (l, b) in bb.iter_mut().enumerate() {
                let c = c0 + l;
                let mut v = 0.0;
                if surface && k[c] != 0.0 {
                    if kz > 0 && k[c - pl] == 0.0 {
                        v += slab_surface_g(k[c], rs[c], dz);
                    }
                    if kz + 1 < nz && k[c + pl] == 0.0 {
                        v += slab_surface_g(k[c], rs[c], dz);
                    }
                }
                if kz == 0 {
                    v += flo[l0 + l];
                }
                if kz + 1 == nz {
                    v += fhi[l0 + l];
                }
                *b = v;
            }
        };
        let w_in: &[f64] = &*a.w;
        let fwd: Result<(), String> = self.tasks.par_iter_mut().try_for_each(|task| {
            let m = task.j.len() * nx;
            let l0 = task.j.start * nx;
            let mut bb = vec![0.0; m];
            task.batch.forward(r, p, no, m, |q, ra, rb, rc, rd| {
                let kz = z0 + q;
                let c0 = (below + q) * pl + l0;
                boundary(q, c0, l0, &mut bb);
                for l in 0..m {
                    let c = c0 + l;
                    let glo = if kz > 0 { gz[c - pl] } else { 0.0 };
                    let ghi = if kz + 1 < nz { gz[c] } else { 0.0 };
                    let cc = cap[c];
                    ra[l] = -tdt * glo;
                    rc[l] = -tdt * ghi;
                    rb[l] = cc + tdt * (glo + ghi + bb[l]);
                    rd[l] = w_in[c] * cc;
                }
            })
        });
        // every rank joins the gather, a failed one with a NaN header
        let mut mine = Vec::with_capacity(1 + LANE_SUMMARY * pl);
        match (&fwd, self.tasks.first()) {
            (Ok(()), Some(t0)) => {
                mine.push(t0.batch.interior_rows() as f64);
                for task in &self.tasks {
                    mine.extend_from_slice(task.batch.summary());
                }
            }
            _ => mine.push(f64::NAN),
        }
        let all = if p > 1 {
            self.traffic.gather_bytes += 8 * mine.len();
            self.traffic.collectives += 1;
            comm.all_gather_f64(&mine)
        } else {
            vec![mine]
        };
        fwd?;
        let mut ranks = Vec::with_capacity(p);
        for (s, v) in all.iter().enumerate() {
            match v.first() {
                Some(h) if h.is_finite() && v.len() == 1 + LANE_SUMMARY * pl => ranks.push((*h as usize, &v[1..])),
                _ => return Err(format!("distributed conduction: rank {s} failed its z elimination")),
            }
        }
        let (t, w, t_old, guess) = (&self.t, Ptr(a.w.as_mut_ptr()), Ptr(a.t_old.as_mut_ptr()), Ptr(a.guess.as_mut_ptr()));
        let sums: Result<Vec<(f64, f64)>, String> = self
            .tasks
            .par_iter_mut()
            .map(|task| {
                let m = task.j.len() * nx;
                let l0 = task.j.start * nx;
                if p > 1 {
                    task.batch.interface(&ranks, l0)?;
                }
                let mut bb = vec![0.0; m];
                let (mut e, mut chg) = (0.0, vec![0.0f64; m]);
                let x = &mut task.x[..m];
                for q in (0..no).rev() {
                    task.batch.back(q, x);
                    let c0 = (below + q) * pl + l0;
                    boundary(q, c0, l0, &mut bb);
                    for l in 0..m {
                        e += bb[l] * x[l];
                    }
                    for l in 0..m {
                        let c = c0 + l;
                        let t0 = t[c];
                        // SAFETY: cell c (y rows of this task, an own plane) is this task's
                        // alone, and the pointers are the slab solver's whole arrays
                        unsafe {
                            let g = match src {
                                SlabIterate::Start => t0,
                                SlabIterate::Extrapolate(f) => slab_extrapolate(t0, *t_old.get().add(c), f),
                                SlabIterate::Array => *guess.get().add(c),
                            };
                            let v = t0 + x[l];
                            *w.get().add(c) = v;
                            let d = (v - g).abs();
                            chg[l] = if (d > chg[l]) | d.is_nan() { d } else { chg[l] };
                            if first {
                                *t_old.get().add(c) = t0;
                                if keep_guess {
                                    *guess.get().add(c) = g;
                                }
                            }
                        }
                    }
                }
                Ok((e, chg.iter().fold(0.0f64, |a, &b| nan_max(a, b))))
            })
            .collect();
        let sums = sums?;
        if first {
            // the ghost planes' Tⁿ⁻¹ for the next step's extrapolation is this step's Tⁿ
            let a = self.local.slab_arrays();
            if below == 1 {
                a.t_old[..pl].copy_from_slice(&self.t[..pl]);
            }
            if self.above == 1 {
                let g = (below + no) * pl;
                a.t_old[g..g + pl].copy_from_slice(&self.t[g..g + pl]);
            }
        }
        Ok(sums.iter().fold((0.0, 0.0), |(e, c), s| (e + s.0, nan_max(c, s.1))))
    }

    /// The accepted pass's own matter cells: (min T, max T, Σ ρ ΔH), H = ∫Cp dT, and
    /// h_old := H at the new field (the next step's Tⁿ; on a failed step the next one
    /// restarts and recomputes it).
    fn accept_range(&mut self) -> (f64, f64, f64) {
        let pl = self.plane();
        let o = self.below * pl;
        let no = self.own.len();
        let a = self.local.slab_arrays();
        let (w, props) = (&*a.w, a.props);
        let (mat, rho) = (&self.mat, &self.rho);
        let parts: Vec<(f64, f64, f64)> = a.h_old[o..o + no * pl]
            .par_chunks_mut(pl)
            .enumerate()
            .map(|(q, h)| {
                let c0 = o + q * pl;
                let (mut lo, mut hi, mut dh) = (f64::INFINITY, 0.0f64, 0.0);
                for (i, hc) in h.iter_mut().enumerate() {
                    let c = c0 + i;
                    let m = mat[c];
                    if m == VACUUM {
                        continue;
                    }
                    let x = w[c];
                    lo = lo.min(x);
                    hi = hi.max(x);
                    let hn = props[m as usize].cp.integral(x);
                    dh += rho[c] * (hn - *hc);
                    *hc = hn;
                }
                (lo, hi, dh)
            })
            .collect();
        parts.iter().fold((f64::INFINITY, 0.0f64, 0.0), |(a, b, c), p| (a.min(p.0), b.max(p.1), c + p.2))
    }

    /// Flags or-ed over the ranks ([`counted_any`]).
    fn any<const N: usize>(&mut self, comm: &dyn Comm, f: [bool; N]) -> [bool; N] {
        counted_any(&mut self.traffic, self.ranks, comm, f)
    }

    /// Values combined over the ranks in rank order ([`counted_reduce`]).
    fn reduce<const N: usize>(&mut self, comm: &dyn Comm, v: [f64; N], how: [Fold; N]) -> [f64; N] {
        counted_reduce(&mut self.traffic, self.ranks, comm, v, how)
    }

    /// [`cell_error`] with this rank's first z plane.
    fn cell_error(&mut self, comm: &dyn Comm, t: &[f64], rho: &[f64], mat: &[u16], nmat: usize) -> String {
        cell_error(comm, self.ranks, t, rho, mat, nmat, &format!("z plane {}", self.own.start))
    }

    /// Send the own edge planes of Tⁿ, ρ and the material to the neighbours and receive
    /// their edge planes into the ghost planes (18 bytes a cell).
    fn exchange_fields(&mut self, comm: &dyn Comm) {
        let pl = self.plane();
        let (ghost_lo, ghost_hi) = (0, (self.below + self.own.len()) * pl);
        let (edge_lo, edge_hi) = (self.below * pl, (self.below + self.own.len() - 1) * pl);
        let pack = |o: usize, t: &[f64], rho: &[f64], mat: &[u16], b: &mut Vec<u8>| {
            b.clear();
            b.extend(t[o..o + pl].iter().flat_map(|v| v.to_le_bytes()));
            b.extend(rho[o..o + pl].iter().flat_map(|v| v.to_le_bytes()));
            b.extend(mat[o..o + pl].iter().flat_map(|v| v.to_le_bytes()));
        };
        let (lower, upper) = self.neighbours();
        let [to_lo, to_hi, from_lo, from_hi] = &mut self.bufs;
        pack(edge_lo, &self.t, &self.rho, &self.mat, to_lo);
        pack(edge_hi, &self.t, &self.rho, &self.mat, to_hi);
        comm.neighbour_exchange(lower, if lower.is_some() { to_lo } else { &[] }, upper, if upper.is_some() { to_hi } else { &[] }, from_lo, from_hi);
        self.traffic.halo_bytes += 18 * pl * (self.below + self.above);
        for (b, g) in [(&*from_lo, ghost_lo), (&*from_hi, ghost_hi)] {
            if b.len() != 18 * pl {
                continue;
            }
            let (bt, rest) = b.split_at(8 * pl);
            let (br, bm) = rest.split_at(8 * pl);
            for i in 0..pl {
                self.t[g + i] = f64::from_le_bytes(bt[8 * i..8 * i + 8].try_into().unwrap_or([0; 8]));
                self.rho[g + i] = f64::from_le_bytes(br[8 * i..8 * i + 8].try_into().unwrap_or([0; 8]));
                self.mat[g + i] = u16::from_le_bytes(bm[2 * i..2 * i + 2].try_into().unwrap_or([0; 2]));
            }
        }
    }

    /// The Picard iterate's edge planes to the neighbours, theirs into the ghost planes.
    fn exchange_guess(&mut self, comm: &dyn Comm) {
        let pl = self.plane();
        let no = self.own.len();
        let (lower, upper) = self.neighbours();
        let (below, above) = (self.below, self.above);
        let [to_lo, to_hi, from_lo, from_hi] = &mut self.bufs;
        let a = self.local.slab_arrays();
        let g = a.guess;
        for (b, o) in [(&mut *to_lo, below * pl), (&mut *to_hi, (below + no - 1) * pl)] {
            b.clear();
            b.extend(g[o..o + pl].iter().flat_map(|v| v.to_le_bytes()));
        }
        comm.neighbour_exchange(lower, if lower.is_some() { to_lo } else { &[] }, upper, if upper.is_some() { to_hi } else { &[] }, from_lo, from_hi);
        self.traffic.halo_bytes += 8 * pl * (below + above);
        for (b, o) in [(&*from_lo, 0), (&*from_hi, (below + no) * pl)] {
            if b.len() != 8 * pl {
                continue;
            }
            for (v, c) in g[o..o + pl].iter_mut().zip(b.chunks_exact(8)) {
                *v = f64::from_le_bytes(c.try_into().unwrap_or([0; 8]));
            }
        }
    }

    fn neighbours(&self) -> (Option<usize>, Option<usize>) {
        let r = self.rank;
        ((self.below == 1).then(|| r - 1), (self.above == 1).then(|| r + 1))
    }
}

/// How a value is combined over the ranks ([`fold_ranks`]).
#[derive(Clone, Copy)]
pub(super) enum Fold {
    Sum,
    Min,
    Max,
    /// The maximum where a NaN wins (a non-finite change must be seen).
    MaxNan,
}

/// max(a, b) where a NaN wins, as the serial solver's.
#[inline(always)]
pub(super) fn nan_max(a: f64, b: f64) -> f64 {
    if b > a || b.is_nan() {
        b
    } else {
        a
    }
}

/// `v` combined over the ranks in rank order (one all-gather), element i by `how[i]`: the
/// same sum on every rank whatever the rank count's grouping.
pub(super) fn fold_ranks<const N: usize>(comm: &dyn Comm, v: [f64; N], how: [Fold; N]) -> [f64; N] {
    let all = comm.all_gather_f64(&v);
    std::array::from_fn(|i| {
        let mut vals = all.iter().map(|r| r.get(i).copied().unwrap_or(f64::NAN));
        let first = vals.next().unwrap_or(f64::NAN);
        vals.fold(first, |a, b| match how[i] {
            Fold::Sum => a + b,
            Fold::Min => a.min(b),
            Fold::Max => a.max(b),
            Fold::MaxNan => nan_max(a, b),
        })
    })
}

/// The first non-empty message of the ranks in rank order (every rank gets the same text).
/// The all-gather count of a distributed conduction step's traffic record (the slab and
/// the block driver each keep one): [`counted_any`] and [`counted_reduce`] add to it.
pub(super) trait GatherCount {
    /// One collective in which this rank sends `bytes`.
    fn gathered(&mut self, bytes: usize);
}

impl GatherCount for Traffic {
    fn gathered(&mut self, bytes: usize) {
        self.gather_bytes += bytes;
        self.collectives += 1;
    }
}

/// Flags or-ed over the ranks, counted in `t` when there is more than one rank.
pub(super) fn counted_any<const N: usize>(t: &mut impl GatherCount, ranks: usize, comm: &dyn Comm, f: [bool; N]) -> [bool; N] {
    if ranks > 1 {
        t.gathered(8 * N);
    }
    any(comm, f)
}

/// Values combined over the ranks in rank order (one all-gather, counted in `t`); on
/// one rank the values themselves.
pub(super) fn counted_reduce<const N: usize>(t: &mut impl GatherCount, ranks: usize, comm: &dyn Comm, v: [f64; N], how: [Fold; N]) -> [f64; N] {
    if ranks == 1 {
        return v;
    }
    t.gathered(8 * N);
    fold_ranks(comm, v, how)
}

/// The serial input check's message for the first bad cell, in rank order (every rank
/// gets the same text); `from` names where this rank's cells start in the grid.
#[allow(clippy::too_many_arguments)]
pub(super) fn cell_error(comm: &dyn Comm, ranks: usize, t: &[f64], rho: &[f64], mat: &[u16], nmat: usize, from: &str) -> String {
    let mine = match check_cells(t.len(), t, rho, mat, nmat) {
        Err(e) => format!("{e} (cell counted from {from} of the grid)"),
        Ok(()) => String::new(),
    };
    first_error(comm, ranks, mine)
}

pub(super) fn first_error(comm: &dyn Comm, ranks: usize, mine: String) -> String {
    let all = if ranks > 1 { comm.all_gather_bytes(mine.as_bytes()) } else { vec![mine.into_bytes()] };
    all.iter().map(|b| String::from_utf8_lossy(b).into_owned()).find(|s| !s.is_empty()).unwrap_or_else(|| "thermal: bad input cell".into())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::material::{library, Prop};
    use crate::thermal::adi::BoundaryCondition as Bc;
    use std::collections::{HashMap, VecDeque};
    use std::sync::{Arc, Barrier, Condvar, Mutex};

    /// The ranks of one process, one thread each: collectives through shared slots and a
    /// barrier, point-to-point messages through mailboxes (sends never block).
    pub(crate) struct Hub {
        n: usize,
        barrier: Barrier,
        slots: Mutex<Vec<Vec<u8>>>,
        mail: Mutex<HashMap<(usize, usize), VecDeque<Vec<u8>>>>,
        arrived: Condvar,
    }

    impl Hub {
        pub(crate) fn new(n: usize) -> Arc<Hub> {
            Arc::new(Hub { n, barrier: Barrier::new(n), slots: Mutex::new(vec![Vec::new(); n]), mail: Mutex::new(HashMap::new()), arrived: Condvar::new() })
        }
    }

    pub(crate) struct ThreadComm {
        pub(crate) hub: Arc<Hub>,
        pub(crate) rank: usize,
    }

    impl Comm for ThreadComm {
        fn rank(&self) -> usize {
            self.rank
        }
        fn size(&self) -> usize {
            self.hub.n
        }
        fn barrier(&self) {
            self.hub.barrier.wait();
        }
        fn all_gather_bytes(&self, data: &[u8]) -> Vec<Vec<u8>> {
            self.hub.slots.lock().unwrap()[self.rank] = data.to_vec();
            self.hub.barrier.wait();
            let all = self.hub.slots.lock().unwrap().clone();
            self.hub.barrier.wait();
            all
        }
        fn broadcast_bytes(&self, root: usize, data: &mut Vec<u8>) {
            *data = self.all_gather_bytes(data).swap_remove(root);
        }
        fn sum_u64(&self, v: &mut [u64]) {
            let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            let all = self.all_gather_bytes(&b);
            for (i, x) in v.iter_mut().enumerate() {
                *x = all.iter().map(|r| u64::from_le_bytes(r[8 * i..8 * i + 8].try_into().unwrap())).sum();
            }
        }
        fn exchange_bytes(&self, dest: Option<usize>, data: &[u8], src: Option<usize>) -> Vec<u8> {
            if let Some(d) = dest {
                self.hub.mail.lock().unwrap().entry((self.rank, d)).or_default().push_back(data.to_vec());
                self.hub.arrived.notify_all();
            }
            let Some(s) = src else { return Vec::new() };
            let mut mail = self.hub.mail.lock().unwrap();
            loop {
                if let Some(m) = mail.get_mut(&(s, self.rank)).and_then(|q| q.pop_front()) {
                    return m;
                }
                mail = self.hub.arrived.wait(mail).unwrap();
            }
        }
    }

    /// A graphite plate with a tungsten insert in vacuum on an `n` grid (1 mm cells): a hot
    /// spot, matter and vacuum next to the slab faces (body surfaces along z cross them),
    /// planes of one material, of two, and of matter and vacuum.
    fn scene(n: [usize; 3]) -> (Grid, Vec<Material>, Vec<f64>, Vec<f64>, Vec<u16>) {
        let g = Grid::new([0.0; 3], [1e-3; 3], n);
        let mats = vec![library::graphite(), library::tungsten()];
        let (mut t, mut rho, mut mat) = (vec![300.0; g.cells()], vec![1.0; g.cells()], vec![VACUUM; g.cells()]);
        for c in 0..g.cells() {
            let [i, j, k] = g.ijk(c);
            let inside = i >= 1 && j + 1 < n[1] && k >= 1 && (k + 1 < n[2] || i > 3);
            if !inside {
                continue;
            }
            let m = usize::from(i >= 4 && j >= 3 && k % 3 == 1);
            mat[c] = m as u16;
            rho[c] = mats[m].density;
            let r2 = (i as f64 - 2.5).powi(2) + (j as f64 - 2.0).powi(2) + (k as f64 - 0.4 * n[2] as f64).powi(2);
            t[c] = 300.0 + 1400.0 * (-r2 / 4.0).exp();
        }
        (g, mats, t, rho, mat)
    }

    /// `f` run on `ranks` thread ranks of one [`Hub`], each with its communicator; the
    /// results in rank order.
    pub(crate) fn on_ranks<R: Send>(ranks: usize, f: impl Fn(&ThreadComm) -> R + Sync) -> Vec<R> {
        let hub = Hub::new(ranks);
        std::thread::scope(|sc| {
            let hs: Vec<_> = (0..ranks)
                .map(|r| {
                    let (hub, f) = (hub.clone(), &f);
                    sc.spawn(move || f(&ThreadComm { hub, rank: r }))
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        })
    }

    /// Steps of `dt` each: the fields after every step and the step infos.
    pub(crate) fn steps_one(g: &Grid, p: &ThermalParams, mats: &[Material], t0: &[f64], rho: &[f64], mat: &[u16], dts: &[f64]) -> (Vec<Vec<f64>>, Vec<StepInfo>) {
        let mut c = Conduction::new(g, p.clone()).unwrap();
        let mut t = t0.to_vec();
        let mut out = (vec![], vec![]);
        for &dt in dts {
            out.1.push(c.step(&mut t, rho, mat, mats, dt).unwrap());
            out.0.push(t.clone());
        }
        out
    }

    /// The same steps on `ranks` slab ranks (threads), every rank's replicated field.
    #[allow(clippy::type_complexity)]
    fn steps_slabs(ranks: usize, g: &Grid, p: &ThermalParams, mats: &[Material], t0: &[f64], rho: &[f64], mat: &[u16], dts: &[f64]) -> Vec<(Vec<Vec<f64>>, Vec<StepInfo>, Vec<Traffic>)> {
        on_ranks(ranks, |comm| {
            let mut s = SlabConduction::new(comm, g, p.clone()).unwrap();
            let mut t = t0.to_vec();
            let mut out = (vec![], vec![], vec![]);
            for &dt in dts {
                out.1.push(s.step_replicated(comm, &mut t, rho, mat, mats, dt).unwrap());
                out.0.push(t.clone());
                out.2.push(s.traffic);
            }
            out
        })
    }

    fn params(bc: Bc) -> ThermalParams {
        let mut p = ThermalParams::uniform(bc);
        p.domain[4] = Bc::Fixed { t: 320.0 };
        p
    }

    /// On one rank the slab driver is the serial step: the same temperatures bit for bit
    /// (the z lines' partitioned sweep of one block is the Thomas algorithm), the same
    /// passes and boundary loss, with Picard (k(T), Cp(T), radiation), the extrapolated
    /// first iterate of the later steps and body surfaces.
    #[test]
    fn one_slab_gives_the_serial_bits() {
        let (g, mats, t0, rho, mat) = scene([9, 7, 8]);
        let dts = [0.02, 0.03, 0.05, 0.05];
        let p = params(Bc::Radiative { emissivity: None, t_inf: 300.0 });
        let (one, i1) = steps_one(&g, &p, &mats, &t0, &rho, &mat, &dts);
        let mut s = SlabConduction::new(&crate::parallel::Serial, &g, p).unwrap();
        let mut t = t0.clone();
        for (k, &dt) in dts.iter().enumerate() {
            let i = s.step_replicated(&crate::parallel::Serial, &mut t, &rho, &mat, &mats, dt).unwrap();
            assert!(t.iter().zip(&one[k]).all(|(a, b)| a.to_bits() == b.to_bits()), "step {k}: temperatures differ");
            assert_eq!((i.iterations, i.boundary_loss.to_bits()), (i1[k].iterations, i1[k].boundary_loss.to_bits()), "step {k}");
            assert!(i.iterations > 1, "Picard iterated");
        }
        assert!(one[3].iter().zip(&t0).any(|(a, b)| (a - b).abs() > 10.0), "heat moved");
    }

    /// On 2, 3 and 4 ranks (threads), slabs down to one plane: every rank holds the same
    /// field, within 1e-12 of the largest temperature of one rank's after each step, with
    /// the same Picard passes and the energies within 1e-10; nonlinear (radiative, k(T),
    /// Cp(T)) and linear (constant k and Cp, convective) problems.
    #[test]
    fn slabs_match_one_rank_to_round_off() {
        let mut lin = library::copper();
        (lin.conductivity, lin.heat_capacity) = (Prop::Const(390.0), Prop::Const(385.0));
        for (n, ranks, bc, linear) in [
            ([9, 7, 12], 2, Bc::Radiative { emissivity: None, t_inf: 300.0 }, false),
            ([9, 7, 12], 3, Bc::Radiative { emissivity: Some(0.8), t_inf: 290.0 }, false),
            ([6, 5, 5], 4, Bc::Radiative { emissivity: None, t_inf: 300.0 }, false),
            ([6, 5, 4], 4, Bc::Convective { h: 5e3, t_inf: 300.0 }, true),
        ] {
            let (g, mut mats, t0, rho, mat) = scene(n);
            if linear {
                mats = vec![lin.clone(), lin.clone()];
            }
            let rho: Vec<f64> = rho.iter().zip(&mat).map(|(&r, &m)| if m == VACUUM { r } else { mats[m as usize].density }).collect();
            let dts = [0.02, 0.03, 0.05, 0.05];
            let p = params(bc);
            let (one, i1) = steps_one(&g, &p, &mats, &t0, &rho, &mat, &dts);
            let runs = steps_slabs(ranks, &g, &p, &mats, &t0, &rho, &mat, &dts);
            let tmax = one[0].iter().cloned().fold(0.0, f64::max);
            let mut worst = 0.0f64;
            for k in 0..dts.len() {
                for (r, (ts, is, tr)) in runs.iter().enumerate() {
                    assert!(ts[k].iter().zip(&runs[0].0[k]).all(|(a, b)| a.to_bits() == b.to_bits()), "{ranks} ranks, step {k}: rank {r}'s field differs from rank 0's");
                    let err = ts[k].iter().zip(&one[k]).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                    worst = worst.max(err / tmax);
                    assert!(err <= 1e-12 * tmax, "{ranks} ranks, step {k}: |ΔT| {err:e} K");
                    assert_eq!(is[k].iterations, i1[k].iterations, "{ranks} ranks, step {k}: passes");
                    assert_eq!(linear, is[k].iterations == 1);
                    for (a, b) in [(is[k].boundary_loss, i1[k].boundary_loss), (is[k].heat_change, i1[k].heat_change)] {
                        assert!((a - b).abs() <= 1e-10 * b.abs(), "{ranks} ranks, step {k}: energy {a:e} vs {b:e}");
                    }
                    // the volume of a step: ghost planes of Tⁿ, ρ, material and of the
                    // later passes' iterate; one gather per pass of 1 + 10 nx ny doubles
                    let pl = n[0] * n[1];
                    let nb = usize::from(r > 0) + usize::from(r + 1 < ranks);
                    assert_eq!(tr[k].halo_bytes, nb * pl * (18 + 8 * (is[k].iterations - 1)), "{ranks} ranks, step {k}: halo bytes");
                    assert_eq!(tr[k].passes, is[k].iterations);
                }
            }
            assert!(one[3].iter().zip(&t0).any(|(a, b)| (a - b).abs() > 10.0), "heat moved");
            eprintln!("{ranks} ranks on {n:?}: largest |ΔT| {worst:.2e} of the peak temperature");
        }
    }

    /// Bad input is the serial error on every rank (the first bad cell in rank order).
    #[test]
    fn bad_cells_are_the_same_error_on_every_rank() {
        let (g, mats, mut t0, rho, mat) = scene([6, 5, 6]);
        let c = g.idx(3, 2, 4);
        t0[c] = -1.0;
        let p = params(Bc::Insulated);
        let errs: Vec<String> = on_ranks(2, |comm| {
            let mut s = SlabConduction::new(comm, &g, p.clone()).unwrap();
            let mut t = t0.clone();
            let e = s.step_replicated(comm, &mut t, &rho, &mat, &mats, 0.01).unwrap_err();
            assert!(t.iter().zip(t0.iter()).all(|(a, b)| a.to_bits() == b.to_bits()), "t unchanged");
            e
        });
        assert_eq!(errs[0], errs[1]);
        assert!(errs[0].contains("temperature -1"), "{}", errs[0]);
    }
}
