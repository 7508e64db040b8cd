//! The Table 1 rows of every method, the diverged letters, and `table1.md` / `table1.json`.

use std::path::{Path, PathBuf};

use protocol::LetterResult;
use serde_json::json;

use super::methods::MethodRun;
use crate::report::{method_rows, table1_markdown, LetterErrors, Table1Row};
use crate::runlog::RunLog;

pub(super) fn measured(m: &metrics::Measured) -> Option<f64> {
    match m {
        metrics::Measured::Finite(e) => Some(e.sum),
        metrics::Measured::Diverged(_) => None,
    }
}

pub(super) fn letter_errors(results: &[LetterResult], has_lin: bool) -> Vec<LetterErrors> {
    results
        .iter()
        .map(|r| LetterErrors {
            letter: r.name.clone(),
            train: r.train,
            single_pred: measured(&r.single.pred),
            single_lin: measured(&r.single.lin).filter(|_| has_lin),
            noisy_pred: measured(&r.noisy.pred),
            noisy_lin: measured(&r.noisy.lin).filter(|_| has_lin),
        })
        .collect()
}

/// The Table 1 rows of every method (train, unseen, all), labelled with its K fit and horizon.
pub(super) fn table1_rows(runs: &[MethodRun]) -> Vec<Table1Row> {
    let mut rows: Vec<Table1Row> = Vec::new();
    for run in runs {
        rows.extend(
            method_rows(
                run.method,
                &letter_errors(&run.results, run.has_lin()),
                &["train", "unseen", "all"],
                run.has_lin(),
            )
            .into_iter()
            .map(|row| Table1Row {
                k_fit: run.k_fit.clone(),
                horizon: run.horizon.clone(),
                ..row
            }),
        );
    }
    rows
}

/// The letters whose single or noisy reconstruction diverged, as `method letter: single, noisy`.
pub(super) fn diverged_letters(runs: &[MethodRun]) -> Vec<String> {
    runs.iter()
        .flat_map(|run| {
            letter_errors(&run.results, run.has_lin())
                .into_iter()
                .filter_map(move |l| {
                    let bad: Vec<&str> = [("single", l.single_pred), ("noisy", l.noisy_pred)]
                        .iter()
                        .filter(|(_, v)| v.is_none())
                        .map(|(k, _)| *k)
                        .collect();
                    (!bad.is_empty())
                        .then(|| format!("{} {}: {}", run.method, l.letter, bad.join(", ")))
                })
        })
        .collect()
}

/// Writes `table1.md` (with the diverged letters) and `table1.json`, and logs the rows.
pub(super) fn write_table1(
    out: &Path,
    runs: &[MethodRun],
    rows: &[Table1Row],
    log: &mut RunLog,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let mut md = String::from("# Table 1: errors per trajectory (kdmp protocol)\n\n");
    let methods: Vec<protocol::Method> = runs.iter().map(|r| r.method).collect();
    let filters: Vec<(protocol::Method, String)> = runs
        .iter()
        .map(|r| (r.method, format!("{:?}", r.policy)))
        .collect();
    md.push_str(&table1_markdown(rows, &methods, &filters));
    let diverged = diverged_letters(runs);
    if !diverged.is_empty() {
        md.push_str("\nDiverged (non-finite) letters:\n\n");
        for d in &diverged {
            md.push_str(&format!("- {d}\n"));
        }
    }
    let table1_md = out.join("table1.md");
    crate::atomic::write(&table1_md, &md)?;
    written.push(table1_md);
    let table1_json = out.join("table1.json");
    crate::atomic::write(&table1_json, serde_json::to_string_pretty(rows)?)?;
    written.push(table1_json);
    log.write("/tables/table1", &json!({ "rows": rows }))?;
    Ok(())
}
