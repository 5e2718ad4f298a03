//! The partitioned (parallel cyclic) tridiagonal sweep of FPIC3D §3 (METHOD.md §5) across
//! ranks: one line of `n` rows is split into contiguous blocks ([`super::share`]), rank r
//! holding its rows only. Every rank eliminates its block alone
//! ([`tridiag::segment_forward`]); the few numbers the interface system needs (its
//! interface row and the affine forms of its first and last interior rows: 11 doubles per
//! rank) are gathered in rank order; the interface system of order P − 1 is solved by
//! Gaussian elimination with partial pivoting ([`tridiag::interface_solve`]) — by every
//! rank on the same gathered data, which gives the same bits as one rank solving and
//! broadcasting, in one collective instead of two — and every rank back-substitutes
//! alone. The arithmetic is that of the serial [`tridiag::partitioned_solve`] with the
//! same blocks, so the two agree bit for bit.
//!
//! Row convention of `tridiag`: `a[i] x[i-1] + b[i] x[i] + c[i] x[i+1] = d[i]`.

use super::Comm;
use crate::thermal::tridiag::{self, SegmentSweep};

/// Doubles each rank contributes to the interface system.
const SUMMARY: usize = 11;

/// One rank's block after its forward elimination.
pub struct LocalSweep {
    seg: SegmentSweep,
    /// Row of the padded local arrays where the block starts (1 on ranks > 0: a dummy row
    /// in front lets `segment_forward` see the coupling to the previous interface).
    pad: usize,
    summary: [f64; SUMMARY],
}

/// Phase 1 on rank `r` of `p`: eliminate the local rows `a, b, c, d` (this rank's block).
pub fn local_forward(r: usize, p: usize, a: &[f64], b: &[f64], c: &[f64], d: &[f64]) -> Result<LocalSweep, String> {
    let m = b.len();
    if a.len() != m || c.len() != m || d.len() != m {
        return Err("distributed sweep: length mismatch".into());
    }
    if m == 0 {
        return Err(format!("distributed sweep: rank {r} holds no row (more ranks than rows)"));
    }
    let pad = usize::from(r > 0);
    let padded = |v: &[f64]| -> Vec<f64> {
        let mut w = vec![0.0; pad];
        w.extend_from_slice(v);
        w
    };
    let (pa, pb, pc, pd) = (padded(a), padded(b), padded(c), padded(d));
    let last = r + 1 == p;
    let (lo, hi) = (pad, pad + m - 1);
    let seg = tridiag::segment_forward(&pa, &pb, &pc, &pd, lo, hi, last)?;
    let ni = seg.u.len();
    let mut s = [0.0; SUMMARY];
    s[0] = ni as f64;
    s[1..5].copy_from_slice(&[pa[hi], pb[hi], pc[hi], pd[hi]]);
    if ni > 0 {
        s[5..8].copy_from_slice(&[seg.u[0], seg.v[0], seg.w[0]]);
        s[8..11].copy_from_slice(&[seg.u[ni - 1], seg.v[ni - 1], seg.w[ni - 1]]);
    }
    Ok(LocalSweep { seg, pad, summary: s })
}

impl LocalSweep {
    /// What this rank sends for the interface system.
    pub fn summary(&self) -> &[f64] {
        &self.summary
    }
}

/// Phase 2: the interface values X_0 … X_{P−2} from every rank's summary (in rank order).
/// Each block is stood in for by its first and last interior rows and its interface row
/// — the only rows the interface system reads.
pub fn interface_values(summaries: &[Vec<f64>]) -> Result<Vec<f64>, String> {
    let p = summaries.len();
    let (mut a, mut b, mut c, mut d) = (vec![], vec![], vec![], vec![]);
    let mut segs = Vec::with_capacity(p);
    for (r, s) in summaries.iter().enumerate() {
        if s.len() != SUMMARY {
            return Err(format!("distributed sweep: rank {r} sent {} values, expected {SUMMARY}", s.len()));
        }
        let ni = s[0] as usize;
        let has_interface = r + 1 < p;
        let lo = b.len();
        let (mut u, mut v, mut w) = (vec![], vec![], vec![]);
        let rows: &[usize] = match ni {
            0 => &[],
            1 => &[5],
            _ => &[5, 8],
        };
        for &k in rows {
            u.push(s[k]);
            v.push(s[k + 1]);
            w.push(s[k + 2]);
            a.push(0.0);
            b.push(1.0);
            c.push(0.0);
            d.push(0.0);
        }
        if has_interface {
            a.push(s[1]);
            b.push(s[2]);
            c.push(s[3]);
            d.push(s[4]);
        }
        let hi = b.len() - 1;
        segs.push(SegmentSweep { lo, hi, has_interface, u, v, w });
    }
    tridiag::interface_solve(&a, &b, &c, &d, &segs)
}

/// Phase 3 on rank `r`: this rank's rows of the solution.
pub fn local_back(ls: &LocalSweep, r: usize, xs: &[f64]) -> Vec<f64> {
    let m = ls.seg.hi + 1 - ls.pad;
    let mut x = vec![0.0; ls.pad + m];
    tridiag::segment_back(&ls.seg, r, xs, &mut x);
    x.split_off(ls.pad)
}

/// Solve one line distributed over `comm`: this rank holds rows `share(n, size, rank)`
/// of the line in `a, b, c, d` and gets the same rows of the solution.
pub fn solve(comm: &dyn Comm, a: &[f64], b: &[f64], c: &[f64], d: &[f64]) -> Result<Vec<f64>, String> {
    let (r, p) = (comm.rank(), comm.size());
    let local = local_forward(r, p, a, b, c, d);
    // every rank joins the gather even after a local failure, so none is left waiting
    let mine: Vec<f64> = match &local {
        Ok(ls) => ls.summary().to_vec(),
        Err(_) => vec![f64::NAN; 1],
    };
    let all = comm.all_gather_f64(&mine);
    let ls = local?;
    if let Some(bad) = all.iter().position(|s| s.len() != SUMMARY) {
        return Err(format!("distributed sweep: rank {bad} failed its forward elimination"));
    }
    let xs = interface_values(&all)?;
    Ok(local_back(&ls, r, &xs))
}

/// Doubles per line of a [`Batch`]'s summary: the interface row (a, b, c, d) and the affine
/// forms (u, v, w) of the first and last interior rows (the block's interior row count,
/// the same for every line, is sent once in front).
pub const LANE_SUMMARY: usize = 10;

/// The three phases of [`solve`] for `m` lines at once, every line split over the ranks in
/// the same blocks (rank r holds `n` consecutive rows of each). The lines are interleaved,
/// row q of line l at `q m + l`, so every recurrence runs over contiguous lanes; the
/// arithmetic of each line is that of [`local_forward`], [`interface_values`] and
/// [`local_back`] (tested bit for bit), so that the ranks exchange one summary of
/// 1 + 10 m doubles per rank for all the lines instead of one collective per line. Buffers
/// are kept between calls.
#[derive(Default)]
pub struct Batch {
    r: usize,
    p: usize,
    n: usize,
    m: usize,
    /// Interior rows (all rows on the last rank, all but the interface row elsewhere).
    ni: usize,
    cp: Vec<f64>,
    /// The affine forms x = u + v X_{r−1} + w X_r of the interior rows (v empty on rank 0,
    /// w on the last rank: zero there).
    u: Vec<f64>,
    v: Vec<f64>,
    w: Vec<f64>,
    /// The rows' coefficients of one position, filled by the caller.
    row: [Vec<f64>; 4],
    /// Per line: the interface row and the first and last affine forms.
    summary: Vec<f64>,
    /// X_{r−1} and X_r per line, after [`Batch::interface`].
    xl: Vec<f64>,
    xr: Vec<f64>,
    /// m zeros, and the pivots' inverses of one row.
    zero: Vec<f64>,
    inv: Vec<f64>,
    mtx: Vec<f64>,
    xs: Vec<f64>,
}

impl Batch {
    /// Phase 1 on rank `r` of `p`, which holds rows `0..n` of its block of each of `m`
    /// lines: `fill(q, a, b, c, d)` gives the `m` lines' coefficients of local row q.
    pub fn forward(&mut self, r: usize, p: usize, n: usize, m: usize, mut fill: impl FnMut(usize, &mut [f64], &mut [f64], &mut [f64], &mut [f64])) -> Result<(), String> {
        if n == 0 {
            return Err(format!("distributed sweep: rank {r} holds no row (more ranks than rows)"));
        }
        let last = r + 1 == p;
        let ni = if last { n } else { n - 1 };
        (self.r, self.p, self.n, self.m, self.ni) = (r, p, n, m, ni);
        let (has_v, has_w) = (r > 0, !last);
        for (on, v) in [(true, &mut self.cp), (true, &mut self.u), (has_v, &mut self.v), (has_w, &mut self.w)] {
            v.resize(if on { ni * m } else { 0 }, 0.0);
        }
        self.zero.resize(m, 0.0);
        for v in self.row.iter_mut() {
            v.resize(m, 0.0);
        }
        self.summary.resize(LANE_SUMMARY * m, 0.0);
        let mut ok = true;
        let [ra, rb, rc, rd] = &mut self.row;
        for q in 0..n {
            fill(q, &mut ra[..m], &mut rb[..m], &mut rc[..m], &mut rd[..m]);
            if q == ni {
                // the interface row (a non-last rank's last row)
                for l in 0..m {
                    self.summary[LANE_SUMMARY * l..LANE_SUMMARY * l + 4].copy_from_slice(&[ra[l], rb[l], rc[l], rd[l]]);
                }
                break;
            }
            // `tridiag::segment_forward` on the padded block (row q is its row q + pad),
            // its branches taken per row; v (the coupling to X_{r−1}) is 0 on rank 0 and
            // w (to X_r) on the last rank, so they are not carried there
            let (done, cur) = self.cp.split_at_mut(q * m);
            let cpc = &mut cur[..m];
            let (ud, uc) = self.u.split_at_mut(q * m);
            let uc = &mut uc[..m];
            let lastrow = q + 1 == ni;
            let zero = &self.zero[..m];
            let ci: &[f64] = if lastrow { zero } else { &rc[..m] };
            if q == 0 {
                for l in 0..m {
                    let den = rb[l];
                    ok &= (den != 0.0) & den.is_finite();
                    let inv = 1.0 / den;
                    cpc[l] = ci[l] * inv;
                    uc[l] = rd[l] * inv;
                }
                if has_v {
                    for l in 0..m {
                        self.v[l] = -ra[l] * (1.0 / rb[l]);
                    }
                }
                if has_w {
                    for l in 0..m {
                        self.w[l] = if lastrow { -rc[l] * (1.0 / rb[l]) } else { 0.0 * (1.0 / rb[l]) };
                    }
                }
            } else {
                let (cpp, pu) = (&done[(q - 1) * m..], &ud[(q - 1) * m..]);
                let mut inv = std::mem::take(&mut self.inv);
                inv.resize(m, 0.0);
                for l in 0..m {
                    let ai = ra[l];
                    let den = rb[l] - ai * cpp[l];
                    ok &= (den != 0.0) & den.is_finite();
                    let iv = 1.0 / den;
                    inv[l] = iv;
                    cpc[l] = ci[l] * iv;
                    uc[l] = (rd[l] - ai * pu[l]) * iv;
                }
                for (on, x) in [(has_v, &mut self.v), (has_w, &mut self.w)] {
                    if on {
                        let (xd, xc) = x.split_at_mut(q * m);
                        let (px, xc) = (&xd[(q - 1) * m..], &mut xc[..m]);
                        for l in 0..m {
                            xc[l] = (0.0 - ra[l] * px[l]) * inv[l];
                        }
                    }
                }
                if has_w && lastrow {
                    let (wd, wc) = self.w.split_at_mut(q * m);
                    let (pw, wc) = (&wd[(q - 1) * m..], &mut wc[..m]);
                    for l in 0..m {
                        wc[l] = (-rc[l] - ra[l] * pw[l]) * inv[l];
                    }
                }
                self.inv = inv;
            }
        }
        if !ok {
            return Err(format!("distributed sweep: zero or non-finite pivot on rank {r}"));
        }
        for q in (0..ni.saturating_sub(1)).rev() {
            let c = &self.cp[q * m..(q + 1) * m];
            for (on, x) in [(true, &mut self.u), (has_v, &mut self.v), (has_w, &mut self.w)] {
                if !on {
                    continue;
                }
                let (cur, next) = x[q * m..(q + 2) * m].split_at_mut(m);
                for l in 0..m {
                    cur[l] -= c[l] * next[l];
                }
            }
        }
        if ni > 0 {
            for l in 0..m {
                let s = &mut self.summary[LANE_SUMMARY * l..LANE_SUMMARY * (l + 1)];
                let (f, e) = (l, (ni - 1) * m + l);
                let (v, w) = (|i: usize| if has_v { self.v[i] } else { 0.0 }, |i: usize| if has_w { self.w[i] } else { 0.0 });
                s[4..10].copy_from_slice(&[self.u[f], v(f), w(f), self.u[e], v(e), w(e)]);
            }
        }
        Ok(())
    }

    /// Interior rows of this rank's block (every line's), sent in front of the summaries.
    pub fn interior_rows(&self) -> usize {
        self.ni
    }

    /// This rank's summaries, `LANE_SUMMARY` doubles per line.
    pub fn summary(&self) -> &[f64] {
        &self.summary[..LANE_SUMMARY * self.m]
    }

    /// Phase 2: the interface values of this rank's lines from every rank's interior row
    /// count and summaries (`ranks[s] = (ni_s, summaries of rank s)`, lines from `first`
    /// on), the interface system of [`interface_values`] assembled directly.
    pub fn interface(&mut self, ranks: &[(usize, &[f64])], first: usize) -> Result<(), String> {
        let (p, m) = (self.p, self.m);
        if ranks.len() != p {
            return Err(format!("distributed sweep: {} summaries for {p} ranks", ranks.len()));
        }
        self.xl.resize(m, 0.0);
        self.xr.resize(m, 0.0);
        let q = p - 1;
        if q == 0 {
            return Ok(());
        }
        self.mtx.resize(q * (q + 1), 0.0);
        self.xs.resize(q, 0.0);
        let at = |r: usize, col: usize| r * (q + 1) + col;
        for l in 0..m {
            let lane = |s: usize| -> Result<&[f64], String> {
                let (_, v) = ranks[s];
                v.get(LANE_SUMMARY * (first + l)..LANE_SUMMARY * (first + l + 1)).ok_or_else(|| format!("distributed sweep: rank {s}'s summary is short"))
            };
            let mtx = &mut self.mtx;
            mtx.fill(0.0);
            for s in 0..q {
                let (ni, sm) = (ranks[s].0, lane(s)?);
                let (a, b, c, d) = (sm[0], sm[1], sm[2], sm[3]);
                let mut rhs = d;
                mtx[at(s, s)] += b;
                // a x[i−1]: the last interior row of block s, or the previous interface
                if ni == 0 {
                    if s > 0 {
                        mtx[at(s, s - 1)] += a;
                    }
                } else {
                    let (u, v, w) = (sm[7], sm[8], sm[9]);
                    rhs -= a * u;
                    if s > 0 {
                        mtx[at(s, s - 1)] += a * v;
                    }
                    mtx[at(s, s)] += a * w;
                }
                // c x[i+1]: the first row of block s + 1 (its interface if it has no other)
                let (nn, sn) = (ranks[s + 1].0, lane(s + 1)?);
                let (u, v, w) = if s + 1 < q && nn == 0 { (0.0, 0.0, 1.0) } else { (sn[4], sn[5], sn[6]) };
                rhs -= c * u;
                mtx[at(s, s)] += c * v;
                if s + 1 < q {
                    mtx[at(s, s + 1)] += c * w;
                }
                mtx[at(s, q)] = rhs;
            }
            let xs = &mut self.xs;
            tridiag::dense_solve(mtx, q, xs).map_err(|e| format!("distributed sweep: {e}"))?;
            self.xl[l] = if self.r > 0 { xs[self.r - 1] } else { 0.0 };
            self.xr[l] = if self.r < q { xs[self.r] } else { 0.0 };
        }
        Ok(())
    }

    /// Phase 3: the solution of local row q of the `m` lines into `x` (`segment_back`).
    pub fn back(&self, q: usize, x: &mut [f64]) {
        let m = self.m;
        let x = &mut x[..m];
        if q == self.ni {
            x.copy_from_slice(&self.xr[..m]);
            return;
        }
        // u + v X_{r−1} + w X_r, the term of a coupling the rank does not have left out
        let u = &self.u[q * m..(q + 1) * m];
        x.copy_from_slice(u);
        if self.r > 0 {
            let (v, xl) = (&self.v[q * m..(q + 1) * m], &self.xl[..m]);
            for l in 0..m {
                x[l] += v[l] * xl[l];
            }
        }
        if self.r + 1 < self.p {
            let (w, xr) = (&self.w[q * m..(q + 1) * m], &self.xr[..m]);
            for l in 0..m {
                x[l] += w[l] * xr[l];
            }
        }
    }

    /// Rows of this rank's block.
    pub fn rows(&self) -> usize {
        self.n
    }
}

/// Solve `m` lines distributed over `comm` ([`Batch`]): one all-gather of 1 + 10 m
/// doubles per rank. Every rank joins the gather even after a local failure.
pub fn solve_batch(comm: &dyn Comm, b: &mut Batch, n: usize, m: usize, fill: impl FnMut(usize, &mut [f64], &mut [f64], &mut [f64], &mut [f64])) -> Result<(), String> {
    let (r, p) = (comm.rank(), comm.size());
    let fwd = b.forward(r, p, n, m, fill);
    if p == 1 {
        return fwd;
    }
    let mut mine = Vec::with_capacity(1 + LANE_SUMMARY * m);
    match &fwd {
        Ok(()) => {
            mine.push(b.interior_rows() as f64);
            mine.extend_from_slice(b.summary());
        }
        Err(_) => mine.push(f64::NAN),
    }
    let all = comm.all_gather_f64(&mine);
    fwd?;
    let mut ranks = Vec::with_capacity(p);
    for (s, v) in all.iter().enumerate() {
        match v.first() {
            Some(h) if h.is_finite() && v.len() == 1 + LANE_SUMMARY * m => ranks.push((*h as usize, &v[1..])),
            _ => return Err(format!("distributed sweep: rank {s} failed its forward elimination")),
        }
    }
    b.interface(&ranks, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parallel::share;

    fn system(n: usize, seed: u64) -> [Vec<f64>; 4] {
        let mut z = seed;
        let mut next = move || {
            z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (z >> 11) as f64 / (1u64 << 53) as f64
        };
        let a: Vec<f64> = (0..n).map(|_| -next()).collect();
        let c: Vec<f64> = (0..n).map(|_| -next()).collect();
        let b: Vec<f64> = (0..n).map(|i| a[i].abs() + c[i].abs() + 0.05 + next()).collect();
        let d: Vec<f64> = (0..n).map(|_| next() * 2.0 - 1.0).collect();
        [a, b, c, d]
    }

    /// The three phases run rank by rank in one process agree bit for bit with the serial
    /// partitioned sweep on the same blocks, and with the Thomas algorithm to round-off,
    /// for block sizes down to one row.
    #[test]
    fn ranks_in_a_loop_match_serial_partitioned_and_thomas() {
        for (n, p) in [(1, 1), (7, 7), (10, 3), (64, 4), (1001, 6), (5, 2)] {
            let [a, b, c, d] = system(n, n as u64 * 31 + p as u64);
            let locals: Vec<LocalSweep> = (0..p)
                .map(|r| {
                    let g = share(n, p, r);
                    local_forward(r, p, &a[g.clone()], &b[g.clone()], &c[g.clone()], &d[g]).unwrap()
                })
                .collect();
            let sums: Vec<Vec<f64>> = locals.iter().map(|l| l.summary().to_vec()).collect();
            let xs = interface_values(&sums).unwrap();
            let x: Vec<f64> = locals.iter().enumerate().flat_map(|(r, l)| local_back(l, r, &xs)).collect();
            let starts: Vec<usize> = (0..p).map(|r| share(n, p, r).start).collect();
            let mut xp = vec![0.0; n];
            tridiag::partitioned_solve(&a, &b, &c, &d, &starts, &mut xp).unwrap();
            assert_eq!(x, xp, "n {n} p {p}: distributed and serial partitioned differ");
            let (mut xt, mut scr) = (vec![0.0; n], vec![0.0; n]);
            tridiag::thomas(&a, &b, &c, &d, &mut xt, &mut scr).unwrap();
            let scale = xt.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = x.iter().zip(&xt).fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
            assert!(err <= 1e-13 * scale, "n {n} p {p}: error {err:e} against Thomas");
        }
    }

    /// The batched phases on interleaved lines give each line's per-line solution (the
    /// same arithmetic: equal values), blocks down to one row, one rank included.
    #[test]
    fn batch_matches_the_per_line_sweep() {
        for (n, p, m) in [(10, 3, 5), (7, 7, 3), (5, 2, 4), (64, 4, 9), (9, 1, 2), (6, 4, 1)] {
            let lines: Vec<[Vec<f64>; 4]> = (0..m).map(|l| system(n, (n * 131 + p * 7 + l) as u64)).collect();
            let mut batches: Vec<Batch> = (0..p).map(|_| Batch::default()).collect();
            for (r, b) in batches.iter_mut().enumerate() {
                let g = share(n, p, r);
                b.forward(r, p, g.len(), m, |q, a, bb, c, d| {
                    for l in 0..m {
                        let i = g.start + q;
                        (a[l], bb[l], c[l], d[l]) = (lines[l][0][i], lines[l][1][i], lines[l][2][i], lines[l][3][i]);
                    }
                })
                .unwrap();
            }
            let sums: Vec<(usize, Vec<f64>)> = batches.iter().map(|b| (b.interior_rows(), b.summary().to_vec())).collect();
            let ranks: Vec<(usize, &[f64])> = sums.iter().map(|(ni, v)| (*ni, v.as_slice())).collect();
            let mut x = vec![vec![0.0; n]; m];
            for (r, b) in batches.iter_mut().enumerate() {
                b.interface(&ranks, 0).unwrap();
                let g = share(n, p, r);
                let mut row = vec![0.0; m];
                for q in 0..g.len() {
                    b.back(q, &mut row);
                    for l in 0..m {
                        x[l][g.start + q] = row[l];
                    }
                }
            }
            for (l, [a, b, c, d]) in lines.iter().enumerate() {
                let starts: Vec<usize> = (0..p).map(|r| share(n, p, r).start).collect();
                let mut xp = vec![0.0; n];
                tridiag::partitioned_solve(a, b, c, d, &starts, &mut xp).unwrap();
                assert_eq!(x[l], xp, "n {n} p {p} line {l}");
            }
        }
        let mut b = Batch::default();
        assert!(b.forward(0, 1, 0, 3, |_, _, _, _, _| {}).is_err());
        assert!(b.forward(0, 1, 2, 1, |_, a, bb, c, d| (a[0], bb[0], c[0], d[0]) = (0.0, 0.0, 0.0, 1.0)).is_err(), "zero pivot");
    }

    #[test]
    fn serial_comm_solves_the_whole_line() {
        let [a, b, c, d] = system(50, 3);
        let x = solve(&crate::parallel::Serial, &a, &b, &c, &d).unwrap();
        let (mut xt, mut scr) = (vec![0.0; 50], vec![0.0; 50]);
        tridiag::thomas(&a, &b, &c, &d, &mut xt, &mut scr).unwrap();
        for (u, v) in x.iter().zip(&xt) {
            assert!((u - v).abs() <= 1e-14 * v.abs().max(1.0));
        }
        assert!(local_forward(1, 2, &[], &[], &[], &[]).is_err());
    }
}
