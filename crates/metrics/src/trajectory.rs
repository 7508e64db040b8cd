//! The paper's appendix errors `E_lin` and `E_pred` for one trajectory, with typed divergence.
//!
//! For a reconstruction `r_1 .. r_N` of the truth `y_1 .. y_N` (columns; for the paper
//! `r_m = K^m g(x_1)`, `y_m = g(x_{m+1})` for `E_lin`, and `r_m = h(K^m g(x_1))`, `y_m = x_{m+1}`
//! for `E_pred`), the per-step error is the MSE over the compared vector's dimensions,
//! `e_m = (1/k) sum_j (r_mj - y_mj)^2`, and
//! `E = sum_m e_m` (the paper's definition, [`TrajectoryError::sum`]); the mean over steps,
//! `E / N`, is reported alongside ([`TrajectoryError::mean`]).
//!
//! A reconstruction with a non-finite value, or whose error overflows, is not an error value but
//! [`Measured::Diverged`]: callers count such trajectories instead of averaging NaN or infinity.

use faer::MatRef;

/// A finite trajectory error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryError {
    /// `E = sum_m e_m`, the paper's appendix definition.
    pub sum: f64,
    /// `E / steps`, the mean per-step MSE.
    pub mean: f64,
    /// Number of compared steps `N`.
    pub steps: usize,
}

/// Why a reconstruction was classified as diverged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DivergenceKind {
    /// The reconstruction itself contains NaN or infinity.
    NonFiniteRollout,
    /// The reconstruction is finite but its squared error overflows `f64`.
    ErrorOverflow,
}

/// A diverged reconstruction (or, after aggregation, a set of reconstructions some of which diverged).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Divergence {
    /// Why the first diverged reconstruction diverged.
    pub kind: DivergenceKind,
    /// 1-based step at which the (earliest) divergence was detected.
    pub first_step: usize,
    /// How many reconstructions diverged.
    pub diverged: usize,
    /// How many reconstructions were aggregated (1 for a single reconstruction).
    pub total: usize,
    /// Mean error over the reconstructions that stayed finite, if any (information only: never
    /// used as the aggregate).
    pub finite_mean: Option<TrajectoryError>,
}

/// The outcome of measuring one reconstruction (or an aggregate of several).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Measured {
    /// All values finite.
    Finite(TrajectoryError),
    /// At least one reconstruction was non-finite or overflowed.
    Diverged(Divergence),
}

impl Measured {
    /// The finite error, if any.
    #[must_use]
    pub fn finite(&self) -> Option<TrajectoryError> {
        match self {
            Self::Finite(e) => Some(*e),
            Self::Diverged(_) => None,
        }
    }

    /// `E` (the paper's sum over steps), if finite.
    #[must_use]
    pub fn sum(&self) -> Option<f64> {
        self.finite().map(|e| e.sum)
    }

    /// Mean per-step MSE, if finite.
    #[must_use]
    pub fn mean(&self) -> Option<f64> {
        self.finite().map(|e| e.mean)
    }

    /// True for [`Measured::Diverged`].
    #[must_use]
    pub fn is_diverged(&self) -> bool {
        matches!(self, Self::Diverged(_))
    }
}

/// The paper's two errors of one (single, or aggregated noisy) reconstruction: what every
/// method's per-demo evaluation reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconstructionErrors {
    /// `E_pred`, measurement space (scaled units).
    pub pred: Measured,
    /// `E_lin`, the method's own observable space: not comparable across methods. A method
    /// without an observable space (the DMP) or whose observables are its states (Hankel DMD)
    /// repeats `pred` here.
    pub lin: Measured,
}

impl ReconstructionErrors {
    /// Both errors equal to `e` (methods whose observable space is the measurement space).
    #[must_use]
    pub fn both(e: Measured) -> Self {
        Self { pred: e, lin: e }
    }
}

/// Streams the per-step MSEs of one reconstruction, step by step.
#[derive(Debug, Clone, Default)]
pub struct ErrorAccumulator {
    sum: f64,
    steps: usize,
    diverged: Option<(DivergenceKind, usize)>,
}

impl ErrorAccumulator {
    /// An empty accumulator.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds step `steps + 1`: the MSE between the reconstructed vector `pred` and the truth `truth`.
    ///
    /// # Panics
    /// If the lengths differ or are zero (caller bug).
    #[track_caller]
    pub fn push(&mut self, pred: &[f64], truth: &[f64]) {
        assert_eq!(
            pred.len(),
            truth.len(),
            "ErrorAccumulator::push: lengths differ"
        );
        assert!(!pred.is_empty(), "ErrorAccumulator::push: empty vectors");
        self.steps += 1;
        if self.diverged.is_some() {
            return;
        }
        let mut s = 0.0;
        let mut finite = true;
        for (p, t) in pred.iter().zip(truth) {
            finite &= p.is_finite();
            let d = p - t;
            s += d * d;
        }
        self.record(finite, s / pred.len() as f64);
    }

    /// Adds one step from an iterator of `(pred, truth)` pairs (for strided data).
    ///
    /// # Panics
    /// If the iterator is empty (caller bug).
    #[track_caller]
    pub fn push_pairs(&mut self, pairs: impl Iterator<Item = (f64, f64)>) {
        self.steps += 1;
        if self.diverged.is_some() {
            return;
        }
        let (mut s, mut n, mut finite) = (0.0, 0usize, true);
        for (p, t) in pairs {
            finite &= p.is_finite();
            let d = p - t;
            s += d * d;
            n += 1;
        }
        assert!(n > 0, "ErrorAccumulator::push_pairs: empty step");
        self.record(finite, s / n as f64);
    }

    fn record(&mut self, finite: bool, mse: f64) {
        if !finite {
            self.diverged = Some((DivergenceKind::NonFiniteRollout, self.steps));
        } else if !mse.is_finite() || !(self.sum + mse).is_finite() {
            self.diverged = Some((DivergenceKind::ErrorOverflow, self.steps));
        } else {
            self.sum += mse;
        }
    }

    /// Number of steps pushed.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The error of the pushed steps.
    ///
    /// # Panics
    /// If no step was pushed (caller bug).
    #[track_caller]
    #[must_use]
    pub fn finish(&self) -> Measured {
        assert!(self.steps > 0, "ErrorAccumulator::finish: no steps");
        match self.diverged {
            None => Measured::Finite(TrajectoryError {
                sum: self.sum,
                mean: self.sum / self.steps as f64,
                steps: self.steps,
            }),
            Some((kind, first_step)) => Measured::Diverged(Divergence {
                kind,
                first_step,
                diverged: 1,
                total: 1,
                finite_mean: None,
            }),
        }
    }
}

/// Streams the per-step MSEs of `B` reconstructions at once, with the reconstructions as *rows*
/// (step `m`: a `B x d` block, row `b` = reconstruction `b`). Same results and divergence typing
/// as one [`ErrorAccumulator`] per reconstruction, but vectorises over the batch.
#[derive(Debug, Clone)]
pub struct BatchErrorAccumulator {
    sums: Vec<f64>,
    step_sq: Vec<f64>,
    /// Scratch for the fast path: `sums + step_sq / width`.
    next_sums: Vec<f64>,
    /// True once any reconstruction diverged (then every step takes the per-row path).
    any_diverged: bool,
    diverged: Vec<Option<(DivergenceKind, usize)>>,
    steps: usize,
}

impl BatchErrorAccumulator {
    /// An empty accumulator for `batch` reconstructions.
    #[must_use]
    pub fn new(batch: usize) -> Self {
        Self {
            sums: vec![0.0; batch],
            step_sq: vec![0.0; batch],
            next_sums: vec![0.0; batch],
            any_diverged: false,
            diverged: vec![None; batch],
            steps: 0,
        }
    }

    /// Adds one step: `pred` is `B x d` (row `b` = reconstruction `b` at this step), `truth` the
    /// `d` true values.
    ///
    /// # Panics
    /// If `pred.nrows() != B`, `pred.ncols() != truth.len()` or `d == 0` (caller bug).
    #[track_caller]
    pub fn push(&mut self, pred: MatRef<'_, f64>, truth: &[f64]) {
        let batch = self.sums.len();
        assert_eq!(
            pred.nrows(),
            batch,
            "BatchErrorAccumulator::push: wrong batch size"
        );
        assert_eq!(
            pred.ncols(),
            truth.len(),
            "BatchErrorAccumulator::push: widths differ"
        );
        assert!(!truth.is_empty(), "BatchErrorAccumulator::push: empty step");
        self.steps += 1;
        // Column slices on the stack for up to `STACK_COLS` columns (no allocation per step).
        const STACK_COLS: usize = 32;
        let mut stack: [&[f64]; STACK_COLS] = [&[]; STACK_COLS];
        let mut heap: Vec<&[f64]> = Vec::new();
        let cols: &mut [&[f64]] = if truth.len() <= STACK_COLS {
            &mut stack[..truth.len()]
        } else {
            heap.resize(truth.len(), &[]);
            &mut heap
        };
        let mut contiguous = true;
        for (j, c) in cols.iter_mut().enumerate() {
            match pred.col(j).try_as_col_major() {
                Some(col) => *c = col.as_slice(),
                None => {
                    contiguous = false;
                    break;
                }
            }
        }
        if contiguous {
            accumulate_sq(&mut self.step_sq, cols, truth);
        } else {
            self.step_sq.iter_mut().for_each(|v| *v = 0.0);
            for (j, &t) in truth.iter().enumerate() {
                let c = pred.col(j);
                for (b, acc) in self.step_sq.iter_mut().enumerate() {
                    let d = c[b] - t;
                    *acc += d * d;
                }
            }
        }
        self.record_step(pred);
    }

    /// Adds one step whose squared errors the caller has already computed (for example fused
    /// into a rollout kernel): `pred` is the `B x d` block of this step and `step_sq[b]` must be
    /// `sum_j (pred[b, j] - truth_j)^2` summed over `j` in ascending order from `0.0` (one
    /// rounded multiply and one rounded add per term), which makes the result bit-identical to
    /// [`push`](Self::push) with the same truth. `pred` is read only to classify a divergence
    /// (non-finite rollout or overflow) and for its width `d`.
    ///
    /// # Panics
    /// If `pred.nrows() != B`, `step_sq.len() != B` or `d == 0` (caller bug).
    #[track_caller]
    pub fn push_squared(&mut self, pred: MatRef<'_, f64>, step_sq: &[f64]) {
        let batch = self.sums.len();
        assert_eq!(
            pred.nrows(),
            batch,
            "BatchErrorAccumulator::push_squared: wrong batch size"
        );
        assert_eq!(
            step_sq.len(),
            batch,
            "BatchErrorAccumulator::push_squared: wrong number of squared errors"
        );
        assert!(
            pred.ncols() > 0,
            "BatchErrorAccumulator::push_squared: empty step"
        );
        self.steps += 1;
        self.step_sq.copy_from_slice(step_sq);
        self.record_step(pred);
    }

    /// Classifies and adds the step whose squared errors are in `self.step_sq` (`steps` already
    /// counts it); `pred` (`B x d`) is read only on the divergence path.
    fn record_step(&mut self, pred: MatRef<'_, f64>) {
        let batch = self.sums.len();
        let width = pred.ncols() as f64;
        if !self.any_diverged {
            // Fast path (vectorises): while every running sum is finite, `sums + mse` is finite
            // exactly when both `mse` and the new sum are, so one check over the batch decides
            // whether the per-row classification below can be skipped. Same operations, same
            // results.
            let mut all_finite = true;
            let pairs = self.next_sums.iter_mut().zip(&self.sums).zip(&self.step_sq);
            if pred.ncols().is_power_of_two() {
                // `q / 2^e` and `q * 2^-e` are the same correctly rounded value (both exact
                // unless the result is subnormal, where both round the same exact quotient), and
                // a multiply is much cheaper than a divide.
                let inv = 1.0 / width;
                for ((n, &s), &q) in pairs {
                    *n = s + q * inv;
                    all_finite &= n.is_finite();
                }
            } else {
                for ((n, &s), &q) in pairs {
                    *n = s + q / width;
                    all_finite &= n.is_finite();
                }
            }
            if all_finite {
                std::mem::swap(&mut self.sums, &mut self.next_sums);
                return;
            }
        }
        self.any_diverged = true;
        for b in 0..batch {
            if self.diverged[b].is_some() {
                continue;
            }
            let mse = self.step_sq[b] / width;
            if !mse.is_finite() {
                let non_finite = (0..pred.ncols()).any(|j| !pred[(b, j)].is_finite());
                let kind = if non_finite {
                    DivergenceKind::NonFiniteRollout
                } else {
                    DivergenceKind::ErrorOverflow
                };
                self.diverged[b] = Some((kind, self.steps));
            } else if !(self.sums[b] + mse).is_finite() {
                self.diverged[b] = Some((DivergenceKind::ErrorOverflow, self.steps));
            } else {
                self.sums[b] += mse;
            }
        }
    }

    /// The error of each reconstruction.
    ///
    /// # Panics
    /// If no step was pushed (caller bug).
    #[track_caller]
    #[must_use]
    pub fn finish(&self) -> Vec<Measured> {
        assert!(self.steps > 0, "BatchErrorAccumulator::finish: no steps");
        self.sums
            .iter()
            .zip(&self.diverged)
            .map(|(&sum, d)| match *d {
                None => Measured::Finite(TrajectoryError {
                    sum,
                    mean: sum / self.steps as f64,
                    steps: self.steps,
                }),
                Some((kind, first_step)) => Measured::Diverged(Divergence {
                    kind,
                    first_step,
                    diverged: 1,
                    total: 1,
                    finite_mean: None,
                }),
            })
            .collect()
    }
}

/// Rows per register block of [`accumulate_sq`].
const SQ_BLOCK: usize = 16;

cpu_dispatch::multiversion! {
    /// `step_sq[b] = sum_j (cols[j][b] - truth[j])^2`, summed over `j` in ascending order from
    /// `0.0` (one rounded multiply and one rounded add per term, as the plain loop),
    /// register-blocked over `SQ_BLOCK` rows. Compiled for the vector unit
    /// [`cpu_dispatch::Isa::active`] picks; all paths perform the same operations, so the results
    /// are bit-identical.
    fn accumulate_sq(
        step_sq: &mut [f64],
        cols: &[&[f64]],
        truth: &[f64],
    ) => accumulate_sq_portable
}

#[inline(always)]
fn accumulate_sq_portable(step_sq: &mut [f64], cols: &[&[f64]], truth: &[f64]) {
    let batch = step_sq.len();
    let full = batch / SQ_BLOCK * SQ_BLOCK;
    for rb in (0..full).step_by(SQ_BLOCK) {
        let mut acc = [0.0f64; SQ_BLOCK];
        for (c, &t) in cols.iter().zip(truth) {
            let p: &[f64; SQ_BLOCK] = c[rb..rb + SQ_BLOCK].try_into().expect("SQ_BLOCK elements");
            for (a, &v) in acc.iter_mut().zip(p) {
                let d = v - t;
                *a += d * d;
            }
        }
        step_sq[rb..full.min(rb + SQ_BLOCK)].copy_from_slice(&acc);
    }
    for (b, out) in step_sq.iter_mut().enumerate().skip(full) {
        let mut a = 0.0;
        for (c, &t) in cols.iter().zip(truth) {
            let d = c[b] - t;
            a += d * d;
        }
        *out = a;
    }
}

/// Error of a reconstruction `pred` against `truth` (same shape `k x N`, columns = steps):
/// `E = sum_m MSE(pred_m, truth_m)` with typed divergence. The truth must be finite.
///
/// # Panics
/// If the shapes differ or are empty (caller bug).
#[track_caller]
#[must_use]
pub fn trajectory_error(pred: MatRef<'_, f64>, truth: MatRef<'_, f64>) -> Measured {
    assert_eq!(
        (pred.nrows(), pred.ncols()),
        (truth.nrows(), truth.ncols()),
        "trajectory_error: shapes differ"
    );
    assert!(
        pred.nrows() > 0 && pred.ncols() > 0,
        "trajectory_error: empty"
    );
    let mut acc = ErrorAccumulator::new();
    for m in 0..pred.ncols() {
        acc.push_pairs((0..pred.nrows()).map(|j| (pred[(j, m)], truth[(j, m)])));
    }
    acc.finish()
}

/// The paper's `E_lin = sum_{m} ||K^m g(x_1) - g(x_{m+1})||_MSE`: `latent_pred` column `m-1` is
/// `K^m g(x_1)` and `latent_truth` column `m-1` is `g(x_{m+1})`. Lives in the method's own
/// observable space, so values of different methods are not comparable.
///
/// # Panics
/// See [`trajectory_error`].
#[track_caller]
#[must_use]
pub fn e_lin(latent_pred: MatRef<'_, f64>, latent_truth: MatRef<'_, f64>) -> Measured {
    trajectory_error(latent_pred, latent_truth)
}

/// The paper's `E_pred = sum_m ||h(K^m g(x_1)) - x_{m+1}||_MSE` in measurement space.
///
/// # Panics
/// See [`trajectory_error`].
#[track_caller]
#[must_use]
pub fn e_pred(pred: MatRef<'_, f64>, truth: MatRef<'_, f64>) -> Measured {
    trajectory_error(pred, truth)
}

/// Aggregates the errors of several reconstructions (the paper's noisy errors: mean over the
/// initial conditions of each trajectory error). Finite only if every reconstruction is finite;
/// otherwise [`Measured::Diverged`] with the diverged count and, for information, the mean over the
/// finite ones.
///
/// # Panics
/// If `values` is empty (caller bug).
#[track_caller]
#[must_use]
pub fn aggregate_mean(values: &[Measured]) -> Measured {
    assert!(!values.is_empty(), "aggregate_mean: no values");
    let (mut sum, mut mean, mut n_fin, mut steps) = (0.0, 0.0, 0usize, 0usize);
    let mut first: Option<(DivergenceKind, usize)> = None;
    let mut diverged = 0;
    for v in values {
        match v {
            Measured::Finite(e) => {
                sum += e.sum;
                mean += e.mean;
                n_fin += 1;
                steps = e.steps;
            }
            Measured::Diverged(d) => {
                diverged += d.diverged;
                if first.is_none_or(|(_, s)| d.first_step < s) {
                    first = Some((d.kind, d.first_step));
                }
            }
        }
    }
    let finite_mean = (n_fin > 0).then(|| TrajectoryError {
        sum: sum / n_fin as f64,
        mean: mean / n_fin as f64,
        steps,
    });
    match first {
        None => Measured::Finite(finite_mean.expect("non-empty and no divergence")),
        Some((kind, first_step)) => Measured::Diverged(Divergence {
            kind,
            first_step,
            diverged,
            total: values
                .iter()
                .map(|v| match v {
                    Measured::Finite(_) => 1,
                    Measured::Diverged(d) => d.total,
                })
                .sum(),
            finite_mean,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn sum_and_mean_of_per_step_mse() {
        // Hand computation: step 1 errors (1, 1) -> MSE 1; step 2 errors (0, 2) -> MSE 2.
        let truth = Mat::<f64>::zeros(2, 2);
        let pred = Mat::from_fn(2, 2, |i, j| [[1.0, 0.0], [-1.0, 2.0]][i][j]);
        let e = e_pred(pred.as_ref(), truth.as_ref()).finite().unwrap();
        assert_eq!(
            e,
            TrajectoryError {
                sum: 3.0,
                mean: 1.5,
                steps: 2
            }
        );
    }

    #[test]
    fn non_finite_and_overflow_are_typed() {
        let truth = Mat::<f64>::zeros(2, 3);
        let mut pred = Mat::<f64>::zeros(2, 3);
        pred[(1, 1)] = f64::NAN;
        match e_lin(pred.as_ref(), truth.as_ref()) {
            Measured::Diverged(d) => {
                assert_eq!(
                    (d.kind, d.first_step),
                    (DivergenceKind::NonFiniteRollout, 2)
                );
            }
            m => panic!("expected divergence, got {m:?}"),
        }
        pred[(1, 1)] = 0.0;
        pred[(0, 2)] = 1e200;
        match e_lin(pred.as_ref(), truth.as_ref()) {
            Measured::Diverged(d) => {
                assert_eq!((d.kind, d.first_step), (DivergenceKind::ErrorOverflow, 3));
            }
            m => panic!("expected divergence, got {m:?}"),
        }
    }

    #[test]
    fn batch_accumulator_matches_single_ones() {
        // Rows = 4 reconstructions over 3 steps of width 2, one with NaN, one overflowing.
        let truth = [[0.5, -1.0], [0.0, 2.0], [1.0, 1.0]];
        let step = |m: usize| {
            Mat::from_fn(4, 2, |b, j| match (b, m, j) {
                (2, 1, 0) => f64::NAN,
                (3, 2, 1) => 1e200,
                _ => (b as f64 - j as f64) * 0.3 + m as f64,
            })
        };
        let mut batch = BatchErrorAccumulator::new(4);
        let mut single = vec![ErrorAccumulator::new(); 4];
        for (m, t) in truth.iter().enumerate() {
            let p = step(m);
            batch.push(p.as_ref(), t);
            for (b, acc) in single.iter_mut().enumerate() {
                acc.push(&[p[(b, 0)], p[(b, 1)]], t);
            }
        }
        let want: Vec<Measured> = single.iter().map(ErrorAccumulator::finish).collect();
        assert_eq!(batch.finish(), want);
        assert!(want[2].is_diverged() && want[3].is_diverged() && !want[0].is_diverged());
    }

    #[test]
    fn blocked_batch_accumulator_matches_single_ones() {
        // 37 rows (two full register blocks and a remainder), 5 steps of width 3; row 20 turns
        // NaN at step 3, row 33 overflows at step 2; contiguous and strided (transposed) inputs.
        let (batch, width) = (37, 3);
        let truth: Vec<Vec<f64>> = (0..5)
            .map(|m| {
                (0..width)
                    .map(|j| 0.1 * (m * width + j) as f64 - 0.4)
                    .collect()
            })
            .collect();
        let step = |m: usize| {
            Mat::from_fn(batch, width, |b, j| match (b, m, j) {
                (20, 3, 2) => f64::NAN,
                (33, 2, 0) => 1e200,
                _ => ((b * 7 + j * 3 + m) % 11) as f64 * 0.17 - 0.8,
            })
        };
        let mut single = vec![ErrorAccumulator::new(); batch];
        for (m, t) in truth.iter().enumerate() {
            let p = step(m);
            for (b, acc) in single.iter_mut().enumerate() {
                let row: Vec<f64> = (0..width).map(|j| p[(b, j)]).collect();
                acc.push(&row, t);
            }
        }
        let want: Vec<Measured> = single.iter().map(ErrorAccumulator::finish).collect();
        assert!(want[20].is_diverged() && want[33].is_diverged() && !want[19].is_diverged());
        // Every vector path of the blocked kernel this CPU has, forced in turn.
        for isa in cpu_dispatch::Isa::supported() {
            let mut blocked = BatchErrorAccumulator::new(batch);
            let mut strided = BatchErrorAccumulator::new(batch);
            cpu_dispatch::with_isa(isa, || {
                for (m, t) in truth.iter().enumerate() {
                    let p = step(m);
                    blocked.push(p.as_ref(), t);
                    let pt = p.transpose().to_owned();
                    strided.push(pt.as_ref().transpose(), t);
                }
            });
            assert_eq!(blocked.finish(), want, "{isa:?}");
            assert_eq!(strided.finish(), want, "{isa:?}");
        }
    }

    #[test]
    fn push_squared_matches_push() {
        // Widths 2 (power of two: multiply path) and 3 (divide path); row 4 turns NaN at step 2,
        // row 6 overflows at step 3; the squared errors summed as `push_squared` documents.
        for width in [2usize, 3] {
            let batch = 9;
            let truth: Vec<Vec<f64>> = (0..4)
                .map(|m| (0..width).map(|j| 0.2 * (m + j) as f64 - 0.3).collect())
                .collect();
            let step = |m: usize| {
                Mat::from_fn(batch, width, |b, j| match (b, m, j) {
                    (4, 1, 0) => f64::NAN,
                    (6, 2, 1) => 1e200,
                    _ => ((b * 5 + j * 7 + m) % 13) as f64 * 0.11 - 0.6,
                })
            };
            let mut direct = BatchErrorAccumulator::new(batch);
            let mut fused = BatchErrorAccumulator::new(batch);
            for (m, t) in truth.iter().enumerate() {
                let p = step(m);
                direct.push(p.as_ref(), t);
                let sq: Vec<f64> = (0..batch)
                    .map(|b| {
                        let mut a = 0.0;
                        for (j, &tj) in t.iter().enumerate() {
                            let d = p[(b, j)] - tj;
                            a += d * d;
                        }
                        a
                    })
                    .collect();
                fused.push_squared(p.as_ref(), &sq);
            }
            let want = direct.finish();
            assert_eq!(fused.finish(), want, "width {width}");
            assert!(want[4].is_diverged() && want[6].is_diverged() && !want[0].is_diverged());
            // The multiply path gives exactly the per-reconstruction accumulator's division.
            let mut single = ErrorAccumulator::new();
            for (m, t) in truth.iter().enumerate() {
                let p = step(m);
                let row: Vec<f64> = (0..width).map(|j| p[(0, j)]).collect();
                single.push(&row, t);
            }
            assert_eq!(single.finish(), want[0]);
        }
    }

    #[test]
    fn aggregation_counts_divergences() {
        let a = Measured::Finite(TrajectoryError {
            sum: 2.0,
            mean: 1.0,
            steps: 2,
        });
        let b = Measured::Finite(TrajectoryError {
            sum: 4.0,
            mean: 2.0,
            steps: 2,
        });
        assert_eq!(
            aggregate_mean(&[a, b]),
            Measured::Finite(TrajectoryError {
                sum: 3.0,
                mean: 1.5,
                steps: 2
            })
        );
        let mut acc = ErrorAccumulator::new();
        acc.push(&[f64::INFINITY], &[0.0]);
        let c = acc.finish();
        match aggregate_mean(&[a, c, b, c]) {
            Measured::Diverged(d) => {
                assert_eq!((d.diverged, d.total), (2, 4));
                assert_eq!(d.finite_mean.unwrap().sum, 3.0);
            }
            m => panic!("expected divergence, got {m:?}"),
        }
    }
}
