//! Table 1 as rows (the stable `results.json` shape) and as Markdown, beside the paper's values.
//!
//! The Markdown ([`table1_markdown`]) opens with the paper's layout ([`PAPER_COLUMNS`], `ours
//! [paper]` over all letters), then the train / unseen split, then the variants.
//!
//! A row is `{method, letters, reconstruction, metric, mean, median, n, diverged, paper}`:
//! `method` is `aDMD`, `pEDMD-3`, `pEDMD-4` (later `DMP`), `letters` is `train`, `unseen` or `all`,
//! `reconstruction` is `single` or `noisy`, `metric` is `E_pred` or `E_lin`, and `paper` is the
//! paper's value or null. Mean and median are over the letters whose error is finite; `diverged`
//! counts the others, which are never averaged in.

use protocol::{AdmdLabel, Method, PaperMethod};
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
    /// How the method's `K` was fitted for each letter (e.g. `clean`, `noisy copies: 10,
    /// sigma 0.015, seed 7`); empty for methods without a `K` (the DMP).
    #[serde(default)]
    pub k_fit: String,
    /// Which demonstration samples the row is scored over (`all T = 100 samples`, or aDMD's
    /// paper horizon `first T - d = 80 samples`).
    #[serde(default)]
    pub horizon: String,
}

/// The paper's Table 1 (Han & Henshaw), average error per trajectory over all letters
/// (`protocol::paper_table1`, lines in the order of the private `LINES`).
pub fn paper_value(paper: PaperMethod, reconstruction: &str, metric: &str) -> Option<f64> {
    let line = LINES.iter().position(|l| *l == (reconstruction, metric))?;
    Some(protocol::paper_table1(paper)[line])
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
    method: Method,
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
                    paper: paper_row(method)
                        .filter(|_| group == "all")
                        .and_then(|p| paper_value(p, reconstruction, metric)),
                    k_fit: String::new(),
                    horizon: String::new(),
                });
            }
        }
    }
    rows
}

/// The paper's method whose values `table1.json` records beside a row of `method`: only the
/// rows the paper itself reports (the default aDMD and the clean pEDMD fits); the variants are
/// compared with their method's values in the Markdown only ([`Method::paper`]).
fn paper_row(method: Method) -> Option<PaperMethod> {
    match method {
        Method::Admd(AdmdLabel::Default)
        | Method::Pedmd {
            noisy_fit: false, ..
        } => method.paper(),
        _ => None,
    }
}

/// Which method fills a column of the paper-layout table.
type ColumnOf = fn(Method) -> bool;

/// The columns of the paper-layout table (the first table of `table1.md`), in order: header and
/// which method fills it (the first run method it accepts).
pub const PAPER_COLUMNS: [(&str, ColumnOf); 5] = [
    ("aDMD (kdmp)", |m| m == Method::Admd(AdmdLabel::Default)),
    (
        "aDMD (paper's variant: decoder, drop filter)",
        Method::is_paper_variant,
    ),
    ("pEDMD n = 3", |m| {
        m == Method::Pedmd {
            degree: 3,
            noisy_fit: false,
        }
    }),
    ("pEDMD n = 4", |m| {
        m == Method::Pedmd {
            degree: 4,
            noisy_fit: false,
        }
    }),
    ("DMP", |m| m == Method::Dmp),
];

/// The paper's (reconstruction, metric) lines, in its order.
const LINES: [(&str, &str); 4] = [
    ("single", "E_pred"),
    ("single", "E_lin"),
    ("noisy", "E_pred"),
    ("noisy", "E_lin"),
];

/// A value with 3 significant digits (exponent form below 1e-3 and from 1e4 on).
fn fmt(value: Option<f64>) -> String {
    match value {
        Some(0.0) => "0".to_string(),
        Some(v) if !v.is_finite() => format!("{v}"),
        Some(v) => {
            let exp = v.abs().log10().floor() as i32;
            if !(-3..4).contains(&exp) {
                format!("{v:.2e}")
            } else {
                format!("{v:.*}", (2 - exp).max(0) as usize)
            }
        }
        None => "-".to_string(),
    }
}

/// The methods filling [`PAPER_COLUMNS`] (`None`: not among `methods`).
fn headline_methods(methods: &[Method]) -> Vec<Option<Method>> {
    PAPER_COLUMNS
        .iter()
        .map(|(_, accepts)| methods.iter().copied().find(|&m| accepts(m)))
        .collect()
}

/// One cell: `mean` (with `/ median` if asked), `(k div.)`, then `[paper]` on all-letter cells
/// whose method the paper reports; `n/a` when the method has no such row (the DMP's E_lin),
/// `not run` when the method is absent.
fn cell(
    rows: &[Table1Row],
    method: Option<Method>,
    (reconstruction, metric): (&str, &str),
    letters: &str,
    with_median: bool,
) -> String {
    let Some(method) = method else {
        return "not run".to_string();
    };
    let name = method.to_string();
    let Some(r) = rows.iter().find(|r| {
        r.method == name
            && r.letters == letters
            && r.reconstruction == reconstruction
            && r.metric == metric
    }) else {
        return "n/a".to_string();
    };
    let mut out = fmt(r.mean);
    if with_median {
        out.push_str(&format!(" / {}", fmt(r.median)));
    }
    if r.diverged > 0 {
        out.push_str(&format!(" ({} div.)", r.diverged));
    }
    if letters == "all" {
        if let Some(p) = method
            .paper()
            .and_then(|p| paper_value(p, reconstruction, metric))
        {
            out.push_str(&format!(" [{p}]"));
        }
    }
    out
}

/// How many letters a group holds (finite + diverged of any row of it).
fn group_size(rows: &[Table1Row], letters: &str) -> usize {
    rows.iter()
        .find(|r| r.letters == letters)
        .map_or(0, |r| r.n + r.diverged)
}

/// A table of `columns` (header, method) with one line per (reconstruction, metric, group).
fn grouped_table(
    rows: &[Table1Row],
    columns: &[(String, Option<Method>)],
    groups: &[&str],
    with_median: bool,
) -> String {
    let mut out = String::from("| error |");
    if groups.len() > 1 {
        out.push_str(" letters |");
    }
    for (header, _) in columns {
        out.push_str(&format!(" {header} |"));
    }
    out.push('\n');
    out.push_str(&"|---".repeat(columns.len() + 1 + usize::from(groups.len() > 1)));
    out.push_str("|\n");
    for line in LINES {
        for &group in groups {
            out.push_str(&format!("| {}, {} |", line.1, line.0));
            if groups.len() > 1 {
                out.push_str(&format!(" {group} ({}) |", group_size(rows, group)));
            }
            for (_, method) in columns {
                out.push_str(&format!(
                    " {} |",
                    cell(rows, *method, line, group, with_median)
                ));
            }
            out.push('\n');
        }
    }
    out
}

/// Table 1 as Markdown, in three tables: the paper's layout (E_pred / E_lin x single / noisy,
/// one column per [`PAPER_COLUMNS`] method, `ours [paper]` means over all letters); the train /
/// unseen split of the same methods (mean / median); every other method (the variants: the
/// paper's horizon, the stable fits, the same-fit pEDMD rows). Then which K fit, filter and
/// samples each column uses (`methods`: every method of `rows`, in their order; `filters`:
/// (method, filter policy) pairs, may be empty) and how to read the cells.
pub fn table1_markdown(
    rows: &[Table1Row],
    methods: &[Method],
    filters: &[(Method, String)],
) -> String {
    let headline = headline_methods(methods);
    let columns: Vec<(String, Option<Method>)> = PAPER_COLUMNS
        .iter()
        .zip(&headline)
        .map(|((header, _), method)| (header.to_string(), *method))
        .collect();
    let mut variants: Vec<(String, Option<Method>)> = Vec::new();
    for &method in methods {
        if !headline.contains(&Some(method)) && !variants.iter().any(|(_, m)| *m == Some(method)) {
            variants.push((method.to_string(), Some(method)));
        }
    }
    let mut out = format!(
        "## Table 1 in the paper's layout: mean over all {} letters, `ours [paper]`\n\n",
        group_size(rows, "all")
    );
    out.push_str(&grouped_table(rows, &columns, &["all"], false));
    out.push_str(
        "\nThe paper's aDMD values stand beside both aDMD columns; it has no DMP. Its protocol \
         is unstated, so its values are not directly comparable with ours (docs/protocol.md); \
         E_lin is in each method's own observable space, so compare it within a column only. \
         Which K fit and which samples each column uses: the list after the tables.\n",
    );
    out.push_str("\n## Train / unseen letters: mean / median\n\n");
    out.push_str(&grouped_table(
        rows,
        &columns,
        &["train", "unseen", "all"],
        true,
    ));
    if !variants.is_empty() {
        out.push_str(
            "\n## Variants: mean / median\n\nEvery other row: aDMD over the paper's horizon, the \
             other aDMD readouts and filters, and pEDMD fitted as aDMD is (`[noisy fit]`, the \
             same-fit rows).\n\n",
        );
        out.push_str(&grouped_table(
            rows,
            &variants,
            &["train", "unseen", "all"],
            true,
        ));
    }
    out.push_str("\n## Which K fit, filter and samples each column uses\n\n");
    out.push_str(&column_notes(
        rows,
        columns.iter().chain(&variants),
        filters,
    ));
    out.push_str(
        "\nCells: mean (and / median) over the letters with a finite error; `(k div.)` counts \
         letters whose rollout diverged (non-finite), which are left out of both; `[v]` is the \
         paper's Table 1 value (all letters only; for a variant, that of its method: aDMD, \
         pEDMD-3 or pEDMD-4); `n/a`: the method has no such error (the DMP has no observable \
         space). Errors are sums over the scored steps.\n\
         E_lin lives in each method's own observable space (aDMD: learnt latent space; pEDMD: \
         monomials), so E_lin is not comparable across methods. Units: dataset units after the \
         protocol's per-shape scaling (docs/protocol.md).\n",
    );
    out
}

/// One line per column (header, method): its K fit, filter and scored samples.
fn column_notes<'a>(
    rows: &[Table1Row],
    columns: impl Iterator<Item = &'a (String, Option<Method>)>,
    filters: &[(Method, String)],
) -> String {
    let mut out = String::new();
    for (header, method) in columns {
        let Some(method) = *method else {
            out.push_str(&format!("- {header}: not run\n"));
            continue;
        };
        let Some(row) = rows.iter().find(|r| r.method == method.to_string()) else {
            continue;
        };
        let name = if *header == method.to_string() {
            format!("`{method}`")
        } else {
            format!("{header} (`{method}`)")
        };
        let k_fit = if row.k_fit.is_empty() {
            "none (no Koopman matrix)"
        } else {
            &row.k_fit
        };
        let filter = filters
            .iter()
            .find(|(m, _)| *m == method)
            .map_or(String::new(), |(_, f)| format!("; filter {f}"));
        let horizon = if row.horizon.is_empty() {
            String::new()
        } else {
            format!("; scored over {}", row.horizon)
        };
        out.push_str(&format!("- {name}: K fit {k_fit}{filter}{horizon}\n"));
    }
    out
}

/// The header line of the paper-layout table (the first table of `table1.md`).
pub fn paper_header() -> String {
    let mut header = String::from("| error |");
    for (column, _) in PAPER_COLUMNS {
        header.push_str(&format!(" {column} |"));
    }
    header
}

/// Checks that `md` (a `table1.md`) opens with the paper-layout table: its header is exactly
/// [`paper_header`], then the rule and the paper's four lines (E_pred / E_lin x single / noisy,
/// in its order), and every aDMD / pEDMD cell that was run reads `ours [paper]`.
///
/// # Errors
/// The first table is missing or laid out otherwise.
pub fn check_table1_layout(md: &str) -> anyhow::Result<()> {
    let lines: Vec<&str> = md
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .collect();
    let header = paper_header();
    anyhow::ensure!(
        lines.first() == Some(&header.as_str()),
        "table1.md's first table does not have the paper's columns `{header}`: {:?}",
        lines.first()
    );
    anyhow::ensure!(
        lines.len() == 2 + LINES.len(),
        "table1.md's first table has {} lines, not the paper's {}",
        lines.len().saturating_sub(2),
        LINES.len()
    );
    for (line, (reconstruction, metric)) in lines[2..].iter().zip(LINES) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
        let label = format!("{metric}, {reconstruction}");
        anyhow::ensure!(
            cells.len() == 1 + PAPER_COLUMNS.len() && cells[0] == label,
            "table1.md's first table: `{line}` is not the `{label}` line"
        );
        for (cell, (column, _)) in cells[1..5].iter().zip(PAPER_COLUMNS) {
            anyhow::ensure!(
                *cell == "not run" || (cell.ends_with(']') && cell.contains(" [")),
                "table1.md's first table: {column}, {label} is `{cell}`, not `ours [paper]`"
            );
        }
    }
    Ok(())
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
        let pedmd3 = Method::Pedmd {
            degree: 3,
            noisy_fit: false,
        };
        let rows = method_rows(pedmd3, &letters, &["train", "unseen", "all"], true);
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
        let md = table1_markdown(&rows, &[pedmd3], &[]);
        assert!(md.contains("| 2.00 [0.1961263] |"), "{md}");
        assert!(md.contains("| 5.00 / 5.00 (1 div.) [0.5516364] |"), "{md}");
    }

    /// Two letters (one training, one unseen) with errors `base`, `2 base` (noisy: `10 base`).
    fn two_letters(base: f64) -> Vec<LetterErrors> {
        [("A", true, base), ("B", false, 2.0 * base)]
            .map(|(letter, train, v)| LetterErrors {
                letter: letter.into(),
                train,
                single_pred: Some(v),
                single_lin: Some(v),
                noisy_pred: Some(10.0 * v),
                noisy_lin: Some(10.0 * v),
            })
            .to_vec()
    }

    /// The paper's aDMD variant, `aDMD[decoder, drop, sigma 0.05]`.
    const PAPER_VARIANT: Method = Method::Admd(AdmdLabel::Variant {
        readout: training::Readout::Decoder,
        stable_fit: false,
        filter: training::FilterName::Drop,
        noisy_fit_sigma: 0.05,
    });

    /// Every method `reproduce-table` writes, in its order.
    fn all_methods(with_paper_variant: bool) -> Vec<Method> {
        let pedmd = |degree, noisy_fit| Method::Pedmd { degree, noisy_fit };
        let mut methods = vec![
            Method::Admd(AdmdLabel::Default),
            Method::Admd(AdmdLabel::PaperHorizon),
            Method::Admd(AdmdLabel::Variant {
                readout: training::Readout::Decoder,
                stable_fit: true,
                filter: training::FilterName::None,
                noisy_fit_sigma: 0.05,
            }),
        ];
        if with_paper_variant {
            methods.push(PAPER_VARIANT);
        }
        methods.extend([
            pedmd(3, false),
            pedmd(4, false),
            pedmd(3, true),
            pedmd(4, true),
            Method::Dmp,
        ]);
        methods
    }

    /// Rows of every method of [`all_methods`], in its order.
    fn all_rows(with_paper_variant: bool) -> Vec<Table1Row> {
        let mut rows = Vec::new();
        for (i, method) in all_methods(with_paper_variant).into_iter().enumerate() {
            let with_lin = method.has_lin();
            rows.extend(
                method_rows(
                    method,
                    &two_letters(0.01 * (i + 1) as f64),
                    &["train", "unseen", "all"],
                    with_lin,
                )
                .into_iter()
                .map(|r| Table1Row {
                    k_fit: if with_lin {
                        format!("fit of {method}")
                    } else {
                        String::new()
                    },
                    horizon: format!("samples of {method}"),
                    ..r
                }),
            );
        }
        rows
    }

    /// The lines of the Markdown table that starts at the first line beginning with `|` after
    /// `from`, split into trimmed cells.
    fn table_after(md: &str, from: &str) -> Vec<Vec<String>> {
        md[md.find(from).expect(from)..]
            .lines()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'))
            .map(|l| {
                l.trim_matches('|')
                    .split(" | ")
                    .map(|c| c.trim().to_string())
                    .collect()
            })
            .collect()
    }

    const PAPER_HEADER: &str =
        "| error | aDMD (kdmp) | aDMD (paper's variant: decoder, drop filter) \
                                | pEDMD n = 3 | pEDMD n = 4 | DMP |";

    #[test]
    fn the_layout_check_accepts_the_rendering_and_refuses_the_old_wide_table() {
        assert_eq!(paper_header(), PAPER_HEADER);
        let md = table1_markdown(&all_rows(true), &all_methods(true), &[]);
        check_table1_layout(&md).unwrap();
        check_table1_layout(&table1_markdown(&all_rows(false), &all_methods(false), &[])).unwrap();
        let wide = "| error | aDMD (train) | aDMD (unseen) | aDMD (all) |\n|---|---|---|---|\n";
        assert!(check_table1_layout(wide).is_err());
        // A paper cell lost, or the lines reordered.
        assert!(check_table1_layout(&md.replacen(" [0.0242399]", "", 1)).is_err());
        let swapped = md.replacen("| E_lin, single |", "| E_lin, singl |", 1);
        assert!(check_table1_layout(&swapped).is_err());
    }

    #[test]
    fn the_first_table_is_the_papers_layout_with_ours_beside_the_paper() {
        let rows = all_rows(true);
        let md = table1_markdown(&rows, &all_methods(true), &[]);
        let first_table = md.lines().find(|l| l.starts_with('|')).unwrap();
        assert_eq!(first_table, PAPER_HEADER);
        let table = table_after(&md, "");
        assert_eq!(
            table.len(),
            2 + 4,
            "header, rule and the paper's four lines"
        );
        let labels: Vec<&str> = table[2..].iter().map(|l| l[0].as_str()).collect();
        assert_eq!(
            labels,
            [
                "E_pred, single",
                "E_lin, single",
                "E_pred, noisy",
                "E_lin, noisy"
            ]
        );
        let families = [
            PaperMethod::Admd,
            PaperMethod::Admd,
            PaperMethod::Pedmd3,
            PaperMethod::Pedmd4,
        ];
        // Method i of `all_rows` has mean errors 0.015 (i + 1) single and 0.15 (i + 1) noisy.
        let indices = [0, 3, 4, 5];
        for (line, (reconstruction, metric)) in table[2..].iter().zip(LINES) {
            assert_eq!(line.len(), 6, "{line:?}");
            for (col, (family, i)) in families.iter().zip(indices).enumerate() {
                let scale = if reconstruction == "single" {
                    0.015
                } else {
                    0.15
                };
                let paper = paper_value(*family, reconstruction, metric).unwrap();
                assert_eq!(
                    line[col + 1],
                    format!("{} [{paper}]", fmt(Some(scale * (i + 1) as f64))),
                    "{reconstruction} {metric}, column {}",
                    col + 1
                );
            }
            // The paper has no DMP; the DMP has no E_lin.
            let dmp = &line[5];
            if metric == "E_lin" {
                assert_eq!(dmp, "n/a");
            } else {
                assert!(!dmp.contains('[') && dmp != "n/a", "{dmp}");
            }
        }
        // The variants are not in the first table, and every method appears in the legend.
        for variant in [
            "aDMD[paper horizon]",
            "pEDMD-3[noisy fit]",
            "pEDMD-4[noisy fit]",
        ] {
            assert!(!table.iter().flatten().any(|c| c.contains(variant)));
        }
    }

    #[test]
    fn then_the_train_unseen_split_then_the_variants_then_the_notes() {
        let rows = all_rows(true);
        let filters = vec![(PAPER_VARIANT, "Drop".to_string())];
        let md = table1_markdown(&rows, &all_methods(true), &filters);
        let order = [
            "## Table 1 in the paper's layout: mean over all 2 letters",
            "## Train / unseen letters",
            "## Variants",
            "## Which K fit, filter and samples each column uses",
        ]
        .map(|h| md.find(h).unwrap_or_else(|| panic!("no {h}")));
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}");

        let split = table_after(&md, "## Train / unseen");
        assert_eq!(split[0][..2], ["error".to_string(), "letters".to_string()]);
        assert_eq!(
            split[0][2..],
            PAPER_HEADER
                .trim_matches('|')
                .split(" | ")
                .skip(1)
                .map(|c| c.trim().to_string())
                .collect::<Vec<_>>()
        );
        assert_eq!(split.len(), 2 + 4 * 3);
        // aDMD, single E_pred: training letter 0.01, unseen 0.02; mean / median.
        assert_eq!(
            split[2][..3],
            ["E_pred, single", "train (1)", "0.0100 / 0.0100"]
        );
        assert_eq!(
            split[3][..3],
            ["E_pred, single", "unseen (1)", "0.0200 / 0.0200"]
        );
        assert_eq!(
            split[4][..3],
            ["E_pred, single", "all (2)", "0.0150 / 0.0150 [0.0242399]"]
        );

        let variants = table_after(&md, "## Variants");
        assert_eq!(
            variants[0],
            [
                "error",
                "letters",
                "aDMD[paper horizon]",
                "aDMD[decoder, stable_fit, sigma 0.05]",
                "pEDMD-3[noisy fit]",
                "pEDMD-4[noisy fit]",
            ]
        );
        // A variant's all-letter cells carry its method's paper value.
        assert_eq!(variants[4][4], "0.105 / 0.105 [0.1961263]");

        let legend = &md[order[3]..];
        for method in [
            "`aDMD`",
            "`aDMD[paper horizon]`",
            "`pEDMD-3[noisy fit]`",
            "`DMP`",
        ] {
            assert!(legend.contains(method), "legend lacks {method}");
        }
        assert!(legend.contains(
            "- aDMD (paper's variant: decoder, drop filter) (`aDMD[decoder, drop, sigma 0.05]`): \
             K fit fit of aDMD[decoder, drop, sigma 0.05]; filter Drop; scored over samples of \
             aDMD[decoder, drop, sigma 0.05]\n"
        ));
        assert!(legend.contains("- `pEDMD-4[noisy fit]`: K fit fit of pEDMD-4[noisy fit]; scored over samples of pEDMD-4[noisy fit]\n"));
        assert!(legend.contains("- `DMP`: K fit none"));
    }

    #[test]
    fn a_missing_paper_variant_keeps_the_papers_columns() {
        let md = table1_markdown(&all_rows(false), &all_methods(false), &[]);
        assert_eq!(
            md.lines().find(|l| l.starts_with('|')).unwrap(),
            PAPER_HEADER
        );
        let table = table_after(&md, "");
        assert!(table[2..].iter().all(|l| l[2] == "not run"));
    }

    #[test]
    fn values_have_three_significant_digits() {
        let cases = [
            (0.0242399, "0.0242"),
            (0.00670, "0.00670"),
            (2.928e-5, "2.93e-5"),
            (0.171, "0.171"),
            (2420.2, "2420"),
            (72670.0, "7.27e4"),
            (1.0, "1.00"),
            (0.0, "0"),
        ];
        for (v, s) in cases {
            assert_eq!(fmt(Some(v)), s);
        }
        assert_eq!(fmt(None), "-");
    }
}
