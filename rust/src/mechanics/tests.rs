//! Tests of the chain model and its kernels against closed forms and finite differences.

use super::*;

/// xorshift64*: a tiny seeded generator, uniform in [lo, hi).
struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = (self.0.wrapping_mul(0x2545F4914F6CDD1D) >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * x
    }
    fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0_f64, |m, x| m.max(x.abs())).max(1e-300);
    a.iter().zip(b).fold(0.0_f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// The test chains: (chain, design links).
fn chains() -> Vec<(Chain, Vec<usize>)> {
    use Joint::*;
    vec![
        (Chain::uniform_rods(vec![1.0, 0.5, 0.5], vec![false, false, true], 1.0, 1.0).unwrap(), vec![1, 2]),
        (Chain::uniform_rods(vec![1.0, 1.0], vec![false, true], 1.3, 9.81).unwrap(), vec![0]),
        (
            Chain::new(vec![1.2, 0.7], vec![0.8, 1.5], vec![0.4, 0.5], vec![0.1, 0.2], vec![Revolute, Revolute], vec![false, true], 1.0)
                .unwrap(),
            vec![0, 1],
        ),
        (
            Chain::new(
                vec![0.0, 1.0, 0.6],
                vec![2.0, 1.0, 0.5],
                vec![0.0, 0.5, 0.3],
                vec![0.3, 0.08, 0.02],
                vec![Prismatic, Revolute, Revolute],
                vec![true, false, false],
                1.0,
            )
            .unwrap(),
            vec![0, 2],
        ),
        (
            Chain::new(
                vec![0.8, 0.3, 0.9, 0.5],
                vec![1.0, 0.7, 0.9, 0.4],
                vec![0.35, 0.1, 0.45, 0.2],
                vec![0.05, 0.01, 0.07, 0.02],
                vec![Revolute, Prismatic, Revolute, Prismatic],
                vec![true, true, true, true],
                2.0,
            )
            .unwrap(),
            vec![1, 2],
        ),
    ]
}

/// Energies of a uniform-rod chain from the explicit formulas of docs/problems.md (O(n^2), independent).
fn rods_reference(l: &[f64], rho: f64, g: f64, q: &[f64], v: &[f64]) -> f64 {
    let n = l.len();
    let phi: Vec<f64> = (0..n).map(|i| q[..=i].iter().sum()).collect();
    let om: Vec<f64> = (0..n).map(|i| v[..=i].iter().sum()).collect();
    let mut lag = 0.0;
    for i in 0..n {
        let (m, inertia) = (rho * l[i], rho * l[i] * l[i] * l[i] / 12.0);
        let mut y = -(l[i] / 2.0) * phi[i].cos();
        let mut vx = (l[i] / 2.0) * phi[i].cos() * om[i];
        let mut vy = (l[i] / 2.0) * phi[i].sin() * om[i];
        for j in 0..i {
            y -= l[j] * phi[j].cos();
            vx += l[j] * phi[j].cos() * om[j];
            vy += l[j] * phi[j].sin() * om[j];
        }
        lag += 0.5 * m * (vx * vx + vy * vy) + 0.5 * inertia * om[i] * om[i] - m * g * y;
    }
    lag
}

#[test]
fn rods_match_problems_md_formula() {
    let mut rng = Rng(7);
    for n in 1..6 {
        let l = rng.vec(n, 0.2, 1.5);
        let c = Chain::uniform_rods(l.clone(), vec![true; n], 1.7, 0.9).unwrap();
        for _ in 0..20 {
            let q = rng.vec(n, -3.0, 3.0);
            let v = rng.vec(n, -2.0, 2.0);
            let a = c.lagrangian(&q, &v);
            let b = rods_reference(&l, 1.7, 0.9, &q, &v);
            assert!((a - b).abs() <= 1e-13 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }
}

/// Spong / Tedrake's two-link equations, theta_1 from the downward vertical:
/// `M q'' + C(q, q') q' = tau_g(q) + u`.
fn spong(m: [f64; 2], l1: f64, lc: [f64; 2], inertia: [f64; 2], g: f64, q: &[f64], v: &[f64]) -> ([f64; 4], [f64; 2], [f64; 2]) {
    let (c2, s1, s2, s12) = (q[1].cos(), q[0].sin(), q[1].sin(), (q[0] + q[1]).sin());
    let m11 = inertia[0] + inertia[1] + m[0] * lc[0] * lc[0] + m[1] * (l1 * l1 + lc[1] * lc[1] + 2.0 * l1 * lc[1] * c2);
    let m12 = inertia[1] + m[1] * (lc[1] * lc[1] + l1 * lc[1] * c2);
    let m22 = inertia[1] + m[1] * lc[1] * lc[1];
    let h = m[1] * l1 * lc[1] * s2;
    let cv = [-2.0 * h * v[0] * v[1] - h * v[1] * v[1], h * v[0] * v[0]];
    let tg = [-m[0] * g * lc[0] * s1 - m[1] * g * (l1 * s1 + lc[1] * s12), -m[1] * g * lc[1] * s12];
    ([m11, m12, m12, m22], cv, tg)
}

#[test]
fn acrobot_matches_spong() {
    let mut rng = Rng(11);
    let rods = Chain::uniform_rods(vec![1.0, 1.0], vec![false, true], 1.0, 1.0).unwrap();
    let general = Chain::new(
        vec![1.3, 0.8],
        vec![0.9, 1.4],
        vec![0.5, 0.45],
        vec![0.11, 0.07],
        vec![Joint::Revolute; 2],
        vec![false, true],
        9.81,
    )
    .unwrap();
    for c in [rods, general] {
        let (m, lc, inertia) = (c.masses(), c.com(), c.inertia());
        let mut worst: f64 = 0.0;
        for _ in 0..50 {
            let q = rng.vec(2, -4.0, 4.0);
            let v = rng.vec(2, -3.0, 3.0);
            let u = rng.vec(2, -1.0, 1.0);
            let (mm, cv, tg) = spong([m[0], m[1]], c.lengths()[0], [lc[0], lc[1]], [inertia[0], inertia[1]], c.gravity(), &q, &v);
            let mut ours = vec![0.0; 4];
            mass_matrix(&c, &q, &mut ours).unwrap();
            worst = worst.max(rel_err(&ours, &mm));
            // Coriolis + gravity: -(Lq - Lvq v) = C v - tau_g.
            let d = derivatives(&c, &Design::none(), &q, &v, &[]).unwrap();
            let bias: Vec<f64> = (0..2).map(|k| d.lq[k] - (0..2).map(|j| d.lqv[j * 2 + k] * v[j]).sum::<f64>()).collect();
            let want = [tg[0] - cv[0], tg[1] - cv[1]];
            worst = worst.max(rel_err(&bias, &want));
            let mut acc = vec![0.0; 2];
            forward_dynamics(&c, &q, &v, &u, &mut acc).unwrap();
            let rhs = [u[0] + want[0], u[1] + want[1]];
            let det = mm[0] * mm[3] - mm[1] * mm[2];
            let acc_ref = [(mm[3] * rhs[0] - mm[1] * rhs[1]) / det, (mm[0] * rhs[1] - mm[2] * rhs[0]) / det];
            worst = worst.max(rel_err(&acc, &acc_ref));
        }
        assert!(worst < 1e-12, "acrobot vs Spong: {worst:e}");
    }
}

/// Random nodes, design values and weights for a chain.
fn random_batch(rng: &mut Rng, c: &Chain, design: &Design, n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let d = c.n_links();
    let q = rng.vec(n * d, -2.0, 2.0);
    let v = rng.vec(n * d, -2.0, 2.0);
    let p = rng.vec(design.len(), 0.3, 1.4);
    let w = rng.vec(n * (2 * d + design.len()), -1.0, 1.0);
    (q, v, p, w)
}

/// `L(y)` with y = (q, v, p) at one node, in f64, for finite differences.
fn lag_y(c: &Chain, design: &Design, y: &[f64]) -> f64 {
    let d = c.n_links();
    let mut l = c.lengths().to_vec();
    for (j, &i) in design.links().iter().enumerate() {
        l[i] = y[2 * d + j];
    }
    c.lagrangian_t(&y[..d], &y[d..2 * d], &l)
}

fn node_y(q: &[f64], v: &[f64], p: &[f64], i: usize, d: usize) -> Vec<f64> {
    let mut y = q[i * d..(i + 1) * d].to_vec();
    y.extend_from_slice(&v[i * d..(i + 1) * d]);
    y.extend_from_slice(p);
    y
}

fn split(y: &[f64], d: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    (y[..d].to_vec(), y[d..2 * d].to_vec(), y[2 * d..].to_vec())
}

#[test]
fn derivatives_match_finite_differences() {
    let mut rng = Rng(2024);
    let mut worst = [0.0_f64; 4];
    for (c, links) in chains() {
        let design = Design::new(&c, links).unwrap();
        let d = c.n_links();
        let ny = 2 * d + design.len();
        let n = 5;
        let (q, v, p, w) = random_batch(&mut rng, &c, &design, n);
        let (mut l, mut g, mut h, mut t) = (vec![0.0; n], vec![0.0; n * ny], vec![0.0; n * ny * ny], vec![0.0; n * ny * ny]);
        second_order(&c, &design, &q, &v, &p, &mut l, &mut g, &mut h).unwrap();
        third_contracted(&c, &design, &q, &v, &p, &w, &mut t).unwrap();
        {
            let (mut l2, mut g2, mut h2, mut t2) = (vec![0.0; n], vec![0.0; n * ny], vec![0.0; n * ny * ny], vec![0.0; n * ny * ny]);
            second_and_third(&c, &design, &q, &v, &p, &w, &mut l2, &mut g2, &mut h2, &mut t2).unwrap();
            assert!(rel_err(&l2, &l) < 1e-15 && rel_err(&g2, &g) < 1e-15 && rel_err(&h2, &h) < 1e-14);
            assert_eq!(t2, t);
        }
        let (mut l1, mut g1) = (vec![0.0; n], vec![0.0; n * ny]);
        first_order(&c, &design, &q, &v, &p, &mut l1, &mut g1).unwrap();
        assert_eq!(l, l1);
        assert!(rel_err(&g1, &g) < 1e-15);
        let hstep = 1e-5;
        for i in 0..n {
            let y = node_y(&q, &v, &p, i, d);
            assert!((l[i] - lag_y(&c, &design, &y)).abs() < 1e-14 * (1.0 + l[i].abs()));
            // gradient vs central differences of L
            let fd_g: Vec<f64> = (0..ny)
                .map(|a| {
                    let (mut yp, mut ym) = (y.clone(), y.clone());
                    yp[a] += hstep;
                    ym[a] -= hstep;
                    (lag_y(&c, &design, &yp) - lag_y(&c, &design, &ym)) / (2.0 * hstep)
                })
                .collect();
            worst[0] = worst[0].max(rel_err(&g[i * ny..(i + 1) * ny], &fd_g));
            // Hessian vs central differences of the (exact) gradient
            let mut fd_h = vec![0.0; ny * ny];
            for b in 0..ny {
                let (mut yp, mut ym) = (y.clone(), y.clone());
                yp[b] += hstep;
                ym[b] -= hstep;
                let (mut gp, mut gm, mut lt) = (vec![0.0; ny], vec![0.0; ny], [0.0]);
                let (qp, vp, pp) = split(&yp, d);
                first_order(&c, &design, &qp, &vp, &pp, &mut lt, &mut gp).unwrap();
                let (qm, vm, pm) = split(&ym, d);
                first_order(&c, &design, &qm, &vm, &pm, &mut lt, &mut gm).unwrap();
                for a in 0..ny {
                    fd_h[a * ny + b] = (gp[a] - gm[a]) / (2.0 * hstep);
                }
            }
            worst[1] = worst[1].max(rel_err(&h[i * ny * ny..(i + 1) * ny * ny], &fd_h));
            // design blocks separately (L_p, L_qp, L_vp, L_pp), so they are not hidden by larger entries
            if !design.is_empty() {
                let sel: Vec<usize> = (0..ny * ny).filter(|k| k % ny >= 2 * d).collect();
                let ours: Vec<f64> = sel.iter().map(|&k| h[i * ny * ny + k]).collect();
                let fd: Vec<f64> = sel.iter().map(|&k| fd_h[k]).collect();
                worst[3] = worst[3].max(rel_err(&ours, &fd));
                worst[3] = worst[3].max(rel_err(&g[i * ny + 2 * d..(i + 1) * ny], &fd_g[2 * d..]));
            }
            // third contraction vs central differences of the exact Hessian along w
            let wi = &w[i * ny..(i + 1) * ny];
            let yp: Vec<f64> = y.iter().zip(wi).map(|(a, b)| a + hstep * b).collect();
            let ym: Vec<f64> = y.iter().zip(wi).map(|(a, b)| a - hstep * b).collect();
            let (mut hp, mut hm, mut gt, mut lt) = (vec![0.0; ny * ny], vec![0.0; ny * ny], vec![0.0; ny], [0.0]);
            let (qp, vp, pp) = split(&yp, d);
            second_order(&c, &design, &qp, &vp, &pp, &mut lt, &mut gt, &mut hp).unwrap();
            let (qm, vm, pm) = split(&ym, d);
            second_order(&c, &design, &qm, &vm, &pm, &mut lt, &mut gt, &mut hm).unwrap();
            let fd_t: Vec<f64> = hp.iter().zip(&hm).map(|(a, b)| (a - b) / (2.0 * hstep)).collect();
            worst[2] = worst[2].max(rel_err(&t[i * ny * ny..(i + 1) * ny * ny], &fd_t));
        }
    }
    eprintln!("FD relative errors: grad {:.2e} hess {:.2e} third {:.2e} design {:.2e}", worst[0], worst[1], worst[2], worst[3]);
    for e in worst {
        assert!(e < 1e-7, "{worst:?}");
    }
}

#[test]
fn hessian_is_symmetric_and_mass_matrix_spd() {
    let mut rng = Rng(5);
    for (c, _) in chains() {
        let d = c.n_links();
        let n = 20;
        let q = rng.vec(n * d, -5.0, 5.0);
        let mut m = vec![0.0; n * d * d];
        mass_matrix(&c, &q, &mut m).unwrap();
        for i in 0..n {
            let mi = &m[i * d * d..(i + 1) * d * d];
            for a in 0..d {
                for b in 0..d {
                    assert_eq!(mi[a * d + b], mi[b * d + a]);
                }
            }
            crate::linalg::cholesky(mi, d).unwrap();
        }
    }
}

#[test]
fn energy_and_momentum_consistent() {
    // E = v . Lv - L for a Lagrangian quadratic in v.
    let mut rng = Rng(9);
    for (c, _) in chains() {
        let d = c.n_links();
        let n = 7;
        let q = rng.vec(n * d, -3.0, 3.0);
        let v = rng.vec(n * d, -3.0, 3.0);
        let (mut e, mut l, mut p) = (vec![0.0; n], vec![0.0; n], vec![0.0; n * d]);
        energy(&c, &q, &v, &mut e).unwrap();
        lagrangian(&c, &q, &v, &mut l).unwrap();
        momentum(&c, &q, &v, &mut p).unwrap();
        for i in 0..n {
            let vp: f64 = (0..d).map(|k| v[i * d + k] * p[i * d + k]).sum();
            assert!((e[i] - (vp - l[i])).abs() < 1e-12 * (1.0 + e[i].abs()));
        }
    }
}

#[test]
fn bad_inputs_are_named() {
    use Joint::*;
    let msg = |r: crate::Result<Chain>| match r {
        Err(crate::Error::InvalidArgument(m)) => m,
        other => panic!("expected InvalidArgument, got {other:?}"),
    };
    assert!(msg(Chain::uniform_rods(vec![1.0, 0.0], vec![true, true], 1.0, 1.0)).contains("lengths[1] = 0"));
    assert!(msg(Chain::uniform_rods(vec![1.0, f64::NAN], vec![true, true], 1.0, 1.0)).contains("lengths[1] = NaN"));
    let ok = || (vec![0.0, 1.0], vec![1.0, 1.0], vec![0.0, 0.5], vec![0.0, 0.1], vec![Prismatic, Revolute], vec![true, false]);
    let (l, m, c, i, j, a) = ok();
    assert!(Chain::new(l, m, c, i, j, a, 1.0).is_ok(), "prismatic length 0 is allowed");
    let (mut l, m, c, i, j, a) = ok();
    l[0] = -0.1;
    assert!(msg(Chain::new(l, m, c, i, j, a, 1.0)).contains("lengths[0] = -0.1"));
    let (l, mut m, c, i, j, a) = ok();
    m[1] = 0.0;
    assert!(msg(Chain::new(l, m, c, i, j, a, 1.0)).contains("masses[1] = 0"));
    let (l, m, c, mut i, j, a) = ok();
    i[1] = -1.0;
    assert!(msg(Chain::new(l, m, c, i, j, a, 1.0)).contains("inertia[1] = -1"));
    let (l, m, _, i, j, a) = ok();
    assert!(msg(Chain::new(l, m, vec![0.0], i, j, a, 1.0)).contains("com has 1 entries"));
    assert!(Joint::parse("PRX").unwrap_err().to_string().contains("joint_types[2] = 'X'"));
    let c = Chain::uniform_rods(vec![1.0, 1.0], vec![false, true], 1.0, 1.0).unwrap();
    assert!(Design::new(&c, vec![2]).is_err());
    assert!(Design::new(&c, vec![1, 1]).is_err());
    let mut out = vec![0.0; 1];
    assert!(energy(&c, &[0.0, 0.0, 0.0], &[0.0, 0.0, 0.0], &mut out).is_err());
    assert!(energy(&c, &[0.0, f64::NAN], &[0.0, 0.0], &mut out).unwrap_err().to_string().contains("q[1] = NaN"));
}

#[test]
fn rod_mode_follows_lengths() {
    let c = Chain::uniform_rods(vec![1.0, 0.5], vec![false, true], 2.0, 1.0).unwrap();
    let c2 = c.with_lengths(&[1.0, 0.3]).unwrap();
    assert_eq!(c2.masses(), vec![2.0, 0.6]);
    assert!((c2.inertia()[1] - 0.6 * 0.09 / 12.0).abs() < 1e-16);
    assert_eq!(c2.com(), vec![0.5, 0.15]);
    // design derivative dL/dl at rest hanging: V = -sum m g y, dV/dl2 for rod 2 (m = 2 l2, y = -1 - l2/2):
    // V2 = -2 l2 (1 + l2/2), dV2/dl2 = -2 - 2 l2, so dL/dl2 = 2 + 2 l2.
    let design = Design::new(&c, vec![1]).unwrap();
    let (mut l, mut g) = (vec![0.0], vec![0.0; 5]);
    first_order(&c, &design, &[0.0, 0.0], &[0.0, 0.0], &[0.3], &mut l, &mut g).unwrap();
    assert!((g[4] - 2.6).abs() < 1e-14, "{}", g[4]);
}

/// `cargo test --release kernel_timing -- --ignored --nocapture`: time per node of
/// second_order + third_contracted (the Python benchmark is bench/chain.py).
#[test]
#[ignore]
fn kernel_timing() {
    let mut rng = Rng(3);
    for (d, np) in [(2usize, 0usize), (3, 0), (3, 2), (5, 0), (10, 0)] {
        let c = Chain::uniform_rods(rng.vec(d, 0.3, 1.2), vec![true; d], 1.0, 1.0).unwrap();
        let design = Design::new(&c, (d - np..d).collect()).unwrap();
        let n = 256;
        let (q, v, p, w) = random_batch(&mut rng, &c, &design, n);
        let ny = 2 * d + np;
        let (mut l, mut g, mut h, mut t) = (vec![0.0; n], vec![0.0; n * ny], vec![0.0; n * ny * ny], vec![0.0; n * ny * ny]);
        let reps = 20;
        let mut best = [f64::INFINITY; 2];
        for _ in 0..reps {
            let t0 = std::time::Instant::now();
            second_order(&c, &design, &q, &v, &p, &mut l, &mut g, &mut h).unwrap();
            let t1 = std::time::Instant::now();
            third_contracted(&c, &design, &q, &v, &p, &w, &mut t).unwrap();
            let t2 = std::time::Instant::now();
            best[0] = best[0].min((t1 - t0).as_secs_f64());
            best[1] = best[1].min((t2 - t1).as_secs_f64());
        }
        eprintln!("d={d} n_p={np}: second_order {:.2} us/node, third_contracted {:.2} us/node", best[0] / n as f64 * 1e6, best[1] / n as f64 * 1e6);
    }
}

#[test]
fn tip_positions_and_derivatives_match_joint_positions_and_finite_differences() {
    let mut rng = Rng(0x9e3779b97f4a7c15);
    for (chain, links) in chains() {
        let d = chain.n_links();
        let design = Design::new(&chain, links.clone()).unwrap();
        let p0 = design.values(&chain);
        let m = d + p0.len();
        let n = 3;
        let q = rng.vec(n * d, -2.0, 2.0);
        for link in 0..d {
            let (mut x, mut g, mut h) = (vec![0.0; 2 * n], vec![0.0; 2 * n * m], vec![0.0; 2 * n * m * m]);
            tip_second_order(&chain, &design, link, &q, &p0, &mut x, &mut g, &mut h).unwrap();
            // Values: the (link + 1)-th point of joint_positions (an independent f64 loop).
            for i in 0..n {
                let qi = &q[i * d..(i + 1) * d];
                let mut pts = chain.joint_positions(qi);
                if link + 1 < d && chain.joints()[link + 1] == Joint::Prismatic {
                    // joint_positions lists where joint link + 1 sits: slid by s along a(phi_link).
                    let phi: f64 = (0..=link).filter(|&j| chain.joints()[j] == Joint::Revolute).map(|j| qi[j]).sum();
                    pts[link + 1].0 -= qi[link + 1] * phi.cos();
                    pts[link + 1].1 -= qi[link + 1] * phi.sin();
                }
                assert!((x[2 * i] - pts[link + 1].0).abs() < 1e-12 && (x[2 * i + 1] - pts[link + 1].1).abs() < 1e-12, "{:?} {:?} link {link} {:?} {:?} {:?}", &x[2 * i..2 * i + 2], pts[link + 1], chain.lengths(), &q[i * d..(i + 1) * d], p0);
            }
            // Gradient and Hessian: central differences of the f64 value and of the gradient.
            let f = |y: &[f64], i: usize| -> (Vec<f64>, Vec<f64>) {
                let mut qi = q.clone();
                qi[i * d..(i + 1) * d].copy_from_slice(&y[..d]);
                let (mut xx, mut gg, mut hh) = (vec![0.0; 2 * n], vec![0.0; 2 * n * m], vec![0.0; 2 * n * m * m]);
                tip_second_order(&chain, &design, link, &qi, &y[d..], &mut xx, &mut gg, &mut hh).unwrap();
                (xx[2 * i..2 * i + 2].to_vec(), gg[2 * i * m..(2 * i + 2) * m].to_vec())
            };
            for i in 0..n {
                let mut y: Vec<f64> = q[i * d..(i + 1) * d].to_vec();
                y.extend_from_slice(&p0);
                // Rows: the 2 coordinates, then the 2 m gradient entries; columns: the m inputs.
                let fd = crate::fd::jacobian(|y| { let (x, gr) = f(y, i); [x, gr].concat() }, &y, 1e-6);
                for a in 0..m {
                    for c in 0..2 {
                        assert!((g[(2 * i + c) * m + a] - fd[c * m + a]).abs() < 1e-8, "grad link {link} c {c} a {a}");
                        for b in 0..m {
                            let fd2 = fd[(2 + c * m + b) * m + a];
                            assert!((h[(2 * i + c) * m * m + a * m + b] - fd2).abs() < 1e-7, "hess link {link} c {c} a {a} b {b}");
                        }
                    }
                }
            }
        }
        let (mut x, mut g, mut h) = (vec![0.0; 2], vec![0.0; 2 * m], vec![0.0; 2 * m * m]);
        assert!(tip_second_order(&chain, &design, d, &q[..d], &p0, &mut x, &mut g, &mut h).is_err());
    }
}

#[test]
fn damping_is_validated_and_kept() {
    let c = Chain::uniform_rods(vec![1.0, 0.5], vec![false, true], 1.0, 1.0).unwrap();
    assert_eq!(c.damping(), &[0.0, 0.0]);
    assert!(!c.is_damped());
    let msg = |r: crate::Result<Chain>| match r {
        Err(crate::Error::InvalidArgument(m)) => m,
        other => panic!("expected InvalidArgument, got {other:?}"),
    };
    assert!(msg(c.with_damping(&[0.1, -0.5])).contains("damping[1] = -0.5"));
    assert!(msg(c.with_damping(&[f64::NAN, 0.5])).contains("damping[0] = NaN"));
    assert!(msg(c.with_damping(&[f64::INFINITY, 0.5])).contains("damping[0] = inf"));
    assert!(msg(c.with_damping(&[0.1])).contains("damping has 1 entries, expected 2"));
    let cd = c.with_damping(&[0.1, 0.2]).unwrap();
    assert!(cd.is_damped() && cd != c);
    assert_eq!(cd.with_lengths(&[1.0, 0.7]).unwrap().damping(), &[0.1, 0.2]);
}

/// `forward_dynamics` with damping `B` is the undamped one minus `M^{-1} B v`, and the kernel
/// of the `ode` rows (`accel_t`) agrees, on random states of every test chain.
#[test]
fn damped_forward_dynamics_subtracts_the_damping_acceleration() {
    let mut rng = Rng(0x5eed_da3b);
    for (c, _) in chains() {
        let d = c.n_links();
        let b = rng.vec(d, 0.0, 2.0);
        let cd = c.with_damping(&b).unwrap();
        let n = 5;
        let (q, v, u) = (rng.vec(n * d, -2.0, 2.0), rng.vec(n * d, -2.0, 2.0), rng.vec(n * d, -1.0, 1.0));
        let (mut a0, mut a1, mut mm) = (vec![0.0; n * d], vec![0.0; n * d], vec![0.0; n * d * d]);
        forward_dynamics(&c, &q, &v, &u, &mut a0).unwrap();
        forward_dynamics(&cd, &q, &v, &u, &mut a1).unwrap();
        mass_matrix(&c, &q, &mut mm).unwrap();
        for i in 0..n {
            let bv: Vec<f64> = (0..d).map(|k| b[k] * v[i * d + k]).collect();
            let corr = crate::linalg::cholesky_solve(&mm[i * d * d..(i + 1) * d * d], d, &bv).unwrap();
            let want: Vec<f64> = (0..d).map(|k| a0[i * d + k] - corr[k]).collect();
            assert!(rel_err(&a1[i * d..(i + 1) * d], &want) < 1e-12, "{:?}", c.joints());
            let at = crate::transcription::local::accel_t(&cd, &q[i * d..(i + 1) * d], &v[i * d..(i + 1) * d], &u[i * d..(i + 1) * d], cd.lengths()).unwrap();
            assert!(rel_err(&at, &want) < 1e-11, "accel_t {:?}", c.joints());
        }
    }
}

/// Energy balance along a damped motion: `dE/dt = u . v - v^T B v`. The work is integrated as
/// an extra state of the same RK4, so both sides carry the integrator's `O(dt^4)` error only.
#[test]
fn damped_energy_balance() {
    let c = Chain::uniform_rods(vec![1.0, 0.8], vec![true, true], 1.0, 1.0).unwrap().with_damping(&[0.3, 0.5]).unwrap();
    let d = 2;
    let u_of = |t: f64| vec![0.2 * t.sin(), -0.1];
    // y = (q, v, W), W' = (u - B v) . v
    let rhs = |t: f64, y: &[f64]| -> Vec<f64> {
        let mut a = vec![0.0; d];
        let u = u_of(t);
        forward_dynamics(&c, &y[..d], &y[d..2 * d], &u, &mut a).unwrap();
        let power: f64 = (0..d).map(|k| (u[k] - c.damping()[k] * y[d + k]) * y[d + k]).sum();
        [y[d..2 * d].to_vec(), a, vec![power]].concat()
    };
    let energy_of = |y: &[f64]| {
        let mut e = [0.0];
        energy(&c, &y[..d], &y[d..2 * d], &mut e).unwrap();
        e[0]
    };
    let mut y = vec![1.0, -0.5, 0.3, 0.8, 0.0];
    let (dt, steps) = (1e-3, 3000);
    let e0 = energy_of(&y);
    for s in 0..steps {
        let t = s as f64 * dt;
        let k1 = rhs(t, &y);
        let y2: Vec<f64> = y.iter().zip(&k1).map(|(a, b)| a + 0.5 * dt * b).collect();
        let k2 = rhs(t + 0.5 * dt, &y2);
        let y3: Vec<f64> = y.iter().zip(&k2).map(|(a, b)| a + 0.5 * dt * b).collect();
        let k3 = rhs(t + 0.5 * dt, &y3);
        let y4: Vec<f64> = y.iter().zip(&k3).map(|(a, b)| a + dt * b).collect();
        let k4 = rhs(t + dt, &y4);
        y = (0..y.len()).map(|i| y[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])).collect();
    }
    let (de, work) = (energy_of(&y) - e0, y[2 * d]);
    assert!(work < -0.05, "damping should dissipate: work {work}");
    assert!((de - work).abs() < 1e-10, "E(T) - E(0) = {de} vs integral of u.v - v^T B v = {work}");
}
