//! `fpic bench thermal`: implicit ADI conduction on 128³ graphite with k(T), Cp(T)
//! (issue 7). Anchor: a plain C Thomas ADI (three sweeps, harmonic k, lines interleaved)
//! ran 250 M cell-sweeps/s per core (0.025 s per step) when the issue was filed; the row
//! carries that figure, but the VM's speed changes from day to day, so the goal is the
//! ratio to `docs/anchors/adi_anchor.c` run on the same host (docs/anchors/README.md).
//!
//! Two measurements per thread count: `thermal-adi-128` — one linearised pass per step
//! (coefficients from the extrapolated state; what the anchor does, plus the k(T), Cp(T)
//! evaluation), and `thermal-adi-128-picard` — Picard iterated to 1e-3 K (the passes are
//! counted in `cell_sweeps_per_s`).

use crate::grid::Grid;
use crate::material::library;
use crate::thermal::adi::{BoundaryCondition, Conduction, ThermalParams};
use serde_json::json;
use std::time::Instant;

/// CPU time of this process, all threads (user + system, s): clock_gettime with
/// CLOCK_PROCESS_CPUTIME_ID (ns resolution) on 64-bit Linux, else /proc/self/stat (10 ms
/// ticks); None elsewhere. On a shared machine the wall time overstates the work: the
/// bench reports both.
pub(crate) fn process_cpu_seconds() -> Option<f64> {
    #[cfg(all(target_os = "linux", target_pointer_width = "64"))]
    {
        #[repr(C)]
        struct Timespec {
            sec: i64,
            nsec: i64,
        }
        extern "C" {
            fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
        }
        const CLOCK_PROCESS_CPUTIME_ID: i32 = 2;
        let mut ts = Timespec { sec: 0, nsec: 0 };
        // SAFETY: `ts` is a valid timespec (two 64-bit fields on 64-bit Linux)
        if unsafe { clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &mut ts) } == 0 {
            return Some(ts.sec as f64 + 1e-9 * ts.nsec as f64);
        }
    }
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // fields after the parenthesised command name; utime and stime are fields 14 and 15
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ut: f64 = f.get(11)?.parse().ok()?;
    let st: f64 = f.get(12)?.parse().ok()?;
    Some((ut + st) / 100.0) // USER_HZ = 100 on Linux
}

/// FNV-1a over the bits of the final field (hex): equal across builds and thread counts
/// exactly when the temperatures are bit-identical (to compare binaries A/B).
fn fingerprint(t: &[f64]) -> String {
    let h = t.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3));
    format!("{h:016x}")
}

/// Run the benchmark with `threads` rayon threads (None: the global pool).
pub fn run(threads: Option<usize>) -> Vec<serde_json::Value> {
    let body = || -> Vec<serde_json::Value> {
        let nth = rayon::current_num_threads();
        let n = 128;
        let g = Grid::new([0.0; 3], [0.25e-3; 3], [n, n, n]);
        let mats = vec![library::graphite()];
        let cells = g.cells();
        let c0 = 0.5 * n as f64 * 0.25e-3;
        let t0: Vec<f64> = (0..cells)
            .map(|c| {
                let p = g.cell_center(g.ijk(c)[0], g.ijk(c)[1], g.ijk(c)[2]);
                let r2 = (p[0] - c0).powi(2) + (p[1] - c0).powi(2);
                300.0 + 1200.0 * (-r2 / (2.0 * 2e-3f64.powi(2))).exp()
            })
            .collect();
        let rho = vec![1830.0; cells];
        let mat = vec![0u16; cells];
        let mut out = vec![];
        for (name, maxit) in [("thermal-adi-128", 1usize), ("thermal-adi-128-picard", 20)] {
            let mut p = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 });
            p.max_iterations = maxit;
            let mut c = match Conduction::new(&g, p) {
                Ok(c) => c,
                Err(e) => return vec![json!({"benchmark": name, "error": e})],
            };
            let mut t = t0.clone();
            let dt = 0.01;
            // warm-up (also starts the extrapolation history)
            if let Err(e) = c.step(&mut t, &rho, &mat, &mats, dt) {
                return vec![json!({"benchmark": name, "error": e})];
            }
            let steps = 10;
            let mut passes = 0;
            let cpu0 = process_cpu_seconds();
            let start = Instant::now();
            for _ in 0..steps {
                match c.step(&mut t, &rho, &mat, &mats, dt) {
                    Ok(i) => passes += i.iterations,
                    Err(e) => return vec![json!({"benchmark": name, "error": e})],
                }
            }
            let s = start.elapsed().as_secs_f64();
            let cpu = match (cpu0, process_cpu_seconds()) {
                (Some(a), Some(b)) => Some(b - a),
                _ => None,
            };
            out.push(json!({
                "benchmark": name,
                "threads": nth,
                "cells": cells,
                "cell_sweeps_per_s": cells as f64 * 3.0 * passes as f64 / s,
                "seconds_per_step": s / steps as f64,
                "picard_passes_per_step": passes as f64 / steps as f64,
                "cpu_seconds_per_step": cpu.map(|c| c / steps as f64),
                "cell_sweeps_per_cpu_s": cpu.map(|c| cells as f64 * 3.0 * passes as f64 / c),
                "anchor_cell_sweeps_per_s_per_core": 250e6,
                "t_fingerprint": fingerprint(&t),
            }));
        }
        out
    };
    match threads {
        Some(n) => match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
            Ok(pool) => pool.install(body),
            Err(e) => vec![json!({"benchmark": "thermal", "error": e.to_string()})],
        },
        None => body(),
    }
}
