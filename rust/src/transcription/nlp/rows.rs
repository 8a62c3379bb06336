//! Values: the cost, its gradient, and every constraint row (dynamics, junctions, boundary, design equalities, durations).

use super::*;

impl Nlp {
    /// `J = (s/2) sum_g wn_g sum_a R_a U_ga^2 + time_weight * s`; with moving boundaries
    /// `J = sum_g (S_{phase(seg(g))}/2) wn_g sum_a R_a U_ga^2 + time_weight * tf`.
    pub fn objective(&self, z: &[f64]) -> Result<f64> {
        self.check_z(z)?;
        let s = self.s(z);
        if self.moving() {
            self.check_scales(z)?;
            let mut j = 0.0;
            for g in 0..self.layout.n_nodes {
                let mut jg = 0.0;
                for a in 0..self.act.len() {
                    let u = z[self.layout.ui(g, a)];
                    jg += self.wn[g] * self.r[a] * u * u;
                }
                j += 0.5 * self.seg_s(z, self.seg_of(g)) * jg;
            }
            return Ok(j + self.spec.time_weight * s + self.soft_objective(z) + self.rate_objective(z));
        }
        let mut j = 0.0;
        for g in 0..self.layout.n_nodes {
            for a in 0..self.act.len() {
                let u = z[self.layout.ui(g, a)];
                j += self.wn[g] * self.r[a] * u * u;
            }
        }
        Ok(0.5 * s * j + self.spec.time_weight * s + self.soft_objective(z) + self.rate_objective(z))
    }

    /// The force-rate penalty's part of [`Nlp::objective`] (0 without one): a regularization,
    /// not the problem's cost.
    pub fn regularization(&self, z: &[f64]) -> Result<f64> {
        self.check_z(z)?;
        self.check_scales(z)?;
        Ok(self.rate_objective(z))
    }

    pub fn gradient(&self, z: &[f64]) -> Result<Vec<f64>> {
        self.check_z(z)?;
        let s = self.s(z);
        let mut grad = vec![0.0; self.layout.n_vars()];
        if self.moving() {
            self.check_scales(z)?;
            for g in 0..self.layout.n_nodes {
                let seg = self.seg_of(g);
                let ss = self.seg_s(z, seg);
                let mut sum = 0.0;
                for a in 0..self.act.len() {
                    let k = self.layout.ui(g, a);
                    grad[k] = ss * self.wn[g] * self.r[a] * z[k];
                    sum += self.wn[g] * self.r[a] * z[k] * z[k];
                }
                grad[self.s_col(seg).expect("moving")] += 0.5 * sum;
            }
            if self.layout.free_tf {
                grad[self.layout.tf()] = self.spec.time_weight;
            }
            self.soft_gradient(z, &mut grad);
            self.rate_gradient(z, &mut grad);
            return Ok(grad);
        }
        let mut sum = 0.0;
        for g in 0..self.layout.n_nodes {
            for a in 0..self.act.len() {
                let k = self.layout.ui(g, a);
                grad[k] = s * self.wn[g] * self.r[a] * z[k];
                sum += self.wn[g] * self.r[a] * z[k] * z[k];
            }
        }
        if self.layout.free_tf {
            grad[self.layout.tf()] = 0.5 * sum + self.spec.time_weight;
        }
        self.soft_gradient(z, &mut grad);
        self.rate_gradient(z, &mut grad);
        Ok(grad)
    }

    pub fn constraints(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        let l = &self.layout;
        let (d, n, nseg) = (self.d(), self.n(), l.n_segments);
        let mut c = vec![0.0; l.n_cons()];
        if let (Some(od), true) = (&loc.ode, self.condensed()) {
            self.condensed_dynamics_rows(z, od, &mut c);
        } else if let Some(od) = &loc.ode {
            self.ode_dynamics_rows(z, &od.a, &mut c);
        } else {
            for (set, (_, f)) in self.sets.iter().zip(&loc.sets) {
                let m = set.n_pts;
                let fq = Mat::from_fn(m, d, |i, k| f[i * 2 * d + k]);
                let fv = Mat::from_fn(m, d, |i, k| f[i * 2 * d + d + k]);
                let alpha = self.sign * 0.5 * self.seg_s(z, set.seg) * set.f;
                let r = set.op_q.apply(&fq, set.n_rows).axpby(1.0, &set.op_v.apply(&fv, set.n_rows), 1.0);
                let r = match set.op_u {
                    Op::Zero => r,
                    _ => r.axpby(1.0, &set.op_u.apply(&self.u_seg(z, set.seg), set.n_rows), alpha),
                };
                // Damping: - sign Op_u D_tau Q B (see `PointSet::damp`).
                let r = match &set.damp {
                    None => r,
                    Some(dm) => {
                        let mut dq = dm.matmul(&self.seg_mat(z, 0, set.seg));
                        for i in 0..set.n_rows {
                            for (k, &b) in self.spec.chain.damping().iter().enumerate() {
                                dq.set(i, k, -self.sign * b * dq.get(i, k));
                            }
                        }
                        r.axpby(1.0, &dq, 1.0)
                    }
                };
                for (o, x) in c[set.row_base..set.row_base + set.n_rows * d].iter_mut().zip(&r.data) {
                    *o += x;
                }
            }
        }
        let col_k = |m: &Mat, k: usize| -> Vec<f64> { (0..n).map(|i| m.get(i, k)).collect() };
        // Junctions: continuity of q (and of V for ode; momentum rows come from the point sets).
        for j in 0..nseg - 1 {
            let (ql, qr) = (self.seg_mat(z, 0, j), self.seg_mat(z, 0, j + 1));
            let base = l.junctions() + j * 2 * d;
            for k in 0..d {
                c[base + k] = dot(&self.lf, &col_k(&ql, k)) - dot(&self.l0, &col_k(&qr, k));
                if l.has_velocity {
                    let (vl, vr) = (self.seg_mat(z, l.v(), j), self.seg_mat(z, l.v(), j + 1));
                    c[base + d + k] = dot(&self.lf, &col_k(&vl, k)) - dot(&self.l0, &col_k(&vr, k));
                }
            }
        }
        if self.condensed() {
            self.condensed_junction_rows(z, &mut c);
        }
        let b = l.boundary();
        let (q_first, q_last) = (self.seg_mat(z, 0, 0), self.seg_mat(z, 0, nseg - 1));
        let (f0, f1) = (self.frac[0], self.frac[nseg - 1]);
        let (s0, s1) = (self.seg_s(z, 0), self.seg_s(z, nseg - 1));
        for k in 0..d {
            let (q0k, qfk) = (col_k(&q_first, k), col_k(&q_last, k));
            let (v0, vf) = if l.has_velocity {
                let (v_first, v_last) = (self.seg_mat(z, l.v(), 0), self.seg_mat(z, l.v(), nseg - 1));
                (dot(&self.l0, &col_k(&v_first, k)) - self.spec.v0[k], dot(&self.lf, &col_k(&v_last, k)) - self.spec.vf[k])
            } else {
                (dot(&self.l0d, &q0k) - 0.5 * s0 * f0 * self.spec.v0[k], dot(&self.lfd, &qfk) - 0.5 * s1 * f1 * self.spec.vf[k])
            };
            c[b + k] = dot(&self.l0, &q0k) - self.spec.q0[k];
            c[b + d + k] = v0;
            c[b + 2 * d + k] = dot(&self.lf, &qfk) - self.spec.qf[k];
            c[b + 3 * d + k] = vf;
        }
        let p = self.p(z);
        for (e, (coef, rhs)) in self.spec.equalities.iter().enumerate() {
            c[l.equalities() + e] = dot(coef, p) - rhs;
        }
        if self.moving() {
            // sum_k f_k S_{phase(k)} - tf = 0.
            let total: f64 = (0..nseg).map(|k| self.frac[k] * self.seg_s(z, k)).sum();
            c[l.durations()] = total - self.s(z);
        }
        self.block_rows(z, &mut c)?;
        Ok(c)
    }

}
