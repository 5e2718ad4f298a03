//! The beam deposition on a distributed state (METHOD.md §5, issue 9): the rays are
//! spread over the ranks by transverse band ([`band_rays`]), so that the cells a rank's
//! rays cross form a narrow box of the grid, its window ([`windows`]); each step a rank
//! fetches the matter of the window's "foreign" cells from their owners, traces its rays
//! through the window only (`trace::Workspace::deposit_window`), and sends the quanta
//! deposited in every other rank's box (own cells and ghost layers) to that rank, which
//! adds them to its own (a reduce-scatter). The quanta are integers and the quantum is
//! the one-rank quantum of the whole set of rays, so every cell of a box holds the
//! one-rank field bit for bit, whatever the bands. Messages go by pairwise shifts
//! (`Comm::exchange_bytes`: at shift k rank r sends to r + k and receives from r − k), each
//! holding exactly the cells the receiver needs; no rank holds a whole-grid array.

use super::block::{self, Region};
use super::Comm;
use crate::beam::optics::Ray;
use crate::beam::stopping::StoppingTable;
use crate::beam::trace::{self, DepositSummary, WindowMatter, Workspace, VACUUM};
use crate::grid::Grid;

/// Where the ranks' cells are, whole-grid indices: every rank's own cells and its box (the
/// cells of its grid: own, ghost layers and padding), and the calling rank.
pub struct Layout {
    pub rank: usize,
    pub own: Vec<Region>,
    pub boxes: Vec<Region>,
}

/// The cells in both `a` and `b` (empty ranges when none).
pub fn intersect(a: &Region, b: &Region) -> Region {
    std::array::from_fn(|k| {
        let (lo, hi) = (a[k].start.max(b[k].start), a[k].end.min(b[k].end));
        lo..hi.max(lo)
    })
}

/// Call `f` with the index in box `within` (its cell order) of every cell of `r` ⊆
/// `within`, in cell order (x fastest).
fn for_cells(r: &Region, within: &Region, mut f: impl FnMut(usize)) {
    if block::volume(r) == 0 {
        return;
    }
    let (nx, ny) = (within[0].len(), within[1].len());
    for k in r[2].clone() {
        for j in r[1].clone() {
            let row = (j - within[1].start) * nx + (k - within[2].start) * nx * ny;
            for i in r[0].clone() {
                f(row + i - within[0].start);
            }
        }
    }
}

/// The axis the rays are banded along: of the two axes other than the one the beam
/// `dir` moves along most, the one with more cells (a tie: the lower axis).
pub fn band_axis(g: &Grid, dir: [f64; 3]) -> usize {
    let along = (0..3).fold(0, |b, a| if dir[a].abs() > dir[b].abs() { a } else { b });
    let mut t = (0..3).filter(|&a| a != along);
    let (a, b) = (t.next().unwrap_or(0), t.next().unwrap_or(1));
    if g.n[b] > g.n[a] {
        b
    } else {
        a
    }
}

fn encode_rays(rays: impl Iterator<Item = Ray>) -> Vec<u8> {
    let mut out = Vec::new();
    for r in rays {
        for x in r.start.iter().chain(&r.dir).chain([&r.weight, &r.energy_j]) {
            out.extend(x.to_le_bytes());
        }
    }
    out
}

fn decode_rays(msg: &[u8], out: &mut Vec<Ray>) -> Result<(), String> {
    if msg.len() % 64 != 0 {
        return Err(format!("deposition: a ray message of {} bytes", msg.len()));
    }
    out.extend(msg.chunks_exact(64).map(|c| {
        let v: [f64; 8] = std::array::from_fn(|k| f64::from_le_bytes(c[8 * k..8 * k + 8].try_into().unwrap_or([0; 8])));
        Ray { start: [v[0], v[1], v[2]], dir: [v[3], v[4], v[5]], weight: v[6], energy_j: v[7] }
    }));
    Ok(())
}

/// Which rank traces each column of `axis` (the column where a ray enters the grid): the
/// columns in order, cut so that every rank gets about the same share of a cost that
/// weighs the rays (the tracing work) and the columns the beam enters through (the
/// window's width) equally. `hist`: rays per column over all ranks.
pub fn bands(hist: &[u64], ranks: usize) -> Vec<usize> {
    let n: u128 = hist.iter().map(|&h| h as u128).sum();
    let k = hist.iter().filter(|&&h| h > 0).count() as u128;
    let cost = |h: u64| h as u128 * k + if h > 0 { n } else { 0 };
    let total = 2 * n * k;
    let mut before = 0u128;
    hist.iter()
        .map(|&h| {
            let c = cost(h);
            let mid = before + c / 2;
            before += c;
            if total == 0 {
                0
            } else {
                ((mid * ranks as u128 / total) as usize).min(ranks - 1)
            }
        })
        .collect()
}

/// This rank's share of a set of rays (any split over the ranks, e.g. by index) exchanged
/// so that each rank holds the rays entering the grid through its band of columns along
/// `axis` (rays that miss the grid stay where they are). The set is unchanged, so the
/// deposited field is too (exact quanta); only who traces which ray changes. Collective.
pub fn band_rays(g: &Grid, rays: Vec<Ray>, axis: usize, comm: &dyn Comm) -> Result<Vec<Ray>, String> {
    let (p, me) = (comm.size(), comm.rank());
    if p == 1 {
        return Ok(rays);
    }
    let col: Vec<Option<usize>> = rays.iter().map(|r| trace::entry_ijk(g, r).map(|c| c[axis])).collect();
    let mut hist = vec![0u64; g.n[axis]];
    for c in col.iter().flatten() {
        hist[*c] += 1;
    }
    comm.sum_u64(&mut hist);
    let band = bands(&hist, p);
    let dest = |i: usize| col[i].map_or(me, |c| band[c]);
    let mut kept: Vec<Ray> = (0..rays.len()).filter(|&i| dest(i) == me).map(|i| rays[i]).collect();
    for k in 1..p {
        let (to, from) = ((me + k) % p, (me + p - k) % p);
        let msg = encode_rays((0..rays.len()).filter(|&i| dest(i) == to).map(|i| rays[i]));
        let got = comm.exchange_bytes(Some(to), &msg, Some(from));
        decode_rays(&got, &mut kept)?;
    }
    Ok(kept)
}

/// Every rank's window (`trace::window_of` of its rays, whole-grid indices), on every
/// rank. Collective.
pub fn windows(g: &Grid, rays: &[Ray], comm: &dyn Comm) -> Vec<Region> {
    let w = trace::window_of(g, rays);
    let mine: Vec<u8> = w.iter().flat_map(|r| [r.start as u64, r.end as u64]).flat_map(|x| x.to_le_bytes()).collect();
    comm.all_gather_bytes(&mine)
        .iter()
        .map(|b| {
            let v: Vec<usize> = b.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as usize).collect();
            if v.len() == 6 {
                [v[0]..v[1], v[2]..v[3], v[4]..v[5]]
            } else {
                [0..0, 0..0, 0..0]
            }
        })
        .collect()
}

/// One deposition on a distributed state: this rank's `rays` (banded, [`band_rays`])
/// traced through its window `windows[rank]` with weights × `fraction`; `density` and
/// `material`: the matter of the rank's box (right on its own cells); `e_box` receives the
/// energy (J) deposited in every cell of the rank's box, the one-rank field bit for bit.
/// The summary is over all ranks (deposited: the quanta in the ranks' own cells).
/// Collective.
#[allow(clippy::too_many_arguments)]
pub fn deposit(work: &mut Workspace, g: &Grid, lay: &Layout, windows: &[Region], density: &[f64], material: &[u16], tables: &[StoppingTable], rays: &[Ray], fraction: f64, lanes: usize, comm: &dyn Comm, e_box: &mut Vec<f64>) -> Result<DepositSummary, String> {
    let (p, me) = (comm.size(), lay.rank);
    let (own, bx) = (&lay.own[me], &lay.boxes[me]);
    let nb = block::volume(bx);
    if density.len() != nb || material.len() != nb || windows.len() != p || lay.own.len() != p || lay.boxes.len() != p {
        return Err(format!("deposition: box matter of {} cells for a box of {nb}, {} windows for {p} ranks", density.len(), windows.len()));
    }
    let win = &windows[me];
    // the window's matter: own cells from the box, foreign cells from their owners
    let nw = block::volume(win);
    let (mut wd, mut wm) = (vec![0.0f64; nw], vec![VACUUM; nw]);
    {
        let mine = intersect(own, win);
        let mut src = Vec::with_capacity(block::volume(&mine));
        for_cells(&mine, bx, |c| src.push(c));
        let mut it = src.into_iter();
        for_cells(&mine, win, |c| {
            if let Some(s) = it.next() {
                wd[c] = density[s];
                wm[c] = material[s];
            }
        });
    }
    for k in 1..p {
        let (to, from) = ((me + k) % p, (me + p - k) % p);
        let mut msg = Vec::new();
        for_cells(&intersect(own, &windows[to]), bx, |c| {
            msg.extend(density[c].to_le_bytes());
            msg.extend(material[c].to_le_bytes());
        });
        let got = comm.exchange_bytes(Some(to), &msg, Some(from));
        let r = intersect(&lay.own[from], win);
        if got.len() != 10 * block::volume(&r) {
            return Err(format!("deposition: rank {from} sent the matter of {} cells, {} expected", got.len() / 10, block::volume(&r)));
        }
        let mut it = got.chunks_exact(10);
        for_cells(&r, win, |c| {
            if let Some(b) = it.next() {
                wd[c] = f64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8]));
                wm[c] = u16::from_le_bytes([b[8], b[9]]);
            }
        });
    }
    let matter = WindowMatter { grid: g, window: win.clone(), density: &wd, material: &wm, tables };
    let traced = work.deposit_window(&matter, rays, fraction, lanes, comm)?;
    drop((wd, wm));
    e_box.clear();
    e_box.resize(nb, 0.0);
    let Some((q, [inc, esc, steps])) = traced else {
        return Ok(DepositSummary::default());
    };
    // the reduce-scatter: the window's quanta in every rank's box go to that rank
    let mut dep = work.take_window_quanta(|acc| -> Result<u64, String> {
        let mut bq = vec![0u64; nb];
        let mine = intersect(win, bx);
        let mut src = Vec::with_capacity(block::volume(&mine));
        for_cells(&mine, win, |c| src.push(c));
        let mut it = src.into_iter();
        for_cells(&mine, bx, |c| {
            if let Some(s) = it.next() {
                bq[c] += acc[s];
            }
        });
        for k in 1..p {
            let (to, from) = ((me + k) % p, (me + p - k) % p);
            let mut msg = Vec::new();
            for_cells(&intersect(win, &lay.boxes[to]), win, |c| msg.extend(acc[c].to_le_bytes()));
            let got = comm.exchange_bytes(Some(to), &msg, Some(from));
            let r = intersect(&windows[from], bx);
            if got.len() != 8 * block::volume(&r) {
                return Err(format!("deposition: rank {from} sent the deposits of {} cells, {} expected", got.len() / 8, block::volume(&r)));
            }
            let mut it = got.chunks_exact(8);
            for_cells(&r, bx, |c| {
                if let Some(b) = it.next() {
                    bq[c] += u64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
                }
            });
        }
        for (e, n) in e_box.iter_mut().zip(&bq) {
            *e = *n as f64 * q;
        }
        let mut dep = 0u64;
        for_cells(own, bx, |c| dep += bq[c]);
        Ok(dep)
    })?;
    let mut v = [dep];
    comm.sum_u64(&mut v);
    dep = v[0];
    debug_assert_eq!(dep + esc, inc);
    Ok(DepositSummary { deposited_j: dep as f64 * q, escaped_j: esc as f64 * q, incident_j: inc as f64 * q, steps })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::beam::ions::Ion;
    use crate::beam::trace::Matter;
    use crate::material::library;
    use crate::parallel::block::Blocks;
    use crate::parallel::conduction::tests::{Hub, ThreadComm};

    /// Graphite on 14 × 12 × 20 cells of 1 mm with a tungsten insert, a vacuum hole and a
    /// density that varies from cell to cell; 900 protons of 40–90 MeV entering through
    /// z = 0 tilted by up to ±0.12 in x and y (graphite stops the slower ones inside,
    /// the faster leave through z and the sides).
    fn scene() -> (Grid, Vec<f64>, Vec<u16>, Vec<StoppingTable>, Vec<Ray>) {
        let g = Grid::new([0.0; 3], [1e-3; 3], [14, 12, 20]);
        let mats = [library::graphite(), library::tungsten()];
        let ion = Ion::parse("p").unwrap();
        let tables: Vec<StoppingTable> = mats.iter().map(|m| StoppingTable::for_material(&ion, m, None).unwrap()).collect();
        let (mut rho, mut mat) = (vec![0.0; g.cells()], vec![VACUUM; g.cells()]);
        for c in 0..g.cells() {
            let [i, j, k] = g.ijk(c);
            if (4..7).contains(&i) && (5..8).contains(&j) && (3..6).contains(&k) {
                continue;
            }
            let m = usize::from((8..11).contains(&i) && (2..9).contains(&j) && (9..12).contains(&k));
            mat[c] = m as u16;
            rho[c] = mats[m].density * (1.0 + 0.05 * ((c * 7919) % 13) as f64 / 13.0);
        }
        let mut seed = 12345u64;
        let mut u = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let rays = (0..900)
            .map(|_| {
                let (x, y) = (1e-3 + 12e-3 * u(), 1e-3 + 10e-3 * u());
                let (dx, dy) = (0.24 * (u() - 0.5), 0.24 * (u() - 0.5));
                let n = (1.0 + dx * dx + dy * dy).sqrt();
                Ray { start: [x, y, -1e-3], dir: [dx / n, dy / n, 1.0 / n], weight: 1e4 * (0.5 + u()), energy_j: ion.kinetic_j(40.0 + 50.0 * u()) }
            })
            .collect();
        (g, rho, mat, tables, rays)
    }

    /// Every rank's box of the field against one rank bit for bit, on z slabs, x and y
    /// cuts and a 3D split (2, 3, 4 and 8 ranks), with the rays split by index and then
    /// banded; the bookkeeping (deposited, escaped, incident, steps) equal too. A window
    /// that leaves out a cell a ray crosses is an error on every rank.
    #[test]
    fn box_fields_match_one_rank() {
        let (g, rho, mat, tables, rays) = scene();
        let f = 0.37;
        let mut whole = Vec::new();
        let one = Workspace::new().deposit_into(&Matter { grid: &g, density: &rho, material: &mat, tables: &tables }, &rays, f, 1, &mut whole).unwrap();
        assert!(one.deposited_j > 0.1 * one.incident_j && one.escaped_j > 0.1 * one.incident_j, "{one:?}");
        for dims in [[1, 1, 2], [1, 1, 4], [2, 1, 1], [1, 3, 1], [2, 2, 2]] {
            let p = dims.iter().product::<usize>();
            let blocks = Blocks::new(&g, dims, crate::parallel::slab::HALO_GHOST);
            let lay = |r: usize| Layout { rank: r, own: blocks.blocks.iter().map(|b| b.own()).collect(), boxes: blocks.blocks.iter().map(|b| std::array::from_fn(|a| b.glo[a]..b.ghi[a])).collect() };
            let hub = Hub::new(p);
            let out: Vec<(Vec<f64>, DepositSummary, usize)> = std::thread::scope(|sc| {
                let hs: Vec<_> = (0..p)
                    .map(|r| {
                        let (hub, g, rho, mat, tables, rays, lay) = (hub.clone(), &g, &rho, &mat, &tables, &rays, &lay);
                        sc.spawn(move || {
                            let comm = ThreadComm { hub, rank: r };
                            let mine = rays[crate::parallel::share(rays.len(), p, r)].to_vec();
                            let mine = band_rays(g, mine, band_axis(g, [0.0, 0.0, 1.0]), &comm).unwrap();
                            let ws = windows(g, &mine, &comm);
                            let l = lay(r);
                            let bx = l.boxes[r].clone();
                            let (mut d, mut m) = (Vec::new(), Vec::new());
                            for c in block::rows(g, &bx).flatten() {
                                d.push(rho[c]);
                                m.push(mat[c]);
                            }
                            let mut e = Vec::new();
                            let s = deposit(&mut Workspace::new(), g, &l, &ws, &d, &m, tables, &mine, f, 1, &comm, &mut e).unwrap();
                            // windows two cells short along the band axis (past the
                            // padding): the rays that crossed those cells are lost, an error
                            // on every rank
                            let mut short = ws.clone();
                            let a = band_axis(g, [0.0, 0.0, 1.0]);
                            for w in short.iter_mut() {
                                if w[a].len() > 2 {
                                    w[a].end -= 2;
                                }
                            }
                            let err = deposit(&mut Workspace::new(), g, &l, &short, &d, &m, tables, &mine, f, 1, &comm, &mut Vec::new()).unwrap_err();
                            assert!(err.contains("left their rank's window"), "{err}");
                            (e, s, block::volume(&ws[r]))
                        })
                    })
                    .collect();
                hs.into_iter().map(|h| h.join().unwrap()).collect()
            });
            for (r, (e, s, nw)) in out.iter().enumerate() {
                let bx = &lay(r).boxes[r];
                let want: Vec<f64> = block::rows(&g, bx).flatten().map(|c| whole[c]).collect();
                assert_eq!(e.len(), want.len());
                assert!(e.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "{dims:?} rank {r}: box field differs");
                assert_eq!(*s, one, "{dims:?} rank {r}");
                // the bands narrow the windows: no rank holds the whole grid's cells
                assert!(*nw < g.cells(), "{dims:?} rank {r}: window of {nw} cells");
            }
        }
    }
}
