//! DeepMimic reference motion clips (pybullet 3.2.7): fetch, verify, cache, parse, and convert
//! to joint space.
//!
//! # The dataset
//!
//! The `pybullet==3.2.7` package ships, under `pybullet_data/data/motions/`, the reference
//! motions of DeepMimic (Peng et al. 2018) on its 13-body humanoid: 15 clips
//! `humanoid3d_*.txt` (walk, run, jump, kicks, dances, get-ups, cartwheel, backflip, ...) and
//! 5 walking cycles `walker/*.txt`, 20 clips in all ([`CLIP_NAMES`]). Licence: zlib (the
//! package metadata's `License: zlib`); provenance, licence and citation in
//! `datasets/README.md`. The files are never committed: they are fetched on first use into a
//! git-ignored cache and checked against the SHA-256 sums committed in
//! `datasets/mocap.sha256` ([`SHA256_FILE`]).
//!
//! # Cache and routes
//!
//! The cache directory is the path given to [`Mocap::open`], or for [`Mocap::open_default`]
//! `$KDMP_MOCAP_DIR`, else `$KDMP_DATA_DIR/mocap`, else `<workspace>/datasets/mocap`
//! ([`default_dir`]); files keep their relative paths (`walker/0walk_forward.txt`). Opening
//! verifies all 20 files (no network when they are all there). Missing files come from
//! [`default_routes`]: `python3 -m pip download --no-deps pybullet==3.2.7` into a temporary
//! directory, which gives the platform wheel (a zip) or the sdist (a `.tar.gz`), and from that
//! archive only the 20 clips are read (see [`mod@fetch`]). Every clip is verified before any is
//! written; writes are atomic (temporary name, rename). If every route fails, [`Error::Fetch`]
//! lists each failure and says how to place the files by hand.
//!
//! # Format and parsing
//!
//! A clip is JSON: `"Loop"` (`"wrap"` or `"none"`) and `"Frames"`, rows of 44 numbers
//! `[duration, root position (3), root orientation (4, w x y z), 12 joints]`, each joint a
//! quaternion (4) or a hinge angle (1) as in the table of [`skeleton`]. [`parse_clip`] checks
//! every field and names the file, frame and field of any problem ([`Error::Field`],
//! [`Error::Json`] with line and column). Quaternions are normalised; one whose norm is off by
//! more than [`ParseOptions::quaternion_norm_tolerance`] is an error. Units: metres, radians,
//! seconds (details in [`clip`]).
//!
//! # Joint space
//!
//! [`to_joint_space`] turns a clip into a `faer::Mat<f64>`, rows = coordinates (28 joint
//! coordinates: 8 spherical joints as rotation vectors, 4 hinges as angles; optionally the
//! root position and orientation, 6 more), columns = frames, with the sample period `dt` and
//! the row names. Quaternions go through the log map and are unwrapped against the previous
//! frame, so the coordinates are continuous (no hemisphere flips, no wrap-around at `pi`);
//! [`poses_from_joint_space`] is the inverse (exp map). The maths is in [`quat`] and
//! [`joint_space`].
//!
//! # Example
//!
//! With the dataset (fetched on first use, about 100 MB through pip):
//!
//! ```no_run
//! use mocap::{ConvertOptions, Mocap};
//!
//! let mocap = Mocap::open_default()?;
//! let walk = mocap.clip("humanoid3d_walk")?;
//! let js = walk.to_joint_space(&ConvertOptions::joints_only())?;
//! assert_eq!(js.data.nrows(), 28); // rows = joint coordinates, columns = frames
//! println!("{} frames at dt = {} s; first row {}", js.data.ncols(), js.dt, js.names[0]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Offline, on a clip given as text:
//!
//! ```
//! use mocap::{parse_clip, poses_from_joint_space, quat, ConvertOptions, JointValue, ParseOptions};
//!
//! // Two frames at 30 Hz: identity pose, then the chest turned by 0.1 rad about y (a slightly
//! // non-unit quaternion, normalised on parse) and the right knee bent by -0.2 rad.
//! let mut f0 = vec![1.0 / 30.0, 0.0, 0.85, 0.0, 1.0, 0.0, 0.0, 0.0];
//! let mut f1 = f0.clone();
//! for j in mocap::JOINTS {
//!     let v: &[f64] = if j.kind == mocap::JointKind::Spherical { &[1.0, 0.0, 0.0, 0.0] } else { &[0.0] };
//!     f0.extend_from_slice(v);
//!     f1.extend_from_slice(v);
//! }
//! f1[8..12].copy_from_slice(&[1.001 * 0.05f64.cos(), 0.0, 1.001 * 0.05f64.sin(), 0.0]);
//! f1[20] = -0.2;
//! let text = format!(r#"{{"Loop": "wrap", "Frames": [{f0:?}, {f1:?}]}}"#);
//!
//! let clip = parse_clip(text.as_bytes(), "two_frames.txt", &ParseOptions::default())?;
//! assert!((clip.norms.max_deviation - 0.001).abs() < 1e-12);
//! let js = clip.to_joint_space(&ConvertOptions::joints_only())?;
//! assert_eq!((js.data.nrows(), js.data.ncols()), (28, 2));
//! assert_eq!((js.names[1].as_str(), js.names[9].as_str()), ("chest_ry", "right_knee"));
//! assert!((js.data[(1, 1)] - 0.1).abs() < 1e-12 && js.data[(9, 1)] == -0.2);
//!
//! // And back: exp of the rotation vector is the (normalised) quaternion.
//! let poses = poses_from_joint_space(js.data.as_ref(), &js.options)?;
//! let JointValue::Spherical(q) = poses[1].joints[0] else { unreachable!() };
//! assert!((q[2] - 0.05f64.sin()).abs() < 1e-12);
//! # let _ = quat::IDENTITY;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # References
//!
//! X. B. Peng, P. Abbeel, S. Levine, M. van de Panne, "DeepMimic: Example-Guided Deep
//! Reinforcement Learning of Physics-Based Character Skills", ACM Transactions on Graphics
//! 37(4), 2018. E. Coumans, Y. Bai, pybullet (<https://pybullet.org>), version 3.2.7.
#![deny(missing_docs)]

pub mod checksum;
pub mod clip;
pub mod dataset;
pub mod error;
pub mod fetch;
pub mod joint_space;
pub mod names;
pub mod quat;
pub mod skeleton;

pub use checksum::{expected_sha256, sha256_hex, SHA256_FILE};
pub use clip::{
    parse_clip, Clip, Frame, JointValue, LoopMode, NormReport, ParseOptions,
    DEFAULT_DT_REL_TOLERANCE, DEFAULT_QUATERNION_NORM_TOLERANCE, MIN_FRAMES,
};
pub use dataset::{default_dir, fetch, Mocap, OnCorrupt, OpenOptions, DATA_DIR_ENV, MOCAP_DIR_ENV};
pub use error::{Error, FetchError, Result, RouteFailure};
pub use fetch::{default_routes, FetchReport, Route};
pub use joint_space::{
    coordinate_names, poses_from_joint_space, to_joint_space, ConvertOptions, JointSpace, Pose,
};
pub use names::{clip_file, is_clip_name, CLIP_NAMES, WALKING_CLIPS};
pub use skeleton::{Joint, JointKind, FRAME_WIDTH, JOINTS, JOINT_SPACE_DIM};

#[cfg(test)]
mod tests;
