"""The leaderboard page in a real browser (Debian's chromium, headless):
rows render, sorting reorders them, card text stays inert, a screenshot."""
import shutil
import subprocess

import pytest
from conftest import md_table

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


# ----------------------------------------------------------------- every table, and the page's widths
MEASURE = """<script>window.addEventListener('load', () => {
  const out = {viewport: window.innerWidth, page: document.documentElement.scrollWidth, wrapped: [], underlined: []};
  out.board = document.querySelector('.scroll').getBoundingClientRect().right;
  for (const td of document.querySelectorAll('td')) {
    const ci = td.querySelector('.ci');
    if (!ci || !td.firstChild || td.firstChild.nodeType !== 3) continue;
    const r = document.createRange(); r.selectNodeContents(td.firstChild);
    const lines = el => new Set([...el.getClientRects()].map(x => Math.round(x.top))).size;
    if (lines(r) !== 1 || lines(ci) !== 1 || ci.getBoundingClientRect().top < r.getBoundingClientRect().bottom - 1)
      out.wrapped.push(td.textContent);
  }
  for (const el of document.querySelectorAll('body *'))
    if (getComputedStyle(el).textDecorationLine.includes('underline') && !el.closest('a'))
      out.underlined.push(el.tagName + '.' + el.className);
  out.body = document.body.getBoundingClientRect().width;
  out.clipped = [...document.querySelectorAll('th')].filter(th => th.scrollWidth > th.clientWidth + 1)
    .map(th => th.textContent);
  // a table scrolls in its own box only when it must: a scrolling box is as wide as the page allows
  out.needless_scroll = [...document.querySelectorAll('.scroll')].filter(el => el.scrollWidth > el.clientWidth + 1
    && el.clientWidth < out.body - 2).map(el => el.previousElementSibling && el.previousElementSibling.textContent);
  const h2 = document.querySelector('h2');
  out.first_section = h2.textContent;
  let next = h2.nextElementSibling; while (next && next.tagName !== 'H3') next = next.nextElementSibling;
  out.first_table = next && next.id;
  const legend = document.getElementById('legend').textContent;
  out.unexplained = ['\u2691', '\u2191', '\u2248'].filter(m => [...document.querySelectorAll('td')].some(
    td => td.textContent.includes(m)) && !legend.includes(m));
  const pre = document.createElement('pre'); pre.id = 'measure'; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});</script>"""


@pytest.fixture(scope="module")
def full_page(tmp_path_factory):
    """The committed demo's cards (every suite but KITTI-C) plus a KITTI-C run, rendered now."""
    from conftest import ROOT

    from corruptions import KITTI_C_NAMES

    root = tmp_path_factory.mktemp("full")
    shutil.copytree(ROOT / "reports" / "demo" / "results", root / "r")
    write(root / "r", "kc_model", "clean", None, 4.0, "clean", {"rmse": 4.0, "abs_rel": 0.11, "a1": 0.88})
    for i, n in enumerate(KITTI_C_NAMES):
        for s in range(1, 6):
            write(root / "r", "kc_model", n, float(s), 5.0, metrics={"rmse": 5.0 + i, "abs_rel": 0.12 + 0.01 * s,
                                                                     "a1": 0.86 - 0.02 * s})
    render_report(str(root / "r"), str(root / "out"))
    return root / "out"


def test_the_page_shows_every_table_of_the_markdown(full_page):
    import re

    md = (full_page / "leaderboard.md").read_text()
    html = (full_page / "index.html").read_text()
    in_md = set(re.findall(r'^### .* <a id="([^"]+)"></a>$', md, flags=re.M))
    on_page = set(re.findall(r'<h3 id="([^"]+)"', html))
    assert {"kitti_c", "kitti_c_published", "worst_case", "corruptions_3d", "drop", "leaderboard"} <= in_md
    assert on_page == in_md, in_md ^ on_page
    # a caption in words on every table, the code name only as the anchor
    headings = re.findall(r'<h3 id="[^"]+">([^<]+)</h3>', html) + re.findall(r"^### (.*) <a id=", md, flags=re.M)
    assert headings and not [h for h in headings if re.fullmatch(r"[a-z0-9_]+", h)], headings
    assert not re.search(r">(mu_rmse_natural|t_err_09|t_err_10|mrr_18|fps_depth)<", html), "a raw key shown as a label"
    assert "100 (baseline)" in html and "100 (baseline)" in md
    assert "pgd_auc" not in html.split('<ul class="note incomplete">')[-1][:300]
    assert " lacks " not in md and " lacks " not in html  # every empty aggregate with its reason in words
    # one mark per meaning: ⚑ only for failed effect checks, ↑ for a lower bound (the demo has both)
    flags = re.findall(r'<span class="flag" title="([^"]*)">', html)
    bounds = re.findall(r'<span class="lb" title="([^"]*)">↑</span>', html)
    assert flags and bounds and all(": failed " in f for f in flags) and all("lower bound" in b for b in bounds)


@pytest.mark.parametrize("width", [1366, 1920])
def test_the_page_fits_its_width_reads_like_a_leaderboard_and_explains_its_marks(full_page, width, tmp_path):
    import json

    page = tmp_path / "index.html"
    shutil.copytree(full_page, tmp_path, dirs_exist_ok=True)
    page.write_text((full_page / "index.html").read_text().replace("</body>", MEASURE + "</body>"))
    out = browser(page.as_uri(), "--dump-dom", f"--window-size={width},1000", "--virtual-time-budget=5000")
    assert out.returncode == 0, out.stderr[-2000:]
    m = json.loads(out.stdout.split('<pre id="measure">')[1].split("</pre>")[0].replace("&quot;", '"'))
    assert m["viewport"] == width
    assert m["page"] <= width, f"the page scrolls sideways: {m['page']} px wide in a {width} px window"
    assert m["board"] <= width, "the leaderboard runs past the window"
    assert m["wrapped"] == [], f"numbers or intervals broken over lines: {m['wrapped'][:3]}"
    assert m["underlined"] == [], f"underlined text that is not a link: {m['underlined'][:3]}"
    assert m["body"] >= width - 2 * 40, f"the page uses {m['body']} px of a {width} px window"
    assert m["clipped"] == [], f"column titles clipped: {m['clipped'][:3]}"
    assert m["needless_scroll"] == [], f"tables scrolling in a box narrower than the page: {m['needless_scroll']}"
    assert "split test" in m["first_section"] and m["first_table"] == "leaderboard", m
    assert m["unexplained"] == [], f"marks on the page the legend does not explain: {m['unexplained']}"


def test_a_robodepth_score_off_kitti_is_marked_not_comparable_in_every_output(full_page):
    import csv

    mark = "not comparable with RoboDepth's table"
    md = (full_page / "leaderboard.md").read_text()
    assert mark in md_table(md, "kitti_c")
    import html

    assert mark in html.unescape((full_page / "index.html").read_text().split('<h3 id="kitti_c">')[1].split("<h3")[0])
    assert mark in next(full_page.glob("kitti_c_synthetic*.tex")).read_text()
    rows = list(csv.DictReader(next(full_page.glob("kitti_c_synthetic*.csv")).open()))
    assert rows and all(mark in r["note"] and "data synthetic (RoboDepth: kitti)" in r["note"] for r in rows)


def test_rank_by_reorders_the_leaderboard_and_recomputes_its_bands(full_page, tmp_path):
    from robustbench_sfm.errors import InputError

    def board_rows(out, title="Synthetic world, split test"):
        md = (out / "leaderboard.md").read_text().split(f"## {title}")[1].split('<a id="leaderboard"></a>')[1]
        table = [[c.strip() for c in line.split("|")[1:-1]] for line in md.split("###")[0].splitlines()
                 if line.startswith("| ")]
        return [row[0] for row in table[1:]], {row[0]: dict(zip(table[0], row, strict=True)) for row in table[1:]}

    results = full_page.parent / "r"
    default, _ = board_rows(full_page)
    render_report(str(results), str(tmp_path / "mrr"), rank_by="mrr_15", resamples=500)
    by_mrr, cells = board_rows(tmp_path / "mrr")
    assert sorted(by_mrr) == sorted(default) and by_mrr != default
    mrr = [float(cells[r]["mRR-15"].split()[0]) for r in by_mrr]
    assert mrr == sorted(mrr, reverse=True), "higher is better: the first row has the largest mRR"
    assert "ranked by mRR-15." in (tmp_path / "mrr" / "leaderboard.md").read_text()
    render_report(str(results), str(tmp_path / "kc"), rank_by="robodepth_mce", resamples=500)
    assert "ranked by mCE (RoboDepth)." in (tmp_path / "kc" / "leaderboard.md").read_text()
    with pytest.raises(InputError, match="unknown --rank-by value 'mce'. Did you mean"):
        render_report(str(results), str(tmp_path / "x"), rank_by="mce")


def test_the_readme_shows_the_top_of_the_demo_page():
    from conftest import ROOT

    readme = (ROOT / "README.md").read_text()
    shot = ROOT / "docs" / "leaderboard-top.png"
    assert "](docs/leaderboard-top.png)" in readme
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 50_000
