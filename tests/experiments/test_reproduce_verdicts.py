"""The reproduction report's verdicts from hand-made measures: each claim split
into sub-claims with their own verdicts and figures, "not testable at this
scale" with its reason, the cross-check of the stability run against Table 2,
the title, and the measures and verdicts over seeds.  Every expected value is
written by hand here."""

from __future__ import annotations

import math

import pytest

from colswarm.experiments.reproduce import (
    FAILS,
    HOLDS,
    UNTESTABLE,
    UNTESTABLE_NOISE,
    Stat,
    _judge_stability,
    _judge_trajectory,
    _md_head,
    _md_summary,
    judge_measures,
    judge_seeds,
    scenarios,
    seeded,
    title,
)
from tests.helpers import ROOT

COLS = ("ko=1000", "ko=1200", "ko=1400", "ko=1600", "rho=5", "rho=15")


@pytest.fixture(scope="module")
def small_scs():
    return scenarios(ROOT / "scenarios", "small")


def traj(**kw):
    """A trajectory_measures row: a complete run that recovered, no stagnation."""
    row = {"reversals_per_robot": 1.0, "oscillation_near": 0.01, "robots_near": 400,
           "stagnating_max": 0, "tail_passed_step": 250, "status": "complete",
           "free_status": "complete", "fe_last": 0.1, "fe_free_last": 0.1, "recovered": True,
           "recovery_step": 300, "min_clearance": 0.5, "min_robot_distance": 0.5,
           "rr_max": 0, "ro_max": 0, "rr_steps": 0, "ro_steps": 0, "correction_steps": 0,
           "corrections_max": 0, "correction_max": 0.0, "oscillation_noise_floor": ""}
    row.update(kw)
    return row


def stab(rmax=None, oi=None):
    rmax = {"a": 5.0, "b": 50.0, "c": 60.0, "d": 2.4, "e": 2.1, **(rmax or {})}
    oi = {"a": 18.0, "b": 30.0, "c": 20.0, "d": 3.0, "e": 2.0, **(oi or {})}
    return {p: {"status": "complete", "rmax": rmax[p], "at_step": 100, "oi": oi[p]}
            for p in "abcde"}


def table2(b=(20, 25, 30, 40, 50, 60), c=(20, 25, 30, 40, 50, 60)):
    t = {}
    for p, row in (("a", (2.4,) * 6), ("b", b), ("c", c), ("d", (2.2,) * 6),
                   ("e", (1.8,) * 6)):
        t.update({(p, col): float(v) for col, v in zip(COLS, row, strict=True)})
    return t


def conv(ratio=0.002):
    return {"status": "complete", "complete": True, "vg0": 100.0, "vg_end": 100.0 * ratio,
            "vg_ratio": ratio, "mono": True, "fe0": 0.3, "fe_end": 0.001, "fe_ratio": 0.003}


def measures(tm=None, st=None):
    tm = tm or {p: traj() for p in "abcde"}
    return {"conv": {p: conv() for p in "abcde"}, "pert": {p: conv() for p in "abcde"},
            "tm": tm, "tr": tm, "stability": st or stab(), "parted": dict.fromkeys("abcde", 20)}


# ------------------------------------------------------------------ sub-claims
def test_fig11_with_both_halves_failing_is_fails_not_partly():
    """The issue's Fig. 11 at small scale: (d) 9.04 and (e) 7.53 against the
    threshold of 6 both fail, (a)-(c) 18.7, 5.46, 8.31: (b) fails too. The
    claim fails, 2 of 5 sub-claims hold, each with its own figure."""
    claims = _judge_stability(stab(oi={"a": 18.7, "b": 5.46, "c": 8.31, "d": 9.04, "e": 7.53}),
                              table2())
    c = claims["fig11"]
    assert c.verdict == FAILS
    assert c.tally == "2 of 5 sub-claims hold"
    assert [(s.text, s.verdict, s.numbers) for s in c.subs] == [
        ("(a) oscillatory", HOLDS, "18.7"), ("(b) oscillatory", FAILS, "5.46"),
        ("(c) oscillatory", HOLDS, "8.31"), ("(d) not oscillatory", FAILS, "9.04"),
        ("(e) not oscillatory", FAILS, "7.53")]
    assert c.subs[3].rule == "oscillation index <= 6"
    # only (d) and (e) fail: still "fails", never "partly"
    c = _judge_stability(stab(oi={"d": 9.04, "e": 7.53}), table2())["fig11"]
    assert (c.verdict, c.tally) == (FAILS, "3 of 5 sub-claims hold")
    assert _judge_stability(stab(), table2())["fig11"].verdict == HOLDS


def test_a_claim_fails_when_both_of_its_halves_fail(small_scs):
    """(d) recovers (error at end 0.11 within 1.1 x 0.1 + 0.01) and nothing
    stagnates: both halves of "(d) does not recover; it stagnates" fail."""
    tm = {p: traj() for p in "abcde"}
    tm["d"] = traj(fe_last=0.11, fe_free_last=0.1, recovered=True, stagnating_max=0)
    _, claims = _judge_trajectory(tm, small_scs["trajectory"])
    c = claims["d_stagnates"]
    assert [s.verdict for s in c.subs] == [FAILS, FAILS]
    assert (c.verdict, c.tally) == (FAILS, "0 of 2 sub-claims hold")
    assert c.subs[0].numbers == ("error at end 0.11, without obstacles 0.1, tail passed at "
                                 "step 250")
    assert c.subs[1].numbers == "0 robots"
    # one half holds: the claim still fails, and says which half
    tm["d"] = traj(recovered=False, stagnating_max=0)
    c = _judge_trajectory(tm, small_scs["trajectory"])[1]["d_stagnates"]
    assert [s.verdict for s in c.subs] == [HOLDS, FAILS]
    assert (c.verdict, c.tally) == (FAILS, "1 of 2 sub-claims hold")
    tm["d"] = traj(recovered=False, stagnating_max=12)
    assert _judge_trajectory(tm, small_scs["trajectory"])[1]["d_stagnates"].verdict == HOLDS


def test_recovery_is_not_testable_when_no_pattern_recovers(small_scs):
    """The small scale's numbers: no pattern recovers by step 400 (errors at end
    0.17, 0.173, 0.209, 0.621, 0.136 against 0.0928, 0.0869, 0.0869, 0.0981,
    0.0981): the recovery sub-claims are not testable, with those numbers; the
    stagnation sub-claims are still judged."""
    ends = {"a": (0.17, 0.0928), "b": (0.173, 0.0869), "c": (0.209, 0.0869),
            "d": (0.621, 0.0981), "e": (0.136, 0.0981)}
    tm = {p: traj(fe_last=e, fe_free_last=f, recovered=False, recovery_step=None)
          for p, (e, f) in ends.items()}
    _, claims = _judge_trajectory(tm, small_scs["trajectory"])
    d, e = claims["d_stagnates"], claims["e_recovers"]
    assert [s.verdict for s in d.subs] == [UNTESTABLE, FAILS]
    assert d.verdict == FAILS  # the stagnation half fails on its own
    assert [s.verdict for s in e.subs] == [UNTESTABLE, HOLDS]
    assert (e.verdict, e.tally) == (UNTESTABLE, "1 of 2 sub-claims hold")
    why = e.subs[0].why
    assert "no pattern recovers" in why
    for text in ("(d) 0.621 vs 0.0981", "(a) 0.17 vs 0.0928", "of 400"):
        assert text in why
    # one pattern recovers: recovery can show at this scale, and is judged
    tm["a"] = traj(recovered=True)
    _, claims = _judge_trajectory(tm, small_scs["trajectory"])
    assert claims["d_stagnates"].subs[0].verdict == HOLDS  # (d) does not recover
    assert claims["e_recovers"].subs[0].verdict == FAILS


def test_oscillation_sub_claims_name_the_failing_pattern_and_its_run(small_scs):
    """The full scale's (b): 0.198 reversals per near robot in a run that diverged
    at step 101: (b) fails and says so; (a) 6.99 and (c) 5.03 hold. (d) 1.18
    reversals is not below (b)'s 0.198, its second difference 0.0106 is below
    0.071, 0.0266, 0.0469: one sub-claim of two."""
    tm = {"a": traj(reversals_per_robot=6.99, oscillation_near=0.071),
          "b": traj(reversals_per_robot=0.198, oscillation_near=0.0266,
                    status="diverged at step 101"),
          "c": traj(reversals_per_robot=5.03, oscillation_near=0.0469),
          "d": traj(reversals_per_robot=1.18, oscillation_near=0.0106),
          "e": traj(reversals_per_robot=0.725, oscillation_near=0.00878)}
    _, claims = _judge_trajectory(tm, small_scs["trajectory"])
    c = claims["oscillate"]
    assert [(s.verdict, s.numbers) for s in c.subs] == [
        (HOLDS, "6.99"), (FAILS, "0.198; run diverged at step 101"), (HOLDS, "5.03")]
    assert (c.verdict, c.tally) == (FAILS, "2 of 3 sub-claims hold")
    less = claims["d_less"]
    assert [s.verdict for s in less.subs] == [FAILS, HOLDS]
    assert less.subs[0].numbers == "(d) 1.18; (a) 6.99, (b) 0.198, (c) 5.03"
    assert less.verdict == FAILS
    # below the noise floor the oscillation measures are not judged
    floor = "below the noise floor: the noise alone moves a robot sideways by 0.01"
    tm = {p: {**t, "oscillation_noise_floor": floor} for p, t in tm.items()}
    _, claims = _judge_trajectory(tm, small_scs["trajectory"])
    assert {s.verdict for s in claims["oscillate"].subs} == {UNTESTABLE_NOISE}
    assert claims["oscillate"].subs[0].why == floor
    assert claims["d_less"].verdict == UNTESTABLE_NOISE


# ------------------------------------------------------------------ cross-check
def test_a_verdict_that_table2_contradicts_is_flagged():
    """The issue's small scale: the stability run's (b) 18.3 and (c) 19.2 reach
    10, Table 2's (b) 7.5, 9.98 and (c) 4.12, 3.38, 8.25 do not: the claim is
    judged on both (it fails) and both disagreements are flagged."""
    t2 = table2(b=(20, 25.6, 7.5, 9.98, 18.3, 18.3), c=(4.12, 3.38, 8.25, 10.7, 19.1, 19.1))
    c = _judge_stability(stab(rmax={"b": 18.3, "c": 19.2}), t2)["large"]
    assert [(s.source, s.verdict) for s in c.subs] == [
        ("stability run", HOLDS), ("stability run", HOLDS), ("Table 2", FAILS),
        ("Table 2", FAILS)]
    assert (c.verdict, c.tally) == (FAILS, "2 of 4 sub-claims hold")
    assert c.subs[2].numbers == "7.5 to 25.6; below: ko=1400 7.5, ko=1600 9.98"
    assert c.subs[3].numbers == "3.38 to 19.1; below: ko=1000 4.12, ko=1200 3.38, ko=1400 8.25"
    assert len(c.flags) == 2
    assert c.flags[0].startswith("stability run says holds ((b) reaches tens to hundreds: 18.3)"
                                 ", but Table 2 says fails")
    assert "7.5" in c.flags[0] and "3.38" in c.flags[1]
    assert c.disagreeing == ["stability run and Table 2 disagree"]
    # both sources agree: no flag
    c = _judge_stability(stab(rmax={"b": 18.3, "c": 19.2}), table2())["large"]
    assert (c.verdict, c.flags) == (HOLDS, [])


def test_summary_states_each_claim_with_its_failing_sub_claims_and_flags(small_scs):
    st = stab(rmax={"b": 18.3, "c": 19.2}, oi={"d": 9.04, "e": 7.53})
    t2 = table2(b=(20, 25.6, 7.5, 9.98, 18.3, 18.3))
    f = judge_measures(small_scs, measures(st=st), t2)
    text = _md_summary(f)
    assert "partly" not in text
    row = next(line for line in text.splitlines() if line.startswith("| (a)-(c) oscillatory"))
    assert row == ("| (a)-(c) oscillatory, (d), (e) not (Fig. 11) | fails | 3 of 5 hold; fails: "
                   "(d) not oscillatory, (e) not oscillatory | - |")
    row = next(line for line in text.splitlines() if line.startswith("| (b), (c) maximum"))
    assert row.endswith("| fails | 3 of 4 hold; fails: (b) reaches tens to hundreds in every "
                        "column | stability run and Table 2 disagree |")
    assert "- **Cross-check ((b), (c) maximum eigenvalue tens to hundreds):** stability run " \
           "says holds" in text


# ----------------------------------------------------------------- the title
def test_title_carries_scale_and_parameters_and_warns_off_the_paper_scale(small_scs):
    assert title("small", "defaults") == ("# colswarm reproduction report: small scale, "
                                          "defaults parameters")
    assert title("full", "calibrated", 3) == ("# colswarm reproduction report: full scale, "
                                              "calibrated parameters, 3 seeds (jittered starts)")
    assert title("full", "/x/mine.toml").endswith("full scale, parameters from mine.toml")
    f = judge_measures(small_scs, measures(), table2())
    head = _md_head(f, "small", 60.0, "")
    assert head[0] == "# colswarm reproduction report: small scale, defaults parameters\n"
    assert head[1].startswith("> **Warning:** small scale: these runs are not the paper's sizes")
    assert "verdicts at this scale may differ from those at full scale" in head[1]
    full = scenarios(ROOT / "scenarios", "full")
    head = _md_head(judge_measures(full, measures(), table2()), "full", 60.0, "", "calibrated")
    assert head[0] == "# colswarm reproduction report: full scale, calibrated parameters\n"
    assert not any("Warning" in line for line in head)


# ------------------------------------------------------------------- seeds
def test_stat_is_mean_std_and_n_of_the_finite_values():
    s = Stat([1.0, 3.0, None, math.nan])
    assert (s.mean, s.n, s.of, s.min, s.max) == (2.0, 2, 4, 1.0, 3.0)
    assert s.std == pytest.approx(math.sqrt(2.0))
    assert f"{s:.3g}" == "2 ± 1.4 (n = 2 of 4)"
    assert f"{Stat([5.0]):.3g}" == "5 (n = 1)"
    assert f"{Stat([None]):.3g}" == "-"


def test_seeds_give_the_mean_of_each_measure_and_count_the_seeds_a_verdict_held_in(small_scs):
    """Two seeds: (d)'s oscillation index 5 (not oscillatory: holds) and 9 (fails):
    the sub-claim fails, holding in 1 of 2 seeds, on the mean 7 ± 2.8 (n = 2);
    (b)'s max spectral radius 40 and 60: 50 ± 14 (n = 2), holds in both."""
    m0 = measures(st=stab(rmax={"b": 40.0}, oi={"d": 5.0}))
    m1 = measures(st=stab(rmax={"b": 60.0}, oi={"d": 9.0}))
    m0["tm"] = {p: traj(fe_last=0.1) for p in "abcde"}
    m1["tm"] = {p: traj(fe_last=0.3) for p in "abcde"}
    f = judge_seeds(small_scs, [m0, m1], [table2(), table2()])
    assert f.seeds == 2
    d = f.claims["fig11"].subs[3]
    assert (d.verdict, d.held, d.seeds) == (FAILS, 1, 2)
    assert d.numbers == "7 ± 2.8 (n = 2)"
    assert d.shown == "fails (holds in 1 of 2 seeds)"
    assert f.claims["fig11"].shown == "fails (holds in 1 of 2 seeds)"
    b = f.claims["large"].subs[0]
    assert (b.shown, b.numbers) == ("holds in 2 of 2 seeds", "50 ± 14 (n = 2)")
    st = f.stability["b"]["rmax"]
    assert (st.mean, st.n) == (50.0, 2)
    assert f.tm["a"]["fe_last"].mean == pytest.approx(0.2)
    assert f"{f.tm['a']['fe_last']:.3g}" == "0.2 ± 0.14 (n = 2)"
    assert str(f.conv_ok["a"]) == "yes"
    # one seed: that seed's own findings, plain numbers
    one = judge_seeds(small_scs, [m0], [table2()])
    assert one.seeds == 1 and one.claims["fig11"].subs[3].numbers == "5"
    assert one.claims["fig11"].subs[3].shown == HOLDS


def test_seeded_scenarios_jitter_the_start_and_keep_a_larger_jitter(small_scs):
    s1 = seeded(small_scs, 1)
    assert s1["trajectory"].formation.seed == 1
    assert s1["trajectory"].formation.jitter == pytest.approx(0.01)
    assert s1["convergence_perturbed"].formation.jitter == pytest.approx(0.2)
    assert s1["convergence_perturbed"].formation.seed == 1
    assert small_scs["trajectory"].formation.jitter == 0.0  # the one-seed start is untouched
    noisy = {"t": small_scs["trajectory"].with_overrides({"noise.actuation": 0.001})}
    assert seeded(noisy, 3)["t"].noise.seed == 3


@pytest.mark.parametrize("k", ["0", "-2", "x", "1.5", "", "10001"])
def test_bad_seeds_exit_2_with_one_line(tmp_path, capsys, k):
    from colswarm.cli import main

    out = tmp_path / "out"
    assert main(["reproduce", "--seeds", k, "--out", str(out), "--quiet",
                 "--scenarios", str(ROOT / "scenarios")]) == 2
    err = capsys.readouterr().err
    assert "--seeds" in err and "integer from 1 to 10000" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_one_seed_plans_the_runs_as_before_and_seeds_plan_their_own(small_scs, tmp_path):
    """--seeds 1: the runs in OUT/runs/<name> from the files' exact start (jitter 0);
    seed s: OUT/runs/seed-<s>/<name>, jittered, with content keys of their own."""
    from colswarm.experiments.reproduce import case_key, plan

    one = plan(small_scs, tmp_path)
    assert one[0][0] == "trajectory-a-detect"
    assert one[0][3] == str(tmp_path / "runs" / "trajectory-a-detect")
    assert all(c[1]["formation"].get("jitter", 0.0) == 0.0 for c in one
               if not c[0].startswith("convergence_perturbed"))
    s1 = plan(seeded(small_scs, 1), tmp_path, 1)
    assert s1[0][0] == "seed-1/trajectory-a-detect"
    assert s1[0][3] == str(tmp_path / "runs" / "seed-1" / "trajectory-a-detect")
    assert [c[0].split("/")[1] for c in s1] == [c[0] for c in one]
    s0 = plan(seeded(small_scs, 0), tmp_path, 0)
    keys = [{case_key(c) for c in p} for p in (one, s0, s1)]
    assert all(len(k) == 30 for k in keys)
    assert not keys[0] & keys[1] and not keys[1] & keys[2]
    # seed 1 of the perturbed start is the file's own (jitter 0.2 d, seed 1): the same
    # inputs, the same key; every other seeded run differs from the one-seed runs
    same = {c[0] for c in one if case_key(c) in keys[2]}
    assert same == {f"convergence_perturbed-{p}" for p in "abcde"}


# ------------------------------------------------- the report from synthetic runs
def synthetic_run(n=50, status="complete", **cols):
    """A run dict like read_run's, with every metric column; ``cols`` override."""
    import numpy as np

    steps = np.arange(n, dtype=float)
    m = {"step": steps, "formation_error_mean": np.full(n, 0.1),
         "formation_error_max": np.full(n, 0.2), "min_robot_distance": np.full(n, 0.9),
         "min_obstacle_clearance": np.full(n, 1.0), "contacts_robot_robot": np.zeros(n),
         "contacts_robot_obstacle": np.zeros(n), "Vg": 100.0 * 0.9 ** steps,
         "head_x_mean": steps, "step_max": np.full(n, 0.1),
         "engine_correction_max": np.zeros(n), "engine_corrections": np.zeros(n),
         "x_min": np.linspace(0.0, 200.0, n),  # the tail passes the last obstacle
         "near_obstacle": np.zeros(n), "oscillation_near": np.zeros(n),
         "lateral_reversals": np.zeros(n), "ever_near": np.full(n, 10.0),
         "stagnating": np.zeros(n)}
    m.update({k: np.asarray(v, dtype=float) for k, v in cols.items()})
    return {"metrics": m, "manifest": {"status": status, "steps": n - 1},
            "positions": np.zeros((2, 3, 2)), "steps": np.array([0, n - 1])}


def synthetic_summary(tmp_path, reversals, vg_up=(), rho_max=None, rho_wiggle=(), t2_best="e",
                      fe_end=None, stagnating=()):
    """The summary of a report on synthetic runs: {claim: (verdict, sub-claims)}.
    Table 2's (b) and (c) are their stability runs' maxima, (e) 1, the others 2."""
    import numpy as np

    from colswarm.config import load_scenario
    from colswarm.experiments.reproduce import SCENARIOS, report

    scs = {n: load_scenario(ROOT / "scenarios" / f"{n}.toml") for n in SCENARIOS}
    runs = {}
    rho_max = rho_max or {"a": 2.0, "b": 50.0, "c": 30.0, "d": 1.8, "e": 1.5}
    n = 50
    for p in "abcde":
        near = np.zeros(n)
        near[10:30] = 5
        fe = np.full(n, 0.1)
        if fe_end and p in fe_end:
            fe[-1] = fe_end[p]
        runs[f"trajectory-{p}-detect"] = synthetic_run(
            lateral_reversals=np.full(n, 10.0 * reversals[p]), near_obstacle=near,
            oscillation_near=np.full(n, 0.01 * reversals[p]), formation_error_mean=fe,
            stagnating=np.full(n, 3.0 if p in stagnating else 0.0))
        runs[f"trajectory-{p}-resolve"] = synthetic_run()
        runs[f"trajectory-{p}-free"] = synthetic_run()
        vg = 100.0 * 0.8 ** np.arange(n)
        if p in vg_up:
            vg[20] = vg[19] * 1.5  # Vg rises once
        runs[f"convergence-{p}"] = synthetic_run(Vg=vg)
        runs[f"convergence_perturbed-{p}"] = synthetic_run(
            Vg=vg, formation_error_mean=np.geomspace(0.3, 0.001, n))
        series = np.linspace(1.0, rho_max[p], 40)
        if p in rho_wiggle:
            series = 1.0 + (rho_max[p] - 1.0) * (np.arange(40) % 2)
        runs[f"stability-{p}"] = {**synthetic_run(), "stability": {
            "step": np.arange(40.0), "spectral_radius": series}}
    cols = ["ko=1000", "rho=5"]
    t2 = {(p, c): (float(rho_max[p]) if p in "bc" else 1.0 if p == "e" else 2.0)
          for p in "abcde" for c in cols}
    if t2_best != "e":
        t2[(t2_best, "ko=1000")] = 0.5  # beats (e) in one column
    text = report(tmp_path, scs, runs, "(table)\n", t2, [], [], "full", 1.0)
    assert "partly" not in text and "does not hold" not in text
    summary = text.split("## Summary")[1].split("## 1.")[0]
    rows = [line.split(" | ") for line in summary.splitlines()
            if line.startswith("| ") and not line.startswith("| claim")]
    return {r[0][2:]: (r[1], r[2]) for r in rows}


def test_report_verdicts_on_synthetic_runs_with_known_answers(tmp_path):
    """The paper's story, as synthetic runs: every claim holds, all its sub-claims."""
    rev = {"a": 5, "b": 5, "c": 5, "d": 1, "e": 0.5}
    v = synthetic_summary(tmp_path, rev, rho_wiggle="abc", fe_end={"d": 0.5}, stagnating="d")
    assert v == {
        "Fig. 7: all patterns converge to the target": ("holds", "5 of 5 hold"),
        "Fig. 7 from a perturbed start: all patterns converge (target and formation)":
            ("holds", "5 of 5 hold"),
        "(a), (b), (c) oscillate near obstacles": ("holds", "3 of 3 hold"),
        "(d) oscillates less than (a)-(c)": ("holds", "2 of 2 hold"),
        "(d) does not recover; it stagnates in front of the large obstacle":
            ("holds", "2 of 2 hold"),
        "(e) recovers the formation without stagnating": ("holds", "2 of 2 hold"),
        "(b), (c) maximum eigenvalue tens to hundreds": ("holds", "4 of 4 hold"),
        "(a)-(c) oscillatory, (d), (e) not (Fig. 11)": ("holds", "5 of 5 hold"),
        "Table 2: (e) smallest in every column": ("holds", "3 of 3 hold"),
    }


def test_report_verdicts_turn_when_the_runs_do_and_name_what_failed(tmp_path):
    rev = {"a": 5, "b": 1, "c": 5, "d": 6, "e": 0.5}  # (b) smooth, (d) the worst
    v = synthetic_summary(tmp_path, rev, vg_up="b", t2_best="d", stagnating="e",
                          rho_max={"a": 2, "b": 5, "c": 30, "d": 2, "e": 1.5})
    assert v["Fig. 7: all patterns converge to the target"] == (
        "fails", "4 of 5 hold; fails: (b) converges")  # (b)'s Vg rose
    assert v["(a), (b), (c) oscillate near obstacles"] == (
        "fails", "2 of 3 hold; fails: (b) oscillates near obstacles")
    assert v["(d) oscillates less than (a)-(c)"] == (
        "fails", ("0 of 2 hold; fails: (d) oscillates less by reversals per near robot, "
        "(d) oscillates less by second difference near obstacles"))
    # (d) recovered (the same error as without obstacles) and did not stagnate
    assert v["(d) does not recover; it stagnates in front of the large obstacle"] == (
        "fails", ("0 of 2 hold; fails: (d) does not recover its formation, (d) stagnates in "
        "front of an obstacle"))
    assert v["(e) recovers the formation without stagnating"] == (
        "fails", "1 of 2 hold; fails: (e) does not stagnate")
    # (b) only 5, in the stability run and in Table 2 alike
    assert v["(b), (c) maximum eigenvalue tens to hundreds"] == (
        "fails", ("2 of 4 hold; fails: (b) reaches tens to hundreds, (b) reaches tens to "
        "hundreds in every column"))
    assert v["(a)-(c) oscillatory, (d), (e) not (Fig. 11)"] == (  # none wiggles
        "fails", "2 of 5 hold; fails: (a) oscillatory, (b) oscillatory, (c) oscillatory")
    assert v["Table 2: (e) smallest in every column"] == (  # (d) wins one column
        "fails", "2 of 3 hold; fails: (e) smallest at ko=1000")


def test_a_claim_not_testable_in_every_seed_does_not_read_as_held_in_none():
    """The outsider read "not testable at this scale (holds in 0 of 2 seeds)"
    as a failure."""
    from colswarm.experiments.reproduce import FAILS, HOLDS, UNTESTABLE, Claim, SubClaim

    untested = SubClaim("(e) recovers", UNTESTABLE, "-", held=0, seeds=2, untested=2)
    held = SubClaim("(e) does not stagnate", HOLDS, "0", held=2, seeds=2)
    claim = Claim("(e) recovers without stagnating", (untested, held), held=0, seeds=2)
    assert claim.shown == f"{UNTESTABLE} in 2 of 2 seeds"
    assert untested.shown == f"{UNTESTABLE} in 2 of 2 seeds"
    some = SubClaim("(e) recovers", UNTESTABLE, "-", held=1, seeds=2, untested=1)
    assert some.shown == f"{UNTESTABLE} in 1 of 2 seeds, holds in 1"
    one_failed = SubClaim("(e) recovers", UNTESTABLE, "-", held=0, seeds=3, untested=2)
    assert one_failed.shown == f"{UNTESTABLE} in 2 of 3 seeds, fails in 1"
    assert Claim("x", (SubClaim("y", FAILS, "1", held=1, seeds=2),), held=1, seeds=2
                 ).shown == "fails (holds in 1 of 2 seeds)"
