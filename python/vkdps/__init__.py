"""vkdps: DPSNet multi-view stereo on any Vulkan device, from Python.

    import vkdps
    context = vkdps.Context()                         # picks a device; vkdps.devices() lists them
    dpsnet = vkdps.DepthEstimator(context, vkdps.Weights.load("dpsnet.vkdpsw"))
    scene = vkdps.load_scene("samples/mvs_test_00000")
    views = scene.views[:2]
    result = dpsnet.run([vkdps.read_image(v.image_path) for v in views],
                        [v.K for v in views], [v.pose for v in views])
    result.depth, result.confidence                   # float32 (H, W) numpy arrays

Every failure raises vkdps.Error, whose .code is a vkdps.ErrorCode.
"""
from ._vkdps import (
    Context,
    DepthEstimator,
    DepthResult,
    DeviceInfo,
    Error,
    ErrorCode,
    Reconstruction,
    ReconstructionView,
    ReconstructReport,
    Scene,
    SceneView,
    Weights,
    colorize_depth,
    devices,
    evaluate,
    load_scene,
    read_image,
    read_reconstruction,
    reconstruct,
    resize,
    save_depth,
    write_point_cloud,
)

__all__ = [
    "Context",
    "DepthEstimator",
    "DepthResult",
    "DeviceInfo",
    "Error",
    "ErrorCode",
    "Reconstruction",
    "ReconstructionView",
    "ReconstructReport",
    "Scene",
    "SceneView",
    "Weights",
    "colorize_depth",
    "devices",
    "evaluate",
    "load_scene",
    "read_image",
    "read_reconstruction",
    "reconstruct",
    "resize",
    "save_depth",
    "write_point_cloud",
]
