//! The `ode` transcription with its velocities eliminated (docs/theory.md §4, "The condensed
//! `ode`"): the kinematic rows `D_tau Q - h V = 0` of [`Method::Ode`] (`h = f s / 2`, the
//! segment's half length) determine `V = D_tau Q / h` uniquely, so the NLP keeps only `Q`, `U`
//! and the dynamic rows
//!
//! ```text
//! r_i = (D_tau^2 Q)_i / h - h a(Q_i, (D_tau Q)_i / h, U_i, p) = 0      (the ode row D_tau V - h a)
//! ```
//!
//! per node, with the junction rows `V` continuity as `l(1) D_tau Q_j / h_j - l(-1) D_tau Q_{j+1} /
//! h_{j+1} = 0`. Same feasible set and same optimum as the velocity-unknown NLP (every row has
//! the value of the row it replaces at `V = D_tau Q / h`), a third fewer unknowns and half the
//! dynamics rows, and a KKT matrix whose per-segment blocks MUMPS factors with ~10x less work
//! (docs/performance.md). The derivatives are the chain rule through `v = W / h`, `W = D_tau Q`,
//! of the node kernels' `a`, `A = da/dx` and `H = d^2 (lambda . a) / dx^2` (`ode_kernel`),
//! written out in docs/theory.md; `a` is linear in `u` with a coefficient free of `v`, so
//! `H_uu = H_uv = 0` and `U_i` meets only its own node's `Q_i` in the Hessian.

use super::*;

impl Nlp {
    /// Whether this NLP is the condensed `ode`.
    pub(super) fn condensed(&self) -> bool {
        self.spec.method == Method::OdeCondensed
    }

    /// Segment `seg`'s half length `h = f s / 2` at `z` (`s = 1` for the structure walks).
    fn half(&self, z: Option<&[f64]>, seg: usize) -> f64 {
        0.5 * self.frac[seg] * z.map(|z| self.seg_s(z, seg)).unwrap_or(1.0)
    }

    /// The `N d` dynamics rows into `c` (`od`: the nodes' local data at `z`).
    pub(super) fn condensed_dynamics_rows(&self, z: &[f64], od: &super::cache::OdeData, c: &mut [f64]) {
        let d = self.d();
        for g in 0..self.layout.n_nodes {
            let h = self.half(Some(z), self.seg_of(g));
            for k in 0..d {
                c[g * d + k] = od.ddq[g * d + k] / h - h * od.a[g * d + k];
            }
        }
    }

    /// The velocity-continuity junction rows `l(1) W_j / h_j - l(-1) W_{j+1} / h_{j+1}` into `c`.
    pub(super) fn condensed_junction_rows(&self, z: &[f64], c: &mut [f64]) {
        let l = &self.layout;
        let d = self.d();
        for j in 0..l.n_segments - 1 {
            let (ql, qr) = (self.seg_mat(z, 0, j), self.seg_mat(z, 0, j + 1));
            let (hl, hr) = (self.half(Some(z), j), self.half(Some(z), j + 1));
            let base = l.junctions() + j * 2 * d;
            for k in 0..d {
                let wl: f64 = (0..self.n()).map(|i| self.lfd[i] * ql.get(i, k)).sum();
                let wr: f64 = (0..self.n()).map(|i| self.l0d[i] * qr.get(i, k)).sum();
                c[base + d + k] = wl / hl - wr / hr;
            }
        }
    }

    /// The Jacobian entries of the dynamics rows in the fixed order (`data = None`: the structure).
    pub(super) fn emit_condensed_jacobian<P: FnMut(usize, usize, f64)>(&self, data: Option<(&[f64], &Local)>, push: &mut P) {
        let l = &self.layout;
        let (d, n, np, na) = (self.d(), self.n(), l.n_design, self.act.len());
        let nx = 2 * d + na + np;
        let empty = Vec::new();
        let (od, jac) = match data {
            Some((_, loc)) => {
                let od = loc.ode.as_ref().expect("ode data");
                (Some(od), self.ode_jac(loc).expect("checked in jacobian()"))
            }
            None => (None, &empty),
        };
        let z = data.map(|(z, _)| z);
        for g in 0..l.n_nodes {
            let (seg, i) = (self.seg_of(g), g % n);
            let h = self.half(z, seg);
            let hf = 0.5 * self.frac[seg];
            let v = |m: usize| od.map(|o| o.xs[g * nx + d + m]).unwrap_or(0.0);
            for k in 0..d {
                let row = g * d + k;
                let da = |x: usize| if data.is_some() { jac[g * d * nx + k * nx + x] } else { 0.0 };
                for j in 0..n {
                    let (d2, d1) = (self.dtau2.get(i, j), self.dtau.get(i, j));
                    for m in 0..d {
                        let mut t = -da(d + m) * d1;
                        if m == k {
                            t += d2 / h;
                        }
                        if j == i {
                            t -= h * da(m);
                        }
                        push(row, l.qi(seg * n + j, m), if data.is_some() { t } else { 0.0 });
                    }
                }
                for a_ in 0..na {
                    push(row, l.ui(g, a_), -h * da(2 * d + a_));
                }
                if let Some(col) = self.s_col(seg) {
                    let t = od.map(|o| {
                        let av: f64 = (0..d).map(|m| da(d + m) * v(m)).sum();
                        hf * (-o.ddq[g * d + k] / (h * h) - o.a[g * d + k] + av)
                    });
                    push(row, col, t.unwrap_or(0.0));
                }
                for r in 0..np {
                    push(row, l.p() + r, -h * da(2 * d + na + r));
                }
            }
        }
    }

    /// The Jacobian entries of the velocity-continuity junction rows (row `junctions + 2 d j + d + k`).
    pub(super) fn emit_condensed_junction_jacobian<P: FnMut(usize, usize, f64)>(&self, z: Option<&[f64]>, j: usize, k: usize, push: &mut P) {
        let l = &self.layout;
        let (d, n) = (self.d(), self.n());
        let row = l.junctions() + j * 2 * d + d + k;
        let (hl, hr) = (self.half(z, j), self.half(z, j + 1));
        let on = z.is_some();
        for i in 0..n {
            push(row, l.qi(j * n + i, k), if on { self.lfd[i] / hl } else { 0.0 });
        }
        for i in 0..n {
            push(row, l.qi((j + 1) * n + i, k), if on { -self.l0d[i] / hr } else { 0.0 });
        }
        let (cl, cr) = (self.s_col(j), self.s_col(j + 1));
        let w = |seg: usize, lrow: &[f64]| z.map(|z| (0..n).map(|i| lrow[i] * z[l.qi(seg * n + i, k)]).sum::<f64>()).unwrap_or(0.0);
        let tl = if on { -0.5 * self.frac[j] * w(j, &self.lfd) / (hl * hl) } else { 0.0 };
        let tr = if on { 0.5 * self.frac[j + 1] * w(j + 1, &self.l0d) / (hr * hr) } else { 0.0 };
        match (cl, cr) {
            (Some(a), Some(b)) if a == b => push(row, a, tl + tr),
            (Some(a), Some(b)) => {
                push(row, a, tl);
                push(row, b, tr);
            }
            _ => {}
        }
    }

    /// The Hessian entries of the condensed rows and of the cost (lower triangle, fixed order;
    /// `data = None`: the structure). Blocks: per segment the dense `Q_seg` block; per node
    /// `U_g` against `Q_g`, and `U_g` against itself; then for every extra unknown `e` (the `s`
    /// slots, then `p`) its `Q`, `U` and extra entries (an `s` slot only over its segments).
    pub(super) fn emit_condensed_hessian<P: FnMut(usize, usize, f64)>(&self, data: Option<(&[f64], f64, &[f64], &Local)>, sigma: f64, push: &mut P) {
        let l = &self.layout;
        let (d, n, na, nseg) = (self.d(), self.n(), self.act.len(), l.n_segments);
        let nn = l.n_nodes;
        let acc = data.map(|(z, _, lambda, loc)| self.condensed_hessian(z, sigma, lambda, loc));
        for seg in 0..nseg {
            for a in 0..n * d {
                for b in 0..=a {
                    push(seg * n * d + a, seg * n * d + b, acc.as_ref().map(|h| h.qq[seg].get(a, b)).unwrap_or(0.0));
                }
            }
        }
        for g in 0..nn {
            for a_ in 0..na {
                for m in 0..d {
                    push(l.ui(g, a_), l.qi(g, m), acc.as_ref().map(|h| h.uq[(g * na + a_) * d + m]).unwrap_or(0.0));
                }
                for b_ in 0..=a_ {
                    push(l.ui(g, a_), l.ui(g, b_), acc.as_ref().map(|h| h.uu[(g * na + a_) * na + b_]).unwrap_or(0.0));
                }
            }
        }
        // U meets p too here (a depends on p through M^-1 S u).
        self.emit_extra_columns(
            true,
            &|a, e| acc.as_ref().map(|h| h.qe.get(a, e)).unwrap_or(0.0),
            &|g, a_, e| acc.as_ref().map(|h| h.ue.get(g * na + a_, e)).unwrap_or(0.0),
            &|e, e2| acc.as_ref().map(|h| h.ee.get(e, e2)).unwrap_or(0.0),
            push,
        );
    }

    /// The Hessian's blocks at `z` (see [`Nlp::emit_condensed_hessian`]); segments on threads.
    fn condensed_hessian(&self, z: &[f64], sigma: f64, lambda: &[f64], loc: &Local) -> CondensedHessian {
        let l = &self.layout;
        let (d, n, np, na, nseg) = (self.d(), self.n(), l.n_design, self.act.len(), l.n_segments);
        let nn = l.n_nodes;
        let nx = 2 * d + na + np;
        let ns = self.s_slots().len();
        let ne = ns + np;
        let od = loc.ode.as_ref().expect("ode data");
        let jac = self.ode_jac(loc).expect("checked in hessian()");
        let node = self.ode_node();
        // Per segment: its Q block and its nodes' (U, Q), (U, U), extra-column and extra-extra
        // terms, each from that segment alone (bitwise independent of the split over threads).
        let parts = chunked(nseg, 1, |lo, hi| {
            let mut out = Vec::with_capacity(hi - lo);
            let mut hn = vec![0.0; n * nx * nx];
            for seg in lo..hi {
                let (g0, g1) = (seg * n, (seg + 1) * n);
                let lam = &lambda[g0 * d..g1 * d];
                if node
                    .hessians_batch(&od.xs[g0 * nx..g1 * nx], &od.a[g0 * d..g1 * d], &od.chol[g0 * d * d..g1 * d * d], &jac[g0 * d * nx..g1 * d * nx], lam, &mut hn)
                    .is_err()
                {
                    hn.iter_mut().for_each(|x| *x = f64::NAN);
                }
                out.push(self.condensed_segment(z, sigma, seg, lam, od, &jac[g0 * d * nx..g1 * d * nx], &hn));
            }
            Ok(out)
        })
        .expect("segment Hessians do not fail");
        let mut qq = Vec::with_capacity(nseg);
        let mut uq = vec![0.0; nn * na * d];
        let mut uu = vec![0.0; nn * na * na];
        let mut qe = Mat::zeros(nn * d, ne);
        let mut ue = Mat::zeros(nn * na, ne);
        let mut ee = Mat::zeros(ne, ne);
        for (seg, part) in parts.into_iter().flatten().enumerate() {
            qq.push(part.qq);
            let (g0, g1) = (seg * n, (seg + 1) * n);
            uq[g0 * na * d..g1 * na * d].copy_from_slice(&part.uq);
            uu[g0 * na * na..g1 * na * na].copy_from_slice(&part.uu);
            let slot = self.s_col(seg).map(|_| self.slot_of(seg));
            // Local extras: [s (if an unknown), p]; map them to e.
            let emap = |x: usize| match slot {
                Some(sl) if x == 0 => sl,
                Some(_) => ns + x - 1,
                None => ns + x,
            };
            let nloc = part.ee.rows;
            for x in 0..nloc {
                let e = emap(x);
                for r in 0..n * d {
                    let t = qe.get(g0 * d + r, e) + part.qe.get(r, x);
                    qe.set(g0 * d + r, e, t);
                }
                for r in 0..n * na {
                    let t = ue.get(g0 * na + r, e) + part.ue.get(r, x);
                    ue.set(g0 * na + r, e, t);
                }
                for y in 0..nloc {
                    let e2 = emap(y);
                    let t = ee.get(e, e2) + part.ee.get(x, y);
                    ee.set(e, e2, t);
                }
            }
        }
        // The junction rows' second derivatives: (Q, s) and (s, s) of l(1) W_j / h_j - l(-1) W_{j+1} / h_{j+1}.
        for j in 0..nseg.saturating_sub(1) {
            for k in 0..d {
                let mu = lambda[l.junctions() + j * 2 * d + d + k];
                for (seg, lrow, sgn) in [(j, &self.lfd, 1.0), (j + 1, &self.l0d, -1.0)] {
                    let Some(_) = self.s_col(seg) else { continue };
                    let e = self.slot_of(seg);
                    let h = self.half(Some(z), seg);
                    let hf = 0.5 * self.frac[seg];
                    let w: f64 = (0..n).map(|i| lrow[i] * z[l.qi(seg * n + i, k)]).sum();
                    for i in 0..n {
                        let r = (seg * n + i) * d + k;
                        let t = qe.get(r, e) - sgn * mu * hf * lrow[i] / (h * h);
                        qe.set(r, e, t);
                    }
                    let t = ee.get(e, e) + sgn * mu * 2.0 * hf * hf * w / (h * h * h);
                    ee.set(e, e, t);
                }
            }
        }
        CondensedHessian { qq, uq, uu, qe, ue, ee }
    }

    /// One segment's terms of the Hessian (`lam`: its nodes' dynamics multipliers, `jac`/`hn`:
    /// its nodes' `A` and `H`). Local extras: `[s if an unknown, p]`.
    #[allow(clippy::too_many_arguments)]
    fn condensed_segment(&self, z: &[f64], sigma: f64, seg: usize, lam: &[f64], od: &super::cache::OdeData, jac: &[f64], hn: &[f64]) -> SegmentHessian {
        let (d, n, np, na) = (self.d(), self.n(), self.layout.n_design, self.act.len());
        let nx = 2 * d + na + np;
        let has_s = usize::from(self.s_col(seg).is_some());
        let nloc = has_s + np;
        let h = self.half(Some(z), seg);
        let hf = 0.5 * self.frac[seg];
        let s = self.seg_s(z, seg);
        let g0 = seg * n;
        let (dt, dt2) = (&self.dtau, &self.dtau2);
        let mut qq = Mat::zeros(n * d, n * d);
        let mut uq = vec![0.0; n * na * d];
        let mut uu = vec![0.0; n * na * na];
        let mut qe = Mat::zeros(n * d, nloc);
        let mut ue = Mat::zeros(n * na, nloc);
        let mut ee = Mat::zeros(nloc, nloc);
        let mut c = vec![0.0; n];
        for m in 0..d {
            for mp in 0..d {
                // -(1/h) D^T diag(H_vv(m, mp)) D into the (m, mp) joint block.
                for i in 0..n {
                    c[i] = -hn[i * nx * nx + (d + m) * nx + d + mp] / h;
                }
                for i in 0..n {
                    let di = dt.row(i);
                    for j in 0..n {
                        let t = c[i] * di[j];
                        if t == 0.0 {
                            continue;
                        }
                        let row = qq.row_mut(j * d + m);
                        for jp in 0..n {
                            row[jp * d + mp] += t * di[jp];
                        }
                    }
                }
                for i in 0..n {
                    let hx = |a: usize, b: usize| hn[i * nx * nx + a * nx + b];
                    // -h H_qq at (i, i); -H_qv(m, mp) D_{i j'} at (i, j'); -H_vq(m, mp) D_{i j} at (j, i).
                    let t = qq.get(i * d + m, i * d + mp) - h * hx(m, mp);
                    qq.set(i * d + m, i * d + mp, t);
                    for j in 0..n {
                        let t = qq.get(i * d + m, j * d + mp) - hx(m, d + mp) * dt.get(i, j);
                        qq.set(i * d + m, j * d + mp, t);
                        let t = qq.get(j * d + m, i * d + mp) - hx(d + m, mp) * dt.get(i, j);
                        qq.set(j * d + m, i * d + mp, t);
                    }
                }
            }
        }
        for i in 0..n {
            let g = g0 + i;
            let hx = |a: usize, b: usize| hn[i * nx * nx + a * nx + b];
            let x = &od.xs[g * nx..(g + 1) * nx];
            let v = &x[d..2 * d];
            let lg = &lam[i * d..(i + 1) * d];
            // G = lambda^T A (the gradient of lambda . a over x).
            let grad = |col: usize| (0..d).map(|k| lg[k] * jac[i * d * nx + k * nx + col]).sum::<f64>();
            let hv = |a: usize| (0..d).map(|mp| hx(a, d + mp) * v[mp]).sum::<f64>();
            for a_ in 0..na {
                let xu = 2 * d + a_;
                for m in 0..d {
                    uq[(i * na + a_) * d + m] = -h * hx(xu, m);
                }
                for b_ in 0..na {
                    let mut t = -h * hx(xu, 2 * d + b_);
                    if a_ == b_ {
                        t += sigma * s * self.wn[g] * self.r[a_];
                    }
                    uu[(i * na + a_) * na + b_] = t;
                }
            }
            if has_s == 1 {
                for m in 0..d {
                    let tq = hf * (-grad(m) + hv(m));
                    let t = qe.get(i * d + m, 0) + tq;
                    qe.set(i * d + m, 0, t);
                    let hvm = hv(d + m) / h;
                    for j in 0..n {
                        let tv = hf * (hvm * dt.get(i, j) - lg[m] * dt2.get(i, j) / (h * h));
                        let t = qe.get(j * d + m, 0) + tv;
                        qe.set(j * d + m, 0, t);
                    }
                }
                for a_ in 0..na {
                    let xu = 2 * d + a_;
                    let u = x[xu];
                    ue.set(i * na + a_, 0, hf * (-grad(xu) + hv(xu)) + sigma * self.wn[g] * self.r[a_] * u);
                }
                let ddq = &od.ddq[g * d..(g + 1) * d];
                let lddq: f64 = (0..d).map(|k| lg[k] * ddq[k]).sum();
                let vhv: f64 = (0..d).map(|m| v[m] * hv(d + m)).sum();
                let t = ee.get(0, 0) + hf * hf * (2.0 * lddq / (h * h * h) - vhv / h);
                ee.set(0, 0, t);
            }
            for r in 0..np {
                let xp = 2 * d + na + r;
                let e = has_s + r;
                for m in 0..d {
                    let t = qe.get(i * d + m, e) - h * hx(m, xp);
                    qe.set(i * d + m, e, t);
                    for j in 0..n {
                        let t = qe.get(j * d + m, e) - hx(d + m, xp) * dt.get(i, j);
                        qe.set(j * d + m, e, t);
                    }
                }
                for a_ in 0..na {
                    let t = ue.get(i * na + a_, e) - h * hx(2 * d + a_, xp);
                    ue.set(i * na + a_, e, t);
                }
                if has_s == 1 {
                    let t = ee.get(e, 0) + hf * (-grad(xp) + hv(xp));
                    ee.set(e, 0, t);
                    ee.set(0, e, t);
                }
                for t_ in 0..np {
                    let e2 = has_s + t_;
                    let t = ee.get(e, e2) - h * hx(xp, 2 * d + na + t_);
                    ee.set(e, e2, t);
                }
            }
        }
        SegmentHessian { qq, uq, uu, qe, ue, ee }
    }
}

/// One segment's Hessian terms over its local unknowns (`uq`: node-major `na x d` blocks,
/// `uu`: node-major `na x na`; `qe`, `ue`, `ee` over the local extras `[s, p]`).
struct SegmentHessian {
    qq: Mat,
    uq: Vec<f64>,
    uu: Vec<f64>,
    qe: Mat,
    ue: Mat,
    ee: Mat,
}

/// The whole Hessian's blocks: per segment `qq`, per node `uq` / `uu`, and the extra columns
/// `qe` (`N d x n_e`), `ue` (`N n_act x n_e`), `ee` (`n_e x n_e`, symmetric).
struct CondensedHessian {
    qq: Vec<Mat>,
    uq: Vec<f64>,
    uu: Vec<f64>,
    qe: Mat,
    ue: Mat,
    ee: Mat,
}
