//! Strength of solids (METHOD.md §3): hypoelastic stress deviator with the objective
//! Jaumann rate, Prandtl–Reuss flow, von Mises yield with Wilkins' radial return, and the
//! yield/shear models a material chooses (`StrengthSpec`):
//! - `perfectly_plastic`: Y(T), G(T) from the material's tables, zero at melting;
//! - `steinberg_guinan_1980`: pressure/temperature dependent G and Y, work hardening, Ymax;
//! - `johnson_cook_1983`: strain hardening, strain rate, homologous temperature.
//!
//! The kernel [`StrengthModel::update`] is a plain per-particle function the hydro step
//! calls once per particle and step; it allocates nothing. Cost (release build, one
//! core, measured by `strength_update_cost` in the tests in --release): see the
//! README of this module's report; roughly 60–120 flops plus one `powf` per hardening
//! model evaluation.
//!
//! Energy bookkeeping: `update` returns the plastic (dissipated) work per unit mass
//! Δw = ½ (Y_n + Y_{n+1}) Δεp / ρ (= Y Δεp / ρ for perfect plasticity), exact for
//! proportional straining. If the energy equation advances e with the pressure work only,
//! add Δw to e (the recoverable shear energy s:s/(4Gρ), [`elastic_shear_energy`], then sits
//! outside e and belongs in the energy balance); if it already uses the full stress power
//! P:D, Δw is contained in it and must not be added again.

pub mod johnson_cook_1983;
pub mod perfectly_plastic;
pub mod steinberg_guinan_1980;
pub mod tensor;

pub use johnson_cook_1983::JohnsonCook;
pub use perfectly_plastic::PerfectlyPlastic;
pub use steinberg_guinan_1980::SteinbergGuinan;
pub use tensor::{max_principal, principal_stresses, von_mises};

use crate::material::{Material, Phase, StrengthSpec};

/// A material's strength model, resolved from its `StrengthSpec` (SI throughout).
#[derive(Clone, Debug, PartialEq)]
pub enum StrengthModel {
    PerfectlyPlastic(PerfectlyPlastic),
    SteinbergGuinan(SteinbergGuinan),
    JohnsonCook(JohnsonCook),
}

impl StrengthModel {
    /// The strength model of `m`; `None` for liquids and gases, for a material without a
    /// strength spec, and for a spec that cannot be resolved (see [`Self::try_from_material`]
    /// for the reason).
    pub fn from_material(m: &Material) -> Option<StrengthModel> {
        Self::try_from_material(m).ok().flatten()
    }

    /// As [`Self::from_material`], with an error naming what is missing or impossible.
    pub fn try_from_material(m: &Material) -> Result<Option<StrengthModel>, String> {
        if m.phase != Phase::Solid {
            return Ok(None);
        }
        let Some(spec) = &m.strength else { return Ok(None) };
        let model = match spec {
            StrengthSpec::PerfectlyPlastic => StrengthModel::PerfectlyPlastic(PerfectlyPlastic::from_material(m)),
            StrengthSpec::SteinbergGuinan { g0, y0, y_max, beta, n, a, b } => {
                if !(*g0 > 0.0 && *y0 >= 0.0 && *y_max >= *y0 && *beta >= 0.0 && *n >= 0.0) {
                    return Err(format!(
                        "material '{}': Steinberg-Guinan needs g0 > 0, 0 <= y0 <= y_max, beta >= 0, n >= 0 \
                         (got g0 {g0}, y0 {y0}, y_max {y_max}, beta {beta}, n {n})",
                        m.name
                    ));
                }
                StrengthModel::SteinbergGuinan(SteinbergGuinan {
                    g0: *g0,
                    y0: *y0,
                    y_max: *y_max,
                    beta: *beta,
                    n: *n,
                    a: *a,
                    b: *b,
                    rho0: m.density,
                    t_melt: m.solid_limit_temperature(),
                })
            }
            StrengthSpec::JohnsonCook { a, b, n, c, m: mm, eps_dot0, t_ref } => {
                let Some(tm) = m.solid_limit_temperature() else {
                    return Err(format!(
                        "material '{}': Johnson-Cook needs a melting_temperature (T* = (T - T_ref)/(T_m - T_ref))",
                        m.name
                    ));
                };
                if !(tm > *t_ref && *eps_dot0 > 0.0 && *a >= 0.0 && *b >= 0.0 && *n > 0.0 && *mm > 0.0) {
                    return Err(format!(
                        "material '{}': Johnson-Cook needs T_m > t_ref, eps_dot0 > 0, a, b >= 0, n, m > 0",
                        m.name
                    ));
                }
                StrengthModel::JohnsonCook(JohnsonCook {
                    a: *a,
                    b: *b,
                    n: *n,
                    c: *c,
                    m: *mm,
                    eps_dot0: *eps_dot0,
                    t_ref: *t_ref,
                    t_melt: tm,
                    shear: m.shear_modulus.clone(),
                    youngs: m.youngs_modulus.clone(),
                    poisson: m.poisson_ratio.clone(),
                })
            }
        };
        Ok(Some(model))
    }

    /// Shear modulus G at density `rho` (kg/m³), pressure `p` (Pa), temperature `t` (K), Pa.
    #[inline]
    pub fn shear_modulus(&self, rho: f64, p: f64, t: f64) -> f64 {
        match self {
            StrengthModel::PerfectlyPlastic(m) => m.shear_modulus(t),
            StrengthModel::SteinbergGuinan(m) => m.shear_modulus(rho, p, t),
            StrengthModel::JohnsonCook(m) => m.shear_modulus(t),
        }
    }

    /// Yield strength Y (Pa) at equivalent plastic strain `eps_p`, density, pressure,
    /// temperature and equivalent strain rate `strain_rate` (1/s).
    #[inline]
    pub fn yield_strength(&self, eps_p: f64, rho: f64, p: f64, t: f64, strain_rate: f64) -> f64 {
        match self {
            StrengthModel::PerfectlyPlastic(m) => m.yield_strength(t),
            StrengthModel::SteinbergGuinan(m) => m.yield_strength(eps_p, rho, p, t),
            StrengthModel::JohnsonCook(m) => m.yield_strength(eps_p, t, strain_rate),
        }
    }

    /// G and the yield function of one update with the state-dependent factor evaluated
    /// once: Steinberg–Guinan's p–T factor (a cube root) is shared by G and by every Y the
    /// radial return evaluates (the same products as [`Self::shear_modulus`] and
    /// [`Self::yield_strength`], so the same bits); the other models as they are.
    #[inline]
    fn frozen(&self, rho: f64, p: f64, t: f64) -> (f64, f64) {
        match self {
            StrengthModel::SteinbergGuinan(m) => {
                let fac = m.factor(rho, p, t);
                (m.g0 * fac, fac)
            }
            _ => (self.shear_modulus(rho, p, t), 0.0),
        }
    }

    /// [`Self::yield_strength`] with the factor of [`Self::frozen`].
    #[inline]
    fn yield_frozen(&self, fac: f64, eps_p: f64, rho: f64, p: f64, t: f64, strain_rate: f64) -> f64 {
        match self {
            StrengthModel::SteinbergGuinan(m) => m.hardened(eps_p) * fac,
            _ => self.yield_strength(eps_p, rho, p, t, strain_rate),
        }
    }

    /// Whether Y depends on the plastic strain (the radial return then solves for Δεp).
    #[inline]
    fn hardens(&self) -> bool {
        match self {
            StrengthModel::PerfectlyPlastic(_) => false,
            StrengthModel::SteinbergGuinan(m) => m.beta > 0.0 && m.n > 0.0 && m.y_max > m.y0,
            StrengthModel::JohnsonCook(m) => m.b > 0.0,
        }
    }

    /// One step of the stress deviator of one particle.
    ///
    /// `s`: deviatoric stress, Voigt (xx, yy, zz, xy, yz, zx), Pa, updated in place;
    /// `eps_p`: equivalent plastic strain, updated; `l[i][j] = ∂u_i/∂x_j` (1/s) over the
    /// step; `dt` (s); `rho` (kg/m³), `p` (Pa), `t` (K) of the particle (end of step).
    /// Returns the plastic work per unit mass (J/kg) — see the module doc for where it goes.
    ///
    /// 1. Jaumann co-rotation s ← Q s Qᵀ, Q the Hughes–Winget rotation of W = (L − Lᵀ)/2;
    /// 2. elastic trial s ← s + 2G dt D', D' = sym(L) − tr(L)/3 I;
    /// 3. Wilkins' radial return: with J = s:s, if J > (2/3) Y², s ← s sqrt(2/3) Y / sqrt(J),
    ///    Δεp = (σ_vm,trial − Y)/(3G) (with hardening, Y = Y(εp + Δεp) solved for Δεp).
    /// Melted (G = 0) or Y = 0: s = 0 (a liquid carries no deviator).
    #[inline]
    pub fn update(&self, s: &mut [f64; 6], eps_p: &mut f64, l: &[[f64; 3]; 3], dt: f64, rho: f64, p: f64, t: f64) -> f64 {
        let (d, rate) = tensor::deviatoric_rate(l);
        let (g, fac) = self.frozen(rho, p, t);
        if !(g > 0.0) {
            *s = [0.0; 6];
            return 0.0;
        }
        tensor::rotate_jaumann(s, l, dt);
        let k = 2.0 * g * dt;
        for i in 0..6 {
            s[i] += k * d[i];
        }
        let jj = tensor::ddot(s);
        let y_n = self.yield_frozen(fac, *eps_p, rho, p, t, rate);
        if jj <= 2.0 / 3.0 * y_n * y_n {
            return 0.0;
        }
        let svm = (1.5 * jj).sqrt();
        if !(y_n > 0.0) {
            // no strength left: the whole deviator flows away
            *s = [0.0; 6];
            *eps_p += svm / (3.0 * g);
            return 0.0;
        }
        let (dep, y_new) = if self.hardens() {
            self.return_hardening(svm, g, fac, *eps_p, y_n, rho, p, t, rate)
        } else {
            ((svm - y_n) / (3.0 * g), y_n)
        };
        let f = y_new / svm; // = sqrt(2/3) Y / sqrt(J)
        for v in s.iter_mut() {
            *v *= f;
        }
        *eps_p += dep;
        0.5 * (y_n + y_new) * dep / rho
    }

    /// Solve σ_tr − 3G Δ = Y(εp + Δ) for Δ ∈ [0, (σ_tr − Y_n)/(3G)] (Y non-decreasing in εp:
    /// a single root) by the Illinois variant of regula falsi, to 1e-12 relative in Y.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn return_hardening(&self, svm: f64, g: f64, fac: f64, eps_p: f64, y_n: f64, rho: f64, p: f64, t: f64, rate: f64) -> (f64, f64) {
        let f = |dl: f64| svm - 3.0 * g * dl - self.yield_frozen(fac, eps_p + dl, rho, p, t, rate);
        let (mut a, mut fa) = (0.0, svm - y_n);
        let mut b = (svm - y_n) / (3.0 * g);
        let mut fb = f(b);
        if fb >= 0.0 {
            // Y did not rise over the bracket (cap reached): perfect-plastic step
            return (b, svm - 3.0 * g * b);
        }
        let mut last = 0i8;
        let tol = 1e-12 * svm;
        for _ in 0..200 {
            let c = b - fb * (b - a) / (fb - fa);
            let fc = f(c);
            if fc.abs() <= tol {
                return (c, svm - 3.0 * g * c);
            }
            if fc < 0.0 {
                b = c;
                fb = fc;
                if last == -1 {
                    fa *= 0.5;
                }
                last = -1;
            } else {
                a = c;
                fa = fc;
                if last == 1 {
                    fb *= 0.5;
                }
                last = 1;
            }
            if b - a <= 1e-15 * b {
                break;
            }
        }
        let c = 0.5 * (a + b);
        (c, svm - 3.0 * g * c)
    }
}

/// Recoverable elastic shear energy per unit mass s:s/(4Gρ) (J/kg), for the energy balance.
#[inline]
pub fn elastic_shear_energy(s: &[f64; 6], g: f64, rho: f64) -> f64 {
    if g > 0.0 {
        tensor::ddot(s) / (4.0 * g * rho)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests;
