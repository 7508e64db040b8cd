//! Parsing a DeepMimic clip file into a [`Clip`]: typed frames, checked widths, durations and
//! quaternion norms.
//!
//! # Format
//!
//! A clip file is a JSON object with
//! - `"Loop"`: `"wrap"` (the motion is meant to be repeated: [`LoopMode::Wrap`]) or `"none"`
//!   ([`LoopMode::None`]);
//! - `"Frames"`: an array of at least [`MIN_FRAMES`] frames, each an array of
//!   [`FRAME_WIDTH`] = 44 numbers laid out as in [`crate::skeleton`].
//!
//! Other keys (`RightJoints` / `LeftJoints`, DeepMimic's mirroring index lists in two clips)
//! are ignored.
//!
//! **Time.** The first number of a frame is its duration in seconds: the time from this frame
//! to the next, as DeepMimic's kinematic motion reads it, so frame `i` is at
//! `t_i = d_0 + ... + d_(i-1)`. The last frame's duration is not used (most files store 0
//! there). Every duration must be finite and `>= 0`, and every duration but the last `> 0`.
//!
//! **Units.** Root position in metres (DeepMimic's world frame, y up; the files do not state a
//! unit, DeepMimic and pybullet's `deep_mimic` environment use them as metres), angles in
//! radians, durations in seconds. Quaternions are `w x y z`.
//!
//! **Quaternion norms.** The files hold quaternions that are not unit (the measured deviations
//! per clip are in docs/mocap.md). Each quaternion is divided by its norm; a quaternion whose
//! norm differs from 1 by more than [`ParseOptions::quaternion_norm_tolerance`] (default
//! [`DEFAULT_QUATERNION_NORM_TOLERANCE`]) is rejected with [`Error::QuaternionNorm`] naming
//! the file, frame and joint. The raw norms are kept in [`NormReport`].

use serde_json::Value;

use crate::quat::{self, Quat};
use crate::skeleton::{JointKind, FRAME_WIDTH, JOINTS, JOINTS_OFFSET};
use crate::{Error, Result};

/// Fewest frames a clip may have (one interval).
pub const MIN_FRAMES: usize = 2;

/// Default [`ParseOptions::quaternion_norm_tolerance`]: norms in `[0.5, 1.5]` are normalised.
/// Chosen loose enough for every shipped clip (their deviations are in docs/mocap.md); a norm
/// outside this band is more likely a wrong column than an unnormalised rotation.
pub const DEFAULT_QUATERNION_NORM_TOLERANCE: f64 = 0.5;

/// Default relative tolerance of [`Clip::dt`] on the frame durations.
pub const DEFAULT_DT_REL_TOLERANCE: f64 = 1e-6;

/// Relative slack of [`Clip::resampled`] at the end of the clip: a resampled time within
/// `RESAMPLE_END_SLACK * dt` past the clip's last time is clamped onto it instead of dropped.
pub const RESAMPLE_END_SLACK: f64 = 1e-9;

/// How the motion is meant to be played past its end (`"Loop"` in the file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopMode {
    /// `"wrap"`: repeat the clip (cyclic motions; the root moves on).
    Wrap,
    /// `"none"`: play once.
    None,
}

/// The value of one joint in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointValue {
    /// Spherical joint: a unit quaternion `w x y z` (normalised on parse).
    Spherical(Quat),
    /// Revolute joint: an angle in radians.
    Revolute(f64),
}

/// One frame of a clip.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Seconds from this frame to the next (unused for the last frame).
    pub duration: f64,
    /// Root (pelvis) position, metres, y up.
    pub root_position: [f64; 3],
    /// Root orientation in the world frame, unit quaternion `w x y z`.
    pub root_orientation: Quat,
    /// The 12 joints of [`crate::skeleton::JOINTS`], in order.
    pub joints: [JointValue; 12],
}

/// Norms of the quaternions as read from the file, before normalisation.
#[derive(Debug, Clone, PartialEq)]
pub struct NormReport {
    /// `|norm - 1|` of every quaternion, frame by frame: root orientation first, then the 8
    /// spherical joints in [`crate::skeleton::JOINTS`] order (9 per frame).
    pub deviations: Vec<f64>,
    /// The largest `|norm - 1|`.
    pub max_deviation: f64,
    /// Frame of the largest deviation.
    pub worst_frame: usize,
    /// Joint (or `root_orientation`) of the largest deviation.
    pub worst_joint: &'static str,
}

impl NormReport {
    /// How many quaternions deviate from unit norm by more than `threshold`.
    pub fn count_above(&self, threshold: f64) -> usize {
        self.deviations.iter().filter(|&&d| d > threshold).count()
    }
}

/// Options of [`parse_clip`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParseOptions {
    /// Largest accepted `|norm - 1|` of a quaternion, in `[0, 1)`; within it the quaternion is
    /// normalised, beyond it parsing fails with [`Error::QuaternionNorm`]. Default
    /// [`DEFAULT_QUATERNION_NORM_TOLERANCE`].
    pub quaternion_norm_tolerance: f64,
}

impl Default for ParseOptions {
    fn default() -> Self {
        Self {
            quaternion_norm_tolerance: DEFAULT_QUATERNION_NORM_TOLERANCE,
        }
    }
}

/// A parsed clip: frames with unit quaternions.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// The clip's name (e.g. `humanoid3d_walk`; for [`parse_clip`], the file name given).
    pub name: String,
    /// `"Loop"` of the file.
    pub loop_mode: LoopMode,
    /// The frames, at least [`MIN_FRAMES`].
    pub frames: Vec<Frame>,
    /// The quaternion norms found in the file.
    pub norms: NormReport,
}

fn field(file: &str, frame: Option<usize>, field: &str, reason: impl Into<String>) -> Error {
    Error::Field {
        file: file.to_string(),
        frame,
        field: field.to_string(),
        reason: reason.into(),
    }
}

fn json_kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Parses the bytes of a clip file. `file` names it in errors (and becomes [`Clip::name`]).
///
/// Errors: [`Error::Json`] (not JSON, with line and column), [`Error::Field`] (missing or
/// wrong `Loop` / `Frames`, a frame of the wrong width, a non-numeric entry, a bad duration),
/// [`Error::QuaternionNorm`], [`Error::InvalidInput`] (a tolerance outside `[0, 1)`).
pub fn parse_clip(bytes: &[u8], file: &str, options: &ParseOptions) -> Result<Clip> {
    let tol = options.quaternion_norm_tolerance;
    if !(0.0..1.0).contains(&tol) {
        return Err(Error::InvalidInput {
            what: "quaternion_norm_tolerance",
            reason: format!("{tol} is not in [0, 1)"),
        });
    }
    let root: Value = serde_json::from_slice(bytes).map_err(|e| Error::Json {
        file: file.to_string(),
        line: e.line(),
        column: e.column(),
        reason: e.to_string(),
    })?;
    let (loop_mode, frames_v) = clip_header(&root, file)?;
    let n = frames_v.len();
    let mut frames = Vec::with_capacity(n);
    let mut norms = NormReport {
        deviations: Vec::with_capacity(n * 9),
        max_deviation: 0.0,
        worst_frame: 0,
        worst_joint: "root_orientation",
    };
    for (i, fv) in frames_v.iter().enumerate() {
        let row = frame_row(fv, file, i, n)?;
        let mut quat_at = |off: usize, joint: &'static str| -> Result<Quat> {
            let q = [row[off], row[off + 1], row[off + 2], row[off + 3]];
            let norm = quat::norm(&q);
            let dev = (norm - 1.0).abs();
            if dev > tol {
                return Err(Error::QuaternionNorm {
                    file: file.to_string(),
                    frame: i,
                    joint,
                    norm,
                    tolerance: tol,
                });
            }
            norms.deviations.push(dev);
            if dev > norms.max_deviation {
                (norms.max_deviation, norms.worst_frame, norms.worst_joint) = (dev, i, joint);
            }
            Ok([q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm])
        };
        let root_orientation = quat_at(4, "root_orientation")?;
        let mut joints = [JointValue::Revolute(0.0); 12];
        let mut off = JOINTS_OFFSET;
        for (slot, j) in joints.iter_mut().zip(JOINTS) {
            *slot = match j.kind {
                JointKind::Spherical => JointValue::Spherical(quat_at(off, j.name)?),
                JointKind::Revolute => JointValue::Revolute(row[off]),
            };
            off += j.kind.width();
        }
        frames.push(Frame {
            duration: row[0],
            root_position: [row[1], row[2], row[3]],
            root_orientation,
            joints,
        });
    }
    Ok(Clip {
        name: file.to_string(),
        loop_mode,
        frames,
        norms,
    })
}

/// The clip's `Loop` mode and its array of at least [`MIN_FRAMES`] frames.
fn clip_header<'v>(root: &'v Value, file: &str) -> Result<(LoopMode, &'v Vec<Value>)> {
    let obj = root.as_object().ok_or_else(|| {
        field(
            file,
            None,
            "<top level>",
            format!("expected an object, found {}", json_kind(root)),
        )
    })?;
    let loop_mode = match obj.get("Loop") {
        Some(Value::String(s)) if s == "wrap" => LoopMode::Wrap,
        Some(Value::String(s)) if s == "none" => LoopMode::None,
        Some(v) => {
            return Err(field(
                file,
                None,
                "Loop",
                format!("expected \"wrap\" or \"none\", found {v}"),
            ))
        }
        None => return Err(field(file, None, "Loop", "missing")),
    };
    let frames_v = match obj.get("Frames") {
        Some(Value::Array(a)) => a,
        Some(v) => {
            return Err(field(
                file,
                None,
                "Frames",
                format!("expected an array of frames, found {}", json_kind(v)),
            ))
        }
        None => return Err(field(file, None, "Frames", "missing")),
    };
    if frames_v.len() < MIN_FRAMES {
        return Err(field(
            file,
            None,
            "Frames",
            format!(
                "{} frame(s), at least {MIN_FRAMES} are needed",
                frames_v.len()
            ),
        ));
    }
    Ok((loop_mode, frames_v))
}

/// Frame `i` of `n` as its [`FRAME_WIDTH`] finite numbers, with a valid duration.
fn frame_row(fv: &Value, file: &str, i: usize, n: usize) -> Result<[f64; FRAME_WIDTH]> {
    let arr = fv.as_array().ok_or_else(|| {
        field(
            file,
            Some(i),
            "<frame>",
            format!(
                "expected an array of {FRAME_WIDTH} numbers, found {}",
                json_kind(fv)
            ),
        )
    })?;
    if arr.len() != FRAME_WIDTH {
        return Err(field(
            file,
            Some(i),
            "<frame>",
            format!(
                "{} numbers, the DeepMimic humanoid has {FRAME_WIDTH} (duration 1, root \
                 position 3, root orientation 4, 8 spherical joints x 4, 4 revolute joints x 1)",
                arr.len()
            ),
        ));
    }
    let mut row = [0.0f64; FRAME_WIDTH];
    for (j, v) in arr.iter().enumerate() {
        row[j] = v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
            field(
                file,
                Some(i),
                column_name(j),
                format!("entry {j} of the frame is {v}, expected a finite number"),
            )
        })?;
    }
    let duration = row[0];
    if duration < 0.0 || (duration == 0.0 && i + 1 < n) {
        return Err(field(
            file,
            Some(i),
            "duration",
            format!("{duration} s; every frame but the last must last > 0 s (the last may be 0)"),
        ));
    }
    Ok(row)
}

/// The name of entry `j` of a frame (for error messages).
fn column_name(j: usize) -> &'static str {
    match j {
        0 => "duration",
        1..=3 => "root_position",
        4..=7 => "root_orientation",
        _ => {
            let mut off = JOINTS_OFFSET;
            for jt in JOINTS {
                if j < off + jt.kind.width() {
                    return jt.name;
                }
                off += jt.kind.width();
            }
            "<frame>"
        }
    }
}

impl Clip {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Always false (a clip has at least [`MIN_FRAMES`] frames).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Time of each frame in seconds, `t_0 = 0`, `t_(i+1) = t_i + d_i`.
    pub fn times(&self) -> Vec<f64> {
        let mut t = Vec::with_capacity(self.frames.len());
        let mut acc = 0.0;
        for f in &self.frames {
            t.push(acc);
            acc += f.duration;
        }
        t
    }

    /// Time of the last frame, seconds (the sum of all durations but the last).
    pub fn duration(&self) -> f64 {
        self.frames[..self.frames.len() - 1]
            .iter()
            .map(|f| f.duration)
            .sum()
    }

    /// The sample period: the mean duration of frames `0..n-1` (the last is not used), if every
    /// one of them is within `rel_tolerance` (relative, `>= 0`) of frame 0's; else
    /// [`Error::NonUniformSampling`] naming the first frame that is not. Default tolerance
    /// [`DEFAULT_DT_REL_TOLERANCE`].
    pub fn dt(&self, rel_tolerance: f64) -> Result<f64> {
        if !(rel_tolerance.is_finite() && rel_tolerance >= 0.0) {
            return Err(Error::InvalidInput {
                what: "dt_rel_tolerance",
                reason: format!("{rel_tolerance} must be finite and >= 0"),
            });
        }
        let used = &self.frames[..self.frames.len() - 1];
        let d0 = used[0].duration;
        for (i, f) in used.iter().enumerate() {
            if (f.duration - d0).abs() > rel_tolerance * d0 {
                return Err(Error::NonUniformSampling {
                    clip: self.name.clone(),
                    frame: i,
                    duration: f.duration,
                    dt: d0,
                    tolerance: rel_tolerance,
                });
            }
        }
        Ok(used.iter().map(|f| f.duration).sum::<f64>() / used.len() as f64)
    }

    /// The clip resampled at the uniform period `dt` (seconds, finite, `> 0`): frames at
    /// `0, dt, 2 dt, ...` up to the last frame's time ([`RESAMPLE_END_SLACK`]), each
    /// interpolated between the two frames around it: positions and hinge angles linearly,
    /// quaternions by [`quat::slerp`] along the shorter arc. Durations become `dt` (0 for the
    /// last frame); [`Clip::norms`] is kept (it describes the file).
    pub fn resampled(&self, dt: f64) -> Result<Clip> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidInput {
                what: "dt",
                reason: format!("{dt} must be finite and > 0"),
            });
        }
        let times = self.times();
        let end = *times.last().unwrap_or(&0.0);
        let steps = end / dt;
        let count = if (steps - steps.round()).abs() <= RESAMPLE_END_SLACK {
            steps.round()
        } else {
            steps.floor()
        } as usize
            + 1;
        if count < MIN_FRAMES {
            return Err(Error::InvalidInput {
                what: "dt",
                reason: format!(
                    "{dt} s is longer than the clip ({end} s): fewer than {MIN_FRAMES} frames"
                ),
            });
        }
        let mut frames = Vec::with_capacity(count);
        let mut seg = 0usize;
        for j in 0..count {
            let t = (j as f64 * dt).min(end);
            while seg + 2 < times.len() && times[seg + 1] <= t {
                seg += 1;
            }
            let (a, b) = (&self.frames[seg], &self.frames[seg + 1]);
            let u = ((t - times[seg]) / a.duration).clamp(0.0, 1.0);
            let lerp = |x: f64, y: f64| x + u * (y - x);
            let mut joints = a.joints;
            for (o, jb) in joints.iter_mut().zip(b.joints.iter()) {
                *o = match (*o, *jb) {
                    (JointValue::Spherical(qa), JointValue::Spherical(qb)) => {
                        JointValue::Spherical(quat::slerp(&qa, &qb, u))
                    }
                    (JointValue::Revolute(xa), JointValue::Revolute(xb)) => {
                        JointValue::Revolute(lerp(xa, xb))
                    }
                    // Frames of one clip share the layout.
                    (o, _) => o,
                };
            }
            frames.push(Frame {
                duration: if j + 1 < count { dt } else { 0.0 },
                root_position: [
                    lerp(a.root_position[0], b.root_position[0]),
                    lerp(a.root_position[1], b.root_position[1]),
                    lerp(a.root_position[2], b.root_position[2]),
                ],
                root_orientation: quat::slerp(&a.root_orientation, &b.root_orientation, u),
                joints,
            });
        }
        Ok(Clip {
            name: self.name.clone(),
            loop_mode: self.loop_mode,
            frames,
            norms: self.norms.clone(),
        })
    }
}
