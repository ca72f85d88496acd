"""The ONNX graph derived from a model: exported from the torch module, cached on disk.

The model file (a state_dict) stays the source of truth; the graph is a derived artefact,
named after the model and keyed by a digest of everything it was made from: the weights
themselves (every tensor of the state_dict, so a reused model_id cannot fetch another
model's graph), the input shape, the form exported (lean or plain) and the torch, onnx and
onnxruntime versions. Beside `<name>.onnx` lies `<name>.json` with that key and the graph's
SHA-256; both are written atomically (temporary file, then rename), the JSON last, so a
reader sees a complete pair or none. A graph whose sidecar is missing, whose key differs or
whose bytes do not hash to the recorded SHA-256 is reported with the reason and rebuilt.
The directory keeps the MAX_ENTRIES most recently used graphs (each model, each retrained
weight set, makes one); files not ours are never touched.
Whether a graph's logits match torch's is checked by the caller (factory.py), on every load.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

CACHE_ENV = "FAULT_MONITOR_CACHE_DIR"
OPSET = 17
INPUT_NAME, OUTPUT_NAME = "input", "logits"
FORMAT = "fault_monitor.onnx_graph/1"
MAX_ENTRIES = 32   # graphs kept per directory; the least recently used go first (every model makes one)


def default_cache_dir() -> Path:
    """$FAULT_MONITOR_CACHE_DIR, else $XDG_CACHE_HOME/fault_monitor/onnx, else ~/.cache/fault_monitor/onnx."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fault_monitor" / "onnx"


def state_digest(module: nn.Module) -> str:
    """SHA-256 over every tensor of the module's state_dict (names, dtypes, shapes, values)."""
    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        digest.update(t.view(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


@dataclass(frozen=True)
class GraphKey:
    """What a cached graph was derived from; any difference means another graph."""

    model_id: str
    state_sha256: str
    input_shape: tuple[int, ...]   # the graph's input, batch axis excluded
    form: str                      # "lean" or "plain", with the lowering's version
    versions: tuple[tuple[str, str], ...]

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.as_json(), sort_keys=True).encode()).hexdigest()

    @property
    def file_stem(self) -> str:
        safe = re.sub(r"[^A-Za-z0-9._-]+", "_", self.model_id)[:64] or "model"
        return f"{safe}-{self.form.split('/')[0]}-{self.digest[:16]}"

    def as_json(self) -> dict:
        d = asdict(self)
        d["input_shape"] = list(self.input_shape)
        d["versions"] = dict(self.versions)
        return d


def export_graph(network: nn.Module, example: torch.Tensor) -> bytes:
    """ONNX bytes of `network` (eval mode) with a dynamic batch axis."""
    buffer = io.BytesIO()
    dynamic = {INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}}
    with torch.no_grad(), warnings.catch_warnings():
        # The TorchScript exporter warns that it is deprecated; its graph is the one measured.
        warnings.simplefilter("ignore")
        torch.onnx.export(network, (example,), buffer, dynamo=False, input_names=[INPUT_NAME],
                          output_names=[OUTPUT_NAME], dynamic_axes=dynamic, opset_version=OPSET,
                          do_constant_folding=True)
    return buffer.getvalue()


class GraphCache:
    """One directory of derived graphs; `directory` None: the default."""

    def __init__(self, directory: Path | None = None) -> None:
        self.directory = Path(directory) if directory is not None else default_cache_dir()

    def paths(self, key: GraphKey) -> tuple[Path, Path]:
        stem = self.directory / key.file_stem
        return stem.with_suffix(".onnx"), stem.with_suffix(".json")

    def load(self, key: GraphKey) -> tuple[bytes | None, str]:
        """(graph bytes, "") when a complete, intact graph for `key` is cached; else (None, why not)."""
        graph_path, sidecar_path = self.paths(key)
        if not graph_path.exists() and not sidecar_path.exists():
            return None, "not cached"
        try:
            sidecar = json.loads(sidecar_path.read_text())
            graph = graph_path.read_bytes()
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            return None, f"unreadable cache entry ({type(exc).__name__}: {exc})"
        if not isinstance(sidecar, dict) or sidecar.get("format") != FORMAT:
            return None, f"{sidecar_path.name} is not a graph description"
        if sidecar.get("key") != key.as_json():
            return None, f"{sidecar_path.name} describes another model or version"
        actual = hashlib.sha256(graph).hexdigest()
        if actual != sidecar.get("graph_sha256"):
            recorded = str(sidecar.get("graph_sha256"))[:12]
            return None, f"{graph_path.name} is damaged (SHA-256 {actual[:12]}, recorded {recorded})"
        try:
            os.utime(graph_path)   # recently used: pruned last
        except OSError:
            pass
        return graph, ""

    def store(self, key: GraphKey, graph: bytes) -> tuple[Path | None, str]:
        """Write graph and sidecar atomically; (path, "") or (None, why the directory refused)."""
        graph_path, sidecar_path = self.paths(key)
        sidecar = {"format": FORMAT, "key": key.as_json(), "graph_sha256": hashlib.sha256(graph).hexdigest(),
                   "graph_bytes": len(graph)}
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            _write_atomically(graph_path, graph)
            _write_atomically(sidecar_path, (json.dumps(sidecar, indent=2) + "\n").encode())
        except OSError as exc:
            return None, f"{self.directory} is not writable ({exc.strerror or exc})"
        self.prune(keep=graph_path)
        return graph_path, ""

    def prune(self, keep: Path) -> None:
        """Delete our least recently used graphs beyond MAX_ENTRIES.

        Ours: a sidecar in our format beside them; other files in the directory are never touched.
        """
        ours = []
        for path in self.directory.glob("*.onnx"):
            try:
                if path != keep and json.loads(path.with_suffix(".json").read_text()).get("format") == FORMAT:
                    ours.append((path.stat().st_mtime, path))
            except (OSError, ValueError, AttributeError):
                continue
        for _, stale in sorted(ours, reverse=True)[max(0, MAX_ENTRIES - 1):]:
            for path in (stale, stale.with_suffix(".json")):
                try:
                    path.unlink(missing_ok=True)
                except OSError:
                    pass


def _write_atomically(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)   # mkstemp's 0600 would hide the graph from a service sharing the directory
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
