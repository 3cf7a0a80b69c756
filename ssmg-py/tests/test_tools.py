"""The stand-alone stages: skeleton (against the Rust command on a real map), plan,
occupancy grid, ROS maps, and the gridworld's pieces."""

import json
import math
import subprocess

import numpy as np
import pytest

import ssmg


def test_the_skeleton_of_a_real_map_is_the_rust_commands(floorplans, ssmg_bin):
    yaml = floorplans / "ros_maps" / "nav2_warehouse.yaml"
    ros = ssmg.load_ros_map(yaml)
    sk = ssmg.skeleton(ros.free, ros.resolution_m, min_spur_length_m=0.5)
    out = subprocess.run([str(ssmg_bin), "skeleton", "--map", str(yaml), "--json", "--min-spur-m", "0.5"],
                         check=True, capture_output=True, text=True).stdout
    rust = json.loads(out)
    kinds = [n.kind for n in sk.nodes]
    assert (rust["height"], rust["width"]) == sk.mask.shape == ros.free.shape
    assert rust["skeleton_px"] == int(sk.mask.sum())
    assert rust["edges"] == len(sk.edges)
    for k in ("junction", "endpoint", "cycle", "isolated"):
        assert rust[k + "s" if k != "isolated" else k] == kinds.count(k), k
    assert rust["free_cells"] == int(ros.free.sum())
    # Skeleton pixels are free, edges join listed nodes, polylines are (N, 2).
    assert not (sk.mask & ~ros.free).any()
    ids = {n.id for n in sk.nodes}
    assert all(e.a in ids and e.b in ids and e.polyline.shape[1] == 2 and e.length_m >= 0 for e in sk.edges)


def test_the_skeleton_of_a_plus_is_one_junction_and_four_endpoints():
    free = np.zeros((61, 61), bool)
    free[27:34, :] = True
    free[:, 27:34] = True
    sk = ssmg.skeleton(free)
    kinds = sorted(n.kind for n in sk.nodes)
    assert kinds == ["endpoint"] * 4 + ["junction"]
    j = next(n for n in sk.nodes if n.kind == "junction")
    assert abs(j.row - 30) <= 1 and abs(j.col - 30) <= 1
    with pytest.raises(TypeError, match="free must have dtype bool"):
        ssmg.skeleton(free.astype(np.uint8))
    with pytest.raises(ValueError, match="empty image"):
        ssmg.skeleton(np.zeros((0, 5), bool))


def test_skeleton_nodes_and_edges_are_sequences():
    free = np.zeros((61, 61), bool)
    free[27:34, :] = True
    free[:, 27:34] = True
    sk = ssmg.skeleton(free)
    import collections.abc

    for seq, n in ((sk.nodes, 5), (sk.edges, 4)):
        assert isinstance(seq, collections.abc.Sequence)
        assert len(seq) == n
        items = list(seq)
        assert len(items) == n
        assert [repr(x) for x in seq[1:3]] == [repr(x) for x in items[1:3]]
        assert [repr(x) for x in seq[::-1]] == [repr(x) for x in reversed(items)]
        assert repr(seq[-1]) == repr(items[-1]) and repr(seq[0]) == repr(items[0])
        with pytest.raises(IndexError, match="out of range"):
            seq[n]
        with pytest.raises(IndexError, match="out of range"):
            seq[-n - 1]
        with pytest.raises(TypeError, match="integers or slices"):
            seq["a"]
    # An edge outlives its skeleton and the skeleton's sequences.
    e = sk.edges[0]
    ids = {x.id for x in sk.nodes}
    del sk
    assert e.a in ids and e.b in ids and e.polyline.shape == (len(e.polyline), 2) and e.length_m > 0


def test_plan_orders_by_expected_travel_and_refuses_nonsense():
    d = [[0, 1, 10], [1, 0, 10], [10, 10, 0]]
    r = ssmg.plan(d, prob=[0, 0.1, 0.9])
    assert r["order"][0] == 0 and sorted(r["order"]) == [0, 1, 2]
    assert math.isfinite(r["expected_cost"]) and r["status"] in {"optimal", "converged"}
    u = ssmg.plan(np.array(d, float), prob=np.zeros(3))
    assert u["fallback"] == "uniform probabilities"
    b = ssmg.plan(d, belief=[0, 1, 9], tau=1.0, solver="exact")
    assert b["solver"] == "exact" and b["order"] == [0, 2, 1]
    with pytest.raises(ValueError, match="tau"):
        ssmg.plan(d, belief=[0, 1, 9])
    with pytest.raises(ValueError, match="exactly one"):
        ssmg.plan(d)
    with pytest.raises(ValueError, match="unknown solver"):
        ssmg.plan(d, prob=[0, 0.5, 0.5], solver="magic")
    with pytest.raises(TypeError, match="square matrix"):
        ssmg.plan("far", prob=[1])


def test_an_occupancy_grid_from_depth_frames():
    g = ssmg.OccupancyGrid(bounds=(-5, -5, 5, 5))
    depth = np.full((60, 80), 3.0, np.float32)
    depth[0, 0] = np.nan
    g.integrate(depth, ssmg.world_from_camera_on_base(0, 0, 0, 1.31))
    states = g.states
    assert states.dtype == np.int8 and states.shape[0] >= 200 and states.shape[1] >= 200
    assert (states == 1).sum() > 100 and (states == 2).sum() > 0
    assert g.resolution_m == 0.05
    # Free cells lie ahead (+x) of the camera at the origin, walls 3 m ahead.
    x_of = lambda cols: g.origin_xy[0] + (cols + 0.5) * g.resolution_m
    assert x_of(np.nonzero(states == 1)[1]).min() > -0.1
    assert abs(np.median(x_of(np.nonzero(states == 2)[1])) - 3.0) < 0.3
    with pytest.raises(ValueError, match="not finite"):
        g.integrate(depth, np.full((4, 4), np.nan))


def test_ros_map_errors_are_typed(tmp_path, floorplans):
    with pytest.raises(OSError):
        ssmg.load_ros_map(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: missing.pgm\nresolution: -1\n")
    with pytest.raises((ValueError, OSError)):
        ssmg.load_ros_map(bad)
    m = ssmg.load_ros_map(floorplans / "ros_maps" / "ten_by_ten.yaml")
    assert m.states.dtype == np.int8 and m.free.dtype == bool


def test_the_gridworld_from_python(floorplans):
    w = ssmg.sim.World.generate("office", 2)
    x0, y0, x1, y1 = w.bounds
    assert x1 > x0 and y1 > y0 and len(w.objects) > 5
    assert w.navigable.shape == (round((y1 - y0) / w.resolution_m), round((x1 - x0) / w.resolution_m))
    for plan in [next((floorplans / "r2v_vectors").glob("*.txt")),
                 next((floorplans / "houseexpo").glob("*.json")),
                 floorplans / "ros_maps" / "aws_small_house.yaml"]:
        assert len(ssmg.sim.World.load(plan, seed=1).objects) > 0, plan
    with pytest.raises(ValueError, match="unknown floorplan format"):
        ssmg.sim.World.load(floorplans / "README.md")
    with pytest.raises(OSError):
        ssmg.sim.World.load(floorplans / "nope.json")
    with pytest.raises(ValueError, match="unknown building kind"):
        ssmg.sim.World.generate("castle")
    cam = ssmg.sim.Camera(80, 60)
    assert cam.size == (80, 60) and abs(cam.hfov_deg - 79) < 1e-3
    spec = ssmg.sim.generate_episodes(episodes=1, seed=5)["episodes"][0]
    ep = ssmg.sim.Episode(spec, cam)
    base = ssmg.sim.Base(ep.world, cam, ep.start)
    f = base.observe()
    assert f.rgb.shape == (60, 80, 3) and f.depth.shape == (60, 80)
    before = base.pose
    base.act("turn_left")
    turned = math.remainder(base.pose[2] - before[2], math.tau)
    assert math.isclose(turned, math.radians(30), abs_tol=1e-9)
    with pytest.raises(ValueError, match="unknown action"):
        base.act("jump")
    assert ep.distance_to_goal(0, ep.goals[0].viewpoints[0]) < 0.1
    with pytest.raises(ValueError, match="the episode has"):
        ep.distance_to_goal(99, (0, 0))
    with pytest.raises(ValueError, match="episodes 0"):
        ssmg.sim.generate_episodes(episodes=0)
    bad = dict(spec, start={"x": 1e300, "y": 0.0, "yaw": 0.0})
    with pytest.raises(ValueError, match="not a pose in a building"):
        ssmg.sim.run_episode(bad)


def test_the_package_ships_its_stubs_and_marker():
    import pathlib

    here = pathlib.Path(ssmg.__file__).parent
    assert (here / "py.typed").is_file() and (here / "_ssmg.pyi").is_file()
    assert isinstance(ssmg.Navigator().stage, str)
