//! Questions to the reasoner: node beliefs in batches of the reasoner's size, beliefs
//! kept across subtasks and reused while their prompt is unchanged, and the
//! subtask's question budget, after which the value map and the detector answer.

use std::collections::{BTreeMap, HashMap};

use serde::{Deserialize, Serialize};
use ssmg_map::ValueMap;
use ssmg_skeleton::NodeId;
use ssmg_vlm::{Belief, GoalId, NodeContext, Reasoner, Source, VlmError};

use super::events::Events;
use super::view::View;
use super::{NavEvent, NavGoal, Navigator, RecoveryDetail, RecoveryKind, Target};
use crate::config::NavigatorConfig;

/// What the navigator asked its reasoner in one subtask.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Questions {
    /// Belief questions (a batch of nodes is one).
    pub beliefs: u32,
    /// Verification questions.
    pub verifications: u32,
    /// Node beliefs answered from beliefs kept from before, at no question.
    pub reused: u32,
    /// Questions not asked because the budget was spent (a batch counts once).
    pub refused: u32,
}

impl Questions {
    /// Questions asked: beliefs and verifications.
    pub const fn asked(&self) -> u32 {
        self.beliefs + self.verifications
    }
}

/// Node beliefs the model gave, by goal and prompt digest, kept across subtasks.
#[derive(Debug, Default)]
pub(super) struct KeptBeliefs {
    by_prompt: HashMap<(GoalId, u64), Belief>,
}

// Beliefs kept before the store starts afresh: a bound on memory in a long life, far
// above what one building's nodes and goals fill.
const MAX_KEPT_BELIEFS: usize = 1 << 16;

impl KeptBeliefs {
    fn get(&self, goal: GoalId, ctx: &NodeContext) -> Option<&Belief> {
        self.by_prompt.get(&(goal, ctx.digest()))
    }

    fn keep(&mut self, goal: GoalId, ctx: &NodeContext, belief: &Belief) {
        if self.by_prompt.len() >= MAX_KEPT_BELIEFS {
            self.by_prompt.clear();
        }
        self.by_prompt.insert((goal, ctx.digest()), belief.clone());
    }
}

/// Whether a batch's answers cost the model a question: not when the reasoner has no
/// model, nor when it answered the whole batch from its own cache.
pub(super) fn cost_a_question<T>(
    answers: &[Result<T, VlmError>],
    source: impl Fn(&T) -> Source,
) -> bool {
    answers.iter().any(|a| match a {
        Ok(v) => source(v) != Source::Cache,
        Err(e) => *e != VlmError::NoModel,
    })
}

/// Whether one answer for several items (the floor question) cost the model a
/// question, by the same rule as [`cost_a_question`].
pub(super) fn answer_cost_a_question<T>(
    answer: &Result<Vec<T>, VlmError>,
    source: impl Fn(&T) -> Source,
) -> bool {
    match answer {
        Ok(items) => items.iter().any(|v| source(v) != Source::Cache),
        Err(e) => *e != VlmError::NoModel,
    }
}

/// The reasoner with the subtask's question ledger (the budget, the beliefs kept
/// across subtasks) and where its answers are reported: every stage that asks goes
/// through it.
pub(super) struct Asking<'a> {
    pub(super) reasoner: &'a mut (dyn Reasoner + Send),
    pub(super) asked: &'a mut Questions,
    pub(super) kept: &'a mut KeptBeliefs,
    pub(super) events: Events<'a>,
}

impl Asking<'_> {
    /// Whether one more question fits this subtask's budget (`config`'s). The first
    /// refusal is reported once, as [`RecoveryKind::VlmBudgetSpent`], on `target`.
    pub(super) fn may_ask(&mut self, config: &NavigatorConfig, target: Option<Target>) -> bool {
        let Some(budget) = config.vlm_budget else {
            return true;
        };
        if self.asked.asked() < budget {
            return true;
        }
        if self.asked.refused == 0 {
            self.events.recovery(
                RecoveryKind::VlmBudgetSpent,
                target,
                RecoveryDetail::QuestionsSpent {
                    asked: self.asked.asked(),
                },
            );
        }
        self.asked.refused += 1;
        false
    }

    /// Beliefs (0 to 10) for `nodes` of `floor`'s memory with `contexts` (one each;
    /// `None` for a node without one, which gets 0): kept beliefs first, then the
    /// reasoner in batches of its [`ssmg_vlm::Reasoner::batch_limit`], and for a node
    /// the reasoner fails on or that the budget leaves unasked the value map's belief
    /// (`value`; even odds, 5, on another floor: the value map is this floor's).
    #[allow(clippy::too_many_arguments)] // the asker's inputs, each of its own kind
    pub(super) fn beliefs_of(
        &mut self,
        view: &View,
        value: &ValueMap,
        target: Option<Target>,
        goal: &NavGoal,
        floor: usize,
        nodes: &[NodeId],
        contexts: Vec<Option<NodeContext>>,
    ) -> BTreeMap<NodeId, f64> {
        let goal_id = goal.goal.id();
        let mut out = BTreeMap::new();
        let mut ask: Vec<(NodeId, NodeContext)> = Vec::new();
        for (&node, ctx) in nodes.iter().zip(contexts) {
            let Some(ctx) = ctx else {
                out.insert(node, 0.0);
                continue;
            };
            let kept = view
                .config
                .reuse_beliefs
                .then(|| self.kept.get(goal_id, &ctx).cloned())
                .flatten();
            match kept {
                Some(b) => {
                    self.asked.reused += 1;
                    let value = self.heard(floor, node, &b, Source::Cache);
                    out.insert(node, value);
                }
                None => ask.push((node, ctx)),
            }
        }
        let size = self.reasoner.batch_limit().max(1);
        for batch in ask.chunks(size) {
            let answers = if self.may_ask(view.config, target) {
                let contexts: Vec<NodeContext> = batch.iter().map(|(_, c)| c.clone()).collect();
                let answers = self.reasoner.node_beliefs(&goal.goal, &contexts);
                self.asked.beliefs += u32::from(cost_a_question(&answers, |b| b.source));
                answers
            } else {
                vec![Err(VlmError::NoModel); batch.len()]
            };
            for ((node, ctx), answer) in batch.iter().zip(answers) {
                let value = match answer {
                    Ok(b) => {
                        if matches!(b.source, Source::Model | Source::Cache) {
                            self.kept.keep(goal_id, ctx, &b);
                        }
                        self.heard(floor, *node, &b, b.source)
                    }
                    Err(e) => self.value_belief(view, value, floor, *node, &e),
                };
                out.insert(*node, value);
            }
        }
        out
    }

    fn heard(&mut self, floor: usize, node: NodeId, b: &Belief, source: Source) -> f64 {
        self.events.events.push(NavEvent::Belief {
            step: self.events.step,
            floor,
            node,
            value: b.value,
            reason: b.reason.clone(),
            source: Some(source),
        });
        b.value
    }

    /// The value map's belief for a node (scaled to 0 to 10) after the reasoner
    /// failed with `e`; a robot without a reasoning model, or whose budget is spent,
    /// asked nothing, and that is not a failure to report.
    fn value_belief(
        &mut self,
        view: &View,
        value: &ValueMap,
        floor: usize,
        node: NodeId,
        e: &VlmError,
    ) -> f64 {
        let p = (floor == view.floor)
            .then(|| view.memory.graph().node(node).map(|n| n.position_in_world))
            .flatten();
        let v = p
            .and_then(|p| value.median_in_disk(p, 1.0))
            .map_or(5.0, |v| 10.0 * f64::from(v).clamp(0.0, 1.0));
        if *e != VlmError::NoModel {
            self.events.recovery(
                RecoveryKind::ReasonerFailed,
                Some(Target::Node(node)),
                RecoveryDetail::BeliefFailed {
                    error: e.to_string(),
                    fallback: v,
                },
            );
        }
        self.events.events.push(NavEvent::Belief {
            step: self.events.step,
            floor,
            node,
            value: v,
            reason: String::new(),
            source: None,
        });
        v
    }
}

impl Navigator {
    /// Whether one more question fits this subtask's budget ([`Asking::may_ask`]).
    pub(super) fn may_ask(&mut self) -> bool {
        let (view, mut s) = self.split();
        let target = s.targets.current();
        s.asking.may_ask(view.config, target)
    }

    /// Beliefs for `nodes` of `floor`'s memory ([`Asking::beliefs_of`]).
    pub(super) fn beliefs_of(
        &mut self,
        goal: &NavGoal,
        floor: usize,
        nodes: &[NodeId],
        contexts: Vec<Option<NodeContext>>,
    ) -> BTreeMap<NodeId, f64> {
        let (view, mut s) = self.split();
        let target = s.targets.current();
        s.asking
            .beliefs_of(&view, s.value, target, goal, floor, nodes, contexts)
    }
}
