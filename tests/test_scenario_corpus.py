"""Every bad scenario file of the corpus is refused at load: exit 2, one line, no traceback.

The corpus (``tests/bad_scenarios``, written by its ``make_corpus.py``) has a file for every key
and every rule: wrong type, NaN, inf, negative, zero where > 0 is needed, out of range, unknown
key or table, wrong per-joint length, unknown names, cross-rules, not TOML, not UTF-8, a
directory. Every file goes through the CLI's ``main`` in-process (the whole corpus in seconds);
a sample, and every kind of file error, also through a real ``arns-pin`` subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from arns_pin.cli import main

HERE = Path(__file__).resolve().parent
CORPUS = HERE / "bad_scenarios"
FILES = sorted(CORPUS.glob("*.toml"))
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _expected_key(path: Path) -> str:
    """What the message must name: ``table.key`` from the file name, or the file itself."""
    stem = path.stem
    if stem.startswith("file."):
        return path.name
    parts = stem.split(".")
    if parts[0] == "top":
        return "solver" if parts[1] == "unknown_table" else "seed"
    key = ".".join(parts[:-1])
    if parts[-1] == "unknown_key":
        return f"{key}.colour"
    if key.startswith("robot.source"):
        return "robot.source"
    if stem in ("sim.capture_after_end", "sim.shorter_than_a_step",
                "estimator.lambda_below_sigma", "planner.safety_above_margin"):
        return parts[0]
    if stem == "planner.joint_scaling.momentum_form":
        return "planner.joint_scaling"
    return key


def test_the_corpus_is_what_its_generator_writes():
    sys.path.insert(0, str(CORPUS))
    try:
        import make_corpus
    finally:
        sys.path.pop(0)
    expected = {f"{stem}.toml": text for stem, text in make_corpus.cases().items()}
    on_disk = {p.name: p.read_text(encoding="utf-8") for p in FILES if p.is_file()
               and p.name not in ("file.not_utf8.toml",)}
    assert on_disk == expected
    assert len(FILES) > 300  # every key and every rule


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_refused_at_load_naming_the_key(path, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(path), "--variants", "free", "--out", str(out), "--no-figures"])
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("arns-pin: error: ")
    assert _expected_key(path) in lines[0], lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert not out.exists()  # refused before any work


SUBPROCESS_SAMPLE = [
    "file.bad_toml", "file.not_utf8", "file.directory", "sim.duration.nan",
    "target.mass.type", "seeds.scalar", "planner.xi_dot.length", "estimator.lambda_max.zero",
    "target.inertia.triangle", "variants.unknown_planner", "controller.K.negative",
    "training.pop_size.below_min", "top.unknown_table",
]


def test_refused_by_the_real_command(tmp_path):
    paths = [CORPUS / f"{stem}.toml" for stem in SUBPROCESS_SAMPLE]
    paths.append(tmp_path / "missing.toml")
    procs = [
        subprocess.Popen([sys.executable, "-m", "arns_pin", "run", str(p), "--variants", "free",
                          "--out", str(tmp_path / f"out{i}")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=ENV)
        for i, p in enumerate(paths)
    ]
    for path, proc in zip(paths, procs):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (path.name, err)
        assert "Traceback" not in out + err, err
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1, lines
        expected = "missing.toml" if path.name == "missing.toml" else _expected_key(path)
        assert expected in lines[0], lines[0]
