//! The run's outputs: `results.json`, `metrics.md`, and the per-letter entries and run-log records.

use std::path::{Path, PathBuf};

use faer::{Mat, MatRef};
use protocol::Letter;
use serde_json::json;

use super::methods::MethodRun;
use super::table1::{letter_errors, table1_rows, write_table1};
use super::table2::{draw_table2, points};
use crate::config::ReproduceConfig;
use crate::plots::LetterPlot;
use crate::runlog::RunLog;
use crate::workspace::git_revision;

/// Writes every output of the run (Table 1, the literature metrics, Table 2 and the per-letter
/// results) and logs them; returns the files written.
pub(super) fn write_outputs(
    out: &Path,
    letters: &[Letter],
    runs: &[MethodRun],
    config: &ReproduceConfig,
    log: &mut RunLog,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let rows = table1_rows(runs);
    write_table1(out, runs, &rows, log, &mut written)?;
    let metrics_rows = write_metrics(out, runs, log, &mut written)?;
    let mut per_letter = Vec::new();
    for run in runs {
        per_letter.extend(write_letters(out, letters, run, config, log, &mut written)?);
    }
    let results = out.join("results.json");
    crate::atomic::write(
        &results,
        serde_json::to_string_pretty(&json!({
            "git_revision": git_revision(),
            "config": serde_json::to_value(config)?,
            "table1": rows,
            "metrics": metrics_rows,
            "letters": per_letter,
        }))?,
    )?;
    written.push(results);
    Ok(written)
}

/// Writes `metrics.md` (the literature metrics of every method and letter group) and logs them;
/// returns the rows for `results.json`.
pub(super) fn write_metrics(
    out: &Path,
    runs: &[MethodRun],
    log: &mut RunLog,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<Vec<serde_json::Value>> {
    let mut metrics_rows = Vec::new();
    let mut mmd = String::from(
        "# LASA literature metrics (single reconstruction, dataset units)\n\n\
         Mean (median) over letters with a finite reconstruction.\n\n\
         | method | letters | DTW | swept error area | velocity RMSE | final-point error | n |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for run in runs {
        for group in ["train", "unseen", "all"] {
            let (line, row) = metrics_row(run, group);
            mmd.push_str(&line);
            metrics_rows.push(row);
        }
    }
    mmd.push_str("\nSamples compared with the demonstration (`metrics::LiteratureMetrics`; the final point is the last of them):\n\n");
    for run in runs {
        mmd.push_str(&format!("- {}: {}\n", run.method, run.horizon));
    }
    let metrics_md = out.join("metrics.md");
    crate::atomic::write(&metrics_md, mmd)?;
    written.push(metrics_md);
    log.write("/tables/metrics", &json!({ "rows": metrics_rows }))?;
    Ok(metrics_rows)
}

/// One method's literature metrics over one letter group (`train`, `unseen` or `all`): the
/// `metrics.md` line and the `results.json` row.
pub(super) fn metrics_row(run: &MethodRun, group: &str) -> (String, serde_json::Value) {
    let lits: Vec<&metrics::LiteratureMetrics> = run
        .results
        .iter()
        .filter(|r| match group {
            "train" => r.train,
            "unseen" => !r.train,
            _ => true,
        })
        .filter_map(|r| r.literature.as_ref())
        .collect();
    let stat = |f: &dyn Fn(&metrics::LiteratureMetrics) -> f64| {
        let values: Vec<Option<f64>> = lits.iter().map(|l| Some(f(l))).collect();
        crate::report::summarise(&values)
    };
    let dtw = stat(&|l| l.dtw);
    let swept = stat(&|l| l.swept_error_area);
    let vel = stat(&|l| l.velocity_rmse);
    let fin = stat(&|l| l.final_point_error);
    let cell = |s: (Option<f64>, Option<f64>, usize, usize)| match (s.0, s.1) {
        (Some(a), Some(b)) => format!("{a:.4} ({b:.4})"),
        _ => "-".to_string(),
    };
    let line = format!(
        "| {} | {group} | {} | {} | {} | {} | {} |\n",
        run.method,
        cell(dtw),
        cell(swept),
        cell(vel),
        cell(fin),
        lits.len()
    );
    let row = json!({
        "method": run.method.to_string(), "letters": group, "n": lits.len(),
        "dtw": {"mean": dtw.0, "median": dtw.1},
        "swept_error_area": {"mean": swept.0, "median": swept.1},
        "velocity_rmse": {"mean": vel.0, "median": vel.1},
        "final_point_error": {"mean": fin.0, "median": fin.1},
    });
    (line, row)
}

/// One method's letters: logs their trajectories and eigenvalues, draws its Table 2 grids and
/// returns their `results.json` entries.
pub(super) fn write_letters(
    out: &Path,
    letters: &[Letter],
    run: &MethodRun,
    config: &ReproduceConfig,
    log: &mut RunLog,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<Vec<serde_json::Value>> {
    let mut per_letter = Vec::new();
    let mut single_cells = Vec::new();
    let mut noisy_cells = Vec::new();
    for (i, letter) in letters.iter().enumerate() {
        let original = letter.traj_dataset_units();
        let single = letter.scaling.invert(run.single[i].as_ref());
        let noisy: Vec<Mat<f64>> = run.noisy[i]
            .iter()
            .map(|m| letter.scaling.invert(m.as_ref()))
            .collect();
        log_trajectories(log, run, letter, original.as_ref(), single.as_ref(), &noisy)?;
        let (before, after) = &run.eigenvalues[i];
        log_eigenvalues(log, run, letter, before, after)?;
        let r = &run.results[i];
        per_letter.push(json!({
            "method": run.method.to_string(),
            "letter": letter.name,
            "train": letter.train,
            "scale": letter.scaling.factor,
            "rank": r.rank,
            "observables": r.observables,
            "n_filtered": r.n_filtered,
            "samples": r.samples,
            "errors": serde_json::to_value(&letter_errors(std::slice::from_ref(r), run.has_lin())[0])?,
            "literature": r.literature.as_ref().map(|l| json!({
                "dtw": l.dtw, "swept_error_area": l.swept_error_area,
                "velocity_rmse": l.velocity_rmse, "final_point_error": l.final_point_error,
            })),
            "eigenvalues_before": before.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "eigenvalues_after": after.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "original": points(original.as_ref()),
            "single": points(single.as_ref()),
            "noisy": noisy.iter().map(|m| points(m.as_ref())).collect::<Vec<_>>(),
        }));
        single_cells.push(LetterPlot {
            name: letter.name.clone(),
            train: letter.train,
            original: points(original.as_ref()),
            reconstructions: vec![points(single.as_ref())],
        });
        noisy_cells.push(LetterPlot {
            name: letter.name.clone(),
            train: letter.train,
            original: points(original.as_ref()),
            reconstructions: noisy.iter().map(|m| points(m.as_ref())).collect(),
        });
    }
    draw_table2(out, run, config, &single_cells, &noisy_cells, written)?;
    Ok(per_letter)
}

/// Logs one letter's demonstration and its single and noisy reconstructions (dataset units).
pub(super) fn log_trajectories(
    log: &mut RunLog,
    run: &MethodRun,
    letter: &Letter,
    original: MatRef<'_, f64>,
    single: MatRef<'_, f64>,
    noisy: &[Mat<f64>],
) -> anyhow::Result<()> {
    let method = run.method.to_string();
    log.trajectory(&method, &letter.name, letter.train, "original", 0, original)?;
    log.trajectory(&method, &letter.name, letter.train, "single", 0, single)?;
    for (j, m) in noisy.iter().enumerate() {
        log.trajectory(&method, &letter.name, letter.train, "noisy", j, m.as_ref())?;
    }
    Ok(())
}

/// Logs one letter's Koopman eigenvalues before and after the filter (none when empty).
pub(super) fn log_eigenvalues(
    log: &mut RunLog,
    run: &MethodRun,
    letter: &Letter,
    before: &[faer::c64],
    after: &[faer::c64],
) -> anyhow::Result<()> {
    for (stage, values) in [("before", before), ("after", after)] {
        if values.is_empty() {
            continue;
        }
        let abs: Vec<f64> = values.iter().map(|z| z.norm()).collect();
        log.write(
            "/koopman/eigenvalues",
            &json!({
                "method": run.method.to_string(), "letter": letter.name, "stage": stage,
                "policy": format!("{:?}", run.policy),
                "re": values.iter().map(|z| z.re).collect::<Vec<_>>(),
                "im": values.iter().map(|z| z.im).collect::<Vec<_>>(),
                "spectral_radius": abs.iter().copied().fold(0.0, f64::max),
                "abs": abs,
            }),
        )?;
    }
    Ok(())
}
