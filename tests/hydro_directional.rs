//! The directional compression viscosity (`HydroParams::q_directional`,
//! `hydro::DirectionalQ`) with the kinetic power at floored nodes
//! (`HydroParams::floored_particle_power`): conservation to round-off and thread-count
//! independence.
use fpic::grid::{Boundary, Grid};
use fpic::hydro::{totals, HydroParams, HydroStage};
use fpic::particles::init::{fill, CellInit};
use fpic::particles::Particles;
use fpic::validate::hydro::gas;

/// A hot off-centre ball in a box (walls in x, periodic y, free z: floored nodes at the top),
/// with a converging velocity field so that shocks form at an angle to the grid.
fn blast(g: &Grid, st: &HydroStage) -> Particles {
    fill(g, &st.eos, |x| {
        let d = [x[0] - 0.45, x[1] - 0.5, x[2] - 0.4];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
        (x[2] < 0.85).then_some(CellInit { body: 0, material: 0, rho: 1.0 + 0.5 * (x[0] > 0.6) as u8 as f64, e_internal: if r < 0.15 { 20.0 } else { 0.5 }, u: [-0.5 * d[0] / r, -0.5 * d[1] / r, -0.5 * d[2] / r] })
    })
    .unwrap()
}

/// The initial and final particles, the energy floors counted, and what left through the
/// free z face (mass, energy, y momentum).
fn run(threads: usize, steps: usize) -> (Particles, Particles, u64, [f64; 3]) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let n = 16;
        let mut g = Grid::new([0.0; 3], [1.0 / n as f64; 3], [n, n, n]);
        g.boundary = [Boundary::Wall, Boundary::Periodic, Boundary::Free];
        let mut st = HydroStage::new(&g, &[gas(1.4)], HydroParams { q_limiter: true, q_directional: true, floored_particle_power: true, ..HydroParams::default() }).unwrap();
        let p0 = blast(&g, &st);
        let mut p = p0.clone();
        for _ in 0..steps {
            let (dt, _) = st.cfl_limit(&g, &p);
            st.step(&g, &mut p, dt).unwrap();
        }
        (p0, p, st.floor_counts.energy, [st.lost.lost_mass, st.lost.lost_energy, st.lost.lost_momentum[1]])
    })
}

#[test]
fn directional_q_conserves_and_is_thread_independent() {
    let (p0, a, floors, [lost_m, lost_e, lost_py]) = run(1, 40);
    let (t0, t1) = (totals(&p0), totals(&a));
    let scale: f64 = (0..p0.len()).map(|i| p0.mass[i] * (p0.u[0][i].powi(2) + p0.u[1][i].powi(2) + p0.u[2][i].powi(2)).sqrt()).sum();
    assert_eq!(floors, 0);
    assert!(((t1.energy + lost_e - t0.energy) / t0.energy).abs() < 1e-13, "energy {} → {} + {lost_e} lost", t0.energy, t1.energy);
    assert!(((t1.mass + lost_m - t0.mass) / t0.mass).abs() < 1e-14);
    // walls in x take momentum; y is periodic, z free (what leaves through it is counted)
    assert!((t1.momentum[1] + lost_py - t0.momentum[1]).abs() < 1e-13 * scale, "y momentum {} → {}", t0.momentum[1], t1.momentum[1]);
    for t in [2, 3] {
        let (_, b, _, _) = run(t, 40);
        assert_eq!(a.len(), b.len());
        for (f, h) in [(&a.e, &b.e), (&a.x[2], &b.x[2]), (&a.u[0], &b.u[0])] {
            assert!(f.iter().zip(h).all(|(x, y)| x.to_bits() == y.to_bits()), "{t} threads differ from 1");
        }
    }
}
