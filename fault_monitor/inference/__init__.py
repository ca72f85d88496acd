"""Fast inference for the classifier: ONNX Runtime over a graph derived from the model, torch as fallback.

    backend = InferenceBackend.for_module(module, model_id, (channels, window))
    logits = backend.logits(x)          # (B, C, N1) float32 -> (B, outputs) float32
    log.info(backend.describe())        # which backend, which graph, how it was checked

The model file stays the state_dict; the graph is derived from it (graph_cache.py), in a
lean, equal-valued form when the module is a DCNN (lowering.py), and checked against the
module's own logits whenever it is made or loaded (backend.py, factory.py).
"""

from fault_monitor.inference.backend import (LOGIT_TOLERANCE, BackendUnavailable, InferenceBackend, OrtBackend,
                                             TorchBackend)
from fault_monitor.inference.graph_cache import CACHE_ENV, default_cache_dir

__all__ = ["CACHE_ENV", "LOGIT_TOLERANCE", "BackendUnavailable", "InferenceBackend", "OrtBackend", "TorchBackend",
           "default_cache_dir"]
