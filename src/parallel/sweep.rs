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
