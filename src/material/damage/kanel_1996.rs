//! Kinetic spall (porosity) model of G. I. Kanel, S. V. Razorenov, A. V. Utkin,
//! V. E. Fortov, "Shock-wave phenomena in condensed media" (Moscow, Yanus-K, 1996), in the
//! form used by FPIC3D (Sultanov et al. 2009, ref. [5]; METHOD.md §3), with a growth
//! threshold:
//!
//!   dξ/dt = ((σ − σ_th(ξ))/(τ σ_p)) (σ_max/σ_p)^{α−1} ξ^β  for σ > σ_th(ξ), else 0,
//!   σ_th(ξ) = σ_0 ξ_1/(ξ + ξ_1).
//!
//! With σ_0 = 0 this is METHOD's formula, whose step
//! ξ^{n+1} = [ξ_n^{1−β} + (1−β) (σ/(τ σ_p)) (σ_max/σ_p)^{α−1} Δt]^{1/(1−β)} is exact for
//! σ, σ_max frozen over the step; [`Kanel::step`] takes that step with σ − σ_th(ξ_n) (the
//! threshold at the start of the step: exact for σ_0 = 0, first order in the threshold's
//! change over a step otherwise). σ is the current mean tension σ = tr(σ_ij)/3 =
//! −p + tr(s)/3 (tension positive; tr s = 0 for a deviator, so σ = −p); pores never close
//! (no compaction branch). σ_max = max over history of σ, updated before the growth. At
//! V_p ≥ V_p,crit the particle is fractured: its deviator and its tension relax to zero and
//! it bounds a free surface ([`relax_fractured`]).
//!
//! Why the threshold. Kanel's own kinetics (Kanel, Razorenov & Fortov; Kanel, Int. J.
//! Fract. 163 (2010) 173, and the 1996 book) grow the pores only above a threshold tension
//! that falls as the pores grow, dV_p/dt = −sign(p) K_f (|p| − p* V_1/(V_p + V_1))
//! (V_p + V_2) for |p| > p* V_1/(V_p + V_1) (the form as it is usually quoted; neither
//! the paper nor the book could be read here to check it [unverified]); the
//! threshold form σ_th above is that one in our variable ξ (σ_0 = p*, ξ_1 = ρ0 V_1). The
//! FPIC3D form without it grows pores at any tension: in a plate impact the whole zone
//! that sees ~1 GPa damages at once, fracture runs ahead of the relief of the first one
//! toward the free face, and the pull-back measures that damage, not the spall plane
//! (validation/solid-flyer-plate: 74/71/67 m/s at 180/360/720 cells against 151 m/s,
//! worse with refinement; with σ_0 = 1 GPa 139/142/144 m/s).
//!
//! Units: the paper's formula raises V_p to 1−β, so τ is a time only if V_p is
//! dimensionless. We apply it to the relative pore volume ξ = ρ0 V_p (pore volume per
//! unit volume of solid), τ in seconds; this is METHOD's formula with V_p in m³/kg and
//! τ' = τ ρ0^{1−β}. The state stays V_p in m³/kg (`KanelSpec`, `DamageFields`).
//!
//! Validity: plate-impact / beam-heating tension at strain rates ~1e4–1e7 1/s, load
//! durations ~10 ns–10 μs; σ_p is the spall strength at the reference rate (below).
//!
//! Calibration of the built-in constants ([`calibrate_tau`], tested): τ such that a
//! tension that rises linearly, σ = σ_max = Ṡ t, fractures when it reaches σ_p at the
//! reference unloading rate Ṡ = K ε̇_ref (K = ρ0 c0², ε̇_ref = 1e5 1/s, the rate of
//! typical plate-impact spall data). Without a threshold the ramp integrates to
//! (1−β) (Ṡ t_f/σ_p)^α t_f / ((α+1) τ) = ξ_c^{1−β} − ξ0^{1−β}, so
//! τ = (1−β) (σ_p/Ṡ) / ((α+1)(ξ_c^{1−β} − ξ0^{1−β})), and the spall strength scales as
//! Ṡ^{1/(α+1)}: α = 4 gives the rate exponent 0.2 reported for ductile metals (Kanel 2010,
//! rate exponents ~0.1–0.3 in 1e4–1e7 1/s) [estimate]; with a threshold the spall
//! strength tends to σ_0 at slow rates and τ is found numerically. β = 0.5 (between
//! nucleation-controlled growth, β = 0, and exponential void growth, β → 1) [estimate];
//! ξ0 = 1e-5 (initial flaw volume) and ξ_c = 0.1 (void coalescence/separation at ~10%
//! relative pore volume, cf. Curran, Seaman & Shockey, Phys. Rep. 147 (1987) 253)
//! [estimates].

use crate::material::{KanelSpec, Material};

/// Kanel model constants of one material, with the reference density used to make V_p
/// dimensionless.
#[derive(Clone, Debug, PartialEq)]
pub struct Kanel {
    pub spec: KanelSpec,
    /// Reference density ρ0 (kg/m³): ξ = ρ0 V_p.
    pub rho0: f64,
}

/// The mean tension σ = tr(σ)/3 = −p + (s_xx + s_yy + s_zz)/3 (Pa, tension positive).
#[inline(always)]
pub fn mean_tension(s: &[f64; 6], p: f64) -> f64 {
    -p + (s[0] + s[1] + s[2]) / 3.0
}

/// Density of the solid matrix when a particle of density `rho` carries the pore volume
/// `vp` (m³/kg): 1/ρ_s = 1/ρ − V_p. For the EOS of a porous particle (the pores carry no
/// pressure), as in Kanel et al.; clamped so that ρ_s ≤ 1e3 ρ never diverges.
#[inline]
pub fn solid_density(rho: f64, vp: f64) -> f64 {
    let v = 1.0 / rho - vp.max(0.0);
    if v > 1e-3 / rho {
        1.0 / v
    } else {
        1e3 * rho
    }
}

/// Stress relaxation of a fractured particle: the deviator and any tension vanish
/// (s = 0, p ← max(p, 0); a closed crack still carries compression). Returns `true`: the
/// particle now bounds a free surface (for the node classification of the hydro step).
/// Call it every step after the EOS for every fractured particle.
#[inline]
pub fn relax_fractured(s: &mut [f64; 6], p: &mut f64) -> bool {
    *s = [0.0; 6];
    if *p < 0.0 {
        *p = 0.0;
    }
    true
}

/// τ (s) such that a linear tension ramp at `tension_rate` Ṡ (Pa/s) fractures exactly
/// when the tension reaches σ_p, for the constants of `k` (its own τ is not used; see the
/// module header). Closed form without a threshold; with one, the ramp is integrated in
/// the tension u = Ṡ t, dη/du = (1−β) λ ((u − σ_th)/σ_p) (u/σ_p)^{α−1}, η = ξ^{1−β},
/// λ = 1/(τ Ṡ) (RK4, 4000 steps from u = σ_th(ξ0)), and λ found by bisection (η(σ_p)
/// rises with λ). NaN if σ_th(ξ0) ≥ σ_p (the ramp cannot fracture by σ_p).
pub fn calibrate_tau(k: &KanelSpec, rho0: f64, tension_rate: f64) -> f64 {
    let e = 1.0 - k.beta;
    let (xi0, xi_c) = (k.vp0 * rho0, k.vp_crit * rho0);
    let (eta0, eta_c) = (xi0.powf(e), xi_c.powf(e));
    if !(k.sigma_0 > 0.0) {
        return e * (k.sigma_p / tension_rate) / ((k.alpha + 1.0) * (eta_c - eta0));
    }
    let th = |eta: f64| k.sigma_0 * k.xi_1 / (eta.max(eta0).powf(1.0 / e) + k.xi_1);
    let u0 = th(eta0);
    if !(u0 < k.sigma_p) {
        return f64::NAN;
    }
    // η at u = σ_p for the rate factor λ (1/Pa)
    let eta_at_sigma_p = |lam: f64| {
        let f = |u: f64, eta: f64| e * lam * ((u - th(eta)).max(0.0) / k.sigma_p) * (u / k.sigma_p).powf(k.alpha - 1.0);
        let n = 4000;
        let h = (k.sigma_p - u0) / n as f64;
        let mut eta = eta0;
        for i in 0..n {
            let u = u0 + i as f64 * h;
            let k1 = f(u, eta);
            let k2 = f(u + 0.5 * h, eta + 0.5 * h * k1);
            let k3 = f(u + 0.5 * h, eta + 0.5 * h * k2);
            let k4 = f(u + h, eta + h * k3);
            eta += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        eta
    };
    // bracket λ, then bisect in log
    let (mut lo, mut hi) = (1e-30, 1e-30);
    while eta_at_sigma_p(hi) < eta_c {
        lo = hi;
        hi *= 10.0;
        if hi > 1e10 {
            return f64::NAN;
        }
    }
    for _ in 0..200 {
        let m = (lo * hi).sqrt();
        if eta_at_sigma_p(m) < eta_c {
            lo = m;
        } else {
            hi = m;
        }
        if hi / lo < 1.0 + 1e-12 {
            break;
        }
    }
    1.0 / ((lo * hi).sqrt() * tension_rate)
}

impl Kanel {
    /// The damage model of `m`, or `None` without a damage spec; an error for constants
    /// the formula cannot use.
    pub fn try_from_material(m: &Material) -> Result<Option<Kanel>, String> {
        let Some(spec) = &m.damage else { return Ok(None) };
        let k = spec;
        if !(k.beta < 1.0 && k.alpha >= 1.0 && k.tau > 0.0 && k.sigma_p > 0.0 && k.vp0 > 0.0 && k.vp_crit > k.vp0) {
            return Err(format!(
                "material '{}': Kanel damage needs beta < 1, alpha >= 1, tau > 0, sigma_p > 0, \
                 0 < vp0 < vp_crit (got alpha {}, beta {}, tau {}, sigma_p {}, vp0 {}, vp_crit {})",
                m.name, k.alpha, k.beta, k.tau, k.sigma_p, k.vp0, k.vp_crit
            ));
        }
        if !(m.density > 0.0) {
            return Err(format!("material '{}': Kanel damage needs a positive density", m.name));
        }
        Ok(Some(Kanel { spec: spec.clone(), rho0: m.density }))
    }
    /// As [`Self::try_from_material`], `None` on an error.
    pub fn from_material(m: &Material) -> Option<Kanel> {
        Self::try_from_material(m).ok().flatten()
    }

    /// The growth threshold σ_th(ξ) = σ_0 ξ_1/(ξ + ξ_1) (Pa) at the relative pore volume ξ.
    #[inline]
    pub fn threshold(&self, xi: f64) -> f64 {
        let k = &self.spec;
        if k.sigma_0 > 0.0 {
            k.sigma_0 * k.xi_1 / (xi + k.xi_1)
        } else {
            0.0
        }
    }

    /// One damage step of one particle under the mean tension `sigma` (Pa, tension
    /// positive, [`mean_tension`]) over `dt` (s). Updates `vp` (m³/kg), `sigma_max` (Pa)
    /// and `fractured` (0/1); returns `true` when the particle fractures in this step.
    #[inline]
    pub fn step(&self, vp: &mut f64, sigma_max: &mut f64, fractured: &mut u8, sigma: f64, dt: f64) -> bool {
        if sigma > *sigma_max {
            *sigma_max = sigma;
        }
        if *fractured != 0 || !(sigma > 0.0) {
            return false;
        }
        let k = &self.spec;
        let xi = (*vp * self.rho0).max(k.vp0 * self.rho0);
        let over = sigma - self.threshold(xi);
        if !(over > 0.0) {
            return false;
        }
        let e = 1.0 - k.beta;
        let rate = over / (k.tau * k.sigma_p) * (*sigma_max / k.sigma_p).powf(k.alpha - 1.0);
        let xi_new = (xi.powf(e) + e * rate * dt).powf(1.0 / e);
        *vp = xi_new / self.rho0;
        if *vp >= k.vp_crit {
            *fractured = 1;
            return true;
        }
        false
    }

    /// Time (s) to fracture from V_p = vp0 under a constant tension `sigma` (σ_max = σ):
    /// t_f = τ σ_p^α/((1−β) σ^{α−1}) ∫ dη/(σ − σ_th(ξ)) over η = ξ^{1−β} from ξ0 to ξ_c
    /// (composite Simpson, 2048 intervals; the integrand is smooth and bounded, and constant
    /// without a threshold, where t_f = τ (σ_p/σ)^α (ξ_c^{1−β} − ξ0^{1−β})/(1−β) exactly);
    /// infinite for σ ≤ σ_th(ξ0).
    pub fn time_to_fracture(&self, sigma: f64) -> f64 {
        let k = &self.spec;
        let (xi0, xi_c) = (k.vp0 * self.rho0, k.vp_crit * self.rho0);
        if !(sigma > self.threshold(xi0)) {
            return f64::INFINITY;
        }
        let e = 1.0 - k.beta;
        let (a, b) = (xi0.powf(e), xi_c.powf(e));
        let f = |eta: f64| 1.0 / (sigma - self.threshold(eta.powf(1.0 / e)));
        let n = 2048;
        let h = (b - a) / n as f64;
        let mut sum = f(a) + f(b);
        for i in 1..n {
            sum += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        k.tau * k.sigma_p.powf(k.alpha) / (e * sigma.powf(k.alpha - 1.0)) * sum * h / 3.0
    }

    /// The constant tension (Pa) that fractures in exactly `hold` (s): t_f(σ) = hold
    /// ([`Self::time_to_fracture`] falls with σ; bisection to 1e-12 relative).
    pub fn tension_for_fracture_in(&self, hold: f64) -> f64 {
        let mut lo = self.threshold(self.spec.vp0 * self.rho0);
        let mut hi = lo.max(self.spec.sigma_p);
        while self.time_to_fracture(hi) > hold {
            lo = hi;
            hi *= 2.0;
        }
        while hi - lo > 1e-12 * hi {
            let m = 0.5 * (lo + hi);
            if self.time_to_fracture(m) > hold {
                lo = m;
            } else {
                hi = m;
            }
        }
        0.5 * (lo + hi)
    }
}

/// Particles per task of [`damage_pass`] (fixed chunks: the same work split on any
/// thread count).
const CHUNK: usize = 4096;

/// Raw pointer shared across the chunks of [`damage_pass`] (disjoint indices).
#[derive(Clone, Copy)]
struct Ptr(*mut f64);
unsafe impl Send for Ptr {}
unsafe impl Sync for Ptr {}

/// The damage step of every particle (`solver::stages::DamageStage`), in parallel over
/// fixed chunks; each particle is independent, so the bits do not depend on the thread
/// count. A particle of a material without a model (`models[material]` None) is left
/// alone. Otherwise its fractured flag follows its pore volume (V_p ≥ V_p,crit, to 1e-9
/// relative: the remap averages V_p by mass, so a particle merged from fractured and
/// intact pieces is fractured only when its mean porosity is critical); a fractured
/// particle carries no tension ([`relax_fractured`] on its deviator `s` and pressure
/// `p`); an intact one grows its pores under the mean tension ([`Kanel::step`], not in
/// `pseudo_time`, the quasi-static relaxation) and is relaxed when it fractures. `s`:
/// the six Voigt deviator arrays (None: no strength, zero deviator). The deviator is read
/// only for the mean tension and written only where it relaxes. Error when the arrays are
/// shorter than `material`.
#[allow(clippy::too_many_arguments)]
pub fn damage_pass(
    models: &[Option<Kanel>],
    pseudo_time: bool,
    material: &[u16],
    p: &mut [f64],
    s: Option<&mut [Vec<f64>; 6]>,
    dm: &mut crate::particles::DamageFields,
    dt: f64,
) -> Result<(), String> {
    use rayon::prelude::*;
    let n = material.len();
    if p.len() < n || dm.vp.len() < n || dm.sigma_max.len() < n || dm.fractured.len() < n || s.as_ref().is_some_and(|s| s.iter().any(|v| v.len() < n)) {
        return Err(format!("damage: particle fields shorter than the {n} particles"));
    }
    if material.iter().any(|&m| m as usize >= models.len()) {
        return Err("damage: a particle's material has no entry in the model list".into());
    }
    let sp: Option<[Ptr; 6]> = s.map(|s| std::array::from_fn(|k| Ptr(s[k].as_mut_ptr())));
    let vcrit: Vec<f64> = models.iter().map(|k| k.as_ref().map_or(f64::INFINITY, |k| k.spec.vp_crit * (1.0 - 1e-9))).collect();
    material
        .par_chunks(CHUNK)
        .zip(p[..n].par_chunks_mut(CHUNK))
        .zip(dm.vp[..n].par_chunks_mut(CHUNK))
        .zip(dm.sigma_max[..n].par_chunks_mut(CHUNK))
        .zip(dm.fractured[..n].par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(c, ((((mat, pc), vp), smax), fr))| {
            for j in 0..mat.len() {
                let Some(k) = &models[mat[j] as usize] else { continue };
                let i = c * CHUNK + j;
                // SAFETY: i < n (checked lengths), each index in one chunk only.
                let get = |c6: usize| sp.map_or(0.0, |a| unsafe { *a[c6].0.add(i) });
                let relax = |pr: &mut f64| {
                    let mut s6 = [0.0; 6];
                    relax_fractured(&mut s6, pr);
                    if let Some(a) = sp {
                        for (kk, v) in s6.iter().enumerate() {
                            // SAFETY: as above.
                            unsafe { *a[kk].0.add(i) = *v };
                        }
                    }
                };
                fr[j] = (vp[j] >= vcrit[mat[j] as usize]) as u8;
                if fr[j] != 0 {
                    relax(&mut pc[j]);
                } else if !pseudo_time {
                    let s3 = [get(0), get(1), get(2), 0.0, 0.0, 0.0];
                    let sigma = mean_tension(&s3, pc[j]);
                    if k.step(&mut vp[j], &mut smax[j], &mut fr[j], sigma, dt) {
                        relax(&mut pc[j]);
                    }
                }
            }
        });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::library;

    fn al() -> Kanel {
        Kanel::from_material(&library::aluminium()).unwrap()
    }

    /// Aluminium without the growth threshold (METHOD.md's form), τ calibrated for it.
    fn al_no_threshold() -> Kanel {
        let mut k = al();
        k.spec.sigma_0 = 0.0;
        k.spec.tau = calibrate_tau(&k.spec, k.rho0, k.rho0 * 5350.0f64.powi(2) * 1e5);
        k
    }

    #[test]
    fn constant_tension_matches_the_closed_form_for_any_step() {
        let k = al_no_threshold();
        let s = &k.spec;
        let sigma = 0.8 * s.sigma_p;
        // closed form ξ(t) = [ξ0^{1−β} + (1−β)(σ/σp)^α t/τ]^{1/(1−β)}
        let t_end = 0.5 * k.time_to_fracture(sigma);
        let e = 1.0 - s.beta;
        let xi = ((s.vp0 * k.rho0).powf(e) + e * (sigma / s.sigma_p).powf(s.alpha) * t_end / s.tau).powf(1.0 / e);
        for n in [1, 7, 1000] {
            let (mut vp, mut smax, mut fr) = (s.vp0, 0.0, 0u8);
            for _ in 0..n {
                k.step(&mut vp, &mut smax, &mut fr, sigma, t_end / n as f64);
            }
            assert!((vp * k.rho0 - xi).abs() < 1e-12 * xi, "n {n}: {} vs {xi}", vp * k.rho0);
            assert_eq!(fr, 0);
            assert_eq!(smax, sigma);
        }
    }

    #[test]
    fn varying_tension_follows_the_ode() {
        // σ(t) = σ0 (t/T)²: the step formula converges to an RK4 solution of
        // dξ/dt = (σ/(τσp))(σmax/σp)^{α−1} ξ^β (σmax = running maximum)
        let k = al_no_threshold();
        let s = &k.spec;
        let t_tot = 100e-9;
        let sig = |t: f64| 0.9 * s.sigma_p * (t / t_tot).powi(2);
        let rhs = |t: f64, xi: f64, smax: f64| sig(t) / (s.tau * s.sigma_p) * (smax.max(sig(t)) / s.sigma_p).powf(s.alpha - 1.0) * xi.powf(s.beta);
        // reference: RK4 with 2e5 steps (σ rises: σmax = σ)
        let n = 200_000;
        let h = t_tot / n as f64;
        let mut xi = s.vp0 * k.rho0;
        for i in 0..n {
            let t = i as f64 * h;
            let k1 = rhs(t, xi, sig(t));
            let k2 = rhs(t + h / 2.0, xi + h / 2.0 * k1, sig(t + h / 2.0));
            let k3 = rhs(t + h / 2.0, xi + h / 2.0 * k2, sig(t + h / 2.0));
            let k4 = rhs(t + h, xi + h * k3, sig(t + h));
            xi += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        let mut errs = vec![];
        for m in [200, 400, 800] {
            let (mut vp, mut smax, mut fr) = (s.vp0, 0.0, 0u8);
            let dt = t_tot / m as f64;
            for i in 0..m {
                let t = (i as f64 + 0.5) * dt; // midpoint tension
                k.step(&mut vp, &mut smax, &mut fr, sig(t), dt);
            }
            assert_eq!(fr, 0, "must stay below fracture for the ODE comparison");
            errs.push((vp * k.rho0 - xi).abs() / xi);
        }
        assert!(errs[2] < 1e-3, "{errs:?}");
        assert!(errs[0] / errs[2] > 3.0, "not converging: {errs:?}");
    }

    #[test]
    fn no_growth_under_compression_or_zero_tension() {
        let k = al_no_threshold();
        let (mut vp, mut smax, mut fr) = (k.spec.vp0, 0.0, 0u8);
        for sigma in [-5e9, -1.0, 0.0] {
            assert!(!k.step(&mut vp, &mut smax, &mut fr, sigma, 1e-6));
        }
        assert_eq!(vp, k.spec.vp0);
        assert_eq!(smax, 0.0);
        // after tension, compression keeps the pores and σ_max
        k.step(&mut vp, &mut smax, &mut fr, 0.5e9, 1e-8);
        let (v1, s1) = (vp, smax);
        k.step(&mut vp, &mut smax, &mut fr, -2e9, 1e-6);
        assert_eq!((vp, smax), (v1, s1));
        assert!(v1 > k.spec.vp0);
    }

    #[test]
    fn no_growth_below_the_threshold_and_it_falls_with_porosity() {
        let k = al();
        let xi0 = k.spec.vp0 * k.rho0;
        let th0 = k.threshold(xi0);
        assert!(th0 > 0.99 * k.spec.sigma_0 && th0 < k.spec.sigma_0);
        assert!((k.threshold(k.spec.xi_1) - 0.5 * k.spec.sigma_0).abs() < 1e-9 * k.spec.sigma_0);
        let (mut vp, mut smax, mut fr) = (k.spec.vp0, 0.0, 0u8);
        // a tension just below the threshold, held for 1 ms: no growth, σ_max recorded
        assert!(!k.step(&mut vp, &mut smax, &mut fr, 0.999 * th0, 1e-3));
        assert_eq!((vp, smax, fr), (k.spec.vp0, 0.999 * th0, 0));
        assert_eq!(k.time_to_fracture(0.999 * th0), f64::INFINITY);
        // just above it: growth, at a rate ∝ σ − σ_th
        k.step(&mut vp, &mut smax, &mut fr, 1.01 * th0, 1e-9);
        assert!(vp > k.spec.vp0);
        // a pore-free spec has no threshold
        assert_eq!(al_no_threshold().threshold(xi0), 0.0);
    }

    #[test]
    fn time_to_fracture_without_threshold_is_the_closed_form() {
        let k = al_no_threshold();
        let s = &k.spec;
        let e = 1.0 - s.beta;
        let d = (s.vp_crit * k.rho0).powf(e) - (s.vp0 * k.rho0).powf(e);
        for f in [0.3, 1.0, 2.5] {
            let sigma = f * s.sigma_p;
            let closed = s.tau * (s.sigma_p / sigma).powf(s.alpha) * d / e;
            assert!((k.time_to_fracture(sigma) / closed - 1.0).abs() < 1e-12, "σ = {f} σp");
        }
    }

    #[test]
    fn constant_tension_above_the_threshold_converges_to_the_fracture_time() {
        // the step (threshold frozen at the start of each step) against the quadrature
        let k = al();
        let sigma = 1.1 * k.spec.sigma_0;
        let t_f = k.time_to_fracture(sigma);
        let mut errs = vec![];
        for n in [250, 500, 1000] {
            let dt = 2.0 * t_f / n as f64;
            let (mut vp, mut smax, mut fr) = (k.spec.vp0, 0.0, 0u8);
            let mut at = f64::NAN;
            for i in 0..n {
                if k.step(&mut vp, &mut smax, &mut fr, sigma, dt) {
                    at = (i + 1) as f64 * dt;
                    break;
                }
            }
            errs.push((at - t_f).abs() / t_f);
        }
        assert!(errs[2] < 5e-3, "{errs:?}");
        assert!(errs[0] / errs[2] > 2.5, "not converging: {errs:?}");
    }

    #[test]
    fn threshold_fracture_within_a_given_duration() {
        // a tension held for T fractures iff σ ≥ σ*, t_f(σ*) = T, with and without threshold
        let hold = 200e-9;
        for k in [al(), al_no_threshold()] {
            let s_star = k.tension_for_fracture_in(hold);
            assert!((k.time_to_fracture(s_star) - hold).abs() < 1e-9 * hold);
            if k.spec.sigma_0 == 0.0 {
                // σ* = σp (τ Δ/((1−β) T))^{1/α}
                let e = 1.0 - k.spec.beta;
                let d = (k.spec.vp_crit * k.rho0).powf(e) - (k.spec.vp0 * k.rho0).powf(e);
                let closed = k.spec.sigma_p * (k.spec.tau * d / (e * hold)).powf(1.0 / k.spec.alpha);
                assert!((s_star / closed - 1.0).abs() < 1e-9);
            } else {
                assert!(s_star > k.spec.sigma_0);
            }
            for (f, want) in [(0.99, 0u8), (1.01, 1u8)] {
                let (mut vp, mut smax, mut fr) = (k.spec.vp0, 0.0, 0u8);
                let n = 2000;
                for _ in 0..n {
                    k.step(&mut vp, &mut smax, &mut fr, f * s_star, hold / n as f64);
                }
                assert_eq!(fr, want, "σ = {f} σ*, σ_0 {}", k.spec.sigma_0);
            }
        }
    }

    #[test]
    fn calibration_with_a_vanishing_threshold_tends_to_the_closed_form() {
        let k = al();
        let sdot = 7.7e15;
        let mut s = k.spec.clone();
        s.sigma_0 = 0.0;
        let closed = calibrate_tau(&s, k.rho0, sdot);
        s.sigma_0 = 1e-6 * s.sigma_p;
        let numeric = calibrate_tau(&s, k.rho0, sdot);
        assert!((numeric / closed - 1.0).abs() < 1e-5, "{numeric} vs {closed}");
        // a threshold above σ_p cannot be calibrated
        s.sigma_0 = 1.5 * s.sigma_p;
        assert!(calibrate_tau(&s, k.rho0, sdot).is_nan());
    }

    #[test]
    fn linear_ramp_at_the_reference_rate_fractures_at_sigma_p() {
        // the built-in calibration: Ṡ = ρ0 c0² × 1e5 1/s
        for m in [library::aluminium(), library::copper(), library::tungsten()] {
            let k = Kanel::from_material(&m).unwrap();
            let c0 = match m.eos {
                crate::material::EosSpec::MieGruneisen { c0, .. } => c0,
                _ => unreachable!(),
            };
            let sdot = m.density * c0 * c0 * 1e5;
            let tau = calibrate_tau(&k.spec, k.rho0, sdot);
            assert!((tau - k.spec.tau).abs() < 0.01 * tau, "{}: tau {} vs calibrated {}", m.name, k.spec.tau, tau);
            // integrate the ramp with the model: fracture within 1% of σp
            let n = 20000;
            let t_f = k.spec.sigma_p / sdot;
            let dt = 1.5 * t_f / n as f64;
            let (mut vp, mut smax, mut fr) = (k.spec.vp0, 0.0, 0u8);
            let mut at = None;
            for i in 0..n {
                let sig = sdot * (i as f64 + 0.5) * dt;
                if k.step(&mut vp, &mut smax, &mut fr, sig, dt) {
                    at = Some(sig);
                    break;
                }
            }
            let at = at.expect("ramp never fractured");
            assert!((at / k.spec.sigma_p - 1.0).abs() < 0.01, "{}: fractured at {at}", m.name);
        }
    }

    #[test]
    fn fractured_particle_relaxes_and_gets_a_free_surface() {
        let mut s = [1e8, -5e7, -5e7, 2e7, 0.0, 1e6];
        let mut p = -1e9;
        assert!(relax_fractured(&mut s, &mut p));
        assert_eq!((s, p), ([0.0; 6], 0.0));
        let mut p = 2e9;
        relax_fractured(&mut s, &mut p);
        assert_eq!(p, 2e9);
        assert_eq!(mean_tension(&[3.0, -1.0, -2.0, 5.0, 0.0, 0.0], 1e9), -1e9);
        assert!((solid_density(1000.0, 1e-4) - 1000.0 / 0.9).abs() < 1e-9);
    }

    #[test]
    fn bad_constants_are_errors() {
        let mut m = library::copper();
        m.damage.as_mut().unwrap().beta = 1.0;
        assert!(Kanel::try_from_material(&m).unwrap_err().contains("beta < 1"));
        assert!(Kanel::try_from_material(&library::graphite()).unwrap().is_none());
    }
}
