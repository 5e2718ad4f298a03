//! Tests of the ADI conduction solver against exact discrete results, conservation and
//! stiffness (issue 7).

use fpic::grid::Grid;
use fpic::material::{library, Material, Prop};
use fpic::thermal::adi::{explicit_dt_limit, BoundaryCondition, Conduction, ThermalParams};
use fpic::thermal::{heat_content, VACUUM};
use std::f64::consts::PI;

fn const_material(k: f64, cp: f64, rho: f64, eps: f64) -> Material {
    let mut m = library::copper();
    m.name = "test".into();
    m.conductivity = Prop::Const(k);
    m.heat_capacity = Prop::Const(cp);
    m.density = rho;
    m.emissivity = Prop::Const(eps);
    m
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Insulated box, constant properties: the heat content is conserved to round-off, even
/// with a step far beyond the explicit limit.
#[test]
fn insulated_box_conserves_heat_to_round_off() {
    let g = Grid::new([0.0; 3], [1e-3, 1.5e-3, 0.8e-3], [12, 10, 9]);
    let m = const_material(100.0, 700.0, 2000.0, 0.5);
    let mats = vec![m];
    let mut rng = Rng(7);
    let mut t: Vec<f64> = (0..g.cells()).map(|_| 300.0 + 1000.0 * rng.next()).collect();
    let rho = vec![2000.0; g.cells()];
    let mat = vec![0u16; g.cells()];
    let v = g.cell_volume();
    let h0 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
    let mut c = Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Insulated)).unwrap();
    let dte = explicit_dt_limit(&g, &t, &rho, &mat, &mats).unwrap();
    for _ in 0..10 {
        let info = c.step(&mut t, &rho, &mat, &mats, 50.0 * dte).unwrap();
        assert_eq!(info.iterations, 1);
        assert_eq!(info.boundary_loss, 0.0);
    }
    let h1 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
    let rel = ((h1 - h0) / h0).abs();
    assert!(rel < 1e-13, "relative heat change {rel:e}");
}

/// Insulated box with graphite k(T), Cp(T): Picard converges, and the exact heat content
/// ∫ρCp dT changes by no more than the Picard tolerance allows.
#[test]
fn insulated_graphite_nonlinear_conserves_exact_heat_content() {
    let g = Grid::new([0.0; 3], [1e-3; 3], [10, 10, 10]);
    let mats = vec![library::graphite()];
    let mut t: Vec<f64> = (0..g.cells())
        .map(|c| {
            let [i, j, k] = g.ijk(c);
            if i < 5 && j < 5 && k < 5 {
                2000.0
            } else {
                400.0
            }
        })
        .collect();
    let rho = vec![1830.0; g.cells()];
    let mat = vec![0u16; g.cells()];
    let v = g.cell_volume();
    let mut p = ThermalParams::uniform(BoundaryCondition::Insulated);
    p.picard_tol = 1e-8;
    let mut c = Conduction::new(&g, p).unwrap();
    let h0 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
    let mut iters = 0;
    for _ in 0..5 {
        let info = c.step(&mut t, &rho, &mat, &mats, 5e-3).unwrap();
        iters += info.iterations;
        assert!(info.balance_residual.abs() < 1e-9 * h0.abs(), "{:?}", info);
    }
    let h1 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
    assert!(((h1 - h0) / h0).abs() < 1e-10, "{:e}", (h1 - h0) / h0);
    assert!(iters >= 10, "a nonlinear step takes more than one pass ({iters})");
}

/// One step on a separable discrete eigenmode against the exact Douglas–Gunn amplification
/// G = 1 − Σa / Π(1 + a_i/2), a_i = Δt λ_i.
#[test]
fn douglas_gunn_amplification_of_a_3d_mode_is_exact() {
    let n = [16usize, 12, 10];
    let dx = [1e-3, 0.7e-3, 1.3e-3];
    let g = Grid::new([0.0; 3], dx, n);
    let (k, cp, rho) = (50.0, 500.0, 4000.0);
    let kappa = k / (rho * cp);
    let mats = vec![const_material(k, cp, rho, 0.5)];
    let base = 1000.0;
    let mode = |c: usize| {
        let ijk = g.ijk(c);
        (0..3).map(|a| (PI * (ijk[a] as f64 + 0.5) / n[a] as f64).cos()).product::<f64>()
    };
    let mut t: Vec<f64> = (0..g.cells()).map(|c| base + 100.0 * mode(c)).collect();
    let rho_v = vec![rho; g.cells()];
    let mat = vec![0u16; g.cells()];
    let dt = 2e-2;
    let mut c = Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Insulated)).unwrap();
    c.step(&mut t, &rho_v, &mat, &mats, dt).unwrap();
    let a: Vec<f64> = (0..3).map(|ax| dt * 4.0 * kappa / (dx[ax] * dx[ax]) * (PI / (2.0 * n[ax] as f64)).sin().powi(2)).collect();
    let gx = 1.0 - a.iter().sum::<f64>() / a.iter().map(|ai| 1.0 + 0.5 * ai).product::<f64>();
    for cc in 0..g.cells() {
        let ex = base + 100.0 * gx * mode(cc);
        assert!((t[cc] - ex).abs() < 1e-10, "cell {cc}: {} vs {ex}", t[cc]);
    }
}

/// Steps 1e4× the explicit limit: bounded (rough initial data stays within its range),
/// and the time error of a smooth mode falls at second order.
#[test]
fn stiff_steps_are_bounded_and_second_order() {
    // boundedness on rough data in 3D
    let g = Grid::new([0.0; 3], [1e-4; 3], [16, 16, 16]);
    let mats = vec![const_material(100.0, 700.0, 2000.0, 0.5)];
    let mut rng = Rng(11);
    let mut t: Vec<f64> = (0..g.cells()).map(|_| 500.0 + 200.0 * rng.next()).collect();
    let rho = vec![2000.0; g.cells()];
    let mat = vec![0u16; g.cells()];
    let dte = explicit_dt_limit(&g, &t, &rho, &mat, &mats).unwrap();
    let mut c = Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Fixed { t: 600.0 })).unwrap();
    for _ in 0..20 {
        c.step(&mut t, &rho, &mat, &mats, 1e4 * dte).unwrap();
        let (lo, hi) = t.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(lo > 500.0 - 200.0 && hi < 700.0 + 200.0, "unbounded: [{lo}, {hi}]");
    }
    // time order on a smooth 2D mode, 400 × 400 cells, Δt = 1e4, 5e3, 2.5e3 × explicit limit
    let nn = 400;
    let g = Grid::new([0.0; 3], [1e-4, 1e-4, 1e-3], [nn, nn, 1]);
    let (k, cp, r) = (100.0, 700.0, 2000.0);
    let mats = vec![const_material(k, cp, r, 0.5)];
    let kappa = k / (r * cp);
    let mode = |c: usize| {
        let [i, j, _] = g.ijk(c);
        (PI * (i as f64 + 0.5) / nn as f64).cos() * (PI * (j as f64 + 0.5) / nn as f64).cos()
    };
    let t0: Vec<f64> = (0..g.cells()).map(|c| 1000.0 + 100.0 * mode(c)).collect();
    let rho = vec![r; g.cells()];
    let mat = vec![0u16; g.cells()];
    let dte = explicit_dt_limit(&g, &t0, &rho, &mat, &mats).unwrap();
    let lam = 2.0 * 4.0 * kappa / 1e-8 * (PI / (2.0 * nn as f64)).sin().powi(2);
    let t_end = 4e4 * dte;
    assert!(lam * t_end > 0.5 && lam * t_end < 3.0, "mode decays over the run: λt = {}", lam * t_end);
    let mut errs = vec![];
    for steps in [4usize, 8, 16] {
        let mut t = t0.clone();
        let mut c = Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Insulated)).unwrap();
        for _ in 0..steps {
            c.step(&mut t, &rho, &mat, &mats, t_end / steps as f64).unwrap();
        }
        // against the semi-discrete exact solution exp(−λ t)
        let amp = 100.0 * (-lam * t_end).exp();
        let e = (0..g.cells()).map(|c| (t[c] - 1000.0 - amp * mode(c)).abs()).fold(0.0, f64::max);
        errs.push(e);
    }
    let o1 = (errs[0] / errs[1]).log2();
    let o2 = (errs[1] / errs[2]).log2();
    eprintln!("dt = 1e4 dt_explicit: errors {errs:?}, orders {o1:.3}, {o2:.3}");
    assert!(o1 > 1.9 && o2 > 1.9, "time order {o1}, {o2}");
}

/// Graphite k(T), Cp(T) with steps up to 1e4× the explicit limit: Picard (default tolerance
/// 1e-3 K) converges every step, the time error falls at second order (self-convergence:
/// Δt halved three times on a fixed grid, so the spatial error cancels), and the Picard
/// tolerance moves the result by far less than the time error of the finest step (the
/// accuracy check of the linearisation).
#[test]
fn stiff_nonlinear_steps_converge_at_second_order_with_picard() {
    let nn = 320;
    let g = Grid::new([0.0; 3], [1e-4, 1e-4, 1e-3], [nn, nn, 1]);
    let mats = vec![library::graphite()];
    let mode = |c: usize| {
        let [i, j, _] = g.ijk(c);
        (PI * (i as f64 + 0.5) / nn as f64).cos() * (PI * (j as f64 + 0.5) / nn as f64).cos()
    };
    let t0: Vec<f64> = (0..g.cells()).map(|c| 1000.0 + 500.0 * mode(c)).collect();
    let rho = vec![1830.0; g.cells()];
    let mat = vec![0u16; g.cells()];
    let dte = explicit_dt_limit(&g, &t0, &rho, &mat, &mats).unwrap();
    let t_end = 4e4 * dte;
    let run = |steps: usize, tol: f64| {
        let mut p = ThermalParams::uniform(BoundaryCondition::Insulated);
        p.picard_tol = tol;
        let mut c = Conduction::new(&g, p).unwrap();
        let mut t = t0.clone();
        let mut passes = 0;
        for _ in 0..steps {
            passes += c.step(&mut t, &rho, &mat, &mats, t_end / steps as f64).unwrap().iterations;
        }
        (t, passes)
    };
    let diff = |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    let runs: Vec<(Vec<f64>, usize)> = [4usize, 8, 16, 32].iter().map(|&s| run(s, 1e-3)).collect();
    let d: Vec<f64> = (0..3).map(|i| diff(&runs[i].0, &runs[i + 1].0)).collect();
    let (o1, o2) = ((d[0] / d[1]).log2(), (d[1] / d[2]).log2());
    let (tight, tight_passes) = run(32, 1e-8);
    let picard = diff(&runs[3].0, &tight);
    let swing = |t: &[f64]| t.iter().fold(0.0f64, |m, &x| m.max(x)) - t.iter().fold(f64::INFINITY, |m, &x| m.min(x));
    eprintln!(
        "graphite, Δt = 1e4, 5e3, 2.5e3, 1.25e3 × explicit: differences {d:?} K, orders {o1:.3}, {o2:.3}; passes {:?}; Picard 1e-3 vs 1e-8 K at 32 steps: {picard:.2e} K ({tight_passes} passes); swing {:.0} → {:.0} K",
        runs.iter().map(|r| r.1).collect::<Vec<_>>(),
        swing(&t0),
        swing(&tight)
    );
    assert!(runs[0].1 > 4 * 2, "non-linear steps take several Picard passes");
    assert!(swing(&tight) > 0.2 * swing(&t0) && swing(&tight) < 0.8 * swing(&t0), "the field evolves over the run but is not flat");
    assert!(o1 > 1.8 && o2 > 1.8, "time order {o1}, {o2}");
    // the 32-step time error is about d[2] / 3 (Richardson); the Picard error is far below
    assert!(picard < 0.05 * d[2], "Picard error {picard:e} K vs time-error estimate {:e} K", d[2] / 3.0);
}

/// Two materials in series between fixed temperatures: the steady flux is the exact
/// series-resistance value (harmonic face conductivity), to round-off.
#[test]
fn material_interface_uses_harmonic_mean() {
    let n = 20;
    let g = Grid::new([0.0; 3], [1e-3, 1e-3, 1e-3], [n, 1, 1]);
    let (k1, k2) = (10.0, 200.0);
    let mats = vec![const_material(k1, 500.0, 1000.0, 0.5), const_material(k2, 500.0, 1000.0, 0.5)];
    let mat: Vec<u16> = (0..n).map(|i| if i < 7 { 0 } else { 1 }).collect();
    let rho = vec![1000.0; n];
    let mut t = vec![400.0; n];
    let mut p = ThermalParams::uniform(BoundaryCondition::Insulated);
    p.domain[0] = BoundaryCondition::Fixed { t: 300.0 };
    p.domain[1] = BoundaryCondition::Fixed { t: 500.0 };
    p.theta = 1.0; // backward Euler: fast to the steady state
    let mut c = Conduction::new(&g, p).unwrap();
    for _ in 0..40 {
        c.step(&mut t, &rho, &mat, &mats, 1e3).unwrap();
    }
    let q = 200.0 / (7e-3 / k1 + 13e-3 / k2);
    // exact piecewise-linear profile at the cell centres
    for i in 0..n {
        let x = (i as f64 + 0.5) * 1e-3;
        let ex = if x < 7e-3 { 300.0 + q * x / k1 } else { 300.0 + q * 7e-3 / k1 + q * (x - 7e-3) / k2 };
        assert!((t[i] - ex).abs() < 1e-9, "cell {i}: {} vs {ex}", t[i]);
    }
    // the boundary loss of one more step is zero net (steady): in at one end, out at the other
    let info = c.step(&mut t, &rho, &mat, &mats, 1e3).unwrap();
    assert!(info.boundary_loss.abs() < 1e-9 * q * 1e-6 * 1e3, "{}", info.boundary_loss);
}

/// A body in vacuum cools from its own surface: the same box either fills the domain
/// (domain-face condition) or sits in vacuum padding (surface condition), and the two give
/// the same temperatures; vacuum cells are untouched; the energy balance closes.
#[test]
fn body_in_vacuum_cools_from_its_own_surface() {
    let mats = vec![library::graphite()];
    let bc = BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 };
    let (nb, pad) = (6usize, 2usize);
    let g1 = Grid::new([0.0; 3], [1e-3; 3], [nb; 3]);
    let n2 = nb + 2 * pad;
    let g2 = Grid::new([0.0; 3], [1e-3; 3], [n2; 3]);
    let init = |i: usize, j: usize, k: usize| 1500.0 + 50.0 * (i as f64) - 20.0 * (j as f64) + 10.0 * (k as f64);
    let mut t1: Vec<f64> = (0..g1.cells()).map(|c| { let [i, j, k] = g1.ijk(c); init(i, j, k) }).collect();
    let mut t2 = vec![77.0; g2.cells()];
    let mut mat2 = vec![VACUUM; g2.cells()];
    for k in 0..nb {
        for j in 0..nb {
            for i in 0..nb {
                let c = g2.idx(i + pad, j + pad, k + pad);
                t2[c] = init(i, j, k);
                mat2[c] = 0;
            }
        }
    }
    let rho1 = vec![1830.0; g1.cells()];
    let rho2: Vec<f64> = mat2.iter().map(|&m| if m == VACUUM { 0.0 } else { 1830.0 }).collect();
    let mat1 = vec![0u16; g1.cells()];
    let mut p1 = ThermalParams::uniform(bc);
    p1.picard_tol = 1e-9;
    let mut p2 = ThermalParams::uniform(BoundaryCondition::Insulated);
    p2.surface = bc;
    p2.picard_tol = 1e-9;
    let mut c1 = Conduction::new(&g1, p1).unwrap();
    let mut c2 = Conduction::new(&g2, p2).unwrap();
    let (mut loss1, mut loss2) = (0.0, 0.0);
    let h0 = heat_content(g2.cell_volume(), &t2, &rho2, &mat2, &mats).unwrap();
    for _ in 0..5 {
        let i1 = c1.step(&mut t1, &rho1, &mat1, &mats, 0.5).unwrap();
        let i2 = c2.step(&mut t2, &rho2, &mat2, &mats, 0.5).unwrap();
        loss1 += i1.boundary_loss;
        loss2 += i2.boundary_loss;
    }
    for k in 0..nb {
        for j in 0..nb {
            for i in 0..nb {
                let a = t1[g1.idx(i, j, k)];
                let b = t2[g2.idx(i + pad, j + pad, k + pad)];
                assert!((a - b).abs() < 1e-9 * a, "({i},{j},{k}): {a} vs {b}");
            }
        }
    }
    assert!(t2.iter().zip(&mat2).all(|(&x, &m)| m != VACUUM || x == 77.0));
    assert!(loss1 > 0.0 && ((loss1 - loss2) / loss1).abs() < 1e-9, "{loss1} vs {loss2}");
    let h1 = heat_content(g2.cell_volume(), &t2, &rho2, &mat2, &mats).unwrap();
    assert!(((h0 - h1) - loss2).abs() < 1e-8 * loss2, "heat lost {} vs boundary loss {loss2}", h0 - h1);
}

/// The result does not depend on the thread count.
#[test]
fn thread_count_does_not_change_the_result() {
    let g = Grid::new([0.0; 3], [1e-3; 3], [34, 32, 31]); // above the one-thread size
    let mats = vec![library::graphite()];
    let mut rng = Rng(5);
    let t0: Vec<f64> = (0..g.cells()).map(|_| 400.0 + 1500.0 * rng.next()).collect();
    let rho = vec![1830.0; g.cells()];
    let mut mat = vec![0u16; g.cells()];
    for c in (0..g.cells()).step_by(7) {
        mat[c] = VACUUM;
    }
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut p = ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: Some(0.7), t_inf: 300.0 });
            p.surface = BoundaryCondition::Convective { h: 50.0, t_inf: 350.0 };
            let mut c = Conduction::new(&g, p).unwrap();
            let mut t = t0.clone();
            let mut infos = vec![];
            for _ in 0..3 {
                infos.push(c.step(&mut t, &rho, &mat, &mats, 0.02).unwrap());
            }
            (t, infos)
        })
    };
    let (a, ia) = run(1);
    let (b, ib) = run(2);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(ia, ib);
}

#[test]
fn bad_input_is_an_error() {
    let g = Grid::new([0.0; 3], [1e-3; 3], [2, 2, 2]);
    let mats = vec![library::graphite()];
    let mut c = Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Insulated)).unwrap();
    let rho = vec![1830.0; 8];
    let mut t = vec![300.0; 8];
    assert!(c.step(&mut t, &rho, &[0u16; 7], &mats, 1.0).is_err());
    assert!(c.step(&mut t, &rho, &[3u16; 8], &mats, 1.0).is_err());
    assert!(c.step(&mut t, &rho, &[0u16; 8], &mats, -1.0).is_err());
    assert!(c.step(&mut t, &vec![0.0; 8], &[0u16; 8], &mats, 1.0).is_err());
    let mut p = ThermalParams::uniform(BoundaryCondition::Insulated);
    p.theta = 0.3;
    assert!(Conduction::new(&g, p).is_err());
    assert!(Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Fixed { t: -5.0 })).is_err());
}

/// `advance` crosses an interval with growing steps, retries refused steps, and its
/// energy summary closes the balance.
#[test]
fn advance_reaches_the_end_and_balances_energy() {
    let g = Grid::new([0.0; 3], [0.5e-3; 3], [12, 12, 4]);
    let mats = vec![library::graphite()];
    let mut t: Vec<f64> = (0..g.cells()).map(|c| if g.ijk(c)[0] < 4 { 1800.0 } else { 400.0 }).collect();
    let rho = vec![1830.0; g.cells()];
    let mat = vec![0u16; g.cells()];
    let v = g.cell_volume();
    let h0 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
    let mut c = Conduction::new(&g, ThermalParams::uniform(BoundaryCondition::Radiative { emissivity: None, t_inf: 300.0 })).unwrap();
    let a = c.advance(&mut t, &rho, &mat, &mats, None, 1.0, 1e-4, 0.5, 2.0).unwrap();
    assert!(a.steps >= 10 && a.steps < 40, "{a:?}");
    let h1 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
    assert!(((h0 - h1) - a.boundary_loss).abs() < 1e-6 * a.boundary_loss, "{} vs {}", h0 - h1, a.boundary_loss);
    assert!(c.advance(&mut t, &rho, &mat, &mats, None, 1.0, 0.0, 0.5, 2.0).is_err());
}
