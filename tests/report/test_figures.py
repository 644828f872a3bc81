"""Every figure a designer reads, as the report draws it from the session's small study (which holds every
figure's inputs): each figure's legend lies outside every axes (their data area, tick labels and axis labels),
titles do not collide, no two series in one figure share a colour, each series' colour and marker is its
pipeline-variant's for the whole study, quantities a variant takes from the reference are not drawn, and every
caption is at most 60 words with the numbers in a table under it."""

from __future__ import annotations

import itertools
import re

import matplotlib
import matplotlib.colors
import pytest
from matplotlib.collections import QuadMesh

from study.experiments.cases import PipelineChoice
from study.experiments.design import STUDY_CHOICES, TORQUE_CHOICES
from study.experiments.paper_path import CYCLE_CHOICES, PAPER_PATH_CHOICES
from study.pipelines import get_spec, pipeline_names
from study.report.figures import FIGURES, table_markdown
from study.report.figures.common import DPI

MAX_CAPTION_WORDS = 60


@pytest.fixture(scope="module")
def drawn(written_report):
    """Every figure module on the session's small study, as its report drew it (tests/conftest.py): its
    data, and its matplotlib figure (kept, with its canvas)."""
    return written_report[1], written_report[2]


def _overlap(a, b) -> bool:
    return a.width > 0 and a.height > 0 and b.width > 0 and b.height > 0 and a.overlaps(b)


def _legends(fig):
    return [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]


def _plotted(fig):
    """(label, colour as RGBA, marker) of every line and scatter of the figure; colour maps excluded."""
    out = []
    for ax in fig.axes:
        for line in ax.get_lines():
            out.append((line.get_label(), matplotlib.colors.to_rgba(line.get_color()), line.get_marker()))
        for coll in ax.collections:
            if isinstance(coll, QuadMesh) or not len(coll.get_facecolors()):
                continue
            out.append((coll.get_label(), tuple(coll.get_facecolors()[0]), None))
    return out


def _neutral(rgba) -> bool:
    r, g, b, _ = rgba
    return abs(r - g) < 1e-9 and abs(g - b) < 1e-9


def test_every_figure_is_drawn(drawn):
    made, figures = drawn
    assert set(made) == set(FIGURES)
    missing = {name: got["missing"] for name, (_, got) in made.items() if "missing" in got}
    assert not missing, f"figures the small study should draw: {missing}"
    # the animation draws no numbered figure; every other module left one open figure
    assert set(figures) >= set(FIGURES) - {"anim_cycle"}


@pytest.mark.parametrize("name", [f for f in FIGURES if f != "anim_cycle"])
def test_legend_outside_the_data_and_no_title_collides(drawn, name):
    fig = drawn[1][name]
    # the boxes of the picture the report saved: the figure as save() left it, at the resolution it was saved
    # at (another layout pass moved boxes by up to 9 px: constrained layout is not a fixed point of itself)
    assert fig.dpi == matplotlib.rcParams["savefig.dpi"] == DPI
    renderer = fig.canvas.get_renderer()
    axes = [ax for ax in fig.axes if ax.get_visible()]
    for legend in _legends(fig):
        box = legend.get_window_extent(renderer)
        for ax in axes:
            # the data area, and (stricter) the axes with its ticks, tick labels and axis labels
            assert not _overlap(box, ax.get_window_extent(renderer)), f"{name}: legend over a data area"
            assert not _overlap(box, ax.get_tightbbox(renderer)), f"{name}: legend over an axes' labels"
    titles = [ax.title for ax in axes if ax.get_title()]
    if fig._suptitle is not None:
        titles.append(fig._suptitle)
    boxes = [t.get_window_extent(renderer) for t in titles]
    for (a, ta), (b, tb) in itertools.combinations(zip(boxes, titles), 2):
        assert not _overlap(a, b), f"{name}: titles {ta.get_text()!r} and {tb.get_text()!r} collide"
    if fig._suptitle is not None:  # the figure title clear of every panel
        for ax in axes:
            assert not _overlap(fig._suptitle.get_window_extent(renderer), ax.get_window_extent(renderer))


@pytest.mark.parametrize("name", [f for f in FIGURES if f != "anim_cycle"])
def test_no_two_series_share_a_colour(drawn, name):
    plotted = _plotted(drawn[1][name])
    named = {(label, colour) for label, colour, _ in plotted if not label.startswith("_")}
    by_colour: dict = {}
    for label, colour in named:
        by_colour.setdefault(colour, set()).add(label)
    shared = {c: labels for c, labels in by_colour.items() if len(labels) > 1}
    assert not shared, f"{name}: series sharing a colour: {shared}"
    by_label: dict = {}
    for label, colour in named:
        by_label.setdefault(label, set()).add(colour)
    assert all(len(c) == 1 for c in by_label.values()), f"{name}: a series in two colours"
    # an unnamed artist is a mark in a neutral colour, or part of a named series (its colour)
    for label, colour, _ in plotted:
        if label.startswith("_"):
            assert _neutral(colour) or colour in by_colour, f"{name}: an unnamed coloured artist {colour}"


@pytest.mark.parametrize("name", [f for f in FIGURES if f != "anim_cycle"])
def test_series_are_drawn_in_their_spec_style(drawn, name):
    """A series labelled as a pipeline-variant (the spec's short label) has that variant's colour and
    marker, so a colour means one pipeline-variant in every figure."""
    styles = {}
    for pipeline in pipeline_names():
        spec = get_spec(pipeline)
        styles[spec.short_label(spec.defaults())] = spec.style()
        for key, style in spec.styles.items():
            styles[spec.short_label(spec.resolve(dict(i.split("=", 1) for i in key.split(","))))] = style
    for label, colour, marker in _plotted(drawn[1][name]):
        if label in styles and label != "loop-closure":
            assert colour == matplotlib.colors.to_rgba(styles[label].colour), f"{name}: {label} off its colour"
            if marker is not None:
                assert marker == (styles[label].marker or "None"), f"{name}: {label} off its marker"


@pytest.mark.parametrize("name", FIGURES)
def test_caption_says_what_to_see_and_the_numbers_go_to_a_table(drawn, name):
    module, data = drawn[0][name]
    words = len(re.findall(r"\S+", module.caption(data)))
    assert words <= MAX_CAPTION_WORDS, f"{name}: caption of {words} words"
    rows = module.table(data)
    lines = table_markdown(rows)
    if rows:  # a header, a rule, one line per row, a blank line after; every row as many cells as the header
        assert len(lines) == len(rows) + 3 and lines[-1] == ""
        assert len({line.count(" | ") for line in lines[:1] + lines[2:-1]}) == 1


def test_figures_leave_out_quantities_taken_from_the_reference(drawn):
    """lumped-mass and MuJoCo's projected arms take theta, omega, alpha from the closed form: Figures 10 and
    11 do not draw them (comparing a quantity with itself is no test); their torques stay in 12 and 13."""
    figures = drawn[1]
    copied = {"lumped-mass", "lumped-mass split=two-thirds", "mujoco drive=arms method=projected"}
    for name in ("fig10_cycle_kinematics", "fig11_alpha_deviation"):
        labels = {label for label, _, _ in _plotted(figures[name])}
        assert not labels & copied, f"{name} draws {labels & copied}"
    for name in ("fig12_cycle_torques", "fig13_torque_errors"):
        labels = {label for label, _, _ in _plotted(figures[name])}
        assert copied <= labels, f"{name} lacks {copied - labels}"


def test_every_variant_the_study_runs_has_its_own_style():
    """Each pipeline-variant of the study's choices declares a style, and no two share a colour."""
    from study.experiments.convergence import CONVERGENCE_CHOICES
    choices = {*STUDY_CHOICES, *TORQUE_CHOICES, *PAPER_PATH_CHOICES, *CYCLE_CHOICES, *CONVERGENCE_CHOICES}
    for text in sorted(choices):
        choice = PipelineChoice.parse(text)
        assert get_spec(choice.name).declares_style(choice.resolved()), f"no style declared for {text}"
    for pipeline in pipeline_names():  # the forward-dynamics mode of every pipeline that has one
        spec = get_spec(pipeline)
        if "forward" in spec.variants.get("mode", ()):
            assert any("mode=forward" in key.split(",") for key in spec.styles), f"{pipeline}: no forward style"
    colours = {}
    for pipeline in pipeline_names():
        spec = get_spec(pipeline)
        for key, style in {"": spec.style(), **spec.styles}.items():
            rgba = matplotlib.colors.to_rgba(style.colour)
            assert rgba not in colours, f"{pipeline} {key}: colour of {colours.get(rgba)}"
            colours[rgba] = f"{pipeline} {key}".strip()


def test_a_style_key_must_name_a_variant():
    from study.pipelines.spec import PipelineSpec, Style, absolute
    with pytest.raises(ValueError, match="style key"):
        PipelineSpec(name="x", run=None, variants={"a": ("p", "q")}, tolerances=lambda v: absolute(1e-9, 1e-9),
                     styles={"a=r": Style("tab:red", "o")})
    with pytest.raises(ValueError, match="style key"):  # the default itself is not another variant
        PipelineSpec(name="x", run=None, variants={"a": ("p", "q")}, tolerances=lambda v: absolute(1e-9, 1e-9),
                     styles={"a=p": Style("tab:red", "o")})


def test_table_markdown_renders_rows():
    lines = table_markdown([{"variant": "simplified", "max (rad/s)": 1.234e-11}, {"variant": "a|b", "n": 3}])
    assert lines[0] == "| variant | max (rad/s) | n |"
    assert lines[2] == "| simplified | 1.23e-11 |  |" and lines[3] == "| a\\|b |  | 3 |"
    assert table_markdown([]) == []


def test_a_laid_out_figure_is_saved_at_its_own_size_and_any_other_is_cropped(tmp_path):
    """save(): a figure with a layout engine keeps its canvas (figsize x savefig.dpi pixels: the engine fitted
    its content into it); one without is cropped to what it drew (here a label beyond its canvas, kept)."""
    import matplotlib.pyplot as plt
    from PIL import Image

    from study.report.figures.common import save

    dpi = plt.rcParams["savefig.dpi"]
    laid_out, _ = plt.subplots(figsize=(4.0, 3.0), layout="constrained")
    (path,) = save(laid_out, tmp_path, "laid_out")
    assert Image.open(path).size == (round(4.0 * dpi), round(3.0 * dpi))
    free = plt.figure(figsize=(4.0, 3.0))
    free.add_subplot().set_xlabel("a label drawn far below the canvas", labelpad=200)
    (path,) = save(free, tmp_path, "free")
    width, height = Image.open(path).size
    assert height > round(3.0 * dpi)  # the crop took in the label outside the canvas
