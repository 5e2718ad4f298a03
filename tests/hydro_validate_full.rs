//! Full hydro validation set (release): `cargo test --release --test hydro_validate_full -- --ignored --nocapture`.
use fpic::validate::hydro::*;

fn show(ms: &[Metric]) {
    for m in ms {
        println!("{},{},{},{},{:.6e},{:.6e},{:.3e},{:.1e},{:.2}", m.case, m.resolution, m.cells, m.metric, m.value, m.reference, m.error, m.tolerance, m.runtime_s);
    }
}

#[test]
#[ignore]
fn full() {
    for l in 0..3 {
        for a in 0..3 {
            show(&sod(a, l).unwrap());
        }
        show(&noh(l).unwrap());
        show(&stiff_contact(l).unwrap());
        show(&elastic_wave(l).unwrap());
    }
    show(&translating_sphere(1).unwrap());
    show(&extremes(1).unwrap());
    for l in 0..3 {
        show(&sedov(l).unwrap());
    }
}

#[test]
#[ignore]
fn noh_spherical_levels() {
    for l in 0..3 {
        show(&noh_spherical(l).unwrap());
    }
}

/// The extremes at levels 0–2 (the vacuum expansion's front speed is reported there).
#[test]
#[ignore]
fn extremes_levels() {
    for l in 0..3 {
        show(&extremes(l).unwrap());
    }
}
