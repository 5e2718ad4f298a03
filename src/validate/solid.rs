pub use super::harness::Metric;

// Validation metric row (one per case × metric × resolution), shared by `fpic validate`.

// Analytic references of the solid validation cases (validation/solid-*/): pure
// functions, each tested against the numbers quoted in METHOD.md §6 and the case READMEs.
//
// - [`longitudinal_wave_speed`]: c_L = sqrt((K + 4G/3)/ρ).
// - [`elastic_plastic_piston`]: the two-wave (elastic precursor + plastic shock) solution
//   of a piston driven into an elastic–perfectly plastic Mie–Grüneisen solid, from the
//   Rankine–Hugoniot jump conditions with the full normal stress P_x = p − s_xx.
// - [`gaussian_cylinder`]: quasi-static plane-strain thermoelastic stresses of a long
//   cylinder heated by T = T0 exp(−r²/2σ²) (Timoshenko & Goodier, Theory of Elasticity,
//   3rd ed. 1970, §150).
// - [`heated_slab`]: instantaneous (isochoric) heating of a free slab: p0 = Γ ρ e, and the
//   release waves meet at the centre at t = L/(2c), giving tension there.
// - [`spall_strength_from_pullback`]: the acoustic spall relation of flyer-plate tests.

/// Result of [`elastic_plastic_piston`] (SI; pressures positive in compression, the
/// longitudinal stress P_x = p − s_xx is the compressive normal stress).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PistonSolution {
    /// Elastic precursor speed (m/s) into the material at rest.
    pub elastic_speed: f64,
    /// Pressure (mean compressive stress) behind the precursor — the HEL pressure (Pa).
    pub elastic_pressure: f64,
    /// Normal stress P_x behind the precursor — the Hugoniot elastic limit (Pa).
    pub elastic_stress: f64,
    /// Particle velocity behind the precursor (m/s).
    pub elastic_velocity: f64,
    /// Density behind the precursor (kg/m³).
    pub elastic_density: f64,
    /// Plastic shock speed in the laboratory frame (m/s).
    pub plastic_speed: f64,
    /// Pressure behind the plastic shock (Pa).
    pub plastic_pressure: f64,
    /// Normal stress P_x behind the plastic shock (Pa).
    pub plastic_stress: f64,
    /// Density behind the plastic shock (kg/m³).
    pub plastic_density: f64,
    /// Specific internal energy behind the plastic shock (J/kg).
    pub plastic_energy: f64,
}

/// An elastic–perfectly plastic solid with a Mie–Grüneisen EOS on a linear Us–up
/// Hugoniot (SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PistonMaterial {
    /// Shear modulus (Pa).
    pub g: f64,
    /// Yield strength (Pa).
    pub y: f64,
    /// Reference density (kg/m³).
    pub rho0: f64,
    /// Γ0 (Γρ = Γ0 ρ0).
    pub gamma0: f64,
    /// Bulk sound speed c0 (m/s).
    pub c0: f64,
    /// Hugoniot slope s.
    pub s: f64,
}

/// The piston aluminium of METHOD.md §6: G 28.6 GPa, Y 0.26 GPa, ρ0 2.79 g/cm³, Γ 2,
/// c0 5.33 km/s, s 1.34.
pub fn method_piston_material() -> PistonMaterial {
    PistonMaterial { g: 28.6e9, y: 0.26e9, rho0: 2790.0, gamma0: 2.0, c0: 5330.0, s: 1.34 }
}

/// How the elastic deviator follows the compression in uniaxial strain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StrainMeasure {
    /// s_xx = −(4/3) G ln(ρ/ρ0): what the hypoelastic rate form ds/dt = 2G D' integrates to
    /// (the fpic kernel, `material::strength`).
    Logarithmic,
    /// s_xx = −(4/3) G (1 − ρ0/ρ): the small-strain (engineering) form.
    Engineering,
}

/// Mie–Grüneisen pressure on a linear Us–up Hugoniot (Meyers, Dynamic Behavior of
/// Materials, 1994, §5): p = p_H + Γ0 ρ0 (e − e_H), η = 1 − ρ0/ρ,
/// p_H = ρ0 c0² η/(1 − sη)², e_H = p_H η/(2ρ0). Pa.
pub fn mie_gruneisen_pressure(rho: f64, e: f64, rho0: f64, c0: f64, s: f64, gamma0: f64) -> f64 {
    let eta = 1.0 - rho0 / rho;
    let ph = rho0 * c0 * c0 * eta / (1.0 - s * eta).powi(2);
    let eh = ph * eta / (2.0 * rho0);
    ph + gamma0 * rho0 * (e - eh)
}

/// Hugoniot pressure and energy parts of [`mie_gruneisen_pressure`]: p = a + Γ0 ρ0 e.
fn mg_offset(m: &PistonMaterial, rho: f64) -> f64 {
    mie_gruneisen_pressure(rho, 0.0, m.rho0, m.c0, m.s, m.gamma0)
}

/// Two-wave solution of a piston moving at `u_piston` (m/s) into the solid at rest
/// (ρ0, e = 0, p = 0, s = 0). Jumps: ρ_a (D − u_a) = ρ_b (D − u_b) = j,
/// P_b − P_a = j (u_b − u_a), e_b − e_a = ½ (P_a + P_b)(1/ρ_a − 1/ρ_b), with
/// P = p − s_xx, p = p_MG(ρ, e) and s_xx = −(2/3) Y on and beyond the elastic limit.
/// The energy e is the total specific internal energy (elastic shear energy included), as
/// a hydrocode whose energy equation uses the full stress power holds it.
/// Errors: a piston too slow to exceed the HEL (only an elastic wave) or bad input.
pub fn elastic_plastic_piston(m: &PistonMaterial, u_piston: f64, strain: StrainMeasure) -> Result<PistonSolution, String> {
    if !(m.g > 0.0 && m.y > 0.0 && m.rho0 > 0.0 && m.c0 > 0.0 && u_piston > 0.0) {
        return Err("piston: need G, Y, rho0, c0 and the piston speed > 0".into());
    }
    let eps_y = m.y / (2.0 * m.g);
    let rho1 = match strain {
        StrainMeasure::Logarithmic => m.rho0 * eps_y.exp(),
        StrainMeasure::Engineering => m.rho0 / (1.0 - eps_y),
    };
    let (v0, v1) = (1.0 / m.rho0, 1.0 / rho1);
    let sd = 2.0 / 3.0 * m.y; // −s_xx on the surface
    let gr = m.gamma0 * m.rho0;
    // p1 = a1 + Γρ0 e1, e1 = ½ (p1 + sd)(v0 − v1)  → linear in p1
    let h1 = 0.5 * (v0 - v1);
    let p1 = (mg_offset(m, rho1) + gr * h1 * sd) / (1.0 - gr * h1);
    let big_p1 = p1 + sd;
    let eta1 = 1.0 - m.rho0 / rho1;
    let d1 = (big_p1 / (m.rho0 * eta1)).sqrt();
    let u1 = eta1 * d1;
    let e1 = h1 * big_p1;
    if u_piston <= u1 {
        return Err(format!(
            "piston: {u_piston} m/s does not exceed the elastic limit velocity {u1:.3} m/s (single elastic wave)"
        ));
    }
    // plastic shock: given ρ2 → p2 (linear), j² = (P2 − P1)/(v1 − v2), u2 = u1 + (P2 − P1)/j
    let state2 = |rho2: f64| {
        let v2 = 1.0 / rho2;
        let h = 0.5 * (v1 - v2);
        let p2 = (mg_offset(m, rho2) + gr * (e1 + h * (big_p1 + sd))) / (1.0 - gr * h);
        let big_p2 = p2 + sd;
        let j = ((big_p2 - big_p1) / (v1 - v2)).sqrt();
        (p2, big_p2, j, u1 + (big_p2 - big_p1) / j, e1 + h * (big_p1 + big_p2))
    };
    let (mut lo, mut hi) = (rho1 * (1.0 + 1e-12), rho1 * 1.0001);
    // bracket: grow hi until the velocity exceeds the piston's (stop before 1/s compression)
    let rho_lim = m.rho0 / (1.0 - 1.0 / m.s.max(1e-6)) * 0.999;
    while state2(hi).3 < u_piston {
        lo = hi;
        hi = rho1 + 2.0 * (hi - rho1);
        if m.s > 1.0 && hi >= rho_lim || hi > 100.0 * m.rho0 {
            return Err("piston: no plastic shock state found (piston too fast for the Hugoniot)".into());
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if state2(mid).3 < u_piston {
            lo = mid
        } else {
            hi = mid
        }
        if hi - lo <= 1e-14 * hi {
            break;
        }
    }
    let rho2 = 0.5 * (lo + hi);
    let (p2, big_p2, j, _, e2) = state2(rho2);
    Ok(PistonSolution {
        elastic_speed: d1,
        elastic_pressure: p1,
        elastic_stress: big_p1,
        elastic_velocity: u1,
        elastic_density: rho1,
        plastic_speed: u1 + j / rho1,
        plastic_pressure: p2,
        plastic_stress: big_p2,
        plastic_density: rho2,
        plastic_energy: e2,
    })
}

/// Free-surface velocity (m/s) after a plastic shock state reaches a free face: the
/// simple-wave release u_fs = u + ∫ C dρ/ρ (C² = dP_x/dρ along the path, Lagrangian
/// sound speed of the uniaxial-strain release) from the shocked state (ρ `rho`, normal
/// stress `px` = p − s_xx, particle velocity `u`, plastic strain `eps_p`) to P_x = 0.
/// Path: de = P_x dρ/ρ², ds_xx = −(4/3) G dρ/ρ (tension-positive deviator), |s_xx| ≤ 2Y/3
/// with reverse plastic flow (dεp = (2/3)|dρ|/ρ); p = Mie–Grüneisen on the Hugoniot of `m`
/// ([`mie_gruneisen_pressure`]); `moduli(ρ, p, e, εp)` gives (G, Y) (Pa). The release
/// first unloads elastically by Δs_xx = 4Y/3 at the longitudinal impedance, then
/// plastically at the bulk one, so an elastic–plastic solid does not double the particle
/// velocity (Asay & Chhabildas, "Shock Waves and High-Strain-Rate Phenomena in Metals",
/// 1981: the release wave of 6061-T6 is elastic–plastic with a quasi-elastic front);
/// for G = 0 this is the fluid isentrope.
pub fn free_surface_release(m: &PistonMaterial, rho: f64, px: f64, u: f64, eps_p: f64, moduli: impl Fn(f64, f64, f64, f64) -> (f64, f64)) -> f64 {
    let pm = |r: f64, e: f64| mie_gruneisen_pressure(r, e, m.rho0, m.c0, m.s, m.gamma0);
    // the shocked state on the compressive yield surface: s_xx = −2Y/3, p = P_x + s_xx
    let (mut r, mut ep) = (rho, eps_p);
    let y0 = moduli(r, px, 0.0, ep).1;
    let mut s = -2.0 / 3.0 * y0;
    let p_start = px + s;
    // e from the EOS at (ρ, p): p is linear in e
    let (a0, a1) = (pm(r, 0.0), pm(r, 1.0));
    let mut e = (p_start - a0) / (a1 - a0);
    let mut big = px;
    let mut uf = u;
    let n = 200_000;
    let dr = (r - m.rho0 * 0.9) / n as f64;
    for _ in 0..n {
        let rn = r - dr;
        let e_n = e - big * dr / (r * r);
        let p_n = pm(rn, e_n);
        let (g, y) = moduli(rn, p_n, e_n, ep);
        let mut s_n = s + 4.0 / 3.0 * g * dr / r;
        if s_n.abs() > 2.0 / 3.0 * y {
            s_n = s_n.signum() * 2.0 / 3.0 * y;
            ep += 2.0 / 3.0 * dr / r;
        }
        let big_n = p_n - s_n;
        let c2 = (big - big_n) / dr;
        let du = c2.max(0.0).sqrt() * dr / r;
        if big_n <= 0.0 {
            // interpolate to P_x = 0 within the step
            return uf + du * big / (big - big_n);
        }
        uf += du;
        (r, e, s, big) = (rn, e_n, s_n, big_n);
    }
    uf
}

/// Longitudinal (P-wave) speed sqrt((K + 4G/3)/ρ), m/s.
pub fn longitudinal_wave_speed(k: f64, g: f64, rho: f64) -> f64 {
    ((k + 4.0 / 3.0 * g) / rho).sqrt()
}

/// Quasi-static thermoelastic stresses (σ_r, σ_θ, σ_z) in Pa at radius `r` of a long solid
/// cylinder in plane strain (ε_z = 0) heated by T − T_ref = T0 exp(−r²/2σ²), with the
/// outer free radius `b` (None: an infinite body). Timoshenko & Goodier §150 with
/// ∫0^r T r dr = T0 σ² (1 − exp(−r²/2σ²)):
///   σ_r = αE/(1−ν) [F(b)/b² − F(r)/r²],  σ_θ = αE/(1−ν) [F(b)/b² + F(r)/r² − T(r)],
///   σ_z = ν (σ_r + σ_θ) − αE T(r)  (plane strain),  F(r) = ∫0^r T r dr.
/// Centre (b → ∞): σ_r = σ_θ = −αE T0/(2(1−ν)); the hoop stress peaks at
/// +0.10912 αE T0/(1−ν) at r = 2.5352 σ ([`gaussian_cylinder_peak_hoop`]).
pub fn gaussian_cylinder(r: f64, sigma: f64, t0: f64, alpha: f64, e: f64, nu: f64, b: Option<f64>) -> (f64, f64, f64) {
    let k = alpha * e / (1.0 - nu);
    let x = r * r / (2.0 * sigma * sigma);
    let temp = t0 * (-x).exp();
    // F(r)/r² = T0 (1 − e^{−x})/(2x), with the x → 0 limit T0/2 (series to avoid 0/0)
    let f_over_r2 = if x < 1e-6 { t0 * (0.5 - x / 4.0 + x * x / 12.0) } else { t0 * (-(-x).exp_m1()) / (2.0 * x) };
    let outer = match b {
        Some(b) => {
            let xb = b * b / (2.0 * sigma * sigma);
            t0 * (-(-xb).exp_m1()) / (2.0 * xb)
        }
        None => 0.0,
    };
    let sr = k * (outer - f_over_r2);
    let st = k * (outer + f_over_r2 - temp);
    let sz = nu * (sr + st) - alpha * e * temp;
    (sr, st, sz)
}

/// Peak of the infinite-body hoop stress: (coefficient c, radius/σ) with
/// σ_θ,max = c αE T0/(1−ν); c = max over x of (1 − e^{−x})/(2x) − e^{−x}, x = r²/2σ²,
/// found by golden-section search.
pub fn gaussian_cylinder_peak_hoop() -> (f64, f64) {
    let f = |rho: f64| {
        let x = 0.5 * rho * rho;
        (-(-x).exp_m1()) / (2.0 * x) - (-x).exp()
    };
    golden_max(f, 1.0, 5.0)
}

/// The maximum of a unimodal `f` on [a, b] by golden-section search: (f(r), r).
fn golden_max(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> (f64, f64) {
    let gr = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..200 {
        let c = b - gr * (b - a);
        let d = a + gr * (b - a);
        if f(c) > f(d) {
            b = d
        } else {
            a = c
        }
    }
    let r = 0.5 * (a + b);
    (f(r), r)
}

/// The instantaneously heated free slab (thickness `l`, m): specific energy `e` (J/kg)
/// deposited at constant volume in a body at rest of density `rho` with Grüneisen Γ0,
/// bulk modulus `k` and shear modulus `g` (0 for a fluid).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct HeatedSlab {
    /// Initial pressure Γ ρ e (Pa); with Γ0 = 3αK/(ρ Cp) this is 3Kα ΔT.
    pub p0: f64,
    /// Wave speed c = sqrt((K + 4G/3)/ρ) (m/s) of the uniaxial-strain release.
    pub c: f64,
    /// Time at which the two release waves meet at the centre, L/(2c) (s).
    pub t_tension: f64,
    /// Normal stress σ_x at the centre just after the meeting (tension +, Pa): +p0.
    pub centre_tension_x: f64,
    /// Mean tension tr(σ)/3 at the centre then (Pa): p0 (K − 4G/3)/(K + 4G/3) (elastic).
    pub centre_mean_tension: f64,
    /// |s_xx| reached at the centre (Pa): (8/3) G p0/(K + 4G/3); elastic while ≤ 2Y/3.
    pub centre_deviator: f64,
}

/// Reference of the heated free slab (linear elastic release in uniaxial strain).
pub fn heated_slab(rho: f64, e: f64, gamma0: f64, k: f64, g: f64, l: f64) -> HeatedSlab {
    let p0 = gamma0 * rho * e;
    let m = k + 4.0 / 3.0 * g;
    let c = (m / rho).sqrt();
    HeatedSlab {
        p0,
        c,
        t_tension: l / (2.0 * c),
        centre_tension_x: p0,
        centre_mean_tension: p0 * (k - 4.0 / 3.0 * g) / m,
        centre_deviator: 8.0 / 3.0 * g * p0 / m,
    }
}

/// Free-surface pull-back Δu_fs (m/s) of a spall at the tension `sigma_sp` (Pa) in an
/// elastic–plastic solid: the Romanchenko–Stepanov relation σ_sp = ρ0 c_b Δu_fs/(1 + c_b/c_l)
/// (J. Appl. Mech. Tech. Phys. 21 (1980) 555; Kanel, Int. J. Fract. 163 (2010) 173, eq. 1):
/// the release reaching the face is elastic (c_l) ahead of the spall signal's plastic part
/// (bulk c_b). Δu = σ_sp (1/c_b + 1/c_l)/ρ0, 9 % below the acoustic 2σ_sp/(ρ0 c_b) for Al.
pub fn pullback_for_spall_strength(rho0: f64, c_b: f64, c_l: f64, sigma_sp: f64) -> f64 {
    sigma_sp * (1.0 / c_b + 1.0 / c_l) / rho0
}

/// Spall strength from the free-surface pull-back Δu_fs in the acoustic approximation,
/// σ_sp = ½ ρ0 c Δu_fs (Kanel et al. 1996; c the bulk sound speed, Pa).
pub fn spall_strength_from_pullback(rho0: f64, c: f64, du_fs: f64) -> f64 {
    0.5 * rho0 * c * du_fs
}


// ------------------------------------------------------------------ validation cases
//
// Each case builds its problem from `material::library` and drives it like the solver's
// dynamic phase ([`SolidRun`]: the hydro stage with the materials' strength hook
// `solver::stages::StrengthHook`, then `solver::stages::DamageStage`), at level 0, 1, 2
// (coarse to fine), and compares with the references above. One-dimensional cases run
// the scene's x-geometry on 2 × 2 periodic cells across (uniaxial strain, as the scenes'
// periodic y, z); the cylinder is a 2D section, one periodic cell along its axis.

use crate::grid::{Boundary, Grid};
use crate::hydro::{HydroParams, HydroStage};
use crate::material::eos::Eos;
use crate::material::Material;
use crate::particles::init::{fill, CellInit};
use crate::particles::{DamageFields, Particles, StrengthFields};
use crate::solver::stage::{Stage, State};
use crate::solver::relax::{default_damping_time, relax, QuasiStatic};
use crate::solver::stages::{DamageStage, StrengthHook};
use std::time::Instant;

fn check_level(level: usize) -> Result<(), String> {
    // 3: a finer level to check the asymptotic range (`--levels 1 --levels 2 --levels 3`)
    if level > 3 {
        Err(format!("validation level {level}: only 0, 1, 2, 3 exist"))
    } else {
        Ok(())
    }
}

#[allow(clippy::too_many_arguments)]
fn metric(case: &str, res: &str, cells: usize, rt: f64, name: &str, value: f64, reference: f64, error: f64, tol: f64) -> Metric {
    Metric { case: case.into(), metric: name.into(), resolution: res.into(), cells, value, reference, error, tolerance: tol, runtime_s: rt }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// A solid problem stepped like the solver's dynamic phase: hydro (with the materials'
/// strength models when `strength`), then Kanel damage (when `damage`), explicit steps
/// at the CFL limit (the first at a tenth of it).
struct SolidRun {
    st: State,
    hydro: HydroStage,
    damage: Option<DamageStage>,
    steps: usize,
    last_dt: f64,
}

impl SolidRun {
    fn new(grid: Grid, mats: Vec<Material>, strength: bool, damage: bool, cfl: f64, init: impl Fn([f64; 3]) -> Option<CellInit>) -> Result<SolidRun, String> {
        // the solver's expansion viscosity of solids (`numerics.q_expansion` default)
        let q_exp = if strength || damage { crate::solver::stages::Q_EXPANSION_SOLID } else { 0.0 };
        let mut hydro = HydroStage::new(&grid, &mats, HydroParams { cfl, q_exp, ..HydroParams::default() })?;
        if strength {
            hydro = hydro.with_deviator(Box::new(StrengthHook::new(&mats)?));
        }
        let mut p = fill(&grid, &hydro.eos, init)?;
        let n = p.len();
        if strength {
            p.strength = Some(StrengthFields { s: std::array::from_fn(|_| vec![0.0; n]), eps_p: vec![0.0; n] });
        }
        let damage = if damage {
            let vp = p.material.iter().map(|&m| mats[m as usize].damage.as_ref().map(|d| d.vp0).unwrap_or(0.0)).collect();
            p.damage = Some(DamageFields { vp, sigma_max: vec![0.0; n], fractured: vec![0; n] });
            Some(DamageStage::new(&mats)?)
        } else {
            None
        };
        hydro.prepare(&grid, &mut p);
        let st = State::at_rest(grid, mats, p);
        Ok(SolidRun { st, hydro, damage, steps: 0, last_dt: 0.0 })
    }

    fn p(&self) -> &Particles {
        &self.st.particles
    }

    /// One step, not past `t_stop`.
    fn step(&mut self, t_stop: f64) -> Result<f64, String> {
        let (mut dt, _) = self.hydro.cfl_limit(&self.st.grid, &self.st.particles);
        if self.steps == 0 {
            dt *= 0.1;
        }
        let dt = dt.min(t_stop - self.st.time);
        if !(dt > 0.0) {
            return Err(format!("no admissible time step at t = {:.4e} s", self.st.time));
        }
        self.hydro.run(&mut self.st, dt).map_err(|e| format!("step {}: {e}", self.steps))?;
        if let Some(d) = self.damage.as_mut() {
            d.run(&mut self.st, dt).map_err(|e| format!("step {}: {e}", self.steps))?;
        }
        self.st.time += dt;
        self.steps += 1;
        self.last_dt = dt;
        Ok(dt)
    }

    /// Step to `t_end`, calling `each` after every step.
    fn run_to(&mut self, t_end: f64, max_steps: usize, mut each: impl FnMut(&mut SolidRun)) -> Result<(), String> {
        while self.st.time < t_end * (1.0 - 1e-12) {
            self.step(t_end)?;
            each(self);
            if self.steps > max_steps {
                return Err(format!("more than {max_steps} steps at t = {:.4e} s", self.st.time));
            }
        }
        Ok(())
    }

    /// Pressure of particle `i` from the EOS at its current (ρ, e) — the stored one is
    /// that of the start of the last step.
    fn pressure(&self, i: usize) -> f64 {
        let p = self.p();
        let m = p.material[i] as usize;
        let ke = 0.5 * (p.u[0][i].powi(2) + p.u[1][i].powi(2) + p.u[2][i].powi(2));
        let eos = &self.hydro.eos[m];
        let pr = eos.eval(p.rho[i], (p.e[i] - ke).max(eos.min_energy(p.rho[i]))).p;
        // as the hydro's EOS pass: a fractured particle carries no tension
        if p.damage.as_ref().is_some_and(|d| d.fractured[i] != 0) {
            pr.max(0.0)
        } else {
            pr
        }
    }

    /// Deviator component `k` (Voigt) of particle `i` (0 without strength).
    fn dev(&self, k: usize, i: usize) -> f64 {
        self.p().strength.as_ref().map(|s| s.s[k][i]).unwrap_or(0.0)
    }

    /// Mass-weighted means over the particles in the x-cell column `ix` of (u_x, p, σ_xx)
    /// (σ_xx = s_xx − p, tension positive); None for an empty column.
    fn column(&self, ix: usize, cols: &[Vec<usize>]) -> Option<[f64; 3]> {
        let p = self.p();
        let (mut m, mut a) = (0.0, [0.0; 3]);
        for &i in &cols[ix] {
            let pr = self.pressure(i);
            let w = p.mass[i];
            m += w;
            a[0] += w * p.u[0][i];
            a[1] += w * pr;
            a[2] += w * (self.dev(0, i) - pr);
        }
        (m > 0.0).then(|| [a[0] / m, a[1] / m, a[2] / m])
    }

    /// Particle indices per x-cell column.
    fn columns(&self) -> Vec<Vec<usize>> {
        let g = &self.st.grid;
        let p = self.p();
        let mut cols = vec![Vec::new(); g.n[0]];
        for i in 0..p.len() {
            let ix = ((p.x[0][i] - g.origin[0]) / g.dx[0]).floor();
            if ix >= 0.0 && (ix as usize) < g.n[0] {
                cols[ix as usize].push(i);
            }
        }
        cols
    }

    /// The x-profile: (cell centre x, u_x, p, σ_xx) of every non-empty column.
    fn profile(&self) -> Vec<(f64, [f64; 3])> {
        let g = &self.st.grid;
        let cols = self.columns();
        (0..g.n[0]).filter_map(|ix| self.column(ix, &cols).map(|v| (g.origin[0] + (ix as f64 + 0.5) * g.dx[0], v))).collect()
    }
}

/// Where `f` first reaches `level` scanning a profile from its last point to its first
/// (from the undisturbed side), by linear interpolation; None if it never does.
fn crossing_from_right(xs: &[(f64, f64)], level: f64) -> Option<f64> {
    let above = |v: f64| v >= level;
    let n = xs.len();
    (1..n).rev().find(|&k| above(xs[k - 1].1) && !above(xs[k].1)).map(|k| {
        let (a, b) = (xs[k - 1], xs[k]);
        a.0 + (a.1 - level) / (a.1 - b.1) * (b.0 - a.0)
    })
}

/// First time a series (t, v) rises through `level` (linear interpolation).
fn first_rise(ts: &[(f64, f64)], level: f64) -> Option<f64> {
    (1..ts.len()).find(|&k| ts[k - 1].1 < level && ts[k].1 >= level).map(|k| {
        let (a, b) = (ts[k - 1], ts[k]);
        a.0 + (level - a.1) / (b.1 - a.1) * (b.0 - a.0)
    })
}

fn mean_where(prof: &[(f64, [f64; 3])], c: usize, lo: f64, hi: f64) -> f64 {
    let v: Vec<f64> = prof.iter().filter(|q| q.0 > lo && q.0 < hi).map(|q| q.1[c]).collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// A 1D grid along x: `n` cells over [x0, x1], 2 × 2 periodic cells across.
fn grid_1d(x0: f64, x1: f64, n: usize, bx: Boundary) -> Grid {
    let dx = (x1 - x0) / n as f64;
    let mut g = Grid::new([x0, 0.0, 0.0], [dx; 3], [n, 2, 2]);
    g.boundary = [bx, Boundary::Periodic, Boundary::Periodic];
    g
}

/// solid-elastic-wave (validation/solid-elastic-wave): a 1 mm tungsten driver at 1 m/s
/// strikes a 19 mm tungsten bar (Steinberg–Guinan, through the solver's strength hook);
/// the front speed between the probes x = 5 and 15 mm from the arrival of the half
/// amplitude (u = 0.25 m/s, half of the 0.5 m/s the wave carries) against
/// sqrt((K + 4G/3)/ρ) with K = ρ c² of the EOS and G of the strength model at the
/// initial state. 100·2^level cells over 20 mm.
pub fn elastic_wave_tungsten(level: usize) -> Result<Vec<Metric>, String> {
    check_level(level)?;
    let t0 = Instant::now();
    let n = 100 << level;
    let w = crate::material::library::tungsten();
    let g = grid_1d(0.0, 20e-3, n, Boundary::Free);
    let dx = g.dx[0];
    let e0 = crate::solver::init::energy_for_temperature(&crate::material::eos::build(&w.eos, &w)?, w.density, 300.0);
    let mut run = SolidRun::new(g, vec![w.clone()], true, false, 0.3, |x| {
        Some(CellInit { body: (x[0] > 1e-3) as u16, material: 0, rho: w.density, e_internal: e0, u: [if x[0] < 1e-3 { 1.0 } else { 0.0 }, 0.0, 0.0] })
    })?;
    let st0 = run.hydro.eos[0].eval(w.density, e0);
    let gm = crate::material::strength::StrengthModel::from_material(&w).ok_or("tungsten has no strength model")?.shear_modulus(w.density, st0.p, st0.t);
    let c_ref = longitudinal_wave_speed(w.density * st0.c * st0.c, gm, w.density);
    let probes = [5e-3, 15e-3];
    let ix: Vec<usize> = probes.iter().map(|x| (x / dx) as usize).collect();
    let mut hist: [Vec<(f64, f64)>; 2] = [vec![(0.0, 0.0)], vec![(0.0, 0.0)]];
    run.run_to(3.2e-6, 100_000, |r| {
        let cols = r.columns();
        for k in 0..2 {
            let u = r.column(ix[k], &cols).map(|v| v[0]).unwrap_or(0.0);
            hist[k].push((r.st.time, u));
        }
    })?;
    let t5 = first_rise(&hist[0], 0.25).ok_or("the wave never reached x = 5 mm")?;
    let t15 = first_rise(&hist[1], 0.25).ok_or("the wave never reached x = 15 mm")?;
    // probe positions: the centres of their cells
    let xc = |k: usize| (ix[k] as f64 + 0.5) * dx;
    let c = (xc(1) - xc(0)) / (t15 - t5);
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({} steps)", run.steps);
    Ok(vec![metric("solid-elastic-wave", &res, n * 4, rt, "longitudinal_speed", c, c_ref, rel(c, c_ref), 0.01)])
}

/// solid-piston (validation/solid-piston): the METHOD.md §6 elastic–perfectly plastic
/// aluminium at −100 m/s onto a rigid wall at x = 0 (the 100 m/s piston), 200·2^level cells
/// over 20 mm. Front positions (half-HEL pressure for the precursor, half of the jump
/// between the plateaus for the plastic wave) at 1.1 and 2.2 μs give the speeds in the
/// wall frame (the reference's minus 100 m/s); the plateaus at 2.2 μs: pressure and
/// normal stress σ_x between the fronts (middle half), pressure behind the plastic wave
/// (x in [0.25, 0.75] of its position). Reference: [`elastic_plastic_piston`], log strain.
pub fn piston(level: usize) -> Result<Vec<Metric>, String> {
    check_level(level)?;
    let t0 = Instant::now();
    let n = 200 << level;
    let mut m = crate::material::library::aluminium();
    let pm = method_piston_material();
    m.name = "piston-al".into();
    m.density = pm.rho0;
    m.shear_modulus = Some(crate::material::Prop::Const(pm.g));
    m.yield_strength = Some(crate::material::Prop::Const(pm.y));
    m.eos = crate::material::EosSpec::MieGruneisen { c0: pm.c0, s: pm.s, gamma0: pm.gamma0 };
    m.strength = Some(crate::material::StrengthSpec::PerfectlyPlastic);
    m.melting_temperature = None;
    m.damage = None;
    let reference = elastic_plastic_piston(&pm, 100.0, StrainMeasure::Logarithmic)?;
    let g = grid_1d(0.0, 20e-3, n, Boundary::Wall);
    let e0 = crate::solver::init::energy_for_temperature(&crate::material::eos::build(&m.eos, &m)?, m.density, 300.0);
    let mut run = SolidRun::new(g, vec![m.clone()], true, false, 0.3, |_| Some(CellInit { body: 0, material: 0, rho: m.density, e_internal: e0, u: [-100.0, 0.0, 0.0] }))?;
    let fronts = |r: &SolidRun| -> Result<(f64, f64, Vec<(f64, [f64; 3])>), String> {
        let prof = r.profile();
        let pr: Vec<(f64, f64)> = prof.iter().map(|q| (q.0, q.1[1])).collect();
        let xe = crossing_from_right(&pr, 0.5 * reference.elastic_pressure).ok_or("no elastic front")?;
        let behind: Vec<(f64, f64)> = pr.iter().cloned().filter(|q| q.0 < xe).collect();
        let xp = crossing_from_right(&behind, 0.5 * (reference.elastic_pressure + reference.plastic_pressure)).ok_or("no plastic front")?;
        Ok((xe, xp, prof))
    };
    let (t1, t2) = (1.1e-6, 2.2e-6);
    run.run_to(t1, 200_000, |_| {})?;
    let (xe1, xp1, _) = fronts(&run)?;
    run.run_to(t2, 200_000, |_| {})?;
    let (xe2, xp2, prof) = fronts(&run)?;
    let ce = (xe2 - xe1) / (t2 - t1);
    let cp = (xp2 - xp1) / (t2 - t1);
    let w = xe2 - xp2;
    let p1 = mean_where(&prof, 1, xp2 + 0.25 * w, xe2 - 0.25 * w);
    let sx1 = -mean_where(&prof, 2, xp2 + 0.25 * w, xe2 - 0.25 * w);
    let p2 = mean_where(&prof, 1, 0.25 * xp2, 0.75 * xp2);
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({} steps)", run.steps);
    let c = n * 4;
    let (ce_ref, cp_ref) = (reference.elastic_speed - 100.0, reference.plastic_speed - 100.0);
    Ok(vec![
        metric("solid-piston", &res, c, rt, "plastic_pressure", p2, reference.plastic_pressure, rel(p2, reference.plastic_pressure), 0.03),
        metric("solid-piston", &res, c, rt, "elastic_pressure", p1, reference.elastic_pressure, rel(p1, reference.elastic_pressure), 0.03),
        metric("solid-piston", &res, c, rt, "hel_normal_stress", sx1, reference.elastic_stress, rel(sx1, reference.elastic_stress), 0.03),
        metric("solid-piston", &res, c, rt, "elastic_speed_wall_frame", ce, ce_ref, rel(ce, ce_ref), 0.03),
        metric("solid-piston", &res, c, rt, "plastic_speed_wall_frame", cp, cp_ref, rel(cp, cp_ref), 0.03),
    ])
}

/// ∫ Cp dT from `t0` to `t1` (J/kg) of `m`'s heat-capacity table (Simpson, 1000 panels).
fn heat_content(m: &Material, t0: f64, t1: f64) -> f64 {
    let n = 1000;
    let h = (t1 - t0) / n as f64;
    let mut s = m.heat_capacity.at(t0) + m.heat_capacity.at(t1);
    for k in 1..n {
        s += if k % 2 == 1 { 4.0 } else { 2.0 } * m.heat_capacity.at(t0 + k as f64 * h);
    }
    s * h / 3.0
}

/// Centre columns of a slab symmetric about x = 0 (the two cells either side).
fn centre_columns(g: &Grid) -> [usize; 2] {
    let k = ((0.0 - g.origin[0]) / g.dx[0]).round() as usize;
    [k - 1, k]
}

/// solid-heated-slab (validation/solid-heated-slab): a 4 mm aluminium slab (Steinberg–
/// Guinan) heated at constant volume to 400 K, free faces; 100·2^level cells over 5 mm.
/// (1) the time at which the centre normal stress σ_x first turns tensile against
/// L/(2 c_L), c_L = sqrt(c² + 4G/(3ρ)) (EOS c, strength-model G) of the state at the
/// releases' half amplitude, where they meet at that moment;
/// (2) the initial pressure against Γ0 ρ0 ∫Cp dT from the material's Cp table.
pub fn heated_slab_case(level: usize) -> Result<Vec<Metric>, String> {
    check_level(level)?;
    let t0 = Instant::now();
    let n = 100 << level;
    let m = crate::material::library::aluminium();
    let l = 4e-3;
    let g = grid_1d(-2.5e-3, 2.5e-3, n, Boundary::Free);
    let eos = crate::material::eos::build(&m.eos, &m)?;
    let e0 = crate::solver::init::energy_for_temperature(&eos, m.density, 400.0);
    let mut run = SolidRun::new(g.clone(), vec![m.clone()], true, false, 0.3, |x| {
        (x[0].abs() < 0.5 * l).then_some(CellInit { body: 0, material: 0, rho: m.density, e_internal: e0, u: [0.0; 3] })
    })?;
    let crate::material::EosSpec::MieGruneisen { gamma0, .. } = m.eos else { return Err("aluminium: expected a Mie-Grüneisen EOS".into()) };
    let p0_ref = gamma0 * m.density * heat_content(&m, 300.0, 400.0);
    let st0 = eos.eval(m.density, e0);
    let sg = crate::material::strength::StrengthModel::from_material(&m).ok_or("no strength model")?;
    let gm = sg.shear_modulus(m.density, st0.p, st0.t);
    let c_l = (st0.c * st0.c + 4.0 * gm / (3.0 * m.density)).sqrt();
    // σ_x = 0 at the centre is the meeting of the half-amplitude levels of the two
    // releases (σ_x = −p0/2 each); in a simple wave a level travels at the characteristic
    // speed of its own state, which the release has stretched by Δε = p0/(2ρ0 c_L²): the
    // EOS sound speed and the Steinberg–Guinan G (∝ 1 + A p) are lower there than at the
    // head, L/(2 c_L), by ≈ 0.4 % in all — the limit of the metric as Δx → 0
    let deps = 0.5 * st0.p / (m.density * c_l * c_l);
    let rho_h = m.density * (-deps).exp();
    let st_h = eos.eval(rho_h, e0 - 0.75 * st0.p * deps / m.density);
    let c_h = (st_h.c * st_h.c + 4.0 * sg.shear_modulus(rho_h, st_h.p, st_h.t) / (3.0 * rho_h)).sqrt();
    // Lagrangian speed ρ c/ρ0 through the L/2 of matter between face and centre
    let t_ref = l / (2.0 * c_h * rho_h / m.density);
    let cc = centre_columns(&g);
    let centre = |r: &SolidRun| -> [f64; 3] {
        let cols = r.columns();
        let a = r.column(cc[0], &cols).unwrap_or([f64::NAN; 3]);
        let b = r.column(cc[1], &cols).unwrap_or([f64::NAN; 3]);
        [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])]
    };
    let p_init = centre(&run)[1];
    let mut hist = vec![(0.0, centre(&run)[2])];
    run.run_to(1.3 * t_ref, 200_000, |r| hist.push((r.st.time, centre(r)[2])))?;
    let t_tension = first_rise(&hist, 0.0).ok_or("the centre never went into tension")?;
    let rt = t0.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({} steps)", run.steps);
    let c = n * 4;
    Ok(vec![
        metric("solid-heated-slab", &res, c, rt, "time_of_central_tension", t_tension, t_ref, rel(t_tension, t_ref), 0.02),
        metric("solid-heated-slab", &res, c, rt, "initial_pressure", p_init, p0_ref, rel(p_init, p0_ref), 0.02),
    ])
}

/// Outcome of one run of the spall pair ([`spall_slab`]).
struct SpallRun {
    /// Fractured particles at the end.
    fractured: usize,
    /// Largest |x|/L of the fractured particles at t_meet + 0.8 L/c (end of the first
    /// tension episode, before the spalled halves ring).
    extent: f64,
    /// The model's fracture zone half-width / L: the points whose tension lasts ≥ t_f(p0),
    /// (L − c t_f)/(2L) (the tension at x lasts (L − 2|x|)/c; the relief wave from the
    /// centre spall arrives just as the damage there completes, so this is an upper bound).
    extent_ref: f64,
    /// Largest |x| of the first fractured particles, in cells.
    first_offset_cells: f64,
    first_time: f64,
    /// L/(2c) + t_f(p0).
    first_time_ref: f64,
    /// Centre tension, median over the middle 60 % of the hold (Pa).
    tension: f64,
    /// Largest centre tension up to t_meet + 0.8 L/c (Pa): p0 exactly, above it the
    /// overshoot of the meeting releases (the scheme's ringing).
    peak: f64,
    p0: f64,
    res: String,
    cells: usize,
    runtime: f64,
}

/// Lagrangian sound speed ρ c/ρ0 (m/s) at the pressure `p_level` (Pa) of the release
/// isentrope (de = p/ρ² dρ) from the state (`rho0`, `e0`) at rest: the speed at which that
/// level of a simple release wave runs into the material (Riemann). Steps of 1e-6 ρ0 in
/// density, the crossing interpolated linearly.
pub fn release_level_speed(eos: &crate::material::eos::EosModel, rho0: f64, e0: f64, p_level: f64) -> f64 {
    let (mut rho, mut e) = (rho0, e0);
    let mut s = eos.eval(rho, e);
    if s.p <= p_level {
        return s.c;
    }
    let d = 1e-6 * rho0;
    for _ in 0..1_000_000 {
        let (r1, e1) = (rho - d, e - s.p / (rho * rho) * d);
        let s1 = eos.eval(r1, e1);
        if s1.p <= p_level {
            let w = (s.p - p_level) / (s.p - s1.p);
            return ((rho + w * (r1 - rho)) * (s.c + w * (s1.c - s.c))) / rho0;
        }
        (rho, e, s) = (r1, e1, s1);
    }
    rho * s.c / rho0
}

/// The spall pair of solid-heated-slab: the same slab without strength (fluid release:
/// the centre tension is p0, held for L/c), Kanel damage on, heated at constant volume to
/// p0 = `factor` σ*, σ* the tension that fractures in exactly the hold time L/c0
/// (`Kanel::time_to_fracture`).
fn spall_slab(level: usize, factor: f64) -> Result<SpallRun, String> {
    check_level(level)?;
    let t0 = Instant::now();
    let n = 100 << level;
    let m = crate::material::library::aluminium();
    let l = 4e-3;
    let g = grid_1d(-2.5e-3, 2.5e-3, n, Boundary::Free);
    let dx = g.dx[0];
    let kan = crate::material::damage::Kanel::from_material(&m).ok_or("aluminium has no damage model")?;
    let crate::material::EosSpec::MieGruneisen { gamma0, c0, .. } = m.eos else { return Err("aluminium: expected a Mie-Grüneisen EOS".into()) };
    // σ*: t_f(σ*) = L/c0
    let hold = l / c0;
    let s_star = kan.tension_for_fracture_in(hold);
    let p0 = factor * s_star;
    // isochoric at ρ0: p = Γ0 ρ0 e (the Hugoniot terms vanish)
    let e0 = p0 / (gamma0 * m.density);
    let mut run = SolidRun::new(g.clone(), vec![m.clone()], false, true, 0.3, |x| {
        (x[0].abs() < 0.5 * l).then_some(CellInit { body: 0, material: 0, rho: m.density, e_internal: e0, u: [0.0; 3] })
    })?;
    let c = run.hydro.eos[0].eval(m.density, e0).c;
    // the centre tension first exceeds the growth threshold σ_th(ξ0) when the levels
    // p = (p0 − σ_th)/2 of the two releases meet there, each at its own characteristic
    // speed (σ_th = 0: the σ_x = 0 level of `heated_slab_case`)
    let p_level = 0.5 * (p0 - kan.threshold(kan.spec.vp0 * kan.rho0));
    let t_meet = 0.5 * l / release_level_speed(&run.hydro.eos[0], m.density, e0, p_level);
    let t_f = kan.time_to_fracture(p0);
    let cc = centre_columns(&g);
    let (mut first, mut first_offset, mut extent) = (None, f64::NAN, 0.0f64);
    let mut tension: Vec<f64> = Vec::new();
    let mut peak = f64::NEG_INFINITY;
    let fractured_x = |r: &SolidRun| -> Vec<f64> {
        let p = r.p();
        p.damage.as_ref().map(|d| (0..p.len()).filter(|&i| d.fractured[i] != 0).map(|i| p.x[0][i]).collect()).unwrap_or_default()
    };
    run.run_to(1.2e-6, 200_000, |r| {
        let t = r.st.time;
        if t < t_meet + 0.8 * hold {
            let cols = r.columns();
            let v: Vec<f64> = cc.iter().filter_map(|&k| r.column(k, &cols).map(|v| -v[1])).collect();
            let sc = v.iter().sum::<f64>() / v.len().max(1) as f64;
            peak = peak.max(sc);
            if t > t_meet + 0.2 * hold {
                tension.push(sc);
            }
        }
        let xs = fractured_x(r);
        if first.is_none() && !xs.is_empty() {
            first = Some(t);
            first_offset = xs.iter().map(|x| x.abs()).fold(0.0, f64::max) / dx;
        }
        if t <= t_meet + 0.8 * hold {
            extent = xs.iter().map(|x| x.abs() / l).fold(extent, f64::max);
        }
    })?;
    let fractured = fractured_x(&run).len();
    tension.sort_by(f64::total_cmp);
    Ok(SpallRun {
        fractured,
        extent,
        extent_ref: ((l - c * t_f) / (2.0 * l)).max(0.0),
        first_offset_cells: first_offset,
        first_time: first.unwrap_or(f64::NAN),
        first_time_ref: t_meet + t_f,
        tension: tension.get(tension.len() / 2).copied().unwrap_or(f64::NAN),
        peak,
        p0,
        res: format!("{n}x2x2 ({} steps)", run.steps),
        cells: n * 4,
        runtime: t0.elapsed().as_secs_f64(),
    })
}

/// solid-heated-slab spall pair: p0 = 0.8 σ* — no fracture, and the centre tension is
/// p0 (median of the hold, 2 %) with its peak at most 3 % above it (the ringing of the
/// meeting releases: the damage rate goes as σ_max^{α−1}, α = 4, and 1.03³ = 1.09, a 10 %
/// faster damage at most); p0 = 1.25 σ* — fracture, first at the centre (within a cell
/// of it), confined to the model's zone (within 2 % of L of [`SpallRun::extent_ref`]),
/// first fracture time against t_th + t_f(p0).
pub fn heated_slab_spall(level: usize) -> Result<Vec<Metric>, String> {
    let case = "solid-heated-slab-spall";
    let b = spall_slab(level, 0.8)?;
    let a = spall_slab(level, 1.25)?;
    let rt = a.runtime + b.runtime;
    let (res, cells) = (&b.res, b.cells);
    let missing = (a.fractured == 0) as u8 as f64;
    let t_err = if a.first_time.is_finite() { rel(a.first_time, a.first_time_ref) } else { f64::INFINITY };
    let off = if a.first_offset_cells.is_finite() { a.first_offset_cells } else { f64::INFINITY };
    Ok(vec![
        metric(case, res, cells, rt, "centre_tension_below", b.tension, b.p0, rel(b.tension, b.p0), 0.02),
        metric(case, res, cells, rt, "centre_tension_peak_below", b.peak, b.p0, (b.peak / b.p0 - 1.0).max(0.0), 0.03),
        metric(case, res, cells, rt, "fractured_particles_below", b.fractured as f64, 0.0, b.fractured as f64, 0.0),
        metric(case, res, cells, rt, "fracture_missing_above", missing, 0.0, missing, 0.0),
        metric(case, res, cells, rt, "first_fracture_offset_cells_above", off, 0.5, (off - 0.5).max(0.0), 0.5),
        metric(case, res, cells, rt, "fracture_extent_over_l_above", a.extent, a.extent_ref, (a.extent - a.extent_ref).max(0.0), 0.02),
        metric(case, res, cells, rt, "first_fracture_time_above", a.first_time, a.first_time_ref, t_err, 0.05),
    ])
}

/// Peak of the finite-b hoop stress: (σ_θ,max in units of αE T0/(1−ν), its radius / σ),
/// by golden-section search of [`gaussian_cylinder`] over r ∈ [σ, 5σ].
pub fn gaussian_cylinder_peak_hoop_finite(b_over_sigma: f64) -> (f64, f64) {
    let f = |r: f64| gaussian_cylinder(r, 1.0, 1.0, 1.0, 1.0, 0.0, Some(b_over_sigma)).1;
    golden_max(f, 1.0, 5.0)
}

/// solid-heated-cylinder (validation/solid-heated-cylinder): a graphite cylinder
/// (b = 10 mm, constant Cp, elastic) heated instantaneously at constant volume to
/// T = 300 K + T0 exp(−r²/2σ²), T0 = 50 K, σ = 1 mm, in plane strain (one periodic cell
/// along the axis), free outer surface; 44·2^level cells over 22 mm. The waves are damped
/// out by the solver's between-pulse relaxation ([`crate::solver::relax`]: du/dt = −u/τ_d,
/// the removed kinetic energy leaves the system, the internal energy and so the thermal
/// strains are untouched) with its default τ_d = T_0/(4π), T_0 = 2·2b/c_L ≈ 15 μs for the
/// diameter 2b, until the kinetic energy is below 1e-8 of its peak. Reference: [`gaussian_cylinder`] with the finite b, with the moduli
/// the scheme uses (K = ρ0 c0² of the EOS, G of the strength model: E = 9KG/(3K + G),
/// ν = (3K − 2G)/(2(3K + G))) and the expansion the EOS implies, α = Γ0 ρ0 Cp/(3K), so that
/// αE T0/(1−ν) = Γ0 ρ0 Cp T0 (1 − 2ν)/(1 − ν). Metrics: centre σ_xx, σ_yy (mean of the 4
/// central particles vs the reference at their positions); the peak of σ_yy along the
/// x axis (rows y = ±Δx/2; parabola through the largest value and its neighbours) and
/// its radius.
pub fn heated_cylinder(level: usize) -> Result<Vec<Metric>, String> {
    check_level(level)?;
    let t_start = Instant::now();
    let n = 44 << level;
    let half = 11e-3;
    let dx = 2.0 * half / n as f64;
    let mut g = Grid::new([-half, -half, 0.0], [dx; 3], [n, n, 1]);
    g.boundary = [Boundary::Free, Boundary::Free, Boundary::Periodic];
    let mut m = crate::material::library::graphite();
    m.name = "graphite-const-cp".into();
    let cp = 711.6;
    m.heat_capacity = crate::material::Prop::Const(cp);
    let (sig, t0, b) = (1e-3, 50.0, 10e-3);
    let eos = crate::material::eos::build(&m.eos, &m)?;
    let rho0 = m.density;
    let e_of = |t: f64| crate::solver::init::energy_for_temperature(&eos, rho0, t);
    let mut run = SolidRun::new(g.clone(), vec![m.clone()], true, false, 0.3, |x| {
        let r2 = x[0] * x[0] + x[1] * x[1];
        (r2 < b * b).then(|| CellInit { body: 0, material: 0, rho: rho0, e_internal: e_of(300.0 + t0 * (-r2 / (2.0 * sig * sig)).exp()), u: [0.0; 3] })
    })?;
    // the reference is that of the body simulated: the disc of the particles' area (the
    // cell-centre fill r < b is a staircase whose area differs from πb² at first order in
    // Δx, erratically with n, and the centre stress depends on b through F(b)/b²)
    let b = {
        let p = run.p();
        ((0..p.len()).map(|i| p.volume(i)).sum::<f64>() / (dx * std::f64::consts::PI)).sqrt()
    };
    let crate::material::EosSpec::MieGruneisen { gamma0, c0, .. } = m.eos else { return Err("graphite: expected a Mie-Grüneisen EOS".into()) };
    let kb = rho0 * c0 * c0;
    let gm = crate::material::strength::StrengthModel::from_material(&m).ok_or("graphite has no strength model")?.shear_modulus(rho0, 0.0, 300.0);
    let e_mod = 9.0 * kb * gm / (3.0 * kb + gm);
    let nu = (3.0 * kb - 2.0 * gm) / (2.0 * (3.0 * kb + gm));
    let alpha = gamma0 * rho0 * cp / (3.0 * kb);
    let unit = alpha * e_mod * t0 / (1.0 - nu);
    let q = QuasiStatic { damping_time: default_damping_time(2.0 * b, longitudinal_wave_speed(kb, gm, rho0)), tolerance: 1e-8, max_steps: 100_000, max_retries: 8 };
    let r = relax(&mut run.st, &mut [&mut run.hydro as &mut dyn Stage], &q)?;
    if !r.converged {
        return Err(format!("solid-heated-cylinder: the relaxation did not converge in {} steps (kinetic energy {:.1e} of its peak)", r.steps, r.final_ke_ratio));
    }
    run.steps += r.steps;
    let g2 = run.st.grid.clone();
    run.hydro.prepare(&g2, &mut run.st.particles);
    let p = run.p();
    let sf = p.strength.as_ref().ok_or("no strength fields")?;
    let stress = |i: usize| (sf.s[0][i] - p.p[i], sf.s[1][i] - p.p[i]);
    // the reference σ_xx, σ_yy at (x, y) from σ_r, σ_θ
    let exact = |x: f64, y: f64| {
        let r = (x * x + y * y).sqrt();
        let (sr, st, _) = gaussian_cylinder(r, sig, 1.0, 1.0, 1.0, 0.0, Some(b));
        let (c2, s2) = if r > 0.0 { (x * x / (r * r), y * y / (r * r)) } else { (0.5, 0.5) };
        (unit * (sr * c2 + st * s2), unit * (sr * s2 + st * c2))
    };
    let (mut cn, mut cr, mut k) = (0.0, 0.0, 0.0);
    for i in 0..p.len() {
        if p.x[0][i].abs() < dx && p.x[1][i].abs() < dx {
            let (sx, sy) = stress(i);
            let (ex, ey) = exact(p.x[0][i], p.x[1][i]);
            cn += 0.5 * (sx + sy);
            cr += 0.5 * (ex + ey);
            k += 1.0;
        }
    }
    if k == 0.0 {
        return Err("no particle at the centre".into());
    }
    let (centre, centre_ref) = (cn / k, cr / k);
    // σ_yy along the x axis, per x column (rows y = ±Δx/2)
    let mut row = vec![(0.0, 0.0, 0.0); n];
    for i in 0..p.len() {
        if p.x[1][i].abs() < dx && p.x[0][i] > 0.0 {
            let ix = ((p.x[0][i] + half) / dx) as usize;
            if ix < n {
                let (_, sy) = stress(i);
                row[ix].0 += p.x[0][i];
                row[ix].1 += sy;
                row[ix].2 += 1.0;
            }
        }
    }
    let pts: Vec<(f64, f64)> = row.iter().filter(|v| v.2 > 0.0).map(|v| (v.0 / v.2, v.1 / v.2)).collect();
    let km = (0..pts.len()).max_by(|&a, &b| pts[a].1.total_cmp(&pts[b].1)).ok_or("no particles on the x axis")?;
    if km == 0 || km + 1 >= pts.len() {
        return Err("hoop stress peak at the end of the row".into());
    }
    // parabola through three points
    let (x0, y0, x1, y1, x2, y2) = (pts[km - 1].0, pts[km - 1].1, pts[km].0, pts[km].1, pts[km + 1].0, pts[km + 1].1);
    let d1 = (y1 - y0) / (x1 - x0);
    let d2 = (y2 - y1) / (x2 - x1);
    let a2 = (d2 - d1) / (x2 - x0);
    let (r_pk, s_pk) = if a2 < 0.0 {
        let xv = 0.5 * (x0 + x1) - d1 / (2.0 * a2);
        (xv, y1 + d1 * (xv - x1) + a2 * (xv - x0) * (xv - x1))
    } else {
        (x1, y1)
    };
    let (c_pk, r_ref) = gaussian_cylinder_peak_hoop_finite(b / sig);
    let s_ref = c_pk * unit;
    let r_ref = r_ref * sig;
    let rt = t_start.elapsed().as_secs_f64();
    let res = format!("{n}x{n}x1 ({} steps)", run.steps);
    let c = n * n;
    let case = "solid-heated-cylinder";
    Ok(vec![
        // the first metric carries the minimum order (harness): the peak hoop stress; the
        // centre stress reaches the ~1e-4 floor of the linear reference at 176²–352²
        // (validation/solid-heated-cylinder/README.md)
        metric(case, &res, c, rt, "peak_hoop_stress", s_pk, s_ref, rel(s_pk, s_ref), 0.05),
        metric(case, &res, c, rt, "centre_stress", centre, centre_ref, rel(centre, centre_ref), 0.05),
        metric(case, &res, c, rt, "peak_hoop_radius", r_pk, r_ref, rel(r_pk, r_ref), 0.05),
    ])
}


/// Linear interpolation of a time trace `tr` (times increasing) at `t`, clamped at its ends.
fn trace_at(tr: &[(f64, f64)], t: f64) -> f64 {
    let k = tr.partition_point(|q| q.0 < t);
    if k == 0 {
        return tr.first().map_or(f64::NAN, |q| q.1);
    }
    if k == tr.len() {
        return tr[k - 1].1;
    }
    let ((t0, u0), (t1, u1)) = (tr[k - 1], tr[k]);
    if t1 > t0 {
        u0 + (u1 - u0) * (t - t0) / (t1 - t0)
    } else {
        u1
    }
}

/// The elastic precursor's plateau in a free-surface velocity trace `tr` (time, u_fs):
/// u_fs at the top of the elastic front — the flattest point between the elastic and the
/// plastic rise, where the slope (u(t + δ) − u(t − δ))/(2δ) is least for t in
/// [`t_a`, `t_b`] — averaged over [t − δ, t + δ]. This is how the HEL is read from a
/// measured profile (σ_HEL = ½ ρ0 c_L u_fs at the precursor's top; Kanel, Int. J. Fract.
/// 163 (2010) 173): in the exact solution the plateau is flat and any point of it gives
/// the step, while a fixed window between the arrivals also takes in the foot of a
/// smeared plastic front. NaN without samples in [t_a, t_b].
pub fn precursor_plateau(tr: &[(f64, f64)], t_a: f64, t_b: f64, delta: f64) -> f64 {
    let best = tr
        .iter()
        .filter(|q| q.0 >= t_a && q.0 <= t_b)
        .map(|q| (q.0, (trace_at(tr, q.0 + delta) - trace_at(tr, q.0 - delta)) / (2.0 * delta)))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let Some((t, _)) = best else { return f64::NAN };
    let n = 16;
    (0..=n).map(|i| trace_at(tr, t - delta + 2.0 * delta * i as f64 / n as f64)).sum::<f64>() / (n + 1) as f64
}

/// solid-flyer-plate (validation/solid-flyer-plate): a 2 mm aluminium 6061-T6 flyer at
/// 400 m/s onto a 4 mm target of the same (Steinberg–Guinan strength, Kanel damage),
/// outflow faces, 180·2^level cells over 9 mm, the scene's viscosity (Q_l 0.2, Q_q 1.5).
/// The free-surface velocity u_fs (mean u_x of the target's particles within Δx of its
/// rear face) gives: the HEL step ([`precursor_plateau`] between the elastic and plastic
/// arrivals of the reference, δ = 2Δx/c_L), the peak (median over
/// [t_p + 0.15, t_p + 0.35] μs, before the flyer's release arrives), and the spall
/// pull-back Δu_fs = peak − the first minimum after it (ended by the spall signal).
/// References: [`elastic_plastic_piston`] for the symmetric impact (particle velocity
/// 200 m/s; u_fs,HEL = 2 u_HEL, acoustic doubling), [`free_surface_release`] of the
/// shocked state with the material's Steinberg–Guinan G and Y for the peak, and
/// [`pullback_for_spall_strength`] of σ_p (the Kanel spall strength at its calibration
/// rate — an estimate, 15 %). Also the spall plane: the Lagrangian (mass) coordinate of
/// the first fractured particles in the target against its middle, 2 mm (±0.5 mm).
pub fn flyer_plate(level: usize) -> Result<Vec<Metric>, String> {
    check_level(level)?;
    let t_start = Instant::now();
    let n = 180 << level;
    let m = crate::material::library::aluminium();
    let g = grid_1d(-3e-3, 6e-3, n, Boundary::Outflow);
    let dx = g.dx[0];
    let eos = crate::material::eos::build(&m.eos, &m)?;
    let e0 = crate::solver::init::energy_for_temperature(&eos, m.density, 300.0);
    let mut run = SolidRun::new(g, vec![m.clone()], true, true, 0.3, |x| {
        if x[0] > -2e-3 && x[0] < 0.0 {
            Some(CellInit { body: 0, material: 0, rho: m.density, e_internal: e0, u: [400.0, 0.0, 0.0] })
        } else if x[0] > 0.0 && x[0] < 4e-3 {
            Some(CellInit { body: 1, material: 0, rho: m.density, e_internal: e0, u: [0.0; 3] })
        } else {
            None
        }
    })?;
    // the scene's viscosity (the `[numerics]` defaults): the weak plastic shock (200 m/s
    // on c0 5.35 km/s) is spread over ~Q_l c0/(s Δu) cells by the linear term, and with
    // Q_l = 0.5 it fills the 0.1 μs between the elastic and plastic arrivals
    run.hydro.params.q_lin = 0.2;
    run.hydro.params.q_quad = 1.5;
    let crate::material::EosSpec::MieGruneisen { gamma0, c0, s: slope } = m.eos else { return Err("aluminium: expected a Mie-Grüneisen EOS".into()) };
    let crate::material::StrengthSpec::SteinbergGuinan { g0, y0, .. } = m.strength.clone().ok_or("no strength")? else { return Err("aluminium: expected Steinberg-Guinan".into()) };
    let pm = PistonMaterial { g: g0, y: y0, rho0: m.density, gamma0, c0, s: slope };
    let reference = elastic_plastic_piston(&pm, 200.0, StrainMeasure::Logarithmic)?;
    let sg = crate::material::strength::StrengthModel::from_material(&m).ok_or("aluminium has no strength model")?;
    let temp = |rho: f64, e: f64| eos.eval(rho, e + e0).t;
    let eps_shock = 2.0 / 3.0 * (reference.plastic_density / reference.elastic_density).ln();
    let peak_ref = free_surface_release(&pm, reference.plastic_density, reference.plastic_stress, 200.0, eps_shock, |rho, p, e, ep| {
        let t = temp(rho, e);
        (sg.shear_modulus(rho, p, t), sg.yield_strength(ep, rho, p, t, 1e5))
    });
    let kan = crate::material::damage::Kanel::from_material(&m).ok_or("aluminium has no damage model")?;
    let c_l = longitudinal_wave_speed(m.density * c0 * c0, g0, m.density);
    let pullback_ref = pullback_for_spall_strength(m.density, c0, c_l, kan.spec.sigma_p);
    let (t_e, t_p) = (4e-3 / reference.elastic_speed, 4e-3 / reference.plastic_speed);
    let mut ufs: Vec<(f64, f64)> = Vec::new();
    let mut spall_x: Option<f64> = None;
    run.run_to(2.5e-6, 1_000_000, |r| {
        let p = r.p();
        let xr = (0..p.len()).filter(|&i| p.body[i] == 1).map(|i| p.x[0][i] + 0.5 * p.h[0][i]).fold(f64::NEG_INFINITY, f64::max);
        let (mut mu, mut mm) = (0.0, 0.0);
        for i in 0..p.len() {
            if p.body[i] == 1 && p.x[0][i] > xr - dx {
                mu += p.mass[i] * p.u[0][i];
                mm += p.mass[i];
            }
        }
        ufs.push((r.st.time, mu / mm.max(1e-300)));
        if spall_x.is_none() {
            if let Some(d) = p.damage.as_ref() {
                let fr: Vec<usize> = (0..p.len()).filter(|&i| d.fractured[i] != 0 && p.body[i] == 1).collect();
                if !fr.is_empty() {
                    // Lagrangian coordinate: target mass to the left per unit area / ρ0
                    let area = r.st.grid.dx[1] * r.st.grid.dx[2] * 4.0;
                    let mut lag = 0.0;
                    for &i in &fr {
                        let left: f64 = (0..p.len()).filter(|&j| p.body[j] == 1 && p.x[0][j] < p.x[0][i]).map(|j| p.mass[j]).sum::<f64>() + 0.5 * p.mass[i];
                        lag += left / (m.density * area);
                    }
                    spall_x = Some(lag / fr.len() as f64);
                }
            }
        }
    })?;
    let window = |a: f64, b: f64| -> Vec<f64> { ufs.iter().filter(|q| q.0 >= a && q.0 <= b).map(|q| q.1).collect() };
    let hel = precursor_plateau(&ufs, t_e, t_p, 2.0 * dx / c_l);
    let mut pk = window(t_p + 0.15e-6, t_p + 0.35e-6);
    pk.sort_by(f64::total_cmp);
    let peak = pk.get(pk.len() / 2).copied().unwrap_or(f64::NAN);
    // the first minimum after the peak: the arrival of the spall signal ends the
    // pull-back (a rise of more than 2 % of the peak above the running minimum)
    let mut u_min = f64::INFINITY;
    for &u in &window(t_p + 0.35e-6, 2.5e-6) {
        if u < u_min {
            u_min = u;
        } else if u > u_min + 0.02 * peak {
            break;
        }
    }
    let pullback = peak - u_min;
    let rt = t_start.elapsed().as_secs_f64();
    let res = format!("{n}x2x2 ({} steps)", run.steps);
    let c = n * 4;
    let case = "solid-flyer-plate";
    let hel_ref = 2.0 * reference.elastic_velocity;
    let sx = spall_x.unwrap_or(f64::NAN);
    Ok(vec![
        metric(case, &res, c, rt, "hel_free_surface_velocity", hel, hel_ref, rel(hel, hel_ref), 0.05),
        metric(case, &res, c, rt, "peak_free_surface_velocity", peak, peak_ref, rel(peak, peak_ref), 0.02),
        metric(case, &res, c, rt, "spall_pullback", pullback, pullback_ref, rel(pullback, pullback_ref), 0.15),
        metric(case, &res, c, rt, "spall_plane_lagrangian", sx, 2e-3, if sx.is_finite() { (sx - 2e-3).abs() / 2e-3 } else { f64::INFINITY }, 0.25),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::library;

    #[test]
    fn piston_reproduces_the_method_numbers() {
        let m = method_piston_material();
        // METHOD.md §6: precursor 6.518 km/s carrying 0.366 GPa, plastic wave 5.506 km/s,
        // 1.446 GPa behind it (engineering strain, the small-strain HEL)
        let e = elastic_plastic_piston(&m, 100.0, StrainMeasure::Engineering).unwrap();
        assert!((e.elastic_speed - 6518.3).abs() < 0.5, "{e:?}");
        assert!((e.elastic_pressure - 0.3655e9).abs() < 0.001e9, "{e:?}");
        assert!((e.plastic_speed - 5505.4).abs() < 0.5, "{e:?}");
        assert!((e.plastic_pressure - 1.4455e9).abs() < 0.001e9, "{e:?}");
        // the kernel's logarithmic measure differs by < 0.05 %
        let l = elastic_plastic_piston(&m, 100.0, StrainMeasure::Logarithmic).unwrap();
        assert!((l.elastic_speed / e.elastic_speed - 1.0).abs() < 5e-4);
        assert!((l.elastic_pressure / e.elastic_pressure - 1.0).abs() < 3e-3);
        assert!((l.plastic_speed / e.plastic_speed - 1.0).abs() < 5e-5);
        assert!((l.plastic_pressure / e.plastic_pressure - 1.0).abs() < 5e-5);
        // the normal stresses carry the deviator: P_x = p + 2Y/3
        assert!((e.elastic_stress - e.elastic_pressure - 2.0 / 3.0 * m.y).abs() < 1.0);
        // jump conditions hold across both waves (mass, momentum)
        let (r0, r1, r2) = (m.rho0, e.elastic_density, e.plastic_density);
        assert!((r0 * e.elastic_speed - r1 * (e.elastic_speed - e.elastic_velocity)).abs() < 1e-6 * r0 * e.elastic_speed);
        let j = r1 * (e.plastic_speed - e.elastic_velocity);
        assert!((j - r2 * (e.plastic_speed - 100.0)).abs() < 1e-6 * j);
        assert!((e.plastic_stress - e.elastic_stress - j * (100.0 - e.elastic_velocity)).abs() < 1e-6 * e.plastic_stress);
        // the EOS holds behind the plastic wave
        let p = mie_gruneisen_pressure(r2, e.plastic_energy, m.rho0, m.c0, m.s, m.gamma0);
        assert!((p - e.plastic_pressure).abs() < 1e-6 * p);
        // a slow piston: single elastic wave → error
        assert!(elastic_plastic_piston(&m, 10.0, StrainMeasure::Logarithmic).is_err());
    }

    #[test]
    fn gaussian_cylinder_peak_and_centre() {
        let (c, r) = gaussian_cylinder_peak_hoop();
        assert!((c - 0.10912).abs() < 1e-5, "{c}");
        assert!((r - 2.5352).abs() < 1e-3, "{r}");
        // the quoted 0.109 and 2.54 are these, rounded
        assert!((c - 0.109).abs() < 0.0005 && (r - 2.54).abs() < 0.005);
        let (alpha, e, nu, t0, sig) = (4e-6, 11e9, 0.2, 500.0, 1e-3);
        let k = alpha * e * t0 / (1.0 - nu);
        let (sr, st, _) = gaussian_cylinder(0.0, sig, t0, alpha, e, nu, None);
        assert!((sr + k / 2.0).abs() < 1e-9 * k && (st + k / 2.0).abs() < 1e-9 * k);
        let (_, st, _) = gaussian_cylinder(r * sig, sig, t0, alpha, e, nu, None);
        assert!((st - c * k).abs() < 1e-9 * k);
        // a free outer radius b: σ_r(b) = 0; the centre shifts by +αE T0 σ²/((1−ν) b²)
        // (2 % of the centre value at b = 10σ)
        let b = 10.0 * sig;
        let (srb, _, _) = gaussian_cylinder(b, sig, t0, alpha, e, nu, Some(b));
        assert!(srb.abs() < 1e-12 * k);
        let (sr0, _, _) = gaussian_cylinder(0.0, sig, t0, alpha, e, nu, Some(b));
        assert!((sr0 - (-k / 2.0 + k * sig * sig / (b * b))).abs() < 1e-9 * k);
        // equilibrium dσ_r/dr = (σ_θ − σ_r)/r, checked by central differences
        for rr in [0.5e-3, 1.7e-3, 3.0e-3] {
            let h = 1e-7;
            let dsr = (gaussian_cylinder(rr + h, sig, t0, alpha, e, nu, Some(b)).0
                - gaussian_cylinder(rr - h, sig, t0, alpha, e, nu, Some(b)).0)
                / (2.0 * h);
            let (sr, st, _) = gaussian_cylinder(rr, sig, t0, alpha, e, nu, Some(b));
            assert!((dsr - (st - sr) / rr).abs() < 1e-5 * k / sig, "r {rr}");
        }
    }

    #[test]
    fn heated_slab_numbers() {
        // tungsten, 100 K of heating at constant volume: Γρe = 3Kα ΔT when Γ0 = 3αK/(ρ Cp)
        let w = library::tungsten();
        let (rho, cp, alpha) = (w.density, w.heat_capacity.at(300.0), w.expansion.at(300.0));
        let k = w.bulk_at(300.0);
        let g = w.shear_at(300.0);
        let gamma0 = 3.0 * alpha * k / (rho * cp);
        let dt = 100.0;
        let s = heated_slab(rho, cp * dt, gamma0, k, g, 10e-3);
        assert!((s.p0 - 3.0 * k * alpha * dt).abs() < 1e-9 * s.p0);
        assert!((s.c - longitudinal_wave_speed(k, g, rho)).abs() < 1e-9);
        assert!((s.t_tension - 10e-3 / (2.0 * s.c)).abs() < 1e-18);
        // fluid limit: mean tension = p0
        let f = heated_slab(rho, cp * dt, gamma0, k, 0.0, 10e-3);
        assert_eq!(f.centre_mean_tension, f.p0);
        assert_eq!(f.centre_deviator, 0.0);
    }

    #[test]
    fn precursor_plateau_reads_the_step_between_two_smeared_fronts() {
        // u = 70 (1 + tanh((t − 1)/w))/2 + 300 (1 + tanh((t − 2)/w))/2: the plateau 70 lies
        // between the fronts; with wide fronts the flattest point is where the tail of the
        // first and the foot of the second balance, still near 70
        let trace = |w: f64| -> Vec<(f64, f64)> {
            (0..3001).map(|i| i as f64 * 1e-3).map(|t| (t, 35.0 * (1.0 + ((t - 1.0) / w).tanh()) + 150.0 * (1.0 + ((t - 2.0) / w).tanh()))).collect()
        };
        let sharp = precursor_plateau(&trace(0.02), 0.9, 2.1, 0.02);
        assert!((sharp - 70.0).abs() < 1e-2, "{sharp}");
        let wide = precursor_plateau(&trace(0.15), 0.9, 2.1, 0.05);
        assert!((wide - 70.0).abs() < 0.01 * 70.0, "{wide}");
        // the old fixed window (the middle 40 % between the arrivals) reads more of the
        // plastic foot than the plateau does
        let tr = trace(0.15);
        let v: Vec<f64> = tr.iter().filter(|q| q.0 >= 1.3 && q.0 <= 1.7).map(|q| q.1).collect();
        assert!(v.iter().sum::<f64>() / v.len() as f64 > wide + 0.1);
        assert!(precursor_plateau(&tr, 5.0, 6.0, 0.05).is_nan());
        assert!((trace_at(&tr, -1.0) - tr[0].1).abs() < 1e-12 && (trace_at(&tr, 1.0005) - 0.5 * (tr[1000].1 + tr[1001].1)).abs() < 1e-9);
    }

    #[test]
    fn tungsten_longitudinal_speed() {
        // K = ρ0 c0² (the EOS's small-amplitude modulus) = 19300 × 4030² = 313.45 GPa,
        // G = 160 GPa: c_L = sqrt((313.45 + 213.33)/19300) km/s = 5.2245 km/s
        let c = longitudinal_wave_speed(19300.0 * 4030.0f64.powi(2), 160e9, 19300.0);
        assert!((c - 5224.5).abs() < 0.5, "{c}");
    }

    #[test]
    fn free_surface_release_doubles_in_a_fluid_and_falls_short_with_strength() {
        let m = method_piston_material();
        let sol = elastic_plastic_piston(&m, 200.0, StrainMeasure::Logarithmic).unwrap();
        // a fluid (G = 0) shocked to u = 200 m/s on its Hugoniot (U = c0 + s u): the
        // release isentrope doubles u within the third-order Hugoniot–isentrope difference
        let us = m.c0 + m.s * 200.0;
        let fluid = free_surface_release(&m, m.rho0 * us / (us - 200.0), m.rho0 * us * 200.0, 200.0, 0.0, |_, _, _, _| (0.0, 0.0));
        assert!((fluid / 400.0 - 1.0).abs() < 1e-3, "{fluid}");
        // constant G, Y: the elastic unloading (Δσ = 2 σ_HEL at the longitudinal impedance)
        // costs σ_HEL (1/(ρ c_b) − 1/(ρ c_L)) against the loading (acoustic estimate)
        let epp = free_surface_release(&m, sol.plastic_density, sol.plastic_stress, 200.0, 0.0, |_, _, _, _| (m.g, m.y));
        let c_l = longitudinal_wave_speed(m.rho0 * m.c0 * m.c0, m.g, m.rho0);
        let deficit = sol.elastic_stress * (1.0 / (m.rho0 * m.c0) - 1.0 / (m.rho0 * c_l));
        assert!(((400.0 - epp) / deficit - 1.0).abs() < 0.1, "deficit {} vs {deficit}", 400.0 - epp);
    }

    #[test]
    fn pullback_relation() {
        // Romanchenko–Stepanov: Δu = σ (1/c_b + 1/c_l)/ρ0; c_l = c_b is the acoustic 2σ/(ρ0 c)
        let a = pullback_for_spall_strength(2700.0, 5350.0, 5350.0, 1.2e9);
        assert!((a - 2.0 * 1.2e9 / (2700.0 * 5350.0)).abs() < 1e-9);
        assert!((spall_strength_from_pullback(2700.0, 5350.0, a) - 1.2e9).abs() < 1.0);
        let b = pullback_for_spall_strength(2700.0, 5350.0, 6540.0, 1.2e9);
        assert!((b - 151.05).abs() < 0.05, "{b}");
    }

    #[test]
    fn spall_from_pullback() {
        // Al: ρ0 2700, c 5350 m/s, Δu 166 m/s → 1.199 GPa
        assert!((spall_strength_from_pullback(2700.0, 5350.0, 166.0) - 1.19889e9).abs() < 1e5);
    }

    #[test]
    fn metric_serialises() {
        let m = Metric {
            case: "solid-piston".into(),
            metric: "elastic_speed".into(),
            resolution: "200".into(),
            cells: 200,
            value: 6500.0,
            reference: 6518.3,
            error: -0.0028,
            tolerance: 0.03,
            runtime_s: 0.1,
        };
        let s = serde_json::to_string(&m).unwrap();
        assert!(s.contains("\"case\":\"solid-piston\"") && s.contains("\"cells\":200"));
    }
}
