//! The expected-travel objective and its inputs.

use crate::PlanError;

/// Tolerance for "probabilities sum to 1" and "the matrix is symmetric" (relative).
pub const TOLERANCE: f64 = 1e-6;

/// A visit-order problem: a start node, candidates with the probability that the
/// target is there, and the travel distance between every pair of nodes.
///
/// Node 0..n are indices into `dist`; `start` is one of them and carries no
/// probability. Distances are finite, non-negative and symmetric (drop unreachable
/// candidates before planning: [`crate::DistanceMatrix::reachable_from`]).
///
/// The expected travel of an order `start, o_1, ..., o_k` is
/// `sum_i p(o_i) * (path length from start to o_i along the order)`: the distance
/// travelled until the target is found, if it is at one of the candidates.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    start: usize,
    dist: Vec<f64>,
    n: usize,
    prob: Vec<f64>,
}

impl Problem {
    /// A problem from a square, symmetric distance matrix and one probability per node
    /// (the start's entry must be 0; the rest must sum to 1).
    pub fn new(start: usize, dist: &[Vec<f64>], prob: &[f64]) -> Result<Self, PlanError> {
        let n = dist.len();
        if n == 0 {
            return Err(PlanError::InvalidDistances("no nodes".into()));
        }
        if start >= n {
            return Err(PlanError::invalid(
                "start",
                format!("{start} is not a node of {n}"),
            ));
        }
        if let Some((i, row)) = dist.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(PlanError::InvalidDistances(format!(
                "row {i} has {} entries, expected {n}",
                row.len()
            )));
        }
        let mut flat = Vec::with_capacity(n * n);
        for (i, row) in dist.iter().enumerate() {
            for (j, &d) in row.iter().enumerate() {
                if !d.is_finite() || d < 0.0 {
                    return Err(PlanError::InvalidDistances(format!(
                        "d[{i}][{j}] = {d} is not a finite non-negative distance"
                    )));
                }
                let dt = dist[j][i];
                if (d - dt).abs() > TOLERANCE * d.abs().max(dt.abs()).max(1.0) {
                    return Err(PlanError::InvalidDistances(format!(
                        "d[{i}][{j}] = {d} but d[{j}][{i}] = {dt}"
                    )));
                }
                flat.push(d);
            }
        }
        // A visit order's cost sums up to n legs, each weighted by a probability: it
        // must stay a number.
        let longest = flat.iter().copied().fold(0.0, f64::max);
        if !(longest * n as f64 * n as f64).is_finite() {
            return Err(PlanError::InvalidDistances(format!(
                "distances up to {longest:e} over {n} nodes overflow the expected cost"
            )));
        }
        if prob.len() != n {
            return Err(PlanError::InvalidProbabilities(format!(
                "{} probabilities for {n} nodes",
                prob.len()
            )));
        }
        if let Some((i, p)) = prob
            .iter()
            .enumerate()
            .find(|(_, p)| !p.is_finite() || **p < 0.0)
        {
            return Err(PlanError::InvalidProbabilities(format!("p[{i}] = {p}")));
        }
        if prob[start] != 0.0 {
            return Err(PlanError::InvalidProbabilities(format!(
                "the start's probability is {}, not 0",
                prob[start]
            )));
        }
        let sum: f64 = prob.iter().sum();
        if n > 1 && (sum - 1.0).abs() > TOLERANCE {
            return Err(PlanError::InvalidProbabilities(format!(
                "they sum to {sum}, not 1"
            )));
        }
        Ok(Self {
            start,
            dist: flat,
            n,
            prob: prob.to_vec(),
        })
    }

    /// A problem whose probabilities are given for every node, the start's entry
    /// ignored and the rest renormalised to sum to 1 (all-zero becomes uniform: see
    /// [`Self::is_uniform_fallback`] to tell a caller so).
    pub fn with_renormalised(
        start: usize,
        dist: &[Vec<f64>],
        prob: &[f64],
    ) -> Result<Self, PlanError> {
        if start >= prob.len() {
            return Err(PlanError::invalid(
                "start",
                format!("{start} is not a node of {}", prob.len()),
            ));
        }
        // The start's value is not used, but one that is not a number is a malformed
        // input all the same, and is named rather than passed over.
        if let Some((i, p)) = prob
            .iter()
            .enumerate()
            .find(|(_, p)| !p.is_finite() || **p < 0.0)
        {
            return Err(PlanError::InvalidProbabilities(format!("p[{i}] = {p}")));
        }
        let mut p: Vec<f64> = prob.to_vec();
        p[start] = 0.0;
        let mut sum: f64 = p.iter().sum();
        if !sum.is_finite() {
            // Finite values whose sum overflows: scaled by the largest, they sum to a
            // number.
            let max = p.iter().copied().fold(0.0, f64::max);
            for v in &mut p {
                *v /= max;
            }
            sum = p.iter().sum();
        }
        let others = p.len() - 1;
        if sum > 0.0 {
            for v in &mut p {
                *v /= sum;
            }
        } else if others > 0 {
            p.iter_mut()
                .enumerate()
                .for_each(|(i, v)| *v = if i == start { 0.0 } else { 1.0 / others as f64 });
        }
        Self::new(start, dist, &p)
    }

    /// Whether [`Self::with_renormalised`] would fall back to uniform probabilities for
    /// `prob` (every entry but the start's is zero).
    pub fn is_uniform_fallback(start: usize, prob: &[f64]) -> bool {
        prob.len() > 1
            && prob
                .iter()
                .enumerate()
                .all(|(i, &p)| i == start || p == 0.0)
    }

    /// A problem whose probabilities come from beliefs by a softmax with temperature
    /// `tau` over the candidates (every node but the start).
    pub fn from_beliefs(
        start: usize,
        dist: &[Vec<f64>],
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Self, PlanError> {
        if start >= beliefs.len() {
            return Err(PlanError::invalid(
                "start",
                format!("{start} is not a node of {}", beliefs.len()),
            ));
        }
        if !beliefs[start].is_finite() {
            return Err(PlanError::InvalidProbabilities(format!(
                "belief[{start}] (the start's) = {}",
                beliefs[start]
            )));
        }
        let candidates: Vec<f64> = beliefs
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != start)
            .map(|(_, b)| *b)
            .collect();
        let soft = softmax(&candidates, tau)?;
        let mut p = vec![0.0; beliefs.len()];
        let mut it = soft.into_iter();
        for (i, v) in p.iter_mut().enumerate() {
            if i != start {
                *v = it.next().unwrap_or(0.0);
            }
        }
        Self::new(start, dist, &p)
    }

    /// Number of nodes (start included).
    pub const fn len(&self) -> usize {
        self.n
    }

    /// Whether the only node is the start.
    pub const fn is_empty(&self) -> bool {
        self.n <= 1
    }

    /// The start node.
    pub const fn start(&self) -> usize {
        self.start
    }

    /// Distance between two nodes.
    #[inline]
    pub fn d(&self, a: usize, b: usize) -> f64 {
        self.dist[a * self.n + b]
    }

    /// Probability of a node.
    #[inline]
    pub fn p(&self, a: usize) -> f64 {
        self.prob[a]
    }

    /// The expected travel of `order` (which must start at the start node and list every
    /// node once); `None` for an order that does not.
    pub fn expected_cost(&self, order: &[usize]) -> Option<f64> {
        if !self.is_order(order) {
            return None;
        }
        Some(self.cost_unchecked(order))
    }

    pub(crate) fn cost_unchecked(&self, order: &[usize]) -> f64 {
        let mut t = 0.0;
        let mut cost = 0.0;
        for w in order.windows(2) {
            t += self.d(w[0], w[1]);
            cost += self.p(w[1]) * t;
        }
        cost
    }

    /// Whether `order` is a permutation of the nodes starting at the start.
    pub fn is_order(&self, order: &[usize]) -> bool {
        if order.len() != self.n || order.first() != Some(&self.start) {
            return false;
        }
        let mut seen = vec![false; self.n];
        order
            .iter()
            .all(|&o| o < self.n && !std::mem::replace(&mut seen[o], true))
    }
}

/// Softmax with temperature `tau > 0`, computed stably (the maximum is subtracted
/// first, so large beliefs do not overflow).
pub fn softmax(beliefs: &[f64], tau: f64) -> Result<Vec<f64>, PlanError> {
    if !(tau.is_finite() && tau > 0.0) {
        return Err(PlanError::invalid(
            "tau",
            format!("{tau} is not a positive finite temperature"),
        ));
    }
    if let Some((i, b)) = beliefs.iter().enumerate().find(|(_, b)| !b.is_finite()) {
        return Err(PlanError::InvalidProbabilities(format!(
            "belief {i} is {b}"
        )));
    }
    let max = beliefs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = beliefs.iter().map(|b| ((b - max) / tau).exp()).collect();
    let sum: f64 = e.iter().sum();
    Ok(e.into_iter().map(|v| v / sum).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize) -> Vec<Vec<f64>> {
        (0..n)
            .map(|i| (0..n).map(|j| (i as f64 - j as f64).abs()).collect())
            .collect()
    }

    #[test]
    fn cost_of_a_known_order() {
        let p = Problem::new(0, &line(3), &[0.0, 0.5, 0.5]).unwrap();
        // 0 -> 1 (t = 1) -> 2 (t = 2): 0.5 * 1 + 0.5 * 2
        assert!((p.expected_cost(&[0, 1, 2]).unwrap() - 1.5).abs() < 1e-12);
        // 0 -> 2 (t = 2) -> 1 (t = 3): 0.5 * 2 + 0.5 * 3
        assert!((p.expected_cost(&[0, 2, 1]).unwrap() - 2.5).abs() < 1e-12);
        assert_eq!(p.expected_cost(&[1, 0, 2]), None);
        assert_eq!(p.expected_cost(&[0, 1, 1]), None);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let d = line(3);
        assert!(matches!(
            Problem::new(0, &d[..2], &[0.0, 1.0]),
            Err(PlanError::InvalidDistances(_))
        ));
        let mut asym = d.clone();
        asym[0][1] = 5.0;
        assert!(matches!(
            Problem::new(0, &asym, &[0.0, 0.5, 0.5]),
            Err(PlanError::InvalidDistances(_))
        ));
        let mut neg = d.clone();
        neg[0][1] = -1.0;
        neg[1][0] = -1.0;
        assert!(matches!(
            Problem::new(0, &neg, &[0.0, 0.5, 0.5]),
            Err(PlanError::InvalidDistances(_))
        ));
        let mut nan = d.clone();
        nan[2][1] = f64::NAN;
        assert!(matches!(
            Problem::new(0, &nan, &[0.0, 0.5, 0.5]),
            Err(PlanError::InvalidDistances(_))
        ));
        assert!(matches!(
            Problem::new(0, &d, &[0.0, 0.7, 0.5]),
            Err(PlanError::InvalidProbabilities(_))
        ));
        assert!(matches!(
            Problem::new(0, &d, &[0.0, -0.5, 1.5]),
            Err(PlanError::InvalidProbabilities(_))
        ));
        assert!(matches!(
            Problem::new(0, &d, &[0.2, 0.4, 0.4]),
            Err(PlanError::InvalidProbabilities(_))
        ));
        assert!(Problem::new(7, &d, &[0.0, 0.5, 0.5]).is_err());
        assert!(Problem::new(0, &[], &[]).is_err());
    }

    #[test]
    fn softmax_is_stable_and_normalised() {
        let s = softmax(&[1000.0, 1000.0, 0.0], 2.0).unwrap();
        assert!((s[0] - 0.5).abs() < 1e-12 && s[2] < 1e-100);
        assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(softmax(&[1.0], 0.0).is_err());
        assert!(softmax(&[f64::NAN], 1.0).is_err());
        let p = Problem::from_beliefs(1, &line(3), &[5.0, 99.0, 5.0], 1.0).unwrap();
        assert!(p.p(1).abs() < f64::EPSILON);
        assert!((p.p(0) - 0.5).abs() < 1e-12);
        let r = Problem::with_renormalised(0, &line(3), &[9.0, 1.0, 3.0]).unwrap();
        assert!((r.p(2) - 0.75).abs() < 1e-12);
        let u = Problem::with_renormalised(0, &line(3), &[9.0, 0.0, 0.0]).unwrap();
        assert!((u.p(1) - 0.5).abs() < 1e-12);
    }
}
