"""ssmg.Navigator from Python: argument checks, Python models (good, garbage, raising),
null models, events, and memory save and load."""

import math

import numpy as np
import pytest

import ssmg


def frame(h=60, w=80, depth_m=2.0):
    rgb = np.zeros((h, w, 3), np.uint8)
    depth = np.full((h, w), depth_m, np.float32)
    pose = ssmg.world_from_camera_on_base(0.0, 0.0, 0.0, 1.31)
    return rgb, depth, pose, (0.0, 0.0, 0.0)


def test_wrong_dtypes_and_shapes_name_the_argument_and_the_expected_shape():
    nav = ssmg.Navigator()
    nav.next_goal("chair")
    rgb, depth, pose, base = frame()
    with pytest.raises(TypeError, match=r"rgb must have dtype uint8, got float32"):
        nav.step(rgb.astype(np.float32), depth, pose, base)
    with pytest.raises(ValueError, match=r"rgb: shape \(60, 80\), expected \(H, W, 3\)"):
        nav.step(rgb[:, :, 0], depth, pose, base)
    with pytest.raises(TypeError, match=r"depth must be a numpy array of shape \(H, W\) or \(H, W, 1\)"):
        nav.step(rgb, depth.tolist(), pose, base)
    with pytest.raises(TypeError, match="depth must have dtype float32, got float64"):
        nav.step(rgb, depth.astype(np.float64), pose, base)
    with pytest.raises(ValueError, match="must agree"):
        nav.step(rgb, depth[:30], pose, base)
    with pytest.raises(ValueError, match="world_from_camera its rotation block is not a rotation"):
        nav.step(rgb, depth, np.eye(4) * 2 + np.diag([0, 0, 0, -1]), base)
    with pytest.raises(ValueError, match="base_pose .* is not finite"):
        nav.step(rgb, depth, pose, (math.nan, 0.0, 0.0))
    with pytest.raises(TypeError, match="base_pose must be a tuple"):
        nav.step(rgb, depth, pose, "here")
    # An (H, W, 1) depth is accepted, and so is a non-contiguous view.
    assert nav.step(rgb, depth[:, :, None], pose, base).action in {"stop", "forward", "turn_left", "turn_right"}
    wide = np.zeros((60, 160, 3), np.uint8)[:, ::2]
    assert str(nav.step(wide, depth, pose, base)) in {"stop", "forward", "turn_left", "turn_right"}


def test_config_keys_and_variants_are_checked():
    with pytest.raises(ValueError, match="config.step_budjet: unknown field `step_budjet`"):
        ssmg.Navigator({"step_budjet": 3})
    with pytest.raises(ValueError, match=r'config.step_budget: invalid type: string "many"'):
        ssmg.Navigator({"step_budget": "many"})
    with pytest.raises(ValueError, match="step_budget"):
        ssmg.Navigator({"step_budget": 0})
    with pytest.raises(ValueError, match='unknown variant "best"'):
        ssmg.Navigator(variant="best")
    with pytest.raises(ValueError, match="bounds"):
        ssmg.Navigator(bounds=(0, 0, -1, 5))
    with pytest.raises(TypeError, match="detector must have a detect"):
        ssmg.Navigator(detector=object())
    with pytest.raises(ValueError, match="not both"):
        ssmg.Navigator(reasoner=ssmg.vlm_reasoner("http://127.0.0.1:9/v1", "m"), chat_model=object())
    with pytest.raises(RuntimeError, match="no goal"):
        ssmg.Navigator().step(*frame())
    with pytest.raises(ValueError, match="batch_size must be at least 1"):
        ssmg.vlm_reasoner("http://127.0.0.1:9/v1", "m", batch_size=0)
    with pytest.raises(ValueError, match=r"config.vlm_budget: invalid value: integer `-1`"):
        ssmg.Navigator({"vlm_budget": -1})
    ssmg.Navigator({"vlm_budget": 0, "reuse_beliefs": False})
    with pytest.raises(ValueError, match=r"config.experimental.stop_rule: unknown variant `maybe`, expected `first_yes` or `second_yes`"):
        ssmg.Navigator({"experimental": {"stop_rule": "maybe"}})
    with pytest.raises(ValueError, match=r"config.experimental.stop_rule: invalid type: boolean `true`"):
        ssmg.Navigator({"experimental": {"stop_rule": True}})
    ssmg.Navigator({"experimental": {"stop_rule": "first_yes"}})
    # The experiments are out of the navigator's own keys.
    with pytest.raises(ValueError, match=r"config.stop_rule: unknown field"):
        ssmg.Navigator({"stop_rule": "first_yes"})
    with pytest.raises(ValueError, match=r"config.reverify_after_steps: invalid value: integer `-1`"):
        ssmg.Navigator({"reverify_after_steps": -1})
    ssmg.Navigator({"reverify_after_steps": 10})
    # Every key of the configuration file's navigator section, nested ones as dicts.
    ssmg.Navigator({
        "experimental": {"frontier_prior": "value_and_length"},
        "floor_order": "by_index",
        "floor_question_steps": None,
        "floor_leave_margin": 3.0,
        "picture": {"size_px": 256},
        "plan_budget": {"max_passes": 50, "time_limit_s": 0.5},
        "memory": {"occupancy": {"log_odds_hit": 0.9}, "skeleton": {"erode_px": 1}},
        "stop_distance_m": 1.0,
        "lookahead_m": 0.5,
    })
    with pytest.raises(ValueError, match=r"config.memory.occupancy.log_odds_hot: unknown field"):
        ssmg.Navigator({"memory": {"occupancy": {"log_odds_hot": 0.9}}})
    with pytest.raises(ValueError, match=r"config.floor_leave_margin: NaN is not a finite number"):
        ssmg.Navigator({"floor_leave_margin": float("nan")})
    with pytest.raises(TypeError, match=r"config.picture: a object is no configuration value"):
        ssmg.Navigator({"picture": object()})


def test_goals_of_the_three_kinds():
    assert ssmg.Goal.object("chair").kind == "object"
    d = ssmg.Goal.description("chair", "the red chair by the window")
    assert (d.kind, d.category, d.text) == ("description", "chair", "the red chair by the window")
    i = ssmg.Goal.image("chair", np.zeros((8, 8, 3), np.uint8))
    assert i.kind == "image"
    with pytest.raises(ValueError, match="category is empty"):
        ssmg.Goal.object(" ")
    with pytest.raises(TypeError, match="goal must be an ssmg.Goal or a category string"):
        ssmg.Navigator().next_goal(3)


class RaisingDetector:
    def detect(self, obs):
        raise KeyError("model weights not loaded")


class GarbageDetector:
    def __init__(self):
        self.calls = 0

    def detect(self, obs):
        self.calls += 1
        return [{"category": "chair", "score": 7.0, "box": (0, 0, 4, 4)}]


class Scorer:
    def __init__(self):
        self.seen = None

    def score(self, obs, text):
        self.seen = (obs.rgb.shape, obs.depth.shape, obs.world_from_camera.shape, text)
        return "high"


class Chat:
    def complete(self, messages):
        raise ConnectionError("server gone")


def events_of(nav, n=3):
    nav.next_goal("chair")
    for _ in range(n):
        nav.step(*frame())
    return nav.events()


def test_a_raising_python_model_is_a_perception_failed_event_with_its_exception():
    ev = events_of(ssmg.Navigator(detector=RaisingDetector()))
    failed = [e for e in ev if e["kind"] == "recovery" and e["recovery"] == "PerceptionFailed"]
    assert failed, ev
    assert "KeyError" in failed[0]["detail"] and "model weights not loaded" in failed[0]["detail"]
    assert "test_navigator.py" in failed[0]["detail"], "the place it was raised is lost"


def test_garbage_answers_are_seam_errors_not_crashes():
    det, sc = GarbageDetector(), Scorer()
    ev = events_of(ssmg.Navigator(detector=det, scorer=sc))
    details = [e["detail"] for e in ev if e["kind"] == "recovery"]
    assert any("score 7 is not in [0, 1]" in d for d in details), details
    assert any("score() returned str, not a float" in d for d in details), details
    assert det.calls > 0
    # The scorer saw the observation as documented.
    assert sc.seen[:3] == ((60, 80, 3), (60, 80), (4, 4))
    assert sc.seen[3] == "Seems like there is a chair ahead."


def test_a_python_detection_with_a_bad_box_or_mask_is_refused():
    class Bad:
        def __init__(self, d):
            self.d = d

        def detect(self, obs):
            return [self.d]

    for d, why in [
        (ssmg.Detection("chair", 0.9, (0, 0, 100, 4)), "outside the 80 x 60 image"),
        (ssmg.Detection("chair", 0.9, (0, 0, 4, 4), np.zeros((5, 5), bool)), "mask is 5 x 5"),
        ({"score": 0.9, "box": (0, 0, 4, 4)}, "no category"),
        (ssmg.Detection("chair", 0.9, (0, 0, 4, 4), np.zeros((60, 80), np.uint8)), "mask must have dtype bool"),
    ]:
        ev = events_of(ssmg.Navigator(detector=Bad(d)), n=1)
        assert any(why in e["detail"] for e in ev if e["kind"] == "recovery"), (why, ev)


def test_a_raising_chat_model_is_a_reasoner_failure_never_a_crash(tmp_path):
    cam = ssmg.sim.Camera(80, 60)
    spec = ssmg.sim.generate_episodes(episodes=1, seed=3)["episodes"][0]
    ep = ssmg.sim.Episode(spec, cam)
    base = ssmg.sim.Base(ep.world, cam, ep.start)
    m = base.models()
    del m["reasoner"]
    nav = ssmg.Navigator({"step_budget": 300}, chat_model=Chat(), **m)
    # A category that is there: a detection of it is verified, and the model asked.
    nav.next_goal(ep.goals[0].goal)
    kinds = set()
    for _ in range(300):
        f = base.observe()
        c = nav.step(f.rgb, f.depth, f.world_from_camera, f.base_pose, cam.intrinsics)
        base.act(c)
        for e in nav.events():
            if e["kind"] == "recovery" and e["recovery"] == "ReasonerFailed":
                kinds.add(e["detail"])
        if c.end:
            break
    assert kinds, "the chat model was never asked"
    assert any("ConnectionError: server gone" in d for d in kinds), kinds


def test_memory_saves_and_loads_and_a_model_serves_one_navigator(tmp_path):
    spec = ssmg.sim.generate_episodes(episodes=1, seed=3)["episodes"][0]
    cam = ssmg.sim.Camera(80, 60)
    ep = ssmg.sim.Episode(spec, cam)
    base = ssmg.sim.Base(ep.world, cam, ep.start)
    models = base.models()
    nav = ssmg.Navigator({"step_budget": 60}, **models)
    with pytest.raises(ValueError, match="already in use by another navigator"):
        ssmg.Navigator(**models)
    nav.next_goal(ep.goals[0].goal)
    for _ in range(60):
        f = base.observe()
        c = nav.step(f.rgb, f.depth, f.world_from_camera, f.base_pose, cam.intrinsics)
        base.act(c)
        if c.end:
            break
    path = tmp_path / "memory.ssmg"
    nav.memory.save(path)
    again = ssmg.Navigator.load(path)
    assert again.memory.cell_counts == nav.memory.cell_counts
    assert again.memory.node_count == nav.memory.node_count
    assert [o["category"] for o in again.memory.objects] == [o["category"] for o in nav.memory.objects]
    assert nav.memory.cell_counts[0] > 100, "nothing was mapped"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError):
        ssmg.Navigator.load(path)
    with pytest.raises(OSError):
        ssmg.Navigator.load(tmp_path / "missing.ssmg")
    nav.clear_memory()
    assert nav.memory.cell_counts[0] == 0


def test_velocity_control_gives_speeds():
    nav = ssmg.Navigator({"control": "velocity"})
    nav.next_goal("chair")
    c = nav.step(*frame())
    assert c.action is None and isinstance(c.v_mps, float) and isinstance(c.w_radps, float)
    assert str(c).startswith("velocity(")


def test_a_subtask_ends_with_a_typed_result_named_as_everywhere():
    # "budget" as on the ROS status (it was "budget_exhausted" here); a stop at the
    # target is "found" with the object, a search that ends without it "not_found".
    spec = ssmg.sim.generate_episodes(episodes=1, seed=3)["episodes"][0]
    cam = ssmg.sim.Camera(80, 60)
    ep = ssmg.sim.Episode(spec, cam)
    base = ssmg.sim.Base(ep.world, cam, ep.start)
    nav = ssmg.Navigator({"step_budget": 150}, **base.models())
    results = []
    for goal in ep.goals[:3]:
        nav.next_goal(goal.goal)
        for _ in range(200):
            f = base.observe()
            c = nav.step(f.rgb, f.depth, f.world_from_camera, f.base_pose, cam.intrinsics)
            base.act(c)
            if not c.end:
                assert c.result is None
                continue
            assert c.end in ("stopped", "budget")
            r = c.result
            assert r["result"] in ("found", "not_found", "budget"), r
            assert (r["result"] == "budget") == (c.end == "budget"), (c.end, r)
            if r["result"] == "found":
                assert isinstance(r["object"], int) and r["category"] and r["accepted_by"], r
                assert r["position_xy"] is None or len(r["position_xy"]) == 2, r
            results.append(r["result"])
            break
    assert len(results) == 3, results


class _ModelServer:
    """An OpenAI-compatible server on loopback for the vlm_* models: boxes (a chair box,
    prose, a box outside the picture, in turn), relevance, captions; it keeps the
    prompts."""

    def __init__(self):
        import http.server
        import json
        import threading

        self.prompts = []
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                text = " ".join(p.get("text", "") for m in body["messages"]
                                for p in (m["content"] if isinstance(m["content"], list)
                                          else [{"text": m["content"]}]))
                server.prompts.append(text)
                boxes = [t for t in server.prompts if "Find every" in t]
                if "Find every" in text:
                    answer = ['[{"bbox_2d": [20, 15, 60, 45], "label": "chair"}]',
                              "No idea, sorry.",
                              '[{"bbox_2d": [500, 400, 900, 800], "label": "chair"}]'][(len(boxes) - 1) % 3]
                elif "relevance" in text:
                    answer = '{"relevance": 0.7}'
                elif "one short sentence" in text:
                    answer = "A chair by the wall."
                else:
                    answer = '{"belief": 5, "reason": "maybe"}'
                out = json.dumps({"choices": [{"message": {"role": "assistant",
                                                           "content": answer}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(out)))
                self.end_headers()
                self.wfile.write(out)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()


def test_a_model_server_detects_scores_and_captions_through_the_vlm_models():
    server = _ModelServer()
    try:
        nav = ssmg.Navigator(
            detector=ssmg.vlm_detector(server.url, "m", categories=["mug"], every_n_frames=1),
            scorer=ssmg.vlm_scorer(server.url, "m", every_n_frames=1),
            captioner=ssmg.vlm_captioner(server.url, "m", every_n_frames=1),
        )
        nav.next_goal("chair")
        for _ in range(4):
            nav.step(*frame())
    finally:
        server.httpd.shutdown()
    boxes = [p for p in server.prompts if "Find every" in p]
    assert len(boxes) == 4, server.prompts
    # The goal's category and the fixed one.
    assert "every chair, every mug" in boxes[0]
    assert any("relevance" in p for p in server.prompts)
    assert any("one short sentence" in p for p in server.prompts)
    # The chair boxes became objects; the prose answers are perception failures.
    assert any(o["category"] == "chair" for o in nav.memory.objects), nav.memory.objects
    events = nav.events()
    failed = [e for e in events if e["kind"] == "recovery" and e["recovery"] == "PerceptionFailed"]
    assert any("detector" in e["detail"] for e in failed), failed
    # The box outside the picture, refused with its reason.
    refused = [e["detail"] for e in events if e["kind"] == "model"]
    assert any(r.startswith("box refused:") and "outside" in r for r in refused), refused


def test_vlm_models_refuse_bad_settings():
    with pytest.raises(ValueError, match="box_format"):
        ssmg.vlm_detector("http://127.0.0.1:9/v1", "m", box_format="xywh")
    with pytest.raises(ValueError, match="keyframes"):
        ssmg.vlm_scorer("http://127.0.0.1:9/v1", "m", every_n_frames=0)
    with pytest.raises(ValueError, match="empty name"):
        ssmg.vlm_detector("http://127.0.0.1:9/v1", "m", categories=[" "])
    with pytest.raises(ValueError, match="timeout_s"):
        ssmg.vlm_captioner("http://127.0.0.1:9/v1", "m", timeout_s=0)
    with pytest.raises(TypeError, match="expected a detector"):
        ssmg.Navigator(detector=ssmg.vlm_scorer("http://127.0.0.1:9/v1", "m"))
