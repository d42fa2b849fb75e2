"""Replay archived rollouts and require bit-identical traces: evidence re-produced, not re-read.

Re-evaluating the archive shows the verdict follows from the traces; it cannot show the traces
came from the policy. A replay re-runs a rollout from what the verdict records — its seed and
scenario parameters (re-derived from the embedded campaign file), the policy (its file must have
the subject's sha256), the effective ``execution.batch`` and the rollout's slot in its work unit
(``index mod batch``) — and compares the new trace with the archived one bit for bit. One core
serves ``rover-harness replay`` and ``rover-harness verify --replay K``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from harness.errors import PolicyError, VerificationError

if TYPE_CHECKING:
    from harness.campaign import Campaign
    from harness.execution import RolloutRunner
    from harness.traces import Trace
    from harness.verdict import VerifiedStatement

__all__ = ["Replay", "Replayer", "first_difference"]


@dataclass(frozen=True)
class Replay:
    """One replayed rollout: ``identical`` when the new trace equals the archived one.

    Attributes:
        index: the rollout's plan index.
        seed: its seed.
        slot: its place in its work unit (``index mod batch``).
        identical: bit-identical to the archive (or, for a rollout the archive lists as
            incomplete, incomplete again; for one the policy failed, failed again, with the
            same partial trace).
        difference: what differs first (``None`` when identical).
        trace: the replayed trace (``None`` when the replay did not complete).
    """

    index: int
    seed: int
    slot: int
    identical: bool
    difference: str | None
    trace: Trace | None


def _bits(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype="<f8").view("<u8")


def first_difference(archived: Trace, replayed: Trace) -> str | None:
    """Where two traces first differ, bit for bit (``None`` when they are identical).

    Signals are compared as float64 bit patterns (so ``-0.0`` is not ``0.0``); the first
    differing sample is named with every signal that differs there.

    >>> from harness.traces import Trace
    >>> a = Trace("r", {"x": np.array([0.0, 1.0, 2.0])}, dt=0.1)
    >>> first_difference(a, Trace("r", {"x": np.array([0.0, 1.0, 2.0])}, dt=0.1)) is None
    True
    >>> first_difference(a, Trace("r", {"x": np.array([0.0, 1.0 + 1e-12, 2.0])}, dt=0.1))
    "sample 1 (t = 0.1 s): 'x' archived 1.0, replayed 1.000000000001"
    """
    if set(archived.signals) != set(replayed.signals):
        return f"signals: archived {sorted(archived.signals)}, replayed {sorted(replayed.signals)}"
    names = sorted(archived.signals)
    n = min(len(archived), len(replayed))
    for t in range(n):
        wrong = [
            name
            for name in names
            if _bits(archived.signals[name][t : t + 1])[0]
            != _bits(replayed.signals[name][t : t + 1])[0]
        ]
        if wrong:
            at = "" if archived.dt is None else f" (t = {round(t * archived.dt, 9):g} s)"
            return f"sample {t}{at}: " + ", ".join(
                f"{name!r} archived {float(archived.signals[name][t])!r}, "
                f"replayed {float(replayed.signals[name][t])!r}"
                for name in wrong
            )
    if len(archived) != len(replayed):
        return f"length: archived {len(archived)} samples, replayed {len(replayed)}"
    for what, a, b in (
        ("dt", archived.dt, replayed.dt),
        ("units", dict(archived.units), dict(replayed.units)),
        ("meta", dict(archived.meta), dict(replayed.meta)),
        ("params", dict(archived.params), dict(replayed.params)),
        ("trace id", archived.trace_id, replayed.trace_id),
    ):
        if a != b:
            return f"{what}: archived {a!r:.120}, replayed {b!r:.120}"
    return None


def _as_the_campaign_states(statement: VerifiedStatement, text: str) -> Path:
    """``policy.path`` as the campaign states it: relative to the campaign file's folder where
    the run read it (``campaign.source.path``), else to the current folder."""
    where = statement.predicate.campaign.source.path
    path = Path(text).expanduser()
    return path if where is None else Path(where).parent / path


def _policy_source(
    campaign: Campaign, statement: VerifiedStatement, policy_path: Path | None
) -> tuple[str | None, str, str]:
    """The policy to load (its path, ``None`` for an installed callable), its name and its
    sha256, after checking it is the subject. A callable's package is digested, not imported.

    Raises:
        PolicyError: the policy is not here, or is not the verdict's subject (a replay cannot
            be done with it: unusable input, not evidence against the verdict).
    """
    from harness.policy import callable_root, package_digest
    from harness.verdict import file_sha256

    subjects = {s.sha256 for s in statement.subjects}
    spec = campaign.policy
    if spec.kind.value == "callable":
        assert spec.target is not None
        given = policy_path
        if given is None and spec.path_text is not None:
            given = _as_the_campaign_states(statement, spec.path_text)
        try:
            root = callable_root(spec.target, given)
            digest = package_digest(root)
        except (PolicyError, OSError) as err:
            raise PolicyError(f"the run's policy is the callable {spec.target!r}: {err}") from err
        if digest not in subjects:
            raise PolicyError(
                f"{root}: the package of {spec.target!r} here has sha256 {digest}, not the "
                "verdict's subject: this is not the policy that was certified"
            )
        return (None if given is None else str(root.resolve())), str(spec.target), digest
    assert spec.path_text is not None
    if policy_path is not None:
        path = policy_path
    else:
        path = _as_the_campaign_states(statement, spec.path_text)
    try:
        digest = file_sha256(path)
    except OSError as err:
        raise PolicyError(
            f"{path}: cannot read the policy ({err.strerror}); give the checkpoint the verdict "
            "names with --policy PATH"
        ) from err
    if digest not in subjects:
        raise PolicyError(
            f"{path}: sha256 {digest} is not the verdict's subject: this is not the policy "
            "that was certified"
        )
    return str(path.resolve()), str(path), digest


class Replayer:
    """Re-runs rollouts of one run directory in this process, with the run's own settings.

    Args:
        run_dir: the run directory (its verdict already verified into ``statement``).
        statement: the verified statement.
        policy_path: the policy checkpoint, or a callable's package folder or module file; by
            default the path the campaign gives, relative to the campaign file's folder where
            the run read it (the current directory for a verdict that does not say; a callable
            without one comes from the installed environment, never from the current folder
            or the run folder). Either way its sha256 must be the verdict's subject, and a
            callable's package is digested before anything of it is imported.
        trust_policy_code: the user accepts running a ``trust: code`` policy's code (else such
            a run is refused); it runs in the sandbox unless ``sandbox`` is false.

    Raises:
        PolicyError: the policy is not here or is not the subject, or it is code and
            ``trust_policy_code`` is false.
        VerificationError: the campaign does not load.
    """

    def __init__(
        self,
        run_dir: Path,
        statement: VerifiedStatement,
        *,
        policy_path: Path | None = None,
        trust_policy_code: bool = False,
        sandbox: bool = True,
    ) -> None:
        from harness.execution import PolicySource, WorkerConfig
        from harness.verdict import rederive_campaign

        if not statement.predicate.policy.bound:  # a remote policy: nothing here to re-run
            raise PolicyError(
                f"{run_dir}: cannot replay: the policy is {statement.predicate.policy.name}, "
                "served from elsewhere and bound to no digest; only its observed actions are "
                "evidence (in the traces), and a server asked again proves nothing"
            )
        self.run_dir = Path(run_dir)
        self.statement = statement
        campaign = rederive_campaign(statement, self.run_dir / "campaign.yaml")
        if campaign.policy.trust.value == "code" and not trust_policy_code:
            raise PolicyError(
                f"{self.run_dir}: the run's policy is code (policy.trust: code); re-running it "
                "runs that code: pass --trust-policy-code to do so (in the sandbox)"
            )
        path, self.policy, digest = _policy_source(campaign, statement, policy_path)
        self.plan = {s.index: s for s in campaign.plan()}
        self.config = WorkerConfig(
            backend=campaign.scenario.backend,
            params=dict(campaign.scenario.params),
            policy=PolicySource(
                campaign.policy.kind.value,
                path,
                dict(campaign.policy.options),
                sha256=digest,
                trust=campaign.policy.trust.value,
                sandbox=sandbox,
            ),
            batch=statement.predicate.execution.batch,
        )
        self._runner: RolloutRunner | None = None

    def _run(self, indices: Sequence[int]) -> dict[int, tuple[Trace | None, str | None]]:
        """Run rollouts in their work units (those of one unit side by side, in their slots)."""
        from harness.execution import InProcessExecutor, RolloutRunner, RolloutTask, WorkUnit

        if self._runner is None:
            InProcessExecutor().prepare(self.config)  # a batch this machine can hold, or refused
            self._runner = RolloutRunner(self.config)
        batch = self.config.batch
        units: dict[int, list[RolloutTask]] = {}
        for index in sorted(set(indices)):
            spec = self.plan[index]
            units.setdefault(index // batch, []).append(
                RolloutTask(spec.index, spec.seed, dict(spec.params))
            )
        out = {}
        for unit, tasks in units.items():
            for result in self._runner.run(WorkUnit(unit, unit * batch, tuple(tasks))):
                out[result.index] = (result.trace, result.error)  # error: failed, by whom
        return out

    def replay(self, index: int) -> Replay:
        """Re-run rollout ``index`` and compare it with the archive."""
        (result,) = self.replay_all([index])
        return result

    def replay_all(self, indices: Sequence[int]) -> list[Replay]:
        """Re-run rollouts (each once; a unit's rollouts together) and compare each."""
        archived = [t.index for t in self.statement.archived]
        accounted = {*archived, *(r.index for r in self.statement.incomplete)}
        for index in indices:
            if index not in self.plan:
                raise VerificationError(
                    f"rollout {index}: the run planned rollouts 0 to {len(self.plan) - 1}"
                )
            if index not in accounted:
                raise VerificationError(
                    f"rollout {index} is neither archived nor listed as incomplete in the verdict"
                )
        ran = self._run(indices)
        return [self._compare(i, *ran[i]) for i in dict.fromkeys(indices)]

    def _compare(self, index: int, trace: Trace | None, error: str | None) -> Replay:
        from harness.traces import max_samples
        from harness.verdict import read_trace

        seed, slot = self.plan[index].seed, index % self.config.batch
        archived = {t.index: t for t in self.statement.archived}
        failed = {r.index: r.reason for r in self.statement.policy_failed}
        if index in failed and (trace is None or error is None):
            what = "did not complete" if trace is None else "completed"
            why = f"the archive lists it failed by the policy ({failed[index]}); the replay {what}"
            return Replay(index, seed, slot, False, why, trace)
        if index not in failed and trace is not None and error is not None:
            return Replay(
                index, seed, slot, False, f"the policy failed in the replay: {error}", trace
            )
        if index not in archived:
            lost = next(r.reason for r in self.statement.incomplete if r.index == index)
            same = trace is None
            diff = None if same else f"the archive lists it incomplete ({lost}); the replay ran"
            return Replay(index, seed, slot, same, diff, trace)
        if trace is None:
            return Replay(index, seed, slot, False, f"the replay did not complete: {error}", None)
        kept = read_trace(
            self.run_dir, archived[index].trace_id, samples=max_samples(self.config.params)
        )
        diff = first_difference(kept, trace)
        return Replay(index, seed, slot, diff is None, diff, trace)

    def close(self) -> None:
        if self._runner is not None:
            self._runner.close()
            self._runner = None
