//! `cargo xtask pedmd-table`: the polynomial eDMD rows of the paper's Table 1 under the pinned
//! protocol (`docs/protocol.md`), printed as Markdown beside the paper's values.
//!
//! Runs pEDMD of degree 3 and 4 on the 26 single-stroke letters (each fitted on itself), with
//! `FilterPolicy::None` (no eigenmode filtering: the paper does not say whether it filtered its
//! pEDMD baseline). Prints E_pred and E_lin (sum over steps, the paper's definition) for the
//! single and the noisy reconstructions: mean and median over the finite letters, their number
//! and the diverged count, then every divergence per letter. With `out_dir`, also writes
//! `pedmd_table.md` and `pedmd_letters.json` (per-letter values) there.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use koopman_linalg::FilterPolicy;
use metrics::Measured;
use protocol::{
    diverged_letters, evaluate_pedmd, paper_table1, Group, LetterResult, PaperMethod,
    ProtocolParams, Quantity, Stat, Summary,
};

fn fmt(v: Option<f64>) -> String {
    match v {
        Some(x) if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) => format!("{x:.4e}"),
        Some(x) => {
            // 7 significant digits, as the paper prints.
            let digits = x.abs().log10().floor() as i32;
            let prec = (6 - digits).clamp(0, 9) as usize;
            format!("{x:.prec$}")
        }
        None => "n/a".to_owned(),
    }
}

/// Builds the Markdown report for the given per-degree results.
pub fn render(results: &[(usize, Vec<LetterResult>)], policy: FilterPolicy) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## Polynomial eDMD under the kdmp protocol (docs/protocol.md)\n\n\
         26 single-stroke LASA letters, demo 1, T = 100, scaled by max |pos| over the 7 demos, \
         pinv RelTol(1e-10), 100 noisy ICs (sigma 0.05, truncated at 2 sigma), filter policy \
         `{policy:?}`. E = sum over steps of the per-step MSE (paper's appendix). Mean and median \
         over the finite letters; n = finite letters; diverged letters are counted, never averaged.\n\n\
         E_lin is measured in each method's own observable space (pEDMD: the monomials; aDMD: its \
         learned latent space), so E_lin is not comparable across methods or across degrees. The \
         paper's protocol is unstated, so its absolute numbers are not directly comparable.\n"
    );
    let _ = writeln!(
        s,
        "| method | quantity | mean | median | n | diverged | paper (Table 1) | paper aDMD |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for (degree, rs) in results {
        let paper = PaperMethod::pedmd(*degree).map(paper_table1);
        for (qi, q) in Quantity::ALL.iter().enumerate() {
            let sm = Summary::of(rs, Group::All, *q, Stat::Sum);
            let _ = writeln!(
                s,
                "| pEDMD n={degree} | {} | {} | {} | {} | {} | {} | {} |",
                q.label(),
                fmt(sm.mean),
                fmt(sm.median),
                sm.n,
                sm.diverged,
                fmt(paper.map(|p| p[qi])),
                fmt(Some(paper_table1(PaperMethod::Admd)[qi])),
            );
        }
    }
    let _ = writeln!(
        s,
        "\n### Train (7) / unseen (19) split, single E_pred (pEDMD fits each letter on itself)\n"
    );
    let _ = writeln!(s, "| method | group | mean | median | n | diverged |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for (degree, rs) in results {
        for g in [Group::Train, Group::Unseen] {
            let sm = Summary::of(rs, g, Quantity::SinglePred, Stat::Sum);
            let _ = writeln!(
                s,
                "| pEDMD n={degree} | {} | {} | {} | {} | {} |",
                g.label(),
                fmt(sm.mean),
                fmt(sm.median),
                sm.n,
                sm.diverged
            );
        }
    }
    let _ = writeln!(s, "\n### Divergences per letter\n");
    let mut any = false;
    for (degree, rs) in results {
        for q in Quantity::ALL {
            for (name, d) in diverged_letters(rs, q) {
                any = true;
                let _ = writeln!(
                    s,
                    "- pEDMD n={degree}, {}: {name}: {:?} from step {}, {}/{} reconstructions diverged",
                    q.label(),
                    d.kind,
                    d.first_step,
                    d.diverged,
                    d.total
                );
            }
        }
    }
    if !any {
        let _ = writeln!(s, "none");
    }
    s
}

fn letters_json(results: &[(usize, Vec<LetterResult>)]) -> serde_json::Value {
    let m = |v: Measured| match v {
        Measured::Finite(e) => serde_json::json!({"sum": e.sum, "mean": e.mean, "steps": e.steps}),
        Measured::Diverged(d) => serde_json::json!({
            "diverged": format!("{:?}", d.kind), "first_step": d.first_step,
            "count": d.diverged, "total": d.total,
        }),
    };
    serde_json::Value::Array(
        results
            .iter()
            .flat_map(|(degree, rs)| {
                rs.iter().map(move |r| {
                    serde_json::json!({
                        "method": format!("pedmd{degree}"), "letter": r.name, "train": r.train,
                        "rank": r.rank, "observables": r.observables,
                        "single": {"pred": m(r.single.pred), "lin": m(r.single.lin)},
                        "noisy": {"pred": m(r.noisy.pred), "lin": m(r.noisy.lin)},
                        "literature_dataset_units": r.literature.map(|l| serde_json::json!({
                            "dtw": l.dtw, "swept_error_area": l.swept_error_area,
                            "velocity_rmse": l.velocity_rmse, "final_point_error": l.final_point_error,
                        })),
                    })
                })
            })
            .collect(),
    )
}

/// Runs the pEDMD table under the default protocol, prints it, and with `out_dir` writes
/// `pedmd_table.md` and `pedmd_letters.json` there.
///
/// # Errors
/// Data loading, protocol or evaluation failures, and I/O errors writing `out_dir`.
pub fn run(out_dir: Option<PathBuf>) -> anyhow::Result<()> {
    let lasa = lasa::Lasa::open_default().context("opening the LASA dataset")?;
    let shapes = lasa
        .single_stroke()
        .context("reading the single-stroke shapes")?;
    let protocol = ProtocolParams::default().check()?;
    let letters = protocol.prepare(&shapes)?;
    let policy = FilterPolicy::None;
    let mut results = Vec::new();
    for degree in [3, 4] {
        let rs = evaluate_pedmd(&protocol, &letters, degree, policy)
            .with_context(|| format!("pEDMD degree {degree}"))?;
        results.push((degree, rs));
    }
    let report = render(&results, policy);
    println!("{report}");
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let md = dir.join("pedmd_table.md");
        crate::atomic::write(&md, &report).with_context(|| format!("writing {}", md.display()))?;
        let js = dir.join("pedmd_letters.json");
        crate::atomic::write(&js, serde_json::to_string_pretty(&letters_json(&results))?)
            .with_context(|| format!("writing {}", js.display()))?;
    }
    Ok(())
}
