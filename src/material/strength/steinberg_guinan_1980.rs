//! Steinberg–Guinan strength: D. J. Steinberg, S. G. Cochran, M. W. Guinan, "A
//! constitutive model for metals applicable at high-strain rate", J. Appl. Phys. 51 (1980)
//! 1498; parameters as tabulated in Steinberg, "Equation of state and strength
//! properties of selected materials", LLNL UCRL-MA-106439 (1991/1996).
//!
//!   G = G0 [1 + A p η^{-1/3} − B (T − 300 K)],
//!   Y = Y0 [1 + β εp]^n [1 + A p η^{-1/3} − B (T − 300 K)],  Y0 [1 + β εp]^n ≤ Ymax,
//!
//! η = ρ/ρ0, A = G'_p/G0 (= Y'_p/Y0, the paper's assumption), B = −G'_T/G0; G = Y = 0 at
//! and above melting. Validity: strain rates ≳ 1e5 1/s (the model is rate-independent,
//! fitted to shock and high-rate data), pressures to ~ 100s of GPa, T up to melting.
//! Choices here: the initial plastic strain εi of the paper is taken as 0; the melting
//! temperature is the material's constant T_m (the paper's Lindemann T_m(ρ) needs
//! constants the spec does not carry); the bracket is clamped at ≥ 0 (deep tension or
//! far above 300 K it would otherwise turn negative).

/// Steinberg–Guinan parameters (SI).
#[derive(Clone, Debug, PartialEq)]
pub struct SteinbergGuinan {
    /// G0 (Pa).
    pub g0: f64,
    /// Y0 (Pa).
    pub y0: f64,
    /// Ymax (Pa): cap on the work-hardened Y0 [1 + β εp]^n.
    pub y_max: f64,
    /// Hardening constant β (-).
    pub beta: f64,
    /// Hardening exponent n (-).
    pub n: f64,
    /// A = G'_p/G0 (1/Pa).
    pub a: f64,
    /// B = −G'_T/G0 (1/K).
    pub b: f64,
    /// Reference density ρ0 (kg/m³).
    pub rho0: f64,
    /// Melting temperature (K); None: never melts.
    pub t_melt: Option<f64>,
}

impl SteinbergGuinan {
    /// The common pressure–temperature factor 1 + A p η^{-1/3} − B (T − 300), ≥ 0.
    #[inline]
    pub fn factor(&self, rho: f64, p: f64, t: f64) -> f64 {
        if matches!(self.t_melt, Some(tm) if t >= tm) {
            return 0.0;
        }
        let eta = rho / self.rho0;
        (1.0 + self.a * p / eta.cbrt() - self.b * (t - 300.0)).max(0.0)
    }
    /// G(ρ, p, T) (Pa).
    #[inline]
    pub fn shear_modulus(&self, rho: f64, p: f64, t: f64) -> f64 {
        self.g0 * self.factor(rho, p, t)
    }
    /// Y(εp, ρ, p, T) (Pa).
    #[inline]
    pub fn yield_strength(&self, eps_p: f64, rho: f64, p: f64, t: f64) -> f64 {
        self.hardened(eps_p) * self.factor(rho, p, t)
    }
    /// The work-hardened Y0 [1 + β εp]^n ≤ Ymax (Pa).
    #[inline]
    pub fn hardened(&self, eps_p: f64) -> f64 {
        (self.y0 * (1.0 + self.beta * eps_p.max(0.0)).powf(self.n)).min(self.y_max)
    }
}
