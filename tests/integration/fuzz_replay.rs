//! Deterministic replay of the fuzz seeds on stable: every file of `fuzz/seeds/<target>/` (the
//! hand-made seeds and the inputs of the crashes the fuzzer found) goes through the reader of
//! its fuzz target, called exactly as `fuzz/fuzz_targets/<target>.rs` calls it, and must return
//! (`Ok` or a typed error; a panic fails the test, naming the file) within [`REPLAY_BOUND`].
//! So a regression of any reader on any committed input fails `cargo test --workspace`, with no
//! nightly toolchain and no libFuzzer (the fuzz crate stays outside the workspace).
//!
//! The seeds are written by [`write_fuzz_seeds`] (ignored; run it to regenerate them:
//! `cargo test --workspace --test integration -- --ignored write_fuzz_seeds`); the crash inputs
//! are added by hand as `crash-*` files, each also rebuilt in a unit test beside its reader.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use kdmp_cli::input::{parse_trajectory, InputOptions};

/// Longest a reader may take on one seed (libFuzzer's `-timeout=1` of the fuzz runs; the
/// replay's inputs are a few kilobytes and take well under a millisecond each).
const REPLAY_BOUND: Duration = Duration::from_secs(1);

/// A fuzz target's body: the reader calls of `fuzz/fuzz_targets/<name>.rs`.
type Target = fn(&[u8]);

/// Named seed files of one target: `seed-<name>` and its bytes.
type Seeds = Vec<(&'static str, Vec<u8>)>;

fn parse_mat(data: &[u8]) {
    let _ = lasa::parse_mat(data, "fuzz.mat");
}

fn csv(data: &[u8]) {
    let path = Path::new("fuzz.csv");
    let _ = parse_trajectory(data, path, &InputOptions::default());
    let with_dt = InputOptions {
        dt: Some(0.01),
        ..InputOptions::default()
    };
    let _ = parse_trajectory(data, path, &with_dt);
}

fn mcap(data: &[u8]) {
    let path = Path::new("fuzz.mcap");
    for time_field in ["t", "log_time"] {
        let options = InputOptions {
            channel: Some("/demo".into()),
            time_field: time_field.into(),
            ..InputOptions::default()
        };
        let _ = parse_trajectory(data, path, &options);
    }
}

fn kfile(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = kdmp_model::KFile::from_json(text, Path::new("fuzz.json"));
    }
}

fn model_meta(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = kdmp_model::ModelMeta::from_json(text, Path::new("fuzz-model"));
    }
}

fn model_config(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = training::RunConfig::from_toml(text).and_then(|c| c.check());
    }
}

fn model_safetensors(data: &[u8]) {
    let path = Path::new("fuzz.safetensors");
    if let Ok(file) = autoencoder::store::from_safetensors_bytes(data, path) {
        let _ = autoencoder::Autoencoder::from_st_file(&file, path);
    }
}

fn mocap_clip(data: &[u8]) {
    let options = mocap::ParseOptions::default();
    if let Ok(clip) = mocap::parse_clip(data, "fuzz.txt", &options) {
        let _ = clip.dt(mocap::DEFAULT_DT_REL_TOLERANCE);
        let _ = mocap::to_joint_space(&clip, &mocap::ConvertOptions::with_root());
    }
}

/// Every fuzz target, by its name in `fuzz/Cargo.toml`.
const TARGETS: &[(&str, Target)] = &[
    ("parse_mat", parse_mat),
    ("csv", csv),
    ("mcap", mcap),
    ("kfile", kfile),
    ("model_meta", model_meta),
    ("model_config", model_config),
    ("model_safetensors", model_safetensors),
    ("mocap_clip", mocap_clip),
];

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

fn seed_files(target: &str) -> Vec<PathBuf> {
    let dir = fuzz_dir().join("seeds").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_fuzz_seed_replays_through_its_reader_without_a_panic_within_the_bound() {
    let mut total = 0;
    for &(target, run) in TARGETS {
        let files = seed_files(target);
        assert!(files.len() >= 3, "fuzz/seeds/{target}: fewer than 3 seeds");
        for file in files {
            let data = std::fs::read(&file).unwrap();
            let start = Instant::now();
            let outcome = catch_unwind(AssertUnwindSafe(|| run(&data)));
            let took = start.elapsed();
            assert!(outcome.is_ok(), "{target}: {} panicked", file.display());
            assert!(
                took < REPLAY_BOUND,
                "{target}: {} took {took:?} (bound {REPLAY_BOUND:?})",
                file.display()
            );
            total += 1;
        }
    }
    assert!(total >= 3 * TARGETS.len());
}

#[test]
fn the_replay_covers_every_fuzz_target() {
    let manifest = std::fs::read_to_string(fuzz_dir().join("Cargo.toml")).unwrap();
    let declared: Vec<&str> = manifest
        .split("[[bin]]")
        .skip(1)
        .filter_map(|bin| {
            let line = bin.lines().find(|l| l.trim_start().starts_with("name"))?;
            line.split('"').nth(1)
        })
        .collect();
    let replayed: Vec<&str> = TARGETS.iter().map(|t| t.0).collect();
    assert_eq!(declared, replayed, "fuzz/Cargo.toml targets vs TARGETS");
}

// ---------------------------------------------------------------------------------------------
// The seeds: small valid files of each format, made here from the crates' own writers (never
// from a LASA file or a mocap clip), plus a few near-misses.

fn mcap_file(options: mcap::WriteOptions, topic: &str, messages: &[serde_json::Value]) -> Vec<u8> {
    let mut w = options.create(Cursor::new(Vec::new())).unwrap();
    let schema = w.add_schema("demo", "jsonschema", b"{}").unwrap();
    let ch = w
        .add_channel(schema, topic, "json", &BTreeMap::new())
        .unwrap();
    for (i, m) in messages.iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: i as u64 * 10_000_000,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &serde_json::to_vec(m).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn mcap_seeds() -> Seeds {
    let msgs = |n: usize| -> Vec<serde_json::Value> {
        (0..n)
            .map(|i| serde_json::json!({"t": i as f64 * 0.01, "x": [i as f64, 1.0 - i as f64]}))
            .collect()
    };
    let sec_nsec: Vec<_> = (0..3)
        .map(|i| serde_json::json!({"t": {"sec": 1, "nsec": i * 10_000_000}, "x": [0.5]}))
        .collect();
    let plain = mcap::WriteOptions::new().compression(None);
    vec![
        (
            "chunked-zstd",
            mcap_file(mcap::WriteOptions::new(), "/demo", &msgs(4)),
        ),
        ("chunked-plain", mcap_file(plain.clone(), "/demo", &msgs(3))),
        (
            "unchunked",
            mcap_file(plain.clone().use_chunks(false), "/demo", &msgs(3)),
        ),
        ("sec-nsec", mcap_file(plain.clone(), "/demo", &sec_nsec)),
        ("other-channel", mcap_file(plain, "/other", &msgs(2))),
    ]
}

/// A demo of one cycle (2-D, 24 samples) and a K file of `kind` fitted to it with a Hankel
/// encoder (identity, 2 delays), as the K file's unit tests build it.
fn kfile_json(kind: primitive::Kind) -> String {
    let x = faer::Mat::from_fn(2, 24, |i, j| {
        let a = std::f64::consts::TAU * j as f64 / 24.0;
        if i == 0 {
            a.cos() + 0.5 * j as f64 / 24.0
        } else {
            a.sin()
        }
    });
    let demo = kdmp_model::Trajectory {
        name: "seed".into(),
        columns: vec!["a".into(), "b".into()],
        t: (0..24).map(|j| 0.1 * j as f64).collect(),
        dt: 0.1,
        x,
    };
    let params = primitive::PrimitiveParams {
        kind,
        ..Default::default()
    }
    .check()
    .unwrap();
    let enc = primitive::FrozenEncoder::identity(6).unwrap();
    let p = primitive::Primitive::fit_frozen(enc, demo.x.as_ref(), demo.dt, &params).unwrap();
    kdmp_model::KFile::new(&demo, 1, p).to_json()
}

fn tiny_model() -> autoencoder::AutoencoderConfig {
    autoencoder::AutoencoderConfig {
        input_dim: 4,
        latent_dim: 2,
        hidden: vec![3],
        ..Default::default()
    }
}

fn model_seeds() -> (Seeds, Seeds) {
    let config = training::RunConfig {
        model: tiny_model(),
        epochs: 10,
        ..Default::default()
    };
    let configs = vec![
        ("tiny", config.to_toml().into_bytes()),
        (
            "default",
            training::RunConfig::default().to_toml().into_bytes(),
        ),
        (
            "bad-threads",
            config
                .to_toml()
                .replace("threads = 1", "threads = 3")
                .into_bytes(),
        ),
    ];
    let model = autoencoder::Autoencoder::new(&tiny_model().check().unwrap(), 7).unwrap();
    let (tensors, meta) = model.to_named_tensors();
    let path = Path::new("seed.safetensors");
    let st = autoencoder::store::to_safetensors_bytes(&tensors, meta.clone(), path).unwrap();
    let no_meta =
        autoencoder::store::to_safetensors_bytes(&tensors, Default::default(), path).unwrap();
    let one_tensor = autoencoder::store::to_safetensors_bytes(&tensors[..1], meta, path).unwrap();
    let weights = vec![
        ("tiny", st),
        ("no-metadata", no_meta),
        ("one-tensor", one_tensor),
    ];
    (configs, weights)
}

fn meta_seeds() -> Seeds {
    let meta = kdmp_model::ModelMeta {
        format: kdmp_model::MODEL_FORMAT.into(),
        state_dim: 2,
        delays: 1,
        scale_factor: 1.5,
        scale_factor_bits: 1.5f64.to_bits(),
        subsample: 1,
        dt: 0.01,
        columns: vec!["x".into(), "y".into()],
        demos: vec![kdmp_model::DemoRecord {
            name: "a".into(),
            path: "a.csv".into(),
            samples: 10,
        }],
    };
    let json = serde_json::to_string_pretty(&meta).unwrap();
    vec![
        ("valid", json.clone().into_bytes()),
        (
            "bits-disagree",
            json.replace("\"scale_factor\": 1.5", "\"scale_factor\": 2.5")
                .into_bytes(),
        ),
        (
            "old-format",
            json.replace(kdmp_model::MODEL_FORMAT, "kdmp-model-v0")
                .into_bytes(),
        ),
    ]
}

/// A DeepMimic frame: duration, root position, root orientation, then the 12 joints of the
/// humanoid (8 spherical as quaternions, 4 revolute as angles), at a small angle `a`.
fn clip_frame(duration: f64, a: f64) -> Vec<f64> {
    let (c, s) = ((a / 2.0).cos(), (a / 2.0).sin());
    let mut f = vec![duration, 0.0, 0.9, a, c, 0.0, s, 0.0];
    for joint in mocap::JOINTS {
        match joint.kind {
            mocap::JointKind::Spherical => f.extend([c, s, 0.0, 0.0]),
            mocap::JointKind::Revolute => f.push(a),
        }
    }
    assert_eq!(f.len(), mocap::FRAME_WIDTH);
    f
}

fn clip_seeds() -> Seeds {
    let clip = |lp: &str, frames: &[Vec<f64>]| {
        serde_json::to_vec(&serde_json::json!({"Loop": lp, "Frames": frames})).unwrap()
    };
    let uniform: Vec<_> = (0..4).map(|i| clip_frame(0.0333, 0.1 * i as f64)).collect();
    let mut last_zero = uniform.clone();
    last_zero[3][0] = 0.0;
    let uneven = vec![
        clip_frame(0.03, 0.0),
        clip_frame(0.05, 0.2),
        clip_frame(0.0, 0.3),
    ];
    vec![
        ("wrap", clip("wrap", &uniform)),
        ("none-last-zero", clip("none", &last_zero)),
        ("uneven", clip("none", &uneven)),
    ]
}

/// A minimal MAT v5 file (little-endian, as the LASA files): `demos`, a 1 x K cell of 1 x 1
/// structs with `pos`, `vel`, `acc` (2 x N), `t` (1 x N) and `dt`, each element compressed or
/// not. Follows the MathWorks "MAT-File Format" document, like `lasa`'s unit tests.
mod mat {
    use std::io::Write;

    fn element(ty: u32, data: &[u8]) -> Vec<u8> {
        let mut e = ty.to_le_bytes().to_vec();
        e.extend_from_slice(&(data.len() as u32).to_le_bytes());
        e.extend_from_slice(data);
        e.resize(e.len().div_ceil(8) * 8, 0);
        e
    }

    fn matrix(class: u32, dims: &[i32], name: &str, rest: &[u8]) -> Vec<u8> {
        let mut flags = class.to_le_bytes().to_vec();
        flags.extend_from_slice(&0u32.to_le_bytes());
        let mut body = element(6, &flags);
        let d: Vec<u8> = dims.iter().flat_map(|x| x.to_le_bytes()).collect();
        body.extend(element(5, &d));
        body.extend(element(1, name.as_bytes()));
        body.extend_from_slice(rest);
        element(14, &body)
    }

    fn doubles(dims: &[i32], values: &[f64]) -> Vec<u8> {
        let v: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
        matrix(6, dims, "", &element(9, &v))
    }

    fn demo(n: usize) -> Vec<u8> {
        let seq =
            |len: usize, scale: f64| -> Vec<f64> { (0..len).map(|i| scale * i as f64).collect() };
        let ni = n as i32;
        let fields = [
            ("pos", doubles(&[2, ni], &seq(2 * n, 1.0))),
            ("vel", doubles(&[2, ni], &seq(2 * n, 2.0))),
            ("acc", doubles(&[2, ni], &seq(2 * n, 3.0))),
            ("t", doubles(&[1, ni], &seq(n, 0.5))),
            ("dt", doubles(&[1, 1], &[0.5])),
        ];
        let mut rest = 0x0004_0005u32.to_le_bytes().to_vec(); // small element: field name length
        rest.extend_from_slice(&8i32.to_le_bytes());
        let mut names = Vec::new();
        for (f, _) in &fields {
            let mut b = f.as_bytes().to_vec();
            b.resize(8, 0);
            names.extend(b);
        }
        rest.extend(element(1, &names));
        for (_, m) in &fields {
            rest.extend_from_slice(m);
        }
        matrix(2, &[1, 1], "", &rest)
    }

    fn compressed(m: &[u8]) -> Vec<u8> {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(m).unwrap();
        let data = z.finish().unwrap();
        let mut e = 15u32.to_le_bytes().to_vec();
        e.extend_from_slice(&(data.len() as u32).to_le_bytes());
        e.extend(data);
        e
    }

    /// The file: header, then `demos` with `k` demos of `n` samples.
    pub fn file(k: usize, n: usize, compress: bool) -> Vec<u8> {
        let mut f = b"MATLAB 5.0 MAT-file, Platform: none, Created on: fuzz seed".to_vec();
        f.resize(116, b' ');
        f.extend_from_slice(&[0u8; 8]);
        f.extend_from_slice(&0x0100u16.to_le_bytes());
        f.extend_from_slice(b"IM");
        let demos: Vec<u8> = (0..k).flat_map(|_| demo(n)).collect();
        let cell = matrix(1, &[1, k as i32], "demos", &demos);
        let dt = doubles(&[1, 1], &[0.5]);
        if compress {
            f.extend(compressed(&dt));
            f.extend(compressed(&cell));
        } else {
            f.extend(dt);
            f.extend(cell);
        }
        f
    }
}

fn mat_seeds() -> Seeds {
    vec![
        ("compressed-2x3", mat::file(2, 3, true)),
        ("uncompressed-1x4", mat::file(1, 4, false)),
        ("compressed-1x2", mat::file(1, 2, true)),
    ]
}

fn csv_seeds() -> Seeds {
    let texts = [
        ("time-column", "t,x,y\n0,1,2\n0.5,3,4\n1.0,5,6\n"),
        ("no-time-column", "q1,q2,q3\n1,2,3\n4,5,6\n"),
        (
            "comments-crlf",
            "# recorded by hand\r\nt,a\r\n\r\n0,1e-3\r\n0.1,-2.5\r\n0.2,3\r\n",
        ),
        ("ragged", "t,a,b\n0,1,2\n1,3\n"),
        ("not-a-number", "time,a\n0,1\n1,nan\n2,x\n"),
    ];
    texts
        .iter()
        .map(|(n, t)| (*n, t.as_bytes().to_vec()))
        .collect()
}

/// Writes the seed corpus `fuzz/seeds/<target>/<name>` (only the seeds: the `crash-*` inputs
/// are kept). Run by hand after a format change.
#[test]
#[ignore = "writes fuzz/seeds/; run by hand to regenerate the seed corpus"]
fn write_fuzz_seeds() {
    let (configs, weights) = model_seeds();
    let kfiles = vec![
        (
            "discrete",
            kfile_json(primitive::Kind::Discrete).into_bytes(),
        ),
        (
            "rhythmic",
            kfile_json(primitive::Kind::Rhythmic).into_bytes(),
        ),
        (
            "old-format",
            br#"{"format": "kdmp-koopman-v1", "k": [[0.5]]}"#.to_vec(),
        ),
    ];
    let all = [
        ("parse_mat", mat_seeds()),
        ("csv", csv_seeds()),
        ("mcap", mcap_seeds()),
        ("kfile", kfiles),
        ("model_meta", meta_seeds()),
        ("model_config", configs),
        ("model_safetensors", weights),
        ("mocap_clip", clip_seeds()),
    ];
    for (target, seeds) in all {
        let dir = fuzz_dir().join("seeds").join(target);
        std::fs::create_dir_all(&dir).unwrap();
        for (name, bytes) in seeds {
            std::fs::write(dir.join(format!("seed-{name}")), bytes).unwrap();
        }
    }
}
