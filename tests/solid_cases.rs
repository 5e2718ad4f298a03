//! Coarse levels of the solid validation cases (issue 6) that pass there; every level,
//! with the observed orders, runs in `fpic validate --case solid`.
use fpic::validate::solid::*;

fn check(ms: &[Metric], names: &[&str]) {
    for m in ms {
        eprintln!("{} {} {}: value {:.6e} ref {:.6e} err {:.3e} tol {:.1e} ({:.2} s)", m.case, m.resolution, m.metric, m.value, m.reference, m.error, m.tolerance, m.runtime_s);
    }
    for n in names {
        let m = ms.iter().find(|m| m.metric == *n).unwrap_or_else(|| panic!("metric {n} missing"));
        assert!(m.error <= m.tolerance, "{} {}: error {} > {}", m.case, m.metric, m.error, m.tolerance);
    }
}

#[test]
fn piston_coarse_wave_speeds_and_plastic_state() {
    // the elastic plateau (pressure, HEL stress) reaches its 3 % at level 1–2 (0.7 % at
    // level 2); at level 0 it is 8.6 % high (the precursor is 22 cells ahead of the shock)
    check(&piston(0).unwrap(), &["plastic_pressure", "elastic_speed_wall_frame", "plastic_speed_wall_frame"]);
}

#[test]
fn heated_slab_coarse_initial_pressure() {
    // the time of central tension is 2.5 % late at level 0 (1.3 % at level 2)
    check(&heated_slab_case(0).unwrap(), &["initial_pressure"]);
}

#[test]
fn spall_pair_coarse_threshold() {
    check(&heated_slab_spall(0).unwrap(), &["centre_tension_below", "centre_tension_peak_below", "fractured_particles_below", "fracture_missing_above", "first_fracture_offset_cells_above"]);
}

#[test]
fn flyer_plate_coarse_peak_pullback_and_spall_plane() {
    // the HEL plateau is 6.9 % high at level 0 (4.9 % at level 1, 2.0 % at level 2)
    check(&flyer_plate(0).unwrap(), &["peak_free_surface_velocity", "spall_pullback", "spall_plane_lagrangian"]);
}

#[test]
fn heated_cylinder_coarse() {
    check(&heated_cylinder(0).unwrap(), &["centre_stress", "peak_hoop_stress", "peak_hoop_radius"]);
}

/// A fractured particle carries no tension in the hydro's EOS pass, and its flag follows
/// its (mass-averaged) pore volume: a particle merged from fractured and intact pieces
/// with sub-critical porosity is intact again.
#[test]
fn fractured_particles_carry_no_tension_and_the_flag_follows_porosity() {
    use fpic::grid::Grid;
    use fpic::material::library;
    use fpic::particles::init::{fill, CellInit};
    use fpic::particles::DamageFields;
    use fpic::solver::stage::{Stage, State};
    use fpic::solver::stages::DamageStage;
    let al = library::aluminium();
    let g = Grid::new([0.0; 3], [1e-4; 3], [3, 1, 1]);
    let eos = vec![fpic::material::eos::build(&al.eos, &al).unwrap()];
    // stretched by 1 %: tension ~ 0.8 GPa
    let mut p = fill(&g, &eos, |_| Some(CellInit { body: 0, material: 0, rho: 0.99 * al.density, e_internal: 0.0, u: [0.0; 3] })).unwrap();
    let d = al.damage.clone().unwrap();
    // 0: intact; 1: fractured (critical porosity); 2: flagged by a merge, porosity half-critical
    p.damage = Some(DamageFields { vp: vec![d.vp0, 1.01 * d.vp_crit, 0.5 * d.vp_crit], sigma_max: vec![0.0; 3], fractured: vec![0, 1, 1] });
    fpic::hydro::eos_pass(&mut p, &eos, &[al.density], &Default::default());
    assert!(p.p[0] < -1e8, "intact particle in tension: {}", p.p[0]);
    assert_eq!(p.p[1], 0.0);
    assert_eq!(p.p[2], 0.0);
    let mut st = State::at_rest(g.clone(), vec![al.clone()], p);
    DamageStage::new(&[al.clone()]).unwrap().run(&mut st, 1e-12).unwrap();
    let f = &st.particles.damage.as_ref().unwrap().fractured;
    assert_eq!(f, &vec![0, 1, 0]);
}

/// The expansion viscosity is limited (`hydro::limited_expansion`): it vanishes where the
/// velocity is linear across a cell and its neighbours (uniform expansion, free faces
/// included) and is the full −Q_e ρ c Δx ∂u/∂x in the cell just past a kink of u(x);
/// none with Q_e = 0.
#[test]
fn expansion_viscosity_is_zero_on_a_linear_release_and_full_at_a_kink() {
    use fpic::grid::{Boundary, Grid};
    use fpic::hydro::{scatter_force, Nodes};
    use fpic::particles::init::{fill, CellInit};
    let al = fpic::material::library::aluminium();
    let eos = vec![fpic::material::eos::build(&al.eos, &al).unwrap()];
    let dx = 1e-3;
    let mut g = Grid::new([0.0; 3], [dx; 3], [8, 1, 1]);
    g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Periodic];
    let p = fill(&g, &eos, |_| Some(CellInit { body: 0, material: 0, rho: al.density, e_internal: 0.0, u: [0.0; 3] })).unwrap();
    // particles in cell order (`fill`): the first particle of each cell, and the end
    let cell_start: Vec<u32> = (0..=g.n[0]).map(|c| (0..p.len()).filter(|&i| p.x[0][i] < c as f64 * dx).count() as u32).collect();
    let (q_e, a) = (1.0, 1e4);
    let q_of = |u: &dyn Fn(f64) -> f64, q_exp: f64| -> Vec<f64> {
        let mut n = Nodes::new(&g);
        for (j, nd) in n.v.iter_mut().enumerate() {
            nd.ub[0] = u((j % (g.n[0] + 1)) as f64 * dx);
        }
        let mut q = vec![f64::NAN; p.len()];
        scatter_force(&g, &p, &cell_start, &mut n, &mut q, 0.5, 2.0, false, q_exp);
        q
    };
    let full = |i: usize| -q_e * p.rho[i] * p.c[i] * dx * a;
    // uniform expansion u = a x: linear, no viscosity anywhere
    let q = q_of(&|x| a * x, q_e);
    assert!(q.iter().all(|&v| v == 0.0), "{q:?}");
    // kink at x = 3Δx: at rest to the left, expanding at rate a to the right
    let xk = 3.0 * dx;
    let q = q_of(&|x| a * (x - xk).max(0.0), q_e);
    for i in 0..p.len() {
        let x = p.x[0][i];
        let want = if x > xk && x < xk + dx { full(i) } else { 0.0 };
        assert!((q[i] - want).abs() <= 1e-12 * full(i).abs(), "x {x}: q {} want {want}", q[i]);
    }
    assert!(q_of(&|x| a * (x - xk).max(0.0), 0.0).iter().all(|&v| v == 0.0));
}
