//! Unit tests on synthetic clips and archives (the real files are tested in
//! `tests/integration/mocap.rs`).

use std::f64::consts::PI;
use std::io::Write;

use crate::fetch::{extract_archive, member_clip};
use crate::quat::{self, angle_between, exp_map, Quat};
use crate::*;

/// One frame: duration, root position, root quaternion, then every spherical joint `q` and
/// every hinge `hinge`.
fn frame(duration: f64, root_q: Quat, q: Quat, hinge: f64) -> Vec<f64> {
    let mut f = vec![duration, 0.1, 0.85, -0.2];
    f.extend_from_slice(&root_q);
    for j in JOINTS {
        match j.kind {
            JointKind::Spherical => f.extend_from_slice(&q),
            JointKind::Revolute => f.push(hinge),
        }
    }
    f
}

fn clip_text(loop_mode: &str, frames: &[Vec<f64>]) -> String {
    let rows: Vec<String> = frames.iter().map(|f| format!("{f:?}")).collect();
    format!(
        "{{\n\"Loop\": \"{loop_mode}\",\n\"Frames\":\n[\n{}\n]\n}}",
        rows.join(",\n")
    )
}

fn parse(text: &str) -> Result<Clip> {
    parse_clip(text.as_bytes(), "test.txt", &ParseOptions::default())
}

/// A clip whose chest (and every other spherical joint) turns about a tilted axis by
/// `turns` full turns over `n` frames at 30 Hz, the hinges bending, the root turning too.
fn turning_clip(n: usize, turns: f64, flip_signs: bool) -> String {
    let axis = [0.0, 0.6, 0.8];
    let frames: Vec<Vec<f64>> = (0..n)
        .map(|k| {
            let th = 2.0 * PI * turns * k as f64 / (n - 1) as f64;
            let mut q = exp_map(&[th * axis[0], th * axis[1], th * axis[2]]);
            if flip_signs && k % 3 == 1 {
                q = [-q[0], -q[1], -q[2], -q[3]];
            }
            let root = exp_map(&[0.0, th / 2.0, 0.0]);
            let d = if k + 1 < n { 1.0 / 30.0 } else { 0.0 };
            frame(d, root, q, -0.5 + 0.3 * (th / 3.0).sin())
        })
        .collect();
    clip_text("wrap", &frames)
}

#[test]
fn a_valid_clip_parses_into_typed_frames() {
    let c = parse(&turning_clip(10, 0.25, false)).unwrap();
    assert_eq!(c.len(), 10);
    assert_eq!(c.loop_mode, LoopMode::Wrap);
    assert_eq!(c.frames[3].root_position, [0.1, 0.85, -0.2]);
    assert!(matches!(c.frames[3].joints[3], JointValue::Revolute(_)));
    assert!(matches!(c.frames[3].joints[0], JointValue::Spherical(_)));
    assert!((c.dt(DEFAULT_DT_REL_TOLERANCE).unwrap() - 1.0 / 30.0).abs() < 1e-15);
    assert!((c.duration() - 9.0 / 30.0).abs() < 1e-14);
    assert_eq!(c.times()[9], c.duration());
    assert_eq!(c.norms.deviations.len(), 10 * 9);
    assert!(c.norms.max_deviation < 1e-15);
    let none = parse(&clip_text(
        "none",
        &vec![frame(0.1, quat::IDENTITY, quat::IDENTITY, 0.0); 2],
    ));
    assert_eq!(none.unwrap().loop_mode, LoopMode::None);
}

#[test]
fn non_unit_quaternions_are_normalised_and_reported() {
    let mut f = vec![frame(0.1, quat::IDENTITY, quat::IDENTITY, 0.0); 3];
    // Neck (second spherical joint, offset 12) of frame 1 at norm 1.3; root of frame 2 at 0.9.
    f[1][12] = 1.3;
    f[2][4] = 0.9;
    let c = parse(&clip_text("wrap", &f)).unwrap();
    assert!((c.norms.max_deviation - 0.3).abs() < 1e-15);
    assert_eq!((c.norms.worst_frame, c.norms.worst_joint), (1, "neck"));
    assert_eq!(c.norms.count_above(0.05), 2);
    let JointValue::Spherical(q) = c.frames[1].joints[1] else {
        panic!("neck is spherical")
    };
    assert_eq!(q, quat::IDENTITY);
    assert_eq!(c.frames[2].root_orientation, quat::IDENTITY);
    // Beyond the tolerance: an error naming file, frame and joint.
    f[1][12] = 1.6;
    let e = parse(&clip_text("wrap", &f)).unwrap_err();
    assert!(
        matches!(
            e,
            Error::QuaternionNorm {
                frame: 1,
                joint: "neck",
                ..
            }
        ),
        "{e}"
    );
    assert!(e
        .to_string()
        .contains("test.txt: frame 1, quaternion `neck` has norm 1.6"));
    // A zero quaternion is always beyond it.
    f[1][12] = 0.0;
    assert!(matches!(
        parse(&clip_text("wrap", &f)),
        Err(Error::QuaternionNorm { .. })
    ));
    // A tighter tolerance rejects what the default accepts.
    f[1][12] = 1.01;
    let strict = ParseOptions {
        quaternion_norm_tolerance: 1e-3,
    };
    let text = clip_text("wrap", &f);
    assert!(parse_clip(text.as_bytes(), "t", &strict).is_err());
    let bad = ParseOptions {
        quaternion_norm_tolerance: 1.0,
    };
    assert!(matches!(
        parse_clip(text.as_bytes(), "t", &bad),
        Err(Error::InvalidInput { .. })
    ));
}

#[test]
fn malformed_files_name_the_file_frame_and_field() {
    let good = frame(0.1, quat::IDENTITY, quat::IDENTITY, 0.0);
    let field_of = |text: &str| match parse(text) {
        Err(Error::Field { frame, field, .. }) => (frame, field),
        other => panic!("expected a field error, got {other:?}"),
    };
    // Not JSON: line and column.
    match parse("{\"Loop\": \"wrap\",\n \"Frames\": [1, }") {
        Err(Error::Json { line: 2, file, .. }) => assert_eq!(file, "test.txt"),
        other => panic!("{other:?}"),
    }
    assert_eq!(field_of("[1, 2]"), (None, "<top level>".into()));
    assert_eq!(field_of(r#"{"Frames": []}"#), (None, "Loop".into()));
    assert_eq!(
        field_of(r#"{"Loop": "forever", "Frames": []}"#),
        (None, "Loop".into())
    );
    assert_eq!(field_of(r#"{"Loop": "wrap"}"#), (None, "Frames".into()));
    assert_eq!(
        field_of(r#"{"Loop": "wrap", "Frames": 3}"#),
        (None, "Frames".into())
    );
    assert_eq!(
        field_of(&clip_text("wrap", std::slice::from_ref(&good))),
        (None, "Frames".into())
    );
    // Wrong width in frame 1.
    let mut short = good.clone();
    short.pop();
    let e = parse(&clip_text("wrap", &[good.clone(), short])).unwrap_err();
    assert!(
        e.to_string()
            .contains("frame 1, field `<frame>`: 43 numbers"),
        "{e}"
    );
    // A string where the left knee angle should be (entry 34).
    let text = clip_text("wrap", &[good.clone(), good.clone()]);
    let mut rows: Vec<String> = text.lines().map(String::from).collect();
    let row = rows
        .iter()
        .position(|l| l.starts_with('[') && l.len() > 5)
        .unwrap()
        + 1;
    let mut nums: Vec<String> = rows[row]
        .trim_matches(|c| c == '[' || c == ']' || c == ',')
        .split(", ")
        .map(String::from)
        .collect();
    nums[34] = "\"x\"".into();
    rows[row] = format!("[{}]", nums.join(", "));
    assert_eq!(field_of(&rows.join("\n")), (Some(1), "left_knee".into()));
    // Durations: negative anywhere, zero before the last frame.
    let mut neg = good.clone();
    neg[0] = -0.1;
    assert_eq!(
        field_of(&clip_text("wrap", &[neg, good.clone()])),
        (Some(0), "duration".into())
    );
    let mut zero = good.clone();
    zero[0] = 0.0;
    assert_eq!(
        field_of(&clip_text(
            "wrap",
            &[good.clone(), zero.clone(), good.clone()]
        )),
        (Some(1), "duration".into())
    );
    // ... but the last frame may last 0 s.
    assert!(parse(&clip_text("wrap", &[good.clone(), zero])).is_ok());
}

#[test]
fn non_uniform_durations_need_resampling() {
    let mut f = vec![frame(0.1, quat::IDENTITY, quat::IDENTITY, 0.0); 5];
    f[2][0] = 0.2;
    f[4][0] = 0.0;
    let c = parse(&clip_text("wrap", &f)).unwrap();
    match c.dt(DEFAULT_DT_REL_TOLERANCE) {
        Err(Error::NonUniformSampling { frame: 2, .. }) => {}
        other => panic!("{other:?}"),
    }
    assert!(c.to_joint_space(&ConvertOptions::default()).is_err());
    // The last frame's duration is not used.
    let mut g = vec![frame(0.1, quat::IDENTITY, quat::IDENTITY, 0.0); 3];
    g[2][0] = 0.7;
    assert!(parse(&clip_text("wrap", &g)).unwrap().dt(0.0).is_ok());
    assert!(c.dt(f64::NAN).is_err());
}

#[test]
fn resampling_interpolates_and_keeps_a_uniform_clip() {
    let text = turning_clip(31, 0.5, true);
    let c = parse(&text).unwrap();
    let same = c.resampled(1.0 / 30.0).unwrap();
    assert_eq!(same.len(), c.len());
    for (a, b) in c.frames.iter().zip(&same.frames) {
        for (ja, jb) in a.joints.iter().zip(&b.joints) {
            match (ja, jb) {
                (JointValue::Spherical(p), JointValue::Spherical(q)) => {
                    assert!(angle_between(p, q) < 1e-7)
                }
                (JointValue::Revolute(x), JointValue::Revolute(y)) => {
                    assert!((x - y).abs() < 1e-12)
                }
                _ => panic!("layout changed"),
            }
        }
    }
    // At half the period, every other frame is a midpoint: slerp of the neighbours.
    let half = c.resampled(1.0 / 60.0).unwrap();
    assert_eq!(half.len(), 61);
    let JointValue::Spherical(m) = half.frames[1].joints[0] else {
        panic!()
    };
    let want = exp_map(&[0.0, 0.6 * PI / 60.0, 0.8 * PI / 60.0]);
    assert!(angle_between(&m, &want) < 1e-9);
    assert!(half.dt(1e-9).is_ok());
    assert!(c.resampled(0.0).is_err());
    assert!(c.resampled(10.0).is_err());
}

#[test]
fn joint_space_layout_and_names() {
    assert_eq!(coordinate_names(&ConvertOptions::joints_only()).len(), 28);
    let names = coordinate_names(&ConvertOptions::with_root());
    assert_eq!(names.len(), 34);
    assert_eq!(
        &names[..7],
        ["root_x", "root_y", "root_z", "root_rx", "root_ry", "root_rz", "chest_rx"]
    );
    assert_eq!(names[15], "right_knee");
    assert_eq!(names[33], "left_elbow");
    let c = parse(&turning_clip(5, 0.1, false)).unwrap();
    let js = c.to_joint_space(&ConvertOptions::with_root()).unwrap();
    assert_eq!((js.data.nrows(), js.data.ncols()), (34, 5));
    assert_eq!(js.data[(1, 2)], 0.85);
    assert!((js.dt - 1.0 / 30.0).abs() < 1e-15);
    let pos_only = ConvertOptions {
        root_position: true,
        ..ConvertOptions::default()
    };
    assert_eq!(c.to_joint_space(&pos_only).unwrap().data.nrows(), 31);
}

#[test]
fn joint_space_is_continuous_through_half_and_full_turns_and_sign_flips() {
    // 1.5 turns in 91 frames: a step of 0.105 rad per frame; the quaternions of every third
    // frame are stored negated.
    let c = parse(&turning_clip(91, 1.5, true)).unwrap();
    let js = c.to_joint_space(&ConvertOptions::with_root()).unwrap();
    let step = 2.0 * PI * 1.5 / 90.0;
    for k in 1..js.data.ncols() {
        for i in 0..js.data.nrows() {
            let jump = (js.data[(i, k)] - js.data[(i, k - 1)]).abs();
            assert!(
                jump <= step + 1e-9,
                "row {} frame {k}: jump {jump}",
                js.names[i]
            );
        }
    }
    // The chest's rotation vector is theta * axis all along, up to 3 pi.
    let last = js.data.ncols() - 1;
    assert!((js.data[(7, last)] - 0.6 * 3.0 * PI).abs() < 1e-9);
    assert!((js.data[(8, last)] - 0.8 * 3.0 * PI).abs() < 1e-9);
}

#[test]
fn joint_space_round_trips_to_the_same_rotations() {
    let c = parse(&turning_clip(40, 1.2, true)).unwrap();
    for opts in [ConvertOptions::joints_only(), ConvertOptions::with_root()] {
        let js = c.to_joint_space(&opts).unwrap();
        let poses = js.poses().unwrap();
        assert_eq!(poses.len(), c.len());
        for (p, f) in poses.iter().zip(&c.frames) {
            assert_eq!(p.root_position.is_some(), opts.root_position);
            if let Some(q) = p.root_orientation {
                assert!(angle_between(&q, &f.root_orientation) < 1e-12);
            }
            for (a, b) in p.joints.iter().zip(&f.joints) {
                match (a, b) {
                    (JointValue::Spherical(p), JointValue::Spherical(q)) => {
                        assert!((quat::norm(p) - 1.0).abs() < 1e-14);
                        assert!(angle_between(p, q) < 1e-12);
                    }
                    (JointValue::Revolute(x), JointValue::Revolute(y)) => assert_eq!(x, y),
                    _ => panic!("layout changed"),
                }
            }
        }
    }
    // Bad matrices are errors.
    let js = c.to_joint_space(&ConvertOptions::joints_only()).unwrap();
    assert!(poses_from_joint_space(js.data.as_ref(), &ConvertOptions::with_root()).is_err());
    let mut nan = js.data.clone();
    nan[(3, 7)] = f64::NAN;
    let e = poses_from_joint_space(nan.as_ref(), &js.options).unwrap_err();
    assert!(e.to_string().contains("entry (3, 7)"), "{e}");
}

#[test]
fn archive_members_are_matched_on_the_motions_folder() {
    let needed = vec![
        "humanoid3d_walk.txt".to_string(),
        "walker/turn_left0.txt".to_string(),
    ];
    let m = |name: &str| member_clip(name, &needed).cloned();
    assert_eq!(
        m("pybullet_data/data/motions/humanoid3d_walk.txt").as_deref(),
        Some("humanoid3d_walk.txt")
    );
    assert_eq!(
        m("pybullet-3.2.7/examples/pybullet/gym/pybullet_data/data/motions/walker/turn_left0.txt")
            .as_deref(),
        Some("walker/turn_left0.txt")
    );
    assert_eq!(m("xpybullet_data/data/motions/humanoid3d_walk.txt"), None);
    assert_eq!(
        m("pybullet_data/data/motions/walker/humanoid3d_walk.txt"),
        None
    );
    assert_eq!(m("pybullet_data/data/motions/laikago_walk.txt"), None);
}

fn tar_header(name: &str, size: usize, typeflag: u8) -> [u8; 512] {
    let mut h = [0u8; 512];
    h[..name.len().min(100)].copy_from_slice(&name.as_bytes()[..name.len().min(100)]);
    h[100..107].copy_from_slice(b"0000644");
    h[124..135].copy_from_slice(format!("{size:011o}").as_bytes());
    h[156] = typeflag;
    h[257..263].copy_from_slice(b"ustar\0");
    h[263..265].copy_from_slice(b"00");
    h[148..156].copy_from_slice(b"        ");
    let sum: u32 = h.iter().map(|&b| u32::from(b)).sum();
    h[148..155].copy_from_slice(format!("{sum:06o}\0").as_bytes());
    h
}

fn tar_entry(out: &mut Vec<u8>, name: &str, data: &[u8], typeflag: u8) {
    out.extend_from_slice(&tar_header(name, data.len(), typeflag));
    out.extend_from_slice(data);
    out.resize(out.len().div_ceil(512) * 512, 0);
}

#[test]
fn tar_gz_pax_and_gnu_long_names_are_read_and_every_member_is_verified() {
    let dir = tempfile::tempdir().unwrap();
    let long =
        "pybullet-3.2.7/examples/pybullet/gym/pybullet_data/data/motions/humanoid3d_walk.txt";
    for (kind, flag) in [("pax", b'x'), ("gnu", b'L')] {
        let mut tar = Vec::new();
        tar_entry(&mut tar, "pybullet-3.2.7/README", b"hello", b'0');
        let meta = if flag == b'x' {
            let rec = format!("path={long}\n");
            let mut len = rec.len() + 3;
            if format!("{len} {rec}").len() != len {
                len += 1;
            }
            format!("{len} {rec}").into_bytes()
        } else {
            format!("{long}\0").into_bytes()
        };
        tar_entry(&mut tar, "././@LongLink", &meta, flag);
        tar_entry(&mut tar, "truncated-name", b"not the clip", b'0');
        tar.extend_from_slice(&[0u8; 1024]);
        let path = dir.path().join(format!("{kind}.tar.gz"));
        let mut gz = flate2::write::GzEncoder::new(
            std::fs::File::create(&path).unwrap(),
            flate2::Compression::fast(),
        );
        gz.write_all(&tar).unwrap();
        gz.finish().unwrap();
        let e = extract_archive(&path, &["humanoid3d_walk.txt".to_string()]).unwrap_err();
        assert!(
            e.contains(long) && e.contains("sha256 mismatch"),
            "{kind}: {e}"
        );
        let e = extract_archive(&path, &["walker/turn_left0.txt".to_string()]).unwrap_err();
        assert!(e.contains("has no member"), "{kind}: {e}");
    }
    let junk = dir.path().join("junk.bin");
    std::fs::write(&junk, b"nope").unwrap();
    assert!(extract_archive(&junk, &[])
        .unwrap_err()
        .contains("neither a zip"));
}

#[test]
fn zip_members_are_verified() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fake.whl");
    let mut z = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    z.start_file(
        "pybullet_data/data/motions/humanoid3d_run.txt",
        zip::write::SimpleFileOptions::default(),
    )
    .unwrap();
    z.write_all(b"{}").unwrap();
    z.finish().unwrap();
    let e = extract_archive(&path, &["humanoid3d_run.txt".to_string()]).unwrap_err();
    assert!(e.contains("sha256 mismatch"), "{e}");
}

#[test]
fn opening_without_routes_or_with_bad_files_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let none = OpenOptions {
        routes: vec![],
        ..OpenOptions::default()
    };
    match Mocap::open_with(dir.path(), &none) {
        Err(Error::Fetch(f)) => {
            assert_eq!(f.needed.len(), 20);
            let msg = f.to_string();
            assert!(
                msg.contains("no fetch route") && msg.contains("KDMP_MOCAP_DIR"),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
    // A local folder lacking the files: the route's failure is listed.
    let routes = OpenOptions {
        routes: vec![Route::LocalDir {
            path: dir.path().join("nowhere"),
        }],
        ..OpenOptions::default()
    };
    let e = Mocap::open_with(dir.path(), &routes)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("route 1: local folder") && e.contains("cannot open"),
        "{e}"
    );
    // A corrupt cached file is named with both sums.
    std::fs::write(dir.path().join("humanoid3d_backflip.txt"), b"{}").unwrap();
    match Mocap::open_with(dir.path(), &none) {
        Err(Error::ChecksumMismatch { path, .. }) => {
            assert!(path.ends_with("humanoid3d_backflip.txt"))
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn default_dir_ends_in_datasets_mocap_or_follows_the_environment() {
    let d = default_dir();
    if std::env::var_os(MOCAP_DIR_ENV).is_none() && std::env::var_os(DATA_DIR_ENV).is_none() {
        assert!(d.ends_with("datasets/mocap"), "{}", d.display());
    }
}
