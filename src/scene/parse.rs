//! Reading scene, target and beam tables into the resolved [`Scene`], with every check
//! that needs no physics (units, ranges, geometry, beam hitting a body, memory).

use super::read::{parse_doc, Ctx, Diag, Source, Tab, Val};
use super::*;
use crate::material::{library, EosSpec, KanelSpec, Phase, Prop, StoppingTableSpec, StrengthSpec};
use crate::units::*;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

const SCENE_KEYS: &[&str] = &["name", "target", "beam", "physics", "numerics", "output"];
const TARGET_KEYS: &[&str] = &["name", "domain", "material", "body", "thermal", "criteria", "probe"];
const BEAM_KEYS: &[&str] =
    &["name", "ion", "charge", "energy", "ions_per_bunch", "bunch", "origin", "direction", "x", "y", "twiss", "momentum_spread", "pulses"];

pub(super) fn load(input: &SceneInput, overrides: &[String]) -> Result<Scene, Vec<Diag>> {
    // Gather sources: 0 = scene (or synthetic), then target/beam files, then --set values.
    let mut sources: Vec<Source> = vec![];
    let dir: PathBuf;
    let mut target_file: Option<String> = None;
    let mut beam_file: Option<String> = None;
    let io_err = |name: &str, e: std::io::Error| vec![Diag { file: name.to_string(), line: 1, col: 1, msg: format!("cannot read file: {e}") }];
    match input {
        SceneInput::Default => {
            dir = PathBuf::from(".");
            sources.push(Source { name: "<default scene>".into(), text: String::new() });
            sources.push(Source { name: "targets/superfrs-graphite.toml (built in)".into(), text: DEFAULT_TARGET.into() });
            sources.push(Source { name: "beams/u238-1gev-fast.toml (built in)".into(), text: DEFAULT_BEAM.into() });
        }
        SceneInput::Scene(p) => {
            dir = p.parent().map(|d| d.to_path_buf()).unwrap_or_else(|| PathBuf::from("."));
            let text = std::fs::read_to_string(p).map_err(|e| io_err(&p.display().to_string(), e))?;
            sources.push(Source { name: p.display().to_string(), text });
        }
        SceneInput::Text { name, text, dir: d } => {
            dir = d.clone();
            sources.push(Source { name: name.clone(), text: text.clone() });
        }
        SceneInput::Files { target, beam } => {
            dir = PathBuf::from(".");
            sources.push(Source { name: "<command line>".into(), text: String::new() });
            target_file = Some(target.display().to_string());
            beam_file = beam.as_ref().map(|b| b.display().to_string());
        }
    }
    // Parse the scene document first to find referenced files.
    let scene_doc = parse_doc(&sources, 0).map_err(|d| vec![d])?;
    let mut errs = vec![];
    if let SceneInput::Scene(_) | SceneInput::Text { .. } = input {
        for (key, slot) in [("target", &mut target_file), ("beam", &mut beam_file)] {
            if let Some(v) = scene_doc.get_ref().get(key) {
                if let DeValue::String(s) = v.get_ref() {
                    *slot = Some(dir.join(s.as_ref()).display().to_string());
                }
            }
        }
    }
    let mut file_src = [None, None];
    if !matches!(input, SceneInput::Default) {
        for (k, f) in [target_file.clone(), beam_file.clone()].into_iter().enumerate() {
            if let Some(f) = f {
                match std::fs::read_to_string(&f) {
                    Ok(text) => {
                        sources.push(Source { name: f.clone(), text });
                        file_src[k] = Some(sources.len() - 1);
                    }
                    Err(e) => errs.push(Diag { file: sources[0].name.clone(), line: 1, col: 1, msg: format!("cannot read {} file `{f}`: {e}", ["target", "beam"][k]) }),
                }
            }
        }
    } else {
        file_src = [Some(1), Some(2)];
    }
    if !errs.is_empty() {
        return Err(errs);
    }
    // --set sources
    let mut set_keys = vec![];
    for o in overrides {
        match read::override_source(o) {
            Ok((k, s, off)) => {
                sources.push(s);
                set_keys.push((k, sources.len() - 1, off));
            }
            Err(e) => errs.push(Diag { file: "--set".into(), line: 1, col: 1, msg: e }),
        }
    }
    if !errs.is_empty() {
        return Err(errs);
    }
    // Parse all documents (now that `sources` no longer grows).
    let mut docs: Vec<Option<Spanned<DeTable>>> = Vec::with_capacity(sources.len());
    for i in 0..sources.len() {
        match parse_doc(&sources, i) {
            Ok(d) => docs.push(Some(d)),
            Err(d) => {
                errs.push(d);
                docs.push(None);
            }
        }
    }
    if !errs.is_empty() {
        return Err(errs);
    }
    let ctx = Ctx::new(&sources);
    for (k, src, off) in &set_keys {
        let d = docs[*src].as_ref().unwrap();
        if let Some(v) = d.get_ref().get("v") {
            ctx.add_override(k.clone(), v, *src, *off);
        }
    }
    let root = ctx.root(docs[0].as_ref().unwrap(), 0, "");
    let scene = read_scene(&ctx, &root, &docs, file_src, &dir, matches!(input, SceneInput::Scene(_) | SceneInput::Text { .. }));
    let mut diags = ctx.finish();
    match scene {
        Some(s) if diags.is_empty() => Ok(s),
        _ => {
            if diags.is_empty() {
                diags.push(Diag { file: sources[0].name.clone(), line: 1, col: 1, msg: "scene could not be resolved".into() });
            }
            diags.sort();
            diags.dedup();
            Err(diags)
        }
    }
}

fn read_scene<'a>(
    ctx: &Ctx<'a>,
    root: &Tab<'a>,
    docs: &'a [Option<Spanned<DeTable<'a>>>],
    file_src: [Option<usize>; 2],
    dir: &Path,
    is_scene_file: bool,
) -> Option<Scene> {
    if is_scene_file {
        ctx.check_keys(root, SCENE_KEYS);
    }
    // target: a file (string key or --target) or an inline table
    let target_tab = match (file_src[0], ctx.get(root, "target")) {
        (Some(src), _) => Some(ctx.root(docs[src].as_ref().unwrap(), src, "target")),
        (None, Some(v)) => ctx.table(v, "target"),
        (None, None) => {
            ctx.error_at(0, 0, 0, "missing `target`: expected `target = \"path\"` or a [target] table");
            None
        }
    };
    let beam_tab = match (file_src[1], ctx.get(root, "beam")) {
        (Some(src), _) => Some(ctx.root(docs[src].as_ref().unwrap(), src, "beam")),
        (None, Some(v)) => ctx.table(v, "beam"),
        (None, None) => None,
    };
    let target = target_tab.as_ref().and_then(|t| read_target(ctx, t, dir));
    let beam = beam_tab.as_ref().and_then(|b| read_beam(ctx, b));
    let beam_ok = beam_tab.is_none() || beam.is_some();
    let physics = read_physics(ctx, root);
    let numerics = read_numerics(ctx, root);
    let output = read_output(ctx, root, dir);
    let name = ctx
        .opt(root, "name", |v, p| ctx.string(v, p))
        .or_else(|| target.as_ref().map(|t| t.name.clone()))
        .unwrap_or_else(|| "scene".into());
    let (mut target, numerics) = (target?, numerics?);
    if !beam_ok {
        return None;
    }
    if let Some(h) = numerics.resolution {
        target.domain.cell = [h; 3];
    }
    let scene = Scene { name, target, beam, physics: physics?, numerics, output: output?, dir: dir.to_path_buf() };
    check_scene(ctx, &scene, target_tab.as_ref().unwrap(), beam_tab.as_ref());
    Some(scene)
}

/// Checks across tables: bodies inside the domain, beam hits a body, memory.
fn check_scene<'a>(ctx: &Ctx<'a>, s: &Scene, t: &Tab<'a>, b: Option<&Tab<'a>>) {
    let d = &s.target.domain;
    let at_body = |i: usize| -> Option<Val<'a>> {
        let bodies = ctx.get(t, "body")?;
        let arr = match bodies.v.get_ref() {
            DeValue::Array(a) => a,
            _ => return None,
        };
        let b = arr.get(i).map(|v| Val { v, src: bodies.src, col_offset: 0 })?;
        // point at the body's shape when it has one
        match b.v.get_ref() {
            DeValue::Table(t) => t.get("shape").map(|v| Val { v, src: bodies.src, col_offset: 0 }).or(Some(b)),
            _ => Some(b),
        }
    };
    for (i, body) in s.target.bodies.iter().enumerate() {
        let (lo, hi) = body.shape.bounds();
        let outside = (0..3).any(|a| lo[a] < d.min[a] - 1e-12 || hi[a] > d.max[a] + 1e-12);
        if outside {
            let msg = format!(
                "body `{}` extends outside the domain: body spans [{}] to [{}] mm, domain [{}] to [{}] mm",
                body.name,
                fmt3(lo),
                fmt3(hi),
                fmt3(d.min),
                fmt3(d.max)
            );
            match at_body(i) {
                Some(v) => ctx.error(v, msg),
                None => ctx.error_tab(t, msg),
            }
        }
    }
    // memory estimate
    let cells = d.counts().iter().map(|&n| n as f64).product::<f64>();
    let need = cells * bytes_per_cell_estimate(s);
    let have = machine_memory_bytes();
    if need > 0.8 * have {
        let msg = format!("resolution needs about {:.1} GiB ({cells:.3e} cells), more than 80% of this machine's memory: use a coarser `cell`", need / 2f64.powi(30));
        let cell = ctx.get(t, "domain").and_then(|dv| match dv.v.get_ref() {
            DeValue::Table(dt) => dt.get("cell").map(|v| Val { v, src: dv.src, col_offset: 0 }),
            _ => None,
        });
        match cell {
            Some(v) => ctx.error(v, msg),
            None => ctx.error_tab(t, msg),
        }
    }
    // the beam must hit a body
    if let (Some(beam), Some(bt)) = (&s.beam, b) {
        let hits = beam_hits_any(beam, &s.target);
        if !hits {
            let msg = format!(
                "the beam misses every body: rays from origin [{}] mm along [{}] within 3σ of the axis cross no body",
                fmt3(beam.origin),
                {
                    let d = beam.direction;
                    format!("{}, {}, {}", d[0], d[1], d[2])
                }
            );
            match ctx.get(bt, "origin") {
                Some(v) => ctx.error(v, msg),
                None => ctx.error_tab(bt, msg),
            }
        }
    }
}

/// A position in mm, rounded to 1 nm, for messages.
fn fmt3(v: [f64; 3]) -> String {
    let mm = |x: f64| (x * 1e9).round() / 1e6;
    format!("{}, {}, {}", mm(v[0]), mm(v[1]), mm(v[2]))
}

/// Memory per cell (bytes) of the modules the scene's plan runs: the particle store
/// (~one particle per cell: 124 B base, +56 B strength, +17 B damage), the hydro's node
/// arrays and scratch (~130 B) and the particle copy for step retries, the deposition's cell density/material and per-cell
/// deposit (~26 B) and the conduction's line buffers (~64 B); measured sizes of the
/// structures, rounded up.
pub fn bytes_per_cell_estimate(s: &Scene) -> f64 {
    let plan = crate::solver::Plan::new(s);
    let mut b = 124.0 + 40.0; // particle store + output/diagnostic buffers
    if plan.hydro {
        // node arrays and scratch, plus the copy of the particle store that a rejected
        // step is restored from
        b += 130.0 + 124.0;
    }
    if plan.strength {
        b += 2.0 * 56.0;
    }
    if plan.damage {
        b += 17.0;
    }
    if plan.deposition {
        b += 26.0;
    }
    if plan.thermal {
        b += 64.0;
    }
    b
}

/// Physical memory of the machine (bytes).
pub fn machine_memory_bytes() -> f64 {
    if let Ok(t) = std::fs::read_to_string("/proc/meminfo") {
        for l in t.lines() {
            if let Some(rest) = l.strip_prefix("MemTotal:") {
                if let Some(kb) = rest.trim().split_whitespace().next().and_then(|x| x.parse::<f64>().ok()) {
                    return kb * 1024.0;
                }
            }
        }
    }
    16.0 * 2f64.powi(30)
}

/// Does the beam axis, or a ray 3σ off it, cross any body?
pub fn beam_hits_any(beam: &Beam, t: &Target) -> bool {
    let d = beam.direction;
    let (u, v) = transverse_frame(d);
    let sig = |p: &PlaneSpec| match p {
        PlaneSpec::Waist { sigma, .. } => *sigma,
        PlaneSpec::Twiss { beta, emittance, .. } => (beta * emittance).sqrt(),
    };
    let (sx, sy) = (sig(&beam.x), sig(&beam.y));
    let lo = t.domain.min;
    let hi = t.domain.max;
    let diag: f64 = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    let dist: f64 = (0..3).map(|a| (beam.origin[a] - 0.5 * (lo[a] + hi[a])).powi(2)).sum::<f64>().sqrt();
    let len = dist + diag;
    let step = t.domain.cell.iter().cloned().fold(f64::INFINITY, f64::min) * 0.5;
    let nsteps = ((len / step).ceil() as usize).min(200_000);
    for &(a, b) in &[(0.0, 0.0), (3.0, 0.0), (-3.0, 0.0), (0.0, 3.0), (0.0, -3.0), (1.5, 1.5), (-1.5, -1.5)] {
        let o = [0, 1, 2].map(|k| beam.origin[k] + a * sx * u[k] + b * sy * v[k]);
        for i in 0..=nsteps {
            let s = i as f64 * len / nsteps as f64;
            let p = [o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]];
            if t.bodies.iter().any(|bd| bd.shape.contains(p)) {
                return true;
            }
        }
    }
    false
}

/// Two unit vectors spanning the plane normal to `d`: u ≈ x, v ≈ y for a beam along z.
pub fn transverse_frame(d: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let refv = if d[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    // u = ref − (ref·d) d, normalised; v = d × u
    let dot = refv[0] * d[0] + refv[1] * d[1] + refv[2] * d[2];
    let mut u = [refv[0] - dot * d[0], refv[1] - dot * d[1], refv[2] - dot * d[2]];
    let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    u = [u[0] / n, u[1] / n, u[2] / n];
    let v = [d[1] * u[2] - d[2] * u[1], d[2] * u[0] - d[0] * u[2], d[0] * u[1] - d[1] * u[0]];
    (u, v)
}

// ---------------------------------------------------------------- target

fn read_target<'a>(ctx: &Ctx<'a>, t: &Tab<'a>, dir: &Path) -> Option<Target> {
    ctx.check_keys(t, TARGET_KEYS);
    let name = ctx.opt(t, "name", |v, p| ctx.string(v, p)).unwrap_or_else(|| "target".into());
    let domain = ctx.req(t, "domain", "a [domain] table with min, max, cell").and_then(|v| ctx.table(v, "target.domain")).and_then(|d| read_domain(ctx, &d));
    // materials: user-defined first, then built-ins referenced by bodies
    let mut user: Vec<crate::material::Material> = vec![];
    if let Some(v) = ctx.get(t, "material") {
        if let Some(arr) = ctx.array(v, "target.material") {
            for (i, m) in arr.into_iter().enumerate() {
                let p = format!("target.material.{i}");
                if let Some(mt) = ctx.table(m, &p) {
                    if let Some(mat) = read_material(ctx, &mt, dir, &user) {
                        if user.iter().any(|u| u.name == mat.name) {
                            ctx.error_tab(&mt, format!("material `{}` defined twice", mat.name));
                        }
                        user.push(mat);
                    }
                }
            }
        }
    }
    let mut materials: Vec<crate::material::Material> = vec![];
    let mut bodies = vec![];
    match ctx.req(t, "body", "at least one [[body]]").and_then(|v| ctx.array(v, "target.body")) {
        Some(arr) if arr.is_empty() => ctx.error_tab(t, "`target.body`: at least one body is needed"),
        Some(arr) => {
            for (i, b) in arr.into_iter().enumerate() {
                let p = format!("target.body.{i}");
                if let Some(bt) = ctx.table(b, &p) {
                    if let Some(body) = read_body(ctx, &bt, i, &user, &mut materials) {
                        bodies.push(body);
                    }
                }
            }
        }
        None => {}
    }
    let thermal = read_thermal(ctx, t);
    let criteria = read_criteria(ctx, t);
    let mut probes = vec![];
    if let Some(arr) = ctx.get(t, "probe").and_then(|v| ctx.array(v, "target.probe")) {
        for (i, pv) in arr.into_iter().enumerate() {
            let p = format!("target.probe.{i}");
            if let Some(pt) = ctx.table(pv, &p) {
                ctx.check_keys(&pt, &["name", "at"]);
                let name = ctx.req(&pt, "name", "a probe name").and_then(|v| ctx.string(v, &format!("{p}.name")));
                let at = ctx.req(&pt, "at", "a position [x, y, z]").and_then(|v| ctx.vec3(v, LENGTH, &format!("{p}.at")));
                if let (Some(name), Some(at)) = (name, at) {
                    if let Some(d) = &domain {
                        if (0..3).any(|a| at[a] < d.min[a] || at[a] > d.max[a]) {
                            ctx.error(ctx.get(&pt, "at").unwrap(), format!("`{p}.at`: probe `{name}` lies outside the domain"));
                        }
                    }
                    probes.push(Probe { name, at });
                }
            }
        }
    }
    Some(Target { name, domain: domain?, bodies, materials, thermal: thermal?, criteria: criteria?, probes })
}

fn read_domain<'a>(ctx: &Ctx<'a>, d: &Tab<'a>) -> Option<Domain> {
    ctx.check_keys(d, &["min", "max", "cell", "boundary"]);
    let min = ctx.req(d, "min", "[x, y, z] lower corner").and_then(|v| ctx.vec3(v, LENGTH, "target.domain.min"));
    let max = ctx.req(d, "max", "[x, y, z] upper corner").and_then(|v| ctx.vec3(v, LENGTH, "target.domain.max"));
    let cell = ctx.req(d, "cell", "a cell size or [dx, dy, dz]").and_then(|v| match v.v.get_ref() {
        DeValue::Array(_) => {
            let c = ctx.vec3(v, LENGTH, "target.domain.cell")?;
            if c.iter().any(|&x| x <= 0.0) {
                ctx.error(v, "`target.domain.cell`: cell sizes must be positive");
                return None;
            }
            Some(c)
        }
        _ => ctx.positive(v, LENGTH, "target.domain.cell").map(|h| [h; 3]),
    });
    let mut boundary = [Boundary::Free; 3];
    if let Some(bv) = ctx.get(d, "boundary") {
        if let Some(bt) = ctx.table(bv, "target.domain.boundary") {
            ctx.check_keys(&bt, &["x", "y", "z"]);
            for (a, k) in ["x", "y", "z"].iter().enumerate() {
                if let Some(s) = ctx.opt(&bt, k, |v, p| ctx.choice(v, p, &["free", "wall", "periodic", "outflow"])) {
                    boundary[a] = match s.as_str() {
                        "wall" => Boundary::Wall,
                        "periodic" => Boundary::Periodic,
                        "outflow" => Boundary::Outflow,
                        _ => Boundary::Free,
                    };
                }
            }
        }
    }
    let (min, max, cell) = (min?, max?, cell?);
    for a in 0..3 {
        if max[a] <= min[a] {
            ctx.error(ctx.get(d, "max").unwrap(), format!("`target.domain.max`: must exceed min along {}", ["x", "y", "z"][a]));
            return None;
        }
        if cell[a] > max[a] - min[a] {
            ctx.error(ctx.get(d, "cell").unwrap(), "`target.domain.cell`: larger than the domain");
            return None;
        }
    }
    Some(Domain { min, max, cell, boundary })
}

/// Property keys a `[[material]]` may override, with their dimension.
const PROPS: &[(&str, Dim)] = &[
    ("heat_capacity", HEAT_CAPACITY),
    ("conductivity", CONDUCTIVITY),
    ("expansion", EXPANSION),
    ("youngs_modulus", PRESSURE),
    ("poisson_ratio", DIMENSIONLESS),
    ("shear_modulus", PRESSURE),
    ("yield_strength", PRESSURE),
    ("tensile_strength", PRESSURE),
    ("compressive_strength", PRESSURE),
    ("emissivity", DIMENSIONLESS),
];
const SCALARS: &[(&str, Dim)] = &[
    ("density", DENSITY),
    ("melting_temperature", TEMPERATURE),
    ("latent_heat_melting", SPECIFIC_ENERGY),
    ("boiling_temperature", TEMPERATURE),
    ("sublimation_temperature", TEMPERATURE),
    ("mean_excitation_energy", ENERGY),
];

fn read_prop<'a>(ctx: &Ctx<'a>, v: Val<'a>, dim: Dim, path: &str) -> Option<Prop> {
    match v.v.get_ref() {
        DeValue::Table(_) => {
            let t = ctx.table(v, path)?;
            ctx.check_keys(&t, &["temperature", "value"]);
            let ts = ctx.req(&t, "temperature", "a list of temperatures").and_then(|a| ctx.array(a, &format!("{path}.temperature")))?;
            let vs = ctx.req(&t, "value", "a list of values").and_then(|a| ctx.array(a, &format!("{path}.value")))?;
            if ts.len() != vs.len() || ts.is_empty() {
                ctx.error_tab(&t, format!("`{path}`: `temperature` and `value` must be non-empty lists of equal length"));
                return None;
            }
            let tt: Option<Vec<f64>> = ts.iter().enumerate().map(|(i, x)| ctx.positive(*x, TEMPERATURE, &format!("{path}.temperature[{i}]"))).collect();
            let vv: Option<Vec<f64>> = vs.iter().enumerate().map(|(i, x)| ctx.quantity(*x, dim, &format!("{path}.value[{i}]"))).collect();
            let (tt, vv) = (tt?, vv?);
            if tt.windows(2).any(|w| w[1] <= w[0]) {
                ctx.error_tab(&t, format!("`{path}.temperature`: must increase strictly"));
                return None;
            }
            Some(Prop::Table { temperature: tt, value: vv })
        }
        _ => ctx.quantity(v, dim, path).map(Prop::Const),
    }
}

fn read_material<'a>(ctx: &Ctx<'a>, t: &Tab<'a>, dir: &Path, user: &[crate::material::Material]) -> Option<crate::material::Material> {
    let mut keys: Vec<&str> = vec!["name", "base", "description", "phase", "eos", "strength", "damage", "brittle", "stopping_table"];
    keys.extend(PROPS.iter().map(|p| p.0));
    keys.extend(SCALARS.iter().map(|p| p.0));
    ctx.check_keys(t, &keys);
    let p = t.path.clone();
    let name = ctx.req(t, "name", "a material name").and_then(|v| ctx.string(v, &format!("{p}.name")))?;
    let base_name = ctx.opt(t, "base", |v, pp| ctx.string(v, pp)).unwrap_or_else(|| name.clone());
    let mut m = match user.iter().find(|u| u.name == base_name).cloned().or_else(|| library::builtin(&base_name)) {
        Some(m) => m,
        None => {
            let msg = format!("`{p}.base`: unknown material \"{base_name}\", expected one of {}", library::NAMES.join(", "));
            match ctx.get(t, "base") {
                Some(v) => ctx.error(v, msg),
                None => ctx.error_tab(t, format!("{msg} (no `base` given and `{name}` is not built in)")),
            }
            return None;
        }
    };
    m.name = name.clone();
    let user_src = |k: &str| crate::material::Source { text: format!("scene override ({k})"), verified: false };
    if let Some(d) = ctx.opt(t, "description", |v, pp| ctx.string(v, pp)) {
        m.description = d;
    }
    if let Some(ph) = ctx.opt(t, "phase", |v, pp| ctx.choice(v, pp, &["solid", "liquid", "gas"])) {
        m.phase = match ph.as_str() {
            "liquid" => Phase::Liquid,
            "gas" => Phase::Gas,
            _ => Phase::Solid,
        };
        if m.phase != Phase::Solid {
            m.strength = None;
        }
    }
    for (k, dim) in PROPS {
        if let Some(v) = ctx.get(t, k) {
            if let Some(pr) = read_prop(ctx, v, *dim, &format!("{p}.{k}")) {
                if pr.min_value() < 0.0 {
                    ctx.error(v, format!("`{p}.{k}`: must not be negative"));
                }
                match *k {
                    "heat_capacity" => m.heat_capacity = pr,
                    "conductivity" => m.conductivity = pr,
                    "expansion" => m.expansion = pr,
                    "youngs_modulus" => m.youngs_modulus = pr,
                    "poisson_ratio" => m.poisson_ratio = pr,
                    "shear_modulus" => m.shear_modulus = Some(pr),
                    "yield_strength" => m.yield_strength = Some(pr),
                    "tensile_strength" => m.tensile_strength = Some(pr),
                    "compressive_strength" => m.compressive_strength = Some(pr),
                    "emissivity" => m.emissivity = pr,
                    _ => unreachable!(),
                }
                m.sources.insert(k.to_string(), user_src(k));
            }
        }
    }
    for (k, dim) in SCALARS {
        if let Some(v) = ctx.get(t, k) {
            if let Some(x) = ctx.positive(v, *dim, &format!("{p}.{k}")) {
                match *k {
                    "density" => m.density = x,
                    "melting_temperature" => m.melting_temperature = Some(x),
                    "latent_heat_melting" => m.latent_heat_melting = Some(x),
                    "boiling_temperature" => m.boiling_temperature = Some(x),
                    "sublimation_temperature" => m.sublimation_temperature = Some(x),
                    "mean_excitation_energy" => m.mean_excitation_ev = Some(x / 1.602176634e-19),
                    _ => unreachable!(),
                }
                m.sources.insert(k.to_string(), user_src(k));
            }
        }
    }
    if let Some(b) = ctx.opt(t, "brittle", |v, pp| ctx.boolean(v, pp)) {
        m.brittle = b;
    }
    if let Some(v) = ctx.get(t, "eos") {
        if let Some(e) = read_eos(ctx, v, &format!("{p}.eos"), dir) {
            m.eos = e;
            m.sources.insert("eos".into(), user_src("eos"));
        }
    }
    if let Some(v) = ctx.get(t, "strength") {
        match v.v.get_ref() {
            DeValue::Boolean(false) => m.strength = None,
            _ => {
                if let Some(s) = read_strength(ctx, v, &format!("{p}.strength")) {
                    m.strength = Some(s);
                }
            }
        }
    }
    if let Some(v) = ctx.get(t, "damage") {
        match v.v.get_ref() {
            DeValue::Boolean(false) => m.damage = None,
            _ => {
                if let Some(d) = read_damage(ctx, v, &format!("{p}.damage")) {
                    m.damage = Some(d);
                }
            }
        }
    }
    if let Some(v) = ctx.get(t, "stopping_table") {
        if let Some(st) = ctx.table(v, &format!("{p}.stopping_table")) {
            ctx.check_keys(&st, &["file", "format"]);
            let file = ctx.req(&st, "file", "a path").and_then(|f| ctx.string(f, &format!("{p}.stopping_table.file")));
            let format = ctx.opt(&st, "format", |f, pp| ctx.choice(f, pp, &["srim", "csv"])).unwrap_or_else(|| "csv".into());
            if let Some(file) = file {
                let full = dir.join(&file);
                if !full.exists() {
                    ctx.error(ctx.get(&st, "file").unwrap(), format!("`{p}.stopping_table.file`: no such file `{}`", full.display()));
                }
                m.stopping_table = Some(StoppingTableSpec { file: full.display().to_string(), format });
            }
        }
    }
    Some(m)
}

fn read_eos<'a>(ctx: &Ctx<'a>, v: Val<'a>, p: &str, dir: &Path) -> Option<EosSpec> {
    let t = ctx.table(v, p)?;
    let ty = ctx.req(&t, "type", "an EOS type").and_then(|x| ctx.choice(x, &format!("{p}.type"), &["ideal-gas", "stiffened-gas", "mie-gruneisen", "table"]))?;
    let num = |k: &str, dim: Dim| ctx.req(&t, k, "a value").and_then(|x| ctx.quantity(x, dim, &format!("{p}.{k}")));
    match ty.as_str() {
        "ideal-gas" => {
            ctx.check_keys(&t, &["type", "gamma"]);
            let gamma = num("gamma", DIMENSIONLESS)?;
            if gamma <= 1.0 {
                ctx.error(ctx.get(&t, "gamma").unwrap(), format!("`{p}.gamma`: must exceed 1, got {gamma}"));
                return None;
            }
            Some(EosSpec::IdealGas { gamma })
        }
        "stiffened-gas" => {
            ctx.check_keys(&t, &["type", "gamma", "p_inf"]);
            let (g, pi) = (num("gamma", DIMENSIONLESS), num("p_inf", PRESSURE));
            Some(EosSpec::StiffenedGas { gamma: g?, p_inf: pi? })
        }
        "mie-gruneisen" => {
            ctx.check_keys(&t, &["type", "c0", "s", "gamma0"]);
            let (c0, s, g0) = (num("c0", VELOCITY), num("s", DIMENSIONLESS), num("gamma0", DIMENSIONLESS));
            let c0 = c0?;
            if c0 <= 0.0 {
                ctx.error(ctx.get(&t, "c0").unwrap(), format!("`{p}.c0`: must be positive"));
                return None;
            }
            Some(EosSpec::MieGruneisen { c0, s: s?, gamma0: g0? })
        }
        _ => {
            ctx.check_keys(&t, &["type", "file"]);
            let f = ctx.req(&t, "file", "a table file").and_then(|x| ctx.string(x, &format!("{p}.file")))?;
            let full = dir.join(&f);
            if !full.exists() {
                ctx.error(ctx.get(&t, "file").unwrap(), format!("`{p}.file`: no such file `{}`", full.display()));
            }
            Some(EosSpec::Table { file: full.display().to_string() })
        }
    }
}

fn read_strength<'a>(ctx: &Ctx<'a>, v: Val<'a>, p: &str) -> Option<StrengthSpec> {
    let t = ctx.table(v, p)?;
    let model = ctx.req(&t, "model", "a strength model").and_then(|x| ctx.choice(x, &format!("{p}.model"), &["perfectly-plastic", "steinberg-guinan", "johnson-cook"]))?;
    let num = |k: &str, dim: Dim| ctx.req(&t, k, "a value").and_then(|x| ctx.quantity(x, dim, &format!("{p}.{k}")));
    match model.as_str() {
        "perfectly-plastic" => {
            ctx.check_keys(&t, &["model"]);
            Some(StrengthSpec::PerfectlyPlastic)
        }
        "steinberg-guinan" => {
            ctx.check_keys(&t, &["model", "g0", "y0", "y_max", "beta", "n", "a", "b"]);
            let r = (num("g0", PRESSURE), num("y0", PRESSURE), num("y_max", PRESSURE), num("beta", DIMENSIONLESS), num("n", DIMENSIONLESS), num("a", INV_PRESSURE), num("b", EXPANSION));
            Some(StrengthSpec::SteinbergGuinan { g0: r.0?, y0: r.1?, y_max: r.2?, beta: r.3?, n: r.4?, a: r.5?, b: r.6? })
        }
        _ => {
            ctx.check_keys(&t, &["model", "a", "b", "n", "c", "m", "eps_dot0", "t_ref"]);
            let r = (num("a", PRESSURE), num("b", PRESSURE), num("n", DIMENSIONLESS), num("c", DIMENSIONLESS), num("m", DIMENSIONLESS));
            let eps_dot0 = ctx.opt(&t, "eps_dot0", |x, pp| ctx.positive(x, FREQUENCY, pp)).unwrap_or(1.0);
            let t_ref = ctx.opt(&t, "t_ref", |x, pp| ctx.positive(x, TEMPERATURE, pp)).unwrap_or(300.0);
            Some(StrengthSpec::JohnsonCook { a: r.0?, b: r.1?, n: r.2?, c: r.3?, m: r.4?, eps_dot0, t_ref })
        }
    }
}

fn read_damage<'a>(ctx: &Ctx<'a>, v: Val<'a>, p: &str) -> Option<KanelSpec> {
    let t = ctx.table(v, p)?;
    ctx.check_keys(&t, &["model", "alpha", "beta", "tau", "sigma_p", "vp0", "vp_crit", "sigma_0", "xi_1"]);
    if let Some(m) = ctx.get(&t, "model") {
        ctx.choice(m, &format!("{p}.model"), &["kanel"]);
    }
    let num = |k: &str, dim: Dim| ctx.req(&t, k, "a value").and_then(|x| ctx.positive(x, dim, &format!("{p}.{k}")));
    let r = (num("alpha", DIMENSIONLESS), num("beta", DIMENSIONLESS), num("tau", TIME), num("sigma_p", PRESSURE), num("vp0", SPECIFIC_VOLUME), num("vp_crit", SPECIFIC_VOLUME));
    let beta = r.1?;
    if beta >= 1.0 {
        ctx.error(ctx.get(&t, "beta").unwrap(), format!("`{p}.beta`: must be below 1"));
        return None;
    }
    let sigma_0 = ctx.opt(&t, "sigma_0", |x, pp| ctx.non_negative(x, PRESSURE, pp)).unwrap_or(0.0);
    let xi_1 = ctx.opt(&t, "xi_1", |x, pp| ctx.positive(x, DIMENSIONLESS, pp)).unwrap_or(0.1);
    Some(KanelSpec { alpha: r.0?, beta, tau: r.2?, sigma_p: r.3?, vp0: r.4?, vp_crit: r.5?, sigma_0, xi_1 })
}

fn read_primitive<'a>(ctx: &Ctx<'a>, v: Val<'a>, p: &str) -> Option<Primitive> {
    let t = ctx.table(v, p)?;
    let ty = ctx.req(&t, "type", "\"box\", \"cylinder\" or \"sphere\"").and_then(|x| ctx.choice(x, &format!("{p}.type"), &["box", "cylinder", "sphere"]))?;
    match ty.as_str() {
        "box" => {
            ctx.check_keys(&t, &["type", "min", "max"]);
            let min = ctx.req(&t, "min", "[x, y, z]").and_then(|x| ctx.vec3(x, LENGTH, &format!("{p}.min")));
            let max = ctx.req(&t, "max", "[x, y, z]").and_then(|x| ctx.vec3(x, LENGTH, &format!("{p}.max")));
            let (min, max) = (min?, max?);
            if (0..3).any(|a| max[a] <= min[a]) {
                ctx.error(ctx.get(&t, "max").unwrap(), format!("`{p}.max`: must exceed min on every axis"));
                return None;
            }
            Some(Primitive::Box { min, max })
        }
        "cylinder" => {
            ctx.check_keys(&t, &["type", "axis", "base", "radius", "length"]);
            let axis = ctx.opt(&t, "axis", |x, pp| ctx.choice(x, pp, &["x", "y", "z"])).unwrap_or_else(|| "z".into());
            let base = ctx.req(&t, "base", "[x, y, z]").and_then(|x| ctx.vec3(x, LENGTH, &format!("{p}.base")));
            let radius = ctx.req(&t, "radius", "a length").and_then(|x| ctx.positive(x, LENGTH, &format!("{p}.radius")));
            let length = ctx.req(&t, "length", "a length").and_then(|x| ctx.positive(x, LENGTH, &format!("{p}.length")));
            let axis = ["x", "y", "z"].iter().position(|a| *a == axis).unwrap_or(2);
            Some(Primitive::Cylinder { axis, base: base?, radius: radius?, length: length? })
        }
        _ => {
            ctx.check_keys(&t, &["type", "center", "radius"]);
            let center = ctx.req(&t, "center", "[x, y, z]").and_then(|x| ctx.vec3(x, LENGTH, &format!("{p}.center")));
            let radius = ctx.req(&t, "radius", "a length").and_then(|x| ctx.positive(x, LENGTH, &format!("{p}.radius")));
            Some(Primitive::Sphere { center: center?, radius: radius? })
        }
    }
}

fn read_prims<'a>(ctx: &Ctx<'a>, v: Val<'a>, p: &str) -> Option<Vec<Primitive>> {
    match v.v.get_ref() {
        DeValue::Array(_) => {
            let arr = ctx.array(v, p)?;
            let r: Vec<Option<Primitive>> = arr.into_iter().enumerate().map(|(i, x)| read_primitive(ctx, x, &format!("{p}.{i}"))).collect();
            r.into_iter().collect()
        }
        _ => read_primitive(ctx, v, p).map(|x| vec![x]),
    }
}

fn read_body<'a>(ctx: &Ctx<'a>, t: &Tab<'a>, i: usize, user: &[crate::material::Material], mats: &mut Vec<crate::material::Material>) -> Option<Body> {
    ctx.check_keys(t, &["name", "material", "shape", "subtract", "initial"]);
    let p = t.path.clone();
    let name = ctx.opt(t, "name", |v, pp| ctx.string(v, pp)).unwrap_or_else(|| format!("body{i}"));
    let mat_name = ctx.req(t, "material", "a material name").and_then(|v| ctx.string(v, &format!("{p}.material")));
    let material_index = mat_name.as_ref().and_then(|mn| {
        if let Some(k) = mats.iter().position(|m| &m.name == mn) {
            return Some(k);
        }
        let m = user.iter().find(|u| &u.name == mn).cloned().or_else(|| library::builtin(mn));
        match m {
            Some(m) => {
                mats.push(m);
                Some(mats.len() - 1)
            }
            None => {
                let mut names: Vec<String> = user.iter().map(|u| u.name.clone()).collect();
                names.extend(library::NAMES.iter().map(|s| s.to_string()));
                ctx.error(ctx.get(t, "material").unwrap(), format!("`{p}.material`: unknown material \"{mn}\", expected one of {}", names.join(", ")));
                None
            }
        }
    });
    let union = ctx.req(t, "shape", "a shape table or a list of shapes").and_then(|v| read_prims(ctx, v, &format!("{p}.shape")));
    let subtract = match ctx.get(t, "subtract") {
        Some(v) => read_prims(ctx, v, &format!("{p}.subtract")),
        None => Some(vec![]),
    };
    let mut initial = Initial { temperature: 300.0, density: None, pressure: None, specific_energy: None, velocity: [0.0; 3] };
    if let Some(iv) = ctx.get(t, "initial") {
        if let Some(it) = ctx.table(iv, &format!("{p}.initial")) {
            ctx.check_keys(&it, &["temperature", "density", "pressure", "specific_energy", "velocity"]);
            let ip = format!("{p}.initial");
            if let Some(x) = ctx.opt(&it, "temperature", |v, pp| ctx.positive(v, TEMPERATURE, pp)) {
                initial.temperature = x;
            }
            initial.density = ctx.opt(&it, "density", |v, pp| ctx.positive(v, DENSITY, pp));
            initial.pressure = ctx.opt(&it, "pressure", |v, pp| ctx.quantity(v, PRESSURE, pp));
            initial.specific_energy = ctx.opt(&it, "specific_energy", |v, pp| ctx.non_negative(v, SPECIFIC_ENERGY, pp));
            if let Some(u) = ctx.opt(&it, "velocity", |v, pp| ctx.vec3(v, VELOCITY, pp)) {
                initial.velocity = u;
            }
            let _ = ip;
        }
    }
    Some(Body { name, material: mat_name?, material_index: material_index?, shape: Shape { union: union?, subtract: subtract? }, initial })
}

fn read_thermal<'a>(ctx: &Ctx<'a>, t: &Tab<'a>) -> Option<ThermalBoundary> {
    let Some(v) = ctx.get(t, "thermal") else { return Some(ThermalBoundary::Insulated) };
    let th = ctx.table(v, "target.thermal")?;
    ctx.check_keys(&th, &["boundary", "emissivity", "ambient", "h", "temperature"]);
    let kind = ctx.opt(&th, "boundary", |v, p| ctx.choice(v, p, &["insulated", "fixed", "convective", "radiative"])).unwrap_or_else(|| "insulated".into());
    let ambient = ctx.opt(&th, "ambient", |v, p| ctx.positive(v, TEMPERATURE, p)).unwrap_or(300.0);
    Some(match kind.as_str() {
        "fixed" => ThermalBoundary::Fixed { temperature: ctx.opt(&th, "temperature", |v, p| ctx.positive(v, TEMPERATURE, p)).unwrap_or(ambient) },
        "convective" => ThermalBoundary::Convective { h: ctx.req(&th, "h", "a heat transfer coefficient (W/m2/K)").and_then(|v| ctx.positive(v, HEAT_TRANSFER, "target.thermal.h"))?, ambient },
        "radiative" => {
            let e = ctx.opt(&th, "emissivity", |v, p| ctx.positive(v, DIMENSIONLESS, p));
            if let Some(e) = e {
                if e > 1.0 {
                    ctx.error(ctx.get(&th, "emissivity").unwrap(), "`target.thermal.emissivity`: must lie in (0, 1]");
                }
            }
            ThermalBoundary::Radiative { emissivity: e, ambient }
        }
        _ => ThermalBoundary::Insulated,
    })
}

fn read_criteria<'a>(ctx: &Ctx<'a>, t: &Tab<'a>) -> Option<CriteriaSpec> {
    let mut c = CriteriaSpec::default();
    let Some(v) = ctx.get(t, "criteria") else { return Some(c) };
    let ct = ctx.table(v, "target.criteria")?;
    ctx.check_keys(&ct, &["yield_safety_factor", "fracture_safety_factor", "max_temperature", "max_porosity", "max_plastic_strain", "endurance_limit", "melting_must_stay_solid"]);
    if let Some(x) = ctx.opt(&ct, "yield_safety_factor", |v, p| ctx.positive(v, DIMENSIONLESS, p)) {
        c.yield_safety_factor = x;
    }
    if let Some(x) = ctx.opt(&ct, "fracture_safety_factor", |v, p| ctx.positive(v, DIMENSIONLESS, p)) {
        c.fracture_safety_factor = x;
    }
    c.max_temperature = ctx.opt(&ct, "max_temperature", |v, p| ctx.positive(v, TEMPERATURE, p));
    c.max_porosity = ctx.opt(&ct, "max_porosity", |v, p| ctx.positive(v, SPECIFIC_VOLUME, p));
    if let Some(x) = ctx.opt(&ct, "max_plastic_strain", |v, p| ctx.positive(v, DIMENSIONLESS, p)) {
        c.max_plastic_strain = x;
    }
    c.endurance_limit = ctx.opt(&ct, "endurance_limit", |v, p| ctx.positive(v, PRESSURE, p));
    if let Some(b) = ctx.opt(&ct, "melting_must_stay_solid", |v, p| ctx.boolean(v, p)) {
        c.melting_must_stay_solid = b;
    }
    Some(c)
}

// ---------------------------------------------------------------- beam

fn read_plane<'a>(ctx: &Ctx<'a>, v: Val<'a>, p: &str) -> Option<PlaneSpec> {
    let t = ctx.table(v, p)?;
    if ctx.get(&t, "beta").is_some() || ctx.get(&t, "alpha").is_some() || ctx.get(&t, "emittance").is_some() {
        ctx.check_keys(&t, &["alpha", "beta", "emittance"]);
        let alpha = ctx.opt(&t, "alpha", |x, pp| ctx.quantity(x, DIMENSIONLESS, pp)).unwrap_or(0.0);
        let beta = ctx.req(&t, "beta", "Twiss β (m)").and_then(|x| ctx.positive(x, LENGTH, &format!("{p}.beta")));
        let em = ctx.req(&t, "emittance", "rms emittance (m rad, e.g. \"1 mm mrad\")").and_then(|x| ctx.positive(x, LENGTH, &format!("{p}.emittance")));
        Some(PlaneSpec::Twiss { alpha, beta: beta?, emittance: em? })
    } else {
        ctx.check_keys(&t, &["sigma", "divergence", "waist"]);
        let sigma = ctx.req(&t, "sigma", "rms size at the waist").and_then(|x| ctx.positive(x, LENGTH, &format!("{p}.sigma")));
        let div = ctx.opt(&t, "divergence", |x, pp| ctx.non_negative(x, DIMENSIONLESS, pp)).unwrap_or(0.0);
        let waist = ctx.opt(&t, "waist", |x, pp| ctx.quantity(x, LENGTH, pp)).unwrap_or(0.0);
        Some(PlaneSpec::Waist { sigma: sigma?, divergence: div, waist })
    }
}

fn read_beam<'a>(ctx: &Ctx<'a>, b: &Tab<'a>) -> Option<Beam> {
    ctx.check_keys(b, BEAM_KEYS);
    let name = ctx.opt(b, "name", |v, p| ctx.string(v, p)).unwrap_or_else(|| "beam".into());
    let ion = ctx.req(b, "ion", "an ion name such as \"U-238\"").and_then(|v| ctx.string(v, "beam.ion"));
    if let Some(ion) = &ion {
        if let Err(e) = crate::beam::ions::Ion::parse(ion) {
            ctx.error(ctx.get(b, "ion").unwrap(), format!("`beam.ion`: {e}"));
        }
    }
    let charge = ctx.opt(b, "charge", |v, p| ctx.count(v, p)).map(|c| c as u32);
    let energy = ctx.req(b, "energy", "a kinetic energy per nucleon, e.g. \"1 GeV/u\"").and_then(|v| ctx.positive(v, ENERGY_PER_NUCLEON, "beam.energy"));
    let n = ctx.req(b, "ions_per_bunch", "a number of ions").and_then(|v| ctx.positive(v, DIMENSIONLESS, "beam.ions_per_bunch"));
    let (mut profile, mut duration) = (BunchProfile::Parabolic, Some(50e-9));
    if let Some(v) = ctx.get(b, "bunch") {
        if let Some(bt) = ctx.table(v, "beam.bunch") {
            ctx.check_keys(&bt, &["profile", "duration"]);
            if let Some(s) = ctx.opt(&bt, "profile", |v, p| ctx.choice(v, p, &["gaussian", "flat", "parabolic"])) {
                profile = match s.as_str() {
                    "gaussian" => BunchProfile::Gaussian,
                    "flat" => BunchProfile::Flat,
                    _ => BunchProfile::Parabolic,
                };
            }
            if let Some(v) = ctx.get(&bt, "duration") {
                duration = ctx.positive(v, TIME, "beam.bunch.duration");
            }
        }
    }
    let origin = ctx.req(b, "origin", "[x, y, z] where rays start").and_then(|v| ctx.vec3(v, LENGTH, "beam.origin"));
    let direction = match ctx.get(b, "direction") {
        Some(v) => ctx.vec3(v, DIMENSIONLESS, "beam.direction").and_then(|d| {
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if n == 0.0 {
                ctx.error(v, "`beam.direction`: must not be the zero vector");
                None
            } else {
                Some([d[0] / n, d[1] / n, d[2] / n])
            }
        }),
        None => Some([0.0, 0.0, 1.0]),
    };
    let (x, y) = if let Some(tv) = ctx.get(b, "twiss") {
        read_tfs(ctx, tv, b)
    } else {
        (
            ctx.req(b, "x", "the x plane: { sigma, divergence, waist } or { alpha, beta, emittance }").and_then(|v| read_plane(ctx, v, "beam.x")),
            ctx.req(b, "y", "the y plane: { sigma, divergence, waist } or { alpha, beta, emittance }").and_then(|v| read_plane(ctx, v, "beam.y")),
        )
    };
    let momentum_spread = ctx.opt(b, "momentum_spread", |v, p| ctx.non_negative(v, DIMENSIONLESS, p)).unwrap_or(0.0);
    let mut pulses = Pulses { count: 1, period: 1.0, offsets: vec![], rotation: None };
    if let Some(v) = ctx.get(b, "pulses") {
        if let Some(pt) = ctx.table(v, "beam.pulses") {
            ctx.check_keys(&pt, &["count", "period", "offsets", "rotation"]);
            if let Some(c) = ctx.opt(&pt, "count", |v, p| ctx.count(v, p)) {
                if c == 0 {
                    ctx.error(ctx.get(&pt, "count").unwrap(), "`beam.pulses.count`: must be at least 1");
                }
                pulses.count = c.max(1);
            }
            if let Some(x) = ctx.opt(&pt, "period", |v, p| ctx.positive(v, TIME, p)) {
                pulses.period = x;
            }
            if let Some(arr) = ctx.get(&pt, "offsets").and_then(|v| ctx.array(v, "beam.pulses.offsets")) {
                for (i, o) in arr.into_iter().enumerate() {
                    if let Some(o) = ctx.vec3(o, LENGTH, &format!("beam.pulses.offsets[{i}]")) {
                        pulses.offsets.push(o);
                    }
                }
            }
            if let Some(rv) = ctx.get(&pt, "rotation") {
                if let Some(rt) = ctx.table(rv, "beam.pulses.rotation") {
                    ctx.check_keys(&rt, &["center", "axis", "angle"]);
                    let c = ctx.req(&rt, "center", "[x, y, z]").and_then(|v| ctx.vec3(v, LENGTH, "beam.pulses.rotation.center"));
                    let a = ctx.opt(&rt, "axis", |v, p| ctx.vec3(v, DIMENSIONLESS, p)).unwrap_or([0.0, 0.0, 1.0]);
                    let ang = ctx.req(&rt, "angle", "an angle per pulse (rad, e.g. \"10 mrad\")").and_then(|v| ctx.quantity(v, DIMENSIONLESS, "beam.pulses.rotation.angle"));
                    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-300);
                    if let (Some(center), Some(angle)) = (c, ang) {
                        pulses.rotation = Some(Rotation { center, axis: [a[0] / n, a[1] / n, a[2] / n], angle });
                    }
                }
            }
        }
    }
    Some(Beam {
        name,
        ion: ion?,
        charge,
        energy_per_u: energy?,
        ions_per_bunch: n?,
        profile,
        duration: duration?,
        origin: origin?,
        direction: direction?,
        x: x?,
        y: y?,
        momentum_spread,
        pulses,
    })
}

/// `twiss = { file = "...tfs", element = "TARGET", emittance_x = ..., emittance_y = ... }`.
fn read_tfs<'a>(ctx: &Ctx<'a>, v: Val<'a>, b: &Tab<'a>) -> (Option<PlaneSpec>, Option<PlaneSpec>) {
    let _ = b;
    let Some(t) = ctx.table(v, "beam.twiss") else { return (None, None) };
    ctx.check_keys(&t, &["file", "element", "emittance_x", "emittance_y"]);
    let file = ctx.req(&t, "file", "a MAD-X TFS twiss file").and_then(|x| ctx.string(x, "beam.twiss.file"));
    let element = ctx.req(&t, "element", "the element name").and_then(|x| ctx.string(x, "beam.twiss.element"));
    let ex = ctx.opt(&t, "emittance_x", |x, p| ctx.positive(x, LENGTH, p));
    let ey = ctx.opt(&t, "emittance_y", |x, p| ctx.positive(x, LENGTH, p));
    let (Some(file), Some(element)) = (file, element) else { return (None, None) };
    let dir = Path::new(&ctx.sources[t.src].name).parent().map(|p| p.to_path_buf()).unwrap_or_default();
    match crate::beam::tfs::read_twiss(&dir.join(&file), &element) {
        Ok(tw) => match (ex.or(tw.ex), ey.or(tw.ey)) {
            (Some(ex), Some(ey)) => (
                Some(PlaneSpec::Twiss { alpha: tw.alfx, beta: tw.betx, emittance: ex }),
                Some(PlaneSpec::Twiss { alpha: tw.alfy, beta: tw.bety, emittance: ey }),
            ),
            _ => {
                ctx.error_tab(&t, "`beam.twiss`: the TFS file has no EX/EY emittances: give `emittance_x` and `emittance_y` (m rad, e.g. \"1 mm mrad\")");
                (None, None)
            }
        },
        Err(e) => {
            ctx.error(ctx.get(&t, "file").unwrap(), format!("`beam.twiss.file`: {e}"));
            (None, None)
        }
    }
}

// ---------------------------------------------------------------- scene tables

fn read_switch<'a>(ctx: &Ctx<'a>, t: &Tab<'a>, key: &str) -> Switch {
    let p = format!("physics.{key}");
    match ctx.get(t, key) {
        None => Switch::Auto,
        Some(v) => match v.v.get_ref() {
            DeValue::Boolean(true) => Switch::On,
            DeValue::Boolean(false) => Switch::Off,
            DeValue::String(s) if s == "auto" => Switch::Auto,
            _ => {
                ctx.error(v, format!("`{p}`: expected \"auto\", true or false"));
                Switch::Auto
            }
        },
    }
}

fn read_physics<'a>(ctx: &Ctx<'a>, root: &Tab<'a>) -> Option<Physics> {
    let empty = Tab { path: "physics".into(), ..root.clone() };
    let t = match ctx.get(root, "physics") {
        Some(v) => ctx.table(v, "physics")?,
        None => Tab { t: &EMPTY, ..empty },
    };
    ctx.check_keys(&t, &["deposition", "hydro", "strength", "damage", "thermal"]);
    Some(Physics {
        deposition: read_switch(ctx, &t, "deposition"),
        hydro: read_switch(ctx, &t, "hydro"),
        strength: read_switch(ctx, &t, "strength"),
        damage: read_switch(ctx, &t, "damage"),
        thermal: read_switch(ctx, &t, "thermal"),
    })
}

static EMPTY: std::sync::LazyLock<DeTable<'static>> = std::sync::LazyLock::new(DeTable::new);

fn sub_or_empty<'a>(ctx: &Ctx<'a>, root: &Tab<'a>, key: &str) -> Option<Tab<'a>> {
    match ctx.get(root, key) {
        Some(v) => ctx.table(v, key),
        None => Some(Tab { t: &EMPTY, path: key.into(), ..root.clone() }),
    }
}

fn read_numerics<'a>(ctx: &Ctx<'a>, root: &Tab<'a>) -> Option<Numerics> {
    let t = sub_or_empty(ctx, root, "numerics")?;
    ctx.check_keys(&t, &["cfl", "end_time", "rays", "resolution", "q_linear", "q_quadratic", "q_limiter", "q_directional", "q_expansion", "max_retries", "ringdown_fraction", "steady_tolerance", "thermal_steps", "dynamic_pulses", "quasi_static", "damping_time", "quasi_static_tolerance", "quasi_static_max_steps"]);
    let cfl = ctx.opt(&t, "cfl", |v, p| ctx.positive(v, DIMENSIONLESS, p)).unwrap_or(0.4);
    if cfl > 1.0 {
        ctx.error(ctx.get(&t, "cfl").unwrap(), format!("`numerics.cfl`: must not exceed 1 (explicit stability), got {cfl}"));
    }
    let rays = ctx.opt(&t, "rays", |v, p| ctx.count(v, p));
    if rays == Some(0) {
        ctx.error(ctx.get(&t, "rays").unwrap(), "`numerics.rays`: must be at least 1");
    }
    let quasi_static = match ctx.get(&t, "quasi_static") {
        None => QuasiStaticMode::Auto,
        Some(v) => match ctx.choice(v, "numerics.quasi_static", &["auto", "off"]).as_deref() {
            Some("off") => QuasiStaticMode::Off,
            _ => QuasiStaticMode::Auto,
        },
    };
    let quasi_static_tolerance = ctx.opt(&t, "quasi_static_tolerance", |v, p| ctx.positive(v, DIMENSIONLESS, p)).unwrap_or(1e-8);
    if quasi_static_tolerance >= 1.0 {
        ctx.error(ctx.get(&t, "quasi_static_tolerance").unwrap(), format!("`numerics.quasi_static_tolerance`: a fraction of the peak kinetic energy, must be below 1, got {quasi_static_tolerance}"));
    }
    let quasi_static_max_steps = ctx.opt(&t, "quasi_static_max_steps", |v, p| ctx.count(v, p)).unwrap_or(20000);
    if quasi_static_max_steps == 0 {
        ctx.error(ctx.get(&t, "quasi_static_max_steps").unwrap(), "`numerics.quasi_static_max_steps`: must be at least 1");
    }
    Some(Numerics {
        cfl,
        end_time: ctx.opt(&t, "end_time", |v, p| ctx.positive(v, TIME, p)),
        rays,
        resolution: ctx.opt(&t, "resolution", |v, p| ctx.positive(v, LENGTH, p)),
        q_linear: ctx.opt(&t, "q_linear", |v, p| ctx.non_negative(v, DIMENSIONLESS, p)).unwrap_or(0.2),
        q_quadratic: ctx.opt(&t, "q_quadratic", |v, p| ctx.non_negative(v, DIMENSIONLESS, p)).unwrap_or(1.5),
        q_limiter: ctx.opt(&t, "q_limiter", |v, p| ctx.boolean(v, p)).unwrap_or(false),
        q_directional: ctx.opt(&t, "q_directional", |v, p| ctx.boolean(v, p)).unwrap_or(false),
        q_expansion: ctx.opt(&t, "q_expansion", |v, p| ctx.non_negative(v, DIMENSIONLESS, p)),
        max_retries: ctx.opt(&t, "max_retries", |v, p| ctx.count(v, p)).unwrap_or(8),
        ringdown_fraction: ctx.opt(&t, "ringdown_fraction", |v, p| ctx.positive(v, DIMENSIONLESS, p)).unwrap_or(0.01),
        steady_tolerance: ctx.opt(&t, "steady_tolerance", |v, p| ctx.positive(v, DIMENSIONLESS, p)).unwrap_or(1e-3),
        thermal_steps: ctx.opt(&t, "thermal_steps", |v, p| ctx.count(v, p)).unwrap_or(20).max(1),
        dynamic_pulses: ctx.opt(&t, "dynamic_pulses", |v, p| ctx.count(v, p)).unwrap_or(2),
        quasi_static,
        damping_time: ctx.opt(&t, "damping_time", |v, p| ctx.positive(v, TIME, p)),
        quasi_static_tolerance,
        quasi_static_max_steps,
    })
}

fn read_output<'a>(ctx: &Ctx<'a>, root: &Tab<'a>, dir: &Path) -> Option<OutputSpec> {
    let t = sub_or_empty(ctx, root, "output")?;
    ctx.check_keys(&t, &["fields", "snapshots", "dir"]);
    let mut fields = vec![];
    if let Some(arr) = ctx.get(&t, "fields").and_then(|v| ctx.array(v, "output.fields")) {
        for (i, f) in arr.into_iter().enumerate() {
            if let Some(s) = ctx.choice(f, &format!("output.fields[{i}]"), crate::io::FIELD_NAMES) {
                fields.push(s);
            }
        }
    }
    let mut snapshots = vec![];
    if let Some(arr) = ctx.get(&t, "snapshots").and_then(|v| ctx.array(v, "output.snapshots")) {
        for (i, f) in arr.into_iter().enumerate() {
            if let Some(s) = ctx.non_negative(f, TIME, &format!("output.snapshots[{i}]")) {
                snapshots.push(s);
            }
        }
    }
    snapshots.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let odir = ctx.opt(&t, "dir", |v, p| ctx.string(v, p)).map(|d| dir.join(d));
    Some(OutputSpec { fields, snapshots, dir: odir })
}
