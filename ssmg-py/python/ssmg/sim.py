"""The gridworld: worlds from generated and real floorplans, the simulated RGB-D camera
and base, simulated models, episodes, and the runner that ``ssmg eval`` uses.

Use it to test Python code (a detector, an agent) without Habitat.
"""

from ._ssmg import sim as _sim

World = _sim.World
Camera = _sim.Camera
Base = _sim.Base
Frame = _sim.Frame
Episode = _sim.Episode
TaskGoal = _sim.TaskGoal
episode_seed = _sim.episode_seed
generate_episodes = _sim.generate_episodes
load_episodes = _sim.load_episodes
run_episode = _sim.run_episode

__all__ = [
    "Base",
    "Camera",
    "Episode",
    "Frame",
    "TaskGoal",
    "World",
    "episode_seed",
    "generate_episodes",
    "load_episodes",
    "run_episode",
]
