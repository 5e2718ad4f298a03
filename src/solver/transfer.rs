//! Particle ↔ cell transfers used outside the hydro step: cell density and material for
//! ray tracing, energy deposited in a cell handed to the particles in it, and
//! cell-averaged output fields. Weights are the volume overlap of a particle's box with
//! each cell (cloud in cell for finite-size particles, METHOD.md §7); the same weights
//! are used both ways, so a cell's energy goes entirely to the matter that made its
//! density (conservative to round-off).

use crate::grid::Grid;
use crate::particles::Particles;
use rayon::prelude::*;

/// Cell material marker for vacuum.
pub const VACUUM: u16 = u16::MAX;

/// Up to 8 (cell, overlap volume m³) of particle `i`'s box with the grid cells (cells of
/// `g`, which may be a box of the whole grid, `Grid::first`).
#[inline]
pub fn overlaps(g: &Grid, p: &Particles, i: usize, out: &mut [(usize, f64); 8]) -> usize {
    let mut lo = [0usize; 3];
    let mut cnt = [0usize; 3];
    let mut w = [[0.0f64; 2]; 3];
    for a in 0..3 {
        // a box grid of a distributed run (`Grid::first`): the whole grid's coordinate less
        // an integer, exact (f − k for 0 ≤ k ≤ f < 2⁵³), so the weights are one rank's bits
        let x0 = (p.x[a][i] - 0.5 * p.h[a][i] - g.origin[a]) / g.dx[a] - g.first[a] as f64;
        let x1 = (p.x[a][i] + 0.5 * p.h[a][i] - g.origin[a]) / g.dx[a] - g.first[a] as f64;
        let n = g.n[a] as f64;
        let (x0, x1) = (x0.clamp(0.0, n), x1.clamp(0.0, n));
        if x1 <= x0 {
            return 0;
        }
        let c0 = (x0.floor() as usize).min(g.n[a] - 1);
        let c1 = ((x1.ceil() as usize).max(c0 + 1)).min(g.n[a]);
        // a particle is at most one cell wide after split, so it spans ≤ 2 cells
        let c1 = c1.min(c0 + 2);
        lo[a] = c0;
        cnt[a] = c1 - c0;
        for k in 0..cnt[a] {
            let a0 = (c0 + k) as f64;
            let ov = (x1.min(a0 + 1.0) - x0.max(a0)).max(0.0);
            w[a][k] = ov * g.dx[a];
        }
    }
    let mut m = 0;
    for kz in 0..cnt[2] {
        for ky in 0..cnt[1] {
            for kx in 0..cnt[0] {
                let v = w[0][kx] * w[1][ky] * w[2][kz];
                if v > 0.0 {
                    out[m] = (g.idx(lo[0] + kx, lo[1] + ky, lo[2] + kz), v);
                    m += 1;
                }
            }
        }
    }
    m
}

/// The overlaps of every particle's box with the cells of a grid (compressed rows), for
/// transfers repeated while the particles stay put — the steps of a cooling, whose two
/// transfers a step (the cell temperatures, the energy change back) would otherwise
/// intersect every box with the cells again. Built in parallel; [`OverlapTable::cell_average`]
/// adds in store order and [`OverlapTable::add_cell_energy`] computes each particle as
/// [`add_cell_energy`] does, so both give the bits of the functions they replace.
#[derive(Clone, Debug, Default)]
pub struct OverlapTable {
    /// Row of particle i: `start[i]..start[i + 1]`.
    start: Vec<u32>,
    /// Cell of each overlap.
    cell: Vec<u32>,
    /// Overlap volume (m³).
    vol: Vec<f64>,
    /// Cell of the particle's centre (`Grid::cell_of`), or `u32::MAX` outside.
    centre: Vec<u32>,
}

impl OverlapTable {
    /// The overlaps of the particles `p` with the cells of `g`.
    pub fn new(g: &Grid, p: &Particles) -> OverlapTable {
        const CH: usize = 4096;
        let parts: Vec<(Vec<u8>, Vec<u32>, Vec<f64>, Vec<u32>)> = (0..p.len().div_ceil(CH))
            .into_par_iter()
            .map(|k| {
                let r = k * CH..((k + 1) * CH).min(p.len());
                let (mut cnt, mut cell, mut vol, mut centre) = (Vec::with_capacity(r.len()), Vec::with_capacity(r.len()), Vec::with_capacity(r.len()), Vec::with_capacity(r.len()));
                let mut ov = [(0usize, 0.0f64); 8];
                for i in r {
                    let n = overlaps(g, p, i, &mut ov);
                    cnt.push(n as u8);
                    for &(c, v) in &ov[..n] {
                        cell.push(c as u32);
                        vol.push(v);
                    }
                    centre.push(g.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]).map_or(u32::MAX, |[a, b, c]| g.idx(a, b, c) as u32));
                }
                (cnt, cell, vol, centre)
            })
            .collect();
        let total: usize = parts.iter().map(|x| x.1.len()).sum();
        let mut t = OverlapTable { start: Vec::with_capacity(p.len() + 1), cell: Vec::with_capacity(total), vol: Vec::with_capacity(total), centre: Vec::with_capacity(p.len()) };
        t.start.push(0);
        for (cnt, cell, vol, centre) in parts {
            for n in cnt {
                let last = *t.start.last().unwrap_or(&0);
                t.start.push(last + n as u32);
            }
            t.cell.extend(cell);
            t.vol.extend(vol);
            t.centre.extend(centre);
        }
        t
    }

    /// Particles the table was built for.
    pub fn len(&self) -> usize {
        self.centre.len()
    }

    /// Whether it holds no particle.
    pub fn is_empty(&self) -> bool {
        self.centre.is_empty()
    }

    /// [`cell_average`] of `q` over the table's particles `p` on `nc` cells.
    pub fn cell_average(&self, nc: usize, p: &Particles, q: &[f64], cell_mass: &[f64]) -> Vec<f64> {
        let mut s = vec![0.0; nc];
        for i in 0..self.len() {
            let vol = p.volume(i);
            for o in self.start[i] as usize..self.start[i + 1] as usize {
                s[self.cell[o] as usize] += q[i] * p.mass[i] * self.vol[o] / vol;
            }
        }
        per_mass(&mut s, cell_mass);
        s
    }

    /// [`add_cell_energy`] over the table's particles `p` (in parallel; nothing returned).
    pub fn add_cell_energy(&self, p: &mut Particles, cell_mass: &[f64], e_cell: &[f64]) {
        let Particles { h, mass, e, .. } = p;
        let (h, mass) = (&*h, &*mass);
        e.par_chunks_mut(4096).enumerate().for_each(|(k, ec)| {
            for (j, ei) in ec.iter_mut().enumerate() {
                let i = k * 4096 + j;
                let rows = self.start[i] as usize..self.start[i + 1] as usize;
                let de = energy_share(rows.map(|o| (self.cell[o] as usize, self.vol[o])), mass[i], h[0][i] * h[1][i] * h[2][i], cell_mass, e_cell);
                if de != 0.0 {
                    *ei += de / mass[i];
                }
            }
        });
    }

    /// Each particle's `t` shifted by `dt_cell` of the cell its centre lies in (none
    /// outside the grid).
    pub fn add_centre_shift(&self, t: &mut [f64], dt_cell: &[f64]) {
        t.par_iter_mut().zip(self.centre.par_iter()).for_each(|(t, &c)| {
            if c != u32::MAX {
                *t += dt_cell[c as usize];
            }
        });
    }
}

/// Volume fraction of each cell of `g` covered by the particles' boxes (Σ overlap volume
/// over the cell volume: 1 in a full cell, a few % in the skin cell of a body face that
/// lies just past a cell face). Adds in store order, so it is one rank's bits on a box
/// grid whose particles are the one-rank store's in the same order.
pub fn cell_fill(g: &Grid, p: &Particles) -> Vec<f64> {
    let mut f = vec![0.0; g.cells()];
    let mut ov = [(0usize, 0.0f64); 8];
    for i in 0..p.len() {
        let n = overlaps(g, p, i, &mut ov);
        for &(c, v) in &ov[..n] {
            f[c] += v;
        }
    }
    let inv = 1.0 / g.cell_volume();
    f.iter_mut().for_each(|x| *x *= inv);
    f
}

/// What a ray sees in each cell.
#[derive(Clone, Debug, Default)]
pub struct CellMatter {
    /// Mass in the cell (kg).
    pub mass: Vec<f64>,
    /// Density: cell mass over cell volume (kg/m³).
    pub density: Vec<f64>,
    /// Material with the largest mass in the cell, or [`VACUUM`].
    pub material: Vec<u16>,
}

/// Mass, density and dominant material per cell.
pub fn cell_matter(g: &Grid, p: &Particles, n_materials: usize) -> CellMatter {
    let nc = g.cells();
    let mut mass = vec![0.0; nc];
    let nm = n_materials.max(1);
    let mut by_mat = vec![0.0f32; if nm > 1 { nc * nm } else { 0 }];
    let mut ov = [(0usize, 0.0f64); 8];
    for i in 0..p.len() {
        let vol = p.volume(i);
        let n = overlaps(g, p, i, &mut ov);
        for &(c, v) in &ov[..n] {
            let dm = p.mass[i] * v / vol;
            mass[c] += dm;
            if nm > 1 {
                by_mat[c * nm + p.material[i] as usize] += dm as f32;
            }
        }
    }
    let vc = g.cell_volume();
    let density: Vec<f64> = mass.par_iter().map(|m| m / vc).collect();
    let single = p.material.first().copied().unwrap_or(0);
    let material = (0..nc)
        .into_par_iter()
        .map(|c| {
            if mass[c] <= 0.0 {
                VACUUM
            } else if nm == 1 {
                single
            } else {
                let row = &by_mat[c * nm..(c + 1) * nm];
                let mut best = 0;
                for k in 1..nm {
                    if row[k] > row[best] {
                        best = k;
                    }
                }
                best as u16
            }
        })
        .collect();
    CellMatter { mass, density, material }
}

/// Hand the energy deposited per cell (J) to the particles overlapping each cell, in
/// proportion to the mass each contributes to the cell. Returns the energy given (J):
/// equals Σ e_cell over cells with matter.
pub fn add_cell_energy(g: &Grid, p: &mut Particles, cell_mass: &[f64], e_cell: &[f64]) -> f64 {
    add_cell_energy_counted(g, p, cell_mass, e_cell, &|_| true)
}

/// [`add_cell_energy`], returning the energy given to the particles `counted` selects
/// only (a rank of a distributed run counts its own particles, not its ghost copies).
pub fn add_cell_energy_counted(g: &Grid, p: &mut Particles, cell_mass: &[f64], e_cell: &[f64], counted: &dyn Fn(usize) -> bool) -> f64 {
    let mut ov = [(0usize, 0.0f64); 8];
    let mut given = 0.0;
    for i in 0..p.len() {
        let n = overlaps(g, p, i, &mut ov);
        let de = energy_share(ov[..n].iter().copied(), p.mass[i], p.volume(i), cell_mass, e_cell);
        if de != 0.0 {
            p.e[i] += de / p.mass[i];
            if counted(i) {
                given += de;
            }
        }
    }
    given
}

/// The energy (J) a particle of mass `m` (kg) and box volume `vol` (m³) takes from the
/// cells it overlaps (`ov`: cell, overlap volume m³): its mass share of each cell's
/// `e_cell` (cells without mass or energy give none).
#[inline]
fn energy_share(ov: impl Iterator<Item = (usize, f64)>, m: f64, vol: f64, cell_mass: &[f64], e_cell: &[f64]) -> f64 {
    let mut de = 0.0;
    for (c, v) in ov {
        if e_cell[c] != 0.0 && cell_mass[c] > 0.0 {
            de += e_cell[c] * (m * v / vol) / cell_mass[c];
        }
    }
    de
}

/// Mass-weighted cell average of a per-particle quantity (0 in vacuum).
pub fn cell_average(g: &Grid, p: &Particles, q: &[f64], cell_mass: &[f64]) -> Vec<f64> {
    let mut s = vec![0.0; g.cells()];
    let mut ov = [(0usize, 0.0f64); 8];
    for i in 0..p.len() {
        let vol = p.volume(i);
        let n = overlaps(g, p, i, &mut ov);
        for &(c, v) in &ov[..n] {
            s[c] += q[i] * p.mass[i] * v / vol;
        }
    }
    per_mass(&mut s, cell_mass);
    s
}

/// Cell sums of mass-weighted values divided by the cell masses (0 in cells without mass).
fn per_mass(s: &mut [f64], cell_mass: &[f64]) {
    s.par_iter_mut().zip(cell_mass.par_iter()).for_each(|(x, &m)| {
        if m > 0.0 {
            *x /= m
        } else {
            *x = 0.0
        }
    });
}

/// Cell maximum of a per-particle quantity over the particles whose centre is in the cell
/// (used for peaks, where averaging would hide the worst particle); 0 in empty cells.
pub fn cell_max(g: &Grid, p: &Particles, q: &[f64]) -> Vec<f64> {
    let mut s = vec![f64::NEG_INFINITY; g.cells()];
    for i in 0..p.len() {
        if let Some([a, b, c]) = g.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]) {
            let k = g.idx(a, b, c);
            s[k] = s[k].max(q[i]);
        }
    }
    for x in s.iter_mut() {
        if *x == f64::NEG_INFINITY {
            *x = 0.0;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    fn one(g: &Grid, x: [f64; 3], h: f64, m: f64) -> Particles {
        let mut p = Particles::default();
        p.body.push(0);
        p.material.push(0);
        for a in 0..3 {
            p.x[a].push(x[a]);
            p.h[a].push(h);
            p.u[a].push(0.0);
        }
        p.mass.push(m);
        p.rho.push(m / h.powi(3));
        p.e.push(0.0);
        p.p.push(0.0);
        p.c.push(0.0);
        p.temperature.push(300.0);
        let _ = g;
        p
    }
    /// The overlap table's transfers give the bits of the functions they replace, on
    /// particles straddling up to 8 cells, lying in one, or partly outside the grid, on a
    /// box grid of a larger one (`Grid::first`), with more particles than one build chunk.
    #[test]
    fn overlap_table_transfers_are_the_direct_ones_bit_for_bit() {
        let mut g = Grid::new([0.0; 3], [0.5e-3, 0.4e-3, 0.6e-3], [7, 6, 5]);
        g.first = [3, 0, 2];
        let mut p = Particles::default();
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for i in 0..5000 {
            let x: [f64; 3] = std::array::from_fn(|a| (g.first[a] as f64 + (g.n[a] as f64 + 1.0) * rnd() - 0.5) * g.dx[a]);
            let h = if i % 3 == 0 { 0.2 } else { 0.9 };
            let q = one(&g, x, h * g.dx[0], 1e-6 * (1.0 + rnd()));
            p.body.push(0);
            p.material.push(0);
            for a in 0..3 {
                p.x[a].push(q.x[a][0]);
                p.h[a].push(h * g.dx[a]);
                p.u[a].push(0.0);
            }
            p.mass.push(q.mass[0]);
            p.rho.push(q.rho[0]);
            p.e.push(1e5 * rnd());
            p.p.push(0.0);
            p.c.push(0.0);
            p.temperature.push(300.0 + 500.0 * rnd());
        }
        let t = OverlapTable::new(&g, &p);
        assert_eq!(t.len(), p.len());
        let cm = cell_matter(&g, &p, 1);
        let a = cell_average(&g, &p, &p.temperature, &cm.mass);
        let b = t.cell_average(g.cells(), &p, &p.temperature, &cm.mass);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        let e_cell: Vec<f64> = (0..g.cells()).map(|c| if c % 5 == 0 { 0.0 } else { 1e-3 * (c as f64 - 40.0) }).collect();
        let (mut p1, mut p2) = (p.clone(), p.clone());
        add_cell_energy(&g, &mut p1, &cm.mass, &e_cell);
        t.add_cell_energy(&mut p2, &cm.mass, &e_cell);
        assert!(p1.e.iter().zip(&p2.e).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(p1.e.iter().zip(&p.e).filter(|(x, y)| x != y).count() > 4000, "energy moved");
        let dtc: Vec<f64> = (0..g.cells()).map(|c| 0.5 * c as f64).collect();
        let mut t2 = p.temperature.clone();
        t.add_centre_shift(&mut t2, &dtc);
        let (mut inside, mut outside) = (0, 0);
        for i in 0..p.len() {
            match g.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]) {
                Some([x, y, z]) => {
                    inside += 1;
                    assert_eq!(t2[i].to_bits(), (p.temperature[i] + dtc[g.idx(x, y, z)]).to_bits());
                }
                None => {
                    outside += 1;
                    assert_eq!(t2[i], p.temperature[i]);
                }
            }
        }
        assert!(inside > 1000 && outside > 100, "{inside} inside, {outside} outside");
    }
    #[test]
    fn overlap_weights_sum_to_volume_and_energy_is_conserved() {
        let g = Grid::new([0.0; 3], [1.0; 3], [4, 4, 4]);
        let p0 = one(&g, [1.3, 2.6, 1.9], 1.0, 2.0);
        let mut ov = [(0, 0.0); 8];
        let n = overlaps(&g, &p0, 0, &mut ov);
        assert_eq!(n, 8);
        let v: f64 = ov[..n].iter().map(|o| o.1).sum();
        assert!((v - 1.0).abs() < 1e-14);
        let cm = cell_matter(&g, &p0, 1);
        assert!((cm.mass.iter().sum::<f64>() - 2.0).abs() < 1e-14);
        let mut p = p0.clone();
        let e_cell: Vec<f64> = (0..g.cells()).map(|c| c as f64 * 0.1).collect();
        let given = add_cell_energy(&g, &mut p, &cm.mass, &e_cell);
        let expect: f64 = (0..g.cells()).filter(|&c| cm.mass[c] > 0.0).map(|c| e_cell[c]).sum();
        assert!((given - expect).abs() < 1e-13 * expect);
        assert!((p.e[0] * p.mass[0] - expect).abs() < 1e-13 * expect);
    }
}
