"""worker_pool: a process holding torch, ONNX Runtime or rclpy threads never forks its workers.

fe74283's fresh clone hung in test_shipped_model: `build_windows` forked its signal workers
after `load_model` in the same process and one waited forever on a lock a thread of the
parent had held at the fork. Each check runs in a fresh interpreter: pytest's own process has
imported torch long before, and a hang must fail by its timeout, not stall the suite.
"""

import subprocess
import sys
import textwrap

TIMEOUT_S = 240


def run_python(code: str, cwd=None) -> str:
    try:
        done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                              timeout=TIMEOUT_S, cwd=cwd)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"hung for {TIMEOUT_S} s: {exc.stdout}{exc.stderr}") from None
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_jobs_run_on_forked_workers_until_a_fork_unsafe_module_is_loaded():
    out = run_python("""
        import os
        import numpy, pinocchio
        import fault_monitor.windows, sim_joint.generate_dataset   # the generators' own imports
        from fault_monitor.worker_pool import map_jobs, worker_count
        def pid(_):
            return os.getpid()
        print(worker_count(2), all(p != os.getpid() for p in map_jobs(pid, range(8), 2)))
        for name in ("torch", "onnxruntime", "rclpy"):
            __import__(name)
            print(name, worker_count(2), all(p == os.getpid() for p in map_jobs(pid, range(8), 2)))
    """).split()
    assert out == ["2", "True", "torch", "1", "True", "onnxruntime", "1", "True", "rclpy", "1", "True"]


def test_jobs_keep_their_order_or_come_as_done():
    from fault_monitor.worker_pool import map_jobs
    assert list(map_jobs(abs, [-3, 1, -2], 2)) == [3, 1, 2]
    assert sorted(map_jobs(abs, [-3, 1, -2], 2, ordered=False)) == [1, 2, 3]
    assert list(map_jobs(abs, [], 2)) == []


def test_windows_built_with_workers_after_a_model_ran_match_one_process(tmp_path):
    out = run_python(f"""
        import numpy as np, torch
        from pathlib import Path
        from fault_monitor.dataset import Dataset
        from fault_monitor.model_io import load_model
        from fault_monitor.windows import build_windows
        from sim_joint.generate_dataset import generate
        model = load_model()
        torch.ones(512, 512) @ torch.ones(512, 512)          # the intra-op pool is running
        root = Path({str(tmp_path / "d")!r})
        stats = generate("generalization", root, seed=5, num_episodes=4, workers=2, progress=False,
                         calibration=False)
        data = Dataset(root)
        one = build_windows(data, model.window, 128, model.spec, workers=1)
        for _ in range(2):                                   # twice: the hang came on a later call
            two = build_windows(data, model.window, 128, model.spec, workers=2)
            assert np.array_equal(one.signals, two.signals) and np.array_equal(one.label, two.label)
        print(len(one), len(data.records), stats["workers"])
    """).split()   # a script without a __main__ guard, as users write them: spawned workers would re-run it
    assert int(out[0]) > 0 and out[1:] == ["4", "1"]


def test_bench_windows_refuses_a_missing_dataset_by_name(tmp_path):
    from conftest import REPO
    done = subprocess.run([sys.executable, str(REPO / "bench" / "bench_windows.py"), "--data", str(tmp_path / "none")],
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 2 and "none has no dataset" in done.stderr and "Traceback" not in done.stderr
