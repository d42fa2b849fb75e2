"""State and behaviour behind the pytest plugin (``harness.pytest_plugin`` holds only hooks).

A :class:`RoverSession` lives in the pytest config's stash for one test session: the resolved
options, the session's own folder of run directories, cached campaign runs and every claim
checked. The ``rover`` fixture hands each test a :class:`RoverFixture` bound to its item.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from harness.certification import RunResult
    from harness.metrics import MetricsReport
    from harness.traces import Trace
    from harness.verdict import RequirementResult

__all__ = [
    "OPTIONS",
    "SESSION",
    "CampaignFile",
    "Claim",
    "OverrideConflict",
    "RequirementFailed",
    "RequirementItem",
    "RoverFixture",
    "RoverSession",
    "is_campaign_file",
    "merge_overrides",
    "resolve_campaign_path",
]

#: The plugin's options: (name, help, default). Each is ``--rover-<name>`` on the command line
#: and ``rover_<name>`` in the ini file; the command line wins over the ini file.
OPTIONS: tuple[tuple[str, str, str | None], ...] = (
    (
        "executor",
        "where campaigns run: ray (a local instance, or --rover-address) or inprocess",
        "ray",
    ),
    ("workers", "Ray workers (default: the campaign's execution.workers)", None),
    ("address", "join this Ray cluster (default: $RAY_ADDRESS or a local instance)", None),
    ("out", "keep each session's run folders under DIR/<stamp>/ (default: pytest's tmp)", None),
    ("key", "sign verdicts with this Ed25519 private key (default: the per-user key)", None),
    (
        "registry",
        "register every run in this run registry (default: beside the key, <stem>.runs.jsonl)",
        None,
    ),
)


@dataclass(frozen=True)
class Claim:
    """One checked claim (a satisfaction rate or an outcome), for the summary and JUnit XML."""

    nodeid: str
    rule_id: str
    satisfied: int
    n: int
    lower: float
    confidence: float
    threshold: float
    bound: str
    passed: bool
    run_dir: str | None = None
    outcome: str | None = None

    @classmethod
    def of_requirement(cls, nodeid: str, req: RequirementResult, result: RunResult) -> Claim:
        """The claim a campaign run made for one of its requirements (a lower-bound claim)."""
        passed = req.status.value == "passed"
        return cls(
            nodeid, req.rule, req.k, req.n, req.lower_bound, req.confidence, req.threshold,
            "lower", passed, str(result.run_dir), result.outcome.value,
        )  # fmt: skip

    def properties(self) -> list[tuple[str, object]]:
        """The claim as JUnit XML ``<property>`` pairs (``rover.*``)."""
        props: list[tuple[str, object]] = [
            ("rover.rule", self.rule_id),
            ("rover.k", self.satisfied),
            ("rover.n", self.n),
            ("rover.confidence", self.confidence),
            ("rover.lower_bound", round(self.lower, 6)),
            ("rover.threshold", self.threshold),
            ("rover.bound", self.bound),
            ("rover.claim", "passed" if self.passed else "failed"),
        ]
        if self.outcome is not None:
            props.append(("rover.outcome", self.outcome))
        if self.run_dir is not None:
            props.append(("rover.run_dir", self.run_dir))
        return props


@dataclass(frozen=True)
class OverrideConflict:
    """A key both a test and ``--rover-set`` set: the command line's value is the one used."""

    nodeid: str
    key: str
    test_value: str
    cli_value: str

    def __str__(self) -> str:
        return (
            f"{self.key}: --rover-set {self.key}={self.cli_value} overrides the test's "
            f"{self.key}={self.test_value} [{self.nodeid}]"
        )


def _split(override: str) -> tuple[str, str]:
    key, _, value = override.partition("=")
    return key.strip(), value


def merge_overrides(
    test: Sequence[str], cli: Sequence[str]
) -> tuple[tuple[str, ...], list[tuple[str, str, str]]]:
    """Overrides in the order they apply (the test's, then the command line's), and conflicts.

    The command line wins: it is what the person running the suite asked for now (a quick smoke
    run with fewer rollouts, say). Conflicts are returned so the plugin can say so.

    >>> merged, conflicts = merge_overrides(["sampling.rollouts=50"], ["sampling.rollouts=4"])
    >>> merged, conflicts
    (('sampling.rollouts=50', 'sampling.rollouts=4'), [('sampling.rollouts', '50', '4')])
    """
    theirs = dict(map(_split, test))
    conflicts = [(k, theirs[k], v) for k, v in map(_split, cli) if k in theirs and theirs[k] != v]
    return (*test, *cli), conflicts


def resolve_campaign_path(path: str | os.PathLike[str], test_dir: Path, rootdir: Path) -> Path:
    """A campaign path: absolute as given, else relative to the test file's folder, else rootdir.

    Raises:
        FileNotFoundError: naming every place looked in.
    """
    p = Path(path).expanduser()
    if p.is_absolute():
        if not p.exists():
            raise FileNotFoundError(f"campaign file {p} does not exist")
        return p
    tried = [test_dir / p, rootdir / p]
    for candidate in tried:
        if candidate.exists():
            return candidate.resolve()
    raise FileNotFoundError(
        f"campaign file {str(p)!r} not found; looked in "
        + " and ".join(str(t.parent) for t in tried)
        + " (paths are relative to the test file's folder, then pytest's rootdir)"
    )


def _folder_problem(flag: str, folder: Path) -> str | None:
    """Why ``folder`` cannot hold run folders (it, or its nearest existing parent, is not a
    writable folder), or ``None``."""
    existing = next(p for p in (folder, *folder.parents) if p.exists() or p.is_symlink())
    if not existing.is_dir():
        what = "it" if existing == folder else str(existing)
        return f"{flag} {folder}: expected a folder, but {what} is not one"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{flag} {folder}: {existing} is not writable"
    return None


def _unknown_rule(rule_id: str, known: Iterable[str]) -> KeyError:
    from harness._validation import suggest

    names = sorted(known)
    close = suggest(rule_id, names)
    hint = f"did you mean {close!r}? " if close else ""
    return KeyError(f"rule {rule_id!r} is not in the report; {hint}it has {names}")


@dataclass
class RoverSession:
    """Per-session state: option values, this session's run folder, cached runs, claims."""

    config: pytest.Config
    runs: dict[tuple[str, tuple[str, ...]], RunResult] = field(default_factory=dict)
    claims: list[Claim] = field(default_factory=list)
    conflicts: list[OverrideConflict] = field(default_factory=list)
    _root: Path | None = None

    def option(self, name: str) -> str | None:
        """``--rover-<name>`` if given, else the ``rover_<name>`` ini value, else the default."""
        value = self.config.getoption(f"rover_{name}", None)
        if value is None:
            ini = self.config.getini(f"rover_{name}")
            value = ini if ini not in ("", None) else None
        if value is None:
            value = next(default for n, _, default in OPTIONS if n == name)
        return None if value is None else str(value)

    def check_options(self) -> None:
        """Refuse option values no campaign can use, before any test runs.

        A bad ``--rover-set`` (no ``key.path=VALUE``), ``--rover-key`` (not a regular file of
        at most 64 kB holding an Ed25519 private key: a ``/dev/zero`` is refused before a byte
        is read), ``--rover-out`` (not a folder, or one that cannot be created),
        ``--rover-address`` (not a Ray address, or one given with the in-process executor),
        ``--rover-executor`` or ``--rover-workers`` (from the ini file too) is a usage error:
        pytest exits 4 and runs no test.

        Raises:
            pytest.UsageError: naming the option and what is wrong.
        """
        problems = [
            p for p in map(self._problem, ("executor", "workers", "address", "out", "key")) if p
        ]
        problems.extend(self._override_problems())
        if problems:
            raise pytest.UsageError("rover-harness: " + "; ".join(problems))

    def _problem(self, name: str) -> str | None:
        """What is wrong with ``--rover-<name>`` (or ``rover_<name>``), or ``None``."""
        value = self.option(name)
        if value is None:
            return None
        flag = f"--rover-{name}"
        if value == "":
            return f"{flag}: expected a value, found an empty string"
        if name == "executor" and value not in ("ray", "inprocess"):
            return f"{flag}: expected ray or inprocess, found {value!r}"
        if name == "workers" and not (value.isdigit() and int(value) >= 1):
            return f"{flag}: expected an integer >= 1, found {value!r}"
        if name == "address":
            from harness.errors import ExecutionError
            from harness.execution import check_address

            if self.option("executor") == "inprocess":
                return f"{flag} {value}: the in-process executor joins no Ray cluster"
            try:
                check_address(value)
            except ExecutionError as err:
                return str(err).replace("--address", flag, 1)
        if name == "out":
            return _folder_problem(flag, Path(value).expanduser())
        if name == "key":
            from harness.errors import KeyFileError
            from harness.verdict import load_private_key

            try:
                load_private_key(Path(value).expanduser())
            except KeyFileError as err:
                return f"{flag}: {err}"
        return None

    def _override_problems(self) -> list[str]:
        if not self.overrides():
            return []
        from harness.campaign import parse_override
        from harness.errors import CampaignError

        problems = []
        for text in self.overrides():
            try:
                parse_override(text, Path("--rover-set"))
            except CampaignError as err:
                problems.append("--rover-set " + str(err).removeprefix("--rover-set: --set "))
        return problems

    def overrides(self) -> list[str]:
        cli: list[str] = list(self.config.getoption("rover_set", None) or [])
        ini: list[str] = list(self.config.getini("rover_set") or [])
        return [*ini, *cli]

    @property
    def root(self) -> Path:
        """This session's own folder: ``<--rover-out>/<UTC stamp>[-n]/``, or pytest's tmp.

        Each pytest run gets a new folder, so a second run into the same ``--rover-out`` never
        meets the first one's run directories.
        """
        if self._root is None:
            out = self.option("out")
            if out is None:
                factory: pytest.TempPathFactory = self.config._tmp_path_factory  # type: ignore[attr-defined]
                self._root = factory.mktemp("rover")
            else:
                base = Path(out).expanduser()
                base.mkdir(parents=True, exist_ok=True)
                stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
                for n in range(1000):
                    candidate = base / (stamp if n == 0 else f"{stamp}-{n}")
                    try:
                        candidate.mkdir()
                    except FileExistsError:
                        continue
                    self._root = candidate
                    break
                else:  # pragma: no cover - a thousand sessions in one second
                    raise RuntimeError(f"{base}: no free session folder for {stamp}")
        return self._root

    def unsandboxed(self) -> bool:
        """``--rover-unsandboxed`` (or ini ``rover_unsandboxed``)."""
        return bool(
            self.config.getoption("rover_unsandboxed", False)
            or self.config.getini("rover_unsandboxed")
        )

    def key(self) -> Path | None:
        """``--rover-key`` as a path, or ``None`` (the run then signs with the per-user key)."""
        key = self.option("key")
        return Path(key).expanduser() if key is not None else None

    def certify(
        self, campaign_path: Path, overrides: Sequence[str], item: pytest.Item
    ) -> RunResult:
        """Run a campaign once per session per (file, overrides); report it to the hook."""
        from harness.campaign import load_campaign
        from harness.certification import make_executor, run_campaign

        merged, conflicts = merge_overrides(overrides, self.overrides())
        for key, theirs, ours in conflicts:
            conflict = OverrideConflict(item.nodeid, key, theirs, ours)
            if conflict not in self.conflicts:
                self.conflicts.append(conflict)
        cache_key = (str(campaign_path), merged)
        if cache_key in self.runs:
            return self.runs[cache_key]
        loaded = load_campaign(campaign_path, merged)
        workers = self.option("workers")
        executor = make_executor(
            loaded,
            "inprocess" if self.option("executor") == "inprocess" else "ray",
            workers=int(workers) if workers is not None else None,
            address=self.option("address"),
        )
        out = self.root / f"run-{len(self.runs):03d}-{loaded.name}"
        registry = self.option("registry")
        result = run_campaign(
            loaded,
            executor=executor,
            out_dir=out,
            key=self.key(),
            sandbox=not self.unsandboxed(),
            registry=Path(registry).expanduser() if registry is not None else None,
        )
        self.runs[cache_key] = result
        self.config.hook.pytest_rover_certified(
            config=self.config, campaign=loaded, result=result, item=item
        )
        return result

    def record(self, item: pytest.Item, claim: Claim) -> None:
        self.claims.append(claim)
        item.user_properties.extend(claim.properties())


class RoverFixture:
    """What a test gets as ``rover``: evaluate traces, certify campaigns, assert claims."""

    def __init__(self, session: RoverSession, item: pytest.Item) -> None:
        self._session = session
        self._item = item

    def evaluate(
        self,
        rules: str | os.PathLike[str],
        traces: Iterable[Trace | str | os.PathLike[str]],
        *,
        weights: dict[str, float] | None = None,
        confidence: float = 0.95,
    ) -> MetricsReport:
        """Evaluate a rule file over traces (``Trace`` values or trace file paths).

        Returns:
            a ``harness.metrics.MetricsReport``.
        """
        from harness.metrics import compute_metrics, evaluate
        from harness.rules import load_rules
        from harness.traces import Trace, read_traces

        ruleset = load_rules(rules)
        if weights:
            ruleset = ruleset.with_weights(weights)
        items = list(traces)
        paths = [p for p in items if not isinstance(p, Trace)]
        loaded = [t for t in items if isinstance(t, Trace)] + (read_traces(paths) if paths else [])
        return compute_metrics(ruleset, evaluate(ruleset, loaded), confidence=confidence)

    def certify(
        self, campaign: str | os.PathLike[str], *, overrides: Sequence[str] = ()
    ) -> RunResult:
        """Run a campaign (cached per session) and return its ``RunResult``.

        A relative ``campaign`` path is found beside the test file first, then in pytest's
        rootdir. ``--rover-set`` values apply after ``overrides`` (the command line wins; the
        terminal summary lists every key both set).
        """
        __tracebackhide__ = True
        path = resolve_campaign_path(
            campaign, Path(self._item.path).parent, Path(self._session.config.rootpath)
        )
        return self._session.certify(path, overrides, self._item)

    def assert_satisfaction(
        self,
        result: MetricsReport | RunResult | Mapping[str, Any],
        rule_id: str | Sequence[str],
        *,
        at_least: float,
        confidence: float | None = None,
        bound: str = "lower",
    ) -> None:
        """Assert that ``rule_id`` is satisfied at rate ``at_least``.

        Args:
            result: a ``MetricsReport``, a ``RunResult`` or a metrics JSON document.
            rule_id: the rule; or a campaign's joint requirement (the rules satisfied together,
                counted per rollout), by its name (``"all"``, ``"a & b"``) or its rules in any
                order (``["b", "a"]``).
            at_least: the required satisfaction rate in [0, 1].
            confidence: of the one-sided lower bound (default: the report's confidence).
            bound: ``"lower"`` (the statistical claim: Clopper–Pearson lower bound ≥ at_least)
                or ``"point"`` (the observed rate ≥ at_least; no statistical claim).

        Raises:
            AssertionError: saying the rule, k/n, the rate, the bound and the threshold.
            KeyError: the rule is not in the report (suggests the closest, lists the rules).
        """
        __tracebackhide__ = True
        from harness.metrics import clopper_pearson_lower

        if bound not in ("lower", "point"):
            raise ValueError(f"bound must be 'lower' or 'point', not {bound!r}")
        if not 0.0 <= at_least <= 1.0:
            raise ValueError(f"at_least must be within [0, 1], got {at_least}")
        report = _as_report(result)
        if not isinstance(rule_id, str):  # the joint requirement of these rules, in any order
            rules = set(rule_id)
            same = [name for name, j in report.joint.items() if set(j.rules) == rules]
            rule_id = same[0] if same else " & ".join(rule_id)
        rm = report.rules.get(rule_id) or report.joint.get(rule_id)
        if rm is None:
            raise _unknown_rule(rule_id, [*report.rules, *report.joint])
        conf = report.confidence if confidence is None else confidence
        lower = clopper_pearson_lower(rm.satisfied, rm.n, conf)
        value = lower if bound == "lower" else rm.satisfaction
        passed = rm.n > 0 and value >= at_least
        run_dir = getattr(result, "run_dir", None)
        outcome = getattr(result, "outcome", None)
        claim = Claim(
            self._item.nodeid, rule_id, rm.satisfied, rm.n, lower, conf, at_least, bound, passed,
            None if run_dir is None else str(run_dir), getattr(outcome, "value", None),
        )  # fmt: skip
        self._session.record(self._item, claim)
        if not passed:
            what = (
                f"{conf:.0%} lower confidence bound {lower:.4f}"
                if bound == "lower"
                else f"observed rate {rm.satisfaction:.4f}"
            )
            from harness.certification import RunResult

            about = f"; {_population(result)}" if isinstance(result, RunResult) else ""
            raise AssertionError(
                f"rule {rule_id!r} ({getattr(rm, 'name', 'rules together')}): satisfied in "
                f"{rm.satisfied}/{rm.n} traces "
                f"({rm.satisfaction:.1%}); {what} < required {at_least:.4f}{about}"
                + self._conflict_note()
            )

    def assert_outcome(self, result: RunResult, expected: str) -> None:
        """Assert the campaign's certification outcome (``certified``, ``not_certified``, ...).

        Raises:
            AssertionError: naming the outcome and every requirement's k/n and lower bound.
            ValueError: ``expected`` is not an outcome.
        """
        __tracebackhide__ = True
        from harness.verdict import Outcome

        try:
            want = Outcome(expected.lower())
        except ValueError:
            raise ValueError(
                f"expected must be one of {[o.value for o in Outcome]}, not {expected!r}"
            ) from None
        got = result.outcome
        for r in result.requirements:
            self._session.record(self._item, Claim.of_requirement(self._item.nodeid, r, result))
        self._item.user_properties.append(("rover.expected_outcome", want.value))
        if got is not want:
            details = "; ".join(
                f"{r.rule} {r.k}/{r.n} lower {r.lower_bound:.4f} vs {r.threshold} "
                f"({r.status.value})"
                for r in result.requirements
            )
            spent = f"; {result.registry_note}" if result.registry_note else ""
            raise AssertionError(
                f"campaign outcome {got.value}, expected {want.value}: {details}{spent} "
                f"[{result.run_dir}]; {_population(result)}" + self._conflict_note()
            )

    def _conflict_note(self) -> str:
        mine = [c for c in self._session.conflicts if c.nodeid == self._item.nodeid]
        return "".join(f"\n  note: {c}" for c in mine)


def _as_report(result: MetricsReport | RunResult | Mapping[str, Any]) -> MetricsReport:
    __tracebackhide__ = True
    from harness.metrics import MetricsReport, read_metrics

    if isinstance(result, MetricsReport):
        return result
    if isinstance(result, Mapping):
        return read_metrics(result)
    if result.metrics is None:
        reasons = sorted({f"{r.status.value}: {r.error}" for r in result.incomplete})
        why = "; ".join(reasons[:3]) + (" ..." if len(reasons) > 3 else "")
        raise AssertionError(
            f"the run in {result.run_dir} completed none of its {result.planned} rollouts, so "
            f"there is no rate to check ({len(result.incomplete)} incomplete: {why})"
        )
    return result.metrics


def _population(result: RunResult) -> str:
    """What the run's claim is about (``harness.campaign.population_claim``)."""
    from harness.campaign import population_claim

    return population_claim(result.population)


def _failed_by_the_policy(result: RunResult) -> str:
    """``"N failed by the policy (first: why), "`` when the policy failed rollouts, else ``""``."""
    failed = result.policy_failed
    if not failed:
        return ""
    return f"{len(failed)} failed by the policy (first: {failed[0].failure}), "


class RequirementFailed(AssertionError):
    """A campaign requirement collected as a test item did not pass."""


def is_campaign_file(path: Path) -> bool:
    """A YAML file with top-level ``schema:``, ``policy:`` and ``requirements:`` keys."""
    if path.suffix not in (".yaml", ".yml") or not path.is_file():
        return False
    try:
        with path.open("rb") as fh:
            head = fh.read(1 << 16).decode("utf-8", errors="replace")
    except OSError:
        return False
    keys = {line.split(":", 1)[0] for line in head.splitlines() if line and line[0].isalpha()}
    return {"schema", "policy", "requirements"} <= keys


class CampaignFile(pytest.File):
    """A campaign file collected by ``pytest``: one test item per requirement."""

    def collect(self) -> Iterable[pytest.Item]:
        from harness.campaign import load_campaign
        from harness.errors import HarnessError

        session = self.config.stash[SESSION]
        try:
            campaign = load_campaign(self.path, session.overrides())
        except HarnessError as err:
            raise self.CollectError(str(err)) from None
        seen: dict[str, int] = {}
        for index, req in enumerate(campaign.requirements):
            seen[req.name] = seen.get(req.name, 0) + 1
            name = req.name if seen[req.name] == 1 else f"{req.name}-{seen[req.name]}"
            yield RequirementItem.from_parent(self, name=name, index=index, rule=req.name)


class RequirementItem(pytest.Item):
    """One requirement of a collected campaign: passes when its claim holds."""

    def __init__(self, *, index: int, rule: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.index = index
        self.rule = rule
        self.add_marker("rover")

    def runtest(self) -> None:
        session = self.config.stash[SESSION]
        result = session.certify(Path(self.path), (), self)
        req = result.requirements[self.index]
        session.record(self, Claim.of_requirement(self.nodeid, req, result))
        if req.status.value != "passed":
            raise RequirementFailed(
                f"requirement {req.rule}: {req.status.value}: satisfied in {req.k}/{req.n} "
                f"rollouts, {req.confidence:.0%} lower bound {req.lower_bound:.4f} vs threshold "
                f"{req.threshold} ({_failed_by_the_policy(result)}{len(result.incomplete)} "
                f"incomplete) [{result.run_dir}]; {_population(result)}"
            )

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, RequirementFailed):
            return str(excinfo.value)
        return str(super().repr_failure(excinfo, style=style))

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.path.name}::requirement {self.rule}"


#: Where the session lives in ``config.stash``.
SESSION = pytest.StashKey[RoverSession]()
