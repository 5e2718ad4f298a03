//! Free surfaces of bodies not at rest: a hot tungsten block releasing into vacuum (the
//! beam-heated target's situation). Before the free-surface treatment of the node update
//! (src/hydro/mod.rs, "Free surfaces") the corner particles collapsed at step 2.
use fpic::grid::{Boundary, Grid};
use fpic::hydro::stage::{HydroParams, HydroStage, LinearElastic};
use fpic::hydro::totals;
use fpic::material::{eos, library, Material};
use fpic::particles::init::{fill, push, CellInit};
use fpic::particles::{Particles, StrengthFields};

struct Run {
    e_rel: f64,
    mom_rel: f64,
    com_shift: f64,
    min_rho: f64,
    min_ei: f64,
    max_u: f64,
    /// Spread of the extents −x_min vs x_max − L about the centre, over axes (m).
    asym: f64,
    steps: usize,
}

fn run(p: Particles, g: &Grid, strength: bool, steps: usize) -> Result<Run, String> {
    run_mat(p, g, &library::tungsten(), strength, steps)
}

fn run_mat(mut p: Particles, g: &Grid, m: &Material, strength: bool, steps: usize) -> Result<Run, String> {
    let mut h = HydroStage::new(g, &[m.clone()], HydroParams::default())?;
    if strength {
        let n = p.len();
        p.strength = Some(StrengthFields { s: std::array::from_fn(|_| vec![0.0; n]), eps_p: vec![0.0; n] });
        h = h.with_deviator(Box::new(LinearElastic { g: vec![m.shear_at(300.0)] }));
    }
    let com = |p: &Particles| -> [f64; 3] {
        let mt: f64 = p.mass.iter().sum();
        std::array::from_fn(|a| (0..p.len()).map(|i| p.mass[i] * p.x[a][i]).sum::<f64>() / mt)
    };
    let t0 = totals(&p);
    let c0 = com(&p);
    let mut min_rho = f64::INFINITY;
    let mut min_ei = f64::INFINITY;
    let mut max_u: f64 = 0.0;
    let mut done = 0;
    for step in 0..steps {
        let (dt, _) = h.cfl_limit(g, &p);
        h.step(g, &mut p, dt).map_err(|v| format!("step {step}: {v:?}"))?;
        for i in 0..p.len() {
            if !(p.rho[i] > 0.0 && p.e[i].is_finite() && p.x[0][i].is_finite()) {
                return Err(format!("step {step}: particle {i} rho {} e {}", p.rho[i], p.e[i]));
            }
            min_rho = min_rho.min(p.rho[i] / m.density);
            min_ei = min_ei.min(p.internal_energy(i));
            max_u = max_u.max((0..3).map(|a| p.u[a][i].powi(2)).sum::<f64>().sqrt());
        }
        done += 1;
    }
    assert_eq!(h.floor_counts.energy + h.floor_counts.density, 0, "EOS floors used");
    assert_eq!(h.lost.lost_mass, 0.0, "matter left the domain");
    let t1 = totals(&p);
    let c1 = com(&p);
    // momentum scale: Σ m |u|
    let ms: f64 = (0..p.len()).map(|i| p.mass[i] * (0..3).map(|a| p.u[a][i].powi(2)).sum::<f64>().sqrt()).sum();
    let mom_rel = (0..3).map(|a| (t1.momentum[a] - t0.momentum[a]).abs()).fold(0.0, f64::max) / ms.max(1e-300);
    let com_shift = (0..3).map(|a| (c1[a] - c0[a]).abs()).fold(0.0, f64::max);
    let mut asym: f64 = 0.0;
    for a in 0..3 {
        let lo = (0..p.len()).map(|i| p.x[a][i] - 0.5 * p.h[a][i]).fold(f64::INFINITY, f64::min);
        let hi = (0..p.len()).map(|i| p.x[a][i] + 0.5 * p.h[a][i]).fold(f64::NEG_INFINITY, f64::max);
        asym = asym.max(((c0[a] - lo) - (hi - c0[a])).abs());
    }
    Ok(Run { e_rel: (t1.energy - t0.energy).abs() / t0.energy.abs(), mom_rel, com_shift, min_rho, min_ei, max_u, asym, steps: done })
}

fn tungsten_block(g: &Grid, e0: f64, lo: f64, hi: f64) -> Particles {
    block(g, &library::tungsten(), e0, lo, hi)
}

fn block(g: &Grid, m: &Material, e0: f64, lo: f64, hi: f64) -> Particles {
    let e = vec![eos::build(&m.eos, &m).unwrap()];
    let mut p = Particles::default();
    // cells cut by the faces get particles of the partial volume, centred in the part inside
    for k in 0..g.n[2] {
        for j in 0..g.n[1] {
            for i in 0..g.n[0] {
                let c = g.cell_center(i, j, k);
                let mut x = [0.0; 3];
                let mut h = [0.0; 3];
                let mut ok = true;
                for a in 0..3 {
                    let (c0, c1) = ((c[a] - 0.5 * g.dx[a]).max(lo), (c[a] + 0.5 * g.dx[a]).min(hi));
                    if c1 - c0 <= 0.0 {
                        ok = false;
                        break;
                    }
                    x[a] = 0.5 * (c0 + c1);
                    h[a] = c1 - c0;
                }
                if ok {
                    push(&mut p, g, &e, x, h, CellInit { body: 0, material: 0, rho: m.density, e_internal: e0, u: [0.0; 3] }).unwrap();
                }
            }
        }
    }
    p
}

fn grid() -> Grid {
    let mut g = Grid::new([0.0; 3], [1e-3; 3], [10, 10, 10]);
    g.boundary = [Boundary::Free; 3];
    g
}

fn check(r: &Run, what: &str) {
    eprintln!(
        "{what}: {} steps, energy rel {:.3e}, momentum rel {:.3e}, com shift {:.3e} m, asym {:.3e} m, min rho/rho0 {:.4}, min e_int {:.3e}, max |u| {:.3e}",
        r.steps, r.e_rel, r.mom_rel, r.com_shift, r.asym, r.min_rho, r.min_ei, r.max_u
    );
    assert!(r.e_rel <= 1e-10, "{what}: energy {}", r.e_rel);
    assert!(r.mom_rel <= 1e-10, "{what}: momentum {}", r.mom_rel);
    assert!(r.com_shift <= 1e-12, "{what}: centre of mass moved {}", r.com_shift);
    assert!(r.asym <= 1e-12, "{what}: asymmetric expansion {}", r.asym);
    assert!(r.min_rho > 0.5, "{what}: density {}", r.min_rho);
    assert!(r.min_ei > 0.0, "{what}: internal energy {}", r.min_ei);
}

#[test]
fn hot_block_releases_into_vacuum() {
    let g = grid();
    let m = library::tungsten();
    let e = vec![eos::build(&m.eos, &m).unwrap()];
    let p = fill(&g, &e, |x| (0..3).all(|a| x[a] > 2e-3 && x[a] < 8e-3).then_some(CellInit { body: 0, material: 0, rho: m.density, e_internal: 1e5, u: [0.0; 3] })).unwrap();
    let r = run(p, &g, false, 300).unwrap();
    check(&r, "aligned block");
    // release: particle velocity p/(ρ c) = 3.2 GPa / (19.3e3 · 4.03e3) ≈ 41 m/s, doubled at a
    // free surface, more at the corners
    assert!(r.max_u > 10.0 && r.max_u < 200.0, "max |u| {}", r.max_u);
}

#[test]
fn hot_block_with_linear_elastic_deviator() {
    let g = grid();
    let p = tungsten_block(&g, 1e5, 2e-3, 8e-3);
    let r = run(p, &g, true, 300).unwrap();
    check(&r, "aligned block, elastic");
}

#[test]
fn hot_block_faces_not_on_cell_faces() {
    let g = grid();
    let p = tungsten_block(&g, 1e5, 2.3e-3, 7.7e-3);
    let r = run(p, &g, false, 300).unwrap();
    check(&r, "block 2.3..7.7 mm");
    let p = tungsten_block(&g, 1e5, 2.3e-3, 7.7e-3);
    let r = run(p, &g, true, 300).unwrap();
    check(&r, "block 2.3..7.7 mm, elastic");
}

#[test]
fn cold_block_stays_at_rest() {
    let g = grid();
    let p = tungsten_block(&g, 0.0, 2.3e-3, 7.7e-3);
    let r = run(p, &g, false, 100).unwrap();
    assert!(r.max_u < 1e-6, "max |u| {}", r.max_u);
}


#[test]
fn cfl_uses_longitudinal_elastic_speed_with_strength() {
    let g = grid();
    let m = library::tungsten();
    let gm = m.shear_at(300.0);
    let p = tungsten_block(&g, 0.0, 2e-3, 8e-3);
    let h = HydroStage::new(&g, &[m.clone()], HydroParams::default()).unwrap();
    let (dt_bulk, _) = h.cfl_limit(&g, &p);
    let c = p.c[0];
    let mut ps = p.clone();
    let n = ps.len();
    ps.strength = Some(StrengthFields { s: std::array::from_fn(|_| vec![0.0; n]), eps_p: vec![0.0; n] });
    let h = h.with_deviator(Box::new(LinearElastic { g: vec![gm] }));
    let (dt_el, _) = h.cfl_limit(&g, &ps);
    let expect = c / (c * c + 4.0 * gm / (3.0 * m.density)).sqrt();
    eprintln!("c {c:.1} m/s, G {gm:.3e} Pa: dt ratio {:.4} (expected {expect:.4})", dt_el / dt_bulk);
    assert!((dt_el / dt_bulk - expect).abs() < 1e-12);
    assert!(expect < 0.9);
    // no strength block on the particles: the bulk speed
    assert_eq!(h.cfl_limit(&g, &p).0, dt_bulk);
}

#[test]
fn hot_graphite_and_aluminium_blocks() {
    let g = grid();
    for (m, e0) in [(library::graphite(), 1e5), (library::graphite(), 1e6), (library::aluminium(), 1e5), (library::aluminium(), 1e6)] {
        let e = eos::build(&m.eos, &m).unwrap();
        let p0 = fpic::material::eos::Eos::eval(&e, m.density, e0).p;
        for (lo, hi) in [(2e-3, 8e-3), (2.3e-3, 7.7e-3)] {
            let r = run_mat(block(&g, &m, e0, lo, hi), &g, &m, true, 200).unwrap();
            check(&r, &format!("{} e0 {e0:e} (p0 {p0:.3e} Pa) {lo}..{hi}, elastic", m.name));
        }
    }
}

#[test]
fn free_surface_release_is_thread_count_independent() {
    let g = grid();
    let m = library::tungsten();
    let go = |threads: usize| -> Particles {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut p = tungsten_block(&g, 1e5, 2.3e-3, 7.7e-3);
            let mut h = HydroStage::new(&g, &[m.clone()], HydroParams::default()).unwrap();
            for _ in 0..40 {
                let (dt, _) = h.cfl_limit(&g, &p);
                h.step(&g, &mut p, dt).unwrap();
            }
            p
        })
    };
    let (a, b) = (go(1), go(3));
    assert_eq!(a.len(), b.len());
    for i in 0..a.len() {
        assert_eq!(a.e[i].to_bits(), b.e[i].to_bits());
        for k in 0..3 {
            assert_eq!(a.x[k][i].to_bits(), b.x[k][i].to_bits());
            assert_eq!(a.u[k][i].to_bits(), b.u[k][i].to_bits());
        }
    }
}
