//! Split along Eulerian cell faces and merge of same-body particles in a cell
//! (METHOD.md §2 step 3, FPIC3D). Both conserve mass, momentum, total energy, volume and
//! volume centre to round-off: children keep the specific values of the parent and take
//! mass in proportion to their volume; a merged particle takes the sums of mass, volume,
//! momentum and total energy and the volume-weighted centre. The store is left sorted by
//! cell (x fastest), which the hydro kernels use for their slab colouring.

use super::Particles;
use crate::grid::{Boundary, Grid};

/// What one remap did, and what left the domain through free/outflow faces.
#[derive(Clone, Copy, Debug, Default)]
pub struct RemapStats {
    pub splits: usize,
    pub merges: usize,
    pub removed: usize,
    /// Mass (kg), momentum (kg m/s) and total energy (J) removed at free/outflow faces.
    pub lost_mass: f64,
    pub lost_momentum: [f64; 3],
    pub lost_energy: f64,
}

/// Reusable buffers of the remap (kept by the caller to avoid reallocations).
#[derive(Clone, Debug, Default)]
pub struct RemapScratch {
    cell: Vec<u32>,
    perm: Vec<u32>,
    count: Vec<u32>,
    /// Start of each cell's particles after the sort (length cells + 1).
    pub cell_start: Vec<u32>,
    f64buf: Vec<f64>,
    u16buf: Vec<u16>,
    u8buf: Vec<u8>,
}

/// Relative tolerance below which a box overhanging a face is not cut (fraction of dx).
const EPS: f64 = 1e-9;

/// Append a copy of particle `i` (every field) and return its index.
pub fn push_copy(p: &mut Particles, i: usize) -> usize {
    p.body.push(p.body[i]);
    p.material.push(p.material[i]);
    for a in 0..3 {
        p.x[a].push(p.x[a][i]);
        p.h[a].push(p.h[a][i]);
        p.u[a].push(p.u[a][i]);
    }
    p.mass.push(p.mass[i]);
    p.rho.push(p.rho[i]);
    p.e.push(p.e[i]);
    p.p.push(p.p[i]);
    p.c.push(p.c[i]);
    p.temperature.push(p.temperature[i]);
    if let Some(s) = p.strength.as_mut() {
        for k in 0..6 {
            s.s[k].push(s.s[k][i]);
        }
        s.eps_p.push(s.eps_p[i]);
    }
    if let Some(d) = p.damage.as_mut() {
        d.vp.push(d.vp[i]);
        d.sigma_max.push(d.sigma_max[i]);
        d.fractured.push(d.fractured[i]);
    }
    p.mass.len() - 1
}

/// Split particle `i` along the cell faces it crosses. Children are appended; particle `i`
/// becomes the first child. Returns the number of children added.
pub fn split_particle(g: &Grid, p: &mut Particles, i: usize) -> usize {
    // intervals per axis
    let mut iv: [Vec<(f64, f64)>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for a in 0..3 {
        let lo = p.x[a][i] - 0.5 * p.h[a][i];
        let hi = p.x[a][i] + 0.5 * p.h[a][i];
        let d = g.dx[a];
        let o = g.origin[a];
        let c0 = ((lo - o) / d + EPS).floor();
        let c1 = ((hi - o) / d - EPS).floor();
        if c1 <= c0 {
            iv[a].push((lo, hi));
        } else {
            let mut c = c0;
            while c <= c1 {
                let a0 = if c == c0 { lo } else { o + c * d };
                let a1 = if c == c1 { hi } else { o + (c + 1.0) * d };
                iv[a].push((a0, a1));
                c += 1.0;
            }
        }
    }
    let n = iv[0].len() * iv[1].len() * iv[2].len();
    if n == 1 {
        return 0;
    }
    let v0 = p.volume(i);
    let m0 = p.mass[i];
    let mut first = true;
    for &(z0, z1) in &iv[2] {
        for &(y0, y1) in &iv[1] {
            for &(x0, x1) in &iv[0] {
                let j = if first { i } else { push_copy(p, i) };
                first = false;
                let b = [(x0, x1), (y0, y1), (z0, z1)];
                for a in 0..3 {
                    p.x[a][j] = 0.5 * (b[a].0 + b[a].1);
                    p.h[a][j] = b[a].1 - b[a].0;
                }
                p.mass[j] = m0 * (p.h[0][j] * p.h[1][j] * p.h[2][j]) / v0;
            }
        }
    }
    n - 1
}

/// Merge particle `j` into particle `i` (same body): sums of mass, volume, momentum and
/// total energy, volume-weighted centre; the box is the pair's bounding box scaled to the
/// summed volume and kept inside the cell `[cell_lo, cell_hi]` where it can be. Mass-weighted
/// averages for the other specific fields (T, deviator, ...); p and c are to be re-evaluated.
/// `j` is left with zero mass (removed by the caller).
pub fn merge_pair(p: &mut Particles, i: usize, j: usize, cell_lo: [f64; 3], cell_hi: [f64; 3]) {
    let (mi, mj) = (p.mass[i], p.mass[j]);
    let m = mi + mj;
    let (vi, vj) = (p.volume(i), p.volume(j));
    let v = vi + vj;
    let (wi, wj) = (mi / m, mj / m);
    let mut xc = [0.0; 3];
    let mut bb = [0.0; 3];
    for a in 0..3 {
        xc[a] = (vi * p.x[a][i] + vj * p.x[a][j]) / v;
        let lo = (p.x[a][i] - 0.5 * p.h[a][i]).min(p.x[a][j] - 0.5 * p.h[a][j]);
        let hi = (p.x[a][i] + 0.5 * p.h[a][i]).max(p.x[a][j] + 0.5 * p.h[a][j]);
        bb[a] = hi - lo;
        let pm = mi * p.u[a][i] + mj * p.u[a][j];
        p.u[a][i] = pm / m;
    }
    // box: bounding box scaled to volume v, capped by the cell around xc
    let cap: [f64; 3] = std::array::from_fn(|a| 2.0 * (xc[a] - cell_lo[a]).min(cell_hi[a] - xc[a]).max(0.0));
    let mut h = bb;
    let mut free = [true; 3];
    for _ in 0..3 {
        let fixed: f64 = (0..3).filter(|&a| !free[a]).map(|a| h[a]).product();
        let nf = free.iter().filter(|&&f| f).count();
        if nf == 0 {
            break;
        }
        let pf: f64 = (0..3).filter(|&a| free[a]).map(|a| h[a]).product();
        let f = (v / (fixed * pf)).powf(1.0 / nf as f64);
        let mut clipped = false;
        for a in 0..3 {
            if free[a] {
                h[a] *= f;
                if h[a] > cap[a] && cap[a] > 0.0 {
                    h[a] = cap[a];
                    free[a] = false;
                    clipped = true;
                }
            }
        }
        if !clipped {
            break;
        }
    }
    // exact volume: last axis from the other two
    h[2] = v / (h[0] * h[1]);
    for a in 0..3 {
        p.x[a][i] = xc[a];
        p.h[a][i] = h[a];
    }
    p.e[i] = (mi * p.e[i] + mj * p.e[j]) / m;
    p.mass[i] = m;
    p.rho[i] = m / v;
    p.temperature[i] = wi * p.temperature[i] + wj * p.temperature[j];
    p.p[i] = wi * p.p[i] + wj * p.p[j];
    p.c[i] = p.c[i].max(p.c[j]);
    if let Some(s) = p.strength.as_mut() {
        for k in 0..6 {
            s.s[k][i] = wi * s.s[k][i] + wj * s.s[k][j];
        }
        s.eps_p[i] = wi * s.eps_p[i] + wj * s.eps_p[j];
    }
    if let Some(d) = p.damage.as_mut() {
        d.vp[i] = wi * d.vp[i] + wj * d.vp[j];
        d.sigma_max[i] = d.sigma_max[i].max(d.sigma_max[j]);
        d.fractured[i] = d.fractured[i].max(d.fractured[j]);
    }
    p.mass[j] = 0.0;
}

fn permute<T: Copy + Default>(v: &mut Vec<T>, perm: &[u32], buf: &mut Vec<T>) {
    buf.clear();
    buf.extend(perm.iter().map(|&k| v[k as usize]));
    std::mem::swap(v, buf);
}

/// Apply `perm` (new[i] = old[perm[i]]) to every field (the new length is perm.len()).
pub fn apply_permutation(p: &mut Particles, perm: &[u32], s: &mut RemapScratch) {
    let (fb, ub, bb) = (&mut s.f64buf, &mut s.u16buf, &mut s.u8buf);
    permute(&mut p.body, perm, ub);
    permute(&mut p.material, perm, ub);
    for a in 0..3 {
        permute(&mut p.x[a], perm, fb);
        permute(&mut p.h[a], perm, fb);
        permute(&mut p.u[a], perm, fb);
    }
    for v in [&mut p.mass, &mut p.rho, &mut p.e, &mut p.p, &mut p.c, &mut p.temperature] {
        permute(v, perm, fb);
    }
    if let Some(st) = p.strength.as_mut() {
        for k in 0..6 {
            permute(&mut st.s[k], perm, fb);
        }
        permute(&mut st.eps_p, perm, fb);
    }
    if let Some(d) = p.damage.as_mut() {
        permute(&mut d.vp, perm, fb);
        permute(&mut d.sigma_max, perm, fb);
        permute(&mut d.fractured, perm, bb);
    }
}

/// Cell index of a centre, clamped into the grid (centres are inside after the split).
#[inline]
pub fn cell_index(g: &Grid, x: f64, y: f64, z: f64) -> usize {
    let c = |v: f64, a: usize| -> usize {
        let f = ((v - g.origin[a]) / g.dx[a]).floor() - g.first[a] as f64;
        if f < 0.0 {
            0
        } else {
            (f as usize).min(g.n[a] - 1)
        }
    };
    g.idx(c(x, 0), c(y, 1), c(z, 2))
}

/// Split every particle along cell faces, apply the domain boundaries (periodic wrap,
/// removal through free/outflow faces, walls keep boxes inside), sort by cell and merge
/// same-body particles within each cell. Returns what happened; `scratch.cell_start`
/// holds the per-cell ranges afterwards.
pub fn remap(g: &Grid, p: &mut Particles, scratch: &mut RemapScratch) -> RemapStats {
    let mut st = RemapStats::default();
    let len = g.max();
    // walls: keep the box inside
    for a in 0..3 {
        if g.boundary[a] == Boundary::Wall {
            let (lo, hi) = (g.lo(a), len[a]);
            for i in 0..p.len() {
                let h = p.h[a][i].min(hi - lo);
                p.h[a][i] = h;
                let l = p.x[a][i] - 0.5 * h;
                if l < lo {
                    p.x[a][i] += lo - l;
                }
                let r = p.x[a][i] + 0.5 * h;
                if r > hi {
                    p.x[a][i] -= r - hi;
                }
            }
        }
    }
    // split (children appended; check only the original particles)
    let n0 = p.len();
    for i in 0..n0 {
        let d0 = &g.dx;
        let crosses = (0..3).any(|a| {
            let lo = (p.x[a][i] - 0.5 * p.h[a][i] - g.origin[a]) / d0[a];
            let hi = (p.x[a][i] + 0.5 * p.h[a][i] - g.origin[a]) / d0[a];
            (hi - EPS).floor() > (lo + EPS).floor()
        });
        if crosses {
            st.splits += split_particle(g, p, i);
        }
    }
    // periodic wrap and removal outside
    for i in 0..p.len() {
        for a in 0..3 {
            let (lo, hi) = (g.lo(a), len[a]);
            let x = p.x[a][i];
            if x < lo || x >= hi {
                match g.boundary[a] {
                    Boundary::Periodic => {
                        p.x[a][i] = if x < lo { x + (hi - lo) } else { x - (hi - lo) };
                    }
                    Boundary::Wall => {
                        p.x[a][i] = x.clamp(lo, hi - 1e-12 * (hi - lo));
                    }
                    Boundary::Free | Boundary::Outflow => {
                        if p.mass[i] > 0.0 {
                            st.removed += 1;
                            st.lost_mass += p.mass[i];
                            st.lost_energy += p.mass[i] * p.e[i];
                            for b in 0..3 {
                                st.lost_momentum[b] += p.mass[i] * p.u[b][i];
                            }
                            p.mass[i] = 0.0;
                        }
                    }
                }
            }
        }
    }
    // counting sort by cell (stable), dropping zero-mass particles
    let nc = g.cells();
    let n = p.len();
    scratch.cell.clear();
    scratch.cell.extend((0..n).map(|i| if p.mass[i] > 0.0 { cell_index(g, p.x[0][i], p.x[1][i], p.x[2][i]) as u32 } else { u32::MAX }));
    scratch.count.clear();
    scratch.count.resize(nc + 1, 0);
    for &c in &scratch.cell {
        if c != u32::MAX {
            scratch.count[c as usize + 1] += 1;
        }
    }
    for c in 0..nc {
        scratch.count[c + 1] += scratch.count[c];
    }
    scratch.cell_start.clear();
    scratch.cell_start.extend_from_slice(&scratch.count);
    let alive = scratch.count[nc] as usize;
    scratch.perm.clear();
    scratch.perm.resize(alive, 0);
    {
        let cnt = &mut scratch.count;
        for (i, &c) in scratch.cell.iter().enumerate() {
            if c != u32::MAX {
                let k = &mut cnt[c as usize];
                scratch.perm[*k as usize] = i as u32;
                *k += 1;
            }
        }
    }
    let identity = alive == n && scratch.perm.iter().enumerate().all(|(i, &k)| k as usize == i);
    if !identity {
        let perm = std::mem::take(&mut scratch.perm);
        apply_permutation(p, &perm, scratch);
        scratch.perm = perm;
    }
    // merge same body (and material) within each cell
    let mut any_merge = false;
    for c in 0..nc {
        let (s, e) = (scratch.cell_start[c] as usize, scratch.cell_start[c + 1] as usize);
        if e - s < 2 {
            continue;
        }
        let [ci, cj, ck] = g.ijk(c);
        let lo = [g.origin[0] + (ci + g.first[0]) as f64 * g.dx[0], g.origin[1] + (cj + g.first[1]) as f64 * g.dx[1], g.origin[2] + (ck + g.first[2]) as f64 * g.dx[2]];
        let hi = [lo[0] + g.dx[0], lo[1] + g.dx[1], lo[2] + g.dx[2]];
        for i in s..e {
            if p.mass[i] == 0.0 {
                continue;
            }
            for j in i + 1..e {
                if p.mass[j] > 0.0 && p.body[j] == p.body[i] && p.material[j] == p.material[i] {
                    merge_pair(p, i, j, lo, hi);
                    st.merges += 1;
                    any_merge = true;
                }
            }
        }
    }
    if any_merge {
        compact_sorted(g, p, scratch);
    }
    st
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(p: &mut Particles, x: [f64; 3], h: [f64; 3], rho: f64, u: [f64; 3], e: f64, body: u16) {
        p.body.push(body);
        p.material.push(0);
        for a in 0..3 {
            p.x[a].push(x[a]);
            p.h[a].push(h[a]);
            p.u[a].push(u[a]);
        }
        p.mass.push(rho * h[0] * h[1] * h[2]);
        p.rho.push(rho);
        p.e.push(e);
        p.p.push(0.0);
        p.c.push(0.0);
        p.temperature.push(300.0);
    }

    fn sums(p: &Particles) -> (f64, f64, [f64; 3], [f64; 3], f64) {
        let (mut m, mut v, mut mu, mut vx, mut en) = (0.0, 0.0, [0.0; 3], [0.0; 3], 0.0);
        for i in 0..p.len() {
            m += p.mass[i];
            v += p.volume(i);
            en += p.mass[i] * p.e[i];
            for a in 0..3 {
                mu[a] += p.mass[i] * p.u[a][i];
                vx[a] += p.volume(i) * p.x[a][i];
            }
        }
        (m, v, mu, vx, en)
    }

    #[test]
    fn split_and_merge_conserve_to_round_off() {
        let g = Grid::new([0.0; 3], [1.0; 3], [4, 4, 4]);
        let mut p = Particles::default();
        // straddling boxes of one body, different states; one of another body
        one(&mut p, [1.3, 1.7, 2.05], [1.1, 0.8, 1.3], 2.0, [1.0, -2.0, 0.5], 7.0, 0);
        one(&mut p, [1.6, 1.2, 2.4], [0.9, 1.0, 0.7], 3.0, [-0.3, 0.2, 1.5], 4.0, 0);
        one(&mut p, [2.5, 2.5, 2.5], [1.0, 1.0, 1.0], 1.0, [0.0, 0.0, 3.0], 9.0, 1);
        let before = sums(&p);
        let mut s = RemapScratch::default();
        let st = remap(&g, &mut p, &mut s);
        assert!(st.splits > 0 && st.merges > 0, "{st:?}");
        let after = sums(&p);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
        assert!(rel(after.0, before.0) < 1e-14);
        assert!(rel(after.1, before.1) < 1e-14);
        assert!(rel(after.4, before.4) < 1e-14);
        for a in 0..3 {
            assert!((after.2[a] - before.2[a]).abs() < 1e-13);
            assert!((after.3[a] - before.3[a]).abs() < 1e-13);
        }
        // one particle per cell per body, each inside its cell, sorted
        for c in 0..g.cells() {
            let (a, b) = (s.cell_start[c] as usize, s.cell_start[c + 1] as usize);
            for i in a..b {
                assert_eq!(cell_index(&g, p.x[0][i], p.x[1][i], p.x[2][i]), c);
                for j in i + 1..b {
                    assert_ne!(p.body[i], p.body[j]);
                }
            }
        }
        for i in 0..p.len() {
            assert!((p.rho[i] - p.mass[i] / p.volume(i)).abs() < 1e-12 * p.rho[i]);
        }
    }

    #[test]
    fn periodic_wrap_and_free_removal() {
        let mut g = Grid::new([0.0; 3], [1.0; 3], [3, 3, 3]);
        g.boundary = [Boundary::Periodic, Boundary::Free, Boundary::Free];
        let mut p = Particles::default();
        one(&mut p, [0.2, 1.5, 1.5], [1.0, 1.0, 1.0], 1.0, [0.0; 3], 1.0, 0); // crosses x = 0
        one(&mut p, [1.5, 2.8, 1.5], [1.0, 1.0, 1.0], 1.0, [0.0; 3], 1.0, 0); // crosses y = 3
        let mut s = RemapScratch::default();
        let st = remap(&g, &mut p, &mut s);
        assert_eq!(st.removed, 1);
        assert!((st.lost_mass - 0.3).abs() < 1e-12);
        let total: f64 = p.mass.iter().sum();
        assert!((total - 1.7).abs() < 1e-12);
        assert!(p.x[0].iter().all(|&x| (0.0..3.0).contains(&x)));
    }
}

impl RemapScratch {
    /// Free the sort buffers (only `cell_start` is kept): the reference remap runs rarely
    /// (first step, fallbacks), so they are not worth holding between steps.
    pub fn release(&mut self) {
        let cs = std::mem::take(&mut self.cell_start);
        *self = RemapScratch { cell_start: cs, ..Default::default() };
    }
    /// Bytes held by the buffers.
    pub fn bytes(&self) -> usize {
        self.cell.capacity() * 4 + self.perm.capacity() * 4 + self.count.capacity() * 4 + self.cell_start.capacity() * 4 + self.f64buf.capacity() * 8 + self.u16buf.capacity() * 2 + self.u8buf.capacity()
    }
}

// ---------------------------------------------------------------------------------------
// Fast remap: the same split-along-faces + merge-per-cell, computed as a gather over the
// 3×3×3 source neighbourhood of every destination cell, so that no child particle is ever
// stored and destination layers run in parallel (deterministic: fixed neighbour order).
// All same-body pieces in a cell are merged at once (the sums are those of the pairwise
// merge; the box is the pieces' bounding box scaled to their volume, kept in the cell).

#[derive(Clone, Copy)]
struct Ptr<T>(*mut T);
unsafe impl<T> Send for Ptr<T> {}
unsafe impl<T> Sync for Ptr<T> {}
impl<T: Copy> Ptr<T> {
    #[inline]
    unsafe fn set(&self, i: usize, v: T) {
        *self.0.add(i) = v;
    }
    #[inline]
    fn at(&self, i: usize) -> *mut T {
        self.0.wrapping_add(i)
    }
}

/// Intervals of a source box on one axis that fall into destination cell `dest`:
/// up to 3 (lo, hi, shift) in unwrapped coordinates plus the periodic shift to add.
#[inline]
fn axis_pieces(lo: f64, hi: f64, o: f64, d: f64, n: usize, periodic: bool, dest: usize, out: &mut [(f64, f64, f64); 3]) -> usize {
    let c0 = ((lo - o) / d + EPS).floor() as i64;
    let c1 = ((hi - o) / d - EPS).floor() as i64;
    let nn = n as i64;
    let matches = |c: i64| -> Option<f64> {
        if periodic {
            if c.rem_euclid(nn) == dest as i64 {
                Some((dest as i64 - c) as f64 * d)
            } else {
                None
            }
        } else if c == dest as i64 {
            Some(0.0)
        } else {
            None
        }
    };
    let mut k = 0;
    if c1 <= c0 {
        let cc = ((0.5 * (lo + hi) - o) / d).floor() as i64;
        if let Some(s) = matches(cc) {
            out[0] = (lo, hi, s);
            k = 1;
        }
    } else {
        let mut c = c0;
        while c <= c1 && k < 3 {
            if let Some(s) = matches(c) {
                let a0 = if c == c0 { lo } else { o + c as f64 * d };
                let a1 = if c == c1 { hi } else { o + (c + 1) as f64 * d };
                out[k] = (a0, a1, s);
                k += 1;
            }
            c += 1;
        }
    }
    k
}

/// floor() without the libm call (the default target has no SSE4.1 round).
#[inline(always)]
pub fn ffloor(f: f64) -> i64 {
    let i = f as i64;
    if (i as f64) > f {
        i - 1
    } else {
        i
    }
}

/// ffloor(a / d + add) from the product with `inv` = 1/d, bit for bit: the quotient and
/// the product differ by a few ulp (≤ 4e-16 relative), so where the product lands more than
/// 1e-10 (plus that margin) from an integer its floor is the quotient's; elsewhere (faces
/// within 1e-10 of the EPS offset, huge or non-finite arguments) it divides.
#[inline(always)]
fn floor_div(a: f64, d: f64, inv: f64, add: f64) -> i64 {
    let t = a * inv + add;
    if t.abs() < 1e5 {
        // SAFETY: |t| < 1e5 fits an i64 (the plain conversion, without saturation checks).
        let i = unsafe { t.to_int_unchecked::<i64>() };
        let f = if (i as f64) > t { i - 1 } else { i };
        let r = t - f as f64;
        if r > 1e-10 && r < 1.0 - 1e-10 {
            return f;
        }
    }
    ffloor(a / d + add)
}

/// Cell range [c0, c1] (unwrapped) a box covers on one axis, with the cut rule of
/// `axis_pieces` (a single piece belongs to the cell of its centre); `inv` = 1/d.
#[inline]
fn cell_range(lo: f64, hi: f64, o: f64, d: f64, inv: f64) -> (i64, i64) {
    let c0 = floor_div(lo - o, d, inv, EPS);
    let c1 = floor_div(hi - o, d, inv, -EPS);
    if c1 <= c0 {
        let cc = floor_div(0.5 * (lo + hi) - o, d, inv, 0.0);
        (cc, cc)
    } else {
        (c0, c1)
    }
}

/// A `cell_range` of the whole grid in the cells of a grid whose first cell is `first`.
#[inline(always)]
fn local(r: (i64, i64), first: usize) -> (i64, i64) {
    (r.0 - first as i64, r.1 - first as i64)
}

/// `cell_range(lo, hi, o, d, inv) == (s, s)` decided on the product path alone (the
/// common case in the remap check, a box inside or filling its own cell s, 0 ≤ s < 1e5):
/// true when each of its three `floor_div`s lands strictly between the margins of cell s,
/// where `floor_div` itself returns s from the product. False means "not decided here".
#[inline(always)]
fn inside_cell(lo: f64, hi: f64, o: f64, inv: f64, s: i64) -> bool {
    let sf = s as f64;
    let ok = |t: f64| {
        let r = t - sf;
        r > 1e-10 && r < 1.0 - 1e-10
    };
    ok((lo - o) * inv + EPS) && ok((hi - o) * inv + -EPS) && ok((0.5 * (lo + hi) - o) * inv + 0.0)
}

/// Does dest cell index `dest` (0..n) receive a piece of range [c0, c1]?
#[inline]
fn range_hits(c0: i64, c1: i64, dest: usize, n: usize, periodic: bool) -> bool {
    let d = dest as i64;
    if periodic {
        let n = n as i64;
        (c0..=c1).any(|c| c.rem_euclid(n) == d)
    } else {
        c0 <= d && d <= c1
    }
}

#[derive(Clone, Copy, Default)]
struct Acc {
    key: (u16, u16),
    m: f64,
    v: f64,
    vx: [f64; 3],
    mu: [f64; 3],
    me: f64,
    lo: [f64; 3],
    hi: [f64; 3],
    mt: f64,
    mp: f64,
    c: f64,
    ms: [f64; 6],
    mep: f64,
    mvp: f64,
    smax: f64,
    frac: u8,
}

/// Neighbour source cells along one axis (deduplicated, ascending offset order).
#[inline]
fn neighbours(i: usize, n: usize, periodic: bool) -> ([usize; 3], usize) {
    let mut out = [0usize; 3];
    let mut k = 0;
    for di in [-1i64, 0, 1] {
        let c = i as i64 + di;
        let c = if periodic {
            c.rem_euclid(n as i64)
        } else if c < 0 || c >= n as i64 {
            continue;
        } else {
            c
        };
        let c = c as usize;
        if !out[..k].contains(&c) {
            out[k] = c;
            k += 1;
        }
    }
    (out, k)
}

/// Gather the groups of destination cell (i, j, k) into `acc` (cleared first), in the order
/// of their first piece.
fn gather_cell(g: &Grid, p: &Particles, cell_start: &[u32], ijk: [usize; 3], acc: &mut Vec<Acc>) {
    let per = [g.boundary[0] == Boundary::Periodic, g.boundary[1] == Boundary::Periodic, g.boundary[2] == Boundary::Periodic];
    let nb: [([usize; 3], usize); 3] = std::array::from_fn(|a| neighbours(ijk[a], g.n[a], per[a]));
    acc.clear();
    let st = p.strength.as_ref();
    let dm = p.damage.as_ref();
    for &sk in &nb[2].0[..nb[2].1] {
        for &sj in &nb[1].0[..nb[1].1] {
            for &si in &nb[0].0[..nb[0].1] {
                let sc = g.idx(si, sj, sk);
                for q in cell_start[sc] as usize..cell_start[sc + 1] as usize {
                    let hits = (0..3).all(|a| {
                        let (c0, c1) = cell_range(p.x[a][q] - 0.5 * p.h[a][q], p.x[a][q] + 0.5 * p.h[a][q], g.origin[a], g.dx[a], 1.0 / g.dx[a]);
                        range_hits(c0, c1, ijk[a] + g.first[a], g.n[a], per[a])
                    });
                    if !hits {
                        continue;
                    }
                    let mut iv = [[(0.0, 0.0, 0.0); 3]; 3];
                    let mut cnt = [0usize; 3];
                    let mut ok = true;
                    for a in 0..3 {
                        let lo = p.x[a][q] - 0.5 * p.h[a][q];
                        let hi = p.x[a][q] + 0.5 * p.h[a][q];
                        cnt[a] = axis_pieces(lo, hi, g.origin[a], g.dx[a], g.n[a], per[a], ijk[a] + g.first[a], &mut iv[a]);
                        if cnt[a] == 0 {
                            ok = false;
                            break;
                        }
                    }
                    if !ok {
                        continue;
                    }
                    let key = (p.body[q], p.material[q]);
                    let gi = match acc.iter().position(|x| x.key == key) {
                        Some(k) => k,
                        None => {
                            acc.push(Acc { key, lo: [f64::INFINITY; 3], hi: [f64::NEG_INFINITY; 3], ..Default::default() });
                            acc.len() - 1
                        }
                    };
                    let vq = p.volume(q);
                    let a = &mut acc[gi];
                    for &(z0, z1, sz) in &iv[2][..cnt[2]] {
                        for &(y0, y1, sy) in &iv[1][..cnt[1]] {
                            for &(x0, x1, sx) in &iv[0][..cnt[0]] {
                                let b = [(x0, x1, sx), (y0, y1, sy), (z0, z1, sz)];
                                let vol = (x1 - x0) * (y1 - y0) * (z1 - z0);
                                let m = p.mass[q] * vol / vq;
                                a.m += m;
                                a.v += vol;
                                for ax in 0..3 {
                                    let (l, h, s) = b[ax];
                                    a.vx[ax] += vol * (0.5 * (l + h) + s);
                                    a.lo[ax] = a.lo[ax].min(l + s);
                                    a.hi[ax] = a.hi[ax].max(h + s);
                                    a.mu[ax] += m * p.u[ax][q];
                                }
                                a.me += m * p.e[q];
                                a.mt += m * p.temperature[q];
                                a.mp += m * p.p[q];
                                a.c = a.c.max(p.c[q]);
                                if let Some(s) = st {
                                    for k in 0..6 {
                                        a.ms[k] += m * s.s[k][q];
                                    }
                                    a.mep += m * s.eps_p[q];
                                }
                                if let Some(d) = dm {
                                    a.mvp += m * d.vp[q];
                                    a.smax = a.smax.max(d.sigma_max[q]);
                                    a.frac = a.frac.max(d.fractured[q]);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Result of the fast remap.
pub enum FastRemap {
    Done(RemapStats),
    /// Not applicable (a box reaches beyond the neighbour cells, too many groups): use `remap`.
    Fallback,
}

/// Fast remap from `p` (sorted by cell, `cell_start` valid for it) into `out`; on success
/// `out` holds the new particles and `cell_start` their ranges. Walls must have been
/// applied (boxes inside the domain) by the caller via `apply_walls`.
pub fn remap_gather(g: &Grid, p: &Particles, cell_start: &mut Vec<u32>, out: &mut Particles, counts: &mut Vec<u32>, reach: &mut Vec<[i16; 6]>) -> FastRemap {
    use rayon::prelude::*;
    let nc = g.cells();
    let layer = g.n[0] * g.n[1];
    if cell_start.len() != nc + 1 || cell_start[nc] as usize != p.len() {
        return FastRemap::Fallback;
    }
    if g.n.iter().any(|&n| n > 16000) {
        return FastRemap::Fallback;
    }
    // reach ranges and check (boxes reach only the neighbour cells of their source cell)
    reach.clear();
    reach.resize(p.len(), [0; 6]);
    let rp = Ptr(reach.as_mut_ptr());
    let ok = (0..g.n[2]).into_par_iter().all(|k| {
        for c in k * layer..(k + 1) * layer {
            let s = g.ijk(c);
            for q in cell_start[c] as usize..cell_start[c + 1] as usize {
                let mut r = [0i16; 6];
                for a in 0..3 {
                    let lo = p.x[a][q] - 0.5 * p.h[a][q];
                    let hi = p.x[a][q] + 0.5 * p.h[a][q];
                    let (c0, c1) = local(cell_range(lo, hi, g.origin[a], g.dx[a], 1.0 / g.dx[a]), g.first[a]);
                    let sa = s[a] as i64;
                    if c0 < sa - 1 || c1 > sa + 1 {
                        return false;
                    }
                    r[2 * a] = c0 as i16;
                    r[2 * a + 1] = c1 as i16;
                }
                // SAFETY: each particle index belongs to one cell of one layer.
                unsafe { rp.set(q, r) };
            }
        }
        true
    });
    if !ok {
        return FastRemap::Fallback;
    }
    // count pass
    counts.clear();
    counts.resize(nc, 0);
    let cp = Ptr(counts.as_mut_ptr());
    (0..g.n[2]).into_par_iter().for_each(|k| {
        let mut acc = Vec::new();
        for c in k * layer..(k + 1) * layer {
            gather_cell(g, p, cell_start, g.ijk(c), &mut acc);
            // SAFETY: each cell written by its own layer only.
            unsafe { cp.set(c, acc.len() as u32) };
        }
    });
    // lost pieces (free/outflow): sum over the boundary-crossing parts of the boxes
    let mut st = RemapStats::default();
    lost_outside(g, p, &mut st);
    let mut offs = Vec::with_capacity(nc + 1);
    offs.push(0u32);
    let mut tot = 0u32;
    for &c in counts.iter() {
        tot += c;
        offs.push(tot);
    }
    let n_out = tot as usize;
    resize_like(out, p, n_out);
    let strength = p.strength.is_some();
    let damage = p.damage.is_some();
    {
        let f = |v: &mut Vec<f64>| Ptr(v.as_mut_ptr());
        let body = Ptr(out.body.as_mut_ptr());
        let mat = Ptr(out.material.as_mut_ptr());
        let x = [f(&mut out.x[0]), f(&mut out.x[1]), f(&mut out.x[2])];
        let h = [f(&mut out.h[0]), f(&mut out.h[1]), f(&mut out.h[2])];
        let u = [f(&mut out.u[0]), f(&mut out.u[1]), f(&mut out.u[2])];
        let (mass, rho, e, pr, cs, t) = (f(&mut out.mass), f(&mut out.rho), f(&mut out.e), f(&mut out.p), f(&mut out.c), f(&mut out.temperature));
        let sp: Option<([Ptr<f64>; 6], Ptr<f64>)> = out.strength.as_mut().map(|s| {
            let [a, b, c, d, e2, f2] = &mut s.s;
            ([f(a), f(b), f(c), f(d), f(e2), f(f2)], f(&mut s.eps_p))
        });
        let dp: Option<(Ptr<f64>, Ptr<f64>, Ptr<u8>)> = out.damage.as_mut().map(|d| (f(&mut d.vp), f(&mut d.sigma_max), Ptr(d.fractured.as_mut_ptr())));
        let offs_ref = &offs;
        (0..g.n[2]).into_par_iter().for_each(|k| {
            let mut acc = Vec::new();
            for c in k * layer..(k + 1) * layer {
                let ijk = g.ijk(c);
                gather_cell(g, p, cell_start, ijk, &mut acc);
                let ng = acc.len();
                let cell_lo: [f64; 3] = std::array::from_fn(|a| g.origin[a] + (ijk[a] + g.first[a]) as f64 * g.dx[a]);
                let cell_hi: [f64; 3] = std::array::from_fn(|a| cell_lo[a] + g.dx[a]);
                for (gi, a) in acc[..ng].iter().enumerate() {
                    let o = offs_ref[c] as usize + gi;
                    let xc: [f64; 3] = std::array::from_fn(|ax| a.vx[ax] / a.v);
                    let bb: [f64; 3] = std::array::from_fn(|ax| a.hi[ax] - a.lo[ax]);
                    let hh = fit_box(xc, bb, a.v, cell_lo, cell_hi);
                    // SAFETY: output index o is owned by cell c only.
                    unsafe {
                        body.set(o, a.key.0);
                        mat.set(o, a.key.1);
                        for ax in 0..3 {
                            x[ax].set(o, xc[ax]);
                            h[ax].set(o, hh[ax]);
                            u[ax].set(o, a.mu[ax] / a.m);
                        }
                        mass.set(o, a.m);
                        rho.set(o, a.m / a.v);
                        e.set(o, a.me / a.m);
                        pr.set(o, a.mp / a.m);
                        cs.set(o, a.c);
                        t.set(o, a.mt / a.m);
                        if let Some((s6, ep)) = &sp {
                            for kk in 0..6 {
                                s6[kk].set(o, a.ms[kk] / a.m);
                            }
                            ep.set(o, a.mep / a.m);
                        }
                        if let Some((vp, sm, fr)) = &dp {
                            vp.set(o, a.mvp / a.m);
                            sm.set(o, a.smax);
                            fr.set(o, a.frac);
                        }
                    }
                }
            }
        });
    }
    let _ = (strength, damage);
    *cell_start = offs;
    st.merges = p.len().saturating_sub(n_out);
    FastRemap::Done(st)
}

/// Box of volume `v` around `xc` from the bounding box `bb`, kept inside the cell where it
/// can be (the last axis takes the exact volume).
fn fit_box(xc: [f64; 3], bb: [f64; 3], v: f64, cell_lo: [f64; 3], cell_hi: [f64; 3]) -> [f64; 3] {
    // a single piece (or pieces tiling their bounding box) inside the cell: keep it
    let vb = bb[0] * bb[1] * bb[2];
    if (vb - v).abs() <= 1e-12 * v && (0..3).all(|a| xc[a] - 0.5 * bb[a] >= cell_lo[a] - 1e-9 * bb[a] && xc[a] + 0.5 * bb[a] <= cell_hi[a] + 1e-9 * bb[a]) {
        return [bb[0], bb[1], v / (bb[0] * bb[1])];
    }
    let cap: [f64; 3] = std::array::from_fn(|a| 2.0 * (xc[a] - cell_lo[a]).min(cell_hi[a] - xc[a]).max(0.0));
    let mut h = bb;
    let mut free = [true; 3];
    for _ in 0..3 {
        let fixed: f64 = (0..3).filter(|&a| !free[a]).map(|a| h[a]).product();
        let nf = free.iter().filter(|&&f| f).count();
        if nf == 0 {
            break;
        }
        let pf: f64 = (0..3).filter(|&a| free[a]).map(|a| h[a]).product();
        let r = v / (fixed * pf);
        let f = match nf {
            3 => r.cbrt(),
            2 => r.sqrt(),
            _ => r,
        };
        let mut clipped = false;
        for a in 0..3 {
            if free[a] {
                h[a] *= f;
                if h[a] > cap[a] && cap[a] > 0.0 {
                    h[a] = cap[a];
                    free[a] = false;
                    clipped = true;
                }
            }
        }
        if !clipped {
            break;
        }
    }
    h[2] = v / (h[0] * h[1]);
    h
}

/// Resize every field of `out` to `n` (optional blocks as in `like`).
fn resize_like(out: &mut Particles, like: &Particles, n: usize) {
    out.body.resize(n, 0);
    out.material.resize(n, 0);
    for a in 0..3 {
        out.x[a].resize(n, 0.0);
        out.h[a].resize(n, 0.0);
        out.u[a].resize(n, 0.0);
    }
    for v in [&mut out.mass, &mut out.rho, &mut out.e, &mut out.p, &mut out.c, &mut out.temperature] {
        v.resize(n, 0.0);
    }
    match (&like.strength, &mut out.strength) {
        (Some(_), Some(s)) => {
            for k in 0..6 {
                s.s[k].resize(n, 0.0);
            }
            s.eps_p.resize(n, 0.0);
        }
        (Some(_), None) => out.strength = Some(super::StrengthFields { s: std::array::from_fn(|_| vec![0.0; n]), eps_p: vec![0.0; n] }),
        (None, _) => out.strength = None,
    }
    match (&like.damage, &mut out.damage) {
        (Some(_), Some(d)) => {
            d.vp.resize(n, 0.0);
            d.sigma_max.resize(n, 0.0);
            d.fractured.resize(n, 0);
        }
        (Some(_), None) => out.damage = Some(super::DamageFields { vp: vec![0.0; n], sigma_max: vec![0.0; n], fractured: vec![0; n] }),
        (None, _) => out.damage = None,
    }
}

/// Mass, momentum and energy of the parts of boxes outside the domain on free/outflow axes.
fn lost_outside(g: &Grid, p: &Particles, st: &mut RemapStats) {
    let len = g.max();
    let open: Vec<usize> = (0..3).filter(|&a| matches!(g.boundary[a], Boundary::Free | Boundary::Outflow)).collect();
    if open.is_empty() {
        return;
    }
    for q in 0..p.len() {
        // fraction of the volume inside the domain along open axes
        let mut inside = 1.0;
        let mut any = false;
        for &a in &open {
            let lo = p.x[a][q] - 0.5 * p.h[a][q];
            let hi = p.x[a][q] + 0.5 * p.h[a][q];
            let (dl, dh) = (g.lo(a), len[a]);
            if lo < dl - EPS * g.dx[a] || hi > dh + EPS * g.dx[a] {
                any = true;
                // pieces are cut at the faces with the same rule as axis_pieces
                let mut tot = 0.0;
                for c in 0..g.n[a] {
                    let mut iv = [(0.0, 0.0, 0.0); 3];
                    let k = axis_pieces(lo, hi, g.origin[a], g.dx[a], g.n[a], false, c + g.first[a], &mut iv);
                    for &(x0, x1, _) in &iv[..k] {
                        tot += x1 - x0;
                    }
                }
                inside *= tot / (hi - lo);
            }
        }
        if any && inside < 1.0 {
            let m = p.mass[q] * (1.0 - inside);
            st.removed += 1;
            st.lost_mass += m;
            st.lost_energy += m * p.e[q];
            for b in 0..3 {
                st.lost_momentum[b] += m * p.u[b][q];
            }
        }
    }
}

/// Walls: keep every box inside the domain on wall axes (shift, no volume change).
pub fn apply_walls(g: &Grid, p: &mut Particles) {
    let len = g.max();
    for a in 0..3 {
        if g.boundary[a] == Boundary::Wall {
            let (lo, hi) = (g.lo(a), len[a]);
            for i in 0..p.len() {
                let h = p.h[a][i].min(hi - lo);
                p.h[a][i] = h;
                let l = p.x[a][i] - 0.5 * h;
                if l < lo {
                    p.x[a][i] += lo - l;
                }
                let r = p.x[a][i] + 0.5 * h;
                if r > hi {
                    p.x[a][i] -= r - hi;
                }
            }
        }
    }
}

/// Whether [`remap_scatter`] would take its fast path for the particles `keep` selects
/// (after [`apply_walls`], which is applied here to copies): each box reaches only the
/// neighbour cells of the cell `cell_start` lists it in. A distributed run
/// (`parallel::dist`) asks every rank about its own particles, so that all ranks fall back
/// to the reference remap together, as one rank does.
pub fn scatter_fits(g: &Grid, p: &Particles, cell_start: &[u32], keep: &dyn Fn(usize) -> bool) -> bool {
    let nc = g.cells();
    if cell_start.len() != nc + 1 || cell_start[nc] as usize != p.len() || g.n.iter().any(|&n| n > 16000) {
        return false;
    }
    let [nx, ny, _] = g.n;
    let top = g.max();
    let inv = [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]];
    for c in 0..nc {
        let s = [(c % nx) as i64, ((c / nx) % ny) as i64, (c / (nx * ny)) as i64];
        for q in (cell_start[c] as usize..cell_start[c + 1] as usize).filter(|&q| keep(q)) {
            for a in 0..3 {
                let (mut x, mut h) = (p.x[a][q], p.h[a][q]);
                if g.boundary[a] == Boundary::Wall {
                    let (lo, hi) = (g.lo(a), top[a]);
                    h = h.min(hi - lo);
                    let l = x - 0.5 * h;
                    if l < lo {
                        x += lo - l;
                    }
                    let r = x + 0.5 * h;
                    if r > hi {
                        x -= r - hi;
                    }
                }
                let (c0, c1) = local(cell_range(x - 0.5 * h, x + 0.5 * h, g.origin[a], g.dx[a], inv[a]), g.first[a]);
                if c0 < s[a] - 1 || c1 > s[a] + 1 {
                    return false;
                }
            }
        }
    }
    true
}

#[cfg(test)]
mod fast_tests {
    use super::*;

    fn lcg(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*s >> 11) as f64) / ((1u64 << 53) as f64)
    }

    #[test]
    fn gather_remap_matches_split_merge() {
        let mut g = Grid::new([0.0; 3], [1.0, 0.8, 1.2], [6, 5, 4]);
        g.boundary = [Boundary::Periodic, Boundary::Free, Boundary::Wall];
        let mut p = Particles::default();
        let mut s = 7u64;
        for k in 0..4 {
            for j in 0..5 {
                for i in 0..6 {
                    let c = g.cell_center(i, j, k);
                    let nb = if (i + j) % 3 == 0 { 2 } else { 1 };
                    for b in 0..nb {
                        p.body.push(b);
                        p.material.push(0);
                        for a in 0..3 {
                            p.x[a].push(c[a]);
                            p.h[a].push(g.dx[a] * if nb == 2 { 0.5 } else { 1.0 });
                            p.u[a].push(lcg(&mut s) - 0.5);
                        }
                        let r = 1.0 + lcg(&mut s);
                        p.rho.push(r);
                        p.mass.push(r * p.volume(p.len() - 0) * 0.0 + r * p.h[0][p.rho.len() - 1] * p.h[1][p.rho.len() - 1] * p.h[2][p.rho.len() - 1]);
                        p.e.push(1.0 + lcg(&mut s));
                        p.p.push(0.0);
                        p.c.push(1.0);
                        p.temperature.push(300.0);
                    }
                }
            }
        }
        let mut sc = RemapScratch::default();
        remap(&g, &mut p, &mut sc); // sorted, cell_start valid
        for i in 0..p.len() {
            for a in 0..3 {
                p.x[a][i] += (lcg(&mut s) - 0.5) * 0.6 * g.dx[a];
                p.h[a][i] *= 0.7 + 0.6 * lcg(&mut s);
            }
            p.rho[i] = p.mass[i] / p.volume(i);
        }
        apply_walls(&g, &mut p);
        let mut a = p.clone();
        let sa = remap(&g, &mut a, &mut RemapScratch::default());
        let mut out = Particles::default();
        let mut cs = sc.cell_start.clone();
        let sb = match remap_gather(&g, &p, &mut cs, &mut out, &mut Vec::new(), &mut Vec::new()) {
            FastRemap::Done(s) => s,
            FastRemap::Fallback => panic!("fallback"),
        };
        assert_eq!(a.len(), out.len());
        assert!((sa.lost_mass - sb.lost_mass).abs() < 1e-12, "{} {}", sa.lost_mass, sb.lost_mass);
        let tot = |p: &Particles| {
            let mut t = [0.0; 8];
            for i in 0..p.len() {
                t[0] += p.mass[i];
                t[1] += p.volume(i);
                t[2] += p.mass[i] * p.e[i];
                for k in 0..3 {
                    t[3 + k] += p.mass[i] * p.u[k][i];
                }
                t[6] += p.volume(i) * p.x[2][i];
                t[7] += p.volume(i) * p.x[1][i];
            }
            t
        };
        let (ta, tb, t0) = (tot(&a), tot(&out), tot(&p));
        for k in 0..8 {
            assert!((ta[k] - tb[k]).abs() < 1e-12 * t0[k].abs().max(1.0), "sum {k}: {} vs {}", ta[k], tb[k]);
        }
        // same particles per (cell, body): mass, centre, velocity
        let key = |p: &Particles, i: usize| (cell_index(&g, p.x[0][i], p.x[1][i], p.x[2][i]), p.body[i]);
        let mut ka: Vec<_> = (0..a.len()).map(|i| (key(&a, i), i)).collect();
        let mut kb: Vec<_> = (0..out.len()).map(|i| (key(&out, i), i)).collect();
        ka.sort();
        kb.sort();
        for (&(k1, i), &(k2, j)) in ka.iter().zip(kb.iter()) {
            assert_eq!(k1, k2);
            assert!((a.mass[i] - out.mass[j]).abs() < 1e-12);
            for k in 0..3 {
                assert!((a.x[k][i] - out.x[k][j]).abs() < 1e-12, "x {i} {k}");
                assert!((a.u[k][i] - out.u[k][j]).abs() < 1e-12);
            }
        }
        // totals before minus lost equal after (free y faces)
        assert!((t0[0] - sb.lost_mass - tb[0]).abs() < 1e-12);
        assert!((t0[2] - sb.lost_energy - tb[2]).abs() < 1e-12);
        assert_eq!(cs[g.cells()] as usize, out.len());
    }

    #[test]
    fn scatter_remap_matches_split_merge() {
        let mut g = Grid::new([0.0; 3], [1.0, 0.8, 1.2], [6, 5, 4]);
        g.boundary = [Boundary::Periodic, Boundary::Free, Boundary::Wall];
        let mut p = Particles::default();
        let mut s = 7u64;
        for k in 0..4 {
            for j in 0..5 {
                for i in 0..6 {
                    let c = g.cell_center(i, j, k);
                    let nb = if (i + j) % 3 == 0 { 2 } else { 1 };
                    for b in 0..nb {
                        p.body.push(b);
                        p.material.push(0);
                        for a in 0..3 {
                            p.x[a].push(c[a]);
                            p.h[a].push(g.dx[a] * if nb == 2 { 0.5 } else { 1.0 });
                            p.u[a].push(lcg(&mut s) - 0.5);
                        }
                        let r = 1.0 + lcg(&mut s);
                        p.rho.push(r);
                        p.mass.push(r * p.volume(p.len() - 0) * 0.0 + r * p.h[0][p.rho.len() - 1] * p.h[1][p.rho.len() - 1] * p.h[2][p.rho.len() - 1]);
                        p.e.push(1.0 + lcg(&mut s));
                        p.p.push(0.0);
                        p.c.push(1.0);
                        p.temperature.push(300.0);
                    }
                }
            }
        }
        let mut sc = RemapScratch::default();
        remap(&g, &mut p, &mut sc); // sorted, cell_start valid
        for i in 0..p.len() {
            for a in 0..3 {
                p.x[a][i] += (lcg(&mut s) - 0.5) * 0.6 * g.dx[a];
                p.h[a][i] *= 0.7 + 0.6 * lcg(&mut s);
            }
            p.rho[i] = p.mass[i] / p.volume(i);
        }
        apply_walls(&g, &mut p);
        let mut a = p.clone();
        let sa = remap(&g, &mut a, &mut RemapScratch::default());
        let mut out = p.clone();
        let mut cs = sc.cell_start.clone();
        let sb = match remap_scatter(&g, &mut out, &mut cs, &mut RemapWindow::default()) {
            FastRemap::Done(s) => s,
            FastRemap::Fallback => panic!("fallback"),
        };
        assert_eq!(a.len(), out.len());
        assert!((sa.lost_mass - sb.lost_mass).abs() < 1e-12, "{} {}", sa.lost_mass, sb.lost_mass);
        let tot = |p: &Particles| {
            let mut t = [0.0; 8];
            for i in 0..p.len() {
                t[0] += p.mass[i];
                t[1] += p.volume(i);
                t[2] += p.mass[i] * p.e[i];
                for k in 0..3 {
                    t[3 + k] += p.mass[i] * p.u[k][i];
                }
                t[6] += p.volume(i) * p.x[2][i];
                t[7] += p.volume(i) * p.x[1][i];
            }
            t
        };
        let (ta, tb, t0) = (tot(&a), tot(&out), tot(&p));
        for k in 0..8 {
            assert!((ta[k] - tb[k]).abs() < 1e-12 * t0[k].abs().max(1.0), "sum {k}: {} vs {}", ta[k], tb[k]);
        }
        // same particles per (cell, body): mass, centre, velocity
        let key = |p: &Particles, i: usize| (cell_index(&g, p.x[0][i], p.x[1][i], p.x[2][i]), p.body[i]);
        let mut ka: Vec<_> = (0..a.len()).map(|i| (key(&a, i), i)).collect();
        let mut kb: Vec<_> = (0..out.len()).map(|i| (key(&out, i), i)).collect();
        ka.sort();
        kb.sort();
        for (&(k1, i), &(k2, j)) in ka.iter().zip(kb.iter()) {
            assert_eq!(k1, k2);
            assert!((a.mass[i] - out.mass[j]).abs() < 1e-12);
            for k in 0..3 {
                assert!((a.x[k][i] - out.x[k][j]).abs() < 1e-12, "x {i} {k}");
                assert!((a.u[k][i] - out.u[k][j]).abs() < 1e-12);
            }
        }
        // totals before minus lost equal after (free y faces)
        assert!((t0[0] - sb.lost_mass - tb[0]).abs() < 1e-12);
        assert!((t0[2] - sb.lost_energy - tb[2]).abs() < 1e-12);
        assert_eq!(cs[g.cells()] as usize, out.len());
    }
}

// ---------------------------------------------------------------------------------------
// Windowed scatter form of the fast remap: the source z-layers are taken in order (on a
// periodic z axis the last one first) and every source particle cuts itself along the
// faces and adds its pieces to the sums of the destination cells. Only the destination
// layers still receiving pieces, or finished but not yet written back, hold sums: a few
// layers at a time instead of the grid, so the sums stay in cache and cost a few bytes per
// cell. A finished layer is written back into the particle store in place as soon as its
// output range no longer overlaps source particles that are still to be read (by the
// scatter or by the gather of a later layer). Within a source layer bands of y-rows run in
// parallel (a fixed partition, see `scatter_layer`), so every cell receives its pieces in
// the same order for any thread count. Cells that receive more
// than one (body, material) group are recomputed by the gather form.

/// Sums of the first (body, material) group that reaches a destination cell (two cache
/// lines). Pressure, sound speed and temperature are not carried: the EOS pass that follows
/// the remap evaluates them from ρ and e.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct CellSum {
    /// (body << 16) | material of the first piece; `EMPTY` before any piece.
    key: u32,
    /// `MULTI` once a piece of another group arrived (the cell is then gathered);
    /// `PARTIAL` once a piece that is not a whole source box arrived; `DEFERRED` while the
    /// only piece is a whole box inside its own cell, recorded by its particle index (in
    /// `m`) and not yet summed; `COPY` once such a particle's fields are copied here
    /// verbatim (see `copy_deferred`); plus `PIECE` per piece.
    multi: u32,
    m: f64,
    v: f64,
    me: f64,
    vx: [f64; 3],
    mu: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
}

const EMPTY: u32 = u32::MAX;
/// `CellSum::multi` flags and piece counter.
const MULTI: u32 = 1;
const PARTIAL: u32 = 2;
const DEFERRED: u32 = 4;
const COPY: u32 = 8;
const PIECE: u32 = 16;

const EMPTY_SUM: CellSum = CellSum { key: EMPTY, multi: 0, m: 0.0, v: 0.0, me: 0.0, vx: [0.0; 3], mu: [0.0; 3], lo: [0.0; 3], hi: [0.0; 3] };

/// Sums of one destination z-layer.
#[derive(Default)]
struct LayerSums {
    s: Vec<CellSum>,
    /// Mass-weighted deviator and plastic strain (strength only).
    ms: Vec<[f64; 7]>,
    /// Mass-weighted pore volume, largest tension, fractured flag (damage only).
    md: Vec<(f64, f64, u8)>,
    /// Groups of the multi-group cells (cell index within the layer, groups), by cell.
    multi: Vec<(usize, Vec<Acc>)>,
    /// Every key is `EMPTY` (set by `write_layer`, which resets the cells it reads).
    clean: bool,
}

impl LayerSums {
    fn reset(&mut self, n: usize, strength: bool, damage: bool) {
        // values are set by the first piece of each cell: only the keys are reset, by
        // `write_layer` as it reads them
        if !(self.clean && self.s.len() == n) {
            self.s.clear();
            self.s.resize(n, EMPTY_SUM);
        }
        self.clean = false;
        if strength {
            self.ms.resize(n, [0.0; 7]);
        }
        if damage {
            self.md.resize(n, (0.0, 0.0, 0));
        }
        self.multi.clear();
    }
}

/// Reusable state of the windowed scatter remap: a pool of per-layer sums (a few layers
/// are in use at a time) and the new per-cell ranges.
#[derive(Default)]
pub struct RemapWindow {
    pool: Vec<LayerSums>,
    new_start: Vec<u32>,
    /// Per source particle: 1 when its box lies inside its own cell.
    inside: Vec<u8>,
    /// Rows (along y) of the whole grid when the grid is a box of it (`Grid::first`; 0:
    /// the grid's own): the bands of `scatter_layer` are those of the whole grid, so a
    /// box's cells get their pieces in the one-rank order (`parallel::block`).
    pub whole_rows: usize,
}

impl RemapWindow {
    /// Bytes held (layer sums in the pool, the spare per-cell range array, the flags).
    pub fn bytes(&self) -> usize {
        let l: usize = self.pool.iter().map(|l| l.s.capacity() * std::mem::size_of::<CellSum>() + l.ms.capacity() * 56 + l.md.capacity() * 24).sum();
        l + self.new_start.capacity() * 4 + self.inside.capacity()
    }
}

/// Rows per band in the parallel scatter of a layer (≥ 4 so that bands run independently).
const ROWS_PER_BAND: usize = 8;

/// Pointers to the sums of one destination layer.
#[derive(Clone, Copy)]
struct LayerPtr {
    s: Ptr<CellSum>,
    ms: Ptr<[f64; 7]>,
    md: Ptr<(f64, f64, u8)>,
}

/// Resize every field of `p` (and its optional blocks) to `n`.
fn resize_all(p: &mut Particles, n: usize) {
    p.body.resize(n, 0);
    p.material.resize(n, 0);
    for a in 0..3 {
        p.x[a].resize(n, 0.0);
        p.h[a].resize(n, 0.0);
        p.u[a].resize(n, 0.0);
    }
    for v in [&mut p.mass, &mut p.rho, &mut p.e, &mut p.p, &mut p.c, &mut p.temperature] {
        v.resize(n, 0.0);
    }
    if let Some(s) = p.strength.as_mut() {
        for k in 0..6 {
            s.s[k].resize(n, 0.0);
        }
        s.eps_p.resize(n, 0.0);
    }
    if let Some(d) = p.damage.as_mut() {
        d.vp.resize(n, 0.0);
        d.sigma_max.resize(n, 0.0);
        d.fractured.resize(n, 0);
    }
}

/// Intervals of a box on one axis: (dest cell, lo, hi, shift); dest = usize::MAX when
/// outside a non-periodic domain.
#[inline]
fn axis_cuts(lo: f64, hi: f64, o: f64, d: f64, inv: f64, n: usize, periodic: bool, first: usize, out: &mut [(usize, f64, f64, f64); 3]) -> usize {
    let (c0, c1) = cell_range(lo, hi, o, d, inv);
    let nn = n as i64;
    let map = |c: i64| -> (usize, f64) {
        // the cut positions from the whole grid's cell c, the destination in the grid's cells
        let c = c - first as i64;
        if periodic {
            // one period away at most when called from the remap (boxes checked)
            let w = if c < 0 { c + nn } else if c >= nn { c - nn } else { c };
            let w = if (0..nn).contains(&w) { w } else { c.rem_euclid(nn) };
            (w as usize, (w - c) as f64 * d)
        } else if c < 0 || c >= nn {
            (usize::MAX, 0.0)
        } else {
            (c as usize, 0.0)
        }
    };
    if c0 == c1 {
        let (dc, s) = map(c0);
        out[0] = (dc, lo, hi, s);
        return 1;
    }
    let mut k = 0;
    let mut c = c0;
    while c <= c1 && k < 3 {
        let a0 = if c == c0 { lo } else { o + c as f64 * d };
        let a1 = if c == c1 { hi } else { o + (c + 1) as f64 * d };
        let (dc, s) = map(c);
        out[k] = (dc, a0, a1, s);
        k += 1;
        c += 1;
    }
    k
}


/// The sums of a cell from its first piece: piece `b` (lo, hi, periodic shift per axis) of
/// source particle `q`, of volume `vol` and mass `m`; `flags` for `CellSum::multi`.
///
/// # Safety
/// Cell `d` of `l` is written by this thread only.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn first_piece(p: &Particles, l: LayerPtr, d: usize, q: usize, kq: u32, flags: u32, b: &[(f64, f64, f64); 3], vol: f64, m: f64) {
    let eq = p.e[q];
    *l.s.at(d) = CellSum {
        key: kq,
        multi: flags,
        m,
        v: vol,
        me: m * eq,
        vx: std::array::from_fn(|ax| vol * (0.5 * (b[ax].0 + b[ax].1) + b[ax].2)),
        mu: std::array::from_fn(|ax| m * p.u[ax][q]),
        lo: std::array::from_fn(|ax| b[ax].0 + b[ax].2),
        hi: std::array::from_fn(|ax| b[ax].1 + b[ax].2),
    };
    if let Some(ss) = p.strength.as_ref() {
        let e = &mut *l.ms.at(d);
        *e = [0.0; 7];
        for kk in 0..6 {
            e[kk] += m * ss.s[kk][q];
        }
        e[6] += m * ss.eps_p[q];
    }
    if let Some(dd) = p.damage.as_ref() {
        let e = &mut *l.md.at(d);
        *e = (0.0, 0.0, 0);
        e.0 += m * dd.vp[q];
        e.1 = e.1.max(dd.sigma_max[q]);
        e.2 = e.2.max(dd.fractured[q]);
    }
}

/// The whole box of particle `q` as one piece with no shift (a box inside its own cell),
/// and its volume and mass, with the arithmetic of the general path in `scatter_layer`.
#[inline(always)]
fn whole_piece(p: &Particles, q: usize) -> ([(f64, f64, f64); 3], f64, f64) {
    let b: [(f64, f64, f64); 3] = std::array::from_fn(|a| (p.x[a][q] - 0.5 * p.h[a][q], p.x[a][q] + 0.5 * p.h[a][q], 0.0));
    let vq = p.h[0][q] * p.h[1][q] * p.h[2][q];
    let vol = (b[0].1 - b[0].0) * (b[1].1 - b[1].0) * (b[2].1 - b[2].0);
    (b, vol, p.mass[q] / vq * vol)
}

/// Turn a `DEFERRED` cell (the whole box of one particle inside its own cell, the
/// particle's index kept in `m`) into the sums of that piece.
///
/// # Safety
/// Cell `d` of `l` is written by this thread only; the source particle is intact.
#[inline(always)]
unsafe fn materialise(p: &Particles, l: LayerPtr, d: usize) {
    let cell = &*l.s.at(d);
    let q = cell.m.to_bits() as usize;
    let (key, flags) = (cell.key, cell.multi & !DEFERRED);
    let (b, vol, m) = whole_piece(p, q);
    first_piece(p, l, d, q, key, flags, &b, vol, m);
}

/// Turn a `DEFERRED` cell whose only piece is its particle's whole box into a `COPY`
/// cell: the particle's fields verbatim (x in `vx`, h in `lo`, u in `mu`, mass in `m`,
/// ρ in `v`, e in `me`, the deviator and plastic strain in `ms`, the damage fields in
/// `md`), written back bit for bit at the cell's new index by `write_layer`. So such a
/// particle keeps its bits whatever its index in the store, which depends on the
/// particles of the earlier cells (on a rank of a block decomposition, ghost cells
/// included), not on the cell.
///
/// # Safety
/// Cell `d` of `l` is written by this thread only; the source particle is intact.
#[inline(always)]
unsafe fn copy_deferred(p: &Particles, l: LayerPtr, d: usize) {
    let cell = &mut *l.s.at(d);
    let q = cell.m.to_bits() as usize;
    cell.multi = (cell.multi & !DEFERRED) | COPY;
    cell.m = p.mass[q];
    cell.v = p.rho[q];
    cell.me = p.e[q];
    for a in 0..3 {
        cell.vx[a] = p.x[a][q];
        cell.lo[a] = p.h[a][q];
        cell.mu[a] = p.u[a][q];
    }
    if let Some(ss) = p.strength.as_ref() {
        let e = &mut *l.ms.at(d);
        for kk in 0..6 {
            e[kk] = ss.s[kk][q];
        }
        e[6] = ss.eps_p[q];
    }
    if let Some(dd) = p.damage.as_ref() {
        *l.md.at(d) = (dd.vp[q], dd.sigma_max[q], dd.fractured[q]);
    }
}

/// Scatter source layer `s` into the destination layer sums `lp` (indexed by destination
/// layer; those `s` reaches must be set). `inside[q]` marks a particle whose box lies in
/// its own cell: it is one whole piece, and a cell that gets it first only records it
/// (`DEFERRED`): most such cells get no other piece and keep their particle as it is.
/// Returns what left through free/outflow faces, in a fixed order.
#[allow(clippy::too_many_arguments)]
fn scatter_layer(g: &Grid, p: &Particles, cs: &[u32], s: usize, lp: &[Option<LayerPtr>], per: [bool; 3], inside: &[u8], whole_rows: usize) -> RemapStats {
    use rayon::prelude::*;
    let [nx, ny, _] = g.n;
    let layer = nx * ny;
    let st = p.strength.as_ref();
    let dm = p.damage.as_ref();
    let inv = [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]];
    let row = |j: usize| -> RemapStats {
        let mut lost = RemapStats::default();
        let c0 = s * layer + j * nx;
        for i in 0..nx {
            for q in cs[c0 + i] as usize..cs[c0 + i + 1] as usize {
                let kq = ((p.body[q] as u32) << 16) | p.material[q] as u32;
                if inside[q] != 0 {
                    let Some(l) = lp[s] else { continue };
                    let d = i + nx * j;
                    // SAFETY: as in the general path below.
                    unsafe {
                        let cell = &mut *l.s.at(d);
                        if cell.key == EMPTY {
                            cell.key = kq;
                            cell.multi = PIECE | DEFERRED;
                            cell.m = f64::from_bits(q as u64);
                            continue;
                        }
                    }
                }
                let mut iv = [[(0usize, 0.0, 0.0, 0.0); 3]; 3];
                let mut cnt = [0usize; 3];
                if inside[q] != 0 {
                    let o = [i, j, s];
                    for a in 0..3 {
                        iv[a][0] = (o[a], p.x[a][q] - 0.5 * p.h[a][q], p.x[a][q] + 0.5 * p.h[a][q], 0.0);
                    }
                    cnt = [1, 1, 1];
                } else {
                    for a in 0..3 {
                        cnt[a] = axis_cuts(p.x[a][q] - 0.5 * p.h[a][q], p.x[a][q] + 0.5 * p.h[a][q], g.origin[a], g.dx[a], inv[a], g.n[a], per[a], g.first[a], &mut iv[a]);
                    }
                }
                let vq = p.h[0][q] * p.h[1][q] * p.h[2][q];
                let first = if cnt == [1, 1, 1] { PIECE } else { PIECE | PARTIAL };
                let mpv = p.mass[q] / vq;
                let eq = p.e[q];
                let uq = [p.u[0][q], p.u[1][q], p.u[2][q]];
                for &(dz, z0, z1, sz) in &iv[2][..cnt[2]] {
                    for &(dy, y0, y1, sy) in &iv[1][..cnt[1]] {
                        for &(dxc, x0, x1, sx) in &iv[0][..cnt[0]] {
                            let vol = (x1 - x0) * (y1 - y0) * (z1 - z0);
                            let m = mpv * vol;
                            if dz == usize::MAX || dy == usize::MAX || dxc == usize::MAX {
                                lost.removed += 1;
                                lost.lost_mass += m;
                                lost.lost_energy += m * eq;
                                for b in 0..3 {
                                    lost.lost_momentum[b] += m * uq[b];
                                }
                                continue;
                            }
                            let Some(l) = lp[dz] else { continue };
                            let d = dxc + nx * dy;
                            let b = [(x0, x1, sx), (y0, y1, sy), (z0, z1, sz)];
                            // SAFETY: rows running together write disjoint destination rows;
                            // one source layer at a time.
                            unsafe {
                                let cell = &mut *l.s.at(d);
                                if cell.key == EMPTY {
                                    first_piece(p, l, d, q, kq, first, &b, vol, m);
                                    continue;
                                }
                                if cell.key != kq {
                                    cell.multi |= MULTI;
                                    continue;
                                }
                                if cell.multi & DEFERRED != 0 {
                                    materialise(p, l, d);
                                }
                                let cell = &mut *l.s.at(d);
                                cell.multi = cell.multi.saturating_add(PIECE);
                                cell.m += m;
                                cell.v += vol;
                                cell.me += m * eq;
                                for ax in 0..3 {
                                    let (lo, hi, sh) = b[ax];
                                    cell.vx[ax] += vol * (0.5 * (lo + hi) + sh);
                                    cell.mu[ax] += m * uq[ax];
                                    cell.lo[ax] = cell.lo[ax].min(lo + sh);
                                    cell.hi[ax] = cell.hi[ax].max(hi + sh);
                                }
                                if let Some(ss) = st {
                                    let e = &mut *l.ms.at(d);
                                    for kk in 0..6 {
                                        e[kk] += m * ss.s[kk][q];
                                    }
                                    e[6] += m * ss.eps_p[q];
                                }
                                if let Some(dd) = dm {
                                    let e = &mut *l.md.at(d);
                                    e.0 += m * dd.vp[q];
                                    e.1 = e.1.max(dd.sigma_max[q]);
                                    e.2 = e.2.max(dd.fractured[q]);
                                }
                            }
                        }
                    }
                }
            }
        }
        lost
    };
    // bands of consecutive rows (their destination rows stay in cache); the bands are
    // those of the whole grid's rows (`whole_rows`, of which this grid holds
    // first[1]..first[1] + ny), its count depends on their number only. First every
    // band's rows but its last two, then those: rows running at the same time are ≥ 3
    // apart, so their destination rows are disjoint. A cell thus gets its pieces in the
    // same order on a box of the grid as on the whole grid.
    let (j_off, nyw) = (g.first[1], whole_rows.max(g.first[1] + ny));
    let nb = (nyw / ROWS_PER_BAND).max(1);
    let band = |b: usize| (b * nyw / nb, (b + 1) * nyw / nb);
    let mut parts: Vec<RemapStats> = Vec::new();
    if nb == 1 {
        parts.extend((0..ny).map(row));
    } else {
        for phase in 0..2 {
            let v: Vec<Vec<RemapStats>> = (0..nb)
                .into_par_iter()
                .map(|b| {
                    let (j0, j1) = band(b);
                    let r = if phase == 0 { j0..j1 - 2 } else { j1 - 2..j1 };
                    // the band's rows in this grid's indices
                    let r = r.start.clamp(j_off, j_off + ny) - j_off..r.end.clamp(j_off, j_off + ny) - j_off;
                    r.map(row).collect()
                })
                .collect();
            parts.extend(v.into_iter().flatten());
        }
    }
    let mut st = RemapStats::default();
    for l in &parts {
        st.removed += l.removed;
        st.lost_mass += l.lost_mass;
        st.lost_energy += l.lost_energy;
        for b in 0..3 {
            st.lost_momentum[b] += l.lost_momentum[b];
        }
    }
    st
}

/// Write the particles of finished destination layer `f` into `p` at their new indices
/// (p, c and T excepted: the EOS pass after the remap sets them).
///
/// A cell still `DEFERRED` is left as it is: its only piece is the whole box of the only
/// particle of the same cell, which keeps its index (a particle that crossed no face and
/// got no piece from a neighbour: the sums would give back its own values, to round-off);
/// a `COPY` cell (such a particle whose index changed) gets the particle's fields verbatim.
fn write_layer(g: &Grid, p: &mut Particles, ls: &mut LayerSums, f: usize, new_start: &[u32]) {
    use rayon::prelude::*;
    let [nx, ny, _] = g.n;
    let layer = nx * ny;
    let fp = |v: &mut Vec<f64>| Ptr(v.as_mut_ptr());
    let body = Ptr(p.body.as_mut_ptr());
    let mat = Ptr(p.material.as_mut_ptr());
    let [x0, x1, x2] = &mut p.x;
    let x = [fp(x0), fp(x1), fp(x2)];
    let [h0, h1, h2] = &mut p.h;
    let h = [fp(h0), fp(h1), fp(h2)];
    let [u0, u1, u2] = &mut p.u;
    let u = [fp(u0), fp(u1), fp(u2)];
    let (mass, rho, e) = (fp(&mut p.mass), fp(&mut p.rho), fp(&mut p.e));
    let sp: Option<([Ptr<f64>; 6], Ptr<f64>)> = p.strength.as_mut().map(|s| {
        let [a, b, c, d, e2, f2] = &mut s.s;
        ([fp(a), fp(b), fp(c), fp(d), fp(e2), fp(f2)], fp(&mut s.eps_p))
    });
    let dp: Option<(Ptr<f64>, Ptr<f64>, Ptr<u8>)> = p.damage.as_mut().map(|d| (fp(&mut d.vp), fp(&mut d.sigma_max), Ptr(d.fractured.as_mut_ptr())));
    let write = |o: usize, a: &Acc, cell_lo: [f64; 3], cell_hi: [f64; 3]| {
        let iv = 1.0 / a.v;
        let im = 1.0 / a.m;
        let xc: [f64; 3] = std::array::from_fn(|ax| a.vx[ax] * iv);
        let bb: [f64; 3] = std::array::from_fn(|ax| a.hi[ax] - a.lo[ax]);
        let hh = fit_box(xc, bb, a.v, cell_lo, cell_hi);
        // SAFETY: output index o belongs to one cell.
        unsafe {
            body.set(o, a.key.0);
            mat.set(o, a.key.1);
            for ax in 0..3 {
                x[ax].set(o, xc[ax]);
                h[ax].set(o, hh[ax]);
                u[ax].set(o, a.mu[ax] * im);
            }
            mass.set(o, a.m);
            rho.set(o, a.m * iv);
            e.set(o, a.me * im);
            if let Some((s6, ep)) = &sp {
                for kk in 0..6 {
                    s6[kk].set(o, a.ms[kk] / a.m);
                }
                ep.set(o, a.mep / a.m);
            }
            if let Some((vp, sm, fr)) = &dp {
                vp.set(o, a.mvp / a.m);
                sm.set(o, a.smax);
                fr.set(o, a.frac);
            }
        }
    };
    let strength = sp.is_some();
    let damage = dp.is_some();
    let LayerSums { s: sums, ms, md, multi, clean } = ls;
    let (sp_copy, dp_copy) = (&sp, &dp);
    let sp = Ptr(sums.as_mut_ptr());
    let (ms, md, multi): (&[[f64; 7]], &[(f64, f64, u8)], &[(usize, Vec<Acc>)]) = (ms, md, multi);
    (0..ny).into_par_iter().for_each(|j| {
        for i in 0..nx {
            let lc = i + nx * j;
            // SAFETY: row j's cells are read and reset by this task only.
            let cell = unsafe {
                let c = *sp.at(lc);
                (*sp.at(lc)).key = EMPTY;
                c
            };
            if cell.key == EMPTY {
                continue;
            }
            let cell_lo = [g.origin[0] + (i + g.first[0]) as f64 * g.dx[0], g.origin[1] + (j + g.first[1]) as f64 * g.dx[1], g.origin[2] + (f + g.first[2]) as f64 * g.dx[2]];
            let cell_hi: [f64; 3] = std::array::from_fn(|a| cell_lo[a] + g.dx[a]);
            let c = f * layer + lc;
            let o = new_start[c] as usize;
            if cell.multi & DEFERRED != 0 && cell.multi & MULTI == 0 {
                // still deferred: the cell keeps its particle (see `remap_scatter`)
                continue;
            }
            if cell.multi & COPY != 0 && cell.multi & MULTI == 0 {
                // the cell's particle verbatim (`copy_deferred`)
                // SAFETY: output index o belongs to this cell only.
                unsafe {
                    body.set(o, (cell.key >> 16) as u16);
                    mat.set(o, (cell.key & 0xffff) as u16);
                    for ax in 0..3 {
                        x[ax].set(o, cell.vx[ax]);
                        h[ax].set(o, cell.lo[ax]);
                        u[ax].set(o, cell.mu[ax]);
                    }
                    mass.set(o, cell.m);
                    rho.set(o, cell.v);
                    e.set(o, cell.me);
                    if let Some((s6, ep)) = sp_copy {
                        let s = ms[lc];
                        for kk in 0..6 {
                            s6[kk].set(o, s[kk]);
                        }
                        ep.set(o, s[6]);
                    }
                    if let Some((vp, sm, fr)) = dp_copy {
                        let d = md[lc];
                        vp.set(o, d.0);
                        sm.set(o, d.1);
                        fr.set(o, d.2);
                    }
                }
                continue;
            }
            if cell.multi & MULTI != 0 {
                if let Ok(k) = multi.binary_search_by_key(&lc, |v| v.0) {
                    for (gi, a) in multi[k].1.iter().enumerate() {
                        write(o + gi, a, cell_lo, cell_hi);
                    }
                }
                continue;
            }
            let mut a = Acc {
                key: ((cell.key >> 16) as u16, (cell.key & 0xffff) as u16),
                m: cell.m,
                v: cell.v,
                vx: cell.vx,
                mu: cell.mu,
                me: cell.me,
                lo: cell.lo,
                hi: cell.hi,
                ..Default::default()
            };
            if strength {
                let s = ms[lc];
                a.ms.copy_from_slice(&s[..6]);
                a.mep = s[6];
            }
            if damage {
                let d = md[lc];
                a.mvp = d.0;
                a.smax = d.1;
                a.frac = d.2;
            }
            write(o, &a, cell_lo, cell_hi);
        }
    });
    *clean = true;
}

/// Fast remap in place (see above): `p` sorted by cell with `cell_start` valid for it;
/// afterwards `p` holds the new particles, sorted, and `cell_start` their ranges. Walls
/// must have been applied (boxes inside the domain) by the caller via `apply_walls`.
/// Falls back (nothing changed) when a box reaches beyond the neighbour cells of its cell.
pub fn remap_scatter(g: &Grid, p: &mut Particles, cell_start: &mut Vec<u32>, w: &mut RemapWindow) -> FastRemap {
    use rayon::prelude::*;
    let nc = g.cells();
    let [nx, ny, nz] = g.n;
    let layer = nx * ny;
    if cell_start.len() != nc + 1 || cell_start[nc] as usize != p.len() || g.n.iter().any(|&n| n > 16000) {
        return FastRemap::Fallback;
    }
    // every box reaches only the neighbour cells of its cell (checked before any write);
    // mark the boxes that lie inside their own cell
    let mut inside = std::mem::take(&mut w.inside);
    inside.clear();
    inside.resize(p.len(), 0);
    {
        let cs: &[u32] = cell_start;
        let pr: &Particles = p;
        let ip = Ptr(inside.as_mut_ptr());
        let inv = [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]];
        let ok = (0..nz * ny).into_par_iter().all(|r| {
            let (j, k) = (r % ny, r / ny);
            for i in 0..nx {
                let c = r * nx + i;
                let s = [i as i64, j as i64, k as i64];
                for q in cs[c] as usize..cs[c + 1] as usize {
                    let mut own = true;
                    for a in 0..3 {
                        let (lo, hi) = (pr.x[a][q] - 0.5 * pr.h[a][q], pr.x[a][q] + 0.5 * pr.h[a][q]);
                        if inside_cell(lo, hi, g.origin[a], inv[a], s[a] + g.first[a] as i64) {
                            continue;
                        }
                        let (c0, c1) = local(cell_range(lo, hi, g.origin[a], g.dx[a], inv[a]), g.first[a]);
                        if c0 < s[a] - 1 || c1 > s[a] + 1 {
                            return false;
                        }
                        own &= c0 == s[a] && c1 == s[a];
                    }
                    // SAFETY: each particle index belongs to one cell of one row.
                    unsafe { ip.set(q, own as u8) };
                }
            }
            true
        });
        if !ok {
            w.inside = inside;
            return FastRemap::Fallback;
        }
    }
    let strength = p.strength.is_some();
    let damage = p.damage.is_some();
    let per = [g.boundary[0] == Boundary::Periodic, g.boundary[1] == Boundary::Periodic, g.boundary[2] == Boundary::Periodic];
    let n_in = p.len();
    let mut new_start = std::mem::take(&mut w.new_start);
    new_start.clear();
    new_start.resize(nc + 1, 0);
    // source layers in order; on a periodic z axis the last one first, so that destination
    // layers finish in ascending order
    let order: Vec<usize> = if per[2] && nz >= 2 { std::iter::once(nz - 1).chain(0..nz - 1).collect() } else { (0..nz).collect() };
    let mut pending: Vec<usize> = (0..nz).map(|d| neighbours(d, nz, per[2]).1).collect();
    let mut slots: Vec<Option<LayerSums>> = (0..nz).map(|_| None).collect();
    let mut lp: Vec<Option<LayerPtr>> = vec![None; nz];
    let mut st = RemapStats::default();
    let mut next_final = 0usize;
    let mut total = 0usize;
    let mut ready: Vec<usize> = Vec::new();
    for &s in &order {
        let (dl, nd) = neighbours(s, nz, per[2]);
        for &d in &dl[..nd] {
            if slots[d].is_none() {
                let mut ls = w.pool.pop().unwrap_or_default();
                ls.reset(layer, strength, damage);
                slots[d] = Some(ls);
            }
            let ls = slots[d].as_mut().expect("slot just filled");
            lp[d] = Some(LayerPtr { s: Ptr(ls.s.as_mut_ptr()), ms: Ptr(ls.ms.as_mut_ptr()), md: Ptr(ls.md.as_mut_ptr()) });
        }
        let lost = scatter_layer(g, p, cell_start, s, &lp, per, &inside, w.whole_rows);
        st.removed += lost.removed;
        st.lost_mass += lost.lost_mass;
        st.lost_energy += lost.lost_energy;
        for b in 0..3 {
            st.lost_momentum[b] += lost.lost_momentum[b];
        }
        for &d in &dl[..nd] {
            pending[d] -= 1;
            lp[d] = None;
        }
        // finish destination layers in ascending order (by rows in parallel): gather the
        // multi-group cells and sum the deferred ones that do not keep their particle
        // (their sources are still intact), and give every cell its new index range
        while next_final < nz && pending[next_final] == 0 {
            let f = next_final;
            let ls = slots[f].as_mut().expect("a finished layer has sums");
            let pr: &Particles = p;
            let cs: &[u32] = cell_start;
            let sums: &[CellSum] = &ls.s;
            let rows: Vec<(usize, Vec<(usize, Vec<Acc>)>)> = (0..ny)
                .into_par_iter()
                .map(|j| {
                    let mut n = 0usize;
                    let mut mc = Vec::new();
                    for lc in j * nx..(j + 1) * nx {
                        let cell = &sums[lc];
                        if cell.key == EMPTY {
                            continue;
                        }
                        if cell.multi & MULTI != 0 {
                            let mut v = Vec::new();
                            gather_cell(g, pr, cs, [lc % nx, j, f], &mut v);
                            n += v.len();
                            mc.push((lc, v));
                        } else {
                            n += 1;
                        }
                    }
                    (n, mc)
                })
                .collect();
            let mut row_start = Vec::with_capacity(ny);
            for (n, _) in &rows {
                row_start.push(total);
                total += n;
            }
            {
                let ns = Ptr(new_start.as_mut_ptr());
                let lsp = LayerPtr { s: Ptr(ls.s.as_mut_ptr()), ms: Ptr(ls.ms.as_mut_ptr()), md: Ptr(ls.md.as_mut_ptr()) };
                let rs = &row_start;
                (0..ny).into_par_iter().for_each(|j| {
                    let mut t = rs[j];
                    let mut k = 0usize;
                    for lc in j * nx..(j + 1) * nx {
                        let c = f * layer + lc;
                        // SAFETY: row j's cells and ranges are written by this task only.
                        unsafe {
                            ns.set(c, t as u32);
                            let cell = &*lsp.s.at(lc);
                            if cell.key == EMPTY {
                                continue;
                            }
                            if cell.multi & MULTI != 0 {
                                t += rows[j].1[k].1.len();
                                k += 1;
                                continue;
                            }
                            // a deferred cell (its only piece the whole box of its only
                            // particle) keeps that particle bit for bit: in place when its
                            // index is unchanged, else copied (the sums would give back its
                            // values to round-off only, and whether the index changes
                            // depends on the store, not on the cell)
                            if cell.multi & DEFERRED != 0 && !(cs[c] as usize == t && cs[c + 1] as usize == t + 1) {
                                copy_deferred(pr, lsp, lc);
                            }
                            t += 1;
                        }
                    }
                });
            }
            ls.multi = rows.into_iter().flat_map(|(_, mc)| mc).collect();
            ready.push(f);
            next_final += 1;
        }
        // write back the finished layers whose output range holds no source still needed:
        // sources of layers ≥ next_final − 1 (scatter and gathers to come) and, on a periodic
        // z axis, layer 0 until the last layer is finished
        let done = next_final == nz;
        let needed_lo = if done { usize::MAX } else if next_final == 0 { 0 } else { cell_start[(next_final - 1) * layer] as usize };
        let wrap_hi = if !done && per[2] && nz >= 2 { cell_start[layer] as usize } else { 0 };
        let mut keep = Vec::new();
        for &f in &ready {
            let (a, b) = (new_start[f * layer] as usize, if f + 1 < next_final { new_start[(f + 1) * layer] as usize } else { total });
            let safe = a == b || (b <= needed_lo && a >= wrap_hi);
            if !safe {
                keep.push(f);
                continue;
            }
            if p.len() < b {
                resize_all(p, b);
            }
            let mut ls = slots[f].take().expect("a ready layer has sums");
            write_layer(g, p, &mut ls, f, &new_start);
            w.pool.push(ls);
        }
        ready = keep;
    }
    debug_assert!(ready.is_empty() && next_final == nz);
    new_start[nc] = total as u32;
    resize_all(p, total);
    w.new_start = std::mem::replace(cell_start, new_start);
    w.inside = inside;
    st.merges = n_in.saturating_sub(total);
    FastRemap::Done(st)
}

impl Particles {
    /// An empty store with the same optional blocks (strength, damage) as `self`.
    pub fn clone_shape(&self) -> Particles {
        Particles {
            strength: self.strength.as_ref().map(|_| super::StrengthFields::default()),
            damage: self.damage.as_ref().map(|_| super::DamageFields::default()),
            ..Default::default()
        }
    }
}

/// Drop the zero-mass particles of a cell-sorted store (order kept, so still sorted) and
/// rebuild `scratch.cell_start`.
fn compact_sorted(g: &Grid, p: &mut Particles, scratch: &mut RemapScratch) {
    scratch.perm.clear();
    scratch.perm.extend((0..p.len() as u32).filter(|&i| p.mass[i as usize] > 0.0));
    let perm = std::mem::take(&mut scratch.perm);
    apply_permutation(p, &perm, scratch);
    scratch.perm = perm;
    scratch.cell_start.iter_mut().for_each(|v| *v = 0);
    for i in 0..p.len() {
        scratch.cell_start[cell_index(g, p.x[0][i], p.x[1][i], p.x[2][i]) + 1] += 1;
    }
    for c in 0..g.cells() {
        scratch.cell_start[c + 1] += scratch.cell_start[c];
    }
}

/// Absorb free-surface slivers: a particle whose volume is below `fraction`·V_cell and which
/// is alone of its (body, material) in its cell is merged into the heaviest particle of the
/// same (body, material) in its parent's cell (one cell toward the face it touches along
/// each thin axis) whose volume is at least that threshold. Mass, momentum, total energy,
/// volume and the centre of mass are exact; the parent's box grows along the slivers' thin
/// axes (the cut is undone: the parent overhangs its cell by less than `fraction`·Δx, its
/// centre stays inside, and the next remap cuts and absorbs the sliver again).
///
/// Why: a body face on a cell face cuts, at every step of thermal expansion, slivers of
/// width ε·Δx (ε down to 1e-9, and ε² at edges, ε³ at corners) into the empty cells outside.
/// Alone there, a sliver is the only mass of its outer nodes, while the forces at those
/// nodes include the ∇S terms of larger neighbours: its acceleration grows like 1/ε and
/// slivers of tungsten were measured running away to 1e7 K within 1 µs (tungsten dump,
/// 1 mm cells).
///
/// Runs after the sort (uses and rebuilds `scratch.cell_start`); sequential, each parent
/// takes its slivers in one update, so the result depends neither on the thread count nor
/// on the order the slivers are found in. Returns the number absorbed.
pub fn absorb_slivers(g: &Grid, p: &mut Particles, scratch: &mut RemapScratch, fraction: f64) -> usize {
    if fraction <= 0.0 || p.is_empty() {
        return 0;
    }
    let thr = fraction * g.dx[0] * g.dx[1] * g.dx[2];
    let nc = g.cells();
    let cs = &scratch.cell_start;
    if cs.len() != nc + 1 {
        return 0;
    }
    // pass 1: each sliver's parent (parent, sliver), by fixed chunks of cells in parallel
    // and concatenated in cell order (read-only)
    use rayon::prelude::*;
    let chunk = 1usize << 14;
    let found: Vec<Vec<(u32, u32)>> = {
        let p: &Particles = p;
        (0..nc.div_ceil(chunk))
            .into_par_iter()
            .map(|ch| {
                let mut out: Vec<(u32, u32)> = Vec::new();
                for c in ch * chunk..((ch + 1) * chunk).min(nc) {
                    let (s, e) = (cs[c] as usize, cs[c + 1] as usize);
                    for i in s..e {
                        if p.mass[i] == 0.0 || p.volume(i) >= thr {
                            continue;
                        }
                        let lonely = (s..e).all(|q| q == i || p.mass[q] == 0.0 || p.body[q] != p.body[i] || p.material[q] != p.material[i]);
                        if !lonely {
                            continue;
                        }
                        // the parent's cell: one step toward the face the sliver touches along each
                        // thin axis (h < Δx/2), none along the others
                        let ijk = g.ijk(c);
                        let mut n = [0i64; 3];
                        for a in 0..3 {
                            n[a] = ijk[a] as i64;
                            if p.h[a][i] < 0.5 * g.dx[a] {
                                let lo = g.origin[a] + (ijk[a] + g.first[a]) as f64 * g.dx[a];
                                n[a] += if p.x[a][i] - lo < 0.5 * g.dx[a] { -1 } else { 1 };
                            }
                        }
                        if n.iter().zip(ijk.iter()).all(|(&x, &y)| x == y as i64) || (0..3).any(|a| n[a] < 0 || n[a] >= g.n[a] as i64) {
                            continue;
                        }
                        let cn = g.idx(n[0] as usize, n[1] as usize, n[2] as usize);
                        let mut best: Option<usize> = None;
                        for q in cs[cn] as usize..cs[cn + 1] as usize {
                            if p.mass[q] > 0.0 && p.body[q] == p.body[i] && p.material[q] == p.material[i] && p.volume(q) >= thr && best.is_none_or(|b| p.mass[q] > p.mass[b]) {
                                best = Some(q);
                            }
                        }
                        if let Some(j) = best {
                            out.push((j as u32, i as u32));
                        }
                    }
                }
                out
            })
            .collect()
    };
    let mut pairs: Vec<(u32, u32)> = found.concat();
    // pass 2: each parent takes all its slivers at once (sums in sliver order), so the
    // result does not depend on the order the slivers were found in: mass, momentum, total
    // energy and volume are summed, the centre is the centre of mass, mass-weighted means
    // for the other specific fields; the box grows along the slivers' thin axes (the cut is
    // undone) and is then scaled to the exact summed volume
    pairs.sort_unstable();
    let mut absorbed = 0;
    let mut k = 0;
    while k < pairs.len() {
        let j = pairs[k].0 as usize;
        let mut end = k;
        while end < pairs.len() && pairs[end].0 as usize == j {
            end += 1;
        }
        let mj = p.mass[j];
        let mut m = mj;
        let mut mx: [f64; 3] = std::array::from_fn(|a| mj * p.x[a][j]);
        let mut mu: [f64; 3] = std::array::from_fn(|a| mj * p.u[a][j]);
        let mut me = mj * p.e[j];
        let mut mt = mj * p.temperature[j];
        let hj: [f64; 3] = std::array::from_fn(|a| p.h[a][j]);
        let mut v = hj[0] * hj[1] * hj[2];
        let mut grow = [0.0; 3];
        for &(_, i) in &pairs[k..end] {
            let i = i as usize;
            let mi = p.mass[i];
            m += mi;
            for a in 0..3 {
                mx[a] += mi * p.x[a][i];
                mu[a] += mi * p.u[a][i];
            }
            me += mi * p.e[i];
            mt += mi * p.temperature[i];
            let vi = p.volume(i);
            v += vi;
            let thin: Vec<usize> = (0..3).filter(|&a| p.h[a][i] < 0.5 * g.dx[a]).collect();
            for &a in &thin {
                let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                grow[a] += vi / thin.len() as f64 / (hj[b] * hj[c]);
            }
        }
        // the parent must stay in its cell (the store stays sorted); else leave the group
        if cell_index(g, mx[0] / m, mx[1] / m, mx[2] / m) != cell_index(g, p.x[0][j], p.x[1][j], p.x[2][j]) {
            k = end;
            continue;
        }
        let mut h: [f64; 3] = std::array::from_fn(|a| hj[a] + grow[a]);
        let f = (v / (h[0] * h[1] * h[2])).cbrt();
        for a in 0..3 {
            h[a] *= f;
            p.h[a][j] = h[a];
            p.x[a][j] = mx[a] / m;
            p.u[a][j] = mu[a] / m;
        }
        if let Some(st) = p.strength.as_mut() {
            for q in 0..6 {
                let mut acc = mj * st.s[q][j];
                for &(_, i) in &pairs[k..end] {
                    acc += p.mass[i as usize] * st.s[q][i as usize];
                }
                st.s[q][j] = acc / m;
            }
            let mut acc = mj * st.eps_p[j];
            for &(_, i) in &pairs[k..end] {
                acc += p.mass[i as usize] * st.eps_p[i as usize];
            }
            st.eps_p[j] = acc / m;
        }
        if let Some(d) = p.damage.as_mut() {
            let mut acc = mj * d.vp[j];
            for &(_, i) in &pairs[k..end] {
                let i = i as usize;
                acc += p.mass[i] * d.vp[i];
                d.sigma_max[j] = d.sigma_max[j].max(d.sigma_max[i]);
                d.fractured[j] = d.fractured[j].max(d.fractured[i]);
            }
            d.vp[j] = acc / m;
        }
        p.e[j] = me / m;
        p.temperature[j] = mt / m;
        p.mass[j] = m;
        p.rho[j] = m / v;
        for &(_, i) in &pairs[k..end] {
            p.mass[i as usize] = 0.0;
        }
        absorbed += end - k;
        k = end;
    }
    if absorbed > 0 {
        compact_sorted(g, p, scratch);
    }
    absorbed
}
