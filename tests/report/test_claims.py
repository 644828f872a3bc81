"""The report's verdict rules (study/report/claims.py) on small synthetic tables: each rule gives the verdict
its data call for, a copied quantity is labelled 'not a test', an engine's model at consistent states is
labelled so, every quotation of the paper is in the paper's text, and no claim of ours speaks for the paper."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from study.experiments.cases import PipelineChoice, variant_column
from study.pipelines import get_spec
from study.pipelines.result import variant_label
from study.report import claims as C

PAPER = Path("/work/shared/paper/hybrid-mbs-delta-robot.txt")
PAPER_TEXT = next((p for p in (PAPER, Path(__file__).resolve().parent.parent / "docs" / "paper.txt") if p.exists()),
                  None)

#: Every variant key of the pipelines the synthetic tables use (a column each, empty where a pipeline has none).
PIPELINES = ("loop-closure", "simplified", "exudyn", "mujoco", "lumped-mass")
KEYS = sorted({k for p in PIPELINES for k in get_spec(p).variants})


def metric_rows(choice: str, *, kind="line", law="cycloidal", plan=45.0, elevation=45.0, payload=0.0, case=None,
                **values) -> pd.DataFrame:
    """Three chain rows of one case of ``choice``, shaped as the sweep's metrics.csv; ``values`` are metric
    columns (a scalar for every chain, or a list of three)."""
    c = PipelineChoice.parse(choice)
    variant = c.resolved()
    rows = []
    for chain in (1, 2, 3):
        row = {"case": case or f"{choice}|{kind}|{law}|{plan}|{elevation}|{payload}", "pipeline": c.name,
               "variant": variant_label(variant), "label": c.label, "status": "ok", "message": "", "chain": chain,
               "path_kind": kind, "law": law, "plan": plan, "elevation": np.nan if kind == "cycle" else elevation,
               "duration": 0.25, "payload": payload}
        row.update({variant_column(k): variant.get(k, "") for k in KEYS})
        for name, value in values.items():
            row[name] = value[chain - 1] if isinstance(value, (list, tuple)) else value
        rows.append(row)
    return pd.DataFrame(rows)


def data(metrics: pd.DataFrame | None = None, **tables) -> C.StudyData:
    empty = pd.DataFrame(columns=["choice", "status", "message"])
    return C.StudyData(metrics=metrics if metrics is not None else pd.DataFrame(), bench=None, described={},
                       manifest={}, comparison=pd.DataFrame(), status=tables.pop("status", empty),
                       extras=tables.pop("extras", pd.DataFrame()), convergence=None,
                       chain_angles=(30.0, 150.0, 270.0), **tables)


# --- what a comparison tests ---------------------------------------------------------------------------

def test_copied_quantities_are_not_tests_and_consistent_states_are_named():
    projected = get_spec("mujoco").resolve({"drive": "arms", "method": "projected"})
    assert C.comparison_kind("mujoco", projected, "alpha") == C.NOT_A_TEST
    assert C.comparison_kind("mujoco", projected, "tau") == C.AT_CONSISTENT
    tracking = get_spec("mujoco").resolve({"drive": "arms"})
    assert C.comparison_kind("mujoco", tracking, "alpha") is None and C.comparison_kind("mujoco", tracking, "tau") is None
    lumped = get_spec("lumped-mass").resolve({})
    assert {C.comparison_kind("lumped-mass", lumped, q) for q in ("theta", "omega", "alpha")} == {C.NOT_A_TEST}
    assert C.comparison_kind("lumped-mass", lumped, "tau") is None
    assert C.comparison_kind("exudyn", get_spec("exudyn").resolve({}), "tau") == C.AT_CONSISTENT
    assert C.comparison_kind("exudyn", get_spec("exudyn").resolve({"velocity": "raw"}), "tau") is None
    assert C.comparison_kind("simplified", get_spec("simplified").resolve({}), "alpha") is None


def test_a_verdict_outside_the_classes_is_refused():
    with pytest.raises(ValueError, match="verdict"):
        C.Claim("x", "y", "confirmed: exact")


# --- accelerations and torques ---------------------------------------------------------------------------

def test_accelerations_copied_from_the_reference_are_labelled_not_a_test():
    acc = C.accuracy_of("simplified").abs_alpha
    m = pd.concat([
        metric_rows("mujoco:drive=arms,method=projected", max_abs_alpha_error=0.0, rel_max_alpha_error=0.0, peak_alpha=50.0),
        metric_rows("lumped-mass", max_abs_alpha_error=2e-14, rel_max_alpha_error=4e-16, peak_alpha=50.0),
        metric_rows("simplified", max_abs_alpha_error=acc / 10, rel_max_alpha_error=1e-10, peak_alpha=50.0),
        metric_rows("simplified:rod_mass=ignored", max_abs_alpha_error=acc * 10, rel_max_alpha_error=1e-7,
                    peak_alpha=50.0),
    ], ignore_index=True)
    verdicts = {c.claim.split("`")[1]: c.verdict for c in C.claim_accelerations(data(m))}
    assert verdicts == {"mujoco drive=arms method=projected": C.NOT_A_TEST, "lumped-mass": C.NOT_A_TEST,
                        "simplified": C.CONFIRMED, "simplified rod_mass=ignored": C.REFUTED}


def test_torques_on_common_motions_at_consistent_states_and_approximations():
    """Exudyn's torques are at consistent states; an approximation beyond 1e-6 of peak is refuted; the exact
    model's extra motions are left out so that every model is measured on the same motions."""
    m = pd.concat([
        metric_rows("exudyn", rel_max_tau_error=3e-9, max_abs_tau_error=1e-7),
        metric_rows("lumped-mass", rel_max_tau_error=[0.24, 0.1, 0.12], max_abs_tau_error=5.0),
        metric_rows("lumped-mass", payload=2.0, rel_max_tau_error=0.10, max_abs_tau_error=5.0),
        metric_rows("exudyn", payload=2.0, rel_max_tau_error=3e-9, max_abs_tau_error=1e-7),
        metric_rows("simplified", rel_max_tau_error=1e-10, max_abs_tau_error=1e-9),
        metric_rows("simplified", payload=2.0, rel_max_tau_error=1e-10, max_abs_tau_error=1e-9),
        # a motion only the simplified model ran, with an error that would refute it if pooled
        metric_rows("simplified", plan=90.0, rel_max_tau_error=1.0, max_abs_tau_error=9.0),
    ], ignore_index=True)
    found = {c.claim.split("`")[1]: c for c in C.claim_torques(data(m))}
    assert found["exudyn"].verdict == C.AT_CONSISTENT
    assert found["lumped-mass"].verdict == C.REFUTED and "24 %" in found["lumped-mass"].verdict_text
    assert found["simplified"].verdict == C.CONFIRMED  # the plan-90 motion is not common: not pooled
    assert "1 cycloidal line per payload" in found["simplified"].measurement


def test_the_integrators_own_torques_are_measured_from_the_cycle():
    t = np.linspace(0, 0.5, 11)
    ref = np.sin(2 * np.pi * t) * 40.0

    def cycle(choice, error):
        c = PipelineChoice.parse(choice)
        v = c.resolved()
        rows = []
        for chain in (1, 2, 3):
            for k, tk in enumerate(t):
                rows.append({"pipeline": c.name, "label": c.label, "t": tk, "chain": chain,
                             "tau": ref[k] + error * 40.0 * (k == 5), "tau_ref": ref[k],
                             **{variant_column(key): v.get(key, "") for key in KEYS}})
        return pd.DataFrame(rows)

    # MuJoCo's tracking is held to its own stated figure: a third of it passes, three times it does not
    bound = C.accuracy_of("mujoco:drive=arms").rel_tau
    for factor, expected in ((1 / 3, C.CONFIRMED), (3.0, C.REFUTED)):
        samples = pd.concat([cycle("exudyn:velocity=raw", 0.65), cycle("mujoco:drive=arms", factor * bound)],
                            ignore_index=True)
        found = {c.claim.split("`")[1]: c for c in C.claim_torques(data(pd.DataFrame(
            columns=["label", "rel_max_tau_error", "status"]), cycle_samples=samples))}
        raw, tracking = found["exudyn velocity=raw"], found["mujoco drive=arms"]
        # 0.65 x 40 N m over a peak of 40 N m (sin(2 pi t) at t = 0.25 s): 65 % on every chain, far beyond the
        # typical model's 1e-6 of peak
        assert raw.verdict == C.REFUTED and "65 / 65 / 65 %" in raw.measurement
        assert tracking.verdict == expected, (factor, tracking)


# --- the paper's claims ------------------------------------------------------------------------------------

def _extras(choice, middle):
    c = PipelineChoice.parse(choice)
    v = c.resolved()
    t = np.arange(5) * 1e-3
    first = np.array([3.0, -7.0, 2.0, 11.0, -5.0])
    return pd.DataFrame({"label": c.label, "pipeline": c.name, "t": t, "platform_angle_rates_0": first,
                         "platform_angle_rates_1": np.where(middle, 0.3, 0.0), "platform_angle_rates_2": -first,
                         "platform_angles_0": 0.0, "platform_angles_1": np.where(middle, 0.01 * t, 0.0),
                         "platform_angles_2": 0.0, **{variant_column(key): v.get(key, "") for key in KEYS}})


def test_figure5_relation_with_the_middle_angle_at_zero_cannot_fail():
    still = C.claim_figure5(data(extras=_extras("simplified:orientation=euler313,solver=linsolve", middle=False)))
    assert [c.verdict for c in still] == [C.NOT_A_TEST]
    moving = C.claim_figure5(data(extras=_extras("simplified:orientation=euler313,solver=linsolve", middle=True)))
    assert moving[0].verdict != C.NOT_A_TEST


def test_the_papers_literal_combination_reports_where_it_turns_non_finite():
    c = PipelineChoice.parse(C.PAPER_LITERAL)
    v = c.resolved()
    t = np.arange(10) * 1e-3
    rows = []
    for k, tk in enumerate(t):
        for chain in (1, 2, 3):
            bad = k >= 3 and chain == 2  # non-finite from the fourth sample on, on one chain
            rows.append({"pipeline": "simplified", "label": c.label, "t": tk, "chain": chain,
                         "theta": 0.1, "omega": np.nan if bad else 1.0, "omega_ref": 1.0,
                         **{variant_column(key): v.get(key, "") for key in KEYS}})
    status = pd.DataFrame([{"choice": str(c), "pipeline": "simplified", "status": "non-finite", "message": "m"}])
    found = C.claim_paper_combination(data(status=status, samples=pd.DataFrame(rows)))
    assert len(found) == 1 and found[0].verdict == C.NOT_REPRODUCED
    assert "30.0 % of its 10 samples finite" in found[0].measurement and "t = 0.003 s" in found[0].measurement
    assert found[0].quote == C.QUOTES["linsolve"]


def test_the_stated_model_exact_does_not_reproduce_the_paper_and_says_why():
    acc = C.accuracy_of("simplified")
    exact = metric_rows("simplified", law="constant", max_abs_omega_error=acc.abs_omega / 100,
                        rel_max_omega_error=1e-12, max_abs_theta_error=1e-12)
    off = metric_rows("simplified", law="constant", max_abs_omega_error=0.5, rel_max_omega_error=0.4,
                      max_abs_theta_error=1e-2)
    assert C.claim_arm_rates_wrong(data(exact))[0].verdict == C.NOT_REPRODUCED
    assert "|b_i - c_i| = Lf" in C.claim_arm_rates_wrong(data(exact))[0].why
    assert C.claim_arm_rates_wrong(data(off))[0].verdict == C.CONFIRMED
    # the variant that ran is named with every key, not only the defaults' name
    assert "solver=block" in C.claim_arm_rates_wrong(data(exact))[0].measurement


def test_the_in_plane_pattern_by_the_candidate_is_a_candidate_not_a_confirmation():
    """On chain-plane paths (plan 30 for chain 1) the candidate keeps that chain within 1e-3 of peak, the others
    beyond: 'candidate'; the heading reading off on every chain: 'not reproduced'."""
    m = pd.concat([metric_rows(C.CANDIDATE, law="constant", plan=p, rel_max_omega_error=[r1, r2, r3])
                   for p, (r1, r2, r3) in ((30.0, (1e-5, 0.3, 0.4)), (150.0, (0.3, 1e-5, 0.4)),
                                            (270.0, (0.3, 0.4, 1e-5)))], ignore_index=True)
    assert C.claim_in_plane_chain(data(m))[0].verdict == C.CANDIDATE_VERDICT
    m2 = pd.concat([metric_rows(C.HEADING_HYPOTHESIS, law="constant", plan=p, rel_max_omega_error=0.3)
                    for p in (30.0, 150.0, 270.0)], ignore_index=True)
    assert C.claim_in_plane_chain(data(m2))[0].verdict == C.NOT_REPRODUCED


@pytest.mark.skipif(PAPER_TEXT is None, reason="the paper's text is not on this machine")
def test_every_quotation_is_in_the_papers_text():
    paper = C.normalise(PAPER_TEXT.read_text())
    for name, quote in C.QUOTES.items():
        assert C.normalise(quote) in paper, name


def test_every_paper_claim_function_quotes_and_no_claim_of_ours_speaks_for_the_paper():
    import inspect
    for rule in C.PAPER_CLAIMS:
        source = inspect.getsource(rule)
        assert "QUOTES[" in source, rule.__name__
    for topic, rules in C.OUR_CLAIMS.items():
        for rule in rules:
            assert "QUOTES[" not in inspect.getsource(rule), rule.__name__
    # on synthetic data our claims carry no quote and do not have the paper as their subject
    m = pd.concat([metric_rows("simplified", max_abs_alpha_error=1e-9, rel_max_alpha_error=1e-10, peak_alpha=9.0,
                               rel_max_tau_error=1e-10, max_abs_tau_error=1e-9),
                   metric_rows("lumped-mass", max_abs_alpha_error=0.0, rel_max_alpha_error=0.0, peak_alpha=9.0,
                               rel_max_tau_error=0.2, max_abs_tau_error=2.0)], ignore_index=True)
    ours = [c for topic in C.OUR_CLAIMS for c in C.our_claims(data(m), topic)]
    assert ours and all(not c.quote and not re.match(r"(?i)\W*the paper\b", c.claim) for c in ours)
