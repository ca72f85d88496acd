"""`demo` (make demo): two real processes, a live table, a summary, a clean Ctrl-C."""

import signal
import subprocess
import time

from conftest import STARTUP_S, executable, wait_for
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
    # The simulator starts only once the monitor listens: started together, the monitor (seconds of
    # start-up) missed the demo's first fault on a loaded machine.
    listening = log_stamp(tmp_path / "logs" / "monitor.log", "monitoring 6 joints")
    streaming = log_stamp(tmp_path / "logs" / "sim_joint.log", "streaming 6 joints")
    assert listening < streaming, "sim_joint streamed before the monitor was up"


def log_stamp(path, text: str) -> float:
    """Return the ROS log stamp ([INFO] [<seconds>] ...) of the first line of `path` that holds `text`."""
    line = next(line for line in path.read_text().splitlines() if text in line)
    return float(line.split("] [", 1)[1].split("]", 1)[0])


def test_a_monitor_that_cannot_start_ends_the_demo_with_its_reason_and_no_simulator(tmp_path, ros_env):
    result = subprocess.run([executable("demo"), "--duration", "6", "--model", str(tmp_path / "missing.pt"),
                             "--log-dir", str(tmp_path / "logs")], env=ros_env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 1
    assert "monitor exited with code" in result.stderr and "missing.pt" in result.stderr
    assert not (tmp_path / "logs" / "sim_joint.log").exists() and "Traceback" not in result.stderr


def test_offline_demo_runs_the_same_simulation_through_the_pipeline(tmp_path):
    model = write_untrained_model(tmp_path / "m.pt")
    schedule = tmp_path / "s.yaml"
    schedule.write_text("faults:\n  - {at: 1.0, joint: wrist1_joint, label: F6}\n  - {at: 9.0, joint: wrist1_joint, "
                        "label: F3}\n")
    result = subprocess.run([executable("demo"), "--offline", "--duration", "2", "--model", str(model), "--schedule",
                             str(schedule), "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "summary (offline)" in result.stdout and "wrist1_joint     F6" in result.stdout
    assert "F3" not in result.stdout.split("summary (offline)")[1]   # after the end: not scheduled
    assert (tmp_path / "logs" / "demo.mcap").is_file()


def test_ctrl_c_stops_both_processes_cleanly(tmp_path, ros_env):
    model = write_untrained_model(tmp_path / "m.pt")
    demo = subprocess.Popen([executable("demo"), "--duration", "60", "--model", str(model),
                             "--log-dir", str(tmp_path / "logs")], env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for(lambda: len(children_of(demo.pid)) == 2, STARTUP_S)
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


def test_a_bad_schedule_is_refused_before_any_process_starts(tmp_path):
    """It had started the monitor, printed sim_joint's refusal, then an empty table and summary (exit 1)."""
    texts = {"faults: [1, 2\n".encode(): "not valid YAML",
             b"faults:\n  - {at: 1.0, joint: elbow, label: F2}\n": "unknown joint 'elbow'",
             b"faults:\n  - {at: 1.0, joint: wrist1_joint, label: F11}\n": "F11",
             b"faults: []  # caf\xe9\n": "not UTF-8 text"}   # Latin-1: a UnicodeDecodeError traceback
    for n, (text, expected) in enumerate(texts.items()):
        schedule = tmp_path / f"s{n}.yaml"
        schedule.write_bytes(text)
        result = subprocess.run([executable("demo"), "--duration", "2", "--schedule", str(schedule),
                                 "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and expected in result.stderr, result.stdout + result.stderr
        assert "starting the monitor" not in result.stdout and "summary" not in result.stdout
        assert "Traceback" not in result.stderr
    result = subprocess.run([executable("demo"), "--duration", "nan"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--duration must be a finite number > 0" in result.stderr, result.stderr


def test_a_log_dir_below_a_file_is_refused(tmp_path):
    """It was a NotADirectoryError traceback."""
    (tmp_path / "a_file").write_text("")
    for offline in ([], ["--offline"]):
        result = subprocess.run([executable("demo"), "--duration", "2", *offline, "--log-dir",
                                 str(tmp_path / "a_file" / "logs")], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and "a_file is a file, not a directory" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
