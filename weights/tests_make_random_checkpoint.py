#!/usr/bin/python3
"""Write random DPSNet-shaped checkpoints for tests/test_weights_file.cpp.

    tests_make_random_checkpoint.py OUTDIR [--seed N]

OUTDIR receives, all holding the same random values:
  legacy.pth.tar  legacy (non-zip) format, {'state_dict': ..., 'epoch': ...},
                  keys with a `module.` prefix, with num_batches_tracked
                  (how the official checkpoint looks);
  zip.pth         zip format, a bare state dict, no prefix, no num_batches_tracked;
  bad.pth         legacy format with dres0's first convolution missing, one
                  unexpected key and one misshapen weight;
  raw/KEY.npy     every checkpoint entry as float32, so the test can fold the
                  BatchNorms itself and compare.
"""

import argparse
import os
import sys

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

    bad = {k: v for k, v in state.items() if not k.startswith("dres0.0.")}
    bad["extra.weight"] = torch.zeros(3)
    bad["classify.2.weight"] = torch.zeros(2, 32, 3, 3, 3)
    torch.save(bad, os.path.join(args.outdir, "bad.pth"), _use_new_zipfile_serialization=False)

    for key, value in state.items():
        np.save(os.path.join(args.outdir, "raw", key + ".npy"), value.numpy().astype(np.float32))


if __name__ == "__main__":
    main()
