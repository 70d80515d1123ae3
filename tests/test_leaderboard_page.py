"""The leaderboard page in a real browser (Debian's chromium, headless):
rows render, sorting reorders them, card text stays inert, a screenshot."""
import shutil
import subprocess

import pytest

from corruptions import NAMES
from robustbench_sfm import cards
from robustbench_sfm import results as R
from robustbench_sfm.reporting.report import render_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium installed (apt-get install -y chromium)")
EVIL = "<script>document.title='pwned'</script>evil"


def write(results, model, name, level, rmse, kind="corruption", metrics=None):
    R.write_card(cards.make_card(
        model={"name": model, "weights_sha256": "abcdef0123", "weights": "checkpoint"},
        dataset={"name": "synthetic@v1@96x320", "split": "test", "kind": "synthetic", "size": [96, 320]},
        perturbation={"kind": kind, "name": name, "level": level}, protocol={"name": "kitti_eigen", "version": "1"},
        seed=0, metrics=metrics or {"rmse": rmse, "abs_rel": rmse / 40, "a1": 1 - rmse / 20}, n_images=4,
        suite={"name": "all", "version": "3"}), results)


def browser(url, *extra, timeout=120):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    root = tmp_path_factory.mktemp("page")
    for model, base in (("alpha", 4.0), ("beta", 6.0), (EVIL, 5.0)):
        write(root / "r", model, "clean", None, base, "clean")
        for i, n in enumerate(NAMES):
            write(root / "r", model, n, 5.0, base + 1 + 0.1 * i)
    write(root / "r", "alpha", "efficiency", None, None, "efficiency",
          {"fps_depth_b1": 42.0, "params_depth": 2e6, "params_pose": 1e6, "j_per_frame_depth": None})
    render_report(str(root / "r"), str(root / "out"))
    return root / "out" / "index.html"


def rows_in_order(dom):
    """The models in the order of the leaderboard's (first table's) rows."""
    board = dom.split("<tbody>")[1].split("</tbody>")[0]
    return sorted(("alpha", "beta", "evil"), key=board.index)


def test_rows_render_and_card_text_stays_inert(page):
    out = browser(page.as_uri(), "--dump-dom")
    assert out.returncode == 0, out.stderr[-2000:]
    dom = out.stdout
    assert "alpha (abcdef01)" in dom and "beta (abcdef01)" in dom
    assert "&lt;script&gt;document.title='pwned'&lt;/script&gt;evil" in dom  # shown as text ...
    assert "<title>robustbench-sfm leaderboard</title>" in dom and "pwned</title>" not in dom  # ... never run
    assert "Reported by the papers, not reproduced here" in dom
    assert '<td data-v="42">42.000</td>' in dom and '<td data-v="3">3.000</td>' in dom  # fps, params (M)


def test_sorting_by_a_column_changes_the_order(page):
    asc = browser(page.as_uri() + "#sort=clean_rmse", "--dump-dom").stdout
    desc = browser(page.as_uri() + "#sort=clean_rmse-desc", "--dump-dom").stdout
    assert 'data-sorted="clean_rmse"' in asc and 'data-sorted="clean_rmse-desc"' in desc
    assert rows_in_order(asc) == ["alpha", "evil", "beta"]
    assert rows_in_order(desc) == ["beta", "evil", "alpha"]


def test_screenshot(page, tmp_path):
    shot = tmp_path / "leaderboard.png"
    out = browser(page.as_uri(), f"--screenshot={shot}", "--window-size=1400,1600")
    assert out.returncode == 0 and shot.stat().st_size > 10_000, out.stderr[-2000:]
