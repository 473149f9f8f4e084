"""tools/mutate.py (``make mutate``): every group names modules that exist and tests that exist, and the setup.cfg it
stages for a group mutates exactly that group's modules against exactly its tests."""

import configparser
import glob
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("mutate_tool", ROOT / "tools" / "mutate.py")
mutate = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mutate)


def test_every_group_names_existing_modules_and_tests():
    scoped = set()
    for group, (modules, globs) in mutate.GROUPS.items():
        assert all(mutate.src_path(m).is_file() for m in modules), group
        for g in globs:
            assert glob.glob(str(ROOT / g)), f"{group}: {g} matches no test file"
        scoped.update(modules)
    # the scope: the planner core, traversal, executor and go1/state.py
    core = {f"s3d_planner/core/{p.name}" for p in (ROOT / "services/planner/s3d_planner/core").glob("*.py")
            if p.name != "__init__.py"}
    assert core | {"s3d_shared/traversal.py", "s3d_shared/executor.py", "s3d_shared/go1/state.py"} == scoped


def test_the_staged_setup_cfg_is_the_groups():
    cfg = configparser.ConfigParser()
    cfg.read_string(mutate._setup_cfg(["s3d_planner/core/search.py"], ["tests/planner/test_search.py"]))
    m = cfg["mutmut"]
    assert m["only_mutate"].split() == ["src/s3d_planner/core/search.py"]
    assert m["pytest_add_cli_args_test_selection"].split() == ["tests/planner/test_search.py"]
    assert m["source_paths"].split() == ["src/s3d_shared", "src/s3d_planner"]  # the rest is the repository's


def test_list_prints_every_group(capsys):
    assert mutate.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert [ln.split(":")[0] for ln in out.splitlines()] == list(mutate.GROUPS)
