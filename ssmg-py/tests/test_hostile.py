"""Hostile calls on the Python package: threads, models that call back or are
interrupted, arrays far too large, files that are not files. Each was a hang, a lost
Ctrl-C, an abort or a replaced device before."""

import os
import threading
import time

import numpy as np
import pytest

import ssmg


def frame(h=60, w=80, depth_m=2.0):
    rgb = np.zeros((h, w, 3), np.uint8)
    depth = np.full((h, w), depth_m, np.float32)
    pose = ssmg.world_from_camera_on_base(0.0, 0.0, 0.0, 1.31)
    return rgb, depth, pose, (0.0, 0.0, 0.0)


class SlowDetector:
    """A Python model that holds the interpreter for a while each frame."""

    def detect(self, obs):
        t = time.time()
        while time.time() - t < 0.01:
            pass
        return []


def test_regression_one_thread_stepping_and_another_reading_never_deadlock():
    nav = ssmg.Navigator(detector=SlowDetector())
    nav.next_goal("chair")
    done = threading.Event()
    reads = []

    def reader():
        while not done.is_set():
            reads.append(nav.steps)
            reads.append(nav.stage)

    t = threading.Thread(target=reader)
    t.start()
    for _ in range(20):
        nav.step(*frame())
    done.set()
    t.join(timeout=10)
    assert not t.is_alive(), "the reading thread is stuck"
    assert len(reads) > 2
    assert nav.steps == 20


class ReentrantDetector:
    def __init__(self):
        self.nav = None
        self.errors = []

    def detect(self, obs):
        for call in (lambda: self.nav.events(), lambda: self.nav.step(*frame())):
            try:
                call()
            except RuntimeError as e:
                self.errors.append(str(e))
        return []


def test_regression_a_model_calling_its_navigator_gets_a_runtime_error_not_a_hang():
    det = ReentrantDetector()
    nav = ssmg.Navigator(detector=det)
    det.nav = nav
    nav.next_goal("chair")
    nav.step(*frame())
    assert len(det.errors) == 2, det.errors
    assert all("from inside one of its own models" in e for e in det.errors), det.errors
    # The navigator is still usable afterwards.
    nav.step(*frame())
    assert nav.steps == 2


class InterruptedScorer:
    def __init__(self, exc):
        self.exc, self.calls = exc, 0

    def score(self, obs, text):
        self.calls += 1
        raise self.exc


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), SystemExit(3)])
def test_regression_ctrl_c_and_exit_inside_a_model_reach_the_caller(exc):
    scorer = InterruptedScorer(exc)
    nav = ssmg.Navigator(scorer=scorer)
    nav.next_goal("chair")
    with pytest.raises(type(exc)):
        nav.step(*frame())
    # Raised, not only recorded: the next step runs the model again and raises again.
    with pytest.raises(type(exc)):
        nav.step(*frame())
    assert scorer.calls == 2


class FloodDetector:
    def detect(self, obs):
        d = {"category": "chair", "score": 0.5, "box": (0, 0, 4, 4)}
        return [d] * 1_000_000


def test_regression_a_million_detections_are_cut_to_the_limit_with_an_event():
    nav = ssmg.Navigator(detector=FloodDetector())
    nav.next_goal("chair")
    t = time.time()
    nav.step(*frame())
    assert time.time() - t < 20
    notes = [e for e in nav.events() if e["kind"] == "model"]
    assert notes and "1000000 detections; the first 256" in notes[0]["detail"], notes


def test_regression_arrays_far_too_large_are_refused_before_they_are_copied():
    nav = ssmg.Navigator()
    nav.next_goal("chair")
    rgb, depth, pose, base = frame()
    huge = np.broadcast_to(np.zeros(3, np.uint8), (60_000, 60_000, 3))
    t = time.time()
    with pytest.raises(ValueError, match="more than the limit"):
        nav.step(huge, depth, pose, base)
    with pytest.raises(ValueError, match="more than the limit"):
        nav.step(rgb, np.broadcast_to(np.float32(1), (1, 30_000_000)), pose, base)
    with pytest.raises(ValueError, match="more than the limit"):
        ssmg.skeleton(np.broadcast_to(np.bool_(True), (60_000, 60_000)))
    with pytest.raises(ValueError, match="more than the limit"):
        ssmg.Goal.image("chair", huge)
    assert time.time() - t < 5


def test_regression_bounds_beyond_the_extent_are_refused():
    with pytest.raises(ValueError, match="wider than 200"):
        ssmg.Navigator(bounds=(0, 0, 800, 800))
    assert ssmg.Navigator(bounds=(0, 0, 150, 150)) is not None
    assert ssmg.Navigator(config={"max_extent_m": 300.0}, bounds=(0, 0, 500, 500)) is not None


def test_regression_files_that_are_not_regular_files_are_refused(tmp_path):
    nav = ssmg.Navigator()
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="not a regular file"):
        nav.memory.save(str(fifo))
    assert fifo.is_fifo()
    with pytest.raises(Exception, match="not a regular file"):
        ssmg.Navigator.load(str(fifo))
    with pytest.raises(Exception, match="not a regular file"):
        ssmg.Navigator.load("/dev/zero")
