//! results.h5: everything a run produced, in the layout documented in
//! docs/results-layout.md (issue 5). Cell fields are stored with shape (nz, ny, nx) — or
//! (nz, ny, nx, 3) for vectors — so that in C order x runs fastest, exactly as in
//! [`Field::data`]. Every numeric dataset carries a `units` string attribute.
//!
//! Written under a temporary name and renamed (io::atomic), so a crash never leaves a
//! half-written results.h5 in place of a good one. [`read_results`] reads the file back
//! into [`Results`] (used by `fpic export` and by the tests).

use crate::grid::{Boundary, Grid};
use crate::io::atomic;
use crate::io::results::{
    BeamSpot, DtRecord, Field, History, ParticleArray, PeakMap, Provenance, Results, Snapshot,
};
use hdf5::types::VarLenUnicode;
use hdf5::{Group, Location};
use std::path::Path;

type H<T> = hdf5::Result<T>;

/// Write `r` to `path` (atomically: temporary name, fsync, rename).
pub fn write_results(path: &Path, r: &Results) -> Result<(), String> {
    atomic::write_with(path, |tmp: &Path| -> std::io::Result<()> {
        {
            let file = create_unlocked(tmp)?;
            write_all(&file, r)?;
            file.flush()?;
            file.close()?;
        }
        std::fs::File::open(tmp)?.sync_all()
    })
    .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Read a results.h5 written by [`write_results`] back into [`Results`].
pub fn read_results(path: &Path) -> Result<Results, String> {
    let file = hdf5::File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    read_all(&file).map_err(|e| format!("{}: not a readable fpic results file: {e}", path.display()))
}

/// Create (truncate) an HDF5 file without HDF5's flock(). Our files are written under a
/// temporary name no reader opens, so the lock protects nothing; but a child process
/// spawned meanwhile by another thread inherits the descriptor and the lock, which then
/// outlives the rename and makes readers of the final file fail ("unable to lock file").
pub(crate) fn create_unlocked(path: &Path) -> hdf5::Result<hdf5::File> {
    hdf5::File::with_options().with_fapl(|p| p.file_locking(false)).create(path)
}

// ---------------------------------------------------------------------------------------
// names and units

/// A name usable as an HDF5 link: no '/', not "." or empty; `taken` avoids duplicates.
pub fn sanitise_name(name: &str, taken: &[String]) -> String {
    let mut s: String = name
        .chars()
        .map(|c| if c == '/' || c.is_control() { '_' } else { c })
        .collect();
    if s.is_empty() || s == "." || s == ".." {
        s = format!("_{s}");
    }
    let base = s.clone();
    let mut n = 1;
    while taken.iter().any(|t| t == &s) {
        s = format!("{base}_{n}");
        n += 1;
    }
    s
}

/// Unit of a history column or pulse-table key, read from its name: a bracketed unit
/// ("T_max [K]") or a unit suffix ("peak_temperature_K", "energy_J_kg" → "J/kg").
/// Empty string when the name states no unit.
pub fn units_from_name(name: &str) -> String {
    if let (Some(a), Some(b)) = (name.rfind('['), name.rfind(']')) {
        if b > a + 1 {
            return name[a + 1..b].trim().to_string();
        }
    }
    // longest suffixes first
    const SUFFIXES: &[(&str, &str)] = &[
        ("_J_kg", "J/kg"),
        ("_kg_m3", "kg/m3"),
        ("_m_s", "m/s"),
        ("_W_m2", "W/m2"),
        ("_MPa", "MPa"),
        ("_GPa", "GPa"),
        ("_Pa", "Pa"),
        ("_kg", "kg"),
        ("_mm", "mm"),
        ("_K", "K"),
        ("_J", "J"),
        ("_W", "W"),
        ("_s", "s"),
        ("_m", "m"),
    ];
    for (suf, u) in SUFFIXES {
        if name.ends_with(suf) && name.len() > suf.len() {
            return (*u).to_string();
        }
    }
    String::new()
}

fn vstr(s: &str) -> H<VarLenUnicode> {
    s.parse::<VarLenUnicode>().map_err(|e| format!("string {s:?} cannot be stored: {e}").into())
}

// ---------------------------------------------------------------------------------------
// low-level writers

fn attr_str(loc: &Location, name: &str, value: &str) -> H<()> {
    loc.new_attr::<VarLenUnicode>().shape(()).create(name)?.write_scalar(&vstr(value)?)
}
fn attr_f64(loc: &Location, name: &str, value: f64) -> H<()> {
    loc.new_attr::<f64>().shape(()).create(name)?.write_scalar(&value)
}
fn attr_u64(loc: &Location, name: &str, value: u64) -> H<()> {
    loc.new_attr::<u64>().shape(()).create(name)?.write_scalar(&value)
}
fn attr_f64s(loc: &Location, name: &str, v: &[f64]) -> H<()> {
    loc.new_attr::<f64>().shape([v.len()]).create(name)?.write_raw(v)
}
fn attr_u64s(loc: &Location, name: &str, v: &[u64]) -> H<()> {
    loc.new_attr::<u64>().shape([v.len()]).create(name)?.write_raw(v)
}
fn attr_strs(loc: &Location, name: &str, v: &[String]) -> H<()> {
    let s: Vec<VarLenUnicode> = v.iter().map(|x| vstr(x)).collect::<H<_>>()?;
    loc.new_attr::<VarLenUnicode>().shape([s.len()]).create(name)?.write_raw(&s)
}

/// f64 dataset of the given shape with a `units` attribute.
fn ds_f64(g: &Group, name: &str, shape: &[usize], data: &[f64], units: &str) -> H<hdf5::Dataset> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(format!("dataset {name}: {} values for shape {shape:?}", data.len()).into());
    }
    let ds = g.new_dataset::<f64>().shape(shape.to_vec()).create(name)?;
    ds.write_raw(data)?;
    attr_str(&ds, "units", units)?;
    Ok(ds)
}
fn ds_text(g: &Group, name: &str, text: &str) -> H<()> {
    let ds = g.new_dataset::<VarLenUnicode>().shape(()).create(name)?;
    ds.write_scalar(&vstr(text)?)
}
fn ds_strs(g: &Group, name: &str, v: &[String]) -> H<hdf5::Dataset> {
    let s: Vec<VarLenUnicode> = v.iter().map(|x| vstr(x)).collect::<H<_>>()?;
    let ds = g.new_dataset::<VarLenUnicode>().shape([s.len()]).create(name)?;
    ds.write_raw(&s)?;
    Ok(ds)
}

/// Cell fields into group `g`: shape (nz, ny, nx) or (nz, ny, nx, ncomp).
fn write_fields(g: &Group, grid: &Grid, fields: &[Field]) -> H<()> {
    let [nx, ny, nz] = grid.n;
    let mut taken: Vec<String> = Vec::new();
    for f in fields {
        if f.ncomp == 0 || f.data.len() != grid.cells() * f.ncomp {
            return Err(format!(
                "field {}: {} values, expected {} cells × {} components",
                f.name,
                f.data.len(),
                grid.cells(),
                f.ncomp
            )
            .into());
        }
        let key = sanitise_name(&f.name, &taken);
        let shape: Vec<usize> = if f.ncomp == 1 { vec![nz, ny, nx] } else { vec![nz, ny, nx, f.ncomp] };
        let ds = ds_f64(g, &key, &shape, &f.data, &f.units)?;
        attr_str(&ds, "name", &f.name)?;
        taken.push(key);
    }
    attr_strs(g, "order", &taken)
}

fn write_all(file: &hdf5::File, r: &Results) -> H<()> {
    attr_str(file, "format", "fpic-results")?;
    attr_u64(file, "format_version", 1)?;
    attr_str(file, "scene_name", &r.scene_name)?;

    // /grid
    let g = file.create_group("grid")?;
    attr_f64s(&g, "origin", &r.grid.origin)?;
    attr_f64s(&g, "spacing", &r.grid.dx)?;
    attr_u64s(&g, "shape", &r.grid.n.map(|v| v as u64))?;
    attr_str(&g, "units", "m")?;
    let b: Vec<String> = r.grid.boundary.iter().map(|b| boundary_name(*b).to_string()).collect();
    attr_strs(&g, "boundary", &b)?;
    ds_strs(&g, "material_names", &r.material_names)?;

    // /fields
    let fg = file.create_group("fields")?;
    write_fields(&fg, &r.grid, &r.fields)?;
    if let Some(t) = r.final_time() {
        attr_f64(&fg, "time", t)?;
    }

    // /snapshots/<k>
    let sg = file.create_group("snapshots")?;
    attr_u64(&sg, "count", r.snapshots.len() as u64)?;
    for (k, s) in r.snapshots.iter().enumerate() {
        let kg = sg.create_group(&k.to_string())?;
        attr_f64(&kg, "time", s.time)?;
        write_fields(&kg, &r.grid, &s.fields)?;
    }

    // /peak_maps/<k>
    let pm = file.create_group("peak_maps")?;
    for (k, p) in r.peak_maps.iter().enumerate() {
        let kg = pm.create_group(&k.to_string())?;
        attr_f64(&kg, "time", p.time)?;
        attr_str(&kg, "label", &p.label)?;
        write_fields(&kg, &r.grid, std::slice::from_ref(&p.field))?;
    }

    // /particles
    let pg = file.create_group("particles")?;
    let np = r.particles.first().map(|p| p.data.len() / p.ncomp.max(1)).unwrap_or(0);
    attr_u64(&pg, "count", np as u64)?;
    let mut taken = Vec::new();
    for p in &r.particles {
        if p.ncomp == 0 || p.data.len() != np * p.ncomp {
            return Err(format!(
                "particle array {}: {} values, expected {np} particles × {}",
                p.name,
                p.data.len(),
                p.ncomp
            )
            .into());
        }
        let key = sanitise_name(&p.name, &taken);
        let shape = if p.ncomp == 1 { vec![np] } else { vec![np, p.ncomp] };
        let ds = ds_f64(&pg, &key, &shape, &p.data, &p.units)?;
        attr_str(&ds, "name", &p.name)?;
        taken.push(key);
    }
    attr_strs(&pg, "order", &taken)?;

    write_history(file, &r.history)?;
    write_dt_history(file, &r.dt_history)?;
    write_pulses(file, &r.verdict)?;

    // texts
    ds_text(file, "verdict", &serde_json::to_string_pretty(&r.verdict).map_err(|e| e.to_string())?)?;
    ds_text(file, "scene", &r.scene_toml)?;

    // /report: summary lines and beam spot (for re-rendering the report)
    let rg = file.create_group("report")?;
    let labels: Vec<String> = r.summary.iter().map(|s| s.0.clone()).collect();
    let values: Vec<String> = r.summary.iter().map(|s| s.1.clone()).collect();
    ds_strs(&rg, "summary_labels", &labels)?;
    ds_strs(&rg, "summary_values", &values)?;
    if let Some(b) = &r.beam_spot {
        let bg = rg.create_group("beam_spot")?;
        attr_f64s(&bg, "center", &b.center)?;
        attr_f64s(&bg, "sigma", &b.sigma)?;
        attr_f64s(&bg, "direction", &b.direction)?;
        attr_str(&bg, "units", "m")?;
    }

    // /provenance
    let p = &r.provenance;
    let pv = file.create_group("provenance")?;
    attr_str(&pv, "fpic_version", &p.fpic_version)?;
    attr_str(&pv, "git_hash", &p.git_hash)?;
    attr_str(&pv, "command_line", &p.command_line)?;
    attr_u64(&pv, "threads", p.threads as u64)?;
    attr_u64(&pv, "ranks", p.ranks as u64)?;
    attr_str(&pv, "start_time", &p.start_time)?;
    attr_f64(&pv, "runtime_s", p.runtime_s)?;
    Ok(())
}

fn write_history(file: &hdf5::File, h: &History) -> H<()> {
    let g = file.create_group("history")?;
    if let Some((i, row)) = h.rows.iter().enumerate().find(|(_, row)| row.len() != h.columns.len()) {
        return Err(format!("history row {i} has {} values for {} columns", row.len(), h.columns.len()).into());
    }
    let mut taken: Vec<String> = Vec::new();
    for (c, col) in h.columns.iter().enumerate() {
        let v: Vec<f64> = h.rows.iter().map(|row| row[c]).collect();
        let (key, units) = if c == 0 { ("time".to_string(), "s".to_string()) } else { (col.clone(), units_from_name(col)) };
        let key = sanitise_name(&key, &taken);
        let ds = ds_f64(&g, &key, &[v.len()], &v, &units)?;
        attr_str(&ds, "name", col)?;
        attr_u64(&ds, "column", c as u64)?;
        taken.push(key);
    }
    attr_strs(&g, "order", &taken)
}

fn write_dt_history(file: &hdf5::File, d: &[DtRecord]) -> H<()> {
    let g = file.create_group("dt_history")?;
    let n = d.len();
    ds_f64(&g, "time", &[n], &d.iter().map(|r| r.time).collect::<Vec<_>>(), "s")?;
    ds_f64(&g, "dt", &[n], &d.iter().map(|r| r.dt).collect::<Vec<_>>(), "s")?;
    ds_strs(&g, "limiter", &d.iter().map(|r| r.limiter.clone()).collect::<Vec<_>>())?;
    // cell (i, j, k), −1 where the limit was not local
    let cells: Vec<i64> = d
        .iter()
        .flat_map(|r| match r.cell {
            Some(c) => [c[0] as i64, c[1] as i64, c[2] as i64],
            None => [-1; 3],
        })
        .collect();
    let ds = g.new_dataset::<i64>().shape([n, 3]).create("cell")?;
    ds.write_raw(&cells)?;
    attr_str(&ds, "units", "1")?;
    Ok(())
}

/// /pulses: one 1D dataset per key of the verdict's "pulses" objects. Numbers (null →
/// NaN) as f64, booleans as u8, anything else as strings (non-strings as JSON text).
fn write_pulses(file: &hdf5::File, verdict: &serde_json::Value) -> H<()> {
    let g = file.create_group("pulses")?;
    let rows: Vec<&serde_json::Map<String, serde_json::Value>> = verdict
        .get("pulses")
        .and_then(|p| p.as_array())
        .map(|a| a.iter().filter_map(|v| v.as_object()).collect())
        .unwrap_or_default();
    attr_u64(&g, "count", rows.len() as u64)?;
    let mut keys: Vec<String> = Vec::new();
    for row in &rows {
        for k in row.keys() {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    let mut taken = Vec::new();
    for k in &keys {
        let vals: Vec<Option<&serde_json::Value>> = rows.iter().map(|r| r.get(k)).collect();
        let key = sanitise_name(k, &taken);
        let numeric = vals.iter().all(|v| matches!(v, None | Some(serde_json::Value::Null) | Some(serde_json::Value::Number(_))));
        let boolean = vals.iter().all(|v| matches!(v, Some(serde_json::Value::Bool(_))));
        let ds = if boolean && !vals.is_empty() {
            let b: Vec<u8> = vals.iter().map(|v| v.and_then(|v| v.as_bool()) == Some(true)).map(u8::from).collect();
            let ds = g.new_dataset::<u8>().shape([b.len()]).create(key.as_str())?;
            ds.write_raw(&b)?;
            attr_str(&ds, "units", "1")?;
            ds
        } else if numeric {
            let x: Vec<f64> = vals.iter().map(|v| v.and_then(|v| v.as_f64()).unwrap_or(f64::NAN)).collect();
            ds_f64(&g, &key, &[x.len()], &x, &units_from_name(k))?
        } else {
            let s: Vec<String> = vals
                .iter()
                .map(|v| match v {
                    Some(serde_json::Value::String(s)) => s.clone(),
                    Some(v) => v.to_string(),
                    None => String::new(),
                })
                .collect();
            ds_strs(&g, &key, &s)?
        };
        attr_str(&ds, "name", k)?;
        taken.push(key);
    }
    attr_strs(&g, "order", &taken)
}

fn boundary_name(b: Boundary) -> &'static str {
    match b {
        Boundary::Free => "free",
        Boundary::Wall => "wall",
        Boundary::Periodic => "periodic",
        Boundary::Outflow => "outflow",
    }
}
fn boundary_from(s: &str) -> H<Boundary> {
    Ok(match s {
        "free" => Boundary::Free,
        "wall" => Boundary::Wall,
        "periodic" => Boundary::Periodic,
        "outflow" => Boundary::Outflow,
        _ => return Err(format!("unknown boundary {s:?}").into()),
    })
}

// ---------------------------------------------------------------------------------------
// readers

fn rattr_str(loc: &Location, name: &str) -> H<String> {
    Ok(loc.attr(name)?.read_scalar::<VarLenUnicode>()?.as_str().to_string())
}
fn rattr_f64(loc: &Location, name: &str) -> H<f64> {
    loc.attr(name)?.read_scalar::<f64>()
}
fn rattr_u64(loc: &Location, name: &str) -> H<u64> {
    loc.attr(name)?.read_scalar::<u64>()
}
fn rattr_strs(loc: &Location, name: &str) -> H<Vec<String>> {
    Ok(loc.attr(name)?.read_raw::<VarLenUnicode>()?.iter().map(|s| s.as_str().to_string()).collect())
}
fn rds_strs(g: &Group, name: &str) -> H<Vec<String>> {
    Ok(g.dataset(name)?.read_raw::<VarLenUnicode>()?.iter().map(|s| s.as_str().to_string()).collect())
}
fn rds_text(g: &Group, name: &str) -> H<String> {
    Ok(g.dataset(name)?.read_scalar::<VarLenUnicode>()?.as_str().to_string())
}
fn arr3(v: Vec<f64>, what: &str) -> H<[f64; 3]> {
    v.try_into().map_err(|_| format!("{what}: expected 3 values").into())
}

fn read_fields(g: &Group, grid: &Grid) -> H<Vec<Field>> {
    let mut out = Vec::new();
    for key in rattr_strs(g, "order")? {
        let ds = g.dataset(&key)?;
        let shape = ds.shape();
        let ncomp = if shape.len() == 4 { shape[3] } else { 1 };
        let data = ds.read_raw::<f64>()?;
        if shape.len() < 3 || shape[..3] != [grid.n[2], grid.n[1], grid.n[0]] {
            return Err(format!("field {key}: shape {shape:?} does not match the grid {:?}", grid.n).into());
        }
        out.push(Field { name: rattr_str(&ds, "name")?, units: rattr_str(&ds, "units")?, ncomp, data });
    }
    Ok(out)
}

fn read_all(file: &hdf5::File) -> H<Results> {
    let g = file.group("grid")?;
    let n = g.attr("shape")?.read_raw::<u64>()?;
    if n.len() != 3 {
        return Err("grid shape: expected 3 values".into());
    }
    let b = rattr_strs(&g, "boundary")?;
    if b.len() != 3 {
        return Err("grid boundary: expected 3 values".into());
    }
    let grid = Grid {
        origin: arr3(g.attr("origin")?.read_raw::<f64>()?, "grid origin")?,
        dx: arr3(g.attr("spacing")?.read_raw::<f64>()?, "grid spacing")?,
        n: [n[0] as usize, n[1] as usize, n[2] as usize],
        boundary: [boundary_from(&b[0])?, boundary_from(&b[1])?, boundary_from(&b[2])?],
        first: [0; 3],
    };
    let material_names = rds_strs(&g, "material_names")?;

    let fields = read_fields(&file.group("fields")?, &grid)?;

    let sg = file.group("snapshots")?;
    let mut snapshots = Vec::new();
    for k in 0..rattr_u64(&sg, "count")? {
        let kg = sg.group(&k.to_string())?;
        snapshots.push(Snapshot { time: rattr_f64(&kg, "time")?, fields: read_fields(&kg, &grid)? });
    }

    let pm = file.group("peak_maps")?;
    let mut peak_maps = Vec::new();
    for k in 0..pm.len() {
        let kg = pm.group(&k.to_string())?;
        let field = read_fields(&kg, &grid)?
            .into_iter()
            .next()
            .ok_or_else(|| format!("peak map {k} has no field"))?;
        peak_maps.push(PeakMap { label: rattr_str(&kg, "label")?, time: rattr_f64(&kg, "time")?, field });
    }

    let pg = file.group("particles")?;
    let mut particles = Vec::new();
    for key in rattr_strs(&pg, "order")? {
        let ds = pg.dataset(&key)?;
        let shape = ds.shape();
        particles.push(ParticleArray {
            name: rattr_str(&ds, "name")?,
            units: rattr_str(&ds, "units")?,
            ncomp: if shape.len() == 2 { shape[1] } else { 1 },
            data: ds.read_raw::<f64>()?,
        });
    }

    let hg = file.group("history")?;
    let mut cols: Vec<(String, Vec<f64>)> = Vec::new();
    for key in rattr_strs(&hg, "order")? {
        let ds = hg.dataset(&key)?;
        cols.push((rattr_str(&ds, "name")?, ds.read_raw::<f64>()?));
    }
    let nrows = cols.first().map(|c| c.1.len()).unwrap_or(0);
    let history = History {
        columns: cols.iter().map(|c| c.0.clone()).collect(),
        rows: (0..nrows).map(|i| cols.iter().map(|c| c.1[i]).collect()).collect(),
    };

    let dg = file.group("dt_history")?;
    let t = dg.dataset("time")?.read_raw::<f64>()?;
    let dt = dg.dataset("dt")?.read_raw::<f64>()?;
    let lim = rds_strs(&dg, "limiter")?;
    let cell = dg.dataset("cell")?.read_raw::<i64>()?;
    if dt.len() != t.len() || lim.len() != t.len() || cell.len() != 3 * t.len() {
        return Err("dt_history: datasets of different lengths".into());
    }
    let dt_history = (0..t.len())
        .map(|i| DtRecord {
            time: t[i],
            dt: dt[i],
            limiter: lim[i].clone(),
            cell: (cell[3 * i] >= 0).then(|| [cell[3 * i] as usize, cell[3 * i + 1] as usize, cell[3 * i + 2] as usize]),
        })
        .collect();

    let verdict_text = rds_text(file, "verdict")?;
    let verdict = serde_json::from_str(&verdict_text).map_err(|e| format!("/verdict: {e}"))?;
    let scene_toml = rds_text(file, "scene")?;

    let rg = file.group("report")?;
    let labels = rds_strs(&rg, "summary_labels")?;
    let values = rds_strs(&rg, "summary_values")?;
    let summary = labels.into_iter().zip(values).collect();
    let beam_spot = if rg.link_exists("beam_spot") {
        let bg = rg.group("beam_spot")?;
        let sigma = bg.attr("sigma")?.read_raw::<f64>()?;
        Some(BeamSpot {
            center: arr3(bg.attr("center")?.read_raw::<f64>()?, "beam_spot center")?,
            sigma: sigma.try_into().map_err(|_| "beam_spot sigma: expected 2 values")?,
            direction: arr3(bg.attr("direction")?.read_raw::<f64>()?, "beam_spot direction")?,
        })
    } else {
        None
    };

    let pv = file.group("provenance")?;
    let provenance = Provenance {
        fpic_version: rattr_str(&pv, "fpic_version")?,
        git_hash: rattr_str(&pv, "git_hash")?,
        command_line: rattr_str(&pv, "command_line")?,
        threads: rattr_u64(&pv, "threads")? as usize,
        ranks: rattr_u64(&pv, "ranks")? as usize,
        start_time: rattr_str(&pv, "start_time")?,
        runtime_s: rattr_f64(&pv, "runtime_s")?,
    };

    Ok(Results {
        scene_name: rattr_str(file, "scene_name")?,
        grid,
        fields,
        snapshots,
        peak_maps,
        particles,
        history,
        dt_history,
        material_names,
        beam_spot,
        summary,
        verdict,
        scene_toml,
        provenance,
    })
}
