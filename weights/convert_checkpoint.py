#!/usr/bin/python3
"""Convert an official DPSNet PyTorch checkpoint to the vkdps weights format.

    convert_checkpoint.py CHECKPOINT -o OUT [--fp16]

Reads the legacy (PyTorch < 1.6) and the zip checkpoint formats, checks that
the state dict is exactly DPSNet's, folds every eval-mode BatchNorm into the
convolution before it (in float64) and writes weights/FORMAT.md, version 1.

Exit codes: 0 success, 1 the output could not be written, 2 the checkpoint is
unreadable or not DPSNet's.

Users convert with `vkdps convert` (src/weights/checkpoint_conversion.cpp), which
needs no Python and never runs code from the checkpoint; this script calls
torch.load(weights_only=False), which does, and is kept only as the oracle the
tests compare the C++ converter with (on checkpoints they make themselves).
"""

import argparse
import inspect
import math
import os
import struct
import sys
import tempfile
import zlib

import numpy as np
import torch

BN_EPS = 1e-5
MAGIC = b"VKDPSWT\0"
VERSION = 1
FLAG_BN_FOLDED = 1
HEADER_SIZE = 80
HEADER_CRC_OFFSET = 76
ALIGNMENT = 64
DTYPE_F32 = 0
DTYPE_F16 = 1
ARCHITECTURE = "dpsnet"
DEFAULT_LABELS = 64
DEFAULT_MIN_DEPTH = 0.5
FEATURE_CHANNELS = 32
BN_ENTRIES = ("weight", "bias", "running_mean", "running_var")


class InputError(Exception):
    """The checkpoint cannot be used; the message says why."""


def dpsnet_convolutions():
    """Every DPSNet convolution as (conv key, BatchNorm key or None, weight shape).

    Keys are the checkpoint's without the `module.` prefix; "X" stands for
    "X.weight" and the BatchNorm's "B.weight", "B.bias", "B.running_mean",
    "B.running_var". Must match net::dpsnet_weight_schema() in
    src/net/dpsnet_weights.cpp (the C++ converter's test compares the bytes).
    """
    convs = []
    fe = "feature_extraction."
    convs.append((fe + "firstconv.0.0", fe + "firstconv.0.1", (32, 3, 3, 3)))
    convs.append((fe + "firstconv.2.0", fe + "firstconv.2.1", (32, 32, 3, 3)))
    convs.append((fe + "firstconv.4.0", fe + "firstconv.4.1", (32, 32, 3, 3)))
    # PSMNet BasicBlocks; block 0 of layer2 and layer3 has a 1x1 downsample.
    layers = [(1, 3, 32, 32, False), (2, 16, 32, 64, True), (3, 3, 64, 128, True),
              (4, 3, 128, 128, False)]
    for index, blocks, cin, cout, downsample in layers:
        for b in range(blocks):
            p = f"{fe}layer{index}.{b}."
            block_in = cin if b == 0 else cout
            convs.append((p + "conv1.0.0", p + "conv1.0.1", (cout, block_in, 3, 3)))
            convs.append((p + "conv2.0", p + "conv2.1", (cout, cout, 3, 3)))
            if b == 0 and downsample:
                convs.append((p + "downsample.0", p + "downsample.1", (cout, cin, 1, 1)))
    for branch in range(1, 5):
        p = f"{fe}branch{branch}.1."
        convs.append((p + "0", p + "1", (32, 128, 1, 1)))
    convs.append((fe + "lastconv.0.0", fe + "lastconv.0.1", (128, 320, 3, 3)))
    convs.append((fe + "lastconv.2", None, (32, 128, 1, 1)))
    context = [33, 128, 128, 128, 96, 64, 32, 1]
    for i in range(7):
        convs.append((f"convs.{i}.0", None, (context[i + 1], context[i], 3, 3)))
    convs.append(("dres0.0.0", "dres0.0.1", (32, 64, 3, 3, 3)))
    convs.append(("dres0.2.0", "dres0.2.1", (32, 32, 3, 3, 3)))
    for k in range(1, 5):
        convs.append((f"dres{k}.0.0", f"dres{k}.0.1", (32, 32, 3, 3, 3)))
        convs.append((f"dres{k}.2.0", f"dres{k}.2.1", (32, 32, 3, 3, 3)))
    convs.append(("classify.0.0", "classify.0.1", (32, 32, 3, 3, 3)))
    convs.append(("classify.2", None, (1, 32, 3, 3, 3)))
    return convs


def expected_checkpoint_shapes():
    """Checkpoint key -> shape for every learned or running entry DPSNet has."""
    shapes = {}
    for conv, bn, shape in dpsnet_convolutions():
        shapes[conv + ".weight"] = shape
        if bn is not None:
            for entry in BN_ENTRIES:
                shapes[f"{bn}.{entry}"] = (shape[0],)
    return shapes


def load_state_dict(path):
    """The checkpoint's state dict with `module.` stripped and num_batches_tracked dropped."""
    kwargs = {"map_location": "cpu"}
    # The official checkpoint is a pickled dict from PyTorch 0.4; newer torch
    # refuses such files unless weights_only=False.
    if "weights_only" in inspect.signature(torch.load).parameters:
        kwargs["weights_only"] = False
    try:
        checkpoint = torch.load(path, **kwargs)
    except Exception as error:  # torch raises many unrelated types for bad files
        raise InputError(f"cannot read as a PyTorch checkpoint: {error}") from error
    if isinstance(checkpoint, dict) and isinstance(checkpoint.get("state_dict"), dict):
        checkpoint = checkpoint["state_dict"]
    if not isinstance(checkpoint, dict) or not all(isinstance(k, str) for k in checkpoint):
        raise InputError("not a DPSNet checkpoint: "
                         "expected a state dict or a dict with 'state_dict'")
    state = {}
    for key, value in checkpoint.items():
        name = key[len("module."):] if key.startswith("module.") else key
        if name.endswith(".num_batches_tracked"):
            continue
        if name in state:
            raise InputError(f"not a DPSNet checkpoint: key {name} appears twice")
        state[name] = value
    return state


def plural(count, noun):
    return f"{count} {noun}" + ("" if count == 1 else "s")


def first_few(items):
    shown = ", ".join(items[:3])
    return shown + (", ..." if len(items) > 3 else "")


def check_state_dict(state):
    expected = expected_checkpoint_shapes()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    misshapen = []
    for key, shape in expected.items():
        value = state.get(key)
        if value is None:
            continue
        if not torch.is_tensor(value) or not value.is_floating_point():
            misshapen.append(f"{key} is not a floating-point tensor")
        elif tuple(value.shape) != shape:
            misshapen.append(f"{key} is {list(value.shape)}, expected {list(shape)}")
    problems = []
    if missing:
        problems.append(f"missing {plural(len(missing), 'key')} (first: {first_few(missing)})")
    if unexpected:
        problems.append(f"{plural(len(unexpected), 'unexpected key')} "
                        f"(first: {first_few(unexpected)})")
    if misshapen:
        problems.append(f"{plural(len(misshapen), 'misshapen key')} "
                        f"(first: {first_few(misshapen)})")
    if problems:
        raise InputError("not a DPSNet checkpoint: " + "; ".join(problems))
    for key in expected:
        if not torch.isfinite(state[key]).all():
            raise InputError(f"{key} holds non-finite values")


def fold(state, dtype):
    """[(name, array)] in network order, BatchNorm folded in float64, cast to `dtype`."""
    tensors = []
    for conv, bn, _ in dpsnet_convolutions():
        weight = state[conv + ".weight"].detach().to(torch.float64).numpy()
        folded = [(conv + ".weight", weight)]
        if bn is not None:
            gamma, beta, mean, var = (state[f"{bn}.{e}"].detach().to(torch.float64).numpy()
                                      for e in BN_ENTRIES)
            scale = gamma / np.sqrt(var + BN_EPS)
            folded = [(conv + ".weight", weight * scale.reshape((-1,) + (1,) * (weight.ndim - 1))),
                      (conv + ".bias", beta - mean * scale)]
        for name, value in folded:
            stored = value.astype(dtype)
            if not np.isfinite(stored).all():
                raise InputError(f"folded {name} is not finite in {np.dtype(dtype).name} "
                                 f"(a negative running_var, or too large for {np.dtype(dtype).name})")
            tensors.append((name, stored))
    return tensors


def align(value):
    return (value + ALIGNMENT - 1) // ALIGNMENT * ALIGNMENT


def encode(tensors, fp16):
    """The file's bytes, laid out as weights/FORMAT.md specifies."""
    dtype_code = DTYPE_F16 if fp16 else DTYPE_F32
    table = bytearray()
    data = bytearray()
    for name, array in tensors:
        encoded_name = name.encode("utf-8")
        payload = np.ascontiguousarray(array).astype("<f2" if fp16 else "<f4").tobytes()
        data.extend(bytes(align(len(data)) - len(data)))
        table += struct.pack("<H", len(encoded_name)) + encoded_name
        table += struct.pack("<BB", dtype_code, array.ndim)
        table += struct.pack(f"<{array.ndim}Q", *array.shape)
        table += struct.pack("<QQ", len(data), len(payload))
        data.extend(payload)
    data.extend(bytes(align(len(data)) - len(data)))
    data_offset = align(HEADER_SIZE + len(table))
    padding = bytes(data_offset - HEADER_SIZE - len(table))
    header = struct.pack("<8sII16sIfIIQQQI", MAGIC, VERSION, FLAG_BN_FOLDED,
                         ARCHITECTURE.encode("ascii"), DEFAULT_LABELS, DEFAULT_MIN_DEPTH,
                         FEATURE_CHANNELS, len(tensors), len(table), data_offset, len(data),
                         zlib.crc32(data))
    assert len(header) == HEADER_CRC_OFFSET
    header_crc = zlib.crc32(bytes(table) + padding, zlib.crc32(header))
    return header + struct.pack("<I", header_crc) + bytes(table) + padding + bytes(data)


def write_atomically(path, payload):
    directory = os.path.dirname(os.path.abspath(path))
    handle, temp = tempfile.mkstemp(dir=directory, prefix=os.path.basename(path) + ".tmp-")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(payload)
        os.replace(temp, path)
    except BaseException:
        if os.path.exists(temp):
            os.unlink(temp)
        raise


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="dpsnet.pth.tar or any torch.save'd DPSNet state dict")
    parser.add_argument("-o", "--output", required=True, help="weights file to write (.vkdpsw)")
    parser.add_argument("--fp16", action="store_true", help="store IEEE half floats")
    args = parser.parse_args(argv)
    try:
        state = load_state_dict(args.checkpoint)
        check_state_dict(state)
        tensors = fold(state, np.float16 if args.fp16 else np.float32)
    except InputError as error:
        print(f"{args.checkpoint}: {error}", file=sys.stderr)
        return 2
    payload = encode(tensors, args.fp16)
    try:
        write_atomically(args.output, payload)
    except OSError as error:
        print(f"{args.output}: cannot write: {error}", file=sys.stderr)
        return 1
    parameters = sum(math.prod(array.shape) for _, array in tensors)
    print(f"wrote {args.output}: {len(tensors)} tensors, {parameters:,} parameters, "
          f"{len(payload):,} bytes ({'float16' if args.fp16 else 'float32'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
