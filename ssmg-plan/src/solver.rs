//! Visit-order solvers for [`Problem`]: the paper's nearest-neighbour + 2-opt, a
//! multi-start Or-opt + 2-opt local search, exact dynamic programming, and an
//! automatic choice between them.
//!
//! Moves are evaluated in O(1). With `T_k` the arrival time at position `k` and prefix
//! sums of `p` and `p T` along the order, reversing positions `i..=j` changes the cost
//! by `(A + d(a, o_j) + T_j) P_seg - 2 PT_seg + shift * P_tail`, where `A` is the arrival
//! at `a = o_{i-1}` and `shift` is the classic 2-opt length change; swapping adjacent
//! blocks (every Or-opt move is one) changes it by the shifts of the two blocks and of
//! the tail, each times its probability mass. The paper re-evaluates the whole order per
//! move, O(N) each; here a pass over all moves is O(N^2).
//!
//! Why one file of this length: every solver here moves over one [`Tour`] and its O(1)
//! move evaluation; apart, the prefix sums would have to be public.

use std::time::{Duration, Instant};

use crate::{PlanError, Problem};

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SolveStatus {
    /// Proven optimal (exact solver).
    Optimal,
    /// A local optimum: no improving move is left.
    Converged,
    /// The budget ran out first; the order is the best found so far.
    BudgetExhausted,
}

impl SolveStatus {
    /// The status of a local search: converged, or stopped by the budget.
    pub const fn local(converged: bool) -> Self {
        if converged {
            Self::Converged
        } else {
            Self::BudgetExhausted
        }
    }
}

/// Limits on a solve. The default is generous enough to converge on any instance this
/// crate is meant for.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Budget {
    /// Improvement passes over all moves, per start.
    pub max_passes: usize,
    /// Wall-clock limit for the whole solve, seconds in a file (`time_limit_s`); none:
    /// no limit (a solve then gives the same order on every machine).
    #[serde(rename = "time_limit_s", with = "seconds")]
    #[cfg_attr(feature = "schema", schemars(with = "Option<f64>"))]
    pub time_limit: Option<Duration>,
}

/// A time limit as seconds (a number or null) in configuration files.
mod seconds {
    use std::time::Duration;

    use serde::{Deserialize, Deserializer, Serializer};

    // serde's `with` hands the field by reference.
    #[allow(clippy::ref_option)]
    pub fn serialize<S: Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        match d {
            Some(d) => s.serialize_some(&d.as_secs_f64()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
        match Option::<f64>::deserialize(d)? {
            None => Ok(None),
            Some(s) => Duration::try_from_secs_f64(s).map(Some).map_err(|_| {
                serde::de::Error::custom(format!("{s} is not a time limit (seconds, at least 0)"))
            }),
        }
    }
}

impl Default for Budget {
    fn default() -> Self {
        Self {
            max_passes: 1000,
            time_limit: None,
        }
    }
}

/// A visit order with its expected travel.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The nodes in visiting order, the start first.
    pub order: Vec<usize>,
    /// Its expected travel.
    pub expected_cost: f64,
    /// How the solve ended.
    pub status: SolveStatus,
}

/// A visit-order solver. Implement it to plug another method into the navigator.
pub trait VisitOrderSolver {
    /// The best order found within the budget.
    fn solve(&self, problem: &Problem, budget: &Budget) -> Result<Solution, PlanError>;

    /// A short name (`"two-opt"`, `"lhp"`, `"exact"`, `"auto"`).
    fn name(&self) -> &'static str;

    /// Solve with the default budget.
    fn solve_default(&self, problem: &Problem) -> Result<Solution, PlanError> {
        self.solve(problem, &Budget::default())
    }
}

impl<T: VisitOrderSolver + ?Sized> VisitOrderSolver for &T {
    fn solve(&self, problem: &Problem, budget: &Budget) -> Result<Solution, PlanError> {
        (**self).solve(problem, budget)
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
}

impl<T: VisitOrderSolver + ?Sized> VisitOrderSolver for Box<T> {
    fn solve(&self, problem: &Problem, budget: &Budget) -> Result<Solution, PlanError> {
        (**self).solve(problem, budget)
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
}

/// An order with the prefix sums that make move evaluation O(1).
#[derive(Debug, Clone)]
pub struct Tour<'a> {
    problem: &'a Problem,
    order: Vec<usize>,
    /// Arrival time at each position.
    t: Vec<f64>,
    /// `pp[k]`: probability of positions `0..k`.
    pp: Vec<f64>,
    /// `ppt[k]`: sum of `p * T` over positions `0..k`.
    ppt: Vec<f64>,
}

impl<'a> Tour<'a> {
    /// A tour for `order`, which must be a valid order of `problem`.
    pub fn new(problem: &'a Problem, order: Vec<usize>) -> Result<Self, PlanError> {
        if !problem.is_order(&order) {
            return Err(PlanError::invalid(
                "order",
                "not a permutation starting at the start node",
            ));
        }
        let n = order.len();
        let mut tour = Self {
            problem,
            order,
            t: vec![0.0; n],
            pp: vec![0.0; n + 1],
            ppt: vec![0.0; n + 1],
        };
        tour.recompute();
        Ok(tour)
    }

    fn recompute(&mut self) {
        let p = self.problem;
        let n = self.order.len();
        self.t[0] = 0.0;
        for k in 1..n {
            self.t[k] = self.t[k - 1] + p.d(self.order[k - 1], self.order[k]);
        }
        for k in 0..n {
            let pk = p.p(self.order[k]);
            self.pp[k + 1] = self.pp[k] + pk;
            self.ppt[k + 1] = self.ppt[k] + pk * self.t[k];
        }
    }

    /// The order.
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// Expected travel of the order.
    pub fn cost(&self) -> f64 {
        self.ppt[self.order.len()]
    }

    /// Cost change of reversing positions `i..=j` (`1 <= i < j < len`).
    pub fn reversal_delta(&self, i: usize, j: usize) -> f64 {
        let (o, p) = (&self.order, self.problem);
        let n = o.len();
        let (a, si, sj) = (o[i - 1], o[i], o[j]);
        let d1 = p.d(a, sj);
        let pseg = self.pp[j + 1] - self.pp[i];
        let ptseg = self.ppt[j + 1] - self.ppt[i];
        let seg = (self.t[i - 1] + d1 + self.t[j]) * pseg - 2.0 * ptseg;
        let tail = if j + 1 < n {
            let c = o[j + 1];
            (d1 - p.d(a, si) + p.d(si, c) - p.d(sj, c)) * (self.pp[n] - self.pp[j + 1])
        } else {
            0.0
        };
        seg + tail
    }

    /// Reverses positions `i..=j`.
    pub fn reverse(&mut self, i: usize, j: usize) {
        self.order[i..=j].reverse();
        self.recompute();
    }

    /// Cost change of swapping the adjacent blocks `i..=j` and `j+1..=k`
    /// (`1 <= i <= j < k < len`).
    pub fn swap_delta(&self, i: usize, j: usize, k: usize) -> f64 {
        let (o, p) = (&self.order, self.problem);
        let n = o.len();
        let (a, s1, sl, b1, bm) = (o[i - 1], o[i], o[j], o[j + 1], o[k]);
        let t = &self.t;
        let db = t[i - 1] + p.d(a, b1) - t[j + 1];
        let ds = t[k] + db + p.d(bm, s1) - t[i];
        let tail = if k + 1 < n {
            let c = o[k + 1];
            (t[j] + ds + p.d(sl, c) - t[k] - p.d(bm, c)) * (self.pp[n] - self.pp[k + 1])
        } else {
            0.0
        };
        db * (self.pp[k + 1] - self.pp[j + 1]) + ds * (self.pp[j + 1] - self.pp[i]) + tail
    }

    /// Swaps the adjacent blocks `i..=j` and `j+1..=k`.
    pub(crate) fn swap_blocks(&mut self, i: usize, j: usize, k: usize) {
        self.order[i..=k].rotate_left(j - i + 1);
        self.recompute();
    }

    fn threshold(&self) -> f64 {
        -1e-12 * self.cost().max(1.0)
    }

    /// One first-improvement pass of 2-opt; whether anything improved.
    fn two_opt_pass(&mut self) -> bool {
        let n = self.order.len();
        let mut improved = false;
        for i in 1..n.saturating_sub(1) {
            for j in i + 1..n {
                if self.reversal_delta(i, j) < self.threshold() {
                    self.reverse(i, j);
                    improved = true;
                }
            }
        }
        improved
    }

    /// One first-improvement pass of Or-opt (runs of 1 to 3 moved forward or back).
    /// With `near` (each node's nearest nodes), a run is only tried next to the nearest
    /// nodes of its ends; without, at every position.
    fn or_opt_pass(&mut self, near: Option<&[Vec<usize>]>) -> bool {
        let n = self.order.len();
        let mut improved = false;
        let mut pos = vec![0usize; n];
        let mut targets: Vec<(usize, usize, usize)> = Vec::new();
        for len in 1..=3 {
            let mut i = 1;
            while i + len <= n {
                let j = i + len - 1;
                targets.clear();
                match near {
                    None => {
                        targets.extend((j + 1..n).map(|k| (i, j, k)));
                        targets.extend((1..i).map(|h| (h, i - 1, j)));
                    }
                    Some(near) => {
                        for (k, &o) in self.order.iter().enumerate() {
                            pos[o] = k;
                        }
                        // After a node near the run's first node, or before a node near
                        // its last node.
                        for &m in &near[self.order[i]] {
                            let k = pos[m];
                            if k > j {
                                targets.push((i, j, k));
                            } else if k + 1 < i {
                                targets.push((k + 1, i - 1, j));
                            }
                        }
                        for &m in &near[self.order[j]] {
                            let k = pos[m];
                            if k > j + 1 {
                                targets.push((i, j, k - 1));
                            } else if k >= 1 && k < i {
                                targets.push((k, i - 1, j));
                            }
                        }
                    }
                }
                let threshold = self.threshold();
                if let Some(&(a, b, c)) = targets
                    .iter()
                    .find(|&&(a, b, c)| self.swap_delta(a, b, c) < threshold)
                {
                    self.swap_blocks(a, b, c);
                    improved = true;
                }
                i += 1;
            }
        }
        improved
    }
}

/// Nearest-neighbour order: always the closest unvisited candidate next.
pub fn nearest_neighbour(problem: &Problem) -> Vec<usize> {
    greedy(problem, |d, _| -d)
}

/// Greedy by probability per distance: the unvisited candidate with the largest
/// `p / d` next (a candidate at distance 0 first).
pub fn probability_per_distance(problem: &Problem) -> Vec<usize> {
    greedy(problem, |d, p| if d <= 0.0 { f64::INFINITY } else { p / d })
}

fn greedy(problem: &Problem, score: impl Fn(f64, f64) -> f64) -> Vec<usize> {
    let n = problem.len();
    let mut order = vec![problem.start()];
    let mut left: Vec<usize> = (0..n).filter(|&i| i != problem.start()).collect();
    while !left.is_empty() {
        let cur = order[order.len() - 1];
        let (best, _) = left
            .iter()
            .enumerate()
            .map(|(k, &c)| (k, score(problem.d(cur, c), problem.p(c))))
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, x| if x.1 > acc.1 { x } else { acc },
            );
        order.push(left.remove(best));
    }
    order
}

/// A seeded random order (`SplitMix64`, so runs are reproducible without a dependency).
pub fn random_order(problem: &Problem, seed: u64) -> Vec<usize> {
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let mut rest: Vec<usize> = (0..problem.len())
        .filter(|&i| i != problem.start())
        .collect();
    for i in (1..rest.len()).rev() {
        let j = (next() % (i as u64 + 1)) as usize;
        rest.swap(i, j);
    }
    let mut order = vec![problem.start()];
    order.extend(rest);
    order
}

struct Clock {
    start: Instant,
    limit: Option<Duration>,
}

impl Clock {
    fn out(&self) -> bool {
        self.limit.is_some_and(|l| self.start.elapsed() >= l)
    }
}

/// Local search from `order` with the given move passes until none improves or the
/// budget is spent.
/// Above this many nodes, Or-opt uses neighbour lists of this length.
const NEIGHBOURS: usize = 10;

/// Each node's `k` nearest other nodes.
fn nearest_lists(problem: &Problem, k: usize) -> Vec<Vec<usize>> {
    (0..problem.len())
        .map(|a| {
            let mut others: Vec<usize> = (0..problem.len()).filter(|&b| b != a).collect();
            others.sort_by(|&x, &y| problem.d(a, x).total_cmp(&problem.d(a, y)).then(x.cmp(&y)));
            others.truncate(k);
            others
        })
        .collect()
}

/// Which moves a local search makes.
#[derive(Clone, Copy)]
enum Moves<'a> {
    /// 2-opt only (the paper's method).
    TwoOpt,
    /// 2-opt, then Or-opt when 2-opt is done, optionally restricted to neighbour lists.
    WithOrOpt(Option<&'a [Vec<usize>]>),
}

fn local_search(
    problem: &Problem,
    order: Vec<usize>,
    moves: Moves<'_>,
    budget: &Budget,
    clock: &Clock,
) -> Result<(Vec<usize>, f64, bool), PlanError> {
    let mut tour = Tour::new(problem, order)?;
    for _ in 0..budget.max_passes {
        if clock.out() {
            let cost = tour.cost();
            return Ok((tour.order, cost, false));
        }
        // 2-opt passes are cheap (N^2 / 2 moves); the Or-opt pass (3 N^2 moves) runs
        // only once 2-opt has nothing left.
        let improved = tour.two_opt_pass()
            || matches!(moves, Moves::WithOrOpt(near) if tour.or_opt_pass(near));
        if !improved {
            let cost = tour.cost();
            return Ok((tour.order, cost, true));
        }
    }
    let cost = tour.cost();
    Ok((tour.order, cost, false))
}

fn trivial(problem: &Problem) -> Option<Solution> {
    (problem.len() <= 2).then(|| {
        let order = nearest_neighbour(problem);
        Solution {
            expected_cost: problem.cost_unchecked(&order),
            order,
            status: SolveStatus::Optimal,
        }
    })
}

/// The paper's method: nearest-neighbour start, then 2-opt reversals until no move
/// improves or the pass budget is spent.
#[derive(Debug, Clone, Copy, Default)]
pub struct TwoOpt;

impl VisitOrderSolver for TwoOpt {
    fn solve(&self, problem: &Problem, budget: &Budget) -> Result<Solution, PlanError> {
        if let Some(s) = trivial(problem) {
            return Ok(s);
        }
        let clock = Clock {
            start: Instant::now(),
            limit: budget.time_limit,
        };
        let (order, cost, converged) = local_search(
            problem,
            nearest_neighbour(problem),
            Moves::TwoOpt,
            budget,
            &clock,
        )?;
        Ok(Solution {
            order,
            expected_cost: cost,
            status: SolveStatus::local(converged),
        })
    }
    fn name(&self) -> &'static str {
        "two-opt"
    }
}

/// The default heuristic: from several starts (nearest neighbour, probability per
/// distance, `random_starts` seeded random orders), alternate 2-opt and Or-opt passes
/// to a local optimum; keep the best.
#[derive(Debug, Clone, Copy)]
pub struct LongHorizon {
    /// Random starts besides the two greedy ones.
    pub random_starts: usize,
    /// Seed of the random starts.
    pub seed: u64,
}

impl Default for LongHorizon {
    fn default() -> Self {
        Self {
            random_starts: 2,
            seed: 0,
        }
    }
}

impl VisitOrderSolver for LongHorizon {
    fn solve(&self, problem: &Problem, budget: &Budget) -> Result<Solution, PlanError> {
        if let Some(s) = trivial(problem) {
            return Ok(s);
        }
        let clock = Clock {
            start: Instant::now(),
            limit: budget.time_limit,
        };
        let mut starts = vec![
            nearest_neighbour(problem),
            probability_per_distance(problem),
        ];
        starts.extend(
            (0..self.random_starts as u64)
                .map(|k| random_order(problem, self.seed.wrapping_add(k))),
        );
        let lists = (problem.len() > 4 * NEIGHBOURS).then(|| nearest_lists(problem, NEIGHBOURS));
        let mut best: Option<(Vec<usize>, f64)> = None;
        let mut all_converged = true;
        for start in starts {
            if clock.out() && best.is_some() {
                all_converged = false;
                break;
            }
            let (order, cost, converged) = local_search(
                problem,
                start,
                Moves::WithOrOpt(lists.as_deref()),
                budget,
                &clock,
            )?;
            all_converged &= converged;
            if best.as_ref().is_none_or(|(_, c)| cost < *c) {
                best = Some((order, cost));
            }
        }
        let (order, expected_cost) = best.unwrap_or_else(|| {
            let o = nearest_neighbour(problem);
            let c = problem.cost_unchecked(&o);
            (o, c)
        });
        Ok(Solution {
            order,
            expected_cost,
            status: SolveStatus::local(all_converged),
        })
    }
    fn name(&self) -> &'static str {
        "lhp"
    }
}

/// Largest number of candidates (nodes besides the start) [`Exact`] accepts.
pub const MAX_EXACT_CANDIDATES: usize = 16;

/// Exact dynamic programming over subsets of candidates, O(2^N N^2): moving from the
/// last visited node to `j` adds `d(last, j)` times the probability not yet visited.
#[derive(Debug, Clone, Copy, Default)]
pub struct Exact;

impl VisitOrderSolver for Exact {
    fn solve(&self, problem: &Problem, _budget: &Budget) -> Result<Solution, PlanError> {
        if let Some(s) = trivial(problem) {
            return Ok(s);
        }
        let cand: Vec<usize> = (0..problem.len())
            .filter(|&i| i != problem.start())
            .collect();
        let m = cand.len();
        if m > MAX_EXACT_CANDIDATES {
            return Err(PlanError::TooLargeForExact {
                got: m,
                max: MAX_EXACT_CANDIDATES,
            });
        }
        let full = (1usize << m) - 1;
        let mut mass = vec![0.0f64; full + 1];
        for mask in 1..=full {
            let low = mask.trailing_zeros() as usize;
            mass[mask] = mass[mask & (mask - 1)] + problem.p(cand[low]);
        }
        let mut dp = vec![f64::INFINITY; (full + 1) * m];
        let mut parent = vec![u8::MAX; (full + 1) * m];
        for (c, &node) in cand.iter().enumerate() {
            dp[(1 << c) * m + c] = problem.d(problem.start(), node);
        }
        for mask in 1..=full {
            let remaining = 1.0 - mass[mask];
            for last in 0..m {
                let cur = dp[mask * m + last];
                if mask & (1 << last) == 0 || !cur.is_finite() {
                    continue;
                }
                for j in 0..m {
                    if mask & (1 << j) != 0 {
                        continue;
                    }
                    let next = mask | (1 << j);
                    let v = cur + problem.d(cand[last], cand[j]) * remaining;
                    if v < dp[next * m + j] {
                        dp[next * m + j] = v;
                        parent[next * m + j] = last as u8;
                    }
                }
            }
        }
        let (mut last, _) = (0..m)
            .map(|l| (l, dp[full * m + l]))
            .fold((0, f64::INFINITY), |a, x| if x.1 < a.1 { x } else { a });
        let mut mask = full;
        let mut rev = Vec::with_capacity(m);
        loop {
            rev.push(cand[last]);
            let p = parent[mask * m + last];
            mask &= !(1 << last);
            if p == u8::MAX {
                break;
            }
            last = p as usize;
        }
        let mut order = vec![problem.start()];
        order.extend(rev.into_iter().rev());
        Ok(Solution {
            expected_cost: problem.cost_unchecked(&order),
            order,
            status: SolveStatus::Optimal,
        })
    }
    fn name(&self) -> &'static str {
        "exact"
    }
}

/// Exact when there are at most `exact_up_to` candidates, [`LongHorizon`] otherwise
/// (without random starts above `few_starts_above` candidates).
#[derive(Debug, Clone, Copy)]
pub struct Auto {
    /// Largest candidate count solved exactly.
    pub exact_up_to: usize,
    /// Above this many candidates only the two greedy starts are used.
    pub few_starts_above: usize,
    /// The heuristic for larger problems.
    pub heuristic: LongHorizon,
}

impl Default for Auto {
    fn default() -> Self {
        Self {
            exact_up_to: 12,
            few_starts_above: 60,
            heuristic: LongHorizon::default(),
        }
    }
}

impl VisitOrderSolver for Auto {
    fn solve(&self, problem: &Problem, budget: &Budget) -> Result<Solution, PlanError> {
        let candidates = problem.len().saturating_sub(1);
        if candidates <= self.exact_up_to.min(MAX_EXACT_CANDIDATES) {
            Exact.solve(problem, budget)
        } else if candidates > self.few_starts_above {
            // Random starts buy little on large instances (the greedy starts are good)
            // and each costs a full local search.
            LongHorizon {
                random_starts: 0,
                ..self.heuristic
            }
            .solve(problem, budget)
        } else {
            self.heuristic.solve(problem, budget)
        }
    }
    fn name(&self) -> &'static str {
        "auto"
    }
}

/// The solver for a name used on the command line and in configuration files.
pub fn solver_by_name(name: &str) -> Option<Box<dyn VisitOrderSolver + Send + Sync>> {
    Some(match name {
        "auto" => Box::new(Auto::default()),
        "two-opt" => Box::new(TwoOpt),
        "lhp" => Box::new(LongHorizon::default()),
        "exact" => Box::new(Exact),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Problem {
        // Four corners of a unit square plus the start in a corner.
        let pts = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
            .map(|(x, y)| nalgebra::Point2::new(x, y));
        let d = crate::euclidean_matrix(&pts);
        Problem::new(0, &d, &[0.0, 0.1, 0.1, 0.8]).unwrap()
    }

    #[test]
    fn exact_prefers_the_likely_corner_first() {
        let s = Exact.solve_default(&square()).unwrap();
        assert_eq!(s.order, vec![0, 3, 2, 1]);
        assert_eq!(s.status, SolveStatus::Optimal);
        // 0.8 * 1 + 0.1 * 2 + 0.1 * 3
        assert!((s.expected_cost - 1.3).abs() < 1e-12);
    }

    #[test]
    fn heuristics_reach_the_optimum_on_a_small_case() {
        for solver in [
            solver_by_name("two-opt").unwrap(),
            solver_by_name("lhp").unwrap(),
            solver_by_name("auto").unwrap(),
        ] {
            let s = solver.solve_default(&square()).unwrap();
            assert!(
                (s.expected_cost - 1.3).abs() < 1e-12,
                "{}: {s:?}",
                solver.name()
            );
        }
        assert!(solver_by_name("nope").is_none());
    }

    #[test]
    fn exact_refuses_too_many_candidates() {
        let n = MAX_EXACT_CANDIDATES + 2;
        let d = vec![vec![1.0; n]; n]
            .into_iter()
            .enumerate()
            .map(|(i, mut r)| {
                r[i] = 0.0;
                r
            })
            .collect::<Vec<_>>();
        let p: Vec<f64> = (0..n)
            .map(|i| if i == 0 { 0.0 } else { 1.0 / (n - 1) as f64 })
            .collect();
        let pr = Problem::new(0, &d, &p).unwrap();
        assert!(matches!(
            Exact.solve_default(&pr),
            Err(PlanError::TooLargeForExact { .. })
        ));
        // Auto hands it to the heuristic.
        assert_eq!(Auto::default().solve_default(&pr).unwrap().order.len(), n);
    }

    #[test]
    fn a_zero_budget_returns_the_start_order_with_its_status() {
        let s = TwoOpt
            .solve(
                &square(),
                &Budget {
                    max_passes: 0,
                    time_limit: None,
                },
            )
            .unwrap();
        assert_eq!(s.status, SolveStatus::BudgetExhausted);
        assert_eq!(s.order, nearest_neighbour(&square()));
    }

    #[test]
    fn one_and_two_nodes() {
        let p = Problem::new(0, &[vec![0.0]], &[0.0]).unwrap();
        assert_eq!(
            LongHorizon::default().solve_default(&p).unwrap().order,
            vec![0]
        );
        let p = Problem::new(1, &[vec![0.0, 2.0], vec![2.0, 0.0]], &[1.0, 0.0]).unwrap();
        let s = TwoOpt.solve_default(&p).unwrap();
        assert_eq!((s.order, s.expected_cost), (vec![1, 0], 2.0));
    }
}
