//! Unit tests of the commands on a tiny model (2-D spirals, d = 3, a few epochs): model-directory
//! checks, dimension and length checks, K-file checks, interruption, and that a failed command
//! writes nothing.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::OnceLock;

use clap::Parser;

use crate::cli::{execute, Cli};
use crate::model::{Model, CONFIG_FILE, META_FILE};
use crate::{Error, Result};

/// A `T`-sample planar spiral towards the origin as CSV text (`t,x,y`), with a phase `phi`.
fn spiral_csv(samples: usize, phi: f64, dims: usize) -> String {
    let mut s = String::from("t");
    for i in 0..dims {
        s.push_str(&format!(",q{}", i + 1));
    }
    s.push('\n');
    for j in 0..samples {
        let u = j as f64 / (samples - 1) as f64;
        let r = 2.0 * (1.0 - u);
        s.push_str(&format!("{}", j as f64 * 0.05));
        for i in 0..dims {
            let v = if i % 2 == 0 {
                r * (3.0 * u + phi + i as f64).cos()
            } else {
                r * (3.0 * u + phi + i as f64).sin()
            };
            s.push_str(&format!(",{v}"));
        }
        s.push('\n');
    }
    s
}

fn small_config(epochs: usize) -> String {
    small_config_latent(epochs, 6)
}

fn small_config_latent(epochs: usize, latent_dim: usize) -> String {
    let mut c = training::RunConfig::default();
    c.model.hidden = vec![12, 12];
    c.model.latent_dim = latent_dim;
    c.epochs = epochs;
    c.checkpoint_every = 5;
    c.eval.noisy_fit_draws = 2;
    c.to_toml()
}

fn run(args: &[&str]) -> Result<()> {
    run_with(args, &AtomicBool::new(false))
}

fn run_with(args: &[&str], stop: &AtomicBool) -> Result<()> {
    let mut v = vec!["kdmp"];
    v.extend_from_slice(args);
    execute(Cli::try_parse_from(v).expect("valid command line"), stop)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

struct Fixture {
    dir: tempfile::TempDir,
}

impl Fixture {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    fn model(&self) -> PathBuf {
        self.path("model")
    }
}

/// One trained tiny model shared by the tests (training is deterministic).
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let f = Fixture {
            dir: tempfile::tempdir().unwrap(),
        };
        std::fs::write(f.path("a.csv"), spiral_csv(30, 0.0, 2)).unwrap();
        std::fs::write(f.path("b.csv"), spiral_csv(30, 0.7, 2)).unwrap();
        std::fs::write(f.path("run.toml"), small_config(10)).unwrap();
        let model = f.model();
        run(&[
            "train",
            "--demos",
            s(&f.path("a.csv")),
            s(&f.path("b.csv")),
            "--config",
            s(&f.path("run.toml")),
            "--delays",
            "3",
            "--quiet",
            "--out",
            s(&model),
        ])
        .expect("tiny training runs");
        f
    })
}

/// A copy of the fixture's model directory to corrupt.
fn model_copy(name: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dst = tmp.path().join(name);
    std::fs::create_dir(&dst).unwrap();
    for e in std::fs::read_dir(fixture().model()).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
    }
    (tmp, dst)
}

#[test]
fn model_directory_has_the_documented_files_and_loads() {
    let f = fixture();
    let m = Model::load(&f.model()).unwrap();
    assert_eq!((m.meta.state_dim, m.meta.delays), (2, 3));
    assert_eq!(m.config.model.input_dim, 8);
    assert_eq!(m.meta.demos.len(), 2);
    // max |x| of the spirals is the radius 2 at u = 0 (cos 0 = 1).
    assert!(
        (m.meta.scale_factor - 2.0).abs() < 1e-12,
        "{}",
        m.meta.scale_factor
    );
    for file in [
        training::MODEL_FILE,
        training::CHECKPOINT_FILE,
        CONFIG_FILE,
        META_FILE,
    ] {
        assert!(f.model().join(file).exists(), "{file}");
    }
}

#[test]
fn fit_then_generate_round_trip() {
    let f = fixture();
    let k = f.path("fit_gen.k.json");
    run(&[
        "fit",
        "--model",
        s(&f.model()),
        "--demo",
        s(&f.path("a.csv")),
        "--out",
        s(&k),
    ])
    .unwrap();
    let kf = crate::KFile::read(&k).unwrap();
    assert_eq!(kf.latent_dim, 6);
    assert_eq!(kf.window.len(), 4);
    assert_eq!(kf.samples, 30);
    let out = f.path("gen.csv");
    run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&k),
        "--start",
        "-1.5,0.25",
        "--steps",
        "12",
        "--out",
        s(&out),
    ])
    .unwrap();
    let g = crate::input::parse_csv(&std::fs::read_to_string(&out).unwrap(), &out, None).unwrap();
    assert_eq!((g.dim(), g.len()), (2, 12));
    assert_eq!((g.x[(0, 0)], g.x[(1, 0)]), (-1.5, 0.25));
}

#[test]
fn demo_with_another_dimension_is_rejected() {
    let f = fixture();
    let p = f.path("three_d.csv");
    std::fs::write(&p, spiral_csv(30, 0.0, 3)).unwrap();
    let out = f.path("three_d.k.json");
    let e = run(&[
        "fit",
        "--model",
        s(&f.model()),
        "--demo",
        s(&p),
        "--out",
        s(&out),
    ])
    .unwrap_err();
    assert!(
        matches!(
            e,
            Error::DimMismatch {
                found: 3,
                expected: 2,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("three_d.csv"), "{e}");
    assert_eq!(e.exit_code(), 2);
    assert!(!out.exists());
}

#[test]
fn demo_shorter_than_d_plus_2_is_rejected() {
    let f = fixture();
    let p = f.path("short.csv");
    std::fs::write(&p, spiral_csv(4, 0.0, 2)).unwrap();
    let out = f.path("short.k.json");
    let e = run(&[
        "fit",
        "--model",
        s(&f.model()),
        "--demo",
        s(&p),
        "--out",
        s(&out),
    ])
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("short.csv") && msg.contains("d + 2 = 5"),
        "{msg}"
    );
    assert_eq!(e.exit_code(), 2);
    assert!(!out.exists());
    // Training refuses it too, before creating the directory.
    let dir = f.path("short_model");
    let e = run(&["train", "--demos", s(&p), "--delays", "3", "--out", s(&dir)]).unwrap_err();
    assert!(
        matches!(
            e,
            Error::TooShort {
                samples: 4,
                need: 5,
                ..
            }
        ),
        "{e}"
    );
    assert!(!dir.exists());
}

#[test]
fn bad_csv_in_train_writes_nothing() {
    let f = fixture();
    let p = f.path("ragged.csv");
    std::fs::write(&p, "t,x,y\n0,1,2\n0.1,3\n").unwrap();
    let dir = f.path("ragged_model");
    let e = run(&["train", "--demos", s(&p), "--delays", "1", "--out", s(&dir)]).unwrap_err();
    assert!(e.to_string().contains("ragged.csv: line 3"), "{e}");
    assert_eq!(e.exit_code(), 2);
    assert!(!dir.exists());
}

#[test]
fn incompatible_model_directories_are_rejected_naming_the_file() {
    // kdmp.json from a run with other delays.
    let (_t, dir) = model_copy("delays");
    let meta = std::fs::read_to_string(dir.join(META_FILE)).unwrap();
    std::fs::write(
        dir.join(META_FILE),
        meta.replace("\"delays\": 3", "\"delays\": 5"),
    )
    .unwrap();
    let e = Model::load(&dir).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains(CONFIG_FILE) && msg.contains("model.input_dim"),
        "{msg}"
    );
    assert_eq!(e.exit_code(), 2);
    // config.toml of another architecture: the weights do not match it.
    let (_t, dir) = model_copy("arch");
    let mut c = training::RunConfig::from_toml(&small_config(10)).unwrap();
    c.model.input_dim = 8;
    c.model.hidden = vec![12, 13];
    std::fs::write(dir.join(CONFIG_FILE), c.to_toml()).unwrap();
    let e = Model::load(&dir).unwrap_err();
    assert!(e.to_string().contains(training::MODEL_FILE), "{e}");
    assert_eq!(e.exit_code(), 2);
    // Another format version.
    let (_t, dir) = model_copy("format");
    let meta = std::fs::read_to_string(dir.join(META_FILE)).unwrap();
    std::fs::write(
        dir.join(META_FILE),
        meta.replace("kdmp-model-v1", "kdmp-model-v0"),
    )
    .unwrap();
    let e = Model::load(&dir).unwrap_err();
    assert!(e.to_string().contains("`format`"), "{e}");
    // Not a model directory at all.
    let empty = tempfile::tempdir().unwrap();
    let e = Model::load(empty.path()).unwrap_err();
    assert!(e.to_string().contains(META_FILE), "{e}");
    assert_eq!(e.exit_code(), 2);
    // An unknown field in config.toml.
    let (_t, dir) = model_copy("unknown");
    let text = std::fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
    std::fs::write(dir.join(CONFIG_FILE), format!("gamma = 1\n{text}")).unwrap();
    let e = Model::load(&dir).unwrap_err();
    assert!(e.to_string().contains("gamma"), "{e}");
}

#[test]
fn k_file_from_another_model_is_rejected() {
    let f = fixture();
    let k = f.path("other.k.json");
    run(&[
        "fit",
        "--model",
        s(&f.model()),
        "--demo",
        s(&f.path("b.csv")),
        "--out",
        s(&k),
    ])
    .unwrap();
    let text = std::fs::read_to_string(&k).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["scale_factor"] = serde_json::json!(3.0);
    let k2 = f.path("other2.k.json");
    std::fs::write(&k2, v.to_string()).unwrap();
    let out = f.path("other.csv");
    let e = run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&k2),
        "--out",
        s(&out),
    ])
    .unwrap_err();
    assert!(e.to_string().contains("scale_factor"), "{e}");
    assert_eq!(e.exit_code(), 2);
    assert!(!out.exists());
    let e = run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&k),
        "--start",
        "1,2,3",
        "--out",
        s(&out),
    ])
    .unwrap_err();
    assert!(e.to_string().contains("--start has 3 values"), "{e}");
    assert!(!out.exists());
}

#[test]
fn interrupted_training_leaves_a_checkpoint_and_resumes() {
    let f = fixture();
    let dir = f.path("interrupted");
    let stop = AtomicBool::new(true);
    let (a_csv, run_toml) = (f.path("a.csv"), f.path("run.toml"));
    let args = [
        "train",
        "--demos",
        s(&a_csv),
        "--config",
        s(&run_toml),
        "--delays",
        "3",
        "--quiet",
        "--out",
        s(&dir),
    ];
    let e = run_with(&args, &stop).unwrap_err();
    assert!(matches!(e, Error::Interrupted { epoch: 1, .. }), "{e}");
    assert_eq!(e.exit_code(), 130);
    assert!(dir.join(training::CHECKPOINT_FILE).exists());
    assert!(!dir.join(training::MODEL_FILE).exists());
    // fit on the unfinished directory says so.
    let e = Model::load(&dir).unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");
    // A second plain `train` refuses to overwrite; --resume finishes the run.
    assert_eq!(run(&args).unwrap_err().exit_code(), 2);
    let mut resume = args.to_vec();
    resume.push("--resume");
    run(&resume).unwrap();
    assert!(Model::load(&dir).is_ok());
}

/// A K file is used only with its model and readout: model A (6 codes, n = 2) and model B (8
/// codes) make K files of the same size 8 x 8 (A state-inclusive, B decoder), each refused by the
/// other model naming `latent_dim`; an old K file without `readout` reads as decoder.
#[test]
fn k_files_of_each_readout_only_work_with_their_model() {
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let b_model = tmp.path().join("model_b");
    let toml = tmp.path().join("b.toml");
    std::fs::write(&toml, small_config_latent(10, 8)).unwrap();
    run(&[
        "train",
        "--demos",
        s(&f.path("a.csv")),
        "--config",
        s(&toml),
        "--delays",
        "3",
        "--quiet",
        "--out",
        s(&b_model),
    ])
    .unwrap();
    let fit = |model: &Path, readout: &str, out: &Path| {
        run(&[
            "fit",
            "--model",
            s(model),
            "--demo",
            s(&f.path("b.csv")),
            "--readout",
            readout,
            "--out",
            s(out),
        ])
    };
    let a_si = tmp.path().join("a_si.k.json");
    let b_dec = tmp.path().join("b_dec.k.json");
    fit(&f.model(), "state-inclusive", &a_si).unwrap();
    fit(&b_model, "decoder", &b_dec).unwrap();
    let (ka, kb) = (
        crate::KFile::read(&a_si).unwrap(),
        crate::KFile::read(&b_dec).unwrap(),
    );
    assert_eq!(
        (ka.readout, ka.latent_dim, ka.observables()),
        (crate::ReadoutName::StateInclusive, 6, 8)
    );
    assert_eq!(
        (kb.readout, kb.latent_dim, kb.observables()),
        (crate::ReadoutName::Decoder, 8, 8)
    );
    assert_eq!(ka.k.len(), kb.k.len());
    let out = tmp.path().join("gen.csv");
    for (model, k, mine, theirs) in [(&b_model, &a_si, 6, 8), (&f.model(), &b_dec, 8, 6)] {
        let e = run(&[
            "generate",
            "--model",
            s(model),
            "--koopman",
            s(k),
            "--out",
            s(&out),
        ])
        .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(&format!("field `latent_dim` = {mine}, the model"))
                && msg.contains(&format!("has {theirs}"))
                && !msg.contains('\n'),
            "{msg}"
        );
        assert_eq!(e.exit_code(), 2);
        assert!(!out.exists());
    }
    // Each works with its own model; the state-inclusive start is the window's first sample.
    for (model, k) in [(&f.model(), &a_si), (&b_model, &b_dec)] {
        run(&[
            "generate",
            "--model",
            s(model),
            "--koopman",
            s(k),
            "--out",
            s(&out),
        ])
        .unwrap();
    }
    // A K file written before `readout` and `noisy_sigma` existed is a decoder K file.
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&b_dec).unwrap()).unwrap();
    let obj = v.as_object_mut().unwrap();
    obj.remove("readout");
    obj.remove("noisy_sigma");
    let old = tmp.path().join("old.k.json");
    std::fs::write(&old, v.to_string()).unwrap();
    let k_old = crate::KFile::read(&old).unwrap();
    assert_eq!(k_old.readout, crate::ReadoutName::Decoder);
    assert_eq!(k_old.noisy_sigma, None);
    let model = Model::load(&b_model).unwrap();
    let g_old = crate::generate(&model, &k_old, &old, None, 10).unwrap();
    let g_new = crate::generate(&model, &kb, &b_dec, None, 10).unwrap();
    assert_eq!(g_old.x, g_new.x);
}

/// The state-inclusive readout of the start window reproduces the window's first sample
/// exactly, and every later sample is the state rows of `K^s z_0`; the noisy-fit sigma defaults
/// per readout and `--noisy-sigma` overrides it.
#[test]
fn state_inclusive_generation_reads_the_state_rows() {
    let f = fixture();
    let model = Model::load(&f.model()).unwrap();
    let demo = crate::read_trajectory(&f.path("a.csv"), &crate::InputOptions::default()).unwrap();
    let opts = crate::FitOptions::default();
    assert_eq!(opts.readout, crate::ReadoutName::StateInclusive);
    assert_eq!(opts.noisy_sigma(&model), crate::STATE_INCLUSIVE_NOISY_SIGMA);
    let dec = crate::FitOptions {
        readout: crate::ReadoutName::Decoder,
        ..opts
    };
    assert_eq!(dec.noisy_sigma(&model), model.config.eval.noisy_fit_sigma);
    let given = crate::FitOptions {
        noisy_sigma: Some(0.2),
        ..dec
    };
    assert_eq!(given.settings(&model).unwrap().noisy.noisy_fit_sigma, 0.2);
    let bad = crate::FitOptions {
        noisy_sigma: Some(-1.0),
        ..opts
    };
    let e = bad.settings(&model).unwrap_err();
    assert!(e.to_string().contains("--noisy-sigma -1"), "{e}");
    assert_eq!(e.exit_code(), 2);
    let path = f.path("a.csv");
    let k = crate::fit_demo(&model, &demo, &path, 1, &opts).unwrap();
    assert_eq!(k.noisy_sigma, Some(crate::STATE_INCLUSIVE_NOISY_SIGMA));
    let g = crate::generate(&model, &k, &path, None, 7).unwrap();
    // Rolled out by hand: z_0 = [Phi(w / c); w_0 / c], x_s = c (K^s z_0)[6..8].
    let c = model.meta.scale_factor;
    let w = faer::Mat::from_fn(8, 1, |r, _| k.window[r / 2][r % 2] / c);
    let mut z = training::observables(&model.autoencoder, w.as_ref(), 2).unwrap();
    assert_eq!(z.nrows(), 8);
    let kk = k.k_used_mat();
    for s in 0..7 {
        for i in 0..2 {
            let want = c * z[(6 + i, 0)];
            let got = g.x[(i, s)];
            // Sample 0 is copied; later ones differ from this product only by summation order.
            assert!(
                (got - want).abs() <= 1e-9 * (1.0 + want.abs()),
                "sample {s}, row {i}: {got} vs {want}"
            );
        }
        z = &kk * &z;
    }
    assert_eq!((g.x[(0, 0)], g.x[(1, 0)]), (demo.x[(0, 0)], demo.x[(1, 0)]));
}

/// One cycle of a 2-D periodic motion (two harmonics), `t,q1,q2`, 32 samples.
fn cycle_csv() -> String {
    let mut s = String::from("t,q1,q2\n");
    for j in 0..32 {
        let a = std::f64::consts::TAU * j as f64 / 32.0;
        s.push_str(&format!(
            "{},{},{}\n",
            j as f64 * 0.05,
            1.2 * a.cos() + 0.3 * (2.0 * a).sin(),
            0.8 * a.sin()
        ));
    }
    s
}

#[test]
fn rhythmic_fit_generates_cycles_and_evaluates() {
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let demo = tmp.path().join("walk.csv");
    std::fs::write(&demo, cycle_csv()).unwrap();
    let kf = tmp.path().join("walk.k.json");
    run(&[
        "fit",
        "--model",
        s(&f.model()),
        "--demo",
        s(&demo),
        "--out",
        s(&kf),
        "--kind",
        "rhythmic",
    ])
    .unwrap();
    let file =
        crate::rhythmic::RhythmicFile::from_json(&std::fs::read_to_string(&kf).unwrap(), &kf)
            .unwrap();
    assert_eq!(file.primitive.cycle().unwrap().period(), 32);
    let out = tmp.path().join("walk10.csv");
    run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&kf),
        "--cycles",
        "10",
        "--out",
        s(&out),
    ])
    .unwrap();
    let traj = crate::input::read_trajectory(&out, &crate::input::InputOptions::default()).unwrap();
    assert_eq!(traj.len(), 321);
    // The last cycle is the first one (the demo's samples).
    for k in 0..32 {
        for i in 0..2 {
            assert!((traj.x[(i, 288 + k)] - traj.x[(i, k)]).abs() < 1e-9);
        }
    }
    // tau 2 and a start off the cycle.
    run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&kf),
        "--cycles",
        "1",
        "--tau",
        "2",
        "--start",
        "1.5,0.1",
        "--out",
        s(&out),
    ])
    .unwrap();
    let traj = crate::input::read_trajectory(&out, &crate::input::InputOptions::default()).unwrap();
    assert_eq!(traj.len(), 65);
    assert_eq!((traj.x[(0, 0)], traj.x[(1, 0)]), (1.5, 0.1));
    // Eval: per-cycle error and drift in the JSON.
    let json = tmp.path().join("eval.json");
    run(&[
        "eval",
        "--model",
        s(&f.model()),
        "--demos",
        s(&demo),
        "--kind",
        "rhythmic",
        "--json",
        s(&json),
    ])
    .unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let d = &v["demos"][0];
    assert_eq!(d["cycle_errors"].as_array().unwrap().len(), 10);
    assert!(d["drift_max"].as_f64().unwrap() < 1e-9);
    assert!(d["error_ratio_max"].as_f64().unwrap() <= 2.0);
    // Cycle flags on a discrete K file, and a bad amplitude: usage / input errors (exit 2).
    let dk = tmp.path().join("walk.discrete.json");
    run(&[
        "fit",
        "--model",
        s(&f.model()),
        "--demo",
        s(&demo),
        "--out",
        s(&dk),
    ])
    .unwrap();
    let e = run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&dk),
        "--cycles",
        "2",
        "--out",
        s(&out),
    ])
    .unwrap_err();
    assert_eq!(e.exit_code(), 2, "{e}");
    let e = run(&[
        "generate",
        "--model",
        s(&f.model()),
        "--koopman",
        s(&kf),
        "--amplitude",
        "-1",
        "--out",
        s(&out),
    ])
    .unwrap_err();
    assert_eq!(e.exit_code(), 2, "{e}");
}
