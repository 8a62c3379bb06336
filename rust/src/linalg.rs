//! Dense linear algebra: a small row-major matrix type and the few kernels the crate needs.
//!
//! This is the only module that knows how matrices are stored, and the only one that names
//! faer: everything else goes through `Mat`. Products of spectral operators (n up to a few
//! thousand) use faer's gemm, sequentially (deterministic, no thread pool); per-node mass
//! matrices (a handful of links) use the small Cholesky below.

use crate::error::{Error, Result};

/// Fails (instead of aborting the process) when `count` values of `f64` for `what` cannot be
/// allocated: a fallible `try_reserve_exact` of that size, released at once. Entry points whose
/// sizes come from users call it before building, so no input size takes the process down.
pub fn check_alloc(what: &str, count: Option<usize>) -> Result<()> {
    let bytes = count.and_then(|c| c.checked_mul(std::mem::size_of::<f64>()));
    let gib = |c: Option<usize>| c.map_or(f64::INFINITY, |c| c as f64 * 8.0 / (1u64 << 30) as f64);
    match bytes {
        Some(_) => {
            let mut probe: Vec<f64> = Vec::new();
            probe.try_reserve_exact(count.unwrap_or(0)).map_err(|_| {
                Error::InvalidArgument(format!("{what} needs {:.3} GiB, which cannot be allocated", gib(count)))
            })
        }
        None => Err(Error::InvalidArgument(format!("{what} is too large to address ({:.3e} GiB)", gib(count)))),
    }
}

/// A dense row-major matrix of `f64`.
#[derive(Clone, Debug, PartialEq)]
pub struct Mat {
    pub rows: usize,
    pub cols: usize,
    /// Row-major entries: `data[i * cols + j]` is entry `(i, j)`.
    pub data: Vec<f64>,
}

impl Mat {
    pub fn zeros(rows: usize, cols: usize) -> Mat {
        Mat { rows, cols, data: vec![0.0; rows * cols] }
    }

    pub fn identity(n: usize) -> Mat {
        let mut m = Mat::zeros(n, n);
        for i in 0..n {
            m.data[i * n + i] = 1.0;
        }
        m
    }

    /// Builds a matrix from row-major data; the length must be `rows * cols`.
    pub fn from_vec(rows: usize, cols: usize, data: Vec<f64>) -> Mat {
        assert_eq!(data.len(), rows * cols, "Mat::from_vec: data length");
        Mat { rows, cols, data }
    }

    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Mat {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Mat { rows, cols, data }
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }

    #[inline]
    pub fn set(&mut self, i: usize, j: usize, x: f64) {
        self.data[i * self.cols + j] = x;
    }

    #[inline]
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    #[inline]
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        let c = self.cols;
        &mut self.data[i * c..(i + 1) * c]
    }

    pub fn transpose(&self) -> Mat {
        Mat::from_fn(self.cols, self.rows, |i, j| self.get(j, i))
    }

    fn view(&self) -> faer::MatRef<'_, f64> {
        faer::MatRef::from_row_major_slice(&self.data, self.rows, self.cols)
    }

    /// `self * other` (faer gemm).
    pub fn matmul(&self, other: &Mat) -> Mat {
        assert_eq!(self.cols, other.rows, "Mat::matmul: inner dimensions");
        let mut out = Mat::zeros(self.rows, other.cols);
        gemm(&mut out, self.view(), other.view());
        out
    }

    /// `self^T * other` without forming the transpose.
    pub fn matmul_tn(&self, other: &Mat) -> Mat {
        assert_eq!(self.rows, other.rows, "Mat::matmul_tn: inner dimensions");
        let mut out = Mat::zeros(self.cols, other.cols);
        gemm(&mut out, self.view().transpose(), other.view());
        out
    }

    /// `self * x`.
    pub fn matvec(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(self.cols, x.len(), "Mat::matvec: dimensions");
        (0..self.rows).map(|i| dot(self.row(i), x)).collect()
    }

    /// `self^T * x`.
    pub fn matvec_t(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(self.rows, x.len(), "Mat::matvec_t: dimensions");
        let mut out = vec![0.0; self.cols];
        for (i, xi) in x.iter().enumerate() {
            if *xi == 0.0 {
                continue;
            }
            for (o, a) in out.iter_mut().zip(self.row(i)) {
                *o += a * xi;
            }
        }
        out
    }

    /// `a * self + b * other`, elementwise.
    pub fn axpby(&self, a: f64, other: &Mat, b: f64) -> Mat {
        assert_eq!((self.rows, self.cols), (other.rows, other.cols), "Mat::axpby: shapes");
        let data = self.data.iter().zip(&other.data).map(|(x, y)| a * x + b * y).collect();
        Mat { rows: self.rows, cols: self.cols, data }
    }

    pub fn scale(&self, a: f64) -> Mat {
        Mat { rows: self.rows, cols: self.cols, data: self.data.iter().map(|x| a * x).collect() }
    }

    /// Largest absolute entry (0 for an empty matrix).
    pub fn max_abs(&self) -> f64 {
        self.data.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
    }
}

fn gemm(out: &mut Mat, a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>) {
    if out.data.is_empty() || a.ncols() == 0 {
        return;
    }
    let (r, c) = (out.rows, out.cols);
    let dst = faer::MatMut::from_row_major_slice_mut(&mut out.data, r, c);
    faer::linalg::matmul::matmul(dst, faer::Accum::Replace, a, b, 1.0, faer::Par::Seq);
    clear_upper_vector_state();
}

/// faer's gemm runs AVX/AVX-512 kernels and may return with the upper halves of the vector
/// registers dirty; the rest of the crate (the AD sweeps, libm's `sin_cos`) is SSE code, which
/// then pays an SSE/AVX transition penalty on every call (measured: `constraints` 3.7x slower
/// on the acrobot). `vzeroupper` restores the clean state.
#[inline]
fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the instruction exists (AVX detected at run time) and only clears the
            // upper halves of the ymm registers, which hold no live values between calls.
            unsafe { zeroupper() }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zeroupper() {
    std::arch::x86_64::_mm256_zeroupper();
}

#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solves `A x = b` for a small dense symmetric positive-definite `A` (row-major, `n x n`)
/// by Cholesky; `Err(Singular)` when `A` is not numerically positive definite.
pub fn cholesky_solve(a: &[f64], n: usize, b: &[f64]) -> Result<Vec<f64>> {
    let l = cholesky(a, n)?;
    Ok(cholesky_apply(&l, n, b))
}

/// Lower Cholesky factor of a small SPD matrix, row-major.
pub fn cholesky(a: &[f64], n: usize) -> Result<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    cholesky_into(a, n, &mut l)?;
    Ok(l)
}

/// [`cholesky`] into a caller's buffer (`l`: `n^2`, overwritten; no allocation).
pub fn cholesky_into(a: &[f64], n: usize, l: &mut [f64]) -> Result<()> {
    l[..n * n].iter_mut().for_each(|x| *x = 0.0);
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= l[j * n + k] * l[j * n + k];
        }
        if !(d > 0.0) || !d.is_finite() {
            return Err(Error::Singular(format!("matrix is not positive definite (pivot {j} = {d:e})")));
        }
        let d = d.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / d;
        }
    }
    Ok(())
}

/// [`cholesky_apply`] in place: `y <- (L L^T)^{-1} y` (no allocation).
pub fn cholesky_apply_in(l: &[f64], n: usize, y: &mut [f64]) {
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
}

/// Solves `L L^T x = b` with a factor from [`cholesky`].
pub fn cholesky_apply(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut y = b.to_vec();
    cholesky_apply_in(l, n, &mut y);
    y
}

/// Solves the dense system `A x = b` (`A` row-major `n x n`) by LU with partial pivoting.
pub fn lu_solve(a: &Mat, b: &[f64]) -> Result<Vec<f64>> {
    let n = a.rows;
    assert_eq!(a.cols, n, "lu_solve: square matrix");
    assert_eq!(b.len(), n, "lu_solve: right-hand side");
    let mut m = a.data.clone();
    let mut x = b.to_vec();
    let scale = a.max_abs().max(f64::MIN_POSITIVE);
    for k in 0..n {
        let (p, pv) = (k..n)
            .map(|i| (i, m[i * n + k].abs()))
            .fold((k, -1.0), |best, c| if c.1 > best.1 { c } else { best });
        if !(pv > 1e-300 * scale) || !pv.is_finite() {
            return Err(Error::Singular(format!("LU pivot {k} is {pv:e}")));
        }
        if p != k {
            for j in 0..n {
                m.swap(k * n + j, p * n + j);
            }
            x.swap(k, p);
        }
        let piv = m[k * n + k];
        for i in k + 1..n {
            let f = m[i * n + k] / piv;
            if f == 0.0 {
                continue;
            }
            m[i * n + k] = f;
            for j in k + 1..n {
                m[i * n + j] -= f * m[k * n + j];
            }
            x[i] -= f * x[k];
        }
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for j in i + 1..n {
            s -= m[i * n + j] * x[j];
        }
        x[i] = s / m[i * n + i];
    }
    Ok(x)
}

#[cfg(test)]
mod alloc_tests {
    #[test]
    fn check_alloc_refuses_what_cannot_be_allocated() {
        assert!(super::check_alloc("small", Some(1000)).is_ok());
        let e = super::check_alloc("the test matrix", Some(usize::MAX / 16)).unwrap_err();
        assert!(format!("{e}").contains("the test matrix"), "{e}");
        assert!(super::check_alloc("overflow", None).is_err());
        assert!(super::check_alloc("huge", Some(1usize << 45)).is_err()); // 256 TiB
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matmul_and_transpose_agree_with_hand_values() {
        let a = Mat::from_vec(2, 3, vec![1., 2., 3., 4., 5., 6.]);
        let b = a.transpose();
        let c = a.matmul(&b);
        assert_eq!(c.data, vec![14., 32., 32., 77.]);
        assert_eq!(a.matmul_tn(&a).data, b.matmul(&a).data);
        let big = Mat::from_fn(37, 29, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let other = Mat::from_fn(29, 41, |i, j| ((i * 5 + j) % 13) as f64 * 0.5);
        let fast = big.matmul(&other);
        let slow = Mat::from_fn(37, 41, |i, j| (0..29).map(|k| big.get(i, k) * other.get(k, j)).sum());
        assert!(fast.axpby(1.0, &slow, -1.0).max_abs() < 1e-12);
        assert_eq!(a.matvec(&[1., 0., -1.]), vec![-2., -2.]);
        assert_eq!(a.matvec_t(&[1., -1.]), vec![-3., -3., -3.]);
    }

    #[test]
    fn cholesky_and_lu_solve_a_known_system() {
        let a = Mat::from_vec(3, 3, vec![4., 2., 0.6, 2., 5., 1., 0.6, 1., 3.]);
        let x_true = [1.0, -2.0, 0.5];
        let b = a.matvec(&x_true);
        let x1 = cholesky_solve(&a.data, 3, &b).unwrap();
        let x2 = lu_solve(&a, &b).unwrap();
        for i in 0..3 {
            assert!((x1[i] - x_true[i]).abs() < 1e-14);
            assert!((x2[i] - x_true[i]).abs() < 1e-14);
        }
        assert!(cholesky(&[1.0, 2.0, 2.0, 1.0], 2).is_err());
        assert!(lu_solve(&Mat::zeros(2, 2), &[1.0, 1.0]).is_err());
    }
}

/// Worker threads for `n` units of independent work of which each thread should get at least
/// `min_per` (spawning costs about as much as 5000 ode Hessian units, a node times its `n_x^2`):
/// `min(available cores, n / min_per)`, at most 8, and 1 when the environment variable
/// `PMOC_THREADS` says so (or any other cap it gives; the process pools of `pmoc search` set it
/// to 1 so that parallel runs do not oversubscribe the cores).
pub fn threads_for(n: usize, min_per: usize) -> usize {
    let cap = std::env::var("PMOC_THREADS").ok().and_then(|v| v.trim().parse::<usize>().ok()).filter(|&t| t >= 1);
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let by_work = (n / min_per.max(1)).max(1);
    cap.unwrap_or(8).min(cores).min(by_work).clamp(1, 8)
}
