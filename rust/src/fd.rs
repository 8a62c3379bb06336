//! The one finite-difference checker of the Rust tests: central differences of a vector
//! function, against which every exact derivative of the crate is tested.

/// `J` (m x n, row-major) with `J[r n + c] = (f(x + h e_c)_r - f(x - h e_c)_r) / (2 h)`; error
/// `O(h^2)` plus rounding `O(eps / h)`.
pub fn jacobian(f: impl Fn(&[f64]) -> Vec<f64>, x: &[f64], h: f64) -> Vec<f64> {
    let n = x.len();
    let mut cols = Vec::with_capacity(n);
    for c in 0..n {
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[c] += h;
        xm[c] -= h;
        let (fp, fm) = (f(&xp), f(&xm));
        cols.push(fp.iter().zip(&fm).map(|(a, b)| (a - b) / (2.0 * h)).collect::<Vec<f64>>());
    }
    let m = cols.first().map_or(0, Vec::len);
    let mut out = vec![0.0; m * n];
    for (c, col) in cols.iter().enumerate() {
        for r in 0..m {
            out[r * n + c] = col[r];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn differences_of_a_closed_form() {
        let f = |x: &[f64]| vec![x[0] * x[1], x[1].sin()];
        let j = super::jacobian(f, &[0.5, 2.0], 1e-6);
        let want = [2.0, 0.5, 0.0, 2.0f64.cos()];
        assert!(j.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9), "{j:?}");
    }
}
