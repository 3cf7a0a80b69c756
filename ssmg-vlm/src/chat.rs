//! The chat-model seam and its message types.

use crate::VlmError;

/// Who speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Instructions.
    System,
    /// The robot's question.
    User,
    /// The model's earlier answer.
    Assistant,
}

/// A piece of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Part {
    /// Text.
    Text(String),
    /// A PNG image.
    ImagePng(Vec<u8>),
}

/// One chat message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Who speaks.
    pub role: Role,
    /// What is said, in order.
    pub parts: Vec<Part>,
}

impl Message {
    /// A text-only message.
    pub fn text(role: Role, text: impl Into<String>) -> Self {
        Self {
            role,
            parts: vec![Part::Text(text.into())],
        }
    }
}

/// One completion request.
#[derive(Debug, Clone, PartialEq)]
pub struct ChatRequest {
    /// The conversation.
    pub messages: Vec<Message>,
    /// Longest answer, tokens.
    pub max_tokens: u32,
    /// Sampling temperature (0 for reproducible answers).
    pub temperature: f32,
}

/// Token counts a server reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Usage {
    /// Prompt tokens.
    pub prompt_tokens: u64,
    /// Completion tokens.
    pub completion_tokens: u64,
}

/// One completion.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChatResponse {
    /// The answer's text.
    pub text: String,
    /// Token usage, if the server reported it.
    pub usage: Option<Usage>,
    /// Requests it took (1 = no retry).
    pub attempts: u32,
}

/// A chat-completion model. Implement it to use another model API; the crate's
/// [`crate::OpenAiClient`] speaks the OpenAI-compatible protocol of vLLM, llama.cpp,
/// Ollama and hosted endpoints.
pub trait ChatModel {
    /// One completion for the request.
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError>;
}

impl<T: ChatModel + ?Sized> ChatModel for &mut T {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        (**self).complete(request)
    }
}

impl<T: ChatModel + ?Sized> ChatModel for Box<T> {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        (**self).complete(request)
    }
}
