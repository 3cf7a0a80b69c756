//! The example programs, built and run as a user runs them.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

// The example's `main` is not called here; its `run` is.
#[allow(dead_code)]
#[path = "../examples/own_models.rs"]
mod own_models;

#[test]
fn your_own_models_drive_the_navigator_to_its_goals() {
    let o = own_models::run(3, None).unwrap();
    assert_eq!(o.goals, 3);
    assert!(o.reached >= 2, "{o:?}");
    assert!(o.questions >= 3, "the chat model was asked: {o:?}");
}

#[test]
fn a_chat_server_that_is_not_there_costs_the_answers_not_the_run() {
    // Port 9 on loopback (discard) has no listener: every question fails, the reasoner
    // falls back to its neutral answers, and the run goes on to its end.
    let server = ssmg_vlm::OpenAiConfig {
        base_url: "http://127.0.0.1:9/v1".into(),
        model: "m".into(),
        max_retries: 0,
        ..ssmg_vlm::OpenAiConfig::default()
    };
    let o = own_models::run(2, Some(server)).unwrap();
    assert_eq!(o.goals, 2);
    assert!(o.questions >= 1, "{o:?}");
}
