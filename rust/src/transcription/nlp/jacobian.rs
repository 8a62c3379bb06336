//! The sparse Jacobian: row groups of the collocation sets and one emission walk for both the structure and the values.

use super::*;

/// One segment's columns of a row group: `(segment, blocks[k][l], op_u and f if the segment's U
/// enters these rows)`.
pub(super) type SegmentCols = (usize, Vec<Vec<Mat>>, Option<(Op, f64)>);

/// Accumulated Jacobian of one row block: per segment the `d x d` blocks (n_rows x n), and the
/// `s` and `p` columns (n_rows x d each).
pub(super) struct RowGroup {
    pub(super) row_base: usize,
    pub(super) n_rows: usize,
    /// `(segment, blocks[k][l], op_u and f if the segment's U enters these rows)`.
    pub(super) cols: Vec<SegmentCols>,
    /// Per `s` unknown the rows depend on, `(column of z, entries)`: `tf` when free, or with
    /// moving boundaries the phase scale of each segment in the group (a momentum junction's
    /// rows can span two phases).
    pub(super) s: Vec<(usize, Mat)>,
    pub(super) p: Vec<Mat>,
}


impl Nlp {
    /// Jacobian values in the order of [`Nlp::jacobian_structure`].
    pub fn jacobian(&self, z: &[f64]) -> Result<Vec<f64>> {
        let loc = self.local(z)?;
        if self.spec.method.is_ode() {
            self.ode_jac(&loc)?;
        } else {
            self.local_jac(&loc)?;
        }
        let (mut r, mut c, mut v) = (vec![], vec![], Vec::with_capacity(self.jac_rows.len()));
        self.emit_jacobian(Some((z, &loc)), &mut r, &mut c, &mut v);
        Ok(v)
    }

    /// The row groups of the collocation sets, with (when `loc` is given) their dense blocks.
    pub(super) fn row_groups(&self, jacs: Option<&Vec<Vec<f64>>>) -> Vec<RowGroup> {
        let (d, n) = (self.d(), self.n());
        let nx = self.colloc().n_x();
        let np = self.layout.n_design;
        let mut groups: Vec<RowGroup> = Vec::new();
        for (si, set) in self.sets.iter().enumerate() {
            let gi = match groups.iter().position(|g| g.row_base == set.row_base) {
                Some(i) => i,
                None => {
                    groups.push(RowGroup {
                        row_base: set.row_base,
                        n_rows: set.n_rows,
                        cols: vec![],
                        s: vec![],
                        p: vec![Mat::zeros(set.n_rows, d); np],
                    });
                    groups.len() - 1
                }
            };
            let group = &mut groups[gi];
            let ci = match group.cols.iter().position(|c| c.0 == set.seg) {
                Some(i) => i,
                None => {
                    group.cols.push((set.seg, vec![vec![Mat::zeros(set.n_rows, n); d]; d], None));
                    group.cols.len() - 1
                }
            };
            if !matches!(set.op_u, Op::Zero) {
                group.cols[ci].2 = Some((set.op_u.clone(), set.f));
            }
            // The set's s column (created in the structure walk too).
            let s_entry = self.s_col(set.seg).map(|c| match group.s.iter().position(|e| e.0 == c) {
                Some(i) => i,
                None => {
                    group.s.push((c, Mat::zeros(set.n_rows, d)));
                    group.s.len() - 1
                }
            });
            let Some(jacs) = jacs else { continue };
            // Damping: d(- sign Op_u D_tau Q B)/dQ, constant, into the (k, k) blocks.
            if let Some(dm) = &set.damp {
                for (k, &b) in self.spec.chain.damping().iter().enumerate() {
                    let target = &mut group.cols[ci].1[k][k];
                    *target = target.axpby(1.0, dm, -self.sign * b);
                }
            }
            let jac = &jacs[si];
            let m = set.n_pts;
            let dfdx = |pt: usize, row: usize, x: usize| jac[pt * 2 * d * nx + row * nx + x];
            for k in 0..d {
                for l in 0..d {
                    let a: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, l)).collect();
                    let b: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, d + l)).collect();
                    let c: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, l)).collect();
                    let e: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, d + l)).collect();
                    let mut p1 = Mat::zeros(set.n_rows, m);
                    set.op_q.add_times_diag(&a, &mut p1);
                    set.op_v.add_times_diag(&c, &mut p1);
                    let mut p2 = Mat::zeros(set.n_rows, m);
                    set.op_q.add_times_diag(&b, &mut p2);
                    set.op_v.add_times_diag(&e, &mut p2);
                    let blk = set.rq.right(&p1).axpby(1.0, &p2.matmul(&set.rx), 1.0);
                    let target = &mut group.cols[ci].1[k][l];
                    *target = target.axpby(1.0, &blk, 1.0);
                }
                let mut extra: Vec<(usize, &mut Mat)> = Vec::new();
                if let Some(i) = s_entry {
                    extra.push((2 * d, &mut group.s[i].1));
                }
                for (r, pc) in group.p.iter_mut().enumerate() {
                    extra.push((nx - np + r, pc));
                }
                for (x, target) in extra {
                    let gq: Vec<f64> = (0..m).map(|pt| dfdx(pt, k, x)).collect();
                    let gv: Vec<f64> = (0..m).map(|pt| dfdx(pt, d + k, x)).collect();
                    let col = set.op_q.apply_vec(&gq, set.n_rows);
                    let colv = set.op_v.apply_vec(&gv, set.n_rows);
                    for i in 0..set.n_rows {
                        let t = target.get(i, k) + col[i] + colv[i];
                        target.set(i, k, t);
                    }
                }
            }
        }
        groups
    }

    /// Walks the Jacobian in its fixed order; with `data = None` it emits the structure (values 0).
    pub(super) fn emit_jacobian(&self, data: Option<(&[f64], &Local)>, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
        let l = &self.layout;
        let (d, n, np, nseg) = (self.d(), self.n(), l.n_design, l.n_segments);
        // Segment `seg`'s s (1 for the structure).
        let s_at = |seg: usize| data.map(|(z, _)| self.seg_s(z, seg)).unwrap_or(1.0);
        let mut push = |r: usize, c: usize, v: f64| {
            if data.is_none() {
                rows.push(r);
                cols.push(c);
            }
            vals.push(v);
        };
        let val = |f: &dyn Fn() -> f64| if data.is_some() { f() } else { 0.0 };
        if self.condensed() {
            self.emit_condensed_jacobian(data, &mut push);
        } else if self.spec.method == Method::Ode {
            self.emit_ode_jacobian(data, &mut push);
        } else {
            let jacs = data.map(|(_, loc)| self.local_jac(loc).expect("checked in jacobian()"));
            let groups = self.row_groups(jacs);
            for group in &groups {
                for r in 0..group.n_rows {
                    for k in 0..d {
                        let row = group.row_base + r * d + k;
                        for (seg, blocks, op_u) in &group.cols {
                            for j in 0..n {
                                for m in 0..d {
                                    push(row, l.qi(seg * n + j, m), blocks[k][m].get(r, j));
                                }
                            }
                            let Some((op_u, f)) = op_u else { continue };
                            let alpha = self.sign * 0.5 * s_at(*seg) * f;
                            for (a_, _) in self.act.iter().enumerate().filter(|(_, &ka)| ka == k) {
                                match op_u {
                                    Op::Identity => push(row, l.ui(seg * n + r, a_), alpha),
                                    Op::Dense(g) => {
                                        for j in 0..n {
                                            push(row, l.ui(seg * n + j, a_), alpha * g.get(r, j));
                                        }
                                    }
                                    Op::Zero => {}
                                }
                            }
                        }
                        for (col, sm) in &group.s {
                            let v = val(&|| {
                                let z = data.unwrap().0;
                                let mut t = sm.get(r, k);
                                for (seg, _, op_u) in group.cols.iter().filter(|c| self.s_col(c.0) == Some(*col)) {
                                    if let Some((op_u, f)) = op_u {
                                        t += 0.5 * self.sign * f * op_u.apply(&self.u_seg(z, *seg), group.n_rows).get(r, k);
                                    }
                                }
                                t
                            });
                            push(row, *col, v);
                        }
                        for pr in 0..np {
                            push(row, l.p() + pr, group.p[pr].get(r, k));
                        }
                    }
                }
            }
        }
        // Junctions: continuity of q (and V).
        let (nz0, nzf) = (nonzeros(&self.l0), nonzeros(&self.lf));
        for j in 0..nseg - 1 {
            let base = l.junctions() + j * 2 * d;
            for k in 0..d {
                for &i in &nzf {
                    push(base + k, l.qi(j * n + i, k), self.lf[i]);
                }
                for &i in &nz0 {
                    push(base + k, l.qi((j + 1) * n + i, k), -self.l0[i]);
                }
                if l.has_velocity {
                    for &i in &nzf {
                        push(base + d + k, l.vi(j * n + i, k), self.lf[i]);
                    }
                    for &i in &nz0 {
                        push(base + d + k, l.vi((j + 1) * n + i, k), -self.l0[i]);
                    }
                } else if self.condensed() {
                    self.emit_condensed_junction_jacobian(data.map(|(z, _)| z), j, k, &mut push);
                }
            }
        }
        let b = l.boundary();
        let (nz0d, nzfd) = (nonzeros(&self.l0d), nonzeros(&self.lfd));
        let (first, last) = (0, (nseg - 1) * n);
        for k in 0..d {
            for (r, lrow, nz, base) in [(b + k, &self.l0, &nz0, first), (b + 2 * d + k, &self.lf, &nzf, last)] {
                for &j in nz {
                    push(r, l.qi(base + j, k), lrow[j]);
                }
            }
            for (r, lrow, lrowd, nz, nzd, target, base, f) in [
                (b + d + k, &self.l0, &self.l0d, &nz0, &nz0d, self.spec.v0[k], first, self.frac[0]),
                (b + 3 * d + k, &self.lf, &self.lfd, &nzf, &nzfd, self.spec.vf[k], last, self.frac[nseg - 1]),
            ] {
                if l.has_velocity {
                    for &j in nz {
                        push(r, l.vi(base + j, k), lrow[j]);
                    }
                } else {
                    for &j in nzd {
                        push(r, l.qi(base + j, k), lrowd[j]);
                    }
                    if let Some(col) = self.s_col(base / n) {
                        push(r, col, -0.5 * f * target);
                    }
                }
            }
        }
        for (e, (coef, _)) in self.spec.equalities.iter().enumerate() {
            for r in 0..np {
                push(l.equalities() + e, l.p() + r, coef[r]);
            }
        }
        if self.moving() {
            // Durations: sum_k f_k S_{phase(k)} - tf.
            if l.free_tf {
                push(l.durations(), l.tf(), -1.0);
            }
            for ph in 0..l.n_phases {
                let f: f64 = (0..nseg).filter(|&k| self.phase[k] == ph).map(|k| self.frac[k]).sum();
                push(l.durations(), l.scale() + ph, f);
            }
        }
        self.emit_block_jacobian(data.map(|(_, loc)| loc), &mut push);
    }

}
