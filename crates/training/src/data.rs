//! Training data: delay-embedded trajectories stacked as rows, and the per-epoch noise.

use candle_core::{Device, Tensor};
use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::normal;
use crate::{Error, Result};

/// Delay-embedded training trajectories (each `n_d x N_i`, columns = delay states, oldest first).
#[derive(Debug, Clone)]
pub struct TrainingData {
    names: Vec<String>,
    lengths: Vec<usize>,
    nd: usize,
    /// All states as rows, trajectory by trajectory, row-major (`sum N_i x n_d`).
    rows: Vec<f64>,
}

impl TrainingData {
    /// From already embedded trajectories.
    ///
    /// # Errors
    /// [`Error::Data`] if there are none, the row counts differ, a trajectory has fewer than 2
    /// states, or an entry is not finite.
    pub fn from_delay_mats(trajs: &[(String, MatRef<'_, f64>)]) -> Result<Self> {
        let Some((_, first)) = trajs.first() else {
            return Err(Error::Data {
                what: "no training trajectories".into(),
            });
        };
        let nd = first.nrows();
        let mut rows = Vec::new();
        let mut lengths = Vec::new();
        for (name, x) in trajs {
            if x.nrows() != nd {
                return Err(Error::Data {
                    what: format!("{name} has {} rows, the first trajectory {nd}", x.nrows()),
                });
            }
            if x.ncols() < 2 {
                return Err(Error::Data {
                    what: format!("{name} has {} delay states, need >= 2", x.ncols()),
                });
            }
            for j in 0..x.ncols() {
                for i in 0..nd {
                    let v = x[(i, j)];
                    if !v.is_finite() {
                        return Err(Error::Data {
                            what: format!("{name} has a non-finite entry at ({i}, {j})"),
                        });
                    }
                    rows.push(v);
                }
            }
            lengths.push(x.ncols());
        }
        Ok(Self {
            names: trajs.iter().map(|(n, _)| n.clone()).collect(),
            lengths,
            nd,
            rows,
        })
    }

    /// Embeds measurement-space trajectories (`n x T`) with `delays` delay coordinates.
    ///
    /// # Errors
    /// Embedding errors, then as [`TrainingData::from_delay_mats`].
    pub fn from_trajectories(trajs: &[(String, MatRef<'_, f64>)], delays: usize) -> Result<Self> {
        let embedded: Vec<(String, Mat<f64>)> = trajs
            .iter()
            .map(|(n, x)| Ok((n.clone(), delay_coordinates::embed(*x, delays)?)))
            .collect::<Result<_>>()?;
        let views: Vec<(String, MatRef<'_, f64>)> = embedded
            .iter()
            .map(|(n, m)| (n.clone(), m.as_ref()))
            .collect();
        Self::from_delay_mats(&views)
    }

    /// Trajectory names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Delay states per trajectory.
    pub fn lengths(&self) -> &[usize] {
        &self.lengths
    }

    /// n_d, the delay-state dimension.
    pub fn state_dim(&self) -> usize {
        self.nd
    }

    /// Total number of delay states.
    pub fn total_states(&self) -> usize {
        self.lengths.iter().sum()
    }

    /// The clean states as a `sum N_i x n_d` tensor.
    pub fn clean(&self, device: &Device) -> Result<Tensor> {
        Ok(Tensor::from_vec(
            self.rows.clone(),
            (self.total_states(), self.nd),
            device,
        )?)
    }

    /// The states plus this epoch's noise ([`EpochNoise`]: `N(0, sigma^2)` on every component,
    /// each trajectory from its own position of the epoch's stream). Depends only on
    /// `(seed, epoch)`, so a resumed run redraws the same noise. `sigma = 0` returns the clean
    /// states.
    pub fn noisy(&self, sigma: f64, seed: u64, epoch: usize, device: &Device) -> Result<Tensor> {
        let mut v = Vec::new();
        self.noisy_into(sigma, seed, epoch, &mut v);
        Ok(Tensor::from_vec(v, (self.total_states(), self.nd), device)?)
    }

    /// The values of [`TrainingData::noisy`] written into `out` (cleared first; row-major
    /// `sum N_i x n_d`), reusing its allocation.
    pub fn noisy_into(&self, sigma: f64, seed: u64, epoch: usize, out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(&self.rows);
        if sigma == 0.0 {
            return;
        }
        let noise = EpochNoise { sigma, seed, epoch };
        let mut off = 0;
        for (i, &n) in self.lengths.iter().enumerate() {
            noise.add(i, 0, &mut out[off..off + n * self.nd]);
            off += n * self.nd;
        }
    }

    /// The clean states, row-major `sum N_i x n_d`.
    pub fn clean_rows(&self) -> &[f64] {
        &self.rows
    }
}

/// `ChaCha8Rng::seed_from_u64(seed)` switched to `stream`.
pub fn noise_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// ChaCha words (32 bits each) reserved for one trajectory's noise in an epoch's stream: trajectory
/// `i` starts at word `i * NOISE_WORDS_PER_TRAJECTORY`. A standard normal takes exactly one word
/// (a Box-Muller pair two: draw `j` belongs to the pair at word `i * NOISE_WORDS_PER_TRAJECTORY +
/// 2 floor(j / 2)`), so a trajectory may have up to `2^40` (about 1.1e12) noisy entries before its
/// draws would overlap the next one's.
pub const NOISE_WORDS_PER_TRAJECTORY: u128 = 1 << 40;

/// One epoch's training noise: `sigma z` with `z` standard normal (Box-Muller on ChaCha8 words,
/// one word per draw, vectorised: see the `normal` module) on every component of every delay
/// state. Trajectory `i`'s draws come from [`noise_rng`]`(seed, 1 + epoch)` at word position
/// `i * `[`NOISE_WORDS_PER_TRAJECTORY`] (stream 0 is the weight initialisation), in row-major
/// order of its states (state by state, component by component). Each trajectory's noise is thus
/// independent of the others' and can be drawn by whichever thread holds that trajectory, and any
/// range of a trajectory's draws (say the rows `r0..r1`: draws `r0 n_d..r1 n_d`) can be drawn on
/// its own, with the same values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochNoise {
    /// Standard deviation (`> 0`; `0` means no noise and is handled by the callers).
    pub sigma: f64,
    /// The run's seed.
    pub seed: u64,
    /// The 1-based epoch.
    pub epoch: usize,
}

impl EpochNoise {
    /// Adds `sigma z_{first + k}` of trajectory `traj` to `values[k]`, for every `k`: the draws
    /// `first..first + values.len()` of that trajectory, in row-major order of its states (rows
    /// `r0..` of a trajectory of `n_d` columns start at `first = r0 n_d`). The values do not depend
    /// on how a trajectory's draws are split between calls: `add(t, 0, &mut v[..a])` then
    /// `add(t, a, &mut v[a..])` gives the bits of `add(t, 0, &mut v)` for every `a`.
    ///
    /// # Panics
    /// If `first + values.len()` exceeds [`NOISE_WORDS_PER_TRAJECTORY`] (the trajectory's region).
    pub fn add(&self, traj: usize, first: usize, values: &mut [f64]) {
        assert!(
            (first as u128 + values.len() as u128) <= NOISE_WORDS_PER_TRAJECTORY,
            "EpochNoise::add: draws {first}.. +{} past the trajectory's region",
            values.len()
        );
        let mut rng = noise_rng(self.seed, 1 + self.epoch as u64);
        normal::add_normals(
            &mut rng,
            traj as u128 * NOISE_WORDS_PER_TRAJECTORY,
            first,
            self.sigma,
            values,
        );
    }
}
