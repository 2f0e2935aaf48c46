"""No compiler on the critical path (issue 24): the background builder and ``arns-pin build``.

Every test runs real processes on an empty cache (``ARNS_PIN_CACHE`` in ``tmp_path``). The
compiler is a stand-in (``ARNS_PIN_CXX``) that copies the libraries already built in the user's
cache (by the session's start, ``conftest.py``) instead of compiling them for ~65 s: the
machinery under test (lock, rename, failure memory, background builder, pick-up) is the same,
and the stand-in writes every invocation to a log, so a test counts the builds. That the real
compiler builds the kernels is what the other native tests exercise.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from arns_pin.native import activation, law, plan, ssade_step
from arns_pin.sim import native as plant

LIBRARIES = ("libarns_activation.so", "libarns_law.so", "libarns_ssade.so", "libarns_plant.so",
             "libarns_plan.so")  # in build.KERNELS' order
TIMEOUT = 120  # [s] bound on every process here; each takes a few seconds

FAKE_CXX = """\
#!{python}
import json, os, shutil, sys, time
args = sys.argv[1:]
if args == ["--version"]:
    print("stand-in c++ 1 (copies built libraries)")
    sys.exit(0)
out = args[args.index("-o") + 1]
with open(os.environ["FAKE_CXX_LOG"], "a") as log:  # O_APPEND: whole lines from any process
    log.write(("compile " if "-c" in args else "link ") + os.path.basename(out) + "\\n")
time.sleep(float(os.environ.get("FAKE_CXX_SLEEP", "0")))
if "-c" in args:
    open(out, "w").close()
else:
    shutil.copyfile(json.loads(os.environ["FAKE_CXX_LIBRARIES"])[os.path.basename(out)], out)
"""


@pytest.fixture(scope="module")
def built() -> dict[str, str]:
    """The libraries of the user's cache (built at the session's start), by file name."""
    paths = {}
    for module in (activation, law, ssade_step, plant, plan):
        try:
            path = module.build()
        except module.NativeUnavailable as error:
            pytest.skip(f"no compiled kernel to copy: {error}")
        paths[path.name] = str(path)
    return paths


@pytest.fixture
def env(tmp_path, built) -> dict[str, str]:
    """An empty cache, the stand-in compiler, the default (background) build mode."""
    cxx = tmp_path / "cxx"
    cxx.write_text(FAKE_CXX.format(python=sys.executable))
    cxx.chmod(0o755)
    return {**os.environ, "ARNS_PIN_CACHE": str(tmp_path / "cache"), "ARNS_PIN_CXX": str(cxx),
            "ARNS_PIN_BUILD": "background", "FAKE_CXX_LOG": str(tmp_path / "cxx.log"),
            "FAKE_CXX_LIBRARIES": json.dumps(built), "PYTHONWARNINGS": "ignore"}


def links(env: dict[str, str]) -> list[str]:
    """The libraries the stand-in compiler linked, in order."""
    log = Path(env["FAKE_CXX_LOG"])
    lines = log.read_text().splitlines() if log.exists() else []
    return [line.split()[1] for line in lines if line.startswith("link ")]


def wait_for_builder(env: dict[str, str]) -> None:
    """Until no builder holds the cache's ``builder.lock``."""
    check = "from arns_pin.native import builder_running; print(builder_running())"
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        done = subprocess.run([sys.executable, "-c", check], env=env, capture_output=True,
                              text=True, timeout=TIMEOUT)
        if done.stdout.strip() == "False":
            return
        time.sleep(0.3)
    raise AssertionError("the background builder did not finish")


def cache_libraries(env: dict[str, str]) -> list[str]:
    return sorted(p.name for p in Path(env["ARNS_PIN_CACHE"], "native").glob("*/*.so"))


#: Two short runs of one process, the second after the background build has ended: their bits
#: (q, v, tau) and which kernels each used.
RUN_TWICE = textwrap.dedent("""\
    import hashlib, sys, time
    import numpy as np
    from arns_pin.native import builder_running, plan
    from arns_pin.runner import RunSpec, run_variant
    from arns_pin.scenario import load_scenario
    from arns_pin.sim import native as plant

    scenario = load_scenario("paper_planar").replace(**{"sim.duration": 0.2})

    def once():
        r = run_variant(RunSpec(scenario, "a", "arns_vffrls+pd", 1))
        bits = b"".join(np.ascontiguousarray(getattr(r, f)).tobytes() for f in ("q", "v", "tau"))
        return hashlib.sha256(bits).hexdigest(), plant.status()[:6], plan.status()[:6]

    print(*once())
    for _ in range(int(sys.argv[1])):
        if not builder_running():
            break
        time.sleep(0.2)
    print(*once())
""")


def test_a_process_without_kernels_runs_python_and_leaves_them_built(env):
    """The first run: the Python code, one line, a detached builder. The same process's next
    run and the next process: the compiled kernels, the same bits."""
    first = subprocess.run([sys.executable, "-c", RUN_TWICE, "600"], env=env,
                           capture_output=True, text=True, timeout=TIMEOUT)
    assert first.returncode == 0, first.stderr
    (bits, *before), (bits_after, *after) = (line.split() for line in first.stdout.splitlines())
    assert before == ["python", "python"], first.stdout
    assert after == ["native", "native"], first.stdout  # picked up by the next Plant
    assert bits_after == bits
    said = [line for line in first.stderr.splitlines() if "in the background" in line]
    assert len(said) == 1, first.stderr  # one line for all the kernels
    wait_for_builder(env)
    assert cache_libraries(env) == sorted(LIBRARIES)
    assert sorted(links(env)) == sorted(LIBRARIES)  # each built once
    second = subprocess.run([sys.executable, "-c", RUN_TWICE, "0"], env=env,
                            capture_output=True, text=True, timeout=TIMEOUT)
    lines = [line.split() for line in second.stdout.splitlines()]
    assert lines == [[bits, "native", "native"]] * 2, second.stdout
    assert "in the background" not in second.stderr
    assert sorted(links(env)) == sorted(LIBRARIES)  # nothing built again


def test_processes_racing_to_build_get_one_library_each(env):
    """Two runs finding the kernels missing at once start one builder; two ``build`` commands
    at once build each library once (the second waits for the first, then finds them)."""
    env = {**env, "FAKE_CXX_SLEEP": "0.3"}  # a compile that lasts: the processes overlap
    status = "from arns_pin.sim import native; print(native.status())"
    runs = [subprocess.Popen([sys.executable, "-c", status], env=env, stdout=subprocess.PIPE,
                             text=True) for _ in range(2)]
    outputs = [run.communicate(timeout=TIMEOUT)[0] for run in runs]
    assert all(out.startswith("python: being compiled in the background") for out in outputs)
    wait_for_builder(env)
    log = (Path(env["ARNS_PIN_CACHE"]) / "native" / "build.log").read_text()
    assert log.count(": building") == 1, log  # one builder for the two processes
    assert sorted(links(env)) == sorted(LIBRARIES)
    # Two builds at once on an emptied cache: one library each, both commands succeed.
    for library in Path(env["ARNS_PIN_CACHE"], "native").glob("*/*.so"):
        library.unlink()
    Path(env["FAKE_CXX_LOG"]).unlink()
    builds = [subprocess.Popen([sys.executable, "-m", "arns_pin.native", "build"], env=env,
                               stdout=subprocess.PIPE, text=True) for _ in range(2)]
    reports = [b.communicate(timeout=TIMEOUT)[0] for b in builds]
    assert [b.returncode for b in builds] == [0, 0], reports
    assert sorted(links(env)) == sorted(LIBRARIES)
    assert sorted(r.count("built in") for r in reports) == [0, 5], reports
    assert cache_libraries(env) == sorted(LIBRARIES)


def test_build_on_an_empty_cache_builds_every_kernel_then_is_a_no_op(env):
    first = subprocess.run([sys.executable, "-m", "arns_pin", "build"], env=env,
                           capture_output=True, text=True, timeout=TIMEOUT)
    assert first.returncode == 0, first.stderr
    lines = first.stdout.splitlines()
    names = ("ELM activation", "control law", "SSADE step", "plant step", "planner algebra")
    for what, library in zip(names, LIBRARIES, strict=True):
        [line] = [line for line in lines if line.startswith(what)]
        assert " built in " in line and line.endswith(library), line
        assert Path(line.split()[-1]).is_file()
    assert lines[-1].startswith("built 5 of 5 kernels in ")
    assert sorted(links(env)) == sorted(LIBRARIES)
    second = subprocess.run([sys.executable, "-m", "arns_pin", "build"], env=env,
                            capture_output=True, text=True, timeout=TIMEOUT)
    assert second.returncode == 0, second.stderr
    assert second.stdout.count("already built") == 5, second.stdout
    assert second.stdout.splitlines()[-1].startswith("nothing to build")
    assert sorted(links(env)) == sorted(LIBRARIES)  # no compiler started the second time


def test_a_failed_background_build_is_remembered(env, tmp_path):
    """A compiler that fails: the builder writes ``failed``; the next process says why and
    starts no builder again."""
    env = {**env, "ARNS_PIN_CXX": "false"}
    status = "from arns_pin.native import law; print(law.status())"
    first = subprocess.run([sys.executable, "-c", status], env=env, capture_output=True,
                           text=True, timeout=TIMEOUT)
    assert first.stdout.startswith("python: being compiled in the background"), first.stdout
    wait_for_builder(env)
    second = subprocess.run([sys.executable, "-c", status], env=env, capture_output=True,
                            text=True, timeout=TIMEOUT)
    assert second.stdout.startswith("python: false failed (1)"), second.stdout
    log = (Path(env["ARNS_PIN_CACHE"]) / "native" / "build.log").read_text()
    assert log.count(": building") == 1, log


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="no autogroup scheduling")
@pytest.mark.parametrize(("setting", "expected"), [(None, 19), ("7", 7), ("0", 0), ("25", 19),
                                                   ("low", 19), ("", 19)])
def test_the_builder_yields_its_whole_session_to_the_runs(setting, expected):
    """The builder runs in its own session, so in its own autogroup, and autogroups share the
    CPU before nice values do: a niced builder still took half of a 2-core machine. It lowers
    its group's weight too, to ``ARNS_PIN_BUILD_NICE`` (0-19; else 19). Read back in a process
    of a new session, as the builder is."""
    from arns_pin.native.__main__ import GROUP_NICE_DEFAULT

    assert GROUP_NICE_DEFAULT == 19
    probe = textwrap.dedent("""\
        import os
        from arns_pin.native.__main__ import yield_cpu
        yield_cpu()
        print(os.nice(0))
        print(open("/proc/self/autogroup").read().split()[-1])
    """)
    env = {key: value for key, value in os.environ.items() if key != "ARNS_PIN_BUILD_NICE"}
    if setting is not None:
        env["ARNS_PIN_BUILD_NICE"] = setting
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=TIMEOUT, start_new_session=True, check=True, env=env)
    nice, group_nice = (int(word) for word in done.stdout.split())
    assert nice == min(os.nice(0) + 10, 19)
    assert group_nice == expected


def test_the_builder_yields_only_before_the_heavy_kernels(monkeypatch, tmp_path):
    """The light kernels (the ELM activation, the law) are built at the run's priority, the
    heavy ones after ``before_heavy``, called once: a fake kernel list records the order."""
    import types

    from arns_pin.native import build as build_module

    order: list[str] = []
    kernels = []
    for name, heavy in (("light_a", False), ("light_b", False), ("heavy_a", True),
                        ("heavy_b", True)):
        module = types.ModuleType(f"fake_kernel_{name}")
        module.build = lambda name=name: order.append(name) or tmp_path / f"{name}.so"
        monkeypatch.setitem(sys.modules, module.__name__, module)
        kernels.append((name, module.__name__, heavy))
    monkeypatch.setattr(build_module, "KERNELS", tuple(kernels))
    monkeypatch.setenv("ARNS_PIN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("ARNS_PIN_BUILD", "wait")
    build_module.build_all(before_heavy=lambda: order.append("yield"))
    assert order == ["light_a", "light_b", "yield", "heavy_a", "heavy_b"]
