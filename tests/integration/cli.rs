//! The `kdmp` command line (through `kdmp_cli::run_from_args`, the binary's entry point) on a real
//! LASA letter, end to end: train on GShape demo 1, fit demo 2 (a new demonstration) with the
//! frozen encoder (its movement primitive), generate from its own start, from a new one, and to a
//! new goal slower and at a finer rate, evaluate both demos.

use std::path::Path;

fn kdmp(args: &[&str]) -> i32 {
    let mut v = vec!["kdmp"];
    v.extend_from_slice(args);
    kdmp_cli::run_from_args(v)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read_csv(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect()
}

#[test]
fn lasa_letter_train_fit_generate_eval() {
    let lasa = lasa::Lasa::open_default().expect("the LASA dataset (fetched on first use)");
    let mat = lasa.dir().join("GShape.mat");
    let tmp = tempfile::tempdir().unwrap();
    let path = |name: &str| tmp.path().join(name);
    let defaults = training::RunConfig::default();
    let config = training::RunConfig {
        epochs: 300,
        checkpoint_every: 100,
        eval: training::EvalConfig {
            noisy_fit_copies: 3,
            ..defaults.eval
        },
        ..defaults
    };
    std::fs::write(path("run.toml"), config.to_toml()).unwrap();
    let model = path("model");
    // The protocol's preparation: every 10th sample (T = 100), d = 20 delays (the default).
    let code = kdmp(&[
        "train",
        "--demos",
        s(&mat),
        "--demo-index",
        "1",
        "--subsample",
        "10",
        "--config",
        s(&path("run.toml")),
        "--quiet",
        "--out",
        s(&model),
    ]);
    assert_eq!(code, 0);
    let k = path("gshape2.k.json");
    let code = kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&mat),
        "--demo-index",
        "2",
        "--out",
        s(&k),
    ]);
    assert_eq!(code, 0);
    let kf: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&k).unwrap()).unwrap();
    assert_eq!(kf["demo"], "GShape#2");
    assert_eq!(kf["primitive"]["samples"], 100);
    assert_eq!(
        kf["subsample"], 10,
        "fit defaults to the training subsampling"
    );

    // From the demo's own start: the whole demo, T = 100 samples near demo 2 (dataset units).
    let gen = path("gen.csv");
    assert_eq!(
        kdmp(&[
            "generate",
            "--model",
            s(&model),
            "--koopman",
            s(&k),
            "--out",
            s(&gen)
        ]),
        0
    );
    let rows = read_csv(&gen);
    assert_eq!(rows.len(), 100);
    assert!(rows
        .iter()
        .all(|r| r.len() == 3 && r.iter().all(|v| v.is_finite())));
    let shape = lasa.shape("GShape").unwrap();
    let demo = &shape.demos[1].pos;
    let mut sq = 0.0;
    for (j, r) in rows.iter().enumerate() {
        sq += (r[1] - demo[(0, 10 * j)]).powi(2) + (r[2] - demo[(1, 10 * j)]).powi(2);
    }
    let rms = (sq / (2 * rows.len()) as f64).sqrt();
    eprintln!("rms error of the generated motion: {rms}");
    // GShape spans about 40 dataset units; measured rms 2.1 after 300 epochs (seed 1).
    assert!(rms < 6.0, "rms error {rms} (dataset units)");

    // From a new start, as MCAP: first sample = the start.
    let mc = path("new.mcap");
    assert_eq!(
        kdmp(&[
            "generate",
            "--model",
            s(&model),
            "--koopman",
            s(&k),
            "--start",
            "-20,5",
            "--steps",
            "150",
            "--out",
            s(&mc),
        ]),
        0
    );
    let bytes = std::fs::read(&mc).unwrap();
    let first = mcap::MessageStream::new(&bytes)
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&first.data).unwrap();
    assert_eq!(v["x"], serde_json::json!([-20.0, 5.0]));
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 150);

    // A new start and goal, twice as slow, at twice the demo's rate, for 10 durations: the
    // expected number of samples and arrival at the new goal (within 1 % of the distance).
    let dt = kf["primitive"]["dt"].as_f64().unwrap();
    let half = format!("{}", dt / 2.0);
    let steps = 10 * 99 * 2 * 2 + 1;
    let moved = path("moved.csv");
    assert_eq!(
        kdmp(&[
            "generate",
            "--model",
            s(&model),
            "--koopman",
            s(&k),
            "--start",
            "-20,5",
            "--goal",
            "5,-3",
            "--tau",
            "2",
            "--dt",
            &half,
            "--steps",
            &steps.to_string(),
            "--out",
            s(&moved),
        ]),
        0
    );
    let rows = read_csv(&moved);
    assert_eq!(rows.len(), steps);
    assert_eq!((rows[0][1], rows[0][2]), (-20.0, 5.0));
    assert!((rows[1][0] - rows[0][0] - dt / 2.0).abs() < 1e-9);
    let last = &rows[steps - 1];
    let miss = (last[1] - 5.0).hypot(last[2] + 3.0);
    let span = 25.0f64.hypot(8.0);
    assert!(miss <= 1e-2 * span, "final distance {miss} of {span}");

    // eval: one entry per demo; demo 1 is the training demo, demo 2 is not.
    for (index, train) in [("1", true), ("2", false)] {
        let json = path(&format!("eval{index}.json"));
        let code = kdmp(&[
            "eval",
            "--model",
            s(&model),
            "--demos",
            s(&mat),
            "--demo-index",
            index,
            "--json",
            s(&json),
        ]);
        assert_eq!(code, 0);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let demos = v["demos"].as_array().unwrap();
        assert_eq!(demos.len(), 1);
        assert_eq!(demos[0]["train"], train);
        let e = demos[0]["single_pred"].as_f64().expect("finite E_pred");
        assert!(e < 10.0, "E_pred {e}");
        assert!(
            demos[0]["swept_error_area"].as_f64().is_some(),
            "planar metric"
        );
    }

    // A 7-D demo against this planar model: exit code 2, nothing written.
    let bad = path("seven.csv");
    let text: String = (0..30)
        .map(|j| format!("{}{}\n", j, ",1.0".repeat(7)))
        .collect();
    std::fs::write(&bad, format!("t,a,b,c,d,e,f,g\n{text}")).unwrap();
    let out = path("seven.k.json");
    assert_eq!(
        kdmp(&[
            "fit",
            "--model",
            s(&model),
            "--demo",
            s(&bad),
            "--out",
            s(&out)
        ]),
        2
    );
    assert!(!out.exists());
}
