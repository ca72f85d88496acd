"""`demo` (make demo): two real processes, a live table, a summary, a clean Ctrl-C."""

import signal
import subprocess
import time

from conftest import executable, wait_for
from model_fixtures import write_untrained_model


def children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def alive(pid: int) -> bool:
    return subprocess.run(["ps", "-p", str(pid)], capture_output=True).returncode == 0


def test_demo_runs_both_processes_and_prints_the_summary(tmp_path, ros_env):
    model = write_untrained_model(tmp_path / "m.pt")
    schedule = tmp_path / "s.yaml"
    schedule.write_text("faults:\n  - {at: 2.0, joint: wrist1_joint, label: F6}\n")
    result = subprocess.run([executable("demo"), "--duration", "6", "--model", str(model), "--schedule", str(schedule),
                             "--log-dir", str(tmp_path / "logs")], env=ros_env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert "sim_joint + monitor" in out and "summary" in out
    assert "wrist1_joint" in out and "F6" in out          # the live table and the injected fault
    assert "detected" in out and "false alarms" in out
    assert (tmp_path / "logs" / "monitor.log").exists() and (tmp_path / "logs" / "sim_joint.log").exists()


def test_ctrl_c_stops_both_processes_cleanly(tmp_path, ros_env):
    model = write_untrained_model(tmp_path / "m.pt")
    demo = subprocess.Popen([executable("demo"), "--duration", "60", "--model", str(model),
                             "--log-dir", str(tmp_path / "logs")], env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for(lambda: len(children_of(demo.pid)) == 2, 30)
        kids = children_of(demo.pid)
        time.sleep(6.0)
        demo.send_signal(signal.SIGINT)
        out, _ = demo.communicate(timeout=60)
    finally:
        if demo.poll() is None:
            demo.kill()
    assert demo.returncode == 0, out
    assert "summary (interrupted)" in out and "Traceback" not in out
    assert wait_for(lambda: not any(alive(p) for p in kids), 15), "sim_joint or monitor left running"
