//! Rays from beam optics: moments, exact weights, determinism, waist propagation, TFS.
use fpic::beam::optics::{self, default_rays, inv_norm};
use fpic::beam::tfs;
use fpic::beam::{BeamSpec, BunchProfile, BunchSpec, PlaneSpec};
#[allow(unused_imports)]
use fpic::beam::trace as _t;
use fpic::grid::Grid;

fn beam() -> BeamSpec {
    let mut b = fpic::bench::deposition::bench_beam(1e-3);
    b.x = PlaneSpec::Waist { sigma: 1e-3, divergence: 2e-3, waist: 0.5 };
    b.y = PlaneSpec::Twiss { alpha: 0.5, beta: 10.0, emittance: 1e-6 };
    b
}

#[test]
fn inverse_normal_is_accurate() {
    assert!(inv_norm(0.5).abs() < 1e-12);
    assert!((inv_norm(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
    assert!((inv_norm(1e-6) + 4.753_424_308_822_899).abs() < 1e-7);
}

#[test]
fn rays_have_the_requested_moments_and_exact_weights() {
    let b = beam();
    let n = 100_000;
    let r = optics::rays(&b, n, [0.0; 3]).unwrap();
    let w: f64 = r.iter().map(|x| x.weight).sum();
    assert_eq!(w, b.ions_per_bunch);
    assert_eq!(r, optics::rays(&b, n, [0.0; 3]).unwrap(), "deterministic");
    let m = |f: &dyn Fn(&optics::Ray) -> f64| r.iter().map(|x| f(x)).sum::<f64>() / n as f64;
    // x plane: at the origin σ² = σw² + θ² zw², ⟨x x'⟩ = −θ² zw
    let sx2 = 1e-6 + 4e-6 * 0.25;
    assert!((m(&|x| x.start[0] * x.start[0]) / sx2 - 1.0).abs() < 0.01);
    assert!((m(&|x| x.start[0] * x.dir[0] / x.dir[2]) / (-4e-6 * 0.5) - 1.0).abs() < 0.01);
    // y plane Twiss: ⟨y²⟩ = εβ, ⟨y y'⟩ = −εα, ⟨y'²⟩ = εγ
    assert!((m(&|x| x.start[1] * x.start[1]) / 1e-5 - 1.0).abs() < 0.01);
    assert!((m(&|x| x.start[1] * x.dir[1] / x.dir[2]) / (-0.5e-6) - 1.0).abs() < 0.01);
    let g = (1.0 + 0.25) / 10.0 * 1e-6;
    assert!((m(&|x| (x.dir[1] / x.dir[2]).powi(2)) / g - 1.0).abs() < 0.01);
    // spot at the waist: σ(zw) = σw
    let s_w = m(&|x| { let t = 0.5 / x.dir[2]; (x.start[0] + t * x.dir[0]).powi(2) });
    assert!((s_w / 1e-6 - 1.0).abs() < 0.01);
}

#[test]
fn arbitrary_direction_and_offset() {
    let mut b = beam();
    b.direction = [1.0, 1.0, 0.0];
    let r = optics::rays(&b, 1000, [1e-3, 0.0, 0.0]).unwrap();
    let mean_dir: Vec<f64> = (0..3).map(|a| r.iter().map(|x| x.dir[a]).sum::<f64>() / 1000.0).collect();
    assert!((mean_dir[0] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-4 && mean_dir[2].abs() < 1e-4);
    let mx: f64 = r.iter().map(|x| x.start[0]).sum::<f64>() / 1000.0;
    assert!((mx - 1e-3).abs() < 2e-4);
    b.direction = [0.0; 3];
    assert!(optics::rays(&b, 10, [0.0; 3]).is_err());
}

#[test]
fn default_ray_count_formula() {
    let g = Grid::new([0.0; 3], [0.25e-3; 3], [10; 3]);
    let (n, noise) = default_rays(&g, 1e-3);
    assert!(noise <= 0.01 + 1e-12, "{noise}");
    let p = (0.25f64 * 0.25) / (2.0 * std::f64::consts::PI);
    assert_eq!(n, ((1.0 - p) / (p * 1e-4)).ceil() as usize);
    // beyond the 4e6 cap the estimate says so honestly (> 1%)
    let g = Grid::new([0.0; 3], [0.0625e-3; 3], [10; 3]);
    let (n, noise) = default_rays(&g, 1e-3);
    assert_eq!(n, 4_000_000);
    assert!(noise > 0.01);
}

#[test]
fn bunch_fractions_sum_to_one() {
    for prof in [BunchProfile::Gaussian, BunchProfile::Flat, BunchProfile::Parabolic] {
        let b = BunchSpec { profile: prof, duration: 50e-9 };
        let dt = 3.7e-9;
        let s: f64 = (0..100).map(|i| b.fraction(i as f64 * dt, (i + 1) as f64 * dt)).sum();
        assert!((s - 1.0).abs() < 1e-12, "{prof:?} {s}");
        // symmetric profiles deliver half by the middle
        let mid = b.length() / 2.0;
        assert!((b.cumulative(mid) - 0.5).abs() < 1e-6, "{prof:?}");
    }
    let p = BunchSpec { profile: BunchProfile::Parabolic, duration: 1.0 };
    // ∫_0^0.25 of (3/2)(1 − (2t − 1)²) dt = 0.15625
    assert!((p.cumulative(0.25) - 0.15625).abs() < 1e-12);
}

#[test]
fn beam_spec_serde_roundtrip() {
    let b = beam();
    let s = serde_json::to_string(&b).unwrap();
    let c: BeamSpec = serde_json::from_str(&s).unwrap();
    assert_eq!(b, c);
    assert!((b.energy_mev_u() - 1000.0).abs() < 1e-9);
}

#[test]
fn tfs_reader_gets_the_target_element() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/beam_target.tfs");
    let t = tfs::read_twiss(&p, "TARGET").unwrap();
    assert_eq!((t.betx, t.alfx, t.bety, t.alfy), (2.5, 0.5, 4.0, -0.25));
    assert_eq!((t.x, t.px, t.y, t.py), (2.0e-4, -1.0e-5, -3.0e-4, 2.0e-5));
    assert_eq!((t.ex, t.ey), (Some(1e-6), Some(5e-7)));
    assert!(tfs::read_twiss(&p, "NOPE").unwrap_err().contains("not found"));
}

#[test]
fn stopping_report_text_and_json() {
    let g = fpic::material::library::graphite();
    let j = fpic::beam::stopping_report("U-238", 1000.0, &g, Some(92), true, false).unwrap();
    let v: serde_json::Value = serde_json::from_str(&j).unwrap();
    for k in ["ion", "material", "energy_MeV_per_u", "dedx_MeV_cm2_per_g", "range_g_per_cm2"] { assert!(v.get(k).is_some(), "{k}"); }
    assert!((v["dedx_MeV_cm2_per_g"].as_f64().unwrap() / 18045.7 - 1.0).abs() < 0.01);
    let t = fpic::beam::stopping_report("U-238", 1000.0, &g, None, false, true).unwrap();
    assert!(t.lines().count() > 10);
    assert!(fpic::beam::stopping_report("Qq-1", 1000.0, &g, None, false, false).is_err());
    assert!(fpic::beam::stopping_report("U-238", -1.0, &g, None, false, false).is_err());
    assert!(fpic::beam::stopping_report("U-238", 1.0, &g, Some(93), false, false).is_err());
}

#[test]
fn srim_table_is_read_in_mev_per_u() {
    use fpic::beam::{ions::Ion, stopping};
    let text = std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/beam_srim_u_in_c.txt")).unwrap();
    let (e, s) = stopping::parse_srim(&text, &Ion::parse("U-238").unwrap()).unwrap();
    assert_eq!(e.len(), 4);
    assert!((e[3] - 1000.0).abs() < 0.01, "{}", e[3]);
    assert!((s[3] - 18001.6).abs() < 1e-6, "{}", s[3]);
    let t = stopping::StoppingTable::from_points(&Ion::parse("U-238").unwrap(), "g", &e, &s).unwrap();
    assert!((t.dedx(1000.0) / 18001.6 - 1.0).abs() < 1e-9);
    assert!(stopping::parse_srim("nothing here", &Ion::parse("p").unwrap()).is_err());
}

#[test]
fn tfs_to_plane_specs() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/beam_target.tfs");
    let t = tfs::read_twiss(&p, "target").unwrap();
    let (x, y) = t.planes(None, Some(2e-6)).unwrap();
    assert_eq!(x, PlaneSpec::Twiss { alpha: 0.5, beta: 2.5, emittance: 1e-6 });
    assert_eq!(y, PlaneSpec::Twiss { alpha: -0.25, beta: 4.0, emittance: 2e-6 });
    assert_eq!(t.centroid(), ([2.0e-4, -3.0e-4], [-1.0e-5, 2.0e-5]));
}

#[test]
fn momentum_spread_gives_the_requested_rms_dp_over_p() {
    // δ = Δp/p rms 1e-3 at 1 GeV/u: each ray's p from its kinetic energy, p/(m c) = √(γ² − 1)
    let mut b = beam();
    b.momentum_spread = 1e-3;
    let n = 20_000;
    let r = optics::rays(&b, n, [0.0; 3]).unwrap();
    let ion = fpic::beam::ions::Ion::parse("U-238").unwrap();
    let m_j = ion.mass_u * fpic::beam::ions::AMU_MEV * fpic::beam::ions::J_PER_MEV;
    let p = |e_j: f64| { let g = 1.0 + e_j / m_j; (g * g - 1.0).sqrt() };
    let p0 = p(ion.kinetic_j(1000.0));
    let d: Vec<f64> = r.iter().map(|x| p(x.energy_j) / p0 - 1.0).collect();
    let mean = d.iter().sum::<f64>() / n as f64;
    let rms = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    assert!(mean.abs() < 2e-5, "{mean}");
    assert!((rms / 1e-3 - 1.0).abs() < 0.01, "{rms}");
}
