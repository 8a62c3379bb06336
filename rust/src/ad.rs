//! The one hyper-dual sweep of the crate. Every exact second derivative (the Lagrangian's
//! gradient and Hessian, the contracted third derivatives, link end points, forward dynamics, the
//! dmoc step Lagrangian, the mass matrix) comes from evaluating a function written once over the
//! number type with `eps1` seeded on input `a` and `eps2` on input `b`, for every pair `a <= b`:
//! the `eps1eps2` part is `d^2 f / dx_a dx_b`, the `eps1` part of the diagonal pass is
//! `df/dx_a`, and with `HyperHyperDual64` an `eps3` seeded on every input with direction `w`
//! gives `sum_c f_abc w_c` in `eps1eps2eps3`. The pairs are visited in one fixed order (`a`
//! ascending, then `b` from `a`), so results are bitwise reproducible.

use std::convert::Infallible;

use num_dual::{HyperDual64, HyperHyperDual64};

/// A number type with two infinitesimal parts to seed.
pub trait Seed2: Copy {
    fn set_eps1(&mut self, x: f64);
    fn set_eps2(&mut self, x: f64);
}

impl Seed2 for HyperDual64 {
    #[inline(always)]
    fn set_eps1(&mut self, x: f64) {
        self.eps1 = x;
    }
    #[inline(always)]
    fn set_eps2(&mut self, x: f64) {
        self.eps2 = x;
    }
}

impl Seed2 for HyperHyperDual64 {
    #[inline(always)]
    fn set_eps1(&mut self, x: f64) {
        self.eps1 = x;
    }
    #[inline(always)]
    fn set_eps2(&mut self, x: f64) {
        self.eps2 = x;
    }
}

/// The inputs of a function to differentiate: input `i` of the state, to be seeded.
pub trait Inputs {
    type Num: Seed2;
    fn input(&mut self, i: usize) -> &mut Self::Num;
}

impl<X: Seed2> Inputs for Vec<X> {
    type Num = X;
    #[inline(always)]
    fn input(&mut self, i: usize) -> &mut X {
        &mut self[i]
    }
}

/// For every pair `a <= b` of the first `n` inputs of `s`: seeds `eps1 = 1` on input `a` and
/// `eps2 = 1` on input `b`, evaluates, clears the seeds and hands `(a, b, value)` to `take`. A
/// failed evaluation clears the seeds and returns its error.
pub fn try_upper_pairs<S: Inputs, R, E>(
    s: &mut S,
    n: usize,
    mut eval: impl FnMut(&mut S) -> Result<R, E>,
    mut take: impl FnMut(usize, usize, R),
) -> Result<(), E> {
    for a in 0..n {
        s.input(a).set_eps1(1.0);
        for b in a..n {
            s.input(b).set_eps2(1.0);
            let r = eval(s);
            s.input(b).set_eps2(0.0);
            match r {
                Ok(r) => take(a, b, r),
                Err(e) => {
                    s.input(a).set_eps1(0.0);
                    return Err(e);
                }
            }
        }
        s.input(a).set_eps1(0.0);
    }
    Ok(())
}

/// [`try_upper_pairs`] for an evaluation that cannot fail.
#[inline]
pub fn upper_pairs<S: Inputs, R>(s: &mut S, n: usize, mut eval: impl FnMut(&mut S) -> R, take: impl FnMut(usize, usize, R)) {
    let done: Result<(), Infallible> = try_upper_pairs(s, n, |s| Ok(eval(s)), take);
    match done {
        Ok(()) => {}
        Err(never) => match never {},
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::DualNum;

    fn f<T: DualNum<Primitive = f64> + Copy>(x: &[T]) -> T {
        x[0] * x[0] * x[1] + x[1].sin() * x[2]
    }

    #[test]
    fn pairs_give_the_gradient_and_hessian_of_a_closed_form() {
        let x = [0.3, -1.2, 0.7];
        let mut xt: Vec<HyperDual64> = x.iter().map(|&v| HyperDual64::from(v)).collect();
        let (mut g, mut h) = ([0.0; 3], [[0.0; 3]; 3]);
        upper_pairs(&mut xt, 3, |x| f(x), |a, b, r| {
            h[a][b] = r.eps1eps2;
            h[b][a] = r.eps1eps2;
            if a == b {
                g[a] = r.eps1;
            }
        });
        let (x0, x1, x2) = (x[0], x[1], x[2]);
        let g_want = [2.0 * x0 * x1, x0 * x0 + x1.cos() * x2, x1.sin()];
        let h_want = [[2.0 * x1, 2.0 * x0, 0.0], [2.0 * x0, -x1.sin() * x2, x1.cos()], [0.0, x1.cos(), 0.0]];
        for a in 0..3 {
            assert!((g[a] - g_want[a]).abs() < 1e-15);
            for b in 0..3 {
                assert!((h[a][b] - h_want[a][b]).abs() < 1e-15, "{a} {b}");
            }
        }
        // The seeds are cleared afterwards, also after a failed evaluation.
        assert!(xt.iter().all(|v| v.eps1 == 0.0 && v.eps2 == 0.0));
        let r: Result<(), &str> = try_upper_pairs(&mut xt, 3, |_| Err("no"), |_, _, ()| {});
        assert!(r.is_err() && xt.iter().all(|v| v.eps1 == 0.0 && v.eps2 == 0.0));
    }
}
