"""Markdown and CSV of the comparison: every file says the command, date, machine and load average.

`run_row` flattens one run into a CSV row (figures, per-class recalls against the truth and
on observable windows, training and inference cost); the table helpers print the same
figures in the order the README uses: balanced, observable balanced, set accuracy, mean set size.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from fault_monitor.comparison.runs import Run
from fault_monitor.comparison.settings import Settings, command_line, load_average, machine, utc_now
from fault_monitor.labels import CODES

FIGURE_HEADER = "| accuracy % | balanced % | observable balanced % | set accuracy % | mean set size |"


def pct(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{100 * x:.{digits}f}"


def number(x: float | None, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def figure_cells(figures: dict | None) -> str:
    """Return the cells of FIGURE_HEADER for one run's figures."""
    if not figures:
        return "| – | – | – | – | – |"
    return (f"| {pct(figures['accuracy'])} | {pct(figures['balanced_accuracy'])} | "
            f"{pct(figures['observable_balanced_accuracy'])} | {pct(figures['set_accuracy'])} | "
            f"{number(figures['mean_set_size'])} |")


def header(title: str, settings: Settings, started_load: str, stage_seconds: float | None,
           notes: list[str]) -> list[str]:
    lines = [f"# {title}", "", "Made by:", "", "```", command_line(), "```", "",
             f"{utc_now()}; {machine()}; load average (1 / 5 / 15 min) {started_load} at the start of this "
             f"invocation, {load_average()} at its end (2 cores shared with other engineers' work)."]
    if stage_seconds is not None:
        lines[-1] += f" This invocation took {stage_seconds / 60:.1f} min (cached runs are not retrained)."
    if settings.quick:
        lines += ["", "**QUICK SMOKE RUN: 2 epochs, subsampled data. These numbers mean nothing.**"]
    return lines + [""] + notes + [""]


def write_markdown(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote {path}", flush=True)


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(dict.fromkeys(k for row in rows for k in row))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def _round(x: float | None, digits: int) -> float | None:
    return None if x is None else round(float(x), digits)


def run_row(run: Run) -> dict:
    r = run.result
    row = {"protocol": r["protocol"], "method": r["method"], "input": r["variant"], "N1": r["window"],
           "seed": r["seed"], "tag": r.get("tag", ""), "status": r["status"]}
    t = run.figures or {}
    for name in ("accuracy", "balanced_accuracy", "observable_accuracy", "observable_balanced_accuracy",
                 "set_accuracy", "mean_set_size", "hidden_share_of_fault_windows", "windows", "observable_windows"):
        row[name] = t.get(name)
    row |= {f"recall_{c}": (t.get("recall") or {}).get(c) for c in CODES}
    row |= {f"observable_recall_{c}": (t.get("observable_recall") or {}).get(c) for c in CODES}
    fit, timing, config = r.get("fit") or {}, r.get("timing") or {}, r.get("config") or {}
    row |= {"train_s": _round(r.get("train_s"), 1), "epochs_run": fit.get("epochs_run"),
            "best_epoch": fit.get("best_epoch"), "parameters": fit.get("parameters"),
            "epochs": config.get("epochs"), "max_per_class": config.get("max_per_class"),
            "patience": config.get("patience"), "lr": config.get("lr"), "lr_decay": config.get("lr_decay"),
            "infer_batch6_ms": _round(timing.get("batch6_ms"), 3),
            "infer_per_window_large_us": _round(timing.get("per_window_large_us"), 1),
            "train_windows": r["windows"]["train"], "val_windows": r["windows"]["val"],
            "test_windows": r["windows"]["test"], "command": r.get("command"), "date": r.get("date"),
            "machine": r.get("machine"),
            "load_average_start": r.get("load_average_start"), "error": r.get("error", "")}
    return row


def recall_table(rows: list[tuple[str, Run]], first_column: str, observable: bool = False) -> list[str]:
    """Recall % per class (against the truth; observable: over observable windows) and the balanced mean."""
    field, balanced = ("observable_recall", "observable_balanced_accuracy") if observable else \
        ("recall", "balanced_accuracy")
    lines = [f"| {first_column} | " + " | ".join(CODES) + " | balanced |", "|---" * (len(CODES) + 2) + "|"]
    for text, run in rows:
        t = run.figures
        if not t:
            lines.append(f"| {text} | " + " | ".join("–" for _ in CODES) + f" | {run.result['status']} |")
            continue
        lines.append(f"| {text} | " + " | ".join(pct(t[field][c], 1) for c in CODES) + f" | {pct(t[balanced], 1)} |")
    return lines


def recipe_text(run: Run) -> str:
    """Return the training recipe of a run, as the tables state it."""
    config = run.result.get("config")
    if not config:
        return "SVM: balanced subsample of 500 windows per class, C from (1, 10, 100) on validation"
    keep = ("epochs", "max_per_class", "patience", "lr", "lr_decay", "weight_decay", "batch_size", "threads")
    return json.dumps({k: config[k] for k in keep if k in config})


def mismatch_text(mismatch: dict | None) -> str:
    """Return a dataset header's plant/model mismatch in words (the same wording in every report)."""
    mismatch = mismatch or {}
    texts = {"uniform": f"plant/model mismatch drawn in 0-{100 * mismatch.get('max', 0):g} %",
             "fixed": f"{100 * (mismatch.get('magnitude') or 0):g} % plant/model mismatch"}
    return texts.get(mismatch.get("mode"), "no mismatch")


def split_notes(run: Run) -> str:
    r, w, ds = run.result, run.result["windows"], run.result.get("dataset") or {}
    return (f"Dataset {ds.get('path')} (seed {ds.get('seed')}, {ds.get('episodes')} episodes, code "
            f"{ds.get('code_version')}, {mismatch_text(ds.get('mismatch'))}); N1 = {r['window']}, hop {r['hop']}; "
            f"split: {r.get('split')}; windows train {w['train']}, val {w['val']}, test {w['test']}.")
