"""The comparison's figures (matplotlib, Agg): balanced accuracy against SNR, and the N1 sweep."""

from __future__ import annotations

from pathlib import Path

ORDER = ("clean", "30", "20", "10")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_noise(rows: list[dict], path: Path) -> None:
    """Balanced accuracy against SNR: one panel per protocol and noise route."""
    from fault_monitor.comparison.noise import ROUTES
    from fault_monitor.comparison.settings import PROTOCOL_TEXT

    if not rows:
        return
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharey=True)
    for r, route in enumerate(ROUTES):
        for ax, protocol in zip(axes[r], dict.fromkeys(x["protocol"] for x in rows)):
            for method in dict.fromkeys(x["method"] for x in rows if x["protocol"] == protocol):
                cells = {x["snr_db"]: x["balanced_accuracy"] for x in rows if x["protocol"] == protocol
                         and x["method"] == method and x["route"] in (route, "clean")}
                keys = [k for k in ORDER if k in cells]
                ax.plot([ORDER.index(k) for k in keys], [100 * cells[k] for k in keys], "o-", label=method)
            ax.set_xticks(range(len(ORDER)), ["clean", "30 dB", "20 dB", "10 dB"])
            ax.set_title(f"{PROTOCOL_TEXT[protocol]}: noise on the {route}", fontsize=8)
            ax.grid(alpha=0.3)
        axes[r][0].set_ylabel("balanced accuracy %")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", flush=True)


def plot_sweep(rows: list[dict], path: Path) -> None:
    """Window accuracy and online detection against N1, and the delays."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return
    plt = _pyplot()
    n1 = [r["N1"] for r in ok]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.plot(n1, [100 * r["window_balanced_accuracy"] for r in ok], "o-", label="window balanced (offline)")
    a.plot(n1, [100 * r["window_observable_balanced_accuracy"] for r in ok], "o--", label="window observable balanced")
    a.plot(n1, [100 * (r["detection_rate_observable"] or 0) for r in ok], "s-",
           label="detection rate, observable onsets")
    a.set_ylabel("%")
    b.plot(n1, [r["median_delay_ms"] for r in ok], "o-", label="median detection delay")
    b.plot(n1, [r["p95_delay_ms"] for r in ok], "s--", label="p95 detection delay")
    b.plot(n1, n1, ":", color="grey", label="N1 (window fill)")
    b.set_ylabel("ms from fault onset")
    for ax in (a, b):
        ax.set_xscale("log", base=2)
        ax.set_xticks(n1, [str(x) for x in n1])
        ax.set_xlabel("window N1 (samples = ms)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("DCNN (e) on the generalization test episodes, replayed through MonitorPipeline "
                 "(hop 50, debounce 3)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", flush=True)


def plot_lr(runs: list, path: Path) -> None:
    """Training loss and validation accuracy per epoch of the optimiser runs (text, Run)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for text, run in runs:
        history = (run.result.get("fit") or {}).get("history") or []
        if not history:
            continue
        style = "-" if text.startswith("paper") else "--"
        x = [e["epoch"] for e in history]
        axes[0].plot(x, [e["train_loss"] for e in history], style, label=text)
        axes[1].plot(x, [e["val_acc"] for e in history], style, label=text)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("training cross-entropy")
    axes[1].set_ylabel("validation accuracy (balanced sample)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle("DCNN with Adam: the seed's lr 0.2 x0.99/epoch vs the project's 1e-3 x0.95/epoch", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", flush=True)
