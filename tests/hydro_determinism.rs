//! Results do not depend on the thread count (coloured scatter, fixed chunks).
use fpic::grid::{Boundary, Grid};
use fpic::hydro::{HydroParams, HydroStage};
use fpic::particles::init::{fill, CellInit};
use fpic::validate::hydro::gas;

fn run(threads: usize, shape: [usize; 3], boundary: [Boundary; 3]) -> Vec<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let n = 12;
        let mut g = Grid::new([0.0; 3], [1.0 / n as f64; 3], shape);
        g.boundary = boundary;
        let mut st = HydroStage::new(&g, &[gas(1.4)], HydroParams::default()).unwrap();
        let mut p = fill(&g, &st.eos, |x| {
            let r2 = (x[0] - 0.5).powi(2) + (x[1] - 0.5).powi(2) + (x[2] - 0.9).powi(2);
            (x[2] < 1.7).then_some(CellInit { body: (x[2] > 1.2) as u16, material: 0, rho: 1.0, e_internal: if r2 < 0.05 { 20.0 } else { 1.0 }, u: [0.0; 3] })
        })
        .unwrap();
        for _ in 0..30 {
            let (dt, _) = st.cfl_limit(&g, &p);
            st.step(&g, &mut p, dt).unwrap();
        }
        let mut v = p.e.clone();
        v.extend_from_slice(&p.x[2]);
        v.extend_from_slice(&p.u[1]);
        v
    })
}

fn identical(shape: [usize; 3], boundary: [Boundary; 3]) {
    let a = run(1, shape, boundary);
    for t in [2, 3] {
        let b = run(t, shape, boundary);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{t} threads differ from 1");
    }
}

#[test]
fn identical_for_one_two_and_three_threads() {
    identical([12, 12, 24], [Boundary::Periodic, Boundary::Wall, Boundary::Free]);
}

/// Periodic z (the remap window wraps) and two uneven bands of rows in the remap scatter.
#[test]
fn identical_for_any_thread_count_periodic_z() {
    identical([12, 17, 24], [Boundary::Wall, Boundary::Periodic, Boundary::Periodic]);
}
