//! Joint space: a clip as a `faer::Mat<f64>` of continuous minimal coordinates, and back.
//!
//! # Coordinates
//!
//! Rows, in order (names from [`coordinate_names`]):
//! 1. optional root position `root_x, root_y, root_z` (metres, world frame, y up), if
//!    [`ConvertOptions::root_position`];
//! 2. optional root orientation `root_rx, root_ry, root_rz` (rotation vector of the root in
//!    the world frame, radians), if [`ConvertOptions::root_orientation`];
//! 3. per joint of [`crate::skeleton::JOINTS`], in order: a spherical joint as its rotation
//!    vector `<joint>_rx, <joint>_ry, <joint>_rz` (radians; the rotation of the child body
//!    relative to its parent, about the axis `r / |r|` by the angle `|r|`), a revolute joint as
//!    its angle `<joint>` (radians, as in the file).
//!
//! Without the root that is [`crate::JOINT_SPACE_DIM`] = 28 rows; with both root parts 34.
//! Columns are the frames, at times `k dt` ([`JointSpace::dt`], seconds). The root is off by
//! default: for locomotion its position grows without bound and its heading turns, so it is
//! not periodic, while the joint angles are.
//!
//! # Continuity
//!
//! Each quaternion `q_k` becomes `r_k = unwrap(log(q_k), r_(k-1))`, `r_0 = log(q_0)`
//! ([`crate::quat::log_map`], [`crate::quat::unwrap_rotation_vector`]): of the rotation vectors
//! of `q_k`'s rotation (`log(q_k) + 2 pi m n`), the one nearest to the previous frame's. This is
//! the hemisphere rule (`q_k -> -q_k` when it is nearer to `q_(k-1)`, i.e. `m` odd) extended
//! to full turns, so a path of rotations gives a path of vectors without sign flips or
//! wrap-around jumps, and `|r_k|` may exceed `pi` (a joint passing half a turn, a root spinning).
//! Hinge angles are taken as they are (the files store them continuously).
//!
//! # Inverse
//!
//! [`poses_from_joint_space`] maps any matrix with the right rows back to [`Pose`]s:
//! `q = exp(r)` ([`crate::quat::exp_map`], a unit quaternion, equal to `+-` the original) and the
//! hinge angles and positions as they are. `exp(r)` is `+-q`, so compare with
//! [`crate::quat::angle_between`] or up to sign.

use faer::{Mat, MatRef};

use crate::clip::{Clip, JointValue, DEFAULT_DT_REL_TOLERANCE};
use crate::quat::{self, Quat};
use crate::skeleton::{JointKind, JOINTS, JOINT_SPACE_DIM};
use crate::{Error, Result};

/// Options of [`to_joint_space`]: which root coordinates to include, and the sampling check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvertOptions {
    /// Include the root position (3 rows, metres). Default false.
    pub root_position: bool,
    /// Include the root orientation (3 rows, rotation vector, radians). Default false.
    pub root_orientation: bool,
    /// Relative tolerance on the frame durations ([`Clip::dt`]). Default
    /// [`DEFAULT_DT_REL_TOLERANCE`].
    pub dt_rel_tolerance: f64,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self {
            root_position: false,
            root_orientation: false,
            dt_rel_tolerance: DEFAULT_DT_REL_TOLERANCE,
        }
    }
}

impl ConvertOptions {
    /// Joints only (the default; 28 rows).
    pub fn joints_only() -> Self {
        Self::default()
    }
    /// Root position, root orientation and joints (34 rows).
    pub fn with_root() -> Self {
        Self {
            root_position: true,
            root_orientation: true,
            ..Self::default()
        }
    }
    /// Number of joint-space rows these options give.
    pub fn dim(&self) -> usize {
        3 * usize::from(self.root_position)
            + 3 * usize::from(self.root_orientation)
            + JOINT_SPACE_DIM
    }
}

/// A clip in joint space.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSpace {
    /// [`ConvertOptions::dim`] x frames: rows = coordinates ([`JointSpace::names`]), columns
    /// = frames at times `k dt`.
    pub data: Mat<f64>,
    /// Sample period, seconds.
    pub dt: f64,
    /// Name of each row.
    pub names: Vec<String>,
    /// The options used (they fix the row layout).
    pub options: ConvertOptions,
}

impl JointSpace {
    /// The frames back as poses ([`poses_from_joint_space`] with this layout).
    pub fn poses(&self) -> Result<Vec<Pose>> {
        poses_from_joint_space(self.data.as_ref(), &self.options)
    }
}

/// A pose read back from joint space.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Root position, metres, if the layout has it.
    pub root_position: Option<[f64; 3]>,
    /// Root orientation, unit quaternion, if the layout has it.
    pub root_orientation: Option<Quat>,
    /// The 12 joints (unit quaternions `exp(r)` and hinge angles).
    pub joints: [JointValue; 12],
}

/// Row names for `options`, in row order (module doc).
pub fn coordinate_names(options: &ConvertOptions) -> Vec<String> {
    let mut names = Vec::with_capacity(options.dim());
    if options.root_position {
        names.extend(["root_x", "root_y", "root_z"].map(String::from));
    }
    if options.root_orientation {
        names.extend(["root_rx", "root_ry", "root_rz"].map(String::from));
    }
    for j in JOINTS {
        match j.kind {
            JointKind::Spherical => {
                for a in ["rx", "ry", "rz"] {
                    names.push(format!("{}_{a}", j.name));
                }
            }
            JointKind::Revolute => names.push(j.name.to_string()),
        }
    }
    names
}

/// Converts `clip` to joint space (module doc). The clip must be uniformly sampled within
/// [`ConvertOptions::dt_rel_tolerance`] ([`Error::NonUniformSampling`] otherwise: resample it
/// with [`Clip::resampled`]).
pub fn to_joint_space(clip: &Clip, options: &ConvertOptions) -> Result<JointSpace> {
    let dt = clip.dt(options.dt_rel_tolerance)?;
    let n = clip.frames.len();
    let dim = options.dim();
    let mut data = Mat::<f64>::zeros(dim, n);
    // Previous rotation vector per quaternion slot (root + 8 spherical joints).
    let mut prev: Vec<Option<[f64; 3]>> = vec![None; 9];
    let mut cont = |slot: usize, q: &Quat| -> [f64; 3] {
        let r = quat::log_map(q);
        let r = match prev[slot] {
            Some(p) => quat::unwrap_rotation_vector(&r, &p),
            None => r,
        };
        prev[slot] = Some(r);
        r
    };
    for (k, f) in clip.frames.iter().enumerate() {
        let mut row = 0;
        if options.root_position {
            for a in 0..3 {
                data[(row + a, k)] = f.root_position[a];
            }
            row += 3;
        }
        if options.root_orientation {
            let r = cont(0, &f.root_orientation);
            for a in 0..3 {
                data[(row + a, k)] = r[a];
            }
            row += 3;
        }
        let mut slot = 1;
        for jv in &f.joints {
            match jv {
                JointValue::Spherical(q) => {
                    let r = cont(slot, q);
                    slot += 1;
                    for a in 0..3 {
                        data[(row + a, k)] = r[a];
                    }
                    row += 3;
                }
                JointValue::Revolute(x) => {
                    data[(row, k)] = *x;
                    row += 1;
                }
            }
        }
    }
    Ok(JointSpace {
        data,
        dt,
        names: coordinate_names(options),
        options: *options,
    })
}

/// The inverse of [`to_joint_space`] for any matrix with the layout of `options`
/// ([`ConvertOptions::dim`] rows, one column per pose; e.g. a generated motion): rotation
/// vectors through [`quat::exp_map`], angles and positions as they are.
///
/// Errors: [`Error::InvalidInput`] if the row count is wrong or an entry is not finite.
pub fn poses_from_joint_space(
    data: MatRef<'_, f64>,
    options: &ConvertOptions,
) -> Result<Vec<Pose>> {
    if data.nrows() != options.dim() {
        return Err(Error::InvalidInput {
            what: "joint-space matrix",
            reason: format!(
                "{} rows, the layout (root_position {}, root_orientation {}) has {}",
                data.nrows(),
                options.root_position,
                options.root_orientation,
                options.dim()
            ),
        });
    }
    let mut poses = Vec::with_capacity(data.ncols());
    for k in 0..data.ncols() {
        for i in 0..data.nrows() {
            let v = data[(i, k)];
            if !v.is_finite() {
                return Err(Error::InvalidInput {
                    what: "joint-space matrix",
                    reason: format!("entry ({i}, {k}) is {v}, not finite"),
                });
            }
        }
        let v3 = |i: usize| [data[(i, k)], data[(i + 1, k)], data[(i + 2, k)]];
        let mut row = 0;
        let root_position = options.root_position.then(|| {
            row += 3;
            v3(row - 3)
        });
        let root_orientation = options.root_orientation.then(|| {
            row += 3;
            quat::exp_map(&v3(row - 3))
        });
        let mut joints = [JointValue::Revolute(0.0); 12];
        for (slot, j) in joints.iter_mut().zip(JOINTS) {
            *slot = match j.kind {
                JointKind::Spherical => {
                    row += 3;
                    JointValue::Spherical(quat::exp_map(&v3(row - 3)))
                }
                JointKind::Revolute => {
                    row += 1;
                    JointValue::Revolute(data[(row - 1, k)])
                }
            };
        }
        poses.push(Pose {
            root_position,
            root_orientation,
            joints,
        });
    }
    Ok(poses)
}

impl Clip {
    /// [`to_joint_space`] of this clip.
    pub fn to_joint_space(&self, options: &ConvertOptions) -> Result<JointSpace> {
        to_joint_space(self, options)
    }
}
