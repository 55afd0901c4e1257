//! PNG plots of learning curves (P and AER over iterations), drawn with plotters.
//!
//! Text is rendered with DejaVu Sans (proportional: a monospaced font spaces "0.95" as "0. 95"), embedded in the binary (`assets/`, Bitstream Vera
//! licence), so plotting needs no system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The embedded font is valid; if registration failed anyway, text would be left out.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One named curve: `(x, y)` points.
pub struct Curve<'a> {
    /// Legend label.
    pub label: &'a str,
    /// The points, in order of x.
    pub points: &'a [(f64, f64)],
    /// Which colour of the palette draws it: a figure gives one series (a method) the same
    /// index in every panel, so a colour means the same thing throughout.
    pub color: usize,
}

/// One panel of a figure.
pub struct Panel<'a> {
    /// Title over the panel.
    pub title: &'a str,
    /// Label of the y axis.
    pub y_label: &'a str,
    /// The curves drawn in it.
    pub curves: Vec<Curve<'a>>,
}

/// Draws `panels` stacked vertically into a PNG at `path` (written to a temporary file beside it,
/// then renamed, so a reader never sees a half-drawn plot).
pub fn draw_png(path: &Path, panels: &[Panel<'_>]) -> Result<(), String> {
    register_font();
    // The image encoder picks the format from the extension, so the temporary name ends in .png.
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
    let tmp = path.with_file_name(format!(".{stem}.{}.tmp.png", std::process::id()));
    let height = 360 * panels.len().max(1) as u32;
    {
        let root = BitMapBackend::new(&tmp, (900, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            draw_panel(area, panel).map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let all = panel.curves.iter().flat_map(|c| c.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1.0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc(panel.y_label)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 13))
        .draw()?;
    for curve in &panel.curves {
        let color = Palette99::pick(curve.color).to_rgba();
        chart
            .draw_series(LineSeries::new(
                curve.points.iter().copied(),
                color.stroke_width(2),
            ))?
            .label(curve.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    if panel.curves.len() > 1 || panel.curves.iter().any(|c| !c.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_png() {
        let dir = std::env::temp_dir().join(format!("cilo-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("curves.png");
        let p: Vec<(f64, f64)> = (0..20)
            .map(|i| (i as f64, (i as f64 / 10.0).tanh()))
            .collect();
        let aer: Vec<(f64, f64)> = p.iter().map(|&(x, y)| (x, 1000.0 * y)).collect();
        draw_png(
            &path,
            &[
                Panel {
                    title: "P",
                    y_label: "P",
                    curves: vec![Curve {
                        label: "cilo",
                        points: &p,
                        color: 0,
                    }],
                },
                Panel {
                    title: "AER",
                    y_label: "return",
                    curves: vec![Curve {
                        label: "cilo",
                        points: &aer,
                        color: 0,
                    }],
                },
            ],
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_curve_is_drawn_in_its_own_colour_whatever_its_place() {
        // One curve, the palette's second colour: a panel where BC is the only method must draw
        // it in BC's colour, not in the first one.
        register_font();
        let points: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, i as f64)).collect();
        let (w, h) = (300u32, 200u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.fill(&WHITE).unwrap();
            let panel = Panel {
                title: "",
                y_label: "P",
                curves: vec![Curve {
                    label: "bc",
                    points: &points,
                    color: 1,
                }],
            };
            draw_panel(&root, &panel).unwrap();
            root.present().unwrap();
        }
        let count = |c: RGBAColor| {
            let (r, g, b) = (c.0, c.1, c.2);
            buf.chunks_exact(3).filter(|p| *p == [r, g, b]).count()
        };
        assert!(
            count(Palette99::pick(1).to_rgba()) > 50,
            "the curve's own colour"
        );
        assert_eq!(
            count(Palette99::pick(0).to_rgba()),
            0,
            "not the first colour"
        );
    }
}
