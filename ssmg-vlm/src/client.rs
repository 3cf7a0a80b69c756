//! An OpenAI-compatible chat-completions client (blocking, `ureq`).
//!
//! It speaks the protocol that vLLM, llama.cpp's server, Ollama (`/v1`) and hosted
//! compatible endpoints share: `POST {base_url}/chat/completions` with `model`,
//! `messages` (text, and `image_url` parts with base64 PNG data URLs), `temperature`
//! and `max_tokens`. Text-only messages are sent as plain strings, which older servers
//! require. It retries HTTP 429 and 5xx answers, timeouts and broken connections with
//! exponential backoff (honouring `Retry-After`), and never puts the API key into an
//! error, a log line or its `Debug` output.

use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{Value, json};

use crate::VlmError;
use crate::chat::{ChatModel, ChatRequest, ChatResponse, Part, Role, Usage};

/// Where and how to reach the model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OpenAiConfig {
    /// Base URL up to and including `/v1`, e.g. `http://127.0.0.1:8000/v1` (vLLM),
    /// `http://127.0.0.1:11434/v1` (Ollama), `https://api.example.com/v1`.
    pub base_url: String,
    /// The model name the server knows.
    pub model: String,
    /// Name of the environment variable holding the API key; `None` for servers
    /// without authentication.
    pub api_key_env: Option<String>,
    /// Limit for one request, start to end of the body.
    pub timeout: Duration,
    /// Retries after the first attempt.
    pub max_retries: u32,
    /// First backoff; doubled per retry.
    pub backoff_initial: Duration,
    /// Longest backoff (also caps `Retry-After`).
    pub backoff_max: Duration,
}

impl Default for OpenAiConfig {
    fn default() -> Self {
        Self {
            base_url: "http://127.0.0.1:8000/v1".into(),
            model: "Qwen/Qwen2.5-VL-7B-Instruct".into(),
            api_key_env: None,
            timeout: Duration::from_secs(120),
            max_retries: 3,
            backoff_initial: Duration::from_millis(500),
            backoff_max: Duration::from_secs(8),
        }
    }
}

/// The API key; its `Debug` never shows it.
#[derive(Clone)]
struct Secret(String);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("<redacted>")
    }
}

/// Counters of one client, for the reasoner's ledger.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClientStats {
    /// HTTP requests sent (retries included).
    pub requests: u64,
    /// Retries.
    pub retries: u64,
    /// Completions that failed after all retries.
    pub failures: u64,
}

/// The client. Cheap to keep; one per model endpoint.
#[derive(Debug)]
pub struct OpenAiClient {
    config: OpenAiConfig,
    key: Option<Secret>,
    agent: ureq::Agent,
    stats: ClientStats,
}

enum Attempt {
    Done(ChatResponse),
    Retry(VlmError, Option<Duration>),
    Fail(VlmError),
}

/// Whether a base URL is one the client can connect to: `http` or `https`, a host, and
/// a port (if given) from 1 to 65535. The rest is the server's to judge.
fn check_base_url(url: &str) -> Result<(), String> {
    let rest = url
        .strip_prefix("http://")
        .or_else(|| url.strip_prefix("https://"))
        .ok_or("not an http(s) URL")?;
    let authority = rest.split(['/', '?', '#']).next().unwrap_or_default();
    let host_port = authority.rsplit_once('@').map_or(authority, |(_, h)| h);
    let (host, port) = match host_port.strip_prefix('[') {
        // [::1]:8000
        Some(v6) => {
            let (host, after) = v6.split_once(']').ok_or("an unclosed [ in the host")?;
            (host, after.strip_prefix(':'))
        }
        None => match host_port.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (host_port, None),
        },
    };
    if host.is_empty() {
        return Err("no host".into());
    }
    if let Some(p) = port
        && !matches!(p.parse::<u32>(), Ok(1..=65535))
    {
        return Err(format!("invalid port {p:?} (1 to 65535)"));
    }
    Ok(())
}

impl OpenAiClient {
    /// A client; reads the API key from the named environment variable now (an error
    /// names the variable, never its value).
    pub fn new(config: OpenAiConfig) -> Result<Self, VlmError> {
        check_base_url(&config.base_url)
            .map_err(|why| VlmError::Config(format!("base_url {:?}: {why}", config.base_url)))?;
        if config.timeout.is_zero() {
            return Err(VlmError::Config("timeout must be above 0".into()));
        }
        if config.model.trim().is_empty() {
            return Err(VlmError::Config("model is empty".into()));
        }
        let key = match &config.api_key_env {
            None => None,
            Some(name) => match std::env::var(name) {
                Ok(v) if !v.trim().is_empty() => Some(Secret(v.trim().to_owned())),
                _ => {
                    return Err(VlmError::Config(format!(
                        "environment variable {name} is not set"
                    )));
                }
            },
        };
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(config.timeout))
            .http_status_as_error(false)
            .build()
            .into();
        Ok(Self {
            config,
            key,
            agent,
            stats: ClientStats::default(),
        })
    }

    /// The configuration.
    pub const fn config(&self) -> &OpenAiConfig {
        &self.config
    }

    /// Counters since the client was made.
    pub const fn stats(&self) -> ClientStats {
        self.stats
    }

    /// The request body for a chat request.
    pub fn body(&self, request: &ChatRequest) -> Value {
        let messages: Vec<Value> = request
            .messages
            .iter()
            .map(|m| {
                let role = match m.role {
                    Role::System => "system",
                    Role::User => "user",
                    Role::Assistant => "assistant",
                };
                let text_only = m.parts.iter().all(|p| matches!(p, Part::Text(_)));
                let content = if text_only {
                    Value::String(m.parts.iter().map(|p| if let Part::Text(t) = p { t.as_str() } else { "" }).collect::<Vec<_>>().join("\n"))
                } else {
                    Value::Array(
                        m.parts
                            .iter()
                            .map(|p| match p {
                                Part::Text(t) => json!({"type": "text", "text": t}),
                                Part::ImagePng(b) => json!({"type": "image_url", "image_url": {"url": format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(b))}}),
                            })
                            .collect(),
                    )
                };
                json!({"role": role, "content": content})
            })
            .collect();
        json!({"model": self.config.model, "messages": messages, "temperature": request.temperature, "max_tokens": request.max_tokens})
    }

    fn attempt(&mut self, body: &Value) -> Attempt {
        let url = format!(
            "{}/chat/completions",
            self.config.base_url.trim_end_matches('/')
        );
        let mut req = self
            .agent
            .post(&url)
            .header("Content-Type", "application/json");
        if let Some(k) = &self.key {
            req = req.header("Authorization", &format!("Bearer {}", k.0));
        }
        self.stats.requests += 1;
        let started = Instant::now();
        let mut resp = match req.send_json(body) {
            Ok(r) => r,
            Err(e) => return Attempt::Retry(self.transport_error(&e, started), None),
        };
        let status = resp.status().as_u16();
        let retry_after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<u64>().ok())
            .map(Duration::from_secs);
        let text = match resp.body_mut().read_to_string() {
            Ok(t) => t,
            Err(e) => return Attempt::Retry(self.transport_error(&e, started), None),
        };
        if status == 429 || status >= 500 {
            return Attempt::Retry(
                VlmError::Http {
                    status,
                    body: snippet(&text),
                },
                retry_after,
            );
        }
        if !(200..300).contains(&status) {
            return Attempt::Fail(VlmError::Http {
                status,
                body: snippet(&text),
            });
        }
        match completion(&text) {
            Ok((text, usage)) => Attempt::Done(ChatResponse {
                text,
                usage,
                attempts: 0,
            }),
            Err(e) => Attempt::Fail(e),
        }
    }

    fn transport_error(&self, e: &ureq::Error, started: Instant) -> VlmError {
        match e {
            ureq::Error::Timeout(_) => VlmError::Timeout(self.config.timeout),
            _ if started.elapsed() >= self.config.timeout => VlmError::Timeout(self.config.timeout),
            // ureq's messages name the host and the failure, never our headers.
            other => VlmError::Transport(other.to_string()),
        }
    }
}

impl ChatModel for OpenAiClient {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        let body = self.body(request);
        let mut backoff = self.config.backoff_initial;
        let mut attempt = 0;
        loop {
            attempt += 1;
            match self.attempt(&body) {
                Attempt::Done(mut r) => {
                    r.attempts = attempt;
                    return Ok(r);
                }
                Attempt::Retry(_, after) if attempt <= self.config.max_retries => {
                    self.stats.retries += 1;
                    std::thread::sleep(after.unwrap_or(backoff).min(self.config.backoff_max));
                    backoff = (backoff * 2).min(self.config.backoff_max);
                }
                Attempt::Fail(e) | Attempt::Retry(e, _) => {
                    self.stats.failures += 1;
                    return Err(e);
                }
            }
        }
    }
}

/// The answer text and usage of a chat-completion response body.
fn completion(body: &str) -> Result<(String, Option<Usage>), VlmError> {
    let v: Value = serde_json::from_str(body)
        .map_err(|e| VlmError::Protocol(format!("body is not JSON: {e}")))?;
    let content = v
        .pointer("/choices/0/message/content")
        .ok_or_else(|| VlmError::Protocol("no choices[0].message.content".into()))?;
    let text = match content {
        Value::String(s) => s.clone(),
        // Some servers answer with content parts.
        Value::Array(parts) => parts
            .iter()
            .filter_map(|p| p.get("text").and_then(Value::as_str))
            .collect::<Vec<_>>()
            .join(""),
        Value::Null => String::new(),
        other => return Err(VlmError::Protocol(format!("content is {other}"))),
    };
    let usage = v.get("usage").map(|u| Usage {
        prompt_tokens: u.get("prompt_tokens").and_then(Value::as_u64).unwrap_or(0),
        completion_tokens: u
            .get("completion_tokens")
            .and_then(Value::as_u64)
            .unwrap_or(0),
    });
    Ok((text, usage))
}

fn snippet(text: &str) -> String {
    text.chars().take(200).collect()
}
