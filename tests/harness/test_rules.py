"""Tests for harness/rules.py: rule files, their validation and error locations."""

from __future__ import annotations

import hashlib
import textwrap
from pathlib import Path

import pytest

from harness.errors import RuleFileError, SpecError
from harness.rules import Band, BandLimits, Bands, RecommendationThresholds, Rule, load_rules

ROOT = Path(__file__).resolve().parents[2]
TURTLEBOT_SIGNALS = {
    "t", "x", "y", "yaw", "yaw_rate", "lin_vel", "ang_vel", "goal_dist", "goal_heading",
    "obstacle_dist", "collided", "goal_reached", "action",
}  # fmt: skip

GOOD = """\
schema: 1
scenario: demo
defaults:
  bands:
    trv: {red_below: -1, yellow_above: 0}
    lrv: {red_below: -10, yellow_above: -5}
    avrv: {red_below: -10, yellow_above: -5}
rules:
  - id: speed
    name: Speed limit
    formula: G(speed < 90)
    signals: {speed: kph}
  - id: track
    name: Stay on track
    formula: G((off > 0.5) -> F[0:60] (off < 0.5))
    signals: {off: "1"}
"""


def _write(tmp_path: Path, text: str, name: str = "rules.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def _error(tmp_path: Path, text: str) -> RuleFileError:
    with pytest.raises(RuleFileError) as exc:
        load_rules(_write(tmp_path, text))
    return exc.value


def test_the_shipped_turtlebot_rules_are_the_papers_and_no_collision() -> None:
    paper, shipped = load_rules(ROOT / "specs/turtlebot3_paper.yaml"), load_rules(SHIPPED)
    assert shipped.ids == (*paper.ids, "no_collision")
    for rule in paper:  # the campaigns' rule file states the paper's rules as the paper does
        same = shipped[rule.id]
        assert same.model_dump(exclude={"formula"}) == rule.model_dump(exclude={"formula"})
        assert same.formula_text == rule.formula_text
    collision = shipped["no_collision"]
    assert (collision.formula_text, collision.signals) == ("G(collided < 0.5)", {"collided": "1"})
    assert "collided" in TURTLEBOT_SIGNALS
    assert shipped.deprecations == paper.deprecations == ()


SHIPPED = ROOT / "specs/turtlebot3.yaml"


def test_turtlebot_spec_matches_the_paper() -> None:
    path = ROOT / "specs/turtlebot3_paper.yaml"
    rs = load_rules(path)
    assert rs.schema_version == 1
    assert rs.scenario == "turtlebot3-nav"
    assert rs.digest == hashlib.sha256(path.read_bytes()).hexdigest()
    assert [r.name for r in rs] == [
        "No Sharp Turns",
        "Timed Completion",
        "Don't Linger Near an Obstacle",
    ]
    assert rs["timed_completion"].formula_text == "F[0:800] (goal_dist <= 0.2)"
    assert rs["timed_completion"].signals == {"goal_dist": "m"}
    # paper footnote: TRV red < -0.2, orange [-0.2, -0.01], yellow > -0.01; LRV/AVRV -0.5/-0.1
    lim = BandLimits(red_below=-0.5, yellow_above=-0.1)
    for rule in rs:
        assert rule.bands == Bands(
            trv=BandLimits(red_below=-0.2, yellow_above=-0.01), lrv=lim, avrv=lim
        )
        assert rule.weight == 1.0
        assert set(rule.signals) <= TURTLEBOT_SIGNALS
        assert rule.formula.signals <= set(rule.signals)
    assert rs["no_sharp_turns"].bands.trv.classify(-0.01) is Band.ORANGE
    assert rs["no_sharp_turns"].bands.trv.classify(-0.005) is Band.YELLOW


def test_racing_spec_matches_the_paper() -> None:
    rs = load_rules(ROOT / "specs/racing.yaml")
    assert rs.ids == ("global_speed_limit", "stay_on_track", "wait_to_accelerate")
    assert rs["global_speed_limit"].formula.robustness({"speed": [80.0, 95.0]}) == -5.0
    lim = BandLimits(red_below=-10.0, yellow_above=-5.0)
    assert all(
        r.bands == Bands(trv=BandLimits(red_below=-1.0, yellow_above=0.0), lrv=lim, avrv=lim)
        for r in rs
    )


def test_defaults_overrides_and_thresholds(tmp_path: Path) -> None:
    rs = load_rules(
        _write(
            tmp_path,
            GOOD.replace(
                "    signals: {speed: kph}\n",
                "    signals: {speed: kph}\n"
                "    weight: 3\n"
                "    bands: {lrv: {red_below: -20, yellow_above: -1}}\n"
                "    thresholds: {min_satisfaction: 0.9}\n",
            ),
        )
    )
    speed, track = rs["speed"], rs["track"]
    assert (speed.weight, track.weight) == (3.0, 1.0)
    assert speed.bands.lrv == BandLimits(red_below=-20, yellow_above=-1)
    assert speed.bands.avrv == track.bands.avrv == BandLimits(red_below=-10, yellow_above=-5)
    assert speed.thresholds == RecommendationThresholds(min_satisfaction=0.9)
    assert track.thresholds == RecommendationThresholds()
    assert speed.time_unit == "samples"
    # YAML 1.2 booleans: a signal named `off` stays a string key (YAML 1.1 would make it False)
    assert dict(track.signals) == {"off": "1"}


def test_misspelt_key_names_line_path_and_suggestion(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("    formula: G((off", "    formual: G((off"))
    text = str(err)
    assert err.line == 15
    assert "rules.yaml:15:5: rules[1].formual: unknown key 'formual'" in text
    assert "did you mean 'formula'?" in text


def test_misspelt_band_key_is_suggested(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("trv: {red_below: -1,", "trv: {red_bellow: -1,"))
    assert err.line == 5
    assert "defaults.bands.trv.red_bellow" in str(err)
    assert "did you mean 'red_below'?" in str(err)


def test_missing_key_points_at_the_rule(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("    name: Speed limit\n", ""))
    assert "rules[0].name: required key is missing" in str(err)
    assert err.line == 9


def test_bad_value_names_the_key(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("    signals: {off", "    weight: -2\n    signals: {off"))
    assert err.line == 16
    assert "rules[1].weight" in str(err)
    assert "-2" in str(err)


def test_formula_syntax_error_points_inside_the_file(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("formula: G(speed < 90)", "formula: G(speed < 90"))
    assert "rules[0].formula" in str(err)
    assert (err.line, err.source) == (11, str(tmp_path / "rules.yaml"))
    # the caret excerpt shows the file's line
    assert "    formula: G(speed < 90" in err.excerpt


def test_formula_error_in_a_block_scalar(tmp_path: Path) -> None:
    text = GOOD.replace(
        "    formula: G((off > 0.5) -> F[0:60] (off < 0.5))\n",
        "    formula: >\n      G((off > 0.5) ->\n        F[0:60 (off < 0.5))\n",
    )
    err = _error(tmp_path, text)
    lines = (tmp_path / "rules.yaml").read_text().splitlines()
    assert "rules[1].formula" in str(err)
    assert err.line == 17
    assert err.column is not None
    assert lines[err.line - 1][err.column - 1] == "("  # the token after the unclosed '[0:60'


def test_undeclared_signal_is_rejected(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("signals: {speed: kph}", "signals: {velocity: kph}"))
    assert "rules[0].formula: formula uses signal(s) speed not declared" in str(err)
    assert "declared: velocity" in str(err)
    assert err.line == 11


@pytest.mark.parametrize(
    ("schema", "found"),
    [
        ("schema: 2", "2"),
        ("schema: one", "'one'"),
        ("schema: true", "True"),
        ("schema: 1.0", "1.0"),
    ],
)
def test_unknown_schema_is_rejected(tmp_path: Path, schema: str, found: str) -> None:
    err = _error(tmp_path, GOOD.replace("schema: 1", schema))
    assert f"unsupported rule-file schema version {found}" in str(err)
    assert "schema: 1" in str(err)
    assert err.line == 1


def test_duplicates_and_missing_bands(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("  - id: track", "  - id: speed"))
    assert "rules[1].id: duplicate rule id 'speed'" in str(err)
    err = _error(tmp_path, GOOD.replace("scenario: demo\n", "scenario: demo\nscenario: again\n"))
    assert "duplicate key 'scenario' (first on line 2)" in str(err)
    assert err.line == 3
    err = _error(tmp_path, GOOD.replace("    avrv: {red_below: -10, yellow_above: -5}\n", ""))
    assert "rules[0].bands: no 'avrv' band limits" in str(err)


def test_unreadable_and_non_yaml_files(tmp_path: Path) -> None:
    with pytest.raises(RuleFileError, match="cannot read rule file"):
        load_rules(tmp_path / "missing.yaml")
    err = _error(tmp_path, "schema: 1\nrules: [\n")
    assert "not valid YAML" in str(err)
    assert err.line is not None
    err = _error(tmp_path, "- just\n- a list\n")
    assert "must be a mapping" in str(err)


def test_ruleset_lookup_and_weights(tmp_path: Path) -> None:
    rs = load_rules(_write(tmp_path, GOOD))
    with pytest.raises(KeyError, match=r"'sped' \(did you mean 'speed'\?\).*speed, track"):
        rs["sped"]
    heavier = rs.with_weights({"track": 5})
    assert (heavier["track"].weight, heavier["speed"].weight, rs["track"].weight) == (5, 1, 1)
    assert dict(heavier.weight_overrides) == {"track": 5.0}
    assert heavier.digest == rs.digest
    with pytest.raises(SpecError, match="unknown rule id 'trak'"):
        rs.with_weights({"trak": 2})


def test_the_documented_error_is_the_one_printed(tmp_path: Path) -> None:
    """docs/rule-files.md shows a misspelt key's error: it is the loader's message verbatim."""
    root = Path(__file__).resolve().parents[2]
    doc = (root / "docs" / "rule-files.md").read_text()
    shown = next(line for line in doc.splitlines() if "unknown key 'formla'" in line)
    lines = (root / "specs" / "turtlebot3.yaml").read_text().splitlines()
    lines[40] = lines[40].replace("formula:", "formla:")
    path = tmp_path / "specs" / "turtlebot3.yaml"
    path.parent.mkdir()
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RuleFileError) as err:
        load_rules(path)
    first = str(err.value).splitlines()[0]
    assert first.removeprefix(str(path)) == shown.removeprefix("specs/turtlebot3.yaml")


def test_misspelt_band_metric_is_suggested(tmp_path: Path) -> None:
    err = _error(tmp_path, GOOD.replace("    trv: {red_below: -1,", "    trvv: {red_below: -1,"))
    assert "rules.yaml:5:" in str(err)
    assert "defaults.bands.trvv: expected 'trv', 'lrv' or 'avrv', found 'trvv'" in str(err)
    assert "did you mean 'trv'?" in str(err)
    rule_bands = "    signals: {speed: kph}\n    bands: {lvr: {red_below: -1, yellow_above: 0}}\n"
    err = _error(tmp_path, GOOD.replace("    signals: {speed: kph}\n", rule_bands))
    assert "rules[0].bands.lvr: unknown key 'lvr'; expected one of avrv, lrv, trv" in str(err)
    assert "did you mean 'lrv'?" in str(err)


def test_with_weights_leaves_the_original_alone(tmp_path: Path) -> None:
    rs = load_rules(_write(tmp_path, GOOD))
    heavier = rs.with_weights({"track": 5}).with_weights({"speed": 2})
    assert dict(heavier.weight_overrides) == {"track": 5.0, "speed": 2.0}
    assert (dict(rs.weight_overrides), rs["track"].weight) == ({}, 1.0)
    assert (heavier.source, heavier.digest) == (rs.source, rs.digest)


def test_a_rule_built_in_python_parses_its_formula() -> None:
    lim = BandLimits(red_below=-1, yellow_above=0)
    rule = Rule(
        id="speed",
        name="Speed",
        formula=" G(speed < 90) ",
        signals={"speed": "kph"},
        bands=Bands(trv=lim, lrv=lim, avrv=lim),
    )
    assert rule.formula.robustness({"speed": [80.0, 95.0]}) == -5.0
    assert (rule.formula_text, rule.weight, rule.thresholds) == (
        "G(speed < 90)",
        1.0,
        RecommendationThresholds(),
    )
    with pytest.raises(ValueError, match="yellow_above"):
        BandLimits(red_below=0, yellow_above=-1)


def test_the_former_recommendation_threshold_spelling_is_read_and_named(tmp_path: Path) -> None:
    text = SHIPPED.read_text().replace("recommend_improvement_below:", "min_satisfaction:")
    text = text.replace(
        '    signals: {collided: "1"}\n',
        '    signals: {collided: "1"}\n    thresholds: {min_satisfaction: 0.9}\n',
    )
    path = tmp_path / "old.yaml"
    path.write_text(text)
    old, new = load_rules(path), load_rules(SHIPPED)
    assert [r.thresholds for r in old.rules[:-1]] == [r.thresholds for r in new.rules[:-1]]
    assert old["no_collision"].thresholds.recommend_improvement_below == 0.9
    assert old.deprecations == (
        f"{path}:21: defaults.thresholds.min_satisfaction is deprecated: the recommendation "
        "threshold is now spelt defaults.thresholds.recommend_improvement_below",
        f"{path}:{text.splitlines().index('    thresholds: {min_satisfaction: 0.9}') + 1}: "
        "rules[3].thresholds.min_satisfaction is deprecated: the recommendation threshold is "
        "now spelt rules[3].thresholds.recommend_improvement_below",
    )
    assert old.with_weights({"no_collision": 2.0}).deprecations == old.deprecations
