import subprocess
import sys

import dagster as dg

from pipeline.definitions import defs


def test_code_location_loads():
    dg.Definitions.validate_loadable(defs)


def test_library_imports_neither_orchestrator_nor_tracker():
    code = (
        "import sys, pkgutil, importlib, mrdiff\n"
        "for m in pkgutil.walk_packages(mrdiff.__path__, 'mrdiff.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(sorted(n for n in ('dagster', 'mlflow') if n in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
