"""SSMG-Nav as a Habitat agent: ``reset()`` and ``act(observations) -> {"action": int}``,
the interface of ``habitat.core.agent.Agent``.

Observations are taken as Habitat gives them: ``rgb`` ``(H, W, 3) uint8``, ``depth``
``(H, W, 1) float32`` normalised to [0, 1] between the configured minimum and maximum
depth (Habitat's default; set ``normalize_depth=False`` for metres), ``gps`` ``[-z, x]``
in the episode's start frame (metres forward and to the right of the start), ``compass``
in radians (counter-clockwise from the start heading), and ``objectgoal`` (the category
id, named by ``category_names``). Actions are Habitat's numbers: stop 0, move_forward 1,
turn_left 2, turn_right 3.

Habitat itself is imported only if it is installed: the agent then subclasses
``habitat.Agent``; without it the agent is a plain class with the same methods.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from ._ssmg import Goal, Navigator, world_from_camera_on_base

try:  # pragma: no cover - only where Habitat is installed
    from habitat import Agent as _AgentBase  # type: ignore[import-not-found]
except Exception:  # noqa: BLE001 - any failure to import means no Habitat
    _AgentBase = object

#: Defaults: the method's ObjectNav settings (camera 1.31 m up, 79 degrees, depth valid
#: 0.5 to 5.0 m, agent radius 0.17 m).
DEFAULTS: dict[str, Any] = {
    "camera_height_m": 1.31,
    "hfov_deg": 79.0,
    "min_depth_m": 0.5,
    "max_depth_m": 5.0,
    "agent_radius_m": 0.17,
    "normalize_depth": True,
}

_AGENT_KEYS = {"camera_height_m", "min_depth_m", "max_depth_m", "agent_radius_m",
               "normalize_depth", "variant", "bounds"}


def _goal_of(goal: Any, names: Sequence[str]) -> Goal:
    """A goal from a ``Goal``, a category string, or a category id."""
    if isinstance(goal, Goal):
        return goal
    if isinstance(goal, str):
        return Goal.object(goal)
    if isinstance(goal, (int, np.integer)) or (isinstance(goal, np.ndarray) and goal.size == 1):
        i = int(np.asarray(goal).reshape(-1)[0])
        if not 0 <= i < len(names):
            raise ValueError(f"objectgoal {i} is not a category id (0 to {len(names) - 1})")
        return Goal.object(names[i])
    raise TypeError(f"a goal must be an ssmg.Goal, a category name or an id, got {type(goal).__name__}")


class SsmgAgent(_AgentBase):  # type: ignore[misc, valid-type]
    """A Habitat agent over :class:`ssmg.Navigator`.

    ``category_names[i]`` names Habitat's ``objectgoal`` id ``i``. ``config`` holds the
    camera and depth settings (:data:`DEFAULTS`), ``variant`` (default ``ssmg-lhp``),
    ``bounds`` of the memory grid, and any :class:`ssmg.Navigator` config key. ``models``
    are ``Navigator``'s model keyword arguments; a model left out is a null model, so
    ``SsmgAgent(names)`` alone is a frontier-exploring baseline.

    Each subtask ends when the agent answers stop (0); the next ``act`` starts the next
    one: the next entry of the ``goals`` given to :meth:`reset` (GOAT-style, a list of
    goals), or else the observation's ``objectgoal``. Memory is kept across the
    subtasks of an episode and cleared by :meth:`reset`.
    """

    def __init__(self, category_names: Sequence[str], config: Optional[Mapping[str, Any]] = None,
                 **models: Any) -> None:
        self.category_names = list(category_names)
        self.config = {**DEFAULTS, **dict(config or {})}
        nav_config = {k: v for k, v in self.config.items() if k not in _AGENT_KEYS}
        for k in ("min_depth_m", "max_depth_m", "camera_height_m"):
            v = self.config[k]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"config[{k!r}] must be a finite number >= 0, got {v!r}")
        if not self.config["max_depth_m"] > self.config["min_depth_m"]:
            raise ValueError("config['max_depth_m'] must be above config['min_depth_m']")
        self._bounds = self.config.get("bounds")
        self.navigator = Navigator(nav_config, variant=self.config.get("variant", "ssmg-lhp"),
                                   bounds=self._bounds, **models)
        self._fresh = True
        self.reset()

    def reset(self, goals: Optional[Sequence[Any]] = None,
              start_in_world: Optional[Sequence[float]] = None) -> None:
        """Starts an episode: memory cleared, no subtask in progress.

        ``goals`` (optional) is the episode's list of goals, GOAT-style. ``start_in_world``
        ``(x_m, y_m, yaw_rad)`` is the episode start in a map frame, if the caller knows
        it (a simulator, a robot localised in a prior map): the memory is then kept in
        that frame; else the start frame is the memory's frame.
        """
        if not self._fresh:
            self.navigator.clear_memory(self._bounds)
        self._fresh = False
        self._goals = None if goals is None else [_goal_of(g, self.category_names) for g in goals]
        self._next = 0
        self._active = False
        self._goal: Optional[Goal] = None
        self._start = tuple(float(v) for v in (start_in_world or (0.0, 0.0, 0.0)))
        if len(self._start) != 3 or not all(math.isfinite(v) for v in self._start):
            raise ValueError(f"start_in_world must be (x_m, y_m, yaw_rad), got {start_in_world!r}")

    def _pose(self, observations: Mapping[str, Any]) -> tuple[float, float, float]:
        gps = np.asarray(observations["gps"], dtype=np.float64).reshape(-1)
        compass = float(np.asarray(observations["compass"], dtype=np.float64).reshape(-1)[0])
        if gps.shape != (2,):
            raise ValueError(f"gps must have 2 values [-z, x], got shape {gps.shape}")
        forward, left = float(gps[0]), -float(gps[1])
        x0, y0, yaw0 = self._start
        c, s = math.cos(yaw0), math.sin(yaw0)
        return (x0 + c * forward - s * left, y0 + s * forward + c * left, yaw0 + compass)

    def _depth_m(self, depth: Any) -> np.ndarray:
        d = np.asarray(depth)
        if d.dtype != np.float32:
            raise TypeError(f"depth must have dtype float32, got {d.dtype}")
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[:, :, 0]
        if d.ndim != 2:
            raise ValueError(f"depth must have shape (H, W, 1) or (H, W), got {d.shape}")
        if not self.config["normalize_depth"]:
            return d
        lo = np.float32(self.config["min_depth_m"])
        hi = np.float32(self.config["max_depth_m"])
        metres = lo + d * (hi - lo)
        # Habitat clips: 1 is "at or beyond the far limit" (no return), 0 "too near to
        # measure" (no reading).
        metres = np.where(d >= 1.0, np.float32(np.inf), metres)
        return np.where(d <= 0.0, np.float32(np.nan), metres).astype(np.float32)

    def _next_goal(self, observations: Mapping[str, Any]) -> Optional[Goal]:
        if self._goals is not None:
            if self._next >= len(self._goals):
                return None
            self._next += 1
            return self._goals[self._next - 1]
        if "objectgoal" not in observations:
            raise ValueError("no goal: give reset(goals=...) or an 'objectgoal' observation")
        return _goal_of(observations["objectgoal"], self.category_names)

    def act(self, observations: Mapping[str, Any]) -> dict[str, int]:
        """The action for one observation: ``{"action": 0 | 1 | 2 | 3}``."""
        if self._active and self._goals is None and "objectgoal" in observations:
            # A new objectgoal while one is in progress is a new subtask.
            if _goal_of(observations["objectgoal"], self.category_names) != self._goal:
                self._active = False
        if not self._active:
            goal = self._next_goal(observations)
            if goal is None:
                return {"action": 0}
            self.navigator.next_goal(goal)
            self._goal, self._active = goal, True
        x, y, yaw = self._pose(observations)
        pose = world_from_camera_on_base(x, y, yaw, float(self.config["camera_height_m"]))
        command = self.navigator.step(observations["rgb"], self._depth_m(observations["depth"]),
                                      pose, (x, y, yaw))
        action = command.habitat_action
        if action is None:
            raise ValueError("the agent needs discrete control: remove config['control']")
        if action == 0:
            self._active = False
        return {"action": int(action)}


__all__ = ["DEFAULTS", "SsmgAgent"]
