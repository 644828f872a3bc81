"""``delta-study html``: ``report/report.md`` as one self-contained page, ``report/index.html``.

The page is the report in its own order (the answer in brief first: the page's first screen), with a
table of contents of its sections, its tables rendered and its figures embedded as base64
PNG data, so that the one file can be mailed, archived or opened offline: it loads nothing from anywhere
(no scripts, fonts, style sheets or images outside the file). The Markdown is rendered by Python-Markdown
(the ``docs`` extra) with the extensions for the subset the report uses: pipe tables, fenced code blocks
and heading anchors. Raw HTML in the Markdown is not passed through but shown as text: the report holds
none, and a message quoted in it (an engine's, a file name) must not become markup.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from study.errors import StudyError
from study.io import atomic_path
from study.paths import REPORT, ReportDir

#: Headings listed in the table of contents: the sections (##) and their subsections (###).
TOC_DEPTH = "2-3"
#: The Python-Markdown extensions for the report's subset of Markdown.
EXTENSIONS = ("tables", "fenced_code", "toc")
#: Image types the page embeds, by file suffix.
IMAGE_TYPES = {".png": "image/png", ".gif": "image/gif"}

_FENCE = re.compile(r"^(```|~~~)")
_IMG = re.compile(r'<img\b[^>]*?\bsrc="([^"]*)"')
_EXTERNAL = re.compile(r"^([a-z][a-z0-9+.-]*:|//)", re.I)

STYLE = """
:root { --ink: #1d232b; --muted: #5b6573; --rule: #d9dee5; --band: #f4f6f9; --accent: #1f5fa8; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.55 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: var(--ink); background: #fff; }
.layout { display: flex; align-items: flex-start; max-width: 1400px; margin: 0 auto; }
nav.toc { position: sticky; top: 0; flex: 0 0 260px; max-height: 100vh; overflow-y: auto; padding: 24px 16px;
          border-right: 1px solid var(--rule); background: var(--band); font-size: 13px; }
nav.toc h2 { font-size: 13px; text-transform: uppercase; letter-spacing: .05em; color: var(--muted); margin: 0 0 8px; }
nav.toc ul { list-style: none; margin: 0; padding-left: 0; }
nav.toc ul ul { padding-left: 14px; }
nav.toc li { margin: 3px 0; }
nav.toc a { color: var(--ink); text-decoration: none; }
nav.toc a:hover { color: var(--accent); text-decoration: underline; }
main { flex: 1 1 auto; min-width: 0; padding: 24px 40px 64px; }
h1 { font-size: 28px; line-height: 1.25; margin: 8px 0 4px; }
h2 { font-size: 21px; margin: 36px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--rule); }
h3 { font-size: 17px; margin: 24px 0 8px; }
a { color: var(--accent); }
.scroll { overflow-x: auto; margin: 12px 0 20px; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid var(--rule); padding: 5px 9px; text-align: left; vertical-align: top; }
thead th { background: var(--band); }
tbody tr:nth-child(even) { background: #fafbfc; }
section#claims table td:first-child { font-weight: 600; min-width: 14em; }
section#claims table td:last-child { min-width: 16em; }
code { font: 12.5px/1.4 ui-monospace, "DejaVu Sans Mono", Menlo, Consolas, monospace; background: var(--band);
       padding: 1px 4px; border-radius: 3px; }
pre { background: var(--band); padding: 12px; overflow-x: auto; border-radius: 4px; }
pre code { padding: 0; background: none; }
img { display: block; max-width: 100%; height: auto; margin: 12px 0 4px; border: 1px solid var(--rule); }
footer { margin-top: 48px; padding-top: 8px; border-top: 1px solid var(--rule); color: var(--muted); font-size: 12px; }
@media (max-width: 900px) { .layout { display: block; } nav.toc { position: static; max-height: none;
  border-right: 0; border-bottom: 1px solid var(--rule); } main { padding: 16px; } }
@media print { nav.toc { display: none; } main { padding: 0; } }
"""


def _headings(lines: list[str]) -> list[int | None]:
    """For each line, its heading level (1, 2, ...) or None; lines inside fenced code are never headings."""
    out: list[int | None] = []
    fenced = False
    for line in lines:
        if _FENCE.match(line):
            fenced = not fenced
            out.append(None)
            continue
        match = re.match(r"^(#{1,6}) ", line) if not fenced else None
        out.append(len(match.group(1)) if match else None)
    return out


def _embed_images(body: str, base: Path) -> str:
    """Every ``<img src>`` replaced by its file's bytes as a data URI; an external or missing image is an
    error (the page must load nothing from outside itself)."""
    def inline(match: re.Match) -> str:
        src = html.unescape(match.group(1))
        if src.startswith("data:"):
            return match.group(0)
        if _EXTERNAL.match(src):
            raise StudyError(f"the report refers to an external image {src!r}; the HTML page embeds only "
                             f"local figures")
        path = (base / src).resolve()
        kind = IMAGE_TYPES.get(path.suffix.lower())
        if kind is None:
            raise StudyError(f"the report's image {src!r} is not one of {', '.join(IMAGE_TYPES)}")
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise StudyError(f"the report's figure {path} cannot be read ({exc.strerror or exc}); "
                             f"rerun 'delta-study report'") from None
        uri = f"data:{kind};base64,{base64.b64encode(data).decode('ascii')}"
        return match.group(0).replace(match.group(1), uri)
    return _IMG.sub(inline, body)


def _toc_list(tokens: list[dict]) -> str:
    if not tokens:
        return ""
    items = "".join(f'<li><a href="#{t["id"]}">{t["name"]}</a>{_toc_list(t["children"])}</li>' for t in tokens)
    return f"<ul>{items}</ul>"


def _sections(tokens: list[dict]) -> list[dict]:
    """The TOC entries below the page's title (its one h1 holds them all as children)."""
    out = []
    for token in tokens:
        out += token["children"] if token["level"] == 1 else [token]
    return out


def render(text: str, base: Path) -> str:
    """The complete HTML page of the report's Markdown ``text``; figures are read relative to ``base``."""
    try:
        import markdown
    except ImportError:
        raise StudyError("the HTML report needs the Python-Markdown package of the docs extra: "
                         "pip install -e '.[docs]'") from None
    md = markdown.Markdown(extensions=list(EXTENSIONS), extension_configs={"toc": {"toc_depth": TOC_DEPTH}},
                           output_format="html")
    # No raw HTML: '<' and '&' in the text are shown as written (see the module docstring).
    md.preprocessors.deregister("html_block")
    md.inlinePatterns.deregister("html")
    body = md.convert(text)
    body = _embed_images(body, base)
    body = body.replace("<table>", '<div class="scroll"><table>').replace("</table>", "</table></div>")
    body = _mark_claims(body)
    h1 = re.search(r"<h1\b[^>]*>(.*?)</h1>", body, flags=re.S)
    title = html.unescape(re.sub(r"<[^>]+>", "", h1.group(1))) if h1 else "delta-study report"
    toc = _toc_list(_sections(md.toc_tokens))
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
            f'<div class="layout">\n<nav class="toc" aria-label="Contents"><h2>Contents</h2>{toc}</nav>\n'
            f"<main>\n{body}\n<footer>Generated from <code>report.md</code> by <code>delta-study html</code> "
            f"(<code>study/report/html.py</code>); the code, the report and its figures are under the MIT licence "
            f"(<code>LICENSE</code>).</footer>\n</main>\n</div>\n</body>\n</html>\n")


def _mark_claims(body: str) -> str:
    """Wrap the claims section (its h2 up to the next h2) in ``<section id="claims">`` for its styling."""
    match = re.search(r'<h2 id="[^"]*">The paper(?:&rsquo;|\'|&#39;)s claims</h2>', body)
    if not match:
        return body
    end = body.find("<h2", match.end())
    end = len(body) if end < 0 else end
    return body[:match.start()] + '<section id="claims">\n' + body[match.start():end] + "</section>\n" + body[end:]


def write_html(report_dir: str | Path = REPORT) -> Path:
    """Render ``report_dir/report.md`` as ``report_dir/index.html`` (written atomically); returns its path.

    Raises
    ------
    StudyError
        No report.md in ``report_dir``, a figure it names that cannot be read, or the docs extra missing.
    """
    folder = ReportDir(Path(report_dir))
    source = folder.report
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyError(f"no report at {source}; run 'delta-study report' first") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"cannot read {source}: {getattr(exc, 'strerror', None) or exc}") from None
    page = render(text, source.parent)
    target = folder.root / "index.html"
    with atomic_path(target) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return target
