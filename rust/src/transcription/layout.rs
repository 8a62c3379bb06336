//! The decision-vector and constraint layout, written down once.
//!
//! Decision vector `z` (all blocks node-major):
//! ```text
//! z = [ Q (N*d) | V (N*d, ode only) | U (N*n_act) | tf (1 if free) | S (n_phases) | p (n_p) ]
//! ```
//! `Q[i*d + k] = q_k(t_i)`, `U[i*n_act + a]` the force on the `a`-th actuated joint at node `i`.
//! With `K` segments of `n` nodes each, nodes are numbered segment by segment (`i = seg*n + j`),
//! a junction time appearing once in each of its two segments.
//! `S` are the time scales of the phases when the segment boundaries move (`n_phases = 0`
//! otherwise): segment `k` of phase `phase(k)` lasts `f_k S_{phase(k)}` (see `nlp`'s module doc).
//!
//! Constraint rows:
//! ```text
//! c = [ dynamics (N*d; ode: kinematics N*d then dynamics N*d) | junctions ((K-1)*2d)
//!     | boundary (4d) | design equalities | durations (1 when the boundaries move)
//!     | path (n_path_cons * N) | hull (Bernstein rows) ]
//! ```
//! Junction `j` (between segments `j` and `j+1`): `d` rows of continuity of `q`, then `d` rows of
//! momentum matching (`ode`: continuity of `V`).
//! Boundary rows, per coordinate `k`: `q(0)`, `v(0)`, `q(tf)`, `v(tf)` in that order (block of
//! `d` each). The durations row (moving boundaries only): `sum_k f_k S_{phase(k)} - tf = 0`.
//! Path rows (`nlp::blocks`): row `path + j N + g` is path constraint `j` at node `g`. Hull rows
//! (`bounds="everywhere"`): per bounded component, per segment, its interior Bernstein
//! coefficients.

/// Offsets and sizes of every block of `z` and of `c`.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Total number of nodes, `n_segments * nodes_per_segment`.
    pub n_nodes: usize,
    pub n_segments: usize,
    pub nodes_per_segment: usize,
    pub n_links: usize,
    pub n_act: usize,
    pub n_design: usize,
    pub has_velocity: bool,
    pub free_tf: bool,
    pub n_eq: usize,
    /// Number of phase time scales `S` (0: the segment boundaries are fixed fractions of `tf`).
    pub n_phases: usize,
    /// Number of path rows (path constraints times nodes) and of Bernstein hull rows.
    pub n_path: usize,
    pub n_hull: usize,
}

impl Layout {
    /// Start of `Q`.
    pub fn q(&self) -> usize {
        0
    }
    /// Start of `V` (only meaningful with `has_velocity`).
    pub fn v(&self) -> usize {
        self.n_nodes * self.n_links
    }
    /// Start of `U`.
    pub fn u(&self) -> usize {
        self.n_nodes * self.n_links * if self.has_velocity { 2 } else { 1 }
    }
    /// Index of `tf` (only meaningful with `free_tf`).
    pub fn tf(&self) -> usize {
        self.u() + self.n_nodes * self.n_act
    }
    /// Start of the phase time scales `S` (`n_phases` entries; none when the boundaries are fixed).
    pub fn scale(&self) -> usize {
        self.tf() + usize::from(self.free_tf)
    }
    /// Start of `p`.
    pub fn p(&self) -> usize {
        self.scale() + self.n_phases
    }
    pub fn n_vars(&self) -> usize {
        self.p() + self.n_design
    }

    /// Number of dynamics rows (including the kinematic rows of `ode`).
    pub fn n_dynamics(&self) -> usize {
        self.n_nodes * self.n_links * if self.has_velocity { 2 } else { 1 }
    }
    /// Start of the junction rows.
    pub fn junctions(&self) -> usize {
        self.n_dynamics()
    }
    /// Start of the boundary rows.
    pub fn boundary(&self) -> usize {
        self.junctions() + (self.n_segments - 1) * 2 * self.n_links
    }
    /// Start of the design-equality rows.
    pub fn equalities(&self) -> usize {
        self.boundary() + 4 * self.n_links
    }
    /// The durations row (only with `n_phases > 0`).
    pub fn durations(&self) -> usize {
        self.equalities() + self.n_eq
    }
    /// Start of the path rows.
    pub fn path(&self) -> usize {
        self.durations() + usize::from(self.n_phases > 0)
    }
    /// Start of the Bernstein hull rows.
    pub fn hull(&self) -> usize {
        self.path() + self.n_path
    }
    pub fn n_cons(&self) -> usize {
        self.hull() + self.n_hull
    }

    #[inline]
    pub fn qi(&self, node: usize, k: usize) -> usize {
        node * self.n_links + k
    }
    #[inline]
    pub fn vi(&self, node: usize, k: usize) -> usize {
        self.v() + node * self.n_links + k
    }
    #[inline]
    pub fn ui(&self, node: usize, a: usize) -> usize {
        self.u() + node * self.n_act + a
    }
}

/// One sampled block of the decision vector: `rows` samples, node-major, of `width` unknowns
/// each (`z[offset + r * width + c]`), sample `r` taken at time `times[r] * tf`.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    pub name: &'static str,
    pub offset: usize,
    pub rows: usize,
    pub width: usize,
    pub times: Vec<f64>,
}

impl Block {
    /// One past the block's last entry.
    pub fn stop(&self) -> usize {
        self.offset + self.rows * self.width
    }
}

/// The decision vector and the rows of any transcription, as data: the sampled blocks (`q`,
/// `v` where velocities are unknowns, `u` over the actuated joints), then `tf` (when free) and
/// the design lengths `p`; the row blocks in order. Built by every transcription
/// ([`super::Transcription::decision_layout`]), so callers never branch on the method.
#[derive(Clone, Debug, PartialEq)]
pub struct DecisionLayout {
    pub method: &'static str,
    pub grid: &'static str,
    pub blocks: Vec<Block>,
    pub tf: Option<usize>,
    /// Start of the phase time scales `S` (None when the segment boundaries are fixed).
    pub scale: Option<usize>,
    /// Number of phase time scales (0 when the boundaries are fixed).
    pub n_phases: usize,
    /// The phase of every segment (empty when the boundaries are fixed).
    pub phases: Vec<usize>,
    pub p: usize,
    pub n_design: usize,
    pub n_vars: usize,
    pub n_links: usize,
    pub n_act: usize,
    pub n_segments: usize,
    pub nodes_per_segment: usize,
    /// Segment (or step) bounds as fractions of `tf`, `[0, ..., 1]` (the nominal ones when the
    /// boundaries move: the blocks' `times` are those at `S_p = tf`).
    pub segment_bounds: Vec<f64>,
    /// `(name, first row, count)`: `dynamics`, `junctions`, `boundary`, `equalities`,
    /// `durations` (1 row) when the boundaries move, `path` and `hull` when present.
    pub rows: Vec<(&'static str, usize, usize)>,
    pub n_cons: usize,
    /// The segment of every `hull` row (empty without hull rows).
    pub hull_segments: Vec<usize>,
}

impl DecisionLayout {
    pub fn block(&self, name: &str) -> Option<&Block> {
        self.blocks.iter().find(|b| b.name == name)
    }
    pub fn row_start(&self, name: &str) -> usize {
        self.rows.iter().find(|r| r.0 == name).map(|r| r.1).unwrap_or(self.n_cons)
    }
}

/// A decision vector's trajectory in the solution file's format: `times` (fractions of `tf`),
/// `q`, `v` (rows x d) and `u` (rows x n_act, node-major), and the segment bounds (fractions).
#[derive(Clone, Debug, PartialEq)]
pub struct NodeValues {
    pub times: Vec<f64>,
    pub q: Vec<f64>,
    pub v: Vec<f64>,
    pub u: Vec<f64>,
    pub segment_bounds: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_tile_the_vector_without_gaps() {
        for &(has_v, free, n_phases) in &[(false, false, 0), (false, true, 0), (true, true, 0), (false, false, 2), (true, true, 3)] {
            let l = Layout { n_nodes: 5, n_segments: 1, nodes_per_segment: 5, n_links: 3, n_act: 1, n_design: 2, has_velocity: has_v, free_tf: free, n_eq: 1, n_phases, n_path: 0, n_hull: 0 };
            let mut seen = vec![0u8; l.n_vars()];
            for i in 0..5 {
                for k in 0..3 {
                    seen[l.qi(i, k)] += 1;
                    if has_v {
                        seen[l.vi(i, k)] += 1;
                    }
                }
                seen[l.ui(i, 0)] += 1;
            }
            if free {
                seen[l.tf()] += 1;
            }
            for ph in 0..n_phases {
                seen[l.scale() + ph] += 1;
            }
            for r in 0..2 {
                seen[l.p() + r] += 1;
            }
            assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
            assert_eq!(l.n_cons(), l.n_dynamics() + 12 + 1 + usize::from(n_phases > 0));
            assert_eq!(l.durations(), l.n_dynamics() + 12 + 1);
        }
    }
}
