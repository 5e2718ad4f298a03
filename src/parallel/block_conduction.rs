//! Implicit conduction on px × py × pz blocks (METHOD.md §5, FPIC3D §3; issue 9): the
//! Douglas–Gunn ADI step of [`crate::thermal::adi`] with every sweep along a cut axis
//! solved by the partitioned (parallel cyclic) sweep across the ranks of its line.
//!
//! Rank r = bx + px (by + py bz) owns the box `block_range` of the decomposition along
//! each axis (the boxes of `parallel::block`, the hydro's) and holds one ghost layer of
//! cells on each face with a neighbour (the 7-point stencil needs faces only: no edges or
//! corners). Per step the ghost faces of Tⁿ and the material are exchanged (10 bytes a
//! face cell), per Picard pass those of the iterate (8 bytes), so that every rank has k at
//! the iterate on both sides of its faces.
//!
//! Per pass, each rank on its box: the iterate (Tⁿ, the extrapolation Tⁿ + f (Tⁿ − Tⁿ⁻¹)
//! or the relaxed Picard array), k at T* = Tⁿ + θ (T⁽ᵐ⁾ − Tⁿ), the chord ρCp, the surface
//! resistances, the harmonic face conductances, the domain-face and body-surface
//! conductances, the right-hand side Δt (A Tⁿ + b) — the serial formulas, cell by cell —
//! then the x, y and z sweeps (C − θΔt A_a) Δ_a = C Δ_{a−1}. A sweep along an axis that is
//! not cut is the Thomas algorithm on the rank's lines; along a cut axis every line of
//! the box is eliminated at once ([`super::sweep::Batch`], the lines interleaved), the
//! summaries (1 + 10 per line doubles) are gathered around the ring of the ranks of the
//! line (P_a − 1 shifts of `exchange_bytes`), each rank solves the interface system of
//! order P_a − 1 of its lines (Gaussian elimination with pivoting, the same data on every
//! rank of the line, so the same bits) and back-substitutes. A flag or-ed over all ranks
//! after each sweep makes a failed elimination the error of every rank.
//!
//! The Picard control (tolerance, under-relaxation, acceptance, the extrapolated first
//! iterate and when the history is dropped) is the serial step's on global reductions
//! (added in rank order). What is exact: the per-cell arithmetic is the serial formulas;
//! the cut sweeps differ from Thomas at round-off, the energy sums are added in another
//! order, and the serial solver's vector kernels for tables with uniform knots may round
//! differently from the scalar lookups here: T agrees with one rank to round-off (tested).
//! One thread per rank (no rayon inside a box).

use super::block::Blocks;
use super::conduction::{cell_error, counted_any, counted_reduce, nan_max, Fold, GatherCount};
use super::sweep::{Batch, LANE_SUMMARY};
use super::Comm;
use crate::grid::Grid;
use crate::material::{Material, Prop};
use crate::thermal::adi::slab::{slab_extrapolate, slab_surface_g};
use crate::thermal::adi::{harmonic_g, BoundaryCondition, PicardControl, StepInfo, ThermalParams};
use crate::thermal::{check_cells, PropEval, ThermalProps, VACUUM};

/// What one rank sent in the last step (bytes; a collective counted once per call).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BlockTraffic {
    /// Ghost faces to the neighbours (Tⁿ and material per step, the iterate per pass).
    pub halo_bytes: usize,
    /// Interface summaries of the cut sweeps, sent around the lines' rings.
    pub line_bytes: usize,
    /// This rank's part of the all-gathers (reductions, flags, and for a replicated field
    /// its box of the result).
    pub gather_bytes: usize,
    pub collectives: usize,
    pub passes: usize,
}

impl GatherCount for BlockTraffic {
    fn gathered(&mut self, bytes: usize) {
        self.gather_bytes += bytes;
        self.collectives += 1;
    }
}

/// The conduction of one rank's box.
pub struct BlockConduction {
    rank: usize,
    ranks: usize,
    dims: [usize; 3],
    coords: [usize; 3],
    /// The whole grid's cells and spacing, the cell volume.
    n: [usize; 3],
    dx: [f64; 3],
    vol: f64,
    params: ThermalParams,
    /// Own cells in whole-grid indices, and their counts per axis.
    lo: [usize; 3],
    o: [usize; 3],
    /// Neighbours along each axis (lower, upper), and the ranks of the line along each
    /// axis through this box (in position order).
    nb: [[Option<usize>; 2]; 3],
    line: [Vec<usize>; 3],
    /// The boxes of every rank (for the replicated gather).
    blocks: Blocks,
    // Extended arrays: the box with one layer all round (own cell (i, j, k) at (i+1, j+1, k+1)).
    te: Vec<f64>,
    me: Vec<u16>,
    ge: Vec<f64>,
    ke: Vec<f64>,
    // Own arrays (x fastest).
    cap: Vec<f64>,
    rs: Vec<f64>,
    h_old: Vec<f64>,
    t_old: Vec<f64>,
    guess: Vec<f64>,
    w: Vec<f64>,
    last_mat: Vec<u16>,
    /// The field the last step returned (own cells), to tell whether the caller changed it.
    returned: Vec<f64>,
    /// Per axis: face conductances (o[a] + 1 faces × lanes, face f below own position f),
    /// body-surface conductances (position-major, lanes), domain faces (−, + per lane).
    gf: [Vec<f64>; 3],
    bb: [Vec<f64>; 3],
    fd: [[Vec<f64>; 2]; 3],
    /// Index tables (no divisions in the loops): own cell → extended index; per axis the
    /// own-cell stride of a position and the offset of each lane.
    ext_idx: Vec<usize>,
    stride: [usize; 3],
    lane_off: [Vec<usize>; 3],
    props: Vec<ThermalProps>,
    props_src: Vec<[Prop; 3]>,
    history: bool,
    prev_dt: f64,
    batch: Batch,
    row: Vec<f64>,
    bufs: [Vec<u8>; 4],
    pub traffic: BlockTraffic,
}

/// Where a pass takes its iterate.
#[derive(Clone, Copy, PartialEq)]
enum It {
    Start,
    Extrapolate(f64),
    Array,
}

/// Phase 2 of the partitioned sweep of `m` lines cut over the ranks `line` (in position
/// order; this rank at `pos`) after this rank's forward elimination `fwd` of `batch`: the
/// summaries gathered around the ring of the line's ranks (P − 1 shifts, each rank
/// sending its current summary on and receiving the one of the rank s places below at
/// shift s), then the interface values of the lines ([`Batch::interface`]). Every rank of
/// the line joins the ring, one whose elimination failed with a NaN header, so all of
/// them return the error. `sent` counts the bytes this rank sent.
pub fn ring_interface(comm: &dyn Comm, line: &[usize], pos: usize, m: usize, batch: &mut Batch, fwd: Result<(), String>, sent: &mut usize) -> Result<(), String> {
    let pa = line.len();
    let mut mine: Vec<u8> = Vec::with_capacity(8 * (1 + LANE_SUMMARY * m));
    match &fwd {
        Ok(()) => {
            mine.extend_from_slice(&(batch.interior_rows() as f64).to_le_bytes());
            for v in batch.summary() {
                mine.extend_from_slice(&v.to_le_bytes());
            }
        }
        Err(_) => mine.extend_from_slice(&f64::NAN.to_le_bytes()),
    }
    let (dest, src) = (line[(pos + 1) % pa], line[(pos + pa - 1) % pa]);
    let mut parts: Vec<Vec<u8>> = vec![Vec::new(); pa];
    parts[pos] = mine.clone();
    let mut cur = mine;
    for s in 1..pa {
        let got = comm.exchange_bytes(Some(dest), &cur, Some(src));
        *sent += cur.len();
        parts[(pos + pa - s) % pa] = got.clone();
        cur = got;
    }
    fwd?;
    let vals: Vec<Vec<f64>> = parts.iter().map(|b| f64s(b).collect()).collect();
    let mut ranks = Vec::with_capacity(pa);
    for (s, v) in vals.iter().enumerate() {
        match v.first() {
            Some(h) if h.is_finite() && v.len() == 1 + LANE_SUMMARY * m => ranks.push((*h as usize, &v[1..])),
            _ => return Err(format!("partitioned sweep: rank {} of the line failed its elimination", line[s])),
        }
    }
    batch.interface(&ranks, 0)
}

fn f64s(b: &[u8]) -> impl Iterator<Item = f64> + '_ {
    b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
}

impl BlockConduction {
    /// The box of rank `comm.rank()` of the decomposition `dims` of `grid` (a box of at
    /// least one cell per axis).
    pub fn new(comm: &dyn Comm, grid: &Grid, dims: [usize; 3], params: ThermalParams) -> Result<BlockConduction, String> {
        let (r, p) = (comm.rank(), comm.size());
        if dims.iter().product::<usize>() != p || dims.contains(&0) {
            return Err(format!("block conduction: {} x {} x {} blocks for {p} ranks", dims[0], dims[1], dims[2]));
        }
        for a in 0..3 {
            if grid.n[a] < dims[a] {
                return Err(format!("block conduction: {} cells along {} for {} blocks", grid.n[a], ["x", "y", "z"][a], dims[a]));
            }
            if dims[a] > 1 && grid.boundary[a] == crate::grid::Boundary::Periodic {
                return Err(format!("block conduction: {} is periodic and cannot be cut", ["x", "y", "z"][a]));
            }
        }
        // check the parameters as the serial solver does
        crate::thermal::adi::Conduction::new(&Grid::new(grid.origin, grid.dx, [1, 1, 1]), params.clone())?;
        let blocks = Blocks::new(grid, dims, 1);
        let b = blocks.blocks[r];
        let lo = b.lo;
        let o: [usize; 3] = std::array::from_fn(|a| b.hi[a] - b.lo[a]);
        let nb = std::array::from_fn(|a| blocks.neighbours(r, a));
        let line = std::array::from_fn(|a| {
            (0..dims[a])
                .map(|k| {
                    let mut c = b.coords;
                    c[a] = k;
                    blocks.rank(c)
                })
                .collect()
        });
        let ne = (o[0] + 2) * (o[1] + 2) * (o[2] + 2);
        let no = o[0] * o[1] * o[2];
        let lanes = |a: usize| no / o[a];
        let [ox, oy, oz] = o;
        let mut ext_idx = Vec::with_capacity(no);
        for k in 0..oz {
            for j in 0..oy {
                ext_idx.extend((0..ox).map(|i| (i + 1) + (ox + 2) * ((j + 1) + (oy + 2) * (k + 1))));
            }
        }
        let lane_off = [
            (0..oy * oz).map(|l| ox * l).collect(),
            (0..ox * oz).map(|l| (l % ox) + ox * oy * (l / ox)).collect(),
            (0..ox * oy).collect(),
        ];
        Ok(BlockConduction {
            rank: r,
            ranks: p,
            dims,
            coords: b.coords,
            n: grid.n,
            dx: grid.dx,
            vol: grid.cell_volume(),
            params,
            lo,
            o,
            nb,
            line,
            blocks,
            te: vec![0.0; ne],
            me: vec![VACUUM; ne],
            ge: vec![0.0; ne],
            ke: vec![0.0; ne],
            cap: vec![1.0; no],
            rs: vec![0.0; no],
            h_old: vec![0.0; no],
            t_old: vec![0.0; no],
            guess: vec![0.0; no],
            w: vec![0.0; no],
            last_mat: vec![VACUUM; no],
            returned: vec![f64::NAN; no],
            gf: std::array::from_fn(|a| vec![0.0; (o[a] + 1) * lanes(a)]),
            bb: std::array::from_fn(|a| vec![0.0; no.max(lanes(a))]),
            fd: std::array::from_fn(|a| [vec![0.0; lanes(a)], vec![0.0; lanes(a)]]),
            ext_idx,
            stride: [1, ox, ox * oy],
            lane_off,
            props: vec![],
            props_src: vec![],
            history: false,
            prev_dt: 0.0,
            batch: Batch::default(),
            row: vec![],
            bufs: Default::default(),
            traffic: BlockTraffic::default(),
        })
    }

    /// The decomposition and this rank's box (whole-grid cell ranges per axis).
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    pub fn own(&self) -> [std::ops::Range<usize>; 3] {
        std::array::from_fn(|a| self.lo[a]..self.lo[a] + self.o[a])
    }

    /// Bytes this rank holds in its arrays (the box and its ghost layer; the
    /// replicated field of [`BlockConduction::step_replicated`] not counted).
    pub fn memory_bytes(&self) -> usize {
        let f = |v: &Vec<f64>| 8 * v.len();
        let ext = f(&self.te) + f(&self.ge) + f(&self.ke) + 2 * self.me.len();
        let own = [&self.cap, &self.rs, &self.h_old, &self.t_old, &self.guess, &self.w, &self.returned].iter().map(|v| f(v)).sum::<usize>() + 2 * self.last_mat.len() + 8 * self.ext_idx.len();
        let faces: usize = self.gf.iter().chain(&self.bb).map(f).sum::<usize>() + self.fd.iter().flatten().map(f).sum::<usize>();
        // the batch: forward coefficients and three affine forms of every line
        ext + own + faces + 4 * 8 * self.w.len()
    }

    #[inline(always)]
    fn ei(&self, i: usize, j: usize, k: usize) -> usize {
        i + (self.o[0] + 2) * (j + (self.o[1] + 2) * k)
    }
    #[inline(always)]
    fn oi(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.o[0] * (j + self.o[1] * k)
    }
    /// Own cell of position q, lane l of the lines along axis a.
    #[inline(always)]
    fn cell(&self, a: usize, q: usize, l: usize) -> usize {
        q * self.stride[a] + self.lane_off[a][l]
    }
    /// Extended index of own cell c.
    #[inline(always)]
    fn ext_of(&self, c: usize) -> usize {
        self.ext_idx[c]
    }

    /// [`crate::thermal::adi::Conduction::step`] on the whole, replicated field: each rank
    /// steps its box, then every rank's box is gathered into `t` on every rank.
    pub fn step_replicated(&mut self, comm: &dyn Comm, t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        let g = Grid::new([0.0; 3], self.dx, self.n);
        let nc = g.cells();
        // the serial input check on the whole field (every rank holds it: the same error)
        check_cells(nc, t, rho, mat, materials.len())?;
        let own = self.own();
        let mut idx = Vec::with_capacity(self.w.len());
        for k in own[2].clone() {
            for j in own[1].clone() {
                idx.extend(own[0].clone().map(|i| g.idx(i, j, k)));
            }
        }
        let mut mine: Vec<f64> = idx.iter().map(|&c| t[c]).collect();
        let r: Vec<f64> = idx.iter().map(|&c| rho[c]).collect();
        let m: Vec<u16> = idx.iter().map(|&c| mat[c]).collect();
        let info = self.step_own(comm, &mut mine, &r, &m, materials, dt)?;
        if self.ranks == 1 {
            for (&c, &v) in idx.iter().zip(&mine) {
                t[c] = v;
            }
            return Ok(info);
        }
        let bytes: Vec<u8> = mine.iter().flat_map(|v| v.to_le_bytes()).collect();
        let all = comm.all_gather_bytes(&bytes);
        self.traffic.gather_bytes += bytes.len();
        self.traffic.collectives += 1;
        for (s, b) in all.iter().enumerate() {
            let bl = &self.blocks.blocks[s];
            let cells = (0..3).map(|a| bl.hi[a] - bl.lo[a]).product::<usize>();
            if b.len() != 8 * cells {
                return Err(format!("block conduction: rank {s} sent {} bytes for {cells} cells", b.len()));
            }
            let mut it = f64s(b);
            for k in bl.lo[2]..bl.hi[2] {
                for j in bl.lo[1]..bl.hi[1] {
                    for i in bl.lo[0]..bl.hi[0] {
                        t[g.idx(i, j, k)] = it.next().unwrap_or(f64::NAN);
                    }
                }
            }
        }
        Ok(info)
    }

    /// One step of the rank's own cells (`t`, `rho`, `mat`: the box, x fastest; `t`
    /// advanced by `dt` in place in the matter cells). Every rank must call it with the
    /// same `materials` and `dt`; errors are the same on every rank and leave `t` unchanged.
    pub fn step_own(&mut self, comm: &dyn Comm, t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        let no = self.w.len();
        if t.len() != no || rho.len() != no || mat.len() != no {
            return Err(format!("block conduction: {} / {} / {} values for the {no} cells of the box", t.len(), rho.len(), mat.len()));
        }
        if comm.rank() != self.rank || comm.size() != self.ranks {
            return Err(format!("block conduction: built for rank {} of {}, stepped on rank {} of {}", self.rank, self.ranks, comm.rank(), comm.size()));
        }
        if !(dt > 0.0) || !dt.is_finite() {
            return Err(format!("thermal step dt = {dt} s must be > 0"));
        }
        self.traffic = BlockTraffic::default();
        // property tables (the history is dropped when the materials changed)
        let same_props = self.props_src.len() == materials.len() && self.props_src.iter().zip(materials).all(|(s, m)| s[0] == m.conductivity && s[1] == m.heat_capacity && s[2] == m.emissivity);
        if !same_props {
            self.props = ThermalProps::all(materials)?;
            self.props_src = materials.iter().map(|m| [m.conductivity.clone(), m.heat_capacity.clone(), m.emissivity.clone()]).collect();
            self.history = false;
        }
        // the materials (classification of the serial step) and the input check
        let nmat = materials.len();
        let (mut bad, mut nonlin, mut vac, mut same_mat, mut same_t) = (false, false, false, true, true);
        for c in 0..no {
            let m = mat[c];
            same_mat &= m == self.last_mat[c];
            same_t &= t[c] == self.returned[c];
            if m == VACUUM {
                vac = true;
                continue;
            }
            match self.props.get(m as usize) {
                None => bad = true,
                Some(p) => {
                    nonlin |= !(p.k.is_const() && p.cp.is_const());
                    bad |= !(rho[c] > 0.0 && rho[c].is_finite() && t[c] > 0.0 && t[c].is_finite());
                }
            }
        }
        let [bad, nonlin, has_vacuum, other_mat, changed] = self.any(comm, [bad, nonlin, vac, !same_mat, !same_t]);
        if bad {
            return Err(self.cell_error(comm, t, rho, mat, nmat));
        }
        let radiative = [self.params.surface].iter().chain(&self.params.domain).any(|b| matches!(b, BoundaryCondition::Radiative { .. }));
        let mut hist = self.history && !other_mat;
        let f = if hist { dt / self.prev_dt } else { 0.0 };
        self.history = false;
        if hist && changed {
            hist = false;
        }
        if !hist {
            for c in 0..no {
                self.h_old[c] = if mat[c] == VACUUM { 0.0 } else { self.props[mat[c] as usize].cp.integral(t[c]) };
            }
            self.last_mat.copy_from_slice(mat);
        }
        let linear = !radiative && !nonlin;
        let surface = has_vacuum && self.params.surface != BoundaryCondition::Insulated;
        let maxit = if linear { 1 } else { self.params.max_iterations };
        // Tⁿ and the material into the extended arrays, their ghost faces exchanged
        for c in 0..no {
            let e = self.ext_of(c);
            self.te[e] = t[c];
            self.me[e] = mat[c];
        }
        self.exchange(comm, true);
        let mut info = StepInfo::default();
        let mut loss = 0.0;
        let mut picard = PicardControl::new(maxit, self.params.picard_tol);
        let mut relax = None;
        for it in 1..=maxit {
            let first = it == 1;
            let src = match (first, hist) {
                (false, _) => It::Array,
                (true, true) => It::Extrapolate(f),
                (true, false) => It::Start,
            };
            if let Some(om) = relax {
                for c in 0..no {
                    self.guess[c] += om * (self.w[c] - self.guess[c]);
                }
            }
            // the iterate of the own cells, its ghost faces exchanged
            for c in 0..no {
                let t0 = t[c];
                let g = match src {
                    It::Start => t0,
                    It::Extrapolate(f) => slab_extrapolate(t0, self.t_old[c], f),
                    It::Array => self.guess[c],
                };
                let e = self.ext_of(c);
                self.ge[e] = g;
            }
            self.exchange(comm, false);
            let (lsum, rhs_ok) = self.coefficients(rho, dt, surface, has_vacuum);
            debug_assert!(rhs_ok);
            // the three sweeps: Δ₁ (rhs as is), Δ₂ = sweep(C Δ₁), Δ₃ = sweep(C Δ₂)
            let mut e_sw = [0.0; 3];
            for a in 0..3 {
                let r = self.sweep(comm, a, dt, a > 0);
                let err = r.as_ref().err().cloned();
                let [failed] = self.any(comm, [err.is_some()]);
                if failed {
                    return Err(err.unwrap_or_else(|| "block conduction: an elimination failed on another rank".into()));
                }
                e_sw[a] = r.unwrap_or(0.0);
            }
            // w := Tⁿ + Δ₃, its change against the iterate, the first pass's stores
            let mut change = 0.0f64;
            for c in 0..no {
                let e = self.ext_of(c);
                let (t0, g) = (t[c], self.ge[e]);
                let v = t0 + self.w[c];
                self.w[c] = v;
                change = nan_max(change, (v - g).abs());
                if first {
                    self.t_old[c] = t0;
                    if maxit > 1 {
                        self.guess[c] = g;
                    }
                }
            }
            let [loss_rate, e, change] = self.reduce(comm, [lsum, e_sw[0] + e_sw[1] + e_sw[2], change], [Fold::Sum, Fold::Sum, Fold::MaxNan]);
            self.traffic.passes = it;
            loss = self.vol * dt * (loss_rate + self.params.theta * e);
            info.source_energy = 0.0;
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
        // acceptance: (min T, max T, Σ ρ ΔH) over the own matter cells
        let (mut lo, mut hi, mut dh) = (f64::INFINITY, 0.0f64, 0.0);
        let mut hnew = vec![0.0; no];
        for c in 0..no {
            let m = mat[c];
            if m == VACUUM {
                continue;
            }
            let x = self.w[c];
            lo = lo.min(x);
            hi = hi.max(x);
            let hn = self.props[m as usize].cp.integral(x);
            dh += rho[c] * (hn - self.h_old[c]);
            hnew[c] = hn;
        }
        let [tmin, tmax, dh] = self.reduce(comm, [lo, hi, dh], [Fold::Min, Fold::Max, Fold::Sum]);
        if !(tmin > 0.0) {
            return Err(format!("thermal step gave a non-positive temperature {tmin} K (dt = {dt:e} s)"));
        }
        for c in 0..no {
            if mat[c] != VACUUM {
                t[c] = self.w[c];
                self.h_old[c] = hnew[c];
            }
        }
        self.returned.copy_from_slice(t);
        self.history = true;
        self.prev_dt = dt;
        info.heat_change = dh * self.vol;
        info.boundary_loss = loss;
        info.balance_residual = info.heat_change - (info.source_energy - info.boundary_loss);
        info.max_temperature = tmax;
        Ok(info)
    }

    /// k at the iterate on the box and its ghosts; on the own cells the chord heat
    /// capacity, the surface resistances, the face, domain-face and body-surface
    /// conductances and the right-hand side Δt (A Tⁿ + b) into `w`, in the serial
    /// solver's order of terms. Returns (Σ G (T − T_amb) over the boundary faces, true).
    fn coefficients(&mut self, rho: &[f64], dt: f64, surface: bool, has_vacuum: bool) -> (f64, bool) {
        let theta = self.params.theta;
        let [ox, oy, oz] = self.o;
        // k at T* on every filled cell of the extended box (ghosts of a domain face stay 0)
        for e in 0..self.ke.len() {
            let m = self.me[e];
            self.ke[e] = if m == VACUUM {
                0.0
            } else {
                let t0 = self.te[e];
                self.props[m as usize].k.at(t0 + theta * (self.ge[e] - t0))
            };
        }
        let sbc = self.params.surface;
        let no = self.w.len();
        for c in 0..no {
            let e = self.ext_of(c);
            let m = self.me[e];
            if m == VACUUM {
                self.cap[c] = 1.0;
                self.rs[c] = 0.0;
                continue;
            }
            let pr = &self.props[m as usize];
            let (t0, g) = (self.te[e], self.ge[e]);
            let tm = t0 + theta * (g - t0);
            let d = g - t0;
            self.cap[c] = rho[c]
                * match &pr.cp {
                    PropEval::Const(v) => *v,
                    cp if d.abs() > 1e-9 * (1.0 + t0.abs()) => (cp.integral(g) - self.h_old[c]) / d,
                    cp => cp.at(t0 + 0.5 * d),
                };
            if surface {
                self.rs[c] = sbc.resistance(tm, pr.eps.at(tm));
            }
        }
        let inv: [f64; 3] = std::array::from_fn(|a| 1.0 / (self.dx[a] * self.dx[a]));
        let strides = [1, ox + 2, (ox + 2) * (oy + 2)];
        // face conductances along each axis (0 on a domain face)
        for a in 0..3 {
            let m = no / self.o[a];
            for f in 0..=self.o[a] {
                let gpos = self.lo[a] + f; // whole-grid index of the cell above face f
                let inside = gpos >= 1 && gpos < self.n[a];
                for l in 0..m {
                    // the own cell of lane l at position f (or f − 1 for the last face)
                    let q = f.min(self.o[a] - 1);
                    let e = self.ext_of(self.cell(a, q, l));
                    let (lo_e, hi_e) = if f < self.o[a] { (e - strides[a], e) } else { (e, e + strides[a]) };
                    self.gf[a][f * m + l] = if inside { harmonic_g(self.ke[lo_e], self.ke[hi_e], inv[a]) } else { 0.0 };
                }
            }
        }
        // domain faces (−, + of each axis) per lane, for the own cells on them
        for a in 0..3 {
            let m = no / self.o[a];
            for side in 0..2 {
                let at_face = if side == 0 { self.lo[a] == 0 } else { self.lo[a] + self.o[a] == self.n[a] };
                let bc = self.params.domain[2 * a + side];
                let q = if side == 0 { 0 } else { self.o[a] - 1 };
                for l in 0..m {
                    let e = self.ext_of(self.cell(a, q, l));
                    let mm = self.me[e];
                    self.fd[a][side][l] = if !at_face || bc == BoundaryCondition::Insulated || mm == VACUUM {
                        0.0
                    } else {
                        let pr = &self.props[mm as usize];
                        let t0 = self.te[e];
                        let tm = t0 + theta * (self.ge[e] - t0);
                        slab_surface_g(self.ke[e], bc.resistance(tm, pr.eps.at(tm)), self.dx[a])
                    };
                }
            }
        }
        let amb: [f64; 6] = std::array::from_fn(|f| self.params.domain[f].ambient());
        let samb = sbc.ambient();
        let mut lsum = 0.0;
        for k in 0..oz {
            for j in 0..oy {
                for i in 0..ox {
                    let c = self.oi(i, j, k);
                    let e = self.ei(i + 1, j + 1, k + 1);
                    let gp = [self.lo[0] + i, self.lo[1] + j, self.lo[2] + k];
                    let pos = [i, j, k];
                    let lane = [j + oy * k, i + ox * k, i + ox * j];
                    let tc = self.te[e];
                    // x faces: the upper first, then the lower (the serial order); y, z: lower, upper
                    let mut acc = 0.0;
                    for a in 0..3 {
                        let m = no / self.o[a];
                        let (gl, gu) = (self.gf[a][pos[a] * m + lane[a]], self.gf[a][(pos[a] + 1) * m + lane[a]]);
                        let (has_l, has_u) = (gp[a] > 0, gp[a] + 1 < self.n[a]);
                        let (tl, tu) = (self.te[e - strides[a]], self.te[e + strides[a]]);
                        if a == 0 {
                            acc = if has_u { gu * (tu - tc) } else { 0.0 };
                            if has_l {
                                acc += gl * (tl - tc);
                            }
                        } else {
                            if has_l {
                                acc += gl * (tl - tc);
                            }
                            if has_u {
                                acc += gu * (tu - tc);
                            }
                        }
                    }
                    // domain faces, −x +x −y +y −z +z
                    for a in 0..3 {
                        for side in 0..2 {
                            let on = if side == 0 { gp[a] == 0 } else { gp[a] + 1 == self.n[a] };
                            if on {
                                let gb = self.fd[a][side][lane[a]];
                                acc += gb * (amb[2 * a + side] - tc);
                                lsum += gb * (tc - amb[2 * a + side]);
                            }
                        }
                    }
                    // body surfaces: faces of a matter cell towards vacuum inside the domain
                    if surface {
                        let kc = self.ke[e];
                        let mut bsum = [0.0; 3];
                        if kc != 0.0 {
                            for a in 0..3 {
                                let sg = slab_surface_g(kc, self.rs[c], self.dx[a]);
                                if gp[a] > 0 && self.ke[e - strides[a]] == 0.0 {
                                    bsum[a] += sg;
                                }
                                if gp[a] + 1 < self.n[a] && self.ke[e + strides[a]] == 0.0 {
                                    bsum[a] += sg;
                                }
                            }
                            let b = bsum[0] + bsum[1] + bsum[2];
                            acc += b * (samb - tc);
                            lsum += b * (tc - samb);
                        }
                        for a in 0..3 {
                            let m = no / self.o[a];
                            self.bb[a][pos[a] * m + lane[a]] = bsum[a];
                        }
                    }
                    let vacc = has_vacuum && self.me[e] == VACUUM;
                    self.w[c] = if vacc { 0.0 } else { dt * (acc + 0.0) };
                }
            }
        }
        if !surface {
            for b in &mut self.bb {
                b.fill(0.0);
            }
        }
        (lsum, true)
    }

    /// The sweep along axis `a` on `w` in place: (C − θΔt A_a) x = w (`mul`: C w), the
    /// partitioned solve across the line's ranks when `a` is cut. Returns Σ B x per volume.
    fn sweep(&mut self, comm: &dyn Comm, a: usize, dt: f64, mul: bool) -> Result<f64, String> {
        let tdt = self.params.theta * dt;
        let n = self.o[a];
        let m = self.w.len() / n;
        let (pos, pa) = (self.coords[a], self.dims[a]);
        let (glob_lo, glob_hi) = (self.lo[a] == 0, self.lo[a] + n == self.n[a]);
        let mut batch = std::mem::take(&mut self.batch);
        let bnd = |s: &Self, q: usize, l: usize| -> f64 {
            let mut b = s.bb[a][q * m + l];
            if q == 0 && glob_lo {
                b += s.fd[a][0][l];
            }
            if q + 1 == n && glob_hi {
                b += s.fd[a][1][l];
            }
            b
        };
        let fwd = {
            let s = &*self;
            batch.forward(pos, pa, n, m, |q, ra, rb, rc, rd| {
                let (gl, gu) = (&s.gf[a][q * m..(q + 1) * m], &s.gf[a][(q + 1) * m..(q + 2) * m]);
                for l in 0..m {
                    let c = s.cell(a, q, l);
                    let cc = s.cap[c];
                    let (glo, ghi) = (gl[l], gu[l]);
                    ra[l] = -tdt * glo;
                    rc[l] = -tdt * ghi;
                    rb[l] = cc + tdt * (glo + ghi + bnd(s, q, l));
                    rd[l] = if mul { s.w[c] * cc } else { s.w[c] };
                }
            })
        };
        let res = if pa > 1 { ring_interface(comm, &self.line[a], pos, m, &mut batch, fwd, &mut self.traffic.line_bytes) } else { fwd };
        if let Err(e) = res {
            self.batch = batch;
            return Err(e);
        }
        let mut row = std::mem::take(&mut self.row);
        row.resize(m, 0.0);
        let mut e = 0.0;
        for q in (0..n).rev() {
            batch.back(q, &mut row);
            for l in 0..m {
                e += bnd(self, q, l) * row[l];
                let c = self.cell(a, q, l);
                self.w[c] = row[l];
            }
        }
        self.row = row;
        self.batch = batch;
        Ok(e)
    }

    /// Exchange the ghost faces with the neighbours along each axis: Tⁿ and the material
    /// (`fields`), else the iterate.
    fn exchange(&mut self, comm: &dyn Comm, fields: bool) {
        let [ox, oy, oz] = self.o;
        for a in 0..3 {
            let [lower, upper] = self.nb[a];
            if lower.is_none() && upper.is_none() {
                continue;
            }
            let m = ox * oy * oz / self.o[a];
            let face = |s: &Self, layer: usize, l: usize| -> usize {
                // extended index of lane l at extended layer `layer` along a
                let (u, v) = match a {
                    0 => (l % oy, l / oy),
                    1 => (l % ox, l / ox),
                    _ => (l % ox, l / ox),
                };
                match a {
                    0 => s.ei(layer, u + 1, v + 1),
                    1 => s.ei(u + 1, layer, v + 1),
                    _ => s.ei(u + 1, v + 1, layer),
                }
            };
            let [mut tl, mut tu, mut fl, mut fu] = std::mem::take(&mut self.bufs);
            for (b, layer, on) in [(&mut tl, 1, lower.is_some()), (&mut tu, self.o[a], upper.is_some())] {
                b.clear();
                if !on {
                    continue;
                }
                for l in 0..m {
                    let e = face(self, layer, l);
                    if fields {
                        b.extend_from_slice(&self.te[e].to_le_bytes());
                        b.extend_from_slice(&self.me[e].to_le_bytes());
                    } else {
                        b.extend_from_slice(&self.ge[e].to_le_bytes());
                    }
                }
            }
            comm.neighbour_exchange(lower, &tl, upper, &tu, &mut fl, &mut fu);
            self.traffic.halo_bytes += tl.len() + tu.len();
            let per = if fields { 10 } else { 8 };
            for (b, layer) in [(&fl, 0), (&fu, self.o[a] + 1)] {
                if b.len() != per * m {
                    continue;
                }
                for l in 0..m {
                    let e = face(self, layer, l);
                    let x = &b[per * l..per * (l + 1)];
                    if fields {
                        self.te[e] = f64::from_le_bytes(x[..8].try_into().unwrap_or([0; 8]));
                        self.me[e] = u16::from_le_bytes(x[8..10].try_into().unwrap_or([0; 2]));
                    } else {
                        self.ge[e] = f64::from_le_bytes(x[..8].try_into().unwrap_or([0; 8]));
                    }
                }
            }
            self.bufs = [tl, tu, fl, fu];
        }
    }

    /// Flags or-ed over the ranks ([`counted_any`]).
    fn any<const N: usize>(&mut self, comm: &dyn Comm, f: [bool; N]) -> [bool; N] {
        counted_any(&mut self.traffic, self.ranks, comm, f)
    }

    /// Values combined over the ranks in rank order ([`counted_reduce`]).
    fn reduce<const N: usize>(&mut self, comm: &dyn Comm, v: [f64; N], how: [Fold; N]) -> [f64; N] {
        counted_reduce(&mut self.traffic, self.ranks, comm, v, how)
    }

    /// [`cell_error`] with this box's first cell (counted in the box).
    fn cell_error(&mut self, comm: &dyn Comm, t: &[f64], rho: &[f64], mat: &[u16], nmat: usize) -> String {
        cell_error(comm, self.ranks, t, rho, mat, nmat, &format!("cell {:?}", self.lo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::library;
    use crate::parallel::conduction::tests::{on_ranks, steps_one, Hub, ThreadComm};
    use crate::thermal::adi::{BoundaryCondition as Bc, Conduction};
    use crate::thermal::tridiag;

    /// A graphite plate with a tungsten insert in vacuum on an `n` grid (1 mm cells), a hot
    /// spot off centre: matter and vacuum next to every block face, body surfaces along
    /// x, y and z crossing them, cells of one material and of two.
    fn scene(n: [usize; 3]) -> (Grid, Vec<Material>, Vec<f64>, Vec<f64>, Vec<u16>) {
        let g = Grid::new([0.0; 3], [1e-3; 3], n);
        let mats = vec![library::graphite(), library::tungsten()];
        let (mut t, mut rho, mut mat) = (vec![300.0; g.cells()], vec![1.0; g.cells()], vec![VACUUM; g.cells()]);
        for c in 0..g.cells() {
            let [i, j, k] = g.ijk(c);
            let inside = i >= 1 && j + 1 < n[1] && k >= 1 && (k + 1 < n[2] || i > 3) && (j != n[1] / 2 || i + 2 < n[0]);
            if !inside {
                continue;
            }
            let m = usize::from(i >= n[0] / 2 && j >= 3 && k % 3 == 1);
            mat[c] = m as u16;
            rho[c] = mats[m].density;
            let r2 = (i as f64 - 0.45 * n[0] as f64).powi(2) + (j as f64 - 0.55 * n[1] as f64).powi(2) + (k as f64 - 0.4 * n[2] as f64).powi(2);
            t[c] = 300.0 + 1400.0 * (-r2 / 5.0).exp();
        }
        (g, mats, t, rho, mat)
    }

    fn params(bc: Bc) -> ThermalParams {
        let mut p = ThermalParams::uniform(bc);
        p.domain[4] = Bc::Fixed { t: 320.0 };
        p.domain[1] = Bc::Convective { h: 2e3, t_inf: 310.0 };
        p
    }

    #[allow(clippy::type_complexity)]
    fn run_blocks(dims: [usize; 3], g: &Grid, p: &ThermalParams, mats: &[Material], t0: &[f64], rho: &[f64], mat: &[u16], dts: &[f64]) -> Vec<(Vec<Vec<f64>>, Vec<StepInfo>, Vec<BlockTraffic>)> {
        let ranks: usize = dims.iter().product();
        on_ranks(ranks, |comm| {
            let mut s = BlockConduction::new(comm, g, dims, p.clone()).unwrap();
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


    /// 2 × 2 × 1, 2 × 1 × 2, 1 × 2 × 2 and 2 × 2 × 2 blocks (and one block, and 3 × 1 × 1)
    /// against the serial solver: after each of 4 steps every rank holds the same field,
    /// within 1e-12 of the peak temperature of the serial one, with the same Picard passes
    /// and the energies within 1e-10; radiative k(T), Cp(T) (Picard, extrapolated first
    /// iterates) and the ghost traffic of the formula of the module doc.
    #[test]
    fn blocks_match_one_rank_to_round_off() {
        let n = [10, 9, 8];
        let (g, mats, t0, rho, mat) = scene(n);
        let dts = [0.02, 0.03, 0.05, 0.05];
        let p = params(Bc::Radiative { emissivity: None, t_inf: 300.0 });
        let (one, i1) = steps_one(&g, &p, &mats, &t0, &rho, &mat, &dts);
        let tmax = one[0].iter().cloned().fold(0.0, f64::max);
        assert!(one[3].iter().zip(&t0).any(|(a, b)| (a - b).abs() > 10.0), "heat moved");
        for dims in [[1, 1, 1], [2, 2, 1], [2, 1, 2], [1, 2, 2], [2, 2, 2], [3, 1, 1]] {
            let runs = run_blocks(dims, &g, &p, &mats, &t0, &rho, &mat, &dts);
            let mut worst = 0.0f64;
            for k in 0..dts.len() {
                for (r, (ts, is, tr)) in runs.iter().enumerate() {
                    assert!(ts[k].iter().zip(&runs[0].0[k]).all(|(a, b)| a.to_bits() == b.to_bits()), "{dims:?}, step {k}: rank {r}'s field differs from rank 0's");
                    let err = ts[k].iter().zip(&one[k]).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                    worst = worst.max(err / tmax);
                    assert!(err <= 1e-12 * tmax, "{dims:?}, step {k}: |ΔT| {err:e} K");
                    assert_eq!(is[k].iterations, i1[k].iterations, "{dims:?}, step {k}: passes");
                    assert!(is[k].iterations > 1);
                    for (a, b) in [(is[k].boundary_loss, i1[k].boundary_loss), (is[k].heat_change, i1[k].heat_change)] {
                        assert!((a - b).abs() <= 1e-10 * b.abs(), "{dims:?}, step {k}: energy {a:e} vs {b:e}");
                    }
                    // ghost faces: 10 bytes a face cell per step, 8 per pass; summaries:
                    // 8 (1 + 10 lines) per cut sweep and pass, P_a − 1 shifts
                    let blocks = Blocks::new(&g, dims, 1);
                    let b = blocks.blocks[r];
                    let o: [usize; 3] = std::array::from_fn(|a| b.hi[a] - b.lo[a]);
                    let cells: usize = o.iter().product();
                    let (mut halo, mut line) = (0, 0);
                    for a in 0..3 {
                        let nbs = blocks.neighbours(r, a).iter().flatten().count();
                        halo += nbs * cells / o[a] * (10 + 8 * is[k].iterations);
                        if dims[a] > 1 {
                            line += (dims[a] - 1) * 8 * (1 + LANE_SUMMARY * cells / o[a]) * is[k].iterations;
                        }
                    }
                    assert_eq!((tr[k].halo_bytes, tr[k].line_bytes), (halo, line), "{dims:?}, rank {r}, step {k}: traffic");
                }
            }
            eprintln!("{dims:?} blocks on {n:?}: largest |ΔT| {worst:.2e} of the peak temperature");
        }
    }

    /// Linear (constant k and Cp, convective and fixed faces): one pass, on 2 × 2 × 1 and
    /// 1 × 2 × 2 blocks, within 1e-12 of one rank's; the heat balance closes to round-off.
    #[test]
    fn linear_blocks_match_one_rank() {
        let (g, _, t0, rho, mat) = scene([8, 10, 9]);
        let mut lin = library::copper();
        (lin.conductivity, lin.heat_capacity) = (Prop::Const(390.0), Prop::Const(385.0));
        let mats = vec![lin.clone(), lin];
        let rho: Vec<f64> = rho.iter().zip(&mat).map(|(&r, &m)| if m == VACUUM { r } else { mats[m as usize].density }).collect();
        let p = params(Bc::Convective { h: 5e3, t_inf: 300.0 });
        let dts = [0.02, 0.05];
        let (one, i1) = steps_one(&g, &p, &mats, &t0, &rho, &mat, &dts);
        let tmax = one[0].iter().cloned().fold(0.0, f64::max);
        for dims in [[2, 2, 1], [1, 2, 2]] {
            let runs = run_blocks(dims, &g, &p, &mats, &t0, &rho, &mat, &dts);
            for k in 0..dts.len() {
                let (ts, is, _) = &runs[0];
                let err = ts[k].iter().zip(&one[k]).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                assert!(err <= 1e-12 * tmax, "{dims:?}, step {k}: |ΔT| {err:e} K");
                assert_eq!(is[k].iterations, 1);
                assert_eq!(i1[k].iterations, 1);
                assert!(is[k].balance_residual.abs() <= 1e-9 * is[k].boundary_loss.abs().max(1.0), "{dims:?}: balance {:e}", is[k].balance_residual);
                eprintln!("linear {dims:?}, step {k}: |ΔT| {:.2e} of the peak", err / tmax);
            }
        }
    }

    /// The ring gather and interface solve of lines cut over the ranks of a 2 × 2 (x, y)
    /// arrangement: lines along x over ranks (0, 1) and (2, 3), lines along y over (0, 2)
    /// and (1, 3), each rank eliminating its rows of 7 lines at once; every line against a
    /// direct dense Gaussian elimination of the whole line (`tridiag::dense_solve`) and the
    /// Thomas algorithm, to round-off; lines of 9 rows cut 5 + 4, and of 2 rows (one row a
    /// rank).
    #[test]
    fn cut_lines_match_a_direct_solve() {
        fn system(n: usize, seed: u64) -> [Vec<f64>; 4] {
            let mut z = seed;
            let mut next = move || {
                z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (z >> 11) as f64 / (1u64 << 53) as f64
            };
            let a: Vec<f64> = (0..n).map(|i| if i > 0 { -next() } else { 0.0 }).collect();
            let c: Vec<f64> = (0..n).map(|i| if i + 1 < n { -next() } else { 0.0 }).collect();
            let b: Vec<f64> = (0..n).map(|i| a[i].abs() + c[i].abs() + 0.05 + next()).collect();
            let d: Vec<f64> = (0..n).map(|_| next() * 2.0 - 1.0).collect();
            [a, b, c, d]
        }
        for n in [9usize, 2] {
            let m = 7;
            // line set s (0: x lines of ranks 0,1; 1: of 2,3; 2: y lines of 0,2; 3: of 1,3)
            let lines: Vec<Vec<[Vec<f64>; 4]>> = (0..4).map(|s| (0..m).map(|l| system(n, (100 * s + l + n) as u64)).collect()).collect();
            let hub = Hub::new(4);
            let got: Vec<Vec<(usize, Vec<Vec<f64>>)>> = std::thread::scope(|sc| {
                let hs: Vec<_> = (0..4)
                    .map(|r| {
                        let (hub, lines) = (hub.clone(), &lines);
                        sc.spawn(move || {
                            let comm = ThreadComm { hub, rank: r };
                            let (bx, by) = (r % 2, r / 2);
                            let mut out = vec![];
                            for (set, line, pos) in [(by, vec![2 * by, 2 * by + 1], bx), (2 + bx, vec![bx, bx + 2], by)] {
                                let rows = crate::parallel::share(n, 2, pos);
                                let mut b = Batch::default();
                                let fwd = b.forward(pos, 2, rows.len(), m, |q, ra, rb, rc, rd| {
                                    for l in 0..m {
                                        let s = &lines[set][l];
                                        let i = rows.start + q;
                                        (ra[l], rb[l], rc[l], rd[l]) = (s[0][i], s[1][i], s[2][i], s[3][i]);
                                    }
                                });
                                let mut sent = 0;
                                ring_interface(&comm, &line, pos, m, &mut b, fwd, &mut sent).unwrap();
                                assert_eq!(sent, 8 * (1 + LANE_SUMMARY * m));
                                let mut x = vec![vec![0.0; rows.len()]; m];
                                let mut row = vec![0.0; m];
                                for q in 0..rows.len() {
                                    b.back(q, &mut row);
                                    for l in 0..m {
                                        x[l][q] = row[l];
                                    }
                                }
                                out.push((set, x));
                            }
                            out
                        })
                    })
                    .collect();
                hs.into_iter().map(|h| h.join().unwrap()).collect()
            });
            let mut worst = 0.0f64;
            for set in 0..4 {
                let owners: Vec<usize> = if set < 2 { vec![2 * set, 2 * set + 1] } else { vec![set - 2, set] };
                for l in 0..m {
                    let x: Vec<f64> = owners.iter().flat_map(|&r| got[r].iter().find(|(s, _)| *s == set).map(|(_, x)| x[l].clone()).unwrap()).collect();
                    let [a, b, c, d] = &lines[set][l];
                    // the dense system, rows [A | d], eliminated with partial pivoting
                    let mut mtx = vec![0.0; n * (n + 1)];
                    for i in 0..n {
                        if i > 0 {
                            mtx[i * (n + 1) + i - 1] = a[i];
                        }
                        mtx[i * (n + 1) + i] = b[i];
                        if i + 1 < n {
                            mtx[i * (n + 1) + i + 1] = c[i];
                        }
                        mtx[i * (n + 1) + n] = d[i];
                    }
                    let mut xd = vec![0.0; n];
                    tridiag::dense_solve(&mut mtx, n, &mut xd).unwrap();
                    let (mut xt, mut scr) = (vec![0.0; n], vec![0.0; n]);
                    tridiag::thomas(a, b, c, d, &mut xt, &mut scr).unwrap();
                    let scale = xd.iter().fold(0.0f64, |q, v| q.max(v.abs()));
                    for (ref_x, what) in [(&xd, "dense"), (&xt, "Thomas")] {
                        let err = x.iter().zip(ref_x).fold(0.0f64, |q, (u, v)| q.max((u - v).abs())) / scale;
                        assert!(err <= 1e-14, "n {n}, set {set}, line {l}: {err:e} against {what}");
                        worst = worst.max(err);
                    }
                }
            }
            eprintln!("cut lines of {n} rows: largest difference {worst:.2e} of the solution against dense / Thomas");
        }
    }

    /// Bad input is the serial error on every rank; `t` is unchanged.
    #[test]
    fn bad_cells_are_the_serial_error() {
        let (g, mats, mut t0, rho, mat) = scene([6, 6, 5]);
        let c = g.idx(3, 2, 3);
        t0[c] = -1.0;
        let p = params(Bc::Insulated);
        let serial = Conduction::new(&g, p.clone()).unwrap().step(&mut t0.clone(), &rho, &mat, &mats, 0.01).unwrap_err();
        let errs: Vec<String> = on_ranks(2, |comm| {
            let mut s = BlockConduction::new(comm, &g, [2, 1, 1], p.clone()).unwrap();
            let mut t = t0.clone();
            let e = s.step_replicated(comm, &mut t, &rho, &mat, &mats, 0.01).unwrap_err();
            assert!(t.iter().zip(t0.iter()).all(|(a, b)| a.to_bits() == b.to_bits()), "t unchanged");
            e
        });
        assert_eq!(errs[0], serial);
        assert_eq!(errs[1], serial);
        assert!(BlockConduction::new(&crate::parallel::Serial, &g, [2, 1, 1], p).is_err());
    }
}
