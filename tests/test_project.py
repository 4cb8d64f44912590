import subprocess
import sys

import dagster as dg

from pipeline.definitions import defs


def test_code_locations_load():
    from pipeline.seed_runs import defs as seed_study_defs
    from pipeline.sweeps import defs as sweep_defs

    dg.Definitions.validate_loadable(defs)
    dg.Definitions.validate_loadable(sweep_defs)
    dg.Definitions.validate_loadable(seed_study_defs)


def test_library_imports_neither_orchestrator_nor_tracker():
    code = (
        "import sys, pkgutil, importlib, mrdiff\n"
        "for m in pkgutil.walk_packages(mrdiff.__path__, 'mrdiff.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(sorted(n for n in ('dagster', 'mlflow') if n in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_every_asset_says_what_it_is_who_owns_it_and_what_it_is_made_of():
    from pipeline.seed_runs import defs as seed_study_defs
    from pipeline.sweeps import defs as sweep_defs

    for location in (defs, sweep_defs, seed_study_defs):
        graph = location.resolve_asset_graph()
        for key in graph.get_all_asset_keys():
            node = graph.get(key)
            if not node.is_materializable:
                continue  # the other locations' references to the main assets
            name = key.to_user_string()
            assert node.description and len(node.description) > 40, name
            assert node.owners == ["team:mrdiff"], name
            assert "mlflow" in node.kinds and node.kinds & {"pytorch", "parquet"}, name
            assert node.group_name != "default", name
