pub use super::harness::Metric;

// Hydro validation cases (validation/hydro-*/README.md): each builds its problem with the
// kernels of `hydro` and `particles`, runs it, and compares with an exact or published
// solution. Levels 0, 1, 2 go from coarse to fine.

use crate::grid::{Boundary, Grid};
use crate::hydro::{totals, HydroParams, HydroStage};
use crate::material::eos::Eos;
use crate::material::{library, EosSpec, Material};
use crate::particles::init::{fill, CellInit};
use crate::particles::Particles;
use std::time::Instant;

/// Exact Riemann solver for the ideal gas (Toro, Riemann Solvers and Numerical Methods for
/// Fluid Dynamics, 3rd ed., 2009, ch. 4): the solution (ρ, u, p) at similarity x/t = s.
#[derive(Clone, Copy, Debug)]
pub struct Riemann {
    pub gamma: f64,
    pub left: [f64; 3],
    pub right: [f64; 3],
    /// Star pressure and velocity.
    pub p_star: f64,
    pub u_star: f64,
}

impl Riemann {
    /// Solve for the star state (Newton on Toro's pressure function).
    pub fn new(gamma: f64, left: [f64; 3], right: [f64; 3]) -> Riemann {
        let g = gamma;
        let f = |p: f64, s: [f64; 3]| -> (f64, f64) {
            let (r, _, pk) = (s[0], s[1], s[2]);
            let c = (g * pk / r).sqrt();
            if p > pk {
                let a = 2.0 / ((g + 1.0) * r);
                let b = (g - 1.0) / (g + 1.0) * pk;
                let q = (a / (p + b)).sqrt();
                ((p - pk) * q, q * (1.0 - 0.5 * (p - pk) / (b + p)))
            } else {
                let e = (g - 1.0) / (2.0 * g);
                (2.0 * c / (g - 1.0) * ((p / pk).powf(e) - 1.0), (p / pk).powf(-(g + 1.0) / (2.0 * g)) / (r * c))
            }
        };
        let du = right[1] - left[1];
        let mut p = 0.5 * (left[2] + right[2]);
        for _ in 0..100 {
            let (fl, dl) = f(p, left);
            let (fr, dr) = f(p, right);
            let pn = (p - (fl + fr + du) / (dl + dr)).max(1e-12 * p);
            if (pn - p).abs() < 1e-15 * p {
                p = pn;
                break;
            }
            p = pn;
        }
        let u = 0.5 * (left[1] + right[1]) + 0.5 * (f(p, right).0 - f(p, left).0);
        Riemann { gamma, left, right, p_star: p, u_star: u }
    }
    /// (ρ, u, p) at s = (x − x0)/t.
    pub fn sample(&self, s: f64) -> [f64; 3] {
        let g = self.gamma;
        let (ps, us) = (self.p_star, self.u_star);
        let side = |st: [f64; 3], sign: f64| -> [f64; 3] {
            // sign = −1 for the left wave, +1 for the right, in the frame where s is mirrored
            let (r, u, p) = (st[0], st[1], st[2]);
            let c = (g * p / r).sqrt();
            let s = s * sign;
            let (u, us) = (u * sign, us * sign);
            if ps > p {
                let sh = u - c * ((g + 1.0) / (2.0 * g) * ps / p + (g - 1.0) / (2.0 * g)).sqrt();
                if s < sh {
                    [r, u * sign, p]
                } else {
                    let rs = r * (ps / p + (g - 1.0) / (g + 1.0)) / ((g - 1.0) / (g + 1.0) * ps / p + 1.0);
                    [rs, us * sign, ps]
                }
            } else {
                let head = u - c;
                let cs = c * (ps / p).powf((g - 1.0) / (2.0 * g));
                let tail = us - cs;
                if s < head {
                    [r, u * sign, p]
                } else if s > tail {
                    [r * (ps / p).powf(1.0 / g), us * sign, ps]
                } else {
                    let uf = 2.0 / (g + 1.0) * (c + (g - 1.0) / 2.0 * u + s);
                    let cf = 2.0 / (g + 1.0) * (c + (g - 1.0) / 2.0 * (u - s));
                    let rf = r * (cf / c).powf(2.0 / (g - 1.0));
                    [rf, uf * sign, p * (cf / c).powf(2.0 * g / (g - 1.0))]
                }
            }
        };
        if s < us {
            side(self.left, 1.0)
        } else {
            let mut rr = self.right;
            rr[1] = -rr[1];
            side(rr, -1.0)
        }
    }
}

/// An ideal-gas material with the given γ (dimensionless validation units).
pub fn gas(gamma: f64) -> Material {
    let mut m = library::ideal_gas();
    m.eos = EosSpec::IdealGas { gamma };
    m.density = 1.0;
    m
}

/// Run a hydro problem to `t_end`; returns the number of steps.
pub fn run_to(stage: &mut HydroStage, g: &Grid, p: &mut Particles, t_end: f64, max_steps: usize) -> Result<usize, String> {
    let mut t = 0.0;
    let mut steps = 0;
    while t < t_end * (1.0 - 1e-12) {
        let (mut dt, _) = stage.cfl_limit(g, p);
        if !dt.is_finite() {
            dt = t_end - t;
        }
        if steps == 0 {
            dt *= 0.1;
        }
        dt = dt.min(t_end - t);
        stage.step(g, p, dt).map_err(|v| {
            let i = v.particle.min(p.len().saturating_sub(1));
            format!("step {steps}, t = {t:.4e}, dt = {dt:.3e}: particle {} at ({:.4e}, {:.4e}, {:.4e}) h ({:.3e}, {:.3e}, {:.3e}) rho {:.4e}: {}", v.particle, p.x[0][i], p.x[1][i], p.x[2][i], p.h[0][i], p.h[1][i], p.h[2][i], p.rho[i], v.what)
        })?;
        t += dt;
        steps += 1;
        if steps > max_steps {
            return Err(format!("more than {max_steps} steps at t = {t:.4e}"));
        }
    }
    stage.prepare(g, p);
    Ok(steps)
}

/// Cell densities from the particles (mass per cell volume).
pub fn cell_density(g: &Grid, p: &Particles) -> Vec<f64> {
    let mut d = vec![0.0; g.cells()];
    let v = g.cell_volume();
    for i in 0..p.len() {
        let c = crate::particles::split_merge::cell_index(g, p.x[0][i], p.x[1][i], p.x[2][i]);
        d[c] += p.mass[i] / v;
    }
    d
}

/// Sod shock tube along `axis` (0, 1, 2): 100·2^level cells along the tube, 2×2 periodic
/// across; returns relative L1(ρ) at t = 0.2 and the conservation errors.
pub fn sod(axis: usize, level: usize) -> Result<Vec<Metric>, String> {
    sod_with(axis, level, HydroParams::default(), true)
}

/// Sod with explicit parameters (for parameter studies).
///
/// `two_bodies`: the two gases are separate bodies (FPIC keeps a contact between bodies
/// sharp; within one body the per-cell merge diffuses it like a first-order remap).
pub fn sod_with(axis: usize, level: usize, params: HydroParams, two_bodies: bool) -> Result<Vec<Metric>, String> {
    let t0 = Instant::now();
    let n = 100 << level;
    let gamma = 1.4;
    let mut nn = [2usize; 3];
    nn[axis] = n;
    let dx = 1.0 / n as f64;
    let mut g = Grid::new([0.0; 3], [dx; 3], nn);
    g.boundary = [Boundary::Periodic; 3];
    g.boundary[axis] = Boundary::Wall;
    let mats = vec![gas(gamma)];
    let mut stage = HydroStage::new(&g, &mats, params)?;
    let mut p = fill(&g, &stage.eos, |x| {
        let (r, pr, b) = if x[axis] < 0.5 { (1.0, 1.0, 0) } else { (0.125, 0.1, two_bodies as u16) };
        Some(CellInit { body: b, material: 0, rho: r, e_internal: pr / ((gamma - 1.0) * r), u: [0.0; 3] })
    })?;
    let before = totals(&p);
    let steps = run_to(&mut stage, &g, &mut p, 0.2, 100_000)?;
    let after = totals(&p);
    let d = cell_density(&g, &p);
    let rs = Riemann::new(gamma, [1.0, 0.0, 1.0], [0.125, 0.0, 0.1]);
    let (mut l1, mut norm) = (0.0, 0.0);
    for i in 0..n {
        let mut avg = 0.0;
        for a in 0..2 {
            for b in 0..2 {
                let mut ix = [a, b, 0];
                ix.rotate_right(2 - axis); // place i at `axis`
                ix[axis] = i;
                let (o1, o2) = ((axis + 1) % 3, (axis + 2) % 3);
                ix[o1] = a;
                ix[o2] = b;
                avg += d[g.idx(ix[0], ix[1], ix[2])] / 4.0;
            }
        }
        let xc = (i as f64 + 0.5) * dx;
        // exact cell average by 8-point midpoint sampling
        let mut ex = 0.0;
        for k in 0..8 {
            let xs = xc + ((k as f64 + 0.5) / 8.0 - 0.5) * dx;
            ex += rs.sample((xs - 0.5) / 0.2)[0] / 8.0;
        }
        l1 += (avg - ex).abs() * dx;
        norm += ex * dx;
    }
    let rt = t0.elapsed().as_secs_f64();
    let name = ["x", "y", "z"][axis];
    let res = format!("{n}x2x2 ({steps} steps)");
    let cells = g.cells();
    let m = |metric: &str, value: f64, reference: f64, error: f64, tol: f64| Metric {
        case: format!("sod-{name}"),
        metric: metric.into(),
        resolution: res.clone(),
        cells,
        value,
        reference,
        error,
        tolerance: tol,
        runtime_s: rt,
    };
    let de = (after.energy - before.energy).abs() / before.energy;
    let dm = (after.mass - before.mass).abs() / before.mass;
    Ok(vec![
        m("L1(rho)/int(rho)", l1 / norm, 0.0, l1 / norm, if n >= 200 { 0.02 } else { 0.04 }),
        m("energy_rel_error", de, 0.0, de, 1e-12),
        m("mass_rel_error", dm, 0.0, dm, 1e-13),
    ])
}

/// Observed order of convergence from errors at two resolutions (n2 = 2 n1 usually).
pub fn observed_order(e1: f64, n1: usize, e2: f64, n2: usize) -> f64 {
    (e1 / e2).ln() / (n2 as f64 / n1 as f64).ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn riemann_sod_star_state() {
        // Toro (2009) Table 4.2, test 1: p* = 0.30313, u* = 0.92745
        let r = Riemann::new(1.4, [1.0, 0.0, 1.0], [0.125, 0.0, 0.1]);
        assert!((r.p_star - 0.30313).abs() < 1e-5, "{}", r.p_star);
        assert!((r.u_star - 0.92745).abs() < 1e-5, "{}", r.u_star);
        // star densities: 0.42632 (left), 0.26557 (right)
        assert!((r.sample(0.5)[0] - 0.42632).abs() < 1e-4);
        assert!((r.sample(1.2)[0] - 0.26557).abs() < 1e-4);
        assert_eq!(r.sample(-2.0)[0], 1.0);
        assert_eq!(r.sample(2.0)[0], 0.125);
    }
    #[test]
    fn sod_x_coarse() {
        let m = sod(0, 0).unwrap();
        eprintln!("{m:#?}");
        assert!(m[0].error <= m[0].tolerance);
        assert!(m[1].error <= m[1].tolerance);
    }
}

/// Sedov–Taylor constant ξ0 in R = ξ0 (E t²/ρ0)^{1/5} for a spherical blast in a uniform
/// gas: integrates the self-similar ODEs (Sedov 1959; Landau & Lifshitz, Fluid Mechanics
/// §106) from the strong-shock state at ξ = 1 inwards and evaluates the energy integral
/// E = (16π/25) ρ0 R⁵/t² ∫₀¹ (g f²/2 + h/(γ−1)) ξ² dξ with u = D f, ρ = ρ0 g, p = ρ0 D² h.
pub fn sedov_xi0(gamma: f64) -> f64 {
    let g_ = gamma;
    let rhs = |xi: f64, y: [f64; 3]| -> [f64; 3] {
        let (f, g, h) = (y[0], y[1], y[2]);
        let w = f - xi;
        let gp = (-2.0 * g * f / xi - 1.5 * g * f / w + 3.0 * h / (w * w)) / (w - g_ * h / (g * w));
        let hp = h * (3.0 / w + g_ * gp / g);
        let fp = (1.5 * f - hp / g) / w;
        [fp, gp, hp]
    };
    let mut y = [2.0 / (g_ + 1.0), (g_ + 1.0) / (g_ - 1.0), 2.0 / (g_ + 1.0)];
    let n = 200_000;
    let xmin = 1e-4;
    let d = -(1.0 - xmin) / n as f64;
    let mut xi = 1.0;
    let integrand = |xi: f64, y: [f64; 3]| (0.5 * y[1] * y[0] * y[0] + y[2] / (g_ - 1.0)) * xi * xi;
    let mut integral = 0.0;
    let mut fa = integrand(xi, y);
    for _ in 0..n {
        let k1 = rhs(xi, y);
        let y2: [f64; 3] = std::array::from_fn(|k| y[k] + 0.5 * d * k1[k]);
        let k2 = rhs(xi + 0.5 * d, y2);
        let y3: [f64; 3] = std::array::from_fn(|k| y[k] + 0.5 * d * k2[k]);
        let k3 = rhs(xi + 0.5 * d, y3);
        let y4: [f64; 3] = std::array::from_fn(|k| y[k] + d * k3[k]);
        let k4 = rhs(xi + d, y4);
        y = std::array::from_fn(|k| y[k] + d / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]));
        xi += d;
        let fb = integrand(xi, y);
        integral += 0.5 * (fa + fb) * (-d);
        fa = fb;
    }
    (25.0 / (16.0 * std::f64::consts::PI * integral)).powf(0.2)
}

/// Sedov point blast in 3D (E = 1, ρ = 1, γ = 1.4) on an octant with walls, n = 16·2^level
/// cells per side (level 2 = 64³): shock radius against ξ0 (E t²/ρ)^{1/5} at R = 0.75 L.
pub fn sedov(level: usize) -> Result<Vec<Metric>, String> {
    sedov_n(16 << level)
}

/// Sedov on n³ cells.
pub fn sedov_n(n: usize) -> Result<Vec<Metric>, String> {
    let t0 = Instant::now();
    let gamma = 1.4;
    let (e_blast, rho0, p0) = (1.0, 1.0, 1e-6);
    let l = 1.0;
    let dx = l / n as f64;
    let mut g = Grid::new([0.0; 3], [dx; 3], [n; 3]);
    g.boundary = [Boundary::Wall; 3];
    let mut stage = HydroStage::new(&g, &[gas(gamma)], HydroParams::default())?;
    let e_cell = (e_blast / 8.0) / (rho0 * dx * dx * dx);
    let mut p = fill(&g, &stage.eos, |x| {
        let hot = x.iter().all(|&v| v < dx);
        let e = if hot { e_cell } else { p0 / ((gamma - 1.0) * rho0) };
        Some(CellInit { body: 0, material: 0, rho: rho0, e_internal: e, u: [0.0; 3] })
    })?;
    let before = totals(&p);
    let xi0 = sedov_xi0(gamma);
    let r_target = 0.75 * l;
    let t_end = (r_target / xi0).powf(2.5) * (rho0 / e_blast).sqrt();
    let steps = run_to(&mut stage, &g, &mut p, t_end, 200_000)?;
    let after = totals(&p);
    let d = cell_density(&g, &p);
    // shell-averaged density in bins of dx/2
    let nb = 2 * n;
    let mut sum = vec![0.0; nb];
    let mut cnt = vec![0.0; nb];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let c = g.cell_center(i, j, k);
                let r = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                let b = (r / (0.5 * dx)) as usize;
                if b < nb {
                    sum[b] += d[g.idx(i, j, k)];
                    cnt[b] += 1.0;
                }
            }
        }
    }
    let prof: Vec<f64> = (0..nb).map(|b| if cnt[b] > 0.0 { sum[b] / cnt[b] } else { 0.0 }).collect();
    let (ipk, &pk) = prof.iter().enumerate().take(nb * 9 / 10).max_by(|a, b| a.1.partial_cmp(b.1).unwrap()).unwrap();
    let mid = 0.5 * (pk + rho0);
    let mut r_num = f64::NAN;
    for b in ipk..nb - 1 {
        if prof[b] >= mid && prof[b + 1] < mid {
            let rb = (b as f64 + 0.5) * 0.5 * dx;
            let f = (prof[b] - mid) / (prof[b] - prof[b + 1]);
            r_num = rb + f * 0.5 * dx;
            break;
        }
    }
    // shock radius: vertex of the parabola through the peak bin of the shell-averaged
    // density and its neighbours (the outer half-height r_mid is reported too: it leads
    // the front by about half the smearing width)
    let r_peak = {
        let rb = |b: usize| (b as f64 + 0.5) * 0.5 * dx;
        if ipk > 0 && ipk + 1 < nb {
            let (a, b, c) = (prof[ipk - 1], prof[ipk], prof[ipk + 1]);
            let den = a - 2.0 * b + c;
            let off = if den != 0.0 { 0.5 * (a - c) / den } else { 0.0 };
            rb(ipk) + off.clamp(-0.5, 0.5) * 0.5 * dx
        } else {
            rb(ipk)
        }
    };
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}^3 octant ({steps} steps)");
    let cells = g.cells();
    let m = |metric: &str, value: f64, reference: f64, error: f64, tol: f64| Metric {
        case: "sedov-3d".into(),
        metric: metric.into(),
        resolution: res.clone(),
        cells,
        value,
        reference,
        error,
        tolerance: tol,
        runtime_s: rt,
    };
    let de = (after.energy - before.energy).abs() / before.energy;
    Ok(vec![
        m("shock_radius_peak", r_peak, r_target, (r_peak - r_target).abs() / r_target, if n >= 64 { 0.02 } else { 0.05 }),
        m("shock_radius_half_height", r_num, r_target, (r_num - r_target).abs() / r_target, f64::INFINITY),
        m("peak_density", pk, (gamma + 1.0) / (gamma - 1.0), (pk - 6.0).abs() / 6.0, f64::INFINITY),
        m("energy_rel_error", de, 0.0, de, 1e-12),
    ])
}

/// Planar Noh (γ = 5/3): gas at u = −1 onto a wall at x = 0, t = 0.6, run as the mirror
/// problem on [−1, 1] (two streams u = ∓1 meeting at the symmetry plane x = 0, free outer
/// ends), 100·2^level cells per half. Post-shock density 4 (mean over 0.25 R_s < |x| < 0.8 R_s,
/// outside the wall-heating zone), shock at |x| = t/3.
pub fn noh(level: usize) -> Result<Vec<Metric>, String> {
    let t0 = Instant::now();
    let n = 100 << level;
    let gamma = 5.0 / 3.0;
    let dx = 1.0 / n as f64;
    let mut g = Grid::new([-1.0, 0.0, 0.0], [dx; 3], [2 * n, 2, 2]);
    g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Periodic];
    let mut stage = HydroStage::new(&g, &[gas(gamma)], HydroParams::default())?;
    let e0 = 1e-6;
    let mut p = fill(&g, &stage.eos, |x| Some(CellInit { body: 0, material: 0, rho: 1.0, e_internal: e0, u: [-x[0].signum(), 0.0, 0.0] }))?;
    let before = totals(&p);
    let t_end = 0.6;
    let steps = run_to(&mut stage, &g, &mut p, t_end, 200_000)?;
    let after = totals(&p);
    let d = cell_density(&g, &p);
    let rs = t_end / 3.0;
    // fold the two halves: prof[i] at x = (i + 1/2) dx
    let row = |i: usize| (d[g.idx(i, 0, 0)] + d[g.idx(i, 1, 0)] + d[g.idx(i, 0, 1)] + d[g.idx(i, 1, 1)]) / 4.0;
    let prof: Vec<f64> = (0..n).map(|i| 0.5 * (row(n + i) + row(n - 1 - i))).collect();
    let (mut s, mut c, mut worst) = (0.0, 0.0, 0.0f64);
    for (i, &v) in prof.iter().enumerate() {
        let x = (i as f64 + 0.5) * dx;
        if x > 0.25 * rs && x < 0.8 * rs {
            s += v;
            c += 1.0;
            worst = worst.max((v - 4.0).abs() / 4.0);
        }
    }
    let mean = s / c;
    // shock position: where the density crosses 2.5 (between 1 and 4)
    let mut xs = f64::NAN;
    for i in 0..n - 1 {
        if prof[i] >= 2.5 && prof[i + 1] < 2.5 {
            xs = (i as f64 + 0.5 + (prof[i] - 2.5) / (prof[i] - prof[i + 1])) * dx;
            break;
        }
    }
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({steps} steps)");
    let cells = g.cells();
    let m = |metric: &str, value: f64, reference: f64, error: f64, tol: f64| Metric {
        case: "noh-planar".into(),
        metric: metric.into(),
        resolution: res.clone(),
        cells,
        value,
        reference,
        error,
        tolerance: tol,
        runtime_s: rt,
    };
    let de = (after.energy - before.energy).abs() / before.energy;
    Ok(vec![
        m("post_shock_density_mean", mean, 4.0, (mean - 4.0).abs() / 4.0, 0.05),
        m("post_shock_density_max_dev", worst, 0.0, worst, 0.10),
        m("shock_position", xs, rs, (xs - rs).abs() / rs, 0.05),
        m("energy_rel_error", de, 0.0, de, 1e-12),
    ])
}

fn metric(case: &str, res: &str, cells: usize, rt: f64, metric: &str, value: f64, reference: f64, error: f64, tol: f64) -> Metric {
    Metric { case: case.into(), metric: metric.into(), resolution: res.into(), cells, value, reference, error, tolerance: tol, runtime_s: rt }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Run until t_end checking, after each step, positivity and finiteness; returns steps and
/// the smallest density seen.
fn run_checked(stage: &mut HydroStage, g: &Grid, p: &mut Particles, t_end: f64, max_steps: usize) -> Result<(usize, f64, bool), String> {
    run_checked_probe(stage, g, p, t_end, max_steps, None)
}

/// [`run_checked`], calling `probe` once on the particles at t = its time (the step
/// before it is shortened to end there).
#[allow(clippy::type_complexity)]
fn run_checked_probe(stage: &mut HydroStage, g: &Grid, p: &mut Particles, t_end: f64, max_steps: usize, mut probe: Option<(f64, &mut dyn FnMut(&Particles))>) -> Result<(usize, f64, bool), String> {
    let mut t = 0.0;
    let mut steps = 0;
    let mut rho_min = f64::INFINITY;
    let mut healthy = true;
    while t < t_end * (1.0 - 1e-12) {
        let (mut dt, _) = stage.cfl_limit(g, p);
        if steps == 0 {
            dt *= 0.1;
        }
        dt = dt.min(t_end - t);
        if let Some((tp, _)) = probe.as_ref() {
            if t < *tp {
                dt = dt.min(tp - t);
            }
        }
        stage.step(g, p, dt).map_err(|v| format!("step {steps}, t = {t:.4e}: {}", v.what))?;
        t += dt;
        steps += 1;
        if let Some((tp, f)) = probe.as_mut() {
            if t >= *tp * (1.0 - 1e-12) {
                f(p);
                probe = None;
            }
        }
        for i in 0..p.len() {
            rho_min = rho_min.min(p.rho[i]);
            if !(p.rho[i] > 0.0) || !p.e[i].is_finite() || !p.u[0][i].is_finite() {
                healthy = false;
            }
        }
        if steps > max_steps {
            return Err(format!("more than {max_steps} steps at t = {t:.4e}"));
        }
    }
    stage.prepare(g, p);
    for i in 0..p.len() {
        if !(p.rho[i] > 0.0) || !(p.e[i] - 0.5 * (p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2)) >= stage.eos[p.material[i] as usize].min_energy(p.rho[i]) - 1e-9 * p.e[i].abs()) || !p.p[i].is_finite() {
            healthy = false;
        }
    }
    Ok((steps, rho_min, healthy))
}

/// A tungsten sphere (radius 4·2^level cells) translating 20 cell widths at 1 km/s through
/// vacuum: mass, momentum and energy exact; shape (volume-fraction field against the
/// initial one shifted 20 cells) preserved; centroid displaced by 20 cells.
pub fn translating_sphere(level: usize) -> Result<Vec<Metric>, String> {
    let t0 = Instant::now();
    let r = 4.0 * (1 << level) as f64;
    let n = [(2.0 * r) as usize + 26, (2.0 * r) as usize + 4, (2.0 * r) as usize + 4];
    let dx = 1e-3;
    let g = Grid::new([0.0; 3], [dx; 3], n);
    let w = library::tungsten();
    let mut stage = HydroStage::new(&g, std::slice::from_ref(&w), HydroParams::default())?;
    let c0 = [(r + 2.0) * dx, 0.5 * n[1] as f64 * dx, 0.5 * n[2] as f64 * dx];
    let u = 1000.0;
    let mut p = fill(&g, &stage.eos, |x| {
        let d2: f64 = (0..3).map(|a| (x[a] - c0[a]).powi(2)).sum();
        (d2 < (r * dx).powi(2)).then_some(CellInit { body: 0, material: 0, rho: w.density, e_internal: 0.0, u: [u, 0.0, 0.0] })
    })?;
    let occ0 = cell_density(&g, &p);
    let before = totals(&p);
    let t_end = 20.0 * dx / u;
    let (steps, _, healthy) = run_checked(&mut stage, &g, &mut p, t_end, 100_000)?;
    let after = totals(&p);
    let occ1 = cell_density(&g, &p);
    let mut diff = 0.0;
    let mut tot = 0.0;
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let a = occ1[g.idx(i, j, k)];
                let b = if i >= 20 { occ0[g.idx(i - 20, j, k)] } else { 0.0 };
                diff += (a - b).abs();
                tot += b;
            }
        }
    }
    let cx = |p: &Particles| (0..p.len()).map(|i| p.mass[i] * p.x[0][i]).sum::<f64>() / p.mass.iter().sum::<f64>();
    let shift = (cx(&p) - (c0[0])) / dx;
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("R = {r} cells ({steps} steps)");
    let cells = g.cells();
    let mom = (after.momentum[0] - before.momentum[0]).abs() / before.momentum[0];
    let mut out = vec![
        metric("translating-sphere", &res, cells, rt, "mass_rel_error", rel(after.mass, before.mass), 0.0, rel(after.mass, before.mass), 1e-13),
        metric("translating-sphere", &res, cells, rt, "momentum_rel_error", mom, 0.0, mom, 1e-12),
        metric("translating-sphere", &res, cells, rt, "energy_rel_error", rel(after.energy, before.energy), 0.0, rel(after.energy, before.energy), 1e-12),
        metric("translating-sphere", &res, cells, rt, "shape_L1_volume_fraction", diff / tot, 0.0, diff / tot, 0.05),
        metric("translating-sphere", &res, cells, rt, "centroid_shift_cells", shift, 20.0, rel(shift, 20.0), 0.01),
    ];
    out.push(metric("translating-sphere", &res, cells, rt, "healthy", healthy as u8 as f64, 1.0, (!healthy) as u8 as f64, 0.0));
    Ok(out)
}

/// Stiff contact: a tungsten flyer (1 km/s) hits tungsten backed by lithium (density ratio
/// 36); 100·2^level cells over 0.1 m. Reference: transmitted Li pressure by impedance
/// matching on the linear Us–up Hugoniots (mirror-image release of W), which for these
/// pressures differs from the exact release isentrope by well under 1%.
pub fn stiff_contact(level: usize) -> Result<Vec<Metric>, String> {
    let t0 = Instant::now();
    let n = 100 << level;
    let l = 0.1;
    let dx = l / n as f64;
    let mut g = Grid::new([0.0; 3], [dx; 3], [n, 2, 2]);
    g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Periodic];
    let (w, li) = (library::tungsten(), library::lithium());
    let mats = vec![w.clone(), li.clone()];
    let mut stage = HydroStage::new(&g, &mats, HydroParams::default())?;
    let v = 1000.0;
    let mut p = fill(&g, &stage.eos, |x| {
        let f = x[0] / l;
        Some(if f < 0.3 {
            CellInit { body: 0, material: 0, rho: w.density, e_internal: 0.0, u: [v, 0.0, 0.0] }
        } else if f < 0.5 {
            CellInit { body: 1, material: 0, rho: w.density, e_internal: 0.0, u: [0.0; 3] }
        } else {
            CellInit { body: 2, material: 1, rho: li.density, e_internal: 0.0, u: [0.0; 3] }
        })
    })?;
    let before = totals(&p);
    let (cw, sw) = (4030.0, 1.24);
    let (cl, sl) = (4650.0, 1.13);
    let up1 = 0.5 * v;
    let us1 = cw + sw * up1;
    // transmitted: ρ_Li (cl + sl u) u = ρ_W (cw + sw (2 up1 − u)) (2 up1 − u), bisection
    let f = |u: f64| li.density * (cl + sl * u) * u - w.density * (cw + sw * (2.0 * up1 - u)) * (2.0 * up1 - u);
    let (mut a, mut b) = (0.0, 2.0 * up1);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if f(m) > 0.0 { b = m } else { a = m }
    }
    let up2 = 0.5 * (a + b);
    let p2 = li.density * (cl + sl * up2) * up2;
    let us2 = cl + sl * up2;
    let t_hit = 0.2 * l / us1;
    let t_end = t_hit + 0.25 * l / us2;
    let (steps, _, healthy) = run_checked(&mut stage, &g, &mut p, t_end, 200_000)?;
    let after = totals(&p);
    // Li pressure between the interface and the transmitted shock (middle half)
    let mut li_x: Vec<(f64, f64)> = (0..p.len()).filter(|&i| p.material[i] == 1).map(|i| (p.x[0][i], p.p[i])).collect();
    li_x.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    let x_if = li_x.first().map(|v| v.0).unwrap_or(0.5 * l);
    let x_sh = x_if + (t_end - t_hit) * (us2 - up2);
    let sel: Vec<f64> = li_x.iter().filter(|v| v.0 > x_if + 0.25 * (x_sh - x_if) && v.0 < x_if + 0.75 * (x_sh - x_if)).map(|v| v.1).collect();
    let pm = sel.iter().sum::<f64>() / sel.len().max(1) as f64;
    // interface sharpness: cells holding both W and Li
    let mut mixed = 0;
    let mut cellmat = vec![0u8; g.cells()];
    for i in 0..p.len() {
        let c = crate::particles::split_merge::cell_index(&g, p.x[0][i], p.x[1][i], p.x[2][i]);
        cellmat[c] |= 1 << p.material[i];
    }
    for &m in &cellmat {
        if m == 3 {
            mixed += 1;
        }
    }
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({steps} steps)");
    let cells = g.cells();
    let de = rel(after.energy, before.energy);
    Ok(vec![
        metric("stiff-contact-w-li", &res, cells, rt, "li_pressure", pm, p2, rel(pm, p2), 0.05),
        metric("stiff-contact-w-li", &res, cells, rt, "mixed_cells_per_row", mixed as f64 / 4.0, 1.0, (mixed as f64 / 4.0 - 1.0).max(0.0), 1.0),
        metric("stiff-contact-w-li", &res, cells, rt, "energy_rel_error", de, 0.0, de, 1e-10),
        metric("stiff-contact-w-li", &res, cells, rt, "healthy", healthy as u8 as f64, 1.0, (!healthy) as u8 as f64, 0.0),
    ])
}

/// Extreme states: (a) an ideal-gas slab expanding into vacuum until the density has fallen
/// 1e4×, (b) a tungsten cell at 100 kJ/g, (c) a Mach-100 collision. Each: positive density
/// and energy, no NaN, total energy within 1e-3 relative (mass that left counted).
/// (a) runs on [−4, 4] to t = 0.65: at 100 cells per unit the thinnest gas (at the front)
/// passes 1e-4 at t ≈ 0.62, and the front (escape speed 2c/(γ−1) = 5.9) must still be
/// inside the domain then; on [−3, 3] it left at t ≈ 0.55 with the minimum at 1.6e-4.
pub fn extremes(level: usize) -> Result<Vec<Metric>, String> {
    let mut out = Vec::new();
    let n = 100 << level;
    // (a) expansion into vacuum
    {
        let t0 = Instant::now();
        let dx = 1.0 / n as f64;
        let mut g = Grid::new([-4.0, 0.0, 0.0], [dx; 3], [8 * n, 2, 2]);
        g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Periodic];
        let gm = gas(1.4);
        let mut stage = HydroStage::new(&g, &[gm], HydroParams::default())?;
        let mut p = fill(&g, &stage.eos, |x| (x[0].abs() < 0.03).then_some(CellInit { body: 0, material: 0, rho: 1.0, e_internal: 2.5, u: [0.0; 3] }))?;
        let before = totals(&p);
        // γ = 1.4, p = 1: escape speed 2c/(γ−1) = 5c = 5.9; the slab (half-width 0.03) thins
        // and the density at its front falls below 1e-4 (level 0: at t ≈ 0.62, front at 3.7)
        // The leading edge of the gas (the outer face of the outermost particle box) at
        // t = 0.4, while every front below 9.9 is still inside the domain: its mean speed
        // (x_f − 0.03)/t against the escape speed, the largest speed of the exact solution
        // (Zel'dovich & Raizer, ch. I §11; Toro 2009 §4.3.4: the front of a rarefaction into
        // vacuum moves at u + 2c/(γ−1)).
        let (t_probe, x0) = (0.4, 0.03);
        let (mut front, mut u_max) = (f64::NAN, f64::NAN);
        let mut at = |q: &Particles| {
            front = (0..q.len()).map(|i| q.x[0][i].abs() + 0.5 * q.h[0][i]).fold(0.0, f64::max);
            u_max = q.u[0].iter().fold(0.0, |a: f64, v| a.max(v.abs()));
        };
        let (steps, rho_min, healthy) = run_checked_probe(&mut stage, &g, &mut p, 0.65, 200_000, Some((t_probe, &mut at)))?;
        let escape = 2.0 * (1.4f64 * 1.0 / 1.0).sqrt() / 0.4;
        let front_speed = (front - x0) / t_probe;
        let rho_min = p.rho.iter().cloned().fold(f64::INFINITY, f64::min).min(rho_min);
        let after = totals(&p);
        let de = (after.energy + stage.lost.lost_energy - before.energy).abs() / before.energy;
        let res = format!("{n}x2x2 ({steps} steps)");
        let rt = t0.elapsed().as_secs_f64();
        out.push(metric("extreme-vacuum-expansion", &res, g.cells(), rt, "min_density_ratio", rho_min, 1e-4, (rho_min / 1e-4 - 1.0).max(0.0), 0.0));
        out.push(metric("extreme-vacuum-expansion", &res, g.cells(), rt, "energy_rel_error", de, 0.0, de, 1e-3));
        out.push(metric("extreme-vacuum-expansion", &res, g.cells(), rt, "healthy", healthy as u8 as f64, 1.0, (!healthy) as u8 as f64, 0.0));
        // reported, not asserted (validation/hydro-extremes/README.md): a value above 1 means the
        // leading gas outruns the escape speed (its box edge; the fastest particle velocity
        // beside it)
        out.push(metric("extreme-vacuum-expansion", &res, g.cells(), rt, "front_speed_over_escape", front_speed / escape, 1.0, (front_speed / escape - 1.0).abs(), f64::INFINITY));
        out.push(metric("extreme-vacuum-expansion", &res, g.cells(), rt, "max_particle_speed_over_escape", u_max / escape, 1.0, (u_max / escape - 1.0).abs(), f64::INFINITY));
    }
    // (b) 100 kJ/g cell in tungsten
    {
        let t0 = Instant::now();
        let m = 8 << level;
        let dx = 1e-4;
        let g = Grid::new([0.0; 3], [dx; 3], [m, m, m]);
        let w = library::tungsten();
        let mut stage = HydroStage::new(&g, std::slice::from_ref(&w), HydroParams::default())?;
        let hot = [m / 2, m / 2, m / 2];
        let mut p = fill(&g, &stage.eos, |x| {
            let c = g.cell_of(x).unwrap_or([0; 3]);
            let e = if c == hot { 1e8 } else { 0.0 };
            Some(CellInit { body: 0, material: 0, rho: w.density, e_internal: e, u: [0.0; 3] })
        })?;
        let before = totals(&p);
        let t_end = 0.25 * m as f64 * dx / 4030.0;
        let (steps, _, healthy) = run_checked(&mut stage, &g, &mut p, t_end, 200_000)?;
        let after = totals(&p);
        let de = (after.energy + stage.lost.lost_energy - before.energy).abs() / before.energy;
        let res = format!("{m}^3 ({steps} steps)");
        let rt = t0.elapsed().as_secs_f64();
        out.push(metric("extreme-100kJ-per-g", &res, g.cells(), rt, "energy_rel_error", de, 0.0, de, 1e-3));
        out.push(metric("extreme-100kJ-per-g", &res, g.cells(), rt, "healthy", healthy as u8 as f64, 1.0, (!healthy) as u8 as f64, 0.0));
    }
    // (c) Mach-100 collision of two ideal-gas streams (γ = 1.4)
    {
        let t0 = Instant::now();
        let dx = 2.0 / n as f64;
        let mut g = Grid::new([-1.0, 0.0, 0.0], [dx; 3], [n, 2, 2]);
        g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Periodic];
        let mut stage = HydroStage::new(&g, &[gas(1.4)], HydroParams::default())?;
        let c = (1.4f64).sqrt();
        let um = 100.0 * c;
        let mut p = fill(&g, &stage.eos, |x| Some(CellInit { body: 0, material: 0, rho: 1.0, e_internal: 1.0 / 0.4, u: [-um * x[0].signum(), 0.0, 0.0] }))?;
        let before = totals(&p);
        let (steps, _, healthy) = run_checked(&mut stage, &g, &mut p, 0.6 / um, 200_000)?;
        let after = totals(&p);
        let de = (after.energy + stage.lost.lost_energy - before.energy).abs() / before.energy;
        // strong-shock density ratio (γ+1)/(γ−1) = 6 at the centre region
        let d = cell_density(&g, &p);
        let centre: Vec<f64> = (0..n).filter(|&i| ((i as f64 + 0.5) * dx - 1.0).abs() < 0.06).map(|i| d[g.idx(i, 0, 0)]).collect();
        let dm = centre.iter().sum::<f64>() / centre.len().max(1) as f64;
        let res = format!("{n}x2x2 ({steps} steps)");
        let rt = t0.elapsed().as_secs_f64();
        out.push(metric("extreme-mach-100", &res, g.cells(), rt, "energy_rel_error", de, 0.0, de, 1e-3));
        out.push(metric("extreme-mach-100", &res, g.cells(), rt, "post_shock_density", dm, 6.0, rel(dm, 6.0), f64::INFINITY));
        out.push(metric("extreme-mach-100", &res, g.cells(), rt, "healthy", healthy as u8 as f64, 1.0, (!healthy) as u8 as f64, 0.0));
    }
    Ok(out)
}

/// Elastic longitudinal wave in tungsten (uniaxial strain, linear-elastic deviator hook):
/// front speed against sqrt((K + 4G/3)/ρ) with K = ρ0 c0² of the EOS and G = 160 GPa.
pub fn elastic_wave(level: usize) -> Result<Vec<Metric>, String> {
    use crate::hydro::stage::LinearElastic;
    let t0 = Instant::now();
    let n = 200 << level;
    let l = 0.1;
    let dx = l / n as f64;
    let mut g = Grid::new([0.0; 3], [dx; 3], [n, 2, 2]);
    g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Periodic];
    let w = library::tungsten();
    let gmod = w.shear_at(300.0);
    let mut stage = HydroStage::new(&g, std::slice::from_ref(&w), HydroParams::default())?.with_deviator(Box::new(LinearElastic { g: vec![gmod] }));
    let du = 10.0;
    let mut p = fill(&g, &stage.eos, |x| Some(CellInit { body: 0, material: 0, rho: w.density, e_internal: 0.0, u: [if x[0] < 0.3 * l { du } else { 0.0 }, 0.0, 0.0] }))?;
    let np = p.len();
    p.strength = Some(crate::particles::StrengthFields { s: std::array::from_fn(|_| vec![0.0; np]), eps_p: vec![0.0; np] });
    let c_ref = ((w.density * 4030.0f64.powi(2) + 4.0 / 3.0 * gmod) / w.density).sqrt();
    let front = |p: &Particles| -> f64 {
        // rightmost position where u crosses du/4 (the wave carries du/2)
        let mut v: Vec<(f64, f64)> = (0..p.len()).filter(|&i| p.x[1][i] < dx && p.x[2][i] < dx).map(|i| (p.x[0][i], p.u[0][i])).collect();
        v.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
        let mut xf = f64::NAN;
        for k in 0..v.len().saturating_sub(1) {
            if v[k].1 >= 0.25 * du && v[k + 1].1 < 0.25 * du {
                xf = v[k].0 + (v[k].1 - 0.25 * du) / (v[k].1 - v[k + 1].1) * (v[k + 1].0 - v[k].0);
            }
        }
        xf
    };
    let t1 = 0.15 * l / c_ref;
    let t2 = 0.45 * l / c_ref;
    let (s1, _, h1) = run_checked(&mut stage, &g, &mut p, t1, 100_000)?;
    let x1 = front(&p);
    let (s2, _, h2) = run_checked(&mut stage, &g, &mut p, t2 - t1, 100_000)?;
    let x2 = front(&p);
    let c = (x2 - x1) / (t2 - t1);
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({} steps)", s1 + s2);
    let _ = (h1, h2);
    Ok(vec![metric("elastic-wave-tungsten", &res, g.cells(), rt, "longitudinal_speed", c, c_ref, rel(c, c_ref), 0.01)])
}

/// Spherical Noh (γ = 5/3, u = −r̂, ρ = 1) on an octant [0, 1]³ with (unilateral) walls,
/// 16·2^level cells per side, t = 0.6: post-shock density ((γ+1)/(γ−1))³ = 64 over
/// 0.3 R_s < r < 0.8 R_s (R_s = t/3), energy. A stiff case: reported with a 25% tolerance
/// at 64³ (the shocked ball is 13 cells in radius there).
pub fn noh_spherical(level: usize) -> Result<Vec<Metric>, String> {
    noh_spherical_with(level, false)
}

/// Spherical Noh with Christensen's limiter on the artificial viscosity
/// (`HydroParams::q_limiter`, the scene default), same metrics and tolerances as
/// `noh_spherical` (case "noh-spherical-limited").
pub fn noh_spherical_limited(level: usize) -> Result<Vec<Metric>, String> {
    noh_spherical_with(level, true)
}

/// Spherical Noh with the directional compression viscosity (`HydroParams::q_directional`,
/// `hydro::DirectionalQ`) and Christensen's limiter on its isotropic part, same metrics
/// and tolerances as `noh_spherical` (case "noh-spherical-directional"), with
/// `HydroParams::floored_particle_power`.
pub fn noh_spherical_directional(level: usize) -> Result<Vec<Metric>, String> {
    noh_spherical_params(level, "noh-spherical-directional", HydroParams { q_limiter: true, q_directional: true, floored_particle_power: true, ..HydroParams::default() })
}

fn noh_spherical_with(level: usize, limiter: bool) -> Result<Vec<Metric>, String> {
    let case = if limiter { "noh-spherical-limited" } else { "noh-spherical" };
    noh_spherical_params(level, case, HydroParams { q_limiter: limiter, ..HydroParams::default() })
}

fn noh_spherical_params(level: usize, case: &str, params: HydroParams) -> Result<Vec<Metric>, String> {
    let t0 = Instant::now();
    let n = 16 << level;
    let gamma = 5.0 / 3.0;
    let dx = 1.0 / n as f64;
    let mut g = Grid::new([0.0; 3], [dx; 3], [n; 3]);
    g.boundary = [Boundary::Wall; 3];
    let mut stage = HydroStage::new(&g, &[gas(gamma)], params)?;
    let mut p = fill(&g, &stage.eos, |x| {
        let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
        Some(CellInit { body: 0, material: 0, rho: 1.0, e_internal: 1e-6, u: [-x[0] / r, -x[1] / r, -x[2] / r] })
    })?;
    let before = totals(&p);
    let t_end = 0.6;
    let steps = run_to(&mut stage, &g, &mut p, t_end, 200_000)?;
    let after = totals(&p);
    let d = cell_density(&g, &p);
    let rs = t_end / 3.0;
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let x = g.cell_center(i, j, k);
                let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                if r > 0.3 * rs && r < 0.8 * rs {
                    s += d[g.idx(i, j, k)];
                    c += 1.0;
                }
            }
        }
    }
    let mean = s / c.max(1.0);
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}^3 octant ({steps} steps)");
    let de = rel(after.energy, before.energy);
    Ok(vec![
        metric(case, &res, g.cells(), rt, "post_shock_density_mean", mean, 64.0, rel(mean, 64.0), if n >= 64 { 0.25 } else { f64::INFINITY }),
        metric(case, &res, g.cells(), rt, "energy_rel_error", de, 0.0, de, 1e-12),
    ])
}
