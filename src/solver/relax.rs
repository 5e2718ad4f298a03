//! Quasi-static relaxation between pulses by dynamic relaxation: the hydro (with strength)
//! and damage stages run without deposition while every particle velocity is damped,
//! du/dt = −u/τ_d, until the body is at rest in equilibrium with its temperature field.
//! The equilibrium is the thermoelastic(-plastic) state of that field: incompatible thermal
//! strains leave residual stress, free surfaces stay traction-free, yield acts during the
//! relaxation as in the dynamic phase (a yielding residual state is kept), and fractured
//! particles carry no tension. The damage kinetics (a rate in real time) is frozen: the
//! relaxation's pseudo-time transient is not a physical history (`Stage::set_pseudo_time`).
//! The kinetic energy taken by the damping leaves the system (it is returned for the
//! energy balance); the internal energy, and so the thermal strain, is untouched.
//!
//! Damping: a mode of angular frequency ω under du/dt = F/m − u/τ_d is critically damped
//! at τ_d = 1/(2ω); then it and every faster mode decay as e^{−t/(2τ_d)} or faster. The
//! default τ_d is that of the slowest extensional mode, the free–free bar mode of the
//! largest body extent L at the longitudinal elastic speed c_L = √((K + 4G/3)/ρ):
//! T_0 = 2L/c_L, τ_d = T_0/(4π) (see Underwood 1983, "Dynamic relaxation", in
//! Computational Methods for Transient Analysis, for the critical-damping choice). Modes
//! slower than T_0 (bending of a slender body) are overdamped and converge more slowly.
//!
//! Equilibrium criterion: the kinetic energy, once the pseudo-time passed τ_d, below
//! `tolerance` × its peak during this relaxation (KE ∝ amplitude², so the default 1e-8
//! leaves 1e-4 of the out-of-balance displacement), or its peak below 1e-15 of Σ m|e| (nothing to relax,
//! round-off); or the step cap, reported as not converged.

use super::stage::{Stage, StageError, State};
use crate::particles::Particles;
use std::time::Instant;

/// Parameters of a relaxation (`[numerics] quasi_static`, `damping_time`,
/// `quasi_static_tolerance`, `quasi_static_max_steps`).
#[derive(Clone, Debug)]
pub struct QuasiStatic {
    /// Velocity damping time τ_d (s).
    pub damping_time: f64,
    /// Stop when the kinetic energy is below this fraction of its peak.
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
    /// Damping time used (s).
    pub damping_time_s: f64,
    /// Kinetic energy removed by the damping (J).
    pub damped_energy_J: f64,
    /// Kinetic energy at the end over its peak.
    pub final_ke_ratio: f64,
    /// False if the step cap ended it.
    pub converged: bool,
    /// Wall-clock time (s).
    pub wall_s: f64,
}

/// Fundamental period T_0 = 2L/c_L (s) of a body of largest extent `extent` (m) and
/// longitudinal elastic speed `c_l` (m/s); the default damping time is T_0/(4π).
pub fn default_damping_time(extent: f64, c_l: f64) -> f64 {
    2.0 * extent / c_l / (4.0 * std::f64::consts::PI)
}

/// Damp the velocities over `dt` by u ← u e^{−dt/τ}, taking the removed kinetic energy
/// out of the specific total energy `e` (so the internal energy is unchanged). Returns the
/// energy removed (J), summed in particle order.
pub fn damp(p: &mut Particles, dt: f64, tau: f64) -> f64 {
    let f = (-dt / tau).exp();
    let loss = 1.0 - f * f;
    let mut removed = 0.0;
    for i in 0..p.len() {
        let u2 = p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2);
        for a in 0..3 {
            p.u[a][i] *= f;
        }
        let de = 0.5 * u2 * loss;
        p.e[i] -= de;
        removed += p.mass[i] * de;
    }
    removed
}

/// Σ ½ m u² (J).
fn kinetic(p: &Particles) -> f64 {
    (0..p.len()).map(|i| 0.5 * p.mass[i] * (p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2))).sum()
}

/// Relax `st` to equilibrium with `stages` (hydro with strength, then damage) under the
/// velocity damping of `q`; dt is the smallest stage limit, a rejected step is retried
/// with half the dt. `st.time` and `st.step` are left as they are. An error is a step
/// that could not be made good.
pub fn relax(st: &mut State, stages: &mut [&mut dyn Stage], q: &QuasiStatic) -> Result<Relaxation, String> {
    let wall = Instant::now();
    if !(q.damping_time > 0.0 && q.damping_time.is_finite()) {
        return Err(format!("quasi-static relaxation: the damping time must be positive, got {:e} s", q.damping_time));
    }
    let e_scale: f64 = (0..st.particles.len()).map(|i| st.particles.mass[i] * st.particles.e[i].abs()).sum();
    let mut out = Relaxation { damping_time_s: q.damping_time, ..Default::default() };
    let (mut ke, mut ke_peak) = (kinetic(&st.particles), 0.0f64);
    let mut backup = st.particles.clone();
    for s in stages.iter_mut() {
        s.set_pseudo_time(true);
    }
    let r = relax_loop(st, stages, q, &mut out, &mut ke, &mut ke_peak, &mut backup, e_scale);
    for s in stages.iter_mut() {
        s.set_pseudo_time(false);
    }
    r?;
    out.final_ke_ratio = if ke_peak > 0.0 { ke / ke_peak } else { 0.0 };
    out.wall_s = wall.elapsed().as_secs_f64();
    Ok(out)
}

/// The damped steps of [`relax`] until equilibrium or the step cap.
#[allow(clippy::too_many_arguments)]
fn relax_loop(st: &mut State, stages: &mut [&mut dyn Stage], q: &QuasiStatic, out: &mut Relaxation, ke: &mut f64, ke_peak: &mut f64, backup: &mut Particles, e_scale: f64) -> Result<(), String> {
    loop {
        *ke_peak = ke_peak.max(*ke);
        if out.pseudo_time_s >= q.damping_time && (*ke <= q.tolerance * *ke_peak || *ke_peak <= 1e-15 * e_scale) {
            out.converged = true;
            break;
        }
        if out.steps >= q.max_steps {
            break;
        }
        let mut dt = stages.iter().filter_map(|s| s.dt_limit(st)).map(|l| l.dt).fold(f64::INFINITY, f64::min);
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(format!("quasi-static relaxation: no admissible time step (dt = {dt:e} s) after {} steps", out.steps));
        }
        backup.clone_from(&st.particles);
        let loss_before = st.boundary_energy_loss;
        let mut tries = 0;
        loop {
            let r = stages.iter_mut().try_for_each(|s| s.run(st, dt));
            match r {
                Ok(()) => break,
                Err(StageError::Fatal(m)) => return Err(m),
                Err(v @ StageError::Violation { .. }) => {
                    tries += 1;
                    if tries > q.max_retries {
                        return Err(format!("quasi-static relaxation: step {} rejected {tries} times (dt down to {dt:.3e} s): {v}", out.steps));
                    }
                    st.particles.clone_from(&backup);
                    st.boundary_energy_loss = loss_before;
                    for s in stages.iter_mut() {
                        s.invalidate();
                    }
                    dt *= 0.5;
                }
            }
        }
        out.damped_energy_J += damp(&mut st.particles, dt, q.damping_time);
        out.pseudo_time_s += dt;
        out.steps += 1;
        *ke = kinetic(&st.particles);
    }
    Ok(())
}
