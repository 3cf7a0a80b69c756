"""The Habitat agent in a Habitat-shaped environment over ssmg.sim gets the same
subtask successes as `ssmg eval`'s runner on the same episodes and seeds."""

import numpy as np
import pytest

import ssmg
from ssmg.habitat import DEFAULTS, SsmgAgent
from habitat_env import GridworldHabitatEnv, run_agent


@pytest.fixture(scope="module")
def episodes():
    return ssmg.sim.generate_episodes(episodes=4, seed=7, subtasks=(2, 3))["episodes"]


def outcomes(episodes, pose_dtype):
    expected, got = [], []
    for spec in episodes:
        expected += [r["success"] for r in ssmg.sim.run_episode(spec, seed=0, camera=(160, 120))]
        env = GridworldHabitatEnv(spec, seed=0, pose_dtype=pose_dtype)
        agent = SsmgAgent(env.category_names, env.agent_config(), **env.models)
        got += run_agent(env, agent)
    return expected, got


def test_the_agent_succeeds_where_the_runner_does(episodes):
    # Habitat's conventions throughout (normalised float32 depth, gps [-z, x] and compass
    # in the start frame), with gps and compass in float64: float32 rounds poses by about
    # 1e-6 m, and a perturbation that small changes a grid navigator's path
    # (docs/decisions.md). The depth range 0 to 16 m makes the normalisation exact.
    expected, got = outcomes(episodes, np.float64)
    assert got == expected
    assert sum(expected) > 0, "no subtask succeeded: the comparison says nothing"


def test_with_habitats_float32_poses_the_outcomes_mostly_agree(episodes):
    expected, got = outcomes(episodes, np.float32)
    agree = sum(a == b for a, b in zip(expected, got))
    assert len(got) == len(expected)
    assert agree >= 0.75 * len(expected), (expected, got)


def test_goat_style_goal_lists_run_every_subtask(episodes):
    spec = episodes[0]
    env = GridworldHabitatEnv(spec, seed=0, budget=60)
    agent = SsmgAgent(env.category_names, env.agent_config(), **env.models)
    agent.reset(goals=[g.goal for g in env.goals], start_in_world=env.episode.start)
    while not env.done:
        obs = env.observe()
        del obs["objectgoal"]
        env.step(agent.act(obs)["action"])
    assert len(env.successes) == len(env.goals)
    # Past the list, the agent stops.
    assert agent.act(env.observe())["action"] == 0


def test_an_agent_without_models_explores_as_a_baseline(episodes):
    env = GridworldHabitatEnv(episodes[0], seed=0, budget=40)
    agent = SsmgAgent(env.category_names, env.agent_config())
    actions = []
    agent.reset(start_in_world=env.episode.start)
    for _ in range(40):
        a = agent.act(env.observe())["action"]
        actions.append(a)
        env.step(a)
        if a == 0:
            break
    assert set(actions) <= {0, 1, 2, 3}
    assert 1 in actions, "never moved forward"
    assert not any(e["recovery"] == "ReasonerFailed" for e in agent.navigator.events()
                   if e["kind"] == "recovery")


def test_bad_observations_are_named():
    agent = SsmgAgent(["chair"])
    obs = {"rgb": np.zeros((4, 4, 3), np.uint8), "depth": np.zeros((4, 4, 1), np.float64),
           "gps": np.zeros(2, np.float32), "compass": np.zeros(1, np.float32),
           "objectgoal": np.array([0])}
    with pytest.raises(TypeError, match="depth must have dtype float32"):
        agent.act(obs)
    obs["depth"] = np.zeros((4, 4, 1), np.float32)
    obs["objectgoal"] = np.array([5])
    with pytest.raises(ValueError, match="objectgoal 5 is not a category id"):
        agent.act(obs)
    obs["objectgoal"] = np.array([0])
    obs["gps"] = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match="gps must have 2 values"):
        agent.act(obs)
    with pytest.raises(ValueError, match="max_depth_m"):
        SsmgAgent(["chair"], {"min_depth_m": 5.0, "max_depth_m": 1.0})
    assert DEFAULTS["camera_height_m"] == 1.31
