//! `mpirun -n P fpic bench thermal`: the conduction step of `fpic bench thermal` (128³
//! graphite with k(T), Cp(T), radiating faces) on P z slabs (`parallel::conduction`),
//! as the thermal stage runs it under mpirun: each rank steps its planes and the planes
//! are gathered into every rank's field. Strong scaling: compare `seconds_per_step` with
//! the one-rank `fpic bench thermal --threads N` (N the threads per rank here).
//! Rank 0 prints one JSON line per case: the wall time per step (the slowest rank,
//! between barriers), the CPU seconds per step of each rank, and the bytes each rank sent.
//! On more than one rank also the block conduction (`parallel::block_conduction`) on
//! P × 1 × 1 and 1 × P × 1 blocks (or `FPIC_BLOCKS`), 3 steps each: the x or y sweep cut
//! across the ranks, with the interface bytes and the memory of each rank's solver.

use crate::grid::Grid;
use crate::material::library;
use crate::parallel::block_conduction::BlockConduction;
use crate::parallel::conduction::SlabConduction;
use crate::parallel::{world, Comm};
use crate::thermal::adi::{BoundaryCondition, ThermalParams};
use serde_json::json;
use std::time::Instant;

/// Run on the calling thread's world with the global pool of `threads` threads per rank
/// (MPI is called from this thread only).
pub fn run(threads: usize) -> Result<Vec<serde_json::Value>, String> {
    crate::cli::set_threads(Some(threads.max(1)));
    body(&*world())
}

fn body(comm: &dyn Comm) -> Result<Vec<serde_json::Value>, String> {
    let n = 128;
    let g = Grid::new([0.0; 3], [0.25e-3; 3], [n, n, n]);
    let mats = vec![library::graphite()];
    let c0 = 0.5 * n as f64 * 0.25e-3;
    let t0: Vec<f64> = (0..g.cells())
        .map(|c| {
            let [i, j, k] = g.ijk(c);
            let p = g.cell_center(i, j, k);
            let r2 = (p[0] - c0).powi(2) + (p[1] - c0).powi(2);
            300.0 + 1200.0 * (-r2 / (2.0 * 2e-3f64.powi(2))).exp()
        })
        .collect();
    let rho = vec![1830.0; g.cells()];
    let mat = vec![0u16; g.cells()];
    let mut out = vec![];
    for (name, maxit) in [("thermal-adi-128-slabs", 1usize), ("thermal-adi-128-picard-slabs", 20)] {
        let mut p = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
        p.max_iterations = maxit;
        let mut s = SlabConduction::new(comm, &g, p)?;
        let mut t = t0.clone();
        let dt = 0.01;
        s.step_replicated(comm, &mut t, &rho, &mat, &mats, dt)?;
        let steps = 10;
        let mut passes = 0;
        let (mut halo, mut gather) = (0usize, 0usize);
        comm.barrier();
        let cpu0 = crate::bench::thermal::process_cpu_seconds();
        let start = Instant::now();
        for _ in 0..steps {
            passes += s.step_replicated(comm, &mut t, &rho, &mat, &mats, dt)?.iterations;
            halo += s.traffic.halo_bytes;
            gather += s.traffic.gather_bytes;
        }
        comm.barrier();
        let wall = comm.max(start.elapsed().as_secs_f64());
        let cpu = match (cpu0, crate::bench::thermal::process_cpu_seconds()) {
            (Some(a), Some(b)) => (b - a) / steps as f64,
            _ => f64::NAN,
        };
        let cpus = comm.all_gather_f64(&[cpu, halo as f64 / steps as f64, gather as f64 / steps as f64]);
        out.push(json!({
            "benchmark": name,
            "ranks": comm.size(),
            "threads_per_rank": rayon::current_num_threads(),
            "cells": g.cells(),
            "planes_rank0": s.planes().len(),
            "seconds_per_step": wall / steps as f64,
            "cell_sweeps_per_s": g.cells() as f64 * 3.0 * passes as f64 / wall,
            "picard_passes_per_step": passes as f64 / steps as f64,
            "cpu_seconds_per_step_per_rank": cpus.iter().map(|v| v[0]).collect::<Vec<_>>(),
            "halo_bytes_sent_per_step_per_rank": cpus.iter().map(|v| v[1]).collect::<Vec<_>>(),
            "gather_bytes_sent_per_step_per_rank": cpus.iter().map(|v| v[2]).collect::<Vec<_>>(),
            "cell_sweeps_per_cpu_s": g.cells() as f64 * 3.0 * passes as f64 / (steps as f64 * cpus.iter().map(|v| v[0]).sum::<f64>()),
        }));
    }
    if comm.size() == 1 {
        return Ok(out);
    }
    let p = comm.size();
    let dims_list = match std::env::var("FPIC_BLOCKS") {
        Ok(v) if !v.trim().is_empty() => vec![crate::parallel::block::parse_dims(&v)?],
        _ => vec![[p, 1, 1], [1, p, 1]],
    };
    for dims in dims_list {
        for (name, maxit) in [("thermal-adi-128-blocks", 1usize), ("thermal-adi-128-picard-blocks", 20)] {
            let mut par = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
            par.max_iterations = maxit;
            let mut s = BlockConduction::new(comm, &g, dims, par)?;
            let mut t = t0.clone();
            let dt = 0.01;
            s.step_replicated(comm, &mut t, &rho, &mat, &mats, dt)?;
            let steps = 3;
            let (mut passes, mut halo, mut line, mut gather) = (0, 0usize, 0usize, 0usize);
            comm.barrier();
            let cpu0 = crate::bench::thermal::process_cpu_seconds();
            let start = Instant::now();
            for _ in 0..steps {
                passes += s.step_replicated(comm, &mut t, &rho, &mat, &mats, dt)?.iterations;
                halo += s.traffic.halo_bytes;
                line += s.traffic.line_bytes;
                gather += s.traffic.gather_bytes;
            }
            comm.barrier();
            let wall = comm.max(start.elapsed().as_secs_f64());
            let cpu = match (cpu0, crate::bench::thermal::process_cpu_seconds()) {
                (Some(a), Some(b)) => (b - a) / steps as f64,
                _ => f64::NAN,
            };
            let st = steps as f64;
            let v = comm.all_gather_f64(&[cpu, halo as f64 / st, line as f64 / st, gather as f64 / st, s.memory_bytes() as f64]);
            out.push(json!({
                "benchmark": format!("{name}-{}x{}x{}", dims[0], dims[1], dims[2]),
                "ranks": p,
                "threads_per_rank": 1,
                "cells": g.cells(),
                "seconds_per_step": wall / st,
                "cell_sweeps_per_s": g.cells() as f64 * 3.0 * passes as f64 / wall,
                "cell_sweeps_per_cpu_s": g.cells() as f64 * 3.0 * passes as f64 / (st * v.iter().map(|x| x[0]).sum::<f64>()),
                "picard_passes_per_step": passes as f64 / st,
                "cpu_seconds_per_step_per_rank": v.iter().map(|x| x[0]).collect::<Vec<_>>(),
                "halo_bytes_sent_per_step_per_rank": v.iter().map(|x| x[1]).collect::<Vec<_>>(),
                "interface_bytes_sent_per_step_per_rank": v.iter().map(|x| x[2]).collect::<Vec<_>>(),
                "gather_bytes_sent_per_step_per_rank": v.iter().map(|x| x[3]).collect::<Vec<_>>(),
                "solver_bytes_per_rank": v.iter().map(|x| x[4]).collect::<Vec<_>>(),
            }));
        }
    }
    Ok(out)
}
