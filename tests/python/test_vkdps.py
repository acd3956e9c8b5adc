"""The Python module against the command line, and its contract: errors, threads, the GIL, leaks.

Run by ctest (tests/CMakeLists.txt) with PYTHONPATH at the built package, VKDPS_CLI at the built
`vkdps`, VKDPS_SOURCE_DIR at the checkout and the Khronos validation layer on (VKDPS_VALIDATION=1).
"""
import json
import os
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import vkdps

SOURCE = os.environ["VKDPS_SOURCE_DIR"]
CLI = os.environ["VKDPS_CLI"]
SAMPLE = os.path.join(SOURCE, "samples", "mvs_test_00000")


@pytest.fixture(scope="module")
def context():
    return vkdps.Context()


@pytest.fixture(scope="module")
def weights_path(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("weights") / "random.vkdpsw")
    subprocess.run([CLI, "make-weights", "--random", path], check=True, capture_output=True)
    return path


def sample_inputs():
    scene = vkdps.load_scene(SAMPLE)
    images = [vkdps.read_image(v.image_path) for v in scene.views]
    return images, [v.K for v in scene.views], [v.pose for v in scene.views]


def small_inputs():
    """128 x 160 pixels of the sample: the same cameras, whose principal point moves with the crop."""
    images, K, poses = sample_inputs()
    y0, x0 = 100, 200
    crops = [np.ascontiguousarray(image[y0 : y0 + 128, x0 : x0 + 160]) for image in images]
    ks = []
    for k in K:
        k = k.copy()
        k[0, 2] -= x0
        k[1, 2] -= y0
        ks.append(k)
    return crops, ks, poses


def cli_run(out, *args):
    subprocess.run([CLI, "run", SAMPLE, "-o", str(out), "--quiet", *args], check=True, capture_output=True)
    return np.load(os.path.join(out, "depth.npy")), np.load(os.path.join(out, "confidence.npy"))


def test_devices_lists_the_test_device():
    devices = vkdps.devices()
    assert devices, "no Vulkan device"
    assert all(d.name and d.type in ("discrete", "integrated", "virtual", "cpu", "other") for d in devices)


def test_context_runs_under_validation(context):
    assert context.validation_enabled, "the suite sets VKDPS_VALIDATION=1"
    assert context.device.name


def test_classic_depth_equals_the_clis_bit_for_bit(context, tmp_path):
    cli_depth, cli_confidence = cli_run(tmp_path, "--method", "classic")
    estimator = vkdps.DepthEstimator(context, method="classic")
    assert estimator.method == "classic"
    result = estimator.run(*sample_inputs())
    assert result.depth.dtype == np.float32 and result.depth.shape == (480, 640)
    assert np.count_nonzero(result.depth) > 0.5 * result.depth.size
    assert np.array_equal(result.depth, cli_depth)
    assert np.array_equal(result.confidence, cli_confidence)
    assert context.validation_message_count == 0


def test_patchmatch_returns_unit_normals_deterministically(context, weights_path):
    inputs = small_inputs()
    estimator = vkdps.DepthEstimator(context, method="patchmatch")
    assert estimator.method == "patchmatch"
    result = estimator.run(*inputs)
    assert result.normals.dtype == np.float32 and result.normals.shape == (3, 128, 160)
    valid = result.depth > 0
    assert np.count_nonzero(valid) > 0.5 * valid.size
    assert np.allclose(np.linalg.norm(result.normals[:, valid], axis=0), 1, atol=1e-4)
    assert not result.normals[:, ~valid].any()
    again = estimator.run(*inputs)
    assert np.array_equal(result.depth, again.depth) and np.array_equal(result.normals, again.normals)
    assert vkdps.DepthEstimator(context, method="classic").run(*inputs).normals is None
    with pytest.raises(vkdps.Error, match="takes no weights"):
        vkdps.DepthEstimator(context, vkdps.Weights.load(weights_path), method="patchmatch")


def test_dpsnet_depth_equals_the_clis_bit_for_bit(context, weights_path, tmp_path):
    cli_depth, cli_confidence = cli_run(tmp_path, "--weights", weights_path, "--labels", "8")
    estimator = vkdps.DepthEstimator(context, vkdps.Weights.load(weights_path))
    assert estimator.method == "dpsnet"
    result = estimator.run(*sample_inputs(), labels=8, initial_depth=True)
    assert np.count_nonzero(result.depth) > 0.5 * result.depth.size
    assert np.array_equal(result.depth, cli_depth)
    assert np.array_equal(result.confidence, cli_confidence)
    assert result.initial_depth.shape == result.depth.shape
    assert result.peak_device_bytes > 0


def test_progress_reports_each_stage_as_the_device_completes_it(context, weights_path):
    estimator = vkdps.DepthEstimator(context, vkdps.Weights.load(weights_path))
    inputs = small_inputs()
    estimator.run(*inputs, labels=8)  # pipelines compiled
    calls = []
    start = time.monotonic()
    result = estimator.run(
        *inputs, labels=8, progress=lambda stage, fraction: calls.append((stage, fraction, time.monotonic()))
    )
    end = time.monotonic()
    stages = [stage for stage, _, _ in calls]
    fractions = [fraction for _, fraction, _ in calls]
    assert stages == ["features", "cost volume", "3d network", "aggregation", "regression"]
    assert all(0 < a <= b for a, b in zip(fractions, fractions[1:])) and fractions[-1] == 1.0
    assert set(result.stage_seconds) == set(stages)
    # While the forward runs, not all at its end: the features stage (about a third of this
    # forward's device time) is reported well before the run returns.
    features_at = calls[0][2]
    assert features_at < end - 0.3 * sum(result.stage_seconds.values()), (features_at - start, end - start)


def test_classic_progress_reports_its_stages_as_they_end(context):
    """The classic method's forward is submitted in segments, one a stage: the matching cost of
    each source, the guided filter, the regression; each is reported once its fence signals,
    with the same depth as without a callback."""
    images, K, poses = sample_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    calls = []
    images, poses = [images[0]] + [images[1]] * 3, [poses[0]] + [poses[1]] * 3
    result = estimator.run(images, K[0], poses, progress=lambda stage, f: calls.append((stage, f)))
    assert [stage for stage, _ in calls] == ["prepare", "matching", "matching", "matching", "filtering", "regression"]
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and fractions[0] == pytest.approx(0.01) and fractions[-1] == 1.0
    assert np.array_equal(result.depth, estimator.run(images, K[0], poses).depth)


def test_an_exception_in_the_progress_callback_reaches_the_caller(context):
    estimator = vkdps.DepthEstimator(context, method="classic")

    def fail(stage, fraction):
        raise KeyError("from the callback")

    with pytest.raises(KeyError, match="from the callback"):
        estimator.run(*small_inputs(), progress=fail)


def test_errors_carry_the_code_and_the_message(context, tmp_path):
    with pytest.raises(vkdps.Error) as error:
        vkdps.load_scene(str(tmp_path / "missing"))
    assert error.value.code == vkdps.ErrorCode.InvalidInput
    assert "missing" in str(error.value)

    garbage = tmp_path / "garbage.vkdpsw"
    garbage.write_bytes(b"not weights at all")
    with pytest.raises(vkdps.Error) as error:
        vkdps.Weights.load(str(garbage))
    assert error.value.code == vkdps.ErrorCode.InvalidInput
    assert "garbage.vkdpsw" in str(error.value)

    images, K, poses = small_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    with pytest.raises(vkdps.Error) as error:
        estimator.run(images, K, poses[:1])
    assert error.value.code == vkdps.ErrorCode.InvalidArgument and "poses" in str(error.value)
    with pytest.raises(vkdps.Error) as error:
        estimator.run([images[0], images[1][:50]], K, poses)
    assert error.value.code == vkdps.ErrorCode.InvalidArgument
    with pytest.raises(vkdps.Error) as error:
        estimator.run([images[0].astype(np.int32), images[1]], K, poses)
    assert "dtype" in str(error.value)
    with pytest.raises(vkdps.Error) as error:
        estimator.run(images, K, poses, min_depth=float("nan"))
    assert error.value.code == vkdps.ErrorCode.InvalidArgument
    with pytest.raises(vkdps.Error) as error:
        vkdps.DepthEstimator(context)
    assert "weights" in str(error.value)
    with pytest.raises(vkdps.Error) as error:
        vkdps.Context(method="sgm")
    assert error.value.code == vkdps.ErrorCode.InvalidArgument and "sgm" in str(error.value)


def expect_error(code, fragment, call, *args, **kwargs):
    with pytest.raises(vkdps.Error) as error:
        call(*args, **kwargs)
    assert error.value.code == code, error.value
    assert fragment in str(error.value), error.value


def test_every_failure_is_a_vkdps_error_with_its_code(context, tmp_path):
    images, K, poses = small_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    bad = vkdps.ErrorCode.InvalidArgument
    expect_error(bad, "feature_ids[0]: -1 is not an integer", estimator.run, images, K, poses, feature_ids=[-1, 2])
    expect_error(bad, "feature_ids[1]: 1.5", estimator.run, images, K, poses, feature_ids=[1, 1.5])
    expect_error(bad, "feature_ids: expected a list", estimator.run, images, K, poses, feature_ids="ab")
    expect_error(bad, "K: expected a list", estimator.run, images, 5, poses)
    expect_error(bad, "poses: expected a list", estimator.run, images, K, 5)
    expect_error(bad, "images: expected a list", estimator.run, 5, K, poses)
    expect_error(bad, "labels: 1099511627776 is not an integer", estimator.run, images, K, poses, labels=2**40)
    expect_error(bad, "labels: expected an integer, got 8.5", estimator.run, images, K, poses, labels=8.5)
    expect_error(bad, "min_depth: expected a number", estimator.run, images, K, poses, min_depth="1")
    expect_error(bad, "progress: not callable", estimator.run, images, K, poses, progress=5)
    expect_error(bad, "width: 1099511627776", estimator.check_fits, 2**40, 3)
    expect_error(bad, "images[0]: not an array of numbers", estimator.run, [[[1, 2], [3]], images[1]], K, poses)
    nan = images[0].astype(np.float32)
    nan[5, 7, 1] = np.nan
    expect_error(bad, "images[0]: pixel (7, 5) is not finite", estimator.run, [nan, images[1]], K, poses)
    expect_error(bad, "K: expected shape (3, 3), got (1000000, 1000000)", estimator.run, images,
                 np.broadcast_to(0.0, (10**6, 10**6)), poses)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    scene = os.path.join(SOURCE, "samples", "hololens_seq_5")
    expect_error(bad, "a_file: exists and is a regular file", vkdps.reconstruct, scene, str(a_file), method="classic")
    expect_error(bad, "size 4294967936x480: expected WIDTHxHEIGHT", vkdps.reconstruct, scene, str(tmp_path / "o"),
                 method="classic", size="4294967936x480")
    expect_error(bad, "labels: 4294967298 is not", vkdps.reconstruct, scene, str(tmp_path / "o"), method="classic",
                 labels=2**32 + 2)
    assert not (tmp_path / "o").exists()


def test_paths_are_str_or_pathlike_never_empty_nor_cut_at_a_nul(tmp_path):
    import pathlib

    image = pathlib.Path(SAMPLE) / "0000.jpg"
    assert vkdps.read_image(image).shape == (480, 640, 3)  # os.PathLike, as str
    assert len(vkdps.load_scene(pathlib.Path(SAMPLE))) == 2
    bad = vkdps.ErrorCode.InvalidArgument
    # "0000.jpg\0x" would open 0000.jpg: the C file system ends a path at its first NUL.
    expect_error(bad, "contains a NUL character", vkdps.read_image, str(image) + "\0.png")
    expect_error(bad, "contains a NUL character", vkdps.load_scene, SAMPLE + "\0/elsewhere")
    expect_error(bad, "path: an empty path names nothing", vkdps.Weights.load, "")
    expect_error(bad, "out: an empty path names nothing", vkdps.reconstruct, SAMPLE, "", method="classic")
    expect_error(bad, "path: expected a path", vkdps.read_image, 5)
    expect_error(bad, "scale: expected a number", vkdps.load_scene, SAMPLE, scale=[2])
    expect_error(bad, "an empty name names no view", vkdps.load_scene(SAMPLE).index, "")


def test_huge_or_broadcast_arrays_are_refused_before_any_copy(context):
    _, K, poses = small_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    for dtype in (np.uint8, np.float32, np.float64):
        huge = np.broadcast_to(np.zeros((1, 1, 3), dtype), (60000, 60000, 3))
        expect_error(vkdps.ErrorCode.InvalidArgument, "60000x60000 is not an image size", estimator.run,
                     [huge, huge], K, poses)
        # Within 16384 a side but beyond 64 Mpixel: refused on its shape, where a copy would take 3 GB.
        wide = np.broadcast_to(np.zeros((1, 1, 3), dtype), (16384, 16384, 3))
        expect_error(vkdps.ErrorCode.InvalidArgument, "67108864 pixels in all", estimator.run, [wide, wide], K, poses)
        # A size vkdps takes but the device cannot run: refused before either is copied.
        tall = np.broadcast_to(np.zeros((1, 1, 3), dtype), (8192, 8192, 3))
        before = rss_bytes()
        expect_error(vkdps.ErrorCode.LimitExceeded, "8192x8192", estimator.run, [tall, tall], K, poses)
        assert rss_bytes() - before < 64 * 2**20


# A child interpreter under an address-space limit just above what it holds: each image's copy
# fails, which must be a vkdps.Error (OutOfMemory), not a crash on the array that was not made.
ADDRESS_SPACE_CHILD = """
import resource, numpy as np, vkdps
estimator = vkdps.DepthEstimator(vkdps.Context(), method="classic")
K = np.array([[100, 0, 80], [0, 100, 64], [0, 0, 1.0]])
poses = [np.hstack([np.eye(3), np.zeros((3, 1))]) for _ in range(2)]
poses[1][0, 3] = -0.1
estimator.check_fits(4096, 4096, 16, 1)
with open("/proc/self/status") as status:
    vm = next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmSize"))
resource.setrlimit(resource.RLIMIT_AS, (vm + 64 * 2**20, resource.RLIM_INFINITY))
for dtype in (np.uint8, np.float64):
    big = np.broadcast_to(np.zeros((1, 1, 3), dtype), (4096, 4096, 3))
    try:
        estimator.run([big, big], K, poses, labels=16)
        print("no error")
    except vkdps.Error as error:
        print(error.code, error)
"""


def test_a_copy_beyond_the_address_space_is_an_out_of_memory_error():
    child = subprocess.run([sys.executable, "-c", ADDRESS_SPACE_CHILD], capture_output=True, text=True, timeout=120)
    assert child.returncode == 0, (child.returncode, child.stderr)
    lines = child.stdout.splitlines()
    assert len(lines) == 2 and all("ErrorCode.OutOfMemory" in line and "host memory exhausted" in line
                                   for line in lines), child.stdout


# A progress callback that runs its own estimator again: DepthEstimator's mutex is not
# recursive, so without the check this child never ends.
REENTRY_CHILD = """
import numpy as np, vkdps
estimator = vkdps.DepthEstimator(vkdps.Context(), method="classic")
image = np.zeros((128, 160, 3), np.uint8)
K = np.array([[100, 0, 80], [0, 100, 64], [0, 0, 1.0]])
poses = [np.hstack([np.eye(3), np.zeros((3, 1))]) for _ in range(2)]
poses[1][0, 3] = -0.1
for again in (lambda: estimator.run([image, image], K, poses), lambda: estimator.warm_up(160, 128)):
    try:
        estimator.run([image, image], K, poses, progress=lambda stage, fraction: again())
        print("no error")
    except vkdps.Error as error:
        print(error.code, error)
print(estimator.run([image, image], K, poses).depth.shape)
"""


def test_a_callback_that_reenters_its_estimator_gets_an_error():
    child = subprocess.run([sys.executable, "-c", REENTRY_CHILD], capture_output=True, text=True, timeout=120)
    assert child.returncode == 0, (child.returncode, child.stderr)
    lines = child.stdout.splitlines()
    assert lines[0].startswith("ErrorCode.InvalidArgument run: called from this estimator's own progress callback")
    assert lines[1].startswith("ErrorCode.InvalidArgument warm_up: called from")
    assert lines[2] == "(128, 160)"  # the estimator runs again afterwards


def test_reconstruct_refuses_an_output_in_or_around_the_scene(tmp_path):
    scene = tmp_path / "scene"
    shutil.copytree(os.path.join(SOURCE, "samples", "hololens_seq_5"), scene)
    os.symlink(scene, tmp_path / "link")
    before = sorted(str(p) for p in scene.rglob("*"))
    bad = vkdps.ErrorCode.InvalidArgument
    for out in (scene, scene / "sub", tmp_path / "link" / "sub", tmp_path):
        expect_error(bad, "writing there could replace its files", vkdps.reconstruct, str(scene), str(out),
                     method="classic", size="160x128")
    assert sorted(str(p) for p in scene.rglob("*")) == before


def test_float_pixels_and_one_K_for_all_give_the_same_depth(context):
    images, K, poses = small_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    expected = estimator.run(images, K, poses).depth
    floats = [image.astype(np.float32) for image in images]
    assert np.array_equal(estimator.run(floats, K[0], poses).depth, expected)  # the sample's views share one K


def test_pipelines_exist_before_the_first_forward(weights_path):
    images, K, poses = small_inputs()
    height, width = images[0].shape[:2]
    fresh = vkdps.DepthEstimator(vkdps.Context(), vkdps.Weights.load(weights_path))
    assert fresh.run(images, K, poses, labels=16).pipeline_seconds == 0  # created by the constructor
    cold = vkdps.DepthEstimator(vkdps.Context(), method="classic")
    assert cold.run(images, K, poses, labels=16).pipeline_seconds > 0
    warm = vkdps.DepthEstimator(vkdps.Context(), method="classic")
    warm.warm_up(width, height, labels=16, sources=len(images) - 1)
    assert warm.run(images, K, poses, labels=16).pipeline_seconds == 0


def test_two_threads_run_two_estimators_on_one_context(context):
    inputs = small_inputs()
    expected = vkdps.DepthEstimator(context, method="classic").run(*inputs).depth
    results, errors = [None, None], []

    def work(slot):
        try:
            estimator = vkdps.DepthEstimator(context, method="classic")
            for _ in range(3):
                results[slot] = estimator.run(*inputs).depth
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(slot,)) for slot in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors, errors
    assert all(np.array_equal(r, expected) for r in results)


def test_the_gil_is_released_while_the_device_works(context, weights_path):
    estimator = vkdps.DepthEstimator(context, vkdps.Weights.load(weights_path))
    inputs = small_inputs()
    estimator.run(*inputs, labels=8)  # pipelines compiled
    ticks, stop = [0], threading.Event()

    def count():
        while not stop.is_set():
            ticks[0] += 1
            time.sleep(0.001)

    thread = threading.Thread(target=count)
    thread.start()
    start = time.monotonic()
    result = estimator.run(*inputs, labels=8)
    elapsed = time.monotonic() - start
    stop.set()
    thread.join()
    # A thread sleeping 1 ms a tick gets through at least a tenth of the ticks it could: with the
    # GIL held for the whole run it would get through none until the run returned.
    assert result.seconds > 0.05
    assert ticks[0] >= 0.1 * elapsed / 0.001, (ticks[0], elapsed)


def rss_bytes():
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_fifty_runs_leak_neither_references_nor_memory(context):
    images, K, poses = small_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    for _ in range(10):
        estimator.run(images, K, poses)
    references = [sys.getrefcount(a) for a in images + K + poses]
    before = rss_bytes()
    for _ in range(50):
        result = estimator.run(images, K, poses)
        del result
    grown = rss_bytes() - before
    assert [sys.getrefcount(a) for a in images + K + poses] == references
    # Each run returns two 80 KB maps; 50 leaked runs would keep 8 MB and their device buffers.
    assert grown < 4 * 2**20, f"RSS grew by {grown / 2**20:.1f} MiB over 50 runs"


def test_depth_arrays_own_their_memory_without_a_copy(context):
    estimator = vkdps.DepthEstimator(context, method="classic")
    result = estimator.run(*small_inputs())
    depth = result.depth
    assert depth.flags["C_CONTIGUOUS"] and not depth.flags["OWNDATA"]  # a view of the result's vector
    assert depth.base is not None
    del result
    assert np.isfinite(depth).all()  # still readable once the result is gone


def test_scenes_load_in_both_layouts(tmp_path):
    demon = vkdps.load_scene(SAMPLE)
    assert demon.format == "demon" and demon.metric and len(demon) == 2
    assert demon.views[0].K.shape == (3, 3) and demon.views[0].pose.shape == (3, 4)
    assert demon.index("0001.jpg") == 1
    assert (demon.views[0].width, demon.views[0].height) == (640, 480)  # a DeMoN view knows its size
    assert repr(demon.views[0]) == "SceneView('0000.jpg', 640x480)"
    with pytest.raises(vkdps.Error) as error:
        demon.index("nope.jpg")
    assert "0000.jpg" in str(error.value)  # the message lists the views there are
    colmap = vkdps.load_scene(os.path.join(SOURCE, "samples", "hololens_seq_5"))
    assert colmap.format == "colmap" and not colmap.metric
    scaled = vkdps.load_scene(os.path.join(SOURCE, "samples", "hololens_seq_5"), scale=2.0)
    assert scaled.metric
    assert np.allclose(scaled.views[0].pose[:, 3], 2 * colmap.views[0].pose[:, 3])
    # scale= also takes the file `vkdps scale -o` writes, as the CLI's --scale does.
    scale_file = tmp_path / "scale.json"
    scale_file.write_text('{"metres_per_unit": 2.0}')
    from_file = vkdps.load_scene(os.path.join(SOURCE, "samples", "hololens_seq_5"), scale=scale_file)
    assert np.array_equal(from_file.views[0].pose, scaled.views[0].pose)
    scale_file.write_text('{"metres": 2.0}')
    expect_error(vkdps.ErrorCode.InvalidInput, "not a scale file written by vkdps scale", vkdps.load_scene,
                 os.path.join(SOURCE, "samples", "hololens_seq_5"), scale=str(scale_file))
    image = vkdps.read_image(colmap.views[0].image_path)
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3


def test_reconstruct_writes_a_whole_scene(tmp_path):
    out = tmp_path / "out"
    reconstruction = vkdps.reconstruct(os.path.join(SOURCE, "samples", "hololens_seq_5"), str(out), method="classic",
                                       size="160x128")
    assert isinstance(reconstruction, vkdps.Reconstruction) and reconstruction.report.done == 5
    assert (out / "fused.ply").stat().st_size > 1000
    depth_maps = sorted(p.name for p in (out / "depth").glob("*.npy"))
    assert len(depth_maps) == 5
    depth = np.load(out / "depth" / depth_maps[0])
    assert depth.shape == (128, 160) and np.count_nonzero(depth) > 0.3 * depth.size
    with pytest.raises(vkdps.Error) as error:
        vkdps.reconstruct(os.path.join(SOURCE, "samples", "hololens_seq_5"), str(out))
    assert "weights" in str(error.value)


def test_reconstruct_returns_its_report_and_read_reconstruction_its_outputs(tmp_path):
    """Issue 44: reconstruct() returns the folder's Reconstruction with the run's report;
    read_reconstruction() gives the same outputs back as numpy arrays."""
    scene = os.path.join(SOURCE, "samples", "hololens_seq_5")
    out = tmp_path / "out"
    first = vkdps.reconstruct(scene, out, method="classic", size="160x128", labels=8)
    report = first.report
    assert (report.done, report.already_complete, report.skipped) == (5, 0, {})
    assert sorted(report.view_seconds) == [v.name for v in first.views]
    assert all(seconds > 0 for seconds in report.view_seconds.values()) and report.seconds > 0
    assert report.images_decoded == 5 and report.validation_messages == 0 and report.outliers_removed >= 0
    again = vkdps.reconstruct(scene, out, method="classic", size="160x128", labels=8).report
    assert (again.done, again.already_complete, again.view_seconds) == (0, 5, {})
    assert again.fused_points == report.fused_points

    r = vkdps.read_reconstruction(out)
    assert r.report is None and len(r) == 5
    assert (r.scene, r.method, r.unit, r.scale, r.size, r.labels) == (scene, "classic", "units", None, (160, 128), 8)
    assert "5 views (5 complete)" in repr(r) and "classic" in repr(r)
    view = r.views[1]
    assert view.name == "00152.png" and view.complete and view.normals_path is None
    depth = r.depth(view.name)
    assert depth.dtype == np.float32 and np.array_equal(depth, np.load(out / "depth" / "00152.npy"))
    assert np.array_equal(r.confidence(view.name), np.load(view.confidence_path))
    mask = r.mask(view.name)
    assert mask.shape == (128, 160) and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    points = r.points()
    assert points["xyz"].shape == (report.fused_points, 3) and points["xyz"].dtype == np.float32
    assert points["normals"].shape == points["xyz"].shape and points["rgb"].dtype == np.uint8
    assert np.allclose(np.linalg.norm(points["normals"], axis=1), 1, atol=1e-3)

    expect_error(vkdps.ErrorCode.InvalidArgument, "no view 'nope.png'", r.depth, "nope.png")
    expect_error(vkdps.ErrorCode.InvalidArgument, "writes no normal maps", r.normals, view.name)
    os.remove(view.depth_path)
    assert not vkdps.read_reconstruction(out).views[1].complete
    expect_error(vkdps.ErrorCode.InvalidInput, "00152.npy", r.depth, view.name)
    (out / "fused.ply").write_bytes(b"ply\nnot one")
    expect_error(vkdps.ErrorCode.InvalidInput, "fused.ply", r.points)
    (out / "reconstruct.json").write_text('{"scene": 3}')
    expect_error(vkdps.ErrorCode.InvalidInput, "reconstruct.json: not a reconstruct.json", vkdps.read_reconstruction,
                 out)
    expect_error(vkdps.ErrorCode.InvalidInput, "no such file", vkdps.read_reconstruction, tmp_path / "none")


def test_read_reconstruction_gives_patchmatch_normals(tmp_path):
    r = vkdps.reconstruct(SAMPLE, tmp_path / "out", method="patchmatch", size="160x128")
    assert r.unit == "m" and r.report.done == 2
    view = r.views[0]
    normals = r.normals(view.name)
    assert normals.shape == (3, 128, 160) and np.array_equal(normals, np.load(view.normals_path))


def test_the_helpers_write_and_score_as_the_cli_does(context, tmp_path):
    """save_depth, colorize_depth, write_point_cloud and evaluate give the CLI's own files and
    metrics, byte for byte; run() masks as the CLI does unless raw_depth=True."""
    cli_run(tmp_path / "cli", "--method", "classic")
    images, K, poses = sample_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    result = estimator.run(images, K, poses)
    for name in ("depth.npy", "depth.pfm", "depth.png"):
        vkdps.save_depth(tmp_path / name, result.depth)
        assert (tmp_path / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    low, high = vkdps.colorize_depth(tmp_path / "color.png", result.depth, result.confidence)
    assert 0 < low < high
    assert (tmp_path / "color.png").read_bytes() == (tmp_path / "cli" / "depth_color.png").read_bytes()
    vkdps.write_point_cloud(tmp_path / "points.ply", result.depth, K[0], poses[0], images[0])
    assert (tmp_path / "points.ply").read_bytes() == (tmp_path / "cli" / "points.ply").read_bytes()
    gt = np.load(os.path.join(SAMPLE, "0000.npy"))
    metrics = vkdps.evaluate(result.depth, gt)
    cli = subprocess.run([CLI, "eval", str(tmp_path / "cli" / "depth.npy"), os.path.join(SAMPLE, "0000.npy"), "--json"],
                         check=True, capture_output=True, text=True)
    assert metrics == pytest.approx(json.loads(cli.stdout))
    assert (metrics["min_depth"], metrics["max_depth"]) == (0.5, 10.0)
    assert vkdps.evaluate(result.depth, gt, max_depth=100)["valid_pixels"] > metrics["valid_pixels"]
    raw = estimator.run(images, K, poses, raw_depth=True)
    far = result.depth == 0
    assert np.array_equal(raw.depth[~far], result.depth[~far])
    expect_error(vkdps.ErrorCode.InvalidArgument, "save_depth writes", vkdps.save_depth, tmp_path / "d.txt",
                 result.depth)
    # Float images on 0..1 would be near-black on vkdps's 0..255 scale: refused, saying so.
    unit = [image.astype(np.float32) / 255 for image in images]
    expect_error(vkdps.ErrorCode.InvalidArgument, "within 0..1", estimator.run, unit, K, poses)
    scene = vkdps.load_scene(SAMPLE)
    assert repr(scene).startswith("Scene(") and "2 views" in repr(scene) and "metric" in repr(scene)


def test_run_at_a_size_equals_the_clis_size_and_resize(context, tmp_path):
    """run(size=) resizes every image and scales its K as `vkdps run --size` does, bit for bit;
    vkdps.resize() is that step, with cx' = (cx + 0.5) sx - 0.5 (pixel centres at integers)."""
    cli_depth, cli_confidence = cli_run(tmp_path, "--method", "classic", "--size", "320x240")
    images, K, poses = sample_inputs()
    estimator = vkdps.DepthEstimator(context, method="classic")
    result = estimator.run(images, K, poses, size=(320, 240))
    assert result.depth.shape == (240, 320)
    assert np.array_equal(result.depth, cli_depth) and np.array_equal(result.confidence, cli_confidence)
    assert np.array_equal(estimator.run(images, K, poses, size="320x240").depth, cli_depth)
    small, k = vkdps.resize(images[0], K[0], (320, 240))
    assert small.shape == (240, 320, 3) and small.dtype == np.uint8
    expected = K[0].copy()
    expected[0, :] *= 0.5
    expected[1, :] *= 0.5
    expected[0, 2] = (K[0][0, 2] + 0.5) * 0.5 - 0.5
    expected[1, 2] = (K[0][1, 2] + 0.5) * 0.5 - 0.5
    expected[2, :] = K[0][2, :]
    assert np.allclose(k, expected, rtol=0, atol=1e-12)
    resized = [vkdps.resize(image, k0, (320, 240)) for image, k0 in zip(images, K)]
    by_hand = estimator.run([r[0] for r in resized], [r[1] for r in resized], poses)
    assert np.array_equal(by_hand.depth, cli_depth)
    floats = [image.astype(np.float32) for image in images]
    expect_error(vkdps.ErrorCode.InvalidArgument, "size= resizes uint8", estimator.run, floats, K, poses,
                 size=(320, 240))
    expect_error(vkdps.ErrorCode.InvalidArgument, "size[0] (width)", vkdps.resize, images[0], K[0], (0, 240))
    expect_error(vkdps.ErrorCode.InvalidArgument, "size", vkdps.resize, images[0], K[0], "320by240")


def test_every_public_name_has_a_stub_and_a_docstring():
    stub = open(os.path.join(os.path.dirname(vkdps.__file__), "__init__.pyi")).read()
    for name in vkdps.__all__:
        assert f"class {name}" in stub or f"def {name}(" in stub, f"{name} has no type stub"
    for function in (vkdps.devices, vkdps.load_scene, vkdps.read_image, vkdps.resize, vkdps.reconstruct,
                     vkdps.Weights.load):
        assert function.__doc__ and len(function.__doc__) > 40
    assert vkdps.DepthEstimator.run.__doc__ and "poses" in vkdps.DepthEstimator.run.__doc__
