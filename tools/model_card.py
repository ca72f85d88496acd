"""Write models/README.md (the model card) from models/dcnn.json and an `evaluate` run.

    .venv/bin/evaluate --data data/unseen --out results/eval_unseen      # an independent test set
    .venv/bin/python tools/model_card.py --eval results/eval_unseen/metrics.json
Every figure in the card comes from those two files.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fault_monitor.labels import CODES
from fault_monitor.metrics import confusion_table, hidden_share_table, per_class_table, recall_text, script_lines
from fault_monitor.model_io import describe_operating_point
from fault_monitor.resources import SOURCE_ROOT as REPO


def operating_point_line(meta: dict) -> str:
    point = meta["operating_point"]
    line = f"alpha {point['alpha']:g}, {point['chosen_by']}"
    if point.get("class_alpha") is not None:
        line = f"{describe_operating_point(point)}: alpha {point['alpha']:g} ({point['chosen_by']}), " \
               f"the classes in brackets at their own power ({point['class_alpha_chosen_by']})"
    return line


def reproduce_operating_point(meta: dict) -> list[str]:
    """Return the line `make model` runs after training when the model has class-wise powers."""
    point = meta.get("operating_point") or {}
    if point.get("class_alpha") is None:
        return []
    powers = " ".join(f"{code}={alpha:g}" for code, alpha in zip(CODES, point["class_alpha"]))
    return [f"                    # then tools/set_operating_point.py --model models/dcnn.pt --class-alpha {powers}"]


def what_it_is(meta: dict) -> str:
    """One network, or an ensemble of several (tools/ensemble_models.py: the mean of their log-probabilities)."""
    dcnn = "the seed paper's DCNN (six Conv1d/BN/ReLU/MaxPool blocks, dropout 0.5, FC 100, 10 outputs)"
    members = meta.get("members")
    if not members:
        return dcnn
    return (f"an ensemble of {len(members)} networks of {dcnn}, trained on the same episodes at seeds "
            f"{', '.join(str(m['seed']) for m in members)}; its label is the argmax of the mean of their "
            "log-probabilities (classifiers/ensemble.py)")


def reproduce_lines(meta: dict) -> list[str]:
    """Return what `make model` runs: each member's training and the join, or the one network's."""
    members = meta.get("members")
    if not members:
        return ["    make model      # " + meta.get("command", "train ...")]
    return ["    make model      # " + members[0].get("command", "train ..."),
            *[f"                    # {m.get('command', 'train ...')}" for m in members[1:]],
            f"                    # {meta.get('command', 'tools/ensemble_models.py ...')}"]


def training_lines(meta: dict) -> list[str]:
    t = meta["training"]
    shared = (f"- Training: Adam lr {t['lr']}, x{t['lr_decay']} per epoch, L2 {t['weight_decay']}, batch "
              f"{t['batch_size']}, up to {t['max_per_class']} windows per class per epoch (class-balanced), early "
              f"stopping (patience {t['patience']}) on validation loss")
    members = meta.get("members")
    if not members:
        return [f"{shared}: {t['epochs_run']} epochs, best {t['best_epoch']}, {t['seconds']:.0f} s on this machine, "
                f"seed {t['seed']}."]
    return [f"{shared}, each member: " + "; ".join(
        f"`{m['model_id']}` seed {m['seed']}, best epoch {m['best_epoch']}" for m in members) + "."]


def test_split_lines(meta: dict) -> list[str]:
    test = (meta.get("metrics") or {}).get("test")
    if not test:
        # An ensemble's metadata drops its first member's test figures (model_ensemble.py): they were not its own.
        return ["## Test split of the training dataset", "",
                "Not recorded for an ensemble: `evaluate --data <the training dataset> --split test` scores it.", ""]
    return ["## Test split of the training dataset (episodes never seen in training)", "",
            f"At the operating point chosen in training (alpha {meta['operating_point']['alpha']:g} for every "
            "class).", "", per_class_table(test), "", confusion_table(test), "",
            *script_lines(test, test.get("observability")), ""]


def observable_recall_lines(evaluation: dict) -> list[str]:
    """Per class on the observable windows: the network's word, and the windows as the monitor counts them."""
    observable = evaluation.get("observability")
    if not observable:
        return []
    lines = ["Observable recall per class, the network's word: "
             f"{recall_text(observable['observable_per_class_recall'])}.", ""]
    read = evaluation.get("monitor_window_labels")
    if read:
        lines += ["As the monitor counts each window (observability.window_label: a sensor offset claim the "
                  "window's data exclude reads as its healthy twin): observable balanced "
                  f"{100 * read['observable_balanced_accuracy']:.2f} %, set accuracy {100 * read['set_accuracy']:.2f} "
                  f"%, per class {recall_text(read['observable_per_class_recall'])}.", ""]
    return lines


def card(meta: dict, evaluation: dict | None, extra: str) -> str:
    d = meta["dataset"]
    lines = [
        "# Model card: models/dcnn.pt",
        "",
        f"`{meta['model_id']}` — {what_it_is(meta)}, N1 = {meta['window']} samples (1 kHz), input "
        f"`{meta['input']['kind']}`"
        f"{' with the context of every joint' if meta['input'].get('context') else ''} ({meta['channels']} channels), "
        f"{Path(REPO / 'models/dcnn.pt').stat().st_size / 1e6:.2f} MB. Code version {meta['code_version']}.",
        "",
        "## Reproduce",
        "",
        *reproduce_lines(meta),
        *reproduce_operating_point(meta),
        "",
        "## Data and protocol",
        "",
        f"- Protocol `{meta['protocol']}`: {d['episodes']} simulated episodes (dataset seed {d['seed']}, "
        f"code {d['code_version']}), randomised trajectories, payload 0-3 kg, noise x0.5-2, severities, onset "
        "times and faulted joint, plant-versus-model mismatch uniform in 0-10 % per episode, each episode's "
        "plant identified from its own healthy commissioning run (sim_joint/protocols.py, calibration_run.py).",
        f"- Windows without /joint_commands: {d.get('command_dropout', 0):.0%} of the training windows "
        "(the sensor-side diagnosis).",
        "- Labels: where the physics hides a fault (observability.py), the window is trained on its "
        "invisible twin (a sensor offset on shoulder_joint after its onset is F10); residual noise and the "
        "observability floors are calibrated on healthy training episodes and stored in dcnn.json.",
        f"- Split {d['split']}: windows train {d['windows']['train']}, validation {d['windows']['val']}, "
        f"test {d['windows']['test']}; training windows every {meta['hop_train']} samples; a window straddling "
        f"a label change counts only if the new label covers >= {d['min_label_fraction']:.0%} of it.",
        f"- Normalisation from the training split only: {meta['normalisation']['kind']} "
        f"({meta['normalisation']['computed_on']}), stored in the state_dict and here.",
        *training_lines(meta),
        f"- Operating point (the class prior to a power, added to the logits): {operating_point_line(meta)}.",
        "",
        *test_split_lines(meta),
    ]
    if evaluation:
        ds = evaluation["dataset"]
        lines += [f"## An independent dataset (protocol {ds['protocol']}, seed {ds['seed']}, {ds['episodes']} "
                  f"episodes, all windows)", "",
                  f"    evaluate --data <that dataset> --split {ds['split']} --hop {ds['hop']}", "",
                  f"At the operating point {evaluation.get('operating_point_classes', 'of the model')}.", "",
                  per_class_table(evaluation), "", confusion_table(evaluation), "",
                  *script_lines(evaluation, evaluation.get("observability")), "",
                  *observable_recall_lines(evaluation),
                  "Fault recall by joint: " + ", ".join(f"{j} {100 * v:.1f} %" for j, v in
                                                        evaluation["fault_recall_by_joint"].items()), ""]
        by_joint = (evaluation.get("observability") or {}).get("hidden_share_by_joint")
        if by_joint:
            lines += ["Per joint, the % of each fault class's windows that the physics cannot tell from a twin "
                      "(observability.py, on the same windows):", "", hidden_share_table(by_joint), ""]
    lines += [extra.strip(), ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--eval", type=Path, default=None, help="metrics.json written by evaluate --out")
    parser.add_argument("--limits", type=Path, default=REPO / "models" / "limits.md",
                        help="hand-written known limits appended to the card")
    args = parser.parse_args()
    meta = json.loads((REPO / "models" / "dcnn.json").read_text())
    evaluation = json.loads(args.eval.read_text()) if args.eval else None
    extra = args.limits.read_text() if args.limits.exists() else ""
    (REPO / "models" / "README.md").write_text(card(meta, evaluation, extra))
    print("wrote models/README.md")


if __name__ == "__main__":
    main()
