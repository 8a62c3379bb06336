//! Ipopt driven from Rust through its C interface (`IpStdCInterface.h`, Ipopt 3.14): the NLP's
//! callbacks go straight to the [`Transcription`] with the GIL released and write into Ipopt's
//! own arrays, so no value crosses into Python. cyipopt's callbacks copy every Jacobian and
//! Hessian value through a Python-level index (~90 ns each: 45 ms per iteration at 1392 nodes
//! of the condensed `ode`, docs/performance.md); this removes that copy and the crossings.
//!
//! The library is the one cyipopt's wheel ships (its path found by `pmoc_rs._ipopt`), opened
//! with `dlopen` at the first solve; Python keeps cyipopt as the fallback when it is not found.
//! Once per iteration the intermediate callback takes the GIL and calls the Python callable
//! (progress, history, SIGINT: a `False` stops Ipopt with `User_Requested_Stop`). An error of
//! the NLP (e.g. a singular mass matrix) stops the solve the same way and is raised after it;
//! a panic in a callback is caught there and becomes an error (never unwinds into C).

use super::errors::to_py;
use super::transcription::NlpCore;
use crate::error::Error;
use crate::transcription::Transcription;
use numpy::{IntoPyArray, PyReadonlyArray1};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyInt, PyString};
use std::ffi::{c_char, c_int, c_void, CString};
use std::sync::Mutex;

type Number = f64;
type Index = c_int;
type EvalF = extern "C" fn(Index, *const Number, bool, *mut Number, *mut c_void) -> bool;
type EvalG = extern "C" fn(Index, *const Number, bool, Index, *mut Number, *mut c_void) -> bool;
type EvalGradF = extern "C" fn(Index, *const Number, bool, *mut Number, *mut c_void) -> bool;
type EvalJacG = extern "C" fn(Index, *const Number, bool, Index, Index, *mut Index, *mut Index, *mut Number, *mut c_void) -> bool;
type EvalH = extern "C" fn(Index, *const Number, bool, Number, Index, *const Number, bool, Index, *mut Index, *mut Index, *mut Number, *mut c_void) -> bool;
type Intermediate = extern "C" fn(Index, Index, Number, Number, Number, Number, Number, Number, Number, Number, Index, *mut c_void) -> bool;

type CreateFn = unsafe extern "C" fn(Index, *const Number, *const Number, Index, *const Number, *const Number, Index, Index, Index, EvalF, EvalG, EvalGradF, EvalJacG, EvalH) -> *mut c_void;
type FreeFn = unsafe extern "C" fn(*mut c_void);
type StrOptFn = unsafe extern "C" fn(*mut c_void, *const c_char, *const c_char) -> bool;
type NumOptFn = unsafe extern "C" fn(*mut c_void, *const c_char, Number) -> bool;
type IntOptFn = unsafe extern "C" fn(*mut c_void, *const c_char, Index) -> bool;
type SetIntermediateFn = unsafe extern "C" fn(*mut c_void, Intermediate) -> bool;
type SolveFn = unsafe extern "C" fn(*mut c_void, *mut Number, *mut Number, *mut Number, *mut Number, *mut Number, *mut Number, *mut c_void) -> c_int;

/// The entry points of the C interface.
struct Api {
    create: CreateFn,
    free: FreeFn,
    str_opt: StrOptFn,
    num_opt: NumOptFn,
    int_opt: IntOptFn,
    intermediate: SetIntermediateFn,
    solve: SolveFn,
}

fn load(path: &str) -> Result<Api, String> {
    let c = CString::new(path).map_err(|_| format!("bad library path {path:?}"))?;
    // SAFETY: dlopen/dlsym with valid C strings; the handle is never closed (Ipopt stays loaded
    // for the life of the process, as cyipopt keeps it).
    unsafe {
        let h = libc::dlopen(c.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL);
        if h.is_null() {
            let e = libc::dlerror();
            let msg = if e.is_null() { "unknown error".to_string() } else { std::ffi::CStr::from_ptr(e).to_string_lossy().into_owned() };
            return Err(format!("cannot load Ipopt from {path}: {msg}"));
        }
        let sym = |name: &str| -> Result<*mut c_void, String> {
            let n = CString::new(name).expect("symbol name");
            let p = libc::dlsym(h, n.as_ptr());
            if p.is_null() {
                Err(format!("{path} has no symbol {name} (not an Ipopt 3.14 C interface)"))
            } else {
                Ok(p)
            }
        };
        Ok(Api {
            create: std::mem::transmute::<*mut c_void, CreateFn>(sym("CreateIpoptProblem")?),
            free: std::mem::transmute::<*mut c_void, FreeFn>(sym("FreeIpoptProblem")?),
            str_opt: std::mem::transmute::<*mut c_void, StrOptFn>(sym("AddIpoptStrOption")?),
            num_opt: std::mem::transmute::<*mut c_void, NumOptFn>(sym("AddIpoptNumOption")?),
            int_opt: std::mem::transmute::<*mut c_void, IntOptFn>(sym("AddIpoptIntOption")?),
            intermediate: std::mem::transmute::<*mut c_void, SetIntermediateFn>(sym("SetIntermediateCallback")?),
            solve: std::mem::transmute::<*mut c_void, SolveFn>(sym("IpoptSolve")?),
        })
    }
}

/// What the callbacks see (`user_data`).
struct Ctx<'a> {
    nlp: &'a dyn Transcription,
    /// The first error of an evaluation (the solve is stopped at the next iteration and this is raised).
    error: Mutex<Option<PyErr>>,
    callback: Option<Py<PyAny>>,
    /// Seconds spent in the NLP's evaluations.
    seconds: Mutex<f64>,
}

fn ctx<'a>(p: *mut c_void) -> &'a Ctx<'a> {
    // SAFETY: `p` is the `&Ctx` passed to IpoptSolve, alive for the whole solve.
    unsafe { &*(p as *const Ctx<'a>) }
}

/// Runs one evaluation: timed, a panic caught, an error stored (returns false to Ipopt).
fn guarded(c: &Ctx<'_>, f: impl FnOnce() -> crate::Result<()>) -> bool {
    let t0 = std::time::Instant::now();
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    *c.seconds.lock().unwrap_or_else(|e| e.into_inner()) += t0.elapsed().as_secs_f64();
    let err = match r {
        Ok(Ok(())) => return true,
        Ok(Err(e)) => e,
        Err(_) => Error::InvalidArgument("internal error (a bug in pmoc_rs): a panic in an NLP evaluation".into()),
    };
    let mut slot = c.error.lock().unwrap_or_else(|e| e.into_inner());
    if slot.is_none() {
        *slot = Some(to_py(err));
    }
    false
}

fn xs<'a>(n: Index, x: *const Number) -> &'a [f64] {
    // SAFETY: Ipopt passes arrays of the sizes it was given.
    unsafe { std::slice::from_raw_parts(x, n as usize) }
}
fn out<'a>(n: usize, p: *mut Number) -> &'a mut [f64] {
    // SAFETY: as above.
    unsafe { std::slice::from_raw_parts_mut(p, n) }
}

extern "C" fn eval_f(n: Index, x: *const Number, _new: bool, obj: *mut Number, ud: *mut c_void) -> bool {
    let c = ctx(ud);
    guarded(c, || {
        let v = c.nlp.objective(xs(n, x))?;
        // SAFETY: obj points to one Number.
        unsafe { *obj = v };
        Ok(())
    })
}

extern "C" fn eval_grad_f(n: Index, x: *const Number, _new: bool, g: *mut Number, ud: *mut c_void) -> bool {
    let c = ctx(ud);
    guarded(c, || {
        out(n as usize, g).copy_from_slice(&c.nlp.gradient(xs(n, x))?);
        Ok(())
    })
}

extern "C" fn eval_g(n: Index, x: *const Number, _new: bool, m: Index, g: *mut Number, ud: *mut c_void) -> bool {
    let c = ctx(ud);
    guarded(c, || {
        out(m as usize, g).copy_from_slice(&c.nlp.constraints(xs(n, x))?);
        Ok(())
    })
}

fn structure(rows: &[usize], cols: &[usize], nele: Index, ir: *mut Index, jc: *mut Index) -> crate::Result<()> {
    if rows.len() != nele as usize {
        return Err(Error::InvalidArgument(format!("structure has {} entries, Ipopt expects {nele}", rows.len())));
    }
    // SAFETY: Ipopt passes index arrays of nele entries.
    let (r, c) = unsafe { (std::slice::from_raw_parts_mut(ir, rows.len()), std::slice::from_raw_parts_mut(jc, rows.len())) };
    for (k, (&a, &b)) in rows.iter().zip(cols).enumerate() {
        r[k] = a as Index;
        c[k] = b as Index;
    }
    Ok(())
}

extern "C" fn eval_jac_g(n: Index, x: *const Number, _new: bool, _m: Index, nele: Index, ir: *mut Index, jc: *mut Index, vals: *mut Number, ud: *mut c_void) -> bool {
    let c = ctx(ud);
    guarded(c, || {
        if vals.is_null() {
            let (r, cc) = c.nlp.jacobian_structure();
            return structure(r, cc, nele, ir, jc);
        }
        out(nele as usize, vals).copy_from_slice(&c.nlp.jacobian(xs(n, x))?);
        Ok(())
    })
}

extern "C" fn eval_h(n: Index, x: *const Number, _new: bool, sigma: Number, m: Index, lambda: *const Number, _newl: bool, nele: Index, ir: *mut Index, jc: *mut Index, vals: *mut Number, ud: *mut c_void) -> bool {
    let c = ctx(ud);
    guarded(c, || {
        if vals.is_null() {
            // Ipopt wants the lower triangle as (row, col), row >= col: ours.
            let (r, cc) = c.nlp.hessian_structure();
            return structure(r, cc, nele, ir, jc);
        }
        out(nele as usize, vals).copy_from_slice(&c.nlp.hessian(xs(n, x), sigma, xs(m, lambda))?);
        Ok(())
    })
}

extern "C" fn intermediate(alg_mod: Index, iter: Index, obj: Number, inf_pr: Number, inf_du: Number, mu: Number, d_norm: Number, reg: Number, alpha_du: Number, alpha_pr: Number, ls: Index, ud: *mut c_void) -> bool {
    let c = ctx(ud);
    if c.error.lock().unwrap_or_else(|e| e.into_inner()).is_some() {
        return false;
    }
    let Some(cb) = &c.callback else { return true };
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Python::attach(|py| -> PyResult<bool> {
            let v = cb.call1(py, (alg_mod, iter, obj, inf_pr, inf_du, mu, d_norm, reg, alpha_du, alpha_pr, ls))?;
            v.extract::<bool>(py)
        })
    }));
    match r {
        Ok(Ok(go)) => go,
        Ok(Err(e)) => {
            *c.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
            false
        }
        Err(_) => false,
    }
}

/// Solves the NLP of `core` with the Ipopt at `library`: `min f(z)` s.t. `cl <= c(z) <= cu`,
/// `lb <= z <= ub`, from `x0`, with `options` (`(name, str | int | float)` pairs, in order) and
/// `intermediate` called once per iteration with Ipopt's 11 arguments (return False to stop).
/// Returns a dict: `status` (Ipopt's code), `x`, `g`, `obj_val`, `mult_g`, `mult_x_L`,
/// `mult_x_U`, `callbacks_s`. A rejected option is a ValueError naming it.
#[pyfunction]
#[pyo3(signature = (core, library, x0, lb, ub, cl, cu, options, intermediate=None))]
#[allow(clippy::too_many_arguments)]
fn ipopt_solve<'py>(
    py: Python<'py>,
    core: &NlpCore,
    library: &str,
    x0: PyReadonlyArray1<'py, f64>,
    lb: PyReadonlyArray1<'py, f64>,
    ub: PyReadonlyArray1<'py, f64>,
    cl: PyReadonlyArray1<'py, f64>,
    cu: PyReadonlyArray1<'py, f64>,
    options: Vec<(String, Bound<'py, PyAny>)>,
    intermediate: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let nlp = core.transcription();
    let n = nlp.decision_layout().n_vars;
    let m = nlp.decision_layout().n_cons;
    let (x0, lb, ub, cl, cu) = (x0.as_slice()?.to_vec(), lb.as_slice()?, ub.as_slice()?, cl.as_slice()?, cu.as_slice()?);
    for (name, a, len) in [("x0", x0.len(), n), ("lb", lb.len(), n), ("ub", ub.len(), n), ("cl", cl.len(), m), ("cu", cu.len(), m)] {
        if a != len {
            return Err(PyValueError::new_err(format!("{name} has {a} entries, expected {len}")));
        }
    }
    let api = load(library).map_err(PyRuntimeError::new_err)?;
    let (jr, _) = nlp.jacobian_structure();
    let (hr, _) = nlp.hessian_structure();
    // SAFETY: the arrays outlive the call (Ipopt copies the bounds); the callbacks are ours.
    let prob = unsafe { (api.create)(n as Index, lb.as_ptr(), ub.as_ptr(), m as Index, cl.as_ptr(), cu.as_ptr(), jr.len() as Index, hr.len() as Index, 0, eval_f, eval_g, eval_grad_f, eval_jac_g, eval_h) };
    if prob.is_null() {
        return Err(PyRuntimeError::new_err("Ipopt could not create the problem (CreateIpoptProblem returned NULL)"));
    }
    struct Guard<'a>(&'a Api, *mut c_void);
    impl Drop for Guard<'_> {
        fn drop(&mut self) {
            // SAFETY: created above, freed once.
            unsafe { (self.0.free)(self.1) }
        }
    }
    let guard = Guard(&api, prob);
    for (name, value) in &options {
        let key = CString::new(name.as_str()).map_err(|_| PyValueError::new_err(format!("bad option name {name:?}")))?;
        // SAFETY: valid problem and C strings.
        let ok = if value.is_instance_of::<PyString>() {
            let s: String = value.extract()?;
            let v = CString::new(s.clone()).map_err(|_| PyValueError::new_err(format!("bad value of option {name}: {s:?}")))?;
            unsafe { (api.str_opt)(prob, key.as_ptr(), v.as_ptr()) }
        } else if value.is_instance_of::<PyInt>() && !value.is_instance_of::<pyo3::types::PyBool>() {
            let v: i64 = value.extract()?;
            let v = Index::try_from(v).map_err(|_| PyValueError::new_err(format!("option {name}={v} is out of range")))?;
            unsafe { (api.int_opt)(prob, key.as_ptr(), v) }
        } else if value.is_instance_of::<PyFloat>() {
            unsafe { (api.num_opt)(prob, key.as_ptr(), value.extract::<f64>()?) }
        } else {
            return Err(PyValueError::new_err(format!("option {name} has an unsupported type {}", value.get_type().name()?)));
        };
        if !ok {
            return Err(PyValueError::new_err(format!("Ipopt rejected the option {name}={value} (unknown name or invalid value)")));
        }
    }
    // SAFETY: valid problem.
    unsafe { (api.intermediate)(prob, self::intermediate) };
    let ctx = Ctx { nlp, error: Mutex::new(None), callback: intermediate, seconds: Mutex::new(0.0) };
    let mut x = x0;
    let (mut g, mut mult_g, mut zl, mut zu) = (vec![0.0; m], vec![0.0; m], vec![0.0; n], vec![0.0; n]);
    let mut obj = f64::NAN;
    let status = {
        let (xp, gp, mgp, zlp, zup, op) = (x.as_mut_ptr() as usize, g.as_mut_ptr() as usize, mult_g.as_mut_ptr() as usize, zl.as_mut_ptr() as usize, zu.as_mut_ptr() as usize, &mut obj as *mut f64 as usize);
        let (solve, pp, cp) = (api.solve, prob as usize, &ctx as *const Ctx<'_> as usize);
        // SAFETY: the buffers have Ipopt's sizes and live through the call; the GIL is
        // released (the intermediate callback takes it again).
        py.detach(move || unsafe { solve(pp as *mut c_void, xp as *mut f64, gp as *mut f64, op as *mut f64, mgp as *mut f64, zlp as *mut f64, zup as *mut f64, cp as *mut c_void) })
    };
    drop(guard);
    if let Some(e) = ctx.error.lock().unwrap_or_else(|e| e.into_inner()).take() {
        return Err(e);
    }
    let d = PyDict::new(py);
    d.set_item("status", status)?;
    d.set_item("x", x.into_pyarray(py))?;
    d.set_item("g", g.into_pyarray(py))?;
    d.set_item("obj_val", obj)?;
    d.set_item("mult_g", mult_g.into_pyarray(py))?;
    d.set_item("mult_x_L", zl.into_pyarray(py))?;
    d.set_item("mult_x_U", zu.into_pyarray(py))?;
    d.set_item("callbacks_s", *ctx.seconds.lock().unwrap_or_else(|e| e.into_inner()))?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(ipopt_solve, m)?)?;
    Ok(())
}
