#!/usr/bin/python3
"""The photos-to-depth path a user takes, measured end to end.

    bench/photos_to_depth.py IMAGES GROUND_TRUTH WORK [--vkdps build/vkdps]
                             [--method classic | --weights W]

IMAGES: the photos (e.g. ../shared/data/hololens_seq_100/images); their poses
are ignored. GROUND_TRUTH: a folder of NAME.png uint16 millimetre depth maps
at the photos' size. WORK: a new folder for everything made.

1. scripts/colmap_sfm.sh: COLMAP's CPU structure from motion -> a text model
   in arbitrary units (timed; views registered).
2. vkdps reconstruct on it with no depth option (the sweep comes from the
   sparse points), at the photos' size (timed).
3. Per view, `vkdps eval --align median` against the ground truth (the model's
   scale is unknown): the mean a1 and abs_rel.
4. The share of COLMAP's sparse points whose vkdps depth (at their pixel in a
   view that sees them) is within 5% of their depth in that view.
5. `vkdps eval-scene --align global`: depth maps, filter and fused cloud
   against the ground truth, after one scale for the whole model.
6. `colmap stereo_fusion` with its default options on vkdps's COLMAP
   workspace, its point count against `vkdps fuse`'s.

Prints one JSON object with every figure and the commands' wall times.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(command, **kwargs):
    start = time.monotonic()
    result = subprocess.run(command, capture_output=True, text=True, **kwargs)
    if result.returncode != 0:
        sys.exit(f"failed ({result.returncode}): {' '.join(command)}\n{result.stdout[-3000:]}{result.stderr[-3000:]}")
    return result, time.monotonic() - start


def quaternion_matrix(w, x, y, z):
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def read_model(sparse):
    cameras = {}
    for line in open(os.path.join(sparse, "cameras.txt")):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        params = list(map(float, f[4:]))
        if f[1] == "PINHOLE":
            fx, fy, cx, cy = params
        else:  # SIMPLE_PINHOLE
            fx = fy = params[0]
            cx, cy = params[1:3]
        cameras[int(f[0])] = (np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), int(f[2]), int(f[3]))
    images = {}
    data = [line for line in open(os.path.join(sparse, "images.txt")) if not line.startswith("#")]
    for line in data[0::2]:
        f = line.split()
        if len(f) < 10:
            continue
        R = quaternion_matrix(*map(float, f[1:5]))
        images[int(f[0])] = (f[9], R, np.array(list(map(float, f[5:8]))), cameras[int(f[8])])
    points = []
    for line in open(os.path.join(sparse, "points3D.txt")):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        points.append((np.array(list(map(float, f[1:4]))), [int(i) for i in f[8::2]]))
    return images, points


def ply_vertices(path):
    with open(path, "rb") as f:
        header = f.read(4096).decode("latin-1")
    return int(re.search(r"element vertex (\d+)", header).group(1))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("images")
    parser.add_argument("ground_truth")
    parser.add_argument("work")
    parser.add_argument("--vkdps", default=os.path.join(ROOT, "build", "vkdps"))
    parser.add_argument("--method", default="classic")
    parser.add_argument("--weights")
    a = parser.parse_args()
    report = {}

    _, report["sfm_seconds"] = run(["bash", os.path.join(ROOT, "scripts", "colmap_sfm.sh"), a.images, a.work])
    scene = os.path.join(a.work, "scene")
    images, points = read_model(os.path.join(scene, "sparse"))
    report["views_registered"] = len(images)
    report["photos"] = len([n for n in os.listdir(a.images) if n.lower().endswith((".png", ".jpg", ".jpeg"))])
    report["sparse_points"] = len(points)

    out = os.path.join(a.work, "vkdps")
    method = ["--weights", a.weights] if a.weights else ["--method", a.method]
    # Depth at the ground truth's size (the undistorted photos may differ by a few pixels).
    any_truth = next(n for n in sorted(os.listdir(a.ground_truth)) if n.endswith(".png"))
    with open(os.path.join(a.ground_truth, any_truth), "rb") as f:
        header = f.read(24)  # PNG signature, IHDR length and type, then width and height
    size = f"{int.from_bytes(header[16:20], 'big')}x{int.from_bytes(header[20:24], 'big')}"
    result, report["reconstruct_seconds"] = run(
        [a.vkdps, "reconstruct", scene, "-o", out, *method, "--size", size, "-q"])
    report["reconstruct_summary"] = result.stderr.strip().splitlines()[-4:]

    a1, abs_rel = [], []
    for name, _, _, _ in images.values():
        stem = os.path.splitext(name)[0]
        truth = os.path.join(a.ground_truth, stem + ".png")
        predicted = os.path.join(out, "depth", stem + ".npy")
        if not (os.path.exists(truth) and os.path.exists(predicted)):
            continue
        metrics = json.loads(run([a.vkdps, "eval", predicted, truth, "--align", "median", "--json"])[0].stdout)
        a1.append(metrics["a1"])
        abs_rel.append(metrics["abs_rel"])
    report["views_evaluated"] = len(a1)
    report["mean_a1_median_aligned"] = float(np.mean(a1)) if a1 else None
    report["mean_abs_rel_median_aligned"] = float(np.mean(abs_rel)) if abs_rel else None

    within, checked = 0, 0
    for image_id, (name, R, t, (K, camera_width, camera_height)) in images.items():
        predicted = os.path.join(out, "depth", os.path.splitext(name)[0] + ".npy")
        if not os.path.exists(predicted):
            continue
        depth = np.load(predicted)
        # The depth map's size may differ from the camera's: scale as vkdps does (pixel centres aligned).
        sx, sy = depth.shape[1] / camera_width, depth.shape[0] / camera_height
        for xyz, track in points:
            if image_id not in track:
                continue
            camera = R @ xyz + t
            if camera[2] <= 0:
                continue
            u, v, _ = K @ camera / camera[2]
            x, y = int(round((u + 0.5) * sx - 0.5)), int(round((v + 0.5) * sy - 0.5))
            if not (0 <= x < depth.shape[1] and 0 <= y < depth.shape[0]) or depth[y, x] <= 0:
                continue
            checked += 1
            within += abs(depth[y, x] / camera[2] - 1) < 0.05
    report["sparse_observations_checked"] = checked
    report["sparse_within_5_percent"] = within / checked if checked else None

    # The whole reconstruction against the ground truth in the model's frame,
    # scaled by the median of the views' median(gt / depth).
    os.symlink(os.path.abspath(a.ground_truth), os.path.join(scene, "depth"))
    scene_eval = json.loads(run([a.vkdps, "eval-scene", out, scene, "--align", "global", "--json"])[0].stdout)
    for field in ("scale", "mean_a1", "kept_a1", "kept_share", "accuracy", "completeness", "f_score"):
        report["eval_scene_global_" + field] = scene_eval[field]

    report["vkdps_fused_points"] = ply_vertices(os.path.join(out, "fused.ply"))
    colmap_ply = os.path.join(a.work, "colmap_fused.ply")
    _, report["stereo_fusion_seconds"] = run(
        ["colmap", "stereo_fusion", "--workspace_path", os.path.join(out, "colmap"), "--workspace_format", "COLMAP",
         "--input_type", "geometric", "--output_path", colmap_ply], env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    report["colmap_default_fused_points"] = ply_vertices(colmap_ply)
    report["colmap_to_vkdps_points"] = report["colmap_default_fused_points"] / max(1, report["vkdps_fused_points"])
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
