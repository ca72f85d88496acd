"""Saving and loading models; every refusal names the file and the problem."""

import json

import numpy as np
import pytest
import torch

from model_fixtures import write_untrained_model

from fault_monitor.fusion import Fusion
from fault_monitor.model_io import ModelLoadError, load_model, metadata_path


@pytest.fixture
def model_path(tmp_path):
    return write_untrained_model(tmp_path / "m.pt")


def test_round_trip_gives_the_same_outputs(model_path):
    a = load_model(model_path)
    b = load_model(model_path)
    x = np.random.default_rng(0).standard_normal((3, 2, 256)).astype(np.float32)
    np.testing.assert_array_equal(a.predict_proba(x), b.predict_proba(x))
    assert a.window == 256 and a.fusion.mode == "two_channel"
    assert a.model_id.startswith("dcnn-")
    p = a.predict_proba(x)
    np.testing.assert_allclose(p.sum(1), 1.0, rtol=1e-5)


def test_missing_file(tmp_path):
    with pytest.raises(ModelLoadError, match=r"nothere\.pt: model file not found"):
        load_model(tmp_path / "nothere.pt")


def test_missing_metadata(model_path):
    metadata_path(model_path).unlink()
    with pytest.raises(ModelLoadError, match="metadata file not found"):
        load_model(model_path)


def test_truncated_file(model_path):
    data = model_path.read_bytes()
    model_path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelLoadError, match="truncated or corrupted"):
        load_model(model_path)


def test_corrupted_bytes_are_caught_by_the_hash(model_path):
    data = bytearray(model_path.read_bytes())
    # flip bytes inside a tensor's storage (late in the zip), leaving the archive readable
    for i in range(len(data) - 600, len(data) - 560):
        data[i] ^= 0x55
    model_path.write_bytes(bytes(data))
    with pytest.raises(ModelLoadError, match="truncated or corrupted|SHA-256 differs"):
        load_model(model_path)


def test_pickled_code_is_refused(tmp_path, model_path):
    class Payload:
        def __reduce__(self):
            return (print, ("this would run on load",))

    evil = tmp_path / "evil.pt"
    torch.save({"weights": torch.zeros(2), "surprise": Payload()}, evil)
    meta = json.loads(metadata_path(model_path).read_text())
    metadata_path(evil).write_text(json.dumps(meta))
    with pytest.raises(ModelLoadError, match="pickled code"):
        load_model(evil)


def test_metadata_mismatches(model_path):
    with pytest.raises(ModelLoadError, match="window N1 = 256, expected 1024"):
        load_model(model_path, expect_window=1024)
    with pytest.raises(ModelLoadError, match="fusion"):
        load_model(model_path, expect_fusion=Fusion(mode="fused"))
    meta = json.loads(metadata_path(model_path).read_text())
    meta["labels"] = meta["labels"][:-1]
    metadata_path(model_path).write_text(json.dumps(meta))
    with pytest.raises(ModelLoadError, match="another label set"):
        load_model(model_path)


def test_weights_that_do_not_fit_the_declared_shape(model_path):
    meta = json.loads(metadata_path(model_path).read_text())
    meta["window"] = 512
    metadata_path(model_path).write_text(json.dumps(meta))
    with pytest.raises(ModelLoadError, match="do not fit"):
        load_model(model_path)


def test_corrupt_metadata(model_path):
    metadata_path(model_path).write_text("{not json")
    with pytest.raises(ModelLoadError, match="corrupt metadata"):
        load_model(model_path)
