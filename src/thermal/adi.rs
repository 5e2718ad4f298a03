//! Implicit heat conduction on the grid by Douglas–Gunn ADI (METHOD.md §5).
//!
//! Cell-centred temperature T (K), finite volumes: for cell i with heat capacity per
//! volume C_i = ρ_i c_i,
//!   C_i (T_i^{n+1} − T_i^n) / Δt = Σ_faces G_f (T_nb − T_i) + S_i,
//! with face conductance per volume G_f = k_f / Δx_a², k_f the harmonic mean
//! 2 k_L k_R / (k_L + k_R) (exact series resistance of two half cells, so material
//! interfaces are right). Vacuum cells (material `u16::MAX`) have k = 0: no heat crosses
//! into them, so they insulate, and their temperature is left untouched.
//!
//! Time: the Douglas–Gunn scheme in delta form (Douglas & Gunn, Numer. Math. 6 (1964) 428),
//!   (C − θΔt A_x) Δ₁ = Δt (A Tⁿ + S + b),  (C − θΔt A_y) Δ₂ = C Δ₁,
//!   (C − θΔt A_z) Δ₃ = C Δ₂,  T^{n+1} = Tⁿ + Δ₃,
//! with A = A_x + A_y + A_z the conductance operator (including surface terms). θ = ½
//! (default) is Crank–Nicolson, second order in time; θ ∈ [½, 1] is unconditionally
//! stable. Summing the three equations shows that Σ C Δ₃ V equals the boundary and source
//! terms exactly (interior fluxes cancel), so the scheme conserves heat to round-off; the
//! boundary energy is accumulated from exactly those terms.
//!
//! Non-linearity (k(T), Cp(T), radiation): Picard iteration inside the step. The
//! coefficients are evaluated at T* = Tⁿ + θ (T^{n+1} − Tⁿ) of the current iterate
//! (k, ε and the radiative coefficient), the heat capacity as the chord
//! ∫_{Tⁿ}^{T^{n+1}} Cp dT / ΔT (so that the converged step conserves the exact heat
//! content ∫ρCp dT); the first iterate is extrapolated from the previous step. The
//! accuracy check: iterate until max |T^{n+1}_{(m+1)} − T^{n+1}_{(m)}| < `picard_tol`;
//! a step that does not converge in `max_iterations` is an error and T is left unchanged
//! (retry with a smaller Δt). Linear problems (constant k and Cp, no radiation) take one
//! pass.
//!
//! Surfaces: every face of a matter cell that borders vacuum gets `surface`, every face on
//! the domain box gets `domain[face]`. Fixed T is imposed at the face (half-cell
//! conductance 2k/Δx), convection h(T − T∞) and radiation εσ(T⁴ − T∞⁴) in series with the
//! half cell; radiation is linearised as h_r = εσ(T*² + T∞²)(T* + T∞) at the cell value
//! of the iterate, so at convergence the flux is εσ(T*⁴ − T∞⁴) exactly.
//!
//! The accuracy check is tested (`tests/thermal_adi.rs`, graphite at steps 1.25e3–1e4× the
//! explicit limit): the tolerance 1e-3 K moves the result by 8.5e-6 K against a 9e-3 K
//! time error, and the time error falls at second order (1.97, 2.01).
//!
//! One Picard pass is two passes over memory (a light scan of the materials per plane
//! comes first in a step): (1) per run of 8 z planes, in parallel, per plane: the iterate
//! (read in place, or extrapolated into a plane buffer on a step's first pass),
//! k, C and the surface resistance (k of three consecutive planes kept in a rolling
//! window, so the coefficients need no pass of their own; on a step's first pass also the
//! input check), the face conductances (harmonic means; the z faces kept for the z sweep),
//! the right-hand side, per band of 32 rows the x sweep on the band transposed into
//! per-thread buffers (8 × 8 tiles, AVX2 4 × 4 register blocks; a band's buffers stay in
//! L2, a whole plane's did not) and the y sweep's forward elimination of those rows, then
//! the y sweep's back substitution in place; (2) per run of 4 y
//! rows, in parallel: the z sweep, the new iterate Tⁿ + Δ₃ and its change, and when the
//! step has a single pass (linear problems, or `max_iterations` = 1) its acceptance
//! (T and ∫Cp dT stored, the heat-content change summed) in the same loop; Picard steps
//! accept in a third pass once converged. Between Picard passes the next iterate is the
//! last pass's field (ω = 1: the arrays are swapped, no pass over memory) or relaxed
//! towards it (a pass). Tables with uniform knots are looked up with one 32-byte record
//! (t, v, slope, ∫) per knot, one load per vector lane; ∫Cp dT at Tⁿ is carried per cell
//! (h_old, written by the acceptance) and read by the chord heat capacity, which so
//! costs two table lookups per cell and pass (k at T*, ∫Cp dT at the iterate), and the
//! acceptance one (∫Cp dT at the new field). Every
//! sweep solves its lines with the Thomas algorithm interleaved (the lines of one position
//! contiguous, so the recurrence runs over vector lanes; AVX2 when the CPU has it, without
//! fused multiply-add, so the bits are those of the baseline build). Grids under 2¹⁵
//! cells run on one thread. No reduction depends on the thread count (per-plane and
//! per-row sums combined in order).

use super::{check_cells, ThermalProps, Uniform, VACUUM};
use crate::grid::{Boundary, Grid};
use crate::material::{Material, Prop};
use crate::simd::{avx2_dispatch, use_avx2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Entry points of the slab-distributed conduction (`parallel::conduction`).
pub(crate) mod slab;

/// Stefan–Boltzmann constant (W/m²/K⁴), CODATA 2018 (exact).
pub const STEFAN_BOLTZMANN: f64 = 5.670374419e-8;

/// A thermal condition on a surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum BoundaryCondition {
    /// No heat flux.
    Insulated,
    /// Face held at temperature `t` (K).
    Fixed { t: f64 },
    /// Flux out h (T_face − T∞): `h` (W/m²/K), `t_inf` (K).
    Convective { h: f64, t_inf: f64 },
    /// Flux out εσ(T⁴ − T∞⁴): `emissivity` None takes the material's ε(T), `t_inf` (K).
    Radiative { emissivity: Option<f64>, t_inf: f64 },
}

impl BoundaryCondition {
    fn check(&self, what: &str) -> Result<(), String> {
        let bad = |s: String| Err(format!("thermal {what} condition: {s}"));
        match *self {
            BoundaryCondition::Insulated => Ok(()),
            BoundaryCondition::Fixed { t } if !(t > 0.0 && t.is_finite()) => bad(format!("fixed temperature {t} K must be > 0")),
            BoundaryCondition::Convective { h, t_inf } if !(h >= 0.0 && h.is_finite()) || !(t_inf > 0.0 && t_inf.is_finite()) => {
                bad(format!("convective h = {h} W/m²/K must be ≥ 0 and T∞ = {t_inf} K > 0"))
            }
            BoundaryCondition::Radiative { emissivity, t_inf } => {
                if let Some(e) = emissivity {
                    if !(0.0..=1.0).contains(&e) {
                        return bad(format!("emissivity {e} must be in [0, 1]"));
                    }
                }
                if !(t_inf >= 0.0 && t_inf.is_finite()) {
                    return bad(format!("ambient temperature {t_inf} K must be ≥ 0"));
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
    /// Ambient (or imposed) temperature (K).
    pub(crate) fn ambient(&self) -> f64 {
        match *self {
            BoundaryCondition::Insulated => 0.0,
            BoundaryCondition::Fixed { t } => t,
            BoundaryCondition::Convective { t_inf, .. } | BoundaryCondition::Radiative { t_inf, .. } => t_inf,
        }
    }
    /// Surface resistance 1/h (m²K/W) at the cell temperature `ts` with material
    /// emissivity `eps_mat`: 0 for fixed T, ∞ for insulated.
    #[inline]
    pub(crate) fn resistance(&self, ts: f64, eps_mat: f64) -> f64 {
        match *self {
            BoundaryCondition::Insulated => f64::INFINITY,
            BoundaryCondition::Fixed { .. } => 0.0,
            BoundaryCondition::Convective { h, .. } => 1.0 / h,
            BoundaryCondition::Radiative { emissivity, t_inf } => {
                let e = emissivity.unwrap_or(eps_mat);
                let ts = ts.max(0.0);
                1.0 / (e * STEFAN_BOLTZMANN * (ts * ts + t_inf * t_inf) * (ts + t_inf))
            }
        }
    }
    fn is_radiative(&self) -> bool {
        matches!(self, BoundaryCondition::Radiative { .. })
    }
}

/// Conductance per volume (W/m³/K) between a cell centre and the ambient through the half
/// cell (2k/Δx) in series with the surface resistance `r`: 2k / (Δx (2k r + Δx)).
#[inline]
fn surface_g(k: f64, r: f64, dx: f64) -> f64 {
    if k == 0.0 || r == f64::INFINITY {
        0.0
    } else {
        2.0 * k / (dx * (2.0 * k * r + dx))
    }
}

/// Parameters of the conduction solver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalParams {
    /// Condition on every matter-cell face adjacent to vacuum (the body's own surface).
    pub surface: BoundaryCondition,
    /// Conditions on the domain faces −x, +x, −y, +y, −z, +z (matter cells touching them).
    pub domain: [BoundaryCondition; 6],
    /// Implicitness θ ∈ [½, 1]; default ½ (Crank–Nicolson Douglas–Gunn, 2nd order).
    pub theta: f64,
    /// Picard tolerance on max |ΔT| between iterates (K); default 1e-3 K.
    pub picard_tol: f64,
    /// Most Picard passes per step; default 20. With 1 the step is linearised (coefficients
    /// at the extrapolated state) and accepted whatever the change.
    pub max_iterations: usize,
}

impl ThermalParams {
    /// The same condition on every surface and domain face, default numerics.
    pub fn uniform(bc: BoundaryCondition) -> Self {
        ThermalParams { surface: bc, domain: [bc; 6], theta: 0.5, picard_tol: 1e-3, max_iterations: 20 }
    }
}

/// What one step did. Energies in J over the whole grid.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StepInfo {
    /// Picard passes taken.
    pub iterations: usize,
    /// max |ΔT| between the last two iterates (K) (for one pass: against the extrapolated guess).
    pub picard_change: f64,
    /// Change of the heat content Σ ρ V ∫Cp dT (J).
    pub heat_change: f64,
    /// Heat that left through surfaces and domain faces (J, positive out).
    pub boundary_loss: f64,
    /// Heat added by the volumetric source (J).
    pub source_energy: f64,
    /// heat_change − (source_energy − boundary_loss) (J): round-off for a linear problem,
    /// the Picard residual otherwise.
    pub balance_residual: f64,
    /// Largest temperature after the step (K).
    pub max_temperature: f64,
}

/// Summary of [`Conduction::advance`]; energies in J.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AdvanceInfo {
    /// Accepted steps.
    pub steps: usize,
    /// Steps refused (Picard not converged) and retried shorter.
    pub rejected: usize,
    /// Picard passes summed over the accepted steps.
    pub iterations: usize,
    pub heat_change: f64,
    pub boundary_loss: f64,
    pub source_energy: f64,
    pub balance_residual: f64,
    pub max_temperature: f64,
    /// Length of the last accepted step (s).
    pub last_dt: f64,
}

/// A raw pointer shared between rayon tasks that write disjoint cells.
#[derive(Clone, Copy)]
struct SyncPtr(*mut f64);
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}

/// Harmonic-mean face conductance per volume (W/m³/K) between cells of conductivity `ka`
/// and `kb`: 2 ka kb / (ka + kb) / Δx² (`inv_dx2` = 1/Δx²), the exact series resistance of
/// the two half cells; 0 when either is 0 (vacuum).
#[inline(always)]
pub(crate) fn harmonic_g(ka: f64, kb: f64, inv_dx2: f64) -> f64 {
    let s = ka + kb;
    // a plain select (not f64::max, whose NaN rule does not vectorise well)
    let den = if s > f64::MIN_POSITIVE { s } else { f64::MIN_POSITIVE };
    2.0 * ka * kb / den * inv_dx2
}

/// Work space of one task (kept per thread between steps: no allocation per step).
#[derive(Default)]
struct Scratch {
    /// Thomas forward coefficients, n × m.
    cp: Vec<f64>,
    /// Boundary conductance of one position (m), and m zeros.
    brow: Vec<f64>,
    zero: Vec<f64>,
    /// The solution at the previous position of the back substitution (m).
    xprev: Vec<f64>,
    /// Per-lane max |new − guess| of the last sweep (m), so that loop vectorises.
    chg: Vec<f64>,
    /// One band of rows of the plane pass ([`X_BAND`] rows × nx): the x-face conductances,
    /// rows contiguous; the x-face conductance, residual, heat capacity and body-surface
    /// conductance along x transposed (the band's rows of one x position contiguous).
    /// Plane buffers (nx ny): the y-face conductance and body-surface conductance along y.
    /// One row (nx) of the residual.
    gxr: Vec<f64>,
    gx_t: Vec<f64>,
    r_t: Vec<f64>,
    cap_t: Vec<f64>,
    gy: Vec<f64>,
    bx_t: Vec<f64>,
    by: Vec<f64>,
    acc: Vec<f64>,
    /// The y sweep's forward coefficients (nx ny), the terms of the x sweep's Σ B Δ₁
    /// (position-major, nx ny).
    cpy: Vec<f64>,
    exb: Vec<f64>,
    /// Rolling window of the plane pass: k, the iterate and the surface resistance of
    /// three consecutive planes (plane p in slot p mod 3, nx ny each).
    kr: Vec<f64>,
    gr: Vec<f64>,
    rr: Vec<f64>,
    /// This plane's domain-face conductances: −x, +x (ny), −y, +y (nx), −z, +z (nx ny).
    fl: [Vec<f64>; 6],
    /// z sweep, per lane (m): the iterate at one position, and the acceptance's partial
    /// sums ρ ΔH, min T, max T.
    glane: Vec<f64>,
    dhl: Vec<f64>,
    lol: Vec<f64>,
    hil: Vec<f64>,
}

fn grow(v: &mut Vec<f64>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Run `f` with this thread's scratch (the closures never nest, so the borrow is unique).
fn with_scratch<R>(f: impl FnOnce(&mut Scratch) -> R) -> R {
    SCRATCH.with(|s| f(&mut s.borrow_mut()))
}

/// The lines of one sweep solved together by the Thomas algorithm, interleaved: line `l`
/// at position `p` is at offset `p ps + l` of `g`, `cap` and `d` (and `p bs + l` of `bnd`),
/// so the `m` lines of a position are contiguous and every loop runs over contiguous lanes.
/// Row p:  −τ g_{p−1} x_{p−1} + (C_p + τ (g_{p−1} + g_p + B_p)) x_p − τ g_p x_{p+1} = r_p,
/// τ = θΔt, g_p the conductance of the face to p + 1 (not read at the last position), B_p
/// the boundary conductance: `bnd` (body surfaces, None: 0) plus `edge_lo` at p = 0 and
/// `edge_hi` at p = n − 1; r_p = C_p d_p if `MUL`, else d_p. The solution of each position
/// is handed to `fin` ([`Finish`]), which stores it in `d` and may do more. Returns (Σ B x,
/// the boundary part of the energy balance; the largest per-lane change `fin` recorded);
/// with `prod` and an in-place `fin`, the terms of Σ B x are stored ([`back_in_place`]).
///
/// Safety: every offset used must be valid for its pointer, and no other thread may touch
/// the cells of `d` during the call.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn solve_lines<const MUL: bool, F: Finish>(
    n: usize,
    m: usize,
    ps: usize,
    tdt: f64,
    g: *const f64,
    cap: *const f64,
    bnd: Option<(*const f64, usize)>,
    edge_lo: &[f64],
    edge_hi: &[f64],
    d: *mut f64,
    fin: &mut F,
    s: &mut Scratch,
    prod: Option<(*mut f64, usize)>,
) -> (f64, f64) {
    use std::slice::from_raw_parts_mut as slm;
    if n == 0 || m == 0 {
        return (0.0, 0.0);
    }
    grow(&mut s.cp, n * m);
    grow(&mut s.brow, m);
    grow(&mut s.xprev, m);
    grow(&mut s.chg, m);
    if s.zero.len() < m {
        s.zero = vec![0.0; m];
    }
    let (cp, brow, zero) = (&mut s.cp[..n * m], &mut s.brow[..m], &s.zero[..m]);
    let (edge_lo, edge_hi) = (&edge_lo[..m], &edge_hi[..m]);
    for p in 0..n {
        forward_pos::<MUL>(p, n, m, ps, tdt, g, cap, bnd, edge_lo, edge_hi, d, cp, brow, zero);
    }
    if F::IN_PLACE {
        return (back_in_place(n, m, ps, d, cp, bnd, edge_lo, edge_hi, prod), 0.0);
    }
    // back substitution, Σ B x, and for the last sweep x := Tⁿ + x with the change
    let xprev = &mut s.xprev[..m];
    let chg = &mut s.chg[..m];
    chg.fill(0.0);
    let mut e = 0.0;
    for p in (0..n).rev() {
        let x = slm(d.add(p * ps), m);
        if p + 1 < n {
            back_row(x, &cp[p * m..(p + 1) * m], xprev);
        } else {
            xprev.copy_from_slice(x);
        }
        if p == 0 || p + 1 == n || bnd.is_some() {
            for l in 0..m {
                e += boundary_at(p, n, l, bnd, edge_lo, edge_hi) * xprev[l];
            }
        }
        fin.row(p, xprev, x, chg);
    }
    let change = chg.iter().fold(0.0f64, |c, &a| nan_max(c, a));
    (e, change)
}

/// Position `p` of the forward elimination of [`solve_lines`] (same arguments; `cp` holds
/// the n × m forward coefficients, `brow` and `zero` m values of scratch and zeros).
///
/// Safety: as [`solve_lines`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn forward_pos<const MUL: bool>(
    p: usize,
    n: usize,
    m: usize,
    ps: usize,
    tdt: f64,
    g: *const f64,
    cap: *const f64,
    bnd: Option<(*const f64, usize)>,
    edge_lo: &[f64],
    edge_hi: &[f64],
    d: *mut f64,
    cp: &mut [f64],
    brow: &mut [f64],
    zero: &[f64],
) {
    use std::slice::{from_raw_parts as sl, from_raw_parts_mut as slm};
    let (brow, zero) = (&mut brow[..m], &zero[..m]);
    let glo = if p > 0 { sl(g.add((p - 1) * ps), m) } else { zero };
    let ghi = if p + 1 < n { sl(g.add(p * ps), m) } else { zero };
    let cc = sl(cap.add(p * ps), m);
    let bb: &[f64] = if p == 0 || p + 1 == n || bnd.is_some() {
        match bnd {
            Some((b, bs)) => brow.copy_from_slice(sl(b.add(p * bs), m)),
            None => brow.fill(0.0),
        }
        if p == 0 {
            for l in 0..m {
                brow[l] += edge_lo[l];
            }
        }
        if p + 1 == n {
            for l in 0..m {
                brow[l] += edge_hi[l];
            }
        }
        brow
    } else {
        zero
    };
    let (prev, cur) = cp.split_at_mut(p * m);
    let cur = &mut cur[..m];
    let (cprev, dprev) = if p > 0 { (&prev[(p - 1) * m..], sl(d.add((p - 1) * ps), m)) } else { (zero, zero) };
    let dd = slm(d.add(p * ps), m);
    forward_row::<MUL>(tdt, glo, ghi, cc, bb, cprev, dprev, cur, dd);
}

/// The boundary conductance B of lane `l` at position `p` of [`solve_lines`]'s lines.
///
/// Safety: as [`solve_lines`].
#[inline(always)]
unsafe fn boundary_at(p: usize, n: usize, l: usize, bnd: Option<(*const f64, usize)>, edge_lo: &[f64], edge_hi: &[f64]) -> f64 {
    let mut b = match bnd {
        Some((bp, bs)) => *bp.add(p * bs + l),
        None => 0.0,
    };
    if p == 0 {
        b += edge_lo[l];
    }
    if p + 1 == n {
        b += edge_hi[l];
    }
    b
}

/// The back substitution of [`solve_lines`] in place (after [`forward_pos`] of every
/// position): returns Σ B x summed position n − 1 first, lanes in order; with `prod`
/// (pointer, position stride) each B x is stored there instead (at p stride + l) and 0 is
/// returned, so that the caller can sum the terms of lanes solved apart in that order.
///
/// Safety: as [`solve_lines`], and `prod` valid for every boundary position.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn back_in_place(n: usize, m: usize, ps: usize, d: *mut f64, cp: &[f64], bnd: Option<(*const f64, usize)>, edge_lo: &[f64], edge_hi: &[f64], prod: Option<(*mut f64, usize)>) -> f64 {
    use std::slice::{from_raw_parts as sl, from_raw_parts_mut as slm};
    let mut e = 0.0;
    for p in (0..n).rev() {
        let x = slm(d.add(p * ps), m);
        // the solution of position p + 1 is already in place
        if p + 1 < n {
            let (c, xn) = (&cp[p * m..(p + 1) * m], sl(d.add((p + 1) * ps), m));
            for l in 0..m {
                x[l] -= c[l] * xn[l];
            }
        }
        if p == 0 || p + 1 == n || bnd.is_some() {
            match prod {
                Some((q, qs)) => {
                    for l in 0..m {
                        *q.add(p * qs + l) = boundary_at(p, n, l, bnd, edge_lo, edge_hi) * x[l];
                    }
                }
                None => {
                    for l in 0..m {
                        e += boundary_at(p, n, l, bnd, edge_lo, edge_hi) * x[l];
                    }
                }
            }
        }
    }
    e
}

/// What the back substitution of [`solve_lines`] does with the solution of each position
/// (a trait with inlined methods, not a closure, so that it is compiled into the sweep
/// with the sweep's target features).
trait Finish {
    /// The solution is only stored: the back substitution then runs in place.
    const IN_PLACE: bool = false;
    /// Position `p`: `xp` its solution, `x` its place in the work array, `chg` the
    /// per-lane change (for the z sweep).
    fn row(&mut self, p: usize, xp: &[f64], x: &mut [f64], chg: &mut [f64]);
}

/// Store the solution (the x and y sweeps).
struct Store;

impl Finish for Store {
    const IN_PLACE: bool = true;
    #[inline(always)]
    fn row(&mut self, _: usize, xp: &[f64], x: &mut [f64], _: &mut [f64]) {
        x.copy_from_slice(xp);
    }
}

/// One position of the last sweep: x := Tⁿ + Δ₃ (`t0 + xp`), and the per-lane max of
/// |x − guess| in `chg` (a NaN sticks). Slice arguments, so the loop vectorises.
#[inline(always)]
fn finish_row(t0: &[f64], g: &[f64], xp: &[f64], x: &mut [f64], chg: &mut [f64]) {
    let m = x.len();
    let (t0, g, xp, chg) = (&t0[..m], &g[..m], &xp[..m], &mut chg[..m]);
    for l in 0..m {
        let v = t0[l] + xp[l];
        x[l] = v;
        let a = (v - g[l]).abs();
        chg[l] = if (a > chg[l]) | a.is_nan() { a } else { chg[l] };
    }
}

/// One position of the back substitution over contiguous lanes: xp := x − c xp (slice
/// arguments, so the loop vectorises).
#[inline(always)]
fn back_row(x: &[f64], c: &[f64], xp: &mut [f64]) {
    let m = xp.len();
    let (x, c) = (&x[..m], &c[..m]);
    for l in 0..m {
        xp[l] = x[l] - c[l] * xp[l];
    }
}

/// [`finish_row`] four lanes at a time with a blend for the change (the compiler's form
/// of the select is a masked store, slow on some cores): the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn finish_row_avx2(t0: &[f64], g: &[f64], xp: &[f64], x: &mut [f64], chg: &mut [f64]) {
    use std::arch::x86_64::*;
    let m = x.len();
    let (t0, g, xp, chg) = (&t0[..m], &g[..m], &xp[..m], &mut chg[..m]);
    let m4 = m - m % 4;
    let sign = _mm256_set1_pd(-0.0);
    for l in (0..m4).step_by(4) {
        let v = _mm256_add_pd(_mm256_loadu_pd(t0.as_ptr().add(l)), _mm256_loadu_pd(xp.as_ptr().add(l)));
        _mm256_storeu_pd(x.as_mut_ptr().add(l), v);
        let a = _mm256_andnot_pd(sign, _mm256_sub_pd(v, _mm256_loadu_pd(g.as_ptr().add(l))));
        let c = _mm256_loadu_pd(chg.as_ptr().add(l));
        // (a > c) | a is NaN
        let take = _mm256_or_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(a, c), _mm256_cmp_pd::<_CMP_UNORD_Q>(a, a));
        _mm256_storeu_pd(chg.as_mut_ptr().add(l), _mm256_blendv_pd(c, a, take));
    }
    finish_row(&t0[m4..], &g[m4..], &xp[m4..], &mut x[m4..], &mut chg[m4..]);
}

/// The z sweep's finish of one position for an extrapolated iterate, in one loop four
/// lanes at a time: g = [`extrapolate`](t0, t_old, f), x := t0 + xp, chg := max(chg,
/// |x − g|) (a NaN sticks), and with `first` t_old := t0, with `guess` guess := g. The
/// same operations per lane as the iterate loop, [`finish_row_avx2`] and the stores of
/// [`ZFinish::row`], so the same bits, without the iterate's round trip through memory.
///
/// Safety: AVX2; `t_old` (read before it is written, lane by lane) and `guess` valid for
/// `x.len()` values and not overlapping the slices.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn finish_extrapolated_avx2(t0: &[f64], t_old: *mut f64, f: f64, xp: &[f64], x: &mut [f64], chg: &mut [f64], first: bool, guess: Option<*mut f64>) {
    use std::arch::x86_64::*;
    let m = x.len();
    let (t0, xp, chg) = (&t0[..m], &xp[..m], &mut chg[..m]);
    let m4 = m - m % 4;
    let (sign, half, fv) = (_mm256_set1_pd(-0.0), _mm256_set1_pd(0.5), _mm256_set1_pd(f));
    for l in (0..m4).step_by(4) {
        let a = _mm256_loadu_pd(t0.as_ptr().add(l));
        // extrapolate(): max_pd(x, h) = x > h ? x : h, as its select
        let tp = _mm256_loadu_pd(t_old.add(l));
        let g = _mm256_max_pd(_mm256_add_pd(a, _mm256_mul_pd(fv, _mm256_sub_pd(a, tp))), _mm256_mul_pd(half, a));
        let v = _mm256_add_pd(a, _mm256_loadu_pd(xp.as_ptr().add(l)));
        _mm256_storeu_pd(x.as_mut_ptr().add(l), v);
        let d = _mm256_andnot_pd(sign, _mm256_sub_pd(v, g));
        let c = _mm256_loadu_pd(chg.as_ptr().add(l));
        let take = _mm256_or_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(d, c), _mm256_cmp_pd::<_CMP_UNORD_Q>(d, d));
        _mm256_storeu_pd(chg.as_mut_ptr().add(l), _mm256_blendv_pd(c, d, take));
        if first {
            _mm256_storeu_pd(t_old.add(l), a);
        }
        if let Some(gp) = guess {
            _mm256_storeu_pd(gp.add(l), g);
        }
    }
    for l in m4..m {
        let g = extrapolate(t0[l], *t_old.add(l), f);
        let v = t0[l] + xp[l];
        x[l] = v;
        let d = (v - g).abs();
        chg[l] = if (d > chg[l]) | d.is_nan() { d } else { chg[l] };
        if first {
            *t_old.add(l) = t0[l];
        }
        if let Some(gp) = guess {
            *gp.add(l) = g;
        }
    }
}

/// max(a, b) where a NaN wins (f64::max drops it): a non-finite change must be seen.
#[inline(always)]
fn nan_max(a: f64, b: f64) -> f64 {
    if b > a || b.is_nan() {
        b
    } else {
        a
    }
}

/// One position of the Thomas forward elimination over contiguous lanes.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn forward_row<const MUL: bool>(tdt: f64, glo: &[f64], ghi: &[f64], cc: &[f64], bb: &[f64], cprev: &[f64], dprev: &[f64], cp: &mut [f64], d: &mut [f64]) {
    let m = d.len();
    let (glo, ghi, cc, bb, cprev, dprev, cp) = (&glo[..m], &ghi[..m], &cc[..m], &bb[..m], &cprev[..m], &dprev[..m], &mut cp[..m]);
    for l in 0..m {
        let a = -tdt * glo[l];
        let c = -tdt * ghi[l];
        let b = cc[l] + tdt * (glo[l] + ghi[l] + bb[l]);
        let inv = 1.0 / (b - a * cprev[l]);
        cp[l] = c * inv;
        let r = if MUL { d[l] * cc[l] } else { d[l] };
        d[l] = (r - a * dprev[l]) * inv;
    }
}

/// The transpose of an `na` × `nb` plane, `dst[i nb + j] = src[j na + i]`
/// (i < na, j < nb), in 8 × 8 tiles so that both sides touch whole cache lines; with
/// `AVX` (only in the AVX2 kernels) and sides divisible by 4, in 4 × 4 register blocks.
#[inline(always)]
fn transpose_plane<const AVX: bool>(src: &[f64], dst: &mut [f64], na: usize, nb: usize) {
    const B: usize = 8;
    let (src, dst) = (&src[..na * nb], &mut dst[..na * nb]);
    #[cfg(target_arch = "x86_64")]
    if AVX && na % 4 == 0 && nb % 4 == 0 {
        // SAFETY: AVX is set only in the kernels that run after the AVX2 check
        unsafe { transpose_plane_avx2(src, dst, na, nb) };
        return;
    }
    for j0 in (0..nb).step_by(B) {
        let j1 = (j0 + B).min(nb);
        for i0 in (0..na).step_by(B) {
            let i1 = (i0 + B).min(na);
            for i in i0..i1 {
                for j in j0..j1 {
                    // SAFETY: i < na and j < nb, so both offsets are below na nb
                    unsafe { *dst.get_unchecked_mut(i * nb + j) = *src.get_unchecked(j * na + i) };
                }
            }
        }
    }
}

/// [`transpose_plane`] for sides divisible by 4: 4 × 4 blocks transposed in registers
/// (128-bit loads joined by `vinsertf128`, then unpacked; no `vperm2f128`, which is 8 µops
/// on Zen 1).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn transpose_plane_avx2(src: &[f64], dst: &mut [f64], na: usize, nb: usize) {
    use std::arch::x86_64::*;
    debug_assert!(src.len() >= na * nb && dst.len() >= na * nb && na % 4 == 0 && nb % 4 == 0);
    let (sp, dp) = (src.as_ptr(), dst.as_mut_ptr());
    // rows q and q + 2 of a block, columns h, h + 1: (r_q[h], r_q[h+1] | r_{q+2}[h], r_{q+2}[h+1])
    // (a macro, not a closure, so that the intrinsics compile with this function's features)
    macro_rules! pair {
        ($p:expr, $q:expr) => {
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd($p)), _mm_loadu_pd($q))
        };
    }
    for j in (0..nb).step_by(4) {
        for i in (0..na).step_by(4) {
            // rows j..j+4 of the source, columns i..i+4
            let r: [*const f64; 4] = std::array::from_fn(|q| sp.add((j + q) * na + i));
            let a = pair!(r[0], r[2]);
            let b = pair!(r[1], r[3]);
            let c = pair!(r[0].add(2), r[2].add(2));
            let d = pair!(r[1].add(2), r[3].add(2));
            _mm256_storeu_pd(dp.add(i * nb + j), _mm256_unpacklo_pd(a, b));
            _mm256_storeu_pd(dp.add((i + 1) * nb + j), _mm256_unpackhi_pd(a, b));
            _mm256_storeu_pd(dp.add((i + 2) * nb + j), _mm256_unpacklo_pd(c, d));
            _mm256_storeu_pd(dp.add((i + 3) * nb + j), _mm256_unpackhi_pd(c, d));
        }
    }
}

/// Where a pass takes its iterate T⁽ᵐ⁾, the state the coefficients are evaluated at.
#[derive(Clone, Copy)]
enum Iterate<'a> {
    /// T⁽ᵐ⁾ = Tⁿ (a step's first pass without history).
    Start,
    /// T⁽ᵐ⁾ = Tⁿ + f (Tⁿ − Tⁿ⁻¹), at least Tⁿ/2 (first pass; `t_prev` = Tⁿ⁻¹).
    Extrapolate { t_prev: &'a [f64], f: f64 },
    /// T⁽ᵐ⁾ from the array (later Picard passes, relaxed before the pass).
    Array(&'a [f64]),
}

/// The extrapolated first iterate Tⁿ + f (Tⁿ − Tⁿ⁻¹), at least Tⁿ/2 (a plain select, so
/// the loops vectorise).
#[inline(always)]
fn extrapolate(t: f64, t_prev: f64, f: f64) -> f64 {
    let x = t + f * (t - t_prev);
    let half = 0.5 * t;
    if x > half {
        x
    } else {
        half
    }
}

/// Per plane, from the materials alone (before the pass).
#[derive(Clone, Copy, Debug, Default)]
struct PlaneInfo {
    /// The one material of every cell of the plane (none: mixed or with vacuum).
    one: Option<u16>,
    /// `one`, with uniform k and Cp tables: the branch-free kernels.
    fast: bool,
    /// Vacuum present, a non-linear material present, a material index out of range,
    /// materials unchanged since the last step.
    vacuum: bool,
    nonlinear: bool,
    bad_index: bool,
    same_mat: bool,
}

/// Everything the plane pass reads, for one Picard pass, and where it writes what the
/// z sweep needs besides Δ₂.
struct PassCtx<'a> {
    n: [usize; 3],
    dx: [f64; 3],
    inv_dx2: [f64; 3],
    dt: f64,
    tdt: f64,
    theta: f64,
    /// Tⁿ (unchanged during the plane pass).
    t: &'a [f64],
    rho: &'a [f64],
    /// ∫Cp dT at Tⁿ.
    h: &'a [f64],
    mat: &'a [u16],
    source: Option<&'a [f64]>,
    props: &'a [ThermalProps],
    info: &'a [PlaneInfo],
    iterate: Iterate<'a>,
    /// Check the input cells (a step's first pass).
    check: bool,
    /// `h` holds ∫Cp dT at Tⁿ on every plane (the serial solver carries it from the last
    /// step's acceptance or [`Conduction::restart`]), so the chord reads it instead of
    /// evaluating the table at Tⁿ (the same bits); the slab solver does not.
    carry_h: bool,
    domain: [BoundaryCondition; 6],
    sbc: BoundaryCondition,
    amb: [f64; 6],
    samb: f64,
    /// Body surfaces present (vacuum next to matter, non-insulated surface condition).
    surface: bool,
    has_vacuum: bool,
    /// The six domain-face arrays (each plane writes its own entries).
    face_out: [SyncPtr; 6],
    /// Whole-grid k and surface resistance, written per plane when `surface` (the z sweep
    /// finds the body surfaces along z from them).
    k_out: SyncPtr,
    rs_out: SyncPtr,
}

/// Per-plane results of the plane pass: Σ G (T − T_amb) over boundary faces, Σ S, and
/// Σ B Δ of the x and y sweeps (per volume).
type PlaneSums = [f64; 4];

/// Per-plane results of the plane pass: its sums, and with the input check whether a cell
/// is bad and whether Tⁿ equals the field the last step returned.
#[derive(Clone, Copy, Debug, Default)]
struct PlaneOut {
    sums: PlaneSums,
    bad: bool,
    same: bool,
}

/// Residual and the x and y sweeps of plane `kk`, in `w` (this plane, nx ny): on return
/// `w` holds Δ₂ and `gz` (this plane) the conductances of the faces to plane kk + 1.
/// `gz_below`: those of plane kk − 1 if already computed (else they are computed here).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn plane_pass_impl<const AVX: bool>(
    cx: &PassCtx,
    kk: usize,
    kpb: Option<&[f64]>,
    kp: &[f64],
    kpa: Option<&[f64]>,
    rsp: &[f64],
    capp: &[f64],
    fl: &[Vec<f64>; 6],
    w: &mut [f64],
    gz: &mut [f64],
    gz_below: Option<&[f64]>,
    s: &mut Scratch,
) -> PlaneSums {
    let [nx, ny, nz] = cx.n;
    let pl = nx * ny;
    let o = kk * pl;
    let band = nx * X_BAND.min(ny);
    for v in [&mut s.gx_t, &mut s.r_t, &mut s.cap_t, &mut s.gxr] {
        grow(v, band);
    }
    for v in [&mut s.gy, &mut s.cpy, &mut s.exb] {
        grow(v, pl);
    }
    grow(&mut s.acc, nx);
    grow(&mut s.brow, nx);
    if s.zero.len() < nx {
        s.zero = vec![0.0; nx];
    }
    if cx.surface {
        grow(&mut s.bx_t, band);
        grow(&mut s.by, pl);
    }
    let t = cx.t;
    let tdt = cx.tdt;
    let [i0, i1, i2] = cx.inv_dx2;
    let (mut lsum, mut ssum) = (0.0, 0.0);
    let by = if cx.surface { Some((s.by.as_ptr(), nx)) } else { None };
    for j0 in (0..ny).step_by(X_BAND) {
    let jb = X_BAND.min(ny - j0);
    for j in j0..j0 + jb {
        let r = o + nx * j;
        let kc = &kp[nx * j..nx * j + nx];
        let tc = &t[r..r + nx];
        let acc = &mut s.acc[..nx];
        // x faces (band rows) and fluxes
        let gxr = &mut s.gxr[nx * (j - j0)..nx * (j - j0) + nx];
        for i in 0..nx - 1 {
            let g = harmonic_g(kc[i], kc[i + 1], i0);
            gxr[i] = g;
            acc[i] = g * (tc[i + 1] - tc[i]);
        }
        gxr[nx - 1] = 0.0;
        acc[nx - 1] = 0.0;
        for i in 1..nx {
            acc[i] += gxr[i - 1] * (tc[i - 1] - tc[i]);
        }
        // y faces
        if j > 0 {
            let gyl = &s.gy[r - o - nx..r - o];
            let td = &t[r - nx..r];
            for i in 0..nx {
                acc[i] += gyl[i] * (td[i] - tc[i]);
            }
        }
        {
            let gyh = &mut s.gy[r - o..r - o + nx];
            if j + 1 < ny {
                let ku = &kp[nx * (j + 1)..nx * (j + 2)];
                let tu = &t[r + nx..r + 2 * nx];
                for i in 0..nx {
                    let g = harmonic_g(kc[i], ku[i], i1);
                    gyh[i] = g;
                    acc[i] += g * (tu[i] - tc[i]);
                }
            } else {
                gyh.fill(0.0);
            }
        }
        // z faces
        if let Some(kpb) = kpb {
            let tb = &t[r - pl..r - pl + nx];
            match gz_below {
                // the faces of the plane below, computed by this task (same arguments,
                // so the same bits)
                Some(gb) => {
                    let gzl = &gb[r - o..r - o + nx];
                    for i in 0..nx {
                        acc[i] += gzl[i] * (tb[i] - tc[i]);
                    }
                }
                None => {
                    let kb = &kpb[nx * j..nx * j + nx];
                    for i in 0..nx {
                        acc[i] += harmonic_g(kb[i], kc[i], i2) * (tb[i] - tc[i]);
                    }
                }
            }
        }
        {
            let gzh = &mut gz[r - o..r - o + nx];
            if let Some(kpa) = kpa {
                let ka = &kpa[nx * j..nx * j + nx];
                let ta = &t[r + pl..r + pl + nx];
                for i in 0..nx {
                    let g = harmonic_g(kc[i], ka[i], i2);
                    gzh[i] = g;
                    acc[i] += g * (ta[i] - tc[i]);
                }
            } else {
                gzh.fill(0.0);
            }
        }
        // domain faces
        let mut dom = |acc: &mut [f64], i: usize, gb: f64, amb: f64| {
            acc[i] += gb * (amb - tc[i]);
            lsum += gb * (tc[i] - amb);
        };
        dom(acc, 0, fl[0][j], cx.amb[0]);
        dom(acc, nx - 1, fl[1][j], cx.amb[1]);
        if j == 0 {
            for i in 0..nx {
                dom(acc, i, fl[2][i], cx.amb[2]);
            }
        }
        if j + 1 == ny {
            for i in 0..nx {
                dom(acc, i, fl[3][i], cx.amb[3]);
            }
        }
        if kk == 0 {
            for i in 0..nx {
                dom(acc, i, fl[4][i + nx * j], cx.amb[4]);
            }
        }
        if kk + 1 == nz {
            for i in 0..nx {
                dom(acc, i, fl[5][i + nx * j], cx.amb[5]);
            }
        }
        // body surfaces: faces of matter cells towards vacuum cells inside the domain
        if cx.surface {
            let rs = &rsp[nx * j..nx * j + nx];
            for i in 0..nx {
                let (mut bx, mut by) = (0.0, 0.0);
                let mut bz = 0.0;
                if kc[i] != 0.0 {
                    let c = nx * j + i;
                    let sg = |a: usize| surface_g(kc[i], rs[i], cx.dx[a]);
                    if i > 0 && kp[c - 1] == 0.0 {
                        bx += sg(0);
                    }
                    if i + 1 < nx && kp[c + 1] == 0.0 {
                        bx += sg(0);
                    }
                    if j > 0 && kp[c - nx] == 0.0 {
                        by += sg(1);
                    }
                    if j + 1 < ny && kp[c + nx] == 0.0 {
                        by += sg(1);
                    }
                    if kpb.is_some_and(|kb| kb[c] == 0.0) {
                        bz += sg(2);
                    }
                    if kpa.is_some_and(|ka| ka[c] == 0.0) {
                        bz += sg(2);
                    }
                    let b = bx + by + bz;
                    acc[i] += b * (cx.samb - tc[i]);
                    lsum += b * (tc[i] - cx.samb);
                }
                s.bx_t[i * jb + (j - j0)] = bx;
                s.by[j * nx + i] = by;
            }
        }
        // right-hand side Δt (A Tⁿ + S + b), into w (transposed for the x sweep below)
        let wr = &mut w[r - o..r - o + nx];
        if !cx.has_vacuum && cx.source.is_none() {
            // the common case as one vector loop (`+ 0.0`: the bits of the general loop)
            let acc = &acc[..nx];
            for i in 0..nx {
                wr[i] = cx.dt * (acc[i] + 0.0);
            }
            continue;
        }
        for i in 0..nx {
            let c = r + i;
            let vac = cx.has_vacuum && cx.mat[c] == VACUUM;
            let src = match cx.source {
                Some(sv) if !vac => sv[c],
                _ => 0.0,
            };
            ssum += src;
            wr[i] = if vac { 0.0 } else { cx.dt * (acc[i] + src) };
        }
    }
    // the x sweep of the band's rows (lines interleaved: the band's rows of one x
    // position contiguous), Δ₁ back into `w`, then the y sweep's forward elimination of
    // the band's rows (its lines are rows already)
    let bw = nx * jb;
    let rows = nx * j0..nx * j0 + bw;
    transpose_plane::<AVX>(&s.gxr[..bw], &mut s.gx_t[..bw], nx, jb);
    transpose_plane::<AVX>(&w[rows.clone()], &mut s.r_t[..bw], nx, jb);
    transpose_plane::<AVX>(&capp[rows.clone()], &mut s.cap_t[..bw], nx, jb);
    // SAFETY: all offsets are inside the band buffers (nx positions × jb lanes), the
    // plane buffers (ny positions × nx lanes) and `w`, this task's own plane.
    unsafe {
        let bx = if cx.surface { Some((s.bx_t.as_ptr(), jb)) } else { None };
        let (gx_t, cap_t, r_t) = (s.gx_t.as_ptr(), s.cap_t.as_ptr(), s.r_t.as_mut_ptr());
        let prod = Some((s.exb.as_mut_ptr().add(j0), ny));
        solve_lines::<false, _>(nx, jb, jb, tdt, gx_t, cap_t, bx, &fl[0][j0..], &fl[1][j0..], r_t, &mut Store, s, prod);
        transpose_plane::<AVX>(&s.r_t[..bw], &mut w[rows], jb, nx);
        for j in j0..j0 + jb {
            forward_pos::<true>(j, ny, nx, nx, tdt, s.gy.as_ptr(), capp.as_ptr(), by, &fl[2], &fl[3], w.as_mut_ptr(), &mut s.cpy[..pl], &mut s.brow[..nx], &s.zero[..nx]);
        }
    }
    }
    // Σ B Δ₁ of the x sweep in the order of one sweep over the whole plane (position
    // nx − 1 first, the lines in order), so the bits do not depend on the band size
    let mut ex = 0.0;
    for p in (0..nx).rev() {
        if p == 0 || p + 1 == nx || cx.surface {
            for &v in &s.exb[p * ny..(p + 1) * ny] {
                ex += v;
            }
        }
    }
    // SAFETY: as above
    let ey = unsafe { back_in_place(ny, nx, nx, w.as_mut_ptr(), &s.cpy[..pl], by, &fl[2], &fl[3], None) };
    [lsum, ssum, ex, ey]
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn plane_run_avx2(cx: &PassCtx, kk0: usize, w: &mut [f64], gz: &mut [f64], cap: &mut [f64], out: &mut [PlaneOut], s: &mut Scratch) {
    plane_run_impl::<true>(cx, kk0, w, gz, cap, out, s)
}

/// [`plane_run_impl`] on this thread's scratch, with AVX2 when `avx2`.
fn plane_run(cx: &PassCtx, kk0: usize, w: &mut [f64], gz: &mut [f64], cap: &mut [f64], out: &mut [PlaneOut], avx2: bool) {
    with_scratch(|s| {
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: the CPU has AVX2 (checked by the caller)
            return unsafe { plane_run_avx2(cx, kk0, w, gz, cap, out, s) };
        }
        let _ = avx2;
        plane_run_impl::<false>(cx, kk0, w, gz, cap, out, s)
    })
}

/// The plane pass of planes kk0 .. kk0 + `out.len()` (one task, in order; `w`, `gz`, `cap`
/// are those planes): per plane its coefficients, its domain faces, the residual and the
/// x and y sweeps. k is kept in a rolling window of three planes, so the z faces need no
/// separate coefficient pass over memory; the neighbour planes below the first and above
/// the last plane (other tasks') get k computed again here, by the same arithmetic, so
/// with the same bits.
#[inline(always)]
fn plane_run_impl<const AVX: bool>(cx: &PassCtx, kk0: usize, w: &mut [f64], gz: &mut [f64], cap: &mut [f64], out: &mut [PlaneOut], s: &mut Scratch) {
    use std::mem::take;
    let [nx, ny, nz] = cx.n;
    let pl = nx * ny;
    let nq = out.len();
    let (mut kr, mut gr, mut rr, mut fl) = (take(&mut s.kr), take(&mut s.gr), take(&mut s.rr), take(&mut s.fl));
    grow(&mut kr, 3 * pl);
    grow(&mut gr, 3 * pl);
    if cx.surface {
        grow(&mut rr, 3 * pl);
    }
    let slot = |p: usize| (p % 3) * pl..(p % 3 + 1) * pl;
    let rslot = |p: usize| if cx.surface { slot(p) } else { 0..0 };
    if kk0 > 0 {
        let p = kk0 - 1;
        plane_coef(cx, p, &mut kr[slot(p)], &mut gr[slot(p)], &mut rr[rslot(p)], None, AVX);
    }
    let (b, sm) = plane_coef(cx, kk0, &mut kr[slot(kk0)], &mut gr[slot(kk0)], &mut rr[rslot(kk0)], Some((&mut cap[..pl], &w[..pl])), AVX);
    out[0].bad = b;
    out[0].same = sm;
    for q in 0..nq {
        let kk = kk0 + q;
        if kk + 1 < nz {
            let p = kk + 1;
            if q + 1 < nq {
                let own = Some((&mut cap[(q + 1) * pl..(q + 2) * pl], &w[(q + 1) * pl..(q + 2) * pl]));
                let (b, sm) = plane_coef(cx, p, &mut kr[slot(p)], &mut gr[slot(p)], &mut rr[rslot(p)], own, AVX);
                out[q + 1].bad = b;
                out[q + 1].same = sm;
            } else {
                plane_coef(cx, p, &mut kr[slot(p)], &mut gr[slot(p)], &mut rr[rslot(p)], None, AVX);
            }
        }
        plane_faces(cx, kk, &kr[slot(kk)], iterate_plane(cx, kk, &gr[slot(kk)]), &mut fl);
        let kpb = if kk > 0 { Some(&kr[slot(kk - 1)]) } else { None };
        let kpa = if kk + 1 < nz { Some(&kr[slot(kk + 1)]) } else { None };
        let (done, rest) = gz.split_at_mut(q * pl);
        let below = if q > 0 { Some(&done[(q - 1) * pl..]) } else { None };
        let wq = &mut w[q * pl..(q + 1) * pl];
        out[q].sums = plane_pass_impl::<AVX>(cx, kk, kpb, &kr[slot(kk)], kpa, &rr[rslot(kk)], &cap[q * pl..(q + 1) * pl], &fl, wq, &mut rest[..pl], below, s);
        if cx.surface {
            // SAFETY: plane kk of the whole-grid k and resistance belongs to this task alone
            unsafe {
                std::ptr::copy_nonoverlapping(kr[slot(kk)].as_ptr(), cx.k_out.0.add(kk * pl), pl);
                std::ptr::copy_nonoverlapping(rr[slot(kk)].as_ptr(), cx.rs_out.0.add(kk * pl), pl);
            }
        }
    }
    (s.kr, s.gr, s.rr, s.fl) = (kr, gr, rr, fl);
}

/// The iterate of plane `p`: read in place (Tⁿ on a first pass without history, else the
/// solver's iterate array), or `g` where the pass extrapolates it ([`plane_coef`] wrote it).
fn iterate_plane<'b>(cx: &PassCtx<'b>, p: usize, g: &'b [f64]) -> &'b [f64] {
    let pl = cx.n[0] * cx.n[1];
    match cx.iterate {
        Iterate::Start => &cx.t[p * pl..(p + 1) * pl],
        Iterate::Array(a) => &a[p * pl..(p + 1) * pl],
        Iterate::Extrapolate { .. } => &g[..pl],
    }
}

/// The iterate of one plane for [`coef_plane_avx2`]: extrapolated from Tⁿ⁻¹ `tp` and the
/// step ratio `f` into `g`, or read.
#[cfg(target_arch = "x86_64")]
enum PlaneIter<'b> {
    Ext { tp: &'b [f64], f: f64, g: &'b mut [f64] },
    Read(&'b [f64]),
}

/// The coefficients of plane `p` at the pass's iterate: the extrapolated iterate into `g`, k at
/// T* = Tⁿ + θ (T⁽ᵐ⁾ − Tⁿ) into `k`. For a plane of this task (`own`: its heat-capacity
/// slice, and its part of the work array, which still holds the field the last step
/// returned) also the chord heat capacity per volume ρ (H(T⁽ᵐ⁾) − H(Tⁿ)) / (T⁽ᵐ⁾ − Tⁿ)
/// (ρ Cp at the midpoint when the change is tiny), the surface resistance into `rs` (with
/// surfaces) and, with the input check, (a cell is bad, Tⁿ equals that field).
fn plane_coef(cx: &PassCtx, p: usize, k: &mut [f64], g: &mut [f64], rs: &mut [f64], own: Option<(&mut [f64], &[f64])>, avx2: bool) -> (bool, bool) {
    let pl = cx.n[0] * cx.n[1];
    let o = p * pl;
    let (t, h, r, mc) = (&cx.t[o..o + pl], &cx.h[o..o + pl], &cx.rho[o..o + pl], &cx.mat[o..o + pl]);
    let (k, g) = (&mut k[..pl], &mut g[..pl]);
    let theta = cx.theta;
    let (mut bad, mut same) = (false, true);
    let fast = cx.info[p].one.filter(|_| cx.info[p].fast).and_then(|m0| {
        let pr = &cx.props[m0 as usize];
        pr.k.uniform().zip(pr.cp.uniform()).map(|(ku, cu)| (pr, ku, cu))
    });
    // a plane of this task with uniform tables, on AVX2: the iterate, the coefficients
    // and the input check in one loop (`coef_plane_avx2`)
    let fused = cfg!(target_arch = "x86_64") && avx2 && fast.is_some() && own.is_some();
    #[cfg(target_arch = "x86_64")]
    let own = match (fast, own) {
        (Some((pr, ku, cu)), Some((cap, w))) if fused => {
            let it = match cx.iterate {
                Iterate::Extrapolate { t_prev, f } => PlaneIter::Ext { tp: &t_prev[o..o + pl], f, g },
                _ => PlaneIter::Read(iterate_plane(cx, p, g)),
            };
            // SAFETY: the CPU has AVX2 (`avx2`, checked by the caller)
            (bad, same) = unsafe { coef_plane_avx2(&ku, &cu, theta, t, it, r, k, cap, if cx.check { Some(w) } else { None }, if cx.carry_h { Some(h) } else { None }) };
            if cx.surface {
                let g = iterate_plane(cx, p, g);
                for c in 0..pl {
                    let tm = t[c] + theta * (g[c] - t[c]);
                    rs[c] = cx.sbc.resistance(tm, pr.eps.at(tm));
                }
            }
            return (bad, same);
        }
        (_, own) => own,
    };
    if let Iterate::Extrapolate { t_prev, f } = cx.iterate {
        extrapolate_plane(t, &t_prev[o..o + pl], f, g, avx2);
    }
    let g = iterate_plane(cx, p, g);
    if let Some((pr, ku, cu)) = fast {
        match own {
            None => k_uniform(&ku, theta, t, g, k, avx2),
            Some((cap, w)) => {
                coef_uniform(&ku, &cu, theta, t, g, r, k, cap, avx2);
                if cx.surface {
                    for c in 0..pl {
                        let tm = t[c] + theta * (g[c] - t[c]);
                        rs[c] = cx.sbc.resistance(tm, pr.eps.at(tm));
                    }
                }
                if cx.check {
                    (bad, same) = check_plane(t, r, w, avx2);
                }
            }
        }
        return (bad, same);
    }
    let mut own = own;
    for c in 0..pl {
        if let (Some((_, w)), true) = (&own, cx.check) {
            same &= t[c] == w[c];
        }
        let m = mc[c];
        if m == VACUUM {
            k[c] = 0.0;
            if let Some((cap, _)) = &mut own {
                cap[c] = 1.0;
                if cx.surface {
                    rs[c] = 0.0;
                }
            }
            continue;
        }
        let pr = &cx.props[m as usize];
        let tm = t[c] + theta * (g[c] - t[c]);
        k[c] = pr.k.at(tm);
        if let Some((cap, _)) = &mut own {
            if cx.check {
                bad |= !(r[c] > 0.0 && r[c].is_finite() && t[c] > 0.0 && t[c].is_finite());
            }
            let d = g[c] - t[c];
            cap[c] = r[c]
                * match &pr.cp {
                    super::PropEval::Const(v) => *v,
                    cp if d.abs() > 1e-9 * (1.0 + t[c].abs()) => (cp.integral(g[c]) - h[c]) / d,
                    cp => cp.at(t[c] + 0.5 * d),
                };
            if cx.surface {
                rs[c] = cx.sbc.resistance(tm, pr.eps.at(tm));
            }
        }
    }
    (bad, same)
}

/// The domain-face conductances of plane `kk` (k `kp`, iterate `gp`) into `fl` and into
/// the solver's face arrays: 2k / (Δx (2k R + Δx)) with the face condition's resistance R
/// at T* of the cell; 0 for vacuum cells and insulated faces.
fn plane_faces(cx: &PassCtx, kk: usize, kp: &[f64], gp: &[f64], fl: &mut [Vec<f64>; 6]) {
    let [nx, ny, nz] = cx.n;
    let o = kk * nx * ny;
    for (f, ff) in fl.iter_mut().enumerate() {
        let axis = f / 2;
        let hi = f % 2 == 1;
        let (len, go) = match axis {
            0 => (ny, ny * kk),
            1 => (nx, nx * kk),
            _ if (!hi && kk == 0) || (hi && kk + 1 == nz) => (nx * ny, 0),
            _ => (0, 0),
        };
        grow(ff, len);
        let bc = cx.domain[f];
        for (b, v) in ff[..len].iter_mut().enumerate() {
            let cl = match axis {
                0 => (if hi { nx - 1 } else { 0 }) + nx * b,
                1 => b + nx * (if hi { ny - 1 } else { 0 }),
                _ => b,
            };
            let c = o + cl;
            let m = cx.mat[c];
            *v = if bc == BoundaryCondition::Insulated || m == VACUUM {
                0.0
            } else {
                let pr = &cx.props[m as usize];
                let t0 = cx.t[c];
                let tm = t0 + cx.theta * (gp[cl] - t0);
                surface_g(kp[cl], bc.resistance(tm, pr.eps.at(tm)), cx.dx[axis])
            };
        }
        // SAFETY: these entries of face array f belong to plane kk, so to this task alone
        unsafe { std::ptr::copy_nonoverlapping(ff.as_ptr(), cx.face_out[f].0.add(go), len) };
    }
}

/// Where the z sweep's pass takes its iterate (as [`Iterate`], the arrays being the
/// solver's).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Source {
    Start,
    Extrapolate(f64),
    Array,
}

/// Everything the z sweep reads and writes, for one Picard pass.
struct ZCtx<'a> {
    n: [usize; 3],
    dx: [f64; 3],
    tdt: f64,
    gz: &'a [f64],
    cap: &'a [f64],
    /// k and the surface resistance (read only with `surface`).
    k: &'a [f64],
    rs: &'a [f64],
    face_g: &'a [Vec<f64>; 6],
    surface: bool,
    /// Tⁿ; with `accept`, overwritten by the new field in the matter cells.
    t: SyncPtr,
    /// Tⁿ⁻¹ (read when extrapolating); := Tⁿ on the step's first pass.
    t_old: SyncPtr,
    /// The iterate: read with [`Source::Array`], written on the first pass if `keep_guess`.
    guess: SyncPtr,
    /// Δ₂ on entry, the new iterate Tⁿ + Δ₃ on return.
    w: SyncPtr,
    source: Source,
    first: bool,
    keep_guess: bool,
    /// The step's only pass, accepted here: (∫Cp dT per cell, ρ, material, properties,
    /// plane info); h := ∫Cp dT at the new field.
    accept: Option<(SyncPtr, &'a [f64], &'a [u16], &'a [ThermalProps], &'a [PlaneInfo])>,
}

/// The z sweep's finish of one position over the `m` lanes of a row run at offset `o`:
/// w := Tⁿ + Δ₃, the change against the iterate, the first pass's stores and the
/// acceptance ([`ZCtx`]), with per-lane partial sums.
struct ZFinish<'a> {
    cx: &'a ZCtx<'a>,
    o: usize,
    m: usize,
    pl: usize,
    glane: &'a mut [f64],
    dh: &'a mut [f64],
    lo: &'a mut [f64],
    hi: &'a mut [f64],
    avx2: bool,
}

impl Finish for ZFinish<'_> {
    #[inline(always)]
    fn row(&mut self, p: usize, xp: &[f64], x: &mut [f64], chg: &mut [f64]) {
        use std::slice::{from_raw_parts as sl, from_raw_parts_mut as slm};
        let (cx, m) = (self.cx, self.m);
        let c0 = self.o + p * self.pl;
        let gl = &mut self.glane[..m];
        // SAFETY: the cells c0..c0 + m of every field belong to this task (z_row_impl)
        unsafe {
            // an extrapolated iterate on AVX2: iterate, finish and the first pass's stores
            // in one loop (same bits)
            let fused = cfg!(target_arch = "x86_64") && self.avx2 && matches!(cx.source, Source::Extrapolate(_));
            if fused {
                #[cfg(target_arch = "x86_64")]
                if let Source::Extrapolate(f) = cx.source {
                    let guess = if cx.first && cx.keep_guess { Some(cx.guess.0.add(c0)) } else { None };
                    finish_extrapolated_avx2(sl(cx.t.0.add(c0), m), cx.t_old.0.add(c0), f, xp, x, chg, cx.first, guess);
                }
            } else {
                let t0 = sl(cx.t.0.add(c0), m);
                // the iterate: read in place, or extrapolated into the lane buffer
                let gl: &[f64] = match cx.source {
                    Source::Start => t0,
                    Source::Extrapolate(f) => {
                        let tp = sl(cx.t_old.0.add(c0), m);
                        for l in 0..m {
                            gl[l] = extrapolate(t0[l], tp[l], f);
                        }
                        gl
                    }
                    Source::Array => sl(cx.guess.0.add(c0), m),
                };
                #[cfg(target_arch = "x86_64")]
                if self.avx2 {
                    finish_row_avx2(t0, gl, xp, x, chg);
                } else {
                    finish_row(t0, gl, xp, x, chg);
                }
                #[cfg(not(target_arch = "x86_64"))]
                finish_row(t0, gl, xp, x, chg);
                if cx.first {
                    slm(cx.t_old.0.add(c0), m).copy_from_slice(t0);
                    if cx.keep_guess {
                        slm(cx.guess.0.add(c0), m).copy_from_slice(gl);
                    }
                }
            }
            if let Some((h, rho, mat, props, info)) = cx.accept {
                let (r, hh, tt) = (&rho[c0..c0 + m], slm(h.0.add(c0), m), slm(cx.t.0.add(c0), m));
                let (dh, lo, hi) = (&mut self.dh[..m], &mut self.lo[..m], &mut self.hi[..m]);
                match info[p].one.and_then(|m0| props[m0 as usize].cp.uniform()) {
                    Some(cu) => accept_lanes(&cu, x, r, hh, tt, dh, lo, hi, self.avx2),
                    None => {
                        for l in 0..m {
                            let mm = mat[c0 + l];
                            if mm == VACUUM {
                                continue;
                            }
                            let xv = x[l];
                            lo[l] = lo[l].min(xv);
                            hi[l] = hi[l].max(xv);
                            let hn = props[mm as usize].cp.integral(xv);
                            dh[l] += r[l] * (hn - hh[l]);
                            hh[l] = hn;
                            tt[l] = xv;
                        }
                    }
                }
            }
        }
    }
}

/// Accept the new field `x` of lanes of one material with uniform Cp table: t := x and
/// per lane ρ ΔH, min and max added to `dh`, `lo`, `hi`; H(Tⁿ) is read from `h` and
/// h := ∫Cp dT at x.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn accept_lanes_impl(cu: &Uniform, x: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64], dh: &mut [f64], lo: &mut [f64], hi: &mut [f64]) {
    let m = x.len();
    let (r, t, dh, lo, hi) = (&r[..m], &mut t[..m], &mut dh[..m], &mut lo[..m], &mut hi[..m]);
    for l in 0..m {
        let xv = x[l];
        lo[l] = if xv < lo[l] { xv } else { lo[l] };
        hi[l] = if xv > hi[l] { xv } else { hi[l] };
        let hn = cu.integral(xv);
        dh[l] += r[l] * (hn - h[l]);
        h[l] = hn;
        t[l] = xv;
    }
}

/// [`accept_lanes_impl`]; with AVX2 (when `avx2`) four lanes at a time (same bits).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn accept_lanes(cu: &Uniform, x: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64], dh: &mut [f64], lo: &mut [f64], hi: &mut [f64], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU has AVX2 (checked by the caller)
        unsafe { accept_lanes_avx2(cu, x, r, h, t, dh, lo, hi) };
        return;
    }
    let _ = avx2;
    accept_lanes_impl(cu, x, r, h, t, dh, lo, hi)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn accept_lanes_avx2(cu: &Uniform, x: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64], dh: &mut [f64], lo: &mut [f64], hi: &mut [f64]) {
    use std::arch::x86_64::*;
    let m = x.len();
    let (r, t, dh, lo, hi) = (&r[..m], &mut t[..m], &mut dh[..m], &mut lo[..m], &mut hi[..m]);
    let m4 = m - m % 4;
    for l in (0..m4).step_by(4) {
        let xv = _mm256_loadu_pd(x.as_ptr().add(l));
        // min_pd(a, b) = a < b ? a : b and max_pd(a, b) = a > b ? a : b, as the selects
        _mm256_storeu_pd(lo.as_mut_ptr().add(l), _mm256_min_pd(xv, _mm256_loadu_pd(lo.as_ptr().add(l))));
        _mm256_storeu_pd(hi.as_mut_ptr().add(l), _mm256_max_pd(xv, _mm256_loadu_pd(hi.as_ptr().add(l))));
        let hn = cu.integral4(xv);
        let h0 = _mm256_loadu_pd(h.as_ptr().add(l));
        let d = _mm256_mul_pd(_mm256_loadu_pd(r.as_ptr().add(l)), _mm256_sub_pd(hn, h0));
        _mm256_storeu_pd(dh.as_mut_ptr().add(l), _mm256_add_pd(_mm256_loadu_pd(dh.as_ptr().add(l)), d));
        _mm256_storeu_pd(h.as_mut_ptr().add(l), hn);
        _mm256_storeu_pd(t.as_mut_ptr().add(l), xv);
    }
    accept_lanes_impl(cu, &x[m4..], &r[m4..], &mut h[m4..], &mut t[m4..], &mut dh[m4..], &mut lo[m4..], &mut hi[m4..]);
}

/// Per-row-run results of the z sweep: Σ B Δ₃, max |new − iterate|, and with acceptance
/// Σ ρ ΔH, min and max of the new field (matter cells).
#[derive(Clone, Copy, Debug, Default)]
struct ZSums {
    e: f64,
    change: f64,
    dh: f64,
    lo: f64,
    hi: f64,
}

/// The z sweep of rows `j..j + nr` (lines i + nx (j − j₀), positions k; the rows are
/// adjacent, so each plane's part is one contiguous run) in place in `w` (holding Δ₂),
/// then w = Tⁿ + Δ₃, the new iterate, its change against the pass's iterate, and the
/// first pass's and the acceptance's stores ([`ZCtx`]).
///
/// Safety: the pointers of `cx` must point to whole fields and no other task may touch
/// these rows.
#[inline(always)]
unsafe fn z_row_impl<const AVX: bool>(cx: &ZCtx, j: usize, nr: usize, s: &mut Scratch) -> ZSums {
    use std::mem::take;
    let [nx, ny, nz] = cx.n;
    let pl = nx * ny;
    let o = nx * j;
    let m = nx * nr;
    let bnd = if cx.surface {
        grow(&mut s.gx_t, nz * m);
        let k = cx.k;
        for kk in 0..nz {
            for i in 0..m {
                let c = o + kk * pl + i;
                let mut b = 0.0;
                if k[c] != 0.0 {
                    if kk > 0 && k[c - pl] == 0.0 {
                        b += surface_g(k[c], cx.rs[c], cx.dx[2]);
                    }
                    if kk + 1 < nz && k[c + pl] == 0.0 {
                        b += surface_g(k[c], cx.rs[c], cx.dx[2]);
                    }
                }
                s.gx_t[kk * m + i] = b;
            }
        }
        Some((s.gx_t.as_ptr(), m))
    } else {
        None
    };
    let (mut glane, mut dhl, mut lol, mut hil) = (take(&mut s.glane), take(&mut s.dhl), take(&mut s.lol), take(&mut s.hil));
    for v in [&mut glane, &mut dhl, &mut lol, &mut hil] {
        grow(v, m);
    }
    dhl[..m].fill(0.0);
    lol[..m].fill(f64::INFINITY);
    hil[..m].fill(0.0);
    let mut fin = ZFinish { cx, o, m, pl, glane: &mut glane[..m], dh: &mut dhl[..m], lo: &mut lol[..m], hi: &mut hil[..m], avx2: AVX };
    let fg = cx.face_g;
    let (e, change) = solve_lines::<true, _>(nz, m, pl, cx.tdt, cx.gz[o..].as_ptr(), cx.cap[o..].as_ptr(), bnd, &fg[4][o..], &fg[5][o..], cx.w.0.add(o), &mut fin, s, None);
    let dh = dhl[..m].iter().sum();
    let lo = lol[..m].iter().fold(f64::INFINITY, |a, &v| a.min(v));
    let hi = hil[..m].iter().fold(0.0f64, |a, &v| a.max(v));
    (s.glane, s.dhl, s.lol, s.hil) = (glane, dhl, lol, hil);
    ZSums { e, change, dh, lo, hi }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn z_row_avx2(cx: &ZCtx, j: usize, nr: usize, s: &mut Scratch) -> ZSums {
    z_row_impl::<true>(cx, j, nr, s)
}

/// [`z_row_impl`] on this thread's scratch, with AVX2 when `avx2`. Safety: as
/// [`z_row_impl`].
unsafe fn z_row(cx: &ZCtx, j: usize, nr: usize, avx2: bool) -> ZSums {
    with_scratch(|s| {
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            return z_row_avx2(cx, j, nr, s);
        }
        let _ = avx2;
        z_row_impl::<false>(cx, j, nr, s)
    })
}

/// k at T* = Tⁿ + θ (T⁽ᵐ⁾ − Tⁿ) and the chord heat capacity per volume
/// ρ (H(T⁽ᵐ⁾) − H(Tⁿ)) / (T⁽ᵐ⁾ − Tⁿ) (ρ Cp at the midpoint when the change is tiny) of cells of
/// one material with uniform tables. H(Tⁿ) is evaluated here (the bits of the carried
/// h_old, which [`coef_plane_avx2`] reads instead: on the 2026-12-22 host reading it was
/// faster than the lookup). Branch-free main loop, the tiny changes fixed after it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn coef_uniform_impl(ku: &Uniform, cu: &Uniform, theta: f64, t0: &[f64], t1: &[f64], r: &[f64], k: &mut [f64], cap: &mut [f64]) {
    let n = k.len();
    let (t0, t1, r, cap) = (&t0[..n], &t1[..n], &r[..n], &mut cap[..n]);
    for c in 0..n {
        let d = t1[c] - t0[c];
        k[c] = ku.at(t0[c] + theta * d);
        cap[c] = r[c] * ((cu.integral(t1[c]) - cu.integral(t0[c])) / d);
    }
    for c in 0..n {
        let d = t1[c] - t0[c];
        if !(d.abs() > 1e-9 * (1.0 + t0[c].abs())) {
            cap[c] = r[c] * cu.at(t0[c] + 0.5 * d);
        }
    }
}

/// [`coef_uniform_impl`]; with AVX2 (when `avx2`) four cells at a time, one 32-byte
/// table record loaded per lane ([`Uniform::at4`], [`Uniform::integral4`]): the same bits.
#[allow(clippy::too_many_arguments)]
fn coef_uniform(ku: &Uniform, cu: &Uniform, theta: f64, t0: &[f64], t1: &[f64], r: &[f64], k: &mut [f64], cap: &mut [f64], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU has AVX2 (checked by the caller)
        unsafe { coef_uniform_avx2(ku, cu, theta, t0, t1, r, k, cap) };
        return;
    }
    let _ = avx2;
    coef_uniform_impl(ku, cu, theta, t0, t1, r, k, cap)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn coef_uniform_avx2(ku: &Uniform, cu: &Uniform, theta: f64, t0: &[f64], t1: &[f64], r: &[f64], k: &mut [f64], cap: &mut [f64]) {
    use std::arch::x86_64::*;
    let n = k.len();
    let (t0, t1, r, cap) = (&t0[..n], &t1[..n], &r[..n], &mut cap[..n]);
    let n4 = n - n % 4;
    let th = _mm256_set1_pd(theta);
    for c in (0..n4).step_by(4) {
        let a = _mm256_loadu_pd(t0.as_ptr().add(c));
        let b = _mm256_loadu_pd(t1.as_ptr().add(c));
        let (kv, v) = coef4(ku, cu, th, a, b, None, _mm256_loadu_pd(r.as_ptr().add(c)));
        _mm256_storeu_pd(k.as_mut_ptr().add(c), kv);
        _mm256_storeu_pd(cap.as_mut_ptr().add(c), v);
    }
    coef_uniform_impl(ku, cu, theta, &t0[n4..], &t1[n4..], &r[n4..], &mut k[n4..], &mut cap[n4..]);
}

/// Four cells of [`coef_uniform_impl`] (shared by the two AVX2 kernels, same operations,
/// same bits): k at T* = a + θ (b − a), and ρ times the heat capacity — the chord
/// (∫Cp dT at b − at a)/(b − a) where the change is not tiny, ρ Cp at the midpoint where it
/// is (|b − a| ≤ 1e-9 (1 + |a|), or NaN), as the scalar test; a run of cells that do not
/// change (a cold region) takes one lookup instead of two and the division. ∫Cp dT at a is
/// read from `ha` (four lanes) when given, else evaluated.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn coef4(ku: &Uniform, cu: &Uniform, th: std::arch::x86_64::__m256d, a: std::arch::x86_64::__m256d, b: std::arch::x86_64::__m256d, ha: Option<*const f64>, rr: std::arch::x86_64::__m256d) -> (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d) {
    use std::arch::x86_64::*;
    let (half, lim0, one, sign) = (_mm256_set1_pd(0.5), _mm256_set1_pd(1e-9), _mm256_set1_pd(1.0), _mm256_set1_pd(-0.0));
    let d = _mm256_sub_pd(b, a);
    let kv = ku.at4(_mm256_add_pd(a, _mm256_mul_pd(th, d)));
    let abs = |v| _mm256_andnot_pd(sign, v);
    let bigm = _mm256_cmp_pd::<_CMP_GT_OQ>(abs(d), _mm256_mul_pd(lim0, _mm256_add_pd(one, abs(a))));
    let big = _mm256_movemask_pd(bigm);
    let v = if big == 0 {
        cu.at4(_mm256_add_pd(a, _mm256_mul_pd(half, d)))
    } else {
        let ha = match ha {
            Some(p) => _mm256_loadu_pd(p),
            None => cu.integral4(a),
        };
        let chord = _mm256_div_pd(_mm256_sub_pd(cu.integral4(b), ha), d);
        if big == 0b1111 {
            chord
        } else {
            _mm256_blendv_pd(cu.at4(_mm256_add_pd(a, _mm256_mul_pd(half, d))), chord, bigm)
        }
    };
    (kv, _mm256_mul_pd(rr, v))
}

/// [`extrapolate_plane`] (with [`PlaneIter::Ext`]; [`PlaneIter::Read`]: the iterate is
/// read), [`coef_uniform`] and, with `w`, [`check_plane`] of one
/// plane in one loop, four cells at a time: the same operations per cell as the three
/// kernels, so the same bits, with one pass over the plane instead of three. Returns
/// (a cell is bad, Tⁿ equals `w`) as [`check_plane`] ((false, true) without `w`). With `h0`,
/// ∫Cp dT at Tⁿ is read from it instead of evaluated.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn coef_plane_avx2(
    ku: &Uniform,
    cu: &Uniform,
    theta: f64,
    t0: &[f64],
    mut it: PlaneIter,
    r: &[f64],
    k: &mut [f64],
    cap: &mut [f64],
    w: Option<&[f64]>,
    h0: Option<&[f64]>,
) -> (bool, bool) {
    use std::arch::x86_64::*;
    let n = k.len();
    let (t0, r, cap) = (&t0[..n], &r[..n], &mut cap[..n]);
    let n4 = n - n % 4;
    let th = _mm256_set1_pd(theta);
    let half = _mm256_set1_pd(0.5);
    let (zero, inf) = (_mm256_setzero_pd(), _mm256_set1_pd(f64::INFINITY));
    let (mut ok, mut eq) = (0b1111, 0b1111);
    let fv = _mm256_set1_pd(if let PlaneIter::Ext { f, .. } = it { f } else { 0.0 });
    for c in (0..n4).step_by(4) {
        let a = _mm256_loadu_pd(t0.as_ptr().add(c));
        let b = match &mut it {
            // extrapolate(): x = t + f (t − t_prev), at least t/2; max_pd(x, h) = x > h ? x : h
            PlaneIter::Ext { tp, g, .. } => {
                let x = _mm256_add_pd(a, _mm256_mul_pd(fv, _mm256_sub_pd(a, _mm256_loadu_pd(tp.as_ptr().add(c)))));
                let b = _mm256_max_pd(x, _mm256_mul_pd(half, a));
                _mm256_storeu_pd(g.as_mut_ptr().add(c), b);
                b
            }
            PlaneIter::Read(g) => _mm256_loadu_pd(g.as_ptr().add(c)),
        };
        let rr = _mm256_loadu_pd(r.as_ptr().add(c));
        let (kv, v) = coef4(ku, cu, th, a, b, h0.map(|h0| h0.as_ptr().add(c)), rr);
        _mm256_storeu_pd(k.as_mut_ptr().add(c), kv);
        _mm256_storeu_pd(cap.as_mut_ptr().add(c), v);
        if let Some(w) = w {
            // check_plane_impl: 0 < ρ < ∞ and 0 < T < ∞ (ordered compares: NaN fails), T = w
            let good = _mm256_and_pd(
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(rr, zero), _mm256_cmp_pd::<_CMP_LT_OQ>(rr, inf)),
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(a, zero), _mm256_cmp_pd::<_CMP_LT_OQ>(a, inf)),
            );
            ok &= _mm256_movemask_pd(good);
            eq &= _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_EQ_OQ>(a, _mm256_loadu_pd(w.as_ptr().add(c))));
        }
    }
    let g: &[f64] = match it {
        PlaneIter::Ext { tp, f, g } => {
            extrapolate_plane_impl(&t0[n4..], &tp[n4..n], f, &mut g[n4..n]);
            g
        }
        PlaneIter::Read(g) => g,
    };
    coef_uniform_impl(ku, cu, theta, &t0[n4..], &g[n4..n], &r[n4..], &mut k[n4..], &mut cap[n4..]);
    let (mut bad, mut same) = (ok != 0b1111, eq == 0b1111);
    if let Some(w) = w {
        let (b, s) = check_plane_impl(&t0[n4..], &r[n4..], &w[n4..n]);
        bad |= b;
        same &= s;
    } else {
        (bad, same) = (false, true);
    }
    (bad, same)
}

/// k alone, as in [`coef_uniform_impl`] (same arithmetic, so the same bits): for the
/// neighbour planes of another task.
#[inline(always)]
fn k_uniform_impl(ku: &Uniform, theta: f64, t0: &[f64], t1: &[f64], k: &mut [f64]) {
    let n = k.len();
    let (t0, t1) = (&t0[..n], &t1[..n]);
    for c in 0..n {
        let d = t1[c] - t0[c];
        k[c] = ku.at(t0[c] + theta * d);
    }
}

/// [`k_uniform_impl`]; with AVX2 (when `avx2`) four cells at a time (same bits).
fn k_uniform(ku: &Uniform, theta: f64, t0: &[f64], t1: &[f64], k: &mut [f64], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU has AVX2 (checked by the caller)
        unsafe { k_uniform_avx2(ku, theta, t0, t1, k) };
        return;
    }
    let _ = avx2;
    k_uniform_impl(ku, theta, t0, t1, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn k_uniform_avx2(ku: &Uniform, theta: f64, t0: &[f64], t1: &[f64], k: &mut [f64]) {
    use std::arch::x86_64::*;
    let n = k.len();
    let (t0, t1) = (&t0[..n], &t1[..n]);
    let n4 = n - n % 4;
    let th = _mm256_set1_pd(theta);
    for c in (0..n4).step_by(4) {
        let a = _mm256_loadu_pd(t0.as_ptr().add(c));
        let d = _mm256_sub_pd(_mm256_loadu_pd(t1.as_ptr().add(c)), a);
        _mm256_storeu_pd(k.as_mut_ptr().add(c), ku.at4(_mm256_add_pd(a, _mm256_mul_pd(th, d))));
    }
    k_uniform_impl(ku, theta, &t0[n4..], &t1[n4..], &mut k[n4..]);
}

/// The extrapolated iterate of a plane ([`extrapolate`]) into `g`.
#[inline(always)]
fn extrapolate_plane_impl(t: &[f64], t_prev: &[f64], f: f64, g: &mut [f64]) {
    let n = g.len();
    let (t, t_prev) = (&t[..n], &t_prev[..n]);
    for c in 0..n {
        g[c] = extrapolate(t[c], t_prev[c], f);
    }
}

avx2_dispatch! {
    /// [`extrapolate_plane_impl`], with AVX2 when `avx2`.
    fn extrapolate_plane / extrapolate_plane_avx2 => extrapolate_plane_impl(t: &[f64], t_prev: &[f64], f: f64, g: &mut [f64]) -> ()
}

/// The input check of a plane of one material: (some cell has ρ or T not finite and
/// > 0, T equals `w` everywhere). NaN fails every comparison, ∞ the upper bound.
#[inline(always)]
fn check_plane_impl(t: &[f64], r: &[f64], w: &[f64]) -> (bool, bool) {
    let n = t.len();
    let (r, w) = (&r[..n], &w[..n]);
    let (mut bad, mut same) = (false, true);
    for c in 0..n {
        bad |= !((r[c] > 0.0) & (r[c] < f64::INFINITY) & (t[c] > 0.0) & (t[c] < f64::INFINITY));
        same &= t[c] == w[c];
    }
    (bad, same)
}

avx2_dispatch! {
    /// [`check_plane_impl`], with AVX2 when `avx2`.
    fn check_plane / check_plane_avx2 => check_plane_impl(t: &[f64], r: &[f64], w: &[f64]) -> (bool, bool)
}

/// The materials of one plane ([`PlaneInfo`]); `lin[m]`: material m has constant k and
/// Cp, `fast[m]`: uniform k and Cp tables.
fn classify_plane(m: &[u16], lm: &[u16], lin: &[bool], fast: &[bool]) -> PlaneInfo {
    let mut i = PlaneInfo { same_mat: m == lm, ..PlaneInfo::default() };
    let Some(&m0) = m.first() else { return i };
    let see = |q: u16, i: &mut PlaneInfo| match lin.get(q as usize) {
        _ if q == VACUUM => i.vacuum = true,
        Some(&l) => i.nonlinear |= !l,
        None => i.bad_index = true,
    };
    if m.iter().all(|&q| q == m0) {
        see(m0, &mut i);
        if m0 != VACUUM && (m0 as usize) < lin.len() {
            i.one = Some(m0);
            i.fast = fast[m0 as usize];
        }
        return i;
    }
    for &q in m {
        see(q, &mut i);
    }
    i
}

/// Accept the new iterate `w` of cells of one material with uniform Cp table: `t` := `w`,
/// `h` := ∫Cp dT at `w`; returns (min w, max w, Σ ρ ΔH) (the sum in four interleaved
/// partial sums, so the loop vectorises; fixed order, independent of the threads).
#[inline(always)]
fn accept_uniform_impl(cu: &Uniform, w: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64]) -> (f64, f64, f64) {
    const L: usize = 4;
    let n = t.len();
    let (w, r, h) = (&w[..n], &r[..n], &mut h[..n]);
    let (mut lo, mut hi, mut dh) = ([f64::INFINITY; L], [0.0f64; L], [0.0f64; L]);
    let mut c0 = 0;
    while c0 + L <= n {
        for l in 0..L {
            let c = c0 + l;
            let x = w[c];
            lo[l] = if x < lo[l] { x } else { lo[l] };
            hi[l] = if x > hi[l] { x } else { hi[l] };
            let hn = cu.integral(x);
            dh[l] += r[c] * (hn - h[c]);
            h[c] = hn;
            t[c] = x;
        }
        c0 += L;
    }
    accept_tail(cu, w, r, h, t, c0, lo, hi, dh)
}

/// The cells `c0..` of [`accept_uniform_impl`] (fewer than 4) in lane 0, then the lanes'
/// minimum, maximum and heat change folded in a fixed order (shared with the AVX2 form).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn accept_tail(cu: &Uniform, w: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64], c0: usize, mut lo: [f64; 4], mut hi: [f64; 4], mut dh: [f64; 4]) -> (f64, f64, f64) {
    for c in c0..t.len() {
        let x = w[c];
        lo[0] = if x < lo[0] { x } else { lo[0] };
        hi[0] = if x > hi[0] { x } else { hi[0] };
        let hn = cu.integral(x);
        dh[0] += r[c] * (hn - h[c]);
        h[c] = hn;
        t[c] = x;
    }
    let lo = lo.iter().fold(f64::INFINITY, |a, &v| if v < a { v } else { a });
    let hi = hi.iter().fold(0.0f64, |a, &v| if v > a { v } else { a });
    (lo, hi, (dh[0] + dh[1]) + (dh[2] + dh[3]))
}

/// [`accept_uniform_impl`]; with AVX2 (when `avx2`) its four partial sums as one vector
/// and one table record per lane (same bits).
fn accept_uniform(cu: &Uniform, w: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64], avx2: bool) -> (f64, f64, f64) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU has AVX2 (checked by the caller)
        return unsafe { accept_uniform_avx2(cu, w, r, h, t) };
    }
    let _ = avx2;
    accept_uniform_impl(cu, w, r, h, t)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn accept_uniform_avx2(cu: &Uniform, w: &[f64], r: &[f64], h: &mut [f64], t: &mut [f64]) -> (f64, f64, f64) {
    use std::arch::x86_64::*;
    let n = t.len();
    let (w, r, h) = (&w[..n], &r[..n], &mut h[..n]);
    let n4 = n - n % 4;
    let (mut lo, mut hi, mut dh) = (_mm256_set1_pd(f64::INFINITY), _mm256_setzero_pd(), _mm256_setzero_pd());
    for c in (0..n4).step_by(4) {
        let x = _mm256_loadu_pd(w.as_ptr().add(c));
        // min_pd(a, b) = a < b ? a : b and max_pd(a, b) = a > b ? a : b, as the selects
        lo = _mm256_min_pd(x, lo);
        hi = _mm256_max_pd(x, hi);
        let hn = cu.integral4(x);
        dh = _mm256_add_pd(dh, _mm256_mul_pd(_mm256_loadu_pd(r.as_ptr().add(c)), _mm256_sub_pd(hn, _mm256_loadu_pd(h.as_ptr().add(c)))));
        _mm256_storeu_pd(h.as_mut_ptr().add(c), hn);
        _mm256_storeu_pd(t.as_mut_ptr().add(c), x);
    }
    let (mut lo4, mut hi4, mut dh4) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
    _mm256_storeu_pd(lo4.as_mut_ptr(), lo);
    _mm256_storeu_pd(hi4.as_mut_ptr(), hi);
    _mm256_storeu_pd(dh4.as_mut_ptr(), dh);
    accept_tail(cu, w, r, h, t, n4, lo4, hi4, dh4)
}

/// The conduction solver: owns its work arrays; call [`Conduction::step`] repeatedly.
pub struct Conduction {
    grid: Grid,
    params: ThermalParams,
    /// Per cell: k at the iterate, heat capacity per volume (chord), surface resistance.
    k: Vec<f64>,
    cap: Vec<f64>,
    rs: Vec<f64>,
    /// Conductance of the face to the next z plane (per pass).
    gz: Vec<f64>,
    /// Sweep work array; after a step, the field the step returned.
    w: Vec<f64>,
    /// Tⁿ⁻¹ until the first pass's z sweep, then Tⁿ (after a step: Tⁿ of the last step,
    /// for the extrapolation).
    t_old: Vec<f64>,
    /// The iterate of the Picard passes after the first.
    guess: Vec<f64>,
    /// ∫Cp dT at Tⁿ per cell (after a step: at the returned field).
    h_old: Vec<f64>,
    /// Material per cell of the last step (the carried h_old and history need it unchanged).
    last_mat: Vec<u16>,
    /// Whether the last step succeeded and its (w, t_old, h_old, last_mat) may be reused.
    history: bool,
    prev_dt: f64,
    /// Face conductance per volume on the six domain faces (−x: [j + ny k], −y: [i + nx k],
    /// −z: [i + nx j]).
    face_g: [Vec<f64>; 6],
    /// Per-plane and per-row-run partial sums (combined in order: thread-count independent).
    plane_sums: Vec<PlaneOut>,
    row_sums: Vec<ZSums>,
    /// The materials of each plane, this step.
    plane_info: Vec<PlaneInfo>,
    /// The materials' properties the prepared tables were built from.
    props_src: Vec<[Prop; 3]>,
    props: Vec<ThermalProps>,
    avx2: bool,
    /// One-thread pool for small grids (thread wake-ups would cost more than the work).
    small_pool: Option<rayon::ThreadPool>,
}

/// Grids below this many cells run on one thread.
const SMALL_GRID: usize = 1 << 15;

/// Rows per band of the plane pass's x sweep: the band's buffers (a few × 32 KB at
/// nx = 128) stay in L2, and 32 interleaved lines keep the recurrence's divisions busy.
const X_BAND: usize = 32;

/// Consecutive z planes per task of the plane pass (the two neighbour planes of a run get
/// k computed twice).
const PLANE_RUN: usize = 8;

/// Adjacent y rows per task of the z sweep (so that every plane's part of a task's lines
/// is 4 nx contiguous cells: a whole page at nx = 128, streamed by the prefetcher).
const ROW_RUN: usize = 4;

impl Conduction {
    /// A solver for `grid`. Errors on bad parameters or a periodic grid axis (periodic
    /// conduction is not implemented).
    pub fn new(grid: &Grid, params: ThermalParams) -> Result<Conduction, String> {
        params.surface.check("surface")?;
        for (f, bc) in params.domain.iter().enumerate() {
            bc.check(["−x", "+x", "−y", "+y", "−z", "+z"][f])?;
        }
        if !(params.theta >= 0.5 && params.theta <= 1.0) {
            return Err(format!("thermal θ = {} must be in [0.5, 1] (unconditional stability)", params.theta));
        }
        if params.max_iterations == 0 || !(params.picard_tol > 0.0) {
            return Err("thermal Picard iteration needs max_iterations ≥ 1 and a tolerance > 0 K".into());
        }
        if grid.boundary.iter().any(|b| *b == Boundary::Periodic) {
            return Err("thermal conduction does not support periodic grid boundaries".into());
        }
        if grid.n.iter().any(|&n| n == 0) || grid.dx.iter().any(|&d| !(d > 0.0)) {
            return Err(format!("thermal: empty grid {:?} or bad cell size {:?}", grid.n, grid.dx));
        }
        let nc = grid.cells();
        let [nx, ny, nz] = grid.n;
        let sizes = [ny * nz, ny * nz, nx * nz, nx * nz, nx * ny, nx * ny];
        Ok(Conduction {
            grid: grid.clone(),
            params,
            k: vec![0.0; nc],
            cap: vec![1.0; nc],
            rs: vec![0.0; nc],
            gz: vec![0.0; nc],
            w: vec![0.0; nc],
            t_old: vec![0.0; nc],
            guess: vec![0.0; nc],
            h_old: vec![0.0; nc],
            last_mat: vec![VACUUM; nc],
            history: false,
            prev_dt: 0.0,
            face_g: sizes.map(|s| vec![0.0; s]),
            plane_sums: vec![PlaneOut::default(); nz],
            row_sums: vec![ZSums::default(); ny.div_ceil(ROW_RUN)],
            plane_info: vec![PlaneInfo::default(); nz],
            props_src: Vec::new(),
            props: Vec::new(),
            avx2: use_avx2(),
            small_pool: if nc < SMALL_GRID { rayon::ThreadPoolBuilder::new().num_threads(1).build().ok() } else { None },
        })
    }

    pub fn params(&self) -> &ThermalParams {
        &self.params
    }

    /// Advance `t` (K, per cell) by `dt` (s). `rho` (kg/m³) and `mat` (material index,
    /// `u16::MAX` = vacuum) per cell; `materials` by index. On error `t` is unchanged.
    pub fn step(&mut self, t: &mut [f64], rho: &[f64], mat: &[u16], materials: &[Material], dt: f64) -> Result<StepInfo, String> {
        self.step_with_source(t, rho, mat, materials, None, dt)
    }

    /// As [`Conduction::step`] with a volumetric heat source (W/m³ per cell, constant over
    /// the step; ignored in vacuum cells).
    pub fn step_with_source(
        &mut self,
        t: &mut [f64],
        rho: &[f64],
        mat: &[u16],
        materials: &[Material],
        source: Option<&[f64]>,
        dt: f64,
    ) -> Result<StepInfo, String> {
        match self.small_pool.take() {
            Some(pool) => {
                let r = pool.install(|| self.step_inner(t, rho, mat, materials, source, dt));
                self.small_pool = Some(pool);
                r
            }
            None => self.step_inner(t, rho, mat, materials, source, dt),
        }
    }

    /// Rebuild the prepared property tables if the materials changed.
    fn prepare_props(&mut self, materials: &[Material]) -> Result<(), String> {
        let same = self.props_src.len() == materials.len()
            && self.props_src.iter().zip(materials).all(|(s, m)| s[0] == m.conductivity && s[1] == m.heat_capacity && s[2] == m.emissivity);
        if !same {
            self.props = ThermalProps::all(materials)?;
            self.props_src = materials.iter().map(|m| [m.conductivity.clone(), m.heat_capacity.clone(), m.emissivity.clone()]).collect();
            self.history = false;
        }
        Ok(())
    }

    fn step_inner(
        &mut self,
        t: &mut [f64],
        rho: &[f64],
        mat: &[u16],
        materials: &[Material],
        source: Option<&[f64]>,
        dt: f64,
    ) -> Result<StepInfo, String> {
        let nc = self.grid.cells();
        if t.len() != nc || rho.len() != nc || mat.len() != nc {
            return check_cells(nc, t, rho, mat, materials.len()).map(|_| StepInfo::default());
        }
        if !(dt > 0.0) || !dt.is_finite() {
            return Err(format!("thermal step dt = {dt} s must be > 0"));
        }
        if let Some(s) = source {
            if s.len() != nc || s.iter().any(|v| !v.is_finite()) {
                return Err("thermal source: wrong length or non-finite values".into());
            }
        }
        self.prepare_props(materials)?;
        let radiative = self.params.surface.is_radiative() || self.params.domain.iter().any(|b| b.is_radiative());
        let nmat = materials.len();
        self.classify_planes(mat);
        let infos = &self.plane_info;
        if infos.iter().any(|i| i.bad_index) {
            check_cells(nc, t, rho, mat, nmat)?;
        }
        let nonlin = infos.iter().any(|i| i.nonlinear);
        let has_vacuum = infos.iter().any(|i| i.vacuum);
        // the last step's field, material and ∫Cp dT carry over (so its increment is
        // extrapolated for the first iterate) if t is what it returned (checked in the
        // first plane pass) and the materials are unchanged
        let mut hist = self.history && infos.iter().all(|i| i.same_mat);
        let f = if hist { dt / self.prev_dt } else { 0.0 };
        self.history = false;
        if !hist {
            self.restart(t, mat);
        }
        let linear = !radiative && !nonlin;
        let surface = has_vacuum && self.params.surface != BoundaryCondition::Insulated;
        let maxit = if linear { 1 } else { self.params.max_iterations };
        // a single pass is accepted by its own z sweep (t written there)
        let single = maxit == 1;
        let mut info = StepInfo::default();
        let mut loss = 0.0;
        let mut picard = PicardControl::new(maxit, self.params.picard_tol);
        let mut relax = None;
        let vol = self.grid.cell_volume();
        for it in 1..=maxit {
            let first = it == 1;
            let src = match (first, hist) {
                (false, _) => Source::Array,
                (true, true) => Source::Extrapolate(f),
                (true, false) => Source::Start,
            };
            if let Some(om) = relax {
                self.relax(om);
            }
            let (bad, same) = self.plane_phase(t, rho, mat, source, dt, surface, has_vacuum, src, first, true);
            let mut src = src;
            if first {
                if bad {
                    // the serial check names the first bad cell
                    check_cells(nc, t, rho, mat, nmat)?;
                }
                if hist && !same {
                    hist = false;
                    src = Source::Start;
                    self.restart(t, mat);
                    self.plane_phase(t, rho, mat, source, dt, surface, has_vacuum, src, first, true);
                }
            }
            self.z_phase(t, rho, mat, dt, src, first, first && maxit > 1, single, surface);
            let ps = &self.plane_sums;
            let zs = &self.row_sums;
            let loss_rate: f64 = ps.iter().map(|p| p.sums[0]).sum();
            let ssum: f64 = ps.iter().map(|p| p.sums[1]).sum();
            let e_sw = ps.iter().map(|p| p.sums[2]).sum::<f64>() + ps.iter().map(|p| p.sums[3]).sum::<f64>() + zs.iter().map(|r| r.e).sum::<f64>();
            let change = zs.iter().fold(0.0f64, |a, r| nan_max(a, r.change));
            loss = vol * dt * (loss_rate + self.params.theta * e_sw);
            info.source_energy = vol * dt * ssum;
            info.iterations = it;
            info.picard_change = change;
            if !change.is_finite() {
                if single {
                    t.copy_from_slice(&self.t_old);
                }
                return Err(format!("thermal step produced a non-finite temperature (dt = {dt:e} s)"));
            }
            // accepted: the last pass itself (its coefficients close the energy balance);
            // otherwise the next iterate, under-relaxed when the change stopped shrinking
            relax = picard.after_pass(it, change, linear, dt)?;
            if relax.is_none() {
                break;
            }
        }
        let (tmin, tmax, dh) = if single {
            let zs = &self.row_sums;
            (zs.iter().fold(f64::INFINITY, |a, r| a.min(r.lo)), zs.iter().fold(0.0f64, |a, r| a.max(r.hi)), zs.iter().map(|r| r.dh).sum())
        } else {
            self.accept(t, rho, mat)
        };
        if !(tmin > 0.0) {
            t.copy_from_slice(&self.t_old);
            return Err(format!("thermal step gave a non-positive temperature {tmin} K (dt = {dt:e} s)"));
        }
        self.history = true;
        self.prev_dt = dt;
        info.heat_change = dh * vol;
        info.boundary_loss = loss;
        info.balance_residual = info.heat_change - (info.source_energy - info.boundary_loss);
        info.max_temperature = tmax;
        Ok(info)
    }

    /// Start without history: ∫Cp dT at `t` and the materials, for this and the next step.
    fn restart(&mut self, t: &[f64], mat: &[u16]) {
        let pl = self.grid.n[0] * self.grid.n[1];
        let props = &self.props;
        self.h_old
            .par_chunks_mut(pl)
            .zip(t.par_chunks(pl).zip(mat.par_chunks(pl)))
            .zip(self.last_mat.par_chunks_mut(pl))
            .for_each(|((h, (t, m)), lm)| {
                for c in 0..h.len() {
                    h[c] = if m[c] == VACUUM { 0.0 } else { props[m[c] as usize].cp.integral(t[c]) };
                }
                lm.copy_from_slice(m);
            });
    }

    /// The materials of every plane (one material, vacuum, non-linear, unchanged since
    /// the last step) into `plane_info`; the property tables must be prepared.
    pub(crate) fn classify_planes(&mut self, mat: &[u16]) {
        let pl = self.grid.n[0] * self.grid.n[1];
        let lin: Vec<bool> = self.props.iter().map(|q| q.k.is_const() && q.cp.is_const()).collect();
        let fast: Vec<bool> = self.props.iter().map(|q| q.k.uniform().is_some() && q.cp.uniform().is_some()).collect();
        self.plane_info
            .par_iter_mut()
            .zip(mat.par_chunks(pl).zip(self.last_mat.par_chunks(pl)))
            .for_each(|(info, (m, lm))| *info = classify_plane(m, lm, &lin, &fast));
    }

    /// The next Picard iterate, moved towards the last pass's result: guess += ω (w − guess);
    /// for ω = 1 the arrays are swapped (guess := w, no pass over memory: the next plane
    /// pass overwrites w whole). The same bits as the update wherever w ∈ [guess/2,
    /// 2 guess] (then w − guess is exact, Sterbenz), so for every iterate that does not
    /// halve or double a temperature.
    fn relax(&mut self, omega: f64) {
        if omega == 1.0 {
            std::mem::swap(&mut self.guess, &mut self.w);
            return;
        }
        let pl = self.grid.n[0] * self.grid.n[1];
        self.guess.par_chunks_mut(pl).zip(self.w.par_chunks(pl)).for_each(|(g, w)| {
            for c in 0..g.len() {
                g[c] += omega * (w[c] - g[c]);
            }
        });
    }

    /// Accept the last Picard pass: t := w (the new iterate), ∫Cp dT carried for the next
    /// step. Returns (min T, max T, Σ ρ ΔH) over the matter cells.
    fn accept(&mut self, t: &mut [f64], rho: &[f64], mat: &[u16]) -> (f64, f64, f64) {
        let pl = self.grid.n[0] * self.grid.n[1];
        let props = &self.props;
        let avx2 = self.avx2;
        let info = &self.plane_info;
        let parts: Vec<(f64, f64, f64)> = t
            .par_chunks_mut(pl)
            .zip(self.w.par_chunks(pl))
            .zip(mat.par_chunks(pl).zip(rho.par_chunks(pl)))
            .zip(self.h_old.par_chunks_mut(pl))
            .enumerate()
            .map(|(p, (((t, w), (m, r)), h))| {
                let (mut lo, mut hi, mut dh) = (f64::INFINITY, 0.0f64, 0.0);
                // the plane's one material (classified this step, from the same `mat`)
                let cu = info[p].one.and_then(|m0| props[m0 as usize].cp.uniform());
                if let Some(cu) = cu {
                    return accept_uniform(&cu, w, r, h, t, avx2);
                }
                for c in 0..t.len() {
                    if m[c] == VACUUM {
                        continue;
                    }
                    let x = w[c];
                    lo = lo.min(x);
                    hi = hi.max(x);
                    let hn = props[m[c] as usize].cp.integral(x);
                    dh += r[c] * (hn - h[c]);
                    h[c] = hn;
                    t[c] = x;
                }
                (lo, hi, dh)
            })
            .collect();
        let tmin = parts.iter().fold(f64::INFINITY, |a, p| a.min(p.0));
        let tmax = parts.iter().fold(0.0f64, |a, p| a.max(p.1));
        (tmin, tmax, parts.iter().map(|p| p.2).sum())
    }

    /// Forget the extrapolation history (e.g. after the field was changed outside).
    pub fn reset_history(&mut self) {
        self.history = false;
    }

    /// The plane pass of one Picard pass (per run of planes, in parallel): coefficients at
    /// the iterate from `src`, domain faces, residual Δt (A Tⁿ + S + b), x and y sweeps;
    /// w := Δ₂, and the z-face conductances and heat capacities for the z sweep. With
    /// `check`, returns (a cell is bad, t equals the field the last step returned).
    #[allow(clippy::too_many_arguments)]
    fn plane_phase(&mut self, t: &[f64], rho: &[f64], mat: &[u16], source: Option<&[f64]>, dt: f64, surface: bool, has_vacuum: bool, src: Source, check: bool, carry_h: bool) -> (bool, bool) {
        let [nx, ny, _] = self.grid.n;
        let pl = nx * ny;
        let dx = self.grid.dx;
        let face_out: [SyncPtr; 6] = std::array::from_fn(|f| SyncPtr(self.face_g[f].as_mut_ptr()));
        let iterate = match src {
            Source::Start => Iterate::Start,
            Source::Extrapolate(f) => Iterate::Extrapolate { t_prev: &self.t_old, f },
            Source::Array => Iterate::Array(&self.guess),
        };
        let cx = PassCtx {
            n: self.grid.n,
            dx,
            inv_dx2: dx.map(|d| 1.0 / (d * d)),
            dt,
            tdt: self.params.theta * dt,
            theta: self.params.theta,
            t,
            rho,
            h: &self.h_old,
            mat,
            source,
            props: &self.props,
            info: &self.plane_info,
            iterate,
            check,
            carry_h,
            domain: self.params.domain,
            sbc: self.params.surface,
            amb: std::array::from_fn(|f| self.params.domain[f].ambient()),
            samb: self.params.surface.ambient(),
            surface,
            has_vacuum,
            face_out,
            k_out: SyncPtr(self.k.as_mut_ptr()),
            rs_out: SyncPtr(self.rs.as_mut_ptr()),
        };
        let avx2 = self.avx2;
        self.w
            .par_chunks_mut(pl * PLANE_RUN)
            .zip(self.gz.par_chunks_mut(pl * PLANE_RUN))
            .zip(self.cap.par_chunks_mut(pl * PLANE_RUN))
            .zip(self.plane_sums.par_chunks_mut(PLANE_RUN))
            .enumerate()
            .for_each(|(run, (((w, gz), cap), out))| plane_run(&cx, run * PLANE_RUN, w, gz, cap, out, avx2));
        let ps = &self.plane_sums;
        (ps.iter().any(|p| p.bad), ps.iter().all(|p| p.same))
    }

    /// The z sweep of one Picard pass (per run of rows, in parallel): w := Tⁿ + Δ₃, the new
    /// iterate, and its change against the pass's iterate; on the `first` pass t_old := Tⁿ
    /// (and the iterate kept, `keep_guess`, for the later passes); with `accept` (the
    /// step's only pass) t := w and ∫Cp dT at it.
    #[allow(clippy::too_many_arguments)]
    fn z_phase(&mut self, t: &mut [f64], rho: &[f64], mat: &[u16], dt: f64, src: Source, first: bool, keep_guess: bool, accept: bool, surface: bool) {
        let ny = self.grid.n[1];
        let cx = ZCtx {
            n: self.grid.n,
            dx: self.grid.dx,
            tdt: self.params.theta * dt,
            gz: &self.gz,
            cap: &self.cap,
            k: &self.k,
            rs: &self.rs,
            face_g: &self.face_g,
            surface,
            t: SyncPtr(t.as_mut_ptr()),
            t_old: SyncPtr(self.t_old.as_mut_ptr()),
            guess: SyncPtr(self.guess.as_mut_ptr()),
            w: SyncPtr(self.w.as_mut_ptr()),
            source: src,
            first,
            keep_guess,
            accept: if accept { Some((SyncPtr(self.h_old.as_mut_ptr()), rho, mat, &self.props[..], &self.plane_info[..])) } else { None },
        };
        let avx2 = self.avx2;
        self.row_sums.par_iter_mut().enumerate().for_each(|(q, rsum)| {
            let j = q * ROW_RUN;
            // SAFETY: rows j..j + nr (cells j' nx + i + k nx ny) belong to this task alone,
            // and every pointer of cx points to a whole field
            *rsum = unsafe { z_row(&cx, j, ROW_RUN.min(ny - j), avx2) };
        });
    }

    /// Advance `t` over `duration` (s) with steps that start at `dt_first`, grow by
    /// `growth` (≥ 1) per accepted step up to `dt_max`, and are cut by 4 and retried when
    /// a step fails (Picard not converged). The way to cross the ~1 s between pulses: a
    /// sharp post-pulse field is first smoothed by short steps, then the steps get long.
    #[allow(clippy::too_many_arguments)]
    pub fn advance(
        &mut self,
        t: &mut [f64],
        rho: &[f64],
        mat: &[u16],
        materials: &[Material],
        source: Option<&[f64]>,
        duration: f64,
        dt_first: f64,
        dt_max: f64,
        growth: f64,
    ) -> Result<AdvanceInfo, String> {
        check_cells(self.grid.cells(), t, rho, mat, materials.len())?;
        if !(duration >= 0.0) || !(dt_first > 0.0) || !(dt_max >= dt_first) || !(growth >= 1.0) {
            return Err(format!(
                "thermal advance: need duration ≥ 0, 0 < dt_first ≤ dt_max, growth ≥ 1 (got {duration}, {dt_first}, {dt_max}, {growth})"
            ));
        }
        let mut a = AdvanceInfo::default();
        let mut time = 0.0;
        let mut dt = dt_first.min(duration);
        while time < duration * (1.0 - 1e-14) {
            let left = duration - time;
            let h = if dt >= left * (1.0 - 1e-9) { left } else { dt };
            match self.step_with_source(t, rho, mat, materials, source, h) {
                Ok(i) => {
                    time += h;
                    a.steps += 1;
                    a.iterations += i.iterations;
                    a.heat_change += i.heat_change;
                    a.boundary_loss += i.boundary_loss;
                    a.source_energy += i.source_energy;
                    a.balance_residual += i.balance_residual;
                    a.max_temperature = a.max_temperature.max(i.max_temperature);
                    a.last_dt = h;
                    dt = (h * growth).min(dt_max);
                }
                Err(e) => {
                    a.rejected += 1;
                    dt = h / 4.0;
                    if dt < 1e-12 * duration.max(dt_first) || a.rejected > 200 {
                        return Err(format!("thermal advance stalled at t = {time:e} s of {duration:e} s: {e}"));
                    }
                }
            }
        }
        Ok(a)
    }

}


/// Largest stable step of the explicit (forward Euler) scheme on this field:
/// min over matter cells of ρ Cp / (2 k Σ_a 1/Δx_a²) (s), surface terms ignored.
/// For the stiffness comparison: the implicit solver has no such limit.
pub fn explicit_dt_limit(grid: &Grid, t: &[f64], rho: &[f64], mat: &[u16], materials: &[Material]) -> Result<f64, String> {
    check_cells(grid.cells(), t, rho, mat, materials.len())?;
    let props = ThermalProps::all(materials)?;
    let s: f64 = grid.dx.iter().map(|d| 1.0 / (d * d)).sum();
    let mut lim = f64::INFINITY;
    for c in 0..t.len() {
        if mat[c] == VACUUM {
            continue;
        }
        let p = &props[mat[c] as usize];
        let k = p.k.at(t[c]);
        if k > 0.0 {
            lim = lim.min(rho[c] * p.cp.at(t[c]) / (2.0 * k * s));
        }
    }
    Ok(lim)
}

/// The stop rule and under-relaxation of the Picard iteration on k(T), ρCp(T) (shared by
/// the serial step and `parallel::conduction`): a pass is accepted when the problem is
/// linear, when its largest change is below `tol` (K) or when only one pass is allowed;
/// otherwise the next iterate is under-relaxed, ω halved (down to 1/8) each time the
/// change fails to shrink below 0.7 of the last one.
pub(crate) struct PicardControl {
    maxit: usize,
    tol: f64,
    omega: f64,
    prev_change: f64,
}

impl PicardControl {
    pub(crate) fn new(maxit: usize, tol: f64) -> Self {
        PicardControl { maxit, tol, omega: 1.0, prev_change: f64::INFINITY }
    }

    /// After pass `it` (1-based) with largest change `change` (K): `None` accepts the
    /// pass, `Some(ω)` asks for another pass relaxed by ω; an error when `maxit` passes
    /// did not converge (`dt` in s, for the message).
    pub(crate) fn after_pass(&mut self, it: usize, change: f64, linear: bool, dt: f64) -> Result<Option<f64>, String> {
        if linear || change < self.tol || self.maxit == 1 {
            return Ok(None);
        }
        if change > 0.7 * self.prev_change {
            self.omega = (0.5 * self.omega).max(0.125);
        }
        self.prev_change = change;
        if it == self.maxit {
            return Err(format!(
                "thermal Picard iteration did not converge in {} passes (last change {change:.3e} K > {:.1e} K) at dt = {dt:e} s: retry with a smaller step",
                self.maxit, self.tol
            ));
        }
        Ok(Some(self.omega))
    }
}
