//! Table 2: reconstruction plots of every letter in a grid, as PNG and SVG (plotters).
//!
//! Colours follow the paper: originals blue, reconstructed training letters green, reconstructed
//! unseen letters orange. Axes are in dataset units. A reconstruction that leaves the letter's
//! frame (a diverged rollout) is clipped to the frame, so one bad letter cannot hide the others;
//! non-finite points break the line.

use std::path::Path;
use std::sync::Once;

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;

/// One cell of the grid.
pub struct LetterPlot {
    /// Shape name.
    pub name: String,
    /// Whether the encoder was trained on this letter (green) or not (orange).
    pub train: bool,
    /// The demonstration, in dataset units.
    pub original: Vec<(f64, f64)>,
    /// Reconstructions (one for a single reconstruction, many for noisy ones).
    pub reconstructions: Vec<Vec<(f64, f64)>>,
}

/// The paper's blue for originals.
const ORIGINAL: RGBColor = RGBColor(31, 119, 180);
/// Green for reconstructed training letters.
const TRAIN: RGBColor = RGBColor(44, 160, 44);
/// Orange for reconstructed unseen letters.
const UNSEEN: RGBColor = RGBColor(255, 127, 14);

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled DejaVu font is valid; a failure here would be a packaging bug.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Draws the grid to `stem.png` and `stem.svg`; returns both paths.
pub fn draw_grid(
    stem: &Path,
    title: &str,
    letters: &[LetterPlot],
) -> anyhow::Result<(std::path::PathBuf, std::path::PathBuf)> {
    register_fonts();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let columns = 6usize;
    let rows = letters.len().div_ceil(columns).max(1);
    let size = (columns as u32 * 220, rows as u32 * 220 + 40);
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw(&root, title, letters, columns, rows)
            .with_context(|| format!("cannot draw {}", png.display()))?;
        root.present()
            .with_context(|| format!("cannot write {}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw(&root, title, letters, columns, rows)
            .with_context(|| format!("cannot draw {}", svg.display()))?;
        root.present()
            .with_context(|| format!("cannot write {}", svg.display()))?;
    }
    Ok((png, svg))
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    letters: &[LetterPlot],
    columns: usize,
    rows: usize,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (header, body) = root.split_vertically(40);
    header
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let cells = body.split_evenly((rows, columns));
    for (cell, letter) in cells.iter().zip(letters) {
        draw_letter(cell, letter)?;
    }
    Ok(())
}

fn draw_letter<DB: DrawingBackend>(
    cell: &DrawingArea<DB, Shift>,
    letter: &LetterPlot,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
    let (mut x_min, mut x_max, mut y_min, mut y_max) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &letter.original {
        x_min = x_min.min(x);
        x_max = x_max.max(x);
        y_min = y_min.min(y);
        y_max = y_max.max(y);
    }
    if x_min > x_max {
        return Ok(());
    }
    let pad_x = 0.25 * (x_max - x_min).max(1e-9);
    let pad_y = 0.25 * (y_max - y_min).max(1e-9);
    let (x_lo, x_hi, y_lo, y_hi) = (x_min - pad_x, x_max + pad_x, y_min - pad_y, y_max + pad_y);
    let colour = if letter.train { TRAIN } else { UNSEEN };
    let mut chart = ChartBuilder::on(cell)
        .caption(&letter.name, ("sans-serif", 14))
        .margin(4)
        .x_label_area_size(16)
        .y_label_area_size(28)
        .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(3)
        .y_labels(3)
        .label_style(("sans-serif", 9))
        .draw()
        .map_err(err)?;
    let clip = |(x, y): (f64, f64)| (x.clamp(x_lo, x_hi), y.clamp(y_lo, y_hi));
    let width = if letter.reconstructions.len() > 1 {
        1
    } else {
        2
    };
    for reconstruction in &letter.reconstructions {
        for segment in finite_segments(reconstruction) {
            chart
                .draw_series(LineSeries::new(
                    segment.into_iter().map(clip),
                    colour
                        .mix(if width == 1 { 0.35 } else { 1.0 })
                        .stroke_width(width),
                ))
                .map_err(err)?;
        }
    }
    chart
        .draw_series(LineSeries::new(
            letter.original.iter().copied(),
            ORIGINAL.stroke_width(2),
        ))
        .map_err(err)?;
    Ok(())
}

/// Splits a polyline at non-finite points.
fn finite_segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut segments = vec![Vec::new()];
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            segments.last_mut().expect("never empty").push((x, y));
        } else if !segments.last().expect("never empty").is_empty() {
            segments.push(Vec::new());
        }
    }
    segments.retain(|s| s.len() > 1);
    segments
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_at_non_finite_points() {
        let pts = [
            (0.0, 0.0),
            (1.0, 1.0),
            (f64::NAN, 0.0),
            (2.0, 2.0),
            (3.0, 3.0),
            (4.0, f64::INFINITY),
        ];
        let segments = finite_segments(&pts);
        assert_eq!(segments.len(), 2);
        assert_eq!(segments[1], vec![(2.0, 2.0), (3.0, 3.0)]);
    }

    #[test]
    fn draws_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("kdmp-plots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let circle: Vec<_> = (0..50)
            .map(|i| {
                let t = i as f64 / 49.0 * 6.0;
                (t.cos(), t.sin())
            })
            .collect();
        let letters = vec![
            LetterPlot {
                name: "A".into(),
                train: true,
                original: circle.clone(),
                reconstructions: vec![circle.iter().map(|(x, y)| (x * 1.1, *y)).collect()],
            },
            LetterPlot {
                name: "B".into(),
                train: false,
                original: circle.clone(),
                reconstructions: vec![circle.iter().map(|(x, y)| (x * 10.0, *y)).collect()],
            },
        ];
        let (png, svg) = draw_grid(&dir.join("grid"), "test", &letters).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        assert!(svg_text.contains("<text"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
