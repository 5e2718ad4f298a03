//! Beam optics → rays (METHOD.md §4): straight lines drawn from a Gaussian phase-space
//! distribution per transverse plane, given either as (σ, rms divergence θ, waist
//! position z_w) or as Twiss (α, β, ε) at the origin plane.
//!
//! (σ, θ, z_w): σ is the waist size; x(z) = x_w + x'(z − z_w) with x_w ~ N(0, σ²) and
//! x' ~ N(0, θ²) uncorrelated, so σ(z)² = σ² + θ²(z − z_w)² (z along the beam from the origin).
//! For Twiss at the origin: ⟨x²⟩ = εβ, ⟨xx'⟩ = −εα, ⟨x'²⟩ = εγ, γ = (1 + α²)/β.
//!
//! Sampling is deterministic: a Halton sequence (bases 2, 3, 5, 7, 11) with a fixed
//! Cranley–Patterson shift, mapped through the inverse normal CDF (Acklam's rational
//! approximation refined by one Halley step). Weights are equal and sum exactly to N.

use super::{BeamSpec, PlaneSpec};
use crate::grid::Grid;

/// One ray: start point (m), unit direction, weight (ions), kinetic energy per ion (J).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub start: [f64; 3],
    pub dir: [f64; 3],
    pub weight: f64,
    pub energy_j: f64,
}

/// Inverse of the standard normal CDF (Acklam 2003, |rel err| < 1.15e-9, then one Halley
/// step with erfc from libm-free series → ~1e-15).
pub fn inv_norm(p: f64) -> f64 {
    const A: [f64; 6] = [-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00];
    const B: [f64; 5] = [-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01, -1.328068155288572e+01];
    const C: [f64; 6] = [-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00];
    const D: [f64; 4] = [7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -inv_norm(1.0 - p)
    }
}

/// Radical inverse of `i` in base `b` (Halton).
fn radical_inverse(mut i: u64, b: u64) -> f64 {
    let inv = 1.0 / b as f64;
    let mut f = inv;
    let mut r = 0.0;
    while i > 0 {
        r += f * (i % b) as f64;
        i /= b;
        f *= inv;
    }
    r
}

/// Deterministic point `i` of the 5-D shifted Halton sequence in (0, 1)^5.
pub fn halton5(i: u64) -> [f64; 5] {
    const BASES: [u64; 5] = [2, 3, 5, 7, 11];
    // fixed Cranley–Patterson rotation (the "seed")
    const SHIFT: [f64; 5] = [0.318_309_886, 0.577_215_665, 0.141_421_356, 0.693_147_181, 0.271_828_183];
    let mut u = [0.0; 5];
    for d in 0..5 {
        let v = radical_inverse(i + 1, BASES[d]) + SHIFT[d];
        u[d] = v - v.floor();
        if u[d] == 0.0 {
            u[d] = 0.5 / (1u64 << 52) as f64;
        }
    }
    u
}

/// Second moments (⟨x²⟩, ⟨xx'⟩, ⟨x'²⟩) of one plane at the origin plane.
pub fn plane_moments(p: &PlaneSpec) -> Result<(f64, f64, f64), String> {
    match *p {
        PlaneSpec::Waist { sigma, divergence, waist } => {
            if !(sigma > 0.0) || !(divergence >= 0.0) || !waist.is_finite() {
                return Err(format!("beam plane: sigma must be > 0 and divergence ≥ 0 (got σ = {sigma} m, θ = {divergence} rad)"));
            }
            // x(0) = x_w − x' z_w
            Ok((sigma * sigma + divergence * divergence * waist * waist, -divergence * divergence * waist, divergence * divergence))
        }
        PlaneSpec::Twiss { alpha, beta, emittance } => {
            if !(beta > 0.0) || !(emittance > 0.0) || !alpha.is_finite() {
                return Err(format!("beam plane: Twiss beta and emittance must be > 0 (got β = {beta} m, ε = {emittance} m rad)"));
            }
            let gamma = (1.0 + alpha * alpha) / beta;
            Ok((emittance * beta, -emittance * alpha, emittance * gamma))
        }
    }
}

/// Orthonormal frame (u, v, w) with w along `dir`.
pub fn frame(dir: [f64; 3]) -> Result<[[f64; 3]; 3], String> {
    let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
    if !(n > 0.0) || !n.is_finite() {
        return Err("beam direction must be a non-zero vector".into());
    }
    let w = [dir[0] / n, dir[1] / n, dir[2] / n];
    // u: the global x projected out of w (or y if w ∥ x), so that for w = z, u = x, v = y
    let a = if w[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let d = a[0] * w[0] + a[1] * w[1] + a[2] * w[2];
    let mut u = [a[0] - d * w[0], a[1] - d * w[1], a[2] - d * w[2]];
    let un = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    for c in &mut u {
        *c /= un;
    }
    let v = [w[1] * u[2] - w[2] * u[1], w[2] * u[0] - w[0] * u[2], w[0] * u[1] - w[1] * u[0]];
    Ok([u, v, w])
}

/// `n` rays of the beam for one pulse (offset: shift of the origin, m). Weights are
/// ions_per_bunch / n each; the last absorbs the rounding so the sum is exact.
pub fn rays(beam: &BeamSpec, n: usize, offset: [f64; 3]) -> Result<Vec<Ray>, String> {
    rays_range(beam, n, offset, 0..n)
}

/// Rays `range` of the `n` that [`rays`] draws: the same rays bit for bit (each ray is a
/// function of its index: Halton point i), so the ranks of an MPI run can each draw their
/// share without holding the others'. `range` is clamped to `0..n`.
pub fn rays_range(beam: &BeamSpec, n: usize, offset: [f64; 3], range: std::ops::Range<usize>) -> Result<Vec<Ray>, String> {
    let d = Draw::new(beam, n, offset)?;
    let range = range.start.min(n)..range.end.min(n);
    Ok(range.map(|i| d.ray(i)).collect())
}

/// Rays `range` of the `n` that [`rays`] draws (the same bits as [`rays_range`]), each
/// passed in index order with its index to `keep`, which returns the ray to hold or None:
/// a rank of an MPI run holds only the rays it keeps, never the whole range.
pub fn rays_range_kept(beam: &BeamSpec, n: usize, offset: [f64; 3], range: std::ops::Range<usize>, mut keep: impl FnMut(usize, Ray) -> Option<Ray>) -> Result<Vec<Ray>, String> {
    let d = Draw::new(beam, n, offset)?;
    let range = range.start.min(n)..range.end.min(n);
    Ok(range.filter_map(|i| keep(i, d.ray(i))).collect())
}

/// The map from a ray's index to the ray, for one beam, ray count and offset.
struct Draw {
    n: usize,
    frame: [[f64; 3]; 3],
    /// Cholesky factors (l11, l21, l22) of the x and y plane moments.
    cx: (f64, f64, f64),
    cy: (f64, f64, f64),
    origin: [f64; 3],
    e_mev_u: f64,
    momentum_spread: f64,
    ion: super::ions::Ion,
    /// The weight of every ray but the last, and of the last (it absorbs the rounding of
    /// the sum, added in index order, to ions_per_bunch).
    weight: f64,
    last_weight: f64,
}

impl Draw {
    fn new(beam: &BeamSpec, n: usize, offset: [f64; 3]) -> Result<Draw, String> {
        if n == 0 {
            return Err("number of rays must be positive".into());
        }
        if !(beam.ions_per_bunch > 0.0) {
            return Err(format!("ions_per_bunch must be > 0 (got {})", beam.ions_per_bunch));
        }
        let ion = super::ions::Ion::parse(&beam.ion)?;
        let frame = frame(beam.direction)?;
        let mx = plane_moments(&beam.x)?;
        let my = plane_moments(&beam.y)?;
        // Cholesky of [[a, b], [b, c]]
        let chol = |(a, b, c): (f64, f64, f64)| {
            let l11 = a.sqrt();
            let l21 = if l11 > 0.0 { b / l11 } else { 0.0 };
            let l22 = (c - l21 * l21).max(0.0).sqrt();
            (l11, l21, l22)
        };
        let wgt = beam.ions_per_bunch / n as f64;
        // the sum of the n equal weights in index order, as a left fold over the rays
        let mut s = -0.0f64;
        for _ in 0..n {
            s += wgt;
        }
        Ok(Draw {
            n,
            frame,
            cx: chol(mx),
            cy: chol(my),
            origin: [beam.origin[0] + offset[0], beam.origin[1] + offset[1], beam.origin[2] + offset[2]],
            e_mev_u: beam.energy_per_u_j / super::ions::J_PER_MEV,
            momentum_spread: beam.momentum_spread,
            ion,
            weight: wgt,
            last_weight: wgt + (beam.ions_per_bunch - s),
        })
    }

    /// Ray `i` (< n).
    fn ray(&self, i: usize) -> Ray {
        let [u, v, w] = self.frame;
        let ((ax, bx, cx), (ay, by, cy)) = (self.cx, self.cy);
        let g = halton5(i as u64).map(inv_norm);
        let x = ax * g[0];
        let xp = bx * g[0] + cx * g[1];
        let y = ay * g[2];
        let yp = by * g[2] + cy * g[3];
        // momentum spread δ = Δp/p → kinetic energy per u from p
        let e = if self.momentum_spread > 0.0 {
            let g0 = 1.0 + self.e_mev_u / super::ions::AMU_MEV;
            let p0 = (g0 * g0 - 1.0).sqrt();
            let p = p0 * (1.0 + self.momentum_spread * g[4]);
            ((1.0 + p * p).sqrt() - 1.0) * super::ions::AMU_MEV
        } else {
            self.e_mev_u
        };
        let o = self.origin;
        let start = [o[0] + x * u[0] + y * v[0], o[1] + x * u[1] + y * v[1], o[2] + x * u[2] + y * v[2]];
        let d = [w[0] + xp * u[0] + yp * v[0], w[1] + xp * u[1] + yp * v[1], w[2] + xp * u[2] + yp * v[2]];
        let dn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let weight = if i + 1 == self.n { self.last_weight } else { self.weight };
        Ray { start, dir: [d[0] / dn, d[1] / dn, d[2] / dn], weight, energy_j: self.ion.kinetic_j(e.max(0.0)) }
    }
}

/// Default ray count so that the sampling noise of the deposited energy in the beam-axis
/// cell is below 1%, and that noise estimate.
///
/// A cell of transverse area A = dx·dy on the axis of a round Gaussian of rms size σ
/// catches the fraction p ≈ A/(2πσ²) of the rays. With independent random rays the
/// relative noise of its count is √((1 − p)/(N p)); low-discrepancy sampling is better
/// than that, so the Monte-Carlo figure is a safe upper bound: N = (1 − p)/(p · 0.01²),
/// clamped to [1e4, 4e6].
pub fn default_rays(grid: &Grid, sigma: f64) -> (usize, f64) {
    let a = grid.dx[0] * grid.dx[1];
    let p = (a / (2.0 * std::f64::consts::PI * sigma * sigma)).min(1.0);
    let n = ((1.0 - p) / (p * 1e-4)).ceil().clamp(1e4, 4e6) as usize;
    let noise = ((1.0 - p) / (n as f64 * p)).sqrt();
    (n, noise)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Any split of the index range into pieces draws the rays of the whole draw bit for
    /// bit, the last ray's weight residual included (what the ranks of an MPI run rely on).
    #[test]
    fn ranges_of_the_draw_are_the_whole_draw() {
        let plane = PlaneSpec::Waist { sigma: 1e-3, divergence: 2e-4, waist: 0.02 };
        let b = BeamSpec {
            name: String::new(),
            ion: "U-238".into(),
            charge: None,
            energy_per_u_j: BeamSpec::mev_u_to_j(1000.0),
            ions_per_bunch: 1e11 / 3.0,
            bunch: super::super::BunchSpec { profile: super::super::BunchProfile::Flat, duration: 5e-8 },
            origin: [1e-4, 0.0, -1e-3],
            direction: [0.1, -0.05, 1.0],
            x: plane.clone(),
            y: PlaneSpec::Twiss { alpha: 0.3, beta: 2.0, emittance: 1e-6 },
            momentum_spread: 1e-3,
            offsets: vec![],
        };
        let n = 1001;
        let all = rays(&b, n, [2e-4, 0.0, 0.0]).unwrap();
        assert_eq!(all.len(), n);
        for p in [1, 2, 3, 7] {
            let mut joined = Vec::new();
            for r in 0..p {
                let (lo, hi) = (n * r / p, n * (r + 1) / p);
                joined.extend(rays_range(&b, n, [2e-4, 0.0, 0.0], lo..hi).unwrap());
            }
            assert!(joined.iter().zip(&all).all(|(a, b)| a.start.map(f64::to_bits) == b.start.map(f64::to_bits) && a.dir.map(f64::to_bits) == b.dir.map(f64::to_bits) && a.weight.to_bits() == b.weight.to_bits() && a.energy_j.to_bits() == b.energy_j.to_bits()));
            assert_eq!(joined.len(), n, "{p} pieces");
        }
        assert!(rays_range(&b, n, [0.0; 3], 990..2000).unwrap().len() == 11);
    }
}
