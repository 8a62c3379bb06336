//! The linearization of the forward dynamics along a trajectory (docs/tracking.md): the exact
//! first derivatives of `a(q, v, u) = M(q)^{-1} (u - B v + L_q - L_vq v)` (`B` the joint damping,
//! when the chain has any) with respect to the coordinates, the velocities and the generalized
//! forces on **all** joints, by the kernels of the `ode` transcription
//! ([`OdeNode::jacobians_batch`]: `A = M^{-1} d(r - M a)/dx`, docs/theory.md §4). The state-space matrices of
//! `x = (q, v)`, `x' = (v, a)` follow as
//! ```text
//! A = [[0, I], [a_q, a_v]],   B = [[0], [a_u S]]   (S selects the actuated joints),
//! ```
//! assembled by the caller (python/pmoc_rs/tracking.py).

use super::local::OdeNode;
use crate::error::{check_finite, Result};
use crate::invalid;
use crate::mechanics::chain::Chain;

/// `a` (N d) and `da/d(q, v, u)` (N d x 3d, node-major, row-major per node) at `N` states;
/// `q`, `v`, `u` are `N d` each (`u` on every joint, used as given).
///
/// ```
/// use pmoc_rs::mechanics::chain::Chain;
/// // One uniform rod (l = 1, m = 1, g = 1): a = (u - g m l/2 sin q) / (m l^2 / 3).
/// let chain = Chain::uniform_rods(vec![1.0], vec![true], 1.0, 1.0)?;
/// let (a, jac) = pmoc_rs::transcription::linearize::dynamics_jacobian(&chain, &[0.3], &[0.0], &[0.1])?;
/// assert!((a[0] - 3.0 * (0.1 - 0.5 * 0.3f64.sin())).abs() < 1e-14);
/// assert!((jac[0] + 1.5 * 0.3f64.cos()).abs() < 1e-14 && (jac[2] - 3.0).abs() < 1e-14);
/// # Ok::<(), pmoc_rs::Error>(())
/// ```
pub fn dynamics_jacobian(chain: &Chain, q: &[f64], v: &[f64], u: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
    let d = chain.n_links();
    if q.is_empty() || !q.len().is_multiple_of(d) {
        return invalid!("q has {} entries, expected a positive multiple of {d} (one per joint)", q.len());
    }
    let n = q.len() / d;
    for (name, x) in [("v", v), ("u", u)] {
        if x.len() != n * d {
            return invalid!("{name} has {} entries, expected {} ({n} states of {d} joints)", x.len(), n * d);
        }
    }
    check_finite("q", q)?;
    check_finite("v", v)?;
    check_finite("u", u)?;
    let all: Vec<usize> = (0..d).collect();
    let node = OdeNode { chain, links: &[], act: &all };
    let nx = node.n_x();
    debug_assert_eq!(nx, 3 * d);
    let mut a = vec![0.0; n * d];
    let mut chol = vec![0.0; n * d * d];
    let mut jac = vec![0.0; n * d * nx];
    let mut xs = vec![0.0; n * nx];
    for i in 0..n {
        let x = &mut xs[i * nx..(i + 1) * nx];
        x[..d].copy_from_slice(&q[i * d..(i + 1) * d]);
        x[d..2 * d].copy_from_slice(&v[i * d..(i + 1) * d]);
        x[2 * d..].copy_from_slice(&u[i * d..(i + 1) * d]);
    }
    node.values_batch(&xs, &mut a, &mut chol)?;
    node.jacobians_batch(&xs, &a, &chol, &mut jac)?;
    Ok((a, jac))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fd;
    use crate::mechanics::chain::Joint;
    use crate::mechanics::forward_dynamics;

    fn chains() -> Vec<Chain> {
        vec![
            Chain::uniform_rods(vec![1.0, 0.7], vec![false, true], 1.0, 9.81).unwrap(),
            Chain::new(vec![0.0, 1.0, 0.5], vec![2.0, 0.5, 0.3], vec![0.0, 0.4, 0.25], vec![0.0, 0.05, 0.01],
                       Joint::parse("PRR").unwrap(), vec![true, false, true], 9.81).unwrap(),
            Chain::uniform_rods(vec![1.0, 1.0, 1.0], vec![true, true, true], 1.0, 1.0).unwrap()
                .with_damping(&[0.1, 0.3, 0.0]).unwrap(),
        ]
    }

    #[test]
    fn jacobian_matches_differences_of_the_forward_dynamics() {
        for chain in chains() {
            let d = chain.n_links();
            let x: Vec<f64> = (0..3 * d).map(|k| 0.3 + 0.41 * (k as f64) - 0.07 * (k * k) as f64).collect();
            let f = |x: &[f64]| {
                let mut out = vec![0.0; d];
                forward_dynamics(&chain, &x[..d], &x[d..2 * d], &x[2 * d..], &mut out).unwrap();
                out
            };
            let want = fd::jacobian(f, &x, 1e-6);
            let (a, jac) = dynamics_jacobian(&chain, &x[..d], &x[d..2 * d], &x[2 * d..]).unwrap();
            let a_ref = f(&x);
            for k in 0..d {
                assert!((a[k] - a_ref[k]).abs() < 1e-12 * (1.0 + a_ref[k].abs()));
            }
            let err = jac.iter().zip(&want).map(|(p, w)| (p - w).abs() / (1.0 + w.abs())).fold(0.0, f64::max);
            assert!(err < 1e-7, "chain {d} links: relative FD error {err:e}");
        }
    }

    #[test]
    fn linear_in_the_forces_with_the_inverse_mass_matrix() {
        // da/du = M^{-1}, whatever u: checked against the mass matrix.
        let chain = &chains()[1];
        let d = chain.n_links();
        let (q, v) = ([0.1, 2.0, -0.4], [0.3, -1.0, 0.5]);
        let (_, jac) = dynamics_jacobian(chain, &q, &v, &[1.0, -2.0, 0.5]).unwrap();
        let mut m = vec![0.0; d * d];
        crate::mechanics::mass_matrix(chain, &q, &mut m).unwrap();
        for r in 0..d {
            for c in 0..d {
                let mut s = 0.0;
                for k in 0..d {
                    s += m[r * d + k] * jac[k * 3 * d + 2 * d + c];
                }
                let want = if r == c { 1.0 } else { 0.0 };
                assert!((s - want).abs() < 1e-12, "M da/du at ({r}, {c}) = {s}");
            }
        }
    }

    #[test]
    fn bad_shapes_and_values_are_errors() {
        let chain = &chains()[0];
        assert!(dynamics_jacobian(chain, &[0.0], &[0.0], &[0.0]).is_err());
        assert!(dynamics_jacobian(chain, &[0.0, 0.0], &[0.0], &[0.0, 0.0]).is_err());
        assert!(dynamics_jacobian(chain, &[0.0, f64::NAN], &[0.0, 0.0], &[0.0, 0.0]).is_err());
    }
}
