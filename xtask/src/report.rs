//! Table 1 as rows (the stable `results.json` shape) and as Markdown, beside the paper's values.
//!
//! A row is `{method, letters, reconstruction, metric, mean, median, n, diverged, paper}`:
//! `method` is `aDMD`, `pEDMD-3`, `pEDMD-4` (later `DMP`), `letters` is `train`, `unseen` or `all`,
//! `reconstruction` is `single` or `noisy`, `metric` is `E_pred` or `E_lin`, and `paper` is the
//! paper's value or null. Mean and median are over the letters whose error is finite; `diverged`
//! counts the others, which are never averaged in.

use serde::{Deserialize, Serialize};

/// One letter's errors for one method (`None` = the rollout diverged: non-finite values).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LetterErrors {
    /// Shape name.
    pub letter: String,
    /// Whether the letter is one of the protocol's training letters.
    pub train: bool,
    /// Single-reconstruction prediction error (sum over steps of per-step MSE).
    pub single_pred: Option<f64>,
    /// Single-reconstruction linear error (in the method's own observable space).
    pub single_lin: Option<f64>,
    /// Noisy-reconstruction prediction error (mean over the noisy initial conditions).
    pub noisy_pred: Option<f64>,
    /// Noisy-reconstruction linear error.
    pub noisy_lin: Option<f64>,
}

/// One row of Table 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// `aDMD`, `pEDMD-3`, `pEDMD-4` or `DMP`.
    pub method: String,
    /// `train`, `unseen` or `all`.
    pub letters: String,
    /// `single` or `noisy`.
    pub reconstruction: String,
    /// `E_pred` or `E_lin`.
    pub metric: String,
    /// Mean over the finite letters (null when none is finite).
    pub mean: Option<f64>,
    /// Median over the finite letters.
    pub median: Option<f64>,
    /// Number of letters with a finite error.
    pub n: usize,
    /// Number of letters whose rollout diverged.
    pub diverged: usize,
    /// The paper's value for this cell, if it gives one.
    pub paper: Option<f64>,
}

/// The paper's Table 1 (Han & Henshaw), average error per trajectory over all letters.
pub fn paper_value(method: &str, reconstruction: &str, metric: &str) -> Option<f64> {
    Some(match (method, reconstruction, metric) {
        ("aDMD", "single", "E_pred") => 0.0242399,
        ("aDMD", "single", "E_lin") => 0.0681664,
        ("aDMD", "noisy", "E_pred") => 0.0561916,
        ("aDMD", "noisy", "E_lin") => 684.5577,
        ("pEDMD-3", "single", "E_pred") => 0.1961263,
        ("pEDMD-3", "single", "E_lin") => 1360.897,
        ("pEDMD-3", "noisy", "E_pred") => 0.5516364,
        ("pEDMD-3", "noisy", "E_lin") => 4082.349,
        ("pEDMD-4", "single", "E_pred") => 0.0292222,
        ("pEDMD-4", "single", "E_lin") => 5407.519,
        ("pEDMD-4", "noisy", "E_pred") => 0.0705166,
        ("pEDMD-4", "noisy", "E_lin") => 7291.988,
        _ => return None,
    })
}

/// Mean, median and counts of a set of per-letter values (`None` or non-finite = diverged), by
/// the protocol crate's aggregation (`protocol::Summary`).
pub fn summarise(values: &[Option<f64>]) -> (Option<f64>, Option<f64>, usize, usize) {
    let finite: Vec<f64> = values
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    let diverged = values.len() - finite.len();
    let s = protocol::Summary::from_values(finite, diverged);
    (s.mean, s.median, s.n, s.diverged)
}

/// Table 1 rows of one method: `groups` lists which letter groups get rows (the paper's value is
/// attached to the `all` group, the only one the paper reports).
pub fn method_rows(
    method: &str,
    letters: &[LetterErrors],
    groups: &[&str],
    with_lin: bool,
) -> Vec<Table1Row> {
    let mut rows = Vec::new();
    for reconstruction in ["single", "noisy"] {
        let metrics: &[&str] = if with_lin {
            &["E_pred", "E_lin"]
        } else {
            &["E_pred"]
        };
        for &metric in metrics {
            for &group in groups {
                let values: Vec<Option<f64>> = letters
                    .iter()
                    .filter(|l| match group {
                        "train" => l.train,
                        "unseen" => !l.train,
                        _ => true,
                    })
                    .map(|l| match (reconstruction, metric) {
                        ("single", "E_pred") => l.single_pred,
                        ("single", _) => l.single_lin,
                        ("noisy", "E_pred") => l.noisy_pred,
                        _ => l.noisy_lin,
                    })
                    .collect();
                let (mean, median, n, diverged) = summarise(&values);
                rows.push(Table1Row {
                    method: method.to_string(),
                    letters: group.to_string(),
                    reconstruction: reconstruction.to_string(),
                    metric: metric.to_string(),
                    mean,
                    median,
                    n,
                    diverged,
                    paper: if group == "all" {
                        paper_value(method, reconstruction, metric)
                    } else {
                        None
                    },
                });
            }
        }
    }
    rows
}

fn fmt(value: Option<f64>) -> String {
    match value {
        Some(v) if v.abs() >= 1e4 || (v != 0.0 && v.abs() < 1e-3) => format!("{v:.3e}"),
        Some(v) => format!("{v:.4}"),
        None => "-".to_string(),
    }
}

/// Table 1 as Markdown: one line per (reconstruction, metric), one column per (method, letters).
pub fn table1_markdown(rows: &[Table1Row]) -> String {
    let mut columns: Vec<(String, String)> = Vec::new();
    for row in rows {
        let key = (row.method.clone(), row.letters.clone());
        if !columns.contains(&key) {
            columns.push(key);
        }
    }
    let mut out = String::new();
    out.push_str("| error | ");
    for (method, letters) in &columns {
        out.push_str(&format!("{method} ({letters}) | "));
    }
    out.push('\n');
    out.push_str(&"|---".repeat(columns.len() + 1));
    out.push_str("|\n");
    for reconstruction in ["single", "noisy"] {
        for metric in ["E_pred", "E_lin"] {
            out.push_str(&format!("| {metric}, {reconstruction} | "));
            for (method, letters) in &columns {
                let cell = rows.iter().find(|r| {
                    &r.method == method
                        && &r.letters == letters
                        && r.reconstruction == reconstruction
                        && r.metric == metric
                });
                match cell {
                    Some(r) => {
                        out.push_str(&format!("{} / {}", fmt(r.mean), fmt(r.median)));
                        if r.diverged > 0 {
                            out.push_str(&format!(" ({} div.)", r.diverged));
                        }
                        if let Some(p) = r.paper {
                            out.push_str(&format!(" [paper {}]", fmt(Some(p))));
                        }
                    }
                    None => out.push_str("n/a"),
                }
                out.push_str(" | ");
            }
            out.push('\n');
        }
    }
    out.push_str(
        "\nCells: mean / median over letters with a finite error; `(k div.)` counts letters whose \
         rollout diverged (non-finite), which are left out of both; `[paper v]` is the paper's \
         Table 1 value (all letters, its own unstated protocol: not directly comparable).\n\
         E_lin lives in each method's own observable space (aDMD: learnt latent space; pEDMD: \
         monomials), so E_lin is not comparable across methods. Units: dataset units after the \
         protocol's per-shape scaling (docs/protocol.md).\n",
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_leaves_out_diverged_letters() {
        let (mean, median, n, diverged) =
            summarise(&[Some(1.0), None, Some(3.0), Some(f64::NAN), Some(2.0)]);
        assert_eq!((mean, median, n, diverged), (Some(2.0), Some(2.0), 3, 2));
        assert_eq!(summarise(&[None]), (None, None, 0, 1));
        assert_eq!(summarise(&[Some(1.0), Some(2.0)]).1, Some(1.5));
    }

    #[test]
    fn rows_carry_the_paper_value_on_all_letters_only() {
        let letters = vec![
            LetterErrors {
                letter: "A".into(),
                train: true,
                single_pred: Some(1.0),
                single_lin: Some(2.0),
                noisy_pred: None,
                noisy_lin: Some(4.0),
            },
            LetterErrors {
                letter: "B".into(),
                train: false,
                single_pred: Some(3.0),
                single_lin: Some(2.0),
                noisy_pred: Some(5.0),
                noisy_lin: Some(4.0),
            },
        ];
        let rows = method_rows("pEDMD-3", &letters, &["train", "unseen", "all"], true);
        assert_eq!(rows.len(), 12);
        let all_single = rows
            .iter()
            .find(|r| r.letters == "all" && r.reconstruction == "single" && r.metric == "E_pred")
            .unwrap();
        assert_eq!(all_single.mean, Some(2.0));
        assert_eq!(all_single.paper, Some(0.1961263));
        let noisy_train = rows
            .iter()
            .find(|r| r.letters == "train" && r.reconstruction == "noisy" && r.metric == "E_pred")
            .unwrap();
        assert_eq!(
            (noisy_train.n, noisy_train.diverged, noisy_train.paper),
            (0, 1, None)
        );
        let md = table1_markdown(&rows);
        assert!(md.contains("pEDMD-3 (all)"));
        assert!(md.contains("[paper 0.1961]"));
        assert!(md.contains("1 div."));
    }
}
