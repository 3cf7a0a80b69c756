//! Integration tests of `ssmg-vlm`: the client over real HTTP against a scripted
//! server on 127.0.0.1, the reasoner's retries, cache, fallback and ledger, prompt
//! snapshots, and parser properties.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use proptest::prelude::*;
use ssmg_vlm::{
    Belief, CandidateContext, CandidateView, ChatModel, ChatRequest, EndpointEvidence,
    FloorContext, Goal, Message, NodeContext, NodeKind, ObjectEntry, OpenAiClient, OpenAiConfig,
    Reasoner, ReasonerConfig, Role, Source, Verification, VlmError, VlmReasoner, parse, prompt,
    testing::ScriptedModel,
};

/// What the scripted server does with one request.
#[derive(Clone)]
enum Reply {
    /// Status and a chat-completion body whose content is this text.
    Content(u16, String),
    /// Status and a raw body.
    Raw(u16, String),
    /// Headers promising a long body, half of it, then the connection closes.
    CloseMidBody,
    /// Read the request, then say nothing for this long.
    Hang(Duration),
}

struct Server {
    url: String,
    requests: Arc<Mutex<Vec<(String, String)>>>,
}

/// A server on an ephemeral port that answers requests with `replies` in order, and
/// records each request's head and body. It stops after the last reply.
fn server(replies: Vec<Reply>) -> Server {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    let requests = Arc::new(Mutex::new(Vec::new()));
    let log = Arc::clone(&requests);
    std::thread::spawn(move || {
        for reply in replies {
            let Ok((stream, _)) = listener.accept() else {
                return;
            };
            handle(stream, &reply, &log);
        }
    });
    Server { url, requests }
}

fn handle(mut stream: TcpStream, reply: &Reply, log: &Mutex<Vec<(String, String)>>) {
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let mut head = String::new();
    let mut length = 0usize;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            return;
        }
        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
            length = v.trim().parse().unwrap_or(0);
        }
        head.push_str(&line);
        if line == "\r\n" {
            break;
        }
    }
    let mut body = vec![0u8; length];
    reader.read_exact(&mut body).unwrap();
    log.lock()
        .unwrap()
        .push((head, String::from_utf8_lossy(&body).into_owned()));
    let send = |stream: &mut TcpStream, status: u16, body: &str| {
        let _ = write!(
            stream,
            "HTTP/1.1 {status} X\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        );
    };
    match reply {
        Reply::Content(status, text) => {
            let body = serde_json::json!({"choices": [{"message": {"role": "assistant", "content": text}}], "usage": {"prompt_tokens": 120, "completion_tokens": 30}});
            send(&mut stream, *status, &body.to_string());
        }
        Reply::Raw(status, body) => send(&mut stream, *status, body),
        Reply::CloseMidBody => {
            let _ = write!(
                stream,
                "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: 500\r\n\r\n{{\"choices\": [{{\"mess"
            );
        }
        Reply::Hang(d) => std::thread::sleep(*d),
    }
    let _ = stream.flush();
}

fn client(url: &str) -> OpenAiClient {
    OpenAiClient::new(OpenAiConfig {
        base_url: url.to_owned(),
        model: "test-vl".into(),
        api_key_env: None,
        timeout: Duration::from_millis(800),
        max_retries: 2,
        backoff_initial: Duration::from_millis(10),
        backoff_max: Duration::from_millis(50),
    })
    .unwrap()
}

fn goal() -> Goal {
    Goal::Object {
        category: "towel".into(),
    }
}

fn bathroom() -> NodeContext {
    NodeContext {
        node_id: 7,
        kind: NodeKind::Endpoint,
        objects: vec![
            ObjectEntry {
                id: 3,
                class: "shower".into(),
                captions: vec!["a glass shower cabin".into()],
            },
            ObjectEntry {
                id: 4,
                class: "sink".into(),
                captions: vec!["a white sink under a mirror".into(), "a sink".into()],
            },
        ],
        bev_png: Some(vec![0x89, b'P', b'N', b'G', 1, 2, 3]),
        endpoints: vec![],
    }
}

fn request() -> ChatRequest {
    ChatRequest {
        messages: prompt::node_belief(&goal(), &bathroom()),
        max_tokens: 256,
        temperature: 0.0,
    }
}

#[test]
fn good_answer_and_the_request_on_the_wire() {
    let s = server(vec![Reply::Content(
        200,
        "Bathroom. {\"belief\": 8, \"reason\": \"shower\"}".into(),
    )]);
    let mut c = client(&s.url);
    let r = c.complete(&request()).unwrap();
    assert!(r.text.contains("\"belief\": 8"));
    assert_eq!((r.attempts, r.usage.unwrap().prompt_tokens), (1, 120));
    let (head, body) = s.requests.lock().unwrap()[0].clone();
    assert!(head.starts_with("POST /v1/chat/completions"), "{head}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["model"], "test-vl");
    assert_eq!(v["temperature"], 0.0);
    assert_eq!(v["max_tokens"], 256);
    assert_eq!(v["messages"][0]["role"], "system");
    assert!(
        v["messages"][0]["content"].is_string(),
        "text-only messages go as strings"
    );
    let parts = v["messages"][1]["content"].as_array().unwrap();
    assert_eq!(parts[0]["type"], "text");
    assert_eq!(parts[1]["type"], "image_url");
    assert!(
        parts[1]["image_url"]["url"]
            .as_str()
            .unwrap()
            .starts_with("data:image/png;base64,iVBORw")
    );
    assert_eq!(c.stats().requests, 1);
}

#[test]
fn retries_429_then_succeeds() {
    let s = server(vec![
        Reply::Raw(429, "{\"error\": \"slow down\"}".into()),
        Reply::Content(200, "{\"belief\": 3}".into()),
    ]);
    let mut c = client(&s.url);
    let r = c.complete(&request()).unwrap();
    assert_eq!(r.attempts, 2);
    assert_eq!(
        (c.stats().requests, c.stats().retries, c.stats().failures),
        (2, 1, 0)
    );
}

#[test]
fn persistent_500_is_an_http_error_after_the_retries() {
    let s = server(vec![Reply::Raw(500, "boom".into()); 3]);
    let mut c = client(&s.url);
    let e = c.complete(&request()).unwrap_err();
    assert_eq!(
        e,
        VlmError::Http {
            status: 500,
            body: "boom".into()
        }
    );
    assert_eq!(
        (c.stats().requests, c.stats().retries, c.stats().failures),
        (3, 2, 1)
    );
}

#[test]
fn a_client_error_is_not_retried() {
    let s = server(vec![Reply::Raw(400, "{\"error\": \"bad model\"}".into())]);
    let mut c = client(&s.url);
    assert!(matches!(
        c.complete(&request()),
        Err(VlmError::Http { status: 400, .. })
    ));
    assert_eq!(c.stats().requests, 1);
}

#[test]
fn connection_closed_mid_body_is_retried() {
    let s = server(vec![
        Reply::CloseMidBody,
        Reply::Content(200, "{\"belief\": 6}".into()),
    ]);
    let mut c = client(&s.url);
    let r = c.complete(&request()).unwrap();
    assert_eq!(r.attempts, 2);
    assert_eq!(c.stats().retries, 1);
}

#[test]
fn a_reply_that_never_comes_times_out() {
    let s = server(vec![Reply::Hang(Duration::from_secs(3)); 3]);
    let mut c = client(&s.url);
    let t = std::time::Instant::now();
    let e = c.complete(&request()).unwrap_err();
    assert!(matches!(e, VlmError::Timeout(_)), "{e}");
    assert!(t.elapsed() < Duration::from_secs(5));
    assert_eq!(c.stats().failures, 1);
}

#[test]
fn malformed_completion_is_a_protocol_error() {
    let s = server(vec![Reply::Raw(200, "{\"choices\": []}".into())]);
    assert!(matches!(
        client(&s.url).complete(&request()),
        Err(VlmError::Protocol(_))
    ));
}

#[test]
fn reasoner_over_http_retries_garbage_then_caches() {
    let s = server(vec![
        Reply::Content(200, "I would say it is fairly likely.".into()),
        Reply::Content(
            200,
            "```json\n{\"belief\": \"9\", \"reason\": \"bathroom\", \"object_ids\": [3],}\n```"
                .into(),
        ),
    ]);
    let mut r = VlmReasoner::new(client(&s.url), ReasonerConfig::default()).unwrap();
    let b = r.node_belief(&goal(), &bathroom()).unwrap();
    assert_eq!(
        (b.value, b.source, b.object_ids.clone()),
        (9.0, Source::Model, vec![3])
    );
    // The follow-up carried the bad answer and a correction.
    let (_, body) = s.requests.lock().unwrap()[1].clone();
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let msgs = v["messages"].as_array().unwrap();
    assert_eq!(msgs.len(), 4);
    assert_eq!(msgs[2]["role"], "assistant");
    assert!(
        msgs[3]["content"]
            .as_str()
            .unwrap()
            .contains("could not be read")
    );
    let again = r.node_belief(&goal(), &bathroom()).unwrap();
    assert_eq!(again.source, Source::Cache);
    let l = r.ledger();
    assert_eq!(
        (l.calls, l.parse_retries, l.cache_hits, l.fallbacks),
        (2, 1, 1, 0)
    );
    assert_eq!((l.prompt_tokens, l.completion_tokens), (240, 60));
    // A changed node is asked again (and the server has no replies left).
    let mut changed = bathroom();
    changed.objects[0].captions.push("a towel on a hook".into());
    assert!(r.node_belief(&goal(), &changed).is_err());
    assert_eq!(r.ledger().transport_failures, 1);
}

#[test]
fn reasoner_falls_back_to_the_neutral_prior_after_garbage() {
    let s = server(vec![Reply::Content(200, "no idea".into()); 3]);
    let mut r = VlmReasoner::new(client(&s.url), ReasonerConfig::default()).unwrap();
    let b = r.node_belief(&goal(), &bathroom()).unwrap();
    assert_eq!((b.value, b.source), (5.0, Source::Fallback));
    assert_eq!(
        (
            r.ledger().calls,
            r.ledger().parse_retries,
            r.ledger().fallbacks
        ),
        (3, 2, 1)
    );
}

#[test]
fn reasoner_ledger_counts_transport_retries() {
    let s = server(vec![
        Reply::Raw(503, "busy".into()),
        Reply::Content(200, "{\"belief\": 4}".into()),
    ]);
    let mut r = VlmReasoner::new(client(&s.url), ReasonerConfig::default()).unwrap();
    assert!((r.node_belief(&goal(), &bathroom()).unwrap().value - 4.0).abs() < 1e-12);
    assert_eq!(
        (
            r.ledger().calls,
            r.ledger().transport_retries,
            r.ledger().transport_failures
        ),
        (1, 1, 0)
    );
    assert_eq!(r.model().stats().retries, 1);
}

#[test]
fn verification_over_http() {
    let s = server(vec![Reply::Content(
        200,
        "It matches. {\"is_target\": true, \"confidence\": 1.4}".into(),
    )]);
    let mut r = VlmReasoner::new(client(&s.url), ReasonerConfig::default()).unwrap();
    let cand = CandidateContext {
        object_id: 3,
        class: "towel".into(),
        views: vec![CandidateView {
            caption: "a blue towel".into(),
            image_png: None,
            score: 0.8,
        }],
        nearby: Vec::new(),
    };
    let v = r.verify(&goal(), &cand).unwrap();
    assert!(v.is_target && (v.confidence - 1.0).abs() < 1e-12);
    assert_eq!(r.ledger().clamped, 1);
}

#[test]
fn the_api_key_never_appears_in_errors_or_debug_output() {
    let secret = "sk-test-0123456789-very-secret";
    if !in_env(
        "SSMG_VLM_TEST_KEY",
        secret,
        "the_api_key_never_appears_in_errors_or_debug_output",
    ) {
        return;
    }
    let s = server(vec![Reply::Raw(500, "internal".into()); 3]);
    let mut c = OpenAiClient::new(OpenAiConfig {
        base_url: s.url.clone(),
        model: "m".into(),
        api_key_env: Some("SSMG_VLM_TEST_KEY".into()),
        timeout: Duration::from_millis(500),
        max_retries: 2,
        backoff_initial: Duration::from_millis(5),
        backoff_max: Duration::from_millis(5),
    })
    .unwrap();
    let e = c.complete(&request()).unwrap_err();
    for text in [e.to_string(), format!("{e:?}"), format!("{c:?}")] {
        assert!(!text.contains(secret), "key leaked: {text}");
    }
    // It was sent, though.
    assert!(
        s.requests.lock().unwrap()[0]
            .0
            .contains(&format!("Bearer {secret}"))
    );
    let missing = OpenAiClient::new(OpenAiConfig {
        api_key_env: Some("SSMG_VLM_TEST_NO_SUCH_KEY".into()),
        ..OpenAiConfig::default()
    })
    .unwrap_err();
    assert!(missing.to_string().contains("SSMG_VLM_TEST_NO_SUCH_KEY"));
}

/// Whether this process has `name` set to `value`. If not, runs `test` again in a child
/// process of this test binary with it set, asserts that the child passed, and returns
/// false. (`std::env::set_var` is `unsafe` in edition 2024 and this workspace forbids
/// unsafe code; a child process gets its environment safely.)
fn in_env(name: &str, value: &str, test: &str) -> bool {
    if std::env::var(name).as_deref() == Ok(value) {
        return true;
    }
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", test, "--test-threads=1", "--nocapture"])
        .env(name, value)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "child run failed: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("1 passed"),
        "the child did not run the test"
    );
    false
}

fn snapshot(name: &str, messages: &[Message]) {
    let text = prompt::render(messages);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/snapshots")
        .join(format!("{name}.txt"));
    if std::env::var_os("SSMG_UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &text).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path).unwrap_or_else(|_| {
        panic!(
            "missing snapshot {}; run with SSMG_UPDATE_SNAPSHOTS=1",
            path.display()
        )
    });
    assert_eq!(
        text, want,
        "prompt {name} changed; if intended, regenerate with SSMG_UPDATE_SNAPSHOTS=1 cargo test -p ssmg-vlm --test vlm"
    );
}

/// A towel seen twice, once in a picture.
fn towel_on_a_rail() -> CandidateContext {
    CandidateContext {
        object_id: 3,
        class: "towel".into(),
        views: vec![
            CandidateView {
                caption: "a blue towel on a rail".into(),
                image_png: Some(vec![1, 2, 3]),
                score: 0.91,
            },
            CandidateView {
                caption: "a towel".into(),
                image_png: None,
                score: 0.55,
            },
        ],
        nearby: Vec::new(),
    }
}

/// A towel seen once, with objects mapped around it.
fn towel_on_the_floor() -> CandidateContext {
    CandidateContext {
        object_id: 5,
        class: "towel".into(),
        views: vec![CandidateView {
            caption: "a white towel on the floor".into(),
            image_png: Some(vec![4; 4]),
            score: 0.7,
        }],
        nearby: vec![
            ObjectEntry {
                id: 6,
                class: "shower".into(),
                captions: vec!["a glass shower in a bathroom".into()],
            },
            ObjectEntry {
                id: 9,
                class: "rail".into(),
                captions: Vec::new(),
            },
        ],
    }
}

#[test]
fn verification_prompt_snapshots() {
    let plain = towel_on_the_floor();
    snapshot(
        "batch_verification",
        &prompt::verifications(&goal(), &[towel_on_a_rail(), plain.clone()]),
    );
    snapshot(
        "verification_nearby",
        &prompt::verification(&goal(), &plain),
    );
}

#[test]
fn prompt_snapshots() {
    snapshot(
        "endpoint_belief",
        &prompt::node_belief(&goal(), &bathroom()),
    );
    let junction = NodeContext {
        node_id: 2,
        kind: NodeKind::Junction,
        objects: vec![ObjectEntry {
            id: 9,
            class: "door".into(),
            captions: vec![],
        }],
        bev_png: None,
        endpoints: vec![
            EndpointEvidence {
                context: bathroom(),
                belief_tenths: Some(85),
            },
            EndpointEvidence {
                context: NodeContext {
                    node_id: 8,
                    kind: NodeKind::Endpoint,
                    objects: vec![],
                    bev_png: None,
                    endpoints: vec![],
                },
                belief_tenths: None,
            },
        ],
    };
    snapshot(
        "junction_belief",
        &prompt::node_belief(
            &Goal::Description {
                text: "the bath towel on a hook next to the shower".into(),
            },
            &junction,
        ),
    );
    let junction = NodeContext {
        endpoints: junction.endpoints[..1].to_vec(),
        ..junction
    };
    let cand = towel_on_a_rail();
    snapshot(
        "verification",
        &prompt::verification(
            &Goal::Image {
                png: vec![9; 10],
                caption: Some("a striped towel".into()),
            },
            &cand,
        ),
    );
    snapshot(
        "correction",
        &[prompt::correction("no JSON object in the answer")],
    );
    let mut pictured = bathroom();
    pictured.bev_png = Some(vec![7; 5]);
    snapshot(
        "batch_belief",
        &prompt::node_beliefs(&goal(), &[pictured, junction, room(8, "garage", "car")]),
    );
    snapshot("batch_correction", &[prompt::batch_correction(&[2, 8])]);
    snapshot("verdicts_correction", &[prompt::verdicts_correction(&[5])]);
    snapshot("floor_beliefs", &prompt::floor_beliefs(&goal(), &floors()));
    snapshot("floors_correction", &[prompt::floors_correction(&[2])]);
    assert_eq!(prompt::correction("x").role, Role::User);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn any_string_gives_ok_or_a_typed_error(s in ".{0,300}") {
        let _ = parse::parse_belief(&s, &[1, 2, 3]);
        let _ = parse::parse_verification(&s);
    }

    #[test]
    fn json_inside_prose_is_found(pre in "[a-zA-Z .,:\n]{0,80}", post in "[a-zA-Z .,\n]{0,40}", belief in 0.0f64..10.0, fence in any::<bool>()) {
        let obj = format!("{{\"belief\": {belief}, \"reason\": \"r\"}}");
        let body = if fence { format!("```json\n{obj}\n```") } else { obj };
        let b = parse::parse_belief(&format!("{pre}{body}{post}"), &[]).unwrap();
        prop_assert!((b.belief - belief).abs() < 1e-9);
        prop_assert!(!b.clamped);
    }

    #[test]
    fn out_of_range_is_clamped_and_flagged(belief in -1e6f64..1e6) {
        let b = parse::parse_belief(&format!("{{\"belief\": {belief}}}"), &[]).unwrap();
        prop_assert!((0.0..=10.0).contains(&b.belief));
        prop_assert_eq!(b.clamped, !(0.0..=10.0).contains(&belief));
    }
}

#[test]
fn regression_a_base_url_with_an_impossible_port_is_refused_by_name() {
    let config = |base_url: &str| OpenAiConfig {
        base_url: base_url.to_owned(),
        model: "m".into(),
        ..OpenAiConfig::default()
    };
    for good in [
        "http://127.0.0.1:8000/v1",
        "https://api.example.com/v1",
        "http://[::1]:11434/v1",
        "http://localhost/v1",
    ] {
        assert!(OpenAiClient::new(config(good)).is_ok(), "{good}");
    }
    for (bad, says) in [
        ("http://127.0.0.1:99999/v1", "invalid port"),
        ("http://127.0.0.1:0/v1", "invalid port"),
        ("http://127.0.0.1:x/v1", "invalid port"),
        ("http:///v1", "no host"),
        ("ftp://x/v1", "not an http"),
    ] {
        let e = OpenAiClient::new(config(bad)).err().map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|e| e.contains(says)),
            "{bad}: {e:?}"
        );
    }
    let zero = OpenAiConfig {
        timeout: Duration::ZERO,
        ..config("http://127.0.0.1:8000/v1")
    };
    assert!(OpenAiClient::new(zero).is_err());
}

#[test]
fn the_reasoner_of_a_robot_without_a_model_answers_no_model_for_everything() {
    let mut r = ssmg_vlm::NoReasoner;
    let goal = Goal::Object {
        category: "towel".into(),
    };
    assert_eq!(r.node_belief(&goal, &bathroom()), Err(VlmError::NoModel));
    let candidate = CandidateContext {
        object_id: 1,
        class: "towel".into(),
        views: Vec::new(),
        nearby: Vec::new(),
    };
    assert_eq!(r.verify(&goal, &candidate), Err(VlmError::NoModel));
    assert_eq!(
        VlmError::Model("KeyError: 'w'".into()).to_string(),
        "the model failed: KeyError: 'w'"
    );
}

/// An endpoint with one object.
fn room(node_id: u64, class: &str, caption: &str) -> NodeContext {
    NodeContext {
        node_id,
        kind: NodeKind::Endpoint,
        objects: vec![ObjectEntry {
            id: node_id * 100,
            class: class.into(),
            captions: vec![caption.into()],
        }],
        bev_png: None,
        endpoints: vec![],
    }
}

fn batched(replies: Vec<&str>, batch_size: usize) -> VlmReasoner<ScriptedModel> {
    let model = ScriptedModel::new(replies.into_iter().map(|r| Ok(r.to_owned())));
    let config = ReasonerConfig {
        batch_size,
        ..ReasonerConfig::default()
    };
    VlmReasoner::new(model, config).unwrap()
}

#[test]
fn a_batch_is_one_question_and_its_answers_are_cached_per_node() {
    let nodes = [
        room(1, "sink", "a sink"),
        room(2, "bed", "a bed"),
        room(3, "car", "a car"),
    ];
    let mut r = batched(
        vec![
            r#"All three. {"beliefs": [{"node": 2, "belief": 1, "reason": "bedroom"}, {"node": 1, "belief": "8", "reason": "bathroom", "object_ids": [100]}, {"node": 3, "belief": 0}]}"#,
        ],
        8,
    );
    assert_eq!(r.batch_limit(), 8);
    let got: Vec<Belief> = r
        .node_beliefs(&goal(), &nodes)
        .into_iter()
        .map(Result::unwrap)
        .collect();
    let values: Vec<f64> = got.iter().map(|b| b.value).collect();
    assert_eq!(values, [8.0, 1.0, 0.0]);
    assert_eq!(got[0].object_ids, [100]);
    assert!(got.iter().all(|b| b.source == Source::Model));
    assert_eq!(r.ledger().calls, 1);
    let text = prompt::render(&r.model().requests[0].messages);
    assert!(text.contains("each of the nodes 1, 2, 3"), "{text}");
    // Asked again, singly or as a batch, the unchanged nodes cost nothing.
    assert_eq!(
        r.node_belief(&goal(), &nodes[1]).unwrap().source,
        Source::Cache
    );
    let again = r.node_beliefs(&goal(), &nodes);
    assert!(
        again
            .iter()
            .all(|b| b.as_ref().unwrap().source == Source::Cache)
    );
    assert_eq!((r.ledger().calls, r.ledger().cache_hits), (1, 4));
}

#[test]
fn a_batch_answer_that_misses_nodes_is_repaired_then_falls_back() {
    let nodes = [
        room(1, "sink", "a sink"),
        room(2, "bed", "a bed"),
        room(3, "car", "a car"),
    ];
    // The first answer leaves node 3 out and cites an object node 2 does not have;
    // the repair answers node 2 only; node 3 never comes.
    let mut r = batched(
        vec![
            r#"{"beliefs": [{"node": 1, "belief": 8}, {"node": 2, "belief": 3, "object_ids": [100]}, {"node": 9, "belief": 9}]}"#,
            r#"{"beliefs": [{"node": 2, "belief": 2}, {"node": 1, "belief": 0}]}"#,
            "I cannot say.",
        ],
        8,
    );
    let got: Vec<Belief> = r
        .node_beliefs(&goal(), &nodes)
        .into_iter()
        .map(Result::unwrap)
        .collect();
    let seen: Vec<(f64, Source)> = got.iter().map(|b| (b.value, b.source)).collect();
    // Node 1 keeps its first answer: a repair only fills what is missing.
    assert_eq!(
        seen,
        [
            (8.0, Source::Model),
            (2.0, Source::Model),
            (5.0, Source::Fallback)
        ]
    );
    let l = r.ledger();
    assert_eq!((l.calls, l.parse_retries, l.fallbacks), (3, 2, 1));
    let follow_up = prompt::render(&r.model().requests[1].messages);
    assert!(
        follow_up.contains("no readable entry for the nodes 2, 3"),
        "{follow_up}"
    );
    let last = prompt::render(&r.model().requests[2].messages);
    assert!(
        last.contains("no readable entry for the nodes 3."),
        "{last}"
    );
    // The fallback is not cached: node 3 is asked again, alone, with the single prompt.
    let mut r2 = batched(vec![r#"{"belief": 4}"#], 8);
    let b = r2.node_beliefs(&goal(), &nodes[2..]);
    assert!((b[0].as_ref().unwrap().value - 4.0).abs() < 1e-12);
    assert!(prompt::render(&r2.model().requests[0].messages).contains("\"belief\": <number"));
}

#[test]
fn a_failed_batch_fails_each_of_its_nodes_and_batches_respect_the_limit() {
    let nodes: Vec<NodeContext> = (1..=5).map(|i| room(i, "sink", "a sink")).collect();
    let mut r = batched(
        vec![r#"{"beliefs": [{"node": 1, "belief": 1}, {"node": 2, "belief": 2}]}"#],
        2,
    );
    let got = r.node_beliefs(&goal(), &nodes);
    let answered: Vec<f64> = got[..2].iter().map(|b| b.as_ref().unwrap().value).collect();
    assert_eq!(answered, [1.0, 2.0]);
    // The script ran out: the second batch (3, 4) and the single 5 fail in transport.
    assert!(
        got[2..]
            .iter()
            .all(|b| matches!(b, Err(VlmError::Transport(_))))
    );
    assert_eq!(r.ledger().transport_failures, 2);
    let second = prompt::render(&r.model().requests[1].messages);
    assert!(second.contains("each of the nodes 3, 4"), "{second}");
    // Two contexts with one node id never share a batch.
    let twice = [room(1, "sink", "a sink"), room(1, "sink", "a sink, wet")];
    let mut r = batched(vec![r#"{"belief": 1}"#, r#"{"belief": 2}"#], 8);
    let got: Vec<f64> = r
        .node_beliefs(&goal(), &twice)
        .into_iter()
        .map(|b| b.unwrap().value)
        .collect();
    assert_eq!(got, [1.0, 2.0]);
    assert!(
        VlmReasoner::new(
            ScriptedModel::default(),
            ReasonerConfig {
                batch_size: 0,
                ..ReasonerConfig::default()
            }
        )
        .is_err()
    );
}

#[test]
fn the_batch_parser_keeps_only_what_was_asked_and_readable() {
    let asked = [(1, vec![10]), (2, vec![]), (3, vec![])];
    let got = parse::parse_beliefs(
        r#"{"beliefs": [{"node": 3, "belief": 20}, "x", {"node": 2.5, "belief": 1}, {"node": 1, "belief": 4, "object_ids": [10]}, {"node": 1, "belief": 9}, {"belief": 2}]}"#,
        &asked,
    )
    .unwrap();
    let ids: Vec<u64> = got.iter().map(|(id, _)| *id).collect();
    assert_eq!(ids, [1, 3]);
    assert_eq!(
        (got[0].1.belief, got[1].1.belief, got[1].1.clamped),
        (4.0, 10.0, true)
    );
    assert!(matches!(
        parse::parse_beliefs(r#"{"beliefs": 3}"#, &asked),
        Err(ssmg_vlm::ParseError::Field {
            field: "beliefs",
            ..
        })
    ));
    assert_eq!(
        parse::parse_beliefs("", &asked),
        Err(ssmg_vlm::ParseError::Empty)
    );
}

proptest! {
    #[test]
    fn the_batch_parser_never_panics_and_answers_only_asked_nodes(
        s in ".{0,300}",
        entries in proptest::collection::vec((0u64..6, -20.0f64..20.0), 0..8),
    ) {
        let asked = [(1, vec![]), (2, vec![]), (4, vec![])];
        let _ = parse::parse_beliefs(&s, &asked);
        let body: Vec<String> = entries
            .iter()
            .map(|(n, b)| format!("{{\"node\": {n}, \"belief\": {b}}}"))
            .collect();
        let got = parse::parse_beliefs(&format!("{{\"beliefs\": [{}]}}", body.join(", ")), &asked).unwrap();
        let mut expected: Vec<u64> = Vec::new();
        for (n, _) in &entries {
            if [1, 2, 4].contains(n) && !expected.contains(n) {
                expected.push(*n);
            }
        }
        expected.sort_unstable();
        let ids: Vec<u64> = got.iter().map(|(id, _)| *id).collect();
        prop_assert_eq!(ids, expected);
        for (id, b) in &got {
            let first = entries.iter().find(|(n, _)| n == id).map(|(_, b)| b.clamp(0.0, 10.0));
            prop_assert!(first.is_some_and(|f| (f - b.belief).abs() < 1e-9));
        }
    }
}

/// A candidate towel with one captioned view.
fn towel(object_id: u64, caption: &str) -> CandidateContext {
    CandidateContext {
        object_id,
        class: "towel".into(),
        views: vec![CandidateView {
            caption: caption.into(),
            image_png: None,
            score: 0.8,
        }],
        nearby: Vec::new(),
    }
}

#[test]
fn a_batch_verification_is_one_question_repaired_then_fallen_back() {
    let cands = [
        towel(1, "a blue towel"),
        towel(2, "a red towel"),
        towel(3, "a rag"),
    ];
    // Candidate 3 is left out twice, and 2's first entry is unreadable.
    let mut r = batched(
        vec![
            r#"{"verdicts": [{"object": 1, "is_target": true, "confidence": 0.9}, {"object": 2, "is_target": "perhaps"}]}"#,
            r#"{"verdicts": [{"object": 2, "is_target": false, "confidence": 1.5}]}"#,
            "No idea.",
        ],
        8,
    );
    let got: Vec<Verification> = r
        .verify_many(&goal(), &cands)
        .into_iter()
        .map(Result::unwrap)
        .collect();
    let seen: Vec<(bool, Source)> = got.iter().map(|v| (v.is_target, v.source)).collect();
    assert_eq!(
        seen,
        [
            (true, Source::Model),
            (false, Source::Model),
            (false, Source::Fallback)
        ]
    );
    assert!((got[1].confidence - 1.0).abs() < 1e-12, "clamped");
    let l = r.ledger();
    assert_eq!(
        (l.calls, l.parse_retries, l.fallbacks, l.clamped),
        (3, 2, 1, 1)
    );
    let first = prompt::render(&r.model().requests[0].messages);
    assert!(first.contains("each of the objects 1, 2, 3"), "{first}");
    let second = prompt::render(&r.model().requests[1].messages);
    assert!(
        second.contains("no readable entry for the objects 2, 3."),
        "{second}"
    );
    // A batch of one is the single prompt.
    let mut one = batched(vec![r#"{"is_target": true, "confidence": 0.8}"#], 8);
    assert!(
        one.verify_many(&goal(), &cands[..1])[0]
            .as_ref()
            .unwrap()
            .is_target
    );
    assert!(prompt::render(&one.model().requests[0].messages).contains("\"is_target\": <true"));
    // Without a batch size the provided method asks one by one.
    let mut single = batched(
        vec![
            r#"{"is_target": true, "confidence": 0.8}"#,
            r#"{"is_target": false, "confidence": 0.8}"#,
        ],
        1,
    );
    let v = single.verify_many(&goal(), &cands[..2]);
    assert_eq!((v.len(), single.ledger().calls), (2, 2));
}

#[test]
fn the_verdict_parser_keeps_only_what_was_asked_and_readable() {
    let got = parse::parse_verifications(
        r#"{"verdicts": [{"object": 7, "is_target": "yes", "confidence": "0.6"}, {"object": 9, "is_target": true, "confidence": 1}, {"object": 7, "is_target": false, "confidence": 1}]}"#,
        &[7, 8],
    )
    .unwrap();
    assert_eq!(got.len(), 1);
    assert!(got[0].0 == 7 && got[0].1.is_target && (got[0].1.confidence - 0.6).abs() < 1e-12);
    assert!(parse::parse_verifications("{\"verdicts\": {}}", &[7]).is_err());
    assert_eq!(
        parse::parse_verifications("{}", &[7]),
        Err(ssmg_vlm::ParseError::Field {
            field: "verdicts",
            expected: "a list of entries"
        })
    );
}

/// Three floors: the robot's, half explored with a sink; one searched out with a bed;
/// one never visited.
fn floors() -> Vec<FloorContext> {
    let floor = |floor: u64, here, explored_m2, frontiers, searched, objects: Vec<ObjectEntry>| {
        FloorContext {
            floor,
            here,
            explored_m2,
            frontiers,
            searched,
            objects,
        }
    };
    vec![
        floor(
            0,
            true,
            120,
            4,
            false,
            room(1, "sink", "a white sink").objects,
        ),
        floor(
            1,
            false,
            300,
            0,
            true,
            room(2, "bed", "a double bed").objects,
        ),
        floor(2, false, 0, 0, false, Vec::new()),
    ]
}

#[test]
fn floor_beliefs_are_one_question_repaired_for_missing_floors_and_cached() {
    // The first answer leaves floor 2 out and cites an object of another floor for
    // floor 1 (that entry is unreadable); the repair answers both.
    let mut r = batched(
        vec![
            r#"{"beliefs": [{"floor": 0, "belief": 6, "object_ids": [100]}, {"floor": 1, "belief": 1, "object_ids": [100]}]}"#,
            r#"{"beliefs": [{"floor": 1, "belief": 1.5}, {"floor": 2, "belief": 5, "reason": "unseen"}]}"#,
        ],
        1,
    );
    let got = r.floor_beliefs(&goal(), &floors()).unwrap();
    let values: Vec<f64> = got.iter().map(|b| b.value).collect();
    assert_eq!(values, [6.0, 1.5, 5.0]);
    assert_eq!(got[0].object_ids, [100]);
    assert!(got.iter().all(|b| b.source == Source::Model));
    assert_eq!((r.ledger().calls, r.ledger().parse_retries), (2, 1));
    let text = prompt::render(&r.model().requests[1].messages);
    assert!(text.contains("the floors 1, 2"), "{text}");
    // The same floors again: the cache answers.
    let again = r.floor_beliefs(&goal(), &floors()).unwrap();
    assert!(again.iter().all(|b| b.source == Source::Cache));
    assert_eq!(r.ledger().calls, 2);
    // A floor whose digest changed is a new question.
    let mut changed = floors();
    changed[0].explored_m2 += 10;
    assert!(
        r.floor_beliefs(&goal(), &changed).is_err(),
        "the script has run out"
    );
}

#[test]
fn garbage_floor_answers_fall_back_to_the_neutral_belief_and_are_not_cached() {
    let mut r = batched(
        vec![
            "no idea",
            "none",
            "still none",
            r#"{"beliefs": [{"floor": 0, "belief": 9}, {"floor": 1, "belief": 9}, {"floor": 2, "belief": 9}]}"#,
        ],
        1,
    );
    let got = r.floor_beliefs(&goal(), &floors()).unwrap();
    assert!(got.iter().all(|b| b.source == Source::Fallback));
    assert_eq!(got.iter().map(|b| b.value).collect::<Vec<_>>(), [5.0; 3]);
    assert_eq!(r.ledger().fallbacks, 3);
    let again = r.floor_beliefs(&goal(), &floors()).unwrap();
    assert!(again.iter().all(|b| b.source == Source::Model));
    assert_eq!(again.iter().map(|b| b.value).collect::<Vec<_>>(), [9.0; 3]);
    // A reasoner without a model has no floor answer either.
    assert_eq!(
        ssmg_vlm::NoReasoner.floor_beliefs(&goal(), &floors()),
        Err(VlmError::NoModel)
    );
}

/// Reads only captions: the navigator may keep its verdicts while they are unchanged.
struct CaptionReader;

impl Reasoner for CaptionReader {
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
    fn verdict_input(&self) -> ssmg_vlm::VerdictInput {
        ssmg_vlm::VerdictInput::Captions
    }
}

#[test]
fn what_a_verdict_reads_is_the_views_unless_the_reasoner_says_otherwise_and_boxes_pass_it_on() {
    use ssmg_vlm::VerdictInput;
    fn input_of<R: Reasoner>(r: &R) -> VerdictInput {
        r.verdict_input()
    }
    // The chat-model reasoner shows the model pictures and scores: every view counts.
    assert_eq!(batched(vec![], 1).verdict_input(), VerdictInput::Views);
    assert_eq!(ssmg_vlm::NoReasoner.verdict_input(), VerdictInput::Views);
    // Through the forwarding impls for `&mut T` and `Box<T>`, not the provided value.
    let mut inner = CaptionReader;
    assert_eq!(input_of(&&mut inner), VerdictInput::Captions);
    assert_eq!(input_of(&Box::new(CaptionReader)), VerdictInput::Captions);
    let boxed: Box<dyn Reasoner> = Box::new(CaptionReader);
    assert_eq!(input_of(&boxed), VerdictInput::Captions);
    assert_eq!(VerdictInput::Captions.to_string(), "captions");
}

proptest! {
    #[test]
    fn kept_boxes_lie_inside_the_image_whatever_the_model_writes(
        v in proptest::array::uniform4(-5000.0f64..5000.0),
        w in 1u32..2000,
        h in 1u32..2000,
        f in 0usize..3,
        noise in ".{0,40}",
    ) {
        use ssmg_vlm::perceive::{BoxFormat, parse_boxes};
        let format = [BoxFormat::PixelsXyxy, BoxFormat::Norm1000Xyxy, BoxFormat::Norm1000Yxyx][f];
        let answer = format!(
            "{noise}[{{\"bbox_2d\": [{}, {}, {}, {}], \"label\": \"cup\"}}]{noise}",
            v[0], v[1], v[2], v[3]
        );
        if let Ok(found) = parse_boxes(&answer, format, w, h, &["cup"]) {
            for b in &found.boxes {
                let [l, t, r, bt] = b.edges_px;
                prop_assert!(0.0 <= l && l < r && r <= f64::from(w), "{:?}", b.edges_px);
                prop_assert!(0.0 <= t && t < bt && bt <= f64::from(h), "{:?}", b.edges_px);
            }
        }
        // Any text at all: an answer or an error, never a panic.
        let _ = parse_boxes(&noise, format, w, h, &["cup"]);
        let _ = ssmg_vlm::perceive::parse_relevance(&noise);
    }
}
