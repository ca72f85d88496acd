"""Inference backends for a classifier module: ONNX Runtime when it is there, torch otherwise.

`InferenceBackend.for_module` takes the module as given (eval mode) and returns an object
whose `logits(x)` maps a (B, C, N1) float32 batch to (B, outputs) float32 logits, whatever
the number and layout of the outputs. Every backend is checked when it is made against the
module's own forward on a fixed probe batch: max |logit difference| must stay within
LOGIT_TOLERANCE, else the next form is tried (lean graph -> the module exported as it is ->
torch). Failures never stop inference: ONNX Runtime missing gives torch with one log line
saying why; a damaged or foreign cached graph is rebuilt from the module; a cache directory
that cannot be written keeps the graph in memory (factory.py).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np
import torch
from torch import nn

from fault_monitor.inference.lowering import Lowered, NotLowerable, lower

log = logging.getLogger("fault_monitor.inference")

PREFERENCES = ("auto", "onnx", "torch")
LOGIT_TOLERANCE = 1e-4     # max |logit - torch's|, relative to the largest |logit| when that exceeds 1
PROBE_BATCH = 4
# Windows per run: larger batches run in chunks of this many, which measured faster per window than
# one run over all (bench/bench_inference.py, batch 512): the layers' working set stays in cache.
BATCH_CHUNK = 16
PROBE_SEED = 20261215
_logged_once: set[str] = set()


class BackendUnavailable(RuntimeError):
    """prefer="onnx" and ONNX Runtime cannot serve this module; the message says why."""


def log_once(level: int, message: str) -> None:
    """Log `message` once per process (a fallback's reason is a fact about the install, not the call)."""
    if message not in _logged_once:
        _logged_once.add(message)
        log.log(level, message)


def probe_input(module: nn.Module, input_shape: tuple[int, int]) -> np.ndarray:
    """Draw the fixed probe batch: five decades of amplitude around the module's centre, if it has one."""
    rng = np.random.default_rng(PROBE_SEED)
    channels, window = input_shape
    t = rng.standard_normal((PROBE_BATCH, channels, window)) * 10.0 ** rng.uniform(-2, 3, (PROBE_BATCH, channels, 1))
    mean, std = getattr(module, "mean", None), getattr(module, "std", None)
    if isinstance(mean, torch.Tensor) and isinstance(std, torch.Tensor) and mean.shape == std.shape == (channels,):
        t = mean.numpy()[None, :, None] + std.numpy()[None, :, None] * t
    return t.astype(np.float32)


def torch_logits(module: nn.Module, x: np.ndarray) -> np.ndarray:
    with torch.inference_mode():
        return module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).numpy()


def logit_error(got: np.ndarray, reference: np.ndarray) -> float:
    """Return max |got - reference| over max(1, max |reference|), what LOGIT_TOLERANCE bounds."""
    if got.shape != reference.shape:
        return float("inf")
    scale = max(1.0, float(np.abs(reference).max(initial=0.0)))
    return float(np.abs(got - reference).max(initial=0.0)) / scale


@dataclass
class Request:
    """What a backend is made for, and the module's own logits on the probe batch."""

    module: nn.Module
    model_id: str
    input_shape: tuple[int, int]
    threads: int
    probe: np.ndarray
    reference: np.ndarray
    lowered: Lowered | None = None
    notes: list[str] = field(default_factory=list)

    def check_lowering(self) -> None:
        """Keep the module's lean form only if it has one and computes the module's logits."""
        try:
            lowered = lower(self.module, self.input_shape)
        except NotLowerable as exc:
            self.notes.append(f"no lean form ({exc})")
            return
        with torch.inference_mode():
            error = logit_error(lowered.network(torch.from_numpy(lowered.front(self.probe))).numpy(), self.reference)
        if error <= LOGIT_TOLERANCE:
            self.lowered = lowered
            return
        note = f"lean form differs from the module by {error:.1e} (tolerance {LOGIT_TOLERANCE:g}): not used"
        log.warning("%s: %s", self.model_id, note)
        self.notes.append(note)


class InferenceBackend(ABC):
    """logits(x) for (B, C, N1) float32 batches; `name` is "onnxruntime" or "torch"."""

    name: str = ""

    def __init__(self, request: Request) -> None:
        self.input_shape = request.input_shape
        self.output_shape = request.reference.shape[1:]
        self.lowered = request.lowered
        self.notes = list(request.notes)
        self.probe_error = float("nan")
        self.chunk = BATCH_CHUNK

    @abstractmethod
    def _run(self, x: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _detail(self) -> str: ...

    def logits(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        if x.ndim != 3 or x.shape[1:] != self.input_shape:
            raise ValueError(f"input of shape {x.shape}; this model takes (batch, {self.input_shape[0]}, "
                             f"{self.input_shape[1]})")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if len(x) <= self.chunk:
            return self._run(x) if len(x) else np.empty((0, *self.output_shape), dtype=np.float32)
        out = np.empty((len(x), *self.output_shape), dtype=np.float32)
        for start in range(0, len(x), self.chunk):
            out[start: start + self.chunk] = self._run(x[start: start + self.chunk])
        return out

    def describe(self) -> str:
        notes = "; ".join(self.notes)
        return (f"{self.name} ({self._detail()}; probe max |dlogit| {self.probe_error:.1e} relative)"
                + (f" [{notes}]" if notes else ""))

    @classmethod
    def for_module(cls, module: nn.Module, model_id: str, input_shape: tuple[int, int], prefer: str = "auto",
                   cache_dir: Path | None = None, threads: int = 1) -> "InferenceBackend":
        """Build the fastest backend that reproduces the module's logits (see the module docstring)."""
        from fault_monitor.inference.factory import build_backend  # the factory imports this module
        return build_backend(module, model_id, (int(input_shape[0]), int(input_shape[1])), prefer, cache_dir,
                             threads)


class TorchBackend(InferenceBackend):
    name = "torch"

    def __init__(self, request: Request) -> None:
        super().__init__(request)
        torch.set_num_threads(request.threads)   # process-wide, as the pipeline sets it: the monitor's budget
        self.module, self.threads = request.module, request.threads
        self.probe_error = logit_error(self.logits(request.probe), request.reference)

    def _run(self, x: np.ndarray) -> np.ndarray:
        if self.lowered is None:
            return torch_logits(self.module, x)
        with torch.inference_mode():
            return self.lowered.network(torch.from_numpy(self.lowered.front(x))).numpy()

    def _detail(self) -> str:
        form = f"lean form: {self.lowered.summary}" if self.lowered else "the module as it is"
        return f"torch {torch.__version__}, {form}, {self.threads} thread(s)"


class OrtBackend(InferenceBackend):
    name = "onnxruntime"

    def __init__(self, request: Request, session, runtime: ModuleType, lowered: Lowered | None, source: str,
                 probe_error: float) -> None:
        super().__init__(request)
        self.lowered = lowered       # None: the graph is the module exported as it is
        self.session, self.runtime, self.source = session, runtime, source
        self.probe_error = probe_error
        self.input_name = session.get_inputs()[0].name
        self.output_name = session.get_outputs()[0].name

    def _run(self, x: np.ndarray) -> np.ndarray:
        z = self.lowered.front(x) if self.lowered is not None else x
        return self.session.run([self.output_name], {self.input_name: z})[0]

    def _detail(self) -> str:
        options = self.session.get_session_options()
        form = (f"lean graph: {self.lowered.summary}, 2-D convolutions" if self.lowered
                else "the module exported as it is")
        return (f"onnxruntime {self.runtime.__version__}, {form}, {options.graph_optimization_level.name}, "
                f"{options.intra_op_num_threads} thread(s), graph {self.source}")
