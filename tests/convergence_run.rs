//! `fpic run --convergence`: three resolutions, Richardson error estimates that fall with
//! resolution, the plot of error against run time, and criteria whose margin lies inside
//! their error estimate reported as "inconclusive: refine", never as passed.

use std::process::Command;

#[test]
fn convergence_run_estimates_errors() {
    let d = std::env::temp_dir().join(format!("fpic-conv-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let out = Command::new(env!("CARGO_BIN_EXE_fpic"))
        .args(["run", "--quiet", "--convergence", "--levels", "1.0 mm,0.7 mm,0.5 mm", "--target-error", "2%", "--out", d.to_str().unwrap()])
        .args(["--set", "physics.hydro=false", "--set", "numerics.rays=40000", "--set", "target.criteria.max_temperature=\"2500 K\""])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("convergence.json")).unwrap()).unwrap();
    let q = r["quantities"].as_array().unwrap();
    let t = q.iter().find(|x| x["name"] == "peak.temperature_K").expect("peak temperature studied");
    let est: Vec<f64> = t["error_estimates"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(est.len(), 3);
    assert!(est[0] > est[1] && est[1] > est[2], "error estimates of the peak temperature fall with resolution: {est:?}");
    // the worst margin (here the 2500 K cap) too, in units of its limit
    let m = q.iter().find(|x| x["name"] == "margin.worst").expect("worst margin studied");
    let em: Vec<f64> = m["error_estimates"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(em[0] > em[1] && em[1] > em[2], "error estimates of the worst margin fall with resolution: {em:?}");
    assert_eq!(m["relative_error_estimates"][2].as_f64(), Some(em[2]), "a margin's error is absolute");
    assert!(d.join("convergence.png").exists() && d.join("convergence.pdf").exists());
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("verdict.json")).unwrap()).unwrap();
    for c in v["criteria"].as_array().unwrap() {
        let (m, me) = (c["margin"].as_f64().unwrap(), c["margin_error"].as_f64());
        if let Some(me) = me {
            if m.abs() < me {
                assert_eq!(c["status"], "inconclusive: refine", "{c}");
                assert_eq!(c["passed"], false);
            }
        }
    }
    assert!(v["criteria"].as_array().unwrap().iter().any(|c| c["error_estimate"].is_number()), "criteria carry error estimates");
}

/// Full physics (deposition, hydro, brittle fracture) on the thin-slab convergence scene at
/// 0.566, 0.4 and 0.283 mm (the dynamic phase cut at 2 µs: the tension peak lies at
/// ~1.1 µs at every level). Every criterion's margin is studied on its own and the worst
/// margin is the brittle tension's. With the Christensen-limited expansion viscosity
/// (2026-12-15) that margin converges, −2.71, −3.88, −4.64 with order 1.75 (the tension
/// peaks where release fronts cross): the study must call it asymptotic and
/// use Roache's 1.25 (before, with the unlimited viscosity, order ~4.9, not asymptotic,
/// 3.0). The failure is conclusive, and the peak temperature converges with an order
/// near 2.
#[test]
fn full_physics_convergence_on_the_thin_slab() {
    let d = std::env::temp_dir().join(format!("fpic-conv-thin-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/targets/convergence-thin-graphite.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_fpic"))
        .args(["run", scene, "--quiet", "--convergence", "--levels", "0.566 mm,0.4 mm,0.283 mm", "--out", d.to_str().unwrap()])
        .args(["--set", "numerics.end_time=\"2 us\""])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("convergence.json")).unwrap()).unwrap();
    let q = r["quantities"].as_array().unwrap();
    let get = |name: &str| q.iter().find(|x| x["name"] == name).unwrap_or_else(|| panic!("{name} studied"));
    let series = |name: &str, key: &str| -> Vec<f64> { get(name)[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
    for c in ["slab.brittle-tension", "slab.brittle-compression", "slab.melting"] {
        get(&format!("margin.{c}"));
    }
    let m = get("margin.worst");
    assert!(m["note"].as_str().unwrap().contains("slab.brittle-tension"), "{}", m["note"]);
    assert_eq!(series("margin.worst", "values"), series("margin.slab.brittle-tension", "values"));
    assert_eq!(m["asymptotic"], true, "{}", m["note"]);
    assert_eq!(m["safety_factor"].as_f64(), Some(1.25));
    let t = get("peak.temperature_K");
    let p = t["observed_order"].as_f64().unwrap();
    assert!(t["asymptotic"] == true && (1.5..=2.5).contains(&p), "peak temperature order {p}: {}", t["note"]);
    let et = series("peak.temperature_K", "error_estimates");
    assert!(et[0] > et[1] && et[1] > et[2], "error estimates of the peak temperature fall with resolution: {et:?}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("verdict.json")).unwrap()).unwrap();
    assert_eq!((&v["verdict"], &v["conclusive"]), (&"failure".into(), &true.into()));
    let bt = v["criteria"].as_array().unwrap().iter().find(|c| c["name"] == "slab.brittle-tension").unwrap();
    let (mg, me) = (bt["margin"].as_f64().unwrap(), bt["margin_error"].as_f64().unwrap());
    assert!(me < mg.abs(), "tension far beyond its strength, outside its error: margin {mg} ± {me}");
    assert!(d.join("convergence.png").exists());
    let _ = std::fs::remove_dir_all(&d);
}
