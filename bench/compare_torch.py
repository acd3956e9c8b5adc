#!/usr/bin/python3
"""vkdps against PyTorch on the same model, weights, inputs and machine.

For each configuration WIDTHxHEIGHTxVIEWS (VIEWS counts the
reference, as the DPSNet spec does: 320x240x2 is a reference and one source) this writes one scene (the ray-cast
scene of tests/reference/make_case.py) and one random-weights DPSNet checkpoint,
converts the checkpoint with `vkdps convert` (next to --bench), times vkdps with
`vkdps-bench --scene ... --weights ...`, then times the PyTorch reference model
of tests/reference/dpsnet_torch.py (float32, eval, no_grad, all cores; CUDA too
when present) on the same inputs, right after, in the same invocation. It prints
vkdps time / PyTorch time: the headline number (absolute times on a shared
machine are noise, a ratio taken in one run is not). It also measures this
CPU's ceiling, PyTorch's (oneDNN) conv3d 32->32 GFLOP/s, and, with --ops, shows
each vkdps op as a fraction of it.

    bench/compare_torch.py [--bench build/vkdps-bench] [--configs 320x240x2] [--runs 3]
                           [--labels 64] [--device llvmpipe] [--ops] [--json out.json]
"""

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time
import zlib

import numpy as np
import torch
import torch.nn.functional as F

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'tests', 'reference'))
import dpsnet_torch as D  # noqa: E402
import make_case  # noqa: E402


def write_png(path, rgb):
    """8-bit RGB PNG, no dependencies beyond zlib."""
    h, w, _ = rgb.shape
    raw = b''.join(b'\x00' + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        body = kind + data
        return struct.pack('>I', len(data)) + body + struct.pack('>I', zlib.crc32(body) & 0xffffffff)

    with open(path, 'wb') as f:
        f.write(b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', w, h, 8, 2, 0, 0, 0)) +
                chunk(b'IDAT', zlib.compress(raw, 6)) + chunk(b'IEND', b''))


def write_scene(directory, K, poses, images):
    os.makedirs(directory, exist_ok=True)
    for i, im in enumerate(images):
        write_png(os.path.join(directory, '%04d.png' % i), np.ascontiguousarray(im))
    np.savetxt(os.path.join(directory, 'cam.txt'), K)
    np.savetxt(os.path.join(directory, 'poses.txt'), np.asarray(poses).reshape(len(poses), 12))


def time_torch(model, K, poses, images, runs, device):
    model = model.to(device)
    ref = D.normalise_image(images[0]).to(device)
    srcs = torch.stack([D.normalise_image(im) for im in images[1:]]).to(device)
    Kt, Pt = torch.from_numpy(K), torch.from_numpy(poses)
    times = []
    with torch.no_grad():
        for _ in range(runs):
            t0 = time.perf_counter()
            model(ref, srcs, Kt, Pt)
            if device != 'cpu':
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
    return times


def conv3d_ceiling(device, repeats=5):
    x = torch.randn(1, 32, 16, 60, 80, device=device)
    w = torch.randn(32, 32, 3, 3, 3, device=device)
    flop = 2.0 * 32 * 32 * 27 * 16 * 60 * 80
    with torch.no_grad():
        F.conv3d(x, w, padding=1)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            F.conv3d(x, w, padding=1)
            if device != 'cpu':
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
    return flop / float(np.median(times)) * 1e-9


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--bench', default=os.path.join(ROOT, 'build', 'vkdps-bench'))
    ap.add_argument('--configs', default='320x240x2')
    ap.add_argument('--runs', type=int, default=3, help='forwards per side; the first is the cold run')
    ap.add_argument('--labels', type=int, default=64)
    ap.add_argument('--device', default='', help='vkdps device (index or name)')
    ap.add_argument('--threads', type=int, default=os.cpu_count())
    ap.add_argument('--ops', action='store_true', help='also run the per-op cases and show them against the ceiling')
    ap.add_argument('--json', default='')
    a = ap.parse_args()
    if a.runs < 2:
        ap.error('--runs must be at least 2 (one cold run, then steady state)')
    torch.set_num_threads(a.threads)
    work = tempfile.mkdtemp(prefix='vkdps_compare_')
    devices = ['cpu'] + (['cuda'] if torch.cuda.is_available() else [])
    report = {'torch': torch.__version__, 'threads': a.threads, 'labels': a.labels,
              'LP_NUM_THREADS': os.environ.get('LP_NUM_THREADS', ''), 'configs': []}

    ceiling = {d: conv3d_ceiling(d) for d in devices}
    report['conv3d_ceiling_gflops'] = ceiling
    for d in devices:
        print('ceiling: PyTorch %s conv3d 32->32 on 16x60x80: %.1f GFLOP/s (%s)'
              % (torch.__version__, ceiling[d], d if d == 'cpu' else torch.cuda.get_device_name()))

    model = D.randomize_weights(D.DPSNet(a.labels, 0.5), seed=0)
    ckpt = os.path.join(work, 'checkpoint.pth.tar')
    D.save_checkpoint(model, ckpt)
    weights = os.path.join(work, 'weights.vkdpsw')
    subprocess.run([os.path.join(os.path.dirname(a.bench), 'vkdps'), 'convert', ckpt, '-o', weights],
                   check=True, stdout=subprocess.DEVNULL)
    model = D.load_checkpoint(ckpt, a.labels, 0.5).float().eval()
    device_args = ['--device', a.device] if a.device else []

    if a.ops:
        ops_json = os.path.join(work, 'ops.json')
        subprocess.run([a.bench, '--no-e2e', '--labels', str(a.labels), '--json', ops_json] + device_args, check=True)
        with open(ops_json) as f:
            ops = json.load(f)['ops']
        print('\n%-32s %9s %12s' % ('op', 'GFLOP/s', 'of ceiling'))
        for op in ops:
            if op['gflop'] > 0:
                print('%-32s %9.1f %11.1f%%' % (op['op'], op['gflops'], 100 * op['gflops'] / ceiling['cpu']))
        report['ops'] = ops

    rows = []
    for config in a.configs.split(','):
        W, H, V = (int(x) for x in config.split('x'))
        if V < 2:
            ap.error('config %s: VIEWS counts the reference and must be at least 2' % config)
        rng = np.random.default_rng(1)
        K, poses, images, _, _ = make_case.make_scene(rng, H, W, a.labels, 0.5, V - 1)
        scene = os.path.join(work, config)
        write_scene(scene, K, poses, images)
        out_json = os.path.join(work, config + '.json')
        subprocess.run([a.bench, '--no-ops', '--e2e', config, '--e2e-runs', str(a.runs), '--labels', str(a.labels),
                        '--scene', scene, '--weights', weights, '--json', out_json] + device_args, check=True)
        with open(out_json) as f:
            bench = json.load(f)
        vk = bench['end_to_end'][0]
        row = {'config': config, 'vkdps_device': bench['device'], 'vkdps_median_s': vk['median_s'],
               'vkdps_cold_s': vk['cold_s'], 'vkdps_stages_s': vk['stages_s']}
        for d in devices:
            times = time_torch(model, K, poses, images, a.runs, d)
            row['torch_%s_median_s' % d] = float(np.median(times[1:]))
            row['torch_%s_runs_s' % d] = times
            row['ratio_%s' % d] = vk['median_s'] / row['torch_%s_median_s' % d]
        rows.append(row)
        report['configs'].append(row)

    print('\n%-12s %-34s %10s %12s %12s' % ('config', 'vkdps device', 'vkdps s', 'PyTorch s', 'vkdps/PyTorch'))
    for r in rows:
        for d in devices:
            print('%-12s %-34s %10.2f %12.2f %12.2fx  (PyTorch on %s, %d threads)'
                  % (r['config'], r['vkdps_device'][:34], r['vkdps_median_s'], r['torch_%s_median_s' % d],
                     r['ratio_%s' % d], d, a.threads))
    if a.json:
        with open(a.json, 'w') as f:
            json.dump(report, f, indent=1)
        print('wrote', a.json)


if __name__ == '__main__':
    main()
