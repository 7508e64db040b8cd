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
    let mut c = training::RunConfig::default();
    c.model.hidden = vec![12, 12];
    c.model.latent_dim = 6;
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
