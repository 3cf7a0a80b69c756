/// Everything that can go wrong in `ssmg-vlm`. Messages never contain the API key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum VlmError {
    /// The model's answer could not be read.
    #[error("unreadable answer: {0}")]
    Parse(#[from] ParseError),
    /// The server answered with an HTTP error status (after the retries).
    #[error("server answered HTTP {status}: {body}")]
    Http {
        /// The status code.
        status: u16,
        /// The start of the response body.
        body: String,
    },
    /// No complete answer within the timeout (after the retries).
    #[error("no answer within {0:?}")]
    Timeout(std::time::Duration),
    /// The connection failed or broke (after the retries).
    #[error("transport failed: {0}")]
    Transport(String),
    /// The server's reply was not a chat completion.
    #[error("malformed completion: {0}")]
    Protocol(String),
    /// The client or reasoner configuration is invalid.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A chat model implemented by the caller failed (a Python model's exception, say).
    #[error("the model failed: {0}")]
    Model(String),
    /// No model is configured ([`crate::NoReasoner`]): the caller uses its own
    /// fallback, and this is not a failure to report.
    #[error("no reasoning model is configured")]
    NoModel,
}

/// Why an answer could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ParseError {
    /// The answer was empty.
    #[error("the answer is empty")]
    Empty,
    /// No JSON object could be found in the answer (or it was cut off).
    #[error("no JSON object in the answer")]
    NoJson,
    /// A JSON object was found but lacks a required field, or it has the wrong type.
    #[error("field {field:?} is missing or not {expected}")]
    Field {
        /// The field.
        field: &'static str,
        /// What it should be.
        expected: &'static str,
    },
    /// The answer names an object id that the prompt did not contain.
    #[error("object id {0} is not in the prompt")]
    UnknownId(u64),
}
