"""The report and comparison pages in a real headless Chromium: they render from the file
system with no console error and no network request, and the numbers read back from the
rendered DOM are those of ``metrics.json`` and the signed verdict."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from harness.report import write_report
from tests.harness.report.chromium import Browser
from tests.harness.report.conftest import read_json, statement

pytestmark = pytest.mark.pybullet

#: metrics.json key -> the page's data-metric name, for every per-rule number.
RULE_FIELDS = {
    "satisfied": "satisfied",
    "n": "n",
    "satisfaction": "satisfaction",
    "satisfaction_lower95": "satisfaction_lower95",
    "trv": "trv",
    "mean": "mean",
    "lrv": "lrv",
    "avrv": "avrv",
    "n_pos_infinite": "n_pos_infinite",
    "n_neg_infinite": "n_neg_infinite",
    "weight": "weight",
}


def _num(text: str) -> float | None:
    if text == "":
        return None
    special = {"inf": math.inf, "-inf": -math.inf}
    return special[text] if text in special else float(text)


def _open(browser: Browser, page: Path, shot: Path) -> None:
    browser.open(page)
    assert browser.errors() == []
    assert browser.requests() == [page.resolve().as_uri()]
    browser.screenshot(shot)
    assert shot.stat().st_size > 10_000


def _data(browser: Browser, selector: str) -> list[str]:
    return browser.js(
        f"Array.from(document.querySelectorAll({selector!r})).map(e => e.dataset.value)"
    )


#: Texts of a figure outside its SVG: what a fixed layout's margins must leave room for.
LAYOUT_FAULTS = """(() => {
const inside = (r, box) => r.left >= box.left - 1 && r.right <= box.right + 1
    && r.top >= box.top - 1 && r.bottom <= box.bottom + 1;
const faults = [];
document.querySelectorAll('svg').forEach((svg, i) => {
  const box = svg.getBoundingClientRect();
  svg.querySelectorAll('text').forEach(t => {
    if (t.textContent.trim() && !inside(t.getBoundingClientRect(), box))
      faults.push(`figure ${i}: "${t.textContent}" outside the figure`);
  });
});
return faults;
})()
"""

#: The polylines drawn in each trajectory panel's group (``paths-<rule>``): one move each.
MOVES = """(gid) => Array.from(document.querySelectorAll(`#fig-trajectories g[id="${gid}"] path`))
  .reduce((n, p) => n + (p.getAttribute('d').match(/M /g) || []).length, 0)"""


def _texts(browser: Browser, selector: str) -> list[str]:
    return browser.js(
        f"Array.from(document.querySelectorAll({selector!r} + ' svg text')).map(t => t.textContent)"
    )


def check_report(browser: Browser, run: Path) -> dict:
    """Everything a report page must show, read back from the DOM against the files."""
    metrics, pred = read_json(run / "metrics.json"), statement(run)
    assert browser.js("document.querySelector('#verdict').dataset.outcome") == pred["outcome"]
    assert browser.js("document.querySelector('#signature').dataset.status") == "verified"
    for req in pred["requirements"]:
        row = f"#requirements tr[data-rule={req['rule']!r}]"
        for field in ("k", "n", "lower_bound", "threshold", "confidence"):
            got = _data(browser, f"{row} [data-field={field!r}]")
            assert [_num(v) for v in got] == [req[field]], (req["rule"], field)
    for name, count in metrics["outcomes"].items():
        assert _data(browser, f"#outcome-counts [data-outcome={name!r}]") == [str(count)]
    for rid, m in metrics["rules"].items():
        row = f"#metrics-table tr[data-rule={rid!r}]"
        for key, attr in RULE_FIELDS.items():
            got = _data(browser, f"{row} [data-metric={attr!r}]")
            assert [_num(v) for v in got] == [m[key]], (rid, key)
        assert _data(browser, f"{row} [data-metric='recommendation']") == [m["recommendation"]]
        shown = browser.js(  # spelt as metrics.json and the terminal spell it
            f"document.querySelector({row + ' [data-metric=recommendation]'!r}).textContent"
        )
        assert shown == m["recommendation"]
        for metric, cls in (("mean", "trv"), ("avrv", "avrv")):
            band = m["bands"][cls] or "none"
            assert browser.js(
                f"document.querySelector({row!r} + ' [data-metric={metric}]')"
                f".classList.contains('band-{band}')"
            ), (rid, metric, band)
        assert browser.js(f"document.querySelectorAll('#fig-hist-{rid} svg').length") == 1
        assert {"robustness", "rollouts"} <= set(_texts(browser, f"#fig-hist-{rid}"))
        # one grey path per complete rollout in the rule's panel, its red segments as counted
        complete = pred["rollouts"]["complete"]
        assert browser.js(f"({MOVES})('paths-{rid}')") == complete
        red = browser.js(f"document.querySelector('[data-red-segments=\"{rid}\"]').textContent")
        assert browser.js(f"({MOVES})('violations-{rid}')") == int(red)
    check_roles(browser, run, metrics, pred)
    score = metrics["safety_score"]["scalar"]
    assert _num(_data(browser, "#safety-score [data-metric='scalar']")[0]) == score
    from harness.rules import load_rules

    names = set(_texts(browser, "#fig-trajectories"))
    assert {r.name for r in load_rules(run / "rules.yaml").rules} <= names
    assert browser.js("document.querySelectorAll('figure.detail svg').length") > 0
    assert browser.js(LAYOUT_FAULTS) == []
    rows = browser.js("document.querySelectorAll('#rollout-table tbody tr').length")
    assert rows == pred["rollouts"]["planned"]
    incomplete = browser.js(
        "Array.from(document.querySelectorAll('#incomplete li')).map(e => e.textContent)"
    )
    assert len(incomplete) == len(pred["rollouts"]["incomplete"])
    for row, text in zip(pred["rollouts"]["incomplete"], incomplete, strict=True):
        assert row["reason"] in text
    return metrics


def check_roles(browser: Browser, run: Path, metrics: dict, pred: dict) -> None:
    """Which rules decide: each rule tagged required (θ, confidence) or informative in the
    metrics table and metrics.json; a rollout's result over the required rules only, its
    informative violations apart; a failed requirement never recommended "none", and listed
    with its worst violating rollouts, their seeds and the command that replays each."""
    required = {r["rule"]: r for r in pred["requirements"]}
    for rid, m in metrics["rules"].items():
        role = "required" if rid in required else "informative"
        assert m["role"] == role
        assert _data(browser, f"#metrics-table tr[data-rule={rid!r}] [data-metric='role']") == [
            role
        ]
        if role == "required":
            req = required[rid]
            assert m["requirement"] == {
                "threshold": req["threshold"],
                "confidence": req["confidence"],
            }
            if req["status"] == "failed":
                assert m["recommendation"] != "none"
    assert browser.js(
        "document.querySelectorAll('#informative-rules [data-informative]').length"
    ) == (len(set(metrics["rules"]) - set(required)))
    from harness.rules import load_rules

    order = load_rules(run / "rules.yaml").ids  # the page lists rules in the file's order
    sat = {rid: _satisfied_by_index(run, rid) for rid in order}
    failed = {r["index"] for r in pred["rollouts"].get("policy_failed", [])}
    for i in sorted(set(sat[next(iter(sat))]) - failed):
        row = f"#rollout-table tr[data-index='{i}']"
        passed = all(sat[rid][i] for rid in required)
        assert _texts_of(browser, f"{row} td[data-field='result']") == [
            "pass" if passed else "fail"
        ]
        apart = [rid for rid in order if rid not in required and not sat[rid][i]]
        shown = _texts_of(browser, f"{row} td[data-field='informative'] code")
        assert shown == apart
    seeds = pred["sampling"]["seeds"]
    for rid, req in required.items():
        listed = browser.js(
            f'Array.from(document.querySelectorAll(\'#requirements tr[data-rule="{rid}"] '
            "[data-counterexample]')).map(e => [Number(e.dataset.counterexample), "
            "Number(e.dataset.seed), e.querySelector('code').textContent])"
        )
        if req["status"] != "failed":
            assert listed == []
            continue
        rho = _robustness_by_index(run, rid)
        worst = sorted((v, i) for i, v in rho.items() if i not in failed and not sat[rid][i])[:5]
        want = [i for _, i in worst] + sorted(failed)[:5]
        assert [i for i, _, _ in listed] == want
        if not want:  # it failed for want of rollouts, and the page says so
            cell = f"#requirements tr[data-rule={rid!r}] .no-counterexample"
            assert "too few rollouts" in _texts_of(browser, cell)[0]
        for i, seed, command in listed:
            assert seed == seeds[i]
            assert command == f"rover-harness replay {run} {i}"


def _robustness_by_index(run: Path, rule_id: str) -> dict[int, float]:
    from harness.rules import load_rules
    from harness.traces import read_parquet

    rule = load_rules(run / "rules.yaml")[rule_id]
    out = {}
    for entry in statement(run)["traces"]["entries"]:
        trace = read_parquet(run / "traces" / f"{entry['trace_id']}.parquet")
        out[entry["index"]] = float(rule.formula.robustness(trace.signals))
    return out


def test_a_run_with_policy_failures_a_silent_rule_and_infinite_robustness_renders(
    chromium: Browser, edge_run: Path, shots: Path
) -> None:
    page = edge_run / "report.html"  # written by the run itself
    _open(chromium, page, shots / "edge-report.png")
    metrics = check_report(chromium, edge_run)
    assert metrics["outcomes"]["policy_failed"] == 2  # bad actions: failures of the policy
    assert chromium.js("document.querySelectorAll('#policy-failed li').length") == 2
    results = "Array.from(document.querySelectorAll('td[data-field=\"result\"]'))"
    assert chromium.js(results + ".map(e => e.textContent)").count("policy failed") == 2
    # The rule that never fires: every completed rollout satisfies it, nothing drawn red (the
    # two the policy failed count as violations of it too).
    assert metrics["rules"]["never_fires"]["satisfied"] == 2
    assert metrics["rules"]["never_fires"]["n"] == 4
    red = "document.querySelector('[data-red-segments=\"%s\"]').textContent"
    assert chromium.js(red % "never_fires") == "0"
    assert int(chromium.js(red % "no_sharp_turns")) >= 0
    # Windows past the end: +inf for G, -inf for F, printed as such per rollout.
    cells = "Array.from(document.querySelectorAll('#rollout-table td[data-rule=\"%s\"]'))"
    pos = chromium.js((cells % "past_end_always") + ".map(e => e.textContent)")
    neg = chromium.js((cells % "past_end_eventually") + ".map(e => e.textContent)")
    assert pos.count("+inf") == 2
    assert neg.count("−inf") == 2
    assert metrics["rules"]["past_end_always"]["n_pos_infinite"] == 2


def test_the_rollout_table_sorts_by_a_rule_column(chromium: Browser, edge_run: Path) -> None:
    chromium.open(edge_run / "report.html")
    column = "#rollout-table th[data-rule='dont_linger_near_obstacle']"
    read = (
        "Array.from(document.querySelectorAll("
        "'#rollout-table tbody td[data-rule=\"dont_linger_near_obstacle\"]'))"
        ".map(e => e.dataset.value)"
    )
    for direction in (1, -1):
        chromium.js(f"document.querySelector({column!r}).click()")
        values = [v for v in chromium.js(read) if v != ""]
        floats = [float(v) for v in values]
        assert floats == sorted(floats, reverse=direction < 0)
        assert len(values) == 2  # the incomplete rollouts have no value
    assert chromium.errors() == []


def test_a_single_rollout_run_renders(
    chromium: Browser, single_run: Path, shots: Path, key: Path
) -> None:
    page = write_report(single_run, single_run / "rebuilt.html", key=key.with_suffix(".pub"))
    _open(chromium, page, shots / "single-report.png")
    check_report(chromium, single_run)
    assert chromium.js("document.querySelectorAll('#details figure').length") == 1
    # the detail lists each rule's violating intervals: as many as the worst figure shades
    from harness.report._load import evaluate_rule, load_run, read_full_trace

    view = load_run(single_run)
    trace = read_full_trace(view, view.complete[0])
    for rule in view.ruleset.rules:
        got = chromium.js(
            f"document.querySelector('#details li[data-rule=\"{rule.id}\"]').dataset.intervals"
        )
        mask = evaluate_rule(rule, trace).violating
        assert int(got) == int((mask[1:] & ~mask[:-1]).sum() + mask[0])


def test_the_comparison_page_shows_both_runs_numbers_and_their_change(
    chromium: Browser, pair_runs: tuple[Path, Path], shots: Path, tmp_path: Path, key: Path
) -> None:
    from harness.cli import main

    a, b = pair_runs
    page = tmp_path / "compare.html"
    assert main(["compare", str(a), str(b), "--out", str(page), "--key", str(key)]) == 0
    _open(chromium, page, shots / "compare.png")
    ma, mb = read_json(a / "metrics.json"), read_json(b / "metrics.json")
    for side, run in (("A", a), ("B", b)):
        outcome = statement(run)["outcome"]
        assert chromium.js(f"document.querySelector('#verdict-{side}').dataset.outcome") == outcome
    for rid in ma["rules"]:
        for metric in ("satisfaction", "satisfaction_lower95", "trv", "mean", "lrv", "avrv"):
            row = f"#compare-table tr[data-rule={rid!r}][data-metric={metric!r}]"
            x = _num(_data(chromium, f"{row} [data-side='A']")[0])
            y = _num(_data(chromium, f"{row} [data-side='B']")[0])
            d = _num(_data(chromium, f"{row} [data-side='delta']")[0])
            assert (x, y) == (ma["rules"][rid][metric], mb["rules"][rid][metric])
            if x is not None and y is not None:
                assert d == pytest.approx(y - x)
    for fig in ("#fig-satisfaction", "#fig-trajectories-A", "#fig-trajectories-B"):
        assert chromium.js(f"document.querySelectorAll('{fig} svg').length") == 1
    shown = _texts(chromium, "#fig-satisfaction")  # each run's rate, written beside its point
    required = {r["rule"]: r for r in statement(a)["requirements"]}
    for m in (ma, mb):
        for rid, rule in m["rules"].items():
            assert (f"{rid} (required)" if rid in required else rid) in shown
            assert f"{100 * rule['satisfaction']:.1f} %" in shown
    # the requirement's threshold is marked on the interval plot (both runs require the same)
    assert [f"θ {r['threshold']:g}" for r in required.values()] == [
        t for t in shown if t.startswith("θ")
    ]
    for rid in ma["rules"]:
        roles = _texts_of(chromium, f"#compare-table tr[data-rule={rid!r}][data-metric='role'] td")
        want = "required (θ" if rid in required else "informative"
        assert [t.startswith(want) for t in roles[2:4]] == [True, True], (rid, roles)
    # the same plan (seeds, scenario): paired, and an exact McNemar test per rule from the traces
    section = "document.querySelector('#pairing').dataset"
    assert chromium.js(section + ".paired") == chromium.js(section + ".sameSeeds") == "true"
    for rid in ma["rules"]:
        sat_a, sat_b = _satisfied_by_index(a, rid), _satisfied_by_index(b, rid)
        a_only = sum(sat_a[i] and not sat_b[i] for i in sat_a)
        b_only = sum(sat_b[i] and not sat_a[i] for i in sat_a)
        row = f"#paired-tests tr[data-rule={rid!r}]"
        assert [_num(_data(chromium, f"{row} [data-field={f!r}]")[0]) for f in FIELDS] == [
            len(sat_a),
            a_only,
            b_only,
            pytest.approx(_two_sided_binomial(a_only, b_only)),
        ]


FIELDS = ("pairs", "a_only", "b_only", "p")


def _texts_of(browser: Browser, selector: str) -> list[str]:
    return browser.js(
        f"Array.from(document.querySelectorAll({selector!r})).map(e => e.textContent.trim())"
    )


def _satisfied_by_index(run: Path, rule_id: str) -> dict[int, bool]:
    """Plan index -> whether the archived trace satisfies the rule (evaluated here)."""
    from harness.rules import load_rules
    from harness.traces import read_parquet

    rule = load_rules(run / "rules.yaml")[rule_id]
    out = {}
    for entry in statement(run)["traces"]["entries"]:
        trace = read_parquet(run / "traces" / f"{entry['trace_id']}.parquet")
        out[entry["index"]] = bool(rule.formula.satisfied(trace.signals))
    return out


def _two_sided_binomial(b: int, c: int) -> float:
    """The exact McNemar p-value, by summing the binomial(b + c, 1/2) pmf over every split at
    most as likely as the one seen."""
    n = b + c
    pmf = [math.comb(n, i) / 2**n for i in range(n + 1)]
    return min(1.0, sum(p for p in pmf if p <= pmf[b] * (1 + 1e-9)))


def test_a_run_without_positions_says_why_its_trajectory_panels_are_empty(
    chromium: Browser, single_run: Path, tmp_path: Path
) -> None:
    from dataclasses import replace

    from harness.report._load import load_run
    from harness.report._page import Signature, render_report

    view = load_run(single_run)  # the same run as an env that records no x and y would give
    blind = replace(
        view, rollouts=tuple(replace(r, path=None, violating={}) for r in view.rollouts)
    )
    page = tmp_path / "blind.html"
    page.write_text(render_report(blind, Signature("not checked", "test")), encoding="utf-8")
    chromium.open(page)
    assert chromium.errors() == []
    said = _texts_of(chromium, "#no-paths")
    assert len(said) == 1
    assert "record no x and y signals" in said[0]
    assert chromium.js("document.querySelectorAll('#fig-trajectories').length") == 0
    assert "violating segments drawn" not in chromium.js("document.body.textContent")
