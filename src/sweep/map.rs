//! The pass/fail map of a sweep over two axes: one tile per (x, y) value pair coloured
//! by the verdict (the worst over the other axes), the boundary between tiles of
//! different verdicts drawn in black, and the bisection's critical values on top when the
//! bisected quantity is one of the two axes.

use super::{value_as_f64, value_text, Axis, BisectTarget, SweepSummary};
use crate::verdict::plot::{register_fonts, svg_figure, write_outputs};
use crate::verdict::Level;
use plotters::prelude::*;
use std::path::Path;

/// Coordinates of an axis on the map: transformed (log10 for log axes, index for
/// categorical values), one per distinct value in axis order.
struct MapAxis {
    label: String,
    log: bool,
    categorical: bool,
    /// Values were quantity strings, shown converted to SI.
    si: bool,
    /// (text of the value, transformed coordinate)
    values: Vec<(String, f64)>,
}

impl MapAxis {
    fn new(a: &Axis) -> Self {
        let nums: Vec<Option<f64>> = a.values.iter().map(value_as_f64).collect();
        let categorical = nums.iter().any(|n| n.is_none());
        let log = !categorical && a.log && nums.iter().all(|n| n.is_some_and(|v| v > 0.0));
        let mut values: Vec<(String, f64)> = Vec::new();
        for (i, v) in a.values.iter().enumerate() {
            let t = value_text(v);
            if values.iter().any(|(s, _)| *s == t) {
                continue;
            }
            let c = if categorical {
                values.len() as f64
            } else if log {
                nums[i].unwrap_or(1.0).log10()
            } else {
                nums[i].unwrap_or(0.0)
            };
            let _ = i;
            values.push((t, c));
        }
        let si = !categorical && a.values.iter().any(|v| v.is_str());
        // tied paths (`also`) share the label: "beam.x.sigma = beam.y.sigma"
        let label = std::iter::once(&a.path).chain(&a.also).cloned().collect::<Vec<_>>().join(" = ");
        MapAxis { label, log, categorical, si, values }
    }
    fn coord_of(&self, v: &toml::Value) -> Option<f64> {
        let t = value_text(v);
        self.values.iter().find(|(s, _)| *s == t).map(|x| x.1)
    }
    /// Transform a raw number (bisection values).
    fn transform(&self, x: f64) -> Option<f64> {
        if self.categorical {
            None
        } else if self.log {
            (x > 0.0).then(|| x.log10())
        } else {
            Some(x)
        }
    }
    /// Sorted coordinates and the tile edges between them.
    fn edges(&self) -> (Vec<f64>, Vec<f64>) {
        let mut c: Vec<f64> = self.values.iter().map(|v| v.1).collect();
        c.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        c.dedup();
        let mut e = Vec::with_capacity(c.len() + 1);
        if c.len() == 1 {
            let w = if self.categorical || c[0] == 0.0 {
                0.5
            } else if self.log {
                0.25
            } else {
                0.25 * c[0].abs()
            };
            return (c.clone(), vec![c[0] - w, c[0] + w]);
        }
        e.push(c[0] - 0.5 * (c[1] - c[0]));
        for w in c.windows(2) {
            e.push(0.5 * (w[0] + w[1]));
        }
        let n = c.len();
        e.push(c[n - 1] + 0.5 * (c[n - 1] - c[n - 2]));
        (c, e)
    }
    fn format(&self, v: f64) -> String {
        if self.categorical {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < self.values.len() {
                return self.values[i as usize].0.clone();
            }
            return String::new();
        }
        let x = if self.log { 10f64.powf(v) } else { v };
        let a = x.abs();
        if a == 0.0 {
            "0".into()
        } else if (1e-2..1e4).contains(&a) {
            let s = format!("{x:.3}");
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            format!("{x:.2e}")
        }
    }
}

/// Tile state: a verdict level, or an error (no verdict).
fn color(state: Option<Level>) -> RGBColor {
    match state {
        Some(Level::Elastic) => RGBColor(120, 190, 120),
        Some(Level::Plastic) => RGBColor(240, 180, 60),
        Some(Level::Failure) => RGBColor(215, 70, 60),
        None => RGBColor(170, 170, 170),
    }
}

/// Draw the map of `s` (needs `s.spec.map`) as PNG + PDF (or SVG by extension).
pub fn write_map(s: &SweepSummary, png: &Path, pdf: &Path) -> Result<(), String> {
    register_fonts();
    let m = s.spec.map.as_ref().ok_or("the sweep has no [map]")?;
    let ax = s.spec.axes.iter().find(|a| a.path == m.x).ok_or_else(|| format!("map: no axis `{}`", m.x))?;
    let ay = s.spec.axes.iter().find(|a| a.path == m.y).ok_or_else(|| format!("map: no axis `{}`", m.y))?;
    let (mx, my) = (MapAxis::new(ax), MapAxis::new(ay));
    let (xc, xe) = mx.edges();
    let (yc, ye) = my.edges();
    let idx = |c: &[f64], v: f64| c.iter().position(|&q| q == v);
    // tiles[ix][iy]: None = no case; Some(None) = errors only; Some(Some(level)) = worst level.
    let mut tiles: Vec<Vec<Option<Option<Level>>>> = vec![vec![None; yc.len()]; xc.len()];
    for c in &s.cases {
        let get = |p: &str| c.overrides.iter().find(|(q, _)| q == p).map(|(_, v)| v);
        let (Some(vx), Some(vy)) = (get(&m.x), get(&m.y)) else { continue };
        let (Some(cx), Some(cy)) = (mx.coord_of(vx), my.coord_of(vy)) else { continue };
        let (Some(ix), Some(iy)) = (idx(&xc, cx), idx(&yc, cy)) else { continue };
        let t = &mut tiles[ix][iy];
        *t = Some(match (*t, c.verdict) {
            (None, v) => v,
            (Some(None), v) => v,
            (Some(Some(a)), Some(b)) => Some(a.max(b)),
            (Some(Some(a)), None) => Some(a),
        });
    }
    let collapsed = s.spec.axes.len() > 2;
    let title = format!(
        "{}: verdict over {} and {}{}",
        s.spec.name,
        m.x,
        m.y,
        if collapsed { " (worst over the other axes)" } else { "" }
    );
    let e = |e: DrawingAreaErrorKind<_>| format!("map: {e:?}");
    let svg = svg_figure(1000, 600, |full| {
        let (root, side) = full.split_horizontally(760);
        let root = &root;
        let mut legend: Vec<(String, RGBColor, bool)> = Vec::new(); // (label, colour, is a line)
        let (x0, x1) = (xe[0], xe[xe.len() - 1]);
        let (y0, y1) = (ye[0], ye[ye.len() - 1]);
        let mut chart = ChartBuilder::on(root)
            .caption(&title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        let desc = |a: &MapAxis| {
            format!("{}{}{}", a.label, if a.si { " (SI units)" } else { "" }, if a.log { ", log scale" } else { "" })
        };
        let (xlab, ylab) = (desc(&mx), desc(&my));
        let fx = |v: &f64| mx.format(*v);
        let fy = |v: &f64| my.format(*v);
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(xlab).y_desc(ylab).x_label_formatter(&fx).y_label_formatter(&fy).label_style(("sans-serif", 11));
        mesh.disable_mesh();
        if mx.categorical {
            mesh.x_labels(mx.values.len().max(2));
        }
        if my.categorical {
            mesh.y_labels(my.values.len().max(2));
        }
        mesh.draw().map_err(e)?;
        for ix in 0..xc.len() {
            for iy in 0..yc.len() {
                if let Some(state) = tiles[ix][iy] {
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(xe[ix], ye[iy]), (xe[ix + 1], ye[iy + 1])],
                            color(state).filled(),
                        )))
                        .map_err(e)?;
                }
            }
        }
        // Boundary: edges between neighbouring tiles of different states.
        let mut segs: Vec<[(f64, f64); 2]> = Vec::new();
        for ix in 0..xc.len() {
            for iy in 0..yc.len() {
                let Some(a) = tiles[ix][iy] else { continue };
                if ix + 1 < xc.len() {
                    if let Some(b) = tiles[ix + 1][iy] {
                        if a != b {
                            segs.push([(xe[ix + 1], ye[iy]), (xe[ix + 1], ye[iy + 1])]);
                        }
                    }
                }
                if iy + 1 < yc.len() {
                    if let Some(b) = tiles[ix][iy + 1] {
                        if a != b {
                            segs.push([(xe[ix], ye[iy + 1]), (xe[ix + 1], ye[iy + 1])]);
                        }
                    }
                }
            }
        }
        chart.draw_series(segs.into_iter().map(|s| PathElement::new(s.to_vec(), BLACK.stroke_width(3)))).map_err(e)?;
        for (name, st) in [
            ("elastic", Some(Level::Elastic)),
            ("plastic", Some(Level::Plastic)),
            ("failure", Some(Level::Failure)),
            ("error (no verdict)", None),
        ] {
            legend.push((name.to_string(), color(st), false));
        }
        legend.push(("boundary".into(), BLACK, true));
        // Bisection overlay.
        if let Some(b) = &s.spec.bisect {
            let along_x = b.path == m.x;
            let along_y = b.path == m.y;
            if along_x || along_y {
                let (crit_axis, other_axis, other_path) = if along_x { (&mx, &my, &m.y) } else { (&my, &mx, &m.x) };
                for (t, style) in
                    [(BisectTarget::Elastic, RGBColor(0, 90, 200)), (BisectTarget::NotFailure, RGBColor(110, 0, 140))]
                {
                    let mut pts: Vec<(f64, f64)> = s
                        .bisections
                        .iter()
                        .filter(|r| r.target == t)
                        .filter_map(|r| {
                            let c = crit_axis.transform(r.critical?)?;
                            let o = r
                                .design
                                .iter()
                                .find(|(p, _)| p == other_path)
                                .and_then(|(_, v)| other_axis.coord_of(v))
                                .or_else(|| (other_axis.values.len() == 1).then(|| other_axis.values[0].1))?;
                            Some(if along_x { (c, o) } else { (o, c) })
                        })
                        .collect();
                    if pts.is_empty() {
                        continue;
                    }
                    if along_x {
                        pts.sort_by(|a, b| a.1.partial_cmp(&b.1).unwrap_or(std::cmp::Ordering::Equal));
                    } else {
                        pts.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal));
                    }
                    legend.push((format!("critical, {}", t.as_str()), style, true));
                    chart.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style.stroke_width(2))).map_err(e)?;
                    chart.draw_series(pts.iter().map(|&p| Cross::new(p, 6, style.stroke_width(2)))).map_err(e)?;
                }
            }
        }
        for (k, (label, c, line)) in legend.iter().enumerate() {
            let y = 60 + 24 * k as i32;
            if *line {
                side.draw(&PathElement::new(vec![(8, y), (30, y)], c.stroke_width(3))).map_err(e)?;
            } else {
                side.draw(&Rectangle::new([(10, y - 7), (28, y + 7)], c.filled())).map_err(e)?;
            }
            side.draw(&Text::new(label.clone(), (38, y - 7), ("sans-serif", 13))).map_err(e)?;
        }
        Ok(())
    })?;
    write_outputs(&svg, png, pdf)
}
