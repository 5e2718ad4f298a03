//! Stopping tables per (ion, material): dE/d(ρx), CSDA range and its inverse.
//!
//! The ion loses energy on a segment of mass thickness ρl by the exact range–energy
//! relation, E_out = E(R(E_in) − ρl), so no constant dE/dx is ever assumed. R(E) is the CSDA
//! range ∫₀^E dE'/S(E'), integrated by 8-point Gauss–Legendre per interval of a log grid
//! (64 per decade). Below `physics::E_LOW` (1 MeV/u) the electronic stopping is continued
//! ∝ √E (velocity-proportional, Lindhard–Scharff), so R = 2 m √(E E_L)/S_L there and the
//! inverse is analytic (E ∝ R²). The inverse E(R) is a cubic Hermite table (exact slopes
//! dE/dR = S) on nodes placed at the f64 values whose top mantissa bits are zero: the node
//! index of R is read straight from its bit pattern (64 nodes per octave), no logarithm.
//!
//! Sources: built-in Bethe physics (`physics`), or a user table — SRIM's "Ion Stopping and
//! Range Tables" output, or CSV with columns MeV/u, MeV cm²/g.

use super::ions::{Ion, AMU_MEV, J_PER_MEV};
use super::physics::{bethe_terms, lindhard_sorensen, z_effective_zbl, Medium, E_LOW};
use crate::material::{Material, Phase};
use std::path::Path;

/// Lowest and highest tabulated energies (MeV/u).
pub const E_MIN: f64 = 1e-3;
pub const E_MAX: f64 = 1e5;
const PER_DECADE: usize = 64;
/// Blend from heavy-ion scaling to the full Bethe–LS formula (MeV/u).
pub const E_BLEND: (f64, f64) = (10.0, 30.0);
/// Mantissa bits used for the inverse-table index: 2^6 = 64 nodes per octave of R.
const IDX_BITS: u32 = 6;
const SHIFT: u32 = 52 - IDX_BITS;

/// One interval of the inverse table: cubic Hermite in R for the ion energy (J).
#[derive(Clone, Copy, Debug, Default)]
struct InvSeg {
    r0: f64,
    inv_h: f64,
    e0: f64,
    e1: f64,
    /// h·dE/dR at both ends (J).
    d0: f64,
    d1: f64,
}

/// A precomputed stopping table for one ion in one material.
#[derive(Clone, Debug)]
pub struct StoppingTable {
    /// Ion (name, Z, mass).
    pub ion_name: String,
    /// Material name.
    pub material: String,
    /// Ion mass (u).
    pub mass_u: f64,
    /// Where the data come from ("bethe", "srim:<file>", "csv:<file>").
    pub source: String,
    ln_e0: f64,
    inv_dln: f64,
    /// Energies (MeV/u), stopping (MeV cm²/g), range (g/cm²) on the log grid.
    e: Vec<f64>,
    s: Vec<f64>,
    r: Vec<f64>,
    /// Low-energy anchor: E_L (MeV/u), S_L, R_L (g/cm²).
    low: (f64, f64, f64),
    /// Inverse table in SI: R (kg/m²) → ion kinetic energy (J).
    inv: Vec<InvSeg>,
    inv_base: u64,
    /// R (kg/m²) at E_L and at E_MAX.
    r_low_si: f64,
    r_max_si: f64,
    /// Ion energy (J) at E_L, E_MAX.
    e_low_j: f64,
    e_max_j: f64,
    /// J per (MeV/u) for this ion.
    j_per_mev_u: f64,
}

fn gauss8() -> ([f64; 8], [f64; 8]) {
    // nodes and weights on [-1, 1]
    let x = [
        -0.960_289_856_497_536_2,
        -0.796_666_477_413_626_7,
        -0.525_532_409_916_329_0,
        -0.183_434_642_495_649_8,
        0.183_434_642_495_649_8,
        0.525_532_409_916_329_0,
        0.796_666_477_413_626_7,
        0.960_289_856_497_536_2,
    ];
    let w = [
        0.101_228_536_290_376_3,
        0.222_381_034_453_374_5,
        0.313_706_645_877_887_3,
        0.362_683_783_378_362_0,
        0.362_683_783_378_362_0,
        0.313_706_645_877_887_3,
        0.222_381_034_453_374_5,
        0.101_228_536_290_376_3,
    ];
    (x, w)
}

impl StoppingTable {
    /// Table for `ion` in `material`: the material's user stopping table if it has one
    /// (path resolved against `base_dir`), else the built-in Bethe physics.
    pub fn for_material(ion: &Ion, material: &Material, base_dir: Option<&Path>) -> Result<StoppingTable, String> {
        if let Some(spec) = &material.stopping_table {
            let p = match base_dir {
                Some(d) => d.join(&spec.file),
                None => Path::new(&spec.file).to_path_buf(),
            };
            let text = std::fs::read_to_string(&p)
                .map_err(|e| format!("material `{}`: cannot read stopping table {}: {e}", material.name, p.display()))?;
            let (e, s) = match spec.format.as_str() {
                "srim" => parse_srim(&text, ion)?,
                "csv" => parse_csv(&text)?,
                f => return Err(format!("material `{}`: stopping table format `{f}`: expected `srim` or `csv`", material.name)),
            };
            let mut t = StoppingTable::from_points(ion, &material.name, &e, &s)?;
            t.source = format!("{}:{}", spec.format, p.display());
            return Ok(t);
        }
        Self::bethe(ion, material)
    }

    /// Built-in Bethe physics (see `physics`) for a fully stripped `ion`.
    pub fn bethe(ion: &Ion, material: &Material) -> Result<StoppingTable, String> {
        let med = Medium::new(&material.composition, material.density, material.mean_excitation_ev, material.phase != Phase::Gas)
            .map_err(|e| format!("material `{}`: {e}", material.name))?;
        let z = ion.z as f64;
        let ln_lo = E_LOW.ln();
        let ln_hi = E_MAX.ln();
        // LS on a coarse log grid (it depends on the ion only), cubic-free linear interpolation
        // in ln E: it varies slowly (< 0.02 between 16-per-decade nodes).
        let n_ls = ((ln_hi - ln_lo) / std::f64::consts::LN_10 * 32.0).ceil() as usize + 1;
        let dls = (ln_hi - ln_lo) / (n_ls - 1) as f64;
        let ls: Vec<f64> =
            (0..n_ls).map(|i| lindhard_sorensen(z, 1.0 + (ln_lo + i as f64 * dls).exp() / AMU_MEV)).collect();
        let ls_at = |e: f64| {
            let f = ((e.ln() - ln_lo) / dls).clamp(0.0, (n_ls - 1) as f64 - 1e-9);
            let i = f as usize;
            let t = f - i as f64;
            ls[i] + t * (ls[(i + 1).min(n_ls - 1)] - ls[i])
        };
        // Below ~30 MeV/u the close-collision (LS/Bloch) term of the bare charge overstates
        // the correction for a partly screened ion: use heavy-ion scaling there, z_eff² times
        // the stopping of a unit charge at the same velocity, with the effective stopping
        // charge of Ziegler, Biersack & Littmark (1985, §3; `z_effective_zbl`), blended
        // linearly in ln E between E_BLEND.0 and E_BLEND.1.
        let ls_p: Vec<f64> =
            (0..n_ls).map(|i| lindhard_sorensen(1.0, 1.0 + (ln_lo + i as f64 * dls).exp() / AMU_MEV)).collect();
        let lsp_at = |e: f64| {
            let f = ((e.ln() - ln_lo) / dls).clamp(0.0, (n_ls - 1) as f64 - 1e-9);
            let i = f as usize;
            let t = f - i as f64;
            ls_p[i] + t * (ls_p[(i + 1).min(n_ls - 1)] - ls_p[i])
        };
        let s_fn = |e: f64| {
            let hi = bethe_terms(z, e, &med, ls_at(e));
            if e >= E_BLEND.1 {
                return hi.dedx;
            }
            let p = bethe_terms(1.0, e, &med, lsp_at(e));
            let gamma = 1.0 + e / AMU_MEV;
            let zr = z_effective_zbl(z, (1.0 - 1.0 / (gamma * gamma)).sqrt(), med.v_fermi);
            let lo = p.dedx / (p.z_eff * p.z_eff) * zr * zr;
            let w = ((e.ln() - E_BLEND.0.ln()) / (E_BLEND.1.ln() - E_BLEND.0.ln())).clamp(0.0, 1.0);
            (1.0 - w) * lo + w * hi.dedx
        };
        let s_low = s_fn(E_LOW);
        if !(s_low > 0.0) {
            return Err(format!("stopping of {} in `{}` is not positive at {E_LOW} MeV/u", ion.name, material.name));
        }
        let f = move |e: f64| if e >= E_LOW { s_fn(e) } else { s_low * (e / E_LOW).sqrt() };
        let mut t = Self::build(ion, &material.name, f, (E_LOW, s_low))?;
        t.source = "bethe".into();
        Ok(t)
    }

    /// From tabulated points (MeV/u, MeV cm²/g), log–log interpolated; below the first
    /// point S ∝ √E, above the last held constant.
    pub fn from_points(ion: &Ion, material: &str, e: &[f64], s: &[f64]) -> Result<StoppingTable, String> {
        if e.len() < 2 || e.len() != s.len() {
            return Err(format!("stopping table for `{material}` needs at least two (energy, dE/dx) rows"));
        }
        for w in e.windows(2) {
            if !(w[1] > w[0]) {
                return Err(format!("stopping table for `{material}`: energies must increase ({} then {})", w[0], w[1]));
            }
        }
        if e[0] <= 0.0 || s.iter().any(|&x| !(x > 0.0)) {
            return Err(format!("stopping table for `{material}`: energies and dE/dx must be positive"));
        }
        let le: Vec<f64> = e.iter().map(|x| x.ln()).collect();
        let ls: Vec<f64> = s.iter().map(|x| x.ln()).collect();
        let (e0, s0) = (e[0], s[0]);
        let n = e.len();
        let f = move |x: f64| {
            if x <= e0 {
                return s0 * (x / e0).sqrt();
            }
            let lx = x.ln();
            if lx >= le[n - 1] {
                return ls[n - 1].exp();
            }
            let i = le.partition_point(|&v| v <= lx) - 1;
            let t = (lx - le[i]) / (le[i + 1] - le[i]);
            (ls[i] + t * (ls[i + 1] - ls[i])).exp()
        };
        let mut t = Self::build(ion, material, f, (e0, s0))?;
        t.source = "table".into();
        Ok(t)
    }

    fn build(ion: &Ion, material: &str, f: impl Fn(f64) -> f64, low: (f64, f64)) -> Result<StoppingTable, String> {
        let m = ion.mass_u;
        let ln_e0 = E_MIN.ln();
        let dln = std::f64::consts::LN_10 / PER_DECADE as f64;
        let n = ((E_MAX.ln() - ln_e0) / dln).round() as usize + 1;
        let e: Vec<f64> = (0..n).map(|i| (ln_e0 + i as f64 * dln).exp()).collect();
        let s: Vec<f64> = e.iter().map(|&x| f(x)).collect();
        if s.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(format!("stopping of {} in `{material}` is not positive everywhere", ion.name));
        }
        let (el, sl) = low;
        let r_low = 2.0 * m * (el * el.max(0.0)).sqrt() / sl; // R(E_L) = 2 m E_L / S_L
        let r_below = |x: f64| 2.0 * m * (x * el).sqrt() / sl;
        let (gx, gw) = gauss8();
        // R at each node: analytic below E_L, then GL integration of m/S dE.
        let mut r = vec![0.0; n];
        let integ = |a: f64, b: f64| -> f64 {
            // in ln E: dR = m E / S d lnE
            let (la, lb) = (a.ln(), b.ln());
            let (c, h) = (0.5 * (la + lb), 0.5 * (lb - la));
            (0..8).map(|k| {
                let x = (c + h * gx[k]).exp();
                gw[k] * m * x / f(x)
            }).sum::<f64>()
                * h
        };
        for i in 0..n {
            r[i] = if e[i] <= el {
                r_below(e[i])
            } else if i > 0 && e[i - 1] >= el {
                r[i - 1] + integ(e[i - 1], e[i])
            } else {
                r_low + integ(el, e[i])
            };
        }
        let j_per_mev_u = m * J_PER_MEV;
        let mut t = StoppingTable {
            ion_name: ion.name.clone(),
            material: material.to_string(),
            mass_u: m,
            source: String::new(),
            ln_e0,
            inv_dln: 1.0 / dln,
            e,
            s,
            r,
            low: (el, sl, r_low),
            inv: Vec::new(),
            inv_base: 0,
            r_low_si: r_low * 10.0,
            r_max_si: 0.0,
            e_low_j: el * j_per_mev_u,
            e_max_j: E_MAX * j_per_mev_u,
            j_per_mev_u,
        };
        t.r_max_si = t.range(E_MAX) * 10.0;
        // inverse table nodes at bit-pattern boundaries covering [r_low_si, r_max_si]
        let b0 = t.r_low_si.to_bits() >> SHIFT;
        let b1 = (t.r_max_si.to_bits() >> SHIFT) + 1;
        t.inv_base = b0;
        let mut inv = Vec::with_capacity((b1 - b0) as usize);
        let mut prev: Option<(f64, f64, f64)> = None; // (R, E_J, dE/dR)
        for b in b0..=b1 {
            let rs = f64::from_bits(b << SHIFT);
            let em = t.energy_from_range_slow(rs / 10.0);
            let ej = em * j_per_mev_u;
            // dE/dR in J per (kg/m²) of the interpolated range itself (not of the
            // interpolated S, which differs from it between the E nodes by O(h²) and would
            // make the inverse inconsistent with `range`)
            let sl_si = j_per_mev_u / (10.0 * t.range_slope(em));
            if let Some((r0, e0, d0)) = prev {
                let h = rs - r0;
                inv.push(InvSeg { r0, inv_h: 1.0 / h, e0, e1: ej, d0: d0 * h, d1: sl_si * h });
            }
            prev = Some((rs, ej, sl_si));
        }
        t.inv = inv;
        Ok(t)
    }

    /// dE/d(ρx) of the whole ion (MeV cm²/g) at `e_mev_u`: the derivative of the
    /// range–energy relation the tracer integrates (m / (dR/dE)), so it equals the
    /// tabulated S at the nodes and is consistent with [`Self::range`] between them.
    pub fn dedx(&self, e_mev_u: f64) -> f64 {
        let (el, sl, _) = self.low;
        if e_mev_u <= el {
            return sl * (e_mev_u.max(0.0) / el).sqrt();
        }
        self.mass_u / self.range_slope(e_mev_u)
    }

    /// CSDA range (g/cm²) at `e_mev_u`: cubic Hermite in ln E with exact slopes m E/S.
    pub fn range(&self, e_mev_u: f64) -> f64 {
        let (el, sl, _) = self.low;
        if e_mev_u <= el {
            return 2.0 * self.mass_u * (e_mev_u.max(0.0) * el).sqrt() / sl;
        }
        let f = ((e_mev_u.ln() - self.ln_e0) * self.inv_dln).clamp(0.0, (self.e.len() - 1) as f64 - 1e-9);
        let i = f as usize;
        let t = f - i as f64;
        let h = 1.0 / self.inv_dln;
        let d0 = self.mass_u * self.e[i] / self.s[i] * h;
        let d1 = self.mass_u * self.e[i + 1] / self.s[i + 1] * h;
        hermite(self.r[i], self.r[i + 1], d0, d1, t)
    }

    /// dR/dE (g/cm² per MeV/u) of [`Self::range`], the derivative of its interpolant.
    fn range_slope(&self, e_mev_u: f64) -> f64 {
        let (el, sl, _) = self.low;
        if e_mev_u <= el {
            return self.mass_u * (el / e_mev_u.max(1e-300)).sqrt() / sl;
        }
        let f = ((e_mev_u.ln() - self.ln_e0) * self.inv_dln).clamp(0.0, (self.e.len() - 1) as f64 - 1e-9);
        let i = f as usize;
        let t = f - i as f64;
        let h = 1.0 / self.inv_dln;
        let d0 = self.mass_u * self.e[i] / self.s[i] * h;
        let d1 = self.mass_u * self.e[i + 1] / self.s[i + 1] * h;
        let dt = (6.0 * t * t - 6.0 * t) * (self.r[i] - self.r[i + 1])
            + (3.0 * t * t - 4.0 * t + 1.0) * d0
            + (3.0 * t * t - 2.0 * t) * d1;
        dt * self.inv_dln / e_mev_u
    }

    fn energy_from_range_slow(&self, r: f64) -> f64 {
        let (el, _, rl) = self.low;
        if r <= rl {
            return el * (r.max(0.0) / rl).powi(2);
        }
        // bisection on the node ranges, then Newton on the Hermite range
        let i = self.r.partition_point(|&x| x <= r).clamp(1, self.r.len() - 1) - 1;
        let (mut lo, mut hi) = (self.e[i], self.e[i + 1]);
        let mut x = 0.5 * (lo + hi);
        for _ in 0..100 {
            let g = self.range(x) - r;
            // converged: return this x (a bisection step after an exact Newton hit would
            // throw it away)
            if g.abs() <= 1e-15 * r {
                return x;
            }
            if g > 0.0 {
                hi = x
            } else {
                lo = x
            }
            let nx = x - g * self.dedx(x) / self.mass_u;
            x = if nx > lo && nx < hi { nx } else { 0.5 * (lo + hi) };
            if (hi - lo) < 1e-14 * x {
                break;
            }
        }
        x
    }

    /// Energy (MeV/u) of an ion with residual range `r_g_cm2` (g/cm²).
    pub fn energy_from_range(&self, r_g_cm2: f64) -> f64 {
        self.energy_si(r_g_cm2 * 10.0) / self.j_per_mev_u
    }

    /// Residual range (kg/m²) of an ion of kinetic energy `e_j` (J).
    #[inline]
    pub fn range_si(&self, e_j: f64) -> f64 {
        self.range(e_j / self.j_per_mev_u) * 10.0
    }

    /// Kinetic energy (J) of an ion with residual range `r` (kg/m²): the fast path of the
    /// tracer (index from the bits of `r`, one cubic Hermite).
    #[inline(always)]
    pub fn energy_si(&self, r: f64) -> f64 {
        if r <= self.r_low_si {
            if r <= 0.0 {
                return 0.0;
            }
            let q = r / self.r_low_si;
            return self.e_low_j * q * q;
        }
        let b = (r.to_bits() >> SHIFT).wrapping_sub(self.inv_base) as usize;
        match self.inv.get(b) {
            Some(sg) => {
                let t = (r - sg.r0) * sg.inv_h;
                hermite(sg.e0, sg.e1, sg.d0, sg.d1, t)
            }
            None => self.e_max_j,
        }
    }

    /// J per (MeV/u) for this ion (its mass in u × 1 MeV).
    pub fn j_per_mev_u(&self) -> f64 {
        self.j_per_mev_u
    }

    /// Energy after a slab of mass thickness `rho_x` (g/cm²) for `e_mev_u` in (MeV/u).
    pub fn energy_out(&self, e_mev_u: f64, rho_x: f64) -> f64 {
        self.energy_from_range((self.range(e_mev_u) - rho_x).max(0.0))
    }
}

#[inline(always)]
fn hermite(p0: f64, p1: f64, m0: f64, m1: f64, t: f64) -> f64 {
    let t2 = t * t;
    let t3 = t2 * t;
    (2.0 * t3 - 3.0 * t2 + 1.0) * p0 + (t3 - 2.0 * t2 + t) * m0 + (-2.0 * t3 + 3.0 * t2) * p1 + (t3 - t2) * m1
}

/// CSV stopping table: lines `energy_MeV_per_u, dedx_MeV_cm2_per_g`; `#` comments and a
/// non-numeric header line are skipped.
pub fn parse_csv(text: &str) -> Result<(Vec<f64>, Vec<f64>), String> {
    let mut e = Vec::new();
    let mut s = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split(|c| c == ',' || c == ';' || c == '\t').map(|x| x.trim()).collect();
        if f.len() < 2 {
            return Err(format!("stopping CSV line {}: expected `energy_MeV_per_u, dedx_MeV_cm2_per_g`", ln + 1));
        }
        match (f[0].parse::<f64>(), f[1].parse::<f64>()) {
            (Ok(a), Ok(b)) => {
                e.push(a);
                s.push(b);
            }
            _ if e.is_empty() => continue, // header
            _ => return Err(format!("stopping CSV line {}: `{l}` is not two numbers", ln + 1)),
        }
    }
    Ok((e, s))
}

/// SRIM "Ion Stopping and Range Tables" text: reads the stopping units and target
/// density from the header and the rows `energy unit  elec  nuclear  range ...`;
/// returns MeV/u (dividing by the ion mass in the header, else `ion`'s) and the total
/// (electronic + nuclear) stopping in MeV cm²/g.
pub fn parse_srim(text: &str, ion: &Ion) -> Result<(Vec<f64>, Vec<f64>), String> {
    let mut density = None;
    let mut mass = ion.mass_u;
    let mut unit_factor: Option<Box<dyn Fn(f64) -> f64>> = None;
    let mut e = Vec::new();
    let mut s = Vec::new();
    let num_after = |l: &str, key: &str| -> Option<f64> {
        let i = l.find(key)? + key.len();
        l[i..].split_whitespace().find_map(|w| w.trim_start_matches('=').parse::<f64>().ok())
    };
    for line in text.lines() {
        let l = line.trim();
        // header: "Ion = Uranium [92] , Mass = 238.051 amu", "Density =  1.8300E+00 g/cm3 = ..."
        if l.starts_with("Density") || l.contains("Target Density") {
            density = num_after(l, "Density");
        }
        if l.starts_with("Ion") && l.contains("Mass") {
            if let Some(m) = num_after(l, "Mass") {
                mass = m;
            }
        }
        if l.contains("Stopping Units") && l.contains('=') {
            let u = l.split('=').nth(1).unwrap_or("").trim().to_ascii_lowercase().replace(' ', "");
            let rho = density.unwrap_or(0.0);
            unit_factor = Some(match u.as_str() {
                "mev/(mg/cm2)" => Box::new(|x| x * 1e3),
                "kev/(mg/cm2)" => Box::new(|x| x),
                "ev/(mg/cm2)" => Box::new(|x| x * 1e-3),
                "mev/mm" => {
                    if !(rho > 0.0) {
                        return Err("SRIM table: `Density` missing before `Stopping Units`".into());
                    }
                    Box::new(move |x| x * 10.0 / rho)
                }
                "kev/micron" => {
                    if !(rho > 0.0) {
                        return Err("SRIM table: `Density` missing before `Stopping Units`".into());
                    }
                    Box::new(move |x| x * 10.0 / rho)
                }
                "ev/angstrom" => {
                    if !(rho > 0.0) {
                        return Err("SRIM table: `Density` missing before `Stopping Units`".into());
                    }
                    Box::new(move |x| x * 100.0 / rho)
                }
                other => return Err(format!("SRIM table: stopping units `{other}` not supported (use MeV/(mg/cm2))")),
            });
            continue;
        }
        let w: Vec<&str> = l.split_whitespace().collect();
        if w.len() >= 4 {
            if let (Ok(en), Ok(se), Ok(sn)) = (w[0].parse::<f64>(), w[2].replace(',', ".").parse::<f64>(), w[3].parse::<f64>()) {
                let scale = match w[1] {
                    "eV" => 1e-6,
                    "keV" => 1e-3,
                    "MeV" => 1.0,
                    "GeV" => 1e3,
                    _ => continue,
                };
                let f = unit_factor.as_ref().ok_or("SRIM table: data rows before the `Stopping Units` line")?;
                e.push(en * scale / mass);
                s.push(f(se + sn));
            }
        }
    }
    if e.len() < 2 {
        return Err("SRIM table: no data rows found (expected `Ion Stopping and Range Tables` output)".into());
    }
    Ok((e, s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::library;
    #[test]
    fn inverse_is_consistent() {
        let ion = Ion::parse("U-238").unwrap();
        let t = StoppingTable::bethe(&ion, &library::graphite()).unwrap();
        for &e in &[0.5, 5.0, 9.0, 50.0, 300.0, 1000.0, 5000.0] {
            let r = t.range(e);
            let e2 = t.energy_from_range(r);
            assert!((e2 - e).abs() < 1e-7 * e, "{e} {e2}");
            assert!((t.energy_from_range_slow(r) - e).abs() < 1e-12 * e, "{e}");
        }
        // everywhere (0.5 MeV/u to 5 GeV/u, 3% steps), kinks of the ZBL effective charge
        // (its screening length switches branch near 2 MeV/u) included
        let worst = (0..312).map(|k| 0.5 * 1.03f64.powi(k)).map(|e| (t.energy_from_range(t.range(e)) / e - 1.0).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-6, "{worst:e}");
        // the range derivative is m/S
        let e = 700.0;
        let h = 1e-3;
        let d = (t.range(e + h) - t.range(e - h)) / (2.0 * h);
        assert!((d - t.mass_u / t.dedx(e)).abs() < 1e-8 * d, "{:e}", d / (t.mass_u / t.dedx(e)) - 1.0);
    }
    #[test]
    fn csv_table_roundtrip() {
        let ion = Ion::parse("p").unwrap();
        let (e, s) = parse_csv("# test\nE,S\n10,45.67\n100,7.289\n1000,2.211\n").unwrap();
        let t = StoppingTable::from_points(&ion, "water", &e, &s).unwrap();
        assert!((t.dedx(100.0) - 7.289).abs() < 1e-9);
        assert!(parse_csv("10,1\nx,y\n").is_err());
    }
}
