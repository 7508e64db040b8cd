//! `[augmentation]`: extra aDMD training trajectories made from the training letters only.
//!
//! The number of training *letters* stays the protocol's (7 by default); augmentation only adds
//! more trajectories of those letters:
//! - `all_demos`: every demonstration of each training letter (LASA has 7 per shape), each
//!   prepared exactly as the protocol prepares its chosen demonstration (same per-shape scaling,
//!   same subsampling);
//! - `rotations = R`: each of those trajectories also rotated about the origin by `2 pi k / R`,
//!   `k = 1..R-1` (LASA's demonstrations all end at the origin, so a rotation about it maps a
//!   demonstration onto a valid one with the same goal). 2-D trajectories only.
//!
//! Evaluation never sees augmented trajectories: every letter is still evaluated on the protocol's
//! demonstration.

use anyhow::{ensure, Context};
use faer::Mat;
use protocol::{Letter, Protocol};
use serde::{Deserialize, Serialize};

/// The augmentation settings (defaults: none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AugmentationConfig {
    /// Train on every demonstration of each training letter, not only the protocol's.
    pub all_demos: bool,
    /// Rotated copies about the origin: `R` angles `2 pi k / R`, `k = 0..R-1` (1 = none).
    pub rotations: usize,
}

impl Default for AugmentationConfig {
    fn default() -> Self {
        Self {
            all_demos: false,
            rotations: 1,
        }
    }
}

impl AugmentationConfig {
    /// Checks the values.
    pub fn check(&self) -> anyhow::Result<()> {
        ensure!(
            (1..=64).contains(&self.rotations),
            "invalid augmentation.rotations = {}: use 1 (none) to 64",
            self.rotations
        );
        Ok(())
    }

    /// The aDMD training set: the protocol's training letters plus their augmentations, as named
    /// trajectories (scaled units, `n x T`).
    pub fn training_set(
        &self,
        protocol: &Protocol,
        lasa: &lasa::Lasa,
        letters: &[Letter],
    ) -> anyhow::Result<Vec<(String, Mat<f64>)>> {
        self.check()?;
        let train: Vec<&Letter> = letters.iter().filter(|l| l.train).collect();
        let mut base: Vec<(String, Mat<f64>)> = train
            .iter()
            .map(|l| (l.name.clone(), l.traj.clone()))
            .collect();
        if self.all_demos {
            let shapes = train
                .iter()
                .map(|l| lasa.shape(&l.name))
                .collect::<Result<Vec<_>, _>>()
                .context("cannot read the training letters' files")?;
            let demos = shapes.iter().map(|s| s.demos.len()).min().unwrap_or(0);
            for demo in 0..demos {
                if demo == protocol.params().demo_index {
                    continue;
                }
                let mut params = protocol.params().clone();
                params.demo_index = demo;
                params.shapes = train.iter().map(|l| l.name.clone()).collect();
                // Same split rule on the shortened list: mark every letter as training by
                // preparing them directly.
                params.train_every = 1;
                let prepared = params
                    .check()
                    .context("augmentation: protocol for another demonstration")?
                    .prepare(&shapes)?;
                for l in prepared {
                    base.push((format!("{} demo {}", l.name, demo + 1), l.traj));
                }
            }
        }
        rotate_all(base, self.rotations)
    }
}

/// Each trajectory followed by its copies rotated about the origin by `2 pi k / rotations`,
/// `k = 1..rotations-1`.
pub fn rotate_all(
    base: Vec<(String, Mat<f64>)>,
    rotations: usize,
) -> anyhow::Result<Vec<(String, Mat<f64>)>> {
    if rotations <= 1 {
        return Ok(base);
    }
    let mut out = Vec::with_capacity(base.len() * rotations);
    for (name, traj) in base {
        ensure!(
            traj.nrows() == 2,
            "augmentation.rotations needs 2-D trajectories; {name} has {} rows",
            traj.nrows()
        );
        for k in 0..rotations {
            let angle = std::f64::consts::TAU * k as f64 / rotations as f64;
            let (s, c) = angle.sin_cos();
            let rotated = Mat::from_fn(2, traj.ncols(), |i, j| {
                let (x, y) = (traj[(0, j)], traj[(1, j)]);
                if i == 0 {
                    c * x - s * y
                } else {
                    s * x + c * y
                }
            });
            let label = if k == 0 {
                name.clone()
            } else {
                format!("{name} rot {k}/{rotations}")
            };
            out.push((label, rotated));
        }
    }
    Ok(out)
}

/// The [`training::TrainingData`] of a training set.
pub fn training_data(
    set: &[(String, Mat<f64>)],
    delays: usize,
) -> anyhow::Result<training::TrainingData> {
    let refs: Vec<(String, faer::MatRef<'_, f64>)> =
        set.iter().map(|(n, m)| (n.clone(), m.as_ref())).collect();
    Ok(training::TrainingData::from_trajectories(&refs, delays)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_are_checked() {
        let bad = AugmentationConfig {
            all_demos: false,
            rotations: 0,
        };
        assert!(bad.check().unwrap_err().to_string().contains("rotations"));
    }

    #[test]
    fn rotations_keep_the_origin_and_lengths_and_quarter_turns_are_exact() {
        let traj = Mat::from_fn(2, 5, |i, j| if i == 0 { j as f64 } else { 1.0 - j as f64 });
        let out = rotate_all(vec![("a".into(), traj.clone())], 4).unwrap();
        assert_eq!(out.len(), 4);
        assert_eq!(out[0].1, traj);
        for (_, r) in &out {
            for j in 0..5 {
                let n0 = traj[(0, j)].hypot(traj[(1, j)]);
                let n1 = r[(0, j)].hypot(r[(1, j)]);
                assert!((n0 - n1).abs() < 1e-12);
            }
        }
        // A quarter turn maps (x, y) to (-y, x).
        for j in 0..5 {
            assert!((out[1].1[(0, j)] + traj[(1, j)]).abs() < 1e-12);
            assert!((out[1].1[(1, j)] - traj[(0, j)]).abs() < 1e-12);
        }
        let three = Mat::<f64>::zeros(3, 4);
        assert!(rotate_all(vec![("b".into(), three)], 2).is_err());
    }
}
