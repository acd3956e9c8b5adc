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

class ReconstructReport:
    """What a vkdps.reconstruct() run did, as its summary prints it."""

    done: int
    already_complete: int
    skipped: dict[str, str]  # name: reason
    view_seconds: dict[str, float]  # name: seconds, of each view done
    images_decoded: int
    fused_points: Optional[int]
    outliers_removed: Optional[int]
    seconds: float
    validation_messages: int

class ReconstructionView:
    name: str
    stem: str
    index: int
    min_depth: float
    complete: bool
    depth_path: str
    confidence_path: str
    normals_path: Optional[str]  # PatchMatch
    mask_path: str

class Reconstruction:
    """What `vkdps reconstruct` left in a folder; see vkdps.read_reconstruction."""

    folder: str
    scene: str
    method: str
    unit: str  # 'm', 'units' (a COLMAP model in its own units), '' when the scene folder is gone
    scale: Optional[float]
    size: Optional[tuple[int, int]]
    labels: int
    neighbours: int
    views: list[ReconstructionView]
    pairs_path: str
    fused_ply_path: str
    colmap_path: str
    report: Optional[ReconstructReport]  # vkdps.reconstruct()'s; None from read_reconstruction()
    def view(self, name: str) -> ReconstructionView: ...
    def depth(self, name: str) -> npt.NDArray[np.float32]: ...
    def confidence(self, name: str) -> npt.NDArray[np.float32]: ...
    def normals(self, name: str) -> npt.NDArray[np.float32]: ...  # PatchMatch: (3, H, W)
    def mask(self, name: str) -> npt.NDArray[np.uint8]: ...
    def points(self) -> dict[str, npt.NDArray[np.generic]]: ...  # xyz, normals (float32), rgb (uint8), each (N, 3)
    def __len__(self) -> int: ...

def read_reconstruction(out: Union[str, os.PathLike[str]]) -> Reconstruction: ...
def load_scene(
    path: Union[str, os.PathLike[str]], scale: Union[None, float, str, os.PathLike[str]] = None
) -> Scene: ...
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
    scale: Union[None, float, str, os.PathLike[str]] = None,
    views: Sequence[str] = (),
    quiet: bool = True,
) -> Reconstruction: ...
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
