"""The official DPSNet code (github.com/sunghoonim/DPSNet) as a benchmark peer.

The user clones it into a folder; its models/ and inverse_warp.py are imported from there at
run time and never copied into this repository. Two shims let the official code run on a current
PyTorch: .cuda() moves a tensor to the device the model was put on with .to() (the CPU unless
it was moved: the code calls .cuda() on the tensors it makes inside its forward), and
grid_sample gets align_corners=True, the behaviour of the PyTorch 0.4 it was trained with. For the ONNX export
only, cam2pixel's out-of-image test is written with logical_or and where instead of adding two
bool tensors and masked assignment, which ONNX rejects; it computes the same coordinates.
"""

import os
import sys
import time

import torch
import torch.nn.functional as F


# Where the official code's .cuda() calls put their tensors: the device of the last
# OfficialDPSNet.to() (one model at a time runs in a process here).
_DEVICE = [torch.device('cpu')]


def _load_official_modules(directory):
    if not os.path.isfile(os.path.join(directory, 'inverse_warp.py')) or \
            not os.path.isfile(os.path.join(directory, 'models', 'PSNet.py')):
        raise SystemExit('%s is not a checkout of the official DPSNet code '
                         '(it needs models/PSNet.py and inverse_warp.py)' % directory)
    torch.Tensor.cuda = lambda self, *args, **kwargs: self.to(_DEVICE[0])
    grid_sample = F.grid_sample

    def grid_sample_04(input, grid, mode='bilinear', padding_mode='zeros', align_corners=None):
        return grid_sample(input, grid, mode=mode, padding_mode=padding_mode, align_corners=True)
    F.grid_sample = grid_sample_04
    if not hasattr(F, 'upsample'):  # deprecated since PyTorch 0.4.1; the code upsamples with it
        F.upsample = F.interpolate
    sys.path.insert(0, os.path.abspath(directory))
    from models import PSNet  # noqa: E402  (the official code)
    import inverse_warp  # noqa: E402
    return PSNet, inverse_warp


def _cam2pixel_for_onnx(cam_coords, proj_c2p_rot, proj_c2p_tr, padding_mode):
    b, _, h, w = cam_coords.size()
    pcoords = proj_c2p_rot.bmm(cam_coords.view(b, 3, -1)) + proj_c2p_tr
    X, Y, Z = pcoords[:, 0], pcoords[:, 1], pcoords[:, 2].clamp(min=1e-3)
    X_norm = 2 * (X / Z) / (w - 1) - 1
    Y_norm = 2 * (Y / Z) / (h - 1) - 1
    outside = torch.full_like(X_norm, 2.0)
    X_norm = torch.where(torch.logical_or(X_norm > 1, X_norm < -1), outside, X_norm)
    Y_norm = torch.where(torch.logical_or(Y_norm > 1, Y_norm < -1), outside, Y_norm)
    return torch.stack([X_norm, Y_norm], dim=2).view(b, h, w, 2)


def official_inputs(ref, srcs, Ks, poses):
    """The official forward's arguments from (ref 3xHxW, srcs Nx3xHxW, K(s), world-to-camera poses):
    ref [1,3,H,W], targets [[1,3,H,W]...], target-to-source [R | t] per source, K, K^-1."""
    K = torch.as_tensor(Ks).float()
    K = (K[0] if K.dim() == 3 else K).unsqueeze(0)
    P = torch.as_tensor(poses).float()

    def to4(M):
        out = torch.eye(4)
        out[:3, :4] = M
        return out
    rel = torch.stack([(to4(P[j]) @ torch.inverse(to4(P[0])))[:3, :] for j in range(1, P.shape[0])])
    targets = [srcs[j].float().unsqueeze(0) for j in range(srcs.shape[0])]
    return ref.float().unsqueeze(0), targets, rel.unsqueeze(0), K, torch.inverse(K)


# The official modules (named children of PSNet, trailing digits dropped) in each stage that
# bench/compare_torch.py compares; the same names scope the nodes of the ONNX export.
OFFICIAL_STAGES = {'feature_extraction': 'features', 'dres': '3d network', 'classify': '3d network',
                   'convs': 'context network'}
STAGES = ('features', '3d network', 'context network', 'other')


class OfficialDPSNet:
    """The official PSNet from a user's checkout, callable like dpsnet_torch.DPSNet (ref, srcs, Ks, poses)."""

    def __init__(self, directory, nlabel, mindepth, state_dict):
        PSNet, self._inverse_warp = _load_official_modules(directory)
        self.model = PSNet(nlabel, mindepth)
        self.model.load_state_dict(state_dict)
        self.model.eval()
        self.device = torch.device('cpu')

    def enable_stage_timing(self):
        """After this, each call leaves in self.last_stages the seconds and the conv GFLOP of the
        stages bench/compare_torch.py compares (STAGES, keyed by the official module that runs
        them); 'other' is the rest of the forward: the warps and the cost volume's copies, the
        upsampling, softmax and regression."""
        self._stage = None
        self._acc = {}

        def enter(stage):
            def hook(module, inputs):
                self._stage = stage
                self._t0 = time.perf_counter()
            return hook

        def leave(stage):
            def hook(module, inputs, output):
                seconds, gflop = self._acc.get(stage, (0.0, 0.0))
                self._acc[stage] = (seconds + time.perf_counter() - self._t0, gflop)
                self._stage = None
            return hook

        def count_flop(module, inputs, output):
            # 2 x (multiply-adds) per output element: in-channels x kernel taps.
            taps = module.in_channels // module.groups
            for k in module.kernel_size:
                taps *= k
            stage = self._stage or 'other'
            seconds, gflop = self._acc.get(stage, (0.0, 0.0))
            self._acc[stage] = (seconds, gflop + 2e-9 * output.numel() * taps)

        for name, module in self.model.named_children():
            stage = OFFICIAL_STAGES.get(name.rstrip('0123456789'))
            if stage:
                module.register_forward_pre_hook(enter(stage))
                module.register_forward_hook(leave(stage))
        for module in self.model.modules():
            if isinstance(module, (torch.nn.Conv2d, torch.nn.Conv3d)):
                module.register_forward_hook(count_flop)
        self.last_stages = None

    def to(self, device):
        """Moves the model, and where its .cuda() calls put tensors, to device ('cpu', 'cuda')."""
        self.device = torch.device(device)
        _DEVICE[0] = self.device
        self.model.to(self.device)
        return self

    def __call__(self, ref, srcs, Ks, poses):
        # The stage hooks read the host clock: on a GPU they would time kernel launches.
        timing = hasattr(self, '_acc') and self.device.type == 'cpu'
        if timing:
            self._acc = {}
            t0 = time.perf_counter()
        ref4, targets, rel, K, Kinv = official_inputs(ref, srcs, Ks, poses)
        depth = self.model(ref4.to(self.device), [t.to(self.device) for t in targets], rel.to(self.device),
                           K.to(self.device), Kinv.to(self.device))
        if timing:
            total = time.perf_counter() - t0
            seconds, gflop = self._acc.get('other', (0.0, 0.0))
            self._acc['other'] = (total - sum(s for k, (s, _) in self._acc.items() if k != 'other'), gflop)
            self.last_stages = {k: {'s': s, 'gflop': g} for k, (s, g) in self._acc.items()}
        else:
            self.last_stages = None
        return depth[0, 0], None, None

    @staticmethod
    def export_onnx_inputs(ref, srcs, Ks, poses):
        """(name, tensor) of each input of the exported model, in order."""
        ref4, targets, rel, K, Kinv = official_inputs(ref, srcs, Ks, poses)
        names = ['ref'] + ['src%d' % j for j in range(len(targets))] + ['pose', 'K', 'Kinv']
        return list(zip(names, [ref4, *targets, rel, K, Kinv]))

    def export_onnx(self, ref, srcs, Ks, poses, path):
        """Traces the forward for these shapes (the label and view loops unrolled) into ONNX
        opset 16 (GridSample) at path. Returns export_onnx_inputs."""
        feeds = self.export_onnx_inputs(ref, srcs, Ks, poses)
        model = self.model

        class Flat(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.m = model

            def forward(self, ref, *rest):
                return self.m(ref, list(rest[:-3]), *rest[-3:])
        cam2pixel = self._inverse_warp.cam2pixel
        self._inverse_warp.cam2pixel = _cam2pixel_for_onnx
        try:
            with torch.no_grad():
                torch.onnx.export(Flat(), tuple(t for _, t in feeds), path, opset_version=16,
                                  input_names=[n for n, _ in feeds], output_names=['depth'])
        finally:
            self._inverse_warp.cam2pixel = cam2pixel
        return feeds
