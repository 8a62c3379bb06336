//! The `ode` transcription (docs/theory.md §4): kinematic rows `D_tau q - (s/2) f V = 0` and
//! dynamic rows `D_tau V - (s/2) f a(q, V, u, p) = 0` per node, `a` the forward dynamics; their
//! values, sparse Jacobian (through the per-node Jacobian of `a`, `OdeNode::jacobians_batch`) and
//! exact Hessian blocks (`OdeNode::hessians_batch`, nodes on threads). The collocation-type methods share
//! the point-set engine instead; junctions, boundary rows and cost are common (rows, jacobian,
//! hessian).

use super::*;

impl Nlp {
    /// The `2 N d` dynamics rows of `ode` into `c` (`a`: the forward dynamics at every node).
    pub(super) fn ode_dynamics_rows(&self, z: &[f64], a: &[f64], c: &mut [f64]) {
        let l = &self.layout;
        let (d, n, nseg) = (self.d(), self.n(), l.n_segments);
    let nn = l.n_nodes;
    for seg in 0..nseg {
        let (qm, vm) = (self.seg_mat(z, 0, seg), self.seg_mat(z, l.v(), seg));
        let (dq, dv) = (self.dtau.matmul(&qm), self.dtau.matmul(&vm));
        let h = 0.5 * self.seg_s(z, seg) * self.frac[seg];
        for i in 0..n {
            let g = seg * n + i;
            for k in 0..d {
                c[g * d + k] = dq.get(i, k) - h * vm.get(i, k);
                c[nn * d + g * d + k] = dv.get(i, k) - h * a[g * d + k];
            }
        }
    }
    }

    /// The Jacobian entries of the `ode` dynamics rows, in the fixed order (`data = None`: the structure).
    pub(super) fn emit_ode_jacobian<P: FnMut(usize, usize, f64)>(&self, data: Option<(&[f64], &Local)>, push: &mut P) {
        let l = &self.layout;
        let (d, n, np) = (self.d(), self.n(), l.n_design);
        let val = |f: &dyn Fn() -> f64| if data.is_some() { f() } else { 0.0 };
    let node = self.ode_node();
    let nx = node.n_x();
    let na = self.act.len();
    let nn = l.n_nodes;
    let empty = Vec::new();
    let (z, a, jac) = match data {
        Some((z, loc)) => (z, &loc.ode.as_ref().expect("ode data").a, self.ode_jac(loc).expect("checked in jacobian()")),
        None => (&[][..], &empty, &empty),
    };
    // Segment `seg`'s s (1 for the structure).
    let s_at = |seg: usize| if data.is_some() { self.seg_s(z, seg) } else { 1.0 };
    for g in 0..nn {
        let (seg, i) = (self.seg_of(g), g % n);
        let h = 0.5 * s_at(seg) * self.frac[seg];
        for k in 0..d {
            let row = g * d + k;
            for j in 0..n {
                push(row, l.qi(seg * n + j, k), val(&|| self.dtau.get(i, j)));
            }
            push(row, l.vi(g, k), -h);
            if let Some(col) = self.s_col(seg) {
                push(row, col, val(&|| -0.5 * self.frac[seg] * z[l.vi(g, k)]));
            }
        }
    }
    for g in 0..nn {
        let (seg, i) = (self.seg_of(g), g % n);
        let h = 0.5 * s_at(seg) * self.frac[seg];
        for k in 0..d {
            let row = nn * d + g * d + k;
            let da = |x: usize| jac[g * d * nx + k * nx + x];
            for m in 0..d {
                push(row, l.qi(g, m), val(&|| -h * da(m)));
            }
            for m in 0..d {
                if m == k {
                    for j in 0..n {
                        push(row, l.vi(seg * n + j, k), val(&|| self.dtau.get(i, j) - if j == i { h * da(d + k) } else { 0.0 }));
                    }
                } else {
                    push(row, l.vi(g, m), val(&|| -h * da(d + m)));
                }
            }
            for a_ in 0..na {
                push(row, l.ui(g, a_), val(&|| -h * da(2 * d + a_)));
            }
            if let Some(col) = self.s_col(seg) {
                push(row, col, val(&|| -0.5 * self.frac[seg] * a[g * d + k]));
            }
            for r in 0..np {
                push(row, l.p() + r, val(&|| -h * da(2 * d + na + r)));
            }
        }
    }
    }

    /// The Hessian entries of the `ode` rows and of the cost on the `ode` unknowns (lower triangle,
    /// fixed order; `data = None`: the structure).
    pub(super) fn emit_ode_hessian<P: FnMut(usize, usize, f64)>(&self, data: Option<(&[f64], f64, &[f64], &Local)>, sigma: f64, push: &mut P) {
        let l = &self.layout;
        let (d, np, na) = (self.d(), l.n_design, self.act.len());
        let nn = l.n_nodes;
    let node = self.ode_node();
    let nx = node.n_x();
    let nl = 2 * d + na;
    let zidx = |g: usize, x: usize| {
        if x < d {
            l.qi(g, x)
        } else if x < 2 * d {
            l.vi(g, x - d)
        } else if x < 2 * d + na {
            l.ui(g, x - 2 * d)
        } else {
            l.p() + (x - nl)
        }
    };
    let mut hs: Vec<f64> = Vec::new();
    if let Some((_, _, lambda, loc)) = data {
        let od = loc.ode.as_ref().expect("ode data");
        let jac = self.ode_jac(loc).expect("checked in hessian()");
        // The nodes' blocks (ode_kernel: the adjoint form of the Hessian of lambda . a), spread
        // over threads; each node's block depends on that node alone (deterministic).
        let lam = &lambda[nn * d..2 * nn * d];
        let parts = chunked(nn, 8, |lo, hi| {
            let mut h = vec![0.0; (hi - lo) * nx * nx];
            // An Err would mean a singular mass matrix where the values succeeded; never
            // panic on it: Ipopt sees NaN and reports an invalid number.
            if node
                .hessians_batch(&od.xs[lo * nx..hi * nx], &od.a[lo * d..hi * d], &od.chol[lo * d * d..hi * d * d], &jac[lo * d * nx..hi * d * nx], &lam[lo * d..hi * d], &mut h)
                .is_err()
            {
                h.iter_mut().for_each(|x| *x = f64::NAN);
            }
            Ok(h)
        });
        hs = parts.map(|p| p.concat()).unwrap_or_else(|_| vec![f64::NAN; nn * nx * nx]);
    }
    let hv = |g: usize, a: usize, b: usize| if data.is_some() { hs[g * nx * nx + a * nx + b] } else { 0.0 };
    // Node g's s (1 for the structure).
    let s_of = |g: usize| match data {
        Some((z, ..)) => self.seg_s(z, self.seg_of(g)),
        None => 1.0,
    };
    let hf = |g: usize| 0.5 * s_of(g) * self.frac[self.seg_of(g)];
    for g in 0..nn {
        for a in 0..nl {
            for b in 0..=a {
                let mut v = -hf(g) * hv(g, a, b);
                if a == b && a >= 2 * d {
                    v += sigma * s_of(g) * self.wn[g] * self.r[a - 2 * d];
                }
                push(zidx(g, a), zidx(g, b), v);
            }
        }
    }
    let (z, lambda, jac) = match data {
        Some((z, _, lambda, loc)) => (z, lambda, self.ode_jac(loc).expect("checked in hessian()")),
        None => (&[][..], &[][..], &Vec::new()),
    };
    let slots = self.s_slots();
    if !slots.is_empty() {
        for g in 0..nn {
            let col = self.s_col(self.seg_of(g)).expect("an s unknown");
            let f = self.frac[self.seg_of(g)];
            for x in 0..nl {
                let v = if data.is_some() {
                    let mut t: f64 = (0..d).map(|k| -0.5 * f * lambda[nn * d + g * d + k] * jac[g * d * nx + k * nx + x]).sum();
                    if (d..2 * d).contains(&x) {
                        t -= 0.5 * f * lambda[g * d + (x - d)];
                    }
                    if x >= 2 * d {
                        t += sigma * self.wn[g] * self.r[x - 2 * d] * z[zidx(g, x)];
                    }
                    t
                } else {
                    0.0
                };
                push(col, zidx(g, x), v);
            }
        }
    }
    for r in 0..np {
        for g in 0..nn {
            for x in 0..nl {
                push(l.p() + r, zidx(g, x), -hf(g) * hv(g, nl + r, x));
            }
        }
        // (p_r, s): one entry per slot, summed over the nodes of its segments.
        for (slot, &col) in slots.iter().enumerate() {
            let v = if data.is_some() {
                (0..nn)
                    .filter(|&g| self.slot_of(self.seg_of(g)) == slot)
                    .map(|g| {
                        let f = self.frac[self.seg_of(g)];
                        (0..d).map(|k| -0.5 * f * lambda[nn * d + g * d + k] * jac[g * d * nx + k * nx + nl + r]).sum::<f64>()
                    })
                    .sum()
            } else {
                0.0
            };
            push(l.p() + r, col, v);
        }
        for t in 0..=r {
            let v: f64 = (0..nn).map(|g| -hf(g) * hv(g, nl + r, nl + t)).sum();
            push(l.p() + r, l.p() + t, v);
        }
    }
    }
}
