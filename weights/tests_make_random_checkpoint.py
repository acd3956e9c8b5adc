#!/usr/bin/python3
"""Write random DPSNet-shaped checkpoints for the converter tests.

    tests_make_random_checkpoint.py OUTDIR [--seed N]

OUTDIR receives, all holding the same random values:
  legacy.pth.tar  legacy (non-zip) format, {'state_dict': ..., 'epoch': ...},
                  keys with a `module.` prefix, with num_batches_tracked
                  (how the official checkpoint looks);
  zip.pth         zip format, a bare state dict, no prefix, no num_batches_tracked;
  bad.pth         legacy format with dres0's first convolution missing, one
                  unexpected key and one misshapen weight;
  fp16.pth        legacy format, module. prefix, every tensor in a HalfStorage
                  (values rounded to float16), optimizer-like plain values;
  strided.pth     zip format, every tensor a non-contiguous view: conv weights
                  permuted views of float64 storages, BatchNorm vectors strided
                  slices at storage offsets of one shared float32 storage;
  nonfinite.pth   zip format, a NaN in one convolution weight;
  negvar.pth      zip format, a negative running_var (folds to NaN);
  zip_deflated.pth, zip_missing_storage.pth, zip_short_storage.pth,
  zip_bad_crc.pth zip.pth re-packed: every entry deflated; without the
                  record of storage 3; with it 4 bytes short; with one byte
                  of a storage flipped (its CRC-32 no longer matches);
  raw/KEY.npy     every checkpoint entry as float32, so the test can fold the
                  BatchNorms itself and compare.
"""

import argparse
import os
import sys
import zipfile

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from convert_checkpoint import expected_checkpoint_shapes  # noqa: E402


def random_state_dict(seed):
    generator = torch.Generator().manual_seed(seed)
    state = {}
    for key, shape in expected_checkpoint_shapes().items():
        if key.endswith("running_var"):
            # Positive, and away from zero so folding stays well-conditioned.
            value = 0.5 + 1.5 * torch.rand(shape, generator=generator)
        elif key.endswith("running_mean") or key.endswith(".bias"):
            value = 0.1 * torch.randn(shape, generator=generator)
        elif len(shape) == 1:  # BatchNorm gamma
            value = 0.5 + torch.rand(shape, generator=generator)
        else:  # convolution weight
            value = 0.1 * torch.randn(shape, generator=generator)
        state[key] = value
    return state


def repack_zip(outdir):
    """Variants of zip.pth that only a zip reader can tell apart."""
    source = zipfile.ZipFile(os.path.join(outdir, "zip.pth"))
    records = [(info.filename, source.read(info.filename)) for info in source.infolist()]
    storage = next(name for name, _ in records if name.endswith("/data/3"))
    variants = {
        "zip_deflated.pth": (zipfile.ZIP_DEFLATED, lambda name, data: data),
        "zip_missing_storage.pth": (zipfile.ZIP_STORED, lambda name, data: None if name == storage else data),
        "zip_short_storage.pth": (zipfile.ZIP_STORED, lambda name, data: data[:-4] if name == storage else data),
    }
    for file, (method, change) in variants.items():
        with zipfile.ZipFile(os.path.join(outdir, file), "w", method) as out:
            for name, data in records:
                if change(name, data) is not None:
                    out.writestr(name, change(name, data))
    with open(os.path.join(outdir, "zip.pth"), "rb") as f:
        flipped = bytearray(f.read())
    flipped[len(flipped) // 2] ^= 0xFF  # inside a storage: the archive is mostly storages
    with open(os.path.join(outdir, "zip_bad_crc.pth"), "wb") as f:
        f.write(flipped)


def strided_state_dict(state):
    """The same values, none of them stored contiguously."""
    vectors = [k for k, v in state.items() if v.dim() == 1]
    # All vectors interleaved, stride 3, in one storage that starts with 5
    # unused elements, so each has a storage offset and a stride.
    total = sum(state[k].numel() for k in vectors)
    shared = torch.full((5 + 3 * total,), -7.0)
    strided = {}
    at = 5
    for key in vectors:
        n = state[key].numel()
        view = shared[at:at + 3 * n:3]
        view.copy_(state[key])
        strided[key] = view
        at += 3 * n
    for key, value in state.items():
        if value.dim() == 1:
            continue
        # A float64 buffer with the dimensions reversed, viewed back in order.
        reversed_dims = list(range(value.dim()))[::-1]
        base = value.to(torch.float64).permute(*reversed_dims).contiguous()
        strided[key] = base.permute(*reversed_dims)
        assert not strided[key].is_contiguous() or value.numel() == value.shape[0]
    return strided


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("outdir")
    parser.add_argument("--seed", type=int, default=1234)
    args = parser.parse_args()
    os.makedirs(os.path.join(args.outdir, "raw"), exist_ok=True)
    state = random_state_dict(args.seed)

    legacy = {}
    for key, value in state.items():
        legacy["module." + key] = value
        if key.endswith("running_var"):
            legacy["module." + key.replace("running_var", "num_batches_tracked")] = torch.tensor(7)
    torch.save({"state_dict": legacy, "epoch": 9}, os.path.join(args.outdir, "legacy.pth.tar"),
               _use_new_zipfile_serialization=False)
    torch.save(state, os.path.join(args.outdir, "zip.pth"))
    repack_zip(args.outdir)

    bad = {k: v for k, v in state.items() if not k.startswith("dres0.0.")}
    bad["extra.weight"] = torch.zeros(3)
    bad["classify.2.weight"] = torch.zeros(2, 32, 3, 3, 3)
    torch.save(bad, os.path.join(args.outdir, "bad.pth"), _use_new_zipfile_serialization=False)

    half = {"module." + k: v.half() for k, v in state.items()}
    torch.save({"state_dict": half, "epoch": 3,
                "optimizer": {"param_groups": [{"lr": 1e-4, "betas": (0.9, 0.999), "params": [0, 1]}],
                              "state": {}, "note": "plain values are skipped", "big": 2 ** 70}},
               os.path.join(args.outdir, "fp16.pth"), _use_new_zipfile_serialization=False)

    torch.save(strided_state_dict(state), os.path.join(args.outdir, "strided.pth"))

    nonfinite = dict(state)
    nonfinite["convs.3.0.weight"] = state["convs.3.0.weight"].clone()
    nonfinite["convs.3.0.weight"][1, 2, 0, 1] = float("nan")
    torch.save(nonfinite, os.path.join(args.outdir, "nonfinite.pth"))
    negvar = dict(state)
    negvar["dres2.0.1.running_var"] = state["dres2.0.1.running_var"].clone()
    negvar["dres2.0.1.running_var"][5] = -2.0
    torch.save(negvar, os.path.join(args.outdir, "negvar.pth"))

    for key, value in state.items():
        np.save(os.path.join(args.outdir, "raw", key + ".npy"), value.numpy().astype(np.float32))


if __name__ == "__main__":
    main()
