//! Ray tracing and energy deposition (METHOD.md §4): a 3D DDA (Amanatides & Woo,
//! Eurographics 1987) through the grid; on each segment of length l in a cell of density
//! ρ the ion's residual range drops by ρl and its energy follows the range–energy inverse
//! of that cell's material; an ion that stops leaves exactly its remaining energy; vacuum
//! (material u16::MAX or ρ = 0) deposits nothing. Matter is frozen meanwhile.
//!
//! Determinism: every deposit is accumulated as an integer number of energy quanta q, the
//! power of two with N·max(weight × energy) ≤ 2^62 q over the N rays (u64, exact and
//! associative; a maximum, not a sum, so q does not depend on the order of the rays
//! either), so the field and the bookkeeping are bit-identical for any thread count, any
//! split and any order of the rays; per ray the escaped
//! energy is its initial quanta minus its deposits, so deposited + escaped = incident
//! exactly in quanta (the f64 sums then agree to ~1e-16). Under MPI the rays are split
//! over the ranks and the quanta summed over them, with the same exactness; the quantum's
//! N and maximum are reduced over the ranks, so a rank may hold only its share of the
//! rays ([`Workspace::deposit_share_into`]). A rank of a distributed state traces through
//! a box of the grid only, the cells its rays cross ([`Workspace::deposit_window`],
//! `parallel::deposit`).

use super::optics::Ray;
use super::stopping::StoppingTable;
use crate::grid::Grid;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Material index of a vacuum cell.
pub const VACUUM: u16 = u16::MAX;

/// Energy bookkeeping of one deposition (J).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct DepositSummary {
    pub deposited_j: f64,
    pub escaped_j: f64,
    pub incident_j: f64,
    /// Ray–cell steps taken (for benchmarks).
    pub steps: u64,
}

/// The matter the beam sees: per-cell density (kg/m³) and material index.
pub struct Matter<'a> {
    pub grid: &'a Grid,
    pub density: &'a [f64],
    pub material: &'a [u16],
    /// One table per material index.
    pub tables: &'a [StoppingTable],
}

/// The matter of a box of the whole grid (a rank's tracing window): `window` in the whole
/// grid's cell indices, density (kg/m³) and material of its cells in the box's cell order.
/// The rays' geometry is the whole grid's (the same bits); only the cell index is the box's.
pub struct WindowMatter<'a> {
    pub grid: &'a Grid,
    pub window: [std::ops::Range<usize>; 3],
    pub density: &'a [f64],
    pub material: &'a [u16],
    pub tables: &'a [StoppingTable],
}

/// What the tracer reads: the whole grid's geometry and the matter of a box of it (the
/// whole grid for [`Matter`]).
struct View<'a> {
    grid: &'a Grid,
    /// The box: cells lo..hi of the whole grid along each axis, linear index strides.
    lo: [i64; 3],
    hi: [i64; 3],
    stride: [i64; 3],
    density: &'a [f64],
    material: &'a [u16],
    tables: &'a [StoppingTable],
}

impl<'a> View<'a> {
    fn whole(m: &Matter<'a>) -> View<'a> {
        let n = m.grid.n.map(|x| x as i64);
        View { grid: m.grid, lo: [0; 3], hi: n, stride: [1, n[0], n[0] * n[1]], density: m.density, material: m.material, tables: m.tables }
    }
    fn window(m: &WindowMatter<'a>) -> View<'a> {
        let lo = std::array::from_fn(|a| m.window[a].start.min(m.grid.n[a]) as i64);
        let hi: [i64; 3] = std::array::from_fn(|a| m.window[a].end.min(m.grid.n[a]).max(m.window[a].start.min(m.grid.n[a])) as i64);
        let w = [hi[0] - lo[0], hi[1] - lo[1]];
        View { grid: m.grid, lo, hi, stride: [1, w[0], w[0] * w[1]], density: m.density, material: m.material, tables: m.tables }
    }
    fn cells(&self) -> usize {
        (0..3).map(|a| (self.hi[a] - self.lo[a]) as usize).product()
    }
}

const CHUNK: usize = 256;
/// Cells per block of the touched-block map (4 KiB of quanta): the reduction and the
/// conversion to joules visit only blocks some ray deposited in.
const BLOCK: usize = 512;
/// Blocks per task of the parallel reduction (256 KiB of quanta per thread).
const BLOCKS_PER_TASK: usize = 64;

/// One thread's deposits: quanta per cell and which blocks of cells were written.
struct Deposits<'a> {
    acc: &'a mut [u64],
    touched: &'a mut [bool],
}

impl Deposits<'_> {
    #[inline(always)]
    fn add(&mut self, ci: usize, n: u64) {
        self.acc[ci] += n;
        self.touched[ci / BLOCK] = true;
    }
}

/// One worker's accumulator: quanta per cell and its touched-block map. All zero
/// between calls (the reduction clears what it reads).
#[derive(Default)]
struct Slot {
    acc: Vec<u64>,
    touched: Vec<bool>,
}

/// The per-thread accumulators of the deposition, kept across calls: a run deposits
/// every hydro step while a bunch lasts, and allocating and page-faulting a zeroed
/// grid of quanta per thread per call (then freeing it) cost as much as tracing 1e5 rays
/// on 128³. Holds one grid of u64 per worker thread once used (8 B × cells × threads).
#[derive(Default)]
pub struct Workspace {
    slots: Vec<Slot>,
}

impl Workspace {
    pub fn new() -> Workspace {
        Workspace::default()
    }

    /// Trace `rays` through `matter` with weights scaled by `fraction` and write the
    /// deposited energy per cell (J) into `field` (resized to the grid); `lanes` rays in
    /// flight per thread (1, 2, 4 or 8). The field does not depend on `lanes`, the thread
    /// count, or the buffers' history.
    pub fn deposit_into(&mut self, matter: &Matter, rays: &[Ray], fraction: f64, lanes: usize, field: &mut Vec<f64>) -> Result<DepositSummary, String> {
        let nc = matter.grid.cells();
        // a buffer of another size is replaced by one zeroed by the allocator; a reused one
        // is cleared where no ray deposits, in the parallel reduction
        let fresh = field.len() != nc;
        if fresh {
            *field = vec![0.0; nc];
        }
        self.deposit_field(matter, rays, fraction, lanes, field, !fresh)
    }

    /// As [`Workspace::deposit_into`] with `rays` this rank's share of a set of rays split
    /// over the ranks of `comm` (each rank holds only its own, e.g. drawn with
    /// `optics::rays_range`): the count and the largest weight × energy of the whole set
    /// come from reductions over the ranks, so the quantum, and with it the field, is bit
    /// for bit that of one rank tracing the whole set, whatever the split. Every rank must
    /// call it (collective).
    pub fn deposit_share_into(&mut self, matter: &Matter, rays: &[Ray], fraction: f64, lanes: usize, field: &mut Vec<f64>, comm: &dyn crate::parallel::Comm) -> Result<DepositSummary, String> {
        let nc = matter.grid.cells();
        let fresh = field.len() != nc;
        if fresh {
            *field = vec![0.0; nc];
        }
        self.trace_share(matter, rays, fraction, lanes, field, !fresh, comm)
    }

    /// As [`Workspace::deposit_into`] into `field` of one value per cell; `clear`: set the
    /// blocks no ray touched to zero (else they are zero already and left alone). Under
    /// MPI every rank holds the whole set and traces its share of it.
    fn deposit_field(&mut self, matter: &Matter, rays: &[Ray], fraction: f64, lanes: usize, field: &mut [f64], clear: bool) -> Result<DepositSummary, String> {
        // MPI (METHOD.md §5): each rank traces its share of the rays; the quanta are summed
        // over the ranks — exact integers, so the field is that of one rank
        let comm = crate::parallel::world();
        let share = &rays[crate::parallel::share(rays.len(), comm.size(), comm.rank())];
        self.trace_share(matter, share, fraction, lanes, field, clear, &*comm)
    }

    /// Trace `rays`, this rank's share of a set split over `comm`, into `field` (as
    /// [`Workspace::deposit_field`]).
    #[allow(clippy::too_many_arguments)]
    fn trace_share(&mut self, matter: &Matter, rays: &[Ray], fraction: f64, lanes: usize, field: &mut [f64], clear: bool, comm: &dyn crate::parallel::Comm) -> Result<DepositSummary, String> {
        let nc = matter.grid.cells();
        if matter.density.len() != nc || matter.material.len() != nc || field.len() != nc {
            return Err(format!(
                "deposition: density ({}), material ({}) and field ({}) arrays must have one value per cell ({nc})",
                matter.density.len(),
                matter.material.len(),
                field.len()
            ));
        }
        let Some((q, mut totals)) = self.trace_slots(&View::whole(matter), rays, fraction, lanes, comm)? else {
            if clear {
                field.par_iter_mut().for_each(|x| *x = 0.0);
            }
            return Ok(DepositSummary::default());
        };
        let slots = &mut self.slots[..];
        let dep = if comm.size() > 1 {
            // the threads' quanta into the first slot, summed over the ranks on the whole
            // grid (any block may hold another rank's deposits), then converted
            reduce_blocks(slots, None, q);
            let first = &mut slots[0];
            comm.sum_u64(&mut first.acc);
            comm.sum_u64(&mut totals);
            first.touched.iter_mut().for_each(|t| *t = true);
            reduce_blocks(&mut slots[..1], Some((field, clear)), q)
        } else {
            reduce_blocks(slots, Some((field, clear)), q)
        };
        let [inc, esc, steps, _] = totals;
        debug_assert_eq!(dep + esc, inc);
        Ok(DepositSummary { deposited_j: dep as f64 * q, escaped_j: esc as f64 * q, incident_j: inc as f64 * q, steps })
    }

    /// Trace `rays`, this rank's share of a set split over `comm`, through the box of
    /// `matter` (a rank's window: every cell its rays cross inside the domain; a ray that
    /// leaves the box inside the domain is an error). The quanta per box cell are summed
    /// over the threads and kept for [`Workspace::take_window_quanta`]; returns the quantum
    /// q (J, the one-rank quantum of the whole set, as `deposit_share_into`) and the
    /// incident and escaped quanta and steps summed over the ranks, None when the rays
    /// carry no energy (on every rank). Collective.
    pub fn deposit_window(&mut self, matter: &WindowMatter, rays: &[Ray], fraction: f64, lanes: usize, comm: &dyn crate::parallel::Comm) -> Result<Option<(f64, [u64; 3])>, String> {
        let v = View::window(matter);
        let nc = v.cells();
        if matter.density.len() != nc || matter.material.len() != nc {
            return Err(format!("deposition: density ({}) and material ({}) arrays must have one value per cell of the window ({nc})", matter.density.len(), matter.material.len()));
        }
        let Some((q, mut totals)) = self.trace_slots(&v, rays, fraction, lanes, comm)? else {
            return Ok(None);
        };
        reduce_blocks(&mut self.slots[..], None, q);
        comm.sum_u64(&mut totals);
        if totals[3] > 0 {
            self.take_window_quanta(|_| ());
            return Err(format!("deposition: {} rays left their rank's window inside the domain", totals[3]));
        }
        Ok(Some((q, [totals[0], totals[1], totals[2]])))
    }

    /// Hand the quanta per window cell of the last [`Workspace::deposit_window`] to `f`,
    /// then clear them (the accumulators are zero between calls).
    pub fn take_window_quanta<R>(&mut self, f: impl FnOnce(&[u64]) -> R) -> R {
        let Some(first) = self.slots.first_mut() else { return f(&[]) };
        let r = f(&first.acc);
        first.acc.par_iter_mut().for_each(|x| *x = 0);
        first.touched.iter_mut().for_each(|t| *t = false);
        r
    }

    /// Check the matter and `fraction`, reduce the quantum over the ranks and trace `rays`
    /// into the per-thread accumulators of `v`'s cells: the quantum and this rank's
    /// incident, escaped quanta, steps and rays lost from the box; None when no ray carries
    /// energy on any rank.
    fn trace_slots(&mut self, v: &View, rays: &[Ray], fraction: f64, lanes: usize, comm: &dyn crate::parallel::Comm) -> Result<Option<(f64, [u64; 4])>, String> {
        let nc = v.cells();
        let n_tab = v.tables.len();
        // a branch-free scan per chunk (it vectorises), the offender looked up only if any
        let bad = |m: u16| m != VACUUM && m as usize >= n_tab;
        if v.material.par_chunks(1 << 16).any(|c| c.iter().fold(false, |b, &m| b | bad(m))) {
            if let Some(&m) = v.material.iter().find(|&&m| bad(m)) {
                return Err(format!("deposition: material index {m} has no stopping table ({n_tab} given)"));
            }
        }
        if !(fraction >= 0.0) {
            return Err(format!("deposition: fraction {fraction} must be ≥ 0"));
        }
        // the largest weight × energy (NaN if any is): associative, any order gives it
        let mut e_max = rays.par_iter().map(|r| r.weight * r.energy_j * fraction).reduce(|| 0.0, |a, b| if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) });
        // over the whole set: the count summed and the maximum (exact, order-free) taken
        // over the ranks, a NaN on any rank counted apart (a maximum ignores it)
        let mut n_rays = rays.len() as u64;
        if comm.size() > 1 {
            let mut v = [n_rays, u64::from(e_max.is_nan())];
            comm.sum_u64(&mut v);
            n_rays = v[0];
            e_max = comm.max(if e_max.is_nan() { 0.0 } else { e_max });
            if v[1] > 0 {
                e_max = f64::NAN;
            }
        }
        if !(e_max * n_rays as f64).is_finite() {
            return Err(format!("deposition: the rays' weight × energy must be finite (largest {e_max:e} J over {n_rays} rays)"));
        }
        if e_max <= 0.0 {
            return Ok(None);
        }
        let q = quantum(e_max * n_rays as f64);
        let inv_q = 1.0 / q;
        let nthreads = rayon::current_num_threads().max(1);
        let nb = nc.div_ceil(BLOCK);
        // one slot per thread of this call: the reductions read every slot, which must have
        // this call's size
        self.slots.resize_with(nthreads, Slot::default);
        let next = AtomicUsize::new(0);
        let nchunks = rays.len().div_ceil(CHUNK);
        let totals: Vec<[u64; 4]> = self.slots
            .par_iter_mut()
            .map(|slot| {
                if slot.acc.len() != nc {
                    // zeroed by the allocator; pages are mapped only where rays deposit
                    *slot = Slot { acc: vec![0; nc], touched: vec![false; nb] };
                }
                let mut t = [0u64; 4];
                loop {
                    let c = next.fetch_add(1, Ordering::Relaxed);
                    if c >= nchunks {
                        break;
                    }
                    let sl = &rays[c * CHUNK..((c + 1) * CHUNK).min(rays.len())];
                    let mut out = Deposits { acc: &mut slot.acc, touched: &mut slot.touched };
                    let r = match lanes {
                        2 => trace_rays::<2>(v, sl, fraction, inv_q, &mut out),
                        4 => trace_rays::<4>(v, sl, fraction, inv_q, &mut out),
                        8 => trace_rays::<8>(v, sl, fraction, inv_q, &mut out),
                        _ => trace_rays::<1>(v, sl, fraction, inv_q, &mut out),
                    };
                    for k in 0..4 {
                        t[k] += r[k];
                    }
                }
                t
            })
            .collect();
        let totals = totals.iter().fold([0u64; 4], |a, t| [a[0] + t[0], a[1] + t[1], a[2] + t[2], a[3] + t[3]]);
        Ok(Some((q, totals)))
    }
}

/// The energy quantum (J) for deposits totalling at most `bound` (J, finite, > 0): the
/// least power of two with bound ≤ 2^62 q, so the u64 totals cannot overflow (each ray's
/// quanta round up by at most ½) and scaling by q or 1/q is exact. For rays of equal
/// weight (as the optics draws them) bound is the incident energy, and q within 2× of
/// E_incident/2^62.
fn quantum(bound: f64) -> f64 {
    let two62 = (1u64 << 62) as f64;
    // 2^(k − 62), a normal number for any k in the clamp
    let k = (bound.log2().ceil() as i64).clamp(-960, 1023);
    let mut q = f64::from_bits(((k - 62 + 1023) as u64) << 52);
    // log2 may round across a power of two: one step either way (never below the
    // smallest normal: a bound under 2^-960 J gets that, safe if not the least)
    if q * two62 >= 2.0 * bound && q > f64::MIN_POSITIVE {
        q *= 0.5;
    }
    if q * two62 < bound {
        q *= 2.0;
    }
    q
}

/// Sum the slots' quanta block by block in parallel over the blocks some slot touched
/// (integer sums: independent of the thread count) and clear what was read. With a
/// `field` the sum is converted to joules (× `q`) there (the untouched blocks zeroed if
/// its flag says so), every slot is left zero and the deposited quanta are returned;
/// without, the sum stays in the first slot (its touched map the union) and 0 is
/// returned.
fn reduce_blocks(slots: &mut [Slot], field: Option<(&mut [f64], bool)>, q: f64) -> u64 {
    let ns = slots.len();
    let nb = slots.first().map_or(0, |s| s.touched.len());
    // block-major: views[b * ns + t] is block b of slot t with its touched flag
    let mut its: Vec<_> = slots.iter_mut().map(|s| s.acc.chunks_mut(BLOCK).zip(s.touched.iter_mut())).collect();
    let mut views: Vec<(&mut [u64], &mut bool)> = Vec::with_capacity(nb * ns);
    for _ in 0..nb {
        for it in its.iter_mut() {
            views.extend(it.next());
        }
    }
    // one task: a run of blocks, each with the views of all slots
    let clear = field.as_ref().is_some_and(|f| f.1);
    let task = |vs: &mut [(&mut [u64], &mut bool)], f: Option<&mut [f64]>| -> u64 {
        let mut dep = 0u64;
        let mut fb = f.map(|f| f.chunks_mut(BLOCK));
        for blk in vs.chunks_mut(ns) {
            let f = fb.as_mut().and_then(|it| it.next());
            let (head, rest) = blk.split_at_mut(1);
            let (a0, t0) = &mut head[0];
            for (a, t) in rest.iter_mut() {
                if **t {
                    if **t0 {
                        for (x, y) in a0.iter_mut().zip(a.iter_mut()) {
                            *x += *y;
                            *y = 0;
                        }
                    } else {
                        // the first slot's block is zero: exchange, no sum
                        a0.swap_with_slice(a);
                        **t0 = true;
                    }
                    **t = false;
                }
            }
            match f {
                Some(f) if **t0 => {
                    for (x, n) in f.iter_mut().zip(a0.iter_mut()) {
                        *x = *n as f64 * q;
                        dep += *n;
                        *n = 0;
                    }
                    **t0 = false;
                }
                Some(f) if clear => f.fill(0.0),
                _ => {}
            }
        }
        dep
    };
    let per = ns * BLOCKS_PER_TASK;
    match field {
        Some((f, _)) => views.par_chunks_mut(per).zip(f.par_chunks_mut(BLOCK * BLOCKS_PER_TASK)).map(|(v, f)| task(v, Some(f))).sum(),
        None => {
            views.par_chunks_mut(per).for_each(|v| {
                task(v, None);
            });
            0
        }
    }
}

/// Trace `rays` through `matter`, scaling every weight by `fraction` (the part of the
/// bunch delivered in this step). Returns the per-cell deposited energy (J) and the
/// bookkeeping.
pub fn deposit_fraction(matter: &Matter, rays: &[Ray], fraction: f64) -> Result<(Vec<f64>, DepositSummary), String> {
    deposit_fraction_lanes(matter, rays, fraction, LANES)
}

/// As [`deposit_fraction`] with `lanes` rays in flight per thread (1, 2, 4 or 8; for
/// benchmarks). The result does not depend on `lanes`.
pub fn deposit_fraction_lanes(matter: &Matter, rays: &[Ray], fraction: f64, lanes: usize) -> Result<(Vec<f64>, DepositSummary), String> {
    let mut field = vec![0.0; matter.grid.cells()];
    let s = Workspace::new().deposit_field(matter, rays, fraction, lanes, &mut field, false)?;
    Ok((field, s))
}

/// Put `rays` in the order of the cell where each enters the grid (rays that miss it
/// last), ties in their given order. Rays that follow one another then cross the same or
/// neighbouring cells, whose density, material and quanta are still in cache: on 128³
/// cells a Halton-ordered beam otherwise misses the caches on nearly every step. Do it
/// once per set of rays (a pulse); the field does not depend on the order of the rays.
pub fn order_rays(grid: &Grid, rays: &mut Vec<Ray>) {
    let mut keys: Vec<(usize, usize)> = rays.par_iter().enumerate().map(|(i, r)| (entry_cell(grid, r).unwrap_or(usize::MAX), i)).collect();
    keys.par_sort_unstable();
    *rays = keys.par_iter().map(|&(_, i)| rays[i]).collect();
}

/// Parameter interval [t0, t1] of `r` inside the grid (slab method, t ≥ 0); t1 ≤ t0, or
/// t1 = −1 for a ray parallel to an axis outside the grid's span on it, when it misses.
fn grid_span(g: &Grid, r: &Ray) -> (f64, f64) {
    let lo = g.origin;
    let hi = g.max();
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        let d = r.dir[a];
        if d.abs() < 1e-300 {
            if r.start[a] < lo[a] || r.start[a] >= hi[a] {
                t1 = -1.0;
            }
        } else {
            let ta = (lo[a] - r.start[a]) / d;
            let tb = (hi[a] - r.start[a]) / d;
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    (t0, t1)
}

/// Linear index of the cell where `r` enters the grid; None if it misses.
fn entry_cell(g: &Grid, r: &Ray) -> Option<usize> {
    entry_ijk(g, r).map(|c| c[0] + g.n[0] * (c[1] + g.n[1] * c[2]))
}

/// The cell (i, j, k) where `r` enters the grid (as the tracer finds it); None if it
/// misses.
pub fn entry_ijk(g: &Grid, r: &Ray) -> Option<[usize; 3]> {
    let (t0, t1) = grid_span(g, r);
    if !(t1 > t0) {
        return None;
    }
    let lo = g.origin;
    Some([0, 1, 2].map(|a| (((r.start[a] + t0 * r.dir[a] - lo[a]) / g.dx[a]).floor() as i64).clamp(0, g.n[a] as i64 - 1) as usize))
}

/// The box of cells (whole-grid indices, per axis) that holds every cell `rays` cross in
/// the grid `g`: per ray the cells of its entry and exit points, one more cell on each
/// side along every axis the ray moves on (the tracer's running crossing times may round
/// past the exit cell's face), clipped to the grid. Empty (0..0) without rays in the grid.
pub fn window_of(g: &Grid, rays: &[Ray]) -> [std::ops::Range<usize>; 3] {
    let none = ([i64::MAX; 3], [i64::MIN; 3]);
    let (lo, hi) = rays
        .par_iter()
        .filter_map(|r| {
            let (t0, t1) = grid_span(g, r);
            if !(t1 > t0) {
                return None;
            }
            let cell = |t: f64, a: usize| (((r.start[a] + t * r.dir[a] - g.origin[a]) / g.dx[a]).floor() as i64).clamp(0, g.n[a] as i64 - 1);
            let mut b = none;
            for a in 0..3 {
                let (c0, c1) = (cell(t0, a), cell(t1, a));
                let pad = i64::from(r.dir[a] != 0.0);
                b.0[a] = (c0.min(c1) - pad).max(0);
                b.1[a] = (c0.max(c1) + pad).min(g.n[a] as i64 - 1);
            }
            Some(b)
        })
        .reduce(|| none, |x, y| (std::array::from_fn(|a| x.0[a].min(y.0[a])), std::array::from_fn(|a| x.1[a].max(y.1[a]))));
    if lo[0] > hi[0] {
        return [0..0, 0..0, 0..0];
    }
    std::array::from_fn(|a| lo[a] as usize..hi[a] as usize + 1)
}

/// Trace the whole bunch (fraction 1).
pub fn deposit(matter: &Matter, rays: &[Ray]) -> Result<(Vec<f64>, DepositSummary), String> {
    deposit_fraction(matter, rays, 1.0)
}

/// State of one ray in flight.
#[derive(Clone, Copy)]
struct Lane {
    idx: i64,
    cell: [i64; 3],
    step: [i64; 3],
    tmax: [f64; 3],
    tdel: [f64; 3],
    t: f64,
    t1: f64,
    e0: f64,
    e: f64,
    rr: f64,
    mat_cur: u16,
    dep_cum: u64,
    q0: u64,
    wq: f64,
    /// Left the view's box inside the domain (a window too small: an error).
    lost: bool,
}

/// Set up a ray; None if it carries no quanta. Rays that miss the domain come back with
/// t1 ≤ t (they escape at once).
#[inline]
fn start_lane(m: &View, r: &Ray, fraction: f64, inv_q: f64) -> Option<Lane> {
    let g = m.grid;
    let w = r.weight * fraction;
    let q0 = (w * r.energy_j * inv_q + 0.5) as u64;
    if q0 == 0 {
        return None;
    }
    let lo = g.origin;
    let (t0, t1) = grid_span(g, r);
    let n = g.n;
    let mut l = Lane {
        idx: 0,
        cell: [0; 3],
        step: [0; 3],
        tmax: [f64::INFINITY; 3],
        tdel: [f64::INFINITY; 3],
        t: t0,
        t1,
        e0: r.energy_j,
        e: r.energy_j,
        rr: 0.0,
        mat_cur: VACUUM,
        dep_cum: 0,
        q0,
        wq: w * inv_q,
        lost: false,
    };
    if !(t1 > t0) {
        l.t1 = l.t; // misses
        return Some(l);
    }
    for a in 0..3 {
        let p = r.start[a] + t0 * r.dir[a];
        let f = ((p - lo[a]) / g.dx[a]).floor() as i64;
        l.cell[a] = f.clamp(0, n[a] as i64 - 1);
        let d = r.dir[a];
        if d > 0.0 {
            l.step[a] = 1;
            l.tmax[a] = (lo[a] + (l.cell[a] + 1) as f64 * g.dx[a] - r.start[a]) / d;
            l.tdel[a] = g.dx[a] / d;
        } else if d < 0.0 {
            l.step[a] = -1;
            l.tmax[a] = (lo[a] + l.cell[a] as f64 * g.dx[a] - r.start[a]) / d;
            l.tdel[a] = -g.dx[a] / d;
        }
    }
    if (0..3).any(|a| l.cell[a] < m.lo[a] || l.cell[a] >= m.hi[a]) {
        l.lost = true;
        l.t1 = l.t;
        return Some(l);
    }
    l.idx = (l.cell[0] - m.lo[0]) + m.stride[1] * (l.cell[1] - m.lo[1]) + m.stride[2] * (l.cell[2] - m.lo[2]);
    Some(l)
}

/// Advance a lane by one cell; false when the ray is done (stopped or left the view's box;
/// `n`: the whole grid's cells per axis, to tell leaving the domain from leaving the box).
#[inline(always)]
fn step_lane(m: &View, l: &mut Lane, n: &[i64; 3], acc: &mut Deposits) -> bool {
    if !(l.t1 > l.t) {
        return false;
    }
    let a = if l.tmax[0] < l.tmax[1] {
        if l.tmax[0] < l.tmax[2] { 0 } else { 2 }
    } else if l.tmax[1] < l.tmax[2] {
        1
    } else {
        2
    };
    let tn = l.tmax[a].min(l.t1);
    let seg = tn - l.t;
    let ci = l.idx as usize;
    let mi = m.material[ci];
    if mi != VACUUM && seg > 0.0 {
        let rho = m.density[ci];
        if rho > 0.0 {
            let tab = &m.tables[mi as usize];
            if mi != l.mat_cur {
                l.rr = tab.range_si(l.e);
                l.mat_cur = mi;
            }
            l.rr -= rho * seg;
            if l.rr <= 0.0 {
                acc.add(ci, l.q0 - l.dep_cum);
                l.dep_cum = l.q0;
                return false;
            }
            l.e = tab.energy_si(l.rr);
            let cum = (((l.e0 - l.e) * l.wq + 0.5) as u64).min(l.q0);
            if cum > l.dep_cum {
                acc.add(ci, cum - l.dep_cum);
                l.dep_cum = cum;
            }
        }
    }
    if l.tmax[a] >= l.t1 {
        return false;
    }
    l.t = tn;
    l.cell[a] += l.step[a];
    if l.cell[a] < m.lo[a] || l.cell[a] >= m.hi[a] {
        l.lost = l.cell[a] >= 0 && l.cell[a] < n[a];
        return false;
    }
    l.idx += l.step[a] * m.stride[a];
    l.tmax[a] += l.tdel[a];
    true
}

/// Rays in flight per thread. Interleaving 4 independent energy chains was measured
/// slower here (15–24 vs 55–63 M ray-cell steps per CPU-second on this machine: the lane
/// bookkeeping costs more than the latency it hides), so the default is one.
const LANES: usize = 1;
/// The default number of rays in flight per thread.
pub const LANES_DEFAULT: usize = LANES;

/// Trace a slice of rays with `LANES` in flight: returns (incident, escaped quanta, steps,
/// rays that left the view's box inside the domain).
fn trace_rays<const L: usize>(m: &View, rays: &[Ray], fraction: f64, inv_q: f64, acc: &mut Deposits) -> [u64; 4] {
    let g = m.grid;
    let n = [g.n[0] as i64, g.n[1] as i64, g.n[2] as i64];
    let (mut inc, mut esc, mut steps, mut lost) = (0u64, 0u64, 0u64, 0u64);
    let mut next = 0usize;
    let mut lanes: [Option<Lane>; L] = [None; L];
    let fill = |next: &mut usize| -> Option<Lane> {
        while *next < rays.len() {
            let r = &rays[*next];
            *next += 1;
            if let Some(l) = start_lane(m, r, fraction, inv_q) {
                return Some(l);
            }
        }
        None
    };
    for lane in lanes.iter_mut() {
        *lane = fill(&mut next);
    }
    loop {
        let mut any = false;
        for lane in lanes.iter_mut() {
            if let Some(l) = lane {
                any = true;
                steps += 1;
                if !step_lane(m, l, &n, acc) {
                    inc += l.q0;
                    esc += l.q0 - l.dep_cum;
                    lost += u64::from(l.lost);
                    *lane = fill(&mut next);
                }
            }
        }
        if !any {
            break;
        }
    }
    [inc, esc, steps, lost]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quantum is a power of two with bound ≤ 2^62 q < 2·bound, also at exact powers
    /// of two, where log2 rounds, and far out in the f64 range; below 2^-960 J still a
    /// normal power of two with bound ≤ 2^62 q.
    #[test]
    fn quantum_is_the_least_power_of_two_above_bound_over_2_62() {
        let two62 = (1u64 << 62) as f64;
        let q = quantum(1e-300);
        assert!(q == f64::MIN_POSITIVE && q * two62 >= 1e-300);
        for &b in &[1.0, 2.0, 3.0, 0.75, 1e-280, 1e300, 53.067, 2f64.powi(40) * (1.0 + f64::EPSILON), 2f64.powi(40) * (1.0 - f64::EPSILON / 2.0)] {
            let q = quantum(b);
            assert_eq!(q.to_bits() & ((1u64 << 52) - 1), 0, "{q:e} is not a power of two");
            assert!(q * two62 >= b && q * two62 < 2.0 * b, "bound {b:e}: q = {q:e}");
        }
    }
}
