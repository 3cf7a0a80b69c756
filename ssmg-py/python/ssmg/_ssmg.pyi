"""Type stubs of the native module (see the Rust crate ssmg-py for the documentation)."""

from os import PathLike
from typing import Any, Iterator, Literal, Optional, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

Bounds = Tuple[float, float, float, float]
Intrinsics = Tuple[float, float, float, float]
Pose2 = Tuple[float, float, float]
Path = Union[str, PathLike[str]]

class Observation:
    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...
    @property
    def depth(self) -> npt.NDArray[np.float32]: ...
    @property
    def world_from_camera(self) -> npt.NDArray[np.float64]: ...
    @property
    def intrinsics(self) -> Intrinsics: ...

class NativeModel:
    @property
    def role(self) -> Literal["detector", "scorer", "captioner", "reasoner"]: ...

class Goal:
    @staticmethod
    def object(category: str) -> Goal: ...
    @staticmethod
    def description(category: str, text: str) -> Goal: ...
    @staticmethod
    def image(category: str, rgb: npt.NDArray[np.uint8], caption: Optional[str] = None) -> Goal: ...
    @property
    def kind(self) -> Literal["object", "description", "image"]: ...
    @property
    def category(self) -> str: ...
    @property
    def text(self) -> Optional[str]: ...

class Command:
    @property
    def action(self) -> Optional[Literal["stop", "forward", "turn_left", "turn_right"]]: ...
    @property
    def habitat_action(self) -> Optional[int]: ...
    @property
    def v_mps(self) -> Optional[float]: ...
    @property
    def w_radps(self) -> Optional[float]: ...
    @property
    def is_stop(self) -> bool: ...
    @property
    def end(self) -> Optional[Literal["stopped", "budget"]]: ...
    @property
    def result(self) -> Optional[dict]: ...

class Memory:
    def save(self, path: Path) -> None: ...
    @property
    def node_count(self) -> int: ...
    @property
    def objects(self) -> list[dict[str, Any]]: ...
    @property
    def cell_counts(self) -> Tuple[int, int, int]: ...

class Navigator:
    def __init__(
        self,
        config: Optional[dict[str, Any]] = None,
        *,
        variant: str = "ssmg-lhp",
        detector: Any = None,
        captioner: Any = None,
        scorer: Any = None,
        reasoner: Optional[NativeModel] = None,
        chat_model: Any = None,
        bounds: Optional[Bounds] = None,
    ) -> None: ...
    @staticmethod
    def load(
        path: Path,
        config: Optional[dict[str, Any]] = None,
        *,
        variant: str = "ssmg-lhp",
        detector: Any = None,
        captioner: Any = None,
        scorer: Any = None,
        reasoner: Optional[NativeModel] = None,
        chat_model: Any = None,
    ) -> Navigator: ...
    def clear_memory(self, bounds: Optional[Bounds] = None) -> None: ...
    def next_goal(self, goal: Union[Goal, str]) -> None: ...
    def step(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.float32],
        world_from_camera: npt.ArrayLike,
        base_pose: Pose2,
        intrinsics: Optional[Intrinsics] = None,
    ) -> Command: ...
    def events(self) -> list[dict[str, Any]]: ...
    @property
    def stage(self) -> str: ...
    @property
    def steps(self) -> int: ...
    @property
    def reasoner_calls(self) -> int: ...
    @property
    def memory(self) -> Memory: ...

class SkeletonNode:
    id: int
    kind: Literal["endpoint", "junction", "cycle", "isolated"]
    row: int
    col: int

class SkeletonEdge:
    a: int
    b: int
    length_m: float
    polyline: npt.NDArray[np.float64]

class SkeletonNodes(Sequence[SkeletonNode]):
    def __len__(self) -> int: ...
    @overload
    def __getitem__(self, key: int) -> SkeletonNode: ...
    @overload
    def __getitem__(self, key: slice) -> list[SkeletonNode]: ...
    def __iter__(self) -> Iterator[SkeletonNode]: ...

class SkeletonEdges(Sequence[SkeletonEdge]):
    def __len__(self) -> int: ...
    @overload
    def __getitem__(self, key: int) -> SkeletonEdge: ...
    @overload
    def __getitem__(self, key: slice) -> list[SkeletonEdge]: ...
    def __iter__(self) -> Iterator[SkeletonEdge]: ...

class Skeleton:
    nodes: SkeletonNodes
    edges: SkeletonEdges
    mask: npt.NDArray[np.bool_]

def skeleton(
    free: npt.NDArray[np.bool_], resolution_m: float = 0.05, *, min_spur_length_m: float = 0.5, erode_px: int = 0
) -> Skeleton: ...
def plan(
    dist: npt.ArrayLike,
    *,
    prob: Optional[npt.ArrayLike] = None,
    belief: Optional[npt.ArrayLike] = None,
    tau: Optional[float] = None,
    start: int = 0,
    solver: str = "auto",
) -> dict[str, Any]: ...

class OccupancyGrid:
    def __init__(self, bounds: Optional[Bounds] = None, resolution_m: float = 0.05, hfov_deg: float = 79.0) -> None: ...
    def integrate(
        self, depth: npt.NDArray[np.float32], world_from_camera: npt.ArrayLike, intrinsics: Optional[Intrinsics] = None
    ) -> None: ...
    @property
    def states(self) -> npt.NDArray[np.int8]: ...
    @property
    def navigable(self) -> npt.NDArray[np.bool_]: ...
    @property
    def origin_xy(self) -> Tuple[float, float]: ...
    @property
    def resolution_m(self) -> float: ...

class RosMap:
    @property
    def states(self) -> npt.NDArray[np.int8]: ...
    @property
    def free(self) -> npt.NDArray[np.bool_]: ...
    @property
    def resolution_m(self) -> float: ...
    @property
    def origin_xy(self) -> Tuple[float, float]: ...

def load_ros_map(path: Path) -> RosMap: ...
def vlm_reasoner(
    base_url: str, model: str, *, api_key_env: Optional[str] = None, timeout_s: float = 60.0, batch_size: int = 1
) -> NativeModel: ...
def vlm_detector(
    base_url: str,
    model: str,
    *,
    api_key_env: Optional[str] = None,
    timeout_s: float = 60.0,
    box_format: str = "pixels_xyxy",
    categories: Sequence[str] = (),
    min_move_m: float = 0.5,
    min_turn_rad: float = 0.5,
    every_n_frames: int = 15,
) -> NativeModel: ...
def vlm_scorer(
    base_url: str,
    model: str,
    *,
    api_key_env: Optional[str] = None,
    timeout_s: float = 60.0,
    min_move_m: float = 0.5,
    min_turn_rad: float = 0.5,
    every_n_frames: int = 15,
) -> NativeModel: ...
def vlm_captioner(
    base_url: str,
    model: str,
    *,
    api_key_env: Optional[str] = None,
    timeout_s: float = 60.0,
    min_move_m: float = 0.5,
    min_turn_rad: float = 0.5,
    every_n_frames: int = 15,
) -> NativeModel: ...
def world_from_camera_on_base(
    x_m: float, y_m: float, yaw_rad: float, height_m: float, pitch_rad: float = 0.0
) -> npt.NDArray[np.float64]: ...

class _Sim:
    World: Any
    Camera: Any
    Base: Any
    Frame: Any
    Episode: Any
    TaskGoal: Any
    def episode_seed(self, seed: int, id: int) -> int: ...
    def generate_episodes(
        self,
        floorplans: Sequence[str] = ...,
        episodes: int = 3,
        seed: int = 0,
        subtasks: Tuple[int, int] = (2, 4),
        kinds: Sequence[str] = ...,
        budget: int = 500,
    ) -> dict[str, Any]: ...
    def load_episodes(self, path: Path) -> dict[str, Any]: ...
    def run_episode(self, spec: dict[str, Any], **kwargs: Any) -> list[dict[str, Any]]: ...

sim: _Sim
