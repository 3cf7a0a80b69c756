"""A Habitat-shaped environment over ssmg.sim, for testing the Habitat agent without
Habitat: observations converted exactly as Habitat gives them (depth normalised to
[0, 1] between min and max depth, gps [-z, x] and compass in the start frame, float32),
Habitat's action numbers, and GOAT-style subtasks that end when the agent stops.

It rebuilds the base and models of an `ssmg eval` episode (same seeds), so that the
agent's results can be compared with the runner's.
"""

from __future__ import annotations

import math

import numpy as np

import ssmg

ACTIONS = {1: "forward", 2: "turn_left", 3: "turn_right"}


class GridworldHabitatEnv:
    def __init__(self, spec: dict, *, seed: int = 0, camera=(160, 120), budget: int = 500,
                 radius_m: float = 0.5, min_depth_m: float = 0.0, max_depth_m: float = 16.0,
                 pose_dtype=np.float32):
        self.camera = ssmg.sim.Camera(*camera)
        self.episode = ssmg.sim.Episode(spec, self.camera)
        run_seed = ssmg.sim.episode_seed(seed, spec["id"])
        self.base = ssmg.sim.Base(self.episode.world, self.camera, self.episode.start, seed=run_seed)
        self.models = self.base.models(seed=run_seed)
        self.goals = self.episode.goals
        self.category_names = sorted({g.goal.category for g in self.goals})
        self.budget, self.radius_m = budget, radius_m
        self.min_depth_m, self.max_depth_m = min_depth_m, max_depth_m
        self.pose_dtype = pose_dtype
        self.index, self.steps, self.successes = 0, 0, []

    @property
    def done(self) -> bool:
        return self.index >= len(self.goals)

    def agent_config(self) -> dict:
        x0, y0, x1, y1 = self.episode.world.bounds
        return {"camera_height_m": self.camera.height_m, "hfov_deg": self.camera.hfov_deg,
                "min_depth_m": self.min_depth_m, "max_depth_m": self.max_depth_m,
                "bounds": (x0 - 2.0, y0 - 2.0, x1 + 2.0, y1 + 2.0), "step_budget": self.budget}

    def observe(self) -> dict:
        frame = self.base.observe()
        depth = np.asarray(frame.depth, dtype=np.float32)
        lo, hi = np.float32(self.min_depth_m), np.float32(self.max_depth_m)
        clipped = np.clip(np.where(np.isfinite(depth), depth, hi), lo, hi)
        norm = ((clipped - lo) / (hi - lo)).astype(np.float32)[:, :, None]
        x, y, yaw = frame.base_pose
        x0, y0, yaw0 = self.episode.start
        dx, dy = x - x0, y - y0
        c, s = math.cos(yaw0), math.sin(yaw0)
        forward, left = c * dx + s * dy, -s * dx + c * dy
        compass = math.atan2(math.sin(yaw - yaw0), math.cos(yaw - yaw0))
        goal = self.goals[min(self.index, len(self.goals) - 1)].goal
        return {
            "rgb": np.asarray(frame.rgb, dtype=np.uint8),
            "depth": norm,
            "gps": np.array([forward, -left], dtype=self.pose_dtype),
            "compass": np.array([compass], dtype=self.pose_dtype),
            "objectgoal": np.array([self.category_names.index(goal.category)], dtype=np.int64),
        }

    def step(self, action: int) -> None:
        self.steps += 1
        if action == 0:
            d = self.episode.distance_to_goal(self.index, self.base.pose[:2])
            # The budget's own final stop is a failure, as in `ssmg eval`.
            self.successes.append(self.steps < self.budget and d <= self.radius_m + 1e-4)
            self.index += 1
            self.steps = 0
        else:
            self.base.act(ACTIONS[action])


def run_agent(env: GridworldHabitatEnv, agent) -> list[bool]:
    agent.reset(start_in_world=env.episode.start)
    while not env.done:
        env.step(agent.act(env.observe())["action"])
    return env.successes
