#!/usr/bin/python3
"""Write a DPSNet test case: random checkpoint, synthetic views, reference outputs.

    /usr/bin/python3 tests/reference/make_case.py --height 128 --width 160 \
        --labels 16 --views 1 --min-depth 0.5 --seed 0 --out /tmp/case \
        [--module-prefix] [--zip] [--drop-num-batches-tracked] [--float32] \
        [--per-view-intrinsics] [--intermediates] [--threads 2]

Files written to --out:
  checkpoint.pth.tar  {'state_dict', 'epoch': 0}; official key names; float32 weights;
                      legacy (pre-1.6, non-zip) torch.save format unless --zip
  ref.npy, src{j}.npy uint8 H x W x 3 RGB (j = 0..N-1)
  K.npy               float64 3x3 full-resolution intrinsics of the reference
  Ks.npy              float64 (N+1) x 3 x 3 intrinsics per view, reference first
                      (all equal to K unless --per-view-intrinsics)
  poses.npy           float64 (N+1) x 3 x 4 world-to-camera, reference first
  depth.npy           float32 H x W   depth from the refined cost (model output)
  cost.npy            float32 L x H4 x W4 initial cost (mean over views)
  refined.npy         float32 L x H4 x W4 refined cost
  gt_depth.npy        float32 H x W   true z-depth of the synthetic scene (reference)
  meta.json           all parameters and a few statistics
  with --intermediates also: ref_feat.npy / src{j}_feat.npy (32 x H4 x W4) and
                      depth_from_cost.npy (H x W).

The reference is computed in float64 (the float32 checkpoint weights, converted
exactly with model.double(), on float64-normalised images), so it is exact up to
~1e-12 relative; only the final cast to float32 rounds.  --float32 computes in
float32 instead (faster; recorded in meta.json).

The scene is a slanted textured background plane plus a textured sphere in
front, with a smooth 3-D solid texture (sum of random low-frequency sinusoids),
rendered by ray casting into every camera, so the views are geometrically
consistent and the plane-sweep warps matter.  Scene depths lie in the swept
range [L*dmin/(L-1), L*dmin].
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import dpsnet_torch as D  # noqa: E402


def rotation(axis, angle):
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def make_scene(rng, H, W, L, dmin, views, per_view_intrinsics=False):
    f = 0.8 * W * rng.uniform(0.95, 1.05)
    K = np.array([[f, 0, (W - 1) / 2 + rng.uniform(-2, 2)],
                  [0, f * rng.uniform(0.98, 1.02), (H - 1) / 2 + rng.uniform(-2, 2)],
                  [0, 0, 1]], np.float64)
    Ks = [K]
    for j in range(views):
        Kj = K.copy()
        if per_view_intrinsics:
            # another camera per source: focal lengths 10-20% apart, principal point moved by pixels
            zoom = rng.uniform(1.1, 1.2) * (1 if j % 2 == 0 else 1 / 1.3)
            Kj[0, 0] *= zoom
            Kj[1, 1] *= zoom * rng.uniform(0.98, 1.02)
            Kj[0, 2] += rng.uniform(-6, 6)
            Kj[1, 2] += rng.uniform(-6, 6)
        Ks.append(Kj)
    Ks = np.stack(Ks)
    s = dmin / 0.5          # scene scale follows dmin (dmin=0.5: depths ~1.2-4 m)
    dmax = L * dmin
    # reference pose: small random rotation and translation
    R0 = rotation(rng.normal(size=3), math.radians(rng.uniform(1, 3)))
    t0 = rng.normal(size=3) * 0.05 * s
    poses = [np.hstack([R0, t0[:, None]])]
    for j in range(views):
        Rr = rotation(rng.normal(size=3), math.radians(rng.uniform(2, 5)))
        dirn = rng.normal(size=3)
        dirn[2] *= 0.3                       # mostly sideways motion
        dirn /= np.linalg.norm(dirn)
        tr = dirn * rng.uniform(0.1, 0.3) * s
        # source = relative (Rr, tr) applied after the reference: P_j = T_rel * P_ref
        Rj = Rr @ R0
        tj = Rr @ t0 + tr
        poses.append(np.hstack([Rj, tj[:, None]]))
    poses = np.stack(poses)

    # scene in reference-camera coordinates, converted to world
    def ref_to_world(Xc):
        return R0.T @ (Xc - t0)
    zb = min(3.2 * s, 0.8 * dmax)
    n_c = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), -1.0])
    n_c /= np.linalg.norm(n_c)              # plane normal (camera frame), facing the camera
    p_c = np.array([0, 0, zb])
    n_w = R0.T @ n_c
    h_w = n_w @ ref_to_world(p_c)
    sph_c = np.array([rng.uniform(-0.2, 0.2) * zb * W / f * 0.6,
                      rng.uniform(-0.2, 0.2) * zb * H / f * 0.6, 0.55 * zb])
    sph_w = ref_to_world(sph_c)
    sph_r = 0.12 * zb * min(H, W) / f
    # solid texture: wavelengths between ~8 and ~60 reference pixels at the plane
    px_per_m = f / zb
    nfreq = 24
    dirs = rng.normal(size=(nfreq, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    wl = np.exp(rng.uniform(math.log(8), math.log(60), nfreq)) / px_per_m
    freqs = dirs / wl[:, None]
    phase = rng.uniform(0, 2 * math.pi, (3, nfreq))
    amp = rng.uniform(0.3, 1.0, (3, nfreq)) * (wl / wl.max())[None] ** 0.3

    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    pix = np.stack([xs.ravel(), ys.ravel(), np.ones(H * W)])
    images, gt = [], None
    for c, P in enumerate(poses):
        R, t = P[:, :3], P[:, 3]
        C = -R.T @ t
        d = R.T @ (np.linalg.inv(Ks[c]) @ pix)                     # 3 x HW, world ray directions (z_cam = 1)
        # plane
        s_pl = (h_w - n_w @ C) / (n_w @ d)
        s_pl = np.where(s_pl > 0, s_pl, np.inf)
        # sphere
        oc = C - sph_w
        a = np.sum(d * d, 0)
        b = 2 * (oc @ d)
        cc = oc @ oc - sph_r ** 2
        disc = b * b - 4 * a * cc
        s_sp = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
        s_sp = np.where(s_sp > 0, s_sp, np.inf)
        s_hit = np.minimum(s_pl, s_sp)
        X = C[:, None] + d * s_hit[None]
        arg = 2 * math.pi * (freqs @ X)            # nfreq x HW
        img = np.empty((3, H * W))
        for ch in range(3):
            v = np.sum(amp[ch][:, None] * np.sin(arg + phase[ch][:, None]), 0)
            img[ch] = v / np.sum(amp[ch]) * 2.2
        # a little colour mixing + sphere tint
        img = 0.75 * img + 0.25 * img.mean(0, keepdims=True)
        img = img + np.where(s_sp < s_pl, 0.15, 0.0)[None] * np.array([[1], [-0.5], [0.2]])
        img = np.clip(127.5 + 100.0 * img, 0, 255)
        images.append(np.round(img.T.reshape(H, W, 3)).astype(np.uint8))
        if c == 0:
            gt = s_hit.reshape(H, W)               # z-depth since the ray has z_cam = 1
    scene = {'plane_depth_at_centre': zb, 'sphere_centre_ref_cam': sph_c.tolist(),
             'sphere_radius': sph_r, 'texture_wavelength_px': [8, 60]}
    return Ks, poses, images, gt.astype(np.float32), scene


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--height', type=int, required=True)
    ap.add_argument('--width', type=int, required=True)
    ap.add_argument('--labels', type=int, default=64)
    ap.add_argument('--views', type=int, default=1)
    ap.add_argument('--min-depth', type=float, default=0.5)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', required=True)
    ap.add_argument('--module-prefix', action='store_true', help="prefix keys with 'module.'")
    ap.add_argument('--zip', action='store_true', help='zip (>=1.6) torch.save format')
    ap.add_argument('--drop-num-batches-tracked', action='store_true')
    ap.add_argument('--per-view-intrinsics', action='store_true',
                    help='give every source view its own camera (focal length and principal point)')
    ap.add_argument('--float32', action='store_true', help='compute the reference in float32')
    ap.add_argument('--intermediates', action='store_true', help='also write features')
    ap.add_argument('--threads', type=int, default=2)
    a = ap.parse_args(argv)
    if a.height < D.MIN_SIZE or a.width < D.MIN_SIZE:
        ap.error('height and width must be >= %d' % D.MIN_SIZE)
    if a.views < 1 or a.labels < 2 or a.min_depth <= 0:
        ap.error('need views >= 1, labels >= 2, min-depth > 0')
    torch.set_num_threads(a.threads)
    t_start = time.time()
    os.makedirs(a.out, exist_ok=True)
    H, W, L, N = a.height, a.width, a.labels, a.views

    rng = np.random.default_rng(a.seed)
    Ks, poses, images, gt, scene = make_scene(rng, H, W, L, a.min_depth, N, a.per_view_intrinsics)
    np.save(os.path.join(a.out, 'K.npy'), Ks[0])
    np.save(os.path.join(a.out, 'Ks.npy'), Ks)
    np.save(os.path.join(a.out, 'poses.npy'), poses)
    np.save(os.path.join(a.out, 'ref.npy'), images[0])
    for j in range(N):
        np.save(os.path.join(a.out, 'src%d.npy' % j), images[j + 1])
    np.save(os.path.join(a.out, 'gt_depth.npy'), gt)

    model = D.randomize_weights(D.DPSNet(L, a.min_depth), seed=a.seed)
    ckpt = os.path.join(a.out, 'checkpoint.pth.tar')
    D.save_checkpoint(model, ckpt, zip_format=a.zip, module_prefix=a.module_prefix,
                      drop_num_batches_tracked=a.drop_num_batches_tracked)
    # compute from what was saved, so the outputs match the file exactly
    model = D.load_checkpoint(ckpt, L, a.min_depth)
    dt = torch.float32 if a.float32 else torch.float64
    model = model.to(dt)

    ref = D.normalise_image(images[0])
    srcs = torch.stack([D.normalise_image(im) for im in images[1:]])
    stats = {}
    t0 = time.time()
    with torch.no_grad():
        depth, cost, refined = model(ref, srcs, torch.from_numpy(Ks), torch.from_numpy(poses),
                                     stats=stats)
    t_fwd = time.time() - t0
    np.save(os.path.join(a.out, 'depth.npy'), depth.numpy().astype(np.float32))
    np.save(os.path.join(a.out, 'cost.npy'), cost.numpy().astype(np.float32))
    np.save(os.path.join(a.out, 'refined.npy'), refined.numpy().astype(np.float32))
    if a.intermediates:
        f = stats['feature'].numpy().astype(np.float32)
        np.save(os.path.join(a.out, 'ref_feat.npy'), f[0])
        for j in range(N):
            np.save(os.path.join(a.out, 'src%d_feat.npy' % j), f[j + 1])
        np.save(os.path.join(a.out, 'depth_from_cost.npy'),
                stats['depth_from_cost'].numpy().astype(np.float32))

    report = D.describe(stats, depth, cost, refined, L, a.min_depth)
    e = L * a.min_depth / depth.double()
    H4, W4 = cost.shape[1:]
    meta = {
        'height': H, 'width': W, 'labels': L, 'views': N, 'min_depth': a.min_depth,
        'seed': a.seed, 'feature_height': H4, 'feature_width': W4,
        'module_prefix': a.module_prefix, 'zip': a.zip,
        'num_batches_tracked': not a.drop_num_batches_tracked,
        'per_view_intrinsics': a.per_view_intrinsics,
        'reference_dtype': 'float32' if a.float32 else 'float64',
        'normalisation': '(v/255-0.5)/0.5, RGB',
        'poses': 'world-to-camera 3x4, index 0 = reference; relative T_j = P_j inv(P_ref)',
        'plane_depths': D.plane_depths(L, a.min_depth),   # label i: L*dmin/(i+1e-16)
        'parameters': D.count_parameters(model),
        'files': sorted(os.listdir(a.out)) + ['meta.json'],
        'scene': scene,
        'stats': {
            'depth_min': float(depth.min()), 'depth_max': float(depth.max()),
            'depth_median': float(depth.median()),
            'expected_label_min': float(e.min()), 'expected_label_max': float(e.max()),
            'expected_label_mean': float(e.mean()),
            'cost_min': float(cost.min()), 'cost_max': float(cost.max()),
            'refined_min': float(refined.min()), 'refined_max': float(refined.max()),
            'feature_std': float(stats['feature'].std()),
        },
        'forward_seconds': round(t_fwd, 3), 'threads': a.threads,
    }
    meta['files'] = sorted(set(meta['files']))
    with open(os.path.join(a.out, 'meta.json'), 'w') as fh:
        json.dump(meta, fh, indent=1)
    print(report)
    print('H4 x W4 = %d x %d; forward %.2fs, total %.2fs -> %s'
          % (H4, W4, t_fwd, time.time() - t_start, a.out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
