"""The comparison's stages; each writes results/*.md and .csv.

Every method per protocol, the DCNN's inputs, its seeds, the seed paper's optimiser,
re-timing, and the combined report.

Every stage trains through runs.train_run, so a run shared by stages (the DCNN on the
shipped input, seed 0, is in the comparison, the variants, the seeds and the sweep) is
trained once.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from fault_monitor.comparison.runs import Run, find_run, inference_timing, test_windows, train_run
from fault_monitor.comparison.scores import by_joint
from fault_monitor.comparison.settings import (INPUTS, NEW_INPUT, OLD_INPUT, PROTOCOL_HOP, PROTOCOL_TEXT, Settings,
                                               command_line, load_average, utc_now)
from fault_monitor.comparison.store import WindowStore
from fault_monitor.comparison.tables import (FIGURE_HEADER, figure_cells, header, mismatch_text, number, pct,
                                             recall_table, recipe_text, run_row, split_notes, write_csv,
                                             write_markdown)
from fault_monitor.labels import CODES
from fault_monitor.metrics import ceiling
from fault_monitor.train import DEFAULT_WINDOW

PREVIOUS = Path("previous/compare_methods.csv")      # under results/: the runs before the residual input


def method_runs(settings: Settings, store: WindowStore, protocol: str, train: bool = True) -> list[tuple[str, Run]]:
    """Return the runs of every method on the shipped input, and of the DCNN on the previous input.

    N1 = DEFAULT_WINDOW, seed 0 (train=False: only the runs already cached).
    """
    cases = [(f"{m} (e)", m, NEW_INPUT) for m in settings.methods]
    if "DCNN" in settings.methods:
        cases.append(("DCNN (c)", "DCNN", OLD_INPUT))
    get = train_run if train else find_run
    runs = [(text, get(settings, store, protocol, method, variant=variant)) for text, method, variant in cases]
    return [(text, run) for text, run in runs if run is not None]


def stage_runs(settings: Settings, store: WindowStore, asked: tuple[str, ...],
               cases: list[dict]) -> dict[str, list[Run]]:
    """Return each protocol's runs of `cases` (keyword arguments of train_run) for a stage's report.

    The asked protocols are trained where not cached; every other protocol is reported too when
    all its runs are cached, so a stage rerun on one protocol keeps the others in its report.
    """
    runs: dict[str, list[Run]] = {}
    for protocol in PROTOCOL_HOP:
        if protocol in asked:
            runs[protocol] = [train_run(settings, store, protocol, "DCNN", **case) for case in cases]
        elif store.available(protocol):
            cached = [find_run(settings, store, protocol, "DCNN", **case) for case in cases]
            if all(run is not None for run in cached):
                runs[protocol] = cached  # type: ignore[assignment]
    return runs


def cost_cells(run: Run) -> str:
    r = run.result
    fit, timing = r.get("fit") or {}, r.get("timing") or {}
    epochs = f"{fit['epochs_run']} / {r['config']['epochs']}" if r.get("config") and fit.get("epochs_run") else "–"
    six = timing.get("batch6_ms")
    large = timing.get("per_window_large_us")
    return (f"{r.get('train_s', float('nan')):.0f} | {epochs} | {'–' if six is None else f'{six:.2f}'} | "
            f"{'–' if large is None else f'{large:.0f}'} |")


def stage_methods(settings: Settings, store: WindowStore, protocol: str, started: float, load: str) -> None:
    runs = method_runs(settings, store, protocol)
    write_csv(settings.results / f"compare_{protocol}.csv", [run_row(r) for _, r in runs])
    notes = [split_notes(runs[0][1]), "",
             f"Input {INPUTS[NEW_INPUT].text} for every method, the same windows for all; DCNN on "
             f"{INPUTS[OLD_INPUT].text}, on the same episodes and split rule. Figures against the injected truth; "
             "observable: windows whose truth has no indistinguishable twin; set accuracy: fault windows whose "
             "truth lies in the predicted label's ambiguity set. Network output = argmax of the raw softmax (no "
             "operating point) for every method. Training recipes:", ""]
    notes += [f"- {text}: {recipe_text(run)}" for text, run in runs]
    lines = header(f"Methods on the {PROTOCOL_TEXT[protocol]}", settings, load, time.perf_counter() - started, notes)
    lines += ["| method (input) " + FIGURE_HEADER + " train s | epochs run / max | infer ms / 6 windows | "
              "µs / window (batch 512) |", "|---" * 10 + "|"]
    lines += [f"| {text} " + figure_cells(run.figures) + " " + cost_cells(run) for text, run in runs]
    lines += ["", "Recall % per class, against the injected truth (test split):", ""]
    lines += recall_table(runs, "method")
    lines += ["", "Recall % per class over observable windows:", ""]
    lines += recall_table(runs, "method", observable=True)
    lines += [""] + joint_tables(store, protocol, runs) + [""] + ceiling_lines(store, runs[0][1])
    write_markdown(settings.results / f"compare_{protocol}.md", lines)


def joint_tables(store: WindowStore, protocol: str, runs: list[tuple[str, Run]]) -> list[str]:
    """Accuracy per target joint for every run, and the shipped-input DCNN's recall per joint and class."""
    names = [n.removesuffix("_joint") for n in store.dataset(protocol).header["joint_names"]]
    lines = ["Accuracy % by target joint (test windows of that joint, against the truth):", "",
             "| method | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    dcnn = None
    for text, run in runs:
        if not run.ok:
            continue
        joints = by_joint(run.predictions(), len(names))
        dcnn = joints if text == "DCNN (e)" else dcnn
        lines.append(f"| {text} | " + " | ".join(pct(a, 1) for a in joints["accuracy"]) + " |")
    if dcnn is not None:
        lines += ["", "DCNN (e) recall % by target joint and class:", "",
                  "| joint | " + " | ".join(CODES) + " |", "|---" * (len(CODES) + 1) + "|"]
        lines += [f"| {name} | " + " | ".join(pct(r, 0) for r in dcnn["recall"][j]) + " |"
                  for j, name in enumerate(names)]
    return lines


def ceiling_lines(store: WindowStore, run: Run) -> list[str]:
    """Return the lines on the physical ceiling of the test split (from a shipped-input run's windows)."""
    if not run.ok or run.result["variant"] not in ("d", "e"):
        return []
    p = run.predictions()
    c = ceiling(p["truth"], p["label"], p["joint"])
    names = store.dataset(run.result["protocol"]).header["joint_names"]
    twins = ", ".join(f"{code} on {names[j]}" for j, code in c["hidden_classes_by_joint"]) or "none"
    return [f"Physical ceiling of this test split: {pct(c['accuracy'])} % accuracy, {pct(c['balanced_accuracy'])} % "
            f"balanced ({c['hidden_windows']} of {c['windows']} test windows have a twin the physics cannot tell "
            f"apart: {twins}). No classifier can exceed it on these windows."]


def previous_rows(settings: Settings) -> dict[tuple[str, str], dict]:
    """(protocol, method) -> the previous comparison's CSV row (input (c), N1 = 1024, previous simulator)."""
    path = settings.results / PREVIOUS
    if not path.is_file():
        return {}
    with open(path, newline="") as f:
        return {(row["protocol"], row["method"]): row for row in csv.DictReader(f)}


def generalization_text(store: WindowStore) -> str:
    """Return what the generalization dataset is, from its header (size and mismatch vary with the command)."""
    if not store.available("generalization"):
        return "no dataset"
    d = store.identity("generalization")
    return f"{d['episodes']} episodes ({d['path']}, seed {d['seed']}) with {mismatch_text(d['mismatch'])}"


def combined_report(settings: Settings, store: WindowStore, started: float, load: str) -> None:
    """results/compare_methods.{csv,md}: both protocols side by side, from the cached runs (nothing is trained)."""
    runs = {p: dict(method_runs(settings, store, p, train=False)) if store.available(p) else {} for p in PROTOCOL_HOP}
    if not any(runs.values()):
        return
    write_csv(settings.results / "compare_methods.csv", [run_row(r) for p in runs for r in runs[p].values()])
    previous = previous_rows(settings)
    notes = [f"Every method on input {INPUTS[NEW_INPUT].text}, N1 = {DEFAULT_WINDOW}, training seed 0, the "
             "same windows for every method; DCNN (c) on the previous shipped input, same N1 and data. Paper: 60 "
             f"fixed conditions, hop 29, windows split 70/20/10 at random (leaks); generalization: "
             f"{generalization_text(store)}, hop 64, split by episode. Figures against the injected truth on the "
             "test split; observable and set figures as in compare_paper.md. 'previous': results/previous/"
             "compare_methods.md, input (c), N1 = 1024, made 2026-12-12 on the previous simulator (before the "
             "1 ms RK4 step and the mismatch), so it compares only roughly.", "",
             "Per-protocol details (recipes, costs, joints, ceiling): compare_paper.md, compare_generalization.md.",
             "", "This report is rewritten from the cached runs after every stage: 'Made by' names the invocation "
             "that last rewrote it, not the ones that trained its runs (each run's command and date: "
             "compare_methods.csv)."]
    lines = header("Fault classifiers on both protocols", settings, load, time.perf_counter() - started, notes)
    lines += ["| method (input) | paper: balanced % | observable balanced % | generalization: balanced % | observable "
              "balanced % | set accuracy % | mean set size | previous (c, N1 1024): paper / generalization "
              "balanced % |",
              "|---|---|---|---|---|---|---|---|"]
    for text in dict.fromkeys(t for p in PROTOCOL_HOP for t in runs[p]):
        pf, gf = [(runs[p][text].figures if text in runs[p] else None) or {} for p in PROTOCOL_HOP]
        method = text.split(" (")[0]
        old = [previous.get((p, method)) for p in PROTOCOL_HOP] if text.endswith("(e)") else [None, None]
        old_text = " / ".join(pct(float(o["balanced_accuracy"])) if o else "–" for o in old)
        lines.append(f"| {text} | {pct(pf.get('balanced_accuracy'))} | {pct(pf.get('observable_balanced_accuracy'))} "
                     f"| {pct(gf.get('balanced_accuracy'))} | {pct(gf.get('observable_balanced_accuracy'))} | "
                     f"{pct(gf.get('set_accuracy'))} | {number(gf.get('mean_set_size'))} | {old_text} |")
    for p in PROTOCOL_HOP:
        rows = list(runs[p].items())
        lines += ["", f"## {PROTOCOL_TEXT[p]}", "", "| method (input) " + FIGURE_HEADER, "|---" * 6 + "|"]
        lines += [f"| {text} " + figure_cells(run.figures) for text, run in rows]
        lines += ["", "Recall % per class (truth):", ""] + recall_table(rows, "method")
        lines += ["", "Recall % per class, observable windows:", ""] + recall_table(rows, "method", True)
    write_markdown(settings.results / "compare_methods.md", lines)


def stage_variants(settings: Settings, store: WindowStore, started: float, load: str) -> None:
    by_protocol = stage_runs(settings, store, settings.variant_protocols, [{"variant": v} for v in INPUTS])
    runs = {(p, v): run for p, rs in by_protocol.items() for v, run in zip(INPUTS, rs)}
    if not runs:
        return
    write_csv(settings.results / "compare_variants.csv", [run_row(r) for r in runs.values()])
    notes = [f"DCNN, N1 = {DEFAULT_WINDOW}, training seed 0, recipe {recipe_text(next(iter(runs.values())))}. "
             "The residual inputs' training windows drop the command stream at train's rate (20 %); the Eq. 12 "
             "inputs have no such option. Observable figures of the Eq. 12 inputs use the hidden modes the "
             "residual front end computes for exactly their windows' samples."]
    lines = header("DCNN input variants", settings, load, time.perf_counter() - started, notes)
    for p in by_protocol:
        rows = [(INPUTS[v].text, runs[(p, v)]) for v in INPUTS]
        lines += [f"## {PROTOCOL_TEXT[p]}", "", "| variant | channels " + FIGURE_HEADER + " train s |",
                  "|---" * 8 + "|"]
        lines += [f"| {text} | {run.result['input']['channels']} " + figure_cells(run.figures) +
                  f" {run.result.get('train_s', float('nan')):.0f} |" for text, run in rows]
        lines += ["", "Recall % per class (truth):", ""] + recall_table(rows, "variant")
        lines += ["", "Recall % per class, observable windows:", ""] + recall_table(rows, "variant", True) + [""]
    write_markdown(settings.results / "compare_variants.md", lines)


def stage_seeds(settings: Settings, store: WindowStore, started: float, load: str) -> None:
    seeds = range(min(3, settings.seeds) if settings.quick else settings.seeds)
    runs = stage_runs(settings, store, settings.seed_protocols, [{"seed": s} for s in seeds])
    if not runs:
        return
    write_csv(settings.results / "seeds_dcnn.csv", [run_row(r) for p in runs for r in runs[p]])
    notes = [f"DCNN, input {INPUTS[NEW_INPUT].text}, N1 = {DEFAULT_WINDOW}, training seeds {list(seeds)} (the "
             "initial weights and the order of the epochs' windows; the split is fixed). The seed paper reports "
             "every one of its 10 trainings above 99 %, the lowest 99.6 % (paper protocol). Observable accuracy: "
             "over the test windows whose truth has no indistinguishable twin. Ceiling: the best any classifier "
             "can reach on these test windows when twins look alike (metrics.ceiling)."]
    lines = header(f"DCNN from {len(seeds)} random initialisations", settings, load, time.perf_counter() - started,
                   notes)
    lines += ["| protocol | runs | figure | min % | mean % | max % | physical ceiling % |", "|---" * 7 + "|"]
    ceilings: list[str] = []   # after the table: a paragraph between two protocols' rows would split it
    for p, rs in runs.items():
        ok = [r for r in rs if r.ok]
        limit = ceiling(*(ok[0].predictions()[k] for k in ("truth", "label", "joint"))) if ok else {}
        for name, text in (("accuracy", "accuracy"), ("balanced_accuracy", "balanced"),
                           ("observable_accuracy", "observable accuracy"),
                           ("observable_balanced_accuracy", "observable balanced")):
            x = np.array([r.figures[name] for r in ok], dtype=float)
            bound = pct(limit.get(name)) if name in ("accuracy", "balanced_accuracy") else "100 (twins excluded)"
            lines.append(f"| {PROTOCOL_TEXT[p]} | {len(rs)} ({len(ok)} ok) | {text} | "
                         + (f"{pct(x.min())} | {pct(x.mean())} | {pct(x.max())}" if ok else "– | – | –")
                         + f" | {bound} |")
        ceilings += ([""] + [f"{PROTOCOL_TEXT[p]}: {line}" for line in ceiling_lines(store, ok[0])]) if ok else []
    lines += ceilings
    lines += ["", "| protocol | seed | accuracy % | balanced % | observable accuracy % | observable balanced % | "
              "epochs | best epoch | train s |", "|---|---|---|---|---|---|---|---|---|"]
    for p, rs in runs.items():
        for r in rs:
            t, fit = r.figures or {}, r.result.get("fit") or {}
            lines.append(f"| {p} | {r.result['seed']} | {pct(t.get('accuracy'))} | {pct(t.get('balanced_accuracy'))} "
                         f"| {pct(t.get('observable_accuracy'))} | {pct(t.get('observable_balanced_accuracy'))} | "
                         f"{fit.get('epochs_run', '–')} | {fit.get('best_epoch', '–')} | {r.result['train_s']:.0f} |")
    write_markdown(settings.results / "seeds_dcnn.md", lines)


def stage_timing(settings: Settings, store: WindowStore, started: float, load: str, rounds: int = 7) -> None:
    """Re-time the comparison's models side by side.

    Each run's own timing was taken right after its training, under whatever load the machine
    had; here the methods take turns, round after round, so a burst of load hits all of them,
    and the median over rounds is kept.
    """
    import json

    for protocol in PROTOCOL_HOP:
        runs = [run for _, run in method_runs(settings, store, protocol) if run.ok]
        test = test_windows(store.get(protocol, DEFAULT_WINDOW, NEW_INPUT), settings.quick)
        models = [(run, run.classifier()) for run in runs]
        samples: dict[str, list[dict]] = {run.directory.name: [] for run in runs}
        for _ in range(rounds):
            for run, model in models:
                windows = test if run.result["variant"] == NEW_INPUT else \
                    test_windows(store.get(protocol, DEFAULT_WINDOW, run.result["variant"]), settings.quick)
                samples[run.directory.name].append(inference_timing(model, windows, repeats=10))
        for run, _ in models:
            s = samples[run.directory.name]
            run.result["timing"] = {k: float(np.median([t[k] for t in s])) for k in s[0]} | {
                "method": f"{rounds} rounds taking turns, median; {command_line()}", "date": utc_now(),
                "load_average": load_average()}
            (run.directory / "result.json").write_text(json.dumps(run.result, indent=1) + "\n")
        stage_methods(settings, store, protocol, started, load)


SEED_PAPER_OPTIMISERS = (("project", "", {}), ("seed paper", "lr0.2_d0.99", {"lr": 0.2, "lr_decay": 0.99}),
                         ("lr 0.01 (between)", "lr0.01_d0.99", {"lr": 0.01, "lr_decay": 0.99}),
                         ("project lr, seed's slower decay", "lr0.001_d0.99", {"lr": 0.001, "lr_decay": 0.99}))


def stage_lr(settings: Settings, store: WindowStore, started: float, load: str) -> None:
    """Compare the seed's Adam (lr 0.2, x0.99 per epoch) with the project's recipe, everything else equal.

    On the paper protocol with the paper's input (a), and the generalization protocol with the
    shipped input (e).
    """
    import json

    from fault_monitor.comparison.plots import plot_lr

    runs = []
    for protocol, variant in (("paper", "a"), ("generalization", NEW_INPUT)):
        for text, tag, overrides in SEED_PAPER_OPTIMISERS:
            if protocol == "generalization" and tag in ("lr0.01_d0.99", "lr0.001_d0.99"):
                continue  # the in-between settings only on the cheap protocol
            runs.append((f"{protocol} ({variant}): {text}",
                         train_run(settings, store, protocol, "DCNN", variant=variant, tag=tag, **overrides)))
    write_csv(settings.results / "lr_adam.csv", [run_row(r) for _, r in runs])
    notes = [f"DCNN, N1 = {DEFAULT_WINDOW}, seed 0, the shipped recipe ({recipe_text(runs[0][1])}); the seed paper: "
             "Adam lr 0.2, x0.99 per epoch, everything else the same. A run whose loss turns non-finite is stopped "
             "by training.fit and reported as diverged."]
    lines = header("Adam at the seed paper's learning rate", settings, load, time.perf_counter() - started, notes)
    lines += ["| run | lr | decay | status | epochs | best epoch | best val loss " + FIGURE_HEADER, "|---" * 12 + "|"]
    for text, run in runs:
        history = (run.result.get("fit") or {}).get("history") or []
        best = min(history, key=lambda e: e["val_loss"]) if history else None
        config = run.result.get("config") or {}
        lines.append(f"| {text} | {config.get('lr')} | {config.get('lr_decay')} | {run.result['status']} | "
                     f"{len(history) or '–'} | {best['epoch'] if best else '–'} | "
                     f"{_loss(best)} " + figure_cells(run.figures))
    lines += ["", "Per-epoch curves: lr_curves.png; every epoch's figures: lr_adam.json."]
    write_markdown(settings.results / "lr_adam.md", lines)
    (settings.results / "lr_adam.json").write_text(json.dumps(
        [{"run": text, "status": r.result["status"], "config": r.result.get("config"),
          "history": (r.result.get("fit") or {}).get("history"), "error": r.result.get("error")}
         for text, r in runs], indent=1) + "\n")
    plot_lr(runs, settings.results / "lr_curves.png")


def _loss(epoch: dict | None) -> str:
    return "–" if epoch is None else f"{epoch['val_loss']:.4f}"
