//! Test helpers (feature `testing`): a chat model that answers from a script.

use std::collections::VecDeque;

use crate::VlmError;
use crate::chat::{ChatModel, ChatRequest, ChatResponse, Usage};

/// Answers each request with the next scripted reply and records the requests.
#[derive(Debug, Default)]
pub struct ScriptedModel {
    /// Replies still to give, in order.
    pub replies: VecDeque<Result<String, VlmError>>,
    /// Requests received.
    pub requests: Vec<ChatRequest>,
}

impl ScriptedModel {
    /// A model that gives these replies in order.
    pub fn new(replies: impl IntoIterator<Item = Result<String, VlmError>>) -> Self {
        Self {
            replies: replies.into_iter().collect(),
            requests: Vec::new(),
        }
    }
}

impl ChatModel for ScriptedModel {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        self.requests.push(request.clone());
        let reply = self
            .replies
            .pop_front()
            .unwrap_or_else(|| Err(VlmError::Transport("script exhausted".into())))?;
        Ok(ChatResponse {
            text: reply,
            usage: Some(Usage {
                prompt_tokens: 100,
                completion_tokens: 10,
            }),
            attempts: 1,
        })
    }
}
