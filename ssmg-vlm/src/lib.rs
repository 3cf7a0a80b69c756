//! Vision-language reasoning for object navigation: goals, prompts, answers.
//!
//! Not built yet. This crate will own: goals (object category, text description,
//! image); the prompt inputs built from memory-graph subgraphs; the prompt templates;
//! robust parsing of model answers; the `ChatModel` seam with an OpenAI-compatible
//! client; and the `Reasoner` seam that turns node contexts into beliefs. It depends on
//! no other ssmg crate.
