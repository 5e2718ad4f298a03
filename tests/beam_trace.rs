//! Deposition kernel: energy bookkeeping, determinism over thread counts, stopping ions.
use fpic::beam::ions::Ion;
use fpic::beam::optics::{self, Ray};
use fpic::beam::stopping::StoppingTable;
use fpic::beam::trace::{deposit, deposit_fraction, Matter, VACUUM};
use fpic::grid::Grid;
use fpic::material::library;

fn setup(n: usize) -> (Grid, Vec<f64>, Vec<u16>, Vec<StoppingTable>) {
    let dx = 1e-3;
    let h = n as f64 * dx / 2.0;
    let grid = Grid::new([-h, -h, 0.0], [dx, dx, 4e-3], [n, n, 24]);
    let ion = Ion::parse("U-238").unwrap();
    let tabs = vec![StoppingTable::bethe(&ion, &library::graphite()).unwrap(), StoppingTable::bethe(&ion, &library::tungsten()).unwrap()];
    let mut dens = vec![0.0; grid.cells()];
    let mut mat = vec![VACUUM; grid.cells()];
    for k in 0..24 {
        for j in 0..n {
            for i in 0..n {
                let c = grid.idx(i, j, k);
                if k % 8 < 5 { mat[c] = 0; dens[c] = 1830.0; } else if k % 8 == 5 { mat[c] = 1; dens[c] = 19250.0; }
            }
        }
    }
    (grid, dens, mat, tabs)
}

fn beam() -> fpic::beam::BeamSpec { fpic::bench::deposition::bench_beam(3e-3) }

#[test]
fn energy_conserved_and_thread_count_independent() {
    let (grid, dens, mat, tabs) = setup(16);
    let m = Matter { grid: &grid, density: &dens, material: &mat, tables: &tabs };
    let mut b = beam();
    b.direction = [0.05, -0.03, 1.0];
    b.set_energy_mev_u(300.0);
    let rays = optics::rays(&b, 4000, [0.0; 3]).unwrap();
    let run = |t| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| deposit(&m, &rays).unwrap());
    let (f1, s1) = run(1);
    let (f2, s2) = run(2);
    assert_eq!(f1, f2, "field must be identical for 1 and 2 threads");
    assert_eq!(s1, s2);
    let inc: f64 = rays.iter().map(|r| r.weight * r.energy_j).sum();
    assert!(((s1.deposited_j + s1.escaped_j) - s1.incident_j).abs() <= 1e-12 * s1.incident_j);
    assert!((s1.incident_j - inc).abs() <= 1e-12 * inc);
    let sum: f64 = f1.iter().sum();
    assert!((sum - s1.deposited_j).abs() <= 1e-12 * s1.deposited_j);
    assert!(s1.deposited_j > 0.0 && s1.escaped_j > 0.0);
    // vacuum cells get nothing
    for (c, &e) in f1.iter().enumerate() { if mat[c] == VACUUM { assert_eq!(e, 0.0); } }
    // any number of rays in flight gives the same field
    let (f4, s4) = fpic::beam::trace::deposit_fraction_lanes(&m, &rays, 1.0, 4).unwrap();
    assert_eq!(f4, f1);
    assert_eq!(s4.deposited_j, s1.deposited_j);
    // fraction scales linearly
    let (_, sh) = deposit_fraction(&m, &rays, 0.25).unwrap();
    assert!((sh.deposited_j / s1.deposited_j - 0.25).abs() < 1e-12);
}

#[test]
fn stopped_ion_leaves_all_its_energy_and_exit_energy_matches_table() {
    let ion = Ion::parse("U-238").unwrap();
    let g = library::graphite();
    let t = StoppingTable::bethe(&ion, &g).unwrap();
    let grid = Grid::new([-0.5e-3, -0.5e-3, 0.0], [1e-3, 1e-3, 0.37e-3], [1, 1, 300]);
    let dens = vec![g.density; 300];
    let mat = vec![0u16; 300];
    let tabs = vec![t.clone()];
    let m = Matter { grid: &grid, density: &dens, material: &mat, tables: &tabs };
    let e0 = ion.kinetic_j(500.0);
    let ray = Ray { start: [0.0, 0.0, -1e-3], dir: [0.0, 0.0, 1.0], weight: 1.0, energy_j: e0 };
    let (f, s) = deposit(&m, &[ray]).unwrap();
    // 300 × 0.37 mm = 111 mm of graphite > range of 500 MeV/u U (3.8 g/cm² ≈ 21 mm)
    assert_eq!(s.escaped_j, 0.0);
    assert!((s.deposited_j - e0).abs() < 1e-12 * e0);
    // the deposit ends in the cell holding the CSDA range
    let last = f.iter().rposition(|&e| e > 0.0).unwrap();
    let r = t.range(500.0) * 10.0 / g.density;
    assert_eq!(last, (r / 0.37e-3) as usize);
    // energy left after the first 10 cells equals the range–energy inverse
    let dep10: f64 = f[..10].iter().sum();
    let eo = t.energy_out(500.0, g.density * 3.7e-3 * 0.1) * t.j_per_mev_u();
    assert!(((e0 - dep10) - eo).abs() < 1e-9 * e0, "{} {}", e0 - dep10, eo);
}

/// The reused per-thread buffers: a workspace that has deposited other rays, another
/// fraction, on another grid and on another thread count gives the field of a fresh call
/// bit for bit, and so do the rays ordered by entry cell.
#[test]
fn reused_workspace_and_ray_order_give_the_same_field() {
    use fpic::beam::trace::{order_rays, Workspace};
    let (grid, dens, mat, tabs) = setup(16);
    let m = Matter { grid: &grid, density: &dens, material: &mat, tables: &tabs };
    let mut b = beam();
    b.direction = [0.05, -0.03, 1.0];
    b.set_energy_mev_u(300.0);
    let rays = optics::rays(&b, 3000, [0.0; 3]).unwrap();
    let (f1, s1) = deposit(&m, &rays).unwrap();
    let pool = |t| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
    let mut ws = Workspace::new();
    let mut field = vec![7.0; 3];
    pool(3).install(|| ws.deposit_into(&m, &rays[..500], 0.5, 1, &mut field)).unwrap();
    let s2 = pool(2).install(|| ws.deposit_into(&m, &rays, 1.0, 1, &mut field)).unwrap();
    assert_eq!(field, f1);
    assert_eq!(s2, s1);
    let s3 = pool(1).install(|| ws.deposit_into(&m, &rays, 1.0, 2, &mut field)).unwrap();
    assert_eq!(field, f1);
    assert_eq!(s3, s1);
    // one ray into the buffer that holds the whole beam, and into one of the grid's size
    // holding garbage: cells it does not reach are cleared
    let (fo, so) = deposit(&m, &rays[..1]).unwrap();
    assert_eq!(pool(2).install(|| ws.deposit_into(&m, &rays[..1], 1.0, 1, &mut field)).unwrap(), so);
    assert_eq!(field, fo);
    let mut junk = vec![7.0; grid.cells()];
    ws.deposit_into(&m, &rays[..1], 1.0, 1, &mut junk).unwrap();
    assert_eq!(junk, fo);
    // a grid of another size through the same workspace
    let (g8, d8, m8, _) = setup(8);
    let m_small = Matter { grid: &g8, density: &d8, material: &m8, tables: &tabs };
    let (f8, _) = deposit(&m_small, &rays).unwrap();
    pool(2).install(|| ws.deposit_into(&m_small, &rays, 1.0, 1, &mut field)).unwrap();
    assert_eq!(field, f8);
    let mut sorted = rays.clone();
    order_rays(&grid, &mut sorted);
    assert_ne!(sorted.iter().map(|r| r.start).collect::<Vec<_>>(), rays.iter().map(|r| r.start).collect::<Vec<_>>());
    let (fs, ss) = deposit(&m, &sorted).unwrap();
    assert_eq!(fs, f1);
    assert_eq!(ss, s1);
}

/// A ray of NaN or infinite weight is an error, not a panic or a NaN field.
#[test]
fn non_finite_ray_weight_is_an_error() {
    let (grid, dens, mat, tabs) = setup(8);
    let m = Matter { grid: &grid, density: &dens, material: &mat, tables: &tabs };
    let mut rays = optics::rays(&beam(), 10, [0.0; 3]).unwrap();
    for w in [f64::NAN, f64::INFINITY] {
        rays[3].weight = w;
        let e = deposit(&m, &rays).unwrap_err();
        assert!(e.contains("finite"), "{e}");
    }
}

/// Ranks emulated by threads: collectives through a shared board and a barrier.
struct ThreadComm {
    rank: usize,
    size: usize,
    board: std::sync::Arc<(std::sync::Mutex<Vec<Vec<u8>>>, std::sync::Barrier)>,
}

impl fpic::parallel::Comm for ThreadComm {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.size
    }
    fn barrier(&self) {
        self.board.1.wait();
    }
    fn all_gather_bytes(&self, data: &[u8]) -> Vec<Vec<u8>> {
        self.board.0.lock().unwrap()[self.rank] = data.to_vec();
        self.board.1.wait();
        let all = self.board.0.lock().unwrap().clone();
        self.board.1.wait();
        all
    }
    fn broadcast_bytes(&self, root: usize, data: &mut Vec<u8>) {
        *data = self.all_gather_bytes(data).swap_remove(root);
    }
    fn sum_u64(&self, v: &mut [u64]) {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let all = self.all_gather_bytes(&bytes);
        for (i, x) in v.iter_mut().enumerate() {
            *x = all.iter().map(|b| u64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap())).sum();
        }
    }
    fn exchange_bytes(&self, _dest: Option<usize>, data: &[u8], src: Option<usize>) -> Vec<u8> {
        // a ring shift: what `src` sent (enough for this test, which makes none)
        let all = self.all_gather_bytes(data);
        src.map(|s| all[s].clone()).unwrap_or_default()
    }
}

/// Run `f(comm)` on `p` emulated ranks at once; the results in rank order.
fn on_ranks<T: Send>(p: usize, f: impl Fn(&ThreadComm) -> T + Sync) -> Vec<T> {
    let board = std::sync::Arc::new((std::sync::Mutex::new(vec![Vec::new(); p]), std::sync::Barrier::new(p)));
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..p).map(|rank| {
            let c = ThreadComm { rank, size: p, board: board.clone() };
            let f = &f;
            s.spawn(move || f(&c))
        }).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

/// Ranks that each draw only their share of the ray indices (`optics::rays_range`), order
/// it by entry cell and trace it (`deposit_share_into`) get the field and bookkeeping of
/// one rank tracing the whole draw, bit for bit, for any rank count; a non-finite ray on
/// one rank is an error on every rank (no rank left waiting in a reduction).
#[test]
fn ranks_holding_only_their_share_of_the_rays_give_the_one_rank_field() {
    use fpic::beam::trace::{order_rays, Workspace};
    let (grid, dens, mat, tabs) = setup(16);
    let m = Matter { grid: &grid, density: &dens, material: &mat, tables: &tabs };
    let mut b = beam();
    b.direction = [0.05, -0.03, 1.0];
    b.momentum_spread = 2e-3;
    b.set_energy_mev_u(300.0);
    let n = 3001;
    let all = optics::rays(&b, n, [0.0; 3]).unwrap();
    let (f1, s1) = deposit_fraction(&m, &all, 0.37).unwrap();
    assert!(s1.deposited_j > 0.0 && s1.escaped_j > 0.0);
    for p in [1, 2, 3, 4] {
        let out = on_ranks(p, |c| {
            let mut rays = optics::rays_range(&b, n, [0.0; 3], fpic::parallel::share(n, p, c.rank)).unwrap();
            order_rays(&grid, &mut rays);
            let mut field = Vec::new();
            let s = Workspace::new().deposit_share_into(&m, &rays, 0.37, 1, &mut field, c).unwrap();
            (field, s)
        });
        for (r, (f, s)) in out.iter().enumerate() {
            assert!(f.iter().zip(&f1).all(|(a, b)| a.to_bits() == b.to_bits()), "{p} ranks: field of rank {r} differs from one rank's");
            assert_eq!(*s, s1, "{p} ranks, rank {r}");
        }
    }
    let errs = on_ranks(3, |c| {
        let mut rays = optics::rays_range(&b, n, [0.0; 3], fpic::parallel::share(n, 3, c.rank)).unwrap();
        if c.rank == 1 {
            rays[5].weight = f64::NAN;
        }
        Workspace::new().deposit_share_into(&m, &rays, 1.0, 1, &mut Vec::new(), c).unwrap_err()
    });
    assert!(errs.iter().all(|e| e.contains("finite")), "{errs:?}");
}
