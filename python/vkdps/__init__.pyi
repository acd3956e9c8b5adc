# Type stubs for the vkdps package (its compiled part is vkdps._vkdps).
import os
from enum import Enum
from typing import Callable, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike

class ErrorCode(Enum):
    InvalidArgument: int
    InvalidInput: int
    NoDevice: int
    OutOfMemory: int
    DeviceLost: int
    LimitExceeded: int
    Vulkan: int
    Validation: int
    Io: int

class Error(Exception):
    """Every vkdps failure; str(error) names the file, line or value at fault."""

    code: ErrorCode

class DeviceInfo:
    index: int
    name: str
    type: str  # 'discrete', 'integrated', 'virtual', 'cpu' or 'other'
    driver: str
    memory_bytes: int

def devices() -> list[DeviceInfo]: ...

class Context:
    def __init__(self, device: str = "", validation: bool = False, method: str = "dpsnet") -> None: ...
    @property
    def device(self) -> DeviceInfo: ...
    @property
    def validation_enabled(self) -> bool: ...
    @property
    def validation_message_count(self) -> int: ...

class Weights:
    @staticmethod
    def load(path: Union[str, os.PathLike[str]]) -> Weights: ...

class DepthResult:
    depth: npt.NDArray[np.float32]  # (H, W); 0 = invalid
    confidence: npt.NDArray[np.float32]  # (H, W) in [0, 1]
    initial_depth: Optional[npt.NDArray[np.float32]]
    normals: Optional[npt.NDArray[np.float32]]  # PatchMatch: (3, H, W)
    seconds: float
    pipeline_seconds: float
    peak_device_bytes: int
    features_reused: int
    stage_seconds: dict[str, float]

class DepthEstimator:
    def __init__(self, context: Context, weights: Optional[Weights] = None, method: str = "dpsnet") -> None: ...
    @property
    def method(self) -> str: ...
    def run(
        self,
        images: Sequence[ArrayLike],
        K: Union[ArrayLike, Sequence[ArrayLike]],
        poses: Sequence[ArrayLike],
        labels: int = 64,
        min_depth: float = 0.5,
        initial_depth: bool = False,
        progress: Optional[Callable[[str, float], object]] = None,
        feature_ids: Optional[Sequence[int]] = None,
        raw_depth: bool = False,
        size: Union[None, str, tuple[int, int]] = None,
    ) -> DepthResult: ...
    def check_fits(self, width: int, height: int, labels: int = 64, sources: int = 1) -> None: ...
    def warm_up(self, width: int, height: int, labels: int = 64, sources: int = 1) -> None: ...

class SceneView:
    name: str
    image_path: str
    width: int
    height: int
    @property
    def K(self) -> npt.NDArray[np.float64]: ...
    @property
    def pose(self) -> npt.NDArray[np.float64]: ...

class Scene:
    root: str
    format: str  # 'demon' or 'colmap'
    views: list[SceneView]
    metres_per_unit: float
    @property
    def metric(self) -> bool: ...
    def index(self, name: str) -> int: ...
    def __len__(self) -> int: ...

def load_scene(path: Union[str, os.PathLike[str]], scale: Optional[float] = None) -> Scene: ...
def read_image(path: Union[str, os.PathLike[str]]) -> npt.NDArray[np.uint8]: ...
def resize(
    image: ArrayLike, K: ArrayLike, size: Union[str, tuple[int, int]]
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]: ...
def reconstruct(
    scene: Union[str, os.PathLike[str]],
    out: Union[str, os.PathLike[str]],
    weights: Union[str, os.PathLike[str]] = "",
    method: str = "dpsnet",
    device: str = "",
    min_depth: Optional[float] = None,
    labels: int = 64,
    neighbours: int = 0,
    size: str = "",
    scale: Optional[float] = None,
    views: Sequence[str] = (),
    quiet: bool = True,
) -> None: ...
def evaluate(
    depth: ArrayLike, gt: ArrayLike, min_depth: float = 0.5, max_depth: float = 10.0, align: str = "none"
) -> dict[str, float]: ...
def save_depth(path: Union[str, os.PathLike[str]], depth: ArrayLike) -> None: ...
def colorize_depth(
    path: Union[str, os.PathLike[str]], depth: ArrayLike, confidence: Optional[ArrayLike] = None, unit: str = "m"
) -> tuple[float, float]: ...
def write_point_cloud(
    path: Union[str, os.PathLike[str]], depth: ArrayLike, K: ArrayLike, pose: ArrayLike, image: ArrayLike
) -> None: ...
