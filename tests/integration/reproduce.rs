//! The main job on a small configuration: determinism of Table 1 and the MCAP read-back.
//!
//! Runs `reproduce-table`'s pipeline in-process on 5 letters (2 training) with 30 epochs and 5
//! noisy initial conditions, twice with the same seed, into two directories.

use std::path::Path;

use xtask::config::ReproduceConfig;
use xtask::reproduce::{run, ReproduceArgs};

fn small_config() -> ReproduceConfig {
    let mut config = ReproduceConfig::default();
    config.protocol.shapes = [
        "Angle",
        "BendedLine",
        "CShape",
        "DoubleBendedLine",
        "GShape",
    ]
    .map(String::from)
    .to_vec();
    config.protocol.noisy_ics = 5;
    config.evaluation.plotted_noisy = 3;
    config.training.epochs = 30;
    config.training.checkpoint_every = 10;
    config.training.eval.noisy_fit_copies = 2;
    config
}

fn run_into(dir: &Path, config_path: &Path) {
    run(ReproduceArgs {
        quick: false,
        seed: Some(7),
        config: Some(config_path.to_path_buf()),
        out: Some(dir.to_path_buf()),
        from_checkpoint: None,
        quiet: true,
        print_config: false,
    })
    .expect("the small reproduce-table run succeeds");
}

#[test]
fn same_seed_gives_identical_table1_and_a_readable_mcap() {
    let tmp = tempfile::tempdir().unwrap();
    let config_path = tmp.path().join("small.toml");
    std::fs::write(&config_path, small_config().to_toml().unwrap()).unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run_into(&a, &config_path);
    run_into(&b, &config_path);

    let table_a = std::fs::read_to_string(a.join("table1.json")).unwrap();
    let table_b = std::fs::read_to_string(b.join("table1.json")).unwrap();
    assert_eq!(
        table_a, table_b,
        "Table 1 JSON differs between two runs with one seed"
    );

    // results.json keeps the documented row shape.
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("results.json")).unwrap()).unwrap();
    let rows = results["table1"].as_array().unwrap();
    // aDMD (the default), its paper-horizon variant, its three `admd_compare` variants, pEDMD-3/4
    // and their noisy-fit rows: 3 letter groups x 2 reconstructions x 2 metrics; DMP: E_pred only.
    assert_eq!(rows.len(), 9 * 12 + 6);
    for method in [
        "aDMD",
        "aDMD[paper horizon]",
        "pEDMD-3[noisy fit]",
        "pEDMD-4[noisy fit]",
        "aDMD[state_inclusive, stable_fit, sigma 0.015]",
        "aDMD[decoder, stable_fit, sigma 0.05]",
        "aDMD[decoder, drop, sigma 0.05]",
    ] {
        assert!(
            rows.iter().any(|r| r["method"] == method),
            "results.json lacks {method}"
        );
    }
    assert!(rows.iter().any(|r| r["method"] == "DMP"));
    // table1.md opens with the paper's layout (header, lines and `ours [paper]` cells).
    let md = std::fs::read_to_string(a.join("table1.md")).unwrap();
    xtask::report::check_table1_layout(&md).unwrap();
    for key in [
        "method",
        "letters",
        "reconstruction",
        "metric",
        "mean",
        "median",
        "n",
        "diverged",
        "paper",
        "k_fit",
        "horizon",
    ] {
        assert!(rows[0].get(key).is_some(), "table1 row lacks {key}");
    }

    // The MCAP log reads back with the mcap crate: every channel and the expected counts.
    let counts = xtask::runlog::message_counts(&a.join("run.mcap")).unwrap();
    assert_eq!(counts["/config"], 1);
    assert_eq!(counts["/train/loss"], 30);
    // Per method (5 aDMD rows, pEDMD-3, pEDMD-4 and their noisy-fit rows, DMP) and letter:
    // original + single + 3 plotted noisy.
    assert_eq!(counts["/letters/trajectory"], 10 * 5 * (1 + 1 + 3));
    // Per Koopman method and letter: eigenvalues before and after filtering (or the stable fit).
    assert_eq!(counts["/koopman/eigenvalues"], 9 * 5 * 2);
    // Every Table 1 method but the labelled paper-horizon row is scored over all T samples.
    let t = xtask::reproduce::scored_samples(&results).unwrap();
    assert_eq!(
        t,
        results["letters"][0]["original"].as_array().unwrap().len()
    );
    assert_eq!(counts["/tables/table1"], 1);
    assert_eq!(counts["/tables/metrics"], 1);
    let bytes = std::fs::read(a.join("run.mcap")).unwrap();
    // The stable fit's operators have spectral radius <= 1 (koopman-linalg's guarantee, up to the
    // eigensolver's rounding), whatever the plain fit's was.
    let mut stable_after = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.topic != "/koopman/eigenvalues" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        let method = v["method"].as_str().unwrap();
        if method.starts_with("aDMD[") && method.contains("stable_fit") && v["stage"] == "after" {
            let rho = v["spectral_radius"].as_f64().unwrap();
            assert!(rho <= 1.0 + 1e-9, "{}: stable fit rho {rho}", v["letter"]);
            stable_after += 1;
        }
    }
    // Two stable-fit rows (state-inclusive and decoder) x 5 letters.
    assert_eq!(stable_after, 2 * 5);
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a finished log has a summary");
    for channel in summary.channels.values() {
        assert_eq!(channel.message_encoding, "json");
        assert_eq!(channel.schema.as_ref().unwrap().encoding, "jsonschema");
    }

    // CI's comparison reads the same directory (the verdict depends on training length, so only
    // the output check is asserted here: a missing file is an error).
    std::fs::remove_file(a.join("metrics.md")).unwrap();
    let err = xtask::reproduce::check_results(&a).unwrap_err();
    assert!(err.to_string().contains("metrics.md"), "{err}");
}

#[test]
fn invalid_config_is_an_error_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let config_path = tmp.path().join("bad.toml");
    let text = small_config()
        .to_toml()
        .unwrap()
        .replace("[protocol]\n", "[protocol]\nsubsampling = 3\n");
    std::fs::write(&config_path, text).unwrap();
    let err = run(ReproduceArgs {
        quick: true,
        seed: None,
        config: Some(config_path),
        out: Some(tmp.path().join("out")),
        from_checkpoint: None,
        quiet: true,
        print_config: false,
    })
    .unwrap_err();
    assert!(format!("{err:#}").contains("subsampling"), "{err:#}");
    assert!(!tmp.path().join("out").join("run.mcap").exists());
}
