//! The reasoner seam and the VLM-backed reasoner.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::chat::{ChatModel, ChatRequest, Message, Part, Role};
use crate::goal::{CandidateContext, FloorContext, Goal, GoalId, NodeContext};
use crate::{VlmError, parse, prompt};

/// Where a belief came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The model answered.
    Model,
    /// The same question about an unchanged node was answered before.
    Cache,
    /// The model's answers could not be read; the neutral prior was used.
    Fallback,
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Model => "model",
            Self::Cache => "cache",
            Self::Fallback => "fallback",
        })
    }
}

/// A node's belief that the goal is there, 0 to 10.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    /// The belief.
    pub value: f64,
    /// The model's reason (empty for a fallback).
    pub reason: String,
    /// Objects the model cited.
    pub object_ids: Vec<u64>,
    /// Where it came from.
    pub source: Source,
    /// Whether the model's value was out of range and clamped.
    pub clamped: bool,
}

/// A verdict on a candidate object.
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    /// Whether it is the goal.
    pub is_target: bool,
    /// Confidence, 0 to 1.
    pub confidence: f64,
    /// Where it came from.
    pub source: Source,
}

/// What the navigator asks about memory. Implement it to bring another reasoning
/// method (the examples crate has a simulated one); [`VlmReasoner`] asks a chat model.
pub trait Reasoner {
    /// The belief that `goal` is at `node`.
    fn node_belief(&mut self, goal: &Goal, node: &NodeContext) -> Result<Belief, VlmError>;

    /// Whether `candidate` is the goal.
    fn verify(
        &mut self,
        goal: &Goal,
        candidate: &CandidateContext,
    ) -> Result<Verification, VlmError>;

    /// Beliefs for several nodes, in order. The provided method asks one node at a
    /// time; a reasoner that can score several nodes in one question overrides it and
    /// [`Reasoner::batch_limit`].
    fn node_beliefs(
        &mut self,
        goal: &Goal,
        nodes: &[NodeContext],
    ) -> Vec<Result<Belief, VlmError>> {
        nodes.iter().map(|n| self.node_belief(goal, n)).collect()
    }

    /// Verdicts on several candidates, in order. The provided method asks about one
    /// at a time; a reasoner that can judge several in one question overrides it and
    /// [`Reasoner::batch_limit`].
    fn verify_many(
        &mut self,
        goal: &Goal,
        candidates: &[CandidateContext],
    ) -> Vec<Result<Verification, VlmError>> {
        candidates.iter().map(|c| self.verify(goal, c)).collect()
    }

    /// In a building of several floors, the belief (0 to 10) that `goal` is on each
    /// of `floors`, in order, from one question. Implement it when the reasoner can
    /// judge floors from their digests; the provided method has no answer
    /// ([`VlmError::NoModel`]), and the navigator then orders floors by distance.
    fn floor_beliefs(
        &mut self,
        goal: &Goal,
        floors: &[FloorContext],
    ) -> Result<Vec<Belief>, VlmError> {
        let _ = (goal, floors);
        Err(VlmError::NoModel)
    }

    /// How many nodes one [`Reasoner::node_beliefs`] question, or candidates one
    /// [`Reasoner::verify_many`] question, may carry: callers send batches of at most
    /// this size and count each batch as one question. 1 (the provided value) means one
    /// question per node or candidate.
    fn batch_limit(&self) -> usize {
        1
    }

    /// What of a candidate [`Reasoner::verify`]'s verdict depends on. A verdict on the
    /// same input cannot differ, so callers ask again only when that input changed.
    /// [`VerdictInput::Views`] (the provided value) is always safe; a reasoner that
    /// reads only the class and the captions returns [`VerdictInput::Captions`], and is
    /// then asked again when a caption changes, not at every better-scored view.
    fn verdict_input(&self) -> VerdictInput {
        VerdictInput::Views
    }
}

/// What a verdict on a candidate is read from ([`Reasoner::verdict_input`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum VerdictInput {
    /// Every kept view: its caption, its score and its picture (a vision-language
    /// model).
    Views,
    /// The class and the views' captions alone (a language model over captions).
    Captions,
}

impl std::fmt::Display for VerdictInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Views => "views",
            Self::Captions => "captions",
        })
    }
}

// `&mut T` and `Box<T>` forward every method, the provided ones too: a batching
// reasoner behind a box must not fall back to the one-at-a-time defaults.
macro_rules! forward_reasoner {
    ($($ty:ty),*) => {$(
        impl<T: Reasoner + ?Sized> Reasoner for $ty {
            fn node_belief(&mut self, goal: &Goal, node: &NodeContext) -> Result<Belief, VlmError> {
                (**self).node_belief(goal, node)
            }
            fn verify(
                &mut self,
                goal: &Goal,
                candidate: &CandidateContext,
            ) -> Result<Verification, VlmError> {
                (**self).verify(goal, candidate)
            }
            fn node_beliefs(
                &mut self,
                goal: &Goal,
                nodes: &[NodeContext],
            ) -> Vec<Result<Belief, VlmError>> {
                (**self).node_beliefs(goal, nodes)
            }
            fn verify_many(
                &mut self,
                goal: &Goal,
                candidates: &[CandidateContext],
            ) -> Vec<Result<Verification, VlmError>> {
                (**self).verify_many(goal, candidates)
            }
            fn floor_beliefs(
                &mut self,
                goal: &Goal,
                floors: &[FloorContext],
            ) -> Result<Vec<Belief>, VlmError> {
                (**self).floor_beliefs(goal, floors)
            }
            fn batch_limit(&self) -> usize {
                (**self).batch_limit()
            }
            fn verdict_input(&self) -> VerdictInput {
                (**self).verdict_input()
            }
        }
    )*};
}

forward_reasoner!(&mut T, Box<T>);

/// The reasoner of a robot that has no reasoning model: every question is answered
/// with [`VlmError::NoModel`], and the navigator then uses its own fallbacks (value-map
/// beliefs for nodes, the detector's word for candidates) without reporting a failure.
/// It makes a frontier-exploring baseline out of the full navigator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoReasoner;

impl Reasoner for NoReasoner {
    fn node_belief(&mut self, _goal: &Goal, _node: &NodeContext) -> Result<Belief, VlmError> {
        Err(VlmError::NoModel)
    }
    fn verify(
        &mut self,
        _goal: &Goal,
        _candidate: &CandidateContext,
    ) -> Result<Verification, VlmError> {
        Err(VlmError::NoModel)
    }
}

/// Parameters of [`VlmReasoner`].
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReasonerConfig {
    /// Longest answer, tokens (reasoning comes before the JSON).
    pub max_tokens: u32,
    /// Follow-ups with a corrective message after an unreadable answer.
    pub parse_retries: u32,
    /// The belief used when no answer can be read: the middle of the scale, so an
    /// unreadable node is neither preferred nor ruled out.
    pub neutral_belief: f64,
    /// The confidence of a fallback verification (its verdict is "not the target").
    pub neutral_confidence: f64,
    /// Nodes scored, or candidates judged, by one question
    /// ([`Reasoner::node_beliefs`] with [`prompt::node_beliefs`],
    /// [`Reasoner::verify_many`] with [`prompt::verifications`]); 1 asks one question
    /// per node or candidate with the single prompts.
    pub batch_size: usize,
}

impl Default for ReasonerConfig {
    fn default() -> Self {
        Self {
            max_tokens: 768,
            parse_retries: 2,
            neutral_belief: 5.0,
            neutral_confidence: 0.5,
            batch_size: 1,
        }
    }
}

/// What a reasoner has done, for logs and the benchmark's "VLM calls per subtask".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ledger {
    /// Completions asked of the model (corrective follow-ups included).
    pub calls: u64,
    /// Beliefs answered from the cache.
    pub cache_hits: u64,
    /// Corrective follow-ups after unreadable answers.
    pub parse_retries: u64,
    /// Transport retries inside completions that succeeded (HTTP 429 / 5xx, timeouts,
    /// broken connections), as the model reports them.
    pub transport_retries: u64,
    /// Questions that ended in the fallback.
    pub fallbacks: u64,
    /// Questions that failed in transport (HTTP errors, timeouts) after the client's
    /// own retries.
    pub transport_failures: u64,
    /// Answers whose values were clamped.
    pub clamped: u64,
    /// Time spent waiting for the model.
    pub latency: Duration,
    /// Prompt tokens the server reported.
    pub prompt_tokens: u64,
    /// Completion tokens the server reported.
    pub completion_tokens: u64,
}

/// A [`Reasoner`] that asks a [`ChatModel`] with the prompts of [`crate::prompt`],
/// reads the answers with [`crate::parse`], caches beliefs by (goal, node digest) so an
/// unchanged node is never asked twice about one goal, and keeps a [`Ledger`].
#[derive(Debug)]
pub struct VlmReasoner<C: ChatModel> {
    model: C,
    config: ReasonerConfig,
    cache: HashMap<(GoalId, u64), Belief>,
    /// Floor answers by (goal, digest of every floor's digest).
    floor_cache: HashMap<(GoalId, u64), Vec<Belief>>,
    ledger: Ledger,
}

impl<C: ChatModel> VlmReasoner<C> {
    /// A reasoner over `model`.
    pub fn new(model: C, config: ReasonerConfig) -> Result<Self, VlmError> {
        let rules = [
            ("max_tokens", config.max_tokens > 0, "at least 1"),
            (
                "neutral_belief",
                (0.0..=10.0).contains(&config.neutral_belief),
                "0 to 10",
            ),
            (
                "neutral_confidence",
                (0.0..=1.0).contains(&config.neutral_confidence),
                "0 to 1",
            ),
            ("batch_size", config.batch_size > 0, "at least 1"),
        ];
        if let Some((field, _, rule)) = rules.into_iter().find(|r| !r.1) {
            return Err(VlmError::Config(format!(
                "ReasonerConfig::{field} must be {rule}"
            )));
        }
        Ok(Self {
            model,
            config,
            cache: HashMap::new(),
            floor_cache: HashMap::new(),
            ledger: Ledger::default(),
        })
    }

    /// The counters.
    pub const fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    /// The model.
    pub const fn model(&self) -> &C {
        &self.model
    }

    /// Forgets cached beliefs (they stay valid otherwise: keys include the content).
    pub fn clear_cache(&mut self) {
        self.cache.clear();
        self.floor_cache.clear();
    }

    /// One completion, with the ledger kept.
    fn complete(&mut self, messages: &[Message]) -> Result<String, VlmError> {
        let request = ChatRequest {
            messages: messages.to_vec(),
            max_tokens: self.config.max_tokens,
            temperature: 0.0,
        };
        self.ledger.calls += 1;
        let t = Instant::now();
        let answer = self.model.complete(&request);
        self.ledger.latency += t.elapsed();
        let answer = answer.inspect_err(|_| self.ledger.transport_failures += 1)?;
        self.ledger.transport_retries += u64::from(answer.attempts.saturating_sub(1));
        if let Some(u) = answer.usage {
            self.ledger.prompt_tokens += u.prompt_tokens;
            self.ledger.completion_tokens += u.completion_tokens;
        }
        Ok(answer.text)
    }

    /// Asks, re-asking with a correction while the answer cannot be read. `Ok(None)`
    /// when every answer was unreadable (the caller counts its fallback).
    fn ask<T>(
        &mut self,
        messages: Vec<Message>,
        read: impl Fn(&str) -> Result<T, crate::ParseError>,
    ) -> Result<Option<T>, VlmError> {
        let mut messages = messages;
        for round in 0..=self.config.parse_retries {
            let text = self.complete(&messages)?;
            match read(&text) {
                Ok(v) => return Ok(Some(v)),
                Err(problem) => {
                    if round < self.config.parse_retries {
                        self.ledger.parse_retries += 1;
                        messages.push(Message {
                            role: Role::Assistant,
                            parts: vec![Part::Text(text)],
                        });
                        messages.push(prompt::correction(&problem.to_string()));
                    }
                }
            }
        }
        Ok(None)
    }

    /// Asks one batch question about the items `asked` (distinct ids, each with the
    /// ids it may cite); the items the answer leaves out, or answers unreadably, are
    /// asked for again in the same conversation with `correction`, up to the parse
    /// retries. What was read, by id.
    fn ask_each<T>(
        &mut self,
        messages: Vec<Message>,
        asked: &[(u64, Vec<u64>)],
        read: impl Fn(&str, &[(u64, Vec<u64>)]) -> Result<Vec<(u64, T)>, crate::ParseError>,
        correction: impl Fn(&[u64]) -> Message,
    ) -> Result<HashMap<u64, T>, VlmError> {
        let mut messages = messages;
        let mut got: HashMap<u64, T> = HashMap::new();
        for round in 0..=self.config.parse_retries {
            let missing: Vec<(u64, Vec<u64>)> = asked
                .iter()
                .filter(|(id, _)| !got.contains_key(id))
                .cloned()
                .collect();
            let text = self.complete(&messages)?;
            if let Ok(entries) = read(&text, &missing) {
                got.extend(entries);
            }
            let still: Vec<u64> = missing
                .iter()
                .map(|(id, _)| *id)
                .filter(|id| !got.contains_key(id))
                .collect();
            if still.is_empty() {
                break;
            }
            if round < self.config.parse_retries {
                self.ledger.parse_retries += 1;
                messages.push(Message {
                    role: Role::Assistant,
                    parts: vec![Part::Text(text)],
                });
                messages.push(correction(&still));
            }
        }
        Ok(got)
    }

    /// Scores `nodes` (distinct ids) with one batch prompt; those still missing after
    /// the retries get the neutral fallback.
    fn ask_batch(&mut self, goal: &Goal, nodes: &[&NodeContext]) -> Result<Vec<Belief>, VlmError> {
        let asked: Vec<(u64, Vec<u64>)> =
            nodes.iter().map(|n| (n.node_id, n.object_ids())).collect();
        let owned: Vec<NodeContext> = nodes.iter().map(|&n| n.clone()).collect();
        let mut got = self.ask_each(
            prompt::node_beliefs(goal, &owned),
            &asked,
            parse::parse_beliefs,
            prompt::batch_correction,
        )?;
        Ok(asked
            .iter()
            .map(|(id, _)| self.belief_of(got.remove(id)))
            .collect())
    }

    /// Judges `candidates` (distinct ids) with one batch prompt; those still missing
    /// after the retries get the fallback verdict.
    fn verify_batch(
        &mut self,
        goal: &Goal,
        candidates: &[&CandidateContext],
    ) -> Result<Vec<Verification>, VlmError> {
        let asked: Vec<(u64, Vec<u64>)> = candidates
            .iter()
            .map(|c| (c.object_id, Vec::new()))
            .collect();
        let owned: Vec<CandidateContext> = candidates.iter().map(|&c| c.clone()).collect();
        let mut got = self.ask_each(
            prompt::verifications(goal, &owned),
            &asked,
            |answer, missing| {
                let ids: Vec<u64> = missing.iter().map(|(id, _)| *id).collect();
                parse::parse_verifications(answer, &ids)
            },
            prompt::verdicts_correction,
        )?;
        Ok(asked
            .iter()
            .map(|(id, _)| self.verdict_of(got.remove(id)))
            .collect())
    }

    /// A verdict from a readable answer, or the fallback "not the target" (counted).
    fn verdict_of(&mut self, parsed: Option<crate::parse::ParsedVerification>) -> Verification {
        let Some(p) = parsed else {
            self.ledger.fallbacks += 1;
            return Verification {
                is_target: false,
                confidence: self.config.neutral_confidence,
                source: Source::Fallback,
            };
        };
        self.ledger.clamped += u64::from(p.clamped);
        Verification {
            is_target: p.is_target,
            confidence: p.confidence,
            source: Source::Model,
        }
    }

    /// `ids` split into batches of at most the batch size, each of distinct ids (so
    /// that an answer is unambiguous), in order.
    fn batches(&self, ids: impl Iterator<Item = (usize, u64)>) -> Vec<Vec<usize>> {
        let mut batches: Vec<Vec<(usize, u64)>> = Vec::new();
        for (i, id) in ids {
            match batches.last_mut() {
                Some(b) if b.len() < self.config.batch_size && b.iter().all(|(_, k)| *k != id) => {
                    b.push((i, id));
                }
                _ => batches.push(vec![(i, id)]),
            }
        }
        batches
            .into_iter()
            .map(|b| b.into_iter().map(|(i, _)| i).collect())
            .collect()
    }

    /// A belief from a readable answer, or the neutral fallback (counted).
    fn belief_of(&mut self, parsed: Option<crate::parse::ParsedBelief>) -> Belief {
        let Some(p) = parsed else {
            self.ledger.fallbacks += 1;
            return Belief {
                value: self.config.neutral_belief,
                reason: String::new(),
                object_ids: Vec::new(),
                source: Source::Fallback,
                clamped: false,
            };
        };
        self.ledger.clamped += u64::from(p.clamped);
        Belief {
            value: p.belief,
            reason: p.reason,
            object_ids: p.object_ids,
            source: Source::Model,
            clamped: p.clamped,
        }
    }

    fn cached(&mut self, goal: &Goal, node: &NodeContext) -> Option<Belief> {
        let b = self.cache.get(&(goal.id(), node.digest()))?;
        self.ledger.cache_hits += 1;
        Some(Belief {
            source: Source::Cache,
            ..b.clone()
        })
    }

    fn remember(&mut self, goal: &Goal, node: &NodeContext, belief: &Belief) {
        // Fallbacks are not cached: a later question may get a readable answer.
        if belief.source == Source::Model {
            self.cache
                .insert((goal.id(), node.digest()), belief.clone());
        }
    }
}

impl<C: ChatModel> Reasoner for VlmReasoner<C> {
    fn floor_beliefs(
        &mut self,
        goal: &Goal,
        floors: &[FloorContext],
    ) -> Result<Vec<Belief>, VlmError> {
        let mut h = crate::goal::Fnv::new();
        for f in floors {
            h.write(&f.digest().to_le_bytes());
        }
        let key = (goal.id(), h.finish());
        if let Some(kept) = self.floor_cache.get(&key) {
            self.ledger.cache_hits += 1;
            return Ok(kept
                .iter()
                .map(|b| Belief {
                    source: Source::Cache,
                    ..b.clone()
                })
                .collect());
        }
        let asked: Vec<(u64, Vec<u64>)> =
            floors.iter().map(|f| (f.floor, f.object_ids())).collect();
        let mut got = self.ask_each(
            prompt::floor_beliefs(goal, floors),
            &asked,
            parse::parse_floor_beliefs,
            prompt::floors_correction,
        )?;
        let beliefs: Vec<Belief> = asked
            .iter()
            .map(|(id, _)| self.belief_of(got.remove(id)))
            .collect();
        // Fallbacks are not kept: the same question may be read next time.
        if beliefs.iter().all(|b| b.source == Source::Model) {
            self.floor_cache.insert(key, beliefs.clone());
        }
        Ok(beliefs)
    }

    fn node_belief(&mut self, goal: &Goal, node: &NodeContext) -> Result<Belief, VlmError> {
        if let Some(b) = self.cached(goal, node) {
            return Ok(b);
        }
        let ids = node.object_ids();
        let parsed = self.ask(prompt::node_belief(goal, node), |a| {
            parse::parse_belief(a, &ids)
        })?;
        let belief = self.belief_of(parsed);
        self.remember(goal, node, &belief);
        Ok(belief)
    }

    fn node_beliefs(
        &mut self,
        goal: &Goal,
        nodes: &[NodeContext],
    ) -> Vec<Result<Belief, VlmError>> {
        let mut out: Vec<Option<Result<Belief, VlmError>>> = vec![None; nodes.len()];
        let mut todo: Vec<(usize, u64)> = Vec::new();
        for (i, node) in nodes.iter().enumerate() {
            match self.cached(goal, node) {
                Some(b) => out[i] = Some(Ok(b)),
                None => todo.push((i, node.node_id)),
            }
        }
        let batches = self.batches(todo.into_iter());
        in_batches(
            self,
            &mut out,
            batches,
            |r, i| r.node_belief(goal, &nodes[i]),
            |r, batch| {
                let members: Vec<&NodeContext> = batch.iter().map(|&i| &nodes[i]).collect();
                let beliefs = r.ask_batch(goal, &members)?;
                for (&i, b) in batch.iter().zip(&beliefs) {
                    r.remember(goal, &nodes[i], b);
                }
                Ok(beliefs)
            },
        );
        filled(out, "node")
    }

    fn batch_limit(&self) -> usize {
        self.config.batch_size
    }

    fn verify(
        &mut self,
        goal: &Goal,
        candidate: &CandidateContext,
    ) -> Result<Verification, VlmError> {
        let parsed = self.ask(
            prompt::verification(goal, candidate),
            parse::parse_verification,
        )?;
        Ok(self.verdict_of(parsed))
    }

    fn verify_many(
        &mut self,
        goal: &Goal,
        candidates: &[CandidateContext],
    ) -> Vec<Result<Verification, VlmError>> {
        let mut out: Vec<Option<Result<Verification, VlmError>>> = vec![None; candidates.len()];
        let batches = self.batches(candidates.iter().map(|c| c.object_id).enumerate());
        in_batches(
            self,
            &mut out,
            batches,
            |r, i| r.verify(goal, &candidates[i]),
            |r, batch| {
                let members: Vec<&CandidateContext> =
                    batch.iter().map(|&i| &candidates[i]).collect();
                r.verify_batch(goal, &members)
            },
        );
        filled(out, "candidate")
    }
}

/// Answers each batch of indices into `out`: a batch of one by `single`, a larger one
/// at once by `batch` (whose failure fails each of its items).
fn in_batches<R, T>(
    reasoner: &mut R,
    out: &mut [Option<Result<T, VlmError>>],
    batches: Vec<Vec<usize>>,
    single: impl Fn(&mut R, usize) -> Result<T, VlmError>,
    batch: impl Fn(&mut R, &[usize]) -> Result<Vec<T>, VlmError>,
) {
    for members in batches {
        if let [i] = members[..] {
            out[i] = Some(single(reasoner, i));
            continue;
        }
        match batch(reasoner, &members) {
            Ok(answers) => {
                for (&i, a) in members.iter().zip(answers) {
                    out[i] = Some(Ok(a));
                }
            }
            Err(e) => {
                for &i in &members {
                    out[i] = Some(Err(e.clone()));
                }
            }
        }
    }
}

/// Every slot's answer; a slot no batch filled (not reached: each index is in one
/// batch) is a protocol error rather than a panic.
fn filled<T>(out: Vec<Option<Result<T, VlmError>>>, item: &str) -> Vec<Result<T, VlmError>> {
    out.into_iter()
        .map(|a| a.unwrap_or_else(|| Err(VlmError::Protocol(format!("no answer for this {item}")))))
        .collect()
}
