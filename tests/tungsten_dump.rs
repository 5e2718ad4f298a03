//! The tungsten dump (`targets/tungsten-dump.toml`, a block whose faces lie on cell faces)
//! under the SIS100 1e9 beam: the free surfaces stay quiet. Before free-surface slivers
//! were absorbed (`particles::split_merge::absorb_slivers`), slivers at the far-face edges
//! ran away to 1e7 K within 1 µs. Reference: the same scene deposition-only, whose peak
//! temperature is Cp(T) applied to the deposited energy; the dynamics may add only the
//! small compression heating of a few GPa (< 5 % of the rise here).

use std::path::{Path, PathBuf};
use std::process::Command;

fn run(out: &Path, extra: &[&str]) -> serde_json::Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut args = vec!["run", "--quiet", "--target", "targets/tungsten-dump.toml", "--beam", "beams/sis100-u238-1e9.toml", "--out", out.to_str().unwrap(), "--set", "target.domain.cell=\"1 mm\""];
    args.extend_from_slice(extra);
    let o = Command::new(env!("CARGO_BIN_EXE_fpic")).args(&args).current_dir(root).output().expect("run fpic");
    assert!(o.status.success(), "fpic {args:?}: {}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("verdict.json")).unwrap()).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fpic-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn tungsten_dump_free_surfaces_stay_quiet() {
    let dep = run(&tmp("w-dep"), &["--set", "physics.hydro=false", "--set", "physics.strength=false", "--set", "physics.damage=false"]);
    let full = run(&tmp("w-full"), &[]);
    let t0 = 300.0;
    let (td, tf) = (dep["peaks"]["temperature_K"].as_f64().unwrap(), full["peaks"]["temperature_K"].as_f64().unwrap());
    let (ed, ef) = (dep["peaks"]["specific_energy_J_per_kg"].as_f64().unwrap(), full["peaks"]["specific_energy_J_per_kg"].as_f64().unwrap());
    eprintln!("peak T: deposition-only {td:.1} K, full {tf:.1} K; peak specific energy {ed:.4e} / {ef:.4e} J/kg");
    assert!(td > 600.0, "deposition-only peak {td} K");
    assert!((tf - td).abs() < 0.05 * (td - t0), "full-physics peak {tf} K vs deposition-only {td} K");
    // the deposited field is the same matter seen by the beam (surface slivers excluded)
    assert!((ef - ed).abs() < 0.02 * ed, "peak specific energy {ef} vs {ed}");
    let bal = full["energy"]["balance_error_relative"].as_f64().unwrap();
    assert!(bal < 1e-10, "energy balance {bal}");
    // pressure: the Grüneisen heating pressure Γ0 ρ0 e of the hottest cell (Γ0 1.67, ρ0
    // 19300 kg/m³, fpic materials tungsten) is the scale; the blow-up reached 1e13 Pa
    let p = full["peaks"]["pressure_Pa"].as_f64().unwrap();
    let p0 = 1.67 * 19300.0 * ed;
    eprintln!("peak pressure {p:.3e} Pa, Γ0 ρ0 e {p0:.3e} Pa");
    assert!(p < 1.5 * p0, "peak pressure {p} vs Γ0 ρ0 e = {p0}");
    let melt = full["criteria"].as_array().unwrap().iter().find(|c| c["kind"] == "melting").expect("melting criterion");
    assert_eq!(melt["passed"], true, "{melt}");
}
