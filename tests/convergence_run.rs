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
