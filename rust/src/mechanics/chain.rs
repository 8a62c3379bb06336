//! Planar serial chains of rigid links with revolute (R) and prismatic (P) joints.
//!
//! # Conventions (see `docs/problems.md` of the project)
//! Every link carries a frame whose absolute angle `phi_i` is the sum of the revolute joint
//! angles up to and including joint `i` (prismatic joints add no angle). In a frame of angle
//! `phi` the *link direction* is `e(phi) = (sin phi, -cos phi)` (straight down at `phi = 0`)
//! and the *slide direction* is `a(phi) = (cos phi, sin phi)` (horizontal `+x` at `phi = 0`).
//!
//! - Revolute joint `i`: `q_i = theta_i`; `theta_1` is link 1's absolute angle from the downward
//!   vertical at the fixed pivot, later `theta_i` are relative angles, `phi_i = phi_{i-1} + theta_i`.
//! - Prismatic joint `i`: `q_i = s_i` is a displacement along `a(phi_{i-1})`, i.e. along the
//!   horizontal `x` axis for the base joint; `phi_i = phi_{i-1}`. Its link is a *carriage*: it
//!   does not rotate relative to the previous frame (the base carriage does not rotate at all).
//!   `"P"` is a cart on a horizontal rail; `"PR"` the cart-pole; `"PRR"` a cart carrying a double
//!   pendulum whose `theta` angles are measured from the downward vertical, as for `"RR"`.
//!
//! Joint `i` sits at `r_i` (the fixed pivot at the origin, moved by `s_i a(phi_{i-1})` when the
//! joint is prismatic); link `i` extends from `r_i` by `l_i e(phi_i)` to the next joint, its centre
//! of mass is at `c_i = r_i + com_i e(phi_i)`. A carriage usually has `l_i = 0` and `com_i = 0`
//! (a point mass at the joint), but need not.
//!
//! Lagrangian: `L = T - V` with
//! `T = sum_i (1/2) m_i |dc_i/dt|^2 + (1/2) I_i (dphi_i/dt)^2`, `V = sum_i m_i g y(c_i)`,
//! gravity `g` along `-y`. The positions and velocities are accumulated along the chain, so one
//! evaluation costs `O(n)` operations and one `sin_cos` per revolute joint.
//!
//! Uniform-rod mode ([`Chain::uniform_rods`]): `m_i = rho l_i`, `com_i = l_i / 2`,
//! `I_i = m_i l_i^2 / 12`, and these *follow the lengths* inside [`Chain::lagrangian_t`], so that
//! derivatives with respect to design lengths include the mass and inertia dependence.
//! General mode ([`Chain::new`]): masses, centres of mass and inertias are fixed numbers.
//!
//! Viscous joint damping ([`Chain::with_damping`], default none): joint `i` feels the
//! non-conservative generalized force `-b_i q_i'` (`b_i >= 0`) beside the control, so the
//! Lagrange–d'Alembert equations read `d/dt L_v - L_q = u - B v`, `B = diag(b)`
//! (docs/theory.md §4, "Damping"). It is not part of `L`: the transcriptions add `-B v` where
//! they add `u`.

use crate::error::{check_finite, Result};
use crate::invalid;
use num_dual::DualNum;

/// The kind of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Joint {
    /// Rotation by `q_i` (radians) about the joint.
    Revolute,
    /// Translation by `q_i` along the slide direction `a(phi_{i-1})`.
    Prismatic,
}

impl Joint {
    /// `'R'` or `'P'`.
    pub fn letter(self) -> char {
        match self {
            Joint::Revolute => 'R',
            Joint::Prismatic => 'P',
        }
    }

    /// Parses a string of `R`/`P` letters (case-insensitive); the error names the bad letter.
    pub fn parse(types: &str) -> Result<Vec<Joint>> {
        types
            .chars()
            .enumerate()
            .map(|(i, c)| match c.to_ascii_uppercase() {
                'R' => Ok(Joint::Revolute),
                'P' => Ok(Joint::Prismatic),
                _ => invalid!("joint_types[{i}] = {c:?} is not a joint type (use 'R' or 'P')"),
            })
            .collect()
    }
}

/// How masses, centres of mass and inertias are obtained.
#[derive(Clone, Debug, PartialEq)]
enum Inertial {
    /// Uniform slender rods of linear density `rho`: all follow the lengths.
    Rods { density: f64 },
    /// Fixed values.
    General { masses: Vec<f64>, com: Vec<f64>, inertia: Vec<f64> },
}

/// A planar serial chain (see the module documentation for every convention).
#[derive(Clone, Debug, PartialEq)]
pub struct Chain {
    lengths: Vec<f64>,
    joints: Vec<Joint>,
    actuated: Vec<bool>,
    gravity: f64,
    inertial: Inertial,
    /// Viscous damping `b_i >= 0` per joint (all zero: undamped).
    damping: Vec<f64>,
}

/// A rod's mass `m = density l` and inertia `m l^2 / 12` must be normal floats: one that
/// underflows to zero (or to a subnormal) makes the mass matrix singular, one that overflows makes
/// it infinite (found by the fuzz: `l = 5e-324` at density `1e-8`).
fn check_rods(lengths: &[f64], density: f64) -> Result<()> {
    for (i, &l) in lengths.iter().enumerate() {
        let (m, inertia) = (density * l, density * l * l * l / 12.0);
        if !(m.is_normal() && inertia.is_normal()) {
            return invalid!(
                "lengths[{i}] = {l:e} at density = {density:e}: the rod's mass {m:e} and inertia {inertia:e} \
                 must be positive normal floats (the mass matrix would be singular or infinite)"
            );
        }
    }
    Ok(())
}

fn check_lengths(lengths: &[f64], joints: &[Joint]) -> Result<()> {
    check_finite("lengths", lengths)?;
    for (i, (&l, &j)) in lengths.iter().zip(joints).enumerate() {
        match j {
            Joint::Revolute if !(l > 0.0) => {
                return invalid!("lengths[{i}] = {l} must be > 0 (revolute link)")
            }
            Joint::Prismatic if l < 0.0 => {
                return invalid!("lengths[{i}] = {l} must be >= 0 (prismatic carriage)")
            }
            _ => {}
        }
    }
    Ok(())
}

fn check_len(what: &str, got: usize, n: usize) -> Result<()> {
    if got != n {
        return invalid!("{what} has {got} entries, expected {n} (one per link, as lengths)");
    }
    Ok(())
}

impl Chain {
    /// A chain with fixed masses, centre-of-mass offsets (along the link from its joint) and
    /// inertias about the centres of mass. Errors (naming the field and value) on mismatched
    /// lengths, non-finite values, revolute lengths `<= 0`, prismatic lengths `< 0`,
    /// masses `<= 0`, inertias `< 0`, or a gravity that is not finite.
    pub fn new(
        lengths: Vec<f64>,
        masses: Vec<f64>,
        com: Vec<f64>,
        inertia: Vec<f64>,
        joints: Vec<Joint>,
        actuated: Vec<bool>,
        gravity: f64,
    ) -> Result<Chain> {
        let n = lengths.len();
        if n == 0 {
            return invalid!("lengths is empty: a chain needs at least one link");
        }
        check_len("masses", masses.len(), n)?;
        check_len("com", com.len(), n)?;
        check_len("inertia", inertia.len(), n)?;
        check_len("joint_types", joints.len(), n)?;
        check_len("actuated", actuated.len(), n)?;
        check_lengths(&lengths, &joints)?;
        check_finite("masses", &masses)?;
        check_finite("com", &com)?;
        check_finite("inertia", &inertia)?;
        if let Some(i) = masses.iter().position(|&m| !(m > 0.0)) {
            return invalid!("masses[{i}] = {} must be > 0", masses[i]);
        }
        if let Some(i) = inertia.iter().position(|&x| x < 0.0) {
            return invalid!("inertia[{i}] = {} must be >= 0", inertia[i]);
        }
        if !gravity.is_finite() {
            return invalid!("gravity = {gravity} is not finite");
        }
        let damping = vec![0.0; n];
        Ok(Chain { lengths, joints, actuated, gravity, inertial: Inertial::General { masses, com, inertia }, damping })
    }

    /// The paper's chain of uniform slender rods, all joints revolute:
    /// `m_i = rho l_i`, `com_i = l_i / 2`, `I_i = m_i l_i^2 / 12` (these follow the lengths).
    pub fn uniform_rods(lengths: Vec<f64>, actuated: Vec<bool>, density: f64, gravity: f64) -> Result<Chain> {
        let n = lengths.len();
        if n == 0 {
            return invalid!("lengths is empty: a chain needs at least one link");
        }
        check_len("actuated", actuated.len(), n)?;
        let joints = vec![Joint::Revolute; n];
        check_lengths(&lengths, &joints)?;
        if !(density > 0.0) || !density.is_finite() {
            return invalid!("density = {density} must be finite and > 0");
        }
        check_rods(&lengths, density)?;
        if !gravity.is_finite() {
            return invalid!("gravity = {gravity} is not finite");
        }
        Ok(Chain { lengths, joints, actuated, gravity, inertial: Inertial::Rods { density }, damping: vec![0.0; n] })
    }

    /// The same chain with viscous joint damping `b` (one per joint, finite, `>= 0`): the joints
    /// feel the generalized force `-b_i q_i'` beside `u` (module documentation). Errors name the
    /// bad value.
    /// ```
    /// let c = pmoc_rs::mechanics::Chain::uniform_rods(vec![1.0], vec![true], 1.0, 1.0)?;
    /// assert_eq!(c.with_damping(&[0.2])?.damping(), &[0.2]);
    /// assert!(c.with_damping(&[-0.2]).is_err());
    /// # Ok::<(), pmoc_rs::Error>(())
    /// ```
    pub fn with_damping(&self, damping: &[f64]) -> Result<Chain> {
        check_len("damping", damping.len(), self.n_links())?;
        for (i, &b) in damping.iter().enumerate() {
            if !(b.is_finite() && b >= 0.0) {
                return invalid!("damping[{i}] = {b} must be finite and >= 0");
            }
        }
        Ok(Chain { damping: damping.to_vec(), ..self.clone() })
    }

    /// Viscous damping coefficients `b_i` per joint (zeros when undamped).
    pub fn damping(&self) -> &[f64] {
        &self.damping
    }

    /// `true` when some joint has nonzero damping (undamped chains skip every damping term, so
    /// their results are bitwise those without the feature).
    pub fn is_damped(&self) -> bool {
        self.damping.iter().any(|&b| b != 0.0)
    }

    /// Number of links (= joints = coordinates).
    pub fn n_links(&self) -> usize {
        self.lengths.len()
    }

    /// Which joints carry a generalized force.
    pub fn actuated(&self) -> &[bool] {
        &self.actuated
    }

    /// Link lengths.
    pub fn lengths(&self) -> &[f64] {
        &self.lengths
    }

    /// Joint kinds.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Gravitational acceleration (along `-y`).
    pub fn gravity(&self) -> f64 {
        self.gravity
    }

    /// `Some(rho)` for a uniform-rod chain, `None` in general mode.
    pub fn rod_density(&self) -> Option<f64> {
        match self.inertial {
            Inertial::Rods { density } => Some(density),
            Inertial::General { .. } => None,
        }
    }

    /// Masses as used (following the lengths in uniform-rod mode).
    pub fn masses(&self) -> Vec<f64> {
        (0..self.n_links()).map(|i| self.link_inertial(i, self.lengths[i]).0).collect()
    }

    /// Centre-of-mass offsets along the links, as used.
    pub fn com(&self) -> Vec<f64> {
        (0..self.n_links()).map(|i| self.link_inertial(i, self.lengths[i]).1).collect()
    }

    /// Inertias about the centres of mass, as used.
    pub fn inertia(&self) -> Vec<f64> {
        (0..self.n_links()).map(|i| self.link_inertial(i, self.lengths[i]).2).collect()
    }

    /// The same chain with other lengths (masses, com and inertias follow in uniform-rod mode).
    pub fn with_lengths(&self, lengths: &[f64]) -> Result<Chain> {
        check_len("lengths", lengths.len(), self.n_links())?;
        check_lengths(lengths, &self.joints)?;
        if let Inertial::Rods { density } = self.inertial {
            check_rods(lengths, density)?;
        }
        Ok(Chain { lengths: lengths.to_vec(), ..self.clone() })
    }

    /// `(m_i, com_i, I_i)` of link `i` for length `l` (generic, so that rods follow `l`).
    #[inline(always)]
    fn link_inertial<T: DualNum<Primitive = f64> + Copy>(&self, i: usize, l: T) -> (T, T, T) {
        match &self.inertial {
            Inertial::Rods { density } => {
                let m = l * *density;
                (m, l * 0.5, m * l * l * (1.0 / 12.0))
            }
            Inertial::General { masses, com, inertia } => {
                (T::from(masses[i]), T::from(com[i]), T::from(inertia[i]))
            }
        }
    }

    /// Kinetic and potential energy `(T, V)`, generic over the number type.
    ///
    /// Recursion along the chain (module docs for `e`, `a`): for joint `i`,
    /// revolute: `phi += q_i`, `omega += v_i`; prismatic: `r += q_i a`, `r' += v_i a - q_i omega e`;
    /// then `c_i = r + com_i e`, `c_i' = r' + com_i omega a`; and `r += l_i e`, `r' += l_i omega a`.
    #[inline]
    pub fn energies_t<T: DualNum<Primitive = f64> + Copy>(&self, q: &[T], v: &[T], lengths: &[T]) -> (T, T) {
        self.energies_impl(q, v, lengths, None, |_, phi: T| phi.sin_cos())
    }

    /// As [`Chain::energies_t`], with the real parts of the link angles' sines and cosines given
    /// (`trig[i] = (sin phi_i, cos phi_i)` at the real parts of `q`, see [`Chain::trig`]), so
    /// that derivative sweeps do not recompute them: with `phi = phi_0 + delta`, `delta` nilpotent
    /// (`delta^(k+1) = 0` for a number type of order `k <= 4`),
    /// `sin phi = s_0 (1 - delta^2/2) + c_0 (delta - delta^3/6)`,
    /// `cos phi = c_0 (1 - delta^2/2) - s_0 (delta - delta^3/6)` exactly.
    #[inline]
    ///
    /// `var[i] == false` promises that `lengths[i]` is the chain's own length with zero dual
    /// parts (not a design variable), which saves work.
    pub fn energies_trig_t<T: DualNum<Primitive = f64> + Copy>(
        &self,
        q: &[T],
        v: &[T],
        lengths: &[T],
        var: &[bool],
        trig: &[(f64, f64)],
    ) -> (T, T) {
        if T::NDERIV > 4 {
            return self.energies_impl(q, v, lengths, Some(var), |_, phi: T| phi.sin_cos());
        }
        self.energies_impl(q, v, lengths, Some(var), |i, phi: T| {
            let (s0, c0) = trig[i];
            let delta = phi - phi.re();
            if T::NDERIV == 0 {
                return (T::from(s0), T::from(c0));
            }
            let d2 = delta * delta;
            let (cd, sd) = if T::NDERIV >= 4 {
                (T::from(1.0) - d2 * 0.5 + d2 * d2 * (1.0 / 24.0), delta - d2 * delta * (1.0 / 6.0))
            } else if T::NDERIV >= 3 {
                (T::from(1.0) - d2 * 0.5, delta - d2 * delta * (1.0 / 6.0))
            } else {
                (T::from(1.0) - d2 * 0.5, delta)
            };
            (cd * s0 + sd * c0, cd * c0 - sd * s0)
        })
    }

    /// `(sin phi_i, cos phi_i)` of the absolute link angles at `q` (real), for [`Chain::energies_trig_t`].
    pub fn trig(&self, q: &[f64], out: &mut [(f64, f64)]) {
        let mut phi = 0.0;
        for i in 0..self.n_links() {
            if self.joints[i] == Joint::Revolute {
                phi += q[i];
            }
            out[i] = phi.sin_cos();
        }
    }

    /// The recursion of [`Chain::energies_t`]. `var[i] == false` marks a length that is a plain
    /// number (its dual parts are zero), so products with it and with the masses, com and
    /// inertias it determines are taken as cheap scalar products.
    #[inline(always)]
    fn energies_impl<T: DualNum<Primitive = f64> + Copy>(
        &self,
        q: &[T],
        v: &[T],
        lengths: &[T],
        var: Option<&[bool]>,
        mut sin_cos: impl FnMut(usize, T) -> (T, T),
    ) -> (T, T) {
        let n = self.n_links();
        debug_assert!(q.len() == n && v.len() == n && lengths.len() == n);
        let zero = T::from(0.0);
        let mut omega = zero;
        let mut phi = zero;
        // sin/cos of phi; phi starts at 0.
        let (mut s, mut c) = (zero, T::from(1.0));
        let (mut y, mut vx, mut vy) = (zero, zero, zero);
        let (mut kin, mut pot) = (zero, zero);
        let g = self.gravity;
        for i in 0..n {
            match self.joints[i] {
                Joint::Revolute => {
                    phi += q[i];
                    omega += v[i];
                    let sc = sin_cos(i, phi);
                    s = sc.0;
                    c = sc.1;
                }
                Joint::Prismatic => {
                    // r += s_i a, a = (c, s); r' += v_i a - s_i omega e, e = (s, -c)
                    y += q[i] * s;
                    let qo = q[i] * omega;
                    vx += v[i] * c - qo * s;
                    vy += v[i] * s + qo * c;
                }
            }
            let om2 = omega * omega;
            if var.is_none_or(|m| m[i]) {
                let l = lengths[i];
                let (m, ci, inertia) = self.link_inertial(i, l);
                // c_i = r + com e, c_i' = r' + com omega a
                let cy = y - ci * c;
                let co = ci * omega;
                let cvx = vx + co * c;
                let cvy = vy + co * s;
                kin += m * (cvx * cvx + cvy * cvy) * 0.5 + inertia * om2 * 0.5;
                pot += m * cy * g;
                y -= l * c;
                let lo = l * omega;
                vx += lo * c;
                vy += lo * s;
            } else {
                let l = self.lengths[i];
                let (m, ci, inertia) = self.link_inertial::<f64>(i, l);
                let cy = y - c * ci;
                let co = omega * ci;
                let cvx = vx + co * c;
                let cvy = vy + co * s;
                kin += (cvx * cvx + cvy * cvy) * (0.5 * m) + om2 * (0.5 * inertia);
                pot += cy * (m * g);
                y -= c * l;
                let lo = omega * l;
                vx += lo * c;
                vy += lo * s;
            }
        }
        (kin, pot)
    }

    /// `L = T - V` written once, generic over the number type; `lengths` are the link lengths as
    /// `T`, so design derivatives are automatic (masses etc. follow them in uniform-rod mode).
    #[inline]
    pub fn lagrangian_t<T: DualNum<Primitive = f64> + Copy>(&self, q: &[T], v: &[T], lengths: &[T]) -> T {
        let (kin, pot) = self.energies_t(q, v, lengths);
        kin - pot
    }

    /// `L(q, v)` at the chain's own lengths.
    pub fn lagrangian(&self, q: &[f64], v: &[f64]) -> f64 {
        self.lagrangian_t(q, v, &self.lengths)
    }

    /// The end point `(x, y)` of link `link` (0-based; the next joint, or the chain's tip for the
    /// last link) at `q`, with the link lengths `lengths` (design lengths in place), generic over
    /// dual numbers (path constraints on link tips, `docs/theory.md` §4).
    pub fn tip_t<T: DualNum<Primitive = f64> + Copy>(&self, q: &[T], lengths: &[T], link: usize) -> (T, T) {
        let (mut phi, mut x, mut y) = (T::from(0.0), T::from(0.0), T::from(0.0));
        for i in 0..=link {
            match self.joints[i] {
                Joint::Revolute => phi += q[i],
                Joint::Prismatic => {
                    let (s, c) = phi.sin_cos();
                    x += q[i] * c;
                    y += q[i] * s;
                }
            }
            let (s, c) = phi.sin_cos();
            x += lengths[i] * s;
            y -= lengths[i] * c;
        }
        (x, y)
    }

    /// Positions of the joints and the end point, `(n + 1)` points `(x, y)` (for plotting and tests).
    pub fn joint_positions(&self, q: &[f64]) -> Vec<(f64, f64)> {
        let mut pts = vec![(0.0, 0.0)];
        let (mut phi, mut x, mut y) = (0.0_f64, 0.0, 0.0);
        for i in 0..self.n_links() {
            match self.joints[i] {
                Joint::Revolute => phi += q[i],
                Joint::Prismatic => {
                    x += q[i] * phi.cos();
                    y += q[i] * phi.sin();
                    *pts.last_mut().unwrap() = (x, y);
                }
            }
            x += self.lengths[i] * phi.sin();
            y -= self.lengths[i] * phi.cos();
            pts.push((x, y));
        }
        pts
    }
}

/// Which link lengths are design parameters (indices into the links, validated: in range and
/// distinct). The design vector `p` lists their lengths in this order.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Design {
    links: Vec<usize>,
}

impl Design {
    /// Validates `links` against `chain`.
    pub fn new(chain: &Chain, links: Vec<usize>) -> Result<Design> {
        for (k, &i) in links.iter().enumerate() {
            if i >= chain.n_links() {
                return invalid!("design[{k}] = {i} is not a link index (chain has {} links)", chain.n_links());
            }
            if links[..k].contains(&i) {
                return invalid!("design[{k}] = {i} is listed twice");
            }
        }
        Ok(Design { links })
    }

    /// No design parameters.
    pub fn none() -> Design {
        Design { links: Vec::new() }
    }

    /// Number of design parameters `n_p`.
    pub fn len(&self) -> usize {
        self.links.len()
    }

    /// `true` when there are no design parameters.
    pub fn is_empty(&self) -> bool {
        self.links.is_empty()
    }

    /// The design links.
    pub fn links(&self) -> &[usize] {
        &self.links
    }

    /// The chain's current lengths at the design links (the default `p`).
    pub fn values(&self, chain: &Chain) -> Vec<f64> {
        self.links.iter().map(|&i| chain.lengths()[i]).collect()
    }
}
