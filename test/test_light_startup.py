"""`--help` and refused arguments answer without importing torch (about 2 s a process here).

Torch is imported only where weights are read (model_io) or a network trains: a user's typo,
a missing file or `--help` is answered at once, and so are the tests that check them.
"""

import subprocess

import pytest

from conftest import executable

CASES = {
    "monitor --help": ("monitor", ["--help"], 0, "confidence_threshold"),
    "monitor, no model file": ("monitor", ["--ros-args", "-p", "model_path:={tmp}/none.pt"], 2,
                               "none.pt: model file not found"),
    "replay --help": ("replay", ["--help"], 0, "usage"),
    "evaluate, no dataset": ("evaluate", ["--data", "{tmp}/none"], 2, "none"),
}


def imported_modules(stderr: str) -> set[str]:
    """Return the modules that PYTHONPROFILEIMPORTTIME listed on stderr."""
    return {line.rsplit("|", 1)[-1].strip() for line in stderr.splitlines() if line.startswith("import time:")}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_answers_without_importing_torch(case, tmp_path, ros_env):
    name, args, code, expected = CASES[case]
    env = {**ros_env, "PYTHONPROFILEIMPORTTIME": "1"}
    result = subprocess.run([executable(name), *(a.format(tmp=tmp_path) for a in args)], env=env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    modules = imported_modules(result.stderr)
    assert result.returncode == code and expected in result.stdout + result.stderr, result.stderr[-2000:]
    assert "fault_monitor" in modules and "torch" not in modules, sorted(m for m in modules if "torch" in m)[:5]
    assert "Traceback" not in result.stderr
