//! Small plotting helpers shared by the convergence, validation and sweep figures:
//! plotters draws SVG (text in DejaVu Sans, shipped in assets/fonts), resvg rasterises it
//! to PNG and krilla-svg converts it to a vector PDF, so all three show the same figure.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::{Arc, Once};

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static FONT_BOLD: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-Bold.ttf");

/// Register DejaVu Sans with plotters (text layout) under "sans-serif" (once).
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, FONT_BOLD);
    });
}

fn usvg_options() -> usvg::Options<'static> {
    let mut db = usvg::fontdb::Database::new();
    db.load_font_data(FONT.to_vec());
    db.load_font_data(FONT_BOLD.to_vec());
    db.set_sans_serif_family("DejaVu Sans");
    usvg::Options { font_family: "DejaVu Sans".into(), fontdb: Arc::new(db), ..usvg::Options::default() }
}

/// SVG text → PDF bytes (one page of the SVG's size, text embedded).
pub fn svg_to_pdf(svg: &str) -> Result<Vec<u8>, String> {
    use krilla_svg::SurfaceExt;
    let tree = usvg::Tree::from_str(svg, &usvg_options()).map_err(|e| format!("svg: {e}"))?;
    let (w, h) = (tree.size().width(), tree.size().height());
    let mut doc = krilla::Document::new();
    let mut page = doc.start_page_with(krilla::page::PageSettings::from_wh(w, h).ok_or("empty figure")?);
    let mut surface = page.surface();
    surface
        .draw_svg(&tree, krilla::geom::Size::from_wh(w, h).ok_or("empty figure")?, krilla_svg::SvgSettings::default())
        .ok_or("svg → pdf conversion failed")?;
    surface.finish();
    page.finish();
    doc.finish().map_err(|e| format!("pdf: {e:?}"))
}

/// SVG text → PNG bytes at `scale` × the SVG size, on white.
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>, String> {
    let tree = usvg::Tree::from_str(svg, &usvg_options()).map_err(|e| format!("svg: {e}"))?;
    let (w, h) = ((tree.size().width() * scale).ceil() as u32, (tree.size().height() * scale).ceil() as u32);
    let mut pix = resvg::tiny_skia::Pixmap::new(w, h).ok_or("empty figure")?;
    pix.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(&tree, resvg::tiny_skia::Transform::from_scale(scale, scale), &mut pix.as_mut());
    pix.encode_png().map_err(|e| format!("png: {e}"))
}

/// Write the figure as PNG and as PDF (or SVG when `vector` ends in `.svg`), atomically.
pub fn write_outputs(svg: &str, png: &Path, vector: &Path) -> Result<(), String> {
    let bytes = svg_to_png(svg, 2.0)?;
    crate::io::atomic::write(png, &bytes).map_err(|e| format!("{}: {e}", png.display()))?;
    let is_svg = vector.extension().map(|e| e.eq_ignore_ascii_case("svg")).unwrap_or(false);
    let bytes = if is_svg { svg.as_bytes().to_vec() } else { svg_to_pdf(svg)? };
    crate::io::atomic::write(vector, &bytes).map_err(|e| format!("{}: {e}", vector.display()))
}

/// One line of points (x, y); non-positive or non-finite points are left out on log axes.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// A colour per series index (colour-blind friendly: Okabe–Ito, then four darker tones so
/// that up to 12 series differ).
pub fn color(i: usize) -> RGBColor {
    const C: [(u8, u8, u8); 12] = [
        (0, 114, 178),
        (213, 94, 0),
        (0, 158, 115),
        (204, 121, 167),
        (230, 159, 0),
        (86, 180, 233),
        (0, 0, 0),
        (240, 228, 66),
        (128, 128, 128),
        (136, 34, 85),
        (17, 119, 51),
        (68, 68, 153),
    ];
    let c = C[i % C.len()];
    RGBColor(c.0, c.1, c.2)
}

fn log_range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.1, 10.0);
    }
    if hi / lo < 1.5 {
        (lo / 1.5, hi * 1.5)
    } else {
        (lo / 1.25, hi * 1.25)
    }
}

/// Tick label of a log axis: only at 1, 2 and 5 × 10^k (the other minor ticks would
/// overlap when the axis spans less than a decade); `fmt` is "{:.2e}" or "{:.1e}".
fn decade_label(v: f64, fmt: &str) -> String {
    if !(v > 0.0 && v.is_finite()) {
        return String::new();
    }
    let m = v / 10f64.powf(v.log10().floor());
    if ![1.0, 2.0, 5.0, 10.0].iter().any(|k| (m - k).abs() < 1e-6 * k) {
        return String::new();
    }
    if fmt == "{:.1e}" {
        format!("{v:.1e}")
    } else {
        format!("{v:.2e}")
    }
}

/// Draw a log-log chart of `series` (+ horizontal reference lines) into `area`; the legend
/// sits lower left, where error-against-cost curves (falling to the right) leave room.
pub fn draw_loglog(
    area: &DrawingArea<SVGBackend, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    hlines: &[(f64, String)],
) -> Result<(), String> {
    register_fonts();
    let e = |e: DrawingAreaErrorKind<_>| format!("plot: {e:?}");
    let pts = || series.iter().flat_map(|s| s.points.iter().copied());
    let (x0, x1) = log_range(pts().map(|p| p.0));
    let (y0, y1) = log_range(pts().map(|p| p.1).chain(hlines.iter().map(|h| h.0)));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .x_label_formatter(&|v| decade_label(*v, "{:.2e}"))
        .y_label_formatter(&|v| decade_label(*v, "{:.1e}"))
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(e)?;
    for (i, s) in series.iter().enumerate() {
        let c = color(i);
        let p: Vec<(f64, f64)> =
            s.points.iter().copied().filter(|&(x, y)| x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite()).collect();
        let style = ShapeStyle { color: c.to_rgba(), filled: false, stroke_width: 2 };
        if s.dashed {
            chart.draw_series(DashedLineSeries::new(p.clone(), 6, 4, style)).map_err(e)?;
        } else {
            chart.draw_series(LineSeries::new(p.clone(), style)).map_err(e)?;
        }
        chart
            .draw_series(p.iter().map(|&q| Circle::new(q, 4, c.filled())))
            .map_err(e)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    for (j, (y, label)) in hlines.iter().enumerate() {
        if !(*y > 0.0 && y.is_finite()) {
            continue;
        }
        let c = RGBColor(120, 120, 120);
        chart
            .draw_series(DashedLineSeries::new(vec![(x0, *y), (x1, *y)], 4, 4, c.stroke_width(1)))
            .map_err(e)?
            .label(label.clone())
            .legend(move |(x, yy)| PathElement::new(vec![(x, yy), (x + 16, yy)], c.stroke_width(1)));
        let _ = j;
    }
    if !series.is_empty() || !hlines.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .position(SeriesLabelPosition::LowerLeft)
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// A whole SVG figure of `w` × `h` pixels drawn by `f`.
pub fn svg_figure(
    w: u32,
    h: u32,
    f: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
) -> Result<String, String> {
    register_fonts();
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| format!("plot: {e:?}"))?;
        f(&root)?;
        root.present().map_err(|e| format!("plot: {e:?}"))?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn figure_renders_to_png_and_pdf() {
        let svg = svg_figure(400, 300, |a| {
            draw_loglog(
                a,
                "t",
                "run time (s)",
                "error (-)",
                &[Series { label: "x".into(), points: vec![(1.0, 0.1), (4.0, 0.025)], dashed: false }],
                &[(0.02, "target".into())],
            )
        })
        .unwrap();
        assert!(svg.contains("<svg"));
        let png = svg_to_png(&svg, 1.0).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let pdf = svg_to_pdf(&svg).unwrap();
        assert!(pdf.starts_with(b"%PDF"));
    }
}
