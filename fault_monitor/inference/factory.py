"""Choosing and building a backend: ONNX Runtime from a verified cached or fresh graph, else torch.

Forms tried for prefer="auto" (and "onnx", which raises instead of falling back to torch):
the lean graph (lowering.py), then the module exported as it is, each accepted only when its
probe logits match the module's. A cached graph that fails any check (sidecar, SHA-256,
ONNX Runtime refusing it, probe logits) is rebuilt, with one warning naming the reason.
"""

from __future__ import annotations

import importlib
import logging
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import torch
from torch import nn

from fault_monitor.inference.backend import (LOGIT_TOLERANCE, PREFERENCES, BackendUnavailable, InferenceBackend,
                                             OrtBackend, Request, TorchBackend, log, log_once, logit_error,
                                             probe_input, torch_logits)
from fault_monitor.inference.graph_cache import GraphCache, GraphKey, export_graph, state_digest
from fault_monitor.inference.lowering import LOWERING_VERSION, Lowered

# Measured by bench/bench_inference.py: ORT_ENABLE_ALL turns the 2-D convolutions into
# blocked NCHWc kernels, the largest single gain on this network.
OPTIMISATION_LEVEL = "ORT_ENABLE_ALL"


def import_runtime() -> tuple[ModuleType | None, str]:
    """(onnxruntime, "") when onnx and onnxruntime both import; else (None, why not)."""
    try:
        importlib.import_module("onnx")      # torch's exporter writes the graph through it
        return importlib.import_module("onnxruntime"), ""
    except Exception as exc:  # noqa: BLE001 -- a missing or broken install alike means: torch
        return None, f"{type(exc).__name__}: {exc}"


def make_session(runtime: ModuleType, graph: bytes, threads: int, level: str = OPTIMISATION_LEVEL,
                 optimised_path: Path | None = None):
    """Open an ONNX Runtime CPU session; optimised_path: where to write the optimised graph (inspection)."""
    options = runtime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = runtime.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = getattr(runtime.GraphOptimizationLevel, level)
    if optimised_path is not None:
        options.optimized_model_filepath = str(optimised_path)
    options.log_severity_level = 3   # errors only: a refused graph is reported by our own log line
    return runtime.InferenceSession(graph, options, providers=["CPUExecutionProvider"])


class GraphForm:
    """One form to run through ONNX Runtime: the lean network with its front end, or the module."""

    def __init__(self, network: nn.Module, lowered: Lowered | None, probe: np.ndarray) -> None:
        self.network, self.lowered = network, lowered
        self.graph_probe = lowered.front(probe) if lowered is not None else probe
        self.name = f"lean/{LOWERING_VERSION}" if lowered is not None else "plain"

    def probe_error(self, session, reference: np.ndarray) -> float:
        return logit_error(session.run(None, {session.get_inputs()[0].name: self.graph_probe})[0], reference)


class OrtBuilder:
    """ONNX Runtime backends for one request, from the cache when an intact graph is there."""

    def __init__(self, runtime: ModuleType, request: Request, cache: GraphCache) -> None:
        self.runtime, self.request, self.cache = runtime, request, cache
        self.state_sha = state_digest(request.module)
        onnx = importlib.import_module("onnx")
        self.versions = (("torch", torch.__version__), ("onnx", onnx.__version__),
                         ("onnxruntime", runtime.__version__))

    def first_that_works(self) -> tuple[OrtBackend | None, list[str]]:
        request, failures = self.request, []
        forms = [GraphForm(request.lowered.planar, request.lowered, request.probe)] if request.lowered else []
        for form in forms + [GraphForm(request.module, None, request.probe)]:
            try:
                return self.build(form), failures
            except Exception as exc:  # noqa: BLE001 -- an export or runtime failure means: try the next form
                failures.append(f"{form.name}: {type(exc).__name__}: {str(exc).splitlines()[0][:160]}")
        return None, failures

    def build(self, form: GraphForm) -> OrtBackend:
        request = self.request
        key = GraphKey(request.model_id, self.state_sha, tuple(form.graph_probe.shape[1:]), form.name, self.versions)
        graph_path, _ = self.cache.paths(key)
        session, error, reason = self.cached_session(key, form)
        if session is not None:
            return OrtBackend(request, session, self.runtime, form.lowered, f"{graph_path} (cached)", error)
        if reason != "not cached":
            log.warning("cached ONNX graph %s rebuilt from the model: %s", graph_path, reason)
        start = time.perf_counter()
        graph = export_graph(form.network, torch.from_numpy(form.graph_probe))
        session = make_session(self.runtime, graph, request.threads)
        export_s = time.perf_counter() - start
        error = form.probe_error(session, request.reference)
        if not error <= LOGIT_TOLERANCE:
            raise BackendUnavailable(f"the exported {form.name} graph differs from torch by {error:.1e}")
        stored, why_not = self.cache.store(key, graph)
        if stored is None:
            log_once(logging.WARNING, f"ONNX graph cache: {why_not}; graphs are kept in memory")
        log.info("ONNX graph for %s exported in %.2f s (%s)", request.model_id, export_s, stored or "in memory")
        source = f"{stored or 'in memory'} (exported in {export_s:.2f} s)"
        return OrtBackend(request, session, self.runtime, form.lowered, source, error)

    def cached_session(self, key: GraphKey, form: GraphForm):
        """(session, probe error, "") from an intact cached graph; (None, inf, why it must be rebuilt)."""
        graph, reason = self.cache.load(key)
        if graph is None:
            return None, float("inf"), reason
        try:
            session = make_session(self.runtime, graph, self.request.threads)
            error = form.probe_error(session, self.request.reference)
        except Exception as exc:  # noqa: BLE001 -- whatever ONNX Runtime makes of a bad file, the answer is: rebuild
            first_line = str(exc).splitlines()[0][:160] if str(exc) else ""
            return None, float("inf"), f"ONNX Runtime refused it ({type(exc).__name__}: {first_line})"
        if not error <= LOGIT_TOLERANCE:
            return None, error, f"its probe logits differ from torch's by {error:.1e}"
        return session, error, ""


def build_backend(module: nn.Module, model_id: str, input_shape: tuple[int, int], prefer: str,
                  cache_dir: Path | None, threads: int) -> InferenceBackend:
    if prefer not in PREFERENCES:
        raise ValueError(f"prefer={prefer!r}; expected one of {PREFERENCES}")
    if module.training:
        raise ValueError("the module is in training mode: call .eval() first (dropout and BatchNorm would differ)")
    if threads < 1:
        raise ValueError(f"threads={threads}; at least 1")
    probe = probe_input(module, input_shape)
    request = Request(module, model_id, input_shape, threads, probe, torch_logits(module, probe))
    request.check_lowering()
    if prefer == "torch":
        return TorchBackend(request)
    runtime, missing = import_runtime()
    if runtime is None:
        if prefer == "onnx":
            raise BackendUnavailable(f"ONNX Runtime is not importable ({missing})")
        log_once(logging.WARNING, f"ONNX Runtime unavailable ({missing}): inference through torch")
        request.notes.append(f"onnxruntime unavailable: {missing}")
        return TorchBackend(request)
    backend, failures = OrtBuilder(runtime, request, GraphCache(cache_dir)).first_that_works()
    if backend is not None:
        return backend
    if prefer == "onnx":
        raise BackendUnavailable("; ".join(failures))
    log.warning("ONNX Runtime backend for %s not built (%s): inference through torch", model_id, "; ".join(failures))
    request.notes.append("onnxruntime failed: " + "; ".join(failures))
    return TorchBackend(request)
