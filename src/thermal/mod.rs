//! Heat: implicit conduction between pulses (METHOD.md §5) and what it needs.
//!
//! - [`tridiag`]: Thomas algorithm (single and batched-interleaved) and the partitioned
//!   (parallel cyclic) sweep of FPIC3D §3.
//! - [`adi`]: Douglas–Gunn ADI conduction on the grid with k(T), ρCp(T), harmonic face
//!   conductivities, vacuum as insulation and surface cooling (fixed, convective,
//!   radiative).
//! - [`PropEval`]: fast evaluation of a material property and of its exact integral over
//!   temperature (heat content ∫Cp dT, thermal strain ∫α dT).
//! - [`thermal_strain`]: the per-cell thermal strain for the quasi-static thermoelastic
//!   update between pulses.

pub mod adi;
pub mod tridiag;

use crate::material::{Material, Prop};
#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Material index of a vacuum cell.
pub const VACUUM: u16 = u16::MAX;

/// A [`Prop`] prepared for fast evaluation: O(1) lookup on uniformly spaced tables (the
/// library's `Prop::sampled` tables), binary search otherwise, plus the cumulative
/// integral at the knots so that ∫ f dT is exact for the piecewise-linear table
/// (held constant beyond the ends, as `Prop::at`).
#[derive(Clone, Debug)]
pub enum PropEval {
    Const(f64),
    Table {
        t: Vec<f64>,
        v: Vec<f64>,
        /// ∫_{t[0]}^{t[i]} f dT.
        cum: Vec<f64>,
        /// Slope of interval i, (v[i+1] − v[i]) / (t[i+1] − t[i]).
        slope: Vec<f64>,
        /// 1 / spacing if the knots are uniform (relative 1e-9), else 0.
        inv_h: f64,
        /// (t, v, slope, cum) of each knot in one 32-byte record, so that a vector
        /// lookup loads one record per lane instead of gathering four tables.
        rec: Vec<[f64; 4]>,
    },
}

impl PropEval {
    pub fn new(p: &Prop) -> Result<PropEval, String> {
        match p {
            Prop::Const(v) => Ok(PropEval::Const(*v)),
            Prop::Table { temperature, value } => {
                let n = temperature.len();
                if n == 0 || value.len() != n {
                    return Err(format!("property table with {} temperatures and {} values", n, value.len()));
                }
                if temperature.windows(2).any(|w| !(w[1] > w[0])) {
                    return Err("property table temperatures must increase strictly".into());
                }
                let mut cum = vec![0.0; n];
                for i in 1..n {
                    cum[i] = cum[i - 1] + 0.5 * (value[i] + value[i - 1]) * (temperature[i] - temperature[i - 1]);
                }
                let mut inv_h = 0.0;
                if n >= 2 {
                    let h = (temperature[n - 1] - temperature[0]) / (n - 1) as f64;
                    if temperature.iter().enumerate().all(|(i, &ti)| (ti - (temperature[0] + h * i as f64)).abs() <= 1e-9 * h) {
                        inv_h = 1.0 / h;
                    }
                }
                let mut slope: Vec<f64> = (1..n).map(|i| (value[i] - value[i - 1]) / (temperature[i] - temperature[i - 1])).collect();
                slope.push(0.0);
                let rec = (0..n).map(|i| [temperature[i], value[i], slope[i], cum[i]]).collect();
                Ok(PropEval::Table { t: temperature.clone(), v: value.clone(), cum, slope, inv_h, rec })
            }
        }
    }

    /// The branch-free view if this is a table of at least two uniformly spaced knots.
    #[inline]
    pub fn uniform(&self) -> Option<Uniform<'_>> {
        match self {
            PropEval::Table { t, v, cum, slope, inv_h, rec } if *inv_h > 0.0 && t.len() >= 2 => {
                Some(Uniform { t, v, slope, cum, rec, t_first: t[0], t_last: t[t.len() - 1], inv_h: *inv_h, imax: t.len() - 2 })
            }
            _ => None,
        }
    }

    /// Whether the property is a constant.
    pub fn is_const(&self) -> bool {
        matches!(self, PropEval::Const(_))
    }

    /// Interval index `i` with t[i] ≤ x < t[i+1] (for x inside the table).
    #[inline]
    fn interval(t: &[f64], inv_h: f64, x: f64) -> usize {
        let n = t.len();
        if inv_h > 0.0 {
            (((x - t[0]) * inv_h) as usize).min(n - 2)
        } else {
            t.partition_point(|&ti| ti <= x).saturating_sub(1).min(n - 2)
        }
    }

    /// Value at temperature `x` (K); identical to `Prop::at` (up to round-off).
    #[inline]
    pub fn at(&self, x: f64) -> f64 {
        match self {
            PropEval::Const(v) => *v,
            PropEval::Table { t, v, slope, inv_h, .. } => {
                let n = t.len();
                if n == 1 || !(x > t[0]) {
                    return v[0];
                }
                if x >= t[n - 1] {
                    return v[n - 1];
                }
                let i = Self::interval(t, *inv_h, x);
                v[i] + slope[i] * (x - t[i])
            }
        }
    }

    /// Antiderivative F(x) = ∫_{ref}^{x} f dT (fixed but unspecified reference): only
    /// differences are meaningful. Exact for the piecewise-linear table.
    #[inline]
    pub fn integral(&self, x: f64) -> f64 {
        match self {
            PropEval::Const(v) => v * x,
            PropEval::Table { t, v, cum, slope, inv_h, .. } => {
                let n = t.len();
                if n == 1 || !(x > t[0]) {
                    return v[0] * (x - t[0]);
                }
                if x >= t[n - 1] {
                    return cum[n - 1] + v[n - 1] * (x - t[n - 1]);
                }
                let i = Self::interval(t, *inv_h, x);
                let dx = x - t[i];
                cum[i] + dx * (v[i] + 0.5 * slope[i] * dx)
            }
        }
    }

    /// Mean value over [x0, x1] (the chord ∫f/Δx), or f at the midpoint when the
    /// interval is tiny.
    #[inline]
    pub fn mean(&self, x0: f64, x1: f64) -> f64 {
        match self {
            PropEval::Const(v) => *v,
            _ => {
                let dx = x1 - x0;
                if dx.abs() <= 1e-9 * (1.0 + x0.abs()) {
                    self.at(0.5 * (x0 + x1))
                } else {
                    (self.integral(x1) - self.integral(x0)) / dx
                }
            }
        }
    }
}

/// Branch-free evaluation of a uniformly spaced table ([`PropEval::uniform`]): the same
/// values as [`PropEval::at`] and [`PropEval::integral`] inside the table (beyond its ends
/// up to round-off), for the conduction's per-cell loops.
#[derive(Clone, Copy, Debug)]
pub struct Uniform<'a> {
    t: &'a [f64],
    v: &'a [f64],
    slope: &'a [f64],
    cum: &'a [f64],
    rec: &'a [[f64; 4]],
    t_first: f64,
    t_last: f64,
    inv_h: f64,
    imax: usize,
}

impl Uniform<'_> {
    /// x clamped to the table and its interval index.
    #[inline(always)]
    fn locate(&self, x: f64) -> (f64, usize) {
        let xc = if x > self.t_first { x } else { self.t_first };
        let xc = if xc < self.t_last { xc } else { self.t_last };
        // i32: packed conversion exists (the value is in [0, n − 1])
        let i = (((xc - self.t_first) * self.inv_h) as i32).min(self.imax as i32) as usize;
        (xc, i)
    }
    /// Value at `x` (K).
    #[inline(always)]
    pub fn at(&self, x: f64) -> f64 {
        let (xc, i) = self.locate(x);
        // SAFETY: i ≤ imax = n − 2 and all four tables have n ≥ 2 entries
        unsafe { self.v.get_unchecked(i) + self.slope.get_unchecked(i) * (xc - self.t.get_unchecked(i)) }
    }
    /// Antiderivative, as [`PropEval::integral`].
    #[inline(always)]
    pub fn integral(&self, x: f64) -> f64 {
        let (xc, i) = self.locate(x);
        // SAFETY: as in `at`
        unsafe {
            let dx = xc - self.t.get_unchecked(i);
            let inner = self.cum.get_unchecked(i) + dx * (self.v.get_unchecked(i) + 0.5 * self.slope.get_unchecked(i) * dx);
            let end = if x < self.t_first { *self.v.get_unchecked(0) } else { *self.v.get_unchecked(self.imax + 1) };
            inner + end * (x - xc)
        }
    }

    /// Four lanes of `locate`: (x clamped, the four record offsets in f64 units). The
    /// same operations as the scalar code (max/min with the select's NaN rule,
    /// truncation), so the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn locate4(&self, x: __m256d) -> (__m256d, [usize; 4]) {
        // max_pd(a, b) = a > b ? a : b and min_pd(a, b) = a < b ? a : b, as `locate`
        let xc = _mm256_min_pd(_mm256_max_pd(x, _mm256_set1_pd(self.t_first)), _mm256_set1_pd(self.t_last));
        let q = _mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(xc, _mm256_set1_pd(self.t_first)), _mm256_set1_pd(self.inv_h)));
        let q = _mm_slli_epi32::<2>(_mm_min_epi32(q, _mm_set1_epi32(self.imax as i32)));
        let i = [_mm_cvtsi128_si32(q), _mm_extract_epi32::<1>(q), _mm_extract_epi32::<2>(q), _mm_extract_epi32::<3>(q)];
        (xc, i.map(|v| v as usize))
    }

    /// The two halves (t, v) and (slope, cum) of the records of four lanes, transposed:
    /// 128-bit loads joined by `vinsertf128` and unpacked (no cross-lane permute, which
    /// is slow on some cores). Safety: AVX2, offsets from [`Uniform::locate4`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn half4(&self, i: [usize; 4], h: usize) -> (__m256d, __m256d) {
        // SAFETY: 0 ≤ i/4 ≤ imax < rec.len(), h ∈ {0, 2}
        let p = (self.rec.as_ptr() as *const f64).add(h);
        let a = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(p.add(i[0]))), _mm_loadu_pd(p.add(i[2])));
        let b = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(p.add(i[1]))), _mm_loadu_pd(p.add(i[3])));
        (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b))
    }

    /// [`Uniform::at`] on four lanes (same bits). Safety: the CPU has AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) unsafe fn at4(&self, x: __m256d) -> __m256d {
        let (xc, i) = self.locate4(x);
        let (t, v) = self.half4(i, 0);
        let (s, _) = self.half4(i, 2);
        _mm256_add_pd(v, _mm256_mul_pd(s, _mm256_sub_pd(xc, t)))
    }

    /// [`Uniform::integral`] on four lanes (same bits). Safety: the CPU has AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) unsafe fn integral4(&self, x: __m256d) -> __m256d {
        let (xc, i) = self.locate4(x);
        let (t, v) = self.half4(i, 0);
        let (s, cum) = self.half4(i, 2);
        let dx = _mm256_sub_pd(xc, t);
        let inner = _mm256_add_pd(cum, _mm256_mul_pd(dx, _mm256_add_pd(v, _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(0.5), s), dx))));
        let below = _mm256_cmp_pd::<_CMP_LT_OQ>(x, _mm256_set1_pd(self.t_first));
        let end = _mm256_blendv_pd(_mm256_set1_pd(*self.v.get_unchecked(self.imax + 1)), _mm256_set1_pd(*self.v.get_unchecked(0)), below);
        _mm256_add_pd(inner, _mm256_mul_pd(end, _mm256_sub_pd(x, xc)))
    }
}

/// Thermal properties of one material, prepared for the conduction kernels.
#[derive(Clone, Debug)]
pub struct ThermalProps {
    /// k(T) (W/m/K).
    pub k: PropEval,
    /// Cp(T) (J/kg/K); its integral is the specific heat content.
    pub cp: PropEval,
    /// ε(T) (-).
    pub eps: PropEval,
    /// α(T) (1/K); its integral is the thermal strain.
    pub alpha: PropEval,
}

impl ThermalProps {
    pub fn new(m: &Material) -> Result<ThermalProps, String> {
        let e = |what: &str, r: Result<PropEval, String>| r.map_err(|s| format!("material `{}`, {what}: {s}", m.name));
        Ok(ThermalProps {
            k: e("conductivity", PropEval::new(&m.conductivity))?,
            cp: e("heat_capacity", PropEval::new(&m.heat_capacity))?,
            eps: e("emissivity", PropEval::new(&m.emissivity))?,
            alpha: e("expansion", PropEval::new(&m.expansion))?,
        })
    }
    /// Prepare every material of a run.
    pub fn all(materials: &[Material]) -> Result<Vec<ThermalProps>, String> {
        materials.iter().map(ThermalProps::new).collect()
    }
}

/// Check the per-cell inputs shared by the thermal functions.
pub(crate) fn check_cells(n: usize, t: &[f64], rho: &[f64], mat: &[u16], nmat: usize) -> Result<(), String> {
    if t.len() != n || rho.len() != n || mat.len() != n {
        return Err(format!(
            "thermal: field lengths (T {}, ρ {}, material {}) differ from the {} grid cells",
            t.len(),
            rho.len(),
            mat.len(),
            n
        ));
    }
    for c in 0..n {
        let m = mat[c];
        if m == VACUUM {
            continue;
        }
        if m as usize >= nmat {
            return Err(format!("thermal: cell {c} has material index {m} but only {nmat} materials are defined"));
        }
        if !(rho[c] > 0.0) || !rho[c].is_finite() {
            return Err(format!("thermal: cell {c} is matter with density {} (must be > 0)", rho[c]));
        }
        if !(t[c] > 0.0) || !t[c].is_finite() {
            return Err(format!("thermal: cell {c} has temperature {} K (must be finite and > 0)", t[c]));
        }
    }
    Ok(())
}

/// Heat content Σ ρ V ∫_{ref}^{T} Cp dT over the matter cells (J), reference fixed per
/// material (only differences matter). The quantity conduction conserves.
pub fn heat_content(cell_volume: f64, t: &[f64], rho: &[f64], mat: &[u16], materials: &[Material]) -> Result<f64, String> {
    check_cells(t.len(), t, rho, mat, materials.len())?;
    let props = ThermalProps::all(materials)?;
    let mut s = 0.0;
    for c in 0..t.len() {
        if mat[c] != VACUUM {
            s += rho[c] * props[mat[c] as usize].cp.integral(t[c]);
        }
    }
    Ok(s * cell_volume)
}

/// Add heat (J per cell; e.g. one beam pulse, deposited "instantaneously") by raising the
/// temperature so that ρ V ∫_{T}^{T'} Cp dT equals the energy exactly (Newton on the
/// exact heat content, bracketed). Vacuum cells must receive no energy.
pub fn add_heat(cell_volume: f64, t: &mut [f64], energy: &[f64], rho: &[f64], mat: &[u16], materials: &[Material]) -> Result<(), String> {
    check_cells(t.len(), t, rho, mat, materials.len())?;
    if energy.len() != t.len() {
        return Err("add_heat: energy length differs from the cell count".into());
    }
    let props = ThermalProps::all(materials)?;
    for c in 0..t.len() {
        let e = energy[c];
        if e == 0.0 {
            continue;
        }
        if mat[c] == VACUUM {
            return Err(format!("add_heat: energy {e} J given to vacuum cell {c}"));
        }
        let cp = &props[mat[c] as usize].cp;
        let target = cp.integral(t[c]) + e / (rho[c] * cell_volume);
        let mut x = t[c] + e / (rho[c] * cell_volume * cp.at(t[c]).max(1e-30));
        for _ in 0..60 {
            let f = cp.integral(x) - target;
            let d = cp.at(x);
            if !(d > 0.0) {
                return Err(format!("add_heat: non-positive heat capacity at {x} K"));
            }
            let dx = f / d;
            x -= dx;
            if dx.abs() <= 1e-13 * x.abs() {
                break;
            }
        }
        if !(x > 0.0) || !x.is_finite() {
            return Err(format!("add_heat: cell {c} cannot absorb {e} J"));
        }
        t[c] = x;
    }
    Ok(())
}

/// Linear thermal strain per cell, ε_th = ∫_{T_ref}^{T} α dT (= α ΔT for constant α),
/// exact for tabulated α(T). Vacuum cells get 0. For the quasi-static thermoelastic
/// update between pulses: the isotropic thermal strain tensor is ε_th δ_ij.
pub fn thermal_strain(t: &[f64], t_ref: &[f64], mat: &[u16], materials: &[Material]) -> Result<Vec<f64>, String> {
    if t.len() != t_ref.len() || t.len() != mat.len() {
        return Err("thermal_strain: T, T_ref and material lengths differ".into());
    }
    let props = ThermalProps::all(materials)?;
    let mut out = vec![0.0; t.len()];
    for c in 0..t.len() {
        let m = mat[c];
        if m == VACUUM {
            continue;
        }
        let p = props.get(m as usize).ok_or_else(|| format!("thermal_strain: unknown material index {m} in cell {c}"))?;
        out[c] = p.alpha.integral(t[c]) - p.alpha.integral(t_ref[c]);
    }
    Ok(out)
}

/// Lumped check of a free body: the volume-weighted mean linear thermal strain and the
/// relative volume change (1 + ε)³ − 1 it implies for an unconstrained body.
pub fn mean_thermal_strain(strain: &[f64], mat: &[u16]) -> (f64, f64) {
    let (mut s, mut n) = (0.0, 0usize);
    for (e, &m) in strain.iter().zip(mat) {
        if m != VACUUM {
            s += e;
            n += 1;
        }
    }
    let mean = if n > 0 { s / n as f64 } else { 0.0 };
    (mean, (1.0 + mean).powi(3) - 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::library;

    #[test]
    fn prop_eval_matches_prop_and_integral_is_exact() {
        let g = library::graphite();
        let w = library::tungsten();
        for p in [&g.conductivity, &g.heat_capacity, &w.heat_capacity, &w.conductivity] {
            let e = PropEval::new(p).unwrap();
            for i in 0..500 {
                let x = 100.0 + 8.0 * i as f64;
                assert!((e.at(x) - p.at(x)).abs() <= 1e-12 * p.at(x).abs(), "{x}");
            }
            // integral vs fine trapezoid quadrature of Prop::at
            let (x0, x1) = (250.0, 3200.0);
            let nq = 200_000;
            let h = (x1 - x0) / nq as f64;
            let q: f64 = (0..nq).map(|i| 0.5 * (p.at(x0 + h * i as f64) + p.at(x0 + h * (i + 1) as f64)) * h).sum();
            let ex = e.integral(x1) - e.integral(x0);
            assert!((ex - q).abs() < 1e-8 * q.abs(), "{ex} vs {q}");
        }
    }

    #[test]
    fn uniform_view_matches_prop_eval() {
        let g = library::graphite();
        for p in [&g.conductivity, &g.heat_capacity] {
            let e = PropEval::new(p).unwrap();
            let u = e.uniform().expect("sampled tables are uniform");
            for i in 0..800 {
                let x = 20.0 + 5.0 * i as f64;
                let (a, b) = (e.at(x), u.at(x));
                assert!((a - b).abs() <= 1e-14 * a.abs(), "at {x}: {a} vs {b}");
                let (a, b) = (e.integral(x), u.integral(x));
                assert!((a - b).abs() <= 1e-13 * a.abs().max(1.0), "integral {x}: {a} vs {b}");
                if x > 200.0 && x < 3500.0 {
                    assert_eq!(e.at(x).to_bits(), u.at(x).to_bits(), "{x}");
                    assert_eq!(e.integral(x).to_bits(), u.integral(x).to_bits(), "{x}");
                }
            }
        }
        assert!(PropEval::Const(1.0).uniform().is_none());
    }

    #[test]
    fn add_heat_is_exact_in_heat_content() {
        let g = library::graphite();
        let mats = vec![g];
        let v = 1e-9;
        let mut t = vec![300.0, 900.0, 2000.0];
        let rho = vec![1830.0; 3];
        let mat = vec![0u16; 3];
        let e = vec![0.5, 3.0, 0.0];
        let h0 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
        add_heat(v, &mut t, &e, &rho, &mat, &mats).unwrap();
        let h1 = heat_content(v, &t, &rho, &mat, &mats).unwrap();
        assert!(((h1 - h0) - 3.5).abs() < 1e-11 * 3.5, "{}", h1 - h0);
        assert!(t[0] > 300.0 && t[2] == 2000.0);
    }

    #[test]
    fn thermal_strain_constant_alpha_and_table() {
        let mut m = library::copper();
        m.expansion = Prop::Const(17e-6);
        let mats = vec![m.clone()];
        let s = thermal_strain(&[400.0, 300.0], &[300.0, 300.0], &[0, VACUUM], &mats).unwrap();
        assert!((s[0] - 17e-4).abs() < 1e-15 && s[1] == 0.0, "{}", s[0]);
        // tabulated α: ∫ of a linear α = 1e-6 + 1e-8 (T − 300) from 300 to 500 K
        m.expansion = Prop::Table { temperature: vec![300.0, 500.0], value: vec![1e-6, 3e-6] };
        let s = thermal_strain(&[500.0], &[300.0], &[0], &[m]).unwrap();
        assert!((s[0] - 4e-4).abs() < 1e-16, "{}", s[0]);
        // lumped: uniform strain gives that mean and (1+ε)³ − 1 volume change
        let (mean, dv) = mean_thermal_strain(&[4e-4, 4e-4, 0.0], &[0, 0, VACUUM]);
        assert!((mean - 4e-4).abs() < 1e-18, "{mean}");
        assert!((dv - ((1.0f64 + 4e-4).powi(3) - 1.0)).abs() < 1e-15, "{dv}");
    }
}
