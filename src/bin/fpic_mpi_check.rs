//! `mpirun -n P fpic-mpi-check` (feature `mpi`): checks of the MPI layer that need real
//! ranks, run by .ci/run — not by `cargo test`, which runs without mpirun. Prints one JSON
//! line per check on rank 0 and exits 1 if any failed (on every rank).
//!
//! - reductions: min / max / sum of per-rank values equal the rank-order fold computed
//!   locally (bit for bit, on every rank); the integer sum is exact; all-gather keeps the
//!   rank order; broadcast delivers rank 0's bytes.
//! - the halo primitives: the one-all-reduce minimum and the exchange with both
//!   neighbours of a ring or a line.
//! - the distributed partitioned tridiagonal sweep (METHOD.md §5) against a direct solve
//!   (Thomas) and against the serial partitioned sweep on the same blocks (bit for bit),
//!   for a random diagonally dominant line and an implicit conduction line.
//! - the conduction distributed over z slabs against the serial solver.
//! - the conduction on x / y / z blocks (`block_conduction`: 2 × 2 × 1, 2 × 1 × 2,
//!   1 × 2 × 2 on 4 ranks, P × 1 × 1 and 1 × P × 1, or `FPIC_BLOCKS`) against it.

use fpic::parallel::{self, share, Comm};
use fpic::thermal::tridiag;

fn report(comm: &dyn Comm, name: &str, passed: bool, detail: serde_json::Value) -> bool {
    // a check passes only if it passed on every rank
    let [failed] = parallel::any(comm, [!passed]);
    if comm.is_root() {
        use std::io::Write;
        let _ = writeln!(std::io::stdout(), "{}", serde_json::json!({ "check": name, "ranks": comm.size(), "passed": !failed, "detail": detail }));
    }
    !failed
}

fn reductions(comm: &dyn Comm) -> bool {
    let (r, p) = (comm.rank(), comm.size());
    let x = |k: usize| 0.1 * (k as f64 + 1.0) + 1e-17 * k as f64;
    let serial_sum = (1..p).fold(x(0), |s, k| s + x(k));
    let sum = comm.sum(x(r));
    let min = comm.min(x(r));
    let max = comm.max(x(r));
    let gathered = comm.all_gather_f64(&vec![r as f64; r + 1]);
    let order = gathered.len() == p && gathered.iter().enumerate().all(|(k, v)| v.len() == k + 1 && v.iter().all(|&y| y == k as f64));
    let mut ints = [1u64 << 60, r as u64];
    comm.sum_u64(&mut ints);
    let exact = ints == [(1u64 << 60) * p as u64, (p * (p - 1) / 2) as u64];
    let mut bytes = if r == 0 { b"rank 0 says hello".to_vec() } else { vec![7u8; r] };
    comm.broadcast_bytes(0, &mut bytes);
    comm.barrier();
    let ok = sum == serial_sum && min == x(0) && max == x(p - 1) && order && exact && bytes == b"rank 0 says hello";
    report(comm, "reductions", ok, serde_json::json!({ "sum": sum, "rank_order_sum": serial_sum, "min": min, "max": max, "gather_in_rank_order": order, "integer_sum_exact": exact }))
}

/// The halo primitives of `parallel::slab::Halo`: `min_f64s` (one all-reduce) equals the
/// element-wise minimum over the ranks' values, and `neighbour_exchange` on a ring
/// (periodic: on 2 ranks both neighbours are the same rank) and on a line (no neighbour at
/// the ends) delivers each neighbour's bytes — empty, small and 3 MB messages.
fn halo_primitives(comm: &dyn Comm) -> bool {
    let (r, p) = (comm.rank(), comm.size());
    let vals = |k: usize| [0.1 * (k as f64 + 1.0), -(k as f64), if k == 0 { f64::INFINITY } else { 1.0 / k as f64 }];
    let mut v = vals(r);
    comm.min_f64s(&mut v);
    let want = (1..p).fold(vals(0), |m, k| {
        let x = vals(k);
        [m[0].min(x[0]), m[1].min(x[1]), m[2].min(x[2])]
    });
    let min_ok = v.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
    // the message rank k sends down (dir 0) or up (dir 1): its length and bytes depend on both
    let msg = |k: usize, dir: usize| -> Vec<u8> {
        let len = match (k + dir) % 3 {
            0 => 0,
            1 => 17 + k,
            _ => 3_000_000 + 11 * k,
        };
        (0..len).map(|i| (i * 31 + k * 7 + dir * 101) as u8).collect()
    };
    let mut exch_ok = true;
    for ring in [true, false] {
        let lower = if r > 0 { Some(r - 1) } else if ring && p > 1 { Some(p - 1) } else { None };
        let upper = if r + 1 < p { Some(r + 1) } else if ring && p > 1 { Some(0) } else { None };
        let (mut from_lower, mut from_upper) = (vec![9u8; 5], vec![9u8; 5]);
        comm.neighbour_exchange(lower, &msg(r, 0), upper, &msg(r, 1), &mut from_lower, &mut from_upper);
        let ok = from_lower == lower.map(|k| msg(k, 1)).unwrap_or_default() && from_upper == upper.map(|k| msg(k, 0)).unwrap_or_default();
        exch_ok &= ok;
    }
    report(comm, "halo_primitives", min_ok && exch_ok, serde_json::json!({ "min_f64s_exact": min_ok, "neighbour_exchange_ring_and_line": exch_ok }))
}

/// Row `i` of a line: random diagonally dominant, or backward-Euler conduction with a
/// diffusion number varying along the line (insulated ends).
fn line(kind: &str, n: usize) -> [Vec<f64>; 4] {
    let mut z = 0x2545F4914F6CDD1Du64 ^ n as u64;
    let mut next = move || {
        z ^= z << 13;
        z ^= z >> 7;
        z ^= z << 17;
        (z >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut a, mut b, mut c, mut d) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        if kind == "random" {
            a[i] = next() * 2.0 - 1.0;
            c[i] = next() * 2.0 - 1.0;
            b[i] = a[i].abs() + c[i].abs() + 0.1 + next();
            d[i] = next() * 2.0 - 1.0;
        } else {
            let k = 50.0 * (1.0 + (i as f64 * 0.01).sin().abs());
            a[i] = if i > 0 { -k } else { 0.0 };
            c[i] = if i + 1 < n { -k } else { 0.0 };
            b[i] = 1.0 - a[i] - c[i];
            d[i] = 300.0 + 1000.0 * (-((i as f64 - n as f64 / 3.0) / 20.0).powi(2)).exp();
        }
    }
    [a, b, c, d]
}

fn sweeps(comm: &dyn Comm) -> bool {
    let (r, p) = (comm.rank(), comm.size());
    let mut all_ok = true;
    for kind in ["random", "conduction"] {
        for n in [p, 97, 1000, 4099] {
            let [a, b, c, d] = line(kind, n);
            let g = share(n, p, r);
            let mine = parallel::sweep::solve(comm, &a[g.clone()], &b[g.clone()], &c[g.clone()], &d[g]);
            let ok_local = mine.is_ok();
            let x: Vec<f64> = comm.all_gather_f64(&mine.unwrap_or_default()).concat();
            let (mut xt, mut scr) = (vec![0.0; n], vec![0.0; n]);
            let direct = tridiag::thomas(&a, &b, &c, &d, &mut xt, &mut scr).is_ok();
            let starts: Vec<usize> = (0..p).map(|k| share(n, p, k).start).collect();
            let mut xp = vec![0.0; n];
            let serial = tridiag::partitioned_solve(&a, &b, &c, &d, &starts, &mut xp).is_ok();
            let scale = xt.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = if x.len() == n { x.iter().zip(&xt).fold(0.0f64, |m, (u, v)| m.max((u - v).abs())) / scale } else { f64::INFINITY };
            let identical = x == xp;
            let ok = ok_local && direct && serial && err <= 1e-12 && identical;
            all_ok &= report(comm, "distributed_tridiagonal", ok, serde_json::json!({ "line": kind, "n": n, "max_error_vs_thomas_relative": err, "bitwise_equal_serial_partitioned": identical }));
        }
    }
    all_ok
}

/// Three conduction steps (0.02, 0.05, 0.05 s) of `step` (a distributed solver on the
/// replicated field) against the serial solver from `t0`: the largest difference relative
/// to the serial peak temperature, whether every rank holds the same field, the passes of
/// each step, and whether both succeeded with the same pass counts.
#[allow(clippy::too_many_arguments)]
fn against_serial(
    comm: &dyn Comm,
    serial: &mut fpic::thermal::adi::Conduction,
    t0: &[f64],
    mut step: impl FnMut(&mut [f64], f64) -> Result<fpic::thermal::adi::StepInfo, String>,
    rho: &[f64],
    mat: &[u16],
    mats: &[fpic::material::Material],
) -> (f64, bool, Vec<usize>, bool) {
    let (mut one, mut ts) = (t0.to_vec(), t0.to_vec());
    let (mut err, mut same, mut passes, mut ok) = (0.0f64, true, vec![], true);
    for dt in [0.02, 0.05, 0.05] {
        match (serial.step(&mut one, rho, mat, mats, dt), step(&mut ts, dt)) {
            (Ok(a), Ok(b)) => {
                ok &= a.iterations == b.iterations;
                passes.push(b.iterations);
            }
            _ => ok = false,
        }
        let tmax = one.iter().cloned().fold(0.0, f64::max);
        err = err.max(one.iter().zip(&ts).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / tmax);
        let bytes: Vec<u8> = ts.iter().flat_map(|v| v.to_le_bytes()).collect();
        same &= comm.all_gather_bytes(&bytes).iter().all(|b| *b == bytes);
    }
    (err, same, passes, ok)
}

/// The slab-distributed conduction (`parallel::conduction`) against the serial solver run
/// on each rank: a graphite plate with a hot spot in vacuum (body surfaces along z cross
/// the slab faces), radiating, 3 Picard steps: every rank's field equal to rank 0's and
/// within 1e-12 of the peak temperature of the serial one, the same passes.
fn slab_conduction(comm: &dyn Comm) -> bool {
    use fpic::parallel::conduction::SlabConduction;
    use fpic::thermal::adi::{BoundaryCondition, Conduction, ThermalParams};
    use fpic::thermal::VACUUM;
    let g = fpic::grid::Grid::new([0.0; 3], [0.5e-3; 3], [16, 12, 13.max(comm.size())]);
    let mats = vec![fpic::material::library::graphite()];
    let (mut t, mut rho, mut mat) = (vec![300.0; g.cells()], vec![1.0; g.cells()], vec![VACUUM; g.cells()]);
    for c in 0..g.cells() {
        let [i, j, k] = g.ijk(c);
        if i >= 2 && i < 14 && j >= 1 && j < 11 && k >= 1 && (k < 11 || i < 8) {
            mat[c] = 0;
            rho[c] = 1830.0;
            let r2 = (i as f64 - 5.0).powi(2) + (j as f64 - 6.0).powi(2) + (k as f64 - 5.0).powi(2);
            t[c] = 300.0 + 1500.0 * (-r2 / 6.0).exp();
        }
    }
    let p = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
    let mut slabs = SlabConduction::new(comm, &g, p.clone());
    let (err, same, passes, ok) = match (Conduction::new(&g, p), slabs.as_mut()) {
        (Ok(mut serial), Ok(s)) => against_serial(comm, &mut serial, &t, |ts, dt| s.step_replicated(comm, ts, &rho, &mat, &mats, dt), &rho, &mat, &mats),
        _ => (0.0, true, vec![], false),
    };
    let t = slabs.as_ref().map(|s| s.traffic).unwrap_or_default();
    let ok = ok && same && err <= 1e-12;
    report(comm, "slab_conduction", ok, serde_json::json!({ "cells": g.n, "max_error_vs_serial_relative": err, "ranks_identical": same, "passes": passes, "last_step_halo_bytes": t.halo_bytes, "last_step_gather_bytes": t.gather_bytes, "last_step_collectives": t.collectives }))
}

/// The block conduction (`parallel::block_conduction`) against the serial solver on the
/// scene of [`slab_conduction`]: every rank's field equal to rank 0's and within 1e-12 of
/// the peak temperature of the serial one after each of 3 Picard steps, the same passes.
fn block_conduction(comm: &dyn Comm) -> bool {
    use fpic::parallel::block_conduction::BlockConduction;
    use fpic::thermal::adi::{BoundaryCondition, Conduction, ThermalParams};
    use fpic::thermal::VACUUM;
    let p = comm.size();
    let mut list: Vec<[usize; 3]> = match std::env::var("FPIC_BLOCKS") {
        Ok(v) if !v.trim().is_empty() => fpic::parallel::block::parse_dims(&v).into_iter().collect(),
        _ => vec![[2, 2, 1], [2, 1, 2], [1, 2, 2], [p, 1, 1], [1, p, 1]],
    };
    list.retain(|d| d.iter().product::<usize>() == p);
    list.dedup();
    let g = fpic::grid::Grid::new([0.0; 3], [0.5e-3; 3], [16.max(p), 12.max(p), 13]);
    let mats = vec![fpic::material::library::graphite()];
    let (mut t0, mut rho, mut mat) = (vec![300.0; g.cells()], vec![1.0; g.cells()], vec![VACUUM; g.cells()]);
    for c in 0..g.cells() {
        let [i, j, k] = g.ijk(c);
        if i >= 2 && i < 14 && j >= 1 && j < 11 && k >= 1 && (k < 11 || i < 8) {
            mat[c] = 0;
            rho[c] = 1830.0;
            let r2 = (i as f64 - 7.0).powi(2) + (j as f64 - 6.0).powi(2) + (k as f64 - 5.0).powi(2);
            t0[c] = 300.0 + 1500.0 * (-r2 / 6.0).exp();
        }
    }
    let prm = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
    let mut all_ok = true;
    for dims in list {
        let mut blocks = BlockConduction::new(comm, &g, dims, prm.clone());
        let (err, same, passes, ok) = match (Conduction::new(&g, prm.clone()), blocks.as_mut()) {
            (Ok(mut serial), Ok(s)) => against_serial(comm, &mut serial, &t0, |ts, dt| s.step_replicated(comm, ts, &rho, &mat, &mats, dt), &rho, &mat, &mats),
            _ => (0.0, true, vec![], false),
        };
        let t = blocks.as_ref().map(|s| s.traffic).unwrap_or_default();
        let ok = ok && same && err <= 1e-12;
        let d = serde_json::json!({ "blocks": dims, "cells": g.n, "max_error_vs_serial_relative": err, "ranks_identical": same, "passes": passes,
            "last_step_halo_bytes": t.halo_bytes, "last_step_interface_bytes": t.line_bytes, "last_step_gather_bytes": t.gather_bytes, "last_step_collectives": t.collectives });
        all_ok &= report(comm, "block_conduction", ok, d);
    }
    all_ok
}

fn main() {
    let guard = parallel::start();
    let comm = parallel::world();
    if guard.is_none() && comm.is_root() {
        eprintln!("fpic-mpi-check: not started by mpirun; checking one rank");
    }
    let ok = reductions(&*comm) & halo_primitives(&*comm) & sweeps(&*comm) & slab_conduction(&*comm) & block_conduction(&*comm);
    parallel::set_world(std::rc::Rc::new(parallel::Serial));
    drop(guard);
    std::process::exit(if ok { 0 } else { 1 });
}
