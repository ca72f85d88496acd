"""Inference backends of the DCNN, one thread: 6-window latency, per-window cost at batch 512, export cost.

For the shipped model (models/dcnn.pt, its window and channels from models/dcnn.json; another
DCNN with --model, its results tagged with --tag), every variant below runs the same inputs back
to back on one thread:
- torch: the module as it is (what the pipeline runs today), also traced and frozen
  (torch.jit); the lean form (lowering.py) in eager mode with each form of the first
  convolution (phase-pooled, space-to-depth, strided), the default one traced and frozen,
  and under torch.compile (inductor; its build_s is the first call's compile, batch 512
  compiles again in its first call);
- onnxruntime: the module exported as it is, and the lean graph with each form of the first
  convolution, at the graph optimisation levels basic / extended / all; the numpy front end
  of the lean form alone; "backend" is what InferenceBackend.for_module returns.
Every variant's logits are compared with the module's (max |difference|). The export cost is
for_module on an empty cache directory (export + session + probe check) and on a warm one.
The asinh of the DCNN's forward is timed in both spellings (copysign, the old one, and
sign(x) * log, the exportable one) on the shipped model's input.

    .venv/bin/python bench/bench_inference.py [--repeats 3000] [--no-compile] [--model M --tag T]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from common import add_tag_argument, print_table, tagged, write_results

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.inference import InferenceBackend
from fault_monitor.inference.backend import BATCH_CHUNK
from fault_monitor.inference.factory import import_runtime, make_session
from fault_monitor.inference.graph_cache import export_graph
from fault_monitor.inference.lowering import FIRST_FORMS, lower
from fault_monitor.model_io import ModelLoadError, describe_architecture, load_model

LEVELS = ("ORT_ENABLE_BASIC", "ORT_ENABLE_EXTENDED", "ORT_ENABLE_ALL")


def network(path: Path | None = None) -> DCNN:
    """Return the DCNN of a model file (default: the shipped one) as the monitor loads it, checked."""
    model = load_model(path)
    if not isinstance(model.module, DCNN):
        raise ModelLoadError(f"{model.path}: {describe_architecture(model.meta)}, not one DCNN: bench_inference times "
                             "the forms of one DCNN")
    return model.module.eval()


def inputs(module: DCNN, batch: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (batch, module.in_channels, module.window)
    t = rng.standard_normal(shape) * 10.0 ** rng.uniform(-1, 2, (batch, module.in_channels, 1))
    return (module.mean.numpy()[None, :, None] + module.std.numpy()[None, :, None] * t).astype(np.float32)


def interleaved_times(fns: list[Callable[[np.ndarray], np.ndarray]], x: np.ndarray, calls: int,
                      rounds: int = 20) -> list[np.ndarray]:
    """Time `calls` back-to-back calls of each fn (seconds per call), in `rounds` interleaved slices.

    A load that drifts on the shared machine weighs on every variant alike.
    """
    for fn in fns:
        for _ in range(20):
            fn(x)
    times = [[] for _ in fns]
    per_round = max(1, calls // rounds)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            for _ in range(per_round):
                start = time.perf_counter_ns()
                fn(x)
                times[i].append(time.perf_counter_ns() - start)
    return [np.asarray(t) / 1e9 for t in times]


def torch_fn(network: torch.nn.Module, front=None) -> Callable[[np.ndarray], np.ndarray]:
    def run(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return network(torch.from_numpy(front(x) if front else x)).numpy()
    return run


def ort_fn(session, front=None) -> Callable[[np.ndarray], np.ndarray]:
    name = session.get_inputs()[0].name
    return lambda x: session.run(None, {name: front(x) if front else x})[0]


class CopysignForward(torch.nn.Module):
    """The DCNN's forward as it was before the exportable spelling of asinh (for the speed check)."""

    def __init__(self, module: DCNN) -> None:
        super().__init__()
        self.module = module

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m = self.module
        x = (x - m.mean[None, :, None]) / m.std[None, :, None]
        x = torch.log(x.abs() + torch.sqrt(x * x + 1.0)).copysign(x)
        return m.head(m.features(x))


def lean_forms(module: DCNN) -> dict[str, object]:
    """Lower the module with each form of the first convolution (lowering.FIRST_FORMS)."""
    return {form: lower(module, (module.in_channels, module.window), first=form) for form in FIRST_FORMS}


def torch_variants(module: DCNN, x6: np.ndarray, compile_too: bool) -> list[tuple[str, Callable, float]]:
    """(variant, fn, build seconds) for the torch paths."""
    forms = lean_forms(module)
    lowered = forms[FIRST_FORMS[0]]
    variants = [("torch: module as it is", torch_fn(module), 0.0),
                ("torch: module as it was (asinh through copysign)", torch_fn(CopysignForward(module).eval()), 0.0)]
    variants += [(f"torch: lean form, first convolution {form}, eager", torch_fn(f.network, f.front), 0.0)
                 for form, f in forms.items()]
    start = time.perf_counter()
    with torch.inference_mode():
        traced = torch.jit.freeze(torch.jit.trace(lowered.network.eval(), torch.from_numpy(lowered.front(x6))))
    variants.append((f"torch: lean form ({FIRST_FORMS[0]}), jit.trace + freeze", torch_fn(traced, lowered.front),
                     time.perf_counter() - start))
    start = time.perf_counter()
    with torch.inference_mode():
        traced_module = torch.jit.freeze(torch.jit.trace(module, torch.from_numpy(x6)))
    variants.append(("torch: module, jit.trace + freeze", torch_fn(traced_module), time.perf_counter() - start))
    if compile_too:   # the lean form, the fallback's form; minutes of compiling on 2 cores
        compiled = torch.compile(lowered.network, dynamic=False)
        start = time.perf_counter()
        fn = torch_fn(compiled, lowered.front)
        fn(x6)
        variants.append((f"torch: lean form ({FIRST_FORMS[0]}), torch.compile", fn, time.perf_counter() - start))
    return variants


def ort_variants(runtime, module: DCNN, x6: np.ndarray, work: Path) -> tuple[list[tuple[str, Callable, float]], dict]:
    forms = lean_forms(module)
    graphs = [("module exported as it is", module, None, LEVELS)]
    graphs += [(f"lean graph, first convolution {form}", f.planar, f.front,
                LEVELS if form == FIRST_FORMS[0] else LEVELS[1:]) for form, f in forms.items()]
    variants, facts = [], {}
    for i, (form, network, front, levels) in enumerate(graphs):
        start = time.perf_counter()
        graph = export_graph(network, torch.from_numpy(front(x6[:4]) if front else x6[:4]))
        export_s = time.perf_counter() - start
        (work / f"form{i}.onnx").write_bytes(graph)
        facts[f"{form}: op types as exported"] = op_counts(work / f"form{i}.onnx")
        for level in levels:
            optimised = work / f"form{i}-{level}.onnx"
            session = make_session(runtime, graph, threads=1, level=level, optimised_path=optimised)
            variants.append((f"onnxruntime: {form}, {level.removeprefix('ORT_ENABLE_').lower()}",
                             ort_fn(session, front), export_s))
            facts[f"{form}, {level}: op types after optimisation"] = op_counts(optimised)
    variants.append(("numpy front end alone (lean input transform)", forms[FIRST_FORMS[0]].front, 0.0))
    return variants, facts


def op_counts(path: Path) -> str:
    import onnx
    counts: dict[str, int] = {}
    for node in onnx.load(str(path)).graph.node:
        counts[node.op_type] = counts.get(node.op_type, 0) + 1
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))


def export_cost(module: DCNN, name: str) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for state in ("empty cache: export + session + probe check", "warm cache: load + verify + probe check"):
            start = time.perf_counter()
            backend = InferenceBackend.for_module(module, name, (module.in_channels, module.window),
                                                  cache_dir=Path(tmp))
            rows.append({"model": name, "variant": f"for_module, {state}", "batch6_p50_ms": "", "batch6_p99_ms": "",
                         "us_per_window_b512": "", "max_abs_dlogit": f"{backend.probe_error:.1e}",
                         "build_s": f"{time.perf_counter() - start:.3f}"})
    return rows


def measure_model(name: str, module: DCNN, runtime, repeats: int, compile_too: bool) -> tuple[list[dict], dict]:
    x6, x512 = inputs(module, 6, 1), inputs(module, 512, 2)
    reference6 = torch_fn(module)(x6)
    reference512 = torch_fn(module)(x512)
    variants = torch_variants(module, x6, compile_too)
    facts: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        if runtime is not None:
            more, facts = ort_variants(runtime, module, x6, Path(tmp))
            variants += more
        backend = InferenceBackend.for_module(module, name, (module.in_channels, module.window), cache_dir=Path(tmp))
        variants.append((f"backend: {backend.name} (for_module, auto)", backend.logits, 0.0))
        facts[f"{name}: backend"] = backend.describe()
        fns = [fn for _, fn, _ in variants]
        times6 = interleaved_times(fns, x6, repeats)
        times512 = interleaved_times(fns, x512, 20, rounds=10)   # torch.compile compiles batch 512 on its first call
        rows = []
        for (variant, fn, build_s), t6, t512 in zip(variants, times6, times512):
            p50, p99 = np.percentile(t6, 50) * 1e3, np.percentile(t6, 99) * 1e3
            us = float(np.median(t512)) * 1e6 / len(x512)
            logits = fn(x6)
            error = (max(np.abs(logits - reference6).max(), np.abs(fn(x512) - reference512).max())
                     if logits.shape == reference6.shape else float("nan"))
            rows.append({"model": name, "variant": variant, "batch6_p50_ms": f"{p50:.3f}",
                         "batch6_p99_ms": f"{p99:.3f}", "us_per_window_b512": f"{us:.1f}",
                         "max_abs_dlogit": f"{error:.1e}", "build_s": f"{build_s:.3f}"})
            print(f"  {variant}: {p50:.3f} / {p99:.3f} ms, {us:.1f} us/window, |dlogit| {error:.1e}", flush=True)
        rows += chunk_sweep(name, backend, x512)
    return rows + export_cost(module, name), facts


def chunk_sweep(name: str, backend: InferenceBackend, x512: np.ndarray) -> list[dict]:
    """Time the backend at batch 512 run in chunks of each size (BATCH_CHUNK is the default)."""
    sizes = (6, 16, 32, 64, 128, 512)

    def chunked(size: int) -> Callable[[np.ndarray], np.ndarray]:
        def run(x: np.ndarray) -> np.ndarray:
            backend.chunk = size
            return backend.logits(x)
        return run

    times = interleaved_times([chunked(size) for size in sizes], x512, 30, rounds=10)
    backend.chunk = BATCH_CHUNK
    return [{"model": name, "variant": f"backend, batch 512 in chunks of {size}", "batch6_p50_ms": "",
             "batch6_p99_ms": "", "us_per_window_b512": f"{float(np.median(t)) * 1e6 / len(x512):.1f}",
             "max_abs_dlogit": "", "build_s": ""} for size, t in zip(sizes, times)]


def asinh_spellings(module: DCNN, repeats: int) -> list[dict]:
    """Time the input transform alone, in the old and the exportable spelling, on 6 windows."""
    x = torch.from_numpy(inputs(module, 6, 3))
    z = (x - module.mean[None, :, None]) / module.std[None, :, None]
    spellings = {"asinh as copysign(log(|x| + sqrt(x^2 + 1)), x) (before)":
                 lambda _: torch.log(z.abs() + torch.sqrt(z * z + 1.0)).copysign(z),
                 "asinh as log(|x| + sqrt(x^2 + 1)) * sign(x) (now, exportable)":
                 lambda _: torch.log(z.abs() + torch.sqrt(z * z + 1.0)) * torch.sign(z)}
    rows = []
    with torch.inference_mode():
        same = torch.equal(*(f(None) for f in spellings.values()))
        times = interleaved_times(list(spellings.values()), None, repeats)
    for label, t in zip(spellings, times):
        rows.append({"model": "shipped", "variant": f"torch: {label}; equal: {same}",
                     "batch6_p50_ms": f"{np.percentile(t, 50) * 1e3:.3f}",
                     "batch6_p99_ms": f"{np.percentile(t, 99) * 1e3:.3f}", "us_per_window_b512": "",
                     "max_abs_dlogit": "", "build_s": ""})
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3000, help="back-to-back batch-6 calls per variant")
    parser.add_argument("--no-compile", action="store_true", help="skip torch.compile (slow to compile)")
    parser.add_argument("--model", type=Path, default=None, help="a DCNN model .pt (default: the shipped one)")
    add_tag_argument(parser)
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    try:
        module = network(args.model)
    except ModelLoadError as exc:
        parser.error(f"--model: {exc}")
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")   # the TorchScript exporter's and tracer's deprecation notes
    load_before = os.getloadavg()
    runtime, missing = import_runtime()
    rows, facts = [], {"onnxruntime": getattr(runtime, "__version__", f"missing: {missing}"),
                       "torch": torch.__version__}
    for name, module in (("shipped" if args.model is None else "model", module),):
        print(f"{name}: DCNN({module.window}, {module.in_channels}, 10)", flush=True)
        model_rows, model_facts = measure_model(name, module, runtime, args.repeats, not args.no_compile)
        rows += model_rows
        facts.update({f"{name}: {k}" if not k.startswith(name) else k: v for k, v in model_facts.items()})
    rows += asinh_spellings(module, args.repeats)
    print_table(rows)
    for key, value in facts.items():
        print(f"{key}: {value}")
    load_after = os.getloadavg()
    write_results(tagged("bench_inference", args.tag), rows,
                  {"threads": 1, "repeats": args.repeats, **facts, "model": str(args.model or "models/dcnn.pt"),
                   "load_average_1min_before_after": [round(load_before[0], 2), round(load_after[0], 2)]})


if __name__ == "__main__":
    main()
