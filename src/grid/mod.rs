//! The fixed Eulerian grid of FPIC (METHOD.md §2): a regular Cartesian box of cells used
//! only to take spatial derivatives; matter lives on the particles.
//!
//! Cells are indexed (i, j, k) with x fastest: `idx = i + nx * (j + ny * k)`. Nodes sit at
//! cell corners, `(nx + 1) × (ny + 1) × (nz + 1)`, same ordering.

use serde::{Deserialize, Serialize};

/// Condition at one pair of domain faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Boundary {
    /// Vacuum outside: matter may leave and expand freely.
    Free,
    /// Rigid reflecting wall: normal velocity zero.
    Wall,
    /// The opposite face continues the domain.
    Periodic,
    /// Zero-gradient outflow: particles that leave are removed.
    Outflow,
}

/// Geometry of the grid, in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Lower corner of the domain (m).
    pub origin: [f64; 3],
    /// Cell size along x, y, z (m).
    pub dx: [f64; 3],
    /// Number of cells along x, y, z.
    pub n: [usize; 3],
    /// Boundary per axis (both faces of an axis share it).
    pub boundary: [Boundary; 3],
    /// Index in the whole grid of this grid's first cell along each axis: 0, but for a
    /// slab of a distributed run (`Grid::slab`), whose `origin` stays the whole grid's so
    /// that a position's cell coordinate (x − origin)/Δx is the same bits on every rank;
    /// cell (i, j, k) of the slab is cell (i, j, k) + `first` of the whole grid.
    #[serde(default)]
    pub first: [usize; 3],
}

impl Grid {
    /// A grid with the given corner, cell size and counts, free boundaries.
    pub fn new(origin: [f64; 3], dx: [f64; 3], n: [usize; 3]) -> Self {
        Grid { origin, dx, n, boundary: [Boundary::Free; 3], first: [0; 3] }
    }
    /// Cells `lo..hi` along `axis` of the whole grid `g`: the same origin, cell sizes and
    /// boundaries, `first[axis] = lo` (the slab's faces are its first and last layers').
    pub fn slab(g: &Grid, axis: usize, lo: usize, hi: usize) -> Grid {
        let mut s = g.clone();
        s.first[axis] = g.first[axis] + lo;
        s.n[axis] = hi - lo;
        s
    }
    /// Lower face along axis `a` (m): the origin but for a slab.
    #[inline]
    pub fn lo(&self, a: usize) -> f64 {
        self.origin[a] + self.first[a] as f64 * self.dx[a]
    }
    /// Number of cells.
    #[inline]
    pub fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }
    /// Number of nodes (cell corners).
    #[inline]
    pub fn nodes(&self) -> usize {
        (self.n[0] + 1) * (self.n[1] + 1) * (self.n[2] + 1)
    }
    /// Linear index of cell (i, j, k).
    #[inline]
    pub fn idx(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.n[0] * (j + self.n[1] * k)
    }
    /// Linear index of node (i, j, k), 0 ≤ i ≤ nx.
    #[inline]
    pub fn node_idx(&self, i: usize, j: usize, k: usize) -> usize {
        i + (self.n[0] + 1) * (j + (self.n[1] + 1) * k)
    }
    /// (i, j, k) of a linear cell index.
    #[inline]
    pub fn ijk(&self, idx: usize) -> [usize; 3] {
        let i = idx % self.n[0];
        let j = (idx / self.n[0]) % self.n[1];
        let k = idx / (self.n[0] * self.n[1]);
        [i, j, k]
    }
    /// Volume of one cell (m³).
    #[inline]
    pub fn cell_volume(&self) -> f64 {
        self.dx[0] * self.dx[1] * self.dx[2]
    }
    /// Upper corner of the domain (m).
    pub fn max(&self) -> [f64; 3] {
        [
            self.origin[0] + self.dx[0] * (self.first[0] + self.n[0]) as f64,
            self.origin[1] + self.dx[1] * (self.first[1] + self.n[1]) as f64,
            self.origin[2] + self.dx[2] * (self.first[2] + self.n[2]) as f64,
        ]
    }
    /// Centre of cell (i, j, k) (m).
    #[inline]
    pub fn cell_center(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        [
            self.origin[0] + ((i + self.first[0]) as f64 + 0.5) * self.dx[0],
            self.origin[1] + ((j + self.first[1]) as f64 + 0.5) * self.dx[1],
            self.origin[2] + ((k + self.first[2]) as f64 + 0.5) * self.dx[2],
        ]
    }
    /// Cell containing point `p`, or None outside the domain.
    pub fn cell_of(&self, p: [f64; 3]) -> Option<[usize; 3]> {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let f = (p[a] - self.origin[a]) / self.dx[a] - self.first[a] as f64;
            if !(f >= 0.0) || f >= self.n[a] as f64 {
                return None;
            }
            c[a] = f as usize;
        }
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn index_roundtrip() {
        let g = Grid::new([0.0; 3], [1.0; 3], [3, 4, 5]);
        for idx in 0..g.cells() {
            let [i, j, k] = g.ijk(idx);
            assert_eq!(g.idx(i, j, k), idx);
        }
        assert_eq!(g.cell_of([2.5, 3.5, 4.5]), Some([2, 3, 4]));
        assert_eq!(g.cell_of([3.0, 0.0, 0.0]), None);
    }
}
