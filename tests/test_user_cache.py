"""Training paid once (issue 24): identification data and trained ELMs in the per-user cache.

The same scenario run into another folder reads them (no identification run, no optimizer, the
same bits); ``--no-cache`` neither reads nor writes them; a damaged entry is rebuilt with one
logged line; the cache stays under its size limit by evicting the least recently used entries;
two writers at once leave only whole, valid entries. Each test has its own empty cache
(``ARNS_PIN_TRAINING_CACHE``, ``conftest.py``).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from arns_pin import identification
from arns_pin.runner import run_scenario
from arns_pin.scenario import load_scenario
from arns_pin.sim import SimResult
from arns_pin.store import cache_entries, evict, read_entry, training_cache_dir, write_entry

TINY = {"training.duration": 1.2, "training.skip": 0.2, "training.stride": 10,
        "training.max_iter": 3, "training.pop_size": 6, "training.hidden_nodes": 6,
        "sim.duration": 0.3}
RUN = "arns_vffrls+ssade_elm"


@pytest.fixture
def scenario():
    return load_scenario("paper_planar").replace(**TINY)


@pytest.fixture
def counted(monkeypatch):
    """The identification runs and trainings of this process (jobs=1 runs here)."""
    calls = []
    real_run, real_train = identification.identification_run, identification.train_joint_elms

    def identification_run(*args, **kwargs):
        calls.append("identify")
        return real_run(*args, **kwargs)

    def train_joint_elms(*args, **kwargs):
        calls.append("train")
        return real_train(*args, **kwargs)

    monkeypatch.setattr(identification, "identification_run", identification_run)
    monkeypatch.setattr(identification, "train_joint_elms", train_joint_elms)
    identification._MEMORY.clear()
    return calls


def _run(scenario, out: Path, **kwargs) -> SimResult:
    identification._MEMORY.clear()  # as a new process would
    metrics = run_scenario(scenario, out, variants=[RUN], jobs=1, **kwargs)
    assert list(metrics["runs"]) == [RUN], metrics["failed"]
    return SimResult.load(out / f"{RUN}.npz")


def test_a_second_folder_reads_the_training_of_the_first(scenario, counted, tmp_path):
    first = _run(scenario, tmp_path / "one")
    assert counted == ["identify", "train"]
    assert {e.path.name.split("-")[0] for e in cache_entries(training_cache_dir())} == {
        "identification", "elm"}
    second = _run(scenario, tmp_path / "two")
    assert counted == ["identify", "train"]  # nothing trained again
    for name in ("q", "v", "tau"):
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name))
    assert not (tmp_path / "two" / ".cache").exists()  # the cache is not in the run folder


def test_no_cache_neither_reads_nor_writes_it(scenario, counted, tmp_path):
    cached = _run(scenario, tmp_path / "one")
    before = {e.path: e.size for e in cache_entries(training_cache_dir())}
    fresh = _run(scenario, tmp_path / "two", cache=False)
    assert counted == ["identify", "train"] * 2  # trained again, without reading the cache
    assert {e.path: e.size for e in cache_entries(training_cache_dir())} == before
    np.testing.assert_array_equal(fresh.tau, cached.tau)  # and deterministic


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_entry_is_rebuilt_with_one_logged_line(scenario, counted, tmp_path, caplog,
                                                         damage):
    first = _run(scenario, tmp_path / "one")
    [elm] = [e.path for e in cache_entries(training_cache_dir()) if e.path.name.startswith("elm")]
    blob = bytearray(elm.read_bytes())
    if damage == "truncate":
        del blob[len(blob) // 2:]
    else:
        blob[-1] ^= 0xFF
    elm.write_bytes(bytes(blob))
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        again = _run(scenario, tmp_path / "two")
    lines = [r.getMessage() for r in caplog.records if "cache entry" in r.getMessage()]
    assert len(lines) == 1 and elm.name in lines[0] and "rebuilt" in lines[0], lines
    assert counted == ["identify", "train", "train"]  # the data entry was whole: read
    np.testing.assert_array_equal(again.tau, first.tau)
    assert read_entry(elm)[0] is not None  # the rebuilt entry is valid


def test_the_size_limit_evicts_the_least_recently_used_entry(tmp_path):
    payload = np.zeros(1000)  # ~8 kB an entry
    for age, name in enumerate(("a", "b", "c")):
        write_entry(tmp_path / f"{name}.pkl", payload, limit=10**6)
        os.utime(tmp_path / f"{name}.pkl", (1000 + age, 1000 + age))  # a oldest, then b, c
    size = (tmp_path / "a.pkl").stat().st_size
    assert read_entry(tmp_path / "a.pkl")[0] is not None  # a used now: b is the oldest
    write_entry(tmp_path / "d.pkl", payload, limit=3 * size)
    assert sorted(p.name for p in tmp_path.glob("*.pkl")) == ["a.pkl", "c.pkl", "d.pkl"]
    # The entry just written is kept even if it alone is over the limit.
    assert evict(tmp_path, 0, keep=tmp_path / "d.pkl") == [tmp_path / n for n in
                                                            ("c.pkl", "a.pkl")]
    assert [p.name for p in tmp_path.glob("*.pkl")] == ["d.pkl"]


WRITER = textwrap.dedent("""\
    import sys
    from pathlib import Path
    import numpy as np
    from arns_pin.store import write_entry
    folder, me = Path(sys.argv[1]), int(sys.argv[2])
    for k in range(60):  # half the names shared with the other writer
        name = f"e{k}.pkl" if k % 2 else f"w{me}-{k}.pkl"
        write_entry(folder / name, np.full(2000, float(me * 1000 + k)), limit=200_000)
""")


def test_two_writers_at_once_leave_a_valid_bounded_cache(tmp_path):
    writers = [subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path), str(me)])
               for me in (1, 2)]
    assert [w.wait(timeout=120) for w in writers] == [0, 0]
    entries = cache_entries(tmp_path)
    assert entries and sum(e.size for e in entries) <= 200_000
    for entry in entries:
        obj, problem = read_entry(entry.path)
        assert problem == "" and obj.shape == (2000,) and np.all(obj == obj[0]), entry.path
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no leftovers


def test_cache_info_and_clear(scenario, tmp_path):
    _run(scenario, tmp_path / "one")
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    info = subprocess.run([sys.executable, "-m", "arns_pin", "cache", "info"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    assert str(training_cache_dir()) in info.stdout
    assert "identification     1 entries" in info.stdout and "elm                1 entries" \
        in info.stdout, info.stdout
    clear = subprocess.run([sys.executable, "-m", "arns_pin", "cache", "clear"], env=env,
                           capture_output=True, text=True, timeout=120)
    assert clear.stdout.startswith("removed 2 training entries"), clear.stdout
    assert cache_entries(training_cache_dir()) == []


CAMPAIGN = """
[campaign]
name = "cached"
base = "paper_planar"
variants = ["arns_vffrls+elm"]
draws = 1
seed = 11

[set]
"sim.duration" = 0.3
"training.duration" = 1.2
"training.skip" = 0.2

[target]
geometry = "planar"
mass = { dist = "uniform", low = 1.0, high = 20.0 }
"""


@pytest.mark.parametrize("use_cache", [True, False])
def test_a_campaign_task_reads_the_training_of_another(tmp_path, counted, use_cache):
    """The same task twice (two workers, or a rerun): trained once with the cache, twice with
    ``--no-cache`` (which writes nothing)."""
    import dataclasses

    from arns_pin.campaign.engine import run_task
    from arns_pin.campaign.plan import load_campaign

    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN, encoding="utf-8")
    campaign = dataclasses.replace(load_campaign(path), training_cache=use_cache)
    rows = []
    for _ in range(2):
        identification._MEMORY.clear()  # as another worker process would
        rows.append(run_task(campaign, 0, "arns_vffrls+elm", None))
    assert [r["status"] for r in rows] == ["ok", "ok"], rows
    timing = ("wall_s", "real_time_factor")
    first, second = ({k: v for k, v in r["metrics"].items() if k not in timing} for r in rows)
    assert first == second
    assert counted.count("identify") == (1 if use_cache else 2)
    assert bool(cache_entries(training_cache_dir())) == use_cache
