"""The estimate in the replay: the ghost at the believed base, the momentum arrows, the legend,
the coupling plot, and the runs that have no estimate to draw.

The browser tests render the pages in headless Chromium (``.ci/browser`` installs it; without
it they skip with the reason), as ``test_viewer.py`` does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_viewer import _chromium, _chromium_run, _screenshot, no_leftover_server  # noqa: F401

from arns_pin.cli import main
from arns_pin.results import estimate_overlay
from arns_pin.results.coupling_plot import coupling_series
from arns_pin.results.viewer import static_page_commands
from arns_pin.runner import run_scenario
from arns_pin.scenario import load_scenario
from arns_pin.sim import SimResult

#: A channel moves by more than this between two renderings: a real change (8-bit steps).
CHANGE = 0.05
MIN_PIXELS = 30


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("estimate_paper_planar")
    run_scenario(load_scenario("paper_planar"), out, variants=["free", "arns_vffrls"],
                 duration=1.0)
    return out


def _page(run_dir: Path, out: Path, *args: str) -> str:
    assert main(["view", str(run_dir), "--html", str(out), *args]) == 0
    return out.read_text(encoding="utf-8")


def _object_paths(page: str) -> set[str]:
    return {c.get("path", "") for c in static_page_commands(page) if c["type"] == "set_object"}


def _numbers(value):
    """Every number in a decoded meshcat command (nested dicts, lists, packed arrays)."""
    if isinstance(value, dict):
        for item in value.values():
            yield from _numbers(item)
    elif isinstance(value, (list, tuple)):
        for item in value:
            yield from _numbers(item)
    elif isinstance(value, float):
        yield value


def test_page_with_the_estimate_has_ghost_arrows_legend_and_plot(run_dir, tmp_path, capsys):
    page = _page(run_dir, tmp_path / "est.html")
    plain = _page(run_dir, tmp_path / "plain.html", "--no-estimate")
    assert page != plain
    paths = _object_paths(page)
    assert any("/replay/ghost/" in p for p in paths)
    assert any(p.endswith("/replay/momentum/L_true/head") for p in paths)
    assert any(p.endswith("/replay/momentum/L_believed/shaft") for p in paths)
    assert any(p.endswith("/replay/ghost_axes") for p in paths)
    assert not any("/replay/ghost" in p or "/replay/momentum" in p for p in _object_paths(plain))
    ghost_materials = [c["object"]["materials"][0] for c in static_page_commands(page)
                       if c["type"] == "set_object" and "/replay/ghost/" in c.get("path", "")
                       and c["object"].get("materials")]
    assert ghost_materials and all(m["transparent"] and m["opacity"] == pytest.approx(
        estimate_overlay.GHOST_RGBA[3]) for m in ghost_materials)
    # the legend names the run, the planner, the colours, the scale and the H errors
    for text in ("arns_vffrls", "translucent ghost", "true L_g", "believed", "m per N m s",
                 "identifiable", "whole"):
        assert text in page, text
    # the plot: one line per entry of H_w and H_wphi, true and estimated (3 joints: 9 + 9)
    names = [f"H_w[{a},{b}]" for a in "xyz" for b in "xyz"]
    joints = load_scenario_joint_names(run_dir)
    names += [f"H_wphi[{a},{j}]" for a in "xyz" for j in joints]
    for name in names:
        for kind in ("true", "estimated"):
            assert f'"{name} {kind}"' in page, name
    for command in static_page_commands(page):
        assert all(np.isfinite(x) for x in _numbers(command)), command.get("path")


def load_scenario_joint_names(run_dir: Path) -> list[str]:
    return SimResult.load(run_dir / "arns_vffrls.npz").meta["joint_names"]


def test_free_and_old_logs_view_without_the_estimate_with_one_line(run_dir, tmp_path, capsys):
    page = _page(run_dir, tmp_path / "free.html", "--variant", "free")
    out = capsys.readouterr().out
    assert "free: no estimate to draw (planner 'free' holds no estimate of H)" in out
    assert not any("/replay/ghost" in p for p in _object_paths(page))
    # an old log: no believed arrays, no meta["believed_base"]
    old = tmp_path / "old"
    old.mkdir()
    (old / "metrics.json").write_text((run_dir / "metrics.json").read_text())
    with np.load(run_dir / "arns_vffrls.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if not k.startswith("believed_base")}
    meta = json.loads(str(arrays["meta"]))
    del meta["believed_base"]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(old / "arns_vffrls.npz", **arrays)
    (old / "free.npz").write_bytes((run_dir / "free.npz").read_bytes())
    page = _page(old, tmp_path / "old.html")
    lines = [line for line in capsys.readouterr().out.splitlines() if "believed" in line]
    assert lines == ["arns_vffrls: no believed base in this log (written before arns-pin "
                     "recorded it): viewing without the estimate"]
    assert not any("/replay/ghost" in p for p in _object_paths(page))
    assert "Traceback" not in page


def test_a_stopped_belief_draws_the_ghost_up_to_its_step(run_dir, tmp_path, capsys):
    result = SimResult.load(run_dir / "arns_vffrls.npz")
    stop = 40  # rows are 10 ms apart: the ghost stops at t = 0.40 s
    result.believed_base_attitude[stop + 1:] = np.nan
    result.meta["believed_base"].update(stopped_at_s=float(result.t[stop]),
                                        reason="the believed rate is not finite "
                                               "(H_w_hat singular)")
    folder = tmp_path / "stopped"
    folder.mkdir()
    (folder / "metrics.json").write_text((run_dir / "metrics.json").read_text())
    result.save(folder / "arns_vffrls.npz")
    page = _page(folder, tmp_path / "stopped.html")
    out = capsys.readouterr().out
    assert "the believed base stops at t = 0.400 s" in out
    assert "the believed base stops at t = 0.400 s" in page  # the caption says it too
    anim = [c for c in static_page_commands(page) if c["type"] == "set_animation"][0]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    ghost = next(clip for path, clip in clips.items() if path.endswith("/replay/ghost"))
    visible = next(t for t in ghost["tracks"] if t["name"] == ".visible")
    shown = [key["value"] for key in visible["keys"]]
    frames = np.arange(len(shown)) / 30.0  # replay time of each frame [s]
    assert all(shown[i] for i in range(len(shown)) if frames[i] <= 0.40 - 1e-9)
    assert not any(shown[i] for i in range(len(shown)) if frames[i] >= 0.42)
    for command in static_page_commands(page):
        assert all(np.isfinite(x) for x in _numbers(command)), command.get("path")
    series = coupling_series(result)
    for key in ("t", "H_true", "H_hat", "error_whole", "error_identifiable"):
        assert np.isfinite(series[key]).all(), key


def _dump_dom(url: str) -> tuple[str, bool]:
    """The page's DOM after Chromium ran it, and whether the virtual time budget ran."""
    proc, virtual = _chromium_run(url, "--dump-dom")
    return proc.stdout.decode(), virtual


def _blended(translucent: np.ndarray, opaque: np.ndarray) -> int:
    """Pixels the opaque ghost paints cyan (g, b high, r low) where the translucent one lets
    the gold base or the red target show through (its red channel is higher)."""
    r, g, b = opaque[..., 0], opaque[..., 1], opaque[..., 2]
    cyan = (r < 0.25) & (g > 0.4) & (b > 0.4)
    return int((cyan & (translucent[..., 0] > r + 0.15)).sum())


def test_ghost_renders_translucent_and_the_plot_follows_the_replay(run_dir, tmp_path,
                                                                 monkeypatch):
    _chromium()
    translucent = _page(run_dir, tmp_path / "translucent.html")
    a = _screenshot((tmp_path / "translucent.html").as_uri(), tmp_path / "translucent.png")
    rgba = estimate_overlay.GHOST_RGBA
    monkeypatch.setattr(estimate_overlay, "GHOST_RGBA", (*rgba[:3], 1.0))
    _page(run_dir, tmp_path / "opaque.html")
    b = _screenshot((tmp_path / "opaque.html").as_uri(), tmp_path / "opaque.png")
    monkeypatch.setattr(estimate_overlay, "GHOST_RGBA", rgba)
    plain_page = _page(run_dir, tmp_path / "plain.html", "--no-estimate")
    c = _screenshot((tmp_path / "plain.html").as_uri(), tmp_path / "plain.png")
    blended, self_blend = _blended(a, b), _blended(b, b)
    print(f"pixels where the ghost blends with the robot behind it: {blended} "
          f"(opaque ghost: {self_blend})")
    assert self_blend == 0 and blended >= MIN_PIXELS
    assert np.abs(a - c).max(axis=2).__gt__(CHANGE).sum() >= MIN_PIXELS  # the pages differ
    # the plot panel (right 40 %) is drawn: lines and axes, not meshcat's sky
    panel = a[:, int(0.62 * a.shape[1]):]
    assert panel.var() > 1e-3 and panel.mean() > c[:, int(0.62 * c.shape[1]):].mean()
    # the cursor follows meshcat's animation clock (the page's link script)
    dom, virtual = _dump_dom((tmp_path / "translucent.html").as_uri())
    marker = 'data-replay-time="'
    assert marker in dom, "the link script found no meshcat animator"
    time = float(dom.split(marker, 1)[1].split('"', 1)[0])
    print(f"replay time read by the plot's cursor after the virtual time budget: {time} s")
    assert time > 0.0 or not virtual  # in real time the DOM is dumped at the first frame
    assert translucent != plain_page


def test_run_report_shows_the_estimate_of_each_estimating_run(run_dir):
    import json

    from arns_pin.results.report import write_report

    metrics = json.loads((run_dir / "metrics.json").read_text())
    md, page = write_report(metrics, run_dir, quiet=True)
    text = page.read_text(encoding="utf-8")
    assert "<h2>Estimate against truth</h2>" in text
    assert "<h3>arns_vffrls</h3>" in text and "<h3>free</h3>" not in text
    assert "href='replays/arns_vffrls.html'" in text
    assert '"H_w[x,x] estimated"' in text  # the coupling plot of the run
    replay = (run_dir / "replays" / "arns_vffrls.html").read_text(encoding="utf-8")
    assert any("/replay/ghost/" in p for p in _object_paths(replay))
    assert not (run_dir / "replays" / "free.html").exists()
    assert "[replay with the estimate](replays/arns_vffrls.html)" in md.read_text()


def test_live_viewer_writes_the_companion_page(run_dir, capsys, no_leftover_server):  # noqa: F811
    assert main(["view", str(run_dir), "--hold", "0.2", "--timeout", "15"]) == 0
    out = capsys.readouterr().out.splitlines()
    line = next(x for x in out if x.startswith("legend and coupling plot beside the replay: "))
    assert out[-1].startswith("meshcat: http://127.0.0.1:")  # the URL last: the viewer is ready
    path = Path(line.split("file://", 1)[1])
    page = path.read_text(encoding="utf-8")
    path.unlink()
    url = out[-1].split()[1]
    assert f'<iframe id="meshcat-pane" src="{url}"' in page
    assert '"H_w[x,x] estimated"' in page and "translucent ghost" in page
    assert "replayTime" not in page  # another origin: no clock link (coupling_plot docstring)
