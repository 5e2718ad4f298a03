//! The between-pulse quasi-static relaxation (`solver::relax`, `numerics.quasi_static`)
//! through the run pipeline: a two-pulse train whose first inter-pulse state is kept as a
//! snapshot (`output.snapshots` past the first dynamic phase).
//!
//! 1. The Gaussian-heated graphite cylinder of validation/solid-heated-cylinder (plane
//!    strain, free outer surface, no conduction; radius 5σ here, Δx = σ/4): after the
//!    first bunch and the relaxation,
//!    the centre stress −αE T0/(2(1−ν)) and the peak hoop stress 0.109 αE T0/(1−ν) (finite
//!    radius form, `validate::solid::gaussian_cylinder`) within 5 %, T0 fitted to the
//!    deposited temperature field.
//! 2. A uniformly heated free graphite box (no beam energy): it ends stress-free (faces on
//!    cell faces; with misaligned faces it does not yet, an ignored test).
//! 3. The energy balance: the damped kinetic energy is reported and closes the balance.

use fpic::io::results::{Field, Snapshot};
use fpic::scene::{load, Scene, SceneInput};
use fpic::solver::{run, RunOptions, RunOutcome};
use std::path::Path;

fn scene(file: &str, sets: &[&str]) -> Scene {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    load(&SceneInput::Scene(root.join(file)), &sets).unwrap_or_else(|d| panic!("{}", fpic::scene::format_diags(&d)))
}

fn field<'a>(s: &'a Snapshot, name: &str) -> &'a [f64] {
    &s.fields.iter().find(|f: &&Field| f.name == name).unwrap_or_else(|| panic!("no field {name}")).data
}

/// The first inter-pulse snapshot, checked to be the relaxed state at the second pulse.
fn relaxed(out: &RunOutcome, period: f64) -> &Snapshot {
    let snap = out.results.snapshots.last().expect("a snapshot after the first pulse");
    assert!((snap.time - period).abs() < 1e-9 * period, "snapshot at {} s, expected the second pulse's start {period} s", snap.time);
    let r = &out.verdict["pulses"][0]["relaxation"];
    assert_eq!(r["converged"], true, "relaxation: {r}");
    eprintln!("relaxation after pulse 0: {r}");
    snap
}

/// Energy bookkeeping: the damped kinetic energy is the sum of the pulses' relaxations,
/// is in the history, and closes the balance (without it the balance would be off by it).
fn check_energy(out: &RunOutcome) {
    let v = &out.verdict;
    let damped = v["energy"]["damped_kinetic_J"].as_f64().expect("energy.damped_kinetic_J");
    let per_pulse: f64 = v["pulses"].as_array().unwrap().iter().filter_map(|p| p["relaxation"]["damped_energy_J"].as_f64()).sum();
    assert!(damped > 0.0, "damped energy {damped}");
    assert!((damped - per_pulse).abs() <= 1e-12 * damped, "damped {damped} vs Σ pulses {per_pulse}");
    let h = &out.results.history;
    let col = |n: &str| h.columns.iter().position(|c| c == n).unwrap_or_else(|| panic!("no history column {n}"));
    let last = h.rows.last().unwrap();
    assert_eq!(last[col("damped_energy_J")], damped);
    let (e0, e1, dep) = (h.rows[0][col("total_energy_J")], last[col("total_energy_J")], last[col("deposited_energy_J")]);
    let bal = v["energy"]["balance_error_relative"].as_f64().unwrap();
    let scale = e0.abs() + dep;
    eprintln!("energy: initial {e0:.6e} J, final {e1:.6e} J, deposited {dep:.6e} J, damped {damped:.6e} J ({:.2e} of the scale), balance {bal:.2e}", damped / scale);
    assert!(bal < 1e-10, "energy balance {bal}");
    assert!(((e1 - e0 - dep + damped) / scale).abs() < 1e-10, "history balance");
    assert!(damped / scale > 1e3 * bal.max(1e-16), "the damped energy must matter to the balance: {damped} J");
}

#[test]
fn heated_cylinder_between_pulses_matches_the_quasi_static_solution() {
    let period = 1e-3;
    let s = scene(
        "validation/solid-heated-cylinder/scene.toml",
        &[
            "target.domain.min=[\"-5.5 mm\", \"-5.5 mm\", \"0 mm\"]",
            "target.domain.max=[\"5.5 mm\", \"5.5 mm\", \"0.5 mm\"]",
            "target.body.0.shape={ type = \"cylinder\", axis = \"z\", base = [\"0 mm\", \"0 mm\", \"0 mm\"], radius = \"5 mm\", length = \"0.5 mm\" }",
            "beam.pulses.count=2",
            "beam.pulses.period=\"1 ms\"",
            "numerics.end_time=\"0.5 us\"",
            "output.snapshots=[\"0.5 ms\"]",
        ],
    );
    let out = run(&s, &RunOptions::default()).unwrap();
    let snap = relaxed(&out, period);
    let g = &out.results.grid;
    let (t, mp, mat) = (field(snap, "temperature"), field(snap, "max_principal_stress"), field(snap, "material_id"));
    // the moduli and expansion the scheme uses (as validate::solid::heated_cylinder)
    let m = &s.target.materials[0];
    let fpic::material::EosSpec::MieGruneisen { gamma0, c0, .. } = m.eos else { panic!("graphite: Mie-Grüneisen expected") };
    let rho0 = m.density;
    let kb = rho0 * c0 * c0;
    let gm = fpic::material::strength::StrengthModel::from_material(m).unwrap().shear_modulus(rho0, 0.0, 300.0);
    let e_mod = 9.0 * kb * gm / (3.0 * kb + gm);
    let nu = (3.0 * kb - 2.0 * gm) / (2.0 * (3.0 * kb + gm));
    let fpic::material::Prop::Const(cp) = m.heat_capacity else { panic!("constant Cp expected") };
    let alpha = gamma0 * rho0 * cp / (3.0 * kb);
    let (sig, b) = (1e-3, 5e-3);
    // T0: least squares of the cell temperature rise against exp(−r²/2σ²) within 3σ
    let (mut num, mut den) = (0.0, 0.0);
    for c in 0..g.cells() {
        let [i, j, k] = g.ijk(c);
        let x = g.cell_center(i, j, k);
        let r2 = x[0] * x[0] + x[1] * x[1];
        if mat[c] >= 0.0 && r2 < 9.0 * sig * sig {
            let w = (-r2 / (2.0 * sig * sig)).exp();
            num += (t[c] - 300.0) * w;
            den += w * w;
        }
    }
    let t0 = num / den;
    assert!((40.0..60.0).contains(&t0), "T0 = {t0} K (the scene aims at ≈ 50 K)");
    let unit = alpha * e_mod * t0 / (1.0 - nu);
    // centre: the largest principal stress of the 4 central columns is σ_r = σ_θ
    let (mut centre, mut centre_ref, mut n) = (0.0, 0.0, 0.0);
    // σ_θ along +x: the rows next to the axis
    let mut row: Vec<(f64, f64)> = vec![];
    for c in 0..g.cells() {
        let [i, j, k] = g.ijk(c);
        let x = g.cell_center(i, j, k);
        if mat[c] < 0.0 {
            continue;
        }
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        if x[0].abs() < g.dx[0] && x[1].abs() < g.dx[1] {
            centre += mp[c];
            centre_ref += unit * fpic::validate::solid::gaussian_cylinder(r, sig, 1.0, 1.0, 1.0, 0.0, Some(b)).0;
            n += 1.0;
        }
        if x[1].abs() < g.dx[1] && x[0] > 0.0 {
            row.push((x[0], mp[c]));
        }
    }
    let (centre, centre_ref) = (centre / n, centre_ref / n);
    // mean over the rows y = ±Δy/2 and the z cells, per x
    row.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut pts: Vec<(f64, f64, f64)> = vec![];
    for (x, v) in row {
        match pts.last_mut() {
            Some(p) if (p.0 - x).abs() < 1e-9 => {
                p.1 += v;
                p.2 += 1.0;
            }
            _ => pts.push((x, v, 1.0)),
        }
    }
    let pts: Vec<(f64, f64)> = pts.into_iter().map(|p| (p.0, p.1 / p.2)).collect();
    let km = (1..pts.len() - 1).max_by(|&a, &b| pts[a].1.total_cmp(&pts[b].1)).unwrap();
    // parabola through the largest value and its neighbours
    let ((x0, y0), (x1, y1), (x2, y2)) = (pts[km - 1], pts[km], pts[km + 1]);
    let (d1, d2) = ((y1 - y0) / (x1 - x0), (y2 - y1) / (x2 - x1));
    let a2 = (d2 - d1) / (x2 - x0);
    let xv = 0.5 * (x0 + x1) - d1 / (2.0 * a2);
    let peak = y1 + d1 * (xv - x1) + a2 * (xv - x0) * (xv - x1);
    let (c_pk, r_pk) = fpic::validate::solid::gaussian_cylinder_peak_hoop_finite(b / sig);
    let peak_ref = c_pk * unit;
    eprintln!(
        "T0 {t0:.2} K; centre {:.4} MPa vs {:.4} MPa ({:+.2} %); peak hoop {:.4} MPa at {:.3} mm vs {:.4} MPa at {:.3} mm ({:+.2} %)",
        centre / 1e6,
        centre_ref / 1e6,
        100.0 * (centre / centre_ref - 1.0),
        peak / 1e6,
        xv * 1e3,
        peak_ref / 1e6,
        r_pk * sig * 1e3,
        100.0 * (peak / peak_ref - 1.0)
    );
    assert!(centre_ref < 0.0 && peak_ref > 0.0);
    assert!((centre / centre_ref - 1.0).abs() < 0.05, "centre stress {centre} vs {centre_ref}");
    assert!((peak / peak_ref - 1.0).abs() < 0.05, "peak hoop stress {peak} vs {peak_ref}");
    check_energy(&out);
}

/// A uniformly heated free graphite box (320 K at its 300 K density: a uniform thermal
/// pressure p0 that the relaxation must release entirely; free faces on every side, no
/// beam energy) with the faces `min`, `max` (mm) in 0.5 mm cells: the run, p0, and the
/// largest von Mises and |mean stress| of the relaxed cells over p0.
fn heated_box(min: [f64; 3], max: [f64; 3]) -> (RunOutcome, f64, f64, f64) {
    let period = 1e-3;
    let v = |x: [f64; 3]| format!("[\"{} mm\", \"{} mm\", \"{} mm\"]", x[0], x[1], x[2]);
    let shape = format!("target.body.0.shape={{ type = \"box\", min = {}, max = {} }}", v(min), v(max));
    let s = scene(
        "validation/solid-heated-cylinder/scene.toml",
        &[
            "target.domain.min=[\"-3 mm\", \"-3 mm\", \"-3 mm\"]",
            "target.domain.max=[\"3 mm\", \"3 mm\", \"3 mm\"]",
            "target.domain.cell=\"0.5 mm\"",
            "target.domain.boundary={ x = \"free\", y = \"free\", z = \"free\" }",
            &shape,
            "target.body.0.initial={ temperature = \"320 K\" }",
            "physics.deposition=false",
            "beam.pulses.count=2",
            "beam.pulses.period=\"1 ms\"",
            "numerics.end_time=\"0.1 us\"",
            "output.snapshots=[\"0.5 ms\"]",
        ],
    );
    let out = run(&s, &RunOptions::default()).unwrap();
    let p0 = out.results.history.rows[0][out.results.history.columns.iter().position(|c| c == "max_pressure_Pa").unwrap()];
    let snap = relaxed(&out, period);
    let (vm, p, mat) = (field(snap, "von_mises"), field(snap, "pressure"), field(snap, "material_id"));
    let (mut vm_max, mut p_max) = (0.0f64, 0.0f64);
    for c in 0..vm.len() {
        if mat[c] >= 0.0 {
            vm_max = vm_max.max(vm[c].abs());
            p_max = p_max.max(p[c].abs());
        }
    }
    eprintln!("initial pressure {p0:.4e} Pa; relaxed: max von Mises {vm_max:.3e} Pa ({:.2e} p0), max |mean stress| {p_max:.3e} Pa ({:.2e} p0)", vm_max / p0, p_max / p0);
    assert!(p0 > 1e6, "initial thermal pressure {p0} Pa");
    (out, p0, vm_max / p0, p_max / p0)
}

#[test]
fn uniformly_heated_free_body_relaxes_stress_free() {
    // faces on cell faces
    let (out, _, vm, p) = heated_box([-2.0, -1.5, -1.0], [2.0, 1.5, 1.0]);
    // the relaxation leaves ~1e-4 of the out-of-balance displacement (tolerance 1e-8)
    assert!(vm < 1e-3, "residual von Mises {vm} p0");
    assert!(p < 1e-3, "residual mean stress {p} p0");
    assert_eq!(out.verdict["pulses"][0]["relaxation"]["nodal"], true);
    check_energy(&out);
}

/// The box with its faces 0.2–0.8 of a cell off the cell faces. FAILS (README, Known
/// limitations): 1.14e-2 p0 von Mises and 1.64e-3 p0 mean stress in 874 steps (main at
/// 0962d9e and 05f95ca), largest at the edges of two partial-cell layers; what is left
/// sits in near-null modes the damped relaxation does not resolve (the coarse-space
/// correction tried on branch `relax` gave 1.98e-2 p0); ignored until the relaxation
/// resolves them. The figure moved from 8.55e-3 / 1.98e-3 p0 in 2848 steps with 88ea53c
/// (the Christensen-limited expansion viscosity, Q_e 0.25 → 1.0): the stop rule catches
/// the slow modes at another point of a different damping path; at tolerance 1e-12 both
/// reach the 20,000-step cap, at 5.1e-3 p0 (05f95ca) and 5.0e-3 p0 (a38c18d, its parent).
#[test]
#[ignore]
fn misaligned_heated_free_body_relaxes_stress_free() {
    let (out, _, vm, p) = heated_box([-2.2, -1.35, -0.9], [1.9, 1.6, 1.15]);
    assert!(vm < 1e-3, "residual von Mises {vm} p0");
    assert!(p < 1e-3, "residual mean stress {p} p0");
    check_energy(&out);
}
