"""tools/model_card.py: models/README.md is what its sources say, for one network or an ensemble."""

import json

import pytest

from conftest import REPO, load_script

EVALUATION = REPO / "results" / "eval_unseen" / "metrics.json"


@pytest.fixture
def card_tool():
    return load_script(REPO / "tools" / "model_card.py")


def shipped_meta() -> dict:
    return json.loads((REPO / "models" / "dcnn.json").read_text())


def test_the_shipped_card_is_written_from_the_shipped_metadata(card_tool):
    """A retrained or re-pointed model without `tools/model_card.py` rerun leaves a stale card: caught here."""
    evaluation = json.loads(EVALUATION.read_text())
    limits = (REPO / "models" / "limits.md").read_text()
    written = card_tool.card(shipped_meta(), evaluation, limits)
    assert written == (REPO / "models" / "README.md").read_text(), "models/README.md is stale: rerun " \
        "`.venv/bin/python tools/model_card.py --eval results/eval_unseen/metrics.json`"
    assert evaluation["model"]["model_id"] == shipped_meta()["model_id"], \
        "results/eval_unseen/ scored another model: rerun `make evaluate`, then tools/model_card.py"
    # per class, both readings: the network's word and the windows as the monitor counts them
    read = evaluation["monitor_window_labels"]["observable_per_class_recall"]
    assert f"F6 {100 * read['F6']:.1f}" in written.split("As the monitor counts each window")[1].split("\n")[0]
    assert "Observable recall per class, the network's word: F1 " in written


def test_an_ensemble_card_names_each_member_and_how_to_rebuild_it(card_tool):
    meta = shipped_meta()
    first = {"model_id": "dcnn-aaaaaaaaaaaa", "sha256": "a" * 64, "seed": 0, "best_epoch": 21,
             "command": "train --data d --out m0.pt --seed 0"}
    second = first | {"model_id": "dcnn-bbbbbbbbbbbb", "seed": 1, "best_epoch": 27,
                      "command": "train --data d --out m1.pt --seed 1"}
    meta = meta | {"members": [first, second], "metrics": {},
                   "command": "tools/ensemble_models.py --members m0.pt m1.pt --out models/dcnn.pt"}
    text = card_tool.card(meta, None, "")
    assert "an ensemble of 2 networks" in text and "seeds 0, 1" in text
    assert "`dcnn-aaaaaaaaaaaa` seed 0, best epoch 21; `dcnn-bbbbbbbbbbbb` seed 1, best epoch 27" in text
    reproduce = text.split("## Reproduce")[1].split("##")[0]
    for command in (first["command"], second["command"], meta["command"]):
        assert command in reproduce
    # The first member's own test figures are not the ensemble's: the card says how to score it instead.
    assert "Not recorded for an ensemble" in text and "| F1 | sensor_gain |" not in text
