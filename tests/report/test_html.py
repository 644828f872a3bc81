"""The HTML report (``study/report/html.py``): the report's order (the answer first), a table of contents, tables and figures inside the
one file, nothing loaded from outside; and, where a Chromium is installed, what a real browser draws."""

import base64
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from study.errors import StudyError
from study.report.html import write_html

pytest.importorskip("markdown", reason="the HTML report needs the docs extra: pip install -e '.[docs]'")

#: The colour of the test figure, RGB in [0, 1]: one no figure of the study uses, to find it in a screenshot.
FIGURE_RGB = (0.9, 0.1, 0.6)
#: A screenshot is 'non-blank' when at least this share of its pixels is not white (the page's text, rules and
#: tables cover several per cent of a 1280 x 1600 window; a blank or error page covers none).
MIN_INK = 0.01
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "chrome")
NO_BROWSER = ("no headless Chromium on this machine (install it with 'apt-get install -y chromium', or run "
              "'make html-check', which does)")


class Page(HTMLParser):
    """The parts of a page the tests look at: the report's headings in order, TOC links, tables' cell counts, images,
    every URL a tag would load, and the text of <pre> blocks."""

    def __init__(self, text: str):
        super().__init__()
        self.headings, self.toc, self.images, self.loads, self.pre = [], [], [], [], []
        self.tables: list[list[int]] = []  # per table, the number of cells of each row
        self._stack: list[str] = []
        self._heading = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self._stack.append(tag)
        if tag in ("h1", "h2", "h3") and "main" in self._stack:  # the report's, not the contents' own
            self._heading = [tag, attrs.get("id"), ""]
        if tag == "a" and "nav" in self._stack:
            self.toc.append(attrs["href"])
        if tag == "img":
            self.images.append(attrs["src"])
        for key in ("src", "href", "data", "poster"):
            if key in attrs and tag != "a":
                self.loads.append(attrs[key])
        if tag == "table":
            self.tables.append([])
        if tag == "tr":
            self.tables[-1].append(0)
        if tag in ("td", "th"):
            self.tables[-1][-1] += 1
        if tag == "pre":
            self.pre.append("")

    def handle_endtag(self, tag):
        if tag in ("h1", "h2", "h3") and self._heading:
            self.headings.append(tuple(self._heading))
            self._heading = None
        if self._stack and self._stack[-1] == tag:
            self._stack.pop()

    def handle_data(self, data):
        if self._heading:
            self._heading[2] += data
        if "pre" in self._stack:
            self.pre[-1] += data


def _figure(path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(4, 2), dpi=100, facecolor=FIGURE_RGB)
    fig.savefig(path, facecolor=FIGURE_RGB)
    plt.close(fig)


SMALL = """# A small report

_Generated for a test._

## The answer in brief

- one *point*, with **bold** and `code`

## Figures

![fig_test](figures/fig_test.png)

**Figure 1.** A test figure.

```json
{"x": 1}
## not a heading
```

## The paper's claims

| claim | measurement | verdict |
|---|---|---|
| first | max \\|domega\\| < 1e-08 rad/s | confirmed |
| second <script>alert(1)</script> | `a|b` | refuted |

### A subsection of the claims

Text.

## Provenance

Done.
"""


@pytest.fixture
def small_report(tmp_path) -> Path:
    (tmp_path / "figures").mkdir()
    _figure(tmp_path / "figures" / "fig_test.png")
    (tmp_path / "report.md").write_text(SMALL)
    return tmp_path


def test_report_order_toc_tables_and_embedded_figure(small_report):
    page_path = write_html(small_report)
    assert page_path == small_report / "index.html"
    text = page_path.read_text()
    page = Page(text)
    names = [name for _, _, name in page.headings]
    # the report's own order: the page opens on what report.md opens on
    assert names == ["A small report", "The answer in brief", "Figures", "The paper's claims",
                     "A subsection of the claims", "Provenance"]
    assert text.index("Generated for a test") < text.index("The answer in brief</h2>")
    # the table of contents links every section and subsection, in the page's order
    assert page.toc == ["#" + hid for tag, hid, _ in page.headings if tag != "h1"]
    # the claims table: a header and two rows of three cells (the escaped '|' and the code span's stay inside)
    assert page.tables == [[3, 3, 3]]
    # a '## ' line inside a code block is code, not a heading
    assert "## not a heading" in page.pre[0]
    # raw HTML in the Markdown is shown, never run
    assert "<script" not in text and "&lt;script&gt;" in text
    # the figure is inside the page, byte for byte
    (src,) = page.images
    assert src.startswith("data:image/png;base64,")
    assert base64.b64decode(src.split(",", 1)[1]) == (small_report / "figures" / "fig_test.png").read_bytes()
    # nothing a tag would load comes from outside the file
    assert page.loads == [src]


def test_errors_name_what_is_missing(tmp_path, small_report):
    with pytest.raises(StudyError, match="no report at"):
        write_html(tmp_path / "nowhere")
    (small_report / "figures" / "fig_test.png").unlink()
    with pytest.raises(StudyError, match="fig_test.png"):
        write_html(small_report)
    (small_report / "report.md").write_text("# T\n\n![x](https://example.org/x.png)\n")
    with pytest.raises(StudyError, match="external image"):
        write_html(small_report)
    assert not (small_report / "index.html").exists()  # nothing half-written


@pytest.fixture(scope="module")
def generated_report(study_report, tmp_path_factory) -> Path:
    """A small study's real report: the session's (tests/conftest.py, the one test_report.py checks),
    copied so that the page is written beside a copy of it."""
    copy = tmp_path_factory.mktemp("html") / "report"
    shutil.copytree(study_report, copy)
    return copy


def _pipe_tables(markdown_text: str) -> list[int]:
    """The column count of each pipe table in the Markdown (from its header row)."""
    lines = markdown_text.splitlines()
    return [lines[i - 1].count("|") - 1 for i, line in enumerate(lines) if re.fullmatch(r"\|(---\|)+", line)]


def test_generated_report(generated_report):
    text = write_html(generated_report).read_text()
    page = Page(text)
    source = (generated_report / "report.md").read_text()
    h2 = [name for tag, _, name in page.headings if tag == "h2"]
    # the first screen is the answer in brief, and it carries numbers (the answer with its measurements)
    assert h2[0] == "The answer in brief" and "The paper's claims" in h2
    brief = source.split("## The answer in brief", 1)[1].split("\n## ", 1)[0]
    assert re.search(r"\d", brief)
    # every pipe table of report.md is one HTML table whose every row has the header's number of cells
    columns = _pipe_tables(source)
    assert len(columns) >= 3 and sorted(rows[0] for rows in page.tables) == sorted(columns)
    assert all(len(set(rows)) == 1 for rows in page.tables)
    # every figure the report shows is embedded
    assert len(page.images) == source.count("](figures/") > 0
    assert all(src.startswith(("data:image/png;base64,", "data:image/gif;base64,")) for src in page.images)
    assert all(src.startswith("data:") for src in page.loads)


@pytest.fixture(scope="session")  # session: set up (and skipped) before the module's generated report
def browser() -> str:
    """The Chromium executable (the test is skipped, before any report is made, where there is none)."""
    found = next((path for name in BROWSERS if (path := shutil.which(name))), None)
    if found is None and os.environ.get("CI"):
        # CI installs Chromium first (.ci/run): there a missing browser is a failure, never a skip
        pytest.fail(f"CI is set but {NO_BROWSER}")
    if found is None:
        pytest.skip(NO_BROWSER)
    return found


def _screenshot(browser: str, page: Path, out: Path, size=(1280, 1600)) -> np.ndarray:
    """Headless Chromium's screenshot of ``page`` (RGB floats in [0, 1], shape (height, width, 3))."""
    from matplotlib.image import imread

    # --no-sandbox: the tests run as root here and in CI, where Chromium's sandbox refuses to start; a
    # profile of its own, so that two runs never share a lock.
    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               f"--user-data-dir={out.parent / 'chromium-profile'}", f"--screenshot={out}",
               f"--window-size={size[0]},{size[1]}", page.resolve().as_uri()]
    run = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and out.exists(), f"{browser} failed: {run.stderr[-2000:]}"
    return imread(out)[..., :3]


def test_browser_draws_the_generated_report(browser, generated_report, tmp_path):
    image = _screenshot(browser, write_html(generated_report), tmp_path / "report.png")
    assert image.shape == (1600, 1280, 3)
    ink = np.mean(image.min(axis=-1) < 0.9)  # share of pixels that are not white
    dark = np.mean(image.max(axis=-1) < 0.35)  # share of dark pixels: the text
    assert ink > MIN_INK and dark > MIN_INK / 10, (ink, dark)


def test_browser_decodes_the_embedded_figure(browser, small_report, tmp_path):
    image = _screenshot(browser, write_html(small_report), tmp_path / "small.png")
    # the figure's colour is on screen: the data URI was decoded and drawn (400 x 200 px in a 1280 x 1600
    # window: about 4 % of it; 1 % allows for borders and scaling). 0.02 per channel allows for PNG rounding
    # and colour management.
    match = np.all(np.abs(image - np.array(FIGURE_RGB)) < 0.02, axis=-1)
    assert np.mean(match) > 0.01, np.mean(match)
