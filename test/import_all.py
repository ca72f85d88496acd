"""Import every module of the installed packages; report what fails or comes from elsewhere.

    python -I -S test/isolated_python.py SITE -- test/import_all.py SITE PACKAGE[:FORBIDDEN] ...

Every .py file under SITE/PACKAGE is imported by its module name (`__main__` modules are
not: importing one runs it). A module that raises, or that resolves to a file outside SITE,
is a problem, and so is any module loaded from a FORBIDDEN folder (the package's sources in
the checkout). Prints a JSON report; exit status 1 on any problem.
"""

import importlib
import json
import os
import sys
import traceback


def module_names(site_dir: str, package: str) -> list[str]:
    names = []
    for folder, dirs, files in os.walk(os.path.join(site_dir, package)):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        relative = os.path.relpath(folder, site_dir).replace(os.sep, ".")
        for name in sorted(files):
            if name.endswith(".py") and name != "__main__.py":
                names.append(relative if name == "__init__.py" else f"{relative}.{name[:-3]}")
    return names


def inside(path: str | None, folder: str) -> bool:
    return bool(path) and os.path.realpath(path).startswith(os.path.realpath(folder) + os.sep)


def main() -> int:
    site_dir = sys.argv[1]
    packages = [arg.split(":", 1)[0] for arg in sys.argv[2:]]
    forbidden = [arg.split(":", 1)[1] for arg in sys.argv[2:] if ":" in arg]
    report: dict = {"imported": [], "failed": {}, "outside": {}, "forbidden": {}, "sys_path": sys.path}
    for package in packages:
        for name in module_names(site_dir, package):
            try:
                module = importlib.import_module(name)
            except BaseException:  # noqa: BLE001 - SystemExit included: report every module
                report["failed"][name] = traceback.format_exc(limit=-3)
                continue
            report["imported"].append(name)
            if not inside(getattr(module, "__file__", None), site_dir):
                report["outside"][name] = getattr(module, "__file__", None)
    for name, module in list(sys.modules.items()):
        if any(inside(getattr(module, "__file__", None), folder) for folder in forbidden):
            report["forbidden"][name] = module.__file__
    print(json.dumps(report))
    return 1 if report["failed"] or report["outside"] or report["forbidden"] else 0


if __name__ == "__main__":
    sys.exit(main())
