"""``make mutate``: mutmut 3 on the cores, one group of modules at a time, each against the tests that drive it.

One mutmut run over every core module with the whole in-process suite had 3936 planner-core mutants and took over
two hours here, most of it running tests that never reach the mutated line. So each group below names its modules
and the test files that exercise them; a group is staged in ``build/mutate/<group>/`` (mutmut imports mutants from
``mutants/src/<package>``, so the packages are copied there as ``src/s3d_shared`` and ``src/s3d_planner`` next to
copies of ``tests/``, ``bench/`` and ``pytest.ini``, with a ``setup.cfg`` holding that group's ``[mutmut]``), and run
with ``mutmut run``. numba-decorated kernels are not mutated (mutmut skips decorated functions); their equality with
the Python bodies is tested instead.

Each group's result is kept as ``build/mutate/<group>.json`` and, committed, ``bench/results/mutate/<group>.json``;
``build/mutate/report.md`` (a score per group and every survivor's diff; copied to ``bench/results/mutate.md``) is
rebuilt from the committed ones, so groups can be run one at a time, on any machine.

    python tools/mutate.py                      # every group
    python tools/mutate.py search diagnose      # some groups
    python tools/mutate.py --list
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "build" / "mutate"
#: each group's last result (``<group>.json``), committed: the report is rebuilt from these, so a group run on a
#: fresh machine (no build/) keeps the other groups' rows
RESULTS = ROOT / "bench" / "results" / "mutate"

#: group: (modules under src/, test-file globs relative to the repository root)
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "search": (["s3d_planner/core/search.py"],
               ["tests/planner/test_search*.py", "tests/planner/test_rules_contract.py",
                "tests/planner/test_replan_rules.py", "tests/planner/test_replan_bound.py",
                "tests/planner/test_replan_fast.py"]),
    "diagnose": (["s3d_planner/core/diagnose.py"],
                 ["tests/planner/test_diagnose_pinned.py", "tests/planner/test_no_path_detail.py"]),
    "sampling": (["s3d_planner/core/sampling.py"],
                 ["tests/planner/test_sampling*.py", "tests/planner/test_rules_contract.py",
                  "tests/planner/test_search_rules_pinned.py"]),
    "roadmap": (["s3d_planner/core/roadmap.py"],
                ["tests/planner/test_cache.py", "tests/planner/test_segment_kernel.py",
                 "tests/planner/test_sampling.py", "tests/planner/test_real_ground.py",
                 "tests/planner/test_roadmap_pinned.py"]),
    "pareto": (["s3d_planner/core/pareto.py"], ["tests/planner/test_pareto*.py"]),
    "chance": (["s3d_planner/core/chance.py"], ["tests/planner/test_chance*.py"]),
    "plan": (["s3d_planner/core/planner.py", "s3d_planner/core/cache.py", "s3d_planner/core/evaluate.py",
              "s3d_planner/core/kernels.py"],
             ["tests/planner/test_cache.py", "tests/planner/test_search.py", "tests/planner/test_plans_service.py",
              "tests/planner/test_cost_model_protocol.py", "tests/planner/test_real_ground.py",
              "tests/planner/test_no_path_detail.py", "tests/planner/test_segment_kernel.py",
              "tests/planner/test_plan_pinned.py", "tests/planner/test_replan_bound.py",
              "tests/planner/test_plan_survivors.py", "tests/planner/test_replan_fast.py"]),
    "traversal": (["s3d_shared/traversal.py"],
                  ["tests/shared/test_traversal*.py", "tests/shared/test_terrain.py"]),
    "executor": (["s3d_shared/executor.py"],
                 ["tests/shared/test_executor*.py", "tests/shared/test_fall_rule.py", "tests/sim/test_trot.py"]),
    "state": (["s3d_shared/go1/state.py"],
              ["tests/shared/test_go1*.py", "tests/shared/test_fall_rule.py"]),
}

STATUSES = ("killed", "survived", "timeout", "suspicious", "no tests", "skipped", "segfault", "not checked")


def src_path(module: str) -> Path:
    """The repository file of a module named as under src/ (``s3d_shared/...`` or ``s3d_planner/...``)."""
    return ROOT / ("shared" if module.startswith("s3d_shared") else "services/planner") / module


def _setup_cfg(modules: list[str], tests: list[str]) -> str:
    """The repository's setup.cfg with this group's ``only_mutate`` and test selection."""
    s = (ROOT / "setup.cfg").read_text()
    s = re.sub(r"only_mutate =\n(    .*\n)+", "only_mutate =\n" + "".join(f"    src/{m}\n" for m in modules), s)
    return re.sub(r"pytest_add_cli_args_test_selection =\n(    .*\n)+",
                  "pytest_add_cli_args_test_selection =\n" + "".join(f"    {t}\n" for t in tests), s)


def stage(group: str) -> tuple[Path, list[str]]:
    """Copy the packages, tests, bench and pytest.ini into build/mutate/<group>/; returns (folder, test files)."""
    modules, globs = GROUPS[group]
    tests = sorted({os.path.relpath(p, ROOT) for g in globs for p in glob.glob(str(ROOT / g))})
    d = OUT / group
    shutil.rmtree(d, ignore_errors=True)
    (d / "src").mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "shared" / "s3d_shared", d / "src" / "s3d_shared", ignore=ignore)
    shutil.copytree(ROOT / "services" / "planner" / "s3d_planner", d / "src" / "s3d_planner", ignore=ignore)
    for name in ("tests", "bench"):
        shutil.copytree(ROOT / name, d / name, ignore=ignore)
    shutil.copy(ROOT / "pytest.ini", d / "pytest.ini")
    (d / "setup.cfg").write_text(_setup_cfg(modules, tests))
    return d, tests


def _mutmut(d: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, S3D_MODELS_DIR=str(ROOT / "models"))
    return subprocess.run([str(Path(sys.executable).with_name("mutmut")), *args], cwd=d, env=env,
                          capture_output=True, text=True)


#: Address-space cap of mutmut and its forked mutant runs: a mutant that grows a heap without bound (one A* mutant
#: reached 13 GB here) fails with MemoryError, and is counted as killed, instead of swapping the machine.
MUTANT_MEMORY_BYTES = 6 << 30


def _cap_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MUTANT_MEMORY_BYTES, MUTANT_MEMORY_BYTES))


def _run_with_progress(d: Path, group: str, children: int, every_s: float = 30.0) -> str:
    """``mutmut run`` with its output in ``<group>/mutmut.log``; prints done/total and an ETA every ``every_s``."""
    env = dict(os.environ, S3D_MODELS_DIR=str(ROOT / "models"))
    log = d / "mutmut.log"
    t0 = time.monotonic()
    with open(log, "wb") as f:
        p = subprocess.Popen([str(Path(sys.executable).with_name("mutmut")), "run", "--max-children", str(children)],
                             cwd=d, env=env, stdout=f, stderr=subprocess.STDOUT, preexec_fn=_cap_memory)
        while p.poll() is None:
            time.sleep(every_s)
            tail = log.read_bytes()[-400:].decode(errors="replace")
            m = re.findall(r"(\d+)/(\d+)", tail)
            if m:
                done, total = map(int, m[-1])
                el = time.monotonic() - t0
                eta = f"{(total - done) * el / done / 60:.1f} min" if done else "?"
                print(f"[mutate] {group}: {done}/{total} mutants, {el / 60:.1f} min, ETA {eta}", flush=True)
    return log.read_text(errors="replace")


def results(d: Path) -> dict[str, str]:
    """mutant name -> status, from ``mutmut results --all true``."""
    out = {}
    for line in _mutmut(d, "results", "--all", "true").stdout.splitlines():
        name, _, status = line.strip().rpartition(": ")
        if name and status in STATUSES:
            out[name] = status
    return out


def run_group(group: str, children: int) -> dict:
    modules, _ = GROUPS[group]
    d, tests = stage(group)
    t0 = time.monotonic()
    print(f"[mutate] {group}: {', '.join(modules)} against {len(tests)} test files ...", flush=True)
    log_text = _run_with_progress(d, group, children)
    res = results(d)
    counts = {s: sum(v == s for v in res.values()) for s in STATUSES}
    done = sum(counts[s] for s in STATUSES if s not in ("not checked", "skipped"))
    killed = counts["killed"] + counts["timeout"]  # a mutant that hangs the tests is caught by the timeout
    survivors = [n for n, s in res.items() if s in ("survived", "no tests")]
    diffs = {n: _mutmut(d, "show", n).stdout for n in survivors}
    r = {"group": group, "modules": modules, "tests": tests, "mutants": len(res), "run": done,
         "killed": killed, "survived": len(survivors), "score": killed / done if done else float("nan"),
         "minutes": (time.monotonic() - t0) / 60, "measured": time.strftime("%Y-%m-%d", time.gmtime()), "diffs": diffs,
         "error": None if res and done else log_text[-2000:]}  # no mutant run: mutmut failed before (stats)
    (OUT / f"{group}.json").write_text(json.dumps(r, indent=1))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{group}.json").write_text(json.dumps(r, indent=1))
    print(f"[mutate] {group}: {killed}/{done} killed ({100 * r['score']:.1f} %), {len(survivors)} survived, "
          f"{r['minutes']:.1f} min", flush=True)
    return r


def report(rows: list[dict]) -> str:
    built = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    lines = ["# Mutation scores (`make mutate`)", "", f"mutmut 3; report rebuilt {built} from each group's last run",
             "", "Killed includes timeouts; *other* are mutants that crashed the test process (segfault) or that "
             "mutmut marked suspicious, counted as neither.", "",
             "| group | modules | killed / run | score | survived | other | minutes | measured |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["error"]:
            lines.append(f"| {r['group']} | {', '.join(r['modules'])} | — | error (see below) | — | — | "
                         f"{r['minutes']:.1f} | {r.get('measured', '?')} |")
        else:
            mods = ", ".join(m.split("/")[-1] for m in r["modules"])
            lines.append(f"| {r['group']} | {mods} | {r['killed']}/{r['run']} | {100 * r['score']:.1f} % | "
                         f"{r['survived']} | {r['run'] - r['killed'] - r['survived']} | {r['minutes']:.1f} | "
                         f"{r.get('measured', '?')} |")
    for r in rows:
        if r.get("error"):
            lines += ["", f"## {r['group']}: mutmut failed", "", "```", r["error"], "```"]
        elif r.get("diffs"):
            lines += ["", f"## {r['group']}: survivors", ""]
            for name, diff in r["diffs"].items():
                body = "\n".join(ln for ln in diff.splitlines() if ln.startswith(("-", "+")) and
                                 not ln.startswith(("---", "+++")))
                lines += [f"- `{name}`", "  ```diff", *("  " + ln for ln in body.splitlines()), "  ```"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("groups", nargs="*", help=f"groups to run (default all): {', '.join(GROUPS)}")
    ap.add_argument("--children", type=int, default=2, help="mutmut worker processes")
    ap.add_argument("--list", action="store_true", help="print the groups and their test files")
    a = ap.parse_args(argv)
    unknown = [g for g in a.groups if g not in GROUPS]
    if unknown:
        ap.error(f"unknown group(s) {unknown}; choose from {list(GROUPS)}")
    if a.list:
        for g, (mods, globs) in GROUPS.items():
            print(f"{g}: {' '.join(mods)}  <-  {' '.join(globs)}")
        return 0
    OUT.mkdir(parents=True, exist_ok=True)
    for g in a.groups or list(GROUPS):
        run_group(g, a.children)
    rows = [json.loads((RESULTS / f"{g}.json").read_text()) for g in GROUPS if (RESULTS / f"{g}.json").exists()]
    text = report(rows)
    (OUT / "report.md").write_text(text)
    (ROOT / "bench" / "results" / "mutate.md").write_text(text)  # the committed copy the README cites
    print("\n".join(text.splitlines()[:8 + len(rows)]))
    print(f"survivors and their diffs: {OUT / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
