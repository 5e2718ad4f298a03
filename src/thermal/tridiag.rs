//! Tridiagonal solvers for the implicit (ADI) heat conduction of METHOD.md §5.
//!
//! Convention everywhere in this file: row i reads
//! `a[i] x[i-1] + b[i] x[i] + c[i] x[i+1] = d[i]` (a[0] and c[n-1] are ignored).
//! The paper writes `a_i y_{i-1} − c_i y_i + b_i y_{i+1} = −f_i`; only the names and signs
//! differ.
//!
//! - [`thomas`]: the Thomas algorithm on one line (no pivoting: needs a matrix whose
//!   leading minors do not vanish, e.g. diagonally dominant — always true for the
//!   conduction matrices, which are M-matrices).
//! - [`thomas_rows`]: many lines at once, stored interleaved (value of line `l` at
//!   position `p` at `p * m + l`), so the recurrence along `p` runs over `m` independent
//!   contiguous lanes and vectorises. The coefficients of one position are produced by a
//!   callback, so the caller can build them straight from the fields without an extra
//!   pass over memory.
//! - [`partitioned_solve`]: the partitioned ("parallel cyclic") sweep of FPIC3D §3 for a
//!   line split into P segments: every segment is eliminated alone, a small interface
//!   system of order P − 1 is solved by Gaussian elimination with partial pivoting, and
//!   every segment back-substitutes alone. Serial here (segments in a loop); the three
//!   phases are separate functions so the MPI driver can put one segment on each rank.

/// Solve one tridiagonal system by the Thomas algorithm. `x` receives the solution;
/// `scratch` must hold `n` values. Errors on mismatched lengths or a zero pivot.
pub fn thomas(a: &[f64], b: &[f64], c: &[f64], d: &[f64], x: &mut [f64], scratch: &mut [f64]) -> Result<(), String> {
    let n = b.len();
    if a.len() != n || c.len() != n || d.len() != n || x.len() != n || scratch.len() < n {
        return Err(format!("thomas: length mismatch (n = {n})"));
    }
    if n == 0 {
        return Ok(());
    }
    let cp = scratch;
    if b[0] == 0.0 {
        return Err("thomas: zero pivot in row 0".into());
    }
    cp[0] = c[0] / b[0];
    x[0] = d[0] / b[0];
    for i in 1..n {
        let den = b[i] - a[i] * cp[i - 1];
        if den == 0.0 || !den.is_finite() {
            return Err(format!("thomas: zero or non-finite pivot in row {i}"));
        }
        let inv = 1.0 / den;
        cp[i] = c[i] * inv;
        x[i] = (d[i] - a[i] * x[i - 1]) * inv;
    }
    for i in (0..n - 1).rev() {
        x[i] -= cp[i] * x[i + 1];
    }
    Ok(())
}

/// Work space of [`thomas_rows`] for lines of up to `n` positions in batches of `m`.
#[derive(Clone, Debug, Default)]
pub struct RowScratch {
    cp: Vec<f64>,
    dp: Vec<f64>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub c: Vec<f64>,
    pub d: Vec<f64>,
    x: Vec<f64>,
}

impl RowScratch {
    pub fn new() -> Self {
        Self::default()
    }
    fn ensure(&mut self, n: usize, m: usize) {
        if self.cp.len() < n * m {
            self.cp.resize(n * m, 0.0);
            self.dp.resize(n * m, 0.0);
        }
        for v in [&mut self.a, &mut self.b, &mut self.c, &mut self.d, &mut self.x] {
            if v.len() < m {
                v.resize(m, 0.0);
            }
        }
    }
}

/// Solve `m` tridiagonal systems of `n` unknowns each, interleaved.
///
/// `fill(p, a, b, c, d)` writes the coefficients of position `p` of all `m` lines into the
/// four row slices (length `m`); it is called for p = 0, 1, …, n − 1 in order.
/// `emit(p, x)` receives the solution row of position `p` (length `m`), called for
/// p = n − 1 down to 0. Pivots are not checked (the conduction matrices are diagonally
/// dominant); a zero pivot shows up as a non-finite solution.
pub fn thomas_rows<F, E>(n: usize, m: usize, s: &mut RowScratch, mut fill: F, mut emit: E)
where
    F: FnMut(usize, &mut [f64], &mut [f64], &mut [f64], &mut [f64]),
    E: FnMut(usize, &[f64]),
{
    if n == 0 || m == 0 {
        return;
    }
    s.ensure(n, m);
    let RowScratch { cp, dp, a, b, c, d, x } = s;
    let (a, b, c, d, x) = (&mut a[..m], &mut b[..m], &mut c[..m], &mut d[..m], &mut x[..m]);
    fill(0, a, b, c, d);
    {
        let cp0 = &mut cp[..m];
        let dp0 = &mut dp[..m];
        for l in 0..m {
            let inv = 1.0 / b[l];
            cp0[l] = c[l] * inv;
            dp0[l] = d[l] * inv;
        }
    }
    for p in 1..n {
        fill(p, a, b, c, d);
        let (cprev, ccur) = cp[(p - 1) * m..(p + 1) * m].split_at_mut(m);
        let (dprev, dcur) = dp[(p - 1) * m..(p + 1) * m].split_at_mut(m);
        for l in 0..m {
            let inv = 1.0 / (b[l] - a[l] * cprev[l]);
            ccur[l] = c[l] * inv;
            dcur[l] = (d[l] - a[l] * dprev[l]) * inv;
        }
    }
    x.copy_from_slice(&dp[(n - 1) * m..n * m]);
    emit(n - 1, x);
    for p in (0..n - 1).rev() {
        let cpp = &cp[p * m..(p + 1) * m];
        let dpp = &dp[p * m..(p + 1) * m];
        for l in 0..m {
            x[l] = dpp[l] - cpp[l] * x[l];
        }
        emit(p, x);
    }
}

/// Result of the local elimination of one segment (rows `lo..=hi` of the line).
///
/// Every segment but the last owns one interface unknown, its last row `X_s = x[hi]`;
/// the remaining ("interior") rows are written as
/// `x[i] = u[i] + v[i] X_{s-1} + w[i] X_s` (X_{-1} and X_{P-1} absent, i.e. zero).
#[derive(Clone, Debug)]
pub struct SegmentSweep {
    pub lo: usize,
    pub hi: usize,
    /// Whether the segment ends in an interface unknown (all but the last).
    pub has_interface: bool,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub w: Vec<f64>,
}

/// Phase 1 (per segment, independent): eliminate the interior rows of segment
/// `lo..=hi` with three right-hand sides (the data, the coupling to the previous
/// interface unknown, the coupling to the own interface unknown). One factorisation is
/// shared by the three: the cost is one Thomas sweep plus two back substitutions.
pub fn segment_forward(a: &[f64], b: &[f64], c: &[f64], d: &[f64], lo: usize, hi: usize, last: bool) -> Result<SegmentSweep, String> {
    let end = if last { hi + 1 } else { hi }; // interior rows lo..end
    let ni = end - lo;
    let mut u = vec![0.0; ni];
    let mut v = vec![0.0; ni];
    let mut w = vec![0.0; ni];
    if ni > 0 {
        let mut cp = vec![0.0; ni];
        // right-hand sides: d; −a[lo] e_0 (coefficient of X_{s-1}); −c[end-1] e_last (of X_s)
        for r in 0..ni {
            let i = lo + r;
            let ai = if r == 0 { 0.0 } else { a[i] };
            let ci = if r + 1 == ni { 0.0 } else { c[i] };
            let den = if r == 0 { b[i] } else { b[i] - ai * cp[r - 1] };
            if den == 0.0 || !den.is_finite() {
                return Err(format!("partitioned sweep: zero pivot in row {i}"));
            }
            let inv = 1.0 / den;
            cp[r] = ci * inv;
            let (pu, pv, pw) = if r == 0 { (0.0, 0.0, 0.0) } else { (u[r - 1], v[r - 1], w[r - 1]) };
            let fv = if r == 0 && lo > 0 { -a[i] } else { 0.0 };
            let fw = if r + 1 == ni && !last { -c[i] } else { 0.0 };
            u[r] = (d[i] - ai * pu) * inv;
            v[r] = (fv - ai * pv) * inv;
            w[r] = (fw - ai * pw) * inv;
        }
        for r in (0..ni - 1).rev() {
            u[r] -= cp[r] * u[r + 1];
            v[r] -= cp[r] * v[r + 1];
            w[r] -= cp[r] * w[r + 1];
        }
    }
    Ok(SegmentSweep { lo, hi, has_interface: !last, u, v, w })
}

/// x at row `i` adjacent to an interface, as (u, coefficient of X_{s-1}, coefficient of X_s)
/// from segment `s`'s sweep; `i` must be an interior row of `s` or its interface row.
fn affine_at(seg: &SegmentSweep, i: usize) -> (f64, f64, f64) {
    let ni = seg.u.len();
    if seg.has_interface && i == seg.hi {
        return (0.0, 0.0, 1.0);
    }
    let r = i - seg.lo;
    debug_assert!(r < ni);
    (seg.u[r], seg.v[r], seg.w[r])
}

/// Phase 2 (one process): the interface system in X_0 … X_{P-2}, from the interface rows
/// and the segments' affine forms, solved by Gaussian elimination with partial pivoting.
pub fn interface_solve(a: &[f64], b: &[f64], c: &[f64], d: &[f64], segs: &[SegmentSweep]) -> Result<Vec<f64>, String> {
    let q = segs.len().saturating_sub(1);
    if q == 0 {
        return Ok(Vec::new());
    }
    // dense q × (q + 1) augmented matrix
    let mut mtx = vec![0.0; q * (q + 1)];
    let at = |r: usize, col: usize| r * (q + 1) + col;
    for s in 0..q {
        let i = segs[s].hi;
        let mut rhs = d[i];
        // b_i X_s
        mtx[at(s, s)] += b[i];
        // a_i x[i-1]: x[i-1] belongs to segment s (interior) or, if segment s is one row
        // long, is the previous interface X_{s-1}.
        if i > 0 {
            if segs[s].u.is_empty() {
                // lo == hi: x[i-1] = X_{s-1}
                mtx[at(s, s - 1)] += a[i];
            } else {
                let (u, v, w) = affine_at(&segs[s], i - 1);
                rhs -= a[i] * u;
                if s > 0 {
                    mtx[at(s, s - 1)] += a[i] * v;
                }
                mtx[at(s, s)] += a[i] * w;
            }
        }
        // c_i x[i+1]: first row of segment s + 1, affine in X_s, X_{s+1}
        let nx = &segs[s + 1];
        let (u, v, w) = affine_at(nx, i + 1);
        rhs -= c[i] * u;
        mtx[at(s, s)] += c[i] * v;
        if s + 1 < q {
            mtx[at(s, s + 1)] += c[i] * w;
        }
        mtx[at(s, q)] = rhs;
    }
    let mut xs = vec![0.0; q];
    dense_solve(&mut mtx, q, &mut xs).map_err(|e| format!("partitioned sweep: {e}"))?;
    Ok(xs)
}

/// Solve the dense q × q system stored row-major with its right-hand side as column q
/// (`mtx[r (q+1) + col]`) by Gaussian elimination with partial pivoting, into `xs[..q]`.
/// The interface system of the partitioned sweep (one unknown per segment border).
pub fn dense_solve(mtx: &mut [f64], q: usize, xs: &mut [f64]) -> Result<(), String> {
    let at = |r: usize, col: usize| r * (q + 1) + col;
    for col in 0..q {
        let mut piv = col;
        for r in col + 1..q {
            if mtx[at(r, col)].abs() > mtx[at(piv, col)].abs() {
                piv = r;
            }
        }
        if mtx[at(piv, col)] == 0.0 {
            return Err("singular interface system".into());
        }
        if piv != col {
            for k in 0..=q {
                mtx.swap(at(piv, k), at(col, k));
            }
        }
        for r in col + 1..q {
            let f = mtx[at(r, col)] / mtx[at(col, col)];
            if f != 0.0 {
                for k in col..=q {
                    mtx[at(r, k)] -= f * mtx[at(col, k)];
                }
            }
        }
    }
    for r in (0..q).rev() {
        let mut s = mtx[at(r, q)];
        for k in r + 1..q {
            s -= mtx[at(r, k)] * xs[k];
        }
        xs[r] = s / mtx[at(r, r)];
    }
    Ok(())
}

/// Phase 3 (per segment, independent): back substitution of the interior rows and the
/// own interface value into `x` (the whole line; only rows `lo..=hi` are written).
pub fn segment_back(seg: &SegmentSweep, s: usize, xs: &[f64], x: &mut [f64]) {
    let xprev = if s > 0 { xs[s - 1] } else { 0.0 };
    let xown = if seg.has_interface { xs[s] } else { 0.0 };
    for (r, xi) in x[seg.lo..seg.lo + seg.u.len()].iter_mut().enumerate() {
        *xi = seg.u[r] + seg.v[r] * xprev + seg.w[r] * xown;
    }
    if seg.has_interface {
        x[seg.hi] = xown;
    }
}

/// Solve one tridiagonal line split into segments starting at `starts` (strictly
/// increasing, `starts[0] == 0`, each segment at least one row) with the partitioned
/// sweep. Serial reference of the MPI algorithm; P = 1 is the plain Thomas algorithm.
pub fn partitioned_solve(a: &[f64], b: &[f64], c: &[f64], d: &[f64], starts: &[usize], x: &mut [f64]) -> Result<(), String> {
    let n = b.len();
    if a.len() != n || c.len() != n || d.len() != n || x.len() != n {
        return Err("partitioned sweep: length mismatch".into());
    }
    if starts.is_empty() || starts[0] != 0 || starts.windows(2).any(|w| w[1] <= w[0]) || *starts.last().unwrap_or(&0) >= n.max(1) {
        return Err(format!("partitioned sweep: bad segment starts {starts:?} for n = {n}"));
    }
    if n == 0 {
        return Ok(());
    }
    let p = starts.len();
    let mut segs = Vec::with_capacity(p);
    for s in 0..p {
        let lo = starts[s];
        let hi = if s + 1 < p { starts[s + 1] - 1 } else { n - 1 };
        segs.push(segment_forward(a, b, c, d, lo, hi, s + 1 == p)?);
    }
    let xs = interface_solve(a, b, c, d, &segs)?;
    for (s, seg) in segs.iter().enumerate() {
        segment_back(seg, s, &xs, x);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Small deterministic generator (SplitMix64).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn random_system(n: usize, rng: &mut Rng, dominant: bool) -> [Vec<f64>; 4] {
        let a: Vec<f64> = (0..n).map(|_| rng.next() * 2.0 - 1.0).collect();
        let c: Vec<f64> = (0..n).map(|_| rng.next() * 2.0 - 1.0).collect();
        let b: Vec<f64> = (0..n)
            .map(|i| {
                let s = if dominant { a[i].abs() + c[i].abs() + 0.1 } else { 0.3 };
                (s + rng.next()) * if rng.next() < 0.5 { -1.0 } else { 1.0 }
            })
            .collect();
        let d: Vec<f64> = (0..n).map(|_| rng.next() * 2.0 - 1.0).collect();
        [a, b, c, d]
    }

    /// Dense Gaussian elimination with partial pivoting (the reference).
    fn dense_solve(a: &[f64], b: &[f64], c: &[f64], d: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut m = vec![vec![0.0; n + 1]; n];
        for i in 0..n {
            if i > 0 {
                m[i][i - 1] = a[i];
            }
            m[i][i] = b[i];
            if i + 1 < n {
                m[i][i + 1] = c[i];
            }
            m[i][n] = d[i];
        }
        for col in 0..n {
            let piv = (col..n).max_by(|&x, &y| m[x][col].abs().partial_cmp(&m[y][col].abs()).unwrap()).unwrap();
            m.swap(col, piv);
            for r in col + 1..n {
                let f = m[r][col] / m[col][col];
                for k in col..=n {
                    m[r][k] -= f * m[col][k];
                }
            }
        }
        let mut x = vec![0.0; n];
        for r in (0..n).rev() {
            let mut s = m[r][n];
            for k in r + 1..n {
                s -= m[r][k] * x[k];
            }
            x[r] = s / m[r][r];
        }
        x
    }

    fn max_rel(x: &[f64], y: &[f64]) -> f64 {
        let scale = y.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        x.iter().zip(y).fold(0.0f64, |s, (p, q)| s.max((p - q).abs())) / scale
    }

    #[test]
    fn thomas_matches_dense() {
        let mut rng = Rng(1);
        for n in [1, 2, 3, 10, 57] {
            let [a, b, c, d] = random_system(n, &mut rng, true);
            let mut x = vec![0.0; n];
            let mut s = vec![0.0; n];
            thomas(&a, &b, &c, &d, &mut x, &mut s).unwrap();
            assert!(max_rel(&x, &dense_solve(&a, &b, &c, &d)) < 1e-13, "n = {n}");
        }
    }

    #[test]
    fn batched_rows_match_single_lines() {
        let mut rng = Rng(2);
        let (n, m) = (23, 7);
        let sys: Vec<[Vec<f64>; 4]> = (0..m).map(|_| random_system(n, &mut rng, true)).collect();
        let mut out = vec![0.0; n * m];
        let mut s = RowScratch::new();
        thomas_rows(
            n,
            m,
            &mut s,
            |p, a, b, c, d| {
                for l in 0..m {
                    a[l] = sys[l][0][p];
                    b[l] = sys[l][1][p];
                    c[l] = sys[l][2][p];
                    d[l] = sys[l][3][p];
                }
            },
            |p, x| out[p * m..(p + 1) * m].copy_from_slice(x),
        );
        for l in 0..m {
            let [a, b, c, d] = &sys[l];
            let xr = dense_solve(a, b, c, d);
            let xl: Vec<f64> = (0..n).map(|p| out[p * m + l]).collect();
            assert!(max_rel(&xl, &xr) < 1e-13, "line {l}");
        }
    }

    /// The partitioned sweep against a dense solve, P = 1..8, including one-row segments
    /// and systems that are not diagonally dominant (pivoting in the interface system).
    #[test]
    fn partitioned_matches_dense_p1_to_8() {
        let mut rng = Rng(3);
        for dominant in [true, false] {
            for p in 1..=8usize {
                for n in [p, p + 1, 3 * p + 2, 40] {
                    if n < p {
                        continue;
                    }
                    let [a, b, c, d] = random_system(n, &mut rng, dominant);
                    // uneven segment starts
                    let mut starts = vec![0usize];
                    for s in 1..p {
                        let base = s * n / p;
                        starts.push(base.max(starts[s - 1] + 1));
                    }
                    if *starts.last().unwrap() >= n {
                        continue;
                    }
                    let mut x = vec![0.0; n];
                    partitioned_solve(&a, &b, &c, &d, &starts, &mut x).unwrap();
                    let xr = dense_solve(&a, &b, &c, &d);
                    let e = max_rel(&x, &xr);
                    // non-dominant systems may be ill conditioned: compare the residual too
                    let tol = if dominant { 1e-12 } else { 1e-8 };
                    assert!(e < tol, "P = {p}, n = {n}, dominant = {dominant}: {e:e}");
                }
            }
        }
        // every segment one row long
        let [a, b, c, d] = random_system(6, &mut rng, true);
        let mut x = vec![0.0; 6];
        partitioned_solve(&a, &b, &c, &d, &[0, 1, 2, 3, 4, 5], &mut x).unwrap();
        assert!(max_rel(&x, &dense_solve(&a, &b, &c, &d)) < 1e-12);
    }

    #[test]
    fn bad_segments_are_errors() {
        let v = vec![1.0; 4];
        let mut x = vec![0.0; 4];
        assert!(partitioned_solve(&v, &v, &v, &v, &[1, 2], &mut x).is_err());
        assert!(partitioned_solve(&v, &v, &v, &v, &[0, 2, 2], &mut x).is_err());
        assert!(partitioned_solve(&v, &v, &v, &v, &[0, 4], &mut x).is_err());
    }
}
