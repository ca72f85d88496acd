"""A leaner, equal-valued form of the DCNN for fast inference (ONNX Runtime and torch alike).

The DCNN (classifiers/dcnn.py) computes head(features(asinh((x - mean) / std))). Three
rewrites of that network cut the time most (bench/bench_inference.py measures each form):
- the input transform runs in numpy: one vectorised arcsinh pass in place of the eight
  elementwise kernels the exported formula costs ONNX Runtime (its Log and Sign are slow),
  writing the zero-padded input straight into the layout the first convolution wants;
- the first, strided convolution (kernel K, stride S) becomes a stride-1 convolution over
  F times more channels (space-to-depth: channel c*F + r holds samples r, r + F, ...), which
  avoids the im2col of a strided kernel; with F = 2S it computes the two inputs of each
  window of the max pool that follows (ReLU, MaxPool(2, 2)) side by side as two groups of
  channels, and a max of the two groups replaces the pool ("phase-pooled"): twice the
  output channels fill ONNX Runtime's 16-wide blocks on this CPU, and the pool is gone;
- every BatchNorm is folded into the convolution before it; for ONNX Runtime the
  convolutions run as 2-D ones over a height of 1 (`planar`), for which it has blocked
  (NCHWc) kernels.
The head (everything after `features`) is kept as it is, so the number and layout of the
outputs are whatever the module says. A module this does not recognise raises NotLowerable
with the reason, and the caller exports the module unchanged.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from fault_monitor.classifiers.dcnn import DCNN

LOWERING_VERSION = "3"   # part of the cache key: bump when the lean form changes


class NotLowerable(ValueError):
    """The module's structure is not the one this lowering knows; the reason says where."""


@dataclass(frozen=True)
class FrontEnd:
    """(x - mean) / std, asinh, zero padding and space-to-depth of a (B, C, N) batch, in numpy.

    The raw samples are first scattered into the folded layout (B, C, S, Z), where
    [b, c, s, t] holds padded sample t*S + s, then normalised and compressed in place: scale
    and shift are stored in that layout, zero at the padding, so the padding stays zero
    (asinh(0) = 0) and every pass over the data is contiguous.
    """

    scale: np.ndarray                                   # (1, C, S, Z) float32: 1 / std, 0 in the padding
    shift: np.ndarray                                   # (1, C, S, Z) float32: -mean / std, 0 in the padding
    compress: bool
    copies: tuple[tuple[int, int, int, int], ...]       # (s, first t, first sample, count) per phase s

    @classmethod
    def build(cls, mean: np.ndarray, std: np.ndarray, compress: bool, window: int, pad_left: int, stride: int,
              blocks: int) -> "FrontEnd":
        copies = []
        for s in range(stride):
            first = max(0, -((s - pad_left) // stride))     # first t whose sample t*S + s - pad_left >= 0
            sample = first * stride + s - pad_left
            count = max(0, min(blocks - first, (window - 1 - sample) // stride + 1))
            copies.append((s, first, sample, count))
        front = cls(np.zeros((1, len(std), stride, blocks), np.float32), np.zeros((1, len(std), stride, blocks),
                    np.float32), compress, tuple(copies))
        front.scatter(np.broadcast_to((1.0 / std)[None, :, None], (1, len(std), window)), front.scale)
        front.scatter(np.broadcast_to((-mean / std)[None, :, None], (1, len(std), window)), front.shift)
        return front

    def scatter(self, x: np.ndarray, out: np.ndarray) -> None:
        step = out.shape[2]
        for s, first, sample, count in self.copies:
            if count:
                out[:, :, s, first: first + count] = x[:, :, sample: sample + (count - 1) * step + 1: step]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """(B, C, N) -> (B, C*S, Z) float32, contiguous."""
        _, channels, stride, blocks = self.scale.shape
        folded = np.zeros((x.shape[0], channels, stride, blocks), dtype=np.float32)
        self.scatter(x, folded)
        folded *= self.scale
        folded += self.shift
        if self.compress:
            np.arcsinh(folded, out=folded)
        return folded.reshape(x.shape[0], channels * stride, blocks)


class LeanNetwork(nn.Module):
    """The DCNN after its input transform: BatchNorm folded into the convolutions, then the module's own head.

    planar: the same layers as 2-D ones over a height of 1, what ONNX Runtime runs fastest; torch
    runs the 1-D ones faster (its 2-D max pool over a height of 1 is several times slower).
    """

    def __init__(self, features: nn.Sequential, head: nn.Module, planar: bool = False) -> None:
        super().__init__()
        self.features = features
        self.head = head
        self.planar = planar

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Map the front end's (B, C*S, Z) output to the module's logits."""
        if self.planar:
            return self.head(self.features(z.unsqueeze(2)).squeeze(2))
        return self.head(self.features(z))

    def as_planar(self) -> "LeanNetwork":
        layers = [_planar(layer) for layer in self.features]
        return LeanNetwork(nn.Sequential(*layers), self.head, planar=True).eval().requires_grad_(False)


def _planar(layer: nn.Module) -> nn.Module:
    if isinstance(layer, nn.Conv1d):
        conv = nn.Conv2d(layer.in_channels, layer.out_channels, (1, layer.kernel_size[0]),
                         stride=(1, layer.stride[0]), padding=(0, layer.padding[0]))
        conv.weight.data = layer.weight.detach()[:, :, None, :].clone()
        conv.bias.data = layer.bias.detach().clone()
        return conv
    if isinstance(layer, nn.MaxPool1d):
        k, s, p = (v[0] if isinstance(v, tuple) else v for v in (layer.kernel_size, layer.stride, layer.padding))
        return nn.MaxPool2d((1, k), (1, s), (0, p), ceil_mode=layer.ceil_mode)
    return layer


@dataclass
class Lowered:
    front: FrontEnd
    network: LeanNetwork     # 1-D, for torch
    planar: LeanNetwork      # 2-D, for export
    summary: str


def _folded(conv: nn.Conv1d, bn: nn.BatchNorm1d | None) -> tuple[torch.Tensor, torch.Tensor]:
    weight = conv.weight.detach().double()
    bias = conv.bias.detach().double() if conv.bias is not None else torch.zeros(conv.out_channels, dtype=torch.float64)
    if bn is not None:
        if not bn.track_running_stats or bn.running_mean is None:
            raise NotLowerable("a BatchNorm without running statistics")
        gain = (bn.weight.detach().double() if bn.affine else 1.0) / torch.sqrt(bn.running_var.double() + bn.eps)
        beta = bn.bias.detach().double() if bn.affine else 0.0
        weight = weight * gain[:, None, None]
        bias = (bias - bn.running_mean.double()) * gain + beta
    return weight, bias


def _check_conv(conv: nn.Conv1d) -> None:
    if conv.groups != 1 or conv.dilation != (1,) or conv.padding_mode != "zeros" or isinstance(conv.padding, str):
        raise NotLowerable(f"a convolution with groups/dilation/padding mode this lowering does not fold: {conv}")


def _conv1d(weight: torch.Tensor, bias: torch.Tensor, padding: int, stride: int = 1) -> nn.Conv1d:
    out_channels, in_channels, kernel = weight.shape
    conv = nn.Conv1d(in_channels, out_channels, kernel, stride=stride, padding=padding)
    conv.weight.data = weight.float().contiguous()
    conv.bias.data = bias.float()
    return conv


class PhaseMax(nn.Module):
    """Max over `phases` equal groups of channels.

    A max pool of kernel = stride = phases whose inputs the phase-pooled first convolution
    computed side by side as channels.
    """

    def __init__(self, phases: int, group: int) -> None:
        super().__init__()
        self.phases, self.group = phases, group   # constants, so the exported graph slices without Shape ops

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        g = self.group
        out = y[:, :g]
        for p in range(1, self.phases):
            out = torch.maximum(out, y[:, p * g: (p + 1) * g])
        return out


def _pooled_phases(conv: nn.Conv1d, window: int, after: list[nn.Module]) -> int:
    """Return the phases P the first max pool allows (1: no phase pooling).

    P when the first convolution is followed by ReLU and a max pool of kernel = stride = P
    that covers every output position.
    """
    if len(after) < 2 or not isinstance(after[0], nn.ReLU) or not isinstance(after[1], nn.MaxPool1d):
        return 1
    pool = after[1]
    kernel, stride, padding = (v[0] if isinstance(v, tuple) else v
                               for v in (pool.kernel_size, pool.stride, pool.padding))
    length = (window + 2 * conv.padding[0] - conv.kernel_size[0]) // conv.stride[0] + 1
    if kernel != stride or kernel < 2 or padding or pool.dilation not in (1, (1,)) or pool.return_indices:
        return 1
    return kernel if not pool.ceil_mode or length % kernel == 0 else 1


def _first_block(conv: nn.Conv1d, bn: nn.BatchNorm1d | None, window: int, form: str,
                 phases: int) -> tuple[list[nn.Module], int, int]:
    """Lower the first convolution onto the front end's input: (layers, fold F, positions Z).

    "strided": the convolution as it is (F = 1). "space-to-depth": F = S, a stride-1 convolution of
    ceil(K / S) taps over C*S channels. "phase-pooled" (phases P > 1): F = P*S, P output positions
    per folded position as P groups of channels, then PhaseMax in place of the max pool.
    """
    _check_conv(conv)
    weight, bias = _folded(conv, bn)
    (kernel,), (stride,), (padding,) = conv.kernel_size, conv.stride, conv.padding
    length = (window + 2 * padding - kernel) // stride + 1   # output positions, as torch computes them
    if form == "strided":
        return [_conv1d(weight, bias, 0, stride)], 1, window + 2 * padding
    phases = phases if form == "phase-pooled" else 1
    fold = phases * stride
    taps = math.ceil(((phases - 1) * stride + kernel) / fold)
    out_channels, in_channels, _ = weight.shape
    groups = []
    for p in range(phases):   # group p: output position P*t + p, i.e. the kernel shifted by p*S samples
        shifted = weight.new_zeros(out_channels, in_channels, taps * fold)
        shifted[:, :, p * stride: p * stride + kernel] = weight
        # folded[o, c*F + r, j] = shifted[o, c, j*F + r]
        groups.append(shifted.view(out_channels, in_channels, taps, fold).permute(0, 1, 3, 2))
    folded = torch.cat(groups).reshape(phases * out_channels, in_channels * fold, taps)
    layers: list[nn.Module] = [_conv1d(folded, bias.repeat(phases), 0)]
    if phases > 1:
        layers += [nn.ReLU(), PhaseMax(phases, out_channels)]
    return layers, fold, length // phases + taps - 1


def _pool(pool: nn.MaxPool1d) -> nn.MaxPool1d:
    if pool.dilation not in (1, (1,)) or pool.return_indices:
        raise NotLowerable(f"a max pool with dilation or indices: {pool}")
    return nn.MaxPool1d(pool.kernel_size, pool.stride, pool.padding, ceil_mode=pool.ceil_mode)


def _layers(features: nn.Module) -> list[nn.Module]:
    """Flatten the feature extractor into its leaf layers (nested Sequentials unrolled)."""
    if not isinstance(features, nn.Sequential):
        raise NotLowerable(f"features is a {type(features).__name__}, not a Sequential")
    flat: list[nn.Module] = []
    for layer in features:
        flat.extend(_layers(layer) if isinstance(layer, nn.Sequential) else [layer])
    return flat


def _lower_features(layers: list[nn.Module], window: int, form: str) -> tuple[nn.Sequential, int, int, int]:
    """Lean 1-D layers; also the first convolution's padding, fold and positions for the front end."""
    first = next((i for i, layer in enumerate(layers) if isinstance(layer, nn.Conv1d)), None)
    if first is None:
        raise NotLowerable("no convolution in features")
    if any(not isinstance(layer, (nn.Dropout, nn.Identity)) for layer in layers[:first]):
        raise NotLowerable("a layer before the first convolution")
    conv = layers[first]
    bn = layers[first + 1] if first + 1 < len(layers) and isinstance(layers[first + 1], nn.BatchNorm1d) else None
    i = first + (2 if bn is not None else 1)
    phases = _pooled_phases(conv, window, layers[i:]) if form == "phase-pooled" else 1
    lean, fold, blocks = _first_block(conv, bn, window, form, phases)
    i += 2 if phases > 1 else 0
    while i < len(layers):
        layer = layers[i]
        bn = layers[i + 1] if i + 1 < len(layers) and isinstance(layers[i + 1], nn.BatchNorm1d) else None
        if isinstance(layer, nn.Conv1d):
            _check_conv(layer)
            if layer.stride != (1,):
                raise NotLowerable(f"a strided convolution after the first: {layer}")
            lean.append(_conv1d(*_folded(layer, bn), layer.padding[0]))
            i += 2 if bn is not None else 1
            continue
        if isinstance(layer, nn.ReLU):
            lean.append(nn.ReLU())
        elif isinstance(layer, nn.MaxPool1d):
            lean.append(_pool(layer))
        elif not isinstance(layer, (nn.Dropout, nn.Identity)):
            raise NotLowerable(f"a {type(layer).__name__} layer in features")
        i += 1
    return nn.Sequential(*lean), conv.padding[0], fold, blocks


FIRST_FORMS = ("phase-pooled", "space-to-depth", "strided")


def lower(module: nn.Module, input_shape: tuple[int, int], first: str = "phase-pooled") -> Lowered:
    """Build the lean form of a DCNN in eval mode; NotLowerable says why a module has none.

    first: the form of the first convolution (_first_block); the others are the benchmark's comparison.
    """
    if first not in FIRST_FORMS:
        raise ValueError(f"first={first!r}; expected one of {FIRST_FORMS}")
    if not isinstance(module, DCNN):
        raise NotLowerable(f"{type(module).__name__} is not a DCNN")
    if module.training:
        raise NotLowerable("the module is in training mode")
    channels, window = input_shape
    if (channels, window) != (module.in_channels, module.window):
        raise NotLowerable(f"input shape {input_shape} differs from the DCNN's ({module.in_channels}, {module.window})")
    features, padding, fold, blocks = _lower_features(_layers(module.features), window, first)
    std = module.std.detach().double().numpy()
    front = FrontEnd.build(module.mean.detach().double().numpy(), std, bool(module.compress), window, padding,
                           fold, blocks)
    network = LeanNetwork(features, copy.deepcopy(module.head)).eval().requires_grad_(False)
    pooled = any(isinstance(layer, PhaseMax) for layer in features)
    form = {"strided": "strided first convolution", "space-to-depth": f"space-to-depth x{fold}"}.get(
        first, f"space-to-depth x{fold}" + (", first max pool by phases" if pooled else ""))
    return Lowered(front=front, network=network, planar=network.as_planar(),
                   summary=f"numpy front end, {form}, BatchNorm folded")
