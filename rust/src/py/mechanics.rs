//! Bindings of `crate::mechanics`: the frozen class `ChainCore`, wrapped by the Python class
//! `pmoc_rs.Chain` (python/pmoc_rs/chain.py), which owns shapes and conversions. Arrays cross
//! as flat contiguous float64 (node-major); every call goes through `detach`.

use super::errors::detach;
use crate::mechanics::{self, Chain, Design, Joint};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A planar serial chain (Rust core of `pmoc_rs.Chain`; see its docstring).
#[pyclass(frozen, name = "ChainCore", module = "pmoc_rs._core")]
pub struct ChainCore {
    pub(crate) inner: Chain,
}

type Arr<'py> = Bound<'py, PyArray1<f64>>;

impl ChainCore {
    fn design(&self, links: Vec<usize>, p: Option<Vec<f64>>) -> crate::Result<(Design, Vec<f64>)> {
        let design = Design::new(&self.inner, links)?;
        let p = match p {
            Some(p) => p,
            None => design.values(&self.inner),
        };
        Ok((design, p))
    }
}

#[pymethods]
impl ChainCore {
    /// General chain: fixed masses, centre-of-mass offsets and inertias.
    #[staticmethod]
    #[pyo3(signature = (lengths, masses, com, inertia, joint_types, actuated, gravity))]
    fn general(
        py: Python<'_>,
        lengths: Vec<f64>,
        masses: Vec<f64>,
        com: Vec<f64>,
        inertia: Vec<f64>,
        joint_types: String,
        actuated: Vec<bool>,
        gravity: f64,
    ) -> PyResult<ChainCore> {
        let inner = detach(py, || {
            let joints = Joint::parse(&joint_types)?;
            Chain::new(lengths, masses, com, inertia, joints, actuated, gravity)
        })?;
        Ok(ChainCore { inner })
    }

    /// Uniform slender rods (masses, com, inertias follow the lengths).
    #[staticmethod]
    #[pyo3(signature = (lengths, actuated, density, gravity))]
    fn uniform_rods(py: Python<'_>, lengths: Vec<f64>, actuated: Vec<bool>, density: f64, gravity: f64) -> PyResult<ChainCore> {
        let inner = detach(py, || Chain::uniform_rods(lengths, actuated, density, gravity))?;
        Ok(ChainCore { inner })
    }

    fn with_lengths(&self, py: Python<'_>, lengths: Vec<f64>) -> PyResult<ChainCore> {
        let inner = detach(py, || self.inner.with_lengths(&lengths))?;
        Ok(ChainCore { inner })
    }

    /// The same chain with viscous joint damping `b` (finite, `>= 0`, one per joint).
    fn with_damping(&self, py: Python<'_>, damping: Vec<f64>) -> PyResult<ChainCore> {
        let inner = detach(py, || self.inner.with_damping(&damping))?;
        Ok(ChainCore { inner })
    }

    #[getter]
    fn damping(&self) -> Vec<f64> {
        self.inner.damping().to_vec()
    }

    #[getter]
    fn n_links(&self) -> usize {
        self.inner.n_links()
    }
    #[getter]
    fn lengths(&self) -> Vec<f64> {
        self.inner.lengths().to_vec()
    }
    #[getter]
    fn masses(&self) -> Vec<f64> {
        self.inner.masses()
    }
    #[getter]
    fn com(&self) -> Vec<f64> {
        self.inner.com()
    }
    #[getter]
    fn inertia(&self) -> Vec<f64> {
        self.inner.inertia()
    }
    #[getter]
    fn joint_types(&self) -> String {
        self.inner.joints().iter().map(|j| j.letter()).collect()
    }
    #[getter]
    fn actuated(&self) -> Vec<bool> {
        self.inner.actuated().to_vec()
    }
    #[getter]
    fn gravity(&self) -> f64 {
        self.inner.gravity()
    }
    #[getter]
    fn rod_density(&self) -> Option<f64> {
        self.inner.rod_density()
    }

    fn lagrangian<'py>(&self, py: Python<'py>, q: PyReadonlyArray1<'py, f64>, v: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        let (q, v) = (q.as_slice()?, v.as_slice()?);
        let d = self.inner.n_links();
        let out = detach(py, || {
            let mut out = vec![0.0; q.len() / d];
            mechanics::lagrangian(&self.inner, q, v, &mut out)?;
            Ok(out)
        })?;
        Ok(out.into_pyarray(py))
    }

    fn energy<'py>(&self, py: Python<'py>, q: PyReadonlyArray1<'py, f64>, v: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        let (q, v) = (q.as_slice()?, v.as_slice()?);
        let d = self.inner.n_links();
        let out = detach(py, || {
            let mut out = vec![0.0; q.len() / d];
            mechanics::energy(&self.inner, q, v, &mut out)?;
            Ok(out)
        })?;
        Ok(out.into_pyarray(py))
    }

    fn momentum<'py>(&self, py: Python<'py>, q: PyReadonlyArray1<'py, f64>, v: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        let (q, v) = (q.as_slice()?, v.as_slice()?);
        let out = detach(py, || {
            let mut out = vec![0.0; q.len()];
            mechanics::momentum(&self.inner, q, v, &mut out)?;
            Ok(out)
        })?;
        Ok(out.into_pyarray(py))
    }

    /// The base pivot (moved by a prismatic base), every joint and the tip of `N` states `q`
    /// (`N d`, node-major): `(N (d + 1) 2,)` flat, point `k` the start of link `k`.
    fn joint_positions<'py>(&self, py: Python<'py>, q: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        let q = q.as_slice()?;
        let d = self.inner.n_links();
        let out = detach(py, || {
            if q.len() % d != 0 {
                return crate::invalid!("q has {} entries, not a multiple of n_links = {d}", q.len());
            }
            crate::error::check_finite("q", q)?;
            let mut out = Vec::with_capacity(q.len() / d * (d + 1) * 2);
            for state in q.chunks(d) {
                for (x, y) in self.inner.joint_positions(state) {
                    out.extend([x, y]);
                }
            }
            Ok(out)
        })?;
        Ok(out.into_pyarray(py))
    }

    fn mass_matrix<'py>(&self, py: Python<'py>, q: PyReadonlyArray1<'py, f64>) -> PyResult<Arr<'py>> {
        let q = q.as_slice()?;
        let d = self.inner.n_links();
        let out = detach(py, || {
            let mut out = vec![0.0; q.len() * d];
            mechanics::mass_matrix(&self.inner, q, &mut out)?;
            Ok(out)
        })?;
        Ok(out.into_pyarray(py))
    }

    fn forward_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        v: PyReadonlyArray1<'py, f64>,
        u: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Arr<'py>> {
        let (q, v, u) = (q.as_slice()?, v.as_slice()?, u.as_slice()?);
        let out = detach(py, || {
            let mut out = vec![0.0; q.len()];
            mechanics::forward_dynamics(&self.inner, q, v, u, &mut out)?;
            Ok(out)
        })?;
        Ok(out.into_pyarray(py))
    }

    /// `(L (N,), grad (N n_y,), hess (N n_y^2,))` flat, `y = (q, v, p)`.
    #[pyo3(signature = (q, v, design, p=None))]
    fn second_order<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        v: PyReadonlyArray1<'py, f64>,
        design: Vec<usize>,
        p: Option<Vec<f64>>,
    ) -> PyResult<(Arr<'py>, Arr<'py>, Arr<'py>)> {
        let (q, v) = (q.as_slice()?, v.as_slice()?);
        let d = self.inner.n_links();
        let (l, g, h) = detach(py, || {
            let (design, p) = self.design(design, p)?;
            let n = q.len() / d;
            let ny = 2 * d + design.len();
            let (mut l, mut g, mut h) = (vec![0.0; n], vec![0.0; n * ny], vec![0.0; n * ny * ny]);
            mechanics::second_order(&self.inner, &design, q, v, &p, &mut l, &mut g, &mut h)?;
            Ok((l, g, h))
        })?;
        Ok((l.into_pyarray(py), g.into_pyarray(py), h.into_pyarray(py)))
    }

    /// Link `link`'s end point, `(x (2N,), grad (2N m,), hess (2N m^2,))` flat, over `y = (q, p)`.
    #[pyo3(signature = (q, link, design, p=None))]
    fn tip_second_order<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        link: usize,
        design: Vec<usize>,
        p: Option<Vec<f64>>,
    ) -> PyResult<(Arr<'py>, Arr<'py>, Arr<'py>)> {
        let q = q.as_slice()?;
        let d = self.inner.n_links();
        let (x, g, h) = detach(py, || {
            let (design, p) = self.design(design, p)?;
            let n = q.len() / d;
            let m = d + design.len();
            crate::linalg::check_alloc("the tip Hessians", (2 * n).checked_mul(m * m))?;
            let (mut x, mut g, mut h) = (vec![0.0; 2 * n], vec![0.0; 2 * n * m], vec![0.0; 2 * n * m * m]);
            mechanics::tip_second_order(&self.inner, &design, link, q, &p, &mut x, &mut g, &mut h)?;
            Ok((x, g, h))
        })?;
        Ok((x.into_pyarray(py), g.into_pyarray(py), h.into_pyarray(py)))
    }

    /// Flat `(N n_y^2,)`: Hessians of `y -> grad L(y) . w_i`.
    #[pyo3(signature = (q, v, w, design, p=None))]
    fn third_contracted<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        v: PyReadonlyArray1<'py, f64>,
        w: PyReadonlyArray1<'py, f64>,
        design: Vec<usize>,
        p: Option<Vec<f64>>,
    ) -> PyResult<Arr<'py>> {
        let (q, v, w) = (q.as_slice()?, v.as_slice()?, w.as_slice()?);
        let d = self.inner.n_links();
        let h = detach(py, || {
            let (design, p) = self.design(design, p)?;
            let n = q.len() / d;
            let ny = 2 * d + design.len();
            let mut h = vec![0.0; n * ny * ny];
            mechanics::third_contracted(&self.inner, &design, q, v, &p, w, &mut h)?;
            Ok(h)
        })?;
        Ok(h.into_pyarray(py))
    }

    /// Dict of flat blocks: L, Lq, Lv, Lp, Lqq, Lqv, Lvv, Lqp, Lvp, Lpp.
    #[pyo3(signature = (q, v, design, p=None))]
    fn derivatives<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        v: PyReadonlyArray1<'py, f64>,
        design: Vec<usize>,
        p: Option<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (q, v) = (q.as_slice()?, v.as_slice()?);
        let r = detach(py, || {
            let (design, p) = self.design(design, p)?;
            mechanics::derivatives(&self.inner, &design, q, v, &p)
        })?;
        let dict = PyDict::new(py);
        for (k, a) in [
            ("L", r.l),
            ("Lq", r.lq),
            ("Lv", r.lv),
            ("Lp", r.lp),
            ("Lqq", r.lqq),
            ("Lqv", r.lqv),
            ("Lvv", r.lvv),
            ("Lqp", r.lqp),
            ("Lvp", r.lvp),
            ("Lpp", r.lpp),
        ] {
            dict.set_item(k, a.into_pyarray(py))?;
        }
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        format!("ChainCore(joint_types={:?}, lengths={:?})", self.joint_types(), self.inner.lengths())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ChainCore>()?;
    Ok(())
}
