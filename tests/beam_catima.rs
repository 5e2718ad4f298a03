//! U-238 stopping, range and exit energy against CATIMA 1.7 (../shared/reference):
//! within 1% at 100–2000 MeV/u in graphite, lithium and tungsten (issue 3).
use fpic::beam::ions::Ion;
use fpic::beam::stopping::StoppingTable;
use fpic::material::{library, Material};

const REF: &str = "/work/shared/reference";

fn read(name: &str) -> Vec<Vec<String>> {
    let p = std::env::var("FPIC_REFERENCE").unwrap_or(REF.into());
    let text = std::fs::read_to_string(format!("{p}/{name}"))
        .or_else(|_| std::fs::read_to_string(format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))))
        .expect("reference CSV");
    text.lines().skip(1).filter(|l| !l.trim().is_empty()).map(|l| l.split(',').map(|s| s.trim().to_string()).collect()).collect()
}

/// The material as CATIMA defines it: the densities of METHOD.md §6 and CATIMA's mean
/// excitation energies (ICRU 90 graphite, 81 eV; lithium 40 eV and tungsten 727 eV are the
/// library's values too). fpic's library graphite carries 78 eV (ICRU 37), which alone
/// moves dE/dx by +0.4%.
fn material(name: &str, rho_gcm3: f64) -> Material {
    let mut m = library::builtin(name).unwrap();
    m.density = rho_gcm3 * 1e3;
    if name == "graphite" {
        m.mean_excitation_ev = Some(81.0);
    }
    m
}

fn table(mat: &str) -> StoppingTable {
    static CACHE: std::sync::Mutex<Vec<(String, StoppingTable)>> = std::sync::Mutex::new(Vec::new());
    let mut c = CACHE.lock().unwrap();
    if let Some((_, t)) = c.iter().find(|(m, _)| m == mat) {
        return t.clone();
    }
    let rho = match mat { "graphite" => 1.83, "lithium" => 0.534, "tungsten" => 19.25, _ => panic!("{mat}") };
    let t = StoppingTable::bethe(&Ion::parse("U-238").unwrap(), &material(mat, rho)).unwrap();
    c.push((mat.to_string(), t.clone()));
    t
}

fn dedx_and_range(only: &str) {
    let mut worst = std::collections::BTreeMap::new();
    let mut fails = Vec::new();
    for row in read("catima_u238_stopping.csv") {
        let (mat, e): (&str, f64) = (&row[2], row[3].parse().unwrap());
        if mat != only {
            continue;
        }
        let (s_ref, r_ref): (f64, f64) = (row[4].parse().unwrap(), row[5].parse().unwrap());
        let t = table(mat);
        let ds = t.dedx(e) / s_ref - 1.0;
        let dr = t.range(e) / r_ref - 1.0;
        println!("{mat:9} {e:6} dedx {:9.1} ref {s_ref:9.1} ({:+.3}%)  range {:8.4} ref {r_ref:8.4} ({:+.3}%)", t.dedx(e), 100.0 * ds, t.range(e), 100.0 * dr);
        if (100.0..=2000.0).contains(&e) {
            let w = worst.entry(mat.to_string()).or_insert((0.0f64, 0.0f64));
            w.0 = w.0.max(ds.abs());
            w.1 = w.1.max(dr.abs());
            if ds.abs() > 0.01 || dr.abs() > 0.01 {
                fails.push(format!("{mat} {e} MeV/u: dedx {:+.3}%, range {:+.3}%", 100.0 * ds, 100.0 * dr));
            }
        }
    }
    println!("max |dev| 100-2000 MeV/u (dedx, range): {worst:?}");
    assert!(fails.is_empty(), "{fails:#?}");
}

#[test]
fn u238_graphite_dedx_and_range_within_1_percent_of_catima() {
    dedx_and_range("graphite");
}

#[test]
fn u238_lithium_dedx_and_range_within_1_percent_of_catima() {
    dedx_and_range("lithium");
}

/// The range at 100 MeV/u integrates the stopping below it: in tungsten it holds only with
/// the ATIMA form of the Barkas term, the ZBL effective charge below 30 MeV/u and the
/// heavy-ion scaling carried down to 1 MeV/u (before: −2.7% at 100 MeV/u).
#[test]
fn u238_tungsten_dedx_and_range_within_1_percent_of_catima() {
    dedx_and_range("tungsten");
}

#[test]
fn u238_exit_energy_within_1_percent_of_catima() {
    let mut fails = Vec::new();
    for row in read("catima_u238_energy_out.csv") {
        let mat = row[1].as_str();
        let (e, x, eo): (f64, f64, f64) = (row[2].parse().unwrap(), row[3].parse().unwrap(), row[4].parse().unwrap());
        let out = table(mat).energy_out(e, x);
        let d = out / eo - 1.0;
        println!("{mat:9} {e:6} {x:4} g/cm2: {out:9.3} ref {eo:9.3} ({:+.3}%)", 100.0 * d);
        if d.abs() > 0.01 {
            fails.push(format!("{mat} {e} MeV/u {x} g/cm2: {out:.3} vs {eo} ({:+.3}%)", 100.0 * d));
        }
    }
    assert!(fails.is_empty(), "{fails:#?}");
}
