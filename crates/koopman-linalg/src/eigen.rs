//! Eigendecomposition of a real Koopman matrix, modal amplitudes and propagation (direct and modal).

use cpu_dispatch::clear_upper_avx_state;
use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::ComputeEigenvectors;
use faer::{c64, Mat, MatRef, Par};

use crate::error::{check_matrix, check_slice, Error, Result};

/// Eigendecomposition `K V = V diag(lambda)` of a real square `K`.
///
/// Order (faer's own order is unspecified): descending `|lambda|`, ties by descending real part, then
/// descending imaginary part. A complex-conjugate pair is always adjacent, the member with positive
/// imaginary part first, and its eigenvectors are exact conjugates (`modes[:, j+1] = conj(modes[:, j])`).
/// Real eigenvalues have exactly real eigenvectors. Every column has unit 2-norm (phase as faer
/// returns it).
#[derive(Debug, Clone)]
pub struct Eigen {
    /// Eigenvalues `lambda_j`, in the order above.
    pub eigenvalues: Vec<c64>,
    /// Eigenvectors (modes) `v_j` as columns, `n x n`, same order.
    pub modes: Mat<c64>,
}

/// One real eigenvalue (`Real(j)`) or a conjugate pair at `j, j + 1` (`Pair(j)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Block {
    Real(usize),
    Pair(usize),
}

impl Eigen {
    /// Number of eigenvalues.
    pub fn dim(&self) -> usize {
        self.eigenvalues.len()
    }

    /// `max_j |lambda_j|`.
    pub fn spectral_radius(&self) -> f64 {
        self.eigenvalues
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max)
    }

    /// The real/pair structure, checked.
    pub(crate) fn blocks(&self) -> Result<Vec<Block>> {
        let n = self.eigenvalues.len();
        if self.modes.nrows() != n || self.modes.ncols() != n {
            return Err(Error::ShapeMismatch {
                what: format!(
                    "{} eigenvalues but modes are {} x {}",
                    n,
                    self.modes.nrows(),
                    self.modes.ncols()
                ),
            });
        }
        let mut out = Vec::with_capacity(n);
        let mut j = 0;
        while j < n {
            let l = self.eigenvalues[j];
            if l.im == 0.0 {
                out.push(Block::Real(j));
                j += 1;
            } else if l.im > 0.0 && j + 1 < n && self.eigenvalues[j + 1] == l.conj() {
                out.push(Block::Pair(j));
                j += 2;
            } else {
                return Err(Error::ShapeMismatch {
                    what: format!(
                        "eigenvalue {j} = {l} is not followed by its conjugate (use the order of `eigen`)"
                    ),
                });
            }
        }
        Ok(out)
    }

    /// Modal amplitudes `a` with `z0 = sum_j a_j v_j` (solves `V a = z0`).
    ///
    /// Solved in real arithmetic on the real basis `[Re v_j, Im v_j]` of each conjugate pair, so the
    /// amplitudes of a pair are exact conjugates and every modal sum is exactly real. Accuracy degrades
    /// with `cond(V)`, i.e. for nearly defective `K`.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `z0.len() != n` or the eigen-structure is not that of [`eigen`];
    /// [`Error::EmptyInput`] / [`Error::NonFinite`] for bad `z0`; [`Error::SingularModes`] if `V` is
    /// numerically singular.
    pub fn amplitudes(&self, z0: &[f64]) -> Result<Vec<c64>> {
        check_slice(z0, "z0")?;
        let n = self.dim();
        if z0.len() != n {
            return Err(Error::ShapeMismatch {
                what: format!("z0 has length {} but K is {n} x {n}", z0.len()),
            });
        }
        let rhs = Mat::from_fn(n, 1, |i, _| z0[i]);
        Ok(self.amplitudes_many(rhs)?.pop().unwrap_or_default())
    }

    /// Amplitudes of every column of `rhs` (`n x p`), one LU factorisation for all; `p` vectors.
    pub(crate) fn amplitudes_many(&self, mut rhs: Mat<f64>) -> Result<Vec<Vec<c64>>> {
        let n = self.dim();
        let blocks = self.blocks()?;
        let mut w = Mat::<f64>::zeros(n, n);
        for b in &blocks {
            match *b {
                Block::Real(j) => {
                    for i in 0..n {
                        w[(i, j)] = self.modes[(i, j)].re;
                    }
                }
                Block::Pair(j) => {
                    for i in 0..n {
                        w[(i, j)] = self.modes[(i, j)].re;
                        w[(i, j + 1)] = self.modes[(i, j)].im;
                    }
                }
            }
        }
        lu_solve_seq(w, rhs.as_mut());
        let c = rhs;
        let mut out = Vec::with_capacity(c.ncols());
        for col in 0..c.ncols() {
            if let Some(value) = (0..n).map(|i| c[(i, col)]).find(|v| !v.is_finite()) {
                return Err(Error::SingularModes { value });
            }
            // z = c_j Re v + c_{j+1} Im v = a v + conj(a) conj(v) with a = (c_j - i c_{j+1}) / 2.
            let mut a = vec![c64::new(0.0, 0.0); n];
            for b in &blocks {
                match *b {
                    Block::Real(j) => a[j] = c64::new(c[(j, col)], 0.0),
                    Block::Pair(j) => {
                        a[j] = c64::new(0.5 * c[(j, col)], -0.5 * c[(j + 1, col)]);
                        a[j + 1] = a[j].conj();
                    }
                }
            }
            out.push(a);
        }
        Ok(out)
    }
}

/// Solves `w x = rhs` in place by LU with partial pivoting, `Par::Seq`.
pub(crate) fn lu_solve_seq(mut w: Mat<f64>, rhs: faer::MatMut<'_, f64>) {
    use faer::linalg::lu::partial_pivoting::{factor, solve};
    let n = w.nrows();
    let par = Par::Seq;
    let (mut fwd, mut bwd) = (vec![0usize; n], vec![0usize; n]);
    let mut buf = MemBuffer::new(
        factor::lu_in_place_scratch::<usize, f64>(n, n, par, Default::default()).or(
            solve::solve_in_place_scratch::<usize, f64>(n, rhs.ncols(), par),
        ),
    );
    let (_, perm) = factor::lu_in_place(
        w.as_mut(),
        &mut fwd,
        &mut bwd,
        par,
        MemStack::new(&mut buf),
        Default::default(),
    );
    solve::solve_in_place_with_conj(
        w.as_ref(),
        w.as_ref(),
        perm,
        faer::Conj::No,
        rhs,
        par,
        MemStack::new(&mut buf),
    );
}

/// Eigendecomposition of a real square matrix (faer `evd_real`, `Par::Seq`), sorted as documented on
/// [`Eigen`].
///
/// # Errors
/// [`Error::EmptyInput`], [`Error::NonFinite`], [`Error::ShapeMismatch`] (not square),
/// [`Error::NoConvergence`].
pub fn eigen(k: MatRef<'_, f64>) -> Result<Eigen> {
    let (re, im, u) = evd(k, true)?;
    let n = re.len();
    let u = u.unwrap_or_else(|| Mat::zeros(n, n));
    let mut eigenvalues = Vec::with_capacity(n);
    let mut modes = Mat::<c64>::zeros(n, n);
    let mut col = 0;
    for unit in sorted_units(&re, &im) {
        let (l, src) = (unit.lambda, unit.column);
        if unit.pair {
            // faer: columns src, src + 1 hold Re v, Im v of the eigenvector of re + i im[src];
            // the eigenvector of l = re + i |im| is Re v + i sign(im) Im v (+im first).
            let sign = if im[src] > 0.0 { 1.0 } else { -1.0 };
            let norm = (0..n)
                .map(|i| u[(i, src)].powi(2) + u[(i, src + 1)].powi(2))
                .sum::<f64>()
                .sqrt();
            for i in 0..n {
                let v = c64::new(u[(i, src)], sign * u[(i, src + 1)]) / norm;
                modes[(i, col)] = v;
                modes[(i, col + 1)] = v.conj();
            }
            eigenvalues.push(l);
            eigenvalues.push(l.conj());
            col += 2;
        } else {
            let norm = (0..n).map(|i| u[(i, src)].powi(2)).sum::<f64>().sqrt();
            for i in 0..n {
                modes[(i, col)] = c64::new(u[(i, src)] / norm, 0.0);
            }
            eigenvalues.push(l);
            col += 1;
        }
    }
    Ok(Eigen { eigenvalues, modes })
}

/// The eigenvalues of a real square `K` without eigenvectors (cheaper than [`eigen`]), in
/// [`eigen`]'s order: descending `|lambda|`, ties by descending real part, then descending
/// imaginary part; a conjugate pair adjacent, positive imaginary part first. They are computed
/// without accumulating the Schur vectors, so they may differ from `eigen(k).eigenvalues` by
/// rounding (`O(eps ||K||)` for well-conditioned eigenvalues).
///
/// # Errors
/// As [`eigen`].
pub fn eigenvalues(k: MatRef<'_, f64>) -> Result<Vec<c64>> {
    let (re, im, _) = evd(k, false)?;
    let mut out = Vec::with_capacity(re.len());
    for unit in sorted_units(&re, &im) {
        out.push(unit.lambda);
        if unit.pair {
            out.push(unit.lambda.conj());
        }
    }
    Ok(out)
}

/// One real eigenvalue, or one conjugate pair, of faer's real eigendecomposition.
struct Unit {
    /// The eigenvalue; of a pair, the one with positive imaginary part.
    lambda: c64,
    /// Its first column in faer's output.
    column: usize,
    /// A conjugate pair (columns `column`, `column + 1`).
    pair: bool,
}

/// faer's eigenvalues (`re`, `im`: a pair `re[j] +- i im[j]` at `j, j + 1`) as units in the one
/// order of this module, documented on [`Eigen`]: descending `|lambda|`, ties by descending real
/// part, then descending imaginary part (a stable sort: exact ties keep faer's order).
fn sorted_units(re: &[f64], im: &[f64]) -> Vec<Unit> {
    let mut units = Vec::with_capacity(re.len());
    let mut j = 0;
    while j < re.len() {
        let pair = im[j] != 0.0;
        units.push(Unit {
            lambda: c64::new(re[j], im[j].abs()),
            column: j,
            pair,
        });
        j += if pair { 2 } else { 1 };
    }
    units.sort_by(|a, b| {
        let key = |l: &c64| (l.norm(), l.re, l.im);
        let (ka, kb) = (key(&a.lambda), key(&b.lambda));
        kb.0.total_cmp(&ka.0)
            .then(kb.1.total_cmp(&ka.1))
            .then(kb.2.total_cmp(&ka.2))
    });
    units
}

/// Spectral radius `max |lambda_j(K)|` (eigenvalues only, no eigenvectors).
///
/// # Errors
/// As [`eigen`].
pub fn spectral_radius(k: MatRef<'_, f64>) -> Result<f64> {
    let (re, im, _) = evd(k, false)?;
    Ok(re
        .iter()
        .zip(&im)
        .map(|(r, i)| r.hypot(*i))
        .fold(0.0, f64::max))
}

type Evd = (Vec<f64>, Vec<f64>, Option<Mat<f64>>);

/// faer's real EVD with `Par::Seq`: (re, im, real eigenvector matrix in faer's packed form).
fn evd(k: MatRef<'_, f64>, vectors: bool) -> Result<Evd> {
    check_matrix(k, "K")?;
    if k.nrows() != k.ncols() {
        return Err(Error::ShapeMismatch {
            what: format!("K must be square, got {} x {}", k.nrows(), k.ncols()),
        });
    }
    let n = k.nrows();
    let par = Par::Seq;
    let mut s_re = Diag::<f64>::zeros(n);
    let mut s_im = Diag::<f64>::zeros(n);
    let mut u = if vectors {
        Some(Mat::<f64>::zeros(n, n))
    } else {
        None
    };
    let cv = if vectors {
        ComputeEigenvectors::Yes
    } else {
        ComputeEigenvectors::No
    };
    let mut buf = MemBuffer::new(faer::linalg::evd::evd_scratch::<f64>(
        n,
        ComputeEigenvectors::No,
        cv,
        par,
        Default::default(),
    ));
    let res = faer::linalg::evd::evd_real(
        k,
        s_re.as_mut(),
        s_im.as_mut(),
        None,
        u.as_mut().map(|u| u.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    );
    clear_upper_avx_state();
    res.map_err(|_| Error::NoConvergence {
        what: "eigendecomposition",
    })?;
    let re = (0..n).map(|j| s_re.as_ref()[j]).collect();
    let im = (0..n).map(|j| s_im.as_ref()[j]).collect();
    Ok((re, im, u))
}

/// Columns `K^1 z0, ..., K^steps z0` (`n x steps`) by repeated matrix-vector products (plain loops, no
/// faer kernels, so no AVX-state side effect).
///
/// # Panics
/// If `K` is not square or `z0.len() != n` (caller shape misuse).
#[track_caller]
pub fn rollout(k: MatRef<'_, f64>, z0: &[f64], steps: usize) -> Mat<f64> {
    let n = k.nrows();
    assert!(
        k.ncols() == n && z0.len() == n,
        "rollout: K is {} x {} and z0 has length {}; need K square and z0.len() == K.nrows()",
        k.nrows(),
        k.ncols(),
        z0.len()
    );
    let mut out = Mat::<f64>::zeros(n, steps);
    let mut prev = z0.to_vec();
    let mut next = vec![0.0; n];
    for s in 0..steps {
        next.iter_mut().for_each(|x| *x = 0.0);
        for (j, &pj) in prev.iter().enumerate() {
            for (i, x) in next.iter_mut().enumerate() {
                *x += k[(i, j)] * pj;
            }
        }
        for (i, &x) in next.iter().enumerate() {
            out[(i, s)] = x;
        }
        std::mem::swap(&mut prev, &mut next);
    }
    out
}

/// `K^m z0 = sum_j a_j lambda_j^m v_j` for `m = 1..=steps`, through the modes of `eig`.
///
/// # Errors
/// As [`Eigen::amplitudes`].
pub fn rollout_modal(eig: &Eigen, z0: &[f64], steps: usize) -> Result<Mat<f64>> {
    let a = eig.amplitudes(z0)?;
    let keep = vec![true; eig.dim()];
    modal_sum(eig, &eig.eigenvalues, &a, &keep, steps)
}

/// Real modal sum `sum_{j kept} a_j mu_j^m v_j`, `m = 1..=steps`, with eigenvalues `mu` (possibly
/// modified from `eig.eigenvalues`, keeping the conjugate structure). A pair contributes
/// `2 Re(a_j mu_j^m v_j)`, a real mode `a_j mu_j^m v_j`, so the result is exactly real.
pub(crate) fn modal_sum(
    eig: &Eigen,
    mu: &[c64],
    a: &[c64],
    keep: &[bool],
    steps: usize,
) -> Result<Mat<f64>> {
    let n = eig.dim();
    let blocks = eig.blocks()?;
    let mut out = Mat::<f64>::zeros(n, steps);
    for b in blocks {
        let (j, factor) = match b {
            Block::Real(j) => (j, 1.0),
            Block::Pair(j) => (j, 2.0),
        };
        if !keep[j] {
            continue;
        }
        let mut p = a[j];
        for s in 0..steps {
            p *= mu[j];
            for i in 0..n {
                out[(i, s)] += factor * (p * eig.modes[(i, j)]).re;
            }
        }
    }
    Ok(out)
}
