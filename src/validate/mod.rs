//! Validation: each case lives in `validation/<case>/` (scene, reference, README with
//! metric, tolerance and minimum order) and has a function here that runs it at a
//! resolution level (0 = coarsest) and returns its metrics; `fpic validate` runs them
//! through the harness (observed orders, validation.csv, error against run time).

pub mod beam;
pub mod harness;
pub mod hydro;
pub mod solid;
pub mod thermal;

use harness::Case;

/// Every validation case; `fast` marks the CI subset (seconds at the coarse levels).
pub fn cases() -> Vec<Case> {
    fn c(name: &'static str, fast: bool, min_order: Option<f64>, run: fn(usize) -> Result<Vec<harness::Metric>, String>) -> Case {
        Case { name, fast, min_order, run }
    }
    vec![
        c("beam-thin-slab", true, None, beam::thin_slab),
        c("beam-bragg-depth", true, None, beam::bragg_depth),
        c("beam-focused-waist", true, None, beam::focused_waist),
        c("beam-convergence", false, Some(1.0), beam::convergence),
        // Sod runs n×2×2 cells: the harness's order in h = cells^(−1/3) is 3× the order in
        // Δx, so 2.4 is the README's 0.8 in Δx (0.8 here had asked for 0.27)
        c("hydro-sod-x", true, Some(2.4), |l| hydro::sod(0, l)),
        c("hydro-sod-y", false, Some(2.4), |l| hydro::sod(1, l)),
        c("hydro-sod-z", false, Some(2.4), |l| hydro::sod(2, l)),
        c("hydro-sedov", false, None, hydro::sedov),
        c("hydro-noh", false, None, hydro::noh),
        c("hydro-noh-spherical", false, None, hydro::noh_spherical),
        c("hydro-noh-spherical-limited", false, None, hydro::noh_spherical_limited),
        c("hydro-noh-spherical-directional", false, None, hydro::noh_spherical_directional),
        c("hydro-sphere", false, None, hydro::translating_sphere),
        c("hydro-stiff-contact", false, None, hydro::stiff_contact),
        c("hydro-extremes", false, None, hydro::extremes),
        c("hydro-elastic-wave", false, None, hydro::elastic_wave),
        // solid cases (issue 6): the 1D ones run n×2×2 cells, so the harness's
        // h = cells^(−1/3) makes its order 3× the order in Δx (the cylinder, n×n×1: 1.5×);
        // the minimums below are the READMEs' orders in Δx times that factor
        c("solid-elastic-wave", true, Some(1.5), solid::elastic_wave_tungsten),
        c("solid-piston", false, Some(1.5), solid::piston),
        c("solid-heated-slab", false, Some(1.5), solid::heated_slab_case),
        c("solid-heated-slab-spall", false, None, solid::heated_slab_spall),
        c("solid-heated-cylinder", false, Some(1.5), solid::heated_cylinder),
        c("solid-flyer-plate", false, Some(1.5), solid::flyer_plate),
        c("thermal-gaussian-2d", true, Some(1.8), thermal::gaussian_2d),
        c("thermal-gaussian-3d", false, Some(1.8), thermal::gaussian_3d),
        c("thermal-slab-fixed", true, None, thermal::slab_fixed),
        c("thermal-radiative-sphere", true, None, thermal::radiative_sphere),
        c("thermal-pulse-train", false, None, thermal::pulse_train),
    ]
}
