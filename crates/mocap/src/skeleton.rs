//! The joint layout of the DeepMimic humanoid (`humanoid3d`) and of a clip frame.
//!
//! A frame is 44 numbers: the duration (1), the root position (3), the root orientation
//! quaternion (4, `w x y z`), then the 12 joints of [`JOINTS`] in this order, each a quaternion
//! (4, `w x y z`, rotation of the child body relative to its parent) for a spherical joint or
//! an angle (1, radians) for a revolute (hinge) joint:
//!
//! | # | joint | kind | numbers | offset in the frame |
//! |---|---|---|---|---|
//! | - | duration | - | 1 | 0 |
//! | - | root position | - | 3 | 1 |
//! | - | root orientation | quaternion | 4 | 4 |
//! | 0 | chest | spherical | 4 | 8 |
//! | 1 | neck | spherical | 4 | 12 |
//! | 2 | right_hip | spherical | 4 | 16 |
//! | 3 | right_knee | revolute | 1 | 20 |
//! | 4 | right_ankle | spherical | 4 | 21 |
//! | 5 | right_shoulder | spherical | 4 | 25 |
//! | 6 | right_elbow | revolute | 1 | 29 |
//! | 7 | left_hip | spherical | 4 | 30 |
//! | 8 | left_knee | revolute | 1 | 34 |
//! | 9 | left_ankle | spherical | 4 | 35 |
//! | 10 | left_shoulder | spherical | 4 | 39 |
//! | 11 | left_elbow | revolute | 1 | 43 |
//!
//! Total 1 + 3 + 4 + 8 x 4 + 4 x 1 = 44 = [`FRAME_WIDTH`]. Source: the DeepMimic character file
//! `humanoid3d.txt` (Peng et al. 2018) and pybullet's `humanoid_pose_interpolator.py`, which
//! reads the frames in this order; the widths are checked against every clip in the tests.
//! In joint space ([`crate::joint_space`]) a spherical joint becomes 3 coordinates (its
//! rotation vector) and a revolute joint 1, so the 12 joints give
//! [`JOINT_SPACE_DIM`] = 8 x 3 + 4 = 28 coordinates.

/// Kind of a joint of the humanoid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Ball joint: a unit quaternion `w x y z` (4 numbers in the file, 3 degrees of freedom).
    Spherical,
    /// Hinge: one angle in radians (1 number, 1 degree of freedom).
    Revolute,
}

impl JointKind {
    /// Numbers the joint takes in a frame (4 or 1).
    pub const fn width(self) -> usize {
        match self {
            JointKind::Spherical => 4,
            JointKind::Revolute => 1,
        }
    }
    /// Degrees of freedom, i.e. joint-space coordinates (3 or 1).
    pub const fn dof(self) -> usize {
        match self {
            JointKind::Spherical => 3,
            JointKind::Revolute => 1,
        }
    }
}

/// One joint of the humanoid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Joint {
    /// Name (`snake_case`, used in coordinate names and error messages).
    pub name: &'static str,
    /// Spherical or revolute.
    pub kind: JointKind,
}

const fn sph(name: &'static str) -> Joint {
    Joint {
        name,
        kind: JointKind::Spherical,
    }
}
const fn rev(name: &'static str) -> Joint {
    Joint {
        name,
        kind: JointKind::Revolute,
    }
}

/// The 12 joints after the root, in file order (table in the module doc).
pub const JOINTS: [Joint; 12] = [
    sph("chest"),
    sph("neck"),
    sph("right_hip"),
    rev("right_knee"),
    sph("right_ankle"),
    sph("right_shoulder"),
    rev("right_elbow"),
    sph("left_hip"),
    rev("left_knee"),
    sph("left_ankle"),
    sph("left_shoulder"),
    rev("left_elbow"),
];

/// Numbers per frame: duration, root position, root quaternion and the 12 joints.
pub const FRAME_WIDTH: usize = 1 + 3 + 4 + joints_width();

/// Joint-space coordinates of the 12 joints (root excluded): 8 x 3 + 4 x 1 = 28.
pub const JOINT_SPACE_DIM: usize = joints_dof();

/// Offset of the first joint (chest) in a frame.
pub const JOINTS_OFFSET: usize = 8;

const fn joints_width() -> usize {
    let mut i = 0;
    let mut w = 0;
    while i < JOINTS.len() {
        w += JOINTS[i].kind.width();
        i += 1;
    }
    w
}

const fn joints_dof() -> usize {
    let mut i = 0;
    let mut w = 0;
    while i < JOINTS.len() {
        w += JOINTS[i].kind.dof();
        i += 1;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_widths_and_offsets_match_the_table() {
        assert_eq!(FRAME_WIDTH, 44);
        assert_eq!(JOINT_SPACE_DIM, 28);
        let revolute: Vec<&str> = JOINTS
            .iter()
            .filter(|j| j.kind == JointKind::Revolute)
            .map(|j| j.name)
            .collect();
        assert_eq!(
            revolute,
            ["right_knee", "right_elbow", "left_knee", "left_elbow"]
        );
        // Offsets of the table in the module doc.
        let mut off = JOINTS_OFFSET;
        let mut offsets = Vec::new();
        for j in JOINTS {
            offsets.push(off);
            off += j.kind.width();
        }
        assert_eq!(offsets, [8, 12, 16, 20, 21, 25, 29, 30, 34, 35, 39, 43]);
        assert_eq!(off, FRAME_WIDTH);
    }
}
