//! The exact Lagrangian Hessian (lower triangle): collocation blocks by hyper-dual sweeps, ode blocks per node (on threads), the cost and the `tf`/design cross terms.

use super::*;

impl Nlp {
    /// Hessian of `sigma J + lambda . c` (lower triangle) in the order of [`Nlp::hessian_structure`].
    pub fn hessian(&self, z: &[f64], sigma: f64, lambda: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        if lambda.len() != self.layout.n_cons() {
            return invalid!("lambda has {} entries, expected {}", lambda.len(), self.layout.n_cons());
        }
        check_finite("lambda", lambda)?;
        check_finite("obj_factor", &[sigma])?;
        let loc = self.local(z)?;
        if self.spec.method.is_ode() {
            self.ode_jac(&loc)?;
        }
        let (mut r, mut c, mut v) = (vec![], vec![], Vec::with_capacity(self.hess_rows.len()));
        self.emit_hessian(Some((z, sigma, lambda, &loc)), &mut r, &mut c, &mut v);
        if !self.block_hess_pos.is_empty() {
            debug_assert_eq!(v.len(), self.n_core_hess);
            v.resize(self.hess_rows.len(), 0.0);
            let mut i = 0;
            self.emit_block_hessian(Some((z, sigma, lambda, &loc)), &mut |_, _, x| {
                v[self.block_hess_pos[i]] += x;
                i += 1;
            });
        }
        Ok(v)
    }

    /// The Hessian of the collocation rows, weighted by `lambda`: per segment the dense
    /// `(n d) x (n d)` block of `Q_seg`; the cross terms of every `Q` with the extra variables
    /// `e = [s slots ([`Nlp::s_slots`]: tf if free, or the phase scales), p]` (`N d x n_e`); and
    /// the `n_e x n_e` block.
    pub(super) fn colloc_hessian(&self, z: &[f64], lambda: &[f64], loc: &Local) -> (Vec<Mat>, Mat, Mat) {
        let (d, n) = (self.d(), self.n());
        let col = self.colloc();
        let nx = col.n_x();
        let ns = self.s_slots().len();
        let ne = ns + self.layout.n_design;
        // The set's local extras x[2d..] = (s if an unknown, p) as extra indices e.
        let has_s = usize::from(col.free_tf);
        let nseg = self.layout.n_segments;
        let mut qq = vec![Mat::zeros(n * d, n * d); nseg];
        let mut qe = Mat::zeros(self.layout.n_nodes * d, ne);
        let mut ee = Mat::zeros(ne, ne);
        // The multiplier directions of every set's points, then the points' Hessian blocks over
        // threads (the bulk of the work; each block depends on its point alone, so the result
        // does not depend on the number of threads).
        let dirs: Vec<(Mat, Mat)> = self
            .sets
            .iter()
            .map(|set| {
                let lam = Mat::from_vec(set.n_rows, d, lambda[set.row_base..set.row_base + set.n_rows * d].to_vec());
                (set.op_q.apply_t(&lam, set.n_pts), set.op_v.apply_t(&lam, set.n_pts))
            })
            .collect();
        let offs = self.point_offsets();
        let total = offs[self.sets.len()];
        let parts = chunked(total, 16, |lo, hi| {
            let mut out = vec![0.0; (hi - lo) * nx * nx];
            for gp in lo..hi {
                let si = offs.partition_point(|&o| o <= gp) - 1;
                let (set, (xs, _), (mu, nu)) = (&self.sets[si], &loc.sets[si], &dirs[si]);
                let pt = gp - offs[si];
                let h = &mut out[(gp - lo) * nx * nx..(gp - lo + 1) * nx * nx];
                col.hessian(&xs[pt * nx..(pt + 1) * nx], self.seg_s(z, set.seg), set.f, mu.row(pt), nu.row(pt), h);
            }
            Ok(out)
        })
        .expect("point Hessians do not fail");
        let hall = parts.concat();
        for (si, set) in self.sets.iter().enumerate() {
            let m = set.n_pts;
            let emap = |le: usize| if le < has_s { self.slot_of(set.seg) } else { ns + le - has_s };
            let hl = &hall[offs[si] * nx * nx..offs[si + 1] * nx * nx];
            let hx = |pt: usize, a: usize, b: usize| hl[pt * nx * nx + a * nx + b];
            let rq_dense = match &set.rq {
                Op::Dense(r) => Some(r),
                _ => None,
            };
            let block = &mut qq[set.seg];
            for k in 0..d {
                for l in 0..d {
                    // t1 = diag(H_qq) Rq + diag(H_qX) Rx ; t2 = diag(H_Xq) Rq + diag(H_XX) Rx
                    let mut t1 = Mat::zeros(m, n);
                    let mut t2 = Mat::zeros(m, n);
                    for pt in 0..m {
                        let (hqq, hqx, hxq, hxx) = (hx(pt, k, l), hx(pt, k, d + l), hx(pt, d + k, l), hx(pt, d + k, d + l));
                        let rx = set.rx.row(pt);
                        for (t, (hq, hxv)) in [(&mut t1, (hqq, hqx)), (&mut t2, (hxq, hxx))] {
                            let row = t.row_mut(pt);
                            match rq_dense {
                                Some(r) => {
                                    for j in 0..n {
                                        row[j] = hq * r.get(pt, j) + hxv * rx[j];
                                    }
                                }
                                None => {
                                    for j in 0..n {
                                        row[j] = hxv * rx[j];
                                    }
                                    row[pt] += hq;
                                }
                            }
                        }
                    }
                    let blk = set.rq.left_t(&t1).axpby(1.0, &set.rx.matmul_tn(&t2), 1.0);
                    for i in 0..n {
                        for j in 0..n {
                            block.data[(i * d + k) * n * d + j * d + l] += blk.get(i, j);
                        }
                    }
                }
                for le in 0..nx - 2 * d {
                    let (xe, e) = (2 * d + le, emap(le));
                    let gq: Vec<f64> = (0..m).map(|pt| hx(pt, k, xe)).collect();
                    let gx: Vec<f64> = (0..m).map(|pt| hx(pt, d + k, xe)).collect();
                    let v1 = match &set.rq {
                        Op::Dense(r) => r.matvec_t(&gq),
                        _ => gq.clone(),
                    };
                    let v2 = set.rx.matvec_t(&gx);
                    for i in 0..n {
                        let a = (set.seg * n + i) * d + k;
                        let t = qe.get(a, e) + v1[i] + v2[i];
                        qe.set(a, e, t);
                    }
                }
            }
            for la in 0..nx - 2 * d {
                for lb in 0..nx - 2 * d {
                    let t: f64 = (0..m).map(|pt| hx(pt, 2 * d + la, 2 * d + lb)).sum();
                    let (ea, eb) = (emap(la), emap(lb));
                    let t = ee.get(ea, eb) + t;
                    ee.set(ea, eb, t);
                }
            }
        }
        (qq, qe, ee)
    }

    pub(super) fn emit_hessian(&self, data: Option<(&[f64], f64, &[f64], &Local)>, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
        let l = &self.layout;
        let (d, n, na, nseg) = (self.d(), self.n(), self.act.len(), l.n_segments);
        let nn = l.n_nodes;
        let mut push = |r: usize, c: usize, v: f64| {
            debug_assert!(r >= c);
            if data.is_none() {
                rows.push(r);
                cols.push(c);
            }
            vals.push(v);
        };
        let sigma = data.map(|(_, sg, _, _)| sg).unwrap_or(0.0);
        // Segment `seg`'s s (1 for the structure).
        let s_at = |seg: usize| data.map(|(z, ..)| self.seg_s(z, seg)).unwrap_or(1.0);
        if self.condensed() {
            self.emit_condensed_hessian(data, sigma, &mut push);
        } else if self.spec.method == Method::Ode {
            self.emit_ode_hessian(data, sigma, &mut push);
        } else {
            let hes = data.map(|(z, _, lambda, loc)| self.colloc_hessian(z, lambda, loc));
            // Q blocks per segment (lower triangle).
            for seg in 0..nseg {
                for a in 0..n * d {
                    for b in 0..=a {
                        let v = hes.as_ref().map(|h| h.0[seg].get(a, b)).unwrap_or(0.0);
                        push(seg * n * d + a, seg * n * d + b, v);
                    }
                }
            }
            for g in 0..nn {
                for a_ in 0..na {
                    push(l.ui(g, a_), l.ui(g, a_), sigma * s_at(self.seg_of(g)) * self.wn[g] * self.r[a_]);
                }
            }
            // U-s: d/ds of alpha(s) Op_u U, and the cost.
            let mu_u: Option<Mat> = data.map(|(z, _, lambda, _)| {
                let mut m = Mat::zeros(nn, na);
                for set in self.sets.iter().filter(|s| !matches!(s.op_u, Op::Zero)) {
                    let lam = Mat::from_vec(set.n_rows, d, lambda[set.row_base..set.row_base + set.n_rows * d].to_vec());
                    let mu = set.op_u.apply_t(&lam, n);
                    for i in 0..n {
                        let g = set.seg * n + i;
                        for (a_, &k) in self.act.iter().enumerate() {
                            let t = m.get(g, a_) + 0.5 * self.sign * set.f * mu.get(i, k);
                            m.set(g, a_, t);
                        }
                    }
                }
                for g in 0..nn {
                    for a_ in 0..na {
                        let t = m.get(g, a_) + sigma * self.wn[g] * self.r[a_] * z[l.ui(g, a_)];
                        m.set(g, a_, t);
                    }
                }
                m
            });
            // U meets only the s slots (u enters linearly, with a constant coefficient).
            self.emit_extra_columns(
                false,
                &|a, e| hes.as_ref().map(|h| h.1.get(a, e)).unwrap_or(0.0),
                &|g, a_, _| mu_u.as_ref().map(|m| m.get(g, a_)).unwrap_or(0.0),
                &|e, e2| hes.as_ref().map(|h| h.2.get(e, e2)).unwrap_or(0.0),
                &mut push,
            );
        }
    }

    /// The Hessian entries of the extra unknowns `e` (the `s` slots, then `p`) in the fixed
    /// order: per `e` its `Q` entries (`qe(a, e)`, `a` over `N d`), its `U` entries (`ue(g, a_, e)`;
    /// for the `p` columns only when `u_with_p`), and `ee(e, e2)` for `e2 <= e`. An `s` slot has
    /// entries only over its own segments, and two different phase scales never meet (a row
    /// depends on one `s`).
    pub(super) fn emit_extra_columns<P: FnMut(usize, usize, f64)>(
        &self,
        u_with_p: bool,
        qe: &dyn Fn(usize, usize) -> f64,
        ue: &dyn Fn(usize, usize, usize) -> f64,
        ee: &dyn Fn(usize, usize) -> f64,
        push: &mut P,
    ) {
        let l = &self.layout;
        let (d, n, na, nn) = (self.d(), self.n(), self.act.len(), l.n_nodes);
        let slots = self.s_slots();
        let ns = slots.len();
        let ne = ns + l.n_design;
        let zcol = |e: usize| if e < ns { slots[e] } else { l.p() + (e - ns) };
        let in_slot = |e: usize, seg: usize| e >= ns || self.slot_of(seg) == e;
        for e in 0..ne {
            let ze = zcol(e);
            for a in 0..nn * d {
                if in_slot(e, a / (n * d)) {
                    push(ze, a, qe(a, e));
                }
            }
            if e < ns || u_with_p {
                for g in (0..nn).filter(|&g| in_slot(e, self.seg_of(g))) {
                    for a_ in 0..na {
                        push(ze, l.ui(g, a_), ue(g, a_, e));
                    }
                }
            }
            for e2 in 0..=e {
                if e < ns && e2 != e {
                    continue;
                }
                push(ze, zcol(e2), ee(e, e2));
            }
        }
    }
}
