//! Hydro benchmark (issue 4): the paper's decay-of-discontinuity test filling the whole
//! domain (FPIC3D §3): a cube of dense hot gas (ρ, p) = (1, 1) in the central half of a
//! periodic box of (0.125, 0.1), ideal gas γ = 1.4, 128³ cells, one particle per cell.
//! Reports particle-steps per second (wall clock, and per CPU second of all threads) after
//! two warm-up steps.

use crate::grid::{Boundary, Grid};
use crate::hydro::stage::LinearElastic;
use crate::hydro::{HydroParams, HydroStage};
use crate::particles::init::{fill, CellInit};
use crate::particles::StrengthFields;
use crate::validate::hydro::gas;
use std::time::Instant;

/// Run on n³ cells for `steps` timed steps with `threads` threads; one JSON object.
pub fn run_one(n: usize, steps: usize, threads: usize, strength: bool) -> Result<serde_json::Value, String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?;
    pool.install(|| {
        let dx = 1.0 / n as f64;
        let mut g = Grid::new([0.0; 3], [dx; 3], [n; 3]);
        g.boundary = [Boundary::Periodic; 3];
        let mats = vec![gas(1.4)];
        let mut stage = HydroStage::new(&g, &mats, HydroParams::default())?;
        if strength {
            stage = stage.with_deviator(Box::new(LinearElastic { g: vec![0.05] }));
        }
        let mut p = fill(&g, &stage.eos, |x| {
            let inside = x.iter().all(|&v| (v - 0.5).abs() < 0.25);
            let (r, pr) = if inside { (1.0, 1.0) } else { (0.125, 0.1) };
            Some(CellInit { body: 0, material: 0, rho: r, e_internal: pr / (0.4 * r), u: [0.0; 3] })
        })?;
        if strength {
            let np = p.len();
            p.strength = Some(StrengthFields { s: std::array::from_fn(|_| vec![0.0; np]), eps_p: vec![0.0; np] });
        }
        let do_step = |stage: &mut HydroStage, p: &mut crate::particles::Particles| -> Result<usize, String> {
            let (dt, _) = stage.cfl_limit(&g, p);
            let np = p.len();
            stage.step(&g, p, dt).map_err(|v| v.what)?;
            Ok(np)
        };
        for _ in 0..2 {
            do_step(&mut stage, &mut p)?;
        }
        stage.timings = [0.0; 6];
        let cpu0 = cpu_seconds();
        let t0 = Instant::now();
        let mut ps = 0usize;
        for _ in 0..steps {
            ps += do_step(&mut stage, &mut p)?;
        }
        let el = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds().zip(cpu0).map(|(a, b)| a - b);
        let bpc = stage.bytes_per_cell(&g, &p) + if strength { 7.0 * 8.0 * p.len() as f64 / g.cells() as f64 } else { 0.0 };
        Ok(serde_json::json!({
            "benchmark": if strength { "hydro-strength" } else { "hydro" },
            "threads": threads,
            "cells": g.cells(),
            "particles": p.len(),
            "steps": steps,
            "seconds": el,
            "particle_steps_per_s": ps as f64 / el,
            "cpu_seconds": cpu,
            "particle_steps_per_cpu_s": cpu.map(|c| ps as f64 / c),
            "bytes_per_cell": bpc,
            "seconds_by_phase": { "remap": stage.timings[0], "eos": stage.timings[1], "scatter_mass_momentum": stage.timings[2], "scatter_force": stage.timings[3], "node_update": stage.timings[4], "main_step": stage.timings[5] },
        }))
    })
}

/// CPU time of all threads of this process (s), from /proc/self/task/*/schedstat (Linux;
/// None elsewhere). On a loaded machine the wall-clock rate understates the code; the CPU
/// rate (particle-steps per CPU second) does not count time spent waiting for a core.
fn cpu_seconds() -> Option<f64> {
    let mut ns = 0u64;
    for e in std::fs::read_dir("/proc/self/task").ok()? {
        let s = std::fs::read_to_string(e.ok()?.path().join("schedstat")).ok()?;
        ns += s.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(ns as f64 * 1e-9)
}

/// The benchmark on 128³: with `threads` = None, one run on 1 thread and one on all cores.
pub fn run(threads: Option<usize>, strength: bool) -> Vec<serde_json::Value> {
    let list = match threads {
        Some(t) => vec![t.max(1)],
        None => {
            let all = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
            if all > 1 { vec![1, all] } else { vec![1] }
        }
    };
    list.into_iter()
        .map(|t| run_one(128, 10, t, strength).unwrap_or_else(|e| serde_json::json!({ "benchmark": "hydro", "threads": t, "error": e })))
        .collect()
}
