//! Test helpers shared by the transcriptions' tests: a seeded generator (tests rebuild their
//! inputs from the seed) and the finite-difference check of an [`NlpEval`].

use super::NlpEval;

/// A small deterministic linear congruential generator.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

/// Dense `nr x nc` matrix from triplets (duplicates summed).
pub fn dense(rows: &[usize], cols: &[usize], vals: &[f64], nr: usize, nc: usize) -> Vec<f64> {
    let mut m = vec![0.0; nr * nc];
    for ((&r, &c), &v) in rows.iter().zip(cols).zip(vals) {
        m[r * nc + c] += v;
    }
    m
}

/// `max |a - b| / max(1, max |b|)`.
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
    a.iter().zip(b).fold(0.0_f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

pub fn assert_unique(rows: &[usize], cols: &[usize], what: &str) {
    let mut pairs: Vec<(usize, usize)> = rows.iter().copied().zip(cols.iter().copied()).collect();
    let n = pairs.len();
    pairs.sort_unstable();
    pairs.dedup();
    assert_eq!(pairs.len(), n, "{what}: duplicate entries in the structure");
}

/// Checks the Jacobian, the Lagrangian Hessian (lower triangle, no duplicates) and the
/// objective gradient of `nlp` at `z` against central differences (step `1e-6`):
/// relative errors below `1e-6`, `1e-6` and `1e-7`; returns the three errors.
pub fn check_derivatives(nlp: &dyn NlpEval, z: &[f64], lambda: &[f64], sigma: f64, name: &str) -> (f64, f64, f64) {
    let (nv, nc) = (z.len(), lambda.len());
    let (jr, jc) = nlp.jacobian_structure();
    assert_unique(jr, jc, "jacobian");
    let jac = dense(jr, jc, &nlp.jacobian(z).unwrap(), nc, nv);
    let grad_lag = |z: &[f64]| -> Vec<f64> {
        let mut g = nlp.gradient(z).unwrap();
        g.iter_mut().for_each(|x| *x *= sigma);
        let (jr, jc) = nlp.jacobian_structure();
        for ((&r, &c), v) in jr.iter().zip(jc).zip(nlp.jacobian(z).unwrap()) {
            g[c] += lambda[r] * v;
        }
        g
    };
    let h = 1e-6;
    let fd = crate::fd::jacobian(|z| nlp.constraints(z).unwrap(), z, h);
    let fdh = crate::fd::jacobian(grad_lag, z, h);
    let fdg = crate::fd::jacobian(|z| vec![nlp.objective(z).unwrap()], z, h);
    let e = rel_err(&jac, &fd);
    assert!(e < 1e-6, "{name}: Jacobian vs FD rel error {e:e}");
    let e_jac = e;
    let (hr, hc) = nlp.hessian_structure();
    assert!(hr.iter().zip(hc).all(|(r, c)| r >= c), "{name}: Hessian entries above the diagonal");
    assert_unique(hr, hc, "hessian");
    let lower = dense(hr, hc, &nlp.hessian(z, sigma, lambda).unwrap(), nv, nv);
    let mut full = lower.clone();
    for r in 0..nv {
        for c in 0..r {
            full[c * nv + r] = lower[r * nv + c];
        }
    }
    // FD of the gradient of the Lagrangian is symmetric up to O(h^2).
    let e = rel_err(&full, &fdh);
    assert!(e < 1e-6, "{name}: Hessian vs FD rel error {e:e}");
    let e_hess = e;
    let e = rel_err(&nlp.gradient(z).unwrap(), &fdg);
    assert!(e < 1e-7, "{name}: objective gradient vs FD rel error {e:e}");
    (e_jac, e_hess, e)
}
