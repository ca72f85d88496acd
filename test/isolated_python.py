"""Run a Python file with given import directories and the source checkout out of reach.

    python -I -S test/isolated_python.py DIR [DIR ...] -- FILE [ARGS ...]

sys.path becomes DIR..., the standard library, then the venv's site-packages with its .pth
files processed (cmeel's pinocchio path, the ROS wheels' library path) except the editable
install of this package: its finder maps `fault_monitor` and `sim_joint` to the checkout and
would quietly supply any module or file an install lacks. -I drops the current directory,
the script's directory and PYTHON* variables from the path; -S defers site-packages to here.
An executable from an install space run this way is what `ros2 run` starts on a machine
without the checkout.
"""

import os
import runpy
import site
import sys


def main() -> None:
    split = sys.argv.index("--")
    dirs, command = sys.argv[1:split], sys.argv[split + 1:]
    # -S also skips site's venv step: the venv is where this interpreter lives (bin/python).
    sys.prefix = sys.exec_prefix = os.path.dirname(os.path.dirname(os.path.abspath(sys.executable)))
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    venv_site = os.path.join(sys.prefix, "lib", version, "site-packages")
    sys.path[:0] = [os.path.abspath(d) for d in dirs]
    sys.path.append(venv_site)
    known = set(sys.path)
    for name in sorted(os.listdir(venv_site)):
        if name.endswith(".pth") and not name.startswith("__editable__"):
            site.addpackage(venv_site, name, known)
    sys.argv = command
    runpy.run_path(command[0], run_name="__main__")


if __name__ == "__main__":
    main()
