//! The per-`z` cache: point values and local derivatives, computed once and shared by the constraint, Jacobian and Hessian calls.

use super::*;

/// Local data of one evaluation at `z`, shared by the constraint, Jacobian and Hessian calls.
#[derive(Debug)]
pub(super) struct Local {
    pub(super) z: Vec<f64>,
    /// Per point set: local variables `x` (n_pts x n_x) and values `F` (n_pts x 2d).
    pub(super) sets: Vec<(Vec<f64>, Vec<f64>)>,
    /// Per point set `dF/dx` (n_pts x 2d x n_x), computed on the first Jacobian call at `z`
    /// (Ipopt evaluates the constraints several times per Jacobian).
    pub(super) jac: OnceLock<Result<Vec<Vec<f64>>>>,
    /// ODE: per node `x`, `a`, the factor of `M` and `da/dx` on first use.
    pub(super) ode: Option<OdeData>,
    /// Path rows: per constraint and node the value, gradient and Hessian over `(q_g, p)`, on the
    /// first Jacobian or Hessian call at `z` (the constraints need the values only).
    pub(super) path: OnceLock<Result<Vec<Vec<super::blocks::RowTerm>>>>,
}

/// The `ode` nodes' local data at one `z` (node-major).
#[derive(Debug)]
pub(super) struct OdeData {
    /// `x = (q, v, u_act, p)` per node (`N n_x`).
    pub(super) xs: Vec<f64>,
    /// The forward dynamics `a` (`N d`).
    pub(super) a: Vec<f64>,
    /// Lower Cholesky factors of the mass matrices (`N d^2`).
    pub(super) chol: Vec<f64>,
    /// `D_tau^2 Q` per node (`N d`; the condensed `ode` only, else empty).
    pub(super) ddq: Vec<f64>,
    /// `da/dx` (`N d n_x`), computed on the first Jacobian or Hessian call at `z`.
    pub(super) jac: OnceLock<Result<Vec<f64>>>,
}


impl Nlp {
    /// `dF/dx` of every point set at `loc.z` (computed once per point).
    pub(super) fn local_jac<'a>(&self, loc: &'a Local) -> Result<&'a Vec<Vec<f64>>> {
        let r = loc.jac.get_or_init(|| {
            let z = &loc.z;
            let p = self.p(z);
            let col = self.colloc();
            let (d, nx) = (self.d(), col.n_x());
            let pts: Vec<(Mat, Mat)> = self.sets.iter().map(|set| self.set_points(z, set)).collect();
            let offs = self.point_offsets();
            let total = offs[self.sets.len()];
            // The points of all sets in consecutive ranges over threads; a range covers parts
            // of one or more sets, each done by one batched call (points are independent).
            let parts = chunked(total, 32, |lo, hi| {
                let mut out = vec![0.0; (hi - lo) * 2 * d * nx];
                let mut gp = lo;
                while gp < hi {
                    let si = offs.partition_point(|&o| o <= gp) - 1;
                    let (set, (qp, xp)) = (&self.sets[si], &pts[si]);
                    let (a, b) = (gp - offs[si], (hi - offs[si]).min(set.n_pts));
                    let o = (gp - lo) * 2 * d * nx;
                    col.jacobian_batch(&self.spec.design, &qp.data[a * d..b * d], &xp.data[a * d..b * d], self.seg_s(z, set.seg), set.f, p, &mut out[o..o + (b - a) * 2 * d * nx])?;
                    gp += b - a;
                }
                Ok(out)
            })?;
            let all = parts.concat();
            Ok((0..self.sets.len()).map(|si| all[offs[si] * 2 * d * nx..offs[si + 1] * 2 * d * nx].to_vec()).collect())
        });
        r.as_ref().map_err(|e| e.clone())
    }

    /// `da/dx` of every `ode` node at `loc.z` (computed once per point, nodes on threads).
    pub(super) fn ode_jac<'a>(&self, loc: &'a Local) -> Result<&'a Vec<f64>> {
        let od = loc.ode.as_ref().expect("ode data");
        let r = od.jac.get_or_init(|| {
            let node = self.ode_node();
            let (d, nx) = (self.d(), node.n_x());
            let parts = chunked(self.layout.n_nodes, 32, |lo, hi| {
                let mut jac = vec![0.0; (hi - lo) * d * nx];
                node.jacobians_batch(&od.xs[lo * nx..hi * nx], &od.a[lo * d..hi * d], &od.chol[lo * d * d..hi * d * d], &mut jac)?;
                Ok(jac)
            })?;
            Ok(parts.concat())
        });
        r.as_ref().map_err(|e| e.clone())
    }

    /// The local data at `z`, from the cache when `z` is the last point evaluated.
    pub(super) fn local(&self, z: &[f64]) -> Result<Arc<Local>> {
        if let Some(c) = self.cache.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            if c.z == z {
                return Ok(c.clone());
            }
        }
        self.check_z(z)?;
        let d = self.d();
        let s = self.s(z);
        if !(s > 0.0) {
            return invalid!("tf = {s} must be positive");
        }
        self.check_scales(z)?;
        let p = self.p(z);
        let col = self.colloc();
        let nx = col.n_x();
        let mut sets = Vec::with_capacity(self.sets.len());
        for set in &self.sets {
            let s = self.seg_s(z, set.seg);
            let (qp, xp) = self.set_points(z, set);
            let mut xs = vec![0.0; set.n_pts * nx];
            for m in 0..set.n_pts {
                let x = &mut xs[m * nx..(m + 1) * nx];
                x[..d].copy_from_slice(qp.row(m));
                x[d..2 * d].copy_from_slice(xp.row(m));
                if col.free_tf {
                    x[2 * d] = s;
                }
                x[nx - p.len()..].copy_from_slice(p);
            }
            let mut f = vec![0.0; set.n_pts * 2 * d];
            col.values(&self.spec.design, &qp.data, &xp.data, s, set.f, p, &mut f)?;
            sets.push((xs, f));
        }
        let ode = if self.spec.method.is_ode() {
            let node = self.ode_node();
            let nx = node.n_x();
            let nn = self.layout.n_nodes;
            let mut xs = vec![0.0; nn * nx];
            // The condensed ode's velocities V = D_tau Q / h and D_tau^2 Q, per segment.
            let (vel, ddq) = if self.condensed() {
                let mut ddq = Vec::with_capacity(nn * d);
                for seg in 0..self.layout.n_segments {
                    ddq.extend(self.dtau2.matmul(&self.seg_mat(z, 0, seg)).data);
                }
                (self.q_derivative(z)?, ddq)
            } else {
                (vec![], vec![])
            };
            for g in 0..nn {
                let x = &mut xs[g * nx..(g + 1) * nx];
                for k in 0..d {
                    x[k] = z[self.layout.qi(g, k)];
                    x[d + k] = if self.condensed() { vel[g * d + k] } else { z[self.layout.vi(g, k)] };
                }
                for a_ in 0..self.act.len() {
                    x[2 * d + a_] = z[self.layout.ui(g, a_)];
                }
                x[2 * d + self.act.len()..].copy_from_slice(p);
            }
            let parts = chunked(nn, 128, |lo, hi| {
                let (mut a, mut chol) = (vec![0.0; (hi - lo) * d], vec![0.0; (hi - lo) * d * d]);
                node.values_batch(&xs[lo * nx..hi * nx], &mut a, &mut chol).map_err(|e| match e {
                    Error::Singular(m) => Error::Singular(format!("{m} (a node in {lo}..{hi})")),
                    other => other,
                })?;
                Ok((a, chol))
            })?;
            let (a, chol): (Vec<Vec<f64>>, Vec<Vec<f64>>) = parts.into_iter().unzip();
            Some(OdeData { xs, a: a.concat(), chol: chol.concat(), ddq, jac: OnceLock::new() })
        } else {
            None
        };
        let local = Arc::new(Local { z: z.to_vec(), sets, jac: OnceLock::new(), ode, path: OnceLock::new() });
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(local.clone());
        Ok(local)
    }

}
