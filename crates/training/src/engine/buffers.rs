//! The engine's reusable workspaces: per-trajectory scratch, the two fixed groups of
//! trajectories with their buffers, and the column copies between them.

use autoencoder::dense::Tape;
use faer::{Mat, MatMut, MatRef};
use koopman_autodiff::dense::FitState;

/// Per-trajectory scratch (each trajectory's forward and backward touch only their own).
#[derive(Debug)]
pub(super) struct Traj {
    /// First row of the trajectory in the stacked states.
    pub(super) off: usize,
    /// Number of states `N_i`.
    pub(super) len: usize,
    /// First row of its rollout in the decoder's `Z` block.
    pub(super) zoff: usize,
    /// The forward's fit.
    pub(super) fit: Option<FitState>,
    /// `y_1` (length m).
    pub(super) y0: Vec<f64>,
    /// The rollout `Z^T` ((N-1) x m).
    pub(super) zt: Mat<f64>,
    /// `Z - Y_next` ((N-1) x m).
    pub(super) r: Mat<f64>,
    /// `dL/dZ^T` ((N-1) x m).
    pub(super) gz: Mat<f64>,
    /// `dL/dK` (m x m).
    pub(super) dk: Mat<f64>,
    /// `dL/dy_1` (m).
    pub(super) dz0: Vec<f64>,
}

/// A contiguous group of trajectories with everything its part of the loss and gradient needs:
/// the encoder on its states, the per-trajectory fits and rollouts, the decoder on its `[Y; Z]`,
/// and the backward of all of these. Groups share nothing but `theta`; each writes its own
/// parameter-gradient buffer.
#[derive(Debug)]
pub(super) struct Group {
    /// First stacked state of the group.
    pub(super) row0: usize,
    /// Index of the group's first trajectory among all of them (its noise stream position).
    pub(super) traj0: usize,
    /// States in the group.
    pub(super) ntot: usize,
    pub(super) trajs: Vec<Traj>,
    pub(super) enc_tape: Tape,
    pub(super) dec_tape: Tape,
    /// The group's states (N_g x n_d).
    pub(super) x: Mat<f64>,
    /// Scratch for the noisy states, row-major (N_g x n_d).
    pub(super) noisy_rows: Vec<f64>,
    /// Decoder input `[Y; Z]` ((N_g + N_z,g) x m); its first N_g rows are the codes `Y`.
    pub(super) dec_in: Mat<f64>,
    /// `dL/d(decoder output)`.
    pub(super) g_out: Mat<f64>,
    /// `dL/d(decoder input)`.
    pub(super) d_in: Mat<f64>,
    /// `dL/dY` (N_g x m).
    pub(super) dy: Mat<f64>,
    /// The group's `dL/dtheta` (without the weight decay).
    pub(super) grad: Vec<f64>,
}

/// Raw sums of one group: `(sum |Z - Y_next|^2, sum |Psi(Z) - X_next|^2, sum |Psi(Y) - X|^2)`.
pub(super) type Sums = (f64, f64, f64);

impl Group {
    pub(super) fn new(
        lengths: &[usize],
        (row0, traj0): (usize, usize),
        m: usize,
        nd: usize,
        n_params: usize,
    ) -> Self {
        let ntot: usize = lengths.iter().sum();
        let nz = ntot - lengths.len();
        let mut trajs = Vec::with_capacity(lengths.len());
        let (mut o, mut zo) = (0, 0);
        for &n in lengths {
            trajs.push(Traj {
                off: o,
                len: n,
                zoff: zo,
                fit: None,
                y0: vec![0.0; m],
                zt: Mat::zeros(n - 1, m),
                r: Mat::zeros(n - 1, m),
                gz: Mat::zeros(n - 1, m),
                dk: Mat::zeros(m, m),
                dz0: vec![0.0; m],
            });
            o += n;
            zo += n - 1;
        }
        Self {
            row0,
            traj0,
            ntot,
            trajs,
            enc_tape: Tape::new(),
            dec_tape: Tape::new(),
            x: Mat::zeros(ntot, nd),
            noisy_rows: Vec::with_capacity(ntot * nd),
            dec_in: Mat::zeros(ntot + nz, m),
            g_out: Mat::zeros(ntot + nz, nd),
            d_in: Mat::zeros(ntot + nz, m),
            dy: Mat::zeros(ntot, m),
            grad: vec![0.0; n_params],
        }
    }
}

/// `dst = src`. Column-major to column-major copies whole columns (`copy_from_slice`); a
/// row-major source (the trainer's `x`) is transposed in blocks of 8 rows; anything else goes
/// through faer (then `vzeroupper`: faer's copy kernels use AVX-512).
pub(super) fn copy(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    assert_eq!(dst.shape(), src.shape(), "copy: shapes");
    let (nr, nc) = src.shape();
    if nr == 0 || nc == 0 {
        return;
    }
    if dst.row_stride() == 1 && src.row_stride() == 1 {
        for c in 0..nc {
            col_mut(dst.as_mut(), c).copy_from_slice(col(src, c));
        }
        return;
    }
    if dst.row_stride() == 1 && src.col_stride() == 1 {
        const B: usize = 8;
        let mut r0 = 0;
        while r0 < nr {
            let rb = B.min(nr - r0);
            let rows: [&[f64]; B] = std::array::from_fn(|k| {
                let r = src.row((r0 + k).min(nr - 1));
                r.try_as_row_major().expect("row-major source").as_slice()
            });
            for c in 0..nc {
                let dc = &mut col_mut(dst.as_mut(), c)[r0..r0 + rb];
                for (v, row) in dc.iter_mut().zip(&rows) {
                    *v = row[c];
                }
            }
            r0 += rb;
        }
        return;
    }
    dst.copy_from(src);
    cpu_dispatch::clear_upper_avx_state();
}

/// Column `c` of a column-major matrix as a slice.
pub(super) fn col(m: MatRef<'_, f64>, c: usize) -> &[f64] {
    m.col(c)
        .try_as_col_major()
        .expect("column-major workspace")
        .as_slice()
}

pub(super) fn col_mut(m: MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c)
        .try_as_col_major_mut()
        .expect("column-major workspace")
        .as_slice_mut()
}
