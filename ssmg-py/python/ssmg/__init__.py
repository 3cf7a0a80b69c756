"""SSMG-Nav from Python: the navigator, its stages, the gridworld and a Habitat agent.

The work is done in Rust (the ``ssmg`` crates); this package is a thin layer over the
native module ``ssmg._ssmg``. See ``docs/guide/python.md`` in the repository.

- :class:`Navigator` runs the whole method on numpy RGB-D frames. Models are plain
  Python objects that follow :mod:`ssmg.protocols` (or native ones, or none).
- :func:`skeleton`, :func:`plan`, :class:`OccupancyGrid`, :func:`load_ros_map` are
  single stages.
- :mod:`ssmg.sim` is the gridworld; :mod:`ssmg.habitat` the Habitat agent.
"""

import collections.abc as _abc

from ._ssmg import (
    Command,
    Goal,
    Memory,
    NativeModel,
    Navigator,
    Observation,
    OccupancyGrid,
    RosMap,
    Skeleton,
    SkeletonEdge,
    SkeletonEdges,
    SkeletonNode,
    SkeletonNodes,
    load_ros_map,
    plan,
    skeleton,
    vlm_captioner,
    vlm_detector,
    vlm_reasoner,
    vlm_scorer,
    world_from_camera_on_base,
)
from .protocols import Captioner, ChatModel, Detection, Detector, Scorer
try:
    from . import sim
except ImportError:  # built without the gridworld (the crate's `sim` feature off)
    sim = None  # type: ignore[assignment]

# The native sequences have __len__, __getitem__ (int or slice) and __iter__; registered,
# isinstance(sk.nodes, collections.abc.Sequence) holds.
_abc.Sequence.register(SkeletonNodes)
_abc.Sequence.register(SkeletonEdges)

__all__ = [
    "Captioner",
    "ChatModel",
    "Command",
    "Detection",
    "Detector",
    "Goal",
    "Memory",
    "NativeModel",
    "Navigator",
    "Observation",
    "OccupancyGrid",
    "RosMap",
    "Scorer",
    "Skeleton",
    "SkeletonEdge",
    "SkeletonEdges",
    "SkeletonNode",
    "SkeletonNodes",
    "load_ros_map",
    "plan",
    "sim",
    "skeleton",
    "vlm_captioner",
    "vlm_detector",
    "vlm_reasoner",
    "vlm_scorer",
    "world_from_camera_on_base",
]
