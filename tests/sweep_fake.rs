//! `fpic sweep` machinery with a fake case runner: the "peak load" s = N / (σ/1 mm)² is
//! elastic below 1e10, plastic below 1e11, failure above — so the critical intensities
//! are known exactly: N_elastic = 1e10 σ², N_not-failure = 1e11 σ² (σ in mm).

use fpic::sweep::{merge, run_sweep, value_as_f64, BisectTarget, SweepSpec};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

const SWEEP: &str = r#"
name = "fake"
base = "scene.toml"
[[axis]]
path = "beam.ions_per_bunch"
range = { from = 1e9, to = 1e12, steps = 7, log = true }
[[axis]]
path = "beam.x.sigma"
values = ["0.5 mm", "1 mm", "2 mm", "3 mm"]
[map]
x = "beam.ions_per_bunch"
y = "beam.x.sigma"
[bisect]
path = "beam.ions_per_bunch"
low = 1e8
high = 1e13
rel_tol = 0.05
"#;

fn get(o: &[(String, toml::Value)], p: &str) -> f64 {
    o.iter().find(|(q, _)| q == p).and_then(|(_, v)| value_as_f64(v)).expect("override present")
}

fn load(o: &[(String, toml::Value)]) -> f64 {
    let n = get(o, "beam.ions_per_bunch");
    let s = get(o, "beam.x.sigma") / 1e-3;
    n / (s * s)
}

fn fake_verdict(o: &[(String, toml::Value)]) -> serde_json::Value {
    let s = load(o);
    let level = if s < 1e10 {
        "elastic"
    } else if s < 1e11 {
        "plastic"
    } else {
        "failure"
    };
    json!({
        "scene": "fake",
        "verdict": level,
        "criteria": [
            {"name": "slab.yield", "value": s, "limit": 1e10, "margin": 1.0 - s / 1e10, "status": "x"},
            {"name": "slab.brittle-tension", "value": s, "limit": 1e11, "margin": 1.0 - s / 1e11, "status": "x"}
        ]
    })
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fpic-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn spec() -> SweepSpec {
    SweepSpec::from_toml_str(SWEEP, Path::new("/designs"), "x").unwrap()
}

#[test]
fn spec_parses_and_expands() {
    let s = spec();
    assert_eq!(s.name, "fake");
    assert_eq!(s.base, fpic::sweep::Base::Path(PathBuf::from("/designs/scene.toml")));
    assert!(s.axes[0].log);
    let v: Vec<f64> = s.axes[0].values.iter().map(|v| value_as_f64(v).unwrap()).collect();
    assert_eq!(v.len(), 7);
    assert!((v[1] / 1e9 - 10f64.sqrt()).abs() < 1e-12 && (v[6] / 1e12 - 1.0).abs() < 1e-12);
    let cases = s.cases();
    assert_eq!(cases.len(), 28);
    // First axis slowest.
    assert_eq!(cases[1][0].1, cases[0][0].1);
    assert_ne!(cases[1][1].1, cases[0][1].1);
    assert_eq!(s.designs().len(), 4);
    let b = s.bisect.as_ref().unwrap();
    assert!(b.log);
    assert_eq!(b.targets, vec![BisectTarget::Elastic, BisectTarget::NotFailure]);
}

#[test]
fn fixed_overrides_and_tied_paths() {
    let text = r#"
base = "scene.toml"
[set]
"target.domain.cell" = "0.8 mm"
numerics.rays = 20000
[[axis]]
path = "beam.ions_per_bunch"
values = [1e9, 1e10]
[[axis]]
path = "beam.x.sigma"
also = ["beam.y.sigma"]
values = ["1 mm", "2 mm", "3 mm"]
[bisect]
path = "beam.ions_per_bunch"
low = 1e8
high = 1e13
"#;
    let s = SweepSpec::from_toml_str(text, Path::new("."), "x").unwrap();
    let cases = s.cases();
    assert_eq!(cases.len(), 6);
    let want = |c: &[(String, toml::Value)], p: &str| c.iter().find(|(q, _)| q == p).map(|(_, v)| v.to_string());
    for c in cases.iter().chain(s.designs().iter()) {
        assert_eq!(want(c, "target.domain.cell").as_deref(), Some("\"0.8 mm\""), "{c:?}");
        assert_eq!(want(c, "numerics.rays").as_deref(), Some("20000"));
        assert_eq!(want(c, "beam.x.sigma"), want(c, "beam.y.sigma"), "a round spot: {c:?}");
    }
    assert_eq!(want(&cases[4], "beam.y.sigma").as_deref(), Some("\"2 mm\""));
    assert_eq!(s.designs().len(), 3);
    for bad in [
        "base = \"s\"\n[set]\na = 1\n[[axis]]\npath = \"a\"\nvalues = [1]\n",
        "base = \"s\"\n[[axis]]\npath = \"a\"\nvalues = [1]\n[[axis]]\npath = \"b\"\nalso = [\"a\"]\nvalues = [1]\n",
    ] {
        let e = SweepSpec::from_toml_str(bad, Path::new("."), "x").unwrap_err();
        assert!(e.contains("also swept") || e.contains("given twice"), "{e}");
    }
}

#[test]
fn bad_sweep_files_are_errors_with_all_problems() {
    let e = SweepSpec::from_toml_str(
        "base = \"s.toml\"\n[[axis]]\npath = \"a\"\nvalues = [1]\nstep = 2\n",
        Path::new("."),
        "x",
    )
    .unwrap_err();
    assert!(e.contains("unknown field `step`"), "{e}");
    let e = SweepSpec::from_toml_str(
        "base = \"s.toml\"\nmode = \"list\"\n[[axis]]\npath = \"a\"\nvalues = [1, 2]\n[[axis]]\npath = \"b\"\nvalues = [1]\n[map]\nx = \"a\"\ny = \"c\"\n[bisect]\npath = \"a\"\nlow = 5\nhigh = 1\nfor = \"plastic\"\n",
        Path::new("."),
        "x",
    )
    .unwrap_err();
    for want in ["equal length", "`c` is not the path of an axis", "must be smaller", "\"plastic\""] {
        assert!(e.contains(want), "missing `{want}` in:\n{e}");
    }
    let e = SweepSpec::from_toml_str(
        "base = \"s.toml\"\n[[axis]]\npath = \"a\"\nrange = { from = 0, to = 1, steps = 3, log = true }\n",
        Path::new("."),
        "x",
    )
    .unwrap_err();
    assert!(e.contains("log range"), "{e}");
}

#[test]
fn csv_map_bisection_and_resume() {
    let dir = tmp("main");
    let calls = AtomicUsize::new(0);
    let run = |o: &[(String, toml::Value)], d: &Path| -> Result<serde_json::Value, String> {
        calls.fetch_add(1, Ordering::SeqCst);
        assert!(d.is_dir());
        Ok(fake_verdict(o))
    };
    let s = spec();
    let sum = run_sweep(&s, &dir, 2, None, &run).unwrap();
    let first_calls = calls.load(Ordering::SeqCst);
    assert_eq!(sum.cases.len(), 28);
    assert_eq!(sum.failed, 0);
    assert_eq!(sum.ran, first_calls);
    assert!(sum.consistency.is_empty(), "{:?}", sum.consistency);
    // Every case's verdict matches the fake; csv has a row per case.
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "case,id,beam.ions_per_bunch,beam.x.sigma,verdict,error,worst_criterion,worst_margin,slab.brittle-tension.value,slab.brittle-tension.margin,slab.yield.value,slab.yield.margin"
    );
    assert_eq!(lines.len(), 29);
    for (c, line) in sum.cases.iter().zip(&lines[1..]) {
        let want = fake_verdict(&c.overrides)["verdict"].as_str().unwrap().to_string();
        assert_eq!(c.verdict.unwrap().to_string(), want);
        let cols: Vec<&str> = line.split(',').collect();
        assert_eq!(cols[4], want);
        let m: f64 = cols[11].parse().unwrap();
        assert!((m - (1.0 - load(&c.overrides) / 1e10)).abs() < 1e-12 * m.abs().max(1.0));
        assert_eq!(cols[6], "slab.yield");
        assert!(dir.join("cases").join(&c.id).join("verdict.json").is_file());
    }
    // All three regions occur.
    for l in ["elastic", "plastic", "failure"] {
        assert!(sum.cases.iter().any(|c| c.verdict.unwrap().to_string() == l), "{l}");
    }
    // Bisection: the known threshold lies in the final bracket, whose width is ≤ rel_tol.
    assert_eq!(sum.bisections.len(), 8);
    for b in &sum.bisections {
        let sigma_mm = get(&b.design, "beam.x.sigma") / 1e-3;
        let truth = match b.target {
            BisectTarget::Elastic => 1e10,
            BisectTarget::NotFailure => 1e11,
        } * sigma_mm
            * sigma_mm;
        let (lo, hi) = b.bracket.unwrap();
        assert!(b.converged, "{}", b.note);
        assert!(lo <= truth * (1.0 + 1e-12) && truth <= hi * (1.0 + 1e-12), "{lo} {truth} {hi}");
        assert!(hi / lo - 1.0 <= 0.05);
        assert_eq!(b.critical, Some(lo));
        assert!((b.critical.unwrap() - truth).abs() / truth <= 0.05);
    }
    let bcsv = std::fs::read_to_string(dir.join("bisect.csv")).unwrap();
    assert!(bcsv.starts_with("design,beam.x.sigma,for,critical_beam.ions_per_bunch,"));
    assert_eq!(bcsv.lines().count(), 9);
    // Figures.
    assert!(std::fs::read(dir.join("map.pdf")).unwrap().starts_with(b"%PDF"));
    assert!(std::fs::metadata(dir.join("map.png")).unwrap().len() > 5000);
    assert!(sum.notes.is_empty(), "{:?}", sum.notes);

    // Resume: nothing reruns, same results.
    calls.store(0, Ordering::SeqCst);
    let again = run_sweep(&s, &dir, 2, None, &run).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), 0);
    assert_eq!(again.ran, 0);
    assert_eq!(again.reused, first_calls);
    assert_eq!(again.cases, sum.cases);
    assert_eq!(again.bisections, sum.bisections);
    assert_eq!(std::fs::read_to_string(dir.join("sweep.csv")).unwrap(), csv);

    // A truncated verdict.json (killed while writing by another tool) is rerun.
    let victim = dir.join("cases").join(&sum.cases[3].id).join("verdict.json");
    std::fs::write(&victim, "{\"scene\": \"fake\", \"verd").unwrap();
    calls.store(0, Ordering::SeqCst);
    run_sweep(&s, &dir, 1, None, &run).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn failing_cases_are_isolated() {
    let dir = tmp("fail");
    let calls = AtomicUsize::new(0);
    let broken = AtomicUsize::new(1);
    let run = |o: &[(String, toml::Value)], _d: &Path| -> Result<serde_json::Value, String> {
        calls.fetch_add(1, Ordering::SeqCst);
        let n = get(o, "beam.ions_per_bunch");
        let s = get(o, "beam.x.sigma");
        if broken.load(Ordering::SeqCst) == 1 {
            if (n - 1e10).abs() < 1.0 && (s - 1e-3).abs() < 1e-12 {
                return Err("time step collapsed, at line 3, column 7".into());
            }
            if (n - 1e11).abs() < 1.0 && (s - 2e-3).abs() < 1e-12 {
                panic!("solver bug");
            }
        }
        Ok(fake_verdict(o))
    };
    let mut s = spec();
    s.bisect = None;
    let sum = run_sweep(&s, &dir, 2, None, &run).unwrap();
    assert_eq!(sum.cases.len(), 28);
    assert_eq!(sum.failed, 2);
    assert_eq!(sum.cases.iter().filter(|c| c.verdict.is_some()).count(), 26);
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert!(csv.contains("\"time step collapsed, at line 3, column 7\""), "{csv}");
    assert!(csv.contains("panicked: solver bug"));
    let failed = sum.cases.iter().find(|c| c.error.is_some()).unwrap();
    assert!(dir.join("cases").join(&failed.id).join("error.txt").is_file());
    // Rerun after the fix: only the two failed cases run again.
    broken.store(0, Ordering::SeqCst);
    calls.store(0, Ordering::SeqCst);
    let sum = run_sweep(&s, &dir, 2, None, &run).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), 2);
    assert_eq!(sum.failed, 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shards_merge_to_the_unsharded_result() {
    let run = |o: &[(String, toml::Value)], _d: &Path| -> Result<serde_json::Value, String> { Ok(fake_verdict(o)) };
    let mut s = spec();
    s.map = None; // the figures are tested above; here only the merged records and tables.
    let full_dir = tmp("full");
    let full = run_sweep(&s, &full_dir, 2, None, &run).unwrap();
    let mut dirs = Vec::new();
    let mut n_cases = 0;
    for i in 0..3 {
        let d = tmp(&format!("shard{i}"));
        let part = run_sweep(&s, &d, 1, Some((i, 3)), &run).unwrap();
        assert!(part.cases.iter().all(|c| c.index % 3 == i));
        n_cases += part.cases.len();
        dirs.push(d);
    }
    assert_eq!(n_cases, 28);
    let out = tmp("merged");
    let merged = merge(&dirs, &out).unwrap();
    assert_eq!(merged.cases, full.cases);
    assert_eq!(merged.bisections, full.bisections);
    assert_eq!(merged.consistency, full.consistency);
    assert!(merged.notes.is_empty(), "{:?}", merged.notes);
    assert_eq!(
        std::fs::read_to_string(out.join("sweep.csv")).unwrap(),
        std::fs::read_to_string(full_dir.join("sweep.csv")).unwrap()
    );
    assert_eq!(
        std::fs::read_to_string(out.join("bisect.csv")).unwrap(),
        std::fs::read_to_string(full_dir.join("bisect.csv")).unwrap()
    );
    // A missing shard is reported.
    let partial = merge(&dirs[..2], &tmp("partial")).unwrap();
    assert!(partial.notes[0].contains("missing"), "{:?}", partial.notes);
    for d in dirs.iter().chain([&full_dir, &out]) {
        let _ = std::fs::remove_dir_all(d);
    }
    assert_eq!(fpic::sweep::parse_shard("2/4").unwrap(), (1, 4));
    assert!(fpic::sweep::parse_shard("0/4").is_err() && fpic::sweep::parse_shard("5/4").is_err());
}

#[test]
fn list_mode_with_a_categorical_axis() {
    let text = r#"
base = { name = "inline" }
mode = "list"
[[axis]]
path = "target.body.material"
values = ["graphite", "tungsten", "copper", "graphite"]
[[axis]]
path = "beam.x.sigma"
values = ["1 mm", "1 mm", "2 mm", "2 mm"]
[map]
x = "target.body.material"
y = "beam.x.sigma"
"#;
    let s = SweepSpec::from_toml_str(text, Path::new("."), "cat").unwrap();
    assert!(matches!(s.base, fpic::sweep::Base::Inline(_)));
    let cases = s.cases();
    assert_eq!(cases.len(), 4);
    assert_eq!(cases[2][0].1, toml::Value::String("copper".into()));
    let run = |o: &[(String, toml::Value)], _d: &Path| -> Result<serde_json::Value, String> {
        let m = o[0].1.as_str().unwrap_or("");
        let level = match m {
            "graphite" => "failure",
            "tungsten" => "plastic",
            _ => "elastic",
        };
        Ok(json!({"verdict": level, "criteria": []}))
    };
    let dir = tmp("list");
    let sum = run_sweep(&s, &dir, 0, None, &run).unwrap();
    assert!(sum.notes.is_empty(), "{:?}", sum.notes);
    assert_eq!(
        sum.cases.iter().map(|c| c.verdict.unwrap().to_string()).collect::<Vec<_>>(),
        ["failure", "plastic", "elastic", "failure"]
    );
    assert!(std::fs::read(dir.join("map.pdf")).unwrap().starts_with(b"%PDF"));
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "case,id,target.body.material,beam.x.sigma,verdict,error,worst_criterion,worst_margin"
    );
    assert!(csv.lines().nth(3).unwrap().contains(",copper,2 mm,elastic,"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every shipped sweep file parses and every case of it loads as a scene (run from the
/// crate root, as the README's commands are).
#[test]
fn shipped_sweeps_load() {
    let mut n = 0;
    for e in std::fs::read_dir("targets").unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if !(name.starts_with("sweep-") && name.ends_with(".toml")) {
            continue;
        }
        // a relative path, as `fpic sweep targets/…` gets it (cargo runs tests in the root)
        let rel = Path::new("targets").join(&name);
        let s = SweepSpec::from_file(&rel).unwrap_or_else(|e| panic!("{name}: {e}"));
        for o in s.cases().iter().chain(s.designs().iter()) {
            fpic::cli::sweep::load_case(&s.base, Path::new("targets"), o).unwrap_or_else(|e| panic!("{name} {o:?}: {e}"));
        }
        n += 1;
    }
    assert!(n >= 2, "sweep files found: {n}");
}
