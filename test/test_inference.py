"""Inference backends (fault_monitor/inference): ONNX Runtime's and the lean torch form's logits equal the module's.

The fallbacks when the runtime is missing, a cached graph is damaged or foreign, or the cache directory
cannot be written.

Tolerance (LOGIT_TOLERANCE): max |logit - torch's| <= 1e-4, relative to the largest |logit| when that
exceeds 1; the class (argmax) is identical wherever torch's top two logits are further apart than
twice that. Measured: 1e-8 to 1e-5 (bench/bench_inference.py).
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.inference import LOGIT_TOLERANCE, BackendUnavailable, InferenceBackend, default_cache_dir
from fault_monitor.inference.graph_cache import CACHE_ENV
from fault_monitor.inference.lowering import FIRST_FORMS, lower

REPO = Path(__file__).resolve().parent.parent
WINDOW = 256
LOGGER = "fault_monitor.inference"


def trained_like_dcnn(window: int = WINDOW, channels: int = 6, outputs: int = 10, seed: int = 0) -> DCNN:
    """Build a DCNN with seeded weights, normalisation and BatchNorm statistics far from the defaults.

    So logits spread over several units as a trained model's do (an untrained one's are ~0.1 and tie).
    """
    torch.manual_seed(seed)
    module = DCNN(window, channels, outputs)
    module.set_normalisation(torch.randn(channels) * 0.01, torch.rand(channels) * 0.05 + 0.002)
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.normal_(0, 0.2)
                m.running_var.uniform_(0.05, 0.5)
                m.weight.uniform_(0.5, 2.0)
                m.bias.normal_(0, 0.3)
            elif isinstance(m, torch.nn.Linear):
                m.weight.mul_(3.0)
    return module.eval()


def random_input(module: DCNN, batch: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = rng.standard_normal((batch, module.in_channels, module.window))
    return (module.mean.numpy()[None, :, None] + module.std.numpy()[None, :, None] * 30 * t).astype(np.float32)


def structured_input(module: DCNN, batch: int, seed: int) -> np.ndarray:
    """Signals shaped like the monitor's.

    A slow sinusoid plus noise at the model's own scale, with a step (an offset fault), a frozen stretch
    (a malfunction) and an excursion of three decades.
    """
    rng = np.random.default_rng(seed)
    n, c = module.window, module.in_channels
    time_axis = np.arange(n) / 1000.0
    x = np.sin(2 * np.pi * rng.uniform(0.2, 2, (batch, c, 1)) * time_axis + rng.uniform(0, 6, (batch, c, 1)))
    x = x * rng.uniform(0.5, 20, (batch, c, 1)) + rng.standard_normal((batch, c, n)) * 0.3
    onset = rng.integers(n // 4, 3 * n // 4, size=batch)
    for b in range(batch):
        x[b, :, onset[b]:] += rng.uniform(-50, 50, (c, 1))
        frozen = rng.integers(0, c)
        x[b, frozen, onset[b]:] = x[b, frozen, onset[b]]
        x[b, rng.integers(0, c), rng.integers(0, n)] *= 1000.0
    return (module.mean.numpy()[None, :, None] + module.std.numpy()[None, :, None] * x).astype(np.float32)


def torch_reference(module: torch.nn.Module, x: np.ndarray) -> np.ndarray:
    with torch.inference_mode():
        return module(torch.from_numpy(x)).numpy()


def assert_equal_logits(got: np.ndarray, reference: np.ndarray) -> None:
    assert got.shape == reference.shape and got.dtype == np.float32
    scale = max(1.0, float(np.abs(reference).max()))
    error = float(np.abs(got - reference).max())
    assert error <= LOGIT_TOLERANCE * scale, f"max |dlogit| {error:.2e} > {LOGIT_TOLERANCE * scale:.2e}"
    top2 = np.sort(reference, axis=1)[:, -2:] if reference.shape[1] > 1 else np.zeros((len(reference), 2))
    clear = (top2[:, 1] - top2[:, 0]) > 2 * LOGIT_TOLERANCE * scale
    assert clear.mean() > 0.9, "the check needs inputs whose classes are clear"
    np.testing.assert_array_equal(got.argmax(1)[clear], reference.argmax(1)[clear])


@pytest.fixture(scope="module")
def module() -> DCNN:
    return trained_like_dcnn()


@pytest.mark.parametrize("prefer, name", [("onnx", "onnxruntime"), ("torch", "torch")])
@pytest.mark.parametrize("batch", [1, 6, 512])
@pytest.mark.parametrize("make_input", [random_input, structured_input])
def test_backend_logits_equal_torch(module, tmp_path, prefer, name, batch, make_input):
    backend = InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), prefer=prefer, cache_dir=tmp_path)
    assert backend.name == name
    x = make_input(module, batch, seed=batch)
    assert_equal_logits(backend.logits(x), torch_reference(module, x))


@pytest.mark.parametrize("window, channels, outputs", [(512, 36, 10), (256, 3, 23), (256, 1, 1)])
def test_any_layout_and_number_of_outputs(tmp_path, window, channels, outputs):
    module = trained_like_dcnn(window, channels, outputs, seed=channels)
    backend = InferenceBackend.for_module(module, "dcnn-layout", (channels, window), cache_dir=tmp_path)
    assert backend.name == "onnxruntime" and "lean graph" in backend.describe()
    x = structured_input(module, 6, seed=1)
    got, reference = backend.logits(x), torch_reference(module, x)
    assert got.shape == (6, outputs)
    if outputs > 1:
        assert_equal_logits(got, reference)
    else:
        assert float(np.abs(got - reference).max()) <= LOGIT_TOLERANCE * max(1.0, float(np.abs(reference).max()))


@pytest.mark.parametrize("first", FIRST_FORMS)
@pytest.mark.parametrize("window, channels", [(256, 6), (512, 36)])
def test_every_form_of_the_first_convolution_equals_the_module(first, window, channels):
    module = trained_like_dcnn(window, channels, seed=window)
    lowered = lower(module, (channels, window), first=first)
    x = structured_input(module, 6, seed=8)
    with torch.inference_mode():
        z = torch.from_numpy(lowered.front(x))
        assert_equal_logits(lowered.network(z).numpy(), torch_reference(module, x))
        assert_equal_logits(lowered.planar(z).numpy(), torch_reference(module, x))


def test_phase_pooling_only_where_a_relu_and_a_halving_max_pool_follow():
    module = trained_like_dcnn()
    assert "by phases" in lower(module, (6, WINDOW)).summary
    module.features[0][2] = torch.nn.Identity()      # no ReLU between the first convolution and its pool
    lowered = lower(module, (6, WINDOW))
    assert "by phases" not in lowered.summary and "space-to-depth x4" in lowered.summary
    x = structured_input(module, 6, seed=9)
    with torch.inference_mode():
        assert_equal_logits(lowered.network(torch.from_numpy(lowered.front(x))).numpy(), torch_reference(module, x))


def test_shipped_model_through_onnxruntime(tmp_path):
    state = torch.load(REPO / "models" / "dcnn.pt", map_location="cpu", weights_only=True)
    channels = state["features.0.0.weight"].shape[1]
    outputs = state["head.4.weight"].shape[0]
    window = state["head.2.weight"].shape[1] // state["features.5.0.weight"].shape[0] * 256
    module = DCNN(window, channels, outputs)
    module.load_state_dict(state)
    module.eval()
    backend = InferenceBackend.for_module(module, "dcnn-shipped", (channels, window), cache_dir=tmp_path)
    assert backend.name == "onnxruntime"
    for make_input in (random_input, structured_input):
        x = make_input(module, 6, seed=3)
        assert_equal_logits(backend.logits(x), torch_reference(module, x))


def test_a_module_without_a_lean_form_is_exported_as_it_is(tmp_path):
    torch.manual_seed(0)
    module = torch.nn.Sequential(torch.nn.Conv1d(4, 8, 5), torch.nn.ReLU(), torch.nn.Flatten(),
                                 torch.nn.Linear(8 * 60, 5)).eval()
    backend = InferenceBackend.for_module(module, "plain", (4, 64), cache_dir=tmp_path)
    assert backend.name == "onnxruntime" and "exported as it is" in backend.describe()
    assert "no lean form" in backend.describe()
    fallback = InferenceBackend.for_module(module, "plain", (4, 64), prefer="torch", cache_dir=tmp_path)
    assert fallback.name == "torch" and "the module as it is" in fallback.describe()
    x = np.random.default_rng(0).standard_normal((6, 4, 64)).astype(np.float32) * 5
    assert_equal_logits(backend.logits(x), torch_reference(module, x))
    assert_equal_logits(fallback.logits(x), torch_reference(module, x))


class CopysignModule(torch.nn.Module):
    """A forward the exporter cannot write (it has no copysign): the DCNN's own, before."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv1d(4, 3, 5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.log(x.abs() + 1.0).copysign(x)).mean(dim=2)


def test_a_module_onnx_cannot_take_runs_through_torch_or_is_refused(tmp_path, caplog):
    module = CopysignModule().eval()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        backend = InferenceBackend.for_module(module, "copysign", (4, 64), cache_dir=tmp_path)
    assert backend.name == "torch" and "onnxruntime failed" in backend.describe()
    assert "ONNX Runtime backend for copysign not built" in caplog.text and "copysign" in caplog.text
    x = np.random.default_rng(0).standard_normal((6, 4, 64)).astype(np.float32)
    np.testing.assert_array_equal(backend.logits(x), torch_reference(module, x))   # the module itself runs
    with pytest.raises(BackendUnavailable, match="plain"):
        InferenceBackend.for_module(module, "copysign", (4, 64), prefer="onnx", cache_dir=tmp_path)


class ScaledDCNN(DCNN):
    """A redesigned forward the lean form does not know about (an input gain)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x * 3.0)


def test_a_lean_form_that_differs_from_the_module_is_not_used(tmp_path, caplog):
    torch.manual_seed(0)
    module = ScaledDCNN(WINDOW, 6, 10)
    module.load_state_dict(trained_like_dcnn().state_dict())
    module.eval()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        backend = InferenceBackend.for_module(module, "dcnn-scaled", (6, WINDOW), cache_dir=tmp_path)
    assert "lean form differs" in caplog.text
    assert backend.name == "onnxruntime" and "exported as it is" in backend.describe()
    x = structured_input(module, 6, seed=2)
    assert_equal_logits(backend.logits(x), torch_reference(module, x))


def cached_files(directory: Path) -> tuple[Path, Path]:
    graphs = sorted(directory.glob("*.onnx"))
    assert len(graphs) == 1, graphs
    return graphs[0], graphs[0].with_suffix(".json")


def rewrite_sidecar_hash(sidecar: Path, graph: bytes) -> None:
    import hashlib
    meta = json.loads(sidecar.read_text())
    meta["graph_sha256"] = hashlib.sha256(graph).hexdigest()
    sidecar.write_text(json.dumps(meta))


def damage_truncate(graph: Path, sidecar: Path, other: Path) -> None:
    graph.write_bytes(graph.read_bytes()[: graph.stat().st_size // 2])


def damage_random_bytes(graph: Path, sidecar: Path, other: Path) -> None:
    graph.write_bytes(np.random.default_rng(0).bytes(graph.stat().st_size))


def damage_random_bytes_with_matching_hash(graph: Path, sidecar: Path, other: Path) -> None:
    data = np.random.default_rng(1).bytes(graph.stat().st_size)
    graph.write_bytes(data)
    rewrite_sidecar_hash(sidecar, data)


def damage_another_models_graph(graph: Path, sidecar: Path, other: Path) -> None:
    """Another model's graph put in this model's place, its hash recorded as if it belonged there."""
    foreign, _ = cached_files(other)
    graph.write_bytes(foreign.read_bytes())
    rewrite_sidecar_hash(sidecar, foreign.read_bytes())


def damage_another_models_files(graph: Path, sidecar: Path, other: Path) -> None:
    """Another model's graph and sidecar both copied into this model's place."""
    foreign, foreign_sidecar = cached_files(other)
    graph.write_bytes(foreign.read_bytes())
    sidecar.write_bytes(foreign_sidecar.read_bytes())


def damage_sidecar_missing(graph: Path, sidecar: Path, other: Path) -> None:
    sidecar.unlink()


@pytest.mark.parametrize("damage, reason", [
    (damage_truncate, "damaged"), (damage_random_bytes, "damaged"),
    (damage_random_bytes_with_matching_hash, "ONNX Runtime refused it"),
    (damage_another_models_graph, "probe logits differ"), (damage_another_models_files, "describes another model"),
    (damage_sidecar_missing, "unreadable cache entry")])
def test_a_damaged_or_foreign_cached_graph_is_rebuilt(module, tmp_path, caplog, damage, reason):
    cache, other_cache = tmp_path / "cache", tmp_path / "other"
    InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), cache_dir=cache)
    InferenceBackend.for_module(trained_like_dcnn(seed=7), "dcnn-other", (6, WINDOW), cache_dir=other_cache)
    graph, sidecar = cached_files(cache)
    damage(graph, sidecar, other_cache)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        backend = InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), cache_dir=cache)
    rebuilt = [r.getMessage() for r in caplog.records if "rebuilt" in r.getMessage()]
    assert len(rebuilt) == 1 and reason in rebuilt[0], caplog.text
    assert backend.name == "onnxruntime"
    x = structured_input(module, 6, seed=4)
    assert_equal_logits(backend.logits(x), torch_reference(module, x))
    import hashlib
    assert json.loads(sidecar.read_text())["graph_sha256"] == hashlib.sha256(graph.read_bytes()).hexdigest()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), cache_dir=cache)
    assert "rebuilt" not in caplog.text


def test_the_same_model_id_with_other_weights_gets_its_own_graph(tmp_path):
    a, b = trained_like_dcnn(seed=1), trained_like_dcnn(seed=2)
    x = structured_input(a, 6, seed=5)
    for module in (a, b, a):
        backend = InferenceBackend.for_module(module, "dcnn-reused-id", (6, WINDOW), cache_dir=tmp_path)
        assert_equal_logits(backend.logits(x), torch_reference(module, x))
    assert len(list(tmp_path.glob("*.onnx"))) == 2


def test_the_cache_keeps_the_most_recently_used_graphs_and_nothing_else_is_touched(tmp_path, monkeypatch):
    import fault_monitor.inference.graph_cache as graph_cache
    monkeypatch.setattr(graph_cache, "MAX_ENTRIES", 2)
    bystander = tmp_path / "someone-elses.onnx"
    bystander.write_bytes(b"not ours")
    models = [trained_like_dcnn(seed=s) for s in (11, 12, 13)]
    InferenceBackend.for_module(models[0], "m0", (6, WINDOW), cache_dir=tmp_path)
    InferenceBackend.for_module(models[1], "m1", (6, WINDOW), cache_dir=tmp_path)
    InferenceBackend.for_module(models[0], "m0", (6, WINDOW), cache_dir=tmp_path)   # m0 used again: m1 is oldest
    InferenceBackend.for_module(models[2], "m2", (6, WINDOW), cache_dir=tmp_path)
    kept = sorted(p.name.split("-")[0] for p in tmp_path.glob("m*.onnx"))
    assert kept == ["m0", "m2"] and not list(tmp_path.glob("m1-*"))
    assert bystander.read_bytes() == b"not ours"


def test_an_unwritable_cache_directory_keeps_the_graph_in_memory(module, tmp_path, caplog):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")   # mkdir below it fails for root too, unlike a chmod
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        backend = InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), cache_dir=blocker / "cache")
    assert backend.name == "onnxruntime" and "in memory" in backend.describe()
    assert "not writable" in caplog.text
    x = random_input(module, 6, seed=6)
    assert_equal_logits(backend.logits(x), torch_reference(module, x))


FALLBACK_SCRIPT = textwrap.dedent("""
    import importlib.abc, json, logging, sys
    blocked = set(sys.argv[1].split(","))
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.split(".")[0] in blocked:
                raise ImportError(f"No module named {name!r} (blocked by the test)")
    sys.meta_path.insert(0, Block())
    logging.basicConfig(level=logging.INFO, format="LOG %(name)s %(levelname)s %(message)s")
    import numpy as np, torch
    sys.path.insert(0, sys.argv[2])
    from test_inference import trained_like_dcnn, structured_input
    from fault_monitor.inference import BackendUnavailable, InferenceBackend
    module = trained_like_dcnn()
    x = structured_input(module, 6, seed=0)
    backends = [InferenceBackend.for_module(module, "dcnn-test", (6, 256), cache_dir=sys.argv[3]) for _ in range(2)]
    try:
        InferenceBackend.for_module(module, "dcnn-test", (6, 256), prefer="onnx", cache_dir=sys.argv[3])
        onnx_refused = ""
    except BackendUnavailable as exc:
        onnx_refused = str(exc)
    with torch.inference_mode():
        reference = module(torch.from_numpy(x)).numpy()
    print(json.dumps({"names": [b.name for b in backends], "describe": backends[0].describe(),
                      "error": max(float(np.abs(b.logits(x) - reference).max()) for b in backends),
                      "onnx_refused": onnx_refused}))
""")


@pytest.mark.parametrize("blocked", ["onnxruntime", "onnx", "onnx,onnxruntime"])
def test_without_onnx_runtime_inference_falls_back_to_torch_and_says_why_once(tmp_path, blocked):
    proc = subprocess.run([sys.executable, "-c", FALLBACK_SCRIPT, blocked, str(Path(__file__).parent),
                           str(tmp_path)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["names"] == ["torch", "torch"]
    assert result["error"] <= LOGIT_TOLERANCE * 10
    assert "not importable" in result["onnx_refused"]
    lines = [line for line in proc.stderr.splitlines() if line.startswith(f"LOG {LOGGER}")]
    assert len(lines) == 1, proc.stderr
    assert "ONNX Runtime unavailable" in lines[0] and "blocked by the test" in lines[0]
    assert "inference through torch" in lines[0] and "onnxruntime unavailable" in result["describe"]
    assert not list(tmp_path.glob("*.onnx"))


def test_bad_arguments_are_refused_clearly(module, tmp_path):
    backend = InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), cache_dir=tmp_path)
    with pytest.raises(ValueError, match=r"input of shape \(6, 5, 256\); this model takes \(batch, 6, 256\)"):
        backend.logits(np.zeros((6, 5, WINDOW), np.float32))
    empty = backend.logits(np.zeros((0, 6, WINDOW), np.float32))
    assert empty.shape == (0, 10) and empty.dtype == np.float32
    with pytest.raises(ValueError, match="prefer='gpu'"):
        InferenceBackend.for_module(module, "dcnn-test", (6, WINDOW), prefer="gpu", cache_dir=tmp_path)
    training = trained_like_dcnn().train()
    with pytest.raises(ValueError, match="training mode"):
        InferenceBackend.for_module(training, "dcnn-test", (6, WINDOW), cache_dir=tmp_path)
    assert isinstance(BackendUnavailable("x"), RuntimeError)


def test_default_cache_directory(monkeypatch, tmp_path):
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "fault_monitor" / "onnx"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "explicit"))
    assert default_cache_dir() == tmp_path / "explicit"


def test_bench_inference_times_any_dcnn_and_refuses_bad_input_by_name(tmp_path, monkeypatch, capsys):
    """bench_inference read models/dcnn.pt only (no --model): a lead could not be timed by the same bench."""
    import torch

    from conftest import REPO, load_script
    from model_fixtures import write_untrained_model

    monkeypatch.syspath_prepend(str(REPO / "bench"))
    bench = load_script(REPO / "bench" / "bench_inference.py")
    shipped = bench.network()
    meta = json.loads((REPO / "models" / "dcnn.json").read_text())
    weights = torch.load(REPO / "models" / "dcnn.pt", map_location="cpu", weights_only=True)
    assert (shipped.window, shipped.in_channels) == (meta["window"], meta["channels"])
    assert all(torch.equal(shipped.state_dict()[k], v) for k, v in weights.items())
    lead = bench.network(write_untrained_model(tmp_path / "lead.pt"))
    assert lead.window > 0 and not torch.equal(next(lead.parameters()), next(shipped.parameters()))
    for args, expected in [(["--model", str(tmp_path / "none.pt")], "none.pt: model file not found"),
                           (["--repeats", "0"], "--repeats must be >= 1"),
                           (["--tag", "../x"], "letters, digits")]:
        with pytest.raises(SystemExit) as exit_info:
            bench.main(args)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and expected in err and "Traceback" not in err, (args, err)
