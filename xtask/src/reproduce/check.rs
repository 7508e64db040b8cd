//! `cargo xtask check-results`: CI's check of a run's outputs.

use std::path::Path;

use anyhow::{bail, Context};

use protocol::{AdmdLabel, Method};

use crate::report::Table1Row;

/// The labelled variant scored over the paper's `N_d`-step horizon (fewer samples than `T`).
pub const PAPER_HORIZON_METHOD: Method = Method::Admd(AdmdLabel::PaperHorizon);

/// Checks that every Table 1 method (but the labelled [`PAPER_HORIZON_METHOD`]) is scored over
/// the same samples: each letter's `samples` (the demo samples its reconstruction covers, which
/// the literature metrics compare and whose last one `E` scores) equals the letter's length, and
/// the stored single reconstruction has that many points. Returns that count (`T`).
///
/// # Errors
/// A letter entry without these fields, or scored over a different number of samples.
pub fn scored_samples(results: &serde_json::Value) -> anyhow::Result<usize> {
    let letters = results["letters"]
        .as_array()
        .context("results.json has no letters")?;
    let mut count = None;
    let paper_horizon = PAPER_HORIZON_METHOD.to_string();
    for l in letters {
        let method = l["method"].as_str().unwrap_or("?");
        let name = l["letter"].as_str().unwrap_or("?");
        let original = l["original"].as_array().map_or(0, Vec::len);
        let single = l["single"].as_array().map_or(0, Vec::len);
        let samples = l["samples"]
            .as_u64()
            .with_context(|| format!("{method} {name}: no `samples` field"))?
            as usize;
        anyhow::ensure!(
            single == samples,
            "{method} {name}: the single reconstruction has {single} points but {samples} are scored"
        );
        if method == paper_horizon {
            continue;
        }
        anyhow::ensure!(
            samples == original,
            "{method} {name}: scored over {samples} samples, the demonstration has {original}"
        );
        anyhow::ensure!(
            count.is_none_or(|c| c == samples),
            "{method} {name}: scored over {samples} samples, other letters over {count:?}"
        );
        count = Some(samples);
    }
    count.context("results.json has no letter entries")
}

/// `cargo xtask check-results DIR`: CI's comparison. Fails unless every output exists,
/// `table1.md` opens with the paper's layout ([`crate::report::check_table1_layout`]), every
/// Table 1 method but the labelled paper-horizon row is scored over all of each letter's samples
/// ([`scored_samples`]), and aDMD's mean single E_pred on the training letters is below pEDMD
/// n=3's on the same letters.
pub fn check_results(dir: &Path) -> anyhow::Result<()> {
    let required = [
        "table1.md",
        "table1.json",
        "metrics.md",
        "results.json",
        "run.mcap",
        "config.toml",
        "table2_admd_single.png",
        "table2_admd_single.svg",
        "table2_admd_noisy.png",
        "table2_admd_noisy.svg",
        "table2_pedmd3_single.png",
        "table2_pedmd3_noisy.png",
        "table2_pedmd4_single.png",
        "table2_pedmd4_noisy.png",
    ];
    let missing: Vec<&str> = required
        .iter()
        .copied()
        .filter(|f| !dir.join(f).is_file())
        .collect();
    if !missing.is_empty() {
        bail!(
            "missing outputs in {}: {}",
            dir.display(),
            missing.join(", ")
        );
    }
    let text = std::fs::read_to_string(dir.join("results.json"))?;
    let results: serde_json::Value = serde_json::from_str(&text)?;
    let rows: Vec<Table1Row> = serde_json::from_value(results["table1"].clone())
        .context("results.json has no valid table1")?;
    let find = |method: Method| {
        let name = method.to_string();
        rows.iter()
            .find(|r| {
                r.method == name
                    && r.letters == "train"
                    && r.reconstruction == "single"
                    && r.metric == "E_pred"
            })
            .and_then(|r| r.mean)
            .with_context(|| {
                format!("no finite single E_pred mean for {method} on training letters")
            })
    };
    let admd = find(Method::Admd(AdmdLabel::Default))?;
    let pedmd3 = find(Method::Pedmd {
        degree: 3,
        noisy_fit: false,
    })?;
    crate::report::check_table1_layout(&std::fs::read_to_string(dir.join("table1.md"))?)?;
    println!("table1.md opens with the paper's layout");
    let samples = scored_samples(&results)?;
    println!("every Table 1 method is scored over the same {samples} samples per letter");
    let counts = crate::runlog::message_counts(&dir.join("run.mcap"))?;
    for topic in [
        "/config",
        "/train/loss",
        "/letters/trajectory",
        "/koopman/eigenvalues",
        "/tables/table1",
    ] {
        anyhow::ensure!(
            counts.get(topic).copied().unwrap_or(0) > 0,
            "run.mcap has no message on {topic}"
        );
    }
    println!("aDMD mean single E_pred on the training letters: {admd:.5}; pEDMD n=3: {pedmd3:.5}");
    if admd >= pedmd3 {
        bail!("aDMD ({admd:.5}) is not below pEDMD n=3 ({pedmd3:.5}) on the training letters");
    }
    println!("check passed: aDMD beats pEDMD n=3 on the training letters; every output is present");
    Ok(())
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    fn entry(method: &str, samples: usize, original: usize) -> serde_json::Value {
        json!({
            "method": method, "letter": "Angle", "samples": samples,
            "original": vec![[0.0, 0.0]; original], "single": vec![[0.0, 0.0]; samples],
        })
    }

    #[test]
    fn every_table1_method_must_cover_every_sample() {
        let ok = json!({ "letters": [
            entry("aDMD", 100, 100), entry("pEDMD-3", 100, 100),
            entry("pEDMD-3[noisy fit]", 100, 100), entry("DMP", 100, 100),
            entry(&PAPER_HORIZON_METHOD.to_string(), 80, 100),
        ]});
        assert_eq!(scored_samples(&ok).unwrap(), 100);
        // aDMD over the paper's 80 samples under the headline name is refused.
        let short = json!({ "letters": [entry("pEDMD-3", 100, 100), entry("aDMD", 80, 100)] });
        assert!(scored_samples(&short).is_err());
        let missing = json!({ "letters": [{ "method": "aDMD", "letter": "Angle" }] });
        assert!(scored_samples(&missing).is_err());
    }
}
