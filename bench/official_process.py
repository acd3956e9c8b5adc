#!/usr/bin/python3
"""One depth map with the official DPSNet code, as a whole process, for bench/compare_torch.py.

    official_process.py OFFICIAL_DIR SCENE CHECKPOINT OUT.npy --labels L --threads T

Does what a user's script around the official code does, and what `vkdps run` does: start
Python and PyTorch, build the model, load the .pth.tar checkpoint, read the DeMoN scene folder
(cam.txt, poses.txt, the views' PNGs in name order, the first the reference), run one forward
and write the depth. compare_torch.py times the whole process from outside. The PNGs are the
ones compare_torch.py writes (8-bit RGB, filter type 0 on every row), which the small decoder
below reads without an imaging package.
"""

import argparse
import os
import struct
import sys
import zlib

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from official_dpsnet import OfficialDPSNet  # noqa: E402


def read_png_rgb8(path):
    with open(path, 'rb') as f:
        data = f.read()
    if data[:8] != b'\x89PNG\r\n\x1a\n':
        raise SystemExit('%s: not a PNG' % path)
    pos, idat, size = 8, b'', None
    while pos < len(data):
        length, kind = struct.unpack('>I4s', data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b'IHDR':
            w, h, depth, colour = struct.unpack('>IIBB', body[:10])
            if depth != 8 or colour != 2:
                raise SystemExit('%s: only 8-bit RGB is read here' % path)
            size = (h, w)
        elif kind == b'IDAT':
            idat += body
        pos += 12 + length
    h, w = size
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    if rows[:, 0].any():
        raise SystemExit('%s: only filter type 0 is read here' % path)
    return rows[:, 1:].reshape(h, w, 3)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('official')
    ap.add_argument('scene')
    ap.add_argument('checkpoint')
    ap.add_argument('out')
    ap.add_argument('--labels', type=int, default=64)
    ap.add_argument('--min-depth', type=float, default=0.5)
    ap.add_argument('--threads', type=int, default=os.cpu_count())
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    state = torch.load(a.checkpoint, map_location='cpu')['state_dict']
    model = OfficialDPSNet(a.official, a.labels, a.min_depth, state)
    K = np.loadtxt(os.path.join(a.scene, 'cam.txt')).reshape(3, 3)
    poses = np.loadtxt(os.path.join(a.scene, 'poses.txt')).reshape(-1, 3, 4)
    names = sorted(n for n in os.listdir(a.scene) if n.endswith('.png'))
    images = [torch.from_numpy(read_png_rgb8(os.path.join(a.scene, n))).permute(2, 0, 1).float() for n in names]
    images = [(im / 255.0 - 0.5) / 0.5 for im in images]
    with torch.no_grad():
        depth, _, _ = model(images[0], torch.stack(images[1:]), torch.from_numpy(K), torch.from_numpy(poses))
    np.save(a.out, depth.numpy().astype(np.float32))


if __name__ == '__main__':
    main()
