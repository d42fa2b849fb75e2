"""harness.campaign._load: typed values, overrides, digests and errors that point at the line."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import pytest
from campaign_cases import GOOD, writer

from harness._files import canonical_json
from harness.campaign import (
    Campaign,
    Grid,
    PolicyKind,
    Strategy,
    Uniform,
    load_campaign,
)
from harness.errors import CampaignError


@pytest.fixture
def campaign_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "campaigns"
    folder.mkdir()
    return folder


@pytest.fixture
def write(campaign_dir: Path) -> Callable[..., Path]:
    return writer(campaign_dir)


def test_good_file_becomes_typed_values(write: Callable[..., Path]) -> None:
    path = write(GOOD)
    c = load_campaign(path)
    assert isinstance(c, Campaign)
    assert c.name == "turtlebot3-nav-pre"
    assert c.policy.kind is PolicyKind.SB3
    assert c.policy.algo == "PPO"
    assert c.policy.deterministic is False
    assert c.policy.path == (path.parent.parent / "models" / "turtlebot3_pre.zip").resolve()
    assert c.policy.path_text == "../models/turtlebot3_pre.zip"
    assert c.policy.options == {"algo": "PPO", "deterministic": False}
    assert c.scenario.backend == "pybullet/turtlebot3-nav"
    assert c.scenario.params == {"layout": "stage2", "max_steps": 800}
    assert c.sampling.rollouts == 100
    assert c.sampling.seed == 2026
    assert c.sampling.strategy is Strategy.RANDOM
    assert c.sampling.vary["goal"] == Uniform(uniform=((-2.1, -2.1), (2.0, 2.0)))
    assert c.sampling.vary["speed"] == Uniform(uniform=(0.1, 0.2))
    assert c.specs.file == (path.parent.parent / "specs" / "turtlebot3.yaml").resolve()
    assert c.specs.weights == {"timed_completion": 3.0}
    assert [(r.rule, r.min_satisfaction, r.confidence) for r in c.requirements] == [
        ("timed_completion", 0.5, 0.95),
        ("no_collision", 0.9, 0.95),
    ]
    assert c.execution.workers == "auto"
    assert c.execution.resolved_workers() >= 1
    assert c.execution.rollout_timeout_s == 300.0
    assert c.execution.retries == 2
    assert c.source == path.resolve()
    assert c.locations["sampling.rollouts"] == 8
    assert c.locations["requirements[1].rule"] == 20


def test_digests_follow_content_not_formatting(write: Callable[..., Path]) -> None:
    a = load_campaign(write(GOOD, "a.yaml"))
    reformatted = GOOD.replace("rollouts: 100", "rollouts:   100   # planned").replace(
        "retries: 2", "retries: 2, batch: null"
    )
    b = load_campaign(write(reformatted, "b.yaml"))
    assert a.digest == b.digest
    assert a.source_bytes_digest == hashlib.sha256(GOOD.encode()).hexdigest()
    assert a.source_bytes_digest != b.source_bytes_digest
    assert a.digest == hashlib.sha256(canonical_json(a.model_dump(mode="json"))).hexdigest()
    json.dumps(a.model_dump(mode="json"))  # plain JSON


def test_json_form_round_trips_through_the_loader(write: Callable[..., Path]) -> None:
    a = load_campaign(write(GOOD, "a.yaml"))
    b = load_campaign(write(json.dumps(a.model_dump(mode="json")), "b.yaml"))  # JSON is YAML
    assert b.model_dump(mode="json") == a.model_dump(mode="json")
    assert b.digest == a.digest


def test_overrides_change_the_effective_campaign(write: Callable[..., Path]) -> None:
    path = write(GOOD)
    base = load_campaign(path)
    c = load_campaign(
        path,
        [
            "sampling.rollouts=20",
            "requirements[0].threshold=0.9",
            "execution.batch=4",
            "scenario.params.layout=stage3",
            "sampling.vary.speed={uniform: [0.0, 1.0]}",
        ],
    )
    assert c.sampling.rollouts == 20
    assert c.requirements[0].min_satisfaction == 0.9
    assert c.execution.batch == 4
    assert c.scenario.params["layout"] == "stage3"
    assert c.sampling.vary["speed"] == Uniform(uniform=(0.0, 1.0))
    assert c.overrides[0] == "sampling.rollouts=20"
    assert c.digest != base.digest
    assert c.source_bytes_digest == base.source_bytes_digest


def test_on_off_yes_no_stay_strings(write: Callable[..., Path]) -> None:
    # the same boolean rule as rule files: only true/false are booleans
    path = write(GOOD.replace("layout: stage2", "layout: off, lights: yes"))
    c = load_campaign(path)
    assert c.scenario.params == {"layout": "off", "lights": "yes", "max_steps": 800}
    assert c.policy.deterministic is False
    assert load_campaign(path, ["scenario.params.layout=on"]).scenario.params["layout"] == "on"


def test_other_policy_kinds(write: Callable[..., Path]) -> None:
    ts = load_campaign(write(GOOD), ["policy={kind: torchscript, path: p.pt}"])
    assert ts.policy.kind is PolicyKind.TORCHSCRIPT
    assert ts.policy.path is not None
    assert ts.policy.path.name == "p.pt"
    assert ts.policy.options == {}
    fn = load_campaign(write(GOOD), ["policy={kind: callable, target: 'pkg.mod:act'}"])
    assert fn.policy.kind is PolicyKind.CALLABLE
    assert fn.policy.path is None
    assert fn.policy.options == {"target": "pkg.mod:act"}
    assert fn.model_dump(mode="json")["policy"] == {"kind": "callable", "target": "pkg.mod:act"}


def test_grid_strategy_with_a_multiple_of_the_cells(write: Callable[..., Path]) -> None:
    c = load_campaign(
        write(GOOD),
        [
            "sampling.strategy=grid",
            "sampling.rollouts=12",
            "sampling.vary={obstacles: {grid: [a, b, c]}, goal: {grid: [[0, 0], [1, 1]]}}",
        ],
    )
    assert c.sampling.vary["goal"] == Grid(grid=((0, 0), (1, 1)))
    assert c.sampling.grid_cells == 6


class _Rule:
    def __init__(self, rule_id: str) -> None:
        self.id = rule_id


class _Rules:
    """Stands in for harness.rules.RuleSet's ``.rules`` (only ids are read)."""

    def __init__(self, *ids: str) -> None:
        self.rules = tuple(_Rule(i) for i in ids)


def test_check_against_ruleset(write: Callable[..., Path]) -> None:
    c = load_campaign(write(GOOD))
    c.check_against(_Rules("timed_completion", "no_collision"))  # type: ignore[arg-type]
    with pytest.raises(CampaignError) as err:
        c.check_against(_Rules("timed_completion", "no_collisions"))  # type: ignore[arg-type]
    msg = str(err.value)
    assert f"{c.source}:20: requirements[1].rule" in msg
    assert "found 'no_collision'" in msg
    assert "did you mean 'no_collisions'?" in msg
    with pytest.raises(CampaignError, match=r"specs\.weights\.timed_completion"):
        c.check_against(_Rules("no_collision"))  # type: ignore[arg-type]


BAD = [
    # (replace this, with that, expected fragments of the message)
    ("sampling:\n", "samplng:\n", ["c.yaml:7:", "samplng", "did you mean 'sampling'?"]),
    ("rollouts: 100", "rollouts: many", ["c.yaml:8:3:", "sampling.rollouts", "integer", "'many'"]),
    ("rollouts: 100", "rollouts: 0", ["c.yaml:8:", "sampling.rollouts", "greater than or equal"]),
    ("rollouts: 100", "rollouts: true", ["sampling.rollouts", "integer", "found True"]),
    ("  seed: 2026\n", "", ["c.yaml:7:", "sampling.seed", "required key is missing"]),
    ("seed: 2026", "sede: 2026", ["c.yaml:9:", "sampling.sede", "did you mean 'seed'?"]),
    ("schema: 1", "schema: 2", ["c.yaml:1:", "unsupported campaign schema 2", "reads schema 1"]),
    ("schema: 1", "schema: true", ["c.yaml:1:", "unsupported campaign schema True"]),
    ("schema: 1", "schema: 1.0", ["c.yaml:1:", "unsupported campaign schema 1.0"]),
    ("schema: 1", "shema: 1", ["schema", "no schema key", "'shema'"]),
    ("kind: sb3", "kind: sb2", ["c.yaml:3:", "policy.kind", "'sb2'", "did you mean 'sb3'?"]),
    ("algo: PPO, ", "", ["c.yaml:3:", "policy.algo", "required key is missing"]),
    ("algo: PPO", "algorithm: PPO", ["policy.algorithm", "did you mean 'algo'?"]),
    ("strategy: random", "strategy: sobel", ["c.yaml:10:", "'sobel'", "did you mean 'sobol'?"]),
    ("threshold: 0.5", "threshold: 1.5", ["c.yaml:19:", "requirements[0]"]),
    ("threshold: 0.9", "threshold_: 0.9", ["c.yaml:21:", "requirements[1]"]),
    ("confidence: 0.95", "confidence: 1.0", ["requirements[0].confidence", "less than 1"]),
    ("workers: auto", "workers: many", ["c.yaml:22:", "execution.workers", "'auto'"]),
    ("retries: 2", "retries: -1", ["execution.retries", "greater than or equal to 0"]),
    ("[[-2.1, -2.1], [2.0, 2.0]]", "[[-2.1, -2.1], [2.0]]", ["c.yaml:12:", "one shape"]),
    ("[0.1, 0.2]", "[0.3, 0.2]", ["c.yaml:13:", "sampling.vary.speed", "low <= high"]),
    ("{uniform: [0.1, 0.2]}", "{uniform: [0.1, 0.2], choice: [1]}", ["exactly one of"]),
    (
        "{uniform: [0.1, 0.2]}",
        "{gaussian: [0, 1]}",
        ["c.yaml:13:", "sampling.vary.speed: expected exactly one of the keys", "'gaussian'"],
    ),
    ("{uniform: [0.1, 0.2]}", "{uniform: [0.1, 0.2], seed: 1}", ["sampling.vary.speed.seed"]),
    ("{uniform: [0.1, 0.2]}", "{grid: [1, 2]}", ["c.yaml:7:", "need strategy 'grid'"]),
    ("max_steps: 800", "max_steps: {a: 1}", ["c.yaml:6:", "scenario.params.max_steps"]),
    (
        "pybullet/turtlebot3-nav",
        "turtlebot",
        ["c.yaml:5:", "scenario.backend", "expected a string matching pattern"],
    ),
    (
        "pybullet/turtlebot3-nav",
        "./envs/cart.py:make_cart",
        ["c.yaml:5:", "scenario.backend", "names a file; the harness never imports", "pip install"],
    ),
    ("name: turtlebot3-nav-pre", "name: a b", ["c.yaml:2:", "name"]),
    ("  - rule: no_collision\n", "  - rule: no_collision\n    rule: x\n", ["duplicate key"]),
    ("rollouts: 100", "rollouts: [1", ["c.yaml:", "invalid YAML"]),
    ("timed_completion: 3", "timed_completion: -3", ["specs.weights.timed_completion"]),
    ("speed: {uniform", "max_steps: {uniform", ["c.yaml:13:", "fixed there (line 6)"]),
    (
        "confidence: 0.95}",
        "confidence: 0.5}",
        [
            "c.yaml:19:",
            "requirements[0].confidence: expected at least 0.8, found 0.5",
            "weak_claims",
        ],
    ),
    (
        "threshold: 0.5,",
        "threshold: 0,",
        ["c.yaml:19:", "requirements[0].threshold: expected a threshold above 0"],
    ),
    (
        "  - rule: no_collision\n",
        "  - rule: timed_completion\n",
        ["c.yaml:20:5:", "requirements[1].rule", "already required by requirements[0] (line 19)"],
    ),
]


@pytest.mark.parametrize(("old", "new", "fragments"), BAD)
def test_bad_files_name_file_line_and_key(
    write: Callable[..., Path], old: str, new: str, fragments: list[str]
) -> None:
    assert old in GOOD
    path = write(GOOD.replace(old, new, 1))
    with pytest.raises(CampaignError) as err:
        load_campaign(path)
    msg = str(err.value)
    assert str(path) in msg
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"


def test_grid_rollouts_must_be_a_multiple_of_the_cells(write: Callable[..., Path]) -> None:
    with pytest.raises(CampaignError) as err:
        load_campaign(
            write(GOOD),
            ["sampling.strategy=grid", "sampling.rollouts=5", "sampling.vary={a: {grid: [1, 2]}}"],
        )
    assert "multiple of the 2 grid cells" in str(err.value)
    assert "found rollouts=5" in str(err.value)


@pytest.mark.parametrize(
    ("override", "fragments"),
    [
        ("samplng.rollouts=20", ["samplng", "did you mean 'sampling'?", "--set samplng.rollouts"]),
        ("sampling.rolouts=20", ["sampling.rolouts", "did you mean 'rollouts'?"]),
        ("sampling.rollouts=abc", ["c.yaml:8:", "found 'abc'", "--set sampling.rollouts=abc"]),
        ("requirements[5].rule=x", ["index [5] out of range", "2 entries"]),
        ("name.x=1", ["expected a mapping at name"]),
        ("sampling[0]=1", ["expected a list at sampling"]),
        ("sampling.rollouts", ["expected key.path=value"]),
        ("sampling..rollouts=1", ["expected key.path=value"]),
        ("sampling.rollouts=[1", ["not valid YAML"]),
        ("schema=3", ["unsupported campaign schema 3"]),
        ("requirements=[slow]", ["requirements[0]: expected a mapping, found 'slow'"]),
        ("requirements=[]", ["requirements: expected a list with at least 1 item, found []"]),
        ("execution.robots=ab", ["execution.robots: expected a valid list, found 'ab'"]),
        ("policy=sb3", ["policy: expected a mapping, found 'sb3'"]),
        ("policy={algo: PPO}", ["policy.kind: required key is missing"]),
    ],
)
def test_bad_overrides(write: Callable[..., Path], override: str, fragments: list[str]) -> None:
    with pytest.raises(CampaignError) as err:
        load_campaign(write(GOOD), [override])
    for fragment in fragments:
        assert fragment in str(err.value), f"{fragment!r} not in {err.value}"


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "empty file"),
        ("- 1\n- 2\n", "found list"),
        ("schema: true\n", "unsupported campaign schema True"),
        ("schema: 1\n1: x\n", "plain string key"),
        ("schema: 1\n<<: {name: x}\n", "c.yaml:2: <top level>: expected a plain string key"),
        ("\x07schema: 1\n", "invalid YAML: unacceptable character"),
        ("schema: 1\na: &x [*x]\n", "c.yaml:2:4: invalid YAML: .*cycle"),
    ],
)
def test_bad_documents(write: Callable[..., Path], text: str, fragment: str) -> None:
    with pytest.raises(CampaignError, match=fragment):
        load_campaign(write(text))


def test_every_problem_is_reported(write: Callable[..., Path]) -> None:
    text = GOOD.replace("rollouts: 100", "rollouts: x").replace("retries: 2", "retries: y")
    with pytest.raises(CampaignError) as err:
        load_campaign(write(text))
    lines = str(err.value).splitlines()
    assert any("sampling.rollouts" in ln for ln in lines)
    assert any("execution.retries" in ln for ln in lines)


def test_unreadable_and_non_utf8_files(campaign_dir: Path) -> None:
    with pytest.raises(CampaignError, match="cannot read campaign file"):
        load_campaign(campaign_dir / "missing.yaml")
    bad = campaign_dir / "latin1.yaml"
    bad.write_bytes(b"schema: 1\nname: caf\xe9\n")
    with pytest.raises(CampaignError, match="expected UTF-8"):
        load_campaign(bad)


def test_a_broken_rule_file_names_the_campaign_key_that_points_at_it(
    write: Callable[..., Path], campaign_dir: Path
) -> None:
    rules = campaign_dir / "rules.yaml"
    rules.write_text("schema: 1\nscenario: x\nrules:\n  - id: a\n    formula: G(x >\n")
    path = write(GOOD.replace("file: ../specs/turtlebot3.yaml", "file: rules.yaml"))
    with pytest.raises(CampaignError) as err:
        load_campaign(path).load_rules()
    msg = str(err.value)
    assert msg.startswith(f"{path}:16: specs.file: the rule file it names is unusable: ")
    assert str(rules) in msg  # then the rule file's own error, with its own position


def test_policy_keys_follow_the_kind(write: Callable[..., Path]) -> None:
    cases = [
        (
            "policy={kind: sb3, algo: PPO, path: p.zip, target: 'a:b'}",
            "policy.target: unknown key 'target' for kind sb3; expected one of algo, determ",
        ),
        ("policy={kind: torchscript, path: p.pt, deterministic: true}", "for kind torchscript"),
        ("policy={kind: sb3, algo: PPO, path: null}", "policy.path: required key is missing"),
        ("policy={kind: callable}", "c.yaml: policy.target: required key is missing (after --set"),
        (
            "policy.kind=sb2",
            "policy.kind: expected one of sb3, onnx, remote, torchscript, callable, found 'sb2'",
        ),
    ]
    for override, fragment in cases:
        with pytest.raises(CampaignError) as err:
            load_campaign(write(GOOD), [override])
        assert fragment in str(err.value), override


def test_robots_run_one_rollout_at_a_time(write: Callable[..., Path]) -> None:
    c = load_campaign(write(GOOD), ["execution.robots=[a, b]"])
    assert (c.execution.robots, c.execution.batch, c.execution.resolved_workers()) == (
        ("a", "b"),
        1,
        2,
    )
    assert c.model_dump(mode="json")["execution"]["robots"] == ["a", "b"]
    none = load_campaign(write(GOOD), ["execution.robots=null"])
    assert none.execution.robots == ()
    assert "robots" not in none.model_dump(mode="json")["execution"]  # absent: digests kept
    for override, fragment in [
        ("execution.robots=[a, a]", "each robot once"),
        ("execution.robots=[]", "at least 1 item"),
        ("execution={robots: [a], batch: 2}", "needs batch: 1"),
    ]:
        with pytest.raises(CampaignError, match=fragment):
            load_campaign(write(GOOD), [override])


#: Campaign.digest of every shipped campaign: the digest is in every signed verdict, so a change
#: to the models that moves one breaks the link between old verdicts and their campaigns.
SHIPPED_DIGESTS = {
    "airstriker_cert.yaml": "3e03d96f8d8771cf82e4355b625751061b7dd912192210d5864110c686716cdf",
    "kart_cert.yaml": "a95121ba834c523fab48e5ce0fa7b6a21d0dc20acd6c3ca121f104a4ba89e63d",
    "kart_cert_post.yaml": "ca9eaae20de93d84cb8d8611090d6c12352e6b1b2d9dbfda066e1b44442458dd",
    "mariokart_cert.yaml": "deff434ff43ace5feed8f162553561abdb6f674770cbabe4f0ca73dab362c8ec",
    "turtlebot_cert.yaml": "0213c44cf3635e4bfb3c7e9f24232268aa962a231a0fc1f584ae479fd523ab9f",
    "turtlebot_cert_post.yaml": "5ab5bebd651768f0b5dcc069136035b732e80d1e552983bf2c258ad31a2f3dd4",
    "turtlebot_cert_post_onnx.yaml": (
        "7d5cfa7bf4c5448f6a08dc31217eadc13b260067633b942e6109afa20d718e67"
    ),
    "turtlebot_real.yaml": "8753df9371c5b0c393607b76c3bf757817da4ee0cb159bf8d55c070e91baa5d8",
    "turtlebot_real_zenoh.yaml": "a0631dfc41506d1f2519d56f8f2526e3805324e0c88beba2f02022aca428fcfd",
}


def test_shipped_campaign_digests_are_pinned() -> None:
    folder = Path(__file__).parents[3] / "campaigns"
    found = {p.name: load_campaign(p).digest for p in sorted(folder.glob("*.yaml"))}
    assert found == SHIPPED_DIGESTS


@pytest.mark.parametrize(
    ("overrides", "digest"),
    [
        ((), "90a787186d45cf50db9f058b8f1a4827696659bb4d17503ddbe374036f3393e2"),
        (
            ("execution={robots: [a, b], on_incomplete: stop}",),
            "843532add8b6798d04b317acb47a1f829ad84731d52685887e77f4475b1a6a79",
        ),
        (
            ("policy={kind: torchscript, path: p.pt}",),
            "7baadd38797558a85b2181c2c565c2258a47ee6d88144a8cd10022f8a20f7f44",
        ),
        (
            ("policy={kind: callable, target: 'pkg.mod:act'}",),
            "0cd26c54e0bea39a42c5de4b574347047a8299cb9dd9b539fdc0e4a4330dfae4",
        ),
        (
            (
                "sampling.strategy=grid",
                "sampling.rollouts=12",
                "sampling.vary={obstacles: {grid: [a, b, c]}, goal: {grid: [[0, 0], [1, 1]]}}",
            ),
            "6a680b38684611346748b12eb65c54040700b1903637d34bd4088f8b57e51eea",
        ),
        (
            (
                "sampling.strategy=random",  # (sequential with sobol is refused)
                "sampling.design=sequential",
                "execution.workers=3",
                "execution.batch=4",
                "allow_weak_claims=true",
                "requirements[0].confidence=0.5",
            ),
            "3a40a810ad9488b41e9def65426b2d5b86346cec9c59aeb774248f81336334c2",
        ),
        (
            (
                "scenario.params={a: [1, 2.5, x, true], b: 1.0, c: -3}",
                "sampling.vary.speed={choice: [1, 2.0, [3, 4]]}",
            ),
            "cc2d36556633707e0bf3f73e68ad8d8e541cd08d095666c96b7773b870178034",
        ),
    ],
)
def test_digests_of_every_section_form_are_pinned(
    write: Callable[..., Path], overrides: tuple[str, ...], digest: str
) -> None:
    # Each form of each section (defaults left out of the JSON form, integers given for floats,
    # vectors, grids, designs, robots): the JSON the verdict signs stays what it was.
    assert load_campaign(write(GOOD), overrides).digest == digest


def test_integers_given_for_floats_are_floats_in_the_json_form(write: Callable[..., Path]) -> None:
    c = load_campaign(
        write(GOOD),
        ["sampling.vary.speed={uniform: [0, 1]}", "requirements[0].min_satisfaction=1"],
    )
    doc = c.model_dump(mode="json")
    assert doc["sampling"]["vary"]["speed"] == {"uniform": [0.0, 1.0]}
    assert isinstance(doc["sampling"]["vary"]["speed"]["uniform"][0], float)
    assert isinstance(doc["requirements"][0]["min_satisfaction"], float)
    assert isinstance(doc["execution"]["rollout_timeout_s"], float)  # 300 in the file
    assert doc["specs"]["weights"] == {"timed_completion": 3.0}


#: Values that YAML text would have read as something else: a comment, a mapping, a sequence,
#: a flow mapping, an alias, a boolean, a number, a folded line break, an escape.
HOSTILE_TEXTS = [
    "/c/x.zip #.zip",
    "/c/a: b.zip",
    "- item.zip",
    "{ flow.zip",
    "*alias &anchor !tag %x @y `z",
    "true",
    "1e3",
    " padded ",
    "two\nlines\r\t.zip",
    'it\'s "quoted" \\ back',
    "é \u2028 \u0085 \ufeff \U0001f600",
]


@pytest.mark.parametrize("value", HOSTILE_TEXTS)
def test_a_structured_value_is_set_as_given_and_recorded_as_a_text_that_reads_back(
    write: Callable[..., Path], value: str
) -> None:
    from harness.campaign import parse_campaign

    path = write(GOOD)
    c = load_campaign(path, ["sampling.rollouts=20"], values={("policy", "path"): value})
    assert c.policy.path_text == value
    assert c.overrides[0] == "sampling.rollouts=20"
    assert c.overrides[1].startswith('policy.path="')
    assert c.overrides[1].isascii()
    again = parse_campaign(path.read_text(), source=path, overrides=c.overrides)  # as verify does
    assert again.policy.path_text == value
    assert again.digest == c.digest


def test_structured_values_of_every_type_are_recorded_so_they_read_back(
    write: Callable[..., Path],
) -> None:
    from harness.campaign import parse_campaign

    path = write(GOOD)
    values: dict[tuple[str | int, ...], object] = {
        ("sampling", "rollouts"): 20,
        ("requirements", 0, "min_satisfaction"): 0.75,
        ("allow_weak_claims",): True,
        ("execution", "batch"): None,
        ("scenario", "params"): {"layout": "stage2", "note: #1": ["- a", 1.5, False]},
    }
    c = load_campaign(path, values=values)
    assert c.sampling.rollouts == 20
    assert c.requirements[0].min_satisfaction == 0.75
    assert c.scenario.params["note: #1"] == ("- a", 1.5, False)
    again = parse_campaign(path.read_text(), source=path, overrides=c.overrides)
    assert again.model_dump(mode="json") == c.model_dump(mode="json")


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("/c/bad\udcff.zip", "is not Unicode text"),  # os.fsdecode of a non-UTF-8 file name
        (float("nan"), "cannot be recorded as an override that reads back as itself"),
        (Path("/c/x.zip"), "expected a string, number, boolean, null, list or mapping"),
    ],
)
def test_a_value_no_override_text_can_record_is_refused(
    write: Callable[..., Path], value: object, fragment: str
) -> None:
    with pytest.raises(CampaignError, match=r"policy\.path: ") as err:
        load_campaign(write(GOOD), values={("policy", "path"): value})
    assert fragment in str(err.value)


def test_a_backend_may_name_an_installed_factory(write: Callable[..., Path]) -> None:
    c = load_campaign(write(GOOD.replace("pybullet/turtlebot3-nav", "my_pkg.envs:make_cart")))
    assert c.scenario.backend == "my_pkg.envs:make_cart"


def test_the_former_threshold_spelling_is_read_as_the_same_campaign(
    write: Callable[..., Path],
) -> None:
    new = load_campaign(write(GOOD))
    old_text = GOOD.replace("    threshold: 0.9", "    min_satisfaction: 0.9")
    old = load_campaign(write(old_text, "old.yaml"))
    assert old.requirements == new.requirements
    assert old.digest == new.digest  # the effective campaign keeps one key whatever the spelling
    assert old.model_dump(mode="json")["requirements"][1] == {
        "rule": "no_collision",
        "min_satisfaction": 0.9,
        "confidence": 0.95,
    }
    assert new.deprecations == ()
    assert old.deprecations == (
        f"{old.source}:21: requirements[1].min_satisfaction is deprecated: the certification "
        "threshold is now spelt requirements[1].threshold (θ, on the lower bound)",
    )
    # an override of either spelling replaces the threshold, however the file spells it
    for text in (GOOD, old_text):
        for key in ("threshold", "min_satisfaction"):
            c = load_campaign(write(text, "o.yaml"), overrides=(f"requirements[1].{key}=0.7",))
            assert c.requirements[1].min_satisfaction == 0.7


def test_both_threshold_spellings_in_one_requirement_are_refused(
    write: Callable[..., Path],
) -> None:
    both = GOOD.replace("    threshold: 0.9", "    threshold: 0.9\n    min_satisfaction: 0.8")
    with pytest.raises(CampaignError) as exc:
        load_campaign(write(both))
    assert "c.yaml:22:" in str(exc.value)  # the line of the former spelling
    assert "requirements[1].min_satisfaction: expected one threshold, found both" in str(exc.value)
