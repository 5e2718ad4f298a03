//! Plan and stepper: the stages a scene needs, built once, and the time loop that runs
//! them (dt control, retries, the pulse train).

pub mod deposition;
pub mod diagnostics;
pub mod init;
pub mod plan;
pub mod relax;
pub mod run;
pub mod stage;
pub mod stages;
pub mod transfer;

pub use plan::Plan;
pub use run::{estimate, run, RunOptions, RunOutcome};

use crate::grid::Grid;
use crate::scene::{PlaneSpec, Scene};
use crate::verdict::{self, Energy, Numerics, Peaks, PulseSummary, VerdictDoc};
use std::collections::BTreeMap;

/// verdict.json of a run.
#[allow(clippy::too_many_arguments)]
pub fn verdict_doc(
    s: &Scene,
    plan: &Plan,
    tracker: &diagnostics::CriteriaTracker,
    pk: &diagnostics::Peaks,
    pulses: &[diagnostics::PulsePeaks],
    deposited: f64,
    damped: f64,
    balance: f64,
    grid: &Grid,
    steps: u64,
    runtime: f64,
    threads: usize,
    steady_from: Option<usize>,
) -> serde_json::Value {
    let v = verdict::evaluate(&tracker.observations());
    let modules: BTreeMap<String, bool> = plan.decisions.iter().map(|d| (d.module.to_string(), d.on)).collect();
    let doc = VerdictDoc::new(
        &s.name,
        &v,
        Peaks {
            temperature_k: pk.temperature,
            specific_energy_j_per_kg: pk.specific_energy,
            pressure_pa: pk.pressure,
            von_mises_pa: pk.von_mises,
            max_principal_stress_pa: pk.max_principal,
            plastic_strain: pk.plastic_strain,
            porosity: pk.porosity,
        },
        Energy { beam_deposited_j: deposited, balance_error_relative: balance.abs() },
        pulses
            .iter()
            .map(|p| PulseSummary {
                pulse: p.pulse,
                peak_temperature_k: p.peak_temperature_K,
                max_von_mises_pa: p.max_von_mises_Pa,
                max_principal_stress_pa: p.max_principal_stress_Pa,
                plastic_strain: p.plastic_strain,
                max_porosity: p.max_porosity,
                phase_time_s: p.phase_time_s,
            })
            .collect(),
        modules,
        Numerics { cells: grid.n, dx_m: grid.dx[0], steps, runtime_s: runtime, threads, ranks: crate::parallel::world().size() },
    );
    let mut j: serde_json::Value = serde_json::from_str(&doc.to_json_string()).unwrap_or(serde_json::Value::Null);
    if let Some(o) = j.as_object_mut() {
        let reasons: BTreeMap<String, String> = plan.decisions.iter().map(|d| (d.module.to_string(), d.reason.clone())).collect();
        o.insert("module_reasons".into(), serde_json::to_value(reasons).unwrap());
        if let Some(e) = o.get_mut("energy").and_then(|e| e.as_object_mut()) {
            // kinetic energy the between-pulse relaxations damped away (in the balance)
            e.insert("damped_kinetic_J".into(), damped.into());
        }
        if let Some(arr) = o.get_mut("criteria").and_then(|c| c.as_array_mut()) {
            for c in arr.iter_mut() {
                let kind: Option<verdict::CriterionKind> = c.get("kind").and_then(|k| serde_json::from_value(k.clone()).ok());
                if let (Some(k), Some(m)) = (kind, c.as_object_mut()) {
                    m.insert("units".into(), k.unit().into());
                }
            }
        }
        if let Some(k) = steady_from {
            o.insert(
                "cyclic_steady_state".into(),
                serde_json::json!({ "reached_at_pulse": k, "note": format!("pulses {k}.. extrapolated from the cyclic steady state (pulse-to-pulse change below numerics.steady_tolerance = {})", s.numerics.steady_tolerance) }),
            );
        }
        if let Some(arr) = o.get_mut("pulses").and_then(|p| p.as_array_mut()) {
            for (a, p) in arr.iter_mut().zip(pulses) {
                if let Some(m) = a.as_object_mut() {
                    m.insert("extrapolated".into(), p.extrapolated.into());
                    m.insert("dynamic".into(), p.dynamic.into());
                    m.insert("end_mean_temperature_K".into(), p.end_mean_temperature_K.into());
                    m.insert("residual_von_mises_Pa".into(), p.residual_von_mises_Pa.into());
                    if p.cooling_steps > 0 {
                        let mut c = serde_json::json!({ "steps": p.cooling_steps, "halved": p.cooling_halvings });
                        if let Some(e) = p.cooling_time_error_bound_K {
                            c["time_error_bound_K"] = e.into();
                        }
                        m.insert("cooling".into(), c);
                    }
                    if let Some(r) = &p.relaxation {
                        m.insert("relaxation".into(), serde_json::to_value(r).unwrap_or_default());
                    }
                }
            }
        }
    }
    j
}

fn plane(p: &PlaneSpec) -> String {
    match p {
        PlaneSpec::Waist { sigma, divergence, waist } => format!("σ {:.3} mm, divergence {:.3} mrad, waist at {:.2} mm", sigma * 1e3, divergence * 1e3, waist * 1e3),
        PlaneSpec::Twiss { alpha, beta, emittance } => format!("α {alpha:.3}, β {beta:.3} m, ε {:.3} mm mrad", emittance * 1e6),
    }
}

/// Scene summary lines for the report.
pub fn summary_lines(s: &Scene, plan: &Plan) -> Vec<(String, String)> {
    let mut v = vec![("scene".to_string(), s.name.clone())];
    let g = s.target.domain.grid();
    v.push(("grid".into(), format!("{} × {} × {} cells of {:.3} mm", g.n[0], g.n[1], g.n[2], g.dx[0] * 1e3)));
    for b in &s.target.bodies {
        let (lo, hi) = b.shape.bounds();
        v.push((
            format!("body {}", b.name),
            format!("{} — {:.1} × {:.1} × {:.1} mm, T0 {:.0} K", b.material, (hi[0] - lo[0]) * 1e3, (hi[1] - lo[1]) * 1e3, (hi[2] - lo[2]) * 1e3, b.initial.temperature),
        ));
    }
    if let Some(b) = &s.beam {
        v.push(("beam".into(), format!("{} — {} at {:.1} MeV/u", b.name, b.ion, b.energy_per_u / 1.602176634e-13)));
        v.push(("intensity".into(), format!("{:.3e} ions per bunch, {:?} bunch of {:.1} ns", b.ions_per_bunch, b.profile, b.duration * 1e9)));
        v.push(("beam x".into(), plane(&b.x)));
        v.push(("beam y".into(), plane(&b.y)));
        v.push(("pulses".into(), format!("{} every {:.3} s", b.pulses.count, b.pulses.period)));
    }
    v.push(("cooling".into(), format!("{:?}", s.target.thermal)));
    let on: Vec<&str> = plan.decisions.iter().filter(|d| d.on).map(|d| d.module).collect();
    v.push(("modules".into(), on.join(", ")));
    v
}
