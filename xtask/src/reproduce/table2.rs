//! The Table 2 plots: one grid of single and one of noisy reconstructions per method.

use std::path::{Path, PathBuf};

use faer::MatRef;

use super::methods::MethodRun;
use crate::config::ReproduceConfig;
use crate::plots::{draw_grid, GridLegend, LetterPlot};

/// A method name as a file-name part: lower case, `-` dropped, every other run of
/// non-alphanumeric characters one `_` (`aDMD[decoder, drop, sigma 0.05]` ->
/// `admd_decoder_drop_sigma_0_05`; `pEDMD-3` -> `pedmd3`).
pub(super) fn plot_slug(method: &str) -> String {
    let mut slug = String::new();
    for c in method.to_lowercase().chars().filter(|&c| c != '-') {
        if c.is_ascii_alphanumeric() {
            slug.push(c);
        } else if !slug.ends_with('_') {
            slug.push('_');
        }
    }
    slug.trim_end_matches('_').to_string()
}

pub(super) fn points(m: MatRef<'_, f64>) -> Vec<(f64, f64)> {
    (0..m.ncols()).map(|j| (m[(0, j)], m[(1, j)])).collect()
}

/// Draws one method's Table 2 grids (single and noisy reconstructions), PNG and SVG each.
pub(super) fn draw_table2(
    out: &Path,
    run: &MethodRun,
    config: &ReproduceConfig,
    single_cells: &[LetterPlot],
    noisy_cells: &[LetterPlot],
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let slug = plot_slug(&run.method.to_string());
    let (png, svg) = draw_grid(
        &out.join(format!("table2_{slug}_single")),
        &format!("{}: single reconstructions", run.method),
        &GridLegend {
            original: "demo",
            curves: &["reconstruction"],
        },
        single_cells,
    )?;
    written.extend([png, svg]);
    let noisy = format!(
        "reconstructions from noisy starts (sigma {})",
        config.protocol.noise_sigma
    );
    let (png, svg) = draw_grid(
        &out.join(format!("table2_{slug}_noisy")),
        &format!(
            "{}: {} noisy reconstructions per letter",
            run.method, config.evaluation.plotted_noisy
        ),
        &GridLegend {
            original: "demo",
            curves: &[&noisy],
        },
        noisy_cells,
    )?;
    written.extend([png, svg]);
    Ok(())
}
