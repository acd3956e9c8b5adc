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

Before any ratio is printed, vkdps's depth (vkdps-bench --depth-out, itself
checked against the CPU reference network) must match PyTorch's on the same
inputs and weights: median relative depth error <= 1e-4 on every device. A
configuration that fails prints the error instead of a time and the script
exits 1.

With --official DIR it also times the official DPSNet code (github.com/sunghoonim/DPSNet,
cloned by the user into DIR: its models/ and inverse_warp.py are imported at run
time, never copied here) on the same weights and inputs, with two shims for a
current PyTorch: .cuda() moves a tensor to the model's device (the CPU, or CUDA
when the model is moved there), and grid_sample gets align_corners=True, the
behaviour of the PyTorch 0.4 it was trained with. The headline ratio is then
against the official code; without it, against our reference model, and labelled so.

--torch-devices picks where the PyTorch peers run: cpu, cuda (float32 throughout:
TF32 is switched off, so the depth check holds), and cuda-tf32, PyTorch's default
on an NVIDIA GPU (cuDNN convolutions in TF32), whose depth error is reported but
not checked, for its time only. --checkpoint takes a DPSNet checkpoint (.pth.tar,
as the official code saves it) instead of random weights. If a check or a step
fails, the JSON still gets everything measured up to it, with the error.

    bench/compare_torch.py [--bench build/vkdps-bench] [--configs 320x240x2] [--runs 3]
                           [--labels 64] [--device llvmpipe] [--official DIR] [--ops] [--json out.json]
                           [--checkpoint FILE] [--torch-devices cpu,cuda,cuda-tf32] [--no-reference-model]
"""

import argparse
import hashlib
import json
import os
import re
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
from official_dpsnet import OFFICIAL_STAGES, STAGES, OfficialDPSNet  # noqa: E402

# vkdps-bench's stage names in the stages compared with the official code's modules.
VKDPS_STAGES = {'features': 'features', '3d network': '3d network', 'aggregation': 'context network',
                'cost volume': 'other', 'regression': 'other', 'transfers': 'other'}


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


class CheckFailed(Exception):
    """A depth that disagrees with vkdps's: no ratio is reported."""


def torch_device(device):
    """The torch device of a --torch-devices entry, and whether its depth is checked (not in TF32)."""
    return ('cuda', False) if device == 'cuda-tf32' else (device, True)


def set_tf32(enabled):
    """TF32 in cuDNN convolutions (PyTorch's default: on) and matrix products (default: off)."""
    torch.backends.cudnn.allow_tf32 = enabled
    torch.backends.cuda.matmul.allow_tf32 = enabled


def time_torch(model, K, poses, images, runs, device):
    if device == 'cuda-tf32':
        set_tf32(True)
        try:
            return time_torch(model, K, poses, images, runs, 'cuda')
        finally:
            set_tf32(False)
    model = model.to(device)
    ref = D.normalise_image(images[0]).to(device)
    srcs = torch.stack([D.normalise_image(im) for im in images[1:]]).to(device)
    Kt, Pt = torch.from_numpy(K), torch.from_numpy(poses)
    times, stages = [], []
    with torch.no_grad():
        for _ in range(runs):
            t0 = time.perf_counter()
            depth, _, _ = model(ref, srcs, Kt, Pt)
            if device != 'cpu':
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
            stages.append(getattr(model, 'last_stages', None))
    return times, depth.cpu().numpy(), stages


def median_stages(runs):
    """{stage: {'s': median seconds, 'gflop': ...}} over the steady runs (all but the first)."""
    steady = [r for r in runs[1:] if r]
    if not steady:
        return None
    return {k: {'s': float(np.median([r.get(k, {'s': 0.0})['s'] for r in steady])),
                'gflop': steady[-1].get(k, {'gflop': 0.0})['gflop']} for k in STAGES}


def onnx_profile_stages(profile_path):
    """Seconds per stage of the last run in an ONNX Runtime profile: each node's kernel time,
    by the official module that scopes its name (/m/dres0/..., /m/convs_12/...)."""
    with open(profile_path) as f:
        events = json.load(f)
    runs = [e for e in events if e.get('cat') == 'Session' and e.get('name') == 'model_run']
    if not runs:
        raise SystemExit('%s: no model_run in the ONNX Runtime profile' % profile_path)
    last = runs[-1]
    seconds = {k: 0.0 for k in STAGES}
    for e in events:
        if e.get('cat') != 'Node' or not e.get('name', '').endswith('_kernel_time'):
            continue
        if not last['ts'] <= e['ts'] <= last['ts'] + last['dur']:
            continue
        parts = e['name'].split('/')
        # The export numbers a module's later calls: /m/convs_12/..., /m/feature_extraction_1/...
        scope = re.sub(r'_\d+$', '', parts[2]) if len(parts) > 3 and parts[1] == 'm' else ''
        seconds[OFFICIAL_STAGES.get(scope.rstrip('0123456789'), 'other')] += e['dur'] * 1e-6
    return seconds


def relative_depth_error(actual, expected):
    """(median, max) of |a - e| / e; infinite unless both are finite, positive where expected, same shape."""
    a = np.asarray(actual, np.float64)
    e = np.asarray(expected, np.float64)
    if a.shape != e.shape or a.size == 0 or not (np.isfinite(a).all() and np.isfinite(e).all() and (e > 0).all()):
        return float('inf'), float('inf')
    rel = np.abs(a - e) / e
    return float(np.median(rel)), float(rel.max())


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


def check_depth(config, name, device, vk_depth, peer_depth, checked=True):
    """The peer's depth against vkdps's; raises CheckFailed (no ratio) unless the median relative
    error <= 1e-4. Unchecked (time only): the error is printed and returned, nothing more."""
    median_err, max_err = relative_depth_error(vk_depth, peer_depth)
    print('check: %s, vkdps vs %s (%s): depth median relative error %.3g, max %.3g%s'
          % (config, name, device, median_err, max_err, '' if checked else ' (not checked: time only)'))
    if checked and not median_err <= 1e-4:
        raise CheckFailed('%s: vkdps and the %s (%s) disagree on the depth (median relative error %.3g > 1e-4): '
                          'no ratio is reported' % (config, name, device, median_err))
    return median_err, max_err


def time_process(command, env=None):
    """Wall seconds of one whole process, which must succeed."""
    t0 = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t0


def state_dict_digest(state_dict):
    h = hashlib.sha256()
    for k in sorted(state_dict):
        h.update(k.encode())
        h.update(state_dict[k].detach().contiguous().float().numpy().tobytes())
    return h.hexdigest()[:16]


def time_onnxruntime(a, official, digest, config, work, Ks, poses, images, runs):
    """Exports the official model for this configuration (cached: tracing unrolls the label
    loops and takes minutes at 64 labels) and times it on ONNX Runtime's CPU provider through
    bench/time_onnxruntime.js. Returns the timing dict and the depth."""
    os.makedirs(a.onnx_cache, exist_ok=True)
    model_path = os.path.join(a.onnx_cache, 'official_%s_L%d_%s.onnx' % (config, a.labels, digest))
    ref = D.normalise_image(images[0]).float()
    srcs = torch.stack([D.normalise_image(im) for im in images[1:]]).float()
    if not os.path.isfile(model_path):
        print('onnx: exporting the official model for %s to %s (once; minutes at 64 labels)' % (config, model_path),
              flush=True)
        t0 = time.perf_counter()
        partial = model_path + '.partial'
        feeds = official.export_onnx(ref, srcs, torch.from_numpy(Ks), torch.from_numpy(poses), partial)
        os.replace(partial, model_path)
        print('onnx: exported in %.0f s' % (time.perf_counter() - t0))
    else:
        feeds = official.export_onnx_inputs(ref, srcs, torch.from_numpy(Ks), torch.from_numpy(poses))
    spec = {'model': model_path, 'threads': a.threads, 'runs': runs, 'output': 'depth',
            'output_file': os.path.join(work, config + '_onnx_depth.bin'), 'inputs': [],
            'profile_prefix': os.path.join(work, config + '_onnx_profile'), 'profile_runs': 2}
    for name, tensor in feeds:
        path = os.path.join(work, '%s_onnx_%s.bin' % (config, name))
        tensor.detach().numpy().astype('<f4').tofile(path)
        spec['inputs'].append({'name': name, 'dims': list(tensor.shape), 'file': path})
    spec_path = os.path.join(work, config + '_onnx.json')
    with open(spec_path, 'w') as f:
        json.dump(spec, f)
    out = subprocess.run(['node', os.path.join(ROOT, 'bench', 'time_onnxruntime.js'), a.onnxruntime, spec_path],
                         check=True, stdout=subprocess.PIPE, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    result['stages_s'] = onnx_profile_stages(result['profile'])
    H, W = images[0].shape[:2]
    depth = np.fromfile(spec['output_file'], '<f4').reshape(H, W)
    return result, depth


def print_stages(row):
    """Where each side spends its steady forward, stage by stage, against the official code's
    conv work (GFLOP counted in its modules): vkdps's device time per stage, the official code's
    wall time in its modules and ONNX Runtime's kernel time in the nodes those modules became."""
    official = next((p for p in row['peers'] if p['peer'] == 'official DPSNet' and p.get('stages')), None)
    if official is None:
        return
    onnx = next((p for p in row['peers'] if 'stages_s' in p), None)
    vk = {k: 0.0 for k in STAGES}
    for name, seconds in row['vkdps_stages_s'].items():
        vk[VKDPS_STAGES.get(name, 'other')] += seconds
    # vkdps's conv work per stage in the kernels it ran (Winograd counts its own multiplies),
    # as a share of the device's mul+add ceiling that vkdps-bench measured.
    algorithm_gflop = {k: 0.0 for k in STAGES}
    for name, work in row.get('vkdps_stage_work', {}).items():
        algorithm_gflop[VKDPS_STAGES.get(name, 'other')] += work['algorithm_gflop']
    ceiling = row.get('mul_add_ceiling_gflops', 0.0)

    def ceiling_share(stage, seconds):
        work = sum(algorithm_gflop.values()) if stage == 'total' else algorithm_gflop[stage]
        return '%7.0f%%' % (100 * work / seconds / ceiling) if ceiling and seconds and work else '%8s' % ''
    print('\n%s, steady forward by stage (vkdps: device time; official: wall time in its modules; '
          'ONNX Runtime: kernel time of their nodes)' % row['config'])
    print('%-16s %9s %9s %8s %8s %11s %8s %9s%s' % ('stage', 'conv GFLOP', 'vkdps s', 'GFLOP/s', 'vk ceil', 'official s',
                                                    'GFLOP/s', 'vk/offic',
                                                    '   ONNX RT s  GFLOP/s  vk/ORT' if onnx else ''))
    for k in STAGES + ('total',):
        if k == 'total':
            gflop = sum(official['stages'][s]['gflop'] for s in STAGES)
            v, o = sum(vk.values()), sum(official['stages'][s]['s'] for s in STAGES)
            x = sum(onnx['stages_s'].values()) if onnx else 0.0
        else:
            gflop, v, o = official['stages'][k]['gflop'], vk[k], official['stages'][k]['s']
            x = onnx['stages_s'][k] if onnx else 0.0

        def rate(seconds):
            return gflop / seconds if seconds > 0 and gflop > 0 else float('nan')
        line = '%-16s %9.1f %9.2f %8.1f %s %11.2f %8.1f %8.2fx' % (k, gflop, v, rate(v), ceiling_share(k, v), o, rate(o),
                                                                 v / o if o else 0)
        if onnx:
            line += '   %9.2f %8.1f %6.2fx' % (x, rate(x), v / x if x else 0)
        print(line)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--bench', default=os.path.join(ROOT, 'build', 'vkdps-bench'))
    ap.add_argument('--configs', default='320x240x2')
    ap.add_argument('--runs', type=int, default=3, help='forwards per side; the first is the cold run')
    ap.add_argument('--labels', type=int, default=64)
    ap.add_argument('--device', default='', help='vkdps device (index or name)')
    ap.add_argument('--threads', type=int, default=os.cpu_count())
    ap.add_argument('--official', default='', metavar='DIR',
                    help='a checkout of github.com/sunghoonim/DPSNet to time as the peer users run')
    ap.add_argument('--process-runs', type=int, default=2, metavar='N',
                    help='with --official: also time N whole processes a side, `vkdps run` against a script '
                         'around the official code (0: skip)')
    ap.add_argument('--onnxruntime', default=os.path.join(ROOT, 'peers', 'onnxruntime', 'node_modules',
                                                          'onnxruntime-node'), metavar='DIR',
                    help='with --official: the onnxruntime-node package to time the exported official model on '
                         '(skipped with a message when absent)')
    ap.add_argument('--onnx-cache', default=os.path.join(ROOT, 'peers', 'onnx_cache'), metavar='DIR',
                    help='where exported ONNX models are kept between runs')
    ap.add_argument('--ops', action='store_true', help='also run the per-op cases and show them against the ceiling')
    ap.add_argument('--checkpoint', default='', metavar='FILE',
                    help='a DPSNet checkpoint (.pth.tar, legacy or zip) for both sides, instead of random weights')
    ap.add_argument('--torch-devices', default='', metavar='LIST',
                    help='where the PyTorch peers run: cpu, cuda, cuda-tf32 (PyTorch\'s default TF32 convolutions, '
                         'time only), comma-separated (default: cpu, and cuda when available)')
    ap.add_argument('--no-reference-model', action='store_true',
                    help='skip our spec-written PyTorch model (the tests\' oracle, no speed peer)')
    ap.add_argument('--json', default='')
    a = ap.parse_args()
    if a.runs < 2:
        ap.error('--runs must be at least 2 (one cold run, then steady state)')
    if a.no_reference_model and not a.official:
        ap.error('--no-reference-model leaves no peer without --official')
    for config in a.configs.split(','):
        parts = config.split('x')
        if len(parts) != 3 or not all(p.isdigit() for p in parts) or int(parts[2]) < 2:
            ap.error('config %s: expected WIDTHxHEIGHTxVIEWS, VIEWS counting the reference (at least 2)' % config)
    torch.set_num_threads(a.threads)
    work = tempfile.mkdtemp(prefix='vkdps_compare_')
    devices = a.torch_devices.split(',') if a.torch_devices else ['cpu'] + (['cuda'] if torch.cuda.is_available()
                                                                           else [])
    for d in devices:
        if d not in ('cpu', 'cuda', 'cuda-tf32'):
            ap.error('--torch-devices: unknown device %r (cpu, cuda, cuda-tf32)' % d)
        if d != 'cpu' and not torch.cuda.is_available():
            ap.error('--torch-devices %s: PyTorch %s sees no CUDA device' % (d, torch.__version__))
    if any(d != 'cpu' for d in devices):
        set_tf32(False)  # float32 like vkdps; cuda-tf32 switches it on for its own runs
    report = {'torch': torch.__version__, 'threads': a.threads, 'labels': a.labels,
              'LP_NUM_THREADS': os.environ.get('LP_NUM_THREADS', ''), 'torch_devices': devices, 'configs': []}
    if torch.cuda.is_available():
        report['cuda_device'] = torch.cuda.get_device_name()
        report['torch_cuda'] = torch.version.cuda

    ceiling = {d: conv3d_ceiling(torch_device(d)[0]) for d in devices if d != 'cuda-tf32'}
    report['conv3d_ceiling_gflops'] = ceiling
    for d in ceiling:
        print('ceiling: PyTorch %s conv3d 32->32 on 16x60x80: %.1f GFLOP/s (%s)'
              % (torch.__version__, ceiling[d], d if d == 'cpu' else torch.cuda.get_device_name()))

    vkdps_cli = os.path.join(os.path.dirname(a.bench), 'vkdps')
    if a.checkpoint:
        ckpt = a.checkpoint
    else:
        ckpt = os.path.join(work, 'checkpoint.pth.tar')
        D.save_checkpoint(D.randomize_weights(D.DPSNet(a.labels, 0.5), seed=0), ckpt)
    report['checkpoint'] = ckpt
    weights = os.path.join(work, 'weights.vkdpsw')
    subprocess.run([vkdps_cli, 'convert', ckpt, '-o', weights], check=True, stdout=subprocess.DEVNULL)
    model = D.load_checkpoint(ckpt, a.labels, 0.5).float().eval()
    # (name, model, devices): the headline peer last, so its ratio closes the table.
    peers = [] if a.no_reference_model else [('reference model', model, devices)]
    official = None
    onnx_ok = False
    if a.official:
        state_dict = D.make_state_dict(model)
        official = OfficialDPSNet(a.official, a.labels, 0.5, state_dict)
        official.enable_stage_timing()
        peers.append(('official DPSNet', official, devices))
        onnx_ok = os.path.isfile(os.path.join(a.onnxruntime, 'package.json'))
        if not onnx_ok:
            print('onnx: skipped: no onnxruntime-node at %s (npm install --ignore-scripts onnxruntime-node '
                  'in peers/onnxruntime, or pass --onnxruntime DIR)' % a.onnxruntime)
    elif a.process_runs:
        print('process: skipped: the whole-process comparison needs --official')
    report['peers'] = [name for name, _, _ in peers]
    device_args = ['--device', a.device] if a.device else []

    if a.ops:
        ops_json = os.path.join(work, 'ops.json')
        subprocess.run([a.bench, '--no-e2e', '--labels', str(a.labels), '--json', ops_json] + device_args, check=True)
        with open(ops_json) as f:
            ops = json.load(f)['ops']
        base = next(iter(ceiling))
        print('\n%-32s %9s %12s' % ('op', 'GFLOP/s', 'of ' + base + ' ceiling'))
        for op in ops:
            if op['gflop'] > 0:
                print('%-32s %9.1f %11.1f%%' % (op['op'], op['gflops'], 100 * op['gflops'] / ceiling[base]))
        report['ops'] = ops

    rows = []
    try:
        run_configs(a, report, rows, peers, official, onnx_ok, work, weights, ckpt, vkdps_cli, device_args,
                    state_dict if official is not None else None)
    except (CheckFailed, subprocess.CalledProcessError) as e:
        report['error'] = str(e)
        print('compare_torch: %s' % e, file=sys.stderr)
        if a.json:
            with open(a.json, 'w') as f:
                json.dump(report, f, indent=1)
            print('wrote', a.json, '(with the error)')
        sys.exit(1)
    print_report(a, report, rows)


def run_configs(a, report, rows, peers, official, onnx_ok, work, weights, ckpt, vkdps_cli, device_args,
                state_dict):
    """Each configuration: vkdps-bench, then every peer on the same inputs, each checked; appends to rows
    and report['configs'] as it goes, so that a failure keeps what came before it."""
    for config in a.configs.split(','):
        W, H, V = (int(x) for x in config.split('x'))
        rng = np.random.default_rng(1)
        # One camera for every view: the DeMoN scene folder that vkdps-bench reads has one cam.txt.
        Ks, poses, images, _, _ = make_case.make_scene(rng, H, W, a.labels, 0.5, V - 1)
        scene = os.path.join(work, config)
        write_scene(scene, Ks[0], poses, images)
        out_json = os.path.join(work, config + '.json')
        out_depth = os.path.join(work, config + '_depth.npy')
        subprocess.run([a.bench, '--no-ops', '--e2e', config, '--e2e-runs', str(a.runs), '--labels', str(a.labels),
                        '--scene', scene, '--weights', weights, '--json', out_json, '--depth-out', out_depth]
                       + device_args, check=True)
        vk_depth = np.load(out_depth)
        with open(out_json) as f:
            bench = json.load(f)
        vk = bench['end_to_end'][0]
        row = {'config': config, 'vkdps_device': bench['device'], 'vkdps_driver': bench['driver'],
               'vkdps_median_s': vk['median_s'], 'vkdps_cold_s': vk['cold_s'], 'vkdps_stages_s': vk['stages_s'],
               'vkdps_stage_work': vk.get('stage_work', {}),
               'mul_add_ceiling_gflops': bench.get('mul_add_ceiling', {}).get('gflops', 0.0),
               'vkdps_bench': vk, 'peers': []}
        # In the report as soon as vkdps has run: a peer that fails then leaves the rows before it.
        rows.append(row)
        report['configs'].append(row)
        for name, peer, peer_devices in peers:
            for d in peer_devices:
                times, torch_depth, stage_runs = time_torch(peer, Ks, poses, images, a.runs, d)
                median_err, max_err = check_depth(config, name, 'PyTorch on ' + d, vk_depth, torch_depth,
                                                  checked=torch_device(d)[1])
                median_s = float(np.median(times[1:]))
                row['peers'].append({'peer': name, 'device': d, 'label': '%s, PyTorch %s %s, %d threads'
                                     % (name, torch.__version__, d, a.threads), 'median_s': median_s,
                                     'cold_s': times[0], 'runs_s': times, 'depth_median_rel_error': median_err,
                                     'depth_max_rel_error': max_err, 'ratio': vk['median_s'] / median_s,
                                     'stages': median_stages(stage_runs)})
        if onnx_ok:
            result, onnx_depth = time_onnxruntime(a, official, state_dict_digest(state_dict), config, work,
                                                  Ks, poses, images, a.runs)
            median_err, max_err = check_depth(config, 'official DPSNet on ONNX Runtime', 'cpu', vk_depth, onnx_depth)
            median_s = float(np.median(result['runs_s'][1:]))
            row['peers'].append({'peer': 'official DPSNet, ONNX Runtime', 'device': 'cpu',
                                 'label': 'official, ONNX Runtime %s cpu, %d threads' % (result['version'], a.threads),
                                 'median_s': median_s, 'cold_s': result['runs_s'][0], 'runs_s': result['runs_s'],
                                 'session_s': result['session_s'], 'stages_s': result['stages_s'],
                                 'depth_median_rel_error': median_err,
                                 'depth_max_rel_error': max_err, 'ratio': vk['median_s'] / median_s})
        if official is not None and a.process_runs > 0:
            # Whole processes, alternating the two sides so that drift in the machine's speed hits both.
            vk_out = os.path.join(work, config + '_run')
            official_out = os.path.join(work, config + '_official.npy')
            vk_cmd = [vkdps_cli, 'run', scene, '-o', vk_out, '--weights', weights, '--labels', str(a.labels),
                      '--min-depth', '0.5', '--quiet'] + (['--device', a.device] if a.device else [])
            official_cmd = [sys.executable, os.path.join(ROOT, 'bench', 'official_process.py'), a.official, scene,
                            ckpt, official_out, '--labels', str(a.labels), '--threads', str(a.threads)]
            vk_times, official_times = [], []
            for _ in range(a.process_runs):
                vk_times.append(time_process(vk_cmd))
                official_times.append(time_process(official_cmd))
            # `vkdps run` writes 0 where no source view sees the pixel (docs/dpsnet.md); the rest must agree.
            run_depth = np.load(os.path.join(vk_out, 'depth.npy'))
            seen = run_depth > 0
            print('check: %s, `vkdps run` gave depth to %.1f%% of the pixels' % (config, 100 * seen.mean()))
            check_depth(config, '`vkdps run`', 'whole process', vk_depth[seen] if seen.any() else vk_depth,
                        run_depth[seen])
            check_depth(config, 'official script', 'whole process', vk_depth, np.load(official_out))
            row['process'] = {'vkdps_run_s': vk_times, 'official_s': official_times,
                              'ratio': float(np.median(vk_times)) / float(np.median(official_times))}


def print_report(a, report, rows):
    print('\n%-12s %-34s %9s %7s  %-50s %7s %7s %10s' % ('config', 'vkdps device', 'vkdps s', 'cold s', 'peer',
                                                         'peer s', 'cold s', 'vkdps/peer'))
    for r in rows:
        for p in r['peers']:
            print('%-12s %-34s %9.2f %7.2f  %-50s %7.2f %7.2f %9.2fx%s'
                  % (r['config'], r['vkdps_device'][:34], r['vkdps_median_s'], r['vkdps_cold_s'], p['label'],
                     p['median_s'], p['cold_s'], p['ratio'],
                     '  (session creation %.2f s)' % p['session_s'] if 'session_s' in p else ''))
    if any('process' in r for r in rows):
        print('\n%-12s %-28s %-28s %10s' % ('config', '`vkdps run` process s', 'official script process s',
                                           'vkdps/peer'))
        for r in rows:
            if 'process' in r:
                q = r['process']
                print('%-12s %-28s %-28s %9.2fx' % (r['config'], ' '.join('%.2f' % t for t in q['vkdps_run_s']),
                                                   ' '.join('%.2f' % t for t in q['official_s']), q['ratio']))
    for r in rows:
        print_stages(r)
    if a.json:
        with open(a.json, 'w') as f:
            json.dump(report, f, indent=1)
        print('wrote', a.json)


if __name__ == '__main__':
    main()
