//! Derivative checks of every transcription against central finite differences, structure
//! checks, and the identity `pmoc(gauss) = -G_tau dae` (docs/theory.md §4).

use super::testutil::{assert_unique, check_derivatives as check_nlp, dense, rel_err, Lcg};
use super::*;
use crate::mechanics::chain::{Chain, Design};
use crate::spectral::{GridKind, MetricKind};

fn acrobot() -> (Chain, Design) {
    (Chain::uniform_rods(vec![1.0, 1.0], vec![false, true], 1.0, 1.0).unwrap(), Design::none())
}

fn three_link_design() -> (Chain, Design) {
    let c = Chain::uniform_rods(vec![1.0, 0.5, 0.5], vec![false, false, true], 1.0, 1.0).unwrap();
    let d = Design::new(&c, vec![1, 2]).unwrap();
    (c, d)
}

fn spec(chain: Chain, design: Design, method: Method, grid: GridKind, n: usize, free_tf: bool) -> Spec {
    let d = chain.n_links();
    let eq = if design.len() == 2 { vec![(vec![1.0, 1.0], 1.0)] } else { vec![] };
    let mut qf = vec![0.0; d];
    qf[0] = std::f64::consts::PI;
    Spec {
        chain,
        design,
        method,
        grid,
        n_nodes: n,
        q0: vec![0.1; d],
        v0: vec![0.2; d],
        qf,
        vf: vec![-0.1; d],
        free_tf,
        tf: 2.5,
        equalities: eq,
        segments: vec![0.0, 1.0],
        effort_weights: vec![],
        time_weight: 0.0,
        phases: vec![],
        path: vec![],
        hull: vec![],
        soft_goal: vec![],
        rate_weights: vec![],
    }
}

fn random_z(nlp: &Nlp, rng: &mut Lcg) -> Vec<f64> {
    let l = nlp.layout();
    let mut z: Vec<f64> = (0..l.n_vars()).map(|_| rng.range(-1.0, 1.0)).collect();
    if l.free_tf {
        z[l.tf()] = rng.range(1.5, 3.0);
    }
    for r in 0..l.n_design {
        z[l.p() + r] = rng.range(0.3, 0.7);
    }
    // Phase scales (moving boundaries only): distinct, positive.
    for ph in 0..l.n_phases {
        z[l.scale() + ph] = rng.range(1.5, 3.0);
    }
    z
}

fn check_derivatives(nlp: &Nlp, seed: u64) -> (f64, f64, f64) {
    let mut rng = Lcg(seed);
    let nc = nlp.layout().n_cons();
    let z = random_z(nlp, &mut rng);
    let lambda: Vec<f64> = (0..nc).map(|_| rng.range(-1.0, 1.0)).collect();
    let sigma = rng.range(0.5, 2.0);
    let name = format!("{:?} free_tf={} grid={:?} phases={:?}", nlp.spec().method, nlp.layout().free_tf, nlp.spec().grid, nlp.spec().phases);
    check_nlp(nlp, &z, &lambda, sigma, &name)
}

const METHODS: [Method; 7] = [
    Method::Pmoc(MetricKind::Gauss),
    Method::Pmoc(MetricKind::Lobatto),
    Method::Pmoc(MetricKind::Quadrature),
    Method::Dae,
    Method::Ode,
    Method::OdeCondensed,
    Method::Galerkin { points: 8 },
];

#[test]
fn derivatives_match_finite_differences_acrobot() {
    for (m, &method) in METHODS.iter().enumerate() {
        for &free in &[true, false] {
            let (c, d) = acrobot();
            let nlp = Nlp::new(spec(c, d, method, GridKind::ChebyshevLobatto, 6, free)).unwrap();
            check_derivatives(&nlp, 11 + m as u64);
        }
    }
}

#[test]
fn derivatives_match_finite_differences_design_and_gauss_grid() {
    for (m, &method) in METHODS.iter().enumerate() {
        let (c, d) = three_link_design();
        let nlp = Nlp::new(spec(c, d, method, GridKind::LegendreGauss, 5, true)).unwrap();
        check_derivatives(&nlp, 101 + m as u64);
    }
}

#[test]
fn derivatives_with_effort_and_time_weights() {
    // A fully actuated 3-link chain with unequal effort weights (one of them 0) and a time
    // weight: the cost's gradient and Hessian terms (also the tf-U cross terms) against FD.
    for (m, &method) in METHODS.iter().enumerate() {
        for &free in &[true, false] {
            let c = Chain::uniform_rods(vec![1.0, 0.5, 0.5], vec![true, true, true], 1.0, 1.0).unwrap();
            let mut sp = spec(c, Design::none(), method, GridKind::ChebyshevLobatto, 5, free);
            sp.effort_weights = vec![7.5, 0.0, 1.3];
            sp.time_weight = 0.45;
            sp.segments = vec![0.0, 0.4, 1.0];
            let nlp = Nlp::new(sp).unwrap();
            check_derivatives(&nlp, 301 + m as u64);
        }
    }
}

#[test]
fn weighted_objective_is_the_weighted_sum() {
    let c = Chain::uniform_rods(vec![1.0, 1.0], vec![true, true], 1.0, 1.0).unwrap();
    let mk = |r: Vec<f64>, tw: f64| {
        let mut sp = spec(c.clone(), Design::none(), Method::Dae, GridKind::ChebyshevLobatto, 7, true);
        sp.effort_weights = r;
        sp.time_weight = tw;
        Nlp::new(sp).unwrap()
    };
    let (a, b, both) = (mk(vec![1.0, 0.0], 0.0), mk(vec![0.0, 1.0], 0.0), mk(vec![2.0, 3.0], 0.7));
    let z = random_z(&both, &mut Lcg(5));
    let tf = z[both.layout().tf()];
    let want = 2.0 * a.objective(&z).unwrap() + 3.0 * b.objective(&z).unwrap() + 0.7 * tf;
    let got = both.objective(&z).unwrap();
    assert!((got - want).abs() <= 1e-13 * want.abs(), "{got} vs {want}");
    for bad in [vec![1.0], vec![-1.0, 1.0], vec![f64::NAN, 1.0]] {
        let mut sp = spec(c.clone(), Design::none(), Method::Dae, GridKind::ChebyshevLobatto, 7, true);
        sp.effort_weights = bad;
        assert!(Nlp::new(sp).is_err());
    }
}

#[test]
fn pmoc_gauss_is_minus_g_times_dae() {
    for &grid in &[GridKind::ChebyshevLobatto, GridKind::LegendreGauss, GridKind::LegendreLobatto] {
        let (c, d) = acrobot();
        let n = 9;
        let pm = Nlp::new(spec(c.clone(), d.clone(), Method::Pmoc(MetricKind::Gauss), grid, n, true)).unwrap();
        let dae = Nlp::new(spec(c, d, Method::Dae, grid, n, true)).unwrap();
        let mut rng = Lcg(7);
        let z = random_z(&pm, &mut rng);
        let (rp, rd) = (pm.constraints(&z).unwrap(), dae.constraints(&z).unwrap());
        let g = pm.grid().metric(MetricKind::Gauss);
        let nd = n * 2;
        let rd_mat = crate::linalg::Mat::from_vec(n, 2, rd[..nd].to_vec());
        let grd = g.matmul(&rd_mat).scale(-1.0);
        let e = rel_err(&rp[..nd], &grd.data);
        assert!(e < 1e-12, "{grid:?}: pmoc(gauss) vs -G dae: {e:e}");
        // And not for the quadrature metric (a different discretization), except on the
        // Legendre–Gauss grid, where diag(w_grid) *is* the Gauss metric.
        if grid == GridKind::LegendreGauss {
            continue;
        }
        let pq = Nlp::new(spec(acrobot().0, Design::none(), Method::Pmoc(MetricKind::Quadrature), grid, n, true)).unwrap();
        let rq = pq.constraints(&z).unwrap();
        assert!(rel_err(&rq[..nd], &grd.data) > 1e-6, "{grid:?}: quadrature should differ");
    }
}

#[test]
fn bad_specs_are_errors() {
    let (c, d) = acrobot();
    let mut s = spec(c, d, Method::Dae, GridKind::ChebyshevLobatto, 3, true);
    assert!(matches!(Nlp::new(s.clone()), Err(crate::Error::InvalidArgument(m)) if m.contains("n = 3")));
    s.n_nodes = 6;
    s.q0 = vec![0.0];
    assert!(matches!(Nlp::new(s.clone()), Err(crate::Error::InvalidArgument(m)) if m.contains("q0")));
    s.q0 = vec![0.0, f64::NAN];
    assert!(Nlp::new(s).is_err());
    let (c, d) = acrobot();
    let nlp = Nlp::new(spec(c, d, Method::Dae, GridKind::ChebyshevLobatto, 6, true)).unwrap();
    assert!(nlp.constraints(&[0.0; 3]).is_err());
    let mut z = vec![0.0; nlp.layout().n_vars()];
    z[nlp.layout().tf()] = -1.0;
    assert!(nlp.constraints(&z).is_err());
}

#[test]
fn derivatives_match_finite_differences_with_segments() {
    for (m, &method) in METHODS.iter().enumerate() {
        for (chain, design, grid) in [
            (acrobot().0, acrobot().1, GridKind::ChebyshevLobatto),
            (three_link_design().0, three_link_design().1, GridKind::LegendreGauss),
        ] {
            let mut s = spec(chain, design, method, grid, 5, true);
            s.segments = vec![0.0, 0.3, 0.55, 1.0];
            let nlp = Nlp::new(s).unwrap();
            assert_eq!(nlp.layout().n_segments, 3);
            check_derivatives(&nlp, 201 + m as u64);
        }
    }
}

#[test]
fn one_segment_split_in_two_keeps_the_physics() {
    // A single polynomial that is feasible for 1 segment stays feasible in the 2-segment NLP
    // when sampled on both halves: continuity and momentum rows vanish for a smooth q.
    let (c, d) = acrobot();
    let n = 7;
    let mut s2 = spec(c, d, Method::Dae, GridKind::ChebyshevLobatto, n, false);
    s2.segments = vec![0.0, 0.4, 1.0];
    let nlp = Nlp::new(s2).unwrap();
    let fr = nlp.node_fractions();
    let tf = 2.5;
    let mut z = vec![0.0; nlp.layout().n_vars()];
    for (g, f) in fr.iter().enumerate() {
        let t = f * tf;
        z[nlp.layout().qi(g, 0)] = 0.3 * t * t - 0.1 * t;
        z[nlp.layout().qi(g, 1)] = (0.7 * t).sin();
    }
    let c = nlp.constraints(&z).unwrap();
    let j = nlp.layout().junctions();
    for k in 0..2 {
        assert!(c[j + k].abs() < 1e-14, "q continuity {k}: {}", c[j + k]);
    }
    // q_1 is a polynomial of degree 2 (exact on both segments); q_2 = sin is not, but its
    // velocity mismatch at the junction is tiny at n = 7 on these short segments.
    for k in 0..2 {
        assert!(c[j + 2 + k].abs() < 1e-3, "momentum matching {k}: {}", c[j + 2 + k]);
    }
    let v = nlp.velocities(&z).unwrap();
    let g = n + 2; // a node of the second segment
    let t = fr[g] * tf;
    assert!((v[g * 2] - (0.6 * t - 0.1)).abs() < 1e-12);
}

#[test]
fn bad_segment_bounds_are_errors() {
    for b in [vec![0.0], vec![0.1, 1.0], vec![0.0, 0.5, 0.5, 1.0], vec![0.0, 0.7, 0.4, 1.0], vec![0.0, f64::NAN, 1.0]] {
        let mut s = spec(acrobot().0, Design::none(), Method::Dae, GridKind::ChebyshevLobatto, 6, true);
        s.segments = b.clone();
        assert!(matches!(Nlp::new(s), Err(crate::Error::InvalidArgument(_))), "{b:?}");
    }
}

#[test]
fn batched_jacobian_kernel_matches_the_hyperdual_reference() {
    let (chain, design) = three_link_design();
    for &free in &[true, false] {
        let col = super::local::Collocation { chain: &chain, links: design.links(), sign: -1.0, free_tf: free };
        let (d, nx) = (3, col.n_x());
        let mut rng = Lcg(99);
        let m = 4;
        let q: Vec<f64> = (0..m * d).map(|_| rng.range(-2.0, 2.0)).collect();
        let xv: Vec<f64> = (0..m * d).map(|_| rng.range(-2.0, 2.0)).collect();
        let p = [0.4, 0.6];
        let (s, scale) = (2.3, 0.35);
        let mut jac = vec![0.0; m * 2 * d * nx];
        col.jacobian_batch(&design, &q, &xv, s, scale, &p, &mut jac).unwrap();
        let mut f = vec![0.0; m * 2 * d];
        col.values(&design, &q, &xv, s, scale, &p, &mut f).unwrap();
        for i in 0..m {
            let mut x = q[i * d..(i + 1) * d].to_vec();
            x.extend_from_slice(&xv[i * d..(i + 1) * d]);
            if free {
                x.push(s);
            }
            x.extend_from_slice(&p);
            let (mut f1, mut j1) = (vec![0.0; 2 * d], vec![0.0; 2 * d * nx]);
            col.jacobian(&x, s, scale, &mut f1, &mut j1);
            assert!(rel_err(&jac[i * 2 * d * nx..(i + 1) * 2 * d * nx], &j1) < 1e-13);
            assert!(rel_err(&f[i * 2 * d..(i + 1) * 2 * d], &f1) < 1e-14);
        }
    }
}

/// The damped test chains: the acrobot, the three-link design chain, and a cart-pole (`"PR"`,
/// general mode), each with unequal damping on every joint.
fn damped_chains() -> Vec<(Chain, Design, GridKind)> {
    let (a, ad) = acrobot();
    let (t, td) = three_link_design();
    let cp = Chain::new(vec![0.0, 1.0], vec![1.0, 0.3], vec![0.0, 0.5], vec![0.0, 0.02], crate::mechanics::Joint::parse("PR").unwrap(), vec![true, false], 1.0).unwrap();
    vec![
        (a.with_damping(&[0.7, 0.4]).unwrap(), ad, GridKind::ChebyshevLobatto),
        (t.with_damping(&[0.3, 0.0, 0.9]).unwrap(), td, GridKind::LegendreGauss),
        (cp.with_damping(&[0.8, 0.25]).unwrap(), Design::none(), GridKind::LegendreLobatto),
    ]
}

#[test]
fn derivatives_with_damping_match_finite_differences() {
    // Every method, fixed and free tf, one and three segments, design lengths (three-link chain).
    let mut worst = (0.0_f64, 0.0_f64, 0.0_f64);
    for (m, &method) in METHODS.iter().enumerate() {
        for (c, (chain, design, grid)) in damped_chains().into_iter().enumerate() {
            for &free in &[true, false] {
                for segments in [vec![0.0, 1.0], vec![0.0, 0.3, 0.55, 1.0]] {
                    let mut s = spec(chain.clone(), design.clone(), method, grid, 5, free);
                    s.segments = segments;
                    let nlp = Nlp::new(s).unwrap();
                    let e = check_derivatives(&nlp, 401 + 10 * m as u64 + c as u64);
                    worst = (worst.0.max(e.0), worst.1.max(e.1), worst.2.max(e.2));
                }
            }
        }
    }
    eprintln!("damped collocation NLPs: worst FD rel errors: jacobian {:.1e}, hessian {:.1e}, gradient {:.1e}", worst.0, worst.1, worst.2);
}

#[test]
fn damping_changes_the_rows_and_zero_damping_changes_nothing() {
    for &method in &METHODS {
        let (c, d) = acrobot();
        let plain = Nlp::new(spec(c.clone(), d.clone(), method, GridKind::ChebyshevLobatto, 6, true)).unwrap();
        let zero = Nlp::new(spec(c.with_damping(&[0.0, 0.0]).unwrap(), d.clone(), method, GridKind::ChebyshevLobatto, 6, true)).unwrap();
        let damped = Nlp::new(spec(c.with_damping(&[0.5, 0.0]).unwrap(), d, method, GridKind::ChebyshevLobatto, 6, true)).unwrap();
        let z = random_z(&plain, &mut Lcg(17));
        let lambda: Vec<f64> = (0..plain.layout().n_cons()).map(|i| (i as f64 * 0.37).sin()).collect();
        // Bitwise the same without damping.
        assert_eq!(plain.constraints(&z).unwrap(), zero.constraints(&z).unwrap(), "{method:?}");
        assert_eq!(plain.jacobian(&z).unwrap(), zero.jacobian(&z).unwrap(), "{method:?}");
        assert_eq!(plain.hessian(&z, 1.3, &lambda).unwrap(), zero.hessian(&z, 1.3, &lambda).unwrap(), "{method:?}");
        // Damping on joint 0 moves only joint 0's dynamics rows.
        let (a, b) = (plain.constraints(&z).unwrap(), damped.constraints(&z).unwrap());
        let nd = plain.layout().n_dynamics();
        let moved: Vec<usize> = (0..a.len()).filter(|&i| a[i] != b[i]).collect();
        assert!(!moved.is_empty(), "{method:?}: damping did not change the rows");
        assert!(moved.iter().all(|&i| i < nd), "{method:?}: damping changed non-dynamics rows {moved:?}");
        if !method.is_ode() {
            assert!(moved.iter().all(|&i| i % 2 == 0), "{method:?}: damping on joint 0 changed joint 1 rows {moved:?}");
        }
    }
}

#[test]
fn pmoc_gauss_is_minus_g_times_dae_with_damping() {
    // The identity of docs/theory.md §4 survives damping (both add -B v where u enters).
    let (c, d) = acrobot();
    let c = c.with_damping(&[0.6, 0.35]).unwrap();
    let n = 9;
    let pm = Nlp::new(spec(c.clone(), d.clone(), Method::Pmoc(MetricKind::Gauss), GridKind::ChebyshevLobatto, n, true)).unwrap();
    let dae = Nlp::new(spec(c, d, Method::Dae, GridKind::ChebyshevLobatto, n, true)).unwrap();
    let z = random_z(&pm, &mut Lcg(8));
    let (rp, rd) = (pm.constraints(&z).unwrap(), dae.constraints(&z).unwrap());
    let g = pm.grid().metric(MetricKind::Gauss);
    let rd_mat = crate::linalg::Mat::from_vec(n, 2, rd[..2 * n].to_vec());
    let e = rel_err(&rp[..2 * n], &g.matmul(&rd_mat).scale(-1.0).data);
    assert!(e < 1e-12, "damped pmoc(gauss) vs -G dae: {e:e}");
}

/// A damped carriage `m x'' = u - b x'` under a constant force (closed form): every
/// transcription's dynamics rows vanish on the exact solution to spectral accuracy, and would
/// not if the damping term were missing or had the wrong sign or scale.
#[test]
fn rows_vanish_on_the_damped_carriage() {
    let (m, b, u, v0, tf) = (2.0, 1.5, 0.8, -0.6, 1.7);
    let carriage = Chain::new(vec![0.0], vec![m], vec![0.0], vec![0.0], crate::mechanics::Joint::parse("P").unwrap(), vec![true], 1.0).unwrap();
    let vinf = u / b;
    let x = |t: f64| vinf * t + (v0 - vinf) * (m / b) * (1.0 - (-b * t / m).exp());
    let v = |t: f64| vinf + (v0 - vinf) * (-b * t / m).exp();
    for &method in &METHODS {
        // galerkin with its default ceil(3n/2) points at n = 18.
        let method = if let Method::Galerkin { .. } = method { Method::Galerkin { points: 27 } } else { method };
        for segments in [vec![0.0, 1.0], vec![0.0, 0.4, 1.0]] {
            for damped in [true, false] {
                let chain = if damped { carriage.with_damping(&[b]).unwrap() } else { carriage.clone() };
                // pmoc(quadrature) on a Chebyshev grid is not consistent nodally (D^T W + W D != B,
                // docs/theory.md §3), so it is checked on legendre-lobatto.
                let grid = if method == Method::Pmoc(MetricKind::Quadrature) { GridKind::LegendreLobatto } else { GridKind::ChebyshevLobatto };
                let mut s = spec(chain, Design::none(), method, grid, 18, false);
                s.tf = tf;
                s.segments = segments.clone();
                s.q0 = vec![0.0];
                s.v0 = vec![v0];
                s.qf = vec![x(tf)];
                s.vf = vec![v(tf)];
                let nlp = Nlp::new(s).unwrap();
                let l = nlp.layout().clone();
                let mut z = vec![0.0; l.n_vars()];
                for (g, f) in nlp.node_fractions().iter().enumerate() {
                    z[l.qi(g, 0)] = x(f * tf);
                    if l.has_velocity {
                        z[l.vi(g, 0)] = v(f * tf);
                    }
                    z[l.ui(g, 0)] = u;
                }
                let c = nlp.constraints(&z).unwrap();
                let worst = c.iter().fold(0.0_f64, |a, r| a.max(r.abs()));
                if damped {
                    assert!(worst < 1e-10, "{method:?} {segments:?}: max row {worst:e} on the exact damped solution");
                } else {
                    assert!(worst > 1e-2, "{method:?} {segments:?}: undamped rows vanish ({worst:e}) on a damped solution");
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Moving segment boundaries (per-phase time scales).

/// The moving-boundary test problems: `(name, spec)` over every method, for phases `phases`
/// and segments `segments`: the three-link chain with design lengths (Legendre–Gauss grid), a
/// fully actuated chain with effort and time weights, and two damped chains.
fn moving_specs(phases: &[usize], segments: &[f64], free: bool) -> Vec<Spec> {
    let mut out = vec![];
    for &method in &METHODS {
        let (c, d) = three_link_design();
        out.push(spec(c, d, method, GridKind::LegendreGauss, 5, free));
        let c = Chain::uniform_rods(vec![1.0, 0.5, 0.5], vec![true, true, true], 1.0, 1.0).unwrap();
        let mut sp = spec(c, Design::none(), method, GridKind::ChebyshevLobatto, 5, free);
        sp.effort_weights = vec![7.5, 0.0, 1.3];
        sp.time_weight = 0.45;
        out.push(sp);
        for (chain, design, grid) in damped_chains().into_iter().take(2) {
            let mut sp = spec(chain, design, method, grid, 5, free);
            sp.time_weight = 0.2;
            out.push(sp);
        }
    }
    for sp in out.iter_mut() {
        sp.segments = segments.to_vec();
        sp.phases = phases.to_vec();
    }
    out
}

const MOVING_CASES: [(&[usize], &[f64]); 2] = [(&[0, 0, 1], &[0.0, 0.3, 0.55, 1.0]), (&[0, 0, 1, 2], &[0.0, 0.2, 0.45, 0.7, 1.0])];

#[test]
fn moving_boundaries_derivatives_match_finite_differences() {
    // Every method, 3 segments in 2 phases and 4 in 3, free and fixed tf, design lengths,
    // effort/time weights, damping; random distinct S_p.
    let mut worst = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut count = 0;
    for (c, (phases, segments)) in MOVING_CASES.iter().enumerate() {
        for &free in &[true, false] {
            for (i, sp) in moving_specs(phases, segments, free).into_iter().enumerate() {
                let nlp = Nlp::new(sp).unwrap();
                let l = nlp.layout();
                assert_eq!(l.n_phases, phases.last().unwrap() + 1);
                let e = check_derivatives(&nlp, 501 + 100 * c as u64 + i as u64);
                worst = (worst.0.max(e.0), worst.1.max(e.1), worst.2.max(e.2));
                count += 1;
                // The S columns are really there: every phase's scale has Jacobian and Hessian entries.
                let (jr, jc) = nlp.jacobian_structure();
                for ph in 0..l.n_phases {
                    let col = l.scale() + ph;
                    assert!(jc.iter().zip(jr).filter(|(&c, _)| c == col).count() > 1, "no Jacobian entries of S_{ph}");
                }
                // Outside the durations row, the tf column is gone (moving: rows depend on S only).
                if l.free_tf {
                    let rows: Vec<usize> = jr.iter().zip(jc).filter(|(_, &c)| c == l.tf()).map(|(&r, _)| r).collect();
                    assert_eq!(rows, vec![l.durations()]);
                }
                // No Hessian entry couples two different phase scales.
                let (hr, hc) = nlp.hessian_structure();
                let is_s = |x: usize| (l.scale()..l.scale() + l.n_phases).contains(&x);
                assert!(hr.iter().zip(hc).all(|(&r, &c)| !(is_s(r) && is_s(c) && r != c)));
            }
        }
    }
    eprintln!("moving boundaries ({count} NLPs): worst FD rel errors: jacobian {:.1e}, hessian {:.1e}, gradient {:.1e}", worst.0, worst.1, worst.2);
}

/// Column map from a moving NLP's `z` to a fixed-boundary NLP's: `Q`, `V`, `U` and `p` map to
/// themselves; the phase scales map to the fixed NLP's `tf` when `s_to_tf`, else nowhere; the
/// moving `tf` maps nowhere.
fn moving_col_map(lm: &Layout, lf: &Layout, s_to_tf: bool) -> Vec<Option<usize>> {
    (0..lm.n_vars())
        .map(|c| {
            if c < lm.tf() {
                Some(c)
            } else if c >= lm.p() {
                Some(lf.p() + (c - lm.p()))
            } else if c >= lm.scale() {
                s_to_tf.then(|| lf.tf())
            } else {
                None
            }
        })
        .collect()
}

/// Compares `a` (moving, `nr x nva`) with `b` (fixed, `nr_b x nvb`) on the rows `< rows` and the
/// mapped columns; returns the relative error.
fn mapped_err(a: &[f64], nva: usize, b: &[f64], nvb: usize, rows: &[Option<usize>], cols: &[Option<usize>]) -> f64 {
    let (mut x, mut y) = (vec![], vec![]);
    for (r, rb) in rows.iter().enumerate() {
        let Some(rb) = rb else { continue };
        for (c, cb) in cols.iter().enumerate() {
            if let Some(cb) = cb {
                x.push(a[r * nva + c]);
                y.push(b[rb * nvb + cb]);
            }
        }
    }
    rel_err(&x, &y)
}

fn dense_jacobian(nlp: &Nlp, z: &[f64]) -> Vec<f64> {
    let (r, c) = nlp.jacobian_structure();
    dense(r, c, &nlp.jacobian(z).unwrap(), nlp.layout().n_cons(), nlp.layout().n_vars())
}

fn dense_hessian(nlp: &Nlp, z: &[f64], sigma: f64, lambda: &[f64]) -> Vec<f64> {
    let nv = nlp.layout().n_vars();
    let (r, c) = nlp.hessian_structure();
    let lower = dense(r, c, &nlp.hessian(z, sigma, lambda).unwrap(), nv, nv);
    let mut full = lower.clone();
    for a in 0..nv {
        for b in 0..a {
            full[b * nv + a] = lower[a * nv + b];
        }
    }
    full
}

#[test]
fn moving_boundaries_equal_the_fixed_nlp_at_the_actual_bounds() {
    // At scales S, the moving NLP is the fixed-boundary NLP with segments = the bounds implied
    // by S and tf = sum_k f_k S_{phase(k)}: same rows, objective (up to the time term), and
    // Jacobian / Hessian values on the Q, V, U and p columns; same velocities and node times.
    let mut worst = 0.0_f64;
    for (c, (phases, segments)) in MOVING_CASES.iter().enumerate() {
        for &free in &[true, false] {
            for (i, sp) in moving_specs(phases, segments, free).into_iter().enumerate() {
                let moving = Nlp::new(sp.clone()).unwrap();
                let lm = moving.layout().clone();
                let mut rng = Lcg(901 + 100 * c as u64 + i as u64);
                let z = random_z(&moving, &mut rng);
                let bounds = moving.segment_bounds(&z).unwrap();
                let total: f64 = (0..lm.n_segments).map(|k| (segments[k + 1] - segments[k]) * z[lm.scale() + phases[k]]).sum();
                let mut fs = sp.clone();
                fs.phases = vec![];
                fs.segments = bounds.clone();
                fs.free_tf = false;
                fs.tf = total;
                let fixed = Nlp::new(fs).unwrap();
                let lf = fixed.layout().clone();
                let zf: Vec<f64> = z[..lm.tf()].iter().chain(&z[lm.p()..]).copied().collect();
                assert_eq!(zf.len(), lf.n_vars());
                let name = format!("{:?} phases={phases:?} free={free} case {i}", sp.method);
                // Rows.
                let (cm, cf) = (moving.constraints(&z).unwrap(), fixed.constraints(&zf).unwrap());
                assert_eq!(cm.len(), cf.len() + 1);
                let e = rel_err(&cm[..cf.len()], &cf);
                assert!(e < 1e-12, "{name}: rows differ by {e:e}");
                worst = worst.max(e);
                let t_m = if free { z[lm.tf()] } else { sp.tf };
                assert!((cm[lm.durations()] - (total - t_m)).abs() < 1e-13, "{name}: durations row");
                // Objective (the time terms differ: tw T vs tw * total).
                let (jm, jf) = (moving.objective(&z).unwrap(), fixed.objective(&zf).unwrap());
                let e = ((jm - sp.time_weight * t_m) - (jf - sp.time_weight * total)).abs() / jf.abs().max(1.0);
                assert!(e < 1e-12, "{name}: objective {jm} vs {jf}: {e:e}");
                worst = worst.max(e);
                let cols = moving_col_map(&lm, &lf, false);
                let (gm, gf) = (moving.gradient(&z).unwrap(), fixed.gradient(&zf).unwrap());
                let e = mapped_err(&gm, lm.n_vars(), &gf, lf.n_vars(), &[Some(0)], &cols);
                assert!(e < 1e-12, "{name}: gradient {e:e}");
                // Jacobian on the mapped columns of the common rows.
                let rows: Vec<Option<usize>> = (0..lm.n_cons()).map(|r| (r < lf.n_cons()).then_some(r)).collect();
                let (dm, df) = (dense_jacobian(&moving, &z), dense_jacobian(&fixed, &zf));
                let e = mapped_err(&dm, lm.n_vars(), &df, lf.n_vars(), &rows, &cols);
                assert!(e < 1e-12, "{name}: Jacobian {e:e}");
                worst = worst.max(e);
                // Hessian (the durations row is linear: its multiplier does not matter).
                let lambda: Vec<f64> = (0..lm.n_cons()).map(|_| rng.range(-1.0, 1.0)).collect();
                let sigma = 1.3;
                let hm = dense_hessian(&moving, &z, sigma, &lambda);
                let hf = dense_hessian(&fixed, &zf, sigma, &lambda[..lf.n_cons()]);
                let e = mapped_err(&hm, lm.n_vars(), &hf, lf.n_vars(), &cols, &cols);
                assert!(e < 1e-12, "{name}: Hessian {e:e}");
                worst = worst.max(e);
                // Velocities and the nodes' times.
                let e = rel_err(&moving.velocities(&z).unwrap(), &fixed.velocities(&zf).unwrap());
                assert!(e < 1e-12, "{name}: velocities {e:e}");
                let (vm, vf) = (moving.node_values(&z).unwrap(), fixed.node_values(&zf).unwrap());
                assert!(rel_err(&vm.times, &vf.times) < 1e-14, "{name}: node times");
                assert_eq!(vm.segment_bounds, bounds);
                assert_ne!(vm.segment_bounds, segments.to_vec(), "{name}: the bounds did not move");
                // The decision layout keeps the nominal times (for initial guesses at S = tf).
                let dl = moving.decision_layout();
                assert_eq!(dl.block("q").unwrap().times, moving.node_fractions());
                assert_eq!(dl.segment_bounds, segments.to_vec());
            }
        }
    }
    eprintln!("moving vs fixed at the actual bounds: worst rel difference {worst:.1e}");
}

#[test]
fn moving_with_one_phase_at_tf_is_the_nominal_nlp() {
    // phases all 0 and S_0 = tf: the rows, Jacobian and Hessian (S_0's column standing for
    // tf's) and the objective equal the fixed-boundary NLP's.
    let mut worst = 0.0_f64;
    let mut bitwise = true;
    for &free in &[true, false] {
        for (i, sp) in moving_specs(&[0, 0, 0], &[0.0, 0.3, 0.55, 1.0], free).into_iter().enumerate() {
            let moving = Nlp::new(sp.clone()).unwrap();
            let mut fs = sp.clone();
            fs.phases = vec![];
            let fixed = Nlp::new(fs).unwrap();
            let (lm, lf) = (moving.layout().clone(), fixed.layout().clone());
            assert_eq!(lm.n_phases, 1);
            let mut rng = Lcg(1301 + i as u64);
            let mut z = random_z(&moving, &mut rng);
            let tf = if free { z[lm.tf()] } else { sp.tf };
            z[lm.scale()] = tf;
            let mut zf: Vec<f64> = z[..lm.tf()].to_vec();
            if free {
                zf.push(tf);
            }
            zf.extend_from_slice(&z[lm.p()..]);
            let name = format!("{:?} free={free} case {i}", sp.method);
            let (cm, cf) = (moving.constraints(&z).unwrap(), fixed.constraints(&zf).unwrap());
            bitwise &= cm[..cf.len()] == cf[..];
            let e = rel_err(&cm[..cf.len()], &cf);
            assert!(e < 1e-14, "{name}: rows {e:e}");
            assert!(cm[lm.durations()].abs() < 1e-14 * tf);
            let (jm, jf) = (moving.objective(&z).unwrap(), fixed.objective(&zf).unwrap());
            assert!((jm - jf).abs() <= 1e-14 * jf.abs().max(1.0), "{name}: objective {jm} vs {jf}");
            let cols = moving_col_map(&lm, &lf, free);
            let (gm, gf) = (moving.gradient(&z).unwrap(), fixed.gradient(&zf).unwrap());
            let mut gm_tf = gm.clone();
            if free {
                // d/dtf of the fixed cost = d/dS_0 + d/dtf of the moving one.
                gm_tf[lm.scale()] += gm[lm.tf()];
            }
            let e = mapped_err(&gm_tf, lm.n_vars(), &gf, lf.n_vars(), &[Some(0)], &cols);
            assert!(e < 1e-14, "{name}: gradient {e:e}");
            let rows: Vec<Option<usize>> = (0..lm.n_cons()).map(|r| (r < lf.n_cons()).then_some(r)).collect();
            let (dm, df) = (dense_jacobian(&moving, &z), dense_jacobian(&fixed, &zf));
            let e = mapped_err(&dm, lm.n_vars(), &df, lf.n_vars(), &rows, &cols);
            assert!(e < 1e-14, "{name}: Jacobian {e:e}");
            worst = worst.max(e);
            let lambda: Vec<f64> = (0..lm.n_cons()).map(|_| rng.range(-1.0, 1.0)).collect();
            let hm = dense_hessian(&moving, &z, 0.7, &lambda);
            let hf = dense_hessian(&fixed, &zf, 0.7, &lambda[..lf.n_cons()]);
            let e = mapped_err(&hm, lm.n_vars(), &hf, lf.n_vars(), &cols, &cols);
            assert!(e < 1e-14, "{name}: Hessian {e:e}");
            worst = worst.max(e);
        }
    }
    eprintln!("one phase at S_0 = tf vs the nominal NLP: worst rel difference {worst:.1e}; rows bitwise equal: {bitwise}");
}

#[test]
fn bad_phases_are_errors() {
    let segments = vec![0.0, 0.3, 0.55, 1.0];
    for (phases, needle) in [
        (vec![0, 0], "got 2"),
        (vec![0, 0, 1, 1], "got 4"),
        (vec![1, 1, 2], "phases[0] = 1"),
        (vec![0, 2, 2], "phases[1] = 2"),
        (vec![0, 1, 0], "phases[2] = 0"),
        (vec![0, 1, 3], "phases[2] = 3"),
    ] {
        let mut s = spec(acrobot().0, Design::none(), Method::Dae, GridKind::ChebyshevLobatto, 6, true);
        s.segments = segments.clone();
        s.phases = phases.clone();
        match Nlp::new(s) {
            Err(crate::Error::InvalidArgument(m)) => assert!(m.contains(needle), "{phases:?}: {m}"),
            other => panic!("{phases:?}: expected an error, got {:?}", other.map(|_| ())),
        }
    }
    // Valid: one phase per segment, one phase for all.
    for phases in [vec![0, 1, 2], vec![0, 0, 0], vec![0, 1, 1]] {
        let mut s = spec(acrobot().0, Design::none(), Method::Dae, GridKind::ChebyshevLobatto, 6, true);
        s.segments = segments.clone();
        s.phases = phases;
        Nlp::new(s).unwrap();
    }
}

#[test]
fn moving_structures_layout_and_scale_checks() {
    for (phases, segments) in MOVING_CASES {
        for &free in &[true, false] {
            for sp in moving_specs(phases, segments, free) {
                let nlp = Nlp::new(sp.clone()).unwrap();
                let l = nlp.layout().clone();
                let (jr, jc) = nlp.jacobian_structure();
                assert_unique(jr, jc, "moving jacobian");
                let (hr, hc) = nlp.hessian_structure();
                assert_unique(hr, hc, "moving hessian");
                assert!(hr.iter().zip(hc).all(|(r, c)| r >= c));
                // The decision layout describes S and the durations row.
                let dl = nlp.decision_layout();
                assert_eq!(dl.scale, Some(l.scale()));
                assert_eq!(dl.n_phases, l.n_phases);
                assert_eq!(dl.phases, phases.to_vec());
                assert_eq!(dl.p, l.scale() + l.n_phases);
                assert_eq!(dl.tf, free.then(|| l.tf()));
                assert_eq!(dl.row_start("durations"), l.durations());
                assert_eq!(dl.rows[dl.rows.len() - 3], ("durations", l.n_cons() - 1, 1));
                assert_eq!(&dl.rows[dl.rows.len() - 2..], &[("path", l.n_cons(), 0), ("hull", l.n_cons(), 0)]);
                assert_eq!(dl.n_vars, l.n_vars());
                // A non-positive phase scale is rejected by every evaluation.
                let mut z = random_z(&nlp, &mut Lcg(3));
                z[l.scale() + l.n_phases - 1] = 0.0;
                let msg = |r: crate::Result<()>| match r {
                    Err(crate::Error::InvalidArgument(m)) => m,
                    other => panic!("expected an error, got {other:?}"),
                };
                let m = msg(nlp.objective(&z).map(|_| ()));
                assert!(m.contains(&format!("S_{}", l.n_phases - 1)), "{m}");
                msg(nlp.gradient(&z).map(|_| ()));
                msg(nlp.constraints(&z).map(|_| ()));
                msg(nlp.jacobian(&z).map(|_| ()));
                msg(nlp.hessian(&z, 1.0, &vec![0.0; l.n_cons()]).map(|_| ()));
                msg(nlp.node_values(&z).map(|_| ()));
                msg(nlp.q_derivative(&z).map(|_| ()));
            }
        }
    }
    // Without phases nothing changes in the layout.
    let nlp = Nlp::new(spec(acrobot().0, Design::none(), Method::Dae, GridKind::ChebyshevLobatto, 6, true)).unwrap();
    let dl = nlp.decision_layout();
    assert_eq!((dl.scale, dl.n_phases, dl.phases.len()), (None, 0, 0));
    assert_eq!(dl.row_start("durations"), dl.n_cons);
    assert_eq!(nlp.layout().p(), nlp.layout().tf() + 1);
}

/// Path constraints on three links' tips (a tip bound in y and in x, a keep-out circle), hull
/// bounds on q, u (and v of ode), and a soft goal on every final value.
fn with_blocks(mut sp: Spec) -> Spec {
    let d = sp.chain.n_links();
    let has_v = sp.method == Method::Ode;
    sp.path = vec![
        PathConstraint { link: d - 1, kind: PathKind::Tip { axis: 1 }, lower: -0.5, upper: f64::INFINITY },
        PathConstraint { link: 1, kind: PathKind::KeepOut { center: [0.5, 0.3], radius: 0.2 }, lower: 0.0, upper: f64::INFINITY },
        PathConstraint { link: 0, kind: PathKind::Tip { axis: 0 }, lower: -1.0, upper: 1.0 },
    ];
    sp.hull = vec![
        HullBound { block: Sampled::Q, component: d - 1, lower: -1.0, upper: 4.0 },
        HullBound { block: Sampled::U, component: 0, lower: f64::NEG_INFINITY, upper: 2.0 },
    ];
    if has_v {
        sp.hull.push(HullBound { block: Sampled::V, component: 0, lower: -3.0, upper: 3.0 });
    }
    sp.soft_goal = (0..2 * d).map(|e| SoftGoal { entry: e, weight: 0.5 + e as f64 }).collect();
    sp.rate_weights = vec![0.7; sp.chain.actuated().iter().filter(|&&a| a).count()];
    sp
}

#[test]
fn rate_penalty_is_the_integral_of_the_squared_force_rate() {
    // u(t) = t^2 (exact in every segment's polynomial of n >= 3 nodes): the penalty is
    // rho int_0^T (2t)^2 dt = rho 4 T^3 / 3, T = sum_k f_k s_k, for fixed and moving boundaries,
    // and it is the objective's increase over the same NLP without it.
    for &method in &METHODS {
        for (segments, phases, scales) in [
            (vec![0.0, 1.0], vec![], vec![]),
            (vec![0.0, 0.3, 0.55, 1.0], vec![], vec![]),
            (vec![0.0, 0.3, 0.55, 1.0], vec![0, 0, 1], vec![2.0, 3.1]),
        ] {
            let (c, d) = acrobot();
            let mut sp = spec(c, d, method, GridKind::ChebyshevLobatto, 6, true);
            sp.segments = segments.clone();
            sp.phases = phases.clone();
            sp.rate_weights = vec![0.7];
            let nlp = Nlp::new(sp.clone()).unwrap();
            let base = Nlp::new(Spec { rate_weights: vec![], ..sp }).unwrap();
            let l = nlp.layout();
            let mut z = random_z(&nlp, &mut Lcg(31));
            let tf = z[l.tf()];
            for (ph, &sc) in scales.iter().enumerate() {
                z[l.scale() + ph] = sc;
            }
            // The node times: segment k lasts f_k s_k (s_k = tf, or its phase's scale).
            let nseg = segments.len() - 1;
            let s_of = |k: usize| if phases.is_empty() { tf } else { scales[phases[k]] };
            let (mut t0, n) = (0.0, l.nodes_per_segment);
            for k in 0..nseg {
                let h = (segments[k + 1] - segments[k]) * s_of(k);
                for (i, tau) in nlp.grid().nodes().iter().enumerate() {
                    let t = t0 + h * (tau + 1.0) / 2.0;
                    z[l.ui(k * n + i, 0)] = t * t;
                }
                t0 += h;
            }
            let want = 0.7 * 4.0 * t0.powi(3) / 3.0;
            let got = nlp.regularization(&z).unwrap();
            assert!((got - want).abs() <= 1e-11 * want, "{method:?} {segments:?} {phases:?}: {got} vs {want}");
            let diff = nlp.objective(&z).unwrap() - base.objective(&z).unwrap();
            assert!((diff - want).abs() <= 1e-10 * want, "{method:?}: objective grows by {diff}, not {want}");
            assert_eq!(base.regularization(&z).unwrap(), 0.0);
        }
    }
    let (c, d) = acrobot();
    let bad = |r: Vec<f64>| Nlp::new(Spec { rate_weights: r, ..spec(c.clone(), d.clone(), Method::Dae, GridKind::ChebyshevLobatto, 5, true) });
    assert!(bad(vec![1.0, 2.0]).err().unwrap().to_string().contains("one weight per actuated joint"));
    assert!(bad(vec![-1.0]).err().unwrap().to_string().contains("finite and >= 0"));
    assert!(bad(vec![f64::NAN]).err().unwrap().to_string().contains("finite and >= 0"));
}

#[test]
fn row_blocks_derivatives_match_finite_differences() {
    // Every method, fixed and free tf, one and three segments, fixed and moving boundaries,
    // with a design (the path rows' p columns) and without.
    let mut n_checked = 0;
    for (m, &method) in METHODS.iter().enumerate() {
        for &free in &[true, false] {
            for (segments, phases) in [(vec![0.0, 1.0], vec![]), (vec![0.0, 0.3, 0.55, 1.0], vec![]), (vec![0.0, 0.3, 0.55, 1.0], vec![0, 0, 1])] {
                for design in [true, false] {
                    let (c, d) = if design { three_link_design() } else { acrobot() };
                    let mut sp = with_blocks(spec(c, d, method, GridKind::ChebyshevLobatto, 5, free));
                    sp.segments = segments.clone();
                    sp.phases = phases.clone();
                    let nlp = Nlp::new(sp).unwrap();
                    check_derivatives(&nlp, 701 + m as u64);
                    n_checked += 1;
                }
            }
        }
    }
    assert_eq!(n_checked, 84);
}

#[test]
fn row_blocks_values_match_their_definitions() {
    // Independent of the block code: tips from the chain's kinematics, Bernstein coefficients
    // from the grid, the soft penalty from the node values' final q and v.
    for &method in &METHODS {
        let (c, d) = three_link_design();
        let mut sp = with_blocks(spec(c, d, method, GridKind::ChebyshevLobatto, 6, true));
        sp.segments = vec![0.0, 0.4, 1.0];
        let base = Nlp::new(Spec { path: vec![], hull: vec![], soft_goal: vec![], ..sp.clone() }).unwrap();
        let nlp = Nlp::new(sp.clone()).unwrap();
        let l = nlp.layout();
        let z = random_z(&nlp, &mut Lcg(9));
        let c = nlp.constraints(&z).unwrap();
        let c0 = base.constraints(&z).unwrap();
        assert_eq!(&c[..c0.len()], &c0[..], "{method:?}: the transcription's own rows unchanged");
        assert_eq!(l.path(), c0.len());
        let (nn, dd) = (l.n_nodes, l.n_links);
        let p = &z[l.p()..l.n_vars()];
        let mut ls = sp.chain.lengths().to_vec();
        for (r, &i) in sp.design.links().iter().enumerate() {
            ls[i] = p[r];
        }
        let at_p = sp.chain.with_lengths(&ls).unwrap();
        for g in 0..nn {
            let pts = at_p.joint_positions(&z[l.qi(g, 0)..l.qi(g, 0) + dd]);
            assert!((c[l.path() + g] - pts[dd].1).abs() < 1e-13);
            let want = (pts[2].0 - 0.5).powi(2) + (pts[2].1 - 0.3).powi(2) - 0.04;
            assert!((c[l.path() + nn + g] - want).abs() < 1e-13);
            assert!((c[l.path() + 2 * nn + g] - pts[1].0).abs() < 1e-13);
        }
        // Hull: Bernstein coefficients of the last q component on segment 1, from the grid.
        let b = nlp.grid().bernstein_matrix().unwrap();
        let n = l.nodes_per_segment;
        let keep = n - 2;
        for i in 0..keep {
            let want: f64 = (0..n).map(|j| b.get(i + 1, j) * z[l.qi(n + j, dd - 1)]).sum();
            assert!((c[l.hull() + keep + i] - want).abs() < 1e-12);
        }
        let (lo, hi) = nlp.row_bounds();
        assert_eq!((lo[l.hull()], hi[l.hull()]), (-1.0, 4.0));
        assert_eq!((lo[l.path()], hi[l.path()]), (-0.5, f64::INFINITY));
        assert_eq!(lo[..l.path()].iter().chain(&hi[..l.path()]).filter(|x| **x != 0.0).count(), 0);
        // Soft goal from the node values (the last node is t = tf on a Lobatto grid).
        let nv = nlp.node_values(&z).unwrap();
        let last = nn - 1;
        let mut pen = 0.0;
        for e in 0..2 * dd {
            let k = e % dd;
            let miss = if e < dd { nv.q[last * dd + k] - sp.qf[k] } else { nv.v[last * dd + k] - sp.vf[k] };
            pen += 0.5 * (0.5 + e as f64) * miss * miss;
        }
        let j = nlp.objective(&z).unwrap() - base.objective(&z).unwrap();
        assert!((j - pen).abs() < 1e-10 * pen.max(1.0), "{method:?}: penalty {j} vs {pen}");
        // The Hessian has no duplicate and keeps the transcription's entries in front.
        let (hr, hc) = nlp.hessian_structure();
        let (br, bc) = base.hessian_structure();
        assert_eq!(&hr[..br.len()], br);
        assert_eq!(&hc[..bc.len()], bc);
        assert_unique(hr, hc, "hessian with blocks");
    }
}

#[test]
fn bad_row_blocks_are_errors() {
    let (c, d) = acrobot();
    let base = spec(c, d, Method::Dae, GridKind::ChebyshevLobatto, 6, true);
    let tip = |link, lower, upper| PathConstraint { link, kind: PathKind::Tip { axis: 1 }, lower, upper };
    let hull = |block, component, lower, upper| HullBound { block, component, lower, upper };
    let cases: Vec<(Spec, &str)> = vec![
        (Spec { path: vec![tip(2, 0.0, 1.0)], ..base.clone() }, "link 2 is out of range"),
        (Spec { path: vec![tip(0, 1.0, 0.0)], ..base.clone() }, "lower <= upper"),
        (Spec { path: vec![tip(0, f64::NAN, 0.0)], ..base.clone() }, "lower <= upper"),
        (Spec { path: vec![PathConstraint { link: 0, kind: PathKind::Tip { axis: 2 }, lower: 0.0, upper: 1.0 }], ..base.clone() }, "axis 2"),
        (Spec { path: vec![PathConstraint { link: 0, kind: PathKind::KeepOut { center: [0.0, 0.0], radius: -1.0 }, lower: 0.0, upper: f64::INFINITY }], ..base.clone() }, "positive radius"),
        (Spec { hull: vec![hull(Sampled::V, 0, -1.0, 1.0)], ..base.clone() }, "no velocity unknowns"),
        (Spec { hull: vec![hull(Sampled::U, 1, -1.0, 1.0)], ..base.clone() }, "component 1 is out of range"),
        (Spec { hull: vec![hull(Sampled::Q, 0, f64::NEG_INFINITY, f64::INFINITY)], ..base.clone() }, "at least one of its bounds"),
        (Spec { hull: vec![hull(Sampled::Q, 0, -1.0, 1.0)], n_nodes: MAX_HULL_NODES + 1, ..base.clone() }, "at most 24 nodes"),
        (Spec { soft_goal: vec![SoftGoal { entry: 4, weight: 1.0 }], ..base.clone() }, "entry 4 is out of range"),
        (Spec { soft_goal: vec![SoftGoal { entry: 0, weight: 0.0 }], ..base.clone() }, "finite and positive"),
        (Spec { soft_goal: vec![SoftGoal { entry: 1, weight: 1.0 }, SoftGoal { entry: 1, weight: 2.0 }], ..base.clone() }, "given twice"),
    ];
    for (sp, want) in cases {
        let err = Nlp::new(sp).err().expect("a bad block is an error").to_string();
        assert!(err.contains(want), "{err:?} lacks {want:?}");
    }
}

/// The condensed `ode`'s `z` lifted to the velocity-unknown NLP's: `V = D_tau Q / h`.
fn lift_condensed(cond: &Nlp, full: &Nlp, z: &[f64]) -> Vec<f64> {
    let (lc, lv) = (cond.layout(), full.layout());
    let nq = lc.n_nodes * lc.n_links;
    let mut out = z[..nq].to_vec();
    out.extend(cond.q_derivative(z).unwrap());
    out.extend_from_slice(&z[nq..]);
    assert_eq!(out.len(), lv.n_vars());
    out
}

#[test]
fn condensed_ode_is_the_velocity_unknown_ode_at_v_equal_dq() {
    // At V = D_tau Q / h the kinematic rows vanish and every other row and the cost of the
    // velocity-unknown NLP equal the condensed NLP's: the same NLP on fewer unknowns. Over
    // free and fixed tf, segments, moving boundaries, design lengths, damping and row blocks.
    let mut cases = vec![];
    for &free in &[true, false] {
        let (c, d) = three_link_design();
        cases.push(spec(c, d, Method::Ode, GridKind::LegendreGauss, 5, free));
        let (c, d) = acrobot();
        let mut sp = with_blocks(spec(c, d, Method::Ode, GridKind::ChebyshevLobatto, 6, free));
        sp.hull.retain(|h| h.block != Sampled::V);
        sp.segments = vec![0.0, 0.3, 0.55, 1.0];
        cases.push(sp.clone());
        sp.phases = vec![0, 0, 1];
        cases.push(sp);
        for (chain, design, grid) in damped_chains().into_iter().take(2) {
            let mut sp = spec(chain, design, Method::Ode, grid, 5, free);
            sp.segments = vec![0.0, 0.4, 1.0];
            sp.time_weight = 0.3;
            cases.push(sp);
        }
    }
    let mut worst = 0.0_f64;
    for (ci, sp) in cases.into_iter().enumerate() {
        let full = Nlp::new(sp.clone()).unwrap();
        let cond = Nlp::new(Spec { method: Method::OdeCondensed, ..sp }).unwrap();
        let (lc, lv) = (cond.layout().clone(), full.layout().clone());
        assert!(!lc.has_velocity && lv.has_velocity);
        assert_eq!(lv.n_vars() - lc.n_vars(), lc.n_nodes * lc.n_links);
        assert_eq!(lv.n_cons() - lc.n_cons(), lc.n_nodes * lc.n_links);
        let z = random_z(&cond, &mut Lcg(900 + ci as u64));
        let zv = lift_condensed(&cond, &full, &z);
        let (cc, cv) = (cond.constraints(&z).unwrap(), full.constraints(&zv).unwrap());
        let nd = lc.n_nodes * lc.n_links;
        let scale = 1.0 + cv.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        // Kinematic rows vanish; dynamic rows and everything after agree row for row.
        for (i, x) in cv[..nd].iter().enumerate() {
            assert!(x.abs() <= 1e-12 * scale, "case {ci}: kinematic row {i} = {x:e}");
        }
        // The boundary velocity rows are linear in (Q, s) for the condensed NLP: l D_tau Q - h v,
        // h times the ode's l V - v (h the first / last segment's half length).
        let half = |seg: usize| {
            let s = if lc.n_phases > 0 { z[lc.scale() + cond.spec().phases[seg]] } else if lc.free_tf { z[lc.tf()] } else { cond.spec().tf };
            0.5 * s * (cond.spec().segments[seg + 1] - cond.spec().segments[seg])
        };
        let (b, d, k) = (lc.boundary(), lc.n_links, lc.n_segments);
        for (i, (a, b_)) in cc.iter().zip(&cv[nd..]).enumerate() {
            let b_ = if (b + d..b + 2 * d).contains(&i) {
                b_ * half(0)
            } else if (b + 3 * d..b + 4 * d).contains(&i) {
                b_ * half(k - 1)
            } else {
                *b_
            };
            let (a, b) = (a, &b_);
            let e = (a - b).abs() / scale;
            worst = worst.max(e);
            assert!(e <= 1e-12, "case {ci}: row {i}: condensed {a:e} vs ode {b:e}");
        }
        let (ja, jb) = (cond.objective(&z).unwrap(), full.objective(&zv).unwrap());
        assert!((ja - jb).abs() <= 1e-13 * (1.0 + jb.abs()), "case {ci}: cost {ja} vs {jb}");
        assert_eq!(cond.node_values(&z).unwrap().v, full.node_values(&zv).unwrap().v);
    }
    eprintln!("condensed vs velocity-unknown ode: worst row difference {worst:.1e}");
}
