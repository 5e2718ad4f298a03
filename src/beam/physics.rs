//! Electronic stopping of swift heavy ions: the Bethe formula with the corrections that
//! matter for relativistic heavy ions (the ATIMA/CATIMA recipe, Weick, Geissel, Scheidenberger
//! et al., NIM B 164 (2000) 168; CATIMA, Prochazka 2017):
//!
//! S = K z_eff² (Z/A) / β² · [ (L₀ − β² − C/Z)·(1 + L_Barkas) − δ/2 + ΔL_LS ],
//! L₀ = ln(2 mₑc² β²γ² / I), K = 4π N_A rₑ² mₑc² = 0.307075 MeV cm²/mol.
//!
//! - effective charge: Pierce & Blann, Phys. Rev. 173 (1968) 390,
//!   z_eff = z [1 − exp(−0.95 v/(v₀ z^{2/3}))], applied at all energies (as CATIMA does; it
//!   tends to z at high velocity: 0.7% on S at 1 GeV/u for U);
//! - density effect δ: Sternheimer's oscillator model (1952; Sternheimer, Berger & Seltzer
//!   1984) with subshell occupations from the Madelung rule and binding energies from the
//!   Thomas–Fermi–Latter potential, scaled (ρ_s) to reproduce I;
//! - shell correction C: Barkas & Berger (1964) formula in η = βγ (as in ICRU 49 §2.4);
//! - Barkas: Jackson & McCarthy, Phys. Rev. B 6 (1972) 4131, with Lindhard's V²F(V)
//!   at V = βγ/(α√Z₂), L_B = 2 z V²F(V)/(V² √Z₂), as a factor (1 + L_B) on the whole
//!   first-order stopping number L₀ − β² − C/Z (the ATIMA convention, Weick et al. 2000):
//!   the z³ term scales with the z² term it corrects, shell correction included;
//! - Lindhard & Sørensen, Phys. Rev. A 53 (1996) 2443: exact relativistic close-collision
//!   correction from Dirac phase shifts (point nucleus), which contains the Bloch and Mott
//!   terms. Needs the bare charge z.
//!
//! Valid ~30 MeV/u – 10 GeV/u. `stopping` blends it below 30 MeV/u into heavy-ion scaling
//! (ZBL effective charge² × unit-charge stopping, [`z_effective_zbl`]) and continues ∝ √E
//! below `E_LOW`, for the range integral. The low-energy part is the least accurate: for
//! U-238 against CATIMA (whose stopping there is SRIM's) it is within −4…−3% in graphite at
//! 1–20 MeV/u, and −21% (1 MeV/u) to +12% (5 MeV/u) in tungsten, where the unit-charge
//! Bethe formula with the Barkas–Berger shell correction is poor; the range at 100 MeV/u
//! still comes within 1% (tests/beam_catima.rs).

use super::ions::{AMU_MEV, ELECTRON_MASS_MEV};
use crate::material::Element;

/// 4π N_A rₑ² mₑc² (MeV cm²/mol), PDG.
pub const K_BETHE: f64 = 0.307_075;
/// Fine-structure constant.
pub const ALPHA: f64 = 1.0 / 137.035_999_084;

/// ICRU 37 / ICRU 49 mean excitation energies (eV) of the elements Z = 1..92 (as tabulated
/// by NIST ESTAR/PSTAR; condensed phase for the solids, gas for H, N, O, F, Ne, Cl, Ar,
/// Kr, Xe, Rn).
pub const I_EV: [f64; 92] = [
    19.2, 41.8, 40.0, 63.7, 76.0, 78.0, 82.0, 95.0, 115.0, 137.0, // 1-10
    149.0, 156.0, 166.0, 173.0, 173.0, 180.0, 174.0, 188.0, 190.0, 191.0, // 11-20
    216.0, 233.0, 245.0, 257.0, 272.0, 286.0, 297.0, 311.0, 322.0, 330.0, // 21-30
    334.0, 350.0, 347.0, 348.0, 357.0, 352.0, 363.0, 366.0, 379.0, 393.0, // 31-40
    417.0, 424.0, 428.0, 441.0, 449.0, 470.0, 470.0, 469.0, 488.0, 488.0, // 41-50
    487.0, 485.0, 491.0, 482.0, 488.0, 491.0, 501.0, 523.0, 535.0, 546.0, // 51-60
    560.0, 574.0, 580.0, 591.0, 614.0, 628.0, 650.0, 658.0, 674.0, 684.0, // 61-70
    694.0, 705.0, 718.0, 727.0, 736.0, 746.0, 757.0, 790.0, 790.0, 800.0, // 71-80
    810.0, 823.0, 823.0, 830.0, 825.0, 794.0, 827.0, 826.0, 841.0, 847.0, // 81-90
    878.0, 890.0, // 91-92
];

/// Energy (MeV/u) below which the stopping is continued ∝ √E (velocity-proportional): the
/// unit-charge Bethe formula that the heavy-ion scaling rests on holds for protons down to
/// ~1 MeV (ICRU 49 §2), and the √E law (Lindhard–Scharff) describes heavy ions below.
pub const E_LOW: f64 = 1.0;

/// A stopping medium: what the Bethe formula needs from a material.
#[derive(Clone, Debug)]
pub struct Medium {
    /// ⟨Z/A⟩ (mol/g).
    pub z_over_a: f64,
    /// Mean excitation energy (eV).
    pub i_ev: f64,
    /// Sternheimer oscillators for the density effect: (ν_i², f_i) with ν_i = ρ_s E_i/ħω_p
    /// in units of the plasma energy; ν = 0 for conduction electrons.
    pub oscillators: Vec<(f64, f64)>,
    /// Per element: electron fraction, Z, I (eV).
    pub elements: Vec<(f64, f64, f64)>,
    /// Fermi velocity of the valence electrons (outermost ns, np group) as a free electron
    /// gas at the material's density, in units of the Bohr velocity v₀: what the low-energy
    /// effective charge ([`z_effective_zbl`]) sees.
    pub v_fermi: f64,
}

/// Madelung filling order of the subshells (n, l).
const AUFBAU: [(u32, u32); 19] = [
    (1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (4, 0), (3, 2), (4, 1), (5, 0), (4, 2),
    (5, 1), (6, 0), (4, 3), (5, 2), (6, 1), (7, 0), (5, 3), (6, 2), (7, 1),
];

/// Ground-state subshell occupations (Madelung rule) and binding energies (eV) from the
/// Thomas–Fermi potential with Latter's tail, V(r) = −max(Z φ(r/a), 1)/r, a = 0.8853 a₀
/// Z^{−1/3}, φ from Molière's fit (0.35 e^{−0.3x} + 0.55 e^{−1.2x} + 0.10 e^{−6x}); the
/// radial equation is solved per (n, l) by Numerov shooting on a log grid with node
/// counting (Latter, Phys. Rev. 99 (1955) 510: such levels follow Hartree–Fock within
/// ~10% for inner and ~30% for outer shells, far better than Slater's rules for d and f).
/// Returns (E_eV, occupation, n, l).
pub fn atomic_levels(z: u32) -> Vec<(f64, f64, u32, u32)> {
    const HARTREE_EV: f64 = 27.211_386;
    let zf = z as f64;
    let a = 0.8853 * zf.powf(-1.0 / 3.0);
    let npts = 3000usize;
    let (x0, x1) = ((1e-4 / zf).ln(), 60.0f64.ln());
    let h = (x1 - x0) / (npts - 1) as f64;
    let h12 = h * h / 12.0;
    let r: Vec<f64> = (0..npts).map(|i| (x0 + i as f64 * h).exp()).collect();
    let v: Vec<f64> = r
        .iter()
        .map(|&ri| {
            let x = ri / a;
            let phi = 0.35 * (-0.3 * x).exp() + 0.55 * (-1.2 * x).exp() + 0.10 * (-6.0 * x).exp();
            -(zf * phi).max(1.0) / ri
        })
        .collect();
    // nodes of u = √r y, y'' = f y, f = 2 r² (V − E) + (l + ½)², integrated outwards until
    // deep in the forbidden region (no node can follow; Numerov would go unstable)
    let nodes = |e: f64, l: u32| -> u32 {
        let lh = l as f64 + 0.5;
        let f = |i: usize| 2.0 * r[i] * r[i] * (v[i] - e) + lh * lh;
        let (mut y0, mut y1) = ((lh * x0).exp(), (lh * (x0 + h)).exp());
        let mut cnt = 0;
        let (mut f0, mut f1) = (f(0), f(1));
        for i in 1..npts - 1 {
            let f2 = f(i + 1);
            if h12 * f2 > 0.3 {
                break;
            }
            let y2 = (2.0 * y1 * (1.0 + 5.0 * h12 * f1) - y0 * (1.0 - h12 * f0)) / (1.0 - h12 * f2);
            if y2 * y1 < 0.0 {
                cnt += 1;
            }
            y0 = y1;
            y1 = y2;
            if y1.abs() > 1e200 {
                y0 *= 1e-200;
                y1 *= 1e-200;
            }
            f0 = f1;
            f1 = f2;
        }
        cnt
    };
    let mut out = Vec::new();
    let mut left = z;
    for &(n, l) in AUFBAU.iter() {
        if left == 0 {
            break;
        }
        let k = left.min(2 * (2 * l + 1));
        left -= k;
        let (mut lo, mut hi) = (-0.6 * zf * zf, 0.0f64);
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if nodes(mid, l) >= n - l {
                hi = mid
            } else {
                lo = mid
            }
        }
        let e = (-0.5 * (lo + hi) * HARTREE_EV).max(1.0);
        out.push((e, k as f64, n, l));
    }
    out
}

impl Medium {
    /// From a composition (mass fractions), density (kg/m³) and an optional I override.
    /// `condensed`: in a solid or liquid the electrons of each atom's outermost (ns, np)
    /// group are treated as conduction/valence electrons (ν = 0) in the density effect.
    pub fn new(composition: &[Element], density: f64, i_override: Option<f64>, condensed: bool) -> Result<Medium, String> {
        if composition.is_empty() {
            return Err("material has an empty composition: cannot compute stopping power".into());
        }
        let wsum: f64 = composition.iter().map(|e| e.mass_fraction).sum();
        if !(wsum > 0.0) || !(density > 0.0) {
            return Err("material composition or density is not positive".into());
        }
        let mut za = 0.0;
        let mut ln_i = 0.0;
        let mut els = Vec::new();
        for e in composition {
            if e.z == 0 || e.z > 92 || !(e.a > 0.0) || !(e.mass_fraction >= 0.0) {
                return Err(format!("element Z = {}, A = {}: stopping data exist for Z = 1..92", e.z, e.a));
            }
            let w = e.mass_fraction / wsum * e.z as f64 / e.a;
            za += w;
            let i = I_EV[e.z as usize - 1];
            ln_i += w * i.ln();
            els.push((w, e.z as f64, i));
        }
        for el in &mut els {
            el.0 /= za;
        }
        // Bragg additivity of ln I (ICRU 37 §4), unless the material gives I.
        let i_ev = i_override.unwrap_or((ln_i / za).exp());
        if !(i_ev > 0.0) {
            return Err(format!("mean excitation energy {i_ev} eV is not positive"));
        }
        // Sternheimer oscillator model (Sternheimer, Phys. Rev. 88 (1952) 851; Sternheimer,
        // Berger & Seltzer, At. Data Nucl. Data Tables 30 (1984) 261).
        let hw_p = 28.816 * (density * 1e-3 * za).sqrt(); // eV
        let mut bound: Vec<(f64, f64)> = Vec::new(); // (E_eV, f)
        let mut fc = 0.0;
        let mut fval = 0.0;
        for &(fe, z2, _) in &els {
            let z = z2 as u32;
            let lv = atomic_levels(z);
            let nmax = lv.iter().filter(|x| x.3 < 2).map(|x| x.2).max().unwrap_or(1);
            for &(e, k, n, l) in &lv {
                let f = fe * k / z2;
                if n == nmax && l < 2 {
                    fval += f;
                }
                if condensed && n == nmax && l < 2 && z > 2 {
                    fc += f;
                } else {
                    bound.push((e, f));
                }
            }
        }
        // valence electrons per a₀³: fval · ⟨Z/A⟩ · ρ (g/cm³) · N_A · a₀³ (cm³)
        const AVOGADRO: f64 = 6.022_140_76e23;
        const BOHR_CM: f64 = 5.291_772_109e-9;
        let n_val = fval * za * density * 1e-3 * AVOGADRO * BOHR_CM.powi(3);
        let v_fermi = (3.0 * std::f64::consts::PI * std::f64::consts::PI * n_val).cbrt();
        let ln_i_of = |r: f64| -> f64 {
            let mut s = 0.0;
            for &(e, f) in &bound {
                s += f * 0.5 * ((r * e).powi(2) + 2.0 / 3.0 * f * hw_p * hw_p).ln();
            }
            if fc > 0.0 {
                s += fc * (hw_p * fc.sqrt()).ln();
            }
            s
        };
        let target = i_ev.ln();
        let (mut lo, mut hi) = (1e-4f64, 1e4f64);
        for _ in 0..200 {
            let mid = (lo * hi).sqrt();
            if ln_i_of(mid) > target {
                hi = mid
            } else {
                lo = mid
            }
        }
        let rs = (lo * hi).sqrt();
        let mut osc: Vec<(f64, f64)> = bound.iter().map(|&(e, f)| ((rs * e / hw_p).powi(2), f)).collect();
        if fc > 0.0 {
            osc.push((0.0, fc));
        }
        Ok(Medium { z_over_a: za, i_ev, oscillators: osc, elements: els, v_fermi })
    }

    /// Density-effect correction δ at βγ (Sternheimer oscillator model): with
    /// l_i² = ν_i² + (2/3) f_i (bound) or f_c (conduction), L solves
    /// 1/β² − 1 = Σ f_i/(ν_i² + L²), and δ = Σ f_i ln((l_i² + L²)/l_i²) − L²(1 − β²).
    pub fn delta(&self, betagamma: f64) -> f64 {
        let bg2 = betagamma * betagamma;
        let beta2 = bg2 / (1.0 + bg2);
        let lhs = 1.0 / beta2 - 1.0;
        let f = |l2: f64| self.oscillators.iter().map(|&(n2, fi)| fi / (n2 + l2)).sum::<f64>();
        let has_cond = self.oscillators.iter().any(|&(n2, _)| n2 == 0.0);
        if !has_cond && f(0.0) <= lhs {
            return 0.0;
        }
        let (mut lo, mut hi) = (1e-14f64, 1e10f64);
        for _ in 0..120 {
            let mid = (lo * hi).sqrt();
            if f(mid) > lhs {
                lo = mid
            } else {
                hi = mid
            }
        }
        let l2 = (lo * hi).sqrt();
        let mut d = 0.0;
        for &(n2, fi) in &self.oscillators {
            let li2 = if n2 == 0.0 { fi } else { n2 + 2.0 / 3.0 * fi };
            d += fi * ((li2 + l2) / li2).ln();
        }
        (d - l2 * (1.0 - beta2)).max(0.0)
    }
}

/// Pierce–Blann effective charge at velocity β.
pub fn z_effective(z: f64, beta: f64) -> f64 {
    z * (1.0 - (-0.95 * beta / ALPHA / z.powf(2.0 / 3.0)).exp())
}

/// Effective stopping charge of a partly stripped ion at low velocity, the heavy-ion
/// scaling of Ziegler, Biersack & Littmark (The Stopping and Range of Ions in Solids,
/// 1985, §3, after Brandt & Kitagawa, Phys. Rev. B 25 (1982) 5631): the ionisation
/// fraction q at the ion's speed relative to the target's valence electrons,
/// y_r = v_r/(v₀ z^{2/3}) with v_r = v (1 + v_F²/(5v²)) (v ≥ v_F) or
/// (3v_F/4)(1 + 2v²/(3v_F²) − v⁴/(15v_F⁴)), y_r ≥ max(0.13, z^{−2/3});
/// q = 1 − exp(0.803 y_r^0.3 − 1.3167 y_r^0.6 − 0.38157 y_r − 0.008983 y_r²);
/// then the bound electrons, screening over the length Λ (units of a₀), add
/// (1 − q) ln(1 + (4Λv_F/1.919)²)/(2v_F²) to ζ = z_eff/z. `v_fermi` in units of v₀
/// (computed, [`Medium::v_fermi`], where ZBL take a per-element table; it enters only
/// through v_r and the weak screening term). For z ≤ 2 (H and He, which ZBL treat
/// separately) returns the Pierce–Blann charge.
pub fn z_effective_zbl(z: f64, beta: f64, v_fermi: f64) -> f64 {
    if z <= 2.0 {
        return z_effective(z, beta);
    }
    let vf = v_fermi.max(1e-6);
    let v = beta / ALPHA;
    let vr = if v >= vf {
        v * (1.0 + vf * vf / (5.0 * v * v))
    } else {
        let x = v * v / (vf * vf);
        0.75 * vf * (1.0 + x * (2.0 / 3.0 - x / 15.0))
    };
    let z13 = z.cbrt();
    let z23 = z13 * z13;
    let yr = (vr / z23).max(0.13).max(1.0 / z23);
    let a = -0.803 * yr.powf(0.3) + 1.3167 * yr.powf(0.6) + 0.381_57 * yr + 0.008_983 * yr * yr;
    let q = (1.0 - (-a.min(50.0)).exp()).clamp(0.0, 1.0);
    // screening length Λ (a₀) of the ion's remaining electrons (ZBL eq. 3-39, λ factor 1)
    let b = (0.12 + 0.025 * z).clamp(0.32, 0.43) / z13;
    let l0 = (0.8 - q * (0.6 + z / 30.0).min(1.2)) / z13;
    let q_hi = (0.9 - 0.025 * z).max(0.0);
    let l1 = if q < 0.2 {
        0.0
    } else if q < q_hi {
        b * (q - 0.2) / (q_hi - 0.200_000_1).abs()
    } else if q < (1.0 - 0.025 * z.min(16.0)).max(0.0) {
        b
    } else {
        b * (1.0 - q) / (0.025 * z.min(16.0))
    };
    let lam = l1.max(l0);
    let h = 4.0 * lam * vf / 1.919;
    let zeta = q + (1.0 - q) * (h * h).ln_1p() / (2.0 * vf * vf);
    z * zeta.min(1.0)
}

/// Barkas–Berger shell correction C (so that the term is C/Z) for one element of mean
/// excitation `i_ev` at η = βγ; below η = 0.13 held at its η = 0.13 value.
pub fn shell_correction(i_ev: f64, betagamma: f64) -> f64 {
    let eta = betagamma.max(0.13);
    let e2 = 1.0 / (eta * eta);
    let e4 = e2 * e2;
    let e6 = e4 * e2;
    (0.422_377 * e2 + 0.030_404_3 * e4 - 0.000_381_06 * e6) * 1e-6 * i_ev * i_ev
        + (3.858_019 * e2 - 0.166_798_9 * e4 + 0.001_579_55 * e6) * 1e-9 * i_ev * i_ev * i_ev
}

/// Lindhard's Barkas function V²F(V) (Lindhard, NIM 132 (1976) 1; as tabulated for the
/// Jackson–McCarthy form): 0.33, 0.30, 0.26, 0.23 at V = 1..4, then 0.45/√V.
fn v2f(v: f64) -> f64 {
    const T: [f64; 4] = [0.33, 0.30, 0.26, 0.23];
    if v >= 4.0 {
        0.45 / v.sqrt()
    } else if v <= 1.0 {
        T[0]
    } else {
        let i = (v.floor() as usize).min(3) - 1;
        let f = v - (i + 1) as f64;
        T[i] + f * (T[i + 1] - T[i])
    }
}

/// Barkas term L_B (relative, multiplies L₀ − β² − C/Z) for charge `zp` at η = βγ on a
/// target element `z2`.
pub fn barkas(zp: f64, betagamma: f64, z2: f64) -> f64 {
    let v = betagamma / (ALPHA * z2.sqrt());
    2.0 * zp * v2f(v) / (v * v * z2.sqrt())
}

/// Im ln Γ(x + iy) for x > 0 (Stirling series after shifting x ≥ 15).
fn arg_gamma(x: f64, y: f64) -> f64 {
    let mut shift = 0.0;
    let mut xx = x;
    while xx < 15.0 {
        shift += y.atan2(xx);
        xx += 1.0;
    }
    // ln Γ(z) ≈ (z − ½) ln z − z + ½ ln 2π + 1/(12 z) − 1/(360 z³) + 1/(1260 z⁵)
    let r2 = xx * xx + y * y;
    let lnr = 0.5 * r2.ln();
    let th = y.atan2(xx);
    // Im[(z − ½) ln z] = (x − ½) θ + y ln|z|
    let mut im = (xx - 0.5) * th + y * lnr - y;
    // 1/z = conj(z)/|z|²: Im = −y/r2
    let inv_im = -y / r2;
    let inv_re = xx / r2;
    // 1/z³, 1/z⁵
    let (mut pr, mut pi) = (inv_re, inv_im);
    im += pi / 12.0;
    let (i2r, i2i) = (inv_re * inv_re - inv_im * inv_im, 2.0 * inv_re * inv_im);
    let t = pr * i2r - pi * i2i;
    pi = pr * i2i + pi * i2r;
    pr = t;
    im -= pi / 360.0;
    let t = pr * i2r - pi * i2i;
    pi = pr * i2i + pi * i2r;
    let _ = t;
    im += pi / 1260.0;
    im - shift
}

/// Dirac Coulomb phase shift δ_κ for κ = ±1, ±2, ... (Lindhard & Sørensen 1996, eq. 5):
/// e^{2iδ} = (κ − iη/γ)/(s − iη) · Γ(s+1−iη)/Γ(s+1+iη) · e^{iπ(l−s)}, s = √(κ² − (αz)²),
/// l = κ (κ>0) or −κ−1 (κ<0).
fn phase_shift(kappa: i64, az: f64, eta: f64, gamma: f64) -> f64 {
    let k = kappa as f64;
    let s = (k * k - az * az).sqrt();
    let l = if kappa > 0 { k } else { -k - 1.0 };
    let xi = 0.5 * ((-eta / gamma).atan2(k) - (-eta).atan2(s));
    xi - arg_gamma(s + 1.0, eta) + 0.5 * std::f64::consts::PI * (l - s)
}

/// Lindhard–Sørensen correction ΔL_LS to the stopping number for bare charge `z` at
/// Lorentz factor `gamma` (point nucleus), eq. (8) of Lindhard & Sørensen (1996):
/// ΔL = Σ_k { k/η² [ (k−1)/(2k−1) sin²(δ_k − δ_{k−1}) + (k+1)/(2k+1) sin²(δ_{−k} − δ_{−k−1})
///      + 1/(4k²−1) sin²(δ_k − δ_{−k}) ] − 1/k } + β²/2.
pub fn lindhard_sorensen(z: f64, gamma: f64) -> f64 {
    let beta = (1.0 - 1.0 / (gamma * gamma)).sqrt();
    let eta = z * ALPHA / beta;
    let az = z * ALPHA;
    let mut sum = 0.0;
    let mut d_pos_prev = 0.0; // δ_{k−1}
    let mut d_neg = phase_shift(-1, az, eta, gamma); // δ_{−k}
    let kmax = 4000;
    let mut k = 1i64;
    let mut tail_terms = 0.0;
    while k <= kmax {
        let kf = k as f64;
        let d_pos = phase_shift(k, az, eta, gamma);
        let d_neg_next = phase_shift(-k - 1, az, eta, gamma);
        let s1 = if k > 1 { (kf - 1.0) / (2.0 * kf - 1.0) * (d_pos - d_pos_prev).sin().powi(2) } else { 0.0 };
        let s2 = (kf + 1.0) / (2.0 * kf + 1.0) * (d_neg - d_neg_next).sin().powi(2);
        let s3 = 1.0 / (4.0 * kf * kf - 1.0) * (d_pos - d_neg).sin().powi(2);
        let term = kf / (eta * eta) * (s1 + s2 + s3) - 1.0 / kf;
        sum += term;
        tail_terms = term;
        d_pos_prev = d_pos;
        d_neg = d_neg_next;
        if k > 50 && term.abs() < 1e-10 {
            break;
        }
        k += 1;
    }
    // remaining tail ~ c/k²: Σ_{j>k} ≈ term·k (integral of c/j² from k)
    sum += tail_terms * k as f64;
    sum + 0.5 * beta * beta
}

/// Terms of the stopping number at one energy (for reports and tests).
#[derive(Clone, Copy, Debug)]
pub struct StoppingTerms {
    pub z_eff: f64,
    pub l0: f64,
    pub barkas: f64,
    pub delta: f64,
    pub shell: f64,
    pub ls: f64,
    /// Whole-ion dE/d(ρx) (MeV cm²/g).
    pub dedx: f64,
}

/// Whole-ion electronic stopping dE/d(ρx) (MeV cm²/g) of a nucleus of charge `z` at
/// `t_mev_u` (MeV/u) in `medium`, with a precomputed ΔL_LS (`ls`, from
/// [`lindhard_sorensen`] at this energy).
pub fn bethe_terms(z: f64, t_mev_u: f64, medium: &Medium, ls: f64) -> StoppingTerms {
    let gamma = 1.0 + t_mev_u / AMU_MEV;
    let beta2 = 1.0 - 1.0 / (gamma * gamma);
    let beta = beta2.sqrt();
    let bg2 = beta2 * gamma * gamma;
    let zeff = z_effective(z, beta);
    let l0 = (2.0 * ELECTRON_MASS_MEV * 1e6 * bg2 / medium.i_ev).ln();
    let mut shell = 0.0;
    let mut bark = 0.0;
    for &(f, z2, i) in &medium.elements {
        shell += f * shell_correction(i, bg2.sqrt()) / z2;
        bark += f * barkas(zeff, bg2.sqrt(), z2);
    }
    let delta = medium.delta(bg2.sqrt());
    let l = (l0 - beta2 - shell) * (1.0 + bark) - 0.5 * delta + ls;
    let dedx = K_BETHE * zeff * zeff * medium.z_over_a / beta2 * l;
    StoppingTerms { z_eff: zeff, l0, barkas: bark, delta, shell, ls, dedx }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn arg_gamma_matches_known_values() {
        // arg Γ(1 + i) = −0.3016403204675331 (Im lnΓ(1+i), e.g. mpmath.loggamma)
        assert!((arg_gamma(1.0, 1.0) + 0.301_640_320_467_533).abs() < 1e-10);
        // arg Γ(0.5 + 2i) = Im lnΓ = 0.1161887...: check via recurrence consistency
        let a = arg_gamma(0.5, 2.0);
        let b = arg_gamma(1.5, 2.0) - 2.0f64.atan2(0.5);
        assert!((a - b).abs() < 1e-12);
    }
    #[test]
    fn thomas_fermi_levels_are_close_to_measured_edges() {
        // Cu K edge 8979 eV, W K edge 69525 eV, W 4d ≈ 250 eV (X-ray data booklet)
        let cu = atomic_levels(29);
        assert!((cu[0].0 / 8979.0 - 1.0).abs() < 0.1, "{}", cu[0].0);
        let w = atomic_levels(74);
        assert!((w[0].0 / 69525.0 - 1.0).abs() < 0.15, "{}", w[0].0);
        let w4d = w.iter().find(|x| x.2 == 4 && x.3 == 2).unwrap().0;
        assert!((w4d / 250.0 - 1.0).abs() < 0.2, "{w4d}");
        assert_eq!(w.iter().map(|x| x.1).sum::<f64>(), 74.0);
    }
    #[test]
    fn ls_for_uranium_matches_lindhard_sorensen_values() {
        // CATIMA 1.7 (pycatima.lindhard) for U: −1.0321 at 50 MeV/u, −0.5132 at 100 MeV/u
        // (finite nuclear size negligible there); ours is the point-nucleus LS.
        let g = |e: f64| 1.0 + e / AMU_MEV;
        assert!((lindhard_sorensen(92.0, g(50.0)) + 1.0321).abs() < 2e-3);
        assert!((lindhard_sorensen(92.0, g(100.0)) + 0.5132).abs() < 2e-3);
        // at 1 GeV/u the point nucleus gives 1.122; CATIMA with finite size 1.109
        assert!((lindhard_sorensen(92.0, g(1000.0)) - 1.122).abs() < 2e-3);
    }
    #[test]
    fn ls_tends_to_bloch_plus_mott_for_slow_light_ions() {
        // nonrelativistic limit with small αz: ΔL_LS → Bloch ψ(1) − Re ψ(1 + iη) = −η² Σ 1/(n(n²+η²))
        let z = 2.0;
        let gamma = 1.0 + 5.0 / AMU_MEV;
        let beta = (1.0 - 1.0 / (gamma * gamma)).sqrt();
        let eta = z * ALPHA / beta;
        let bloch: f64 = -(1..200000u64).map(|n| { let n = n as f64; eta * eta / (n * (n * n + eta * eta)) }).sum::<f64>();
        // plus the leading Mott term π α z β / 2 (Ahlen, Rev. Mod. Phys. 52 (1980) 121)
        let mott = 0.5 * std::f64::consts::PI * ALPHA * z * beta;
        let ls = lindhard_sorensen(z, gamma);
        assert!((ls - (bloch + mott)).abs() < 0.03 * bloch.abs(), "ls {ls} bloch {bloch} mott {mott}");
    }
}
