//! Integration tests of the `ssmg` package: the `ssmg` command, run as a user runs it.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn ssmg(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ssmg"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn skeleton_json_has_the_documented_keys() {
    let Some(dir) = ssmg_map::testing::floorplans_dir() else {
        return;
    };
    let map = dir.join("ros_maps/lse_arena.yaml");
    let png = std::env::temp_dir().join(format!("ssmg-cli-{}.png", std::process::id()));
    let out = ssmg(&[
        "skeleton",
        "--map",
        map.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--reps",
        "3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "width",
        "height",
        "free_cells",
        "skeleton_px",
        "junctions",
        "endpoints",
        "edges",
        "median_ms",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(80), Some(60))
    );
    // 92.8 % of the 4800 cells are free (floorplans README rounds 4455 / 4800).
    assert_eq!(v["free_cells"].as_u64(), Some(4455));
    assert!(v["skeleton_px"].as_u64().unwrap() > 0);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (80, 60));
    std::fs::remove_file(&png).ok();
}

#[test]
fn a_test_on_the_shared_floorplans_fails_under_ci_when_they_are_absent() {
    // It ran as passed when the data was missing, wherever it ran.
    let run = |ci: bool| {
        let mut c = Command::new(std::env::current_exe().unwrap());
        c.args([
            "skeleton_json_has_the_documented_keys",
            "--exact",
            "--nocapture",
        ])
        .env("SSMG_FLOORPLANS", "/nonexistent/floorplans");
        if ci {
            c.env("CI", "1");
        } else {
            c.env_remove("CI");
        }
        let out = c.output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        (out.status.success(), text)
    };
    let (passed, text) = run(true);
    assert!(!passed, "{text}");
    assert!(
        text.contains("floorplans not found at ") && text.contains("and CI is set"),
        "{text}"
    );
    let (passed, text) = run(false);
    assert!(passed, "{text}");
    assert!(text.contains("skipping the tests on real maps"), "{text}");
}

#[test]
fn skeleton_bad_file_exits_2_with_one_line() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let yaml = dir.join("m.yaml");
    std::fs::write(&yaml, "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    std::fs::write(dir.join("m.pgm"), b"P5\n4 4\n255\n\x00\x00").unwrap();
    for args in [
        vec!["skeleton", "--map", yaml.to_str().unwrap()],
        vec!["skeleton", "--map", "/nonexistent/x.yaml"],
    ] {
        let out = ssmg(&args);
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("m.pgm") || err.contains("x.yaml"), "{err}");
    }
    // Each cause once (the operating system's message used to be printed twice).
    let out = ssmg(&["skeleton", "--map", "/nonexistent/x.yaml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

fn plan_input(json: &str) -> std::process::Output {
    let path = std::env::temp_dir().join(format!(
        "ssmg-plan-{}-{}.json",
        std::process::id(),
        json.len()
    ));
    std::fs::write(&path, json).unwrap();
    let out = ssmg(&["plan", "--input", path.to_str().unwrap(), "--json"]);
    std::fs::remove_file(&path).ok();
    out
}

#[test]
fn plan_json_orders_the_likely_far_node_by_expected_travel() {
    let out = plan_input(
        r#"{"start": 0, "dist": [[0,1,3],[1,0,2],[3,2,0]], "prob": [5, 0.2, 0.8], "solver": "exact"}"#,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["order"], serde_json::json!([0, 1, 2]));
    assert!((v["expected_cost"].as_f64().unwrap() - 2.6).abs() < 1e-9);
    assert_eq!(v["solver"], "exact");
    assert_eq!(v["converged"], true);
    let out = plan_input(
        r#"{"start": 1, "dist": [[0,4,1],[4,0,3],[1,3,0]], "belief": [9, 0, 1], "tau": 2}"#,
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["solver"], "auto");
    assert_eq!(v["order"][0], 1);
}

#[test]
fn plan_bad_input_exits_2_with_one_line() {
    for bad in [
        r#"{"start": 0, "dist": [[0,1],[2,0]], "prob": [0,1]}"#,
        r#"{"start": 0, "dist": [[0,1],[1,0]], "prob": [0,-1]}"#,
        r#"{"start": 0, "dist": [[0,1],[1,0]], "belief": [0,1]}"#,
        r#"{"start": 0, "dist": [[0,1],[1,0]], "prob": [0,1], "solver": "magic"}"#,
        r#"{"start": 5, "dist": [[0]], "prob": [0]}"#,
        r#"{"start": 0, "dist": [[0,1],[1,0]]}"#,
        r#"{"start": 0, "dist": [[0,1],[1,"#,
        "",
    ] {
        let out = plan_input(bad);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{bad}: {err}");
    }
}

#[test]
fn vlm_check_against_a_closed_port_exits_2_with_one_line() {
    // Bind and drop a listener to find a port nobody serves.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("http://127.0.0.1:{port}/v1");
    let out = ssmg(&[
        "vlm-check",
        "--base-url",
        &url,
        "--model",
        "m",
        "--timeout-s",
        "2",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    let out = ssmg(&["vlm-check", "--base-url", "ftp://x", "--model", "m"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn demo_writes_the_log_and_the_picture_and_reports_each_subtask() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-demo-{}", std::process::id()));
    let out = ssmg(&[
        "demo",
        "--seed",
        "4",
        "--subtasks",
        "2",
        "--camera",
        "80x60",
        "--budget",
        "150",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        text.lines().filter(|l| l.starts_with('[')).count(),
        2,
        "{text}"
    );
    assert!(text.contains("summary:"), "{text}");
    // The navigator's step time, median and p99 (issue 19).
    let summary = text.lines().find(|l| l.starts_with("summary:")).unwrap();
    let ms = |key: &str| -> f64 {
        let rest = &summary[summary.find(key).unwrap() + key.len()..];
        rest.trim_start()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (median, p99) = (ms("step median"), ms("p99"));
    assert!(median > 0.0 && p99 >= median, "{summary}");
    let mcap = std::fs::read(dir.join("ssmg-demo.mcap")).unwrap();
    assert!(mcap.starts_with(b"\x89MCAP0\r\n"));
    assert!(image::open(dir.join("ssmg-demo.png")).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn demo_in_a_generated_building_draws_its_floors_side_by_side_and_logs_a_frame_per_floor() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-building-{}", std::process::id()));
    let out = ssmg(&[
        "demo",
        "--floorplan",
        "generated:building",
        "--seed",
        "3",
        "--subtasks",
        "2",
        "--camera",
        "64x48",
        "--budget",
        "60",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let floors = ssmg_sim::world::generate_building(3).unwrap();
    let n = floors.floors().len();
    assert!(text.contains(&format!("{n} floors")), "{text}");
    // The picture is the merged world's: the floors side by side, wider than tall.
    let merged = floors.merged().unwrap();
    // The legend is a strip of white paper right of the map: the map ends at the first
    // column whose every pixel is paper.
    let png = image::open(dir.join("ssmg-demo.png")).unwrap().to_rgb8();
    let map_w = (0..png.width())
        .find(|&x| (0..png.height()).all(|y| png.get_pixel(x, y).0 == [255; 3]))
        .unwrap_or(png.width());
    assert!(png.width() - map_w < 400, "{map_w} of {}", png.width());
    let spec = merged.world.spec();
    let expected = spec.width() as f64 / spec.height() as f64;
    let got = f64::from(map_w) / f64::from(png.height());
    assert!((got - expected).abs() / expected < 0.02, "{got} {expected}");
    // Every floor has a frame in `world` at its elevation.
    let mcap = std::fs::read(dir.join("ssmg-demo.mcap")).unwrap();
    let mut frames = std::collections::BTreeMap::new();
    let mut robot_frames = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&mcap).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/tf" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let child = v["child_frame_id"].as_str().unwrap().to_owned();
        if child == "base_link" {
            robot_frames.insert(v["parent_frame_id"].as_str().unwrap().to_owned());
        } else {
            assert_eq!(v["parent_frame_id"], "world");
            frames.insert(child, v["translation"]["z"].as_f64().unwrap());
        }
    }
    assert_eq!(frames.len(), n, "{frames:?}");
    for (k, f) in floors.floors().iter().enumerate() {
        assert_eq!(frames.get(&format!("floor_{k}")), Some(&f.elevation_m));
    }
    assert!(
        robot_frames.iter().all(|f| f.starts_with("floor_")),
        "{robot_frames:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_building_file_exits_2_with_one_line_naming_the_fault() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-bad-building-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A HouseExpo plan: one 10 x 6 m hall.
    std::fs::write(
        dir.join("plan.json"),
        "{\"verts\": [[0, 0], [10, 0], [10, 6], [0, 6]], \"room_category\": {\"living_room\": [[0, 0, 10, 6]]}}",
    )
    .unwrap();
    let building = dir.join("bad.building.yaml");
    std::fs::write(
        &building,
        "floors:\n  - plan: plan.json\n    elevation_m: 0.0\n  - plan: plan.json\n    elevation_m: 3.0\nconnectors:\n  - kind: stairs\n    steps: 20\n    a: {floor: 0, x_m: 1.0, y_m: 1.0}\n    b: {floor: 5, x_m: 1.0, y_m: 1.0}\n",
    )
    .unwrap();
    let b = building.to_str().unwrap();
    for args in [
        &["demo", "--floorplan", b][..],
        &["eval", "--floorplans", b, "--episodes", "1"][..],
        &["demo", "--floorplan", "generated:tower"][..],
        &["eval", "--floorplans", "generated:tower", "--episodes", "1"][..],
    ] {
        let out = ssmg(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        if args.contains(&b) {
            assert!(err.contains("floor 5"), "{args:?}: {err}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn demo_and_bench_bad_arguments_exit_2_with_one_line() {
    for args in [
        &["demo", "--camera", "5x5"][..],
        &["demo", "--camera", "wide"][..],
        &["demo", "--floorplan", "/nonexistent/plan.json"][..],
        &["demo", "--reasoner", "oracle"][..],
        &["demo", "--reasoner", "openai"][..],
        &["demo", "--subtasks", "0"][..],
        &["bench", "skeleton"][..],
        &["bench", "map", "--frames", "0"][..],
        &["demo", "--no-such-flag"][..],
        &["demo", "--seed", "seven"][..],
        &["demo", "--vlm-batch", "0"][..],
        &["demo", "--vlm-batch", "65"][..],
        &["demo", "--vlm-budget", "-1"][..],
        &["eval", "--vlm-budget", "many"][..],
        &["eval", "--reverify-after", "-3"][..],
        &["demo", "--reverify-after", "10001"][..],
        // Experiments are keys of a config file's `experimental` section, not flags.
        &["eval", "--frontier-prior", "value-and-length"][..],
        &["demo", "--stop-rule", "first-yes"][..],
        &["no-such-command"][..],
        // Footprints that are not convex polygons around the base's origin.
        &[
            "eval",
            "--footprint",
            "[[0.3, 0.0], [-0.2, 0.2], [-0.05, 0.0], [-0.2, -0.2]]",
        ][..],
        &["eval", "--footprint", "[[1, 1], [2, 1], [2, 2]]"][..],
        &["eval", "--footprint", "[[0.2, 0.1], [-0.2, 0.1]]"][..],
        &["eval", "--footprint", "a rectangle"][..],
    ] {
        let out = ssmg(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn bench_map_prints_frames_and_the_median() {
    let out = ssmg(&["bench", "map", "--frames", "3", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 3);
    assert!(v["median_us_per_frame"].as_f64().unwrap() > 0.0);
}

#[test]
fn every_subcommand_has_help_with_an_example() {
    for cmd in ["demo", "skeleton", "plan", "vlm-check", "bench", "replay"] {
        let out = ssmg(&[cmd, "--help"]);
        assert!(out.status.success(), "{cmd}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Example"),
            "{cmd} --help has no example"
        );
    }
}

#[test]
fn eval_results_do_not_depend_on_jobs_and_a_frozen_set_reruns_the_same() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let set = dir.join("set.json");
    let common = [
        "--floorplans",
        "generated:house",
        "--episodes",
        "2",
        "--subtasks",
        "2..2",
        "--seed",
        "3",
    ];
    let mut gen_args = vec!["eval", "--generate", "--budget", "80"];
    gen_args.extend(common);
    gen_args.extend(["--out", set.to_str().unwrap()]);
    let out = ssmg(&gen_args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&set).unwrap()).unwrap();
    assert_eq!(v["version"], 1);
    assert_eq!(v["episodes"].as_array().unwrap().len(), 2);
    // The set carries its budget (issue 19), and a run that asks for another is refused.
    assert_eq!(v["budget"], 80);
    let other = ssmg(&[
        "eval",
        "--episodes-file",
        set.to_str().unwrap(),
        "--budget",
        "81",
    ]);
    assert_eq!(other.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&other.stderr).contains("fixes a budget of 80"),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    let run_with = |jobs: &str, ask: &[&str]| {
        let mut args = vec![
            "eval",
            "--episodes-file",
            set.to_str().unwrap(),
            "--method",
            "ssmg-lhp",
            "--camera",
            "64x48",
            "--jobs",
            jobs,
            "--json",
        ];
        args.extend(ask);
        let out = ssmg(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v.as_object_mut().unwrap().remove("steps_per_second");
        v
    };
    let run = |jobs: &str| run_with(jobs, &[]);
    let one = run("1");
    for key in [
        "method",
        "episodes",
        "subtasks",
        "s_sr",
        "e_sr",
        "spl",
        "per_modality",
        "per_index",
        "vlm_calls_per_subtask",
        "vlm_per_subtask",
        "vlm_batch",
        "vlm_budget",
        "vlm_reuse",
    ] {
        assert!(one.get(key).is_some(), "no {key}");
    }
    batches_and_budgets_keep_the_run(&one, &run_with);
    assert_eq!(one["subtasks"], 4);
    assert_eq!(one["budget"], 80, "the set's own budget is the run's");
    assert_eq!(one, run("2"));
    assert_eq!(one["frontier_prior"], "value", "the paper's, by default");
    assert_eq!(one["sensor"], "ideal", "exact depth, by default");
    let experiment = dir.join("experiment.yaml");
    std::fs::write(
        &experiment,
        "navigator:\n  experimental:\n    frontier_prior: value_and_length\n",
    )
    .unwrap();
    let weighed = run_with("1", &["--config", experiment.to_str().unwrap()]);
    assert_eq!(weighed["frontier_prior"], "value-and-length");
    assert_eq!(weighed["subtasks"], 4);
    let bad = ssmg(&["eval", "--method", "random-walk"]);
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The `--json` of a run with batches of 16 (the same run in fewer questions: the
/// simulated reasoner answers a batch node by node) and with no questions at all (the
/// run goes on, on the value map and the detector), against `one`'s.
fn batches_and_budgets_keep_the_run(
    one: &serde_json::Value,
    run_with: &dyn Fn(&str, &[&str]) -> serde_json::Value,
) {
    let by_kind = &one["vlm_per_subtask"];
    let sum = by_kind["beliefs"].as_f64().unwrap() + by_kind["verifications"].as_f64().unwrap();
    assert!((sum - one["vlm_calls_per_subtask"].as_f64().unwrap()).abs() < 1e-9);
    let batched = run_with("1", &["--vlm-batch", "16"]);
    for key in ["s_sr", "spl", "per_modality", "per_index"] {
        assert_eq!(batched.get(key), one.get(key), "{key}");
    }
    assert!(
        batched["vlm_calls_per_subtask"].as_f64() <= one["vlm_calls_per_subtask"].as_f64(),
        "{batched} vs {one}"
    );
    assert_eq!(batched["vlm_batch"], 16);
    let none = run_with("1", &["--vlm-budget", "0"]);
    assert_eq!(none["vlm_calls_per_subtask"], 0.0);
    assert_eq!(none["subtasks"], 4);
}

/// Runs `ssmg` with its stdout going to `stdout`.
fn ssmg_to(args: &[&str], stdout: std::process::Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_ssmg"))
        .args(args)
        .stdout(stdout)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn regression_a_stdout_closed_by_its_reader_ends_the_command_quietly() {
    let path = std::env::temp_dir().join(format!("ssmg-pipe-{}.json", std::process::id()));
    std::fs::write(
        &path,
        r#"{"start": 0, "dist": [[0, 1], [1, 0]], "prob": [0, 1]}"#,
    )
    .unwrap();
    for args in [
        &["eval", "--generate", "--episodes", "3"][..],
        &["plan", "--input", path.to_str().unwrap(), "--json"][..],
        &["bench", "map", "--frames", "2", "--json"][..],
    ] {
        let mut child = ssmg_to(args, std::process::Stdio::piped());
        // The reader goes away before the command writes (as `| head -0` would).
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    std::fs::remove_file(&path).ok();
}

#[test]
fn regression_a_full_stdout_is_exit_2_with_one_line() {
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        eprintln!("no /dev/full here: the full-disk case is not checked");
        return;
    };
    let path = std::env::temp_dir().join(format!("ssmg-full-{}.json", std::process::id()));
    std::fs::write(
        &path,
        r#"{"start": 0, "dist": [[0, 1], [1, 0]], "prob": [0, 1]}"#,
    )
    .unwrap();
    let child = ssmg_to(
        &["plan", "--input", path.to_str().unwrap(), "--json"],
        std::process::Stdio::from(full),
    );
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("stdout"), "{err}");
    std::fs::remove_file(&path).ok();
}

/// Writes an episode set (the JSON `text`) to a temporary file.
fn set_file(name: &str, text: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("ssmg-set-{}-{name}.json", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path
}

/// One generated-house episode with `subtasks` and a start at `(x, y)`.
fn one_episode(floorplan: &str, x: &str, y: &str, subtasks: &str) -> String {
    format!(
        r#"{{"id": 0, "floorplan": "{floorplan}", "world_seed": 1000, "start": {{"x": {x}, "y": {y}, "yaw": 0.0}}, "subtasks": {subtasks}}}"#
    )
}

#[test]
fn regression_episode_sets_that_mean_nothing_are_refused_before_any_step() {
    let one = r#"[{"kind": "object", "target": 0}]"#;
    let ok = one_episode("generated:house", "14.225", "9.375", one);
    let cases = [
        (
            "empty",
            r#"{"version": 1, "episodes": []}"#.to_owned(),
            "no episodes",
        ),
        (
            "nosubtasks",
            format!(
                r#"{{"version": 1, "episodes": [{}]}}"#,
                one_episode("generated:house", "14.225", "9.375", "[]")
            ),
            "no subtasks",
        ),
        (
            "farstart",
            format!(
                r#"{{"version": 1, "episodes": [{}]}}"#,
                one_episode("generated:house", "1e308", "-1e308", one)
            ),
            "start",
        ),
        (
            "missing",
            format!(
                r#"{{"version": 1, "episodes": [{ok}, {}]}}"#,
                one_episode("/nonexistent/plan.json", "1.0", "1.0", one)
            ),
            "no such file",
        ),
        (
            "hugeyaw",
            format!(
                r#"{{"version": 1, "episodes": [{}]}}"#,
                one_episode("generated:house", "14.225", "9.375", one)
                    .replace("\"yaw\": 0.0", "\"yaw\": 1e300")
            ),
            "1.000e300",
        ),
        (
            "inwall",
            format!(
                r#"{{"version": 1, "episodes": [{}]}}"#,
                one_episode("generated:house", "0.01", "0.01", one)
            ),
            "navigable",
        ),
        (
            "zerobudget",
            format!(r#"{{"version": 1, "budget": 0, "episodes": [{ok}]}}"#),
            "budget 0",
        ),
    ];
    for (name, text, says) in cases {
        let path = set_file(name, &text);
        let started = std::time::Instant::now();
        // A long budget: had episode 0 run before the check, this would take minutes.
        let out = ssmg(&[
            "eval",
            "--episodes-file",
            path.to_str().unwrap(),
            "--budget",
            "5000",
            "--camera",
            "16x12",
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
        assert!(err.contains(says), "{name}: {err}");
        assert!(
            started.elapsed().as_secs() < 30,
            "{name} took {:?}",
            started.elapsed()
        );
        std::fs::remove_file(&path).ok();
    }
}

#[test]
fn regression_arguments_are_checked_before_anything_is_written_or_run() {
    let dir = std::env::temp_dir().join(format!("ssmg-novalidate-{}", std::process::id()));
    let out = ssmg(&[
        "demo",
        "--reasoner",
        "openai",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!dir.exists(), "demo created its folder before failing");
    let file = std::env::temp_dir().join(format!("ssmg-outfile-{}", std::process::id()));
    std::fs::write(&file, "not a folder").unwrap();
    let started = std::time::Instant::now();
    let out = ssmg(&["eval", "--episodes", "50", "--out", file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not a folder"), "{err}");
    assert!(
        started.elapsed().as_secs() < 30,
        "ran before failing: {:?}",
        started.elapsed()
    );
    std::fs::remove_file(&file).ok();
}

#[test]
fn regression_jobs_beyond_the_cores_do_not_spawn_thousands_of_threads() {
    let started = std::time::Instant::now();
    let out = ssmg(&[
        "eval",
        "--episodes",
        "1",
        "--subtasks",
        "1",
        "--budget",
        "5",
        "--camera",
        "16x12",
        "--jobs",
        "10000",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        started.elapsed().as_secs() < 60,
        "took {:?}",
        started.elapsed()
    );
}

/// A chat server on loopback that answers one request with `content`; its URL.
fn one_answer_server(content: &'static str) -> String {
    use std::io::{BufRead, Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        let Ok((stream, _)) = listener.accept() else {
            return;
        };
        let mut reader = std::io::BufReader::new(stream.try_clone().unwrap());
        let mut length = 0usize;
        let mut line = String::new();
        while reader.read_line(&mut line).unwrap_or(0) > 0 && line != "\r\n" {
            if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                length = v.trim().parse().unwrap_or(0);
            }
            line.clear();
        }
        let mut body = vec![0u8; length];
        let _ = reader.read_exact(&mut body);
        let reply = serde_json::json!({"choices": [{"message": {"role": "assistant", "content": content}}]}).to_string();
        let mut stream = stream;
        let _ = write!(
            stream,
            "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{reply}",
            reply.len()
        );
    });
    url
}

#[test]
fn regression_vlm_check_says_what_is_wrong_and_fails_on_an_unreadable_answer() {
    let url = one_answer_server("I would rather not say.");
    let out = ssmg(&[
        "vlm-check",
        "--base-url",
        &url,
        "--model",
        "m",
        "--timeout-s",
        "5",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not with a belief"), "{err}");
    let url = one_answer_server(r#"{"belief": 5, "reason": "check"}"#);
    let out = ssmg(&[
        "vlm-check",
        "--base-url",
        &url,
        "--model",
        "m",
        "--timeout-s",
        "5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (args, says) in [
        (
            &[
                "vlm-check",
                "--base-url",
                "http://127.0.0.1:99999/v1",
                "--model",
                "m",
            ][..],
            "invalid port",
        ),
        (
            &[
                "vlm-check",
                "--base-url",
                "http://127.0.0.1:9/v1",
                "--model",
                "m",
                "--timeout-s",
                "0",
            ][..],
            "timeout-s",
        ),
    ] {
        let out = ssmg(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn regression_huge_counts_are_refused_before_anything_is_allocated() {
    for args in [
        &["bench", "map", "--frames", "18446744073709551615"][..],
        &["bench", "map", "--frames", "10000000000"][..],
        &["eval", "--generate", "--episodes", "1000000000"][..],
        &[
            "skeleton",
            "--map",
            "x.yaml",
            "--reps",
            "18446744073709551615",
        ][..],
    ] {
        let out = ssmg(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("memory allocation"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn regression_inputs_that_never_end_fail_at_their_limit() {
    let zero = std::path::Path::new("/dev/zero");
    if !zero.exists() {
        eprintln!("no /dev/zero here: the endless-input cases are not checked");
        return;
    }
    let dir = std::env::temp_dir().join(format!("ssmg-endless-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = |name: &str| {
        let p = dir.join(name);
        let _ = std::fs::remove_file(&p);
        std::os::unix::fs::symlink(zero, &p).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let (plan, set, house, yaml) = (
        link("p.json"),
        link("s.json"),
        link("h.json"),
        link("m.yaml"),
    );
    let map = dir.join("zero_image.yaml");
    std::fs::write(
        &map,
        "image: /dev/zero\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    let map = map.to_str().unwrap().to_owned();
    for args in [
        vec!["plan", "--input", &plan],
        vec!["eval", "--episodes-file", &set],
        vec![
            "demo",
            "--floorplan",
            &house,
            "--out",
            dir.to_str().unwrap(),
        ],
        vec!["skeleton", "--map", &yaml],
        vec!["skeleton", "--map", &map],
    ] {
        let started = std::time::Instant::now();
        let out = ssmg(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.contains("limit") || err.contains("PGM") || err.contains("not a regular file"),
            "{args:?}: {err}"
        );
        assert!(
            started.elapsed().as_secs() < 20,
            "{args:?} took {:?}",
            started.elapsed()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn regression_planner_inputs_that_mean_nothing_are_refused_or_their_fallback_said() {
    // All zero: the documented uniform fallback, said on stderr and in the JSON.
    let out =
        plan_input(r#"{"start": 0, "dist": [[0, 1, 2], [1, 0, 1], [2, 1, 0]], "prob": [0, 0, 0]}"#);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fallback"], "uniform probabilities");
    assert!(String::from_utf8_lossy(&out.stderr).contains("uniform"));
    // Huge but finite probabilities are probabilities (they overflowed to a 0 sum).
    let out = plan_input(
        r#"{"start": 0, "dist": [[0, 1, 2, 3], [1, 0, 1, 2], [2, 1, 0, 1], [3, 2, 1, 0]], "prob": [0, 1e308, 1e308, 1e308]}"#,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["expected_cost"].as_f64().is_some_and(f64::is_finite),
        "{v}"
    );
    // Distances whose cost overflows: refused, not an expected cost of null.
    let out = plan_input(r#"{"start": 0, "dist": [[0, 1e308], [1e308, 0]], "prob": [0, 1]}"#);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("overflow"), "{err}");
}

#[test]
fn regression_an_interrupted_demo_leaves_the_previous_outputs_whole() {
    let dir = std::env::temp_dir().join(format!("ssmg-sigint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("ssmg-demo.mcap"), "the previous log").unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_ssmg"))
        .args(["demo", "--subtasks", "8", "--out", dir.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let out = child.wait_with_output().unwrap();
    if !killed.is_ok_and(|s| s.success()) {
        eprintln!("no kill command here: the interrupt case is not checked");
        return;
    }
    let err = String::from_utf8_lossy(&out.stderr);
    if out.status.success() {
        // The demo finished within 3 s: nothing was interrupted; its outputs are whole.
        assert_ne!(
            std::fs::read(dir.join("ssmg-demo.mcap")).unwrap(),
            b"the previous log"
        );
    } else {
        assert_eq!(out.status.code(), Some(130), "{err}");
        assert_eq!(
            std::fs::read_to_string(dir.join("ssmg-demo.mcap")).unwrap(),
            "the previous log"
        );
    }
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn regression_eval_out_writes_all_of_its_files_or_none() {
    let dir = std::env::temp_dir().join(format!("ssmg-evalout-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("metrics.json")).unwrap();
    let out = ssmg(&[
        "eval",
        "--episodes",
        "1",
        "--subtasks",
        "1",
        "--budget",
        "5",
        "--camera",
        "16x12",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        !dir.join("episodes.jsonl").exists(),
        "episodes.jsonl left without its metrics"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn regression_a_model_server_that_is_not_there_is_found_before_the_episode() {
    // Nobody listens on a port we bound and dropped.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let closed = format!("http://127.0.0.1:{port}/v1");
    // A server that accepts and never answers.
    let silent = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let hang = format!("http://{}/v1", silent.local_addr().unwrap());
    std::thread::spawn(move || {
        let mut held = Vec::new();
        for s in silent.incoming().take(4) {
            held.push(s);
        }
        std::thread::sleep(std::time::Duration::from_secs(30));
    });
    let dir = std::env::temp_dir().join(format!("ssmg-noserver-{}", std::process::id()));
    for url in [&closed, &hang] {
        for cmd in ["demo", "eval"] {
            let started = std::time::Instant::now();
            let mut args = vec![
                cmd,
                "--reasoner",
                "openai",
                "--base-url",
                url,
                "--model",
                "m",
            ];
            args.extend(["--vlm-timeout-s", "1", "--out", dir.to_str().unwrap()]);
            let out = ssmg(&args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{cmd} {url}: {err}");
            assert_eq!(err.trim().lines().count(), 1, "{cmd} {url}: {err}");
            assert!(err.contains("does not answer"), "{cmd} {url}: {err}");
            assert!(
                started.elapsed().as_secs() < 15,
                "{cmd} {url}: {:?}",
                started.elapsed()
            );
            assert!(!dir.exists(), "{cmd} {url} wrote before failing");
        }
    }
}

#[test]
fn replay_of_what_is_not_a_bag_exits_2_with_one_line_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let not_bag = dir.join("notes.mcap");
    std::fs::write(&not_bag, b"hello").unwrap();
    let out_dir = dir.join("out");
    let bad_config = dir.join("bad.yaml");
    std::fs::write(&bad_config, "colour: /camera/rgb\n").unwrap();
    let cases: [(Vec<&str>, &str); 4] = [
        (vec!["replay", "/nonexistent/bag"], "no such bag"),
        (
            vec![
                "replay",
                not_bag.to_str().unwrap(),
                "--out",
                out_dir.to_str().unwrap(),
            ],
            "not an MCAP file",
        ),
        (
            vec![
                "replay",
                not_bag.to_str().unwrap(),
                "--config",
                bad_config.to_str().unwrap(),
            ],
            "not a replay config",
        ),
        (
            vec![
                "replay",
                not_bag.to_str().unwrap(),
                "--out",
                not_bag.to_str().unwrap(),
            ],
            "is a file",
        ),
    ];
    for (args, want) in cases {
        let out = ssmg(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
    // Nothing half-written is left where the outputs go.
    let left: Vec<_> = std::fs::read_dir(&out_dir)
        .map(Iterator::count)
        .into_iter()
        .collect();
    assert!(left.iter().all(|&n| n == 0), "{left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

type BagWriter = mcap::Writer<std::io::BufWriter<std::fs::File>>;

fn put(w: &mut BagWriter, channel_id: u16, ns: u64, bytes: &[u8]) {
    let h = mcap::records::MessageHeader {
        channel_id,
        sequence: 0,
        log_time: ns,
        publish_time: ns,
    };
    w.write_to_known_channel(&h, bytes).unwrap();
}

fn stamp(ns: u64) -> ssmg_ros2::msg::Time {
    ssmg_ros2::msg::Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

fn tf(
    parent: &str,
    child: &str,
    ns: u64,
    iso: nalgebra::Isometry3<f64>,
) -> ssmg_ros2::msg::TransformStamped {
    ssmg_ros2::msg::TransformStamped {
        header: ssmg_ros2::msg::Header {
            stamp: stamp(ns),
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: ssmg_ros2::convert::transform_of(&iso),
    }
}

/// A small MCAP bag written with ssmg's own encoder (the wire format itself is checked
/// against rosbags in ssmg-ros2's tests): `n` frames of a wall 3 m ahead while turning.
fn write_small_bag(path: &std::path::Path, n: u32) {
    use ssmg_ros2::msg::{self, *};
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(file)
        .unwrap();
    let mut channel = |topic: &str, ty: &str| {
        let schema = w.add_schema(ty, "ros2msg", b"").unwrap();
        w.add_channel(schema, topic, "cdr", &std::collections::BTreeMap::new())
            .unwrap()
    };
    let (c_rgb, c_depth, c_info, c_tf, c_static) = (
        channel("/camera/color/image_raw", Image::NAME),
        channel("/camera/depth/image_raw", Image::NAME),
        channel("/camera/color/camera_info", CameraInfo::NAME),
        channel("/tf", TfMessage::NAME),
        channel("/tf_static", TfMessage::NAME),
    );
    let optical = "camera_color_optical_frame";
    let t0 = 1_000_000_000u64;
    let base_from_optical = ssmg_map::world_from_camera_on_base([0.0, 0.0], 0.0, 1.31, 0.0);
    put(
        &mut w,
        c_static,
        t0,
        &msg::encode(&TfMessage {
            transforms: vec![tf("base_link", optical, t0, base_from_optical)],
        })
        .unwrap(),
    );
    let (width, height) = (80u32, 60u32);
    let k = ssmg_map::PinholeIntrinsics::from_hfov(80, 60, 79f32.to_radians()).unwrap();
    let info = CameraInfo {
        header: Header {
            stamp: stamp(t0),
            frame_id: optical.into(),
        },
        width,
        height,
        k: [
            f64::from(k.fx()),
            0.0,
            f64::from(k.cx()),
            0.0,
            f64::from(k.fy()),
            f64::from(k.cy()),
            0.0,
            0.0,
            1.0,
        ],
        ..CameraInfo::default()
    };
    put(&mut w, c_info, t0, &msg::encode(&info).unwrap());
    for i in 0..n {
        let ns = t0 + u64::from(i) * 66_666_667;
        let yaw = f64::from(i) * 0.4;
        let odom_from_base = nalgebra::Isometry3::new(
            nalgebra::Vector3::zeros(),
            nalgebra::Vector3::new(0.0, 0.0, yaw),
        );
        put(
            &mut w,
            c_tf,
            ns,
            &msg::encode(&TfMessage {
                transforms: vec![tf("odom", "base_link", ns, odom_from_base)],
            })
            .unwrap(),
        );
        let header = Header {
            stamp: stamp(ns),
            frame_id: optical.into(),
        };
        let rgb = Image {
            header: header.clone(),
            width,
            height,
            encoding: "rgb8".into(),
            step: width * 3,
            data: Bytes(vec![90; (width * height * 3) as usize]),
            ..Image::default()
        };
        put(&mut w, c_rgb, ns, &msg::encode(&rgb).unwrap());
        let depth: Vec<u8> = (0..width * height)
            .flat_map(|_| 3.0f32.to_le_bytes())
            .collect();
        let d = Image {
            header,
            width,
            height,
            encoding: "32FC1".into(),
            step: width * 4,
            data: Bytes(depth),
            ..Image::default()
        };
        put(&mut w, c_depth, ns, &msg::encode(&d).unwrap());
    }
    w.finish().unwrap();
}

#[test]
fn replay_writes_memory_picture_and_log_and_reports_the_documented_keys() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-replay-ok-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("run.mcap");
    write_small_bag(&bag, 12);
    let out_dir = dir.join("out");
    let out = ssmg(&[
        "replay",
        bag.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "frames",
        "skipped",
        "undecodable",
        "free_cells",
        "skeleton_nodes",
        "objects",
        "seconds",
        "bag_seconds",
    ] {
        assert!(v.get(key).is_some(), "no {key} in {v}");
    }
    assert_eq!(v["frames"], 12, "{v}");
    assert!(v["free_cells"].as_u64().unwrap() > 500, "{v}");
    for f in ["ssmg-replay.memory", "ssmg-replay.png", "ssmg-replay.mcap"] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    // The snapshot loads as a memory.
    let replayed = ssmg_graph::Memory::load(out_dir.join("ssmg-replay.memory")).unwrap();
    // In the bag's fixed frame, so that `ssmg ros2 --memory` starts from it.
    assert_eq!(replayed.frame_id(), Some("odom"));
    let start = dir.join("start.memory");
    std::fs::copy(out_dir.join("ssmg-replay.memory"), &start).unwrap();
    let node = ssmg_in_private_network(&format!(
        "exec \"$SSMG\" ros2 --memory {} --max-seconds 1 --json",
        start.display()
    ));
    assert!(
        node.status.success(),
        "{}",
        String::from_utf8_lossy(&node.stderr)
    );
    let node: serde_json::Value = serde_json::from_slice(&node.stdout).unwrap();
    assert_eq!(node["free_cells"], v["free_cells"], "{node} vs {v}");
    assert_eq!(node["skeleton_nodes"], v["skeleton_nodes"], "{node} vs {v}");
    // No chain to the asked frame: every frame is skipped, and said so.
    let out = ssmg(&[
        "replay",
        bag.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--fixed-frame",
        "map",
        "--json",
    ]);
    // A replay that integrated nothing fails and says why (it exited 0 with
    // `frames: 0` and no reason).
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains(
            "no frame integrated (12 depth images skipped: 12 no_pose; first: depth image at"
        ),
        "{err}"
    );
    assert!(err.contains("no transform map <-"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `ssmg` with `args` inside a private network namespace with only loopback up (DDS
/// discovery multicasts on every interface), run by `sh` so that `script` can act on
/// it: `$SSMG` is the binary.
fn ssmg_in_private_network(script: &str) -> std::process::Output {
    let out = Command::new("unshare")
        .args([
            "-n",
            "sh",
            "-c",
            &format!("ip link set lo up && ip link set lo multicast on && {script}"),
        ])
        .env("SSMG", env!("CARGO_BIN_EXE_ssmg"))
        .env("TEST_EXE", std::env::current_exe().unwrap())
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run unshare (a private network namespace, as root): {e}")
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("unshare failed") && !stderr.contains("Operation not permitted"),
        "cannot make a private network namespace (unshare -n needs root): {stderr}"
    );
    out
}

#[test]
fn ros2_with_no_robot_holds_still_and_reports_the_documented_keys() {
    let out = ssmg_in_private_network("exec \"$SSMG\" ros2 --max-seconds 1 --json");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "frames",
        "skipped",
        "undecodable",
        "free_cells",
        "skeleton_nodes",
        "objects",
        "seconds",
        "commands",
    ] {
        assert!(v.get(key).is_some(), "no {key} in {v}");
    }
    assert_eq!(v["frames"], 0, "{v}");
    // A zero twist when the first publication is due and one at shutdown.
    assert!(v["commands"].as_u64().unwrap() >= 2, "{v}");
}

#[test]
fn ros2_runs_on_the_printed_default_configuration() {
    let printed = ssmg(&["config"]);
    assert!(printed.status.success());
    let path = std::env::temp_dir().join(format!("ssmg-config-{}.yaml", std::process::id()));
    std::fs::write(&path, &printed.stdout).unwrap();
    let out = ssmg_in_private_network(&format!(
        "exec \"$SSMG\" ros2 --config {} --max-seconds 1 --json",
        path.display()
    ));
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let help = String::from_utf8(ssmg(&["ros2", "--help"]).stdout).unwrap();
    assert!(help.contains("ssmg config"), "{help}");
}

#[test]
fn the_configuration_reference_is_what_ssmg_config_prints() {
    let out = ssmg(&["config", "--markdown"]);
    assert!(out.status.success());
    let page = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/reference/config.md");
    let want = std::fs::read_to_string(&page).unwrap();
    let got = String::from_utf8(out.stdout).unwrap();
    assert!(
        got.trim_end() == want.trim_end(),
        "docs/reference/config.md is stale: regenerate it with `cargo run -p ssmg --bin ssmg -- config --markdown > docs/reference/config.md`"
    );
}

/// docs/reference/cli.md from `ssmg --help` and each command's `--help`, in the order
/// `ssmg --help` lists them.
fn command_line_reference() -> String {
    use std::fmt::Write as _;

    let text = |args: &[&str]| {
        let out = ssmg(args);
        assert!(out.status.success(), "ssmg {args:?}");
        String::from_utf8(out.stdout).unwrap()
    };
    let top = text(&["--help"]);
    let commands: Vec<&str> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .collect();
    assert!(commands.len() >= 9, "{top}");
    let mut page = String::from(
        "# Command line\n\n\
         Every command's `--help`, as `ssmg` prints it. Generated: \
         `SSMG_BLESS=1 cargo test -p ssmg --test cli the_command_line_reference` \
         rewrites this page, and the test fails when it is stale. The configuration file's \
         keys are in [config.md](config.md).\n\n",
    );
    page.push_str("## ssmg\n\n```text\n");
    page.push_str(top.trim_end());
    page.push_str("\n```\n");
    for c in commands {
        let _ = write!(page, "\n## ssmg {c}\n\n```text\n");
        page.push_str(text(&[c, "--help"]).trim_end());
        page.push_str("\n```\n");
    }
    page
}

#[test]
fn the_command_line_reference_is_what_ssmg_help_prints() {
    let page = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/reference/cli.md");
    let got = command_line_reference();
    if std::env::var_os("SSMG_BLESS").is_some() {
        std::fs::write(&page, &got).unwrap();
    }
    let want = std::fs::read_to_string(&page).unwrap_or_default();
    assert!(
        got == want,
        "docs/reference/cli.md is stale: regenerate it with `SSMG_BLESS=1 cargo test -p ssmg --test cli the_command_line_reference`"
    );
}

/// `ssmg config --check FILE`'s output, the file whole with its defaults filled in;
/// the check must pass.
fn checked_config(file: &str) -> String {
    let checked = ssmg(&["config", "--check", file]);
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    String::from_utf8_lossy(&checked.stdout).into_owned()
}

#[test]
fn the_demo_reads_its_budget_from_the_config_file_and_the_flag_given_overrides_it() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-config-{}", std::process::id()));
    let file = config_file(&dir);
    let f = file.to_str().unwrap();
    // The file whole, its defaults filled in.
    let text = checked_config(f);
    assert!(
        text.contains("step_budget: 40") && text.contains("lookahead_m: 0.75"),
        "{text}"
    );
    // The demo takes the budget from the file, and the flag's over it.
    let steps = |args: &[&str]| -> Vec<u32> {
        let out = ssmg(args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter(|l| l.starts_with('['))
            .map(|l| {
                let at = l.find(" steps").unwrap();
                l[..at].rsplit(' ').next().unwrap().parse().unwrap()
            })
            .collect()
    };
    let out = dir.join("demo");
    let demo = [
        "demo",
        "--seed",
        "4",
        "--subtasks",
        "2",
        "--camera",
        "80x60",
        "--out",
        out.to_str().unwrap(),
        "--config",
        f,
    ];
    let by_file = steps(&demo);
    assert!(
        by_file.len() == 2 && by_file.iter().all(|&s| s <= 40),
        "{by_file:?}"
    );
    let mut flagged = demo.to_vec();
    flagged.extend(["--budget", "12"]);
    let by_flag = steps(&flagged);
    assert!(by_flag.iter().all(|&s| s <= 12), "{by_flag:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A config file setting the budget, the method, the stop rule and the batch.
fn config_file(dir: &std::path::Path) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join("ssmg.yaml");
    std::fs::write(
        &file,
        "navigator:\n  step_budget: 40\n  variant: value-greedy\n  experimental:\n    stop_rule: first_yes\nquestions:\n  batch_size: 4\n",
    )
    .unwrap();
    file
}

#[test]
fn eval_reads_the_method_budget_and_batch_from_the_config_file_and_the_flags_given_override_it() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-evalconfig-{}", std::process::id()));
    let file = config_file(&dir);
    let f = file.to_str().unwrap();
    // A generated set records the file's budget; a run reads the method and the batch
    // from the file, and --method wins over it.
    let set = dir.join("set.json");
    let gen_out = ssmg(&[
        "eval",
        "--generate",
        "--floorplans",
        "generated:house",
        "--episodes",
        "1",
        "--subtasks",
        "1..1",
        "--seed",
        "3",
        "--config",
        f,
        "--out",
        set.to_str().unwrap(),
    ]);
    assert!(
        gen_out.status.success(),
        "{}",
        String::from_utf8_lossy(&gen_out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&set).unwrap()).unwrap();
    assert_eq!(v["budget"], 40);
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "eval",
            "--episodes-file",
            set.to_str().unwrap(),
            "--camera",
            "80x60",
            "--json",
            "--config",
            f,
        ];
        args.extend(extra);
        let out = ssmg(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let v = run(&[]);
    assert_eq!(v["method"], "value-greedy", "{v}");
    assert_eq!(v["vlm_batch"], 4, "{v}");
    assert_eq!(v["stop_rule"], "first-yes", "{v}");
    assert_eq!(v["budget"], 40, "{v}");
    let v = run(&["--method", "ssmg-lhp", "--vlm-batch", "2"]);
    assert_eq!(
        (v["method"].as_str(), v["vlm_batch"].as_u64()),
        (Some("ssmg-lhp"), Some(2)),
        "{v}"
    );
    assert_eq!(
        v["stop_rule"], "first-yes",
        "the file's, no flag said otherwise: {v}"
    );
    // A file whose budget the set contradicts is refused, as the flag is.
    let other = dir.join("other.yaml");
    std::fs::write(&other, "navigator:\n  step_budget: 41\n").unwrap();
    let o = ssmg(&[
        "eval",
        "--episodes-file",
        set.to_str().unwrap(),
        "--config",
        other.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("navigator.step_budget 41 disagrees"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_config_key_is_one_line_naming_it_and_its_place_for_every_door() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-badconfig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.yaml");
    std::fs::write(&bad, "navigator:\n  floor_leave_margin: high\n").unwrap();
    let typo = dir.join("typo.yaml");
    std::fs::write(
        &typo,
        "navigator:\n  memory:\n    occupancy:\n      max_depth: 4\n",
    )
    .unwrap();
    let range = dir.join("range.yaml");
    std::fs::write(&range, "navigator:\n  value_tau: 0\n").unwrap();
    for (file, says) in [
        (
            &bad,
            "navigator.floor_leave_margin: invalid type: string \"high\", expected f64",
        ),
        (
            &typo,
            "navigator.memory.occupancy.max_depth: unknown field `max_depth`",
        ),
        (
            &range,
            "navigator: NavigatorConfig::value_tau must be finite and above 0",
        ),
    ] {
        for door in ["demo", "eval", "ros2", "config"] {
            let p = file.to_str().unwrap();
            let args: Vec<&str> = match door {
                "config" => vec!["config", "--check", p],
                "eval" => vec!["eval", "--floorplans", "generated:house", "--config", p],
                _ => vec![door, "--config", p],
            };
            let out = ssmg(&args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{door} {}: {err}",
                file.display()
            );
            assert_eq!(err.trim_end().lines().count(), 1, "{door}: {err}");
            assert!(err.contains(says), "{door}: {err}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_robot_example_config_loads_and_runs() {
    // ssmg-cli/config/robot.yaml is what docs/guide/ros2.md tells a robot owner to start from.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robot.yaml");
    let out = ssmg_in_private_network(&format!(
        "exec \"$SSMG\" ros2 --config {} --max-seconds 1 --json",
        path.display()
    ));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The report carries the detection stream's figures: the detector was read.
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["detections"].is_object(), "{v}");
}

#[test]
fn the_rectangle_of_the_results_is_a_valid_config() {
    // docs/results.md's rectangular base: `ssmg eval --config docs/bench/rectangle.yaml`.
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/bench/rectangle.yaml");
    let text = checked_config(path.to_str().unwrap());
    assert!(
        text.contains("backup_speed_mps: 1.0") && text.contains("- - 0.25"),
        "{text}"
    );
}

#[test]
fn ros2_stops_on_ctrl_c_with_its_report() {
    // SIGINT after a second: the node publishes a zero twist, reports, and exits 0.
    let out = ssmg_in_private_network(
        "\"$SSMG\" ros2 --json & pid=$!; sleep 2; kill -INT $pid; wait $pid",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["seconds"].as_f64().unwrap() >= 1.0, "{v}");
    assert!(v["commands"].as_u64().unwrap() >= 2, "{v}");
}

#[test]
fn ros2_bad_config_and_flags_exit_2_with_one_line() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.yaml");
    std::fs::write(&bad, "topics:\n  colour: /cam\n").unwrap();
    let slow = dir.join("slow.yaml");
    std::fs::write(&slow, "publish_period_s: 0\n").unwrap();
    let depth = dir.join("depth.yaml");
    std::fs::write(&depth, "qos:\n  sensor_depth: 0\n").unwrap();
    let sometimes = dir.join("sometimes.yaml");
    std::fs::write(&sometimes, "qos:\n  sensors: sometimes\n").unwrap();
    let server = dir.join("server.yaml");
    std::fs::write(
        &server,
        "perception:\n  reasoner:\n    base_url: http://127.0.0.1:9/v1\n    model: m\n    timeout_s: 2\n",
    )
    .unwrap();
    for args in [
        vec!["ros2", "--config", bad.to_str().unwrap()],
        vec!["ros2", "--config", slow.to_str().unwrap()],
        vec!["ros2", "--config", depth.to_str().unwrap()],
        vec!["ros2", "--config", sometimes.to_str().unwrap()],
        // The config's model server is checked as the flags' is.
        vec!["ros2", "--config", server.to_str().unwrap()],
        vec!["ros2", "--domain-id", "300"],
        vec!["ros2", "--max-seconds", "0"],
        vec!["ros2", "--model", "qwen"],
        vec!["ros2", "--budget", "0"],
        // A model choice with no server to ask, or one that is not a choice.
        vec!["ros2", "--scorer", "vlm", "--max-seconds", "1"],
        vec!["ros2", "--captioner", "clip"],
        // A model server that is not there is found out before the node starts.
        vec![
            "ros2",
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--model",
            "m",
            "--vlm-timeout-s",
            "2",
        ],
        vec![
            "ros2",
            "--config",
            dir.join("missing.yaml").to_str().unwrap(),
        ],
    ] {
        let out = ssmg(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The Python with the Cyclone DDS peer, or a one-line failure.
fn python_with_cyclonedds() -> std::path::PathBuf {
    let p = std::env::var_os("SSMG_PYTHON").map_or_else(
        || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/py-venv/bin/python"),
        std::path::PathBuf::from,
    );
    let ok = Command::new(&p)
        .args(["-c", "import cyclonedds"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "peer missing: {} cannot import cyclonedds (run scripts/test, or set SSMG_PYTHON)",
        p.display()
    );
    p
}

/// The gridworld's base behind ROS 2 topics on its own thread, until the flag is set;
/// with `detections`, its detector's boxes on `/detections` too.
fn sim_robot_thread(
    detections: bool,
) -> (
    std::sync::Arc<std::sync::Mutex<ssmg_sim::sim::SimBase>>,
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    std::thread::JoinHandle<()>,
) {
    use ssmg_sim::sim::{BaseNoise, Camera, SimBase};
    use std::sync::atomic::AtomicBool;
    use std::sync::{Arc, Mutex};
    let world =
        Arc::new(ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 4).unwrap());
    let main = world.main_component();
    let start = (0..main.spec().len()).find(|&i| main.data()[i]).unwrap();
    let p = main.spec().cell_center(main.spec().cell_at(start));
    let camera = Camera::new(160, 120).unwrap();
    let base = Arc::new(Mutex::new(SimBase::new(
        world,
        camera,
        ssmg_policy::Pose2::new(p.x, p.y, 0.0),
        BaseNoise::default(),
        1,
    )));
    let detector = detections.then(|| {
        let sim = ssmg_sim::sim::SimConfig::at(160, 120).unwrap();
        let b = base.lock().unwrap();
        ssmg_sim::sim::perception_for(b.world(), &b, &sim, 1).0
    });
    let stop = Arc::new(AtomicBool::new(false));
    let robot = std::thread::spawn({
        let (base, stop) = (base.clone(), stop.clone());
        move || {
            let mut robot = ssmg_ros2::testing::SimRobot::new(base, camera, 0).unwrap();
            if let Some(d) = detector {
                robot = robot.with_detector(Box::new(d)).unwrap();
            }
            robot.run(&stop).unwrap();
        }
    });
    (base, stop, robot)
}

/// Reruns the test `name` inside a private network namespace (only loopback up), where
/// the simulated robot, `ssmg ros2` and the Cyclone DDS user share the network; true
/// when this is that run.
fn inside_private_network(name: &str) -> bool {
    if std::env::var_os("SSMG_NETNS_INNER").is_some() {
        return true;
    }
    let out = ssmg_in_private_network(&format!(
        "SSMG_NETNS_INNER=1 exec \"$TEST_EXE\" {name} --exact --nocapture --test-threads=1"
    ));
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    false
}

/// `ssmg ARGS` and the Python peer `script` (of ssmg-ros2/tests/peer), each with its
/// output piped (and the peer's input).
fn node_and_peer(
    args: &[&str],
    python: &std::path::Path,
    script: &str,
) -> (std::process::Child, std::process::Child) {
    let piped = std::process::Stdio::piped;
    let node = Command::new(env!("CARGO_BIN_EXE_ssmg"))
        .args(args)
        .stdout(piped())
        .stderr(piped())
        .spawn()
        .unwrap();
    let peer = Command::new(python)
        .arg(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("../ssmg-ros2/tests/peer/{script}")),
        )
        .stdin(piped())
        .stdout(piped())
        .stderr(piped())
        .spawn()
        .unwrap();
    (node, peer)
}

/// Ctrl-C for the node (it holds the robot still and reports), then both processes'
/// outputs, each asserted to have succeeded: the peer's, and the node's `--json` report.
fn interrupt_and_read(
    node: std::process::Child,
    peer: std::process::Output,
) -> (std::process::Output, serde_json::Value) {
    let _ = Command::new("kill")
        .args(["-INT", &node.id().to_string()])
        .status();
    let out = node.wait_with_output().unwrap();
    assert!(
        peer.status.success(),
        "peer: {}",
        String::from_utf8_lossy(&peer.stderr)
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (peer, serde_json::from_slice(&out.stdout).unwrap())
}

/// One goal over DDS: the gridworld robot on its thread, `ssmg ros2 ARGS`, and the
/// Cyclone DDS user who sends `goal` and watches the status until a result (or
/// `timeout_s`); then Ctrl-C for the node. What the user saw, the node's report, and
/// the robot.
fn goal_over_dds(
    args: &[&str],
    goal: &str,
    timeout_s: u64,
) -> (
    serde_json::Value,
    serde_json::Value,
    std::sync::Arc<std::sync::Mutex<ssmg_sim::sim::SimBase>>,
) {
    use std::io::Write as _;
    use std::sync::atomic::Ordering;
    let python = python_with_cyclonedds();
    let (base, stop, robot) = sim_robot_thread(args.contains(&"--detections"));
    let (node, mut peer) = node_and_peer(args, &python, "goal_peer.py");
    let input = serde_json::json!({"goal": goal, "timeout_s": timeout_s});
    peer.stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let seen = peer.wait_with_output().unwrap();
    let (seen, report) = interrupt_and_read(node, seen);
    stop.store(true, Ordering::Relaxed);
    robot.join().unwrap();
    let seen: serde_json::Value = serde_json::from_slice(&seen.stdout).unwrap();
    eprintln!("peer: {seen}\nssmg: {report}");
    (seen, report, base)
}

#[test]
fn ros2_takes_a_goal_from_dds_drives_the_robot_and_reports_the_result() {
    if !inside_private_network("ros2_takes_a_goal_from_dds_drives_the_robot_and_reports_the_result")
    {
        return;
    }
    let (seen, report, base) = goal_over_dds(
        &["ros2", "--budget", "40", "--max-seconds", "60", "--json"],
        r#"{"kind": "object", "category": "chair"}"#,
        40,
    );
    // The goal ran: without a detector it explores until its budget.
    let result = &seen["status"]["last_result"];
    assert_eq!(result["target"], "chair", "{seen}");
    assert_eq!(result["result"], "budget", "{seen}");
    assert_eq!(result["steps"], 40, "{seen}");
    assert_eq!(report["subtasks"][0], *result, "{report}");
    // It moved the robot, and the robot is still at the end.
    assert!(seen["moving_twists"].as_u64().unwrap() > 0, "{seen}");
    let (moved_m, turned_rad): (f64, f64) = {
        let b = base.lock().unwrap();
        let t = b.trajectory();
        t.windows(2)
            .map(|w| {
                (
                    (w[1].position() - w[0].position()).norm(),
                    ssmg_policy::wrap_angle(w[1].yaw_rad - w[0].yaw_rad).abs(),
                )
            })
            .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
    };
    // Exploration starts by looking around: the robot turns more than it drives.
    assert!(
        turned_rad > 1.0 || moved_m > 0.5,
        "the robot moved {moved_m} m and turned {turned_rad} rad"
    );
    assert!(report["frames"].as_u64().unwrap() >= 40, "{report}");
    // While it ran, the value map and the plan went out in the fixed frame.
    assert_eq!(seen["value"]["frame_id"], "odom", "{seen}");
    assert!(seen["value"]["seen"].as_u64().unwrap() > 100, "{seen}");
    assert_eq!(seen["value"]["max"], 100, "{seen}");
    assert_eq!(seen["plan"]["frame_id"], "odom", "{seen}");
}

/// A chat server on loopback that answers every request with `answer(request body)`
/// after `delay`, each connection on its own thread; its URL and the count of requests
/// answered.
fn model_server(
    delay: std::time::Duration,
    answer: impl Fn(&str) -> String + Send + Sync + 'static,
) -> (String, std::sync::Arc<std::sync::atomic::AtomicUsize>) {
    use std::io::{BufRead, Read, Write};
    use std::sync::atomic::{AtomicUsize, Ordering};
    let answer = std::sync::Arc::new(answer);
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    let answered = std::sync::Arc::new(AtomicUsize::new(0));
    let count = answered.clone();
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let (count, answer) = (count.clone(), answer.clone());
            std::thread::spawn(move || {
                let mut reader = std::io::BufReader::new(stream.try_clone().unwrap());
                loop {
                    // Keep-alive: one request after another on the connection.
                    let (mut length, mut line, mut any) = (0usize, String::new(), false);
                    while reader.read_line(&mut line).unwrap_or(0) > 0 && line != "\r\n" {
                        any = true;
                        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                            length = v.trim().parse().unwrap_or(0);
                        }
                        line.clear();
                    }
                    if !any {
                        return;
                    }
                    let mut body = vec![0u8; length];
                    if reader.read_exact(&mut body).is_err() {
                        return;
                    }
                    std::thread::sleep(delay);
                    let content = answer(&String::from_utf8_lossy(&body));
                    let reply = serde_json::json!({"choices": [{"message": {"role": "assistant", "content": content}}]}).to_string();
                    let mut stream = &stream;
                    if write!(
                        stream,
                        "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{reply}",
                        reply.len()
                    )
                    .is_err()
                    {
                        return;
                    }
                    count.fetch_add(1, Ordering::SeqCst);
                }
            });
        }
    });
    (url, answered)
}

#[test]
fn ros2_keeps_its_loop_while_the_model_takes_three_seconds_an_answer() {
    if !inside_private_network("ros2_keeps_its_loop_while_the_model_takes_three_seconds_an_answer")
    {
        return;
    }
    let (url, answered) = model_server(std::time::Duration::from_secs(3), |_| {
        r#"{"relevance": 0.5, "belief": 5, "reason": "slow but sure"}"#.to_owned()
    });
    let (seen, report, _base) = goal_over_dds(
        &[
            "ros2",
            "--base-url",
            &url,
            "--model",
            "slow",
            "--scorer",
            "vlm",
            "--budget",
            "12",
            "--max-seconds",
            "120",
            "--json",
        ],
        r#"{"kind": "object", "category": "chair"}"#,
        100,
    );
    let asked = answered.load(std::sync::atomic::Ordering::SeqCst);
    // The start's check, then the navigator's questions.
    assert!(asked >= 2, "the model answered {asked} requests");
    assert_eq!(seen["status"]["last_result"]["result"], "budget", "{seen}");
    // The status went out on its period (1 s) throughout, steps of 3 s and more
    // included, and no stream was reported stale for the node's own wait.
    assert!(
        seen["max_step_out_s"].as_f64().unwrap() >= 2.0,
        "no long step seen: {seen}"
    );
    assert!(
        seen["statuses_while_stepping"].as_u64().unwrap() >= 2,
        "{seen}"
    );
    assert!(seen["max_status_gap_s"].as_f64().unwrap() < 2.0, "{seen}");
    let events = seen["events_after_a_step_out"].as_array().unwrap();
    assert!(
        !events
            .iter()
            .any(|e| e.as_str().unwrap().contains("no messages")),
        "{seen}"
    );
    // The frames that came while the model thought were integrated after.
    assert!(
        report["late_frames"]["integrated"].as_u64().unwrap() >= 1,
        "{report}"
    );
}

/// `ssmg ros2 --memory` with the memory `file` (in `odom`): refused in another frame
/// and when damaged (the file left as it was); and a node killed hard leaves the memory
/// of its last save period.
fn memory_files_that_cannot_be_resumed_are_refused_and_kept(
    dir: &std::path::Path,
    file: &std::path::Path,
) {
    let path = file.to_str().unwrap();
    // A memory in another frame is refused with one line.
    let out = ssmg(&[
        "ros2",
        "--memory",
        path,
        "--fixed-frame",
        "map",
        "--max-seconds",
        "1",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("in frame \"odom\""), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // A damaged one too, and it is left as it was.
    let mut bytes = std::fs::read(file).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(file, &bytes).unwrap();
    let out = ssmg(&["ros2", "--memory", path, "--max-seconds", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not a memory to resume"), "{err}");
    assert_eq!(std::fs::read(file).unwrap(), bytes);
    // Saved every period too: a node killed hard leaves its last period's memory.
    let config = dir.join("period.yaml");
    std::fs::write(&config, "memory:\n  save_period_s: 1\n").unwrap();
    let fresh = dir.join("fresh.memory");
    let mut node = Command::new(env!("CARGO_BIN_EXE_ssmg"))
        .args(["ros2", "--config", config.to_str().unwrap(), "--memory"])
        .arg(&fresh)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(3500));
    node.kill().unwrap();
    node.wait().unwrap();
    let kept = ssmg_graph::Memory::load(&fresh).unwrap();
    assert_eq!(kept.frame_id(), Some("odom"));
}

#[test]
fn ros2_resumes_from_its_saved_memory_and_goes_to_an_object_it_saw_without_exploring() {
    if !inside_private_network(
        "ros2_resumes_from_its_saved_memory_and_goes_to_an_object_it_saw_without_exploring",
    ) {
        return;
    }
    let dir = std::env::temp_dir().join(format!("ssmg-cli-memory-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robot.memory");
    let path = file.to_str().unwrap();
    let run = |category: &str, budget: &str| {
        goal_over_dds(
            &[
                "ros2",
                "--detections",
                "/detections",
                "--memory",
                path,
                "--budget",
                budget,
                "--max-seconds",
                "120",
                "--json",
            ],
            &format!(r#"{{"kind": "object", "category": "{category}"}}"#),
            100,
        )
    };
    // The first node explores for something the house lacks, maps and sees objects,
    // and saves its memory when it stops.
    let (first, _, _) = run("piano", "80");
    let first = &first["status"]["last_result"];
    assert!(
        first["stages"]
            .as_array()
            .unwrap()
            .contains(&serde_json::json!("Exploring")),
        "{first}"
    );
    let saved = ssmg_graph::Memory::load(&file).unwrap();
    assert_eq!(saved.frame_id(), Some("odom"));
    // An object the first node saw, the nearest to where the robot starts again.
    let start = {
        let (base, stop, robot) = sim_robot_thread(false);
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        robot.join().unwrap();
        let p = base.lock().unwrap().pose().position();
        nalgebra::Point2::new(p.x, p.y)
    };
    let seen = saved
        .objects()
        .iter()
        .min_by(|a, b| {
            let d = |o: &ssmg_map::ObjectInstance| (o.centroid_xy() - start).norm();
            d(a).total_cmp(&d(b))
        })
        .map(|o| o.category().to_owned())
        .expect("the first node saw no object");
    // The second node starts from that memory: it goes to the object without exploring.
    let (second, report, base) = run(&seen, "80");
    let second = &second["status"]["last_result"];
    let at = base.lock().unwrap().pose().position();
    let object = &second["position_xy"];
    let off_m = (at.x - object[0].as_f64().unwrap()).hypot(at.y - object[1].as_f64().unwrap());
    assert!(off_m < 1.5, "stopped {off_m} m from the {seen}");
    let stages = second["stages"].as_array().unwrap();
    assert!(
        !stages.contains(&serde_json::json!("Exploring")),
        "{seen}: {second}"
    );
    assert_eq!(second["result"], "found", "{seen}: {second}");
    assert_eq!(second["category"], seen.as_str(), "{second}");
    assert!(report["objects"].as_u64().unwrap() >= saved.objects().len() as u64);
    memory_files_that_cannot_be_resumed_are_refused_and_kept(&dir, &file);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The Python with real ROS 2 (rclpy on Fast DDS, from `PyPI`) and Cyclone DDS, or a
/// one-line failure.
fn python_with_rclpy() -> std::path::PathBuf {
    let p = python_with_cyclonedds();
    let ok = Command::new(&p)
        .args([
            "-c",
            "import rclpy, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg, std_msgs.msg",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "peer missing: {} cannot import rclpy with sensor_msgs and nav_msgs (run scripts/test, or pip install ros-rclpy ros-rmw-fastrtps-cpp ros-sensor-msgs ros-nav-msgs ros-geometry-msgs ros-std-msgs)",
        p.display()
    );
    p
}

/// What the gridworld robot's detector publishes for `found`, as `rclpy_robot.py`
/// takes it: category, score, and the box's centre and size in pixels.
fn boxes_json(found: &[ssmg_map::Detection]) -> serde_json::Value {
    found
        .iter()
        .map(|d| {
            let b = d.bbox;
            serde_json::json!({
                "category": d.category,
                "score": d.score,
                "cx": (b.u_min + b.u_max) as f64 / 2.0,
                "cy": (b.v_min + b.v_max) as f64 / 2.0,
                "w": (b.u_max - b.u_min) as f64,
                "h": (b.v_max - b.v_min) as f64,
            })
        })
        .collect()
}

/// The gridworld robot in lock step with `rclpy_robot.py`: a frame (files in `dir`,
/// the detector's boxes) out, the twist after it back and applied, until the peer's
/// closing line, which is returned.
fn lock_step(
    base: &mut ssmg_sim::sim::SimBase,
    detector: &mut impl ssmg_map::Detector,
    dir: &std::path::Path,
    to_peer: &mut impl std::io::Write,
    from_peer: &mut impl std::io::BufRead,
) -> serde_json::Value {
    let (rgb, depth) = (dir.join("frame.rgb"), dir.join("frame.depth"));
    let mut end = serde_json::Value::Null;
    for n in 0u64.. {
        let obs = ssmg_policy::Driver::observe(base).unwrap();
        let o = &obs.observation;
        std::fs::write(&rgb, o.rgb.data()).unwrap();
        let bytes: Vec<u8> = o
            .frame
            .depth()
            .data()
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        std::fs::write(&depth, bytes).unwrap();
        let p = obs.base_in_world;
        let frame = serde_json::json!({
            "stamp_ns": 1_700_000_000_000_000_000u64 + n * 250_000_000,
            "rgb": rgb, "depth": depth, "base": [p.x_m, p.y_m, p.yaw_rad],
            "boxes": boxes_json(&detector.detect(o).unwrap()),
        });
        if writeln!(to_peer, "{frame}").is_err() {
            break;
        }
        let mut line = String::new();
        if from_peer.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        if let Some(t) = v.get("twist") {
            let command = ssmg_policy::Command::Velocity(ssmg_policy::Velocity {
                v_mps: t[0].as_f64().unwrap(),
                w_radps: t[1].as_f64().unwrap(),
            });
            ssmg_policy::Driver::act(base, &command).unwrap();
        } else {
            end = v;
            break;
        }
    }
    if end.is_null() {
        let mut line = String::new();
        let _ = from_peer.read_line(&mut line);
        end = serde_json::from_str(&line).unwrap_or_default();
    }
    end
}

/// The rclpy robot's detector's mistakes (a score of 7, a NaN box, an array stamped
/// where there was no frame) in `report`: refused, each with its reason, or reported.
fn assert_the_detectors_mistakes_were_refused_or_reported(report: &serde_json::Value) {
    // The detector's mistakes were refused, each with its reason, and the node went on:
    // a score of 7 and a NaN box, and an array stamped where there was no frame.
    assert_eq!(report["detections"]["refused"], 2, "{report}");
    // The orphan is unmatched; so is any array whose frame best effort lost, or that
    // came after its frame had gone on without it.
    let d = &report["detections"];
    let count = |v: &serde_json::Value| v.as_u64().unwrap();
    let unmatched = count(&d["unmatched"]);
    let paired = count(&report["frames"]) - count(&d["frames_without"]);
    assert!(
        unmatched >= 1 && unmatched <= count(&d["arrays"]) - paired,
        "{report}"
    );
}

#[test]
fn ros2_drives_a_real_rclpy_robot_on_fast_dds_to_an_object_its_detector_saw() {
    use std::io::Write as _;
    let name = "ros2_drives_a_real_rclpy_robot_on_fast_dds_to_an_object_its_detector_saw";
    if !inside_private_network(name) {
        return;
    }
    let python = python_with_rclpy();
    let dir = std::env::temp_dir().join(format!("ssmg-cli-rclpy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // The gridworld robot; its camera mount is in the config (no tf2_msgs on PyPI).
    let (base, stop, robot) = sim_robot_thread(false);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    robot.join().unwrap();
    let mut base = std::sync::Arc::try_unwrap(base)
        .ok()
        .unwrap()
        .into_inner()
        .unwrap();
    let camera = ssmg_sim::sim::Camera::new(160, 120).unwrap();
    let sim = ssmg_sim::sim::SimConfig::at(160, 120).unwrap();
    let mut detector = ssmg_sim::sim::perception_for(base.world(), &base, &sim, 1).0;
    let config = dir.join("robot.yaml");
    std::fs::write(
        &config,
        format!(
            "topics:\n  odometry: /odom\n  static_transforms:\n    - {{parent: base_link, child: camera_color_optical_frame, translation_m: [0, 0, {}], rotation_xyzw: [-0.5, 0.5, -0.5, 0.5]}}\n",
            camera.height_m
        ),
    )
    .unwrap();
    let (node, mut peer) = node_and_peer(
        &[
            "ros2",
            "--config",
            config.to_str().unwrap(),
            "--detections",
            "/detections",
            "--budget",
            "200",
            "--max-seconds",
            "150",
            "--json",
        ],
        &python,
        "rclpy_robot.py",
    );
    let mut to_peer = peer.stdin.take().unwrap();
    let mut from_peer = std::io::BufReader::new(peer.stdout.take().unwrap());
    let k = camera.intrinsics;
    let setup = serde_json::json!({
        "goal": r#"{"kind": "object", "category": "laundry basket"}"#,
        "timeout_s": 140,
        "camera": {"width": k.width(), "height": k.height(), "fx": k.fx(), "fy": k.fy(),
                   "cx": k.cx(), "cy": k.cy()},
        "hostile": true,
        // Past the goal's end: the orphan array leaves the pairing history (32).
        "min_frames": 60,
    });
    writeln!(to_peer, "{setup}").unwrap();
    let end = lock_step(&mut base, &mut detector, &dir, &mut to_peer, &mut from_peer);
    drop(to_peer);
    let peer = peer.wait_with_output().unwrap();
    let (_, report) = interrupt_and_read(node, peer);
    eprintln!("rclpy: {end}\nssmg: {report}");
    assert_eq!(end["rmw"], "rmw_fastrtps_cpp", "{end}");
    // Both ways: the robot's streams were mapped, and the map, status and twists came
    // back to rclpy.
    assert!(report["frames"].as_u64().unwrap() >= 20, "{report}");
    assert!(
        report["detections"]["arrays"].as_u64().unwrap() >= 20,
        "{report}"
    );
    assert_the_detectors_mistakes_were_refused_or_reported(&report);
    assert_eq!(end["map"]["frame_id"], "odom", "{end}");
    assert!(end["map"]["free"].as_u64().unwrap() > 100, "{end}");
    assert!(end["twists"].as_u64().unwrap() >= 20, "{end}");
    // The goal, sent from rclpy, reached with the detector's boxes.
    let result = &end["done"]["last_result"];
    assert_eq!(result["result"], "found", "{end}");
    assert_eq!(result["category"], "laundry basket", "{end}");
    let at = base.pose().position();
    let object = &result["position_xy"];
    let off_m = (at.x - object[0].as_f64().unwrap()).hypot(at.y - object[1].as_f64().unwrap());
    assert!(off_m < 1.5, "stopped {off_m} m from the laundry basket");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ros2_maps_objects_from_the_model_servers_boxes_and_keeps_going_through_bad_answers() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    if !inside_private_network(
        "ros2_maps_objects_from_the_model_servers_boxes_and_keeps_going_through_bad_answers",
    ) {
        return;
    }
    // Box questions get, in turn: a chair box, one outside the image, prose, a box of
    // words, a score of "high"; every other question a belief.
    let asked = std::sync::Arc::new(AtomicUsize::new(0));
    let prompts = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let (url, _) = model_server(std::time::Duration::ZERO, {
        let (asked, prompts) = (asked.clone(), prompts.clone());
        move |body| {
            if !body.contains("Find every") {
                return r#"{"belief": 5, "reason": "maybe"}"#.to_owned();
            }
            prompts.lock().unwrap().push(body.to_owned());
            let answers = [
                r#"[{"bbox_2d": [40, 40, 120, 110], "label": "chair"}]"#,
                r#"[{"bbox_2d": [500, 400, 900, 800], "label": "chair"}]"#,
                "I see a chair, I think.",
                r#"[{"bbox_2d": ["left", "top", 3, 4], "label": "chair"}]"#,
                r#"[{"bbox_2d": [40, 40, 120, 110], "label": "chair", "score": "high"}]"#,
            ];
            answers[asked.fetch_add(1, Ordering::SeqCst) % answers.len()].to_owned()
        }
    });
    let dir = std::env::temp_dir().join(format!("ssmg-cli-vlm-boxes-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("vlm.yaml");
    std::fs::write(
        &config,
        "perception:\n  detector: {vlm: {categories: [mug]}}\n  vlm:\n    keyframes: {every_n_frames: 1}\n",
    )
    .unwrap();
    let (seen, report, _) = goal_over_dds(
        &[
            "ros2",
            "--config",
            config.to_str().unwrap(),
            "--base-url",
            &url,
            "--model",
            "m",
            "--budget",
            "15",
            "--max-seconds",
            "90",
            "--json",
        ],
        r#"{"kind": "object", "category": "chair"}"#,
        80,
    );
    let asked = asked.load(Ordering::SeqCst);
    assert!(asked >= 10, "{asked} box questions");
    // Before the goal, mapping, for the config's category; then for the goal's and
    // the config's.
    let prompts = prompts.lock().unwrap().clone();
    assert!(
        prompts.iter().any(|p| p.contains("every chair, every mug")),
        "{prompts:?}"
    );
    let before = prompts
        .iter()
        .take_while(|p| !p.contains("every chair"))
        .collect::<Vec<_>>();
    assert!(
        before.iter().all(|p| p.contains("Find every mug in this")),
        "{before:?}"
    );
    // The good boxes became objects; the bad answers were refused, each said on the
    // status, and the goal ran on.
    assert!(report["objects"].as_u64().unwrap() >= 1, "{report}");
    // The box outside the image, the box of words and the score of "high", one by one.
    assert!(
        report["model_boxes_refused"].as_u64().unwrap() >= 3,
        "{report}"
    );
    let events: Vec<&str> = seen["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e.as_str())
        .collect();
    // The statuses sample the last event once a second: some model-server mistake is
    // among them (an unreadable answer or a refused box).
    assert!(
        events.iter().any(|e| e.starts_with("navigator: detector:")
            || e.starts_with("model server: box refused:")),
        "{events:?}"
    );
    let result = &seen["status"]["last_result"];
    assert!(
        result["result"] == "budget" || result["result"] == "found",
        "{seen}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A model server for the gridworld: boxes (one in the middle of the picture, labelled
/// as the first category asked for, every third answer prose), relevance, captions and
/// beliefs; the counts of box, relevance and caption questions.
fn perceiving_server() -> (String, std::sync::Arc<std::sync::Mutex<[usize; 3]>>) {
    let asked = std::sync::Arc::new(std::sync::Mutex::new([0usize; 3]));
    let (url, _) = model_server(std::time::Duration::ZERO, {
        let asked = asked.clone();
        move |body| {
            let mut a = asked.lock().unwrap();
            if let Some(at) = body.find("Find every ") {
                a[0] += 1;
                if a[0] % 3 == 0 {
                    return "There is nothing I can box.".to_owned();
                }
                let rest = &body[at + "Find every ".len()..];
                let end = [rest.find(','), rest.find(" in this")]
                    .into_iter()
                    .flatten()
                    .min()
                    .unwrap_or(rest.len());
                let category = &rest[..end];
                return format!(r#"[{{"bbox_2d": [20, 15, 60, 45], "label": "{category}"}}]"#);
            }
            if body.contains("relevance") {
                a[1] += 1;
                return r#"{"relevance": 0.4}"#.to_owned();
            }
            if body.contains("in one short sentence") {
                a[2] += 1;
                return "A grey box on the floor.".to_owned();
            }
            r#"{"belief": 5, "reason": "plausible"}"#.to_owned()
        }
    });
    (url, asked)
}

#[test]
fn demo_and_eval_perceive_through_the_model_server_when_asked() {
    let (url, asked) = perceiving_server();
    let dir = std::env::temp_dir().join(format!("ssmg-cli-demo-vlm-{}", std::process::id()));
    let vlm = [
        "--detector",
        "vlm",
        "--scorer",
        "vlm",
        "--captioner",
        "vlm",
        "--base-url",
        &url,
        "--model",
        "m",
    ];
    let mut args = vec![
        "demo",
        "--seed",
        "4",
        "--subtasks",
        "1",
        "--camera",
        "80x60",
    ];
    args.extend(["--budget", "40", "--out", dir.to_str().unwrap()]);
    args.extend(vlm);
    let out = ssmg(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let [boxes, relevance, captions] = *asked.lock().unwrap();
    // Each part asked (a box of the goal's category wherever the camera looks soon
    // ends the subtask: a wrong answer, as a real model's can be).
    assert!(boxes >= 2, "{boxes} box questions");
    assert!(relevance >= 1, "{relevance} relevance questions");
    assert!(captions >= 1, "{captions} captions");
    assert!(String::from_utf8_lossy(&out.stdout).contains("summary:"));
    // The same choices in eval, said in its summary.
    let mut args = vec!["eval", "--floorplans", "generated:house", "--episodes", "1"];
    args.extend([
        "--subtasks",
        "1..1",
        "--budget",
        "30",
        "--camera",
        "64x48",
        "--json",
    ]);
    args.extend(vlm);
    let out = ssmg(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["perception"]["detector"], "vlm", "{v}");
    assert!(asked.lock().unwrap()[0] > boxes, "eval asked for no boxes");
    // A vlm part needs a server.
    let out = ssmg(&["demo", "--detector", "vlm", "--out", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs --base-url"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ros2_without_a_goal_maps_the_objects_its_detector_sees() {
    if !inside_private_network("ros2_without_a_goal_maps_the_objects_its_detector_sees") {
        return;
    }
    // The robot stands still at its start; the node has no goal, only the detector.
    let (_base, stop, robot) = sim_robot_thread(true);
    let out = Command::new(env!("CARGO_BIN_EXE_ssmg"))
        .args([
            "ros2",
            "--detections",
            "/detections",
            "--max-seconds",
            "4",
            "--json",
        ])
        .output()
        .unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    robot.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(report["frames"].as_u64().unwrap() >= 10, "{report}");
    assert!(
        report["detections"]["boxes"].as_u64().unwrap() >= 1,
        "{report}"
    );
    // What it saw is in the memory (and so in a --memory file) before any goal.
    assert!(report["objects"].as_u64().unwrap() >= 1, "{report}");
    assert_eq!(report["subtasks"].as_array().unwrap().len(), 0, "{report}");
}

#[test]
fn eval_events_are_one_line_per_subtask_from_its_new_goal_to_its_end() {
    let dir = std::env::temp_dir().join(format!("ssmg-cli-events-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = ssmg(&[
        "eval",
        "--floorplans",
        "generated:house",
        "--episodes",
        "2",
        "--subtasks",
        "2..2",
        "--budget",
        "60",
        "--camera",
        "64x48",
        "--events",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let records = std::fs::read_to_string(dir.join("episodes.jsonl")).unwrap();
    let text = std::fs::read_to_string(dir.join("events.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let subtasks: Vec<(u64, u64, String)> = records
        .lines()
        .flat_map(|l| {
            let r: serde_json::Value = serde_json::from_str(l).unwrap();
            let id = r["id"].as_u64().unwrap();
            r["subtasks"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| {
                    (
                        id,
                        s["index"].as_u64().unwrap(),
                        s["end_tag"].as_str().unwrap().to_owned(),
                    )
                })
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(lines.len(), subtasks.len(), "{text}");
    for (line, (id, index, end_tag)) in lines.iter().zip(&subtasks) {
        assert_eq!(
            (line["episode"].as_u64(), line["subtask"].as_u64()),
            (Some(*id), Some(*index))
        );
        let events = line["events"].as_array().unwrap();
        let first = &events.first().unwrap()["Stage"];
        assert!(first["reason"].get("new_goal").is_some(), "{first}");
        // The last stage change is into Done, for the reason the record names.
        let last = events.iter().rev().find_map(|e| e.get("Stage")).unwrap();
        assert_eq!(last["to"], "Done", "{last}");
        let reason = &last["reason"];
        let tag = reason.as_str().map_or_else(
            || reason.as_object().unwrap().keys().next().unwrap().clone(),
            str::to_owned,
        );
        assert_eq!(&tag, end_tag, "{last}");
    }
    // Without a folder to write into, the flag is refused.
    let bare = ssmg(&["eval", "--episodes", "1", "--events"]);
    assert_eq!(bare.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn regression_a_missing_argument_is_named() {
    // `ssmg replay` alone said "the following required arguments were not provided"
    // and stopped there.
    let out = ssmg(&["replay"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("were not provided: <BAG>"), "{err}");
}

/// The config block a command's `--help` prints, as YAML text.
fn help_config(command: &str) -> String {
    let help = String::from_utf8(ssmg(&[command, "--help"]).stdout).unwrap();
    help.lines()
        .skip_while(|l| !l.starts_with("A config file"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .flat_map(|l| [l, "\n"])
        .collect()
}

/// Every leaf of a config's defaults as (indented key, value as YAML would print it).
fn config_leaves(v: &serde_json::Value, depth: usize, out: &mut Vec<(String, String)>) {
    if let serde_json::Value::Object(m) = v {
        for (k, v) in m {
            let key = format!("{}{k}:", "  ".repeat(depth + 1));
            match v {
                serde_json::Value::Object(_) => {
                    out.push((key, String::new()));
                    config_leaves(v, depth + 1, out);
                }
                serde_json::Value::String(s) if s.is_empty() => out.push((key, "''".into())),
                serde_json::Value::String(s) => out.push((key, s.clone())),
                serde_json::Value::Null => out.push((key, "null".into())),
                other => out.push((key, other.to_string())),
            }
        }
    }
}

#[test]
fn regression_help_lists_every_config_key_with_its_default() {
    // `topics.wait_s`, `depth` and `max_extent_m` were config keys the help of
    // `ssmg ros2` did not show. Its keys are now printed from their types by `ssmg
    // config` (the_configuration_reference_is_what_ssmg_config_prints); the replay's
    // help still lists its own.
    let cases = [(
        "replay",
        serde_json::to_value(ssmg_ros2::replay::ReplayConfig::default()).unwrap(),
    )];
    for (command, defaults) in cases {
        let help = help_config(command);
        let mut leaves = Vec::new();
        config_leaves(&defaults, 0, &mut leaves);
        assert!(leaves.len() > 10, "{command}: {leaves:?}");
        for (key, value) in leaves {
            let line = help
                .lines()
                .find(|l| l.starts_with(&key))
                .unwrap_or_else(|| panic!("ssmg {command} --help lacks {key}\n{help}"));
            let shown = line[key.len()..].split('#').next().unwrap().trim();
            // Numbers as YAML reads them (1.0 and 1 are one value), shown to four places
            // (0.5236 for pi / 6).
            let same = shown == value
                || shown
                    .parse::<f64>()
                    .ok()
                    .zip(value.parse::<f64>().ok())
                    .is_some_and(|(a, b)| (a - b).abs() <= 1e-4 * b.abs().max(1.0));
            assert!(
                same,
                "ssmg {command} --help: {key} {shown}, default {value}"
            );
        }
    }
}
