//! The real `kdmp` binary on synthetic 7-D joint-space demos and on a LASA letter: train -> fit ->
//! generate -> eval, bad input (exit code 2, one line, nothing written), and Ctrl-C during training.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

const BIN: &str = env!("CARGO_BIN_EXE_kdmp");
const DIMS: usize = 7;
const SAMPLES: usize = 120;
const DELAYS: usize = 5;
const DT: f64 = 0.01;

/// Demo `k` of a family of 7-D point-to-point joint motions: every joint goes from its start to
/// the common goal `g_i` along a damped oscillation, `q_i(u) = g_i + a_ki (1 - u)^2 cos(w_i u + p_ki)`,
/// `u = j / (T - 1)`.
fn joint_demo(k: usize) -> String {
    let mut s = String::from("t");
    for i in 0..DIMS {
        s.push_str(&format!(",q{}", i + 1));
    }
    s.push('\n');
    for j in 0..SAMPLES {
        let u = j as f64 / (SAMPLES - 1) as f64;
        s.push_str(&format!("{}", j as f64 * DT));
        for i in 0..DIMS {
            let g = 0.3 * i as f64 - 0.9;
            let a = 0.8 + 0.15 * k as f64 + 0.05 * i as f64;
            let w = 2.0 + 0.5 * i as f64;
            let p = 0.4 * k as f64 + 0.3 * i as f64;
            s.push_str(&format!(
                ",{}",
                g + a * (1.0 - u).powi(2) * (w * u + p).cos()
            ));
        }
        s.push('\n');
    }
    s
}

fn config_toml(epochs: usize, checkpoint_every: usize) -> String {
    let mut c = training::RunConfig::default();
    c.model.hidden = vec![32, 32];
    c.model.latent_dim = 16;
    c.epochs = epochs;
    c.checkpoint_every = checkpoint_every;
    c.eval.noisy_fit_copies = 3;
    c.to_toml()
}

fn kdmp(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .expect("the kdmp binary runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Exit code 2 and a one-line error on stderr; returns the line.
fn fails_with_2(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    err
}

struct Setup {
    dir: tempfile::TempDir,
}

impl Setup {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    fn demo(&self, k: usize) -> PathBuf {
        self.path(&format!("reach{k}.csv"))
    }
    fn model(&self) -> PathBuf {
        self.path("model")
    }
}

/// Demos 0..3 for training, demo 3 held out; one model trained through the binary.
fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let st = Setup {
            dir: tempfile::tempdir().unwrap(),
        };
        for k in 0..4 {
            std::fs::write(st.demo(k), joint_demo(k)).unwrap();
        }
        std::fs::write(st.path("run.toml"), config_toml(400, 100)).unwrap();
        let delays = DELAYS.to_string();
        ok(&kdmp(&[
            "train",
            "--demos",
            s(&st.demo(0)),
            s(&st.demo(1)),
            s(&st.demo(2)),
            "--config",
            s(&st.path("run.toml")),
            "--delays",
            &delays,
            "--quiet",
            "--out",
            s(&st.model()),
        ]));
        st
    })
}

fn read_csv(path: &Path, header_start: &str) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with(header_start), "{header}");
    lines
        .map(|l| l.split(',').map(|c| c.parse::<f64>().unwrap()).collect())
        .collect()
}

#[test]
fn help_shows_examples() {
    let top = ok(&kdmp(&["--help"]));
    assert!(top.contains("Example") && top.contains("kdmp fit"), "{top}");
    for sub in ["train", "fit", "generate", "eval"] {
        let h = ok(&kdmp(&[sub, "--help"]));
        assert!(
            h.contains("Example:") && h.contains(&format!("kdmp {sub}")),
            "{sub}: {h}"
        );
    }
}

#[test]
fn seven_d_train_fit_generate_eval() {
    let st = setup();
    // fit the held-out demo: its movement primitive from the frozen encoder.
    let k = st.path("reach3.k.json");
    let out = ok(&kdmp(&[
        "fit",
        "--model",
        s(&st.model()),
        "--demo",
        s(&st.demo(3)),
        "--out",
        s(&k),
    ]));
    for want in [
        "kept rank",
        "spectral radius",
        "eigenvalues",
        "rho_max",
        "goal",
    ] {
        assert!(out.contains(want), "{want}: {out}");
    }
    let kf: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&k).unwrap()).unwrap();
    // Goal-relative observables: 16 codes + the 7 joint values; K contracting.
    let p = &kf["primitive"];
    assert_eq!(p["k"].as_array().unwrap().len(), 23 * 23);
    assert_eq!(p["modal"]["eigenvalues"].as_array().unwrap().len(), 23);
    assert!(p["modal"]["spectral_radius"].as_f64().unwrap() < 1.0);
    assert_eq!(p["goal"].as_array().unwrap().len(), DIMS);
    assert!(out.contains("16 codes + 7 state rows"), "{out}");

    // generate from the demo's own start: the whole demo, T samples, close to it.
    let gen = st.path("reach3_gen.csv");
    ok(&kdmp(&[
        "generate",
        "--model",
        s(&st.model()),
        "--koopman",
        s(&k),
        "--out",
        s(&gen),
    ]));
    let rows = read_csv(&gen, "t,q1,");
    assert_eq!(rows.len(), SAMPLES);
    let (rms, _) = rms_vs_demo(&rows, &st.demo(3));
    eprintln!("rms error of the generated motion: {rms}");
    // The joints span about 2.6 rad (the bound of the K files before the primitive, kept);
    // measured rms 1.1e-4 with the primitive after 400 epochs (seed 1).
    assert!(rms < 0.25, "rms error of the generated motion {rms}");

    // generate from a new start as MCAP: the first sample is the start.
    let start = [0.1, -0.5, 0.0, 0.2, 0.4, 0.6, 1.0];
    let start_arg = start.map(|v| v.to_string()).join(",");
    let mcap_out = st.path("new.mcap");
    ok(&kdmp(&[
        "generate",
        "--model",
        s(&st.model()),
        "--koopman",
        s(&k),
        "--start",
        &start_arg,
        "--steps",
        "200",
        "--out",
        s(&mcap_out),
    ]));
    let bytes = std::fs::read(&mcap_out).unwrap();
    let msgs: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            assert_eq!(m.channel.topic, "/kdmp/trajectory");
            assert_eq!(m.channel.schema.as_ref().unwrap().encoding, "jsonschema");
            serde_json::from_slice(&m.data).unwrap()
        })
        .collect();
    assert_eq!(msgs.len(), 200);
    let x0: Vec<f64> = msgs[0]["x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(x0, start);
    assert!(msgs
        .iter()
        .all(|m| m["x"].as_array().unwrap().len() == DIMS));

    // eval: one entry per demo, training flags, finite errors.
    let json = st.path("eval.json");
    let table = ok(&kdmp(&[
        "eval",
        "--model",
        s(&st.model()),
        "--demos",
        s(&st.demo(0)),
        s(&st.demo(1)),
        s(&st.demo(2)),
        s(&st.demo(3)),
        "--json",
        s(&json),
    ]));
    assert!(
        table.contains("E_pred") && table.contains("reach3"),
        "{table}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let demos = v["demos"].as_array().unwrap();
    assert_eq!(demos.len(), 4);
    let train: Vec<bool> = demos
        .iter()
        .map(|d| d["train"].as_bool().unwrap())
        .collect();
    assert_eq!(train, [true, true, true, false]);
    for d in demos {
        let e = d["single_pred"].as_f64().expect("finite E_pred");
        assert!(e.is_finite() && e < 5.0, "E_pred {e}");
        assert!(d["dtw"].as_f64().is_some());
        assert!(d["swept_error_area"].is_null(), "7-D: no planar metric");
    }
}

/// The rms error (radians) of generated rows (`t,q1..q7`) against the demo's first samples, and
/// that of the trivial motion that stays at the demo's first sample.
fn rms_vs_demo(rows: &[Vec<f64>], demo: &Path) -> (f64, f64) {
    assert!(rows
        .iter()
        .all(|r| r.len() == DIMS + 1 && r.iter().all(|v| v.is_finite())));
    let demo = read_csv(demo, "t,q1,");
    assert!(rows.len() <= demo.len());
    let (mut sq, mut sq0) = (0.0, 0.0);
    for (g, d) in rows.iter().zip(&demo) {
        for i in 1..=DIMS {
            sq += (g[i] - d[i]).powi(2);
            sq0 += (demo[0][i] - d[i]).powi(2);
        }
    }
    let count = (rows.len() * DIMS) as f64;
    ((sq / count).sqrt(), (sq0 / count).sqrt())
}

/// fit -> generate (the primitive) on a training demo and the held-out one, close to each demo;
/// eval with each readout on both (the readout and its default noisy-fit sigma recorded).
#[test]
fn both_readouts_round_trip() {
    let st = setup();
    for demo in [0, 3] {
        let k = st.path(&format!("rt_{demo}.k.json"));
        ok(&kdmp(&[
            "fit",
            "--model",
            s(&st.model()),
            "--demo",
            s(&st.demo(demo)),
            "--out",
            s(&k),
        ]));
        let gen = st.path(&format!("rt_{demo}.csv"));
        ok(&kdmp(&[
            "generate",
            "--model",
            s(&st.model()),
            "--koopman",
            s(&k),
            "--out",
            s(&gen),
        ]));
        let rows = read_csv(&gen, "t,q1,");
        assert_eq!(rows.len(), SAMPLES);
        let (rms, still) = rms_vs_demo(&rows, &st.demo(demo));
        eprintln!("primitive demo {demo}: rms {rms:.4} (staying at the start: {still:.4})");
        // Bounds of the K files before the primitive, kept: under 0.1 rad (4% of the ~2.6 rad
        // joint span) and at least 5x better than the motionless baseline; measured 1e-4 on
        // both demos (staying at the start: 0.57 and 0.83).
        assert!(rms < 0.1 && rms < still / 5.0, "demo {demo}: rms {rms}");
        // The goal: the demo's last sample, reached.
        let demo_rows = read_csv(&st.demo(demo), "t,q1,");
        let (a, b) = (&rows[SAMPLES - 1], &demo_rows[SAMPLES - 1]);
        let miss = (1..=DIMS)
            .map(|i| (a[i] - b[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(miss < 0.05, "demo {demo}: final distance {miss}");
    }
    for readout in ["state-inclusive", "decoder"] {
        let json = st.path(&format!("rt_{readout}.json"));
        ok(&kdmp(&[
            "eval",
            "--model",
            s(&st.model()),
            "--demos",
            s(&st.demo(0)),
            s(&st.demo(3)),
            "--readout",
            readout,
            "--json",
            s(&json),
        ]));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["readout"], readout.replace('-', "_"));
        let sigma = if readout == "decoder" { 0.05 } else { 0.015 };
        assert_eq!(v["noisy_fit_sigma"].as_f64(), Some(sigma));
        for d in v["demos"].as_array().unwrap() {
            let e = d["single_pred"].as_f64().expect("finite E_pred");
            assert!(e.is_finite() && e < 5.0, "{readout}: E_pred {e}");
        }
    }
}

/// A hand-edited K file (sizes that do not match), a K file of another model, a K file of the
/// earlier format, or an eval flag given to fit: exit 2, one line naming the field.
#[test]
fn k_file_of_the_wrong_size_exits_2() {
    let st = setup();
    let k = st.path("size.k.json");
    ok(&kdmp(&[
        "fit",
        "--model",
        s(&st.model()),
        "--demo",
        s(&st.demo(1)),
        "--out",
        s(&k),
    ]));
    let text = std::fs::read_to_string(&k).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let gen = st.path("size.csv");
    let generate = |kfile: &Path| {
        kdmp(&[
            "generate",
            "--model",
            s(&st.model()),
            "--koopman",
            s(kfile),
            "--out",
            s(&gen),
        ])
    };
    let edited = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut w = v.clone();
        edit(&mut w["primitive"]);
        let path = st.path(name);
        std::fs::write(&path, w.to_string()).unwrap();
        fails_with_2(&generate(&path))
    };
    // K with one entry too few.
    let err = edited("short_k.k.json", &|p| {
        p["k"].as_array_mut().unwrap().pop();
    });
    assert!(
        err.contains("short_k.k.json") && err.contains("`k` holds 528 values, 529 expected"),
        "{err}"
    );
    // An encoder of another input size.
    let err = edited("encoder.k.json", &|p| {
        p["delays"] = serde_json::json!(DELAYS + 1);
    });
    assert!(err.contains("n (d + 1) = 49"), "{err}");
    // Consistent in itself, but of another model: another scale factor.
    let err = edited("other_model.k.json", &|p| {
        p["params"]["scale_factor"] = serde_json::json!(3.0);
    });
    assert!(
        err.contains("scale_factor is 3") && err.contains("another model"),
        "{err}"
    );
    // The earlier format (a bare K).
    let old = st.path("old_format.k.json");
    std::fs::write(
        &old,
        serde_json::json!({"format": "kdmp-koopman-v1", "k": [1.0]}).to_string(),
    )
    .unwrap();
    let err = fails_with_2(&generate(&old));
    assert!(err.contains("re-run `kdmp fit`"), "{err}");
    assert!(!gen.exists());
    // `kdmp eval`'s flags are refused by `kdmp fit`.
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(&st.model()),
        "--demo",
        s(&st.demo(1)),
        "--readout",
        "decoder",
        "--out",
        s(&st.path("refused.k.json")),
    ]));
    assert!(err.contains("--readout is a flag of `kdmp eval`"), "{err}");
    assert!(!st.path("refused.k.json").exists());
}

#[test]
fn bad_input_exits_2_with_one_line_and_writes_nothing() {
    let st = setup();
    let model = st.model();
    let out = st.path("bad.k.json");
    // A non-numeric cell: line and column named.
    let bad = st.path("bad_cell.csv");
    let text = joint_demo(1);
    // Replace q3 on line 7 (the header is line 1, so t = 0.05) by a word.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[6].split(',').map(String::from).collect();
    cells[3] = "oops".into();
    lines[6] = cells.join(",");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&bad),
        "--out",
        s(&out),
    ]));
    assert!(
        err.contains("bad_cell.csv") && err.contains("line 7") && err.contains("column `q3`"),
        "{err}"
    );
    // A ragged row.
    let ragged = st.path("ragged.csv");
    lines[6] = "0.05,1,2".into();
    std::fs::write(&ragged, lines.join("\n")).unwrap();
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&ragged),
        "--out",
        s(&out),
    ]));
    assert!(
        err.contains("ragged.csv") && err.contains("line 7"),
        "{err}"
    );
    // NaN.
    let nan = st.path("nan.csv");
    lines[6] = format!("0.05{}", ",NaN".repeat(DIMS));
    std::fs::write(&nan, lines.join("\n")).unwrap();
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&nan),
        "--out",
        s(&out),
    ]));
    assert!(err.contains("non-finite"), "{err}");
    // A 2-D demo against the 7-D model.
    let planar = st.path("planar.csv");
    let text: String = (0..30)
        .map(|j| format!("{},{},{}\n", j as f64 * 0.1, j, 2 * j))
        .collect();
    std::fs::write(&planar, format!("t,x,y\n{text}")).unwrap();
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&planar),
        "--out",
        s(&out),
    ]));
    assert!(
        err.contains("state dimension 2") && err.contains("7"),
        "{err}"
    );
    // Too short.
    let short: String = joint_demo(0)
        .lines()
        .take(1 + DELAYS + 1)
        .collect::<Vec<_>>()
        .join("\n");
    let short_path = st.path("short.csv");
    std::fs::write(&short_path, short).unwrap();
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&short_path),
        "--out",
        s(&out),
    ]));
    assert!(err.contains("d + 2 = 7"), "{err}");
    // An unknown MCAP channel (the generated file has /kdmp/trajectory only).
    let gen = st.path("for_channel.mcap");
    let k = st.path("for_channel.k.json");
    ok(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&st.demo(0)),
        "--out",
        s(&k),
    ]));
    ok(&kdmp(&[
        "generate",
        "--model",
        s(&model),
        "--koopman",
        s(&k),
        "--out",
        s(&gen),
    ]));
    let err = fails_with_2(&kdmp(&[
        "eval",
        "--model",
        s(&model),
        "--demos",
        s(&gen),
        "--channel",
        "/joints",
    ]));
    assert!(
        err.contains("/joints") && err.contains("/kdmp/trajectory"),
        "{err}"
    );
    // ... and the right channel reads it back as a demo.
    ok(&kdmp(&[
        "eval",
        "--model",
        s(&model),
        "--demos",
        s(&gen),
        "--channel",
        "/kdmp/trajectory",
    ]));
    // A directory that is not a model.
    let err = fails_with_2(&kdmp(&[
        "fit",
        "--model",
        s(st.dir.path()),
        "--demo",
        s(&st.demo(0)),
        "--out",
        s(&out),
    ]));
    assert!(err.contains("kdmp.json"), "{err}");
    // A clap usage error is exit code 2 too.
    assert_eq!(kdmp(&["fit", "--model", s(&model)]).status.code(), Some(2));
    assert!(!out.exists(), "a failed command wrote {}", out.display());
    // Train with a bad demo creates no directory.
    let dir = st.path("never");
    fails_with_2(&kdmp(&[
        "train",
        "--demos",
        s(&st.demo(0)),
        s(&bad),
        "--out",
        s(&dir),
    ]));
    assert!(!dir.exists());
}

/// An absurd size (`--steps 1e9`, a `tau` or `dt` near 0 or huge, so the default length or the
/// step ratio explodes) is refused at once with one line and exit code 2, before anything is
/// allocated: under a 2 GiB address-space cap (`ulimit -v`) it is the same refusal, never an
/// allocation failure or a panic, and no output file appears (CSV, MCAP and JSON alike).
#[test]
fn absurd_generate_sizes_are_refused_at_once_even_under_a_memory_cap() {
    let st = setup();
    let k = st.path("sizes.k.json");
    ok(&kdmp(&[
        "fit",
        "--model",
        s(&st.model()),
        "--demo",
        s(&st.demo(3)),
        "--out",
        s(&k),
    ]));
    let cases: [(&[&str], &str); 5] = [
        (&["--steps", "1000000000"], "MAX_GENERATE_VALUES"),
        (&["--steps", "18446744073709551615"], "MAX_GENERATE_VALUES"),
        (&["--tau", "1e-300"], "MAX_STEP_RATIO"),
        (&["--tau", "1e300"], "--steps"),
        (&["--dt", "1e-300"], "--steps"),
    ];
    let model = st.model();
    for ext in ["csv", "mcap", "json"] {
        let out = st.path(&format!("huge.{ext}"));
        for (extra, names) in cases {
            let mut args = vec!["generate", "--model", s(&model), "--koopman", s(&k)];
            args.extend_from_slice(extra);
            args.extend_from_slice(&["--out", s(&out)]);
            let started = std::time::Instant::now();
            let capped = Command::new("sh")
                .arg("-c")
                .arg("ulimit -v 2097152 && exec \"$0\" \"$@\"")
                .arg(BIN)
                .args(&args)
                .output()
                .unwrap();
            let err = fails_with_2(&capped);
            assert!(err.contains(names), "{extra:?}: {err}");
            assert!(!err.contains("panicked"), "{err}");
            assert!(
                started.elapsed().as_secs() < 10,
                "{extra:?} not refused at once"
            );
            assert!(!out.exists(), "{extra:?} wrote {}", out.display());
            let free = fails_with_2(&kdmp(&args));
            assert_eq!(free, err, "the cap changes nothing");
        }
    }
}

/// `kdmp train` of demo 0 into `dir` (a budget of a million epochs, a checkpoint every
/// `every`), spawned; returns once `dir` holds its first checkpoint.
fn spawn_long_training(st: &Setup, dir: &Path, every: usize) -> std::process::Child {
    let cfg = st.path(&format!("long-{every}.toml"));
    std::fs::write(&cfg, config_toml(1_000_000, every)).unwrap();
    let delays = DELAYS.to_string();
    let mut child = Command::new(BIN)
        .args(["train", "--demos", s(&st.demo(0)), "--config", s(&cfg)])
        .args(["--delays", &delays, "--quiet", "--out", s(dir)])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let ck = dir.join(training::CHECKPOINT_FILE);
    let started = std::time::Instant::now();
    while !ck.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("training exited before its first checkpoint: {status}");
        }
        assert!(
            started.elapsed().as_secs() < 120,
            "no checkpoint after 120 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child
}

/// `kdmp train --resume` of `dir` up to `epochs`, which must finish with the final model.
fn resume_finishes(st: &Setup, dir: &Path, every: usize, epochs: usize) {
    let cfg = st.path(&format!("long-{every}.toml"));
    let (delays, target) = (DELAYS.to_string(), epochs.to_string());
    ok(&kdmp(&[
        "train",
        "--demos",
        s(&st.demo(0)),
        "--config",
        s(&cfg),
        "--delays",
        &delays,
        "--quiet",
        "--out",
        s(dir),
        "--resume",
        "--epochs",
        &target,
    ]));
    assert!(kdmp_model::Model::load(dir).is_ok());
}

/// Sends `signal` (`INT`, `TERM`) to the training child once it has a checkpoint: exit code 130,
/// the message names the epoch, the checkpoint of that epoch loads, `--resume` finishes.
fn signal_leaves_a_resumable_checkpoint(signal: &str) {
    let st = setup();
    let dir = st.path(&format!("interrupted-{signal}"));
    let child = spawn_long_training(st, &dir, 20);
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "SIG{signal}: {err}");
    assert!(err.contains("interrupted at epoch"), "{err}");
    let ck = dir.join(training::CHECKPOINT_FILE);
    assert!(ck.exists() && !dir.join(training::MODEL_FILE).exists());
    let epoch: usize = err
        .split("interrupted at epoch ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|e| e.trim().parse().ok())
        .expect("epoch in the message");
    // The checkpoint is the one of the epoch the signal stopped (written after it, whole).
    assert_eq!(training::checkpoint::read(&ck).unwrap().epoch, epoch);
    resume_finishes(st, &dir, 20, epoch + 5);
}

#[test]
fn ctrl_c_during_training_leaves_a_checkpoint_and_resume_finishes() {
    signal_leaves_a_resumable_checkpoint("INT");
}

#[test]
fn sigterm_during_training_leaves_a_checkpoint_and_resume_finishes() {
    signal_leaves_a_resumable_checkpoint("TERM");
}

/// `kill -9` at several moments of a run that writes a checkpoint after every epoch (so most
/// kills land during a write): every file of the model directory is absent or complete (it
/// loads), the only other files are the hidden temporary names no reader opens, and `--resume`
/// continues from the last complete checkpoint and finishes.
#[test]
fn kill_9_during_training_leaves_the_last_complete_checkpoint_or_none() {
    let st = setup();
    for (round, wait_ms) in [0u64, 7, 31, 120, 350].into_iter().enumerate() {
        let dir = st.path(&format!("killed-{round}"));
        let mut child = spawn_long_training(st, &dir, 1);
        std::thread::sleep(std::time::Duration::from_millis(wait_ms));
        child.kill().unwrap(); // SIGKILL: no handler runs
        child.wait().unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        for name in &names {
            let path = dir.join(name);
            match name.as_str() {
                "checkpoint.safetensors" => {
                    let ck = training::checkpoint::read(&path);
                    assert!(ck.is_ok(), "round {round}: torn checkpoint: {ck:?}");
                }
                "kdmp.json" => {
                    let text = std::fs::read_to_string(&path).unwrap();
                    serde_json::from_str::<serde_json::Value>(&text).expect("complete kdmp.json");
                }
                "config.toml" => {
                    kdmp_model::read_run_config(&path).expect("complete config.toml");
                }
                other => assert!(
                    other.starts_with('.') && other.contains(".tmp-"),
                    "round {round}: unexpected file {other} in {names:?}"
                ),
            }
        }
        assert!(
            names.iter().any(|n| n == "checkpoint.safetensors"),
            "{names:?}"
        );
        let epoch = training::checkpoint::read(&dir.join(training::CHECKPOINT_FILE))
            .unwrap()
            .epoch;
        resume_finishes(st, &dir, 1, epoch + 3);
    }
}

/// The real binary on a LASA letter, end to end: train on GShape demo 1 (T = 100, d = 20), fit
/// demo 2 with the frozen encoder, generate from its own start, evaluate it.
#[test]
fn lasa_letter_through_the_binary() {
    let lasa = lasa::Lasa::open_default().expect("the LASA dataset (fetched on first use)");
    let mat = lasa.dir().join("GShape.mat");
    let tmp = tempfile::tempdir().unwrap();
    let path = |name: &str| tmp.path().join(name);
    std::fs::write(path("run.toml"), config_toml(300, 100)).unwrap();
    let model = path("model");
    ok(&kdmp(&[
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
    ]));
    let k = path("g2.k.json");
    let out = ok(&kdmp(&[
        "fit",
        "--model",
        s(&model),
        "--demo",
        s(&mat),
        "--demo-index",
        "2",
        "--out",
        s(&k),
    ]));
    assert!(out.contains("spectral radius"), "{out}");
    let gen = path("g2.csv");
    ok(&kdmp(&[
        "generate",
        "--model",
        s(&model),
        "--koopman",
        s(&k),
        "--out",
        s(&gen),
    ]));
    let text = std::fs::read_to_string(&gen).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 100, "T samples: the whole demo");
    let demo = &lasa.shape("GShape").unwrap().demos[1].pos;
    let mut sq = 0.0;
    for (j, r) in rows.iter().enumerate() {
        sq += (r[1] - demo[(0, 10 * j)]).powi(2) + (r[2] - demo[(1, 10 * j)]).powi(2);
    }
    let rms = (sq / (2 * rows.len()) as f64).sqrt();
    // GShape spans about 40 dataset units; a 300-epoch model generates it to a few units.
    assert!(rms < 6.0, "rms error {rms} (dataset units)");
    let json = path("eval.json");
    ok(&kdmp(&[
        "eval",
        "--model",
        s(&model),
        "--demos",
        s(&mat),
        "--demo-index",
        "2",
        "--json",
        s(&json),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["demos"].as_array().unwrap().len(), 1);
    assert!(v["demos"][0]["single_pred"].as_f64().is_some());
}
