//! What `ssmg demo` and the end-to-end tests share: an observer that logs to MCAP,
//! keeps each subtask's trajectory, and reports progress.

use std::io::Write as _;

use indicatif::ProgressBar;
use ssmg_policy::{NavEvent, Navigator, Pose2, StepOutcome};

use crate::log::McapLog;
use crate::sim::{EpisodeObserver, SimBase, SubtaskRecord, TaskGoal};

/// Logs an episode to MCAP (when given a log), keeps trajectories, shows progress.
#[derive(Debug)]
pub struct DemoObserver {
    /// The log, if any.
    pub log: Option<McapLog>,
    /// One trajectory per subtask.
    pub trajectories: Vec<Vec<Pose2>>,
    /// Progress on stderr (hidden when not a terminal).
    pub bar: ProgressBar,
    /// Print one line per subtask on stdout.
    pub print: bool,
    /// The first error writing to stdout (a closed pipe, a full disk): printing
    /// stops, the episode and its log go on, and the caller reports it at the end.
    pub stdout_error: Option<std::io::Error>,
    /// Each navigator step's time, milliseconds.
    pub step_ms: Vec<f64>,
    subtasks: usize,
    goal: String,
}

impl DemoObserver {
    /// An observer for an episode of `subtasks` subtasks.
    pub fn new(log: Option<McapLog>, subtasks: usize, print: bool) -> Self {
        let bar = if print {
            ProgressBar::new_spinner()
        } else {
            ProgressBar::hidden()
        };
        Self {
            log,
            trajectories: Vec::new(),
            bar,
            print,
            stdout_error: None,
            step_ms: Vec::new(),
            subtasks,
            goal: String::new(),
        }
    }
}

impl DemoObserver {
    /// The median and 99th percentile of the navigator's step times, milliseconds
    /// (nearest rank; `None` before the first step).
    pub fn step_percentiles(&self) -> Option<(f64, f64)> {
        let mut v = self.step_ms.clone();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Some((rank(0.5), rank(0.99)))
    }
}

impl EpisodeObserver for DemoObserver {
    fn subtask_started(&mut self, index: usize, goal: &TaskGoal, nav: &Navigator, base: &SimBase) {
        self.trajectories.push(vec![base.pose()]);
        self.goal = goal.describe();
        if let Some(log) = self.log.as_mut() {
            log.subtask_started(index, goal, nav, base);
        }
    }

    fn step(
        &mut self,
        nav: &Navigator,
        base: &SimBase,
        outcome: &StepOutcome,
        events: &[NavEvent],
    ) {
        if let Some(t) = self.trajectories.last_mut() {
            t.push(base.pose());
        }
        if nav.steps().is_multiple_of(10) {
            self.bar.set_message(format!(
                "subtask {}/{} step {} {:?}: {}",
                self.trajectories.len(),
                self.subtasks,
                nav.steps(),
                outcome.stage,
                self.goal
            ));
            self.bar.tick();
        }
        if let Some(log) = self.log.as_mut() {
            log.step(nav, base, outcome, events);
        }
    }

    fn step_time(&mut self, step: std::time::Duration) {
        self.step_ms.push(step.as_secs_f64() * 1e3);
    }

    fn subtask_ended(&mut self, r: &SubtaskRecord, nav: &Navigator, base: &SimBase) {
        if let Some(log) = self.log.as_mut() {
            log.subtask_ended(r, nav, base);
        }
        if self.print {
            let line = format!(
                "[{}/{}] {:<11} {} | {} steps, {:.1} m (shortest {:.1} m), SPL {:.2}, {} VLM calls | {}",
                r.index + 1,
                self.subtasks,
                r.kind.name(),
                if r.success { "success" } else { "FAILED " },
                r.steps,
                r.path_m,
                r.shortest_m,
                r.spl,
                r.vlm_calls,
                r.goal
            );
            let written = self.bar.suspend(|| {
                let mut out = std::io::stdout().lock();
                writeln!(out, "{line}").and_then(|()| out.flush())
            });
            if let Err(e) = written {
                self.print = false;
                self.stdout_error = Some(e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_percentiles_are_nearest_ranks() {
        let mut o = DemoObserver::new(None, 1, false);
        assert_eq!(o.step_percentiles(), None);
        o.step_ms = (1..=100).rev().map(f64::from).collect();
        assert_eq!(o.step_percentiles(), Some((50.0, 99.0)));
        o.step_ms = vec![3.0];
        assert_eq!(o.step_percentiles(), Some((3.0, 3.0)));
    }
}
