//! Ray tracing and energy deposition (METHOD.md §4): a 3D DDA (Amanatides & Woo,
//! Eurographics 1987) through the grid; on each segment of length l in a cell of density
//! ρ the ion's residual range drops by ρl and its energy follows the range–energy inverse
//! of that cell's material; an ion that stops leaves exactly its remaining energy; vacuum
//! (material u16::MAX or ρ = 0) deposits nothing. Matter is frozen meanwhile.
//!
//! Determinism: every deposit is accumulated as an integer number of energy quanta
//! q = E_incident/2^62 (u64, exact and associative), so the field and the bookkeeping are
//! bit-identical for any thread count and any split of the rays; per ray the escaped
//! energy is its initial quanta minus its deposits, so deposited + escaped = incident
//! exactly in quanta (the f64 sums then agree to ~1e-16). Under MPI the rays are split
//! over the ranks and the quanta summed over them, with the same exactness.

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

const CHUNK: usize = 256;
/// Cells per block of the touched-block map (32 KiB of quanta): the reduction and the
/// conversion to joules visit only blocks some ray deposited in.
const BLOCK: usize = 4096;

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

/// Trace `rays` through `matter`, scaling every weight by `fraction` (the part of the
/// bunch delivered in this step). Returns the per-cell deposited energy (J) and the
/// bookkeeping.
pub fn deposit_fraction(matter: &Matter, rays: &[Ray], fraction: f64) -> Result<(Vec<f64>, DepositSummary), String> {
    deposit_fraction_lanes(matter, rays, fraction, LANES)
}

/// As [`deposit_fraction`] with `lanes` rays in flight per thread (1, 2, 4 or 8; for
/// benchmarks). The result does not depend on `lanes`.
pub fn deposit_fraction_lanes(matter: &Matter, rays: &[Ray], fraction: f64, lanes: usize) -> Result<(Vec<f64>, DepositSummary), String> {
    let g = matter.grid;
    let nc = g.cells();
    if matter.density.len() != nc || matter.material.len() != nc {
        return Err(format!("deposition: density ({}) and material ({}) arrays must have one value per cell ({nc})", matter.density.len(), matter.material.len()));
    }
    if let Some(&m) = matter.material.iter().find(|&&m| m != VACUUM && m as usize >= matter.tables.len()) {
        return Err(format!("deposition: material index {m} has no stopping table ({} given)", matter.tables.len()));
    }
    if !(fraction >= 0.0) {
        return Err(format!("deposition: fraction {fraction} must be ≥ 0"));
    }
    let incident: f64 = rays.iter().map(|r| r.weight * r.energy_j * fraction).sum();
    if incident == 0.0 || rays.is_empty() {
        return Ok((vec![0.0; nc], DepositSummary::default()));
    }
    let q = incident / (1u64 << 62) as f64;
    let inv_q = 1.0 / q;
    // MPI (METHOD.md §5): each rank traces its share of the rays; the quanta are summed
    // over the ranks below — exact integers, so the field is that of one rank
    let comm = crate::parallel::world();
    let rays = &rays[crate::parallel::share(rays.len(), comm.size(), comm.rank())];
    let nthreads = rayon::current_num_threads().max(1);
    let next = AtomicUsize::new(0);
    let nchunks = rays.len().div_ceil(CHUNK);
    let nb = nc.div_ceil(BLOCK);
    let parts: Vec<(Vec<u64>, Vec<bool>, [u64; 3])> = (0..nthreads)
        .into_par_iter()
        .map(|_| {
            // zeroed by the allocator and touched only where this thread's rays deposit:
            // a beam crosses a small part of the grid, and untouched blocks cost nothing
            let mut acc = vec![0u64; nc];
            let mut touched = vec![false; nb];
            let (mut inc, mut esc, mut steps) = (0u64, 0u64, 0u64);
            loop {
                let c = next.fetch_add(1, Ordering::Relaxed);
                if c >= nchunks {
                    break;
                }
                let sl = &rays[c * CHUNK..((c + 1) * CHUNK).min(rays.len())];
                let mut out = Deposits { acc: &mut acc, touched: &mut touched };
                let (i0, e0, s) = match lanes {
                    2 => trace_rays::<2>(matter, sl, fraction, inv_q, &mut out),
                    4 => trace_rays::<4>(matter, sl, fraction, inv_q, &mut out),
                    8 => trace_rays::<8>(matter, sl, fraction, inv_q, &mut out),
                    _ => trace_rays::<1>(matter, sl, fraction, inv_q, &mut out),
                };
                inc += i0;
                esc += e0;
                steps += s;
            }
            (acc, touched, [inc, esc, steps])
        })
        .collect();
    // the threads' quanta summed block by block in parallel, only over touched blocks;
    // integer sums, so the field does not depend on the thread count
    let mut acc = vec![0u64; nc];
    acc.par_chunks_mut(BLOCK).enumerate().for_each(|(b, out)| {
        for (a, t, _) in &parts {
            if t[b] {
                for (x, y) in out.iter_mut().zip(&a[b * BLOCK..]) {
                    *x += *y;
                }
            }
        }
    });
    let mut totals = [0u64; 3];
    for (_, _, t) in &parts {
        for (x, y) in totals.iter_mut().zip(t) {
            *x += y;
        }
    }
    comm.sum_u64(&mut acc);
    comm.sum_u64(&mut totals);
    let [inc, esc, steps] = totals;
    // after the all-reduce any block may hold another rank's deposits
    let live: Vec<bool> = (0..nb).map(|b| comm.size() > 1 || parts.iter().any(|(_, t, _)| t[b])).collect();
    let mut field = vec![0.0f64; nc];
    let dep: u64 = field
        .par_chunks_mut(BLOCK)
        .zip(acc.par_chunks(BLOCK))
        .enumerate()
        .map(|(b, (f, a))| {
            if !live[b] {
                return 0;
            }
            let mut s = 0u64;
            for (x, &n) in f.iter_mut().zip(a) {
                *x = n as f64 * q;
                s += n;
            }
            s
        })
        .sum();
    debug_assert_eq!(dep + esc, inc);
    Ok((field, DepositSummary { deposited_j: dep as f64 * q, escaped_j: esc as f64 * q, incident_j: inc as f64 * q, steps }))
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
}

/// Set up a ray; None if it carries no quanta. Rays that miss the domain come back with
/// t1 ≤ t (they escape at once).
#[inline]
fn start_lane(m: &Matter, r: &Ray, fraction: f64, inv_q: f64) -> Option<Lane> {
    let g = m.grid;
    let w = r.weight * fraction;
    let q0 = (w * r.energy_j * inv_q + 0.5) as u64;
    if q0 == 0 {
        return None;
    }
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
    l.idx = l.cell[0] + n[0] as i64 * (l.cell[1] + n[1] as i64 * l.cell[2]);
    Some(l)
}

/// Advance a lane by one cell; false when the ray is done (stopped or left).
#[inline(always)]
fn step_lane(m: &Matter, l: &mut Lane, stride: &[i64; 3], n: &[i64; 3], acc: &mut Deposits) -> bool {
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
    if l.cell[a] < 0 || l.cell[a] >= n[a] {
        return false;
    }
    l.idx += l.step[a] * stride[a];
    l.tmax[a] += l.tdel[a];
    true
}

/// Rays in flight per thread. Interleaving 4 independent energy chains was measured
/// slower here (15–24 vs 55–63 M ray-cell steps per CPU-second on this machine: the lane
/// bookkeeping costs more than the latency it hides), so the default is one.
const LANES: usize = 1;
/// The default number of rays in flight per thread.
pub const LANES_DEFAULT: usize = LANES;

/// Trace a slice of rays with `LANES` in flight: returns (incident, escaped quanta, steps).
fn trace_rays<const L: usize>(m: &Matter, rays: &[Ray], fraction: f64, inv_q: f64, acc: &mut Deposits) -> (u64, u64, u64) {
    let g = m.grid;
    let n = [g.n[0] as i64, g.n[1] as i64, g.n[2] as i64];
    let stride = [1, n[0], n[0] * n[1]];
    let (mut inc, mut esc, mut steps) = (0u64, 0u64, 0u64);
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
                if !step_lane(m, l, &stride, &n, acc) {
                    inc += l.q0;
                    esc += l.q0 - l.dep_cum;
                    *lane = fill(&mut next);
                }
            }
        }
        if !any {
            break;
        }
    }
    (inc, esc, steps)
}
