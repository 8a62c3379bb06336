//! Derivative checks of every transcription against central finite differences, structure
//! checks, and the identity `pmoc(gauss) = -G_tau dae` (docs/theory.md §4).

use super::testutil::{check_derivatives as check_nlp, rel_err, Lcg};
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
    z
}

fn check_derivatives(nlp: &Nlp, seed: u64) -> (f64, f64, f64) {
    let mut rng = Lcg(seed);
    let nc = nlp.layout().n_cons();
    let z = random_z(nlp, &mut rng);
    let lambda: Vec<f64> = (0..nc).map(|_| rng.range(-1.0, 1.0)).collect();
    let sigma = rng.range(0.5, 2.0);
    let name = format!("{:?} free_tf={} grid={:?}", nlp.spec().method, nlp.layout().free_tf, nlp.spec().grid);
    check_nlp(nlp, &z, &lambda, sigma, &name)
}

const METHODS: [Method; 6] = [
    Method::Pmoc(MetricKind::Gauss),
    Method::Pmoc(MetricKind::Lobatto),
    Method::Pmoc(MetricKind::Quadrature),
    Method::Dae,
    Method::Ode,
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
        if method != Method::Ode {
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
