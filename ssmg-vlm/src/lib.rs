//! Vision-language reasoning for object navigation: what to ask a model about the
//! robot's memory, and how to read its answers. Its inputs are plain data (the policy
//! fills them from the memory graph), so this crate depends on no other ssmg crate.
//!
//! - [`Goal`]: an object category, a text description or an image, with a stable id.
//! - [`NodeContext`] / [`CandidateContext`]: what a prompt shows about a node or a
//!   candidate object; [`NodeContext::digest`] tells when a node changed.
//! - [`prompt`]: every prompt, documented and snapshot-tested.
//! - [`parse`]: answers read from prose, code fences, trailing commas and numbers as
//!   strings; out-of-range values clamped and flagged; unknown ids rejected.
//! - [`ChatModel`] and [`OpenAiClient`] (vLLM, llama.cpp, Ollama, hosted endpoints).
//! - [`Reasoner`] and [`VlmReasoner`]: beliefs and verification with a cache, bounded
//!   corrective retries, a neutral fallback and a [`Ledger`]; with
//!   [`ReasonerConfig::batch_size`] above 1, one question scores a batch of nodes
//!   ([`prompt::node_beliefs`]), and a reply that leaves nodes out is asked again for
//!   those nodes before they fall back.
//! - [`perceive`]: captions, a view's relevance to a goal and open-vocabulary boxes
//!   from the same chat model ([`perceive::VlmPerception`]), boxes read in the
//!   conventions of Qwen2.5-VL, Qwen2-VL and Gemini ([`perceive::BoxFormat`]).
//! - [`FloorContext`] and [`Reasoner::floor_beliefs`]: in a building of several
//!   floors, one question scores every floor from its digest of objects seen and area
//!   left ([`prompt::floor_beliefs`]).
//!
//! ```
//! use ssmg_vlm::testing::ScriptedModel;
//! use ssmg_vlm::{Goal, NodeContext, NodeKind, ObjectEntry, Reasoner, ReasonerConfig, Source, VlmReasoner};
//! let model = ScriptedModel::new([Ok("A bathroom. {\"belief\": 8, \"reason\": \"a shower\"}".to_string())]);
//! let mut reasoner = VlmReasoner::new(model, ReasonerConfig::default())?;
//! let goal = Goal::Object { category: "towel".into() };
//! let node = NodeContext { node_id: 4, kind: NodeKind::Endpoint, bev_png: None, endpoints: vec![],
//!     objects: vec![ObjectEntry { id: 1, class: "shower".into(), captions: vec!["a glass shower".into()] }] };
//! assert_eq!(reasoner.node_belief(&goal, &node)?.value, 8.0);
//! // Asked again about the unchanged node: the cache answers, the model is not called.
//! assert_eq!(reasoner.node_belief(&goal, &node)?.source, Source::Cache);
//! assert_eq!(reasoner.ledger().calls, 1);
//! # Ok::<(), ssmg_vlm::VlmError>(())
//! ```

mod chat;
mod client;
mod error;
mod goal;
pub mod parse;
pub mod perceive;
pub mod prompt;
mod reasoner;
#[cfg(feature = "testing")]
pub mod testing;

pub use chat::{ChatModel, ChatRequest, ChatResponse, Message, Part, Role, Usage};
pub use client::{ClientStats, OpenAiClient, OpenAiConfig};
pub use error::{ParseError, VlmError};
pub use goal::{
    CandidateContext, CandidateView, EndpointEvidence, FloorContext, Goal, GoalId, NodeContext,
    NodeKind, ObjectEntry,
};
pub use reasoner::{
    Belief, Ledger, NoReasoner, Reasoner, ReasonerConfig, Source, VerdictInput, Verification,
    VlmReasoner,
};
