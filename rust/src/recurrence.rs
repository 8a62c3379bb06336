//! Three-term recurrences of the classical orthogonal polynomials on `[-1, 1]`.
//!
//! Every family is described by its **monic** recurrence [Gautschi 2004, §1.3]
//!
//! ```text
//! pi_{-1} = 0,  pi_0 = 1,  pi_{k+1}(x) = (x - a_k) pi_k(x) - b_k pi_{k-1}(x),   k >= 0,
//! ```
//!
//! with `b_k > 0` for `k >= 1`, and the total mass `mu_0 = \int_{-1}^{1} w(x) dx` of its weight.
//! The symmetric tridiagonal Jacobi matrix `J_n` has diagonal `a_0..a_{n-1}` and off-diagonal
//! `sqrt(b_1)..sqrt(b_{n-1})`; its eigenvalues are the `n`-point Gauss nodes (Golub–Welsch).
//!
//! Families (weights on `[-1, 1]`):
//! - [`Legendre`]: `w = 1`, `a_k = 0`, `b_k = k^2 / (4k^2 - 1)`, `mu_0 = 2`.
//! - [`Chebyshev`] (first kind): `w = (1 - x^2)^{-1/2}`, `a_k = 0`, `b_1 = 1/2`, `b_k = 1/4` (k >= 2),
//!   `mu_0 = pi`.
//! - [`Jacobi`]`(alpha, beta)`: `w = (1 - x)^alpha (1 + x)^beta`, `alpha, beta > -1`,
//!   `a_k = (beta^2 - alpha^2) / ((2k+alpha+beta)(2k+alpha+beta+2))`,
//!   `b_k = 4k(k+alpha)(k+beta)(k+alpha+beta) / ((2k+alpha+beta)^2 (2k+alpha+beta+1)(2k+alpha+beta-1))`,
//!   `mu_0 = 2^(alpha+beta+1) Gamma(alpha+1) Gamma(beta+1) / Gamma(alpha+beta+2)`
//!   [Gautschi 2004, Table 1.1; Abramowitz & Stegun 22.7.1].
//!
//! Evaluation ([`orthonormal`]) uses the **orthonormal** polynomials
//! `p_k = pi_k / sqrt(b_0 b_1 ... b_k)` (with `b_0 = mu_0`), i.e. `\int p_j p_k w = delta_jk`,
//! computed by the forward recurrence `sqrt(b_{k+1}) p_{k+1} = (x - a_k) p_k - sqrt(b_k) p_{k-1}`,
//! which is stable on `[-1, 1]` and never overflows for moderate degree (`|p_k| = O(k^{max(alpha,beta)+1/2})`).
//! [`legendre`] evaluates the standard Legendre `P_k` (`P_k(1) = 1`).
//!
//! References: W. Gautschi, *Orthogonal Polynomials: Computation and Approximation*, OUP 2004;
//! G. H. Golub and J. H. Welsch, Math. Comp. 23 (1969) 221–230.

use crate::error::Result;
use crate::invalid;
use crate::linalg::Mat;

/// Which family a recurrence belongs to (used to dispatch to closed forms).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Family {
    Legendre,
    Chebyshev,
    Jacobi { alpha: f64, beta: f64 },
}

impl Family {
    /// The valid family names.
    pub const NAMES: [&'static str; 3] = ["legendre", "chebyshev", "jacobi"];

    /// Parses `"legendre" | "chebyshev" | "jacobi"`; `alpha`, `beta` are used for `"jacobi"` only
    /// and must be 0 otherwise (the error names the value).
    pub fn parse(name: &str, alpha: f64, beta: f64) -> Result<Family> {
        match name {
            "legendre" | "chebyshev" => {
                if alpha != 0.0 || beta != 0.0 {
                    return invalid!(
                        "alpha = {alpha}, beta = {beta}: alpha and beta apply only to family \"jacobi\" (got family {name:?})"
                    );
                }
                Ok(if name == "legendre" { Family::Legendre } else { Family::Chebyshev })
            }
            "jacobi" => {
                let j = Jacobi::new(alpha, beta)?;
                Ok(Family::Jacobi { alpha: j.alpha, beta: j.beta })
            }
            _ => invalid!("unknown family {name:?}; valid families are {:?}", Family::NAMES),
        }
    }

    fn jacobi(&self) -> Jacobi {
        match *self {
            Family::Jacobi { alpha, beta } => Jacobi { alpha, beta },
            _ => unreachable!(),
        }
    }
}

/// A three-term recurrence with its weight's mass; see the module documentation.
pub trait Recurrence: Sync {
    /// Monic diagonal coefficient `a_k`, `k >= 0`.
    fn a(&self, k: usize) -> f64;
    /// Monic off-diagonal coefficient `b_k`, `k >= 1` (`b(0)` returns `mu_0`).
    fn b(&self, k: usize) -> f64;
    /// `mu_0 = \int w`.
    fn mu0(&self) -> f64;
    /// The family (for closed forms and symmetry).
    fn family(&self) -> Family;
    /// `w(-x) = w(x)`: then `a_k = 0` and the rules are symmetric.
    fn is_symmetric(&self) -> bool {
        match self.family() {
            Family::Legendre | Family::Chebyshev => true,
            Family::Jacobi { alpha, beta } => alpha == beta,
        }
    }
}

/// Legendre polynomials, weight 1 on `[-1, 1]`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Legendre;

/// Chebyshev polynomials of the first kind, weight `(1 - x^2)^{-1/2}`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Chebyshev;

/// Jacobi polynomials, weight `(1 - x)^alpha (1 + x)^beta`; build with [`Jacobi::new`].
#[derive(Clone, Copy, Debug)]
pub struct Jacobi {
    alpha: f64,
    beta: f64,
}

impl Jacobi {
    /// Validated constructor: `alpha`, `beta` finite and `> -1` (the weight must be integrable).
    pub fn new(alpha: f64, beta: f64) -> Result<Jacobi> {
        for (name, v) in [("alpha", alpha), ("beta", beta)] {
            if !v.is_finite() || !(v > -1.0) {
                return invalid!("Jacobi {name} = {v}: must be finite and > -1");
            }
        }
        Ok(Jacobi { alpha, beta })
    }
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    pub fn beta(&self) -> f64 {
        self.beta
    }
}

impl Recurrence for Legendre {
    fn a(&self, _k: usize) -> f64 {
        0.0
    }
    fn b(&self, k: usize) -> f64 {
        if k == 0 {
            return 2.0;
        }
        let k = k as f64;
        k * k / (4.0 * k * k - 1.0)
    }
    fn mu0(&self) -> f64 {
        2.0
    }
    fn family(&self) -> Family {
        Family::Legendre
    }
}

impl Recurrence for Chebyshev {
    fn a(&self, _k: usize) -> f64 {
        0.0
    }
    fn b(&self, k: usize) -> f64 {
        match k {
            0 => std::f64::consts::PI,
            1 => 0.5,
            _ => 0.25,
        }
    }
    fn mu0(&self) -> f64 {
        std::f64::consts::PI
    }
    fn family(&self) -> Family {
        Family::Chebyshev
    }
}

impl Recurrence for Jacobi {
    fn a(&self, k: usize) -> f64 {
        let (al, be) = (self.alpha, self.beta);
        if k == 0 {
            return (be - al) / (al + be + 2.0);
        }
        let s = 2.0 * k as f64 + al + be;
        (be - al) * (be + al) / (s * (s + 2.0))
    }
    fn b(&self, k: usize) -> f64 {
        let (al, be) = (self.alpha, self.beta);
        match k {
            0 => self.mu0(),
            // k = 1 with the factor (1 + alpha + beta) cancelled (it vanishes when alpha + beta = -1).
            1 => 4.0 * (1.0 + al) * (1.0 + be) / ((2.0 + al + be).powi(2) * (3.0 + al + be)),
            _ => {
                let kf = k as f64;
                let s = 2.0 * kf + al + be;
                4.0 * kf * (kf + al) * (kf + be) * (kf + al + be) / (s * s * (s + 1.0) * (s - 1.0))
            }
        }
    }
    fn mu0(&self) -> f64 {
        jacobi_mu0(self.alpha, self.beta)
    }
    fn family(&self) -> Family {
        Family::Jacobi { alpha: self.alpha, beta: self.beta }
    }
}

impl Recurrence for Family {
    fn a(&self, k: usize) -> f64 {
        match self {
            Family::Legendre => Legendre.a(k),
            Family::Chebyshev => Chebyshev.a(k),
            Family::Jacobi { .. } => self.jacobi().a(k),
        }
    }
    fn b(&self, k: usize) -> f64 {
        match self {
            Family::Legendre => Legendre.b(k),
            Family::Chebyshev => Chebyshev.b(k),
            Family::Jacobi { .. } => self.jacobi().b(k),
        }
    }
    fn mu0(&self) -> f64 {
        match self {
            Family::Legendre => 2.0,
            Family::Chebyshev => std::f64::consts::PI,
            Family::Jacobi { alpha, beta } => jacobi_mu0(*alpha, *beta),
        }
    }
    fn family(&self) -> Family {
        *self
    }
}

/// `mu_0 = 2^(a+b+1) Gamma(a+1) Gamma(b+1) / Gamma(a+b+2)` for the Jacobi weight.
/// For `a + b + 2 <= 40` the Gammas come from [`gamma`] (relative error a few ulps); beyond, from
/// [`ln_gamma`] with one `exp` of the combined logarithm. Closed forms where the Gammas are
/// elementary: `a = b = 0` gives 2, `a = b = -1/2` gives `pi`.
pub fn jacobi_mu0(a: f64, b: f64) -> f64 {
    if a == 0.0 && b == 0.0 {
        return 2.0;
    }
    if a == -0.5 && b == -0.5 {
        return std::f64::consts::PI;
    }
    if a + b + 2.0 <= 40.0 {
        return (a + b + 1.0).exp2() * (gamma(a + 1.0) / gamma(a + b + 2.0)) * gamma(b + 1.0);
    }
    ((a + b + 1.0) * std::f64::consts::LN_2 + ln_gamma(a + 1.0) + ln_gamma(b + 1.0) - ln_gamma(a + b + 2.0))
        .exp()
}

/// `Gamma(x)` for `0 < x <= 40`: reduced to `Gamma(1 + t)`, `t in [-1/2, 1/2)`, by the
/// functional equation, then `1 / Gamma(1 + t) = sum_k d_k t^k` (Taylor series, coefficients
/// from mpmath at 40 digits; A&S 6.1.34 gives the same numbers for `1/Gamma(z)`). Relative error
/// a few ulps (each reduction step adds one rounding).
pub fn gamma(x: f64) -> f64 {
    assert!(x > 0.0 && x <= 40.0, "gamma: x = {x} outside (0, 40]");
    const D: [f64; 22] = [
        1.0,
        0.577_215_664_901_532_860_606_5,
        -0.655_878_071_520_253_881_077,
        -0.042_002_635_034_095_235_529,
        0.166_538_611_382_291_489_501_7,
        -0.042_197_734_555_544_336_748_21,
        -0.009_621_971_527_876_973_562_115,
        0.007_218_943_246_663_099_542_395,
        -0.001_165_167_591_859_065_112_114,
        -0.000_215_241_674_114_950_972_815_7,
        0.000_128_050_282_388_116_186_153_2,
        -0.000_020_134_854_780_788_238_655_69,
        -0.000_001_250_493_482_142_670_657_345,
        0.000_001_133_027_231_981_695_882_374,
        -0.000_000_205_633_841_697_760_710_345,
        0.000_000_006_116_095_104_481_415_817_862,
        0.000_000_005_002_007_644_469_222_930_056,
        -0.000_000_001_181_274_570_487_020_144_588,
        0.000_000_000_104_342_671_169_110_051_049_2,
        0.000_000_000_007_782_263_439_905_071_254_05,
        -0.000_000_000_003_696_805_618_642_205_708_188,
        0.000_000_000_000_510_037_028_745_447_597_901_5,
    ];
    // x = 1 + t + m with integer m (possibly negative: x < 1/2 gives m = -1).
    let m = (x - 0.5).floor();
    let t = x - 1.0 - m; // exact for the magnitudes here (Sterbenz / integer shifts)
    let mut rg = 0.0;
    for d in D.iter().rev() {
        rg = rg * t + d;
    }
    let mut g = 1.0 / rg; // Gamma(1 + t)
    if m < 0.0 {
        g /= x; // Gamma(x) = Gamma(x + 1) / x
    } else {
        let mut z = 1.0 + t;
        for _ in 0..m as usize {
            g *= z;
            z += 1.0;
        }
    }
    g
}

/// `ln Gamma(x)` for `x > 0`: the Stirling series with Bernoulli terms through `B_16`, applied at
/// `x + k >= 12` after the upward shift `ln Gamma(x) = ln Gamma(x + k) - ln(x (x+1) ... (x+k-1))`
/// [Abramowitz & Stegun 6.1.40]. The truncation error at 12 is below `1e-19`; the result has an
/// absolute error of a few ulps of `ln Gamma(x + k)` (~ 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    assert!(x > 0.0, "ln_gamma: x = {x} must be > 0");
    let mut z = x;
    let mut prod = 1.0;
    while z < 12.0 {
        prod *= z;
        z += 1.0;
    }
    // B_{2k} / (2k (2k-1)) for k = 1..8.
    const C: [f64; 8] = [
        1.0 / 12.0,
        -1.0 / 360.0,
        1.0 / 1260.0,
        -1.0 / 1680.0,
        1.0 / 1188.0,
        -691.0 / 360360.0,
        1.0 / 156.0,
        -3617.0 / 122400.0,
    ];
    let zi = 1.0 / z;
    let zi2 = zi * zi;
    let mut series = 0.0;
    for c in C.iter().rev() {
        series = series * zi2 + c;
    }
    series *= zi;
    const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;
    (z - 0.5) * z.ln() - z + HALF_LN_2PI + series - prod.ln()
}

/// Values and first derivatives of the orthonormal polynomials `p_0..p_{n-1}` at every point of
/// `x` (see the module documentation): returns `(P, dP)` with `P[(i, k)] = p_k(x_i)`.
pub fn orthonormal(rec: &impl Recurrence, n: usize, x: &[f64]) -> (Mat, Mat) {
    let mut p = Mat::zeros(x.len(), n);
    let mut dp = Mat::zeros(x.len(), n);
    if n == 0 {
        return (p, dp);
    }
    let sb: Vec<f64> = (0..=n).map(|k| rec.b(k).sqrt()).collect();
    let a: Vec<f64> = (0..n).map(|k| rec.a(k)).collect();
    for (i, &xi) in x.iter().enumerate() {
        let (pr, dr) = (p.row_mut(i), &mut dp.data[i * n..(i + 1) * n]);
        let (mut p0, mut p1) = (0.0, 1.0 / sb[0]);
        let (mut d0, mut d1) = (0.0, 0.0);
        pr[0] = p1;
        dr[0] = 0.0;
        for k in 0..n - 1 {
            let p2 = ((xi - a[k]) * p1 - sb[k] * p0) / sb[k + 1];
            let d2 = ((xi - a[k]) * d1 + p1 - sb[k] * d0) / sb[k + 1];
            // sb[0] multiplies p_{-1} = 0, so its value (sqrt(mu_0)) does not matter.
            p0 = p1;
            p1 = p2;
            d0 = d1;
            d1 = d2;
            pr[k + 1] = p1;
            dr[k + 1] = d1;
        }
    }
    (p, dp)
}

/// The standard Legendre polynomials at `x`: `(P_n(x), P_{n-1}(x), P_{n-2}(x))` by Bonnet's
/// recurrence `(k+1) P_{k+1} = (2k+1) x P_k - k P_{k-1}` (A&S 22.7.10); `P_{-1} = 0`.
/// For `|x| > 1/2` it runs Reinsch's difference form at `t = |x|` (stable near the endpoints,
/// where the plain recurrence loses accuracy to cancellation), with `y = t - 1` exact:
/// `(k+1)(P_{k+1} - P_k) = (2k+1) y P_k + k (P_k - P_{k-1})`, and `P_k(-t) = (-1)^k P_k(t)`.
pub fn legendre(n: usize, x: f64) -> (f64, f64, f64) {
    if x.abs() <= 0.5 {
        let (mut pm2, mut pm1, mut p) = (0.0, 0.0, 1.0);
        for k in 0..n {
            let kf = k as f64;
            let next = ((2.0 * kf + 1.0) * x * p - kf * pm1) / (kf + 1.0);
            pm2 = pm1;
            pm1 = p;
            p = next;
        }
        return (p, pm1, pm2);
    }
    let y = x.abs() - 1.0;
    let (mut pm2, mut pm1, mut p, mut d) = (0.0, 0.0, 1.0, 0.0);
    for k in 0..n {
        let kf = k as f64;
        d = ((2.0 * kf + 1.0) * y * p + kf * d) / (kf + 1.0);
        pm2 = pm1;
        pm1 = p;
        p += d;
    }
    if x < 0.0 {
        let s = if n.is_multiple_of(2) { 1.0 } else { -1.0 };
        (s * p, -s * pm1, s * pm2)
    } else {
        (p, pm1, pm2)
    }
}

/// Closed-form squared ratios of consecutive orthonormal endpoint values,
/// `t_k^2 = (p_k(x0) / p_{k-1}(x0))^2` (`k >= 1`, `x0 = +-1`), for the Jacobi family (Legendre and
/// Chebyshev are the cases `alpha = beta = 0` and `alpha = beta = -1/2`), in double-double
/// arithmetic (relative error ~1e-30); the sign of `t_k` is that of `x0`.
///
/// From `P_k^(a,b)(1) = (a+1)_k / k!` and `h_k = 2^(a+b+1) Gamma(k+a+1) Gamma(k+b+1) /
/// ((2k+a+b+1) Gamma(k+a+b+1) k!)` [Szego 1975, (4.1.1), (4.3.3); A&S 22.2.1, 22.4.1]:
/// `t_k^2 = (k+a)(k+a+b)(2k+a+b+1) / (k (k+b)(2k+a+b-1))` at `x0 = 1`
/// (for `k = 1`, with the factor `1+a+b` cancelled: `(1+a)(3+a+b)/(1+b)`); at `x0 = -1` swap
/// `a` and `b` (`P_k^(a,b)(-1) = (-1)^k (b+1)_k / k!`).
/// The plain recurrence at `x0` would instead suffer a cancellation that grows with `k`
/// (`p_k(1)` varies slowly in `k`), and a product of double-precision ratios accumulates the
/// correlated roundings of `k + b` (the same bits of `b` are rounded away for every `k` in a binade).
pub fn endpoint_ratio_sq(rec: &impl Recurrence, k: usize, x0: f64) -> Dd {
    assert!(k >= 1 && (x0 == 1.0 || x0 == -1.0), "endpoint_ratio_sq: k = {k}, x0 = {x0}");
    let (al, be) = match rec.family() {
        Family::Legendre => (0.0, 0.0),
        Family::Chebyshev => (-0.5, -0.5),
        Family::Jacobi { alpha, beta } => (alpha, beta),
    };
    let (a, b) = if x0 > 0.0 { (al, be) } else { (be, al) };
    let ab = Dd::sum(a, b);
    let kf = k as f64;
    if k == 1 {
        return Dd::sum(1.0, a).mul(ab.add_f(3.0)).div(Dd::sum(1.0, b));
    }
    let num = Dd::sum(kf, a).mul(ab.add_f(kf)).mul(ab.add_f(2.0 * kf + 1.0));
    let den = Dd::sum(kf, b).mul(ab.add_f(2.0 * kf - 1.0)).mul_f(kf);
    num.div(den)
}

/// A double-double number `hi + lo` (`|lo| <= ulp(hi)/2`) for the few endpoint constants that
/// must be exact to ~1e-30 [Dekker 1971; Hida, Li & Bailey, QD library]: sums by TwoSum,
/// products by FMA.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dd {
    pub hi: f64,
    pub lo: f64,
}

impl Dd {
    /// The exact sum `a + b` (TwoSum).
    pub fn sum(a: f64, b: f64) -> Dd {
        let s = a + b;
        let bb = s - a;
        Dd::norm(s, (a - (s - bb)) + (b - bb))
    }
    fn norm(hi: f64, lo: f64) -> Dd {
        let s = hi + lo;
        Dd { hi: s, lo: lo - (s - hi) }
    }
    pub fn add_f(self, b: f64) -> Dd {
        let s = Dd::sum(self.hi, b);
        Dd::norm(s.hi, s.lo + self.lo)
    }
    pub fn mul_f(self, b: f64) -> Dd {
        let p = self.hi * b;
        Dd::norm(p, self.hi.mul_add(b, -p) + self.lo * b)
    }
    pub fn mul(self, o: Dd) -> Dd {
        let p = self.hi * o.hi;
        Dd::norm(p, self.hi.mul_add(o.hi, -p) + (self.hi * o.lo + self.lo * o.hi))
    }
    pub fn div(self, o: Dd) -> Dd {
        let q1 = self.hi / o.hi;
        let r = self.add_dd(o.mul_f(-q1));
        let q2 = r.hi / o.hi;
        Dd::sum(q1, q2)
    }
    pub fn add_dd(self, o: Dd) -> Dd {
        let s = Dd::sum(self.hi, o.hi);
        Dd::norm(s.hi, s.lo + self.lo + o.lo)
    }
    /// `sqrt` by one Newton step from the double square root.
    pub fn sqrt(self) -> Dd {
        let r = self.hi.sqrt();
        let e = self.add_dd(Dd { hi: -r * r, lo: -r.mul_add(r, -r * r) });
        Dd::sum(r, e.hi / (2.0 * r))
    }
    pub fn to_f64(self) -> f64 {
        self.hi + self.lo
    }
}

/// The coefficients of the anchored recurrence of [`orthonormal_near_end`] at `x0 = +-1` for
/// degrees `0..n-1`: computed once per endpoint (O(n)), then each evaluation is O(n).
pub(crate) struct EndTable {
    /// `x0 = +-1`.
    pub x0: f64,
    /// `1 / (sqrt(b_{k+1}) t_{k+1})`, `k = 0..n-2`.
    c1: Vec<f64>,
    /// `sqrt(b_k) / t_k`, `k = 0..n-2` (`c2[0] = 0`: it multiplies `e_0 = 0`).
    c2: Vec<f64>,
    /// `rho_k = p_k(x0)`, `k = 0..n-1`.
    pub rho: Vec<f64>,
}

impl EndTable {
    pub fn new(rec: &impl Recurrence, n: usize, x0: f64) -> EndTable {
        let m = n.saturating_sub(1);
        let mut c1 = Vec::with_capacity(m);
        let mut c2 = Vec::with_capacity(m);
        let mut rho = Vec::with_capacity(n);
        // rho_k^2 = (1/mu_0) prod t_i^2 in double-double; t_k, rho_k rounded once from it.
        let mut rho2 = Dd { hi: 1.0, lo: 0.0 }.div(Dd { hi: rec.mu0(), lo: 0.0 });
        rho.push(rho2.sqrt().to_f64());
        let mut t_prev = 1.0;
        for k in 0..m {
            let t2 = endpoint_ratio_sq(rec, k + 1, x0);
            let t = t2.sqrt().to_f64().copysign(x0);
            c1.push(1.0 / (rec.b(k + 1).sqrt() * t));
            c2.push(if k == 0 { 0.0 } else { rec.b(k).sqrt() / t_prev });
            rho2 = rho2.mul(t2);
            rho.push(rho2.sqrt().to_f64().copysign(rho[k] * x0));
            t_prev = t;
        }
        EndTable { x0, c1, c2, rho }
    }
}

/// Orthonormal values and derivatives at `x = x0 + y` near an endpoint `x0 = +-1`, by the
/// anchored difference recurrence (a Reinsch-type modification): with `rho_k = p_k(x0)`,
/// `t_k = rho_k / rho_{k-1}` (closed form, [`endpoint_ratio`]), `p_k = rho_k u_k`,
/// `e_k = u_k - u_{k-1}`:
/// `e_{k+1} = (y u_k + sqrt(b_k) e_k / t_k) / (sqrt(b_{k+1}) t_{k+1})`, `u_0 = 1`, `e_0 = 0`
/// (and the same differentiated in `y`). The offset `y` is passed directly, so a node at
/// `x0 + y` is resolved to the relative accuracy of `y`, not to the ulp of `x`: near the end,
/// every term is proportional to `y` and no cancellation occurs.
/// Calls `visit(k, p_k, p_k')` for `k = 0..n-1`.
pub(crate) fn orthonormal_near_end(table: &EndTable, n: usize, y: f64, mut visit: impl FnMut(usize, f64, f64)) {
    let (mut u, mut e, mut du, mut de) = (1.0, 0.0, 0.0, 0.0);
    visit(0, table.rho[0], 0.0);
    for k in 0..n.saturating_sub(1) {
        let (c1, c2) = (table.c1[k], table.c2[k]);
        let e_next = (y * u + c2 * e) * c1;
        let de_next = (u + y * du + c2 * de) * c1;
        u += e_next;
        du += de_next;
        e = e_next;
        de = de_next;
        visit(k + 1, table.rho[k + 1] * u, table.rho[k + 1] * du);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `\int_{-1}^{1} (1-x)^a (1+x)^b f(x) dx` by tanh-sinh quadrature (independent of the
    /// recurrences under test; handles the endpoint singularities).
    fn integrate_jacobi(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
        // Simple and robust: tanh-sinh quadrature.
        let h = 1.0 / 64.0;
        let mut sum = 0.0;
        let mut k = -(6.0 / h) as i64;
        while (k as f64) * h <= 6.0 {
            let t = k as f64 * h;
            let u = std::f64::consts::FRAC_PI_2 * t.sinh();
            let x = u.tanh();
            let w = std::f64::consts::FRAC_PI_2 * t.cosh() / u.cosh().powi(2);
            // 1 - x and 1 + x computed accurately
            let one_m = 1.0 / (u.exp() * u.cosh());
            let one_p = 1.0 / ((-u).exp() * u.cosh());
            if one_m > 0.0 && one_p > 0.0 {
                sum += h * w * one_m.powf(a) * one_p.powf(b) * f(x);
            }
            k += 1;
        }
        sum
    }

    #[test]
    fn ln_gamma_matches_known_values() {
        // mpmath.loggamma at 30 digits
        let cases = [
            (0.5, 0.572_364_942_924_700_087_071_713_675_677),
            (1.0, 0.0),
            (1.5, -0.120_782_237_635_245_222_345_518_445_782),
            (0.7, 0.260_867_246_531_666_568_565_662_013_035),
            (2.2, 0.096_947_466_790_638_873_177_952_085_434_7),
            (10.0, 12.801_827_480_081_469_611_207_717_874_6),
            (37.25, 96.619_884_588_278_101_178_988_131_630_4),
        ];
        for (x, v) in cases {
            let got = ln_gamma(x);
            assert!((got - v).abs() <= 8e-15 * v.abs().max(1.0), "ln_gamma({x}) = {got}, want {v}");
        }
    }

    #[test]
    fn gamma_matches_known_values() {
        // mpmath.gamma at 30 digits, and closed forms
        let pi = std::f64::consts::PI;
        let cases = [
            (0.5, pi.sqrt()),
            (1.5, pi.sqrt() / 2.0),
            (0.7, 1.298_055_332_647_557_856_009_717_713_73),
            (0.2, 4.590_843_711_998_802_783_629_778_695_01),
            (2.2, 1.101_802_490_879_712_839_297_948_095_22),
            (6.0, 120.0),
            (17.3, 4.864_762_854_615_696_534_731_866_036_95e13),
        ];
        for (x, v) in cases {
            let got = gamma(x);
            assert!(((got - v) / v).abs() <= 1.5e-15, "gamma({x}) = {got:e}, want {v:e}");
        }
    }

    #[test]
    fn jacobi_validation_names_the_value() {
        for (a, b, bad) in [(-1.0, 0.0, "alpha = -1"), (0.0, f64::NAN, "beta = NaN"), (0.0, -3.5, "beta = -3.5")] {
            let e = Jacobi::new(a, b).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
        let e = Family::parse("hermite", 0.0, 0.0).unwrap_err().to_string();
        assert!(e.contains("hermite") && e.contains("legendre") && e.contains("jacobi"), "{e}");
        assert!(Family::parse("legendre", 0.5, 0.0).is_err());
    }

    #[test]
    fn jacobi_reduces_to_legendre_and_chebyshev() {
        let j = Jacobi::new(0.0, 0.0).unwrap();
        let c = Jacobi::new(-0.5, -0.5).unwrap();
        for k in 0..40 {
            assert!((j.a(k) - Legendre.a(k)).abs() < 1e-16);
            assert!((j.b(k) - Legendre.b(k)).abs() < 1e-15, "{k}");
            assert!((c.a(k) - Chebyshev.a(k)).abs() < 1e-16);
            assert!((c.b(k) - Chebyshev.b(k)).abs() < 1e-15, "{k}");
        }
    }

    #[test]
    fn jacobi_mu0_matches_mpmath() {
        // mpmath: 2**(a+b+1)*gamma(a+1)*gamma(b+1)/gamma(a+b+2), 30 digits
        let cases = [
            (0.5, -0.3, 2.398_669_380_417_820_808_604_409_582_17),
            (1.0, 1.0, 4.0 / 3.0),
            (2.5, 0.0, 8.0 * std::f64::consts::SQRT_2 / 3.5),
            (-0.9, 3.0, 71.840_701_301_134_037_794_242_755_976_4),
        ];
        for (a, b, v) in cases {
            let got = jacobi_mu0(a, b);
            assert!(((got - v) / v).abs() < 2e-15, "mu0({a},{b}) = {got:e}, want {v:e}, rel {:e}", (got - v) / v);
        }
    }

    #[test]
    fn orthonormal_polynomials_are_orthonormal() {
        // Jacobi(0.5, -0.3): integrate p_j p_k w by tanh-sinh (independent of the recurrence).
        let j = Jacobi::new(0.5, -0.3).unwrap();
        let n = 6;
        let gram = |jj: usize, kk: usize| {
            integrate_jacobi(0.5, -0.3, |x| {
                let (p, _) = orthonormal(&j, n, &[x]);
                p.get(0, jj) * p.get(0, kk)
            })
        };
        for jj in 0..n {
            for kk in 0..=jj {
                let g = gram(jj, kk);
                let want = if jj == kk { 1.0 } else { 0.0 };
                assert!((g - want).abs() < 1e-10, "<p{jj},p{kk}> = {g}");
            }
        }
        // Derivatives against central differences.
        let (_, d) = orthonormal(&j, n, &[0.3]);
        let fd = crate::fd::jacobian(|x| (0..n).map(|k| orthonormal(&j, n, x).0.get(0, k)).collect(), &[0.3], 1e-6);
        for k in 0..n {
            assert!((fd[k] - d.get(0, k)).abs() < 1e-7, "{k}: {} vs {}", fd[k], d.get(0, k));
        }
    }

    #[test]
    fn legendre_standard_values() {
        // P_5(x) = (63x^5 - 70x^3 + 15x)/8
        let x: f64 = 0.37;
        let (p5, p4, p3) = legendre(5, x);
        assert!((p5 - (63.0 * x.powi(5) - 70.0 * x.powi(3) + 15.0 * x) / 8.0).abs() < 1e-15);
        assert!((p4 - (35.0 * x.powi(4) - 30.0 * x * x + 3.0) / 8.0).abs() < 1e-15);
        assert!((p3 - (5.0 * x.powi(3) - 3.0 * x) / 2.0).abs() < 1e-15);
        assert_eq!(legendre(1000, 1.0).0, 1.0);
        // Near and beyond |x| = 1/2 both branches agree with the closed form, with parity.
        for x in [0.6f64, -0.6, 0.999, -0.999] {
            let (p5, p4, p3) = legendre(5, x);
            assert!((p5 - (63.0 * x.powi(5) - 70.0 * x.powi(3) + 15.0 * x) / 8.0).abs() < 1e-15, "{x}");
            assert!((p4 - (35.0 * x.powi(4) - 30.0 * x * x + 3.0) / 8.0).abs() < 1e-15, "{x}");
            assert!((p3 - (5.0 * x.powi(3) - 3.0 * x) / 2.0).abs() < 1e-15, "{x}");
        }
    }

    #[test]
    fn endpoint_ratios_match_closed_forms() {
        // Legendre: p_k(1)^2 = (2k+1)/2. Chebyshev: p_k(+-1)^2 = 2/pi (k >= 1).
        let t = EndTable::new(&Legendre, 300, 1.0);
        for k in 0..300 {
            let want = ((2.0 * k as f64 + 1.0) / 2.0).sqrt();
            assert!((t.rho[k] - want).abs() <= f64::EPSILON * want, "{k}");
        }
        let t = EndTable::new(&Chebyshev, 50, -1.0);
        for k in 1..50 {
            let want = (2.0 / std::f64::consts::PI).sqrt() * if k % 2 == 0 { 1.0 } else { -1.0 };
            assert!((t.rho[k] - want).abs() <= f64::EPSILON, "{k}: {}", t.rho[k]);
        }
        // Jacobi(0.5, -0.3) at both ends: p_k(+-1)^2 = P_k(+-1)^2 / h_k with Gamma closed forms
        // (A&S 22.2.1, 22.4.1), evaluated via `gamma` (k small enough for its range).
        let (a, b) = (0.5, -0.3);
        let j = Jacobi::new(a, b).unwrap();
        for (x0, (aa, _bb)) in [(1.0, (a, b)), (-1.0, (b, a))] {
            let t = EndTable::new(&j, 30, x0);
            for k in 0..30usize {
                let kf = k as f64;
                let pk1 = gamma(kf + aa + 1.0) / (gamma(aa + 1.0) * gamma(kf + 1.0));
                let h = (a + b + 1.0).exp2() / (2.0 * kf + a + b + 1.0) * gamma(kf + a + 1.0) * gamma(kf + b + 1.0)
                    / (gamma(kf + a + b + 1.0) * gamma(kf + 1.0));
                let want = pk1 / h.sqrt() * if x0 < 0.0 && k % 2 == 1 { -1.0 } else { 1.0 };
                assert!((t.rho[k] - want).abs() < 2e-14 * want.abs(), "x0={x0} k={k}: {} vs {want}", t.rho[k]);
            }
        }
        // Double-double: (1/3)^2 * 9 = 1 to ~1e-32, sqrt(2)^2 = 2.
        let third = Dd { hi: 1.0, lo: 0.0 }.div(Dd { hi: 3.0, lo: 0.0 });
        let one = third.mul(third).mul_f(9.0).add_f(-1.0);
        assert!(one.to_f64().abs() < 1e-31, "{one:?}");
        let r2 = Dd { hi: 2.0, lo: 0.0 }.sqrt();
        assert!(r2.mul(r2).add_f(-2.0).to_f64().abs() < 1e-31);
    }

    #[test]
    fn anchored_recurrence_matches_plain_one() {
        let j = Jacobi::new(0.5, -0.3).unwrap();
        for (x0, x) in [(1.0, 0.93), (-1.0, -0.81), (1.0, 1.0)] {
            let (p, d) = orthonormal(&j, 12, &[x]);
            let table = EndTable::new(&j, 12, x0);
            orthonormal_near_end(&table, 12, x - x0, |k, pk, dk| {
                assert!((pk - p.get(0, k)).abs() < 1e-13 * pk.abs().max(1.0), "{k}: {pk} vs {}", p.get(0, k));
                assert!((dk - d.get(0, k)).abs() < 1e-12 * dk.abs().max(1.0), "{k}: {dk} vs {}", d.get(0, k));
            });
        }
    }
}
