//! Strength + damage benchmark (issue 6, `fpic bench hydro --strength`): the cost of the
//! solid model relative to pure hydro on the same problem in the same process. An
//! aluminium 6061-T6 block (Steinberg–Guinan strength with work hardening, Kanel spall
//! damage, `material::library::aluminium`) fills a periodic n³ box of 0.1 mm cells; its
//! central half-size cube starts heated at constant volume to ≈ 3 GPa (ten times the HEL
//! pressure), so the compression yields (radial return with hardening) and the releases
//! meeting in the corners put the matter in tension (pore growth). The same initial state
//! runs (a) as pure hydro (no deviator, no damage fields) and (b) with the solver's
//! strength hook and damage stage; each reports particle-steps per second after two
//! warm-up steps (the timed steps of (a) and (b) alternate, so both see the same machine
//! load), and (b) its ratio of seconds per particle-step to (a) (`cost_ratio`:
//! median step; `cost_ratio_fastest_step`: fastest step of each) and the memory per cell
//! with the strength (7 f64) and damage (2 f64 + 1 byte) particle fields.

use crate::grid::{Boundary, Grid};
use crate::hydro::{HydroParams, HydroStage};
use crate::material::library;
use crate::particles::init::{fill, CellInit};
use crate::particles::{DamageFields, Particles, StrengthFields};
use crate::solver::stage::{Stage, State};
use crate::solver::stages::{DamageStage, StrengthHook};
use std::time::Instant;

/// One configuration's timing.
struct Timing {
    /// Seconds per particle-step of the median and of the fastest step (robust to a
    /// loaded machine: a step slowed by other work does not move them much).
    per_ps: f64,
    per_ps_min: f64,
    particle_steps: usize,
    seconds: f64,
    bytes_per_cell: f64,
    damage_seconds: f64,
    particles: usize,
    /// FNV-1a hash of the final particle state (`state_hash`).
    hash: u64,
}

/// FNV-1a 64-bit hash of the bits of the particle fields (positions, sizes, velocities,
/// mass, density, energy, pressure, deviator, plastic strain, pore volume, σ_max, flag):
/// equal hashes across thread counts and builds mean the same state to the bit.
fn state_hash(p: &Particles) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    let mut eat = |b: u64| {
        for k in 0..8 {
            h ^= (b >> (8 * k)) & 0xff;
            h = h.wrapping_mul(0x100000001b3);
        }
    };
    let mut fields: Vec<&[f64]> = Vec::new();
    for v in [&p.x[0], &p.x[1], &p.x[2], &p.h[0], &p.h[1], &p.h[2], &p.u[0], &p.u[1], &p.u[2], &p.mass, &p.rho, &p.e, &p.p] {
        fields.push(v);
    }
    if let Some(s) = &p.strength {
        fields.extend(s.s.iter().map(|v| v.as_slice()));
        fields.push(&s.eps_p);
    }
    if let Some(d) = &p.damage {
        fields.push(&d.vp);
        fields.push(&d.sigma_max);
    }
    for f in fields {
        for v in f {
            eat(v.to_bits());
        }
    }
    if let Some(d) = &p.damage {
        for &f in &d.fractured {
            eat(f as u64);
        }
    }
    h
}

/// One configuration's run: its state, stages and per-step timings.
struct Config {
    st: State,
    hydro: HydroStage,
    damage: Option<DamageStage>,
    damage_seconds: f64,
    particle_steps: usize,
    seconds: f64,
    per_step: Vec<f64>,
}

impl Config {
    fn new(n: usize, solid: bool) -> Result<Config, String> {
        let dx = 1e-4;
        let mut g = Grid::new([0.0; 3], [dx; 3], [n; 3]);
        g.boundary = [Boundary::Periodic; 3];
        let al = library::aluminium();
        let mats = vec![al.clone()];
        let mut hydro = HydroStage::new(&g, &mats, HydroParams::default())?;
        if solid {
            hydro = hydro.with_deviator(Box::new(StrengthHook::new(&mats)?));
        }
        let side = n as f64 * dx;
        // Γ0 ρ0 e = 3 GPa at ρ0
        let e_hot = 3e9 / (2.0 * al.density);
        let mut p = fill(&g, &hydro.eos, |x| {
            let hot = x.iter().all(|&v| (v - 0.5 * side).abs() < 0.25 * side);
            Some(CellInit { body: 0, material: 0, rho: al.density, e_internal: if hot { e_hot } else { 0.0 }, u: [0.0; 3] })
        })?;
        let np = p.len();
        let mut damage = None;
        if solid {
            p.strength = Some(StrengthFields { s: std::array::from_fn(|_| vec![0.0; np]), eps_p: vec![0.0; np] });
            let vp0 = al.damage.as_ref().map(|d| d.vp0).unwrap_or(0.0);
            p.damage = Some(DamageFields { vp: vec![vp0; np], sigma_max: vec![0.0; np], fractured: vec![0; np] });
            damage = Some(DamageStage::new(&mats)?);
        }
        let st = State::at_rest(g, mats, p);
        Ok(Config { st, hydro, damage, damage_seconds: 0.0, particle_steps: 0, seconds: 0.0, per_step: Vec::new() })
    }

    /// One step (CFL dt, hydro, damage); `timed`: recorded.
    fn step(&mut self, timed: bool) -> Result<(), String> {
        let t0 = Instant::now();
        let Config { st, hydro, damage, .. } = self;
        let (dt, _) = hydro.cfl_limit(&st.grid, &st.particles);
        let np = st.particles.len();
        hydro.run(st, dt).map_err(|e| e.to_string())?;
        let mut ds = 0.0;
        if let Some(d) = damage.as_mut() {
            let t = Instant::now();
            d.run(st, dt).map_err(|e| e.to_string())?;
            ds = t.elapsed().as_secs_f64();
        }
        st.time += dt;
        if timed {
            let el = t0.elapsed().as_secs_f64();
            self.damage_seconds += ds;
            self.seconds += el;
            self.particle_steps += np;
            self.per_step.push(el / np as f64);
        }
        Ok(())
    }

    fn timing(mut self) -> Timing {
        self.per_step.sort_by(f64::total_cmp);
        let p: &Particles = &self.st.particles;
        let fields = p.strength.as_ref().map(|s| s.s.iter().map(|v| v.capacity() * 8).sum::<usize>() + s.eps_p.capacity() * 8).unwrap_or(0)
            + p.damage.as_ref().map(|d| d.vp.capacity() * 8 + d.sigma_max.capacity() * 8 + d.fractured.capacity()).unwrap_or(0);
        let bytes_per_cell = self.hydro.bytes_per_cell(&self.st.grid, p) + fields as f64 / self.st.grid.cells() as f64;
        let ps = &self.per_step;
        Timing {
            per_ps: ps[ps.len() / 2],
            per_ps_min: ps[0],
            particle_steps: self.particle_steps,
            seconds: self.seconds,
            bytes_per_cell,
            damage_seconds: self.damage_seconds,
            particles: p.len(),
            hash: state_hash(p),
        }
    }
}

/// Both configurations, two warm-up steps each, then `steps` timed steps each with the
/// steps interleaved (hydro, solid, solid, hydro, …): both see the same machine load, so
/// a load change during the run moves both alike instead of biasing the ratio.
fn run_both(n: usize, steps: usize) -> Result<(Timing, Timing), String> {
    let mut h = Config::new(n, false)?;
    let mut s = Config::new(n, true)?;
    for _ in 0..2 {
        h.step(false)?;
        s.step(false)?;
    }
    for k in 0..steps.max(1) {
        if k % 2 == 0 {
            h.step(true)?;
            s.step(true)?;
        } else {
            s.step(true)?;
            h.step(true)?;
        }
    }
    Ok((h.timing(), s.timing()))
}

/// Pure hydro and hydro + strength + damage on n³ cells, `steps` timed steps each, with
/// `threads` threads: one JSON object.
pub fn run_one(n: usize, steps: usize, threads: usize) -> Result<serde_json::Value, String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?;
    pool.install(|| {
        let (h, s) = run_both(n, steps)?;
        Ok(serde_json::json!({
            "benchmark": "hydro-strength-damage",
            "threads": threads,
            "cells": n * n * n,
            "particles": s.particles,
            "steps": steps,
            "hydro_seconds": h.seconds,
            "hydro_particle_steps_per_s": h.particle_steps as f64 / h.seconds,
            "strength_damage_seconds": s.seconds,
            "strength_damage_particle_steps_per_s": s.particle_steps as f64 / s.seconds,
            "damage_stage_seconds": s.damage_seconds,
            "cost_ratio": s.per_ps / h.per_ps,
            "cost_ratio_fastest_step": s.per_ps_min / h.per_ps_min,
            "cost_ratio_goal": 1.6,
            "bytes_per_cell_hydro": h.bytes_per_cell,
            "bytes_per_cell": s.bytes_per_cell,
            "bytes_per_cell_goal": 400.0,
            "state_hash_hydro": format!("{:016x}", h.hash),
            "state_hash": format!("{:016x}", s.hash),
        }))
    })
}

/// The benchmark on 64³: with `threads` = None, one run on 1 thread and one on all cores.
pub fn run(threads: Option<usize>) -> Vec<serde_json::Value> {
    let list = match threads {
        Some(t) => vec![t.max(1)],
        None => {
            let all = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
            if all > 1 {
                vec![1, all]
            } else {
                vec![1]
            }
        }
    };
    list.into_iter()
        .map(|t| run_one(64, 10, t).unwrap_or_else(|e| serde_json::json!({ "benchmark": "hydro-strength-damage", "threads": t, "error": e })))
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn small_run_reports_the_ratio_and_memory() {
        let v = super::run_one(8, 2, 1).unwrap();
        let r = v["cost_ratio"].as_f64().unwrap();
        assert!(r.is_finite() && r > 0.0, "{v}");
        // strength and damage add 7×8 + 2×8 + 1 bytes per particle, one particle per cell
        let extra = v["bytes_per_cell"].as_f64().unwrap() - v["bytes_per_cell_hydro"].as_f64().unwrap();
        assert!(extra >= 73.0, "{v}");
    }
}
